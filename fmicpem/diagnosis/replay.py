"""Replays of the model on a measured record, with or without candidate effects.

Two ways to replay (``Replayer``):

- :meth:`Replayer.closed_loop`: the whole co-simulated system driven by the measured inputs, as the test ran
  (gives the gap of every compared signal: "how far is the model from the test").
- :meth:`Replayer.cut`: every connection whose received value was logged is cut there: its receiving FMU
  input is driven by the measurement, and its chain is replayed on its own, from the replayed sending
  FMU's output (:meth:`Replayer.chain_input`: or from the denoised log of the sent value where that replay
  wanders from its log), to predict the logged received value. (Not from the raw logged sent value: its
  white noise through a delay between samples, which interpolates, would make a wrong delay look better
  than the true one.) Each FMU and each chain is
  then compared with measurements at its own ports, so a mismatch is localised to a block; a candidate effect
  only needs the blocks it touches re-run. Components still coupled through connections whose received value
  is not logged are replayed together (a "group"). Where the model's closed loop is not iterated (one of
  its FMUs cannot roll back), neither are the groups, and an input that a step's single pass reads before
  it is produced gets its value at the step's start; a cut replay feeds it its log the same way
  (:attr:`Replayer.late`), so that the model as given replays its own record exactly either way.

Predictions are dicts ``signal -> values`` on the record's grid; a replay that fails or goes unstable gives
NaN from the point it stopped, and :func:`residuals` turns those into a large penalty.
"""

from __future__ import annotations

import copy
import dataclasses
import uuid
import warnings
from collections.abc import Iterable

import numpy as np

from fmicpem.diagnosis.effects import Effects, apply_chain
from fmicpem.diagnosis.records import Record, denoise
from fmicpem.diagnosis.setup import DiagnosisSetup
from fmicpem.fmu.instance import capabilities, read_description
from fmicpem.master import CoSimulation, MasterSettings
from fmicpem.study import Study
from fmicpem.system.model import System

WANDER_LIMIT = 3.0  # a replayed chain input this many times the log's noise level away from the log is not used
PENALTY = 1e3  # residual (in units of the signal's RMS) of a sample the model could not produce

Prediction = dict[str, np.ndarray]


@dataclasses.dataclass(frozen=True)
class CutChain:
    """A chain replayed on its own: ``name`` (the chain, or the connection for an identity connection),
    its connections' sent and received signals, and its artefact specs in the nominal system."""

    name: str
    sent: tuple[str, ...]
    received: tuple[str, ...]
    has_chain: bool


class Replayer:
    """Replays of ``study``'s nominal system (theta at nominal) against records mapped by ``setup``.
    :attr:`notes`: how the master adapted to the FMUs in the closed loops run here (held inputs, non-iterative
    coupling: :attr:`~fmicpem.master.CoSimulationResult.notes`), each once; :attr:`iterated`: whether the
    master iterates the model's steps (all its FMUs can roll back); :attr:`late`: the logged connection ends
    that the closed loop feeds a step late (:meth:`_late_ends`)."""

    def __init__(self, study: Study, setup: DiagnosisSetup):
        self.study, self.setup = study, setup
        self.nominal: System = study.artefact_system(study.nominal)
        mapped = list(setup.channels.values())
        self.inputs = [s for s in mapped if self._is_input(s)]
        self.compared = [s for s in mapped if s not in self.inputs]
        ends = {f"{c.end[0]}.{c.end[1]}": c for c in self.nominal.connections}
        self.cut_chains = self._cut_chains(set(mapped) & set(ends))
        cut = {name for ch in self.cut_chains for name in self._connections_of(ch)}
        self.cut_connections = cut
        self.groups = self._groups(cut)
        self.iterated = all(capabilities(read_description(self.nominal.fmu_path(c.name)))[0]
                            for c in self.nominal.components)
        self.late = self._late_ends()
        self._drivers: dict[tuple, np.ndarray | bool] = {}  # denoised drivers and chain-input choices, per record
        self.notes: list[str] = []

    # ----- structure -----
    def _is_input(self, signal: str) -> bool:
        if signal in self.study.excitation:
            return True
        component, variable = signal.split(".", 1)
        if any(f"{c.end[0]}.{c.end[1]}" == signal or f"{c.start[0]}.{c.start[1]}" == signal
               for c in self.nominal.connections):
            return False
        variables = {v.name: v for v in read_description(self.nominal.fmu_path(component)).modelVariables}
        if variable not in variables:
            raise ValueError(f"diagnosis channel {self.setup.signals[signal]}: component '{component}' has no "
                             f"variable '{variable}'")
        return variables[variable].causality == "input"

    def _connections_of(self, chain: CutChain) -> list[str]:
        return [f"{s}->{r}" for s, r in zip(chain.sent, chain.received)]

    def _cut_chains(self, logged_ends: set[str]) -> list[CutChain]:
        chains = []
        for spec in self.nominal.chains:
            conns = [self.nominal.connection(n) for n in spec.connections]
            ends = [f"{c.end[0]}.{c.end[1]}" for c in conns]
            if all(e in logged_ends for e in ends):
                chains.append(CutChain(spec.name, tuple(f"{c.start[0]}.{c.start[1]}" for c in conns), tuple(ends),
                                       True))
        for c in self.nominal.connections:
            end = f"{c.end[0]}.{c.end[1]}"
            if c.chain is None and end in logged_ends:
                chains.append(CutChain(c.name, (f"{c.start[0]}.{c.start[1]}",), (end,), False))
        return chains

    def _groups(self, cut: set[str]) -> list[list[str]]:
        """Components coupled through connections that are not cut (union-find), in system order."""
        parent = {c.name: c.name for c in self.nominal.components}

        def root(n: str) -> str:
            while parent[n] != n:
                n = parent[n]
            return n

        for c in self.nominal.connections:
            if c.name not in cut:
                parent[root(c.start[0])] = root(c.end[0])
        groups: dict[str, list[str]] = {}
        for c in self.nominal.components:
            groups.setdefault(root(c.name), []).append(c.name)
        return list(groups.values())

    def _late_ends(self) -> set[str]:
        """The received ends of the cut chains that the closed loop feeds a step late. Where an FMU cannot roll
        back (or ``max_iterations`` is 1) the master does not iterate: each step is one pass, and an input
        produced later in that pass (any input, for Jacobi) is read at its value at the step's start, or its
        extrapolation; its cut replays feed it its log so (``late`` of :class:`~fmicpem.master.CoSimulation`)."""
        s = self.study.settings
        if self.iterated and s.iterate and s.max_iterations > 1:
            return set()
        position = {n: i for i, n in enumerate(s.order or [c.name for c in self.nominal.components])}
        return {r for ch in self.cut_chains for sent, r in zip(ch.sent, ch.received)
                if s.method == "jacobi" or position[r.split(".")[0]] <= position[sent.split(".")[0]]}

    def chain_of(self, name: str) -> CutChain | None:
        """The cut chain called ``name`` (None if that chain is not cut)."""
        return next((ch for ch in self.cut_chains if ch.name == name), None)

    # ----- replays -----
    def driver(self, record: Record, signal: str) -> np.ndarray:
        """A logged signal that drives a replay, denoised (:func:`~.records.denoise`; cached per record)."""
        key = (record.token, signal)
        if key not in self._drivers:
            values, cutoff = denoise(record.signals[signal], record.dt)
            if cutoff is not None:
                record.notes.append(f"{record.columns.get(signal, signal)} drives the model: its measurement "
                                    f"noise is filtered out above {cutoff:.3g} Hz (zero-phase)")
            self._drivers[key] = values
        return self._drivers[key]

    def _settings(self, record: Record, order: list[str] | None, record_signals: Iterable[str]) -> MasterSettings:
        s = self.study.settings
        own = [r for r in s.record if r.split(".")[0] in order]
        return dataclasses.replace(s, dt=record.dt, t_end=round(record.duration / record.dt) * record.dt,
                                   order=order, record=list(dict.fromkeys([*own, *record_signals])),
                                   iterate=s.iterate and self.iterated)

    def _excitation(self, record: Record, effects: Effects, components: set[str]) -> dict:
        excitation = {k: f for k, f in self.study.excitation.items() if k.split(".")[0] in components}
        for signal in self.inputs:
            if signal.split(".")[0] in components:
                excitation[signal] = _Samples(effects.channel("input", signal, self.driver(record, signal),
                                                              record.dt, self.study.settings.seed))
        return excitation

    def _run(self, system: System, record: Record, excitation: dict, signals: list[str],
             late: Iterable[str] = (), notes: bool = False) -> Prediction:
        names = [c.name for c in system.components]
        order = [n for n in (self.study.settings.order or names) if n in names]
        ports = {f"{p[0]}.{p[1]}" for c in system.connections for p in (c.start, c.end)} | set(excitation)
        settings = self._settings(record, order, [s for s in signals if s not in ports])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = CoSimulation(system, settings, excitation, late=late).run()
        if notes:
            self.notes += [note for note in result.notes if note not in self.notes]
        n = len(record.time)
        out = {}
        for s in signals:
            values = np.full(n, np.nan)
            got = result.data[s].to_numpy() if s in result.data else np.empty(0)
            values[:len(got)] = got[:n]
            out[s] = values
        return out

    def closed_loop(self, record: Record, effects: Effects = Effects()) -> Prediction:
        """Every compared signal of the whole system driven by the record's inputs, with ``effects``."""
        system = effects.apply(self.nominal)
        names = {c.name for c in system.components}
        prediction = self._run(system, record, self._excitation(record, effects, names), self.compared, notes=True)
        return self._outputs(record, prediction, effects)

    def cut(self, record: Record, effects: Effects = Effects(), base: Prediction | None = None,
            known: Effects = Effects()) -> Prediction:
        """Every compared signal with the logged connections cut (see the module docstring). With ``base``, the
        cut replay with the effects ``known`` that ``effects`` starts with (before their output effects:
        :meth:`cut_before_outputs`; by default the replay without effects), only the groups and chains that
        the other effects touch are re-run."""
        return self._outputs(record, self.cut_before_outputs(record, effects, base, known), effects)

    def cut_before_outputs(self, record: Record, effects: Effects = Effects(), base: Prediction | None = None,
                           known: Effects = Effects()) -> Prediction:
        """:meth:`cut` before the effects on logged outputs."""
        system = effects.apply(self.nominal)
        new = Effects(effects.items[len(known.items):])
        prediction: Prediction = {}
        rerun: set[str] = set()
        for group in self.groups:
            if base is not None and not self._touches(new, group):
                prediction.update({s: base[s] for s in self._group_signals(group)})
                continue
            prediction.update(self._run_group(system, group, record, effects))
            rerun |= set(group)
        for chain in self.cut_chains:
            touched = (new.at("chain", chain.name) or new.at("connection", chain.name)
                       or any(s.split(".")[0] in rerun for s in chain.sent))
            if base is not None and not touched:
                prediction.update({r: base[r] for r in chain.received})
            else:
                prediction.update(self._replay_chain(system, chain, record, prediction))
        return prediction

    def wander(self, record: Record, effects: Effects = Effects(), seed: int = 0) -> Prediction:
        """How much the cut replay moves when its driving logs carry another realisation of their measurement
        noise (white, each at its :func:`~.records.noise_level`, seeded): the replayed prediction with that
        noise added to every logged driving signal, minus the prediction without it. An FMU replayed open loop
        integrates the noise of its logged inputs, so its outputs wander slowly even when the model is right;
        this is one realisation of that wander."""
        drivers = self.inputs + [r for ch in self.cut_chains for r in ch.received]
        before = self.cut(record, effects)  # first: it makes the chain-input choices that the copy takes over
        noisy = self.with_noise(record, drivers, np.random.default_rng(seed))
        after = self.cut(noisy, effects)
        return {s: after[s] - before[s] for s in self.compared}

    def with_noise(self, record: Record, signals: Iterable[str], rng: np.random.Generator) -> Record:
        """A copy of ``record`` whose ``signals`` carry another realisation of their measurement noise: white,
        each at its :func:`~.records.noise_level`, drawn from ``rng`` in the order given. Its replays feed the
        chains the same inputs as the record's (:meth:`chain_input`'s choices are copied)."""
        from fmicpem.diagnosis.records import noise_level

        noisy = copy.copy(record)
        noisy.signals = dict(record.signals)
        for s in signals:
            noisy.signals[s] = record.signals[s] + noise_level(record.signals[s], record.dt) * rng.standard_normal(
                len(record.time))
        noisy.notes = []
        noisy.token = uuid.uuid4().hex
        for key, choice in list(self._drivers.items()):
            if key[0] == record.token and key[1] == "source":
                self._drivers[(noisy.token, *key[1:])] = choice
        return noisy

    def _touches(self, effects: Effects, group: list[str]) -> bool:
        for e in effects.items:
            if e.place in ("component", "input") and e.target.split(".")[0] in group:
                return True
            if e.place in ("chain", "connection") and e.target not in {ch.name for ch in self.cut_chains}:
                conns = self.nominal.chain(e.target).connections if e.place == "chain" else [e.target]
                if any(self.nominal.connection(c).end[0] in group for c in conns):
                    return True
        return False

    def _group_signals(self, group: list[str]) -> list[str]:
        received = {r for ch in self.cut_chains for r in ch.received}
        sent = [s for ch in self.cut_chains for s in ch.sent]
        signals = [s for s in self.compared if s not in received] + sent
        return [s for s in dict.fromkeys(signals) if s.split(".")[0] in group]

    def _run_group(self, system: System, group: list[str], record: Record, effects: Effects) -> Prediction:
        members = set(group)
        sub = copy.copy(system)  # ``system`` is this replay's own copy; only its lists are replaced
        sub.components = [c for c in sub.components if c.name in members]
        sub.connections = [c for c in sub.connections if c.name not in self.cut_connections
                           and c.start[0] in members]
        kept = {c.chain for c in sub.connections}
        sub.chains = [ch for ch in sub.chains if ch.name in kept]
        sub.bonds = []
        excitation = self._excitation(record, effects, members)
        for chain in self.cut_chains:
            for r in chain.received:
                if r.split(".")[0] in members:
                    excitation[r] = _Samples(self.driver(record, r))
        return self._run(sub, record, excitation, self._group_signals(group), self.late & set(excitation))

    def chain_input(self, record: Record, signal: str, prediction: Prediction) -> np.ndarray:
        """What a replayed chain is fed for its sent ``signal``: the replayed sending FMU's output, unless that
        is logged and the replay wanders from the log by more than ``WANDER_LIMIT`` times the log's noise
        level (an FMU replayed open loop from noisy logs, e.g. a lightly damped cable driven by measured
        forces); then the denoised log. Decided once per record, on the first replay, so that the choice does
        not flip between the evaluations of one calibration."""
        from fmicpem.diagnosis.records import noise_level

        key = (record.token, "source", signal)
        if key not in self._drivers:
            log = record.signals.get(signal)
            use_log = False
            if log is not None and np.isfinite(log).all() and np.isfinite(prediction[signal]).all():
                noise = noise_level(log, record.dt)
                wander = float(np.sqrt(np.mean((prediction[signal] - log) ** 2)))
                use_log = noise > 0 and wander > WANDER_LIMIT * noise
            self._drivers[key] = use_log
            if use_log:
                record.notes.append(f"chain input {signal}: its replay wanders from the log ({wander / noise:.1f} x "
                                    "the noise level), the denoised log is used")
        return self.driver(record, signal) if self._drivers[key] else prediction[signal]

    def feed(self, record: Record, signal: str, values: np.ndarray) -> None:
        """Feed the chain that sends ``signal`` ``values`` (on the grid of ``record``) in every replay of
        ``record``, in place of :meth:`chain_input`'s choice: a study of what a chain's input does to its fit
        (``benchmarks/driver_band.py``). ValueError if no cut chain sends ``signal`` or the lengths differ."""
        if not any(signal in ch.sent for ch in self.cut_chains):
            raise ValueError(f"no cut chain sends '{signal}' (sent: "
                             f"{', '.join(s for ch in self.cut_chains for s in ch.sent) or 'none'})")
        values = np.asarray(values, dtype=float)
        if values.shape != record.time.shape:
            raise ValueError(f"'{signal}': {len(values)} values for a record of {len(record.time)} samples")
        self._drivers[(record.token, "source", signal)] = True
        self._drivers[(record.token, signal)] = values

    def _replay_chain(self, system: System, chain: CutChain, record: Record, prediction: Prediction) -> Prediction:
        sent = np.column_stack([self.chain_input(record, s, prediction) for s in chain.sent])
        specs = system.chain(chain.name).artefacts if chain.name in {c.name for c in system.chains} else []
        if not np.isfinite(sent).all():
            return {r: np.full(len(record.time), np.nan) for r in chain.received}
        out = apply_chain(list(specs), sent, record.dt, self.study.settings.seed, chain.name) if specs else sent
        return {r: out[:, i] for i, r in enumerate(chain.received)}

    def _outputs(self, record: Record, prediction: Prediction, effects: Effects) -> Prediction:
        for signal in self.compared:
            values = prediction[signal]
            if effects.at("output", signal) and np.isfinite(values).all():
                prediction[signal] = effects.channel("output", signal, values, record.dt, self.study.settings.seed)
        return prediction


class _Samples:
    """An excitation given by its values on the grid (the master calls it once with the grid)."""

    def __init__(self, values: np.ndarray):
        self.values = np.asarray(values, dtype=float)

    def __call__(self, t: np.ndarray) -> np.ndarray:
        if len(t) != len(self.values):
            raise ValueError(f"measured excitation has {len(self.values)} samples, the run {len(t)} instants")
        return self.values


def residuals(record: Record, prediction: Prediction, signals: Iterable[str], scales: dict[str, float],
              mask: np.ndarray | None = None) -> np.ndarray:
    """Stacked ``(prediction - measured) / scale`` over ``signals`` at the samples of ``mask`` (all by default);
    missing measurements are left out, samples the model could not produce count :data:`PENALTY`."""
    parts = []
    for s in signals:
        measured, predicted = record.signals[s], prediction[s]
        keep = np.isfinite(measured) if mask is None else np.isfinite(measured) & mask
        r = (predicted[keep] - measured[keep]) / scales[s]
        parts.append(np.where(np.isfinite(r), r, PENALTY))
    return np.concatenate(parts) if parts else np.empty(0)


def error_scales(replayer: Replayer, record: Record, floor: float = 1e-3) -> dict[str, float]:
    """The expected error of the cut replay of each compared signal when the model is right: the log's
    measurement noise (:func:`~.records.noise_level`) and the replay's own wander (:meth:`Replayer.wander`)
    added in quadrature, at least ``floor`` times the signal's RMS (a noise-free record). Dividing residuals
    by it weights the channels as a weighted least-squares fit should: a channel whose replay wanders (an FMU
    driven open loop by noisy logs) counts for less than one the model predicts to the noise."""
    from fmicpem.diagnosis.records import noise_level

    rms = scales(record, replayer.compared)
    wander = replayer.wander(record)
    out = {}
    for s in replayer.compared:
        w = wander[s][np.isfinite(wander[s])]
        spread = float(np.hypot(noise_level(record.signals[s], record.dt), np.sqrt(np.mean(w ** 2)) if len(w) else 0))
        out[s] = max(spread, floor * rms[s])
    return out


def scales(record: Record, signals: Iterable[str]) -> dict[str, float]:
    """RMS of each measured signal (1 where it is zero): the unit in which residuals are compared."""
    out = {}
    for s in signals:
        rms = float(np.sqrt(np.nanmean(record.signals[s] ** 2)))
        out[s] = rms if rms > 0 else 1.0
    return out
