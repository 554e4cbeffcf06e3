"""Force-feedback two-stage servo valve: torque motor, nozzle-flapper pilot, spool, feedback rod
(MODEL.md §2), plus the datasheet ``catalog`` valve and the paper's reduced model.

Every function is a scalar kernel (numba-compiled unless ``SHAKECLI_NO_JIT=1``) written so that it
also accepts complex arguments: branches look at ``.real`` only, so the plant can be linearised by
complex-step differentiation (exact to machine precision) as well as by finite differences.

Units: SI throughout (m, kg, s, N, Pa, A, rad).
"""
from __future__ import annotations

import math

from shakecli._jit import njit

MODEL_TWO_STAGE = 0
MODEL_CATALOG = 1
MODEL_PAPER_REDUCED = 2
MODEL_CODES = {"two-stage": MODEL_TWO_STAGE, "catalog": MODEL_CATALOG, "paper-reduced": MODEL_PAPER_REDUCED}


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
    """Steady spool gain x_v/i of the two-stage valve [m/A] (MODEL.md §2.3).

    ``x_v / i = K_t / (K_f [(r + b) + r A_N / A_v])`` — the limit ``V_0 = 0``, ``K_f0 = 0``,
    ``K_q0/K_c0 → ∞``; within a fraction of a percent of ``K_t / ((r + b) K_f)``.
    """
    return K_t / (K_f * ((r + b) + r * A_N / A_v))


@njit
def two_stage_derivatives(theta, omega, p_Lp, x_v, v_v, i, a_par, a_perp,
                          J_a, B_a, K_a, K_t, r, b, ma_la,
                          K_q0, K_c0, A_N, x_f0, C_df, V_0, beta_e, p_s,
                          m_v, A_v, B_v, K_f, B_f0, K_f0):
    """Right-hand side of the two-stage valve, equations (2.1)–(2.3).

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

    Returns
    -------
    (dtheta, domega, dp_Lp, dx_v, dv_v, p_Lp) — ``p_Lp`` is the (algebraic if ``V_0 = 0``)
    pilot pressure used.

    Notes
    -----
    (2.1) ``J_a θ'' + B_a θ' + K_a θ = K_t i − r F_d − (r + b) F_i − m_a l_a a_⊥``
    (2.2) ``K_q0 x_f − K_c0 p_Lp = A_v x_v' + (V_0 / 2β_e) p_Lp'``
    (2.3) ``A_v p_Lp = m_v x_v'' + (B_v + B_f0) x_v' + K_f0 x_v + F_i + m_v a_∥``
    """
    x_f = r * theta
    q_p = K_q0 * x_f
    if V_0 > 0.0:
        dp_Lp = (2.0 * beta_e / V_0) * (q_p - K_c0 * p_Lp - A_v * v_v)
    else:
        p_Lp = (q_p - A_v * v_v) / K_c0
        dp_Lp = 0.0 * p_Lp
    F_d = flapper_force(p_Lp, x_f, A_N, C_df, p_s, x_f0)
    F_i = feedback_force(theta, x_v, K_f, r, b)
    domega = (K_t * i - B_a * omega - K_a * theta - r * F_d - (r + b) * F_i - ma_la * a_perp) / J_a
    dv_v = (A_v * p_Lp - (B_v + B_f0) * v_v - K_f0 * x_v - F_i) / m_v - a_par
    return omega, domega, dp_Lp, v_v, dv_v, p_Lp


@njit
def paper_reduced_derivatives(theta, omega, x_v, v_v, i, a_par, a_perp,
                              J_a, B_a, K_a, K_t, r, b, ma_la, m_v, B_v, K_f, B_f0, K_f0):
    """The paper's reduced valve (P 9, P 11): armature (2.1) without the pilot, spool driven by
    the feedback rod.

    ``m_v x_v'' + (B_v + B_f0) x_v' + (K_f0 + K_f) x_v = (r + b) K_f θ − m_v a_∥``, i.e.
    ``X_v/θ = (r + b) K_f / (m_v s² + (B_v + B_f0) s + (K_f0 + K_f))``. The rod acts as a spring
    between the armature tip ``(r + b) θ`` and the spool, so the armature sees
    ``−(r + b) K_f [(r + b) θ − x_v]``. Without the hydraulic amplification its static gain is
    about ``(r + b) K_t / K_a``, not ``K_t / ((r + b) K_f)``: it is a model of the valve's
    vibration sensitivity (paper Figure 6), not of its flow gain.

    Returns (dtheta, domega, dx_v, dv_v).
    """
    F_rod = K_f * ((r + b) * theta - x_v)
    domega = (K_t * i - B_a * omega - K_a * theta - (r + b) * F_rod - ma_la * a_perp) / J_a
    dv_v = ((r + b) * K_f * theta - (B_v + B_f0) * v_v - (K_f0 + K_f) * x_v) / m_v - a_par
    return omega, domega, v_v, dv_v


@njit
def catalog_derivatives(x_v, v_v, i, a_par, omega_v, zeta_v, k_i, S_a):
    """Datasheet valve: second-order spool lag (MODEL.md §2.3, "catalog").

    ``x_v'' = ω_v² (k_i i + S_a a_∥ − x_v) − 2 ζ_v ω_v x_v'`` with ``k_i = x_v,max / I_n`` [m/A]
    (rated flow at rated current) and ``S_a`` the spool acceleration sensitivity [m/(m/s²)].

    Returns (dx_v, dv_v).
    """
    return v_v, omega_v * omega_v * (k_i * i + S_a * a_par - x_v) - 2.0 * zeta_v * omega_v * v_v
