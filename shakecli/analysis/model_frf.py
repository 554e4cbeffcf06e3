"""The model's frequency responses at a log's frequencies: :func:`model_response`, the
linearised discrete loop of the frequency analysis (:func:`shakecli.analysis.analyses.linear_loop`)
about a direction's operating point. Used by ``shakecli run``'s comparison with ``[[measured]]``
FRF logs (:mod:`shakecli.analysis.measured`) and by the FRF targets of ``shakecli calibrate``
(:mod:`shakecli.calibrate.targets`, which re-exports the names: it was there before)."""
from __future__ import annotations

import numpy as np

from shakecli.logs.measured import DIR_SIGN


def _plant(case, cache: dict):
    from shakecli.model.plant import Plant

    if "plant" not in cache:
        cache["plant"] = Plant.from_case(case)
    return cache["plant"]


def _loop(case, direction: str, notch: str, cache: dict):
    """The linearised discrete loop of ``case`` about ``direction``'s operating point, with the
    case's fixed notch or none (cached per evaluation in ``cache``)."""
    from shakecli.analysis.analyses import linear_loop, notch_design

    key = (direction, notch)
    if key not in cache:
        sign = DIR_SIGN[direction]
        lin = _plant(case, cache).for_direction(sign).linearize(sign)
        design = notch_design(case, case.notch.fixed_frequency) if notch == "fixed" else None
        cache[key] = linear_loop(case, lin, design)
    return cache[key]


def model_response(case, direction: str, path: str, f_hz, notch: str = "off", cache: dict | None = None) -> np.ndarray:
    """The model's complex frequency response at ``f_hz`` [Hz] for ``direction`` ("extend" /
    "retract"): ``path`` "closed-loop" reference → table displacement ``T`` [m/m] (with the
    notch ``notch``: "off" or "fixed"), "plant" valve current → table displacement ``G_y``
    [m/A], "valve" valve current → spool displacement [m/A] (both ZOH-discretised at the
    controller rate, as the controller sees them)."""
    from shakecli.analysis.analyses import loop_responses

    cache = {} if cache is None else cache
    f = np.asarray(f_hz, float)
    if path == "closed-loop":
        return loop_responses(case, _loop(case, direction, notch, cache), f, loop_only=True)["T"]
    R = loop_responses(case, _loop(case, direction, "off", cache), f)
    return R["G_y"] if path == "plant" else R["G_xv"]
