"""The variable admittance: a virtual 6-D mass the interaction wrench pushes around.

Dynamics (DESIGN.md section 5), task space, twist ``v_a = [v; omega]`` (6,) [m/s; rad/s]::

    M(t) v_a_dot + D(t) v_a + grad P(p, t) = F_e

with ``M``, ``D`` diagonal (6,) and the repulsive potential of the obstacle
``P = K_rep / 2 (1/d - 1/D*)^2`` for ``d = ||p - p_obs|| < D*`` (0 beyond), whose force
``F_rep = -grad P = K_rep (1/d - 1/D*) (p - p_obs) / d^3`` points away from the obstacle
(translation only). Semi-implicit Euler (damping implicit, new velocity used over the period)::

    v_a(k+1) = (M v_a(k) + dt (F_e(k) + F_rep(k))) / (M + dt D)        elementwise

The joint-space reference is ``q_dot_ref = q_dot_nominal + J^+ v_a`` with a damped least-squares
pseudo-inverse (:func:`dls_solve`).

Anti-wind-up (:meth:`VariableAdmittance.clamp_to_realised`): after the QP, the admittance
velocity is clamped, axis by axis (world frame), to the task velocity the filter actually let
through for the admittance share, ``v_real = J (q_dot_safe - q_dot_nominal)``: an axis of ``v_a``
keeps its sign and value if the realised velocity goes at least as fast in that direction, is
reduced to the realised value if it goes slower, and is set to 0 if the realised velocity goes the
other way. ``v_a`` therefore only ever shrinks (the virtual mass's kinetic energy only decreases),
so it cannot grow while the filter holds the robot back (an obstacle, an empty tank, a joint
limit), and it never takes over motion the QP added for other reasons (the goal task). A robot
held for seconds and then released does not lurch. Near a singularity the damped pseudo-inverse
realises slightly less than ``v_a``; the clamp then shrinks ``v_a`` accordingly.

Time-varying gains come from a picklable schedule object (no lambdas), see :class:`GainSchedule`.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg.lapack import dgesdd as _dgesdd  # scipy: a dependency of qpsolvers
from scipy.linalg.lapack import dgesv as _dgesv

__all__ = [
    "GainSchedule",
    "PiecewiseConstantGains",
    "SinusoidalGains",
    "VariableAdmittance",
    "dls_solve",
    "repulsive_force",
    "repulsive_potential",
]

#: Distances below this [m] are treated as this distance in the repulsive potential (finite force).
D_FLOOR = 1e-3

_EYE: dict[int, np.ndarray] = {}  # identity right-hand sides of dls_solve's LU solve, by size


def repulsive_potential(p: np.ndarray, p_obs: np.ndarray, K_rep: float, D_star: float) -> float:
    """``P = K_rep / 2 (1/d - 1/D*)^2`` for ``d < D*``, else 0 [J]; ``d = ||p - p_obs||``."""
    d = max(float(np.linalg.norm(p - p_obs)), D_FLOOR)
    if d >= D_star:
        return 0.0
    return 0.5 * K_rep * (1.0 / d - 1.0 / D_star) ** 2


def repulsive_force(p: np.ndarray, p_obs: np.ndarray, K_rep: float, D_star: float) -> np.ndarray:
    """``F_rep = -grad P = K_rep (1/d - 1/D*) (p - p_obs) / d^3`` (3,) [N], away from the obstacle.

    Zero for ``d >= D*``; ``d`` is floored at :data:`D_FLOOR` so the force stays finite (its
    direction is then undefined at ``d = 0`` exactly and the force is zero).
    """
    F = _repulsive(p, p_obs, K_rep, D_star)
    return np.zeros(3) if F is None else F


def _repulsive(p: np.ndarray, p_obs: np.ndarray, K_rep: float, D_star: float):
    """:func:`repulsive_force`, or None where it is zero."""
    # scalar arithmetic: a few numpy calls on (3,) arrays cost more than the maths
    px, py, pz = p.tolist()
    ox, oy, oz = p_obs.tolist()
    dx, dy, dz = px - ox, py - oy, pz - oz
    d_true = math.sqrt(dx * dx + dy * dy + dz * dz)
    if d_true >= D_star or d_true == 0.0:
        return None
    d = max(d_true, D_FLOOR)
    c = K_rep * (1.0 / d - 1.0 / D_star) / (d * d * d_true)
    return np.array((c * dx, c * dy, c * dz))


def dls_solve(J: np.ndarray, v: np.ndarray, threshold: float, damping: float) -> np.ndarray:
    """``J^+ v`` with a damped least-squares pseudo-inverse (n,).

    ``J^+ = V diag(s_i / (s_i^2 + lambda^2)) U^T`` with ``lambda^2 = damping^2 (1 - (s_min /
    threshold)^2)`` when the smallest singular value ``s_min < threshold`` and 0 otherwise, so far
    from singularities this is the exact Moore-Penrose pseudo-inverse.

    Fast path (square ``J``): one LU solve gives ``J^-1``; since ``s_min = 1 /
    ||J^-1||_2 >= 1 / ||J^-1||_F``, a Frobenius norm ``<= 1 / threshold`` proves
    ``s_min >= threshold`` (no damping), and then ``J^+ v = J^-1 v`` exactly (up to rounding).
    Otherwise (possibly near a singularity, or not square) the SVD below decides.
    """
    m, n = J.shape
    if m == n:
        eye = _EYE.get(n)
        if eye is None:
            eye = _EYE[n] = np.asfortranarray(np.eye(n))
        _lu, _piv, Ji, info = _dgesv(J, eye, overwrite_a=0, overwrite_b=0)
        if info == 0:
            f = Ji.ravel(order="K")  # a view
            if threshold <= 0.0 or float(f @ f) * (threshold * threshold) <= 1.0:
                return Ji @ v
    U, s, Vt, info = _dgesdd(J, full_matrices=0)
    if info != 0:  # LAPACK did not converge (non-finite J): no admittance motion
        return np.zeros(J.shape[1])
    s_min = s[-1]
    lam2 = damping * damping * (1.0 - (s_min / threshold) ** 2) if s_min < threshold else 0.0
    den = s * s + lam2
    inv = np.divide(s, den, out=np.zeros_like(s), where=den > 0.0)
    return Vt.T @ (inv * (U.T @ v))


class GainSchedule:
    """A time-varying admittance, ``t -> (M(t), D(t))`` two (6,) diagonals.

    Subclass and implement :meth:`__call__`; keep it a plain picklable object (the filter is
    pickled into vector-env workers).
    """

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError


class SinusoidalGains(GainSchedule):
    """``M(t) = M_mean (1 + M_amplitude sin(2 pi f t + phase))``, constant ``D``.

    A mass modulated near twice the natural frequency of the admittance in contact with a spring
    (a table, a human's arm) pumps energy in (parametric resonance): the classic non-passive
    variable admittance.
    """

    def __init__(self, M_mean, D, M_amplitude: float, frequency: float, phase: float = 0.0):
        self.M_mean = np.asarray(M_mean, dtype=float).reshape(6)
        self.D = np.asarray(D, dtype=float).reshape(6)
        if not 0.0 <= M_amplitude < 1.0:
            raise ValueError(f"SinusoidalGains.M_amplitude = {M_amplitude!r}: must be in [0, 1)")
        self.M_amplitude = float(M_amplitude)
        self.frequency = float(frequency)
        self.phase = float(phase)

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        s = math.sin(2.0 * math.pi * self.frequency * t + self.phase)
        return self.M_mean * (1.0 + self.M_amplitude * s), self.D


class PiecewiseConstantGains(GainSchedule):
    """Gains switching at given times: ``(M_i, D_i)`` on ``[times[i], times[i+1])``."""

    def __init__(self, times, M_list, D_list):
        self.times = np.asarray(times, dtype=float).reshape(-1)
        self.M_list = np.asarray(M_list, dtype=float).reshape(-1, 6)
        self.D_list = np.asarray(D_list, dtype=float).reshape(-1, 6)
        if not (len(self.times) == len(self.M_list) == len(self.D_list) >= 1):
            raise ValueError("PiecewiseConstantGains: times, M_list, D_list must have equal length")
        if np.any(np.diff(self.times) <= 0):
            raise ValueError(f"PiecewiseConstantGains.times = {times!r}: must increase")

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        i = max(int(np.searchsorted(self.times, t, side="right")) - 1, 0)
        return self.M_list[i], self.D_list[i]


class VariableAdmittance:
    """State ``v_a`` (6,) [m/s; rad/s] of the admittance and its integration (module docstring)."""

    def __init__(
        self,
        M,
        D,
        K_rep: float,
        D_star: float,
        schedule: GainSchedule | None = None,
        dls_threshold: float = 0.05,
        dls_damping: float = 0.05,
    ):
        self.M = np.asarray(M, dtype=float).reshape(6)
        self.D = np.asarray(D, dtype=float).reshape(6)
        self.K_rep = float(K_rep)
        self.D_star = float(D_star)
        self.schedule = schedule
        self.dls_threshold = float(dls_threshold)
        self.dls_damping = float(dls_damping)
        self.v_a = np.zeros(6)
        self.F_rep = np.zeros(3)
        self._rep_nonzero = False  # F_rep != 0
        self._den_dt = math.nan  # dt of the cached denominator M + dt D (constant gains)
        self._den = None

    def reset(self) -> None:
        self.v_a[:] = 0.0
        self.F_rep[:] = 0.0
        self._rep_nonzero = False

    def gains(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(M(t), D(t))`` (6,), (6,)."""
        if self.schedule is None:
            return self.M, self.D
        M, D = self.schedule(t)
        return np.asarray(M, dtype=float), np.asarray(D, dtype=float)

    def integrate(
        self, t: float, dt: float, F_e: np.ndarray, p: np.ndarray, p_obs: np.ndarray
    ) -> np.ndarray:
        """One semi-implicit step with the (finite) wrench ``F_e`` (6,); returns the new ``v_a``."""
        M, D = self.gains(t)
        F_rep = _repulsive(p, p_obs, self.K_rep, self.D_star) if self.K_rep > 0.0 else None
        if F_rep is None:
            rep = False
            if self._rep_nonzero:
                self.F_rep = np.zeros(3)
        else:
            self.F_rep = F_rep
            rep = True
        self._rep_nonzero = rep
        rhs = M * self.v_a
        rhs += dt * F_e
        if rep:  # adding dt * 0 changes nothing: skipped
            rhs[:3] += dt * self.F_rep
        if self.schedule is None:  # constant gains: the denominator once per dt
            if dt != self._den_dt:
                self._den = M + dt * D
                self._den_dt = dt
            den = self._den
        else:
            den = M + dt * D
        rhs /= den
        self.v_a = rhs
        return rhs

    def joint_velocity(self, J: np.ndarray) -> np.ndarray:
        """``J^+ v_a`` (n,) [rad/s], zero without computing anything when ``v_a = 0``."""
        if not any(self.v_a.tolist()):
            return np.zeros(J.shape[1])
        return dls_solve(J, self.v_a, self.dls_threshold, self.dls_damping)

    def clamp_to_realised(self, v_real: np.ndarray) -> None:
        """Anti-wind-up: clamp ``v_a`` axis by axis to the realised twist ``v_real`` (6,)."""
        # scalar loop: faster than four ufuncs and a where on (6,) arrays; same values
        out = []
        for v, r in zip(self.v_a.tolist(), v_real.tolist(), strict=True):
            if v > 0.0:
                out.append(v if v <= r else (r if r > 0.0 else 0.0))
            else:
                out.append(v if v >= r else (r if r < 0.0 else 0.0))
        self.v_a = np.array(out)
