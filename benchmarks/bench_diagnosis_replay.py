"""Cost of one evaluation of the diagnosis: a cut replay with one candidate effect, per kind of effect, and a
closed-loop run (issue 6's performance; what a calibration repeats 20-40 times per candidate).

Run: ``python benchmarks/bench_diagnosis_replay.py [--system oscillator|active_truncation] [--repeat N]``.

A calibration record of the suite's null case (:data:`fmicpem.diagnosis.synthetic.CASES`, 1 % noise) is made
in a temporary folder; then each row is timed over ``--repeat`` evaluations (best and mean): an effect on a
replayed chain (pure array code), one on a measured input and one on a physical parameter (both re-run an
FMU), and the closed loop (the whole co-simulation, iterated).
"""

from __future__ import annotations

import argparse
import tempfile
import time
import warnings
from pathlib import Path

from fmicpem.diagnosis.calibrate import Objective
from fmicpem.diagnosis.effects import Effect, Effects
from fmicpem.diagnosis.records import read_record
from fmicpem.diagnosis.replay import Replayer, scales
from fmicpem.diagnosis.setup import read_setup
from fmicpem.diagnosis.synthetic import case as synthetic_case
from fmicpem.fmu import build_all
from fmicpem.study import load_study

EFFECTS = {  # per system: (label, effect) rows; None is the closed-loop run
    "oscillator": [("delay on chain:actuator", Effect("delay", "chain:actuator", {"duration": 0.013})),
                   ("first_order on chain:actuator", Effect("first_order", "chain:actuator", {"time_constant": 0.013})),
                   ("gain on input:Sigma2.F", Effect("gain", "input:Sigma2.F", {"factor": 1.01})),
                   ("k of component:Sigma2", Effect("parameter", "component:Sigma2", {"k": 1.01})),
                   ("closed loop", None)],
    "active_truncation": [("delay on chain:actuator", Effect("delay", "chain:actuator", {"duration": 0.013})),
                          ("gain on chain:sensor", Effect("gain", "chain:sensor", {"factor": 0.99})),
                          ("drag_coefficient of component:Sigma2",
                           Effect("parameter", "component:Sigma2", {"drag_coefficient": 1.65})),
                          ("closed loop", None)],
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--system", choices=sorted(EFFECTS), default="oscillator")
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    build_all()
    case = synthetic_case("null", args.system)
    study = load_study(case.study)
    setup = read_setup(study)
    replayer = Replayer(study, setup)
    with tempfile.TemporaryDirectory() as folder:
        calibration, _ = case.records(Path(folder))
        record = read_record(calibration, setup.channels, study.settings.dt, inputs=replayer.inputs)
    objective = Objective(replayer, record, scales(record, replayer.compared))
    print(f"{args.system}: record of {record.duration:g} s at dt = {record.dt:g} s ({len(record.time)} samples), "
          f"best and mean of {args.repeat}")
    print(f"{'evaluation':40s} {'best [ms]':>10s} {'mean [ms]':>10s}")
    for label, effect in EFFECTS[args.system]:
        times = []
        for _ in range(args.repeat):
            start = time.perf_counter()
            if effect is None:
                replayer.closed_loop(record)
            else:
                objective.rss(Effects([effect]))
            times.append(time.perf_counter() - start)
        print(f"{label:40s} {1e3 * min(times):10.1f} {1e3 * sum(times) / len(times):10.1f}")


if __name__ == "__main__":
    main()
