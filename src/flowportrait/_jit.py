"""Optional compiled kernels: numba when installed (``pip install "flowportrait[fast]"``), else pure numpy.

Functions decorated with :func:`njit` are compiled by numba the first time a
caller asks :func:`use` (numba is imported only then: a process that never
fits never pays numba's start-up, about a second or two); the compiled code is
cached on disk, so the compile cost is paid once per installation. Without
numba, or with ``FLOWPORTRAIT_NO_JIT=1`` in the environment, the callers take
their numpy path, which computes the same numbers up to the order of
floating-point summation (the kernels may reassociate sums and fuse
multiply-adds). The choice does not depend on the size of a call, so within
one installation every call of a method takes the same path: a stacked fit
equals its separate fits bit for bit.
"""

from __future__ import annotations

import importlib.util
import os
import sys
import threading

__all__ = ["njit", "use", "available"]

#: Floating-point liberties of the kernels: reassociated sums (vectorised
#: reductions) and fused multiply-adds; no assumptions about NaN or infinity.
FASTMATH = {"reassoc", "contract"}

#: False forces the numpy paths.
USE = True

_PENDING: list = []
_COMPILED: dict = {}
_STATE: dict = {}
_LOCK = threading.RLock()


class _Lazy:
    """A kernel before numba has compiled it: calling it compiles every pending kernel."""

    def __init__(self, fn, exact):
        self.py_func = fn
        self.exact = exact
        self.__name__ = fn.__name__
        self.__doc__ = fn.__doc__

    def __call__(self, *args):
        if not available():
            return self.py_func(*args)
        if id(self) not in _COMPILED:
            with _LOCK:
                _compile_pending()
        return _COMPILED[id(self)](*args)


def njit(fn=None, *, exact: bool = False):
    """Mark ``fn`` as a kernel (``numba.njit(cache=True, nogil=True, fastmath=FASTMATH)`` once numba is loaded).

    ``exact=True``: no floating-point liberties (IEEE operations in the order
    written), for kernels that must reproduce a numpy computation bit for bit.
    """
    if fn is None:
        return lambda f: njit(f, exact=exact)
    lazy = _Lazy(fn, exact)
    _PENDING.append(lazy)
    return lazy


def available() -> bool:
    """True when numba is importable (and not disabled); the first call imports it and compiles the kernels."""
    if "on" not in _STATE:
        with _LOCK:
            if "on" not in _STATE:
                _STATE["on"] = _load()
    return _STATE["on"]


def use() -> bool:
    """Whether the callers should run their kernels."""
    return USE and available()


def _load() -> bool:
    if os.environ.get("FLOWPORTRAIT_NO_JIT", "") not in ("", "0") or importlib.util.find_spec("numba") is None:
        return False
    try:
        import numba  # noqa: F401
    except Exception:  # pragma: no cover - a broken numba install: numpy it is
        return False
    _compile_pending()
    return True


def _compile_pending() -> None:
    """numba dispatchers for the kernels not yet made, put in place of the lazy ones in the package's modules."""
    import numba

    for k in _PENDING:
        if id(k) not in _COMPILED:
            _COMPILED[id(k)] = numba.njit(cache=True, nogil=True, fastmath=set() if k.exact else FASTMATH)(k.py_func)
    # every module of the package that holds a kernel (its own or imported) gets the dispatcher: the
    # kernels that call it then compile against it
    for name, mod in list(sys.modules.items()):
        if mod is None or not (name == "flowportrait" or name.startswith("flowportrait.")):
            continue
        g = vars(mod)
        for key, val in list(g.items()):
            if isinstance(val, _Lazy) and id(val) in _COMPILED:
                g[key] = _COMPILED[id(val)]
