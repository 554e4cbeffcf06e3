"""Acceptance criteria (``[criteria]``) and the paper-reproduction table (``[reference]``).

Each criterion is evaluated per direction (frequency, step) or per sine test, on the adaptive
notch — the configuration the qualification is about — and named accordingly, e.g.
``thd_max[sin_t.adaptive]`` or ``attenuation_min[extend.adaptive]``. A value that could not be
computed fails its criterion (it cannot be shown to pass).
"""
from __future__ import annotations

import math

from shakecli.results import CriterionResult, ReferenceRow
from shakecli.schema import REFERENCE

#: criterion -> (results section, metric key, scale from case value to metric unit, sense, unit)
_RULES = {
    "thd_max": ("sine", "thd_percent", 100.0, "max", "%"),
    "distortion_max": ("sine", "distortion_percent", 100.0, "max", "%"),
    "distortion_accel_max": ("sine", "distortion_accel_percent", 100.0, "max", "%"),
    "attenuation_min": ("frequency", "attenuation_at_resonance_db", 1.0, "min", "dB"),
    "overshoot_max": ("step", "overshoot_percent", 100.0, "max", "%"),
    "settling_max": ("step", "settling_time_s", 1.0, "max", "s"),
    "bandwidth_min": ("frequency", "bandwidth_3db_hz", 1.0, "min", "Hz"),
    "gain_margin_min": ("frequency", "gain_margin_db", 1.0, "min", "dB"),
    "phase_margin_min": ("frequency", "phase_margin_deg", 1.0, "min", "deg"),
}


def evaluate_criteria(case, doc: dict, mode: str = "adaptive") -> list[CriterionResult]:
    """Evaluate the case's criteria on a ``results.json`` document (see module docstring)."""
    out = []
    for name, limit in case.criteria.items():
        section, key, scale, sense, unit = _RULES[name]
        lim = limit * scale
        for group, modes in (doc.get(section) or {}).items():
            v = (modes.get(mode) or {}).get(key)
            ok = v is not None and math.isfinite(v) and (v <= lim if sense == "max" else v >= lim)
            out.append(CriterionResult(f"{name}[{group}.{mode}]", v, lim, bool(ok), unit))
    return out


def _get(doc, path):
    node = doc
    for p in path.split("."):
        if not isinstance(node, dict) or p not in node:
            return None
        node = node[p]
    return node


_NOTES = {
    "kh_retract": "the paper's formula 4 beta_e A_1^2 / V_e with V_e = 4.1e-4 m^3 and the A_1, beta_e that meet the "
                  "extend value; the paper's 3e7 N/m does not follow from it (beta_e (A_1^2/V_1 + A_2^2/V_2) with "
                  "V_1 = V_2 = 2.75e-4 m^3 gives about 3.0e7)",
    "resonance_hz_min": "hydraulic mode of the linearised plant (extend); the paper gives a 40-50 Hz band",
    "resonance_hz_max": "hydraulic mode of the linearised plant (retract); the paper gives a 40-50 Hz band",
}


def reference_table(case, doc: dict) -> list[ReferenceRow]:
    """Paper value against shakecli's for every ``[reference]`` entry. ``difference`` is
    relative, (shakecli − paper)/paper, or for a [low, high] range the relative distance to the
    nearer edge (0 inside)."""
    rows = []
    for name, paper in case.reference.items():
        path = REFERENCE[name][0]
        if name == "resonance_hz_max":
            path = "derived.hydraulic_frequency_hz_retract"
        v = _get(doc, path)
        diff = None
        if v is not None and math.isfinite(v):
            if name in ("resonance_hz_min", "resonance_hz_max"):
                diff = (v - paper[0]) / paper[0] if name.endswith("min") else (v - paper[0]) / paper[0]
                ok = v >= paper[0] if name.endswith("min") else v <= paper[0]
                diff = 0.0 if ok else diff
            elif len(paper) == 1:
                diff = (v - paper[0]) / paper[0] if paper[0] != 0 else None
            else:
                lo, hi = paper
                diff = 0.0 if lo <= v <= hi else ((v - lo) / lo if v < lo else (v - hi) / hi)
        rows.append(ReferenceRow(REFERENCE[name][1], paper, v, diff, _NOTES.get(name, path)))
    return rows
