"""Mechanics shared by the elementary artefact blocks of :mod:`fmicpem.artefacts.blocks`.

Conventions of every block
--------------------------
* Time is in seconds and the synchronisation grid is ``t_k = k*dt``, ``k = 0..n_steps``. A block receives one
  input sample ``x_k`` per step, a float array of shape ``(m,)`` (``m >= 1`` components), and returns its
  output sample ``y_k`` at the same instant ``t_k``.
* Between grid samples a signal is taken to vary linearly, as the inputs of the FMUs do in the master
  (Algorithm 1, line 11): delay and zero-order hold interpolate linearly in the sample history, and the
  dynamic blocks are discretised exactly for such an input (first-order hold, ramp invariance).
* All run-time state lives in arrays indexed by the step, allocated by :meth:`Block.allocate`. ``step(k, x)``
  reads only entries written by steps ``<= k`` and writes only the entries of step ``k`` (and ``k + 1`` for the
  dynamic blocks). Repeating ``step(k, .)`` therefore overwrites the previous attempt, and ``y_k`` depends on
  nothing but the inputs of steps ``0..k`` (the last attempt of each). This is why the state of an
  :class:`~fmicpem.artefacts.chain.ArtefactChain` is a single integer.
* Random realisations are drawn in full by :meth:`Block.allocate`, from the generator it is given.
* ``step`` never modifies its input and may return its input or a view of its own arrays; the chain copies
  its final output.
"""

from __future__ import annotations

import numpy as np

from .spec import ArtefactError

SNAP = 1e-9
"""Positions (in units of dt) closer than this to a grid point are snapped to it (round-off of ratios)."""


def show(value: float | np.ndarray) -> str:
    """Format a parameter value for an error message."""
    flat = np.asarray(value, dtype=float).ravel()
    return repr(float(flat[0])) if flat.size == 1 else repr([float(v) for v in flat])


def require(ok: bool | np.bool_, kind: str, name: str, rule: str, value: float | np.ndarray) -> None:
    """Raise ``ArtefactError("<kind>: <name> must be <rule>, got <value>")`` unless ``ok``."""
    if not ok:
        raise ArtefactError(f"{kind}: {name} must be {rule}, got {show(value)}")


def fit(kind: str, name: str, value: np.ndarray, width: int) -> np.ndarray:
    """Check that a per-component parameter has 1 or ``width`` values; return it unchanged."""
    if value.size not in (1, width):
        raise ArtefactError(f"{kind}: {name} has {value.size} components but the signal has {width}")
    return value


class Block:
    """An elementary artefact acting on a sampled vector signal (use it through an ``ArtefactChain``)."""

    kind = ""

    def allocate(self, dt: float, n_steps: int, width: int, rng: np.random.Generator) -> None:
        """Prepare a run of ``n_steps`` steps of ``dt`` seconds on signals of ``width`` components."""

    def step(self, k: int, x: np.ndarray) -> np.ndarray:
        """Return the output at ``t_k`` for the input sample ``x`` at ``t_k``."""
        raise NotImplementedError


class AdditiveBlock(Block):
    """``y_k = x_k + s_k`` with an exogenous sequence ``s`` of shape (n_steps + 1, width) drawn at allocation."""

    def draw(self, dt: float, n_steps: int, width: int, rng: np.random.Generator) -> np.ndarray:
        """Return the sequence ``s``."""
        raise NotImplementedError

    def allocate(self, dt: float, n_steps: int, width: int, rng: np.random.Generator) -> None:
        self._s = self.draw(dt, n_steps, width, rng)

    def step(self, k: int, x: np.ndarray) -> np.ndarray:
        return x + self._s[k]


class ResampleBlock(Block):
    """``y_k = x(p_k * dt)``: the input history read at a position ``0 <= p_k <= k`` (in units of dt).

    The history is linearly interpolated between grid samples; positions are fixed at allocation.
    """

    def positions(self, dt: float, n_steps: int, rng: np.random.Generator) -> np.ndarray:
        """Return ``p_k`` for ``k = 0..n_steps`` (clipped to ``[0, k]`` and snapped to the grid by the caller)."""
        raise NotImplementedError

    def allocate(self, dt: float, n_steps: int, width: int, rng: np.random.Generator) -> None:
        steps = np.arange(n_steps + 1)
        p = np.clip(np.asarray(self.positions(dt, n_steps, rng), dtype=float), 0.0, steps)
        grid = np.rint(p)
        p = np.where(np.abs(p - grid) <= SNAP, grid, p)
        i = np.floor(p)
        w = p - i
        self._i = i.astype(int).tolist()
        self._w = w.tolist()
        self._weights = np.column_stack((1.0 - w, w))
        self._h = np.empty((n_steps + 1, width))

    def step(self, k: int, x: np.ndarray) -> np.ndarray:
        h = self._h
        h[k] = x
        i = self._i[k]
        if self._w[k]:
            return np.dot(self._weights[k], h[i:i + 2])
        return h[i]


class LinearBlock(Block):
    """A single-input single-output LTI system ``x' = A x + B u, y = C x + D u``, applied to each component.

    The discretisation is exact for an input varying linearly between grid samples: over one step
    ``x_{k+1} = Phi x_k + G1 u_k + G2 (u_{k+1} - u_k)``. With ``xi_k = x_k - G2 u_k`` this becomes
    ``xi_{k+1} = Phi xi_k + (G1 - G2 + Phi G2) u_k`` and ``y_k = C xi_k + (D + C G2) u_k`` (the 'foh' form of
    scipy.signal.cont2discrete). The system starts at rest in equilibrium with the first sample, ``x_0 = x_eq u_0``.
    """

    def discretise(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, np.ndarray]:
        """Return ``Phi (n, n), G1 (n,), G2 (n,), C (n,), D, x_eq (n,)`` for the step ``dt``."""
        raise NotImplementedError

    def allocate(self, dt: float, n_steps: int, width: int, rng: np.random.Generator) -> None:
        phi, g1, g2, c, d, x_eq = self.discretise(dt)
        n = len(g1)
        self._n = n
        self._m = np.zeros((n + 1, n + 1))  # [y_k; xi_{k+1}] = M @ [xi_k; u_k]
        self._m[0, :n] = c
        self._m[0, n] = d + c @ g2
        self._m[1:, :n] = phi
        self._m[1:, n] = g1 - g2 + phi @ g2
        self._xi0 = (x_eq - g2)[:, None]
        self._z = np.empty((n_steps + 2, n + 1, width))  # z[k] = [xi_k; u_k]

    def step(self, k: int, x: np.ndarray) -> np.ndarray:
        z = self._z
        if k == 0:
            z[0, :self._n] = self._xi0 * x
        z[k, self._n] = x
        r = self._m @ z[k]
        z[k + 1, :self._n] = r[1:]
        return r[0]
