"""`shakecli run`: the qualification run of one or more cases (the README).

Exit codes: 0 every criterion passed (or none was set), 1 a criterion failed, 2 bad input
(every case file and option is checked before anything is simulated, so nothing is written),
3 a simulation failed or diverged (unless the case sets ``tests.allow_divergence = true``; then
the divergence is reported and the criteria decide), 4 an internal error (a bug). The report of a
diverged run is still written (it shows where the run stopped).

Output paths are checked before anything is simulated (:mod:`shakecli.outdir`): ``OUT/<stem>``
must be absent or a report folder shakecli wrote (``--force`` replaces anything), ``--out`` and
``--junit`` are created and test-written (an OS error is exit 2 with the path and the reason),
and the temporary folders of killed runs in ``OUT`` are removed.

Progress (one line per analysis with its wall time, and a bar) goes to stderr, only when stderr
is a terminal and ``--quiet`` is not given; the one-line verdict per case goes to stderr unless
``--quiet``. Setting the environment variable ``SHAKECLI_TIMINGS`` to a file name makes the
command write the wall-time split of every case there as JSON (``benchmarks/bench_report.py``).
"""
from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path
from typing import List, Optional

import typer
from rich.markup import escape

from shakecli.cli.common import err_console, guarded, load_case_file, term
from shakecli.errors import CaseError, OptionError


def _formats(text: str):
    from shakecli.run import FORMATS

    fmts = tuple(dict.fromkeys(f.strip().lower() for f in text.split(",") if f.strip()))
    bad = [f for f in fmts if f not in FORMATS]
    if bad or not fmts:
        raise OptionError(f"--format: unknown format {', '.join(bad) or '(empty)'}; choose from {', '.join(FORMATS)}")
    return fmts


def _check_out_option(path: Path, option: str) -> None:
    """Bad input that needs no writing: ``path`` (or an ancestor) exists and is not a folder."""
    p = Path(path)
    q = p
    while not (q.exists() or q.is_symlink()) and q.parent != q:
        q = q.parent
    if (q.exists() or q.is_symlink()) and not q.is_dir():
        raise OptionError(f"{option}: {q} exists and is not a folder" + ("" if q == p else f" (in {p})"))


def _check_index(out: Path, force: bool) -> None:
    """OUT/index.html of a several-case run replaces only an index shakecli wrote."""
    from shakecli.errors import OutputError

    index = Path(out) / "index.html"
    if force or not (index.exists() or index.is_symlink()):
        return
    ours = False
    if index.is_file() and not index.is_symlink():
        try:
            with open(index, "rb") as fh:
                ours = b'<meta name="generator" content="shakecli">' in fh.read(4096)
        except OSError:
            ours = False
    if not ours:
        raise OutputError(f"--out: {index} was not written by shakecli; refusing to replace it with the index of "
                          "this run (move it away, choose another --out, or give --force)")


class _Display:
    """The stderr progress display: a rich spinner and bar per case plus one line per finished
    analysis with its wall time. The analyses are counted as run_case reports them (their number
    and order belong to shakecli.analysis.analyses)."""

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self.progress = None
        if enabled:
            from rich.progress import BarColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

            self.progress = Progress(SpinnerColumn(), TextColumn("{task.description}"), BarColumn(),
                                     TextColumn("{task.completed} done"), TimeElapsedColumn(),
                                     console=err_console, transient=True)

    def __enter__(self):
        if self.progress is not None:
            self.progress.__enter__()
        return self

    def __exit__(self, *exc):
        if self.progress is not None:
            self.progress.__exit__(*exc)

    def start(self, name: str):
        if self.progress is None:
            return None
        return self.progress.add_task(f"{name}: simulating", total=None)

    def done(self, task, name: str, step: str, seconds: float):
        if self.progress is None:
            return
        self.progress.console.print(f"  {name}: {step} {seconds:.2f} s")
        self.progress.update(task, advance=1, description=f"{name}: {step} done, simulating")

    def writing(self, task, name: str, formats):
        """Say that the files are being written, then stop the live refresh: the report forks
        plot workers, and no thread may hold a lock (of the terminal, of stderr) across a fork."""
        if self.progress is None:
            return
        self.progress.console.print(f"  {name}: writing {', '.join(formats)} ...")
        self.progress.update(task, description=f"{name}: writing")
        self.progress.stop()

    def resume(self):
        if self.progress is not None:
            self.progress.start()

    def finish(self, task):
        if self.progress is not None and task is not None:
            self.progress.remove_task(task)


def register(app: typer.Typer) -> None:
    @app.command("run")
    @guarded
    def run(
        cases: List[Path] = typer.Argument(..., help="Case files (TOML)."),
        out: Path = typer.Option(Path("shakecli-reports"), "--out", help="Output folder; each case gets OUT/<case-stem>/."),
        fmt: str = typer.Option("html,pdf,json,csv", "--format", help="Comma-separated: html, pdf, json, csv."),
        junit: Optional[Path] = typer.Option(None, "--junit", help="Write JUnit XML of the criteria to FILE."),
        quiet: bool = typer.Option(False, "--quiet", help="No progress or summary on stderr."),
        force: bool = typer.Option(False, "--force", help="Replace OUT/<case-stem> (and OUT/index.html) even when "
                                   "shakecli did not write it: a user's folder, a file, a folder with added files."),
    ):
        """Run every test of the case(s): frequency, step and sine; extend and retract; notch off,
        fixed and adaptive. Writes OUT/<case-stem>/report.html, report.pdf, results.json and
        tables/*.csv (and OUT/index.html for several cases). Exit 0 all criteria pass, 1 a
        criterion failed, 2 bad input (nothing simulated), 3 a simulation failed, 4 internal error.
        OUT/<case-stem> is replaced only when it is a report folder shakecli wrote (--force:
        always); the output paths are checked before anything is simulated."""
        from shakecli import outdir
        from shakecli.run import run_case, simulation_failed, write_outputs_timed

        t_start = time.perf_counter()
        formats = _formats(fmt)
        _check_out_option(out, "--out")
        if junit is not None:
            if junit.is_dir():
                raise OptionError(f"--junit: {junit} is a folder")
            _check_out_option(junit.parent if str(junit.parent) else Path("."), "--junit")
        loaded, problems = [], []
        for c in cases:  # validate everything before simulating anything
            try:
                loaded.append((c, load_case_file(c)))
            except CaseError as exc:
                problems.extend(exc.problems)
        if problems:
            raise CaseError(problems)
        stems = [c.stem for c, _ in loaded]
        if len(set(stems)) != len(stems):
            raise OptionError("CASE: two case files have the same stem; their report folders would collide")
        # the output paths, before anything is simulated: nothing replaced that shakecli did not
        # write, every folder creatable and writable (a refusal costs nothing and writes nothing)
        for stem in stems:
            outdir.check_target(out / stem, "run", force)
        if len(loaded) > 1 and ("html" in formats or "pdf" in formats):
            _check_index(out, force)
        created = outdir.prepare_dir(out, "--out")
        if junit is not None:
            try:
                outdir.check_file_target(junit, "--junit")
            except BaseException:
                outdir.undo_dirs(created)
                raise
        outdir.remove_stale(out)  # the hidden temporary folders of killed runs
        show = not quiet and sys.stderr.isatty()
        results, worst, all_timings = [], 0, {}
        with _Display(show) as display:
            for path, case in loaded:
                t0 = time.perf_counter()
                label = escape(term(case.name))  # the progress display renders rich markup
                task = display.start(label)

                def progress(name, dt, _l=label, _t=task):
                    display.done(_t, _l, name, dt)

                if not quiet:
                    err_console.print(f"shakecli: running {term(case.name)} ({term(path)})", markup=False)
                res = run_case(case, progress=progress)
                t1 = time.perf_counter()
                display.writing(task, label, formats)
                try:
                    folder, out_timings = write_outputs_timed(res, out, path.stem, formats, force=force)
                finally:
                    display.resume()
                t_write = time.perf_counter() - t1
                display.done(task, label, "report", t_write)
                display.finish(task)
                results.append((path, res, folder))
                all_timings[path.stem] = dict(res.timings, **out_timings, write_outputs=t_write,
                                              case_total=time.perf_counter() - t0)
                failed_sims = simulation_failed(res)
                code = 3 if failed_sims else (0 if res.passed else 1)
                worst = max(worst, code)
                if not quiet:
                    n_fail = sum(not c.passed for c in res.criteria)
                    verdict = "PASS" if res.passed else f"FAIL ({n_fail} of {len(res.criteria)} criteria)"
                    err_console.print(f"  {term(case.name)}: {verdict}; {len(res.warnings)} warnings; "
                                      f"{time.perf_counter() - t0:.1f} s -> {term(folder)}", markup=False)
                    for w in failed_sims:
                        err_console.print(f"  error: {term(w)}", markup=False)
        if len(results) > 1 and ("html" in formats or "pdf" in formats):
            from shakecli.report.render import render_index

            index = render_index([(p, r, f) for p, r, f in results], out)
            if not quiet:
                err_console.print(f"shakecli: index of {len(results)} cases -> {term(index)}", markup=False)
        if junit is not None:
            from shakecli.report.junit import write_junit

            write_junit([(p, r) for p, r, _ in results], junit)
        timings_file = os.environ.get("SHAKECLI_TIMINGS")
        if timings_file:
            doc = {"cases": all_timings, "command_s": time.perf_counter() - t_start}
            Path(timings_file).write_text(json.dumps(doc, indent=2) + "\n")
        raise typer.Exit(worst)
