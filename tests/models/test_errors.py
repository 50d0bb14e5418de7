"""Bad input to the model raises a specific error that names what is at fault."""

from __future__ import annotations

import ast
import builtins
import re
from pathlib import Path

import numpy as np
import pytest

import rppm_opt as ro
from rppm_opt.errors import (
    GeometryError,
    LayoutError,
    NonFiniteInputError,
    SensingError,
    SingularPoseError,
    UnknownJointError,
    UnreachablePoseError,
)


def test_unreachable_pose_names_branch_and_distance(thesis_robot):
    """A pose too far for branch 2 says so, with the excess distance from the geometry."""
    pose = ro.Pose(-0.02, 0.1, 0.0)
    g = thesis_robot.geometry
    w2 = np.array([-0.02, 0.1]) + g.wrist_offsets[1]
    excess = np.linalg.norm(w2 - g.bases[1]) - 0.4
    with pytest.raises(UnreachablePoseError, match="branch 2") as info:
        thesis_robot.ik(pose)
    assert f"{excess:.4g} m out of reach" in str(info.value)
    assert "branch 1" not in str(info.value)


def test_singular_shoulder_is_refused():
    """A stretched branch (t2 = 0) makes the shoulder weight unbounded: SingularPoseError."""
    robot = ro.RPPM(mechanism="5bar", actuated=("s1", "s2"))
    # end point exactly 2 l from base 1 along x: branch 1 stretched
    with pytest.raises(SingularPoseError, match="joint s1"):
        robot.wrench_matrix(ro.Pose(0.4, 0.0))
    # the same posture is fine for the IDS and for a layout whose weights stay bounded
    assert robot.ik(ro.Pose(0.4, 0.0))["e1"] == pytest.approx(0.0, abs=1e-7)


def test_wrist_on_its_base_is_singular_not_nan():
    """A wrist exactly on its base leaves the elbow force direction 0/0: an error, not NaN."""
    robot = ro.RPPM(mechanism="8bar", actuated=("e1", "s2", "s3"))
    off = robot.geometry.wrist_offsets[0]
    with pytest.raises(SingularPoseError, match="joint e1"):
        robot.wrench_matrix(ro.Pose(-off[0], -off[1], 0.0))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_pose(thesis_robot, bad):
    """NaN or infinite pose values are rejected before any computation."""
    with pytest.raises(NonFiniteInputError, match="non-finite"):
        thesis_robot.wrench_matrix(ro.Pose(0.25, bad, 0.0))
    with pytest.raises(NonFiniteInputError):
        thesis_robot.ik((0.25, 0.18, bad))


def test_non_finite_sensed_joint():
    """A NaN encoder reading names the joint."""
    robot = ro.RPPM(mechanism="8bar", actuated=("s1", "s2", "s3"))
    with pytest.raises(NonFiniteInputError, match="s2"):
        robot.fk({"s1": 1.0, "s2": np.nan, "s3": 0.0})


@pytest.mark.parametrize("name", ["x1", "s4", "shoulder1", "", "S1"])
def test_unknown_joint_names(name):
    """Unknown joint names raise UnknownJointError naming the offending name."""
    with pytest.raises(UnknownJointError, match="unknown joint"):
        ro.RPPM(mechanism="8bar", actuated=("s1", "s2", name))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"mechanism": "8bar", "actuated": ("s1", "s2")}, "under-actuated"),
        ({"mechanism": "5bar", "actuated": ("s1",)}, "under-actuated"),
        ({"mechanism": "8bar", "actuated": ("s1", "s2", "w3")}, "wrist w3"),
        ({"mechanism": "6bar", "actuated": ("s1", "s2", "s3")}, "branch"),
        ({"mechanism": "6bar", "actuated": ("s1", "e1", "s3"), "branches": (1, 2)}, "branch 3"),
        ({"mechanism": "8bar", "actuated": ("s1", "s1", "s2", "s3")}, "twice"),
        ({"mechanism": "7bar", "actuated": ("s1", "s2", "s3")}, "unknown mechanism"),
        ({"mechanism": "8bar", "actuated": ("s1", "s2", "s3"), "modes": (1, 0, 1)}, "modes"),
        ({"mechanism": "8bar", "actuated": ("s1", "s2", "s3"), "locked": 1}, "5-bar"),
    ],
)
def test_impossible_layouts(kwargs, match):
    """Impossible or under-actuated layouts are refused at construction with a clear reason."""
    with pytest.raises(LayoutError, match=match):
        ro.RPPM(**kwargs)


def test_unknown_preset():
    """An unknown preset name lists the known ones."""
    with pytest.raises(LayoutError, match="8bar-a"):
        ro.RPPM.preset("8bar-z")


def test_sensing_that_does_not_determine_the_pose():
    """Two sensed joints cannot fix a 3-DOF platform; a wrist has no encoder."""
    robot = ro.RPPM(mechanism="8bar", actuated=("s1", "s2", "s3"))
    with pytest.raises(SensingError, match="2 equation"):
        robot.fk({"s1": 1.8, "s2": 3.6})
    with pytest.raises(SensingError, match="wrist"):
        robot.fk({"s1": 1.8, "s2": 3.6, "w3": 0.1})
    with pytest.raises(SensingError, match="consistent"):
        # both joints of two branches sensed, wrists farther apart than the platform edge
        robot.fk({"s1": np.pi, "e1": 0.0, "s2": 0.0, "e2": 0.0})


def test_bad_geometry():
    """Non-positive links and a degenerate platform are refused."""
    g = ro.Geometry.thesis()
    links = g.links.copy()
    links[1, 0] = 0.0
    with pytest.raises(GeometryError, match="branch 2 link 1"):
        ro.Geometry(links, g.bases, g.wrist_offsets)
    with pytest.raises(GeometryError, match="collinear"):
        ro.Geometry(g.links, g.bases, [[0, 0], [0.1, 0], [0.2, 0]])
    with pytest.raises(GeometryError, match="shape"):
        ro.Geometry(g.links[:2], g.bases, g.wrist_offsets)


def test_errors_share_one_base():
    """Every model error is an RPPMError (one clause catches them all)."""
    for exc in (
        GeometryError,
        LayoutError,
        UnknownJointError,
        NonFiniteInputError,
        UnreachablePoseError,
        SingularPoseError,
        SensingError,
    ):
        assert issubclass(exc, ro.RPPMError)


def test_ik_wrist_on_base_names_branch_and_pose(thesis_robot):
    """ik with a wrist on its base (shoulder angle undetermined) raises SingularPoseError
    naming the branch and the pose, instead of returning an arbitrary shoulder angle."""
    off = thesis_robot.geometry.wrist_offsets[0]
    pose = ro.Pose(-off[0], -off[1], 0.0)
    with pytest.raises(SingularPoseError, match="branch 1 has its wrist on its base") as info:
        thesis_robot.ik(pose)
    assert f"{-off[0]:.6g}" in str(info.value)
    # a millimetre away the IDS is well defined: its branch FK puts the wrist there
    near = ro.Pose(-off[0] + 1e-3, -off[1], 0.0)
    q = thesis_robot.ik(near)
    l1, l2 = thesis_robot.geometry.links[0]
    w = l1 * np.exp(1j * q["s1"]) + l2 * np.exp(1j * (q["s1"] + q["e1"]))
    assert abs(w - 1e-3) < 1e-12


@pytest.mark.parametrize(
    ("call", "error", "quoted"),
    [
        (lambda r: r.ik((0.25, 0.18, 0.0, 1.0)), ro.errors.ShapeError, "(0.25, 0.18, 0.0, 1.0)"),
        (lambda r: r.ik("abc"), ro.errors.InvalidInputError, "'abc'"),
        (lambda r: r.ik(None), ro.errors.InvalidInputError, "None"),
        (lambda r: r.ik([0.25, [0.18], 0.0]), ro.errors.InvalidInputError, "[0.25, [0.18], 0.0]"),
        (lambda r: r.wrench_matrix((0.25,)), ro.errors.ShapeError, "(0.25,)"),
        (lambda r: r.fk([0.1, 0.2, 0.3]), ro.errors.InvalidInputError, "[0.1, 0.2, 0.3]"),
        (lambda r: r.fk(None), ro.errors.InvalidInputError, "None"),
        (lambda r: r.fk({"s1": None, "s2": 0.1, "s3": 0.2}), ro.errors.InvalidInputError, "None"),
        (lambda r: r.fk({"s1": "x", "s2": 0.1, "s3": 0.2}), ro.errors.InvalidInputError, "'x'"),
        (
            lambda r: r.fk({"s1": 0.1, "s2": 0.1, "s3": 0.2}, tol=np.nan),
            ro.errors.InvalidInputError,
            "nan",
        ),
        (
            lambda r: r.wrench_matrix((0.25, 0.18, 0.0), frame="x"),
            ro.errors.InvalidInputError,
            "'x'",
        ),
        (lambda r: ro.RPPM(modes="ab"), LayoutError, "'ab'"),
        (lambda r: ro.RPPM(modes=(1, -1, 0.5)), LayoutError, "0.5"),
        (lambda r: ro.RPPM(modes=(True, -1, 1)), LayoutError, "True"),
        (lambda r: ro.RPPM(actuated=None), LayoutError, "None"),
        (lambda r: ro.RPPM(actuated=(1, 2, 3)), UnknownJointError, "1"),
        (lambda r: ro.RPPM(mechanism=None), LayoutError, "None"),
        (lambda r: ro.RPPM(mechanism="6bar", branches=("a", 2)), LayoutError, "'a'"),
        (lambda r: ro.RPPM(singular_tol=np.nan), ro.errors.InvalidInputError, "nan"),
        (lambda r: ro.RPPM(singular_tol="x"), ro.errors.InvalidInputError, "'x'"),
        (lambda r: ro.RPPM(singular_tol=-1.0), ro.errors.InvalidInputError, "-1.0"),
    ],
)
def test_bad_user_input_named_errors(thesis_robot, call, error, quoted):
    """Everything a user can pass wrongly to the model raises a named rppm_opt error
    quoting the value (no raw numpy/Python exception)."""
    with pytest.raises(error) as info:
        call(thesis_robot)
    assert isinstance(info.value, ro.RPPMError)
    assert quoted in str(info.value)


# ------------------------------------------------------------------- the raise policy
#: Built-in raises that stay built-in, ``(file, exception): reason``.
ALLOWED_BUILTIN_RAISES = {
    ("runtime/loop.py", "KeyboardInterrupt"): (
        "the SIGINT handler turns Ctrl-C into Python's own exception, which the loop's "
        "stop path and every caller know"
    ),
}

#: Built-in raises allowed by rule, whatever the file: ``NotImplementedError`` as the whole
#: body of a method (an abstract method), ``AttributeError`` in ``__getattr__`` (the
#: attribute protocol, PEP 562: ``hasattr`` and ``from m import x`` rely on it).
_BY_RULE = {"NotImplementedError": "abstract", "AttributeError": "__getattr__"}

_BUILTIN_EXCEPTIONS = frozenset(
    name
    for name, value in vars(builtins).items()
    if isinstance(value, type) and issubclass(value, BaseException)
)


def _allowed_by_rule(name: str, func: ast.AST | None) -> bool:
    if func is None or _BY_RULE.get(name) is None:
        return False
    if _BY_RULE[name] == "__getattr__":
        return func.name == "__getattr__"
    body = func.body
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
        body = body[1:]  # the docstring
    decorated = any(
        (d.id if isinstance(d, ast.Name) else getattr(d, "attr", "")) == "abstractmethod"
        for d in func.decorator_list
    )
    return decorated or (len(body) == 1 and isinstance(body[0], ast.Raise))


def builtin_raises(source: str) -> list[tuple[int, str]]:
    """``(line, exception)`` of every ``raise`` of a built-in exception class in
    ``source`` that no rule allows (re-raises and ``raise type(exc)(...)`` are not
    built-in raises)."""
    found = []

    def visit(node: ast.AST, func) -> None:
        for child in ast.iter_child_nodes(node):
            inner = child if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)) else func
            if isinstance(child, ast.Raise) and child.exc is not None:
                exc = child.exc.func if isinstance(child.exc, ast.Call) else child.exc
                name = exc.id if isinstance(exc, ast.Name) else None
                if name in _BUILTIN_EXCEPTIONS and not _allowed_by_rule(name, func):
                    found.append((child.lineno, name))
            visit(child, inner)

    visit(ast.parse(source), None)
    return found


def test_builtin_raise_scan_finds_and_allows():
    """The scan finds a built-in raise, and allows exactly the abstract method, the
    ``__getattr__`` protocol and re-raises (a source written for the purpose)."""
    source = '''
class A:
    def solve(self):
        """Abstract."""
        raise NotImplementedError

    def half(self):
        x = 1
        raise NotImplementedError(f"not yet {x}")

def __getattr__(name):
    raise AttributeError(name)

def f(x):
    try:
        return int(x)
    except ValueError as exc:
        raise type(exc)(f"x: {exc}") from None
    raise ValueError(f"bad {x!r}")

def g():
    try:
        pass
    except OSError:
        raise
    raise RuntimeError
'''
    assert builtin_raises(source) == [(9, "NotImplementedError"), (19, "ValueError"),
                                      (26, "RuntimeError")]  # fmt: skip


def test_every_raise_is_an_rppm_error():
    """No module of the package raises a built-in exception class itself: every error
    raised on purpose is an :class:`rppm_opt.RPPMError` (:mod:`rppm_opt.errors`)."""
    package = Path(ro.__file__).resolve().parent
    offenders = []
    for path in sorted(package.rglob("*.py")):
        rel = path.relative_to(package).as_posix()
        for line, name in builtin_raises(path.read_text()):
            if (rel, name) not in ALLOWED_BUILTIN_RAISES:
                offenders.append(f"rppm_opt/{rel}:{line}: raise {name}")
    assert not offenders, "built-in raises:\n" + "\n".join(offenders)


def test_error_tree_in_the_docstring_is_the_class_tree():
    """The class tree in :mod:`rppm_opt.errors`'s docstring lists every error class under
    its parent with its built-in base, and every class but the root has one."""
    import rppm_opt.errors as errors

    classes = {
        name: cls
        for name, cls in vars(errors).items()
        if isinstance(cls, type) and issubclass(cls, errors.RPPMError)
    }
    tree = errors.__doc__.split("The classes (built-in bases in parentheses)::")[1]
    listed, parents = {}, {0: "RPPMError"}
    for line in tree.splitlines():
        m = re.fullmatch(r"([ |]*)\+-- (\w+)(?: \((\w+)\))?", line.rstrip())
        if m is None:
            continue
        depth = len(m.group(1)) // 4 - 1  # the literal block is indented by 4
        listed[m.group(2)] = (parents[depth], m.group(3))
        parents[depth + 1] = m.group(2)
    assert set(listed) | {"RPPMError"} == set(classes)
    for name, (parent, base) in listed.items():
        assert issubclass(classes[name], classes[parent]), name
        if base is not None:
            assert issubclass(classes[name], getattr(builtins, base)), name
        builtin_bases = [
            c for c in classes[name].__mro__ if c.__module__ == "builtins" and c is not object
        ]
        assert set(builtin_bases) - {Exception, BaseException}, name


def _raise_sites():
    """Calls into raise sites outside the model, each with the error, the built-in it
    also is, and the quoted value."""
    from rppm_opt.planning.path import Path as MotionPath
    from rppm_opt.planning.trajectory import Hold, TimeScaled, WaypointTrajectory
    from rppm_opt.problems.capability import capacity_scaling, ray_lp
    from rppm_opt.runtime.clock import PacedClock
    from rppm_opt.runtime.control.wrench_profile import ConstantWrench, RampWrench, StepWrench
    from rppm_opt.runtime.machines.canopen.budget import classic_frame_bits, fd_frame_bits
    from rppm_opt.runtime.run import make_controller, make_trajectory
    from rppm_opt.studies.chapter5 import method_capacity
    from rppm_opt.studies.sweeps import SweepCase, grid_axis

    A = np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 1.0], [0.1, -0.1, 0.0]])
    E = ro.errors
    return [
        (lambda r: make_controller("pdi"), E.InvalidSettingError, ValueError, "'pdi'"),
        (lambda r: make_controller("pid", feedforward="guess"), E.InvalidSettingError,
         ValueError, "'guess'"),
        (lambda r: make_trajectory(r, "circle", None), E.InvalidSettingError, ValueError,
         "'circle'"),
        (lambda r: ConstantWrench([1.0]), E.ShapeError, ValueError, "[1.0]"),
        (lambda r: ConstantWrench([1.0, np.nan, 0.0]), E.NonFiniteInputError, ValueError, "nan"),
        (lambda r: RampWrench(1.0, 1.0, (1.0, 0.0, 0.0)), E.InvalidInputError, ValueError,
         "t1=1.0"),
        (lambda r: StepWrench(0.0, (1.0, 0.0, 0.0), before=(1.0, 0.0)), E.ShapeError,
         ValueError, "[1.0, 0.0]"),
        (lambda r: MotionPath.waypoints([(0.2, 0.1, 0.0)]), E.PathError, ValueError, "0.2"),
        (lambda r: MotionPath.arc((0.0, 0.0), -0.1, (0.0, 1.0)), E.PathError, ValueError,
         "-0.1"),
        (lambda r: MotionPath.line((0.2, 0.1, 0.0), (0.3, 0.1, 0.0))(1.5), E.PathError,
         ValueError, "1.5"),
        (lambda r: MotionPath.line((0.2, 0.1, 0.0, 1.0), (0.3, 0.1)), E.ShapeError,
         ValueError, "[0.2, 0.1, 0.0, 1.0]"),
        (lambda r: WaypointTrajectory([(0, 0, 0), (1, 0, 0)], [1.0, 1.0]), E.PathError,
         ValueError, "[1.0, 1.0]"),
        (lambda r: Hold(None).sample(0.5), E.PathError, ValueError, "0.5"),
        (lambda r: TimeScaled(Hold(None), 0.0), E.PathError, ValueError, "0.0"),
        (lambda r: SweepCase.of(3), E.InvalidInputError, ValueError, "3"),
        (lambda r: grid_axis("a:b:3"), E.InvalidInputError, ValueError, "'a:b:3'"),
        (lambda r: classic_frame_bits(9), E.InvalidInputError, ValueError, "9"),
        (lambda r: fd_frame_bits(65), E.InvalidInputError, ValueError, "65"),
        (lambda r: PacedClock(0.0), E.InvalidSettingError, ValueError, "0.0"),
        (lambda r: ro.models.drives.DCMotor.named("big"), E.InvalidSettingError, ValueError,
         "'big'"),
        (lambda r: capacity_scaling(A, 4.2, (1.0, 0.0, 0.0), "exact"), E.InvalidSettingError,
         ValueError, "'exact'"),
        (lambda r: ray_lp(A, 4.2, (0.0, 0.0, 0.0)), E.InvalidInputError, ValueError,
         "[0.0, 0.0, 0.0]"),
        (lambda r: method_capacity(A, 4.2, (1.0, 0.0, 0.0), "best"), E.InvalidSettingError,
         ValueError, "'best'"),
    ]  # fmt: skip


@pytest.mark.parametrize("k", range(23))
def test_raise_sites_name_the_value(thesis_robot, k):
    """Bad input anywhere in the package (runtime, planning, studies) raises a named
    rppm_opt error that is also the built-in a caller may catch, quoting the value."""
    sites = _raise_sites()
    assert len(sites) == 23
    call, error, builtin, quoted = sites[k]
    with pytest.raises(error) as info:
        call(thesis_robot)
    assert isinstance(info.value, ro.RPPMError)
    assert isinstance(info.value, builtin)
    assert quoted in str(info.value)
