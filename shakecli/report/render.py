"""The qualification report: results -> format-neutral content -> jinja2 HTML -> WeasyPrint PDF.

:func:`build_content` turns a :class:`shakecli.results.CaseResults` into sections of blocks
(paragraphs, tables, figures, lists) that know nothing about HTML; every table is one of
``CaseResults.tables()`` (the ``tables/<name>.csv`` files) with display labels and units.
Small jinja2 templates (``templates/``, autoescape on) render the blocks; the SVG data URIs
of the figures are the one trusted blob, marked safe in the ``figure`` macro. The same HTML
string becomes ``report.pdf`` through WeasyPrint (A4, running headers, page numbers, no figure
split across pages, print rules in ``report.css``).

Nothing here runs a simulation.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import jinja2

from shakecli.outdir import _atomic_write
from shakecli.results import DIRECTIONS, MODES

TEMPLATES = Path(__file__).with_name("templates")

# ----------------------------------------------------------------------------------------------
# content model (format-neutral)
# ----------------------------------------------------------------------------------------------


@dataclass
class Cell:
    text: str
    cls: str = ""  #: "num", "pass", "fail", "src-typical", ...
    sub: str = ""  #: a second, smaller line (a note)
    colspan: int = 1


@dataclass
class Row:
    cells: list
    cls: str = ""
    group: str | None = None  #: a group heading row spanning the table instead of cells


@dataclass
class Table:
    id: str
    title: str
    columns: list  #: header labels
    rows: list  #: Row
    caption: str = ""
    csv: str = ""  #: the CSV file with the same rows (``tables/<name>.csv``)
    cls: str = ""
    widths: tuple = ()  #: column widths [%] (fixed table layout: WeasyPrint skips measuring every cell)
    number: int = 0
    kind: str = "table"


@dataclass
class Figure:
    plot: object  #: shakecli.report.plots.Plot
    number: int = 0
    kind: str = "figure"

    @property
    def id(self):
        return self.plot.id


@dataclass
class Para:
    text: str
    cls: str = ""
    kind: str = "para"


@dataclass
class Items:
    id: str
    items: list  #: (text, cls)
    empty: str = "none"
    kind: str = "items"


@dataclass
class KeyValues:
    id: str
    rows: list  #: (label, value, cls)
    kind: str = "kv"


@dataclass
class Section:
    id: str
    title: str
    blocks: list = field(default_factory=list)
    major: bool = True  #: starts a new page in the PDF


@dataclass
class Content:
    title: str
    case_name: str
    description: str
    reference: str
    verdict: str  #: "PASS" / "FAIL"
    verdict_text: str
    cover: KeyValues
    sections: list  #: Section (after the cover)


# ----------------------------------------------------------------------------------------------
# number formatting
# ----------------------------------------------------------------------------------------------
def fmt(v, sig: int = 4) -> str:
    """A number for a table: ``sig`` significant digits, exponent outside [1e-3, 1e6), "—" for
    a missing value (None or NaN), yes/no for booleans; strings pass through."""
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (list, tuple)):
        return ", ".join(fmt(x, sig) for x in v) if v else "—"
    if isinstance(v, str):
        return v
    try:
        x = float(v)
    except (TypeError, ValueError):
        return str(v)
    if not math.isfinite(x):
        return "—"
    if float(x).is_integer() and abs(x) < 1e6:
        return str(int(x))
    ax = abs(x)
    if 1e-3 <= ax < 1e6:
        return f"{x:.{sig}g}"
    m, e = f"{x:.{sig - 1}e}".split("e")
    m = m.rstrip("0").rstrip(".")
    return f"{m}e{int(e)}"


def pct(v) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return f"{100 * v:+.2f} %"


def _num_cell(v, sig=4):
    return Cell(fmt(v, sig), "num")


def _isnan(v):
    return v is None or (isinstance(v, float) and math.isnan(v))


# ----------------------------------------------------------------------------------------------
# tables (one per CaseResults.tables() entry)
# ----------------------------------------------------------------------------------------------
MODE_TEXT = {"off": "without notch", "fixed": "fixed notch", "adaptive": "adaptive notch"}

DERIVED_LABELS = {
    "kc": ("K_c", "null flow-pressure coefficient of the valve (paper closed form)", "m⁵/(N·s)"),
    "ctc_extend": ("C_tc", "equivalent leakage coefficient, extending", "m⁵/(N·s)"),
    "ctc_retract": ("C_tc", "equivalent leakage coefficient, retracting", "m⁵/(N·s)"),
    "kce_extend": ("K_ce", "total flow-pressure coefficient, extending", "m⁵/(N·s)"),
    "kce_retract": ("K_ce", "total flow-pressure coefficient, retracting", "m⁵/(N·s)"),
    "kh_extend": ("K_h", "hydraulic stiffness, extending (paper closed form)", "N/m"),
    "kh_retract": ("K_h", "hydraulic stiffness, retracting (paper closed form)", "N/m"),
    "kh_model_extend": ("K_h,model", "hydraulic stiffness the model has, β_e(A₁²/V₁ + A₂²/V₂), extending", "N/m"),
    "kh_model_retract": ("K_h,model", "hydraulic stiffness the model has, β_e(A₁²/V₁ + A₂²/V₂), retracting", "N/m"),
    "hydraulic_frequency_hz_extend": ("f_h", "hydraulic mode of the linearised plant, extending", "Hz"),
    "hydraulic_frequency_hz_retract": ("f_h", "hydraulic mode of the linearised plant, retracting", "Hz"),
    "hydraulic_damping_extend": ("ζ_h", "damping ratio of that mode, extending", "1"),
    "hydraulic_damping_retract": ("ζ_h", "damping ratio of that mode, retracting", "1"),
    "load_pressure_effective": ("p_L", "static load pressure of the model, F_ext/A_1 (weight included on a vertical "
                                       "table)", "Pa"),
}


def _unit_from_key(key: str) -> str:
    for suf, unit in (("_hz", "Hz"), ("_db", "dB"), ("_percent", "%"), ("_deg", "deg"), ("_s", "s")):
        if key.endswith(suf):
            return unit
    return ""


def parameters_table(res, df) -> Table:
    rows, group = [], None
    for r in df.to_dict("records"):
        key = str(r.get("key", ""))
        g = key.rsplit(".", 1)[0] if "." in key else "(file)"
        if g != group:
            rows.append(Row([], group=f"[{g}]" if g != "(file)" else "file"))
            group = g
        src = str(r.get("source") or "")
        note = r.get("note") or ""
        note = "" if _isnan(note) else str(note)
        meaning = r.get("meaning") or ""
        meaning = "" if _isnan(meaning) else str(meaning)
        val = r.get("value")
        vtxt = fmt(val, 6)
        sym = "" if _isnan(r.get("symbol")) else str(r.get("symbol") or "")
        unit = "" if _isnan(r.get("unit")) else str(r.get("unit") or "")
        if isinstance(val, str) and not unit:
            # text (name, description, choices): across the empty symbol and unit columns
            mid = [Cell(sym, "sym"), Cell(vtxt, "txt", colspan=2)] if sym else [Cell(vtxt, "txt", colspan=3)]
        else:
            mid = [Cell(sym, "sym"), Cell(vtxt, "num" if not isinstance(val, str) else "txt"), Cell(unit)]
        rows.append(Row([Cell(key, "key")] + mid + [Cell(src, f"src src-{src}"), Cell(meaning, "meaning", sub=note)]))
    return Table("table-parameters", "Resolved parameters", ["Key", "Symbol", "Value", "Unit", "Source", "Meaning / note"],
                 rows, csv="tables/parameters.csv", cls="parameters", widths=(24, 8, 13, 9, 9, 37),
                 caption="Every value the analyses used, in SI, with its provenance: given (in the case file), paper, "
                         "inferred, typical, calibrated, default (the schema default) or derived (computed from "
                         "other values). The note is the case file's provenance comment.")


def derived_table(res, df) -> Table:
    rows = []
    for r in df.to_dict("records"):
        k = str(r["quantity"])
        sym, meaning, unit = DERIVED_LABELS.get(k, ("", k.replace("_", " "), _unit_from_key(k)))
        rows.append(Row([Cell(k, "key"), Cell(sym, "sym"), Cell(meaning), _num_cell(r["value"]), Cell(unit)]))
    return Table("table-derived", "Derived quantities", ["Quantity", "Symbol", "Meaning", "Value", "Unit"], rows,
                 csv="tables/derived.csv", widths=(28, 8, 44, 11, 9),
                 caption="K_c … K_h are the paper's closed forms (docs/model.md) on this case; K_h,model the stiffness "
                         "the model has at the operating point; f_h and ζ_h are the "
                         "hydraulic mode of the linearised plant (current → table displacement), which includes "
                         "everything the closed forms leave out.")


FREQ_COLS = [("resonance_hz", "f_r [Hz]"), ("peak_db", "Peak [dB]"),
             ("attenuation_at_resonance_db", "Att. at f_r [dB]"), ("peak_reduction_db", "Max. red. [dB]"),
             ("bandwidth_3db_hz", "BW −3 dB [Hz]"), ("bandwidth_90deg_hz", "BW −90° [Hz]"),
             ("gain_margin_db", "GM [dB]"), ("phase_margin_deg", "PM [deg]"),
             ("notch_frequency_hz", "Notch [Hz]"), ("loop_notch_depth_db", "L depth [dB]")]


def frequency_table(res, df) -> Table:
    rows = []
    for r in df.to_dict("records"):
        stable = bool(r.get("stable"))
        rows.append(Row([Cell(str(r["direction"])), Cell(MODE_TEXT.get(r["notch"], str(r["notch"]))),
                         Cell(str(r.get("path") or ""), "path"), Cell("yes" if stable else "no", "" if stable else "fail")]
                        + [_num_cell(r.get(k)) for k, _ in FREQ_COLS]))
    return Table("table-frequency", "Frequency-response figures and peak gain reduction",
                 ["Direction", "Notch", "Path", "Stable"] + [lab for _, lab in FREQ_COLS], rows,
                 csv="tables/frequency.csv", cls="wide",
                 widths=(7.5, 8, 17, 5.5) + (6.2,) * 10,
                 caption="Every figure is evaluated on the linearised loop at exact frequencies (docs/metrics.md). "
                         "f_r, Peak: the peak of |T| next to the least damped closed-loop poles (— when no pole shows "
                         "a peak, e.g. the notch removed it). Att. at f_r: the paper's “peak gain reduction” "
                         "|T_off(f_r)|/|T_notch(f_r)| at the no-notch resonance. Max. red.: max|T_off| − max|T_notch| "
                         "over the band (the new maximum may be at low frequency). BW: −3 dB below the DC gain and "
                         "−90° of T. GM, PM: margins of the loop transfer L. L depth: |L_off|/|L_notch| at the plant "
                         "resonance, the notch's own depth (not the paper's attenuation). A closed loop that is "
                         "unstable has no frequency response: its figures are —. The adaptive rows use the notch "
                         "frequency the time-domain runs converged to.")


STEP_COLS = [("rise_time_s", "Rise 10–90 % [s]"), ("overshoot_percent", "Overshoot [%]"),
             ("settling_time_s", "Settling 2 % [s]"), ("peak_time_s", "Peak time [s]"),
             ("steady_state_error", "Steady-state error [m]"), ("final_value", "Final value [m]")]


def step_table(res, df) -> Table:
    rows = [Row([Cell(str(r["direction"])), Cell(MODE_TEXT.get(r["notch"], str(r["notch"])))]
                + [_num_cell(r.get(k)) for k, _ in STEP_COLS]) for r in df.to_dict("records")]
    return Table("table-step", "Step-response figures", ["Direction", "Notch"] + [lab for _, lab in STEP_COLS], rows,
                 csv="tables/step.csv", widths=(12, 16) + (12,) * 6,
                 caption="MATLAB stepinfo semantics with explicit initial (0) and final (the command) values, "
                         "interpolated between samples; times from the step instant: rise, overshoot and the 2 % "
                         "settling band all refer to the command, so a response that settles off its command has "
                         "no settling time (—). Steady-state error: command minus the final value, the measured "
                         "mean of the last 5 % of the record. Positive steps extend, negative steps retract.")


SINE_COLS = [("thd_percent", "THD [%]"), ("harmonics_used", "H"),
             ("thd_matlab_percent", "THD₂₋₆ [%]"), ("distortion_percent", "d (disp.) [%]"),
             ("distortion_accel_percent", "d (acc.) [%]"), ("amplitude_ratio", "Amp. ratio [1]"),
             ("phase_lag_deg", "Phase lag [deg]"), ("notch_frequency_hz", "Notch [Hz]")]


def sine_table(res, df) -> Table:
    rows = [Row([Cell(str(r["test"])), Cell(MODE_TEXT.get(r["notch"], str(r["notch"])))]
                + [_num_cell(r.get(k)) for k, _ in SINE_COLS]) for r in df.to_dict("records")]
    return Table("table-sine", "Sine-response figures: THD and distortion", ["Test", "Notch"] + [lab for _, lab in SINE_COLS],
                 rows, csv="tables/sine.csv", cls="wide", widths=(11, 13, 9, 6) + (8.71,) * 7,
                 caption="THD: RMS of every harmonic 2…H up to 500 Hz over the fundamental (as Simulink's FFT "
                         "analysis with a maximum frequency; it reaches past the 40–50 Hz resonance); H: the highest "
                         "harmonic used. THD₂₋₆: harmonics 2 to 6 only, for MATLAB thd parity. d: IEC 60068-2-6 "
                         "distortion √(a_tot² − a₁²)/a₁ with DC removed, on the displacement and on the acceleration "
                         "(IEC's 25 % limit applies to the latter). Amp. ratio and phase lag: fundamental of the "
                         "displacement against the command. Notch: the final adaptive frequency, or the fixed one.")


def reference_table(res, df) -> Table:
    rows = []
    for ref, _r in zip(res.reference, df.to_dict("records")):
        paper = ref.paper
        if isinstance(paper, tuple) and len(paper) > 1:
            ptxt = f"{fmt(paper[0])} – {fmt(paper[1])}"
        else:
            ptxt = fmt(paper[0] if isinstance(paper, tuple) else paper)
        d = ref.difference
        cls = "num"
        if d is not None and math.isfinite(d):
            cls += " ok" if abs(d) <= 0.10 else " off"
        dtxt = pct(d) + (" (in range)" if d == 0 and isinstance(paper, tuple) and len(paper) > 1 else "")
        rows.append(Row([Cell(ref.quantity), Cell(ptxt, "num"), _num_cell(ref.shakecli), Cell(dtxt, cls),
                         Cell(ref.note, "note")]))
    return Table("table-reference", "Paper reproduction", ["Quantity", "Paper", "shakecli", "Difference", "Note"], rows,
                 csv="tables/reference.csv", widths=(28, 11, 11, 12, 38),
                 caption="Difference: (shakecli − paper)/paper, or for a published range the relative distance to its "
                         "nearer edge (0 inside the range). Within ±10 % is marked green. The note says where the "
                         "shakecli value comes from (its results.json key) or why it differs.")


def criteria_table(res, df) -> Table:
    rows = []
    for c in res.criteria:
        base = c.name.split("[", 1)[0]
        sense = "≤" if base.endswith("_max") else ("≥" if base.endswith("_min") else "")
        if base in ("steady_state_error_max", "valve_null_bias_max"):  # compared on |value|
            sense = "|value| ≤"
        where = c.name[len(base):].strip("[]")
        rows.append(Row([Cell(base, "key"), Cell(where), Cell(f"{fmt(c.value)} {c.unit}".strip(), "num"),
                         Cell(f"{sense} {fmt(c.limit)} {c.unit}".strip(), "num"),
                         Cell("pass" if c.passed else "FAIL", "pass" if c.passed else "fail")],
                        cls="" if c.passed else "failed"))
    return Table("table-criteria", "Acceptance criteria", ["Criterion", "Evaluated on", "Value", "Limit", "Result"], rows,
                 csv="tables/criteria.csv", widths=(22, 26, 18, 18, 16),
                 caption="Each criterion of the case, per direction or sine test, on the adaptive notch (the "
                         "configuration under qualification). A value that could not be computed fails.")


def envelope_table(res, df) -> Table:
    rows = [Row([Cell(v.test), Cell(v.quantity), _num_cell(v.value), _num_cell(v.limit)]) for v in res.envelope]
    return Table("table-envelope", "Table-envelope violations", ["Test", "Quantity", "Value", "Limit"], rows,
                 csv="tables/envelope.csv", widths=(25, 35, 20, 20),
                 caption="Commands outside the displacement–velocity–acceleration–force envelope of the table "
                         "(paper Table 2; SI units). Empty when every test is inside it.")


VALVE_UNITS = {"rated_flow": "m³/s", "flow_gain": "m³/(s·A)", "null_leakage": "m³/s", "pressure_gain": "Pa/A",
               "rated_current": "A"}


def valve_table(res, df) -> Table:
    rows = []
    for r in df.to_dict("records"):
        k = str(r["quantity"])
        rows.append(Row([Cell(k, "key"), _num_cell(r["value"]), Cell(VALVE_UNITS.get(k, _unit_from_key(k)))]))
    return Table("table-valve", "Servo-valve characteristics", ["Quantity", "Value", "Unit"], rows, csv="tables/valve.csv",
                 widths=(50, 30, 20),
                 caption="Virtual ISO 10770-1 test items (paper Table 1).")


def valve_table_table(res, df) -> Table:
    rows = [Row([Cell(str(r.get("item", "")), "key"), Cell(str(r.get("characteristic", ""))),
                 Cell(str(r.get("test_item", ""))), Cell(str(r.get("curve", ""))),
                 Cell(str(r.get("parameters", "")), "txt"), Cell(str(r.get("limits", "") or "—"), "txt")])
            for r in df.to_dict("records")]
    return Table("table-valve_table", "Servo-valve tests (paper Table 1)",
                 ["Item", "Characteristic", "Test item", "Characteristic curve", "Performance parameters", "Limits"],
                 rows, csv="tables/valve_table.csv", widths=(12, 13, 13, 16, 34, 12),
                 caption="The test items of the virtual valve bench in the layout of the paper's Table 1, with the "
                         "figures they gave and the case's limits on them.")


def generic_table(name: str, df) -> Table:
    """A results table this module has no layout for (one added to CaseResults.tables() later):
    its columns as they are, numbers formatted; so that every CSV still has its report table."""
    cols = [str(c) for c in df.columns]
    rows = []
    for r in df.to_dict("records"):
        cells = []
        for c in df.columns:
            v = r[c]
            if isinstance(v, str):
                cells.append(Cell(v, "txt"))
            elif isinstance(v, (bool,)) or (hasattr(v, "dtype") and v.dtype == bool):
                cells.append(Cell(fmt(bool(v))))
            else:
                cells.append(_num_cell(v))
        rows.append(Row(cells))
    title = name.replace("_", " ").capitalize()
    return Table(f"table-{name}", title, cols, rows, csv=f"tables/{name}.csv")


KEEP_ROWS = 14  #: tables with at most this many rows are not split across pages


TABLE_BUILDERS = {
    "parameters": parameters_table, "derived": derived_table, "frequency": frequency_table, "step": step_table,
    "sine": sine_table, "reference": reference_table, "criteria": criteria_table, "envelope": envelope_table,
    "valve": valve_table, "valve_table": valve_table_table,
}


# ----------------------------------------------------------------------------------------------
# content
# ----------------------------------------------------------------------------------------------
def _warning_class(w: str) -> str:
    if "the simulation" in w:
        return "sim"
    if "unstable" in w:
        return "unstable"
    if "current limit" in w or "saturat" in w:
        return "saturation"
    if w.startswith("calibrated"):
        return "calibrated"
    if "envelope" in w:
        return "envelope"
    return "other"


def build_content(res, plots: dict) -> Content:
    """Sections of format-neutral blocks from results and the figures of :mod:`plots`."""
    tables = _report_tables(res)
    n_fail = sum(not c.passed for c in res.criteria)
    sim_fail = [w for w in res.warnings if "the simulation" in w]
    verdict_text = _verdict_text(res, n_fail, sim_fail)
    verdict = "PASS" if (res.passed and not sim_fail) else "FAIL"
    cover = _cover(res, n_fail, sim_fail)
    num = _Numbering(tables)
    # in reading order: figures and tables are numbered as they are met
    sections = [_parameters_section(res, num), _frequency_section(res, plots, num)]
    sections += [_step_section(plots, num), _sine_section(plots, num)]
    sections += _valve_and_more_sections(plots, tables, num)
    sections.append(Section("reference", "Paper reproduction", _keep([num.T("reference")])))
    sections.append(Section("criteria", "Acceptance criteria", _keep([
        Para(verdict_text, "verdict-line " + ("pass" if verdict == "PASS" else "fail")), num.T("criteria")]), major=False))
    sections.append(_warnings_section(res, plots, tables, num))
    return Content(title=f"Qualification report — {res.case_name}", case_name=res.case_name,
                   description=res.description, reference=res.reference_text, verdict=verdict,
                   verdict_text=verdict_text, cover=cover, sections=sections)


def _report_tables(res) -> dict:
    """Every table of ``CaseResults.tables()`` with its display labels; short ones kept on a page."""
    dfs = res.tables()
    tables = {name: (TABLE_BUILDERS[name](res, df) if name in TABLE_BUILDERS else generic_table(name, df))
              for name, df in dfs.items()}
    for t in tables.values():
        if len(t.rows) <= KEEP_ROWS:
            t.cls = (t.cls + " keep").strip()
    return tables


def _verdict_text(res, n_fail: int, sim_fail: list) -> str:
    if not res.criteria:
        verdict_text = "No acceptance criteria set."
    elif n_fail:
        verdict_text = f"{n_fail} of {len(res.criteria)} acceptance criteria failed."
    else:
        verdict_text = f"All {len(res.criteria)} acceptance criteria passed."
    if sim_fail:
        verdict_text += f" {len(sim_fail)} simulation run{'s' if len(sim_fail) != 1 else ''} failed."
    return verdict_text


def _cover(res, n_fail: int, sim_fail: list) -> KeyValues:
    return KeyValues("cover-facts", [
        ("Case", res.case_name, ""),
        ("Reference", res.reference_text or "—", ""),
        ("Case file", res.case_file, "mono"),
        ("Case-file SHA-256", res.sha256, "mono"),
        ("shakecli version", res.shakecli_version, ""),
        ("Results schema", str(res.schema), ""),
        ("Criteria", f"{len(res.criteria) - n_fail} passed, {n_fail} failed" if res.criteria else "none set",
         "fail" if n_fail else "pass"),
        ("Warnings", str(len(res.warnings)), "fail" if sim_fail else ""),
    ])


class _Numbering:
    """Numbers the figures (``F``) and tables (``T``, by name; None when the case has no such
    table) in the order the report shows them."""

    def __init__(self, tables: dict):
        self.tables = tables
        self.n_fig = 0
        self.n_tab = 0

    def F(self, p):
        self.n_fig += 1
        return Figure(p, self.n_fig)

    def T(self, name):
        t = self.tables.get(name)
        if t is None:
            return None
        self.n_tab += 1
        t.number = self.n_tab
        return t


def _keep(xs):
    return [x for x in xs if x is not None]


def _parameters_section(res, num: _Numbering) -> Section:
    counts: dict = {}
    for p in res.parameters:
        counts[p.get("source", "")] = counts.get(p.get("source", ""), 0) + 1
    summary = ", ".join(f"{n} {s}" for s, n in sorted(counts.items()))
    return Section("parameters", "Parameters", _keep([
        Para(f"{len(res.parameters)} resolved values ({summary})."),
        num.T("parameters"), num.T("derived")]))


def _frequency_section(res, plots: dict, num: _Numbering) -> Section:
    F, T = num.F, num.T
    fplots = {p.id: p for p in plots.get("frequency", [])}
    pole_items = []
    for d in DIRECTIONS:
        for m in MODES:
            f = (res.frequency.get(d) or {}).get(m)
            if f is not None and not f.stable:
                poles = "; ".join(f"{fp:.2f} Hz, growth {g:.3g} 1/s" for fp, g in f.closed_loop_poles_hz) or "n/a"
                pole_items.append((f"{d}, {MODE_TEXT[m]}: the linearised closed loop is unstable; poles outside the "
                                   f"unit circle: {poles}. Figures on: {f.path}.", "unstable"))
    blocks = [Para("Linearisation of the nonlinear plant at each direction's operating point, closed with the same "
                   "discrete controller, delay, notch and amplifier as the time-domain runs (paper Figure 12).")]
    blocks += [F(fplots[k]) for k in ("fig-bode-extend", "fig-bode-retract") if k in fplots]
    blocks.append(T("frequency"))
    if pole_items:
        blocks.append(Items("unstable-poles", pole_items))
    blocks += [F(fplots[k]) for k in ("fig-paths", "fig-sensitivity") if k in fplots]
    return Section("frequency", "Frequency response", _keep(blocks))


def _step_section(plots: dict, num: _Numbering) -> Section:
    blocks = [num.F(p) for p in plots.get("step", [])] + [num.T("step")]
    return Section("step", "Step response", _keep(blocks))


def _sine_section(plots: dict, num: _Numbering) -> Section:
    sp = plots.get("sine", [])
    blocks = ([num.F(p) for p in sp if p.id != "fig-notch"] + [num.T("sine")]
              + [num.F(p) for p in sp if p.id == "fig-notch"])
    return Section("sine", "Sine response", _keep(blocks))


def _valve_and_more_sections(plots: dict, tables: dict, num: _Numbering) -> list[Section]:
    """The valve bench's section and one of the tables no other section shows, when there are."""
    out = []
    known = {n for n in TABLE_BUILDERS if not n.startswith("valve")}
    valve = [n for n in tables if n.startswith("valve")]
    vplots = [num.F(p) for p in plots.get("valve", [])]
    if valve or vplots:
        out.append(Section("valve", "Servo-valve characteristics", _keep(vplots + [num.T(n) for n in valve])))
    others = [n for n in tables if n not in known and not n.startswith("valve") and not n.startswith("envelope")]
    if others:
        out.append(Section("more", "More results", _keep([num.T(n) for n in others])))
    return out


def _warnings_section(res, plots: dict, tables: dict, num: _Numbering) -> Section:
    warn_items = [(w, _warning_class(w)) for w in res.warnings]
    warn_items += [(f"envelope: {v.test}: {v.quantity} {fmt(v.value)} exceeds the limit {fmt(v.limit)}", "envelope")
                   for v in res.envelope]
    return Section("warnings", "Warnings", _keep([
        Items("warnings-list", warn_items, empty="No warnings."), num.T("envelope")]
        + [num.T(n) for n in tables if n.startswith("envelope") and n != "envelope"]
        + [num.F(p) for p in plots.get("envelope", [])]), major=False)


# ----------------------------------------------------------------------------------------------
# free text: bounded
# ----------------------------------------------------------------------------------------------
#: the longest free text the report shows in one place (a description, a note, a warning, a text
#: parameter) [characters]; the case file and results.json keep the whole text
MAX_TEXT = 2000
#: the longest case name (the title and the running header of every PDF page) [characters]
MAX_NAME = 200


def clip_text(text, limit: int = MAX_TEXT) -> str:
    """``text`` shortened to ``limit`` characters, with an ellipsis and a note saying so: a case
    with a megabyte description must not make a report of a thousand pages (or a 77 s PDF)."""
    s = "" if text is None else str(text)
    if len(s) <= limit:
        return s
    return (s[:limit].rstrip() + f"… [shortened for the report: {len(s):,} characters in all; the full text is in "
            "the case file and results.json]")


def clip_content(c: Content) -> Content:
    """Bound every free text of the report's content (:func:`clip_text`), in place."""
    c.title = clip_text(c.title, MAX_NAME + 40)
    c.case_name = clip_text(c.case_name, MAX_NAME)
    c.description = clip_text(c.description)
    c.reference = clip_text(c.reference)

    def kv(b):
        b.rows = [(label, clip_text(value, MAX_NAME if label == "Case" else MAX_TEXT), cls)
                  for label, value, cls in b.rows]

    kv(c.cover)
    for sec in c.sections:
        for b in sec.blocks:
            if isinstance(b, Table):
                for r in b.rows:
                    if r.group is not None:
                        r.group = clip_text(r.group)
                    for cell in r.cells:
                        cell.text = clip_text(cell.text)
                        cell.sub = clip_text(cell.sub)
            elif isinstance(b, Para):
                b.text = clip_text(b.text)
            elif isinstance(b, Items):
                b.items = [(clip_text(text), cls) for text, cls in b.items]
            elif isinstance(b, KeyValues):
                kv(b)
    return c


# ----------------------------------------------------------------------------------------------
# rendering
# ----------------------------------------------------------------------------------------------
_ENV = None


def environment() -> jinja2.Environment:
    global _ENV
    if _ENV is None:
        _ENV = jinja2.Environment(loader=jinja2.FileSystemLoader(str(TEMPLATES)), autoescape=True,
                                  undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True)
    return _ENV


def html_report(res, plots: dict) -> str:
    """The report as one self-contained HTML document (CSS inline, figures as data URIs)."""
    content = clip_content(build_content(res, plots))
    return environment().get_template("report.html.j2").render(c=content)


def _warm_weasyprint() -> None:
    """Import WeasyPrint and lay out a line with the report's fonts (fontconfig, the user-agent
    stylesheet): the fixed start-up cost of the first PDF, paid while the figures are drawn."""
    import weasyprint

    weasyprint.HTML(string="<p style='font-family: DejaVu Sans'>shakecli <b>1</b> <code>2</code></p>").render()


#: ``SOURCE_DATE_EPOCH`` while a PDF is written, unless the environment sets one: the subset
#: fonts WeasyPrint embeds (fontTools) carry a 'head' table modification time, the current time
#: otherwise, which made every report.pdf differ; there is no other date or random identifier in
#: the file (WeasyPrint writes no /CreationDate without a dcterms.created meta, and its /ID is a
#: hash of the content), so the same HTML gives the same bytes
PDF_SOURCE_DATE_EPOCH = "946684800"  # 2000-01-01T00:00:00Z


class _source_date_epoch:
    """Set ``SOURCE_DATE_EPOCH`` for the duration of a PDF write (a user's own value is kept)."""

    def __enter__(self):
        self.before = os.environ.get("SOURCE_DATE_EPOCH")
        if self.before is None:
            os.environ["SOURCE_DATE_EPOCH"] = PDF_SOURCE_DATE_EPOCH
        return self

    def __exit__(self, *exc):
        if self.before is None:
            os.environ.pop("SOURCE_DATE_EPOCH", None)
        return False


def write_pdf(html_text: str, path: Path) -> None:
    """HTML -> PDF through WeasyPrint (the print rules of ``report.css`` apply); deterministic
    bytes for the same HTML (:data:`PDF_SOURCE_DATE_EPOCH`)."""
    import weasyprint

    with _source_date_epoch():
        weasyprint.HTML(string=html_text, base_url=str(TEMPLATES)).write_pdf(str(path))


def render_report(res, folder, html: bool = True, pdf: bool = True) -> dict:
    """Write ``report.html`` and/or ``report.pdf`` of ``res`` into ``folder``.

    Returns the wall time of each step in seconds, ``{"report_plots", "report_html",
    "report_pdf"}`` (not part of results.json; ``res`` is left as it is).
    The caller (:func:`shakecli.run.write_outputs`) writes into a temporary folder and renames it
    into place only when everything succeeded.
    """
    from shakecli.report import plots as P

    folder = Path(folder)
    timings = {}
    t0 = time.perf_counter()
    # the figures are drawn by forked workers; meanwhile this process loads WeasyPrint
    figs = P.all_plots_parallel(res, while_waiting=_warm_weasyprint if pdf else None)
    timings["report_plots"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    text = html_report(res, figs)
    if html:
        _atomic_write(folder / "report.html", text.encode("utf-8"))
    timings["report_html"] = time.perf_counter() - t0
    if pdf:
        t0 = time.perf_counter()
        tmp = folder / ".report.pdf.partial"
        try:
            write_pdf(text, tmp)
            os.replace(tmp, folder / "report.pdf")
        finally:
            tmp.unlink(missing_ok=True)
        timings["report_pdf"] = time.perf_counter() - t0
    return timings


def render_index(results, out) -> Path:
    """``OUT/index.html``: one row per case of a multi-case run, linking to its report.

    ``results``: sequence of ``(case_path, CaseResults, folder)`` (or ``(case_path, CaseResults)``,
    then the folder is ``OUT/<case-stem>``)."""
    out = Path(out)
    rows = []
    for item in results:
        path, res = item[0], item[1]
        folder = Path(item[2]) if len(item) > 2 and item[2] is not None else out / Path(path).stem
        n_fail = sum(not c.passed for c in res.criteria)
        sim = sum("the simulation" in w for w in res.warnings)
        try:
            rel = folder.relative_to(out).as_posix()
        except ValueError:
            rel = folder.name
        has_html = (folder / "report.html").exists()
        rows.append(dict(name=clip_text(res.case_name, MAX_NAME), file=str(path), stem=Path(path).stem,
                         href=f"{rel}/report.html" if has_html else None,
                         pdf=f"{rel}/report.pdf" if (folder / "report.pdf").exists() else None,
                         verdict="PASS" if (res.passed and not sim) else "FAIL",
                         criteria=f"{len(res.criteria) - n_fail} / {len(res.criteria)}", sim=sim,
                         warnings=len(res.warnings), sha256=res.sha256, version=res.shakecli_version))
    text = environment().get_template("index.html.j2").render(rows=rows)
    out.mkdir(parents=True, exist_ok=True)
    _atomic_write(out / "index.html", text.encode("utf-8"))
    return out / "index.html"
