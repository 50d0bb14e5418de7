"""Planar screws of the RPPM in 6-D Plücker form, and the reciprocal product.

A revolute joint with its axis along z through the point r is the unit screw
``$ = ($p; $0) = (0, 0, 1; r x z)``; a zero-pitch force of unit direction u through p is
``(u; p x u)``. The reciprocal product ``A (x) B = a_p . b_0 + a_0 . b_p`` of a joint screw
and a force is the moment of the force about the joint axis.

The associated-reciprocal screw of a joint is a force reciprocal to every other joint of
its branch, so only that joint works against it:

- shoulder ``s_j``: along the forearm (elbow -> wrist), through the wrist;
- elbow ``e_j``: along the line base -> wrist, through the wrist.

Its weight ``1 / ($ (x) $')`` is the wrench intensity per unit joint torque; a column of the
weighted associated-reciprocal screw matrix [$'*] is the platform wrench that a unit torque
of that joint applies.

Every function works on numpy arrays and on CasADi SX/MX alike.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

__all__ = [
    "LIPKIN_D",
    "force_screw",
    "planar_wrench",
    "reciprocal_product",
    "revolute_screw",
]

#: Lipkin's operator D = [[0, I], [I, 0]]: the reciprocal product is A^T D B.
LIPKIN_D = np.block([[np.zeros((3, 3)), np.eye(3)], [np.eye(3), np.zeros((3, 3))]])


def _vertcat(items):
    if any(isinstance(v, ca.SX | ca.MX | ca.DM) for v in items):
        return ca.vertcat(*items)
    return np.array(items, dtype=float)


def revolute_screw(r):
    """Unit screw of a revolute joint with axis along z through the planar point ``r``."""
    # r x z = (r_y, -r_x, 0)
    return _vertcat([0.0, 0.0, 1.0, r[1], -r[0], 0.0])


def force_screw(u, p):
    """Zero-pitch screw of a force of direction ``u`` (planar) through the point ``p``."""
    return _vertcat([u[0], u[1], 0.0, 0.0, 0.0, p[0] * u[1] - p[1] * u[0]])


def reciprocal_product(a, b):
    """``a (x) b = a_p . b_0 + a_0 . b_p`` for 6-D screws ``a`` and ``b``."""
    return sum(a[i] * b[i + 3] + a[i + 3] * b[i] for i in range(3))


def planar_wrench(screw, centre):
    """(fx, fy, mz about ``centre``) of a planar force screw ``(f; m)`` given about the origin."""
    # m about centre = m_origin - centre x f
    mz = screw[5] - (centre[0] * screw[1] - centre[1] * screw[0])
    return _vertcat([screw[0], screw[1], mz])
