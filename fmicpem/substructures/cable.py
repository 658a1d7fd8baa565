"""Static and modal analysis of a CableSegment FMU, computed from the matrices the FMU itself integrates.

The FMU's C code exports ``fmicpem_cable_matrices`` (dense free-DOF M, K, C after the static analysis) and
``fmicpem_cable_static`` (static node positions and element tensions); this module calls them through
ctypes on an instance created by fmpy, so the eigen analysis and the time integration share one model.
Axes: x horizontal, z vertical upwards from the seabed; node 0 is the lower end.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from fmicpem.fmu import fmu_path
from fmicpem.fmu.instance import FMUError, FMUInstance


@dataclass
class CableAnalysis:
    """Static shape and linear modes of one CableSegment configuration.

    nodes: static node positions [m], shape (n_elements + 1, 2), from the lower end.
    tension: static element tensions [N], shape (n_elements,).
    M, K, C: mass [kg], stiffness [N/m] and damping [N s/m] matrices of all 2 (n_elements + 1) DOFs
    (x, z per node from the lower end); the lower end is fixed for the modes, see :attr:`free`.
    periods: undamped eigenperiods [s] in increasing frequency; shapes: mass-normalised mode shapes (columns,
    free DOFs only).
    """

    parameters: dict
    nodes: np.ndarray
    tension: np.ndarray
    M: np.ndarray
    K: np.ndarray
    C: np.ndarray
    periods: np.ndarray
    shapes: np.ndarray

    @property
    def free(self) -> slice:
        """Rows/columns of the free DOFs (nodes 1..n) in M, K, C."""
        return slice(2, None)

    @property
    def damping_ratios(self) -> np.ndarray:
        """Modal damping ratios phi_i^T C phi_i / (2 omega_i) of the Rayleigh damping (mass-normalised modes)."""
        omega = 2 * np.pi / self.periods
        C = self.C[self.free, self.free]
        return np.einsum("ji,jk,ki->i", self.shapes, C, self.shapes) / (2 * omega)

    def axial_fraction(self) -> np.ndarray:
        """Share of each mode's kinetic energy in motion along the static tangent (1 axial, 0 transverse)."""
        t = np.diff(self.nodes, axis=0)
        t /= np.linalg.norm(t, axis=1)[:, None]
        node_t = np.vstack([0.5 * (t[:-1] + t[1:]), t[-1:]])  # tangent at nodes 1..n
        phi = self.shapes.reshape(len(node_t), 2, -1)
        along = np.einsum("nk,nkm->nm", node_t, phi)
        return (along ** 2).sum(axis=0) / (phi ** 2).sum(axis=(0, 1))

    def angle_at(self, height: float) -> float:
        """Static angle of the line from the horizontal [deg] at height ``height`` [m] above the seabed."""
        z = self.nodes[:, 1]
        e = int(np.clip(np.searchsorted(z, height) - 1, 0, len(z) - 2))
        d = self.nodes[e + 1] - self.nodes[e]
        return float(np.degrees(np.arctan2(d[1], d[0])))


def analyse_cable(parameters: dict | None = None, n_modes: int | None = 15) -> CableAnalysis:
    """Instantiate the CableSegment FMU with ``parameters`` (FMU variable names) and analyse it.

    Raises FMUError (naming the parameter) when the FMU refuses the configuration.
    """
    parameters = dict(parameters or {})
    with FMUInstance(fmu_path("CableSegment"), "cable", parameters) as inst:
        lib, comp = inst.fmu.dll, inst.fmu.component
        lib.fmicpem_cable_free_dofs.restype = ctypes.c_int
        lib.fmicpem_cable_free_dofs.argtypes = [ctypes.c_void_p]
        nf = lib.fmicpem_cable_free_dofs(comp)
        if nf <= 0:
            raise FMUError("CableSegment.fmu: the instance is not initialised")
        ne = nf // 2
        M, K, C = (np.zeros((nf + 2, nf + 2)) for _ in range(3))
        X, N = np.zeros(2 * (ne + 1)), np.zeros(ne)
        dbl = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")
        lib.fmicpem_cable_matrices.argtypes = [ctypes.c_void_p, dbl, dbl, dbl]
        lib.fmicpem_cable_static.argtypes = [ctypes.c_void_p, dbl, dbl]
        if lib.fmicpem_cable_matrices(comp, M, K, C) or lib.fmicpem_cable_static(comp, X, N):
            raise FMUError("CableSegment.fmu: the FMU did not export its matrices")
    subset = None if n_modes is None else (0, min(n_modes, nf) - 1)
    eigvals, shapes = scipy.linalg.eigh(K[2:, 2:], M[2:, 2:], subset_by_index=subset)
    return CableAnalysis(parameters, X.reshape(-1, 2), N, M, K, C, 2 * np.pi / np.sqrt(eigvals), shapes)
