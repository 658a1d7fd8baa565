"""`fmicpem fidelity`, `assess` and `bounds-check` end to end on a short version of the oscillator study."""

import dataclasses
import hashlib
import html
import json
import os
import pickle
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from fmicpem.analysis import AnalysisResult
from fmicpem.analysis.fingerprint import PACKAGE, code_fingerprint, in_runs
from fmicpem.analysis.runs import open_study, prepare_reference, run_task
from fmicpem.analysis.report import write_report
from fmicpem.analysis.summary import summarise
from fmicpem.analysis.values import indicator_values
from fmicpem.fmu import build_all
from fmicpem.execution import Task
from fmicpem.study import load_study
from fmicpem.system.model import Component, System
from fmicpem.uq import SparsePCE, nested_lhs, pce_convergence
from fmicpem.uq.design_opt import OptimalDesign

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> Path:
    """models/oscillator/study.toml with T = 4 s, a 12 + 24 design and one AK-MCS step of 8 runs."""
    text = (ROOT / "models" / "oscillator" / "study.toml").read_text()
    system = (ROOT / "models" / "oscillator" / "system.ssd").as_posix()
    text = text.replace('system = "system.ssd"', f'system = "{system}"').replace("stop_time = 100.0", "stop_time = 4.0")
    head, _, _ = text.partition("[analysis]")
    text = head + ('[analysis]\ninitial_size = 12\ndoublings = 1\nbatch_size = 8\nbudget = 8\n'
                   'maps = [["tau_s", "tau_a"]]\n\n[analysis.design]\ncontrolled = ["tau_s", "tau_a"]\n'
                   'lower = [0.0, 0.0]\nupper = [0.02, 0.02]\ncost = [50.0, 50.0]\n')
    path = tmp_path_factory.mktemp("study") / "short.toml"
    path.write_text(text)
    return path


def _cli(*args: str, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "fmicpem.cli", *args], capture_output=True, text=True, cwd=ROOT,
                          **kwargs)


@pytest.fixture(scope="module")
def analysis(study, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("analysis")
    done = _cli("fidelity", str(study), "--out", str(out), "--workers", "2", "--quiet")
    assert done.returncode == 0, done.stderr
    return out


def test_fidelity_writes_summary_figures_and_report(analysis):
    """The analysis stores every run, reports PCE moments and Sobol' indices for both indicators with their
    convergence over the nested sizes, P_f with an interval, admissible intervals, figures and report.html;
    over 4 s the delays dominate phi as in thesis Sec. 3.3.2 (total indices of the delays above the gains)."""
    summary = json.loads((analysis / "summary.json").read_text())
    assert summary["design_sizes"] == [12, 24]
    assert summary["evaluations"]["total"] == 24 + summary["evaluations"]["enrichment"]
    assert summary["evaluations"]["failed"] == 0
    phi = summary["indicators"]["phi"]
    assert [c["N"] for c in phi["convergence"]] == [12, 24]
    assert min(phi["total_order"]["tau_s"], phi["total_order"]["tau_a"]) > \
        max(phi["total_order"]["alpha_s"], phi["total_order"]["alpha_a"])
    rel = summary["reliability"]
    assert rel["ci"][0] <= rel["pf"] <= rel["ci"][1]
    assert rel["stop_steps"] == 2 and "streak" in rel["history"][0]  # the default of [analysis] stop_steps
    assert rel["design_fraction"]["of"] == 24 and rel["design_fraction"]["ci"][0] <= rel["design_fraction"]["fraction"]
    assert {b["theta"] for b in summary["bounds"]} == {"alpha_s", "tau_s", "alpha_a", "tau_a"}
    for name in ("scatter_phi.png", "sobol_phi.png", "distribution_phi.png", "pf_history.png", "enrichment.png",
                 "series.png", "design.png", "report.html", "surrogates.pkl", "emulated.csv"):
        assert (analysis / name).stat().st_size > 500, name
    page = (analysis / "report.html").read_text()  # why the AK-MCS stopped and the estimate without surrogate
    fraction = rel["design_fraction"]
    assert f"AK-MCS: {html.escape(rel['reason'])}. Design runs below phi_adm or unstable, without surrogate: " \
        f"{fraction['count']} of 24" in page
    assert rel["stall_steps"] == 20
    rows = sqlite3.connect(analysis / "runs.sqlite").execute("select count(*) from runs").fetchone()[0]
    assert rows == summary["evaluations"]["total"]
    [(code, count)] = summary["code_versions"].items()  # a fresh analysis: one code version, on every run
    assert count == rows and len(code) == 12


def test_optimal_design_respects_bounds_and_fidelity(analysis):
    """Eq. 3.12 over the two delays (cost 50 per second of tightened delay, gains nominal): the optimum lies
    in the box, is feasible (PC-Kriging mean >= phi_adm), its cost is 50 (0.02 - tau_s) + 50 (0.02 - tau_a)
    and its objective w1 c - w2 phi_PCE with w1 = w2 = 1."""
    design = json.loads((analysis / "summary.json").read_text())["design"]
    assert design["feasible"] and design["phi_pck_mean"] >= 0.70
    for name in ("tau_s", "tau_a"):
        assert 0.0 <= design["theta"][name] <= 0.02
    assert design["theta"]["alpha_s"] == 1.0 and design["theta"]["alpha_a"] == 1.0
    tau_s, tau_a = design["theta"]["tau_s"], design["theta"]["tau_a"]
    assert design["cost"] == pytest.approx(50 * (0.02 - tau_s) + 50 * (0.02 - tau_a), abs=1e-5)
    assert design["objective"] == pytest.approx(design["cost"] - design["phi_pce"], abs=1e-5)


def test_refuses_an_existing_analysis_without_resume(study, analysis):
    """A second run into the same folder without --resume is refused in one line naming --resume, and leaves
    the AK-MCS journal as it was."""
    journal = (analysis / "akmcs.jsonl").read_text()
    again = _cli("fidelity", str(study), "--out", str(analysis), "--quiet")
    assert again.returncode == 2 and "--resume" in again.stderr and len(again.stderr.strip().splitlines()) == 1
    assert (analysis / "akmcs.jsonl").read_text() == journal


def test_resume_replays_the_akmcs_journal_without_refitting(study, analysis, tmp_path, monkeypatch):
    """The analysis's akmcs.jsonl holds one line per AK-MCS step that added runs; a copy resumed in-process
    replays them: the PC-Kriging is fitted once (the final model, not once per step), no run is redone, and
    the summary is the uninterrupted analysis's."""
    from fmicpem.analysis import FidelityAnalysis
    from fmicpem.uq import PCK

    reference = json.loads((analysis / "summary.json").read_text())
    added = [h for h in reference["reliability"]["history"] if h["n_added"]]
    assert len((analysis / "akmcs.jsonl").read_text().splitlines()) == len(added) >= 1
    out = tmp_path / "resumed"
    shutil.copytree(analysis, out)
    finished = sqlite3.connect(out / "runs.sqlite").execute("select key, finished from runs").fetchall()
    fits, original = [], PCK.fit
    monkeypatch.setattr(PCK, "fit", lambda self, *a, **k: fits.append(1) or original(self, *a, **k))
    messages = []
    mine = FidelityAnalysis(study, out, workers=2, resume=True, log=messages.append).run().summary
    assert len(fits) == 1 and not [m for m in messages if m.startswith("warning:")]
    assert sqlite3.connect(out / "runs.sqlite").execute("select key, finished from runs").fetchall() == finished
    for s in (mine, reference):
        s.pop("study"), s["evaluations"].pop("wall_time_s"), s.pop("series")
    assert mine == reference


def test_changing_only_the_reliability_table_reruns_no_design_point(study, analysis, tmp_path):
    """Run keys come from what a run computes (run_identity): a copy of the study with another phi_adm and a
    censor resumes on a copy of the folder without running any design point again (finish times unchanged);
    a changed stop time does change the keys. Runs keyed by the whole study file (an older fmicpem) are
    recognised and reused, with a message."""
    from fmicpem.analysis import FidelityAnalysis
    from fmicpem.analysis.fidelity_analysis import run_identity

    edited = tmp_path / "edited.toml"
    edited.write_text(study.read_text().replace("phi_adm = 0.70", "phi_adm = 0.75\ncensor = 0.2", 1))
    assert edited.read_text() != study.read_text()
    assert run_identity(edited) == run_identity(study) != run_identity(study, stop_time=3.0)
    out = tmp_path / "copy"
    shutil.copytree(analysis, out)
    db = sqlite3.connect(out / "runs.sqlite")
    finished = dict(db.execute("select key, finished from runs").fetchall())
    FidelityAnalysis(edited, out, resume=True, budget=0).run()
    after = dict(db.execute("select key, finished from runs").fetchall())
    assert all(after[k] == v for k, v in finished.items()) and len(after) == len(finished)

    older = (hashlib.sha256(study.read_bytes() + repr(None).encode()).hexdigest()[:16],  # the whole study file
             run_identity(study))  # without the input fingerprint
    for identity in older:
        rows = db.execute('select key, "index", theta from runs').fetchall()
        old = {}  # stored key -> the key the older identity gives (make_tasks' rule, study seed 0)
        for key, index, theta in rows:
            text = json.dumps([identity, 0, index, tuple(float(x) for x in json.loads(theta))])
            old[key] = f"{index:05d}-{hashlib.sha256(text.encode()).hexdigest()[:12]}"
        db.executemany("update runs set key = ? where key = ?", [(v, k) for k, v in old.items()])
        db.commit()
        messages = []
        FidelityAnalysis(study, out, resume=True, budget=0, log=messages.append).run()
        again = dict(db.execute("select key, finished from runs").fetchall())
        assert sorted(again.values()) == sorted(finished.values()) and len(again) == len(finished)
        assert any("older fmicpem" in m for m in messages), messages


def test_a_folder_of_the_study_before_its_system_file_changed_is_refused_and_kept(tmp_path):
    """The run keys hash the files the study reads (input_fingerprint): after the system file's damping c of
    Sigma1 changes in place, a resume into the folder stops with a one-line error naming it, before anything
    there is overwritten (runs, emulated run); a new folder gets other phi values and another emulated-run
    identity; restoring the file resumes the first folder without running anything again."""
    from fmicpem.analysis import FidelityAnalysis
    from fmicpem.execution import StudyFolderError

    ssd = (ROOT / "models" / "oscillator" / "system.ssd").read_text()
    fmu = (ROOT / "fmus" / "build" / "Oscillator.fmu").as_posix()
    ssd = ssd.replace('source="../../fmus/build/Oscillator.fmu"', f'source="{fmu}"')
    assert ssd.count('<ssv:Real value="0.02"/>') == 2
    (tmp_path / "system.ssd").write_text(ssd)
    text = (ROOT / "models" / "oscillator" / "study.toml").read_text().replace("stop_time = 100.0", "stop_time = 4.0")
    head, _, _ = text.partition("[analysis]")
    study = tmp_path / "study.toml"
    study.write_text(head + "[analysis]\ninitial_size = 4\ndoublings = 0\nbudget = 0\n")

    def run(out: Path, **kwargs) -> tuple[dict, dict]:
        summary = FidelityAnalysis(study, out, workers=1, budget=0, **kwargs).run().summary
        db = sqlite3.connect(out / "runs.sqlite")
        return dict(db.execute("select key, finished from runs").fetchall()), summary["indicators"]["phi"]

    first, phi = run(tmp_path / "a")
    emulated = {name: (tmp_path / "a" / name).read_bytes() for name in ("emulated.id", "emulated.pkl")}
    (tmp_path / "system.ssd").write_text(ssd.replace('<ssv:Real value="0.02"/>', '<ssv:Real value="0.05"/>', 1))
    with pytest.raises(StudyFolderError, match=f"{tmp_path / 'a'} holds 4 runs of another study, or of this one "
                                               "before its settings, system file"):
        run(tmp_path / "a", resume=True)
    assert {name: (tmp_path / "a" / name).read_bytes() for name in emulated} == emulated
    other, changed = run(tmp_path / "b")
    assert not set(other) & set(first) and changed["mean"] != phi["mean"]
    assert (tmp_path / "b" / "emulated.id").read_bytes() != emulated["emulated.id"]
    (tmp_path / "system.ssd").write_text(ssd)
    again, restored = run(tmp_path / "a", resume=True)
    assert again == first and restored["mean"] == phi["mean"]


def test_unstable_runs_are_left_out_of_the_pce_and_counted_as_failures_by_the_reliability_step():
    """An unstable run carries the capped indicator PHI_MIN: the reliability step sees it (a failure), the PCE
    step does not (stable_only gives NaN, as for a failed run); the design's unstable fraction comes with a
    Clopper-Pearson interval (2 of 8: 0.032-0.651). The design's own failure fraction (summary.json
    reliability.design_fraction) counts unstable runs and runs below phi_adm, and leaves failed runs out."""
    from fmicpem.analysis.summary import _design_failures, _unstable
    from fmicpem.uq.limit_state import LimitState
    from fmicpem.fidelity.indicators import PHI_MIN

    rows = [{"status": s, "indicators": {"phi": {"value": v}}}
            for s, v in [("ok", 1.2), ("unstable", PHI_MIN), ("failed", None), ("ok", 0.9)]]
    assert np.array_equal(indicator_values(rows, "phi"), [1.2, PHI_MIN, np.nan, 0.9], equal_nan=True)
    assert np.array_equal(indicator_values(rows, "phi", stable_only=True), [1.2, np.nan, np.nan, 0.9],
                          equal_nan=True)
    counted = _unstable(["ok"] * 6 + ["unstable"] * 2)
    assert counted["count"] == 2 and counted["of"] == 8 and counted["fraction"] == 0.25
    assert counted["ci"][0] == pytest.approx(0.0319, abs=1e-4) and counted["ci"][1] == pytest.approx(0.6509, abs=1e-4)
    failures = _design_failures(rows + rows, "phi", LimitState(1.0))  # 0.9 and the unstable run, twice
    assert failures == {"count": 4, "of": 6, "fraction": pytest.approx(2 / 3, abs=1e-6), "ci": failures["ci"]}
    assert failures["ci"][0] < 2 / 3 < failures["ci"][1]


def test_bounds_check_and_assess_use_the_surrogates(study, analysis, tmp_path):
    """bounds-check answers for the nominal theta (no artefacts: admissible) and assess predicts phi for a
    CSV of measured theta; larger delays predict a lower phi."""
    check = _cli("bounds-check", str(study), "--out", str(analysis), "--theta", "1.0,0.0,1.0,0.0")
    assert check.returncode == 0, check.stderr
    answer = json.loads(check.stdout)
    assert answer["admissible"] and 0.5 < answer["probability_admissible"] <= 1.0
    csv = tmp_path / "measured.csv"
    csv.write_text("alpha_s,tau_s,alpha_a,tau_a\n1.0,0.002,1.0,0.002\n1.0,0.018,1.0,0.018\n")
    assessed = _cli("assess", str(study), "--out", str(analysis), "--theta-file", str(csv))
    assert assessed.returncode == 0, assessed.stderr
    phi = json.loads(assessed.stdout)["predictions"][0]["pce_mean"]
    assert phi[0] > phi[1]


def test_surrogates_of_an_older_fmicpem_are_refused_in_one_line(study, analysis, tmp_path):
    """A surrogates.pkl without the current format number (written before the numpy PCE basis kept its
    standard variables) is refused by bounds-check in one line naming the file and --resume, not used."""
    out = tmp_path / "old"
    shutil.copytree(analysis, out)
    surrogates = pickle.loads((out / "surrogates.pkl").read_bytes())
    surrogates.pop("format")
    (out / "surrogates.pkl").write_bytes(pickle.dumps(surrogates))
    old = _cli("bounds-check", str(study), "--out", str(out), "--theta", "1.0,0.0,1.0,0.0")
    assert old.returncode == 2 and len(old.stderr.strip().splitlines()) == 1, old.stderr
    assert "surrogates.pkl" in old.stderr and "--resume" in old.stderr


def test_killed_analysis_resumes_without_recomputing(study, analysis, tmp_path):
    """SIGKILL part-way through the design, then --resume: the runs finished before the kill are not run
    again (their finish times are unchanged) and the summary equals the uninterrupted analysis's."""
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "fmicpem.cli", "fidelity", str(study), "--out", str(out),
                             "--workers", "2", "--quiet"], cwd=ROOT, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    db = out / "runs.sqlite"
    deadline = time.time() + 120
    count = 0
    while time.time() < deadline and count < 6:
        time.sleep(0.2)
        if db.exists():
            try:
                count = sqlite3.connect(db).execute("select count(*) from runs").fetchone()[0]
            except sqlite3.Error:
                pass
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert 6 <= count < 24, count
    before = dict(sqlite3.connect(db).execute("select key, finished from runs").fetchall())
    resumed = _cli("fidelity", str(study), "--out", str(out), "--workers", "2", "--quiet", "--resume")
    assert resumed.returncode == 0, resumed.stderr
    after = dict(sqlite3.connect(db).execute("select key, finished from runs").fetchall())
    assert all(after[k] == v for k, v in before.items())
    mine, reference = (json.loads((d / "summary.json").read_text()) for d in (out, analysis))
    for s in (mine, reference):
        s.pop("study"), s["evaluations"].pop("wall_time_s"), s.pop("series")
    assert mine == reference


def test_failed_runs_do_not_drop_a_nested_design_size():
    """Nested designs 32, 64, 128 with a failure at run 100: the PCE sizes are 32, 64 and 127 (the largest
    design without its failed run), not 32 and 64 as when any failure removed the last doubling."""
    import numpy as np

    from fmicpem.analysis.fidelity_analysis import valid_prefix_sizes

    ok = np.ones(128, bool)
    ok[100] = False
    assert valid_prefix_sizes(ok, (32, 64, 128)) == [32, 64, 127]
    ok[:32] = False  # the first design entirely failed: its size is left out
    assert valid_prefix_sizes(ok, (32, 64, 128)) == [32, 95]


def test_resume_warns_when_stored_runs_were_made_by_other_code(study, analysis, tmp_path):
    """A finished analysis whose first run carries another code fingerprint, resumed: one warning line names
    the count and both fingerprints (shown even with --quiet), nothing is rerun, and summary.json counts the
    runs of each code version."""
    out = tmp_path / "mixed"
    shutil.copytree(analysis, out)
    db = sqlite3.connect(out / "runs.sqlite")
    current, total = db.execute("select code, count(*) from runs").fetchone()
    db.execute('update runs set code = ? where "index" = 0', ["0123456789ab"])
    db.commit()
    db.close()
    resumed = _cli("fidelity", str(study), "--out", str(out), "--workers", "2", "--quiet", "--resume")
    assert resumed.returncode == 0, resumed.stderr
    warnings = [line for line in resumed.stderr.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and f"1 of {total} stored runs" in warnings[0]
    assert "0123456789ab" in warnings[0] and current in warnings[0]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["code_versions"] == {"0123456789ab": 1, current: total - 1}
    assert sqlite3.connect(out / "runs.sqlite").execute("select count(*) from runs").fetchone()[0] == total


def _fmu_zip(path: Path, content: bytes, date: tuple) -> Path:
    with zipfile.ZipFile(path, "w") as z:
        z.writestr(zipfile.ZipInfo("modelDescription.xml", date), b"<fmiModelDescription/>")
        z.writestr(zipfile.ZipInfo("binaries/linux64/m.so", date), content)
    return path


def test_code_fingerprint_follows_fmu_contents_not_zip_timestamps(tmp_path):
    """An FMU rebuilt from the same sources (same members, other zip timestamps) keeps the fingerprint; another
    binary changes it."""
    def fingerprint(name: str, content: bytes, date: tuple) -> str:
        fmu = _fmu_zip(tmp_path / f"{name}.fmu", content, date)
        return code_fingerprint(System("s", [Component("a", str(fmu))]))

    first = fingerprint("one", b"library", (2020, 1, 1, 0, 0, 0))
    assert len(first) == 12 and first == fingerprint("two", b"library", (2024, 5, 6, 7, 8, 10))
    assert first != fingerprint("three", b"other library", (2020, 1, 1, 0, 0, 0))


@pytest.mark.parametrize("study_file, stop_time", [
    ("models/oscillator/study.toml", 5.0), ("models/active_truncation/study_alpha_0.8_force_filter.toml", 20.0)])
def test_every_source_file_a_run_executes_enters_the_code_fingerprint(tmp_path, study_file, stop_time):
    """The fmicpem files whose functions are called (profiled) while a run task co-simulates the emulated system
    and one artefact run at the mean theta are all in the code fingerprint: what NOT_IN_RUNS leaves out (the
    surrogates, diagnosis, CLI, the analysis's own bookkeeping) is code the runs do not execute."""
    path = str(ROOT / study_file)
    theta = tuple(open_study(path, stop_time).distribution().getMean())
    called = set()

    def profile(frame, event, arg):  # noqa: ANN001, ANN202
        if event == "call":
            called.add(frame.f_code.co_filename)

    sys.setprofile(profile)
    try:
        reference = prepare_reference(open_study(path, stop_time), tmp_path, "identity")
        row = run_task(Task("key", 0, theta, 7), path, stop_time, str(reference))
    finally:
        sys.setprofile(None)
    assert row["status"] == "ok"
    files = {Path(f).resolve() for f in called if Path(f).resolve().is_relative_to(PACKAGE)}
    assert PACKAGE / "master" / "algorithm.py" in files  # the profiler saw the master step the FMUs
    assert sorted(f.relative_to(PACKAGE).as_posix() for f in files if not in_runs(f)) == []


def _synthetic_result(study, design):  # noqa: ANN001, ANN202
    """An AnalysisResult of 16 made-up runs (phi smooth in theta) without AK-MCS, with ``design`` or None."""
    distribution = study.distribution()
    X = nested_lhs(distribution, 16, seed=0).x
    phi = 1.5 - 20 * X[:, 1] - 20 * X[:, 3] + (X[:, 0] - 1) ** 2
    rows = [{"status": "ok", "wall_time": 0.1, "code": "0123456789ab",
             "indicators": {"phi": {"value": v}, "power_mismatch": {"value": 2 * v}}} for v in phi]
    fitter = SparsePCE(distribution, degrees=range(1, 3))
    result = AnalysisResult({}, X=X, rows=rows, design=design)
    for name in study.indicators:
        result.convergence[name] = pce_convergence(fitter, X, indicator_values(rows, name), [16])
        result.pce[name] = result.convergence[name].results[-1]
    result.summary = summarise(study, result, [16], {}, 0)
    return result


def test_report_shows_the_optimal_design_only_when_one_was_requested(study, tmp_path):
    """With a design, design.png is written and report.html shows it with the controlled theta's ranges and
    optimum, the cost, phi_PCE and the PC-Kriging value against phi_adm; without one, neither."""
    build_all()
    loaded = load_study(study)
    design = OptimalDesign(np.array([1.0, 0.004, 1.0, 0.006]), -0.5, 1.5, 2.0, 0.93, 0.01, 0.22, True, 10, 10, 0,
                           "Optimization terminated successfully")
    for folder, wanted in (("with", design), ("without", None)):
        out = tmp_path / folder
        out.mkdir()
        study_ = loaded if wanted else dataclasses.replace(
            loaded, analysis=dataclasses.replace(loaded.analysis, design=None))
        page = write_report(study_, _synthetic_result(study_, wanted), out).read_text()
        assert (out / "design.png").exists() == (wanted is not None)
        assert ('src="design.png"' in page) == (wanted is not None) and (out / "scatter_phi.png").exists()
    page = (tmp_path / "with" / "report.html").read_text()
    assert (tmp_path / "with" / "design.png").stat().st_size > 5000
    for text in ("<td>tau_s</td><td>0</td><td>0.02</td><td>0</td><td>0.004</td>", "cost c = 1.5", "phi_PCE = 2",
                 "PCK mu - 0 sigma = 0.93 &gt;= phi_adm = 0.7 (feasible)"):
        assert text in page, text
