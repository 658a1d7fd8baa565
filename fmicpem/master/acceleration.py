"""Acceleration of the coupling iterations of a step: fixed under-relaxation or Aitken's adaptive relaxation.

The accelerator turns the outputs u_out of pass k (computed from the inputs u_in the FMUs were ramped to)
into the inputs of pass k + 1; it does not change the fixed point u_out = u_in, only the path to it. It acts
on the iteration variables only (``unknowns``: the connections read in a pass before they are produced, i.e.
all of them for Jacobi and those feeding an FMU earlier in the Gauss-Seidel order than their source); the
others are recomputed within each pass and left as they are. Residuals are scaled by the connections'
absolute tolerances, so forces and velocities weigh alike. The arithmetic is plain Python on a handful of
interface values (no BLAS), so results do not depend on the CPU.
"""

from __future__ import annotations


def _dot(a: list[float], b: list[float]) -> float:
    total = 0.0
    for x, y in zip(a, b):
        total += x * y
    return total


class Relaxation:
    """u_in <- u_in + omega (u_out - u_in), omega fixed or adapted by Aitken's Delta^2 rule:
    omega_k = -omega_{k-1} r_{k-1}.(r_k - r_{k-1}) / |r_k - r_{k-1}|^2, kept within [0.01, 1]."""

    def __init__(self, omega: float, aitken: bool, abs_tol: list[float], unknowns: list[int]):
        self.omega0, self.aitken, self.unknowns = omega, aitken, unknowns
        self.scale = [1.0 / abs_tol[i] if abs_tol[i] > 0 else 1.0 for i in unknowns]
        self.omega, self.last = omega, None

    def start_step(self) -> None:
        self.omega, self.last = self.omega0, None

    def update(self, k: int, u_out: list[float], u_in: list[float]) -> None:
        """Replace the unknowns of ``u_out`` (pass k's outputs) by the inputs of the next pass."""
        out, inp = [u_out[i] for i in self.unknowns], [u_in[i] for i in self.unknowns]
        r = [(o - i) * s for o, i, s in zip(out, inp, self.scale)]
        if self.aitken and self.last is not None:
            dr = [a - b for a, b in zip(r, self.last)]
            denominator = _dot(dr, dr)
            if denominator > 0:
                self.omega = min(1.0, max(0.01, -self.omega * _dot(self.last, dr) / denominator))
        self.last = r
        for c, o, i in zip(self.unknowns, out, inp):
            u_out[c] = i + self.omega * (o - i)

    def end_step(self) -> None:
        pass
