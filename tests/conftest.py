"""Shared fixtures.

Kernel tests (marked ``kernel``) run twice: once here with numba, and once more in a
subprocess with ``SHAKECLI_NO_JIT=1`` (see ``tests/test_fallback.py``), so the compiled kernels
and their pure-Python fallback pass the same assertions.
"""
from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
CASES = ROOT / "cases"
DATA = Path(__file__).resolve().parent / "data"


def pytest_configure(config):
    config.addinivalue_line("markers", "kernel: exercises a compiled kernel; rerun on the pure-Python fallback")


@pytest.fixture
def paper_case_path() -> Path:
    return CASES / "paper-14mpa.toml"


def shipped_case_with(name: str = "paper-14mpa.toml", /, **values):
    """The shipped case ``cases/<name>`` with ``{"dotted.key": value}`` set (values as in a case
    file: ``"28 MPa"``, ``0.5``, a whole table or array of tables), through
    :meth:`shakecli.case.case.Case.with_values`: the file is loaded, the keys set (a missing table
    is created, a given table replaced whole) and everything re-resolved. The one helper of the
    tests that change keys of a shipped case."""
    from shakecli.case.case import load_case

    case = load_case(CASES / name)
    return case.with_values(values) if values else case
