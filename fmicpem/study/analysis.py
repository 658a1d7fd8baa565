"""The ``[analysis]`` table of a study file: sizes and stopping rules of the fidelity analysis (Steps 1-3).

    [analysis]
    initial_size = 25          # N0 of the nested Latin hypercube (Step 1)
    doublings = 2              # sizes N0, 2 N0, 4 N0 (the PCE uses the largest; convergence over all)
    q = 0.75                   # hyperbolic truncation of the sparse PCE (Step 2)
    max_degree = 10            # largest total degree tried by the corrected-LOO degree scan
    batch_size = 16            # K new runs per AK-MCS step (default: the number of workers)
    budget = 320               # most AK-MCS runs beyond the design (Step 3); 0 skips Step 3
    tolerance = 0.05           # stop when the P_f bounds differ by less than this fraction of P_f
    cov_target = 0.05          # coefficient of variation wanted for P_f on the surrogate's population
    max_population = 10000000  # largest Monte Carlo population on the surrogate
    maps = [["tau_s", "tau_a"]] # pairs of theta names for 2-D admissible maps (RQ3)
    timeout = 600.0            # seconds one co-simulation may take before it counts as failed

Every key is optional; the values above (but ``maps`` and ``timeout``, which default to none) are the defaults
except ``initial_size`` (32) and ``doublings`` (4), the thesis's 12-D design of Sec. 5.1.1.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from fmicpem.study.fields import Table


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
    cov_target: float = 0.05
    max_population: int = 10_000_000
    maps: tuple[tuple[str, str], ...] = field(default_factory=tuple)
    timeout: float | None = None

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
        tolerance=table.get("tolerance", float, d.tolerance), cov_target=table.get("cov_target", float, d.cov_target),
        max_population=table.get("max_population", int, d.max_population),
        maps=tuple(tuple(p) for p in maps), timeout=table.get("timeout", float, d.timeout))
    checks = [("initial_size", settings.initial_size >= 4, ">= 4"), ("doublings", settings.doublings >= 0, ">= 0"),
              ("q", 0 < settings.q <= 1, "in (0, 1]"), ("max_degree", settings.max_degree >= 1, ">= 1"),
              ("batch_size", settings.batch_size is None or settings.batch_size >= 1, ">= 1"),
              ("budget", settings.budget >= 0, ">= 0"), ("tolerance", 0 < settings.tolerance < 1, "in (0, 1)"),
              ("cov_target", 0 < settings.cov_target < 1, "in (0, 1)"),
              ("timeout", settings.timeout is None or settings.timeout > 0, "> 0")]
    for key, ok, rule in checks:
        if not ok:
            table.fail(key, f"must be {rule}, got {getattr(settings, key)}")
    table.finish()
    return settings
