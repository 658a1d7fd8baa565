"""The ``[analysis]`` table of a study file: sizes and stopping rules of the fidelity analysis (Steps 1-3).

    [analysis]
    initial_size = 25          # N0 of the nested Latin hypercube (Step 1)
    doublings = 2              # sizes N0, 2 N0, 4 N0 (the PCE uses the largest; convergence over all)
    q = 0.75                   # hyperbolic truncation of the sparse PCE (Step 2)
    max_degree = 10            # largest total degree tried by the corrected-LOO degree scan
    batch_size = 16            # K new runs per AK-MCS step (default: the number of workers)
    budget = 320               # most AK-MCS runs beyond the design (Step 3); 0 skips Step 3
    tolerance = 0.05           # stop when the P_f bounds differ by less than this fraction of P_f ...
    stop_steps = 2             # ... on this many consecutive AK-MCS steps (1: the thesis's rule, first step)
    stall_steps = 20           # stop when the P_f bounds narrowed by less than 10 % over this many steps (0: never)
    trend_growth = 0.25        # AK-MCS reselects its PC-Kriging trend (sparse PCE) when the runs grew by this
                               #   fraction since its last selection (0: at every step)
    cov_target = 0.05          # coefficient of variation wanted for P_f on the surrogate's population
    max_population = 10000000  # largest Monte Carlo population on the surrogate
    maps = [["tau_s", "tau_a"]] # pairs of theta names for 2-D admissible maps (RQ3)
    timeout = 600.0            # seconds one co-simulation may take before it counts as failed

    [analysis.design]          # optional: optimal control-system design (thesis Eq. 3.12) after Step 3
    controlled = ["tau_s", "tau_a"]   # theta components the designer sets (the others stay nominal)
    lower = [0.0, 0.0]         # their admissible range
    upper = [0.02, 0.02]
    cost = [50.0, 50.0]        # cost per unit of tightened tolerance: c = sum cost_i (T_i - |theta_i - nominal_i|),
                               #   T_i the loosest tolerance max(|lower_i - nominal_i|, |upper_i - nominal_i|)
    w1 = 1.0                   # weights of min w1 c(theta) - w2 phi_PCE(theta) s.t. phi_PCK(theta) >= phi_adm
    w2 = 1.0
    k_sigma = 0.0              # optional safety margin in PC-Kriging standard deviations

Every key is optional; the values above (but ``maps`` and ``timeout``, which default to none) are the defaults
except ``initial_size`` (32) and ``doublings`` (4), the thesis's 12-D design of Sec. 5.1.1.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from fmicpem.study.fields import Table


@dataclass(frozen=True)
class DesignSettings:
    """The ``[analysis.design]`` table (see the module docstring)."""

    controlled: tuple[str, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    cost: tuple[float, ...]
    w1: float = 1.0
    w2: float = 1.0
    k_sigma: float = 0.0

    def cost_function(self, names: list[str], nominal: Sequence[float]) -> Callable[[Sequence[float]], float]:
        """c(theta) for theta in study order (linear in the tightening of each controlled tolerance)."""
        index = [names.index(n) for n in self.controlled]
        loosest = [max(abs(lo - nominal[i]), abs(hi - nominal[i])) for i, lo, hi in zip(index, self.lower, self.upper)]

        def cost(theta: Sequence[float]) -> float:
            return float(sum(c * (t - abs(theta[i] - nominal[i])) for i, c, t in zip(index, self.cost, loosest)))
        return cost


@dataclass(frozen=True)
class AnalysisSettings:
    """See the module docstring for the meaning and units of each field."""

    initial_size: int = 32
    doublings: int = 4
    q: float = 0.75
    max_degree: int = 10
    batch_size: int | None = None
    budget: int = 320
    tolerance: float = 0.05
    stop_steps: int = 2
    stall_steps: int = 20
    trend_growth: float = 0.25
    cov_target: float = 0.05
    max_population: int = 10_000_000
    maps: tuple[tuple[str, str], ...] = field(default_factory=tuple)
    timeout: float | None = None
    design: DesignSettings | None = None

    @property
    def sizes(self) -> list[int]:
        """The nested design sizes N0 2^k."""
        return [self.initial_size * 2 ** k for k in range(self.doublings + 1)]


def read_analysis(table: Table, names: list[str]) -> AnalysisSettings:
    """Parse the ``[analysis]`` table; errors name the file and field."""
    d = AnalysisSettings()
    maps = table.get("maps", list, [])
    for i, pair in enumerate(maps):
        if not (isinstance(pair, list) and len(pair) == 2 and all(p in names for p in pair)) or pair[0] == pair[1]:
            table.fail("maps", f"entry {i} must be two different theta names among {names}, got {pair!r}")
    settings = AnalysisSettings(
        initial_size=table.get("initial_size", int, d.initial_size), doublings=table.get("doublings", int, d.doublings),
        q=table.get("q", float, d.q), max_degree=table.get("max_degree", int, d.max_degree),
        batch_size=table.get("batch_size", int, d.batch_size), budget=table.get("budget", int, d.budget),
        tolerance=table.get("tolerance", float, d.tolerance), stop_steps=table.get("stop_steps", int, d.stop_steps),
        stall_steps=table.get("stall_steps", int, d.stall_steps),
        trend_growth=table.get("trend_growth", float, d.trend_growth),
        cov_target=table.get("cov_target", float, d.cov_target),
        max_population=table.get("max_population", int, d.max_population),
        maps=tuple(tuple(p) for p in maps), timeout=table.get("timeout", float, d.timeout),
        design=_design(table.table("design"), names) if table.has("design") else None)
    checks = [("initial_size", settings.initial_size >= 4, ">= 4"), ("doublings", settings.doublings >= 0, ">= 0"),
              ("q", 0 < settings.q <= 1, "in (0, 1]"), ("max_degree", settings.max_degree >= 1, ">= 1"),
              ("batch_size", settings.batch_size is None or settings.batch_size >= 1, ">= 1"),
              ("budget", settings.budget >= 0, ">= 0"), ("tolerance", 0 < settings.tolerance < 1, "in (0, 1)"),
              ("stop_steps", settings.stop_steps >= 1, ">= 1"), ("stall_steps", settings.stall_steps >= 0, ">= 0"),
              ("trend_growth", settings.trend_growth >= 0, ">= 0"),
              ("cov_target", 0 < settings.cov_target < 1, "in (0, 1)"),
              ("timeout", settings.timeout is None or settings.timeout > 0, "> 0")]
    for key, ok, rule in checks:
        if not ok:
            table.fail(key, f"must be {rule}, got {getattr(settings, key)}")
    table.finish()
    return settings


def _design(table: Table, names: list[str]) -> DesignSettings:
    controlled = table.get("controlled", list)
    if not controlled or any(n not in names for n in controlled) or len(set(controlled)) != len(controlled):
        table.fail("controlled", f"must list distinct theta names among {names}, got {controlled!r}")
    columns = {key: table.get(key, list) for key in ("lower", "upper", "cost")}
    for key, values in columns.items():
        if len(values) != len(controlled) or not all(isinstance(v, (int, float)) for v in values):
            table.fail(key, f"needs {len(controlled)} numbers (one per controlled theta), got {values!r}")
    if any(lo >= hi for lo, hi in zip(columns["lower"], columns["upper"])):
        table.fail("upper", "each upper bound must exceed its lower bound")
    design = DesignSettings(tuple(controlled),
                            *(tuple(float(v) for v in columns[k]) for k in ("lower", "upper", "cost")),
                            w1=table.get("w1", float, 1.0), w2=table.get("w2", float, 1.0),
                            k_sigma=table.get("k_sigma", float, 0.0))
    table.finish()
    return design
