"""Steps 1-3 of the thesis's method on a study, run in parallel and stored as they finish.

1. Nested Latin hypercube of Theta (sizes N0 2^k) co-simulated on the chosen executor (each run stored at once
   with the code fingerprint of :mod:`fmicpem.analysis.fingerprint`; ``resume`` skips the finished ones and
   warns when some were made by other code).
2. Sparse PCE of every indicator on the whole design and on its nested prefixes (moments, Sobol' indices,
   LOO error, convergence with N).
3. AK-MCS with PC-Kriging on the reliability indicator: P_f = P[phi < phi_adm] with its interval and history,
   the RQ2 verdict against eps_adm; the RQ3 admissible intervals and maps from the final PC-Kriging.
The time series of the best, median and worst runs are kept. Everything lands in ``out``: ``runs.sqlite``,
``akmcs.jsonl`` (the AK-MCS steps done: ``resume`` replays them without refitting, a fresh analysis starts it
empty), ``summary.json``, ``surrogates.pkl`` (for ``fmicpem assess`` / ``bounds-check``), figures and
``report.html``.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import pickle
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fmicpem.analysis.fingerprint import code_fingerprint, input_fingerprint
from fmicpem.analysis.runs import open_study, prepare_reference, run_task
from fmicpem.analysis.report import write_report
from fmicpem.analysis.summary import summarise
from fmicpem.analysis.values import indicator_values
from fmicpem.execution import Store, StudyFolderError, make_tasks, record_series, run_batch
from fmicpem.execution.tasks import task_key
from fmicpem.execution.backends import Backend, open_backend
from fmicpem.fidelity.indicators import PHI_MIN
from fmicpem.study import Study
from fmicpem.study.fields import read_toml
from fmicpem.uq import (AKMCS, PCK, AKMCSJournal, FidelityBounds, LimitState, SparsePCE, nested_lhs, optimal_design,
                        pce_convergence, quantile_ranges)

SURROGATES = "surrogates.pkl"
SURROGATES_FORMAT = 2  # raised whenever the pickled surrogate classes change (2: the numpy PCE basis's
# standard variables, OpenTURNS 1.28; the PC-Kriging predictor)
JOURNAL = "akmcs.jsonl"
Log = Callable[[str], None]


@dataclass
class AnalysisResult:
    """What :meth:`FidelityAnalysis.run` found; ``summary`` is what ``summary.json`` holds."""

    summary: dict
    pce: dict = field(default_factory=dict)  # indicator -> PCEResult (OpenTURNS result in .result)
    convergence: dict = field(default_factory=dict)  # indicator -> PCEConvergence
    akmcs: object | None = None  # AKMCSResult
    bounds: object | None = None  # FidelityBounds
    design: object | None = None  # OptimalDesign (thesis Eq. 3.12), if the study asks for it
    X: np.ndarray | None = None  # every co-simulated theta (design, then enrichment)
    rows: list = field(default_factory=list)  # stored runs, in X order
    out: Path | None = None


@dataclass
class FidelityAnalysis:
    """The analysis of the study file ``study_path`` into the folder ``out``.

    executor: "local", "dask-local" or a Dask scheduler address, opened once for the whole analysis; workers:
    processes (local/dask-local). With more than one worker, Step 3's PC-Kriging fits (one task per start)
    and Monte Carlo scans (one task per prediction block) run on them between batches too, with bitwise the
    same numbers as in this process;
    resume: continue a killed analysis in ``out``; budget: overrides the study's AK-MCS budget;
    stop_time: overrides the duration T [s] (quick looks); log: receives messages; progress: receives a
    :class:`fmicpem.execution.Progress` after every stored run.
    """

    study_path: Path
    out: Path
    executor: str = "local"
    workers: int = 2
    resume: bool = False
    budget: int | None = None
    stop_time: float | None = None
    log: Log | None = None
    progress: Callable | None = None
    _X: np.ndarray = field(init=False, repr=False)
    _backend: Backend = field(init=False, repr=False)
    _id: str = field(default="", init=False, repr=False)

    def _say(self, text: str) -> None:
        if self.log is not None:
            self.log(text)

    def _identity(self, study: Study, store: Store, current: str) -> str:
        """What the run keys are made from: ``current`` (:func:`run_identity`), or for a folder of an older
        fmicpem (on resume) what that one made them from, recognised on a stored run; StudyFolderError when the
        stored runs are of another study, or of this one before its input files changed."""
        stored = store.records()
        if not stored:
            return current
        row = stored[0]
        whole = Path(self.study_path).read_bytes() + repr(self.stop_time).encode()
        unnoticed = "a change to the study's system, parameter or excitation files goes unnoticed in this folder"
        candidates = {current: "",  # identity -> what a resume with it says
                      run_identity(self.study_path, self.stop_time): "keyed without the contents of the files the "
                      f"study reads (an older fmicpem): reused; {unnoticed}",
                      hashlib.sha256(whole).hexdigest()[:16]: "keyed by the whole study file (an older fmicpem): "
                      f"reused; after a change to any part of the study file they are refused, and {unnoticed}"}
        for identity, note in candidates.items():
            if task_key(identity, study.settings.seed, row["index"], row["theta"]) == row["key"]:
                if note:
                    self._say(f"the stored runs are {note}")
                return identity
        raise StudyFolderError(f"{store.folder} holds {len(stored)} runs of another study, or of this one before "
                               "its settings, system file, parameter files or excitation data changed: choose another "
                               "folder")

    def _evaluate(self, study: Study, store: Store, task_fn, X_new: np.ndarray) -> list[dict]:  # noqa: ANN001
        """Co-simulate the new points (appended to every point so far, so keys and seeds follow the order)."""
        first = len(self._X)
        self._X = np.vstack([self._X, X_new]) if first else np.asarray(X_new, float)
        tasks = make_tasks(self._X, self._id, study.settings.seed)  # finished ones: skipped
        started = time.perf_counter()
        rows = run_batch(task_fn, tasks, store, executor=self._backend, workers=self.workers,
                         timeout=study.analysis.timeout, resume=True, progress=self.progress)[first:]
        self._say(f"{len(rows)} runs in {time.perf_counter() - started:.1f} s")
        return rows

    def run(self) -> AnalysisResult:
        study = open_study(self.study_path, self.stop_time)
        self.out.mkdir(parents=True, exist_ok=True)
        store = Store(self.out, code=code_fingerprint(study.system))
        if store.done() and not self.resume:
            raise ValueError(f"{self.out} already holds runs: pass --resume to continue that analysis, or "
                             "choose another folder")
        current = run_identity(self.study_path, self.stop_time, input_fingerprint(study))
        self._id = self._identity(study, store, current)
        self._check_code(store)
        journal = AKMCSJournal(self.out / JOURNAL, fresh=not self.resume, log=self.log)
        self._say("emulated system ...")
        reference = prepare_reference(study, self.out, current)
        task_fn = functools.partial(run_task, study_path=str(Path(self.study_path).resolve()),
                                    stop_time=self.stop_time, reference=str(reference))
        with open_backend(self.executor, self.workers) as self._backend:  # one pool for every batch and fit
            return self._analyse(study, store, journal, task_fn)

    def _analyse(self, study: Study, store: Store, journal: AKMCSJournal, task_fn) -> AnalysisResult:  # noqa: ANN001
        """Steps 1-3, the kept series, the surrogates, summary and report, on the open ``_backend``."""
        settings = study.analysis
        distribution = study.distribution()
        design = nested_lhs(distribution, settings.initial_size, settings.doublings, seed=study.settings.seed)
        self._X = np.empty((0, len(study.theta)))
        self._say(f"Step 1: {len(design.x)} co-simulations (nested LHS {', '.join(map(str, design.sizes))})")
        rows = self._evaluate(study, store, task_fn, design.x)
        result = AnalysisResult({}, X=design.x, rows=rows, out=self.out)
        Y = {name: indicator_values(rows, name, stable_only=True) for name in study.indicators}
        self._say("Step 2: sparse PCE (on the runs that stayed stable)")
        fitter = SparsePCE(distribution, degrees=range(1, settings.max_degree + 1), q=settings.q)
        for name, y in Y.items():
            ok = np.isfinite(y)
            result.convergence[name] = pce_convergence(fitter, design.x[ok], y[ok],
                                                       valid_prefix_sizes(ok, design.sizes))
            result.pce[name] = result.convergence[name].results[-1]
        limit = LimitState(study.phi_adm, "below")
        budget = settings.budget if self.budget is None else self.budget
        if budget > 0:
            self._say(f"Step 3: AK-MCS on {study.reliability_indicator} (budget {budget})")
            evaluate = functools.partial(self._enrich, study, store, task_fn, result)
            ak = AKMCS(distribution, limit, batch_size=settings.batch_size or self.workers,
                       tolerance=settings.tolerance, stop_steps=settings.stop_steps, budget=budget,
                       trend_growth=settings.trend_growth, stall_steps=settings.stall_steps,
                       cov_target=settings.cov_target, n_mc_max=settings.max_population,
                       pck=PCK(distribution, pce=fitter), seed=study.settings.seed, censor=study.censor)
            y = indicator_values(rows, study.reliability_indicator)  # unstable runs: capped, failures
            ok = np.isfinite(y)
            helpers = self._backend.executor() if self._backend.slots > 1 else None
            result.akmcs = ak.run(design.x[ok], y[ok], evaluate, journal, executor=helpers, log=self._say)
            result.bounds = FidelityBounds(result.akmcs.pck, limit, study.nominal, quantile_ranges(distribution))
            if settings.design is not None:
                self._say("optimal control-system design (Eq. 3.12)")
                d = settings.design
                result.design = optimal_design(
                    result.pce[study.reliability_indicator], result.akmcs.pck, limit, study.nominal,
                    {study.names.index(n): (lo, hi) for n, lo, hi in zip(d.controlled, d.lower, d.upper)},
                    d.cost_function(study.names, study.nominal), d.w1, d.w2, d.k_sigma, seed=study.settings.seed)
        result.X = self._X
        self._say("time series of the best, median and worst runs")
        try:
            tasks = make_tasks(self._X, self._id, study.settings.seed)
            series = record_series(task_fn, tasks, store, f"{study.reliability_indicator}.value",
                                   executor=self._backend, workers=self.workers)
        except RuntimeError as error:  # a rerun that does not reproduce its stored run: say so, keep the rest
            self._say(f"warning: time series not kept: {error}")
            series = {}
        with open(self.out / SURROGATES, "wb") as f:
            pickle.dump({"format": SURROGATES_FORMAT, "names": study.names, "pce": result.pce,
                         "pck": result.akmcs.pck if result.akmcs else None, "phi_adm": study.phi_adm}, f)
        result.summary = summarise(study, result, design.sizes, series, budget)
        (self.out / "summary.json").write_text(json.dumps(result.summary, indent=2))
        write_report(study, result, self.out)
        store.close()
        return result

    def _check_code(self, store: Store) -> None:
        """Warn (one line) when stored runs were made by other code than the current ``store.code``."""
        versions = store.code_versions()
        other = {code: n for code, n in versions.items() if code != store.code}
        if other:
            self._say(f"warning: {sum(other.values())} of {sum(versions.values())} stored runs were made with other "
                      f"code ({', '.join(other)}) than the current {store.code}: the results mix code versions "
                      "(summary.json: code_versions)")

    def _enrich(self, study: Study, store: Store,
                task_fn, result: AnalysisResult, X_new: np.ndarray) -> np.ndarray:  # noqa: ANN001
        rows = self._evaluate(study, store, task_fn, X_new)
        result.rows.extend(rows)
        y = indicator_values(rows, study.reliability_indicator)
        return np.where(np.isfinite(y), y, PHI_MIN)  # a failed run counts as unstable (conservative)


def run_identity(study_path: str | os.PathLike, stop_time: float | None = None, inputs: str = "") -> str:
    """Hash of what a co-simulation run of the study computes: its file without the tables that only the
    analysis or the diagnosis read ([reliability], [diagnosis], and [analysis] but its ``timeout``), as
    canonical JSON, ``stop_time`` and the study's :func:`input_fingerprint` (``inputs``; empty for the keys of
    fmicpem before it). Run keys are made from it, so that changing phi_adm, the AK-MCS budget or a censor does
    not run the design again, and the runs of a study whose system or excitation files changed since are not
    taken for its runs (a resume into their folder is refused, :meth:`FidelityAnalysis._identity`)."""
    raw = read_toml(Path(study_path), "study file")
    raw.pop("reliability", None), raw.pop("diagnosis", None)
    analysis = raw.pop("analysis", {})
    if "timeout" in analysis:
        raw["analysis"] = {"timeout": analysis["timeout"]}
    text = json.dumps(raw, sort_keys=True, default=str) + repr(stop_time) + inputs
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def valid_prefix_sizes(ok: np.ndarray, sizes: Sequence[int]) -> list[int]:
    """Sample counts of the nested designs once failed runs are dropped: nested design n is the first n
    runs, so it keeps ok[:n].sum() of them, which are the first ok[:n].sum() rows of X[ok] (a run that failed in
    the last doubling no longer drops that whole design size). Empty prefixes are left out."""
    return sorted({int(np.count_nonzero(ok[:n])) for n in sizes} - {0})


def load_surrogates(out: Path) -> dict:
    """The surrogates a finished analysis left in ``out`` (names, PCE per indicator, PCK, phi_adm); ValueError
    naming the file for one written by an older fmicpem, whose pickled classes this one cannot use."""
    path = Path(out) / SURROGATES
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no surrogates: run `fmicpem fidelity STUDY --out {out}` first")
    with open(path, "rb") as f:
        surrogates = pickle.load(f)
    if surrogates.get("format") != SURROGATES_FORMAT:
        raise ValueError(f"{path}: made by an older fmicpem (surrogate format {surrogates.get('format', 1)}, this "
                         f"one reads {SURROGATES_FORMAT}): run `fmicpem fidelity STUDY --out {out} --resume` to "
                         "refit them from the stored runs")
    return surrogates
