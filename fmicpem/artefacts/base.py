"""Mechanics shared by the elementary artefact blocks of :mod:`fmicpem.artefacts.blocks`.

Conventions of every block
--------------------------
* Time is in seconds and the synchronisation grid is ``t_k = k*dt``, ``k = 0..n_steps``. A block receives one
  input sample ``x_k`` per step, a list of ``m >= 1`` Python floats (one per component), and returns its
  output sample ``y_k`` at the same instant ``t_k``, a new list: per-step numpy calls on a handful of values
  would cost more than the arithmetic.
* Between grid samples a signal is taken to vary linearly, as the inputs of the FMUs do in the master
  (Algorithm 1, line 11): delay and zero-order hold interpolate linearly in the sample history, and the
  dynamic blocks are discretised exactly for such an input (first-order hold, ramp invariance).
* All run-time state lives in arrays indexed by the step, allocated by :meth:`Block.allocate`. ``step(k, x)``
  reads only entries written by steps ``<= k`` and writes only the entries of step ``k`` (and ``k + 1`` for the
  dynamic blocks). Repeating ``step(k, .)`` therefore overwrites the previous attempt, and ``y_k`` depends on
  nothing but the inputs of steps ``0..k`` (the last attempt of each). This is why the state of an
  :class:`~fmicpem.artefacts.chain.ArtefactChain` is a single integer.
* Random realisations are drawn in full by :meth:`Block.allocate`, from the ``SeedSequence`` it is given, so
  that the realisation at step k does not depend on ``n_steps``: every random process is a sequential stream
  (its own generator, see :func:`stream`) consumed one draw (of ``width`` values at most) per step, in step
  order. A run of n steps is thus a prefix of a longer run with the same seed.
* Bitwise reproducibility on any machine with IEEE doubles: no block uses BLAS/LAPACK (``np.dot``, ``@``,
  ``scipy.linalg``) or libm transcendental functions for values it computes, since their results depend on
  the CPU kernel or the platform library. Per-step arithmetic is plain Python float (or elementwise numpy)
  arithmetic (``+ - * /``, ``sqrt``, ``floor``, ``rint``: correctly rounded, hence identical everywhere) in a
  fixed, documented evaluation order; run constants (filter coefficients) come from the pure-Python
  :func:`expm`. Sums are written out (Python >= 3.12 ``sum()`` of floats is compensated, 3.11 is not).
  The one exception is inside numpy: its normal and exponential generators (ziggurat) call libm ``exp``/``log``
  on their rare wedge and tail paths, so a libm that rounds differently could change an occasional draw.
* ``step`` never modifies its input.
"""

from __future__ import annotations

import math
from array import array
from operator import add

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


def stream(seed: np.random.SeedSequence, *index: int) -> np.random.Generator:
    """The generator of a block's random process: ``seed`` itself, or its child ``index`` (as ``spawn`` gives).

    The child ``SeedSequence(seed.entropy, spawn_key=seed.spawn_key + index)`` is built from its index, so a
    block with several processes gets independent streams without depending on how often ``spawn`` was called.
    """
    if index:
        seed = np.random.SeedSequence(seed.entropy, spawn_key=(*seed.spawn_key, *index))
    return np.random.Generator(np.random.PCG64(seed))


def _matmul(a: list[list[float]], b: list[list[float]]) -> list[list[float]]:
    """``a @ b`` for small square matrices of Python floats, each entry summed left to right."""
    n = len(a)
    out = []
    for row in a:
        new = []
        for j in range(n):
            acc = row[0] * b[0][j]
            for i in range(1, n):
                acc = acc + row[i] * b[i][j]
            new.append(acc)
        out.append(new)
    return out


def expm(a: list[list[float]], terms: int = 24) -> list[list[float]]:
    """Matrix exponential of a small square matrix, in plain Python float arithmetic (bitwise the same result on
    every IEEE-754 machine, unlike scipy.linalg.expm, which goes through BLAS/LAPACK).

    Scaling and squaring: ``X = a / 2^s`` with ``||X||_inf < 1`` (exact power-of-two scaling), the Taylor
    polynomial of degree ``terms`` in Horner form (truncation below 1/25! ~ 6e-26), then ``s`` squarings. As
    accurate as scipy's Pade approximation (a few eps, normwise) for the well-scaled matrices of
    :func:`foh` used here (rows of comparable size: scale the states, e.g. ``(y, y'/wn)``).
    """
    n = len(a)
    norm = 0.0
    for row in a:
        r = 0.0
        for v in row:
            r = r + abs(v)
        norm = max(norm, r)
    s = max(0, math.frexp(norm)[1]) if norm > 0 else 0  # 2^(e-1) <= norm < 2^e
    x = [[math.ldexp(v, -s) for v in row] for row in a]
    eye = [[1.0 if i == j else 0.0 for j in range(n)] for i in range(n)]
    t = eye
    for j in range(terms, 0, -1):  # t = I + x t / j
        t = [[eye[r][c] + v / j for c, v in enumerate(row)] for r, row in enumerate(_matmul(x, t))]
    for _ in range(s):
        t = _matmul(t, t)
    return t


def foh(a: list[list[float]], b: list[float], dt: float) -> tuple[list[list[float]], list[float], list[float]]:
    """Exact discretisation of ``x' = A x + B u`` for ``u`` linear over a step of ``dt``:
    ``x_{k+1} = Phi x_k + G1 u_k + G2 (u_{k+1} - u_k)``. Returns ``Phi (n x n), G1 (n), G2 (n)`` from
    ``expm([[A dt, B dt, 0], [0, 0, 1], [0, 0, 0]]) = [[Phi, G1, G2], [0, 1, 1], [0, 0, 1]]``.
    """
    n = len(b)
    e = [[a[i][j] * dt for j in range(n)] + [b[i] * dt, 0.0] for i in range(n)]
    e.append([0.0] * n + [0.0, 1.0])
    e.append([0.0] * (n + 2))
    m = expm(e)
    return [m[i][:n] for i in range(n)], [m[i][n] for i in range(n)], [m[i][n + 1] for i in range(n)]


class Block:
    """An elementary artefact acting on a sampled vector signal (use it through an ``ArtefactChain``)."""

    kind = ""

    def allocate(self, dt: float, n_steps: int, width: int, seed: np.random.SeedSequence) -> None:
        """Prepare a run of ``n_steps`` steps of ``dt`` seconds on signals of ``width`` components.

        ``seed`` is this block's seed sequence in the chain; random blocks draw from :func:`stream` of it.
        """

    def step(self, k: int, x: list[float]) -> list[float]:
        """Return the output at ``t_k`` for the input sample ``x`` at ``t_k``."""
        raise NotImplementedError

    def series(self, x: np.ndarray) -> np.ndarray:
        """The outputs of a whole allocated run at once: row k of the result is ``step(k, x[k])`` for the
        inputs ``x`` of shape (n_steps + 1, width), bitwise (the same operations, on whole columns). For an
        offline replay of a recorded signal; this default steps through the rows."""
        return np.array([self.step(k, row) for k, row in enumerate(x.tolist())], dtype=float).reshape(x.shape)


class AdditiveBlock(Block):
    """``y_k = x_k + s_k`` with an exogenous sequence ``s`` of shape (n_steps + 1, width) drawn at allocation
    (kept as a list of rows of Python floats).

    Row k of ``s`` must depend on the seed and on k only (not on ``n_steps``).
    """

    def draw(self, dt: float, n_steps: int, width: int, seed: np.random.SeedSequence) -> np.ndarray:
        """Return the sequence ``s``."""
        raise NotImplementedError

    def allocate(self, dt: float, n_steps: int, width: int, seed: np.random.SeedSequence) -> None:
        self._sequence = np.asarray(self.draw(dt, n_steps, width, seed), dtype=float)
        self._s = self._sequence.tolist()

    def step(self, k: int, x: list[float]) -> list[float]:
        return list(map(add, x, self._s[k]))

    def series(self, x: np.ndarray) -> np.ndarray:
        return x + self._sequence


class ResampleBlock(Block):
    """``y_k = x(p_k * dt)``: the input history read at a position ``0 <= p_k <= k`` (in units of dt).

    The history is linearly interpolated between grid samples; positions are fixed at allocation. With
    ``p_k = i + w`` (``i`` integer, ``0 <= w < 1``) the output is ``h_i`` if ``w = 0``, else, per component and in
    this order, ``(1 - w) * h_i + w * h_{i+1}`` (Python floats; ``1 - w`` rounded once, at allocation).
    """

    def positions(self, dt: float, n_steps: int, seed: np.random.SeedSequence) -> np.ndarray:
        """Return ``p_k`` for ``k = 0..n_steps`` (clipped to ``[0, k]`` and snapped to the grid by the caller);
        ``p_k`` must not depend on ``n_steps``."""
        raise NotImplementedError

    def allocate(self, dt: float, n_steps: int, width: int, seed: np.random.SeedSequence) -> None:
        steps = np.arange(n_steps + 1)
        p = np.clip(np.asarray(self.positions(dt, n_steps, seed), dtype=float), 0.0, steps)
        grid = np.rint(p)
        p = np.where(np.abs(p - grid) <= SNAP, grid, p)
        i = np.floor(p)
        w = p - i
        self._positions = (i.astype(int), w, 1.0 - w)
        self._i = self._positions[0].tolist()
        self._w = w.tolist()
        self._a = self._positions[2].tolist()
        self._m = width
        self._buf = array("d", bytes(8 * (n_steps + 1) * width))  # the history: component c of step k at k m + c

    def step(self, k: int, x: list[float]) -> list[float]:
        b = self._buf
        m = self._m
        j = k * m
        for c, v in enumerate(x):
            b[j + c] = v
        i = self._i[k] * m
        w = self._w[k]
        if not w:
            return b[i:i + m].tolist()
        a = self._a[k]
        return [a * b[c] + w * b[c + m] for c in range(i, i + m)]

    def series(self, x: np.ndarray) -> np.ndarray:
        i, w, a = self._positions
        y = x[i]
        between = np.flatnonzero(w)  # where p_k is not on the grid (then i_k < k, so i_k + 1 <= k)
        j = i[between]
        y[between] = a[between, None] * x[j] + w[between, None] * x[j + 1]
        return y


class LinearBlock(Block):
    """A single-input single-output LTI system ``x' = A x + B u, y = C x + D u`` with 1 or 2 states, applied to
    each component.

    The discretisation is exact for an input varying linearly between grid samples: over one step
    ``x_{k+1} = Phi x_k + G1 u_k + G2 (u_{k+1} - u_k)``. With ``xi_k = x_k - G2 u_k`` this becomes
    ``xi_{k+1} = Phi xi_k + (G1 - G2 + Phi G2) u_k`` and ``y_k = C xi_k + (D + C G2) u_k`` (the 'foh' form of
    scipy.signal.cont2discrete). The system starts at rest in equilibrium with the first sample, ``x_0 = x_eq u_0``.

    Evaluation order (Python floats, per component, every sum left to right): with the rows
    ``m_0 = [C_1 .. C_n, D + (C_1 G2_1 + .. + C_n G2_n)]`` and ``m_r = [Phi_r1 .. Phi_rn,
    (G1_r - G2_r) + (Phi_r1 G2_1 + .. + Phi_rn G2_n)]`` (computed once per run),
    ``y_k = m_01 xi_1 + .. + m_0n xi_n + m_0(n+1) u_k`` and likewise each ``xi_{k+1, r}`` with ``m_r``;
    ``xi_{0, r} = (x_eq_r - G2_r) u_0``.
    """

    def discretise(self, dt: float) -> tuple[list[list[float]], list[float], list[float], list[float], float,
                                             list[float]]:
        """Return ``Phi (n x n), G1 (n), G2 (n), C (n), D, x_eq (n)`` for the step ``dt`` (n = 1 or 2, floats)."""
        raise NotImplementedError

    def allocate(self, dt: float, n_steps: int, width: int, seed: np.random.SeedSequence) -> None:
        phi, g1, g2, c, d, x_eq = self.discretise(dt)
        n = len(g1)
        if n not in (1, 2):
            raise ValueError(f"{self.kind}: {n} states, expected 1 or 2")

        def dot(u: list[float], v: list[float]) -> float:
            acc = u[0] * v[0]
            for j in range(1, n):
                acc = acc + u[j] * v[j]
            return acc

        rows = [[*map(float, c), float(d) + dot(c, g2)]]
        rows += [[*map(float, phi[r]), (g1[r] - g2[r]) + dot(phi[r], g2)] for r in range(n)]
        self._n = n
        self._rows = rows
        self._coef = [v for row in rows for v in row]
        self._e0 = [x_eq[r] - g2[r] for r in range(n)]
        self._m = width
        self._xi = array("d", bytes(8 * (n_steps + 2) * n * width))  # xi_{k, r} of component c at (k n + r) m + c

    def step(self, k: int, x: list[float]) -> list[float]:
        z = self._xi
        m = self._m
        if k == 0:
            for r, e in enumerate(self._e0):
                for c, v in enumerate(x):
                    z[r * m + c] = e * v
        y = []
        if self._n == 1:
            c1, c2, a1, a2 = self._coef
            j = k * m
            for c, v in enumerate(x):
                p = z[j + c]
                z[j + m + c] = a1 * p + a2 * v
                y.append(c1 * p + c2 * v)
        else:
            c1, c2, c3, a1, a2, a3, b1, b2, b3 = self._coef
            j = 2 * k * m
            for c, v in enumerate(x):
                i = j + c
                p = z[i]
                q = z[i + m]
                z[i + 2 * m] = a1 * p + a2 * q + a3 * v
                z[i + 3 * m] = b1 * p + b2 * q + b3 * v
                y.append(c1 * p + c2 * q + c3 * v)
        return y

    def series(self, x: np.ndarray) -> np.ndarray:
        out = []
        for u in x.T.tolist():  # per component, the recursion of step() in the same order
            y = []
            if self._n == 1:
                c1, c2, a1, a2 = self._coef
                p = self._e0[0] * u[0]
                for v in u:
                    y.append(c1 * p + c2 * v)
                    p = a1 * p + a2 * v
            else:
                c1, c2, c3, a1, a2, a3, b1, b2, b3 = self._coef
                p, q = self._e0[0] * u[0], self._e0[1] * u[0]
                for v in u:
                    y.append(c1 * p + c2 * q + c3 * v)
                    p, q = a1 * p + a2 * q + a3 * v, b1 * p + b2 * q + b3 * v
            out.append(y)
        return np.array(out, dtype=float).T.reshape(x.shape)
