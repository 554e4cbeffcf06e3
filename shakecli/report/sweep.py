"""The sweep report ``OUT/sweep.html``: one self-contained page from a sweep table.

It reads the table (:func:`shakecli.sweep.sweep.run_sweep`'s DataFrame) and never runs a simulation.
Plots use matplotlib's object API (no pyplot state) and are inlined as SVG data URIs
(deterministic: fixed ``svg.hashsalt``, no date); the page is rendered by jinja2 with autoescape
on, and nothing in it is marked safe: every value, error text and key name is escaped.

Content: a summary; heat maps over the first two swept keys of the resonance frequency,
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

_TEMPLATE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>Sweep of {{ case_name }}</title>
<style>
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; margin: 2em auto; max-width: 72em;
       color: #222; line-height: 1.4; padding: 0 1em; }
h1 { font-size: 1.6em; } h2 { font-size: 1.25em; margin-top: 2em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; font-size: 0.85em; margin: 0.5em 0 1em 0; }
th, td { border: 1px solid #ccc; padding: 0.2em 0.5em; text-align: right; vertical-align: top; }
th { background: #f3f3f3; } td.text { text-align: left; max-width: 40em; }
.ok { color: #2e7d32; } .bad { color: #b71c1c; } .note { color: #555; font-size: 0.9em; }
figure { display: inline-block; margin: 0.5em; vertical-align: top; }
figure img { max-width: 34em; } figcaption { font-size: 0.85em; color: #444; max-width: 40em; }
code { background: #f5f5f5; padding: 0 0.2em; }
</style>
</head>
<body>
<h1>Sweep of {{ case_name }}</h1>
<p>{{ summary }}</p>
<table>
<tr><th>swept key</th><th>values</th></tr>
{% for v in varies %}<tr><td class="text"><code>{{ v }}</code></td><td class="text">{{ axis_values[loop.index0] }}</td></tr>
{% endfor %}
</table>
<table>
<tr>{% for s, n in counts %}<th>{{ s }}</th>{% endfor %}<th>exit code</th></tr>
<tr>{% for s, n in counts %}<td>{{ n }}</td>{% endfor %}<td>{{ exit_code }} ({{ exit_text }})</td></tr>
</table>
{% if criteria %}<table>
<tr><th>criterion</th><th>points that failed it</th></tr>
{% for name, n in criteria %}<tr><td class="text"><code>{{ name }}</code></td><td>{{ n }}</td></tr>
{% endfor %}
</table>{% endif %}
{% if slice_note %}<p class="note">{{ slice_note }}</p>{% endif %}

<h2>{{ maps_title }}</h2>
{% for f in maps %}<figure><img alt="{{ f.caption }}" src="data:image/svg+xml;base64,{{ f.data }}"><figcaption>{{ f.caption }}</figcaption></figure>
{% endfor %}
{% if not maps %}<p class="note">No metric of the sweep could be plotted (no point ran).</p>{% endif %}

<h2>Adaptive notch frequency against the operating point</h2>
{% if notch %}<figure><img alt="{{ notch.caption }}" src="data:image/svg+xml;base64,{{ notch.data }}"><figcaption>{{ notch.caption }}</figcaption></figure>
{% else %}<p class="note">No point has an adaptive notch frequency.</p>{% endif %}

<h2>Failed, unstable and skipped points</h2>
{% if problems %}
{% if problems|length < n_problems %}<p class="note">The first {{ problems|length }} of {{ n_problems }}; results.csv has them all.</p>{% endif %}
<table>
<tr><th>point</th>{% for k in key_labels %}<th>{{ k }}</th>{% endfor %}<th>status</th><th>reason</th></tr>
{% for r in problems %}<tr><td>{{ r.point }}</td>{% for v in r.vals %}<td>{{ v }}</td>{% endfor %}<td class="bad">{{ r.status }}</td><td class="text">{{ r.error }}</td></tr>
{% endfor %}
</table>
{% else %}<p class="ok">Every point ran.</p>{% endif %}

<h2>Points that failed criteria</h2>
{% if crit_rows %}
{% if crit_truncated %}<p class="note">The first {{ crit_rows|length }} of {{ n_crit }}; the column criteria_failed of results.csv lists them all.</p>{% endif %}
<table>
<tr><th>point</th>{% for k in key_labels %}<th>{{ k }}</th>{% endfor %}<th>criteria failed</th></tr>
{% for r in crit_rows %}<tr><td>{{ r.point }}</td>{% for v in r.vals %}<td>{{ v }}</td>{% endfor %}<td class="text bad">{{ r.criteria }}</td></tr>
{% endfor %}
</table>
{% else %}<p class="ok">No point that ran failed a criterion.</p>{% endif %}

<h2>Points</h2>
{% if truncated %}<p class="note">The first {{ rows|length }} of {{ n_points }} points; all of them are in results.csv and results.parquet.</p>{% endif %}
<table>
<tr><th>point</th>{% for k in key_labels %}<th>{{ k }}</th>{% endfor %}<th>status</th><th>passed</th><th>criteria failed</th>{% for c in metric_labels %}<th>{{ c }}</th>{% endfor %}</tr>
{% for r in rows %}<tr><td>{{ r.point }}</td>{% for v in r.vals %}<td>{{ v }}</td>{% endfor %}<td class="{{ 'ok' if r.status == 'ok' else 'bad' }}">{{ r.status }}</td><td>{{ r.passed }}</td><td class="text">{{ r.criteria }}</td>{% for v in r.metrics %}<td>{{ v }}</td>{% endfor %}</tr>
{% endfor %}
</table>
<p class="note">Generated by shakecli {{ version }} from results.parquet; the metric keys are those of results.json
(docs/metrics.md), flattened; <code>linear.*</code> are quantities of the linearised plant.</p>
</body>
</html>
"""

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


def _edges(C: np.ndarray) -> np.ndarray:
    """Cell corners of a structured grid of centres ``C`` (n1 × n2): midpoints between
    neighbours, extrapolated by half a cell at the borders (handles curvilinear grids, e.g. a
    load range relative to the supply). An axis with one value gets a cell of ±10 %."""

    def pad(A, axis):
        first, last = np.take(A, [0], axis=axis), np.take(A, [-1], axis=axis)
        if A.shape[axis] == 1:
            w = np.where(first != 0, 0.1 * np.abs(first), 0.5)
            return np.concatenate([first - w, first + w], axis=axis)
        lo = 1.5 * first - 0.5 * np.take(A, [1], axis=axis)
        hi = 1.5 * last - 0.5 * np.take(A, [-2], axis=axis)
        n = A.shape[axis]
        mid = 0.5 * (np.take(A, range(0, n - 1), axis=axis) + np.take(A, range(1, n), axis=axis))
        return np.concatenate([lo, mid, hi], axis=axis)

    return pad(pad(C, 0), 1)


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


def _cell_labels(df: pd.DataFrame) -> list[str]:
    """Per point, the pass/fail map's cell text: ``pass``, the failed criteria (one a line, at
    most three), ``diverged``, ``failed`` or ``skipped``."""
    out = []
    for st, passed, crit in zip(df["status"].astype(str), df["passed"], df["criteria_failed"]):
        if st == "ok":
            if passed is True or (not pd.isna(passed) and bool(passed)):
                out.append("pass")
                continue
            names = [] if pd.isna(crit) else [c for c in str(crit).split(", ") if c]
            shown = names[:3] + ([f"+{len(names) - 3} more"] if len(names) > 3 else [])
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
    """Heat map of ``col`` over (k1, k2) on the rows ``sub`` (one slice of the grid)."""
    import matplotlib.colors as mcolors
    from matplotlib import colormaps

    g1 = sub["_g1"].to_numpy()
    g2 = sub["_g2"].to_numpy()
    n1, n2 = int(g1.max()) + 1, int(g2.max()) + 1
    x, xt = _axis(sub[k1])
    y, yt = _axis(sub[k2])
    (u1, s1), (u2, s2) = units[k1], units[k2]
    X = np.full((n1, n2), np.nan)
    Y = np.full((n1, n2), np.nan)
    Z = np.full((n1, n2), np.nan)
    X[g1, g2] = x * (s1 if xt is None else 1.0)
    Y[g1, g2] = y * (s2 if yt is None else 1.0)
    categorical = col == "_status"
    vals = _status_code(sub) if categorical else pd.to_numeric(sub[col], errors="coerce").to_numpy(dtype=float)
    Z[g1, g2] = vals
    if np.isnan(X).any() or np.isnan(Y).any():
        return None
    fig = _figure()
    ax = fig.add_subplot(1, 1, 1)
    big = n1 * n2 > 4096  # a large grid: the cells as one raster image inside the SVG, no cell borders
    edges = {"edgecolors": "none", "rasterized": True} if big else {"edgecolors": "white", "linewidth": 0.5}
    if categorical:
        cmap = mcolors.ListedColormap(STATUS_COLORS)
        norm = mcolors.BoundaryNorm(np.arange(-0.5, len(STATUS_COLORS) + 0.5), cmap.N)
        ax.pcolormesh(_edges(X), _edges(Y), Z, cmap=cmap, norm=norm, **edges)
        from matplotlib.patches import Patch

        present = sorted({int(v) for v in vals})
        ax.legend(handles=[Patch(color=STATUS_COLORS[c], label=STATUS_LABELS[c]) for c in present], fontsize=7,
                  loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0)
        if n1 * n2 <= MAX_CELL_LABELS:  # each cell says its verdict: which criteria failed
            labels = _cell_labels(sub)
            for i, j, text in zip(g1, g2, labels):
                ax.text(X[i, j], Y[i, j], text, ha="center", va="center", fontsize=4.5 if "\n" in text else 5.5,
                        color="black", linespacing=1.0)
    else:
        cmap = colormaps["viridis"].with_extremes(bad="#e8e8e8")
        Zm = np.ma.masked_invalid(Z)
        if Zm.count() == 0:
            return None
        mesh = ax.pcolormesh(_edges(X), _edges(Y), Zm, cmap=cmap, shading="flat", **edges)
        fig.colorbar(mesh, ax=ax, label=unit)
        if n1 * n2 <= 64:  # value labels on small grids only (text is most of the drawing time)
            lo, hi = np.nanmin(Z), np.nanmax(Z)
            for i in range(n1):
                for j in range(n2):
                    if math.isfinite(Z[i, j]):
                        frac = 0.5 if hi == lo else (Z[i, j] - lo) / (hi - lo)
                        ax.text(X[i, j], Y[i, j], f"{Z[i, j]:.3g}", ha="center", va="center", fontsize=6.5,
                                color="white" if frac < 0.6 else "black")
                    else:
                        ax.text(X[i, j], Y[i, j], "×", ha="center", va="center", fontsize=8, color="#777")
    ax.set_xlabel(_label(k1, "" if xt else u1))
    ax.set_ylabel(_label(k2, "" if yt else u2))
    if xt:
        ax.set_xticks(range(len(xt)), xt)
    if yt:
        ax.set_yticks(range(len(yt)), yt)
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
                        varies=None, zip: bool = False) -> Path:
    """Write ``out_dir/sweep.html`` (atomically) from a sweep table; returns its path.

    Parameters
    ----------
    df : the sweep table (one row per point, sorted by ``point``)
    keys : the swept keys in order (the first two are the heat-map axes)
    info : :class:`shakecli.sweep.sweep.SweepInfo` as a dict (counts, backend, times, exit code)
    case_name : the base case's name; varies : the ``KEY=SPEC`` texts; zip : paired sweep
    """
    import jinja2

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
    env = jinja2.Environment(autoescape=True, undefined=jinja2.StrictUndefined)
    page = env.from_string(_TEMPLATE).render(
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
