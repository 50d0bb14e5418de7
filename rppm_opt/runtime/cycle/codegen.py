"""Generated C for the fused cycle: generate, compile, cache on disk, load.

:func:`load` turns CasADi functions (the fused cycle of :mod:`rppm_opt.runtime.cycle.fused`)
into C (``casadi.CodeGenerator``), compiles it to a shared library with the system's C
compiler and loads it back (``casadi.external``): the same function, evaluated by compiled
code rather than CasADi's virtual machine. The library is cached on disk under a key made
of the CasADi version and the functions' serialised graphs (so every constant of the robot,
the controller and its gains is part of it), in ``$RPPM_OPT_CACHE`` or the user cache
directory (``$XDG_CACHE_HOME/rppm_opt`` or ``~/.cache/rppm_opt``). Without a C compiler
:func:`load` gives no functions and the loop evaluates in-process.

Nothing at the cache path is trusted: beside each library a manifest (written after the
library, both atomically) holds its key, size and SHA-256, and :func:`load` checks all three
before the library is opened, so a truncated, empty or foreign file (a library built for
other gains, copied under this key) is never loaded. Once loaded, the library's functions
are evaluated once against the in-process ones on the same inputs. A library that fails
either check is rebuilt (or, without a compiler, bypassed for the in-process evaluation),
and the reason is returned as a warning (:class:`Loaded`) and issued as a
:class:`CycleCacheWarning`. The loop calls this before the machine is activated.

:func:`write_harness` writes a stand-alone C program (the generated cycle, a ``main.c``
that times it with ``clock_gettime`` and a Makefile) that runs the cycle without Python:
the path to a hard real-time target.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path
from typing import NamedTuple

import casadi as ca
import numpy as np

from rppm_opt.problems.kernels import CACHE_ENV, c_compiler, cache_root
from rppm_opt.runtime.log import write_atomically

__all__ = [
    "CycleCacheWarning",
    "Loaded",
    "cache_dir",
    "compiler",
    "generate",
    "load",
    "write_harness",
]

_HERE = Path(__file__).resolve().parent / "c"
_CFLAGS = ("-O2", "-fPIC", "-shared")


def cache_dir() -> Path:
    """Where compiled cycles are kept: ``$RPPM_OPT_CACHE``, else ``cycles`` in the user
    cache directory (:func:`rppm_opt.problems.kernels.cache_root`)."""
    root = cache_root()
    return root if os.environ.get(CACHE_ENV) else root / "cycles"


#: The C compiler: ``$CC``, else gcc, cc or clang on the path; None without one.
compiler = c_compiler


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


class CycleCacheWarning(RuntimeWarning):
    """A cached cycle library did not check out and was rebuilt or bypassed."""


class Loaded(NamedTuple):
    """What :func:`load` gives: the compiled functions (None: evaluate in-process) and the
    warnings met on the way (a library rebuilt or bypassed, and why)."""

    functions: list[ca.Function] | None
    warnings: list[str]


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _manifest(lib: Path, digest: str) -> bytes:
    """The manifest that vouches for ``lib`` as the library of ``digest``."""
    info = {"key": digest, "size": lib.stat().st_size, "sha256": _sha256(lib),
            "casadi": ca.__version__}  # fmt: skip
    return json.dumps(info).encode()


_NO_MANIFEST = "it has no manifest"


def _manifest_problem(lib: Path, manifest: Path, digest: str) -> str | None:
    """Why the library at ``lib`` is not the one built for ``digest`` (None: it is)."""
    if not manifest.exists():
        return _NO_MANIFEST
    try:
        info = json.loads(manifest.read_text())
    except (OSError, ValueError):
        return "its manifest cannot be read"
    if not isinstance(info, dict) or info.get("key") != digest:
        return f"its manifest is for key {info.get('key') if isinstance(info, dict) else info!r}"
    size = lib.stat().st_size
    if size != info.get("size"):
        return f"it has {size} bytes, its manifest {info.get('size')!r}"
    if _sha256(lib) != info.get("sha256"):
        return "its SHA-256 differs from its manifest's"
    return None


def _build(functions: list[ca.Function], folder: Path, name: str, digest: str) -> str | None:
    """Compile ``functions`` into ``folder``; the reason when it cannot (None: built)."""
    cc = compiler()
    if cc is None:
        return "no C compiler"
    lib, manifest = folder / f"{name}.so", folder / f"{name}.json"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=folder) as tmp:
            src = generate(functions, Path(tmp), name)
            out = Path(tmp) / lib.name
            subprocess.run(
                [cc, *_CFLAGS, str(src), "-o", str(out), "-lm"],
                check=True, capture_output=True, timeout=300,
            )  # fmt: skip
            with out.open("rb") as f:
                os.fsync(f.fileno())
            manifest_bytes = _manifest(out, digest)
            manifest.unlink(missing_ok=True)  # no manifest ever vouches for a half-replaced file
            os.replace(out, lib)  # atomic: a concurrent run sees all or nothing
            write_atomically(manifest, lambda f: f.write(manifest_bytes))
    except (OSError, subprocess.SubprocessError) as exc:
        return f"compiling failed ({type(exc).__name__}: {exc})"
    return None


def _same_answers(functions: list[ca.Function], loaded: list[ca.Function]) -> str | None:
    """Evaluate each loaded function against its in-process original on one set of inputs
    (seeded); the first difference found, or None."""
    rng = np.random.default_rng(0)
    for f, g in zip(functions, loaded, strict=True):
        if g.n_in() != f.n_in() or g.n_out() != f.n_out():
            return f"{g.name()} has {g.n_in()} inputs and {g.n_out()} outputs"
        args = [ca.DM(0.1 * rng.standard_normal(f.size_in(i))) for i in range(f.n_in())]
        for k, (a, b) in enumerate(zip(f.call(args), g.call(args), strict=True)):
            a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
            if a.shape != b.shape or not np.allclose(a, b, rtol=1e-9, atol=1e-9, equal_nan=True):
                return f"output {f.name_out(k)!r} of {f.name()} differs from the in-process one"
    return None


_CHILD_CHECK = """
import sys, casadi as ca
from rppm_opt.runtime.cycle.codegen import _same_answers
lib, originals = sys.argv[1], sys.argv[2:]
functions = [ca.Function.load(path) for path in originals]
loaded = [ca.external(f.name(), lib) for f in functions]
problem = _same_answers(functions, loaded)
sys.exit(0 if problem is None else problem)
"""


def _check_in_child(functions: list[ca.Function], lib: Path) -> str | None:
    """Open ``lib`` and compare its answers in a child process, so that a corrupt library
    can only kill the child; why it failed, or None."""
    with tempfile.TemporaryDirectory() as tmp:
        paths = []
        for k, f in enumerate(functions):
            path = Path(tmp) / f"f{k}.casadi"
            f.save(str(path))
            paths.append(str(path))
        try:
            done = subprocess.run(
                [sys.executable, "-c", _CHILD_CHECK, str(lib), *paths],
                capture_output=True, text=True, timeout=120,
            )  # fmt: skip
        except (OSError, subprocess.SubprocessError) as exc:
            return f"the check could not run ({type(exc).__name__}: {exc})"
    if done.returncode == 0:
        return None
    if done.returncode < 0:
        return f"opening it killed a child process (signal {-done.returncode})"
    return (done.stderr.strip().splitlines() or ["its check failed"])[-1]


def load(functions: list[ca.Function]) -> Loaded:
    """The functions compiled to C and loaded back (cached, verified).

    A cached library is opened only when its manifest's key, size and SHA-256 match; a
    library without a manifest (written before manifests existed) is first opened and
    compared in a child process, and kept (its manifest written) when it answers as the
    in-process functions do. Anything else is rebuilt. A library is used only when its
    functions answer as the in-process ones do; otherwise, or without a compiler to rebuild
    it, the functions are evaluated in-process. Every such event is a warning in the
    result (and a :class:`CycleCacheWarning`).
    """
    digest = key(functions)
    name = f"{functions[0].name()}_{digest}"
    folder = cache_dir() / name
    lib, manifest = folder / f"{name}.so", folder / f"{name}.json"
    notes: list[str] = []

    def done(loaded: list[ca.Function] | None, reason: str | None = None) -> Loaded:
        if reason is not None and (notes or reason != "no C compiler"):
            notes.append(f"compiled cycle {name}: {reason}; evaluating in-process")
        for note in notes:
            warnings.warn(note, CycleCacheWarning, stacklevel=3)
        return Loaded(loaded, notes)

    def discard() -> None:
        for path in (manifest, lib):
            path.unlink(missing_ok=True)

    if lib.exists():
        problem = _manifest_problem(lib, manifest, digest)
        if problem == _NO_MANIFEST:
            child = _check_in_child(functions, lib)
            if child is None:  # a library of this key from before manifests: keep it
                manifest_bytes = _manifest(lib, digest)
                write_atomically(manifest, lambda f: f.write(manifest_bytes))
                problem = None
            else:
                problem = f"{problem}, and {child}"
        if problem is not None:
            notes.append(f"cached library {lib} not used: {problem}; rebuilding it")
            discard()
    if not lib.exists():
        reason = _build(functions, folder, name, digest)
        if reason is not None:
            return done(None, reason)
    loaded = [ca.external(f.name(), str(lib)) for f in functions]
    problem = _same_answers(functions, loaded)
    if problem is not None:
        discard()  # the next run builds it afresh
        return done(None, f"the library does not answer as the in-process cycle ({problem})")
    return done(loaded)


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
