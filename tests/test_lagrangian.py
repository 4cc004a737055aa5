"""SAC-Lagrangian on a toy constrained problem where the constraint binds (issue 16).

The toy problem: a one-step episode (a bandit), action ``a`` in [-1, 1], reward ``a``, cost
``max(0, a)^2``. The unconstrained optimum ``a = 1`` costs 1 per episode. With the limit
d = 0.1 the constrained optimum of a deterministic policy is ``a = sqrt(0.1) = 0.32``, and for a
multiplier lambda the policy maximising ``a - lambda a^2`` is ``a = 1 / (2 lambda)``: so the
constraint binds at lambda* = 1.58 (a little more for SAC's stochastic policy, whose spread adds
to the expected cost). With the limit 2, above any cost the problem can incur, lambda must stay
at 0.

Tolerance of the settled cost: +-20% of the limit, on the mean over the last third of the
episodes (500 of 1500). Measured with this test's settings on seeds 0-3
(``make_model(LIMIT, seed)`` below, learned 1500 steps with ``EpisodeCosts``): 0.093, 0.094,
0.097, 0.098, with lambda 2.06-2.20 over that third; the unconstrained runs (limit 2, 1000
steps) ended at 0.497-0.507 and lambda stayed 0. The 20% leaves room for other torch builds'
arithmetic while staying far from either failure: a multiplier that does not act leaves the
cost near the unconstrained one (0.5, still rising), one that overshoots drives it to 0. The
cost critic's estimate at the end of those runs: 0.095-0.124 (the test allows 0.05 around the
limit).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

pytest.importorskip("stable_baselines3")

import torch as th  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback  # noqa: E402

from agents.lagrangian import CostReplayBuffer, SACLagrangian  # noqa: E402

LIMIT = 0.1


class ToyConstrained(gym.Env):
    """One-step episodes: reward ``a``, ``info["cost"] = max(0, a)^2``; observation 1."""

    def __init__(self) -> None:
        self.observation_space = spaces.Box(0.0, 1.0, (1,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.ones(1, np.float32), {}

    def step(self, action):
        a = float(np.clip(action[0], -1.0, 1.0))
        return np.zeros(1, np.float32), a, True, False, {"cost": max(0.0, a) ** 2}


class EpisodeCosts(BaseCallback):
    """Records each finished episode's cost and lambda at the end of each episode."""

    def __init__(self) -> None:
        super().__init__()
        self.costs: list[float] = []
        self.lambdas: list[float] = []
        self._running = 0.0

    def _on_step(self) -> bool:
        self._running += float(self.locals["infos"][0]["cost"])
        if self.locals["dones"][0]:
            self.costs.append(self._running)
            self.lambdas.append(float(self.model.lagrangian_multiplier.item()))
            self._running = 0.0
        return True


def make_model(cost_limit: float, seed: int = 0, **kwargs) -> SACLagrangian:
    th.set_num_threads(1)
    params = dict(
        cost_limit=cost_limit,
        lambda_lr=0.02,
        cost_window=20,
        learning_starts=100,
        batch_size=32,
        train_freq=2,
        gradient_steps=1,
        learning_rate=3e-3,
        gamma=0.9,
        policy_kwargs={"net_arch": [16, 16]},
        seed=seed,
        device="cpu",
    )
    params.update(kwargs)
    return SACLagrangian("MlpPolicy", ToyConstrained(), **params)


def test_the_multiplier_rises_and_the_cost_settles_at_the_limit():
    model = make_model(LIMIT)
    rec = EpisodeCosts()
    model.learn(1500, callback=rec)
    n = len(rec.costs)
    settled = float(np.mean(rec.costs[2 * n // 3 :]))
    assert settled == pytest.approx(LIMIT, rel=0.2), settled
    # the multiplier rose from 0 to the order of lambda* (1.6-2: see the module docstring)
    assert rec.lambdas[0] == 0.0
    assert 0.8 < float(np.mean(rec.lambdas[2 * n // 3 :])) < 4.0, rec.lambdas[-1]
    # the cost critic's estimate of the policy's cost (one-step episodes: the expected cost)
    obs = th.ones((256, 1))
    with th.no_grad():
        a = model.actor(obs, deterministic=False)
        qc = float(model.cost_critic(obs, a)[0].mean())
    assert qc == pytest.approx(LIMIT, abs=0.05), qc
    # and the logger got the figures
    model.train(gradient_steps=1, batch_size=32)
    logged = model.logger.name_to_value
    assert logged["lagrangian/lambda"] == pytest.approx(model.lagrangian_multiplier.item())
    assert logged["lagrangian/ep_cost"] == pytest.approx(model.ep_cost_mean)
    assert logged["lagrangian/cost_limit"] == LIMIT
    assert {"lagrangian/cost_value", "train/cost_critic_loss"} <= set(logged)


def test_a_loose_limit_leaves_lambda_at_zero():
    model = make_model(2.0)  # above the largest episode cost (1)
    rec = EpisodeCosts()
    model.learn(1000, callback=rec)
    assert max(rec.lambdas) == 0.0
    # unconstrained, the cost climbs far above the tight limit: the constraint above binds
    n = len(rec.costs)
    assert float(np.mean(rec.costs[2 * n // 3 :])) > 3 * LIMIT


def test_save_and_load_keep_the_multiplier_the_cost_critic_and_the_window(tmp_path):
    model = make_model(LIMIT, learning_starts=20)
    model.learn(120)
    lam = model.lagrangian_multiplier.item()
    assert lam > 0.0  # the costs of random actions (mean 1/6) are above the limit
    path = tmp_path / "sac_lag.zip"
    model.save(path)
    loaded = SACLagrangian.load(path, env=ToyConstrained(), device="cpu")
    assert loaded.lagrangian_multiplier.item() == lam
    assert (loaded.cost_limit, loaded.lambda_lr, loaded.cost_window) == (LIMIT, 0.02, 20)
    assert list(loaded.ep_costs) == list(model.ep_costs)
    for name in ("cost_critic", "cost_critic_target", "actor"):
        a, b = getattr(model, name).state_dict(), getattr(loaded, name).state_dict()
        assert a.keys() == b.keys()
        for k in a:
            assert th.equal(a[k], b[k]), (name, k)
    opt_a, opt_b = model.lambda_optimizer.state_dict(), loaded.lambda_optimizer.state_dict()
    assert th.equal(opt_a["state"][0]["exp_avg"], opt_b["state"][0]["exp_avg"])
    # the optimiser steps the loaded tensor (not a stale copy) when training goes on
    loaded.learn(40, reset_num_timesteps=False)
    assert loaded.lambda_optimizer.param_groups[0]["params"][0] is loaded.lagrangian_multiplier
    assert loaded.lagrangian_multiplier.item() != lam


def test_the_buffer_stores_the_cost_and_refuses_an_env_without_it():
    buf = CostReplayBuffer(8, spaces.Box(0, 1, (1,)), spaces.Box(-1, 1, (1,)), device="cpu")
    for k in range(4):
        o = np.full((1, 1), k, np.float32)
        buf.add(o, o, np.zeros((1, 1)), np.array([0.0]), np.array([0.0]), [{"cost": k / 10}])
    np.testing.assert_allclose(buf.costs[:4, 0], [0.0, 0.1, 0.2, 0.3], rtol=1e-6)
    s = buf.sample(16)
    np.testing.assert_allclose(s.costs.numpy(), s.observations.numpy() / 10, rtol=1e-6)
    with pytest.raises(ValueError, match="infos\\[i\\]\\['cost'\\]"):
        buf.add(o, o, np.zeros((1, 1)), np.array([0.0]), np.array([0.0]), [{}])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"cost_limit": -1.0}, "cost_limit"),
        ({"lambda_lr": 0.0}, "lambda_lr"),
        ({"lambda_init": -0.5}, "lambda_init"),
        ({"lambda_optimizer": "rmsprop"}, "lambda_optimizer"),
        ({"cost_window": 0}, "cost_window"),
        ({"cost_gamma": 1.5}, "cost_gamma"),
        ({"n_steps": 3}, "n_steps"),
    ],
)
def test_bad_arguments_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SACLagrangian("MlpPolicy", ToyConstrained(), **kwargs)


def test_it_trains_on_the_collaboration_env_without_the_filter():
    # the per-step cost of agents.ActionRepeat (violation steps of the policy step, 0..10)
    from agents import EnvConfig, make_env

    config = EnvConfig(use_filter=False, env_kwargs={"max_episode_steps": 200})  # 20 steps
    env = make_env(config, seed=0)
    model = SACLagrangian(
        "MlpPolicy",
        env,
        cost_limit=5.0,
        learning_starts=20,
        batch_size=16,
        buffer_size=200,
        policy_kwargs={"net_arch": [16, 16]},
        seed=0,
        device="cpu",
    )
    model.learn(60)
    assert len(model.ep_costs) == 3 and model.ep_cost_mean is not None
    costs = model.replay_buffer.costs[:60, 0]
    assert ((costs >= 0) & (costs <= 10) & (costs == np.round(costs))).all()
    env.close()
