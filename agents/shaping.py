"""Reward shaping for learning under the filter: a potential on the goal distance and a penalty
on the filter's correction.

``RewardShaping(env)`` sits at the policy's rate (outside ``agents.ActionRepeat``) and returns::

    r' = r + potential * (gamma * Phi(s') - Phi(s)) - correction_penalty * c
    Phi(s) = -||p - goal||  [m]   (0 on a terminal state)
    c = mean over the step's inner steps of ||q_dot_safe - q_dot_nominal||  [rad/s]

The potential term is Ng, Harada and Russell's (ICML 1999) potential-based shaping, which
leaves the optimal policies unchanged for the discount ``gamma`` the learner uses; the
correction penalty does change them, on purpose: it teaches the policy not to need the filter.
The environment's own reward stays in ``info["reward_env"]``, and evaluation reports that one,
so returns compare across shapings.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

__all__ = ["RewardShaping"]


class RewardShaping(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Potential-based goal shaping and a correction penalty (see the module docstring).

    Args:
        env: an ``ActionRepeat``-wrapped environment (its info has ``distance_to_goal`` and,
            with the filter, ``correction_norm_sum`` and ``n_inner_steps``).
        potential: the weight of the potential term (0: off).
        correction_penalty: the weight of the mean correction norm [1 / (rad/s)] (0: off).
        gamma: the learner's discount.
    """

    def __init__(
        self,
        env: gym.Env,
        potential: float = 0.0,
        correction_penalty: float = 0.0,
        gamma: float = 0.99,
    ) -> None:
        for name, value in (("potential", potential), ("correction_penalty", correction_penalty)):
            if not (isinstance(value, int | float) and value >= 0):
                raise ValueError(f"{name} must be a number >= 0, got {value!r}")
        if not (isinstance(gamma, int | float) and 0 < gamma <= 1):
            raise ValueError(f"gamma must be in (0, 1], got {gamma!r}")
        gym.utils.RecordConstructorArgs.__init__(
            self,
            potential=float(potential),
            correction_penalty=float(correction_penalty),
            gamma=float(gamma),
        )
        gym.Wrapper.__init__(self, env)
        self.potential = float(potential)
        self.correction_penalty = float(correction_penalty)
        self.gamma = float(gamma)
        self._phi = 0.0

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self._phi = -float(info["distance_to_goal"])
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        shaped = float(reward)
        if self.potential:
            phi = 0.0 if terminated else -float(info["distance_to_goal"])
            shaped += self.potential * (self.gamma * phi - self._phi)
            self._phi = phi
        if self.correction_penalty:
            n = max(int(info.get("n_inner_steps", 1)), 1)
            shaped -= self.correction_penalty * float(info.get("correction_norm_sum", 0.0)) / n
        info = {**info, "reward_env": float(reward), "reward_shaping": shaped - float(reward)}
        return obs, shaped, terminated, truncated, info
