"""`shakecli validate`, `show` and `keys` on the shipped cases (README.md, "What it does"; docs/case-file.md)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from typer.testing import CliRunner

from shakecli.case import schema
from shakecli.cli import app

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = sorted((ROOT / "cases").glob("*.toml"))

#: the ``derived`` block: the paper's closed forms (docs/case-file.md, [reference]) and the hydraulic
#: frequency and damping of the linearised plant in each direction
DERIVED_KEYS = {"kc", "ctc_extend", "ctc_retract", "kce_extend", "kce_retract", "kh_extend", "kh_retract",
                "hydraulic_frequency_hz_extend", "hydraulic_frequency_hz_retract",
                "hydraulic_damping_extend", "hydraulic_damping_retract"}
#: added (README.md, "Additions to the original interface"): the model's static load pressure
#: F_ext / A_1 [Pa], weight included on a vertical table (zero on an unloaded horizontal one)
DERIVED_KEYS |= {"load_pressure_effective"}
#: added: the stiffness the model has at each direction's operating point (docs/model.md)
DERIVED_KEYS |= {"kh_model_extend", "kh_model_retract"}
SOURCES = {"given", "default", "derived", "paper", "inferred", "typical", "calibrated"}

runner = CliRunner()


def test_both_shipped_cases_exist():
    names = {p.name for p in SHIPPED}
    assert {"paper-14mpa.toml", "catalog-symmetric.toml", "vertical-catalog.toml"} <= names


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_validate_accepts_the_shipped_cases(path):
    result = runner.invoke(app, ["validate", str(path)])
    assert result.exit_code == 0, result.stderr
    # the per-file verdicts are what validate was asked for: stdout (README, output rules)
    assert result.stderr == ""
    assert result.stdout.strip() == f"{path}: ok"


def test_validate_accepts_several_files_at_once():
    result = runner.invoke(app, ["validate", *map(str, SHIPPED)])
    assert result.exit_code == 0
    assert result.stdout.count(": ok") == len(SHIPPED)


@pytest.fixture(scope="module")
def shown():
    out = {}
    for path in SHIPPED:
        result = runner.invoke(app, ["show", "--json", str(path)])
        assert result.exit_code == 0, result.stderr
        out[path.name] = (result, json.loads(result.stdout))  # stdout is JSON and nothing else
    return out


@pytest.mark.parametrize("name", [p.name for p in SHIPPED])
def test_show_json_has_derived_keys_and_sources(shown, name):
    result, doc = shown[name]
    assert result.stderr == ""  # --json: nothing else printed
    assert set(doc) == {"case", "parameters", "derived"}
    assert doc["case"]["file"].endswith(name) and len(doc["case"]["sha256"]) == 64
    assert set(doc["derived"]) == DERIVED_KEYS
    for k, v in doc["derived"].items():
        assert isinstance(v, float) and math.isfinite(v) and (v > 0 or k == "load_pressure_effective" and v >= 0), (k, v)
    params = {r["key"]: r for r in doc["parameters"]}
    assert set(params) == {k.path for k in schema.KEYS}
    for r in doc["parameters"]:
        assert r["source"] in SOURCES, r
        assert set(r) == {"key", "value", "unit", "source", "symbol", "meaning", "note"}
    kinds = {r["source"] for r in doc["parameters"]}
    assert {"given", "default", "derived", "inferred", "typical"} <= kinds
    for r in doc["parameters"]:
        if r["source"] in ("inferred", "typical", "calibrated", "paper"):
            assert r["note"].startswith(r["source"] + ":"), r


def test_show_json_paper_case_numbers(shown):
    _, doc = shown["paper-14mpa.toml"]
    d = doc["derived"]
    assert d["kc"] == pytest.approx(5.41e-13, rel=0.02)
    assert d["kh_extend"] == pytest.approx(4.88e7, rel=0.02)
    assert d["kh_retract"] == pytest.approx(4 * 8.2e8 * 2.86e-3 ** 2 / 4.1e-4, rel=1e-9)  # not the paper's 3e7
    assert 40 <= d["hydraulic_frequency_hz_extend"] <= 50
    assert 40 <= d["hydraulic_frequency_hz_retract"] <= 50
    params = {r["key"]: r for r in doc["parameters"]}
    assert params["operating.supply_pressure"] == {**params["operating.supply_pressure"], "value": 21e6, "unit": "Pa",
                                                   "source": "paper", "symbol": "p_s"}
    assert params["controller.kp"]["source"] == "calibrated"
    assert params["cylinder.area_ratio"]["source"] == "inferred"
    assert params["cylinder.chamber_volume_1"]["source"] == "derived"
    assert params["vibration.spring_tube_family"]["value"] == pytest.approx([1.65, 3.3, 6.6])


def test_show_json_vertical_case_shows_the_load_pressure_of_the_weight(shown):
    """cases/vertical-catalog.toml: p_L = (220 + 200) kg x 9.80665 m/s² / 2.1e-3 m² = 1.96133 MPa,
    though operating.load_pressure (the process load on top) is 0."""
    _, doc = shown["vertical-catalog.toml"]
    assert doc["derived"]["load_pressure_effective"] == pytest.approx(420 * 9.80665 / 2.1e-3, rel=1e-12)
    params = {r["key"]: r for r in doc["parameters"]}
    assert params["operating.load_pressure"]["value"] == 0.0
    assert params["table.orientation"]["value"] == "vertical" and params["table.orientation"]["source"] == "typical"
    assert params["load.payload_mass"]["value"] == 200.0 and params["load.payload_mass"]["unit"] == "kg"
    _, paper = shown["paper-14mpa.toml"]
    assert paper["derived"]["load_pressure_effective"] == pytest.approx(14e6, rel=1e-12)  # horizontal: as given


def test_show_json_catalog_case_numbers(shown):
    _, doc = shown["catalog-symmetric.toml"]
    d = doc["derived"]
    assert d["ctc_extend"] == d["ctc_retract"] == pytest.approx(2e-13)  # n = 1: C_ip + C_ep/2 both ways
    assert d["kh_extend"] == d["kh_retract"]
    assert d["hydraulic_frequency_hz_extend"] == pytest.approx(d["hydraulic_frequency_hz_retract"], rel=1e-9)
    params = {r["key"]: r for r in doc["parameters"]}
    assert params["valve.model"]["value"] == "catalog"
    assert params["valve.spool.area_gradient"]["source"] == "derived"
    assert params["valve.catalog.rated_flow"]["value"] == pytest.approx(63e-3 / 60)


def test_show_table_goes_to_stdout_in_full():
    path = ROOT / "cases" / "catalog-symmetric.toml"
    result = runner.invoke(app, ["show", str(path)])
    assert result.exit_code == 0, result.stderr
    assert result.stderr == ""
    # not a terminal: printed in full, no width cut, so whole keys and meanings are on one line
    for text in ("catalog-symmetric: resolved parameters, SI and engineering units", "source", "symbol", "typical",
                 "inferred", "derived", "default", "p_s", "beta_e", "76.3055", "2.1e+07 Pa", "21 MPa",
                 "operating.supply_pressure"):
        assert text in result.stdout, text
    assert "\x1b[" not in result.stdout  # no colour codes


def _show_on_a_terminal(monkeypatch, path, width):
    """``show`` as a terminal of ``width`` columns prints it (rich's own width handling)."""
    import sys

    from rich.console import Console

    import shakecli.cli.case as cli_case

    monkeypatch.setattr(cli_case, "data_console", lambda: Console(file=sys.stdout, width=width, color_system=None,
                                                                  highlight=False))
    result = runner.invoke(app, ["show", str(path)])
    assert result.exit_code == 0, result.stderr
    return result.stdout


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_show_on_a_100_column_terminal_cuts_no_key(monkeypatch, path):
    out = _show_on_a_terminal(monkeypatch, path, 100)
    lines = out.splitlines()
    assert max(map(len, lines)) <= 100
    assert "…" not in out  # nothing is cut with an ellipsis
    starts = {ln.split(" ", 1)[0] for ln in lines}
    assert {k.path for k in schema.KEYS} <= starts  # every key whole, at the start of its row
    sp = next(ln for ln in lines if ln.startswith("operating.supply_pressure "))
    si, unit, eng, eng_unit = sp.split()[1:5]  # SI, then engineering units beside it: 2.1e+07 Pa  21 MPa
    assert (unit, eng_unit) == ("Pa", "MPa") and float(si) == pytest.approx(float(eng) * 1e6, rel=1e-6)


def test_show_prints_si_without_float_noise(monkeypatch):
    """23.1 MPa computed as 1.1 x 21 MPa is 23100000.000000004 in binary; show prints 2.31e+07."""
    out = _show_on_a_terminal(monkeypatch, ROOT / "cases" / "paper-14mpa.toml", 200)
    row = next(ln for ln in out.splitlines() if ln.startswith("tests.valve.supply_pressures "))
    assert "[1.26e+07, 1.68e+07, 2.1e+07, 2.31e+07] Pa" in row and "[12.6, 16.8, 21, 23.1] MPa" in row
    assert "0000000" not in out
    for key, si, eng in [("valve.max_spool_stroke", "0.00035 m", "0.35 mm"), ("valve.pilot.null_gap", "4e-05 m", "40 µm"),
                         ("fluid.density", "850 kg/m³", None), ("valve.rated_current", "0.04 A", "40 mA")]:
        row = next(ln for ln in out.splitlines() if ln.startswith(key + " "))
        assert si in row, row
        if eng:
            assert eng in row, row


@pytest.mark.parametrize("x, text", [(2.1e7, "2.1e+07"), (23100000.000000004, "2.31e+07"), (850.0, "850"),
                                     (100000.0, "100000"), (1e6, "1e+06"), (0.00035, "0.00035"), (4e-5, "4e-05"),
                                     (0.1 + 0.2, "0.3"), (123456.789, "123456.789"), (-7.0, "-7"), (0.0, "0"),
                                     (5.41e-13, "5.41e-13"), (float("inf"), "inf")])
def test_short_number(x, text):
    from shakecli.cli.case import short_number

    assert short_number(x) == text


def test_keys_on_a_100_column_terminal_cuts_no_key(monkeypatch):
    import sys

    from rich.console import Console

    import shakecli.cli.case as cli_case

    monkeypatch.setattr(cli_case, "data_console", lambda: Console(file=sys.stdout, width=100, color_system=None,
                                                                  highlight=False))
    result = runner.invoke(app, ["keys"])
    assert result.exit_code == 0
    assert "…" not in result.stdout
    starts = {ln.split(" ", 1)[0] for ln in result.stdout.splitlines()}
    assert {k.path for k in schema.KEYS} <= starts


def test_keys_lists_every_key():
    result = runner.invoke(app, ["keys"])
    assert result.exit_code == 0
    assert result.stderr == ""
    assert "case-file keys" in result.stdout
    for text in ("required", "(derived)", "p_s", "beta_e", "K_c0", "x_v,max", "operating.supply_pressure",
                 "valve.torque_motor.armature_inertia"):
        assert text in result.stdout, text


def test_an_almost_empty_case_lists_every_missing_required_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("schema = 1\n")
    result = runner.invoke(app, ["validate", str(bad)])
    assert result.exit_code == 2
    lines = result.stderr.splitlines()
    assert all(ln.startswith(f"shakecli: error: {bad}: ") for ln in lines)
    missing = {ln.split(": ")[3] for ln in lines}
    assert {k.path for k in schema.KEYS if k.required and k.path != "schema"} <= missing


def test_counts_in_messages_agree_with_their_noun():
    """shakecli.cli.common.plural: "1 sample", "2 samples", "0 samples", "1 criterion", "3 criteria"."""
    from shakecli.cli.common import plural

    assert plural(1, "sample") == "1 sample"
    assert plural(2, "sample") == "2 samples"
    assert plural(0, "model evaluation") == "0 model evaluations"
    assert (plural(1, "criterion", "criteria"), plural(3, "criterion", "criteria")) == ("1 criterion", "3 criteria")
