"""The sweep report's two-key maps (shakecli.report.sweep): cells on the true grid of the points
(a range relative to another key, ``load=0:0.8*supply``, gives every column its own cells, none
below 0 MPa) and pass/fail cells that name the failed criteria. No simulation: the points come
from the sweep plan of ``cases/paper-14mpa.toml`` with made-up verdicts."""
from __future__ import annotations

import re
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


# ----------------------------------------------------------------------------------------------
# the page of a sweep like the paper case's (issue 19 item 10): colour scales, cells without a
# value, sorted values, notes once, the tables' width, the terminal summary
# ----------------------------------------------------------------------------------------------
COMMON = "thdn_max[sin_t.adaptive], thdn_max[sin_2pi_t.adaptive]"
KP_NOTE = ("controller.kp: calibrated parameter, 0.79 of the retract critical gain (1.076 A/m), stable in both "
           "directions; fitted to the retract attenuation and the sin(2 pi t) no-notch THD")


def _unstable_note(growth: str) -> str:
    return (f"frequency.retract: the linearised closed loop without notch is unstable (poles outside the unit circle "
            f"at 42.9 Hz (growth {growth} 1/s)): its frequency response does not exist, so resonance_hz, peak_db, "
            "bandwidths, attenuation_at_resonance_db and peak_reduction_db are null for it")


NAN = float("nan")
#: the paper sweep's metrics, as measured (rounded): the extend resonance varies by 0.15 Hz of 43 Hz
PAPER_METRICS = {
    "frequency.extend.off.resonance_hz": [43.36, 43.33, 43.34, 43.38, 43.33, 43.29, 43.41, NAN, 43.26],
    "frequency.retract.off.resonance_hz": [43.45, 43.25, NAN, 43.47, 43.26, NAN, 43.49, NAN, NAN],
    "frequency.extend.adaptive.attenuation_at_resonance_db": [46.07, 35.46, 27.56, 55.58, 37.6, 29.55, 43.86, NAN, 29.16],
    "frequency.retract.adaptive.attenuation_at_resonance_db": [39.47, 37.16, NAN, 44.82, 38.64, NAN, 38.84, NAN, NAN],
    "sine.sin_t.off.thd_percent": [0.8364, 0.9587, 3.648, 0.5832, 0.7118, 2.431, 0.339, NAN, 1.543],
    "sine.sin_t.adaptive.thd_percent": [0.7779, 0.7663, 3.67, 0.5441, 0.6067, 2.283, 0.3134, NAN, 1.327],
    "sine.sin_2pi_t.off.thd_percent": [3.386, 2.952, 4.169, 3.141, 2.817, 3.839, 2.766, NAN, 3.27],
    "sine.sin_2pi_t.adaptive.thd_percent": [3.369, 2.904, 3.913, 3.122, 2.758, 3.568, 2.723, NAN, 3.07],
    "step.extend.adaptive.overshoot_percent": [0.0] * 7 + [NAN, 0.0],
    "step.retract.adaptive.overshoot_percent": [0.0] * 7 + [NAN, 0.0],
}


#: point 7's metrics when it ran (``_paper_table(diverged=False)``)
POINT_7 = [43.35, 43.27, 39.43, 39.86, 0.5588, 0.4987, 2.691, 2.632, 0.0, 0.0]


def _paper_table(diverged: bool = True) -> tuple[pd.DataFrame, list]:
    """The 3 x 3 supply x load plan with the paper sweep's metrics: every point that ran fails
    :data:`COMMON`; points 2, 5, 8 also fail attenuation_min[retract.adaptive] and have an
    unstable linearised retract loop (no retract resonance or attenuation); point 7 diverged
    (``diverged=False``: it ran like the others, :data:`POINT_7`). Every point has the note
    :data:`KP_NOTE`."""
    plan = plan_sweep(PAPER, VARY)
    growth = {2: "0.667", 5: "0.958", 8: "0.98"}
    rows = []
    for index, _combo, values, _skip in plan.iter_values():
        bad = diverged and index == 7
        notes = [KP_NOTE] + ([_unstable_note(growth[index])] if index in growth else [])
        crit = COMMON + (", attenuation_min[retract.adaptive]" if index in growth else "")
        metrics = {c: v[index] for c, v in PAPER_METRICS.items()}
        if index == 7 and not diverged:
            metrics = dict(zip(PAPER_METRICS, POINT_7))
        rows.append({"point": index, **values, "status": "unstable" if bad else "ok",
                     "passed": None if bad else False, "criteria_failed": None if bad else crit,
                     "error": "the simulation left the cylinder stroke" if bad else None, **metrics,
                     "warnings": " | ".join(notes)})
    df = pd.DataFrame(rows).astype({"status": "string", "passed": "boolean", "criteria_failed": "string",
                                    "error": "string", "warnings": "string"})
    return df, plan.shape


def test_the_colour_range_of_a_near_constant_map_is_one_colour_with_a_note():
    # the paper sweep's extend resonance: 43.26 … 43.41 Hz, 0.35 % of the value: noise, not structure
    rng = S.colour_range(PAPER_METRICS["frequency.extend.off.resonance_hz"], "Hz")
    assert rng.uniform and rng.resolution == pytest.approx(0.4341)
    assert rng.note == "varies by less than 0.44 Hz (1 % of 43.4 Hz) over the grid: 43.26 … 43.41 Hz"
    assert rng.label(43.26) == "43.3" and rng.label(43.41) == "43.4"  # cells print the values to the resolution
    # a variation above the resolution: the full scale, smallest to largest, and no note
    rng = S.colour_range(PAPER_METRICS["frequency.extend.adaptive.attenuation_at_resonance_db"], "dB")
    assert not rng.uniform and (rng.lo, rng.hi) == (27.56, 55.58) and rng.note == ""
    assert not S.colour_range([100.0, 101.5], "Hz").uniform  # 1.5 % of the value
    assert S.colour_range([100.0, 100.9], "Hz").uniform  # 0.9 %
    # near zero the unit's floor holds (0.01 percentage points), and equal values say so
    rng = S.colour_range([0.001, 0.004, NAN], "%")
    assert rng.uniform and rng.note == "varies by less than 0.01 % over the grid: 0.001 … 0.004 %"
    assert S.colour_range([0.0, 0.0], "%").note == "the same on every point with a value: 0.00 %"
    assert S.colour_range([NAN, NAN], "Hz") is None


def test_a_near_constant_map_is_drawn_in_one_colour_and_a_varied_one_on_its_full_scale(monkeypatch, tmp_path):

    df, shape = _paper_table()
    sub, units = _sub(df, shape)
    figs = []
    monkeypatch.setattr(S, "_svg", lambda fig: figs.append(fig) or "eA==")
    S._heatmap(sub, *KEYS, "frequency.extend.off.resonance_hz", "t", "Hz", units)
    S._heatmap(sub, *KEYS, "frequency.retract.adaptive.attenuation_at_resonance_db", "t", "dB", units)
    flat, varied = figs
    assert len(flat.axes) == 1  # no colour bar
    faces = flat.axes[0].collections[0].get_facecolors()
    ran = [k for k in range(9) if k != 7]  # cell k = point k (grid order); point 7 diverged
    assert len({tuple(np.round(faces[k], 6)) for k in ran}) == 1
    assert any(t.get_text().startswith("varies by less than 0.44 Hz") for t in flat.axes[0].texts)
    assert len(varied.axes) == 2  # the colour bar spans the values: 37.16 … 44.82 dB
    assert varied.axes[1].get_ylim() == pytest.approx((37.16, 44.82))
    # one key: the line plot of a near-constant metric gets a y-range of ± the resolution about the middle
    one = df[df["operating.load_pressure"] == 0].reset_index(drop=True)  # points 0, 3, 6: 43.36, 43.38, 43.41 Hz
    S._lines(one, KEYS[0], None, [("frequency.extend.off.resonance_hz", "t")], "t", "Hz", units, unit="Hz")
    assert figs[-1].axes[0].get_ylim() == pytest.approx((43.385 - 0.43410, 43.385 + 0.43410))
    assert any(t.get_text().endswith("43.36 … 43.41 Hz; the y-axis spans ± that about the middle")
               for t in figs[-1].axes[0].texts)
    # the page's caption says the rule and, under the flat map, its note
    page = S.render_sweep_report(df, tmp_path, keys=KEYS, info={"shape": shape}).read_text()
    assert "A map whose values vary by less than its resolution, 1 % of its largest magnitude" in page
    assert ("Resonance frequency, extend, no notch [Hz]<span class=\"range\">varies by less than 0.44 Hz (1 % of 43.4 Hz) "
            "over the grid: 43.26 … 43.41 Hz; drawn in one colour</span>") in page


def test_cells_without_a_value_have_a_legend_naming_the_points_the_page_lists(monkeypatch, tmp_path):
    import matplotlib.colors as mcolors

    df, shape = _paper_table()
    sub, units = _sub(df, shape)
    assert S.missing_reason(df.iloc[2], "frequency.retract.off.resonance_hz") == (
        "linearised loop unstable", _unstable_note("0.667"))
    assert S.missing_reason(df.iloc[7], "frequency.retract.off.resonance_hz") == (
        "diverged", "the simulation left the cylinder stroke")
    figs = []
    monkeypatch.setattr(S, "_svg", lambda fig: figs.append(fig) or "eA==")
    S._heatmap(sub, *KEYS, "frequency.retract.adaptive.attenuation_at_resonance_db", "t", "dB", units)
    ax = figs[0].axes[0]
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert legend == ["× no value, linearised loop unstable: points 2, 5, 8", "diverged (unstable): point 7"]
    faces = ax.collections[0].get_facecolors()
    for k in (2, 5, 8):
        assert tuple(faces[k]) == pytest.approx(mcolors.to_rgba("#e8e8e8"))
    assert tuple(faces[7]) == pytest.approx(mcolors.to_rgba("#d62728"))
    texts = [t.get_text() for t in ax.texts]
    assert texts.count("×") == 3 and texts.count("diverged") == 1
    # the page lists the same points: 7 under the failed / unstable / skipped points, 2, 5, 8 as
    # points that ran without a value on those maps; it does not say every point ran
    page = S.render_sweep_report(df, tmp_path, keys=KEYS, info={"shape": shape}).read_text()
    section = page.split("<h2>Failed, unstable and skipped points</h2>", 1)[1].split("<h2>", 1)[0]
    problems, no_value = section.split('<p id="no-value">', 1)
    assert re.findall(r"<tr><td>(\d+)</td>", problems) == ["7"]
    assert re.findall(r"<tr><td>(\d+)</td>", no_value) == ["2", "5", "8"]
    assert no_value.count("linearised loop unstable") == 3
    assert "Every point ran" not in page
    # every point ran: the page says so, and that three have no value on some maps
    df, shape = _paper_table(diverged=False)
    page = S.render_sweep_report(df, tmp_path, keys=KEYS, info={"shape": shape}).read_text()
    assert ("Every point ran (none diverged, failed to run or was skipped); 3 of them have no value on some maps, "
            "below.") in page


def test_swept_values_are_listed_sorted_each_once(tmp_path):
    df, shape = _paper_table()
    units = S._key_units(df, KEYS)
    assert S._axis_values(df, KEYS, units) == ["14, 21, 28 MPa (3 distinct)", "0, 5.6, 8.4, 11.2, 16.8, 22.4 MPa (6 distinct)"]
    page = S.render_sweep_report(df, tmp_path, keys=KEYS, info={"shape": shape}).read_text()
    assert "0, 5.6, 8.4, 11.2, 16.8, 22.4 MPa (6 distinct)" in page
    # a list given out of order, with a repeat
    listed = pd.DataFrame({KEYS[0]: [28e6, 14e6, 21e6, 14e6]})
    assert S._axis_values(listed, KEYS[:1], S._key_units(listed, KEYS[:1])) == ["14, 21, 28 MPa (3 distinct)"]


def test_a_note_or_criterion_of_every_point_is_given_once(tmp_path):
    df, shape = _paper_table()
    page = S.render_sweep_report(df, tmp_path, keys=KEYS, info={"shape": shape}).read_text()
    # the calibration note of all nine points: once, "on every point"
    assert page.count("controller.kp: calibrated parameter") == 1
    assert "calibrated parameter, 0.79 of the retract critical gain" in page and "(on every point)</span>" in page
    # the unstable-loop note of points 2, 5, 8 (its growth rates differ): once, with its points
    assert page.count("frequency.retract: the linearised closed loop without notch is unstable") == 1
    assert "(on 3 of 9 points: 2, 5, 8; the figures are point 2&#39;s; they differ between the points)" in page
    # the criteria failed on every point that ran: the criteria table and one sentence, not each row
    assert page.count("thdn_max[sin_t.adaptive]") == 2
    assert ("Failed on every point that ran (8 of 9): <code>thdn_max[sin_t.adaptive]</code>, "
            "<code>thdn_max[sin_2pi_t.adaptive]</code>.") in page
    crit = page.split("<h2>Points that failed criteria</h2>", 1)[1].split("<h2>", 1)[0]
    rows = re.findall(r"<tr><td>(\d+)</td>.*?<td class=\"text[^\"]*\">([^<]*)</td></tr>", crit)
    assert rows == [("0", "only those of every point that ran (8 of 9)"), ("1", "only those of every point that ran (8 of 9)"),
                    ("2", "attenuation_min[retract.adaptive]"), ("3", "only those of every point that ran (8 of 9)"),
                    ("4", "only those of every point that ran (8 of 9)"), ("5", "attenuation_min[retract.adaptive]"),
                    ("6", "only those of every point that ran (8 of 9)"), ("8", "attenuation_min[retract.adaptive]")]


def test_the_terminal_summary_names_each_points_swept_values():
    from shakecli.cli.sweep import point_lines

    df, _ = _paper_table()
    assert point_lines(df, KEYS, Path("/o")) == [
        "  point 7: unstable: the simulation left the cylinder stroke (at supply_pressure=28 MPa, load_pressure=11.2 MPa)",
        "  every point that ran (8 of 9): failed criteria: thdn_max[sin_t.adaptive], thdn_max[sin_2pi_t.adaptive]",
        "  point 2: also failed attenuation_min[retract.adaptive] (at supply_pressure=14 MPa, load_pressure=11.2 MPa)",
        "  point 5: also failed attenuation_min[retract.adaptive] (at supply_pressure=21 MPa, load_pressure=16.8 MPa)",
        "  point 8: also failed attenuation_min[retract.adaptive] (at supply_pressure=28 MPa, load_pressure=22.4 MPa)",
    ]
    # no criterion common to every point: each point's own, and past the limit how many more
    df, _ = _table()
    assert point_lines(df, KEYS, Path("/o"), limit=3) == [
        "  point 7: unstable (at supply_pressure=28 MPa, load_pressure=11.2 MPa)",  # no error text
        "  point 8: skipped (at supply_pressure=28 MPa, load_pressure=22.4 MPa)",
        "  point 1: failed criteria: thd_max[s5.adaptive] (at supply_pressure=14 MPa, load_pressure=5.6 MPa)",
        "  ... 2 more in /o/sweep.html",
    ]


def _overflow(page, width: int, media: str) -> dict:
    page.set_viewport_size({"width": width, "height": 800})
    page.emulate_media(media=media)
    return page.evaluate("""() => {
      const body = document.body.getBoundingClientRect();
      const cs = getComputedStyle(document.body);
      const right = body.right - parseFloat(cs.paddingRight);
      return {scroll: document.documentElement.scrollWidth, client: document.documentElement.clientWidth,
              tables: [...document.querySelectorAll('table')].filter(t => t.getBoundingClientRect().right > right + 0.5)
                        .map(t => [t.querySelector('th').innerText, t.getBoundingClientRect().right, right])};
    }""")


def test_the_points_table_fits_the_page_at_1280_px_and_on_a4(tmp_path):
    """The page in headless Chromium (skipped without playwright or chromium): no horizontal
    overflow at 1280 px, nor printed on A4 (12 mm margins: 186 mm = 703 CSS px wide)."""
    import shutil

    sync_api = pytest.importorskip("playwright.sync_api")
    chromium = shutil.which("chromium") or "/usr/bin/chromium"
    if not Path(chromium).is_file():
        pytest.skip("needs Debian's chromium")
    df, shape = _paper_table()
    # a third key with long values, and long criteria lists
    df["criteria_failed"] = df["criteria_failed"] + ", attenuation_min[extend.adaptive], overshoot_max[step.retract.adaptive]"
    path = S.render_sweep_report(df, tmp_path, keys=KEYS, info={"shape": shape}, case_name="wide")
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium, args=["--headless", "--no-sandbox", "--disable-gpu"])
        try:
            page = browser.new_page()
            page.goto(path.as_uri(), wait_until="load")
            for width, media in ((1280, "screen"), (703, "print")):
                got = _overflow(page, width, media)
                assert got["scroll"] <= got["client"] and not got["tables"], (width, media, got)
        finally:
            browser.close()
