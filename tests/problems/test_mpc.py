"""The horizon QP of the task-space MPC against independent references.

- the first input against the same optimal-control problem written with the states as
  variables and the dynamics as equalities (not condensed), solved by Clarabel;
- without active constraints, the first input against the closed-form discrete LQR gain;
- the symbolic zonotope facets against an LP support value per normal and against
  :func:`wrench_zonotope`'s membership;
- an infeasible stage named by its index; bad settings named with their value.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
import qpsolvers
import scipy.sparse as sp
from scipy.linalg import solve_discrete_are
from scipy.optimize import linprog

from rppm_opt.errors import InvalidSettingError
from rppm_opt.problems.capability import wrench_zonotope
from rppm_opt.problems.mpc import (
    HorizonQP,
    HorizonWeights,
    critically_damped_weights,
    facet_count,
    zonotope_facets,
)

M, N, DT = 3, 8, 2e-3


def _stage_data(rng, n_stages, K, scale=1.0):
    G = rng.normal(size=(n_stages, K, M))
    g = rng.uniform(0.5, 1.5, size=(n_stages, K)) * scale
    return G, g


def _sparse_reference(qp: HorizonQP, z0, G, g) -> np.ndarray:
    """The same problem with states as variables: ``v = (z_0..z_N, nu_0..nu_{N-1})``,
    ``z_0`` fixed, ``z_{k+1} = Ad z_k + Bd nu_k``, Clarabel through qpsolvers."""
    nx, m, n_st = 2 * M, M, qp.N
    nz = (n_st + 1) * nx
    nv = nz + n_st * m
    P = np.zeros((nv, nv))
    for k in range(n_st):
        P[k * nx : (k + 1) * nx, k * nx : (k + 1) * nx] = 2 * qp.Q
        P[nz + k * m : nz + (k + 1) * m, nz + k * m : nz + (k + 1) * m] = 2 * qp.R
    P[n_st * nx : nz, n_st * nx : nz] = 2 * solve_discrete_are(qp.Ad, qp.Bd, qp.Q, qp.R)
    Aeq = np.zeros(((n_st + 1) * nx, nv))
    beq = np.zeros((n_st + 1) * nx)
    Aeq[:nx, :nx] = np.eye(nx)
    beq[:nx] = z0
    for k in range(n_st):
        r = (k + 1) * nx
        Aeq[r : r + nx, (k + 1) * nx : (k + 2) * nx] = np.eye(nx)
        Aeq[r : r + nx, k * nx : (k + 1) * nx] = -qp.Ad
        Aeq[r : r + nx, nz + k * m : nz + (k + 1) * m] = -qp.Bd
    rows = []
    for k in range(G.shape[0]):
        block = np.zeros((G.shape[1], nv))
        block[:, nz + k * m : nz + (k + 1) * m] = G[k]
        rows.append(block)
    Gin = np.vstack(rows)
    v = qpsolvers.solve_qp(
        sp.csc_matrix(P), np.zeros(nv), sp.csc_matrix(Gin), g.reshape(-1),
        sp.csc_matrix(Aeq), beq, solver="clarabel",
        tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12,
    )  # fmt: skip
    assert v is not None
    return v[nz:].reshape(n_st, m)


@pytest.mark.parametrize("solver", ["daqp", "qpoases"])
def test_first_input_matches_clarabel_on_the_uncondensed_problem(solver):
    rng = np.random.default_rng(3)
    K, Nc = 12, 5
    qp = HorizonQP(M, N, DT, K, critically_damped_weights(20.0, M), solver, constrained=Nc)
    for trial in range(4):
        G, g = _stage_data(rng, Nc, K, scale=20.0)
        z0 = rng.normal(size=2 * M) * np.array([2e-3] * M + [5e-2] * M)
        ans = qp.solve(z0, G, g)
        assert ans.success
        ref = _sparse_reference(qp, z0, G, g)
        # the case has active constraints (else it would only test the LQR)
        active = np.einsum("nkm,nm->nk", G, ref[:Nc]) > g - 1e-7
        assert trial > 0 or active.any()
        np.testing.assert_allclose(ans.nu[0], ref[0], atol=1e-6, rtol=0)
        np.testing.assert_allclose(ans.nu, ref, atol=1e-5, rtol=0)
        assert qp.violation(ans.nu, G, g) <= 1e-9


def test_unconstrained_first_input_is_the_lqr_gain():
    w = HorizonWeights((4.0e6, 1.0e6, 2.0e5), (3.0e3, 1.0e3, 5.0e2), (1.0, 2.0, 0.5))
    qp = HorizonQP(M, 6, DT, 0, w)
    Ad = np.block([[np.eye(M), DT * np.eye(M)], [np.zeros((M, M)), np.eye(M)]])
    Bd = np.vstack([0.5 * DT**2 * np.eye(M), DT * np.eye(M)])
    Q = np.diag(np.concatenate([w.position, w.velocity]))
    R = np.diag(w.input)
    P = solve_discrete_are(Ad, Bd, Q, R)
    K_lqr = np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)
    z0 = np.array([1e-3, -2e-3, 4e-3, 0.02, 0.0, -0.05])
    ans = qp.solve(z0, np.zeros((qp.Nc, 0, M)), np.zeros((qp.Nc, 0)))
    assert ans.success
    np.testing.assert_allclose(ans.nu[0], -K_lqr @ z0, rtol=1e-8, atol=1e-9)


def test_critically_damped_rule_gives_the_double_pole():
    """The continuous LQR of e'' = nu with the rule's weights: gains (w^2, 2 w)."""
    from scipy.linalg import solve_continuous_are

    f = 7.0
    wts = critically_damped_weights(f, 1)
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    P = solve_continuous_are(A, B, np.diag([wts.position[0], wts.velocity[0]]), np.eye(1))
    wn = 2 * np.pi * f
    np.testing.assert_allclose((B.T @ P).ravel(), [wn**2, 2 * wn], rtol=1e-9)


@pytest.mark.parametrize("n", [3, 4, 6])
def test_symbolic_facets_are_the_zonotope(n):
    rng = np.random.default_rng(n)
    A = rng.normal(size=(3, n))
    lo, hi = -rng.uniform(1, 3, n), rng.uniform(1, 3, n)
    As = ca.SX.sym("A", 3, n)
    f = ca.Function("f", [As], list(zonotope_facets(As, lo, hi)))
    Nn, h = (np.array(v) for v in f(A))
    h = h.ravel()
    assert Nn.shape == (facet_count(3, n), 3)
    for k in range(Nn.shape[0]):  # each row is supporting: its offset is the LP's maximum
        res = linprog(-(Nn[k] @ A), bounds=list(zip(lo, hi, strict=True)), method="highs")
        assert h[k] == pytest.approx(-res.fun, rel=1e-9, abs=1e-9)
    Z = wrench_zonotope(A, (lo, hi))
    for w in rng.normal(size=(300, 3)) * 3.0:
        inside = np.max(Nn @ w - h) <= 0
        if abs(Z.gauge(w)[0] - 1.0) > 1e-6:  # away from the boundary
            assert inside == Z.contains(w)


def test_infeasible_stage_is_named():
    rng = np.random.default_rng(5)
    K, Nc = 4, 4
    qp = HorizonQP(M, N, DT, K, critically_damped_weights(10.0, M), constrained=Nc)
    G, g = _stage_data(rng, Nc, K)
    G[2, 0], G[2, 1] = [1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]  # nu_x <= -1 and nu_x >= 1
    g[2, 0] = g[2, 1] = -1.0
    ans = qp.solve(np.zeros(2 * M), G, g)
    assert not ans.success
    assert qp.infeasible_stage(G, g) == 2
    G2, g2 = _stage_data(rng, Nc, K)
    assert qp.infeasible_stage(G2, g2) is None


@pytest.mark.parametrize("horizon", [0, -3, 2.5, True])
def test_bad_horizon_names_the_value(horizon):
    with pytest.raises(InvalidSettingError, match=f"horizon.*{horizon!r}"):
        HorizonQP(M, horizon, DT, 0, critically_damped_weights(5.0, M))


@pytest.mark.parametrize(
    ("weights", "value"),
    [
        (HorizonWeights((1.0,) * 3, (0.0, 1.0, 1.0), (1.0,) * 3), "[0.0, 1.0, 1.0]"),
        (HorizonWeights((1.0,) * 3, (1.0,) * 3, (-1.0, 1.0, 1.0)), "[-1.0, 1.0, 1.0]"),
    ],
)
def test_non_positive_weights_name_the_value(weights, value):
    with pytest.raises(InvalidSettingError, match=rf"weights must be positive.*{value}"):
        HorizonQP(M, 5, DT, 0, weights)


def test_bad_step_bandwidth_solver():
    w = critically_damped_weights(5.0, M)
    with pytest.raises(InvalidSettingError, match=r"0\.0"):
        HorizonQP(M, 5, 0.0, 0, w)
    with pytest.raises(InvalidSettingError, match="-2"):
        critically_damped_weights(-2, M)
    with pytest.raises(InvalidSettingError, match="'nope'"):
        HorizonQP(M, 5, DT, 0, w, solver="nope")
    with pytest.raises(InvalidSettingError, match="7"):
        HorizonQP(M, 5, DT, 3, w, constrained=7)
