"""The paper case reproduces the paper's phenomena, computed (issue 4; MODEL.md §7, §8).

The calibration is in the case file and marked `calibrated` there (controller.kp, the sin(t)
amplitude); these tests pin what it gives. Paper: resonance 40–50 Hz; peak gain reduction
39.5 dB extending / 40.4 dB retracting; overshoot reduced; THD 12–13 % → 2–2.5 % (sin t) and
14–15 % → 2.5–3 % (sin 2πt).
"""
from __future__ import annotations

import json

import pytest

from shakecli.case import load_case
from shakecli.cli_common import dumps
from shakecli.run import run_case

from conftest import CASES


@pytest.fixture(scope="module")
def paper():
    case = load_case(CASES / "paper-14mpa.toml")
    res = run_case(case)
    return case, res, res.to_json()


def test_resonance_in_paper_band(paper):
    _, _, doc = paper
    for d in ("extend", "retract"):
        assert 40.0 <= doc["derived"][f"hydraulic_frequency_hz_{d}"] <= 50.0
        assert 40.0 <= doc["frequency"][d]["off"]["resonance_hz"] <= 50.0


def test_adaptive_notch_attenuates_resonance_35db(paper):
    _, _, doc = paper
    for d in ("extend", "retract"):
        f = doc["frequency"][d]
        assert f["adaptive"]["attenuation_at_resonance_db"] >= 35.0
        assert f["off"]["attenuation_at_resonance_db"] == 0.0
        # the adaptive notch sits where the time-domain adaptation converged, inside the band
        assert 40.0 <= f["adaptive"]["notch_frequency_hz"] <= 50.0


def test_notch_reduces_step_overshoot(paper):
    _, _, doc = paper
    for d in ("extend", "retract"):
        s = doc["step"][d]
        assert s["adaptive"]["overshoot_percent"] < 0.5 * s["off"]["overshoot_percent"]
        assert s["fixed"]["overshoot_percent"] < 0.5 * s["off"]["overshoot_percent"]


def test_sine_thd_without_and_with_notch(paper):
    _, _, doc = paper
    for name in ("sin_t", "sin_2pi_t"):
        s = doc["sine"][name]
        assert s["off"]["thd_percent"] >= 10.0, name
        assert s["adaptive"]["thd_percent"] <= 3.0, name
        assert s["adaptive"]["amplitude_ratio"] == pytest.approx(1.0, abs=0.1)


def test_unstable_no_notch_loop_is_said_and_criteria_pass(paper):
    _, res, doc = paper
    assert any("without notch is unstable" in w for w in doc["warnings"])
    assert any(w.startswith("calibrated parameter controller.kp") for w in doc["warnings"])
    assert doc["passed"] is True and all(c["passed"] for c in doc["criteria"])
    ref = {r["quantity"]: r for r in doc["reference"]}
    kh_r = [r for q, r in ref.items() if "K_h retracting" in q][0]
    assert kh_r["difference"] > 1.0  # the paper's 3e7 does not follow from its formula: reported, not fitted


def test_results_json_is_deterministic(paper):
    case, res, doc = paper
    again = run_case(case).to_json()
    assert dumps(again) == dumps(doc)
