"""The README's quick-start example command."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_example_command_prints_fidelity_and_writes_files(tmp_path):
    """`fmicpem example` (shortened to T = 10 s) co-simulates both systems, prints phi and writes the
    signals and the figure; over 10 s the worst-case artefacts of Fig. 3.6 already cost fidelity (phi < 2)."""
    out = subprocess.run([sys.executable, "-m", "fmicpem.cli", "example", "--stop-time", "10", "--out", str(tmp_path)],
                         capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert 0.5 < summary["phi"] < 2.0
    assert summary["status"] == ["ok", "ok"]
    for name in ("emulated.csv", "artefacts.csv", "oscillators.png"):
        assert (tmp_path / name).stat().st_size > 1000
