"""The environment's compiled kernels (envs._kernels) give bit-identical values to the code they
replace: the numpy state update and MuJoCo's Jacobians."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import envs
import envs.collab_ur10e as ce

pytestmark = pytest.mark.skipif(
    envs._kernels.kernels() is None, reason="numba not installed: the numpy code runs"
)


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


def test_update_state_kernel_is_the_numpy_code_bit_for_bit():
    u = _env()
    rng = np.random.default_rng(0)
    for _ in range(300):
        _random_state(u, rng)
        u._obsbuf[21:] = rng.normal(size=9)  # obstacle velocity, wrench: not written here
        u._update_state_numpy()
        ref = (u._obsbuf.copy(), u._P_r.copy(), u._dists_r.copy(), u._obstacle_distance)
        u._obsbuf[:21] = u._P_r[:] = u._dists_r[:] = -7.0
        d_min = ce._KERNELS[0](*u._v_state_args)
        got = (u._obsbuf, u._P_r, u._dists_r, d_min)
        assert type(d_min) is float
        for x, y in zip(got, ref, strict=True):
            assert np.asarray(x).tobytes() == np.asarray(y).tobytes()


def test_update_state_kernel_propagates_nan_as_numpy():
    u = _env()
    u._obs_pos[:] = [np.nan, 0.0, 0.0]
    u._update_state_numpy()
    assert np.isnan(u._obstacle_distance)
    assert np.isnan(ce._KERNELS[0](*u._v_state_args))


def test_jacobian_kernel_is_mujocos_bit_for_bit():
    u = _env()
    m, d = u.model, u.data
    rng = np.random.default_rng(1)
    for _ in range(300):
        _random_state(u, rng)
        u._update_state()
        u._J[:] = u._points[:] = u._pjac[:] = -7.0
        ce._KERNELS[1](*u._v_jac_kargs)
        J = np.zeros((6, 6))
        mujoco.mj_jacSite(m, d, J[:3], J[3:], u._tcp)
        assert u._J.tobytes() == J.tobytes()
        assert u._points.tobytes() == u._P_r[u._rows].tobytes()
        assert u._pjac[0].tobytes() == J[:3].tobytes()
        for i in range(1, len(u._points)):
            jacp = np.zeros((3, 6))
            mujoco.mj_jac(m, d, jacp, None, u._points[i], u._geom_bodies[i])
            assert u._pjac[i].tobytes() == jacp.tobytes()


def test_numpy_path_gives_the_same_trajectory(monkeypatch):
    """Without numba (``_KERNELS`` None) the environment steps the same, bit for bit."""

    def run():
        env = gym.make("CollabUR10e-v0", scenario="paper_guided")
        obs, _ = env.reset(seed=3)
        out = [obs.tobytes()]
        for a in np.random.default_rng(3).uniform(-1.1, 1.1, (700, 6)):
            obs, r, *_ = env.step(a)
            s = env.unwrapped.robot_state()
            out.append(
                obs.tobytes()
                + np.float64(r).tobytes()
                + s.J.tobytes()
                + s.points.tobytes()
                + s.point_jacobians.tobytes()
            )
        return out

    fast = run()
    monkeypatch.setattr(ce, "_KERNELS", None)
    monkeypatch.setattr(envs._kernels, "kernels", lambda: None)  # a new env must not load them
    assert run() == fast
    assert ce._KERNELS is None


def test_clamp_and_inertial_kernels_are_their_python_bit_for_bit():
    rng = np.random.default_rng(4)
    clamp, inertial = envs._kernels.kernels()[2:4]
    for _ in range(300):
        q, margin = rng.normal(0, 2, 6), rng.uniform(0.0, 0.5, 6)
        act = q + rng.normal(0, 0.5, 6)
        act2 = act.copy()
        clamp(q, act, margin)
        envs._kernels.clamp_setpoints(q, act2, margin)
        assert act.tobytes() == act2.tobytes()
        assert np.all(np.abs(act - q) <= margin + 1e-12)
        acc, g, com, tcp = (
            rng.normal(0, 5, 6),
            rng.normal(0, 10, 3),
            rng.normal(0, 1, 3),
            rng.normal(0, 1, 3),
        )
        omega, inertia = rng.normal(0, 3, 3), rng.uniform(1e-5, 1e-3, 3)
        R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        w = rng.normal(0, 50, 6)
        w0, w2 = w.copy(), w.copy()
        inertial(acc, 1.3, g, com, tcp, omega, R.ravel(), inertia, w)
        envs._kernels.add_inertial_wrench(acc, 1.3, g, com, tcp, omega, R.ravel(), inertia, w2)
        assert w.tobytes() == w2.tobytes()
        f = 1.3 * (acc[3:] + g)
        Iw = R @ np.diag(inertia) @ R.T  # the inertia in the world frame
        tau = np.cross(com - tcp, f) + Iw @ acc[:3] + np.cross(omega, Iw @ omega)
        assert np.allclose(w, w0 + np.concatenate([f, tau]), rtol=1e-12, atol=1e-12)


def test_robot_state_fields_are_the_buffers_they_name():
    """robot_state() builds the record positionally: each field holds its own buffer."""
    u = _env()
    s = u.robot_state()
    assert s.t == u.data.time and s.dt == u.dt and s.obstacle_radius == u.obstacle_radius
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
    ]:
        assert getattr(s, name) is buf, name


def test_table_points_kernel_is_the_mj_jac_loop_bit_for_bit():
    env = gym.make("CollabUR10e-v0")
    env.reset(seed=3)
    u = env.unwrapped
    rng = np.random.default_rng(7)
    assert envs._kernels.kernels()[4] is not None
    for k in range(200):
        env.step(rng.uniform(-1, 1, 6).astype(np.float32))
        if k % 10:
            continue
        s = u.robot_state(table_points=True)  # the kernel's
        tp, tj = s.table_points.copy(), s.table_point_jacobians.copy()
        u._tpoints[:] = np.nan
        u._tjac[:] = np.nan
        u._update_table_points_numpy()
        assert tp.tobytes() == u._tpoints.tobytes() and tj.tobytes() == u._tjac.tobytes()
