"""`shakecli run`: the qualification run of one or more cases."""
from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import List, Optional

import typer

from shakecli.cli_common import err_console, guarded
from shakecli.errors import CaseError, OptionError


def _formats(text: str):
    from shakecli.run import FORMATS

    fmts = tuple(f.strip().lower() for f in text.split(",") if f.strip())
    bad = [f for f in fmts if f not in FORMATS]
    if bad or not fmts:
        raise OptionError(f"--format: unknown format {', '.join(bad) or '(empty)'}; choose from {', '.join(FORMATS)}")
    return fmts


def register(app: typer.Typer) -> None:
    @app.command("run")
    @guarded
    def run(
        cases: List[Path] = typer.Argument(..., help="Case files (TOML)."),
        out: Path = typer.Option(Path("shakecli-reports"), "--out", help="Output folder; each case gets OUT/<case-stem>/."),
        fmt: str = typer.Option("html,pdf,json,csv", "--format", help="Comma-separated: html, pdf, json, csv."),
        junit: Optional[Path] = typer.Option(None, "--junit", help="Write JUnit XML of the criteria to FILE."),
        quiet: bool = typer.Option(False, "--quiet", help="No progress or summary on stderr."),
    ):
        """Run every test of the case(s): frequency, step and sine; extend and retract; notch off,
        fixed and adaptive. Exit 0 all criteria pass, 1 a criterion failed, 2 bad input, 3 a
        simulation failed."""
        from shakecli.case import load_case
        from shakecli.run import run_case, simulation_failed, write_outputs

        formats = _formats(fmt)
        loaded, problems = [], []
        for c in cases:  # validate everything before simulating anything
            try:
                loaded.append((c, load_case(c)))
            except CaseError as exc:
                problems.extend(exc.problems)
        if problems:
            raise CaseError(problems)
        stems = [c.stem for c, _ in loaded]
        if len(set(stems)) != len(stems):
            raise OptionError("CASE: two case files have the same stem; their report folders would collide")
        show = not quiet and sys.stderr.isatty()
        results, worst = [], 0
        for path, case in loaded:
            t0 = time.perf_counter()

            def progress(name, dt, _c=case):
                if show:
                    err_console.print(f"  {_c.name}: {name} done in {dt:.2f} s")

            if not quiet:
                err_console.print(f"shakecli: running {case.name} ({path})")
            res = run_case(case, progress=progress)
            folder = write_outputs(res, out, path.stem, formats)
            results.append((path, res, folder))
            failed_sims = simulation_failed(res)
            code = 3 if failed_sims else (0 if res.passed else 1)
            worst = max(worst, code)
            if not quiet:
                n_fail = sum(not c.passed for c in res.criteria)
                verdict = "PASS" if res.passed else f"FAIL ({n_fail} of {len(res.criteria)} criteria)"
                err_console.print(f"  {case.name}: {verdict}; {len(res.warnings)} warnings; "
                                  f"{time.perf_counter() - t0:.1f} s -> {folder}")
                for w in failed_sims:
                    err_console.print(f"  error: {w}")
        if len(results) > 1 and ("html" in formats):
            from shakecli.report.render import render_index

            render_index([(p, r, f) for p, r, f in results], out)
        if junit is not None:
            from shakecli.junit import write_junit

            write_junit([(p, r) for p, r, _ in results], junit)
        raise typer.Exit(worst)
