"""The shaking-table envelope (docs/metrics.md, the paper's Table 2): which sine commands the table
can perform, from its ``[table]`` limits and the valve's flow at the operating valve drop.

A sine ``y = X sin(ωt)`` (``ω = 2πf``) needs

- ``f ≤ f_max`` (``table.frequency_max``) and ``X ≤ X_max`` (``table.amplitude_max``, and the
  half stroke ``L/2`` of the cylinder);
- peak velocity ``V = ω X ≤ V_max``: the steady table velocity with the spool held at its largest
  opening ``x_o = min(x_v,max, |x_v/i| i_max)`` (``i_max`` the amplifier current limit,
  ``x_v/i`` the static spool gain at the operating point) against the static load and the
  friction — the model's own flow at the operating valve drop (:func:`steady_velocity`), the
  smaller of extending and retracting, because a sine goes both ways;
- peak force ``F = F_dyn + W ≤ F_max`` (``table.force_max``, the driving-force rating) with the
  dynamic part ``F_dyn = sqrt((m ω² X)² + (B_p ω X + F_c)²)`` (``m = m_t + m_payload``, the moving
  mass of :func:`shakecli.model.load.moving_mass`; exact for the inertial and viscous parts, which
  are in quadrature, and an upper bound with the Coulomb friction counted in phase with the
  velocity) and ``W = m g`` the weight on a vertical table (0 on a horizontal one,
  :func:`shakecli.model.load.weight`): the cylinder lifts the table while it shakes it. Also
  ``F_dyn ≤`` the hydraulic force left over the static load, ``min(A_1 (p_s − p_t) − F_ext,
  A_2 (p_s − p_t) + F_ext)`` (stall, at the turning points where the valve drop is not needed;
  ``F_ext`` holds the weight, so it is counted there once).

The static load ``F_ext = W + A_1 p_L,extra`` sets the valve drop and the hydraulic margin. Its
process part ``A_1 p_L,extra`` (``operating.load_pressure``) is not a dynamic force and does not
count against ``F_max`` (the paper's table holds 40 kN statically at 14 MPa and is rated 40 kN);
the weight of a vertical table does. A step (no frequency) checks its displacement, and on a
vertical table ``F = W``.

The envelope as a curve: the largest amplitude at each frequency, ``X(f) = min(X_max,
V_max/ω, X_F(f))`` with ``X_F`` the root of the force bound, zero above ``f_max``
(:func:`envelope_curve`). :func:`check_command` checks one command against given limits, :func:`check_sine` one
command of a case (the sweep calls it per point), :func:`check_case` every step and sine test
of a case.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from shakecli.model import cylinder as cyl
from shakecli.model import load as ld
from shakecli.model import plant as pl
from shakecli.model.plant import Plant
from shakecli.results import EnvelopeCurve, EnvelopePoint, EnvelopeViolation, WarningRecord


@dataclass(frozen=True)
class TableLimits:
    """The limits of :mod:`shakecli.analysis.envelope` for one case (SI)."""

    frequency_max: float  #: [Hz]
    amplitude_max: float  #: min(table.amplitude_max, stroke/2) [m]
    amplitude_source: str  #: "table.amplitude_max" or "cylinder.stroke"
    force_max: float  #: table.force_max [N]
    hydraulic_force: float  #: hydraulic force margin over the static load [N]
    velocity_extend: float  #: [m/s]
    velocity_retract: float  #: [m/s] (magnitude)
    spool_opening: float  #: x_o [m]
    moving_mass: float  #: m = m_t + m_payload [kg]
    viscous_damping: float  #: B_p [N s/m]
    coulomb_friction: float  #: F_c [N]
    flow_extend: float  #: valve flow into chamber 1 at V_max extending [m³/s]
    weight: float = 0.0  #: W = m g on a vertical table, 0 horizontal [N]

    @property
    def velocity_max(self) -> float:
        return min(self.velocity_extend, self.velocity_retract)

    @property
    def force_limit(self) -> float:
        """Largest peak force ``F = F_dyn + W`` of a sine [N]: ``F ≤ F_max`` and ``F_dyn ≤`` the
        hydraulic margin."""
        return min(self.force_max, self.hydraulic_force + self.weight)

    def as_dict(self) -> dict:
        return {"frequency_max": self.frequency_max, "amplitude_max": self.amplitude_max,
                "force_max": self.force_max, "hydraulic_force": self.hydraulic_force,
                "velocity_max": self.velocity_max, "velocity_extend": self.velocity_extend,
                "velocity_retract": self.velocity_retract, "spool_opening": self.spool_opening,
                "flow_extend": self.flow_extend, "moving_mass": self.moving_mass, "weight": self.weight}


def _spool_gain(plant: Plant) -> float:
    """Static ``x_v / i`` of the valve block (spool sliding) [m/A]."""
    x = np.zeros(pl.N_STATES)
    x[pl.S_P1] = x[pl.S_P2] = 0.5 * plant.param("p_s")
    A, B, _, _ = plant.jacobians(x, 0.0, 0.0)
    v = [s for s in pl.active_states(plant.p) if s < pl.S_P1]
    z = np.linalg.solve(A[np.ix_(v, v)], -B[v, 0])
    return float(z[v.index(pl.S_XV)])


def steady_velocity(plant: Plant, x_o: float) -> tuple[float, float]:
    """Steady table velocity [m/s] with the spool held at ``x_o`` [m] (sign = direction), and the
    flow into chamber 1 [m³/s].

    Solves docs/model.md with ``p_1' = p_2' = y'' = 0`` at ``y = 0``:
    ``q_1 = A_1 v + C_ip (p_1 − p_2) + C_ep p_1``, ``q_2 = A_2 v + C_ip (p_1 − p_2) − C_ep p_2``,
    ``A_1 p_1 − A_2 p_2 = F_ext + B_p v + F_c sign(v)`` (Levenberg–Marquardt on scaled unknowns
    from the leakage-free pressures of :func:`shakecli.model.cylinder.steady_pressures`).
    """
    g = plant.param
    d = 1 if x_o >= 0 else -1
    n = g("A_2") / g("A_1")
    p_L = g("F_ext") / g("A_1")
    p1g, p2g = cyl.steady_pressures(g("p_s"), g("p_t"), p_L, n, d)
    q_g, _ = cyl.main_stage_flows(x_o, p1g, p2g, g("p_s"), g("p_t"), g("C_d"), g("W"), g("x_vmax"), g("rho"),
                                  g("dp_lam"), g("K_c"))
    z0 = np.array([p1g / 1e7, p2g / 1e7, q_g / g("A_1")])

    def resid(z):
        p_1, p_2, v = z[0] * 1e7, z[1] * 1e7, z[2]
        q_1, q_2 = cyl.main_stage_flows(x_o, p_1, p_2, g("p_s"), g("p_t"), g("C_d"), g("W"), g("x_vmax"), g("rho"),
                                        g("dp_lam"), g("K_c"))
        qi = g("C_ip") * (p_1 - p_2)
        fr = cyl.friction_force(v, g("B_p"), g("F_c"), g("F_s"), g("v_s"), g("v_eps"))
        return np.array([(q_1 - g("A_1") * v - qi - g("C_ep") * p_1) / (g("A_1") * 0.1),
                         (q_2 - g("A_2") * v - qi + g("C_ep") * p_2) / (g("A_1") * 0.1),
                         (g("A_1") * p_1 - g("A_2") * p_2 - g("F_ext") - fr) / (g("A_1") * 1e6)])

    sol = least_squares(resid, z0, xtol=1e-14, ftol=1e-14, gtol=1e-14, method="lm", max_nfev=2000)
    p_1, p_2, v = sol.x[0] * 1e7, sol.x[1] * 1e7, sol.x[2]
    q_1, _ = cyl.main_stage_flows(x_o, p_1, p_2, g("p_s"), g("p_t"), g("C_d"), g("W"), g("x_vmax"), g("rho"),
                                  g("dp_lam"), g("K_c"))
    return float(v), float(q_1)


def table_limits(case, plant: Plant | None = None) -> TableLimits:
    """The envelope limits of a case (see the module docstring)."""
    plant = plant or Plant.from_case(case)
    g = plant.param
    t = case.table
    x_o = min(g("x_vmax"), abs(_spool_gain(plant)) * case.controller.current_limit)
    v_e, q_e = steady_velocity(plant, x_o)
    v_r, _ = steady_velocity(plant, -x_o)
    dp = case.operating.supply_pressure - case.operating.return_pressure
    F_ext = g("F_ext")
    f_hyd = min(g("A_1") * dp - F_ext, g("A_2") * dp + F_ext)
    half = 0.5 * case.cylinder.stroke
    amp, src = (t.amplitude_max, "table.amplitude_max") if t.amplitude_max <= half else (half, "cylinder.stroke")
    return TableLimits(frequency_max=t.frequency_max, amplitude_max=amp, amplitude_source=src, force_max=t.force_max,
                       hydraulic_force=f_hyd, velocity_extend=max(v_e, 0.0), velocity_retract=max(-v_r, 0.0),
                       spool_opening=x_o, moving_mass=ld.moving_mass(case), viscous_damping=case.load.viscous_damping,
                       coulomb_friction=case.load.coulomb_friction, flow_extend=q_e, weight=ld.weight(case))


def dynamic_force(lim: TableLimits, frequency: float, amplitude: float) -> float:
    """Dynamic force bound ``F_dyn = sqrt((m ω² X)² + (B_p ω X + F_c)²)`` [N] of ``X sin(2πft)``."""
    w = 2 * math.pi * frequency
    return math.hypot(lim.moving_mass * w * w * amplitude,
                      lim.viscous_damping * w * amplitude + (lim.coulomb_friction if amplitude > 0 else 0.0))


def sine_demand(lim: TableLimits, frequency: float, amplitude: float) -> tuple[float, float, float]:
    """Peak velocity [m/s], acceleration [m/s²] and peak force bound ``F = F_dyn + W`` [N] of
    ``X sin(2πft)`` (``W`` the weight of a vertical table, 0 horizontal)."""
    w = 2 * math.pi * frequency
    V = w * amplitude
    A = w * w * amplitude
    return V, A, dynamic_force(lim, frequency, amplitude) + lim.weight


def check_command(lim: TableLimits, name: str, frequency: float, amplitude: float):
    """Check one command against the envelope: a sine of ``frequency`` [Hz] and peak
    ``amplitude`` [m], or a step (``frequency = 0``: displacement only, and on a vertical table
    the weight against ``table.force_max``).

    Returns ``(EnvelopePoint, [EnvelopeViolation, ...])``; the point's ``utilisation`` is the
    largest demand/limit ratio over the checks (≤ 1 inside the envelope).
    """
    amplitude = abs(amplitude)
    V, A, F = sine_demand(lim, frequency, amplitude) if frequency > 0 else (0.0, 0.0, lim.weight)
    checks = [("displacement [m]", amplitude, lim.amplitude_max)]
    if frequency > 0:
        checks += [("frequency [Hz]", frequency, lim.frequency_max),
                   ("velocity [m/s]", V, lim.velocity_max),
                   ("force [N]", F, lim.force_max),
                   ("hydraulic force [N]", dynamic_force(lim, frequency, amplitude), lim.hydraulic_force)]
    elif lim.weight > 0:  # a step on a vertical table: the cylinder holds the weight
        checks += [("force [N]", F, lim.force_max)]
    viol = [EnvelopeViolation(name, q, float(v), float(lim_v)) for q, v, lim_v in checks if v > lim_v * (1 + 1e-12)]
    util = max(v / lim_v if lim_v > 0 else math.inf for _, v, lim_v in checks)
    return EnvelopePoint(name, float(frequency), amplitude, V, A, F, not viol, float(util)), viol


def check_sine(case, frequency: float, amplitude: float, name: str = "point", limits: TableLimits | None = None):
    """One command of a case against its envelope — the per-point check of a sweep. Pass
    ``limits`` (:func:`table_limits`) to reuse them across points of the same case; the limits
    depend on the operating point, the valve, the load and ``[table]``, so a sweep that varies
    any of those must rebuild them. Returns ``(EnvelopePoint, [EnvelopeViolation, ...])``."""
    return check_command(limits or table_limits(case), name, frequency, amplitude)


def check_case(case, plant: Plant | None = None):
    """Every step and sine command of the case against its envelope.

    Returns ``(limits, points, violations, warnings)``; each violation also gives a warning
    naming the test, the quantity, the demand and the limit.
    """
    lim = table_limits(case, plant)
    points, viol, warnings = [], [], []
    cmds = [(f"step.{d}", 0.0, case.tests.step.amplitude) for d in ("extend", "retract")]
    cmds += [(f"sine.{s.name}", s.frequency, s.amplitude) for s in case.sine_tests]
    for name, f, X in cmds:
        pt, v = check_command(lim, name, f, X)
        points.append(pt)
        viol += v
        ran = "ran anyway, table.envelope = enforce fails it" if case.table.envelope == "enforce" else "ran anyway"
        for e in v:
            warnings.append(WarningRecord("envelope", "envelope", f"{name} is outside the table envelope: "
                                          f"{e.quantity} {e.value:.4g} > limit {e.limit:.4g} ({ran})"))
    return lim, points, viol, warnings


def envelope_curve(lim: TableLimits, f_min: float = 0.1, f_max: float | None = None, points: int = 400) -> EnvelopeCurve:
    """Largest displacement amplitude [m] against frequency [Hz] allowed by each limit, and the
    envelope (their minimum; zero above ``frequency_max``). Log-spaced from ``f_min`` to
    ``f_max`` (default 1.5 ``frequency_max``)."""
    f_max = f_max or 1.5 * lim.frequency_max
    f = np.logspace(math.log10(f_min), math.log10(f_max), points)
    w = 2 * np.pi * f
    x_disp = np.full_like(f, lim.amplitude_max)
    x_vel = lim.velocity_max / w
    # force bound: (m w² X)² + (B w X + F_c)² = F_lim² -> quadratic in X, F_lim the dynamic part
    # of the peak-force limit (the weight of a vertical table takes the rest)
    F_lim = max(lim.force_limit - lim.weight, 0.0)
    a = (lim.moving_mass * w * w) ** 2 + (lim.viscous_damping * w) ** 2
    b = 2 * lim.viscous_damping * w * lim.coulomb_friction
    c = lim.coulomb_friction ** 2 - F_lim ** 2
    disc = np.maximum(b * b - 4 * a * c, 0.0)
    x_force = np.where(c < 0, (-b + np.sqrt(disc)) / (2 * a), 0.0)
    env = np.minimum(np.minimum(x_disp, x_vel), x_force)
    env = np.where(f <= lim.frequency_max, env, 0.0)
    return EnvelopeCurve(f_hz=f, displacement=x_disp, velocity=x_vel, force=x_force, envelope=env, limits=lim.as_dict())
