"""`shakecli sweep` and its peers: the files of the output folder are never written through a
symbolic link, and a Dask scheduler that is not one (an HTTP server that replies at once, a
silent peer) or that goes away mid-sweep ends the command with exit 2 in bounded time, the
journal intact, and ``--resume`` reruns the points the lost cluster cancelled (issue 20, items 1,
13, 14, 15). The simulations use the small case of tests/test_sweep.py.
"""
from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
from test_sweep import small_case_text
from typer.testing import CliRunner

from shakecli.cli import app

runner = CliRunner()
LOAD2 = ["--vary", "load=0,0.4*supply"]


@pytest.fixture(scope="module")
def wd(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("peers")
    (d / "small.toml").write_text(small_case_text())
    return d


@pytest.fixture(scope="module")
def done(wd) -> Path:
    """A finished 2-point sweep with --keep-traces (copied by the tests that plant links in it)."""
    out = wd / "done"
    res = runner.invoke(app, ["sweep", str(wd / "small.toml"), *LOAD2, "--jobs", "1", "--keep-traces", "--quiet",
                              "--out", str(out)])
    assert res.exit_code in (0, 1), res.output
    assert sorted(p.name for p in (out / "traces").iterdir()) == ["point-00000.npz", "point-00001.npz"]
    return out


def sweep(case, *args, out=None):
    return runner.invoke(app, ["sweep", str(case), *args] + (["--out", str(out)] if out is not None else []))


def refused(res, *names):
    """Exit 2, one line naming each of ``names``, no traceback; returns the line."""
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("shakecli: error: "), lines[0]
    for n in names:
        assert n in lines[0], (n, lines[0])
    assert "Traceback" not in res.output
    return lines[0]


def tree(path: Path) -> dict:
    """Every entry under ``path`` (not following links) with its bytes; a file: itself."""
    path = Path(path)
    if path.is_file():
        return {".": path.read_bytes()}
    out: dict = {}
    for p in sorted(path.rglob("*")):
        rel = str(p.relative_to(path))
        out[rel] = ("link", os.readlink(p)) if p.is_symlink() else p.read_bytes() if p.is_file() else "dir"
    return out


# ----------------------------------------------------------------------------------------------
# 1. no file of the sweep is written through a symbolic link
# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name, args", [
    ("journal.jsonl", ["--resume"]),
    ("journal.jsonl", ["--force"]),
    ("results.parquet", ["--resume"]),
    ("results.csv", ["--force"]),
    ("sweep.html", ["--resume"]),
    (".shakecli-output", ["--resume"]),
    ("traces", ["--resume", "--keep-traces"]),
    ("traces/point-00001.npz", ["--force", "--keep-traces"]),
])
def test_a_link_inside_the_folder_is_refused_and_its_target_unchanged(wd, done, tmp_path, name, args):
    out = tmp_path / "S"
    shutil.copytree(done, out, symlinks=True)
    outside = tmp_path / "outside"
    src = out / name
    if src.is_dir():
        shutil.copytree(src, outside)
        shutil.rmtree(src)
    else:
        outside.write_bytes(src.read_bytes() + b"keep me\n")  # a user's file
        src.unlink()
    src.symlink_to(outside)
    if name == "journal.jsonl":  # a point missing: --resume would run it and append
        lines = outside.read_bytes().splitlines(keepends=True)
        outside.write_bytes(b"".join(lines[:-2]) + b'{"torn')
    before, inside = tree(outside), tree(out)
    refused(sweep(wd / "small.toml", *LOAD2, "--jobs", "1", *args, out=out), f"{src}", "symbolic link")
    assert tree(outside) == before
    assert tree(out) == inside


def test_the_parent_chain_of_out_may_hold_links(wd, done, tmp_path):
    real = tmp_path / "real"
    real.mkdir()
    (tmp_path / "via").symlink_to(real)
    out = tmp_path / "via" / "S"
    res = sweep(wd / "small.toml", "--vary", "load=0", "--jobs", "1", "--quiet", out=out)
    assert res.exit_code in (0, 1), res.output
    assert (real / "S" / "results.parquet").is_file()


def test_the_writers_never_follow_a_link(tmp_path):
    from shakecli.outdir import atomic_write_nofollow
    from shakecli.sweep.journal import Journal

    outside = tmp_path / "outside"
    outside.write_bytes(b"user data\n")
    d = tmp_path / "S"
    d.mkdir()
    # a link planted at the temporary name is removed, not written through
    (d / f".results.csv.partial-{os.getpid()}").symlink_to(outside)
    atomic_write_nofollow(d / "results.csv", lambda p: Path(p).write_text("a,b\n"))
    assert (d / "results.csv").read_text() == "a,b\n" and not (d / "results.csv").is_symlink()
    assert outside.read_bytes() == b"user data\n"
    # the journal's appends refuse a link (ELOOP)
    j = Journal(d / "journal.jsonl")
    j.create({"plan_hash": "x"})
    (d / "journal.jsonl").unlink()
    (d / "journal.jsonl").symlink_to(outside)
    with pytest.raises(OSError):
        j.append({"key": "k", "row": {"point": 0, "status": "ok"}})
    j.close()
    assert outside.read_bytes() == b"user data\n"
