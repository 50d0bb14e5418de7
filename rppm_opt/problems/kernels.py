"""Compiled kernels: numba's ``njit`` when it is installed, the same Python when it is not.

The few loops that cannot be vectorised (the reachability TOPP's stage recursions, the
sweeps' per-pose kernels) are written once, in plain Python on numpy arrays and scalars, and
decorated with :func:`kernel`. With the ``fast`` extra (numba) they are compiled to machine
code on first use and cached on disk (``cache=True``: in ``__pycache__`` beside this package
or numba's user cache directory), so no build step precedes the first run; without it, or
with the environment variable ``RPPM_OPT_PURE_PYTHON=1``, they run as the Python they are
written in, with the same answers (the tests run both).
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable
from pathlib import Path

__all__ = [
    "CACHE_ENV",
    "COMPILED",
    "PURE_PYTHON_ENV",
    "backend",
    "c_compiler",
    "cache_root",
    "kernel",
    "python_of",
]

#: Set to 1 to run every kernel as plain Python (numba installed or not); the generated C
#: of the move planner's node functions is off too.
PURE_PYTHON_ENV = "RPPM_OPT_PURE_PYTHON"
#: Where compiled code is kept (the fused cycles, the move planner's node functions).
CACHE_ENV = "RPPM_OPT_CACHE"


def _numba():
    if os.environ.get(PURE_PYTHON_ENV, "").strip() not in ("", "0"):
        return None
    try:
        import numba
    except ImportError:
        return None
    return numba


_NUMBA = _numba()
#: Whether :func:`kernel` compiles (numba importable and not switched off).
COMPILED = _NUMBA is not None


def backend() -> str:
    """``"numba"`` or ``"python"``: how the kernels run in this process."""
    return "numba" if COMPILED else "python"


def kernel(fn: Callable) -> Callable:
    """``fn`` compiled by numba (nopython, cached on disk), or ``fn`` itself without it."""
    if _NUMBA is None:
        return fn
    return _NUMBA.njit(cache=True, nogil=True)(fn)


def python_of(fn: Callable) -> Callable:
    """The plain-Python function behind a :func:`kernel` (``fn`` itself when not compiled)."""
    return getattr(fn, "py_func", fn)


def cache_root() -> Path:
    """The compiled-code cache: ``$RPPM_OPT_CACHE``, else ``$XDG_CACHE_HOME/rppm_opt`` or
    ``~/.cache/rppm_opt``."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "rppm_opt"


def c_compiler() -> str | None:
    """The C compiler: ``$CC``, else gcc, cc or clang on the path; None without one."""
    cc = os.environ.get("CC")
    if cc:
        return shutil.which(cc)
    for name in ("gcc", "cc", "clang"):
        path = shutil.which(name)
        if path:
            return path
    return None
