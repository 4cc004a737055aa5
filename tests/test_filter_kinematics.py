"""A small UR10e DH model for the filter's tests, and the finite-difference checks of its Jacobians.

The other ``test_filter_*`` modules import :func:`ur10e_state` from here to build realistic state
records without the simulator: TCP = flange (DH frame 6); one capsule per link between consecutive
DH frame origins; the robot points of the record are the capsules' closest points to the obstacle
centre, with translational Jacobians of points fixed to their link.
"""

from __future__ import annotations

import numpy as np
import pytest

from envs.kinematics import dh_transforms
from filters import RobotState

LINK_RADIUS = 0.06
DT = 0.002


def frames(q: np.ndarray) -> list[np.ndarray]:
    """Homogeneous transforms T_0 .. T_6 of the DH frames (T_0 = identity: base)."""
    T = np.eye(4)
    out = [T.copy()]
    for Ti in dh_transforms(q):  # UR10e DH (DESIGN.md section 3)
        T = T @ Ti
        out.append(T.copy())
    return out


def point_jacobian(Ts: list[np.ndarray], c: np.ndarray, link: int) -> np.ndarray:
    """(3, 6) translational Jacobian of a point ``c`` fixed to link ``link`` (1..6)."""
    Jp = np.zeros((3, 6))
    for j in range(link):
        z = Ts[j][:3, 2]
        o = Ts[j][:3, 3]
        Jp[:, j] = np.cross(z, c - o)
    return Jp


def tcp_jacobian(Ts: list[np.ndarray]) -> np.ndarray:
    """(6, 6) geometric Jacobian of the flange, rows [linear; angular]."""
    p = Ts[6][:3, 3]
    J = np.zeros((6, 6))
    J[:3] = point_jacobian(Ts, p, 6)
    for j in range(6):
        J[3:, j] = Ts[j][:3, 2]
    return J


def closest_on_segment(a: np.ndarray, b: np.ndarray, x: np.ndarray) -> np.ndarray:
    ab = b - a
    L2 = ab @ ab
    s = 0.0 if L2 < 1e-12 else float(np.clip((x - a) @ ab / L2, 0.0, 1.0))
    return a + s * ab


def robot_points(q: np.ndarray, obstacle_pos: np.ndarray):
    """(points (k, 3), point_jacobians (k, 3, 6), point_radii (k,)) as in the state record."""
    Ts = frames(q)
    pts = [Ts[6][:3, 3]]
    jacs = [point_jacobian(Ts, pts[0], 6)]
    radii = [0.0]
    for link in (2, 3, 4, 5, 6):  # link 1's capsule (base column) does not move with q in space
        a, b = Ts[link - 1][:3, 3], Ts[link][:3, 3]
        c = closest_on_segment(a, b, obstacle_pos)
        pts.append(c)
        jacs.append(point_jacobian(Ts, c, link))
        radii.append(LINK_RADIUS)
    return np.array(pts), np.array(jacs), np.array(radii)


def ur10e_state(
    q,
    obstacle_pos=(1.5, 1.5, 1.5),
    obstacle_vel=(0.0, 0.0, 0.0),
    wrench=(0.0,) * 6,
    goal_pos=(0.5, 0.5, 0.5),
    t=0.0,
    qd=None,
    obstacle_radius=0.05,
) -> RobotState:
    q = np.asarray(q, dtype=float)
    obstacle_pos = np.asarray(obstacle_pos, dtype=float)
    Ts = frames(q)
    pts, jacs, radii = robot_points(q, obstacle_pos)
    return RobotState(
        t=float(t),
        dt=DT,
        q=q.copy(),
        qd=np.zeros(6) if qd is None else np.asarray(qd, float),
        p=Ts[6][:3, 3].copy(),
        J=tcp_jacobian(Ts),
        points=pts,
        point_jacobians=jacs,
        point_radii=radii,
        obstacle_pos=obstacle_pos,
        obstacle_vel=np.asarray(obstacle_vel, float),
        obstacle_radius=float(obstacle_radius),
        goal_pos=np.asarray(goal_pos, float),
        wrench=np.asarray(wrench, dtype=float),
    )


Q_HOME = np.array([0.0, -1.2, 1.5, -1.9, -1.57, 0.0])


def _rot_log(R: np.ndarray) -> np.ndarray:
    """Axis-angle vector of a small rotation."""
    return 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])


@pytest.mark.parametrize("seed", range(5))
def test_tcp_jacobian_matches_finite_differences(seed):
    rng = np.random.default_rng(seed)
    q = Q_HOME + rng.uniform(-1.0, 1.0, 6)
    Ts = frames(q)
    J = tcp_jacobian(Ts)
    h = 1e-6
    for j in range(6):
        dq = np.zeros(6)
        dq[j] = h
        Tp, Tm = frames(q + dq)[6], frames(q - dq)[6]
        lin = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
        ang = _rot_log(Tp[:3, :3] @ Tm[:3, :3].T) / (2 * h)
        np.testing.assert_allclose(J[:3, j], lin, atol=1e-7)
        np.testing.assert_allclose(J[3:, j], ang, atol=1e-7)


@pytest.mark.parametrize("seed", range(5))
def test_point_jacobians_match_finite_differences_of_fixed_points(seed):
    """A point fixed to its link: its position in the link frame is constant."""
    rng = np.random.default_rng(seed)
    q = Q_HOME + rng.uniform(-1.0, 1.0, 6)
    obs = rng.uniform(-1.0, 1.0, 3)
    Ts = frames(q)
    pts, jacs, _ = robot_points(q, obs)
    links = [6, 2, 3, 4, 5, 6]
    h = 1e-6
    for c, Jc, link in zip(pts, jacs, links, strict=True):
        local = np.linalg.solve(Ts[link], np.append(c, 1.0))
        num = np.zeros((3, 6))
        for j in range(6):
            dq = np.zeros(6)
            dq[j] = h
            plus, minus = frames(q + dq)[link] @ local, frames(q - dq)[link] @ local
            num[:, j] = (plus[:3] - minus[:3]) / (2 * h)
        np.testing.assert_allclose(Jc, num, atol=1e-7)


def test_zero_pose_is_stretched_horizontally():
    """DESIGN.md: with all joints at zero the arm is stretched horizontally."""
    p = frames(np.zeros(6))[6][:3, 3]
    assert abs(p[0]) == pytest.approx(0.6127 + 0.57155, abs=1e-9)
    np.testing.assert_allclose(p[2], 0.1807 - 0.11985, atol=1e-9)


def cartesian_state(
    x,
    obstacle_pos=(5.0, 5.0, 5.0),
    obstacle_vel=(0.0, 0.0, 0.0),
    wrench=(0.0,) * 6,
    goal_pos=(0.0, 0.0, 0.0),
    t=0.0,
) -> RobotState:
    """A 6-DOF Cartesian robot (J = I, ``q`` = [position; small rotation]): the simplest record,
    where joint and task velocities coincide. Joint limits must be set wide for it."""
    x = np.asarray(x, dtype=float)
    J = np.eye(6)
    return RobotState(
        t=float(t),
        dt=DT,
        q=x.copy(),
        qd=np.zeros(6),
        p=x[:3].copy(),
        J=J,
        points=x[None, :3].copy(),
        point_jacobians=J[None, :3].copy(),
        point_radii=np.zeros(1),
        obstacle_pos=np.asarray(obstacle_pos, float),
        obstacle_vel=np.asarray(obstacle_vel, float),
        obstacle_radius=0.05,
        goal_pos=np.asarray(goal_pos, float),
        wrench=np.asarray(wrench, dtype=float),
    )


#: joint limits wide enough for the Cartesian robot never to meet them
WIDE = {"q_min": (-100.0,) * 6, "q_max": (100.0,) * 6}
