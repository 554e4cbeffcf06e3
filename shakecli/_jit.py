"""The one switch between numba-compiled kernels and their pure-Python fallback.

Set ``SHAKECLI_NO_JIT=1`` in the environment before importing shakecli to run every kernel
as plain Python (slow, but needs no compiler and is what the fallback tests exercise).
Kernels are decorated with :func:`njit`, which is ``numba.njit(cache=True, nogil=True)``
when numba is enabled and the identity otherwise.

Cache location: numba invalidates a cached function only when *its own* source file changes,
not when a kernel it calls (in another file) does, so an edited or upgraded shakecli could run
a stale compiled loop. Unless ``NUMBA_CACHE_DIR`` is set, the cache therefore lives in
``$XDG_CACHE_HOME/shakecli/numba-<hash of every kernel source file>`` (default
``~/.cache/...``; override with ``SHAKECLI_NUMBA_CACHE``): any change to any kernel source
starts a fresh cache.
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path

#: the modules whose functions are compiled (any change to them invalidates the whole cache)
KERNEL_SOURCES = ("_jit.py", "sim/kernels.py", "notch/kernels.py", "model/valve.py", "model/cylinder.py",
                  "model/plant.py")


def kernel_source_hash() -> str:
    """SHA-256 (first 16 hex digits) over the kernel source files of this installation."""
    h = hashlib.sha256()
    root = Path(__file__).resolve().parent
    for rel in KERNEL_SOURCES:
        f = root / rel
        h.update(rel.encode())
        h.update(f.read_bytes() if f.exists() else b"")
    return h.hexdigest()[:16]


def _cache_dir() -> str:
    if os.environ.get("SHAKECLI_NUMBA_CACHE"):
        return os.environ["SHAKECLI_NUMBA_CACHE"]
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "shakecli", f"numba-{kernel_source_hash()}")

JIT_ENABLED = os.environ.get("SHAKECLI_NO_JIT", "0").strip().lower() not in ("1", "true", "yes")

if JIT_ENABLED:
    try:
        import numba as _numba
    except ImportError:  # pragma: no cover - numba is a hard dependency, but stay usable
        JIT_ENABLED = False

CACHE_DIR = None
if JIT_ENABLED and not os.environ.get("NUMBA_CACHE_DIR"):
    try:
        CACHE_DIR = _cache_dir()
        os.makedirs(CACHE_DIR, exist_ok=True)
        _numba.config.CACHE_DIR = CACHE_DIR
    except OSError:  # unwritable home: numba falls back to __pycache__ beside the sources
        CACHE_DIR = None

if JIT_ENABLED:

    def njit(fn=None, **kw):
        """numba.njit(cache=True, nogil=True) with the caller's extra options."""
        opts = {"cache": True, "nogil": True}
        opts.update(kw)
        if fn is None:
            return lambda f: _numba.njit(**opts)(f)
        return _numba.njit(**opts)(fn)

else:

    def njit(fn=None, **kw):  # noqa: D401 - identity decorator
        """Identity decorator: the pure-Python fallback."""
        if fn is None:
            return lambda f: f
        return fn


BACKEND = "numba" if JIT_ENABLED else "python"


# --------------------------------------------------------------------------------------------
# math that rounds the same on both paths and also takes complex arguments (complex-step)
# --------------------------------------------------------------------------------------------
import cmath as _cmath  # noqa: E402
import math as _math  # noqa: E402


def tanh(x):
    """``tanh`` for real (libm, as numba's) or complex (complex-step) arguments.

    ``numpy.tanh`` on a float64 scalar uses numpy's own SIMD routine, which differs from libm in
    the last bit for about a quarter of arguments; kernels call this instead, so the compiled
    and fallback paths stay bit-identical.
    """
    if isinstance(x, complex):
        return _cmath.tanh(x)
    return _math.tanh(x)


if JIT_ENABLED:
    from numba import types as _types
    from numba.extending import overload as _overload

    @_overload(tanh)
    def _tanh_overload(x):
        if isinstance(x, _types.Complex):
            return lambda x: _cmath.tanh(x)
        return lambda x: _math.tanh(x)
