"""The one switch between numba-compiled kernels and their pure-Python fallback.

Set ``SHAKECLI_NO_JIT=1`` in the environment before importing shakecli to run every kernel
as plain Python (slow, but needs no compiler and is what the fallback tests exercise).
Kernels are decorated with :func:`njit`: with numba enabled it returns a :class:`Kernel`,
which compiles the function with ``numba.njit(cache=True, nogil=True)`` (plus the caller's
options) on first use; otherwise it is the identity.

Lazy compilation: importing a kernel module imports neither numba nor any compiled code. The
first call of a kernel from Python, or the compilation of a kernel that calls it, imports
numba (about 0.2 s with the scipy.linalg it loads) and creates the numba dispatcher, which
compiles or loads the cached machine code for the argument types. Inside
``with interpreted():`` kernels called from Python (in this thread) run their Python function
instead, and so does every kernel those call: the plant's one-off evaluations (parameter
vector, operating points, Jacobians — a few hundred calls) use it, and ``shakecli show`` thereby
loads no numba at all. The two paths compute the same numbers (same libm, :func:`tanh` below),
to rounding.

Cache location: numba invalidates a cached function only when *its own* source file changes,
not when a kernel it calls (in another file) does, so an edited or upgraded shakecli could run
a stale compiled loop. Unless ``NUMBA_CACHE_DIR`` is set, the cache therefore lives in
``$XDG_CACHE_HOME/shakecli/numba-<hash of every kernel source file>`` (default
``~/.cache/...``; override with ``SHAKECLI_NUMBA_CACHE``): any change to any kernel source
starts a fresh cache. :data:`CACHE_DIR` is set when numba is first loaded.
"""
from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib.util
import os
import threading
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


JIT_ENABLED = (os.environ.get("SHAKECLI_NO_JIT", "0").strip().lower() not in ("1", "true", "yes")
               # numba is a hard dependency, but stay usable without it (not imported here: lazy)
               and importlib.util.find_spec("numba") is not None)
BACKEND = "numba" if JIT_ENABLED else "python"

#: the numba cache folder in use (None until numba is loaded, or if NUMBA_CACHE_DIR decides it
#: or the folder cannot be created: numba then caches beside the sources, in __pycache__)
CACHE_DIR: str | None = None

_numba = None  # the numba module, once loaded
_lock = threading.RLock()  # loading numba and creating dispatchers (re-entered while typing a caller)
_mode = threading.local()  # .interpreted: kernels called from Python run as Python (this thread)


def _load_numba():
    """Import and set up numba (cache folder, the :func:`tanh` overload) once; return it."""
    global _numba, CACHE_DIR
    with _lock:
        if _numba is None:
            import numba

            if not os.environ.get("NUMBA_CACHE_DIR"):
                try:
                    CACHE_DIR = _cache_dir()
                    os.makedirs(CACHE_DIR, exist_ok=True)
                    numba.config.CACHE_DIR = CACHE_DIR
                except OSError:  # unwritable home: numba falls back to __pycache__ beside the sources
                    CACHE_DIR = None
            _register_overloads()
            _numba = numba
    return _numba


@contextlib.contextmanager
def interpreted():
    """Run kernels called from Python in this thread (and the kernels they call) as plain
    Python within the block: for one-off evaluations, where loading numba and the compiled
    code would cost far more than the calls themselves. Compiled callers are not affected."""
    prev = getattr(_mode, "interpreted", False)
    _mode.interpreted = True
    try:
        yield
    finally:
        _mode.interpreted = prev


class Kernel:
    """A kernel function compiled by numba on first use (see the module docstring).

    Called from Python it runs the compiled code (or, inside :func:`interpreted`, the Python
    function :attr:`py_func`); compiled kernels that call it see its numba dispatcher
    (:attr:`dispatcher`), whose other attributes (``targetoptions``, ``signatures``, …) it
    passes through.
    """

    def __init__(self, fn, opts: dict):
        self._dispatcher = None
        self._opts = opts
        self.py_func = fn
        functools.update_wrapper(self, fn)

    @property
    def dispatcher(self):
        """The numba dispatcher (created, and numba imported, on first access)."""
        d = self._dispatcher
        if d is None:
            numba = _load_numba()
            with _lock:
                if self._dispatcher is None:
                    self._dispatcher = numba.njit(**self._opts)(self.py_func)
                d = self._dispatcher
        return d

    @property
    def _numba_type_(self):  # how numba types a global or module attribute that is a Kernel
        return self.dispatcher._numba_type_

    def __call__(self, *args, **kwargs):
        if getattr(_mode, "interpreted", False):
            return self.py_func(*args, **kwargs)
        return (self._dispatcher or self.dispatcher)(*args, **kwargs)

    def __getattr__(self, name):
        # only for names not found on the Kernel itself: the dispatcher's attributes
        if name.startswith("__") or name in ("_dispatcher", "_opts", "py_func"):
            raise AttributeError(name)
        return getattr(self.dispatcher, name)

    def __reduce__(self):  # pickled by reference, as the function it replaces
        return _kernel_named, (self.__module__, self.__qualname__)

    def __repr__(self) -> str:
        state = "compiled" if self._dispatcher is not None else "not yet compiled"
        return f"<shakecli kernel {self.__module__}.{self.__qualname__} ({state})>"


def _kernel_named(module: str, qualname: str):
    import importlib

    obj = importlib.import_module(module)
    for part in qualname.split("."):
        obj = getattr(obj, part)
    return obj


if JIT_ENABLED:

    def njit(fn=None, **kw):
        """numba.njit(cache=True, nogil=True) with the caller's extra options, compiled on first use."""
        opts = {"cache": True, "nogil": True}
        opts.update(kw)
        if fn is None:
            return lambda f: Kernel(f, opts)
        return Kernel(fn, opts)

else:

    def njit(fn=None, **kw):  # noqa: D401 - identity decorator
        """Identity decorator: the pure-Python fallback."""
        if fn is None:
            return lambda f: f
        return fn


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


def _register_overloads() -> None:
    """Teach numba :func:`tanh` (called by :func:`_load_numba`, before any kernel is typed)."""
    from numba import types as _types
    from numba.extending import overload as _overload

    @_overload(tanh)
    def _tanh_overload(x):
        if isinstance(x, _types.Complex):
            return lambda x: _cmath.tanh(x)
        return lambda x: _math.tanh(x)
