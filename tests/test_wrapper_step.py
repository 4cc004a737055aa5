"""The wrapper's step: its inline action checks raise what _validate says, and the info it
copies from the filter's report equals the report's fields (read from its __dict__)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401 - registers CollabUR10e-v0
from filters import TankCBFSafetyFilter

REPORT_KEYS = {
    "slack": "slack",
    "qp_status": "qp_status",
    "qp_fallback": "fallback",
    "qp_failures": "n_qp_failures",
    "q_dot_nominal": "q_dot_nominal",
    "q_dot_ref": "q_dot_ref",
    "correction_norm": "correction_norm",
    "intervened": "intervened",
    "passivity_active": "passivity_active",
    "wrench_dropout": "wrench_dropout",
    "wrench_stale": "wrench_stale",
    "wrench_overload": "wrench_overload",
    "solve_time_s": "solve_time_s",
    "step_time_s": "step_time_s",
}


@pytest.mark.parametrize("action", [[[0.1, 0.2], [0.3]], object(), [0.0] * 7])
def test_bad_actions_raise_as_validate_says(action):
    env = TankCBFSafetyFilter(gym.make("CollabUR10e-v0"))
    env.reset(seed=0)
    with pytest.raises(ValueError) as expected:
        env._validate(action)
    with pytest.raises(ValueError) as got:
        env.step(action)
    assert str(got.value) == str(expected.value)


def test_info_equals_the_report_fields():
    env = TankCBFSafetyFilter(gym.make("CollabUR10e-v0"), timing=True)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for k in range(40):
        a = rng.uniform(-1.5, 1.5, 6)
        _, _, _, _, info = env.step(a.astype(np.float32) if k % 2 else a)
        report = env.filter.last_report
        for key, field in REPORT_KEYS.items():
            assert info[key] is getattr(report, field), key
        assert info["action_clipped"] == bool(np.abs(a).max() > 1.0)
