"""Backward elimination after the forward search (:mod:`fmicpem.diagnosis.stepwise`): the close-call rule on
stub rows, then on the synthetic suite's short records a constant bias selected before a drift is pruned
(the drift's smoothed realisation follows the offset) and the two effects of ``delay_and_sensor_gain`` are
both kept."""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

from fmicpem.diagnosis.calibrate import Fit, Objective, calibrate
from fmicpem.diagnosis.candidates import library
from fmicpem.diagnosis.effects import Effects
from fmicpem.diagnosis.drift import drift_fits
from fmicpem.diagnosis.forward import ambiguities, statistics_row
from fmicpem.diagnosis.heldout import ClosedLoopGap, HeldOut, sample_lengths
from fmicpem.diagnosis.records import read_record
from fmicpem.diagnosis.replay import Replayer, error_scales
from fmicpem.diagnosis.report import write_report
from fmicpem.diagnosis.setup import read_setup
from fmicpem.diagnosis.closecall import choose, close_to_best
from fmicpem.diagnosis.stepwise import Backward, Trial
from fmicpem.diagnosis.synthetic import case
from fmicpem.fmu import build_all


def _row(delta_bic: float, held_out: float, n_parameters: int = 1) -> dict:
    return {"fit": SimpleNamespace(n_parameters=n_parameters), "delta_bic": delta_bic, "held_out": held_out}


def _trial(delta_bic: float, held_out: float) -> Trial:
    return Trial(0, [], _row(delta_bic, held_out))


def test_the_ambiguity_reason_names_what_separates_two_close_calls():
    """Stub signatures on the cut replay: a copy of the chosen effect's (correlation 1) with a held-out error
    far from it is separated by the closed loop; one with a tied held-out error is not separable by this
    excitation; an orthogonal one with a distinct held-out error was decided by the held-out error."""
    from fmicpem.diagnosis.effects import Effect

    signature = {"a": np.array([1.0, 2.0, 0.0]), "b": np.array([2.0, 4.0, 0.0]), "c": np.array([0.0, 0.0, 3.0])}
    objective = SimpleNamespace(residuals=lambda effects: sum((signature[e.kind] for e in effects.items),
                                                              np.zeros(3)))

    def row(kind: str, held_out: float) -> dict:
        fit = SimpleNamespace(effects=Effects([Effect(kind, "chain:x")]),
                              candidate=SimpleNamespace(label=f"{kind} at chain:x"))
        return {"fit": fit, "held_out": held_out, "delta_bic": -100.0}

    chosen = row("a", 0.5)
    reasons = [a["reason"] for a in ambiguities(chosen, [chosen, row("b", 0.9), row("b", 0.505), row("c", 0.9)],
                                                objective, Effects())]
    assert (reasons[0].startswith("the cut replay cannot separate them")
            and "held-out error does: 0.5 vs 0.9" in reasons[0])
    assert reasons[1].startswith("the excitation cannot separate them: their held-out errors are 0.5 vs 0.505")
    assert reasons[2].startswith("delta BIC") and "the held-out error decided" in reasons[2]


def test_close_call_rule_drops_what_does_not_pay_for_itself():
    """Within the BIC margin or a held-out tie, the held-out error decides; tied there, the set without the
    effect (fewer parameters) is kept."""
    assert not Backward.droppable(_trial(-50.0, 0.90))  # far better BIC, and the held-out error drops
    assert Backward.droppable(_trial(-50.0, 1.0))  # a better calibration fit that the held-out data do not see
    assert Backward.droppable(_trial(+8.0, 1.0))  # costs its parameters, held-out no better
    assert Backward.droppable(_trial(-5.0, 0.99))  # close, held-out tie: fewer parameters (without it) decide
    assert not Backward.droppable(_trial(+5.0, 0.90))  # close, but the held-out error clearly drops with it
    assert Backward.droppable(_trial(-5.0, 1.10))  # close, and the held-out error rises with it


def test_candidates_the_held_out_error_cannot_separate_are_a_close_call_won_by_the_simpler():
    """The thesis-scale case (active truncation, actuator delay at 1 % noise): a two-parameter second-order
    actuator beats the true delay by 516 in BIC on the calibration record, but their held-out errors agree
    within 0.3 %: a close call, won by the one-parameter delay (of the two one-parameter candidates, by the
    lower BIC). A held-out error 2.7 % better is not a tie: the two-parameter effect keeps it."""
    second, delay, lag = _row(-70892.4, 0.4629, 2), _row(-70375.7, 0.4617), _row(-69764.3, 0.4611)
    far = _row(-49908.1, 0.5672)
    close = close_to_best([second, delay, lag, far])
    assert close == [second, delay, lag]
    assert choose(close) is delay
    second, delay = _row(-196020.8, 0.0592, 2), _row(-182986.0, 0.0608)
    assert choose(close_to_best([second, delay])) is second


@pytest.fixture(scope="module")
def setting(tmp_path_factory):
    """Records of a suite case on 12 s, the engine's objective and held-out record, and a Backward."""
    build_all()

    def make(name: str):
        c = dataclasses.replace(case(name), duration=12.0, noise=0.01)
        cal, val = c.records(tmp_path_factory.mktemp(name))
        study = c.load_study()
        setup = read_setup(study)
        rep = Replayer(study, setup)
        read = lambda p: read_record(p, setup.channels, study.settings.dt, setup.time_column, rep.inputs)  # noqa: E731
        record, validation = read(cal), read(val)
        sc = error_scales(rep, record)
        objective = Objective(rep, record, sc)
        held = [HeldOut(rep, validation, sc, None)]
        lengths = sample_lengths(record, rep.compared, None)
        return objective, Backward(objective, held, statistics_row, lengths)

    return make


def _fit(kind: str, location: str, objective: Objective, fixed: Effects = Effects()) -> Fit:
    """The library's candidate of ``kind`` at ``location`` calibrated on top of ``fixed``."""
    (c,) = [c for c in library(objective.replayer, objective.record).candidates
            if (c.kind, c.location) == (kind, location)]
    return calibrate(c, objective, fixed)


def test_a_bias_selected_before_a_drift_is_pruned(setting):
    """sensor_drift (rate 0.2 1/s, std 0.1 N): the forward search's bias + drift is cut back to the drift,
    whose re-fitted std is within a factor 2 of the truth; the pruned bias is recorded with its reason."""
    objective, backward = setting("sensor_drift")
    bias = _fit("bias", "chain:sensor", objective)
    (drift,) = drift_fits(objective, bias.effects, ["chain:sensor"])
    kept, rows, pruned = backward.run([bias, drift])
    assert [f.candidate.label for f in kept] == ["drift at chain:sensor"], pruned
    assert [p["label"] for p in pruned] == ["bias at chain:sensor"] and "BIC" in pruned[0]["reason"]
    assert rows[0]["fit"] is kept[0] and 0.05 < kept[0].x[1] < 0.2


def test_two_genuine_effects_are_both_kept(setting):
    """delay_and_sensor_gain (15 ms, +5 %): neither effect is dropped, both ranked by their contribution."""
    objective, backward = setting("delay_and_sensor_gain")
    delay = _fit("delay", "chain:actuator", objective)
    gain = _fit("gain", "chain:sensor", objective, delay.effects)
    kept, rows, pruned = backward.run([delay, gain])
    assert pruned == [] and kept == [delay, gain]
    assert {r["fit"].candidate.label for r in rows} == {"delay at chain:actuator", "gain at chain:sensor"}
    assert rows[0]["delta_bic"] <= rows[1]["delta_bic"] < -10


def test_a_candidate_that_raises_the_closed_loop_gap_is_refused(setting):
    """Candidates are fitted on the cut replay; the chosen one must also lower the closed-loop gap (the
    active-truncation quantisation case chose a filter on an output whose cut replay wanders, and its
    closed-loop gap came out 115 times larger). On the actuator-delay record: a made-up candidate with the
    best cut-replay statistics that doubles a logged output is refused with both gaps, one whose closed-loop
    run fails is refused with the error, and the fitted true delay, which lowers the closed-loop gap, is
    chosen."""
    objective, _ = setting("actuator_delay")
    rep, record = objective.replayer, objective.record
    closed = ClosedLoopGap(rep, record, None)
    gap0 = closed.of(rep.closed_loop(record))
    delay = _fit("delay", "chain:actuator", objective)
    doubled = dataclasses.replace(delay, x=np.array([2.0]), candidate=dataclasses.replace(
        delay.candidate, kind="gain", location=f"output:{rep.compared[0]}", names=("factor",)))
    failing = dataclasses.replace(delay, x=np.array([-1.0]))  # a negative delay: the run cannot start
    rows = [dict(_row(-1000.0, 0.1), fit=doubled), dict(_row(-900.0, 0.1), fit=failing),
            dict(_row(-50.0, 0.5), fit=delay)]
    refused, messages = [], []
    chosen, close, gap = closed.confirm(rows, Effects(), gap0, refused, messages.append)
    assert chosen is rows[2] and close == [rows[2]] and gap < 0.5 * gap0
    assert [r["label"] for r in refused] == [f"gain at output:{rep.compared[0]}", "delay at chain:actuator"]
    assert refused[0]["gap_before"] == gap0 and refused[0]["gap_after"] > gap0
    assert "raises the closed-loop gap" in refused[0]["reason"]
    assert refused[1]["gap_after"] is None and "closed-loop run fails" in refused[1]["reason"]
    assert len(messages) == 2
    assert closed.confirm(rows[:2], Effects(), gap0, [], messages.append)[0] is None


def test_the_report_shows_the_forward_selection_and_why_an_effect_was_pruned(tmp_path):
    summary = {"verdict": "v", "significant": True, "forward": ["bias at chain:sensor", "drift at chain:sensor"],
               "pruned": [{"label": "bias at chain:sensor", "reason": "the set without it is preferred"}],
               "selected": [{"effect": "drift", "location": "chain:sensor", "rank": 1}]}
    page = write_report(summary, {}, tmp_path / "r.html").read_text()
    assert "Forward selection: bias at chain:sensor + drift at chain:sensor" in page
    assert "<li>bias at chain:sensor: the set without it is preferred</li>" in page
    assert "Forward selection" not in write_report(dict(summary, pruned=[]), {}, tmp_path / "s.html").read_text()
    refused = [{"label": "gain at output:x", "reason": "it raises the closed-loop gap from 0.1 to 0.2"}]
    page = write_report(dict(summary, refused=refused), {}, tmp_path / "t.html").read_text()
    assert "<li>gain at output:x: it raises the closed-loop gap from 0.1 to 0.2</li>" in page
