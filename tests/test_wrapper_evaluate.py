"""The wrapper's cheaper evaluation of the new state (TankCBFSafetyFilter._evaluate) gives
SafetyFilter.evaluate's values bit for bit, and falls back to it off the common case."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401
import filters.wrapper as fw
from filters import TankCBFSafetyFilter

pytestmark = pytest.mark.skipif(not fw._compiled_minima(), reason="numba not installed")


def _canon(x):
    if isinstance(x, dict):
        return tuple((k, _canon(v)) for k, v in x.items())
    if isinstance(x, tuple):
        return tuple(_canon(v) for v in x)
    return (type(x).__name__, np.asarray(x).tobytes())


@pytest.mark.parametrize("scenario", ["default", "paper_obstacle", "paper_passivity"])
def test_evaluate_fast_path_is_the_filters_bit_for_bit(scenario):
    env = TankCBFSafetyFilter(gym.make("CollabUR10e-v0", scenario=scenario))
    env.reset(seed=1)
    rng = np.random.default_rng(1)
    for k in range(400):
        env.step(rng.uniform(-1, 1, 6))
        state = env.unwrapped.robot_state().copy()
        if k % 4 == 0:  # off the trajectory: the obstacle anywhere, joints near or past limits
            state.obstacle_pos[:] = state.points[rng.integers(len(state.points))] + rng.normal(
                0.0, rng.choice([0.01, 0.3, 3.0]), 3)
            state.q[:] = rng.uniform(-7.0, 7.0, 6)
        assert _canon(env._evaluate(state)) == _canon(env.filter.evaluate(state))


def test_evaluate_falls_back_on_nan_and_other_layouts():
    env = TankCBFSafetyFilter(gym.make("CollabUR10e-v0"))
    env.reset(seed=0)
    state = env.unwrapped.robot_state().copy()
    state.obstacle_pos[:] = [math.nan, 0.0, 0.0]
    got, ref = env._evaluate(state), env.filter.evaluate(state)
    assert math.isnan(got[3]) and _canon(got) == _canon(ref)
    state = env.unwrapped.robot_state().copy()
    state.points = np.asfortranarray(np.repeat(state.points, 2, axis=0))[::2]  # not C-contiguous
    assert _canon(env._evaluate(state)) == _canon(env.filter.evaluate(state))
