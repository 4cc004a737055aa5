"""The environment's per-step arithmetic, compiled (numba): each computation exists once, here.

* :func:`update_state`: the observation buffer's q, qd, p, goal - p, obstacle - p, and the
  points of the capsule segments closest to the obstacle centre with their distances.
* :func:`tcp_jacobian`: the TCP Jacobian (for the operator's force); :func:`jacobians`: that and
  the robot points' translational Jacobians (for ``robot_state()``). Both by MuJoCo's own formula
  (``mj_jac``, :func:`_point_jacobian`): ``jacp[:, i] = cdof_lin_i + cdof_ang_i x (point -
  subtree_com[root])`` and ``jacr[:, i] = cdof_ang_i`` over the point's body's dof chain, from
  ``data.cdof`` and ``data.subtree_com``.
* :func:`table_points`: each capsule's lowest surface point and the Jacobian of its segment's
  lower end (``robot_state(table_points=True)``); :func:`capsule_ends`: both ends of each
  capsule's segment and their Jacobians (the record's ``robot_capsules``, with a person).
* :func:`segment_params`: the closest points of two segments (their parameters);
  :func:`human_distances`: with it, each human capsule's distance to the robot's link capsules
  and the closing speed of the closest points (the person of ``envs.person``).
* :func:`clamp_setpoints`: the anti-wind-up clamp of the integral servos.
* :func:`add_inertial_wrench`: the tool's inertial wrench, added to the F/T reading. The sensor
  model's matrix products stay numpy's BLAS calls in the environment: a kernel would not
  reproduce their fused multiply-adds, and the closed loop with the filter turns a last-bit change
  of the wrench into a visibly different trajectory.

Why compiled: each is a dozen numpy calls on arrays of 3 to 30 entries (0.3-1 us apiece). With
the numpy/MuJoCo forms instead, the raw step took 44 us instead of 25 us and ``robot_state()``
6.7 us instead of 1.6 us; each kernel alone bought 4% (the Jacobians, but 4x on
``robot_state()``) to 53% (the state update) of the raw step (``scripts.env_speed.measure``, 3 x
10,000 steps, base 366ab7c with and without its kernels, interleaved in one run). The results
are bit-identical to the numpy forms (numpy's elementwise operations, its sums over 3 entries in
index order, MuJoCo's ``mju_cross``; no fused multiply-add): ``tests/test_env_kernels.py`` checks
them against numpy oracles and MuJoCo's ``mj_jac`` on many states.

numba is a dependency: :func:`kernels` compiles (or loads from numba's on-disk cache) on the first
environment, so that ``import envs`` stays light; without numba it raises ``ImportError``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any, Literal, NamedTuple

import numpy as np

__all__ = ["Kernels", "kernels"]


def update_state(qpos, qvel, tcp, goal, obs_pos, xpos, xmat, lo, half, radii, obs, P, dists):
    """Fill ``obs[0:21]`` and the points; returns the smallest distance (NaN if any is NaN).

    ``qpos, qvel`` (6,); ``tcp, goal, obs_pos`` (3,); ``xpos`` (ngeom, 3), ``xmat`` (ngeom, 9):
    the data's; ``lo``: the first geom of the point range; ``half, radii`` (r,): the segments'
    half lengths and radii (-inf for a geom of the range that is not a point); ``obs`` (30,) the
    observation buffer; outputs ``P`` (r, 3) the closest points, ``dists`` (r,) their distances
    ``||P_i - obs_pos|| - radii_i`` [m].
    """
    for i in range(6):
        obs[i] = qpos[i]
        obs[6 + i] = qvel[i]
    p0, p1, p2 = tcp[0], tcp[1], tcp[2]
    o0, o1, o2 = obs_pos[0], obs_pos[1], obs_pos[2]
    obs[12] = p0
    obs[13] = p1
    obs[14] = p2
    obs[15] = goal[0] - p0
    obs[16] = goal[1] - p1
    obs[17] = goal[2] - p2
    obs[18] = o0 - p0
    obs[19] = o1 - p1
    obs[20] = o2 - p2
    best = math.inf
    nan = False
    for i in range(half.shape[0]):
        g = lo + i
        c0, c1, c2 = xpos[g, 0], xpos[g, 1], xpos[g, 2]
        a0, a1, a2 = xmat[g, 2], xmat[g, 5], xmat[g, 8]  # the segment's axis (local z)
        s = (o0 - c0) * a0 + (o1 - c1) * a1 + (o2 - c2) * a2  # projection on the axis,
        h = half[i]
        if s > h:  # clipped to the segment as np.minimum / np.maximum (NaN stays NaN)
            s = h
        if s < -h:
            s = -h
        q0, q1, q2 = a0 * s + c0, a1 * s + c1, a2 * s + c2
        P[i, 0] = q0
        P[i, 1] = q1
        P[i, 2] = q2
        e0, e1, e2 = q0 - o0, q1 - o1, q2 - o2
        d = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2) - radii[i]
        dists[i] = d
        if d != d:
            nan = True
        elif d < best:
            best = d
    return math.nan if nan else best


def _point_jacobian(cdof, com, x0, x1, x2, last_dof, dof_parent, jacp, jacr, has_r):
    """``mj_jac`` for the point ``x`` on a body whose dof chain ends at ``last_dof``."""
    nv = jacp.shape[1]
    for j in range(nv):
        jacp[0, j] = 0.0
        jacp[1, j] = 0.0
        jacp[2, j] = 0.0
        if has_r:
            jacr[0, j] = 0.0
            jacr[1, j] = 0.0
            jacr[2, j] = 0.0
    f0, f1, f2 = x0 - com[0], x1 - com[1], x2 - com[2]  # offset from the subtree's CoM
    i = last_dof
    while i >= 0:
        w0, w1, w2 = cdof[i, 0], cdof[i, 1], cdof[i, 2]
        if has_r:
            jacr[0, i] = w0
            jacr[1, i] = w1
            jacr[2, i] = w2
        jacp[0, i] = cdof[i, 3] + (w1 * f2 - w2 * f1)
        jacp[1, i] = cdof[i, 4] + (w2 * f0 - w0 * f2)
        jacp[2, i] = cdof[i, 5] + (w0 * f1 - w1 * f0)
        i = dof_parent[i]


def tcp_jacobian(cdof, subtree_com, dof_parent, tcp, tcp_dof, tcp_root, J):
    """The TCP Jacobian ``J`` (6, nv), rows [linear; angular] (``mj_jacSite``'s values).

    ``cdof`` (nv, 6), ``subtree_com`` (nbody, 3), ``dof_parent`` (nv,): the data's and the
    model's; ``tcp`` (3,) the TCP, on a body whose dof chain ends at ``tcp_dof`` and whose root
    body is ``tcp_root``.
    """
    com = subtree_com[tcp_root]
    _point_jacobian(cdof, com, tcp[0], tcp[1], tcp[2], tcp_dof, dof_parent, J[:3], J[3:], True)


def jacobians(
    cdof,
    subtree_com,
    dof_parent,
    tcp,
    tcp_dof,
    tcp_root,
    P_r,
    rows,
    last_dof,
    root,
    J,
    points,
    pjac,
):
    """The TCP Jacobian ``J`` (as :func:`tcp_jacobian`), the robot points ``points`` (k, 3) =
    ``P_r[rows]`` and their translational Jacobians ``pjac`` (k, 3, nv) (``mj_jac``'s values) in
    one call: row 0 is the TCP, whose ``J[:3]`` is copied.

    The first six arguments are :func:`tcp_jacobian`'s; ``P_r`` (r, 3): the points of
    :func:`update_state`; ``rows`` (k,) the record's rows in it, ``last_dof``, ``root`` (k,) per
    point: its body's dof chain end and root body.
    """
    tcp_jacobian(cdof, subtree_com, dof_parent, tcp, tcp_dof, tcp_root, J)
    nv = J.shape[1]
    for i in range(rows.shape[0]):
        r = rows[i]
        x0, x1, x2 = P_r[r, 0], P_r[r, 1], P_r[r, 2]
        points[i, 0] = x0
        points[i, 1] = x1
        points[i, 2] = x2
        if i == 0:
            for a in range(3):
                for j in range(nv):
                    pjac[0, a, j] = J[a, j]
        else:
            com = subtree_com[root[i]]
            _point_jacobian(cdof, com, x0, x1, x2, last_dof[i], dof_parent, pjac[i], pjac[i], False)


def table_points(
    xpos, xmat, geoms, half, radii, cdof, subtree_com, dof_parent, last_dof, root, tpoints, tjac
):
    """Each capsule's lowest surface point ``tpoints`` (c, 3) and the Jacobian ``tjac``
    (c, 3, nv) of its segment's lower end: ``geoms`` (c,) the capsules' geom ids, ``half``,
    ``radii`` (c,) their half lengths and radii, ``last_dof``, ``root`` (c,) their bodies' dof
    chain ends and root bodies; ``xpos``, ``xmat`` the data's geom frames."""
    for i in range(geoms.shape[0]):
        g = geoms[i]
        sign = -half[i] if xmat[g, 8] >= 0.0 else half[i]  # towards the lower end
        e0 = xmat[g, 2] * sign + xpos[g, 0]
        e1 = xmat[g, 5] * sign + xpos[g, 1]
        e2 = xmat[g, 8] * sign + xpos[g, 2]
        tpoints[i, 0] = e0
        tpoints[i, 1] = e1
        tpoints[i, 2] = e2 - radii[i]
        _point_jacobian(
            cdof, subtree_com[root[i]], e0, e1, e2, last_dof[i], dof_parent, tjac[i], tjac[i], False
        )


def capsule_ends(xpos, xmat, geoms, half, cdof, subtree_com, dof_parent, last_dof, root, ends, jac):
    """The capsules' segment end points ``ends`` (c, 2, 3) (``-half``, ``+half`` along the geom's
    z axis) and their translational Jacobians ``jac`` (c, 2, 3, nv) (``mj_jac``'s values; the
    arguments as :func:`table_points`'), for the filter's rows with the person."""
    for i in range(geoms.shape[0]):
        g = geoms[i]
        for e in range(2):
            sign = -half[i] if e == 0 else half[i]
            e0 = xmat[g, 2] * sign + xpos[g, 0]
            e1 = xmat[g, 5] * sign + xpos[g, 1]
            e2 = xmat[g, 8] * sign + xpos[g, 2]
            ends[i, e, 0] = e0
            ends[i, e, 1] = e1
            ends[i, e, 2] = e2
            _point_jacobian(
                cdof, subtree_com[root[i]], e0, e1, e2, last_dof[i], dof_parent, jac[i, e],
                jac[i, e], False,
            )  # fmt: skip


def _clamp01(x):
    """x clipped to [0, 1]."""
    if x < 0.0:
        return 0.0
    if x > 1.0:
        return 1.0
    return x


def segment_params(a0x, a0y, a0z, a1x, a1y, a1z, b0x, b0y, b0z, b1x, b1y, b1z):
    """``(s, t)`` in [0, 1]: the points ``a0 + s (a1 - a0)`` and ``b0 + t (b1 - b0)`` closest to
    each other (C. Ericson, "Real-Time Collision Detection", 2005, sec. 5.1.9). A zero-length
    segment is its point; parallel segments (``a e - b^2 <= 1e-12 a e``) take s = 0 first, then
    the t of it, then the s of that t: a closest pair among the many."""
    d1x, d1y, d1z = a1x - a0x, a1y - a0y, a1z - a0z
    d2x, d2y, d2z = b1x - b0x, b1y - b0y, b1z - b0z
    rx, ry, rz = a0x - b0x, a0y - b0y, a0z - b0z
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    eps = 1e-24
    if a <= eps and e <= eps:
        return 0.0, 0.0
    if a <= eps:
        return 0.0, _clamp01(f / e)
    c = d1x * rx + d1y * ry + d1z * rz
    if e <= eps:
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


def human_distances(
    xpos,
    xmat,
    geoms,
    half,
    radii,
    bodies,
    roots,
    subtree_com,
    cvel,
    caps,
    caps_vel,
    caps_r,
    region,
    guiding,
    dist,
    speed,
    region_dist,
):
    """Returns ``(smallest distance [m], largest closing speed [m/s])`` over the human capsules
    that are not ``guiding`` (m,) (+inf and 0 if none), and fills ``region_dist`` (r,) with the
    smallest distance per body region (``region`` (m,): each capsule's index in it; +inf for a
    region without a capsule that counts). Per capsule j (``caps`` (m, 2, 3) end points [m],
    ``caps_vel`` their velocities [m/s], ``caps_r`` (m,) radii): ``dist[j]`` the smallest
    surface distance to the robot's link capsules [m], ``speed[j]`` the largest closing speed of
    a pair's closest points along their separation [m/s] (``(v_robot - v_human) . n``, n from
    the robot's point to the person's; the norm of the relative velocity for points that
    coincide).

    Robot capsule i: geom ``geoms[i]`` (``xpos``, ``xmat`` the data's geom frames: the segment
    along local z, ``half[i]`` its half length, ``radii[i]`` its radius) on body ``bodies[i]``,
    whose velocity ``cvel[bodies[i]]`` [rot; lin] is about ``subtree_com[roots[i]]`` (its root
    body's subtree CoM, MuJoCo's convention). A human point moves as the linear blend of its
    end points' velocities.
    """
    for j in range(caps.shape[0]):
        b0x, b0y, b0z = caps[j, 0, 0], caps[j, 0, 1], caps[j, 0, 2]
        b1x, b1y, b1z = caps[j, 1, 0], caps[j, 1, 1], caps[j, 1, 2]
        best = math.inf
        fastest = -math.inf
        for i in range(geoms.shape[0]):
            g = geoms[i]
            h = half[i]
            ax, ay, az = xmat[g, 2] * h, xmat[g, 5] * h, xmat[g, 8] * h
            cx, cy, cz = xpos[g, 0], xpos[g, 1], xpos[g, 2]
            s, t = segment_params(
                cx - ax, cy - ay, cz - az, cx + ax, cy + ay, cz + az, b0x, b0y, b0z, b1x, b1y, b1z
            )
            px = cx - ax + 2.0 * s * ax  # the robot's point
            py = cy - ay + 2.0 * s * ay
            pz = cz - az + 2.0 * s * az
            qx = b0x + t * (b1x - b0x)  # the person's
            qy = b0y + t * (b1y - b0y)
            qz = b0z + t * (b1z - b0z)
            nx, ny, nz = qx - px, qy - py, qz - pz
            n = math.sqrt(nx * nx + ny * ny + nz * nz)
            d = n - radii[i] - caps_r[j]
            if d < best:
                best = d
            v = _closing_speed(
                cvel, bodies[i], subtree_com, roots[i], px, py, pz, caps_vel, j, t, nx, ny, nz, n
            )
            if v > fastest:
                fastest = v
        dist[j] = best
        speed[j] = fastest
    return _region_minima(dist, speed, region, guiding, region_dist)


def _closing_speed(cvel, k, subtree_com, r, px, py, pz, caps_vel, j, t, nx, ny, nz, n):
    """The closing speed of robot point p (on body ``k``, its velocity about
    ``subtree_com[r]``) and the point at ``t`` of human capsule ``j``, along ``(nx, ny, nz)``
    (of norm ``n``; the relative speed's norm for ``n = 0``) [m/s]."""
    wx, wy, wz = cvel[k, 0], cvel[k, 1], cvel[k, 2]
    fx, fy, fz = px - subtree_com[r, 0], py - subtree_com[r, 1], pz - subtree_com[r, 2]
    vx = cvel[k, 3] + (wy * fz - wz * fy) - ((1.0 - t) * caps_vel[j, 0, 0] + t * caps_vel[j, 1, 0])
    vy = cvel[k, 4] + (wz * fx - wx * fz) - ((1.0 - t) * caps_vel[j, 0, 1] + t * caps_vel[j, 1, 1])
    vz = cvel[k, 5] + (wx * fy - wy * fx) - ((1.0 - t) * caps_vel[j, 0, 2] + t * caps_vel[j, 1, 2])
    if n > 0.0:
        return (vx * nx + vy * ny + vz * nz) / n
    return math.sqrt(vx * vx + vy * vy + vz * vz)


def _region_minima(dist, speed, region, guiding, region_dist):
    """``(smallest distance, largest closing speed)`` over the capsules not ``guiding``, and
    ``region_dist`` filled with the smallest distance per region (+inf for none)."""
    for r in range(region_dist.shape[0]):
        region_dist[r] = math.inf
    dmin, vmax = math.inf, 0.0
    for j in range(dist.shape[0]):
        if guiding[j]:
            continue
        if dist[j] < region_dist[region[j]]:
            region_dist[region[j]] = dist[j]
        if dist[j] < dmin:
            dmin = dist[j]
        if speed[j] > vmax:
            vmax = speed[j]
    return dmin, vmax


def _unit_rate(x, y, z, dx, dy, dz):
    """``u = v / |v|`` and ``du/dt`` for v = (x, y, z) moving at (dx, dy, dz), and ``|v|``."""
    n = math.sqrt(x * x + y * y + z * z)
    ux, uy, uz = x / n, y / n, z / n
    p = ux * dx + uy * dy + uz * dz
    return ux, uy, uz, (dx - p * ux) / n, (dy - p * uy) / n, (dz - p * uz) / n, n


def arm_capsules(S, S_v, T, T_v, pole, L1, L2, h, tip, sat, row, ends, vel):
    """One arm's capsules (upper arm, forearm, hand: rows ``row..row+2`` of ``ends`` (m, 2, 3)
    [m] and of their velocities ``vel`` [m/s]) from the shoulder ``S``, the grip target ``T``
    (3,) [m], their velocities ``S_v``, ``T_v`` [m/s] and the elbow's ``pole`` direction (3,):
    the two-link inverse kinematics of ``envs.person`` with ``L1`` shoulder-elbow and ``L2``
    elbow-grip [m], the elbow's distance saturated (tanh) beyond ``sat`` of the reach, the hand
    (``h`` half its length, ``tip`` its segment beyond the grip [m]) continuing the forearm.
    Velocities by the chain rule, exact."""
    reach = L1 + L2
    rvx, rvy, rvz = T_v[0] - S_v[0], T_v[1] - S_v[1], T_v[2] - S_v[2]
    ux, uy, uz, uvx, uvy, uvz, dist = _unit_rate(
        T[0] - S[0], T[1] - S[1], T[2] - S[2], rvx, rvy, rvz
    )
    f = dist / reach
    if f <= sat:
        s, ds = f, 1.0
    else:
        k = 1.0 - sat
        th = math.tanh((f - sat) / k)
        s, ds = sat + k * th, 1.0 - th * th
    de = reach * s  # the elbow triangle's base, saturated
    de_v = ds * (ux * rvx + uy * rvy + uz * rvz)
    c = L1 * L1 - L2 * L2
    a = (c + de * de) / (2.0 * de)  # from the shoulder along u to the elbow's circle
    a_v = de_v * (0.5 - c / (2.0 * de * de))
    rho = math.sqrt(max(L1 * L1 - a * a, 1e-12))  # the circle's radius
    rho_v = -a * a_v / rho
    pu = pole[0] * ux + pole[1] * uy + pole[2] * uz
    puv = pole[0] * uvx + pole[1] * uvy + pole[2] * uvz
    wx, wy, wz, wvx, wvy, wvz, _ = _unit_rate(
        pole[0] - pu * ux,
        pole[1] - pu * uy,
        pole[2] - pu * uz,
        -(puv * ux + pu * uvx),
        -(puv * uy + pu * uvy),
        -(puv * uz + pu * uvz),
    )
    E = (S[0] + a * ux + rho * wx, S[1] + a * uy + rho * wy, S[2] + a * uz + rho * wz)
    E_v = (
        S_v[0] + a_v * ux + a * uvx + rho_v * wx + rho * wvx,
        S_v[1] + a_v * uy + a * uvy + rho_v * wy + rho * wvy,
        S_v[2] + a_v * uz + a * uvz + rho_v * wz + rho * wvz,
    )
    ex, ey, ez, evx, evy, evz, _ = _unit_rate(
        T[0] - E[0], T[1] - E[1], T[2] - E[2], T_v[0] - E_v[0], T_v[1] - E_v[1], T_v[2] - E_v[2]
    )
    e = (ex, ey, ez)
    e_v = (evx, evy, evz)
    for i in range(3):
        wrist = T[i] - h * e[i]
        wrist_v = T_v[i] - h * e_v[i]
        ends[row, 0, i] = S[i]
        vel[row, 0, i] = S_v[i]
        ends[row, 1, i] = E[i]
        vel[row, 1, i] = E_v[i]
        ends[row + 1, 0, i] = E[i]
        vel[row + 1, 0, i] = E_v[i]
        ends[row + 1, 1, i] = wrist
        vel[row + 1, 1, i] = wrist_v
        ends[row + 2, 0, i] = wrist
        vel[row + 2, 0, i] = wrist_v
        ends[row + 2, 1, i] = T[i] + tip * e[i]
        vel[row + 2, 1, i] = T_v[i] + tip * e_v[i]


def body_capsules(
    base, base_v, frame, rel_r, rel_r_v, rel_l, rel_l_v, side, w, dw, gpos, gvel, dims, ends, vel
):
    """The person's eight capsules (``envs.person.CAPSULES``' order) into ``ends`` (8, 2, 3) [m]
    and their velocities ``vel`` [m/s]; returns nothing, ``envs.person.Person.capsules`` flags
    the guiding ones.

    ``base``, ``base_v`` (3,): the floor point and its velocity; ``frame`` (3, 3): the person's
    axes as rows (forward, left, up); ``rel_r``, ``rel_l`` (3,) and their rates: the hands' grip
    targets in that frame, relative to the base; ``side`` (0 right, 1 left, -1 none): the hand
    drawn to ``gpos`` (moving at ``gvel``) with weight ``w`` (rate ``dw``); ``dims``: torso low,
    torso high, head low, head high (heights [m]), shoulder half width, then
    :func:`arm_capsules`' ``L1, L2, h, tip, sat``, then the elbow pole's outward part.
    """
    for k in range(2):  # the trunk and the head translate with the base
        for e in range(2):
            for i in range(3):
                ends[k, e, i] = base[i]
                vel[k, e, i] = base_v[i]
        ends[k, 0, 2] += dims[2 * k]
        ends[k, 1, 2] += dims[2 * k + 1]
    S = np.empty(3)
    T = np.empty(3)
    T_v = np.empty(3)
    pole = np.empty(3)
    for arm in range(2):
        out = 1.0 if arm == 1 else -1.0  # +y of the frame is the person's left
        rel, rel_v = (rel_l, rel_l_v) if arm == 1 else (rel_r, rel_r_v)
        for i in range(3):
            S[i] = base[i] + out * dims[4] * frame[1, i] + dims[1] * frame[2, i]
            x = base[i] + rel[0] * frame[0, i] + rel[1] * frame[1, i] + rel[2] * frame[2, i]
            v = base_v[i] + rel_v[0] * frame[0, i] + rel_v[1] * frame[1, i] + rel_v[2] * frame[2, i]
            if arm == side and w > 0.0:
                v = (1.0 - w) * v + w * gvel[i] + dw * (gpos[i] - x)
                x = (1.0 - w) * x + w * gpos[i]
            T[i] = x
            T_v[i] = v
            pole[i] = dims[10] * out * frame[1, i] - frame[2, i]
        arm_capsules(
            S,
            base_v,
            T,
            T_v,
            pole,
            dims[5],
            dims[6],
            dims[7],
            dims[8],
            dims[9],
            2 + 3 * arm,
            ends,
            vel,
        )


def clamp_setpoints(qpos, act, margin):
    """Each integral servo's setpoint ``act[i]`` (6,) into ``qpos[i] +- margin[i]`` [rad]."""
    for i in range(6):
        lo, hi = qpos[i] - margin[i], qpos[i] + margin[i]
        if act[i] < lo:
            act[i] = lo
        elif act[i] > hi:
            act[i] = hi


def add_inertial_wrench(acc, mass, gravity, com, tcp, omega, R, inertia, w):
    """The tool's inertial wrench, added to the wrench ``w`` (6,) [force; torque about the TCP]:
    ``w[:3] += f`` with ``f = mass (acc[3:] + gravity)`` and ``w[3:] += (com - tcp) x f +
    I alpha + omega x I omega`` (Newton-Euler about the CoM ``com``), where ``acc`` (6,)
    [rot; lin] is its acceleration at the CoM (MuJoCo's, which carries -g), ``alpha = acc[:3]``,
    ``omega`` (3,) its angular velocity and ``I = R diag(inertia) R^T`` its inertia in the world
    frame, ``R`` (9,) the principal axes' orientation (row-major, MuJoCo's ``ximat``)."""
    fx = mass * (acc[3] + gravity[0])
    fy = mass * (acc[4] + gravity[1])
    fz = mass * (acc[5] + gravity[2])
    rx, ry, rz = com[0] - tcp[0], com[1] - tcp[1], com[2] - tcp[2]
    # I alpha and I omega: R (inertia * (R^T v)), in the principal frame and back
    ax, ay, az = acc[0], acc[1], acc[2]
    wx, wy, wz = omega[0], omega[1], omega[2]
    i0, i1, i2 = inertia[0], inertia[1], inertia[2]
    b0 = i0 * (R[0] * ax + R[3] * ay + R[6] * az)
    b1 = i1 * (R[1] * ax + R[4] * ay + R[7] * az)
    b2 = i2 * (R[2] * ax + R[5] * ay + R[8] * az)
    c0 = i0 * (R[0] * wx + R[3] * wy + R[6] * wz)
    c1 = i1 * (R[1] * wx + R[4] * wy + R[7] * wz)
    c2 = i2 * (R[2] * wx + R[5] * wy + R[8] * wz)
    lx = R[0] * c0 + R[1] * c1 + R[2] * c2  # I omega, world frame
    ly = R[3] * c0 + R[4] * c1 + R[5] * c2
    lz = R[6] * c0 + R[7] * c1 + R[8] * c2
    w[0] += fx
    w[1] += fy
    w[2] += fz
    w[3] += ry * fz - rz * fy + (R[0] * b0 + R[1] * b1 + R[2] * b2) + (wy * lz - wz * ly)
    w[4] += rz * fx - rx * fz + (R[3] * b0 + R[4] * b1 + R[5] * b2) + (wz * lx - wx * lz)
    w[5] += rx * fy - ry * fx + (R[6] * b0 + R[7] * b1 + R[8] * b2) + (wx * ly - wy * lx)


class Kernels(NamedTuple):
    """The compiled functions of this module, by name."""

    update_state: Callable[..., float]
    tcp_jacobian: Callable[..., None]
    jacobians: Callable[..., None]
    table_points: Callable[..., None]
    capsule_ends: Callable[..., None]
    clamp_setpoints: Callable[..., None]
    add_inertial_wrench: Callable[..., None]
    segment_params: Callable[..., tuple[float, float]]
    human_distances: Callable[..., tuple[float, float]]
    arm_capsules: Callable[..., None]
    body_capsules: Callable[..., None]


@functools.cache
def kernels() -> Kernels:
    """The compiled functions, made on the first call: loaded from numba's on-disk cache, or
    compiled (a few seconds) after an install or an edit of this file."""
    try:
        import numba
        from numba import types as t
    except ImportError as exc:  # numba is a dependency
        raise ImportError(
            "the environment needs numba (a dependency of collab-ur10e): pip install numba"
        ) from exc

    def jit(sig: Any, fn: Callable[..., Any], inline: Literal["never", "always"] = "never") -> Any:
        return numba.njit(sig, cache=True, nogil=True, error_model="numpy", inline=inline)(fn)

    f8, i8, b1, none = t.float64, t.int64, t.boolean, t.none
    v, va = t.Array(f8, 1, "C"), t.Array(f8, 1, "A")
    m2, m2a = t.Array(f8, 2, "C"), t.Array(f8, 2, "A")
    m3 = t.Array(f8, 3, "C")
    iv = t.Array(i8, 1, "C")
    # A kernel resolves the module globals it calls when it is compiled: the callees first, as
    # compiled functions inlined into their callers (and tcp_jacobian a kernel of its own too).
    global _point_jacobian, tcp_jacobian, _clamp01, segment_params, _unit_rate, arm_capsules
    global _closing_speed, _region_minima
    _point_jacobian = jit(none(m2, va, f8, f8, f8, i8, iv, m2a, m2a, b1), _point_jacobian, "always")
    tcp_jacobian = jit(none(m2, m2, iv, v, i8, i8, m2), tcp_jacobian, "always")
    _clamp01 = jit(f8(f8), _clamp01, "always")
    segment_params = jit(t.UniTuple(f8, 2)(*(f8,) * 12), segment_params, "always")
    _unit_rate = jit(t.UniTuple(f8, 7)(*(f8,) * 6), _unit_rate, "always")
    bv = t.Array(t.boolean, 1, "C")
    _closing_speed = jit(
        f8(m2, i8, m2, i8, f8, f8, f8, m3, i8, f8, f8, f8, f8, f8), _closing_speed, "always"
    )
    _region_minima = jit(t.UniTuple(f8, 2)(v, v, iv, bv, v), _region_minima, "always")
    arm_capsules = jit(none(v, v, v, v, v, f8, f8, f8, f8, f8, i8, m3, m3), arm_capsules, "always")
    return Kernels(
        update_state=jit(f8(v, v, v, v, v, m2, m2, i8, v, v, v, m2, v), update_state),
        tcp_jacobian=tcp_jacobian,
        jacobians=jit(none(m2, m2, iv, v, i8, i8, m2, iv, iv, iv, m2, m2, m3), jacobians),
        table_points=jit(none(m2, m2, iv, v, v, m2, m2, iv, iv, iv, m2, m3), table_points),
        capsule_ends=jit(
            none(m2, m2, iv, v, m2, m2, iv, iv, iv, m3, t.Array(f8, 4, "C")), capsule_ends
        ),
        clamp_setpoints=jit(none(v, v, v), clamp_setpoints),
        add_inertial_wrench=jit(none(v, f8, v, v, v, v, v, v, v), add_inertial_wrench),
        segment_params=segment_params,
        human_distances=jit(
            t.UniTuple(f8, 2)(m2, m2, iv, v, v, iv, iv, m2, m2, m3, m3, v, iv, bv, v, v, v),
            human_distances,
        ),
        arm_capsules=arm_capsules,
        body_capsules=jit(none(v, v, m2, v, v, v, v, i8, f8, f8, v, v, v, m3, m3), body_capsules),
    )
