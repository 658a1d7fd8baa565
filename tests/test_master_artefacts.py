"""Artefact chains inside Algorithm 1: rolled back with the FMUs at every pass, random realisations fixed by
(seed, chain, step) and never by the iterations, results bitwise reproducible in any process."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fmicpem.artefacts import ArtefactChain, ArtefactSpec
from fmicpem.fmu import fmu_path
from fmicpem.master import CoSimulation, MasterSettings
from fmicpem.system.model import Component, System

SENSOR, ACTUATOR = "Sigma2.f_left->Sigma1.F", "Sigma1.v->Sigma2.v_left"
DT, T_END = 1e-3, 1.0


def noisy_pair(sensor: list[ArtefactSpec], actuator: list[ArtefactSpec], tol: float = 1e-13) -> System:
    """Thesis Sec. 3.3 oscillators with the given chains on the force sensor and the velocity actuator."""
    path = str(fmu_path("Oscillator"))
    system = System("pair", [Component("Sigma1", path), Component("Sigma2", path)], abs_tol=tol, rel_tol=0.0)
    system.connect("Sigma2.f_left", "Sigma1.F")
    system.connect("Sigma1.v", "Sigma2.v_left")
    system.add_chain("sensor", [SENSOR], sensor)
    system.add_chain("actuator", [ACTUATOR], actuator)
    return system


NOISE = [ArtefactSpec("noise", {"variance": 1e-4})]
LOSS = [ArtefactSpec("signal_loss", {"probability": 0.02, "rate": 20.0})]
DYNAMIC = ([*NOISE, ArtefactSpec("first_order", {"time_constant": 0.005})],
           [*LOSS, ArtefactSpec("gain", {"factor": 0.99})])


def run(system: System, **kw) -> pd.DataFrame:
    settings = MasterSettings(**{"dt": DT, "t_end": T_END, "order": ["Sigma2", "Sigma1"], "seed": 11, **kw})
    result = CoSimulation(system, settings, {"Sigma2.F": np.sin}).run()
    assert result.status == "ok", result.message
    return result.data


def offline(specs: list[ArtefactSpec], name: str, sent: np.ndarray, seed: int = 11) -> np.ndarray:
    """The chain applied once, step by step, to a recorded sent signal (no iteration, no rollback)."""
    chain = ArtefactChain.from_specs(specs)
    chain.reset(DT, len(sent) - 1, seed, name, width=1)
    return np.array([chain.step(k, np.array([y]))[0] for k, y in enumerate(sent)])


def test_same_seed_gives_a_bitwise_identical_dataframe_and_another_seed_does_not():
    a, b = run(noisy_pair(*DYNAMIC)), run(noisy_pair(*DYNAMIC))
    pd.testing.assert_frame_equal(a, b, check_exact=True)
    c = run(noisy_pair(*DYNAMIC), seed=12)
    assert not np.array_equal(a["Sigma1.F"], c["Sigma1.F"])


def test_chains_are_rolled_back_with_the_fmus_at_every_pass():
    """Noise, first-order lag, signal loss and gain, iterated (several passes per step): the received signals
    are bitwise the chain applied once to the final sent signals. A pass that was not rolled back (chain or
    FMU) would leave a trace."""
    data = run(noisy_pair(*DYNAMIC))
    assert data["iterations"][1:].mean() > 2.5
    assert np.array_equal(data["Sigma1.F"], offline(DYNAMIC[0], "sensor", data["Sigma2.f_left"].to_numpy()))
    assert np.array_equal(data["Sigma2.v_left"], offline(DYNAMIC[1], "actuator", data["Sigma1.v"].to_numpy()))


@pytest.mark.parametrize("kw", [{}, {"max_iterations": 2}, {"tol": 1e-6}], ids=["converged", "capped", "loose"])
def test_noise_and_signal_loss_do_not_depend_on_the_iterations(kw):
    """The noise sample and the signal-loss events of a step are those of (seed, chain, step): the same in a
    run that converges tightly, one capped at 2 passes and one with a loose tolerance (different iteration
    counts, slightly different signals)."""
    system = noisy_pair(NOISE, LOSS, kw.get("tol", 1e-13))
    data = run(system, **{k: v for k, v in kw.items() if k != "tol"})
    drawn = offline(NOISE, "sensor", np.zeros(len(data)))
    u, y = data["Sigma1.F"].to_numpy(), data["Sigma2.f_left"].to_numpy()
    assert np.all(np.abs((u - y) - drawn) <= 4 * np.finfo(float).eps * np.max(np.abs(u)))
    reference = ArtefactChain.from_specs(LOSS)
    reference.reset(DT, len(data) - 1, 11, "actuator", width=1)
    frozen = {k + i for k, n in reference.blocks[0].events for i in range(n)}
    assert frozen, "the test needs signal losses"
    received, sent = data["Sigma2.v_left"].to_numpy(), data["Sigma1.v"].to_numpy()
    for k in range(1, len(data)):
        assert received[k] == (received[k - 1] if k in frozen else sent[k]), k


def test_results_are_identical_in_another_process():
    """A fresh interpreter with another hash seed computes the same bytes (no dependence on process state)."""
    code = ("import hashlib, numpy as np, sys; sys.path.insert(0, sys.argv[1]); import test_master_artefacts as t; "
            "d = t.run(t.noisy_pair(*t.DYNAMIC)); print(hashlib.sha256(d.to_numpy(dtype=float).tobytes()).hexdigest())")
    here = run(noisy_pair(*DYNAMIC))
    env = {**os.environ, "PYTHONHASHSEED": "12345"}
    out = subprocess.run([sys.executable, "-c", code, str(Path(__file__).parent)], capture_output=True, text=True,
                         env=env, check=True, timeout=120)
    assert out.stdout.strip() == hashlib.sha256(here.to_numpy(dtype=float).tobytes()).hexdigest()
