"""The analyses of ``shakecli run`` (docs/metrics.md): frequency, step and sine, each for extend and
retract and for the notch off / fixed / adaptive, plus the vibration sensitivity (Figure 6).

Time-domain runs use :class:`shakecli.sim.engine.Engine` (the nonlinear plant); frequency figures
use the linearisation of the *same* plant at the direction's operating point, discretised with
a zero-order hold at the controller rate and closed with exactly the controller, delay, notch
and amplifier that the engine runs (:func:`linear_loop`).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import control
import numpy as np

from shakecli import metrics
from shakecli.case.schema import sine_record_samples
from shakecli.metrics.sine import meaningful_distortion
from shakecli.model.derived import derived_quantities
from shakecli.model.plant import OUTPUT_NAMES, Plant
from shakecli.notch.design import design_from_rejection
from shakecli.results import (
    MODES,
    BodeCurve,
    EnvelopeCurve,
    EnvelopePoint,
    EnvelopeViolation,
    FrequencyFigures,
    SensitivityCurve,
    SineFigures,
    StepFigures,
    Trace,
)
from shakecli.results import WarningRecord as W
from shakecli.sim import vibration
from shakecli.sim.engine import Engine, SimResult

if TYPE_CHECKING:  # imported where they run (the envelope and the valve bench load lazily)
    from shakecli.analysis.envelope import TableLimits
    from shakecli.analysis.valve_bench import ValveBenchResult

from shakecli.seams import DIR_SIGN  # noqa: E402  (one definition: shakecli.seams)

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

    @cached_property
    def poles(self):
        return np.linalg.eigvals(np.asarray(self.closed.A)) if self.closed.nstates else np.array([])

    @cached_property
    def stable(self) -> bool:
        p = self.poles
        return bool(np.all(np.abs(p) < 1.0 - 1e-9)) if p.size else True

    def z(self, f_hz):
        return np.exp(1j * 2 * np.pi * np.asarray(f_hz) * self.Ts)


def _notch_resp(notch, f_hz):
    return np.ones(len(f_hz), complex) if notch is None else notch.response(f_hz)


#: modal forms of the discrete plants evaluated recently: id -> (system, λ, C V, V⁻¹ B, D)
_MODAL: dict = {}


def _modal(sys: control.StateSpace):
    """``(λ, C V, V⁻¹ B, D)`` of ``A = V diag(λ) V⁻¹``, or None when ``V`` is ill-conditioned
    (then :func:`discrete_response` solves instead)."""
    hit = _MODAL.get(id(sys))
    if hit is not None and hit[0] is sys:
        return hit[1]
    from scipy.linalg import matrix_balance

    A, B, C, D = (np.asarray(m) for m in (sys.A, sys.B, sys.C, sys.D))
    # balance first (the states mix Pa and m): A = T Ab T⁻¹ with T diagonal
    Ab, T = matrix_balance(A, permute=False)
    t = np.diag(T)
    lam, V = np.linalg.eig(Ab)
    form = None
    if np.linalg.cond(V) < 1e8:
        form = (lam, (C * t) @ V, np.linalg.solve(V, (B / t[:, None]).astype(complex)), D)
    if len(_MODAL) > 64:
        _MODAL.clear()
    _MODAL[id(sys)] = (sys, form)
    return form


def discrete_response(sys: control.StateSpace, z, rows=None, cols=None) -> np.ndarray:
    """``H(z) = C (zI − A)⁻¹ B + D`` of a discrete state-space system at the points ``z``,
    as an array (outputs, inputs, len(z)).

    Evaluated in the modal form ``Σ_j (C v_j)(w_j B)/(z − λ_j) + D`` (one eigen-decomposition
    per system, cached), so one frequency costs microseconds and serves the exact refinements
    as well as the plot grid; a batched linear solve when the eigenvectors are ill-conditioned.
    """
    z = np.atleast_1d(np.asarray(z, complex))
    form = _modal(sys)
    rows = slice(None) if rows is None else rows
    cols = slice(None) if cols is None else cols
    if form is not None:
        lam, CV, WB, D = form
        R = 1.0 / (z[None, :] - lam[:, None])  # (n, nz)
        return np.einsum("pj,jm,jk->pmk", CV[rows], WB[:, cols], R) + D[rows][:, cols][:, :, None]
    A, B, C, D = (np.asarray(m) for m in (sys.A, sys.B, sys.C, sys.D))
    B, C, D = B[:, cols], C[rows], D[rows][:, cols]
    M = z[:, None, None] * np.eye(A.shape[0]) - A[None]
    X = np.linalg.solve(M, np.broadcast_to(B.astype(complex), (z.size,) + B.shape))
    H = C[None] @ X + D[None]
    return np.moveaxis(H, 0, -1)


_IY, _IA, _IXV = OUTPUT_NAMES.index("y"), OUTPUT_NAMES.index("y_ddot"), OUTPUT_NAMES.index("x_v")


def loop_responses(case, loop: LinearLoop, f_hz, loop_only: bool = False):
    """Frequency responses (complex arrays over ``f_hz``) of the discrete loop:

    - ``T``: reference → y (closed loop), ``S``: sensitivity 1/(1+L)
    - ``L``: loop transfer broken at the amplifier input, ``L = K_amp z^-d N (C + K_v D) G_y + K_amp z^-d N K_a G_a``
    - ``G_y``: plant current → y, ``G_xv``: valve current → spool (both ZOH-discretised)
    - ``V_y``: environmental vibration → y in closed loop

    ``loop_only``: only ``T``, ``S``, ``L`` and ``G_y`` (the paths the figures are computed on;
    what the exact refinements evaluate many times).
    """
    ct = case.controller
    Ts = loop.Ts
    z = loop.z(f_hz)
    zi = 1.0 / z
    if loop_only:
        Hp = discrete_response(loop.plant_d, z, rows=[_IY, _IA], cols=[0])
        G_y, G_a, G_xv = Hp[0, 0], Hp[1, 0], None
    else:
        Hp = discrete_response(loop.plant_d, z)  # (outputs, inputs, nf)
        G_y, G_a, G_xv = Hp[_IY, 0], Hp[_IA, 0], Hp[_IXV, 0]
    C = ct.kp + ct.ki * Ts / (1 - zi)
    D = (1 - zi) / Ts
    F = ct.amplifier_gain * zi ** ct.computation_delay * _notch_resp(loop.notch, f_hz)
    L = F * ((C + ct.kv * D) * G_y + ct.ka * G_a)
    T = F * (C + ct.velocity_feedforward * D) * G_y / (1 + L)
    S = 1 / (1 + L)
    V_y = Hp[_IY, 1] / (1 + L) if (not loop_only and Hp.shape[1] > 1) else None
    return {"T": T, "S": S, "L": L, "G_y": G_y, "G_xv": G_xv, "V_y": V_y}


def linear_loop(case, plant_ss: control.StateSpace, notch=None) -> LinearLoop:
    """Close the loop around the ZOH discretisation of ``plant_ss`` (continuous, inputs i, a_b).

    The augmented state is (plant, integrator, last y, last r, notch (2), delay line); the
    update is written once, exactly as :func:`shakecli.sim.kernels.run_loop` computes a sample, and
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


#: frequency at which the DC gain is taken [Hz]: z = exp(j 2π f Ts) → 1; the plant's table
#: position is an integrator (a pole at z = 1), so z = 1 itself is the limit, not a sample
F_DC_HZ = 1e-7


def _cl_pole_seeds(loop: LinearLoop, zeta_max: float = 0.5) -> list[float]:
    """Frequencies [Hz] of the loop's lightly damped poles (seeds for the peak search)."""
    out = []
    for pz in loop.poles:
        if pz.imag <= 0 or abs(pz) <= 0:
            continue
        s_ = np.log(pz) / loop.Ts
        wn = abs(s_)
        if wn > 0 and -s_.real / wn < zeta_max:
            out.append(float(s_.imag / (2 * np.pi)))
    return out


def _unstable_poles(loop: LinearLoop) -> tuple:
    """Closed-loop poles outside the unit circle as (frequency Hz, growth rate 1/s)."""
    return tuple((abs(np.angle(p)) / (2 * np.pi * loop.Ts), math.log(abs(p)) / loop.Ts)
                 for p in loop.poles if abs(p) >= 1 and p.imag >= 0)


def _db1(H) -> float:
    a = abs(complex(H))
    return 20 * math.log10(a) if a > 0 else -math.inf


def frequency_analysis(case, plant: Plant, notch_hz: dict, warnings: list):
    """Figures of docs/metrics.md (frequency response) for each direction and notch mode.

    Every figure is computed on the linearised discrete loop at exact frequencies
    (:mod:`shakecli.analysis.exact_frequency`, all searches of all loops driven together); the grid of
    ``[tests.frequency]`` brackets the searches and draws the plots:

    - ``resonance_hz`` / ``peak_db``: from the poles, the local maximum of ``|T|`` (reference →
      y) next to a lightly damped closed-loop pole pair (the largest if several), refined by a
      bracketed search; null when no such pole shows a peak;
    - ``attenuation_at_resonance_db``: ``|T_off(f_r)| / |T_notch(f_r)|`` at the no-notch
      closed-loop resonance ``f_r`` (the paper's peak gain reduction);
    - ``peak_reduction_db``: ``max|T_off| − max|T_notch|`` over the band (the new maximum may be
      elsewhere, at low frequency for a notched loop);
    - ``peak_above_dc_db``: ``max|T| / |T(z → 1)|`` over the band, at ``band_max_hz`` (0 dB when
      the maximum is the DC gain): the closed-loop peak of any table, resonant or not;
    - ``bandwidth_3db_hz``: first frequency 3 dB below the DC gain ``|T(z → 1)|``;
      ``bandwidth_90deg_hz``: first −90° of ``T``; margins on ``L``;
    - ``loop_notch_depth_db``: ``|L_off| / |L_notch|`` at the plant's hydraulic resonance (the
      notch's own depth there, a property of the filter; not the paper's attenuation).

    A loop whose linearised closed loop is unstable has no frequency response: its figures
    (and, for the no-notch loop, every attenuation and peak reduction) are null, and the reason
    is added to ``warnings``. The direction's static load follows ``operating.load_sense``
    (:meth:`Plant.for_direction`).

    Parameters
    ----------
    notch_hz : {"extend": f, "retract": f} — the frequency the adaptive notch converged to in
        the time-domain runs (used for the "adaptive" column, and said so in ``path``).

    Returns (figures: dir -> mode -> FrequencyFigures, curves: list of BodeCurve).
    """
    from shakecli.analysis import exact_frequency as xf

    f = frequency_grid(case)
    loops, resp, f_notch = {}, {}, {}
    for dname, sign in DIR_SIGN.items():
        lin = plant.for_direction(sign).linearize(sign)
        f_notch[dname] = {"off": None, "fixed": case.notch.fixed_frequency, "adaptive": notch_hz.get(dname)}
        for m in MODES:
            fn = f_notch[dname][m]
            design = None if (m == "off" or fn is None) else notch_design(case, fn)
            loops[dname, m] = linear_loop(case, lin, design)
            resp[dname, m] = loop_responses(case, loops[dname, m], f)

    def evaluate(loop, ff):
        R = loop_responses(case, loop, ff, loop_only=True)
        R["Gv"] = R["G_y"] * (2j * np.pi * ff)  # current -> table velocity
        return R

    # phase 1: every search of every loop, in lockstep
    jobs, names = [], []
    for (dname, m), lp in loops.items():
        seeds = _cl_pole_seeds(lp)
        todo = {"margins": xf.margins_search("L", f)}
        if m == "off":
            todo["f_h"] = xf.peak_search("Gv", f, seeds=seeds)
        if lp.stable:
            todo |= {"band_max": xf.peak_search("T", f, seeds=seeds), "res": xf.resonance_search("T", f, seeds),
                     "bw3": xf.bandwidth_3db_search("T", f, F_DC_HZ), "bw90": xf.bandwidth_phase_search("T", f)}
        for what, gen in todo.items():
            jobs.append((lp, gen))
            names.append((dname, m, what))
    got = dict(zip(names, xf.drive(evaluate, jobs)))

    # phase 2: the point values at the no-notch resonance and the plant resonance
    f_r, f_h = {}, {}
    for dname in DIR_SIGN:
        fh = got[dname, "off", "f_h"][0]
        f_h[dname] = fh if f[0] < fh < f[-1] else math.nan
        fr = got.get((dname, "off", "res"), (math.nan, math.nan))[0]
        f_r[dname] = fr if math.isfinite(fr) else None
    jobs, names = [], []
    for (dname, m), lp in loops.items():
        if f_r[dname] is not None:
            jobs.append((lp, xf.values_search("T", [f_r[dname]])))
            names.append((dname, m, "T(f_r)"))
        if math.isfinite(f_h[dname]):
            jobs.append((lp, xf.values_search("L", [f_h[dname]])))
            names.append((dname, m, "L(f_h)"))
        if lp.stable:  # the true DC gain |T(z -> 1)|, the reference of peak_above_dc_db
            jobs.append((lp, xf.values_search("T", [F_DC_HZ])))
            names.append((dname, m, "T(0)"))
    got |= {k: complex(v[0]) for k, v in zip(names, xf.drive(evaluate, jobs))}

    figs, curves = {}, []
    for dname in DIR_SIGN:
        off = loops[dname, "off"]
        where0 = f"frequency.{dname}"
        pk0 = got[dname, "off", "band_max"][1] if off.stable else None
        if off.stable and f_r[dname] is None:
            warnings.append(W("null", f"{where0}.off.resonance_hz", f"null, no lightly damped closed-loop pole of the no-notch "
                            f"loop shows a peak in {f[0]:g}-{f[-1]:g} Hz, so attenuation_at_resonance_db is null"))
        if not off.stable:
            desc = ", ".join(f"{fp:.1f} Hz (growth {g:.3g} 1/s)" for fp, g in _unstable_poles(off))
            warnings.append(W("unstable", where0, f"the linearised closed loop without notch is unstable (poles outside the unit "
                            f"circle at {desc}): its frequency response does not exist, so resonance_hz, peak_db, "
                            f"bandwidths, attenuation_at_resonance_db and peak_reduction_db are null for it and "
                            f"attenuation/peak reduction for every notch; loop_notch_depth_db is the notch's depth on "
                            f"the loop transfer L"))
        figs[dname] = {}
        for m in MODES:
            R, lp = resp[dname, m], loops[dname, m]
            where = f"{where0}.{m}"
            stable = lp.stable
            res_hz = peak_db = bw3 = bw90 = None
            if stable:
                fpk, pk = got[dname, m, "res"]
                if math.isfinite(fpk):
                    res_hz, peak_db = fpk, pk
                elif m != "off":
                    warnings.append(W("null", f"{where}.resonance_hz, peak_db",
                                      f"null, no lightly damped closed-loop pole shows a "
                                    f"peak in {f[0]:g}-{f[-1]:g} Hz (the notch removed the resonance)"))
                b3, b90 = got[dname, m, "bw3"], got[dname, m, "bw90"]
                bw3 = b3 if math.isfinite(b3) else None
                bw90 = b90 if math.isfinite(b90) else None
                if bw3 is None:
                    warnings.append(W("null", f"{where}.bandwidth_3db_hz",
                                      "null, |T| does not fall 3 dB below its DC gain in the band"))
                if bw90 is None:
                    warnings.append(W("null", f"{where}.bandwidth_90deg_hz",
                                      "null, the phase of T does not reach -90 deg in the band"))
            elif m != "off" or off.stable:
                desc = ", ".join(f"{fp:.1f} Hz" for fp, _g in _unstable_poles(lp))
                warnings.append(W("unstable", where, f"null closed-loop figures, the linearised closed loop is unstable "
                                                      f"(poles at {desc})"))
            band_hz = above_dc = None
            if stable:
                fbm, bm = got[dname, m, "band_max"]
                dc_db = _db1(got[dname, m, "T(0)"])
                if math.isfinite(fbm) and math.isfinite(bm) and math.isfinite(dc_db):
                    band_hz, above_dc = fbm, max(bm - dc_db, 0.0)
            mg = got[dname, m, "margins"]
            # attenuation and peak reduction: closed-loop figures against the no-notch loop
            if m == "off":
                att = 0.0 if (off.stable and f_r[dname] is not None) else None
                pred = 0.0 if off.stable else None
                depth = 0.0
            else:
                att = pred = None
                if off.stable and stable and f_r[dname] is not None:
                    att = _db1(got[dname, "off", "T(f_r)"]) - _db1(got[dname, m, "T(f_r)"])
                    if not math.isfinite(att):
                        warnings.append(W("null", f"{where}.attenuation_at_resonance_db",
                                          "null, the notch zero sits exactly at f_r"))
                        att = None
                elif off.stable and not stable:
                    warnings.append(W("null", f"{where}.attenuation_at_resonance_db, peak_reduction_db",
                                      "null, the loop with this "
                                      "notch is unstable"))
                if off.stable and stable and pk0 is not None:
                    pred = pk0 - got[dname, m, "band_max"][1]
                depth = None
                if math.isfinite(f_h[dname]):
                    depth = _db1(got[dname, "off", "L(f_h)"]) - _db1(got[dname, m, "L(f_h)"])
                    depth = depth if math.isfinite(depth) else None
            path = "reference -> y (closed loop)"
            if m == "adaptive":
                path += "; adaptive notch at the frequency the time-domain runs converged to"
            figs[dname][m] = FrequencyFigures(
                resonance_hz=res_hz, peak_db=peak_db,
                bandwidth_3db_hz=bw3, bandwidth_90deg_hz=bw90,
                gain_margin_db=mg.gain_margin_db, phase_margin_deg=mg.phase_margin_deg,
                attenuation_at_resonance_db=att, peak_reduction_db=pred,
                notch_frequency_hz=f_notch[dname][m], path=path, stable=stable,
                closed_loop_poles_hz=_unstable_poles(lp) if not stable else (),
                loop_notch_depth_db=depth, plant_resonance_hz=f_h[dname] if math.isfinite(f_h[dname]) else None,
                peak_above_dc_db=above_dc, band_max_hz=band_hz)
            curves.append(BodeCurve(dname, m, "closed loop", f, R["T"], "m/m"))
            curves.append(BodeCurve(dname, m, "loop", f, R["L"], "A/A"))
        curves.append(BodeCurve(dname, "off", "plant", f, resp[dname, "off"]["G_y"], "m/A"))
        curves.append(BodeCurve(dname, "off", "valve", f, resp[dname, "off"]["G_xv"], "m/A"))
    return figs, curves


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
        warnings.append(W("diverged", what, f"the simulation {r.message}"))
        return False
    if r.n_saturated:
        warnings.append(W("saturation", what, f"amplifier current limit hit in {r.n_saturated} samples"))
    return True


def step_analysis(case, engine: Engine, warnings: list, adaptive_f0: float | None = None):
    """Step runs (docs/metrics.md): +amplitude extending, −amplitude retracting, each notch mode;
    each run twice, with the vibration environment and sensor noise (the trace, and the
    vibration band) and without (the step figures, :func:`_step_figures`).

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
        # the direction's static load (operating.load_sense = "opposing": A_2 p_L pushing back
        # on a retracting step); the same engine when the load does not change
        pd = engine.plant.for_direction(sign)
        eng = engine if pd is engine.plant else Engine(case, plant=pd)
        for m in MODES:
            f0 = adaptive_f0 if m == "adaptive" else None
            r = eng.simulate(ref, notch=m, a_env=a_env, f0=f0)
            ok = _check_run(r, f"step.{dname}.{m}", warnings)
            # the deterministic figures: the same step without the environment and the sensor noise
            rc = eng.simulate(ref, notch=m, a_env=None, f0=f0, noise=False) if ok else r
            if ok and not rc.ok:
                warnings.append(W("diverged", f"step.{dname}.{m}", f"the simulation without vibration {rc.message}"))
                ok = False
            if ok:
                figs[dname][m] = _step_figures(rc, r, sign * st.amplitude, st, f"step.{dname}.{m}", warnings)
            else:
                figs[dname][m] = StepFigures(None, None, None, None, None)
            rr = r.trimmed()
            yc = rc.trimmed().y if (ok and rc is not r) else None
            yc = yc[: rr.t.size] if yc is not None and yc.size >= rr.t.size else None
            traces.append(Trace("step", dname, m, rr.t, rr.ref, rr.y, rr.acc, rr.i, rr.notch_hz, r.message,
                                y_clean=yc, settings={"step_time_s": PREROLL_S, "initial": 0.0,
                                                      "final": sign * st.amplitude}))
    return figs, traces


def _step_figures(rc: SimResult, r: SimResult, cmd: float, st, where: str, warnings: list) -> StepFigures:
    """The step figures of docs/metrics.md ("Step"): MATLAB ``stepinfo(y, t, yfinal, yinit)``
    with the command as ``yfinal`` on the run without vibration and noise ``rc`` (the figures
    refer to the command, so a response that settles off it shows that); beside them the
    vibration band of the run ``r`` with them, ``y - y_clean`` once ``rc`` has settled (the last
    half of the record if it never does), and the settling of ``r`` into ``cmd +- max(2 %,
    vibration_peak)``."""
    sm = metrics.step_metrics(rc.t, rc.y, y_initial=0.0, y_final=cmd, reference=cmd, step_time=PREROLL_S)
    amp = abs(cmd)
    if not math.isfinite(sm.settling_time_s):
        if abs(sm.steady_state_error) > 0.02 * amp:
            why = f"it settles at {sm.measured_final_value * 1e3:.4g} mm against the {cmd * 1e3:.4g} mm command"
        else:
            why = "it keeps oscillating"
        warnings.append(W("null", f"{where}.settling_time_s", f"null, the response without vibration never stays "
                          f"within the 2 % band of the command in {st.duration:g} s ({why})"))
    t_settled = (PREROLL_S + sm.settling_time_s if math.isfinite(sm.settling_time_s)
                 else PREROLL_S + st.duration / 2)
    peak, rms = metrics.vibration_band(r.t, r.y, rc.y, t_from=t_settled)
    settle_vib = None
    band = max(0.02, peak / amp) if (amp > 0 and math.isfinite(peak)) else math.nan
    if math.isfinite(band) and band >= 1.0:
        warnings.append(W("null", f"{where}.settling_time_vibration_s",
                          f"null, the vibration band ({peak * 1e3:.3g} mm) is not smaller than the "
                          f"{amp * 1e3:.3g} mm step"))
    elif math.isfinite(band):
        sv = metrics.step_metrics(r.t, r.y, y_initial=0.0, y_final=cmd, reference=cmd, step_time=PREROLL_S,
                                  settling_band=band).settling_time_s
        settle_vib = sv if math.isfinite(sv) else None
        if settle_vib is None:
            warnings.append(W("null", f"{where}.settling_time_vibration_s",
                              f"null, the response with vibration never stays within the command +- "
                              f"{100 * band:.3g} % (max of 2 % and the vibration band)"))
    # peak_time_s counts from the step already (step_time = PREROLL_S)
    return StepFigures(sm.rise_time_s, sm.overshoot_percent, sm.settling_time_s, sm.peak_time_s,
                       sm.steady_state_error, sm.initial_value, sm.measured_final_value, cmd,
                       vibration_peak=peak if math.isfinite(peak) else None,
                       vibration_rms=rms if math.isfinite(rms) else None, settling_time_vibration_s=settle_vib)


def sine_analysis_options(case) -> dict:
    """The distortion settings of the case's sine analyses (``tests.thd_harmonics``,
    ``tests.thdn_band``), as :func:`shakecli.metrics.sine_metrics` keywords; ``run --format
    traces`` writes them beside each sine trace so that ``analyze`` repeats the analysis."""
    return {"thd_harmonics": int(case.tests.thd_harmonics), "thdn_band_hz": float(case.tests.thdn_band)}


def sine_analysis(case, engine: Engine, warnings: list):
    """Sine runs (docs/metrics.md): each ``[[tests.sine]]`` command, each notch mode; of the
    table displacement the harmonic THD (orders 2..``tests.thd_harmonics``), THD+N (up to
    ``tests.thdn_band``), the MATLAB ``thd`` figure (orders 2..6, ``thd_matlab_percent``), the
    IEC 60068-2-6 distortion on displacement and acceleration, amplitude ratio and phase lag
    (coherent, integer number of cycles after ``settle_cycles``)."""
    fs = engine.fs
    figs, traces, conv = {}, [], {}
    opts = sine_analysis_options(case)
    for s in case.sine_tests:
        n = sine_record_samples(s.settle_cycles, s.cycles, s.frequency, fs)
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
                md = metrics.sine_metrics(r.t, r.y, s.frequency, reference=ref, settle_time=settle, **opts)
                ma = metrics.sine_metrics(r.t, r.acc, s.frequency, settle_time=settle, **opts)
                d_acc, why = meaningful_distortion(ma.distortion_percent, "the RMS acceleration")
                if why:
                    warnings.append(W("null", f"sine.{s.name}.{m}.distortion_accel_percent", why))
                if m == "adaptive":
                    f0 = case.notch.initial_frequency
                    moved = float(np.max(np.abs(r.notch_hz - f0))) if r.notch_hz.size else 0.0
                    if moved < NOTCH_MOVED_HZ:
                        warnings.append(W("adaptation", f"sine.{s.name}.adaptive",
                                          f"the adaptive notch never left its initial frequency {f0:g} Hz (largest "
                                          f"excursion {moved:.2g} Hz): its results are those of a fixed notch at "
                                          f"{f0:g} Hz"))
                figs[s.name][m] = SineFigures(md.thd_percent, md.distortion_percent, d_acc,
                                              md.amplitude_ratio, md.phase_lag_deg, fn, md.thd5_percent,
                                              md.harmonics_used, s.frequency, s.amplitude,
                                              thdn_percent=md.thdn_percent, thdn_band_hz=md.thdn_band_hz)
                if m == "adaptive":
                    conv[s.name] = fn
            else:
                figs[s.name][m] = SineFigures(None, None, None, None, None, fn)
            rr = r.trimmed()
            settings = {"fundamental_hz": s.frequency, "settle_time_s": settle,
                        "thd_definition": f"harmonic THD, harmonics 2..{opts['thd_harmonics']}; THD+N up to "
                                          f"{opts['thdn_band_hz']:g} Hz; IEC 60068-2-6 distortion"} | opts
            traces.append(Trace("sine", s.name, m, rr.t, rr.ref, rr.y, rr.acc, rr.i, rr.notch_hz, r.message,
                                settings=settings))
    return figs, traces, conv


#: an adaptive notch whose frequency stays within this of its initial one [Hz] "never moved"
NOTCH_MOVED_HZ = 1e-3


def converged_notch(case, sine_conv) -> float:
    """The adaptive notch frequency for the frequency analyses and the step runs (docs/metrics.md:
    "use the frequency the adaptation converged to in the time-domain runs"): the mean, over the
    adaptive sine runs, of each run's notch frequency averaged over its analysed cycles (the
    sine runs are the long ones and move in both directions). Without sine tests: the case's
    initial frequency."""
    vals = [v for v in sine_conv.values() if v is not None and math.isfinite(v)]
    return float(np.mean(vals)) if vals else case.notch.initial_frequency


@dataclass(frozen=True)
class EnvelopeAnalysis:
    """The table envelope of a case (:func:`envelope_analysis`): the scalar ``limits`` (SI),
    the ``points`` (EnvelopePoint of every test command), the ``violations``
    (EnvelopeViolation) and the ``curve`` (EnvelopeCurve, for the plot)."""

    limits: TableLimits
    points: list[EnvelopePoint]
    violations: list[EnvelopeViolation]
    curve: EnvelopeCurve


@dataclass(frozen=True)
class CaseAnalysis:
    """Every analysis of a case (:func:`analyse_case`), the pieces :mod:`shakecli.run` assembles
    into a :class:`~shakecli.results.CaseResults`."""

    derived: dict
    frequency: dict  #: direction -> mode -> FrequencyFigures
    bode: list[BodeCurve]
    sensitivity: list[SensitivityCurve]
    step: dict  #: direction -> mode -> StepFigures
    sine: dict  #: test name -> mode -> SineFigures
    traces: list[Trace]
    warnings: list[str]
    timings: dict[str, float]  #: analysis -> wall seconds
    notch_hz: dict[str, float]  #: direction -> adaptive notch frequency [Hz]
    envelope: EnvelopeAnalysis
    valve: ValveBenchResult | None  #: None when the case has no [tests.valve] items
    frf_measured: list | tuple = ()  #: MeasuredFrf (tests.frequency.method "measured" / "both")


def analyse_case(case, progress=None) -> CaseAnalysis:
    """Run every analysis of the case; returns the pieces :mod:`shakecli.run` assembles."""
    warnings: list[str] = []
    timings: dict[str, float] = {}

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
    frf_measured: list = []
    if case.tests.frequency.method != "linear":  # the estimate on the nonlinear engine (analysis.measured_frf)
        from shakecli.analysis.measured_frf import measured_frf_analysis

        t0 = time.perf_counter()
        frf_measured = measured_frf_analysis(case, plant, warnings, linear=freq, engine=engine,
                                             loop=(linear_loop, loop_responses, notch_design))
        timings["frequency_measured"] = time.perf_counter() - t0
    valve = None
    if case.tests.valve.items:
        t0 = time.perf_counter()
        valve = valve_analysis(case, warnings)
        tick("valve", t0)
    return CaseAnalysis(derived=derived, frequency=freq, bode=bode, sensitivity=sens, step=step, sine=sine,
                        traces=step_tr + sine_tr, warnings=warnings, timings=timings, notch_hz=notch_hz,
                        envelope=envelope, valve=valve, frf_measured=frf_measured)


def envelope_analysis(case, plant: Plant, warnings: list) -> EnvelopeAnalysis:
    """The table envelope (docs/metrics.md, :mod:`shakecli.analysis.envelope`): every step and sine
    command checked; violations are warned (the runs still happen, and are reported)."""
    from shakecli.analysis import envelope

    lim, points, violations, warn = envelope.check_case(case, plant)
    warnings.extend(warn)
    f_lo = min([case.tests.frequency.f_min] + [s.frequency for s in case.sine_tests]) / 2
    return EnvelopeAnalysis(limits=lim, points=points, violations=violations,
                            curve=envelope.envelope_curve(lim, f_min=f_lo, f_max=1.5 * case.table.frequency_max))


def valve_analysis(case, warnings: list):
    """The virtual servo-valve bench (docs/metrics.md, :mod:`shakecli.analysis.valve_bench`) on the items of
    ``[tests.valve]``; its warnings are prefixed ``valve``."""
    from shakecli.analysis import valve_bench

    res = valve_bench.run_bench(case)
    warnings.extend(W("valve", "", str(w)) for w in res.warnings)
    return res
