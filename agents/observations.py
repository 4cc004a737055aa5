"""What the policy observes: a task-space selection of the env's observation, and the filter's
state (the tank energy and the last correction).

``TaskSpaceObservation(env)`` keeps only the entries a TCP-velocity policy needs
(``TASK_OBS_KEYS`` of ``envs.OBS_SLICES``: TCP position, goal and obstacle relative to it,
obstacle velocity, F/T wrench; 18 numbers), dropping the joint positions and velocities, which
such a policy does not act on: fewer inputs to learn to ignore.

``FilterFeedbackObservation(env)`` sits at the policy's rate (outside ``agents.ActionRepeat``)
and appends two numbers to the observation:

=====  ==========================================================================  ========
index  value                                                                       unit
=====  ==========================================================================  ========
-2     the tank energy after the last inner step (``tank_energy_last``)             J
-1     the mean over the last policy step of ``||q_dot_safe - q_dot_nominal||``     rad/s
=====  ==========================================================================  ========

So a policy can see how much energy the operator's interaction has left and how hard the
filter is holding it back. Without the filter both are 0 (the same observation space, so an
agent trained without the filter can be deployed with it, and the other way round).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

__all__ = ["TASK_OBS_KEYS", "FilterFeedbackObservation", "TaskSpaceObservation"]

#: the slices of ``envs.OBS_SLICES`` that ``TaskSpaceObservation`` keeps, in this order
TASK_OBS_KEYS = ("p", "goal_rel", "obstacle_rel", "obstacle_vel", "wrench")

#: bounds of the two appended entries: tank energy [J], correction norm [rad/s]
FEEDBACK_HIGH = np.array([1e3, 20.0])


class FilterFeedbackObservation(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Append the tank energy and the filter's mean correction to a flat Box observation."""

    def __init__(self, env: gym.Env) -> None:
        space = env.observation_space
        if not (isinstance(space, gym.spaces.Box) and len(space.shape) == 1):
            raise ValueError(f"expected a flat Box observation space, got {space}")
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)
        self.observation_space = gym.spaces.Box(
            np.concatenate([space.low, -FEEDBACK_HIGH]).astype(space.dtype),
            np.concatenate([space.high, FEEDBACK_HIGH]).astype(space.dtype),
            dtype=space.dtype,
        )

    def _extend(self, obs: np.ndarray, tank: float, correction: float) -> np.ndarray:
        extra = np.clip([tank, correction], -FEEDBACK_HIGH, FEEDBACK_HIGH)
        return np.concatenate([obs, extra]).astype(self.observation_space.dtype)

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        return self._extend(obs, float(info.get("tank_energy", 0.0)), 0.0), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        tank = float(info.get("tank_energy_last", info.get("tank_energy", 0.0)))
        n = max(int(info.get("n_inner_steps", 1)), 1)
        correction = float(info.get("correction_norm_sum", 0.0)) / n
        return self._extend(obs, tank, correction), reward, terminated, truncated, info


class TaskSpaceObservation(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Keep the task-space entries of the collaboration env's observation (``TASK_OBS_KEYS``)."""

    def __init__(self, env: gym.Env) -> None:
        from envs import OBS_SLICES

        space = env.observation_space
        if not (isinstance(space, gym.spaces.Box) and space.shape == (30,)):
            raise ValueError(f"expected the env's (30,) Box observation, got {space}")
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.ObservationWrapper.__init__(self, env)
        self.index = np.concatenate([np.arange(30)[OBS_SLICES[k]] for k in TASK_OBS_KEYS])  # (18,)
        self.observation_space = gym.spaces.Box(
            space.low[self.index], space.high[self.index], dtype=space.dtype
        )

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return observation[self.index]
