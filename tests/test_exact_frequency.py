"""Exact frequency figures (docs/metrics.md, frequency response).

The figures of ``frequency_analysis`` are computed on the linearised loop at exact
frequencies. They are checked here against the same loop closed by hand, on the exported
plant (``Plant.linearize``), on a 10⁶-point grid: within 0.05 dB and 0.1 % in frequency.
The hand-closed loop uses only python-control's ``c2d``, an eigen-decomposition of the
discrete plant and ``scipy.signal.freqz`` for the notch, none of the code under test.
"""
from __future__ import annotations

import math

import control
import numpy as np
import pytest
from scipy.signal import freqz

from shakecli.analysis import analyses
from shakecli.analysis import exact_frequency as xf
from shakecli.analysis.criteria import evaluate_criteria
from shakecli.model.plant import OUTPUT_NAMES, Plant
from shakecli.notch.design import design_from_rejection

from conftest import shipped_case_with


def paper_variant(**over):
    return shipped_case_with("paper-14mpa.toml", **over)


def hand_loop(case, sign, f, notch_hz=None):
    """T = L/(1+L), L = K_amp z^-d N(z) k_p G_y(z), on the grid f [Hz], by hand."""
    ct = case.controller
    assert ct.ki == 0 and ct.kv == 0 and ct.ka == 0 and ct.velocity_feedforward == 0
    Ts = 1 / ct.sample_rate
    lin = Plant.from_case(case).for_direction(sign).linearize(sign)
    Gd = control.c2d(lin, Ts, method="zoh")
    A, B, C = np.asarray(Gd.A), np.asarray(Gd.B)[:, 0], np.asarray(Gd.C)[OUTPUT_NAMES.index("y")]
    lam, V = np.linalg.eig(A)
    cv, wb = C @ V, np.linalg.solve(V, B)
    z = np.exp(2j * np.pi * f * Ts)
    G = np.zeros(f.size, complex)
    for k in range(lam.size):
        G += cv[k] * wb[k] / (z - lam[k])
    N = np.ones(f.size, complex)
    if notch_hz is not None:
        d = design_from_rejection(ct.sample_rate, notch_hz, case.notch.uncertainty, case.notch.rejection)
        _, N = freqz(d.b, d.a, worN=f, fs=ct.sample_rate)
    L = ct.amplifier_gain * z ** (-ct.computation_delay) * N * ct.kp * G
    return L / (1 + L)


@pytest.fixture(scope="module")
def stable_case():
    return paper_variant(**{"controller.kp": "1.0 A/m"})


@pytest.fixture(scope="module")
def figures(stable_case):
    w: list = []
    figs, _ = analyses.frequency_analysis(stable_case, Plant.from_case(stable_case),
                                          {"extend": 43.6, "retract": 43.6}, w)
    return figs, w


@pytest.mark.parametrize("dname,sign", [("extend", 1), ("retract", -1)])
def test_exact_figures_match_a_hand_closed_loop_on_a_million_points(stable_case, figures, dname, sign):
    figs, _ = figures
    case = stable_case
    f = np.logspace(math.log10(case.tests.frequency.f_min), math.log10(case.tests.frequency.f_max), 1_000_000)
    T0 = hand_loop(case, sign, f)
    db0 = 20 * np.log10(np.abs(T0))
    off = figs[dname]["off"]
    assert off.stable
    # the resonance: the grid's local maximum in the 40-50 Hz band of the hydraulic mode
    band = np.flatnonzero((f > 40) & (f < 50))
    k = int(band[np.argmax(db0[band])])
    assert 0 < k < f.size - 1 and db0[k] >= db0[k - 1] and db0[k] >= db0[k + 1]
    assert off.resonance_hz == pytest.approx(f[k], rel=1e-3)
    assert off.peak_db == pytest.approx(db0[k], abs=0.05)
    for mode, fn in (("fixed", case.notch.fixed_frequency), ("adaptive", 43.6)):
        T1 = hand_loop(case, sign, f, fn)
        db1 = 20 * np.log10(np.abs(T1))
        fig = figs[dname][mode]
        # attenuation at the no-notch resonance: |T_off(f_r)| / |T_notch(f_r)|
        assert fig.attenuation_at_resonance_db == pytest.approx(db0[k] - db1[k], abs=0.05)
        # reduction of the maximum over the band (the new maximum may be elsewhere)
        assert fig.peak_reduction_db == pytest.approx(db0.max() - db1.max(), abs=0.05)


def test_bandwidth_refers_to_the_true_dc_gain(stable_case, figures):
    """-3 dB below |T(z -> 1)| (which is 1 for this type-1 loop), not below |T(1 Hz)|; the
    retract loop's bandwidth lies inside the band, the extend one below 1 Hz."""
    figs, _ = figures
    for dname, sign in (("extend", 1), ("retract", -1)):
        bw = figs[dname]["off"].bandwidth_3db_hz
        f = np.logspace(-3, math.log10(200), 200_000)
        T = hand_loop(stable_case, sign, f)
        dc = abs(hand_loop(stable_case, sign, np.array([1e-7]))[0])
        assert dc == pytest.approx(1.0, abs=1e-6)
        i = int(np.flatnonzero(20 * np.log10(np.abs(T)) <= 20 * math.log10(dc) - 3)[0])
        assert bw == pytest.approx(f[i], rel=1e-3)


def test_peak_search_on_a_second_order_resonance():
    """|H| of 1/(1 + 2ζ s/ω_n + (s/ω_n)²) peaks at f_n sqrt(1 − 2ζ²) with 1/(2ζ sqrt(1 − ζ²)),
    found from a 20-point grid (Ogata, resonant peak)."""
    fn, zeta = 43.0, 0.01

    def H(f):
        s = 2j * np.pi * np.asarray(f) / (2 * np.pi * fn)
        return 1 / (1 + 2 * zeta * s + s * s)

    grid = np.logspace(0, 2.3, 20)
    fpk, pk = xf.peak(H, grid, seeds=[fn])
    assert fpk == pytest.approx(fn * math.sqrt(1 - 2 * zeta ** 2), rel=1e-7)
    assert pk == pytest.approx(20 * math.log10(1 / (2 * zeta * math.sqrt(1 - zeta ** 2))), abs=1e-8)
    # the -3 dB point of a first-order lag 1/(1 + s tau) is sqrt(10^0.3 - 1)/(2 pi tau)
    tau = 0.01
    bw = xf.bandwidth_3db(lambda f: 1 / (1 + 2j * np.pi * np.asarray(f) * tau), grid, 1.0)
    assert bw == pytest.approx(math.sqrt(10 ** 0.3 - 1) / (2 * math.pi * tau), rel=1e-7)
    # and -90 deg of a second-order system at f_n
    assert xf.bandwidth_phase(H, grid, -90.0) == pytest.approx(fn, rel=1e-7)


def test_unstable_no_notch_loop_is_named_and_attenuation_not_computable():
    case = paper_variant(**{"controller.kp": "4.0 A/m", "criteria": {"attenuation_min": "30 dB",
                                                                        "loop_notch_depth_min": "20 dB"}})
    w: list = []
    figs, _ = analyses.frequency_analysis(case, Plant.from_case(case), {"extend": 43.6, "retract": 43.6}, w)
    for d in ("extend", "retract"):
        assert not figs[d]["off"].stable
        assert figs[d]["off"].closed_loop_poles_hz  # the unstable poles are given
        for m in ("off", "fixed", "adaptive"):
            assert figs[d][m].attenuation_at_resonance_db is None
            assert figs[d][m].peak_reduction_db is None
        assert figs[d]["adaptive"].loop_notch_depth_db > 20.0
    assert any(x.kind == "unstable" and "without notch is unstable" in x.message for x in w)
    doc = {"frequency": {d: {m: figs[d][m].to_dict() for m in figs[d]} for d in figs}}
    crit = {c.name: c for c in evaluate_criteria(case, doc)}
    for d in ("extend", "retract"):
        att = crit[f"attenuation_min[{d}.adaptive]"]
        assert att.value is None and not att.passed and att.reason.startswith("not computable")
        assert crit[f"loop_notch_depth_min[{d}.adaptive]"].passed
