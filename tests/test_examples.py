"""docs/examples/*.py run as a user would run them, and say what docs/api.md says they do."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ROOT

EXAMPLES = sorted((ROOT / "docs" / "examples").glob("*.py"))


def test_there_are_examples():
    assert {p.name for p in EXAMPLES} >= {"run_a_case.py", "change_a_value.py"}


def _run(path: Path, *args: str, cwd: Path) -> str:
    p = subprocess.run([sys.executable, str(path), *args], cwd=cwd, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "Traceback" not in p.stderr
    return p.stdout


def test_run_a_case(tmp_path):
    out = _run(ROOT / "docs" / "examples" / "run_a_case.py", str(tmp_path / "out"), cwd=tmp_path)
    assert "extend: attenuation at the resonance" in out and "sin_2pi_t: THD" in out
    doc = json.loads((tmp_path / "out" / "paper-14mpa" / "results.json").read_text())
    att = doc["frequency"]["retract"]["adaptive"]["attenuation_at_resonance_db"]
    assert f"retract: attenuation at the resonance {att:.1f} dB" in out
    assert (tmp_path / "out" / "paper-14mpa" / "tables" / "frequency.csv").exists()


def test_change_a_value(tmp_path):
    out = _run(ROOT / "docs" / "examples" / "change_a_value.py", cwd=tmp_path)
    lines = out.splitlines()
    # the derived bench pressure follows the supply pressure
    assert [ln.split(":")[0] for ln in lines[:3]] == ["p_s = 18 MPa", "p_s = 21 MPa", "p_s = 28 MPa"]
    assert "bench at 28 MPa" in lines[2]
    # a higher valve drop lowers the hydraulic damping (K_c and the flow forces)
    zetas = [float(ln.rsplit("damping", 1)[1]) for ln in lines[:3]]
    assert zetas[0] > zetas[1] > zetas[2]
    assert lines[3].startswith("refused: operating.supply_pressure")


def test_with_values_re_resolves(paper_case_path):
    import shakecli

    case = shakecli.load_case(paper_case_path)
    c2 = case.with_values({"operating.supply_pressure": "28 MPa"})
    assert c2.operating.supply_pressure == 28e6 and case.operating.supply_pressure == 21e6
    assert c2.tests.valve.supply_pressure == 28e6  # derived, follows
    from shakecli.errors import CaseError

    with pytest.raises(CaseError) as e:
        case.with_values({"load.mass": "-3 kg"})
    assert e.value.problems[0][1] == "load.mass"


def test_public_api_names():
    import shakecli

    assert set(dir(shakecli)) >= {"load_case", "run_case", "write_outputs", "run_sweep", "Case", "CaseResults"}
    assert callable(shakecli.write_outputs)
