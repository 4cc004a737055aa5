"""A small UR10e forward kinematics, enough for the scripted policies.

The scripted Cartesian policies (``goal_p``, ``chase_obstacle``) need the translational Jacobian of
the tool centre point (TCP). They compute it from the joint positions in the observation with the
UR10e's published DH table (DESIGN.md section 3; ``envs.kinematics.dh_transforms``), so a policy
needs only the observation and a few fixed numbers of the robot (its DH table, how the base is
mounted, the TCP offset); it never reads the simulator. ``UR10eKinematics.from_model`` takes the
mounting and the TCP offset from a MuJoCo model once, at construction; the tests check the result
against the environment's own Jacobian and against finite differences.

Standard DH convention: ``T_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``, ``theta_i = q_i``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from envs.kinematics import dh_transforms

__all__ = ["UR10eKinematics"]


@dataclass(frozen=True)
class UR10eKinematics:
    """UR10e kinematics in the world frame.

    Args:
        base_pos: position of DH frame 0 (site ``base``) in the world [m], (3,).
        base_rot: rotation of DH frame 0 in the world, (3, 3).
        tcp_offset: TCP position in the flange frame (DH frame 6) [m], (3,).

    The defaults are the robot of ``envs``: base at the world origin, unrotated (world = DH
    frame 0), TCP 0.10 m beyond the flange along its z axis (site ``tcp`` of ``ur10e.xml``).
    """

    base_pos: np.ndarray = field(default_factory=lambda: np.zeros(3))
    base_rot: np.ndarray = field(default_factory=lambda: np.eye(3))
    tcp_offset: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.10]))

    def __post_init__(self) -> None:
        for name, shape in (("base_pos", (3,)), ("base_rot", (3, 3)), ("tcp_offset", (3,))):
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if value.shape != shape or not np.all(np.isfinite(value)):
                raise ValueError(f"{name} must be a finite array of shape {shape}, got {value!r}")
            object.__setattr__(self, name, value)

    @classmethod
    def from_model(
        cls, model, base_site: str = "base", flange_site: str = "flange", tcp_site: str = "tcp"
    ) -> UR10eKinematics:
        """Read the base mounting and the TCP offset from a MuJoCo model (once)."""
        import mujoco

        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)

        def site(name: str) -> tuple[np.ndarray, np.ndarray]:
            sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)
            if sid < 0:
                raise ValueError(f"the model has no site named {name!r}")
            return data.site_xpos[sid].copy(), data.site_xmat[sid].reshape(3, 3).copy()

        base_pos, base_rot = site(base_site)
        flange_pos, flange_rot = site(flange_site)
        try:
            tcp_pos, _ = site(tcp_site)
        except ValueError:
            tcp_pos = flange_pos
        return cls(base_pos, base_rot, flange_rot.T @ (tcp_pos - flange_pos))

    def frames(self, q: np.ndarray) -> list[np.ndarray]:
        """World transforms of DH frames 0..6, a list of seven (4, 4) arrays."""
        q = np.asarray(q, dtype=np.float64)
        if q.shape != (6,):
            raise ValueError(f"q must have shape (6,), got {q.shape}")
        T = np.eye(4)
        T[:3, :3] = self.base_rot
        T[:3, 3] = self.base_pos
        out = [T]
        for Ti in dh_transforms(q):  # the DH table of envs.kinematics
            T = T @ Ti
            out.append(T)
        return out

    def tcp_position(self, q: np.ndarray) -> np.ndarray:
        """TCP position in the world [m], (3,)."""
        T6 = self.frames(q)[-1]
        return T6[:3, 3] + T6[:3, :3] @ self.tcp_offset

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """Geometric Jacobian of the TCP in the world, rows [linear xyz; angular xyz], (6, 6).

        Column i: ``[z_i x (p - o_i); z_i]`` with ``z_i, o_i`` the axis and origin of DH frame i.
        """
        Ts = self.frames(q)
        T6 = Ts[-1]
        p = T6[:3, 3] + T6[:3, :3] @ self.tcp_offset
        J = np.empty((6, 6))
        for i in range(6):
            z, o = Ts[i][:3, 2], Ts[i][:3, 3]
            J[:3, i] = np.cross(z, p - o)
            J[3:, i] = z
        return J
