"""Iterative co-simulation master: thesis Algorithm 1 (and Algorithm 2 as its Gauss-Seidel case).

On the synchronisation grid t_n = n dt every FMU is stepped from t_n to t_n+1 with its coupled inputs ramped
linearly from u(t_n) to the current iterate u^(k)(t_n+1) (fmi2SetRealInputDerivatives, Algorithm 1 line 11);
the outputs y(t_n+1) pass through the connections' artefact chains to give u^(k+1)(t_n+1) (line 14, identity
for the emulated system, line 15); FMUs and chains are rolled back and the step is repeated until every
received signal changes by at most abs_tol + rel_tol |u| between two passes (line 8), or max_iterations
passes. The first pass ramps to u(t_n) (line 6). Gauss-Seidel feeds each FMU the values produced earlier in
the same pass (component order = ``order``, as Algorithm 2); Jacobi uses the previous pass's values for all
FMUs. Before the first step the algebraic loop at t = 0 (lines 1-3) is iterated the same way without
stepping. Excited inputs follow their time function, ramped between grid values like coupled inputs.

An FMU that cannot roll back makes the coupling non-iterative (one pass per step); an FMU that cannot
interpolate inputs (or ``hold_inputs``) holds each input at its latest iterate over the step, and excited
inputs at their value at t_n+1. Both are reported once, as a warning and in :attr:`CoSimulationResult.notes`.
A system without connections is stepped once per step, without saving FMU states.

Artefact chains are rolled back with the FMUs at every pass; their random realisations are drawn once per
run from (seed, chain name, block) and indexed by step, so iterating never re-draws them and a run is
reproducible bitwise for the same inputs.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable, Collection
from dataclasses import dataclass, field
from operator import mul

import numpy as np

from fmicpem.artefacts import ArtefactChain
from fmicpem.fmu.instance import FMUError, FMUInstance
from fmicpem.master.acceleration import Broyden, Relaxation
from fmicpem.master.observer import Recorder
from fmicpem.master.result import CoSimulationResult
from fmicpem.master.slave import Slave
from fmicpem.master.wiring import Wiring, wire
from fmicpem.system.model import System

Excitation = Callable[[np.ndarray], np.ndarray]


@dataclass
class MasterSettings:
    """Numerical settings of Algorithm 1.

    dt: synchronisation step [s]; t_end: duration T [s] (a multiple of dt); max_iterations: passes per step;
    method: "gauss-seidel" or "jacobi"; order: component order for Gauss-Seidel (default: system order);
    seed: seed of every random artefact realisation; blowup: a coupled or recorded signal whose magnitude
    exceeds this (in its unit) marks the run unstable; blowup_bounds: bounds of single signals,
    {"component.variable": bound > 0 in the signal's unit}, for connection ports (sent or received values)
    and recorded outputs: the smaller of it and ``blowup`` applies (empty: ``blowup`` alone; a Study sets them
    for its artefact runs from its emulated run, see fmicpem.study.bounds); comparing with them never changes
    a value, so a run inside them is bitwise the same as without; record: extra "component.variable" outputs
    to record (quantities of interest); hold_inputs: hold every input over a step even where the FMU could ramp it
    (to compare with FMUs that cannot interpolate); relaxation: under-relaxation factor omega in (0, 1] of
    the iterates, u_in <- u_in + omega (u_out - u_in) (1: none, the thesis's Algorithm 1); aitken: adapt
    omega at every pass by Aitken's Delta^2 rule on the residual scaled by the tolerances (starting from
    ``relaxation``). Relaxation changes the path to the fixed point, not the fixed point: it makes
    iterations converge where two substructures of similar impedance meet (e.g. a cable cut in two). A step
    computed in one pass (non-iterative coupling, or max_iterations = 1) is not relaxed: there is no next
    pass to feed, and relaxing its outputs would filter the coupled signals.
    broyden: Newton iterations on the iteration variables with a Broyden Jacobian carried across steps
    (fmicpem.master.acceleration.Broyden; about 3 passes per step on the cut cable, against 3.7 with Aitken).
    extrapolate: start each step's iterations from the polynomial extrapolation of order p = extrapolate
    through u(t_n), ..., u(t_n-p) instead of u(t_n) (Algorithm 1 line 6): 0 (or False) none, 1 (or True)
    linear 2 u(t_n) - u(t_n-1), 2 quadratic, 3 cubic; fewer passes on smooth signals (the emulated cut cable:
    2.9, 2.3, 2.0 passes per step for p = 1, 2, 3), more on noisy ones; the same fixed point within the
    tolerances. The first steps use the highest order their history allows.
    iterate: False computes each step in one pass, as when an FMU cannot roll back, even where all can (the
    initial loop at t = 0 is still iterated): to replay part of a model that the master couples without
    iterating as the whole ran.
    """

    dt: float
    t_end: float
    max_iterations: int = 100
    method: str = "gauss-seidel"
    order: list[str] | None = None
    seed: int = 0
    blowup: float = 1e15
    blowup_bounds: dict[str, float] = field(default_factory=dict)
    record: list[str] = field(default_factory=list)
    hold_inputs: bool = False
    relaxation: float = 1.0
    aitken: bool = False
    extrapolate: int = 0
    broyden: bool = False
    iterate: bool = True

    def n_steps(self) -> int:
        """Number of synchronisation steps; ValueError if a setting is out of range."""
        if not (self.dt > 0 and np.isfinite(self.dt)):
            raise ValueError(f"settings: dt must be a positive number, got {self.dt}")
        n = round(self.t_end / self.dt)
        if n < 1 or abs(n * self.dt - self.t_end) > 1e-9 * max(self.t_end, 1.0):
            raise ValueError(f"settings: t_end = {self.t_end} s is not a positive multiple of dt = {self.dt} s")
        if self.method not in ("gauss-seidel", "jacobi"):
            raise ValueError(f"settings: method must be 'gauss-seidel' or 'jacobi', got {self.method!r}")
        if self.max_iterations < 1:
            raise ValueError(f"settings: max_iterations must be >= 1, got {self.max_iterations}")
        if not self.blowup > 0:
            raise ValueError(f"settings: blowup must be > 0, got {self.blowup}")
        bad = [name for name, bound in self.blowup_bounds.items() if not bound > 0]
        if bad:
            raise ValueError(f"settings: blowup_bounds must be > 0, got {bad[0]} = {self.blowup_bounds[bad[0]]}")
        if self.extrapolate not in (0, 1, 2, 3):
            raise ValueError(f"settings: extrapolate must be 0-3 (or true / false), got {self.extrapolate!r}")
        if not 0 < self.relaxation <= 1:
            raise ValueError(f"settings: relaxation must be in (0, 1], got {self.relaxation}")
        return n

    def bound(self, signal: str) -> float:
        """The largest magnitude ``signal`` ("component.variable") may take in a run [its unit]."""
        return min(self.blowup, self.blowup_bounds.get(signal, math.inf))


class CoSimulation:
    """Co-simulation of ``system`` with ``settings``; ``excitation`` maps "component.input" to f(t) (vectorised,
    t in s, one value per grid instant). ``parameters`` overrides component parameters: {component: {variable:
    value}}. ``late``: excitation keys fed as a non-iterative step feeds a coupled input that its single pass
    reads before it is produced: over step t_n -> t_n+1 an FMU that cannot interpolate holds u(t_n) (or, with
    ``settings.extrapolate``, its extrapolation to t_n+1) instead of u(t_n+1), and one that can ramps from
    u(t_n) to that value (to replay such an input from its samples as the run fed it). Everything that can be
    checked without running (system, FMU archives, ports, types, start values, excitation values) is checked
    here: SystemDescriptionError, FMUError or ValueError with a one-line message.
    """

    def __init__(self, system: System, settings: MasterSettings, excitation: dict[str, Excitation] | None = None,
                 parameters: dict[str, dict] | None = None, late: Collection[str] = ()):
        self.system, self.settings = system, settings
        self.excitation = dict(excitation or {})
        self.parameters = parameters or {}
        unknown = sorted(set(late) - set(self.excitation))
        if unknown:
            raise ValueError(f"late input {unknown[0]}: not an excited input")
        self.late = set(late)
        self.n_steps = settings.n_steps()
        self.wiring: Wiring = wire(system, settings.order, list(self.excitation), settings.record, self.parameters)
        t = np.arange(self.n_steps + 1) * settings.dt
        self.excitation_values: dict[str, np.ndarray] = {}
        for key, func in self.excitation.items():
            values = np.asarray(func(t), dtype=float)
            if values.shape != t.shape or not np.all(np.isfinite(values)):
                raise ValueError(f"excitation {key}: must return one finite value per time instant")
            self.excitation_values[key] = values
        self.notes = self._notes()
        for note in self.notes:
            warnings.warn(note, stacklevel=2)

    def _notes(self) -> list[str]:
        w, notes = self.wiring, []
        s = self.settings
        fixed = [n for n in w.order if not w.capabilities[n][0]]
        accelerated = s.relaxation < 1 or s.aitken or s.broyden
        only = "max_iterations, relaxation and broyden apply" if accelerated else "max_iterations applies"
        if fixed:
            notes.append(f"non-iterative coupling: {', '.join(fixed)} cannot get/set its FMU state, so each step "
                         f"is computed in one pass ({only} only to the initial loop at t = 0)")
        elif not s.iterate and w.sources:
            notes.append(f"non-iterative coupling: each step is computed in one pass (settings.iterate = false; "
                         f"{only} only to the initial loop at t = 0)")
        if s.hold_inputs:
            notes.append("inputs are held at their latest value over each step (settings.hold_inputs)")
        else:
            held = [n for n in w.order if w.inputs[n] and not w.capabilities[n][1]]
            if held:
                notes.append(f"{', '.join(held)} cannot interpolate inputs: they are held at their latest value "
                             "over each step instead of ramped")
        return notes

    def run(self, progress: Callable[[float], None] | None = None) -> CoSimulationResult:
        """Run Algorithm 1 over [0, t_end]; ``progress(fraction)`` is called every 1 %.

        Never raises for FMU failures or instability: see ``status`` and ``message`` of the result.
        """
        started = time.perf_counter()
        recorder = Recorder(self.system, self.wiring, self.excitation_values)
        status, message, loop = "failed", "", None
        try:
            loop = _Loop(self, recorder)
            status, message = loop.execute(progress)
        except FMUError as exc:
            message = str(exc)
        finally:
            if loop is not None:
                loop.close()
        notes = list(self.notes)
        if recorder.non_converged and status == "ok":
            notes.append(f"{len(recorder.non_converged)} step(s) reached max_iterations without converging")
        return recorder.result(self.settings.dt, status, message, notes, time.perf_counter() - started)


class _Stop(Exception):
    """Ends a run early with a status ("unstable" or "failed") and a one-line message."""

    def __init__(self, status: str, message: str):
        super().__init__(message)
        self.status, self.message = status, message


class _Node:
    """One slave and where its inputs come from and its outputs go (indices into the connection lists)."""

    __slots__ = ("slave", "inputs", "direct", "groups", "n_coupled", "exc", "exc_start", "exc_slopes", "ramped",
                 "has_inputs")

    def __init__(self, slave: Slave, inputs: list[tuple[int, int]], direct: list[tuple[int, int]],
                 groups: list[tuple[ArtefactChain, list[int], list[int]]], exc: np.ndarray | None,
                 dt: float, late: np.ndarray | None = None, extrapolate: int = 0):
        self.slave, self.inputs, self.direct, self.groups = slave, inputs, direct, groups
        self.n_coupled, self.has_inputs, self.ramped = len(inputs), bool(slave.input_names), False
        # excited inputs, as one Python list per input (a list per step would make thousands of small containers
        # per run, whose allocation sets off the garbage collector: it took 90 % of building them): the values
        # held over step n (entry n + 1; entry 0 at t = 0), and where a ramp over step n starts (u(t_n)) with
        # its slope [unit/s]; ``late`` columns as CoSimulation says
        self.exc = self.exc_start = self.exc_slopes = None
        if exc is not None:
            fed = exc.copy()
            if late is not None and late.any():
                fed[:, late] = _non_iterative_feed(exc[:, late], extrapolate)
            self.exc, self.exc_start = fed.T.tolist(), exc[:-1].T.tolist()
            self.exc_slopes = ((fed[1:] - exc[:-1]) / dt).T.tolist()


class _Loop:
    """The state of one run: slaves, connection values and the artefact chains."""

    def __init__(self, cosim: CoSimulation, recorder: Recorder):
        s, w, system = cosim.settings, cosim.wiring, cosim.system
        self.dt, self.n_steps, self.settings, self.recorder = s.dt, cosim.n_steps, s, recorder
        self.system, self.sources = system, w.sources
        self.slaves: dict[str, Slave] = {}
        self._instances: list[FMUInstance] = []
        try:
            self._setup(cosim, recorder)
        except BaseException:
            self.close()
            raise

    def _setup(self, cosim: CoSimulation, recorder: Recorder) -> None:
        s, w, system = cosim.settings, cosim.wiring, cosim.system
        for comp in system.components:
            self._instances.append(FMUInstance(w.paths[comp.name], comp.name, w.parameters[comp.name]))
            self.slaves[comp.name] = Slave(self._instances[-1], w.inputs[comp.name], w.outputs[comp.name],
                                           s.hold_inputs)
        self.iterative = s.iterate and all(sl.rollback for sl in self.slaves.values())
        self.order = [self.slaves[n] for n in w.order]
        self.chains, groups = self._chains(system, w, s.seed)
        n_conn = len(system.connections)
        self.nodes = []
        for name, sl in zip(w.order, self.order):
            inputs = sorted((pos, i) for i, (comp, pos) in enumerate(w.targets) if comp == name)
            chained = {i for _, _, conns in groups.get(name, []) for i in conns}
            direct = [(pos, i) for i, (comp, pos) in enumerate(w.sources) if comp == name and i not in chained]
            exc = (np.column_stack([cosim.excitation_values[k] for k in w.excited[name]])
                   if w.excited[name] else None)
            late = np.array([k in cosim.late for k in w.excited[name]], dtype=bool)
            self.nodes.append(_Node(sl, inputs, direct, groups.get(name, []), exc, self.dt, late, int(s.extrapolate)))
        tolerances = [system.tolerances(c.name) for c in system.connections]
        self.abs_tol, self.rel_tol = [a for a, _ in tolerances], [r for _, r in tolerances]
        # the iteration variables: connections read before they are produced in a pass (all for Jacobi)
        position = {name: p for p, name in enumerate(w.order)}
        unknowns = [i for i, ((src, _), (dst, _)) in enumerate(zip(w.sources, w.targets))
                    if s.method == "jacobi" or position[dst] <= position[src]]
        if s.broyden:
            self.relax = Broyden(s.relaxation, self.abs_tol, unknowns)
        elif s.relaxation < 1 or s.aitken:
            self.relax = Relaxation(s.relaxation, s.aitken, self.abs_tol, unknowns)
        else:
            self.relax = None
        self.u_now, self.u_next, self.previous = [0.0] * n_conn, [0.0] * n_conn, [0.0] * n_conn
        self.history: list[list[float]] = []  # u(t_n-1), u(t_n-2), ...: the extrapolation's past values
        # bounds of the received values u (by connection) and of the recorded columns, in their units
        self.bounds = [s.bound(f"{c.end[0]}.{c.end[1]}") for c in system.connections]
        self.recorded_bounds = [s.bound(column) for column in recorder.live_columns]
        recorder.bind({n: sl.outputs for n, sl in self.slaves.items()}, self.u_now)

    def _chains(self, system: System, w: Wiring, seed: int) -> tuple[list[ArtefactChain], dict[str, list]]:
        """The chains of the run, reset, and per source component: (chain, output positions, connections)."""
        index = {c.name: i for i, c in enumerate(system.connections)}
        chains, groups = [], {}
        for spec in system.chains:
            conns = [index[name] for name in spec.connections]
            source = w.sources[conns[0]][0]
            chain = ArtefactChain.from_specs(spec.artefacts)
            chain.reset(self.dt, self.n_steps, seed, spec.name, width=len(conns))
            chains.append(chain)
            groups.setdefault(source, []).append((chain, [w.sources[i][1] for i in conns], conns))
        return chains, groups

    # -- failures ---------------------------------------------------------------------------------------------
    def _unstable(self, signal: str, value: float, bound: float, t: float) -> _Stop:
        """The stop for ``signal`` = ``value`` beyond ``bound`` at time ``t`` [s], naming where the bound is set."""
        where = "blowup" if bound == self.settings.blowup else "its bound (blowup_bounds)"
        return _Stop("unstable", f"unstable coupling: {signal} = {value:.6g} exceeds {where} = {bound:g} "
                                 f"at t = {t:.6g} s")

    def _bad_signal(self, i: int, value: float, t: float) -> _Stop:
        """The stop for a received value outside its bound on connection ``i`` at time ``t`` [s]."""
        c = self.system.connections[i]
        if math.isfinite(value):
            return self._unstable(c.name, value, self.bounds[i], t)
        comp, pos = self.sources[i]
        sent = self.slaves[comp].outputs[pos]
        if math.isfinite(sent):
            return _Stop("failed", f"artefact chain '{c.chain}' made {value} of {c.start[0]}.{c.start[1]} = "
                                   f"{sent:.6g} on {c.name} at t = {t:.6g} s")
        return self._bad_output(comp, c.start[1], sent, t)

    def _bad_output(self, comp: str, var: str, value: float, t: float) -> _Stop:
        if math.isfinite(value):
            return self._unstable(f"{comp}.{var}", value, self.settings.bound(f"{comp}.{var}"), t)
        path = self.slaves[comp].instance.path.name
        return _Stop("failed", f"{path}: component {comp}: output '{var}' is {value} at t = {t:.6g} s")

    # -- the algorithm ----------------------------------------------------------------------------------------
    def _begin(self, n: int, stepping: bool) -> None:
        """Inputs that do not change over the passes of a step: ramp starts u(t_n) and excitation."""
        u_now = self.u_now
        for node in self.nodes:
            sl = node.slave
            node.ramped = ramped = stepping and sl.interpolate
            values, slopes, m = sl.values, sl.slopes, node.n_coupled
            if ramped:
                for j, c in node.inputs:
                    values[j] = u_now[c]
            elif not stepping:
                for j in range(len(slopes)):
                    slopes[j] = 0.0
            if node.exc is not None:
                columns, k = (node.exc, n) if not stepping else (node.exc_start, n) if ramped else (node.exc, n + 1)
                for j, column in enumerate(columns, m):
                    values[j] = column[k]
                if ramped:
                    for j, column in enumerate(node.exc_slopes, m):
                        slopes[j] = column[n]

    def _pass(self, t: float, k_out: int, ramp: list[float], stepping: bool) -> None:
        """One pass over the slaves in order: set inputs, step, read, propagate into ``u_next``."""
        dt, u_now, u_next, bounds = self.dt, self.u_now, self.u_next, self.bounds
        for node in self.nodes:
            sl = node.slave
            if node.ramped:
                slopes = sl.slopes
                for j, c in node.inputs:
                    slopes[j] = (ramp[c] - u_now[c]) / dt
            else:
                values = sl.values
                for j, c in node.inputs:
                    values[j] = ramp[c]
            if node.has_inputs:
                sl.set_inputs(t)
            if stepping:
                sl.step(t, dt)
            sl.read()
            out = sl.outputs
            for p, c in node.direct:
                v = out[p]
                if not abs(v) <= bounds[c]:
                    raise self._bad_signal(c, v, t + dt * stepping)
                u_next[c] = v
            for chain, positions, conns in node.groups:
                for c, v in zip(conns, chain.step_values(k_out, [out[p] for p in positions])):
                    if not abs(v) <= bounds[c]:
                        raise self._bad_signal(c, v, t + dt * stepping)
                    u_next[c] = v

    def _iterate(self, n: int, stepping: bool) -> tuple[int, float, bool]:
        """Step n -> n+1 (or, not stepping, the initial algebraic loop at n = 0).

        Returns (passes, residual, converged); a non-iterative step counts as converged.
        """
        s, t = self.settings, n * self.dt
        if stepping and not self.u_now:  # no connections: one pass, nothing to converge or to roll back
            self._begin(n, True)
            self._pass(t, n + 1, self.u_next, True)
            return 1, 0.0, True
        k_out = n + 1 if stepping else 0
        iterative = self.iterative or not stepping
        passes = s.max_iterations if iterative else 1
        rollback = stepping and passes > 1
        u_now, u_next, previous = self.u_now, self.u_next, self.previous
        self._begin(n, stepping)
        if rollback:
            for sl in self.order:
                sl.save()
        chain_states = [chain.get_state() for chain in self.chains]
        order = min(int(s.extrapolate), len(self.history)) if stepping else 0
        u_next[:] = _extrapolate([u_now, *self.history[:order]]) if order else u_now
        previous[:] = u_next
        if s.extrapolate and stepping:
            self.history = [list(u_now), *self.history[:int(s.extrapolate) - 1]]
        jacobi = s.method == "jacobi"
        worst, converged = 0.0, False
        if self.relax is not None:
            self.relax.start_step()
        for k in range(passes):
            if k:
                for chain, state in zip(self.chains, chain_states):
                    chain.set_state(state)
                if rollback:
                    for sl in self.order:
                        sl.restore()
            self._pass(t, k_out, list(u_next) if jacobi else u_next, stepping)
            worst, converged = 0.0, True
            for v, p, a, r in zip(u_next, previous, self.abs_tol, self.rel_tol):
                d = abs(v - p)
                if d > worst:
                    worst = d
                if d > a + r * abs(v):
                    converged = False
            if converged:
                break
            if self.relax is not None and passes > 1:  # one pass: no next pass to feed, nothing to relax
                self.relax.update(k, u_next, previous)
            previous[:] = u_next
        u_now[:] = u_next
        if self.relax is not None:
            self.relax.end_step()
        return k + 1, worst, converged or not iterative

    def _record(self, n: int, passes: int, residual: float, converged: bool) -> None:
        bad = self.recorder.record(passes, residual, converged, self.recorded_bounds)
        if bad is not None:
            comp, _, var = bad[0].partition(".")
            raise self._bad_output(comp, var, bad[1], n * self.dt)

    def execute(self, progress: Callable[[float], None] | None) -> tuple[str, str]:
        """Run all steps; return (status, message)."""
        try:
            self._record(0, *self._iterate(0, stepping=False))
            every = max(1, self.n_steps // 100)
            for n in range(self.n_steps):
                self._record(n + 1, *self._iterate(n, stepping=True))
                if progress is not None and (n + 1) % every == 0:
                    progress((n + 1) / self.n_steps)
        except _Stop as stop:
            return stop.status, stop.message
        return "ok", ""

    def close(self) -> None:
        """Free the FMU states and instances (also of a partly set-up run)."""
        for sl in self.slaves.values():
            sl.close()
        for instance in self._instances:
            instance.close()


_EXTRAPOLATION_WEIGHTS = {p: [(-1) ** j * math.comb(p + 1, j + 1) for j in range(p + 1)] for p in range(4)}
"""Per order p (0-3, the range ``settings.extrapolate`` accepts): the weights of :func:`_extrapolate`."""


def _non_iterative_feed(values: np.ndarray, extrapolate: int) -> np.ndarray:
    """What a non-iterative step feeds an input that its single pass reads before it is produced, given the
    input's values u on the grid (along axis 0): entry n + 1 (the value at the end of step n) is u(t_n), or with
    ``extrapolate`` = p the extrapolation of u(t_n), ..., u(t_n-p) to t_n+1 (:func:`_extrapolate`, with the
    points there are in the first steps, as in :meth:`_Loop._iterate`); entry 0 is u(t_0), the initial loop
    being iterated."""
    u, p = np.asarray(values, dtype=float), int(extrapolate)
    out = u.copy()
    for n in range(min(p, len(u) - 1)):
        out[n + 1] = sum(w * u[n - j] for j, w in enumerate(_EXTRAPOLATION_WEIGHTS[n]))
    if len(u) > p + 1:
        out[p + 1:] = sum(w * u[p - j:len(u) - 1 - j] for j, w in enumerate(_EXTRAPOLATION_WEIGHTS[p]))
    return out


def _extrapolate(values: list[list[float]]) -> list[float]:
    """The polynomial through ``values`` = [u(t_n), u(t_n-1), ..., u(t_n-p)] (equal steps) evaluated at
    t_n+1: sum_j (-1)^j C(p+1, j+1) u(t_n-j), e.g. 2 u_n - u_n-1 for p = 1."""
    weights = _EXTRAPOLATION_WEIGHTS[len(values) - 1]
    return [sum(map(mul, weights, column)) for column in zip(*values)]
