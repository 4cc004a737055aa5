"""The environment's compiled per-step arithmetic (envs._kernels) against oracles: numpy forms of
the same formulas (bit for bit: the same operations in the same order) and MuJoCo's own
``mj_jac``/``mj_jacSite``."""

from __future__ import annotations

import sys

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import envs
from envs._kernels import kernels


def _env(scenario="paper_obstacle"):
    env = gym.make("CollabUR10e-v0", scenario=scenario)
    env.reset(seed=0)
    return env.unwrapped


def _random_state(u, rng):
    """Random joint positions and velocities and an obstacle near the arm (some points inside a
    capsule, on a segment's end, far away); the kinematics and the CoM quantities of it."""
    m, d = u.model, u.data
    d.qpos[:] = rng.uniform(-np.pi, np.pi, 6)
    d.qvel[:] = rng.uniform(-3, 3, 6)
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    geom = rng.choice(u._geoms)
    u._obs_pos[:] = d.geom_xpos[geom] + rng.normal(0.0, rng.choice([0.01, 0.2, 2.0]), 3)
    u._goal[:] = rng.uniform(-1, 1, 3)


def closest_points_oracle(C, A, half, radii, o):
    """The points ``P`` (r, 3) of the segments (centres ``C``, unit axes ``A``, half lengths
    ``half``) closest to ``o``, their distances ``||P - o|| - radii`` and the smallest one (NaN
    if any is): numpy, the operations of ``envs._kernels.update_state`` in its order."""
    ones3 = np.ones(3)
    s = np.multiply(o - C, A) @ ones3  # the projection on the axis, clipped to the segment
    s = np.maximum(np.minimum(s, half), -half)
    P = A * s[:, None] + C
    E = P - o
    d = np.sqrt((E * E) @ ones3) - radii
    dl = d.tolist()
    return P, d, (np.nan if np.isnan(sum(dl)) else min(dl))


def test_observation_and_closest_points_equal_the_numpy_oracle_bit_for_bit():
    u = _env()
    d = u.data
    rng = np.random.default_rng(0)
    g = u._gslice
    for _ in range(300):
        _random_state(u, rng)
        rest = rng.normal(size=9)
        u._obsbuf[21:] = rest  # obstacle velocity, wrench: not written by the update
        u._obsbuf[:21] = u._P_r[:] = u._dists_r[:] = -7.0
        u._update_state()
        P, dist, d_min = closest_points_oracle(
            d.geom_xpos[g], d.geom_xmat[g, 2::3], u._half_r, u._radii_r, u._obs_pos
        )
        p = d.site_xpos[u._tcp]
        obs = np.concatenate([d.qpos, d.qvel, p, u._goal - p, u._obs_pos - p, rest])
        assert u._obsbuf.tobytes() == obs.tobytes()
        assert u._P_r.tobytes() == P.tobytes() and u._dists_r.tobytes() == dist.tobytes()
        assert type(u._obstacle_distance) is float
        assert np.float64(u._obstacle_distance).tobytes() == np.float64(d_min).tobytes()


def test_a_nan_obstacle_gives_a_nan_distance():
    u = _env()
    u._obs_pos[:] = [np.nan, 0.0, 0.0]
    u._update_state()
    assert np.isnan(u._obstacle_distance)


def test_jacobians_equal_mujocos_bit_for_bit():
    u = _env()
    m, d = u.model, u.data
    rng = np.random.default_rng(1)
    for _ in range(300):
        _random_state(u, rng)
        u._update_state()
        u._J_valid = False
        u._J[:] = u._points[:] = u._pjac[:] = -7.0
        s = u.robot_state()
        J = np.zeros((6, 6))
        mujoco.mj_jacSite(m, d, J[:3], J[3:], u._tcp)
        assert s.J.tobytes() == J.tobytes()
        assert s.points.tobytes() == u._P_r[u._rows].tobytes()
        assert s.point_jacobians[0].tobytes() == J[:3].tobytes()
        for i in range(1, len(s.points)):
            jacp = np.zeros((3, 6))
            mujoco.mj_jac(m, d, jacp, None, s.points[i], u._geom_bodies[i])
            assert s.point_jacobians[i].tobytes() == jacp.tobytes()


def test_table_points_are_the_lowest_ends_with_mujocos_jacobians_bit_for_bit():
    env = gym.make("CollabUR10e-v0")
    env.reset(seed=3)
    u = env.unwrapped
    m, d = u.model, u.data
    rng = np.random.default_rng(7)
    for k in range(200):
        env.step(rng.uniform(-1, 1, 6).astype(np.float32))
        if k % 10:
            continue
        s = u.robot_state(table_points=True)
        for i, g in enumerate(u._table_geoms):
            half, r = m.geom_size[g, 1], m.geom_size[g, 0]
            sign = -half if d.geom_xmat[g, 8] >= 0.0 else half  # towards the lower end
            end = d.geom_xmat[g, 2::3] * sign + d.geom_xpos[g]
            jacp = np.zeros((3, 6))
            mujoco.mj_jac(m, d, jacp, None, end, m.geom_bodyid[g])
            assert s.table_points[i].tobytes() == (end - [0.0, 0.0, r]).tobytes()
            assert s.table_point_jacobians[i].tobytes() == jacp.tobytes()


def test_setpoint_clamp_is_np_clip_and_inertial_wrench_is_newton_euler():
    rng = np.random.default_rng(4)
    k = kernels()
    for _ in range(300):
        q, margin = rng.normal(0, 2, 6), rng.uniform(0.0, 0.5, 6)
        act = q + rng.normal(0, 0.5, 6)
        want = np.clip(act, q - margin, q + margin)
        k.clamp_setpoints(q, act, margin)
        assert act.tobytes() == want.tobytes()
        acc, g, com, tcp = (
            rng.normal(0, 5, 6),
            rng.normal(0, 10, 3),
            rng.normal(0, 1, 3),
            rng.normal(0, 1, 3),
        )
        omega, inertia = rng.normal(0, 3, 3), rng.uniform(1e-5, 1e-3, 3)
        R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        w = rng.normal(0, 50, 6)
        w0 = w.copy()
        k.add_inertial_wrench(acc, 1.3, g, com, tcp, omega, R.ravel(), inertia, w)
        f = 1.3 * (acc[3:] + g)
        Iw = R @ np.diag(inertia) @ R.T  # the inertia in the world frame
        tau = np.cross(com - tcp, f) + Iw @ acc[:3] + np.cross(omega, Iw @ omega)
        assert np.allclose(w, w0 + np.concatenate([f, tau]), rtol=1e-12, atol=1e-12)


def test_robot_state_fields_are_the_buffers_they_name():
    """robot_state() builds the record positionally: each field holds its own buffer."""
    u = _env()
    s = u.robot_state(table_points=True)
    assert s.t == u.data.time and s.dt == u.dt and s.obstacle_radius == u.obstacle_radius
    assert s.table_height == u.table_height
    for name, buf in [
        ("q", u._q),
        ("qd", u._qd),
        ("p", u._p),
        ("J", u._J),
        ("points", u._points),
        ("point_jacobians", u._pjac),
        ("point_radii", u._radii),
        ("obstacle_pos", u._obs_pos),
        ("obstacle_vel", u._obs_vel),
        ("goal_pos", u._goal),
        ("wrench", u._wrench),
        ("table_points", u._tpoints),
        ("table_point_jacobians", u._tjac),
    ]:
        assert getattr(s, name) is buf, name


def test_kernels_are_compiled_once_and_named():
    k = kernels()
    assert kernels() is k and isinstance(k, envs._kernels.Kernels)
    assert all(hasattr(f, "signatures") and len(f.signatures) == 1 for f in k)


def test_without_numba_the_kernels_raise_an_import_error_naming_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "numba", None)  # `import numba` now fails
    with pytest.raises(ImportError, match="the environment needs numba"):
        envs._kernels.kernels.__wrapped__()  # the uncached body of kernels()
