"""The horizon QP of a task-space MPC, robot-agnostic: stage data in, the inputs out.

The tracking error of a task-space motion ``x`` (``m`` = 3 pose components, 2 for a point)
about its desired motion ``x_d`` is carried as the state ``z = (e, edot)``, ``e = x - x_d``,
and the input is the error's acceleration ``nu = xdd - xdd_d``. Over one stage of length
``dt`` held constant (zero-order hold) this is the exact double integrator, per axis,

    z_{k+1} = Ad z_k + Bd nu_k,   Ad = [[I, dt I], [0, I]],   Bd = [[dt^2/2 I], [dt I]],

so the dynamics of the horizon are the same at every stage and every cycle. What the
machine's dynamics change along the motion (the mass matrix, the velocity terms, the
reachable wrenches) enters the constraints: the wrench of stage ``k`` is
``w_k = w0_k + M_k nu_k`` and must lie in the stage's wrench zonotope ``{w : N_k w <= h_k}``
(:mod:`rppm_opt.problems.capability`), i.e.

    G_k nu_k <= g_k,   G_k = N_k M_k,   g_k = h_k - N_k w0_k.

The caller forms ``G_k`` and ``g_k`` from its model (:func:`zonotope_facets` gives ``N_k``,
``h_k`` in CasADi symbols); this module only needs them as numbers.

The cost is ``sum_{k<N} z_k' Q z_k + nu_k' R nu_k + z_N' P z_N`` with diagonal ``Q``, ``R``
and ``P`` the discrete LQR's Riccati solution of the same stage (so that without active
constraints the first input is the infinite-horizon LQR's, whatever the horizon). With
the states eliminated (condensing: ``z = Phi z_0 + Gamma nu``) the QP in the ``N m``
inputs has a constant Hessian, a gradient linear in ``z_0`` and a block-diagonal constraint
matrix, one ``(K, m)`` block per stage:

    min_nu  nu' H nu / 2 + (F z_0)' nu   s.t.  blockdiag(G_k) nu <= g.

:class:`HorizonQP` builds it once as a CasADi function around ``casadi.conic`` (DAQP, a dual
active-set solver for small dense QPs, by default; OSQP, qpOASES and QRQP also) and solves
it per cycle through preallocated buffers, warm-started from the previous solution shifted
by one stage. A cycle whose unconstrained minimiser (the LQR's inputs) meets every row is
answered by it without the solver: that is the convex QP's optimum.
:meth:`HorizonQP.infeasible_stage` names the first stage whose own constraints admit no
input (an LP per stage, HiGHS), for the caller's log.
"""

from __future__ import annotations

import math
import numbers
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.linalg import solve_discrete_are
from scipy.optimize import linprog

from rppm_opt.errors import InvalidSettingError, ShapeError

__all__ = [
    "HORIZON_SOLVERS",
    "HorizonAnswer",
    "HorizonQP",
    "HorizonWeights",
    "critically_damped_weights",
    "double_integrator",
    "facet_count",
    "zonotope_facets",
]

#: The ``casadi.conic`` plug-ins :class:`HorizonQP` accepts, and their quiet options.
HORIZON_SOLVERS = {
    "daqp": {},
    "osqp": {"osqp": {"verbose": False, "eps_abs": 1e-9, "eps_rel": 1e-9, "polishing": True,
                      "max_iter": 20000}, "warm_start_primal": True, "warm_start_dual": True},
    "qpoases": {"printLevel": "none", "sparse": False},
    "qrqp": {"print_iter": False, "print_header": False, "print_info": False},
}  # fmt: skip

#: A facet normal whose cross product is below this fraction of its columns' lengths is
#: dropped (zero row, zero offset): the two columns are parallel and span no facet.
PARALLEL_RTOL = 1e-9


@dataclass(frozen=True)
class HorizonWeights:
    """Diagonal weights of the horizon cost, per axis (``m`` values each).

    Attributes:
        position: weight of ``e`` (1/s^4 per unit of input weight).
        velocity: weight of ``edot`` (1/s^2 per unit of input weight).
        input: weight of ``nu``.
    """

    position: tuple[float, ...]
    velocity: tuple[float, ...]
    input: tuple[float, ...]


def critically_damped_weights(bandwidth_hz: float, m: int) -> HorizonWeights:
    """Weights whose LQR is the critically damped double integrator at ``bandwidth_hz``.

    For ``e'' = nu`` with cost ``q_p e^2 + q_v edot^2 + nu^2`` the continuous LQR gives
    ``nu = -sqrt(q_p) e - sqrt(q_v + 2 sqrt(q_p)) edot``; ``q_p = w^4``, ``q_v = 2 w^2``
    make it ``-w^2 e - 2 w edot``, both poles at ``-w`` (``w = 2 pi bandwidth_hz``). The
    discrete stage moves the poles by ``O(w dt)``.
    """
    if not (isinstance(bandwidth_hz, numbers.Real) and bandwidth_hz > 0):
        raise InvalidSettingError(f"the bandwidth must be positive (Hz), got {bandwidth_hz!r}")
    w = 2.0 * math.pi * float(bandwidth_hz)
    return HorizonWeights((w**4,) * m, (2.0 * w * w,) * m, (1.0,) * m)


def double_integrator(m: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(Ad, Bd)`` of ``m`` double integrators over a zero-order-hold stage ``dt``."""
    eye = np.eye(m)
    Ad = np.block([[eye, dt * eye], [np.zeros((m, m)), eye]])
    Bd = np.vstack([0.5 * dt * dt * eye, dt * eye])
    return Ad, Bd


def facet_count(m: int, n: int) -> int:
    """Candidate facets of an ``m``-row wrench zonotope of ``n`` columns (both signs)."""
    return n * (n - 1) if m == 3 else 2 * n


def zonotope_facets(A, lo, hi):
    """Facets ``(N, h)`` of ``{A tau : lo <= tau <= hi}`` in CasADi symbols (SX or MX).

    Every candidate facet of :func:`rppm_opt.problems.capability.wrench_zonotope`, in a
    fixed order (for ``m = 3`` the pair ``(i, j)``, ``i < j``, normal ``a_i x a_j``
    normalised, then the same with the opposite sign; for ``m = 2`` the normal
    perpendicular to each column), so that the number of rows does not depend on the
    pose. The offset is the support value ``h = n . A c + sum_k |n . a_k| r_k`` (``c`` the
    mid-range, ``r`` the half-range), so each row is a supporting half-space; a pair of
    parallel columns gives a zero row with a zero offset. An empty box (``lo > hi`` on
    some joint, e.g. a drive whose friction exceeds its limit) gives rows whose opposite
    offsets sum below zero, an empty set.

    Args:
        A: ``(m, n)`` wrench matrix, ``m`` = 3 or 2.
        lo, hi: ``(n,)`` bounds (symbols or numbers).

    Returns:
        ``(N, h)``: ``(K, m)`` normals and ``(K,)`` offsets, ``K`` = :func:`facet_count`.
    """
    m, n = A.shape
    if m not in (2, 3):
        raise ShapeError(f"a wrench matrix has 2 or 3 rows, got {m}")
    lo, hi = _column(lo, n), _column(hi, n)
    c, r = 0.5 * (lo + hi), 0.5 * (hi - lo)
    rows = []
    if m == 3:
        for i in range(n):
            for j in range(i + 1, n):
                ai, aj = A[:, i], A[:, j]
                v = ca.cross(ai, aj)
                nv = ca.norm_2(v)
                keep = nv > PARALLEL_RTOL * ca.norm_2(ai) * ca.norm_2(aj)
                rows.append(ca.if_else(keep, v / ca.if_else(keep, nv, 1.0), ca.DM.zeros(3)).T)
    else:
        for i in range(n):
            v = ca.vertcat(-A[1, i], A[0, i])
            nv = ca.norm_2(v)
            rows.append(ca.if_else(nv > 0, v / ca.if_else(nv > 0, nv, 1.0), ca.DM.zeros(2)).T)
    U = ca.vcat(rows)
    N = ca.vertcat(U, -U)
    P = N @ A
    h = P @ c + ca.fabs(P) @ r
    return N, h


def _column(v, n: int):
    if isinstance(v, ca.SX | ca.MX | ca.DM):
        return ca.vec(v)
    return ca.DM(np.broadcast_to(np.asarray(v, dtype=float), (n,)).copy())


@dataclass
class HorizonAnswer:
    """One solve of the horizon QP.

    Attributes:
        nu: ``(N, m)`` inputs of every stage (the first row is applied).
        success: the solver reports an optimal solution.
        status: the solver's return status (text).
        solve_s: wall time of the solve, s.
        cost: the QP's objective ``nu' H nu / 2 + (F z_0)' nu``.
    """

    nu: np.ndarray
    success: bool
    status: str
    solve_s: float
    cost: float


class HorizonQP:
    """The condensed horizon QP (see the module docstring), built once.

    Args:
        m: task-space dimension (3, or 2 for a point).
        horizon: number of stages ``N`` (a positive integer).
        step: stage length ``dt``, s.
        facets: constraint rows per stage ``K`` (0: unconstrained).
        constrained: how many of the first stages carry the ``K`` rows (None: all); the
            later ones only add cost (their dynamics need no model).
        weights: the cost's diagonal weights (:func:`critically_damped_weights`).
        solver: a ``casadi.conic`` plug-in of :data:`HORIZON_SOLVERS`.
        options: further options of the plug-in.

    Raises:
        InvalidSettingError: a horizon that is not a positive integer, a non-positive step or
            weight, an unknown solver; each naming the value.
    """

    def __init__(
        self,
        m: int,
        horizon: int,
        step: float,
        facets: int,
        weights: HorizonWeights,
        solver: str = "daqp",
        options: dict | None = None,
        constrained: int | None = None,
    ) -> None:
        if isinstance(horizon, bool) or not isinstance(horizon, numbers.Integral) or horizon < 1:
            raise InvalidSettingError(
                f"the horizon must be a positive number of stages, got {horizon!r}"
            )
        if not (isinstance(step, numbers.Real) and math.isfinite(step) and step > 0):
            raise InvalidSettingError(f"the stage length must be a positive time (s), got {step!r}")
        if solver not in HORIZON_SOLVERS:
            raise InvalidSettingError(
                f"unknown horizon QP solver {solver!r}: choose one of {sorted(HORIZON_SOLVERS)}"
            )
        self.m, self.N, self.dt, self.K = int(m), int(horizon), float(step), int(facets)
        if constrained is None:
            constrained = self.N
        if (isinstance(constrained, bool) or not isinstance(constrained, numbers.Integral)
                or not 1 <= constrained <= self.N):  # fmt: skip
            raise InvalidSettingError(
                f"the constrained stages must be 1 to the horizon {self.N}, got {constrained!r}"
            )
        self.Nc = int(constrained)
        self.weights = weights
        q_p, q_v, r = (self._positive(name, getattr(weights, name))
                       for name in ("position", "velocity", "input"))  # fmt: skip
        self.solver_name = solver
        m, N, K = self.m, self.N, self.K
        nx = 2 * m
        Ad, Bd = double_integrator(m, self.dt)
        Q = np.diag(np.concatenate([q_p, q_v]))
        R = np.diag(r)
        P = solve_discrete_are(Ad, Bd, Q, R)
        self.Ad, self.Bd, self.Q, self.R, self.P = Ad, Bd, Q, R, P
        # condensing: z_k = Ad^k z0 + sum_{j<k} Ad^{k-1-j} Bd nu_j, k = 0..N
        Phi = np.zeros(((N + 1) * nx, nx))
        Gam = np.zeros(((N + 1) * nx, N * m))
        Ak = np.eye(nx)
        for k in range(N + 1):
            Phi[k * nx : (k + 1) * nx] = Ak
            Ak = Ad @ Ak
            for j in range(k):
                Gam[k * nx : (k + 1) * nx, j * m : (j + 1) * m] = (
                    np.linalg.matrix_power(Ad, k - 1 - j) @ Bd
                )
        Qbar = np.zeros(((N + 1) * nx, (N + 1) * nx))
        for k in range(N):
            Qbar[k * nx : (k + 1) * nx, k * nx : (k + 1) * nx] = Q
        Qbar[N * nx :, N * nx :] = P
        Rbar = np.kron(np.eye(N), R)
        H = 2.0 * (Gam.T @ Qbar @ Gam + Rbar)
        self.H = 0.5 * (H + H.T)
        self.F = 2.0 * Gam.T @ Qbar @ Phi
        self.Phi, self.Gamma = Phi, Gam
        self.constant = lambda z0: float(z0 @ Phi.T @ Qbar @ Phi @ z0)
        # the QP as one function: (z0, G nonzeros, g, warm start) -> (nu, lam_a, cost)
        Nc = self.Nc
        blocks = [ca.Sparsity.dense(K, m)] * Nc
        if K:
            self.a_sparsity = ca.horzcat(ca.diagcat(*blocks), ca.Sparsity(Nc * K, (N - Nc) * m))
        else:
            self.a_sparsity = ca.Sparsity(0, N * m)
        opts = dict(HORIZON_SOLVERS[solver])
        opts.update(options or {})
        opts.setdefault("error_on_fail", False)
        self.conic = ca.conic(
            f"mpc_qp_{solver}", solver,
            {"h": ca.Sparsity.dense(N * m, N * m), "a": self.a_sparsity}, opts,
        )  # fmt: skip
        # per cycle the solver is evaluated through its own buffers (its stats stay
        # readable): the constant Hessian and bounds written once, the rest per solve
        f = self.conic
        self._buffer, self._eval = f.buffer()
        self.inputs, self.outputs = {}, {}
        for i in range(f.n_in()):
            arr = np.zeros(f.nnz_in(i))
            self._buffer.set_arg(i, arr)
            self.inputs[f.name_in(i)] = arr
        for i in range(f.n_out()):
            arr = np.zeros(f.nnz_out(i))
            self._buffer.set_res(i, arr)
            self.outputs[f.name_out(i)] = arr
        self.inputs["h"][:] = self.H.ravel(order="F")
        self.inputs["lba"][:] = -np.inf
        self.inputs["lbx"][:] = -np.inf
        self.inputs["ubx"][:] = np.inf
        self.z0 = np.zeros(nx)
        self.L = -np.linalg.solve(self.H, self.F)  # the unconstrained minimiser's map
        self._free = np.zeros(N * m)
        self.unconstrained = 0  # solves the unconstrained minimiser answered
        self._nu = self.outputs["x"].reshape(N, m)  # a view
        self.solves = 0

    @staticmethod
    def _positive(name: str, value) -> np.ndarray:
        v = np.asarray(value, dtype=float).ravel()
        if v.size == 0 or not np.all(np.isfinite(v)) or np.any(v <= 0):
            raise InvalidSettingError(
                f"the horizon's {name} weights must be positive, got {np.asarray(value).tolist()!r}"
            )
        return v

    # -- per cycle -------------------------------------------------------------------------
    def stage_nonzeros(self, G: np.ndarray) -> np.ndarray:
        """``(Nc, K, m)`` stage blocks as the constraint matrix's nonzeros (stage by stage,
        each block column-major)."""
        return np.ascontiguousarray(np.transpose(G, (0, 2, 1))).reshape(-1)

    def solve(self, z0, G, g, warm: bool = True) -> HorizonAnswer:
        """Solve for state ``z0`` (``2m``), blocks ``G`` ``(Nc, K, m)`` and bounds ``g``
        ``(Nc, K)`` of the constrained stages; warm-started from the previous solution
        shifted by one stage."""
        inp = self.inputs
        self.z0[:] = z0
        inp["a"][:] = self.stage_nonzeros(np.asarray(G, dtype=float))
        inp["uba"][:] = np.asarray(g, dtype=float).reshape(-1)
        return self.solve_loaded(warm)

    def solve_loaded(self, warm: bool = True) -> HorizonAnswer:
        """:meth:`solve` on the data already written: :attr:`z0`, and the solver's inputs
        ``a`` (:meth:`stage_nonzeros`) and ``uba`` (``g``) in :attr:`inputs`.

        The unconstrained minimiser ``-H^-1 F z0`` (one matrix-vector product) is checked
        against every row first: where it satisfies them all it is the QP's optimum (the
        problem is convex) and the solver is not called (``status`` ``"unconstrained"``);
        otherwise the solver runs, warm-started."""
        inp, out = self.inputs, self.outputs
        m, K, Nc = self.m, self.K, self.Nc
        t0 = time.perf_counter()
        free = self._free
        np.dot(self.L, self.z0, out=free)
        if K:
            blocks = inp["a"].reshape(Nc, m, K)
            lhs = np.einsum("nik,ni->nk", blocks, free[: Nc * m].reshape(Nc, m))
            fits = bool(np.all(lhs.reshape(-1) <= inp["uba"]))
        else:
            fits = True
        if fits and np.all(np.isfinite(free)):
            out["x"][:] = free
            out["lam_a"][:] = 0.0
            self.solves += 1
            self.unconstrained += 1
            dt = time.perf_counter() - t0
            return HorizonAnswer(self._nu, True, "unconstrained", dt, float("nan"))
        if warm and self.solves:
            inp["x0"][:-m] = out["x"][m:]
            inp["x0"][-m:] = out["x"][-m:]
            if K:
                inp["lam_a0"][:-K] = out["lam_a"][K:]
                inp["lam_a0"][-K:] = 0.0
        else:
            inp["x0"][:] = 0.0
            inp["lam_a0"][:] = 0.0
        np.dot(self.F, self.z0, out=inp["g"])
        self._eval()
        dt = time.perf_counter() - t0
        self.solves += 1
        stats = self._buffer.stats()
        ok = bool(stats.get("success", False)) and bool(np.all(np.isfinite(out["x"])))
        return HorizonAnswer(self._nu, ok, str(stats.get("return_status", "")), dt,
                             float(out["cost"][0]))  # fmt: skip

    # -- references and diagnosis ------------------------------------------------------------
    def dense(self, z0, G, g) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(H, f, Gm, g)`` of the condensed QP ``min nu' H nu / 2 + f' nu, Gm nu <= g``."""
        G = np.asarray(G, dtype=float)
        Gm = np.zeros((self.Nc * self.K, self.N * self.m))
        for k in range(self.Nc):
            Gm[k * self.K : (k + 1) * self.K, k * self.m : (k + 1) * self.m] = G[k]
        return self.H, self.F @ np.asarray(z0, dtype=float), Gm, np.asarray(g).reshape(-1)

    def violation(self, nu, G, g) -> float:
        """Largest ``G_k nu_k - g_k`` over every stage and row (``<= 0`` within them)."""
        nu = np.asarray(nu, dtype=float).reshape(self.N, self.m)[: self.Nc]
        G, g = np.asarray(G, dtype=float), np.asarray(g, dtype=float)
        if self.K == 0:
            return -np.inf
        return float(np.max(np.einsum("nkm,nm->nk", G, nu) - g))

    def infeasible_stage(self, G, g) -> int | None:
        """The first stage whose own rows ``G_k nu <= g_k`` admit no ``nu`` (an LP feasibility
        problem per stage, HiGHS), or None: every stage is feasible on its own (the stages
        share no constraint, so the QP is then feasible)."""
        G, g = np.asarray(G, dtype=float), np.asarray(g, dtype=float)
        if not (np.all(np.isfinite(G)) and np.all(np.isfinite(g))):
            bad = ~(np.all(np.isfinite(G), axis=(1, 2)) & np.all(np.isfinite(g), axis=1))
            return int(np.flatnonzero(bad)[0])
        for k in range(self.Nc):
            if self.K == 0:
                return None
            res = linprog(np.zeros(self.m), A_ub=G[k], b_ub=g[k], bounds=[(None, None)] * self.m,
                          method="highs")  # fmt: skip
            if res.status == 2:
                return k
        return None
