"""Generated C for the fused cycle: generate, compile, cache on disk, load.

:func:`load` turns CasADi functions (the fused cycle of :mod:`rppm_opt.runtime.cycle.fused`)
into C (``casadi.CodeGenerator``), compiles it to a shared library with the system's C
compiler and loads it back (``casadi.external``): the same function, evaluated by compiled
code rather than CasADi's virtual machine. The library is cached on disk under a key made
of the CasADi version and the functions' serialised graphs (so every constant of the robot,
the controller and its gains is part of it), in ``$RPPM_OPT_CACHE`` or the user cache
directory (``$XDG_CACHE_HOME/rppm_opt`` or ``~/.cache/rppm_opt``). Without a C compiler
:func:`load` returns None and the loop evaluates in-process.

:func:`write_harness` writes a stand-alone C program (the generated cycle, a ``main.c``
that times it with ``clock_gettime`` and a Makefile) that runs the cycle without Python:
the path to a hard real-time target.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

__all__ = ["cache_dir", "compiler", "generate", "load", "write_harness"]

_HERE = Path(__file__).resolve().parent / "c"
_CFLAGS = ("-O2", "-fPIC", "-shared")


def cache_dir() -> Path:
    """Where compiled cycles are kept: ``$RPPM_OPT_CACHE``, else the user cache directory."""
    env = os.environ.get("RPPM_OPT_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "rppm_opt" / "cycles"


def compiler() -> str | None:
    """The C compiler: ``$CC``, else gcc, cc or clang on the path; None without one."""
    cc = os.environ.get("CC")
    if cc:
        return shutil.which(cc)
    for name in ("gcc", "cc", "clang"):
        path = shutil.which(name)
        if path:
            return path
    return None


def key(functions: list[ca.Function]) -> str:
    """Cache key: the CasADi version and every function's serialised graph."""
    h = hashlib.sha256(ca.__version__.encode())
    for f in functions:
        h.update(f.name().encode())
        h.update(f.serialize().encode())
    return h.hexdigest()[:20]


def generate(functions: list[ca.Function], directory: Path, name: str) -> Path:
    """Write ``<name>.c`` and ``<name>.h`` for ``functions`` into ``directory``."""
    directory.mkdir(parents=True, exist_ok=True)
    cg = ca.CodeGenerator(f"{name}.c", {"with_header": True})
    for f in functions:
        cg.add(f)
    cg.generate(str(directory) + os.sep)
    return directory / f"{name}.c"


def load(functions: list[ca.Function]) -> list[ca.Function] | None:
    """The functions compiled to C and loaded back (cached); None without a C compiler.

    A failed compilation also gives None (the caller evaluates in-process); a cached
    library is loaded without any compiler.
    """
    digest = key(functions)
    name = f"{functions[0].name()}_{digest}"
    folder = cache_dir() / name
    lib = folder / f"{name}.so"
    if not lib.exists():
        cc = compiler()
        if cc is None:
            return None
        try:
            folder.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=folder) as tmp:
                src = generate(functions, Path(tmp), name)
                out = Path(tmp) / lib.name
                subprocess.run(
                    [cc, *_CFLAGS, str(src), "-o", str(out), "-lm"],
                    check=True, capture_output=True, timeout=300,
                )  # fmt: skip
                os.replace(out, lib)  # atomic: a concurrent run sees all or nothing
        except (OSError, subprocess.SubprocessError):
            return None
    return [ca.external(f.name(), str(lib)) for f in functions]


def _c_double(x: float) -> str:
    """``x`` as a C double literal (an unset bound is infinite, a missing value NaN)."""
    x = float(x)
    if np.isnan(x):
        return "NAN"
    if np.isinf(x):
        return "INFINITY" if x > 0 else "-INFINITY"
    return repr(x)


def write_harness(
    function: ca.Function, inputs: dict[str, np.ndarray], directory: Path | str
) -> Path:
    """A C program that evaluates ``function`` on ``inputs`` repeatedly and times it.

    Writes into ``directory``: the generated ``cycle.c``/``cycle.h``, ``inputs.h`` (the
    input values, e.g. one recorded cycle), ``main.c`` and a ``Makefile``. ``make run``
    builds ``cycle_harness`` and runs it: it prints every output of one evaluation, then
    the p50, p99, p99.9 and max of the evaluation time over the cycles asked for
    (``./cycle_harness [cycles]``, 100000 by default).

    Returns:
        The directory.
    """
    out = Path(directory)
    generate([function], out, "cycle")
    lines = [
        "/* Input values of one cycle, written by rppm_opt.runtime.cycle.codegen.write_harness. */",
        "#include <math.h>",
        f'#define CYCLE_NAME "{function.name()}"',
        f"#define CYCLE_FN {function.name()}",
        f"#define CYCLE_N_IN {function.n_in()}",
        f"#define CYCLE_N_OUT {function.n_out()}",
    ]
    for k in range(function.n_in()):
        v = np.asarray(inputs[function.name_in(k)], dtype=float).ravel()
        vals = ", ".join(_c_double(x) for x in v) or "0.0"
        lines.append(f"static const double cycle_in_{k}[] = {{{vals}}};")
    lines.append(
        "static const double *cycle_inputs[CYCLE_N_IN] = {"
        + ", ".join(f"cycle_in_{k}" for k in range(function.n_in()))
        + "};"
    )
    names = ", ".join(f'"{function.name_out(k)}"' for k in range(function.n_out()))
    lines.append(f"static const char *cycle_output_names[CYCLE_N_OUT] = {{{names}}};")
    (out / "inputs.h").write_text("\n".join(lines) + "\n")
    shutil.copy(_HERE / "main.c", out / "main.c")
    shutil.copy(_HERE / "Makefile", out / "Makefile")
    return out
