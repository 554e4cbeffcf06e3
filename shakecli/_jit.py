"""The one switch between numba-compiled kernels and their pure-Python fallback.

Set ``SHAKECLI_NO_JIT=1`` in the environment before importing shakecli to run every kernel
as plain Python (slow, but needs no compiler and is what the fallback tests exercise).
Kernels are decorated with :func:`njit`, which is ``numba.njit(cache=True, nogil=True)``
when numba is enabled and the identity otherwise.
"""
from __future__ import annotations

import os

JIT_ENABLED = os.environ.get("SHAKECLI_NO_JIT", "0").strip().lower() not in ("1", "true", "yes")

if JIT_ENABLED:
    try:
        import numba as _numba
    except ImportError:  # pragma: no cover - numba is a hard dependency, but stay usable
        JIT_ENABLED = False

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
