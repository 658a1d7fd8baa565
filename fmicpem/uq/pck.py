"""Step 3 surrogate: polynomial-chaos Kriging (PC-Kriging, thesis Sec. 2.3.2, Eq. 2.36).

The trend is the sparse PCE's selected basis psi_alpha(T(x)) (T the PCE's iso-probabilistic transformation,
coefficients beta re-estimated by generalised least squares, 2.42); the Gaussian process has an anisotropic
Matern 5/2 correlation (2.35; the thesis's "5 h'" reads sqrt(5) h'): R(h) = (1 + sqrt(5) t + 5 t^2 / 3)
exp(-sqrt(5) t), t = ||h / l||, l (d,) in the units of theta. The variance sigma^2 (2.43) is the analytical
maximum-likelihood estimate; the length scales l maximise the likelihood (2.44) with NLopt LN_BOBYQA from
``n_starts`` log-uniform Latin-hypercube starting points inside [lower x range, upper x range] per input
(range of the design; a large upper bound lets an input the trend explains get a long scale). The thesis
instead minimised the Kriging LOO error with a genetic algorithm (end of Sec. 2.3.2, Sec. 3.2.3, UQLab).

Prediction (2.37, 2.38, with the universal-Kriging trend term, as OpenTURNS computes it) is done in numpy in
chunks: OpenTURNS evaluates the Matern model through a generic Bessel function, which is slow and memory
hungry on 1e6 points; the numpy predictor is tested against OpenTURNS.

With an executor (:meth:`PCK.fit`), each BOBYQA start runs as a task of its own (e.g. on a study's idle worker
processes) and the best is picked as ot.MultiStart picks it: bitwise the same fit as in one process.
"""

from __future__ import annotations

import pickle
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass

import numpy as np
import openturns as ot
import scipy.linalg as sla
from scipy.spatial.distance import cdist

from fmicpem.uq._rng import rng as _rng
from fmicpem.uq.design import lhs_unit
from fmicpem.uq.pce import PCEResult, SparsePCE, _as_xy

NU = 2.5
_ELEMENTS_PER_CHUNK = 10_000_000
#: What ot.MultiStart raises when every local search failed.
NO_SUCCESS = "None of the local searches succeeded"


def matern52(A: np.ndarray, B: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Matern 5/2 correlation matrix (len(A), len(B)) with anisotropic length scales ``scale`` (2.35)."""
    s = cdist(A * (np.sqrt(5.0) / scale), B * (np.sqrt(5.0) / scale), "sqeuclidean")
    np.sqrt(s, out=s)  # sqrt(5) t
    r = s * s  # in place from here on: 1e6 x N matrices in AK-MCS
    r /= 3.0
    r += s
    r += 1.0
    np.negative(s, out=s)
    np.exp(s, out=s)
    r *= s
    return r


class KrigingPredictor:
    """What the PC-Kriging prediction (2.37, 2.38) needs, in numpy and the trend basis only (cheap to pickle,
    e.g. to a worker): training points X (N, d) with the Matern 5/2 ``scale`` (d,) and ``amplitude`` sigma,
    trend ``basis`` and coefficients ``beta``, and the factors of the covariance matrix K they came from."""

    def __init__(self, basis: Callable[[np.ndarray], np.ndarray], X: np.ndarray, Y: np.ndarray, scale: np.ndarray,
                 amplitude: float, nugget: float, beta: np.ndarray):
        self.basis, self.X, self.scale, self.amplitude, self.beta = basis, X, scale, amplitude, beta
        s2 = amplitude ** 2
        L = np.linalg.cholesky(s2 * (matern52(X, X, scale) + nugget * np.eye(len(X))))
        F = basis(X)
        self._alpha = sla.cho_solve((L, True), Y - F @ beta)
        linv = sla.solve_triangular(L, np.eye(len(X)), lower=True)
        self._linv_t = np.ascontiguousarray(linv.T)
        li_f = linv @ F
        self._kinv_f = linv.T @ li_f  # K^-1 F
        # (F^T K^-1 F)^-1 = V S^-2 V^T from the SVD L^-1 F = U S V^T, without forming F^T K^-1 F: a large
        # trend basis (a sparse PCE of a hundred terms) makes that product singular to rounding, and its
        # Cholesky factor fails. Directions with singular values below rounding are left out (pseudo-inverse).
        _, sv, vt = np.linalg.svd(li_f, full_matrices=False)
        keep = sv > sv[0] * max(li_f.shape) * np.finfo(float).eps
        self._lginv_t = np.ascontiguousarray(vt[keep].T / sv[keep])

    @property
    def block_size(self) -> int:
        """Points predicted at once by default: about 1e7 / N (the N-column matrices stay near 80 MB)."""
        return max(1000, _ELEMENTS_PER_CHUNK // len(self.X))

    def block(self, Xc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean and standard deviation at the points Xc (n, d), all at once."""
        s2 = self.amplitude ** 2
        Fx = self.basis(Xc)
        k = s2 * matern52(Xc, self.X, self.scale)
        mean = Fx @ self.beta + k @ self._alpha
        V = k @ self._linv_t  # simple-Kriging part: s2 - |L^-1 k|^2
        w = (k @ self._kinv_f - Fx) @ self._lginv_t  # trend part: u^T (F^T K^-1 F)^-1 u = |u V S^-1|^2
        var = s2 - np.einsum("ij,ij->i", V, V) + np.einsum("ij,ij->i", w, w)
        return mean, np.sqrt(np.maximum(var, 0.0))


class PCKResult:
    """A fitted PC-Kriging model: ``gp`` the OpenTURNS GaussianProcessRegressionResult, ``pce`` the PCE
    whose basis is the trend, ``scale`` (d,) length scales, ``amplitude`` sigma, ``beta`` trend coefficients,
    ``log_likelihood`` the optimum, ``seed`` of the starting points; :meth:`predict` gives mean and std
    (through ``predictor``, a :class:`KrigingPredictor`)."""

    def __init__(self, gp: ot.GaussianProcessRegressionResult, pce: PCEResult, X: np.ndarray, Y: np.ndarray,
                 log_likelihood: float, seed: int, n_starts: int):
        cov = gp.getCovarianceModel()
        self.gp, self.pce, self.X, self.Y = gp, pce, X, Y
        self.scale = np.asarray(cov.getScale())
        self.amplitude = float(cov.getAmplitude()[0])
        self.nugget = float(cov.getNuggetFactor())
        self.beta = np.asarray(gp.getTrendCoefficients()).ravel()
        self.log_likelihood, self.seed, self.n_starts = log_likelihood, seed, n_starts
        self.predictor = KrigingPredictor(pce.basis, X, Y, self.scale, self.amplitude, self.nugget, self.beta)

    def predict(self, X: np.ndarray, chunk_size: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Kriging mean (2.37) and standard deviation (2.38 with the trend-estimation term) at X (n, d),
        in blocks of ``chunk_size`` points (default: ``predictor.block_size``)."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        chunk = chunk_size or self.predictor.block_size
        return joined([self.predictor.block(X[i:i + chunk]) for i in range(0, len(X), chunk)])


def joined(parts: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """The (mean, std) of consecutive prediction blocks, concatenated (empty arrays for no block)."""
    if not parts:
        return np.empty(0), np.empty(0)
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


@dataclass
class PCK:
    """PC-Kriging fitter for inputs distributed as ``distribution``.

    ``pce``: the sparse-PCE fitter of the trend (default SparsePCE(distribution)); ``n_starts`` BOBYQA
    starts; length-scale bounds [``lower``, ``upper``] x design range per input; ``seed`` of the starts.
    """

    distribution: ot.Distribution
    pce: SparsePCE | None = None
    n_starts: int = 10
    lower: float = 1e-2
    upper: float = 10.0
    seed: int = 0

    def fit(self, X: np.ndarray, Y: np.ndarray, pce_result: PCEResult | None = None,
            start_scale: np.ndarray | None = None, executor: Executor | None = None) -> PCKResult:
        """The PC-Kriging fitted on X (n, d), Y (n,). ``pce_result``: a PCE to take the trend's basis from
        (fitted on (X, Y) or on a part of it: the Gaussian-process fit estimates the trend's coefficients on
        all of X, Y); ``start_scale``: an extra starting point (e.g. the previous AK-MCS step's scales);
        ``executor``: anything with ``concurrent.futures``' ``submit`` (e.g. a process pool) to run the starts
        on, one task each (:func:`_best_of_starts`: bitwise the same result); None runs ot.MultiStart here."""
        X, Y = _as_xy(X, Y)
        pce = pce_result or (self.pce or SparsePCE(self.distribution)).fit(X, Y)
        width = X.max(axis=0) - X.min(axis=0)
        if np.any(width <= 0):
            raise ValueError("every input must vary over the design")
        lo, hi = np.log(self.lower * width), np.log(self.upper * width)
        starts = np.exp(lo + lhs_unit(self.n_starts, X.shape[1], _rng(self.seed)) * (hi - lo))
        if start_scale is not None:
            starts = np.vstack([starts, np.clip(start_scale, np.exp(lo), np.exp(hi))])
        problem = (X, Y, pce.result, np.exp(lo), np.exp(hi))
        if executor is None:
            fitter = _gp_fitter(*problem, starts)
            fitter.run()
            fitted = fitter.getResult()
        else:
            fitted = _best_of_starts(executor, pickle.dumps(problem), starts)
        regression = ot.GaussianProcessRegression(fitted)
        regression.run()
        return PCKResult(regression.getResult(), pce, X, Y, float(fitted.getOptimalLogLikelihood()), self.seed,
                         len(starts))


def _gp_fitter(X: np.ndarray, Y: np.ndarray, chaos: ot.FunctionalChaosResult, lower: np.ndarray, upper: np.ndarray,
               starts: np.ndarray) -> ot.GaussianProcessFitter:
    """The (not yet run) GaussianProcessFitter of the PC-Kriging on X (n, d), Y (n,): trend the reduced basis of
    ``chaos`` composed with its transformation, Matern 5/2 starting at the design's range, length scales
    within [``lower``, ``upper``] (d,), ot.MultiStart of NLopt LN_BOBYQA from the rows of ``starts``."""
    reduced, T = chaos.getReducedBasis(), chaos.getTransformation()
    trend = ot.Basis([ot.ComposedFunction(reduced[i], T) for i in range(reduced.getSize())])
    width = X.max(axis=0) - X.min(axis=0)
    fitter = ot.GaussianProcessFitter(X, Y.reshape(-1, 1), ot.MaternModel(list(width), [float(Y.std()) or 1.0], NU),
                                      trend)
    fitter.setOptimizationBounds(ot.Interval(list(lower), list(upper)))
    fitter.setOptimizationAlgorithm(ot.MultiStart(ot.NLopt("LN_BOBYQA"), starts))
    return fitter


def _fit_starts(problem: bytes, starts: np.ndarray) -> tuple[float, bytes] | None:
    """One task of :func:`_best_of_starts`: the :func:`_gp_fitter` of the pickled (X, Y, chaos, lower, upper)
    ``problem`` run from ``starts`` alone. Returns its optimal log-likelihood and its pickled
    GaussianProcessFitterResult, or None if none of its local searches succeeded."""
    fitter = _gp_fitter(*pickle.loads(problem), starts)
    try:
        fitter.run()
    except RuntimeError as error:
        if NO_SUCCESS not in str(error):
            raise
        return None
    fitted = fitter.getResult()
    return float(fitted.getOptimalLogLikelihood()), pickle.dumps(fitted)


def _best_of_starts(executor: Executor, problem: bytes, starts: np.ndarray) -> ot.GaussianProcessFitterResult:
    """The GaussianProcessFitterResult that ot.MultiStart over ``starts`` gives, from one :func:`_fit_starts` task
    per start on ``executor``. MultiStart keeps, over the starts in order, the first optimum strictly above
    every earlier one (ties go to the earlier start; a start whose local search failed is skipped), and the
    fitter takes its by-products (trend coefficients, amplitude) at that optimum, so the winning task's result
    is the whole MultiStart's (unless another point had bitwise the same likelihood)."""
    futures = [executor.submit(_fit_starts, problem, starts[i:i + 1]) for i in range(len(starts))]
    best = None
    for future in futures:
        found = future.result()
        if found is not None and (best is None or found[0] > best[0]):
            best = found
    if best is None:
        raise RuntimeError(f"PCK: {NO_SUCCESS} (none of {len(starts)} starts)")
    return pickle.loads(best[1])
