'''Reading a study file (TOML; the format is documented in ``docs/study-file.md``).

Example (thesis Sec. 3.3, see ``models/oscillator/study.toml``)::

    system = "system.ssd"                 # .ssd or .ssp, relative to this file

    [settings]                            # numerical settings of the master
    dt = 1e-3                             # synchronisation step [s]
    stop_time = 100.0                     # T [s]
    abs_tol = 2.22e-15                    # optional: system default epsilon_ij [signal unit]
    rel_tol = 0.0                         # optional
    max_iterations = 100                  # optional (default 100)
    method = "gauss-seidel"               # optional, or "jacobi"
    order = ["Sigma2", "Sigma1"]          # optional Gauss-Seidel order
    seed = 0                              # optional seed of random artefacts
    relaxation = 1.0                      # optional under-relaxation of the iterates (see MasterSettings)
    aitken = false                        # optional Aitken-adapted relaxation
    extrapolate = false                   # optional extrapolation of the first iterate: true (linear) or its order 0-3
    broyden = false                       # optional Broyden-Newton iterations (see MasterSettings)
    blowup_factor = 100.0                 # optional: artefact runs beyond 100 x the emulated run's signals are
                                          #   unstable (fmicpem.study.bounds); 0: only the absolute blowup

    [[theta]]                             # one per artefact parameter, in theta order
    name = "alpha_s"
    chain = "sensor"                      # or: component = "Sigma2" (an FMU parameter)
    artefact = "gain"                     # kind (unique in the chain) or 0-based position
    parameter = "factor"                  # optional when the artefact has one parameter
    # connection = "a.y->b.u"             # optional: one component of a per-component parameter
    distribution = { kind = "normal", mu = 1.0, sigma = 0.005 }   # or kind = "uniform", a, b
    nominal = 1.0                         # artefact-free value
    # scale = 1.0                         # optional: the parameter receives scale x theta (finite, non-zero)

    [[excitation]]                        # entries naming the same input add up
    input = "Sigma2.F"                    # "component.input"
    kind = "step"                         # constant | step | sine | chirp | multisine | csv, see
    value = 1.0                           #   fmicpem.study.excitation

    [[qoi]]
    name = "V2"
    signal = "Sigma2.v"                   # "component.variable"
    measure = "series"                    # optional: series | max | min | max_abs | mean | std | rms

    [[indicator]]
    name = "phi"
    kind = "fidelity"                     # over qoi = [...]; or kind = "power_mismatch", bond = "...",
    qoi = ["V2"]                          #   optional reference = "component" (default: effort sender)

    [reliability]
    phi_adm = 0.70                        # minimum admissible value of the indicator
    eps_adm = 1e-3                        # maximum admissible P[phi < phi_adm]
    indicator = "phi"                     # optional (default: the first indicator)
    censor = 0.3                          # optional: AK-MCS fits phi clipped below at this value (< phi_adm;
                                          #   unstable runs, capped far below, then do not tear the surrogate)

    [diagnosis]                           # optional: how measured records map to the model, for
                                          #   `fmicpem diagnose` (read by fmicpem.diagnosis.setup)

    [analysis]                            # optional: sizes and stopping rules of `fmicpem fidelity`,
    initial_size = 25                     #   see fmicpem.study.analysis
    doublings = 2
'''

from __future__ import annotations

import math
from pathlib import Path

from fmicpem.fidelity import FidelityIndicator, Indicator, PowerMismatchIndicator, QoI, bond_sides
from fmicpem.master import MasterSettings
from fmicpem.study.analysis import read_analysis
from fmicpem.study.bounds import ports
from fmicpem.study.excitation import Excitation, ExcitationSum, add_up, make_excitation
from fmicpem.study.fields import Table, read_toml
from fmicpem.study.study import Study
from fmicpem.study.theta import fmu_variables, read_theta
from fmicpem.system import System, parse_port, read_ssd
from fmicpem.system.model import SystemDescriptionError


def load_study(path: str | Path) -> Study:
    """Read and check a study file; :class:`StudyError` names the file and field of the first problem."""
    path = Path(path)
    top = Table(read_toml(path, "study file"), "", path)
    system = _system(top, path)
    settings = top.table("settings")
    theta = tuple(_named(top, "theta", [read_theta(t, system) for t in top.tables("theta")]).values())
    excitation = add_up(_excitation(t, system, path.parent) for t in top.tables("excitation", []))
    recorded = _columns(system, excitation)
    qois = _named(top, "qoi", [_qoi(t, system, recorded) for t in top.tables("qoi")])
    indicators = _named(top, "indicator", [_indicator(t, system, qois) for t in top.tables("indicator")])
    reliability = top.table("reliability")
    blowup_factor = _blowup_factor(settings)
    study = Study(system, theta, excitation, indicators, _settings(settings, system, qois, recorded),
                  phi_adm=reliability.get("phi_adm", float), eps_adm=reliability.get("eps_adm", float),
                  reliability_indicator=reliability.get("indicator", str, next(iter(indicators))), path=path,
                  censor=reliability.get("censor", float, None),
                  analysis=read_analysis(top.table("analysis", {}), [p.name for p in theta]),
                  diagnosis=top.get("diagnosis", dict, {}), blowup_factor=blowup_factor)
    if study.reliability_indicator not in indicators:
        reliability.fail("indicator", f"no indicator '{study.reliability_indicator}'")
    if not 0 < study.eps_adm < 1:
        reliability.fail("eps_adm", f"must be in (0, 1), got {study.eps_adm}")
    if study.censor is not None and not study.censor < study.phi_adm:
        reliability.fail("censor", f"must be below phi_adm = {study.phi_adm} (in the failure domain), "
                                   f"got {study.censor}")
    reliability.finish()
    top.finish()
    return study


def _named(top: Table, key: str, items: list) -> dict:
    """``{item.name: item}``, in order; duplicate names are an error."""
    out = {}
    for item in items:
        if item.name in out:
            top.fail(key, f"duplicate name '{item.name}'")
        out[item.name] = item
    return out


def _system(top: Table, path: Path) -> System:
    source = path.parent / top.get("system", str)
    try:
        return read_ssd(source)
    except (SystemDescriptionError, OSError) as error:
        top.fail("system", str(error).splitlines()[0])


def _port(table: Table, key: str, system: System) -> str:
    text = table.get(key, str)
    try:
        component, _ = parse_port(text)
        system.component(component)
    except (SystemDescriptionError, KeyError) as error:
        table.fail(key, str(error).strip("'\""))
    return text


def _excitation(table: Table, system: System, base_dir: Path) -> tuple[str, Excitation]:
    port = _port(table, "input", system)
    component, variable = parse_port(port)
    v = fmu_variables(table, "input", system, component).get(variable)
    if v is None or v.causality != "input" or port in {f"{c.end[0]}.{c.end[1]}" for c in system.connections}:
        table.fail("input", f"'{variable}' is not an unconnected input of component '{component}'")
    params = {k: table.get(k, (float, str)) for k in table.data if k not in ("input", "kind")}
    try:
        excitation = make_excitation(table.get("kind", str), params, base_dir)
    except ValueError as error:
        table.fail(None, str(error))
    table.finish()
    return port, excitation


def _columns(system: System, excitation: dict[str, Excitation | ExcitationSum]) -> set[str]:
    """Signals recorded without asking: both ports of every connection, and the excited inputs."""
    return set(ports(system)) | set(excitation)


def _qoi(table: Table, system: System, recorded: set[str]) -> QoI:
    signal = _port(table, "signal", system)
    component, variable = parse_port(signal)
    if signal not in recorded:
        variables = fmu_variables(table, "signal", system, component)
        if variable not in variables or variables[variable].causality not in ("output", "local"):
            table.fail("signal", f"'{variable}' is not an output or local variable of component '{component}'")
    try:
        qoi = QoI(table.get("name", str), signal, table.get("measure", str, "series"))
    except ValueError as error:
        table.fail("measure", str(error))
    table.finish()
    return qoi


def _indicator(table: Table, system: System, qois: dict[str, QoI]) -> Indicator:
    name, kind = table.get("name", str), table.get("kind", str)
    if kind == "fidelity":
        indicator = _fidelity(table, name, qois)
    elif kind == "power_mismatch":
        indicator = _power(table, name, system)
    else:
        table.fail("kind", f"unknown indicator kind '{kind}' (known: fidelity, power_mismatch)")
    table.finish()
    return indicator


def _fidelity(table: Table, name: str, qois: dict[str, QoI]) -> FidelityIndicator:
    names = table.get("qoi", list)
    unknown = [q for q in names if q not in qois]
    if not names or unknown:
        table.fail("qoi", f"names no [[qoi]] entry: {', '.join(map(str, unknown))}" if unknown else "is empty")
    return FidelityIndicator(name, tuple(qois[q] for q in names))


def _power(table: Table, name: str, system: System) -> PowerMismatchIndicator:
    bond_name = table.get("bond", str)
    bonds = {b.name: b for b in system.bonds}
    if bond_name not in bonds:
        table.fail("bond", f"no bond '{bond_name}' in the system (bonds: {', '.join(bonds) or 'none'})")
    reference = table.get("reference", str, None)
    sides = bond_sides(system, bonds[bond_name])
    if reference is not None and reference not in sides:
        table.fail("reference", f"'{reference}' is not a side of bond '{bond_name}' ({', '.join(sides)})")
    return PowerMismatchIndicator(name, system, bonds[bond_name], reference)


def _blowup_factor(table: Table) -> float:
    """``blowup_factor`` (default 100): a finite number >= 0, the factor of fmicpem.study.bounds."""
    factor = table.get("blowup_factor", float, 100.0)
    if not (math.isfinite(factor) and factor >= 0):
        table.fail("blowup_factor", f"must be a finite number >= 0, got {factor!r}")
    return factor


def _settings(table: Table, system: System, qois: dict[str, QoI], recorded: set[str]) -> MasterSettings:
    for key in ("abs_tol", "rel_tol"):
        setattr(system, key, table.get(key, float, getattr(system, key)))
    extrapolate = table.get("extrapolate", (bool, int), False)
    if extrapolate not in (0, 1, 2, 3):
        table.fail("extrapolate", f"must be true, false or an order 0-3, got {extrapolate!r}")
    settings = MasterSettings(
        dt=table.get("dt", float), t_end=table.get("stop_time", float),
        max_iterations=table.get("max_iterations", int, 100), method=table.get("method", str, "gauss-seidel"),
        order=table.get("order", list, None), seed=table.get("seed", int, 0),
        record=[q.signal for q in qois.values() if q.signal not in recorded],
        relaxation=table.get("relaxation", float, 1.0), aitken=table.get("aitken", bool, False),
        extrapolate=int(extrapolate), broyden=table.get("broyden", bool, False))
    names = [c.name for c in system.components]
    if settings.order is not None and sorted(map(str, settings.order)) != sorted(names):
        table.fail("order", f"must list every component once: {', '.join(names)}")
    try:
        settings.n_steps()
        system.validate()
    except (ValueError, SystemDescriptionError) as error:
        table.fail(None, str(error).removeprefix("settings: "))
    table.finish()
    return settings
