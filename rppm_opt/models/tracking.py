"""Forward displacement by tracking: Gauss-Newton from the previous pose (the loop's FDS).

The thesis picks, every cycle, the FDS solution nearest the previous pose. Enumerating every
solution (``robot.fk_nearest``: circle intersections, or the degree-6 polynomial of the
8-bar) costs a few hundred microseconds; the solution the loop wants is the one on the same
branch as last cycle, which a Newton iteration started from the previous pose reaches in
one or two steps of a few tens of microseconds.

The Jacobian needs no differentiation: by virtual work (docs/reference.md section 3),
``tau . qdot = F . V`` with ``F = [$'*] tau``, so ``dq_act/dp = [$'*]^T`` with ``p`` = (x, y,
phi) and the twist at the platform centre. Each step solves ``[$'*]^T dp = r`` (the
residual of the actuated joints) in the least-squares sense, which also gives the
least-squares pose when sensing is redundant and the readings are not exactly consistent.

Whenever the iteration does not settle (near a singularity, after a large jump) the tracker
falls back to ``robot.fk_nearest``, the exact nearest solution.
"""

from __future__ import annotations

import numpy as np

from rppm_opt.errors import RPPMError, SensingError
from rppm_opt.models.geometry import wrap_angle
from rppm_opt.models.pose import Pose

__all__ = ["TrackingFDS"]


class TrackingFDS:
    """FDS nearest the previous pose, by Gauss-Newton on the actuated joints.

    Args:
        robot: the :class:`rppm_opt.RPPM`.
        step_tol: a step below this (m, with phi scaled by ``robot.characteristic_length``)
            ends the iteration: the error left after it is of order step^2 / length.
        max_iter: steps before falling back to ``robot.fk_nearest``.
        jump: a step above this (m) means the tracker lost the branch: fall back.
        fallback_tol: constraint tolerance (m) given to ``robot.fk_nearest`` (loose: the
            readings carry quantisation, backlash and homing errors).
    """

    def __init__(
        self,
        robot,
        step_tol: float = 1e-5,
        max_iter: int = 6,
        jump: float = 0.02,
        fallback_tol: float = 5e-3,
    ) -> None:
        self.robot = robot
        self.dof = robot.dof
        self.idx = np.array([robot.joints.index(j) for j in robot.actuated])
        self.scale = float(getattr(robot, "characteristic_length", 0.2))
        self.step_tol = step_tol
        self.max_iter = max_iter
        self.jump = jump
        self.fallback_tol = fallback_tol
        self.fallbacks = 0
        self.iterations = 0
        self._p = np.zeros(3)

    def _size(self, dp: np.ndarray) -> float:
        s = abs(dp[0]) + abs(dp[1])
        if dp.size == 3:
            s += abs(dp[2]) * self.scale
        return float(s)

    def solve(self, q: np.ndarray, near: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pose (x, y, phi) and every joint (IDS, ``robot.joints`` order) for readings ``q``.

        Raises:
            SensingError: neither the tracker nor ``robot.fk_nearest`` finds a pose.
        """
        p = self._p
        p[:] = near
        robot, dof = self.robot, self.dof
        last = np.inf
        try:
            for it in range(self.max_iter):
                joints = robot.ik_array(p)
                if last <= self.step_tol:
                    self.iterations += it
                    return p.copy(), joints
                r = wrap_angle(joints[self.idx] - q)
                a = robot.wrench_matrix(p)
                dp = np.linalg.solve(a @ a.T, a @ r)
                last = self._size(dp)
                if last > self.jump or not np.isfinite(last):
                    break
                p[:dof] -= dp
        except RPPMError:
            pass
        return self._fallback(q, near)

    def _fallback(self, q: np.ndarray, near: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.fallbacks += 1
        robot = self.robot
        sensed = dict(zip(robot.actuated, q.tolist(), strict=True))
        try:
            pose = robot.fk_nearest(sensed, Pose(*near), tol=self.fallback_tol)
        except RPPMError as exc:
            raise SensingError(f"no forward solution near {tuple(near)}: {exc}") from exc
        p = np.array([pose.x, pose.y, pose.phi])
        return p, robot.ik_array(p)
