"""Scenarios, obstacle trajectories and the simulated operator."""

import gymnasium as gym
import numpy as np
import pytest

import envs
from envs.human import HandWaypoints, InteractionWindow, PushPull, SimulatedHuman, TowardsObstacle
from envs.scenarios import PAPER_GOAL, Q_START
from envs.trajectories import Circle, LinearPass, Static, Waypoints, random_waypoints


@pytest.mark.parametrize(
    "traj",
    [
        Static([0.5, 0.2, 0.3]),
        LinearPass([0.8, -0.5, 0.3], [0.8, 1.0, 0.3], 1.0, 5.0),
        Circle([0.7, 0.0, 0.4], 0.2, 5.0, 0.3),
        Circle([0.7, 0.0, 0.4], 0.2, -3.0),
        Waypoints([[0.6, 0, 0.2], [0.8, 0.3, 0.5], [0.5, -0.4, 0.4]], [0.5, 2.0, 4.0]),
        random_waypoints(np.random.default_rng(0), [0.5, -0.5, 0.1], [1.0, 0.5, 0.8]),
    ],
)
def test_trajectory_velocity_is_the_exact_derivative(traj):
    h = 1e-6
    for t in np.linspace(0.0, 9.0, 91) + 0.0123:
        p, v = traj.pos_vel(t)
        fd = (traj.pos_vel(t + h)[0] - traj.pos_vel(t - h)[0]) / (2 * h)
        assert np.allclose(v, fd, atol=1e-5), t
        assert p.shape == (3,) and v.shape == (3,)


def test_trajectory_arguments_are_validated():
    with pytest.raises(ValueError, match="t_end"):
        LinearPass([0, 0, 0], [1, 0, 0], 2.0, 1.0)
    with pytest.raises(ValueError, match="3-vector"):
        Static([0, 0])
    with pytest.raises(ValueError, match="increasing"):
        Waypoints([[0, 0, 0], [1, 0, 0]], [1.0, 1.0])


def test_operator_force_law_saturation_and_windows():
    w = InteractionWindow(1.0, 3.0, PushPull([1, 0, 0], 0.1, 1.0), ramp=0.0)
    h = SimulatedHuman(windows=(w,), stiffness=250.0, damping=35.0, max_force=150.0)
    p, v, obs = np.array([0.5, 0.0, 0.4]), np.zeros(3), np.array([2.0, 2.0, 1.0])
    f, active, _ = h.force(0.5, p, v, obs)
    assert not active and np.all(f == 0)
    f, active, x = h.force(1.0, p, v, obs)  # grab: the hand starts at the tool
    assert active and np.allclose(x, p) and np.allclose(f, 0)
    f, _, x = h.force(1.25, p, np.array([0.0, 0.1, 0.0]), obs)  # a quarter period: +0.1 m in x
    assert np.allclose(x, p + [0.1, 0, 0])
    assert np.allclose(f, 250.0 * np.array([0.1, 0, 0]) - 35.0 * np.array([0, 0.1, 0]))
    f, _, _ = h.force(1.25, p - [1.0, 0, 0], v, obs)  # 1.1 m stretch: saturated
    assert np.linalg.norm(f) == pytest.approx(150.0)
    f, active, _ = h.force(3.0, p, v, obs)  # released
    assert not active and np.all(f == 0)


def test_grip_envelope_ramps():
    w = InteractionWindow(1.0, 2.0, TowardsObstacle(), ramp=0.2)
    assert w.grip(0.99) == 0 and w.grip(1.1) == pytest.approx(0.5) and w.grip(1.5) == 1.0
    assert w.grip(1.9) == pytest.approx(0.5) and w.grip(2.0) == 0


def test_operator_force_is_read_by_the_sensor():
    env = gym.make("CollabUR10e-v0", scenario="paper_guided")
    env.reset(seed=0)
    prev_force, errs, active = None, [], []
    for _ in range(2200):  # to t = 4.4 s, inside the window
        _, _, _, _, info = env.step(np.zeros(6, dtype=np.float32))
        if prev_force is not None and info["human_active"]:
            # the sample of a step measures the force applied during it (set at the step before)
            errs.append(np.linalg.norm(info["ee_force"][:3] - prev_force))
            active.append(np.linalg.norm(prev_force))
        prev_force = info["human_force"].copy()
    assert max(active) > 20.0  # the operator pulls [N]
    assert max(errs) < 0.5  # read back (the held arm barely accelerates)
    # the torque about the TCP is ~0: the operator holds the tool at the TCP
    assert np.linalg.norm(info["ee_force"][3:]) < 0.05


def test_paper_scenarios_geometry():
    env = gym.make("CollabUR10e-v0", scenario="paper_guided")
    env.reset(seed=0)
    u = env.unwrapped
    p0 = u.robot_state().p
    for name in ("paper_guided", "paper_obstacle", "paper_passivity"):
        sc = envs.make_scenario(name, np.random.default_rng(0))
        assert np.array_equal(sc.q0, Q_START) and np.array_equal(sc.goal, PAPER_GOAL)
        assert 0.2 < np.linalg.norm(sc.goal - p0) < 0.4  # a few tens of cm
        assert sc.safety_distance == 0.25 and sc.repulsion_distance == 0.5
        assert not sc.terminate_on_success and sc.duration <= 10.0
    ts = np.linspace(0, 10, 1001)
    # guided: nothing in the way, one window, released well before the end
    sc = envs.make_scenario("paper_guided", None)
    assert all(np.linalg.norm(sc.obstacle.pos_vel(t)[0] - p0) > 1.5 for t in ts)
    (w,) = sc.human.windows
    assert isinstance(w.path, HandWaypoints) and w.t_end <= 5.0
    # obstacle: passes within D_min of the goal, starts and ends beyond D*, never near the base
    sc = envs.make_scenario("paper_obstacle", None)
    pos = np.array([sc.obstacle.pos_vel(t)[0] for t in ts])
    dg = np.linalg.norm(pos - sc.goal, axis=1)
    assert dg.min() < 0.1 and np.linalg.norm(pos[0] - p0) > 0.5
    assert np.all(dg[ts > 6.0] > 0.5) and np.all(np.hypot(pos[:, 0], pos[:, 1]) > 0.55)
    assert 2.0 < ts[np.argmin(dg)] < 4.0 and not sc.human.windows
    # passivity: static obstacle outside D* of start and goal; the operator aims inside D*
    sc = envs.make_scenario("paper_passivity", None)
    o, v = sc.obstacle.pos_vel(0.0)
    assert np.all(v == 0) and np.linalg.norm(o - p0) > 0.5 and np.linalg.norm(o - sc.goal) > 0.5
    (w,) = sc.human.windows
    target = w.path.hand(100.0, p0, o)
    assert np.linalg.norm(target - o) == pytest.approx(w.path.stop_distance)
    assert w.path.stop_distance < 0.5


def test_default_scenarios_keep_the_obstacle_away_from_the_base():
    env = gym.make("CollabUR10e-v0")
    ts = np.linspace(0, 10, 201)
    for seed in range(25):
        _, info = env.reset(seed=seed)
        sc = env.unwrapped.scenario
        pos = np.array([sc.obstacle.pos_vel(t)[0] for t in ts])
        assert np.all(np.hypot(pos[:, 0], pos[:, 1]) >= 0.55 - 1e-9)
        assert info["obstacle_distance"] >= 0.40
        assert 0.45 <= np.hypot(*sc.goal[:2]) <= 0.95 and 0.15 <= sc.goal[2] <= 0.7
        assert len(sc.human.windows) <= 2
        for w in sc.human.windows:
            assert 0.5 <= w.t_start < w.t_end <= 9.0


def test_a_scenario_instance_can_be_passed_and_modified():
    import dataclasses

    sc = envs.make_scenario("paper_passivity", None)
    sc = dataclasses.replace(sc, goal=np.array([0.7, 0.0, 0.4]))
    env = gym.make("CollabUR10e-v0", scenario=sc)
    env.reset(seed=0)
    assert np.array_equal(env.unwrapped.robot_state().goal_pos, [0.7, 0.0, 0.4])
