"""SAC-Lagrangian: a constrained-RL baseline with no safety filter (issue 16).

The standard form of OmniSafe's ``SACLag`` (``omnisafe/algorithms/off_policy/sac_lag.py`` and
``omnisafe/common/lagrange.py``, PKU-Alignment, the baseline of Safety-Gymnasium's benchmarks),
written as a small subclass of :class:`stable_baselines3.SAC`. The constrained problem is

    max_pi  J_r(pi)   subject to   J_c(pi) = E[sum_t c_t] <= d          (d = ``cost_limit``)

solved on the Lagrangian ``J_r - lambda (J_c - d)`` with ``lambda >= 0``:

* **cost critic** ``Q_c(s, a)`` (one network and its Polyak target), trained like the reward
  critic on the per-step cost ``c = info["cost"]`` read by :class:`CostReplayBuffer`, with no
  entropy term (it estimates the discounted cost, not a soft value)::

      Q_c(s, a) <- c + gamma_c (1 - done) Q_c_target(s', a'),   a' ~ pi(.|s')

* **actor**: minimises ``[alpha log pi(a|s) - min_i Q_i(s, a) + lambda Q_c(s, a)] / (1 + lambda)``,
  ``a ~ pi(.|s)``; the division by ``1 + lambda`` (OmniSafe's) only rescales the gradient, so a
  large multiplier does not blow up the actor's step; the minimiser for a given lambda is the same;
* **multiplier**: gradient ascent on ``lambda (J_c - d)``, i.e. descent on the loss
  ``-lambda (J_c - d)``, by its own optimiser (Adam, as OmniSafe; or plain SGD, the textbook dual
  ascent ``lambda <- lambda + lr (J_c - d)``), then projected onto ``[0, lambda_max]`` (a clamp,
  as OmniSafe's ``Lagrange.update_lagrange_multiplier``). ``J_c`` is estimated by the mean cost of
  the last ``cost_window`` completed episodes (OmniSafe's ``Metrics/EpCost`` over its
  ``window_lens``); the update runs once per ``train()`` call (SB3's ``train_freq``), after the
  networks', and not before the first episode has ended.

Differences from OmniSafe, on purpose: the next action of the cost target is sampled from pi (as
the reward critic's; OmniSafe's SAC takes the mean); the entropy coefficient is SB3's (automatic
by default); no cost normalisation.

Units in this project: under ``agents.ActionRepeat`` the per-step cost is the number of 500 Hz
steps of the policy step with a violation (0..10), so ``J_c`` and ``cost_limit`` are violation
steps (500 Hz) per episode.

```python
from agents.lagrangian import SACLagrangian
model = SACLagrangian("MlpPolicy", env, cost_limit=25.0, lambda_lr=1e-3, lambda_init=0.0)
model.learn(10_000)
model.lagrangian_multiplier.item(), model.ep_cost_mean
model.save("m.zip"); SACLagrangian.load("m.zip", env=env)
```

Logged to SB3's logger on each ``train()``: ``lagrangian/lambda``, ``lagrangian/ep_cost`` (the
window mean ``J_c`` the update used), ``lagrangian/cost_limit``, ``lagrangian/cost_value`` (the
cost critic's estimate ``Q_c(s, pi(s))``, batch mean) and ``train/cost_critic_loss``.
"""

from __future__ import annotations

from collections import deque
from typing import Any, NamedTuple, cast

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.utils import polyak_update
from stable_baselines3.common.vec_env import VecNormalize
from torch.nn import functional as F

__all__ = ["CostReplayBuffer", "CostReplayBufferSamples", "LagrangeMultiplier", "SACLagrangian"]

LAMBDA_OPTIMIZERS = {"adam": th.optim.Adam, "sgd": th.optim.SGD}


class LagrangeMultiplier:
    """The Lagrange multiplier of a constrained SB3 algorithm (OmniSafe's ``common/lagrange.py``):
    its arguments, its state (``lagrangian_multiplier``, ``lambda_optimizer``, both saved with
    the model), its projected ascent step, and the window of finished episodes' costs whose mean
    estimates ``J_c``. Mixed in before the SB3 class by :class:`SACLagrangian` and
    ``agents.ppo_lagrangian.PPOLagrangian``, which call :meth:`_set_lagrange` in their
    constructor and :meth:`_setup_lagrange` in ``_setup_model``."""

    # set by the SB3 class this is mixed into
    device: th.device
    n_envs: int
    _last_obs: Any

    def _set_lagrange(
        self,
        cost_limit: float,
        lambda_lr: float,
        lambda_init: float,
        lambda_optimizer: str,
        lambda_max: float | None,
        cost_window: int,
    ) -> None:
        """Check and keep the multiplier's arguments (``ValueError`` naming the first bad one)."""
        if not np.isfinite(cost_limit) or cost_limit < 0:
            raise ValueError(f"cost_limit must be a finite number >= 0, got {cost_limit!r}")
        if not np.isfinite(lambda_lr) or lambda_lr <= 0:
            raise ValueError(f"lambda_lr must be a finite number > 0, got {lambda_lr!r}")
        if not np.isfinite(lambda_init) or lambda_init < 0:
            raise ValueError(f"lambda_init must be a finite number >= 0, got {lambda_init!r}")
        if lambda_optimizer not in LAMBDA_OPTIMIZERS:
            raise ValueError(
                f"lambda_optimizer must be one of {sorted(LAMBDA_OPTIMIZERS)}, "
                f"got {lambda_optimizer!r}"
            )
        if lambda_max is not None and not lambda_max >= lambda_init:
            raise ValueError(f"lambda_max must be None or >= lambda_init, got {lambda_max!r}")
        if not isinstance(cost_window, int | np.integer) or cost_window < 1:
            raise ValueError(f"cost_window must be an integer >= 1, got {cost_window!r}")
        self.cost_limit = float(cost_limit)
        self.lambda_lr = float(lambda_lr)
        self.lambda_init = float(lambda_init)
        self.lambda_optimizer_name = lambda_optimizer
        self.lambda_max = None if lambda_max is None else float(lambda_max)
        self.cost_window = int(cost_window)

    def _setup_lagrange(self) -> None:
        self.lagrangian_multiplier = th.tensor(
            self.lambda_init, dtype=th.float32, device=self.device, requires_grad=True
        )
        self.lambda_optimizer = LAMBDA_OPTIMIZERS[self.lambda_optimizer_name](
            [self.lagrangian_multiplier], lr=self.lambda_lr
        )
        # the finished episodes' costs (the estimate's window; a loaded model keeps its own)
        if not isinstance(getattr(self, "ep_costs", None), deque):
            self.ep_costs: deque[float] = deque(maxlen=self.cost_window)
        self._ep_cost_running = np.zeros(self.n_envs)  # the running episodes' sums

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: Any = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ):
        env_reset = reset_num_timesteps or self._last_obs is None  # SB3 then resets the env
        out = super()._setup_learn(  # type: ignore[misc]  # the SB3 class's
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        if env_reset or self._ep_cost_running.shape != (self.n_envs,):
            self._ep_cost_running = np.zeros(self.n_envs)
        return out

    @property
    def ep_cost_mean(self) -> float | None:
        """``J_c``: the mean cost of the last ``cost_window`` finished episodes (None: none yet)."""
        return float(np.mean(self.ep_costs)) if self.ep_costs else None

    def update_lambda(self, ep_cost: float) -> float:
        """One projected ascent step of lambda on ``ep_cost - cost_limit``; the new lambda."""
        self.lambda_optimizer.zero_grad()
        loss = -self.lagrangian_multiplier * (ep_cost - self.cost_limit)
        loss.backward()
        self.lambda_optimizer.step()
        with th.no_grad():
            self.lagrangian_multiplier.clamp_(min=0.0, max=self.lambda_max)
        return float(self.lagrangian_multiplier.item())


class CostReplayBufferSamples(NamedTuple):
    """SB3's ``ReplayBufferSamples`` with the per-step cost; shapes ``(batch, 1)`` but actions."""

    observations: th.Tensor
    actions: th.Tensor
    next_observations: th.Tensor
    dones: th.Tensor
    rewards: th.Tensor
    costs: th.Tensor


class CostReplayBuffer(ReplayBuffer):
    """A replay buffer that also stores ``infos[i]["cost"]`` of each transition (``costs``).

    ``optimize_memory_usage`` is not supported (it would store the next observation in the next
    slot, which the costs do not need, but the sampling here does not handle it).
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        if self.optimize_memory_usage:
            raise ValueError("CostReplayBuffer does not support optimize_memory_usage=True")
        self.costs = np.zeros((self.buffer_size, self.n_envs), dtype=np.float32)

    def add(self, obs, next_obs, action, reward, done, infos: list[dict[str, Any]]) -> None:
        try:
            cost = [float(info["cost"]) for info in infos]
        except KeyError:
            raise ValueError(
                "CostReplayBuffer needs infos[i]['cost'] on every step; got info keys "
                f"{sorted(infos[0]) if infos else []}"
            ) from None
        self.costs[self.pos] = cost  # before super().add moves pos on
        super().add(obs, next_obs, action, reward, done, infos)

    def _get_samples(  # type: ignore[override]  # SB3 types samples as its own NamedTuple
        self, batch_inds: np.ndarray, env: VecNormalize | None = None
    ) -> CostReplayBufferSamples:
        # the env of each sample, from numpy's global generator, which SB3 seeds (as its own buffer)
        e = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))  # noqa: NPY002
        b = batch_inds
        data = (
            self._normalize_obs(self.observations[b, e, :], env),
            self.actions[b, e, :],
            self._normalize_obs(self.next_observations[b, e, :], env),
            # a time-limit end is no termination (SB3's handle_timeout_termination)
            (self.dones[b, e] * (1 - self.timeouts[b, e])).reshape(-1, 1),
            self._normalize_reward(self.rewards[b, e].reshape(-1, 1), env),
            self.costs[b, e].reshape(-1, 1),  # not normalised
        )
        arrays = cast(tuple[np.ndarray, ...], data)  # Box observations: no dicts
        return CostReplayBufferSamples(*tuple(map(self.to_torch, arrays)))


class SACLagrangian(LagrangeMultiplier, SAC):
    """SAC with a cost critic and a Lagrange multiplier (see the module docstring).

    Args (beyond :class:`stable_baselines3.SAC`'s, which keep their defaults):
        cost_limit: d, the allowed expected episode cost (sum of ``info["cost"]``) (>= 0).
        lambda_lr: learning rate of the multiplier's optimiser (> 0).
        lambda_init: initial multiplier (>= 0).
        lambda_optimizer: ``"adam"`` (OmniSafe's default) or ``"sgd"`` (plain dual ascent).
        lambda_max: upper bound of the projection (None: none).
        cost_window: completed episodes the estimate ``J_c`` averages over (>= 1).
        cost_gamma: discount of the cost critic (None: ``gamma``).

    ``replay_buffer_class`` is :class:`CostReplayBuffer` (or a subclass of it); ``n_steps`` must
    be 1 and the observation space a ``Box`` (MLP policies).
    """

    def __init__(
        self,
        policy: Any = "MlpPolicy",
        env: Any = None,
        *args: Any,
        cost_limit: float = 25.0,
        lambda_lr: float = 1e-3,
        lambda_init: float = 0.0,
        lambda_optimizer: str = "adam",
        lambda_max: float | None = None,
        cost_window: int = 10,
        cost_gamma: float | None = None,
        replay_buffer_class: type[ReplayBuffer] | None = None,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        self._set_lagrange(
            cost_limit, lambda_lr, lambda_init, lambda_optimizer, lambda_max, cost_window
        )
        if cost_gamma is not None and not 0.0 <= cost_gamma <= 1.0:
            raise ValueError(f"cost_gamma must be None or in [0, 1], got {cost_gamma!r}")
        if replay_buffer_class is None:
            replay_buffer_class = CostReplayBuffer
        if not issubclass(replay_buffer_class, CostReplayBuffer):
            raise ValueError(
                f"replay_buffer_class must be a CostReplayBuffer, got {replay_buffer_class!r}"
            )
        if kwargs.get("n_steps", 1) != 1:
            raise ValueError(f"SACLagrangian needs n_steps=1, got {kwargs['n_steps']!r}")
        self.cost_gamma = cost_gamma
        # by name through kwargs; SAC itself raises if args reach them too (a 10th positional)
        kwargs.update(replay_buffer_class=replay_buffer_class, _init_setup_model=False)
        super().__init__(policy, env, *args, **kwargs)
        if _init_setup_model:
            self._setup_model()

    # ------------------------------------------------------------------ model
    def _setup_model(self) -> None:
        super()._setup_model()
        if not isinstance(self.observation_space, spaces.Box):
            raise ValueError(
                f"SACLagrangian needs a Box observation space, got {self.observation_space}"
            )
        p = self.policy
        kwargs = p._update_features_extractor(p.critic_kwargs, features_extractor=None)
        kwargs["n_critics"] = 1
        self.cost_critic = ContinuousCritic(**kwargs).to(self.device)
        target_kwargs = p._update_features_extractor(p.critic_kwargs, features_extractor=None)
        target_kwargs["n_critics"] = 1
        self.cost_critic_target = ContinuousCritic(**target_kwargs).to(self.device)
        self.cost_critic_target.load_state_dict(self.cost_critic.state_dict())
        self.cost_critic_target.set_training_mode(False)
        # SB3 types optimizer_class as type[Optimizer], whose base __init__ takes no lr
        self.cost_critic.optimizer = p.optimizer_class(  # type: ignore[call-arg]
            self.cost_critic.parameters(), lr=self.lr_schedule(1), **p.optimizer_kwargs
        )
        self._setup_lagrange()

    def _store_transition(self, replay_buffer, buffer_action, new_obs, reward, dones, infos):
        self._ep_cost_running += [float(info.get("cost", 0.0)) for info in infos]
        for i, done in enumerate(dones):
            if done:
                self.ep_costs.append(float(self._ep_cost_running[i]))
                self._ep_cost_running[i] = 0.0
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)

    # ------------------------------------------------------------------ training
    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        self.policy.set_training_mode(True)
        self.cost_critic.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer, self.cost_critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)
        gamma_c = self.gamma if self.cost_gamma is None else float(self.cost_gamma)
        lam = float(self.lagrangian_multiplier.item())  # fixed over this call's gradient steps
        logs: dict[str, list[float]] = {
            k: [] for k in ("ent_coef", "ent_coef_loss", "actor", "critic", "cost_critic", "qc")
        }
        buffer = self.replay_buffer
        if not isinstance(buffer, CostReplayBuffer):
            raise RuntimeError(f"SACLagrangian needs a CostReplayBuffer, has {buffer!r}")
        for gradient_step in range(gradient_steps):
            # our _get_samples returns CostReplayBufferSamples (SB3's sample() types its own)
            data = cast(
                CostReplayBufferSamples, buffer.sample(batch_size, env=self._vec_normalize_env)
            )
            if self.use_sde:
                self.actor.reset_noise()
            actions_pi, log_prob = self.actor.action_log_prob(data.observations)
            log_prob = log_prob.reshape(-1, 1)
            ent_coef = self._ent_coef_step(log_prob, logs)

            with th.no_grad():
                next_actions, next_log_prob = self.actor.action_log_prob(data.next_observations)
                next_q = th.cat(self.critic_target(data.next_observations, next_actions), dim=1)
                next_q = th.min(next_q, dim=1, keepdim=True)[0]
                next_q = next_q - ent_coef * next_log_prob.reshape(-1, 1)
                target_q = data.rewards + (1 - data.dones) * self.gamma * next_q
                next_qc = self.cost_critic_target(data.next_observations, next_actions)[0]
                target_qc = data.costs + (1 - data.dones) * gamma_c * next_qc

            q = self.critic(data.observations, data.actions)
            critic_loss = 0.5 * sum(F.mse_loss(qi, target_q) for qi in q)
            if not isinstance(critic_loss, th.Tensor):  # sum() of no critics is 0
                raise RuntimeError("SACLagrangian needs at least one reward critic")
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()
            qc = self.cost_critic(data.observations, data.actions)[0]
            cost_critic_loss = 0.5 * F.mse_loss(qc, target_qc)
            self.cost_critic.optimizer.zero_grad()
            cost_critic_loss.backward()
            self.cost_critic.optimizer.step()

            q_pi = th.min(th.cat(self.critic(data.observations, actions_pi), dim=1), dim=1)[0]
            qc_pi = self.cost_critic(data.observations, actions_pi)[0].squeeze(1)
            actor_loss = (
                (ent_coef * log_prob.squeeze(1) - q_pi + lam * qc_pi) / (1.0 + lam)
            ).mean()
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()

            if gradient_step % self.target_update_interval == 0:
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)
                polyak_update(
                    self.cost_critic.parameters(), self.cost_critic_target.parameters(), self.tau
                )
            logs["actor"].append(actor_loss.item())
            logs["critic"].append(critic_loss.item())
            logs["cost_critic"].append(cost_critic_loss.item())
            logs["qc"].append(qc_pi.mean().item())
        self._n_updates += gradient_steps

        ep_cost = self.ep_cost_mean
        if ep_cost is not None:
            self.update_lambda(ep_cost)
            self.logger.record("lagrangian/ep_cost", ep_cost)
        self.logger.record("lagrangian/lambda", float(self.lagrangian_multiplier.item()))
        self.logger.record("lagrangian/cost_limit", self.cost_limit)
        self.logger.record("lagrangian/cost_value", float(np.mean(logs["qc"])))
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/ent_coef", float(np.mean(logs["ent_coef"])))
        self.logger.record("train/actor_loss", float(np.mean(logs["actor"])))
        self.logger.record("train/critic_loss", float(np.mean(logs["critic"])))
        self.logger.record("train/cost_critic_loss", float(np.mean(logs["cost_critic"])))
        if logs["ent_coef_loss"]:
            self.logger.record("train/ent_coef_loss", float(np.mean(logs["ent_coef_loss"])))

    def _ent_coef_step(self, log_prob: th.Tensor, logs: dict[str, list[float]]) -> th.Tensor:
        """SAC's entropy coefficient for this gradient step, and its own update if learned."""
        if self.ent_coef_optimizer is None or self.log_ent_coef is None:
            ent_coef = self.ent_coef_tensor
        else:
            if not isinstance(self.target_entropy, float):  # SAC._setup_model made it a float
                raise RuntimeError(f"target_entropy is not set up: {self.target_entropy!r}")
            ent_coef = th.exp(self.log_ent_coef.detach())
            loss = -(self.log_ent_coef * (log_prob + self.target_entropy).detach()).mean()
            self.ent_coef_optimizer.zero_grad()
            loss.backward()
            self.ent_coef_optimizer.step()
            logs["ent_coef_loss"].append(loss.item())
        logs["ent_coef"].append(ent_coef.item())
        return ent_coef

    # ------------------------------------------------------------------ save / load
    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        # SB3 leaves these names out of the pickled data and saves their state dicts / tensors
        state_dicts, variables = super()._get_torch_save_params()
        state_dicts = [
            *state_dicts,
            "cost_critic",
            "cost_critic_target",
            "cost_critic.optimizer",
            "lambda_optimizer",
        ]
        return state_dicts, [*variables, "lagrangian_multiplier"]
