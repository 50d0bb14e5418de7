"""Kinematics of one RPPM branch (symbolic) and the forward displacement solutions (numeric).

Branch forward kinematics, with t1 the shoulder angle from the global x axis and t2 the
elbow angle relative to link 1::

    w = b + l1 (cos t1, sin t1) + l2 (cos(t1 + t2), sin(t1 + t2))

Inverse displacement solution (IDS), in working mode sigma = sign(t2)::

    cos t2 = (|w - b|^2 - l1^2 - l2^2) / (2 l1 l2),   t2 = sigma acos(cos t2)
    t1 = atan2(w - b) - atan2(l2 sin t2, l1 + l2 cos t2)

Forward displacement solutions (FDS) from sensed joints. Each branch constrains its wrist:
both joints sensed put it at a known point; a sensed shoulder puts it on the circle of
radius l2 about the elbow; a sensed elbow on the circle of radius ``|l1 + l2 e^{i t2}|`` about
the base. The platform pose follows from

- two or more known wrists: a least-squares rigid fit (unique);
- one known wrist and a circle: the other wrist is on that circle at the platform-edge
  distance from the known one (two circle intersections);
- three circles (the minimally sensed 8-bar, "a triangle on three circles"): for fixed phi
  the pairwise differences of the circle equations are linear in the centre, and putting
  the centre back into one equation leaves a trigonometric polynomial in phi (the
  degree-6 polynomial of Gosselin and Merlet, 1994, written in z = e^{i phi}). Its
  coefficients are computed exactly from samples by an FFT and its roots on the unit
  circle are the real solutions (up to six). A root is kept only when its pose, polished
  by Gauss-Newton, satisfies all three circles to 1e-12 of the mechanism's size (the angle
  of a complex pair near the circle does not), and two poses are one double root (a fold,
  which rounding splits by up to ~1e-5) when the pose halfway between them satisfies the
  circles as tightly.

Redundant sensing keeps only the candidates consistent with every constraint, refined by
Gauss-Newton on all of them.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from rppm_opt.errors import SensingError

__all__ = [
    "BranchConstraint",
    "branch_fk",
    "branch_ik",
    "circle_intersections",
    "rot",
    "solve_platform",
    "solve_point",
]


def rot(phi):
    """2-D rotation matrix (numpy for floats, CasADi for symbols)."""
    if isinstance(phi, ca.SX | ca.MX):
        c, s = ca.cos(phi), ca.sin(phi)
        return ca.vertcat(ca.horzcat(c, -s), ca.horzcat(s, c))
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, -s], [s, c]])


def branch_fk(base, l1, l2, t1, t2):
    """Elbow and wrist positions of a branch (CasADi expressions)."""
    elbow = base + l1 * ca.vertcat(ca.cos(t1), ca.sin(t1))
    wrist = elbow + l2 * ca.vertcat(ca.cos(t1 + t2), ca.sin(t1 + t2))
    return elbow, wrist


def branch_ik(base, l1, l2, wrist, mode):
    """IDS of a branch in working mode ``mode`` (CasADi expressions).

    Returns ``(t1, t2, cos_t2)``; ``cos_t2`` outside [-1, 1] means the wrist is out of
    reach (the angles are then those of the nearest reachable posture, never NaN).
    """
    d = wrist - base
    cos_t2 = (ca.dot(d, d) - l1**2 - l2**2) / (2 * l1 * l2)
    t2 = mode * ca.acos(ca.fmin(ca.fmax(cos_t2, -1.0), 1.0))
    t1 = ca.atan2(d[1], d[0]) - ca.atan2(l2 * ca.sin(t2), l1 + l2 * ca.cos(t2))
    return t1, t2, cos_t2


@dataclass(frozen=True)
class BranchConstraint:
    """What the sensed joints of one branch say about its wrist.

    ``radius is None``: the wrist is at ``centre``; otherwise it lies on the circle
    ``|w - centre| = radius``.
    """

    branch: int
    centre: np.ndarray
    radius: float | None = None

    @property
    def is_point(self) -> bool:
        return self.radius is None

    def residual(self, w: np.ndarray) -> np.ndarray:
        d = w - self.centre
        if self.radius is None:
            return d
        return np.array([np.hypot(d[0], d[1]) - self.radius])


def circle_intersections(c1, r1, c2, r2, tol: float = 1e-12) -> list[np.ndarray]:
    """Intersection points of two circles (0, 1 or 2 points)."""
    c1, c2 = np.asarray(c1, float), np.asarray(c2, float)
    d_vec = c2 - c1
    d = float(np.hypot(*d_vec))
    if d < tol:
        return []
    a = (d * d + r1 * r1 - r2 * r2) / (2 * d)
    h2 = r1 * r1 - a * a
    scale = max(r1, r2, d)
    if h2 < -tol * scale * scale:
        return []
    h = np.sqrt(max(h2, 0.0))
    ex = d_vec / d
    ey = np.array([-ex[1], ex[0]])
    mid = c1 + a * ex
    if h <= np.sqrt(tol) * scale * 1e-3:
        return [mid]
    return [mid + h * ey, mid - h * ey]


def _rigid_fit(offsets: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares (centre, phi) placing ``offsets`` (platform frame) onto ``points``."""
    mo, mp = offsets.mean(axis=0), points.mean(axis=0)
    a, b = offsets - mo, points - mp
    s = np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])
    c = np.sum(a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1])
    phi = float(np.arctan2(s, c))
    return mp - rot(phi) @ mo, phi


def _platform_residual(pose: np.ndarray, offsets, cons) -> np.ndarray:
    r = rot(pose[2])
    return np.concatenate([c.residual(pose[:2] + r @ offsets[c.branch]) for c in cons])


def _gauss_newton(x0: np.ndarray, residual, iters: int = 8) -> np.ndarray:
    """Gauss-Newton on every constraint (the least-squares solution for redundant sensing).

    The Jacobian is a forward difference: the residual itself is exact, so its error only
    slows convergence, never moves the root.
    """
    x = np.array(x0, dtype=float)
    h = 1e-7
    for _ in range(iters):
        r = residual(x)
        jac = np.empty((r.size, x.size))
        for k in range(x.size):
            dx = np.zeros(x.size)
            dx[k] = h
            jac[:, k] = (residual(x + dx) - r) / h
        step = np.linalg.lstsq(jac, -r, rcond=None)[0]
        x += step
        if np.max(np.abs(step)) < 1e-14:
            break
    return x


def _three_circles(offsets, cons) -> list[np.ndarray]:
    """Every platform pose with its three wrists on three circles (up to six)."""
    o = np.array([offsets[c.branch] for c in cons])
    cc = np.array([c.centre for c in cons])
    rr = np.array([c.radius for c in cons])

    def centre_and_f(phi):
        cphi, sphi = np.cos(phi)[:, None], np.sin(phi)[:, None]
        ro = np.stack([cphi * o[:, 0] - sphi * o[:, 1], sphi * o[:, 0] + cphi * o[:, 1]], -1)
        a = ro - cc[None]  # (n, 3, 2)
        k = np.sum(a * a, axis=-1) - rr[None] ** 2
        m = a[:, 1:] - a[:, :1]  # rows of M: (n, 2, 2)
        rhs = -0.5 * (k[:, 1:] - k[:, :1])
        det = m[:, 0, 0] * m[:, 1, 1] - m[:, 0, 1] * m[:, 1, 0]
        nx = m[:, 1, 1] * rhs[:, 0] - m[:, 0, 1] * rhs[:, 1]
        ny = -m[:, 1, 0] * rhs[:, 0] + m[:, 0, 0] * rhs[:, 1]
        f = nx**2 + ny**2 + 2 * det * (nx * a[:, 0, 0] + ny * a[:, 0, 1]) + det**2 * k[:, 0]
        return nx, ny, det, f

    n_samples = 32  # f is a trigonometric polynomial of degree <= 4: 32 samples are exact
    phis = 2 * np.pi * np.arange(n_samples) / n_samples
    _, _, _, f = centre_and_f(phis)
    coef = np.fft.fft(f) / n_samples  # c_k for e^{i k phi}
    deg = 4
    poly = np.array([coef[k % n_samples] for k in range(deg, -deg - 1, -1)])  # z^4 f(z)
    scale = np.max(np.abs(poly))
    if scale == 0.0:
        return []
    while len(poly) > 1 and abs(poly[0]) < 1e-12 * scale and abs(poly[-1]) < 1e-12 * scale:
        poly = poly[1:-1]
    roots = [z for z in np.roots(poly) if abs(abs(z) - 1.0) <= ROOT_CIRCLE_TOL]
    size = float(np.max(np.abs(cc)) + np.max(rr) + np.max(np.abs(o)))
    tol = ROOT_RESIDUAL_RTOL * size

    def residual(x):
        w = x[:2, None] + rot(x[2]) @ o.T
        return np.hypot(*(w - cc.T)) - rr

    def err(x):
        return float(np.max(np.abs(residual(x))))

    poses: list[np.ndarray] = []
    for z in roots:
        phi = float(np.angle(z))
        nx, ny, det, _ = centre_and_f(np.array([phi]))
        if abs(det[0]) < 1e-14:
            continue
        pose = _gauss_newton(np.array([nx[0] / det[0], ny[0] / det[0], phi]), residual, 12)
        # a real root satisfies all three circles to rounding; the angle of a complex pair
        # near the unit circle (beyond a tangency) leaves a residual: no pose
        if err(pose) <= tol:
            poses.append(pose)
    # one multiple root: rounding splits a double root (a tangency, where the residual is
    # flat to second order) into poses up to ~1e-5 apart; two candidates are one solution
    # when the pose halfway between them satisfies the constraints as tightly
    poses.sort(key=lambda x: x[2])
    found: list[np.ndarray] = []
    for x in poses:
        if found:
            y = found[-1]
            d = x - y
            d[2] = np.arctan2(np.sin(d[2]), np.cos(d[2]))
            if np.max(np.abs(d)) < ROOT_MERGE_TOL and err(y + 0.5 * d) <= tol:
                found[-1] = y + 0.5 * d
                continue
        found.append(x)
    if len(found) > 1:
        d = found[0] - found[-1]
        d[2] = np.arctan2(np.sin(d[2]), np.cos(d[2]))
        if np.max(np.abs(d)) < ROOT_MERGE_TOL and err(found[-1] + 0.5 * d) <= tol:
            found[0] = found[-1] + 0.5 * d
            found.pop()
    return found


#: Roots of the FDS polynomial this far off the unit circle are candidates (a double root
#: split by rounding, about 1e-8 off); the pose residual then decides.
ROOT_CIRCLE_TOL = 1e-4
#: Candidate poses closer than this (m, rad) are tested for being one multiple root.
ROOT_MERGE_TOL = 1e-3
#: Largest constraint residual, relative to the size of the mechanism, of an exact FDS
#: solution of minimal sensing (a few thousand roundoffs).
ROOT_RESIDUAL_RTOL = 1e-12


def solve_platform(offsets, cons: list[BranchConstraint], tol: float) -> list[np.ndarray]:
    """Every platform pose (x, y, phi) consistent with the branch constraints.

    Args:
        offsets: mapping branch -> wrist offset in the platform frame.
        cons: one constraint per branch that has a sensed joint.
        tol: largest constraint residual (m) a solution may keep.

    Returns:
        Distinct solutions, sorted by residual. Empty when no pose fits.

    Raises:
        SensingError: the constraints do not determine the pose (too few).
    """
    points = [c for c in cons if c.is_point]
    circles = [c for c in cons if not c.is_point]
    if len(points) >= 2:
        centre, phi = _rigid_fit(
            np.array([offsets[c.branch] for c in points]), np.array([c.centre for c in points])
        )
        candidates = [np.array([centre[0], centre[1], phi])]
    elif len(points) == 1 and circles:
        p, c = points[0], circles[0]
        edge = float(np.linalg.norm(offsets[c.branch] - offsets[p.branch]))
        candidates = []
        for wk in circle_intersections(p.centre, edge, c.centre, c.radius):
            centre, phi = _rigid_fit(
                np.array([offsets[p.branch], offsets[c.branch]]), np.array([p.centre, wk])
            )
            candidates.append(np.array([centre[0], centre[1], phi]))
    elif len(circles) >= 3:
        candidates = _three_circles(offsets, circles[:3])
    else:
        n_eq = 2 * len(points) + len(circles)
        raise SensingError(
            f"the sensed joints give {n_eq} equation(s) for a 3-DOF platform "
            f"({len(points)} branch end point(s), {len(circles)} circle(s))"
        )
    redundant = 2 * len(points) + len(circles) > 3
    return _keep_consistent(
        candidates, lambda x: _platform_residual(x, offsets, cons), redundant, tol
    )


def _keep_consistent(candidates, residual, redundant: bool, tol: float):
    """Polish each candidate on every constraint; keep the distinct ones within ``tol``.

    With redundant sensing only the best-fitting solutions survive (those within ten
    times the smallest residual): the others satisfy the minimal subset, not the rest.
    """
    scored = []
    for x0 in candidates:
        x = _gauss_newton(x0, residual)
        if x.size == 3:
            x[2] = np.arctan2(np.sin(x[2]), np.cos(x[2]))
        err = float(np.max(np.abs(residual(x))))
        if err <= tol:
            scored.append((err, x))
    scored.sort(key=lambda t: t[0])
    out: list[np.ndarray] = []
    for _, x in scored:
        if all(not _same(x, y) for y in out):
            out.append(x)
    if redundant and len(out) > 1:
        best = scored[0][0]
        out = [x for x in out if float(np.max(np.abs(residual(x)))) <= max(10 * best, 1e-9)]
    return out


def _same(a: np.ndarray, b: np.ndarray, tol: float = 1e-7) -> bool:
    d = a - b
    if d.size == 3:
        d[2] = np.arctan2(np.sin(d[2]), np.cos(d[2]))
    return bool(np.max(np.abs(d)) < tol)


def solve_point(cons: list[BranchConstraint], tol: float) -> list[np.ndarray]:
    """Every end point (x, y) of a 5-bar consistent with the branch constraints."""
    points = [c for c in cons if c.is_point]
    circles = [c for c in cons if not c.is_point]
    if points:
        candidates = [np.mean([c.centre for c in points], axis=0)]
    elif len(circles) >= 2:
        a, b = circles[:2]
        candidates = circle_intersections(a.centre, a.radius, b.centre, b.radius)
    else:
        raise SensingError(
            f"the sensed joints give {len(circles)} equation(s) for a 2-DOF end point "
            f"(circles of branches {[c.branch for c in circles]})"
        )

    def residual(x):
        return np.concatenate([c.residual(x) for c in cons])

    redundant = 2 * len(points) + len(circles) > 2
    return _keep_consistent(candidates, residual, redundant, tol)
