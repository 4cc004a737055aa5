"""The filter's step compiled (numba): :func:`build_step` before the solve, :func:`finish_step`
after it, built from the functions the objects use (:mod:`filters.barriers`,
:mod:`filters.admittance`, :mod:`filters.tank`: each formula written once).

* :func:`build_step`: the input checks (detect only: the Python checks then raise or name the
  field), the F/T sample (dropout, stale), the admittance and ``J^+ v_a``, the objective, the
  standard barriers' rows (unless the filter has barriers of other classes), the rows with the
  person (:func:`filters.barriers.human_rows`: the pairs within the cut-off are counted on
  every path; :data:`NEED_ROWS` when the layout has too few rows for them, and the filter packs
  a larger problem and builds again), the passivity row, DAQP's inputs when DAQP solves.
* :func:`finish_step`: the checks of the answer, the command (clipped, the passivity repair) or
  zero velocity, the anti-wind-up, the tank.

Every case runs through both once; a return code says which. The arrays come in three buffers
(each argument costs a call ~50 ns): ``flat`` (the assembler's, :data:`filters.qp.FLAT_FIELDS`),
``fp`` (float64: the outputs ``O_*``, the parameters ``P_*`` (:data:`FP_PARAMS`), the state
``S_*``, then the arrays at :func:`fp_offsets`) and ``ib`` (int64: the header ``IB_*``, the rows,
the slack spans, DAQP's row modes; :func:`pack_layout`). Compiled on first use with explicit
signatures (C-contiguous float64), cached on disk: another type or layout raises ``TypeError``
at the call, before anything runs.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from ._jit import jit
from .admittance import admittance_step, clamp_to_realised, joint_velocity, repulsion
from .barriers import (
    HUMAN_PARAMS,
    goal_rows,
    goal_value,
    human_rows,
    joint_limit_minimum,
    joint_limit_rows,
    obstacle_minima,
    obstacle_rows,
    table_minimum,
    table_rows,
)
from .tank import passivity_row, power_coefficients, tank_step

__all__ = ["kernels", "pack_layout", "fp_offsets", "FP_PARAMS"]

# fmt: off
# build_step's codes: OK; q_dot_nominal / the record malformed or not finite (Python decides);
# more human pairs within the cut-off (fp[O_N_PAIRS]) than the layout has rows for
OK, BAD_NOMINAL, BAD_STATE, NEED_ROWS = range(4)
# finish_step's codes: no x; x not finite or misshapen; a row violated by more than residual_tol;
# x fine but the solver did not say solved (its status); worse than stopping
SOLVED, NO_ANSWER, NON_FINITE, RESIDUAL, SOLVER_STATUS, SUBOPTIMAL = range(6)
# _daqp_inputs' flags: a row was scaled (pass Gs); P changed (pass H); blower changed
DAQP_SCALED, DAQP_NEW_H, DAQP_NEW_BL = 1, 2, 4

#: the parameters in ``fp`` after the outputs, in this order: FilterConfig's names
FP_PARAMS = (
    "dt", "xi_s", "D_min", "alpha_obstacle", "alpha_joint_limits", "xi_p", "alpha_goal",
    "alpha_table", "table_margin", "K_rep", "D_star", "dls_threshold", "dls_damping", "kappa",
    "W_max", "eps", "T_max", "goal_task", "use_tank", "anti_windup", "wrench_stale_steps",
    "residual_tol", "slack_weight_sum", *HUMAN_PARAMS,
)
(
    # build_step's outputs: the weight (capped, raw), the smallest h of each barrier, the
    # smallest obstacle distance [m], F_rep nonzero, the F/T dropout and stale flags, DAQP's flags
    O_W, O_W_RAW, O_H_GOAL, O_H_OBSTACLE, O_H_JOINT_LIMITS, O_H_TABLE, O_DISTANCE, O_REPULSION,
    O_DROPOUT, O_STALE, O_DAQP_FLAGS,
    # finish_step's: max violation, objective, the energy credited [J], T(k+1), the passivity row
    # binds, ||q_dot_safe - q_dot_nominal|| (SafetyFilter._step unpacks O_W .. O_CORRECTION)
    O_MAX_RESIDUAL, O_OBJECTIVE, O_FLOW, O_T, O_PASSIVE, O_CORRECTION,
    # build_step's again: the human pairs within the cut-off, their smallest h, distance [m]
    # and SSM h (+inf for none)
    O_N_PAIRS, O_H_HUMAN, O_HUMAN_DISTANCE, O_H_SSM,
    # FP_PARAMS
    P_DT, P_XI_S, P_D_MIN, P_ALPHA_OBSTACLE, P_ALPHA_JOINT_LIMITS, P_XI_P, P_ALPHA_GOAL,
    P_ALPHA_TABLE, P_TABLE_MARGIN, P_K_REP, P_D_STAR, P_DLS_THRESHOLD, P_DLS_DAMPING, P_KAPPA,
    P_W_MAX, P_EPS, P_T_MAX, P_GOAL_TASK, P_USE_TANK, P_ANTI_WINDUP, P_STALE_STEPS,
    P_RESIDUAL_TOL, P_SLACK_WEIGHT_SUM, P_HUMAN, _P_ALPHA_HUMAN, _P_CUTOFF, _P_GUIDED, _P_SSM,
    _P_T_H, _P_T_V, _P_CZ,
    # the state: T(k) (set before the build), the F/T check's counters (repeats, samples seen)
    S_T, S_REPEATS, S_SEEN, N_SCALARS,
) = range(56)
N_OUTPUTS = P_DT
# ib's header: n, nx, rows of [G; -I; I], slack columns, families, listed rows (soft then hard),
# the goal, passivity and first table rows (-1: none), table rows, 1: the standard rows here;
# the offsets of the assembler's arrays in flat and of DAQP's in its buffer (-1: not written);
# the rows of each human family (IB_HUM: human, SSM, PFL; -1: none) and their number
(
    IB_N, IB_NX, IB_M2, IB_NS, IB_NFAM, IB_NROWS, IB_GOAL, IB_PAS, IB_TAB, IB_NTAB, IB_STD_ROWS,
    IB_P, IB_Q, IB_A, IB_B, IB_R, IB_LB, IB_UB, IB_SW, IB_DG, IB_DBU, IB_DBL, IB_DPL, IB_DMODE,
    IB_HUM, _IB_SSM, _IB_PFL, IB_HCAP, IB_HEADER,
) = range(29)
#: the human families, in the order of IB_HUM's three entries
HUMAN_FAMILIES = ("human", "ssm", "pfl")
# fmt: on


@jit
def fp_offsets(n):
    """Offsets in ``fp`` of its arrays, after the scalars: the last valid wrench (6), ``M``,
    ``D`` (6), the joint limits ``q_min, q_max, xi_l / (q_max - q_min)`` (3 n), ``a = dt J^T F``
    (n), ``F_rep`` (3), ``J^+ v_a`` (n), the wrench for the admittance and for the tank (6, 6),
    then the largest slack of each family; returns them and the size without the slacks."""
    o_last = N_SCALARS
    o_M = o_last + 6
    o_D = o_M + 6
    o_lim = o_D + 6
    o_a = o_lim + 3 * n
    o_frep = o_a + n
    o_jv = o_frep + 3
    o_fadm = o_jv + n
    o_ftank = o_fadm + 6
    o_slack = o_ftank + 6
    return o_last, o_M, o_D, o_lim, o_a, o_frep, o_jv, o_fadm, o_ftank, o_slack


def pack_layout(asm, n_table: int, std_rows: bool, daqp=None) -> np.ndarray:
    """``ib`` for the assembler ``asm`` (:class:`filters.qp.QPAssembler`): the header, the soft
    and hard rows, the slack spans, DAQP's row modes. ``daqp``: the ``DaqpBackend`` whose inputs
    :func:`build_step` writes, or None."""
    L = asm.layout
    rows = np.asarray(asm.soft_rows + asm.hard_rows, dtype=np.int64)
    spans = np.asarray([(-1, -1) if s is None else s for _, s in asm.slack_spans], np.int64)
    head = np.full(IB_HEADER, -1, dtype=np.int64)
    head[IB_N], head[IB_NX], head[IB_M2] = L.n, L.nx, asm.A.shape[0]
    head[IB_NS], head[IB_NFAM], head[IB_NROWS] = L.n_slack, len(spans), rows.size
    head[IB_GOAL] = -1 if L.goal is None else L.goal.start
    head[IB_PAS] = -1 if L.passivity is None else L.passivity
    head[IB_HCAP] = 0
    for name, r, _ in L.families:
        if name == "table":
            head[IB_TAB], head[IB_NTAB] = r.start, n_table
        if name in HUMAN_FAMILIES:
            head[IB_HUM + HUMAN_FAMILIES.index(name)], head[IB_HCAP] = r.start, r.stop - r.start
    head[IB_NTAB] = max(head[IB_NTAB], 0)
    head[IB_STD_ROWS] = int(std_rows)
    for key, name in zip(
        (IB_P, IB_Q, IB_A, IB_B, IB_R, IB_LB, IB_UB, IB_SW),
        ("P", "q", "_A", "_b", "_r", "lb", "ub", "slack_weights"),
        strict=True,
    ):
        head[key] = asm.flat_offsets[name]
    modes = np.zeros(0, dtype=np.int64)
    if daqp is not None:
        for key, name in zip(
            (IB_DG, IB_DBU, IB_DBL, IB_DPL), ("G", "bupper", "blower", "P_last"), strict=True
        ):
            head[key] = daqp.dflat_offsets[name]
        head[IB_DMODE] = IB_HEADER + rows.size + spans.size
        modes = np.asarray(daqp._row_mode, dtype=np.int64)
    return np.concatenate([head, rows, spans.reshape(-1), modes])


# --------------------------------------------------------------------------------------------
# before the solve
# --------------------------------------------------------------------------------------------
@jit(inline="always")
def _total(v):
    """The sum of a 1-D array (NaN or inf anywhere: not finite)."""
    s = 0.0
    for i in range(v.shape[0]):
        s += v[i]
    return s


@jit(inline="always")
def _dot(u, v):
    """``u . v`` over ``u``'s entries, summed in index order."""
    s = 0.0
    for i in range(u.shape[0]):
        s += u[i] * v[i]
    return s


@jit(inline="always")
def _clip(v, lo, hi):
    """``v`` clipped to ``[lo, hi]`` (NaN: ``lo``)."""
    v = v if v >= lo else lo
    return v if v <= hi else hi


@jit(inline="always")
def _check_inputs(
    dt_state, q_nom, q, p, J, points, pj, radii, obs_pos, obs_vel, goal_pos, wrench, tp, tj, th,
    fp, ib,
):  # fmt: skip
    """``SafetyFilter``'s checks of ``q_dot_nominal`` and the record (shapes, ``dt``, finite
    entries; the table fields with table rows), detect only: :data:`OK` or the code."""
    n, k, c = ib[IB_N], points.shape[0], ib[IB_NTAB]
    if q_nom.shape[0] != n or not math.isfinite(_total(q_nom)):
        return BAD_NOMINAL
    if (
        q.shape[0] != n or J.shape != (6, n) or p.shape[0] != 3 or k < 1 or points.shape[1] != 3
        or pj.shape != (k, 3, n) or radii.shape[0] != k or obs_pos.shape[0] != 3
        or obs_vel.shape[0] != 3 or wrench.shape[0] != 6 or goal_pos.shape[0] != 3
    ):  # fmt: skip
        return BAD_STATE
    dt = fp[P_DT]
    if not abs(dt_state - dt) <= 1e-9 * dt:
        return BAD_STATE
    total = _total(q) + _total(p) + _total(obs_pos) + _total(obs_vel) + _total(J.ravel())
    total += _total(points.ravel()) + _total(pj.ravel()) + _total(radii)
    if fp[P_GOAL_TASK] != 0.0:
        total += _total(goal_pos)
    if not math.isfinite(total):
        return BAD_STATE
    if c > 0 and (
        tp.shape != (c, 3) or tj.shape != (c, 3, n)
        or not math.isfinite(th + _total(tp.ravel()) + _total(tj.ravel()))
    ):  # fmt: skip
        return BAD_STATE
    return OK


@jit(inline="always")
def _human_pass(rc, rj, rr, hc, hvel, hr, hg, v_max, flat, fp, ib):
    """The human fields checked (shapes, finite entries; none without a person), then their
    rows (:func:`filters.barriers.human_rows`; written with the standard rows only, else
    counted) and values in ``fp``: :data:`OK`, :data:`BAD_STATE` or :data:`NEED_ROWS`."""
    n, c, m = ib[IB_N], rc.shape[0], hc.shape[0]
    if m > 0:
        if (
            c < 1 or rc.shape[1:] != (2, 3) or rj.shape != (c, 2, 3, n) or rr.shape[0] != c
            or hc.shape[1:] != (2, 3) or hvel.shape != (m, 2, 3) or hr.shape[0] != m
            or hg.shape[0] != m or v_max.shape[0] != m
        ):  # fmt: skip
            return BAD_STATE
        total = _total(rc.ravel()) + _total(rj.ravel()) + _total(rr) + _total(hc.ravel())
        total += _total(hvel.ravel()) + _total(hr) + _total(v_max)
        if not math.isfinite(total):
            return BAD_STATE
    m2, nx, cap = ib[IB_M2], ib[IB_NX], ib[IB_HCAP]
    A = flat[ib[IB_A] : ib[IB_A] + m2 * nx].reshape((m2, nx))
    b = flat[ib[IB_B] : ib[IB_B] + m2]
    hv = flat[ib[IB_R] : ib[IB_R] + m2]
    prm = fp[P_HUMAN : P_HUMAN + len(HUMAN_PARAMS)]
    wcap = cap if ib[IB_STD_ROWS] != 0 else 0
    count, h_min, dist, h_ssm = human_rows(
        rc, rj, rr, hc, hvel, hr, hg, v_max, prm, A, b, ib[IB_HUM : IB_HUM + 3], wcap, hv
    )
    fp[O_N_PAIRS], fp[O_H_HUMAN], fp[O_HUMAN_DISTANCE], fp[O_H_SSM] = count, h_min, dist, h_ssm
    return NEED_ROWS if count > cap else OK


@jit(inline="always")
def wrench_sample(wrench, fp, last, F_adm, F_tank):
    """The F/T sample for the admittance (``F_adm``) and for the tank (``F_tank``), with the
    state of the check in ``fp`` (``S_REPEATS``, ``S_SEEN``) and ``last`` (the last valid
    sample): a dropout or a frozen sensor as :mod:`filters.core`'s "Faults" say. Writes
    ``O_DROPOUT``, ``O_STALE``."""
    dropout = stale = False
    if math.isfinite(_total(wrench)):  # an overflowing sum counts as non-finite
        n_stale = fp[P_STALE_STEPS]
        if n_stale > 0.0:
            same = fp[S_SEEN] > 0.0
            for i in range(6):
                if wrench[i] != last[i]:
                    same = False
            fp[S_REPEATS] = fp[S_REPEATS] + 1.0 if same else 0.0
            fp[S_SEEN] += 1.0
            stale = dropout = fp[S_REPEATS] >= n_stale
        for i in range(6):
            if stale:
                F_adm[i], F_tank[i] = 0.0, last[i]
            else:
                F_adm[i] = F_tank[i] = last[i] = wrench[i]
    else:
        fp[S_REPEATS] = 0.0
        dropout = True
        for i in range(6):
            w = wrench[i]
            bad = not math.isfinite(w)
            F_tank[i] = last[i] if bad else w
            F_adm[i] = 0.0 if bad else w
            last[i] = F_tank[i]
    fp[O_DROPOUT] = 1.0 if dropout else 0.0
    fp[O_STALE] = 1.0 if stale else 0.0


@jit(inline="always")
def _standard_rows(
    q, p, J, points, pj, radii, obs_pos, obs_vel, goal_pos, tp, tj, th, fp, ib, A, b, hv
):
    """The rows of the standard barriers (:mod:`filters.barriers`) and their values in ``fp``:
    obstacle rows from 0, joint limits after them, the table rows, the goal row."""
    n, k = ib[IB_N], points.shape[0]
    xi_s, D_min, alpha = fp[P_XI_S], fp[P_D_MIN], fp[P_ALPHA_OBSTACLE]
    fp[O_H_OBSTACLE], fp[O_DISTANCE] = obstacle_rows(
        points, pj, radii, obs_pos, obs_vel, xi_s, D_min, alpha, A, b, 0, hv
    )
    o_lim = fp_offsets(n)[3]
    lim = fp[o_lim : o_lim + 3 * n].reshape((3, n))
    fp[O_H_JOINT_LIMITS] = joint_limit_rows(
        q, lim[0], lim[1], lim[2], fp[P_ALPHA_JOINT_LIMITS], A, b, k, hv
    )
    row = ib[IB_GOAL]
    if row >= 0:
        fp[O_H_GOAL] = goal_rows(p, goal_pos, J, fp[P_XI_P], fp[P_ALPHA_GOAL], A, b, row, hv)
    else:
        fp[O_H_GOAL] = goal_value(p, goal_pos, fp[P_XI_P])[0]
    fp[O_H_TABLE] = math.nan
    if ib[IB_NTAB] > 0:
        fp[O_H_TABLE] = table_rows(
            tp, tj, th, fp[P_TABLE_MARGIN], fp[P_ALPHA_TABLE], A, b, ib[IB_TAB], hv
        )


def build_step(
    dt_state, q_nom, q, p, J, points, pj, radii, obs_pos, obs_vel, goal_pos, wrench, v_a,
    tp, tj, th, rc, rj, rr, hc, hvel, hr, hg, v_max, flat, fp, ib, dflat, q_ref, v_new,
):  # fmt: skip
    """One step's QP written into the assembler's arrays (see the module docstring).

    Inputs: the record's arrays (``tp, tj, th``: its table fields, read with table rows only;
    ``rc .. hg``: its robot and human capsules, :data:`filters.barriers.HUMAN_FIELDS`, m = 0
    without a person; ``v_max`` (m,) PFL's speed limits), ``v_a`` (6,) the admittance velocity
    before the step, the buffers. Outputs: ``q_ref`` (n,), ``v_new`` (6,) (the integrated
    admittance, before the anti-wind-up) and ``fp``'s ``O_*``. Returns :data:`OK`, or a code
    before anything but the human rows is written.
    """
    n, nx, m2 = ib[IB_N], ib[IB_NX], ib[IB_M2]
    code = _check_inputs(
        dt_state, q_nom, q, p, J, points, pj, radii, obs_pos, obs_vel, goal_pos, wrench, tp, tj,
        th, fp, ib,
    )  # fmt: skip
    if code == OK:
        code = _human_pass(rc, rj, rr, hc, hvel, hr, hg, v_max, flat, fp, ib)
    if code != OK:
        return code
    o_last, o_M, o_D, _, o_a, o_frep, o_jv, o_fadm, o_ftank, _ = fp_offsets(n)
    F_adm, F_tank = fp[o_fadm : o_fadm + 6], fp[o_ftank : o_ftank + 6]
    wrench_sample(wrench, fp, fp[o_last : o_last + 6], F_adm, F_tank)
    # the admittance, q_ref = q_dot_nominal + J^+ v_a
    F_rep, dt = fp[o_frep : o_frep + 3], fp[P_DT]
    rep = repulsion(p, obs_pos, fp[P_K_REP], fp[P_D_STAR], F_rep)
    admittance_step(v_a, fp[o_M : o_M + 6], fp[o_D : o_D + 6], dt, F_adm, F_rep, rep, v_new)
    jv = fp[o_jv : o_jv + n]
    joint_velocity(J, v_new, fp[P_DLS_THRESHOLD], fp[P_DLS_DAMPING], jv)
    for j in range(n):
        q_ref[j] = q_nom[j] + jv[j]
    # the objective: W = min(1 + kappa ||F_e||^2, W_max), P[:n, :n] = 2 W I, q[:n] = -2 W q_ref
    W_raw = 1.0 + fp[P_KAPPA] * _dot(F_adm, F_adm)
    W = fp[P_W_MAX] if fp[P_W_MAX] < W_raw else W_raw
    P = flat[ib[IB_P] : ib[IB_P] + nx * nx].reshape((nx, nx))
    qv = flat[ib[IB_Q] : ib[IB_Q] + nx]
    c = -2.0 * W
    for j in range(n):
        P[j, j] = 2.0 * W
        qv[j] = q_ref[j] * c
    A = flat[ib[IB_A] : ib[IB_A] + m2 * nx].reshape((m2, nx))
    b = flat[ib[IB_B] : ib[IB_B] + m2]
    if ib[IB_STD_ROWS] != 0:  # the scratch: the residuals' buffer (free until finish_step)
        hv = flat[ib[IB_R] : ib[IB_R] + m2]
        _standard_rows(
            q, p, J, points, pj, radii, obs_pos, obs_vel, goal_pos, tp, tj, th, fp, ib, A, b, hv
        )
    a = fp[o_a : o_a + n]
    nrm = power_coefficients(F_tank, J, dt, a)
    if ib[IB_PAS] >= 0:
        passivity_row(a, nrm, fp[S_T] - fp[P_EPS], A, b, ib[IB_PAS])
    fp[O_W], fp[O_W_RAW], fp[O_REPULSION] = W, W_raw, 1.0 if rep else 0.0
    if ib[IB_DG] >= 0:
        _daqp_packed(P, A, b, flat, fp, ib, dflat)
    return OK


_build_inline = jit(build_step, inline="always")
# frozen into the kernels (read-only): no table, no person
_NO_TP, _NO_TJ = np.zeros((0, 3)), np.zeros((0, 3, 0))
_NO_RC, _NO_RJ, _NO_V = np.zeros((0, 2, 3)), np.zeros((0, 2, 3, 0)), np.zeros(0)
_NO_HG = np.zeros(0, dtype=np.bool_)


def build_step_free(
    dt_state, q_nom, q, p, J, points, pj, radii, obs_pos, obs_vel, goal_pos, wrench, v_a,
    flat, fp, ib, dflat, q_ref, v_new,
):  # fmt: skip
    """:func:`build_step` without table rows and without a person: eleven arguments fewer."""
    return _build_inline(
        dt_state, q_nom, q, p, J, points, pj, radii, obs_pos, obs_vel, goal_pos, wrench, v_a,
        _NO_TP, _NO_TJ, 0.0, _NO_RC, _NO_RJ, _NO_V, _NO_RC, _NO_RC, _NO_V, _NO_HG, _NO_V,
        flat, fp, ib, dflat, q_ref, v_new,
    )  # fmt: skip


def build_step_human(
    dt_state, q_nom, q, p, J, points, pj, radii, obs_pos, obs_vel, goal_pos, wrench, v_a,
    rc, rj, rr, hc, hvel, hr, hg, v_max, flat, fp, ib, dflat, q_ref, v_new,
):  # fmt: skip
    """:func:`build_step` with a person and without table rows."""
    return _build_inline(
        dt_state, q_nom, q, p, J, points, pj, radii, obs_pos, obs_vel, goal_pos, wrench, v_a,
        _NO_TP, _NO_TJ, 0.0, rc, rj, rr, hc, hvel, hr, hg, v_max, flat, fp, ib, dflat, q_ref,
        v_new,
    )  # fmt: skip


@jit(inline="always")
def _daqp_packed(P, A, b, flat, fp, ib, dflat):
    """:func:`_daqp_inputs` of the QP (``P``; ``A, b``: the rows ``G x <= h``, then the bounds')
    into DAQP's buffer ``dflat``, its flags in ``fp[O_DAQP_FLAGS]`` (``DaqpBackend.solve_prepared``
    then solves)."""
    n, m = ib[IB_NX], ib[IB_M2] - 2 * ib[IB_NX]
    lb, ub = flat[ib[IB_LB] : ib[IB_LB] + n], flat[ib[IB_UB] : ib[IB_UB] + n]
    Gs = dflat[ib[IB_DG] : ib[IB_DG] + m * n].reshape((m, n))
    bu, bl = dflat[ib[IB_DBU] : ib[IB_DBU] + n + m], dflat[ib[IB_DBL] : ib[IB_DBL] + n + m]
    P_last = dflat[ib[IB_DPL] : ib[IB_DPL] + n * n + 1]
    mode = ib[ib[IB_DMODE] : ib[IB_DMODE] + m]
    fp[O_DAQP_FLAGS] = _daqp_inputs(A[:m], b[:m], lb, ub, mode, Gs, bu, bl, P, P_last)


# --------------------------------------------------------------------------------------------
# after the solve
# --------------------------------------------------------------------------------------------
@jit(inline="always")
def _check_answer(x, A, b, r, tol):
    """``(code, max violation)`` of ``x`` against the stacked ``A x <= b`` (residuals in
    ``r``): :data:`NO_ANSWER`, :data:`NON_FINITE` (inf), :data:`RESIDUAL` or :data:`SOLVED`."""
    nx = A.shape[1]
    if x.shape[0] == 0:
        return NO_ANSWER, math.inf
    if x.shape[0] != nx or not math.isfinite(_total(x)):
        return NON_FINITE, math.inf
    viol = 0.0
    for i in range(A.shape[0]):
        t = -b[i]
        for j in range(nx):
            t += A[i, j] * x[j]
        r[i] = t
        if t > viol or math.isnan(t):
            viol = t
    return (SOLVED if viol <= tol else RESIDUAL), viol


@jit(inline="always")
def _objective(x, q_ref, b, soft_rows, hard_rows, sw, W, fp):
    """``(f(x), worse than stopping)``: ``f = ||q_dot - q_ref||^2_W + sum l delta^2``, compared
    with stopping (``q_dot = 0``, ``delta = max(0, -h)``, feasible when the hard rows hold at 0)
    within what ``residual_tol`` allows."""
    n, tol = q_ref.shape[0], fp[P_RESIDUAL_TOL]
    e2 = r2 = s_x = s_0 = 0.0
    for i in range(n):
        d = x[i] - q_ref[i]
        e2 += d * d
        r2 += q_ref[i] * q_ref[i]
    for j in range(sw.shape[0]):
        d = x[n + j]
        s_x += sw[j] * (d * d)
        v = b[soft_rows[j]]
        if v < 0.0:
            s_0 += sw[j] * (v * v)
    f_x = W * e2 + s_x
    for i in range(hard_rows.shape[0]):
        if b[hard_rows[i]] < -tol:
            return f_x, False  # 0 violates a hard row: nothing to compare with
    f_0 = W * r2 + s_0
    return f_x, not f_x <= f_0 * (1.0 + 1e-6) + (fp[P_SLACK_WEIGHT_SUM] + W * n) * tol * tol + 1e-12


@jit(inline="always")
def _command(x, a, lb, ub, fp, q_safe, scratch):
    """``q_safe = clip(x[:n], lb, ub)``, moved onto the passivity row ``a . q >= -(T - eps)``
    if it misses it by the solver's tolerance: ``q + c a`` with ``c = (-rhs - flow + 1e-15 J) /
    ||a||^2`` (the smallest change; the 1e-15 J puts it on the safe side of the rounding),
    clipped, if the row then holds; else scaled towards 0 (``q rhs / -flow``: 0 satisfies both).
    Returns ``(passivity row binding, flow a . q_safe)``."""
    n = q_safe.shape[0]
    for i in range(n):
        q_safe[i] = _clip(x[i], lb[i], ub[i])
    flow = _dot(a, q_safe)
    if fp[P_USE_TANK] == 0.0:
        return False, flow
    # rhs >= 0: T can sit a rounding error below eps after a step that drained the tank, and a
    # negative rhs would make the scaling below push q_safe up past the bounds
    rhs = max(fp[S_T] - fp[P_EPS], 0.0)
    aa = _dot(a, a)
    passive = flow <= -rhs + fp[P_RESIDUAL_TOL] and aa != 0.0
    if not flow < -rhs:
        return passive, flow
    c = ((-rhs - flow) + 1e-15) / aa
    for i in range(n):
        scratch[i] = _clip(q_safe[i] + c * a[i], lb[i], ub[i])
    flow1 = _dot(a, scratch)
    f = rhs / -flow
    for i in range(n):
        q_safe[i] = scratch[i] if flow1 >= -rhs else q_safe[i] * f
    return passive, _dot(a, q_safe)


def finish_step(x, found, flat, fp, ib, q_ref, q_nom, J, v_new, q_safe):
    """Check the solver's answer ``x`` (``found``: the solver said it solved) and apply it, or
    fall back to zero velocity (see the module docstring). Writes ``q_safe`` (n,), clamps
    ``v_new`` (6,) (anti-wind-up) and ``fp``'s outputs; returns :data:`SOLVED` or the fault."""
    n, nx, m2, ns = ib[IB_N], ib[IB_NX], ib[IB_M2], ib[IB_NS]
    n_fam, n_rows = ib[IB_NFAM], ib[IB_NROWS]
    A = flat[ib[IB_A] : ib[IB_A] + m2 * nx].reshape((m2, nx))
    b, r = flat[ib[IB_B] : ib[IB_B] + m2], flat[ib[IB_R] : ib[IB_R] + m2]
    lb, ub = flat[ib[IB_LB] : ib[IB_LB] + nx], flat[ib[IB_UB] : ib[IB_UB] + nx]
    sw = flat[ib[IB_SW] : ib[IB_SW] + ns]
    rows = ib[IB_HEADER : IB_HEADER + n_rows]
    spans = ib[IB_HEADER + n_rows : IB_HEADER + n_rows + 2 * n_fam].reshape((n_fam, 2))
    _, _, _, _, o_a, _, _, _, _, o_slack = fp_offsets(n)
    a, slack = fp[o_a : o_a + n], fp[o_slack : o_slack + n_fam]
    code, viol = _check_answer(x, A, b, r, fp[P_RESIDUAL_TOL])
    if code == SOLVED and not found:
        code = SOLVER_STATUS
    f_x, passive, flow = math.nan, False, 0.0
    if code == SOLVED:
        f_x, worse = _objective(x, q_ref, b, rows[:ns], rows[ns:], sw, fp[O_W], fp)
        code = SUBOPTIMAL if worse else SOLVED
    if code == SOLVED:
        passive, flow = _command(x, a, lb, ub, fp, q_safe, r)
    else:
        q_safe[:] = 0.0
        f_x = math.nan
    for f in range(n_fam):
        lo, hi = spans[f, 0], spans[f, 1]
        m = 0.0
        if code == SOLVED and lo >= 0:
            m = x[lo]
            for i in range(lo + 1, hi):
                m = x[i] if x[i] > m else m
        slack[f] = m
    dq = r[:n]  # the scratch again
    c2 = 0.0
    for i in range(n):
        dq[i] = q_safe[i] - q_nom[i]
        c2 += dq[i] * dq[i]
    if fp[P_ANTI_WINDUP] != 0.0:
        clamp_to_realised(v_new, J, dq)
    fp[O_T], fp[O_FLOW] = tank_step(fp[S_T], fp[P_T_MAX], flow, fp[O_DROPOUT] == 0.0)
    fp[O_MAX_RESIDUAL] = viol if viol > 0.0 else 0.0
    fp[O_OBJECTIVE], fp[O_PASSIVE] = f_x, 1.0 if passive else 0.0
    fp[O_CORRECTION] = math.sqrt(c2)
    return code


def barrier_minima(points, radii, obs_pos, q, scale, q_max, q_min, D_min, xi_s, p, goal_pos, xi_p):
    """``(min h_obstacle, obstacle distance, min h_joint_limits, h_goal)`` of a state, for
    :meth:`filters.core.SafetyFilter.evaluate` (the wrapper's ``info`` of every new state): the
    barriers' own functions, in one call."""
    h_obs_min, dist = obstacle_minima(points, radii, obs_pos, xi_s, D_min)
    h_jl_min = joint_limit_minimum(q, q_min, q_max, scale)
    return h_obs_min, dist, h_jl_min, goal_value(p, goal_pos, xi_p)[0]


def human_minima(rc, rj, rr, hc, hvel, hr, hg, v_max, prm):
    """``(pairs within the cut-off, min human h, min distance [m], min SSM h)`` of
    :func:`filters.barriers.human_rows` without the rows (``prm``: its parameters), for
    :meth:`filters.core.SafetyFilter.evaluate`."""
    none = np.full(3, -1, dtype=np.int64)
    G, b = np.zeros((0, rj.shape[3])), np.zeros(0)
    count, h_min, dist, h_ssm = human_rows(
        rc, rj, rr, hc, hvel, hr, hg, v_max, prm, G, b, none, 0, b
    )
    return float(count), h_min, dist, h_ssm


# --------------------------------------------------------------------------------------------
# the solvers' inputs (filters.solvers.daqp, filters.solvers.piqp)
# --------------------------------------------------------------------------------------------
@jit(inline="always")
def _daqp_inputs(G, h, lb, ub, mode, Gs, bu, bl, P, P_last):
    """``DaqpBackend``'s data for DAQP: ``bu = [min(ub, 1e30); h']``, ``bl = [max(lb,
    -1e30); -1e30]``, rows scaled by their norm where ``mode[i]`` is 1 (always) or 2 (if the norm
    is outside [1e-3, 1e3]), every ``h'`` capped at 1e30. Returns the flags :data:`DAQP_SCALED`
    (pass ``Gs``), :data:`DAQP_NEW_H` (pass ``P``: :func:`_daqp_hessian`) and
    :data:`DAQP_NEW_BL` (an entry of ``bl`` changed)."""
    m, n = G.shape
    bits = bl.view(np.int64)  # compared bit for bit: 0.0 and -0.0 differ, a NaN is itself
    flags = 0
    for j in range(n + m):
        old = bits[j]
        bl[j] = lb[j] if j < n and lb[j] >= -1e30 else -1e30
        if bits[j] != old:
            flags |= DAQP_NEW_BL
    for j in range(n):
        bu[j] = ub[j] if ub[j] <= 1e30 else 1e30
    return flags | _daqp_hessian(P, P_last, n) | _daqp_rows(G, h, mode, Gs, bu)


@jit(inline="always")
def _daqp_hessian(P, P_last, n):
    """:data:`DAQP_NEW_H` if ``P`` differs bit for bit from ``P_last[:n * n]`` (then copied
    there, with ``P_last[n * n] = 1.0`` if it is diagonal) or is not diagonal, else 0."""
    if P.shape[0] != n or P.shape[1] != n or P_last.shape[0] != n * n + 1:
        return DAQP_NEW_H  # DAQP's update decides (P_last unused)
    new_bits = P.reshape(n * n).view(np.int64)
    last_bits = P_last.view(np.int64)
    diff = 0
    for i in range(n * n):  # no early exit: vectorised, faster when P is the same
        diff |= new_bits[i] ^ last_bits[i]
    if diff == 0:  # the same P: DAQP's factor is passed anyway if it is not diagonal
        return 0 if P_last[n * n] == 1.0 else DAQP_NEW_H
    last_bits[: n * n] = new_bits
    diagonal = 1.0
    for i in range(n):
        for j in range(n):
            if i != j and P[i, j] != 0.0:
                diagonal = 0.0
    P_last[n * n] = diagonal
    return DAQP_NEW_H


@jit(inline="always")
def _daqp_rows(G, h, mode, Gs, bu):
    """The rows' part of :func:`_daqp_inputs`: ``bu[n:]`` and the scaled rows (flags
    :data:`DAQP_SCALED`)."""
    m, n = G.shape
    flags = 0
    for i in range(m):
        hi = h[i]
        s = 0.0
        if mode[i] != 0:
            for j in range(n):
                s += G[i, j] * G[i, j]
            s = math.sqrt(s)
        if mode[i] == 1 or (mode[i] == 2 and not 1e-3 <= s <= 1e3 and s > 0.0):
            if not flags & DAQP_SCALED:
                Gs[:, :] = G
                flags |= DAQP_SCALED
            if mode[i] == 1:  # as _row_norms and a division
                s = max(s, 1e-150)
                for j in range(n):
                    Gs[i, j] = G[i, j] / s
                hi = hi / s
            else:  # DaqpBackend's single row: times 1 / norm, the capped h divided
                inv = 1.0 / s
                for j in range(n):
                    Gs[i, j] = G[i, j] * inv
                hi = (hi if hi <= 1e30 else 1e30) / s
        bu[n + i] = hi if hi <= 1e30 else 1e30
    return flags


@jit
def _piqp_reduce(P, q, G, h, lb, ub, slack_col, Pr, qr, Gr, hr, lbr, ubr, cols, rows):
    """``PiqpBackend``'s QP without the rows the bounds imply (:func:`_implied`), each with its
    slack column if that is a pure slack (:func:`_pure_slack`, -1 in ``slack_col``: none):
    returns ``(nr, mr)``, the kept columns ``cols`` (nr,) and rows ``rows`` (mr,); ``Pr``
    (nr * nr) and ``Gr`` (mr * nr) column-major, ``qr, lbr, ubr`` (nr,), ``hr`` (mr,)."""
    m, n = G.shape
    drop_col = np.zeros(n, dtype=np.bool_)
    mr = 0
    for i in range(m):
        c = slack_col[i]
        implied = _implied(G, h, lb, ub, i, c)
        if implied and c >= 0:  # its slack must be a pure slack to go with it
            implied = _pure_slack(P, q, G, lb, ub, i, c)
            drop_col[c] = implied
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
        qr[jj], lbr[jj], ubr[jj] = q[j], lb[j], ub[j]
        for ii in range(nr):
            Pr[jj * nr + ii] = P[cols[ii], j]
        for ii in range(mr):
            Gr[jj * mr + ii] = G[rows[ii], j]
    for ii in range(mr):
        hr[ii] = h[rows[ii]]
    return nr, mr


@jit
def _implied(G, h, lb, ub, i, c):
    """Row ``i`` holds over the whole box: ``sum_j max(G_ij lb_j, G_ij ub_j) <= h_i``, its slack
    column ``c`` left out."""
    mb = 0.0
    for j in range(G.shape[1]):
        g = G[i, j]
        if j != c and g != 0.0:
            mb += g * ub[j] if g > 0.0 else g * lb[j]
    return mb <= h[i]


@jit
def _pure_slack(P, q, G, lb, ub, i, c):
    """Column ``c`` is a pure slack of row ``i`` (0 at the optimum once the row is dropped): only
    in that row, in ``P`` only on the diagonal, ``q_c = 0``, ``lb_c <= 0 <= ub_c``."""
    if not (q[c] == 0.0 and lb[c] <= 0.0 <= ub[c]):
        return False
    for j in range(G.shape[1]):
        if j != c and (P[c, j] != 0.0 or P[j, c] != 0.0):
            return False
    for ii in range(G.shape[0]):
        if ii != i and G[ii, c] != 0.0:
            return False
    return True


@jit
def _piqp_expand(xr, nr, cols, G, h, slack_col, x):
    """``x`` (n,) from the reduced solution ``xr``: the kept columns, and each dropped slack
    ``delta_i = max(0, G_i x - h_i)`` (0 up to the solver's tolerance: its row is implied)."""
    m, n = G.shape
    x[:n] = 0.0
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


_KERNELS: Kernels | None = None


def _say_if_compiling() -> None:
    """One line on stderr when numba's cache of these kernels (``__pycache__`` beside this file)
    is missing or older than the source: the first filter then compiles for ~20 s, once after an
    install or an edit (the environment says the same of its own kernels)."""
    import os
    import sys
    from pathlib import Path

    src = Path(__file__)
    caches = (src.parent / "__pycache__").glob("_kernels.*")
    fresh = any(f.suffix == ".nbi" and f.stat().st_mtime >= src.stat().st_mtime for f in caches)
    if not fresh and "NUMBA_CACHE_DIR" not in os.environ:
        print("filters: compiling the filter's kernels, once: ~20 s", file=sys.stderr, flush=True)


class Kernels(NamedTuple):
    """The compiled functions, by name (:func:`kernels`)."""

    build_step: Any  # the step's build with the table rows (and the person's, if any)
    finish_step: Any
    daqp_inputs: Any
    piqp_reduce: Any
    piqp_expand: Any
    barrier_minima: Any
    table_minimum: Any
    build_step_free: Any  # without table rows or a person
    build_step_human: Any  # with the person's rows, without table rows
    human_minima: Any


def kernels() -> Kernels:
    """The compiled :class:`Kernels`, made on the first call (loaded from numba's on-disk cache,
    or compiled once after an install or an edit of this package)."""
    global _KERNELS
    if _KERNELS is None:
        _say_if_compiling()
        from numba import types as t

        f8, i8, b1 = t.float64, t.int64, t.boolean
        v, m2, m3 = t.Array(f8, 1, "C"), t.Array(f8, 2, "C"), t.Array(f8, 3, "C")
        iv, m4, bv = t.Array(i8, 1, "C"), t.Array(f8, 4, "C"), t.Array(b1, 1, "C")
        state = (f8, v, v, v, m2, m2, m3, v, v, v, v, v, v)  # dt, q_nom, ... wrench, v_a
        human = (m3, m4, v, m3, m3, v, bv, v)  # rc, rj, rr, hc, hvel, hr, hg, v_max
        sigs = (
            (build_step, i8(*state, m2, m3, f8, *human, v, v, iv, v, v, v)),
            (finish_step, i8(v, b1, v, v, iv, v, v, m2, v, v)),
            (_daqp_inputs.py_func, i8(m2, v, v, v, iv, m2, v, v, m2, v)),
            (_piqp_reduce.py_func, t.UniTuple(i8, 2)(m2, v, m2, v, v, v, iv, *[v] * 6, iv, iv)),
            (_piqp_expand.py_func, t.none(v, i8, iv, m2, v, iv, v)),
            (barrier_minima, t.UniTuple(f8, 4)(m2, v, v, v, v, v, v, f8, f8, v, v, f8)),
            (table_minimum.py_func, f8(m2, f8, f8)),
            (build_step_free, i8(*state, v, v, iv, v, v, v)),
            (build_step_human, i8(*state, *human, v, v, iv, v, v, v)),
            (human_minima, t.UniTuple(f8, 4)(*human, v)),
        )
        _KERNELS = Kernels(*(jit(fn, signature=sig) for fn, sig in sigs))
    return _KERNELS
