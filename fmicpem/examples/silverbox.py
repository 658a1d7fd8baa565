"""Sim-to-real gap diagnosis on real measured data: the Silverbox benchmark (an electronic circuit that
behaves as m y'' + d y' + k y + k3 y^3 = u; Wigren and Schoukens, ECC 2013).

The data file (``SNLS80mV.csv``: input voltage V1, output voltage V2, fs = 1e7 / 2^14 Hz) is not shipped;
give its path (default: ``$FMICPEM_SILVERBOX``, else ``../shared/data/silverbox/SNLS80mV.csv`` next to the
repository). What the example does, in ``OUT``:

1. removes the DC offsets and writes two records: ``estimation.csv`` (the first two multisine realisations
   after sample 40 000) and ``arrow.csv`` (the first 40 000 samples, a noise of growing amplitude that the
   benchmark holds out);
2. builds the nominal model: one Oscillator FMU (V1 is its force F, V2 its position x) that is *linear*
   (k3 = 0); its m, c, k are first guessed from the measured frequency response (resonance peak, static
   gain, 5 % damping) and then fitted on the estimation record by bounded least squares (the diagnosis's
   own calibration, :func:`fmicpem.diagnosis.calibrate.calibrate`);
3. runs ``fmicpem diagnose`` on the estimation record with the arrow as validation record. Its candidates
   are every artefact kind on the input and the output channel and every oscillator parameter (m, c, k, k3);
   it is not told which one to expect.

Run: ``python -m fmicpem.examples.silverbox [--data SNLS80mV.csv] --out silverbox_out``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import signal

from fmicpem.diagnosis.calibrate import Objective, calibrate
from fmicpem.diagnosis.candidates import Candidate
from fmicpem.diagnosis.engine import diagnose
from fmicpem.diagnosis.records import read_record
from fmicpem.diagnosis.replay import Replayer, scales
from fmicpem.diagnosis.setup import read_setup
from fmicpem.fmu import build_all, fmu_path
from fmicpem.study import load_study
from fmicpem.system import Component, System

FS = 1e7 / 2 ** 14  # sampling frequency [Hz]
ARROW = 40000  # samples of the held-out "arrow"
REALISATION = (131072 - ARROW) // 10  # samples per multisine realisation (transient + steady state)
DEFAULT_DATA = Path(__file__).resolve().parents[3] / "shared" / "data" / "silverbox" / "SNLS80mV.csv"

STUDY = """# Silverbox diagnosis (written by fmicpem.examples.silverbox): a linear oscillator model of the circuit.
system = "system.ssd"

[settings]
dt = {dt!r}
stop_time = {stop!r}
max_iterations = 1

[[theta]]  # required by the study format; the diagnosis does not use it
name = "k"
component = "osc"
parameter = "k"
distribution = {{ kind = "uniform", a = {k_lo!r}, b = {k_hi!r} }}
nominal = {k!r}

[[excitation]]  # replaced by the measured V1
input = "osc.F"
kind = "constant"
value = 0.0

[[qoi]]
name = "y"
signal = "osc.x"

[[indicator]]
name = "phi"
kind = "fidelity"
qoi = ["y"]

[reliability]
phi_adm = 1.0
eps_adm = 0.01

[diagnosis]
time = "time"
max_delay = {max_delay!r}
refit = ["osc.m", "osc.c", "osc.k"]  # fitted on the same data without any effect: re-tuned with each candidate

[diagnosis.channels]
V1 = "osc.F"  # input voltage: the force on the mass
V2 = "osc.x"  # output voltage: the position of the mass
{parameters}"""


def write_records(data: Path, out: Path) -> tuple[Path, Path]:
    """``estimation.csv`` and ``arrow.csv`` in ``out`` (DC offsets removed, time column [s])."""
    frame = pd.read_csv(data).iloc[:, :2]
    if list(frame.columns) != ["V1", "V2"] or len(frame) != 131072:
        raise ValueError(f"{data}: expected the Silverbox SNLS80mV.csv (columns V1, V2; 131072 rows)")
    frame = frame - frame.mean()
    paths = []
    for name, part in (("estimation", frame.iloc[ARROW:ARROW + 2 * REALISATION]), ("arrow", frame.iloc[:ARROW])):
        part = part.reset_index(drop=True)
        part.insert(0, "time", np.arange(len(part)) / FS)
        paths.append(out / f"{name}.csv")
        part.to_csv(paths[-1], index=False)
    return paths[0], paths[1]


def initial_guess(record: pd.DataFrame) -> dict[str, float]:
    """m, c, k of m y'' + c y' + k y = u from the measured frequency response H = S_uy / S_uu: k = 1 / |H|
    at low frequency, m = k / w0^2 at the resonance peak w0, c for 5 % damping."""
    u, y = record["V1"].to_numpy(), record["V2"].to_numpy()
    f, s_uy = signal.csd(u, y, fs=FS, nperseg=4096)
    _, s_uu = signal.welch(u, fs=FS, nperseg=4096)
    h = np.abs(s_uy / s_uu)
    band = (f > 1.0) & (s_uu > 1e-3 * s_uu.max())
    k = 1.0 / h[band][0]
    w0 = 2 * np.pi * f[band][np.argmax(h[band])]
    m = k / w0 ** 2
    return {"m": float(m), "c": float(2 * 0.05 * np.sqrt(k * m)), "k": float(k)}


def write_study(out: Path, params: dict[str, float]) -> Path:
    """system.ssd (one Oscillator FMU ``osc`` with ``params``, k3 = 0) and diagnose.toml in ``out``."""
    dt = 1 / FS
    params = {n: float(v) for n, v in params.items()}
    system = System("silverbox", [Component("osc", str(fmu_path("Oscillator")),
                                            {**params, "k3": 0.0, "max_internal_step": dt / 4})])
    system.write(out / "system.ssd")
    k = params["k"]
    # k3: the cubic term may reach the linear one at 10x the measured output's RMS (a few volts here)
    ranges = {"m": (0.5, 2.0), "c": (0.2, 5.0), "k": (0.5, 2.0)}
    entries = [f'\n[[diagnosis.parameter]]\nname = "osc.{n}"\nlower = {lo * params[n]!r}\nupper = {hi * params[n]!r}\n'
               for n, (lo, hi) in ranges.items()]
    entries.append(f'\n[[diagnosis.parameter]]\nname = "osc.k3"\nlower = {-100 * k!r}\nupper = {100 * k!r}\n')
    text = STUDY.format(dt=dt, stop=1000 * dt, k=k, k_lo=0.9 * k, k_hi=1.1 * k, max_delay=20 * dt,
                        parameters="".join(entries))
    path = out / "diagnose.toml"
    path.write_text(text)
    return path


def fit_linear(study_path: Path, record_path: Path, guess: dict[str, float]) -> dict[str, float]:
    """m, c, k of the linear model fitted on ``record_path`` (bounded least squares from ``guess``)."""
    study = load_study(study_path)
    setup = read_setup(study)
    replayer = Replayer(study, setup)
    record = read_record(record_path, setup.channels, study.settings.dt, setup.time_column, replayer.inputs)
    objective = Objective(replayer, record, scales(record, replayer.compared))
    names = ("m", "c", "k")
    x0 = tuple(guess[n] for n in names)
    candidate = Candidate("parameter", "component:osc", names, tuple(0.3 * v for v in x0),
                          tuple(3.0 * v for v in x0), x0, (x0,))
    fit = calibrate(candidate, objective)
    return dict(zip(names, map(float, fit.x)))


def run(data: Path, out: Path) -> dict:
    """Steps 1-3 of the module docstring; returns (and writes to ``out/silverbox.json``) the key numbers."""
    build_all()
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    estimation, arrow = write_records(data, out)
    guess = initial_guess(pd.read_csv(estimation))
    write_study(out, guess)
    linear = fit_linear(out / "diagnose.toml", estimation, guess)
    study = write_study(out, linear)
    fitted = time.perf_counter()
    summary = diagnose(study, estimation, [arrow], out=out / "diagnosis",
                       progress=lambda message: print(f"diagnose: {message}", flush=True))
    key = str(arrow)
    before = summary["gap_before_validation"][key]["osc.x"]["rms"]
    after = summary["gap_after"]["validation"][key]["osc.x"]["rms"] if summary["significant"] else before
    result = {"linear_model": linear, "initial_guess": guess, "verdict": summary["verdict"],
              "selected": [{"effect": c["effect"], "location": c["location"], "parameters": c["parameters"]}
                           for c in summary["selected"]],
              "arrow_rms_before_V": before, "arrow_rms_after_V": after, "arrow_rms_drop": 1 - after / before,
              "fit_seconds": fitted - started, "diagnosis_seconds": time.perf_counter() - fitted}
    (out / "silverbox.json").write_text(json.dumps(result, indent=2))
    return result


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path(os.environ.get("FMICPEM_SILVERBOX", DEFAULT_DATA)))
    parser.add_argument("--out", type=Path, default=Path("silverbox_out"))
    args = parser.parse_args(argv)
    if not args.data.is_file():
        parser.error(f"{args.data}: no Silverbox data file (give --data or set FMICPEM_SILVERBOX)")
    result = run(args.data, args.out)
    print(result["verdict"])
    print(f"held-out arrow: RMS error {1e3 * result['arrow_rms_before_V']:.2f} mV (linear model) -> "
          f"{1e3 * result['arrow_rms_after_V']:.2f} mV, a {100 * result['arrow_rms_drop']:.1f} % drop")


if __name__ == "__main__":
    main()
