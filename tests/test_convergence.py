"""Convergence study of the active-truncation co-simulation (thesis Sec. 4.2.3, Fig. 4.8) and criterion (3.13).

Short runs (T = 10 s of the alpha = 0.8 study, about 20 co-simulations, ~35 s in all on 2 shared cores).
"""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest

from fmicpem.cli import main
from fmicpem.convergence import ConvergenceResult, ConvergenceStudy, Point
from fmicpem.examples.active_truncation import study_path
from fmicpem.fmu import build_all
from fmicpem.study import load_study

SWEEPS = {"dt": (0.0025, 0.005, 0.01, 0.02, 0.04), "elements": (40, 160, 320),
          "eps_v": (1e-8, 1e-7, 1e-4, 1e-2), "eps_f": (0.01, 1e3, 1e4)}


@pytest.fixture(scope="module")
def study():
    build_all()
    return load_study(study_path(0.8)).with_settings(t_end=10.0)


@pytest.fixture(scope="module")
def result(study) -> ConvergenceResult:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return ConvergenceStudy(study, SWEEPS).run()


def errors(result: ConvergenceResult, parameter: str, indicator: str = "phi_1") -> dict[float, float]:
    return {p.value: p.errors[indicator] for p in result.sweep(parameter)}


def test_every_run_completes_and_each_reference_has_zero_error(result):
    assert result.indicators == ["phi_1", "phi_2"]
    assert all(p.status == "ok" and p.non_converged == 0 for p in result.points)
    for parameter, finest in (("dt", 0.0025), ("elements", 320), ("eps_v", 1e-8), ("eps_f", 0.01)):
        sweep = result.sweep(parameter)
        assert sweep[0].value == finest and sweep[0].errors == {"phi_1": 0.0, "phi_2": 0.0}
        assert any(p.value == result.nominal[parameter] for p in sweep)  # nominal added to every sweep
        assert all(p.errors["phi_1"] > 0 and p.wall_per_second > 0 for p in sweep[1:])


def test_error_decreases_when_dt_is_refined_at_second_order(result):
    for indicator in ("phi_1", "phi_2"):
        e = errors(result, "dt", indicator)
        assert e[0.04] > e[0.02] > e[0.01] > e[0.005] > 0
        # trapezoidal FMU integration + linear input ramps with converged iterations: O(dt^2); the 20-40 ms pair
        # is above the tolerance floor (about 1.5e-6 at 10 ms), so it shows the order cleanly
        assert math.log2(e[0.04] / e[0.02]) == pytest.approx(2.0, abs=0.3)


def test_error_decreases_when_the_mesh_is_refined(result):
    for indicator in ("phi_1", "phi_2"):
        e = errors(result, "elements", indicator)
        assert e[40] > 2 * e[80] > 4 * e[160] > 0


def test_tighter_tolerances_reduce_the_error_and_loose_ones_hand_over_to_the_other_tolerance(result):
    v, f = errors(result, "eps_v"), errors(result, "eps_f")
    assert v[1e-7] < v[1e-6] and f[0.01] < f[0.1]
    # thesis Sec. 4.2.3: a very large eps_v leaves the iterations steered by eps_f alone (and conversely), so the
    # error stops changing (here to 1e-7 relative)
    assert v[1e-4] == pytest.approx(v[1e-2], rel=1e-4) and f[1e3] == pytest.approx(f[1e4], rel=1e-4)
    assert v[1e-2] > 1.2 * v[1e-6] and f[1e4] > 5 * f[0.1]
    passes = {p.value: p.passes for p in result.sweep("eps_f")}
    assert passes[1e4] < passes[0.01]


def test_nominal_runs_of_all_sweeps_are_the_same_run(result):
    nominal = [p for p in result.points if p.value == result.nominal[p.parameter]]
    assert len(nominal) == 4
    # the nominal error differs per sweep (different references) but every sweep ran the same system
    assert len({round(p.passes, 12) for p in nominal}) == 1


def test_cases_rebuild_the_mesh_in_static_equilibrium_and_set_the_tolerances(study):
    conv = ConvergenceStudy(study, {"dt": (0.005,)})
    system, settings = conv.case("elements", 80)
    reference = study.emulated_system()
    for component in system.components:
        expected = {**reference.component(component.name).parameters, "max_internal_step": 0.01}
        assert component.parameters == expected
    system, settings = conv.case("elements", 160)
    tension = reference.component("Sigma1").parameters["top_tension"]
    assert system.component("Sigma1").parameters["top_tension"] != tension  # re-balanced for the finer mesh
    system, settings = conv.case("eps_v", 1e-8)
    assert settings.dt == 0.01
    bond = system.bonds[0]
    assert [system.connection(c).abs_tol for c in bond.flow] == [1e-8, 1e-8]
    assert [system.connection(c).abs_tol for c in bond.effort] == [0.1, 0.1]
    system, settings = conv.case("dt", 0.005)
    assert settings.dt == 0.005 and system.component("Sigma2").parameters["max_internal_step"] == 0.005


def _result(errors_squared: dict[str, float]) -> ConvergenceResult:
    nominal = {"elements": 80, "dt": 0.01, "eps_v": 1e-6, "eps_f": 0.1}
    points = [Point(q, nominal[q], {"phi_1": math.sqrt(e)}, 0.02, 3.0, 0, "ok") for q, e in errors_squared.items()]
    return ConvergenceResult(points, nominal, 10.0)


def test_criterion_sums_the_nominal_errors_and_compares_with_10_to_the_minus_2_phi():
    result = _result({"elements": 3e-6, "dt": 1e-6})  # sum 4e-6 -> holds by 100 for phi <= 1.70
    assert result.phi_limit("phi_1") == pytest.approx(-0.5 * np.log10(4e-4))
    good, bad = result.criterion({"phi_1": 1.6}), result.criterion({"phi_1": 1.8})
    assert good[0].holds and good[0].ratio == pytest.approx(4e-6 / 10 ** -3.2)
    assert not bad[0].holds
    assert result.criterion({"phi_1": 1.8}, factor=10)[0].holds
    assert result.nominal_error_squared("phi_1", ("dt", "eps_v", "eps_f")) == pytest.approx(1e-6)
    assert result.criterion({"phi_1": 1.8}, parameters=("dt",))[0].holds


@pytest.mark.parametrize("values, message", [
    ({"steps": (1, 2)}, "unknown parameter 'steps'"),
    ({"dt": (0.003,)}, "dt: [0.003] s do not divide the duration T = 10 s"),
    ({"elements": (40.5,)}, "elements: values must be whole numbers"),
    ({"eps_f": (-1.0,)}, "eps_f: values must be positive numbers"),
    ({"eps_v": (1e-5,)}, "eps_v: needs a value finer than the nominal 1e-06 m/s"),
])
def test_bad_sweeps_are_one_line_errors_naming_the_parameter(study, values, message):
    with pytest.raises(ValueError) as error:
        ConvergenceStudy(study, values)
    assert message in str(error.value) and "\n" not in str(error.value)


def test_criterion_rejects_unknown_indicators():
    with pytest.raises(ValueError, match="phi: no error computed for indicator 'phi_3'"):
        _result({"dt": 1e-6}).criterion({"phi_3": 1.0})


def test_cli_prints_json_writes_the_figure_and_reports_errors_on_one_line(tmp_path, capsys):
    path = str(study_path(0.8))
    figure = tmp_path / "convergence.png"
    code = main(["convergence", path, "--stop-time", "2", "--parameters", "dt,eps_f", "--values", "dt=0.005",
                 "--values", "eps_f=0.01", "--phi", "phi_1=1.27", "--json", "--quiet", "--figure", str(figure)])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and figure.stat().st_size > 10000
    assert [(p["parameter"], p["value"]) for p in out["points"]] == [("dt", 0.005), ("dt", 0.01),
                                                                        ("eps_f", 0.01), ("eps_f", 0.1)]
    assert out["criterion"][0]["indicator"] == "phi_1" and out["criterion"][0]["holds"] is True
    for argv, message in ((["--parameters", "dt,foo"], "--parameters: unknown ['foo']"),
                          (["--values", "dt0.005"], "--values 'dt0.005' must be NAME=V1,V2,..."),
                          (["--phi", "phi_1"], "--phi 'phi_1' is not of the form NAME=VALUE")):
        assert main(["convergence", path, *argv]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1
