"""The sweep report ``OUT/sweep.html``: one self-contained page from a sweep table.

It reads the table (:func:`shakecli.sweep.sweep.run_sweep`'s DataFrame) and never runs a simulation.
Plots use matplotlib's object API (no pyplot state) and are inlined as SVG data URIs
(deterministic: fixed ``svg.hashsalt``, no date); the page is rendered by jinja2 with autoescape
on from ``templates/sweep.html.j2`` (its header ``sweep_header.html.j2``; ``--templates`` replaces
either, docs/templates.md), and nothing in it is marked safe: every value, error text and key
name is escaped.

Content: a summary; maps over the first two swept keys (one cell per point on the points' true
grid, :func:`map_cells`; the pass/fail cells name the failed criteria) of the resonance frequency,
attenuation at the resonance, THD without and with the adaptive notch, step overshoot and
pass/fail (line plots when one key is swept or the keys are zipped; with more than two keys,
the slice at the first value of the others, said so); the adaptive notch frequency against the
operating point with the hydraulic frequency of the linearised plant; the failed, unstable and
skipped points with their reasons; and the table of points.
"""
from __future__ import annotations

import base64
import io
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from shakecli.results import criteria_counts, exit_code, verdict_counts

STATUS_CODES = {"passed": 0, "criterion failed": 1, "unstable": 2, "failed": 3, "skipped": 4}
#: the legend's words for :data:`STATUS_CODES` (the verdicts of the summary)
STATUS_LABELS = ("passed", "failed criteria", "diverged (unstable)", "failed to run", "skipped")
MAX_CELL_LABELS = 64  #: label the pass/fail map's cells with the failed criteria up to this many cells
STATUS_COLORS = ("#2e9d4f", "#f0a030", "#d62728", "#7f1010", "#b0b0b0")
MAX_TABLE_ROWS = 300
MAX_LINES = 8


def environment(templates=None):
    """The sweep page's jinja2 environment (autoescape, strict undefined; whitespace as written)
    over the templates of ``templates`` (default: those of ``--templates``) and the shipped ones."""
    import jinja2

    from shakecli.report.render import template_loader, templates_folder

    folder = templates_folder() if templates is None else Path(templates).resolve()
    env = _ENVS.get(folder)
    if env is None:
        env = _ENVS[folder] = jinja2.Environment(loader=template_loader(folder), autoescape=True,
                                                 undefined=jinja2.StrictUndefined)
    return env


_ENVS: dict = {}

_EXIT_TEXT = {0: "every point ran and passed its criteria", 1: "a criterion failed",
              3: "a point failed to run or diverged", 2: "bad input"}


# ----------------------------------------------------------------------------------------------
# units and labels
# ----------------------------------------------------------------------------------------------
def _key_unit(path: str) -> str:
    from shakecli.case.schema import ENV_KEYS, SINE_KEYS, key_index
    from shakecli.case.units import DIMENSIONS, si_unit

    k = key_index().get(path)
    if k is None and "]." in path:
        name = path.rsplit(".", 1)[1]
        pool = SINE_KEYS if path.startswith("tests.sine") else ENV_KEYS
        k = next((x for x in pool if x.name == name), None)
    if k is None or k.dim not in DIMENSIONS:
        return ""
    return si_unit(k.dim)


def _display_scale(unit: str, values) -> tuple[str, float]:
    """A readable unit for an axis: MPa for pressures, mm for lengths below 0.1 m."""
    vals = [abs(v) for v in values if isinstance(v, (int, float)) and math.isfinite(v)]
    top = max(vals) if vals else 0.0
    if unit == "Pa" and top >= 1e5:
        return "MPa", 1e-6
    if unit == "m" and 0 < top < 0.1:
        return "mm", 1e3
    return unit, 1.0


def _label(path: str, unit: str) -> str:
    return f"{path} [{unit}]" if unit else path


def _fmt(v) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)) or v is pd.NA:
        return "—"
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return f"{float(v):.4g}"
    return str(v)


# ----------------------------------------------------------------------------------------------
# figures
# ----------------------------------------------------------------------------------------------
def _svg(fig) -> str:
    import matplotlib
    from matplotlib.backends.backend_svg import FigureCanvasSVG

    FigureCanvasSVG(fig)
    buf = io.BytesIO()
    with matplotlib.rc_context({"svg.hashsalt": "shakecli-sweep", "svg.fonttype": "none"}):  # text as <text>
        fig.savefig(buf, format="svg", metadata={"Date": None}, bbox_inches="tight")
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _figure(w=5.2, h=3.8):
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), dpi=100)


def _axis(col: pd.Series):
    """(numeric positions, tick labels or None, unit label, scale) of a swept column."""
    if pd.api.types.is_numeric_dtype(col) and not pd.api.types.is_bool_dtype(col):
        return col.astype("float64").to_numpy(), None
    cats = list(dict.fromkeys(_fmt(v) for v in col))
    pos = np.array([cats.index(_fmt(v)) for v in col], dtype=float)
    return pos, cats


def _extents(v: np.ndarray, clip_zero: bool) -> tuple[np.ndarray, np.ndarray]:
    """The cell bounds of the values ``v`` along one grid line (the points that differ only in
    this key): halfway to the neighbouring values, by value (any order of the points), half a
    step beyond the outermost ones. ``clip_zero``: a cell never crosses zero when every value is
    on one side of it (a load range from 0 gives a first cell [0, half a step], not one reaching
    to a negative pressure). A line of one distinct value gets a cell of ±10 % (±0.5 at zero)."""
    v = np.asarray(v, dtype=float)
    lo, hi = np.empty_like(v), np.empty_like(v)
    order = np.argsort(v, kind="stable")
    s = v[order]
    if len(s) == 1 or s[-1] == s[0]:
        w = np.where(s != 0, 0.1 * np.abs(s), 0.5)
        lo[order], hi[order] = s - w, s + w
    else:
        mid = 0.5 * (s[:-1] + s[1:])
        lo[order] = np.concatenate([[s[0] - (mid[0] - s[0])], mid])
        hi[order] = np.concatenate([mid, [s[-1] + (s[-1] - mid[-1])]])
    if clip_zero:
        if s[0] >= 0:
            lo = np.maximum(lo, 0.0)
        if s[-1] <= 0:
            hi = np.minimum(hi, 0.0)
    return lo, hi


def cell_rects(X: np.ndarray, Y: np.ndarray, clip_x: bool = True, clip_y: bool = True):
    """The cells of a two-key map on the true grid of the points: ``(x0, x1, y0, y1)``, each
    n1 × n2 like the centres ``X`` (first key, along axis 0) and ``Y`` (second key, along
    axis 1). A point's x-extent comes from the points of its grid line along the first key, its
    y-extent from those along the second key: with a range relative to the first key
    (``load=0:0.8*supply``) every column has its own y-extents, computed from that column's own
    values, so each cell sits at its point's actual (x, y). ``clip_x`` / ``clip_y``: numeric axes
    (see :func:`_extents`; a categorical axis has positions 0, 1, ... and cells ±0.5)."""
    X = np.asarray(X, dtype=float)
    Y = np.asarray(Y, dtype=float)
    x0, x1 = np.empty_like(X), np.empty_like(X)
    y0, y1 = np.empty_like(Y), np.empty_like(Y)
    for j in range(X.shape[1]):
        x0[:, j], x1[:, j] = _extents(X[:, j], clip_x)
    for i in range(Y.shape[0]):
        y0[i, :], y1[i, :] = _extents(Y[i, :], clip_y)
    return x0, x1, y0, y1


@dataclass
class MapCells:
    """What a two-key map draws, one entry per grid cell (n1 × n2): the point's position
    (``X``, ``Y``, in the axes' display units), its cell (``x0``..``y1``), its value ``Z``
    (status code for the pass/fail map) and its text (``labels``; None where unlabelled)."""

    X: np.ndarray
    Y: np.ndarray
    x0: np.ndarray
    x1: np.ndarray
    y0: np.ndarray
    y1: np.ndarray
    Z: np.ndarray
    labels: list
    x_ticks: list | None  #: category names of a non-numeric first key, else None
    y_ticks: list | None


def map_cells(sub: pd.DataFrame, k1: str, k2: str, col: str, units: dict) -> MapCells | None:
    """The cells of the map of ``col`` (``"_status"``: pass / fail) over (k1, k2) on the rows
    ``sub`` (one slice of the grid, with the grid indices ``_g1``, ``_g2``); None when a grid
    cell has no point. Pure: no drawing (tests inspect it)."""
    g1 = sub["_g1"].to_numpy()
    g2 = sub["_g2"].to_numpy()
    n1, n2 = int(g1.max()) + 1, int(g2.max()) + 1
    x, xt = _axis(sub[k1])
    y, yt = _axis(sub[k2])
    (_, s1), (_, s2) = units[k1], units[k2]
    X = np.full((n1, n2), np.nan)
    Y = np.full((n1, n2), np.nan)
    Z = np.full((n1, n2), np.nan)
    X[g1, g2] = x * (s1 if xt is None else 1.0)
    Y[g1, g2] = y * (s2 if yt is None else 1.0)
    if np.isnan(X).any() or np.isnan(Y).any():
        return None
    status = col == "_status"
    Z[g1, g2] = _status_code(sub) if status else pd.to_numeric(sub[col], errors="coerce").to_numpy(dtype=float)
    labels: list = [[None] * n2 for _ in range(n1)]
    if n1 * n2 <= MAX_CELL_LABELS:  # small grids: each cell says its verdict or value
        if status:
            for i, j, text in zip(g1, g2, _cell_labels(sub)):
                labels[i][j] = text
        else:
            for i in range(n1):
                for j in range(n2):
                    labels[i][j] = f"{Z[i, j]:.3g}" if math.isfinite(Z[i, j]) else "×"
    x0, x1, y0, y1 = cell_rects(X, Y, clip_x=xt is None, clip_y=yt is None)
    return MapCells(X, Y, x0, x1, y0, y1, Z, labels, xt, yt)


def _status_code(df: pd.DataFrame) -> np.ndarray:
    st = df["status"].astype(str).to_numpy()
    passed = df["passed"].fillna(False).astype(bool).to_numpy()
    out = np.empty(len(df), dtype=float)
    for i, (s, p) in enumerate(zip(st, passed)):
        if s == "ok":
            out[i] = STATUS_CODES["passed"] if p else STATUS_CODES["criterion failed"]
        else:
            out[i] = STATUS_CODES.get(s, 3)
    return out


def criterion_short_name(name: str) -> str:
    """``thd_max[s5.adaptive]`` -> ``thd_max``: a criterion's name without its test and mode."""
    return name.split("[", 1)[0].strip()


def _cell_labels(df: pd.DataFrame) -> list[str]:
    """Per point, the pass/fail map's cell text: ``pass``; the failed criteria by short name
    (``thd_max``, each once, one a line, at most two, then ``+N`` for the others); ``diverged``,
    ``failed to run`` or ``skipped``."""
    out = []
    for st, passed, crit in zip(df["status"].astype(str), df["passed"], df["criteria_failed"]):
        if st == "ok":
            if passed is True or (not pd.isna(passed) and bool(passed)):
                out.append("pass")
                continue
            full = [] if pd.isna(crit) else [c for c in str(crit).split(", ") if c]
            names = list(dict.fromkeys(criterion_short_name(c) for c in full))
            shown = names[:2] + ([f"+{len(names) - 2}"] if len(names) > 2 else [])
            out.append("\n".join(shown) or "failed")
        else:
            out.append({"unstable": "diverged", "failed": "failed\nto run"}.get(st, st))
    return out


def _metrics(df: pd.DataFrame) -> list[tuple[str, str, str]]:
    """(column, title, unit) of the metrics the report maps, in order, if present."""
    out = []
    for d in ("extend", "retract"):
        out.append((f"frequency.{d}.off.resonance_hz", f"Resonance frequency, {d}, no notch", "Hz"))
    for d in ("extend", "retract"):
        out.append((f"frequency.{d}.adaptive.attenuation_at_resonance_db", f"Attenuation at the resonance, {d}, adaptive notch",
                    "dB"))
    sines = sorted({c.split(".")[1] for c in df.columns if c.startswith("sine.") and c.endswith(".thd_percent")},
                   key=lambda n: next(i for i, c in enumerate(df.columns) if c.startswith(f"sine.{n}.")))
    for s in sines:
        out.append((f"sine.{s}.off.thd_percent", f"THD of {s}, no notch", "%"))
        out.append((f"sine.{s}.adaptive.thd_percent", f"THD of {s}, adaptive notch", "%"))
    for d in ("extend", "retract"):
        out.append((f"step.{d}.adaptive.overshoot_percent", f"Step overshoot, {d}, adaptive notch", "%"))
    return [m for m in out if m[0] in df.columns]


def _heatmap(sub, k1, k2, col, title, unit, units):
    """Map of ``col`` over (k1, k2) on the rows ``sub`` (one slice of the grid): one rectangle
    per point on its true grid (:func:`map_cells`), the axes in the keys' display units."""
    import matplotlib.colors as mcolors
    from matplotlib import colormaps
    from matplotlib.collections import PolyCollection

    m = map_cells(sub, k1, k2, col, units)
    if m is None:
        return None
    status = col == "_status"
    if not status and not np.isfinite(m.Z).any():
        return None
    (u1, _), (u2, _) = units[k1], units[k2]
    fig = _figure()
    ax = fig.add_subplot(1, 1, 1)
    n = m.Z.size
    verts = np.stack([np.stack([m.x0, m.y0], -1), np.stack([m.x1, m.y0], -1), np.stack([m.x1, m.y1], -1),
                      np.stack([m.x0, m.y1], -1)], axis=-2).reshape(n, 4, 2)
    big = n > 4096  # a large grid: the cells as one raster image inside the SVG, no cell borders
    style = {"edgecolors": "none", "rasterized": True} if big else {"edgecolors": "white", "linewidths": 0.5}
    if status:
        codes = m.Z.ravel().astype(int)
        cells = PolyCollection(verts, facecolors=[STATUS_COLORS[c] for c in codes], **style)
        ax.add_collection(cells)
        from matplotlib.patches import Patch

        present = sorted(set(codes.tolist()))
        ax.legend(handles=[Patch(color=STATUS_COLORS[c], label=STATUS_LABELS[c]) for c in present], fontsize=7,
                  loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0)
    else:
        cmap = colormaps["viridis"].with_extremes(bad="#e8e8e8")
        Zm = np.ma.masked_invalid(m.Z.ravel())
        cells = PolyCollection(verts, cmap=cmap, norm=mcolors.Normalize(Zm.min(), Zm.max()), **style)
        cells.set_array(Zm)
        ax.add_collection(cells)
        fig.colorbar(cells, ax=ax, label=unit)
    lo, hi = np.nanmin(m.Z), np.nanmax(m.Z)
    for i in range(m.Z.shape[0]):
        for j in range(m.Z.shape[1]):
            text = m.labels[i][j]
            if text is None:
                continue
            cx, cy = 0.5 * (m.x0[i, j] + m.x1[i, j]), 0.5 * (m.y0[i, j] + m.y1[i, j])
            if status:
                ax.text(cx, cy, text, ha="center", va="center", fontsize=4.5 if "\n" in text else 5.5,
                        color="black", linespacing=1.0)
            elif math.isfinite(m.Z[i, j]):
                frac = 0.5 if hi == lo else (m.Z[i, j] - lo) / (hi - lo)
                ax.text(cx, cy, text, ha="center", va="center", fontsize=6.5, color="white" if frac < 0.6 else "black")
            else:
                ax.text(cx, cy, text, ha="center", va="center", fontsize=8, color="#777")
    ax.set_xlim(float(m.x0.min()), float(m.x1.max()))
    ax.set_ylim(float(m.y0.min()), float(m.y1.max()))
    ax.set_xlabel(_label(k1, "" if m.x_ticks else u1))
    ax.set_ylabel(_label(k2, "" if m.y_ticks else u2))
    if m.x_ticks:
        ax.set_xticks(range(len(m.x_ticks)), m.x_ticks)
    if m.y_ticks:
        ax.set_yticks(range(len(m.y_ticks)), m.y_ticks)
    ax.set_title(title, fontsize=9)
    return _svg(fig)


def _lines(df, k1, k2, cols, title, ylabel, units, styles=None):
    """Line plot of ``cols`` against k1, one line per value of k2 (if any)."""
    fig = _figure()
    ax = fig.add_subplot(1, 1, 1)
    x, xt = _axis(df[k1])
    u1, s1 = units[k1]
    x = x * (s1 if xt is None else 1.0)
    groups = [(None, np.arange(len(df)))]
    if k2 is not None:
        levels = list(dict.fromkeys(df["_g2"].tolist()))
        if len(levels) > MAX_LINES:
            levels = [levels[int(round(i))] for i in np.linspace(0, len(levels) - 1, MAX_LINES)]
        groups = [(lv, np.flatnonzero(df["_g2"].to_numpy() == lv)) for lv in levels]
    from matplotlib import colormaps

    cmap = colormaps["viridis"]
    plotted = False
    for gi, (lv, idx) in enumerate(groups):
        color = cmap(gi / max(1, len(groups) - 1)) if len(groups) > 1 else "C0"
        order = idx[np.argsort(x[idx], kind="stable")]
        for ci, (col, label) in enumerate(cols):
            if col not in df.columns:
                continue
            yv = pd.to_numeric(df[col], errors="coerce").to_numpy(dtype=float)[order]
            if not np.isfinite(yv).any():
                continue
            style = (styles or ["-o", "--", ":"])[ci % 3]
            lab = label
            if lv is not None:
                lab = f"{label}, {_group_label(df, k2, idx, units[k2])}" if ci == 0 else None
            ax.plot(x[order], yv, style, color=color, label=lab, markersize=3.5, linewidth=1.2)
            plotted = True
    if not plotted:
        return None
    if xt:
        ax.set_xticks(range(len(xt)), xt)
    ax.set_xlabel(_label(k1, "" if xt else u1))
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.ticklabel_format(axis="y", useOffset=False)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=6.5, loc="best")
    return _svg(fig)


# ----------------------------------------------------------------------------------------------
# the page
# ----------------------------------------------------------------------------------------------
def render_sweep_report(df: pd.DataFrame, out_dir, *, keys, info: dict | None = None, case_name: str = "",
                        varies=None, zip: bool = False, templates=None) -> Path:
    """Write ``out_dir/sweep.html`` (atomically) from a sweep table; returns its path.

    Parameters
    ----------
    df : the sweep table (one row per point, sorted by ``point``)
    keys : the swept keys in order (the first two are the heat-map axes)
    info : :class:`shakecli.sweep.sweep.SweepInfo` as a dict (counts, backend, times, exit code)
    case_name : the base case's name; varies : the ``KEY=SPEC`` texts; zip : paired sweep
    templates : a folder whose files replace the shipped templates of the same name
        (``sweep.html.j2``, ``sweep_header.html.j2``); default: the folder of
        :func:`shakecli.report.render.use_templates` (``--templates``), if any
    """
    from shakecli import __version__

    info = info or {}
    out_dir = Path(out_dir)
    keys = list(keys)
    df = df.reset_index(drop=True).copy()
    units = _key_units(df, keys)
    grid = _grid(df, keys, info, zip)
    df["_g1"] = grid[:, 0] if keys else 0
    df["_g2"] = grid[:, 1] if len(keys) > 1 else 0
    sub, slice_note = _map_slice(df, keys, grid, zip)

    metrics = _metrics(df)
    two_d = len(keys) >= 2 and not zip
    maps = _maps(sub, keys, metrics, units, two_d)
    maps_title = (f"Maps over {keys[0]} and {keys[1]}" if two_d else
                  f"Metrics against {keys[0]}" + (" (zipped keys)" if zip and len(keys) > 1 else "")) if keys else "Metrics"
    notch = _notch_plot(sub, keys, units, two_d) if keys else None

    key_labels = [_label(k, units[k][0]) for k in keys]
    metric_cols = [m[0] for m in metrics][:8]
    problems, crit_df, crit_rows, rows = _point_tables(df, keys, units, metric_cols)
    counts = list(verdict_counts(df).items())
    criteria = list(criteria_counts(df).items())
    if "exit_code" in info:
        code = int(info["exit_code"])
    else:
        code = exit_code(df)
    summary = _summary(df, info, keys, zip, counts)
    axis_values = _axis_values(df, keys, units)
    page = environment(templates).get_template("sweep.html.j2").render(
        case_name=case_name, summary=summary, varies=list(varies or keys), axis_values=axis_values, counts=counts,
        exit_code=code, exit_text=_EXIT_TEXT.get(code, ""), slice_note=slice_note, maps=maps, maps_title=maps_title,
        notch=notch, problems=problems, key_labels=key_labels, rows=rows, truncated=len(df) > MAX_TABLE_ROWS,
        n_points=len(df), metric_labels=metric_cols, version=__version__, criteria=criteria, crit_rows=crit_rows,
        crit_truncated=len(crit_df) > MAX_TABLE_ROWS, n_crit=len(crit_df),
        n_problems=int((df["status"].astype(str) != "ok").sum()))
    return _write_page(out_dir, page)


def _key_units(df: pd.DataFrame, keys: list) -> dict:
    """Each swept key's display unit and scale: key -> (unit, scale)."""
    units = {}
    for k in keys:
        u = _key_unit(k)
        units[k] = _display_scale(u, df[k].tolist()) if u else ("", 1.0)
    return units


def _grid(df: pd.DataFrame, keys: list, info: dict, zip: bool) -> np.ndarray:
    """Each row's index along every key (the point itself for a zipped or unshaped sweep)."""
    point = df["point"].to_numpy(dtype=np.int64)
    shape = [int(n) for n in (info.get("shape") or [len(df)])]
    if zip or len(shape) != len(keys):
        return np.column_stack([point] * max(1, len(keys)))
    return np.column_stack(np.unravel_index(point, shape))


def _map_slice(df: pd.DataFrame, keys: list, grid: np.ndarray, zip: bool) -> tuple[pd.DataFrame, str]:
    """The slice the maps show (first value of every key beyond the second) and its note."""
    if not (len(keys) > 2 and not zip):
        return df, ""
    mask = np.ones(len(df), dtype=bool)
    for j in range(2, len(keys)):
        mask &= grid[:, j] == 0
    fixed = ", ".join(f"{k} = {_fmt(df[k][mask].iloc[0])}" for k in keys[2:])
    return df[mask], f"The maps and the notch plot show the slice {fixed} (the first value of every key after the second)."


def _maps(sub: pd.DataFrame, keys: list, metrics, units: dict, two_d: bool) -> list[dict]:
    """A heat map (two keys) or a line plot / status strip (one key, or zipped) per metric and
    for pass / fail."""
    maps = []
    for col, title, unit in metrics + [("_status", "Pass / fail", "")]:
        if two_d:
            data = _heatmap(sub, keys[0], keys[1], col, title, unit, units)
        else:
            if col == "_status":
                tmp = sub.assign(_code=_status_code(sub))
                data = _status_strip(tmp, keys[0], units)
            else:
                data = _lines(sub, keys[0], None, [(col, title)], title, unit, units)
        if data:
            maps.append({"data": data, "caption": title + (f" [{unit}]" if unit else "")})
    return maps


def _notch_plot(sub: pd.DataFrame, keys: list, units: dict, two_d: bool) -> dict | None:
    """The adaptive notch and the hydraulic modes against the first key, or None."""
    cols = [("frequency.extend.adaptive.notch_frequency_hz", "adaptive notch"),
            ("derived.hydraulic_frequency_hz_extend", "hydraulic mode, extend"),
            ("derived.hydraulic_frequency_hz_retract", "hydraulic mode, retract")]
    data = _lines(sub, keys[0], keys[1] if two_d else None, cols,
                  "Adaptive notch (solid) and hydraulic mode of the linearised plant (dashed: extend, dotted: retract)",
                  "frequency [Hz]", units)
    if not data:
        return None
    return {"data": data, "caption": "The adaptive notch's converged frequency (frequency.*.adaptive."
                                     "notch_frequency_hz) and derived.hydraulic_frequency_hz_* per point."}


def _point_tables(df: pd.DataFrame, keys: list, units: dict, metric_cols: list):
    """The rows of the page's tables: (problems, the points that failed criteria as a frame,
    their rows, every point's row), each table at most :data:`MAX_TABLE_ROWS` rows."""

    def shown(r, k):
        v = r[k]
        s = units[k][1]
        if isinstance(v, (float, np.floating)) and s != 1.0:
            v = v * s
        return _fmt(v)

    problems = [{"point": int(r["point"]), "vals": [shown(r, k) for k in keys], "status": str(r["status"]),
                 "error": "" if pd.isna(r["error"]) else str(r["error"])}
                for _, r in df[df["status"].astype(str) != "ok"].head(MAX_TABLE_ROWS).iterrows()]
    crit_df = df[(df["status"].astype(str) == "ok") & ~df["passed"].fillna(False).astype(bool)]
    crit_rows = [{"point": int(r["point"]), "vals": [shown(r, k) for k in keys],
                  "criteria": "" if pd.isna(r["criteria_failed"]) else str(r["criteria_failed"])}
                 for _, r in crit_df.head(MAX_TABLE_ROWS).iterrows()]
    rows = [{"point": int(r["point"]), "vals": [shown(r, k) for k in keys], "status": str(r["status"]),
             "passed": _fmt(None if pd.isna(r["passed"]) else bool(r["passed"])),
             "criteria": "" if pd.isna(r["criteria_failed"]) else str(r["criteria_failed"]),
             "metrics": [_fmt(r[c]) for c in metric_cols]}
            for _, r in df.head(MAX_TABLE_ROWS).iterrows()]
    return problems, crit_df, crit_rows, rows


def _summary(df: pd.DataFrame, info: dict, keys: list, zip: bool, counts: list) -> str:
    """The page's one-sentence summary: verdicts, reuse, backend, times, grid or zip."""
    return (f"{len(df)} points: " + ", ".join(f"{n} {v}" for v, n in counts)
            + (f"; {info['computed']} run by the last invocation, {info.get('reused', 0)} from the journal"
               if "computed" in info else "")
            + (f"; {info['backend']}" if info.get("backend") else "")
            + (f"; wall time {info['wall_s']:.1f} s, worker time {info.get('worker_s', 0.0):.1f} s"
               if info.get("wall_s") else "")
            + ("; values paired (zip)" if zip else "; full grid" if len(keys) > 1 else "") + ".")


def _axis_values(df: pd.DataFrame, keys: list, units: dict) -> list[str]:
    """Each key's distinct values (the first 12), in its display unit."""
    axis_values = []
    for k in keys:
        u, s = units[k]
        vals = list(dict.fromkeys(df[k].tolist()))
        shown_vals = [_fmt(v * s if isinstance(v, (float, np.floating)) else v) for v in vals[:12]]
        axis_values.append(", ".join(shown_vals) + (" …" if len(vals) > 12 else "") + (f" {u}" if u else "")
                           + f" ({len(vals)} distinct)")
    return axis_values


def _write_page(out_dir: Path, page: str) -> Path:
    """Write ``out_dir/sweep.html`` atomically."""
    path = out_dir / "sweep.html"
    tmp = out_dir / f".sweep.html.partial-{os.getpid()}"
    try:
        tmp.write_text(page, encoding="utf-8")
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def _group_label(df, k2, idx, unit_scale) -> str:
    """Legend text of one level of the second key: its value, or (a value relative to the
    first key) its range over the line."""
    u2, s2 = unit_scale
    vals = df[k2].iloc[idx]
    name = k2.rsplit(".", 1)[-1]

    def f(v):
        return _fmt(v * s2 if isinstance(v, (float, np.floating)) else v)

    uniq = list(dict.fromkeys(vals.tolist()))
    if len(uniq) == 1:
        return f"{name} = {f(uniq[0])}{(' ' + u2) if u2 else ''}"
    return f"{name} = {f(vals.iloc[0])} … {f(vals.iloc[-1])}{(' ' + u2) if u2 else ''}"


def _status_strip(df, k1, units):
    """Pass/fail of a one-dimensional (or zipped) sweep: one coloured marker per point, labelled
    with its verdict (the failed criteria) when there are few points."""
    fig = _figure(5.2, 3.2 if len(df) <= 12 else 2.2)
    ax = fig.add_subplot(1, 1, 1)
    x, xt = _axis(df[k1])
    u1, s1 = units[k1]
    x = x * (s1 if xt is None else 1.0)
    codes = df["_code"].to_numpy().astype(int)
    for c in sorted(set(codes)):
        sel = codes == c
        ax.scatter(x[sel], np.zeros(sel.sum()), s=60, color=STATUS_COLORS[c], label=STATUS_LABELS[c], marker="s")
    if len(df) <= 12:  # each marker says its verdict: which criteria failed
        for xi, text in zip(x, _cell_labels(df)):
            ax.annotate(text, (xi, 0.0), xytext=(0, 7), textcoords="offset points", rotation=90, ha="center",
                        va="bottom", fontsize=4.5, linespacing=1.0, annotation_clip=False)
        ax.set_ylim(-0.3, 1.0)
    ax.set_yticks([])
    if xt:
        ax.set_xticks(range(len(xt)), xt)
    ax.set_xlabel(_label(k1, "" if xt else u1))
    ax.set_title("Pass / fail", fontsize=9)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0)
    return _svg(fig)


__all__ = ["render_sweep_report"]
