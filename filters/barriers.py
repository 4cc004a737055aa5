"""Control barrier functions: each one small class over one compiled function of its math.

A barrier ``h(q, t)`` (m values) gives the rows ``-dh/dq q_dot - delta <= dh/dt + alpha h``
(DESIGN.md section 5). The standard barriers' math is written once, in the compiled ``*_rows``
and ``*_value`` functions below, which the objects, the compiled step (:mod:`filters._kernels`)
and :meth:`filters.SafetyFilter.evaluate` call: each writes rows ``row ..`` of ``G`` (``-dh/dq``,
first ``n`` columns) and ``b`` (``dh/dt + alpha h``), the values into ``hv``, and returns the
smallest ``h`` (the obstacle also the smallest distance). The rows with the person (the robot's
and the person's capsules: :class:`HumanBarrier`, and ISO/TS 15066's :class:`SSMBarrier` and
:class:`PFLBarrier`) are one function, :func:`human_rows`, for all three. A user's barrier
derives from :class:`Barrier` and implements ``compute_barrier`` / ``compute_jacobian`` in numpy,
as in pink.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from ._jit import f64, jit, nanmin

# fmt: off
__all__ = [
    "Barrier", "GoalBarrier", "HumanBarrier", "JointLimitBarrier", "ObstacleBarrier",
    "PFLBarrier", "SSMBarrier", "TableBarrier", "capsule_pair", "goal_rows", "goal_value",
    "human_rows", "joint_limit_minimum", "joint_limit_rows", "obstacle_minima", "obstacle_rows",
    "segment_params", "table_minimum", "table_rows",
]
# fmt: on


@jit(inline="always")
def obstacle_value(points, i, radii, p_obs, xi_s, D_min):
    """``(h_i, ||c_i - p_obs||^2)`` of robot point ``i`` (:class:`ObstacleBarrier`)."""
    d0, d1, d2 = points[i, 0] - p_obs[0], points[i, 1] - p_obs[1], points[i, 2] - p_obs[2]
    sq = d0 * d0 + d1 * d1 + d2 * d2
    rr = radii[i] + D_min
    rr *= rr
    return (sq - rr) * xi_s, sq


@jit(inline="always")
def obstacle_rows(points, pj, radii, p_obs, v_obs, xi_s, D_min, alpha, G, b, row, hv):
    """:class:`ObstacleBarrier`'s rows, one per robot point ``c_i`` (k, 3) with Jacobian
    ``pj[i]`` (3, n). Returns ``(min h_i, min ||c_i - p_obs|| - r_i)`` (a NaN propagates)."""
    n = pj.shape[2]
    c = -2.0 * xi_s
    h_min = dist = math.inf
    for i in range(points.shape[0]):
        h, sq = obstacle_value(points, i, radii, p_obs, xi_s, D_min)
        g0 = (points[i, 0] - p_obs[0]) * c  # -dh_i/dc_i
        g1 = (points[i, 1] - p_obs[1]) * c
        g2 = (points[i, 2] - p_obs[2]) * c
        for j in range(n):
            G[row + i, j] = g0 * pj[i, 0, j] + g1 * pj[i, 1, j] + g2 * pj[i, 2, j]
        dhdt = g0 * v_obs[0] + g1 * v_obs[1] + g2 * v_obs[2]
        b[row + i] = dhdt + h if alpha == 1.0 else dhdt + alpha * h
        hv[i] = h
        h_min = nanmin(h_min, h)
        dist = nanmin(dist, math.sqrt(sq) - radii[i])
    return h_min, dist


@jit
def obstacle_minima(points, radii, p_obs, xi_s, D_min):
    """``(min h_i, min distance)`` of :func:`obstacle_rows` without the rows."""
    h_min = dist = math.inf
    for i in range(points.shape[0]):
        h, sq = obstacle_value(points, i, radii, p_obs, xi_s, D_min)
        h_min = nanmin(h_min, h)
        dist = nanmin(dist, math.sqrt(sq) - radii[i])
    return h_min, dist


@jit(inline="always")
def joint_limit_value(q, i, q_min, q_max, scale):
    """``h_i`` of :class:`JointLimitBarrier`, ``scale = xi_l / (q+ - q-)``."""
    return (q_max[i] - q[i]) * scale[i] * (q[i] - q_min[i])


@jit(inline="always")
def joint_limit_rows(q, q_min, q_max, scale, alpha, G, b, row, hv):
    """:class:`JointLimitBarrier`'s rows, one per joint. Returns ``min h_i``."""
    n = q.shape[0]
    h_min = math.inf
    for i in range(n):
        for j in range(n):
            G[row + i, j] = 0.0
        G[row + i, i] = ((q[i] * 2.0 - q_max[i]) - q_min[i]) * scale[i]
        h = joint_limit_value(q, i, q_min, q_max, scale)
        b[row + i] = h * alpha
        hv[i] = h
        h_min = nanmin(h_min, h)
    return h_min


@jit
def joint_limit_minimum(q, q_min, q_max, scale):
    """``min h_i`` of :func:`joint_limit_rows` without the rows."""
    h_min = math.inf
    for i in range(q.shape[0]):
        h_min = nanmin(h_min, joint_limit_value(q, i, q_min, q_max, scale))
    return h_min


@jit(inline="always")
def goal_value(p, goal_pos, xi_p):
    """``(h, e)`` of :class:`GoalBarrier`, ``e = p - p_goal`` (3 scalars)."""
    e0, e1, e2 = p[0] - goal_pos[0], p[1] - goal_pos[1], p[2] - goal_pos[2]
    return -xi_p * (e0 * e0 + e1 * e1 + e2 * e2), e0, e1, e2


@jit(inline="always")
def goal_rows(p, goal_pos, J, xi_p, alpha, G, b, row, hv):
    """:class:`GoalBarrier`'s row. Returns ``h``."""
    h, e0, e1, e2 = goal_value(p, goal_pos, xi_p)
    c = 2.0 * xi_p
    for j in range(J.shape[1]):
        G[row, j] = (e0 * J[0, j] + e1 * J[1, j] + e2 * J[2, j]) * c
    b[row] = alpha * h
    hv[0] = h
    return h


@jit(inline="always")
def table_rows(tp, tj, height, margin, alpha, G, b, row, hv):
    """:class:`TableBarrier`'s rows, one per link. Returns ``min h_i``."""
    off = height + margin
    h_min = math.inf
    for i in range(tp.shape[0]):
        h = tp[i, 2] - off
        for j in range(tj.shape[2]):
            G[row + i, j] = -tj[i, 2, j]
        b[row + i] = 0.0 + alpha * h
        hv[i] = h
        h_min = nanmin(h_min, h)
    return h_min


@jit
def table_minimum(tp, height, margin):
    """``min h_i`` of :func:`table_rows` without the rows."""
    off = height + margin
    h_min = math.inf
    for i in range(tp.shape[0]):
        h_min = nanmin(h_min, tp[i, 2] - off)
    return h_min


#: the order of :func:`human_rows`' parameters ``prm``: FilterConfig's names (``ssm_T_h = T_r +
#: T_s``, ``alpha_ssm = 1 / (T_r + T_s / 2)``, ``ssm_CZ = C + Z_d + Z_r`` derived from its
#: ``ssm_*``)
HUMAN_PARAMS = (
    "human_D_min",
    "alpha_human",
    "human_cutoff",
    "human_guided_capsules",
    "ssm",
    "ssm_T_h",
    "alpha_ssm",
    "ssm_CZ",
)


@jit(inline="always")
def _clamp01(x):
    return 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)


@jit(inline="always")
def segment_params(a0x, a0y, a0z, a1x, a1y, a1z, b0x, b0y, b0z, b1x, b1y, b1z):
    """``(s, t)`` in [0, 1]: the points ``a0 + s (a1 - a0)`` and ``b0 + t (b1 - b0)`` closest to
    each other (C. Ericson, "Real-Time Collision Detection", 2005, sec. 5.1.9; a zero-length
    segment is its point; parallel segments take s = 0, then its t, then that t's s)."""
    d1x, d1y, d1z = a1x - a0x, a1y - a0y, a1z - a0z
    d2x, d2y, d2z = b1x - b0x, b1y - b0y, b1z - b0z
    rx, ry, rz = a0x - b0x, a0y - b0y, a0z - b0z
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    if a <= 1e-24 and e <= 1e-24:
        return 0.0, 0.0
    if a <= 1e-24:
        return 0.0, _clamp01(f / e)
    c = d1x * rx + d1y * ry + d1z * rz
    if e <= 1e-24:
        return _clamp01(-c / a), 0.0
    b = d1x * d2x + d1y * d2y + d1z * d2z
    denom = a * e - b * b
    s = _clamp01((b * f - c * e) / denom) if denom > 1e-12 * a * e else 0.0
    t = (b * s + f) / e
    if t < 0.0:
        return _clamp01(-c / a), 0.0
    if t > 1.0:
        return _clamp01((b - c) / a), 1.0
    return s, t


@jit(inline="always")
def _along(seg, k, u, a):
    """Coordinate ``a`` of the point ``u`` of the way along segment ``seg[k]`` (2, 3)."""
    return seg[k, 0, a] + u * (seg[k, 1, a] - seg[k, 0, a])


@jit(inline="always")
def _mid(seg, k, a):
    return 0.5 * (seg[k, 0, a] + seg[k, 1, a])


@jit(inline="always")
def _half_length(seg, k):
    sq = 0.0
    for a in range(3):
        u = seg[k, 1, a] - seg[k, 0, a]
        sq += u * u
    return 0.5 * math.sqrt(sq)


@jit(inline="always")
def capsule_pair(rc, rr, i, hc, hvel, hr, j):
    """Robot capsule ``i`` (segment ``rc[i]`` (2, 3), radius ``rr[i]``) and human capsule ``j``
    (``hc[j]``, its end points' velocities ``hvel[j]``, radius ``hr[j]``)::

        d = ||q_h - p_r|| - r_i - r_j                 [m], p_r, q_h the segments' closest points
        dd/dq = -n^T ((1 - s) J_a + s J_b)           n = (q_h - p_r) / ||q_h - p_r||
        dd/dt = n^T ((1 - t) v_0 + t v_1)            (the human point's velocity, interpolated)

    ``J_a``, ``J_b``: the Jacobians of the robot segment's ends (both on one link, so the point
    at ``s`` moves with their blend; dd/dq is exact by the envelope theorem where the closest
    pair is unique). Returns ``(d, s, n_x, n_y, n_z, dd/dt)`` (n = 0 where the segments
    intersect: no direction)."""
    s, t = segment_params(
        rc[i, 0, 0], rc[i, 0, 1], rc[i, 0, 2], rc[i, 1, 0], rc[i, 1, 1], rc[i, 1, 2],
        hc[j, 0, 0], hc[j, 0, 1], hc[j, 0, 2], hc[j, 1, 0], hc[j, 1, 1], hc[j, 1, 2],
    )  # fmt: skip
    ux = _along(hc, j, t, 0) - _along(rc, i, s, 0)
    uy = _along(hc, j, t, 1) - _along(rc, i, s, 1)
    uz = _along(hc, j, t, 2) - _along(rc, i, s, 2)
    L = math.sqrt(ux * ux + uy * uy + uz * uz)
    inv = 1.0 / L if L > 0.0 else 0.0
    nx, ny, nz = ux * inv, uy * inv, uz * inv
    w = 1.0 - t
    dddt = (
        nx * (w * hvel[j, 0, 0] + t * hvel[j, 1, 0])
        + ny * (w * hvel[j, 0, 1] + t * hvel[j, 1, 1])
        + nz * (w * hvel[j, 0, 2] + t * hvel[j, 1, 2])
    )
    return L - rr[i] - hr[j], s, nx, ny, nz, dddt


@jit(inline="always")
def _pair_gradient(rj, i, s, nx, ny, nz, G, row):
    """``G[row, :n] = -dd/dq = n^T ((1 - s) J_a + s J_b)`` of :func:`capsule_pair`."""
    w = 1.0 - s
    for k in range(rj.shape[3]):
        G[row, k] = (
            nx * (w * rj[i, 0, 0, k] + s * rj[i, 1, 0, k])
            + ny * (w * rj[i, 0, 1, k] + s * rj[i, 1, 1, k])
            + nz * (w * rj[i, 0, 2, k] + s * rj[i, 1, 2, k])
        )


@jit(inline="always")
def _capsule_speed(hvel, j):
    """``v_h = max(||v_0||, ||v_1||)`` [m/s]: the largest speed of a point of human capsule j
    (a point moves with the blend of its ends' velocities, so the largest is at an end)."""
    a = hvel[j, 0, 0] ** 2 + hvel[j, 0, 1] ** 2 + hvel[j, 0, 2] ** 2
    b = hvel[j, 1, 0] ** 2 + hvel[j, 1, 1] ** 2 + hvel[j, 1, 2] ** 2
    return math.sqrt(a if a > b else b)


@jit(inline="always")
def _pair_rows(rj, i, s, nx, ny, nz, dddt, h, alpha_h, h_s, alpha_s, v_max, G, b, hv, rows, p):
    """Pair ``p``'s rows of :func:`human_rows`: the human row ``rows[0] + p`` and, where on, the
    SSM (``h_s``) and PFL (``v_max``) rows with the same ``G``."""
    approach = dddt if dddt < 0.0 else 0.0  # the person's approach only
    r = rows[0] + p
    _pair_gradient(rj, i, s, nx, ny, nz, G, r)
    b[r] = dddt + alpha_h * h
    hv[r] = h
    for f in (1, 2):
        if rows[f] >= 0:
            rf = rows[f] + p
            for k in range(rj.shape[3]):  # the joints' columns (G may have slack columns)
                G[rf, k] = G[r, k]
            b[rf] = approach + (alpha_s * h_s if f == 1 else v_max)
            hv[rf] = h_s if f == 1 else v_max


@jit(inline="always")
def _zero_rows(G, b, hv, rows, start, cap, n):
    """Rows ``start .. cap`` of each family on (``rows[f] >= 0``): ``0 <= 0``, ``h = inf``
    (the first ``n`` columns: the joints')."""
    for f in range(3):
        if rows[f] >= 0:
            for r in range(rows[f] + start, rows[f] + cap):
                for k in range(n):
                    G[r, k] = 0.0
                b[r] = 0.0
                hv[r] = math.inf


@jit(inline="always")
def human_rows(rc, rj, rr, hc, hvel, hr, hg, v_max, prm, G, b, rows, cap, hv):
    """The rows between the robot's capsules (``rc`` (c, 2, 3) segment ends, ``rj`` (c, 2, 3, n)
    their Jacobians, ``rr`` (c,) radii) and the person's (``hc``, ``hvel`` (m, 2, 3), ``hr``
    (m,), ``hg`` (m,) guiding), one row per family and per pair within the cut-off, each with
    ``G = -dd/dq`` (:func:`capsule_pair`); ``prm`` (8,) = ``(D_h, alpha_h, cutoff, n_guided,
    ssm, T_h, alpha_s, CZ)`` (:data:`HUMAN_PARAMS`)::

        human:  h = d - D_h,                      b = dd/dt + alpha_h h
        SSM:    h = d - (v_h T_h + CZ),           b = min(0, dd/dt) + alpha_s h
        PFL:    (a speed bound, "h" = v_max[j])   b = min(0, dd/dt) + v_max[j]

    (``v_h`` :func:`_capsule_speed`, held over the step; the SSM row is ``d >= S_p`` of
    :func:`filters.iso15066.protective_separation` with ``v_r = -dd/dq q_dot``, see
    :class:`SSMBarrier`; the PFL row bounds the robot's speed towards the region, ``-dd/dq
    q_dot``, so that with the person's approach it stays within ``v_max[j]``.)

    A pair is within the cut-off when ``d < max(D_h, S_j) + cutoff`` (``S_j = v_h T_h + CZ``
    with SSM); the guiding capsules (``hg[j]``) have none at all (``n_guided < 0``) or none
    with the last ``n_guided`` robot
    capsules. Pair ``p`` (in the order j, then i) writes rows ``rows[f] + p`` of each family
    ``f`` (-1: off) while ``p < cap``; the rows from the count to ``cap`` get ``G = 0, b = 0``.
    Returns ``(pairs within the cut-off, min human h, min d [m], min SSM h)`` (+inf if none)."""
    D_h, alpha_h, cutoff, n_guided = prm[0], prm[1], prm[2], int(prm[3])
    ssm, T_h, alpha_s, CZ = prm[4] != 0.0, prm[5], prm[6], prm[7]
    c, m = rc.shape[0], hc.shape[0]
    count = 0
    h_min = dist = h_ssm = math.inf
    for j in range(m):
        i_end = c if not hg[j] else (0 if n_guided < 0 else c - n_guided)
        S_j = _capsule_speed(hvel, j) * T_h + CZ if ssm else -math.inf
        thr = (S_j if S_j > D_h else D_h) + cutoff
        bx, by, bz = _mid(hc, j, 0), _mid(hc, j, 1), _mid(hc, j, 2)
        reach_j = _half_length(hc, j) + hr[j] + thr
        for i in range(i_end):
            # a bound first: the segments' midpoints less their half lengths and radii
            ax, ay, az = _mid(rc, i, 0) - bx, _mid(rc, i, 1) - by, _mid(rc, i, 2) - bz
            reach = reach_j + _half_length(rc, i) + rr[i]
            if ax * ax + ay * ay + az * az >= reach * reach:
                continue
            d, s, nx, ny, nz, dddt = capsule_pair(rc, rr, i, hc, hvel, hr, j)
            if not d < thr:
                continue
            h = d - D_h
            h_min = nanmin(h_min, h)
            dist = nanmin(dist, d)
            if ssm:
                h_ssm = nanmin(h_ssm, d - S_j)
            if count < cap:
                _pair_rows(rj, i, s, nx, ny, nz, dddt, h, alpha_h, d - S_j, alpha_s, v_max[j],
                           G, b, hv, rows, count)  # fmt: skip
            count += 1
    _zero_rows(G, b, hv, rows, count if count < cap else cap, cap, rj.shape[3])
    return count, h_min, dist, h_ssm


_OBSTACLE_FIELDS = ("point_radii", "obstacle_pos", "obstacle_vel")


class Barrier:
    """Base class: ``name``, the ``alpha`` gain, and the rows built from the numpy parts.

    Subclasses implement :meth:`n_rows`, :meth:`compute_barrier` (h, (m,)) and
    :meth:`compute_jacobian` (dh/dq, (m, n)); :meth:`compute_time_derivative` is 0 unless
    overridden. The filter calls :meth:`compute_rows`.
    """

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

    def compute_rows(self, state) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(G, h_rhs, h)``: ``G = -dh/dq`` (m, n), ``h_rhs = dh/dt + alpha h`` (m,) and the
        barrier values ``h`` (m,), fresh arrays."""
        h = np.asarray(self.compute_barrier(state), dtype=float)
        G = -np.asarray(self.compute_jacobian(state), dtype=float)
        return G, self.compute_time_derivative(state) + self.alpha * h, h

    def compute_qp_inequalities(self, state) -> tuple[np.ndarray, np.ndarray]:
        """Rows ``(G, h)`` over ``q_dot`` only: ``G q_dot <= h`` before slack (fresh arrays)."""
        G, rhs, _ = self.compute_rows(state)
        return G, rhs


class _CompiledBarrier(Barrier):
    """A standard barrier: its parts read from :meth:`compute_rows` (the compiled function)."""

    def _rows(self, state, alpha: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        raise NotImplementedError

    def compute_rows(self, state):
        G, rhs, h, _ = self._rows(state, self.alpha)
        return G, rhs, h

    def compute_barrier(self, state) -> np.ndarray:
        return self._rows(state, self.alpha)[2]

    def compute_jacobian(self, state) -> np.ndarray:
        return -self._rows(state, self.alpha)[0]

    def compute_time_derivative(self, state) -> np.ndarray:
        return self._rows(state, 0.0)[1]  # dh/dt + 0 h

    def minimum(self, state) -> float:
        """The smallest ``h`` (NaN if one is NaN)."""
        return self._rows(state, self.alpha)[3]


class ObstacleBarrier(_CompiledBarrier):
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

    def _rows(self, state, alpha):
        pts, pj = f64(state.points), f64(state.point_jacobians)
        k, n = pj.shape[0], pj.shape[2]
        G, b, h = np.zeros((k, n)), np.zeros(k), np.zeros(k)
        radii, p_obs, v_obs = (f64(getattr(state, f)) for f in _OBSTACLE_FIELDS)
        h_min, _ = obstacle_rows(
            pts, pj, radii, p_obs, v_obs, self.xi_s, self.D_min, alpha, G, b, 0, h
        )
        return G, b, h, h_min

    def minima(self, state) -> tuple[float, float]:
        """``(min h_i, smallest distance ||c_i - p_obs|| - r_i [m])``."""
        pts, radii, p_obs = f64(state.points), f64(state.point_radii), f64(state.obstacle_pos)
        return obstacle_minima(pts, radii, p_obs, self.xi_s, self.D_min)


class TableBarrier(_CompiledBarrier):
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

    def _rows(self, state, alpha):
        tp, tj = f64(state.table_points), f64(state.table_point_jacobians)
        c, n = tj.shape[0], tj.shape[2]
        G, b, h = np.zeros((c, n)), np.zeros(c), np.zeros(c)
        height = float(state.table_height)
        h_min = table_rows(tp, tj, height, self.margin, alpha, G, b, 0, h)
        return G, b, h, h_min


class JointLimitBarrier(_CompiledBarrier):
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
        self.scale = self.xi_l / (self.q_max - self.q_min)

    def n_rows(self, state) -> int:
        return self.q_min.shape[0]

    def _rows(self, state, alpha):
        n = self.q_min.shape[0]
        G, b, h = np.zeros((n, n)), np.zeros(n), np.zeros(n)
        q = f64(state.q)
        h_min = joint_limit_rows(q, self.q_min, self.q_max, self.scale, alpha, G, b, 0, h)
        return G, b, h, h_min


class GoalBarrier(_CompiledBarrier):
    """Goal position task (a task, not a safety row; h <= 0, the row pulls it up to 0)::

    h = -xi_p ||p - p_goal||^2,     dh/dq = -2 xi_p (p - p_goal)^T J[:3],     dh/dt = 0
    """

    name = "goal"

    def __init__(self, xi_p: float = 5.0, alpha: float = 1.0):
        super().__init__(alpha)
        self.xi_p = float(xi_p)

    def n_rows(self, state) -> int:
        return 1

    def _rows(self, state, alpha):
        J = f64(state.J)
        G, b, h = np.zeros((1, J.shape[1])), np.zeros(1), np.zeros(1)
        h_goal = goal_rows(f64(state.p), f64(state.goal_pos), J, self.xi_p, alpha, G, b, 0, h)
        return G, b, h, h_goal


#: the record's fields the human barriers read: the robot's capsules and the person's
HUMAN_FIELDS = (
    "robot_capsules", "robot_capsule_jacobians", "robot_capsule_radii", "human_capsules",
    "human_capsule_vel", "human_radii", "human_guiding",
)  # fmt: skip


class HumanBarrier(_CompiledBarrier):
    """The person's capsules against the robot's, one row per pair within the cut-off
    (:func:`human_rows`; ``d`` the distance between the two capsules' surfaces)::

        h = d - D_min                          [m]
        dh/dq = -n^T ((1 - s) J_a + s J_b)      the robot point's Jacobian (segment ends a, b)
        dh/dt = n^T ((1 - t) v_0 + t v_1)       the person's point's exact velocity

    Pairs within the cut-off: ``d < D_min + cutoff`` (with SSM, ``d < max(D_min, S_j) +
    cutoff``); others have no row. The guiding hand and forearm (``human_guiding``) touch the
    tool on purpose (they are the operator): by default (``guided_capsules`` None) they have no
    rows at all, as the environment leaves them out of its distance and cost; with an integer
    ``k`` they have none with the last ``k`` robot capsules of the record (the tool end) only,
    and rows with the others (0: rows with every capsule). Row count varies with the state
    (:meth:`n_rows`); the filter gives the family a fixed number of rows and fills the rest
    with ``0 <= 0``.

    ``ssm``: ``(T_r, T_s, C, Z_d, Z_r)`` of :class:`SSMBarrier` (they set the cut-off), or None;
    ``m_R`` [kg], ``contact_area`` [m^2] and ``speed_limits`` (region -> v_max [m/s], replacing
    Annex A's) for :class:`PFLBarrier` (:func:`filters.iso15066.region_limits`).
    """

    name = "human"
    _block = 0  # which of human_rows' families this object returns

    def __init__(
        self,
        D_min: float = 0.25,
        alpha: float = 1.0,
        cutoff: float = 0.3,
        guided_capsules: int | None = None,
        ssm: tuple[float, float, float, float, float] | None = None,
        m_R: float | None = None,
        contact_area: float | None = None,
        speed_limits: Mapping[str, float] | None = None,
    ):
        super().__init__(alpha)
        self.D_min, self.cutoff = float(D_min), float(cutoff)
        self.guided_capsules = None if guided_capsules is None else int(guided_capsules)
        self.ssm = None if ssm is None else tuple(float(v) for v in ssm)
        T_r, T_s, C, Z_d, Z_r = self.ssm if self.ssm is not None else (0.0, 1.0, 0.0, 0.0, 0.0)
        self.T_h, self.alpha_ssm, self.CZ = T_r + T_s, 1.0 / (T_r + 0.5 * T_s), C + Z_d + Z_r
        from .iso15066 import UR10E_EFFECTIVE_MASS, region_limits

        self.m_R = UR10E_EFFECTIVE_MASS if m_R is None else float(m_R)
        limits = region_limits(self.m_R, contact_area)
        self.region_speeds = {r: v for r, (_, _, v) in limits.items()}
        self.region_speeds.update(speed_limits or {})

    def params(self) -> np.ndarray:
        """:func:`human_rows`' ``prm`` (:data:`HUMAN_PARAMS`)."""
        ssm = 0.0 if self.ssm is None else 1.0
        return np.array(
            [self.D_min, self._alpha_human(), self.cutoff,
             -1.0 if self.guided_capsules is None else self.guided_capsules, ssm, self.T_h,
             self.alpha_ssm, self.CZ],
        )  # fmt: skip

    def _alpha_human(self) -> float:
        return self.alpha

    def speed_limits(self, state) -> np.ndarray:
        """PFL's ``v_max`` [m/s] of each human capsule, from its region (``human_regions``);
        raises :class:`~filters.exceptions.FilterInputError` for a region it does not know."""
        try:
            return np.array([self.region_speeds[str(r)] for r in state.human_regions], float)
        except KeyError as exc:
            from .exceptions import FilterInputError

            raise FilterInputError(
                f"state.human_regions has the unknown body region {exc.args[0]!r}; known: "
                f"{tuple(self.region_speeds)} (filters.iso15066.REGION_AREAS)"
            ) from None

    def _arrays(self, state) -> tuple:
        rc, rj, rr, hc, hvel, hr, hg = (getattr(state, f, None) for f in HUMAN_FIELDS)
        hc = f64(hc)
        hg = np.zeros(hc.shape[0], dtype=bool) if hg is None else np.asarray(hg, dtype=bool)
        return f64(rc), f64(rj), f64(rr), hc, f64(hvel), f64(hr), np.ascontiguousarray(hg)

    def _all(self, state, alpha: float, cap: int | None = None):
        """``(G, b, h, count, (min h, min d, min SSM h))`` of every family, ``cap`` rows each;
        ``alpha`` is this object's family's gain (SSM's ``alpha_s``, PFL's factor on v_max)."""
        rc, rj, rr, hc, hvel, hr, hg = self._arrays(state)
        prm = self.params()
        if self._block < 2:
            prm[1 if self._block == 0 else 6] = alpha
        n = rj.shape[3]
        v_max = np.zeros(hc.shape[0])
        if self._block == 2:
            v_max = self.speed_limits(state) if alpha == 1.0 else self.speed_limits(state) * alpha
        if cap is None:  # count first
            none = np.full(3, -1, dtype=np.int64)
            cap = human_rows(rc, rj, rr, hc, hvel, hr, hg, v_max, prm, np.zeros((0, n)),
                             np.zeros(0), none, 0, np.zeros(0))[0]  # fmt: skip
        G, b, h = np.zeros((3 * cap, n)), np.zeros(3 * cap), np.zeros(3 * cap)
        rows = np.array([0, cap, 2 * cap], dtype=np.int64)
        out = human_rows(rc, rj, rr, hc, hvel, hr, hg, v_max, prm, G, b, rows, cap, h)
        return G, b, h, out[0], out[1:]

    def n_rows(self, state) -> int:
        return int(self._all(state, self.alpha, 0)[3])

    def _rows(self, state, alpha):
        G, b, h, count, mins = self._all(state, alpha)
        blk = slice(self._block * count, (self._block + 1) * count)
        h_min = (mins[0], mins[2], float(np.min(h[blk], initial=math.inf)))[self._block]
        return G[blk], b[blk], h[blk], h_min

    def minima(self, state) -> tuple[float, float, float, int]:
        """``(min h, smallest distance d [m], min SSM h, pairs)`` over the pairs within the
        cut-off (+inf, 0 pairs if none)."""
        _, _, _, count, mins = self._all(state, self.alpha, 0)
        return mins[0], mins[1], mins[2], count


class SSMBarrier(HumanBarrier):
    """Speed and separation monitoring (ISO/TS 15066 5.5.4), one row per pair within the
    cut-off: the separation ``d`` keeps the protective separation distance of
    :func:`filters.iso15066.protective_separation`,
    ``S_p = v_h (T_r + T_s) + v_r (T_r + T_s / 2) + C + Z_d + Z_r``, as a CBF::

        h = d - S_j,   S_j = v_h T_h + CZ   (T_h = T_r + T_s, CZ = C + Z_d + Z_r)   [m]
        row: min(0, dh/dt) + dh/dq q_dot + h / T_v >= 0      (T_v = T_r + T_s / 2)

    (its ``alpha`` is ``1 / T_v``; ``compute_time_derivative`` gives ``min(0, dd/dt)``).

    ``v_r = -dd/dq q_dot`` is the robot's speed towards the person at the closest points, linear
    in ``q_dot``; times ``T_v`` the row is ``d >= S_j + T_v v_r - T_v min(0, dd/dt) >= S_p``: the
    ISO inequality with the robot's share of ``S_p`` read from the command itself (so the row
    is linear in ``q_dot``, and is a CBF with the class-K gain ``1 / T_v``: ``h >= 0`` is kept,
    and with it ``d >= S_p`` for the commanded speed). ``v_h`` is the capsule's largest point
    speed (:func:`_capsule_speed`: undirected, as ISO 13855's approach speed; it is held over
    the step, so dh/dt and dh/dq leave its own rate out). Only the person's approach counts
    (``min(0, dh/dt)``): a person moving away gives no credit. Simplifications: constant speeds
    over ``T_r + T_s``, the stopping distance ``S_s = v_r T_s / 2`` (constant deceleration), no
    separate sensor latency (put it in ``T_r``).
    """

    name = "ssm"
    _block = 1

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.alpha_human, self.alpha = self.alpha, self.alpha_ssm  # the gain 1 / T_v

    def _alpha_human(self) -> float:
        return self.alpha_human


class PFLBarrier(HumanBarrier):
    """Power and force limiting (ISO/TS 15066 Annex A.3.2), one row per pair within the
    cut-off: the robot's speed towards the person's capsule ``v_r = -dd/dq q_dot`` [m/s], with
    the person's approach, stays within the region's ``v_max``
    (:func:`filters.iso15066.speed_limit`: ``1/2 mu v_max^2 = E_max``)::

        row: -dd/dq q_dot <= v_max + min(0, dd/dt)

    so the transferable energy ``E = 1/2 mu v_rel^2`` of a contact at that pair stays within the
    region's limit (``E_max = F_T^2 / (2 K)``, or ``(p_T A)^2 / (2 K)``). ``v_rel`` is the
    closing speed of the two closest points, the robot's ``v_r`` less the person's
    ``dd/dt`` where the person approaches (no credit for a person moving away): a person
    approaching faster than ``v_max`` makes the row ask the robot to back off (with its slack,
    the QP stays feasible). In the base class's terms its "h" is ``v_max`` [m/s] (``alpha`` 1)
    and its "dh/dt" ``min(0, dd/dt)``.
    """

    name = "pfl"
    _block = 2

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.alpha_human, self.alpha = self.alpha, 1.0  # b = min(0, dd/dt) + 1 * v_max

    def _alpha_human(self) -> float:
        return self.alpha_human
