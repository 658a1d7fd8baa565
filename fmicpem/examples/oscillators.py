"""Coupled linear oscillators of thesis Sec. 3.3: Sigma_1 numerical, Sigma_2 physical, a unit step force on m_2.

The system and the study are the repository's ``models/oscillator/`` files (system.ssd from make_system.py,
study.toml): the force measured at the left end of Sigma_2 reaches Sigma_1 through a sensor (gain alpha_s,
delay tau_s); the velocity of Sigma_1 drives the left end of Sigma_2 through an actuator (gain alpha_a, delay
tau_a). The quantity of interest is the velocity V_2 of m_2, and phi = -1/2 log10 gamma^2 (thesis Eq. 3.17).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fmicpem.fmu import build_all
from fmicpem.study import Study, load_study
from fmicpem.study.summary import run_summary

STUDY = Path(__file__).resolve().parents[2] / "models" / "oscillator" / "study.toml"


def oscillator_study(stop_time: float | None = None) -> Study:
    """The thesis Sec. 3.3 study (FMUs built first), optionally with another duration T [s]."""
    build_all()
    study = load_study(STUDY)
    return study if stop_time is None else study.with_settings(t_end=stop_time)


def run_example(out: Path, stop_time: float, theta: list[float]) -> dict:
    """Co-simulate with and without artefacts, write signals and a figure to ``out``, return a summary."""
    out.mkdir(parents=True, exist_ok=True)
    study = oscillator_study(stop_time)
    emulated = study.emulated_result()
    artefact = study.run(theta)
    values = study.assess(artefact)
    phi = values["phi"]
    qoi = study.indicators["phi"].qois[0]
    signal = qoi.signal
    emulated.save(out / "emulated.csv")
    artefact.save(out / "artefacts.csv")
    figure = _plot(emulated.time, emulated[signal], artefact[signal], theta, phi.value, out / "oscillators.png")
    runs = [run_summary(emulated), run_summary(artefact)]
    return {
        "theta": dict(zip(study.names, theta)),
        "phi": round(phi.value, 4),
        "gamma_squared": phi.gammas_squared[qoi.name],
        "indicators": {name: v.as_dict() for name, v in values.items()},
        "status": [r["status"] for r in runs],
        "mean_iterations_per_step": [r["iterations"]["mean"] for r in runs],
        "wall_time_s": [r["wall_time_s"] for r in runs],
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
