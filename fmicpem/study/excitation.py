"""Exogenous excitation tau(t) of an FMU input (thesis Sec. 3.1.2), in the unit of that input; t in s.

=========  ================================================  ==========================================
kind       parameters (defaults)                             value
=========  ================================================  ==========================================
constant   value                                             value
step       value, time (0), initial (0)                      initial for t < time, value for t >= time
sine       amplitude, frequency [Hz], phase [rad] (0),        offset + amplitude sin(2 pi frequency t
           offset (0)                                        + phase)
csv        file, column, time_column ("time")                linear interpolation of the file's column,
                                                             first/last value held outside its range
=========  ================================================  ==========================================

A ``file`` is relative to ``base_dir`` (the study file's folder). The text form ``KIND:key=value,...`` (e.g.
``step:value=1``, ``sine:amplitude=2,frequency=0.1``) is parsed by :func:`parse_excitation`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

# kind: (required parameters, optional parameters with their defaults)
KINDS: dict[str, tuple[tuple[str, ...], dict[str, float | str]]] = {
    "constant": (("value",), {}),
    "step": (("value",), {"time": 0.0, "initial": 0.0}),
    "sine": (("amplitude", "frequency"), {"phase": 0.0, "offset": 0.0}),
    "csv": (("file", "column"), {"time_column": "time"}),
}
_TEXT = ("file", "column", "time_column")


@dataclass(frozen=True)
class Excitation:
    """tau(t) of one kind (a key of :data:`KINDS`); call it with the time grid [s]."""

    kind: str
    params: dict[str, float | str]
    samples: tuple[np.ndarray, np.ndarray] | None = field(default=None, compare=False, repr=False)

    def __call__(self, t: np.ndarray) -> np.ndarray:
        p, t = self.params, np.asarray(t, dtype=float)
        if self.kind == "constant":
            return np.full_like(t, p["value"])
        if self.kind == "step":
            return np.where(t >= p["time"], p["value"], p["initial"])
        if self.kind == "sine":
            return p["offset"] + p["amplitude"] * np.sin(2 * np.pi * p["frequency"] * t + p["phase"])
        return np.interp(t, *self.samples)


def make_excitation(kind: str, params: dict, base_dir: Path | str = ".") -> Excitation:
    """Check ``params`` against ``kind`` (defaults filled in) and load a CSV; ValueError naming the problem."""
    if kind not in KINDS:
        raise ValueError(f"unknown excitation kind '{kind}' (known: {', '.join(KINDS)})")
    required, optional = KINDS[kind]
    missing = [k for k in required if k not in params]
    unknown = [k for k in params if k not in required and k not in optional]
    problems = [f"{label} {', '.join(keys)}" for label, keys in (("missing", missing), ("unknown", unknown)) if keys]
    if problems:
        raise ValueError(f"{kind} excitation: {'; '.join(problems)}")
    full = {**optional, **params}
    for key, value in full.items():
        text = key in _TEXT
        if text != isinstance(value, str) or isinstance(value, bool):
            raise ValueError(f"{kind} excitation: {key} must be {'a string' if text else 'a number'}, got {value!r}")
    full = {k: v if k in _TEXT else float(v) for k, v in full.items()}
    return Excitation(kind, full, _samples(full, Path(base_dir)) if kind == "csv" else None)


def _samples(p: dict, base_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    path = base_dir / p["file"]
    try:
        frame = pd.read_csv(path)
    except (OSError, ValueError) as error:
        raise ValueError(f"csv excitation: cannot read {path}: {error}") from None
    for column in (p["time_column"], p["column"]):
        if column not in frame.columns:
            raise ValueError(f"csv excitation: {path} has no column '{column}' (columns: {', '.join(frame.columns)})")
    t, y = frame[p["time_column"]].to_numpy(float), frame[p["column"]].to_numpy(float)
    if len(t) < 1 or not np.all(np.diff(t) > 0) or not np.all(np.isfinite(y)):
        raise ValueError(f"csv excitation: {path}: times must increase and values be finite")
    return t, y


def parse_excitation(text: str, base_dir: Path | str = ".") -> Excitation:
    """``"step:value=1,time=2"`` -> a step of 1 at t = 2 s (numbers parsed as floats, file names kept)."""
    kind, _, rest = text.partition(":")
    params: dict[str, float | str] = {}
    for item in filter(None, (s.strip() for s in rest.split(","))):
        key, eq, value = item.partition("=")
        if not eq:
            raise ValueError(f"excitation '{text}': '{item}' is not KEY=VALUE")
        try:
            params[key.strip()] = value.strip() if key.strip() in _TEXT else float(value)
        except ValueError:
            raise ValueError(f"excitation '{text}': {key.strip()} = '{value}' is not a number") from None
    return make_excitation(kind.strip(), params, base_dir)
