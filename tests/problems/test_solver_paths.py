"""The per-cycle min-max paths (warm facet, walk across a ridge, full pass, general closed
form) and ``solve_into``, each answer against an independent HiGHS LP.

The LP and the comparison are those of ``test_properties_distribution`` (written there,
not taken from the library). Example counts: ``RPPM_HYPOTHESIS_EXAMPLES``.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import rppm_opt as ro
from rppm_opt.errors import InvalidInputError, NonFiniteInputError, RankDeficientError, ShapeError
from rppm_opt.problems import Distribution, DistributionSolver, Status, distribute
from tests.problems.lp_oracle import exact_gauge
from tests.problems.test_properties_distribution import (
    COMMON,
    EXAMPLES,
    _check_against_lp,
    _reference,
    cases,
)

PATHS = ("warm", "walk", "full", "general", "zero-wrench")


class _Into:
    """``solve_into``'s answer with the fields the LP comparison reads."""

    def __init__(self, solver, A, w):
        self.tau = np.full(solver.n, np.nan)
        self.status, self.max_ratio, self.scale = solver.solve_into(A, w, self.tau)
        self.path = solver.last_path


def _thesis_motion(cycles: int, seed: int):
    """The thesis 8-bar's wrench matrices on small loops with a far jump (and a flipped
    wrench) every 97 cycles."""
    robot = ro.RPPM.thesis()
    rng = np.random.default_rng(seed)
    As, ws = [], []
    sign = 1.0
    centre = np.array([0.25, 0.18, -np.pi / 12])
    for k in range(cycles):
        if k % 97 == 0:
            sign = -sign
            while True:
                c = np.array([0.25, 0.18, -np.pi / 12]) + rng.uniform(
                    [-0.06, -0.05, -0.3], [0.06, 0.05, 0.3]
                )
                try:
                    robot.wrench_matrix(ro.Pose(*c))
                    break
                except ro.RPPMError:
                    continue
            centre, phase = c, rng.uniform()
        t = (k % 97) / 200.0 + phase
        loop = np.array([0.01 * np.cos(2 * np.pi * t), 0.01 * np.sin(2 * np.pi * t),
                         0.05 * np.sin(4 * np.pi * t)])  # fmt: skip
        pose = centre + loop
        As.append(robot.wrench_matrix(ro.Pose(*pose)))
        ang = 2 * np.pi * t * 3
        ws.append(sign * 20.0 * np.array([np.cos(ang), np.sin(ang), 0.02 * np.sin(3 * ang)]))
    return As, ws


LAYOUTS = {
    "all": ([-4.2] * 6, [4.2] * 6),
    "locked": ([-4.2] * 5 + [0.0], [4.2] * 5 + [0.0]),
    "one_sided": ([0.0] + [-4.2] * 5, [4.2] * 5 + [0.0]),
    "asymmetric": ([-1.0, -4.2, -2.0, -4.2, -3.0, -0.5], [4.2, 1.5, 4.2, 2.5, 4.2, 4.2]),
}


@functools.cache
def _jumpy_motion_and_lps(layout: str):
    """The 600 jumpy thesis cycles and each cycle's LP reference under ``layout``'s limits,
    computed once for the two tests that run the motion (the arrays are only read)."""
    lo, hi = (np.array(x) for x in LAYOUTS[layout])
    As, ws = _thesis_motion(600, seed=11)
    for a in (*As, *ws):
        a.flags.writeable = False
    return As, ws, [_reference(A, w, lo, hi) for A, w in zip(As, ws, strict=True)]


@pytest.mark.integration
@pytest.mark.parametrize("layout", list(LAYOUTS))
def test_every_cycle_of_a_jumpy_thesis_motion_equals_the_lp(layout):
    """600 cycles on the thesis 8-bar with jumps: solve_into and solve equal the LP in every
    cycle, with the torques producing the wrench within the limits, through warm, walk and
    full paths."""
    lo, hi = (np.array(x) for x in LAYOUTS[layout])
    As, ws, refs = _jumpy_motion_and_lps(layout)
    into, full = DistributionSolver(6, (lo, hi)), DistributionSolver(6, (lo, hi))
    paths = dict.fromkeys(PATHS, 0)
    for A, w, ref in zip(As, ws, refs, strict=True):
        res = _Into(into, A, w)
        paths[res.path] += 1
        _check_against_lp(res, A, w, lo, hi, 1.0, ref, f"solve_into/{res.path}")
        _check_against_lp(full.solve(A, w), A, w, lo, hi, 1.0, ref, "solve")
        assert not res.tau[(lo == hi)].any()
    assert paths["warm"] > 400 and paths["walk"] > 0 and paths["full"] > 0, paths
    assert sum(paths.values()) == 600
    assert into.warm_hits == paths["warm"]
    assert into.walk_hits == paths["walk"] and into.full_solves == paths["full"]


@pytest.mark.integration
def test_zero_columns_and_jumps_through_solve_into_equal_the_lp():
    """Random smooth matrices with zero columns, locked and one-sided joints, jumps and
    flipped wrenches: every solve_into answer equals the LP."""
    rng = np.random.default_rng(5)
    lo, hi = np.full(6, -2.0), np.full(6, 2.0)
    lo[5] = hi[5] = 0.0
    lo[0] = 0.0
    A0, A1 = rng.normal(size=(2, 3, 6))
    solver = DistributionSolver(6, (lo, hi))
    seen = set()
    for t in range(400):
        if t % 37 == 36:
            A0 = rng.normal(size=(3, 6))
        A = A0 + 0.3 * np.sin(0.05 * t) * A1
        if t % 50 < 10:
            A[:, 2] = 0.0  # a zero column
        w = np.array([np.cos(0.1 * t), np.sin(0.1 * t), 0.2]) * (1.0 if t % 60 < 30 else -1.0)
        res = _Into(solver, A, w)
        seen.add(res.path)
        _check_against_lp(res, A, w, lo, hi, 1.0, _reference(A, w, lo, hi), res.path)
        assert res.tau[5] == 0.0 and res.tau[0] >= 0.0
    assert {"warm", "walk"} <= seen, seen


@pytest.mark.integration
@settings(max_examples=EXAMPLES, **COMMON)
@given(cases(), st.integers(0, 2**32 - 1))
def test_solve_into_from_any_warm_facet_equals_the_lp(case, seed):
    """From the warm facet of an unrelated problem, solve_into on random and adversarial
    inputs (parallel and zero columns, locked and one-sided joints, extreme scales) equals
    the LP or gives the LP's named status."""
    A, w, lo, hi, scale = case
    m, n = A.shape
    solver = DistributionSolver(n, (lo, hi), n_rows=m)
    rng = np.random.default_rng(seed)
    solver.solve(rng.normal(size=(m, n)), rng.normal(size=m))  # some warm facet, or none
    _check(_Into(solver, scale * A, w), A, w, lo, hi, scale, "solve_into")


@pytest.mark.integration
@settings(max_examples=max(EXAMPLES // 5, 10), **COMMON)
@given(st.data())
def test_solve_into_warm_sequences_equal_the_lp(data):
    """Warm sequences through solve_into (smooth with jumps, zero columns, locked and
    one-sided joints, scaled matrices) equal the LP in every cycle."""
    n = data.draw(st.integers(3, 8))
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    lkind = data.draw(st.sampled_from(["sym", "one_sided", "locked", "asym"]))
    lo, hi = -rng.uniform(0.5, 4, n), rng.uniform(0.5, 4, n)
    if lkind == "one_sided":
        lo[0] = 0.0
        hi[-1] = 0.0
    elif lkind == "locked":
        lo[-1] = hi[-1] = 0.0
    scale = 10.0 ** data.draw(st.sampled_from([0, 0, -150, 150]))
    zero_col = data.draw(st.booleans())
    A0, A1 = rng.normal(size=(2, 3, n))
    solver = DistributionSolver(n, (lo, hi))
    for t in range(40):
        if t % 13 == 12:
            A0 = rng.normal(size=(3, n))
        A = A0 + 0.3 * np.sin(0.05 * t) * A1
        if zero_col:
            A[:, 0] = 0.0
        w = np.array([np.cos(0.1 * t), np.sin(0.1 * t), 0.2]) * (1.0 if t % 17 < 9 else -1.0)
        _check(_Into(solver, scale * A, w), A, w, lo, hi, scale, "solve_into")


def test_solve_into_never_calls_a_back_end(monkeypatch):
    """Locked, one-sided, zero columns, jumps: solve_into calls no LP back-end."""
    from rppm_opt.problems import backends as solvers

    def boom(*args, **kwargs):
        raise AssertionError("a back-end was called")

    for name in list(solvers.BACKENDS):
        monkeypatch.setitem(solvers.BACKENDS, name, boom)
    rng = np.random.default_rng(2)
    lo, hi = np.full(6, -2.0), np.full(6, 2.0)
    lo[3] = hi[3] = 0.0
    hi[1] = 0.0
    solver = DistributionSolver(6, (lo, hi))
    tau = np.empty(6)
    A0 = rng.normal(size=(3, 6))
    for t in range(300):
        A = A0 + 0.2 * np.sin(0.03 * t) * np.ones((3, 6))
        if t % 40 == 5:
            A[:, 4] = 0.0
        if t % 70 == 20:
            A0 = rng.normal(size=(3, 6))
        status, _, _ = solver.solve_into(A, rng.normal(size=3), tau)
        assert status in (Status.OPTIMAL, Status.INFEASIBLE)


def test_joints_at_limit_are_the_joints_at_their_limit():
    """solve()'s joints_at_limit on the per-cycle path are exactly the joints whose torque
    is max_ratio times a limit, outside the spanning pair (read off tau and the limits)."""
    lo, hi = np.array(LAYOUTS["asymmetric"][0]), np.array(LAYOUTS["asymmetric"][1])
    As, ws = _thesis_motion(200, seed=3)
    solver = DistributionSolver(6, (lo, hi))
    for A, w in zip(As, ws, strict=True):
        d = solver.solve(A, w)
        r = d.max_ratio
        at = np.isclose(d.tau, r * hi, rtol=1e-12, atol=0) | np.isclose(
            d.tau, r * lo, rtol=1e-12, atol=0
        )
        at &= d.tau != 0.0
        assert set(d.joints_at_limit) <= set(np.flatnonzero(at).tolist())
        assert len(d.joints_at_limit) == 4  # six joints, two span the facet


def test_the_result_object_has_every_field_of_the_dataclass():
    """The per-cycle path's Distribution carries exactly the dataclass's fields, equal to one
    built by its constructor."""
    rng = np.random.default_rng(0)
    A, w = rng.normal(size=(3, 6)), rng.normal(size=3)
    d = DistributionSolver(6, 4.2).solve(A, w)
    names = [f.name for f in dataclasses.fields(Distribution)]
    assert sorted(vars(d)) == sorted(names)
    ref = distribute(A, w, 4.2, "minmax", backend="highs")  # the LP, not the closed form
    assert d.ok and d.status is ref.status
    assert d.max_ratio == pytest.approx(ref.max_ratio, rel=1e-9)
    assert sorted(d.joints_at_limit) == sorted(ref.joints_at_limit)
    np.testing.assert_allclose(A @ d.tau, w, rtol=0, atol=1e-12)


def test_solve_into_bad_input_is_a_named_error():
    """A wrong shape is ShapeError and a NaN NonFiniteInputError from solve_into, as from solve."""
    solver = DistributionSolver(6, 2.0)
    tau = np.empty(6)
    with pytest.raises(ShapeError):
        solver.solve_into(np.ones((3, 5)), np.ones(3), tau)
    A = np.random.default_rng(1).normal(size=(3, 6))
    with pytest.raises(NonFiniteInputError):
        solver.solve_into(np.where(np.eye(3, 6) > 0, np.nan, A), np.ones(3), tau)
    with pytest.raises(NonFiniteInputError):
        solver.solve_into(A, np.array([1.0, np.nan, 0.0]), tau)


@pytest.mark.integration
def test_solve_into_takes_lists_and_two_row_layouts():
    """Lists and the two-row layout go through solve_into with the LP's answer."""
    rng = np.random.default_rng(4)
    lo, hi = np.full(5, -1.5), np.full(5, 2.0)
    for m in (2, 3):
        A, w = rng.normal(size=(m, 5)), rng.normal(size=m)
        solver = DistributionSolver(5, (lo, hi), n_rows=m)
        res = _Into(solver, A.tolist(), w.tolist())
        _check_against_lp(res, A, w, lo, hi, 1.0, _reference(A, w, lo, hi), "list")


def _check(res, A, w, lo, hi, scale, path):
    """The LP comparison; where it fails, the exact rational value referees (HiGHS misjudges
    some ill-conditioned problems: a cone verdict at condition 1e10 with two-sided limits, a
    value 6e-9 off where every method agrees on another): the answer must then equal the
    exact value within the same relative tolerance, with the same residual checks."""
    from tests.problems.test_properties_distribution import assert_within_ratio, relative_residual

    ref = _reference(A, w, lo, hi)
    try:
        _check_against_lp(res, A, w, lo, hi, scale, ref, path)
    except AssertionError:
        if ref[0] == "singular" or not w.any():
            raise
        wn = float(np.max(np.abs(w)))
        g = exact_gauge(A, w / wn, lo, hi)
        if np.isinf(g):
            assert res.status is Status.INFEASIBLE and res.scale == 0.0, (path, res.status)
            return
        s_true = g / scale * wn
        if s_true <= 1.0:
            assert res.status is Status.OPTIMAL, (path, res.status, s_true)
            assert res.max_ratio == pytest.approx(s_true, rel=ref[2], abs=1e-300)
        else:
            assert res.status is Status.INFEASIBLE, (path, res.status, s_true)
            assert res.scale == pytest.approx(1.0 / s_true, rel=ref[2], abs=1e-300)
        assert relative_residual(scale * A, res.tau, res.scale * w) <= 1e-9
        assert_within_ratio(res, lo, hi)


@pytest.mark.parametrize("seed", range(4))
def test_thin_facets_of_nearly_parallel_columns_equal_the_exact_value(seed, monkeypatch):
    """Two columns 1e-10..1e-5 rad from parallel and a wrench aimed at their thin facet:
    solve, solve_into and distribute give the value computed in exact rational arithmetic
    (1e-9), torques that produce the wrench, and call no LP back-end."""
    from rppm_opt.problems import backends as solvers
    from rppm_opt.problems import distribute
    from tests.problems.test_properties_distribution import relative_residual

    def boom(*args, **kwargs):
        raise AssertionError("a back-end was called")

    for name in list(solvers.BACKENDS):
        monkeypatch.setitem(solvers.BACKENDS, name, boom)
    rng = np.random.default_rng(100 + seed)
    for trial in range(60):
        A = rng.normal(size=(3, 6))
        u = rng.normal(size=3)
        u -= (u @ A[:, 0]) / (A[:, 0] @ A[:, 0]) * A[:, 0]
        u /= np.linalg.norm(u)
        ang = 10.0 ** rng.uniform(-10, -5)
        k = rng.uniform(0.3, 2.0) * rng.choice([-1.0, 1.0])
        A[:, 1] = k * (A[:, 0] + ang * np.linalg.norm(A[:, 0]) * u)
        lo, hi = -rng.uniform(0.5, 2.0, 6), rng.uniform(0.5, 2.0, 6)
        if trial % 3 == 0:
            lo[2] = 0.0  # one-sided
        if trial % 4 == 0:
            lo[5] = hi[5] = 0.0  # locked
        n = np.cross(A[:, 0], A[:, 1]) * rng.choice([-1.0, 1.0])
        p = n @ A
        w = sum((hi[q] if p[q] > 0 else lo[q]) * A[:, q] for q in range(2, 6))
        w = rng.uniform(0.3, 2.0) * (
            w + rng.uniform(lo[0], hi[0]) * A[:, 0] + rng.uniform(lo[1], hi[1]) * A[:, 1]
        )
        s = exact_gauge(A, w, lo, hi)
        solver = DistributionSolver(6, (lo, hi))
        for res in (solver.solve(A, w), _Into(solver, A, w), distribute(A, w, (lo, hi))):
            if s <= 1.0:
                assert res.status is Status.OPTIMAL
                assert res.max_ratio == pytest.approx(s, rel=1e-9)
            else:
                assert res.status is Status.INFEASIBLE
                assert res.scale == pytest.approx(1.0 / s, rel=1e-9)
            assert relative_residual(A, res.tau, res.scale * w) <= 1e-9


@pytest.mark.integration
def test_reset_forgets_the_warm_facet():
    """After reset() the next cycle takes the full pass (no warm facet) and still equals the
    LP; the cycle after it is a warm hit."""
    lo, hi = np.array(LAYOUTS["one_sided"][0]), np.array(LAYOUTS["one_sided"][1])
    As, ws = _thesis_motion(3, seed=8)
    solver = DistributionSolver(6, (lo, hi))
    solver.solve(As[0], ws[0])
    solver.reset()
    paths = []
    for A, w in zip(As[1:], ws[1:], strict=True):
        res = _Into(solver, A, w)
        paths.append(res.path)
        _check(res, A, w, lo, hi, 1.0, res.path)
    assert paths == ["full", "warm"]


@pytest.mark.integration
@pytest.mark.parametrize("layout", ["sym", "locked_one_sided"])
def test_two_row_sequences_through_every_path_equal_the_lp(layout):
    """Two rows (the 5-bar's fx, fy): a smooth sequence with jumps, flipped wrenches and
    zero columns; every solve_into and solve answer equals the LP, through warm and full
    paths."""
    rng = np.random.default_rng(21)
    lo, hi = -rng.uniform(0.5, 3.0, 5), rng.uniform(0.5, 3.0, 5)
    if layout == "locked_one_sided":
        lo[4] = hi[4] = 0.0
        lo[0] = 0.0
    A0, A1 = rng.normal(size=(2, 2, 5))
    into, full = (
        DistributionSolver(5, (lo, hi), n_rows=2),
        DistributionSolver(5, (lo, hi), n_rows=2),
    )
    paths = dict.fromkeys(PATHS, 0)
    for t in range(400):
        if t % 53 == 52:
            A0 = rng.normal(size=(2, 5))
        A = A0 + 0.3 * np.sin(0.04 * t) * A1
        if t % 90 < 6:
            A[:, 2] = 0.0
        w = np.array([np.cos(0.07 * t), np.sin(0.07 * t)]) * (1.0 if t % 70 < 35 else -3.0)
        res = _Into(into, A, w)
        paths[res.path] += 1
        _check(res, A, w, lo, hi, 1.0, res.path)
        _check(full.solve(A, w), A, w, lo, hi, 1.0, "solve")
    assert paths["warm"] > 250 and paths["full"] > 0, paths


# --- the output buffer of solve_into -------------------------------------------------------


def _bad_buffers():
    """(buffer, error class, the given thing the message must quote)."""
    ro_buf = np.zeros(6)
    ro_buf.flags.writeable = False
    return [
        (np.zeros(6, dtype=np.float32), InvalidInputError, "dtype float32"),
        (np.zeros(6, dtype=np.int64), InvalidInputError, "dtype int64"),
        (np.zeros(6, dtype=complex), InvalidInputError, "dtype complex128"),
        (np.zeros(5), ShapeError, "shape (5,)"),
        (np.zeros(7), ShapeError, "shape (7,)"),
        (np.zeros((1, 6)), ShapeError, "shape (1, 6)"),
        (np.zeros((6, 1)), ShapeError, "shape (6, 1)"),
        ([0.0] * 6, InvalidInputError, "list [0.0, 0.0"),
        (None, InvalidInputError, "NoneType None"),
        (ro_buf, InvalidInputError, "read-only"),
        (np.broadcast_to(np.zeros(1), (6,)), InvalidInputError, "read-only"),
        (
            np.lib.stride_tricks.as_strided(np.zeros(1), (6,), (0,)),
            InvalidInputError,
            "stride 0",
        ),
    ]


@pytest.mark.parametrize(("backend", "m"), [("zonotope", 3), ("zonotope", 2), ("daqp", 3)])
@pytest.mark.parametrize("case", range(len(_bad_buffers())))
def test_solve_into_names_a_wrong_buffer_and_keeps_its_state(case, backend, m):
    """A buffer of another dtype or shape, a list, a read-only array, one whose elements
    overlap: the named error quoting the expected and the given, raised before anything is
    solved (the counters, the last path and the warm facet as they were; the next cycle
    with a right buffer is still a warm hit)."""
    buf, error, given = _bad_buffers()[case]
    rng = np.random.default_rng(6)
    A, w = rng.normal(size=(m, 6)), 0.1 * rng.normal(size=m)
    solver, twin = (DistributionSolver(6, 2.0, "minmax", backend, n_rows=m) for _ in "ab")
    tau = np.empty(6)
    solver.solve_into(A, w, tau)
    twin.solve_into(A, w, tau)
    before = (solver.warm_hits, solver.cold_solves, solver.last_path, solver.warm_span)
    with pytest.raises(error) as info:
        solver.solve_into(A, w, buf)
    assert isinstance(info.value, ro.RPPMError)
    text = str(info.value)
    assert "float64" in text and "(6,)" in text and given in text, text
    assert (solver.warm_hits, solver.cold_solves, solver.last_path, solver.warm_span) == before
    if isinstance(buf, np.ndarray) and buf.flags.writeable:
        assert not buf.any()  # nothing written into the wrong buffer
    A1 = A + 0.01 * rng.normal(size=A.shape)  # the next cycle, near the last
    res, ref = _Into(solver, A1, w), _Into(twin, A1, w)  # the twin never saw the bad buffer
    assert (res.status, res.max_ratio, res.scale, res.path) == (
        ref.status, ref.max_ratio, ref.scale, ref.path,
    )  # fmt: skip
    np.testing.assert_array_equal(res.tau, ref.tau)
    if backend == "zonotope":
        lim = np.full(6, 2.0)
        _check_against_lp(res, A1, w, -lim, lim, 1.0, _reference(A1, w, -lim, lim), "after")
        assert res.path == "warm"


def test_solve_into_takes_strided_views():
    """A view into a larger array (every other element, reversed) is a valid buffer: the
    same torques as a plain one."""
    rng = np.random.default_rng(9)
    A, w = rng.normal(size=(3, 6)), 0.3 * rng.normal(size=3)
    plain = np.empty(6)
    DistributionSolver(6, 2.0).solve_into(A, w, plain)
    for view in (np.zeros(12)[::2], np.zeros(12)[::-2], np.zeros((6, 4))[:, 1]):
        out = DistributionSolver(6, 2.0).solve_into(A, w, view)
        assert out[0] is Status.OPTIMAL
        np.testing.assert_array_equal(view, plain)


def test_solve_into_checks_one_buffer_once(monkeypatch):
    """A loop that reuses one buffer has it checked on the first cycle only; a new buffer
    is checked again (the check counted by wrapping it)."""
    calls = []
    check = DistributionSolver._check_buffer

    def counted(self, tau):
        calls.append(id(tau))
        return check(self, tau)

    monkeypatch.setattr(DistributionSolver, "_check_buffer", counted)
    As, ws = _thesis_motion(50, seed=4)
    solver = DistributionSolver(6, 4.2)
    tau = np.empty(6)
    for A, w in zip(As, ws, strict=True):
        solver.solve_into(A, w, tau)
    assert calls == [id(tau)]
    other = np.empty(6)
    solver.solve_into(As[0], ws[0], other)
    solver.solve_into(As[1], ws[1], other)
    assert calls == [id(tau), id(other)]
    solver.solve_into(As[2], ws[2], tau)  # back to the first one: checked again
    assert len(calls) == 3


@pytest.mark.integration
@pytest.mark.parametrize("layout", list(LAYOUTS))
def test_one_reused_buffer_gives_the_answers_of_fresh_ones(layout):
    """600 jumpy thesis cycles into one reused buffer: every answer equals the LP and is
    bit for bit the answer (and the path, and the counters) of a solver given a fresh
    buffer every cycle."""
    lo, hi = (np.array(x) for x in LAYOUTS[layout])
    As, ws, refs = _jumpy_motion_and_lps(layout)
    reused, fresh = DistributionSolver(6, (lo, hi)), DistributionSolver(6, (lo, hi))
    tau = np.empty(6)
    for A, w, ref in zip(As, ws, refs, strict=True):
        status, ratio, scale = reused.solve_into(A, w, tau)
        res = _Into(fresh, A, w)
        assert (status, ratio, scale, reused.last_path) == (
            res.status, res.max_ratio, res.scale, res.path,
        )  # fmt: skip
        np.testing.assert_array_equal(tau, res.tau)
        _check_against_lp(res, A, w, lo, hi, 1.0, ref, res.path)
    counters = ("warm_hits", "cold_solves", "walk_hits", "full_solves", "general_solves")
    assert [getattr(reused, c) for c in counters] == [getattr(fresh, c) for c in counters]


# --- the scale of a SINGULAR status --------------------------------------------------------


def _unreachable():
    """A wrench matrix whose last row is zero (no joint can push mz) and a wrench with an mz
    component: no multiple s > 0 of the wrench is reachable by any torques."""
    rng = np.random.default_rng(12)
    A = rng.normal(size=(3, 6))
    A[2] = 0.0
    w = np.array([0.3, -0.2, 0.5])
    # the independent check: least squares leaves the mz row, so A tau = s w has no solution
    tau = np.linalg.lstsq(A, w, rcond=None)[0]
    assert np.linalg.norm(A @ tau - w) > 0.4
    return A, w


@pytest.mark.parametrize("method", ["pinv", "minmax", "qp", "pnorm_bfgs"])
def test_a_singular_status_reaches_no_fraction_of_the_wrench(method):
    """distribute(): SINGULAR with scale 0 (not 1) for a wrench out of the matrix's span;
    strict raises RankDeficientError quoting the rank."""
    A, w = _unreachable()
    d = distribute(A, w, 2.0, method)
    assert d.status is Status.SINGULAR and d.scale == 0.0, d
    assert np.isfinite(d.tau).all()
    with pytest.raises(RankDeficientError, match="rank 2 < 3") as info:
        distribute(A, w, 2.0, method, strict=True)
    assert isinstance(info.value, ro.RPPMError)


@pytest.mark.parametrize(
    ("method", "backend"), [("minmax", "zonotope"), ("minmax", "daqp"), ("qp", "osqp")]
)
def test_the_per_cycle_solver_reports_singular_with_scale_zero(method, backend):
    """solve() and solve_into() on every back-end, cold and after a warm cycle: SINGULAR,
    scale 0, and the next full-rank cycle again the LP's answer."""
    A, w = _unreachable()
    rng = np.random.default_rng(13)
    B, v = rng.normal(size=(3, 6)), 0.2 * rng.normal(size=3)
    solver = DistributionSolver(6, 2.0, method, backend)
    tau = np.empty(6)
    for warm in (False, True):
        if warm:
            solver.solve(B, v)
        d = solver.solve(A, w)
        assert d.status is Status.SINGULAR and d.scale == 0.0, d
        status, _, scale = solver.solve_into(A, w, tau)
        assert status is Status.SINGULAR and scale == 0.0
    if method == "minmax":
        lim = np.full(6, 2.0)
        _check_against_lp(
            _Into(solver, B, v), B, v, -lim, lim, 1.0, _reference(B, v, -lim, lim), "after"
        )


def test_the_hybrid_pinv_fallback_reports_singular_with_scale_zero():
    """The hybrid's A^+ F solver: SINGULAR with scale 0 and no torques on a singular A."""
    from rppm_opt.problems.limits import torque_limits
    from rppm_opt.runtime.control.hybrid import PinvSolver

    A, w = _unreachable()
    solver = PinvSolver(torque_limits(2.0, 6))
    tau = np.full(6, np.nan)
    status, ratio, scale = solver.solve_into(A, w, tau)
    assert status is Status.SINGULAR and scale == 0.0 and ratio == 0.0
    assert not tau.any()
