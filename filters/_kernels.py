"""Compiled kernels (numba) of the filter's fast path: one step's arithmetic in two calls.

:meth:`filters.core.SafetyFilter.step` spends most of its time in Python/numpy calls on arrays of
6 to 20 entries (each call 0.5-1.5 us). For the standard barriers (``ObstacleBarrier``,
``JointLimitBarrier``, ``GoalBarrier``) the same arithmetic runs here, compiled:

* :func:`_build_step` (before the solve) replaces ``SafetyFilter._check_state`` (shapes, ``dt``,
  finiteness: it only *detects*; the Python checks then raise or name the field),
  ``SafetyFilter._wrench`` for a finite sample without stale detection,
  ``VariableAdmittance.integrate``, ``VariableAdmittance.joint_velocity`` / ``dls_solve`` (its
  square fast path: LU inverse, Frobenius test), ``EnergyTank.power_coefficients`` and
  ``SafetyFilter.build`` (``QPAssembler.set_objective``, the barriers' ``write_rows``,
  ``set_passivity``), and computes the report's summary scalars (``_summary``).
* :func:`_finish_step` (after the solve) replaces ``QPAssembler.check``,
  ``QPAssembler.answer_summary``, ``SafetyFilter._no_worse_than_stopping``, the clip into the
  bounds and the passivity repair of ``SafetyFilter.step``,
  ``VariableAdmittance.clamp_to_realised`` and ``EnergyTank.update``.
* :func:`_daqp_inputs` replaces the numpy calls of ``DaqpBackend.solve`` (bounds to DAQP's
  1e30, row scaling, whether P and blower changed); :func:`_piqp_reduce` and
  :func:`_piqp_expand` give ``PiqpBackend`` the QP without the rows the bounds imply (and their
  slacks), and the full answer back.

The filter calls :func:`_build_packed` and :func:`_finish_packed`: the two step kernels with the
filter's arrays in three buffers (each argument costs a call ~50 ns), the first one also running
:func:`_daqp_inputs` when the solver is DAQP and the bounds are constant
(``DaqpBackend.solve_prepared`` then solves). With table rows (``FilterConfig.table_margin``)
it calls :func:`_build_packed_table` instead: ``SafetyFilter._check_table``'s checks (detect
only), :func:`_build_packed`, ``TableBarrier.write_rows`` and the smallest table value, then
DAQP's inputs; :func:`_finish_packed` needs nothing new (the table rows are soft rows like the
others). :func:`_table_minimum` gives ``SafetyFilter.evaluate`` its ``cbf["table"]``.

Whenever a kernel meets anything but the common case (a bad input, a non-finite wrench, a
Jacobian near a singularity, an answer that fails the check) it returns a code without having
changed the filter's state, and the Python code (the reference, kept) takes over; the tests
compare every kernel with it (``tests/test_kernels.py``). The operations follow the Python
code's order; results agree to rounding (matrix products may sum in another order than BLAS).

Compiled on first use with explicit signatures (C-contiguous float64 arrays), cached on disk
(``cache=True``): an input of another type or layout raises ``TypeError`` at the call, before
anything runs, and the caller takes the Python path; no compilation ever happens mid-run.
"""

from __future__ import annotations

import math

import numpy as np

from .tank import A_NEGLIGIBLE  # a module global: a compile-time constant for numba

__all__ = ["kernels", "BUILD_PARAMS", "FINISH_PARAMS"]

# _build_step return codes
OK = 0
BAD_NOMINAL = 1  # q_dot_nominal: wrong shape or not finite (the Python check raises)
BAD_STATE = 2  # a state shape, dt or a non-finite entry (the Python check raises or names it)
NEED_WRENCH = 3  # a non-finite wrench sample or stale detection on: SafetyFilter._wrench
NEED_DLS = 4  # J not square or possibly near a singularity: dls_solve (SVD)
# _finish_step return code besides OK
NOT_ACCEPTED = 1  # x non-finite, a row violated by more than tol, or worse than stopping

# _daqp_inputs flags
DAQP_SCALED = 1  # a row was scaled: pass Gs
DAQP_NEW_H = 2  # P differs from the last one passed (or is not diagonal): pass H
DAQP_NEW_BL = 4  # an entry of blower changed: pass blower

# _build_step modes
MODE_FULL = 0  # wrench from the state
MODE_GIVEN_F = 1  # F_adm, F_tank given (SafetyFilter._wrench ran)
MODE_GIVEN_F_JV = 2  # ... and jv = J^+ v_a given (dls_solve ran)
MODE_DAQP = 4  # added to a mode (_build_packed): also DAQP's inputs (DaqpBackend.solve_prepared)

#: names of the entries of _build_step's ``prm`` (float64) in order
BUILD_PARAMS = (
    "dt",
    "xi_s",
    "D_min",
    "alpha_obstacle",
    "alpha_joint_limits",
    "xi_p",
    "alpha_goal",
    "K_rep",
    "D_star",
    "dls_threshold",
    "dls_damping",
    "kappa",
    "W_max",
    "T",
    "eps",
    "goal_task",
    "stale_detection",
)
#: names of the entries of _finish_step's ``prm`` (float64) in order
FINISH_PARAMS = (
    "residual_tol",
    "use_tank",
    "eps",
    "T",
    "T_max",
    "anti_windup",
    "dropout",
    "slack_weight_sum",
    "W",
)
_N_FINISH = len(FINISH_PARAMS)

_D_FLOOR = 1e-3  # filters.admittance.D_FLOOR

# The packed kernels (_build_packed, _finish_packed: what SafetyFilter._step_fast calls) take
# the filter's arrays as three buffers instead of 20 arguments (each argument costs the call
# ~60 ns): ``flat`` (the QPAssembler's arrays, filters.qp.FLAT_FIELDS), ``fp`` (float64: the
# kernels' parameters, scratch and outputs) and ``ib`` (int64: this header, then the rows and
# the spans of _finish_step). Made by pack_layout.
IB_N, IB_NX, IB_M2, IB_NS, IB_NFAM, IB_NROWS, IB_GOAL, IB_PAS = range(8)  # sizes, layout
IB_P, IB_Q, IB_A, IB_B, IB_R, IB_LB, IB_UB, IB_SW = range(8, 16)  # offsets in flat
IB_PRM_B, IB_PF, IB_LIM, IB_WORK, IB_M, IB_D, IB_F = range(16, 23)  # offsets in fp
# DaqpBackend's buffer (its dflat_offsets) and where its row modes are in ib (-1: no DAQP)
IB_DG, IB_DBU, IB_DBL, IB_DPL, IB_DMODE = range(23, 28)
# the table rows (_build_packed_table): first row, count (0: none), offset of "table" in fp
IB_TAB, IB_NTAB, IB_TABP = range(28, 31)
IB_HEADER = 31
_N_BUILD = len(BUILD_PARAMS)


def _nanmin(m, v):
    """``min`` as numpy's ``minimum.reduce``: NaN propagates."""
    if math.isnan(v) or v < m:
        return v
    return m


def _build_step(
    t,
    dt_state,
    q_nom,
    q,
    p,
    J,
    points,
    pj,
    radii,
    obs_pos,
    obs_vel,
    goal_pos,
    wrench,
    F_adm,
    F_tank,
    v_a,
    M,
    D,
    jl,
    prm,
    lay,
    mode,
    P,
    qv,
    A,
    b,
    q_ref,
    v_new,
    F_own,
    work,
):
    """One step's QP written into the assembler's arrays (see the module docstring).

    Inputs: the state's arrays; ``F_adm, F_tank`` (6,) used in modes 1, 2; ``v_a`` (6,) the
    admittance velocity before the step; ``M, D`` (6,) its gains at ``t``; ``jl`` (3, n):
    ``q_min, q_max, xi_l / (q_max - q_min)``; ``prm``: :data:`BUILD_PARAMS`; ``lay`` (int):
    ``[goal row or -1, passivity row or -1]``; ``jv`` (n,): ``J^+ v_a`` in mode 2.
    Writes ``P[:n, :n]`` diagonal, ``qv[:n]``, the ``q_dot`` columns of the rows ``A[:m]`` and
    ``b[:m]`` (``G, h``), and the outputs ``q_ref`` (n,), ``v_new`` (6,) (the integrated
    admittance, before the anti-wind-up), ``F_own`` (6,) (mode 0: a copy of the wrench),
    ``a = dt J^T F_tank`` (n,), ``F_rep`` (3,), ``jv`` (n,) and ``out = [W, W_raw, h_goal,
    min h_obstacle, min h_joint_limits, obstacle_distance, repulsion on (0/1), DAQP's flags
    (_build_packed)]``, the four in this order in ``work`` (2 n + 11,).
    Returns :data:`OK` or a code (then the filter's state must not be committed).
    """
    n = jl.shape[1]
    if work.shape[0] != 2 * n + 11:
        return BAD_STATE
    a, F_rep, jv, out = work[:n], work[n : n + 3], work[n + 3 : 2 * n + 3], work[2 * n + 3 :]
    dt = prm[0]
    # --- SafetyFilter.step's checks of q_dot_nominal, then _check_state (detect only)
    if q_nom.shape[0] != n:
        return BAD_NOMINAL
    for i in range(n):
        if not math.isfinite(q_nom[i]):
            return BAD_NOMINAL
    k = points.shape[0]
    if (
        q.shape[0] != n
        or J.shape[0] != 6
        or J.shape[1] != n
        or p.shape[0] != 3
        or k < 1
        or points.shape[1] != 3
        or pj.shape[0] != k
        or pj.shape[1] != 3
        or pj.shape[2] != n
        or radii.shape[0] != k
        or obs_pos.shape[0] != 3
        or obs_vel.shape[0] != 3
        or wrench.shape[0] != 6
        or goal_pos.shape[0] != 3
    ):
        return BAD_STATE
    if not abs(dt_state - dt) <= 1e-9 * dt:
        return BAD_STATE
    total = 0.0
    for i in range(n):
        total += q[i]
    for i in range(3):
        total += p[i] + obs_pos[i] + obs_vel[i]
    for i in range(6):
        for j in range(n):
            total += J[i, j]
    for i in range(k):
        total += radii[i]
        for d in range(3):
            total += points[i, d]
            for j in range(n):
                total += pj[i, d, j]
    if not math.isfinite(total):
        return BAD_STATE
    if prm[15] != 0.0:  # goal_task
        for d in range(3):
            if not math.isfinite(goal_pos[d]):
                return BAD_STATE
    # --- SafetyFilter._wrench: a finite sample, no stale detection
    if mode == MODE_FULL:
        s = 0.0
        for i in range(6):
            s += wrench[i]  # as sum(F.tolist()): an overflowing sum counts as non-finite
        if not math.isfinite(s) or prm[16] != 0.0:
            return NEED_WRENCH
        for i in range(6):
            F_own[i] = wrench[i]
        F_adm = F_own
        F_tank = F_own
    # --- VariableAdmittance.integrate (semi-implicit Euler with the repulsive force)
    K_rep, D_star = prm[7], prm[8]
    rep = False
    if K_rep > 0.0:
        dx, dy, dz = p[0] - obs_pos[0], p[1] - obs_pos[1], p[2] - obs_pos[2]
        d_true = math.sqrt(dx * dx + dy * dy + dz * dz)
        if not (d_true >= D_star or d_true == 0.0):
            d = max(d_true, _D_FLOOR)
            c = K_rep * (1.0 / d - 1.0 / D_star) / (d * d * d_true)
            F_rep[0], F_rep[1], F_rep[2] = c * dx, c * dy, c * dz
            rep = True
    for i in range(6):
        r = M[i] * v_a[i] + dt * F_adm[i]
        if rep and i < 3:
            r += dt * F_rep[i]
        v_new[i] = r / (M[i] + dt * D[i])
    # --- VariableAdmittance.joint_velocity: J^+ v_a (dls_solve's LU path)
    if mode != MODE_GIVEN_F_JV:
        moving = False
        for i in range(6):
            if v_new[i] != 0.0:
                moving = True
        if not moving:
            for j in range(n):
                jv[j] = 0.0
        elif n != 6 or not _inverse_apply(J, v_new, prm[9], jv):
            return NEED_DLS
    for j in range(n):
        q_ref[j] = q_nom[j] + jv[j]
    # --- the objective weight W and the passivity coefficients a = dt J^T F_tank
    W_raw = 1.0 + prm[11] * (
        F_adm[0] * F_adm[0]
        + F_adm[1] * F_adm[1]
        + F_adm[2] * F_adm[2]
        + F_adm[3] * F_adm[3]
        + F_adm[4] * F_adm[4]
        + F_adm[5] * F_adm[5]
    )
    W = prm[12] if prm[12] < W_raw else W_raw
    for j in range(n):
        s = 0.0
        for i in range(6):
            s += F_tank[i] * J[i, j]
        a[j] = dt * s
    nrm = 0.0
    for j in range(n):
        nrm += a[j] * a[j]
    nrm = math.sqrt(nrm)
    if not nrm > A_NEGLIGIBLE:  # EnergyTank.power_coefficients: numerical noise counts as 0
        for j in range(n):
            a[j] = 0.0
    # --- QPAssembler.set_objective
    c = -2.0 * W
    for j in range(n):
        P[j, j] = 2.0 * W
        qv[j] = q_ref[j] * c
    # --- ObstacleBarrier.write_rows: rows 0..k-1
    xi_s, D_min, alpha = prm[1], prm[2], prm[3]
    c = -2.0 * xi_s
    h_obs_min = math.inf
    dist = math.inf
    for i in range(k):
        g0 = (points[i, 0] - obs_pos[0]) * c
        g1 = (points[i, 1] - obs_pos[1]) * c
        g2 = (points[i, 2] - obs_pos[2]) * c
        for j in range(n):
            A[i, j] = g0 * pj[i, 0, j] + g1 * pj[i, 1, j] + g2 * pj[i, 2, j]
        d0, d1, d2 = points[i, 0] - obs_pos[0], points[i, 1] - obs_pos[1], points[i, 2] - obs_pos[2]
        sq = d0 * d0 + d1 * d1 + d2 * d2
        rr = radii[i] + D_min
        rr *= rr
        h = (sq - rr) * xi_s
        hv = g0 * obs_vel[0] + g1 * obs_vel[1] + g2 * obs_vel[2]
        b[i] = hv + h if alpha == 1.0 else hv + alpha * h
        h_obs_min = _nanmin(h_obs_min, h)
        dist = _nanmin(dist, math.sqrt(sq) - radii[i])
    # --- JointLimitBarrier.write_rows: rows k..k+n-1 (diagonal; off-diagonals stay 0)
    alpha = prm[4]
    h_jl_min = math.inf
    for i in range(n):
        lo, hi, sc = jl[0, i], jl[1, i], jl[2, i]
        A[k + i, i] = ((q[i] * 2.0 - hi) - lo) * sc
        h = (hi - q[i]) * sc * (q[i] - lo)
        b[k + i] = h * alpha
        h_jl_min = _nanmin(h_jl_min, h)
    # --- GoalBarrier.write_rows (or SafetyFilter._h_goal)
    xi_p = prm[5]
    e0, e1, e2 = p[0] - goal_pos[0], p[1] - goal_pos[1], p[2] - goal_pos[2]
    h_goal = -xi_p * (e0 * e0 + e1 * e1 + e2 * e2)
    row = lay[0]
    if row >= 0:
        c = 2.0 * xi_p
        for j in range(n):
            A[row, j] = (e0 * J[0, j] + e1 * J[1, j] + e2 * J[2, j]) * c
        b[row] = prm[6] * h_goal
    # --- SafetyFilter.build's passivity row, scaled to a unit normal
    row = lay[1]
    if row >= 0:
        rhs = prm[13] - prm[14]
        if nrm > A_NEGLIGIBLE:
            for j in range(n):
                A[row, j] = -(a[j] / nrm)
            b[row] = rhs / nrm
        else:
            for j in range(n):
                A[row, j] = -0.0
            b[row] = rhs if rhs >= 1.0 else 1.0
    out[0], out[1], out[2] = W, W_raw, h_goal
    out[3], out[4], out[5] = h_obs_min, h_jl_min, dist
    out[6] = 1.0 if rep else 0.0
    return OK


def _inverse_apply(J, v, threshold, out):
    """``out = J^-1 v`` if ``J`` (n, n) is invertible with ``||J^-1||_F <= 1 / threshold``
    (then ``s_min >= threshold``: no damping, ``J^+ = J^-1``); False otherwise (the caller runs
    :func:`filters.admittance.dls_solve`). LU with partial pivoting, as LAPACK's ``dgesv``."""
    n = J.shape[0]
    LU = J.copy()
    Ji = np.eye(n)
    for c in range(n):  # eliminate column c, pivot = largest |entry| at or below the diagonal
        piv = c
        big = abs(LU[c, c])
        for i in range(c + 1, n):
            if abs(LU[i, c]) > big:
                big = abs(LU[i, c])
                piv = i
        if big == 0.0:
            return False
        if piv != c:
            for j in range(n):
                LU[c, j], LU[piv, j] = LU[piv, j], LU[c, j]
                Ji[c, j], Ji[piv, j] = Ji[piv, j], Ji[c, j]
        inv = 1.0 / LU[c, c]
        for i in range(c + 1, n):
            f = LU[i, c] * inv
            if f != 0.0:
                for j in range(c + 1, n):
                    LU[i, j] -= f * LU[c, j]
                for j in range(n):
                    Ji[i, j] -= f * Ji[c, j]
    for i in range(n - 1, -1, -1):  # back substitution, every column of Ji at once
        for j in range(n):
            s = Ji[i, j]
            for m in range(i + 1, n):
                s -= LU[i, m] * Ji[m, j]
            Ji[i, j] = s / LU[i, i]
    f2 = 0.0
    for i in range(n):
        for j in range(n):
            f2 += Ji[i, j] * Ji[i, j]
    if not (threshold <= 0.0 or f2 * (threshold * threshold) <= 1.0):
        return False
    for i in range(n):
        s = 0.0
        for j in range(n):
            s += Ji[i, j] * v[j]
        out[i] = s
    return True


def _finish_step(x, A, b, r, q_ref, q_nom, J, a, lb, ub, rows, sw, spans, pf, v_new, q_safe):
    """Check the solver's answer ``x`` and apply it (see the module docstring).

    ``A, b`` (m + 2 nx, nx), (m + 2 nx,): the assembler's stacked ``[G; -I; I] x <= [h; -lb;
    ub]``; ``r``: scratch (m + 2 nx,); ``rows``: ``soft_rows`` (n_s,), the row of each slack
    column, then ``hard_rows``, the rows without slack; ``sw`` (n_s,) the slack weights;
    ``spans`` (families, 2): the slack entries ``x[start:stop]`` of each family, ``start < 0``
    for a hard family; ``pf``: ``prm`` (:data:`FINISH_PARAMS`) then ``out`` (one argument for
    each pair: each costs the call ~50 ns). On :data:`OK`, ``q_safe`` (n,) is the command,
    ``v_new`` (6,) is clamped (anti-wind-up) and ``out = [max_residual, objective, tank flow
    credited, T(k+1), passivity active (0/1), ||q_safe - q_nom||, slack max of each
    family...]``. Returns :data:`NOT_ACCEPTED` without writing ``v_new`` if the answer is not
    used (the Python path then finds the status).
    """
    prm, out = pf[:_N_FINISH], pf[_N_FINISH:]
    soft_rows, hard_rows = rows[: sw.shape[0]], rows[sw.shape[0] :]
    n = q_nom.shape[0]
    nx = A.shape[1]
    tol, W = prm[0], prm[8]
    if x.shape[0] != nx:
        return NOT_ACCEPTED
    s = 0.0
    for i in range(nx):
        s += x[i]
    if not math.isfinite(s):
        return NOT_ACCEPTED
    # --- QPAssembler.check: one stacked product
    viol = -math.inf
    for i in range(A.shape[0]):
        t = 0.0
        for j in range(nx):
            t += A[i, j] * x[j]
        t -= b[i]
        r[i] = t
        if t > viol or math.isnan(t):
            viol = t
    if not viol <= tol:
        return NOT_ACCEPTED
    max_res = viol if viol > 0.0 else 0.0
    # --- QPAssembler.answer_summary and SafetyFilter._no_worse_than_stopping
    e2 = 0.0
    r2 = 0.0
    for i in range(n):
        d = x[i] - q_ref[i]
        e2 += d * d
        r2 += q_ref[i] * q_ref[i]
    s_x = 0.0
    s_0 = 0.0
    for j in range(sw.shape[0]):
        d = x[n + j]
        s_x += sw[j] * (d * d)
        v = b[soft_rows[j]]
        if v < 0.0:
            s_0 += sw[j] * (v * v)
    f_x = W * e2 + s_x
    stop_feasible = True
    for i in range(hard_rows.shape[0]):
        if b[hard_rows[i]] < -tol:
            stop_feasible = False
    if stop_feasible:
        f_0 = W * r2 + s_0
        if not f_x <= f_0 * (1.0 + 1e-6) + (prm[7] + W * n) * tol * tol + 1e-12:
            return NOT_ACCEPTED  # "suboptimal"
    # --- the command: x clipped into the bounds, the passivity repair
    for i in range(n):
        v = x[i] if x[i] >= lb[i] else lb[i]  # np.maximum(x, lb), np.minimum(., ub)
        q_safe[i] = v if v <= ub[i] else ub[i]
    passive = False
    known = False  # the flow a . q_safe is known (not changed by the repair)
    flow = 0.0
    if prm[1] != 0.0:  # use_tank
        rhs = prm[3] - prm[2]
        if 0.0 > rhs:
            rhs = 0.0
        flow = 0.0
        for i in range(n):
            flow += a[i] * q_safe[i]
        known = True
        if flow < -rhs:  # core._repair_passivity: onto the row, or scaled towards 0
            aa = 0.0
            for i in range(n):
                aa += a[i] * a[i]
            c = ((-rhs - flow) + 1e-15) / aa
            flow1 = 0.0
            for i in range(n):
                v = q_safe[i] + c * a[i]
                v = v if v >= lb[i] else lb[i]
                v = v if v <= ub[i] else ub[i]
                r[i] = v  # r: scratch, free after the check above
                flow1 += a[i] * v
            if flow1 >= -rhs:
                for i in range(n):
                    q_safe[i] = r[i]
            else:
                f = rhs / -flow
                for i in range(n):
                    q_safe[i] *= f
            known = False
        any_a = False
        for i in range(n):
            if a[i] != 0.0:
                any_a = True
        passive = flow <= -rhs + tol and any_a
    # --- VariableAdmittance.clamp_to_realised(J (q_safe - q_nom))
    c2 = 0.0
    for i in range(n):
        d = q_safe[i] - q_nom[i]
        c2 += d * d
    if prm[5] != 0.0:
        for i in range(6):
            vr = 0.0
            for j in range(n):
                vr += J[i, j] * (q_safe[j] - q_nom[j])
            v = v_new[i]
            if v > 0.0:
                v_new[i] = v if v <= vr else (vr if vr > 0.0 else 0.0)
            else:
                v_new[i] = v if v >= vr else (vr if vr < 0.0 else 0.0)
    # --- EnergyTank.update
    if not known:
        flow = 0.0
        for i in range(n):
            flow += a[i] * q_safe[i]
    if prm[6] != 0.0 and flow > 0.0:  # dropout: losses only
        flow = 0.0
    T = prm[3] + flow
    out[0], out[1], out[2] = max_res, f_x, flow
    out[3] = prm[4] if prm[4] < T else T
    out[4] = 1.0 if passive else 0.0
    out[5] = math.sqrt(c2)
    for f in range(spans.shape[0]):
        lo, hi = spans[f, 0], spans[f, 1]
        m = 0.0
        if lo >= 0:
            m = x[lo]
            for i in range(lo + 1, hi):
                if x[i] > m:
                    m = x[i]
        out[6 + f] = m
    return OK


def pack_layout(
    n: int,
    nx: int,
    m2: int,
    n_slack: int,
    n_fam: int,
    rows,
    spans,
    goal: int,
    passivity: int,
    flat_offsets: dict,
    daqp=None,
    table=None,
) -> tuple[np.ndarray, dict[str, int], int]:
    """``(ib, fp_offsets, fp_size)`` for the packed kernels: ``ib`` the int buffer (header,
    ``rows``, ``spans`` flattened, DAQP's row modes); the offsets in ``fp`` of ``prm_b``
    (:data:`BUILD_PARAMS`), ``pf`` (:data:`FINISH_PARAMS` then ``out``, 6 + ``n_fam``),
    ``limits`` (3, n), ``work`` (2 n + 11), ``M``, ``D`` (6,), ``F`` (12,: ``F_adm, F_tank``),
    ``table`` (3,: ``alpha_table, table_margin``, then :func:`_build_packed_table`'s smallest
    table value), each on a 64-byte boundary. ``daqp``: ``(dflat_offsets, row_mode)`` of the
    ``DaqpBackend`` whose inputs :data:`MODE_DAQP` writes, or None; ``table``: ``(first row,
    count)`` of the table rows, or None."""
    sizes = {
        "prm_b": _N_BUILD,
        "pf": _N_FINISH + 6 + n_fam,
        "limits": 3 * n,
        "work": 2 * n + 11,
        "M": 6,
        "D": 6,
        "F": 12,
        "table": 3,
    }
    fo, end = {}, 0
    for name, size in sizes.items():
        fo[name] = end
        end += -(-size // 8) * 8
    rows = np.asarray(rows, dtype=np.int64).reshape(-1)
    spans = np.asarray(spans, dtype=np.int64).reshape(-1)
    head = np.zeros(IB_HEADER, dtype=np.int64)
    head[[IB_N, IB_NX, IB_M2, IB_NS, IB_NFAM, IB_NROWS, IB_GOAL, IB_PAS]] = (
        n,
        nx,
        m2,
        n_slack,
        n_fam,
        rows.size,
        goal,
        passivity,
    )
    head[[IB_P, IB_Q, IB_A, IB_B, IB_R, IB_LB, IB_UB, IB_SW]] = [
        flat_offsets[k] for k in ("P", "q", "_A", "_b", "_r", "lb", "ub", "slack_weights")
    ]
    head[[IB_PRM_B, IB_PF, IB_LIM, IB_WORK, IB_M, IB_D, IB_F]] = [
        fo[k] for k in ("prm_b", "pf", "limits", "work", "M", "D", "F")
    ]
    modes = np.zeros(0, dtype=np.int64)
    head[[IB_DG, IB_DBU, IB_DBL, IB_DPL, IB_DMODE]] = -1
    if daqp is not None:
        d_off, modes = daqp[0], np.asarray(daqp[1], dtype=np.int64)
        head[[IB_DG, IB_DBU, IB_DBL, IB_DPL]] = [
            d_off[k] for k in ("G", "bupper", "blower", "P_last")
        ]
        head[IB_DMODE] = IB_HEADER + rows.size + spans.size
    head[[IB_TAB, IB_NTAB, IB_TABP]] = (
        (-1, 0, fo["table"]) if table is None else (table[0], table[1], fo["table"])
    )
    return np.concatenate([head, rows, spans, modes]), fo, end


def _build_packed(
    t,
    dt_state,
    q_nom,
    q,
    p,
    J,
    points,
    pj,
    radii,
    obs_pos,
    obs_vel,
    goal_pos,
    wrench,
    v_a,
    flat,
    fp,
    ib,
    mode,
    q_ref,
    v_new,
    F_own,
    dflat,
):
    """:func:`_build_step` with the filter's arrays taken from ``flat``, ``fp``, ``ib``
    (:func:`pack_layout`): ``M, D`` and (modes 1, 2) ``F_adm, F_tank`` from ``fp``; writes
    :func:`_finish_step`'s ``T`` and ``W`` (and in mode 0 ``dropout = 0``) into ``fp``. With
    :data:`MODE_DAQP` in ``mode``, on :data:`OK` also :func:`_daqp_inputs` of the new QP into
    ``dflat`` (the ``DaqpBackend``'s buffer; the bounds must be written already), its flags in
    ``out[7]``."""
    n, nx, m2 = ib[IB_N], ib[IB_NX], ib[IB_M2]
    o = ib[IB_P]
    P = flat[o : o + nx * nx].reshape((nx, nx))
    o = ib[IB_Q]
    qv = flat[o : o + nx]
    o = ib[IB_A]
    A = flat[o : o + m2 * nx].reshape((m2, nx))
    o = ib[IB_B]
    b = flat[o : o + m2]
    o = ib[IB_PRM_B]
    prm = fp[o : o + _N_BUILD]
    o = ib[IB_LIM]
    jl = fp[o : o + 3 * n].reshape((3, n))
    o = ib[IB_WORK]
    work = fp[o : o + 2 * n + 11]
    o = ib[IB_M]
    M = fp[o : o + 6]
    o = ib[IB_D]
    D = fp[o : o + 6]
    o = ib[IB_F]
    F_adm = fp[o : o + 6]
    F_tank = fp[o + 6 : o + 12]
    o = ib[IB_PF]  # _finish_step's T (and dropout: none with the state's own wrench)
    fp[o + 3] = prm[13]
    if mode & 3 == MODE_FULL:
        fp[o + 6] = 0.0
    code = _build_step(
        t,
        dt_state,
        q_nom,
        q,
        p,
        J,
        points,
        pj,
        radii,
        obs_pos,
        obs_vel,
        goal_pos,
        wrench,
        F_adm,
        F_tank,
        v_a,
        M,
        D,
        jl,
        prm,
        ib[IB_GOAL : IB_GOAL + 2],
        mode & 3,
        P,
        qv,
        A,
        b,
        q_ref,
        v_new,
        F_own,
        work,
    )
    if code == OK:
        fp[ib[IB_PF] + 8] = work[2 * n + 3]  # W, for _finish_step
    if code == OK and mode & MODE_DAQP:
        _daqp_packed(flat, fp, ib, dflat)
    return code


def _daqp_packed(flat, fp, ib, dflat):
    """:func:`_daqp_inputs` of the QP in ``flat`` into ``dflat``, its flags in ``out[7]`` of
    ``work``: the :data:`MODE_DAQP` part of :func:`_build_packed`, and of
    :func:`_build_packed_table` once its rows are written."""
    n, nx, m2 = ib[IB_N], ib[IB_NX], ib[IB_M2]
    m = m2 - 2 * nx
    o = ib[IB_P]
    P = flat[o : o + nx * nx].reshape((nx, nx))
    o = ib[IB_A]
    G = flat[o : o + m * nx].reshape((m, nx))
    o = ib[IB_B]
    h = flat[o : o + m]
    o = ib[IB_LB]
    lb = flat[o : o + nx]
    o = ib[IB_UB]
    ub = flat[o : o + nx]
    o = ib[IB_DG]
    Gs = dflat[o : o + m * nx].reshape((m, nx))
    o = ib[IB_DBU]
    bu = dflat[o : o + nx + m]
    o = ib[IB_DBL]
    bl = dflat[o : o + nx + m]
    o = ib[IB_DPL]
    P_last = dflat[o : o + nx * nx + 1]
    o = ib[IB_DMODE]
    fp[ib[IB_WORK] + 2 * n + 10] = _daqp_inputs(G, h, lb, ub, ib[o : o + m], Gs, bu, bl, P, P_last)


def _build_packed_table(
    t,
    dt_state,
    q_nom,
    q,
    p,
    J,
    points,
    pj,
    radii,
    obs_pos,
    obs_vel,
    goal_pos,
    wrench,
    v_a,
    flat,
    fp,
    ib,
    mode,
    q_ref,
    v_new,
    F_own,
    dflat,
    tp,
    tj,
    th,
):
    """:func:`_build_packed` with the table rows (``TableBarrier.write_rows``) of the record's
    ``table_points`` ``tp`` (c, 3), ``table_point_jacobians`` ``tj`` (c, 3, n) and
    ``table_height`` ``th``: rows ``ib[IB_TAB]`` on, ``G_i = -J_z,i``, ``h_i = alpha_table (z_i
    - (th + margin))``, written before DAQP's inputs; the smallest table value (NaN propagates)
    in ``fp``'s ``table[2]``. :data:`BAD_STATE` before anything is written if a table field
    has another shape than the layout's or is not finite (``SafetyFilter._check_table``: the
    Python path then raises or names the field)."""
    n, c, o = ib[IB_N], ib[IB_NTAB], ib[IB_TABP]
    if (
        c < 1
        or tp.shape[0] != c
        or tp.shape[1] != 3
        or tj.shape[0] != c
        or tj.shape[1] != 3
        or tj.shape[2] != n
    ):
        return BAD_STATE
    total = th
    for i in range(c):
        for d in range(3):
            total += tp[i, d]
            for j in range(n):
                total += tj[i, d, j]
    if not math.isfinite(total):
        return BAD_STATE
    code = _build_packed(
        t,
        dt_state,
        q_nom,
        q,
        p,
        J,
        points,
        pj,
        radii,
        obs_pos,
        obs_vel,
        goal_pos,
        wrench,
        v_a,
        flat,
        fp,
        ib,
        mode & 3,
        q_ref,
        v_new,
        F_own,
        dflat,
    )
    if code != OK:
        return code
    nx = ib[IB_NX]
    row = ib[IB_TAB]
    alpha, off = fp[o], th + fp[o + 1]
    oa, ob = ib[IB_A], ib[IB_B]
    h_min = math.inf
    for i in range(c):
        h = tp[i, 2] - off
        r = oa + (row + i) * nx
        for j in range(n):
            flat[r + j] = -tj[i, 2, j]
        flat[ob + row + i] = 0.0 + alpha * h  # dh/dt + alpha h, dh/dt = 0 (Barrier.write_rows)
        h_min = _nanmin(h_min, h)
    fp[o + 2] = h_min
    if mode & MODE_DAQP:
        _daqp_packed(flat, fp, ib, dflat)
    return code


def _table_minimum(tp, th, margin):
    """The smallest ``TableBarrier`` value ``z_i - (th + margin)`` of ``table_points`` ``tp``
    (c, 3), NaN if one is NaN (``np.minimum.reduce``), for
    :meth:`filters.core.SafetyFilter.evaluate`."""
    off = th + margin
    h_min = math.inf
    for i in range(tp.shape[0]):
        h_min = _nanmin(h_min, tp[i, 2] - off)
    return h_min


def _finish_packed(x, flat, fp, ib, q_ref, q_nom, J, v_new, q_safe):
    """:func:`_finish_step` with the filter's arrays taken from ``flat``, ``fp``, ``ib``
    (:func:`pack_layout`)."""
    n, nx, m2, ns = ib[IB_N], ib[IB_NX], ib[IB_M2], ib[IB_NS]
    n_fam, n_rows = ib[IB_NFAM], ib[IB_NROWS]
    o = ib[IB_A]
    A = flat[o : o + m2 * nx].reshape((m2, nx))
    o = ib[IB_B]
    b = flat[o : o + m2]
    o = ib[IB_R]
    r = flat[o : o + m2]
    o = ib[IB_LB]
    lb = flat[o : o + nx]
    o = ib[IB_UB]
    ub = flat[o : o + nx]
    o = ib[IB_SW]
    sw = flat[o : o + ns]
    o = ib[IB_WORK]
    a = fp[o : o + n]
    o = ib[IB_PF]
    pf = fp[o : o + _N_FINISH + 6 + n_fam]
    rows = ib[IB_HEADER : IB_HEADER + n_rows]
    o = IB_HEADER + n_rows
    spans = ib[o : o + 2 * n_fam].reshape((n_fam, 2))
    return _finish_step(x, A, b, r, q_ref, q_nom, J, a, lb, ub, rows, sw, spans, pf, v_new, q_safe)


def _daqp_inputs(G, h, lb, ub, mode, Gs, bu, bl, P, P_last):
    """``DaqpBackend.solve``'s data for DAQP: ``bu = [min(ub, 1e30); h']``, ``bl = [max(lb,
    -1e30); -1e30]``, rows scaled by their norm where ``mode[i]`` is 1 (always) or 2 (only if the
    norm is outside [1e-3, 1e3]): ``Gs[i] = G[i] / ||G_i||``, ``h'_i = h_i / ||G_i||`` (norms
    floored at 1e-150, as ``_row_norms``; a zero row of mode 2 stays as it is), every
    ``h'`` capped at 1e30. Returns flags: :data:`DAQP_SCALED` a row was scaled (then pass
    ``Gs``; its other rows are copies of ``G``; else ``G`` itself), :data:`DAQP_NEW_H` ``P``
    differs bit for bit from the last ``P`` passed (``P_last[:n * n]``, then overwritten by this
    one; ``P_last[n * n]``: 1.0 if it is diagonal) or is not diagonal, :data:`DAQP_NEW_BL` an
    entry of ``bl`` changed (bit for bit)."""
    m, n = G.shape
    flags = 0
    bits = bl.view(np.int64)  # compared bit for bit: 0.0 and -0.0 differ, a NaN is itself
    for j in range(n):
        u = ub[j]
        bu[j] = u if u <= 1e30 else 1e30
        v = lb[j]
        old = bits[j]
        bl[j] = v if v >= -1e30 else -1e30
        if bits[j] != old:
            flags |= DAQP_NEW_BL
    if P.shape[0] != n or P.shape[1] != n or P_last.shape[0] != n * n + 1:
        flags |= DAQP_NEW_H  # DAQP's update decides (P_last unused)
    else:
        new_bits = P.reshape(n * n).view(np.int64)
        last_bits = P_last.view(np.int64)
        diff = 0
        for i in range(n * n):  # no early exit: vectorised, faster when P is the same
            diff |= new_bits[i] ^ last_bits[i]
        if diff != 0:  # a new P: passed; kept with whether it is diagonal
            flags |= DAQP_NEW_H
            for i in range(n * n):
                last_bits[i] = new_bits[i]
            diagonal = 1.0
            for i in range(n):
                for j in range(n):
                    if i != j and P[i, j] != 0.0:
                        diagonal = 0.0
            P_last[n * n] = diagonal
        elif P_last[n * n] != 1.0:  # the same P, not diagonal: DAQP's factor is passed anyway
            flags |= DAQP_NEW_H
    scaled = False
    for i in range(m):
        hi = h[i]
        if mode[i] != 0:
            s = 0.0
            for j in range(n):
                s += G[i, j] * G[i, j]
            s = math.sqrt(s)
            if mode[i] == 1 or (not 1e-3 <= s <= 1e3 and s > 0.0):
                if not scaled:
                    for ii in range(m):
                        for j in range(n):
                            Gs[ii, j] = G[ii, j]
                    scaled = True
                if mode[i] == 1:  # as _row_norms and a division
                    if s < 1e-150:
                        s = 1e-150
                    for j in range(n):
                        Gs[i, j] = G[i, j] / s
                    hi = hi / s
                else:  # DaqpBackend's single row: times 1 / norm, the capped h divided
                    inv = 1.0 / s
                    for j in range(n):
                        Gs[i, j] = G[i, j] * inv
                    hi = (hi if hi <= 1e30 else 1e30) / s
        bu[n + i] = hi if hi <= 1e30 else 1e30
        old = bits[n + i]
        bl[n + i] = -1e30
        if bits[n + i] != old:
            flags |= DAQP_NEW_BL
    return flags | (DAQP_SCALED if scaled else 0)


def _piqp_reduce(P, q, G, h, lb, ub, slack_col, Pr, qr, Gr, hr, lbr, ubr, cols, rows):
    """The QP without the rows the bounds imply, for ``PiqpBackend.solve``: returns ``(nr, mr)``.

    A row ``G_i x <= h_i`` is implied when ``max over the box of G_i x <= h_i`` (the maximum
    ``sum_j max(G_ij lb_j, G_ij ub_j)`` over the columns other than its own slack
    ``slack_col[i]``, -1 for none); it is dropped, and its slack column with it when that column
    is a pure slack (only in row i, in P only on the diagonal, ``q = 0``, ``lb <= 0 <= ub``):
    the slack is then 0 at the optimum, so the reduced QP has the same solution. ``cols`` (nr,),
    ``rows`` (mr,) the kept columns and rows; ``Pr`` (nr * nr) and ``Gr`` (mr * nr) column-major,
    ``qr, lbr, ubr`` (nr,), ``hr`` (mr,). Replaces ``_cap_redundant_rows`` (the kept rows have a
    bounded right-hand side)."""
    m, n = G.shape
    drop_col = np.zeros(n, dtype=np.bool_)
    mr = 0
    for i in range(m):
        c = slack_col[i]
        mb = 0.0
        for j in range(n):
            g = G[i, j]
            if j == c or g == 0.0:
                continue
            mb += g * ub[j] if g > 0.0 else g * lb[j]
        implied = mb <= h[i]
        if implied and c >= 0:  # its slack must be a pure slack to go with it
            pure = q[c] == 0.0 and lb[c] <= 0.0 <= ub[c]
            for j in range(n):
                if j != c and (P[c, j] != 0.0 or P[j, c] != 0.0):
                    pure = False
            for ii in range(m):
                if ii != i and G[ii, c] != 0.0:
                    pure = False
            if pure:
                drop_col[c] = True
            else:
                implied = False
        if not implied:
            rows[mr] = i
            mr += 1
    nr = 0
    for j in range(n):
        if not drop_col[j]:
            cols[nr] = j
            nr += 1
    for jj in range(nr):
        j = cols[jj]
        qr[jj] = q[j]
        lbr[jj] = lb[j]
        ubr[jj] = ub[j]
        for ii in range(nr):
            Pr[jj * nr + ii] = P[cols[ii], j]
        for ii in range(mr):
            Gr[jj * mr + ii] = G[rows[ii], j]
    for ii in range(mr):
        hr[ii] = h[rows[ii]]
    return nr, mr


def _piqp_expand(xr, nr, cols, G, h, slack_col, x):
    """``x`` (n,) from the reduced solution ``xr``: the kept columns, and each dropped slack
    ``delta_i = max(0, G_i x - h_i)`` (0 up to the solver's tolerance: its row is implied)."""
    m, n = G.shape
    for j in range(n):
        x[j] = 0.0
    for jj in range(nr):
        x[cols[jj]] = xr[jj]
    for i in range(m):
        c = slack_col[i]
        if c >= 0 and x[c] == 0.0:
            t = 0.0
            for j in range(n):
                if j != c:
                    t += G[i, j] * x[j]
            t -= h[i]
            x[c] = t if t > 0.0 else 0.0


_KERNELS = None


def _barrier_minima(points, radii, obs_pos, q, scale, q_max, q_min, D_min, xi_s, p, goal_pos, xi_p):
    """``(min h_obstacle, obstacle distance, min h_joint_limits, h_goal, finite)`` of a state:
    the arithmetic of ``filters.core._evaluate_scalar`` and ``SafetyFilter._h_goal`` (the same
    operations in the same order), for :meth:`filters.core.SafetyFilter.evaluate` (the
    wrapper's ``info`` of every new state). ``finite`` covers the obstacle and joint-limit
    values only, as ``_evaluate_scalar``'s test does (False also when ``p`` or ``goal_pos`` is
    not of length 3)."""
    ox, oy, oz = obs_pos[0], obs_pos[1], obs_pos[2]
    acc = 0.0
    h_obs_min = dist = math.inf
    for i in range(points.shape[0]):
        dx, dy, dz = points[i, 0] - ox, points[i, 1] - oy, points[i, 2] - oz
        sq = dx * dx + dy * dy + dz * dz
        r = radii[i]
        rr = r + D_min
        h = xi_s * (sq - rr * rr)
        d = math.sqrt(sq) - r if sq >= 0.0 else math.nan
        acc += h + d
        if h < h_obs_min:
            h_obs_min = h
        if d < dist:
            dist = d
    h_jl_min = math.inf
    for i in range(q.shape[0]):
        h = scale[i] * (q_max[i] - q[i]) * (q[i] - q_min[i])
        acc += h
        if h < h_jl_min:
            h_jl_min = h
    finite = math.isfinite(acc) and h_obs_min != math.inf and h_jl_min != math.inf
    if p.shape[0] != 3 or goal_pos.shape[0] != 3:  # not a position: filter.evaluate decides
        return h_obs_min, dist, h_jl_min, math.nan, False
    ex, ey, ez = p[0] - goal_pos[0], p[1] - goal_pos[1], p[2] - goal_pos[2]
    h_goal = -xi_p * (ex * ex + ey * ey + ez * ez)
    return h_obs_min, dist, h_jl_min, h_goal, finite


def _say_if_compiling() -> None:
    """One line on stderr when numba's cache of these kernels (``__pycache__`` beside this file)
    is missing or older than the source: the first filter then compiles for ~20 s, once after an
    install or an edit (the environment says the same of its own kernels)."""
    import os
    import sys

    src = __file__
    cache = os.path.join(os.path.dirname(src), "__pycache__")
    fresh = os.path.isdir(cache) and any(
        f.startswith("_kernels.")
        and f.endswith(".nbi")
        and os.path.getmtime(os.path.join(cache, f)) >= os.path.getmtime(src)
        for f in os.listdir(cache)
    )
    if not fresh and "NUMBA_CACHE_DIR" not in os.environ:
        print("filters: compiling the filter's kernels, once: ~20 s", file=sys.stderr, flush=True)


def kernels():
    """The compiled ``(_build_packed, _finish_packed, _daqp_inputs, _piqp_reduce, _piqp_expand,
    _barrier_minima, _build_packed_table, _table_minimum)`` (``_build_step``, ``_finish_step``
    compiled too, under their names),
    made on the first call: loaded from numba's on-disk cache, or compiled (seconds) the first
    time after an install or an edit of this file."""
    global _KERNELS
    if _KERNELS is None:
        _say_if_compiling()
        import numba
        from numba import types as t

        f8, i8, b1 = t.float64, t.int64, t.boolean
        v = t.Array(f8, 1, "C")
        m2 = t.Array(f8, 2, "C")
        m3 = t.Array(f8, 3, "C")
        iv = t.Array(i8, 1, "C")
        im = t.Array(i8, 2, "C")
        jit = dict(cache=True, error_model="numpy", nogil=True)
        # the helpers first, rebound under their module names: the kernels compiled below call
        # what these names hold when they are compiled
        g = globals()
        g["_nanmin"] = numba.njit(f8(f8, f8), inline="always", **jit)(_nanmin)
        g["_inverse_apply"] = numba.njit(b1(m2, v, f8, v), **jit)(_inverse_apply)
        g["_build_step"] = numba.njit(
            i8(
                f8,
                f8,
                v,
                v,
                v,
                m2,
                m2,
                m3,
                v,
                v,
                v,
                v,
                v,
                v,
                v,
                v,
                v,
                v,
                m2,
                v,
                iv,
                i8,
                m2,
                v,
                m2,
                v,
                v,
                v,
                v,
                v,
            ),
            inline="always",
            **jit,
        )(_build_step)
        g["_finish_step"] = numba.njit(
            i8(v, m2, v, v, v, v, m2, v, v, v, iv, v, im, v, v, v), inline="always", **jit
        )(_finish_step)
        daqp = g["_daqp_inputs"] = numba.njit(i8(m2, v, v, v, iv, m2, v, v, m2, v), **jit)(
            _daqp_inputs
        )
        g["_daqp_packed"] = numba.njit(t.none(v, v, iv, v), inline="always", **jit)(_daqp_packed)
        sig = i8(f8, f8, v, v, v, m2, m2, m3, v, v, v, v, v, v, v, v, iv, i8, v, v, v, v)
        build = numba.njit(sig, **jit)(_build_packed)
        # _build_packed_table calls _build_packed inlined (without DAQP: after its rows)
        g["_build_packed"] = numba.njit(sig, inline="always", **jit)(_build_packed)
        build_table = numba.njit(
            i8(f8, f8, v, v, v, m2, m2, m3, v, v, v, v, v, v, v, v, iv, i8, v, v, v, v, m2, m3, f8),
            **jit,
        )(_build_packed_table)
        table_min = numba.njit(f8(m2, f8, f8), **jit)(_table_minimum)
        finish = numba.njit(i8(v, v, v, iv, v, v, m2, v, v), **jit)(_finish_packed)
        reduce = numba.njit(
            t.UniTuple(i8, 2)(m2, v, m2, v, v, v, iv, v, v, v, v, v, v, iv, iv), **jit
        )(_piqp_reduce)
        expand = numba.njit(t.none(v, i8, iv, m2, v, iv, v), **jit)(_piqp_expand)
        minima = numba.njit(
            t.Tuple((f8, f8, f8, f8, b1))(m2, v, v, v, v, v, v, f8, f8, v, v, f8), **jit
        )(_barrier_minima)
        _KERNELS = (build, finish, daqp, reduce, expand, minima, build_table, table_min)
    return _KERNELS
