"""``fmicpem info``: what an FMU offers (variables, capabilities) or what a system holds (components,
connections, artefact chains, power bonds), as text or JSON."""

from __future__ import annotations

import argparse
import json
import textwrap
from pathlib import Path

from fmicpem.cli import CLIError
from fmicpem.cli.options import read_system
from fmicpem.system import System


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("info", help="variables and capabilities of an FMU, or the contents of a system file",
                       description="For an .fmu: FMI version, interface capabilities and every variable (name, "
                                   "causality, type, unit, start). For an .ssd/.ssp system: components, "
                                   "connections, artefact chains and power bonds.")
    p.add_argument("path", type=Path, metavar="FMU_OR_SSD", help="an .fmu, .ssd or .ssp file")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if not args.path.is_file():
        raise CLIError(f"{args.path}: no such file")
    if args.path.suffix.lower() == ".fmu":
        info = fmu_info(args.path)
    else:
        info = system_info(read_system(args.path))
    print(json.dumps(info, indent=2) if args.json else _text(info), end="" if not args.json else "\n")
    return 0


def fmu_info(path: Path) -> dict:
    """Model, FMI version, capabilities per interface type and variables of the FMU at ``path``."""
    import fmpy

    try:
        md = fmpy.read_model_description(str(path))
    except Exception as error:  # not a zip, no or malformed modelDescription.xml
        raise CLIError(f"{path}: cannot read the model description: {error}") from None
    interfaces = {}
    for kind in ("coSimulation", "modelExchange", "scheduledExecution"):
        interface = getattr(md, kind, None)
        if interface is not None:
            slots = [s for cls in type(interface).__mro__ for s in getattr(cls, "__slots__", ()) if s != "__weakref__"]
            interfaces[kind] = {s: getattr(interface, s) for s in slots if getattr(interface, s) is not None}
    return {
        "file": str(path), "model": md.modelName, "fmi_version": md.fmiVersion, "generation_tool": md.generationTool,
        "description": md.description, "capabilities": interfaces,
        "variables": [{"name": v.name, "causality": v.causality, "type": v.type,
                       "unit": v.unit or (v.declaredType.unit if v.declaredType is not None else None),
                       "start": v.start} for v in md.modelVariables],
    }


def system_info(system: System) -> dict:
    """Components, connections (with chain and tolerances in force), chains and bonds of ``system``."""
    return {
        "file": str(system.origin), "system": system.name, "abs_tol": system.abs_tol, "rel_tol": system.rel_tol,
        "components": [{"name": c.name, "source": c.source, "parameters": c.parameters} for c in system.components],
        "connections": [{"name": c.name, "chain": c.chain, "abs_tol": system.tolerances(c.name)[0],
                         "rel_tol": system.tolerances(c.name)[1]} for c in system.connections],
        "chains": [{"name": ch.name, "connections": ch.connections,
                    "artefacts": [{"kind": a.kind, **a.params} for a in ch.artefacts]} for ch in system.chains],
        "bonds": [{"name": b.name, "effort": b.effort, "flow": b.flow} for b in system.bonds],
    }


def _text(info: dict) -> str:
    if "variables" in info:
        lines = [f"{info['file']}: model {info['model']}, FMI {info['fmi_version']} ({info['generation_tool']})"]
        for kind, caps in info["capabilities"].items():
            lines += textwrap.wrap(", ".join(f"{k}={v}" for k, v in caps.items()), 110, initial_indent=f"{kind}: ",
                                   subsequent_indent="  ")
        lines += ["", f"variables ({len(info['variables'])}):"]
        lines += _columns([[v[k] for k in ("name", "causality", "type", "unit", "start")] for v in info["variables"]],
                          ["name", "causality", "type", "unit", "start"])
        return "\n".join(lines) + "\n"
    lines = [f"{info['file']}: system {info['system']}, abs_tol {info['abs_tol']:g}, rel_tol {info['rel_tol']:g}",
             "", "components:"]
    lines += _columns([[c["name"], c["source"], ", ".join(f"{k}={v}" for k, v in c["parameters"].items())]
                       for c in info["components"]], ["name", "source", "parameters"])
    lines += ["", "connections:"]
    lines += _columns([[c["name"], c["chain"], f"{c['abs_tol']:g}", f"{c['rel_tol']:g}"] for c in info["connections"]],
                      ["name", "chain", "abs_tol", "rel_tol"])
    lines += ["", "chains:"] + [f"  {ch['name']} on {', '.join(ch['connections'])}: " + " -> ".join(
        f"{a['kind']}(" + ", ".join(f"{k}={v}" for k, v in a.items() if k != "kind") + ")" for a in ch["artefacts"])
        for ch in info["chains"]]
    lines += ["", "bonds:"] + [f"  {b['name']}: effort {', '.join(b['effort'])}; flow {', '.join(b['flow'])}"
                               for b in info["bonds"]]
    return "\n".join(lines) + "\n"


def _columns(rows: list[list], headers: list[str]) -> list[str]:
    """Left-aligned columns, indented by two spaces; None prints as '-'."""
    cells = [headers] + [["-" if x is None else str(x) for x in row] for row in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    return ["  " + "  ".join(x.ljust(w) for x, w in zip(r, widths)).rstrip() for r in cells]
