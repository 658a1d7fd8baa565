"""Synthetic "measured" records with a withheld effect, the validation suite of the diagnosis, and its scoring.

A synthetic record is what a lab would log during a hybrid test whose real set-up differs from the nominal
model by a known effect (or none): :func:`generate_record` co-simulates a study's nominal system with the
effect injected (:mod:`fmicpem.diagnosis.effects`), logs every channel of the study's ``[diagnosis]`` table and
adds white Gaussian measurement noise. The diagnosis sees only the nominal model and the records; the
injected effect is kept back to score it (:func:`score_case`). :data:`CASES` is the issue's list on the coupled
oscillators (``models/oscillator/diagnose.toml``) and on active truncation at alpha = 0.8
(``models/active_truncation/diagnose_alpha_0.8.toml``); :func:`run_suite` diagnoses every case at the given
noise levels and compares the totals with the issue's targets (:data:`TARGETS`).

Where the effects act in a record (the logged excitation is always the *commanded* value):

- ``chain:`` / ``connection:`` / ``component:`` effects act on the system (:meth:`Effects.apply`): they change
  what the substructures exchange or how the physical part behaves;
- ``input:COMP.VAR`` effects act between the commanded excitation and the FMU (the lab's excitation actuator):
  the FMU receives the effected signal, the logged excitation channel keeps the commanded one;
- ``output:COMP.VAR`` effects act on the logged value of that model signal only (a logging sensor).

Random realisations (signal loss, drift, noise artefacts) of a record are drawn from ``realisation_seed``
(default ``REALISATION_SEED_OFFSET + seed``), deliberately not the study's ``settings.seed``: a diagnosis that
re-simulates a random effect with the study's seed must not get the record's realisation for free.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import time
import zlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from fmicpem.atomic import write_text_atomic
from fmicpem.diagnosis.effects import Effect, Effects
from fmicpem.diagnosis.events import drift_rate_bias
from fmicpem.master import CoSimulation
from fmicpem.study import Study, load_study
from fmicpem.study.excitation import Excitation, ExcitationSum, make_excitation

REPO = Path(__file__).resolve().parents[2]
OSCILLATOR = REPO / "models" / "oscillator" / "diagnose.toml"
ACTIVE_TRUNCATION = REPO / "models" / "active_truncation" / "diagnose_alpha_0.8.toml"
REALISATION_SEED_OFFSET = 10_000  # realisation seed of a record = this + its noise seed (see module docstring)


class SyntheticError(ValueError):
    """A synthetic record cannot be made (one-line message naming the study file, channel or effect)."""


# ---------------------------------------------------------------------------------------------------- generator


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
        received = effects.channel("input", name, values, dt, _realisation(seed, realisation_seed))
        driven[name] = excitation[name] if received is values else _grid_function(received, dt)

    system = effects.apply(study.artefact_system(study.nominal))
    ports = {f"{p[0]}.{p[1]}" for c in system.connections for p in (c.start, c.end)}
    _check_outputs(study, system, {c: s for c, s in channels.items() if s not in ports and s not in excitation})
    record = list(dict.fromkeys(list(settings.record) + [s for s in channels.values()
                                                         if s not in ports and s not in excitation]))
    settings = dataclasses.replace(settings, record=record, seed=_realisation(seed, realisation_seed))
    try:
        run = CoSimulation(system, settings, driven).run()
    except (ValueError, KeyError, RuntimeError) as error:  # SystemDescriptionError, FMUError
        raise SyntheticError(f"{study.path}: cannot simulate the record: {error}") from None
    if run.status != "ok" or len(run.data) != len(t):
        raise SyntheticError(f"{study.path}: the run with {describe(effects)} is {run.status}: {run.message}")

    frame = pd.DataFrame({time_column: t})
    for column, signal in channels.items():
        values = commanded[signal] if signal in commanded else run[signal].astype(float)
        values = effects.channel("output", signal, values, dt, _realisation(seed, realisation_seed))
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


def _realisation(seed: int, realisation_seed: int | None) -> int:
    return REALISATION_SEED_OFFSET + int(seed) if realisation_seed is None else int(realisation_seed)


def describe(effects: Effects) -> str:
    """``"delay at chain:actuator (duration=0.015) + ..."`` or ``"no effect"``."""
    return " + ".join(e.describe() for e in effects.items) or "no effect"


# -------------------------------------------------------------------------------------------------------- cases


@dataclass(frozen=True)
class Variant:
    """A variant of the study's excitation: every multisine (also a term of a sum of entries on one input) gets
    its seed + ``seed_offset`` and its rms times ``scale`` (other kinds are kept). The calibration record uses
    one variant, the validation record another (a new realisation of the broadband load at another amplitude)."""

    seed_offset: int = 0
    scale: float = 1.0

    def excitation(self, study: Study) -> dict[str, Excitation | ExcitationSum]:
        """{"comp.input": tau} of ``study`` changed as described above."""
        return {name: self._vary(exc) for name, exc in study.excitation.items()}

    def _vary(self, exc: Excitation | ExcitationSum) -> Excitation | ExcitationSum:
        if exc.kind == "sum":
            return ExcitationSum(tuple(self._vary(term) for term in exc.terms))
        if exc.kind != "multisine":
            return exc
        params = dict(exc.params, seed=float(int(exc.params["seed"]) + self.seed_offset),
                      rms=float(exc.params["rms"]) * self.scale)
        return make_excitation("multisine", params)


@dataclass(frozen=True)
class SyntheticCase:
    """One case of the suite: ``effects`` (withheld from the diagnosis) injected into the nominal model of the
    study file ``study``; records made with the excitation variants ``calibration`` and ``validation``, noise
    ``noise`` (fraction of each channel's RMS; :func:`run_suite` overrides it per noise level) and noise seed
    ``seed`` (the validation record uses ``seed + 1``). ``why``: why these magnitudes (visible above 1 % noise,
    within what a lab sees). An empty ``effects`` is the null case."""

    name: str
    study: Path
    effects: Effects
    why: str = ""
    calibration: Variant = Variant()
    validation: Variant = Variant(seed_offset=100, scale=1.5)
    noise: float = 0.01
    seed: int = 0
    duration: float | None = None

    @property
    def null(self) -> bool:
        """True for the case without an effect (the diagnosis must not flag a gap)."""
        return not self.effects.items

    @property
    def system(self) -> str:
        """Short name of the system (the study file's folder: "oscillator", "active_truncation")."""
        return Path(self.study).parent.name

    def stem(self, noise: float | None = None) -> str:
        """Start of the names of this case's files at ``noise`` (default its own): records, kept results."""
        return f"{self.system}_{self.name}_noise{self.noise if noise is None else noise:g}"

    def record_paths(self, folder: Path | str, noise: float | None = None) -> tuple[Path, Path]:
        """Where :meth:`records` writes the calibration and validation records in ``folder``."""
        stem = self.stem(noise)
        return Path(folder) / f"{stem}_calibration.csv", Path(folder) / f"{stem}_validation.csv"

    def records(self, folder: Path | str, noise: float | None = None) -> tuple[Path, Path]:
        """Write the calibration and validation records of this case into ``folder`` (named after the case
        and the noise level, :meth:`record_paths`) and return their paths."""
        study = _study(str(self.study))
        noise = self.noise if noise is None else noise
        calibration_path, validation_path = self.record_paths(folder, noise)
        calibration = generate_record(study, self.effects, calibration_path,
                                      excitation=self.calibration.excitation(study), noise=noise, seed=self.seed,
                                      duration=self.duration)
        validation = generate_record(study, self.effects, validation_path,
                                     excitation=self.validation.excitation(study), noise=noise,
                                     seed=self.seed + 1, duration=self.duration)
        return calibration, validation


@functools.lru_cache(maxsize=8)
def _study(path: str) -> Study:
    return load_study(path)


def _case(system: Path, name: str, why: str, *effects: Effect, **options) -> SyntheticCase:
    return SyntheticCase(name, system, Effects(list(effects)), why, **options)


_OSC_DELAY = Effect("delay", "chain:actuator", {"duration": 0.015})
_OSC_SENSOR_GAIN = Effect("gain", "chain:sensor", {"factor": 1.05})

OSCILLATOR_CASES: list[SyntheticCase] = [
    _case(OSCILLATOR, "actuator_delay",
          "15 ms: within the thesis's tau_a ~ U(0, 20 ms); three logging steps, so the shift between the velocity "
          "command and the actuator velocity is resolved, and it changes the damping of the lightly damped "
          "coupled modes (zeta ~ 1 %) enough to show in V2 well above 1 % noise.",
          _OSC_DELAY),
    _case(OSCILLATOR, "actuator_lag",
          "first-order lag, time constant 25 ms (a servo loop with a 6.4 Hz bandwidth): about the phase lag of "
          "the delay case at the coupled modes (0.1, 0.26 Hz), gamma^2 ~ 5e-2 on the interface channels; its "
          "amplitude roll-off (1.2 % at 1 Hz) separates it from a delay only through the command -> actuator "
          "velocity pair, many times above 1 % noise over 12000 samples.",
          Effect("first_order", "chain:actuator", {"time_constant": 0.025})),
    _case(OSCILLATOR, "actuator_second_order",
          "second-order actuator dynamics, natural frequency 18.85 rad/s (3 Hz), damping ratio 0.3 (a lightly "
          "damped loaded servo-hydraulic actuator): equivalent delay 2 zeta / omega_n = 32 ms at low frequency "
          "and a 10 % resonant amplification at the excitation's 1 Hz top, which a lag cannot produce.",
          Effect("second_order", "chain:actuator", {"natural_frequency": 18.85, "damping_ratio": 0.3})),
    _case(OSCILLATOR, "actuator_signal_loss",
          "signal loss of the velocity command: a loss starts at 0.5 % of the 5 ms steps (once a second) and lasts "
          "100 ms on average (rate 10 1/s), the thesis's Sec. 4.3.2 case (1 % per 10 ms step, 0.1 s) at the "
          "oscillator's dt; the actuator holds its last command (frozen ~10 % of the time, gamma^2 ~ 4e-3 on the "
          "actuator velocity against 1e-4 for 1 % noise).",
          Effect("signal_loss", "chain:actuator", {"probability": 0.005, "rate": 10.0})),
    _case(OSCILLATOR, "sensor_gain",
          "force-sensor calibration error of +5 %: ten times the thesis's sigma of alpha_s (0.5 %), the size of a "
          "wrong calibration constant rather than of its uncertainty, so that it stands out of 1 % noise.",
          _OSC_SENSOR_GAIN),
    _case(OSCILLATOR, "sensor_drift",
          "force-sensor bias drift: first-order Markov process, rate 0.2 1/s (correlation time 5 s, 12 per "
          "record), stationary std 0.1 N (7.5 % of the force reading's RMS of 1.3 N: a thermal drift).",
          Effect("drift", "chain:sensor", {"rate": 0.2, "std": 0.1})),
    _case(OSCILLATOR, "sensor_quantisation",
          "force-sensor quantisation with a 0.2 N resolution (1/6.6 of the reading's RMS of 1.3 N, a 7-bit "
          "converter on a +-12 N range): its error (0.2 / sqrt(12) = 0.058 N RMS, 4.4 % of the RMS) is four "
          "times the 1 % measurement noise.",
          Effect("quantisation", "chain:sensor", {"resolution": 0.2})),
    _case(OSCILLATOR, "stiffness_mismatch",
          "physical stiffness k of Sigma_2 8 % above the model (1.08 N/m against 1.0, a spring's tolerance): the "
          "coupled eigenfrequencies shift by up to 3 %, several half-power bandwidths of the lightly damped "
          "(zeta ~ 1 %) resonances, gamma^2 ~ 0.27 on the interface channels.",
          Effect("parameter", "component:Sigma2", {"k": 1.08})),
    _case(OSCILLATOR, "damping_mismatch",
          "physical damping c of Sigma_2 2.5 times the model (0.05 N s/m against 0.02): friction in a physical "
          "rig is rarely known better than a factor 2, and with zeta ~ 1 % it changes the resonant response.",
          Effect("parameter", "component:Sigma2", {"c": 0.05})),
    _case(OSCILLATOR, "delay_and_sensor_gain",
          "the actuator delay and the sensor gain cases together (15 ms, +5 %): two effects on different "
          "interfaces that a greedy search must both find.",
          _OSC_DELAY, _OSC_SENSOR_GAIN),
    _case(OSCILLATOR, "null", "no effect: the records differ from the nominal model by measurement noise only."),
]

_AT_DELAY = Effect("delay", "chain:actuator", {"duration": 0.025})
_AT_SENSOR_GAIN = Effect("gain", "chain:sensor", {"factor": 0.97})

ACTIVE_TRUNCATION_CASES: list[SyntheticCase] = [
    _case(ACTIVE_TRUNCATION, "actuator_delay",
          "25 ms on the actuated velocity (vx, vz): half of thesis Table 5.1's U(0, 5 dt) range; 2.5 logging "
          "steps at dt = 10 ms, not an integer multiple (exact multiples destabilise the cut cable, "
          "docs/active_truncation.md).",
          _AT_DELAY),
    _case(ACTIVE_TRUNCATION, "actuator_lag",
          "first-order lag of the actuator, time constant 50 ms (a 3 Hz servo loop at full scale): about the "
          "phase lag of the delay case at the excitation's 0.2 Hz top, with a roll-off at the axial modes.",
          Effect("first_order", "chain:actuator", {"time_constant": 0.05})),
    _case(ACTIVE_TRUNCATION, "actuator_second_order",
          "second-order actuator dynamics, natural frequency 12.57 rad/s (2 Hz), damping ratio 0.6: phase lag "
          "of ~6 deg at 0.2 Hz and ~12 deg at the first axial mode (0.41 Hz).",
          Effect("second_order", "chain:actuator", {"natural_frequency": 12.566, "damping_ratio": 0.6})),
    _case(ACTIVE_TRUNCATION, "actuator_signal_loss",
          "loss of the velocity command at 1 % of the 10 ms steps, mean duration 50 ms (rate 20 1/s): inside "
          "Table 5.1's ranges in the per-step reading (docs/active_truncation.md).",
          Effect("signal_loss", "chain:actuator", {"probability": 0.01, "rate": 20.0})),
    _case(ACTIVE_TRUNCATION, "sensor_gain",
          "-3 % calibration error of both force components (two sigma of Table 5.1's N(1, 0.015)); on the "
          "2.5 MN static tension it is a 75 kN offset of the truncation force.",
          _AT_SENSOR_GAIN),
    _case(ACTIVE_TRUNCATION, "sensor_drift",
          "bias drift of the force readings: rate 0.1 1/s (10 s correlation), stationary std 20 kN per "
          "component (about two sigma of Table 5.1's bias, 10.8 kN, now wandering).",
          Effect("drift", "chain:sensor", {"rate": 0.1, "std": 20000.0})),
    _case(ACTIVE_TRUNCATION, "sensor_quantisation",
          "quantisation of the logged horizontal force reading to 100 kN (an 8-bit logger on a +-12.8 MN range); "
          "error 100 / sqrt(12) = 29 kN RMS against 19 kN of 1 % noise. It is on the logging channel "
          "(output:Sigma1.fx_top), not in the loop: any quantisation in the sensor or actuator chain of the cut "
          "cable (tried 1 kN to 20 kN, and 0.01 m/s on the velocity) makes the Broyden-Newton coupling "
          "iterations diverge (a discontinuous fixed-point map), and the run fails within 1.3 s.",
          Effect("quantisation", "output:Sigma1.fx_top", {"resolution": 100000.0})),
    _case(ACTIVE_TRUNCATION, "axial_stiffness_mismatch",
          "Young's modulus of the physical segment 20 % above the model (polyester stiffness depends on load "
          "history and mean tension by that much): shifts the axial eigenfrequencies by ~10 %.",
          Effect("parameter", "component:Sigma2", {"youngs_modulus": 1.0216e10})),
    _case(ACTIVE_TRUNCATION, "drag_mismatch",
          "normal drag coefficient of the physical segment 1.2 against the model's 1.6 (-25 %; C_d of a rope is "
          "uncertain by that much with the Reynolds number and roughness).",
          Effect("parameter", "component:Sigma2", {"drag_coefficient": 1.2})),
    _case(ACTIVE_TRUNCATION, "delay_and_sensor_gain",
          "the actuator delay and the sensor gain cases together (25 ms, -3 %).",
          _AT_DELAY, _AT_SENSOR_GAIN),
    _case(ACTIVE_TRUNCATION, "null", "no effect: the records differ from the nominal model by measurement noise only."),
]

CASES: list[SyntheticCase] = OSCILLATOR_CASES + ACTIVE_TRUNCATION_CASES
"""Every case of the suite (oscillators first, then active truncation at alpha = 0.8)."""


def case(name: str, system: str = "oscillator") -> SyntheticCase:
    """The case of :data:`CASES` called ``name`` on ``system`` ("oscillator" or "active_truncation")."""
    for c in CASES:
        if c.name == name and c.system == system:
            return c
    raise KeyError(f"no synthetic case '{name}' on {system} (cases: "
                   f"{', '.join(c.name for c in CASES if c.system == system)})")


# ------------------------------------------------------------------------------------------------------ scoring

TARGETS: dict[str, float] = {
    "effect_ok": 0.90,       # top-1 effect right, fraction of the cases with an effect
    "location_ok": 0.95,     # location right, fraction of the cases with an effect
    "parameter_ok": 1.0,     # every found effect's parameter error within PARAMETER_TOLERANCE (all cases)
    "gap_ok": 1.0,           # validation gap reduced by >= GAP_FRACTION of the true effect's (all cases)
    "null_ok": 1.0,          # the null case not flagged
}
"""The issue's targets for the suite's totals (fractions of the cases that pass each check)."""

GAP_FRACTION = 0.8  # the diagnosis must reach this fraction of the true effect's validation gap reduction


def parameter_tolerance(noise: float) -> float:
    """Largest relative parameter error a case may have: 10 % without noise, 20 % with it."""
    return 0.10 if noise == 0 else 0.20

# No-effect values of artefact parameters: a parameter error is measured against the deviation from them
# (a +5 % gain fitted as +4.5 % has a 10 % error, not 0.5 %); parameters without a finite identity value
# (natural frequency, damping ratio, rates) are measured against their true value.
IDENTITY: dict[tuple[str, str], float] = {
    ("gain", "factor"): 1.0, ("bias", "value"): 0.0, ("delay", "duration"): 0.0, ("noise", "variance"): 0.0,
    ("first_order", "time_constant"): 0.0, ("quantisation", "resolution"): 0.0, ("zoh", "period"): 0.0,
    ("signal_loss", "probability"): 0.0, ("drift", "std"): 0.0,
}


def _parameter_name(name: str, location: str) -> str:
    """"Sigma2.k" or "k" at "component:Sigma2" -> "k"."""
    prefix = location.partition(":")[2] + "."
    return name[len(prefix):] if name.startswith(prefix) else name


def _key(kind: str, location: str, names: Sequence[str] = ()) -> tuple[str, str]:
    """(effect, location) of a true or diagnosed effect; a parameter change is named by its parameters
    ("parameter:k"), so that a stiffness change is not the right effect for a damping mismatch."""
    if kind == "parameter":
        kind = "parameter:" + ",".join(sorted(_parameter_name(n, location) for n in names))
    return kind, location


def _true_keys(case: SyntheticCase) -> list[tuple[str, str]]:
    return [_key(e.kind, e.location, list(e.params)) for e in case.effects.items]


def _found_keys(items: Sequence[Mapping]) -> list[tuple[str, str]]:
    return [_key(str(i.get("effect")), str(i.get("location")), list(i.get("parameters") or {})) for i in items]


def _label(kind: str, location: str) -> str:
    return f"{kind} at {location}"


@functools.lru_cache(maxsize=64)
def _fmu_default(study_path: str, component: str, variable: str) -> float | None:
    from fmicpem.fmu.instance import read_description

    study = _study(study_path)
    value = study.system.component(component).parameters.get(variable)
    if isinstance(value, (int, float)):
        return float(value)
    for v in read_description(study.system.fmu_path(component)).modelVariables:
        if v.name == variable and v.start is not None:
            return float(v.start)
    return None


def _reference(case: SyntheticCase, effect: Effect, name: str, true: float) -> float:
    """The scale of the parameter error of ``name``: |true - no-effect value| (or |true| without one)."""
    if effect.kind == "parameter":
        identity = _fmu_default(str(case.study), effect.target, name)
    else:
        identity = IDENTITY.get((effect.kind, name))
    scale = abs(true - identity) if identity is not None else abs(true)
    return scale if scale > 0 else max(abs(true), 1e-300)


def _reduction(values: object) -> float:
    """The mean of a {record: reduction} mapping, or a number; NaN if absent."""
    if isinstance(values, Mapping):
        numbers = [float(v) for v in values.values() if v is not None]
        return float(np.mean(numbers)) if numbers else math.nan
    return math.nan if values is None else float(values)


def _diagnosed(case: SyntheticCase, selected: Sequence[Mapping], truth: Mapping[tuple[str, str], Mapping[str, float]]
               ) -> Iterator[tuple[Effect, str, float, Mapping | float | None]]:
    """Per parameter of each true effect of ``case`` (its parameters, or those in ``truth`` for the effects it
    names): (the effect, the parameter's name, its true value, the diagnosed entry of the ``selected`` effect
    that matches it, {"value", "low", "high"} or a number; None when the effect or the parameter was not
    found)."""
    found = _found_keys(selected)
    for effect, key in zip(case.effects.items, _true_keys(case)):
        match = next((item for item, k in zip(selected, found) if k == key), None)
        fitted = {} if match is None else {_parameter_name(n, effect.location): v
                                           for n, v in (match.get("parameters") or {}).items()}
        for name, true in truth.get(key, effect.params).items():
            yield effect, name, float(true), fitted.get(name)


def _largest_error(case: SyntheticCase, selected: Sequence[Mapping],
                   truth: Mapping[tuple[str, str], Mapping[str, float]]) -> float:
    """The largest relative parameter error of the diagnosed ``selected`` effects against the true effects of
    ``case`` (their parameters, or those in ``truth`` for the effects it names); NaN if one was not found."""
    errors = []
    for effect, name, true, entry in _diagnosed(case, selected, truth):
        value = entry.get("value") if isinstance(entry, Mapping) else entry
        errors.append(math.nan if value is None else abs(float(value) - true) / _reference(case, effect, name, true))
    return math.nan if any(math.isnan(e) for e in errors) else max(errors)


def _within_intervals(case: SyntheticCase, selected: Sequence[Mapping]) -> bool | None:
    """Whether every true parameter of ``case`` lies within the 95 % interval the diagnosis reports for it;
    None when an effect, a parameter or an interval is missing (a candidate reported without intervals)."""
    held = []
    for _, _, true, entry in _diagnosed(case, selected, {}):
        low, high = (entry.get("low"), entry.get("high")) if isinstance(entry, Mapping) else (None, None)
        if low is None or high is None or not (math.isfinite(low) and math.isfinite(high)):
            return None
        held.append(low <= true <= high)
    return all(held) if held else None


def score_case(case: SyntheticCase, diagnosis: Mapping, true_gap: Mapping,
               realised: Mapping[tuple[str, str], Mapping[str, float]] | None = None) -> dict:
    """Score one diagnosis of ``case`` against the withheld effects.

    diagnosis: the summary of :func:`fmicpem.diagnosis.engine.diagnose` (uses "significant", "verdict",
    "selected" [{"effect", "location", "parameters": {name: {"value", ...}}}], "ambiguous"
    [{"candidates": ["KIND at LOCATION", ...]}] and "gap_reduction": {"validation": {record: fraction}});
    true_gap: what the true effects achieve, {"validation": fraction of the validation gap removed,
    "calibration": ...} (:func:`true_gap`).

    Returns a row: ``effect_ok`` (the first len(effects) selected effects are the injected kinds, a parameter
    change naming the right parameter), ``location_ok`` (their locations are right), ``ambiguous_ok``
    (effects right, or each true effect not found was reported as indistinguishable from one chosen instead),
    ``parameter_error`` (largest relative error of the true effects' parameters, against the deviation from
    the no-effect value, see :data:`IDENTITY`; NaN when the effect was not found), ``parameter_ok``,
    ``realised_error`` (the same with a random effect's parameters replaced by what its realisation holds,
    ``realised``: :func:`realised_parameters`; the diagnosis's own share of the error, reported beside
    ``parameter_error``, which alone decides ``parameter_ok``), ``interval_ok`` (every true parameter within
    the 95 % interval the diagnosis reports for it; None without intervals; reported, not a target),
    ``gap_reduction`` / ``true_gap_reduction`` (validation), ``gap_ratio`` and ``gap_ok`` (at least
    :data:`GAP_FRACTION` of the true reduction; if the true effect does not reduce the gap, no worse than
    it), ``null_ok`` (null case: not flagged). Checks that do not apply are None.
    """
    selected = list(diagnosis.get("selected") or [])
    significant = bool(diagnosis.get("significant"))
    true_keys = _true_keys(case)
    found = _found_keys(selected)
    row: dict = {
        "system": case.system, "case": case.name, "noise": case.noise,
        "injected": describe(case.effects),
        "found": " + ".join(_label(*k) for k in found) or "-",
        "significant": significant, "verdict": str(diagnosis.get("verdict", "")),
        "effect_ok": None, "location_ok": None, "ambiguous_ok": None, "parameter_error": math.nan,
        "realised_error": math.nan, "parameter_ok": None, "interval_ok": None, "gap_reduction": math.nan,
        "true_gap_reduction": math.nan,
        "gap_ratio": math.nan, "gap_ok": None, "null_ok": None, "extra_effects": max(0, len(found) - len(true_keys)),
    }
    if case.null:
        row["null_ok"] = not significant
        return row
    head = found[:len(true_keys)]
    row["effect_ok"] = sorted(k for k, _ in head) == sorted(k for k, _ in true_keys)
    row["location_ok"] = sorted(loc for _, loc in head) == sorted(loc for _, loc in true_keys)
    ambiguous = [set(a.get("candidates", [])) for a in diagnosis.get("ambiguous") or []]

    def said(true: tuple[str, str], other: tuple[str, str]) -> bool:  # reported as indistinguishable
        labels = {_label(true[0].partition(":")[0], true[1]), _label(other[0].partition(":")[0], other[1])}
        return any(labels <= a for a in ambiguous)

    missing, extra = [k for k in true_keys if k not in head], [k for k in head if k not in true_keys]
    row["ambiguous_ok"] = row["effect_ok"] or (bool(missing) and len(missing) == len(extra) and all(
        any(said(t, f) for f in extra) for t in missing))

    row["parameter_error"] = _largest_error(case, selected, {})
    row["realised_error"] = _largest_error(case, selected, realised or {})
    row["parameter_ok"] = (not math.isnan(row["parameter_error"])
                           and row["parameter_error"] <= parameter_tolerance(case.noise))
    row["interval_ok"] = _within_intervals(case, selected)

    reduction = _reduction((diagnosis.get("gap_reduction") or {}).get("validation")) if significant else 0.0
    true_reduction = _reduction(true_gap.get("validation"))
    row["gap_reduction"], row["true_gap_reduction"] = reduction, true_reduction
    if not math.isnan(true_reduction):
        if true_reduction > 0:
            row["gap_ratio"] = reduction / true_reduction
            row["gap_ok"] = bool(reduction >= GAP_FRACTION * true_reduction)
        else:
            row["gap_ok"] = bool(reduction >= true_reduction)
    return row


def true_gap(case: SyntheticCase, calibration: Path, validation: Path) -> dict:
    """What the injected effects achieve: {"calibration" | "validation": fraction of the gap (mean gamma^2 of
    the compared signals, :func:`fmicpem.diagnosis.engine.gap_with`) removed by the model with the true
    effects, "before" / "after": the totals on the validation record}. Random effects are simulated with the
    study's seed, not the record's realisation, so they may remove little (or a negative amount)."""
    from fmicpem.diagnosis.engine import gap_with

    study = _study(str(case.study))
    out: dict = {}
    for label, path in (("calibration", calibration), ("validation", validation)):
        before = gap_with(study, path, Effects())["total"]
        after = gap_with(study, path, case.effects)["total"] if not case.null else before
        out[label] = 1 - after / before if before > 0 else 0.0
        if label == "validation":
            out["before"], out["after"] = before, after
    return out


RANDOM_KINDS = ("drift", "signal_loss")
"""Artefacts whose effect on a record is one random realisation (:func:`realised_parameters`)."""


def realised_parameters(case: SyntheticCase) -> dict[tuple[str, str], dict[str, float]]:
    """What the realisation of each random effect of ``case`` in its calibration record holds, by effect key
    (:func:`score_case`): the maximum-likelihood estimates from the realisation itself, as if it had been
    logged without noise and without the model around it. They differ from the parameters that drew the
    realisation by the realisation's own sampling error (a record holds few correlation times of a drift,
    few events of a loss), which no estimator working on that record can remove; the diagnosis's error
    against them is what its estimator adds.

    - ``drift``: :func:`drift_estimate` of the drawn path (all components, as the ``drift`` artefact has
      one rate);
    - ``signal_loss``: :func:`loss_estimate` of the drawn events.

    The draws are those of the record (:func:`generate_record`: the realisation seed of ``case.seed``, the
    chain's name and the block's position), made here without running the model."""
    from fmicpem.artefacts import ArtefactChain

    out: dict[tuple[str, str], dict[str, float]] = {}
    if not any(effect.kind in RANDOM_KINDS for effect in case.effects.items):
        return out
    study = _study(str(case.study))
    dt = study.settings.dt
    n_steps = dataclasses.replace(study.settings, t_end=float(case.duration or study.settings.t_end)).n_steps()
    system = case.effects.apply(study.artefact_system(study.nominal))
    for effect, key in zip(case.effects.items, _true_keys(case)):
        if effect.kind not in RANDOM_KINDS:
            continue
        if effect.place in ("input", "output"):
            specs, name, width = [e.spec() for e in case.effects.at(effect.place, effect.target)], effect.location, 1
        else:
            chain = system.chain(effect.target)
            specs, name, width = list(chain.artefacts), chain.name, len(chain.connections)
        i = max(j for j, spec in enumerate(specs) if spec.kind == effect.kind)

        def run(blocks: list) -> ArtefactChain:
            chain = ArtefactChain.from_specs(blocks)
            chain.reset(dt, n_steps, _realisation(case.seed, None), name, width=width)
            return chain

        if effect.kind == "drift":  # an additive block: its path is the difference its presence makes
            zeros = np.zeros((n_steps + 1, width))
            out[key] = drift_estimate(run(specs[:i + 1]).run(zeros) - (run(specs[:i]).run(zeros) if i else 0.0), dt)
        else:
            out[key] = loss_estimate(run(specs[:i + 1]).blocks[i].events, n_steps, dt)
    return out


def drift_estimate(d: np.ndarray, dt: float) -> dict[str, float]:
    """Rate [1/s] and std of a drift path ``d`` (samples x components, one rate for all) on the grid ``dt``:
    ``-ln(phi) / dt`` with phi the least-squares lag-1 coefficient, less its small-sample bias (as the
    diagnosis's: :func:`~fmicpem.diagnosis.events.drift_rate_bias`), and the RMS of d."""
    phi = float(np.sum(d[1:] * d[:-1]) / np.sum(d[:-1] ** 2))
    return {"rate": -math.log(phi) / dt - drift_rate_bias(d.size, dt), "std": float(np.sqrt(np.mean(d ** 2)))}


def loss_estimate(events: Sequence[tuple[int, int]], n_steps: int, dt: float) -> dict[str, float]:
    """Probability per step and rate [1/s] of a signal-loss process from its ``events`` (start step, steps
    covered; :attr:`fmicpem.artefacts.blocks.SignalLoss.events`) in a run of ``n_steps``: losses / steps at
    which one could start, and ``-ln(1 - losses / covered steps) / dt`` (durations in whole steps,
    ``ceil(d / dt)``, are geometric); the rate is NaN without events."""
    if not events:
        return {"probability": 0.0, "rate": math.nan}
    covered = sum(m for _, m in events)
    return {"probability": len(events) / (n_steps - covered + len(events)),
            "rate": -math.log(1 - len(events) / covered) / dt}


def suite_totals(rows: pd.DataFrame) -> pd.DataFrame:
    """One row per noise level (and "all"): the fraction of cases passing each check of :data:`TARGETS`, the
    largest parameter error, the smallest gap ratio, and whether every target is met ("targets_met")."""
    out = []
    levels = sorted(rows["noise"].unique())
    for level in [*levels, "all"]:
        part = rows if level == "all" else rows[rows["noise"] == level]
        total = {"system": "all", "case": "TOTAL", "noise": level}
        met = True
        for check, target in TARGETS.items():
            values = part[check].dropna()
            if check == "parameter_ok":  # only where the effect was found
                values = part.loc[part["effect_ok"] == True, check].dropna()  # noqa: E712
            rate = float(values.astype(bool).mean()) if len(values) else math.nan
            total[check] = rate
            met &= bool(len(values) == 0 or rate >= target - 1e-12)
        total["parameter_error"] = float(part["parameter_error"].max()) if part["parameter_error"].notna().any() \
            else math.nan
        total["gap_ratio"] = float(part["gap_ratio"].min()) if part["gap_ratio"].notna().any() else math.nan
        held = part["interval_ok"].dropna() if "interval_ok" in part else pd.Series(dtype=bool)
        total["interval_ok"] = float(held.astype(bool).mean()) if len(held) else math.nan  # not a target
        total["targets_met"] = met
        out.append(total)
    return pd.DataFrame(out)


def run_suite(cases: Sequence[SyntheticCase] = CASES, noise_levels: Sequence[float] = (0.0, 0.01), *,
              folder: Path | str | None = None, workers: int = 1,
              progress: Callable[[str], None] | None = None) -> pd.DataFrame:
    """Generate the records of every case at every noise level, diagnose them (calibration record plus the
    validation record) and score them: one row per (case, noise) as :func:`score_case` plus ``wall_time``
    [s] of the diagnosis and ``error`` (a diagnosis that raised is scored as nothing found), followed by the
    :func:`suite_totals` rows (``case == "TOTAL"``). ``workers``: passed to the diagnosis.

    ``folder``: where the records go (default a temporary folder, removed afterwards). Given, it also keeps
    each case's diagnosis summary (``<stem>_diagnosis.json``) and scored row (``<stem>_score.json``) as soon
    as they exist, and a rerun on the same folder resumes: a scored case is read back, a diagnosed one is
    only scored (its records are reused; ``wall_time`` is then NaN), the rest run."""
    import tempfile

    say = progress or (lambda message: None)
    rows = []
    with tempfile.TemporaryDirectory(prefix="fmicpem-synthetic-") as scratch:
        where = Path(folder) if folder is not None else Path(scratch)
        for noise in noise_levels:
            for c in cases:
                c = dataclasses.replace(c, noise=float(noise))
                rows.append(_suite_row(c, where, keep=folder is not None, workers=workers, say=say))
    table = pd.DataFrame(rows)
    return pd.concat([table, suite_totals(table)], ignore_index=True)


def _suite_row(c: SyntheticCase, where: Path, *, keep: bool, workers: int, say: Callable[[str], None]) -> dict:
    """The scored row of case ``c`` (at its noise level) for :func:`run_suite`, kept in ``where`` if ``keep``."""
    from fmicpem.diagnosis.engine import diagnose

    label = f"{c.system}/{c.name} at noise {c.noise:g}"
    kept_score, kept_diagnosis = where / f"{c.stem()}_score.json", where / f"{c.stem()}_diagnosis.json"
    calibration, validation = c.record_paths(where)
    if keep and kept_score.exists():
        say(f"{label}: scored before ({kept_score.name})")
        return json.loads(kept_score.read_text())
    if keep and kept_diagnosis.exists() and calibration.exists() and validation.exists():
        say(f"{label}: diagnosed before ({kept_diagnosis.name}), scoring")
        summary, wall, error = json.loads(kept_diagnosis.read_text()), float("nan"), ""
    else:
        say(f"{label}: records")
        calibration, validation = c.records(where)
        started, error = time.perf_counter(), ""
        try:
            summary = diagnose(_study(str(c.study)), calibration, [validation], workers=workers)
        except Exception as exc:  # noqa: BLE001 - a failed diagnosis is a failed case, not a failed suite
            summary, error = {"significant": False, "verdict": "diagnosis failed"}, f"{type(exc).__name__}: {exc}"
        wall = time.perf_counter() - started
        if keep:
            _keep(kept_diagnosis, summary)
    row = score_case(c, summary, true_gap(c, calibration, validation), realised_parameters(c))
    row.update(wall_time=wall, error=error)
    if keep:
        _keep(kept_score, row)
    say(f"{label}: found {row['found']} ({wall:.0f} s)")
    return row


def _keep(path: Path, value: dict) -> None:
    """Write ``value`` as JSON to ``path`` atomically (a temporary file renamed), so that a suite killed while
    writing leaves no truncated file for the resumed run to trip on."""
    write_text_atomic(path, json.dumps(value, indent=1, default=_plain))


def _plain(value: object) -> object:
    """JSON form of the numpy scalars and other values a summary or a scored row may hold."""
    return value.item() if isinstance(value, np.generic) else str(value)
