"""The active-truncation systems of models/active_truncation (thesis Sec. 4.2.3): statics and coupling."""

from pathlib import Path

import numpy as np
import pytest

from fmicpem.examples.active_truncation import full_line_system, segment_parameters, truncated_system, write_models
from fmicpem.fidelity import gamma_squared
from fmicpem.fmu import fmu_path
from fmicpem.fmu.instance import FMUInstance
from fmicpem.master import CoSimulation, MasterSettings
from fmicpem.system import read_ssd

ROOT = Path(__file__).resolve().parents[1]
RECORD = ["Sigma2.vx_top", "Sigma2.vz_top", "Sigma1.fx_bottom", "Sigma1.fz_bottom"]


def force(t: np.ndarray) -> np.ndarray:
    """A top force ramped in over 2 s, 200 kN at 0.25 Hz (x direction) [N]."""
    return 2e5 * np.sin(2 * np.pi * t / 4.0) * np.minimum(t / 2.0, 1.0)


def test_shipped_system_files_are_current(tmp_path):
    """models/active_truncation/*.ssd are exactly what the generator writes now."""
    for written in write_models(tmp_path):
        assert written.read_text() == (ROOT / "models" / "active_truncation" / written.name).read_text(), written.name


@pytest.mark.parametrize("alpha", [0.8, 0.5, 0.2])
def test_segments_start_in_equilibrium_at_the_truncation_height(alpha):
    """The lower segment's static top lands on the upper segment's bottom (within 1 mm) at height alpha D,
    so the coupled system starts at rest."""
    lower, upper = segment_parameters(alpha)
    assert upper["z_bottom"] == pytest.approx(alpha * 1200.0)
    with FMUInstance(fmu_path("CableSegment"), "Sigma1", lower) as sigma1:
        top = np.array([sigma1.get("x_top"), sigma1.get("z_top")])
    assert np.linalg.norm(top - [upper["x_bottom"], upper["z_bottom"]]) < 1e-3
    assert lower["length"] + upper["length"] == pytest.approx(1934.0)


def _run(system, relaxation: float, aitken: bool, extrapolate: bool, t_end: float = 3.0, max_iterations: int = 40):
    settings = MasterSettings(dt=0.01, t_end=t_end, record=RECORD, order=["Sigma2", "Sigma1"],
                              max_iterations=max_iterations,
                              relaxation=relaxation, aitken=aitken, extrapolate=extrapolate)
    return CoSimulation(system, settings, excitation={"Sigma2.fx_top": force}).run()


def test_plain_gauss_seidel_stalls_and_relaxation_converges():
    """Sigma_1 and Sigma_2 have nearly equal impedances at the cut (Rayleigh damping dominates the element
    level), so plain Gauss-Seidel (thesis Algorithm 1) does not converge in 40 passes; Aitken relaxation with
    an extrapolated first iterate converges at every step in a few passes."""
    system = read_ssd(ROOT / "models" / "active_truncation" / "alpha_0.8.ssd")
    plain = _run(system, 1.0, False, False, t_end=0.5)
    assert len(plain.non_converged) > 10
    relaxed = _run(system, 0.5, True, True)
    assert relaxed.status == "ok" and not relaxed.non_converged
    assert relaxed["iterations"][1:].mean() < 8


def test_broyden_newton_needs_fewer_passes_and_finds_the_same_fixed_point():
    """Broyden-Newton on the Gauss-Seidel unknowns (the actuated velocities) converges at every step in at
    most 5 passes (3 once its Jacobian has been learnt), fewer than Aitken on average, and gives the same
    signals as Aitken within the coupling tolerances' effect."""
    system = read_ssd(ROOT / "models" / "active_truncation" / "alpha_0.8.ssd")
    aitken = _run(system, 0.5, True, True)
    settings = MasterSettings(dt=0.01, t_end=3.0, record=RECORD, order=["Sigma2", "Sigma1"], max_iterations=40,
                              relaxation=0.5, broyden=True, extrapolate=True)
    newton = CoSimulation(system, settings, excitation={"Sigma2.fx_top": force}).run()
    assert newton.status == "ok" and not newton.non_converged
    assert newton["iterations"][1:].max() <= 5 and newton["iterations"][1:].mean() < 3.2
    assert newton["iterations"][1:].mean() < aitken["iterations"][1:].mean()
    for name in RECORD:
        assert gamma_squared(newton[name] - newton[name][0], aitken[name] - aitken[name][0], newton.time) < 1e-8


def test_cubic_extrapolation_needs_fewer_passes_on_the_smooth_emulated_run():
    """The emulated cut cable with Broyden-Newton over 6 s (0.25 Hz top force): a cubic first iterate
    (extrapolate = 3) needs fewer passes per step than the linear one (measured on the Sec. 4.1.3 excitation
    over 200 s: 2.0 against 2.9) and lands on the same fixed point (signals within the tolerances' effect)."""
    system = read_ssd(ROOT / "models" / "active_truncation" / "alpha_0.8.ssd")
    runs = {}
    for order in (1, 3):
        settings = MasterSettings(dt=0.01, t_end=6.0, record=RECORD, order=["Sigma2", "Sigma1"], max_iterations=40,
                                  relaxation=0.5, broyden=True, extrapolate=order)
        runs[order] = CoSimulation(system, settings, excitation={"Sigma2.fx_top": force}).run()
        assert runs[order].status == "ok" and not runs[order].non_converged
    assert runs[3]["iterations"][10:].mean() < runs[1]["iterations"][10:].mean() - 0.3
    for name in RECORD:
        assert gamma_squared(runs[3][name] - runs[3][name][0], runs[1][name] - runs[1][name][0], runs[1].time) < 1e-8


def test_truncated_emulated_system_reproduces_the_full_line():
    """Without artefacts, the two coupled segments (80 elements each) give the top velocity and the anchor
    force of one 160-element full line (same element length) to gamma^2 < 3e-4 (under 2 % RMS) over 6 s:
    the co-simulation error of the emulated system (thesis criterion 3.13 needs it well below the artefacts')."""
    fmu = str(fmu_path("CableSegment"))
    cut = _run(truncated_system(0.8, fmu), 0.5, True, True, t_end=6.0)
    settings = MasterSettings(dt=0.01, t_end=6.0,
                              record=["Line.vx_top", "Line.vz_top", "Line.fx_bottom", "Line.fz_bottom"])
    line = CoSimulation(full_line_system(fmu, elements=160), settings, excitation={"Line.fx_top": force}).run()
    t = cut.time
    for a, b in zip(RECORD, ["Line.vx_top", "Line.vz_top", "Line.fx_bottom", "Line.fz_bottom"]):
        ours, ref = cut[a] - cut[a][0], line[b] - line[b][0]
        assert gamma_squared(ours, ref, t) < 3e-4, a
