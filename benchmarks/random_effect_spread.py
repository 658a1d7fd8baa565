"""How well can one record determine a random effect's parameters? The spread of the estimates.

Run: ``python benchmarks/random_effect_spread.py [--realisations 1000] [--fits 200] [--workers 2] [--seed 1]``.

The diagnosis sees a drift or a signal loss through one record. Even an estimator that saw the realisation
itself, without measurement noise and without the model around it, would estimate the process from one
realisation. For each random-effect case of the suite (:data:`fmicpem.diagnosis.synthetic.CASES`: its
parameters, record length, dt, and the number of components of its chain), this script draws
``--realisations`` realisations with the project's own artefact, estimates the parameters of each as
:func:`~fmicpem.diagnosis.synthetic.realised_parameters` does (:func:`~fmicpem.diagnosis.synthetic.drift_estimate`,
:func:`~fmicpem.diagnosis.synthetic.loss_estimate`), and prints per parameter the mean, the spread, and how
often the estimate is within the issue's 10 % (noise-free) and 20 % (1 % noise) of the value that drew it.

For a drift it also fits ``--fits`` realisations (seeds as above) with the diagnosis's own likelihood
(:class:`fmicpem.diagnosis.drift.DriftLikelihood`, as ``drift_fits`` runs it) on the drawn path without and
with white noise of the suite's 1 % level (:data:`NOISE_RATIO`), and prints how often its reported 95 %
intervals hold the value that drew the realisation. The fits run on ``--workers`` processes; each realisation
has its own seed, so the numbers do not depend on the number of workers.
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from fmicpem.artefacts import ArtefactChain, ArtefactSpec
from fmicpem.diagnosis.drift import DriftLikelihood, drift_rate_bias
from fmicpem.diagnosis.synthetic import CASES, RANDOM_KINDS, drift_estimate, loss_estimate
from fmicpem.study import load_study

# The suite's 1 % measurement noise on the drift chain's logged channels, over the drift's std: oscillators
# 0.013 N against 0.1 N; active truncation 19 and 16 kN (the force readings' noise levels in a 1 % record,
# fmicpem.diagnosis.records.noise_level) against 20 kN. Also the noise level the fit is given when the path
# is drawn without noise (a noise-free record's level is the PSD floor of its logged signal, not zero).
NOISE_RATIO = {"oscillator": 0.13, "active_truncation": 0.87}


def _draw(spec: ArtefactSpec, n_steps: int, dt: float, components: int, seed: int) -> ArtefactChain:
    chain = ArtefactChain.from_specs([spec])
    chain.reset(dt, n_steps, seed, "spread", width=components)
    return chain


def estimates(spec: ArtefactSpec, n_steps: int, dt: float, components: int, realisations: int,
              seed: int) -> dict[str, np.ndarray]:
    """The ideal estimates of ``spec``'s parameters from each of ``realisations`` draws of ``n_steps`` steps
    (``components`` per draw for a drift), seeds ``seed``, ``seed + 1``, ...: {parameter: array}."""
    rows = []
    for r in range(realisations):
        chain = _draw(spec, n_steps, dt, components, seed + r)
        if spec.kind == "drift":
            rows.append(drift_estimate(chain.run(np.zeros((n_steps + 1, components))), dt))
        else:
            rows.append(loss_estimate(chain.blocks[0].events, n_steps, dt))
    return {name: np.array([row[name] for row in rows]) for name in rows[0]}


def drift_fit(spec: ArtefactSpec, n_steps: int, dt: float, components: int, noise: float, level: float,
              seed: int) -> np.ndarray:
    """The diagnosis's fit of one drift realisation (seed ``seed``) plus white noise of std ``noise`` (seed
    ``[seed, 1]``), told the noise level ``level`` (both in the drift's unit): rate, std, and their 95 %
    intervals (low, high) as reported, then the rate's small-sample bias that the reported rate is less."""
    path = _draw(spec, n_steps, dt, components, seed).run(np.zeros((n_steps + 1, components)))
    logged = path + noise * np.random.default_rng([seed, 1]).standard_normal(path.shape)
    unit = float(spec.params["std"])
    parts = [(logged[:, j] / unit, np.ones(len(logged), bool), (level / unit) ** 2) for j in range(components)]
    likelihood = DriftLikelihood(parts, np.ones(components), dt)
    values, interval = likelihood.reported(likelihood.fit()[0])
    bias = drift_rate_bias(likelihood.samples, dt)
    return np.concatenate([values * [1.0, unit], interval[0], interval[1] * unit, [bias]])


def _row(label: str, name: str, true: float, values: np.ndarray, covered: tuple[np.ndarray, ...] = ()) -> str:
    """A table row; ``covered``: whether each realisation's interval holds ``true`` (and without the bias
    correction, for a rate)."""
    error = np.abs(values / true - 1)
    cover = " ".join(f"{np.mean(c):.3f}" if i == 0 else f"({np.mean(c):.3f})" for i, c in enumerate(covered)) or "-"
    return (f"{label} | {name} | {true:g} | {values.mean():.4g} | {values.std():.3g} ({values.std() / true:.0%}) | "
            f"{np.mean(error <= 0.10):.2f} | {np.mean(error <= 0.20):.2f} | {cover} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--realisations", type=int, default=1000)
    parser.add_argument("--fits", type=int, default=200, help="drift realisations fitted as the diagnosis does")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    print("| case | record | components | estimator | parameter | true | mean estimate | std | within 10 % | "
          "within 20 % | 95 % interval holds it (uncorrected) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for c in CASES:
        for effect in c.effects.items:
            if effect.kind not in RANDOM_KINDS:
                continue
            study = load_study(c.study)
            components = 1  # a loss's events are shared by all components; a drift has one path per component
            if effect.kind == "drift" and effect.place == "chain":
                components = len(c.effects.apply(study.artefact_system(study.nominal)).chain(effect.target).connections)
            duration = c.duration or study.settings.t_end
            dt, n_steps, spec = study.settings.dt, int(round(duration / study.settings.dt)), effect.spec()
            head = f"| {c.system}/{c.name} | {duration:g} s | {components}"
            found = estimates(spec, n_steps, dt, components, args.realisations, args.seed)
            for name, values in found.items():
                print(_row(f"{head} | ideal (the path itself)", name, float(effect.params[name]), values), flush=True)
            if effect.kind != "drift" or args.fits <= 0:
                continue
            level = NOISE_RATIO[c.system] * float(effect.params["std"])
            for label, noise in (("fit, noise-free", 0.0), ("fit, 1 % noise", level)):
                with ProcessPoolExecutor(args.workers) as pool:
                    fits = np.array(list(pool.map(drift_fit, *zip(*[
                        (spec, n_steps, dt, components, noise, level, args.seed + r) for r in range(args.fits)]))))
                for i, name in enumerate(("rate", "std")):
                    true, low, high = float(effect.params[name]), fits[:, 2 + 2 * i], fits[:, 3 + 2 * i]
                    covered = [(low <= true) & (true <= high)]
                    if name == "rate":  # before the correction (a floored end is below the true rate either way)
                        covered.append((low + fits[:, 6] <= true) & (true <= high + fits[:, 6]))
                    print(_row(f"{head} | {label}", name, true, fits[:, i], tuple(covered)), flush=True)


if __name__ == "__main__":
    main()
