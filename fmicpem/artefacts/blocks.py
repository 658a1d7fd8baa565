"""The elementary artefacts of thesis Table 3.1 and :func:`make_artefact`.

Parameters are validated when a block is made (names, finiteness, ranges) and, for the per-component ones
(:data:`~fmicpem.artefacts.spec.PER_COMPONENT`), against the signal width when a run is allocated. See
:mod:`fmicpem.artefacts.base` for the conventions shared by all blocks (grid, linear inter-sample behaviour,
state handling, how random realisations are drawn, why there is no BLAS or libm in the computed values).
"""

from __future__ import annotations

import math
from operator import add, mul

import numpy as np

from .base import SNAP, AdditiveBlock, Block, LinearBlock, ResampleBlock, expm, fit, foh, require, show, stream
from .spec import EVENT_LISTS, PARAMETERS, PER_COMPONENT, ArtefactError, ArtefactSpec


class Gain(Block):
    """``gain``: ``y = factor * x`` (factor [-], scalar or one per component)."""

    kind = "gain"

    def __init__(self, factor: np.ndarray) -> None:
        self._factor = factor

    def allocate(self, dt: float, n_steps: int, width: int, seed: np.random.SeedSequence) -> None:
        self._factors = np.broadcast_to(fit(self.kind, "factor", self._factor, width), width).tolist()

    def step(self, k: int, x: list[float]) -> list[float]:
        return list(map(mul, x, self._factors))

    def series(self, x: np.ndarray) -> np.ndarray:
        return x * np.array(self._factors)


class Bias(Block):
    """``bias``: ``y = x + value`` (value in signal units, scalar or one per component)."""

    kind = "bias"

    def __init__(self, value: np.ndarray) -> None:
        self._value = value

    def allocate(self, dt: float, n_steps: int, width: int, seed: np.random.SeedSequence) -> None:
        self._values = np.broadcast_to(fit(self.kind, "value", self._value, width), width).tolist()

    def step(self, k: int, x: list[float]) -> list[float]:
        return list(map(add, x, self._values))

    def series(self, x: np.ndarray) -> np.ndarray:
        return x + np.array(self._values)


class Noise(AdditiveBlock):
    """``noise``: ``y_k = x_k + sqrt(variance) n_k``, ``n_k ~ N(0, 1)`` independent per step and per component.

    One draw per synchronisation step (also at k = 0); variance in signal units squared, >= 0. The draws are
    one stream, row k (step k, components in order) after row k - 1, so they do not depend on n_steps.
    """

    kind = "noise"

    def __init__(self, variance: np.ndarray) -> None:
        require(np.all(variance >= 0), self.kind, "variance", ">= 0", variance)
        self._std = np.sqrt(variance)

    def draw(self, dt: float, n_steps: int, width: int, seed: np.random.SeedSequence) -> np.ndarray:
        return fit(self.kind, "variance", self._std, width) * stream(seed).standard_normal((n_steps + 1, width))


class Drift(AdditiveBlock):
    """``drift`` (dynamic bias): ``y_k = x_k + d_k`` with a first-order Markov (Ornstein-Uhlenbeck) process ``d``.

    ``d' = -rate d + white noise``, rate [1/s] >= 0, stationary standard deviation std [signal units] >= 0,
    sampled exactly: ``d_0 ~ N(0, std^2)``, ``d_{k+1} = e^{-rate dt} d_k + std sqrt(1 - e^{-2 rate dt}) n_k``.
    Independent per component; rate = 0 gives a constant random offset. The normals ``n_k`` are one stream as
    for ``noise`` and the recursion is causal, so ``d_k`` does not depend on n_steps. ``e^{-rate dt}`` and
    ``1 - e^{-2 rate dt}`` come from the pure-Python :func:`~fmicpem.artefacts.base.expm` (no libm), the
    recursion is evaluated in this order in Python floats, and the result is ``std * d``.
    """

    kind = "drift"

    def __init__(self, rate: float, std: np.ndarray) -> None:
        require(rate >= 0, self.kind, "rate", ">= 0", rate)
        require(np.all(std >= 0), self.kind, "std", ">= 0", std)
        self._rate = rate
        self._std = std

    def draw(self, dt: float, n_steps: int, width: int, seed: np.random.SeedSequence) -> np.ndarray:
        std = fit(self.kind, "std", self._std, width)
        w = stream(seed).standard_normal((n_steps + 1, width))
        x = self._rate * dt
        (e, f), _ = expm([[-x, 1.0], [0.0, 0.0]])  # e = exp(-x), f = (1 - exp(-x)) / x
        phi = e
        w[1:] *= math.sqrt((x * f) * (1.0 + e))  # 1 - exp(-2x) = (1 - exp(-x)) (1 + exp(-x))
        d = w.T.tolist()
        for row in d:  # d_k = phi d_{k-1} + w_k, per component
            prev = row[0]
            for k in range(1, n_steps + 1):
                prev = row[k] = phi * prev + row[k]
        return std * np.ascontiguousarray(np.array(d).T)


class Profile(AdditiveBlock):
    """``profile``: ``y_k = x_k + b(t_k)``, b linear between the samples (``times`` [s], increasing, and
    ``values`` [signal unit]: one per time, the same offset on every component, or one row per time with one
    value per component) and held outside them. Deterministic: a drift's realisation estimated from a
    record, replayed."""

    kind = "profile"

    def __init__(self, times: np.ndarray, values: np.ndarray) -> None:
        times, values = np.atleast_1d(times), np.asarray(values, dtype=float)
        values = values.reshape(len(values), -1) if values.ndim else values.reshape(1, 1)
        require(times.ndim == 1 and times.size > 0 and values.shape[0] == times.size, self.kind, "values",
                "one (row) per time", values)
        require(np.all(np.diff(times) > 0), self.kind, "times", "increasing", times)
        self._times, self._values = times, values

    def draw(self, dt: float, n_steps: int, width: int, seed: np.random.SeedSequence) -> np.ndarray:
        columns = fit(self.kind, "values", self._values[0], width)
        t = np.arange(n_steps + 1) * dt
        b = np.column_stack([np.interp(t, self._times, self._values[:, j]) for j in range(columns.size)])
        return np.repeat(b, width, axis=1) if columns.size == 1 else b


class Delay(ResampleBlock):
    """``delay``: ``y(t_k) = x(t_k - duration)``, duration [s] >= 0, any value (not only multiples of dt).

    The input is interpolated linearly between grid samples (a duration below dt interpolates between
    x_{k-1} and x_k); before t = 0 the first sample x_0 is held, so ``y_k = x_0`` while ``t_k <= duration``.
    """

    kind = "delay"

    def __init__(self, duration: float) -> None:
        require(duration >= 0, self.kind, "duration", ">= 0", duration)
        self._duration = duration

    def positions(self, dt: float, n_steps: int, seed: np.random.SeedSequence) -> np.ndarray:
        return np.arange(n_steps + 1) - self._duration / dt


class ZeroOrderHold(ResampleBlock):
    """``zoh``: the input is sampled at ``t = j * period`` (j = 0, 1, ...) and held until the next sample.

    ``y_k = x(j * period)`` with the latest ``j * period <= t_k``; period [s] > 0. A sample instant between grid
    points takes the linearly interpolated input (so a period below dt acts like a delay of at most period).
    """

    kind = "zoh"

    def __init__(self, period: float) -> None:
        require(period > 0, self.kind, "period", "> 0", period)
        self._period = period

    def positions(self, dt: float, n_steps: int, seed: np.random.SeedSequence) -> np.ndarray:
        ratio = self._period / dt
        return np.floor((np.arange(n_steps + 1) + SNAP) / ratio) * ratio


class SignalLoss(ResampleBlock):
    """``signal_loss`` (thesis Example 13): the output freezes at its last value for random periods.

    Events, drawn at allocation for the whole run: at each step k >= 1 not covered by an earlier loss, a loss
    starts with probability ``probability`` in [0, 1). Its duration d [s] is exponential with rate ``rate``
    [1/s] > 0 (mean and standard deviation 1/rate) and it covers the steps with ``t_k <= t_j < t_k + d``,
    i.e. ``ceil(d / dt) >= 1`` steps. During the loss the output equals the output at step k - 1, the last
    one before the loss. A new loss may start at the first step after a loss ends; the output then stays
    frozen at the same value. All components of a vector signal share the events. :attr:`events` lists
    ``(start step, number of steps covered)`` for the current run (a loss is cut at the end of the run).

    Random draws: step k has a start uniform, the k-th of the stream ``stream(seed, 0)``, and a duration, the
    k-th exponential of the independent stream ``stream(seed, 1)`` (used only if a loss starts at k). The
    events up to step k therefore do not depend on n_steps: a run is a prefix of any longer run with the
    same seed (only the cut of a loss at the end of the shorter run differs).
    """

    kind = "signal_loss"

    def __init__(self, probability: float, rate: float) -> None:
        require(0 <= probability < 1, self.kind, "probability", "in [0, 1)", probability)
        require(rate > 0, self.kind, "rate", "> 0", rate)
        self._probability = probability
        self._rate = rate
        self.events: tuple[tuple[int, int], ...] = ()

    def positions(self, dt: float, n_steps: int, seed: np.random.SeedSequence) -> np.ndarray:
        start = stream(seed, 0).random(n_steps + 1) < self._probability
        durations = stream(seed, 1).exponential(1.0 / self._rate, n_steps + 1)
        steps = np.clip(np.ceil(durations / dt), 1, n_steps + 1).astype(int)
        source = np.arange(n_steps + 1)
        events = []
        free = 1  # first step at which a loss may start
        for k in np.flatnonzero(start[1:]) + 1:
            if k >= free:
                free = min(k + steps[k], n_steps + 1)
                source[k:free] = source[k - 1]
                events.append((int(k), int(free - k)))
        self.events = tuple(events)
        return source


class Hold(ResampleBlock):
    """``hold``: given signal-loss events, the loss ``i`` starting at the step k nearest to ``starts[i]`` [s] and
    covering ``ceil(durations[i] / dt)`` steps (at least one), during which the output equals the output at
    step k - 1, as :class:`SignalLoss` (whose :attr:`~SignalLoss.events` it can replay); events may not
    start at t = 0 and are cut at the end of the run. Deterministic: no random draw."""

    kind = "hold"

    def __init__(self, starts: np.ndarray, durations: np.ndarray) -> None:
        starts, durations = np.atleast_1d(starts), np.atleast_1d(durations)
        require(starts.shape == durations.shape, self.kind, "durations", "one per start", durations)
        require(np.all(starts > 0), self.kind, "starts", "> 0", starts)
        require(np.all(durations > 0), self.kind, "durations", "> 0", durations)
        self._starts, self._durations = starts, durations

    def positions(self, dt: float, n_steps: int, seed: np.random.SeedSequence) -> np.ndarray:
        source = np.arange(n_steps + 1)
        for t, d in sorted(zip(self._starts.tolist(), self._durations.tolist())):
            k = max(int(round(t / dt)), 1)
            if k <= n_steps:
                source[k:min(k + max(int(np.ceil(d / dt - SNAP)), 1), n_steps + 1)] = source[k - 1]
        return source


class Quantisation(Block):
    """``quantisation``: ``y = resolution * rint(x / resolution)``, resolution > 0 (ties round to even)."""

    kind = "quantisation"

    def __init__(self, resolution: np.ndarray) -> None:
        require(np.all(resolution > 0), self.kind, "resolution", "> 0", resolution)
        self._q = resolution

    def allocate(self, dt: float, n_steps: int, width: int, seed: np.random.SeedSequence) -> None:
        fit(self.kind, "resolution", self._q, width)

    def step(self, k: int, x: list[float]) -> list[float]:
        return (np.rint(np.array(x) / self._q) * self._q).tolist()

    def series(self, x: np.ndarray) -> np.ndarray:
        return np.rint(x / self._q) * self._q


class Saturation(Block):
    """``saturation``: ``y = min(max(x, lower), upper)``; either bound may be omitted (lower <= upper)."""

    kind = "saturation"

    def __init__(self, lower: np.ndarray | None = None, upper: np.ndarray | None = None) -> None:
        self._lo = np.array([-np.inf]) if lower is None else lower
        self._hi = np.array([np.inf]) if upper is None else upper
        if self._lo.size != self._hi.size and 1 not in (self._lo.size, self._hi.size):
            raise ArtefactError(f"{self.kind}: lower and upper have {self._lo.size} and {self._hi.size} components")
        if np.any(self._lo > self._hi):
            raise ArtefactError(f"{self.kind}: lower must be <= upper, got lower={show(lower)}, upper={show(upper)}")

    def allocate(self, dt: float, n_steps: int, width: int, seed: np.random.SeedSequence) -> None:
        fit(self.kind, "lower", self._lo, width)
        fit(self.kind, "upper", self._hi, width)

    def step(self, k: int, x: list[float]) -> list[float]:
        return np.minimum(np.maximum(np.array(x), self._lo), self._hi).tolist()

    def series(self, x: np.ndarray) -> np.ndarray:
        return np.minimum(np.maximum(x, self._lo), self._hi)


class FirstOrder(LinearBlock):
    """``first_order``: ``G(s) = 1 / (time_constant s + 1)``, time_constant [s] >= 0 (0 is the identity).

    Ramp-invariant: ``y_{k+1} = e y_k + (1 - e) u_k + (1 - (tau/dt)(1 - e)) (u_{k+1} - u_k)``, ``e = exp(-dt/tau)``;
    starts at rest in equilibrium with the first sample (``y_0 = x_0``); unit DC gain. The coefficients are
    those of :func:`~fmicpem.artefacts.base.foh` (pure-Python matrix exponential, no libm).
    """

    kind = "first_order"

    def __init__(self, time_constant: float) -> None:
        require(time_constant >= 0, self.kind, "time_constant", ">= 0", time_constant)
        self._tau = time_constant

    def discretise(self, dt: float) -> tuple[list[list[float]], list[float], list[float], list[float], float,
                                             list[float]]:
        if self._tau > 0:
            phi, g1, g2 = foh([[-1.0 / self._tau]], [1.0 / self._tau], dt)
        else:  # the identity: xi = 0, y = u
            phi, g1, g2 = [[0.0]], [1.0], [1.0]
        return phi, g1, g2, [1.0], 0.0, [1.0]


class SecondOrder(LinearBlock):
    """``second_order``: ``G(s) = wn^2 / (s^2 + 2 zeta wn s + wn^2)``, unit DC gain.

    natural_frequency wn [rad/s] > 0, damping_ratio zeta [-] >= 0. Exact ramp-invariant (first-order-hold)
    discretisation computed once per run by :func:`~fmicpem.artefacts.base.foh` with the states ``(y, y'/wn)``
    (well-scaled rows, for an accurate matrix exponential); starts at rest in equilibrium with the first sample.
    """

    kind = "second_order"

    def __init__(self, natural_frequency: float, damping_ratio: float) -> None:
        require(natural_frequency > 0, self.kind, "natural_frequency", "> 0", natural_frequency)
        require(damping_ratio >= 0, self.kind, "damping_ratio", ">= 0", damping_ratio)
        self._wn = natural_frequency
        self._zeta = damping_ratio

    def discretise(self, dt: float) -> tuple[list[list[float]], list[float], list[float], list[float], float,
                                             list[float]]:
        wn = self._wn
        phi, g1, g2 = foh([[0.0, wn], [-wn, -2.0 * self._zeta * wn]], [0.0, wn], dt)
        return phi, g1, g2, [1.0, 0.0], 0.0, [1.0, 0.0]


_KINDS: dict[str, type[Block]] = {
    cls.kind: cls
    for cls in (Gain, Bias, Noise, Delay, SignalLoss, Hold, Quantisation, ZeroOrderHold, Saturation, FirstOrder,
                SecondOrder, Drift, Profile)
}


def _value(kind: str, name: str, value: object) -> float | np.ndarray:
    """One parameter as a float, or (per-component parameters, event lists) a 1-D float array, or (a
    profile's values) a 1-D or 2-D one (one row per time); finite."""
    vector = name in PER_COMPONENT or name in EVENT_LISTS
    table = (kind, name) == ("profile", "values")
    rule = ("a sequence of numbers or of rows" if table else
            "a number or a sequence of numbers" if vector else "a number")
    try:
        if isinstance(value, (str, bytes, bool)):
            raise TypeError
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ArtefactError(f"{kind}: {name} must be {rule}, got {value!r}") from None
    if arr.ndim > int(vector) + int(table) or (arr.size == 0 and name not in EVENT_LISTS):
        raise ArtefactError(f"{kind}: {name} must be {rule}, got {value!r}")
    require(np.all(np.isfinite(arr)), kind, name, "finite", arr)
    return arr if table and arr.ndim == 2 else arr.reshape(-1) if vector else float(arr)


def make_artefact(spec: ArtefactSpec) -> Block:
    """Build the block described by ``spec``; raise :class:`ArtefactError` for an invalid specification."""
    if spec.kind not in PARAMETERS:
        raise ArtefactError(f"unknown artefact kind {spec.kind!r}, expected one of {', '.join(PARAMETERS)}")
    required, optional = PARAMETERS[spec.kind]
    for name in required:
        if name not in spec.params:
            raise ArtefactError(f"{spec.kind}: missing parameter {name!r}")
    for name in spec.params:
        if name not in required + optional:
            raise ArtefactError(f"{spec.kind}: unknown parameter {name!r}, expected {', '.join(required + optional)}")
    return _KINDS[spec.kind](**{name: _value(spec.kind, name, v) for name, v in spec.params.items()})
