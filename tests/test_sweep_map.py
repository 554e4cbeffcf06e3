"""The sweep report's two-key maps (shakecli.report.sweep): cells on the true grid of the points
(a range relative to another key, ``load=0:0.8*supply``, gives every column its own cells, none
below 0 MPa) and pass/fail cells that name the failed criteria. No simulation: the points come
from the sweep plan of ``cases/paper-14mpa.toml`` with made-up verdicts."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from shakecli.report import sweep as S
from shakecli.sweep.plan import plan_sweep

PAPER = Path(__file__).resolve().parent.parent / "cases" / "paper-14mpa.toml"
VARY = ["supply=14MPa:28MPa:3", "load=0:0.8*supply:3"]
KEYS = ["operating.supply_pressure", "operating.load_pressure"]
FAILED = {1: "thd_max[s5.adaptive]",
          3: "thd_max[s5.adaptive], thd_max[s5.off], attenuation_min[extend.adaptive], overshoot_max[step.extend.adaptive]",
          5: "attenuation_min[retract.adaptive], thd_max[s5.off]"}


def _table(vary=VARY) -> tuple[pd.DataFrame, list]:
    """A sweep table of the plan's true points: every second point fails the criteria of
    :data:`FAILED`, point 7 diverged, point 8 was skipped."""
    plan = plan_sweep(PAPER, vary)
    rows = []
    for index, _combo, values, _skip in plan.iter_values():
        status = {7: "unstable", 8: "skipped"}.get(index, "ok")
        rows.append({"point": index, **values, "status": status,
                     "passed": None if status != "ok" else index not in FAILED,
                     "criteria_failed": FAILED.get(index), "error": None,
                     "frequency.extend.off.resonance_hz": 30.0 + index})
    df = pd.DataFrame(rows).astype({"status": "string", "passed": "boolean", "criteria_failed": "string"})
    return df, plan.shape


def _sub(df, shape, keys=KEYS):
    units = S._key_units(df, keys)
    grid = S._grid(df, keys, {"shape": shape}, False)
    return df.assign(_g1=grid[:, 0], _g2=grid[:, 1]), units


def test_the_pass_fail_cells_name_the_failed_criteria_by_short_name():
    df, shape = _table()
    labels = S._cell_labels(df)
    assert labels[0] == "pass"
    assert labels[1] == "thd_max"
    # each short name once, at most two, then +N for the others
    assert labels[3].split("\n") == ["thd_max", "attenuation_min", "+1"]
    assert labels[5].split("\n") == ["attenuation_min", "thd_max"]
    assert labels[7] == "diverged" and labels[8] == "skipped"
    sub, units = _sub(df, shape)
    m = S.map_cells(sub, *KEYS, "_status", units)
    assert m.labels[1][0].split("\n")[:2] == ["thd_max", "attenuation_min"]  # point 3: supply 21 MPa, load 0
    assert m.labels[0][1] == "thd_max" and m.labels[0][0] == "pass"
    assert m.Z[0, 1] == S.STATUS_CODES["criterion failed"] and m.Z[2, 1] == S.STATUS_CODES["unstable"]


def test_a_load_range_relative_to_the_supply_is_drawn_on_the_true_grid_from_zero():
    df, shape = _table()
    sub, units = _sub(df, shape)
    assert units == {KEYS[0]: ("MPa", 1e-6), KEYS[1]: ("MPa", 1e-6)}
    m = S.map_cells(sub, *KEYS, "_status", units)
    assert m.X.shape == (3, 3)
    # the point's true values, in MPa: load 0, 0.4 and 0.8 of each column's own supply
    np.testing.assert_allclose(m.X[:, 0], [14, 21, 28])
    for i, supply in enumerate((14, 21, 28)):
        np.testing.assert_allclose(m.Y[i], [0, 0.4 * supply, 0.8 * supply])
    # no cell below 0 MPa; each cell holds its point; the cells of a column tile it without gaps
    assert m.y0.min() == 0.0 and (m.y0 >= 0).all() and (m.x0 > 0).all()
    assert ((m.x0 <= m.X) & (m.X <= m.x1) & (m.y0 <= m.Y) & (m.Y <= m.y1)).all()
    np.testing.assert_allclose(m.y1[:, :-1], m.y0[:, 1:])
    np.testing.assert_allclose(m.x1[:-1, :], m.x0[1:, :])
    # each column's extent comes from its own values: half a step above its top point
    np.testing.assert_allclose(m.y1[:, -1], [0.8 * s + 0.2 * s for s in (14, 21, 28)])
    np.testing.assert_allclose(m.y1[:, 0], [0.2 * s for s in (14, 21, 28)])


def test_the_drawn_map_has_those_cells_and_pressures_in_mpa(monkeypatch):
    df, shape = _table()
    sub, units = _sub(df, shape)
    figs = []
    monkeypatch.setattr(S, "_svg", lambda fig: figs.append(fig) or "eA==")
    for col in ("_status", "frequency.extend.off.resonance_hz"):
        assert S._heatmap(sub, *KEYS, col, "t", "Hz", units) == "eA=="
    for fig in figs:
        ax = fig.axes[0]
        assert ax.get_xlabel() == "operating.supply_pressure [MPa]"
        assert ax.get_ylabel() == "operating.load_pressure [MPa]"
        from matplotlib.collections import PolyCollection

        cells = [c for c in ax.collections if isinstance(c, PolyCollection)]
        assert len(cells) == 1
        verts = np.concatenate([p.vertices for p in cells[0].get_paths()])
        assert len(cells[0].get_paths()) == 9
        assert verts[:, 1].min() == 0.0 and verts[:, 1].max() == pytest.approx(28.0)
        assert ax.get_ylim()[0] == 0.0
    texts = [t.get_text() for t in figs[0].axes[0].texts]
    assert texts.count("pass") == 4 and "thd_max" in texts and "diverged" in texts


def test_cells_of_list_values_in_any_order_and_of_a_negative_range():
    x0, x1 = S._extents(np.array([28.0, 14.0, 21.0]), clip_zero=True)  # a list, not sorted
    np.testing.assert_allclose(x0, [24.5, 10.5, 17.5])
    np.testing.assert_allclose(x1, [31.5, 17.5, 24.5])
    lo, hi = S._extents(np.array([-2.0, -1.0, 0.0]), clip_zero=True)
    np.testing.assert_allclose(hi, [-1.5, -0.5, 0.0])
    lo, hi = S._extents(np.array([-1.0, 1.0]), clip_zero=True)  # values on both sides: not clipped
    np.testing.assert_allclose([lo[0], hi[1]], [-2.0, 2.0])
    lo, hi = S._extents(np.array([0.0, 1.0, 2.0]), clip_zero=False)  # a categorical axis
    np.testing.assert_allclose(lo, [-0.5, 0.5, 1.5])
    lo, hi = S._extents(np.array([21.0]), clip_zero=True)  # one value
    np.testing.assert_allclose([lo[0], hi[0]], [18.9, 23.1])


def test_the_sweep_page_renders_the_maps_of_the_plan(tmp_path):
    df, shape = _table()
    page = S.render_sweep_report(df, tmp_path, keys=KEYS, info={"shape": shape}, case_name="m").read_text()
    assert page.count("data:image/svg+xml;base64,") == 2  # the resonance map and pass / fail
    assert "<h1>Sweep of m</h1>" in page
