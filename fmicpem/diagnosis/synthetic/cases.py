"""The cases of the diagnosis's validation suite: which effect is withheld, on which system, with which
excitation for the calibration and validation records, and why that magnitude.

:data:`CASES` is the issue's list on the coupled oscillators (``models/oscillator/diagnose.toml``) and on
active truncation at alpha = 0.8 (``models/active_truncation/diagnose_alpha_0.8.toml``).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

from fmicpem.diagnosis.effects import Effect, Effects
from fmicpem.diagnosis.synthetic.generator import generate_record
from fmicpem.study import Study, load_study
from fmicpem.study.excitation import Excitation, ExcitationSum, make_excitation

REPO = Path(__file__).resolve().parents[3]
OSCILLATOR = REPO / "models" / "oscillator" / "diagnose.toml"
ACTIVE_TRUNCATION = REPO / "models" / "active_truncation" / "diagnose_alpha_0.8.toml"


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

    def load_study(self) -> Study:
        """The study file ``study``, loaded (cached per path)."""
        return _load(str(self.study))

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
        study = self.load_study()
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
def _load(path: str) -> Study:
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

