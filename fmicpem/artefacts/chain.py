"""An artefact Delta_ij (thesis Eq. 3.4): a chain of elementary blocks on one connection between FMU ports."""

from __future__ import annotations

import hashlib
import operator
from collections.abc import Iterable

import numpy as np

from .base import Block
from .blocks import make_artefact
from .spec import ArtefactError, ArtefactSpec


def connection_key(connection: str) -> int:
    """A stable 64-bit hash of a connection name (independent of process and of PYTHONHASHSEED)."""
    return int.from_bytes(hashlib.blake2b(connection.encode("utf-8"), digest_size=8).digest(), "little")


class ArtefactChain:
    """Blocks applied in order (the output of one is the input of the next); no block is the identity (FIFO).

    Use per run: ``reset(dt, n_steps, seed, connection)``, then ``step(k, x)`` for ``k = 0, 1, ..., n_steps``
    with the sample ``x`` (shape ``(m,)``) of the sending port at ``t_k = k*dt``; it returns a new array, the
    value for the receiving port at ``t_k``. :meth:`step_values` does the same on lists of Python floats (the
    blocks compute on those; it spares the master loop the conversions). :meth:`run` processes a whole
    recorded series at once (offline replays), with the same results. Call ``step(0, y(0))`` first: it
    initialises the history (delay holds x_0 before t = 0; dynamic blocks start in equilibrium with x_0).

    Iterations: ``step(k, .)`` may be repeated, with or without ``set_state(get_state())`` before it; the
    result depends only on the inputs last given for steps ``0..k``. The state is the index of the last
    step processed (all other run-time data is indexed by step, see :mod:`fmicpem.artefacts.base`), so
    get_state/set_state cost nothing; a state can be restored as long as it is not later than the current
    one, and stepping must not skip indices.

    Randomness: block i draws its whole realisation from ``SeedSequence(seed, spawn_key=(key, i))`` with
    ``key = connection_key(connection)`` (signal loss from its children ``(key, i, 0)`` and ``(key, i, 1)``), so
    outputs are bitwise reproducible for the same seed, connection, chain and inputs, and independent of
    iterations and of the process that runs the chain. Every random process is a stream consumed in step
    order, so the realisation at step k does not depend on ``n_steps``: a run of n steps is a prefix of a run
    of more steps with the same seed. No block uses BLAS or libm for the values it computes, so the outputs
    are also the same on any CPU (see :mod:`fmicpem.artefacts.base`).

    A chain owns its blocks (they hold the run's arrays): do not share block objects between chains.
    """

    def __init__(self, blocks: Iterable[Block] = ()) -> None:
        self._blocks = tuple(blocks)
        self._n = -1  # n_steps of the current run; -1 before reset
        self._k = -1  # last step processed
        self._shape: tuple[int, ...] | None = None

    @classmethod
    def from_specs(cls, specs: Iterable[ArtefactSpec]) -> ArtefactChain:
        """Build a chain of fresh blocks from specifications (validated, see :func:`make_artefact`)."""
        return cls(make_artefact(spec) for spec in specs)

    @property
    def blocks(self) -> tuple[Block, ...]:
        """The blocks, in order of application."""
        return self._blocks

    def reset(self, dt: float, n_steps: int, seed: int, connection: str, width: int | None = None) -> None:
        """Start a run of ``n_steps`` synchronisation steps of ``dt`` [s] on the named connection.

        The realisations are drawn for the whole run when the signal width ``m`` is known: here if ``width``
        is given, otherwise at the first ``step(0, x)`` (``m = x.size``).
        """
        if not (np.isfinite(dt) and dt > 0):
            raise ArtefactError(f"artefact chain: dt must be positive and finite, got {dt!r}")
        if operator.index(n_steps) < 0 or operator.index(seed) < 0:
            raise ArtefactError(f"artefact chain: n_steps and seed must be >= 0, got {n_steps!r} and {seed!r}")
        key = connection_key(connection)
        self._seeds = [np.random.SeedSequence(seed, spawn_key=(key, i)) for i in range(len(self._blocks))]
        self._dt = float(dt)
        self._n = operator.index(n_steps)
        self._k = -1
        self._shape = None
        if width is not None:
            self._allocate((operator.index(width),))

    def _allocate(self, shape: tuple[int, ...]) -> None:
        if len(shape) != 1 or shape[0] < 1:
            raise ArtefactError(f"artefact chain: signals must have shape (m,) with m >= 1, got {shape}")
        for block, seq in zip(self._blocks, self._seeds):
            block.allocate(self._dt, self._n, shape[0], seq)
        self._shape = shape

    def _check(self, k: int, shape: tuple[int, ...]) -> None:
        if self._n < 0:
            raise ArtefactError("artefact chain: reset() must be called before step()")
        if not 0 <= k <= min(self._k + 1, self._n):
            raise ArtefactError(f"artefact chain: step {k} out of order, expected 0..{min(self._k + 1, self._n)}")
        if self._shape is None:
            self._allocate(shape)
        elif shape != self._shape:
            raise ArtefactError(f"artefact chain: input has shape {shape}, expected {self._shape}")

    def step(self, k: int, x: np.ndarray) -> np.ndarray:
        """Process the input sample ``x`` at grid index ``k``; return the output sample at ``t_k`` (a new array)."""
        x = np.asarray(x, dtype=float)
        if x.shape != self._shape:
            self._check(k, x.shape)
        return np.array(self.step_values(k, x.tolist()))

    def step_values(self, k: int, x: list[float]) -> list[float]:
        """:meth:`step` on the ``m`` values of the sample as a list of floats; returns a list (``x`` is not
        modified; a chain without blocks returns ``x`` itself)."""
        if not 0 <= k <= self._k + 1 or k > self._n or self._shape != (len(x),):
            self._check(k, (len(x),))
        self._k = k
        for block in self._blocks:
            x = block.step(k, x)
        return x

    def run(self, values: np.ndarray) -> np.ndarray:
        """The whole run at once, right after :meth:`reset`: ``values`` of shape (n_steps + 1, m) are the inputs
        of steps 0..n_steps; returns the outputs (same shape), bitwise those of :meth:`step` called for every
        row in order (each block's :meth:`~fmicpem.artefacts.base.Block.series`). For offline replays of
        recorded signals, where stepping row by row would cost more than the arithmetic."""
        values = np.asarray(values, dtype=float)
        if self._k != -1 or values.ndim != 2 or len(values) != self._n + 1:
            raise ArtefactError(f"artefact chain: run() needs a fresh reset() and {self._n + 1} rows, got "
                                f"shape {values.shape} after step {self._k}")
        self._check(0, values.shape[1:])
        for block in self._blocks:
            values = block.series(values)
        self._k = self._n
        return values

    def get_state(self) -> int:
        """An opaque snapshot (the last step processed, -1 before the first)."""
        return self._k

    def set_state(self, state: int) -> None:
        """Restore a snapshot taken during the current run, not later than the current state."""
        if not -1 <= operator.index(state) <= self._k:
            raise ArtefactError(f"artefact chain: cannot restore state {state!r}, current state is {self._k}")
        self._k = operator.index(state)
