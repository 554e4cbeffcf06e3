"""The pint-free fast path of :func:`shakecli.case.units.to_si` gives pint's result to the bit.

Every entry of ``_FAST_UNITS`` over a spread of magnitudes, and every quoted ``"<number> <unit>"``
string of the case files, templates, docs and tests on every dimension the fast path takes it
for, is converted both ways (``_to_si(..., fast=False)`` sends it through pint) and compared
with ``==``. A unit the fast path does not know, or one of the wrong dimension, goes through pint
(with its messages); that is checked here too.
"""
from __future__ import annotations

import re

import pytest

from shakecli.case import units as U
from shakecli.errors import UnitError

from conftest import ROOT

MAGNITUDES = ("0", "1", "21", "-7", "+3", "0.5", ".25", "2.", "14.5", "0.624", "63", "1e-3", "2.86e-3", "5.41E-13",
              "3.3", "9.80665", "123456.789", "1e6", "0.1", "0.3", "0.7", "2.5e6")
_QUOTED = re.compile(r"""["']([^"'\n]{1,60})["']""")


def _corpus() -> list[str]:
    files = [*ROOT.glob("cases/*.toml"), *ROOT.glob("templates/**/*.toml"), *ROOT.glob("docs/**/*.md"),
             *ROOT.glob("tests/*.py"), *ROOT.glob("tests/data/**/*.toml"), ROOT / "README.md"]
    found = set()
    for f in files:
        for m in _QUOTED.finditer(f.read_text(encoding="utf-8", errors="replace")):
            text = m.group(1).strip()
            if any(U._fast_si(text, dim) is not None for dim in U._FAST_UNITS):
                found.add(text)
    return sorted(found)


CORPUS = _corpus()


def _pint(text: str, dim: str):
    try:
        return U._to_si(text, dim, fast=False)
    except UnitError as exc:
        return f"UnitError: {exc}"


@pytest.mark.parametrize("dim, unit", [(d, u) for d, units in U._FAST_UNITS.items() for u in units])
def test_every_fast_unit_is_pints_factor(dim, unit):
    for mag in MAGNITUDES:
        for text in (f"{mag} {unit}",) + (() if unit[0].isdigit() else (f"{mag}{unit}",)):
            assert U._fast_si(text, dim) is not None, text
            assert U.to_si(text, dim) == _pint(text, dim), text


def test_the_corpus_is_found():
    assert len(CORPUS) > 50
    assert {"21 MPa", "850 kg/m^3", "5 kHz"} <= set(CORPUS)


@pytest.mark.parametrize("text", CORPUS)
def test_case_strings_convert_as_pint_does(text):
    for dim in U.DIMENSIONS:
        if dim == "db":
            continue
        if U._fast_si(text, dim) is not None:
            assert U.to_si(text, dim) == _pint(text, dim), (text, dim)


@pytest.mark.parametrize("text, dim", [("0.5 g", "pressure"), ("2 g", "accel_sensitivity"), ("21 MPa", "length"),
                                       ("3 %", "angle_deg"), ("45 deg", "fraction"), ("5 Hz", "time"),
                                       ("628 rad/s", "frequency"), ("6000 rpm", "frequency"), ("0.5 rad", "angle_deg"),
                                       ("3000 psi", "pressure"), ("21 Mpa", "pressure"), ("05 MPa", "pressure"),
                                       ("21 N m", "rot_stiffness"), ("1e400 Pa", "pressure")])
def test_what_the_fast_path_leaves_to_pint(text, dim):
    """Units outside the table, or of another dimension, keep pint's results and messages."""
    if U._fast_si(text, dim) is None:
        try:
            got = U.to_si(text, dim)
        except UnitError as exc:
            got = f"UnitError: {exc}"
        assert got == _pint(text, dim)
    else:
        assert U.to_si(text, dim) == _pint(text, dim)


def test_wrong_dimension_message_is_pints():
    with pytest.raises(UnitError, match=r"'21 MPa' has dimension \[mass\] / \[length\] / \[time\] \*\* 2, expected length"):
        U.to_si("21 MPa", "length")
