"""`shakecli analyze --kind frf` at the typer edge (CliRunner against shakecli.cli.app).

The log is made with ``scipy.signal.lsim`` through a known second-order system, so the answer is
known by construction (the approach of tests/test_frf.py): the estimate is compared with the
exact response of what lsim simulates (a first-order-hold discretisation, ``cont2discrete`` foh +
``freqz``), the resonance with the continuous system's ``f_n sqrt(1 - 2 zeta^2)``.
"""
from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET

import numpy as np
import pandas as pd
import pytest
import scipy.io as sio
from scipy import signal as ss
from typer.testing import CliRunner

from shakecli.cli import app

runner = CliRunner()

#: the system: w_n^2 / (s^2 + 2 zeta w_n s + w_n^2)
F_N = 40.0
WN = 2 * math.pi * F_N
ZETA = 0.2
FS = 2000.0
SYS = ss.lti([WN**2], [1.0, 2 * ZETA * WN, WN**2])
F_RES = F_N * math.sqrt(1 - 2 * ZETA**2)
#: output noise relative to the output RMS (a 14-bit converter's level)
SMALL_NOISE = 3e-5


def h_sampled(f, fs=FS):
    """The exact response of the sampled system lsim simulates (first-order hold)."""
    a, b, c, d = ss.tf2ss(SYS.num, SYS.den)
    ad, bd, cd, dd, _ = ss.cont2discrete((a, b, c, d), 1 / fs, method="foh")
    num, den = ss.ss2tf(ad, bd, cd, dd)
    _, h = ss.freqz(num[0], den, worN=np.asarray(f, dtype=float), fs=fs)
    return h


def lsim_log(seed, duration, fs=FS):
    rng = np.random.default_rng(seed)
    n = int(round(duration * fs))
    t = np.arange(n) / fs
    u = rng.standard_normal(n)
    _, y, _ = ss.lsim(SYS, u, t)
    return t, u, y + SMALL_NOISE * float(np.std(y)) * rng.standard_normal(n)


def _write_csv(path, header, columns):
    np.savetxt(path, np.column_stack(columns), delimiter=",", header=header, comments="", fmt="%.12g")
    return path


def _run(*args):
    return runner.invoke(app, [str(a) for a in args])


def _json(result):
    assert result.exit_code == 0, result.stderr
    return json.loads(result.stdout)


def _one_line_error(result):
    assert result.exit_code == 2, (result.exit_code, result.stdout, result.stderr)
    assert result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    return lines[0]


@pytest.fixture(scope="module")
def long_csv(tmp_path_factory):
    """60 s of seeded white noise through the system, as time, command, response."""
    d = tmp_path_factory.mktemp("frf")
    t, u, y = lsim_log(7, 60.0)
    return _write_csv(d / "log.csv", "time,command,response", [t, u, y])


@pytest.fixture(scope="module")
def long_run(long_csv, tmp_path_factory):
    out = tmp_path_factory.mktemp("frfout") / "result"
    res = _run("analyze", long_csv, "--kind", "frf", "--json", "--out", out)
    return _json(res), out


@pytest.fixture
def short_csv(tmp_path):
    t, u, y = lsim_log(3, 5.0)
    return _write_csv(tmp_path / "short.csv", "time,command,response", [t, u, y])


# ---------------------------------------------------------------------------------------------
# the estimate against the known system
# ---------------------------------------------------------------------------------------------
def test_frf_of_an_lsim_log_matches_the_sampled_system(long_run):
    doc, out = long_run
    tab = pd.read_csv(out / "frf.csv")
    assert list(tab.columns) == ["frequency_hz", "gain_db", "phase_deg", "coherence"]
    band = (tab.coherence > 0.95).to_numpy()
    assert np.count_nonzero(band) >= 0.99 * len(tab)  # nearly all of 0.12 Hz .. 1 kHz is coherent
    ratio = 10 ** (tab.gain_db.to_numpy() / 20) * np.exp(1j * np.radians(tab.phase_deg.to_numpy()))
    ratio = ratio / h_sampled(tab.frequency_hz.to_numpy())
    ddb, ddeg = 20 * np.log10(np.abs(ratio)), np.degrees(np.angle(ratio))
    assert np.max(np.abs(ddb[band])) < 0.2  # measured 0.05 dB
    assert np.max(np.abs(ddeg[band])) < 1.0  # measured 0.4 deg
    # the figures
    assert doc["resonance_hz"] == pytest.approx(F_RES, rel=0.02)  # measured 0.9 % high
    assert doc["bandwidth_90deg_hz"] == pytest.approx(F_N, rel=0.01)
    assert (doc["nperseg"], doc["noverlap"], doc["n_averages"]) == (16384, 8192, 13)
    assert doc["resolution_hz"] == pytest.approx(FS / 16384)
    assert doc["fs_hz"] == pytest.approx(FS)
    assert doc["min_coherence"] == 0.9 and doc["coherent_bins"] == len(tab)
    assert doc["coherent_from_hz"] == pytest.approx(FS / 16384) and doc["coherent_to_hz"] == pytest.approx(FS / 2)
    assert doc["log"] == {"file": str(doc["log"]["file"]), "time_column": "time", "input_column": "command",
                          "output_column": "response"}
    assert doc["options"]["window"] == "hann" and doc["options"]["min_coherence"] == 0.9


def test_a_mat_file_gives_the_same_figures_as_the_csv(long_csv, long_run, tmp_path):
    doc, _ = long_run
    data = np.loadtxt(long_csv, delimiter=",", skiprows=1)  # the very numbers of the CSV
    # in MATLAB's (alphabetical) order: the time variable is found by its name, not its place
    mat = tmp_path / "log.mat"
    sio.savemat(mat, {"command": data[:, 1], "response": data[:, 2], "time": data[:, 0]})
    mdoc = _json(_run("analyze", mat, "--kind", "frf", "--json"))
    for key in ("resonance_hz", "peak_db", "bandwidth_3db_hz", "bandwidth_90deg_hz", "coherent_from_hz",
                "coherent_to_hz", "coherent_bins", "n_averages", "nperseg", "resolution_hz"):
        assert mdoc[key] == pytest.approx(doc[key], rel=1e-12), key
    assert mdoc["log"]["time_column"] == "time" and mdoc["log"]["input_column"] == "command"


def test_the_table_is_printed_on_stdout(short_csv):
    res = _run("analyze", short_csv, "--kind", "frf", "--nperseg", "1024", "--overlap", "0.75")
    assert res.exit_code == 0, res.stderr
    for word in ("resonance", "Hz", "dB", "averages", "1024"):
        assert word in res.stdout
    assert "picked by its name" in res.stderr  # the input column chosen by name is said


def test_options_reach_the_estimate(short_csv):
    doc = _json(_run("analyze", short_csv, "--kind", "frf", "--nperseg", "1024", "--noverlap", "256",
                     "--window", "tukey,0.25", "--min-coherence", "0.99", "--input", "command",
                     "--output", "response", "--json"))
    assert (doc["nperseg"], doc["noverlap"]) == (1024, 256)
    assert doc["n_averages"] == (10000 - 256) // (1024 - 256)
    assert doc["options"]["window"] == ["tukey", 0.25] and doc["min_coherence"] == 0.99


# ---------------------------------------------------------------------------------------------
# bad input: exit 2, one line
# ---------------------------------------------------------------------------------------------
def test_a_non_uniform_time_column_exits_2(tmp_path):
    t, u, y = lsim_log(1, 2.0)
    t = t.copy()
    t[500:] += 0.2 / FS  # one step 20 % long
    p = _write_csv(tmp_path / "jitter.csv", "time,command,response", [t, u, y])
    line = _one_line_error(_run("analyze", p, "--kind", "frf", "--json"))
    assert str(p) in line and "column 'time'" in line and "not uniformly sampled" in line


@pytest.mark.parametrize("args", [["--input", "nope"], ["--output", "nope"]])
def test_an_unknown_column_exits_2_listing_the_columns(short_csv, args):
    line = _one_line_error(_run("analyze", short_csv, "--kind", "frf", *args))
    assert str(short_csv) in line and "'nope'" in line and "time, command, response" in line


def test_no_input_column_by_name_exits_2_listing_the_columns(tmp_path):
    t, u, y = lsim_log(1, 2.0)
    p = _write_csv(tmp_path / "names.csv", "time,a,b", [t, u, y])
    line = _one_line_error(_run("analyze", p, "--kind", "frf"))
    assert str(p) in line and "(time, a, b)" in line and "--input" in line


@pytest.mark.parametrize(
    "args,message",
    [
        (["--overlap", "0.5", "--noverlap", "10"], "--overlap: give --overlap (a fraction) or --noverlap"),
        (["--overlap", "1"], "--overlap: must be a fraction in [0, 1)"),
        (["--nperseg", "4"], "--nperseg: must be >= 8"),
        (["--nperseg", "1024", "--noverlap", "1024"], "--noverlap: must be below --nperseg"),
        (["--min-coherence", "2"], "--min-coherence: must be in [0, 1]"),
        (["--window", "nosuchwindow"], "--window"),
        (["--signal-column", "response"], "--signal-column: not valid with --kind frf; give --output"),
        (["--fundamental", "2"], "--fundamental: only valid with --kind sine"),
    ],
)
def test_bad_options_exit_2(short_csv, args, message):
    line = _one_line_error(_run("analyze", short_csv, "--kind", "frf", *args, "--json"))
    assert message in line


def test_frf_options_are_refused_with_other_kinds(short_csv):
    line = _one_line_error(_run("analyze", short_csv, "--kind", "sine", "--input", "command"))
    assert "--input: only valid with --kind frf" in line


# ---------------------------------------------------------------------------------------------
# --out
# ---------------------------------------------------------------------------------------------
def test_out_writes_the_table_and_a_bode_plot_with_units(long_run):
    _, out = long_run
    assert sorted(p.name for p in out.iterdir()) == [".shakecli-output", "frf.csv", "frf.svg"]
    root = ET.parse(out / "frf.svg").getroot()
    texts = {"".join(e.itertext()).strip() for e in root.iter() if e.tag.endswith("text")}
    for label in ("frequency [Hz]", "gain [dB]", "phase [deg]", "coherence [1]"):
        assert label in texts, (label, sorted(texts)[:20])
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]  # no temporary left


def test_out_replaces_only_its_own_folder(short_csv, tmp_path):
    out = tmp_path / "o"
    assert _run("analyze", short_csv, "--kind", "frf", "--out", out).exit_code == 0
    first = (out / "frf.svg").read_bytes()
    assert _run("analyze", short_csv, "--kind", "frf", "--out", out).exit_code == 0  # the rerun
    assert (out / "frf.svg").read_bytes() == first  # deterministic SVG
    (out / "notes.txt").write_text("mine")
    line = _one_line_error(_run("analyze", short_csv, "--kind", "frf", "--out", out))
    assert "notes.txt" in line and "refusing" in line
    user = tmp_path / "user"
    user.mkdir()
    line = _one_line_error(_run("analyze", short_csv, "--kind", "frf", "--out", user))
    assert "did not create" in line and not list(user.iterdir())
    assert _run("analyze", short_csv, "--kind", "frf", "--out", user, "--force").exit_code == 0
    assert (user / "frf.csv").is_file()


def test_bad_data_writes_nothing(tmp_path):
    p = _write_csv(tmp_path / "flat.csv", "time,command,response", [np.arange(2000) / FS, np.ones(2000), np.ones(2000)])
    out = tmp_path / "new" / "o"
    line = _one_line_error(_run("analyze", p, "--kind", "frf", "--out", out))
    assert str(p) in line and "constant" in line
    assert not (tmp_path / "new").exists()
