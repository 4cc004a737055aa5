"""Control barrier functions: each a small object that writes its QP rows.

A barrier ``h(q, t)`` (m values) gives the rows (DESIGN.md section 5, ``alpha(h) = alpha h``)::

    dh/dt + dh/dq q_dot + alpha h >= -delta      <=>     -dh/dq q_dot - delta <= dh/dt + alpha h

Each class implements :meth:`Barrier.compute_barrier` (h, (m,)), :meth:`Barrier.compute_jacobian`
(dh/dq, (m, n)) and :meth:`Barrier.compute_time_derivative` (dh/dt, (m,)); the base class turns
them into rows. :meth:`Barrier.write_rows` writes the ``q_dot`` part of G and h into preallocated
views (the slack columns are the assembler's, written once); subclasses override it with a fused
version for speed. Barriers only read the state record.
"""

from __future__ import annotations

import numpy as np

__all__ = ["Barrier", "GoalBarrier", "JointLimitBarrier", "ObstacleBarrier", "TableBarrier"]

_add_reduce = np.add.reduce


class Barrier:
    """Base class: ``name``, ``alpha`` gain and the row-writing machinery."""

    name: str = "barrier"

    def __init__(self, alpha: float = 1.0):
        self.alpha = float(alpha)

    def n_rows(self, state) -> int:
        """Number of rows ``m`` this barrier produces for ``state``."""
        raise NotImplementedError

    def compute_barrier(self, state) -> np.ndarray:
        """``h`` (m,)."""
        raise NotImplementedError

    def compute_jacobian(self, state) -> np.ndarray:
        """``dh/dq`` (m, n)."""
        raise NotImplementedError

    def compute_time_derivative(self, state) -> np.ndarray:
        """``dh/dt`` (m,) at fixed q (0 by default)."""
        return np.zeros(self.n_rows(state))

    def compute_qp_inequalities(self, state) -> tuple[np.ndarray, np.ndarray]:
        """Rows ``(G, h)`` over ``q_dot`` only: ``G q_dot <= h`` before slack (fresh arrays)."""
        m = self.n_rows(state)
        G = np.zeros((m, np.shape(state.q)[0]))
        rhs = np.zeros(m)
        self.write_rows(state, G, rhs)
        return G, rhs

    def write_rows(self, state, G_out: np.ndarray, h_out: np.ndarray) -> np.ndarray:
        """Write ``-dh/dq`` into ``G_out`` (m, n) and ``dh/dt + alpha h`` into ``h_out`` (m,).

        Returns the barrier values ``h`` (m,).
        """
        h = self.compute_barrier(state)
        G_out[:] = -self.compute_jacobian(state)
        h_out[:] = self.compute_time_derivative(state) + self.alpha * h
        return h


class ObstacleBarrier(Barrier):
    """Moving obstacle, one row per robot point ``c_i`` of the record (``points``)::

        h_i = xi_s (||c_i - p_obs||^2 - (D_min + r_i)^2)           [m^2 scaled by xi_s]
        dh_i/dq = 2 xi_s (c_i - p_obs)^T J_i       J_i = point_jacobians[i] (3, n)
        dh_i/dt = -2 xi_s (c_i - p_obs)^T v_obs     (the obstacle's true velocity)

    ``r_i = point_radii[i]``, so ``h_i >= 0`` keeps the surface of each robot capsule at least
    ``D_min`` from the obstacle centre. The points' Jacobians are those of points fixed to their
    links; since each is the closest point of its capsule, this is the exact gradient of h (the
    envelope theorem), checked against finite differences in the tests.
    """

    name = "obstacle"

    def __init__(self, xi_s: float = 10.0, D_min: float = 0.25, alpha: float = 1.0):
        super().__init__(alpha)
        self.xi_s = float(xi_s)
        self.D_min = float(D_min)

    def n_rows(self, state) -> int:
        return int(np.shape(state.points)[0])

    def compute_barrier(self, state) -> np.ndarray:
        diff = state.points - state.obstacle_pos
        return self.xi_s * (np.sum(diff * diff, axis=1) - (self.D_min + state.point_radii) ** 2)

    def barrier_and_sq(self, state) -> tuple[np.ndarray, np.ndarray]:
        """``(h, ||c_i - p_obs||^2)`` (k,), (k,) in one pass."""
        diff = state.points - state.obstacle_pos
        diff *= diff
        sq = _add_reduce(diff, 1)
        rr = state.point_radii + self.D_min
        rr *= rr
        h = sq - rr
        h *= self.xi_s
        return h, sq

    def compute_jacobian(self, state) -> np.ndarray:
        diff = state.points - state.obstacle_pos  # (k, 3)
        return 2.0 * self.xi_s * np.matmul(diff[:, None, :], state.point_jacobians)[:, 0, :]

    def compute_time_derivative(self, state) -> np.ndarray:
        diff = state.points - state.obstacle_pos
        return -2.0 * self.xi_s * (diff @ state.obstacle_vel)

    def write_rows(self, state, G_out, h_out):
        diff = state.points - state.obstacle_pos  # (k, 3)
        if G_out is not self._G_cache:  # the assembler passes the same views every step
            self._G_cache, self._G_3d = G_out, G_out[:, None, :]
        g = diff * (-2.0 * self.xi_s)  # -dh/dc_i, so G and dh/dt come out of one product each
        np.matmul(g[:, None, :], state.point_jacobians, out=self._G_3d)
        sq = diff * diff
        sq = _add_reduce(sq, 1)  # ||c_i - p_obs||^2
        self.last_sq = sq
        rr = state.point_radii + self.D_min
        rr *= rr
        h = sq - rr
        h *= self.xi_s
        np.dot(g, state.obstacle_vel, out=h_out)
        if self.alpha == 1.0:
            h_out += h
        else:
            h_out += self.alpha * h
        return h

    _G_cache = None

    def __getstate__(self):
        state = self.__dict__.copy()
        state.pop("_G_cache", None)
        state.pop("_G_3d", None)
        state.pop("last_sq", None)
        return state


class TableBarrier(Barrier):
    """The links above a horizontal surface (a table top), one row per link (dh/dt = 0)::

        h_i = z_i - z_table - margin      [m], z_i: link i's lowest surface point (table_points)
        dh_i/dq = J_z,i                   the z row of table_point_jacobians[i] (c, 3, n)

    With the links off the table, an escape the obstacle rows command is not one the table
    blocks (a link pressed on it stalls the joints that drive it, while the filter's model
    ``q_dot = u`` assumes the command happens).
    """

    name = "table"

    def __init__(self, margin: float = 0.0, alpha: float = 1.0):
        super().__init__(alpha)
        self.margin = float(margin)

    def n_rows(self, state) -> int:
        return state.table_points.shape[0]

    def compute_barrier(self, state) -> np.ndarray:
        return state.table_points[:, 2] - (float(state.table_height) + self.margin)

    def compute_jacobian(self, state) -> np.ndarray:
        return state.table_point_jacobians[:, 2, :]


class JointLimitBarrier(Barrier):
    """Joint limits, one row per joint (dh/dt = 0)::

    h_i = xi_l (q+_i - q_i)(q_i - q-_i) / (q+_i - q-_i)
    dh_i/dq_i = xi_l (q+_i + q-_i - 2 q_i) / (q+_i - q-_i)      (dh/dq diagonal)
    """

    name = "joint_limits"

    def __init__(self, q_min, q_max, xi_l: float = 1.0, alpha: float = 1.0):
        super().__init__(alpha)
        self.q_min = np.asarray(q_min, dtype=float)
        self.q_max = np.asarray(q_max, dtype=float)
        self.xi_l = float(xi_l)
        self._scale = self.xi_l / (self.q_max - self.q_min)
        self._diag = np.arange(self.q_min.shape[0])

    def n_rows(self, state) -> int:
        return self.q_min.shape[0]

    def compute_barrier(self, state) -> np.ndarray:
        q = state.q
        return self._scale * (self.q_max - q) * (q - self.q_min)

    def compute_jacobian(self, state) -> np.ndarray:
        return np.diag(self._scale * (self.q_max + self.q_min - 2.0 * state.q))

    def write_rows(self, state, G_out, h_out):
        # Off-diagonal entries of G_out are never written: the assembler zeroes them once.
        q = state.q
        if G_out is not self._G_cache:  # the assembler passes the same views every step
            self._G_cache = G_out
            self._G_diag = np.lib.stride_tricks.as_strided(
                G_out, shape=(self._diag.shape[0],), strides=(sum(G_out.strides),), writeable=True
            )
        gd = self._G_diag
        np.multiply(q, 2.0, out=gd)
        gd -= self.q_max
        gd -= self.q_min
        gd *= self._scale
        h = self.q_max - q
        h *= self._scale
        h *= q - self.q_min
        np.multiply(h, self.alpha, out=h_out)
        return h

    _G_cache = None

    def __getstate__(self):
        state = self.__dict__.copy()
        state.pop("_G_cache", None)
        state.pop("_G_diag", None)
        return state


class GoalBarrier(Barrier):
    """Goal position task (a task, not a safety row; h <= 0, the row pulls it up to 0)::

    h = -xi_p ||p - p_goal||^2,     dh/dq = -2 xi_p (p - p_goal)^T J[:3],     dh/dt = 0
    """

    name = "goal"

    def __init__(self, xi_p: float = 5.0, alpha: float = 1.0):
        super().__init__(alpha)
        self.xi_p = float(xi_p)

    def n_rows(self, state) -> int:
        return 1

    def compute_barrier(self, state) -> np.ndarray:
        e = state.p - state.goal_pos
        return np.array([-self.xi_p * float(e @ e)])

    def compute_jacobian(self, state) -> np.ndarray:
        e = state.p - state.goal_pos
        return (-2.0 * self.xi_p * (e @ state.J[:3]))[None, :]

    def write_rows(self, state, G_out, h_out):
        e = state.p - state.goal_pos
        np.multiply(e @ state.J[:3], 2.0 * self.xi_p, out=G_out[0])
        h = -self.xi_p * float(e @ e)
        h_out[0] = self.alpha * h
        return np.array([h])
