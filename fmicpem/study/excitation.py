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
chirp      amplitude, f1 [Hz], duration [s]; f0 [Hz] (0),    sum over the bands b (the second optional,
           phase [rad] (0), angle [deg] (0), angle_rate      amplitude_2 = 0): amplitude_b
           [deg/s] (0), axis ("none"); second band:          sin(psi_b(t) + phase_b) d_b(t), see below
           amplitude_2 (0), f0_2, f1_2, phase_2, angle_2,
           angle_rate_2 (all 0)
multisine  rms, f0 [Hz], f1 [Hz], period [s]; seed (0)       random-phase multisine, see below
=========  ================================================  ==========================================

multisine: equal-amplitude cosines at every multiple j / period of 1 / period in [f0, f1] (at least one),
phases uniform on [0, 2 pi) drawn from ``seed``, scaled to the root-mean-square value ``rms``; periodic with
``period``. A broadband record for identification (a different seed gives another realisation).

chirp: a linear frequency sweep, instantaneous frequency f_b(t) = f0_b + (f1_b - f0_b) t / duration for
t <= duration and f1_b after, i.e. psi_b(t) = 2 pi (f0_b t + (f1_b - f0_b) t^2 / (2 duration)) up to
t = duration; with f0 = 0 and phase = 0 it starts at 0 with zero slope. It is the force of a load whose
direction, an angle from the vertical (+z) towards +x as the CableSegment's ``top_angle``, turns at a constant
rate, angle_b(t) = angle_b + angle_rate_b t; ``axis`` picks the component: "x" (d = sin angle), "z"
(d = cos angle) or "none" (d = 1, a scalar sweep, angles unused). The two bands share duration and axis; two
entries (x and z) with the same parameters make one vector load, e.g. the characteristic load tau(t) of
thesis Sec. 4.1.3 (low-frequency band along the static top direction, wave-frequency band turning).

Several excitations of one input add up: :func:`add_up` turns the study file's ``[[excitation]]`` entries,
in file order, into one function per input, an :class:`ExcitationSum` where an input is named more than once
(e.g. a static offset ``constant`` plus a ``chirp``, or two sweeps in different bands); its value is the sum of
the entries' values, in the input's unit.

A ``file`` is relative to ``base_dir`` (the study file's folder). The text form ``KIND:key=value,...`` (e.g.
``step:value=1``, ``sine:amplitude=2,frequency=0.1``) is parsed by :func:`parse_excitation`.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np
import pandas as pd

# kind: (required parameters, optional parameters with their defaults)
KINDS: dict[str, tuple[tuple[str, ...], dict[str, float | str]]] = {
    "constant": (("value",), {}),
    "step": (("value",), {"time": 0.0, "initial": 0.0}),
    "sine": (("amplitude", "frequency"), {"phase": 0.0, "offset": 0.0}),
    "csv": (("file", "column"), {"time_column": "time"}),
    "chirp": (("amplitude", "f1", "duration"),
              {"f0": 0.0, "phase": 0.0, "angle": 0.0, "angle_rate": 0.0, "axis": "none", "amplitude_2": 0.0,
               "f0_2": 0.0, "f1_2": 0.0, "phase_2": 0.0, "angle_2": 0.0, "angle_rate_2": 0.0}),
    "multisine": (("rms", "f0", "f1", "period"), {"seed": 0.0}),
}
_TEXT = ("file", "column", "time_column", "axis")
AXES = ("none", "x", "z")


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
        if self.kind == "chirp":
            return sum(p["amplitude" + b] * np.sin(sweep_phase(t, p["f0" + b], p["f1" + b], p["duration"])
                                                   + p["phase" + b])
                       * _direction(p["axis"], p["angle" + b] + p["angle_rate" + b] * t) for b in ("", "_2"))
        if self.kind == "multisine":
            return multisine(t, p["rms"], p["f0"], p["f1"], p["period"], int(p["seed"]))
        return np.interp(t, *self.samples)


@dataclass(frozen=True)
class ExcitationSum:
    """tau(t) = the sum of ``terms``' values (repeated entries on one input, in file order); t in s."""

    terms: tuple[Excitation, ...]
    kind: ClassVar[str] = "sum"

    def __call__(self, t: np.ndarray) -> np.ndarray:
        total = self.terms[0](t)
        for term in self.terms[1:]:
            total = total + term(t)
        return total


def add_up(entries: Iterable[tuple[str, Excitation]]) -> dict[str, Excitation | ExcitationSum]:
    """``{input: tau}`` of ``(input, excitation)`` pairs: an input named once keeps its excitation, an input
    named several times gets the :class:`ExcitationSum` of its entries (in the order given)."""
    grouped: dict[str, list[Excitation]] = {}
    for port, excitation in entries:
        grouped.setdefault(port, []).append(excitation)
    return {port: terms[0] if len(terms) == 1 else ExcitationSum(tuple(terms)) for port, terms in grouped.items()}


def multisine(t: np.ndarray, rms: float, f0: float, f1: float, period: float, seed: int) -> np.ndarray:
    """Random-phase multisine (see the module docstring) at the times ``t`` [s]."""
    lines = np.arange(max(1, int(np.ceil(f0 * period - 1e-9))), int(np.floor(f1 * period + 1e-9)) + 1)
    phases = np.random.default_rng(seed).uniform(0.0, 2 * np.pi, len(lines))
    frequencies = 2 * np.pi * lines / period
    total = np.zeros_like(t)
    for w, phase in zip(frequencies, phases):
        total += np.cos(w * t + phase)
    return total * rms / np.sqrt(len(lines) / 2)


def sweep_phase(t: np.ndarray, f0: float, f1: float, duration: float) -> np.ndarray:
    """Phase [rad] of a linear sweep from f0 to f1 [Hz] over [0, duration] [s], continued at f1 afterwards."""
    head = np.minimum(t, duration)
    return 2 * np.pi * (f0 * head + (f1 - f0) * head ** 2 / (2 * duration) + f1 * np.maximum(t - duration, 0.0))


def _direction(axis: str, angle: np.ndarray) -> np.ndarray | float:
    """Component ``axis`` of the unit vector at ``angle`` [deg] from +z towards +x (1 for "none")."""
    if axis == "none":
        return 1.0
    return np.sin(np.radians(angle)) if axis == "x" else np.cos(np.radians(angle))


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
    if kind == "chirp":
        _check_chirp(full)
    if kind == "multisine" and not (full["period"] > 0 and 0 <= full["f0"] <= full["f1"]
                                    and full["f1"] * full["period"] >= max(1.0, full["f0"] * full["period"])):
        raise ValueError("multisine excitation: needs period > 0 and 0 <= f0 <= f1 with a multiple of 1/period "
                         f"in [f0, f1], got f0 = {full['f0']}, f1 = {full['f1']}, period = {full['period']}")
    return Excitation(kind, full, _samples(full, Path(base_dir)) if kind == "csv" else None)


def _check_chirp(p: dict) -> None:
    if p["axis"] not in AXES:
        raise ValueError(f"chirp excitation: axis must be one of {', '.join(AXES)}, got {p['axis']!r}")
    if not p["duration"] > 0:
        raise ValueError(f"chirp excitation: duration must be > 0, got {p['duration']}")
    negative = [k for k in ("f0", "f1", "f0_2", "f1_2") if p[k] < 0]
    if negative:
        raise ValueError(f"chirp excitation: {', '.join(negative)} must be >= 0")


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
