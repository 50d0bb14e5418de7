"""The geometry as a parameter: the IDS and the wrench matrix as functions of (pose, geometry).

:class:`~rppm_opt.models.robot.RPPM` compiles its functions for one fixed
:class:`~rppm_opt.models.geometry.Geometry`. Here the same expressions (the branch IDS of
:func:`~rppm_opt.models.kinematics.branch_ik`, the screws of :mod:`rppm_opt.models.screws`)
are built with the geometry as a second symbolic input, so that the wrench matrix, its
zonotope facets and the IDS have exact derivatives in both the pose and the dimensions:
what a design optimisation needs.

The geometry vector ``g`` (:data:`GEOMETRY_SIZE` = 18 numbers, metres) is the geometry's
arrays flattened row by row::

    g = (links (3, 2), bases (3, 2), wrist_offsets (3, 2))

:func:`geometry_vector` and :func:`geometry_from_vector` convert. The symmetric machine
has four numbers (:func:`symmetric_vector`): the bases on a circle of radius ``R_b`` about
a fixed centre and the wrists on a circle of radius ``r_p`` about the platform centre, both
at 210, 330 and 90 degrees (branches 1, 2, 3), and every branch with links ``l1``, ``l2``.
The thesis machine is ``R_b = 0.5 / sqrt 3``, ``r_p = 0.2 / sqrt 3``, ``l1 = l2 = 0.2`` m
about the centre ``(0.25, 0.5 / (2 sqrt 3))`` (:data:`THESIS_CENTRE`).

The branch IDS differs from :func:`~rppm_opt.models.kinematics.branch_ik` only out of
reach (see :func:`_branch_ik`): there it keeps finite derivatives. The 5-bar has no
platform and is not covered.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from rppm_opt.errors import GeometryError, LayoutError
from rppm_opt.models.geometry import Geometry
from rppm_opt.models.kinematics import rot
from rppm_opt.models.layout import Layout, parse_joint
from rppm_opt.models.screws import force_screw, planar_wrench, reciprocal_product, revolute_screw

__all__ = [
    "BRANCH_ANGLES",
    "GEOMETRY_SIZE",
    "THESIS_CENTRE",
    "ParametricModel",
    "geometry_from_vector",
    "geometry_vector",
    "parametric_model",
    "symmetric_geometry",
    "symmetric_parameters",
    "symmetric_vector",
]

#: Length of the geometry vector: links, bases and wrist offsets, (3, 2) each.
GEOMETRY_SIZE = 18
#: Angles (rad) of branches 1, 2 and 3 about the base centre and the platform centre in the
#: symmetric machine (the thesis's equilateral triangles).
BRANCH_ANGLES = (7.0 * np.pi / 6.0, -np.pi / 6.0, np.pi / 2.0)
#: Centre of the thesis's base triangle (side 0.5 m, branch 1 at the origin), m.
THESIS_CENTRE = (0.25, 0.25 / np.sqrt(3.0))


def geometry_vector(geometry: Geometry) -> np.ndarray:
    """The 18 numbers of ``geometry``: links, bases, wrist offsets, each row by row."""
    return np.concatenate(
        [geometry.links.ravel(), geometry.bases.ravel(), geometry.wrist_offsets.ravel()]
    )


def geometry_from_vector(g) -> Geometry:
    """The :class:`Geometry` of an 18-vector (raises :class:`GeometryError` when invalid)."""
    v = np.asarray(g, dtype=float).ravel()
    if v.shape != (GEOMETRY_SIZE,):
        raise GeometryError(f"a geometry vector has {GEOMETRY_SIZE} numbers, got {v.size}")
    return Geometry(v[:6].reshape(3, 2), v[6:12].reshape(3, 2), v[12:].reshape(3, 2))


def symmetric_vector(p, centre=THESIS_CENTRE):
    """The geometry vector of the symmetric machine ``p = (R_b, r_p, l1, l2)``.

    Works on numbers (a numpy array) and on CasADi symbols (an SX/MX column) alike.
    """
    rb, rp, l1, l2 = p[0], p[1], p[2], p[3]
    links = [l1, l2] * 3
    bases, wrists = [], []
    for a in BRANCH_ANGLES:
        c, s = float(np.cos(a)), float(np.sin(a))
        bases += [centre[0] + rb * c, centre[1] + rb * s]
        wrists += [rp * c, rp * s]
    items = links + bases + wrists
    if any(isinstance(v, ca.SX | ca.MX) for v in items):
        return ca.vertcat(*items)
    return np.array(items, dtype=float)


def symmetric_geometry(
    base_radius: float, platform_radius: float, l1: float, l2: float, centre=THESIS_CENTRE
) -> Geometry:
    """The symmetric machine as a :class:`Geometry` (see the module docstring)."""
    return geometry_from_vector(symmetric_vector([base_radius, platform_radius, l1, l2], centre))


def symmetric_parameters(geometry: Geometry, centre=THESIS_CENTRE, tol: float = 1e-9):
    """``(R_b, r_p, l1, l2)`` of a symmetric geometry about ``centre``.

    Raises:
        GeometryError: ``geometry`` is not of the symmetric form (to ``tol`` m).
    """
    links = geometry.links
    b = geometry.bases - np.asarray(centre, dtype=float)
    p = np.array(
        [
            float(np.mean(np.linalg.norm(b, axis=1))),
            float(np.mean(np.linalg.norm(geometry.wrist_offsets, axis=1))),
            float(links[0, 0]),
            float(links[0, 1]),
        ]
    )
    err = float(np.max(np.abs(symmetric_vector(p, centre) - geometry_vector(geometry))))
    if err > tol:
        raise GeometryError(
            f"the geometry is not the symmetric machine about {tuple(centre)}: it differs "
            f"from the nearest one by {err:.3g} m"
        )
    return tuple(float(v) for v in p)


#: Floor under sin^2 t2 in :func:`_branch_ik` (an out-of-reach posture gets
#: |sin t2| = 1e-6 rather than 0, and finite derivatives).
_SIN2_FLOOR = 1e-12


def _branch_ik(base, l1, l2, wrist, mode):
    """The IDS of :func:`~rppm_opt.models.kinematics.branch_ik`, with ``t2`` from
    ``atan2(sqrt(max(1 - c^2, 1e-12)), c)`` instead of ``acos(clip(c))``.

    Equal wherever the branch reaches its wrist with ``|sin t2| >= 1e-6``; outside, both
    return a nearly stretched (or folded) posture, and this one keeps finite derivatives
    there, so an optimiser stepping out of reach gets a gradient back.
    """
    d = wrist - base
    cos_t2 = (ca.dot(d, d) - l1**2 - l2**2) / (2 * l1 * l2)
    sin_t2 = mode * ca.sqrt(ca.fmax(1.0 - cos_t2**2, _SIN2_FLOOR))
    t2 = ca.atan2(sin_t2, cos_t2)
    t1 = ca.atan2(d[1], d[0]) - ca.atan2(l2 * sin_t2, l1 + l2 * cos_t2)
    return t1, t2, cos_t2


@dataclass(frozen=True)
class ParametricModel:
    """CasADi functions of (pose, geometry vector) for one layout.

    Attributes:
        layout: The mechanism, actuated joints and working modes.
        wrench_matrix: ``(pose[3], g[18]) -> (A (3, n), relative_arms (2 nb), cos_t2 (nb))``,
            as ``RPPM.functions.wrench_matrix`` (global force axes, moment about the
            platform centre, columns in ``layout.actuated`` order).
        ik: ``(pose, g) -> (q (3 nb), cos_t2 (nb))``, as ``RPPM.functions.ik``.
        points: ``(pose, g) -> (elbows (nb, 2), wrists (nb, 2))``.
    """

    layout: Layout
    wrench_matrix: ca.Function
    ik: ca.Function
    points: ca.Function


def _layout_of(robot_or_layout) -> Layout:
    layout = getattr(robot_or_layout, "layout", robot_or_layout)
    if not isinstance(layout, Layout):
        raise LayoutError(f"a parametric model needs an RPPM or a Layout, got {robot_or_layout!r}")
    if layout.mechanism == "5bar":
        raise LayoutError("the parametric model covers the 6-bar and the 8-bar (a platform)")
    return layout


def parametric_model(robot_or_layout) -> ParametricModel:
    """The wrench matrix, IDS and points of a layout as functions of (pose, geometry).

    Args:
        robot_or_layout: An :class:`~rppm_opt.models.robot.RPPM` (its layout is used, not
            its geometry) or a :class:`~rppm_opt.models.layout.Layout`.

    Raises:
        LayoutError: a 5-bar, or neither a robot nor a layout.
    """
    layout = _layout_of(robot_or_layout)
    pose = ca.SX.sym("pose", 3)
    g = ca.SX.sym("g", GEOMETRY_SIZE)
    links = ca.reshape(g[:6], 2, 3).T
    bases = ca.reshape(g[6:12], 2, 3).T
    offsets = ca.reshape(g[12:], 2, 3).T
    centre = pose[:2]
    r = rot(pose[2])
    q, cos2, elbows, wrists, rscrews, arms, scale = [], [], [], [], [], [], []
    for j in layout.branches:
        base = bases[j - 1, :].T
        l1, l2 = links[j - 1, 0], links[j - 1, 1]
        w = centre + r @ offsets[j - 1, :].T
        t1, t2, c2 = _branch_ik(base, l1, l2, w, layout.mode_of(j))
        e = base + l1 * ca.vertcat(ca.cos(t1), ca.sin(t1))
        q += [t1, t2, ca.atan2(ca.sin(pose[2] - t1 - t2), ca.cos(pose[2] - t1 - t2))]
        cos2.append(c2)
        elbows.append(e)
        wrists.append(w)
        s_screw, e_screw = revolute_screw(base), revolute_screw(e)
        r_s = force_screw((w - e) / l2, w)
        r_e = force_screw((w - base) / ca.norm_2(w - base), w)
        rscrews += [r_s, r_e]
        arms += [reciprocal_product(s_screw, r_s), reciprocal_product(e_screw, r_e)]
        scale += [l1, l2]
    arms_v = ca.vertcat(*arms)
    cols = []
    for name in layout.actuated:
        kind, j = parse_joint(name)
        k = 2 * layout.branches.index(j) + (0 if kind == "s" else 1)
        cols.append(planar_wrench(rscrews[k], centre) / arms_v[k])
    A = ca.horzcat(*cols)
    c2v = ca.vertcat(*cos2)
    rel = arms_v / ca.vertcat(*scale)

    def fn(name, outs, names):
        return ca.Function(name, [pose, g], [ca.densify(o) for o in outs], ["pose", "g"], names)

    return ParametricModel(
        layout=layout,
        wrench_matrix=fn("wrench_matrix_g", [A, rel, c2v], ["A", "relative_arms", "cos_t2"]),
        ik=fn("ik_g", [ca.vertcat(*q), c2v], ["q", "cos_t2"]),
        points=fn("points_g", [ca.horzcat(*elbows).T, ca.horzcat(*wrists).T], ["elbows", "wrists"]),
    )
