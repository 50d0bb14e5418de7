"""The packaging follows the layout: the core installs and runs without the extras.

The core (models, problems, planning) needs only its numerical dependencies; each optional
dependency comes with an extra of pyproject.toml, and a module that misses one raises
:class:`~rppm_opt.errors.MissingExtraError` naming it. The environment without the extras is
a subprocess whose import system refuses every optional module (a ``sys.meta_path`` finder
installed before anything else is imported).
"""

from __future__ import annotations

import ast
import json
import re
import subprocess
import sys
import tomllib
from importlib import metadata
from pathlib import Path

import pytest

import rppm_opt as ro
from rppm_opt.planning import Path as MotionPath
from rppm_opt.planning import plan_path
from rppm_opt.problems import capacity_lp

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "rppm_opt"
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())

#: The core's dependencies: CasADi, NumPy, SciPy and the LP/QP solvers, nothing else.
CORE = {"casadi", "numpy", "scipy", "osqp", "qpsolvers", "clarabel", "daqp", "highspy"}

#: Every optional module: what the extras bring.
OPTIONAL = ("mujoco", "matplotlib", "typer", "rich", "pandas", "pyarrow", "xarray", "h5netcdf",
            "h5py", "can", "canopen", "dask", "distributed", "toppra", "cmaes")  # fmt: skip

BLOCK = f"""
import sys

BLOCKED = {set(OPTIONAL)!r}


class Block:
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {{name!r}} (blocked)", name=name)
        return None


sys.meta_path.insert(0, Block())
for name in BLOCKED:
    try:
        __import__(name)
    except ImportError:
        continue
    raise SystemExit(f"the block let {{name}} through")
"""

#: The pose and the path of the tiny case (the 6-bar, a 3 cm line).
POSE = (0.25, 0.18, -0.2617993877991494)
LINE = ((0.28, 0.22, 0.0), (0.31, 0.22, 0.0))

CORE_RUN = f"""
import json
import sys

import rppm_opt, rppm_opt.models, rppm_opt.problems, rppm_opt.planning
from rppm_opt.planning import Path, plan_path

robot = rppm_opt.RPPM.thesis()
A = robot.wrench_matrix(rppm_opt.Pose(*{POSE!r}))
cap = rppm_opt.capacity(A, 4.2, (1.0, 0.0, 0.0))
six = rppm_opt.RPPM.preset("6bar")
plan = plan_path(six, Path.line(*{LINE!r}), grid=20)
loaded = sorted(m for m in sys.modules if m.partition(".")[0] in BLOCKED)
print(json.dumps({{"capacity": cap, "duration": plan.duration, "ok": plan.ok,
                  "checked": plan.check.ok, "loaded": loaded}}))
"""


#: Import ``module`` (after the runtime, which needs no extra) and report the extra named.
TRY_IMPORT = """
import rppm_opt.runtime
from rppm_opt.errors import MissingExtraError
try:
    import {module}
except MissingExtraError as exc:
    assert isinstance(exc, ImportError)
    print(exc.extra)
    print(exc)
else:
    raise SystemExit("imported without its extra")
"""


def _python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True)  # fmt: skip


def _name(requirement: str) -> str:
    """The distribution name of a requirement string, normalised (PEP 503)."""
    name = re.match(r"[A-Za-z0-9][A-Za-z0-9._-]*", requirement).group(0)
    return re.sub(r"[-_.]+", "-", name).lower()


def _closure(extra: str) -> set[str]:
    """The distributions an extra installs, its extras of rppm_opt followed."""
    out: set[str] = set()
    todo, seen = [extra], set()
    extras = PYPROJECT["project"]["optional-dependencies"]
    while todo:
        e = todo.pop()
        if e in seen:
            continue
        seen.add(e)
        for req in extras[e]:
            if _name(req) == "rppm-opt":
                todo.extend(re.search(r"\[(.*)\]", req).group(1).split(","))
            else:
                out.add(_name(req))
    return out


def test_core_dependencies_are_the_numerical_set():
    """pyproject's dependencies are CasADi, NumPy, SciPy and the solvers, nothing more."""
    assert {_name(r) for r in PYPROJECT["project"]["dependencies"]} == CORE


def test_every_optional_module_is_in_an_extra_and_all_has_them_all():
    """Each optional module's distribution is in some extra; ``all`` brings every extra's."""
    extras = PYPROJECT["project"]["optional-dependencies"]
    everything = set().union(*(_closure(e) for e in extras if e != "dev"))
    assert _closure("all") == everything
    assert _closure("all") <= _closure("dev")
    dists = metadata.packages_distributions()
    for module in OPTIONAL:
        names = {_name(d) for d in dists[module]}
        assert names & _closure("dev"), f"{module} ({names}) is in no extra"
        if module != "toppra":  # the peer of the tests, a development tool
            assert names & _closure("all"), f"{module} ({names}) is not in 'all'"


def test_core_runs_without_the_extras():
    """The core imports and answers a capacity and a plan with every optional module blocked,
    and its answers are those of the full environment and of independent checks."""
    out = _python(BLOCK + CORE_RUN)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["loaded"] == []
    A = ro.RPPM.thesis().wrench_matrix(ro.Pose(*POSE))
    assert got["capacity"] == pytest.approx(capacity_lp(A, 4.2, (1.0, 0.0, 0.0)), rel=1e-7)
    assert got["capacity"] == ro.capacity(A, 4.2, (1.0, 0.0, 0.0))
    assert got["ok"] and got["checked"]
    plan = plan_path(ro.RPPM.preset("6bar"), MotionPath.line(*LINE), grid=20)
    assert got["duration"] == pytest.approx(plan.duration, rel=1e-9)


@pytest.mark.parametrize(
    ("module", "extra"),
    [
        ("rppm_opt.runtime.machines.sim", "sim"),
        ("rppm_opt.runtime.machines.canopen", "bus"),
        ("rppm_opt.studies.sweeps", "studies"),
        ("rppm_opt.figures.run", "figures"),
        ("rppm_opt.cli", "cli"),
    ],
)
def test_a_module_without_its_extra_names_it(module, extra):
    """Importing a module whose optional dependency is missing raises MissingExtraError
    (an ImportError) with the extra and the pip command."""
    out = _python(BLOCK + TRY_IMPORT.format(module=module))
    assert out.returncode == 0, out.stderr
    named, message = out.stdout.strip().splitlines()[-2:]
    assert named == extra
    assert f'pip install "rppm_opt[{extra}]"' in message


def _is_missing_extra_of(node: ast.AST) -> bool:
    """``MissingExtraError.of(...)``."""
    return (
        isinstance(node, ast.Call)
        and isinstance(node.func, ast.Attribute)
        and node.func.attr == "of"
        and getattr(node.func.value, "id", None) == "MissingExtraError"
    )


def _imported(body: list[ast.stmt]) -> set[str]:
    """The top-level modules the import statements of ``body`` name."""
    out = set()
    for stmt in body:
        if isinstance(stmt, ast.Import):
            out |= {a.name.partition(".")[0] for a in stmt.names}
        elif isinstance(stmt, ast.ImportFrom) and stmt.module:
            out.add(stmt.module.partition(".")[0])
    return out


def _extra_sites() -> list[tuple[str, int, str, set[str]]]:
    """Every ``require(module, extra, ...)`` and ``try: import ... except ImportError:
    raise MissingExtraError.of(exc, extra, ...)`` in the package (rppm_opt.errors, which
    defines them, aside): (file, line, extra, the top-level modules it stands for)."""
    sites = []
    for file in sorted(PACKAGE.rglob("*.py")):
        if file.name == "errors.py" and file.parent == PACKAGE:
            continue
        rel = str(file.relative_to(ROOT))
        for node in ast.walk(ast.parse(file.read_text())):
            if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "require":
                module, extra = (ast.literal_eval(a) for a in node.args[:2])
                sites.append((rel, node.lineno, extra, {module.partition(".")[0]}))
            elif isinstance(node, ast.Try):
                for call in (c for h in node.handlers for c in ast.walk(h)):
                    if _is_missing_extra_of(call):
                        extra = ast.literal_eval(call.args[1])
                        sites.append((rel, call.lineno, extra, _imported(node.body)))
    return sites


def test_each_missing_extra_message_names_the_extra_that_brings_it():
    """The extra named where an optional module is imported exists and installs that module."""
    sites = _extra_sites()
    assert len(sites) >= 10  # the scan sees the import sites
    extras = PYPROJECT["project"]["optional-dependencies"]
    dists = metadata.packages_distributions()
    for file, line, extra, modules in sites:
        assert extra in extras, f"{file}:{line}: no extra {extra!r}"
        for module in modules:
            names = {_name(d) for d in dists[module]}
            assert names & _closure(extra), f"{file}:{line}: [{extra}] does not bring {module}"


def test_readme_commands_install_what_they_need():
    """The README's demo command installs every extra; its test command is .ci/run's, to
    the character, and installs the dev extra."""
    readme = (ROOT / "README.md").read_text()
    commands = [line for line in readme.splitlines() if line.startswith("python3 -m venv")]
    demo = next(c for c in commands if c.endswith("rppm-opt demo"))
    tests = next(c for c in commands if c.endswith("-m pytest"))
    assert '-e ".[all]"' in demo
    assert '-e ".[dev]"' in tests
    ci = (ROOT / ".ci" / "run").read_text().strip().splitlines()[-1]
    assert ci == tests
