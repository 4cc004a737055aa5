"""CollabUR10e-v0: registration, spaces, the state record, reward, episode end, faults, checkers."""

import importlib
import pathlib
import re
import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from helpers import check_command
from render_utils import requires_gl

import envs
from envs.scenarios import Q_START, Scenario
from envs.trajectories import Static

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _scene(goal=(0.7, 0.2, 0.4), obstacle=(2.0, 2.0, 1.0), **kw):
    return Scenario("test", Q_START.copy(), np.array(goal, dtype=float), Static(obstacle), **kw)


def _random_actions(n, seed=0):
    return np.random.default_rng(seed).uniform(-1, 1, (n, 6)).astype(np.float32)


def test_registration_is_idempotent_and_entry_point_resolves():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        envs.register_envs()
        envs.register_envs()
    spec = gym.spec("CollabUR10e-v0")
    assert spec.max_episode_steps == 5000
    text = (ROOT / "pyproject.toml").read_text()
    assert '"envs:register_envs"' in text
    mod, fn = "envs:register_envs".split(":")
    assert callable(getattr(importlib.import_module(mod), fn))


def test_spaces_are_the_documented_boxes_and_dt_is_2_ms():
    env = gym.make("CollabUR10e-v0")
    assert env.action_space == gym.spaces.Box(-1, 1, (6,), np.float32)
    assert env.observation_space.shape == (30,) and env.observation_space.dtype == np.float64
    assert np.all(np.isfinite(env.observation_space.high))
    assert np.array_equal(env.observation_space.low, -envs.OBS_HIGH)
    u = env.unwrapped
    assert u.dt == pytest.approx(0.002)
    assert np.allclose(u.qd_max, np.deg2rad([120, 120, 180, 180, 180, 180]))
    assert isinstance(u.model, mujoco.MjModel) and isinstance(u.data, mujoco.MjData)


def test_observation_layout_matches_the_record():
    env = gym.make("CollabUR10e-v0")
    env.reset(seed=3)
    for a in _random_actions(20):
        obs, *_ = env.step(a)
    s = env.unwrapped.robot_state()
    S = envs.OBS_SLICES
    assert np.array_equal(obs[S["q"]], s.q) and np.array_equal(obs[S["qd"]], s.qd)
    assert np.array_equal(obs[S["p"]], s.p)
    assert np.allclose(obs[S["goal_rel"]], s.goal_pos - s.p)
    assert np.allclose(obs[S["obstacle_rel"]], s.obstacle_pos - s.p)
    assert np.array_equal(obs[S["obstacle_vel"]], s.obstacle_vel)
    assert np.array_equal(obs[S["wrench"]], s.wrench)
    d = env.unwrapped.data
    assert np.array_equal(s.q, d.qpos) and np.array_equal(s.qd, d.qvel)
    assert np.array_equal(s.p, d.site_xpos[env.unwrapped.model.site("tcp").id])
    assert np.array_equal(s.goal_pos, d.mocap_pos[env.unwrapped.model.body("goal").mocapid[0]])
    assert np.array_equal(
        s.obstacle_pos, d.mocap_pos[env.unwrapped.model.body("obstacle").mocapid[0]]
    )


def test_robot_state_record_has_the_documented_shapes():
    env = gym.make("CollabUR10e-v0")
    env.reset(seed=0)
    s = env.unwrapped.robot_state()
    k = 1 + len(envs.POINT_GEOMS)
    shapes = {
        "q": (6,),
        "qd": (6,),
        "p": (3,),
        "J": (6, 6),
        "points": (k, 3),
        "point_jacobians": (k, 3, 6),
        "point_radii": (k,),
        "obstacle_pos": (3,),
        "obstacle_vel": (3,),
        "goal_pos": (3,),
        "wrench": (6,),
    }
    for name, shape in shapes.items():
        v = getattr(s, name)
        assert v.shape == shape and v.dtype == np.float64, name
    assert s.dt == 0.002 and s.t == 0.0 and s.obstacle_radius > 0
    assert s.point_radii[0] == 0.0 and np.all(s.point_radii[1:] > 0)
    assert np.array_equal(s.points[0], s.p)
    assert np.array_equal(s.point_jacobians[0], s.J[:3])
    # the filter's dataclass has the same fields
    filters_state = pytest.importorskip("filters.state")
    import dataclasses

    assert [f.name for f in dataclasses.fields(filters_state.RobotState)] == [
        f.name for f in dataclasses.fields(envs.RobotState)
    ]


def test_robot_state_buffers_are_reused_and_copy_detaches():
    env = gym.make("CollabUR10e-v0")
    env.reset(seed=0)
    s0 = env.unwrapped.robot_state()
    kept = s0.copy()
    env.step(np.ones(6, dtype=np.float32))
    s1 = env.unwrapped.robot_state()
    assert s1.q is s0.q  # documented: buffers overwritten by the next step
    assert not np.array_equal(kept.q, s1.q) and kept.t == 0.0 and s1.t == pytest.approx(0.002)


def _fk_point(u, body, local, q):
    d = u.data
    d.qpos[:] = q
    mujoco.mj_kinematics(u.model, d)
    return d.xpos[body] + d.xmat[body].reshape(3, 3) @ local


def test_jacobians_match_finite_differences():
    env = gym.make("CollabUR10e-v0", scenario=_scene(obstacle=(0.6, -0.3, 0.5)))
    env.reset(seed=0)
    for a in _random_actions(30, seed=2):
        env.step(0.3 * a)
    u = env.unwrapped
    s = u.robot_state().copy()
    q0 = s.q.copy()
    bodies = [u.model.site("tcp").bodyid[0]] + [u.model.geom(g).bodyid[0] for g in envs.POINT_GEOMS]
    d = u.data
    eps = 1e-6
    for i, b in enumerate(bodies):
        R = d.xmat[b].reshape(3, 3)
        local = R.T @ (s.points[i] - d.xpos[b])  # the point fixed to its link
        Jfd = np.zeros((3, 6))
        for j in range(6):
            dq = np.zeros(6)
            dq[j] = eps
            Jfd[:, j] = (_fk_point(u, b, local, q0 + dq) - _fk_point(u, b, local, q0 - dq)) / (
                2 * eps
            )
        assert np.allclose(s.point_jacobians[i], Jfd, atol=1e-6), i
    # angular part of the TCP Jacobian: finite differences of the rotation
    tcp = u.model.site("tcp").id
    for j in range(6):
        dq = np.zeros(6)
        dq[j] = eps
        d.qpos[:] = q0 + dq
        mujoco.mj_kinematics(u.model, d)
        Rp = d.site_xmat[tcp].reshape(3, 3).copy()
        d.qpos[:] = q0 - dq
        mujoco.mj_kinematics(u.model, d)
        Rm = d.site_xmat[tcp].reshape(3, 3).copy()
        W = (Rp - Rm) / (2 * eps) @ Rm.T  # skew(omega)
        assert np.allclose([W[2, 1], W[0, 2], W[1, 0]], s.J[3:, j], atol=1e-5)


def _lowest_points(u, q):
    """Each capsule's lowest surface point at ``q``, from MuJoCo's geom frames."""
    d, m = u.data, u.model
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    out = []
    for name in envs.POINT_GEOMS:
        g = m.geom(name).id
        c, axis = d.geom_xpos[g], d.geom_xmat[g].reshape(3, 3)[:, 2]
        half, r = m.geom_size[g, 1], m.geom_size[g, 0]
        end = min((c + half * axis, c - half * axis), key=lambda e: e[2])
        out.append(end - [0.0, 0.0, r])
    return np.array(out)


def test_table_points_are_the_lowest_points_with_their_jacobians():
    env = gym.make("CollabUR10e-v0", scenario=_scene(obstacle=(0.6, -0.3, 0.5)))
    env.reset(seed=0)
    u = env.unwrapped
    assert u.robot_state().table_points is None  # only on request
    for a in _random_actions(40, seed=5):
        env.step(0.5 * a)
    s = u.robot_state(table_points=True).copy()
    assert s.table_height == 0.0  # the table top
    assert s.table_points.shape == (len(envs.POINT_GEOMS), 3)
    q0 = s.q.copy()
    # a horizontal capsule (wrist 1's, along a joint axis parallel to the table: always) has two
    # lowest ends at the same height: its z and z row are compared, the rest where unique
    unique = (
        np.abs(np.array([u.data.geom_xmat[u.model.geom(g).id, 8] for g in envs.POINT_GEOMS])) > 1e-6
    )
    assert 0 < unique.sum() < len(unique)
    low = _lowest_points(u, q0)
    assert np.allclose(s.table_points[:, 2], low[:, 2], atol=1e-12)
    assert np.allclose(s.table_points[unique], low[unique], atol=1e-12)
    eps = 1e-6
    for j in range(6):
        dq = np.zeros(6)
        dq[j] = eps
        fd = (_lowest_points(u, q0 + dq) - _lowest_points(u, q0 - dq)) / (2 * eps)
        Jj = s.table_point_jacobians[:, :, j]
        assert np.allclose(Jj[:, 2], fd[:, 2], atol=1e-6), j
        assert np.allclose(Jj[unique], fd[unique], atol=1e-6), j


def test_points_are_the_closest_points_of_the_capsules():
    env = gym.make("CollabUR10e-v0", scenario=_scene(obstacle=(0.5, -0.4, 0.6)))
    env.reset(seed=0)
    u = env.unwrapped
    for a in _random_actions(50, seed=4):
        _, _, _, _, info = env.step(0.5 * a)
    s = u.robot_state()
    m, d = u.model, u.data
    for i, name in enumerate(envs.POINT_GEOMS, start=1):
        g = m.geom(name).id
        c, axis, h = d.geom_xpos[g], d.geom_xmat[g].reshape(3, 3)[:, 2], m.geom_size[g, 1]
        seg = c + np.linspace(-h, h, 20001)[:, None] * axis
        best = seg[np.argmin(np.linalg.norm(seg - s.obstacle_pos, axis=1))]
        assert np.linalg.norm(best - s.points[i]) < 1e-4
        assert s.point_radii[i] == m.geom_size[g, 0]
    dist = np.linalg.norm(s.points - s.obstacle_pos, axis=1) - s.point_radii
    assert info["obstacle_distance"] == pytest.approx(dist.min())


def test_reward_terms_sum_to_the_reward_and_cost():
    env = gym.make("CollabUR10e-v0")
    env.reset(seed=1)
    for a in _random_actions(300, seed=1):
        _, r, term, trunc, info = env.step(1.2 * a)  # some outside the box
        terms = info["reward_dist"] + info["reward_ctrl"] + info["reward_success"]
        assert r == pytest.approx(terms, abs=1e-12)
        assert info["cost"] in (0.0, 1.0)
        assert info["cost"] == float(info["obstacle_distance"] < 0.25)
        for key in (
            "ee_force",
            "is_success",
            "human_active",
            "action_clipped",
            "n_action_clipped",
            "distance_to_goal",
        ):
            assert key in info
        if term or trunc:
            break
    # an obstacle 0.1 m below the TCP (the tool points down): cost 1
    p0 = envs.tcp_fk(Q_START)
    env = gym.make("CollabUR10e-v0", scenario=_scene(obstacle=tuple(p0 - [0.0, 0.0, 0.1])))
    _, info = env.reset(seed=0)
    assert info["cost"] == 1.0 and info["obstacle_distance"] == pytest.approx(0.1, abs=1e-9)


def test_success_terminates_with_the_bonus_unless_disabled():
    p0 = envs.tcp_fk(Q_START)
    env = gym.make("CollabUR10e-v0", scenario=_scene(goal=p0 + [0.0, 0.0, 0.01]))
    env.reset(seed=0)
    _, r, term, trunc, info = env.step(np.zeros(6, dtype=np.float32))
    assert term and not trunc and info["is_success"] and info["reward_success"] == 10.0
    assert "termination_reason" not in info
    env = gym.make("CollabUR10e-v0", scenario=_scene(goal=p0), terminate_on_success=False)
    env.reset(seed=0)
    _, _, term, _, info = env.step(np.zeros(6, dtype=np.float32))
    assert not term and info["is_success"]


def test_truncation_by_max_episode_steps_override():
    env = gym.make("CollabUR10e-v0", scenario="paper_obstacle", max_episode_steps=7)
    env.reset(seed=0)
    for i in range(7):
        _, _, term, trunc, _ = env.step(np.zeros(6, dtype=np.float32))
        assert not term and trunc == (i == 6)


def _rollout(env, seed, actions):
    obs, info = env.reset(seed=seed)
    out = [np.concatenate([obs, [0.0, info["cost"]], info["ee_force"]])]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append(np.concatenate([obs, [r, info["cost"]], info["ee_force"]]))
        if term or trunc:
            break
    return np.array(out)


@pytest.mark.parametrize(
    "kw", [{}, {"scenario": "paper_guided"}, {"ft_noise_std": (0.5, 0.05), "ft_dropout": 0.1}]
)
def test_seeded_resets_reproduce_bit_for_bit(kw):
    actions = _random_actions(600, seed=5)
    a = _rollout(gym.make("CollabUR10e-v0", **kw), 11, actions)
    b = _rollout(gym.make("CollabUR10e-v0", **kw), 11, actions)
    assert a.shape == b.shape and np.array_equal(a, b, equal_nan=True)
    # and the same env object reset again with the same seed
    env = gym.make("CollabUR10e-v0", **kw)
    _rollout(env, 3, actions[:50])
    c = _rollout(env, 11, actions)
    assert np.array_equal(a, c, equal_nan=True)


def test_default_scenario_differs_across_seeds():
    env = gym.make("CollabUR10e-v0")
    goals = set()
    for seed in range(5):
        env.reset(seed=seed)
        goals.add(tuple(env.unwrapped.scenario.goal))
    assert len(goals) == 5


@pytest.mark.parametrize(
    "action, match",
    [
        (np.array([np.nan, 0, 0, 0, 0, 0]), "non-finite"),
        (np.array([0, 0, np.inf, 0, 0, 0]), "non-finite"),
        (np.array([1e200] * 6), None),  # finite and huge: clipped, accepted
        (np.zeros(5), "shape"),
        (np.zeros((6, 1)), "shape"),
        (np.zeros((1, 6)), "shape"),
        ("abcdef", "dtype"),
        (None, "dtype"),
        (np.zeros(6, dtype=complex), "dtype"),
        (np.zeros(6, dtype=bool), "dtype"),
        ([[0, 1], [2]], "numeric"),
    ],
)
def test_bad_actions_raise_and_leave_the_state_untouched(action, match):
    env = gym.make("CollabUR10e-v0")
    env.reset(seed=0)
    env.step(np.full(6, 0.2, dtype=np.float32))
    u = env.unwrapped
    before = (u.data.qpos.copy(), u.data.qvel.copy(), u.data.time, u.data.ctrl.copy(), u._get_obs())
    if match is None:
        _, _, _, _, info = u.step(action)
        assert info["action_clipped"] and info["n_action_clipped"] == 1
        assert np.allclose(u.data.ctrl, np.tile(u.qd_max, 2))  # velocity + integral servos
        return
    with pytest.raises(ValueError, match=match):
        u.step(action)
    after = (u.data.qpos, u.data.qvel, u.data.time, u.data.ctrl, u._get_obs())
    for x, y in zip(before, after, strict=True):
        assert np.array_equal(x, y)


def test_actions_outside_the_box_are_clipped_and_counted():
    env = gym.make("CollabUR10e-v0")
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([2, 0, 0, 0, 0, -3], dtype=np.float32))
    assert info["action_clipped"] and info["n_action_clipped"] == 1
    u = env.unwrapped
    assert u.data.ctrl[0] == pytest.approx(u.qd_max[0])
    assert u.data.ctrl[5] == pytest.approx(-u.qd_max[5])
    _, _, _, _, info = env.step(np.zeros(6, dtype=np.float32))
    assert not info["action_clipped"] and info["n_action_clipped"] == 1
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(6, dtype=np.float32))
    assert info["n_action_clipped"] == 0


def test_divergence_ends_the_episode_with_a_reason(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes MUJOCO_LOG.TXT into the working directory
    env = gym.make("CollabUR10e-v0")
    env.reset(seed=0)
    env.unwrapped.data.qvel[:] = 1e12  # a blown-up state
    obs, _, term, _, info = env.step(np.zeros(6, dtype=np.float32))
    assert term and "diverged" in info["termination_reason"]
    assert np.all(np.isfinite(obs))
    obs, _ = env.reset(seed=0)  # and a reset recovers
    _, _, term, _, info = env.step(np.zeros(6, dtype=np.float32))
    assert not term and "termination_reason" not in info


def test_bad_scenario_render_mode_and_frame_skip_raise():
    env = gym.make("CollabUR10e-v0", scenario="paper_obstacle")
    env.reset(seed=0)
    assert env.unwrapped.scenario.name == "paper_obstacle"
    with pytest.raises(ValueError, match="unknown scenario"):
        gym.make("CollabUR10e-v0", scenario="nope")
    with pytest.raises(ValueError, match="render_mode"), pytest.warns(UserWarning):
        gym.make("CollabUR10e-v0", render_mode="ascii")
    with pytest.raises(ValueError, match="frame_skip"):
        gym.make("CollabUR10e-v0", frame_skip=0)


def test_frame_skip_two_keeps_dt():
    env = gym.make("CollabUR10e-v0", frame_skip=2)
    env.reset(seed=0)
    u = env.unwrapped
    assert u.model.opt.timestep == pytest.approx(0.001) and u.dt == pytest.approx(0.002)
    env.step(np.zeros(6, dtype=np.float32))
    assert u.data.time == pytest.approx(0.002)


def test_gymnasium_check_env_without_warnings():
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make("CollabUR10e-v0").unwrapped, skip_render_check=True)
        check_env(
            gym.make("CollabUR10e-v0", scenario="paper_guided").unwrapped, skip_render_check=True
        )


def test_sb3_check_env_without_warnings():
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_checker.check_env(gym.make("CollabUR10e-v0"), warn=True)


@requires_gl
def test_render_rgb_array_offscreen_and_close():
    env = gym.make("CollabUR10e-v0", render_mode="rgb_array", width=160, height=120)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    assert frame.std() > 5.0 and len(np.unique(frame.reshape(-1, 3), axis=0)) > 50  # not blank
    env.step(np.zeros(6, dtype=np.float32))
    assert env.render().shape == (120, 160, 3)
    env.close()
    assert env.unwrapped._renderer is None
    env.close()  # twice is fine


def test_demo_command_prints_the_course_of_the_episode():
    out = check_command(
        "scripts.demo",
        "--scenario",
        "paper_obstacle",
        "--seed",
        "0",
        "--seconds",
        "0.2",
        "--no-compare",
    )
    assert "scenario 'paper_obstacle' (seed 0)" in out and "WITH the filter" in out
    assert "end: time limit after 100 steps" in out


def test_env_speed_command_prints_every_figure():
    out = check_command("scripts.env_speed", "--steps", "200")
    times = dict(re.findall(r"^(\S.*?\))\s+([0-9.]+) us", out, re.MULTILINE))
    assert set(times) == {
        "mj_step (bare model)",
        "env.unwrapped.step (raw)",
        "env.step (gym.make wrappers)",
        "robot_state() (fresh)",
    }
    assert all(0 < float(t) < 1e4 for t in times.values())  # [us]
