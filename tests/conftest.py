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
