"""Algorithm 1 in the master: any number of substructures, Gauss-Seidel and Jacobi, tolerances, input ramps,
iteration caps, instability, what is recorded, and bitwise regression against the first implementation."""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.util
import warnings

import numpy as np
import pandas as pd
import pytest
import scipy.linalg

from fmicpem.artefacts import ArtefactSpec
from fmicpem.fmu import fmu_path
from fmicpem.master import CoSimulation, MasterSettings
from fmicpem.system.model import Component, System

SENSOR, ACTUATOR = "Sigma2.f_left->Sigma1.F", "Sigma1.v->Sigma2.v_left"
THETA = [0.990, 0.01853, 0.993, 0.01717]  # thesis Sec. 3.3 worst case: alpha_s, tau_s [s], alpha_a, tau_a [s]
STEP = {"Sigma2.F": np.ones_like}


def oscillators(theta: list[float] | None = None, extra: tuple[list, list] = ([], []), tol: float = 2.22e-15) -> System:
    """Thesis Sec. 3.3 pair, optionally with sensor/actuator gain + delay and extra artefacts on each chain."""
    path = str(fmu_path("Oscillator"))
    system = System("coupled_oscillators", [Component("Sigma1", path, {"c": 0.02}),
                                            Component("Sigma2", path, {"c": 0.02})], abs_tol=tol, rel_tol=0.0)
    system.connect("Sigma2.f_left", "Sigma1.F")
    system.connect("Sigma1.v", "Sigma2.v_left")
    if theta is not None:
        system.add_chain("sensor", [SENSOR], [ArtefactSpec("gain", {"factor": theta[0]}),
                                              ArtefactSpec("delay", {"duration": theta[1]}), *extra[0]])
        system.add_chain("actuator", [ACTUATOR], [ArtefactSpec("gain", {"factor": theta[2]}),
                                                  ArtefactSpec("delay", {"duration": theta[3]}), *extra[1]])
    return system


def settings(**kw) -> MasterSettings:
    return MasterSettings(**{"dt": 1e-3, "t_end": 2.0, "record": ["Sigma2.v"], "order": ["Sigma2", "Sigma1"], **kw})


def _noisy() -> System:
    return oscillators(THETA, ([ArtefactSpec("noise", {"variance": 1e-4})],
                               [ArtefactSpec("signal_loss", {"probability": 0.05, "rate": 20.0})]))


# SHA-256 (first 32 hex digits) of the columns below for T = 2 s, dt = 1 ms, order Sigma2, Sigma1: exactly one
# accepted digest per configuration, the same on every CPU. Without artefacts ("emulated", "jacobi_emulated",
# "capped", "sine") they are those of the master before its optimisation (commit fb9fdb3): the rewritten loop
# must reproduce them bitwise. With artefacts they were regenerated after two changes to fmicpem.artefacts:
# (1) the delay interpolation and the dynamic blocks no longer use np.dot / @ (OpenBLAS, whose AVX-512
# "SkylakeX" kernel rounded differently from Haswell/Prescott, so two digests had to be accepted) but plain
# float arithmetic in a fixed order; "artefacts" and "jacobi" keep the former Haswell/Prescott digest, which
# was that plain arithmetic. (2) Signal-loss durations are drawn from their own stream, so that events do not
# depend on the run length; this changed the realisation, hence the "noisy" digest.
REGRESSION = {
    "emulated": (lambda: oscillators(), {}, np.ones_like, {"df9e5786f5ebb1a634c9e221998540ef"}),
    "artefacts": (lambda: oscillators(THETA), {}, np.ones_like, {"5169aa90801c9b25907b3f7922a54785"}),
    "noisy": (_noisy, {"seed": 7}, np.ones_like, {"ef50fe80cb298736f7812789e8c2efb6"}),
    "jacobi": (lambda: oscillators(THETA), {"method": "jacobi"}, np.ones_like, {"5169aa90801c9b25907b3f7922a54785"}),
    "jacobi_emulated": (lambda: oscillators(), {"method": "jacobi"}, np.cos, {"ec6385014da7d3693a44636274dad206"}),
    "capped": (lambda: oscillators(), {"max_iterations": 2}, np.sin, {"79ff30b37f8883da24caa8feda3206d7"}),
    "sine": (lambda: oscillators(), {"order": ["Sigma1", "Sigma2"]}, lambda t: np.sin(3 * t),
             {"7a99efd21f63d873f2b2cc7f945d642e"}),
}
COLUMNS = ["Sigma2.f_left", "Sigma1.F", "Sigma1.v", "Sigma2.v_left", "Sigma2.F", "Sigma2.v", "iterations", "residual"]


def digest(result) -> str:  # noqa: ANN001
    h = hashlib.sha256()
    for column in COLUMNS:
        h.update(np.ascontiguousarray(result.data[column].to_numpy(dtype=float)).tobytes())
    return h.hexdigest()[:32]


@pytest.mark.parametrize("case", sorted(REGRESSION))
def test_results_are_bitwise_those_of_the_first_implementation(case):
    """Gauss-Seidel and Jacobi, with and without artefacts (noise, signal loss), capped iterations, ramped
    excitation: every recorded value, iteration count and residual is bitwise unchanged by the optimisation."""
    make, extra, force, expected = REGRESSION[case]
    result = CoSimulation(make(), settings(**extra), {"Sigma2.F": force}).run()
    assert result.status == "ok"
    assert digest(result) in expected


def chain_of_three(c: float = 0.02) -> System:
    """Three oscillators in series: Sigma1 fixed to the ground, Sigma2 hung on Sigma1, Sigma3 on Sigma2."""
    path = str(fmu_path("Oscillator"))
    system = System("three", [Component(n, path, {"c": c}) for n in ("Sigma1", "Sigma2", "Sigma3")],
                    abs_tol=1e-13, rel_tol=0.0)
    for left, right in (("Sigma1", "Sigma2"), ("Sigma2", "Sigma3")):
        system.connect(f"{right}.f_left", f"{left}.F")
        system.connect(f"{left}.v", f"{right}.v_left")
    return system


def monolithic_three(t: np.ndarray, c: float) -> np.ndarray:
    """Velocities of the three masses (m = k = 1) under a unit step force on m_3, by the matrix exponential."""
    stiff = np.array([[2.0, -1.0, 0.0], [-1.0, 2.0, -1.0], [0.0, -1.0, 1.0]])
    a = np.block([[np.zeros((3, 3)), np.eye(3)], [-stiff, -c * stiff]])
    b = np.array([0, 0, 0, 0, 0, 1.0])
    a_inv = np.linalg.inv(a)
    return np.array([(a_inv @ (scipy.linalg.expm(a * ti) - np.eye(6)) @ b)[3:] for ti in t])


def test_three_substructures_reproduce_the_monolithic_system():
    """Algorithm 1 for s = 3 (four coupled signals), Gauss-Seidel and Jacobi: the velocities of all masses equal
    the monolithic 3-DOF solution to 1e-6 relative over 8 s; every step converges; Jacobi needs more passes."""
    means = {}
    for method in ("gauss-seidel", "jacobi"):
        result = CoSimulation(chain_of_three(), MasterSettings(dt=1e-3, t_end=8.0, method=method,
                                                               record=["Sigma3.v"]), {"Sigma3.F": np.ones_like}).run()
        assert result.status == "ok" and not result.non_converged
        rows = slice(None, None, 400)
        exact = monolithic_three(result.time[rows], 0.02)
        for j, column in enumerate(("Sigma1.v", "Sigma2.v", "Sigma3.v")):
            assert np.max(np.abs(result[column][rows] - exact[:, j])) < 1e-6 * np.max(np.abs(exact)), column
        means[method] = result["iterations"][1:].mean()
    assert means["jacobi"] > means["gauss-seidel"] + 0.5, means


def test_gauss_seidel_and_jacobi_converge_to_the_same_coupled_solution():
    """Same tolerance, two orderings: the same signals to the tolerance's effect, Jacobi in more passes."""
    gs = CoSimulation(oscillators(tol=1e-12), settings(), STEP).run()
    jacobi = CoSimulation(oscillators(tol=1e-12), settings(method="jacobi"), STEP).run()
    assert np.max(np.abs(gs["Sigma2.v"] - jacobi["Sigma2.v"])) < 1e-10
    assert jacobi["iterations"][1:].mean() > gs["iterations"][1:].mean()


def test_per_connection_tolerances_steer_the_iterations():
    """A loose absolute tolerance on one connection only (Algorithm 2's eps_v vs eps_f) cuts passes; a relative
    tolerance alone (abs_tol = 0) also converges; the residual column stays within the tolerance."""
    tight = CoSimulation(oscillators(tol=1e-12), settings(), STEP).run()
    loose_system = oscillators(tol=1e-12)
    loose_system.connection(SENSOR).abs_tol = 1e-3
    loose_system.connection(ACTUATOR).abs_tol = 1e-3
    loose = CoSimulation(loose_system, settings(), STEP).run()
    assert loose["iterations"][1:].mean() < tight["iterations"][1:].mean()
    relative = oscillators()
    relative.abs_tol, relative.rel_tol = 0.0, 1e-9
    result = CoSimulation(relative, settings(), STEP).run()
    assert result.status == "ok" and not result.non_converged
    received = np.abs(result.data[["Sigma1.F", "Sigma2.v_left"]].to_numpy())
    assert np.all(result["residual"][1:] <= 1e-9 * received[1:].max(axis=1))


def test_iteration_cap_marks_the_steps_that_did_not_converge():
    """max_iterations = 2 with eps = 2.22e-15: each step stops after two passes, is listed as non-converged (and
    False in the 'converged' column) and the run is still 'ok' with a note saying how many."""
    result = CoSimulation(oscillators(), settings(t_end=0.5, max_iterations=2), STEP).run()
    assert result.status == "ok"
    assert set(result["iterations"][1:]) == {2}
    assert result.non_converged == np.flatnonzero(~result["converged"]).tolist()
    assert len(result.non_converged) > 400
    assert result.notes == [f"{len(result.non_converged)} step(s) reached max_iterations without converging"]


def test_linear_input_ramps_are_more_accurate_than_held_inputs():
    """Algorithm 1 line 11: ramping u from u(t) to u(t + dt) over a step (input derivatives) is far closer to
    the converged, dt -> 0 solution than holding u(t + dt) (hold_inputs)."""
    fine = CoSimulation(oscillators(), settings(dt=1e-4, t_end=1.0), STEP).run()["Sigma2.v"][::10]
    ramped = CoSimulation(oscillators(), settings(t_end=1.0), STEP).run()["Sigma2.v"]
    with pytest.warns(UserWarning, match="hold_inputs"):
        held = CoSimulation(oscillators(), settings(t_end=1.0, hold_inputs=True), STEP).run()
    assert held.notes == ["inputs are held at their latest value over each step (settings.hold_inputs)"]
    assert np.max(np.abs(held["Sigma2.v"] - fine)) > 100 * np.max(np.abs(ramped - fine))


@pytest.mark.parametrize("method, extrapolate, hold", [("gauss-seidel", 0, False), ("gauss-seidel", 2, False),
                                                       ("jacobi", 1, False), ("gauss-seidel", 1, True)])
def test_late_inputs_replay_what_a_non_iterative_pass_fed(method, extrapolate, hold):
    """One pass per step (max_iterations = 1) feeds Sigma2, stepped first (for Jacobi, every FMU), its coupled
    input v_left at its value at the step's start, or extrapolated from there (extrapolate = p): held by an FMU
    that cannot interpolate (hold_inputs here), ramped to by one that can. Sigma2 alone, driven by the coupled
    run's recorded v_left as a ``late`` excitation, must give that run's Sigma2 outputs bitwise. As a plain
    excitation (ramped to, or held at, u(t_n+1)) it differs by the coupling's lag of one step."""
    s = settings(dt=1e-2, max_iterations=1, method=method, extrapolate=extrapolate, hold_inputs=hold)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the held inputs' note
        coupled = CoSimulation(oscillators(), s, STEP).run()
        alone = System("Sigma2 alone", [Component("Sigma2", str(fmu_path("Oscillator")), {"c": 0.02})])
        v_left = coupled["Sigma2.v_left"]
        drive = {"Sigma2.F": np.ones_like, "Sigma2.v_left": lambda t: v_left}
        own = dataclasses.replace(s, order=["Sigma2"], record=["Sigma2.v", "Sigma2.f_left"])
        late = CoSimulation(alone, own, drive, late=["Sigma2.v_left"]).run()
        plain = CoSimulation(alone, own, drive).run()
    for signal in ("Sigma2.v", "Sigma2.f_left"):
        assert np.array_equal(late[signal], coupled[signal]), signal
        assert np.max(np.abs(plain[signal] - coupled[signal])) > 1e-8, signal  # round-off: 1e-16
    with pytest.raises(ValueError, match="late input Sigma2.x: not an excited input"):
        CoSimulation(alone, own, drive, late=["Sigma2.x"])


def test_iterate_false_computes_each_step_in_one_pass_after_an_iterated_initial_loop():
    """settings.iterate = False: one pass per step although both FMUs can roll back (as when one cannot), the
    initial loop at t = 0 still iterated (as many passes as the iterated run's), and the notes say so; the
    result is the one-pass coupling's, not the iterated one's."""
    system = oscillators()
    system.components[0].parameters["v0"] = 1.0  # Sigma1 moves at t = 0: the initial loop needs passes
    with pytest.warns(UserWarning, match="settings.iterate = false"):
        one_pass = CoSimulation(system, settings(dt=1e-2, iterate=False), STEP).run()
    iterated = CoSimulation(system, settings(dt=1e-2), STEP).run()
    passes = one_pass.data["iterations"].to_numpy()
    assert passes[0] == iterated.data["iterations"].iloc[0] > 1 and np.all(passes[1:] == 1)
    assert one_pass.notes == ["non-iterative coupling: each step is computed in one pass (settings.iterate = "
                              "false; max_iterations applies only to the initial loop at t = 0)"]
    assert np.max(np.abs(one_pass["Sigma2.v"] - iterated["Sigma2.v"])) > 1e-6


def test_a_step_computed_in_one_pass_is_not_relaxed():
    """Relaxation and Broyden turn a pass's outputs into the next pass's inputs; a step computed in one pass
    has no next pass, so they must leave it alone. Before, its outputs were relaxed into the next step's
    start, which filtered the coupling: with relaxation 0.5 the one-pass run (settings.iterate = False)
    differed from the unrelaxed one by 1.1 % of the sd of Sigma2.v, and with max_iterations = 1 by 2.9 % of
    that of Sigma1.F. Now they agree to round-off (the initial loop is iterated to the tolerance, relaxed or
    not) and bitwise with max_iterations = 1; the note says the settings act only at t = 0."""
    system = oscillators()
    system.components[0].parameters["v0"] = 1.0  # Sigma1 moves at t = 0: the initial loop needs passes
    cases = [({"iterate": False}, {"relaxation": 0.5}), ({"iterate": False}, {"relaxation": 0.5, "aitken": True}),
             ({"iterate": False}, {"relaxation": 0.5, "broyden": True}), ({"max_iterations": 1}, {"relaxation": 0.5})]
    for base, accelerated in cases:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            plain = CoSimulation(system, settings(dt=1e-2, **base), STEP).run()
            run = CoSimulation(system, settings(dt=1e-2, **base, **accelerated), STEP).run()
        for name in ("Sigma2.v", "Sigma1.F"):
            error = np.max(np.abs(run[name] - plain[name]))
            assert error == 0.0 if "max_iterations" in base else error < 1e-12 * np.std(plain[name]), (base, name)
        if "iterate" in base:
            assert "max_iterations, relaxation and broyden apply only to the initial loop" in run.notes[0]


def test_initial_algebraic_loop_at_t0():
    """Lines 1-3: with the spring of Sigma2 stretched at t = 0 (x0 = 0.3), Sigma1 receives f_left(0) = k x0 at
    t = 0 already, and the received value equals the sent one (no artefact)."""
    system = oscillators()
    system.component("Sigma2").parameters["x0"] = 0.3
    result = CoSimulation(system, settings(t_end=0.01)).run()
    assert result["Sigma1.F"][0] == result["Sigma2.f_left"][0] == pytest.approx(0.3, abs=1e-15)


def test_diverging_coupling_stops_early_as_unstable():
    """Large sensor/actuator gains and delays make the loop unstable: the run stops when a signal exceeds
    blowup, status 'unstable', one-line message with the signal and the time; data up to the last good step."""
    result = CoSimulation(oscillators([2.0, 0.2, 2.0, 0.2]), settings(dt=1e-2, t_end=60.0, blowup=1e6), STEP).run()
    assert result.status == "unstable"
    assert result.message.startswith("unstable coupling: ") and "exceeds blowup = 1e+06 at t = " in result.message
    assert 5.0 < result.time[-1] < 60.0
    assert np.all(np.abs(result.data.drop(columns=["converged"]).to_numpy()) <= 1e6)


def test_per_signal_bounds_leave_runs_inside_them_bitwise_unchanged_and_stop_the_others():
    """blowup_bounds (with artefacts, 2 s): bounds above every value change nothing, bit for bit; a bound on
    the recorded Sigma2.v below its peak ends the run 'unstable' before the first step beyond it, naming the
    signal, the bound and the time, with the data up to there unchanged; a bound on a received value names its
    connection; a bound above blowup leaves blowup in charge."""
    base = CoSimulation(oscillators(THETA), settings(), STEP).run()
    peak = {c: float(np.max(np.abs(base[c]))) for c in ("Sigma2.v", "Sigma1.F", "Sigma2.v_left", "Sigma2.f_left")}
    loose = CoSimulation(oscillators(THETA), settings(blowup_bounds={c: 1.01 * v for c, v in peak.items()}),
                         STEP).run()
    assert loose.status == "ok" and loose.data.equals(base.data)
    bound = 0.5 * peak["Sigma2.v"]
    cut = CoSimulation(oscillators(THETA), settings(blowup_bounds={"Sigma2.v": bound}), STEP).run()
    first = int(np.argmax(np.abs(base["Sigma2.v"]) > bound))
    assert cut.status == "unstable" and len(cut.data) == first
    assert cut.message == (f"unstable coupling: Sigma2.v = {base['Sigma2.v'][first]:.6g} exceeds its bound "
                           f"(blowup_bounds) = {bound:g} at t = {base.time[first]:.6g} s")
    assert cut.data.equals(base.data.iloc[:first])
    force = CoSimulation(oscillators(THETA), settings(blowup_bounds={"Sigma1.F": 0.5 * peak["Sigma1.F"]}), STEP).run()
    assert force.status == "unstable" and force.message.startswith(f"unstable coupling: {SENSOR} = ")
    wide = CoSimulation(oscillators([2.0, 0.2, 2.0, 0.2]), settings(dt=1e-2, t_end=60.0, blowup=1e6,
                                                                     blowup_bounds={"Sigma1.F": 1e9}), STEP).run()
    assert wide.status == "unstable" and "exceeds blowup = 1e+06 at t = " in wide.message


def test_huge_synchronisation_step_blows_up_without_hanging():
    """dt = 3 s with one pass per step (explicit coupling): unstable, reported, in a fraction of a second."""
    result = CoSimulation(oscillators(), settings(dt=3.0, t_end=3000.0, max_iterations=1), STEP).run()
    assert result.status == "unstable" and "Sigma2.v" in result.message
    assert result.wall_time < 5.0


def test_recorded_columns_and_files(tmp_path):
    """Every connection's sent (start port) and received (end port) value, the excitation, each QoI once, then
    iterations, residual, converged; CSV round trip exact; Parquet when pyarrow/fastparquet is installed, else
    a one-line error."""
    result = CoSimulation(oscillators(THETA), settings(t_end=0.2, record=["Sigma2.v", "Sigma1.x", "Sigma1.F"]),
                          STEP).run()
    assert list(result.data.columns) == ["Sigma2.f_left", "Sigma1.F", "Sigma1.v", "Sigma2.v_left", "Sigma2.F",
                                         "Sigma2.v", "Sigma1.x", "iterations", "residual", "converged"]
    assert result.data.index.name == "time" and len(result.data) == 201
    assert not np.array_equal(result["Sigma2.f_left"], result["Sigma1.F"])  # artefacts act between y and u
    back = pd.read_csv(result.save(tmp_path / "run.csv"), index_col="time")
    pd.testing.assert_frame_equal(back, result.data, check_exact=True, check_dtype=False)
    if any(importlib.util.find_spec(m) for m in ("pyarrow", "fastparquet")):
        pd.testing.assert_frame_equal(pd.read_parquet(result.save(tmp_path / "run.parquet")), result.data)
    else:
        with pytest.raises(ValueError, match="Parquet needs pyarrow or fastparquet"):
            result.save(tmp_path / "run.parquet")
    with pytest.raises(ValueError, match="unsupported result format"):
        result.save(tmp_path / "run.txt")


def test_progress_is_reported_in_percent_steps():
    fractions = []
    CoSimulation(oscillators(), settings(t_end=0.2), STEP).run(fractions.append)
    assert len(fractions) == 100 and fractions[-1] == 1.0 and fractions == sorted(fractions)


@pytest.mark.parametrize("order", [1, 2, 3])
def test_extrapolation_of_order_p_is_exact_on_polynomials_of_degree_p(order):
    """The first iterate's extrapolation through p + 1 equally spaced past values is the polynomial's value
    one step ahead: exact for degree p (here with the same coefficients in every connection), not for p + 1."""
    from fmicpem.master.algorithm import _extrapolate

    def poly(t, degree):
        return 0.5 + sum((k + 1) * t ** k for k in range(1, degree + 1))

    t = np.arange(order + 1, dtype=float)[::-1]  # t_n = p, ..., t_n-p = 0; the value wanted is at p + 1
    exact = [_extrapolate([[poly(x, order), 2 * poly(x, order)] for x in t])]
    assert exact[0] == pytest.approx([poly(order + 1.0, order), 2 * poly(order + 1.0, order)], rel=1e-12)
    higher = _extrapolate([[poly(x, order + 1)] for x in t])[0]
    assert abs(higher - poly(order + 1.0, order + 1)) > 1.0


def test_extrapolate_out_of_range_is_refused():
    with pytest.raises(ValueError, match="extrapolate must be 0-3"):
        MasterSettings(dt=0.1, t_end=1.0, extrapolate=4).n_steps()
