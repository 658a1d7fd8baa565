"""What one random realisation of a withheld effect holds: a record carries one path of a drift and one
sequence of signal losses, whose own sampling error no estimator working on the record can remove."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from fmicpem.diagnosis.drift import drift_rate_bias
from fmicpem.diagnosis.loss import loss_parameters
from fmicpem.diagnosis.synthetic.cases import SyntheticCase
from fmicpem.diagnosis.synthetic.generator import record_realisation
from fmicpem.diagnosis.synthetic.scoring import true_keys

RANDOM_KINDS = ("drift", "signal_loss")
"""Artefacts whose effect on a record is one random realisation (:func:`realised_parameters`)."""


def realised_parameters(case: SyntheticCase) -> dict[tuple[str, str], dict[str, float]]:
    """What the realisation of each random effect of ``case`` in its calibration record holds, by effect key
    (:func:`score_case`): the maximum-likelihood estimates from the realisation itself, as if it had been
    logged without noise and without the model around it. They differ from the parameters that drew the
    realisation by the realisation's own sampling error (a record holds few correlation times of a drift,
    few events of a loss), which no estimator working on that record can remove; the diagnosis's error
    against them is what its estimator adds.

    - ``drift``: :func:`drift_estimate` of the drawn path (all components, as the ``drift`` artefact has
      one rate);
    - ``signal_loss``: :func:`loss_estimate` of the drawn events.

    The draws are those of the record (:func:`generate_record`: the realisation seed of ``case.seed``, the
    chain's name and the block's position), made here without running the model."""
    from fmicpem.artefacts import ArtefactChain

    out: dict[tuple[str, str], dict[str, float]] = {}
    if not any(effect.kind in RANDOM_KINDS for effect in case.effects.items):
        return out
    study = case.load_study()
    dt = study.settings.dt
    n_steps = dataclasses.replace(study.settings, t_end=float(case.duration or study.settings.t_end)).n_steps()
    system = case.effects.apply(study.artefact_system(study.nominal))
    for effect, key in zip(case.effects.items, true_keys(case)):
        if effect.kind not in RANDOM_KINDS:
            continue
        if effect.place in ("input", "output"):
            specs, name, width = [e.spec() for e in case.effects.at(effect.place, effect.target)], effect.location, 1
        else:
            chain = system.chain(effect.target)
            specs, name, width = list(chain.artefacts), chain.name, len(chain.connections)
        i = max(j for j, spec in enumerate(specs) if spec.kind == effect.kind)

        def run(blocks: list) -> ArtefactChain:
            chain = ArtefactChain.from_specs(blocks)
            chain.reset(dt, n_steps, record_realisation(case.seed), name, width=width)
            return chain

        if effect.kind == "drift":  # an additive block: its path is the difference its presence makes
            zeros = np.zeros((n_steps + 1, width))
            out[key] = drift_estimate(run(specs[:i + 1]).run(zeros) - (run(specs[:i]).run(zeros) if i else 0.0), dt)
        else:
            out[key] = loss_estimate(run(specs[:i + 1]).blocks[i].events, n_steps, dt)
    return out


def drift_estimate(d: np.ndarray, dt: float) -> dict[str, float]:
    """Rate [1/s] and std of a drift path ``d`` (samples x components, one rate for all) on the grid ``dt``:
    ``-ln(phi) / dt`` with phi the least-squares lag-1 coefficient, less its small-sample bias (as the
    diagnosis's: :func:`~fmicpem.diagnosis.drift.drift_rate_bias`), and the RMS of d."""
    phi = float(np.sum(d[1:] * d[:-1]) / np.sum(d[:-1] ** 2))
    return {"rate": -math.log(phi) / dt - drift_rate_bias(d.size, dt), "std": float(np.sqrt(np.mean(d ** 2)))}


def loss_estimate(events: Sequence[tuple[int, int]], n_steps: int, dt: float) -> dict[str, float]:
    """Probability per step and rate [1/s] of a signal-loss process from its ``events`` (start step, steps
    covered; :attr:`fmicpem.artefacts.blocks.SignalLoss.events`) in a run of ``n_steps``: losses / steps at
    which one could start, and ``-ln(1 - losses / covered steps) / dt`` (durations in whole steps,
    ``ceil(d / dt)``, are geometric; :func:`~fmicpem.diagnosis.loss.loss_parameters`); the rate is NaN
    without events."""
    if not events:
        return {"probability": 0.0, "rate": math.nan}
    covered = sum(m for _, m in events)
    return dict(zip(("probability", "rate"), loss_parameters(len(events), covered / len(events), n_steps, dt)))

