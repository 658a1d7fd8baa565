"""Figures (PNG) and one HTML report of a fidelity analysis, after the thesis's Figs. 3.8-3.12, 4.10, 5.2-5.8,
and the optimal control-system design (Eq. 3.12) when the study asks for one."""

from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np

from fmicpem.study import Study
from fmicpem.analysis.values import indicator_values


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:  # noqa: ANN001
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _plt().close(fig)
    return path


def scatter(study: Study, X: np.ndarray, y: np.ndarray, name: str, path: Path) -> Path:
    """phi against each theta_i (Fig. 5.2)."""
    plt = _plt()
    d = X.shape[1]
    cols = min(d, 4)
    fig, axes = plt.subplots((d + cols - 1) // cols, cols, figsize=(3.2 * cols, 2.6 * ((d + cols - 1) // cols)),
                             squeeze=False)
    for i, ax in enumerate(axes.flat):
        if i >= d:
            ax.axis("off")
            continue
        ax.plot(X[:, i], y, ".", ms=4)
        ax.axhline(study.phi_adm, color="r", lw=0.8)
        ax.set_xlabel(study.names[i])
        ax.set_ylabel(name)
    return _save(fig, path)


def distribution(y: np.ndarray, name: str, path: Path) -> Path:
    """Empirical CDF and normal QQ plot of the indicator (Fig. 5.3)."""
    from scipy import stats

    plt = _plt()
    y = np.sort(y[np.isfinite(y)])
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.5))
    a.step(y, np.arange(1, len(y) + 1) / len(y), where="post")
    a.set_xlabel(name)
    a.set_ylabel("CDF")
    stats.probplot(y, dist="norm", plot=b)
    b.set_title("normal QQ plot")
    return _save(fig, path)


def sobol(names: list[str], convergence, name: str, path: Path) -> Path:  # noqa: ANN001
    """First-order and total Sobol' indices for each design size (Fig. 5.5)."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5), sharey=True)
    width = 0.8 / len(convergence.sizes)
    x = np.arange(len(names))
    for k, (n, r) in enumerate(zip(convergence.sizes, convergence.results)):
        axes[0].bar(x + k * width, r.first_order, width, label=f"N = {n}")
        axes[1].bar(x + k * width, r.total_order, width, label=f"N = {n}")
    for ax, title in zip(axes, ("first-order", "total")):
        ax.set_xticks(x + 0.4 - width / 2, names, rotation=45)
        ax.set_title(f"{title} Sobol' indices of {name}")
    axes[1].legend()
    return _save(fig, path)


def pf_history(akmcs, path: Path) -> Path:  # noqa: ANN001
    """P_f, its bounds and interval per enrichment step (Figs. 3.12, 5.8)."""
    plt = _plt()
    t = akmcs.table()
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.fill_between(t["n_evaluations"], t["ci_low"], t["ci_high"], alpha=0.25, label="confidence interval")
    ax.plot(t["n_evaluations"], t["pf"], "o-", label="P_f")
    ax.plot(t["n_evaluations"], t["pf_lower"], "--", lw=0.8, label="bounds")
    ax.plot(t["n_evaluations"], t["pf_upper"], "--", lw=0.8)
    ax.set_yscale("log")
    ax.set_xlabel("co-simulations")
    ax.set_ylabel("P_f")
    ax.legend()
    return _save(fig, path)


def enrichment(study: Study, X: np.ndarray, n_design: int, pairs, path: Path, bounds=None) -> Path:  # noqa: ANN001
    """Design and enrichment samples in the chosen planes over the admissible map (Fig. 3.11)."""
    plt = _plt()
    if not pairs:
        pairs = [(study.names[0], study.names[1])] if len(study.names) > 1 else []
    fig, axes = plt.subplots(1, max(len(pairs), 1), figsize=(4.5 * max(len(pairs), 1), 4), squeeze=False)
    for ax, (a, b) in zip(axes.flat, pairs):
        i, j = study.names.index(a), study.names.index(b)
        if bounds is not None:
            m = bounds.map(i, j, 61)
            ax.contourf(m.xi, m.xj, m.probability, levels=np.linspace(0, 1, 11), cmap="RdYlGn", alpha=0.6)
        ax.plot(X[:n_design, i], X[:n_design, j], "k.", ms=3, label="design")
        ax.plot(X[n_design:, i], X[n_design:, j], "rd", ms=4, label="enrichment")
        ax.set_xlabel(a)
        ax.set_ylabel(b)
        ax.legend(fontsize=8)
    return _save(fig, path)


def series(study: Study, out: Path, files: dict, path: Path) -> Path | None:
    """QoI time series of the best, median and worst runs against the emulated system (Figs. 4.10, 5.4)."""
    import pandas as pd

    if not files:
        return None
    plt = _plt()
    emulated = pd.read_csv(out / "emulated.csv")
    signals = [q.signal for q in getattr(study.indicators[study.reliability_indicator], "qois", [])]
    signals = signals or [c for c in emulated.columns if c not in ("time", "iterations", "residual")][:1]
    fig, axes = plt.subplots(len(signals), 1, figsize=(10, 2.8 * len(signals)), squeeze=False)
    for ax, signal in zip(axes[:, 0], signals):
        ax.plot(emulated["time"], emulated[signal], "k", lw=1.2, label="emulated")
        for label, file in files.items():
            frame = pd.read_csv(file) if str(file).endswith(".csv") else pd.read_parquet(file)
            ax.plot(frame["time"], frame[signal], lw=0.8, label=label)
        ax.set_ylabel(signal)
        ax.legend(fontsize=8, loc="upper right")
    axes[-1, 0].set_xlabel("time [s]")
    return _save(fig, path)


def _design_rows(study: Study, design: dict) -> list[tuple[str, float, float, float, float]]:
    """(name, lower, upper, nominal, optimum) of each controlled theta (its unit)."""
    d = study.analysis.design
    return [(n, lo, hi, float(study.nominal[study.names.index(n)]), design["theta"][n])
            for n, lo, hi in zip(d.controlled, d.lower, d.upper)]


def _design_terms(study: Study, design: dict) -> tuple[str, str]:
    """The objective's terms, and the PC-Kriging constraint against phi_adm, as text."""
    k = study.analysis.design.k_sigma
    value = design["phi_pck_mean"] - k * design["phi_pck_std"]
    side = ">=" if value >= study.phi_adm else "<"
    return (f"cost c = {design['cost']:.4g}, phi_PCE = {design['phi_pce']:.4g}, objective = {design['objective']:.4g}",
            f"PCK mu - {k:g} sigma = {value:.4g} {side} phi_adm = {study.phi_adm:g} "
            f"({'feasible' if design['feasible'] else 'infeasible'})")


def design_optimum(study: Study, design: dict, path: Path) -> Path:
    """The optimal design (Eq. 3.12, ``design`` as in summary.json): each controlled theta's optimum in its
    allowed range (nominal marked), the objective terms and the constraint in the title."""
    plt = _plt()
    rows = _design_rows(study, design)
    fig, axes = plt.subplots(len(rows), 1, figsize=(8, 0.9 + 1.1 * len(rows)), squeeze=False)
    for ax, (name, lo, hi, nominal, best) in zip(axes[:, 0], rows):
        ax.barh(0, hi - lo, left=lo, height=0.4, color="0.85", label="allowed range")
        ax.plot([nominal], [0], "k|", ms=18, mew=2, label="nominal")
        ax.plot([best], [0], "rD", ms=8, label="optimum")
        ax.annotate(f"{best:.4g}", (best, 0), xytext=(0, 9), textcoords="offset points", ha="center")
        ax.set_xlim(lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo))
        ax.set_ylim(-0.6, 0.6)
        ax.set_yticks([0], [name])
    axes[0, 0].legend(fontsize=8, loc="lower right", bbox_to_anchor=(1, 1), ncol=3, frameon=False)
    fig.suptitle("\n".join(_design_terms(study, design)), fontsize=9)
    return _save(fig, path)


def _figure(path: Path) -> str:
    return f'<figure><img src="{path.name}" style="max-width:100%"><figcaption>{path.stem}</figcaption></figure>'


def _design_section(study: Study, design: dict | None, out: Path) -> str:
    """HTML of the optimal design: its figure (written to ``out``) and numbers; empty without a design."""
    if design is None:
        return ""
    cells = "".join(f"<tr><td>{html.escape(name)}</td>{''.join(f'<td>{v:.6g}</td>' for v in values)}</tr>"
                    for name, *values in _design_rows(study, design))
    figure = _figure(design_optimum(study, design, out / "design.png"))
    terms = html.escape("; ".join(_design_terms(study, design)))
    return (f"<h2>Optimal control-system design (Eq. 3.12)</h2>{figure}<table border=1 cellpadding=4><tr>"
            "<th>theta</th><th>lower</th><th>upper</th><th>nominal</th><th>optimum</th></tr>"
            f"{cells}</table><p>{terms}; {html.escape(design['message'])}</p>")


def write_report(study: Study, result, out: Path) -> Path:  # noqa: ANN001
    """All figures and ``report.html`` in ``out``."""
    figures = []
    n_design = result.summary["design_sizes"][-1]
    for name in study.indicators:
        y = indicator_values(result.rows[:n_design], name)
        figures += [scatter(study, result.X[:n_design], y, name, out / f"scatter_{name}.png"),
                    distribution(y, name, out / f"distribution_{name}.png"),
                    sobol(study.names, result.convergence[name], name, out / f"sobol_{name}.png")]
    if result.akmcs is not None:
        figures += [pf_history(result.akmcs, out / "pf_history.png"),
                    enrichment(study, result.X, n_design, study.analysis.maps, out / "enrichment.png", result.bounds)]
    ts = series(study, out, result.summary["series"], out / "series.png")
    figures += [ts] if ts else []
    body = "".join(map(_figure, figures)) + _design_section(study, result.summary.get("design"), out)
    text = html.escape(json.dumps(result.summary, indent=2))
    page = (f"<!doctype html><html><head><meta charset='utf-8'><title>fmicpem fidelity: {html.escape(str(study.path))}"
            f"</title></head><body style='font-family:sans-serif;max-width:1100px;margin:auto'>"
            f"<h1>Fidelity analysis</h1><p>{html.escape(str(study.path))}</p>{_headline(result.summary)}{body}"
            f"<h2>summary.json</h2><pre>{text}</pre></body></html>")
    path = out / "report.html"
    path.write_text(page)
    return path


def _headline(summary: dict) -> str:
    rows = []
    for name, entry in summary["indicators"].items():
        top = sorted(entry["total_order"].items(), key=lambda kv: -(kv[1] or 0))[:3]
        rows.append(f"<tr><td>{html.escape(name)}</td><td>{entry['mean']}</td><td>{entry['std']}</td>"
                    f"<td>{entry['loo_error']}</td>"
                    f"<td>{html.escape(', '.join(f'{k} {v:.3f}' for k, v in top))}</td></tr>")
    table = ("<table border=1 cellpadding=4><tr><th>indicator</th><th>E</th><th>std</th><th>LOO error</th>"
             f"<th>largest total Sobol' indices</th></tr>{''.join(rows)}</table>")
    rel = summary.get("reliability")
    if not rel:
        return table
    design = rel["design_fraction"]
    return (f"{table}<p><b>RQ2:</b> {html.escape(rel['verdict']['message'])}</p>"
            f"<p>AK-MCS: {html.escape(rel['reason'])}. Design runs below phi_adm or unstable, without surrogate: "
            f"{design['count']} of {design['of']} ({design['fraction']:.3g}, 95 % CI {design['ci'][0]:.3g}-"
            f"{design['ci'][1]:.3g}).</p>")
