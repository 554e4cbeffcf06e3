"""The table envelope (the paper's Table 2; the [table] keys of docs/case-file.md).

References (tests/data/README.md, "Valve bench and envelope"): the paper's Table 2 limits; the
sine kinematics ``V = ωX``, ``A = ω²X``, ``F = m A`` (hand values below); the steady velocity of
a symmetric cylinder with the turbulent orifice law, solved in closed form for the check of
:func:`shakecli.analysis.envelope.steady_velocity`.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from shakecli.analysis import envelope as E
from shakecli.analysis.criteria import evaluate_criteria
from shakecli.model.plant import Plant
from shakecli.run import run_case

from conftest import shipped_case_with


def case_with(name="paper-14mpa.toml", **over):
    if "tests.sine" in over:  # a [reference] row of a sine test the case no longer runs is refused
        from shakecli.case.schema import REFERENCE

        names = {t["name"] for t in over["tests.sine"]}
        source = shipped_case_with(name).source
        for sec in ("reference", "reference_notes"):
            if sec in source:
                over[sec] = {k: v for k, v in source[sec].items()
                             if not (REFERENCE[k][0].startswith("sine.") and REFERENCE[k][0].split(".")[1] not in names)}
    return shipped_case_with(name, **over)


@pytest.fixture(scope="module")
def paper_limits():
    return E.table_limits(case_with())


def test_paper_table_flags_100hz_5mm_and_passes_1hz_2mm(paper_limits):
    lim = paper_limits
    pt, viol = E.check_command(lim, "fast", 100.0, 5e-3)
    q = {v.quantity: v for v in viol}
    # 100 Hz, 5 mm: V = 2 pi 100 0.005 = 3.14 m/s; m a = 400 kg (2 pi 100)^2 0.005 = 790 kN >> 40 kN
    assert not pt.inside
    assert q["velocity [m/s]"].value == pytest.approx(math.pi, rel=1e-12)
    assert q["force [N]"].value > 19 * 40e3 and q["force [N]"].limit == 40e3
    assert "hydraulic force [N]" in q
    assert "displacement [m]" not in q and "frequency [Hz]" not in q  # 5 mm and 100 Hz are the table's limits
    # it needs far more flow than the valve has: A_1 V against the valve's flow at V_max
    assert 2.86e-3 * math.pi > 10 * lim.flow_extend
    pt, viol = E.check_command(lim, "slow", 1.0, 2e-3)
    assert pt.inside and viol == []
    assert E.check_sine(case_with(), 1.0, 2e-3, "slow") == (pt, viol)  # the sweep's per-point call
    assert pt.velocity == pytest.approx(2 * math.pi * 2e-3) and pt.acceleration == pytest.approx((2 * math.pi) ** 2 * 2e-3)
    assert pt.utilisation < 0.5
    print(f"\npaper table: V_max {lim.velocity_max:.4f} m/s (extend {lim.velocity_extend:.4f}, retract "
          f"{lim.velocity_retract:.4f}), valve flow {lim.flow_extend * 6e4:.2f} L/min at the spool opening "
          f"{lim.spool_opening * 1e3:.4f} mm, hydraulic force margin {lim.hydraulic_force / 1e3:.2f} kN")


def test_limits_beyond_frequency_amplitude_and_stroke(paper_limits):
    _, v = E.check_command(paper_limits, "hf", 120.0, 1e-5)
    assert [e.quantity for e in v] == ["frequency [Hz]"]
    _, v = E.check_command(paper_limits, "step", 0.0, 6e-3)  # a step: displacement only
    assert [e.quantity for e in v] == ["displacement [m]"] and v[0].limit == 5e-3
    lim = E.table_limits(case_with(**{"table.amplitude_max": "40 mm"}))  # more than the 30 mm half stroke
    assert lim.amplitude_max == pytest.approx(0.03) and lim.amplitude_source == "cylinder.stroke"


def test_envelope_curve_is_the_boundary_of_check_command(paper_limits):
    lim = paper_limits
    c = E.envelope_curve(lim, f_min=0.1, f_max=150.0, points=60)
    assert np.all(c.envelope[c.f_hz > lim.frequency_max] == 0.0)
    np.testing.assert_allclose(c.velocity, lim.velocity_max / (2 * np.pi * c.f_hz), rtol=1e-12)
    for f, x_f in zip(c.f_hz, c.force):  # the force limit is met exactly on its curve
        _, _, F = E.sine_demand(lim, f, x_f)
        assert F == pytest.approx(lim.force_limit, rel=1e-9)
    for f, x in zip(c.f_hz, c.envelope):
        if f > lim.frequency_max or x <= 0:
            continue
        assert E.check_command(lim, "in", f, 0.999 * x)[0].inside
        assert not E.check_command(lim, "out", f, 1.001 * x)[0].inside
    # which limit governs where: displacement at low frequency, flow (velocity) in the middle, force at the top
    k = np.argmin(np.stack([c.displacement, c.velocity, c.force]), axis=0)[c.f_hz <= lim.frequency_max]
    assert k[0] == 0 and k[-1] == 2 and 1 in k


def test_valve_velocity_limit_against_the_orifice_law():
    """Symmetric cylinder, no static load (cases/catalog-symmetric.toml): with the spool at
    ``x_o``, each metering edge passes ``Q = C_d W x_o sqrt((p_s − p_t − p_f)/ρ)`` where the load
    pressure ``p_f = (F_c + B_p V)/A`` only overcomes friction; ``A V = Q`` solved by fixed point.
    The model adds the null leakage and the internal leakage (tiny) and the laminar smoothing."""
    case = case_with("catalog-symmetric.toml")
    lim = E.table_limits(case)
    g = Plant.from_case(case).param
    A = g("A_1")
    V = 1.0
    for _ in range(100):
        p_f = (g("F_c") + g("B_p") * V) / A
        V = g("C_d") * g("W") * lim.spool_opening * math.sqrt((g("p_s") - g("p_t") - p_f) / g("rho")) / A
    print(f"\ncatalog: V_max {lim.velocity_extend:.5f} m/s, closed form {V:.5f} m/s")
    assert lim.velocity_extend == pytest.approx(V, rel=2e-3)
    assert lim.velocity_retract == pytest.approx(lim.velocity_extend, rel=1e-9)  # symmetric


@pytest.fixture(scope="module")
def vertical_limits():
    """cases/vertical-catalog.toml (220 kg table + 200 kg payload, lifted) and its horizontal twin."""
    return {o: E.table_limits(case_with("vertical-catalog.toml", **{"table.orientation": o}))
            for o in ("vertical", "horizontal")}


def test_vertical_force_demand_is_the_horizontal_one_plus_the_weight(vertical_limits):
    """docs/model.md, "Vertical tables", and docs/case-file.md, table.orientation: the weight
    W = (m_t + m_payload) g = 420 kg x 9.80665 m/s² = 4118.793 N
    counts against table.force_max on a vertical table; for the same command the peak force is
    the horizontal one plus W exactly (the dynamic part m ω² X, B_p ω X + F_c with m = 420 kg,
    payload included, is the same). A step demands W."""
    v, h = vertical_limits["vertical"], vertical_limits["horizontal"]
    W = (220.0 + 200.0) * 9.80665
    assert v.moving_mass == h.moving_mass == 420.0  # load.mass + load.payload_mass, both orientations
    assert v.weight == W and h.weight == 0.0
    for f, X in ((2.0, 5e-3), (0.5, 1e-3), (40.0, 0.2e-3)):
        pv, _ = E.check_command(v, "s", f, X)
        ph, _ = E.check_command(h, "s", f, X)
        assert pv.force == ph.force + W  # exactly
        w = 2 * math.pi * f
        assert ph.force == pytest.approx(math.hypot(420.0 * w * w * X, 1000.0 * w * X + 100.0), rel=1e-12)
    # the case's own 2 Hz, 5 mm sine: 368.4 N dynamic + 4118.8 N weight
    pv, _ = E.check_command(v, "sine_2hz", 2.0, 5e-3)
    print(f"\nvertical-catalog sine_2hz: F = {pv.force:.1f} N (weight {W:.1f} N), F_max {v.force_max:.0f} N")
    assert E.check_command(v, "step", 0.0, 1e-3)[0].force == W
    assert E.check_command(h, "step", 0.0, 1e-3)[0].force == 0.0
    # a force rating between the two demands: the horizontal table passes, the vertical one fails on force
    F_dyn = E.check_command(h, "s", 2.0, 5e-3)[0].force
    lim_v = E.table_limits(case_with("vertical-catalog.toml", **{"table.force_max": W + F_dyn / 2}))
    lim_h = E.table_limits(case_with("vertical-catalog.toml", **{"table.force_max": W + F_dyn / 2,
                                                                  "table.orientation": "horizontal"}))
    assert E.check_command(lim_h, "s", 2.0, 5e-3)[0].inside
    pt, viol = E.check_command(lim_v, "s", 2.0, 5e-3)
    assert not pt.inside and [e.quantity for e in viol] == ["force [N]"]
    _, viol = E.check_command(lim_v, "step", 0.0, 1e-3)  # W < W + F_dyn/2: the weight alone is held
    assert viol == []
    lim_w = E.table_limits(case_with("vertical-catalog.toml", **{"table.force_max": 0.9 * W}))
    _, viol = E.check_command(lim_w, "step", 0.0, 1e-3)  # a rating below the weight fails even a step
    assert [(e.quantity, e.value) for e in viol] == [("force [N]", W)]


def test_vertical_hydraulic_margin_holds_the_weight_once(vertical_limits):
    """The static load F_ext = W (no process load) leaves min(A_1 (p_s − p_t) − W, A_2 (p_s − p_t)
    + W) for the dynamic force; the weight is not counted a second time there."""
    v, h = vertical_limits["vertical"], vertical_limits["horizontal"]
    W = (220.0 + 200.0) * 9.80665
    A, dp = 2.1e-3, 28e6 - 0.3e6
    assert h.hydraulic_force == pytest.approx(A * dp, rel=1e-12)
    assert v.hydraulic_force == pytest.approx(min(A * dp - W, A * dp + W), rel=1e-12)
    assert v.force_limit == min(v.force_max, v.hydraulic_force + W)


def test_vertical_envelope_curve_is_the_boundary_of_check_command(vertical_limits):
    lim = vertical_limits["vertical"]
    c = E.envelope_curve(lim, f_min=0.5, f_max=200.0, points=50)
    for f, x_f in zip(c.f_hz, c.force):  # on the force curve the peak force, weight included, is the limit
        _, _, F = E.sine_demand(lim, f, x_f)
        assert F == pytest.approx(lim.force_limit, rel=1e-9)
    for f, x in zip(c.f_hz, c.envelope):
        if f > lim.frequency_max or x <= 0:
            continue
        assert E.check_command(lim, "in", f, 0.999 * x)[0].inside
        assert not E.check_command(lim, "out", f, 1.001 * x)[0].inside
    # the weight lowers the force-limited amplitude against the horizontal twin
    ch = E.envelope_curve(vertical_limits["horizontal"], f_min=0.5, f_max=200.0, points=50)
    assert np.all(c.force < ch.force)


def test_check_case_and_enforce_mode_become_criteria():
    over = {"tests.sine": [{"name": "ok", "amplitude": "2 mm", "frequency": "1 Hz"},
                           {"name": "too_fast", "amplitude": "5 mm", "frequency": "100 Hz"}],
            "table.envelope": "enforce"}
    case = case_with(**over)
    lim, points, viol, warnings = E.check_case(case)
    assert [p.test for p in points] == ["step.extend", "step.retract", "sine.ok", "sine.too_fast"]
    assert {v.test for v in viol} == {"sine.too_fast"}
    assert any(w.kind == "envelope" and w.text().startswith("envelope: sine.too_fast is outside the table envelope: velocity")
               for w in warnings)
    doc = {"envelope": {"points": [p.to_dict() for p in points]}}
    crit = {c.name: c for c in evaluate_criteria(case, doc) if c.name.startswith("table_envelope")}
    assert crit["table_envelope[sine.too_fast]"].passed is False
    assert crit["table_envelope[sine.too_fast]"].value > 1
    assert crit["table_envelope[sine.ok]"].passed is True
    warn_only = case_with(**{**over, "table.envelope": "warn"})
    assert not [c for c in evaluate_criteria(warn_only, doc) if c.name.startswith("table_envelope")]


def test_run_reports_a_test_outside_the_envelope_and_the_valve_bench(tmp_path):
    """shakecli run: a cheap sine that needs more force than a (lowered) force rating is run,
    warned about, listed in results.json envelope.violations and, with enforce, fails a criterion;
    the [tests.valve] section fills results.json valve, the Table 1 rows and the curves."""
    over = {"table.force_max": "300 N", "table.envelope": "enforce",
            "tests.valve": {"items": ["flow", "frequency"], "frequency_amplitudes": [0.25], "points": 12},
            "tests.sine": [{"name": "sin_2pi_t", "amplitude": "2 mm", "frequency": "1 Hz", "cycles": 1},
                           {"name": "heavy", "amplitude": "4 mm", "frequency": "2.5 Hz", "cycles": 1}],
            "tests.step": {"amplitude": "1 mm", "duration": "0.2 s"}}
    case = case_with(**over)
    res = run_case(case)
    doc = json.loads(json.dumps(res.to_json()))
    v = doc["envelope"]["violations"]
    assert [(e["test"], e["quantity"]) for e in v] == [("sine.heavy", "force [N]")]
    assert v[0]["value"] == pytest.approx(math.hypot(400 * (5 * math.pi) ** 2 * 4e-3, 1000 * 5 * math.pi * 4e-3 + 50), rel=1e-9)
    assert any(w.startswith("envelope: sine.heavy is outside") for w in doc["warnings"])
    assert "heavy" in doc["sine"]  # run anyway, not silently
    crit = {c["name"]: c for c in doc["criteria"]}
    assert crit["table_envelope[sine.heavy]"]["passed"] is False and doc["passed"] is False
    assert crit["table_envelope[sine.sin_2pi_t]"]["passed"] is True
    assert res.envelope_curve is not None and len(res.envelope_points) == 4
    # the valve section
    assert doc["valve"]["rated_flow"] > 0 and doc["valve"]["bandwidth_3db_hz"] > 0
    assert doc["valve"]["threshold_percent"] is None
    assert [r.item for r in res.valve_table] == ["flow", "frequency"]
    assert {c.item for c in res.valve_curves} == {"flow", "frequency"}
    assert "valve_table" in res.tables()
