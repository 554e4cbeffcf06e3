"""`shakecli run` at the typer edge (CliRunner against shakecli.cli.app): every exit code, the
folder layout, JUnit XML, the index page of several cases, and atomic writes.

The cases are the paper case cut down (80 frequency points, 0.3 s steps, one 5 Hz sine of two
cycles), so one run takes about a second of simulation; PDFs are made only where a test needs one.
"""
from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from typer.testing import CliRunner

from shakecli.cli import app

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "cases" / "paper-14mpa.toml"

runner = CliRunner()


def small_case_text(criteria: str = 'thd_max = "50 %"\nattenuation_min = "1 dB"', name: str = "small",
                    description: str | None = None, extra=None) -> str:
    """The paper case with short tests, the given ``[criteria]`` and the paper's closed-form
    references only (the THD references name sine tests this case does not run)."""
    src = PAPER.read_text()
    src = re.sub(r"\[tests\.frequency\].*?\n(?=\[table\])", '''[tests.frequency]
f_min = "1 Hz"
f_max = "200 Hz"
points = 80

[tests.step]
amplitude = "1 mm"
duration = "0.3 s"

[[tests.sine]]
name = "sin_5hz"
amplitude = "1 mm"
frequency = "5 Hz"
cycles = 2
settle_cycles = 1

''', src, flags=re.S)
    src = re.sub(r"\[criteria\].*?\n(?=\[reference\])", f"[criteria]\n{criteria}\n\n", src, flags=re.S)
    src = re.sub(r"\nthd_sin_[^\n]*", "", src)
    src = re.sub(r'(?m)^name = "paper-14mpa"$', f'name = {json.dumps(name)}', src)
    if description is not None:
        src = re.sub(r'(?m)^description = ".*"$', f"description = {json.dumps(description)}", src)
    for old, new in (extra or {}).items():
        assert old in src, old
        src = src.replace(old, new)
    return src


def write_case(folder: Path, stem: str, **kw) -> Path:
    p = Path(folder) / f"{stem}.toml"
    p.write_text(small_case_text(**kw))
    return p


#: κ = −1 (MODEL.md §4: the valve body sees −y'', violently unstable) with a 100× armature
#: unbalance: the table runs away and leaves the cylinder stroke within 0.2 s
DIVERGING = {
    "coupling = 0.0 ": "coupling = -1.0 ",
    'armature_unbalance = "5e-5 kg*m"': 'armature_unbalance = "5e-3 kg*m"',
}


def run(*args):
    return runner.invoke(app, ["run", *[str(a) for a in args]])


def leftovers(out: Path):
    """Hidden partial / old folders that an interrupted write would leave behind."""
    return [p.name for p in Path(out).iterdir() if p.name.startswith(".")] if Path(out).exists() else []


# ----------------------------------------------------------------------------------------------
# exit codes
# ----------------------------------------------------------------------------------------------
def test_exit_0_all_criteria_pass(tmp_path):
    case = write_case(tmp_path, "good")
    out = tmp_path / "out"
    r = run(case, "--out", out, "--format", "json,csv")
    assert r.exit_code == 0, r.stderr
    folder = out / "good"
    doc = json.loads((folder / "results.json").read_text())
    assert doc["passed"] is True
    assert doc["criteria"] and all(c["passed"] for c in doc["criteria"])
    assert {p.name for p in folder.iterdir()} == {"results.json", "tables"}  # only the formats asked for
    csvs = {p.stem for p in (folder / "tables").glob("*.csv")}
    assert {"parameters", "derived", "frequency", "step", "sine", "reference", "criteria", "envelope"} <= csvs
    assert leftovers(out) == []
    assert r.stdout == ""  # human output goes to stderr only
    assert "PASS" in r.stderr


def test_exit_1_impossible_criterion_and_junit(tmp_path):
    case = write_case(tmp_path, "strict", criteria='thd_max = "0.001 %"\nattenuation_min = "1 dB"')
    out, junit = tmp_path / "out", tmp_path / "ci" / "junit.xml"
    r = run(case, "--out", out, "--format", "json", "--junit", junit)
    assert r.exit_code == 1, r.stderr
    doc = json.loads((out / "strict" / "results.json").read_text())
    assert doc["passed"] is False
    failed = {c["name"] for c in doc["criteria"] if not c["passed"]}
    assert failed == {"thd_max[sin_5hz.adaptive]"}

    root = ET.parse(junit).getroot()
    assert root.tag == "testsuites"
    suites = root.findall("testsuite")
    assert len(suites) == 1
    s = suites[0]
    cases = s.findall("testcase")
    # one test case per criterion and direction / sine test, plus the simulation check
    assert {c.get("name") for c in cases} == {c["name"] for c in doc["criteria"]} | {"simulation"}
    assert int(s.get("tests")) == len(cases) == len(doc["criteria"]) + 1
    assert int(s.get("failures")) == len(failed) == sum(c.find("failure") is not None for c in cases)
    assert int(s.get("errors")) == 0 == sum(c.find("error") is not None for c in cases)
    for c in cases:
        assert c.get("classname") == "shakecli.strict"
        f = c.find("failure")
        assert (f is not None) == (c.get("name") in failed)
        if f is not None:
            assert "0.001" in f.get("message") and "<=" in f.get("message")
    assert int(root.get("tests")) == int(s.get("tests"))
    assert int(root.get("failures")) == int(s.get("failures"))
    assert float(s.get("time")) >= 0


def test_exit_2_bad_case_nothing_simulated(tmp_path):
    good = write_case(tmp_path, "good")
    bad = tmp_path / "bad.toml"
    bad.write_text(small_case_text().replace('mass = "400 kg"', 'mass = "-400 kg"'))
    out, junit = tmp_path / "out", tmp_path / "junit.xml"
    r = run(good, bad, "--out", out, "--junit", junit)
    assert r.exit_code == 2
    assert "load.mass" in r.stderr and "bad.toml" in r.stderr
    assert "Traceback" not in r.stderr
    # validated before anything ran: no report of the good case either, no JUnit file
    assert not out.exists() or list(out.iterdir()) == []
    assert not junit.exists()
    assert "running" not in r.stderr


def test_exit_2_missing_case_file(tmp_path):
    r = run(tmp_path / "nope.toml", "--out", tmp_path / "out")
    assert r.exit_code == 2
    assert "nope.toml" in r.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("fmt", ["html,docx", "", "json;csv"])
def test_exit_2_bad_format(tmp_path, fmt):
    case = write_case(tmp_path, "good")
    r = run(case, "--out", tmp_path / "out", "--format", fmt)
    assert r.exit_code == 2
    assert "--format" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_exit_2_out_is_a_file(tmp_path):
    case = write_case(tmp_path, "good")
    (tmp_path / "out").write_text("not a folder")
    r = run(case, "--out", tmp_path / "out", "--format", "json")
    assert r.exit_code == 2
    assert "--out" in r.stderr


def test_exit_3_diverging_simulation(tmp_path):
    case = write_case(tmp_path, "wild", extra=DIVERGING)
    out, junit = tmp_path / "out", tmp_path / "junit.xml"
    r = run(case, "--out", out, "--format", "json,html", "--junit", junit)
    assert r.exit_code == 3, r.stderr
    doc = json.loads((out / "wild" / "results.json").read_text())
    sim = [w for w in doc["warnings"] if "the simulation" in w]
    # it really diverged, in every time-domain run: the table left the stroke or the state blew up
    assert len(sim) == 9  # 2 directions x 3 modes of step + 1 sine x 3 modes
    assert all(re.search(r"left the cylinder stroke|diverged", w) for w in sim)
    assert all(doc["step"][d][m]["rise_time_s"] is None for d in ("extend", "retract") for m in ("off", "fixed", "adaptive"))
    assert "error:" in r.stderr
    # the report is still written and says so
    html = (out / "wild" / "report.html").read_text()
    assert "FAIL" in html and "left the cylinder stroke" in html
    s = ET.parse(junit).getroot().find("testsuite")
    sim_case = [c for c in s.findall("testcase") if c.get("name") == "simulation"][0]
    assert sim_case.find("error") is not None
    assert int(s.get("errors")) == 1


def test_the_paper_unbalance_with_negative_coupling_does_not_diverge(tmp_path):
    """The exit-3 case needs the large unbalance: κ = −1 alone (paper m_a l_a) runs to the end,
    so the divergence above is physics of the coupling, not of the test's short durations."""
    case = write_case(tmp_path, "kappa", extra={"coupling = 0.0 ": "coupling = -1.0 "})
    r = run(case, "--out", tmp_path / "out", "--format", "json", "--quiet")
    assert r.exit_code in (0, 1), r.stderr
    doc = json.loads((tmp_path / "out" / "kappa" / "results.json").read_text())
    assert not [w for w in doc["warnings"] if "the simulation" in w]


# ----------------------------------------------------------------------------------------------
# several cases, quiet, atomic writes
# ----------------------------------------------------------------------------------------------
def test_several_cases_own_folders_index_and_worst_exit_code(tmp_path):
    a = write_case(tmp_path, "alpha", name="alpha case")
    b = write_case(tmp_path, "beta", name="beta case", criteria='thd_max = "0.001 %"')
    out, junit = tmp_path / "out", tmp_path / "junit.xml"
    r = run(a, b, "--out", out, "--format", "html,json", "--junit", junit, "--quiet")
    assert r.exit_code == 1  # the worst of 0 and 1
    assert r.stderr == ""  # --quiet
    for stem in ("alpha", "beta"):
        assert (out / stem / "report.html").is_file() and (out / stem / "results.json").is_file()
    index = (out / "index.html").read_text()
    assert 'href="alpha/report.html"' in index and 'href="beta/report.html"' in index
    assert "alpha case" in index and "beta case" in index
    assert index.count(">PASS<") == 1 and index.count(">FAIL<") == 1
    suites = ET.parse(junit).getroot().findall("testsuite")
    assert [s.get("name") for s in suites] == ["alpha case", "beta case"]
    assert [int(s.get("failures")) for s in suites] == [0, 1]
    assert leftovers(out) == []


def test_same_stem_twice_is_bad_input(tmp_path):
    (tmp_path / "x").mkdir()
    a = write_case(tmp_path, "same")
    b = write_case(tmp_path / "x", "same")
    r = run(a, b, "--out", tmp_path / "out", "--format", "json")
    assert r.exit_code == 2
    assert "stem" in r.stderr


def test_pdf_failure_leaves_no_half_report(tmp_path, monkeypatch):
    from shakecli.report import render

    case = write_case(tmp_path, "atomic")
    out = tmp_path / "out"
    # a finished folder from an earlier run must survive a failed rerun untouched
    r = run(case, "--out", out, "--format", "json", "--quiet")
    assert r.exit_code == 0
    before = (out / "atomic" / "results.json").read_bytes()
    assert sorted(p.name for p in (out / "atomic").iterdir()) == ["results.json"]

    calls = []

    def broken_pdf(html_text, path):
        calls.append(path)
        Path(path).write_bytes(b"%PDF-1.7 half a pdf")  # as if the writer died half way
        raise RuntimeError("WeasyPrint exploded")

    monkeypatch.setattr(render, "write_pdf", broken_pdf)
    r = run(case, "--out", out, "--format", "html,pdf,json,csv")
    assert calls, "the PDF writer was not called"
    assert r.exit_code == 3
    assert "WeasyPrint exploded" in r.stderr and "Traceback" not in r.stderr
    assert sorted(p.name for p in (out / "atomic").iterdir()) == ["results.json"]
    assert (out / "atomic" / "results.json").read_bytes() == before
    assert leftovers(out) == []

    # and without an earlier run there is no folder at all
    out2 = tmp_path / "out2"
    r = run(case, "--out", out2, "--format", "html,pdf")
    assert r.exit_code == 3
    assert not (out2 / "atomic").exists()
    assert leftovers(out2) == []


def test_progress_display_only_on_a_terminal(tmp_path, monkeypatch):
    """Under CliRunner stderr is not a terminal: the verdict line but no per-analysis progress;
    with a terminal, one line per analysis with its time."""
    import shakecli.cli_run as cli_run

    case = write_case(tmp_path, "prog")
    r = run(case, "--out", tmp_path / "o1", "--format", "json")
    assert r.exit_code == 0
    assert "running" in r.stderr and "PASS" in r.stderr
    assert not re.search(r"prog.*: setup \d", r.stderr)

    class TTY:
        def isatty(self):
            return True

    monkeypatch.setattr(cli_run, "sys", type("S", (), {"stderr": TTY()}))
    r = run(case, "--out", tmp_path / "o2", "--format", "json")
    assert r.exit_code == 0
    for step in ("setup", "step", "sine", "frequency", "report"):
        assert re.search(rf"small: {step} \d+\.\d\d s", r.stderr), (step, r.stderr)
    r = run(case, "--out", tmp_path / "o3", "--format", "json", "--quiet")
    assert r.exit_code == 0 and r.stderr == ""


def test_timings_file(tmp_path, monkeypatch):
    case = write_case(tmp_path, "timed")
    tfile = tmp_path / "t.json"
    monkeypatch.setenv("SHAKECLI_TIMINGS", str(tfile))
    r = run(case, "--out", tmp_path / "out", "--format", "html,json", "--quiet")
    assert r.exit_code == 0
    t = json.loads(tfile.read_text())["cases"]["timed"]
    for k in ("setup", "step", "sine", "frequency", "total", "report_plots", "report_html", "write_json"):
        assert t[k] >= 0, k
    assert "report_pdf" not in t  # no PDF asked for
    assert t["case_total"] >= t["total"]


def test_allowed_divergence_is_reported_but_does_not_exit_3(tmp_path):
    """``tests.allow_divergence = true``: the same diverging case is reported (warnings marked as
    allowed, the report written) and the criteria decide the exit code instead of 3."""
    extra = dict(DIVERGING)
    extra["[tests.frequency]\n"] = "[tests]\nallow_divergence = true\n\n[tests.frequency]\n"
    case = write_case(tmp_path, "wild_ok", extra=extra)
    out = tmp_path / "out"
    r = run(case, "--out", out, "--format", "json")
    assert r.exit_code in (0, 1), r.stderr
    doc = json.loads((out / "wild_ok" / "results.json").read_text())
    sim = [w for w in doc["warnings"] if "the simulation" in w]
    assert len(sim) == 9 and all(w.startswith("(allowed by tests.allow_divergence)") for w in sim)
