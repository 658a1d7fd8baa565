"""CableSegment FMU: thesis Table 4.2 eigenperiods, statics, and the time integrator against exact solutions."""

import math

import numpy as np
import pytest
import scipy.linalg

from fmicpem.fmu import fmu_path
from fmicpem.fmu.instance import FMUInstance
from fmicpem.substructures import analyse_cable
from fmicpem.substructures.table_4_2 import COLUMNS, THESIS, THESIS_AXIAL_PERIOD, analytic_periods, compare

RHO, CD, D = 1025.0, 1.6, 0.264


@pytest.fixture(scope="module")
def table():
    return compare()


@pytest.mark.parametrize("label", [label for label, _ in COLUMNS])
def test_table_4_2_first_ten_modes_within_one_percent(table, label):
    """Each numerical column of thesis Table 4.2: the 10 first eigenperiods within 1 % of the thesis."""
    ours, theirs = table[label].to_numpy()[:10], table[f"{label} (thesis)"].to_numpy()[:10]
    assert np.all(np.abs(ours / theirs - 1) < 0.01), np.round(100 * (ours / theirs - 1), 2)


def test_table_4_2_fine_stiff_weightless_vertical_line_is_the_analytic_string(table):
    """500 elements, stiffness x10, weightless, vertical: modes 1-15 within 0.1 % of the string (4.7)."""
    ours = table[COLUMNS[0][0]].to_numpy()
    assert np.all(np.abs(ours / analytic_periods() - 1) < 1e-3)
    assert analytic_periods()[0] == pytest.approx(4 * 1934 / 157.5, rel=1e-3)  # c_t = 157.5 m/s (Table 4.1)


@pytest.mark.parametrize("column", range(2, 6))
def test_table_4_2_first_axial_mode(table, column):
    """With nominal stiffness the 11th mode is the first axial mode, at 2.41 s (thesis) within 1 %."""
    label = COLUMNS[column][0]
    axial = table.index[table[f"{label} axial"]].tolist()
    assert axial[0] == 11
    assert table.loc[11, label] == pytest.approx(THESIS_AXIAL_PERIOD, rel=0.01)
    assert THESIS[column][10] == THESIS_AXIAL_PERIOD


def test_rayleigh_damping_ratios_of_table_4_1():
    """Modal damping ratios omega a2 / 2 span 0.30 %-5.73 % over modes 1-10 (Table 4.1)."""
    zeta = analyse_cable({}, 10).damping_ratios
    assert zeta[0] == pytest.approx(0.0030, abs=5e-5)
    assert zeta[9] == pytest.approx(0.0573, abs=5e-4)


def _drag_per_node(nodes: np.ndarray, depth: float = 1200.0, surface: float = 0.5) -> np.ndarray:
    """Independent numpy drag of the static current on the half-elements at each node (N)."""
    force = np.zeros_like(nodes)
    for e in range(len(nodes) - 1):
        d = nodes[e + 1] - nodes[e]
        length = np.linalg.norm(d)
        t = d / length
        for k in (e, e + 1):
            u = np.array([surface * np.clip(nodes[k, 1] / depth, 0, 1), 0.0])
            un = u - (u @ t) * t
            force[k] += 0.5 * RHO * CD * D * 0.5 * length * np.linalg.norm(un) * un
    return force


def test_statics_of_the_full_line():
    """Nominal line (Table 4.1, 1200 m depth, current): the top reaches the surface, the top element tension
    is T0, the angle at the alpha = 0.8 truncation height is 39.2 deg from the horizontal (thesis Sec. 5.1.3),
    and the anchor force balances the top force, the weight and an independently computed current drag."""
    analysis = analyse_cable({})
    nodes = analysis.nodes
    assert nodes[-1, 1] == pytest.approx(1200.0, abs=0.5)
    assert analysis.angle_at(0.8 * 1200) == pytest.approx(39.2, abs=0.05)
    with FMUInstance(fmu_path("CableSegment"), "line") as line:
        anchor = np.array([line.get("fx_bottom"), line.get("fz_bottom")])
        top = np.array([line.get("fx_top_total"), line.get("fz_top_total")])
        assert line.get("tension_top_static") == pytest.approx(2.5e6, rel=1e-3)
    assert np.linalg.norm(top) == pytest.approx(2.5e6, rel=1e-12)
    assert math.degrees(math.atan2(top[0], top[1])) == pytest.approx(50.0, abs=1e-9)
    drag = _drag_per_node(nodes).sum(axis=0)
    weight = np.array([0.0, -93.2 * 1934.0])
    assert drag[0] > 1e3  # the current matters (about 8.6 kN)
    np.testing.assert_allclose(anchor, top + weight + drag, rtol=0, atol=1.0)  # 1 N out of MN


def test_weightless_vertical_line_without_current_is_straight_with_uniform_tension():
    """Without weight and current: a straight vertical line, stretched by T0 L / EA, tension T0 everywhere."""
    a = analyse_cable({"submerged_weight": 0.0, "top_angle": 0.0, "current_surface": 0.0})
    ea = 8.513e9 * math.pi * 0.264 ** 2 / 4
    np.testing.assert_allclose(a.tension, 2.5e6, rtol=1e-9)
    np.testing.assert_allclose(a.nodes[:, 0], 0.0, atol=1e-9)
    assert a.nodes[-1, 1] == pytest.approx(1934.0 * (1 + 2.5e6 / ea), rel=1e-10)


def _exact_linear_response(params: dict, dt: float, n_steps: int, force, vbottom) -> dict:
    """Exact response of M u'' + C u' + K u = f(t) for inputs linear on each step (augmented matrix
    exponential), from the FMU's exported matrices; no drag (C_d = 0). ``force`` is the x top force and
    ``vbottom`` the x bottom velocity. Returns top velocity and the dynamic force on the support."""
    a = analyse_cable(params, n_modes=1)
    M, K, C = a.M, a.K, a.C
    f, b = slice(2, None), slice(0, 2)
    nf = M.shape[0] - 2
    Minv = np.linalg.inv(M[f, f])
    n = 2 * nf
    # state z = [u, v]; inputs on a step: F(s) = F0 + F1 s, vb(s) = V0 + V1 s, ub(s) = U0 + V0 s + V1 s^2/2
    A = np.zeros((n, n))
    A[:nf, nf:] = np.eye(nf)
    A[nf:, :nf] = -Minv @ K[f, f]
    A[nf:, nf:] = -Minv @ C[f, f]
    out_v, out_r = [], []
    z = np.zeros(n)
    ub = np.zeros(2)
    for step in range(n_steps):
        t = step * dt
        F0, F1 = force(t), (force(t + dt) - force(t)) / dt
        V0 = np.array([vbottom(t), 0.0])
        V1 = np.array([vbottom(t + dt) - vbottom(t), 0.0]) / dt
        # rhs(s) = g0 + g1 s + g2 s^2 for the accelerations
        g0 = np.zeros(nf); g1 = np.zeros(nf); g2 = np.zeros(nf)
        g0[-2] += F0; g1[-2] += F1
        g0 -= M[f, b] @ V1 + C[f, b] @ V0 + K[f, b] @ ub
        g1 -= C[f, b] @ V1 + K[f, b] @ V0
        g2 -= K[f, b] @ (V1 / 2)
        aug = np.zeros((n + 3, n + 3))
        aug[:n, :n] = A
        aug[nf:n, n] = Minv @ g0
        aug[nf:n, n + 1] = Minv @ g1
        aug[nf:n, n + 2] = 2 * (Minv @ g2)  # third augmented state is s^2 / 2
        aug[n + 1, n] = 1.0  # d(s)/ds = 1
        aug[n + 2, n + 1] = 1.0  # d(s^2/2)/ds = s
        E = scipy.linalg.expm(aug * dt)
        z = E[:n, :n] @ z + E[:n, n]
        ub = ub + dt * V0 + dt ** 2 / 2 * V1
        u, v = z[:nf], z[nf:]
        acc = Minv @ (g0 + g1 * dt + g2 * dt ** 2 - C[f, f] @ v - K[f, f] @ u)
        vb = V0 + V1 * dt
        reaction = M[b, b] @ V1 + C[b, b] @ vb + K[b, b] @ ub + M[b, f] @ acc + C[b, f] @ v + K[b, f] @ u
        out_v.append(v[-2:].copy())
        out_r.append(-reaction)
    return {"v_top": np.array(out_v), "force_bottom": np.array(out_r)}


def _fmu_response(params: dict, dt: float, n_steps: int, force, vbottom, internal: float) -> dict:
    out_v, out_r = [], []
    with FMUInstance(fmu_path("CableSegment"), "line", {"max_internal_step": internal, **params}) as line:
        static = np.array([line.get("fx_bottom"), line.get("fz_bottom")])
        vr = {n: line.variable(n).valueReference for n in ("fx_top", "vx_bottom")}
        for step in range(n_steps):
            t = step * dt
            line.fmu.setReal([vr["fx_top"], vr["vx_bottom"]], [force(t), vbottom(t)])
            line.fmu.setRealInputDerivatives([vr["fx_top"], vr["vx_bottom"]], [1, 1],
                                             [(force(t + dt) - force(t)) / dt, (vbottom(t + dt) - vbottom(t)) / dt])
            line.do_step(dt)
            out_v.append([line.get("vx_top"), line.get("vz_top")])
            out_r.append(np.array([line.get("fx_bottom"), line.get("fz_bottom")]) - static)
    return {"v_top": np.array(out_v), "force_bottom": np.array(out_r)}


LINEAR = {"n_elements": 12, "drag_coefficient": 0.0}


def _relative_error(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


@pytest.mark.parametrize("rho_inf", [1.0, 0.5])
def test_time_integration_matches_the_exact_linear_solution(rho_inf):
    """Without drag the model is linear: top velocity and support force from the FMU (top force and bottom
    velocity ramps, 10 ms steps) agree with the exact solution within 0.1 % (0.2 % with rho_inf = 0.5: a larger
    error constant), and the error falls about fourfold when the internal step is halved: second order, for
    Newmark's trapezoidal rule (rho_inf = 1) and for generalised-alpha with numerical damping (rho_inf = 0.5)."""
    dt, n = 0.01, 1500
    force = lambda t: 2e5 * math.sin(2 * math.pi * t / 8.0)  # noqa: E731
    vbottom = lambda t: 0.3 * math.sin(2 * math.pi * t / 5.0)  # noqa: E731
    exact = _exact_linear_response(LINEAR, dt, n, force, vbottom)
    errors = []
    for internal in (0.01, 0.005):
        sim = _fmu_response({**LINEAR, "rho_inf": rho_inf}, dt, n, force, vbottom, internal)
        errors.append([_relative_error(sim[k], exact[k]) for k in ("v_top", "force_bottom")])
    errors = np.array(errors)
    assert np.all(errors[0] < (1e-3 if rho_inf == 1.0 else 2e-3)), errors
    assert np.all((errors[0] / errors[1] > 3.0) & (errors[0] / errors[1] < 5.0)), errors


def test_generalised_alpha_damps_the_nyquist_ringing_of_the_trapezoidal_rule():
    """A kink of the bottom velocity (its ramp slope jumps from 0 to 0.1 m/s^2 at t = 1 s) on an 80-element line
    (24 m elements: stiff axial modes, omega dt up to 3 and damping ratios up to 7 at dt = 10 ms). The
    trapezoidal rule (rho_inf = 1) keeps those overdamped modes as a sign-alternating oscillation of the
    support force (amplification near -1 per step); generalised-alpha with rho_inf = 0.5 damps it. Measured:
    the largest second difference of the support force over 1.1-1.5 s is 14.5 N (trapezoidal), 0.81 N
    (rho_inf = 0.5) and 0.063 N for the exact solution (matrix exponential, as above; too slow for CI)."""
    dt, n = 0.01, 150
    force = lambda t: 0.0  # noqa: E731
    vbottom = lambda t: 0.1 * max(t - 1.0, 0.0)  # noqa: E731
    params = {**LINEAR, "n_elements": 80}
    window = slice(int(1.1 / dt), int(1.5 / dt))

    def ringing(rho_inf: float) -> float:
        sim = _fmu_response({**params, "rho_inf": rho_inf}, dt, n, force, vbottom, dt)["force_bottom"][:, 0]
        return float(np.abs(np.diff(sim, 2)[window]).max())

    trapezoidal, damped = ringing(1.0), ringing(0.5)
    assert trapezoidal > 10 * damped, (trapezoidal, damped)
    assert damped < 2.0, damped


def test_rho_inf_out_of_range_is_refused():
    """rho_inf outside [0, 1] is an FMU error naming the parameter."""
    with pytest.raises(Exception, match="rho_inf"):
        with FMUInstance(fmu_path("CableSegment"), "line", {**LINEAR, "rho_inf": 1.5}):
            pass


def test_drag_is_integrated_to_second_order():
    """With drag (nonlinear) there is no closed form: successive halvings of the internal step give errors
    (against a 0.625 ms reference) that shrink about fourfold, and the drag visibly damps the response."""
    dt, n = 0.01, 600
    force = lambda t: 5e5 * math.sin(2 * math.pi * t / 3.0)  # noqa: E731
    zero = lambda t: 0.0  # noqa: E731
    params = {"n_elements": 12}
    ref = _fmu_response(params, dt, n, force, zero, 0.000625)["v_top"]
    err = [_relative_error(_fmu_response(params, dt, n, force, zero, h)["v_top"], ref) for h in (0.01, 0.005, 0.0025)]
    assert err[0] / err[1] == pytest.approx(4.0, rel=0.25) and err[1] / err[2] == pytest.approx(4.0, rel=0.25)
    undamped = _fmu_response({**params, "drag_coefficient": 0.0}, dt, n, force, zero, 0.01)["v_top"]
    assert _relative_error(undamped, ref) > 0.01


def test_power_outputs_are_force_times_velocity():
    """power_top = top force . top velocity and power_bottom = support force . bottom velocity."""
    with FMUInstance(fmu_path("CableSegment"), "line", {"n_elements": 10}) as line:
        line.set("vx_bottom", 0.1)
        line.set("fz_top", 1e5)
        for _ in range(50):
            line.do_step(0.01)
        g = line.get
        assert g("power_top") == pytest.approx(g("fx_top_total") * g("vx_top") + g("fz_top_total") * g("vz_top"))
        assert g("power_bottom") == pytest.approx(g("fx_bottom") * 0.1)


def test_total_top_force_mode_equals_increment_mode():
    """top_force_is_total = 1 with the static force added to the inputs gives the same motion as increments."""
    runs = []
    for total in (0, 1):
        with FMUInstance(fmu_path("CableSegment"), "line", {"n_elements": 10, "top_force_is_total": total}) as line:
            static = 2.5e6 * np.array([math.sin(math.radians(50)), math.cos(math.radians(50))])
            base = static if total else np.zeros(2)
            line.set("fx_top", base[0] + 1e5)
            line.set("fz_top", base[1])
            for _ in range(100):
                line.do_step(0.01)
            runs.append([line.get("vx_top"), line.get("fx_bottom")])
    np.testing.assert_allclose(runs[0], runs[1], rtol=1e-9)


def _dense_newmark_with_drag(params: dict, dt: float, n_steps: int, force, vbottom) -> dict:
    """Independent dense numpy Newmark (average acceleration, one sub-step per step) of the FMU's equations
    with the quadratic normal drag solved to round-off, on the FMU's own matrices and static shape: the
    reference for the banded solver, the node-by-node drag and the lower-end force output."""
    a_ = analyse_cable(params, n_modes=1)
    M, K, C, X = a_.M, a_.K, a_.C, a_.nodes
    f, b = slice(2, None), slice(0, 2)
    nf = M.shape[0] - 2
    d = np.diff(X, axis=0)
    length = np.linalg.norm(d, axis=1)
    t = d / length[:, None]
    c = 0.5 * RHO * CD * D * 0.5 * length
    uc = 0.5 * np.clip(X[:, 1] / 1200.0, 0.0, 1.0)

    def drag(vel):  # vel [nodes, 2] -> drag per node [nodes, 2]
        out = np.zeros_like(vel)
        for e in range(len(length)):
            for k in (e, e + 1):
                u = np.array([uc[k], 0.0]) - vel[k]
                un = u - (u @ t[e]) * t[e]
                out[k] += c[e] * np.linalg.norm(un) * un
        return out

    D0 = drag(np.zeros_like(X))
    dD = lambda vb, v: (drag(np.vstack([vb, v.reshape(-1, 2)])) - D0).ravel()  # noqa: E731

    beta, gamma, h = 0.25, 0.5, dt
    u, v, ub = np.zeros(nf), np.zeros(nf), np.zeros(2)
    out_v, out_r = [], []
    for step in range(n_steps):
        t0 = step * dt
        F0, F1 = force(t0), (force(t0 + dt) - force(t0)) / dt
        vb0 = np.array([vbottom(t0), 0.0])
        ab = np.array([vbottom(t0 + dt) - vbottom(t0), 0.0]) / dt
        ftop = np.zeros(nf)
        ftop[-2] = F0
        a = np.linalg.solve(M[f, f], ftop + dD(vb0, v)[2:] - C[f, f] @ v - K[f, f] @ u
                            - M[f, b] @ ab - C[f, b] @ vb0 - K[f, b] @ ub)
        vb1 = vb0 + ab * h
        ub1 = ub + 0.5 * h * (vb0 + vb1)
        ftop[-2] = F0 + F1 * h

        def end(du):
            a1 = (du - h * v - h * h * (0.5 - beta) * a) / (beta * h * h)
            return a1, v + h * ((1 - gamma) * a + gamma * a1)

        du = h * v + 0.5 * h * h * a
        for _ in range(100):  # fixed point on the drag, to round-off
            a1, v1 = end(du)
            rhs = ftop + dD(vb1, v1)[2:] - M[f, b] @ ab - C[f, b] @ vb1 - K[f, b] @ ub1
            # M a1 + C v1 + K (u + du) = rhs, with a1, v1 affine in du
            Keff = K[f, f] + gamma / (beta * h) * C[f, f] + M[f, f] / (beta * h * h)
            known = rhs - K[f, f] @ u + M[f, f] @ (v / (beta * h) + (0.5 / beta - 1) * a) \
                - C[f, f] @ ((1 - gamma / beta) * v + h * (1 - 0.5 * gamma / beta) * a)
            new = np.linalg.solve(Keff, known)
            if np.max(np.abs(new - du)) <= 1e-15 * max(np.max(np.abs(new)), 1e-12):
                du = new
                break
            du = new
        a1, v1 = end(du)
        u, v, ub = u + du, v1, ub1
        reaction = (M[b, b] @ ab + C[b, b] @ vb1 + K[b, b] @ ub + M[b, f] @ a1 + C[b, f] @ v + K[b, f] @ u
                    - dD(vb1, v)[:2])
        out_v.append(v[-2:].copy())
        out_r.append(-reaction)
    return {"v_top": np.array(out_v), "force_bottom": np.array(out_r)}


@pytest.mark.parametrize("elements", [1, 2, 3, 5, 12])
def test_banded_integrator_with_drag_equals_a_dense_reference(elements):
    """With drag and both ends driven, the FMU (banded factor and substitutions, drag summed node by node,
    iterations stopped at 1e-10) equals a dense numpy Newmark of the same equations solved to round-off, for
    short lines too (every row of a short band is a boundary row): within 1e-8 of the peaks. Large inputs make
    the drag matter (several iterations per step)."""
    dt, n = 0.01, 300
    force = lambda t: 3e5 * math.sin(2 * math.pi * t / 3.0)  # noqa: E731
    vbottom = lambda t: 0.8 * math.sin(2 * math.pi * t / 2.0)  # noqa: E731
    params = {"n_elements": elements, "length": 400.0}
    ref = _dense_newmark_with_drag(params, dt, n, force, vbottom)
    sim = _fmu_response(params, dt, n, force, vbottom, 0.01)
    for key in ("v_top", "force_bottom"):
        peak = np.max(np.abs(ref[key]))
        assert np.max(np.abs(sim[key] - ref[key])) < 1e-8 * peak, (key, np.max(np.abs(sim[key] - ref[key])) / peak)
