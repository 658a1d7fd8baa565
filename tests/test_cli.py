"""Command line: info, simulate and evaluate (including the thesis phi = 0.70 acceptance run), progress
display, and one-line errors with exit status 2."""

import io
import json
import subprocess
import sys
from pathlib import Path

import pytest

from fmicpem.cli import main
from fmicpem.cli.options import ProgressLine
from fmicpem.fidelity import PHI_CAP
from fmicpem.fmu import build_all

ROOT = Path(__file__).resolve().parents[1]
STUDY = ROOT / "models" / "oscillator" / "study.toml"
SYSTEM = ROOT / "models" / "oscillator" / "system.ssd"
THESIS_THETA = "0.990,0.01853,0.993,0.01717"


def test_evaluate_reproduces_phi_0_70_for_the_worst_case_of_thesis_figure_3_6():
    """``fmicpem evaluate study.toml --theta theta(3) --json`` (T = 100 s, in a fresh process) prints phi = 0.70."""
    cli = "import sys; from fmicpem.cli import main; sys.exit(main())"
    out = subprocess.run([sys.executable, "-c", cli, "evaluate", str(STUDY), "--theta", THESIS_THETA, "--json",
                          "--quiet"], capture_output=True, text=True, check=True)
    values = json.loads(out.stdout)
    assert set(values) == {"phi", "power_mismatch"}
    assert values["phi"]["value"] == pytest.approx(0.70, abs=0.02)
    assert values["phi"]["flags"] == [] and out.stderr == ""


def test_evaluate_at_nominal_theta_is_capped_and_flagged_and_shows_progress(capsys):
    """--theta nominal (short T): every indicator is PHI_CAP with flag identical; progress lines go to stderr."""
    assert main(["evaluate", str(STUDY), "--theta", "1,0,1,0", "--stop-time", "0.5", "--json"]) == 0
    captured = capsys.readouterr()
    values = json.loads(captured.out)
    assert {k: (v["value"], v["flags"]) for k, v in values.items()} == {
        "phi": (PHI_CAP, ["identical"]), "power_mismatch": (PHI_CAP, ["identical"])}
    assert "emulated: 100%" in captured.err and "artefacts: 100%" in captured.err
    assert main(["evaluate", str(STUDY), "--theta", "nominal", "--stop-time", "0.5", "--quiet"]) == 0
    captured = capsys.readouterr()
    assert "phi = 15.0000" in captured.out and "flags: identical" in captured.out and captured.err == ""


@pytest.mark.parametrize("command", ["fidelity", "diagnose"])
def test_dask_local_takes_the_number_of_workers(command):
    """--dask local with --workers N names a LocalCluster of N processes (the options used to exclude each
    other, so a LocalCluster always had the default size); a scheduler address passes through."""
    from fmicpem.cli import build_parser
    from fmicpem.cli.options import executor

    extra = ["--measured", "run.csv"] if command == "diagnose" else []
    args = build_parser().parse_args([command, "study.toml", *extra, "--dask", "local", "--workers", "3"])
    assert (executor(args), args.workers) == ("dask-local", 3)
    args = build_parser().parse_args([command, "study.toml", *extra, "--dask", "tcp://10.0.0.1:8786"])
    assert executor(args) == "tcp://10.0.0.1:8786"
    assert executor(build_parser().parse_args([command, "study.toml", *extra])) == "local"


def test_progress_line_rewrites_in_place_and_is_silent_when_quiet():
    """One '\\rlabel: NN%' per new percentage, a new line per label, a final newline; nothing with quiet."""
    stream = io.StringIO()
    line = ProgressLine(False, stream)
    for f in (0.5, 0.5, 1.0):
        line("run", f)
    line("next", 0.25)
    line.close()
    assert stream.getvalue() == "\rrun:  50%\rrun: 100%\n\rnext:  25%\n"
    quiet = io.StringIO()
    ProgressLine(True, quiet)("run", 0.5)
    assert quiet.getvalue() == ""


def test_info_lists_fmu_variables_and_capabilities(capsys):
    """An FMU: name, causality, type, unit, start of each variable; its co-simulation capabilities."""
    fmu = build_all()["Oscillator"]
    assert main(["info", str(fmu), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["fmi_version"] == "2.0" and info["capabilities"]["coSimulation"]["canGetAndSetFMUstate"] is True
    variables = {v["name"]: v for v in info["variables"]}
    assert variables["k"] == {"name": "k", "causality": "parameter", "type": "Real", "unit": "N/m", "start": "1.0"}
    assert variables["f_left"]["causality"] == "output"
    assert main(["info", str(fmu)]) == 0
    assert "f_left" in capsys.readouterr().out


def test_info_lists_system_components_connections_chains_and_bonds(capsys):
    """A system: both components, both connections with their chains, the two chains and the bond."""
    assert main(["info", str(SYSTEM), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert [c["name"] for c in info["components"]] == ["Sigma1", "Sigma2"]
    assert [(c["name"], c["chain"]) for c in info["connections"]] == [
        ("Sigma2.f_left->Sigma1.F", "sensor"), ("Sigma1.v->Sigma2.v_left", "actuator")]
    assert info["chains"][0]["artefacts"] == [{"kind": "gain", "factor": 1.0}, {"kind": "delay", "duration": 0.0}]
    assert info["bonds"] == [{"name": "interface", "effort": ["Sigma2.f_left->Sigma1.F"],
                              "flow": ["Sigma1.v->Sigma2.v_left"]}]
    assert main(["info", str(SYSTEM)]) == 0
    assert "sensor on Sigma2.f_left->Sigma1.F: gain(factor=1.0) -> delay(duration=0.0)" in capsys.readouterr().out


def test_simulate_writes_signals_and_a_summary(tmp_path, capsys):
    """A 0.5 s run with a step force and a parameter override: signals.csv has the port columns and 501 rows,
    summary.json the iteration statistics and status; the excitation column holds the step."""
    import pandas as pd

    out = tmp_path / "run"
    assert main(["simulate", str(SYSTEM), "--stop-time", "0.5", "--excite", "Sigma2.F=step:value=2",
                 "--record", "Sigma2.v", "--set", "Sigma1.c=0.05", "--out", str(out), "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert json.loads(capsys.readouterr().out) == summary
    assert summary["status"] == "ok" and summary["steps"] == 500 and summary["non_converged_steps"] == 0
    assert 1 <= summary["iterations"]["mean"] <= summary["iterations"]["max"] and summary["wall_time_s"] > 0
    signals = pd.read_csv(out / "signals.csv", index_col="time")
    assert len(signals) == 501 and (signals["Sigma2.F"] == 2.0).all()
    assert {"Sigma2.f_left", "Sigma1.F", "Sigma1.v", "Sigma2.v_left", "Sigma2.v", "iterations"} <= set(signals)


def test_simulate_and_evaluate_run_a_system_packed_as_an_ssp_archive(tmp_path, capsys):
    """The oscillators' system written as an .ssp with the Oscillator FMU inside (both components use it): a
    run of it gives the .ssd's signals bitwise, and a study whose ``system`` is the .ssp evaluates as the
    bundled study does (the FMU is extracted from the archive for the run)."""
    import pandas as pd

    from fmicpem.fmu import fmu_path
    from fmicpem.system import read_ssd, write_ssp

    system = read_ssd(SYSTEM)
    for component in system.components:
        component.source = "resources/Oscillator.fmu"
    write_ssp(system, tmp_path / "system.ssp", fmus={"Sigma1": fmu_path("Oscillator")})
    runs = {}
    for name, path in (("ssd", SYSTEM), ("ssp", tmp_path / "system.ssp")):
        assert main(["simulate", str(path), "--stop-time", "0.5", "--excite", "Sigma2.F=step:value=2",
                     "--out", str(tmp_path / name), "--quiet"]) == 0
        runs[name] = pd.read_csv(tmp_path / name / "signals.csv", index_col="time").drop(columns="residual")
    pd.testing.assert_frame_equal(runs["ssp"], runs["ssd"], check_exact=True)
    capsys.readouterr()
    study = tmp_path / "study.toml"
    study.write_text(STUDY.read_text().replace('system = "system.ssd"', 'system = "system.ssp"'))
    for path in (STUDY, study):
        assert main(["evaluate", str(path), "--theta", THESIS_THETA, "--stop-time", "2", "--json"]) == 0
        runs[path] = json.loads(capsys.readouterr().out)
    assert runs[study] == runs[STUDY]


@pytest.mark.parametrize("argv, message", [
    (["evaluate", str(STUDY), "--theta", "1,2"], "theta needs 4 finite values"),
    (["evaluate", str(STUDY), "--theta", "a,b,c,d"], "not comma-separated numbers"),
    (["evaluate", "missing.toml", "--theta", "nominal"], "missing.toml: cannot read the study file"),
    (["info", "missing.fmu"], "missing.fmu: no such file"),
    (["info", str(STUDY)], "expected a system file"),
    (["simulate", str(SYSTEM), "--out", "x", "--excite", "Sigma2.F=ramp:value=1"], "unknown excitation kind"),
    (["simulate", str(SYSTEM), "--out", "x", "--set", "Nobody.c=1"], "unknown component"),
])
def test_expected_errors_are_one_line_with_exit_status_2(capsys, argv, message):
    """Bad theta, missing files, wrong file kinds, bad excitation or parameters: one stderr line, exit 2."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err and err.startswith(f"fmicpem {argv[0]}: error: ")


def test_a_numerical_failure_keeps_its_traceback(monkeypatch):
    """numpy's LinAlgError is a ValueError, but it is a failure inside fmicpem, not bad input: main lets it
    through (a traceback) instead of printing one line."""
    import numpy as np

    import fmicpem.cli.info as info

    def fail(args):  # noqa: ANN001, ANN202
        raise np.linalg.LinAlgError("Matrix is not positive definite")

    monkeypatch.setattr(info, "run", fail)
    with pytest.raises(np.linalg.LinAlgError):
        main(["info", str(STUDY)])


def test_a_study_file_error_names_file_and_field_through_the_cli(tmp_path, capsys):
    """A theta on an unknown chain: 'fmicpem evaluate: error: FILE: theta[1].chain: no chain ...', exit 2."""
    text = STUDY.read_text().replace('system = "system.ssd"', f'system = "{SYSTEM}"')
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('chain = "sensor"\nartefact = "delay"', 'chain = "sensr"\nartefact = "delay"'))
    assert main(["evaluate", str(bad), "--theta", "nominal"]) == 2
    assert f"{bad}: theta[1].chain: no chain 'sensr'" in capsys.readouterr().err


def test_diagnose_prints_the_verdict_each_selected_effect_and_the_reduction_intervals(monkeypatch, capsys):
    """The text output of ``fmicpem diagnose`` (the diagnosis is a stand-in summary here; the engine is tested
    in tests/test_diagnosis*.py): the verdict, each selected effect with its values, intervals and the bias
    removed, the gap reduction's intervals in per cent, any ambiguity, and the notes on how the records were read
    and the model run."""
    import fmicpem.diagnosis.engine as engine

    summary = {"verdict": "significant gap: delay at chain:actuator",
               "selected": [{"effect": "delay", "location": "chain:actuator", "delta_bic": -70022.84,
                             "parameters": {"duration": {"value": 0.024986, "low": 0.024817, "high": 0.025155,
                                                         "bias": 0.000197}}}],
               "gap_reduction": {"interval": {"calibration": [0.8584, 0.8590],
                                              "validation": {"v.csv": [0.5342, 0.5347]}}},
               "ambiguous": [{"candidates": ["delay at chain:actuator", "first_order at chain:actuator"],
                              "reason": "the excitation cannot separate them"}],
               "notes": ["run.csv: columns not mapped, ignored: spare",
                         "model: Sigma2 cannot interpolate inputs: they are held at their latest value over each step "
                         "instead of ramped"]}
    monkeypatch.setattr(engine, "diagnose", lambda *args, **kwargs: summary)
    assert main(["diagnose", str(STUDY), "--measured", "run.csv", "--quiet"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines == [
        "significant gap: delay at chain:actuator",
        "  delay at chain:actuator: duration = 0.02499 [0.02482, 0.02516] (bias 0.000197 removed) "
        "(delta BIC -70022.8)",
        "  gap reduction, 95 % interval: calibration [85.8 %, 85.9 %]; validation v.csv [53.4 %, 53.5 %]",
        "  ambiguous: delay at chain:actuator / first_order at chain:actuator: the excitation cannot separate them",
        "  note: run.csv: columns not mapped, ignored: spare",
        "  note: model: Sigma2 cannot interpolate inputs: they are held at their latest value over each step instead "
        "of ramped"]
