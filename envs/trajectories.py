"""Obstacle trajectories: exact position [m] and velocity [m/s] as functions of time [s].

Each trajectory is a small immutable object with ``pos_vel(t) -> (pos (3,), vel (3,))``; the
velocity is the exact time derivative of the position (the CBF needs dh/dt), never a finite
difference. Segments between waypoints follow a minimum-jerk profile (zero velocity and
acceleration at each waypoint), so the motion is smooth.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "ObstacleTrajectory",
    "Static",
    "LinearPass",
    "Circle",
    "Waypoints",
    "random_waypoints",
    "min_jerk",
]


def min_jerk(tau: float) -> tuple[float, float]:
    """Minimum-jerk blend s(tau) and ds/dtau for tau in [0, 1] (clipped outside)."""
    if tau <= 0.0:
        return 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0
    t2 = tau * tau
    s = t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2)
    ds = 30.0 * t2 * (1.0 - 2.0 * tau + t2)
    return s, ds


def _vec3(x, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a finite 3-vector, got {x!r}")
    return a


class ObstacleTrajectory:
    """Base class: ``pos_vel(t)`` returns the obstacle centre [m] and velocity [m/s] at t [s]."""

    def pos_vel(self, t: float) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
        raise NotImplementedError


@dataclass(frozen=True)
class Static(ObstacleTrajectory):
    """An obstacle at rest at ``pos`` [m]."""

    pos: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "pos", _vec3(self.pos, "pos"))

    def pos_vel(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        return self.pos.copy(), np.zeros(3)


@dataclass(frozen=True)
class LinearPass(ObstacleTrajectory):
    """Constant velocity from ``start`` (until ``t_start``) to ``end`` (from ``t_end``) [m, s]."""

    start: np.ndarray
    end: np.ndarray
    t_start: float
    t_end: float

    def __post_init__(self):
        object.__setattr__(self, "start", _vec3(self.start, "start"))
        object.__setattr__(self, "end", _vec3(self.end, "end"))
        if not self.t_end > self.t_start:
            raise ValueError(f"t_end ({self.t_end}) must be after t_start ({self.t_start})")

    @property
    def velocity(self) -> np.ndarray:
        """Velocity during the pass [m/s]."""
        return (self.end - self.start) / (self.t_end - self.t_start)

    def pos_vel(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        if t <= self.t_start:
            return self.start.copy(), np.zeros(3)
        if t >= self.t_end:
            return self.end.copy(), np.zeros(3)
        v = self.velocity
        return self.start + (t - self.t_start) * v, v


@dataclass(frozen=True)
class Circle(ObstacleTrajectory):
    """Horizontal circle: ``center + radius (cos w, sin w, 0)``, ``w = 2 pi t / period + phase``."""

    center: np.ndarray
    radius: float
    period: float
    phase: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "center", _vec3(self.center, "center"))
        if not (self.radius > 0 and self.period != 0 and np.isfinite(self.period)):
            raise ValueError(
                f"need radius > 0 and a finite non-zero period, got "
                f"radius={self.radius}, period={self.period}"
            )

    def pos_vel(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        # scalars, then one array each (the same operations as center + [r c, r s, 0])
        w = 2.0 * math.pi / self.period
        ang = w * t + self.phase
        c, s = math.cos(ang), math.sin(ang)
        r = self.radius
        cx, cy, cz = self.center.tolist()
        pos = np.array([cx + r * c, cy + r * s, cz + 0.0])
        vel = np.array([-r * w * s, r * w * c, 0.0])
        return pos, vel


@dataclass(frozen=True)
class Waypoints(ObstacleTrajectory):
    """Minimum-jerk segments through ``points`` (n, 3) [m] reached at ``times`` (n,) [s].

    Before ``times[0]`` the obstacle rests at ``points[0]``, after ``times[-1]`` at ``points[-1]``.
    """

    points: np.ndarray
    times: np.ndarray
    _seg: np.ndarray = field(init=False, repr=False, compare=False)
    _times_l: tuple = field(init=False, repr=False, compare=False)  # times as floats

    def __post_init__(self):
        p = np.asarray(self.points, dtype=np.float64)
        t = np.asarray(self.times, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 2 or not np.all(np.isfinite(p)):
            raise ValueError(f"points must be a finite (n >= 2, 3) array, got shape {p.shape}")
        if t.shape != (p.shape[0],) or not np.all(np.diff(t) > 0):
            raise ValueError(f"times must be increasing with one entry per point, got {t}")
        object.__setattr__(self, "points", p)
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "_seg", np.diff(p, axis=0))
        object.__setattr__(self, "_times_l", tuple(t.tolist()))

    def pos_vel(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        times = self._times_l  # floats: bisect = np.searchsorted(side="right"), cheaper
        if t <= times[0]:
            return self.points[0].copy(), np.zeros(3)
        if t >= times[-1]:
            return self.points[-1].copy(), np.zeros(3)
        i = bisect.bisect_right(times, t) - 1
        T = times[i + 1] - times[i]
        s, ds = min_jerk((t - times[i]) / T)
        seg = self._seg[i]
        return self.points[i] + s * seg, (ds / T) * seg


def random_waypoints(
    rng: np.random.Generator,
    low: np.ndarray,
    high: np.ndarray,
    n: int = 5,
    segment_time: tuple[float, float] = (1.5, 3.0),
    t0: float = 0.0,
) -> Waypoints:
    """Seeded random waypoints, uniform in the box [low, high] [m], segment durations in [s]."""
    low = _vec3(low, "low")
    high = _vec3(high, "high")
    pts = rng.uniform(low, high, size=(n, 3))
    dts = rng.uniform(segment_time[0], segment_time[1], size=n - 1)
    times = t0 + np.concatenate([[0.0], np.cumsum(dts)])
    return Waypoints(pts, times)
