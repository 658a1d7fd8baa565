"""Coupled linear oscillators of thesis Sec. 3.3: Sigma_1 numerical, Sigma_2 physical, a unit step force on m_2.

The force measured at the left end of Sigma_2 reaches Sigma_1 through a sensor (gain alpha_s, delay tau_s); the
velocity of Sigma_1 drives the left end of Sigma_2 through an actuator (gain alpha_a, delay tau_a). The quantity
of interest is the velocity V_2 of m_2, and phi = -1/2 log10 gamma^2 (thesis Eq. 3.17).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fmicpem.artefacts import ArtefactSpec
from fmicpem.fidelity import fidelity, gamma_squared
from fmicpem.fmu import fmu_path
from fmicpem.master import CoSimulation, MasterSettings
from fmicpem.system.model import Component, System

SENSOR = "Sigma2.f_left->Sigma1.F"
ACTUATOR = "Sigma1.v->Sigma2.v_left"


def oscillator_system(theta: list[float] | None = None, damping: float = 0.02) -> System:
    """The substructured system; ``theta = (alpha_s, tau_s [s], alpha_a, tau_a [s])`` adds the artefacts."""
    path = str(fmu_path("Oscillator"))
    system = System("coupled_oscillators", [Component("Sigma1", path, {"c": damping}),
                                            Component("Sigma2", path, {"c": damping})], abs_tol=2.22e-15, rel_tol=0.0)
    system.connect("Sigma2.f_left", "Sigma1.F")
    system.connect("Sigma1.v", "Sigma2.v_left")
    if theta is not None:
        alpha_s, tau_s, alpha_a, tau_a = theta
        system.add_chain("sensor", [SENSOR], [ArtefactSpec("gain", {"factor": alpha_s}),
                                               ArtefactSpec("delay", {"duration": tau_s})])
        system.add_chain("actuator", [ACTUATOR], [ArtefactSpec("gain", {"factor": alpha_a}),
                                                   ArtefactSpec("delay", {"duration": tau_a})])
    return system


def run_example(out: Path, stop_time: float, theta: list[float]) -> dict:
    """Co-simulate with and without artefacts, write signals and a figure to ``out``, return a summary."""
    out.mkdir(parents=True, exist_ok=True)
    settings = MasterSettings(dt=1e-3, t_end=stop_time, record=["Sigma2.v"], order=["Sigma2", "Sigma1"])
    step = {"Sigma2.F": np.ones_like}
    emulated = CoSimulation(oscillator_system(), settings, step).run()
    artefact = CoSimulation(oscillator_system(theta), settings, step).run()
    t = emulated.time
    g2 = gamma_squared(artefact["Sigma2.v"], emulated["Sigma2.v"], t)
    emulated.save(out / "emulated.csv")
    artefact.save(out / "artefacts.csv")
    figure = _plot(t, emulated["Sigma2.v"], artefact["Sigma2.v"], theta, fidelity(g2), out / "oscillators.png")
    return {
        "theta": dict(zip(["alpha_s", "tau_s", "alpha_a", "tau_a"], theta)),
        "phi": round(fidelity(g2), 4),
        "gamma_squared": g2,
        "status": [emulated.status, artefact.status],
        "mean_iterations_per_step": [round(float(emulated["iterations"][1:].mean()), 3),
                                     round(float(artefact["iterations"][1:].mean()), 3)],
        "wall_time_s": [round(emulated.wall_time, 2), round(artefact.wall_time, 2)],
        "files": [str(out / "emulated.csv"), str(out / "artefacts.csv"), str(figure)],
    }


def _plot(t: np.ndarray, ideal: np.ndarray, actual: np.ndarray, theta: list[float], phi: float, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(t, ideal, "r", label="emulated system (no artefacts)")
    ax.plot(t, actual, "k--", lw=1, label=f"with artefacts, phi = {phi:.2f}")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("velocity of m2, V2 [m/s]")
    ax.set_title("Coupled oscillators (thesis Sec. 3.3), theta = "
                 f"({theta[0]:.3f}, {1e3 * theta[1]:.2f} ms, {theta[2]:.3f}, {1e3 * theta[3]:.2f} ms)")
    ax.legend(loc="upper right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
