"""PPO-Lagrangian on a toy constrained problem where the constraint binds (issue 16).

The toy problem: one-step episodes (a bandit), action ``a`` in [-5, 5], reward
``2 a - a^2 / 2 + n`` with ``n ~ N(0, 1)``, cost ``max(0, a)^2`` (paid above the threshold 0).
The reward grows with the action up to the unconstrained optimum ``a = 2``, which costs 4 per
episode. With the limit d = 0.25 the constrained optimum of a deterministic policy is
``a = 0.5``, and for a multiplier lambda the policy maximising ``2 a - a^2 / 2 - lambda a^2`` is
``a = 2 / (1 + 2 lambda)``: the constraint binds at lambda* = 1.5 (a little more for PPO's
Gaussian policy, whose spread adds to the expected cost). With the limit 10, above the mean cost
of any policy the training visits, lambda must stay at 0.

Why the reward noise: with ``normalize_advantage`` (the default, OmniSafe's standardised reward
advantage) lambda weighs the reward advantage in units of its standard deviation. Without noise
that deviation is only the policy's own spread, which shrinks as PPO converges, so lambda* would
drift upwards without end (measured without the noise, with 64 envs, 4 epochs and a learning
rate of 1e-2: lambda 10.8 and still rising after 38,400 steps, the cost still at 0.8); the unit
noise keeps that deviation near 1, and so lambda* near its value in the problem's units.

Tolerance of the settled cost: +-20% of the limit, on the mean over the last quarter of the
rollouts. Measured with this test's settings on seeds 0-7 (``make_model(LIMIT, seed)`` below,
learned ``STEPS`` steps with ``EpisodeCosts``; the script was a loop over the seeds printing the
test's own figures): settled cost 0.218, 0.247, 0.262, 0.241, 0.248, 0.250, 0.258, 0.230
(-13% to +5%), lambda over that quarter 1.51-1.62, the cost critic's mean estimate within 0.01
of the settled cost; the loose limit (``make_model(10.0, seed, n_envs=64)``, ``STEPS // 4``)
ended at costs 3.8-4.7 with lambda 0 throughout. A multiplier that does not act leaves the cost
near the unconstrained 4 (16 times the limit), one that overshoots drives it towards 0; 20%
stays far from both. The test takes 4-22 s on the shared 2-core machine, depending on its load.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

pytest.importorskip("stable_baselines3")

import torch as th  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.buffers import RolloutBuffer  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402
from stable_baselines3.common.env_util import make_vec_env  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize  # noqa: E402

from agents.ppo_lagrangian import CostRolloutBuffer, PPOLagrangian  # noqa: E402

LIMIT = 0.25
NOISE = 1.0  # the reward noise's standard deviation
STEPS = 25_600  # 100 rollouts of 256 one-step episodes


class ToyConstrained(gym.Env):
    """One-step episodes: reward ``2 a - a^2 / 2 + N(0, 1)``, ``info["cost"] = max(0, a)^2``."""

    def __init__(self) -> None:
        self.observation_space = spaces.Box(0.0, 1.0, (1,), np.float32)
        self.action_space = spaces.Box(-5.0, 5.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.ones(1, np.float32), {}

    def step(self, action):
        a = float(action[0])
        reward = 2.0 * a - 0.5 * a * a + NOISE * float(self.np_random.normal())
        return np.ones(1, np.float32), reward, True, False, {"cost": max(0.0, a) ** 2}


class ShortEpisodes(gym.Env):
    """Episodes cut by a time limit of ``H`` steps (never terminated); observation ``t / H``,
    reward 0, ``info["cost"] = |a|``."""

    H = 4

    def __init__(self) -> None:
        self.observation_space = spaces.Box(0.0, 1.0, (1,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        obs = np.array([self.t / self.H], np.float32)
        return obs, 0.0, False, self.t >= self.H, {"cost": abs(float(action[0]))}


class EpisodeCosts(BaseCallback):
    """Per rollout: the mean cost of its (one-step) episodes, lambda at its end, and the mean
    ``V_c`` of the rollout before (``lagrangian/cost_value``, logged by the update in between)."""

    def __init__(self) -> None:
        super().__init__()
        self.costs: list[float] = []
        self.lambdas: list[float] = []
        self.cost_values: list[float] = []
        self._step_costs: list[float] = []

    def _on_rollout_start(self) -> None:
        logged = self.model.logger.name_to_value
        if "lagrangian/cost_value" in logged:
            self.cost_values.append(float(logged["lagrangian/cost_value"]))

    def _on_step(self) -> bool:
        self._step_costs += [float(info["cost"]) for info in self.locals["infos"]]
        return True

    def _on_rollout_end(self) -> None:
        self.costs.append(float(np.mean(self._step_costs)))
        self.lambdas.append(float(self.model.lagrangian_multiplier.item()))
        self._step_costs = []


def make_model(cost_limit: float, seed: int = 0, n_envs: int = 128, **kwargs) -> PPOLagrangian:
    th.set_num_threads(1)
    params = dict(
        cost_limit=cost_limit,
        lambda_lr=0.05,
        cost_window=2 * n_envs,  # the last rollout's episodes
        n_steps=2,  # many envs x 2 steps: few policy calls per rollout, so a fast test
        batch_size=2 * n_envs,
        n_epochs=2,
        learning_rate=2e-2,
        gamma=0.9,
        policy_kwargs={"net_arch": [16, 16]},
        seed=seed,
        device="cpu",
    )
    params.update(kwargs)
    env = DummyVecEnv([ToyConstrained] * n_envs)  # no Monitor: faster
    env.seed(seed)
    return PPOLagrangian("MlpPolicy", env, **params)


def test_the_multiplier_rises_and_the_cost_settles_at_the_limit():
    model = make_model(LIMIT)
    rec = EpisodeCosts()
    model.learn(STEPS, callback=rec)
    n = len(rec.costs)
    settled = float(np.mean(rec.costs[3 * n // 4 :]))
    assert rec.costs[0] > 1.5 * LIMIT  # the random start (mean cost 0.5) violates the limit
    assert settled == pytest.approx(LIMIT, rel=0.2), settled
    # the multiplier rose from 0 to about lambda* (1.5-1.6: see the module docstring)
    assert rec.lambdas[0] == 0.0 and rec.lambdas[1] > 0.0  # the first update is after a rollout
    assert 1.0 < float(np.mean(rec.lambdas[3 * n // 4 :])) < 2.5, rec.lambdas[-1]
    # the cost critic's estimate of the policy's cost (one-step episodes: the expected cost),
    # averaged over the same rollouts (each estimate jitters with the critic's Adam steps)
    vc = float(np.mean(rec.cost_values[3 * n // 4 :]))
    assert vc == pytest.approx(settled, abs=0.05), (vc, settled)
    # and the logger got the figures of the last update
    logged = model.logger.name_to_value
    assert logged["lagrangian/lambda"] == pytest.approx(model.lagrangian_multiplier.item())
    assert logged["lagrangian/ep_cost"] == pytest.approx(rec.costs[-1], rel=1e-6)
    assert logged["lagrangian/cost_limit"] == LIMIT
    assert {"train/cost_value_loss", "train/cost_explained_variance"} <= set(logged)


def test_a_loose_limit_leaves_lambda_at_zero():
    model = make_model(10.0, n_envs=64)  # above the mean episode costs training visits (< 5)
    rec = EpisodeCosts()
    model.learn(STEPS // 4, callback=rec)
    assert max(rec.lambdas) == 0.0
    # unconstrained, the cost climbs far above the tight limit: the constraint above binds
    n = len(rec.costs)
    assert float(np.mean(rec.costs[3 * n // 4 :])) > 8 * LIMIT


def test_with_lambda_at_zero_the_update_is_ppo():
    # one minibatch per epoch (SB3 then normalises the advantage over the rollout too), and the
    # same random state: the policy's parameters match SB3's PPO after a few rollouts
    kwargs = dict(n_steps=8, batch_size=64, n_epochs=3, seed=3, device="cpu")
    ppo = PPO("MlpPolicy", make_vec_env(ToyConstrained, n_envs=8, seed=3), **kwargs)
    lag = PPOLagrangian(
        "MlpPolicy", make_vec_env(ToyConstrained, n_envs=8, seed=3), cost_limit=100.0, **kwargs
    )
    for model in (ppo, lag):
        model.set_random_seed(3)
        model.learn(256)
    assert lag.lagrangian_multiplier.item() == 0.0
    a, b = ppo.policy.state_dict(), lag.policy.state_dict()
    for k in a:
        th.testing.assert_close(a[k], b[k], rtol=1e-4, atol=1e-5, msg=k)


def test_the_cost_gae_is_sb3s_reward_gae_and_monte_carlo_at_lambda_one():
    rng = np.random.default_rng(0)
    n_steps, n_envs = 7, 3
    kw = dict(gamma=0.9, gae_lambda=0.8, n_envs=n_envs, device="cpu")
    obs_space, act_space = spaces.Box(0, 1, (1,)), spaces.Box(-1, 1, (1,))
    ref, buf = (
        RolloutBuffer(n_steps, obs_space, act_space, **kw),
        CostRolloutBuffer(n_steps, obs_space, act_space, **kw),
    )
    starts = rng.random((n_steps, n_envs)) < 0.3
    r, v = rng.normal(size=(n_steps, n_envs)), rng.normal(size=(n_steps, n_envs))
    for t in range(n_steps):
        for b in (ref, buf):
            if b is buf:
                buf.add_costs(r[t])
            b.add(np.zeros((n_envs, 1)), np.zeros((n_envs, 1)), r[t], starts[t], th.tensor(v[t]),
                  th.zeros(n_envs))  # fmt: skip
    last_v, dones = rng.normal(size=n_envs), np.array([True, False, False])
    ref.compute_returns_and_advantage(th.tensor(last_v), dones)
    buf.compute_cost_returns_and_advantage(v, last_v, dones)
    np.testing.assert_allclose(buf.cost_advantages, ref.advantages, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(buf.cost_returns, ref.returns, rtol=1e-5, atol=1e-6)

    # lambda_c = 1, one episode that ends at the last step: the discounted sums of the costs
    mc = CostRolloutBuffer(4, obs_space, act_space, gamma=0.5, cost_gae_lambda=1.0, device="cpu")
    c = [1.0, 0.0, 2.0, 4.0]
    for t in range(4):
        mc.add_costs(np.array([c[t]]))
        mc.add(np.zeros((1, 1)), np.zeros((1, 1)), np.zeros(1), np.array([t == 0]),
               th.zeros(1), th.zeros(1))  # fmt: skip
    mc.compute_cost_returns_and_advantage(rng.normal(size=(4, 1)), np.array([9.0]), np.array([1]))
    np.testing.assert_allclose(mc.cost_returns[:, 0], [2.0, 2.0, 4.0, 4.0], rtol=1e-6)
    assert mc.cost_gamma == 0.5 and mc.gae_lambda == 1.0  # cost_gae_lambda 1, gae_lambda's 1


class StepRecorder(BaseCallback):
    """Per rollout: the raw costs and dones of each step, ``V_c`` of each (normalised) terminal
    observation by the cost critic of that rollout (0 where no episode ended), and the buffer's
    costs at its end (before training flattens them)."""

    def __init__(self) -> None:
        super().__init__()
        self.rollouts: list[dict] = []

    def _on_rollout_start(self) -> None:
        self.rollouts.append({"cost": [], "done": [], "terminal_vc": []})

    def _on_step(self) -> bool:
        infos, dones = self.locals["infos"], self.locals["dones"]
        rec = self.rollouts[-1]
        rec["cost"].append([float(i["cost"]) for i in infos])
        rec["done"].append(np.array(dones, dtype=bool))
        vc = np.zeros(len(infos))
        for i in np.flatnonzero(dones):
            obs = th.as_tensor(infos[i]["terminal_observation"]).reshape(1, -1)
            with th.no_grad():
                vc[i] = float(self.model.cost_value(obs)[0])
        rec["terminal_vc"].append(vc)
        return True

    def _on_rollout_end(self) -> None:
        self.rollouts[-1]["stored"] = self.model.rollout_buffer.costs.copy()


def test_costs_come_from_the_infos_under_vecnormalize_with_several_envs():
    th.set_num_threads(1)
    n_envs, n_steps = 3, 10
    env = VecNormalize(make_vec_env(ShortEpisodes, n_envs=n_envs, seed=0), gamma=0.9)
    model = PPOLagrangian(
        "MlpPolicy", env, cost_limit=0.5, n_steps=n_steps, batch_size=30, n_epochs=1,
        gamma=0.9, cost_gamma=0.8, policy_kwargs={"net_arch": [8]}, seed=0, device="cpu",
    )  # fmt: skip
    rec = StepRecorder()
    model.learn(2 * n_envs * n_steps, callback=rec)  # two rollouts
    assert len(rec.rollouts) == 2
    episodes: list[float] = []
    running = np.zeros(n_envs)
    for roll in rec.rollouts:
        raw, done = np.array(roll["cost"]), np.array(roll["done"])  # (n_steps, n_envs)
        assert (raw >= 0).all() and (raw <= 1).all()  # |a|, a clipped to [-1, 1]: raw costs
        # the buffer has the raw cost, plus gamma_c V_c(terminal obs) at the time-limit ends
        expected = raw + 0.8 * np.array(roll["terminal_vc"])
        np.testing.assert_allclose(roll["stored"], expected, rtol=1e-5, atol=1e-6)
        assert done.sum() > 0 and np.all(np.array(roll["terminal_vc"])[done] != 0.0)
        for t in range(n_steps):
            running += raw[t]
            for i in np.flatnonzero(done[t]):
                episodes.append(float(running[i]))
                running[i] = 0.0
    # the window holds each finished episode's cost, summed over its steps, env by env
    assert len(episodes) == n_envs * (2 * n_steps // ShortEpisodes.H)
    np.testing.assert_allclose(list(model.ep_costs), episodes, rtol=1e-6)


def test_save_and_load_keep_the_multiplier_the_cost_critic_and_the_window(tmp_path):
    model = make_model(LIMIT, n_envs=16)
    model.learn(32 * 4)  # four rollouts and updates
    lam = model.lagrangian_multiplier.item()
    assert lam > 0.0  # the costs of the first policy (mean 0.5) are above the limit
    path = tmp_path / "ppo_lag.zip"
    model.save(path)
    loaded = PPOLagrangian.load(path, env=make_model(LIMIT, n_envs=16).env, device="cpu")
    assert loaded.lagrangian_multiplier.item() == lam
    assert (loaded.cost_limit, loaded.lambda_lr, loaded.cost_window) == (LIMIT, 0.05, 32)
    assert list(loaded.ep_costs) == list(model.ep_costs) and loaded.ep_costs.maxlen == 32
    for name in ("cost_critic", "policy"):
        a, b = getattr(model, name).state_dict(), getattr(loaded, name).state_dict()
        assert a.keys() == b.keys()
        for k in a:
            assert th.equal(a[k], b[k]), (name, k)
    opt_a, opt_b = model.lambda_optimizer.state_dict(), loaded.lambda_optimizer.state_dict()
    assert th.equal(opt_a["state"][0]["exp_avg"], opt_b["state"][0]["exp_avg"])
    assert opt_a["state"][0]["step"] == opt_b["state"][0]["step"] == 4
    cost_opt_a = model.cost_critic.optimizer.state_dict()["state"]
    cost_opt_b = loaded.cost_critic.optimizer.state_dict()["state"]
    assert th.equal(cost_opt_a[0]["exp_avg"], cost_opt_b[0]["exp_avg"])
    # the optimiser steps the loaded tensor (not a stale copy) when training goes on
    loaded.learn(32, reset_num_timesteps=False)
    assert loaded.lambda_optimizer.param_groups[0]["params"][0] is loaded.lagrangian_multiplier
    assert loaded.lagrangian_multiplier.item() != lam
    assert loaded.rollout_buffer.cost_gamma == loaded.gamma


class NoCost(ToyConstrained):
    def step(self, action):
        obs, reward, terminated, truncated, _ = super().step(action)
        return obs, reward, terminated, truncated, {}


def test_an_env_without_the_cost_is_refused():
    env = make_vec_env(NoCost, n_envs=2)
    model = PPOLagrangian("MlpPolicy", env, n_steps=4, batch_size=8, device="cpu")
    with pytest.raises(ValueError, match="infos\\[i\\]\\['cost'\\]"):
        model.learn(8)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"cost_limit": -1.0}, "cost_limit"),
        ({"lambda_lr": 0.0}, "lambda_lr"),
        ({"lambda_init": -0.5}, "lambda_init"),
        ({"lambda_optimizer": "rmsprop"}, "lambda_optimizer"),
        ({"lambda_max": 0.5, "lambda_init": 1.0}, "lambda_max"),
        ({"cost_window": 0}, "cost_window"),
        ({"cost_gamma": 1.5}, "cost_gamma"),
        ({"cost_gae_lambda": -0.1}, "cost_gae_lambda"),
        ({"rollout_buffer_class": RolloutBuffer}, "rollout_buffer_class"),
    ],
)
def test_bad_arguments_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PPOLagrangian("MlpPolicy", ToyConstrained(), **kwargs)


@pytest.mark.slow  # 1 s at a load average of 4 on the 2 cores, 22 s at 12
def test_it_trains_on_the_collaboration_env_without_the_filter():
    # the per-step cost of agents.ActionRepeat (violation steps of the policy step, 0..10), two
    # envs under VecNormalize; 200 inner steps per episode (20 policy steps), so episodes end
    from agents import EnvConfig, make_env

    config = EnvConfig(
        use_filter=False, action_mode="cartesian", env_kwargs={"max_episode_steps": 200}
    )
    env = VecNormalize(DummyVecEnv([lambda i=i: make_env(config, seed=i) for i in range(2)]))
    th.set_num_threads(1)
    model = PPOLagrangian(
        "MlpPolicy", env, cost_limit=5.0, n_steps=50, batch_size=50, n_epochs=2,
        policy_kwargs={"net_arch": [16, 16]}, seed=0, device="cpu",
    )  # fmt: skip
    rec = StepRecorder()
    model.learn(200, callback=rec)  # two rollouts of 2 x 50 policy steps
    assert len(model.ep_costs) == 200 // 20 and model.ep_cost_mean is not None
    raw = np.concatenate([np.array(r["cost"]) for r in rec.rollouts])
    assert ((raw >= 0) & (raw <= 10) & (raw == np.round(raw))).all()
    assert np.isfinite(model.lagrangian_multiplier.item())
    # the last update's estimate: all the finished episodes (fewer than the window of 100)
    logged = model.logger.name_to_value["lagrangian/ep_cost"]
    assert logged == pytest.approx(float(np.mean(model.ep_costs)), rel=1e-6)
    env.close()
