"""`shakecli validate`, `show` and `keys` on the shipped cases (README.md, "What it does"; docs/case-file.md)."""
from __future__ import annotations

import json
import math
import re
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


# ------------------------------------------------------------------------------------------
# issue 20: what a case file is and what it names (items 4, 5, 7, 11, 19, 20)
# ------------------------------------------------------------------------------------------
PAPER = ROOT / "cases" / "paper-14mpa.toml"


def _refused(args, *phrases):
    """``shakecli ARGS`` exits 2 with one-line messages holding every phrase, no traceback."""
    result = runner.invoke(app, args)
    err = result.stderr
    assert result.exit_code == 2, (args, result.exit_code, result.output, err)
    assert "Traceback" not in err and "internal error" not in err, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert lines and all(ln.startswith("shakecli: error: ") for ln in lines), lines
    for phrase in phrases:
        assert any(phrase in ln for ln in lines), (phrase, lines)
    return result


def _out_args(command, tmp_path):
    if command == "run":
        return ["--out", str(tmp_path / "out")]
    if command == "sweep":
        return ["--vary", "controller.kp=0.5:0.6:2", "--out", str(tmp_path / "out")]
    return []


@pytest.mark.parametrize("command", ["validate", "show", "run", "sweep"])
def test_a_fifo_as_the_case_file_is_refused_without_blocking(tmp_path, command):
    import os

    fifo = tmp_path / "case.toml"
    os.mkfifo(fifo)
    args = [command, str(fifo)] + _out_args(command, tmp_path)
    _refused(args, str(fifo), "FIFO", "not a regular file")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("command", ["validate", "show", "run", "sweep"])
def test_dev_zero_as_the_case_file_is_refused_without_reading_it(tmp_path, command):
    args = [command, "/dev/zero"] + _out_args(command, tmp_path)
    _refused(args, "/dev/zero", "character device", "not a regular file")


def test_a_case_file_over_10_mb_is_refused(tmp_path):
    from shakecli.case.case import MAX_CASE_BYTES

    big = tmp_path / "big.toml"
    big.write_bytes(PAPER.read_bytes() + b"#" * (11_000_000 - PAPER.stat().st_size) + b"\n")
    assert big.stat().st_size > MAX_CASE_BYTES == 10_000_000
    _refused(["validate", str(big)], str(big), "larger than the limit of 10 MB")


def test_read_limited_refuses_an_endless_file_whose_size_stat_does_not_tell():
    from shakecli.case.case import read_limited

    with pytest.raises(ValueError, match="larger than the limit"):  # /proc/self/maps: st_size 0, some kB
        read_limited("/proc/self/maps", 10, "case file")


def _paper_with_env(tmp_path, file_line: str) -> Path:
    text = PAPER.read_text(encoding="utf-8")
    start, end = text.index("[[vibration.environment]]"), text.index("[tests.frequency]")
    case = tmp_path / "env.toml"
    case.write_text(text[:start] + f'[[vibration.environment]]\nkind = "csv"\n{file_line}\n\n' + text[end:],
                    encoding="utf-8")
    return case


@pytest.mark.parametrize("file,phrase", [("/etc/passwd", "cannot read as CSV"),
                                         ("/proc/self/mem", "Input/output error (EIO)"),
                                         ("nan.csv", "not a finite number ('nan')"),
                                         ("/dev/zero", "not a regular file")])
def test_a_bad_environment_file_is_refused_by_validate_naming_the_key(tmp_path, file, phrase):
    import os

    if file.startswith("/") and not os.path.exists(file):
        pytest.skip(f"no {file} here")
    (tmp_path / "nan.csv").write_text("time,accel\n" + "".join(f"{i * 0.001:g},{'nan' if i == 5 else 0.1}\n"
                                                               for i in range(100)), encoding="utf-8")
    case = _paper_with_env(tmp_path, f'file = "{file}"')
    _refused(["validate", str(case)], "vibration.environment[0].file", phrase)
    result = _refused(["run", str(case), "--out", str(tmp_path / "out")], "vibration.environment[0].file", phrase)
    assert "running" not in result.stderr and not (tmp_path / "out").exists()


def test_a_bad_measured_log_is_refused_by_validate_naming_the_key(tmp_path):
    (tmp_path / "step.csv").write_text("time,response\n" + "".join(f"{i * 0.001:g},{'nan' if i == 7 else 1e-4}\n"
                                                                   for i in range(100)), encoding="utf-8")
    case = tmp_path / "m.toml"
    case.write_text(PAPER.read_text(encoding="utf-8") + '\n[[measured]]\nkind = "step"\nfile = "step.csv"\n',
                    encoding="utf-8")
    _refused(["validate", str(case)], "measured[0].file", "not a finite number")


def test_a_case_stem_too_long_for_the_temporary_folder_is_refused_before_running(tmp_path):
    case = tmp_path / ("a" * 245 + ".toml")
    case.write_bytes(PAPER.read_bytes())
    out = tmp_path / "out"
    result = _refused(["run", str(case), "--out", str(out)], "--out", "too long", ".valve-partial-")
    assert "running" not in result.stderr and not out.exists()


def test_the_longest_stem_the_temporary_folder_allows_passes_the_check(tmp_path):
    from shakecli import outdir

    longest = 255 - len(outdir.longest_temporary_name(""))
    outdir.check_target(tmp_path / ("a" * longest), "run", False)
    with pytest.raises(Exception, match="too long"):
        outdir.check_target(tmp_path / ("a" * (longest + 1)), "run", False)


def test_a_latin1_case_file_is_refused_naming_the_byte_and_line(tmp_path):
    case = tmp_path / "latin1.toml"
    text = PAPER.read_text(encoding="utf-8")
    line = text[:text.index("[operating]")].count("\n") + 1
    case.write_bytes(text.replace("[operating]", '[operating]\n# 10 \xb5m', 1).encode("latin-1", errors="replace"))
    _refused(["validate", str(case)], "operating", f"not UTF-8 (byte 0xb5 at line {line + 1}); re-save as UTF-8")


@pytest.mark.parametrize("name", ["bad\x00name", "bad\nname", "bad\x1b[31mname", "tab\tname", "c1\x85name"])
def test_control_characters_in_the_case_name_are_refused(tmp_path, name):
    case = tmp_path / "ctl.toml"
    text = PAPER.read_text(encoding="utf-8")
    case.write_text(re.sub(r'(?m)^name = ".*"', lambda _m: f"name = {json.dumps(name)}", text, count=1),
                    encoding="utf-8")
    _refused(["validate", str(case)], "case.name", "control character")
