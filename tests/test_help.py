"""Every help text renders as written: bracketed units and keys ("[dB]", "[sweep.vary]") are
shown, not swallowed as rich markup, on every command and option."""
from __future__ import annotations

import re

import typer
from typer.testing import CliRunner

from shakecli.cli import app

runner = CliRunner()


def _commands(cmd, path=()):
    yield path, cmd
    for name, sub in getattr(cmd, "commands", {}).items():
        yield from _commands(sub, path + (name,))


def _source_texts(cmd) -> list[str]:
    """Every help text the source gives a command for its own ``--help``: its help (docstring or
    ``help=``), its epilog and the help of each option and argument."""
    return [cmd.help or "", cmd.epilog or ""] + [getattr(p, "help", None) or "" for p in cmd.params]


def _squashed(text: str) -> str:
    """``text`` without whitespace: click rewraps help texts, also after a hyphen
    ("--reference-" / "column"), which must not count as a lost token."""
    return "".join(text.split())


def test_every_bracketed_word_of_every_help_text_is_shown():
    root = typer.main.get_command(app)
    checked, seen = 0, set()
    for path, cmd in _commands(root):
        seen.add(path)
        r = runner.invoke(app, [*path, "--help"], terminal_width=80)  # every command and subcommand
        assert r.exit_code == 0, (path, r.output)
        shown = _squashed(r.output)
        wanted = {m for t in _source_texts(cmd) for m in re.findall(r"\[[^\[\]\s][^\[\]]*\]", t)}
        for w in wanted:
            assert _squashed(w) in shown, (path, w)
            checked += 1
    assert {("notch", "design"), ("notch", "track"), ("analyze",), ("sweep",), ("run",), ("keys",)} <= seen
    assert checked >= 10  # [dB], [Hz], [s], [sweep.vary], [mm], ... are in the help texts


def test_exit_codes_are_documented_in_the_root_help():
    r = runner.invoke(app, ["--help"], terminal_width=200)
    assert r.exit_code == 0
    for code in ("0", "1", "2", "3", "4"):
        assert re.search(rf"\b{code}\b", r.output)
