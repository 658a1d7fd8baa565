"""How well can one record determine a drift's rate? The spread of the ideal estimate (issue 6's drift cases).

Run: ``python benchmarks/drift_rate_spread.py [--paths 1000] [--seed 1]``.

The diagnosis sees a drift through one record. Even an estimator that saw the drift itself, without
measurement noise and without the model around it, would estimate its rate from one realisation. This script
draws ``--paths`` realisations with the project's ``drift`` artefact for each of the suite's drift cases
(:data:`fmicpem.diagnosis.synthetic.CASES`: rate, record length, dt, number of components), estimates the
rate of each by least squares on the lag-1 products (``-ln(phi) / dt``, all components together, as
:func:`~fmicpem.diagnosis.synthetic.realised_parameters` does) and prints the mean, the spread, and how often
the estimate is within the issue's 10 % (noise-free) and 20 % (1 % noise) of the rate that drew it, also
after subtracting the first-order small-sample bias 2 / (T m) (T the record length, m the components).
"""

from __future__ import annotations

import argparse

import numpy as np

from fmicpem.artefacts import ArtefactSpec
from fmicpem.diagnosis.effects import apply_chain
from fmicpem.diagnosis.synthetic import CASES, _study


def rate_estimates(rate: float, duration: float, dt: float, components: int, paths: int, seed: int) -> np.ndarray:
    """Least-squares lag-1 rate [1/s] of each of ``paths`` drift realisations (``components`` each) of
    ``duration`` [s] on the grid ``dt``, drawn by the ``drift`` artefact (std 1) from ``seed``."""
    n = int(round(duration / dt)) + 1
    d = apply_chain([ArtefactSpec("drift", {"rate": rate, "std": 1.0})], np.zeros((n, paths * components)), dt,
                    seed, "spread").reshape(n, paths, components)
    phi = np.sum(d[1:] * d[:-1], axis=(0, 2)) / np.sum(d[:-1] ** 2, axis=(0, 2))
    return -np.log(phi) / dt


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--paths", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    print("| case | rate [1/s] | record | components | mean estimate | std | within 10 % | within 20 % "
          "| within 20 % after - 2 / (T m) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for c in CASES:
        for effect in c.effects.items:
            if effect.kind != "drift":
                continue
            study = _study(str(c.study))
            system = c.effects.apply(study.artefact_system(study.nominal))
            components = len(system.chain(effect.target).connections) if effect.place == "chain" else 1
            duration = c.duration or study.settings.t_end
            rate = float(effect.params["rate"])
            est = rate_estimates(rate, duration, study.settings.dt, components, args.paths, args.seed)
            error = np.abs(est / rate - 1)
            corrected = np.abs((est - 2 / (duration * components)) / rate - 1)
            print(f"| {c.system}/{c.name} | {rate:g} | {duration:g} s | {components} | {est.mean():.4f} | "
                  f"{est.std():.4f} ({est.std() / rate:.0%}) | {np.mean(error <= 0.10):.2f} | "
                  f"{np.mean(error <= 0.20):.2f} | {np.mean(corrected <= 0.20):.2f} |", flush=True)


if __name__ == "__main__":
    main()
