"""Per-cycle torque distribution: a solver built once, warm-started every control cycle.

:class:`DistributionSolver` is made for one layout (``n`` joints, ``m`` wrench rows) and one
set of limits. ``solve(A, wrench)`` allocates no solver and builds no problem; it reuses the
previous cycle's answer:

``method="minmax", backend="zonotope"`` (default)
    The min-max optimum is the facet of the wrench zonotope hit by the wrench (see
    :mod:`rppm_opt.problems.capability`). The facet is fixed by the ``m - 1`` joints that
    span it, so the warm start keeps those joints from the previous cycle and rebuilds that
    one facet for the new ``A``: normal ``n = a_i x a_j`` (``m = 3``) or ``perp(a_i)``
    (``m = 2``), ratio ``s = n . w / h``, every other joint at ``s`` times the limit on the
    side of ``sign(n . a_k)``, the spanning joints from the remaining ``m x (m-1)``
    system. The answer is optimal exactly when the spanning joints are within
    ``[s lo, s hi]``: then it is primal feasible with value ``s``, while ``s = n . w / h`` is
    the value of a dual-feasible point (every facet normal is), so the duality gap is zero.
    Otherwise (the facet changed) one full closed-form solve over all facets follows and
    its spanning joints become the next warm start. In a smooth sequence the check
    succeeds in nearly every cycle; it costs a cross product and a few dot products.
``method="qp"`` or ``"minmax"`` with ``backend="daqp"``
    DAQP (dual active set) on preallocated arrays updated in place, started from the
    previous primal solution.
``backend="osqp"``
    One OSQP workspace set up at construction; each cycle updates the matrix values and
    the equality bounds (``update``) and OSQP warm-starts from its previous iterate.

The default back-ends were chosen by measurement (``benchmarks/bench_problems.py``): for
min-max the warm facet check is an order of magnitude faster than either solver and exact;
for the QP DAQP with a primal start beats OSQP, whose tight tolerances (needed for a right
answer) cost many ADMM iterations.
"""

from __future__ import annotations

import time
from typing import Any, Literal

import numpy as np
import scipy.sparse as sp

from rppm_opt.errors import ShapeError
from rppm_opt.problems import _checks
from rppm_opt.problems.distribution import (
    CHECK_RTOL,
    REGULARISATION,
    Distribution,
    Status,
    _finish,
    _project,
    distribute,
    minmax_problem,
    qp_problem,
)
from rppm_opt.problems.limits import torque_limits
from rppm_opt.problems.solvers.qpsolvers_ import SETTINGS

__all__ = ["DistributionSolver"]

#: Relative tolerance of the warm facet check (spanning joints within their range).
_FACET_RTOL = 1e-12


class DistributionSolver:
    """A torque distribution solver for one layout, warm-started cycle to cycle.

    Args:
        n_joints: Number of actuated joints (columns of ``A``).
        limits: Torque limits (scalar, per joint, or ``(lower, upper)``).
        method: ``"minmax"`` (exact LP optimum) or ``"qp"`` (unique continuous variant).
        backend: ``"zonotope"`` (min-max only, default there), ``"daqp"`` (default for
            ``"qp"``) or ``"osqp"``.
        n_rows: Wrench components ``m`` (3: fx, fy, mz; 2: fx, fy).
        regularisation: ``eps`` of the ``"qp"`` method.
        strict: Raise instead of returning a non-OPTIMAL status.

    Attributes:
        warm_hits: Cycles answered from the warm start alone (``"zonotope"``).
        cold_solves: Cycles that needed a full solve.
    """

    def __init__(
        self,
        n_joints: int,
        limits: Any,
        method: Literal["minmax", "qp"] = "minmax",
        backend: str | None = None,
        n_rows: int = 3,
        regularisation: float = REGULARISATION,
        strict: bool = False,
    ) -> None:
        if method not in ("minmax", "qp"):
            raise ValueError(f"the per-cycle solver supports 'minmax' and 'qp', not {method!r}")
        if n_rows not in (2, 3) or n_joints < n_rows:
            raise ValueError(
                f"need 2 or 3 wrench rows and n_joints >= rows; got {n_rows}, {n_joints}"
            )
        backend = backend or ("zonotope" if method == "minmax" else "daqp")
        if backend not in ("zonotope", "daqp", "osqp"):
            raise ValueError(f"unknown per-cycle back-end {backend!r}; use zonotope, daqp, osqp")
        if backend == "zonotope" and method != "minmax":
            raise ValueError("the 'zonotope' back-end solves the min-max LP only")
        self.n, self.m = n_joints, n_rows
        self.limits = torque_limits(limits, n_joints)
        self.limits.require_zero()
        self.method, self.backend = method, backend
        self.regularisation = regularisation
        self.strict = strict
        self.warm_hits = 0
        self.cold_solves = 0
        self._lo = self.limits.lo.tolist()
        self._hi = self.limits.hi.tolist()
        self._pair: tuple[int, ...] | None = None
        self._x: np.ndarray | None = None
        if backend != "zonotope":
            self._setup_solver()

    def reset(self) -> None:
        """Forget the warm start (the next cycle solves from scratch)."""
        self._pair = None
        self._x = None
        if self.backend == "osqp":
            self._setup_solver()

    # --- building (once) -------------------------------------------------------------

    def _template(self):
        A0 = np.ones((self.m, self.n))
        w0 = np.zeros(self.m)
        if self.method == "minmax":
            return minmax_problem(A0, w0, self.limits)
        return qp_problem(A0, w0, self.limits, self.regularisation)

    def _setup_solver(self) -> None:
        prob = self._template()
        n, m = self.n, self.m
        nx = n + 1
        s_row = np.zeros((1, nx))
        s_row[0, -1] = 1.0
        if self.backend == "daqp":
            # rows: inequalities G x <= 0, s >= 0, then the m equalities A x = w
            self._C = np.vstack([prob.G, s_row, prob.A])
            self._bu = np.concatenate([prob.h, [1e30], np.zeros(m)])
            self._bl = np.concatenate([np.full(2 * n, -1e30), [0.0], np.zeros(m)])
            self._sense = np.zeros(len(self._bu), dtype=np.int32)
            self._sense[-m:] = 5
            self._H = prob.P if prob.P is not None else np.zeros((nx, nx))
            self._f = prob.q.copy()
            self._Ablock = self._C[-m:, :n]
        else:
            import osqp

            C = np.vstack([prob.A, prob.G, s_row])
            C[:m, :n] = 1.0  # keep every entry of the A block in the sparsity pattern
            Cs = sp.csc_matrix(C)
            rows, cols = np.nonzero(C)
            order = np.lexsort((rows, cols))  # CSC order: by column, then row
            pos = {
                (int(r), int(c)): k
                for k, (r, c) in enumerate(zip(rows[order], cols[order], strict=True))
            }
            self._Cdata = Cs.data.copy()
            self._Aidx = np.array([[pos[(r, c)] for c in range(n)] for r in range(m)])
            self._l = np.concatenate([np.zeros(m), np.full(2 * n, -np.inf), [0.0]])
            self._u = np.concatenate([np.zeros(m), np.zeros(2 * n), [np.inf]])
            P = sp.csc_matrix(np.zeros((nx, nx)) if prob.P is None else np.triu(prob.P))
            self._osqp = osqp.OSQP()
            self._osqp.setup(P, prob.q, Cs, self._l, self._u, verbose=False, **SETTINGS["osqp"])

    # --- solving (every cycle) -------------------------------------------------------

    def solve(self, A: Any, wrench: Any) -> Distribution:
        """Distribute ``wrench`` with the wrench matrix ``A`` of this cycle.

        Same result and statuses as :func:`~rppm_opt.problems.distribution.distribute`
        with this solver's method; ``backend`` names the path that answered
        (``"zonotope-warm"`` for a warm facet hit).
        """
        t0 = time.perf_counter()
        A = np.asarray(A, dtype=float)
        w = np.asarray(wrench, dtype=float)
        if A.shape != (self.m, self.n) or w.shape != (self.m,):
            raise ShapeError(
                f"this solver takes A of shape {(self.m, self.n)} and a wrench of {self.m}, "
                f"got {A.shape} and {w.shape}"
            )
        if not (np.isfinite(A).all() and np.isfinite(w).all()):
            _checks.wrench_matrix(A)
            _checks.vector(w, self.m, "wrench")
        if not w.any():  # free motion: zero torques are the unique optimum of every method
            return Distribution(
                np.zeros(self.n), 0.0, Status.OPTIMAL, 1.0, (), None,
                time.perf_counter() - t0, self.method, "zero-wrench",
            )  # fmt: skip
        if self.backend == "zonotope":
            if self._pair is not None:
                hit = self._warm_facet(A, w, t0)
                if hit is not None:
                    self.warm_hits += 1
                    return hit
            return self._cold(A, w)
        return self._solve_workspace(A, w, t0)

    def _cold(self, A: np.ndarray, w: np.ndarray) -> Distribution:
        self.cold_solves += 1
        res = distribute(A, w, self.limits, self.method, backend="zonotope", strict=self.strict)
        self._pair = None
        if res.status in (Status.OPTIMAL, Status.INFEASIBLE) and res.max_ratio > 0.0:
            free = np.flatnonzero(self.limits.ratios(res.tau) < res.max_ratio * (1.0 - 1e-9))
            if free.size == self.m - 1:
                self._pair = tuple(int(i) for i in free)
        return res

    def _warm_facet(self, A: np.ndarray, w: np.ndarray, t0: float) -> Distribution | None:
        """The previous facet rebuilt for this ``A``; ``None`` if it is no longer optimal."""
        cols = A.T.tolist()
        w0, w1 = float(w[0]), float(w[1])
        if self.m == 3:
            i, j = self._pair
            a, b = cols[i], cols[j]
            n0 = a[1] * b[2] - a[2] * b[1]
            n1 = a[2] * b[0] - a[0] * b[2]
            n2 = a[0] * b[1] - a[1] * b[0]
            w2 = float(w[2])
            nw = n0 * w0 + n1 * w1 + n2 * w2
        else:
            (i,) = self._pair
            a = cols[i]
            n0, n1, n2, w2 = -a[1], a[0], 0.0, 0.0
            nw = n0 * w0 + n1 * w1
        flip = 1.0
        if nw < 0.0:  # the facet with the outward normal on the side of w
            n0, n1, n2, nw, flip = -n0, -n1, -n2, -nw, -1.0
        lo, hi = self._lo, self._hi
        nn = n0 * n0 + n1 * n1 + n2 * n2
        h = 0.0
        proj = []
        for k, c in enumerate(cols):
            p = n0 * c[0] + n1 * c[1] + (n2 * c[2] if self.m == 3 else 0.0)
            proj.append(p)
            if k not in self._pair:
                cn = c[0] * c[0] + c[1] * c[1] + (c[2] * c[2] if self.m == 3 else 0.0)
                if p * p <= 1e-20 * nn * cn:
                    return None  # another column in the facet plane: degenerate facet
                h += hi[k] * p if p > 0.0 else lo[k] * p
        if h <= 0.0:
            return None
        s = nw / h
        tau = [0.0] * self.n
        r0, r1, r2 = w0, w1, w2
        for k, c in enumerate(cols):
            if k not in self._pair:
                t = s * (hi[k] if proj[k] > 0.0 else lo[k])
                tau[k] = t
                r0 -= c[0] * t
                r1 -= c[1] * t
                if self.m == 3:
                    r2 -= c[2] * t
        if self.m == 3:
            # r = alpha a + beta b; with n = flip (a x b): alpha = flip (r x b) . n / |n|^2
            # and beta = flip (a x r) . n / |n|^2
            alpha = (
                flip
                * (
                    (r1 * b[2] - r2 * b[1]) * n0
                    + (r2 * b[0] - r0 * b[2]) * n1
                    + (r0 * b[1] - r1 * b[0]) * n2
                )
                / nn
            )
            beta = (
                flip
                * (
                    (a[1] * r2 - a[2] * r1) * n0
                    + (a[2] * r0 - a[0] * r2) * n1
                    + (a[0] * r1 - a[1] * r0) * n2
                )
                / nn
            )
            tau[i], tau[j] = alpha, beta
            free = ((i, alpha), (j, beta))
        else:
            alpha = (a[0] * r0 + a[1] * r1) / (a[0] * a[0] + a[1] * a[1])
            tau[i] = alpha
            free = ((i, alpha),)
        tol = _FACET_RTOL * s * max(max(hi), -min(lo))
        for k, t in free:
            if t > s * hi[k] + tol or t < s * lo[k] - tol:
                return None
        tau_arr = np.array(tau)
        if s > 1.0 + CHECK_RTOL:  # beyond reach: status, scale and strict handling
            return _finish(A, w, self.limits, tau_arr, Status.OPTIMAL, 1.0, None, t0,
                           self.method, "zonotope-warm", self.strict, "")  # fmt: skip
        at_limit = tuple(k for k in range(self.n) if k not in self._pair)
        return Distribution(
            tau=tau_arr,
            max_ratio=s,
            status=Status.OPTIMAL,
            scale=1.0,
            joints_at_limit=at_limit,
            iterations=None,
            solve_time=time.perf_counter() - t0,
            method=self.method,
            backend="zonotope-warm",
        )

    def _solve_workspace(self, A: np.ndarray, w: np.ndarray, t0: float) -> Distribution:
        n, m = self.n, self.m
        if _checks.rank(A) < m:
            return distribute(A, w, self.limits, self.method, strict=self.strict)
        if self.backend == "daqp":
            import daqp

            self._Ablock[:] = A
            self._bu[-m:] = w
            self._bl[-m:] = w
            x, _, flag, info = daqp.solve(
                self._H, self._f, self._C, self._bu, self._bl, self._sense,
                primal_start=self._x,
            )  # fmt: skip
            found = flag > 0
            iterations = int(info.get("iterations", 0)) if isinstance(info, dict) else None
        else:
            self._Cdata[self._Aidx] = A
            self._l[:m] = w
            self._u[:m] = w
            self._osqp.update(Ax=self._Cdata, l=self._l, u=self._u)
            res = self._osqp.solve(raise_error=False)
            x = res.x
            found = res.info.status_val in (1, 2) and x is not None and np.isfinite(x).all()
            iterations = int(res.info.iter)
        if not found:
            self.cold_solves += 1
            return distribute(A, w, self.limits, self.method, strict=self.strict)
        self._x = np.array(x, dtype=float)
        tau = _project(A, self._x[:n], w)
        return _finish(A, w, self.limits, tau, Status.OPTIMAL, 1.0, iterations, t0, self.method,
                       self.backend, self.strict, "")  # fmt: skip
