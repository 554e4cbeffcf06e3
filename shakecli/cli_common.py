"""Shared helpers for the typer edge: error -> exit-code mapping, stderr console, JSON out."""
from __future__ import annotations

import functools
import json
import math
import sys
import traceback

import typer
from rich.console import Console

from shakecli.errors import ShakeError, ShakeInputError

#: Human output goes to stderr; ``--json`` output goes to stdout and nothing else does.
err_console = Console(stderr=True, highlight=False, soft_wrap=True)

DEBUG = {"on": False}


def fail(message: str, code: int = 2) -> None:
    """Print a one-line error to stderr and exit with ``code``."""
    typer.echo(f"shakecli: error: {message}", err=True)
    raise typer.Exit(code)


def guarded(fn):
    """Decorator for typer commands: map domain errors to exit codes, never a traceback.

    :class:`ShakeInputError` -> 2, :class:`SimulationError` -> 3. Unexpected exceptions print a
    one-line message and exit 3 (a traceback only with ``--debug``).
    """

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except typer.Exit:
            raise
        except ShakeInputError as exc:
            if DEBUG["on"]:
                traceback.print_exc()
            for line in str(exc).splitlines() or [exc.__class__.__name__]:
                typer.echo(f"shakecli: error: {line}", err=True)
            raise typer.Exit(2) from None
        except ShakeError as exc:
            if DEBUG["on"]:
                traceback.print_exc()
            typer.echo(f"shakecli: error: {exc}", err=True)
            raise typer.Exit(exc.exit_code) from None
        except KeyboardInterrupt:
            typer.echo("shakecli: interrupted", err=True)
            raise typer.Exit(130) from None
        except Exception as exc:  # noqa: BLE001 - the edge must not leak tracebacks
            if DEBUG["on"]:
                traceback.print_exc()
            typer.echo(f"shakecli: error: internal error: {exc.__class__.__name__}: {exc} (rerun with --debug)", err=True)
            raise typer.Exit(3) from None

    return wrapper


def _clean(obj):
    """Make an object JSON-safe: NaN/inf -> None, numpy scalars -> Python."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if hasattr(obj, "item") and not isinstance(obj, (str, bytes)):
        try:
            obj = obj.item()
        except (ValueError, AttributeError):
            pass
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def dumps(obj) -> str:
    """Deterministic JSON (sorted keys kept as given, NaN -> null)."""
    return json.dumps(_clean(obj), indent=2, allow_nan=False)


def print_json(obj) -> None:
    sys.stdout.write(dumps(obj) + "\n")
    sys.stdout.flush()
