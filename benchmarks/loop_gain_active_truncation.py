"""Loop gain of the active-truncation coupling from the CableSegment's own matrices (an independent check of
the delay instability, docs/active_truncation_study.md).

    python benchmarks/loop_gain_active_truncation.py [--alpha 0.8 0.5 0.2]

For each truncation ratio, at frequencies f [Hz], the eigenvalues of G(omega) = Y_1(omega) Z_2(omega): Y_1 the
2 x 2 admittance of Sigma_1 at its top (velocity per top force, anchor fixed), Z_2 the impedance of Sigma_2 at
its bottom (support force per prescribed velocity, top force constant), from the dynamic stiffness
K - omega^2 M + i omega C of each 80-element segment (linear, no drag). The coupled loop with a total delay tau
has the characteristic equation det(I + G e^{-i omega tau}) = 0: where an eigenvalue of G has modulus near 1
and phase near 0, the delay makes the loop marginal at f = (2 k + 1) / (2 tau), unstable where |lambda| > 1.
"""

from __future__ import annotations

import argparse

import numpy as np

from fmicpem.examples.active_truncation import segment_parameters
from fmicpem.fmu import build_all
from fmicpem.substructures import analyse_cable

FREQUENCIES = (0.2, 0.415, 1.0, 2.0, 5.0, 8.0, 10.0, 12.5, 15.0, 20.0, 25.0, 30.0, 37.5, 45.0)


def loop_eigenvalues(alpha: float, frequencies: tuple[float, ...] = FREQUENCIES) -> np.ndarray:
    """Eigenvalues of Y_1 Z_2 at each frequency [Hz], shape (len(frequencies), 2)."""
    lower, upper = segment_parameters(alpha)
    s1, s2 = analyse_cable(lower, 1), analyse_cable(upper, 1)
    out = []
    for f in frequencies:
        w = 2 * np.pi * f
        d1 = s1.K - w * w * s1.M + 1j * w * s1.C
        d2 = s2.K - w * w * s2.M + 1j * w * s2.C
        y1 = 1j * w * np.linalg.inv(d1[2:, 2:])[-2:, -2:]
        support = d2[:2, :2] - d2[:2, 2:] @ np.linalg.solve(d2[2:, 2:], d2[2:, :2])
        out.append(np.linalg.eigvals(y1 @ (support / (1j * w))))
    return np.array(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--alpha", type=float, nargs="+", default=[0.8, 0.5, 0.2])
    args = parser.parse_args()
    build_all()
    for alpha in args.alpha:
        lam = loop_eigenvalues(alpha)
        print(f"alpha = {alpha}: f [Hz], |lambda_1|, |lambda_2|, phase [deg]")
        for f, (a, b) in zip(FREQUENCIES, lam):
            print(f"  {f:6.3f}  {abs(a):.4f} {abs(b):.4f}  {np.degrees(np.angle(a)):7.1f} {np.degrees(np.angle(b)):7.1f}")


if __name__ == "__main__":
    main()
