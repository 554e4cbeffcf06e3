"""Frequency-response figures evaluated exactly on a model (docs/metrics.md, frequency response).

Each function takes the response as a *function* ``H(f)`` of frequency (vectorised: an array of
frequencies [Hz] in, complex responses out) and a grid. The grid only brackets: every reported
frequency and gain comes from ``H`` itself at a frequency refined by a bracketed search. The
searches are vectorised zooms: the bracket is sampled at :data:`ZOOM_POINTS` points, narrowed to
the two neighbours of the best sample (a maximum) or of the first sign change (a crossing), and
sampled again, :data:`ZOOM_ROUNDS` times; each round shrinks the bracket 64-fold, so a bracket
of one grid step (about 1 % of f on a 600-point grid over 2.3 decades) ends below 1e-7 of f.
One round is a single call of ``H`` on an array, which is what keeps the exact figures cheap
next to the analysis (``benchmarks/bench_engine.py``, item 4). A figure that does not exist in
the band is ``nan``; the caller says why.

These are the model-side twins of the data-side functions in :mod:`shakecli.metrics`
(``resonance``, ``bandwidth_3db``, ``bandwidth_90deg``, ``margins``), which interpolate
measured data.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

Response = Callable[[np.ndarray], np.ndarray]

#: samples per zoom round and number of rounds (bracket shrinks (ZOOM_POINTS − 1)/2 per round)
ZOOM_POINTS = 129
ZOOM_ROUNDS = 3


def _zoom_max(H: Response, lo: float, hi: float) -> tuple[float, float]:
    """Maximum of ``|H|`` on ``[lo, hi]`` (log-spaced zoom; ends included): ``(f, |H|)``."""
    a, b = math.log(lo), math.log(hi)
    best_f, best_m = lo, -1.0
    for _ in range(ZOOM_ROUNDS):
        g = np.exp(np.linspace(a, b, ZOOM_POINTS))
        m = np.abs(H(g))
        i = int(np.argmax(m))
        if m[i] > best_m:
            best_f, best_m = float(g[i]), float(m[i])
        a, b = math.log(g[max(i - 1, 0)]), math.log(g[min(i + 1, ZOOM_POINTS - 1)])
        if b - a < 1e-13:
            break
    return best_f, best_m


def _zoom_cross(fun: Callable[[np.ndarray], np.ndarray], lo: float, hi: float) -> float:
    """Where the real ``fun`` (≥ 0 at ``lo``, ≤ 0 at ``hi``) first reaches 0 in ``[lo, hi]``."""
    a, b = lo, hi
    for _ in range(ZOOM_ROUNDS):
        g = np.linspace(a, b, ZOOM_POINTS)
        v = np.asarray(fun(g), float)
        idx = np.flatnonzero(v <= 0)
        if idx.size == 0:  # rounding at the end point: keep the bracket's end
            return float(b)
        i = int(idx[0])
        if i == 0:
            return float(g[0])
        a, b = float(g[i - 1]), float(g[i])
        va, vb = v[i - 1], v[i]
        if b - a <= 1e-12 * b:
            break
    return float(a + (b - a) * va / (va - vb)) if va != vb else float(a)


def peak(H: Response, f_grid, *, f_lo: float | None = None, f_hi: float | None = None,
         seeds=()) -> tuple[float, float]:
    """Global maximum of ``|H|`` over ``[f_lo, f_hi]`` (default the grid's span).

    Every interior local maximum of the grid samples (plus the ``seeds``, e.g. the frequencies
    of lightly damped poles, which a coarse grid may straddle) is refined between its
    neighbours; the band edges are candidates too.

    Returns
    -------
    (f_peak [Hz], peak gain [dB]); ``f_peak`` is an edge of the band when the maximum is there.
    """
    f = np.asarray(f_grid, float)
    lo = f[0] if f_lo is None else max(f_lo, f[0])
    hi = f[-1] if f_hi is None else min(f_hi, f[-1])
    seeds = [s for s in seeds if lo < s < hi and math.isfinite(s)]
    g = np.unique(np.concatenate([[lo, hi], f[(f > lo) & (f < hi)], seeds]))
    m = np.abs(H(g))
    best_f, best_m = (g[0], m[0]) if m[0] >= m[-1] else (g[-1], m[-1])
    inner = np.flatnonzero((m[1:-1] >= m[:-2]) & (m[1:-1] >= m[2:])) + 1
    for i in inner:
        if m[i] < best_m:
            continue  # a refined local maximum lies within a grid step of its sample; skip the small ones
        fx, mx = _zoom_max(H, g[i - 1], g[i + 1])
        if mx > best_m:
            best_f, best_m = fx, mx
    return float(best_f), (float(20 * math.log10(best_m)) if best_m > 0 else -math.inf)


def resonance(H: Response, f_grid, pole_hz, *, window: float = 0.05) -> tuple[float, float]:
    """Resonance of ``H`` from the poles: the local maximum of ``|H|`` that belongs to a lightly
    damped pole pair.

    Each frequency of ``pole_hz`` (the damped frequencies of the lightly damped poles) is
    searched for a local maximum of ``|H|`` within ``±window`` (relative) of it; of those found,
    the largest is the resonance. A pole with no local maximum near it (an overdamped or
    cancelled mode) gives none.

    Returns
    -------
    (f_r [Hz], gain at f_r [dB]); ``(nan, nan)`` when no pole shows a peak in the grid's span.
    """
    f = np.asarray(f_grid, float)
    best = (math.nan, -math.inf)
    for fp in pole_hz:
        if not (f[0] < fp < f[-1]):
            continue
        lo, hi = max(f[0], fp * (1 - window)), min(f[-1], fp * (1 + window))
        g = np.unique(np.concatenate([np.geomspace(lo, hi, 41), [fp], f[(f > lo) & (f < hi)]]))
        m = np.abs(H(g))
        for i in np.flatnonzero((m[1:-1] >= m[:-2]) & (m[1:-1] >= m[2:])) + 1:
            fx, mx = _zoom_max(H, g[i - 1], g[i + 1])
            if mx > 0 and 20 * math.log10(mx) > best[1]:
                best = (float(fx), float(20 * math.log10(mx)))
    return best if math.isfinite(best[0]) else (math.nan, math.nan)


def bracket_grid(f_grid, decades_below: float = 3.0, points: int = 31) -> np.ndarray:
    """The grid extended ``decades_below`` decades towards DC (log-spaced), so that a crossing
    below the plot band (a −3 dB point under ``f_min``, a gain crossover) is still bracketed."""
    f = np.asarray(f_grid, float)
    low = np.logspace(math.log10(f[0]) - decades_below, math.log10(f[0]), points)[:-1]
    return np.concatenate([low, f])


def first_crossing(fun: Callable[[np.ndarray], np.ndarray], f_grid, level: float) -> float:
    """First frequency of the grid's span where ``fun(f)`` (vectorised, real) falls to
    ``level`` from above, refined between the bracketing grid points; ``nan`` if it never does
    (or is already below at the first frequency)."""
    f = np.asarray(f_grid, float)
    v = np.asarray(fun(f), float) - level
    idx = np.flatnonzero(v <= 0)
    if idx.size == 0 or idx[0] == 0:
        return math.nan
    i = int(idx[0])
    if v[i] == 0:
        return float(f[i])
    return _zoom_cross(lambda x: np.asarray(fun(x), float) - level, f[i - 1], f[i])


def bandwidth_3db(H: Response, f_grid, dc_gain: float, *, drop_db: float = 3.0) -> float:
    """First frequency where ``|H|`` falls ``drop_db`` below the true DC gain ``|H(z→1)|``
    (``dc_gain``, linear) [Hz], bracketed on :func:`bracket_grid`; ``nan`` if not in the band."""
    if not (dc_gain > 0 and math.isfinite(dc_gain)):
        return math.nan

    def db(x):
        return 20 * np.log10(np.maximum(np.abs(H(x)), 1e-300))

    return first_crossing(db, bracket_grid(f_grid), 20 * math.log10(dc_gain) - drop_db)


def _unwrapped_phase(H: Response, f_grid) -> Callable[[np.ndarray], np.ndarray]:
    """Phase [deg] of ``H`` continuous along the grid from its first frequency (shifted so it
    starts in (−180°, 180°]); off the grid it is continued from the nearest lower grid point."""
    f = np.asarray(f_grid, float)
    ph = np.degrees(np.unwrap(np.angle(H(f))))
    ph0 = ph[0] - 360.0 * math.floor((ph[0] + 180.0) / 360.0)
    if ph0 == -180.0:
        ph0 = 180.0
    ph = ph - (ph[0] - ph0)

    def phase(x):
        x = np.asarray(x, float)
        k = np.clip(np.searchsorted(f, x, side="right") - 1, 0, f.size - 1)
        raw = np.degrees(np.angle(H(x)))
        return raw + 360.0 * np.round((ph[k] - raw) / 360.0)

    return phase


def bandwidth_phase(H: Response, f_grid, phase_deg: float = -90.0) -> float:
    """First frequency where the unwrapped phase of ``H`` reaches ``phase_deg`` [Hz]
    (bracketed on :func:`bracket_grid`)."""
    g = bracket_grid(f_grid)
    return first_crossing(_unwrapped_phase(H, g), g, phase_deg)


@dataclass(frozen=True)
class ExactMargins:
    """Gain margin [dB] at the phase crossover and phase margin [deg] at the gain crossover of a
    loop transfer, with their frequencies [Hz] (``inf``/``nan`` when there is none in the band);
    the same selection as :func:`shakecli.metrics.margins` (and ``control.stability_margins``):
    of several crossovers, the smallest ``|GM|`` in dB and the smallest ``|PM|``."""

    gain_margin_db: float
    phase_margin_deg: float
    phase_crossover_hz: float
    gain_crossover_hz: float


def margins(L: Response, f_grid) -> ExactMargins:
    """Gain and phase margins of the loop transfer ``L``, crossovers refined between the grid
    points that bracket them (on :func:`bracket_grid`, so a gain crossover below the band counts)."""
    f = bracket_grid(f_grid)
    h = L(f)
    g = np.angle(-h)
    pos = g >= 0
    gms, wpcs = [], []
    for i in np.flatnonzero((pos[:-1] != pos[1:]) & (np.abs(np.diff(g)) < np.pi)):
        s = 1.0 if g[i] >= 0 else -1.0
        x = _zoom_cross(lambda q, s=s: s * np.angle(-L(q)), f[i], f[i + 1])
        wpcs.append(x)
        gms.append(-20 * math.log10(abs(complex(L(np.array([x]))[0]))))
    db = 20 * np.log10(np.abs(h))
    above = db >= 0
    pms, wgcs = [], []
    for i in np.flatnonzero(above[:-1] != above[1:]):
        s = 1.0 if db[i] >= 0 else -1.0
        x = _zoom_cross(lambda q, s=s: s * 20 * np.log10(np.abs(L(q))), f[i], f[i + 1])
        wgcs.append(x)
        pms.append(float(np.remainder(math.degrees(np.angle(L(np.array([x]))[0])), 360.0) - 180.0))
    if gms:
        j = int(np.argmin(np.abs(gms)))
        gm, wpc = float(gms[j]), float(wpcs[j])
    else:
        gm, wpc = math.inf, math.nan
    if pms:
        j = int(np.argmin(np.abs(pms)))
        pm, wgc = float(pms[j]), float(wgcs[j])
    else:
        pm, wgc = math.inf, math.nan
    return ExactMargins(gm, pm, wpc, wgc)
