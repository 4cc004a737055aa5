"""Barrier values and violations of a state, without solving anything
(:meth:`filters.SafetyFilter.evaluate`): the wrapper's ``info`` of every new state."""

from __future__ import annotations

import numpy as np

from .barriers import GoalBarrier, HumanBarrier, JointLimitBarrier, ObstacleBarrier, TableBarrier
from .report import human_values, summary_dicts
from .state import _NeedsConversion

__all__ = ["barrier_minima", "evaluate", "human_minima"]

_min_reduce = np.minimum.reduce


def barrier_minima(f, state) -> tuple[float, float, float, float]:
    """``(min h_obstacle, smallest distance [m], min h_joint_limits, h_goal)`` of ``state`` for
    filter ``f``: one compiled call of the barriers' functions, or the barrier objects (arrays
    of another type or layout, barrier subclasses)."""
    obstacle, jl = f.barriers["obstacle"], f.barriers["joint_limits"]
    xi_p = f.config.xi_p
    if type(obstacle) is ObstacleBarrier and type(jl) is JointLimitBarrier:
        try:
            return f.kernels.barrier_minima(
                state.points, state.point_radii, state.obstacle_pos, state.q, jl.scale, jl.q_max,
                jl.q_min, obstacle.D_min, obstacle.xi_s, state.p, state.goal_pos, xi_p,
            )  # fmt: skip
        except TypeError:  # no such compiled signature: the objects convert
            pass
    h_obs = float(_min_reduce(obstacle.compute_barrier(state)))
    dist = ObstacleBarrier(1.0, 0.0).minima(state)[1]  # geometry, whatever the barrier
    h_jl = float(_min_reduce(jl.compute_barrier(state)))
    return h_obs, dist, h_jl, float(GoalBarrier(xi_p).compute_barrier(state)[0])


def table_min(f, state) -> float | None:
    """The smallest table barrier value (NaN if one is not finite), None without table rows."""
    table = f.barriers.get("table")
    if table is None:
        return None
    tp, th = getattr(state, "table_points", None), getattr(state, "table_height", None)
    if type(table) is TableBarrier:
        try:
            return f.kernels.table_minimum(tp, th, table.margin)
        except TypeError:  # another type, or missing: the checks below raise or convert
            pass
    f._check_table(state)
    return float(_min_reduce(table.compute_barrier(state)))


def human_minima(f, state) -> tuple[float | None, float | None, float | None]:
    """``(min h_human, smallest distance [m], min h_ssm)`` over the pairs within the cut-off of
    the filter ``f``'s human barrier (+inf for none; ``h_ssm`` None without SSM), or Nones
    without a person or human rows: one compiled call (the barrier object's otherwise)."""
    human = f.barriers.get("human")
    if human is None:
        return None, None, None
    try:
        hum = f._human_fields(state)
    except _NeedsConversion:  # another type: the barrier object converts
        hum = ()
    if hum is None:
        return None, None, None
    if type(human) is HumanBarrier and hum:
        try:
            _, h, d, h_ssm = f.kernels.human_minima(*hum, human.params())
            return human_values(h, d, h_ssm, human.ssm is not None, human.cutoff)
        except TypeError:  # no such compiled signature: the object converts
            pass
    h, d, h_ssm, _ = human.minima(state)
    return human_values(h, d, h_ssm, human.ssm is not None, human.cutoff)


def evaluate(f, state) -> tuple[dict[str, float], dict[str, bool], float, float]:
    """``(cbf, violation, cost, obstacle_distance)`` of ``state`` for filter ``f`` (as in
    :class:`~filters.report.FilterReport`, ``cbf["tank"] = T - eps`` for the current tank),
    without solving anything; :meth:`SafetyFilter.evaluate` is this function."""
    h_obs, dist, h_jl, h_goal = barrier_minima(f, state)
    cfg = f.config
    h_table, T, radius = table_min(f, state), f.tank.energy, state.obstacle_radius
    outside = f.outside_limits(state.q)
    return summary_dicts((  # a BarrierSummary's fields
        h_obs, h_jl, h_goal, h_table, dist, T, cfg.eps, cfg.D_min, radius, outside, False,
        *human_minima(f, state), cfg.human_D_min,
    ))  # fmt: skip
