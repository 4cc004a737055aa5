"""The filter on the real environment: its Jacobians and barrier gradients against finite
differences of its own geometry, and the Gymnasium wrapper."""

from __future__ import annotations

import pickle

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

envs = pytest.importorskip("envs")

from filters import FilterConfig, ObstacleBarrier, TankCBFSafetyFilter  # noqa: E402

H = 1e-6
INFO_KEYS = {
    "tank_energy",
    "cbf",
    "slack",
    "cost",
    "violation",
    "qp_status",
    "q_dot_ref",
    "q_dot_safe",
    "ee_force",
    "obstacle_distance",
    "correction_norm",
    "intervened",
    "qp_failures",
    "qp_fallback",
    "q_dot_nominal",
    "passivity_active",
    "wrench_dropout",
    "action_clipped",
    "n_action_clipped",
}


def make(scenario="default", **kwargs):
    return TankCBFSafetyFilter(gym.make("CollabUR10e-v0", scenario=scenario), **kwargs)


# ---------------------------------------------------------------- the environment's geometry
def _geoms(model):
    return [model.geom("tcp_point").id] + [model.geom(n).id for n in envs.POINT_GEOMS]


def _points_at(model, q, obstacle):
    """Closest points of the env's capsules to ``obstacle`` at joint positions ``q``, computed
    here from the geometry (segment = centre +- half-length along the local z axis)."""
    d = mujoco.MjData(model)
    d.qpos[:6] = q
    mujoco.mj_kinematics(model, d)
    out = []
    for g in _geoms(model):
        c = d.geom_xpos[g]
        z = d.geom_xmat[g].reshape(3, 3)[:, 2]
        half = model.geom_size[g, 1] if g != _geoms(model)[0] else 0.0
        s = np.clip((obstacle - c) @ z, -half, half)
        out.append(c + s * z)
    return np.array(out), d


@pytest.fixture(scope="module")
def env_state():
    env = gym.make("CollabUR10e-v0", scenario="paper_passivity")
    env.reset(seed=3)
    base = env.unwrapped
    s = base.robot_state().copy()
    return base.model, s


def test_record_points_are_the_capsules_closest_points(env_state):
    model, s = env_state
    pts, _ = _points_at(model, s.q, s.obstacle_pos)
    np.testing.assert_allclose(s.points, pts, atol=1e-9)


def test_env_point_jacobians_match_finite_differences(env_state):
    model, s = env_state
    _, d0 = _points_at(model, s.q, s.obstacle_pos)
    for i, g in enumerate(_geoms(model)):
        b = model.geom_bodyid[g]
        local = d0.xmat[b].reshape(3, 3).T @ (s.points[i] - d0.xpos[b])  # fixed to its link
        num = np.zeros((3, 6))
        for j in range(6):
            dq = np.zeros(6)
            dq[j] = H
            pos = []
            for sign in (1, -1):
                _, d = _points_at(model, s.q + sign * dq, s.obstacle_pos)
                pos.append(d.xpos[b] + d.xmat[b].reshape(3, 3) @ local)
            num[:, j] = (pos[0] - pos[1]) / (2 * H)
        np.testing.assert_allclose(s.point_jacobians[i], num, atol=1e-6)


def test_env_tcp_jacobian_matches_finite_differences(env_state):
    model, s = env_state
    site = model.site("tcp").id
    num = np.zeros((6, 6))
    for j in range(6):
        dq = np.zeros(6)
        dq[j] = H
        poses = []
        for sign in (1, -1):
            _, d = _points_at(model, s.q + sign * dq, s.obstacle_pos)
            poses.append((d.site_xpos[site].copy(), d.site_xmat[site].reshape(3, 3).copy()))
        num[:3, j] = (poses[0][0] - poses[1][0]) / (2 * H)
        R = poses[0][1] @ poses[1][1].T
        num[3:, j] = (
            0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / (2 * H)
        )
    np.testing.assert_allclose(s.J, num, atol=1e-6)
    np.testing.assert_allclose(s.p, _points_at(model, s.q, s.obstacle_pos)[1].site_xpos[site])


def test_obstacle_barrier_gradient_on_the_env_record(env_state):
    """dh/dq from the record (fixed-point Jacobians) = finite differences of h with the closest
    points recomputed at each q (envelope theorem)."""
    model, s = env_state
    b = ObstacleBarrier()
    r = s.point_radii

    def h(q):
        pts, _ = _points_at(model, q, s.obstacle_pos)
        return 10.0 * (np.sum((pts - s.obstacle_pos) ** 2, axis=1) - (0.25 + r) ** 2)

    num = np.stack([(h(s.q + H * e) - h(s.q - H * e)) / (2 * H) for e in np.eye(6)], axis=1)
    np.testing.assert_allclose(b.compute_jacobian(s), num, atol=1e-5)
    np.testing.assert_allclose(b.compute_barrier(s), h(s.q), atol=1e-9)


# ---------------------------------------------------------------- the wrapper
def test_info_keys_and_the_command_that_reaches_the_robot():
    env = make()
    obs, info = env.reset(seed=0)
    assert {"tank_energy", "cbf", "violation", "cost"} <= set(info)
    for _ in range(20):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert INFO_KEYS <= set(info)
    assert "solve_time_s" not in info
    assert info["qp_status"] == "solved"
    assert set(info["cbf"]) >= {"obstacle", "joint_limits", "goal", "tank"}
    # what the robot's velocity servos got is the filter's output
    np.testing.assert_allclose(env.unwrapped.data.ctrl[:6], info["q_dot_safe"], rtol=1e-12)
    assert info["tank_energy"] == env.filter.tank_energy
    np.testing.assert_allclose(
        info["q_dot_nominal"] / env.unwrapped.qd_max,
        np.clip(info["q_dot_nominal"] / env.unwrapped.qd_max, -1, 1),
    )
    env_t = make(timing=True)
    env_t.reset(seed=0)
    info = env_t.step(env_t.action_space.sample())[4]
    assert info["solve_time_s"] > 0 and info["step_time_s"] >= info["solve_time_s"]


@pytest.mark.parametrize(
    "bad",
    [
        np.full(6, np.nan),
        np.array([0, 0, np.inf, 0, 0, 0.0]),
        np.zeros(5),
        np.zeros((6, 1)),
        np.array(["a"] * 6),
        np.zeros(6, dtype=complex),
        [[1, 2], [3]],
    ],
    ids=["nan", "inf", "short", "2d", "str", "complex", "ragged"],
)
def test_bad_actions_raise_and_change_nothing(bad):
    env = make()
    env.reset(seed=0)
    env.step(env.action_space.sample())
    qpos = env.unwrapped.data.qpos.copy()
    t = env.unwrapped.data.time
    T = env.filter.tank_energy
    report = env.filter.last_report
    with pytest.raises(ValueError):
        env.step(bad)
    np.testing.assert_array_equal(env.unwrapped.data.qpos, qpos)
    assert env.unwrapped.data.time == t and env.filter.tank_energy == T
    assert env.filter.last_report is report


def test_out_of_box_actions_are_clipped_and_counted():
    env = make()
    env.reset(seed=0)
    info = env.step(np.full(6, 3.0))[4]
    assert info["action_clipped"] and info["n_action_clipped"] == 1
    np.testing.assert_allclose(info["q_dot_nominal"], env.unwrapped.qd_max)
    info = env.step(np.zeros(6))[4]
    assert not info["action_clipped"] and info["n_action_clipped"] == 1


def test_reset_clears_the_filter():
    env = make("paper_passivity")
    env.reset(seed=0)
    for _ in range(3000):  # until the operator's pull has moved energy through the tank
        env.step(env.action_space.sample())
        if env.filter.tank_energy != env.filter.config.T0:
            break
    assert env.filter.tank_energy != env.filter.config.T0 and env.filter.admittance.v_a.any()
    env.reset(seed=1)
    f = env.filter
    assert f.tank_energy == f.config.T0 and not f.admittance.v_a.any() and f.n_qp_failures == 0


def test_tank_in_observation():
    env = make(include_tank_in_obs=True)
    assert env.observation_space.shape == (31,)
    obs, _ = env.reset(seed=0)
    assert obs[-1] == env.filter.config.T0 and env.observation_space.contains(obs)
    obs, *_, info = env.step(env.action_space.sample())
    assert obs[-1] == info["tank_energy"] and env.observation_space.contains(obs)


@pytest.mark.filterwarnings("ignore")
@pytest.mark.parametrize("kwargs", [{}, {"include_tank_in_obs": True}])
def test_check_env_passes(kwargs):
    check_env(make(**kwargs), skip_render_check=True)


def test_seeded_runs_are_identical():
    infos = []
    for _ in range(2):
        env = make("default")
        env.reset(seed=7)
        env.action_space.seed(7)
        infos.append([env.step(env.action_space.sample())[4]["q_dot_safe"] for _ in range(50)])
    np.testing.assert_array_equal(infos[0], infos[1])


def test_pickle_and_spec():
    env = make(config=FilterConfig(goal_task=True), include_tank_in_obs=True)
    env.reset(seed=0)
    env2 = pickle.loads(pickle.dumps(env))  # continues where env is: no reset needed
    a = np.full(6, 0.3)
    obs2, r2, *_ = env2.step(a)
    obs, r, *_ = env.step(a)
    np.testing.assert_array_equal(obs2, obs)  # the tank's energy (last entry) included
    assert r2 == r
    env2.reset(seed=0)
    env2.step(np.zeros(6))
    assert env2.filter.config.goal_task
    fresh = pickle.loads(pickle.dumps(make()))  # never reset: a usable env that needs reset()
    with pytest.raises(gym.error.ResetNeeded):
        fresh.step(np.zeros(6))
    fresh.reset(seed=0)
    fresh.step(np.zeros(6))
    rebuilt = gym.make(env.spec)
    assert isinstance(rebuilt, TankCBFSafetyFilter) and rebuilt.filter.config.goal_task
    assert rebuilt.include_tank_in_obs


def _factory():
    return make("default")


@pytest.mark.filterwarnings("ignore")
@pytest.mark.parametrize("vector_cls", [gym.vector.SyncVectorEnv, gym.vector.AsyncVectorEnv])
def test_vector_envs(vector_cls):
    venv = vector_cls([_factory, _factory])
    try:
        venv.reset(seed=0)
        for _ in range(5):
            _, _, _, _, info = venv.step(venv.action_space.sample())
        assert info["tank_energy"].shape == (2,)
        assert info["cbf"]["obstacle"].shape == (2,)
    finally:
        venv.close()


def test_config_must_match_the_environment():
    from filters import FilterConfigError

    with pytest.raises(FilterConfigError, match="dt"):
        make(config=FilterConfig(dt=0.001))
    with pytest.raises(FilterConfigError, match="qd_max"):
        make(config=FilterConfig(qd_max=(10.0,) * 6))
