"""The plain state record the filter core reads (docs/ARCHITECTURE.md, "The state record").

The core only reads attributes (duck typing): ``env.unwrapped.robot_state()`` is passed as is.
:class:`RobotState` is the same record for integrators (a real arm, a test), with the same field
names, shapes and units. All arrays float64, world frame, SI units.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["RobotState"]


@dataclass
class RobotState:
    """State of the robot and its surroundings at control step k.

    Attributes:
        t: simulation (or wall) time [s].
        dt: control period [s].
        q: joint positions (n,) [rad].
        qd: measured joint velocities (n,) [rad/s].
        p: control point (TCP) position (3,) [m].
        J: Jacobian of the control point (6, n) [m/rad; rad/rad], rows [linear xyz; angular xyz].
        points: robot points for the obstacle CBF (k, 3) [m]; row 0 is the TCP.
        point_jacobians: translational Jacobians of those points (k, 3, n) [m/rad].
        point_radii: radius of the geometry around each point (k,) [m] (0 for the TCP).
        obstacle_pos: obstacle centre (3,) [m].
        obstacle_vel: obstacle velocity (3,) [m/s], exact.
        obstacle_radius: obstacle sphere radius [m].
        goal_pos: goal of the control point (3,) [m].
        wrench: F/T reading [force; torque] (6,) [N; N m] exerted by the environment on the tool,
            world frame; NaN entries mark a dropped-out sample.
        table_height: z of a horizontal surface under the robot (a table top) [m].
        table_points: the lowest surface point of each robot link (c, 3) [m], or None; read only
            with a table barrier (``FilterConfig.table_margin``).
        table_point_jacobians: their Jacobians ``d(table_points)/dq`` (c, 3, n) [m/rad], or None.
        robot_capsules: the robot's link capsules as segments, their end points (c, 2, 3) [m],
            or None; read only with a person (``human_capsules`` not empty) and human rows
            (``FilterConfig.human_D_min``).
        robot_capsule_jacobians: the end points' translational Jacobians (c, 2, 3, n) [m/rad]
            (each end fixed to its link), or None.
        robot_capsule_radii: the capsules' radii (c,) [m], or None.
        human_capsules: the person's capsules, their segments' end points (m, 2, 3) [m], or
            None (no person; so is m = 0).
        human_radii: their radii (m,) [m], or None.
        human_capsule_vel: the end points' exact velocities (m, 2, 3) [m/s], or None.
        human_regions: each capsule's body region (m,) (str, a key of
            :data:`filters.iso15066.REGION_AREAS`), or None; read only with PFL rows.
        human_guiding: (m,) bool, True for the capsules that touch the tool on purpose (the
            guiding hand and forearm), or None (none guides).
    """

    t: float
    dt: float
    q: np.ndarray
    qd: np.ndarray
    p: np.ndarray
    J: np.ndarray
    points: np.ndarray
    point_jacobians: np.ndarray
    point_radii: np.ndarray
    obstacle_pos: np.ndarray
    obstacle_vel: np.ndarray
    obstacle_radius: float
    goal_pos: np.ndarray
    wrench: np.ndarray
    table_height: float = 0.0
    table_points: np.ndarray | None = None
    table_point_jacobians: np.ndarray | None = None
    robot_capsules: np.ndarray | None = None
    robot_capsule_jacobians: np.ndarray | None = None
    robot_capsule_radii: np.ndarray | None = None
    human_capsules: np.ndarray | None = None
    human_radii: np.ndarray | None = None
    human_capsule_vel: np.ndarray | None = None
    human_regions: np.ndarray | None = None
    human_guiding: np.ndarray | None = None
