"""Environmental body acceleration ``a_env(t)`` of the servo valve (docs/model.md).

The valve body sees ``a_b = κ y'' + a_env``: the plant adds ``κ y''`` itself (mounting
coupling), this module builds ``a_env`` from the case's ``[[vibration.environment]]`` entries,
summed: sine, swept sine (logarithmic), seeded band-limited random with a flat PSD, or a
recorded CSV (time [s], acceleration [m/s²]) interpolated to the controller samples.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np


def sine(t, amplitude, frequency):
    """``a = A sin(2π f t)`` [m/s²]; amplitude [m/s²], frequency [Hz]."""
    return amplitude * np.sin(2 * np.pi * frequency * np.asarray(t))


def swept_sine(t, amplitude, f_start, f_stop):
    """Logarithmic sweep from ``f_start`` to ``f_stop`` [Hz] over the record ``t`` [s].

    Phase ``φ(t) = 2π f_0 T / ln(f_1/f_0) (exp(t ln(f_1/f_0) / T) − 1)``; instantaneous
    frequency ``f_0 (f_1/f_0)^(t/T)``.
    """
    t = np.asarray(t, float)
    T = max(t[-1] - t[0], 1e-12)
    tau = t - t[0]
    if abs(f_stop - f_start) < 1e-12 * f_start:
        return sine(tau, amplitude, f_start)
    k = math.log(f_stop / f_start)
    return amplitude * np.sin(2 * np.pi * f_start * T / k * (np.exp(tau * k / T) - 1))


def random_band(n, fs, psd, f_low, f_high, seed=0):
    """Seeded Gaussian acceleration with a flat one-sided PSD ``psd`` [(m/s²)²/Hz] between
    ``f_low`` and ``f_high`` [Hz] (zero outside): RMS ``sqrt(psd (f_high − f_low))``.

    White noise is band-limited by zeroing FFT bins outside the band and scaled to the exact
    band RMS of the record.
    """
    rng = np.random.default_rng(seed)
    x = rng.standard_normal(n)
    X = np.fft.rfft(x)
    f = np.fft.rfftfreq(n, 1.0 / fs)
    X[(f < f_low) | (f > f_high)] = 0.0
    y = np.fft.irfft(X, n)
    rms = float(np.sqrt(np.mean(y ** 2)))
    target = math.sqrt(psd * (f_high - f_low))
    return y * (target / rms) if rms > 0 else y


def read_csv(path):
    """``(t, a)``: the time [s] and acceleration [m/s²] of a recorded environment CSV (the reader
    of :func:`from_csv`, :func:`shakecli.metrics.read_measured_csv`). The validator reads each
    ``[[vibration.environment]]`` CSV with it, so a file the runs would refuse (text, a NaN cell,
    a non-uniform time) is refused before anything runs. Raises
    :class:`~shakecli.errors.DataError` naming the file, the column and the data row."""
    from shakecli.metrics import read_measured_csv

    tt, a, _fs = read_measured_csv(path)
    return tt, a


def from_csv(path, t):
    """Recorded acceleration: CSV with time [s] and acceleration [m/s²] columns, linearly
    interpolated to ``t`` and zero outside the record."""
    tt, a = read_csv(path)
    return np.interp(np.asarray(t), tt, a, left=0.0, right=0.0)


def environment(case, t) -> np.ndarray:
    """Sum of the case's environment profiles at the sample times ``t`` [s] → a_env [m/s²]."""
    t = np.asarray(t, float)
    a = np.zeros_like(t)
    fs = case.controller.sample_rate
    base = Path(case.file).parent
    for e in case.environment:
        if e.kind == "sine":
            a += sine(t, e.amplitude, e.frequency)
        elif e.kind == "swept-sine":
            a += swept_sine(t, e.amplitude, e.f_start, e.f_stop)
        elif e.kind == "random":
            a += random_band(len(t), fs, e.psd, e.f_low, e.f_high, e.seed)
        elif e.kind == "csv":
            a += from_csv(base / e.file, t)
    return a
