"""Signal metrics of the tests: step response, sine distortion, frequency-response figures.

This module implements the figures of docs/metrics.md-7.3 as plain functions of arrays:

- step response: :func:`step_metrics` (MATLAB ``stepinfo`` semantics with explicit initial and
  final values, linear interpolation between samples) -> :class:`StepMetrics`;
- sine response: :func:`sine_metrics` (THD over an analysis bandwidth, MATLAB-``thd``-parity THD,
  IEC 60068-2-6 distortion, amplitude ratio and phase lag) -> :class:`SineMetrics`, plus the
  stand-alone :func:`thd`, :func:`iec_distortion`, :func:`acceleration_distortion` and
  :func:`estimate_fundamental`;
- frequency response data (frequency [Hz] and complex response): :func:`resonance`,
  :func:`bandwidth_3db`, :func:`bandwidth_90deg`, :func:`attenuation_db`,
  :func:`peak_reduction_db`, :func:`interp_response` and :func:`margins` -> :class:`Margins`;
- measured data: :func:`read_measured_csv` and :func:`read_measured_columns`.

Everything here takes and returns plain floats and numpy arrays in SI units (or the unit the key
names: ``_hz``, ``_db``, ``_percent``, ``_deg``, ``_s``). Bad data raise
:class:`shakecli.errors.DataError` with a one-line reason.

The ``to_dict()`` of each result gives exactly the key names of ``results.json``
(docs/metrics.md); values that cannot be computed are ``None`` there (``nan`` in the
dataclass).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from shakecli.errors import DataError
from shakecli.results import _jf

__all__ = [
    "STEP_KEYS",
    "SINE_KEYS",
    "MARGIN_KEYS",
    "MATLAB_THD_NHARM",
    "StepMetrics",
    "step_metrics",
    "SineMetrics",
    "sine_metrics",
    "thd",
    "iec_distortion",
    "acceleration_distortion",
    "estimate_fundamental",
    "resonance",
    "bandwidth_3db",
    "bandwidth_90deg",
    "attenuation_db",
    "peak_reduction_db",
    "interp_response",
    "Margins",
    "margins",
    "read_measured_csv",
    "read_measured_columns",
]

#: ``results.json`` keys of one step result (docs/metrics.md, ``step``).
#: ``final_value`` is the *measured* final value, the mean of the tail of the
#: record; the figures refer to the commanded final value (see :func:`step_metrics`).
STEP_KEYS = ("rise_time_s", "overshoot_percent", "settling_time_s", "peak_time_s", "steady_state_error",
             "final_value")
#: ``results.json`` keys of one sine result (docs/metrics.md, ``sine``); ``thd_matlab_percent``
#: is :attr:`SineMetrics.thd5_percent`, harmonics 2..6 as MATLAB ``thd``.
SINE_KEYS = (
    "thd_percent",
    "distortion_percent",
    "distortion_accel_percent",
    "amplitude_ratio",
    "phase_lag_deg",
    "notch_frequency_hz",
    "thd_matlab_percent",
)
#: ``results.json`` keys that :class:`Margins` feeds (docs/metrics.md, ``frequency``).
MARGIN_KEYS = ("gain_margin_db", "phase_margin_deg")

#: Number of harmonic components *including the fundamental* that MATLAB's ``thd(x, fs)`` uses
#: by default ("the fundamental frequency and the first five harmonics", i.e. orders 2..6 in
#: the numerator). :attr:`SineMetrics.thd5_percent` uses the same orders.
MATLAB_THD_NHARM = 6

#: Largest magnitude :func:`read_measured_columns` accepts in a cell: beyond it the squares and
#: sums of squares of the metrics (power, RMS, THD) overflow to inf and every figure is NaN.
MAX_ABS_VALUE = 1e150

#: Fewest samples :func:`read_measured_columns` accepts.
MIN_SAMPLES = 16


class _Frame:
    """``to_frame()`` for the result dataclasses (results are data: every table comes from them)."""

    def to_frame(self):
        """One-row :class:`pandas.DataFrame` of every field (``nan``/``inf`` -> ``None``)."""
        import pandas as pd

        return pd.DataFrame([self.as_dict()])


# ---------------------------------------------------------------------------------------------
# Step response
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class StepMetrics(_Frame):
    """Step-response characteristics (MATLAB ``stepinfo`` semantics).

    The "final value" of the figures is the one they refer to: the commanded final value when
    one is given (``y_final``, else ``reference``), as MATLAB ``stepinfo(y, t, yfinal)``; only
    without either is it the measured end value.

    Attributes
    ----------
    rise_time_s : float
        Time to go from 10 % to 90 % of the way from the initial to the final value. [s]
    overshoot_percent : float
        Largest excursion beyond the final value, in % of ``|final - initial|``. [%]
    settling_time_s : float
        Time, from the step, after which ``|y - final|`` stays within the settling band
        (default 2 % of ``|final - initial|``); ``nan`` if the record ends outside the band
        (e.g. a response that settles off its command by more than the band). [s]
    peak_time_s : float
        Time, from the step, of the largest excursion in the direction of the step. [s]
    steady_state_error : float
        Target minus the measured end value (see :func:`step_metrics`), in signal units;
        ``nan`` when there is no target. [signal unit]
    initial_value : float
        Initial value used (the value before the step). [signal unit]
    final_value : float
        Final value used (the value the figures refer to: the command when given). In
        :meth:`to_dict` (``results.json``) the key ``final_value`` is instead
        :attr:`measured_final_value`. [signal unit]
    peak_value : float
        Value at the peak (the extremum in the direction of the step). [signal unit]
    undershoot_percent : float
        Largest excursion against the direction of the step, beyond the initial value, in % of
        ``|final - initial|``. [%]
    step_time_s : float
        Time at which the step was applied; ``peak_time_s`` and ``settling_time_s`` count from
        it. [s]
    measured_final_value : float
        Mean of the tail of the record (the measured end value). [signal unit]
    """

    rise_time_s: float
    overshoot_percent: float
    settling_time_s: float
    peak_time_s: float
    steady_state_error: float
    initial_value: float
    final_value: float
    peak_value: float
    undershoot_percent: float
    step_time_s: float = 0.0
    measured_final_value: float = math.nan

    def to_dict(self) -> dict:
        """The ``step`` keys of ``results.json`` (docs/metrics.md); ``nan`` -> ``None``.

        ``final_value`` there is the *measured* final value (:attr:`measured_final_value`), shown
        beside the figures that refer to the commanded one.
        """
        out = {k: _jf(getattr(self, k)) for k in STEP_KEYS if k != "final_value"}
        out["final_value"] = _jf(self.measured_final_value)
        return {k: out[k] for k in STEP_KEYS}

    def as_dict(self) -> dict:
        """Every field (``nan`` -> ``None``)."""
        return {k: _jf(v) for k, v in asdict(self).items()}


def _as_record(t, y, name="y"):
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.ndim != 1 or y.ndim != 1 or t.shape != y.shape:
        raise DataError(f"time and {name} must be 1-D arrays of the same length (got {t.shape} and {y.shape})")
    if t.size < 3:
        raise DataError(f"too few samples ({t.size}); need at least 3")
    if not np.all(np.isfinite(t)):
        i = int(np.flatnonzero(~np.isfinite(t))[0])
        raise DataError(f"time is not finite at sample {i}")
    if not np.all(np.isfinite(y)):
        i = int(np.flatnonzero(~np.isfinite(y))[0])
        raise DataError(f"{name} is not finite at sample {i} (t = {t[i]:.6g} s)")
    dt = np.diff(t)
    if np.any(dt <= 0):
        i = int(np.flatnonzero(dt <= 0)[0]) + 1
        raise DataError(f"time is not strictly increasing at sample {i} (t = {t[i]:.6g} s)")
    return t, y


def _crossing_up(tt, s, level):
    """First time ``s`` reaches ``level`` (from below), linearly interpolated; nan if never."""
    idx = np.flatnonzero(s >= level)
    if idx.size == 0:
        return math.nan
    i = int(idx[0])
    if i == 0:
        return float(tt[0])
    s0, s1 = s[i - 1], s[i]
    return float(tt[i - 1] + (level - s0) / (s1 - s0) * (tt[i] - tt[i - 1]))


def _parabolic_peak(x, v, i):
    """Vertex of the parabola through samples ``i-1, i, i+1`` of ``v(x)`` (a maximum at ``i``).

    Returns ``(x_peak, v_peak)``; the sample itself at the ends or when the parabola is not
    concave.
    """
    if i <= 0 or i >= len(v) - 1:
        return float(x[i]), float(v[i])
    xs = np.asarray(x[i - 1 : i + 2], dtype=float)
    vs = np.asarray(v[i - 1 : i + 2], dtype=float)
    x0 = xs[1]
    a, b, c = np.polyfit(xs - x0, vs, 2)
    if not a < 0:
        return float(x[i]), float(v[i])
    xp = -b / (2 * a)
    if not (xs[0] - x0 <= xp <= xs[2] - x0):
        return float(x[i]), float(v[i])
    return float(x0 + xp), float(c - b * b / (4 * a))


def step_metrics(
    t,
    y,
    *,
    y_initial=None,
    y_final=None,
    reference=None,
    step_time=0.0,
    settling_band=0.02,
    rise_limits=(0.1, 0.9),
    tail_fraction=0.05,
) -> StepMetrics:
    """Step-response characteristics of a sampled record, as MATLAB ``stepinfo(y, t, yfinal, yinit)``.

    Parameters
    ----------
    t : array_like
        Sample times, strictly increasing. [s]
    y : array_like
        Response samples. [signal unit, e.g. m]
    y_initial : float, optional
        Value before the step (``yinit``). Default: ``y`` at ``step_time`` (linear
        interpolation). [signal unit]
    y_final : float, optional
        Final value the figures refer to (``yfinal``), normally the commanded one. Default:
        ``reference`` if given, else the measured end value, the mean of ``y`` over the last
        ``tail_fraction`` of the samples after the step. [signal unit]
    reference : float, optional
        Commanded final value: the target of the steady-state error, and the final value of
        the figures when ``y_final`` is not given. [signal unit]
    step_time : float, optional
        Time at which the step is applied; samples before it are ignored. [s]
    settling_band : float, optional
        Settling band as a fraction of ``|y_final - y_initial|`` (MATLAB
        ``SettlingTimeThreshold``). [1]
    rise_limits : (float, float), optional
        Fractions of the step between which the rise time is measured (MATLAB
        ``RiseTimeLimits``). [1]
    tail_fraction : float, optional
        Fraction of the post-step samples averaged for the measured end value. [1]

    Returns
    -------
    StepMetrics

    Raises
    ------
    DataError
        Bad arrays (shape, non-finite, time not increasing), ``step_time`` outside the record,
        or no step (``y_final == y_initial``).

    Notes
    -----
    With ``y0 = y_initial``, ``yf = y_final`` and the normalised progress
    ``s(t) = (y(t) - y0) / (yf - y0)`` (so negative steps, e.g. retract, give the same figures
    as the mirrored positive step):

    - rise time ``t(s = 0.9) - t(s = 0.1)``, each the *first* crossing, linearly interpolated
      between the samples that bracket it;
    - overshoot ``100 max(0, max s - 1)`` and undershoot ``100 max(0, -min s)`` [%];
    - peak time: the time of ``max s`` refined by the parabola through the three samples around
      it (the peak value and the overshoot use the refined value);
    - settling time: the last time ``|s - 1|`` leaves ``settling_band``, interpolated
      between the samples on either side of the boundary; ``nan`` when the last sample is
      still outside the band;
    - steady-state error: ``reference - y_end`` where ``y_end`` is the measured end value (mean
      of the tail, :attr:`StepMetrics.measured_final_value`); without ``reference`` it is
      ``y_final - y_end`` when ``y_final`` is given (the stated target minus what the record
      reached) and ``nan`` otherwise. The sign is target (command) minus measured in both cases:
      positive when the response stops short of its command.

    Because every figure refers to the commanded final value, a response that settles off its
    command shows it: one that creeps to 0.89 of a unit command has no overshoot, no rise time
    (it never reaches 0.9), no settling time (it never enters the 2 % band) and a steady-state
    error of 0.11 — not a small overshoot about its own end value.

    These are the definitions of the MATLAB ``stepinfo`` documentation (Control System
    Toolbox, "stepinfo: rise time, settling time, and other step-response characteristics",
    Algorithms) with ``yinit`` and ``yfinal`` given explicitly. Unlike ``control.step_info``
    (python-control), which has no initial value and quantises every time to the sample grid,
    every time here is interpolated.
    """
    t, y = _as_record(t, y)
    step_time = float(step_time)
    if not (t[0] - 1e-12 * max(1.0, abs(t[0])) <= step_time < t[-1]):
        raise DataError(f"step time {step_time:.6g} s is outside the record [{t[0]:.6g}, {t[-1]:.6g}] s")
    lo, hi = (float(v) for v in rise_limits)
    if not 0.0 <= lo < hi <= 1.0:
        raise DataError(f"rise limits must satisfy 0 <= low < high <= 1, got {rise_limits}")
    if not 0.0 < settling_band < 1.0:
        raise DataError(f"settling band must be in (0, 1), got {settling_band}")

    y_at_step = float(np.interp(step_time, t, y))
    keep = t > step_time
    tt = np.concatenate(([step_time], t[keep]))
    yy = np.concatenate(([y_at_step], y[keep]))
    n_tail = max(1, int(round(tail_fraction * (yy.size - 1))))
    y_end = float(np.mean(yy[-n_tail:]))

    y0 = y_at_step if y_initial is None else float(y_initial)
    if y_final is not None:
        yf = float(y_final)
    elif reference is not None:
        yf = float(reference)
    else:
        yf = y_end
    delta = yf - y0
    if not math.isfinite(delta) or delta == 0.0:
        raise DataError(
            f"no step: the final value ({yf:.6g}) equals the initial value ({y0:.6g}); give the initial or final value"
        )
    s = (yy - y0) / delta

    t_lo = _crossing_up(tt, s, lo)
    t_hi = _crossing_up(tt, s, hi)
    rise = t_hi - t_lo if math.isfinite(t_lo) and math.isfinite(t_hi) else math.nan

    i_pk = int(np.argmax(s))
    t_pk, s_pk = _parabolic_peak(tt, s, i_pk)
    overshoot = 100.0 * max(0.0, s_pk - 1.0)
    undershoot = 100.0 * max(0.0, -float(np.min(s)))

    err = np.abs(s - 1.0)
    outside = np.flatnonzero(err > settling_band)
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] == err.size - 1:
        settling = math.nan
    else:
        i = int(outside[-1])
        e0, e1 = err[i], err[i + 1]
        settling = float(tt[i] + (e0 - settling_band) / (e0 - e1) * (tt[i + 1] - tt[i])) - step_time

    if reference is not None:
        sse = float(reference) - y_end
    elif y_final is not None:
        sse = float(y_final) - y_end
    else:
        sse = math.nan

    return StepMetrics(
        rise_time_s=rise,
        overshoot_percent=overshoot,
        settling_time_s=settling,
        peak_time_s=t_pk - step_time,
        steady_state_error=sse,
        initial_value=y0,
        final_value=yf,
        peak_value=y0 + delta * s_pk,
        undershoot_percent=undershoot,
        step_time_s=step_time,
        measured_final_value=y_end,
    )


# ---------------------------------------------------------------------------------------------
# Sine response
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SineMetrics(_Frame):
    """Distortion, amplitude and phase of a (steady) sine response.

    Attributes
    ----------
    thd_percent : float
        THD over the analysis bandwidth: harmonics 2..``harmonics_used`` (every harmonic up to
        ``max_harmonic_hz``, default 500 Hz, as Simulink's FFT analysis with a maximum
        frequency), RMS over the fundamental. This is the ``thd_percent`` of ``results.json``. [%]
    thd5_percent : float
        THD of the first five harmonics above the fundamental only (orders 2..6), the
        MATLAB ``thd(x, fs)`` default (``nharm = 6`` components including the fundamental); the
        "5" counts the harmonics, not the highest order. ``thd_matlab_percent`` in
        ``results.json``. [%]
    harmonics_used : int
        Highest harmonic order in ``thd_percent``. [1]
    distortion_percent : float
        IEC 60068-2-6 distortion ``sqrt(a_tot^2 - a_1^2) / a_1`` with DC removed, of the signal
        given (displacement in the paper; acceleration in IEC 60068-2-6). [%]
    amplitude : float
        Peak amplitude of the fundamental. [signal unit]
    phase_deg : float
        Phase of the fundamental, as ``amplitude * sin(2 pi f t + phase)`` with ``t`` the
        record's own time axis. [deg]
    amplitude_ratio : float
        Fundamental amplitude over the reference's fundamental amplitude (``nan`` without a
        reference). [1]
    phase_lag_deg : float
        Phase of the reference's fundamental minus the signal's, wrapped to (-180, 180]
        (positive: the signal lags; ``nan`` without a reference). [deg]
    fundamental_hz : float
        Fundamental frequency analysed. [Hz]
    cycles_used : int
        Whole cycles of the fundamental in the analysis window. [1]
    dc : float
        Mean (DC) value over the analysis window. [signal unit]
    coherent : bool
        Whether the whole-cycle window holds an integer number of samples (then a rectangular
        window and FFT bins are exact).
    method : str
        ``"dft"`` or ``"bands"`` (see :func:`sine_metrics`).
    window : str
        The window used: ``"rectangular"``, ``"hann"``.
    harmonic_amplitudes : tuple of float
        Peak amplitudes of harmonics 1..K that were evaluated (index 0 is the fundamental).
        [signal unit]
    """

    thd_percent: float
    thd5_percent: float
    harmonics_used: int
    distortion_percent: float
    amplitude: float
    phase_deg: float
    amplitude_ratio: float
    phase_lag_deg: float
    fundamental_hz: float
    cycles_used: int
    dc: float
    coherent: bool = False
    method: str = "dft"
    window: str = "rectangular"
    harmonic_amplitudes: tuple = ()

    def to_dict(self, *, distortion_accel_percent=None, notch_frequency_hz=None) -> dict:
        """The ``sine`` keys of ``results.json`` (docs/metrics.md); ``nan`` -> ``None``.

        ``distortion_accel_percent`` and ``notch_frequency_hz`` are not properties of one
        signal; the caller passes them (``None`` when not computed). ``thd_matlab_percent`` is
        :attr:`thd5_percent` (harmonics 2..6, MATLAB ``thd`` parity).
        """
        return {
            "thd_percent": _jf(self.thd_percent),
            "distortion_percent": _jf(self.distortion_percent),
            "distortion_accel_percent": _jf(distortion_accel_percent),
            "amplitude_ratio": _jf(self.amplitude_ratio),
            "phase_lag_deg": _jf(self.phase_lag_deg),
            "notch_frequency_hz": _jf(notch_frequency_hz),
            "thd_matlab_percent": _jf(self.thd5_percent),
        }

    def as_dict(self) -> dict:
        """Every field (``nan`` -> ``None``; ``harmonic_amplitudes`` as a list)."""
        out = {}
        for k, v in asdict(self).items():
            if isinstance(v, (bool, str)):
                out[k] = v
            elif isinstance(v, (tuple, list)):
                out[k] = [_jf(a) for a in v]
            elif isinstance(v, int):
                out[k] = v
            else:
                out[k] = _jf(v)
        return out


def _uniform_fs(t, rel_tol=0.01):
    """Sample rate of a uniformly sampled time axis; DataError otherwise."""
    dt = np.diff(t)
    dt_mean = (t[-1] - t[0]) / (t.size - 1)
    dev = np.abs(dt - dt_mean)
    if np.max(dev) > rel_tol * dt_mean:
        i = int(np.argmax(dev)) + 1
        raise DataError(
            f"time is not uniformly sampled at sample {i} (step {dt[i - 1]:.6g} s vs mean {dt_mean:.6g} s)"
        )
    return 1.0 / dt_mean


def _periodic_hann(m):
    n = np.arange(m)
    return 0.5 - 0.5 * np.cos(2.0 * np.pi * n / m)


def _harmonic_dft(x, t0, fs, f1, k_max):
    """Complex sums ``sum_n x_n exp(-j 2 pi k f1 (t0 + n/fs))`` for ``k = 0..k_max``.

    Exact-frequency DFT at the harmonics (a chirp-z transform), phase-referenced to ``t = 0``.
    """
    from scipy.signal import czt

    w = np.exp(-2j * np.pi * f1 / fs)
    s = czt(x, m=k_max + 1, w=w, a=1.0)
    k = np.arange(k_max + 1)
    return s * np.exp(-2j * np.pi * k * f1 * t0)


def _select_window(t, y, f1, fs, settle_time, settle_cycles):
    """The analysis window: the last whole cycles after the settling time."""
    if not (math.isfinite(f1) and f1 > 0):
        raise DataError(f"the fundamental frequency must be > 0 Hz, got {f1}")
    i0 = _settle_index(t, f1, settle_time, settle_cycles, fs)
    n_avail = t.size - i0
    cycles = int(math.floor(n_avail * f1 / fs + 1e-9))
    if cycles < 1:
        raise DataError(
            f"less than one whole cycle of {f1:.6g} Hz after {t[min(i0, t.size - 1)] - t[0]:.6g} s of settling "
            f"({n_avail} samples at {fs:.6g} Hz)"
        )
    m_exact = cycles * fs / f1
    m = int(round(m_exact))
    m = min(m, n_avail)
    coherent = abs(m_exact - m) <= 1e-6
    return t[i0:], y[i0:], cycles, coherent, m


def _analyse(t, y, f1, *, settle_time=None, settle_cycles=None, k_max=6, method="dft", band_bins=3):
    """Harmonic analysis core. Returns a dict with the complex harmonic amplitudes ``c[k]``
    (``y ~ Re(c_k exp(j 2 pi k f1 t))``, ``c[0]`` = DC), total AC power, and window facts."""
    t, y = _as_record(t, y)
    fs = _uniform_fs(t)
    f1 = float(f1)
    if not (math.isfinite(f1) and f1 > 0):
        raise DataError(f"the fundamental frequency must be > 0 Hz, got {f1}")
    k_nyq = int(math.ceil(fs / 2.0 / f1)) - 1  # highest harmonic strictly below Nyquist
    if k_nyq < 1:
        raise DataError(f"the fundamental {f1:.6g} Hz is not below the Nyquist frequency {fs / 2:.6g} Hz")
    k_max = max(1, min(int(k_max), k_nyq))
    tp, yp, cycles, coherent, m = _select_window(t, y, f1, fs, settle_time, settle_cycles)
    ts, ys = tp[-m:], yp[-m:]
    w = np.ones(m)
    if method == "dft":
        if coherent:
            spec = np.fft.rfft(ys) / m
            k = np.arange(k_max + 1)
            c = spec[k * cycles] * np.exp(-2j * np.pi * k * f1 * ts[0])
            c[1:] *= 2.0
            dc = c[0].real
            power = float(np.mean((ys - dc) ** 2))
            window = "rectangular"
        else:
            if cycles >= 2:
                # Hann window of exactly C / f1 seconds ending at the last sample, evaluated at
                # the sample times: the window (and its slope) vanish at both ends, so the sums
                # are accurate quadratures of the continuous-time integrals over whole cycles
                # even though the window's ends fall between samples.
                span = cycles / f1
                t_a = tp[-1] - span
                keep = tp >= t_a
                ts, ys = tp[keep], yp[keep]
                w = 0.5 - 0.5 * np.cos(2.0 * np.pi * (ts - t_a) / span)
                window = "hann"
            else:
                window = "rectangular"
            sw = float(np.sum(w))
            dc = float(np.sum(w * ys) / sw)
            c = _harmonic_dft((ys - dc) * w, ts[0], fs, f1, k_max) / sw
            c[1:] *= 2.0
            c[0] = dc
            power = float(np.sum(w * (ys - dc) ** 2) / sw)
        amps = np.abs(c[1:])
    elif method == "bands":
        # whole post-settling record, Hann window, power summed over +-band_bins around each
        # harmonic (Parseval); needs harmonics at least 2*band_bins+1 bins apart.
        ts, ys = _post_settle(t, y, f1, settle_time, settle_cycles, fs)
        m = ys.size
        cycles = int(math.floor(m * f1 / fs + 1e-9))
        coherent = False
        spacing = m * f1 / fs
        if spacing < 2 * band_bins + 1:
            raise DataError(
                f"method 'bands' needs at least {2 * band_bins + 1} cycles in the record, got {spacing:.3g}"
            )
        w = _periodic_hann(m)
        window = "hann"
        sw, sw2 = float(np.sum(w)), float(np.sum(w * w))
        dc = float(np.sum(w * ys) / sw)
        spec = np.fft.rfft(w * (ys - dc))
        p = np.abs(spec) ** 2
        amps = np.empty(k_max)
        for k in range(1, k_max + 1):
            centre = int(round(k * spacing))
            lo, hi = max(1, centre - band_bins), min(p.size - 1, centre + band_bins)
            e = float(np.sum(p[lo : hi + 1]))
            amps[k - 1] = math.sqrt(4.0 * e / (m * sw2))
        power = float(np.sum(w * w * (ys - dc) ** 2) / sw2)
        c = np.zeros(k_max + 1, dtype=complex)
        c[0] = dc
        c[1:] = amps
    else:
        raise ValueError(f"unknown method {method!r}; use 'dft' or 'bands'")
    return {
        "c": c,
        "amps": amps,
        "dc": float(dc),
        "power": power,
        "cycles": cycles,
        "coherent": bool(coherent),
        "window": window,
        "k_max": k_max,
        "k_nyq": k_nyq,
        "fs": fs,
        "ts": ts,
        "ys": ys,
        "w": w,
    }


def _settle_index(t, f1, settle_time, settle_cycles, fs):
    """First sample after the settling time (the larger of ``settle_time`` [s] and
    ``settle_cycles`` periods of ``f1``), to half a sample."""
    skip = 0.0
    if settle_time is not None:
        skip = max(skip, float(settle_time))
    if settle_cycles is not None:
        skip = max(skip, float(settle_cycles) / f1)
    return int(np.searchsorted(t, t[0] + skip - 0.5 / fs))


def _post_settle(t, y, f1, settle_time, settle_cycles, fs):
    i0 = _settle_index(t, f1, settle_time, settle_cycles, fs)
    return t[i0:], y[i0:]


def _n_thd(max_harmonic_hz, n_harmonics, f1):
    if n_harmonics is not None:
        h = int(n_harmonics)
        if h < 2:
            raise DataError(f"n_harmonics must be >= 2, got {n_harmonics}")
        return h
    h = int(math.floor(float(max_harmonic_hz) / f1 + 1e-9))
    return max(h, 2)


def _thd_from(amps, h):
    a1 = amps[0]
    if not a1 > 0:
        raise DataError("the fundamental has zero amplitude")
    return 100.0 * math.sqrt(float(np.sum(amps[1:h] ** 2))) / a1


def _wrap_deg(x):
    """Wrap an angle to (-180, 180]. [deg]"""
    r = math.fmod(x, 360.0)
    if r <= -180.0:
        r += 360.0
    elif r > 180.0:
        r -= 360.0
    return r


def sine_metrics(
    t,
    y,
    fundamental_hz,
    *,
    reference=None,
    settle_time=None,
    settle_cycles=None,
    max_harmonic_hz=500.0,
    n_harmonics=None,
    method="dft",
) -> SineMetrics:
    """THD, IEC 60068-2-6 distortion, amplitude and phase of a sine response.

    Works on any signal: displacement (the paper's THD), acceleration (IEC 60068-2-6's
    distortion), current...

    Parameters
    ----------
    t : array_like
        Uniformly spaced sample times. [s]
    y : array_like
        The signal. [signal unit]
    fundamental_hz : float
        Fundamental (command) frequency. [Hz]
    reference : array_like, optional
        The command on the same time axis; gives ``amplitude_ratio`` and ``phase_lag_deg``.
        [reference unit]
    settle_time : float, optional
        Time from the start of the record to skip as transient. [s]
    settle_cycles : float, optional
        The same in cycles of the fundamental (the larger of the two is used). Default: nothing
        skipped. [1]
    max_harmonic_hz : float, optional
        Analysis bandwidth of ``thd_percent``: every harmonic ``k f1 <= max_harmonic_hz`` (and
        below Nyquist) is included. [Hz]
    n_harmonics : int, optional
        Highest harmonic order of ``thd_percent``; overrides ``max_harmonic_hz``. [1]
    method : {"dft", "bands"}, optional
        How the harmonic amplitudes of ``thd_percent`` and ``thd5_percent`` are estimated.
        ``"dft"`` (default): see Notes. ``"bands"``: Hann window over the whole post-settling
        record and the power summed over +-3 FFT bins around each harmonic (Parseval); it needs
        at least 7 cycles and is a cross-check that tolerates a slightly wrong fundamental. The
        other figures (distortion, amplitude, phase, DC) always come from the ``"dft"``
        analysis, because the IEC figure subtracts two nearly equal powers and a band sum
        misses ~1e-4 of a tone's energy.

    Returns
    -------
    SineMetrics

    Raises
    ------
    DataError
        Non-uniform time, less than one whole cycle after settling, fundamental at or above
        Nyquist, a zero fundamental.

    Notes
    -----
    Analysis window (``"dft"``): the last ``C`` whole cycles of the record after the settling
    time, ``C = floor(N f1 / fs)``, i.e. ``M = round(C fs / f1)`` samples.

    - Coherent record (``C fs / f1`` an integer): rectangular window, the harmonics are FFT bins
      ``k C`` and the results are exact.
    - Otherwise (a non-integer number of samples per cycle, or a fundamental between FFT bins),
      with ``C >= 2``: a Hann window of exactly ``C / f1`` seconds ending at the last sample,
      evaluated at the sample times (its ends fall between samples), and the DFT evaluated *at
      the exact harmonic frequencies* ``k f1`` (chirp-z transform) after removing the
      window-weighted mean. Over whole cycles the Hann kernel is zero at DC and at every other
      harmonic, and because the window and its slope vanish at both ends the sums are
      high-order quadratures of the continuous-time integrals: the tests reach 1e-8 % on THD.
      With a single cycle (``C = 1``) a rectangular window of ``round(fs / f1)`` samples is
      used instead (the Hann kernel is not zero one bin away).

    With the complex amplitudes ``c_k`` (``y ~ c_0 + sum Re(c_k exp(j 2 pi k f1 t))``) and
    ``A_k = |c_k|``:

    - ``thd_percent = 100 sqrt(sum_{k=2..H} A_k^2) / A_1`` with ``H`` set by
      ``max_harmonic_hz`` (docs/metrics.md; Simulink "FFT Analysis" with a maximum
      frequency);
    - ``thd5_percent``: the same with ``k = 2..6`` (MATLAB ``thd`` default of six components
      including the fundamental, "the fundamental frequency and the first five harmonics");
    - ``distortion_percent = 100 sqrt(a_tot^2 - a_1^2) / a_1`` (IEC 60068-2-6, "acceleration
      distortion"), ``a_tot`` the RMS of the whole signal with its mean removed (all frequencies
      up to Nyquist, including non-harmonic content), ``a_1 = A_1 / sqrt 2`` the RMS of the
      fundamental. With the Hann window ``a_tot^2`` is the Hann-weighted mean of
      ``(y - c_0)^2``, which over whole cycles equals the plain mean for periodic signals;
    - phase: ``y_1 = A_1 sin(2 pi f1 t + phase)``; the phase lag is
      ``phase(reference) - phase(y)``.

    A DC offset changes none of the figures except ``dc``.
    """
    f1 = float(fundamental_hz)
    h = _n_thd(max_harmonic_hz, n_harmonics, f1) if math.isfinite(f1) and f1 > 0 else 2
    k_max = max(h, MATLAB_THD_NHARM)
    res = _analyse(t, y, f1, settle_time=settle_time, settle_cycles=settle_cycles, k_max=k_max, method="dft")
    amps = res["amps"]
    if method == "bands":
        amps_thd = _analyse(t, y, f1, settle_time=settle_time, settle_cycles=settle_cycles, k_max=k_max,
                            method="bands")["amps"]
    elif method == "dft":
        amps_thd = amps
    else:
        raise ValueError(f"unknown method {method!r}; use 'dft' or 'bands'")
    h_used = min(h, res["k_max"])
    thd_full = _thd_from(amps_thd, h_used)
    thd5 = _thd_from(amps_thd, min(MATLAB_THD_NHARM, res["k_max"]))
    a1_rms2 = amps[0] ** 2 / 2.0
    dist = 100.0 * math.sqrt(max(res["power"] - a1_rms2, 0.0) / a1_rms2)
    c1 = res["c"][1]
    phase = _wrap_deg(math.degrees(np.angle(c1)) + 90.0)

    ratio = lag = math.nan
    if reference is not None:
        ref = np.asarray(reference, dtype=float)
        if ref.shape != np.shape(y):
            raise DataError(f"reference has shape {ref.shape}, the signal {np.shape(y)}")
        rres = _analyse(t, ref, f1, settle_time=settle_time, settle_cycles=settle_cycles, k_max=1, method="dft")
        rc1 = rres["c"][1]
        if abs(rc1) > 0:
            ratio = float(abs(c1) / abs(rc1))
            lag = _wrap_deg(math.degrees(np.angle(rc1) - np.angle(c1)))
    return SineMetrics(
        thd_percent=thd_full,
        thd5_percent=thd5,
        harmonics_used=int(h_used),
        distortion_percent=dist,
        amplitude=float(amps[0]),
        phase_deg=phase,
        amplitude_ratio=ratio,
        phase_lag_deg=lag,
        fundamental_hz=f1,
        cycles_used=int(res["cycles"]),
        dc=float(res["dc"]),
        coherent=res["coherent"],
        method=method,
        window=res["window"] if method == "dft" else "hann",
        harmonic_amplitudes=tuple(float(a) for a in amps_thd),
    )


def thd(x, fs, f1, *, max_harmonic_hz=500.0, n_harmonics=None, settle_cycles=None) -> float:
    """Total harmonic distortion of a uniformly sampled signal, in percent.

    Parameters
    ----------
    x : array_like
        Signal samples, the first at ``t = 0``. [signal unit]
    fs : float
        Sample rate. [Hz]
    f1 : float
        Fundamental frequency. [Hz]
    max_harmonic_hz : float, optional
        Harmonics up to this frequency are summed (default 500 Hz). [Hz]
    n_harmonics : int, optional
        Highest harmonic order instead (``n_harmonics=6`` gives MATLAB ``thd`` parity). [1]
    settle_cycles : float, optional
        Leading cycles skipped. [1]

    Returns
    -------
    float
        ``100 sqrt(sum_{k=2..H} A_k^2) / A_1``. [%]

    Notes
    -----
    See :func:`sine_metrics` for the window and the harmonic estimates.
    """
    x = np.asarray(x, dtype=float)
    t = np.arange(x.size) / float(fs)
    return sine_metrics(
        t, x, f1, max_harmonic_hz=max_harmonic_hz, n_harmonics=n_harmonics, settle_cycles=settle_cycles
    ).thd_percent


def iec_distortion(x, fs, f1, *, settle_cycles=None) -> float:
    """IEC 60068-2-6 distortion ``d = sqrt(a_tot^2 - a_1^2) / a_1`` in percent, DC removed.

    Parameters
    ----------
    x : array_like
        Signal samples (acceleration for IEC 60068-2-6), the first at ``t = 0``. [signal unit]
    fs : float
        Sample rate. [Hz]
    f1 : float
        Driving frequency. [Hz]
    settle_cycles : float, optional
        Leading cycles skipped. [1]

    Returns
    -------
    float
        Distortion. [%]

    Notes
    -----
    ``a_tot`` is the RMS of the whole signal with its mean removed and ``a_1`` the RMS of the
    component at the driving frequency (IEC 60068-2-6, definition of acceleration distortion;
    its limit for sine testing is 25 %). See :func:`sine_metrics`.
    """
    x = np.asarray(x, dtype=float)
    t = np.arange(x.size) / float(fs)
    return sine_metrics(t, x, f1, settle_cycles=settle_cycles, n_harmonics=2).distortion_percent


def acceleration_distortion(
    t, x, fundamental_hz, *, settle_time=None, settle_cycles=None, max_frequency_hz=500.0
) -> float:
    """IEC 60068-2-6 distortion of the *acceleration* ``d^2x/dt^2``, from a displacement record.

    Parameters
    ----------
    t : array_like
        Uniformly spaced sample times. [s]
    x : array_like
        Displacement. [m]
    fundamental_hz : float
        Driving frequency. [Hz]
    settle_time, settle_cycles : float, optional
        As in :func:`sine_metrics`. [s], [1]
    max_frequency_hz : float, optional
        Bandwidth of the acceleration: content above it is left out, because double
        differentiation weights noise by ``f^4``. [Hz]

    Returns
    -------
    float
        Acceleration distortion. [%]

    Notes
    -----
    Differentiation multiplies the component at ``f`` by ``(2 pi f)^2``, so with the harmonic
    amplitudes ``A_k`` of the displacement (as in :func:`sine_metrics`) and the power ``P(f)``
    of what is left after removing DC and all harmonics (Hann-windowed periodogram of the
    residual)::

        d_acc^2 = [ sum_{k=2..K} k^4 A_k^2 / 2 + sum_{0 < f <= f_max} (f / f1)^4 P(f) ] / (A_1^2 / 2)

    with ``K f1 <= f_max``. The harmonic part is exact; the residual part is weighted bin by
    bin. The engine normally has the acceleration itself and calls :func:`sine_metrics` on it.
    """
    f1 = float(fundamental_hz)
    k_max = max(1, int(math.floor(float(max_frequency_hz) / f1 + 1e-9)))
    res = _analyse(t, x, f1, settle_time=settle_time, settle_cycles=settle_cycles, k_max=k_max, method="dft")
    c, ts, ys, fs = res["c"], res["ts"], res["ys"], res["fs"]
    k_max = res["k_max"]
    a1 = abs(c[1])
    if not a1 > 0:
        raise DataError("the fundamental has zero amplitude")
    # residual: remove DC and every evaluated harmonic (Horner-free recurrence z^k)
    z = np.exp(2j * np.pi * f1 * ts)
    zk = np.ones_like(z)
    fit = np.full(ys.size, c[0].real)
    for k in range(1, k_max + 1):
        zk = zk * z
        fit += (c[k] * zk).real
    r = ys - fit
    m = r.size
    w = res["w"] if res["window"] == "hann" else _periodic_hann(m)
    spec = np.fft.rfft(w * r)
    f = np.fft.rfftfreq(m, 1.0 / fs)
    p = 2.0 * np.abs(spec) ** 2 / (m * np.sum(w * w))  # one-sided power per bin
    if m % 2 == 0:
        p[-1] /= 2.0
    sel = (f > 0) & (f <= max_frequency_hz)
    resid = float(np.sum((f[sel] / f1) ** 4 * p[sel]))
    k = np.arange(2, k_max + 1)
    harm = float(np.sum(k**4 * np.abs(c[2:]) ** 2 / 2.0))
    return 100.0 * math.sqrt((harm + resid) / (a1**2 / 2.0))


def estimate_fundamental(t, y, *, f_min_hz=None, f_max_hz=None) -> float:
    """Frequency of the largest spectral peak of a record (the fundamental of a sine response).

    Parameters
    ----------
    t : array_like
        Uniformly spaced sample times. [s]
    y : array_like
        The signal. [signal unit]
    f_min_hz, f_max_hz : float, optional
        Search range. Default: from two frequency bins (``2 fs / N``, to stay off the DC lobe)
        to Nyquist. [Hz]

    Returns
    -------
    float
        The estimated frequency. [Hz]

    Notes
    -----
    1. Hann-windowed, 8x zero-padded periodogram; its largest peak in the range, refined by
       maximising ``|sum_n w_n (y_n - mean) exp(-j 2 pi f t_n)|`` over +-1 padded bin (bounded
       Brent search).
    2. When the record holds at least 2 cycles, two phase-slope corrections: the phase of the
       fundamental is measured (as in :func:`sine_metrics`) over the first and the second half of
       the record, and ``f += (phi_2 - phi_1) / (2 pi (t_2 - t_1))`` with ``t_i`` the centres of
       the two windows. This removes the bias that the harmonics' leakage leaves in step 1
       (about 1e-4 bin); for a clean periodic record the result is exact to ~1e-9 relative.

    The largest peak is the fundamental unless a harmonic or another tone is larger.
    """
    from scipy.optimize import minimize_scalar

    t, y = _as_record(t, y)
    fs = _uniform_fs(t)
    n = y.size
    x = y - np.mean(y)
    w = _periodic_hann(n)
    nfft = 1 << int(math.ceil(math.log2(8 * n)))
    spec = np.abs(np.fft.rfft(w * x, nfft))
    f = np.fft.rfftfreq(nfft, 1.0 / fs)
    lo = 2.0 * fs / n if f_min_hz is None else max(float(f_min_hz), fs / nfft)
    hi = fs / 2.0 if f_max_hz is None else float(f_max_hz)
    sel = np.flatnonzero((f >= lo) & (f <= hi))
    if sel.size == 0 or not np.any(spec[sel] > 0):
        raise DataError("no spectral peak to take as the fundamental (record too short or constant)")
    i = int(sel[np.argmax(spec[sel])])
    tr = t - t[0]
    xw = w * x

    def neg_mag(fr):
        return -abs(np.sum(xw * np.exp(-2j * np.pi * fr * tr)))

    df = fs / nfft
    out = minimize_scalar(neg_mag, bounds=(max(f[i] - df, df / 10), f[i] + df), method="bounded",
                          options={"xatol": df * 1e-6})
    f1 = float(out.x)

    half = n // 2
    for _ in range(2):
        if n * f1 / fs < 2:
            break
        parts = []
        for sl in (slice(0, half), slice(half, n)):
            r = _analyse(t[sl], y[sl], f1, k_max=1)
            centre = float(np.sum(r["w"] * r["ts"]) / np.sum(r["w"]))
            parts.append((np.angle(r["c"][1]), centre))
        (p1, c1), (p2, c2) = parts
        dphi = (p2 - p1 + np.pi) % (2 * np.pi) - np.pi
        f1 = f1 + float(dphi / (2 * np.pi * (c2 - c1)))
    return f1


# ---------------------------------------------------------------------------------------------
# Frequency-response figures
# ---------------------------------------------------------------------------------------------


def _fr(f_hz, H):
    f = np.asarray(f_hz, dtype=float)
    h = np.asarray(H, dtype=complex)
    if f.ndim != 1 or h.shape != f.shape or f.size < 2:
        raise DataError(f"frequency and response must be 1-D arrays of the same length >= 2 (got {f.shape}, {h.shape})")
    if not (np.all(np.isfinite(f)) and np.all(np.isfinite(h))):
        raise DataError("frequency response contains non-finite values")
    if np.any(f <= 0) or np.any(np.diff(f) <= 0):
        raise DataError("frequencies must be positive and strictly increasing")
    return f, h


def _db(h):
    with np.errstate(divide="ignore"):
        return 20.0 * np.log10(np.abs(h))


def _phase_deg(h):
    """Unwrapped phase in degrees, shifted by a multiple of 360 so the first lies in (-180, 180]."""
    ph = np.degrees(np.unwrap(np.angle(h)))
    return ph - 360.0 * np.round((ph[0] - _wrap_deg(ph[0])) / 360.0)


def _cross_first_below(lf, v, level):
    """First log-frequency where ``v`` falls to ``level`` from above, linearly interpolated."""
    idx = np.flatnonzero(v <= level)
    if idx.size == 0:
        return math.nan
    i = int(idx[0])
    if i == 0:
        return math.nan  # already below at the first frequency: no crossing in the data
    v0, v1 = v[i - 1], v[i]
    return float(lf[i - 1] + (v0 - level) / (v0 - v1) * (lf[i] - lf[i - 1]))


def resonance(f_hz, H, *, min_prominence_db=0.01):
    """Resonance frequency and peak gain of a frequency response.

    Parameters
    ----------
    f_hz : array_like
        Frequencies, positive and increasing. [Hz]
    H : array_like of complex
        Response at those frequencies. [1]
    min_prominence_db : float, optional
        A peak must stand out by this much above the low-frequency plateau and above its
        surroundings (rejects numerical ripple). [dB]

    Returns
    -------
    (float, float)
        ``(f_r_hz, peak_db)``: frequency [Hz] and gain ``20 log10 |H|`` [dB] of the resonance;
        ``(nan, nan)`` when there is no resonant peak (e.g. an overdamped response, or the
        largest gain at an end of the data).

    Notes
    -----
    Rule: among the interior local maxima of ``|H|`` in dB whose prominence (scipy
    ``find_peaks``) is at least ``min_prominence_db`` and whose gain exceeds the gain at the
    lowest frequency (the low-frequency plateau) by at least ``min_prominence_db``, take the
    largest. Refine it on ``1/|H|^2`` as a function of ``f^2``, interpolated with a not-a-knot
    cubic spline through up to 7 samples around the largest one: for a second-order resonance
    ``1/|H|^2 = (1 - u)^2 + 4 zeta^2 u`` with ``u = (f/f_n)^2`` is a parabola, which the
    spline reproduces, so the refinement is exact there on any grid and close for a response
    dominated by one mode (1e-5 relative at 33 points per decade in the tests). For a second-order system ``1 / (1 + 2 zeta s/w_n + (s/w_n)^2)`` this
    gives ``f_r = f_n sqrt(1 - 2 zeta^2)`` and ``|H|max = 1 / (2 zeta sqrt(1 - zeta^2))`` for
    ``zeta < 1/sqrt 2`` (e.g. Ogata, *Modern Control Engineering*, resonant peak and frequency).
    """
    from scipy.signal import find_peaks

    f, h = _fr(f_hz, H)
    db = _db(h)
    peaks, _ = find_peaks(db, prominence=min_prominence_db)
    peaks = peaks[db[peaks] >= db[0] + min_prominence_db]
    if peaks.size == 0:
        return math.nan, math.nan
    i = int(peaks[np.argmax(db[peaks])])
    # 1/|H|^2 of a second-order resonance is exactly a parabola in f^2: refine there, with a
    # not-a-knot cubic spline through up to 7 samples around the peak (which reproduces a
    # parabola exactly), minimised between the two neighbours of the largest sample
    from scipy.interpolate import CubicSpline
    from scipy.optimize import minimize_scalar

    lo, hi = max(0, i - 3), min(f.size, i + 4)
    u, g = f[lo:hi] ** 2, 1.0 / np.abs(h[lo:hi]) ** 2
    if u.size < 4:
        return float(f[i]), float(db[i])
    spline = CubicSpline(u, g)
    j = i - lo
    span = u[j + 1] - u[j - 1]
    out = minimize_scalar(spline, bounds=(u[j - 1], u[j + 1]), method="bounded", options={"xatol": span * 1e-12})
    if not (out.fun > 0 and out.fun <= g[j]):
        return float(f[i]), float(db[i])
    return float(math.sqrt(out.x)), float(-10.0 * math.log10(out.fun))


def bandwidth_3db(f_hz, H, ref="dc", *, drop_db=3.0):
    """−3 dB bandwidth: the first frequency where the gain falls ``drop_db`` below a reference.

    Parameters
    ----------
    f_hz : array_like
        Frequencies, positive and increasing. [Hz]
    H : array_like of complex
        Response. [1]
    ref : {"dc", "max"} or float, optional
        ``"dc"``: the gain at the lowest frequency given (the low-frequency value, which must
        be on the plateau); ``"max"``: the largest gain; a number: a reference level. [dB]
    drop_db : float, optional
        The drop. 3 dB (gain 0.7079) is MATLAB ``bandwidth``'s definition; ``10 log10 2``
        = 3.0103 dB is the half-power point. [dB]

    Returns
    -------
    float
        Bandwidth; ``nan`` if the gain never falls that far within the data. [Hz]

    Notes
    -----
    Interpolated linearly in (``log10 f``, dB) between the two samples that bracket the
    crossing. For a first-order lag ``1 / (1 + s tau)``: ``f = sqrt(10^(drop/10) - 1) / (2 pi tau)``,
    ``1 / (2 pi tau)`` at the half-power point.
    """
    f, h = _fr(f_hz, H)
    db = _db(h)
    if isinstance(ref, str):
        if ref == "dc":
            ref_db = db[0]
        elif ref == "max":
            ref_db = float(np.max(db))
        else:
            raise ValueError(f"ref must be 'dc', 'max' or a level in dB, got {ref!r}")
    else:
        ref_db = float(ref)
    lf = _cross_first_below(np.log10(f), db, ref_db - float(drop_db))
    return float(10.0**lf) if math.isfinite(lf) else math.nan


def bandwidth_90deg(f_hz, H, *, phase_deg=-90.0):
    """−90° bandwidth: the first frequency where the unwrapped phase reaches ``phase_deg``.

    Parameters
    ----------
    f_hz : array_like
        Frequencies, positive and increasing. [Hz]
    H : array_like of complex
        Response. [1]
    phase_deg : float, optional
        The phase to reach. [deg]

    Returns
    -------
    float
        Frequency; ``nan`` if the phase never gets there within the data. [Hz]

    Notes
    -----
    The phase is unwrapped and shifted by a multiple of 360° so that its value at the lowest
    frequency lies in (−180°, 180°]; the crossing is interpolated linearly in
    (``log10 f``, deg). For ``1 / (1 + s tau)`` the −45° point is ``1 / (2 pi tau)``; for a
    second-order system the −90° point is ``f_n``.
    """
    f, h = _fr(f_hz, H)
    lf = _cross_first_below(np.log10(f), _phase_deg(h), float(phase_deg))
    return float(10.0**lf) if math.isfinite(lf) else math.nan


def attenuation_db(H0, H1):
    """Attenuation of ``H1`` relative to ``H0`` at the same frequency: ``20 log10(|H0| / |H1|)``.

    Parameters
    ----------
    H0 : complex or array_like
        Response without the notch (``T_0(j w_r)``). [1]
    H1 : complex or array_like
        Response with the notch (``T_1(j w_r)``). [1]

    Returns
    -------
    float or ndarray
        Attenuation, positive when ``|H1| < |H0|``. [dB]

    Notes
    -----
    docs/metrics.md, "attenuation at the resonance frequency" (the paper's "peak gain
    reduction"); evaluate both at the resonance of ``H0`` (e.g. with :func:`interp_response`).
    """
    r = 20.0 * np.log10(np.abs(np.asarray(H0, dtype=complex)) / np.abs(np.asarray(H1, dtype=complex)))
    return float(r) if np.ndim(r) == 0 else r


def peak_reduction_db(H0, H1):
    """Reduction of the maximum gain: ``max |H0| - max |H1|`` in dB.

    Parameters
    ----------
    H0, H1 : array_like of complex
        Responses without and with the notch, each on its own frequency grid. [1]

    Returns
    -------
    float
        ``20 log10 max|H0| - 20 log10 max|H1|``. [dB]

    Notes
    -----
    docs/metrics.md ("the new peak may be elsewhere"). The maxima are the largest
    samples, so the grid must resolve the peaks.
    """
    return float(np.max(_db(np.asarray(H0, dtype=complex))) - np.max(_db(np.asarray(H1, dtype=complex))))


def interp_response(f_hz, H, f):
    """Response at frequencies ``f`` from frequency data, interpolated in log frequency.

    Parameters
    ----------
    f_hz : array_like
        Frequencies of the data, positive and increasing. [Hz]
    H : array_like of complex
        Response data. [1]
    f : float or array_like
        Where to evaluate, within the data's range. [Hz]

    Returns
    -------
    complex or ndarray of complex
        Gain interpolated linearly in (``log10 f``, dB), phase (unwrapped) in
        (``log10 f``, rad). [1]
    """
    fd, h = _fr(f_hz, H)
    fq = np.asarray(f, dtype=float)
    if np.any(fq < fd[0] * (1 - 1e-12)) or np.any(fq > fd[-1] * (1 + 1e-12)):
        raise DataError(f"frequency outside the data range [{fd[0]:.6g}, {fd[-1]:.6g}] Hz")
    lfd, lfq = np.log10(fd), np.log10(fq)
    mag = np.interp(lfq, lfd, _db(h))
    ph = np.interp(lfq, lfd, np.unwrap(np.angle(h)))
    out = 10.0 ** (mag / 20.0) * np.exp(1j * ph)
    return complex(out) if out.ndim == 0 else out


@dataclass(frozen=True)
class Margins(_Frame):
    """Gain and phase margins of a loop transfer function.

    Attributes
    ----------
    gain_margin_db : float
        ``-20 log10 |L|`` at the phase crossover; ``inf`` if the phase never crosses −180°. [dB]
    phase_margin_deg : float
        ``180° + arg L`` at the gain crossover (wrapped as python-control does); ``inf`` if
        ``|L|`` never crosses 1. [deg]
    phase_crossover_hz : float
        Where ``arg L`` crosses −180° (mod 360°); ``nan`` if none. [Hz]
    gain_crossover_hz : float
        Where ``|L|`` crosses 1; ``nan`` if none. [Hz]
    stability_margin : float
        Smallest distance of the Nyquist curve from −1, ``min |1 + L|``, over the data. [1]
    stability_margin_hz : float
        Where it occurs. [Hz]
    """

    gain_margin_db: float
    phase_margin_deg: float
    phase_crossover_hz: float
    gain_crossover_hz: float
    stability_margin: float
    stability_margin_hz: float

    def to_dict(self) -> dict:
        """``gain_margin_db`` and ``phase_margin_deg`` as in ``results.json`` (``inf``/``nan`` -> ``None``)."""
        return {k: _jf(getattr(self, k)) for k in MARGIN_KEYS}

    def as_dict(self) -> dict:
        """Every field (``inf``/``nan`` -> ``None``)."""
        return {k: _jf(v) for k, v in asdict(self).items()}


def margins(f_hz, L) -> Margins:
    """Gain and phase margins from loop-transfer frequency data, with interpolation.

    Parameters
    ----------
    f_hz : array_like
        Frequencies, positive and increasing, covering the crossovers. [Hz]
    L : array_like of complex
        Loop transfer ``L = C N P`` at those frequencies. [1]

    Returns
    -------
    Margins

    Notes
    -----
    Same definitions and selection as ``control.stability_margins`` (python-control):

    - phase crossovers: ``arg(-L)`` changes sign (and does not jump by 2 pi), i.e. ``L`` crosses
      the negative real axis; located by linear interpolation of ``arg(-L)`` in ``log10 f``,
      and ``|L|`` there interpolated in (``log10 f``, dB). ``GM = 1 / |L|``; of several, the one
      with the smallest ``|log GM|`` is reported;
    - gain crossovers: ``20 log10 |L|`` changes sign, interpolated likewise, the (unwrapped)
      phase interpolated there; ``PM = (arg L mod 360°) − 180°``; of several, the smallest
      ``|PM|``;
    - stability margin: ``min |1 + L|`` refined by a parabola in ``log10 f``.

    Only crossings inside the data are found.
    """
    f, h = _fr(f_hz, L)
    lf = np.log10(f)
    db = _db(h)

    # phase crossovers
    g = np.angle(-h)
    pos = g >= 0
    idx = np.flatnonzero((pos[:-1] != pos[1:]) & (np.abs(np.diff(g)) < np.pi))
    gms, wpcs = [], []
    for i in idx:
        frac = g[i] / (g[i] - g[i + 1])
        wpcs.append(10.0 ** (lf[i] + frac * (lf[i + 1] - lf[i])))
        gms.append(-(db[i] + frac * (db[i + 1] - db[i])))
    if gms:
        j = int(np.argmin(np.abs(gms)))
        gm, wpc = float(gms[j]), float(wpcs[j])
    else:
        gm, wpc = math.inf, math.nan

    # gain crossovers
    ph = np.degrees(np.unwrap(np.angle(h)))
    above = db >= 0
    idx = np.flatnonzero(above[:-1] != above[1:])
    pms, wgcs = [], []
    for i in idx:
        frac = db[i] / (db[i] - db[i + 1])
        wgcs.append(10.0 ** (lf[i] + frac * (lf[i + 1] - lf[i])))
        phx = ph[i] + frac * (ph[i + 1] - ph[i])
        pms.append(float(np.remainder(phx, 360.0) - 180.0))
    if pms:
        j = int(np.argmin(np.abs(pms)))
        pm, wgc = float(pms[j]), float(wgcs[j])
    else:
        pm, wgc = math.inf, math.nan

    dist = np.abs(1.0 + h)
    i = int(np.argmin(dist))
    lfs, neg = _parabolic_peak(lf, -dist, i)
    return Margins(
        gain_margin_db=gm,
        phase_margin_deg=pm,
        phase_crossover_hz=wpc,
        gain_crossover_hz=wgc,
        stability_margin=float(-neg),
        stability_margin_hz=float(10.0**lfs),
    )


# ---------------------------------------------------------------------------------------------
# Measured data
# ---------------------------------------------------------------------------------------------


def _sniff_sep(path: Path) -> str:
    with path.open("r", encoding="utf-8-sig", errors="replace") as fh:
        for line in fh:
            s = line.strip()
            if not s or s.startswith("#"):
                continue
            for sep in (",", ";", "\t"):
                if sep in s:
                    return sep
            return r"\s+"
    return ","


def _is_number(text) -> bool:
    try:
        float(str(text).strip())
        return True
    except ValueError:
        return False


def _pick(names, col, default_index, what, path):
    """Index of a column given by name, 0-based index, or default."""
    if col is None:
        if default_index >= len(names):
            raise DataError(f"{path}: has {len(names)} column(s); the {what} column (column {default_index}) is missing")
        return default_index
    if isinstance(col, (int, np.integer)) and not isinstance(col, bool):
        i = int(col)
    else:
        key = str(col).strip()
        if key in names:
            return names.index(key)
        if not key.lstrip("-").isdigit():
            raise DataError(f"{path}: no {what} column '{key}' (columns: {', '.join(names)})")
        i = int(key)
    if not 0 <= i < len(names):
        raise DataError(f"{path}: no {what} column {i} (0-based; the file has {len(names)} columns)")
    return i


def read_measured_columns(path, columns=(), *, time_col=None, signal_col=None, min_samples=MIN_SAMPLES,
                          jitter_tol=0.01):
    """Read a measured log: a uniformly sampled time column and one or more signal columns.

    Parameters
    ----------
    path : str or Path
        CSV file (``,``, ``;``, tab or whitespace separated; ``#`` starts a comment; an optional
        header row of column names).
    columns : sequence of (str or int or None), optional
        Further columns to read (names or 0-based indices), e.g. a reference column.
    time_col : str or int, optional
        Time column (name or 0-based index). Default: the first column. Times in seconds. [s]
    signal_col : str or int, optional
        Signal column. Default: the second column.
    min_samples : int, optional
        Fewest samples accepted. [1]
    jitter_tol : float, optional
        Largest accepted deviation of one time step from the median step, as a fraction. [1]

    Returns
    -------
    t : ndarray
        Time. [s]
    signals : list of ndarray
        The signal column, then ``columns`` in order. [file unit]
    fs : float
        Sample rate, ``(N - 1) / (t_N - t_1)``. [Hz]
    names : list of str
        Names of the time column, the signal column and ``columns`` (the 0-based index as text
        when the file has no header).

    Raises
    ------
    DataError
        One line naming the file and the column or data row (1-based, after the header):
        missing file or column, text or empty cells, NaN or inf, an absurd magnitude (above
        :data:`MAX_ABS_VALUE`), too few samples, time not increasing, a gap (a step over 1.5
        times the median step) or a non-uniform step.
    """
    import pandas as pd

    p = Path(path)
    if not p.is_file():
        raise DataError(f"{p}: no such file")
    sep = _sniff_sep(p)
    try:
        df = pd.read_csv(p, sep=sep, header=None, dtype=str, comment="#", skip_blank_lines=True,
                         skipinitialspace=True, engine="c" if sep != r"\s+" else "python",
                         encoding="utf-8-sig", keep_default_na=False)
    except pd.errors.EmptyDataError:
        raise DataError(f"{p}: the file is empty") from None
    except (pd.errors.ParserError, UnicodeDecodeError, ValueError) as exc:
        msg = " ".join(str(exc).split())
        raise DataError(f"{p}: cannot read as CSV: {msg}") from None
    if df.shape[0] == 0:
        raise DataError(f"{p}: the file is empty")
    first = [str(v).strip() for v in df.iloc[0].tolist()]
    has_header = not all(_is_number(v) for v in first if v != "")
    if has_header:
        names = [v if v else str(i) for i, v in enumerate(first)]
        df = df.iloc[1:].reset_index(drop=True)
    else:
        names = [str(i) for i in range(df.shape[1])]

    it = _pick(names, time_col, 0, "time", p)
    iy = _pick(names, signal_col, 1, "signal", p)
    extra = [_pick(names, c, -1, "reference", p) for c in columns]
    n = df.shape[0]
    if n < min_samples:
        raise DataError(f"{p}: only {n} data rows; need at least {min_samples}")

    def numeric(i):
        raw = df.iloc[:, i]
        vals = pd.to_numeric(raw.str.strip(), errors="coerce").to_numpy(dtype=float)
        bad = ~np.isfinite(vals)
        if np.any(bad):
            r = int(np.flatnonzero(bad)[0])
            txt = str(raw.iloc[r]).strip()
            what = "empty cell" if txt == "" else f"not a finite number ({txt!r})"
            raise DataError(f"{p}: column '{names[i]}', data row {r + 1}: {what}")
        huge = np.abs(vals) > MAX_ABS_VALUE
        if np.any(huge):
            r = int(np.flatnonzero(huge)[0])
            raise DataError(f"{p}: column '{names[i]}', data row {r + 1}: {str(raw.iloc[r]).strip()!r} is out of range "
                            f"(|value| > {MAX_ABS_VALUE:g}; its square would overflow)")
        return vals

    t = numeric(it)
    tname = names[it]
    dt = np.diff(t)
    if np.any(dt <= 0):
        r = int(np.flatnonzero(dt <= 0)[0]) + 1
        raise DataError(
            f"{p}: column '{tname}', data row {r + 1}: time is not increasing ({t[r]:.9g} s after {t[r - 1]:.9g} s)"
        )
    dt_med = float(np.median(dt))
    gap = dt > 1.5 * dt_med
    if np.any(gap):
        r = int(np.flatnonzero(gap)[0]) + 1
        raise DataError(
            f"{p}: column '{tname}', data row {r + 1}: gap in time ({dt[r - 1]:.6g} s step, the usual step is {dt_med:.6g} s)"
        )
    jit = np.abs(dt - dt_med) > jitter_tol * dt_med
    if np.any(jit):
        r = int(np.flatnonzero(jit)[0]) + 1
        raise DataError(
            f"{p}: column '{tname}', data row {r + 1}: time is not uniformly sampled "
            f"({dt[r - 1]:.6g} s step vs median {dt_med:.6g} s)"
        )
    dt_mean = (t[-1] - t[0]) / (n - 1)
    drift = np.abs(t - (t[0] + dt_mean * np.arange(n)))
    if np.max(drift) > 0.5 * dt_mean:
        r = int(np.argmax(drift))
        raise DataError(
            f"{p}: column '{tname}', data row {r + 1}: time drifts from a uniform grid by {drift[r]:.6g} s "
            f"(more than half a step)"
        )
    signals = [numeric(iy)] + [numeric(i) for i in extra]
    return t, signals, 1.0 / dt_mean, [tname, names[iy]] + [names[i] for i in extra]


def read_measured_csv(path, time_col=None, signal_col=None):
    """Read a measured log's time column and signal column.

    Parameters
    ----------
    path : str or Path
        CSV file (see :func:`read_measured_columns`).
    time_col : str or int, optional
        Time column (name or 0-based index); default the first. [s]
    signal_col : str or int, optional
        Signal column (name or 0-based index); default the second.

    Returns
    -------
    (t, y, fs)
        Time [s], signal [file unit] and sample rate [Hz].

    Raises
    ------
    DataError
        See :func:`read_measured_columns`.
    """
    t, (y,), fs, _ = read_measured_columns(path, (), time_col=time_col, signal_col=signal_col)
    return t, y, fs
