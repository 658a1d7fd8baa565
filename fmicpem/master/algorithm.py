"""Iterative co-simulation master: thesis Algorithm 1 (and Algorithm 2 as its Gauss-Seidel case).

On the synchronisation grid t_n = n dt every FMU is stepped from t_n to t_n+1 with its coupled inputs ramped
linearly from u(t_n) to the current iterate u^(k)(t_n+1) (fmi2SetRealInputDerivatives, Algorithm 1 line 11);
the outputs y(t_n+1) pass through the connections' artefact chains to give u^(k+1)(t_n+1) (line 14, identity
for the emulated system, line 15); FMUs and chains are rolled back and the step is repeated until every
received signal changes by at most abs_tol + rel_tol |u| between two iterations (line 8), or max_iterations.
Gauss-Seidel feeds each FMU the values produced earlier in the same iteration (component order = ``order``);
Jacobi uses the previous iteration's values for all FMUs.

An FMU that cannot roll back makes the coupling non-iterative (one pass per step); an FMU that cannot
interpolate inputs holds each input at its latest iterate over the step. Both are reported once, as a
warning and in :attr:`CoSimulationResult.notes`.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from fmicpem.fmu.instance import FMUError, FMUInstance
from fmicpem.master.result import CoSimulationResult
from fmicpem.master.slave import Slave
from fmicpem.system.model import System, SystemDescriptionError, parse_port

Excitation = Callable[[np.ndarray], np.ndarray]


@dataclass
class MasterSettings:
    """Numerical settings of Algorithm 1.

    dt: synchronisation step [s]; t_end: duration T [s] (a multiple of dt); max_iterations: per step;
    method: "gauss-seidel" or "jacobi"; order: component order for Gauss-Seidel (default: system order);
    seed: seed of every random artefact realisation; blowup: a signal whose magnitude exceeds this marks
    the run unstable; record: extra "component.variable" outputs to record (quantities of interest).
    """

    dt: float
    t_end: float
    max_iterations: int = 100
    method: str = "gauss-seidel"
    order: list[str] | None = None
    seed: int = 0
    blowup: float = 1e15
    record: list[str] = field(default_factory=list)

    def n_steps(self) -> int:
        """Number of synchronisation steps; ValueError if t_end is not a positive multiple of dt."""
        if not (self.dt > 0 and np.isfinite(self.dt)):
            raise ValueError(f"settings: dt must be a positive number, got {self.dt}")
        n = round(self.t_end / self.dt)
        if n < 1 or abs(n * self.dt - self.t_end) > 1e-9 * max(self.t_end, 1.0):
            raise ValueError(f"settings: t_end = {self.t_end} s is not a positive multiple of dt = {self.dt} s")
        if self.method not in ("gauss-seidel", "jacobi"):
            raise ValueError(f"settings: method must be 'gauss-seidel' or 'jacobi', got {self.method!r}")
        if self.max_iterations < 1:
            raise ValueError(f"settings: max_iterations must be >= 1, got {self.max_iterations}")
        return n


@dataclass
class _Group:
    """Connections fed by one source slave through one chain (None: identity)."""

    chain: object | None
    connections: np.ndarray  # indices into the connection arrays
    source_positions: np.ndarray  # positions of their start variables in the source slave's outputs


class CoSimulation:
    """Co-simulation of ``system`` with ``settings``; ``excitation`` maps "component.input" to f(t).

    ``parameters`` overrides component parameters: {component: {variable: value}}.
    """

    def __init__(self, system: System, settings: MasterSettings, excitation: dict[str, Excitation] | None = None,
                 parameters: dict[str, dict] | None = None):
        self.system, self.settings = system, settings
        self.excitation = dict(excitation or {})
        self.parameters = parameters or {}
        self.n_steps = settings.n_steps()
        unknown = set(self.parameters) - {c.name for c in system.components}
        if unknown:
            raise SystemDescriptionError(f"parameters given for unknown component(s): {', '.join(sorted(unknown))}")

    def run(self, progress: Callable[[float], None] | None = None) -> CoSimulationResult:
        """Run Algorithm 1 over [0, t_end]; never raises for FMU failures or instability (see result.status)."""
        started = time.perf_counter()
        loop = _Loop(self)
        try:
            loop.execute(progress)
        except FMUError as exc:
            loop.status, loop.message = "failed", str(exc)
        finally:
            loop.close()
        return loop.result(time.perf_counter() - started)


class _Loop:
    """The state of one run: slaves, connection arrays, chains and the recording buffers."""

    def __init__(self, cosim: CoSimulation):
        s, system = cosim.settings, cosim.system
        self.dt, self.n_steps, self.settings = s.dt, cosim.n_steps, s
        self.status, self.message, self.notes = "ok", "", []
        names = [c.name for c in system.components]
        order = s.order or names
        if sorted(order) != sorted(names):
            raise SystemDescriptionError(f"settings: order {order} must list every component once: {names}")
        conns = system.connections
        self.n_conn = len(conns)
        inputs = {n: [c.end[1] for c in conns if c.end[0] == n] for n in names}
        exc_ports = [parse_port(p) for p in cosim.excitation]
        for comp, var in exc_ports:
            if comp not in names:
                raise SystemDescriptionError(f"excitation: unknown component '{comp}' in '{comp}.{var}'")
            inputs[comp].append(var)
        recorded = [parse_port(p) for p in s.record]
        outputs = {n: list(dict.fromkeys([c.start[1] for c in conns if c.start[0] == n] +
                                         [v for comp, v in recorded if comp == n])) for n in names}
        self.slaves: dict[str, Slave] = {}
        try:
            for comp in system.components:
                params = {**comp.parameters, **cosim.parameters.get(comp.name, {})}
                instance = FMUInstance(system.fmu_path(comp.name), comp.name, params)
                self.slaves[comp.name] = Slave(instance, inputs[comp.name], outputs[comp.name])
        except Exception:
            self.close()
            raise
        self.order = [self.slaves[n] for n in order]
        self.iterative = all(sl.can_rollback for sl in self.order)
        if not self.iterative:
            self._note("non-iterative coupling: " + ", ".join(sl.name for sl in self.order if not sl.can_rollback)
                       + " cannot get/set its FMU state, so steps are not iterated")
        for sl in self.order:
            if not sl.can_interpolate and sl.inputs.names:
                self._note(f"{sl.name} cannot interpolate inputs: they are held at their latest value over a step")
        # where each connection's received value goes: (slave, input position)
        self.targets = {n: (np.array([i for i, c in enumerate(conns) if c.end[0] == n], dtype=int)) for n in names}
        t = np.arange(self.n_steps + 1) * self.dt
        self.exc = {}
        for (comp, var), func in zip(exc_ports, cosim.excitation.values()):
            values = np.asarray(func(t), dtype=float)
            if values.shape != t.shape or not np.all(np.isfinite(values)):
                raise ValueError(f"excitation {comp}.{var}: must return one finite value per time instant")
            self.exc.setdefault(comp, []).append(values)
        self.exc = {k: np.array(v).T for k, v in self.exc.items()}  # (n_steps + 1, n_exc of that slave)
        self.groups = self._groups(system, outputs)
        self.abs_tol = np.array([system.tolerances(c.name)[0] for c in conns])
        self.rel_tol = np.array([system.tolerances(c.name)[1] for c in conns])
        self.u_now, self.u_next = np.zeros(self.n_conn), np.zeros(self.n_conn)
        self.columns, self.sources = self._recording(system, recorded, outputs)
        self.data = np.full((self.n_steps + 1, len(self.columns)), np.nan)
        self.iterations = np.zeros(self.n_steps + 1, dtype=np.int32)
        self.residual = np.zeros(self.n_steps + 1)
        self.last_step = -1

    def _note(self, text: str) -> None:
        warnings.warn(text, stacklevel=4)
        self.notes.append(text)

    def _groups(self, system: System, outputs: dict[str, list[str]]) -> dict[str, list[_Group]]:
        from fmicpem.artefacts import ArtefactChain

        index = {c.name: i for i, c in enumerate(system.connections)}
        groups: dict[str, list[_Group]] = {n: [] for n in self.slaves}
        chained = set()
        for spec in system.chains:
            idx = np.array([index[name] for name in spec.connections], dtype=int)
            sources = {system.connections[i].start[0] for i in idx}
            if len(sources) != 1:
                raise SystemDescriptionError(f"chain '{spec.name}': its connections come from several components "
                                             f"({', '.join(sorted(sources))}); a chain must have one source")
            src = sources.pop()
            chain = ArtefactChain.from_specs(spec.artefacts)
            chain.reset(self.dt, self.n_steps, self.settings.seed, spec.name)
            pos = np.array([outputs[src].index(system.connections[i].start[1]) for i in idx], dtype=int)
            groups[src].append(_Group(chain, idx, pos))
            chained.update(idx.tolist())
        for i, c in enumerate(system.connections):
            if i not in chained:
                pos = np.array([outputs[c.start[0]].index(c.start[1])], dtype=int)
                groups[c.start[0]].append(_Group(None, np.array([i]), pos))
        return groups

    def _recording(self, system: System, recorded, outputs):  # noqa: ANN001
        """Columns (unique port names) and, for each, where its value is found at a committed step."""
        columns, sources = [], []
        for i, c in enumerate(system.connections):
            for port, src in ((c.start, ("out", c.start[0], outputs[c.start[0]].index(c.start[1]))),
                              (c.end, ("conn", i))):
                name = f"{port[0]}.{port[1]}"
                if name not in columns:
                    columns.append(name)
                    sources.append(src)
        for comp, values in self.exc.items():
            for j, var in enumerate(self.slaves[comp].inputs.names[len(self.targets[comp]):]):
                columns.append(f"{comp}.{var}")
                sources.append(("exc", comp, j))
        for comp, var in recorded:
            name = f"{comp}.{var}"
            if name not in columns:
                columns.append(name)
                sources.append(("out", comp, outputs[comp].index(var)))
        return columns, sources

    # -- the algorithm -------------------------------------------------------------------------------------
    def _chain_states(self) -> list:
        return [g.chain.get_state() if g.chain is not None else None for gs in self.groups.values() for g in gs]

    def _restore_chains(self, states: list) -> None:
        for g, s in zip((g for gs in self.groups.values() for g in gs), states):
            if g.chain is not None:
                g.chain.set_state(s)

    def _propagate(self, slave: Slave, k: int, target: np.ndarray) -> None:
        """Outputs of ``slave`` at grid index k through its groups' chains into ``target``."""
        y = slave.outputs.values
        for g in self.groups[slave.name]:
            x = y[g.source_positions]
            target[g.connections] = x if g.chain is None else g.chain.step(k, x)

    def _set_inputs(self, slave: Slave, n: int, ramp_end: np.ndarray, stepping: bool) -> None:
        idx = self.targets[slave.name]
        m = len(idx)
        start = self.u_now[idx]
        end = ramp_end[idx]
        if slave.can_interpolate or not stepping:
            slave.inputs.values[:m] = start if stepping else end
            slave.slopes[:m] = (end - start) / self.dt if stepping else 0.0
        else:
            slave.inputs.values[:m] = end
        exc = self.exc.get(slave.name)
        if exc is not None:
            slave.inputs.values[m:] = exc[n] if (stepping and slave.can_interpolate) else exc[min(n + stepping, self.n_steps)]
            slave.slopes[m:] = (exc[n + 1] - exc[n]) / self.dt if stepping else 0.0
        slave.set_inputs()

    def _iterate(self, n: int, stepping: bool) -> bool:
        """Iterate step n -> n+1 (or the initial algebraic loop at n = 0 when not stepping); True if converged."""
        s, t = self.settings, n * self.dt
        k_out = n + 1 if stepping else 0
        iterative = self.iterative or not stepping
        if stepping and self.iterative:
            for sl in self.order:
                sl.save()
        chains = self._chain_states()
        self.u_next[:] = self.u_now
        previous = self.u_now.copy()
        converged, worst = False, np.inf
        for k in range(s.max_iterations if iterative else 1):
            if k > 0:
                self._restore_chains(chains)
                if stepping:
                    for sl in self.order:
                        sl.restore()
            ramp = self.u_next.copy() if s.method == "jacobi" else self.u_next
            for sl in self.order:
                self._set_inputs(sl, n, ramp, stepping)
                if stepping:
                    sl.step(t, self.dt)
                sl.read()
                self._propagate(sl, k_out, self.u_next)
            delta = np.abs(self.u_next - previous)
            worst = float(delta.max()) if self.n_conn else 0.0
            if not np.all(np.isfinite(self.u_next)) or np.any(np.abs(self.u_next) > s.blowup):
                self.status = "unstable"
                self.message = f"coupled signals blew up at t = {t + self.dt * stepping:.6g} s"
                break
            self.iterations[k_out] = k + 1
            if np.all(delta <= self.abs_tol + self.rel_tol * np.abs(self.u_next)):
                converged = True
                break
            previous[:] = self.u_next
        self.residual[k_out] = worst
        self.u_now[:] = self.u_next
        return converged or not iterative

    def _record(self, n: int) -> None:
        row = self.data[n]
        for j, src in enumerate(self.sources):
            if src[0] == "out":
                row[j] = self.slaves[src[1]].outputs.values[src[2]]
            elif src[0] == "conn":
                row[j] = self.u_now[src[1]]
            else:
                row[j] = self.exc[src[1]][n, src[2]]
        if not np.all(np.isfinite(row)) or np.any(np.abs(row) > self.settings.blowup):
            self.status = "unstable"
            self.message = f"recorded signals blew up at t = {n * self.dt:.6g} s"
        self.last_step = n

    def execute(self, progress: Callable[[float], None] | None) -> None:
        self.non_converged = []
        if not self._iterate(0, stepping=False):
            self.non_converged.append(0)
        self._record(0)
        every = max(1, self.n_steps // 100)
        for n in range(self.n_steps):
            if self.status != "ok":
                return
            if not self._iterate(n, stepping=True):
                self.non_converged.append(n + 1)
            if self.status != "ok":
                return
            self._record(n + 1)
            if progress is not None and (n + 1) % every == 0:
                progress((n + 1) / self.n_steps)

    def close(self) -> None:
        for sl in getattr(self, "slaves", {}).values():
            sl.close()

    def result(self, wall_time: float) -> CoSimulationResult:
        if getattr(self, "non_converged", None) and self.status == "ok":
            self.notes.append(f"{len(self.non_converged)} step(s) reached max_iterations without converging")
        return CoSimulationResult.from_arrays(
            self.dt, self.columns, self.data[: self.last_step + 1], self.iterations[: self.last_step + 1],
            self.residual[: self.last_step + 1], self.status, self.message, getattr(self, "non_converged", []),
            self.notes, wall_time)
