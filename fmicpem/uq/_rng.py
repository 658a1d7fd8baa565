"""Deterministic random streams: every draw of :mod:`fmicpem.uq` comes from ``numpy`` generators seeded by
the user's integer seed and a path of integer keys, so that one seed reproduces every number and separate
uses (population chunk 3, k-means of step 5, ...) never share a stream.
"""

from __future__ import annotations

import numpy as np


def rng(seed: int, *keys: int) -> np.random.Generator:
    """The generator of stream ``keys`` of ``seed``."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), *map(int, keys)]))


def child_seed(seed: int, *keys: int) -> int:
    """An integer seed derived from ``seed`` and ``keys`` (for objects that take an integer seed)."""
    return int(np.random.SeedSequence([int(seed), *map(int, keys)]).generate_state(1)[0])
