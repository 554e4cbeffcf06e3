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
