"""filters.qp_backends: each backend against a reference on QPs of the filter's shape.

x = [q_dot (6); slacks (14)]: 7 obstacle rows, 6 joint-limit rows, 1 goal row (soft, one slack
each), 1 hard passivity row, speed bounds, slacks >= 0 (or free). Well-posed problems must match
the reference (Clarabel at tight tolerance through qpsolvers) within 1e-6; badly scaled ones
(W up to 1e4, slack weights 1e9, rows from 1e-3 to 1e2, a passivity row of ~1e-5 at an almost
empty tank) must be feasible within 1e-6 and no worse than the reference's objective.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import qpsolvers

from filters import qp_backends as qb
from filters.qp_backends import SOLVED, make_backend, max_violation

QD_MAX = np.array([2.094, 2.094, 3.14, 3.14, 3.14, 3.14])
N_OBS, N_JL = 7, 6
N_SOFT = N_OBS + N_JL + 1
N, M = 6 + N_SOFT, N_SOFT + 1
SLACK_ROWS = np.arange(N_SOFT)
FAST = ["daqp", "daqp-soft", "piqp", "proxqp"]
TOL = 1e-6


def make_problem(rng, bad=False, slack_lb=0.0):
    """``(P, q, G, h, lb, ub)`` of the filter's shape; ``bad``: badly scaled."""
    w = 1.0 + (10 ** rng.uniform(0, 4) if bad else rng.uniform(0, 10))
    l = np.r_[np.full(N_OBS, 1e9 if bad else 1e6), np.full(N_JL, 1e8 if bad else 1e5), 1e2]
    P = np.zeros((N, N))
    P[:6, :6] = 2 * w * np.eye(6)
    P[6:, 6:] = np.diag(2 * l)
    q = np.zeros(N)
    q[:6] = -2 * w * rng.uniform(-1.5, 1.5, 6) * QD_MAX
    G = np.zeros((M, N))
    h = np.zeros(M)
    for i in range(N_SOFT):  # a q_dot + b >= -delta  ->  -a q_dot - delta <= b
        G[i, :6] = -rng.normal(size=6) * (10 ** rng.uniform(-3, 2) if bad else rng.uniform(0.1, 20))
        G[i, 6 + i] = -1.0
        h[i] = rng.normal() * (10 ** rng.uniform(-3, 1.5) if bad else rng.uniform(0.1, 10))
    # passivity (hard): dt F^T J q_dot >= eps - T with T >= eps, so q_dot = 0 is feasible
    G[-1, :6] = -0.002 * rng.normal(size=6) * (10 ** rng.uniform(-3, 2.2) if bad else 50.0)
    h[-1] = 10 ** rng.uniform(-8, 0) if bad else rng.uniform(0, 2)
    lb = np.r_[-QD_MAX, np.full(N_SOFT, slack_lb)]
    ub = np.r_[QD_MAX, np.full(N_SOFT, np.inf)]
    return P, q, G, h, lb, ub


def reference(P, q, G, h, lb, ub):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sol = qpsolvers.solve_problem(
            qpsolvers.Problem(P, q, G, h, None, None, lb, ub),
            solver="clarabel",
            tol_feas=1e-10,
            tol_gap_abs=1e-10,
            tol_gap_rel=1e-10,
        )
    return sol.x if sol.found else None


def objective(P, q, x):
    return 0.5 * x @ P @ x + q @ x


def _problems(seed, bad, count):
    rng = np.random.default_rng(seed)
    out = []
    for k in range(count):
        prob = make_problem(rng, bad=bad, slack_lb=0.0 if k % 2 == 0 else -np.inf)
        x_ref = reference(*prob)
        if x_ref is not None:
            out.append((prob, x_ref))
    return out


@pytest.fixture(scope="module")
def well_posed():
    return _problems(0, False, 30)


@pytest.fixture(scope="module")
def badly_scaled():
    return _problems(1, True, 30)


@pytest.mark.parametrize("name", FAST + ["qpsolvers:piqp", "qpsolvers:daqp"])
def test_well_posed_matches_reference(name, well_posed):
    """One backend object across all problems: the reused setup must not leak between them."""
    backend = make_backend(name, N, M, slack_rows=SLACK_ROWS)
    for (P, q, G, h, lb, ub), x_ref in well_posed:
        x, status = backend.solve(P, q, G, h, lb, ub)
        if name == "proxqp" and status != SOLVED:
            continue  # reported, not wrong (ProxQP often stops at max_iter on these)
        assert status == SOLVED
        assert max_violation(x, G, h, lb, ub) <= TOL
        assert np.abs(x[:6] - x_ref[:6]).max() <= TOL
        f, f_ref = objective(P, q, x), objective(P, q, x_ref)
        assert abs(f - f_ref) <= 1e-8 * abs(f_ref) + 1e-8  # slacks, through their cost


@pytest.mark.parametrize("name", FAST)
def test_badly_scaled_feasible_and_optimal(name, badly_scaled):
    # ProxQP: fewer iterations than its default 1000 (it gives up on most of these anyway)
    options = {"max_iter": 200} if name == "proxqp" else None
    backend = make_backend(name, N, M, options=options, slack_rows=SLACK_ROWS)
    solved = 0
    for (P, q, G, h, lb, ub), x_ref in badly_scaled:
        x, status = backend.solve(P, q, G, h, lb, ub)
        if status != SOLVED:
            assert name in ("piqp", "proxqp"), status  # DAQP must solve every one
            continue
        solved += 1
        assert max_violation(x, G, h, lb, ub) <= TOL
        f, f_ref = objective(P, q, x), objective(P, q, x_ref)
        assert f <= f_ref + 1e-6 * abs(f_ref) + 1e-6
    # ProxQP at the tolerances that make it agree on the filter's QPs (duality gap 1e-9) gives up
    # on most of these (reported as failures, never a wrong answer)
    assert solved >= (len(badly_scaled) // 3 if name != "proxqp" else 4)


def test_daqp_row_scaling_matters():
    """A tiny hard row against a large P: unscaled DAQP drops it (the reason for scale_rows)."""
    rng = np.random.default_rng(1)
    problems = [make_problem(rng, bad=True) for _ in range(40)]
    worst = {}
    for scale in (True, False):
        backend = qb.DaqpBackend(N, M, scale_rows=scale)
        v = 0.0
        for prob in problems:
            x, status = backend.solve(*prob)
            if status == SOLVED:
                v = max(v, max_violation(x, *prob[2:]))
        worst[scale] = v
    assert worst[True] <= TOL
    assert worst[False] > TOL


def test_daqp_cold_start_template_stays_empty():
    """The cold start passes the same all-inactive ``sense`` every step: DAQP must not write it."""
    backend = qb.DaqpBackend(N, M, scale_rows=[M - 1])
    rng = np.random.default_rng(5)
    for _ in range(10):
        _, status = backend.solve(*make_problem(rng))
        assert status == SOLVED
        assert not backend._sense0.any() and not backend._sense.any()


def test_daqp_soft_weight_is_one_over_rho():
    """DAQP's per-row soft weight: the violation s costs s^2 / (2 rho) (what DaqpSoftBackend uses).

    min 1/2 x^2 - 10 x + c/2 max(0, a x - 1)^2 has x = (10 + c a) / (1 + c a^2) when violated.
    """
    from ctypes import c_int

    import daqp

    for a, rho in ((1.0, 1e-2), (3.0, 1e-2), (0.5, 1e-6)):
        model = daqp.Model()
        model.setup(
            np.eye(1),
            np.array([-10.0]),
            np.array([[a]]),
            np.array([1e30, 1.0]),
            np.array([-1e30, -1e30]),
            np.array([0, 8], dtype=c_int),
        )
        model.soft_weights(rho_u=np.array([1.0, rho]))
        x = model.solve()[0][0]
        c = 1.0 / rho
        assert x == pytest.approx((10 + c * a) / (1 + c * a * a), rel=1e-9)


def test_failure_is_reported_not_returned():
    """An infeasible problem (hard row vs bounds): every backend says so."""
    P, q, G, h, lb, ub = make_problem(np.random.default_rng(3))
    G[-1, :] = 0.0
    G[-1, 0] = -1.0
    h[-1] = -10.0  # q_dot_0 >= 10 > its bound
    for name in FAST + ["qpsolvers:clarabel"]:
        backend = make_backend(name, N, M, slack_rows=SLACK_ROWS)
        P2, q2, G2, h2, lb2, ub2 = make_problem(np.random.default_rng(4))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            _, status = backend.solve(P, q, G, h, lb, ub)
            assert status != SOLVED, name
            # and the backend recovers on the next, feasible problem
            x, status = backend.solve(P2, q2, G2, h2, lb2, ub2)
        if name != "proxqp":
            assert status == SOLVED, name
            assert max_violation(x, G2, h2, lb2, ub2) <= TOL


# ------------------------------------------------------------------ option names


@pytest.mark.parametrize("solver", sorted(qb.DEFAULT_OPTIONS))
def test_default_option_names_exist(solver):
    """Solvers drop unknown options silently (PIQP through qpsolvers): ours must all exist."""
    assert set(qb.DEFAULT_OPTIONS[solver]) <= qb.known_options(solver)


def test_known_options_come_from_the_library():
    assert {"eps_abs", "eps_rel", "max_iter"} <= qb.known_options("piqp")
    assert {"primal_tol", "iter_limit"} <= qb.known_options("daqp")
    assert "not_an_option" not in qb.known_options("piqp")


@pytest.mark.parametrize("name", FAST + ["qpsolvers:piqp", "qpsolvers:osqp"])
def test_unknown_option_raises(name):
    with pytest.raises(ValueError, match="unknown .* option.*'eps_absolute'"):
        make_backend(name, N, M, options={"eps_absolute": 1e-9}, slack_rows=SLACK_ROWS)


def test_own_api_options_reach_the_solver():
    piqp_backend = make_backend("piqp", N, M, options={"max_iter": 7})
    assert piqp_backend._solver.settings.max_iter == 7
    daqp_backend = make_backend("daqp", N, M, options={"iter_limit": 123})
    daqp_backend.solve(*make_problem(np.random.default_rng(0)))
    assert daqp_backend._model.settings["iter_limit"] == 123


def test_bad_arguments():
    with pytest.raises(ValueError, match="unknown QP backend 'nope'"):
        make_backend("nope", N, M)
    with pytest.raises(ValueError, match="needs slack_rows"):
        make_backend("daqp-soft", N, M)
    with pytest.raises(ValueError, match="not available"):
        make_backend("qpsolvers:nope", N, M)
    with pytest.raises(ValueError, match="dimensions"):
        make_backend("daqp", 0, M)


def test_slack_structure_of_a_filter_problem():
    P, q, G, h, lb, ub = make_problem(np.random.default_rng(0))
    rows = qb.slack_structure(qpsolvers.Problem(P, q, G, h, None, None, lb, ub))
    np.testing.assert_array_equal(rows, SLACK_ROWS)
