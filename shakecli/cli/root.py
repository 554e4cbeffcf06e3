"""The command line (typer). It parses arguments and dispatches to library functions; domain
errors become exit codes (the README's exit codes; one mapping, shakecli.cli.common.exit_code_of):
0 pass, 1 criterion failed, 2 bad input (also an output path), 3 simulation failed/unstable,
4 internal error (a bug; the traceback only with --debug).
"""
from __future__ import annotations

import sys
from typing import Optional

import typer

from shakecli.cli.common import DEBUG, ShakeCommand

app = typer.Typer(
    name="shakecli",
    help="Batch analysis and qualification reports for electro-hydraulic shaking tables.\n\n"
         "Exit codes: 0 every acceptance criterion passed (or none was set); 1 a criterion failed; "
         "2 bad input (file, syntax, unit, value, option or output path; nothing was simulated); "
         "3 a simulation failed or went unstable in a way the case did not allow; "
         "4 an internal error of shakecli (the traceback with --debug).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # help texts are plain text: "[sweep.vary]", "[dB]" are shown, not read as markup
)


def _show_usage_error(self, file=None) -> None:
    """A usage error (a missing argument, an unknown option) in one line, as every other error:
    ``shakecli: error: run: Missing argument 'CASE'. (usage: shakecli run [OPTIONS] CASE...; see
    shakecli run --help)``; a file name that starts with ``-`` is told to go after ``--``."""
    ctx = self.ctx
    cmd = ctx.command_path if ctx is not None else "shakecli"
    usage = ""
    if ctx is not None:
        pieces = " ".join(ctx.command.collect_usage_pieces(ctx))
        usage = f"usage: {cmd} {pieces}; ".replace("  ", " ")
    msg = self.format_message()
    option = getattr(self, "option_name", None)
    if option and not option.startswith("--"):  # "-dash.toml" was read as the option -d
        msg += f" (a file name that starts with '-' goes after '--': {cmd} -- -FILE)"
    names, c = [], ctx
    while c is not None and c.parent is not None:  # the subcommand's path below the root
        names.append(c.info_name or "")
        c = c.parent
    name = f"{' '.join(reversed(names))}: " if names else ""
    sys.stderr.write(f"shakecli: error: {name}{msg} ({usage}see {cmd} --help)\n")


def _one_line_usage_errors() -> None:
    """Every usage error through :func:`_show_usage_error`: typer's own click and click's."""
    import importlib

    for mod in ("typer._click.exceptions", "click.exceptions"):
        try:
            exc = importlib.import_module(mod)
        except ImportError:
            continue
        exc.UsageError.show = _show_usage_error  # type: ignore[method-assign]


_one_line_usage_errors()


def _version_cb(value: bool):
    if value:
        from shakecli import __version__

        typer.echo(f"shakecli {__version__}")
        raise typer.Exit(0)


@app.callback()
def _root(
    version: Optional[bool] = typer.Option(None, "--version", callback=_version_cb, is_eager=True,
                                           help="Print the version and exit."),
    debug: bool = typer.Option(False, "--debug", help="Print tracebacks for errors."),
):
    """shakecli: electro-hydraulic shaking table and servo valve analysis."""
    DEBUG["on"] = debug
    _check_source_date_epoch()


def _check_source_date_epoch() -> None:
    """``SOURCE_DATE_EPOCH`` (the run date of reproducible reports, docs/metrics.md "Test
    identity"): an empty value counts as unset (numpy and fontTools would crash on it); any other
    value must be a whole number of seconds, else exit 2."""
    import os

    value = os.environ.get("SOURCE_DATE_EPOCH")
    if value is None:
        return
    if not value.strip():
        os.environ.pop("SOURCE_DATE_EPOCH")
    elif not value.strip().isdigit():
        from shakecli.cli.common import fail

        fail(f"SOURCE_DATE_EPOCH: must be a whole number of seconds since 1970-01-01 UTC, got {value!r}")


from shakecli.cli import case as cli_case  # noqa: E402  (registers validate, show, keys)

cli_case.register(app)

from shakecli.cli import run as cli_run  # noqa: E402

cli_run.register(app)

from shakecli.cli.notch import notch_app  # noqa: E402

app.add_typer(notch_app, name="notch", help="Design notch filters and track a notch frequency on data.")

from shakecli.cli import analyze as cli_analyze  # noqa: E402

cli_analyze.register(app)

from shakecli.cli import sweep as cli_sweep  # noqa: E402

cli_sweep.register(app)

from shakecli.cli import valve as cli_valve  # noqa: E402

cli_valve.register(app)

from shakecli.cli import calibrate as cli_calibrate  # noqa: E402

cli_calibrate.register(app)


def _use_shake_command(typer_app: typer.Typer) -> None:
    """Every command of ``typer_app`` and of its groups (``notch``) built as
    :class:`~shakecli.cli.common.ShakeCommand`: click's metavars in ``--help``."""
    for info in typer_app.registered_commands:
        if info.cls is None or issubclass(ShakeCommand, info.cls):  # typer's default TyperCommand, not a class of its own
            info.cls = ShakeCommand
    for group in typer_app.registered_groups:
        if group.typer_instance is not None:
            _use_shake_command(group.typer_instance)


_use_shake_command(app)


def main() -> None:  # console-script entry point
    app()
