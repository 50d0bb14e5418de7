"""The command line lives in rppm_opt/cli/; the library prints nothing."""

from __future__ import annotations

import ast
from pathlib import Path

import rppm_opt

PACKAGE = Path(rppm_opt.__file__).resolve().parent
PRESENTATION = {"rich", "typer", "tqdm", "click"}


def _library_modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        if PACKAGE / "cli" not in path.parents:
            yield path, ast.parse(path.read_text(), filename=str(path))


def test_no_library_module_imports_presentation_packages():
    """No module outside rppm_opt/cli/ imports rich, typer, tqdm or click (AST scan)."""
    offenders = []
    for path, tree in _library_modules():
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            offenders += [
                f"{path.relative_to(PACKAGE)}:{node.lineno} {n}"
                for n in names
                if n.split(".")[0] in PRESENTATION or n.startswith("rppm_opt.cli")
            ]
    assert offenders == []


def test_no_library_module_prints():
    """No module outside rppm_opt/cli/ calls print() or writes to sys.stdout/stderr (AST
    scan; silencing a C library's banner, as the solver back-ends do, is not printing)."""
    offenders = []
    for path, tree in _library_modules():
        for node in ast.walk(tree):
            if not isinstance(node, ast.Call):
                continue
            f = node.func
            if isinstance(f, ast.Name) and f.id == "print":
                offenders.append(f"{path.relative_to(PACKAGE)}:{node.lineno} print")
            if (
                isinstance(f, ast.Attribute)
                and f.attr in ("write", "writelines")
                and isinstance(f.value, ast.Attribute)
                and f.value.attr in ("stdout", "stderr")
                and isinstance(f.value.value, ast.Name)
                and f.value.value.id == "sys"
            ):
                offenders.append(f"{path.relative_to(PACKAGE)}:{node.lineno} sys.{f.value.attr}")
    assert offenders == []


def test_every_command_module_registers_its_command():
    """Each public module of rppm_opt/cli/ adds a command of its own name to the app."""
    from rppm_opt.cli import app

    names = {c.name or c.callback.__name__ for c in app.registered_commands}
    modules = {p.stem for p in (PACKAGE / "cli").glob("*.py") if not p.stem.startswith("_")}
    assert modules <= names
    assert {"demo", "presets", "capability", "distribute", "sweep", "bench", "run"} <= names


def test_importing_every_cli_module_runs_no_command(monkeypatch):
    """Importing each cli module (as autodoc does) parses no argv and runs nothing."""
    import importlib
    import sys

    monkeypatch.setattr(sys, "argv", ["sphinx-build", "-W", "--bogus"])
    for path in sorted((PACKAGE / "cli").glob("*.py")):
        name = "rppm_opt.cli" if path.stem == "__init__" else f"rppm_opt.cli.{path.stem}"
        importlib.import_module(name)  # a SystemExit here would fail the test


def test_layers_import_one_way():
    """problems imports neither models nor runtime; models imports neither problems nor
    runtime (AST scan of every import, function-local ones included)."""
    bad = []
    for layer, banned in (("problems", ("models", "runtime")), ("models", ("problems", "runtime"))):
        for path in (PACKAGE / layer).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                names = []
                if isinstance(node, ast.ImportFrom) and node.module:
                    names = [node.module]
                elif isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                for n in names:
                    if any(n.startswith(f"rppm_opt.{b}") for b in banned):
                        bad.append(f"{path.relative_to(PACKAGE)}:{node.lineno} {n}")
    assert bad == []
