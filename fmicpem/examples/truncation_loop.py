"""Loop gain of the active-truncation coupling from the CableSegment's own matrices (linear, no drag).

At frequency f [Hz] the coupled loop is G(omega) = Y_1(omega) H(omega) Z_2(omega): Y_1 the 2 x 2 admittance of
Sigma_1 at its top (velocity per top force, anchor fixed), Z_2 the impedance of Sigma_2 at its bottom (support
force per prescribed velocity, top force constant), both from the dynamic stiffness K - omega^2 M + i omega C
of each segment, and H = 1 / (1 + i omega T_f) a first-order low-pass on the measured force (1 when T_f = 0).
With a total loop delay tau the characteristic equation is det(I + G e^{-i omega tau}) = 0: where an
eigenvalue of G has modulus near 1 and phase near 0, the delay makes the loop marginal at f = (2 k + 1) /
(2 tau), unstable where |lambda| > 1 (docs/active_truncation_study.md).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from fmicpem.examples.active_truncation import segment_parameters
from fmicpem.substructures import analyse_cable


def loop_eigenvalues(alpha: float, frequencies: Sequence[float] | np.ndarray,
                     force_filter: float = 0.0) -> np.ndarray:
    """Eigenvalues of G at each frequency [Hz] for truncation ratio ``alpha`` and a force low-pass of time
    constant ``force_filter`` [s] (0: none); shape (len(frequencies), 2)."""
    lower, upper = segment_parameters(alpha)
    s1, s2 = analyse_cable(lower, 1), analyse_cable(upper, 1)
    out = []
    for f in frequencies:
        w = 2 * np.pi * f
        d1 = s1.K - w * w * s1.M + 1j * w * s1.C
        d2 = s2.K - w * w * s2.M + 1j * w * s2.C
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
