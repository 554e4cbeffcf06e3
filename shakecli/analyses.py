"""The analyses of ``shakecli run`` (MODEL.md §7): frequency, step and sine, each for extend and
retract and for the notch off / fixed / adaptive, plus the vibration sensitivity (Figure 6).

Time-domain runs use :class:`shakecli.engine.Engine` (the nonlinear plant); frequency figures
use the linearisation of the *same* plant at the direction's operating point, discretised with
a zero-order hold at the controller rate and closed with exactly the controller, delay, notch
and amplifier that the engine runs (:func:`linear_loop`).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import control
import numpy as np

from shakecli import metrics, vibration
from shakecli.engine import Engine, SimResult, notch_config
from shakecli.model.derived import derived_quantities
from shakecli.model.plant import OUTPUT_NAMES, Plant
from shakecli.notch import design_from_rejection
from shakecli.results import (MODES, BodeCurve, FrequencyFigures, SensitivityCurve, SineFigures, StepFigures, Trace)

DIR_SIGN = {"extend": 1, "retract": -1}
PREROLL_S = 0.05  #: time at rest before a step [s]


# ----------------------------------------------------------------------------------------------
# linear closed loop
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LinearLoop:
    """Discrete linear model of the closed loop at one operating point and notch setting.

    ``closed``: inputs (r [m], a_env [m/s²]) → outputs (y [m], x_v [m], x_g [m], i [A]);
    ``plant_d``: ZOH-discretised plant i → (x_v, x_g, y, y', y'', p_1, p_2);
    ``notch``: the NotchDesign or None.
    """

    closed: control.StateSpace
    plant_d: control.StateSpace
    notch: object
    Ts: float

    @property
    def poles(self):
        return np.linalg.eigvals(np.asarray(self.closed.A)) if self.closed.nstates else np.array([])

    @property
    def stable(self) -> bool:
        p = self.poles
        return bool(np.all(np.abs(p) < 1.0 - 1e-9)) if p.size else True

    def z(self, f_hz):
        return np.exp(1j * 2 * np.pi * np.asarray(f_hz) * self.Ts)


def _notch_resp(notch, f_hz):
    return np.ones(len(f_hz), complex) if notch is None else notch.response(f_hz)


def loop_responses(case, loop: LinearLoop, f_hz):
    """Frequency responses (complex arrays over ``f_hz``) of the discrete loop:

    - ``T``: reference → y (closed loop), ``S``: sensitivity 1/(1+L)
    - ``L``: loop transfer broken at the amplifier input, ``L = K_amp z^-d N (C + K_v D) G_y + K_amp z^-d N K_a G_a``
    - ``G_y``: plant current → y, ``G_xv``: valve current → spool (both ZOH-discretised)
    - ``V_y``: environmental vibration → y in closed loop
    """
    ct = case.controller
    Ts = loop.Ts
    z = loop.z(f_hz)
    zi = 1.0 / z
    G = loop.plant_d
    Hp = control.frequency_response(G, 2 * np.pi * np.asarray(f_hz, float)).complex  # (outputs, inputs, nf)
    iy, ia, ixv = OUTPUT_NAMES.index("y"), OUTPUT_NAMES.index("y_ddot"), OUTPUT_NAMES.index("x_v")
    G_y, G_a, G_xv = Hp[iy, 0], Hp[ia, 0], Hp[ixv, 0]
    C = ct.kp + ct.ki * Ts / (1 - zi)
    D = (1 - zi) / Ts
    F = ct.amplifier_gain * zi ** ct.computation_delay * _notch_resp(loop.notch, f_hz)
    L = F * ((C + ct.kv * D) * G_y + ct.ka * G_a)
    T = F * (C + ct.velocity_feedforward * D) * G_y / (1 + L)
    S = 1 / (1 + L)
    V_y = Hp[iy, 1] / (1 + L) if Hp.shape[1] > 1 else None
    return {"T": T, "S": S, "L": L, "G_y": G_y, "G_xv": G_xv, "V_y": V_y}


def linear_loop(case, plant_ss: control.StateSpace, notch=None) -> LinearLoop:
    """Close the loop around the ZOH discretisation of ``plant_ss`` (continuous, inputs i, a_b).

    The augmented state is (plant, integrator, last y, last r, notch (2), delay line); the
    update is written once, exactly as :func:`shakecli.kernels.run_loop` computes a sample, and
    its matrices are read off by applying it to unit vectors (it is linear).
    """
    ct = case.controller
    Ts = 1.0 / ct.sample_rate
    Gd = control.c2d(plant_ss, Ts, method="zoh")
    Ad, Bd, Cd, Dd = (np.asarray(m) for m in (Gd.A, Gd.B, Gd.C, Gd.D))
    npl = Ad.shape[0]
    iy, ia = OUTPUT_NAMES.index("y"), OUTPUT_NAMES.index("y_ddot")
    ixv, ixg = OUTPUT_NAMES.index("x_v"), OUTPUT_NAMES.index("x_g")
    d = ct.computation_delay
    if notch is not None:
        b, a = np.asarray(notch.b, float), np.asarray(notch.a, float)
        b, a = b / a[0], a / a[0]
    nn = 2 if notch is not None else 0
    ni = 1 if ct.ki > 0 else 0  # the integrator is a state only when it integrates
    # indices
    o_yp, o_rp = npl, npl + 1
    o_int = npl + 2
    o_n = npl + 2 + ni
    o_q = o_n + nn
    nx = o_q + d

    def step(X, r, ae):
        """One sample of the linear loop (same order as the kernel): returns (X+, outputs)."""
        xp = X[:npl]
        y = Cd[iy] @ xp
        acc = Cd[ia] @ xp + Dd[ia, 1] * ae  # i enters acc only through the states (D = 0 for i)
        e = r - y
        integ = (X[o_int] + ct.ki * e * Ts) if ni else 0.0
        u = ct.kp * e + integ + ct.velocity_feedforward * (r - X[o_rp]) / Ts - ct.kv * (y - X[o_yp]) / Ts - ct.ka * acc
        Xn = np.zeros(nx)
        if notch is not None:  # direct form II transposed
            w1, w2 = X[o_n], X[o_n + 1]
            un = b[0] * u + w1
            Xn[o_n] = b[1] * u - a[1] * un + w2
            Xn[o_n + 1] = b[2] * u - a[2] * un
            u = un
        if d > 0:
            i = ct.amplifier_gain * X[o_q + d - 1]
            Xn[o_q] = u
            for j in range(1, d):
                Xn[o_q + j] = X[o_q + j - 1]
        else:
            i = ct.amplifier_gain * u
        Xn[:npl] = Ad @ xp + Bd[:, 0] * i + Bd[:, 1] * ae
        if ni:
            Xn[o_int] = integ
        Xn[o_yp] = y
        Xn[o_rp] = r
        out = np.array([y, Cd[ixv] @ xp, Cd[ixg] @ xp, i])
        return Xn, out

    A = np.zeros((nx, nx))
    C = np.zeros((4, nx))
    for k in range(nx):
        e_k = np.zeros(nx)
        e_k[k] = 1.0
        A[:, k], C[:, k] = step(e_k, 0.0, 0.0)
    B = np.zeros((nx, 2))
    D = np.zeros((4, 2))
    B[:, 0], D[:, 0] = step(np.zeros(nx), 1.0, 0.0)
    B[:, 1], D[:, 1] = step(np.zeros(nx), 0.0, 1.0)
    closed = control.ss(A, B, C, D, dt=Ts, inputs=["r", "a_env"], outputs=["y", "x_v", "x_g", "i"])
    return LinearLoop(closed=closed, plant_d=Gd, notch=notch, Ts=Ts)


def notch_design(case, f0):
    """The fixed notch of the case at ``f0`` [Hz] (width from uncertainty and rejection)."""
    return design_from_rejection(case.controller.sample_rate, f0, case.notch.uncertainty, case.notch.rejection)


def frequency_grid(case):
    tf = case.tests.frequency
    return np.logspace(math.log10(tf.f_min), math.log10(tf.f_max), tf.points)


def frequency_analysis(case, plant: Plant, notch_hz: dict, warnings: list):
    """Figures of MODEL.md §7.1 for each direction and notch mode.

    Parameters
    ----------
    notch_hz : {"extend": f, "retract": f} — the frequency the adaptive notch converged to in
        the time-domain runs (used for the "adaptive" column, and said so in ``path``).

    Returns (figures: dir -> mode -> FrequencyFigures, curves: list of BodeCurve).
    """
    f = frequency_grid(case)
    figs, curves = {}, []
    for dname, sign in DIR_SIGN.items():
        lin = plant.linearize(sign)
        f_notch = {"off": None, "fixed": case.notch.fixed_frequency, "adaptive": notch_hz.get(dname)}
        loops, resp = {}, {}
        for m in MODES:
            fn = f_notch[m]
            design = None if (m == "off" or fn is None) else notch_design(case, fn)
            loops[m] = linear_loop(case, lin, design)
            resp[m] = loop_responses(case, loops[m], f)
        off_stable = loops["off"].stable
        if off_stable:
            path, key, unit = "reference -> y (closed loop)", "T", "m/m"
        else:
            path, key, unit = "loop transfer L (no-notch closed loop unstable)", "L", "A/A"
            poles = loops["off"].poles
            bad = [p for p in poles if abs(p) >= 1 and p.imag >= 0]
            desc = ", ".join(f"{abs(np.angle(p)) / (2 * np.pi * loops['off'].Ts):.1f} Hz (|z| = {abs(p):.4f})" for p in bad)
            warnings.append(f"frequency.{dname}: the linearised closed loop without notch is unstable "
                            f"(poles outside the unit circle at {desc}); figures are computed on the loop transfer L")
        # resonance: of the closed loop without notch; when that loop is unstable, the hydraulic
        # resonance of the plant path (peak of current -> table velocity), with the figures on L
        if off_stable:
            f_r, _ = metrics.resonance(f, resp["off"]["T"])
        else:
            f_r, _ = metrics.resonance(f, resp["off"]["G_y"] * (2j * np.pi * f))
        peak0 = _band_peak_db(f, resp["off"][key], f_r)
        figs[dname] = {}
        for m in MODES:
            R = resp[m]
            H = R[key]
            stable = loops[m].stable
            H0 = resp["off"][key]
            att = 0.0 if m == "off" else (_db_at(f, H0, f_r) - _db_at(f, H, f_r) if f_r is not None and math.isfinite(f_r) else None)
            pk = _band_peak_db(f, H, f_r)
            pred = 0.0 if m == "off" else ((peak0 - pk) if (pk is not None and peak0 is not None) else None)
            f_pk = _band_peak_hz(f, H, f_r)
            mg = metrics.margins(f, R["L"])
            bw3 = metrics.bandwidth_3db(f, R["T"]) if stable else None
            bw90 = metrics.bandwidth_90deg(f, R["T"]) if stable else None
            poles_desc = ()
            if not stable:
                poles_desc = tuple((abs(np.angle(p)) / (2 * np.pi * loops[m].Ts), math.log(abs(p)) / loops[m].Ts)
                                   for p in loops[m].poles if abs(p) >= 1 and p.imag >= 0)
            this_path = path + (" ; adaptive notch at the frequency the time-domain runs converged to" if m == "adaptive" else "")
            where = f"frequency.{dname}.{m}"
            if not stable:
                warnings.append(f"{where}.bandwidth_3db_hz, bandwidth_90deg_hz: null, the linearised closed loop is unstable")
            if m != "off" and f_pk is None:
                warnings.append(f"{where}.resonance_hz: null, no resonance peak in {f_r / 2:.1f}-{2 * f_r:.1f} Hz on the {key} path")
            figs[dname][m] = FrequencyFigures(
                resonance_hz=f_r if m == "off" else f_pk,
                peak_db=pk,
                bandwidth_3db_hz=bw3, bandwidth_90deg_hz=bw90,
                gain_margin_db=mg.gain_margin_db, phase_margin_deg=mg.phase_margin_deg,
                attenuation_at_resonance_db=att, peak_reduction_db=pred,
                notch_frequency_hz=f_notch[m], path=this_path, stable=stable, closed_loop_poles_hz=poles_desc)
            curves.append(BodeCurve(dname, m, "closed loop", f, R["T"], "m/m"))
            curves.append(BodeCurve(dname, m, "loop", f, R["L"], "A/A"))
        curves.append(BodeCurve(dname, "off", "plant", f, resp["off"]["G_y"], "m/A"))
        curves.append(BodeCurve(dname, "off", "valve", f, resp["off"]["G_xv"], "m/A"))
    return figs, curves


def _band(f, f_r):
    if f_r is None or not math.isfinite(f_r):
        return None
    k = (f >= f_r / 2) & (f <= 2 * f_r)
    return k if k.any() else None


def _band_peak_db(f, H, f_r):
    """Largest |H| [dB] in the resonance band [f_r/2, 2 f_r] (the "maximum" of the peak
    reduction; on an integrating loop transfer the global maximum is at DC)."""
    k = _band(f, f_r)
    return None if k is None else float(20 * np.log10(np.max(np.abs(H[k]))))


def _band_peak_hz(f, H, f_r):
    """Frequency of the largest |H| in the resonance band, or None if that is at a band edge
    (then there is no resonance peak in the band)."""
    k = _band(f, f_r)
    if k is None:
        return None
    j = int(np.argmax(np.abs(H[k])))
    return None if j in (0, int(k.sum()) - 1) else float(f[k][j])


def _db_at(f, H, f0):
    return 20 * math.log10(abs(metrics.interp_response(f, H, f0)))


def sensitivity_analysis(case, warnings: list):
    """Vibration sensitivity (paper Figure 6): body acceleration → x_g, x_v, y of the open-loop
    plant (extend operating point), for each spring-tube stiffness of the case's family."""
    f = frequency_grid(case)
    curves = []
    w = 2 * np.pi * f
    for K_a in case.vibration.spring_tube_family:
        plant = Plant.from_case(case, spring_tube_stiffness=K_a)
        lin = plant.linearize(1)
        H = control.frequency_response(lin, w).complex
        for out in ("x_g", "x_v", "y"):
            curves.append(SensitivityCurve(out, K_a, f, H[OUTPUT_NAMES.index(out), 1]))
    return curves


# ----------------------------------------------------------------------------------------------
# time domain
# ----------------------------------------------------------------------------------------------
def _check_run(r: SimResult, what: str, warnings: list) -> bool:
    if not r.ok:
        warnings.append(f"{what}: the simulation {r.message}")
        return False
    if r.n_saturated:
        warnings.append(f"{what}: amplifier current limit hit in {r.n_saturated} samples")
    return True


def step_analysis(case, engine: Engine, warnings: list, adaptive_f0: float | None = None):
    """Step runs (MODEL.md §7.2): +amplitude extending, −amplitude retracting, each notch mode.

    ``adaptive_f0``: the adaptive notch starts where the sine runs left it (a controller in
    service keeps its adapted frequency from test to test); default the case's initial one.
    """
    st = case.tests.step
    fs = engine.fs
    n = int(round((PREROLL_S + st.duration) * fs))
    t = (np.arange(n) + 1) / fs
    figs, traces = {}, []
    for dname, sign in DIR_SIGN.items():
        ref = np.where(t > PREROLL_S + 0.5 / fs, sign * st.amplitude, 0.0)
        a_env = vibration.environment(case, t)
        figs[dname] = {}
        for m in MODES:
            r = engine.simulate(ref, notch=m, a_env=a_env, f0=adaptive_f0 if m == "adaptive" else None)
            ok = _check_run(r, f"step.{dname}.{m}", warnings)
            if ok:
                sm = metrics.step_metrics(r.t, r.y, y_initial=0.0, reference=sign * st.amplitude, step_time=PREROLL_S)
                if not math.isfinite(sm.settling_time_s):
                    warnings.append(f"step.{dname}.{m}.settling_time_s: null, the response never stays within the "
                                    f"2 % band in {st.duration:g} s (it keeps oscillating)")
                figs[dname][m] = StepFigures(sm.rise_time_s, sm.overshoot_percent, sm.settling_time_s,
                                             sm.peak_time_s - PREROLL_S if sm.peak_time_s is not None else None,
                                             sm.steady_state_error, sm.initial_value, sm.final_value, sign * st.amplitude)
            else:
                figs[dname][m] = StepFigures(None, None, None, None, None)
            rr = r.trimmed()
            traces.append(Trace("step", dname, m, rr.t, rr.ref, rr.y, rr.acc, rr.i, rr.notch_hz, r.message))
    return figs, traces


def sine_analysis(case, engine: Engine, warnings: list):
    """Sine runs (MODEL.md §7.3): each ``[[tests.sine]]`` command, each notch mode; THD of the
    table displacement (harmonics up to 500 Hz; ``thd5_percent``: harmonics 2–5), IEC 60068-2-6
    distortion on displacement and acceleration, amplitude ratio and phase lag (coherent,
    integer number of cycles after ``settle_cycles``)."""
    fs = engine.fs
    figs, traces, conv = {}, [], {}
    for s in case.sine_tests:
        n = int(round((s.settle_cycles + s.cycles) / s.frequency * fs))
        t = (np.arange(n) + 1) / fs
        ref = s.amplitude * np.sin(2 * np.pi * s.frequency * t)
        a_env = vibration.environment(case, t)
        figs[s.name] = {}
        for m in MODES:
            r = engine.simulate(ref, notch=m, a_env=a_env)
            ok = _check_run(r, f"sine.{s.name}.{m}", warnings)
            settle = s.settle_cycles / s.frequency
            # the notch frequency of the run: its mean over the analysed cycles
            fn = None if m == "off" else (float(np.mean(r.notch_hz[r.t >= settle])) if r.ok else None)
            if ok:
                md = metrics.sine_metrics(r.t, r.y, s.frequency, reference=ref, settle_time=settle)
                ma = metrics.sine_metrics(r.t, r.acc, s.frequency, settle_time=settle)
                figs[s.name][m] = SineFigures(md.thd_percent, md.distortion_percent, ma.distortion_percent,
                                              md.amplitude_ratio, md.phase_lag_deg, fn, md.thd5_percent,
                                              md.harmonics_used, s.frequency, s.amplitude)
                if m == "adaptive":
                    conv[s.name] = fn
            else:
                figs[s.name][m] = SineFigures(None, None, None, None, None, fn)
            rr = r.trimmed()
            traces.append(Trace("sine", s.name, m, rr.t, rr.ref, rr.y, rr.acc, rr.i, rr.notch_hz, r.message))
    return figs, traces, conv


def converged_notch(case, sine_conv) -> float:
    """The adaptive notch frequency for the frequency analyses and the step runs (MODEL.md §7.1:
    "use the frequency the adaptation converged to in the time-domain runs"): the mean, over the
    adaptive sine runs, of each run's notch frequency averaged over its analysed cycles (the
    sine runs are the long ones and move in both directions). Without sine tests: the case's
    initial frequency."""
    vals = [v for v in sine_conv.values() if v is not None and math.isfinite(v)]
    return float(np.mean(vals)) if vals else case.notch.initial_frequency


def analyse_case(case, progress=None):
    """Run every analysis of the case; returns a dict of the pieces :mod:`shakecli.run` assembles."""
    warnings: list[str] = []
    timings = {}

    def tick(name, t0):
        timings[name] = time.perf_counter() - t0
        if progress:
            progress(name, timings[name])

    t0 = time.perf_counter()
    plant = Plant.from_case(case)
    engine = Engine(case, plant=plant)
    derived = derived_quantities(case, plant)
    envelope = envelope_analysis(case, plant, warnings)  # before the runs: a test outside is said first
    tick("setup", t0)
    t0 = time.perf_counter()
    sine, sine_tr, conv = sine_analysis(case, engine, warnings)
    f_conv = converged_notch(case, conv)
    tick("sine", t0)
    t0 = time.perf_counter()
    step, step_tr = step_analysis(case, engine, warnings, adaptive_f0=f_conv)
    tick("step", t0)
    t0 = time.perf_counter()
    notch_hz = {d: f_conv for d in DIR_SIGN}
    freq, bode = frequency_analysis(case, plant, notch_hz, warnings)
    sens = sensitivity_analysis(case, warnings)
    tick("frequency", t0)
    valve = None
    if case.tests.valve.items:
        t0 = time.perf_counter()
        valve = valve_analysis(case, warnings)
        tick("valve", t0)
    return dict(derived=derived, frequency=freq, bode=bode, sensitivity=sens, step=step, sine=sine,
                traces=step_tr + sine_tr, warnings=warnings, timings=timings, notch_hz=notch_hz,
                envelope=envelope, valve=valve)


def envelope_analysis(case, plant: Plant, warnings: list) -> dict:
    """The table envelope (MODEL.md §7.5, :mod:`shakecli.envelope`): every step and sine
    command checked; violations are warned (the runs still happen, and are reported)."""
    from shakecli import envelope

    lim, points, violations, warn = envelope.check_case(case, plant)
    warnings.extend(warn)
    f_lo = min([case.tests.frequency.f_min] + [s.frequency for s in case.sine_tests]) / 2
    return dict(limits=lim, points=points, violations=violations,
                curve=envelope.envelope_curve(lim, f_min=f_lo, f_max=1.5 * case.table.frequency_max))


def valve_analysis(case, warnings: list):
    """The virtual servo-valve bench (MODEL.md §7.4, :mod:`shakecli.valve_bench`) on the items of
    ``[tests.valve]``; its warnings are prefixed ``valve``."""
    from shakecli import valve_bench

    res = valve_bench.run_bench(case)
    warnings.extend(res.warnings)
    return res
