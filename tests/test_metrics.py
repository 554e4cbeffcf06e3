"""Tests of shakecli.metrics against published and analytic reference values.

Provenance of every reference number: tests/data/README.md, section "Metrics".
"""
from __future__ import annotations

import math

import control as ct
import numpy as np
import pytest
from scipy import signal as ss

from shakecli import metrics as m
from shakecli.errors import DataError

# ---------------------------------------------------------------------------------------------
# Step response
# ---------------------------------------------------------------------------------------------

#: MATLAB documentation, stepinfo, example "Step-Response Characteristics of Dynamic System":
#: sys = tf([1 5 5],[1 1.65 5 6.5 2]); S = stepinfo(sys)
MATLAB_STEPINFO = {
    "RiseTime": 3.8456,
    "SettlingTime": 27.9762,
    "Overshoot": 7.4915,
    "Peak": 2.6873,
    "PeakTime": 8.0530,
}
MATLAB_NUM, MATLAB_DEN = [1, 5, 5], [1, 1.65, 5, 6.5, 2]


def _rel(a, b):
    return abs(a - b) / abs(b)


@pytest.fixture(scope="module")
def matlab_step():
    t = np.linspace(0.0, 60.0, 30001)
    _, y = ss.step((MATLAB_NUM, MATLAB_DEN), T=t)
    return t, y


def test_stepinfo_matlab_example(matlab_step):
    t, y = matlab_step
    # MATLAB stepinfo(sys) uses yinit = 0 and yfinal = the steady-state value (dc gain 5/2)
    r = m.step_metrics(t, y, y_initial=0.0, y_final=2.5)
    assert _rel(r.rise_time_s, MATLAB_STEPINFO["RiseTime"]) < 0.005
    assert _rel(r.settling_time_s, MATLAB_STEPINFO["SettlingTime"]) < 0.005
    assert _rel(r.overshoot_percent, MATLAB_STEPINFO["Overshoot"]) < 0.005
    assert _rel(r.peak_value, MATLAB_STEPINFO["Peak"]) < 0.005
    # MATLAB's PeakTime is a sample of its own simulation grid; ours is refined (parabola)
    assert _rel(r.peak_time_s, MATLAB_STEPINFO["PeakTime"]) < 0.005
    assert r.undershoot_percent == 0.0
    assert r.initial_value == 0.0 and r.final_value == 2.5


def test_stepinfo_default_final_is_tail_mean():
    # a record long enough to have settled: the default final value (mean of the last 5 %)
    t = np.linspace(0.0, 200.0, 40001)
    _, y = ss.step((MATLAB_NUM, MATLAB_DEN), T=t)
    r = m.step_metrics(t, y)
    assert r.final_value == pytest.approx(2.5, abs=1e-5)
    assert _rel(r.rise_time_s, MATLAB_STEPINFO["RiseTime"]) < 0.005
    assert _rel(r.settling_time_s, MATLAB_STEPINFO["SettlingTime"]) < 0.005
    assert _rel(r.overshoot_percent, MATLAB_STEPINFO["Overshoot"]) < 0.005
    assert math.isnan(r.steady_state_error)  # no target given
    assert r.to_dict()["steady_state_error"] is None


def test_negative_step_is_mirrored(matlab_step):
    t, y = matlab_step
    up = m.step_metrics(t, y, y_initial=0.0, y_final=2.5)
    # retract: from 0.01 down by 2.5 (mirror image about the initial value)
    down = m.step_metrics(t, 0.01 - y, y_initial=0.01, y_final=0.01 - 2.5)
    for key in ("rise_time_s", "settling_time_s", "overshoot_percent", "peak_time_s", "undershoot_percent"):
        assert getattr(down, key) == pytest.approx(getattr(up, key), rel=1e-9, abs=1e-12), key
    assert down.peak_value == pytest.approx(0.01 - up.peak_value, rel=1e-9)
    assert down.peak_value < down.final_value  # the overshoot of a negative step is below the final value


@pytest.mark.parametrize("tau", [0.02, 1.0, 3.0])
def test_first_order_lag_analytic(tau):
    t = np.linspace(0.0, 12 * tau, 2401)
    y = 1.0 - np.exp(-t / tau)
    r = m.step_metrics(t, y, y_final=1.0)
    assert r.rise_time_s == pytest.approx(math.log(9.0) * tau, rel=1e-4)  # ln(0.9/0.1) tau
    assert r.settling_time_s == pytest.approx(math.log(50.0) * tau, rel=1e-4)  # e^(-t/tau) = 0.02
    assert r.overshoot_percent == 0.0


def test_interpolation_beats_step_info_on_a_coarse_grid():
    # tau = 1 s sampled every 0.3 s: control.step_info quantises times to the grid
    tau, dt = 1.0, 0.3
    t = np.arange(0.0, 12.0, dt)
    y = 1.0 - np.exp(-t / tau)
    exact_rise, exact_settle = math.log(9.0) * tau, math.log(50.0) * tau
    ours = m.step_metrics(t, y, y_final=1.0)
    theirs = ct.step_info(y, t, yfinal=1.0)
    assert _rel(ours.rise_time_s, exact_rise) < 1e-3
    assert _rel(ours.settling_time_s, exact_settle) < 1e-3
    # python-control (0.10): 2.1 s and 4.2 s, i.e. 4.4 % and 7.4 % off (see tests/data/README.md)
    assert _rel(theirs["RiseTime"], exact_rise) > 0.03
    assert _rel(theirs["SettlingTime"], exact_settle) > 0.03


def test_initial_offset_is_respected_unlike_step_info():
    # the table sits at 2 mm and steps to 3 mm: step_info has no initial value
    t = np.linspace(0.0, 12.0, 1201)
    y = 2.0 + (1.0 - np.exp(-t))
    ours = m.step_metrics(t, y, y_final=3.0)
    assert ours.initial_value == pytest.approx(2.0)
    assert ours.rise_time_s == pytest.approx(math.log(9.0), rel=1e-4)
    theirs = ct.step_info(y, t, yfinal=3.0)
    assert _rel(theirs["RiseTime"], math.log(9.0)) > 0.3


def test_step_time_inside_record():
    t = np.linspace(-1.0, 10.0, 1101)
    y = np.where(t < 0.5, 0.2, 0.2 + 1.0 - np.exp(-(t - 0.5) / 0.5))
    r = m.step_metrics(t, y, step_time=0.5, y_final=1.2)
    assert r.initial_value == pytest.approx(0.2)
    assert r.rise_time_s == pytest.approx(math.log(9.0) * 0.5, rel=1e-4)
    assert r.settling_time_s == pytest.approx(math.log(50.0) * 0.5, rel=1e-4)  # counted from the step
    assert r.step_time_s == 0.5


def test_steady_state_error_definitions():
    t = np.linspace(0.0, 10.0, 1001)
    y = 0.98 * (1.0 - np.exp(-t / 0.3))  # settles 2 % short of a 1.0 command
    with_ref = m.step_metrics(t, y, reference=1.0)
    assert with_ref.steady_state_error == pytest.approx(0.02, abs=1e-9)  # reference - end value
    with_final = m.step_metrics(t, y, y_final=1.0)
    assert with_final.steady_state_error == pytest.approx(0.02, abs=1e-9)  # y_final - end value
    assert math.isnan(m.step_metrics(t, y).steady_state_error)
    assert list(with_ref.to_dict()) == list(m.STEP_KEYS)


def test_figures_refer_to_the_commanded_final_value():
    """Figures against the command, as MATLAB stepinfo(y, t, yfinal) with yfinal the command: a lag that ends 1 %
    *above* a unit command, y = 1.01 (1 − e^(−t/τ)), has s = y/1 so its overshoot is the 1 %
    (less the unfinished e^(−12) tail), rise 10–90 % of the command
    τ ln((1.01 − 0.1)/(1.01 − 0.9)), and enters the ±2 % band at τ ln(1.01/0.03) — measured
    against its own end value it would show no overshoot and τ ln 50."""
    tau = 0.2
    t = np.linspace(0.0, 12 * tau, 24001)
    y = 1.01 * (1.0 - np.exp(-t / tau))
    r = m.step_metrics(t, y, y_initial=0.0, y_final=1.0, reference=1.0)
    assert r.overshoot_percent == pytest.approx(100 * (y[-1] - 1.0), rel=1e-9)
    assert r.overshoot_percent == pytest.approx(1.0 - 1.01e2 * math.exp(-12), rel=1e-9)
    assert r.rise_time_s == pytest.approx(tau * math.log(0.91 / 0.11), rel=1e-6)
    assert r.settling_time_s == pytest.approx(tau * math.log(1.01 / 0.03), rel=1e-6)
    assert r.peak_time_s == pytest.approx(12 * tau, rel=1e-12)  # still creeping up at the end
    assert r.final_value == 1.0 and r.measured_final_value == pytest.approx(float(np.mean(y[-1200:])), rel=1e-12)
    assert r.steady_state_error == pytest.approx(1.0 - r.measured_final_value, rel=1e-12)  # command − measured
    assert r.steady_state_error < 0  # it ended past the command
    # the command alone (reference) is the final value of the figures too
    r2 = m.step_metrics(t, y, y_initial=0.0, reference=1.0)
    for key in ("overshoot_percent", "rise_time_s", "settling_time_s", "peak_time_s", "steady_state_error"):
        assert getattr(r2, key) == getattr(r, key), key
    # about its own end value instead (no command given): the old, misleading figures
    own = m.step_metrics(t, y, y_initial=0.0)
    assert own.overshoot_percent < 1e-3  # "2e-4 % overshoot": the last samples above the tail mean
    assert own.settling_time_s == pytest.approx(tau * math.log(50.0), rel=1e-3)
    # results.json: final_value is the measured one
    d = r.to_dict()
    assert list(d) == list(m.STEP_KEYS) and d["final_value"] == r.measured_final_value


def test_settling_off_the_command_is_not_settled():
    """A response that creeps to 0.89 mm for a 1 mm command: no overshoot, no rise time (never
    at 90 %), no settling time (never within ±2 % of the command), error +0.11 mm; had the end
    value been the final value it would read "settled, no error"."""
    t = np.linspace(0.0, 2.0, 4001)
    y = 0.89e-3 * (1.0 - np.exp(-t / 0.05))
    r = m.step_metrics(t, y, y_initial=0.0, y_final=1e-3, reference=1e-3)
    assert r.overshoot_percent == 0.0
    assert math.isnan(r.rise_time_s) and math.isnan(r.settling_time_s)
    assert r.steady_state_error == pytest.approx(0.11e-3, rel=1e-9)
    assert r.measured_final_value == pytest.approx(0.89e-3, rel=1e-12)
    assert r.to_dict()["settling_time_s"] is None and r.to_dict()["final_value"] == pytest.approx(0.89e-3, rel=1e-12)
    # the settling time is where it enters the band when it does: 0.99 of the command, e^(-t/τ) = 0.01/0.99
    y2 = 0.99e-3 * (1.0 - np.exp(-t / 0.05))
    r2 = m.step_metrics(t, y2, y_initial=0.0, y_final=1e-3)
    assert r2.settling_time_s == pytest.approx(0.05 * math.log(99.0), rel=1e-5)  # linear interpolation, dt = tau/100


def test_not_settled_gives_nan():
    t = np.linspace(0.0, 1.0, 101)
    y = 1.0 - np.exp(-t / 0.5)  # still 13.5 % short at the end of the record
    r = m.step_metrics(t, y, y_final=1.0)
    assert math.isnan(r.settling_time_s)
    assert r.to_dict()["settling_time_s"] is None


def test_step_bad_input():
    t = np.linspace(0, 1, 50)
    with pytest.raises(DataError, match="no step"):
        m.step_metrics(t, np.ones(50))
    with pytest.raises(DataError, match="not strictly increasing"):
        m.step_metrics(t[::-1], t)
    with pytest.raises(DataError, match="outside the record"):
        m.step_metrics(t, t, step_time=2.0)
    y = t.copy()
    y[7] = np.nan
    with pytest.raises(DataError, match="sample 7"):
        m.step_metrics(t, y)


# ---------------------------------------------------------------------------------------------
# Sine response
# ---------------------------------------------------------------------------------------------

THD_REF = 100.0 * math.sqrt(0.1**2 + 0.05**2)  # 11.1803 %: 10 % 3rd + 5 % 5th harmonic


def _harmonic_signal(t, f1, dc=0.0):
    w = 2 * np.pi * f1
    return dc + np.sin(w * t + 0.3) + 0.1 * np.sin(3 * w * t + 1.0) + 0.05 * np.sin(5 * w * t - 0.4)


# (fs, f1, duration): coherent; non-integer cycles with f1 off every FFT bin; sin(t) at 1 kHz
SINE_CASES = {
    "coherent": (1000.0, 10.0, 2.0, True),
    "non-coherent": (1000.0, 7.3123, 2.345, False),
    "odd-rate": (1234.5, 3.14159, 10.37, False),
    "sin(t)": (1000.0, 1 / (2 * np.pi), 30.1, False),
}


@pytest.mark.parametrize("case", SINE_CASES)
def test_thd_three_and_five(case):
    fs, f1, dur, coherent = SINE_CASES[case]
    t = np.arange(int(round(dur * fs))) / fs
    r = m.sine_metrics(t, _harmonic_signal(t, f1), f1)
    assert r.coherent is coherent
    assert r.thd_percent == pytest.approx(THD_REF, abs=0.01)
    assert r.thd5_percent == pytest.approx(THD_REF, abs=0.01)
    # no other content: the IEC distortion equals the THD
    assert r.distortion_percent == pytest.approx(THD_REF, abs=0.01)
    assert r.amplitude == pytest.approx(1.0, abs=1e-5)
    assert r.phase_deg == pytest.approx(math.degrees(0.3), abs=1e-3)
    # the same figure from the standalone function
    assert m.thd(_harmonic_signal(t, f1), fs, f1) == pytest.approx(r.thd_percent, rel=1e-12)


@pytest.mark.parametrize("case", ["coherent", "non-coherent", "odd-rate"])
def test_thd_band_sum_method(case):
    fs, f1, dur, _ = SINE_CASES[case]
    t = np.arange(int(round(dur * fs))) / fs
    r = m.sine_metrics(t, _harmonic_signal(t, f1), f1, method="bands")
    assert r.thd_percent == pytest.approx(THD_REF, abs=0.01)
    assert r.thd5_percent == pytest.approx(THD_REF, abs=0.01)


def test_band_sum_needs_cycles():
    t = np.arange(3000) / 1000.0
    with pytest.raises(DataError, match="at least 7 cycles"):
        m.sine_metrics(t, _harmonic_signal(t, 1.5), 1.5, method="bands")


@pytest.mark.parametrize("fs,f1,cycles", [(1000.0, 5.0, 20), (1000.0, 6.1, 20), (2000.0, 6.1, 40)])
def test_iec_distortion_with_non_harmonic_tones(fs, f1, cycles):
    # harmonics 10 % (3rd) plus tones at 2.5 f1 (4 %) and 7.25 f1 (2 %): d = sqrt(sum of the
    # squared RMS ratios) whatever their frequency; the THD sees only the 3rd harmonic
    n = int(math.floor(cycles * fs / f1)) + 3
    t = np.arange(n) / fs
    w = 2 * np.pi * f1
    x = np.sin(w * t) + 0.1 * np.sin(3 * w * t + 0.2) + 0.04 * np.sin(2.5 * w * t + 1.0) + 0.02 * np.sin(7.25 * w * t)
    r = m.sine_metrics(t, x, f1)
    assert r.cycles_used == cycles
    assert r.distortion_percent == pytest.approx(100 * math.sqrt(0.1**2 + 0.04**2 + 0.02**2), abs=1e-3)
    assert r.thd_percent == pytest.approx(10.0, abs=1e-3)
    assert m.iec_distortion(x, fs, f1) == pytest.approx(r.distortion_percent, rel=1e-9)


def test_thd5_versus_harmonic_order():
    fs, f1 = 1000.0, 10.0
    t = np.arange(2000) / fs
    w = 2 * np.pi * f1
    x = np.sin(w * t) + 0.1 * np.sin(3 * w * t) + 0.05 * np.sin(7 * w * t)
    r = m.sine_metrics(t, x, f1)
    assert r.harmonics_used == m.THD_HARMONICS == 40  # IEC 61000-4-7: H = 40
    assert r.thd_percent == pytest.approx(THD_REF, abs=1e-6)  # sees the 7th
    assert r.thd5_percent == pytest.approx(10.0, abs=1e-6)  # orders 2..6 only
    # H = 6 stops at the 6th harmonic: the same as thd5
    assert m.sine_metrics(t, x, f1, thd_harmonics=6).thd_percent == pytest.approx(10.0, abs=1e-6)
    # MATLAB thd default: six components *including* the fundamental -> the 6th counts
    x6 = np.sin(w * t) + 0.1 * np.sin(3 * w * t) + 0.03 * np.sin(6 * w * t)
    r6 = m.sine_metrics(t, x6, f1)
    assert r6.thd5_percent == pytest.approx(100 * math.hypot(0.1, 0.03), abs=1e-6)
    assert m.sine_metrics(t, x6, f1, thd_harmonics=5).thd_percent == pytest.approx(10.0, abs=1e-6)
    assert m.thd(x6, fs, f1, n_harmonics=m.MATLAB_THD_NHARM) == pytest.approx(r6.thd5_percent, rel=1e-12)
    # harmonics above H are not counted
    assert m.sine_metrics(t, x, f1, thd_harmonics=2).thd_percent == pytest.approx(0.0, abs=1e-9)


def _three_figures_signal(n_cycles=4):
    """1 V at 2 Hz, a 3rd harmonic of 0.05 V, a 0.02 V tone at 47 Hz between harmonics (the
    "vibration") and a 0.03 V tone at 613 Hz above the 500 Hz THD+N band, on a coherent record
    (2 kHz sampling, 2 s: every tone on an FFT bin)."""
    fs, f1 = 2000.0, 2.0
    t = np.arange(int(n_cycles * fs / f1)) / fs
    x = (0.3 + np.sin(2 * np.pi * f1 * t) + 0.05 * np.sin(2 * np.pi * 3 * f1 * t + 0.4)
         + 0.02 * np.sin(2 * np.pi * 47.0 * t + 1.1) + 0.03 * np.sin(2 * np.pi * 613.0 * t))
    return t, x, f1, fs


def test_three_distortion_figures_each_measure_their_own():
    """docs/metrics.md, "Three distortion figures": on a signal with a known harmonic, a known
    tone between harmonics inside the band and one above it, each figure takes what its
    definition says and nothing else (exact on a coherent record)."""
    t, x, f1, fs = _three_figures_signal()
    r = m.sine_metrics(t, x, f1)
    # harmonic THD: only harmonic 3 (47 Hz is not a harmonic of 2 Hz; 613 Hz is order 306.5)
    assert r.thd_percent == pytest.approx(5.0, abs=1e-9)
    # THD+N: harmonic 3 and the 47 Hz tone, not the 613 Hz one (above the 500 Hz band)
    assert r.thdn_percent == pytest.approx(100 * math.sqrt(0.05**2 + 0.02**2), abs=1e-9)
    assert r.thdn_band_hz == 500.0
    # IEC 60068-2-6: everything but DC and the fundamental, at every frequency
    assert r.distortion_percent == pytest.approx(100 * math.sqrt(0.05**2 + 0.02**2 + 0.03**2), abs=1e-9)
    # the band at Nyquist makes THD+N the IEC distortion; a band of 20 Hz keeps only the harmonic
    assert m.sine_metrics(t, x, f1, thdn_band_hz=1e6).thdn_percent == pytest.approx(r.distortion_percent, rel=1e-12)
    assert m.thdn(x, fs, f1, band_hz=20.0) == pytest.approx(5.0, abs=1e-9)


def test_thdn_of_a_noise_floor_non_coherent():
    """THD+N of a sine plus a flat floor of 200 tones of known total RMS, 2.3 Hz apart (well
    outside the Hann main lobe of 4 / 4.6 s = 0.87 Hz, so their cross terms are sidelobe-small), on
    a record that is not coherent (a Hann window)."""
    fs, f1 = 5000.0, 1.37
    t = np.arange(int(6.3 / f1 * fs)) / fs
    rng = np.random.default_rng(4)
    f_noise = 20.0 + 2.3 * np.arange(200) + 0.1 * rng.uniform(size=200)
    a_noise = np.full(200, 0.002)
    x = np.sin(2 * np.pi * f1 * t) + sum(a * np.sin(2 * np.pi * f * t + p)
                                         for a, f, p in zip(a_noise, f_noise, rng.uniform(0, 6.3, 200)))
    r = m.sine_metrics(t, x, f1)
    exact = 100 * math.sqrt(np.sum(a_noise**2))  # every tone in the 500 Hz band, RMS over RMS
    assert r.window == "hann"
    assert r.thdn_percent == pytest.approx(exact, rel=0.005)
    assert r.thd_percent < 0.2 * exact  # the floor is not harmonic distortion


@pytest.mark.parametrize("case", ["coherent", "non-coherent"])
def test_dc_offset_changes_nothing(case):
    fs, f1, dur, _ = SINE_CASES[case]
    t = np.arange(int(round(dur * fs))) / fs
    a = m.sine_metrics(t, _harmonic_signal(t, f1), f1)
    b = m.sine_metrics(t, _harmonic_signal(t, f1, dc=5.0), f1)
    for key in ("thd_percent", "thd5_percent", "distortion_percent", "amplitude", "phase_deg"):
        assert getattr(b, key) == pytest.approx(getattr(a, key), rel=1e-8, abs=1e-8), key
    assert b.dc == pytest.approx(5.0, abs=1e-8)
    assert abs(a.dc) < 1e-8


def test_amplitude_ratio_and_phase_lag():
    fs, f1 = 1000.0, 1.7
    t = np.arange(5000) / fs
    w = 2 * np.pi * f1
    cmd = 2e-3 * np.sin(w * t)
    out = 1.6e-3 * np.sin(w * t - math.radians(30.0)) + 1e-4 * np.sin(3 * w * t)
    r = m.sine_metrics(t, out, f1, reference=cmd)
    assert r.amplitude_ratio == pytest.approx(0.8, rel=1e-6)
    assert r.phase_lag_deg == pytest.approx(30.0, abs=1e-4)
    d = r.to_dict(notch_frequency_hz=45.0)
    assert list(d) == list(m.SINE_KEYS)
    assert d["notch_frequency_hz"] == 45.0 and d["distortion_accel_percent"] is None
    assert m.sine_metrics(t, out, f1).to_dict()["amplitude_ratio"] is None


def test_settling_cycles_skip_the_transient():
    fs, f1 = 1000.0, 4.0
    t = np.arange(3000) / fs
    x = _harmonic_signal(t, f1) + 0.5 * np.exp(-t / 0.05) * np.sin(2 * np.pi * 37.0 * t)
    dirty = m.sine_metrics(t, x, f1)
    clean = m.sine_metrics(t, x, f1, settle_cycles=4)
    assert clean.cycles_used == 8
    assert clean.thd_percent == pytest.approx(THD_REF, abs=0.01)
    assert clean.distortion_percent == pytest.approx(THD_REF, abs=0.01)
    assert dirty.distortion_percent - THD_REF > 0.5  # the transient counts when not skipped


@pytest.mark.parametrize("fs,f1,dur", [(2000.0, 5.0, 4.0), (1000.0, 7.3123, 3.1)])
def test_acceleration_distortion_from_displacement(fs, f1, dur):
    t = np.arange(int(dur * fs)) / fs
    w = 2 * np.pi * f1
    x = 0.3 + np.sin(w * t) + 0.01 * np.sin(3 * w * t + 1.0) + 0.002 * np.sin(2.5 * w * t)
    acc = -(w**2) * np.sin(w * t) - 0.01 * (3 * w) ** 2 * np.sin(3 * w * t + 1.0) - 0.002 * (2.5 * w) ** 2 * np.sin(2.5 * w * t)
    exact = 100 * math.hypot(0.01 * 9, 0.002 * 6.25)
    assert m.acceleration_distortion(t, x, f1) == pytest.approx(exact, abs=1e-3)
    assert m.sine_metrics(t, acc, f1).distortion_percent == pytest.approx(exact, abs=1e-4)


@pytest.mark.parametrize("fs,f1,dur", [(1000.0, 2.0, 5.0), (1000.0, 7.3123, 3.1), (1000.0, 1 / (2 * np.pi), 30.1)])
def test_estimate_fundamental(fs, f1, dur):
    t = np.arange(int(dur * fs)) / fs
    assert m.estimate_fundamental(t, _harmonic_signal(t, f1, dc=0.2)) == pytest.approx(f1, rel=1e-7)


def test_sine_bad_input():
    t = np.arange(100) / 1000.0
    with pytest.raises(DataError, match="less than one whole cycle"):
        m.sine_metrics(t, np.sin(2 * np.pi * 5 * t), 5.0)
    with pytest.raises(DataError, match="Nyquist"):
        m.sine_metrics(t, np.sin(t), 600.0)
    tj = t.copy()
    tj[50] += 3e-4
    with pytest.raises(DataError, match="uniformly sampled"):
        m.sine_metrics(tj, np.sin(2 * np.pi * 50 * t), 50.0)


# ---------------------------------------------------------------------------------------------
# Frequency-response figures
# ---------------------------------------------------------------------------------------------


def _second_order(fn, zeta, f):
    wn = 2 * np.pi * fn
    s = 2j * np.pi * f
    return wn**2 / (s**2 + 2 * zeta * wn * s + wn**2)


@pytest.mark.parametrize("zeta", [0.05, 0.1, 0.3, 0.6])
def test_resonance_second_order(zeta):
    fn = 45.0
    f = np.logspace(0, 3, 600)
    fr, pk = m.resonance(f, _second_order(fn, zeta, f))
    assert fr == pytest.approx(fn * math.sqrt(1 - 2 * zeta**2), rel=1e-6)
    assert pk == pytest.approx(20 * math.log10(1 / (2 * zeta * math.sqrt(1 - zeta**2))), abs=1e-6)


def test_no_resonance_when_overdamped():
    f = np.logspace(0, 3, 300)
    assert all(math.isnan(v) for v in m.resonance(f, _second_order(45.0, 0.9, f)))


def test_resonance_interpolation_on_a_coarse_grid():
    # 10 points per decade: the largest sample is far off the peak, the refinement is exact for a
    # second-order resonance (1/|H|^2 is a parabola in f^2)
    zeta, fn = 0.1, 45.0
    f = np.logspace(0, 3, 30)
    h = _second_order(fn, zeta, f)
    fr, pk = m.resonance(f, h)
    exact_db = 20 * math.log10(1 / (2 * zeta * math.sqrt(1 - zeta**2)))
    assert abs(float(np.max(20 * np.log10(np.abs(h)))) - exact_db) > 0.05  # the raw grid
    assert pk == pytest.approx(exact_db, abs=1e-9)
    assert fr == pytest.approx(fn * math.sqrt(1 - 2 * zeta**2), rel=1e-12)


def test_resonance_with_an_extra_pole_and_zero():
    # not a pure second-order: compare with a numerical maximisation of the analytic |H|
    from scipy.optimize import minimize_scalar

    def h(f):
        s = 2j * np.pi * f
        return _second_order(45.0, 0.08, f) * (1 + s / (2 * np.pi * 200)) / (1 + s / (2 * np.pi * 20))

    f = np.logspace(0, 3, 100)
    fr, pk = m.resonance(f, h(f))
    best = minimize_scalar(lambda x: -abs(h(x)), bounds=(30, 60), method="bounded", options={"xatol": 1e-9})
    assert fr == pytest.approx(best.x, rel=1e-4)
    assert pk == pytest.approx(20 * math.log10(-best.fun), abs=1e-3)


def test_bandwidths_first_and_second_order():
    tau = 0.01
    f = np.logspace(-1, 4, 500)
    h1 = 1 / (1 + 2j * np.pi * f * tau)
    # half-power point exactly 1/(2 pi tau); MATLAB's 3.0 dB gives sqrt(10^0.3 - 1)/(2 pi tau)
    assert m.bandwidth_3db(f, h1, drop_db=10 * math.log10(2)) == pytest.approx(1 / (2 * np.pi * tau), rel=1e-4)
    assert m.bandwidth_3db(f, h1) == pytest.approx(math.sqrt(10**0.3 - 1) / (2 * np.pi * tau), rel=1e-4)
    assert m.bandwidth_90deg(f, h1, phase_deg=-45.0) == pytest.approx(1 / (2 * np.pi * tau), rel=1e-4)
    assert math.isnan(m.bandwidth_90deg(f, h1))  # a first-order lag never reaches -90 deg
    h2 = _second_order(45.0, 0.3, f)
    assert m.bandwidth_90deg(f, h2) == pytest.approx(45.0, rel=1e-4)
    # second order, -3 dB: |H| = 10^(-3/20) solved for w/wn (standard closed form)
    z, g2 = 0.3, 10 ** (-0.3)
    a = 1 - 2 * z**2
    x = math.sqrt(a + math.sqrt(a**2 - 1 + 1 / g2))
    assert m.bandwidth_3db(f, h2) == pytest.approx(45.0 * x, rel=1e-4)


def test_attenuation_and_peak_reduction():
    assert m.attenuation_db(10.0, 0.1) == pytest.approx(40.0)
    assert m.attenuation_db(1j, -0.5) == pytest.approx(20 * math.log10(2))
    f = np.logspace(0, 3, 4000)
    h0, h1 = _second_order(45.0, 0.05, f), _second_order(45.0, 0.5, f)
    peak = lambda z: 20 * math.log10(1 / (2 * z * math.sqrt(1 - z**2)))  # noqa: E731
    assert m.peak_reduction_db(h0, h1) == pytest.approx(peak(0.05) - peak(0.5), abs=0.01)
    # at the resonance of h0 (= f_n sqrt(1 - 2 zeta^2)) via interpolation
    fr, _ = m.resonance(f, h0)
    a = m.attenuation_db(m.interp_response(f, h0, fr), m.interp_response(f, h1, fr))
    exact = m.attenuation_db(_second_order(45.0, 0.05, fr), _second_order(45.0, 0.5, fr))
    assert a == pytest.approx(exact, abs=0.01)


def test_interp_response():
    tau = 0.01
    f = np.logspace(-1, 4, 300)
    h = 1 / (1 + 2j * np.pi * f * tau)
    fq = np.array([3.3, 15.9, 77.7, 1234.0])
    assert np.allclose(m.interp_response(f, h, fq), 1 / (1 + 2j * np.pi * fq * tau), rtol=2e-3)
    with pytest.raises(DataError, match="outside"):
        m.interp_response(f, h, 1e5)


_s = ct.tf("s")
LOOPS = {
    "integrator, 3rd order": 10 / (_s * (_s + 1) * (_s + 5)),
    "lead, 4th order": 50 * (_s + 2) / (_s * (_s + 1) * (_s + 10) * (_s + 20)),
    "type 0": 2 / (_s + 1) ** 3,
    "lightly damped plant + PI": 8 * (_s + 3) / _s * 40**2 / (_s**2 + 2 * 0.1 * 40 * _s + 40**2) / (_s + 30),
}


@pytest.mark.parametrize("name", LOOPS)
def test_margins_match_python_control(name):
    L = LOOPS[name]
    gm, pm, sm, wpc, wgc, _ = ct.stability_margins(L)
    f = np.logspace(-3, 3, 3000)
    r = m.margins(f, L(2j * np.pi * f))
    assert r.gain_margin_db == pytest.approx(20 * math.log10(gm), abs=0.01)
    assert r.phase_margin_deg == pytest.approx(pm, abs=0.01)
    assert r.phase_crossover_hz == pytest.approx(wpc / (2 * np.pi), rel=1e-4)
    assert r.gain_crossover_hz == pytest.approx(wgc / (2 * np.pi), rel=1e-4)
    assert r.stability_margin == pytest.approx(sm, rel=1e-3)
    assert list(r.to_dict()) == list(m.MARGIN_KEYS)


def test_margins_without_crossings():
    f = np.logspace(-2, 3, 500)
    r = m.margins(f, 0.5 / (1 + 2j * np.pi * f))  # never reaches 0 dB nor -180 deg
    assert math.isinf(r.gain_margin_db) and math.isinf(r.phase_margin_deg)
    assert math.isnan(r.phase_crossover_hz) and math.isnan(r.gain_crossover_hz)
    assert r.to_dict() == {"gain_margin_db": None, "phase_margin_deg": None}


# ---------------------------------------------------------------------------------------------
# Measured CSV
# ---------------------------------------------------------------------------------------------


def test_read_measured_csv_variants(tmp_path):
    t = np.arange(200) / 500.0
    y = np.sin(2 * np.pi * 5 * t)
    p1 = tmp_path / "header.csv"
    p1.write_text("# table log\ntime_s,cmd,disp\n" + "".join(f"{a:.6f},{0.0},{b:.9f}\n" for a, b in zip(t, y)))
    tt, yy, fs = m.read_measured_csv(p1, signal_col="disp")
    assert fs == pytest.approx(500.0, rel=1e-9)
    assert np.allclose(tt, t) and np.allclose(yy, y, atol=1e-9)
    tt2, yy2, _ = m.read_measured_csv(p1, time_col="0", signal_col=2)  # 0-based indices
    assert np.array_equal(yy2, yy) and np.array_equal(tt2, tt)
    p2 = tmp_path / "plain.txt"
    p2.write_text("".join(f"{a:.6f}\t{b:.9f}\n" for a, b in zip(t, y)))  # no header, tabs
    _, yy3, fs3 = m.read_measured_csv(p2)
    assert np.allclose(yy3, y, atol=1e-9) and fs3 == pytest.approx(500.0)
    p3 = tmp_path / "semi.csv"
    p3.write_text("t;x\n" + "".join(f"{a:.6f};{b:.9f}\n" for a, b in zip(t, y)))
    _, yy4, _ = m.read_measured_csv(p3)
    assert np.allclose(yy4, y, atol=1e-9)


@pytest.mark.parametrize(
    "mutate,pattern",
    [
        (lambda rows: rows.__setitem__(40, "0.081000,0.5"), "data row 41: time is not uniformly sampled"),
        (lambda rows: rows.__delitem__(slice(60, 64)), "data row 61: gap in time"),
        (lambda rows: rows.__setitem__(30, "0.060000,nan"), "column 'x', data row 31: not a finite number"),
        (lambda rows: rows.__setitem__(30, "0.060000,"), "column 'x', data row 31: empty cell"),
        (lambda rows: rows.__setitem__(12, "0.020000,1.0"), "data row 13: time is not increasing"),
        (lambda rows: rows.__delitem__(slice(10, None)), "only 10 data rows"),
    ],
)
def test_read_measured_csv_errors(tmp_path, mutate, pattern):
    rows = [f"{i / 500:.6f},{math.sin(i / 10):.6f}" for i in range(100)]
    mutate(rows)
    p = tmp_path / "log.csv"
    p.write_text("t,x\n" + "\n".join(rows) + "\n")
    with pytest.raises(DataError, match=pattern) as exc:
        m.read_measured_csv(p)
    assert str(p) in str(exc.value) and "\n" not in str(exc.value)


def test_read_measured_csv_missing(tmp_path):
    with pytest.raises(DataError, match="no such file"):
        m.read_measured_csv(tmp_path / "nope.csv")
    p = tmp_path / "log.csv"
    p.write_text("t,x\n" + "".join(f"{i / 100},{i}\n" for i in range(50)))
    with pytest.raises(DataError, match="no signal column 'disp' \\(columns: t, x\\)"):
        m.read_measured_csv(p, signal_col="disp")
    with pytest.raises(DataError, match="no time column 5"):
        m.read_measured_csv(p, time_col=5)


def test_results_are_data():
    t = np.linspace(0.0, 5.0, 501)
    r = m.step_metrics(t, 1 - np.exp(-t), y_final=1.0)
    frame = r.to_frame()
    assert frame.shape[0] == 1 and frame["rise_time_s"].iloc[0] == pytest.approx(r.rise_time_s)
    ts = np.arange(1000) / 1000.0
    s = m.sine_metrics(ts, np.sin(2 * np.pi * 5 * ts), 5.0)
    import json

    json.dumps(s.as_dict(), allow_nan=False)  # nan -> None, tuples -> lists
    json.dumps(r.as_dict(), allow_nan=False)


@pytest.mark.parametrize("fs", [1000.0, 4000.0, 5000.0])
def test_sine_record_always_holds_its_cycles(fs):
    """sin(t), 1 settling + 1 analysed cycle: the record length of schema.sine_record_samples
    (rounded up, plus one sample) leaves one whole cycle after the settling at any sample rate
    (rounding to the nearest sample left 6283 samples of a 6283.19-sample cycle at 1 kHz)."""
    from shakecli.case.schema import sine_record_samples

    f = 1 / (2 * np.pi)
    n = sine_record_samples(1, 1, f, fs)
    t = (np.arange(n) + 1) / fs
    r = m.sine_metrics(t, 2e-3 * np.sin(2 * np.pi * f * t), f, settle_time=1 / f)
    assert r.thd_percent < 0.01  # computed (a non-integer cycle of samples leaks a little)
