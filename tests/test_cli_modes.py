"""``fmicpem modes``: JSON output, Table 4.2 document up to date, one-line errors."""

import json
import subprocess
import sys
from pathlib import Path

from fmicpem.substructures.table_4_2 import compare, markdown

ROOT = Path(__file__).resolve().parents[1]


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "fmicpem.cli", *args], capture_output=True, text=True, cwd=ROOT)


def test_modes_prints_periods_as_json():
    """`fmicpem modes --elements 500 --set ...` prints the 500-element stiff weightless vertical periods,
    mode 1 equal to 4 L / c_t within 0.1 %."""
    out = _cli("modes", "--elements", "500", "--modes", "3", "--set", "youngs_modulus=8.513e10",
               "--set", "submerged_weight=0", "--set", "top_angle=0", "--set", "current_surface=0")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert len(data["periods_s"]) == 3
    assert abs(data["periods_s"][0] / (4 * 1934 / 157.48) - 1) < 1e-3


def test_bad_parameter_is_one_line_error_without_traceback():
    """An unknown parameter and an impossible tension are reported in one line, exit status 2."""
    for arg in ("bogus=1", "top_tension=1e4"):
        out = _cli("modes", "--set", arg)
        assert out.returncode == 2
        assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr
    assert "top_tension = 10000" in out.stderr


def test_table_4_2_document_matches_the_command():
    """docs/table_4_2.md holds exactly the table that `fmicpem modes --table-4-2` prints now."""
    document = [line for line in (ROOT / "docs" / "table_4_2.md").read_text().splitlines() if line.startswith("|")]
    assert document == markdown(compare()).splitlines()
