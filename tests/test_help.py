"""Every help text renders as written: bracketed units and keys ("[dB]", "[sweep.vary]") are
shown, not swallowed as rich markup, on every command and option."""
from __future__ import annotations

import re

import pytest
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


def _name_column(output: str) -> list[str]:
    """The first column of the Arguments and Options sections: ``CASE...``, ``--out DIR``."""
    names, section = [], False
    for line in output.splitlines():
        if line in ("Arguments:", "Options:"):
            section = True
        elif not line.strip():
            continue
        elif not line.startswith(" "):
            section = False
        elif section and re.match(r"^  \S", line):
            names.append(re.split(r"\s{2,}", line.strip())[0])
    return names


def test_every_command_shows_metavars_not_type_labels():
    """Click's metavars (``CASE...``, ``--out DIR``, ``--format TEXT``), not typer's type labels
    (``{cases}...``, ``cases... <list[Path]>``, ``--format <str>``), on every command."""
    root = typer.main.get_command(app)
    seen = set()
    for path, cmd in _commands(root):
        if getattr(cmd, "commands", None):
            continue  # a group: its usage is COMMAND [ARGS]...
        seen.add(path)
        r = runner.invoke(app, [*path, "--help"], terminal_width=120)
        assert r.exit_code == 0, (path, r.output)
        usage = r.output.splitlines()[0]
        assert usage.startswith("Usage: shakecli") and not re.search(r"[{}<>]", usage), (path, usage)
        names = _name_column(r.output)
        assert "--help" in names, (path, names)
        for name in names:
            assert not re.search(r"[{}<>]", name), (path, name)
    assert {("run",), ("validate",), ("show",), ("keys",), ("sweep",), ("valve",), ("notch", "design"),
            ("notch", "track"), ("analyze",), ("calibrate",)} <= seen


def test_metavars_of_the_case_commands_and_analyze():
    r = runner.invoke(app, ["validate", "--help"], terminal_width=120)
    assert r.output.splitlines()[0] == "Usage: shakecli validate [OPTIONS] CASE..."
    assert "CASE..." in _name_column(r.output)
    r = runner.invoke(app, ["run", "--help"], terminal_width=120)
    assert r.output.splitlines()[0] == "Usage: shakecli run [OPTIONS] CASE..."
    assert {"CASE...", "--out PATH", "--format TEXT", "--junit PATH", "--meta KEY=VALUE"} <= set(_name_column(r.output))
    for cmd in ("show", "sweep", "valve", "calibrate"):
        r = runner.invoke(app, [cmd, "--help"], terminal_width=120)
        assert r.output.splitlines()[0] == f"Usage: shakecli {cmd} [OPTIONS] CASE", cmd
    r = runner.invoke(app, ["sweep", "--help"], terminal_width=120)
    assert {"--vary KEY=VALUES", "--jobs N", "--out DIR"} <= set(_name_column(r.output))
    r = runner.invoke(app, ["analyze", "--help"], terminal_width=200)
    assert "--kind sine|step|frf" in _name_column(r.output)
    kind = next(ln for ln in r.output.splitlines() if ln.strip().startswith("--kind"))
    assert "Required" in kind and "sine, step or frf" in kind and "no default" in kind
    r = runner.invoke(app, ["validate"])
    assert r.exit_code == 2 and "Missing argument 'CASE'" in r.output


@pytest.mark.parametrize("args, want", [
    (["run"], "shakecli: error: run: Missing argument 'CASE'. (usage: shakecli run [OPTIONS] CASE...; see shakecli run "
              "--help)"),
    (["run", "--bogus", "x.toml"], "shakecli: error: run: No such option: --bogus"),
    (["validate", "-dash.toml"], "a file name that starts with '-' goes after '--': shakecli validate -- -FILE"),
    (["bogus"], "shakecli: error: No such command 'bogus'."),
])
def test_usage_errors_are_one_line(args, want):
    """A usage error is one line on stderr, as every other error, with the usage and the help hint."""
    import subprocess
    import sys
    from pathlib import Path

    exe = Path(sys.executable).parent / "shakecli"  # the console script, as a user types it
    p = subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and want in lines[0], p.stderr
