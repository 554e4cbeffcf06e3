"""Force-feedback two-stage servo valve: torque motor, nozzle-flapper pilot, spool, feedback rod
(docs/model.md), plus the datasheet ``catalog`` valve and the paper's reduced model.

Every function is a scalar kernel (numba-compiled unless ``SHAKECLI_NO_JIT=1``) written so that it
also accepts complex arguments: branches look at ``.real`` only, so the plant can be linearised by
complex-step differentiation (exact to machine precision) as well as by finite differences.

Units: SI throughout (m, kg, s, N, Pa, A, rad).
"""
from __future__ import annotations

import math

import numpy as np

from shakecli._jit import njit, tanh

MODEL_TWO_STAGE = 0
MODEL_CATALOG = 1
MODEL_PAPER_REDUCED = 2
MODEL_CODES = {"two-stage": MODEL_TWO_STAGE, "catalog": MODEL_CATALOG, "paper-reduced": MODEL_PAPER_REDUCED}
#: weight of the threshold play in the catalog valve's hysteresis (:func:`threshold_hysteretic_current`):
#: the torque motor's default reversible share, so a catalog valve with no threshold behaves as a
#: two-stage torque motor with the same hysteresis
CATALOG_HYSTERESIS_REVERSIBLE = 0.5


@njit
def flapper_force(p_Lp, x_f, A_N, C_df, p_s, x_f0):
    """Hydraulic force of the nozzles on the flapper (P 3).

    Parameters
    ----------
    p_Lp : pilot (spool-end) pressure difference [Pa]
    x_f : flapper displacement at the nozzles, ``x_f = r theta`` [m]
    A_N : nozzle area [m²]; C_df : nozzle discharge coefficient [-]
    p_s : supply pressure [Pa]; x_f0 : null nozzle-flapper gap [m]

    Returns
    -------
    F_d [N]

    Notes
    -----
    ``F_d = A_N p_Lp − 8π C_df² p_s x_f0 x_f``; the second term is a negative
    (destabilising) stiffness ``8π C_df² p_s x_f0`` on the flapper (Merritt, §5.4).
    """
    return A_N * p_Lp - 8.0 * math.pi * C_df * C_df * p_s * x_f0 * x_f


@njit
def dead_zone(x, w):
    """Part of ``x`` beyond ``±w``: ``x − clamp(x, −w, w)`` (``w >= 0``; complex-safe, the
    branches look at ``x.real``). The penetration of the flapper past a limit of the pilot."""
    if x.real > w:
        return x - w
    if x.real < -w:
        return x + w
    return 0.0 * x


@njit
def nozzle_flow_limit(C_df, A_N, x_f0, p_s, rho):
    """Largest pilot flow at zero pilot pressure ``Q_f`` [m³/s] (nozzle flow saturation).

    Parameters
    ----------
    C_df : nozzle discharge coefficient [-]; A_N : nozzle area [m²]; x_f0 : null gap [m]
    p_s : supply pressure [Pa]; rho : oil density [kg/m³]

    Notes
    -----
    ``Q_f = C_df π d_n x_f0 sqrt(2 (p_s/2) / ρ) = C_df π d_n x_f0 sqrt(p_s/ρ)``, ``d_n = sqrt(4 A_N/π)``:
    the flow of one nozzle orifice (curtain area ``π d_n x_f0``) at the null nozzle pressure
    ``p_s/2``. In a double-nozzle bridge with matched fixed orifices (``C_d0 A_0 = C_df π d_n x_f0``)
    and equal spool-end pressures, the nozzle pressures stay at ``p_s/2`` whatever the flapper
    position and the control flow is ``Q_f x_f/x_f0``: linear up to the stop, where one nozzle is
    closed and the flow into that end is the fixed orifice's ``Q_f`` (Merritt, §5.4).
    """
    d_n = math.sqrt(4.0 * A_N / math.pi)
    return C_df * math.pi * d_n * x_f0 * math.sqrt(p_s / rho)


@njit
def flow_saturation_travel(K_q0, C_df, A_N, x_f0, p_s, rho):
    """Flapper displacement ``x_fs`` [m] beyond which the pilot's flow term stops growing.

    ``x_fs = min(x_f0, Q_f / K_q0)`` with ``Q_f`` of :func:`nozzle_flow_limit`: the linearised
    pilot flow ``K_q0 x_f`` saturates at ``K_q0 x_fs``, which is ``Q_f`` when the case's ``K_q0``
    would pass more than the nozzle orifice does at the stop, else the flow at the stop
    ``K_q0 x_f0`` (the nozzle on that side closed). ``A_N = 0`` (no nozzle data): ``x_f0``.
    Parameters as in :func:`nozzle_flow_limit`; ``K_q0`` [m²/s].
    """
    if A_N <= 0.0:
        return x_f0
    x_fs = nozzle_flow_limit(C_df, A_N, x_f0, p_s, rho) / K_q0
    return x_fs if x_fs < x_f0 else x_f0


@njit
def feedback_force(theta, x_v, K_f, r, b):
    """Feedback-rod force (P 8): ``F_i = K_f [(r + b) θ + x_v]`` [N].

    theta [rad], x_v spool displacement [m], K_f rod stiffness [N/m], r and b arms [m].
    """
    return K_f * ((r + b) * theta + x_v)


@njit
def transient_flow_damping(L_1, L_2, C_d, W, rho, dp):
    """Transient flow-force damping on the spool (P 6), Merritt's form [N·s/m].

    ``B_f0 = (L_1 − L_2) C_d W sqrt(2 ρ Δp)`` with Δp = p_s − p_L [Pa] (clamped at 0).
    The garbled paper text shows ``sqrt(ρ Δp)``; ``sqrt(2 ρ Δp)`` is Merritt's (eq. 5-57).
    """
    if dp.real < 0.0:
        dp = 0.0 * dp
    return (L_1 - L_2) * C_d * W * math.sqrt(2.0 * rho * dp.real)


@njit
def steady_flow_stiffness(W, dp):
    """Steady flow-force stiffness (P 7): ``K_f0 = 0.43 W Δp`` [N/m], Δp = p_s − p_L [Pa]."""
    if dp.real < 0.0:
        return 0.0 * dp
    return 0.43 * W * dp


@njit
def static_spool_gain(K_t, K_f, r, b, A_N, A_v):
    """Steady spool gain x_v/i of the two-stage valve [m/A] (docs/model.md).

    ``x_v / i = K_t / (K_f [(r + b) + r A_N / A_v])`` — the limit ``V_0 = 0``, ``K_f0 = 0``,
    ``K_q0/K_c0 → ∞``; within a fraction of a percent of ``K_t / ((r + b) K_f)``.
    """
    return K_t / (K_f * ((r + b) + r * A_N / A_v))


@njit
def spool_friction(v, F_c, F_s, v_s, v_eps):
    """Spool–sleeve dry friction (paper §1, nonlinearity 2): static + Coulomb, smoothed [N].

    Parameters
    ----------
    v : spool velocity [m/s]
    F_c : Coulomb (sliding) friction force [N]
    F_s : static (breakaway) friction force [N], ``F_s >= F_c``
    v_s : Stribeck velocity [m/s] over which the force falls from ``F_s`` to ``F_c``
    v_eps : smoothing velocity of ``sign(v)`` [m/s]

    Returns
    -------
    F [N], opposing the motion (it enters the spool equation as ``− F``)

    Notes
    -----
    ``F = [F_c + (F_s − F_c) exp(−(v/v_s)²)] tanh(v / v_eps)`` — the Stribeck form of
    :func:`shakecli.model.cylinder.friction_force` without its viscous term: the spool's viscous
    friction is ``B_v`` (``valve.spool.viscous_damping``). With ``v_eps`` far below the spool
    velocities of a test, the regularised law behaves as stiction: a spool under a net force
    below ``F_s`` creeps at a velocity of order ``v_eps``. Complex-safe (complex-step).
    """
    return (F_c + (F_s - F_c) * np.exp(-(v / v_s) * (v / v_s))) * _tanh_wide(v / v_eps)


@njit
def _tanh_wide(u):
    """``tanh`` that stays finite for complex arguments with a large real part (complex step
    far outside the smoothing band, where ``tanh(z)`` via ``exp(2z)`` overflows):
    ``±(1 − 2 exp(∓2u))`` for ``|Re u| > 20`` (exact to 1e-34), else :func:`shakecli._jit.tanh`."""
    if u.real > 20.0:
        return 1.0 - 2.0 * np.exp(-2.0 * u)
    if u.real < -20.0:
        return -1.0 + 2.0 * np.exp(2.0 * u)
    return tanh(u)


@njit
def spool_friction_slope(v, F_c, F_s, v_s, v_eps):
    """``dF/dv`` of :func:`spool_friction` [N·s/m] (real ``v``; the engine's implicit solve).

    ``F' = S'(v) T(v) + S(v) T'(v)`` with ``S = F_c + (F_s − F_c) exp(−(v/v_s)²)``,
    ``S' = −2 v (F_s − F_c) exp(−(v/v_s)²) / v_s²``, ``T = tanh(v/v_eps)``, ``T' = (1 − T²)/v_eps``.
    """
    e = math.exp(-(v / v_s) * (v / v_s))
    T = tanh(v / v_eps)
    S = F_c + (F_s - F_c) * e
    dS = -2.0 * v * (F_s - F_c) * e / (v_s * v_s)
    return dS * T + S * (1.0 - T * T) / v_eps


def spool_friction_max_falling_slope(F_c, F_s, v_s):
    """Largest ``−dF/dv`` of the Stribeck fall of :func:`spool_friction` [N·s/m]:
    ``(F_s − F_c) sqrt(2/e) / v_s`` (the maximum of ``2 (v/v_s²) exp(−(v/v_s)²)``, at
    ``v = v_s/√2``; ``tanh ≤ 1``). Zero without a Stribeck hump."""
    return max(F_s - F_c, 0.0) * math.sqrt(2.0 / math.e) / v_s


@njit
def play_operator(i, out_prev, r):
    """Play (backlash) operator of half-width ``r`` on the coil current [A].

    ``out = min(max(out_prev, i − r), i + r)``: the output follows the input at a distance
    ``r`` and stays put while the input reverses inside the band ``2 r``.
    """
    lo = i - r
    hi = i + r
    out = out_prev
    if out < lo:
        out = lo
    if out > hi:
        out = hi
    return out


@njit
def hysteretic_current(i, out_prev, width, reversible):
    """Effective coil current of a torque motor with magnetic hysteresis [A].

    Parameters
    ----------
    i : coil current [A]
    out_prev : previous output of the play operator [A] (its state)
    width : loop width ``h I_n`` of the hysteresis in the current [A]
    reversible : share ``ρ`` of the current that acts without hysteresis, ``0 <= ρ < 1``

    Returns
    -------
    (i_eff, out) — effective current and the new play state.

    Notes
    -----
    ``i_eff = ρ i + (1 − ρ) P_w'(i)`` with ``P_w'`` the play operator of full width
    ``w' = width / (1 − ρ)`` (:func:`play_operator`, half-width ``w'/2``). On a loop that
    moves the play, the branches are ``i ∓ width/2``: the loop is ``width`` wide in the
    current at every output, as the flow-curve hysteresis of ISO 10770-1 measures it. The
    reversible share ``ρ`` is the reversible magnetisation of the torque motor: a reversal moves
    the output at once with slope ``ρ`` (a pure play, ``ρ = 0``, would give a threshold equal
    to the hysteresis, which datasheets contradict: hysteresis ≤ 3 %, threshold ≤ 0.5 %).
    ``width = 0`` returns ``i`` unchanged.
    """
    if width <= 0.0:
        return i, i
    out = play_operator(i, out_prev, 0.5 * width / (1.0 - reversible))
    return reversible * i + (1.0 - reversible) * out, out


@njit
def threshold_hysteretic_current(i, out_t, out_w, width, reversible, threshold):
    """Effective coil current with hysteresis *and* a threshold (a dead band on reversal) [A].

    Parameters
    ----------
    i : coil current [A]
    out_t, out_w : previous outputs of the threshold play and of the wide play [A] (the state)
    width : loop width ``h I_n`` of the hysteresis in the current [A]
    reversible : weight ``ρ`` of the threshold play, ``0 <= ρ < 1``
    threshold : threshold ``t I_n`` [A], ``0 <= threshold <= width``

    Returns
    -------
    (i_eff, out_t, out_w) — effective current and the new states of the two plays.

    Notes
    -----
    A two-play Prandtl–Ishlinskii operator ``i_eff = ρ P_t(i) + (1 − ρ) P_W(i)``, ``P_r`` the
    play of full width ``r`` (:func:`play_operator`, half-width ``r/2``) and
    ``W = (width − ρ t) / (1 − ρ)`` (so ``W >= t`` when ``t <= width``):

    - after a reversal neither play moves until the current has come back by ``t``: the output
      does not change at all, a dead band (threshold) of exactly ``t``; then it moves with slope
      ``ρ`` until the reversal reaches ``W``, then with slope 1;
    - on a loop that moves both plays the branches are ``i ∓ (ρ t + (1 − ρ) W)/2 = i ∓ width/2``:
      the loop is ``width`` wide in the current, as ISO 10770-1 measures the hysteresis.

    ``threshold = 0`` is exactly :func:`hysteretic_current` (``P_0`` is the identity), the
    torque motor's reversible magnetisation; the catalog valve uses ``ρ = 1/2``
    (:data:`CATALOG_HYSTERESIS_REVERSIBLE`). ``width = threshold`` gives ``W = t``, a pure play.
    """
    if threshold <= 0.0:
        i_eff, o_w = hysteretic_current(i, out_w, width, reversible)
        return i_eff, i, o_w
    o_t = play_operator(i, out_t, 0.5 * threshold)
    o_w = play_operator(i, out_w, 0.5 * (width - reversible * threshold) / (1.0 - reversible))
    return reversible * o_t + (1.0 - reversible) * o_w, o_t, o_w


@njit
def two_stage_derivatives(theta, omega, p_Lp, x_v, v_v, i, a_par, a_perp,
                          J_a, B_a, K_a, K_t, r, b, ma_la,
                          K_q0, K_c0, A_N, x_f0, C_df, V_0, beta_e, p_s,
                          m_v, A_v, B_v, K_f, B_f0, K_f0, F_sf=0.0, dA_N=0.0, x_fs=math.inf, K_N=0.0):
    """Right-hand side of the two-stage valve, equations (2.1)–(2.3), with the pilot's limits.

    Parameters
    ----------
    theta, omega : armature angle [rad] and rate [rad/s]
    p_Lp : pilot pressure difference [Pa] (state only if ``V_0 > 0``)
    x_v, v_v : spool displacement [m] and velocity [m/s]
    i : coil current [A]
    a_par, a_perp : body acceleration along the spool and normal to the armature [m/s²]
    J_a [kg·m²], B_a [N·m·s/rad], K_a [N·m/rad], K_t [N·m/A], r, b [m], ma_la [kg·m]
    K_q0 [m²/s], K_c0 [m⁵/(N·s)], A_N [m²], x_f0 [m], C_df [-], V_0 [m³], beta_e, p_s [Pa]
    m_v [kg], A_v [m²], B_v [N·s/m], K_f [N/m], B_f0 [N·s/m], K_f0 [N/m]
    F_sf : spool–sleeve dry friction force [N] (:func:`spool_friction` of ``v_v``)
    dA_N : nozzle-area mismatch ``A_N1 − A_N2`` [m²]
    x_fs : flapper displacement at which the pilot flow saturates [m]
        (:func:`flow_saturation_travel`; ``inf``: no flow limit)
    K_N : nozzle contact stiffness [N/m] of the flapper's stop at ``|x_f| = x_f0`` (0: no stop)

    Returns
    -------
    (dtheta, domega, dp_Lp, dx_v, dv_v, p_Lp) — ``p_Lp`` is the (algebraic if ``V_0 = 0``)
    pilot pressure used.

    Notes
    -----
    (2.1) ``J_a θ'' + B_a θ' + K_a θ = K_t i − r (F_d + K_N δ_N) − (r + b) F_i − m_a l_a a_⊥``
    (2.2) ``K_q0 (x_f − δ_s) − K_c0 p_Lp = A_v x_v' + (V_0 / 2β_e) p_Lp'``
    (2.3) ``A_v p_Lp = m_v x_v'' + (B_v + B_f0) x_v' + K_f0 x_v + F_i + F_sf + m_v a_∥``

    with ``x_f = r θ`` and the pilot's limits (docs/model.md, "The pilot's limits"), both
    :func:`dead_zone` penetrations of ``x_f``, zero inside the limits (where the valve is the linear
    model of P 1–10):

    - the stop: ``δ_N = x_f − clamp(x_f, ±x_f0)``, the flapper's travel past the null gap, is
      resisted by the contact stiffness ``K_N``; the nozzle on that side is closed, so the gap
      term of the flapper force stops there, ``F_d = A_N p_Lp − 8π C_df² p_s x_f0 (x_f − δ_N)``;
    - the flow saturation: ``δ_s = x_f − clamp(x_f, ±x_fs)``; the pilot flow's flapper term
      ``K_q0 (x_f − δ_s)`` never exceeds ``K_q0 x_fs <= Q_f`` (:func:`nozzle_flow_limit`), so the
      spool velocity is rate-limited: ``A_v x_v' <= K_q0 x_fs − K_c0 p_Lp`` (``V_0 = 0``).

    With nozzles of unequal areas ``A_N ± dA_N/2`` and the mean nozzle pressure ``p_s/2`` on
    each, the flapper force gains ``dA_N p_s / 2`` (P 3 extended): a torque proportional to the
    supply pressure that the current must balance at null — the mechanism of the null shift
    with supply pressure (ISO 10770-1 "null shift"). ``F_sf = dA_N = K_N = 0`` and ``x_fs = ∞`` give
    the model of P 1–10.
    """
    x_f = r * theta
    d_s = dead_zone(x_f, x_fs)
    d_N = dead_zone(x_f, x_f0) if K_N > 0.0 else 0.0 * x_f
    q_p = K_q0 * (x_f - d_s)
    if V_0 > 0.0:
        dp_Lp = (2.0 * beta_e / V_0) * (q_p - K_c0 * p_Lp - A_v * v_v)
    else:
        p_Lp = (q_p - A_v * v_v) / K_c0
        dp_Lp = 0.0 * p_Lp
    F_d = flapper_force(p_Lp, x_f - d_N, A_N, C_df, p_s, x_f0) + 0.5 * dA_N * p_s + K_N * d_N
    F_i = feedback_force(theta, x_v, K_f, r, b)
    domega = (K_t * i - B_a * omega - K_a * theta - r * F_d - (r + b) * F_i - ma_la * a_perp) / J_a
    dv_v = (A_v * p_Lp - (B_v + B_f0) * v_v - K_f0 * x_v - F_i - F_sf) / m_v - a_par
    return omega, domega, dp_Lp, v_v, dv_v, p_Lp


def two_stage_static_gain(K_t, K_a, r, b, K_q0, K_c0, A_N, x_f0, C_df, p_s, A_v, K_f, K_f0):
    """Steady spool gain ``x_v / i`` of the full two-stage model (2.1)–(2.3) [m/A].

    Parameters as in :func:`two_stage_derivatives` (SI).

    Notes
    -----
    Setting every derivative to zero (``θ' = x_v' = 0``, so the pilot flow is zero and
    ``p_Lp = k_p θ`` with ``k_p = K_q0 r / K_c0``):

    - spool (2.3): ``A_v k_p θ = K_f0 x_v + K_f [(r + b) θ + x_v]``, so
      ``x_v = c θ`` with ``c = (A_v k_p − (r + b) K_f) / (K_f0 + K_f)``;
    - armature (2.1): ``K_t i = D θ + (r + b) K_f x_v`` with
      ``D = K_a + r A_N k_p − 8π C_df² p_s x_f0 r² + (r + b)² K_f``;

    hence ``x_v / i = K_t c / (D + (r + b) K_f c)``. With ``K_f0 = 0`` and ``K_q0/K_c0 → ∞``
    it tends to :func:`static_spool_gain`. The steady flow force ``K_f0`` (at the valve drop of
    the parameter vector) lowers it: at 21 MPa with the paper's spool by about a fifth.
    """
    k_p = K_q0 * r / K_c0
    c = (A_v * k_p - (r + b) * K_f) / (K_f0 + K_f)
    D = K_a + r * A_N * k_p - 8.0 * math.pi * C_df * C_df * p_s * x_f0 * r * r + (r + b) ** 2 * K_f
    return K_t * c / (D + (r + b) * K_f * c)


@njit
def paper_reduced_derivatives(theta, omega, x_v, v_v, i, a_par, a_perp,
                              J_a, B_a, K_a, K_t, r, b, ma_la, m_v, B_v, K_f, B_f0, K_f0, F_sf=0.0):
    """The paper's reduced valve (P 9, P 11): armature (2.1) without the pilot, spool driven by
    the feedback rod.

    ``m_v x_v'' + (B_v + B_f0) x_v' + (K_f0 + K_f) x_v = (r + b) K_f θ − m_v a_∥``, i.e.
    ``X_v/θ = (r + b) K_f / (m_v s² + (B_v + B_f0) s + (K_f0 + K_f))``. The rod acts as a spring
    between the armature tip ``(r + b) θ`` and the spool, so the armature sees
    ``−(r + b) K_f [(r + b) θ − x_v]``. Without the hydraulic amplification its static gain is
    about ``(r + b) K_t / K_a``, not ``K_t / ((r + b) K_f)``: it is a model of the valve's
    vibration sensitivity (paper Figure 6), not of its flow gain. ``F_sf`` is the spool–sleeve
    dry friction [N] (:func:`spool_friction`), subtracted like the viscous term.

    Returns (dtheta, domega, dx_v, dv_v).
    """
    F_rod = K_f * ((r + b) * theta - x_v)
    domega = (K_t * i - B_a * omega - K_a * theta - (r + b) * F_rod - ma_la * a_perp) / J_a
    dv_v = ((r + b) * K_f * theta - (B_v + B_f0) * v_v - (K_f0 + K_f) * x_v - F_sf) / m_v - a_par
    return omega, domega, v_v, dv_v


@njit
def catalog_derivatives(x_v, v_v, i, a_par, omega_v, zeta_v, k_i, S_a):
    """Datasheet valve: second-order spool lag (docs/model.md, "catalog").

    ``x_v'' = ω_v² (k_i i + S_a a_∥ − x_v) − 2 ζ_v ω_v x_v'`` with ``k_i = x_v,max / I_n`` [m/A]
    (rated flow at rated current) and ``S_a`` the spool acceleration sensitivity [m/(m/s²)].

    Returns (dx_v, dv_v).
    """
    return v_v, omega_v * omega_v * (k_i * i + S_a * a_par - x_v) - 2.0 * zeta_v * omega_v * v_v
