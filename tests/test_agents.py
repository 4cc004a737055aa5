"""Tests of agents/: kinematics, scripted policies, the action-repeat aggregation."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from agents import (
    RL_FILTER_CONFIG,
    ActionRepeat,
    EnvConfig,
    UR10eKinematics,
    list_policies,
    make_env,
    make_policy,
)
from agents.policies import OBS_SLICES, QD_MAX
from agents.wrappers import qp_failed
from envs.kinematics import DH_A, DH_D
from filters import FilterConfigError, TankCBFSafetyFilter

RNG = np.random.default_rng(0)


# ----------------------------------------------------------------------------- kinematics
def _random_kinematics() -> UR10eKinematics:
    a = RNG.normal(size=3)
    angle = np.linalg.norm(a)
    k = a / angle
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    R = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
    return UR10eKinematics(RNG.normal(size=3), R, np.array([0.01, -0.02, 0.15]))


def test_zero_pose_is_stretched_horizontally():
    kin = UR10eKinematics()
    T6 = kin.frames(np.zeros(6))[-1]
    # q = 0: the arm lies along -x of the base at the height d1 - d5 ... (UR's published FK)
    a2, a3 = DH_A[1], DH_A[2]
    d1, d4, d5, d6 = DH_D[0], DH_D[3], DH_D[4], DH_D[5]
    np.testing.assert_allclose(T6[:3, 3], [a2 + a3, -(d4 + d6), d1 - d5], atol=1e-12)


@pytest.mark.parametrize("trial", range(5))
def test_jacobian_matches_finite_differences(trial):
    kin = _random_kinematics()
    q = RNG.uniform(-np.pi, np.pi, 6)
    J = kin.jacobian(q)
    h = 1e-6
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = h
        fd = (kin.tcp_position(q + dq) - kin.tcp_position(q - dq)) / (2 * h)
        np.testing.assert_allclose(J[:3, i], fd, atol=1e-8)
        # angular column: the rotation of the flange frame, from the finite-difference of R
        R_p, R_m = kin.frames(q + dq)[-1][:3, :3], kin.frames(q - dq)[-1][:3, :3]
        W = (R_p - R_m) / (2 * h) @ kin.frames(q)[-1][:3, :3].T
        np.testing.assert_allclose(J[3:, i], [W[2, 1], W[0, 2], W[1, 0]], atol=1e-7)


def test_kinematics_rejects_bad_input():
    with pytest.raises(ValueError, match="base_rot"):
        UR10eKinematics(base_rot=np.eye(2))
    with pytest.raises(ValueError, match="q must have shape"):
        UR10eKinematics().jacobian(np.zeros(5))


# ----------------------------------------------------------------------------- policies
def _obs(goal_rel=(0.0, 0.0, 0.0), obstacle_rel=(1.0, 0.0, 0.0), q=None) -> np.ndarray:
    obs = np.zeros(30)
    obs[OBS_SLICES["q"]] = [0.3, -1.2, 1.5, -1.9, -1.57, 0.2] if q is None else q
    obs[OBS_SLICES["goal_rel"]] = goal_rel
    obs[OBS_SLICES["obstacle_rel"]] = obstacle_rel
    return obs


def test_every_listed_policy_is_built_by_name_and_others_raise():
    assert list_policies() == ["chase_obstacle", "goal_p", "random", "zero"]
    for name in list_policies():
        assert make_policy(name).name == name
    with pytest.raises(ValueError, match="unknown policy 'nope'"):
        make_policy("nope")


@pytest.mark.parametrize("name", ["zero", "random", "goal_p", "chase_obstacle"])
def test_predict_is_sb3_compatible(name):
    policy = make_policy(name, seed=0)
    action, state = policy.predict(_obs((0.3, -0.2, 0.1)), deterministic=True)
    assert state is None
    assert action.shape == (6,) and action.dtype == np.float32
    assert np.all(np.abs(action) <= 1.0)
    batch, _ = policy.predict(np.stack([_obs((0.3, 0, 0)), _obs((0, 0.3, 0))]))
    assert batch.shape == (2, 6) and np.all(np.abs(batch) <= 1.0)
    with pytest.raises(ValueError, match="observation must have shape"):
        policy.predict(np.zeros(29))


def test_random_policy_is_seeded():
    a = [make_policy("random", seed=3).predict(_obs())[0] for _ in range(2)]
    np.testing.assert_array_equal(a[0], a[1])
    p = make_policy("random", seed=3)
    first = p.predict(_obs())[0]
    p.reset(seed=3)
    np.testing.assert_array_equal(p.predict(_obs())[0], first)


def test_goal_p_moves_the_tcp_towards_the_goal():
    kin = UR10eKinematics()
    policy = make_policy("goal_p", kinematics=kin)
    e = np.array([0.05, -0.03, 0.02])
    obs = _obs(goal_rel=e)
    a, _ = policy.predict(obs)
    v = kin.jacobian(obs[OBS_SLICES["q"]])[:3] @ (a * QD_MAX)
    # small error: no saturation; the damped pseudo-inverse gives v ~ K_p e
    np.testing.assert_allclose(v, policy.gain * e, rtol=0.05, atol=1e-3)
    assert np.allclose(policy.predict(_obs(goal_rel=(0, 0, 0)))[0], 0.0)


def test_goal_p_saturates_in_task_space_and_keeps_direction():
    kin = UR10eKinematics()
    policy = make_policy("goal_p", kinematics=kin, gain=50.0, max_speed=100.0)
    obs = _obs(goal_rel=(2.0, 0.0, 0.0))
    a, _ = policy.predict(obs)
    assert np.isclose(np.max(np.abs(a)), 1.0)
    v = kin.jacobian(obs[OBS_SLICES["q"]])[:3] @ (a * QD_MAX)
    assert v[0] > 0 and abs(v[1]) < 0.05 * v[0] and abs(v[2]) < 0.05 * v[0]


def test_chase_obstacle_drives_at_the_obstacle():
    kin = UR10eKinematics()
    policy = make_policy("chase_obstacle", kinematics=kin)
    rel = np.array([0.0, 0.4, -0.2])
    obs = _obs(obstacle_rel=rel)
    a, _ = policy.predict(obs)
    v = kin.jacobian(obs[OBS_SLICES["q"]])[:3] @ (a * QD_MAX)
    assert v @ rel / (np.linalg.norm(v) * np.linalg.norm(rel)) > 0.95


def test_policy_arguments_are_validated():
    with pytest.raises(ValueError, match="gain must be > 0"):
        make_policy("goal_p", gain=0.0)
    with pytest.raises(ValueError, match="max_speed"):
        make_policy("goal_p", max_speed=-1.0)


# ----------------------------------------------------------------------------- action repeat
class _StandIn(gym.Env):
    """Scripted infos: step k reports cost, distance, tank energy etc. chosen by the test."""

    def __init__(self, infos, filtered=True):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (30,), np.float64)
        self.action_space = gym.spaces.Box(-1, 1, (6,), np.float32)
        self.infos = infos
        self.actions = []

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.k = 0
        return np.zeros(30), {}

    def step(self, action):
        self.actions.append(np.array(action))
        info = dict(self.infos[self.k])
        self.k += 1
        return (
            np.full(30, self.k, float),
            info.pop("_r", 1.0),
            False,
            self.k >= len(self.infos),
            info,
        )


def _inner(cost, d, T, corr, status="solved", r=1.0):
    q_ref = np.zeros(6)
    return {
        "_r": r,
        "cost": cost,
        "obstacle_distance": d,
        "tank_energy": T,
        "q_dot_ref": q_ref,
        "q_dot_safe": q_ref + np.array([corr, 0, 0, 0, 0, 0]),
        "qp_status": status,
        "cbf": {"obstacle": d - 0.25},
        "slack": {"obstacle": 10 * cost},
        "violation": {"obstacle": cost > 0},
        "reward_dist": r,
        "is_success": d > 0.5,
    }


def test_action_repeat_aggregates_the_worst_value():
    infos = [
        _inner(0.0, 0.6, 1.0, 0.0),
        _inner(1.0, 0.2, 0.4, 0.3, r=2.0),
        _inner(0.0, 0.3, 0.7, 0.0, status="fallback"),
        _inner(0.0, 0.8, 0.9, 1e-5, r=0.5),
        _inner(0.0, 0.9, 1.0, 0.0),
    ]
    inner = _StandIn(infos)
    env = ActionRepeat(inner, repeat=4)
    env.reset(seed=0)
    a = np.full(6, 0.5, np.float32)
    obs, r, term, trunc, info = env.step(a)
    assert len(inner.actions) == 4 and all(np.array_equal(x, a) for x in inner.actions)
    assert r == pytest.approx(4.5) and info["reward_dist"] == pytest.approx(4.5)
    assert obs[0] == 4
    assert info["cost"] == 1.0 and info["n_cost_steps"] == 1
    assert info["obstacle_distance"] == 0.2 and info["obstacle_distance_last"] == 0.8
    assert info["tank_energy"] == 0.4 and info["tank_energy_last"] == 0.9
    assert info["tank_energy_mean"] == pytest.approx(np.mean([1.0, 0.4, 0.7, 0.9]))
    assert info["cbf"]["obstacle"] == pytest.approx(0.2 - 0.25)
    assert info["slack"]["obstacle"] == 10.0 and info["violation"]["obstacle"] is True
    assert info["n_interventions"] == 1  # 1e-5 rad/s is below intervention_tol
    assert info["correction_norm_sum"] == pytest.approx(0.3 + 1e-5)
    assert info["correction_norm_max"] == pytest.approx(0.3)
    assert info["n_qp_failures"] == 1 and info["qp_status"] == "solved"
    assert info["is_success"] is True and info["n_inner_steps"] == 4
    # the episode ends inside the next outer step: the loop stops there
    _, r, term, trunc, info = env.step(a)
    assert trunc and info["n_inner_steps"] == 1 and r == 1.0


def test_action_repeat_aggregates_an_env_without_the_filter():
    infos = [{"cost": 0.0, "obstacle_distance": 0.5}, {"cost": 1.0, "obstacle_distance": 0.1}]
    env = ActionRepeat(_StandIn(infos), repeat=2)
    env.reset()
    info = env.step(np.zeros(6, np.float32))[-1]
    assert "tank_energy" not in info and info["n_interventions"] == 0
    assert info["n_qp_failures"] == 0 and info["obstacle_distance"] == 0.1


def test_action_repeat_keeps_the_persons_closest_approach():
    def person(d, region, v, top, head):
        return {
            "cost": 0.0,
            "human_distance": d,
            "human_closest_region": region,
            "human_closing_speed": v,
            "human_max_relative_speed": top,
            "human_region_distance": {"head": head, "hand": d},
        }

    infos = [
        person(0.5, "hand", 0.1, 0.3, 0.9),
        person(0.2, "torso", 0.4, 0.5, 0.7),
        person(0.3, "hand", 0.6, 0.8, 0.8),
    ]
    env = ActionRepeat(_StandIn(infos), repeat=3)
    env.reset()
    info = env.step(np.zeros(6, np.float32))[-1]
    assert info["human_distance"] == 0.2 and info["human_distance_last"] == 0.3
    assert info["human_closest_region"] == "torso" and info["human_closing_speed"] == 0.4
    assert info["human_max_relative_speed"] == 0.8
    assert info["human_region_distance"] == {"head": 0.7, "hand": 0.2}


def test_action_repeat_rejects_a_repeat_below_one():
    with pytest.raises(ValueError, match="repeat must be an integer >= 1"):
        ActionRepeat(_StandIn([{}]), repeat=0)
    env = ActionRepeat(_StandIn([{}]), repeat=3)
    assert env._saved_kwargs["repeat"] == 3


def test_qp_failed_is_true_only_for_a_failed_status():
    assert not qp_failed("solved") and not qp_failed(None) and not qp_failed(True)
    assert qp_failed("fallback") and qp_failed("failed") and qp_failed(False)


# ----------------------------------------------------------------------------- against envs
def test_kinematics_and_layout_match_the_environment():
    import envs

    assert envs.OBS_SLICES == OBS_SLICES
    env = gym.make("CollabUR10e-v0")
    np.testing.assert_allclose(env.unwrapped.qd_max, QD_MAX)
    kin = UR10eKinematics.from_model(env.unwrapped.model)
    default = UR10eKinematics()
    np.testing.assert_allclose(kin.tcp_offset, default.tcp_offset, atol=1e-12)
    np.testing.assert_allclose(kin.base_rot, default.base_rot, atol=1e-12)
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        for _ in range(50):
            obs, *_ = env.step(env.action_space.sample())
        s = env.unwrapped.robot_state()
        np.testing.assert_allclose(default.jacobian(obs[OBS_SLICES["q"]]), s.J, atol=1e-9)
        np.testing.assert_allclose(default.tcp_position(s.q), obs[OBS_SLICES["p"]], atol=1e-9)
    env.close()


def test_goal_p_reaches_the_goal_without_the_filter():
    from agents import EnvConfig, evaluate, make_env, summarize

    env = make_env(EnvConfig(use_filter=False), monitor=False)
    records, _ = evaluate(make_policy("goal_p", env=env), env, 3, seed=100)
    env.close()
    assert summarize(records)["success_rate"] == 1.0


def test_env_config_builds_the_filter_from_its_fields():
    # EnvConfig.filter_config: FilterConfig fields (JSON values) and wrapper keywords together;
    # the default is the RL preset, {} the filter at its own defaults
    env = make_env(EnvConfig(filter_config={"D_min": 0.2, "timing": True}), monitor=False)
    wrapper = env.env.env  # under the ActionRepeat and the ViolationCause
    assert isinstance(wrapper, TankCBFSafetyFilter)
    cfg = wrapper.filter.config
    assert cfg.D_min == 0.2 and wrapper.timing
    assert cfg.dt == env.unwrapped.dt and cfg.qd_max == tuple(env.unwrapped.qd_max)
    preset_filter = make_env(EnvConfig(), monitor=False).get_wrapper_attr("filter")
    preset = preset_filter.config
    assert preset.D_margin == RL_FILTER_CONFIG["D_margin"] and preset.q_margin == 0.05
    assert preset.table_margin == 0.02 and "table" in preset_filter.barriers
    assert preset.q_min[1] == -np.pi and preset.q_max[1] == 0.0  # upper arm above horizontal
    assert preset.K_rep == 0.0 and preset.slack_weight_joint_limits == 1e8
    bare = make_env(EnvConfig(filter_config={}), monitor=False).get_wrapper_attr("filter")
    assert bare.config.D_margin == 0.0
    with pytest.raises(FilterConfigError, match="D_min"):
        make_env(EnvConfig(filter_config={"D_min": -1.0}), monitor=False)


#: a state of the shipped agent's (a scan of stochastic episodes, RESULTS.md "The violations that
#: are left"): the obstacle 0.83 m away and closing fast, the escape the obstacle's rows ask for
#: pointing into a joint limit
_FLIGHT_STATE = {
    "q": [3.2626074042277944, -1.9259849209753277, 2.3956559092634255, -1.971939138369651,
          -1.3750904742327794, 0.003914867391811608],
    "qd": [-0.7198036742230814, -1.4194120310396472, 3.0280485637700183, -1.2750762143462684,
           -0.5546744077530525, 0.0003828556274352483],
    "obs_pos": [-0.1369292719521216, 1.0341400806193404, 0.7264503473315633],
    "obs_vel": [0.819841320287857, -0.4327344425869783, -0.20716220402272378],
    "goal": [0.16642023303368522, 0.5089532506777115, 0.313638561116159],
    "nom": [1.1141911907134545, -0.2172377984688945, 0.2778610631609656, 0.1825067112510937,
            0.4877870403793443, 0.0],
}  # fmt: skip


@pytest.mark.parametrize(("weight", "holds"), [(None, True), (1e6, False)])
def test_the_rl_preset_lets_a_far_obstacle_give_way_before_a_joint_limit(weight, holds):
    # RL_FILTER_CONFIG weighs the joint-limit rows 1e8, above the obstacle's 1e6: in a conflict
    # the far obstacle's row takes the slack (it costs nothing at 0.83 m), not the limit's; at
    # 1e6 both give way and the flight drives the shoulder past its limit
    extra = {} if weight is None else {"slack_weight_joint_limits": weight}
    env = make_env(EnvConfig(filter_config={**RL_FILTER_CONFIG, **extra}), monitor=False)
    env.reset(seed=0)
    base, filt = env.unwrapped, env.get_wrapper_attr("filter")
    s = _FLIGHT_STATE
    base.data.qpos[:6], base.data.qvel[:6] = s["q"], s["qd"]
    base._obs_pos[:], base._obs_vel[:], base._goal[:] = s["obs_pos"], s["obs_vel"], s["goal"]
    mujoco.mj_forward(base.model, base.data)
    base._update_state()
    filt.reset()
    filt.step(base.robot_state(table_points=True), np.asarray(s["nom"]))
    slack = filt.last_report.slack
    assert base._obstacle_distance > 0.8 and slack["obstacle"] > 1.0
    assert (slack["joint_limits"] < 0.05) == holds
    env.close()
