"""Main-stage orifice flows, the asymmetric cylinder, the table, friction (docs/model.md),
and the paper's closed forms (P 23–30).

Kernels accept complex arguments (branches on ``.real`` only) for complex-step linearisation.
Units: SI (m, kg, s, N, Pa).
"""
from __future__ import annotations

import math

import numpy as np

from shakecli._jit import njit, tanh


@njit
def orifice_flow(cdw_x, dp, rho, dp_lam):
    """Flow through a sharp-edged orifice, sign-preserving, laminar near ``Δp = 0`` [m³/s].

    Parameters
    ----------
    cdw_x : ``C_d W x`` — discharge coefficient times opening area [m²]
    dp : pressure drop across the orifice [Pa] (either sign)
    rho : density [kg/m³]
    dp_lam : laminar transition pressure drop [Pa]

    Notes
    -----
    ``q = C_d W x sqrt(2/ρ) Δp / (Δp² + Δp_lam²)^(1/4)``: equals the turbulent law
    ``C_d W x sqrt(2 Δp/ρ) sign(Δp)`` to ``O((Δp_lam/Δp)²)`` for ``|Δp| ≫ Δp_lam`` and is linear
    (laminar) with a finite slope for ``|Δp| ≪ Δp_lam``, so the Jacobian stays finite at
    ``Δp → 0`` and the function is smooth (analytic) everywhere.
    """
    return _orifice(cdw_x * math.sqrt(2.0 / rho), dp, dp_lam)


@njit
def _orifice(k, dp, dp_lam):
    """``k Δp / (Δp² + Δp_lam²)^(1/4)`` with ``k = C_d W x sqrt(2/ρ)`` (see :func:`orifice_flow`)."""
    return k * dp / np.sqrt(np.sqrt(dp * dp + dp_lam * dp_lam))


@njit
def main_stage_flows(x_v, p_1, p_2, p_s, p_t, C_d, W, x_vmax, rho, dp_lam, K_c):
    """Flows of a zero-lap four-way spool with stroke saturation and null leakage.

    Parameters
    ----------
    x_v : spool displacement [m] (clipped to ``±x_vmax`` for the flow)
    p_1, p_2 : chamber pressures [Pa]; p_s, p_t : supply and return [Pa]
    C_d [-], W area gradient [m], rho [kg/m³], dp_lam [Pa]
    K_c : null flow-pressure coefficient [m⁵/(N·s)]

    Returns
    -------
    q_1 : flow into chamber 1 [m³/s]; q_2 : flow out of chamber 2 [m³/s]

    Notes
    -----
    docs/model.md: ``x ≥ 0``: ``q_1 = C_d W x sqrt(2 (p_s − p_1)/ρ)``,
    ``q_2 = C_d W x sqrt(2 (p_2 − p_t)/ρ)``; ``x < 0``: ``q_1 = C_d W x sqrt(2 (p_1 − p_t)/ρ)``,
    ``q_2 = C_d W x sqrt(2 (p_s − p_2)/ρ)``. Null leakage: each chamber is connected to supply
    and return through a laminar conductance ``K_c``, so ``q_1 += K_c[(p_s − p_1) − (p_1 − p_t)]``
    and ``q_2 += K_c[(p_2 − p_t) − (p_s − p_2)]``; for a symmetric cylinder this gives
    ``−∂q_L/∂p_L = K_c`` at null (Merritt's ``K_c0 = π r_c² W / (32 μ)``).
    """
    x = x_v
    if x.real > x_vmax:
        x = x_vmax + 0.0 * x
    elif x.real < -x_vmax:
        x = -x_vmax + 0.0 * x
    k = C_d * W * x * math.sqrt(2.0 / rho)
    if x.real >= 0.0:
        q_1 = _orifice(k, p_s - p_1, dp_lam)
        q_2 = _orifice(k, p_2 - p_t, dp_lam)
    else:
        q_1 = _orifice(k, p_1 - p_t, dp_lam)
        q_2 = _orifice(k, p_s - p_2, dp_lam)
    q_1 = q_1 + K_c * ((p_s - p_1) - (p_1 - p_t))
    q_2 = q_2 + K_c * ((p_2 - p_t) - (p_s - p_2))
    return q_1, q_2


@njit
def friction_force(v, B_p, F_c, F_s, v_s, v_eps):
    """Table/piston friction: viscous + Coulomb + Stribeck, smoothed at zero velocity [N].

    ``F = B_p v + [F_c + (F_s − F_c) exp(−(v/v_s)²)] tanh(v / v_eps)``
    (v [m/s], B_p [N·s/m], F_c, F_s [N], v_s, v_eps [m/s]).
    """
    if F_s == F_c:  # no Stribeck hump: skip the exponential (hot path)
        return B_p * v + F_c * tanh(v / v_eps)
    return B_p * v + (F_c + (F_s - F_c) * np.exp(-(v / v_s) * (v / v_s))) * tanh(v / v_eps)


@njit
def chamber_pressure_rates(q_1, q_2, y, v, p_1, p_2, A_1, A_2, V_10, V_20, beta_e, C_ip, C_ep, V_min):
    """Pressure build-up in the two chambers (docs/model.md) [Pa/s].

    ``(V_1/β_e) p_1' = q_1 − A_1 y' − C_ip (p_1 − p_2) − C_ep p_1``, ``V_1 = V_10 + A_1 y``
    ``(V_2/β_e) p_2' = −q_2 + A_2 y' + C_ip (p_1 − p_2) − C_ep p_2``, ``V_2 = V_20 − A_2 y``
    (volumes floored at ``V_min`` [m³] so a run past the stroke end stays finite; the engine
    reports it).
    """
    V_1 = V_10 + A_1 * y
    V_2 = V_20 - A_2 * y
    if V_1.real < V_min:
        V_1 = V_min + 0.0 * V_1
    if V_2.real < V_min:
        V_2 = V_min + 0.0 * V_2
    q_i = C_ip * (p_1 - p_2)
    dp_1 = beta_e / V_1 * (q_1 - A_1 * v - q_i - C_ep * p_1)
    dp_2 = beta_e / V_2 * (-q_2 + A_2 * v + q_i - C_ep * p_2)
    return dp_1, dp_2


@njit
def table_acceleration(p_1, p_2, y, v, A_1, A_2, m_t, K, F_fric, F_ext):
    """Table force balance (docs/model.md): ``m_t y'' = A_1 p_1 − A_2 p_2 − K y − F_fric − F_ext`` [m/s²]."""
    return (A_1 * p_1 - A_2 * p_2 - K * y - F_fric - F_ext) / m_t


# ---------------------------------------------------------------------------------------------
# the paper's closed forms (plain Python: evaluated once per case)
# ---------------------------------------------------------------------------------------------
def null_flow_pressure_coefficient(r_c, W, mu):
    """``K_c = π r_c² W / (32 μ)`` [m⁵/(N·s)] (Merritt eq. 5-47; paper §3). r_c, W [m], μ [Pa·s]."""
    return math.pi * r_c ** 2 * W / (32.0 * mu)


def ctc_extend(n, C_ip, C_ep):
    """Equivalent leakage extending (P 25): ``C_tc = (1+n²)/(1+n³) C_ip + 1/(1+n³) C_ep``."""
    return (1 + n ** 2) / (1 + n ** 3) * C_ip + 1 / (1 + n ** 3) * C_ep


def ctc_retract(n, C_ip, C_ep):
    """Equivalent leakage retracting (P 28): ``C_tc = n(1+n²)/(1+n³) C_ip + n³/(1+n³) C_ep``."""
    return n * (1 + n ** 2) / (1 + n ** 3) * C_ip + n ** 3 / (1 + n ** 3) * C_ep


def kh_paper(beta_e, A_1, V_e):
    """The paper's hydraulic stiffness ``K_h = 4 β_e A_1² / V_e`` [N/m] (P 27, P 30)."""
    return 4.0 * beta_e * A_1 ** 2 / V_e


def kh_general(beta_e, A_1, A_2, V_1, V_2):
    """Hydraulic stiffness at a general position ``K_h = β_e (A_1²/V_1 + A_2²/V_2)`` [N/m]."""
    return beta_e * (A_1 ** 2 / V_1 + A_2 ** 2 / V_2)


def hydraulic_damping(K_ce, A, beta_e, m_t, V_e, B_p):
    """``ζ_h ≈ (K_ce/A) sqrt(β_e m_t / V_e) + (B_p / 4A) sqrt(V_e / (β_e m_t))`` (Merritt eq. 6-47)."""
    return (K_ce / A) * math.sqrt(beta_e * m_t / V_e) + (B_p / (4 * A)) * math.sqrt(V_e / (beta_e * m_t))


def steady_pressures(p_s, p_t, p_L, n, direction):
    """Chamber pressures in steady motion with load pressure ``p_L = p_1 − n p_2`` (no leakage).

    Extend (``direction = +1``): ``(p_s − p_1) = (p_2 − p_t)/n²``;
    retract (``−1``): ``(p_1 − p_t) = (p_s − p_2)/n²`` (equal flow per unit area through the
    two metering edges). Returns (p_1, p_2) [Pa]; the starting guess of the operating point.
    """
    if direction > 0:
        p_1 = (p_L + n * p_t + n ** 3 * p_s) / (1 + n ** 3)
        p_2 = p_t + n ** 2 * (p_s - p_1)
    else:
        p_2 = (p_s + n ** 2 * p_t - n ** 2 * p_L) / (1 + n ** 3)
        p_1 = p_L + n * p_2
    return p_1, p_2
