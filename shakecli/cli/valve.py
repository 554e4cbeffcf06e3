"""`shakecli valve`: the virtual servo-valve characteristic tests (the paper's Table 1; ISO 10770-1
items), :mod:`shakecli.analysis.valve_bench` at the edge. Exit 0 every valve criterion passes (or none is
set), 1 one failed, 2 bad input (the key named; e.g. a ``paper-reduced`` valve, which has no flow
characteristic; an --out that cannot be written or holds something shakecli did not write), 3 a
valve simulation diverged, 4 internal error."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.markup import escape

from shakecli.cli.common import data_console, dumps, err_console, guarded, load_case_file, print_json, term

#: which y-quantity each item's figure shows on a log-frequency axis
_LOG_X = {"frequency"}


def bench_document(case, res, criteria) -> dict:
    """The ``shakecli valve --json`` document: the results.json ``valve`` keys, further figures,
    the Table 1 rows (with the criteria limits), criteria, warnings."""
    from shakecli import __version__
    from shakecli.analysis.valve_bench import with_limits
    from shakecli.results import VALVE_KEYS, _jf

    extra = {}
    for k, v in res.extra.items():
        if isinstance(v, list):
            extra[k] = [{kk: _jf(vv) for kk, vv in d.items()} for d in v]
        else:
            extra[k] = _jf(v)
    return {
        "shakecli_version": __version__,
        "case": {"name": case.name, "file": str(case.file), "sha256": case.sha256},
        "passed": all(c.passed for c in criteria),
        "items": list(res.items),
        "valve": {k: _jf(res.figures.get(k)) for k in VALVE_KEYS},
        "details": extra,
        "table": [r.to_dict() for r in with_limits(res.table, criteria)],
        "criteria": [c.to_dict() for c in criteria],
        "warnings": list(res.warnings),
    }


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "-" for ch in name).strip("-")


def _figures(res, folder: Path) -> None:
    """One SVG per bench item from its curves (matplotlib object API; deterministic SVG)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    matplotlib.rcParams["svg.hashsalt"] = "shakecli"
    by_item: dict[str, list] = {}
    for c in res.curves:
        by_item.setdefault(c.item, []).append(c)
    for item, curves in by_item.items():
        panels = {}
        for c in curves:
            panels.setdefault((c.y_label if item != "frequency" else c.y_unit), []).append(c)
        fig = Figure(figsize=(6.4, 2.6 * len(panels)))
        for k, cs in enumerate(panels.values()):
            ax = fig.add_subplot(len(panels), 1, k + 1)
            for c in cs:
                ax.plot(c.x, c.y, label=c.name, lw=1.0)
            if item in _LOG_X:
                ax.set_xscale("log")
            ax.set_xlabel(f"{cs[0].x_label} [{cs[0].x_unit}]")
            ax.set_ylabel(f"{cs[0].y_label} [{cs[0].y_unit}]", fontsize=8)
            ax.grid(True, lw=0.3)
            ax.legend(fontsize=7)
        fig.suptitle(f"valve bench: {item}")
        fig.tight_layout()
        fig.savefig(folder / f"{_safe(item)}.svg", format="svg", metadata={"Date": None})


def write_bench_outputs(case, res, criteria, out_dir: Path, stem: str, force: bool = False) -> Path:
    """``OUT/<stem>/``: ``valve.json``, ``tables/valve.csv`` (figures), ``tables/valve_table.csv``
    (Table 1), ``curves/<item>--<name>.csv`` (the plot data, SI) and ``figures/<item>.svg`` —
    written to a temporary folder (with the marker ``.shakecli-output``) and renamed into place
    when complete; an existing ``OUT/<stem>`` is replaced only when it is a valve folder shakecli
    wrote (or ``force``). An OS error while writing is an OutputError naming the path."""
    import pandas as pd

    from shakecli.analysis.valve_bench import with_limits
    from shakecli.outdir import staged
    from shakecli.results import VALVE_KEYS, _jf

    with staged(out_dir, stem, "valve", force, what="valve-partial") as tmp:
        (tmp / "valve.json").write_text(dumps(bench_document(case, res, criteria)) + "\n")
        (tmp / "tables").mkdir()
        pd.DataFrame([{"quantity": k, "value": _jf(res.figures.get(k))} for k in VALVE_KEYS]).to_csv(
            tmp / "tables" / "valve.csv", index=False, float_format="%.10g")
        pd.DataFrame([r.to_dict() for r in with_limits(res.table, criteria)]).to_csv(
            tmp / "tables" / "valve_table.csv", index=False)
        (tmp / "curves").mkdir()
        for c in res.curves:
            pd.DataFrame({f"{c.x_label} [{c.x_unit}]": c.x, f"{c.y_label} [{c.y_unit}]": c.y}).to_csv(
                tmp / "curves" / f"{_safe(c.item)}--{_safe(c.name)}.csv", index=False, float_format="%.10g")
        (tmp / "figures").mkdir()
        _figures(res, tmp / "figures")
    return Path(out_dir) / stem


def register(app: typer.Typer) -> None:
    @app.command("valve")
    @guarded
    def valve(
        case: Path = typer.Argument(..., help="Case file (TOML)."),
        out: Optional[Path] = typer.Option(None, "--out", metavar="DIR",
                                           help="Write OUT/<case-stem>/valve.json, tables, curves and figures."),
        as_json: bool = typer.Option(False, "--json", help="Print the results as JSON on stdout."),
        force: bool = typer.Option(False, "--force", help="Replace OUT/<case-stem> even when shakecli did not write "
                                   "it: a user's folder, a file, a folder with added files."),
    ):
        """Run the virtual servo-valve characteristic tests (the paper's Table 1; ISO 10770-1 /
        SAE ARP490 items): no-load flow, internal leakage, pressure gain, threshold, frequency and
        step response, null shift. The items are tests.valve.items, or all the valve model can
        run. Exit 0 pass, 1 a valve criterion failed, 2 bad input (also an --out that cannot be
        written or holds something shakecli did not write; checked before anything is simulated),
        3 a simulation failed, 4 internal error."""
        from shakecli import outdir
        from shakecli.analysis.criteria import valve_criteria
        from shakecli.analysis.valve_bench import check_bench_case, run_bench, with_limits

        c = load_case_file(case)
        check_bench_case(c)
        if out is not None:
            outdir.check_target(out / case.stem, "valve", force)
            outdir.prepare_dir(out, "--out")
            outdir.remove_stale(out)
        res = run_bench(c)
        crit = valve_criteria(c, res.figures)
        if out is not None:
            folder = write_bench_outputs(c, res, crit, out, case.stem, force=force)
            err_console.print(f"shakecli valve: {term(c.name)} -> {term(folder)}", markup=False)
        if as_json:
            print_json(bench_document(c, res, crit))
        else:
            from rich.table import Table

            t = Table(title=escape(f"{term(c.name)}: servo-valve characteristics (Table 1)"))
            for col in ("characteristic", "test item", "characteristic curve", "parameters", "limits"):
                t.add_column(col)
            for r in with_limits(res.table, crit):
                t.add_row(r.characteristic, r.test_item, r.curve, r.parameters, r.limits)
            data_console().print(t)
            for w in res.warnings:
                err_console.print(f"warning: {term(w)}", markup=False)
        raise typer.Exit(0 if all(x.passed for x in crit) else 1)
