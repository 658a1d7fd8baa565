"""Synthetic "measured" records: what a lab would log during a hybrid test whose real set-up differs from the
nominal model by a known effect (or none).

:func:`generate_record` co-simulates a study's nominal system with the effect injected
(:mod:`fmicpem.diagnosis.effects`), logs every channel of the study's ``[diagnosis]`` table and adds white
Gaussian measurement noise (:func:`channel_noise`).

Where the effects act in a record (the logged excitation is always the *commanded* value):

- ``chain:`` / ``connection:`` / ``component:`` effects act on the system (:meth:`Effects.apply`): they change
  what the substructures exchange or how the physical part behaves;
- ``input:COMP.VAR`` effects act between the commanded excitation and the FMU (the lab's excitation actuator):
  the FMU receives the effected signal, the logged excitation channel keeps the commanded one;
- ``output:COMP.VAR`` effects act on the logged value of that model signal only (a logging sensor).

Random realisations (signal loss, drift, noise artefacts) of a record are drawn from ``realisation_seed``
(default ``REALISATION_SEED_OFFSET + seed``, :func:`record_realisation`), deliberately not the study's
``settings.seed``: a diagnosis that re-simulates a random effect with the study's seed must not get the
record's realisation for free.
"""

from __future__ import annotations

import dataclasses
import math
import zlib
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from fmicpem.diagnosis.effects import Effects
from fmicpem.master import CoSimulation
from fmicpem.study import Study
from fmicpem.study.excitation import Excitation, ExcitationSum

REALISATION_SEED_OFFSET = 10_000  # realisation seed of a record = this + its noise seed (see module docstring)


class SyntheticError(ValueError):
    """A synthetic record cannot be made (one-line message naming the study file, channel or effect)."""


def _channels(study: Study) -> tuple[str, dict[str, str]]:
    """(time column, {logged column: model signal}) of the study's [diagnosis] table."""
    table = study.diagnosis or {}
    channels = table.get("channels")
    if not isinstance(channels, Mapping) or not channels:
        raise SyntheticError(f"{study.path}: [diagnosis.channels] is missing or empty (logged column = "
                             "\"component.variable\")")
    time_column = table.get("time", "time")
    if not isinstance(time_column, str) or time_column in channels:
        raise SyntheticError(f"{study.path}: [diagnosis] time = {time_column!r} must be a column name distinct "
                             "from the channels")
    for column, signal in channels.items():
        if not isinstance(signal, str) or signal.count(".") != 1:
            raise SyntheticError(f"{study.path}: channel '{column}' maps to {signal!r}, expected "
                                 "\"component.variable\"")
    return time_column, dict(channels)


def _grid_function(values: np.ndarray, dt: float) -> Callable[[np.ndarray], np.ndarray]:
    """tau(t) that returns ``values[k]`` at t = k dt (linear in between; the master asks only grid values)."""
    grid = np.arange(len(values)) * dt

    def excitation(t: np.ndarray) -> np.ndarray:
        return np.interp(np.asarray(t, dtype=float), grid, values)

    return excitation


def channel_noise(values: np.ndarray, noise: float, seed: int, column: str) -> np.ndarray:
    """White Gaussian measurement noise for the logged channel ``column``: standard deviation ``noise`` times
    the channel's RMS value sqrt(mean(values^2)) (in the channel's unit, static part included, as a sensor's
    noise scales with its range), drawn from (``seed``, crc32 of ``column``) so that channels are independent
    and a record is reproducible."""
    rms = float(np.sqrt(np.mean(np.square(values))))
    rng = np.random.default_rng([int(seed), zlib.crc32(column.encode())])
    return rng.standard_normal(len(values)) * noise * rms


def generate_record(study: Study, effects: Effects, path: Path | str, *,
                    excitation: Mapping[str, Excitation | ExcitationSum] | None = None, noise: float = 0.01,
                    seed: int = 0, duration: float | None = None, realisation_seed: int | None = None) -> Path:
    """Write a synthetic measured record of ``study`` with ``effects`` injected and return its path.

    study: a study with a ``[diagnosis]`` table (its nominal theta is simulated: ``study.artefact_system``);
    effects: the withheld effects (see the module docstring for where each place acts); path: the ``.csv`` (or
    ``.parquet``) to write; excitation: replaces the study's excitation ({"comp.input": tau}, in the input's
    unit); noise: measurement noise standard deviation as a fraction of each channel's RMS (0: exact); seed:
    seed of the measurement noise (and, through ``realisation_seed``, of the random artefacts); duration:
    record length T [s] (default the study's ``stop_time``; a multiple of dt); realisation_seed: seed of the
    random artefact realisations (default ``REALISATION_SEED_OFFSET + seed``).

    The file has the time column ``study.diagnosis["time"]`` [s] on the grid k dt and one column per logged
    channel of ``study.diagnosis["channels"]``, in the unit of its model signal. Raises SyntheticError (a
    one-line message) if a channel is neither excited, on a connection nor an output of its component, if an
    ``input:`` effect is not on an excited input, or if the run does not complete.
    """
    path = Path(path)
    if path.suffix not in (".csv", ".parquet"):
        raise SyntheticError(f"{path}: a record is written as .csv or .parquet")
    if not (noise >= 0 and math.isfinite(noise)):
        raise SyntheticError(f"{path}: noise must be a finite fraction >= 0, got {noise}")
    time_column, channels = _channels(study)
    excitation = dict(study.excitation if excitation is None else excitation)
    settings = study.settings
    if duration is not None:
        settings = dataclasses.replace(settings, t_end=float(duration))
    n_steps = settings.n_steps()
    dt = settings.dt
    t = np.arange(n_steps + 1) * dt

    for effect in effects.at("input"):
        if effect.target not in excitation:
            raise SyntheticError(f"effect at '{effect.location}': not an excited input of {study.path} "
                                 f"(excited: {', '.join(excitation) or 'none'})")
    commanded = {name: np.asarray(func(t), dtype=float) for name, func in excitation.items()}
    driven = {}
    for name, values in commanded.items():
        received = effects.channel("input", name, values, dt, record_realisation(seed, realisation_seed))
        driven[name] = excitation[name] if received is values else _grid_function(received, dt)

    system = effects.apply(study.artefact_system(study.nominal))
    ports = {f"{p[0]}.{p[1]}" for c in system.connections for p in (c.start, c.end)}
    _check_outputs(study, system, {c: s for c, s in channels.items() if s not in ports and s not in excitation})
    record = list(dict.fromkeys(list(settings.record) + [s for s in channels.values()
                                                         if s not in ports and s not in excitation]))
    settings = dataclasses.replace(settings, record=record, seed=record_realisation(seed, realisation_seed))
    try:
        run = CoSimulation(system, settings, driven).run()
    except (ValueError, KeyError, RuntimeError) as error:  # SystemDescriptionError, FMUError
        raise SyntheticError(f"{study.path}: cannot simulate the record: {error}") from None
    if run.status != "ok" or len(run.data) != len(t):
        raise SyntheticError(f"{study.path}: the run with {describe(effects)} is {run.status}: {run.message}")

    frame = pd.DataFrame({time_column: t})
    for column, signal in channels.items():
        values = commanded[signal] if signal in commanded else run[signal].astype(float)
        values = effects.channel("output", signal, values, dt, record_realisation(seed, realisation_seed))
        if noise > 0:
            values = values + channel_noise(values, noise, seed, column)
        frame[column] = values
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".csv":
        frame.to_csv(path, index=False, float_format="%.17g")
    else:
        frame.to_parquet(path, index=False)
    return path


def _check_outputs(study: Study, system, channels: dict[str, str]) -> None:
    """Every logged channel that is neither on a connection nor excited must be an output of its FMU."""
    from fmicpem.fmu.instance import read_description

    names = {c.name for c in system.components}
    for column, signal in channels.items():
        component, _, variable = signal.partition(".")
        if component not in names:
            raise SyntheticError(f"{study.path}: channel '{column}' = '{signal}': no component '{component}' "
                                 f"(components: {', '.join(sorted(names))})")
        outputs = {v.name for v in read_description(system.fmu_path(component)).modelVariables
                   if v.causality == "output"}
        if variable not in outputs:
            raise SyntheticError(f"{study.path}: channel '{column}' = '{signal}' is not an output of {component}, "
                                 "a connection port or an excited input")


def record_realisation(seed: int, realisation_seed: int | None = None) -> int:
    """The seed of a record's random realisations: ``realisation_seed``, by default
    ``REALISATION_SEED_OFFSET + seed`` (``seed``: the record's noise seed)."""
    return REALISATION_SEED_OFFSET + int(seed) if realisation_seed is None else int(realisation_seed)


def describe(effects: Effects) -> str:
    """``"delay at chain:actuator (duration=0.015) + ..."`` or ``"no effect"``."""
    return " + ".join(e.describe() for e in effects.items) or "no effect"
