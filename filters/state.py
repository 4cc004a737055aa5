"""The plain state record the filter core reads (docs/ARCHITECTURE.md, "The state record", gives
each field's meaning).

The core only reads attributes (duck typing): ``env.unwrapped.robot_state()`` is passed as is.
:class:`RobotState` is the same record for integrators (a real arm, a test), with the same field
names, shapes and units. All arrays float64, world frame, SI units.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["RobotState"]


@dataclass
class RobotState:
    """State of the robot and its surroundings at control step k (n joints, k obstacle points,
    c link capsules, m capsules of the person). The optional fields are read only with the rows
    that need them: the table fields with ``FilterConfig.table_margin``, the capsules with
    ``FilterConfig.human_D_min`` and a person (``human_capsules`` not None nor empty),
    ``human_regions`` with PFL rows."""

    t: float  # simulation (or wall) time [s]
    dt: float  # control period [s]
    q: np.ndarray  # (n,) joint positions [rad]
    qd: np.ndarray  # (n,) measured joint velocities [rad/s]
    p: np.ndarray  # (3,) control point (TCP) [m]
    J: np.ndarray  # (6, n) its Jacobian, rows [linear; angular] [m/rad; rad/rad]
    points: np.ndarray  # (k, 3) robot points for the obstacle CBF, row 0 the TCP [m]
    point_jacobians: np.ndarray  # (k, 3, n) their translational Jacobians [m/rad]
    point_radii: np.ndarray  # (k,) radius of the geometry around each point (0: TCP) [m]
    obstacle_pos: np.ndarray  # (3,) obstacle centre [m]
    obstacle_vel: np.ndarray  # (3,) its exact velocity [m/s]
    obstacle_radius: float  # [m]
    goal_pos: np.ndarray  # (3,) goal of the control point [m]
    wrench: np.ndarray  # (6,) F/T sample on the tool [N; N m], NaN entries: a dropout
    table_height: float = 0.0  # z of the table top [m]
    table_points: np.ndarray | None = None  # (c, 3) each link's lowest surface point [m]
    table_point_jacobians: np.ndarray | None = None  # (c, 3, n) [m/rad]
    robot_capsules: np.ndarray | None = None  # (c, 2, 3) segment end points [m]
    robot_capsule_jacobians: np.ndarray | None = None  # (c, 2, 3, n) [m/rad]
    robot_capsule_radii: np.ndarray | None = None  # (c,) [m]
    human_capsules: np.ndarray | None = None  # (m, 2, 3) segment end points [m]
    human_radii: np.ndarray | None = None  # (m,) [m]
    human_capsule_vel: np.ndarray | None = None  # (m, 2, 3) end points' velocities [m/s]
    human_regions: np.ndarray | None = None  # (m,) str, keys of filters.iso15066.REGION_AREAS
    human_guiding: np.ndarray | None = None  # (m,) bool: touches the tool on purpose (None: none)


class _NeedsConversion(Exception):
    """The record's arrays do not match the kernels' signatures (raised before any change)."""


def _as_float64(state) -> RobotState:
    """The record with its arrays as float64 C arrays (the kernels' signatures)."""
    g = getattr(state, "human_guiding", None)
    kw: dict[str, Any] = {
        "t": float(state.t),
        "dt": float(state.dt),
        "obstacle_radius": float(state.obstacle_radius),
        "table_height": float(getattr(state, "table_height", 0.0)),
        "human_regions": getattr(state, "human_regions", None),
        "human_guiding": None if g is None else np.ascontiguousarray(g, dtype=bool),
    }
    for name in [f.name for f in dataclasses.fields(RobotState) if f.name not in kw]:
        v = getattr(state, name, None)
        kw[name] = None if v is None else np.ascontiguousarray(v, dtype=np.float64)
    return RobotState(**kw)
