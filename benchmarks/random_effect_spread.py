"""How well can one record determine a random effect's parameters? The spread of the ideal estimates.

Run: ``python benchmarks/random_effect_spread.py [--realisations 1000] [--seed 1]``.

The diagnosis sees a drift or a signal loss through one record. Even an estimator that saw the realisation
itself, without measurement noise and without the model around it, would estimate the process from one
realisation. For each random-effect case of the suite (:data:`fmicpem.diagnosis.synthetic.CASES`: its
parameters, record length, dt, and the number of components of its chain), this script draws
``--realisations`` realisations with the project's own artefact, estimates the parameters of each as
:func:`~fmicpem.diagnosis.synthetic.realised_parameters` does (:func:`~fmicpem.diagnosis.synthetic.drift_estimate`,
:func:`~fmicpem.diagnosis.synthetic.loss_estimate`), and prints per parameter the mean, the spread, and how
often the estimate is within the issue's 10 % (noise-free) and 20 % (1 % noise) of the value that drew it.
"""

from __future__ import annotations

import argparse

import numpy as np

from fmicpem.artefacts import ArtefactChain, ArtefactSpec
from fmicpem.diagnosis.synthetic import CASES, RANDOM_KINDS, drift_estimate, loss_estimate
from fmicpem.study import load_study


def estimates(spec: ArtefactSpec, n_steps: int, dt: float, components: int, realisations: int,
              seed: int) -> dict[str, np.ndarray]:
    """The ideal estimates of ``spec``'s parameters from each of ``realisations`` draws of ``n_steps`` steps
    (``components`` per draw for a drift), seeds ``seed``, ``seed + 1``, ...: {parameter: array}."""
    rows = []
    for r in range(realisations):
        chain = ArtefactChain.from_specs([spec])
        chain.reset(dt, n_steps, seed + r, "spread", width=components)
        if spec.kind == "drift":
            rows.append(drift_estimate(chain.run(np.zeros((n_steps + 1, components))), dt))
        else:
            rows.append(loss_estimate(chain.blocks[0].events, n_steps, dt))
    return {name: np.array([row[name] for row in rows]) for name in rows[0]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--realisations", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    print("| case | parameter | true | record | components | mean estimate | std | within 10 % | within 20 % |")
    print("|---|---|---|---|---|---|---|---|---|")
    for c in CASES:
        for effect in c.effects.items:
            if effect.kind not in RANDOM_KINDS:
                continue
            study = load_study(c.study)
            components = 1  # a loss's events are shared by all components; a drift has one path per component
            if effect.kind == "drift" and effect.place == "chain":
                components = len(c.effects.apply(study.artefact_system(study.nominal)).chain(effect.target).connections)
            duration = c.duration or study.settings.t_end
            dt = study.settings.dt
            found = estimates(effect.spec(), int(round(duration / dt)), dt, components, args.realisations,
                              args.seed)
            for name, values in found.items():
                true = float(effect.params[name])
                error = np.abs(values / true - 1)
                print(f"| {c.system}/{c.name} | {name} | {true:g} | {duration:g} s | {components} | "
                      f"{values.mean():.4g} | {values.std():.3g} ({values.std() / true:.0%}) | "
                      f"{np.mean(error <= 0.10):.2f} | {np.mean(error <= 0.20):.2f} |", flush=True)


if __name__ == "__main__":
    main()
