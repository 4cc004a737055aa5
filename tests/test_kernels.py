"""The compiled step (filters._kernels) against the numpy oracles of the barriers on the general
path (build-then-solve), finite differences for the rows, the solvers' kernels against numpy, and
unusual inputs. No timing here (scripts/benchmark.py)."""

from __future__ import annotations

import dataclasses
import math
import pickle

import numpy as np
import pytest
import qpsolvers
from helpers import (
    Q_HOME,
    assert_same_step,
    numeric_dhdq,
    oracle_filter,
    random_states,
    ur10e_state,
)

from filters import (
    GoalBarrier,
    JointLimitBarrier,
    ObstacleBarrier,
    SafetyFilter,
    SinusoidalGains,
    _kernels,
    dls_solve,
)
from filters.admittance import _inverse_apply
from filters.qp import check_solution
from filters.solvers.daqp import DaqpBackend
from filters.solvers.piqp import PiqpBackend
from filters.solvers.proxqp import cap_redundant_rows

_K = _kernels.kernels()
BUILD, FINISH, DAQP_INPUTS = _K.build_step, _K.finish_step, _K.daqp_inputs
PIQP_REDUCE, PIQP_EXPAND = _K.piqp_reduce, _K.piqp_expand

CONFIGS = {
    "default": {},
    "goal_alphas": {
        "goal_task": True,
        "alpha_obstacle": 2.0,
        "alpha_joint_limits": 0.5,
        "alpha_goal": 3.0,
    },
    "no_tank_no_antiwindup": {"use_tank": False, "anti_windup": False},
    "qdd_hard_obstacle": {"qdd_max": (20.0,) * 6, "slack_weight_obstacle": math.inf},
    "stale_detection": {"wrench_stale_steps": 2},
    "schedule": {
        "gain_schedule": SinusoidalGains(
            (0.75,) * 3 + (0.25,) * 3, (0.05,) * 3 + (0.025,) * 3, 0.5, 2.0
        )
    },
    "piqp": {"solver": "piqp", "goal_task": True},
}


@pytest.mark.parametrize("name", list(CONFIGS))
def test_compiled_step_equals_the_numpy_oracle(name):
    """The compiled step with the standard barriers against the general path with the numpy
    oracles of the same barriers, on random states (a pushing wrench, dropouts, repeated
    samples, singular poses): command, report, state, QP."""
    fast, ref = SafetyFilter(**CONFIGS[name]), oracle_filter(**CONFIGS[name])
    for s, q_nom in random_states(3, 120):
        u_fast, u_ref = fast.step(s, q_nom), ref.step(s, q_nom)
        assert fast._packed[1] and not ref._packed[1]  # the standard rows; the objects' rows
        assert_same_step(fast, ref, u_fast, u_ref)
    assert fast.n_qp_failures == ref.n_qp_failures


def test_rows_match_finite_differences():
    """The kernel's rows: G = -dh/dq (central differences of the barriers' h, closest points
    recomputed) and h = dh/dt + alpha h (differences of h along the obstacle's motion)."""
    rng = np.random.default_rng(7)
    f = SafetyFilter(goal_task=True, alpha_obstacle=2.0, alpha_joint_limits=0.5, alpha_goal=3.0)
    for _ in range(4):
        q = Q_HOME + rng.uniform(-0.6, 0.6, 6)
        p = ur10e_state(q).p
        obs, v_obs, goal = p + rng.uniform(-0.4, 0.4, 3), rng.normal(0, 1, 3), p + [0.2, 0, 0]

        def make(qq, t=0.0, obs=obs, v_obs=v_obs, goal=goal):
            return ur10e_state(qq, obstacle_pos=obs + t * v_obs, obstacle_vel=v_obs, goal_pos=goal)

        f.step(make(q), np.zeros(6))
        L = f._assembler.layout
        G, h = f._assembler.G[:, :6], f._assembler.h
        for barrier, rows in (
            (ObstacleBarrier(10.0, 0.25, 2.0), L.obstacle),
            (JointLimitBarrier(f.config.q_min, f.config.q_max, 1.0, 0.5), L.joint_limits),
            (GoalBarrier(5.0, 3.0), L.goal),
        ):
            np.testing.assert_allclose(
                G[rows], -numeric_dhdq(barrier, make, q), rtol=1e-6, atol=1e-6
            )
            e = 1e-6
            dhdt = (barrier.compute_barrier(make(q, e)) - barrier.compute_barrier(make(q, -e))) / (
                2 * e
            )
            np.testing.assert_allclose(
                h[rows],
                dhdt + barrier.alpha * barrier.compute_barrier(make(q)),
                rtol=1e-6,
                atol=1e-6,
            )


@pytest.mark.parametrize("seed", range(4))
def test_inverse_apply_equals_dls_solve(seed):
    rng = np.random.default_rng(seed)
    out = np.empty(6)
    for _ in range(50):
        J = rng.normal(size=(6, 6))
        v = rng.normal(size=6)
        ok = _inverse_apply(J, v, 0.05, out)
        s_min = np.linalg.svd(J, compute_uv=False)[-1]
        if ok:  # the test only passes what is provably undamped
            assert s_min >= 0.05
            np.testing.assert_allclose(out, dls_solve(J, v, 0.05, 0.05), rtol=1e-10, atol=1e-12)
            np.testing.assert_allclose(J @ out, v, rtol=1e-9, atol=1e-10)
        else:
            assert np.linalg.norm(np.linalg.inv(J), "fro") > 1 / 0.05
    J = rng.normal(size=(6, 6))
    J[:, 3] = J[:, 1]  # singular
    assert not _inverse_apply(J, np.ones(6), 0.05, out)
    J[:, 3] = 0.0  # an exactly zero pivot
    assert not _inverse_apply(J, np.ones(6), 0.05, out)
    assert _inverse_apply(np.eye(6) * 1e-3, np.ones(6), 0.0, out)  # no threshold


def _daqp_buffers(n, m, mode):
    """``_daqp_inputs``' arguments after the QP: ``mode`` (m,), the scaled rows, bupper,
    blower, the last P (as a DaqpBackend sets them up)."""
    bl = np.zeros(n + m)
    bl[n:] = -1e30
    return (
        np.asarray(mode, dtype=np.int64),
        np.zeros((m, n)),
        np.zeros(n + m),
        bl,
        np.full(n * n + 1, np.nan),
    )


def _daqp_inputs_oracle(G, h, lb, ub, mode):
    """``_daqp_inputs`` in numpy (the oracle): the rows to pass, bupper, blower."""
    s = np.sqrt(np.einsum("ij,ij->i", G, G))
    always = mode == 1
    if_bad = (mode == 2) & ~((1e-3 <= s) & (s <= 1e3)) & (s > 0.0)
    Gs, hs = G.copy(), h.copy()
    s1 = np.maximum(s, 1e-150)
    Gs[always] = G[always] / s1[always, None]
    hs[always] = h[always] / s1[always]
    Gs[if_bad] = G[if_bad] * (1.0 / s[if_bad])[:, None]
    hs[if_bad] = np.minimum(h[if_bad], 1e30) / s[if_bad]
    bu = np.r_[np.minimum(ub, 1e30), np.minimum(hs, 1e30)]
    bl = np.r_[np.maximum(lb, -1e30), np.full(h.size, -1e30)]
    return Gs, bu, bl


@pytest.mark.parametrize("rows", [True, False, [14], [3, 4, 5], [1, 7, 9]], ids=str)
def test_daqp_inputs_equal_the_numpy_oracle(rows):
    """Every row scaled, none, a single one if badly scaled, some rows always."""
    rng = np.random.default_rng(1)
    n, m = 20, 15
    mode = np.zeros(m, dtype=np.int64)
    mode[np.arange(m) if rows is True else rows or []] = 2 if rows == [14] else 1
    mode, Gs, bu, bl, P_last = _daqp_buffers(n, m, mode)
    for k in range(60):
        G = rng.normal(size=(m, n)) * 10.0 ** rng.uniform(-6, 6, (m, 1))
        G[k % m] = 0.0 if k % 3 == 0 else G[k % m]
        h = rng.normal(size=m) * 10.0 ** rng.uniform(-3, 33, m)
        h[k % m] = np.inf if k % 4 == 1 else h[k % m]
        lb = np.where(rng.random(n) < 0.3, -np.inf, -rng.random(n))
        ub = np.where(rng.random(n) < 0.3, np.inf, rng.random(n))
        P = np.diag(rng.uniform(1, 3, n))
        bl_before = bl.copy()
        flags = DAQP_INPUTS(G, h, lb, ub, mode, Gs, bu, bl, P, P_last)
        G_ref, bu_ref, bl_ref = _daqp_inputs_oracle(G, h, lb, ub, mode)
        scaled = flags & _kernels.DAQP_SCALED
        np.testing.assert_allclose(Gs if scaled else G, G_ref, rtol=1e-14, atol=0)
        np.testing.assert_allclose(bu, bu_ref, rtol=1e-14, atol=0)
        np.testing.assert_array_equal(bl, bl_ref)
        assert bool(flags & _kernels.DAQP_NEW_BL) == (bl_before.tobytes() != bl.tobytes())
        assert flags & _kernels.DAQP_NEW_H  # a new P every time
        np.testing.assert_array_equal(P_last[:-1], P.ravel())
        assert P_last[-1] == 1.0


def test_daqp_inputs_flags_what_changed():
    n, m = 5, 3
    mode, Gs, bu, bl, P_last = _daqp_buffers(n, m, np.ones(m))
    rng = np.random.default_rng(0)
    G, h = rng.normal(size=(m, n)), np.ones(m)
    lb, ub = -np.ones(n), np.ones(n)
    P = np.diag(rng.uniform(1, 3, n))
    args = (G, h, lb, ub, mode, Gs, bu, bl)
    new = _kernels.DAQP_NEW_H | _kernels.DAQP_NEW_BL
    assert DAQP_INPUTS(*args, P, P_last) & new == new  # the first call: everything new
    assert DAQP_INPUTS(*args, P, P_last) & new == 0
    P[1, 1] = -0.0 if P[1, 1] == 0.0 else 0.0  # another value, or 0.0 -> -0.0: another bit
    assert DAQP_INPUTS(*args, P, P_last) & new == _kernels.DAQP_NEW_H
    lb[2] = -0.5
    assert DAQP_INPUTS(*args, P, P_last) & new == _kernels.DAQP_NEW_BL
    P[0, 1] = P[1, 0] = 1e-3  # not diagonal: always passed
    for _ in range(2):
        assert DAQP_INPUTS(*args, P, P_last) & new == _kernels.DAQP_NEW_H
    P[0, 1] = P[1, 0] = -0.0  # diagonal again, but other bits than last time
    assert DAQP_INPUTS(*args, P, P_last) & new == _kernels.DAQP_NEW_H
    assert DAQP_INPUTS(*args, P, P_last) & new == 0


@pytest.mark.parametrize("warm_start", [False, True])
def test_daqp_skips_an_unchanged_p_bit_for_bit(warm_start):
    """Passing P and blower only when they changed gives DAQP's answers bit for bit as passing
    them every time (a Model fed everything each step; P changes now and then, as W does)."""
    rng = np.random.default_rng(3)
    P, q, G, h, lb, ub, _ = _filter_qp(rng)
    m, nx = G.shape
    problem = qpsolvers.Problem(P, q, G, h, None, None, lb, ub)  # the arrays, changed in place
    be = DaqpBackend(warm_start=warm_start)  # the filter's: its one hard row scaled if bad
    be.prepare(problem)
    mode = np.zeros(m, dtype=np.int64)
    mode[-1] = 2
    buf = _daqp_buffers(nx, m, mode)  # the reference's inputs
    import daqp

    ref = daqp.Model()
    ref_ready = False
    n_skipped = n_solved = n_failed = 0
    for k in range(300):
        if k % 7 == 3:  # a new W
            P[np.arange(6), np.arange(6)] = 2.0 * rng.uniform(1, 10)
        if k % 40 == 10:
            lb[:6] = -rng.uniform(1, 2, 6)
        if k % 50 == 25:  # lb > ub: the update fails, the next step sets up anew
            lb[0] = 3.0
        elif lb[0] > 0:
            lb[0] = -2.0
        q[:6] = rng.normal(size=6) * 5.0
        G[:7, :6] = rng.normal(size=(7, 6)) * 3.0
        G[-1, :6] = rng.normal(size=6) * 10.0 ** rng.uniform(-5, 1)  # scaled or not
        h[:] = rng.normal(size=m) * 8.0
        h[6:12] = np.abs(h[6:12]) + 1.0
        h[-1] = abs(h[-1])
        n_skipped += be._P_last[:-1].tobytes() == P.tobytes()
        x, _ = be.solve(problem)
        status = be.last_status
        # the reference: the same inputs, every one of them passed every step
        flags = DAQP_INPUTS(G, h, lb, ub, *buf[:4], P, buf[4])
        Gd = buf[1] if flags & _kernels.DAQP_SCALED else G
        sense = np.zeros(nx + m, dtype=np.intc)
        if ref_ready:
            kw = {} if warm_start else {"sense": sense}
            flag = ref.update(H=P, f=q, A=Gd, bupper=buf[2], blower=buf[3], **kw)
        else:
            flag, _ = ref.setup(P, q, Gd, buf[2], buf[3], sense)
            ref.settings = be.options
            ref_ready = flag >= 0
        if flag < 0:
            ref_ready = False
            assert status.startswith("daqp:setup"), (k, status)
            n_failed += 1
            continue
        x_ref, _, exitflag, _ = ref.solve()
        if exitflag <= 0:
            ref_ready = False
            assert status == f"daqp:{exitflag}", k
            continue
        assert status == "solved", (k, status)
        np.testing.assert_array_equal(x, x_ref, err_msg=str(k))
        n_solved += 1
    assert n_solved > 250 and n_skipped > 200  # P as last time in most steps
    assert n_failed == 6
    assert n_skipped > 200  # P was the same as last time in most steps


def _filter_qp(rng, n_q=6, k=7):
    """A random QP of the filter's structure: q_dot (bounded), one slack per soft row."""
    m = k + n_q + 1
    n_s = k + n_q
    nx = n_q + n_s
    G = np.zeros((m, nx))
    G[:k, :n_q] = rng.normal(size=(k, n_q)) * 3.0
    G[k + np.arange(n_q), np.arange(n_q)] = rng.normal(size=n_q) * 0.3
    G[-1, :n_q] = rng.normal(size=n_q)
    G[np.arange(n_s), n_q + np.arange(n_s)] = -1.0
    h = rng.normal(size=m) * 8.0
    h[k : k + n_q] = np.abs(h[k : k + n_q]) + 1.0  # joint-limit rows: mostly implied
    h[-1] = abs(h[-1])  # the hard (passivity) row: q_dot = 0 feasible
    P = np.diag(np.r_[np.full(n_q, 2.0 * rng.uniform(1, 10)), np.full(n_s, 2e6)])
    q = np.r_[rng.normal(size=n_q) * 5.0, np.zeros(n_s)]
    lb = np.r_[-np.full(n_q, 2.0), np.zeros(n_s)]
    ub = np.r_[np.full(n_q, 2.0), np.full(n_s, np.inf)]
    return P, q, G, h, lb, ub, np.arange(n_s)


@pytest.mark.parametrize("seed", range(3))
def test_piqp_reduction_keeps_the_solution(seed):
    """Rows implied by the bounds dropped with their slacks: the same solution as the full
    QP (quadprog, exact active set), and the kernel drops exactly the rows the numpy bound of
    cap_redundant_rows proves implied."""
    rng = np.random.default_rng(seed)
    dropped = 0
    for _ in range(30):
        P, q, G, h, lb, ub, rows = _filter_qp(rng)
        m, nx = G.shape
        be = PiqpBackend()
        problem = qpsolvers.Problem(P, q, G, h, None, None, lb, ub)
        x, status = be.solve(problem)
        assert status == "solved"
        x_ref = qpsolvers.solve_qp(P, q, G, h, lb=lb, ub=ub, solver="quadprog")
        np.testing.assert_allclose(x[:6], x_ref[:6], atol=1e-6)
        assert check_solution(problem, x, 1e-6)[0] == "solved"
        Gq = G.copy()
        Gq[:, 6:] = 0.0  # the rows without their own slack
        box_max = (
            cap_redundant_rows(Gq, np.full(m, np.inf), lb, ub, np.empty(G.shape), np.empty(m)) - 1.0
        )  # max over the box of G_i x
        nr, mr = be._dims
        kept = set(be._rows[:mr].tolist())
        assert kept == {i for i in range(m) if not box_max[i] <= h[i]}
        assert nr == nx - (m - mr - 1 + (m - 1 in kept))  # the passivity row has no slack
        dropped += m - mr
    assert dropped > 0


def test_piqp_reduction_keeps_a_slack_that_is_not_pure():
    rng = np.random.default_rng(5)
    P, q, G, h, lb, ub, rows = _filter_qp(rng)
    q[6 + 7] = 1.0  # the first joint-limit slack now has a linear cost: it must stay
    problem = qpsolvers.Problem(P, q, G, h, None, None, lb, ub)
    be = PiqpBackend()
    be.prepare(problem)
    PIQP_REDUCE(
        P,
        q,
        G,
        h,
        lb,
        ub,
        be._slack_col,
        be._Pr,
        be._qr,
        be._Gr,
        be._hr,
        be._lbr,
        be._ubr,
        be._cols,
        be._rows,
    )
    _, status = be.solve(problem)
    assert status == "solved" and 7 in be._rows[: be._dims[1]]


def test_other_array_types_are_converted():
    """float32 or non-contiguous arrays: no compiled signature matches (nothing compiles
    mid-run); converted, they give the same answer."""
    s, q_nom = next(random_states(2, 1))
    s.wrench[:] = 1.0
    f_ref = SafetyFilter()
    u_ref = f_ref.step(s, q_nom)
    for odd in (
        dataclasses.replace(s, J=np.asfortranarray(s.J)),
        dataclasses.replace(s, q=s.q.astype(np.float32).astype(float)[::1]),
        dataclasses.replace(s, point_jacobians=s.point_jacobians.astype(np.float32)),
    ):
        f = SafetyFilter()
        n_sigs = len(BUILD.signatures)
        u = f.step(odd, q_nom)
        np.testing.assert_allclose(u, u_ref, rtol=1e-6, atol=1e-6)
        assert len(BUILD.signatures) == n_sigs


@pytest.mark.parametrize("kind", ["read-only", "float32", "strided", "list"])
def test_an_answer_of_another_type_is_used_as_the_same_answer(kind):
    """A backend's x read-only, of another dtype or layout: the same command (the finish
    kernel gets a float64 copy)."""
    s, q_nom = next(random_states(5, 1))
    ref = SafetyFilter()
    u_ref = ref.step(s, q_nom)
    f = SafetyFilter()
    solve = f.backend.solve

    def odd_solve(problem):
        x, status = solve(problem)
        if kind == "read-only":
            x = x.copy()
            x.flags.writeable = False
        elif kind == "float32":
            return x.astype(np.float64).astype(np.float32).astype(np.float64)[::1], status
        elif kind == "strided":
            x = np.repeat(x, 2)[::2]
        else:
            x = x.tolist()
        return x, status

    f.backend = type("Odd", (), {"solve": staticmethod(odd_solve)})()
    u = f.step(s, q_nom)
    assert f.last_report.qp_status == "solved"
    np.testing.assert_allclose(u, u_ref, rtol=1e-6, atol=1e-7)


def test_custom_barrier_class_writes_its_own_rows():
    class MyObstacle(ObstacleBarrier):
        pass

    s, q_nom = next(random_states(4, 1))
    f = SafetyFilter()
    f.barriers["obstacle"] = MyObstacle(10.0, 0.25)
    u = f.step(s, q_nom)
    assert not f._packed[1]  # the rows came from the object
    np.testing.assert_allclose(u, SafetyFilter().step(s, q_nom), rtol=1e-9, atol=1e-11)


def test_pickled_fast_filter_continues_bit_for_bit():
    f = SafetyFilter(goal_task=True)
    states = list(random_states(6, 60))
    for s, q in states[:30]:
        f.step(s, q)
    g = pickle.loads(pickle.dumps(f))
    assert g._packed is None
    for s, q in states[30:]:
        np.testing.assert_array_equal(f.step(s, q), g.step(s, q))
        assert f.tank_energy == g.tank_energy


def test_piqp_expand_rebuilds_the_slacks():
    rng = np.random.default_rng(9)
    P, q, G, h, lb, ub, rows = _filter_qp(rng)
    m, nx = G.shape
    be = PiqpBackend()
    be.prepare(qpsolvers.Problem(P, q, G, h, None, None, lb, ub))
    nr, mr = PIQP_REDUCE(
        P,
        q,
        G,
        h,
        lb,
        ub,
        be._slack_col,
        be._Pr,
        be._qr,
        be._Gr,
        be._hr,
        be._lbr,
        be._ubr,
        be._cols,
        be._rows,
    )
    xr = rng.normal(size=nr)
    x = np.empty(nx)
    PIQP_EXPAND(xr, nr, be._cols, G, h, be._slack_col, x)
    np.testing.assert_array_equal(x[be._cols[:nr]], xr)
    for i in set(range(m)) - set(be._rows[:mr].tolist()):
        c = be._slack_col[i]
        if c >= 0 and c not in be._cols[:nr]:
            assert (
                x[c] == max(0.0, G[i, :6] @ x[:6] - h[i])
                or abs(x[c] - max(0.0, G[i, :6] @ x[:6] - h[i])) < 1e-12
            )
