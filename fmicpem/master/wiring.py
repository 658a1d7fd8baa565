"""What a run exchanges with each FMU, checked against the model descriptions before anything is instantiated.

Rules (each violation is a one-line :class:`SystemDescriptionError`, or :class:`FMUError` for an unusable
archive, raised by :class:`~fmicpem.master.CoSimulation` before the run):

* the system passes :meth:`System.validate` with its FMUs (known components and variables, an output at the
  start and an input at the end of every connection, settable parameters);
* connected, excited and recorded variables are 64-bit floats (FMI 2.0 ``Real``, FMI 3.0 ``Float64``);
* an excited port is an input that no connection drives; parameter overrides name existing variables;
* an input neither connected nor excited keeps its start value, so it must declare one in the model
  description or be given one in the component's parameters (FMI requires a start value on every input,
  but not every tool writes one); otherwise the error names the component and the variable.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from fmicpem.fmu.instance import REAL_TYPES, capabilities, read_description
from fmicpem.system.model import System, SystemDescriptionError, parse_port


@dataclass
class Wiring:
    """The variables each component exchanges, in the order the master's buffers hold them.

    ``inputs[c]``: the inputs driven by connections (in connection order), then the excited ones;
    ``outputs[c]``: the outputs read after every pass (connection starts, then the other recorded ones);
    ``sources[i]`` / ``targets[i]``: ``(component, position in outputs / inputs)`` of connection ``i``;
    ``excited[c]``: the excitation keys ``"comp.input"`` driving the trailing inputs of ``c``, in order;
    ``recorded``: the extra recorded ports ``(component, variable)``; ``capabilities[c]``: ``(can_rollback,
    can_interpolate)`` of its FMU (see :func:`~fmicpem.fmu.instance.capabilities`).
    """

    order: list[str]
    paths: dict[str, Path]
    parameters: dict[str, dict]
    inputs: dict[str, list[str]]
    outputs: dict[str, list[str]]
    sources: list[tuple[str, int]]
    targets: list[tuple[str, int]]
    excited: dict[str, list[str]]
    recorded: list[tuple[str, str]]
    capabilities: dict[str, tuple[bool, bool]]


def _fail(message: str) -> None:
    raise SystemDescriptionError(message)


def wire(system: System, order: list[str] | None, excitation: list[str], record: list[str],
         parameters: dict[str, dict]) -> Wiring:
    """Check ``system`` and the run's ports against the FMUs; return the :class:`Wiring` of the run."""
    names = [c.name for c in system.components]
    if not names:
        _fail(f"system '{system.name}' has no component")
    order = list(order or names)
    if sorted(order) != sorted(names):
        _fail(f"settings: order {order} must list every component once: {names}")
    unknown = set(parameters) - set(names)
    if unknown:
        _fail(f"parameters given for unknown component(s): {', '.join(sorted(unknown))}")
    system.validate()
    paths = {n: system.fmu_path(n) for n in names}
    descriptions = {n: read_description(paths[n]) for n in names}
    system.validate(check_fmus=True)
    variables = {n: {v.name: v for v in d.modelVariables} for n, d in descriptions.items()}

    def real(comp: str, var: str, role: str) -> None:
        if var not in variables[comp]:
            _fail(f"{role}: component '{comp}' ({paths[comp].name}) has no variable '{var}'")
        vtype = variables[comp][var].type
        if vtype not in REAL_TYPES:
            _fail(f"{role}: {comp}.{var} is {vtype}; only Real (FMI 2.0) or Float64 (FMI 3.0) signals are exchanged")

    conns = system.connections
    inputs = {n: [c.end[1] for c in conns if c.end[0] == n] for n in names}
    for c in conns:
        real(*c.start, f"connection {c.name}")
        real(*c.end, f"connection {c.name}")
    excited: dict[str, list[str]] = {n: [] for n in names}
    for key in excitation:
        comp, var = parse_port(key)
        if comp not in names:
            _fail(f"excitation {key}: unknown component '{comp}'")
        real(comp, var, f"excitation {key}")
        if variables[comp][var].causality != "input":
            _fail(f"excitation {key}: '{var}' has causality '{variables[comp][var].causality}', not input")
        if var in inputs[comp]:
            _fail(f"excitation {key}: the input is already driven by a connection")
        excited[comp].append(key)
        inputs[comp].append(var)
    merged = {n: {**system.component(n).parameters, **parameters.get(n, {})} for n in names}
    for comp, values in parameters.items():
        for var in values:
            if var not in variables[comp]:
                _fail(f"parameters: component '{comp}' ({paths[comp].name}) has no variable '{var}'")
    for comp in names:
        for var, v in variables[comp].items():
            if v.causality == "input" and v.start is None and var not in inputs[comp] and var not in merged[comp]:
                _fail(f"component '{comp}' ({paths[comp].name}): input '{var}' is neither connected nor excited and "
                      "has no start value; connect it, excite it or give it a value in the component's parameters")
    for spec in system.chains:
        sources = sorted({system.connection(name).start[0] for name in spec.connections})
        if len(sources) != 1:
            _fail(f"chain '{spec.name}': its connections come from several components ({', '.join(sources)}); "
                  "a chain must have one source")
    outputs = {n: list(dict.fromkeys(c.start[1] for c in conns if c.start[0] == n)) for n in names}
    columns = {f"{p[0]}.{p[1]}" for c in conns for p in (c.start, c.end)} | set(excitation)
    recorded = []
    for key in dict.fromkeys(record):
        comp, var = parse_port(key)
        if comp not in names:
            _fail(f"record {key}: unknown component '{comp}'")
        real(comp, var, f"record {key}")
        if key not in columns:
            recorded.append((comp, var))
            outputs[comp].append(var)
    return Wiring(
        order=order, paths=paths, parameters=merged, inputs=inputs, outputs=outputs,
        sources=[(c.start[0], outputs[c.start[0]].index(c.start[1])) for c in conns],
        targets=[(c.end[0], inputs[c.end[0]].index(c.end[1])) for c in conns],
        excited=excited, recorded=recorded,
        capabilities={n: capabilities(d) for n, d in descriptions.items()})
