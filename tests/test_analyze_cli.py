"""`shakecli analyze` at the typer edge (CliRunner against shakecli.cli.app).

The numbers must be those of the library calls on the same data; bad input exits 2 with one
line naming the file or the option; with --json stdout holds only the JSON.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import signal as ss
from typer.testing import CliRunner

from shakecli import metrics as m
from shakecli.cli import app

runner = CliRunner()


def _run(*args):
    return runner.invoke(app, [str(a) for a in args])


def _write(path, header, columns, fmt="%.9g"):
    np.savetxt(path, np.column_stack(columns), delimiter=",", header=header, comments="", fmt=fmt)
    return path


@pytest.fixture
def sine_csv(tmp_path):
    fs, f1 = 1000.0, 2.0
    t = np.arange(5000) / fs
    w = 2 * np.pi * f1
    x = 1e-3 * (np.sin(w * t - 0.2) + 0.1 * np.sin(3 * w * t) + 0.05 * np.sin(5 * w * t)) + 2e-4
    cmd = 1.25e-3 * np.sin(w * t)
    return _write(tmp_path / "sine.csv", "time,disp,cmd", [t, x, cmd], fmt="%.12g")


@pytest.fixture
def step_csv(tmp_path):
    t = np.arange(0.0, 60.0, 0.01)
    _, y = ss.step(([1, 5, 5], [1, 1.65, 5, 6.5, 2]), T=t)
    cmd = np.full_like(t, 2.5)
    return _write(tmp_path / "step.csv", "t,y,r", [t, y, cmd], fmt="%.12g")


def _json(result):
    assert result.exit_code == 0, result.stderr
    return json.loads(result.stdout)  # fails unless stdout is exactly one JSON document


def test_sine_json_matches_library(sine_csv):
    res = _run("analyze", sine_csv, "--kind", "sine", "--fundamental", "2", "--reference-column", "cmd", "--json")
    out = _json(res)
    assert list(out) == list(m.SINE_KEYS)
    t, (y, r), _, _ = m.read_measured_columns(sine_csv, ["cmd"], signal_col="disp")
    lib = m.sine_metrics(t, y, 2.0, reference=r)
    assert out["thd_percent"] == pytest.approx(lib.thd_percent, rel=1e-12)
    assert out["thd_percent"] == pytest.approx(100 * math.hypot(0.1, 0.05), abs=0.01)
    assert out["distortion_percent"] == pytest.approx(lib.distortion_percent, rel=1e-12)
    assert out["amplitude_ratio"] == pytest.approx(0.8, rel=1e-6)
    assert out["phase_lag_deg"] == pytest.approx(math.degrees(0.2), abs=1e-4)
    # displacement -> acceleration: harmonics weighted by k^2: sqrt((9*0.1)^2 + (25*0.05)^2)
    assert out["distortion_accel_percent"] == pytest.approx(100 * math.hypot(0.9, 1.25), abs=0.01)
    assert out["distortion_accel_percent"] == pytest.approx(m.acceleration_distortion(t, y, 2.0), rel=1e-12)
    assert out["notch_frequency_hz"] is None


def test_sine_json_has_the_matlab_parity_thd(tmp_path):
    """``thd_matlab_percent`` counts harmonics 2..6 only (MATLAB ``thd`` default), ``thd_percent``
    every harmonic to 500 Hz: a 7th harmonic of 3 % is in the latter only."""
    fs, f1 = 1000.0, 2.0
    t = np.arange(5000) / fs
    w = 2 * np.pi * f1
    x = np.sin(w * t) + 0.1 * np.sin(3 * w * t) + 0.03 * np.sin(7 * w * t)
    p = _write(tmp_path / "h7.csv", "t,x", [t, x], fmt="%.15g")
    out = _json(_run("analyze", p, "--kind", "sine", "--fundamental", "2", "--json"))
    assert out["thd_matlab_percent"] == pytest.approx(10.0, abs=1e-6)
    assert out["thd_percent"] == pytest.approx(100 * math.hypot(0.1, 0.03), abs=1e-6)
    t_, y_, _ = m.read_measured_csv(p)
    assert out["thd_matlab_percent"] == pytest.approx(m.thd(y_, fs, f1, n_harmonics=m.MATLAB_THD_NHARM), rel=1e-9)


def test_sine_estimates_the_fundamental(sine_csv):
    res = _run("analyze", sine_csv, "--kind", "sine", "--signal-column", "1", "--json")
    out = _json(res)
    assert "estimated" in res.stderr and "spectrum" in res.stderr
    assert out["thd_percent"] == pytest.approx(100 * math.hypot(0.1, 0.05), abs=0.01)
    assert out["amplitude_ratio"] is None and out["phase_lag_deg"] is None


def test_sine_quantity_acceleration(sine_csv):
    out = _json(_run("analyze", sine_csv, "--kind", "sine", "--fundamental", "2 Hz", "--quantity", "acceleration", "--json"))
    assert out["distortion_percent"] is None
    assert out["distortion_accel_percent"] == pytest.approx(100 * math.hypot(0.1, 0.05), abs=0.01)


def test_sine_table_goes_to_stdout(sine_csv):
    res = _run("analyze", sine_csv, "--kind", "sine", "--fundamental", "2")
    assert res.exit_code == 0
    assert "THD" in res.stdout and "MATLAB thd" in res.stdout


def test_step_json_matches_library(step_csv):
    res = _run("analyze", step_csv, "--kind", "step", "--initial", "0", "--final", "2.5", "--json")
    out = _json(res)
    assert list(out) == list(m.STEP_KEYS)
    t, y, _ = m.read_measured_csv(step_csv)
    lib = m.step_metrics(t, y, y_initial=0.0, y_final=2.5, step_time=t[0])
    for key in m.STEP_KEYS:
        # results.json's final_value is the measured one; the figures refer to --final
        attr = "measured_final_value" if key == "final_value" else key
        assert out[key] == pytest.approx(getattr(lib, attr), rel=1e-12), key
    assert out["final_value"] == pytest.approx(float(np.mean(y[-300:])), rel=1e-12)  # mean of the last 5 %
    assert out["steady_state_error"] == pytest.approx(2.5 - out["final_value"], rel=1e-12)  # command − measured
    # the MATLAB stepinfo example (tests/data/README.md, Metrics)
    assert out["rise_time_s"] == pytest.approx(3.8456, rel=0.005)
    assert out["settling_time_s"] == pytest.approx(27.9762, rel=0.005)
    assert out["overshoot_percent"] == pytest.approx(7.4915, rel=0.005)


def test_step_reference_column_gives_step_time_and_error(tmp_path):
    """The reference column gives the step time and the command; the figures refer to the
    command (MATLAB stepinfo with yfinal = the command, as `shakecli run`): a lag that settles
    1 % short of a −3 mm command, s(t) = 0.99 (1 − e^(−t/τ)) of the command, rises from 10 % to
    90 % of the command in τ ln((0.99 − 0.1)/(0.99 − 0.9)) and enters its ±2 % band at
    τ ln(0.99/0.01) = τ ln 99. With --final at the settled value the figures refer to that
    instead (τ ln 9, τ ln 50); the steady-state error is command − measured either way."""
    tau = 0.1
    t = np.arange(-1.0, 5.0, 0.001)
    r = np.where(t >= 0.0, -3e-3, 0.0)  # retract by 3 mm at t = 0
    y = np.where(t >= 0.0, -2.97e-3 * (1 - np.exp(-np.clip(t, 0, None) / tau)), 0.0)
    p = _write(tmp_path / "retract.csv", "time,x,ref", [t, y, r], fmt="%.12g")
    res = _run("analyze", p, "--kind", "step", "--signal-column", "x", "--reference-column", "ref", "--json")
    out = _json(res)
    assert "step time" in res.stderr
    assert out["rise_time_s"] == pytest.approx(tau * math.log(0.89 / 0.09), rel=1e-3)
    assert out["settling_time_s"] == pytest.approx(tau * math.log(99), rel=1e-3)
    assert out["steady_state_error"] == pytest.approx(-3e-3 - (-2.97e-3), abs=1e-9)
    assert out["final_value"] == pytest.approx(-2.97e-3, abs=1e-12)
    assert out["overshoot_percent"] == pytest.approx(0.0, abs=1e-6)
    # the figures about the settled value instead: --final (the previous default of this test)
    res = _run("analyze", p, "--kind", "step", "--signal-column", "x", "--reference-column", "ref",
               "--final", "-2.97e-3", "--json")
    out = _json(res)
    assert out["rise_time_s"] == pytest.approx(math.log(9) * tau, rel=1e-3)
    assert out["settling_time_s"] == pytest.approx(math.log(50) * tau, rel=1e-3)
    assert out["steady_state_error"] == pytest.approx(-3e-3 - (-2.97e-3), abs=1e-9)
    assert out["overshoot_percent"] == pytest.approx(0.0, abs=1e-6)


def test_step_settling_off_the_command_shows_in_the_figures(tmp_path):
    """A response that creeps to 0.89 mm for a 1 mm command (--final 1e-3) has no
    overshoot, no rise time (it never reaches 90 %), no settling time (never within ±2 % of the
    command) and a steady-state error of +0.11 mm; the human table prints the measured final
    value beside the commanded one."""
    t = np.arange(0.0, 3.0, 0.001)
    y = 0.89e-3 * (1 - np.exp(-t / 0.05))
    p = _write(tmp_path / "short.csv", "t,y", [t, y], fmt="%.12g")
    out = _json(_run("analyze", p, "--kind", "step", "--initial", "0", "--final", "1e-3", "--json"))
    assert out["overshoot_percent"] == 0.0
    assert out["rise_time_s"] is None and out["settling_time_s"] is None
    assert out["final_value"] == pytest.approx(0.89e-3, rel=1e-12)
    assert out["steady_state_error"] == pytest.approx(0.11e-3, rel=1e-9)
    res = _run("analyze", p, "--kind", "step", "--initial", "0", "--final", "1e-3")
    assert res.exit_code == 0
    assert "final value (measured" in res.stdout and "(command)" in res.stdout and "0.00089" in res.stdout


def _bad_rows(tmp_path, mutate, name="bad.csv"):
    rows = [f"{i / 1000:.6f},{math.sin(2 * math.pi * 5 * i / 1000):.6f}" for i in range(1000)]
    mutate(rows)
    p = tmp_path / name
    p.write_text("time,disp\n" + "\n".join(rows) + "\n")
    return p


BAD_DATA = {
    "non-uniform": (lambda r: r.__setitem__(100, "0.100300,0.0"), "data row 101: time is not uniformly sampled"),
    "gap": (lambda r: r.__delitem__(slice(200, 210)), "data row 201: gap in time"),
    "nan": (lambda r: r.__setitem__(50, "0.050000,NaN"), "column 'disp', data row 51: not a finite number"),
    "text": (lambda r: r.__setitem__(50, "0.050000,oops"), "column 'disp', data row 51: not a finite number ('oops')"),
    "non-monotonic": (lambda r: r.__setitem__(300, "0.250000,0.0"), "data row 301: time is not increasing"),
    "too short": (lambda r: r.__delitem__(slice(5, None)), "only 5 data rows"),
}


@pytest.mark.parametrize("kind", ["sine", "step"])
@pytest.mark.parametrize("case", BAD_DATA)
def test_bad_data_exits_2_with_one_line(tmp_path, case, kind):
    mutate, pattern = BAD_DATA[case]
    p = _bad_rows(tmp_path, mutate)
    res = _run("analyze", p, "--kind", kind, "--json")
    assert res.exit_code == 2
    assert res.stdout == ""
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("shakecli: error: ")
    assert str(p) in lines[0] and pattern in lines[0]
    assert "Traceback" not in res.stderr


@pytest.mark.parametrize(
    "args,pattern",
    [
        (["--signal-column", "accel"], "no signal column 'accel' (columns: time, disp)"),
        (["--reference-column", "cmd"], "no reference column 'cmd'"),
        (["--time-column", "7"], "no time column 7"),
    ],
)
def test_missing_column(tmp_path, args, pattern):
    p = _bad_rows(tmp_path, lambda r: None, name="good.csv")
    res = _run("analyze", p, "--kind", "sine", *args)
    assert res.exit_code == 2 and res.stdout == ""
    assert len(res.stderr.strip().splitlines()) == 1
    assert str(p) in res.stderr and pattern in res.stderr


def test_missing_file(tmp_path):
    res = _run("analyze", tmp_path / "nope.csv", "--kind", "step", "--json")
    assert res.exit_code == 2 and res.stdout == ""
    assert res.stderr.strip() == f"shakecli: error: {tmp_path / 'nope.csv'}: no such file"


@pytest.mark.parametrize(
    "args,message",
    [
        ([], "--kind: required: sine or step"),
        (["--kind", "random"], "--kind: must be sine or step, got 'random'"),
        (["--kind", "sine", "--fundamental", "abc"], "--fundamental: cannot read 'abc'"),
        (["--kind", "sine", "--fundamental", "2 mm"], "--fundamental: '2 mm' has dimension"),
        (["--kind", "sine", "--fundamental", "-2"], "--fundamental: must be > 0 Hz"),
        (["--kind", "sine", "--fundamental", "700"], "--fundamental: 700 Hz is not below the Nyquist frequency 500 Hz"),
        (["--kind", "step", "--fundamental", "2"], "--fundamental: only valid with --kind sine"),
        (["--kind", "sine", "--final", "1"], "--final: only valid with --kind step"),
        (["--kind", "step", "--initial", "x"], "--initial: not a number: 'x'"),
        (["--kind", "step", "--step-time", "9"], "--step-time: 9 s is outside the record"),
        (["--kind", "sine", "--quantity", "force"], "--quantity: must be displacement, acceleration or other"),
    ],
)
def test_bad_options_exit_2(tmp_path, args, message):
    p = _bad_rows(tmp_path, lambda r: None, name="good.csv")
    res = _run("analyze", p, *args, "--json")
    assert res.exit_code == 2 and res.stdout == ""
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert message in lines[0]


def test_step_without_a_step_is_bad_data(tmp_path):
    p = _bad_rows(tmp_path, lambda r: r.__setitem__(slice(0, None), [f"{i / 1000:.6f},1.0" for i in range(1000)]))
    res = _run("analyze", p, "--kind", "step")
    assert res.exit_code == 2
    assert str(p) in res.stderr and "no step" in res.stderr


# ---------------------------------------------------------------------------------------------
# which column is the signal
# ---------------------------------------------------------------------------------------------
def _command_and_response(tmp_path, header, name="log.csv"):
    """A clean 2 Hz command and a distorted response (10 % third, 5 % fifth harmonic: THD
    11.18 %) in columns 1 and 2 after the time; ``header`` None writes no header row."""
    fs, f1 = 1000.0, 2.0
    t = np.arange(5000) / fs
    w = 2 * np.pi * f1
    cmd = np.sin(w * t)
    resp = 0.9 * (np.sin(w * t - 0.3) + 0.1 * np.sin(3 * w * t) + 0.05 * np.sin(5 * w * t))
    path = tmp_path / name
    np.savetxt(path, np.column_stack([t, cmd, resp]), delimiter=",", header=header or "", comments="", fmt="%.12g")
    return path


THD_RESPONSE = 100 * math.hypot(0.1, 0.05)


@pytest.mark.parametrize("header", ["time,command,response", "t,Command,Response [mm]", "time,cmd,y",
                                    "time,u,x_p (m)"])
def test_three_columns_pick_the_response_by_name(tmp_path, header):
    p = _command_and_response(tmp_path, header)
    res = _run("analyze", p, "--kind", "sine", "--fundamental", "2", "--json")
    out = _json(res)
    assert out["thd_percent"] == pytest.approx(THD_RESPONSE, abs=0.01)  # the response, not the clean command
    picked = header.split(",")[2]
    assert f"signal column '{picked}' picked by its name" in res.stderr


def test_three_unnamed_columns_exit_2_listing_them(tmp_path):
    p = _command_and_response(tmp_path, None)
    for kind in ("sine", "step"):
        res = _run("analyze", p, "--kind", kind, "--json")
        assert res.exit_code == 2 and res.stdout == ""
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1, res.stderr
        assert str(p) in lines[0] and "columns 0, 1, 2" in lines[0] and "--signal-column" in lines[0]


def test_three_columns_without_a_signal_name_exit_2_listing_them(tmp_path):
    p = _command_and_response(tmp_path, "time,command,feedback_2")
    res = _run("analyze", p, "--kind", "sine")
    assert res.exit_code == 2 and res.stdout == ""
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and str(p) in lines[0]
    assert "(time, command, feedback_2)" in lines[0] and "--signal-column" in lines[0]


def test_the_explicit_signal_column_wins(tmp_path):
    p = _command_and_response(tmp_path, "time,command,response")
    for col in ("command", "1"):
        res = _run("analyze", p, "--kind", "sine", "--fundamental", "2", "--signal-column", col, "--json")
        out = _json(res)
        assert out["thd_percent"] < 1e-6  # the clean command, as asked
        assert "picked by its name" not in res.stderr
    p = _command_and_response(tmp_path, None, name="plain.csv")
    out = _json(_run("analyze", p, "--kind", "sine", "--fundamental", "2", "--signal-column", "2", "--json"))
    assert out["thd_percent"] == pytest.approx(THD_RESPONSE, abs=0.01)


def test_the_one_column_left_besides_the_reference_is_the_signal(tmp_path):
    p = _command_and_response(tmp_path, "time,command,feedback_2")
    out = _json(_run("analyze", p, "--kind", "sine", "--fundamental", "2", "--reference-column", "command", "--json"))
    assert out["thd_percent"] == pytest.approx(THD_RESPONSE, abs=0.01)
    assert out["amplitude_ratio"] == pytest.approx(0.9, rel=1e-6)


def test_two_columns_keep_the_second_as_the_signal(tmp_path):
    p = _command_and_response(tmp_path, "time,command,response")
    lines = p.read_text().splitlines()
    two = tmp_path / "two.csv"
    two.write_text("\n".join(",".join(ln.split(",")[::2]) for ln in lines) + "\n")  # time, response
    assert two.read_text().startswith("time,response")
    two_cmd = tmp_path / "two_cmd.csv"
    two_cmd.write_text("\n".join(",".join(ln.split(",")[:2]) for ln in lines) + "\n")  # time, command
    assert _json(_run("analyze", two, "--kind", "sine", "--fundamental", "2", "--json"))["thd_percent"] == pytest.approx(
        THD_RESPONSE, abs=0.01)
    assert _json(_run("analyze", two_cmd, "--kind", "sine", "--fundamental", "2", "--json"))["thd_percent"] < 1e-6


def test_the_help_lists_the_signal_names_of_the_reader():
    from shakecli.cli.common import SIGNAL_NAMES_HELP
    from shakecli.metrics.logs import SIGNAL_NAMES

    assert SIGNAL_NAMES_HELP == ", ".join(SIGNAL_NAMES)
    for args in (["analyze", "--help"], ["notch", "track", "--help"]):
        shown = "".join(runner.invoke(app, args, terminal_width=200).output.split())
        assert "".join(SIGNAL_NAMES_HELP.split()) in shown, args


@pytest.mark.parametrize("kind", ["sine", "step", "frf"])
def test_an_implausible_sample_interval_is_one_line_naming_the_time_column(tmp_path, kind):
    """Time steps of 1e-300 s (a time column not in seconds): exit 2 naming the column and the
    plausible range, no scipy/numpy warnings and no blame on an unrelated option."""
    import math

    p = tmp_path / "tiny.csv"
    p.write_text("time,u,y\n" + "".join(f"{k * 1e-300!r},{math.sin(k / 7)!r},{math.sin(2 * math.pi * k / 100)!r}\n"
                                        for k in range(2000)))
    r = runner.invoke(app, ["analyze", str(p), "--kind", kind] + (["--signal-column", "y"] if kind != "frf" else []))
    assert r.exit_code == 2
    assert "sample interval of 1e-300 s is outside the plausible 1e-08 to 1000 s" in r.stderr
    assert "Warning" not in r.stderr and "--thdn-band" not in r.stderr
