"""UR10e kinematic and actuator data, and the standard Denavit-Hartenberg forward kinematics.

Universal Robots' published UR10e table (standard DH convention, metres and radians):
``T_{i-1,i} = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)`` with ``theta_i = q_i`` (no offsets), so a
joint vector read from a real UR10e gives the same flange pose. DH frame 0 is the site ``base`` of
``assets/ur10e.xml``, DH frame 6 the site ``flange``.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "DH_A",
    "DH_D",
    "DH_ALPHA",
    "JOINT_NAMES",
    "LINK_MASSES",
    "Q_MIN",
    "Q_MAX",
    "QD_MAX",
    "TAU_MAX",
    "dh_transforms",
    "dh_fk",
    "TOOL_LENGTH",
    "tcp_fk",
]

DH_A = np.array([0.0, -0.6127, -0.57155, 0.0, 0.0, 0.0])  # [m]
DH_D = np.array([0.1807, 0.0, 0.0, 0.17415, 0.11985, 0.11655])  # [m]
DH_ALPHA = np.array([np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0])  # [rad]

JOINT_NAMES = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
LINK_MASSES = np.array([7.369, 13.051, 3.989, 2.1, 1.98, 0.615])  # [kg]
# position range +-2 pi on every joint; the elbow's usable range is +-pi (the model's limit)
Q_MAX = np.array([2 * np.pi, 2 * np.pi, np.pi, 2 * np.pi, 2 * np.pi, 2 * np.pi])  # [rad]
Q_MIN = -Q_MAX  # [rad]
QD_MAX = np.deg2rad([120.0, 120.0, 180.0, 180.0, 180.0, 180.0])  # [rad/s]
TAU_MAX = np.array([330.0, 330.0, 150.0, 56.0, 56.0, 56.0])  # [N m]


def dh_transforms(q: np.ndarray) -> np.ndarray:
    """Link transforms ``T_{i-1,i}(q_i)``, shape (6, 4, 4), standard DH."""
    q = np.asarray(q, dtype=np.float64).reshape(6)
    ct, st = np.cos(q), np.sin(q)
    ca, sa = np.cos(DH_ALPHA), np.sin(DH_ALPHA)
    T = np.zeros((6, 4, 4))
    T[:, 0, 0] = ct
    T[:, 0, 1] = -st * ca
    T[:, 0, 2] = st * sa
    T[:, 0, 3] = DH_A * ct
    T[:, 1, 0] = st
    T[:, 1, 1] = ct * ca
    T[:, 1, 2] = -ct * sa
    T[:, 1, 3] = DH_A * st
    T[:, 2, 1] = sa
    T[:, 2, 2] = ca
    T[:, 2, 3] = DH_D
    T[:, 3, 3] = 1.0
    return T


def dh_fk(q: np.ndarray) -> np.ndarray:
    """Flange pose ``T_06(q)`` (4, 4) in DH frame 0 (the ``base`` site) [m]."""
    T = np.eye(4)
    for Ti in dh_transforms(q):
        T = T @ Ti
    return T


TOOL_LENGTH = 0.10  # [m] flange to TCP along the flange z axis (site `tcp` of the model)


def tcp_fk(q: np.ndarray) -> np.ndarray:
    """TCP position (3,) in the base frame [m]: the flange pose moved TOOL_LENGTH along its z."""
    T = dh_fk(q)
    return T[:3, 3] + TOOL_LENGTH * T[:3, 2]
