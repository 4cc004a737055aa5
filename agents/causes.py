"""Violations by cause: why a 500 Hz step had ``cost > 0`` (issue 16).

Each violating step gets one of three causes (:data:`CAUSES`), decided in this order:

1. ``"operator_pulled_empty_tank"``: the operator was pulling the tool (``human_active``) and the
   tank was empty: the passivity row was binding in the step's QP (``passivity_active``), or the
   tank energy after the step is within ``tank_tol`` of its floor eps (or below it). The
   passivity row is hard and the CBF rows are slacked (DESIGN section 5), so with an empty tank
   the filter cannot command a motion against the operator's force (it would take energy out of
   the tank): an escape from the obstacle that goes against the pull is blocked, whatever the
   policy does.
2. ``"obstacle_reached_stopped_robot"``: the obstacle is closer than D_min (or touches the
   robot), no other violation row is set, and the robot was stopped or moving away: at every
   robot point within D_min of the obstacle, the robot's own contribution to the rate of the
   distance, ``n_i^T J_i qd`` with ``n_i = (p_i - p_obs) / ||p_i - p_obs||`` (the exact time
   derivative of ``||p_i - p_obs||`` for a static obstacle, at the measured joint velocity
   ``qd``; the point is the capsule segment's closest point, so moving it along the segment
   does not change the distance to first order), is at least ``-v_stop``. The protective-stop
   case: the obstacle's motion closed the distance, not the robot's (a robot that retreats too
   slowly counts here too: its own motion did not close the distance). Tolerance ``v_stop =
   0.01 m/s`` (1 cm/s, 20 um per 500 Hz step), a choice: a zero command holds the pose exactly
   (the robot's own rates at the violating points stay below 5e-18 m/s while an obstacle passes
   through it, tests/test_causes.py), so the tolerance is there for a robot that the filter is
   still bringing to rest, and 1 cm/s is small against the obstacles' speeds in the scenes
   (0.1-0.5 m/s).
3. ``"robot_drove"``: everything else: the robot's own velocity decreased the distance to the
   obstacle at a point within D_min (faster than ``v_stop``), or a joint is past its limit, or
   the tank fell below its floor without the operator (the only other wrench source is the
   table: the robot pushed it). The table has no violation row of its own (its barrier only has
   a ``cbf`` entry), so pressing on the table shows up here only through the tank.

The pure :func:`classify_violation` works on a step's ``info`` and the environment's state record
(``env.unwrapped.robot_state()``, after the step); :class:`ViolationCause` is the wrapper that
puts ``info["violation_cause"]`` (a cause or None) on every step. It sits directly outside the
filtered (or raw) environment, inside ``agents.ActionRepeat``, which counts the causes of its
inner steps (``n_cost_steps_<cause>``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, cast

import gymnasium as gym
import numpy as np

if TYPE_CHECKING:
    from envs.collab_ur10e import CollabUR10eEnv

__all__ = [
    "CAUSES",
    "CAUSE_LABELS",
    "OBSTACLE_REACHED_STOPPED_ROBOT",
    "OPERATOR_PULLED_EMPTY_TANK",
    "ROBOT_DROVE",
    "ViolationCause",
    "classify_violation",
    "robot_distance_rates",
]

ROBOT_DROVE = "robot_drove"
OBSTACLE_REACHED_STOPPED_ROBOT = "obstacle_reached_stopped_robot"
OPERATOR_PULLED_EMPTY_TANK = "operator_pulled_empty_tank"
#: The causes, in the order of the per-cause counters and tables.
CAUSES = (ROBOT_DROVE, OBSTACLE_REACHED_STOPPED_ROBOT, OPERATOR_PULLED_EMPTY_TANK)
#: Short labels for tables.
CAUSE_LABELS = {
    ROBOT_DROVE: "robot drove",
    OBSTACLE_REACHED_STOPPED_ROBOT: "obstacle, robot stopped",
    OPERATOR_PULLED_EMPTY_TANK: "operator pull, empty tank",
}

V_STOP = 0.01  # [m/s]
TANK_TOL = 1e-3  # [J]


def robot_distance_rates(state: Any) -> tuple[np.ndarray, np.ndarray]:
    """The distances of the robot points to the obstacle and the robot's part of their rates.

    ``d_i = ||p_i - p_obs|| - r_i`` [m] and ``n_i^T J_i qd`` [m/s], ``n_i = (p_i - p_obs) /
    ||p_i - p_obs||``, each (k,), from the record's ``points`` (k, 3), ``point_jacobians``
    (k, 3, n), ``point_radii`` (k,), ``obstacle_pos`` (3,) and ``qd`` (n,). The whole rate of
    ``d_i`` is ``n_i^T (J_i qd - v_obs)``; this is the part the robot's own motion makes.
    """
    P = np.asarray(state.points, dtype=np.float64)  # (k, 3)
    E = P - np.asarray(state.obstacle_pos, dtype=np.float64)  # (k, 3)
    norm = np.sqrt(np.einsum("ij,ij->i", E, E))  # (k,)
    N = E / np.maximum(norm, 1e-12)[:, None]  # (k, 3); a point at the centre: no direction
    V = np.asarray(state.point_jacobians, dtype=np.float64) @ np.asarray(state.qd)  # (k, 3)
    return norm - np.asarray(state.point_radii, dtype=np.float64), np.einsum("ij,ij->i", N, V)


def classify_violation(
    info: Mapping[str, Any],
    state: Any,
    safety_distance: float,
    tank_floor: float | None = None,
    v_stop: float = V_STOP,
    tank_tol: float = TANK_TOL,
) -> str | None:
    """The cause of a step's violation (see the module docstring), or None if ``cost <= 0``.

    Args:
        info: the step's info: ``cost``; with a filter also ``violation`` (dict by row),
            ``passivity_active``, ``tank_energy``; ``human_active`` from the environment.
        state: the state record after the step (``env.unwrapped.robot_state()``).
        safety_distance: D_min [m]: the points closer than this count.
        tank_floor: the tank's floor eps [J] (None: no tank).
        v_stop: the robot counts as stopped at a point if its own motion closes the distance
            there at less than this [m/s].
        tank_tol: the tank counts as empty within this of its floor [J].
    """
    if not float(info.get("cost", 0.0)) > 0.0:
        return None
    violation = info.get("violation") or {}
    tank = info.get("tank_energy")
    tank_empty = bool(info.get("passivity_active")) or bool(violation.get("tank"))
    if tank_floor is not None and tank is not None and math.isfinite(tank):
        tank_empty = tank_empty or tank <= tank_floor + tank_tol
    if info.get("human_active") and tank_empty:
        return OPERATOR_PULLED_EMPTY_TANK
    if violation.get("joint_limits") or violation.get("tank"):
        return ROBOT_DROVE
    dist, rate = robot_distance_rates(state)
    near = dist < max(float(safety_distance), float(state.obstacle_radius))
    if not near.any():  # the cost came from no distance: none of the rows above either
        return ROBOT_DROVE
    if (rate[near] < -v_stop).any():
        return ROBOT_DROVE
    return OBSTACLE_REACHED_STOPPED_ROBOT


class ViolationCause(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Adds ``info["violation_cause"]`` (a cause of :data:`CAUSES`, or None) to each step.

    Put it directly outside the (filtered or raw) environment, so it sees each 500 Hz step, and
    inside ``agents.ActionRepeat``. It reads the filter's ``D_min`` and ``eps`` from a
    ``filters.TankCBFSafetyFilter`` below it (if any) and the environment's ``safety_distance``
    (the larger distance counts), and classifies only the steps with ``cost > 0``.

    Args:
        env: the environment (``env.unwrapped.robot_state()`` is read).
        v_stop: see :func:`classify_violation` [m/s].
        tank_tol: see :func:`classify_violation` [J].
    """

    def __init__(self, env: gym.Env, v_stop: float = V_STOP, tank_tol: float = TANK_TOL) -> None:
        if not v_stop >= 0:
            raise ValueError(f"v_stop must be >= 0, got {v_stop!r}")
        if not tank_tol >= 0:
            raise ValueError(f"tank_tol must be >= 0, got {tank_tol!r}")
        gym.utils.RecordConstructorArgs.__init__(
            self, v_stop=float(v_stop), tank_tol=float(tank_tol)
        )
        gym.Wrapper.__init__(self, env)
        if not callable(getattr(env.unwrapped, "robot_state", None)):
            raise TypeError(f"{type(env.unwrapped).__name__} provides no robot_state()")
        self.v_stop = float(v_stop)
        self.tank_tol = float(tank_tol)
        self._filter_config = None
        e: Any = env
        while isinstance(e, gym.Wrapper):  # the filter's core, if there is one
            core = e.__dict__.get("filter")
            if core is not None and hasattr(core, "config"):
                self._filter_config = core.config
                break
            e = e.env

    def _classify(self, info: dict[str, Any]) -> str | None:
        if not float(info.get("cost", 0.0)) > 0.0:
            return None
        base = cast("CollabUR10eEnv", self.env.unwrapped)
        d_min = float(getattr(base, "safety_distance", 0.0))
        floor = None
        cfg = self._filter_config
        if cfg is not None:
            d_min = max(d_min, float(cfg.D_min))
            floor = float(cfg.eps) if cfg.use_tank else None
        return classify_violation(
            info, base.robot_state(), d_min, floor, self.v_stop, self.tank_tol
        )

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        info["violation_cause"] = self._classify(info)
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        # the common case (no violation) without the call: this wrapper then adds 0.5-0.8 us to
        # a step (1.1-1.2 us with the call; the RL stack's step is about 100 us)
        info["violation_cause"] = self._classify(info) if info.get("cost", 0.0) > 0.0 else None
        return obs, reward, terminated, truncated, info
