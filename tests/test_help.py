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


def test_every_bracketed_word_of_every_help_text_is_shown():
    root = typer.main.get_command(app)
    checked = 0
    for path, cmd in _commands(root):
        texts = [cmd.help or ""] + [getattr(p, "help", None) or "" for p in cmd.params]
        wanted = {m for t in texts for m in re.findall(r"\[[^\[\]\s][^\[\]]*\]", t)}
        if not wanted:
            continue
        r = runner.invoke(app, [*path, "--help"], terminal_width=200)
        assert r.exit_code == 0, (path, r.output)
        shown = " ".join(r.output.split())
        for w in wanted:
            assert " ".join(w.split()) in shown, (path, w)
            checked += 1
    assert checked >= 5  # [dB], [Hz], [sweep.vary], ... are in the help texts


def test_exit_codes_are_documented_in_the_root_help():
    r = runner.invoke(app, ["--help"], terminal_width=200)
    assert r.exit_code == 0
    for code in ("0", "1", "2", "3", "4"):
        assert re.search(rf"\b{code}\b", r.output)
