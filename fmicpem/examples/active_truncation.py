"""Active truncation of the polyester line (thesis Sec. 4.1.3-4.2.3): the systems for a truncation ratio alpha.

The full line (Table 4.1, 1200 m of water) is cut at the height alpha D above the seabed, where the laboratory
floor would be. Sigma_1 (numerical) is the lower part, from the anchor to the truncation point; Sigma_2
(physical) is the upper part, from the truncation point to the floater. The force measured on the physical
side (``Sigma2.fx_bottom``, ``fz_bottom``: force of Sigma_2 on the actuator, total) drives the top of Sigma_1
(``top_force_is_total = 1``); Sigma_1's top velocity is actuated at the bottom of Sigma_2. Static consistency:
Sigma_2 is solved first from the truncation point of the full line's static shape, and Sigma_1's static top
force is Sigma_2's static force on its support, so both start in equilibrium. Each segment has 80 elements and
the coupling tolerances of thesis Sec. 4.2.3 (eps_v = 1e-6 m/s, eps_f = 0.1 N).

``python -m fmicpem.examples.active_truncation models/active_truncation`` writes the ``.ssd`` files shipped in
``models/active_truncation`` (FMU sources relative to that folder).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from fmicpem.fmu import fmu_path
from fmicpem.fmu.instance import FMUInstance
from fmicpem.substructures import analyse_cable
from fmicpem.system.model import Component, System

ALPHAS = (0.8, 0.5, 0.2)
LENGTH = 1934.0
DEPTH = 1200.0
ELEMENTS = 80
EPS_V, EPS_F = 1e-6, 0.1
FORCE = ("fx", "fz")
VELOCITY = ("vx", "vz")


def truncation_point(alpha: float, elements: int = 400) -> tuple[float, np.ndarray]:
    """Unstretched arc length from the anchor [m] and static position [m] of the point at height alpha D,
    from the static shape of the full line (``elements`` elements, linear interpolation between nodes)."""
    shape = analyse_cable({"n_elements": elements}, n_modes=1).nodes
    z = shape[:, 1]
    s = np.linspace(0.0, LENGTH, elements + 1)
    height = alpha * DEPTH
    arc = float(np.interp(height, z, s))
    return arc, np.array([np.interp(height, z, shape[:, 0]), height])


def segment_parameters(alpha: float, elements: int = ELEMENTS) -> tuple[dict, dict]:
    """CableSegment parameters of (Sigma_1, Sigma_2) for truncation ratio ``alpha``."""
    arc, point = truncation_point(alpha)
    upper = {"length": round(LENGTH - arc, 6), "n_elements": elements,
             "x_bottom": round(float(point[0]), 6), "z_bottom": round(float(point[1]), 6)}
    with FMUInstance(fmu_path("CableSegment"), "Sigma2", upper) as sigma2:
        force = np.array([sigma2.get("fx_bottom"), sigma2.get("fz_bottom")])
    lower = {"length": round(arc, 6), "n_elements": elements, "top_force_is_total": 1,
             "top_tension": round(float(np.hypot(*force)), 6),
             "top_angle": round(math.degrees(math.atan2(force[0], force[1])), 9)}
    return lower, upper


def truncated_system(alpha: float, fmu: str, elements: int = ELEMENTS) -> System:
    """Sigma_1 + Sigma_2 coupled at the truncation point, with the power bond of the interface."""
    lower, upper = segment_parameters(alpha, elements)
    system = System(f"active_truncation_alpha_{alpha}", [Component("Sigma1", fmu, lower), Component("Sigma2", fmu, upper)],
                    abs_tol=EPS_F, rel_tol=0.0)
    for f in FORCE:
        system.connect(f"Sigma2.{f}_bottom", f"Sigma1.{f}_top", abs_tol=EPS_F)
    for v in VELOCITY:
        system.connect(f"Sigma1.{v}_top", f"Sigma2.{v}_bottom", abs_tol=EPS_V)
    system.add_bond("truncation_point", [f"Sigma2.{f}_bottom->Sigma1.{f}_top" for f in FORCE],
                    [f"Sigma1.{v}_top->Sigma2.{v}_bottom" for v in VELOCITY])
    return system


def full_line_system(fmu: str, elements: int = ELEMENTS) -> System:
    """The whole line in one CableSegment: the monolithic reference of the truncated set-ups."""
    return System("full_line", [Component("Line", fmu, {"n_elements": elements})])


def write_models(folder: Path) -> list[Path]:
    """Write ``alpha_<a>.ssd`` for every alpha and ``full_line.ssd`` into ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    fmu = Path("..", "..", "fmus", "build", "CableSegment.fmu").as_posix()
    written = []
    for alpha in ALPHAS:
        path = folder / f"alpha_{alpha}.ssd"
        truncated_system(alpha, fmu).write(path)
        written.append(path)
    path = folder / "full_line.ssd"
    full_line_system(fmu).write(path)
    return written + [path]


if __name__ == "__main__":
    for p in write_models(Path(sys.argv[1] if len(sys.argv) > 1 else "models/active_truncation")):
        print(p)
