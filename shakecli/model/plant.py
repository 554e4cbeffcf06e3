"""The assembled nonlinear plant (valve + cylinder + table + body vibration) and its
linearisation at an operating point. One model, two views: the time-domain engine integrates
:func:`plant_rhs`; the frequency analyses use :meth:`Plant.linearize` of the same function.

State vector ``x`` (SI):

====  ========  =====================================================
idx   symbol    meaning
====  ========  =====================================================
0     θ         armature angle [rad]
1     θ'        armature rate [rad/s]
2     p_Lp      pilot pressure difference [Pa] (state only if V_0 > 0)
3     x_v       spool displacement [m]
4     x_v'      spool velocity [m/s]
5     p_1       chamber 1 (rodless) pressure [Pa]
6     p_2       chamber 2 (rod side) pressure [Pa]
7     y         table displacement [m]
8     y'        table velocity [m/s]
====  ========  =====================================================

Inputs: coil current ``i`` [A] and the environmental body acceleration ``a_env`` [m/s²]. The
valve body sees ``a_b = κ y'' + a_env`` (docs/model.md); its spool-axis and armature-normal
projections are ``c_s a_b`` and ``c_a a_b``. The external load is ``F_ext = A_1 p_L`` resisting
extension; with ``operating.load_sense = "opposing"`` the retract analyses use
``F_ext = −A_2 p_L`` instead (:meth:`Plant.for_direction`).

Spool–sleeve dry friction (:func:`shakecli.model.valve.spool_friction`, parameters ``F_cv``,
``F_sv``, ``v_sv``, ``v_epsv``) is part of :func:`plant_rhs`, smoothed and complex-safe. The
torque motor's magnetic hysteresis (``hyst_w``, ``hyst_rev``) is an operator with memory on the
coil current (:func:`shakecli.model.valve.hysteretic_current`): the drivers (engine, valve
bench, references) apply it to the current once per sample, before ``plant_rhs``. The pilot's
limits of the two-stage valve, the flapper's stop on the nozzles (contact stiffness ``K_N``) and
the nozzle flow saturation (at ``x_fs``, :func:`pilot_flow_saturation_travel`), are dead zones of
``x_f = r θ`` in :func:`plant_rhs` (docs/model.md, "The pilot's limits"): zero at the operating
points, so the linearisations do not see them; the engine solves them implicitly
(:func:`shakecli.sim.kernels.pilot_limit_coefficients`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shakecli._jit import interpreted, njit
from shakecli.errors import SimulationError
from shakecli.model import cylinder as cyl
from shakecli.model import load as ld
from shakecli.model import valve as vlv

N_STATES = 9
STATE_NAMES = ("theta", "theta_dot", "p_Lp", "x_v", "x_v_dot", "p_1", "p_2", "y", "y_dot")
STATE_UNITS = ("rad", "rad/s", "Pa", "m", "m/s", "Pa", "Pa", "m", "m/s")
S_THETA, S_OMEGA, S_PLP, S_XV, S_VV, S_P1, S_P2, S_Y, S_V = range(9)

OUTPUT_NAMES = ("x_v", "x_g", "y", "y_dot", "y_ddot", "p_1", "p_2")
OUTPUT_UNITS = ("m", "m", "m", "m/s", "m/s²", "Pa", "Pa")
N_OUTPUTS = len(OUTPUT_NAMES)
INPUT_NAMES = ("i", "a_b")

#: Parameter vector layout (index constants P_<NAME> are module globals, constants to numba)
PARAM_NAMES = (
    "model", "J_a", "B_a", "K_a", "K_t", "r", "b", "a", "ma_la",
    "K_q0", "K_c0", "A_N", "x_f0", "C_df", "V_0",
    "m_v", "A_v", "B_v", "K_f", "B_f0", "K_f0",
    "W", "C_d", "K_c", "x_vmax", "dp_lam",
    "omega_v", "zeta_v", "k_i", "S_a",
    "p_s", "p_t", "rho", "beta_e",
    "A_1", "A_2", "C_ip", "C_ep", "V_10", "V_20", "V_min",
    "m_t", "B_p", "K", "F_c", "F_s", "v_s", "v_eps", "F_ext",
    "kappa", "c_s", "c_a",
    # appended: spool-sleeve friction, nozzle-area mismatch, torque-motor hysteresis
    "F_cv", "F_sv", "v_sv", "v_epsv", "dA_N", "hyst_w", "hyst_rev",
    "hyst_thr",  # threshold (dead band) of the catalog valve's hysteresis [A]
    # load sense: 0 a static force F_ext resisting extension; 1 a load opposing each direction's
    # motion (F_ext = A_1 p_L extending, -F_ret = -A_2 p_L retracting; Plant.for_direction)
    "load_sense", "F_ret",
    # the pilot's stop: contact stiffness of the flapper on a nozzle at |x_f| = x_f0 [N/m]
    "K_N",
)
N_PARAMS = len(PARAM_NAMES)
P_MODEL = 0
(P_J_A, P_B_A, P_K_A, P_K_T, P_R, P_B, P_A, P_MA_LA, P_K_Q0, P_K_C0, P_A_N, P_X_F0, P_C_DF, P_V_0,
 P_M_V, P_A_V, P_B_V, P_K_F, P_B_F0, P_K_F0, P_W, P_C_D, P_K_C, P_X_VMAX, P_DP_LAM, P_OMEGA_V,
 P_ZETA_V, P_K_I, P_S_A, P_P_S, P_P_T, P_RHO, P_BETA_E, P_A_1, P_A_2, P_C_IP, P_C_EP, P_V_10, P_V_20,
 P_V_MIN, P_M_T, P_B_P, P_K, P_F_C, P_F_S, P_V_S, P_V_EPS, P_F_EXT, P_KAPPA, P_C_S, P_C_A,
 P_F_CV, P_F_SV, P_V_SV, P_V_EPSV, P_DA_N, P_HYST_W, P_HYST_REV, P_HYST_THR, P_LOAD_SENSE, P_F_RET, P_K_N) = range(1, N_PARAMS)
#: load-sense codes of ``operating.load_sense``
LOAD_SENSE_CODES = {"extension": 0, "opposing": 1}
#: parameters of the spool-sleeve dry friction (zeroed for the linear "sliding" view)
FRICTION_PARAMS = (P_F_CV, P_F_SV)


@njit
def hydraulic_rhs(p, x, dx):
    """Cylinder and table part of :func:`plant_rhs`: writes ``dx[S_P1:S_V+1]``, returns y''.

    It depends on the valve only through the spool position ``x[S_XV]`` (flows) — not on the
    current or the body acceleration — which is what lets the engine advance it separately.
    """
    x_v = x[S_XV]
    p_1 = x[S_P1]
    p_2 = x[S_P2]
    y = x[S_Y]
    v = x[S_V]
    q_1, q_2 = cyl.main_stage_flows(x_v, p_1, p_2, p[P_P_S], p[P_P_T], p[P_C_D], p[P_W], p[P_X_VMAX],
                                    p[P_RHO], p[P_DP_LAM], p[P_K_C])
    dp_1, dp_2 = cyl.chamber_pressure_rates(q_1, q_2, y, v, p_1, p_2, p[P_A_1], p[P_A_2], p[P_V_10],
                                            p[P_V_20], p[P_BETA_E], p[P_C_IP], p[P_C_EP], p[P_V_MIN])
    F_fric = cyl.friction_force(v, p[P_B_P], p[P_F_C], p[P_F_S], p[P_V_S], p[P_V_EPS])
    acc = cyl.table_acceleration(p_1, p_2, y, v, p[P_A_1], p[P_A_2], p[P_M_T], p[P_K], F_fric, p[P_F_EXT])
    dx[S_P1] = dp_1
    dx[S_P2] = dp_2
    dx[S_Y] = v
    dx[S_V] = acc
    return acc


@njit
def pilot_flow_saturation_travel(p):
    """``x_fs`` of the parameter vector ``p`` [m]: the flapper displacement at which the pilot's
    flow saturates (:func:`shakecli.model.valve.flow_saturation_travel`, at ``p_s`` and ``ρ`` of ``p``)."""
    return vlv.flow_saturation_travel(p[P_K_Q0], p[P_C_DF], p[P_A_N], p[P_X_F0], p[P_P_S], p[P_RHO])


@njit
def valve_rhs(p, x, i, a_b, dx):
    """Valve part of :func:`plant_rhs`: writes ``dx[S_THETA:S_VV+1]`` for coil current ``i`` [A]
    and valve body acceleration ``a_b`` [m/s²] (projected on the spool axis and the armature
    normal with the direction cosines)."""
    a_par = p[P_C_S] * a_b
    a_perp = p[P_C_A] * a_b
    x_v = x[S_XV]
    model = int(p[P_MODEL])
    F_sf = 0.0 * x[S_VV]
    if model != 1 and (p[P_F_CV] > 0.0 or p[P_F_SV] > 0.0):
        F_sf = vlv.spool_friction(x[S_VV], p[P_F_CV], p[P_F_SV], p[P_V_SV], p[P_V_EPSV])
    if model == 0:
        d0, d1, d2, d3, d4, _p = vlv.two_stage_derivatives(
            x[S_THETA], x[S_OMEGA], x[S_PLP], x_v, x[S_VV], i, a_par, a_perp,
            p[P_J_A], p[P_B_A], p[P_K_A], p[P_K_T], p[P_R], p[P_B], p[P_MA_LA],
            p[P_K_Q0], p[P_K_C0], p[P_A_N], p[P_X_F0], p[P_C_DF], p[P_V_0], p[P_BETA_E], p[P_P_S],
            p[P_M_V], p[P_A_V], p[P_B_V], p[P_K_F], p[P_B_F0], p[P_K_F0], F_sf, p[P_DA_N],
            pilot_flow_saturation_travel(p), p[P_K_N])
        dx[S_THETA] = d0
        dx[S_OMEGA] = d1
        dx[S_PLP] = d2
        dx[S_XV] = d3
        dx[S_VV] = d4
    elif model == 1:
        d3, d4 = vlv.catalog_derivatives(x_v, x[S_VV], i, a_par, p[P_OMEGA_V], p[P_ZETA_V], p[P_K_I], p[P_S_A])
        dx[S_THETA] = 0.0 * d3
        dx[S_OMEGA] = 0.0 * d3
        dx[S_PLP] = 0.0 * d3
        dx[S_XV] = d3
        dx[S_VV] = d4
    else:
        d0, d1, d3, d4 = vlv.paper_reduced_derivatives(
            x[S_THETA], x[S_OMEGA], x_v, x[S_VV], i, a_par, a_perp,
            p[P_J_A], p[P_B_A], p[P_K_A], p[P_K_T], p[P_R], p[P_B], p[P_MA_LA],
            p[P_M_V], p[P_B_V], p[P_K_F], p[P_B_F0], p[P_K_F0], F_sf)
        dx[S_THETA] = d0
        dx[S_OMEGA] = d1
        dx[S_PLP] = 0.0 * d0
        dx[S_XV] = d3
        dx[S_VV] = d4


@njit
def plant_rhs(p, x, i, a_env, dx):
    """Right-hand side ``x' = f(x, i, a_env)`` of the assembled plant; writes ``dx``.

    Parameters
    ----------
    p : parameter vector (layout :data:`PARAM_NAMES`)
    x : state [SI] (layout in the module docstring); i : coil current [A]
    a_env : environmental body acceleration [m/s²]
    dx : output array, same length and dtype as ``x``

    Returns
    -------
    y'' : table acceleration [m/s²] (the accelerometer signal)

    Notes
    -----
    The cylinder and table (:func:`hydraulic_rhs`) set ``y''`` and with it the valve's body
    acceleration ``a_b = κ y'' + a_env``; then the valve (:func:`valve_rhs`).
    """
    acc = hydraulic_rhs(p, x, dx)
    valve_rhs(p, x, i, p[P_KAPPA] * acc + a_env, dx)
    return acc


@njit
def plant_outputs(p, x, i, a_env, dx, out):
    """Outputs (layout :data:`OUTPUT_NAMES`): x_v, x_g = a θ, y, y', y'', p_1, p_2."""
    acc = plant_rhs(p, x, i, a_env, dx)
    out[0] = x[S_XV]
    out[1] = p[P_A] * x[S_THETA]
    out[2] = x[S_Y]
    out[3] = x[S_V]
    out[4] = acc
    out[5] = x[S_P1]
    out[6] = x[S_P2]


# ---------------------------------------------------------------------------------------------
# The one-off evaluations below (parameter vector, static gain, operating points, Jacobians: a
# few hundred kernel calls) run the kernels as plain Python (shakecli._jit.interpreted): faster
# than loading numba and the compiled code, which `shakecli show` therefore never does.
@interpreted()
def plant_params(case, supply_pressure=None, load_pressure=None, spring_tube_stiffness=None) -> np.ndarray:
    """Pack a :class:`shakecli.case.case.Case` into the plant's parameter vector (SI floats).

    The flow forces ``B_f0`` (P 6) and ``K_f0`` (P 7) are evaluated at the case's operating
    valve drop ``p_s − p_L``, as in the paper; overrides serve sweeps and the Figure 6 family.

    The moving mass ``m_t`` is ``load.mass + load.payload_mass`` and the load pressure ``p_L`` the
    model's, weight included (:mod:`shakecli.model.load`: on a vertical table ``F_ext = m g +
    A_1 p_L,extra``); ``load_pressure`` overrides that total (the valve bench: 0, no load).
    """
    v, tm, pl, sp, cat = case.valve, case.valve.torque_motor, case.valve.pilot, case.valve.spool, case.valve.catalog
    p_s = case.operating.supply_pressure if supply_pressure is None else supply_pressure
    p_L = ld.effective_load_pressure(case) if load_pressure is None else load_pressure
    dp = max(p_s - p_L, 0.0)
    W = sp.area_gradient
    vals = dict(
        model=float(vlv.MODEL_CODES[v.model]),
        J_a=tm.armature_inertia, B_a=tm.armature_damping,
        K_a=tm.spring_tube_stiffness if spring_tube_stiffness is None else spring_tube_stiffness,
        K_t=tm.torque_constant, r=tm.nozzle_arm, b=tm.feedback_arm, a=tm.air_gap_arm, ma_la=tm.armature_unbalance,
        K_q0=pl.flow_gain, K_c0=pl.flow_pressure_coefficient, A_N=pl.nozzle_area, x_f0=pl.null_gap,
        C_df=pl.discharge_coefficient, V_0=pl.end_chamber_volume,
        m_v=sp.mass, A_v=sp.end_area, B_v=sp.viscous_damping, K_f=sp.feedback_rod_stiffness,
        B_f0=vlv.transient_flow_damping(sp.damping_length_stable, sp.damping_length_unstable, sp.discharge_coefficient, W,
                                        case.fluid.density, dp),
        K_f0=vlv.steady_flow_stiffness(W, dp),
        W=W, C_d=sp.discharge_coefficient, K_c=sp.null_flow_pressure_coefficient, x_vmax=v.max_spool_stroke,
        dp_lam=v.laminar_pressure_drop,
        omega_v=2 * math.pi * cat.natural_frequency, zeta_v=cat.damping_ratio,
        k_i=v.max_spool_stroke / v.rated_current, S_a=cat.acceleration_sensitivity,
        p_s=p_s, p_t=case.operating.return_pressure, rho=case.fluid.density, beta_e=case.fluid.bulk_modulus,
        A_1=case.cylinder.piston_area, A_2=case.cylinder.area_ratio * case.cylinder.piston_area,
        C_ip=case.cylinder.internal_leakage, C_ep=case.cylinder.external_leakage,
        V_10=case.cylinder.chamber_volume_1, V_20=case.cylinder.chamber_volume_2,
        V_min=0.02 * min(case.cylinder.chamber_volume_1, case.cylinder.chamber_volume_2),
        m_t=ld.moving_mass(case), B_p=case.load.viscous_damping, K=case.load.stiffness,
        F_c=case.load.coulomb_friction, F_s=case.load.stiction_friction, v_s=case.load.stribeck_velocity,
        v_eps=case.load.friction_smoothing_velocity, F_ext=case.cylinder.piston_area * p_L,
        kappa=case.vibration.coupling, c_s=case.vibration.spool_cosine, c_a=case.vibration.armature_cosine,
        F_cv=sp.coulomb_friction, F_sv=sp.static_friction, v_sv=sp.friction_velocity,
        v_epsv=sp.friction_smoothing_velocity, dA_N=pl.nozzle_area_mismatch,
        # hysteresis by valve model: the catalog valve's own keys, else the torque motor's
        **(dict(hyst_w=cat.hysteresis * v.rated_current, hyst_rev=vlv.CATALOG_HYSTERESIS_REVERSIBLE,
                hyst_thr=cat.threshold * v.rated_current) if v.model == "catalog" else
           dict(hyst_w=tm.hysteresis * v.rated_current, hyst_rev=tm.hysteresis_reversible, hyst_thr=0.0)),
        load_sense=float(LOAD_SENSE_CODES[case.operating.load_sense]),
        # retract views of an opposing load: the process load p_L - W/A_1 across the driving
        # area A_2 pushes back; a vertical table's weight W still resists extension
        F_ret=(case.cylinder.area_ratio * case.cylinder.piston_area * (p_L - ld.weight(case) / case.cylinder.piston_area)
               - ld.weight(case)),
        K_N=pl.nozzle_contact_stiffness,
    )
    return np.array([float(vals[n]) for n in PARAM_NAMES], dtype=np.float64)


def active_states(p: np.ndarray) -> list[int]:
    """Indices of the states the valve model actually uses (dead states are dropped from the
    linear model so it stays minimal)."""
    model = int(p[P_MODEL])
    valve = {0: [S_THETA, S_OMEGA] + ([S_PLP] if p[P_V_0] > 0 else []) + [S_XV, S_VV],
             1: [S_XV, S_VV],
             2: [S_THETA, S_OMEGA, S_XV, S_VV]}[model]
    return valve + [S_P1, S_P2, S_Y, S_V]


@dataclass(frozen=True)
class OperatingPoint:
    """A steady motion of the plant: all derivatives zero except ``y' = v_0`` (at ``y = 0``)."""

    direction: int  #: +1 extend, −1 retract
    x: np.ndarray  #: state [SI]
    i: float  #: coil current [A]
    velocity: float  #: table velocity v_0 [m/s]

    @property
    def p_1(self):
        return float(self.x[S_P1])

    @property
    def p_2(self):
        return float(self.x[S_P2])


class Plant:
    """The nonlinear plant of a case, with operating points and linearisation.

    Parameters
    ----------
    params : parameter vector from :func:`plant_params`
    """

    def __init__(self, params: np.ndarray):
        self.p = np.asarray(params, dtype=np.float64)

    @property
    def p_sliding(self) -> np.ndarray:
        """The parameter vector with the spool's dry friction removed (a new copy of ``p``, so
        edits of ``p`` are seen): the linear "sliding" view of :meth:`jacobians`."""
        ps = self.p.copy()
        ps[list(FRICTION_PARAMS)] = 0.0
        return ps

    @property
    def spool_friction(self) -> bool:
        """True if the valve model has spool–sleeve dry friction (two-stage, paper-reduced)."""
        return int(self.p[P_MODEL]) != 1 and bool(np.any(self.p[list(FRICTION_PARAMS)] > 0.0))

    @classmethod
    def from_case(cls, case, **overrides) -> Plant:
        return cls(plant_params(case, **overrides))

    def param(self, name: str) -> float:
        return float(self.p[PARAM_NAMES.index(name)])

    # -- evaluation ---------------------------------------------------------------------------
    def rhs(self, x, i, a_env=0.0, params=None):
        """``f(x, u)`` as a new array (any dtype, e.g. complex for complex-step); ``params``
        defaults to the full model ``self.p`` (with spool friction)."""
        x = np.asarray(x)
        dx = np.zeros_like(x)
        plant_rhs(self.p if params is None else params, x, i, a_env, dx)
        return dx

    def outputs(self, x, i, a_env=0.0, params=None):
        x = np.asarray(x)
        dx = np.zeros_like(x)
        out = np.zeros(N_OUTPUTS, dtype=x.dtype)
        plant_outputs(self.p if params is None else params, x, i, a_env, dx, out)
        return out

    @interpreted()
    def spool_static_gain(self) -> float:
        """Static x_v/i of the valve model [m/A] (two-stage: the docs/model.md limit formula)."""
        m = int(self.p[P_MODEL])
        if m == 1:
            return self.param("k_i")
        if m == 2:
            r, b, K_t, K_a = (self.param(n) for n in ("r", "b", "K_t", "K_a"))
            return (r + b) * K_t / K_a
        return vlv.static_spool_gain(*(self.param(n) for n in ("K_t", "K_f", "r", "b", "A_N", "A_v")))

    def load_force_of(self, direction: int) -> float:
        """The static load force [N] (positive resists extension) that the runs and the
        linearisation of ``direction`` (+1 extend, −1 retract, 0 undirected: the sine runs)
        see, by ``operating.load_sense``: ``"extension"``, ``F_ext = A_1 p_L`` always;
        ``"opposing"``, ``A_1 p_L`` for extend and ``−A_2 p_L`` for retract (the load pressure
        across the driving area, opposing the motion), and ``A_1 p_L`` for an undirected run.
        On a vertical table the weight ``W`` resists extension in every view; only the process
        load ``p_L − W/A_1`` reverses (``−F_ret = W − A_2 (p_L − W/A_1)``)."""
        p = self.p
        if p[P_LOAD_SENSE] > 0.5 and direction < 0:
            return -float(p[P_F_RET])
        return float(p[P_F_EXT])

    def for_direction(self, direction: int) -> Plant:
        """The plant whose static load is :meth:`load_force_of` ``direction`` (itself when that
        is the load it already carries)."""
        F = self.load_force_of(direction)
        if F == self.p[P_F_EXT]:
            return self
        q = self.p.copy()
        q[P_F_EXT] = F
        return Plant(q)

    # -- operating point ---------------------------------------------------------------------
    @interpreted()
    def operating_point(self, direction: int, velocity: float | None = None) -> OperatingPoint:
        """Steady motion of the table in ``direction`` (+1 extend, −1 retract).

        The table moves at ``y' = direction · velocity`` through ``y = 0``. Default speed: the
        smallest of 1, 2, 5, 10, 20, 50 % of the no-load full-stroke velocity ``q(x_v,max)/A_1`` at
        which the spool opening has the sign of ``direction`` (docs/model.md: extend means
        ``x_v > 0``) — slow motion near null, where the flow gain is largest and the
        flow-pressure coefficient smallest, the paper's worst case (§3); with an aiding load and
        null leakage the very slowest motions need a spool opening of the other sign. The
        spool opening, current, armature state and chamber pressures follow from setting every
        derivative but ``y'`` to zero (Newton's method on scaled unknowns, :func:`_newton`,
        started from the leakage-free pressures of :func:`shakecli.model.cylinder.steady_pressures`). The static
        load ``F_ext`` of this parameter vector acts (see :meth:`for_direction`).
        """

        p = self.p
        d = 1 if direction >= 0 else -1
        x_vmax = p[P_X_VMAX]
        n = p[P_A_2] / p[P_A_1]
        p_L = p[P_F_EXT] / p[P_A_1]
        p1g, p2g = cyl.steady_pressures(p[P_P_S], p[P_P_T], p_L, n, d)
        q_full, _ = cyl.main_stage_flows(x_vmax, p[P_P_S] / 2, p[P_P_S] / 2, p[P_P_S], p[P_P_T], p[P_C_D], p[P_W],
                                         x_vmax, p[P_RHO], p[P_DP_LAM], 0.0)
        speeds = [f * abs(q_full) / p[P_A_1] for f in (0.01, 0.02, 0.05, 0.1, 0.2, 0.5)] if velocity is None else [abs(velocity)]
        for v_op in speeds:
            op = self._steady_motion(d, v_op, p1g, p2g)
            if op is not None and np.sign(op.x[S_XV]) == d:
                return op
        raise SimulationError(
            f"no steady {'extending' if d > 0 else 'retracting'} motion found at this operating point; "
            "check the load pressure against the supply and the area ratio")

    @interpreted()
    def standstill(self) -> OperatingPoint:
        """The table at rest at ``y = 0`` holding the static load ``F_ext = A_1 p_L`` (the current
        balances the load — on a vertical table the weight — and the null leakage)."""
        n = self.p[P_A_2] / self.p[P_A_1]
        p1g, p2g = cyl.steady_pressures(self.p[P_P_S], self.p[P_P_T], self.p[P_F_EXT] / self.p[P_A_1], n, 1)
        op = self._steady_motion(1, 0.0, p1g, p2g)
        if op is None:
            raise SimulationError("the table cannot be held at rest at this operating point (no equilibrium found)")
        return OperatingPoint(direction=0, x=op.x, i=op.i, velocity=0.0)

    def _steady_motion(self, d, v_op, p1g, p2g):
        p = self.p
        x_vmax = p[P_X_VMAX]
        gain = self.spool_static_gain()
        x_v_guess = d * 0.01 * x_vmax
        act = [s for s in active_states(p) if s not in (S_Y, S_V)]
        scale = {S_THETA: 1e-3, S_OMEGA: 1.0, S_PLP: 1e6, S_XV: 1e-4, S_VV: 1e-3, S_P1: 1e7, S_P2: 1e7}
        rscale = {S_THETA: 1.0, S_OMEGA: 1e3, S_PLP: 1e9, S_XV: 1e-3, S_VV: 1.0, S_P1: 1e9, S_P2: 1e9, S_V: 1.0}
        x0 = np.zeros(N_STATES)
        x0[S_XV] = x_v_guess
        x0[S_P1], x0[S_P2], x0[S_V] = p1g, p2g, d * v_op
        i_scale = max(abs(x_v_guess / gain), 1e-12)
        z0 = np.array([x0[s] / scale[s] for s in act] + [x_v_guess / gain / i_scale])
        resid_states = [s for s in active_states(p) if s != S_Y]

        def unpack(z):
            x = x0.astype(z.dtype)
            for k, s in enumerate(act):
                x[s] = z[k] * scale[s]
            return x, z[-1] * i_scale

        # the spool is at rest in a steady motion, where its dry friction is zero (F(0) = 0) but
        # its regularised slope is steep: solve on the friction-free vector (same solution)
        ps = self.p_sliding

        def resid(z):
            x, i = unpack(z)
            dx = self.rhs(x, i, params=ps)
            return np.array([dx[s] / rscale[s] for s in resid_states])

        x, i = unpack(_newton(resid, z0))
        res = self.rhs(x, i, params=ps)
        bad = max(abs(res[s]) / rscale[s] for s in resid_states)
        if not np.isfinite(bad) or bad > 1e-6:
            return None
        return OperatingPoint(direction=d, x=x, i=float(i), velocity=float(x[S_V]))

    # -- linearisation -----------------------------------------------------------------------
    @interpreted()
    def jacobians(self, x, i, a_env=0.0, method: str = "complex-step", h: float | None = None,
                  spool_friction: str = "sliding"):
        """Jacobians of the state and output equations at ``(x, i, a_env)``.

        Returns ``(A, B, C, D)`` over *all* 9 states, inputs ``(i, a_env)`` and the outputs
        :data:`OUTPUT_NAMES`. ``method="complex-step"`` (default) differentiates with a
        complex perturbation ``f'(x) = Im f(x + jh)/h``, exact to rounding for this smooth
        model; ``"central"`` uses central finite differences (the independent check).

        ``spool_friction``: ``"sliding"`` (default) linearises the spool in sliding motion,
        where its Coulomb/static friction is a constant force with no small-signal part; only
        the viscous ``B_v`` remains. At the operating points (spool at rest) the literal
        Jacobian of the regularised friction, ``"smoothed"``, carries the slope ``F_s/v_eps`` of
        the smoothing of ``sign(v)`` — the regularisation of stiction, whose small-signal
        meaning is "the spool does not move" (below the threshold), not a damping. The
        frequency analyses therefore use ``"sliding"``; with zero friction both are the same.
        """
        if spool_friction not in ("sliding", "smoothed"):
            raise ValueError(spool_friction)
        pv = self.p_sliding if spool_friction == "sliding" else self.p
        x = np.asarray(x, dtype=np.float64)
        u = np.array([i, a_env], dtype=np.float64)
        xs = np.array([1e-3, 1.0, 1e6, 1e-4, 1e-3, 1e7, 1e7, 1e-3, 1e-2])
        us = np.array([1e-2, 1.0])

        def fg(xx, uu):
            return np.concatenate([self.rhs(xx, uu[0], uu[1], params=pv), self.outputs(xx, uu[0], uu[1], params=pv)])

        ny = N_STATES + N_OUTPUTS
        J = np.zeros((ny, N_STATES + 2))
        for k in range(N_STATES + 2):
            sc = xs[k] if k < N_STATES else us[k - N_STATES]
            if method == "complex-step":
                hh = (h or 1e-30) * sc
                xx = x.astype(np.complex128)
                uu = u.astype(np.complex128)
                if k < N_STATES:
                    xx[k] += 1j * hh
                else:
                    uu[k - N_STATES] += 1j * hh
                J[:, k] = fg(xx, uu).imag / hh
            elif method == "central":
                hh = (h or 1e-6) * sc
                xp, xm, up, um = x.copy(), x.copy(), u.copy(), u.copy()
                if k < N_STATES:
                    xp[k] += hh
                    xm[k] -= hh
                else:
                    up[k - N_STATES] += hh
                    um[k - N_STATES] -= hh
                J[:, k] = (fg(xp, up) - fg(xm, um)) / (2 * hh)
            else:
                raise ValueError(method)
        A = J[:N_STATES, :N_STATES]
        B = J[:N_STATES, N_STATES:]
        C = J[N_STATES:, :N_STATES]
        D = J[N_STATES:, N_STATES:]
        return A, B, C, D

    def linearize(self, direction: int = 1, op: OperatingPoint | None = None, method: str = "complex-step",
                  spool_friction: str = "sliding"):
        """Linear model at the operating point of ``direction`` as a python-control ``StateSpace``.

        Inputs ``("i", "a_b")`` [A, m/s²]; outputs :data:`OUTPUT_NAMES`; states: the active
        states of the valve model (dead states removed). The table-position state ``y`` is kept,
        so current → displacement has its integrator. The spool's dry friction is linearised in
        sliding motion (see :meth:`jacobians`); the torque-motor hysteresis, an operator with
        memory, moves with slope 1 on any motion that moves the play and so does not appear.
        """
        import control

        op = op or self.operating_point(direction)
        A, B, C, D = self.jacobians(op.x, op.i, 0.0, method=method, spool_friction=spool_friction)
        act = active_states(self.p)
        A = A[np.ix_(act, act)]
        B = B[act, :]
        C = C[:, act]
        return control.ss(A, B, C, D, inputs=list(INPUT_NAMES), outputs=list(OUTPUT_NAMES),
                          states=[STATE_NAMES[s] for s in act], name=f"plant_{'extend' if op.direction > 0 else 'retract'}")


def _newton(resid, z0: np.ndarray, max_iter: int = 200) -> np.ndarray:
    """Root of the square system ``resid(z) = 0`` near ``z0`` (scaled unknowns of order one):
    Newton's method with the complex-step Jacobian (``resid`` is complex-safe, as the plant
    is) and a backtracking line search on ``|resid|²``. It stops when a step no longer lowers
    the residual or changes ``z`` only by rounding; the caller judges the residual.

    numpy only: scipy.optimize (its import alone takes a few tenths of a second) is not needed
    for a square system with an exact Jacobian."""
    z = np.asarray(z0, dtype=np.float64).copy()
    r = resid(z)
    f = float(r @ r)
    if not np.isfinite(f):
        return z
    n = len(z)
    J = np.empty((len(r), n))
    for _ in range(max_iter):
        for k in range(n):
            h = 1e-30 * max(1.0, abs(z[k]))
            zc = z.astype(np.complex128)
            zc[k] += 1j * h
            J[:, k] = resid(zc).imag / h
        try:
            dz = np.linalg.solve(J, -r)
        except np.linalg.LinAlgError:
            dz = np.linalg.lstsq(J, -r, rcond=None)[0]
        if not np.all(np.isfinite(dz)):
            break
        t = 1.0
        while t > 1e-8:
            zn = z + t * dz
            rn = resid(zn)
            fn = float(rn @ rn)
            if np.isfinite(fn) and fn < f:
                break
            t *= 0.5
        else:
            break  # no step lowers the residual: converged to rounding, or stuck (caller checks)
        small = np.max(np.abs(zn - z)) <= 4 * np.finfo(float).eps * max(1.0, float(np.max(np.abs(z))))
        z, r, f = zn, rn, fn
        if small or f == 0.0:
            break
    return z


#: States of the hydraulic (oil column + table) mode, by which it is told from the valve's modes.
HYDRAULIC_STATES = ("p_1", "p_2", "y_dot")


def hydraulic_mode(sys) -> tuple[float, float]:
    """Natural frequency [Hz] and damping ratio of the hydraulic mode of a linear plant.

    The hydraulic mode is the complex pole pair (above 1 Hz) that lives in the chamber
    pressures and the table velocity (:data:`HYDRAULIC_STATES`): its participation factors
    ``|v_ik w_ki|`` (right and left eigenvectors) in those states sum to at least one half.
    The valve's own modes (armature, spool, catalog lag) participate there not at all while
    the valve does not feel the table (κ = 0), whatever their frequency, so a valve mode below
    the hydraulic one is not mistaken for it. Of several such pairs the lowest is taken; if
    none reaches one half (strong κ coupling) the pair with the largest share is. A system
    without state labels falls back to the lowest complex pair above 1 Hz.
    """
    A = np.asarray(sys.A)
    poles, V = np.linalg.eig(A)
    labels = list(getattr(sys, "state_labels", None) or [])
    hyd = [k for k, name in enumerate(labels) if name in HYDRAULIC_STATES]
    try:
        W = np.linalg.inv(V)  # rows are the left eigenvectors, W V = I
    except np.linalg.LinAlgError:
        W = None
    cands = []
    for k, pz in enumerate(poles):
        if pz.imag <= 0 or abs(pz) <= 2 * math.pi * 1.0:
            continue
        share = 1.0
        if hyd and W is not None:
            part = np.abs(V[:, k] * W[k, :])
            share = float(part[hyd].sum() / part.sum()) if part.sum() > 0 else 0.0
        cands.append((share, pz))
    if not cands:
        return float("nan"), float("nan")
    hydraulic = [pz for share, pz in cands if share >= 0.5]
    pz = min(hydraulic, key=abs) if hydraulic else max(cands, key=lambda c: c[0])[1]
    wn = abs(pz)
    return wn / (2 * math.pi), -pz.real / wn
