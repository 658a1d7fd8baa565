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
