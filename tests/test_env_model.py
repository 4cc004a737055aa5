"""The UR10e model: DH kinematics, names and limits, the servos, the F/T sensor, the table."""

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import envs
from envs import kinematics as kin
from envs.scenarios import Q_START, Scenario
from envs.trajectories import Static


def _model():
    m = mujoco.MjModel.from_xml_path(envs.DEFAULT_XML)
    return m, mujoco.MjData(m)


def _held_env(**kw):
    """An env with no operator and the obstacle parked: only what the test applies acts."""
    sc = Scenario("test", Q_START.copy(), np.array([0.7, 0.2, 0.4]), Static([2.0, 2.0, 1.0]))
    env = gym.make("CollabUR10e-v0", scenario=sc, **kw)
    env.reset(seed=0)
    return env, env.unwrapped


def test_flange_pose_equals_dh_forward_kinematics():
    m, d = _model()
    base, flange = m.site("base").id, m.site("flange").id
    rng = np.random.default_rng(0)
    for _ in range(300):
        q = rng.uniform(kin.Q_MIN, kin.Q_MAX)
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        T = kin.dh_fk(q)
        # base site = DH frame 0 = world frame
        assert np.allclose(d.site_xpos[base], 0.0)
        assert np.allclose(d.site_xmat[base], np.eye(3).ravel())
        assert np.linalg.norm(d.site_xpos[flange] - T[:3, 3]) <= 1e-4  # <= 0.1 mm
        assert np.abs(d.site_xmat[flange].reshape(3, 3) - T[:3, :3]).max() <= 1e-6
        assert np.linalg.norm(d.site_xpos[m.site("tcp").id] - kin.tcp_fk(q)) <= 1e-4


def test_zero_pose_is_stretched_horizontally():
    T = kin.dh_fk(np.zeros(6))
    # flange at the reach of the arm along -x, at the shoulder height (a real UR10e's zero pose)
    assert T[0, 3] == pytest.approx(-(0.6127 + 0.57155), abs=1e-9)
    assert T[2, 3] == pytest.approx(0.1807 - 0.11985, abs=1e-9)


def test_joint_names_limits_and_masses_are_the_ur10e_data():
    m, _ = _model()
    for i, name in enumerate(kin.JOINT_NAMES):
        j = m.joint(name)
        assert j.type[0] == mujoco.mjtJoint.mjJNT_HINGE and j.qposadr[0] == i
        assert np.allclose(m.jnt_range[j.id], [kin.Q_MIN[i], kin.Q_MAX[i]])
        act = m.actuator(i)
        assert act.trnid[0] == j.id
        assert np.allclose(m.actuator_forcerange[i], [-kin.TAU_MAX[i], kin.TAU_MAX[i]])
        assert np.allclose(m.actuator_ctrlrange[i], [-kin.QD_MAX[i], kin.QD_MAX[i]])
    assert np.allclose(kin.QD_MAX, np.deg2rad([120, 120, 180, 180, 180, 180]))
    assert np.allclose(kin.TAU_MAX, [330, 330, 150, 56, 56, 56])
    assert kin.Q_MAX[2] == pytest.approx(np.pi)  # the elbow's usable range
    links = [
        "shoulder_link",
        "upper_arm_link",
        "forearm_link",
        "wrist_1_link",
        "wrist_2_link",
        "wrist_3_link",
    ]
    assert np.allclose([m.body(b).mass[0] for b in links], kin.LINK_MASSES)
    for b in ("goal", "obstacle", "hand"):
        assert m.body(b).mocapid[0] >= 0
    # the F/T sensor: force and torque on a site of the tool, whose parent is the last link
    f, t = m.sensor("ft_force"), m.sensor("ft_torque")
    assert f.type[0] == mujoco.mjtSensor.mjSENS_FORCE
    assert t.type[0] == mujoco.mjtSensor.mjSENS_TORQUE
    site = m.site(int(f.objid[0]))
    assert m.body(int(site.bodyid[0])).name == "tool"
    assert m.body(int(m.body("tool").parentid[0])).name == "wrist_3_link"
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert m.opt.timestep == pytest.approx(0.002)
    assert all(m.body_gravcomp[m.body(b).id] == 1.0 for b in links + ["tool"])
    # obstacle, hand and goal never collide
    for g in ("obstacle_geom", "hand_geom", "goal_geom"):
        assert m.geom(g).contype[0] == 0 and m.geom(g).conaffinity[0] == 0


@pytest.mark.parametrize("q", [Q_START, np.zeros(6), np.array([0.5, -1.0, 1.2, -0.4, 1.0, 0.3])])
def test_zero_command_holds_pose(q):
    sc = Scenario("hold", np.asarray(q, dtype=float), np.array([0.7, 0.2, 0.4]), Static([2, 2, 1]))
    env = gym.make("CollabUR10e-v0", scenario=sc)
    env.reset(seed=0)
    u = env.unwrapped
    fl = u.model.site("flange").id
    p0 = u.data.site_xpos[fl].copy()
    for _ in range(2500):  # 5 s
        env.step(np.zeros(6, dtype=np.float32))
    mujoco.mj_kinematics(u.model, u.data)
    assert np.linalg.norm(u.data.site_xpos[fl] - p0) < 1e-3


def test_velocity_servo_tracks_the_command():
    env, u = _held_env()
    a = np.array([0.3, -0.3, 0.3, 0.5, -0.5, 0.5], dtype=np.float32)
    for _ in range(100):  # 0.2 s
        env.step(a)
    assert np.allclose(u.data.qvel, a * u.qd_max, rtol=0.01, atol=1e-3)


def test_zero_command_holds_the_pose_against_an_operator_pull():
    # What the filter relies on: a commanded 0 is what happens. A pure velocity servo (kv) drifts
    # at F / kv under a steady pull (about 0.4 rad/s on the wrists at 47 N); the integral term
    # holds the pose, the joints yielding F / kp (sub-millimetre at the TCP).
    env, u = _held_env()
    d = u.data
    tcp, tool = u.model.site("tcp").id, u.model.body("tool").id
    p0 = d.site_xpos[tcp].copy()
    F = np.array([30.0, -30.0, 20.0])  # 47 N at the TCP
    for _ in range(1000):  # 2 s
        d.xfrc_applied[tool, :3] = F
        d.xfrc_applied[tool, 3:] = np.cross(d.site_xpos[tcp] - d.xipos[tool], F)
        env.step(np.zeros(6, dtype=np.float32))
    assert np.linalg.norm(d.site_xpos[tcp] - p0) < 2e-3  # [m]
    assert np.abs(d.qvel).max() < 1e-6  # at rest: no drift


def test_integral_servo_does_not_wind_up():
    # a joint held back while commanded to move: the setpoint stays within tau_max / kp of it,
    # so on release the joint does not lurch to where the setpoint would have run away to
    env, u = _held_env()
    d = u.data
    margin = u.model.actuator_forcerange[6:, 1] / u.model.actuator_gainprm[6:, 0]
    assert np.allclose(margin, kin.TAU_MAX / u.model.actuator_gainprm[6:, 0])
    a = np.zeros(6, dtype=np.float32)
    a[3] = 1.0  # wrist 1 at full speed, against a torque beyond its limit
    q_held = d.qpos[3]
    for _ in range(500):
        d.qfrc_applied[3] = -2.0 * kin.TAU_MAX[3]
        env.step(a)
        assert abs(d.act[3] - d.qpos[3]) <= margin[3] + 1e-12
    assert d.qpos[3] < q_held + 0.05  # held back (it would have moved 3.1 rad)
    d.qfrc_applied[:] = 0.0
    q_release = d.qpos[3]
    for _ in range(500):
        env.step(np.zeros(6, dtype=np.float32))
    assert abs(d.qpos[3] - q_release) <= 1.5 * margin[3]  # settles near where it was released
    assert np.allclose(d.act, d.qpos, atol=1e-3)


def test_ft_reads_a_known_force_and_torque_in_the_world_frame():
    env, u = _held_env()
    d = u.data
    F = np.array([12.0, -20.0, 7.0])  # [N] on the tool, at the TCP
    tau = np.array([0.5, -0.3, 0.2])  # [N m] pure torque
    tcp, tool = u.model.site("tcp").id, u.model.body("tool").id
    for _ in range(300):  # the servos yield a little: re-apply at the TCP every step
        d.xfrc_applied[tool, :3] = F
        d.xfrc_applied[tool, 3:] = np.cross(d.site_xpos[tcp] - d.xipos[tool], F) + tau
        env.step(np.zeros(6, dtype=np.float32))
    w = u.robot_state().wrench
    assert np.allclose(w[:3], F, atol=1e-3)  # the sign: what the environment exerts on the tool
    assert np.allclose(w[3:], tau, atol=1e-3)  # torque about the TCP
    # the weight of the tool is removed: nothing applied, nothing read, in any pose
    d.xfrc_applied[:] = 0.0
    for _ in range(300):
        env.step(np.zeros(6, dtype=np.float32))
    assert np.allclose(u.robot_state().wrench, 0.0, atol=1e-6)


def test_ft_tool_inertia_removed_in_free_motion():
    # jerky random motion, nobody touching the tool: the reading is the tool's inertial wrench
    # unless it is compensated (the default), and then it is ~0, the torque too (a residual
    # torque would be power the filter's tank pays with nobody touching the tool)
    peaks = {}
    for comp in (True, False):
        env, u = _held_env(ft_compensate_inertia=comp)
        rng = np.random.default_rng(0)
        peak_f = peak_t = 0.0
        for k in range(1000):
            a = rng.uniform(-1, 1, 6) if (k // 50) % 2 == 0 else np.zeros(6)
            env.step(a.astype(np.float32))
            w = u.robot_state().wrench
            peak_f = max(peak_f, float(np.linalg.norm(w[:3])))
            peak_t = max(peak_t, float(np.linalg.norm(w[3:])))
        peaks[comp] = peak_f, peak_t
    assert peaks[False][0] > 5.0  # [N] m a of a 0.25 kg tool
    assert peaks[False][1] > 0.1  # [N m] its moment about the TCP and I alpha + omega x I omega
    assert peaks[True][0] < 1e-6 and peaks[True][1] < 1e-6, peaks[True]


def test_ft_tool_weight_removed_in_many_poses():
    rng = np.random.default_rng(1)
    for _ in range(5):
        q = Q_START + rng.uniform(-1.0, 1.0, 6)
        sc = Scenario("w", q, np.array([0.7, 0.2, 0.4]), Static([2, 2, 1]))
        env = gym.make("CollabUR10e-v0", scenario=sc)
        _, info = env.reset(seed=0)
        assert np.allclose(info["ee_force"], 0.0, atol=1e-9)


def test_table_contact_shows_on_the_sensor():
    env, u = _held_env()
    d = u.data
    target = np.array([0.6, 0.17, -0.05])  # below the table top (z = 0)
    fz = []
    for _ in range(1500):
        s = u.robot_state()
        Jp = s.J[:3]
        v = 2.0 * (target - s.p)
        qd = Jp.T @ np.linalg.solve(Jp @ Jp.T + 1e-4 * np.eye(3), v)
        env.step(np.clip(qd / u.qd_max, -1, 1).astype(np.float32))
        fz.append(u.robot_state().wrench[2])
    assert d.ncon > 0
    assert max(fz[-200:]) > 10.0  # the table pushes up on the tool [N]
    assert u.robot_state().p[2] > -0.01  # and the tool does not go through


def test_ft_bias_noise_and_dropout_show_in_the_reading():
    env, u = _held_env(ft_bias=[1, 2, 3, 0.1, 0.2, 0.3], ft_noise_std=(0.5, 0.05))
    ws = []
    for _ in range(400):
        _, _, _, _, info = env.step(np.zeros(6, dtype=np.float32))
        ws.append(info["ee_force"])
    ws = np.array(ws)
    assert np.allclose(ws.mean(0), [1, 2, 3, 0.1, 0.2, 0.3], atol=0.1)
    assert np.allclose(ws.std(0)[:3], 0.5, rtol=0.2) and np.allclose(ws.std(0)[3:], 0.05, rtol=0.2)
    env, u = _held_env(ft_dropout=1.0)
    obs, *_ = env.step(np.zeros(6, dtype=np.float32))
    assert np.all(np.isnan(u.robot_state().wrench))
    assert np.all(obs[envs.OBS_SLICES["wrench"]] == 0.0)
    with pytest.raises(ValueError, match="ft_dropout"):
        gym.make("CollabUR10e-v0", ft_dropout=2.0)
