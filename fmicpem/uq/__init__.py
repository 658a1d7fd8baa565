"""Uncertainty quantification for the fidelity analysis (thesis Sec. 3.2.1, Steps 1-4), independent of how
phi(theta) is evaluated: the functions take arrays, and the adaptive method a batch callback
``evaluate(X (K, d)) -> (K,)`` that the caller may run in parallel.

| step | module | what |
|---|---|---|
| 1 | :mod:`.design` | nested Latin hypercube in the probability space, mapped through the marginals |
| 2 | :mod:`.pce` | sparse PCE (LARS, degree by corrected LOO), E, Var, Sobol' indices, convergence with N |
| 3 | :mod:`.pck`, :mod:`.akmcs` | PC-Kriging; AK-MCS for P_f with clustered batches, RQ2 verdict |
| 3 | :mod:`.bounds` | RQ3 admissible intervals, 2-D maps, check of one theta |
| 4 | :mod:`.assess`, :mod:`.design_opt` | predictions for a measured theta; optimal design (3.12) |

Conventions: theta as arrays X (n, d) in the units of the parameters, columns ordered as the components
of the input ``ot.Distribution`` (independent marginals: Normal, Uniform, any OpenTURNS marginal); phi as
(n,) arrays. Every random draw comes from an explicit integer ``seed`` (recorded in the results); the same
seed gives the same numbers. Threads: nothing here changes thread settings; OpenTURNS uses TBB
(``OPENTURNS_NUM_THREADS``, default half the cores) and the heavy prediction algebra numpy's BLAS
(``OMP_NUM_THREADS`` / ``OPENBLAS_NUM_THREADS``). Callers running several worker processes should set both
to 1 in the workers before importing.
"""

from fmicpem.uq.akmcs import AKMCS, AKMCSJournal, AKMCSResult, AKMCSStep, RobustnessVerdict
from fmicpem.uq.assess import Assessment, assess
from fmicpem.uq.bounds import AdmissibleInterval, AdmissibleMap, Check, FidelityBounds
from fmicpem.uq.design import NestedLHS, extend, nested_lhs, quantile_ranges, to_physical
from fmicpem.uq.design_opt import OptimalDesign, optimal_design
from fmicpem.uq.limit_state import LimitState
from fmicpem.uq.pce import MomentCheck, PCEConvergence, PCEResult, SparsePCE, check_moments, pce_convergence
from fmicpem.uq.pck import PCK, PCKResult

__all__ = ["AKMCS", "AKMCSJournal", "AKMCSResult", "AKMCSStep", "AdmissibleInterval", "AdmissibleMap", "Assessment",
           "Check", "FidelityBounds", "LimitState", "MomentCheck", "NestedLHS", "OptimalDesign", "PCEConvergence",
           "PCEResult", "PCK", "PCKResult", "RobustnessVerdict", "SparsePCE", "assess", "check_moments", "extend",
           "nested_lhs", "optimal_design", "pce_convergence", "quantile_ranges", "to_physical"]
