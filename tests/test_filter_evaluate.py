"""SafetyFilter.evaluate's compiled path (one call of _kernels._barrier_minima) gives the values
of its Python path (core._evaluate_scalar) bit for bit, and leaves the cases it does not take to
the Python paths."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401
from filters import TankCBFSafetyFilter
from filters.core import _evaluate_scalar


def _canon(x):
    if isinstance(x, dict):
        return tuple((k, _canon(v)) for k, v in x.items())
    if isinstance(x, tuple):
        return tuple(_canon(v) for v in x)
    return (type(x).__name__, np.asarray(x).tobytes())


def _scalar(f, state):
    """The Python reference of the compiled path."""
    obstacle, jl = f.barriers["obstacle"], f.barriers["joint_limits"]
    return _evaluate_scalar(f.config, obstacle, jl, state, f._h_goal(state), f.tank.energy)


@pytest.mark.parametrize("scenario", ["default", "paper_obstacle", "paper_passivity"])
def test_compiled_evaluate_is_the_python_one_bit_for_bit(scenario):
    env = TankCBFSafetyFilter(gym.make("CollabUR10e-v0", scenario=scenario))
    env.reset(seed=1)
    rng = np.random.default_rng(1)
    for k in range(400):
        env.step(rng.uniform(-1, 1, 6))
        state = env.unwrapped.robot_state().copy()
        if k % 4 == 0:  # off the trajectory: the obstacle anywhere, joints near or past limits
            state.obstacle_pos[:] = state.points[rng.integers(len(state.points))] + rng.normal(
                0.0, rng.choice([0.01, 0.3, 3.0]), 3
            )
            state.q[:] = rng.uniform(-7.0, 7.0, 6)
        ref = _scalar(env.filter, state)
        assert ref is not None and _canon(env.filter.evaluate(state)) == _canon(ref)


def test_evaluate_off_the_compiled_path():
    env = TankCBFSafetyFilter(gym.make("CollabUR10e-v0"))
    env.reset(seed=0)
    state = env.unwrapped.robot_state().copy()
    state.obstacle_pos[:] = [math.nan, 0.0, 0.0]
    assert _scalar(env.filter, state) is None  # not finite: the numpy path propagates NaN
    assert math.isnan(env.filter.evaluate(state)[3])
    state = env.unwrapped.robot_state().copy()
    ref = env.filter.evaluate(state)
    state.points = np.asfortranarray(np.repeat(state.points, 2, axis=0))[::2]  # not C-contiguous
    assert _canon(env.filter.evaluate(state)) == _canon(_scalar(env.filter, state)) == _canon(ref)
