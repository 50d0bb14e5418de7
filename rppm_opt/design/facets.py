"""The zonotope's facets as CasADi expressions of (pose, geometry), and their closed-form values.

For a wrench matrix ``A = [a_1 ... a_n]`` (3 rows: fx, fy, mz) and symmetric torque limits
``|tau_l| <= tau r_l`` (``r`` the joints' relative limits, ``tau`` their scale), every facet
of the reachable set ``{A tau}`` has the normal ``c = a_i x a_j`` of a column pair (both
signs) and the offset ``tau h(c)``, ``h(c) = sum_l r_l |c . a_l|`` (hyperplane shifting;
:mod:`rppm_opt.problems.capability`). Every condition below is homogeneous in ``c``, so the
cross product is used as it is, not normalised:

- a force of magnitude ``F`` in every in-plane direction together with a moment of either
  sign up to ``M`` is reachable iff ``F ||c_xy|| + M |c_z| <= tau h(c)`` for every pair;
- so the worst-case in-plane force at moment ``M`` is ``min_pairs (tau h - M |c_z|) /
  ||c_xy||``, the worst-case moment with force ``F`` is ``min (tau h - F ||c_xy||) / |c_z|``,
  and the smallest ``tau`` that holds ``(F, M)`` is ``max (F ||c_xy|| + M |c_z|) / h``.

:func:`facet_function` builds, once per layout, the per-pose expressions (``||c_xy||``,
``c_z``, the projections ``c . a_l`` and the offset with the absolute values replaced by
given signs); :class:`FacetEvaluator` evaluates them with the true absolute values over many
poses, which is the closed-form capacity the design is judged by.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from rppm_opt.models.parametric import GEOMETRY_SIZE, parametric_model

__all__ = ["FacetEvaluator", "FacetValues", "facet_function", "pairs"]

#: Added to ||c_xy||^2 (in the units of c, about 1e2 m^-2 here) so its derivative stays
#: finite where a facet's normal is along mz; it raises ||c_xy|| by at most 1e-9.
_XY_EPS2 = 1e-18


def pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Column pairs ``(i, j)``, ``i < j``: one candidate facet normal (and its opposite) each."""
    return np.triu_indices(n, 1)


def facet_function(layout) -> ca.Function:
    """``(pose, g, sigma, r) -> (cxy, cz, h, proj, cos_t2)`` for one pose.

    ``sigma`` ``(P, n)`` are the signs that replace ``sign(c_k . a_l)`` in the offset
    ``h_k = sum_l r_l sigma_kl (c_k . a_l)``; ``proj`` ``(P, n)`` are the products
    themselves (so the true signs can be read). ``P = n (n - 1) / 2`` pairs.
    """
    model = parametric_model(layout)
    n = len(model.layout.actuated)
    pose = ca.SX.sym("pose", 3)
    g = ca.SX.sym("g", GEOMETRY_SIZE)
    I, J = pairs(n)
    sigma = ca.SX.sym("sigma", len(I), n)
    r = ca.SX.sym("r", n)
    A, _, cos2 = model.wrench_matrix(pose, g)
    cols = [A[:, k] for k in range(n)]
    cxy, cz, h, proj = [], [], [], []
    for k, (i, j) in enumerate(zip(I, J, strict=True)):
        c = ca.cross(cols[i], cols[j])
        cxy.append(ca.sqrt(c[0] ** 2 + c[1] ** 2 + _XY_EPS2))
        cz.append(c[2])
        pk = ca.horzcat(*[ca.dot(c, cols[m]) for m in range(n)])
        proj.append(pk)
        h.append(ca.dot(r * sigma[k, :].T, pk.T))
    return ca.Function(
        "facets",
        [pose, g, sigma, r],
        [ca.vertcat(*cxy), ca.vertcat(*cz), ca.vertcat(*h), ca.vertcat(*proj), cos2],
        ["pose", "g", "sigma", "r"],
        ["cxy", "cz", "h", "proj", "cos_t2"],
    )


@dataclass(frozen=True)
class FacetValues:
    """The facets of every pose of a region at one geometry (closed form, true |.|).

    Attributes:
        cxy, cz, h: ``(N, P)``: ``||c_xy||``, ``c_z`` and ``h(c) = sum_l r_l |c . a_l|``
            (the offset at ``tau = 1``) of each pose and pair.
        proj: ``(N, P, n)`` the products ``c . a_l``.
        cos_t2: ``(N, nb)`` each branch's ``cos t2``.
    """

    cxy: np.ndarray
    cz: np.ndarray
    h: np.ndarray
    proj: np.ndarray
    cos_t2: np.ndarray

    @property
    def reachable(self) -> np.ndarray:
        """``(N,)`` every branch closes (``|cos t2| <= 1``)."""
        return np.all(np.abs(self.cos_t2) <= 1.0 + 1e-12, axis=1)

    @property
    def branch_sine(self) -> np.ndarray:
        """``(N,)`` smallest ``|sin t2|`` over the branches (0 where out of reach)."""
        return np.min(np.sqrt(np.clip(1.0 - self.cos_t2**2, 0.0, 1.0)), axis=1)

    def signs(self) -> np.ndarray:
        """``(N, P, n)`` the signs of the products (``+1`` where zero)."""
        return np.where(self.proj < 0.0, -1.0, 1.0)

    def worst_force(self, tau: float, moment: float = 0.0) -> np.ndarray:
        """``(N,)`` largest force reachable in every in-plane direction with ``|mz| <= moment``."""
        with np.errstate(divide="ignore", invalid="ignore"):
            v = (tau * self.h - abs(moment) * np.abs(self.cz)) / self.cxy
        v = np.where(self.cxy > 1e-9 * np.max(self.cxy, axis=1, keepdims=True), v, np.inf)
        return self._mask(np.maximum(np.min(v, axis=1), 0.0))

    def worst_moment(self, tau: float, force: float = 0.0) -> np.ndarray:
        """``(N,)`` largest ``|mz|`` of both signs with any in-plane force up to ``force``."""
        with np.errstate(divide="ignore", invalid="ignore"):
            v = (tau * self.h - force * self.cxy) / np.abs(self.cz)
        v = np.where(
            np.abs(self.cz) > 1e-9 * np.max(np.abs(self.cz), axis=1, keepdims=True), v, np.inf
        )
        return self._mask(np.maximum(np.min(v, axis=1), 0.0))

    def torque_needed(self, force: float, moment: float) -> np.ndarray:
        """``(N,)`` smallest ``tau`` holding every in-plane ``force`` with ``|mz| <= moment``."""
        with np.errstate(divide="ignore", invalid="ignore"):
            v = (force * self.cxy + moment * np.abs(self.cz)) / self.h
        return np.where(self.reachable, np.max(v, axis=1), np.nan)

    def _mask(self, v: np.ndarray) -> np.ndarray:
        return np.where(self.reachable, v, np.nan)


class FacetEvaluator:
    """:func:`facet_function` mapped over ``N`` poses, evaluated at a geometry vector."""

    def __init__(self, layout, relative_limits=None) -> None:
        self.function = facet_function(layout)
        self.n = self.function.size_in(2)[1]
        self.n_pairs = self.function.size_in(2)[0]
        self.relative = (
            np.ones(self.n) if relative_limits is None else np.asarray(relative_limits, float)
        )
        self._maps: dict[int, ca.Function] = {}

    def __call__(self, poses: np.ndarray, g: np.ndarray) -> FacetValues:
        poses = np.atleast_2d(np.asarray(poses, dtype=float))
        N = len(poses)
        if N not in self._maps:
            self._maps[N] = self.function.map(N)
        ones = np.ones((self.n_pairs, self.n * N))
        cxy, cz, _, proj, cos2 = self._maps[N](poses.T, np.asarray(g, float), ones, self.relative)
        P = self.n_pairs
        proj = np.asarray(proj).reshape(P, self.n, N, order="F").transpose(2, 0, 1)
        return FacetValues(
            cxy=np.asarray(cxy).T,
            cz=np.asarray(cz).T,
            h=np.abs(proj) @ self.relative,
            proj=proj,
            cos_t2=np.asarray(cos2).T,
        )
