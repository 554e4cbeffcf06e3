"""The virtual servo-valve test bench: the paper's Table 1 (docs/metrics.md) run on the case's valve
in the manner of ISO 10770-1 and SAE ARP490.

The valve is taken off the table and put on a still bench (no body acceleration, ``κ = 0``) at the
bench supply pressure ``p_s,b`` (``tests.valve.supply_pressure``) with no load: the parameter
vector is :func:`shakecli.model.plant.plant_params` at ``(p_s,b, p_L = 0)``, so the flow forces
``B_f0``, ``K_f0`` are those of the no-load valve drop. Every item drives the coil with a current
history held over the samples of the bench rate ``f_b`` (``tests.valve.sample_rate``; the slow
triangle and threshold tests at ``min(f_b, 10 kHz)``, :func:`slow_bench`), through the
torque-motor hysteresis, and advances the valve with the engine's own valve step
(:func:`shakecli.sim.kernels.valve_open_loop`: exact matrix exponential of the linear valve block,
the spool's dry friction and the pilot's limits, the flapper's stop on the nozzles and the nozzle
flow saturation, solved implicitly at the end of each step). Why not ``solve_ivp``: a
50 s triangle is 5e5 samples; Radau on the stiff regularised friction needs seconds per few
hundred samples, the kernel 0.7 µs per sample. Against Radau on ``plant_rhs`` the kernel's spool
position agrees to 3.5e-4 of the span of a stick-and-reverse ramp at 2e-5 s steps (4.3e-3 at
1e-4 s), and the hysteresis and threshold of the slow tests agree between 10 and 50 kHz to
0.2 % (measured 0.03 % and 0.06 %, ``tests/test_valve_bench.py``). The port conditions of a test
are algebraic in the spool position — the valve's dynamics do not see the ports in this model —
so each test maps the simulated spool trajectory through the flow law of
:func:`shakecli.model.cylinder.main_stage_flows`:

- **no-load flow** (ports joined): ``p_A = p_B = (p_s + p_t)/2`` (exact for the model's equal
  metering edges); the control flow is ``q_1`` there;
- **ports blocked** (leakage, pressure gain): ``q_1(p_1) = 0`` and ``q_2(p_2) = 0`` solved for the
  port pressures; the internal leakage is the flow drawn from supply.

Figures (definitions of SAE ARP490 / ISO 10770-1, "% of rated current" = of ``I_n``):

- *rated flow*: control flow at ±rated current on the loop, mean of both polarities, converted to
  the rated valve drop ``Δp_n`` by the square-root law ``Q_n = Q sqrt(Δp_n / (p_s,b − p_t))``;
- *normal flow curve*: the locus of the midpoints (in current, at equal flow) of the two branches
  of the loop; *null bias*: its current at zero flow;
- *normal flow gain* of each polarity: the least-squares slope of the line from the null point
  through the normal flow curve; *flow gain*: their mean; *symmetry*: their difference over the
  larger; *linearity*: the largest deviation, in current, of the normal curve from its line;
- *hysteresis*: the largest difference in current between the branches at equal flow;
- *null leakage*: the supply flow with ports blocked where the spool crosses null;
- *pressure gain*: the slope of the load pressure ``p_1 − p_2`` against current, ports blocked,
  within ±40 % of the largest load pressure;
- *threshold*: after approaching a point from one side, the current reversal needed before the
  output moves back by ``ε`` of its rated value (``tests.valve.threshold_detection``), less the
  ``ε / gain`` an ideal valve needs; the larger of the two directions;
- *frequency response*: sines of the given amplitudes about the null; amplitude ratio and phase of
  the output fundamental against the current fundamental, relative to the lowest frequency; the
  −3 dB and −90° frequencies interpolated in log frequency; the linearised valve (sliding
  friction) on the same grid for comparison; for the two-stage valve, how close each amplitude
  came to the pilot's limits (docs/model.md, "The pilot's limits"): the largest flapper travel
  ``max |x_f| / x_f0`` and the largest spool velocity over the pilot's rate limit
  ``max |x_v'| / v_s`` (:meth:`ValveBench.pilot_limits`) over the frequency grid;
- *step response*: time to 90 % of the final value, overshoot;
- *null shift* (zero drift): the null bias at each supply pressure less the null bias at ``p_s,b``.

Units: SI inside; the results name percentages ``_percent``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq

from shakecli.case.schema import VALVE_ITEMS
from shakecli.errors import CaseError, SimulationError
from shakecli.model import cylinder as cyl
from shakecli.model import plant as pl
from shakecli.model import valve as vlv
from shakecli.model.plant import Plant, plant_params
from shakecli.results import ValveCurve, ValveTableRow
from shakecli.sim import kernels as K
from shakecli.sim.engine import check_friction_step, valve_propagator

#: The paper's Table 1, per bench item: (characteristic, test item, characteristic curve, parameters)
TABLE1 = {
    "flow": ("Static characteristic", "No-load flow test",
             "No-load flow characteristic curve (flow against current, ports joined)",
             "Rated flow, flow gain, linearity, hysteresis, symmetry, null bias"),
    "leakage": ("Static characteristic", "Internal leakage test", "Internal leakage characteristic curve (ports blocked)",
                "Internal leakage"),
    "threshold": ("Static characteristic", "Resolution test", "Resolution characteristic curve (output at a current reversal)",
                  "Threshold (resolution)"),
    "pressure_gain": ("Static characteristic", "Pressure gain test",
                      "Pressure characteristic curve (load pressure against current, ports blocked)",
                      "Pressure gain"),
    "frequency": ("Dynamic characteristic", "Frequency characteristic test", "Frequency response (amplitude ratio and phase)",
                  "Bandwidth (-3 dB, -90 deg)"),
    "step": ("Dynamic characteristic", "Step characteristic test", "Step response curve", "Response time (to 90 %), overshoot"),
    "zero_drift": ("Null characteristic", "Null drift test", "Null bias against supply pressure", "Null bias, null shift"),
}

#: sample rate of the slow tests [Hz] (see :func:`slow_bench`)
SLOW_RATE = 10e3
#: pressure-gain band: |p_L| <= PRESSURE_BAND x the largest load pressure (ISO 10770-1: 40 %)
PRESSURE_BAND = 0.4
#: the threshold test's current ramp [fraction of rated current per second]
THRESHOLD_RATE = 0.02
#: the null-shift test's triangle amplitude [fraction of rated current]
DRIFT_AMPLITUDE = 0.25
#: cycles discarded / analysed per frequency of the frequency response
FR_SETTLE_CYCLES = 1
FR_CYCLES = 2


def bench_items(case) -> tuple[str, ...]:
    """The items to run: ``tests.valve.items``, or every item the valve model can run when the
    case has no ``[tests.valve]`` table (what ``shakecli valve`` does)."""
    from shakecli.case.case import VALVE_MODEL_ITEMS

    return tuple(case.tests.valve.items) or tuple(VALVE_MODEL_ITEMS.get(case.valve.model, ()))


def check_bench_case(case) -> None:
    """Bad input for the bench (exit 2, nothing simulated): a valve model without a flow
    characteristic (``paper-reduced``, see :func:`shakecli.case.case._derive_valve_tests`)."""
    if case.valve.model == "paper-reduced":
        raise CaseError([(case.file, "valve.model",
                          "'paper-reduced' is the paper's vibration-sensitivity model of the spool, not a servo valve "
                          "with a flow characteristic; the valve bench needs 'two-stage' or 'catalog'")])


# ------------------------------------------------------------------------------------------------
# the bench: valve, propagator, port maps
# ------------------------------------------------------------------------------------------------
class ValveBench:
    """The case's valve on a still bench at supply pressure ``supply_pressure`` [Pa] (default
    ``tests.valve.supply_pressure``), no load, sampled at ``sample_rate`` [Hz] (default
    ``tests.valve.sample_rate``; the slow tests use :func:`slow_bench`).

    Attributes
    ----------
    plant : the :class:`Plant` of the bench parameter vector (``κ = 0``, ``p_L = 0``)
    prop : the valve propagator over one bench sample ``h = 1/f_b``
    gain : static spool gain ``x_v / i`` of the friction-free valve [m/A]
    null_current : current of the friction-free static null ``x_v = 0`` [A]
    """

    def __init__(self, case, supply_pressure: float | None = None, sample_rate: float | None = None):
        tv = case.tests.valve
        self.case = case
        self.p_s = float(tv.supply_pressure if supply_pressure is None else supply_pressure)
        self.p_t = float(case.operating.return_pressure)
        self.I_n = float(case.valve.rated_current)
        self.f_b = float(tv.sample_rate if sample_rate is None else sample_rate)
        self.h = 1.0 / self.f_b
        p = plant_params(case, supply_pressure=self.p_s, load_pressure=0.0)
        p[pl.P_KAPPA] = 0.0
        self.plant = Plant(p)
        self.prop = valve_propagator(self.plant, self.h)
        check_friction_step(self.plant, self.prop)
        self.vidx = self.prop.vidx
        self.x_vmax = self.plant.param("x_vmax")
        # continuous valve block (spool sliding): z' = A z + b i + d
        x_a = np.zeros(pl.N_STATES)
        x_a[pl.S_P1] = x_a[pl.S_P2] = 0.5 * self.p_s
        A, B, _, _ = self.plant.jacobians(x_a, 0.0, 0.0)
        v = list(self.vidx)
        self.A = A[np.ix_(v, v)]
        self.b = B[v, 0]
        dx = np.zeros(pl.N_STATES)
        pl.valve_rhs(self.plant.p_sliding, x_a, 0.0, 0.0, dx)
        self.d = dx[v]
        self._k = v.index(pl.S_XV)
        z_i = np.linalg.solve(self.A, -self.b)
        z_d = np.linalg.solve(self.A, -self.d)
        self.gain = float(z_i[self._k])
        self.null_current = float(-z_d[self._k] / self.gain)
        self._maps = None

    # -- simulation -------------------------------------------------------------------------
    def static_state(self, i: float) -> np.ndarray:
        """Plant state vector with the valve at rest at current ``i`` [A] (friction-free balance,
        the centre of the friction dead band)."""
        x = np.zeros(pl.N_STATES)
        x[pl.S_P1] = x[pl.S_P2] = 0.5 * (self.p_s + self.p_t)
        x[self.vidx] = np.linalg.solve(self.A, -(self.b * i + self.d))
        return x

    def run(self, cur, x0=None, play: float | None = None, theta: bool = False):
        """Drive the valve with the held current ``cur`` [A per sample] from rest at ``cur[0]``
        (or state ``x0``). Returns ``(t, x_v, v_v, i_eff)``, sampled at the end of each sample,
        and the armature angle ``θ`` [rad] as a fifth array if ``theta``."""
        cur = np.ascontiguousarray(cur, dtype=np.float64)
        x = self.static_state(cur[0]) if x0 is None else np.array(x0, dtype=np.float64)
        rec = np.empty((len(cur), 4))
        K.valve_open_loop(self.plant.p, self.vidx, self.prop.Phi_h, self.prop.Gam_h, self.prop.Phi_2,
                          self.prop.Gam_2, x, cur, 1, float(cur[0] if play is None else play), rec)
        if not np.all(np.isfinite(rec)):
            raise SimulationError("valve bench: the valve simulation diverged (non-finite spool state)")
        t = (np.arange(len(cur)) + 1) * self.h
        if theta:
            return t, rec[:, 0], rec[:, 1], rec[:, 3], rec[:, 2]
        return t, rec[:, 0], rec[:, 1], rec[:, 3]

    def pilot_limits(self) -> dict | None:
        """The pilot's limits of the two-stage valve at the bench pressure (docs/model.md, "The
        pilot's limits"), or None for a valve model without a pilot: ``x_f0`` (the null gap, where
        the flapper meets a nozzle) and ``x_fs`` (where the pilot flow saturates) [m], ``Q_f`` (the
        nozzle orifice flow, :func:`shakecli.model.valve.nozzle_flow_limit`) and ``q_s = K_q0 x_fs``
        (the largest pilot flow at zero pilot pressure, ``<= Q_f``) [m³/s], ``v_s = q_s / A_v``
        (the spool's rate limit at zero pilot pressure) [m/s]."""
        if int(self.plant.p[pl.P_MODEL]) != vlv.MODEL_TWO_STAGE:
            return None
        g = self.plant.param
        x_fs = float(pl.pilot_flow_saturation_travel(self.plant.p))
        q_s = g("K_q0") * x_fs
        return {"x_f0": g("x_f0"), "x_fs": x_fs, "Q_f": float(vlv.nozzle_flow_limit(g("C_df"), g("A_N"), g("x_f0"), self.p_s,
                                                                                     g("rho"))),
                "q_s": q_s, "v_s": q_s / g("A_v"), "r": g("r")}

    # -- port conditions ----------------------------------------------------------------------
    def _flows(self, x, p_1, p_2, p_t=None):
        g = self.plant.param
        return cyl.main_stage_flows(x, p_1, p_2, self.p_s, self.p_t if p_t is None else p_t, g("C_d"), g("W"),
                                    self.x_vmax, g("rho"), g("dp_lam"), g("K_c"))

    def no_load_flow_scalar(self, x: float) -> float:
        """Control flow with the ports joined [m³/s] at spool position ``x`` [m]:
        ``q_1(x, p_m, p_m)`` with ``p_m = (p_s + p_t)/2`` (both metering edges see ``(p_s − p_t)/2``)."""
        p_m = 0.5 * (self.p_s + self.p_t)
        return float(self._flows(x, p_m, p_m)[0])

    def blocked_ports_scalar(self, x: float):
        """Ports blocked at spool position ``x`` [m]: ``(p_1, p_2, Q_s)`` — the port pressures
        [Pa] with no flow through either port, and the internal leakage [m³/s], the flow drawn
        from supply: ``q_1`` evaluated with ``p_t := p_1`` (its path to tank shut) less ``q_2``
        with ``p_t := p_2``."""
        lo, hi = self.p_t, self.p_s
        f1 = lambda p1: float(self._flows(x, p1, 0.5 * (lo + hi))[0])  # noqa: E731 (q_1 does not depend on p_2)
        f2 = lambda p2: float(self._flows(x, 0.5 * (lo + hi), p2)[1])  # noqa: E731
        tol = 1e-9 * (hi - lo)
        p_1 = brentq(f1, lo, hi, xtol=tol, rtol=1e-14)
        p_2 = brentq(f2, lo, hi, xtol=tol, rtol=1e-14)
        s_a = float(self._flows(x, p_1, p_2, p_t=p_1)[0])
        s_b = -float(self._flows(x, p_1, p_2, p_t=p_2)[1])
        return p_1, p_2, s_a + s_b

    def map_grid(self) -> np.ndarray:
        """Spool positions of the port maps [m]: sinh-spaced, clustered at null (finest spacing
        about 2e-6 x_v,max), with −x_v,max, 0 and +x_v,max on the grid."""
        u = np.linspace(-1.0, 1.0, 2401)
        a = 9.0
        x = 1.05 * self.x_vmax * np.sinh(a * u) / math.sinh(a)
        return np.unique(np.concatenate([x, [-self.x_vmax, 0.0, self.x_vmax]]))

    def port(self, name: str, x_v):
        """Port map ``name`` at spool positions ``x_v`` [m]: ``"flow"`` (no-load control flow
        [m³/s]), ``"p_L"`` (blocked-port load pressure ``p_1 − p_2`` [Pa]) or ``"leakage"``
        (blocked-port internal leakage [m³/s]).

        The maps are tabulated once on :meth:`map_grid` and interpolated linearly: the no-load
        flow is exactly piecewise linear in ``x`` with its kinks on the grid; the blocked-port
        quantities vary on the scale of the null region, which the grid resolves."""
        if self._maps is None:
            self._maps = {"x": self.map_grid()}
        m = self._maps
        if name not in m:
            if name == "flow":
                m["flow"] = np.array([self.no_load_flow_scalar(xx) for xx in m["x"]])
            else:
                bp = np.array([self.blocked_ports_scalar(xx) for xx in m["x"]])
                m["p_L"], m["leakage"] = bp[:, 0] - bp[:, 1], bp[:, 2]
        return np.interp(x_v, m["x"], m[name])

    def output(self, kind: str, x_v):
        """Output of the frequency/step/threshold tests: spool position [m] or no-load flow [m³/s]."""
        return np.asarray(x_v) if kind == "spool" else self.port("flow", x_v)

    def output_gain(self, kind: str) -> float:
        """Static gain of that output per current at null [m/A or m³/(s·A)]."""
        if kind == "spool":
            return self.gain
        dx = 1e-3 * self.x_vmax
        return self.gain * (self.no_load_flow_scalar(dx) - self.no_load_flow_scalar(-dx)) / (2 * dx)

    def rated_output(self, kind: str) -> float:
        """Static output at rated current above the null (spool clipped at its stroke)."""
        x = min(abs(self.gain) * self.I_n, self.x_vmax)
        return x if kind == "spool" else self.no_load_flow_scalar(x)

    # -- linear view --------------------------------------------------------------------------
    def linear_response(self, f_hz, kind: str = "spool"):
        """Frequency response of the linearised valve (spool sliding, no hysteresis) from current
        to the output, ``C (jωI − A)⁻¹ b`` (times the no-load flow gain for "flow")."""
        f_hz = np.atleast_1d(np.asarray(f_hz, dtype=float))
        n = self.A.shape[0]
        H = np.empty(len(f_hz), complex)
        for k, f in enumerate(f_hz):
            H[k] = np.linalg.solve(2j * np.pi * f * np.eye(n) - self.A, self.b)[self._k]
        return H if kind == "spool" else H * self.output_gain("flow") / self.gain


def slow_bench(case, supply_pressure: float | None = None) -> ValveBench:
    """The bench of the slow tests (triangles at ≤ 0.1 Hz, threshold ramps), sampled at
    ``min(tests.valve.sample_rate, SLOW_RATE)``: the valve is exact between samples whatever the
    rate, and the implicit friction step places a breakaway within one sample, 1e-4 s, i.e.
    within ``rate × 1e-4 s`` of current — below 1e-5 of the rated current at these ramp rates."""
    return ValveBench(case, supply_pressure, sample_rate=min(case.tests.valve.sample_rate, SLOW_RATE))


# ------------------------------------------------------------------------------------------------
# helpers: current histories, branch inversion, crossings
# ------------------------------------------------------------------------------------------------
def _ramp(a, b, rate, f_b):
    """Samples of a ramp from ``a`` to ``b`` [A] at ``rate`` [A/s] (excluding ``a``)."""
    n = max(1, int(round(abs(b - a) / rate * f_b)))
    return a + (b - a) * np.arange(1, n + 1) / n


def _triangle(center, amp, period, f_b):
    """Current of a slow triangle about ``center`` with amplitude ``amp`` [A] and ``period`` [s]:
    a quarter up to ``center + amp`` (run-in), a half down to ``center − amp`` (descending branch),
    a half up to ``center + amp`` (ascending branch). Returns (current, slice_down, slice_up)."""
    rate = 4.0 * amp / period
    q = _ramp(center, center + amp, rate, f_b)
    down = _ramp(center + amp, center - amp, rate, f_b)
    up = _ramp(center - amp, center + amp, rate, f_b)
    cur = np.concatenate([[center], q, down, up])
    n0 = 1 + len(q)
    return cur, slice(n0 - 1, n0 + len(down)), slice(n0 + len(down) - 1, len(cur))


def _first_reach(i, y, levels):
    """Current at which the output ``y`` first reaches each level along a branch on which it
    rises (running maximum, linear interpolation; flat stretches are stepped over)."""
    ycm = np.maximum.accumulate(y)
    k = np.searchsorted(ycm, levels, side="left")
    k = np.clip(k, 1, len(y) - 1)
    y0, y1 = ycm[k - 1], ycm[k]
    w = np.where(y1 > y0, (levels - y0) / np.where(y1 > y0, y1 - y0, 1.0), 1.0)
    return i[k - 1] + np.clip(w, 0.0, 1.0) * (i[k] - i[k - 1])


def _crossing(x, y, level, rising=True):
    """First ``x`` where ``y`` crosses ``level`` (upwards if ``rising``), linearly interpolated,
    or None."""
    s = (y >= level) if rising else (y <= level)
    k = np.nonzero(s)[0]
    if len(k) == 0:
        return None
    k = k[0]
    if k == 0:
        return float(x[0])
    y0, y1 = y[k - 1], y[k]
    return float(x[k - 1] + (level - y0) / (y1 - y0) * (x[k] - x[k - 1])) if y1 != y0 else float(x[k])


def _log_crossing(f, y, level):
    """First frequency where ``y`` falls to ``level``, interpolated in log frequency, or None."""
    k = np.nonzero(y <= level)[0]
    if len(k) == 0:
        return None
    k = k[0]
    if k == 0:
        return float(f[0])
    lf = np.log(f[k - 1]) + (level - y[k - 1]) / (y[k] - y[k - 1]) * (np.log(f[k]) - np.log(f[k - 1]))
    return float(np.exp(lf))


def _decimate(*arrays, n=2000):
    step = max(1, len(arrays[0]) // n)
    return [np.ascontiguousarray(a[::step]) for a in arrays]


def _pct(x, I_n):
    return None if x is None else 100.0 * x / I_n


# ------------------------------------------------------------------------------------------------
# the items
# ------------------------------------------------------------------------------------------------
@dataclass
class _Out:
    figures: dict = field(default_factory=dict)
    curves: list = field(default_factory=list)
    rows: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    extra: dict = field(default_factory=dict)


def flow_loop(bench: ValveBench, amplitude: float, period: float, center: float = 0.0):
    """The slow current triangle (:func:`_triangle`) through the valve: returns the branches as
    ``{"down": (i, x_v), "up": (i, x_v)}`` [A, m] (the effective current is not what a bench
    measures: the coil current is)."""
    cur, s_dn, s_up = _triangle(center, amplitude, period, bench.f_b)
    _, x_v, _, _ = bench.run(cur)
    return {"down": (cur[s_dn], x_v[s_dn]), "up": (cur[s_up], x_v[s_up])}


def loop_figures(i_dn, q_dn, i_up, q_up, I_n):
    """Hysteresis, normal flow curve, null bias, polarity gains, symmetry and linearity of a
    flow loop (SAE ARP490 definitions, see the module docstring).

    Parameters
    ----------
    i_dn, q_dn : descending branch (current decreasing) [A], [m³/s]
    i_up, q_up : ascending branch [A], [m³/s]
    I_n : rated current [A]

    Returns
    -------
    dict with ``levels`` [m³/s], ``i_up``, ``i_dn``, ``i_normal`` [A] on them, ``hysteresis``,
    ``null`` [A], ``gain_pos``, ``gain_neg`` [m³/(s·A)], ``symmetry`` (fraction), ``linearity`` [A].
    """
    lo = max(q_up.min(), q_dn.min())
    hi = min(q_up.max(), q_dn.max())
    span = hi - lo
    levels = np.linspace(lo + 0.01 * span, hi - 0.01 * span, 4001)
    iu = _first_reach(i_up, q_up, levels)
    idn = _first_reach(i_dn, -q_dn, -levels)  # descending: the flow falls to each level from above
    hyst = float(np.max(np.abs(iu - idn)))
    i_n = 0.5 * (iu + idn)
    null = float(np.interp(0.0, levels, i_n)) if levels[0] < 0.0 < levels[-1] else None
    out = {"levels": levels, "i_up": iu, "i_dn": idn, "i_normal": i_n, "hysteresis": hyst, "null": null}
    if null is None:
        return out | {"gain_pos": None, "gain_neg": None, "symmetry": None, "linearity": None}
    di = i_n - null
    pos, neg = levels > 0, levels < 0
    kp = float(np.sum(levels[pos] * di[pos]) / np.sum(di[pos] ** 2))
    kn = float(np.sum(levels[neg] * di[neg]) / np.sum(di[neg] ** 2))
    dev = np.where(pos, di - levels / kp, di - levels / kn)
    return out | {"gain_pos": kp, "gain_neg": kn, "symmetry": abs(kp - kn) / max(abs(kp), abs(kn)),
                  "linearity": float(np.max(np.abs(dev)))}


def _flow_item(bench: ValveBench, case, o: _Out, loop):
    I_n = bench.I_n
    q = {b: (i, bench.port("flow", x)) for b, (i, x) in loop.items()}
    (i_dn, q_dn), (i_up, q_up) = q["down"], q["up"]
    lf = loop_figures(i_dn, q_dn, i_up, q_up, I_n)
    dp_b = bench.p_s - bench.p_t
    dp_n = case.valve.catalog.rated_pressure_drop
    q_pos = 0.5 * (q_dn[0] + q_up[-1])  # at +I_n (start of the descending, end of the ascending branch)
    q_neg = q_dn[-1]  # at -I_n
    q_test = 0.5 * (abs(q_pos) + abs(q_neg))
    rated = q_test * math.sqrt(dp_n / dp_b)
    kq = None if lf["gain_pos"] is None else 0.5 * (lf["gain_pos"] + lf["gain_neg"])
    f = o.figures
    f["rated_flow"] = rated
    f["flow_gain"] = kq
    f["hysteresis_percent"] = _pct(lf["hysteresis"], I_n)
    f["null_bias_percent"] = _pct(lf["null"], I_n)
    f["symmetry_percent"] = None if lf["symmetry"] is None else 100.0 * lf["symmetry"]
    f["linearity_percent"] = _pct(lf["linearity"], I_n)
    o.extra["null_current"] = lf["null"]
    o.extra["flow_gain_extend"] = lf["gain_pos"]
    o.extra["flow_gain_retract"] = lf["gain_neg"]
    o.extra["flow_at_test_drop"] = q_test
    if lf["null"] is None:
        o.warnings.append("valve.flow: the flow loop does not cross zero flow; null bias, gains, symmetry and "
                          "linearity are null")
    for name, (i, qq) in (("descending", (i_dn, q_dn)), ("ascending", (i_up, q_up))):
        ii, qd = _decimate(i, qq)
        o.curves.append(ValveCurve("flow", name, ii, qd, "coil current", "no-load flow", "A", "m³/s"))
    o.curves.append(ValveCurve("flow", "normal flow curve", lf["i_normal"][::8], lf["levels"][::8],
                               "coil current", "no-load flow", "A", "m³/s"))
    if kq is not None:
        for name, k, sgn in (("normal flow gain line (positive)", lf["gain_pos"], 1.0),
                             ("normal flow gain line (negative)", lf["gain_neg"], -1.0)):
            ends = np.array([lf["null"], lf["null"] + sgn * I_n])
            o.curves.append(ValveCurve("flow", name, ends, k * (ends - lf["null"]), "coil current", "no-load flow", "A", "m³/s"))
    lpm = 6e4
    par = (f"rated flow {rated * lpm:.4g} L/min at {dp_n / 1e6:.3g} MPa ({q_test * lpm:.4g} L/min at the bench drop "
           f"{dp_b / 1e6:.3g} MPa); flow gain {_fmt(kq, lpm * 1e-3, '.4g')} L/min/mA "
           f"(+ {_fmt(lf['gain_pos'], lpm * 1e-3, '.4g')}, - {_fmt(lf['gain_neg'], lpm * 1e-3, '.4g')}); "
           f"linearity {_fmt(f['linearity_percent'], 1, '.3g')} %; hysteresis {_fmt(f['hysteresis_percent'], 1, '.3g')} %; "
           f"symmetry {_fmt(f['symmetry_percent'], 1, '.3g')} %; null bias {_fmt(f['null_bias_percent'], 1, '.3g')} %")
    o.rows.append(("flow", par))


def _leakage_item(bench: ValveBench, o: _Out, loop):
    vals = []
    for name, (i, x) in (("descending", loop["down"]), ("ascending", loop["up"])):
        leak = bench.port("leakage", x)
        ii, ll = _decimate(i, leak)
        o.curves.append(ValveCurve("leakage", name, ii, ll, "coil current", "internal leakage", "A", "m³/s"))
        # where the spool crosses null on this branch
        k = np.nonzero(np.diff(np.sign(x)) != 0)[0]
        if len(k):
            j = k[0]
            w = x[j] / (x[j] - x[j + 1]) if x[j] != x[j + 1] else 0.0
            vals.append(leak[j] + w * (leak[j + 1] - leak[j]))
        o.extra.setdefault("leakage_max", 0.0)
        o.extra["leakage_max"] = max(o.extra["leakage_max"], float(np.max(leak)))
    null_leak = float(np.mean(vals)) if vals else None
    if null_leak is None:
        o.warnings.append("valve.null_leakage: null, the spool never crossed null in the leakage test")
    o.figures["null_leakage"] = null_leak
    lpm = 6e4
    o.rows.append(("leakage", f"null leakage {_fmt(null_leak, lpm, '.4g')} L/min; largest leakage "
                              f"{o.extra['leakage_max'] * lpm:.4g} L/min (at {bench.p_s / 1e6:.3g} MPa, ports blocked)"))


def _pressure_gain_item(bench: ValveBench, case, o: _Out, center):
    tv = case.tests.valve
    I_n = bench.I_n
    amp = tv.pressure_gain_amplitude * I_n
    loop = flow_loop(bench, amp, tv.triangle_period, center=center)
    slopes = []
    pl_max = 0.0
    branches = {}
    for name, (i, x) in (("descending", loop["down"]), ("ascending", loop["up"])):
        p_L = bench.port("p_L", x)
        branches[name] = (i, p_L)
        pl_max = max(pl_max, float(np.max(np.abs(p_L))))
    for name, (i, p_L) in branches.items():
        band = np.abs(p_L) <= PRESSURE_BAND * pl_max
        if band.sum() >= 5:
            slopes.append(float(np.polyfit(i[band], p_L[band], 1)[0]))
        ii, pp = _decimate(i, p_L)
        o.curves.append(ValveCurve("pressure_gain", name, ii, pp, "coil current", "load pressure p_1 - p_2", "A", "Pa"))
    if len(slopes) < 2:
        o.warnings.append("valve.pressure_gain: null, the +-40 % band of the load pressure was not resolved "
                          "(raise tests.valve.sample_rate)")
        kp = None
    else:
        kp = float(np.mean(slopes))
    o.figures["pressure_gain"] = kp
    ps = bench.p_s
    o.extra["load_pressure_max"] = pl_max
    pct = None if kp is None else kp * (0.01 * I_n) / ps * 100.0
    o.rows.append(("pressure_gain", f"pressure gain {_fmt(kp, 1e-6 * 1e-3, '.4g')} MPa/mA = {_fmt(pct, 1, '.3g')} % of p_s "
                                    f"per 1 % of rated current (slope within +-40 % of the largest load pressure "
                                    f"{pl_max / 1e6:.4g} MPa)"))


def _threshold_item(bench: ValveBench, case, o: _Out, center):
    tv = case.tests.valve
    I_n = bench.I_n
    kind = tv.response_output
    eps = tv.threshold_detection * abs(bench.rated_output(kind))
    g_out = abs(bench.output_gain(kind))
    rate = THRESHOLD_RATE * I_n
    hold = int(round(0.1 * bench.f_b))
    result = []
    for span_frac in (0.05, 0.2, 0.5):
        S = span_frac * I_n
        result = []
        for sgn, name in ((1.0, "up to the centre, reversed down"), (-1.0, "down to the centre, reversed up")):
            # approach the point from one side, hold, then reverse slowly
            a = _ramp(center - sgn * S, center, rate, bench.f_b)
            cur = np.concatenate([[center - sgn * S], a, np.full(hold, center), _ramp(center, center - sgn * S, rate, bench.f_b)])
            _, x_v, _, _ = bench.run(cur)
            y = bench.output(kind, x_v) * sgn
            k0 = 1 + len(a) + hold - 1
            di = sgn * (center - cur[k0:])  # reversal increment, >= 0
            dy = y[k0] - y[k0:]  # output moved back, >= 0 once it responds
            d = _crossing(di, dy, eps, rising=True)
            result.append((d, name, di, dy))
        if all(r[0] is not None for r in result):
            break
    ths = []
    for d, name, di, dy in result:
        dd, yy = _decimate(di, dy)
        o.curves.append(ValveCurve("threshold", name, dd, yy, "current reversal", "output change",
                                   "A", "m" if kind == "spool" else "m³/s"))
        if d is not None:
            ths.append(d - eps / g_out)
    if len(ths) < 2:
        o.warnings.append(f"valve.threshold_percent: null, no output reversal within {100 * span_frac:g} % of the rated current")
        th = None
    else:
        th = max(ths)
    o.figures["threshold_percent"] = _pct(th, I_n)
    o.rows.append(("threshold", f"threshold {_fmt(o.figures['threshold_percent'], 1, '.3g')} % of rated current "
                                f"(reversal until the {kind} moves back by {100 * tv.threshold_detection:g} % of its rated "
                                f"value, less the {100 * eps / g_out / I_n:.3g} % an ideal valve needs; ramp "
                                f"{100 * THRESHOLD_RATE:g} %/s)"))


def coherent_frequencies(f_min, f_max, points, f_b, cycles=FR_CYCLES):
    """Log-spaced frequencies moved onto an integer number of samples per ``cycles`` periods,
    so the analysis window holds whole periods exactly (coherent sampling)."""
    f = np.logspace(math.log10(f_min), math.log10(f_max), points)
    m = np.maximum(np.round(cycles * f_b / f), 8 * cycles)
    return cycles * f_b / m, m.astype(int)


def sine_response(bench: ValveBench, amplitude, f_hz, m_win, center, kind, pilot: dict | None = None):
    """Complex gain (output fundamental / current fundamental) of the valve at each frequency.

    The current is held over each sample, so its fundamental over the window is
    ``(2/T) Σ i_k ∫_{t_k−h}^{t_k} e^{−jωt} dt`` exactly; the output is sampled at ``t_k``. Each
    frequency starts from rest at the centre and discards ``FR_SETTLE_CYCLES`` periods.

    ``pilot``: a dict that collects, for the two-stage valve, the largest flapper travel
    ``max |r θ| / x_f0`` (key ``"flapper_travel"``) and spool velocity ``max |x_v'| / v_s``
    (``"spool_velocity"``, :meth:`ValveBench.pilot_limits`) over the analysed windows."""
    H = np.empty(len(f_hz), complex)
    h = bench.h
    lim = bench.pilot_limits() if pilot is not None else None
    for k, (f, m) in enumerate(zip(f_hz, m_win)):
        n_settle = int(math.ceil(FR_SETTLE_CYCLES * m / FR_CYCLES))
        n = n_settle + m
        t_k = (np.arange(n) + 1) * h
        w = 2 * math.pi * f
        # current held over [t_k - h, t_k): its value at the start of the sample
        cur = center + amplitude * np.sin(w * (t_k - h))
        cur = np.concatenate([[center], cur])
        _, x_v, v_v, _, th = bench.run(cur, theta=True)
        y = bench.output(kind, x_v[1:])
        tw, yw, iw = t_k[n_settle:], y[n_settle:], cur[1:][n_settle:]
        if lim is not None and pilot is not None:
            w_x = lim["r"] * np.max(np.abs(th[1 + n_settle:])) / lim["x_f0"]
            w_v = np.max(np.abs(v_v[1 + n_settle:])) / lim["v_s"]
            pilot["flapper_travel"] = max(pilot.get("flapper_travel", 0.0), float(w_x))
            pilot["spool_velocity"] = max(pilot.get("spool_velocity", 0.0), float(w_v))
        e = np.exp(-1j * w * tw)
        Y = 2.0 / m * np.sum(yw * e)
        I_w = 2.0 / (m * h) * np.sum(iw * e) * (np.exp(1j * w * h) - 1.0) / (1j * w)
        H[k] = Y / I_w
    return H


def refine_crossing(bench: ValveBench, amplitude, center, kind, H0, f_lo, f_hi, target, value, iterations=8):
    """Frequency in ``[f_lo, f_hi]`` where ``value(H/H0)`` falls to ``target``, by further sine
    tests (Illinois regula falsi in log frequency, as a bench operator closes in on the −3 dB or
    −90° point). ``value`` maps the relative complex gain to dB or degrees."""
    def at(f):
        f_c, m = coherent_frequencies(f, f, 1, bench.f_b)
        return float(f_c[0]), value(sine_response(bench, amplitude, f_c, m, center, kind)[0] / H0) - target

    a, fa = f_lo, None
    b, fb = f_hi, None
    a, fa = at(a)
    b, fb = at(b)
    if fa * fb > 0:
        return None
    side = 0
    for _ in range(iterations):
        la, lb = math.log(a), math.log(b)
        c = math.exp(lb - fb * (lb - la) / (fb - fa))
        c, fc = at(c)
        if abs(fc) < 1e-5:
            return c
        if fc * fb < 0:
            a, fa = b, fb
            b, fb = c, fc
            side = 0
        else:
            b, fb = c, fc
            if side == -1:
                fa *= 0.5
            side = -1
    la, lb = math.log(a), math.log(b)
    return math.exp(lb - fb * (lb - la) / (fb - fa))


def _frequency_item(bench: ValveBench, case, o: _Out, center):
    tv = case.tests.valve
    kind = tv.response_output
    I_n = bench.I_n
    f, m = coherent_frequencies(tv.f_min, tv.f_max, tv.points, bench.f_b)
    H_lin = bench.linear_response(f, kind)
    ref_lin = H_lin[0]
    f_dense = np.logspace(math.log10(f[0]), math.log10(f[-1]), 2000)
    Hd = bench.linear_response(f_dense, kind) / ref_lin
    lin3 = _log_crossing(f_dense, 20 * np.log10(np.abs(Hd)), -3.0)
    lin90 = _log_crossing(f_dense, np.degrees(np.unwrap(np.angle(Hd))), -90.0)
    o.extra["linear_bandwidth_3db_hz"] = lin3
    o.extra["linear_bandwidth_90deg_hz"] = lin90
    o.curves.append(ValveCurve("frequency", "linearised: gain", f_dense, 20 * np.log10(np.abs(Hd)), "frequency",
                               f"{kind} / current, relative to {f[0]:.3g} Hz", "Hz", "dB"))
    o.curves.append(ValveCurve("frequency", "linearised: phase", f_dense, np.degrees(np.unwrap(np.angle(Hd))), "frequency",
                               "phase", "Hz", "deg"))
    per_amp = []
    lim = bench.pilot_limits()
    for a in tv.frequency_amplitudes:
        use: dict = {}
        H = sine_response(bench, a * I_n, f, m, center, kind, pilot=use)
        Hr = H / H[0]
        db = 20 * np.log10(np.abs(Hr))
        ph = np.degrees(np.unwrap(np.angle(Hr)))
        b3 = _refined(bench, a * I_n, center, kind, H[0], f, db, -3.0, lambda z: 20 * math.log10(abs(z)))
        b90 = _refined(bench, a * I_n, center, kind, H[0], f, ph, -90.0, lambda z: math.degrees(np.angle(z)))
        per_amp.append((a, b3, b90, use.get("flapper_travel"), use.get("spool_velocity")))
        o.curves.append(ValveCurve("frequency", f"amplitude {100 * a:g} %: gain", f, db, "frequency",
                                   f"{kind} / current, relative to {f[0]:.3g} Hz", "Hz", "dB"))
        o.curves.append(ValveCurve("frequency", f"amplitude {100 * a:g} %: phase", f, ph, "frequency", "phase", "Hz", "deg"))
        o.extra[f"static_gain_{100 * a:g}%"] = float(abs(H[0]))
        for what, val in (("-3 dB", b3), ("-90 deg", b90)):
            if val is None:
                o.warnings.append(f"valve.frequency: amplitude {100 * a:g} %: the {what} frequency is above "
                                  f"tests.valve.f_max = {tv.f_max:g} Hz (null)")
    a0, b3, b90, _, _ = per_amp[0]
    o.figures["bandwidth_3db_hz"] = b3
    o.figures["bandwidth_90deg_hz"] = b90
    o.extra["frequency_by_amplitude"] = [{"amplitude": a, "bandwidth_3db_hz": x3, "bandwidth_90deg_hz": x9,
                                          "flapper_travel_fraction": wx, "spool_velocity_fraction": wv}
                                         for a, x3, x9, wx, wv in per_amp]
    if lim is not None:  # (docs/model.md, "The pilot's limits")
        o.extra["pilot_null_gap"] = lim["x_f0"]
        o.extra["pilot_flow_saturation_travel"] = lim["x_fs"]
        o.extra["pilot_nozzle_flow"] = lim["Q_f"]
        o.extra["pilot_flow_max"] = lim["q_s"]
        o.extra["pilot_spool_velocity_max"] = lim["v_s"]
    txt = "; ".join(f"+-{100 * a:g} %: -3 dB {_fmt(x3, 1, '.4g')} Hz, -90 deg {_fmt(x9, 1, '.4g')} Hz"
                    for a, x3, x9, _, _ in per_amp)
    pil = "" if lim is None else (
        "; pilot (largest over the grid; spool velocity against the pilot's rate limit): " + ", ".join(
            f"+-{100 * a:g} %: flapper {_fmt(wx, 100, '.3g')} % of the null gap, spool velocity "
            f"{_fmt(wv, 100, '.3g')} %" for a, _, _, wx, wv in per_amp)
        + f" (q_s / A_v = {lim['v_s'] * 1e3:.4g} mm/s, q_s = {lim['q_s'] * 6e4:.3g} L/min)")
    o.rows.append(("frequency", f"{txt} ({kind}/current, relative to {f[0]:.3g} Hz); linearised valve: -3 dB "
                                f"{_fmt(lin3, 1, '.4g')} Hz, -90 deg {_fmt(lin90, 1, '.4g')} Hz{pil}"))


def _refined(bench, amplitude, center, kind, H0, f, y, target, value):
    """The grid crossing of ``y`` through ``target``, refined by :func:`refine_crossing`."""
    k = np.nonzero(y <= target)[0]
    if len(k) == 0:
        return None
    k = int(k[0])
    if k == 0:
        return float(f[0])
    r = refine_crossing(bench, amplitude, center, kind, H0, f[k - 1], f[k], target, value)
    return r if r is not None else _log_crossing(f, y, target)


def _step_item(bench: ValveBench, case, o: _Out, center):
    tv = case.tests.valve
    kind = tv.response_output
    I_n = bench.I_n
    f90 = o.extra.get("linear_bandwidth_90deg_hz")
    if f90 is None:
        fd = np.logspace(0, 5, 2000)
        Hd = bench.linear_response(fd, kind)
        f90 = _log_crossing(fd, np.degrees(np.unwrap(np.angle(Hd / Hd[0]))), -90.0) or 10.0
    dur = max(0.02, 15.0 / f90)
    n_pre = max(2, int(round(0.002 * bench.f_b)))
    n = int(round(dur * bench.f_b))
    step = tv.step_amplitude * I_n
    cur = np.concatenate([np.full(n_pre, center), np.full(n, center + step)])
    t, x_v, _, _ = bench.run(cur)
    y = bench.output(kind, x_v)
    t0 = n_pre * bench.h  # the step is applied over the sample ending at t0 + h
    ts, ys = t[n_pre - 1:] - t0, y[n_pre - 1:]
    y0 = ys[0]
    yf = float(np.mean(ys[-max(1, len(ys) // 10):]))
    amp = yf - y0
    t90 = _crossing(ts, (ys - y0) / amp, 0.9, rising=True) if amp != 0 else None
    over = max(0.0, (np.max((ys - y0) / amp) - 1.0) * 100.0) if amp != 0 else None
    o.figures["step_time_s"] = t90
    o.figures["step_overshoot_percent"] = over
    tt, yy = _decimate(ts, ys, n=3000)
    o.curves.append(ValveCurve("step", f"step {100 * tv.step_amplitude:g} %", tt, yy, "time", kind, "s",
                               "m" if kind == "spool" else "m³/s"))
    o.rows.append(("step", f"time to 90 % {_fmt(t90, 1e3, '.4g')} ms, overshoot {_fmt(over, 1, '.3g')} % "
                           f"({kind}, current step of {100 * tv.step_amplitude:g} % of rated)"))


def _zero_drift_item(case, o: _Out):
    """Null bias at each of ``tests.valve.supply_pressures`` and its shift from the null bias at
    the bench pressure ``p_s,b``, every one from the same ±:data:`DRIFT_AMPLITUDE` triangle (a
    reference from the flow item's ±100 % loop would mix in the amplitude dependence of the
    hysteresis and friction, and the shift at ``p_s,b`` itself would not be zero)."""
    tv = case.tests.valve
    I_n = case.valve.rated_current

    def null_at(p):
        b = slow_bench(case, supply_pressure=p)
        loop = flow_loop(b, DRIFT_AMPLITUDE * I_n, tv.triangle_period)
        (i_dn, x_dn), (i_up, x_up) = loop["down"], loop["up"]
        return loop_figures(i_dn, b.port("flow", x_dn), i_up, b.port("flow", x_up), I_n)["null"]

    pts = [(p, null_at(p)) for p in tv.supply_pressures]
    ref = [n for p, n in pts if p == tv.supply_pressure]
    ref_null = ref[0] if ref else null_at(tv.supply_pressure)
    if ref_null is None:
        ref_null = math.nan
    ps = np.array([p for p, _ in pts])
    nulls = np.array([np.nan if n is None else n for _, n in pts])
    shift = nulls - ref_null
    o.figures["null_shift_percent"] = float(100.0 * np.nanmax(np.abs(shift)) / I_n) if np.any(np.isfinite(shift)) else None
    o.curves.append(ValveCurve("zero_drift", "null bias", ps, 100.0 * nulls / I_n, "supply pressure", "null bias", "Pa", "%"))
    o.curves.append(ValveCurve("zero_drift", "null shift", ps, 100.0 * shift / I_n, "supply pressure",
                               "null shift from the bench pressure", "Pa", "%"))
    txt = ", ".join(f"{p / 1e6:.3g} MPa: {100 * s / I_n:+.3g} %" for p, s in zip(ps, shift))
    o.rows.append(("zero_drift", f"null shift (from {tv.supply_pressure / 1e6:.3g} MPa) {txt}; largest "
                                 f"{_fmt(o.figures['null_shift_percent'], 1, '.3g')} % of rated current"))


def _fmt(x, scale, spec):
    return "n/a" if x is None else format(x * scale, spec)


# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ValveBenchResult:
    """Figures (the results.json ``valve`` keys and more), curves, Table 1 rows, warnings."""

    figures: dict
    curves: list
    table: list
    warnings: list
    extra: dict
    items: tuple


def run_bench(case, items=None) -> ValveBenchResult:
    """Run the valve bench items of the case (default :func:`bench_items`).

    Raises CaseError (exit 2) for a valve model without a flow characteristic, SimulationError
    (exit 3) if a valve simulation diverges.
    """
    check_bench_case(case)
    items = tuple(items or bench_items(case))
    bench = ValveBench(case)
    slow = slow_bench(case)
    tv = case.tests.valve
    o = _Out()
    o.figures["rated_current"] = bench.I_n
    center = bench.null_current
    if "flow" in items or "leakage" in items:
        loop = flow_loop(slow, slow.I_n, tv.triangle_period)
        if "flow" in items:
            _flow_item(slow, case, o, loop)
            if o.extra.get("null_current") is not None:
                center = o.extra["null_current"]
        if "leakage" in items:
            _leakage_item(slow, o, loop)
    if "pressure_gain" in items:
        _pressure_gain_item(slow, case, o, center)
    if "threshold" in items:
        _threshold_item(slow, case, o, center)
    if "frequency" in items:
        _frequency_item(bench, case, o, center)
    if "step" in items:
        _step_item(bench, case, o, center)
    if "zero_drift" in items:
        _zero_drift_item(case, o)
    table = [ValveTableRow(it, *TABLE1[it][:3], par, "") for it, par in o.rows]
    order = {it: k for k, it in enumerate(VALVE_ITEMS)}
    table.sort(key=lambda r: order[r.item])
    return ValveBenchResult(figures=dict(o.figures), curves=list(o.curves), table=table, warnings=list(o.warnings),
                            extra=dict(o.extra), items=items)


def with_limits(table, criteria) -> list:
    """Table rows with the limits of the evaluated valve criteria filled in."""
    from shakecli.analysis.criteria import VALVE_ITEM_OF

    out = []
    for r in table:
        lims = [f"{c.name}: {c.limit:g} {c.unit} ({'pass' if c.passed else 'FAIL'})" for c in criteria
                if VALVE_ITEM_OF.get(c.name.split("[")[0]) == r.item]
        out.append(ValveTableRow(r.item, r.characteristic, r.test_item, r.curve, r.parameters, "; ".join(lims)))
    return out
