"""Loop gain of the active-truncation coupling from the CableSegment's own matrices (linear, no drag).

At frequency f [Hz] the coupled loop is G(omega) = Y_1(omega) H(omega) Z_2(omega): Y_1 the 2 x 2 admittance of
Sigma_1 at its top (velocity per top force, anchor fixed), Z_2 the impedance of Sigma_2 at its bottom (support
force per prescribed velocity, top force constant), both from the dynamic stiffness K - omega^2 M + i omega C
of each segment, and H = 1 / (1 + i omega T_f) a first-order low-pass on the measured force (1 when T_f = 0).
C is the FMU's Rayleigh damping, optionally plus the drag linearised about the static shape in the current
(:func:`drag_damping`).
With a total loop delay tau the characteristic equation is det(I + G e^{-i omega tau}) = 0: where an
eigenvalue of G has modulus near 1 and phase near 0, the delay makes the loop marginal at f = (2 k + 1) /
(2 tau), unstable where |lambda| > 1 (docs/active_truncation_study.md).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from fmicpem.examples.active_truncation import segment_parameters
from fmicpem.fmu import fmu_path
from fmicpem.fmu.instance import FMUInstance
from fmicpem.substructures import CableAnalysis, analyse_cable

DRAG_PARAMETERS = ("water_density", "drag_coefficient", "diameter", "water_depth", "current_seabed",
                   "current_surface")


def drag_damping(analysis: CableAnalysis) -> np.ndarray:
    """Damping matrix [N s/m] (all DOFs, like ``analysis.C``) of the CableSegment's drag linearised about its
    static shape at rest in the current: the FMU's drag on node k from the half of element e next to it is
    c_e |u_n| u_n with c_e = rho C_d d l_e / 4 and u_n the part of (current - node velocity) normal to e, so
    its derivative with respect to the node velocity is -2 c_e |n_e . u_c(z_k)| n_e n_e^T. The motion's own
    share of |u_n| is left out, so this underestimates the drag's damping."""
    with FMUInstance(fmu_path("CableSegment"), "drag", analysis.parameters) as inst:
        rho, cd, d, depth, seabed, surface = (inst.get(name) for name in DRAG_PARAMETERS)
    nodes = analysis.nodes
    current = seabed + (surface - seabed) * np.clip(nodes[:, 1] / depth, 0.0, 1.0)  # u_c(z) along +x [m/s]
    out = np.zeros_like(analysis.C)
    for e, (a, b) in enumerate(zip(nodes[:-1], nodes[1:])):
        length = np.hypot(*(b - a))
        normal = np.array([-(b - a)[1], (b - a)[0]]) / length
        for k in (e, e + 1):
            dofs = slice(2 * k, 2 * k + 2)
            out[dofs, dofs] += 2 * rho * cd * d * length / 4 * abs(normal[0] * current[k]) * np.outer(normal, normal)
    return out


def loop_eigenvalues(alpha: float, frequencies: Sequence[float] | np.ndarray,
                     force_filter: float = 0.0, drag: bool = False) -> np.ndarray:
    """Eigenvalues of G at each frequency [Hz] for truncation ratio ``alpha`` and a force low-pass of time
    constant ``force_filter`` [s] (0: none), with the linearised drag in the damping when ``drag``; shape
    (len(frequencies), 2)."""
    lower, upper = segment_parameters(alpha)
    s1, s2 = analyse_cable(lower, 1), analyse_cable(upper, 1)
    c1, c2 = (s.C + drag_damping(s) if drag else s.C for s in (s1, s2))
    out = []
    for f in frequencies:
        w = 2 * np.pi * f
        d1 = s1.K - w * w * s1.M + 1j * w * c1
        d2 = s2.K - w * w * s2.M + 1j * w * c2
        y1 = 1j * w * np.linalg.inv(d1[2:, 2:])[-2:, -2:]
        support = d2[:2, :2] - d2[:2, 2:] @ np.linalg.solve(d2[2:, 2:], d2[2:, :2])
        out.append(np.linalg.eigvals(y1 @ (support / (1j * w))) / (1 + 1j * w * force_filter))
    return np.array(out)


def delay_margin(frequencies: Sequence[float] | np.ndarray, eigenvalues: np.ndarray) -> tuple[float, float]:
    """Smallest total loop delay tau* [s] that puts the loop det(I + G e^{-i omega tau}) = 0 on the imaginary axis,
    and its frequency [Hz], from the eigenvalues of G (``eigenvalues``, shape (n, k), e.g. from
    :func:`loop_eigenvalues`) on an increasing grid ``frequencies`` [Hz]; (inf, nan) when no eigenvalue modulus
    crosses 1 on the grid.

    A root on the axis needs lambda(omega) e^{-i omega tau} = -1 for one eigenvalue: |lambda| = 1 at omega_c and
    omega_c tau = arg lambda(omega_c) + pi (mod 2 pi). The undelayed loop is assumed stable (the emulated system),
    so as the delay grows from 0 the first such tau is where it turns unstable: the delay margin. Eigenvalues are
    sorted by modulus at each frequency, and each crossing of 1 is located by linear interpolation of the modulus
    and phase between grid points, so the grid must resolve G's resonances."""
    f = np.asarray(frequencies, float)
    lam = np.take_along_axis(eigenvalues, np.argsort(np.abs(eigenvalues), axis=1), axis=1)
    best = (np.inf, np.nan)
    for branch in lam.T:
        excess = np.abs(branch) - 1.0
        for i in np.flatnonzero(np.sign(excess[:-1]) != np.sign(excess[1:])):
            s = excess[i] / (excess[i] - excess[i + 1])
            phase = np.angle(branch[i]) + s * np.angle(branch[i + 1] / branch[i])
            omega = 2 * np.pi * (f[i] + s * (f[i + 1] - f[i]))
            tau = np.mod(phase + np.pi, 2 * np.pi) / omega
            if tau < best[0]:
                best = (float(tau), omega / (2 * np.pi))
    return best
