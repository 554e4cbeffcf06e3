"""The tests exercise the installed package, not the checkout: CI (.ci/run) installs the project
non-editable and runs ``.venv/bin/pytest`` (not ``python -m pytest``, which puts the working
folder on sys.path), so a file missing from the wheel — a template, say — fails here and not
first on a user's machine. With an editable install (a developer's .venv) the package is the
checkout by design, and the first test is skipped."""
from __future__ import annotations

import importlib.metadata
import importlib.resources
import json
import tomllib
from pathlib import Path

import pytest

import shakecli

ROOT = Path(__file__).resolve().parent.parent  #: the checkout
TEMPLATE_FILES = ("report.html.j2", "header.html.j2", "macros.html.j2", "index.html.j2", "report.css",
                  "sweep.html.j2", "sweep_header.html.j2")


def _installed():
    """The installed distribution of shakecli (pip's, with a RECORD; not the checkout's
    shakecli.egg-info, which importlib.metadata also finds when the checkout is on sys.path)."""
    for dist in importlib.metadata.distributions(name="shakecli"):
        if dist.read_text("RECORD") is not None:
            return dist
    return None


def _editable() -> bool:
    dist = _installed()
    text = None if dist is None else dist.read_text("direct_url.json")
    return bool(text) and bool(json.loads(text).get("dir_info", {}).get("editable", False))


def test_shakecli_is_imported_from_the_installed_package():
    where = Path(shakecli.__file__).resolve()
    if where.parent != ROOT / "shakecli":  # e.g. ROOT/.venv/lib/python3.11/site-packages/shakecli
        return
    if _editable():
        pytest.skip(f"editable install: shakecli is the checkout ({where.parent}) by design")
    pytest.fail(f"shakecli was imported from the checkout ({where}), not from the installed package: the "
                "checkout is on sys.path (run .venv/bin/pytest, not python -m pytest), or shakecli is not installed")


def test_the_templates_ship_as_package_data():
    folder = importlib.resources.files("shakecli.templates")
    for name in TEMPLATE_FILES:
        text = folder.joinpath(name).read_text(encoding="utf-8")
        assert text.strip(), name
    from shakecli.report import render

    loaded = render.environment().get_template("report.html.j2")  # through the packaged loader
    assert loaded.filename == str(folder.joinpath("report.html.j2"))
    if not _editable():
        # the installed files are those of the distribution (its RECORD), not of a stray folder
        dist = _installed()
        assert dist is not None, "shakecli is not installed"
        shipped = {str(f) for f in dist.files or ()}
        for name in TEMPLATE_FILES:
            assert f"shakecli/templates/{name}" in shipped, name


def test_every_package_of_the_checkout_is_listed_in_pyproject():
    """The packages are listed in pyproject.toml (the package-dir mapping of shakecli.templates
    rules out automatic discovery): a new folder of shakecli/ must be added there."""
    conf = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(conf["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "shakecli").rglob("__init__.py")}
    assert found - listed == set(), "add these to [tool.setuptools] packages in pyproject.toml"
    assert conf["package-dir"] == {"shakecli.templates": "templates"}
    assert listed - found == {"shakecli.templates"}
    on_disk = {p.name for p in (ROOT / "templates").iterdir() if p.is_file()}
    assert set(TEMPLATE_FILES) <= on_disk
