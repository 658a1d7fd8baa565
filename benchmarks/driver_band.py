"""Does feeding a chain a low-passed log bias its fit?

Run: ``python benchmarks/driver_band.py [--case actuator_second_order actuator_delay] [--cutoff 3.81 8]``
(about 15 s on one core).

On active truncation at 1 % noise the actuator chain is fed the denoised command log (its cut-off about
3.8 Hz; :meth:`fmicpem.diagnosis.replay.Replayer.chain_input`). This script isolates the filter from the
noise: for each case (:data:`fmicpem.diagnosis.synthetic.CASES`) it writes the noise-free calibration record,
feeds the actuator chain the logged command low-passed at each ``--cutoff`` (:func:`~fmicpem.diagnosis.records.
lowpass`, the denoising filter), and calibrates the true effect's candidate alone, its prediction compared
with the whole log as the diagnosis does. It prints the fitted values against the true ones.
"""

from __future__ import annotations

import argparse
import tempfile
import warnings

from fmicpem.diagnosis import synthetic
from fmicpem.diagnosis.calibrate import Objective, calibrate
from fmicpem.diagnosis.candidates import library
from fmicpem.diagnosis.records import lowpass, read_record
from fmicpem.diagnosis.replay import Replayer, error_scales
from fmicpem.diagnosis.setup import read_setup
from fmicpem.fmu import build_all
from fmicpem.study import load_study

CHAIN = "actuator"


def fitted(case: synthetic.SyntheticCase, path: str, cutoff: float) -> list[float]:
    """The true candidate calibrated alone with the chain fed its sent logs low-passed at ``cutoff`` Hz."""
    study = load_study(case.study)
    setup = read_setup(study)
    replayer = Replayer(study, setup)
    record = read_record(path, setup.channels, study.settings.dt, setup.time_column, replayer.inputs)
    for sent in replayer.chain_of(CHAIN).sent:  # as chain_input decides for a replay that wanders
        replayer.feed(record, sent, lowpass(record.signals[sent], record.dt, cutoff))
    (effect,) = case.effects.items
    (candidate,) = [c for c in library(replayer, record).candidates
                    if c.kind == effect.kind and c.location == f"chain:{CHAIN}"]
    return [float(v) for v in calibrate(candidate, Objective(replayer, record, error_scales(replayer, record))).x]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", nargs="+", default=["actuator_second_order", "actuator_delay"])
    parser.add_argument("--cutoff", nargs="+", type=float, default=[3.81, 8.0], help="Hz")
    args = parser.parse_args()
    for name in args.case:
        try:
            items = synthetic.case(name, "active_truncation").effects.items
        except KeyError as error:
            parser.error(str(error).strip('"'))
        if len(items) != 1 or items[0].location != f"chain:{CHAIN}":
            parser.error(f"--case {name}: not a single effect on chain:{CHAIN}")
    warnings.simplefilter("ignore")
    build_all()
    print("| case | true | cut-off [Hz] | fitted |")
    print("|---|---|---|---|")
    with tempfile.TemporaryDirectory() as folder:
        for name in args.case:
            case = synthetic.case(name, "active_truncation")
            (effect,) = case.effects.items
            study = load_study(case.study)
            path = str(synthetic.generate_record(study, case.effects, f"{folder}/{name}.csv", noise=0.0,
                                                 excitation=case.calibration.excitation(study), duration=case.duration))
            for cutoff in args.cutoff:
                fit = fitted(case, path, cutoff)
                print(f"| {name} | {', '.join(f'{v:g}' for v in effect.params.values())} | {cutoff:g} | "
                      f"{', '.join(f'{v:.6g}' for v in fit)} |", flush=True)


if __name__ == "__main__":
    main()
