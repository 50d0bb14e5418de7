"""The package's import rules, read from every module of rppm_opt with ``ast``.

Dependencies point one way:

(a) Layers. A module imports only its own layer and those below::

        errors < models, problems < planning < runtime < design, studies < figures < cli

    Packages on one layer are peers and do not import each other (models and problems,
    design and studies). ``rppm_opt/__init__.py`` is the one place where models meet
    problems: it imports errors, models and problems and hands the distribution to the
    dynamics (``dynamics.use_distribution``), nothing else; in turn errors, models and
    problems never import ``rppm_opt`` itself (it would bring their peer with it), while
    planning and everything above may (``import rppm_opt as ro``).
(b) No private import across packages. A *package* here is a top-level subpackage
    (``rppm_opt.runtime``, ``rppm_opt.problems``, ...; ``rppm_opt.errors`` and the root
    ``rppm_opt`` each count as one): ``from rppm_opt.a.b import _x``, ``import
    rppm_opt.a._b`` or ``from rppm_opt.a import _b`` is refused unless the importer is inside
    ``rppm_opt.a``. Dunder names (``__version__``) are not private.
(c) No import loop between modules, function-level imports included: the graph has an edge
    from a module to every module it names in an import statement, wherever the statement
    sits (module level, function, class, ``if`` or ``try``). ``from p import m`` names the
    submodule ``p.m`` when there is one, else ``p``. The parent packages that Python runs
    first (``rppm_opt/__init__.py`` before ``rppm_opt.models.robot``) are not edges:
    every module would otherwise loop through its own package.
(d) matplotlib is imported only in rppm_opt/figures and rppm_opt/cli.
(e) No code reads or writes another object's private attribute: an attribute whose name
    starts with an underscore (not a dunder) is reached only through ``self``, ``cls`` or
    ``super()``; ``ctrl._tau_des``, ``solver._facet``, ``self._solver._facet`` or
    ``other._key()`` are refused. The runtime is where it matters most (a cycle that reaches
    into the controller, the loop or the solver is a second copy of them), and the rule holds
    in every package. The named tuple's own API (``_asdict``, ``_replace``, ``_fields``,
    ``_make``, ``_field_defaults``), public despite its underscore, is allowed.

Only import statements count (and ``importlib.import_module`` / ``__import__`` with a literal
name); an import under ``if TYPE_CHECKING:`` counts like any other, since it names a
dependency all the same. Each failure names file:line and the import or attribute. The
rules are themselves tested on small sources that each must catch
(``test_each_rule_catches_its_example``), so that a rule that sees nothing cannot pass.
"""

from __future__ import annotations

import ast
import itertools
from dataclasses import dataclass
from pathlib import Path

import pytest

import rppm_opt

PACKAGE = Path(rppm_opt.__file__).resolve().parent
ROOT = "rppm_opt"

LAYERS = {
    "errors": 0,
    "models": 1,
    "problems": 1,
    "planning": 2,
    "runtime": 3,
    "design": 4,
    "studies": 4,
    "figures": 5,
    "cli": 6,
}
# rppm_opt/__init__.py: the public names of errors, models and problems, and the wiring
# of the distribution into the dynamics
ROOT_IMPORTS = {"errors", "models", "problems"}
MATPLOTLIB_PACKAGES = {"figures", "cli"}
# collections.namedtuple's public methods and attributes
NAMEDTUPLE_API = {"_asdict", "_replace", "_fields", "_make", "_field_defaults"}


@dataclass(frozen=True)
class Source:
    """One module: its dotted name, the file named in messages, its code."""

    module: str
    path: str
    code: str
    is_package: bool = False


@dataclass(frozen=True)
class Import:
    """One imported module (and the name taken from it, for ``from m import name``)."""

    importer: str
    path: str
    line: int
    module: str
    name: str | None
    text: str
    in_function: bool = False

    @property
    def where(self) -> str:
        return f"{self.path}:{self.line}"


def package_of(module: str) -> str:
    """The top-level subpackage of a module of rppm_opt ("" for the root itself)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def package_sources() -> list[Source]:
    """Every module of the installed rppm_opt."""
    out = []
    for file in sorted(PACKAGE.rglob("*.py")):
        rel = file.relative_to(PACKAGE.parent)
        parts = list(rel.with_suffix("").parts)
        is_package = parts[-1] == "__init__"
        if is_package:
            parts = parts[:-1]
        out.append(Source(".".join(parts), str(rel), file.read_text(), is_package))
    return out


def _resolve(source: Source, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = source.module.split(".")
    if not source.is_package:
        base = base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _dynamic_import(node: ast.Call) -> str | None:
    f = node.func
    name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""
    if name in ("import_module", "__import__") and node.args:
        arg = node.args[0]
        if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
            return arg.value
    return None


def _nodes(tree: ast.AST):
    """Every node with whether it sits inside a function (or lambda)."""
    stack = [(tree, False)]
    while stack:
        node, inside = stack.pop()
        yield node, inside
        inner = inside or isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
        stack.extend((child, inner) for child in ast.iter_child_nodes(node))


def imports_of(source: Source, tree: ast.AST, modules: set[str]) -> list[Import]:
    """Every import in a module, at any depth; ``from p import m`` names ``p.m`` if a module."""
    out = []
    for node, inside in _nodes(tree):
        found: list[tuple[str, str | None]] = []
        if isinstance(node, ast.Import):
            found = [(alias.name, None) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = _resolve(source, node)
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                found.append((sub, None) if sub in modules else (base, alias.name))
        elif isinstance(node, ast.Call) and (name := _dynamic_import(node)):
            found = [(name, None)]
        text = ast.unparse(node) if found else ""
        out += [
            Import(source.module, source.path, node.lineno, module, name, text, inside)
            for module, name in found
        ]
    return sorted(out, key=lambda i: (i.path, i.line))


def _internal(module: str) -> bool:
    return module == ROOT or module.startswith(ROOT + ".")


def layer_violations(imports: list[Import]) -> list[str]:
    """(a): upward imports, imports between peers, and the root's wiring kept to itself."""
    out = []
    for imp in imports:
        if not _internal(imp.module):
            continue
        src, dst = package_of(imp.importer), package_of(imp.module)
        if src == dst:
            continue
        if src and src not in LAYERS:
            out.append(f"{imp.where}: package rppm_opt.{src} is in no layer ({imp.text})")
            continue
        if not src:
            if dst not in ROOT_IMPORTS:
                out.append(f"{imp.where}: rppm_opt/__init__ imports rppm_opt.{dst} ({imp.text})")
            continue
        if not dst:
            if LAYERS[src] < LAYERS["planning"]:
                out.append(
                    f"{imp.where}: rppm_opt.{src} imports the root package, which brings "
                    f"{'/'.join(sorted(ROOT_IMPORTS))} ({imp.text})"
                )
            continue
        if dst not in LAYERS:
            out.append(f"{imp.where}: rppm_opt.{dst} is in no layer ({imp.text})")
        elif LAYERS[dst] > LAYERS[src]:
            out.append(f"{imp.where}: upward import {src} -> {dst} ({imp.text})")
        elif LAYERS[dst] == LAYERS[src]:
            out.append(f"{imp.where}: peer import {src} -> {dst} ({imp.text})")
    return out


def private_import_violations(imports: list[Import]) -> list[str]:
    """(b): a private module or name of another top-level package."""
    out = []
    for imp in imports:
        if not _internal(imp.module) or package_of(imp.importer) == package_of(imp.module):
            continue
        parts = imp.module.split(".")[1:] + ([imp.name] if imp.name else [])
        private = [p for p in parts if is_private(p)]
        if private:
            out.append(
                f"{imp.where}: {imp.importer} imports the private {private[-1]} ({imp.text})"
            )
    return out


def import_cycles(imports: list[Import]) -> list[str]:
    """(c): one cycle of each strongly connected component of the module graph."""
    edges: dict[str, dict[str, Import]] = {}
    for imp in imports:
        if _internal(imp.module) and imp.module != imp.importer:
            edges.setdefault(imp.importer, {}).setdefault(imp.module, imp)
    # Tarjan's strongly connected components, iterative
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components = []
    for start in sorted(edges):
        if start in index:
            continue
        work = [(start, iter(sorted(edges.get(start, {}))))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(edges.get(child, {})))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                comp = []
                while True:
                    top = stack.pop()
                    on_stack.discard(top)
                    comp.append(top)
                    if top == node:
                        break
                if len(comp) > 1:
                    components.append(set(comp))
    out = []
    for comp in components:
        cycle = _shortest_cycle(min(comp), comp, edges)
        hops = [edges[a][b] for a, b in itertools.pairwise(cycle)]
        where = "; ".join(f"{h.where} {h.text}" for h in hops)
        out.append(f"import loop {' -> '.join(cycle)}: {where}")
    return out


def _shortest_cycle(start: str, comp: set[str], edges) -> list[str]:
    """The shortest path start -> ... -> start inside one component (breadth first)."""
    parent = {start: None}
    frontier = [start]
    while frontier:
        nxt = []
        for node in frontier:
            for child in sorted(edges.get(node, {})):
                if child not in comp:
                    continue
                if child == start:
                    path = [node]
                    while parent[path[-1]] is not None:
                        path.append(parent[path[-1]])
                    return [*reversed(path), start]
                if child not in parent:
                    parent[child] = node
                    nxt.append(child)
        frontier = nxt
    raise AssertionError(f"{start} is in a component without a cycle")


def matplotlib_violations(imports: list[Import]) -> list[str]:
    """(d): matplotlib outside figures and cli."""
    return [
        f"{imp.where}: matplotlib imported in {imp.importer} ({imp.text})"
        for imp in imports
        if (imp.module == "matplotlib" or imp.module.startswith("matplotlib."))
        and package_of(imp.importer) not in MATPLOTLIB_PACKAGES
    ]


def private_attribute_violations(source: Source, tree: ast.AST) -> list[str]:
    """(e): ``other._name`` (``self._x``, ``cls._x``, ``super()._x`` are fine)."""
    out = []
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Attribute) and is_private(node.attr)):
            continue
        if node.attr in NAMEDTUPLE_API:
            continue
        owner = node.value
        if isinstance(owner, ast.Name) and owner.id in ("self", "cls"):
            continue
        if isinstance(owner, ast.Call) and getattr(owner.func, "id", None) == "super":
            continue
        verb = "writes" if isinstance(node.ctx, (ast.Store, ast.Del)) else "reads"
        out.append((node.lineno, f"{source.path}:{node.lineno}: {verb} {ast.unparse(node)}"))
    return [text for _, text in sorted(out)]


@dataclass
class Report:
    modules: int
    layers: list[str]
    private_imports: list[str]
    cycles: list[str]
    matplotlib: list[str]
    private_attributes: list[str]
    imports: list[Import]


def check(sources: list[Source]) -> Report:
    modules = {s.module for s in sources}
    imports, attributes = [], []
    for s in sources:
        tree = ast.parse(s.code, filename=s.path)
        imports += imports_of(s, tree, modules)
        attributes += private_attribute_violations(s, tree)
    # one message per statement (``from m import a, b`` is two imports of the same kind)
    return Report(
        len(sources),
        list(dict.fromkeys(layer_violations(imports))),
        list(dict.fromkeys(private_import_violations(imports))),
        import_cycles(imports),
        list(dict.fromkeys(matplotlib_violations(imports))),
        attributes,
        imports,
    )


@pytest.fixture(scope="module")
def report() -> Report:
    return check(package_sources())


def _fail(found: list[str], rule: str):
    assert not found, f"{len(found)} {rule}:\n" + "\n".join(found)


def test_the_scan_sees_every_module_and_its_imports(report):
    """Every .py file of the package is parsed; module- and function-level imports are seen."""
    assert report.modules == len(list(PACKAGE.rglob("*.py"))) > 50
    assert ("rppm_opt", "rppm_opt.models.dynamics") in {
        (i.importer, i.module) for i in report.imports
    }
    assert any(i.in_function and i.module.startswith(ROOT) for i in report.imports)
    assert any(i.module.startswith("matplotlib") for i in report.imports)


def test_imports_point_down_the_layers(report):
    """No upward import, no import between peers; the root wires models to problems only."""
    _fail(report.layers, "upward or peer imports")


def test_no_private_import_across_packages(report):
    """A private module or name is imported only inside its own top-level package."""
    _fail(report.private_imports, "private imports across packages")


def test_no_import_loop(report):
    """The module graph, function-level imports included, has no cycle."""
    _fail(report.cycles, "import loops")


def test_matplotlib_only_in_figures_and_cli(report):
    """Only rppm_opt.figures and rppm_opt.cli import matplotlib."""
    _fail(report.matplotlib, "matplotlib imports outside figures and cli")


def test_no_code_reads_a_private_attribute_of_another_object(report):
    """Underscore attributes are reached only through self, cls or super()."""
    _fail(report.private_attributes, "private attributes of other objects")


# each: (rule, modules as {name: code}, how many it must catch); the same rules that
# scan the package, on sources small enough to read
EXAMPLES = {
    "upward import at module level": (
        "layers",
        {"rppm_opt.models.robot": "from rppm_opt.runtime.loop import ControlLoop\n"},
        1,
    ),
    "upward import inside a function": (
        "layers",
        {"rppm_opt.planning.plan": "def f():\n    import rppm_opt.studies.sweeps as s\n"},
        1,
    ),
    "peer import problems -> models": (
        "layers",
        {"rppm_opt.problems.limits": "from rppm_opt.models import RPPM\n"},
        1,
    ),
    "models imports the root": ("layers", {"rppm_opt.models.pose": "import rppm_opt as ro\n"}, 1),
    "the root imports runtime": ("layers", {"rppm_opt": "from rppm_opt.runtime import x\n"}, 1),
    "downward, the root from planning, the root's wiring": (
        "layers",
        {
            "rppm_opt": "from rppm_opt.models import dynamics\nfrom rppm_opt.problems import d\n",
            "rppm_opt.cli.run": "from rppm_opt.figures.run import plot\nimport rppm_opt.errors\n",
            "rppm_opt.planning.path": "import rppm_opt as ro\nfrom rppm_opt.problems import t\n",
        },
        0,
    ),
    "private name across packages": (
        "private_imports",
        {"rppm_opt.cli.sweep": "from rppm_opt.figures.sweep import _label\n"},
        1,
    ),
    "private module across packages": (
        "private_imports",
        {"rppm_opt.planning.path": "def f():\n    import rppm_opt.problems._checks\n"},
        1,
    ),
    "private submodule by from-import": (
        "private_imports",
        {
            "rppm_opt.runtime.run": "from rppm_opt.problems import _checks\n",
            "rppm_opt.problems._checks": "",
        },
        1,
    ),
    "private inside its package, dunder across": (
        "private_imports",
        {
            "rppm_opt.problems.capability": "from rppm_opt.problems._checks import as_array\n",
            "rppm_opt.runtime.cycle.build": "from rppm_opt.runtime.control.pid import _law\n",
            "rppm_opt.cli.version": "from rppm_opt import __version__\n",
        },
        0,
    ),
    "loop through a function-level import": (
        "cycles",
        {
            "rppm_opt.models.robot": "from rppm_opt.models.dynamics import Dynamics\n",
            "rppm_opt.models.dynamics": "def f():\n    from rppm_opt.models.robot import Pose\n",
        },
        1,
    ),
    "loop of three through a package": (
        "cycles",
        {
            "rppm_opt.runtime": "from rppm_opt.runtime.loop import ControlLoop\n",
            "rppm_opt.runtime.loop": "from rppm_opt.runtime.safety import Monitor\n",
            "rppm_opt.runtime.safety": "from rppm_opt.runtime import simulate\n",
            "rppm_opt.runtime.log": "",
        },
        1,
    ),
    "no loop through the parent package": (
        "cycles",
        {
            "rppm_opt.models": "from rppm_opt.models.robot import RPPM\n",
            "rppm_opt.models.robot": "from rppm_opt.models.pose import Pose\n",
            "rppm_opt.models.pose": "",
        },
        0,
    ),
    "matplotlib in studies, in a function": (
        "matplotlib",
        {"rppm_opt.studies.demo": "def f():\n    import matplotlib.pyplot as plt\n"},
        1,
    ),
    "matplotlib in runtime, from-import": (
        "matplotlib",
        {"rppm_opt.runtime.run": "from matplotlib import pyplot\n"},
        1,
    ),
    "matplotlib in figures and cli": (
        "matplotlib",
        {
            "rppm_opt.figures.run": "import matplotlib\n",
            "rppm_opt.cli.run": "from matplotlib.figure import Figure\n",
        },
        0,
    ),
    "private attributes of other objects in runtime": (
        "private_attributes",
        {
            "rppm_opt.runtime.cycle.build": (
                "def build(ctrl, solver, loop):\n"
                "    a = ctrl._tau_des\n"
                "    solver._facet = 0\n"
                "    return loop._desired_joints()\n"
            ),
            "rppm_opt.runtime.loop": (
                "class L:\n    def step(self):\n        return self._solver._facet\n"
            ),
        },
        4,
    ),
    "another object's private attribute outside runtime, even of its own class": (
        "private_attributes",
        {
            "rppm_opt.models.mass_params": (
                "class P:\n    def __eq__(self, other):\n        return self._k == other._k\n"
            ),
        },
        1,
    ),
    "own private attributes, dunders, the named tuple's API": (
        "private_attributes",
        {
            "rppm_opt.runtime.safety": (
                "class M:\n"
                "    def f(self, pose):\n"
                "        self._x = type(self).__name__\n"
                "        return super()._g(), self.__dict__, pose._asdict()\n"
                "    @classmethod\n"
                "    def g(cls):\n"
                "        return cls._y\n"
            ),
        },
        0,
    ),
}


RULES = ("layers", "private_imports", "cycles", "matplotlib", "private_attributes")


@pytest.mark.parametrize("example", list(EXAMPLES))
def test_each_rule_catches_its_example(example):
    """Each rule finds exactly the violations written into a small source, and no others."""
    rule, modules, expected = EXAMPLES[example]
    # rppm_opt and rppm_opt.<package> are packages (their __init__), as in the tree
    sources = [
        Source(name, name.replace(".", "/") + ".py", code, is_package=name.count(".") < 2)
        for name, code in modules.items()
    ]
    result = check(sources)
    found = getattr(result, rule)
    assert len(found) == expected, "\n".join(found)
    others = [v for r in RULES if r != rule for v in getattr(result, r)]
    assert not others, "\n".join(others)
    for line in found:
        assert ".py:" in line or line.startswith("import loop")
