"""Declarative description of an elementary artefact (thesis Table 3.1).

An :class:`ArtefactSpec` is what a system file or a study stores; :mod:`fmicpem.artefacts` turns it into a
stateful block. Parameter names and units (SI, time in seconds):

=============  ==========================================================================
kind           parameters
=============  ==========================================================================
gain           factor [-]
bias           value [signal unit]
noise          variance [signal unit^2] (white, Gaussian, one draw per synchronisation step)
delay          duration [s] (any non-negative value, also non-integer multiples of dt)
signal_loss    probability [-] of a loss starting at a step, rate [1/s] of the exponential duration
quantisation   resolution [signal unit]
zoh            period [s]
saturation     lower, upper [signal unit] (either may be omitted)
first_order    time_constant [s]
second_order   natural_frequency [rad/s], damping_ratio [-]
drift          rate [1/s] of the first-order Markov process, std [signal unit] (stationary)
hold           starts [s], durations [s]: given signal-loss events (one realisation, e.g. estimated
               from a record): the output freezes as in signal_loss during each event
profile        times [s], values [signal unit]: a given additive offset, linear between the
               samples and held outside them (one realisation of a drift, e.g. estimated);
               values has one row per time: one value for all components, or one per component
=============  ==========================================================================

The amplitude parameters listed in :data:`PER_COMPONENT` may also be given as a sequence with one value per
component of a vector signal (a scalar applies to every component); all other parameters are shared by the
components (e.g. one delay and one signal-loss process for both force components of a connection).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

PARAMETERS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    # kind: (required parameters, optional parameters)
    "gain": (("factor",), ()),
    "bias": (("value",), ()),
    "noise": (("variance",), ()),
    "delay": (("duration",), ()),
    "signal_loss": (("probability", "rate"), ()),
    "quantisation": (("resolution",), ()),
    "zoh": (("period",), ()),
    "saturation": ((), ("lower", "upper")),
    "first_order": (("time_constant",), ()),
    "second_order": (("natural_frequency", "damping_ratio"), ()),
    "drift": (("rate", "std"), ()),
    "hold": (("starts", "durations"), ()),
    "profile": (("times", "values"), ()),
}

PER_COMPONENT: frozenset[str] = frozenset({"factor", "value", "variance", "resolution", "lower", "upper", "std"})
#: Parameters that are lists of events or samples (any length, shared by the components).
EVENT_LISTS: frozenset[str] = frozenset({"starts", "durations", "times", "values"})


class ArtefactError(ValueError):
    """An invalid artefact specification or a misuse of an artefact chain (one-line message naming the cause)."""


@dataclass
class ArtefactSpec:
    """One elementary artefact: its ``kind`` (a key of :data:`PARAMETERS`) and its parameter values."""

    kind: str
    params: dict[str, float | Sequence[float]] = field(default_factory=dict)
