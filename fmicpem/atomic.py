"""Atomic file writes: a file is written under a temporary name beside it and renamed into place, so that a
process killed while writing leaves the previous file (or none), never a truncated one that a resumed study
would trip on. The rename is atomic on one file system (``os.replace``)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` to write to; renamed to ``path`` when the block ends without an error,
    removed when it raises."""
    path = Path(path)
    partial = path.with_name(f".{path.name}.partial")
    try:
        yield partial
        os.replace(partial, path)
    finally:
        partial.unlink(missing_ok=True)


def write_text_atomic(path: str | Path, text: str) -> None:
    """``Path(path).write_text(text)``, atomically (:func:`atomic_path`)."""
    with atomic_path(path) as partial:
        partial.write_text(text)
