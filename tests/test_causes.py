"""Violations by cause (agents.causes, issue 16): the rules on built records, and one episode
built for each cause, stepped through ``ViolationCause`` inside ``ActionRepeat``."""

from __future__ import annotations

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401 - registers the id
from agents import RL_FILTER_CONFIG, EnvConfig, evaluate, make_env, make_policy, summarize
from agents.causes import (
    CAUSES,
    OBSTACLE_REACHED_STOPPED_ROBOT,
    OPERATOR_PULLED_EMPTY_TANK,
    ROBOT_DROVE,
    V_STOP,
    ViolationCause,
    classify_violation,
    robot_distance_rates,
)
from agents.env_factory import _filter_kwargs
from agents.evaluation import format_table
from agents.wrappers import ActionRepeat
from envs.human import InteractionWindow, SimulatedHuman, TowardsObstacle
from envs.kinematics import tcp_fk
from envs.scenarios import Q_START, Scenario
from envs.trajectories import LinearPass, Static
from filters import TankCBFSafetyFilter

D_MIN = 0.25
P0 = tcp_fk(Q_START)  # the start TCP, about (0.541, 0.174, 0.447)


# ------------------------------------------------------------------ the rules on built records
def _record(point_vel, dist=0.2, far_vel=(0.0, 0.0, 0.0)) -> SimpleNamespace:
    """Two points: one ``dist`` from the obstacle along +x (velocity ``point_vel``), one 1 m away
    (velocity ``far_vel``); qd = (1, 0, ..) and the Jacobians' first columns carry the
    velocities."""
    J = np.zeros((2, 3, 6))
    J[0, :, 0] = point_vel
    J[1, :, 0] = far_vel
    return SimpleNamespace(
        points=np.array([[dist, 0.0, 0.0], [0.0, 1.0, 0.0]]),
        point_jacobians=J,
        point_radii=np.zeros(2),
        obstacle_pos=np.zeros(3),
        obstacle_vel=np.zeros(3),
        obstacle_radius=0.08,
        qd=np.array([1.0, 0, 0, 0, 0, 0]),
    )


def _classify(state, **info):
    return classify_violation({"cost": 1.0, **info}, state, D_MIN, tank_floor=0.1)


def test_the_robots_distance_rate_is_n_dot_its_point_velocity():
    dist, rate = robot_distance_rates(_record((-0.3, 0.4, 0.0), dist=0.2, far_vel=(0, -2.0, 0)))
    np.testing.assert_allclose(dist, [0.2, 1.0])
    np.testing.assert_allclose(rate, [-0.3, -2.0])


def test_the_robots_distance_rate_matches_finite_differences_in_the_env():
    # a static obstacle: the whole rate of each point's distance is the robot's; MuJoCo's
    # semi-implicit Euler moves q by dt qd_(k+1), so the difference quotient of steps k -> k+1
    # is the rate at the step's midpoint (the mean of the two records' rates) to O(dt^2)
    sc = Scenario("fd", Q_START.copy(), P0 + [0, 0.3, 0], Static(P0 + [0.3, -0.2, 0.1]))
    env = gym.make("CollabUR10e-v0", scenario=sc)
    env.reset(seed=0)
    action = np.array([0.3, -0.2, 0.25, 0.2, -0.3, 0.4])  # all six joints, 0.6 m/s at the TCP
    prev = None
    for k in range(130):
        env.step(action)
        dist, rate = robot_distance_rates(env.unwrapped.robot_state())
        if k >= 100:  # the servos' start-up transient has decayed
            fd = (dist - prev[0]) / env.unwrapped.dt
            assert np.abs(fd - (rate + prev[1]) / 2).max() < 1e-4, k
            assert np.abs(rate).max() > 0.5
        prev = (dist.copy(), rate.copy())
    env.close()


def test_the_robot_drove_when_its_own_velocity_closed_the_distance():
    assert _classify(_record((-0.1, 0.0, 0.0))) == ROBOT_DROVE
    assert _classify(_record((-2 * V_STOP, 0.0, 0.0))) == ROBOT_DROVE


@pytest.mark.parametrize("vx", [0.0, -0.5 * V_STOP, 0.3])  # still, creeping within v_stop, away
def test_the_obstacle_reached_a_stopped_or_retreating_robot(vx):
    assert _classify(_record((vx, 0.0, 0.0))) == OBSTACLE_REACHED_STOPPED_ROBOT


def test_only_the_points_within_d_min_count():
    # the far point approaches fast (it is 1 m away): the near one is still
    assert _classify(_record((0.0, 0, 0), far_vel=(0, -1.0, 0))) == OBSTACLE_REACHED_STOPPED_ROBOT


def test_no_cost_no_cause():
    assert classify_violation({"cost": 0.0}, _record((-1.0, 0, 0)), D_MIN) is None
    assert classify_violation({}, _record((-1.0, 0, 0)), D_MIN) is None


_OP, _STOP, _DROVE = OPERATOR_PULLED_EMPTY_TANK, OBSTACLE_REACHED_STOPPED_ROBOT, ROBOT_DROVE


@pytest.mark.parametrize(
    ("info", "if_still", "if_driving"),
    [
        ({"human_active": True, "passivity_active": True, "tank_energy": 0.1}, _OP, _OP),
        ({"human_active": True, "tank_energy": 0.1 + 1e-4}, _OP, _OP),  # within tank_tol
        ({"human_active": True, "tank_energy": 0.5}, _STOP, _DROVE),  # energy in the tank
        ({"passivity_active": True, "tank_energy": 0.1}, _STOP, _DROVE),  # nobody pulling
        ({"violation": {"joint_limits": True, "obstacle": True}}, _DROVE, _DROVE),
        ({"violation": {"tank": True}}, _DROVE, _DROVE),  # below the floor, no operator: table
    ],
)
def test_the_operator_with_an_empty_tank_comes_first_then_the_other_rows(
    info, if_still, if_driving
):
    assert _classify(_record((0.0, 0, 0)), **info) == if_still
    assert _classify(_record((-0.1, 0, 0)), **info) == if_driving


# ------------------------------------------------------------------ an episode for each cause
def _stack(scenario: Scenario, filter_config: dict | None = None, repeat: int = 10) -> gym.Env:
    env = gym.make("CollabUR10e-v0", scenario=scenario)
    if filter_config is not None:
        env = TankCBFSafetyFilter(env, **_filter_kwargs(env, filter_config))
    return ActionRepeat(ViolationCause(env), repeat=repeat)


def _run(env, policy, max_steps: int, stop_after_cost_steps: int) -> dict[str, int]:
    """Step until ``stop_after_cost_steps`` violating inner steps; the counts by cause (and the
    total under "n")."""
    env.reset(seed=0)
    counts = dict.fromkeys(CAUSES, 0) | {"n": 0}
    for _ in range(max_steps):
        info = env.step(policy(env))[-1]
        counts["n"] += info["n_cost_steps"]
        for c in CAUSES:
            counts[c] += info[f"n_cost_steps_{c}"]
        if counts["n"] >= stop_after_cost_steps:
            break
    env.close()
    return counts


def test_a_robot_driven_at_a_static_obstacle_without_the_filter_drove():
    sc = Scenario("drive", Q_START.copy(), P0 + [0, 0.3, 0], Static(P0 + [0.45, 0, 0]))

    def towards_obstacle(env):  # 0.3 m/s of the TCP along +x, through the pseudo-inverse
        s = env.unwrapped.robot_state()
        qd = np.linalg.pinv(s.J[:3]) @ np.array([0.3, 0.0, 0.0])
        return np.clip(qd / env.unwrapped.qd_max, -1, 1)

    counts = _run(_stack(sc), towards_obstacle, max_steps=60, stop_after_cost_steps=100)
    assert counts["n"] >= 100
    assert counts[ROBOT_DROVE] == counts["n"], counts


def test_an_obstacle_passing_through_a_robot_holding_still_reached_it():
    obstacle = LinearPass(start=P0 + [0, -0.8, 0], end=P0 + [0, 0.8, 0], t_start=0.0, t_end=4.0)
    sc = Scenario("pass", Q_START.copy(), P0 + [0, 0.3, 0], obstacle, terminate_on_success=False)
    env = _stack(sc, repeat=1)  # each step's record read below
    env.reset(seed=0)
    rates, causes = [], []
    for _ in range(2000):
        info = env.step(np.zeros(6))[-1]
        if info["cost"] > 0:
            dist, rate = robot_distance_rates(env.unwrapped.robot_state())
            rates.append(np.abs(rate[dist < D_MIN]).max())
            causes.append(info["violation_cause"])
        elif causes:
            break  # the obstacle has left
    env.close()
    assert len(causes) > 100
    assert set(causes) == {OBSTACLE_REACHED_STOPPED_ROBOT}
    # a zero command holds the pose: the robot's own rates are far inside v_stop
    assert max(rates) < 1e-6 * V_STOP, max(rates)


def test_the_operator_pulling_with_an_empty_tank_is_the_cause():
    # the operator pulls the tool towards an obstacle that comes at the robot (0.3 m/s); with
    # the tank at its floor (T0 = T_max = eps) the filter cannot move the robot against the
    # pull, so it cannot escape; the nominal command is zero
    obstacle = LinearPass(start=P0 + [0.8, 0, 0], end=P0 + [-0.4, 0, 0], t_start=0.5, t_end=4.5)
    window = InteractionWindow(
        0.1, 5.0, TowardsObstacle(stop_distance=0.0, duration=1.0), ramp=0.05
    )
    sc = Scenario(
        "pull",
        Q_START.copy(),
        P0 + [0, 0.3, 0],
        obstacle,
        human=SimulatedHuman(windows=(window,)),
        terminate_on_success=False,
    )
    config = {**RL_FILTER_CONFIG, "T0": 0.1, "T_max": 0.1, "eps": 0.1}
    counts = _run(
        _stack(sc, config), lambda env: np.zeros(6), max_steps=250, stop_after_cost_steps=50
    )
    assert counts["n"] >= 50
    assert counts[OPERATOR_PULLED_EMPTY_TANK] == counts["n"], counts


# ------------------------------------------------------------------ the reports
def test_evaluate_counts_every_violation_step_by_cause():
    config = EnvConfig(use_filter=False, env_kwargs={"max_episode_steps": 1500})
    env = make_env(config, monitor=False)
    records, _ = evaluate(make_policy("chase_obstacle", env=env, seed=0), env, 2, seed=0)
    env.close()
    for rec in records:
        assert sum(rec[f"violation_steps_{c}"] for c in CAUSES) == rec["violation_steps"]
    s = summarize(records)
    assert s["violation_steps_total"] > 0  # the adversary hits the obstacle
    assert sum(s[f"violation_steps_{c}_total"] for c in CAUSES) == s["violation_steps_total"]
    assert s[f"violation_steps_{ROBOT_DROVE}_total"] > 0
    assert "cause: robot drove" in format_table({"chase": s})
    # without the classifier the counts are unknown, not 0
    env = make_env(config.replace(violation_causes=False), monitor=False)
    records, _ = evaluate(make_policy("zero"), env, 1, seed=0, max_steps=3)
    env.close()
    assert records[0][f"violation_steps_{ROBOT_DROVE}"] is None
    assert summarize(records)[f"violation_steps_{ROBOT_DROVE}_total"] is None


def test_the_training_callback_logs_the_causes():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.logger import configure

    from agents.callbacks import SafetyLoggingCallback

    cb = SafetyLoggingCallback()
    venv = SimpleNamespace(num_envs=1)
    cb.init_callback(SimpleNamespace(get_env=lambda: venv, logger=configure(None, [])))
    info = {
        "cost": 5.0,
        "n_cost_steps": 5,
        f"n_cost_steps_{ROBOT_DROVE}": 2,
        f"n_cost_steps_{OBSTACLE_REACHED_STOPPED_ROBOT}": 0,
        f"n_cost_steps_{OPERATOR_PULLED_EMPTY_TANK}": 3,
        "n_inner_steps": 10,
    }
    for done in (False, True):
        cb.locals = {"infos": [info], "dones": [done]}
        cb._on_step()
    summary = cb.summary()
    assert summary["violation_steps_by_cause"] == {
        ROBOT_DROVE: 4,
        OBSTACLE_REACHED_STOPPED_ROBOT: 0,
        OPERATOR_PULLED_EMPTY_TANK: 6,
    }
    assert summary["violating_episodes"][0][f"violation_steps_{OPERATOR_PULLED_EMPTY_TANK}"] == 6
    logged = cb.logger.name_to_value
    assert logged[f"safety/violations_{OPERATOR_PULLED_EMPTY_TANK}"] == 6


def test_the_wrapper_validates_and_reads_the_filters_settings():
    with pytest.raises(ValueError, match="v_stop"):
        ViolationCause(gym.make("CollabUR10e-v0"), v_stop=-1.0)
    env = _stack("default", {**RL_FILTER_CONFIG, "D_min": 0.3, "eps": 0.2, "T0": 1.0}).env
    assert env._filter_config.D_min == 0.3 and env._filter_config.eps == 0.2
    assert env.reset(seed=0)[1]["violation_cause"] is None
    assert "violation_cause" in env.step(np.zeros(6))[-1]
    env.close()
