"""Robustness, CBFs, solver and numerics (issue 6, cases 10-15), on the filtered environment.

Not repeated here: the core's fake-solver tests on a synthetic state
(``test_filter_qp.py::test_a_failed_solve_gives_zero_velocity_and_a_reported_fault``), hard rows
(``test_hard_obstacle_rows_have_no_slack_and_infeasibility_falls_back``), the raw environment's
divergence test (``test_env.py::test_divergence_ends_the_episode_with_a_reason``).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from envs.scenarios import make_scenario
from envs.trajectories import ObstacleTrajectory, Static
from filters import SOLVER_BACKENDS, QpsolversBackend


@dataclasses.dataclass(frozen=True)
class Teleport(ObstacleTrajectory):
    """Parked far away, then at ``t_jump`` [s] suddenly at ``pos`` (at rest)."""

    pos: tuple[float, float, float]
    t_jump: float

    def pos_vel(self, t):
        if t < self.t_jump:
            return np.array([2.0, 2.0, 1.0]), np.zeros(3)
        return np.asarray(self.pos, dtype=float), np.zeros(3)


def _scene(obstacle, **kw):
    sc = make_scenario("paper_obstacle", np.random.default_rng(0))
    return dataclasses.replace(sc, obstacle=obstacle, **kw)


# ---------------------------------------------------------------- case 10
def test_obstacle_teleported_into_the_robot(monitored):
    """h < 0 at once: no crash, slack reported, the command pushes the robot out, h recovers."""
    m = monitored(_scene(Teleport((0.58, 0.17, 0.42), 0.1)))  # 5 cm from the start TCP
    m.reset(seed=0)
    h, slack, dist = [], [], []
    for _ in range(2500):
        info = m.step(np.zeros(6))[4]
        h.append(info["cbf"]["obstacle"])
        slack.append(info["slack"]["obstacle"])
        dist.append(info["obstacle_distance"])
    h, slack, dist = map(np.array, (h, slack, dist))
    k0 = int(np.argmax(h < 0))
    assert 40 <= k0 <= 60 and h[k0] < 0  # the jump
    assert slack[k0 : k0 + 20].max() > 0  # reported
    assert dist[k0 + 100] > dist[k0] + 0.02  # pushed out
    assert h[-1] >= -1e-6 and dist[-1] >= 0.25 - 1e-3  # recovered
    # PIQP gives up on a few of the deep-slack problems (found: 35 of 2500 steps); those are
    # clean zero-velocity fallbacks, checked by the monitor like every other step
    assert set(m.statuses) <= {"solved", "not_found"}
    assert m.statuses.get("not_found", 0) <= 0.03 * 2500, m.statuses


# ---------------------------------------------------------------- case 11
def test_obstacle_in_conflict_with_joint_limits(monitored):
    """Joint limits tight around the start pose and an obstacle that needs a large motion to
    avoid: the obstacle's slack is reported, the joint limits hold."""
    sc = _scene(Teleport((0.58, 0.17, 0.42), 0.02))
    q0 = sc.q0
    lim = {"q_min": tuple(q0 - 0.05), "q_max": tuple(q0 + 0.05)}
    # hard joint-limit rows (inf weight): q_dot = 0 satisfies them inside the limits, so the QP
    # stays feasible; with a finite weight (found: 1e9) the limits yield ~1e-5 rad to the obstacle
    m = monitored(sc, config={**lim, "slack_weight_joint_limits": math.inf})
    m.reset(seed=0)
    slack = []
    for _ in range(1500):
        info = m.step(np.zeros(6))[4]
        slack.append(info["slack"]["obstacle"])
        q = m.base.robot_state().q
        # within 1e-5 rad (the CBF holds in continuous time; found: 1.7e-6 rad of overshoot)
        assert (q >= q0 - 0.05 - 1e-5).all() and (q <= q0 + 0.05 + 1e-5).all(), q - q0
    assert max(slack) > 0.1 and info["violation"]["obstacle"]
    assert not info["violation"]["joint_limits"]


# ---------------------------------------------------------------- case 12
class FakeSolver:
    """A backend that fails in a chosen way (``filters.solvers``' protocol: ``solve(problem) ->
    (x | None, status)``, registered by name in ``SOLVER_BACKENDS``: the injection point)."""

    def __init__(self, kind):
        self.kind = kind
        self.real = QpsolversBackend("daqp")

    def solve(self, problem):
        n = problem.q.shape[0]
        x, status = self.real.solve(problem)
        if self.kind == "none":
            return None, "not_found"
        if self.kind == "status":  # a correct x, but the solver says it did not converge
            return x, "max_iter_reached"
        if self.kind == "nan":
            return np.full(n, np.nan), "found"
        if self.kind == "violating":  # "solved", but beyond the speed bound
            bad = x.copy()
            bad[0] = problem.ub[0] + 0.5
            return bad, "found"
        if self.kind == "nominal":  # the (clipped) reference, every row excused by slack
            bad = np.full(n, 1e3)
            q_ref = -problem.q[:6] / problem.P[0, 0]
            bad[:6] = np.clip(q_ref, problem.lb[:6], problem.ub[:6])
            return bad, "solved"
        raise AssertionError(self.kind)


@pytest.mark.parametrize(
    ("kind", "status"),
    [
        ("none", "not_found"),
        ("status", "max_iter_reached"),
        ("nan", "non_finite"),
        ("violating", "residual"),
        ("nominal", "suboptimal"),
    ],
)
def test_a_failing_solver_gives_zero_velocity(monitored, monkeypatch, kind, status):
    monkeypatch.setitem(SOLVER_BACKENDS, "fake", lambda options: FakeSolver(kind))
    m = monitored(_scene(Teleport((0.58, 0.17, 0.42), 0.0)), config={"solver": "fake"})
    m.reset(seed=0)
    for k in range(20):
        info = m.step(np.full(6, 0.8))[4]
        assert info["qp_status"] == status and info["qp_fallback"]
        assert info["qp_failures"] == k + 1
        assert not info["q_dot_safe"].any() and not m.base.data.ctrl.any()  # never the nominal
        assert info["tank_energy"] == m.env.filter.config.T0


# ---------------------------------------------------------------- case 13
@pytest.mark.parametrize(
    "q0",
    [
        [np.pi, -1.8, 2.0, -1.77, 0.0, 0.0],  # wrist: wrist_2 = 0 aligns wrist_1 and wrist_3
        [np.pi, -1.2, 0.0, -1.9, -1.57, 0.0],  # elbow stretched
        [0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0],  # arm stretched upwards (elbow and wrist)
    ],
    ids=["wrist", "elbow", "stretched"],
)
def test_singular_configurations_give_finite_bounded_commands(monitored, q0):
    sc = _scene(Static([0.3, 0.5, 1.2]), q0=np.array(q0))
    m = monitored(sc, env_kwargs={"ft_noise_std": (2.0, 0.2)})
    m.reset(seed=0)
    rng = np.random.default_rng(0)
    for k in range(600):
        a = rng.uniform(-1, 1, 6) if k % 100 < 50 else np.zeros(6)
        info = m.step(a)[4]
        assert np.isfinite(info["q_dot_ref"]).all()
        assert np.abs(m.env.filter.admittance.v_a).max() < 100.0
    assert m.statuses.get("solved", 0) >= 590


# ---------------------------------------------------------------- case 14
@pytest.mark.parametrize("solver", ["piqp", "daqp"])
def test_slack_weights_from_1e2_to_1e9_keep_every_safety_property(monitored, solver):
    """The same run (obstacle teleported into the robot: slack active) with every slack weight
    from 1e2 to 1e9: the answer agrees with the 1e9 one within what the weight allows, or the step
    is a clean reported fallback."""
    runs = {}
    for w in (1e2, 1e4, 1e6, 1e9):
        m = monitored(
            _scene(Teleport((0.58, 0.17, 0.42), 0.02)),
            config={"solver": solver, "slack_weight_obstacle": w, "slack_weight_joint_limits": w},
        )
        m.reset(seed=0)
        out = []
        for _ in range(60):  # open loop: the same states for all weights
            info = m.step(np.full(6, 0.3))[4]
            out.append((info["q_dot_safe"], info["qp_status"]))
        runs[w] = out
    ref = runs[1e9]
    for w, out in runs.items():
        for (u, st), (u_ref, st_ref) in zip(out[:5], ref[:5], strict=True):
            if st != "solved" or st_ref != "solved":
                assert not u.any() or not u_ref.any()  # a fallback is zero velocity
                continue
            np.testing.assert_allclose(u, u_ref, atol=50.0 / w + 1e-4)


# ---------------------------------------------------------------- case 15
def test_mujoco_divergence_through_the_filter_is_survived(monitored, in_tmp_dir):
    m = monitored(_scene(Static([2.0, 2.0, 1.0])))
    m.reset(seed=0)
    m.step(np.zeros(6))
    u = m.base
    u.data.xfrc_applied[u._tool, :3] = 1e25  # an absurd force
    for _ in range(5):
        _, _, terminated, _, info = m.step(np.zeros(6))
        if terminated:
            break
    assert terminated and "diverged" in info["termination_reason"]
    m.reset(seed=0)  # a reset recovers
    _, _, terminated, _, info = m.step(np.zeros(6))
    assert not terminated and info["qp_status"] == "solved"
