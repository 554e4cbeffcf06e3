"""The closed-loop simulation engine (docs/model.md): digital controller at ``f_s``, one-sample
computation delay, zero-order hold, amplifier with current limit, the notch between controller
and amplifier (off / fixed / adaptive), seeded sensor noise, and the nonlinear plant
integrated between samples by :func:`shakecli.sim.kernels.run_loop`.

Integrator (why it is accurate and fast): the stiff part of the plant is the servo valve
(armature and spool poles near 1e5 rad/s), and for a given coil current and body acceleration
the valve equations (2.1)–(2.3) are linear in the valve states. The engine takes the valve
block of the complex-step Jacobian of the *same* :func:`shakecli.model.plant.plant_rhs` (and
checks that it is state-independent), advances the valve exactly with its matrix exponential,
and integrates the hydraulics and the table with RK4 on ``plant_rhs``. The step is therefore
limited by the hydraulic dynamics only (tens to a few thousand rad/s), not by the valve. The
sub-steps per sample are chosen by :func:`stable_substeps` (one at 5 kHz for the paper case)
so that ``h ρ(J_hyd) ≤ 2`` over the whole stroke, inside RK4's stability region (2.79).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from shakecli.errors import SimulationError
from shakecli.model import plant as pl
from shakecli.model.plant import Plant
from shakecli.notch.design import notch_config  # the tracker configuration of a case (the case check builds it too)
from shakecli.seams import MODES as NOTCH_MODES  # noqa: E402  (one definition: shakecli.seams)
from shakecli.sim import kernels as K

FINE_STEPS = 4  #: sub-steps of the fine step near zero table velocity
FINE_BAND = 5.0  #: fine stepping while |y'| < FINE_BAND × friction smoothing velocity
#: with spool dry friction every sub-step is split in this many (the friction is first order in
#: the step: the force is held at its end-of-step value; see shakecli.sim.kernels)
SPOOL_FRICTION_FINE = 4
ADAPT_CODES = {"notch-input": K.ADAPT_NOTCH_INPUT, "acceleration-error": K.ADAPT_ACCEL_ERROR,
               "valve-current": K.ADAPT_VALVE_CURRENT}
STATUS_TEXT = {K.STATUS_OK: "ok", K.STATUS_NONFINITE: "diverged (non-finite state)",
               K.STATUS_STROKE: "left the cylinder stroke", K.STATUS_PRESSURE: "chamber pressure diverged"}


@dataclass(frozen=True)
class ValvePropagator:
    """Exact discretisation of the (linear) valve block over sub-step ``h`` and ``h/2``.

    ``Gam_*`` columns: coil current ``i``, body acceleration ``a_b``, the affine constant
    (unit input) and the spool friction force ``F`` (held over the step). ``h`` [s] is the step.
    """

    vidx: np.ndarray
    Phi_h: np.ndarray
    Gam_h: np.ndarray
    Phi_2: np.ndarray
    Gam_2: np.ndarray
    h: float = 0.0

    @property
    def friction_gain(self) -> float:
        """``g``: spool velocity at the end of a step per unit friction force held over it
        [m/(N·s)] (negative), or 0 if the valve has no spool velocity state."""
        k = np.nonzero(self.vidx == pl.S_VV)[0]
        return float(self.Gam_h[k[0], 3]) if len(k) else 0.0


def valve_propagator(plant: Plant, h: float) -> ValvePropagator:
    """Valve block ``z' = A_z z + B_z [i, a_b] + d + b_F F`` of the plant, and its exact
    zero-order-hold discretisation (Van Loan: ``expm([[A, B], [0, 0]] τ)``) for τ = h, h/2.

    ``A_z``, ``B_z`` are the valve block of the complex-step Jacobian of :func:`plant_rhs` with
    the spool in sliding motion (:meth:`Plant.jacobians`: the dry friction is not part of the
    linear block); ``d`` is the valve's right-hand side at ``z = 0``, ``i = a_b = 0`` (the affine
    part, e.g. the nozzle-mismatch force); ``b_F = −e_{x_v'}/m_v`` is where the spool friction
    force enters (2.3). ``Φ`` and ``Γ_i, Γ_a`` come from the same matrix exponential as without
    the extra columns (bit for bit); the extra columns from a second one.

    Raises SimulationError if the valve block depends on the state (the split would not be exact).
    """
    import scipy.linalg

    act = pl.active_states(plant.p)
    vidx = np.array([s for s in act if s < pl.S_P1], dtype=np.int64)
    x_a = np.zeros(pl.N_STATES)
    x_a[pl.S_P1] = x_a[pl.S_P2] = 0.5 * plant.param("p_s")
    x_b = x_a.copy()
    x_b[vidx] = np.linspace(1e-4, 3e-4, len(vidx)) * np.array([1e-0 if s != pl.S_PLP else 1e9 for s in vidx])
    A1, B1, _, _ = plant.jacobians(x_a, 0.0, 0.0)
    A2, B2, _, _ = plant.jacobians(x_b, 1e-3, 1.0)
    Az = A1[np.ix_(vidx, vidx)]
    Bz = B1[vidx, :]
    if not (np.allclose(Az, A2[np.ix_(vidx, vidx)], rtol=1e-9, atol=0) and np.allclose(Bz, B2[vidx, :], rtol=1e-9, atol=0)):
        raise SimulationError("the valve model is not linear in its states; the split integrator does not apply")
    nv = len(vidx)

    def disc(tau):
        M = np.zeros((nv + 2, nv + 2))
        M[:nv, :nv] = Az
        M[:nv, nv:] = Bz
        E = scipy.linalg.expm(M * tau)
        return np.ascontiguousarray(E[:nv, :nv]), np.ascontiguousarray(E[:nv, nv:])

    # extra columns: the affine part d and the friction input b_F
    dxv = np.zeros(pl.N_STATES)
    x_0 = x_a.copy()
    x_0[vidx] = 0.0
    pl.valve_rhs(plant.p_sliding, x_0, 0.0, 0.0, dxv)
    B_x = np.zeros((nv, 2))
    B_x[:, 0] = dxv[vidx]
    if int(plant.p[pl.P_MODEL]) != 1 and pl.S_VV in vidx:
        B_x[list(vidx).index(pl.S_VV), 1] = -1.0 / plant.param("m_v")

    def disc_x(tau):
        M = np.zeros((nv + 2, nv + 2))
        M[:nv, :nv] = Az
        M[:nv, nv:] = B_x
        return np.ascontiguousarray(scipy.linalg.expm(M * tau)[:nv, nv:])

    Phi_h, Gam_h = disc(h)
    Phi_2, Gam_2 = disc(h / 2)
    Gam_h = np.ascontiguousarray(np.hstack([Gam_h, disc_x(h)]))
    Gam_2 = np.ascontiguousarray(np.hstack([Gam_2, disc_x(h / 2)]))
    return ValvePropagator(vidx, Phi_h, Gam_h, Phi_2, Gam_2, float(h))


def check_friction_step(plant: Plant, prop: ValvePropagator) -> None:
    """The implicit friction equation ``v = c + g F(v)`` of a step must have one root.

    ``φ(v) = v − c − g F(v)`` is increasing if ``g < 0`` and ``|g| · max(−F') < 1`` on the
    Stribeck fall (:func:`shakecli.model.valve.spool_friction_max_falling_slope`). Raises
    SimulationError naming the keys otherwise (shorter steps or a gentler Stribeck fall help).
    """
    from shakecli.model.valve import spool_friction_max_falling_slope

    if not plant.spool_friction:
        return
    g = prop.friction_gain
    s_max = spool_friction_max_falling_slope(plant.param("F_cv"), plant.param("F_sv"), plant.param("v_sv"))
    if not (g < 0.0) or abs(g) * s_max >= 0.9:
        raise SimulationError(
            f"valve.spool.static_friction / friction_velocity: the Stribeck fall of the spool friction "
            f"({s_max:.4g} N·s/m) is too steep for the step h = {prop.h:.4g} s (end-velocity gain {g:.4g} m/(N·s)): "
            "the implicit friction step would not be unique; raise friction_velocity or lower static_friction")


def stable_substeps(plant: Plant, Ts: float, limit: float = 2.0) -> int:
    """Sub-steps per sample that keep RK4 on the hydraulics inside its stability region.

    Bounds the spectral radius of the hydraulic/table block over the whole stroke by the largest
    of: the pressure modes ``β_e (g_lam + 2 K_c + C_ip + C_ep) / V_lo`` (``g_lam`` the laminar
    slope of a fully open orifice at Δp → 0, ``V_lo`` the smallest chamber volume in the stroke),
    the friction-smoothing rate ``(B_p + F_s / v_eps) / m_t`` and the hydraulic mode
    ``sqrt(β_e (A_1²/V_lo,1 + A_2²/V_lo,2) / m_t)``; returns ``ceil(Ts ρ / limit)`` (RK4's
    real-axis limit is 2.79; ``limit = 2`` leaves a margin).
    """
    g = plant.param
    y_half = 0.5 * plant.case_stroke if hasattr(plant, "case_stroke") else 0.0
    V1 = max(g("V_10") - g("A_1") * y_half, g("V_min"))
    V2 = max(g("V_20") - g("A_2") * y_half, g("V_min"))
    g_lam = g("C_d") * g("W") * g("x_vmax") * math.sqrt(2.0 / g("rho")) / math.sqrt(g("dp_lam"))
    lam_p = g("beta_e") * (g_lam + 2 * g("K_c") + g("C_ip") + g("C_ep")) / min(V1, V2)
    lam_f = (g("B_p") + g("F_s") / g("v_eps")) / g("m_t")
    w_h = math.sqrt(g("beta_e") * (g("A_1") ** 2 / V1 + g("A_2") ** 2 / V2) / g("m_t"))
    return max(1, math.ceil(Ts * max(lam_p, lam_f, w_h) / limit))


@dataclass(frozen=True)
class SimResult:
    """Time series of one run, sampled at the controller rate (SI units)."""

    t: np.ndarray  #: time [s]
    ref: np.ndarray  #: reference displacement [m] (open loop: current command [A])
    y: np.ndarray  #: table displacement [m]
    x_v: np.ndarray  #: spool displacement [m]
    i: np.ndarray  #: coil current [A]
    acc: np.ndarray  #: table acceleration [m/s²]
    p_1: np.ndarray  #: chamber 1 pressure [Pa]
    p_2: np.ndarray  #: chamber 2 pressure [Pa]
    u: np.ndarray  #: controller output after the notch [A]
    notch_hz: np.ndarray  #: notch centre frequency [Hz] (NaN if off)
    x_g: np.ndarray  #: armature displacement at the air gap [m]
    status: int = K.STATUS_OK
    k_fail: int = -1
    n_saturated: int = 0
    notch: str = "off"
    warnings: tuple = field(default_factory=tuple)

    @property
    def ok(self) -> bool:
        return self.status == K.STATUS_OK

    @property
    def message(self) -> str:
        if self.ok:
            return "ok"
        return f"{STATUS_TEXT[self.status]} at t = {self.t[self.k_fail]:.4g} s"

    def trimmed(self):
        """The samples before a failure (all of them if the run was ok)."""
        return self if self.ok else _cut(self, max(self.k_fail, 0))


def _cut(r: SimResult, k: int) -> SimResult:
    kw = {f: getattr(r, f)[:k] for f in ("t", "ref", "y", "x_v", "i", "acc", "p_1", "p_2", "u", "notch_hz", "x_g")}
    return SimResult(**kw, status=r.status, k_fail=r.k_fail, n_saturated=r.n_saturated, notch=r.notch, warnings=r.warnings)


class Engine:
    """Closed-loop simulator of one case (reuses the plant, propagators and compiled kernel).

    Parameters
    ----------
    case : the validated case
    n_sub : sub-steps per controller sample (default: :func:`stable_substeps`)
    plant : optional pre-built plant (e.g. for sweeps or a spring-tube family)
    """

    def __init__(self, case, n_sub: int | None = None, plant: Plant | None = None):
        self.case = case
        self.plant = plant or Plant.from_case(case)
        self.plant.case_stroke = case.cylinder.stroke
        self.fs = case.controller.sample_rate
        self.Ts = 1.0 / self.fs
        self.n_sub = int(n_sub) if n_sub else stable_substeps(self.plant, self.Ts)
        self.prop = valve_propagator(self.plant, self.Ts / self.n_sub)
        # finer steps while the table velocity is inside the friction-smoothing band
        friction = case.load.coulomb_friction > 0 or case.load.stiction_friction > 0
        self.n_fine = FINE_STEPS if friction else 1
        self.v_fine = FINE_BAND * case.load.friction_smoothing_velocity
        if self.plant.spool_friction:  # always fine: the spool friction is first order in the step
            self.n_fine = max(self.n_fine, SPOOL_FRICTION_FINE)
            self.v_fine = math.inf
        self.prop_fine = valve_propagator(self.plant, self.Ts / self.n_sub / self.n_fine)
        check_friction_step(self.plant, self.prop)
        check_friction_step(self.plant, self.prop_fine)
        self._x0 = None
        self._i0 = None

    # -- initial state ----------------------------------------------------------------------
    def equilibrium(self):
        """Standstill at ``y = 0`` holding the static load: (state, current).

        The loop starts there; the controller's integrator (or, for P control, a null-bias trim
        of the same value) holds the current that balances the load and the null leakage.
        """
        if self._x0 is None:
            op = self.plant.standstill()
            self._x0, self._i0 = op.x.copy(), op.i
        return self._x0.copy(), self._i0

    # -- one run ------------------------------------------------------------------------------
    def simulate(self, ref, *, notch: str = "off", a_env=None, open_loop: bool = False, seed: int | None = None,
                 f0: float | None = None, x0=None, noise: bool = True) -> SimResult:
        """Run the loop over the reference ``ref`` (one value per controller sample).

        Parameters
        ----------
        ref : table displacement reference [m] per sample (open loop: coil current [A])
        notch : "off", "fixed" or "adaptive"
        a_env : environmental body acceleration per sample [m/s²] (default zero)
        seed : sensor-noise seed (default the case's ``sensors.seed``)
        f0 : notch initial/fixed frequency [Hz] (default the case's)
        noise : add the case's sensor noise (``False``: the deterministic response, as the step
            figures are taken; docs/metrics.md, "Step")
        """
        from shakecli.notch.design import tracker_arrays

        if notch not in NOTCH_MODES:
            raise ValueError(f"notch must be one of {NOTCH_MODES}")
        case = self.case
        ref = np.ascontiguousarray(ref, dtype=np.float64)
        n = len(ref)
        a_env = np.zeros(n) if a_env is None else np.ascontiguousarray(a_env, dtype=np.float64)
        rng = np.random.default_rng(case.sensors.seed if seed is None else seed)
        s = case.sensors
        noise_y = rng.standard_normal(n) * s.displacement_noise if noise and s.displacement_noise > 0 else np.zeros(n)
        noise_a = rng.standard_normal(n) * s.acceleration_noise if noise and s.acceleration_noise > 0 else np.zeros(n)
        if x0 is None:
            x, i0 = self.equilibrium()
        else:
            x, i0 = np.array(x0, dtype=np.float64), 0.0
        c = np.zeros(K.N_CTRL)
        ct = case.controller
        c[K.C_KP], c[K.C_KI], c[K.C_KV], c[K.C_KA], c[K.C_KFF] = ct.kp, ct.ki, ct.kv, ct.ka, ct.velocity_feedforward
        c[K.C_KAMP], c[K.C_IMAX], c[K.C_TS] = ct.amplifier_gain, ct.current_limit, self.Ts
        c[K.C_DELAY] = ct.computation_delay
        c[K.C_OPEN] = 1.0 if open_loop else 0.0
        c[K.C_NOTCH] = 0.0 if (notch == "off" or open_loop) else 1.0
        c[K.C_ADAPT] = ADAPT_CODES[case.notch.adapt_signal]
        c[K.C_YMAX] = case.cylinder.stroke / 2
        c[K.C_PMAX] = 3.0 * case.operating.supply_pressure
        c[K.C_NSUB] = self.n_sub
        c[K.C_NFINE] = self.n_fine
        c[K.C_VFINE] = self.v_fine
        c_bias = 0.0 if open_loop else i0 / ct.amplifier_gain
        npar, nst = tracker_arrays(notch_config(case, "fixed" if notch == "off" else notch, f0))
        rec = np.full((n, K.N_REC), np.nan)
        ubuf = np.full(ct.computation_delay + 1, c_bias)
        pr, pf = self.prop, self.prop_fine
        status, k_fail, n_sat = K.run_loop(self.plant.p, c, pr.vidx, pr.Phi_h, pr.Gam_h, pr.Phi_2, pr.Gam_2,
                                           pf.Phi_h, pf.Gam_h, pf.Phi_2, pf.Gam_2, x, ref, a_env, noise_y,
                                           noise_a, npar, nst, rec, ubuf, c_bias)
        t = np.arange(n) * self.Ts + self.Ts
        return SimResult(t=t, ref=ref, y=rec[:, K.R_Y], x_v=rec[:, K.R_XV], i=rec[:, K.R_I], acc=rec[:, K.R_ACC],
                         p_1=rec[:, K.R_P1], p_2=rec[:, K.R_P2], u=rec[:, K.R_U], notch_hz=rec[:, K.R_F0],
                         x_g=rec[:, K.R_XG], status=int(status), k_fail=int(k_fail), n_saturated=int(n_sat), notch=notch)
