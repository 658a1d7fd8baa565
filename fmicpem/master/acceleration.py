"""Acceleration of the coupling iterations of a step: under-relaxation (fixed or Aitken) or Broyden-Newton.

The accelerator turns the outputs u_out of pass k (computed from the inputs u_in the FMUs were ramped to)
into the inputs of pass k + 1; it does not change the fixed point u_out = u_in, only the path to it. It acts
on the iteration variables only (``unknowns``: the connections read in a pass before they are produced, i.e.
all of them for Jacobi and those feeding an FMU earlier in the Gauss-Seidel order than their source); the
others are recomputed within each pass and left as they are. Residuals are scaled by the connections'
absolute tolerances, so forces and velocities weigh alike. The arithmetic is plain Python on a handful of
interface values (no BLAS), so results do not depend on the CPU.
"""

from __future__ import annotations


def _scales(abs_tol: list[float], unknowns: list[int]) -> list[float]:
    """1 / abs_tol of each iteration variable (1 where the tolerance is 0): residuals in tolerances."""
    return [1.0 / abs_tol[i] if abs_tol[i] > 0 else 1.0 for i in unknowns]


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
        self.scale = _scales(abs_tol, unknowns)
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


class Broyden:
    """Newton's method on the iteration variables with a Jacobian of the scaled residual r(u_in) kept up to
    date by Broyden's ("good") rank-one secant update, J <- J + (dr - J du) du^T / du^T du, and carried over
    from step to step (the coupling of two substructures changes little between steps). The first Jacobian is
    -I / omega, so the very first update is a relaxation by ``omega``; u_in <- u_in - J^-1 r."""

    def __init__(self, omega: float, abs_tol: list[float], unknowns: list[int]):
        self.unknowns = unknowns
        self.scale = _scales(abs_tol, unknowns)
        n = len(unknowns)
        self.J = [[(-1.0 / omega if i == j else 0.0) for j in range(n)] for i in range(n)]
        self.last: tuple[list[float], list[float]] | None = None

    def start_step(self) -> None:
        self.last = None

    def update(self, k: int, u_out: list[float], u_in: list[float]) -> None:
        """Replace the unknowns of ``u_out`` (pass k's outputs) by the Newton iterate for the next pass."""
        v = [u_in[c] * s for c, s in zip(self.unknowns, self.scale)]
        r = [(u_out[c] - u_in[c]) * s for c, s in zip(self.unknowns, self.scale)]
        if self.last is not None:
            dv = [a - b for a, b in zip(v, self.last[0])]
            dr = [a - b for a, b in zip(r, self.last[1])]
            norm = _dot(dv, dv)
            if norm > 1e-12:
                defect = [d - _dot(row, dv) for d, row in zip(dr, self.J)]
                for row, e in zip(self.J, defect):
                    for j, x in enumerate(dv):
                        row[j] += e * x / norm
        self.last = (v, r)
        step = _solve(self.J, [-x for x in r])
        if step is None:  # singular Jacobian: fall back to a plain pass
            return
        for c, s, x, d in zip(self.unknowns, self.scale, v, step):
            u_out[c] = (x + d) / s

    def end_step(self) -> None:
        pass


def _solve(A: list[list[float]], b: list[float]) -> list[float] | None:
    """x with A x = b by Gaussian elimination with partial pivoting (A is small); None if A is singular."""
    n = len(b)
    M = [[*row, rhs] for row, rhs in zip(A, b)]
    for col in range(n):
        pivot = col  # the first row of largest magnitude in the column
        for i in range(col + 1, n):
            if abs(M[i][col]) > abs(M[pivot][col]):
                pivot = i
        top = M[pivot]
        if top[col] == 0.0:
            return None
        M[col], M[pivot] = top, M[col]
        for row in M[col + 1:]:
            f = row[col] / top[col]
            for j in range(col, n + 1):
                row[j] -= f * top[j]
    x = [0.0] * n
    for i in range(n - 1, -1, -1):
        row = M[i]
        s = row[n]
        for j in range(i + 1, n):
            s -= row[j] * x[j]
        x[i] = s / row[i]
    return x
