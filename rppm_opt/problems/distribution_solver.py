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
    When a spanning joint leaves its range, the wrench's ray left the facet across the
    ridge where that joint is at its limit; with three rows the facets through that ridge
    (the other spanning joint and one more) are tried first, the one of largest dual bound
    certified by the same test (:func:`~rppm_opt.problems.minmax.walk3`). Otherwise one
    pass over every facet's dual bound picks the facet to certify
    (:func:`~rppm_opt.problems.minmax.best3`; with two rows the walk is that pass,
    :func:`~rppm_opt.problems.minmax.best2`), and what that does not certify (degenerate
    facets, zero columns, wrenches outside the cone, extreme magnitudes) goes to the
    general closed form (:func:`rppm_opt.problems.minmax.solve`, scalar code,
    no LP); the certified facet becomes the next warm start. Locked joints (``lo = hi``)
    are left out once at construction, zero columns each cycle; one-sided limits,
    degenerate facets and wrenches outside the cone of the reachable set are answered by
    the same closed form. No cycle calls an LP solver. In a smooth sequence the warm check
    succeeds in nearly every cycle; it costs a cross product and a few dot products.
    :meth:`DistributionSolver.solve_into` is the same computation without building a
    result object, for a caller with its own buffers.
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

import math
import reprlib
import time
from typing import Any, Literal

import numpy as np
import scipy.sparse as sp

from rppm_opt.errors import InvalidInputError, InvalidSettingError, ShapeError
from rppm_opt.problems import _checks, minmax
from rppm_opt.problems.backends.qpsolvers_ import SETTINGS
from rppm_opt.problems.distribution import (
    CHECK_RTOL,
    REGULARISATION,
    Distribution,
    Status,
    _finish,
    _project,
    _snap,
    distribute,
    minmax_problem,
    qp_problem,
    residual_ok,
)
from rppm_opt.problems.limits import torque_limits

__all__ = ["DistributionSolver"]

#: Magnitudes of ``A`` and ``w`` the scalar closed form takes without rescaling.
_SAFE = (2.0**-60, 2.0**60)
#: The same for the squared norm of ``w`` (the per-cycle path's test).
_SAFE2 = (2.0**-118, 2.0**118)
_F64 = np.dtype(float)
#: What :meth:`DistributionSolver.solve_into` has checked before its first buffer.
_NO_BUFFER = object()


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
        settings: Options of the ``"osqp"`` workspace (default
            :data:`~rppm_opt.problems.backends.qpsolvers_.SETTINGS`).

    Attributes:
        warm_hits: Cycles answered from the warm start alone (``"zonotope"``).
        cold_solves: Cycles that needed more than the warm check (walk, full pass or
            general closed form; the warm start's misses).
        walk_hits: Of those, cycles answered by the facet across the exit ridge (three
            rows).
        full_solves: Cycles answered by the pass over every facet's dual bound.
        general_solves: Cycles the per-cycle path handed to the general closed form.
        last_path: The path of the last :meth:`solve_into` or :meth:`solve` on the closed
            form: ``"warm"``, ``"walk"``, ``"full"``, ``"general"`` or ``"zero-wrench"``.

    Raises:
        InvalidSettingError: An unknown method or back-end, a bad row or joint count, or
            OSQP settings it rejects.
        TorqueLimitError: Bad limits.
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
        settings: dict | None = None,
    ) -> None:
        if method not in ("minmax", "qp"):
            raise InvalidSettingError(
                f"the per-cycle solver supports 'minmax' and 'qp', not {method!r}"
            )
        n_rows = _checks.count(n_rows, "the number of wrench rows", low=2)
        n_joints = _checks.count(n_joints, "the number of joints")
        if n_rows not in (2, 3) or n_joints < n_rows:
            raise InvalidSettingError(
                f"need 2 or 3 wrench rows and n_joints >= rows; got {n_rows}, {n_joints}"
            )
        backend = backend or ("zonotope" if method == "minmax" else "daqp")
        if backend not in ("zonotope", "daqp", "osqp"):
            raise InvalidSettingError(
                f"unknown per-cycle back-end {backend!r}; use zonotope, daqp, osqp"
            )
        if backend == "zonotope" and method != "minmax":
            raise InvalidSettingError("the 'zonotope' back-end solves the min-max LP only")
        self.n, self.m = n_joints, n_rows
        self.limits = torque_limits(limits, n_joints)
        self.limits.require_zero()
        self.method, self.backend = method, backend
        self.regularisation = _checks.setting(regularisation, "the qp regularisation")
        self.strict = strict
        self.settings = dict(SETTINGS["osqp"] if settings is None else settings)
        self.warm_hits = 0
        self.cold_solves = 0
        lim = self.limits
        self._el = minmax.normalise(float(np.max(lim.magnitude, initial=0.0)))
        moving = np.flatnonzero(lim.hi > lim.lo)
        self._moving = [int(k) for k in moving]
        self._all_moving = len(self._moving) == n_joints
        self._lo = np.ldexp(lim.lo[moving], -self._el).tolist()
        self._hi = np.ldexp(lim.hi[moving], -self._el).tolist()
        self._facet: tuple[int, ...] | None = None
        self._x: np.ndarray | None = None
        self.walk_hits = 0
        self.full_solves = 0
        self.general_solves = 0
        self.last_path = ""
        self._checked_buffer: Any = _NO_BUFFER  # the last buffer solve_into checked
        self._lean = backend == "zonotope"
        if self._lean:
            self._setup_lean()
        if backend != "zonotope":
            self._setup_solver()

    @property
    def warm_span(self) -> tuple[int, ...] | None:
        """The joints (indices into the limits, i.e. the actuated order) that span the
        warm facet of the ``"zonotope"`` back-end, or None when there is none; the
        symbolic form of the warm check (:func:`~rppm_opt.problems.minmax.warm_facet_check`)
        takes them."""
        if self._facet is None:
            return None
        return tuple(self._moving[k] for k in self._facet)

    def reset(self) -> None:
        """Forget the warm start (the next cycle solves from scratch)."""
        self._facet = None
        self._pair = None
        self._x = None
        if self.backend == "osqp":
            self._setup_solver()

    # --- building (once) -------------------------------------------------------------

    def _setup_lean(self) -> None:
        """Per-layout constants of the per-cycle closed form (:meth:`solve_into`)."""
        n, mv = self.n, self._moving
        lo = [0.0] * n
        hi = [0.0] * n
        for x, k in enumerate(mv):
            lo[k], hi[k] = self._lo[x], self._hi[x]
        self._lo_n, self._hi_n = lo, hi  # by joint, scaled by 2^-el; locked joints 0
        self._big = max(max(hi, default=0.0), -min(lo, default=0.0))
        self._inv_el = math.ldexp(1.0, -self._el)
        self._shape = (self.m, n)
        self._wshape = (self.m,)
        self._t: list[float] = []
        self._general_result: Distribution | None = None
        self._pair: tuple[int, ...] | None = None  # the warm facet's spanning joints
        if self.m == 3:
            pairs = [(i, j) for x, i in enumerate(mv) for j in mv[x + 1 :]]
        else:
            pairs = [(i,) for i in mv]
        self._pairs = pairs
        self._others = {p: tuple(k for k in mv if k not in p) for p in pairs}
        self._index = {k: x for x, k in enumerate(mv)}

    def _set_pair(self, pair: tuple[int, ...]) -> None:
        """The warm facet from its spanning joints (joint indices)."""
        self._pair = pair
        ix = self._index
        self._facet = tuple(ix[k] for k in pair)

    def _set_facet(self, span: tuple[int, ...] | None) -> None:
        """The warm facet from spanning joints given as indices of the moving joints."""
        self._facet = span
        if self._lean:
            mv = self._moving
            ok = span is not None and len(span) == self.m - 1
            self._pair = tuple(mv[k] for k in span) if ok else None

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
            try:
                self._osqp.setup(P, prob.q, Cs, self._l, self._u, verbose=False, **self.settings)
            except Exception as exc:  # OSQP raises ValueError/TypeError on bad settings
                raise InvalidSettingError(
                    f"OSQP rejects the settings {self.settings!r}: {exc}"
                ) from exc

    # --- solving (every cycle) -------------------------------------------------------

    def solve(self, A: Any, wrench: Any) -> Distribution:
        """Distribute ``wrench`` with the wrench matrix ``A`` of this cycle.

        Same result and statuses as :func:`~rppm_opt.problems.distribution.distribute`
        with this solver's method; ``backend`` names the path that answered
        (``"zonotope-warm"`` for a warm facet hit, ``"zonotope"`` for the full closed form).

        Raises:
            NotNumericError: ``A`` or ``wrench`` is not numbers (a string, a ragged list).
            ShapeError: ``A`` or ``wrench`` of another layout (not ``(m, n)`` and ``(m,)``).
            NonFiniteInputError: NaN or infinity in ``A`` or ``wrench``.
            InfeasibleWrenchError, RankDeficientError, SolverError: With ``strict=True``,
                instead of the INFEASIBLE, SINGULAR and SOLVER_FAILURE statuses.
        """
        t0 = time.perf_counter()
        if self._lean:
            tau = np.empty(self.n)
            status, ratio, scale = self._lean_into(A, wrench, tau)
            path = self.last_path
            if path == "general":
                return self._general_result
            if path == "zero-wrench":
                at_limit: tuple[int, ...] = ()
                backend = path
            else:
                t = self._t
                at_limit = tuple([k for k in self._others[self._pair] if t[k]]) if scale else ()
                backend = "zonotope-warm" if path == "warm" else "zonotope"
            # the fields set directly: a frozen dataclass's __init__ costs ~2.5 us a call
            d = object.__new__(Distribution)
            d.__dict__.update(
                tau=tau, max_ratio=ratio, status=status, scale=scale, joints_at_limit=at_limit,
                iterations=None, solve_time=time.perf_counter() - t0, method=self.method,
                backend=backend,
            )  # fmt: skip
            return d
        if not (isinstance(A, np.ndarray) and A.dtype == float):
            A = _checks.as_float_array(A, "the wrench matrix")
        if not (isinstance(wrench, np.ndarray) and wrench.dtype == float):
            wrench = _checks.as_float_array(wrench, "the wrench")
        w = wrench
        if A.shape != (self.m, self.n) or w.shape != (self.m,):
            raise ShapeError(
                f"this solver takes A of shape {(self.m, self.n)} and a wrench of {self.m}, "
                f"got {A.shape} and {w.shape}"
            )
        flat = A.ravel().tolist()
        wl = w.tolist()
        if not (
            math.isfinite(sum(flat)) and math.isfinite(sum(wl))
        ):  # NaN or inf somewhere (or a sum that overflows): the full check names it
            _checks.wrench_matrix(A)
            _checks.vector(w, self.m, "wrench")
        if not any(wl):  # free motion: zero torques are the unique optimum of every method
            return Distribution(
                np.zeros(self.n), 0.0, Status.OPTIMAL, 1.0, (), None,
                time.perf_counter() - t0, self.method, "zero-wrench",
            )  # fmt: skip
        if self.backend == "zonotope":
            return self._closed_form(A, w, wl, flat, t0)
        return self._solve_workspace(A, w, t0)

    def solve_into(self, A: np.ndarray, wrench: np.ndarray, tau: np.ndarray) -> tuple:
        """The per-cycle min-max without a result object: the torques written into ``tau``.

        The same answer as :meth:`solve` (same torques, status, ratio and scale, the same warm
        facet carried to the next cycle, the same exceptions), for a caller that keeps its own
        buffers: no :class:`~rppm_opt.problems.distribution.Distribution` is built and
        nothing is timed. On the closed form (``method="minmax"``, ``backend="zonotope"``)
        a cycle takes one of these paths, named in :attr:`last_path` afterwards and
        counted:

        ``"warm"`` (:attr:`warm_hits`)
            The previous cycle's facet still certifies the optimum
            (:func:`~rppm_opt.problems.minmax.facet3`: primal feasible at ``s``, ``s`` the
            dual bound of its normal).
        ``"walk"`` (:attr:`walk_hits`, three rows)
            The warm facet failed because a spanning joint left its range: the wrench's ray
            left the facet across the ridge where that joint is at its limit, and a facet
            across that ridge (it keeps the other spanning joint) certifies the optimum.
        ``"full"`` (:attr:`full_solves`)
            One pass over every facet's dual bound ``|n . w| / h(n)``
            (:func:`~rppm_opt.problems.minmax.best3`, or
            :func:`~rppm_opt.problems.minmax.best2` for two rows), the largest one
            certified by the same check.
        ``"general"`` (:attr:`general_solves`)
            Everything the checks above do not certify (degenerate facets, zero columns in
            a spanning pair, wrenches outside the cone, magnitudes outside ``2^+-60``,
            ties at rounding level): the scalar closed form of :meth:`solve`.
        ``"zero-wrench"``
            ``w = 0``: zero torques.

        :attr:`cold_solves` counts the cycles that were not warm hits. The other back-ends
        go through :meth:`solve` and copy its torques.

        ``tau`` is checked the first time it is given (float64, shape ``(n,)``, writeable,
        elements that do not overlap; any memory order, so a view into a larger array
        works); a loop that passes the same buffer every cycle pays an identity test, not
        the check. A buffer changed in place after that (reshaped, made read-only) is not
        checked again.

        Args:
            A: The wrench matrix, a float ndarray of shape ``(m, n)`` (any memory order).
            wrench: The wrench, a float ndarray of shape ``(m,)``.
            tau: Float64 ndarray of shape ``(n,)``, overwritten with the torques (those of
                ``scale * wrench`` when INFEASIBLE).

        Returns:
            ``(status, max_ratio, scale)``: a :class:`~rppm_opt.problems.distribution.Status`
            and two floats, as the fields of the same name of :meth:`solve`'s result.

        Raises:
            ShapeError: ``A`` or ``wrench`` of another layout; ``tau`` not of shape ``(n,)``.
            InvalidInputError: ``tau`` not a float64 ndarray, read-only, or with
                overlapping elements (nothing is solved, the warm start is kept).
            NotNumericError, NonFiniteInputError: As :meth:`solve`.
            InfeasibleWrenchError, RankDeficientError, SolverError: With ``strict=True``,
                as :meth:`solve`.
        """
        if tau is not self._checked_buffer:
            self._check_buffer(tau)
        if self._lean:
            return self._lean_into(A, wrench, tau)
        d = self.solve(A, wrench)
        tau[:] = d.tau
        self.last_path = d.backend or ""
        return d.status, d.max_ratio, d.scale

    def _check_buffer(self, tau: Any) -> None:
        """Check an output buffer of :meth:`solve_into` and remember it as checked."""
        want = f"a writeable float64 ndarray of shape ({self.n},)"
        if not isinstance(tau, np.ndarray):
            raise InvalidInputError(
                f"solve_into writes the torques into {want}; got {type(tau).__name__} "
                f"{reprlib.repr(tau)}"
            )
        if tau.dtype != _F64:
            raise InvalidInputError(
                f"solve_into writes the torques into {want}; got dtype {tau.dtype} "
                f"(shape {tau.shape})"
            )
        if tau.shape != (self.n,):
            raise ShapeError(f"solve_into writes the torques into {want}; got shape {tau.shape}")
        if not tau.flags.writeable:
            raise InvalidInputError(
                f"solve_into writes the torques into {want}; got a read-only array "
                f"(shape {tau.shape})"
            )
        if self.n > 1 and abs(tau.strides[0]) < tau.itemsize:
            raise InvalidInputError(
                f"solve_into writes the torques into {want}; got elements that overlap in "
                f"memory (stride {tau.strides[0]} bytes)"
            )
        self._checked_buffer = tau

    def _lean_into(self, A, wrench, tau):
        """:meth:`solve_into` on the closed form; the general path's Distribution is kept in
        ``self._general_result`` for :meth:`solve`."""
        if not (A.__class__ is np.ndarray and A.dtype is _F64):
            A = _checks.as_float_array(A, "the wrench matrix")
        if not (wrench.__class__ is np.ndarray and wrench.dtype is _F64):
            wrench = _checks.as_float_array(wrench, "the wrench")
        n = self.n
        if A.shape != self._shape or wrench.shape != self._wshape:
            raise ShapeError(
                f"this solver takes A of shape {self._shape} and a wrench of {self.m}, "
                f"got {A.shape} and {wrench.shape}"
            )
        if self.m == 2:
            return self._lean_into2(A, wrench, tau)
        flat = A.ravel().tolist()
        w0, w1, w2 = wl = wrench.tolist()
        out = self._screen_into(A, wrench, wl, flat, w0 * w0 + w1 * w1 + w2 * w2, tau)
        if out is not None:
            return out
        r0, r1, r2 = flat[:n], flat[n : 2 * n], flat[2 * n :]
        t = [0.0] * n
        lo, hi, big, others = self._lo_n, self._hi_n, self._big, self._others
        pair = self._pair
        s = 0.0
        if pair is not None:
            s = minmax.facet3(r0, r1, r2, lo, hi, w0, w1, w2, *pair, others[pair], t, big)
            if s > 0.0:
                self.warm_hits += 1
                self.last_path = "warm"
            elif s < 0.0:  # a spanning joint left its range: the facet across that ridge
                keep = pair[1] if s == minmax.EXIT_I else pair[0]
                k = minmax.walk3(r0, r1, r2, lo, hi, w0, w1, w2, keep, others[pair], others)
                s = 0.0
                if k >= 0:
                    pair = (keep, k) if keep < k else (k, keep)
                    t = [0.0] * n
                    s = minmax.facet3(r0, r1, r2, lo, hi, w0, w1, w2, *pair, others[pair], t, big)
                    if s > 0.0:
                        self.walk_hits += 1
                        self.cold_solves += 1
                        self.last_path = "walk"
                        self._set_pair(pair)
        if not s > 0.0:
            pair = minmax.best3(r0, r1, r2, lo, hi, w0, w1, w2, self._pairs, others)
            if pair is not None:
                t = [0.0] * n
                s = minmax.facet3(r0, r1, r2, lo, hi, w0, w1, w2, *pair, others[pair], t, big)
            if not s > 0.0:
                return self._general_into(A, wrench, wl, flat, tau)
            self.full_solves += 1
            self.cold_solves += 1
            self.last_path = "full"
            self._set_pair(pair)
        return self._finish_into(s, t, tau, wl)

    def _lean_into2(self, A, wrench, tau):
        """:meth:`_lean_into` for two rows: the warm edge, else one pass over every edge's
        dual bound (:func:`~rppm_opt.problems.minmax.best2`), else the general path."""
        n = self.n
        flat = A.ravel().tolist()
        w0, w1 = wl = wrench.tolist()
        out = self._screen_into(A, wrench, wl, flat, w0 * w0 + w1 * w1, tau)
        if out is not None:
            return out
        r0, r1 = flat[:n], flat[n:]
        t = [0.0] * n
        lo, hi, big, others = self._lo_n, self._hi_n, self._big, self._others
        span = self._pair
        s = 0.0
        if span is not None:
            s = minmax.facet2(r0, r1, lo, hi, w0, w1, span[0], others[span], t, big)
            if s > 0.0:
                self.warm_hits += 1
                self.last_path = "warm"
        if not s > 0.0:
            span = minmax.best2(r0, r1, lo, hi, w0, w1, self._pairs, others)
            if span is not None:
                t = [0.0] * n
                s = minmax.facet2(r0, r1, lo, hi, w0, w1, span[0], others[span], t, big)
            if not s > 0.0:
                return self._general_into(A, wrench, wl, flat, tau)
            self.full_solves += 1
            self.cold_solves += 1
            self.last_path = "full"
            self._set_pair(span)
        return self._finish_into(s, t, tau, wl)

    def _screen_into(self, A, wrench, wl: list, flat: list, ww: float, tau: np.ndarray):
        """None when ``A`` (``flat``) and the wrench (``wl``, squared norm ``ww``) lie in the
        kernels' safe range (:data:`_SAFE`, :data:`_SAFE2`; NaN and inf fail it); otherwise
        the cycle's answer: no torques for a zero wrench (free motion), else the general
        path."""
        amax = max(flat)
        low = min(flat)
        if -low > amax:
            amax = -low
        finite = math.isfinite(sum(flat))
        if _SAFE[0] <= amax <= _SAFE[1] and _SAFE2[0] <= ww <= _SAFE2[1] and finite:
            return None
        if finite and not any(wl):
            tau[:] = 0.0
            self.last_path = "zero-wrench"
            return Status.OPTIMAL, 0.0, 1.0
        return self._general_into(A, wrench, wl, flat, tau)

    def _finish_into(self, s: float, t: list, tau: np.ndarray, wl: list) -> tuple:
        """Status, ratio and scale of a certified facet at ratio ``s`` (scaled limits)."""
        self._t = t
        ratio = s * self._inv_el
        if ratio <= 1.0 + CHECK_RTOL:
            tau[:] = t
            return Status.OPTIMAL, ratio, 1.0
        scale = minmax.ldexp(1.0 / s, self._el)  # 1 / ratio: the torques of scale * w
        if scale == 0.0:
            tau[:] = 0.0
            ratio = 0.0
        else:
            tau[:] = [x * scale for x in t]
            ratio = 1.0
        if self.strict:
            from rppm_opt.errors import InfeasibleWrenchError

            raise InfeasibleWrenchError(
                f"the wrench {wl} is beyond reach: torque ratio "
                f"{s * self._inv_el:.6g}; best reachable scale {scale:.6g}"
            )
        return Status.INFEASIBLE, ratio, scale

    def _general_into(self, A, w, wl, flat, tau) -> tuple:
        """:meth:`_general` for :meth:`_lean_into`: the torques into ``tau``, the result kept."""
        d = self._general_result = self._general(A, w, wl, flat)
        tau[:] = d.tau
        return d.status, d.max_ratio, d.scale

    def _general(self, A: np.ndarray, w: np.ndarray, wl: list, flat: list) -> Distribution:
        """The scalar closed form of :meth:`solve` (rare cycles), counted and named."""
        self.general_solves += 1
        self.last_path = "general"
        if not (math.isfinite(sum(flat)) and math.isfinite(sum(wl))):
            _checks.wrench_matrix(A)
            _checks.vector(w, self.m, "wrench")
        t0 = time.perf_counter()
        if not any(wl):
            self.general_solves -= 1
            self.last_path = "zero-wrench"
            return Distribution(
                np.zeros(self.n), 0.0, Status.OPTIMAL, 1.0, (), None,
                time.perf_counter() - t0, self.method, "zero-wrench",
            )  # fmt: skip
        return self._closed_form(A, w, wl, flat, t0, warm=False)

    def _closed_form(
        self, A: np.ndarray, w: np.ndarray, wl: list, flat: list, t0: float, warm: bool = True
    ) -> Distribution:
        m = self.m
        cols = A.T.tolist()
        if not self._all_moving:
            cols = [cols[k] for k in self._moving]
        amax = max(flat)
        low = min(flat)
        if -low > amax:
            amax = -low
        wmax = max(wl)
        low = min(wl)
        if -low > wmax:
            wmax = -low
        tau_exp = 0
        if amax == 0.0:
            return distribute(A, w, self.limits, "minmax", strict=self.strict)  # SINGULAR
        if not (_SAFE[0] <= amax <= _SAFE[1] and _SAFE[0] <= wmax <= _SAFE[1]):
            ea, fw = minmax.normalise(amax), minmax.normalise(wmax)
            cols = [[minmax.ldexp(x, -ea) for x in c] for c in cols]
            wl = [minmax.ldexp(x, -fw) for x in wl]
            tau_exp = fw - ea
        lo, hi = self._lo, self._hi
        ans = None
        backend = "zonotope-warm"
        if self._facet is not None and warm:
            ans = minmax.warm_answer(cols, lo, hi, wl, m, self._facet)
        if ans is None:
            backend = "zonotope"
            self.cold_solves += 1
            ans = minmax.solve(cols, lo, hi, wl, m)
            self._set_facet(ans.span if ans.status == "ok" and len(ans.span) == m - 1 else None)
        else:
            self.warm_hits += 1
        if ans.status == minmax.CONE and self._spans(A):
            return _finish(
                A, w, self.limits, np.zeros(self.n), Status.INFEASIBLE, 0.0, None, t0,
                self.method, backend, self.strict,
                f"the wrench {w.tolist()} is outside the cone of the reachable set: no "
                "scaled copy of it is reachable (best reachable scale 0)",
            )  # fmt: skip
        if ans.status != "ok":  # the joints with a range do not span the wrench space
            return distribute(A, w, self.limits, "minmax", strict=self.strict)
        s1 = ans.s
        ratio_exp = tau_exp - self._el
        ratio = minmax.ldexp(s1, ratio_exp)
        tau = np.zeros(self.n)
        t1 = ans.tau
        span = ans.span
        mov = self._moving
        at_limit = tuple(mov[k] for k, t in enumerate(t1) if t != 0.0 and k not in span)
        if ratio <= 1.0 + CHECK_RTOL:
            status, scale = Status.OPTIMAL, 1.0
            vals = t1 if tau_exp == 0 else [minmax.ldexp(x, tau_exp) for x in t1]
        else:
            status = Status.INFEASIBLE
            scale = minmax.ldexp(1.0 / s1, -ratio_exp)
            vals = [minmax.ldexp(x / s1, self._el) for x in t1]
            ratio = 1.0
            if scale == 0.0:
                vals, ratio, at_limit = [0.0] * len(t1), 0.0, ()
        if self._all_moving:
            tau = np.array(vals)
        else:
            tau[self._moving] = vals
        result = Distribution(
            tau=tau,
            max_ratio=ratio,
            status=status,
            scale=scale,
            joints_at_limit=at_limit,
            iterations=None,
            solve_time=time.perf_counter() - t0,
            method=self.method,
            backend=backend,
        )
        if status is Status.INFEASIBLE and self.strict:
            from rppm_opt.errors import InfeasibleWrenchError

            raise InfeasibleWrenchError(
                f"the wrench {w.tolist()} is beyond reach: torque ratio "
                f"{minmax.ldexp(s1, ratio_exp):.6g}; best reachable scale {scale:.6g}"
            )
        return result

    def _spans(self, A: np.ndarray) -> bool:
        """True when the columns with a torque range span the wrench space (rare path)."""
        act = (self.limits.hi > self.limits.lo) & np.any(A != 0.0, axis=0)
        scale = float(np.max(np.abs(A)))
        return _checks.rank(A[:, act] / scale) == self.m if act.any() else False

    def _solve_workspace(self, A: np.ndarray, w: np.ndarray, t0: float) -> Distribution:
        n, m = self.n, self.m
        active = self.limits.hi > self.limits.lo
        if _checks.rank(A[:, active]) < m:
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
            try:
                self._osqp.update(Ax=self._Cdata, l=self._l, u=self._u)
                res = self._osqp.solve(raise_error=False)
            except Exception:  # an update OSQP rejects: rebuild and solve cold
                found, x, iterations = False, None, None
                self._setup_solver()
            else:
                x = res.x
                found = res.info.status_val in (1, 2) and x is not None
                iterations = int(res.info.iter)
        tau = None
        if found and x is not None and np.isfinite(x).all() and residual_ok(A, x[:n], w):
            cand = _snap(_project(A, np.asarray(x, dtype=float)[:n], w, active), self.limits)
            if residual_ok(A, cand, w) and np.isfinite(self.limits.ratio(cand)):
                tau = cand
        if tau is None:  # the workspace's answer does not check out: solve this one cold
            self.cold_solves += 1
            self._x = None
            return distribute(A, w, self.limits, self.method, strict=self.strict)
        self._x = np.array(x, dtype=float)
        return _finish(A, w, self.limits, tau, Status.OPTIMAL, 1.0, iterations, t0, self.method,
                       self.backend, self.strict, "")  # fmt: skip
