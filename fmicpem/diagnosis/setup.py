"""What a diagnosis needs beyond the study: the ``[diagnosis]`` table of a study file (or of a channel file).

Example (``models/oscillator/diagnose.toml``)::

    [diagnosis]
    time = "time"                    # time column of the measured records [s] (default "time")
    max_delay = 0.1                  # largest delay or time constant of a candidate [s] (default 50 dt)
    kinds = ["gain", "delay"]        # optional: artefact kinds tried as candidates (default: all, see CANDIDATE_KINDS)
    validation_fraction = 0.25       # optional: held-out tail of the record when no validation record is given
    refit = ["Sigma2.k"]             # optional: parameters re-tuned with every candidate (one component; each
                                     #   needs a [[diagnosis.parameter]] range), e.g. a linear model's k and c
                                     #   fitted on the same data without the effect

    [diagnosis.channels]             # logged column = model signal "component.variable"
    force_reading = "Sigma1.F"

    [[diagnosis.parameter]]          # an FMU parameter that may differ from the model, with its bounds
    name = "Sigma2.k"
    lower = 0.5
    upper = 2.0

A mapped signal is the *input* of the model if it is an excited input (the study's ``[[excitation]]`` or
an FMU input no connection feeds): its measured values drive the replays. Every other mapped signal (a
connection's sent or received value, any FMU output) is *compared*.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from fmicpem.study import Study
from fmicpem.study.fields import StudyError, Table, read_toml
from fmicpem.system import parse_port

CANDIDATE_KINDS = ("gain", "bias", "delay", "first_order", "second_order", "saturation", "quantisation", "zoh",
                   "signal_loss", "drift", "noise")


@dataclass(frozen=True)
class ParameterRange:
    """An FMU parameter ``component.variable`` that may deviate, within [lower, upper] (its unit)."""

    component: str
    variable: str
    lower: float
    upper: float

    @property
    def name(self) -> str:
        return f"{self.component}.{self.variable}"


@dataclass
class DiagnosisSetup:
    """The parsed ``[diagnosis]`` table; ``channels`` maps a logged column to a model signal."""

    channels: dict[str, str]
    time_column: str = "time"
    max_delay: float = 0.0
    kinds: tuple[str, ...] = CANDIDATE_KINDS
    parameters: list[ParameterRange] = field(default_factory=list)
    validation_fraction: float = 0.25
    refit: tuple[str, ...] = ()
    source: Path | None = None

    @property
    def signals(self) -> dict[str, str]:
        """Model signal -> logged column."""
        return {signal: column for column, signal in self.channels.items()}


def read_setup(study: Study, channel_file: str | Path | None = None) -> DiagnosisSetup:
    """The diagnosis table of ``channel_file`` (a TOML file with a ``[diagnosis]`` table) or of the study;
    StudyError naming the file and field of the first problem."""
    if channel_file is not None:
        path = Path(channel_file)
        raw = read_toml(path, "channel file")
        if "diagnosis" not in raw:
            raise StudyError(f"{path}: no [diagnosis] table")
        raw = raw["diagnosis"]
    else:
        path, raw = study.path, study.diagnosis
        if not raw:
            raise StudyError(f"{path}: no [diagnosis] table (map the logged channels to model signals, "
                             "see fmicpem.diagnosis.setup) and no channel file given")
    table = Table(raw, "diagnosis", path)
    components = {c.name for c in study.system.components}
    channels = {}
    for column, signal in table.get("channels", dict).items():
        if not isinstance(signal, str):
            table.fail(f"channels.{column}", f"must be a model signal 'component.variable', got {signal!r}")
        _check_port(table, f"channels.{column}", signal, components)
        channels[column] = signal
    if not channels:
        table.fail("channels", "maps no channel")
    twice = {s for s in channels.values() if list(channels.values()).count(s) > 1}
    if twice:
        table.fail("channels", f"signal(s) mapped twice: {', '.join(sorted(twice))}")
    kinds = tuple(table.get("kinds", list, list(CANDIDATE_KINDS)))
    unknown = [k for k in kinds if k not in CANDIDATE_KINDS]
    if unknown:
        table.fail("kinds", f"unknown kind(s) {unknown} (known: {', '.join(CANDIDATE_KINDS)})")
    max_delay = table.get("max_delay", float, 50 * study.settings.dt)
    if not max_delay > 0:
        table.fail("max_delay", f"must be > 0, got {max_delay}")
    fraction = table.get("validation_fraction", float, 0.25)
    if not 0 < fraction < 1:
        table.fail("validation_fraction", f"must be in (0, 1), got {fraction}")
    parameters = [_parameter(t, components) for t in table.tables("parameter", [])]
    refit = tuple(table.get("refit", list, []))
    ranges = {p.name for p in parameters}
    if any(r not in ranges for r in refit) or len({r.split(".")[0] for r in refit}) > 1:
        table.fail("refit", f"must name parameters of one component that have a [[diagnosis.parameter]] range "
                            f"({', '.join(sorted(ranges)) or 'none'}), got {list(refit)}")
    setup = DiagnosisSetup(channels, table.get("time", str, "time"), max_delay, kinds, parameters, fraction, refit,
                           path)
    table.finish()
    return setup


def _check_port(table: Table, key: str, signal: str, components: set[str]) -> tuple[str, str]:
    try:
        component, variable = parse_port(signal)
    except ValueError as error:
        table.fail(key, str(error))
    if component not in components:
        table.fail(key, f"no component '{component}' (components: {', '.join(sorted(components))})")
    return component, variable


def _parameter(table: Table, components: set[str]) -> ParameterRange:
    component, variable = _check_port(table, "name", table.get("name", str), components)
    lower, upper = table.get("lower", float), table.get("upper", float)
    if not lower < upper:
        table.fail("upper", f"must exceed lower = {lower}, got {upper}")
    table.finish()
    return ParameterRange(component, variable, lower, upper)
