"""The command line: typer commands only (parse, call the library, map errors to exit codes).

The root app is :mod:`shakecli.cli.root` (named so that ``shakecli.cli.app`` stays the Typer
object); one module per command group beside it, and :mod:`shakecli.cli.common` for what they
share. Nothing outside this package imports it (tests/test_imports.py).
"""
from shakecli.cli.root import app, main

__all__ = ["app", "main"]
