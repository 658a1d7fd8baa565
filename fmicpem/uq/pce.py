"""Step 2: sparse polynomial chaos expansion of phi(theta) by LARS, moments and Sobol' indices.

The PCE (thesis Eq. 2.11) uses the polynomials orthonormal to each marginal (Hermite for Normal, Legendre
for Uniform, ..., Sec. 2.2.1) on the hyperbolic truncation set A_q^{M,p} (2.12), q = 0.75 as in Sec. 3.2.3.
LARS selects the sparse basis and the corrected leave-one-out error (2.18) ranks the models; the total
degree p is chosen as the one with the smallest corrected LOO error over a range of degrees (stopping
after ``patience`` degrees without improvement, as UQLab's degree-adaptive LARS).

The LOO errors along the LARS path are computed through a Cholesky factor of the Gram matrix instead of
OpenTURNS' default SVD (``LARS_DECOMPOSITION``): the orthonormal bases keep the Gram matrix well conditioned,
and on the 12-D active-truncation designs it selected the same bases with the same LOO errors and moments,
2.5 to 4.7 times faster (docs/active_truncation_study.md, "Cholesky in LARS"). A design where the Gram
matrix is singular (repeated points) is fitted by SVD.

Conventions: X (n, d) in the units of theta, Y (n,) the fidelity phi (dimensionless, or any scalar output).
``loo_error`` is the normalised corrected LOO error E_LOO / Var[Y] (Le Gratiet et al. 2015, UQLab,
OpenTURNS); thesis Eq. (3.19) as printed divides by sqrt(Var), which is not dimensionless. E[phi] = a_0
(2.19), Var[phi] = sum of a_alpha^2 over alpha != 0 (2.21); Sobol' indices from the coefficients
(Sec. 2.2.5): first-order S_i, total S_Ti (Def. 11) and pure second-order S_ij.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from typing import Sequence

import numpy as np
import openturns as ot
import pandas as pd

from fmicpem.uq.design import check_independent, to_physical

# the orthonormal family of a marginal: StandardDistributionPolynomialFactory, renamed in OpenTURNS 1.28 (where
# the old name still works but prints a deprecation warning on every use, unpickling included)
_FAMILY_FACTORY = (getattr(ot, "UniVariateDistributionPolynomialFactory", None)
                   or ot.StandardDistributionPolynomialFactory)

CHUNK = 100_000
#: Least-squares method of LARS's model selection (OpenTURNS ResourceMap
#: ``LeastSquaresMetaModelSelection-DecompositionMethod``, "SVD" by default there).
LARS_DECOMPOSITION = "Cholesky"
_DECOMPOSITION_KEY = "LeastSquaresMetaModelSelection-DecompositionMethod"
_NOT_POSITIVE = "NotSymmetricDefinitePositiveException"


@lru_cache(maxsize=None)
def hyperbolic_size(d: int, p: int, q: float) -> int:
    """|A_q^{d,p}| (2.12): the multi-indices alpha with (sum_i alpha_i^q)^(1/q) <= p. OpenTURNS'
    HyperbolicAnisotropicEnumerateFunction lists exactly these first (ordered by q-norm), but its
    getBasisSizeFromTotalDegree(p) counts a larger set (2768 terms against the thesis's 1481 for d = 12,
    q = 0.75, p = 6) and takes seconds in 12-D."""

    @lru_cache(maxsize=None)
    def count(k: int, budget: float) -> int:
        if k == 0:
            return 1
        total, a = 0, 0
        while a ** q <= budget + 1e-12:
            total += count(k - 1, round(budget - a ** q, 12))
            a += 1
        return total

    return count(d, round(p ** q, 12))


def _as_xy(X: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    X = np.atleast_2d(np.asarray(X, dtype=float))
    Y = np.asarray(Y, dtype=float).ravel()
    if len(X) != len(Y):
        raise ValueError(f"X has {len(X)} rows but Y has {len(Y)} values")
    if not (np.isfinite(X).all() and np.isfinite(Y).all()):
        raise ValueError("X and Y must be finite")
    return X, Y


class PolynomialBasis:
    """The selected PCE basis evaluated in numpy: psi_alpha(T(x)) (n, P), with T the iso-probabilistic
    transformation of the PCE and the univariate orthonormal families by their three-term recurrences
    P_{k+1}(u) = (a_k u + b_k) P_k(u) + c_k P_{k-1}(u) (as OpenTURNS defines them; several times faster than
    evaluating the OpenTURNS functions one by one). T is applied in numpy when it is affine in every
    component (Normal -> N(0, 1), Uniform -> U(-1, 1), ...: checked at five quantiles of each marginal).

    The recurrences are those of the standard variable u, while a family's polynomials may take another
    one: OpenTURNS 1.28 builds the family of a N(1, 0.1) marginal in the physical variable (its P_1 is
    10 x - 10) with T the identity, where 1.27 mapped x to u in T. So u is recovered from the family's own
    P_1 = c_1 v + c_0 (v: the variable the family takes) and the recurrence's P_1 = a u + b:
    u = (c_1 v + c_0 - b) / a, which is the identity where the two agree."""

    def __init__(self, transformation: ot.Function, distribution: ot.Distribution,
                 families: Sequence[ot.OrthogonalUniVariatePolynomialFamily], multi_indices: np.ndarray):
        self.transformation = transformation
        self.multi_indices = np.asarray(multi_indices, dtype=int).reshape(-1, len(families))
        self._recurrences = [np.array([list(fam.getRecurrenceCoefficients(k)) for k in range(deg)]).reshape(-1, 3)
                             for fam, deg in zip(families, self.multi_indices.max(axis=0, initial=0))]
        self._standard = [_standard_variable(fam, rec) for fam, rec in zip(families, self._recurrences)]
        probes = to_physical(np.repeat([[1e-3], [0.1], [0.5], [0.9], [1 - 1e-3]], len(families), axis=1),
                             distribution)
        U = np.asarray(transformation(probes))
        slope = (U[-1] - U[0]) / (probes[-1] - probes[0])
        self._affine = (slope, U[0] - slope * probes[0])
        if not np.allclose(slope * probes + self._affine[1], U, rtol=0, atol=1e-12 * max(1.0, np.abs(U).max())):
            self._affine = None

    @property
    def size(self) -> int:
        return len(self.multi_indices)

    def __call__(self, X: np.ndarray) -> np.ndarray:
        X = np.atleast_2d(X)
        U = X * self._affine[0] + self._affine[1] if self._affine else np.asarray(self.transformation(X))
        out = np.ones((len(U), self.size))
        for i, rec in enumerate(self._recurrences):
            if len(rec) == 0:
                continue
            scale, shift = self._standard[i]
            u = U[:, i] * scale + shift
            P = np.empty((len(rec) + 1, len(U)))
            P[0] = 1.0
            P[1] = rec[0, 0] * u + rec[0, 1]
            for k in range(1, len(rec)):
                P[k + 1] = (rec[k, 0] * u + rec[k, 1]) * P[k] + rec[k, 2] * P[k - 1]
            out *= P[self.multi_indices[:, i]].T
        return out


def _standard_variable(family: ot.OrthogonalUniVariatePolynomialFamily, recurrence: np.ndarray) -> tuple[float, float]:
    """(scale, shift) with u = scale v + shift, u the variable of the ``recurrence`` coefficients and v the one
    the ``family``'s polynomials take (see :class:`PolynomialBasis`); (1, 0) for a family used at degree 0."""
    if len(recurrence) == 0:
        return 1.0, 0.0
    c = np.asarray(family.build(1).getCoefficients(), dtype=float)
    a, b = recurrence[0, 0], recurrence[0, 1]
    if np.isclose(c[1], a, rtol=1e-13, atol=0) and np.isclose(c[0], b, rtol=0, atol=1e-13 * abs(a)):
        return 1.0, 0.0  # the family takes u itself (OpenTURNS <= 1.27): keep the arithmetic exact
    return float(c[1] / a), float((c[0] - b) / a)


@dataclass(frozen=True)
class MomentCheck:
    """PCE moments against the sample moments of Y: z-scores of the differences in standard errors of the
    sample mean (s / sqrt(n)) and variance (sqrt((m4 - s^4) / n)); ``consistent`` if both |z| <= ``z_max``.
    LHS estimates are at least as precise as Monte Carlo ones, so the check is conservative."""

    sample_mean: float
    sample_variance: float
    mean_z: float
    variance_z: float
    z_max: float
    consistent: bool
    message: str


def check_moments(Y: np.ndarray, mean: float, variance: float, z_max: float = 3.0) -> MomentCheck:
    """Compare a surrogate's ``mean`` and ``variance`` with the sample moments of ``Y`` (see MomentCheck)."""
    Y = np.asarray(Y, dtype=float).ravel()
    n = len(Y)
    m, s2 = float(Y.mean()), float(Y.var(ddof=1))
    m4 = float(np.mean((Y - m) ** 4))
    se_m, se_v = np.sqrt(s2 / n), np.sqrt(max(m4 - s2 ** 2, 0.0) / n)
    zm = (mean - m) / se_m if se_m > 0 else 0.0
    zv = (variance - s2) / se_v if se_v > 0 else 0.0
    bad = [f"{name} {est:.4g} vs sample {ref:.4g} ({z:+.1f} standard errors)"
           for name, est, ref, z in (("mean", mean, m, zm), ("variance", variance, s2, zv)) if abs(z) > z_max]
    message = ("PCE moments agree with the sample moments" if not bad else
               "PCE moments disagree with the sample beyond sampling error: " + "; ".join(bad))
    return MomentCheck(m, s2, float(zm), float(zv), z_max, not bad, message)


@dataclass(frozen=True, eq=False)
class PCEResult:
    """A fitted sparse PCE. ``result`` is the OpenTURNS FunctionalChaosResult; ``degree_loo`` maps each
    tried total degree to its corrected LOO error; indices are ordered as the distribution's components."""

    result: ot.FunctionalChaosResult
    basis: PolynomialBasis
    degree: int
    q: float
    loo_error: float
    degree_loo: dict[int, float]
    mean: float
    variance: float
    first_order: np.ndarray
    total_order: np.ndarray
    second_order: np.ndarray
    moments: MomentCheck
    n: int

    @property
    def coefficients(self) -> np.ndarray:
        return np.asarray(self.result.getCoefficients()).ravel()

    @property
    def n_terms(self) -> int:
        return self.basis.size

    @property
    def std(self) -> float:
        return float(np.sqrt(self.variance))

    def predict(self, X: np.ndarray, chunk_size: int = CHUNK) -> np.ndarray:
        """PCE prediction of phi at X (n, d), evaluated in chunks of ``chunk_size`` points."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        coef = self.coefficients
        return np.concatenate([self.basis(X[i:i + chunk_size]) @ coef for i in range(0, len(X), chunk_size)]
                              or [np.empty(0)])


@dataclass
class SparsePCE:
    """Degree-adaptive sparse PCE (LARS + corrected LOO) for inputs distributed as ``distribution``.

    ``degrees``: total degrees p to try in increasing order; the scan stops after ``patience`` degrees
    without a better LOO error, or before a truncation set larger than ``max_candidates`` terms.
    """

    distribution: ot.Distribution
    degrees: Sequence[int] = range(1, 11)
    q: float = 0.75
    patience: int = 2
    max_candidates: int = 5000
    z_max: float = 3.0
    _families: list = field(init=False, repr=False)

    def __post_init__(self) -> None:
        check_independent(self.distribution)
        d = self.distribution.getDimension()
        self._families = [_FAMILY_FACTORY(self.distribution.getMarginal(i)) for i in range(d)]
        self._enum = ot.HyperbolicAnisotropicEnumerateFunction(d, self.q)
        self._factory = ot.OrthogonalProductPolynomialFactory(self._families, self._enum)

    def _size(self, p: int) -> int:
        return hyperbolic_size(self.distribution.getDimension(), p, self.q)

    def _fit_degree(self, X: np.ndarray, Y: np.ndarray, p: int) -> ot.FunctionalChaosResult:
        """LARS on the truncation set of total degree ``p``; by ``LARS_DECOMPOSITION``, or SVD where the
        Gram matrix is not positive definite."""
        try:
            return self._lars(X, Y, p, LARS_DECOMPOSITION)
        except RuntimeError as error:
            if _NOT_POSITIVE not in str(error):
                raise
        return self._lars(X, Y, p, "SVD")

    def _lars(self, X: np.ndarray, Y: np.ndarray, p: int, decomposition: str) -> ot.FunctionalChaosResult:
        """LARS at degree ``p`` with ``decomposition`` set in OpenTURNS' ResourceMap for the fit only."""
        previous = ot.ResourceMap.GetAsString(_DECOMPOSITION_KEY)
        ot.ResourceMap.SetAsString(_DECOMPOSITION_KEY, decomposition)
        try:
            selection = ot.LeastSquaresMetaModelSelectionFactory(ot.LARS(), ot.CorrectedLeaveOneOut())
            algo = ot.FunctionalChaosAlgorithm(X, Y.reshape(-1, 1), self.distribution,
                                               ot.FixedStrategy(self._factory, self._size(p)),
                                               ot.LeastSquaresStrategy(selection))
            algo.run()
            return algo.getResult()
        finally:
            ot.ResourceMap.SetAsString(_DECOMPOSITION_KEY, previous)

    def fit(self, X: np.ndarray, Y: np.ndarray) -> PCEResult:
        """Fit on the design X (n, d) and outputs Y (n,)."""
        X, Y = _as_xy(X, Y)
        d = self.distribution.getDimension()
        if X.shape[1] != d:
            raise ValueError(f"X has {X.shape[1]} columns, the distribution {d} components")
        best, history, since = None, {}, 0
        for p in self.degrees:
            if self._size(p) > self.max_candidates:
                break
            result = self._fit_degree(X, Y, p)
            history[p] = float(min(result.getErrorHistory()))
            if best is None or history[p] < history[best[0]]:
                best, since = (p, result), 0
            else:
                since += 1
                if since >= self.patience:
                    break
        if best is None:
            raise ValueError("no degree tried: check degrees and max_candidates")
        p, result = best
        alphas = np.array([list(self._enum(int(i))) for i in result.getIndices()])
        basis = PolynomialBasis(result.getTransformation(), self.distribution, self._families, alphas)
        coef = np.asarray(result.getCoefficients()).ravel()
        mean = float(coef[alphas.sum(axis=1) == 0].sum())
        variance = float(np.sum(coef[alphas.sum(axis=1) > 0] ** 2))
        sobol = ot.FunctionalChaosSobolIndices(result)
        second = np.full((d, d), np.nan)
        for i in range(d):
            for j in range(i + 1, d):
                second[i, j] = second[j, i] = sobol.getSobolIndex([i, j])
        return PCEResult(result=result, basis=basis, degree=p, q=self.q, loo_error=history[p], degree_loo=history,
                         mean=mean, variance=variance,
                         first_order=np.array([sobol.getSobolIndex(i) for i in range(d)]),
                         total_order=np.array([sobol.getSobolTotalIndex(i) for i in range(d)]),
                         second_order=second, moments=check_moments(Y, mean, variance, self.z_max), n=len(Y))


@dataclass(frozen=True, eq=False)
class PCEConvergence:
    """PCEs fitted on nested prefixes of one design (thesis Figs. 3.8, 5.5)."""

    sizes: tuple[int, ...]
    results: tuple[PCEResult, ...]
    names: tuple[str, ...]

    def table(self) -> pd.DataFrame:
        """One row per size: N, degree, terms, loo_error, mean, std, S_<name>..., ST_<name>..., moments_ok."""
        rows = []
        for n, r in zip(self.sizes, self.results):
            row = {"N": n, "degree": r.degree, "terms": r.n_terms, "loo_error": r.loo_error, "mean": r.mean,
                   "std": r.std}
            row.update({f"S_{k}": v for k, v in zip(self.names, r.first_order)})
            row.update({f"ST_{k}": v for k, v in zip(self.names, r.total_order)})
            row["moments_ok"] = r.moments.consistent
            rows.append(row)
        return pd.DataFrame(rows)


def pce_convergence(fitter: SparsePCE, X: np.ndarray, Y: np.ndarray, sizes: Sequence[int]) -> PCEConvergence:
    """Fit ``fitter`` on the prefixes X[:n], Y[:n] for n in ``sizes`` (e.g. a NestedLHS's sizes)."""
    X, Y = _as_xy(X, Y)
    if max(sizes) > len(Y):
        raise ValueError(f"size {max(sizes)} exceeds the {len(Y)} samples")
    names = tuple(fitter.distribution.getDescription())
    return PCEConvergence(tuple(sizes), tuple(fitter.fit(X[:n], Y[:n]) for n in sizes), names)
