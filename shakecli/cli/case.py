"""`shakecli validate`, `show`, `keys`: the case-file commands."""
from __future__ import annotations

from pathlib import Path
from typing import List

import typer
from rich.markup import escape
from rich.table import Table

from shakecli.cli.common import data_console, guarded, load_case_file, print_json, term


def register(app: typer.Typer) -> None:
    @app.command("validate")
    @guarded
    def validate(cases: List[Path] = typer.Argument(..., help="Case files (TOML).")):
        """Check case files and print every problem: file, key and reason."""
        from shakecli.errors import CaseError

        problems = []
        for c in cases:
            try:
                load_case_file(c)
                data_console().print(f"{term(c)}: ok", markup=False)
            except CaseError as exc:
                problems.extend(exc.problems)
        if problems:
            raise CaseError(problems)

    @app.command("show")
    @guarded
    def show(case: Path = typer.Argument(..., help="Case file (TOML)."),
             as_json: bool = typer.Option(False, "--json", help="Print JSON on stdout.")):
        """Print the resolved SI parameters (given / inferred / typical / calibrated / default /
        derived) and the derived quantities."""
        from shakecli.case.case import parameter_rows
        from shakecli.model.derived import derived_quantities

        c = load_case_file(case)
        rows = parameter_rows(c)
        derived = derived_quantities(c)
        if as_json:
            print_json({"case": {"name": c.name, "file": str(case), "sha256": c.sha256},
                        "parameters": rows, "derived": derived})
            return
        t = Table(title=escape(f"{term(c.name)}: resolved parameters (SI)"))
        for col in ("key", "value", "unit", "source", "symbol"):
            t.add_column(col)
        for r in rows:
            v = r["value"]
            vs = f"{v:.6g}" if isinstance(v, float) else str(v)
            t.add_row(r["key"], escape(term(vs)), r["unit"], r["source"], r["symbol"])
        data_console().print(t)
        d = Table(title="derived")
        d.add_column("quantity")
        d.add_column("value")
        for k, v in derived.items():
            d.add_row(k, f"{v:.6g}")
        data_console().print(d)

    @app.command("keys")
    @guarded
    def keys(markdown: bool = typer.Option(False, "--markdown", help="Print the Markdown reference (docs/case-file.md).")):
        """List every case-file key with its meaning, dimension, default and docs/model.md symbol."""
        from shakecli.case.reference import case_file_reference

        if markdown:
            typer.echo(case_file_reference(), nl=False)
            return
        from shakecli.case.schema import KEYS, REQUIRED
        from shakecli.case.units import DIMENSIONS, si_unit

        t = Table(title="case-file keys")
        for col in ("key", "unit", "default", "symbol", "meaning"):
            t.add_column(col)
        for k in KEYS:
            unit = si_unit(k.dim) if k.dim in DIMENSIONS else k.dim
            dflt = "required" if k.default is REQUIRED else ("(derived)" if k.default is None else str(k.default))
            t.add_row(k.path, unit, dflt, k.symbol, k.meaning)
        data_console().print(t)
