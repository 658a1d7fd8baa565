"""Active truncation of the polyester line (thesis Sec. 4.1.3-4.2.3): the systems for a truncation ratio alpha.

The full line (Table 4.1, 1200 m of water) is cut at the height alpha D above the seabed, where the laboratory
floor would be. Sigma_1 (numerical) is the lower part, from the anchor to the truncation point; Sigma_2
(physical) is the upper part, from the truncation point to the floater. The force measured on the physical
side (``Sigma2.fx_bottom``, ``fz_bottom``: force of Sigma_2 on the actuator, total) drives the top of Sigma_1
(``top_force_is_total = 1``); Sigma_1's top velocity is actuated at the bottom of Sigma_2. Static consistency:
Sigma_2 is solved first from the truncation point of the full line's static shape, and Sigma_1's static top
force is Sigma_2's static force on its support, so both start in equilibrium. Each segment has 80 elements and
the coupling tolerances of thesis Sec. 4.2.3 (eps_v = 1e-6 m/s, eps_f = 0.1 N).

The artefacts of thesis Fig. 5.1 / Table 5.1 sit on the coupling as two chains with identity parameters (a
study sets them through theta): ``sensor`` on the measured force (fx, fz): gain, bias and noise (one value per
component), then one delay and one signal loss shared by both components; ``actuator`` on the actuated
velocity (vx, vz): one shared delay and signal loss.

``python -m fmicpem.examples.active_truncation models/active_truncation`` writes the ``.ssd`` files shipped in
``models/active_truncation`` (FMU sources relative to that folder); with ``--figure PNG [--seed N]`` it instead
runs the signal-loss case of thesis Sec. 4.3.2 (:func:`signal_loss_theta`) at alpha = 0.8 and plots it like
the thesis's Fig. 4.10, with ``--readings SEEDS`` it tabulates that case under every reading of the thesis's
signal-loss parameters (:data:`READINGS`, seeds 0..SEEDS-1, 2 processes); see docs/active_truncation.md.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from functools import lru_cache
from pathlib import Path

import numpy as np

from fmicpem.artefacts import ArtefactSpec
from fmicpem.fmu import build_all, fmu_path
from fmicpem.fmu.instance import FMUInstance
from fmicpem.master import CoSimulationResult
from fmicpem.scaling import to_full
from fmicpem.study import Study, load_study
from fmicpem.substructures import analyse_cable
from fmicpem.system.model import Component, System

ALPHAS = (0.8, 0.5, 0.2)
LENGTH = 1934.0
DEPTH = 1200.0
ELEMENTS = 80
EPS_V, EPS_F = 1e-6, 0.1
FORCE = ("fx", "fz")
VELOCITY = ("vx", "vz")
SHARED = [ArtefactSpec("delay", {"duration": 0.0}), ArtefactSpec("signal_loss", {"probability": 0.0, "rate": 1.0})]
LAMBDA = 1 / 60  # Froude scale of the case study (Sec. 4.1.3)
# Readings of a thesis signal-loss pair (p, r) = (probability of occurrence, duration parameter) as the
# artefact's (probability per synchronisation step, rate [1/s]) for a step dt [s]; docs/active_truncation.md.
READINGS: dict[str, Callable[[float, float, float], tuple[float, float]]] = {
    "per step": lambda p, r, dt: (p, r / dt),  # p and r per synchronisation step (the study files' reading)
    "literal": lambda p, r, dt: (p, r),  # p per step, r in 1/s (Table 5.1's units taken at face value)
    "mean duration": lambda p, r, dt: (p, 1 / r),  # p per step, r the mean duration [s]
    "per second": lambda p, r, dt: (p * dt, r),  # p per second, r in 1/s
    "model-scale rate": lambda p, r, dt: (p, to_full(r, "rate", LAMBDA)),  # r in 1/s at model scale
    "per second, mean duration": lambda p, r, dt: (p * dt, 1 / r),
}
SENSOR = [ArtefactSpec("gain", {"factor": [1.0, 1.0]}), ArtefactSpec("bias", {"value": [0.0, 0.0]}),
          ArtefactSpec("noise", {"variance": [0.0, 0.0]}), *SHARED]
# Time constant [s, full scale] of the force low-pass of the "_force_filter" variants: 10 Hz full scale, 77 Hz
# at model scale (a force transducer's amplifier / anti-aliasing filter); docs/active_truncation_study.md.
FORCE_FILTER = 0.016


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


def truncated_system(alpha: float, fmu: str, elements: int = ELEMENTS, force_filter: float = 0.0) -> System:
    """Sigma_1 + Sigma_2 coupled at the truncation point: identity artefact chains, the interface's power bond.
    ``force_filter`` > 0: the sensor chain also low-passes the measured force (first-order dynamics with that
    time constant [s], after the noise, before the delay), as a force transducer and its filter would."""
    lower, upper = segment_parameters(alpha, elements)
    system = System(f"active_truncation_alpha_{alpha}",
                    [Component("Sigma1", fmu, lower), Component("Sigma2", fmu, upper)],
                    abs_tol=EPS_F, rel_tol=0.0)
    for f in FORCE:
        system.connect(f"Sigma2.{f}_bottom", f"Sigma1.{f}_top", abs_tol=EPS_F)
    for v in VELOCITY:
        system.connect(f"Sigma1.{v}_top", f"Sigma2.{v}_bottom", abs_tol=EPS_V)
    forces = [f"Sigma2.{f}_bottom->Sigma1.{f}_top" for f in FORCE]
    velocities = [f"Sigma1.{v}_top->Sigma2.{v}_bottom" for v in VELOCITY]
    sensor = list(SENSOR)
    if force_filter > 0:  # after gain, bias and noise, before the shared delay and signal loss
        sensor.insert(3, ArtefactSpec("first_order", {"time_constant": force_filter}))
    system.add_chain("sensor", forces, sensor)
    system.add_chain("actuator", velocities, SHARED)
    system.add_bond("truncation_point", forces, velocities)
    return system


def full_line_system(fmu: str, elements: int = ELEMENTS) -> System:
    """The whole line in one CableSegment: the monolithic reference of the truncated set-ups."""
    return System("full_line", [Component("Line", fmu, {"n_elements": elements})])


def write_models(folder: Path) -> list[Path]:
    """Write ``alpha_<a>.ssd`` and ``alpha_<a>_force_filter.ssd`` (:data:`FORCE_FILTER`) for every alpha and
    ``full_line.ssd`` into ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    fmu = Path("..", "..", "fmus", "build", "CableSegment.fmu").as_posix()
    written = []
    for alpha in ALPHAS:
        for suffix, force_filter in (("", 0.0), ("_force_filter", FORCE_FILTER)):
            path = folder / f"alpha_{alpha}{suffix}.ssd"
            truncated_system(alpha, fmu, force_filter=force_filter).write(path)
            written.append(path)
    path = folder / "full_line.ssd"
    full_line_system(fmu).write(path)
    return written + [path]


def study_path(alpha: float, variant: str = "") -> Path:
    """The shipped study file of truncation ratio ``alpha`` (Table 5.1 artefacts, docs/active_truncation.md);
    ``variant="force_filter"``: the one with the force low-pass :data:`FORCE_FILTER`."""
    suffix = f"_{variant}" if variant else ""
    return Path(__file__).resolve().parents[2] / "models" / "active_truncation" / f"study_alpha_{alpha}{suffix}.toml"


def load_truncation_study(alpha: float, stop_time: float | None = None, variant: str = "") -> Study:
    """The shipped study of truncation ratio ``alpha`` (FMUs built first; ``variant`` as in :func:`study_path`),
    optionally with another duration T [s] (``stop_time``; None keeps the study's)."""
    build_all()
    study = load_study(study_path(alpha, variant))
    return study if stop_time is None else study.with_settings(t_end=stop_time)


def signal_loss_theta(study: Study, reading: str = "per step", probability: float = 0.01,
                      parameter: float = 0.1) -> dict[str, float]:
    """theta of thesis Sec. 4.3.2: only signal loss, (probability, duration parameter) = (1 %, 0.1) on both
    chains, converted to the artefact's units by ``READINGS[reading]`` (default: the reading the study files use)."""
    theta = dict(zip(study.names, study.nominal))
    p, rate = READINGS[reading](probability, parameter, study.settings.dt)
    theta.update(loss_probability_f=p, loss_rate_f=rate, loss_probability_v=p, loss_rate_v=rate)
    return theta


@lru_cache(maxsize=None)
def _study(alpha: float) -> tuple[Study, CoSimulationResult]:
    study = load_study(study_path(alpha))
    return study, study.emulated_result()


def _signal_loss_run(alpha: float, reading: str, seed: int) -> tuple[CoSimulationResult, dict[str, float]]:
    study, emulated = _study(alpha)
    run = study.with_settings(seed=seed).run(signal_loss_theta(study, reading))
    return run, {name: indicator.evaluate(run, emulated).value for name, indicator in study.indicators.items()}


def signal_loss_case(alpha: float, reading: str, seed: int) -> dict[str, float]:
    """The indicators of :func:`signal_loss_theta` under ``reading`` for one seed of the loss realisations."""
    return _signal_loss_run(alpha, reading, seed)[1]


def readings_table(seeds: int, alpha: float = 0.8, workers: int = 2) -> str:
    """Markdown table: mean and standard deviation over seeds 0..seeds-1 of phi_1..phi_3 per reading."""
    cases = [(reading, seed) for reading in READINGS for seed in range(seeds)]
    with ProcessPoolExecutor(workers) as pool:
        values = list(pool.map(signal_loss_case, *zip(*[(alpha, r, s) for r, s in cases])))
    lines = ["| reading | phi_1 | phi_2 | phi_3 |", "|---|---|---|---|"]
    for reading in READINGS:
        rows = [v for (r, _), v in zip(cases, values) if r == reading]
        cells = [f"{np.mean(x):.2f} +- {np.std(x, ddof=1):.2f}" for x in zip(*[list(v.values()) for v in rows])]
        lines.append(f"| {reading} | {' | '.join(cells)} |")
    return "\n".join(lines)


def _longest_freeze(received: np.ndarray, t: np.ndarray, after: float) -> tuple[float, float]:
    """(start, end) [s] of the longest run of steps, at or after ``after``, where ``received`` did not change."""
    frozen = np.r_[False, received[1:] == received[:-1]] & (t >= after)
    edges = np.flatnonzero(np.diff(np.r_[0, frozen.astype(int), 0]))
    starts, ends = edges[::2], edges[1::2]
    longest = int(np.argmax(ends - starts))
    return float(t[starts[longest] - 1]), float(t[ends[longest] - 1])


def plot_signal_loss(run: CoSimulationResult, emulated: CoSimulationResult, phi: dict[str, float],
                     path: Path, zoom: float = 4.0) -> Path:
    """Fig. 4.10 layout, x components: emulated (black), physical Sigma_2 (red), numerical Sigma_1 (blue);
    left the whole run, right ``zoom`` seconds around the longest force-sensor loss in the second half."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = run.time
    start, end = _longest_freeze(run["Sigma1.fx_top"], t, t[-1] / 2)
    window = (t >= start - zoom / 3) & (t <= start + 2 * zoom / 3)
    rows = [("top force increment fx [kN]", 1e-3, [("Sigma2.fx_top", "r")], "Sigma2.fx_top"),
            ("truncation point fx [kN]", 1e-3, [("Sigma2.fx_bottom", "r"), ("Sigma1.fx_top", "b")], "Sigma2.fx_bottom"),
            ("truncation point vx [m/s]", 1.0, [("Sigma2.vx_bottom", "r"), ("Sigma1.vx_top", "b")], "Sigma1.vx_top"),
            ("top velocity vx [m/s]", 1.0, [("Sigma2.vx_top", "r")], "Sigma2.vx_top"),
            ("anchor force fx [kN]", 1e-3, [("Sigma1.fx_bottom", "b")], "Sigma1.fx_bottom")]
    fig, axes = plt.subplots(len(rows), 2, figsize=(12, 11), sharex="col", gridspec_kw={"width_ratios": [2, 1]})
    for (label, unit, series, reference), (left, right) in zip(rows, axes):
        for ax, mask in ((left, slice(None)), (right, window)):
            ax.plot(t[mask], unit * emulated[reference][mask], "k", lw=1.6, label="emulated")
            for column, colour in series:
                ax.plot(t[mask], unit * run[column][mask], colour, lw=0.9, label=column)
            ax.grid(alpha=0.3)
        right.axvspan(start, end, color="0.85", zorder=0)
        left.set_ylabel(label)
        right.legend(fontsize=7, loc="upper right")
    axes[-1][0].set_xlabel("time [s]")
    axes[-1][1].set_xlabel("time [s] (grey: force-sensor loss)")
    fig.suptitle("Active truncation, alpha = 0.8, signal loss theta = (1 %, 0.1, 1 %, 0.1): "
                 + ", ".join(f"{k} = {v:.2f}" for k, v in phi.items()))
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def signal_loss_figure(path: Path, seed: int = 0) -> dict[str, float]:
    """Run :func:`signal_loss_theta` at alpha = 0.8 with ``seed``, write the figure, return the indicators."""
    run, phi = _signal_loss_run(0.8, "per step", seed)
    plot_signal_loss(run, _study(0.8)[1], phi, path)
    return phi


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", nargs="?", type=Path, default=Path("models/active_truncation"))
    parser.add_argument("--figure", type=Path, metavar="PNG", help="plot the signal-loss case instead")
    parser.add_argument("--seed", type=int, default=0, help="seed of the losses in the figure (default 0)")
    parser.add_argument("--readings", type=int, metavar="SEEDS", help="tabulate the signal-loss readings instead")
    args = parser.parse_args()
    if args.figure:
        print(signal_loss_figure(args.figure, args.seed))
    elif args.readings:
        print(readings_table(args.readings))
    else:
        for p in write_models(args.folder):
            print(p)
