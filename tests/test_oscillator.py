"""Oscillator FMU against analytic solutions, and the thesis Sec. 3.3 pair coupled by the master."""

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

from fmicpem.fmu import fmu_path
from fmicpem.fmu.instance import FMUInstance
from fmicpem.master import CoSimulation, MasterSettings
from fmicpem.system.model import Component, System


def _run(params: dict, t_end: float, dt: float, force: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    with FMUInstance(fmu_path("Oscillator"), "osc", params) as osc:
        osc.set("F", force)
        t, x = [0.0], [osc.get("x")]
        for _ in range(round(t_end / dt)):
            osc.do_step(dt)
            t.append(osc.time)
            x.append(osc.get("x"))
    return np.array(t), np.array(x)


def test_free_response_matches_the_damped_analytic_solution():
    """x(t) = e^{-zeta w t} (cos wd t + zeta w / wd sin wd t) x0 for m = 2, k = 3, c = 0.1, x0 = 0.5."""
    m, k, c, x0 = 2.0, 3.0, 0.1, 0.5
    t, x = _run({"m": m, "k": k, "c": c, "x0": x0}, 20.0, 0.01)
    w = np.sqrt(k / m)
    zeta = c / (2 * np.sqrt(k * m))
    wd = w * np.sqrt(1 - zeta ** 2)
    exact = x0 * np.exp(-zeta * w * t) * (np.cos(wd * t) + zeta * w / wd * np.sin(wd * t))
    assert np.max(np.abs(x - exact)) < 1e-10


def test_step_force_response_matches_the_analytic_solution():
    """Unit step force from rest: x(t) = F/k [1 - e^{-zeta w t} (cos wd t + zeta w / wd sin wd t)]."""
    m, k, c, F = 1.0, 1.0, 0.02, 1.0
    t, x = _run({"m": m, "k": k, "c": c}, 30.0, 0.001, force=F)
    w, zeta = 1.0, 0.01
    wd = w * np.sqrt(1 - zeta ** 2)
    exact = F / k * (1 - np.exp(-zeta * w * t) * (np.cos(wd * t) + zeta * w / wd * np.sin(wd * t)))
    assert np.max(np.abs(x - exact)) < 1e-10


def test_duffing_term_matches_an_independent_ode_solver():
    """With k3 != 0 the response equals scipy's DOP853 at rtol 1e-12 on m x'' + c x' + k x + k3 x^3 = 0."""
    m, k, c, k3, x0 = 1.0, 1.0, 0.05, 4.0, 1.0
    t, x = _run({"m": m, "k": k, "c": c, "k3": k3, "x0": x0}, 10.0, 0.01)
    sol = scipy.integrate.solve_ivp(lambda _, y: [y[1], -(c * y[1] + k * y[0] + k3 * y[0] ** 3) / m],
                                    (0, 10), [x0, 0.0], method="DOP853", rtol=1e-12, atol=1e-14, t_eval=t)
    assert np.max(np.abs(x - sol.y[0])) < 1e-8
    # and the cubic term matters: the linear oscillator is far away
    assert np.max(np.abs(x - np.cos(t) * np.exp(-0.025 * t))) > 0.1


def coupled_system(c: float = 0.02) -> System:
    """Thesis Sec. 3.3: Sigma_2's left-end force drives Sigma_1's mass, Sigma_1's velocity Sigma_2's left end."""
    path = str(fmu_path("Oscillator"))
    system = System("oscillators", [Component("Sigma1", path, {"c": c}), Component("Sigma2", path, {"c": c})],
                    abs_tol=2.22e-15, rel_tol=0.0)
    system.connect("Sigma2.f_left", "Sigma1.F")
    system.connect("Sigma1.v", "Sigma2.v_left")
    return system


def monolithic_velocity(t: np.ndarray, c: float, force: float = 1.0, x2_0: float = 0.0) -> np.ndarray:
    """Velocity of m_2 in the monolithic 2-DOF system (m = k = 1), from the matrix exponential."""
    A = np.array([[0, 0, 1, 0], [0, 0, 0, 1], [-2, 1, -2 * c, c], [1, -1, c, -c]], dtype=float)
    B = np.array([0, 0, 0, force])
    x0 = np.array([0, x2_0, 0, 0], dtype=float)
    Ainv = np.linalg.inv(A)
    out = []
    for ti in t:
        E = scipy.linalg.expm(A * ti)
        out.append((E @ x0 + Ainv @ (E - np.eye(4)) @ B)[3])
    return np.array(out)


def test_coupled_substructures_reproduce_the_monolithic_system():
    """Gauss-Seidel co-simulation without artefacts (dt = 1 ms, eps = 2.22e-15) of the thesis's unit-step
    case: the QoI V_2 equals the monolithic 2-DOF solution to 1e-5 relative over 20 s."""
    settings = MasterSettings(dt=1e-3, t_end=20.0, record=["Sigma2.v"], order=["Sigma2", "Sigma1"])
    result = CoSimulation(coupled_system(), settings, excitation={"Sigma2.F": np.ones_like}).run()
    assert result.status == "ok" and not result.non_converged
    t = result.time[::200]
    exact = monolithic_velocity(t, 0.02)
    assert np.max(np.abs(result["Sigma2.v"][::200] - exact)) < 1e-5 * np.max(np.abs(exact))


def _prony_frequencies(x: np.ndarray, dt: float, order: int = 4) -> np.ndarray:
    """Angular frequencies of a sum of order/2 undamped sinusoids by linear prediction (least squares)."""
    rows = np.array([x[i:i + order][::-1] for i in range(len(x) - order)])
    coef, *_ = np.linalg.lstsq(rows, x[order:], rcond=None)
    roots = np.roots(np.concatenate([[1.0], -coef]))
    return np.sort(np.abs(np.angle(roots)) / dt)[::2]


def test_coupled_free_vibration_has_the_eigenfrequencies_of_thesis_eq_3_15():
    """Undamped pair released from x_2 = 1: the co-simulated V_2 contains exactly omega_-/+ = 0.618 and
    1.618 rad/s (thesis Eq. 3.15), identified by linear prediction on the recorded signal."""
    system = coupled_system(c=0.0)
    system.component("Sigma2").parameters["x0"] = 1.0
    settings = MasterSettings(dt=1e-3, t_end=40.0, record=["Sigma2.v"], order=["Sigma2", "Sigma1"])
    result = CoSimulation(system, settings).run()
    v = result["Sigma2.v"][::100]
    w = _prony_frequencies(v, 0.1)
    exact = np.sqrt(1.5 * (1 + np.array([-1.0, 1.0]) * np.sqrt(5 / 9)))
    assert exact == pytest.approx([0.618034, 1.618034], abs=1e-6)
    assert w == pytest.approx(exact, rel=1e-5)
