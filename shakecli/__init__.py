"""shakecli: batch analysis and qualification reports for electro-hydraulic shaking tables.

Public API (see README):

- :func:`shakecli.case.load_case` -- TOML case file -> frozen dataclasses of SI floats.
"""
from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("shakecli")
except PackageNotFoundError:  # pragma: no cover - running from a bare checkout
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
