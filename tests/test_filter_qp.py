"""The QP: residuals on recorded problems, agreement between solvers, pass-through, faults."""

from __future__ import annotations

import math

import numpy as np
import pytest
import qpsolvers
from helpers import Q_HOME, WIDE, cartesian_state, ur10e_state

from filters import FilterConfig, QPLayout, QpsolversBackend, SafetyFilter, check_solution
from filters import _kernels as K

CODES = {
    K.NO_ANSWER: "not_found",
    K.NON_FINITE: "non_finite",
    K.RESIDUAL: "residual",
    K.SOLVED: "solved",
}

RESIDUAL_TOL = 1e-6  # the filter's default residual_tol: what every accepted answer must meet
AGREE_TOL = 1e-4  # [rad/s] two solvers' q_dot on the same problem (interior point vs active set)


def recorded_problems():
    """QPs recorded on UR10e DH states that make each row family matter."""
    rng = np.random.default_rng(0)
    out = []
    for goal in (False, True):
        f = SafetyFilter(goal_task=goal)
        q = Q_HOME.copy()
        for k in range(60):
            s0 = ur10e_state(q)
            obs = s0.p + np.array([0.0, 0.3 - 0.005 * k, 0.0])  # obstacle closing in
            F = np.zeros(6) if k < 20 else np.array([30.0, -10.0, 5.0, 1.0, 0.0, 0.5])
            s = ur10e_state(
                q,
                obstacle_pos=obs,
                obstacle_vel=(0.0, -2.5, 0.0),
                wrench=F,
                goal_pos=s0.p + np.array([0.3, 0.0, -0.2]),
            )
            u = f.step(s, rng.uniform(-1, 1, 6))
            out.append(f.last_problem)
            q = q + s.dt * u
    return out


PROBLEMS = recorded_problems()


def test_recorded_problems_cover_active_rows():
    active = {"obstacle": 0, "slack": 0}
    for prob in PROBLEMS:
        x = qpsolvers.solve_problem(prob, solver="daqp").x
        n = 6
        if np.any(prob.G[:, :n] @ x[:n] - prob.h > -1e-6):
            active["obstacle"] += 1
        if np.any(x[n:] > 1e-6):
            active["slack"] += 1
    assert active["obstacle"] > 10 and active["slack"] > 0


#: ProxQP through qpsolvers at the defaults of filters.solvers.DEFAULT_OPTIONS (tight, made for
#: the own-API backend, which caps the redundant rows first) stops at its iteration limit on 54
#: of these 120 problems; at its own limit (10_000), eps_abs 1e-9 and without the duality-gap
#: test it solves all of them (measured)
LOOSE = {"proxqp": {"eps_abs": 1e-9, "check_duality_gap": False, "max_iter": 10_000}}


@pytest.mark.filterwarnings("ignore:Converted matrix")  # clarabel wants sparse input
@pytest.mark.parametrize("solver", ["piqp", "daqp", "quadprog", "proxqp", "clarabel"])
def test_solvers_agree_within_residual_tolerance(solver):
    if solver not in qpsolvers.available_solvers:
        pytest.skip(f"{solver} not installed")
    ref = QpsolversBackend("daqp")
    backend = QpsolversBackend(solver, LOOSE.get(solver))
    for prob in PROBLEMS:
        x, _ = backend.solve(prob)
        status, viol = check_solution(prob, x, RESIDUAL_TOL)
        assert status == "solved", (solver, viol)
        x_ref, _ = ref.solve(prob)
        np.testing.assert_allclose(x[:6], x_ref[:6], atol=AGREE_TOL)


@pytest.mark.filterwarnings("ignore")
def test_an_inaccurate_solver_is_caught_by_the_check():
    """OSQP stops short of the tolerance on many of these problems: never accepted as solved."""
    backend = QpsolversBackend("osqp")
    for prob in PROBLEMS[::10]:
        x, _ = backend.solve(prob)
        status, viol = check_solution(prob, x, RESIDUAL_TOL)
        assert (status == "solved") == (viol <= RESIDUAL_TOL)
        if status == "solved":
            x_ref = qpsolvers.solve_problem(prob, solver="daqp").x
            np.testing.assert_allclose(x[:6], x_ref[:6], atol=AGREE_TOL)


def test_last_problem_is_a_copy_and_re_solves_to_the_command():
    f = SafetyFilter(solver="daqp")
    s = ur10e_state(
        Q_HOME, obstacle_pos=ur10e_state(Q_HOME).p + [0.0, 0.3, 0.0], obstacle_vel=(0.0, -1.0, 0.0)
    )
    u = f.step(s, np.full(6, 0.5))
    p1 = f.last_problem
    assert isinstance(p1, qpsolvers.Problem)
    x = qpsolvers.solve_problem(p1, solver="quadprog").x
    np.testing.assert_allclose(x[:6], u, atol=1e-6)
    f.step(s, np.zeros(6))
    assert not np.shares_memory(p1.q, f.last_problem.q)
    assert not np.allclose(p1.q, f.last_problem.q)


@pytest.mark.parametrize("solver", ["piqp", "daqp"])
def test_pass_through(solver):
    """A nominal command that violates nothing comes back unchanged, with zero slack."""
    rng = np.random.default_rng(1)
    f = SafetyFilter(solver=solver)
    for _ in range(20):
        q = Q_HOME + rng.uniform(-0.5, 0.5, 6)
        s = ur10e_state(q, obstacle_pos=(3.0, 3.0, 3.0))
        nominal = rng.uniform(-0.5, 0.5, 6)
        u = f.step(s, nominal)
        r = f.last_report
        np.testing.assert_allclose(u, nominal, atol=1e-6)
        assert r.qp_status == "solved" and not r.fallback
        assert all(abs(v) <= 1e-6 for v in r.slack.values())
        assert not r.passivity_active and not r.intervened


def test_speed_bounds_are_hard_and_zero_is_always_inside_the_acceleration_box():
    f = SafetyFilter(qdd_max=(5.0,) * 6)
    s = ur10e_state(Q_HOME)
    qd_max = np.array(f.config.qd_max)
    dv = 5.0 * s.dt
    prev = np.zeros(6)
    for k in range(80):
        nominal = (10.0 if k < 30 else -10.0) * np.ones(6)
        # the box: speed limits, acceleration limits around the previous command, widened to 0
        lb = np.maximum(-qd_max, np.minimum(prev - dv, 0.0))
        ub = np.minimum(qd_max, np.maximum(prev + dv, 0.0))
        np.testing.assert_array_equal(f.bounds(), (lb, ub))
        assert np.all(lb <= 0) and np.all(ub >= 0)
        u = f.step(s, nominal)
        assert np.all(lb <= u) and np.all(u <= ub) and np.all(np.abs(u) <= qd_max)
        prev = u
    assert np.all(u < 0)  # it did turn round


class _Backend:
    """A backend returning a fixed answer, to test the filter's checks."""

    def __init__(self, kind):
        self.kind = kind

    def solve(self, problem):
        n = problem.q.shape[0]
        if self.kind == "none":
            return None, "not_found"
        if self.kind == "nan":
            return np.full(n, np.nan), "found"
        if self.kind == "raise":
            raise RuntimeError("boom")
        if self.kind == "violating":  # claims success, breaks the speed bound
            return np.full(n, 100.0), "found"
        raise AssertionError


@pytest.mark.parametrize(
    ("kind", "status"), [("none", "not_found"), ("nan", "non_finite"), ("violating", "residual")]
)
def test_a_failed_solve_gives_zero_velocity_and_a_reported_fault(kind, status):
    f = SafetyFilter(**WIDE)
    f.backend = _Backend(kind)
    s = cartesian_state(np.zeros(6), wrench=(10.0, 0, 0, 0, 0, 0))
    T0 = f.tank_energy
    u = f.step(s, np.ones(6))
    r = f.last_report
    assert not u.any() and r.fallback and r.qp_status == status and r.n_qp_failures == 1
    assert f.tank_energy == T0  # zero velocity keeps T
    assert all(np.isfinite(list(r.slack.values())))


def test_an_exception_in_the_solver_is_a_fault_not_a_crash():
    class Raising(QpsolversBackend):
        def solve(self, problem):
            try:
                raise RuntimeError("boom")
            except RuntimeError as exc:
                return None, f"solver_error: {exc}"

    f = SafetyFilter(**WIDE)
    f.backend = Raising("daqp")
    u = f.step(cartesian_state(np.zeros(6)), np.ones(6))
    assert not u.any() and f.last_report.qp_status.startswith("solver_error")


def test_hard_obstacle_rows_have_no_slack_and_infeasibility_falls_back():
    cfg = FilterConfig(slack_weight_obstacle=math.inf, **WIDE)
    f = SafetyFilter(cfg, solver="daqp")
    # obstacle rushing at the robot faster than the speed bounds allow to escape: infeasible
    s = cartesian_state(np.zeros(6), obstacle_pos=(0.2, 0, 0), obstacle_vel=(-50.0, 0, 0))
    u = f.step(s, np.zeros(6))
    L = f._assembler.layout
    assert dict((n, c) for n, _, c in L.families)["obstacle"] is None
    assert f.last_report.fallback and not u.any()
    soft = SafetyFilter(solver="daqp", **WIDE)
    u = soft.step(s, np.zeros(6))
    assert not soft.last_report.fallback and u[0] < -1.0 and soft.last_report.slack["obstacle"] > 0


def test_layout():
    L = QPLayout.build(6, 4, goal=True, passivity=True, hard={})
    assert (L.n_rows, L.n_slack, L.nx, L.passivity) == (12, 11, 17, 11)
    L = QPLayout.build(6, 4, goal=False, passivity=False, hard={"joint_limits": True})
    assert (L.n_rows, L.n_slack, L.passivity) == (10, 4, None)


def test_check_solution_measures_violations():
    prob = PROBLEMS[-1]
    x = qpsolvers.solve_problem(prob, solver="daqp").x
    assert check_solution(prob, x, 1e-6)[0] == "solved"
    bad = x.copy()
    bad[0] = prob.ub[0] + 1e-3
    status, viol = check_solution(prob, bad, 1e-6)
    assert status == "residual" and viol >= 1e-3 - 1e-12
    assert check_solution(prob, None, 1e-6)[0] == "not_found"


def test_the_answer_check_equals_check_solution():
    """``QPAssembler.check`` (one stacked matrix-vector product) gives the status and the largest
    violation of :func:`check_solution`, on answers that pass and on answers that fail."""
    f = SafetyFilter(solver="daqp", qdd_max=(5.0,) * 6)
    rng = np.random.default_rng(4)
    q = Q_HOME.copy()
    for k in range(40):
        s0 = ur10e_state(q)
        s = ur10e_state(
            q,
            obstacle_pos=s0.p + np.array([0.0, 0.3 - 0.005 * k, 0.0]),
            obstacle_vel=(0.0, -2.5, 0.0),
            wrench=(30.0, -10.0, 5.0, 1.0, 0.0, 0.5),
        )
        u = f.step(s, rng.uniform(-1, 1, 6))
        asm = f._assembler
        x = qpsolvers.solve_problem(asm.problem, solver="daqp").x
        for cand in (
            x,
            x + 1e-3,
            x - rng.uniform(0, 1e-5, x.shape),
            np.full_like(x, np.nan),
            np.full_like(x, np.inf),
            None,
            x[:-1],
        ):
            code, viol = K._check_answer(
                np.zeros(0) if cand is None else cand, asm.A, asm._b, np.empty(len(asm._b)), 1e-6
            )
            fast = (CODES[code], viol if code != K.SOLVED else max(viol, 0.0))
            ref = check_solution(asm.problem, cand, 1e-6)
            assert fast[0] == ref[0]
            assert fast[1] == pytest.approx(ref[1], abs=1e-12) or fast[1] == ref[1]
        q = q + s.dt * u
