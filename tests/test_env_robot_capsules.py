"""The record's robot capsules (the filter's rows with the person read them): their segment end
points, radii and end-point Jacobians against MuJoCo's own geometry and ``mj_jac``, and None in
a scenario without a person."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import envs
from envs.collab_ur10e import POINT_GEOMS


@pytest.mark.parametrize("seed", range(3))
def test_robot_capsules_and_jacobians_are_mujocos(seed):
    env = gym.make("CollabUR10e-v0", scenario="human_collab")
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(20):
        env.step(rng.uniform(-1, 1, 6).astype(np.float32))
    u = env.unwrapped
    s = u.robot_state()
    m, d = u.model, u.data
    assert s.robot_capsules.shape == (len(POINT_GEOMS), 2, 3)
    assert s.robot_capsule_jacobians.shape == (len(POINT_GEOMS), 2, 3, 6)
    jacp = np.zeros((3, m.nv))
    for i, name in enumerate(POINT_GEOMS):
        g = m.geom(name).id
        radius, half = m.geom_size[g, 0], m.geom_size[g, 1]
        axis = d.geom_xmat[g].reshape(3, 3)[:, 2]
        assert s.robot_capsule_radii[i] == radius
        for e, sign in enumerate((-1.0, 1.0)):
            end = d.geom_xpos[g] + sign * half * axis
            np.testing.assert_allclose(s.robot_capsules[i, e], end, rtol=0, atol=1e-12)
            mujoco.mj_jac(m, d, jacp, None, end, m.geom_bodyid[g])
            np.testing.assert_allclose(s.robot_capsule_jacobians[i, e], jacp[:, :6], atol=1e-12)
    env.close()


def test_no_robot_capsules_without_a_person():
    env = gym.make("CollabUR10e-v0")
    env.reset(seed=0)
    s = env.unwrapped.robot_state()
    assert s.robot_capsules is None and s.robot_capsule_jacobians is None
    assert s.human_capsules.shape == (0, 2, 3)
    assert envs.RobotState is type(s)
    env.close()
