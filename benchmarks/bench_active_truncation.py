"""Benchmark of one active-truncation co-simulation (issue 5): Sigma_1 + Sigma_2, 80 elements each, dt = 10 ms.

Run: ``python benchmarks/bench_active_truncation.py [--alpha 0.8] [--stop-time 200]`` (one process, so one
core; about 30 s at T = 200 s). Cases, all with the study file's settings (Gauss-Seidel, Aitken relaxation,
extrapolated first iterate, eps_v = 1e-6 m/s, eps_f = 0.1 N) and excitation tau(t):

* the emulated system (identity chains removed);
* the signal-loss case of thesis Sec. 4.3.2, theta = (1 %, 0.1, 1 %, 0.1) (docs/active_truncation.md);
* the median sample of thesis Fig. 5.4, every Table 5.1 artefact active (the model-scale values of its
  caption converted to full scale: delays 2.6 and 1.3 ms become 20.1 and 10.1 ms). In the Table 5.1 system
  this sample diverges (docs/active_truncation_study.md); ``--variant force_filter`` runs the study files
  with the force low-pass, where it does not.

Reported per case: wall time of ``CoSimulation.run`` (FMU instantiation and static analysis included),
simulated seconds per wall-clock second (target: >= 20 for an artefact run at alpha = 0.8), mean passes
(iterations of Algorithm 1) per step, status.

``--monolithic`` adds issue 3's ratio: the emulated truncated run (with the study's linear first iterate and
with a cubic one, ``extrapolate = 3``) against one CableSegment of the whole line with 80 and with 160
elements (the latter has the truncated pair's element length) under the same excitation, each the best of
``--repeat`` runs (target: at most 3x).
"""

from __future__ import annotations

import argparse
import platform
import warnings

import fmpy

from fmicpem.examples.active_truncation import full_line_system
from fmicpem.examples.active_truncation import LAMBDA, load_truncation_study, signal_loss_theta
from fmicpem.scaling import to_full
from fmicpem.fmu import fmu_path
from fmicpem.master import CoSimulation, MasterSettings
from fmicpem.study import Study


def median_sample(study: Study) -> dict[str, float]:
    """theta of thesis Fig. 5.4 at full scale (gains -0.3 %, -3 %; biases -0.012 N, 0.28 N and noise standard
    deviations 0.040 N, 0.037 N at model scale; delays 2.6 ms, 1.3 ms; losses 7.5 %, 0.47 and 6.8 %, 0.17)."""
    dt = study.settings.dt
    return {"gain_fx": 0.997, "gain_fz": 0.97, "bias_fx": to_full(-0.012, "force", LAMBDA),
            "bias_fz": to_full(0.28, "force", LAMBDA), "noise_fx": to_full(0.040 ** 2, "force_squared", LAMBDA),
            "noise_fz": to_full(0.037 ** 2, "force_squared", LAMBDA), "delay_f": to_full(2.6e-3, "time", LAMBDA),
            "loss_probability_f": 0.075, "loss_rate_f": 0.47 / dt, "delay_v": to_full(1.3e-3, "time", LAMBDA),
            "loss_probability_v": 0.068, "loss_rate_v": 0.17 / dt}


def monolithic_ratios(study: Study, repeat: int) -> list[str]:
    """Table rows: best-of-``repeat`` wall times of the emulated truncated run (extrapolate 1 and 3) and of the
    full line in one CableSegment (80 and 160 elements), and the ratios."""
    def best(run) -> tuple[float, float]:
        results = [run() for _ in range(repeat)]
        return min(r.wall_time for r in results), results[0]["iterations"][1:].mean()

    fmu = str(fmu_path("CableSegment"))
    excitation = {name.replace("Sigma2.", "Line."): e for name, e in study.excitation.items()}
    lines = {}
    for elements in (80, 160):
        settings = MasterSettings(dt=study.settings.dt, t_end=study.settings.t_end,
                                  record=["Line.vx_top", "Line.vz_top", "Line.fx_bottom", "Line.fz_bottom"])
        lines[elements] = best(lambda: CoSimulation(full_line_system(fmu, elements), settings, excitation).run())[0]
    rows = ["| emulated run | wall [s] | passes per step | x full line (80 el.) | x full line (160 el.) |",
            "|---|---|---|---|---|"]
    for order in (1, 3):
        twin = study.with_settings(extrapolate=order)
        wall, passes = best(lambda: CoSimulation(twin.emulated_system(), twin.settings, dict(twin.excitation)).run())
        rows.append(f"| truncated, extrapolate = {order} | {wall:.2f} | {passes:.2f} | {wall / lines[80]:.2f} | "
                    f"{wall / lines[160]:.2f} |")
    rows += [f"| full line, {n} elements | {t:.2f} | 1 | | |" for n, t in lines.items()]
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--alpha", type=float, default=0.8, choices=(0.8, 0.5, 0.2))
    parser.add_argument("--stop-time", type=float, default=None, help="duration T [s] (default: the study's)")
    parser.add_argument("--variant", default="", choices=("", "force_filter"),
                        help="study-file variant (default: the Table 5.1 system)")
    parser.add_argument("--monolithic", action="store_true", help="also the ratio to one full-line CableSegment")
    parser.add_argument("--repeat", type=int, default=3, help="runs per case of --monolithic (best kept)")
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    study = load_truncation_study(args.alpha, args.stop_time, args.variant)
    t_end = study.settings.t_end
    print(f"# Active truncation benchmark, alpha = {args.alpha}{' ' + args.variant if args.variant else ''}, "
          f"T = {t_end:g} s "
          f"({platform.processor() or platform.machine()}, Python {platform.python_version()}, "
          f"fmpy {fmpy.__version__})\n")
    print("| run | wall time [s] | simulated s per wall s | mean passes per step | status |")
    print("|---|---|---|---|---|")
    runs = (("emulated system", study.emulated_result),
            ("signal loss, Sec. 4.3.2", lambda: study.run(signal_loss_theta(study))),
            ("all artefacts, Fig. 5.4 median sample", lambda: study.run(median_sample(study))))
    for label, run in runs:
        result = run()
        print(f"| {label} | {result.wall_time:.2f} | {t_end / result.wall_time:.1f} | "
              f"{result['iterations'][1:].mean():.2f} | {result.status} |")
    if args.monolithic:
        print("\n" + "\n".join(monolithic_ratios(study, args.repeat)))


if __name__ == "__main__":
    main()
