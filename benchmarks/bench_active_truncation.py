"""Benchmark of one active-truncation co-simulation (issue 5): Sigma_1 + Sigma_2, 80 elements each, dt = 10 ms.

Run: ``python benchmarks/bench_active_truncation.py [--alpha 0.8] [--stop-time 200]`` (one process, so one
core; about 30 s at T = 200 s). Cases, all with the study file's settings (Gauss-Seidel, Aitken relaxation,
extrapolated first iterate, eps_v = 1e-6 m/s, eps_f = 0.1 N) and excitation tau(t):

* the emulated system (identity chains removed);
* the signal-loss case of thesis Sec. 4.3.2, theta = (1 %, 0.1, 1 %, 0.1) (docs/active_truncation.md);
* the median sample of thesis Fig. 5.4, every Table 5.1 artefact active (model-scale values of its caption
  converted to full scale; delays taken as full scale).

Reported per case: wall time of ``CoSimulation.run`` (FMU instantiation and static analysis included),
simulated seconds per wall-clock second (target: >= 20 for an artefact run at alpha = 0.8), mean passes
(iterations of Algorithm 1) per step, status.
"""

from __future__ import annotations

import argparse
import platform
import warnings

import fmpy

from fmicpem.examples.active_truncation import LAMBDA, load_truncation_study, signal_loss_theta
from fmicpem.scaling import to_full
from fmicpem.study import Study


def median_sample(study: Study) -> dict[str, float]:
    """theta of thesis Fig. 5.4 at full scale (gains -0.3 %, -3 %; biases -0.012 N, 0.28 N and noise standard
    deviations 0.040 N, 0.037 N at model scale; delays 2.6 ms, 1.3 ms; losses 7.5 %, 0.47 and 6.8 %, 0.17)."""
    dt = study.settings.dt
    return {"gain_fx": 0.997, "gain_fz": 0.97, "bias_fx": to_full(-0.012, "force", LAMBDA),
            "bias_fz": to_full(0.28, "force", LAMBDA), "noise_fx": to_full(0.040 ** 2, "force_squared", LAMBDA),
            "noise_fz": to_full(0.037 ** 2, "force_squared", LAMBDA), "delay_f": 2.6e-3, "loss_probability_f": 0.075,
            "loss_rate_f": 0.47 / dt, "delay_v": 1.3e-3, "loss_probability_v": 0.068, "loss_rate_v": 0.17 / dt}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--alpha", type=float, default=0.8, choices=(0.8, 0.5, 0.2))
    parser.add_argument("--stop-time", type=float, default=None, help="duration T [s] (default: the study's)")
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    study = load_truncation_study(args.alpha, args.stop_time)
    t_end = study.settings.t_end
    print(f"# Active truncation benchmark, alpha = {args.alpha}, T = {t_end:g} s "
          f"({platform.processor() or platform.machine()}, Python {platform.python_version()}, fmpy {fmpy.__version__})\n")
    print("| run | wall time [s] | simulated s per wall s | mean passes per step | status |")
    print("|---|---|---|---|---|")
    runs = (("emulated system", study.emulated_result),
            ("signal loss, Sec. 4.3.2", lambda: study.run(signal_loss_theta(study))),
            ("all artefacts, Fig. 5.4 median sample", lambda: study.run(median_sample(study))))
    for label, run in runs:
        result = run()
        print(f"| {label} | {result.wall_time:.2f} | {t_end / result.wall_time:.1f} | "
              f"{result['iterations'][1:].mean():.2f} | {result.status} |")


if __name__ == "__main__":
    main()
