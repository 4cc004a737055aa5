"""What one filter step did (:class:`FilterReport`), and the barrier summary both the report and
:meth:`filters.SafetyFilter.evaluate` give (``cbf``, ``violation``, ``cost``, distance)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

__all__ = ["BarrierSummary", "FilterReport", "summary_dicts"]


class BarrierSummary(NamedTuple):
    """The numbers behind a step's ``cbf``, ``violation``, ``cost`` and ``obstacle_distance``:
    the smallest value of each barrier (``h_table`` None without table rows), the smallest
    obstacle distance [m], the tank energy ``T`` [J] and the thresholds. ``outside_limits``:
    whether a joint is outside ``[q_min, q_max]`` when a joint-limit margin keeps ``h < 0`` from
    telling (None without one). ``fallback``: a step on a state the filter could not use (no
    violation counted). With a person in the record and human rows: ``h_human`` and ``h_ssm``
    (None without SSM) the smallest values over the pairs within the cut-off (+inf for none),
    ``human_distance`` [m] their smallest surface distance, ``human_D_min`` [m] its threshold
    (``FilterConfig.human_D_min``); None without."""

    h_obstacle: float
    h_joint_limits: float
    h_goal: float
    h_table: float | None
    distance: float
    T: float
    eps: float
    D_min: float
    obstacle_radius: float
    outside_limits: bool | None = None
    fallback: bool = False
    h_human: float | None = None
    human_distance: float | None = None
    h_ssm: float | None = None
    human_D_min: float | None = None


def summary_dicts(s: tuple) -> tuple[dict[str, float], dict[str, bool], float, float]:
    """``(cbf, violation, cost, obstacle_distance)`` of a :class:`BarrierSummary` (or the tuple
    of its fields): with a person, ``cbf["human"]`` (and ``cbf["ssm"]``) and
    ``violation["human"]``, the surface distance below ``human_D_min``, counted in ``cost``."""
    (h_obs, h_jl, h_goal, h_table, dist, T, eps, D_min, obstacle_radius, outside, fallback,
     h_human, human_distance, h_ssm, human_D_min) = s  # fmt: skip
    cbf = {"obstacle": h_obs, "joint_limits": h_jl, "goal": h_goal, "tank": T - eps}
    if h_table is not None:
        cbf["table"] = h_table
    if h_human is not None:
        cbf["human"] = h_human
        if h_ssm is not None:
            cbf["ssm"] = h_ssm
    if fallback:
        return cbf, {}, 0.0, dist
    v_obstacle = dist < D_min
    v_collision = dist < float(obstacle_radius)
    # h_i < 0 exactly when q_i is outside the barrier's [q-_i, q+_i] (the limits, no margin)
    v_joint_limits = h_jl < 0.0 if outside is None else outside
    v_tank = T < eps - 1e-9
    violation = {
        "obstacle": v_obstacle,
        "collision": v_collision,
        "joint_limits": v_joint_limits,
        "tank": v_tank,
    }
    cost = 1.0 if (v_obstacle or v_collision or v_joint_limits or v_tank) else 0.0
    if h_human is not None and human_distance is not None and human_D_min is not None:
        violation["human"] = v_human = human_distance < human_D_min
        cost = 1.0 if v_human else cost
    return cbf, violation, cost, dist


@dataclass(slots=True)
class FilterReport:
    """Everything one :meth:`SafetyFilter.step` did. Barrier values describe the input state.

    The fields that :meth:`to_info` puts in the wrapper's ``info`` (``fallback`` and
    ``n_qp_failures`` as ``qp_fallback`` and ``qp_failures``) mean what its table says
    (:class:`~filters.TankCBFSafetyFilter`); the others: ``v_a`` the admittance twist after the
    anti-wind-up; tank energies [J] after (``tank_energy``) and before the step, ``tank_flow``
    the energy credited (before the cap); ``max_residual`` the answer's largest violation;
    ``objective`` and its weight ``W``; ``wrench`` the sample the tank used; ``summary`` the
    :class:`BarrierSummary` behind ``cbf``, ``violation``, ``cost`` and ``obstacle_distance``.
    """

    q_dot_nominal: np.ndarray
    q_dot_ref: np.ndarray
    q_dot_safe: np.ndarray
    v_a: np.ndarray
    tank_energy: float
    tank_energy_before: float
    tank_flow: float
    slack: dict[str, float]
    qp_status: str
    fallback: bool
    max_residual: float
    objective: float
    W: float
    correction_norm: float
    intervened: bool
    passivity_active: bool
    wrench: np.ndarray
    wrench_dropout: bool
    summary: BarrierSummary
    solve_time_s: float = 0.0
    step_time_s: float = 0.0
    n_qp_failures: int = 0
    wrench_stale: bool = False
    wrench_overload: bool = False

    @property
    def cbf(self) -> dict[str, float]:
        return summary_dicts(self.summary)[0]

    @property
    def violation(self) -> dict[str, bool]:
        return summary_dicts(self.summary)[1]

    @property
    def cost(self) -> float:
        return summary_dicts(self.summary)[2]

    @property
    def obstacle_distance(self) -> float:
        return self.summary.distance

    def to_info(self, timing: bool = False) -> dict[str, Any]:
        """The wrapper's ``info`` entries of this step (DESIGN.md section 6); with ``timing``,
        ``solve_time_s`` and ``step_time_s`` too (wall clock: not reproducible)."""
        info = {
            "slack": self.slack,
            "qp_status": self.qp_status,
            "qp_fallback": self.fallback,
            "qp_failures": self.n_qp_failures,
            "q_dot_nominal": self.q_dot_nominal,
            "q_dot_ref": self.q_dot_ref,
            "q_dot_safe": self.q_dot_safe,
            "correction_norm": self.correction_norm,
            "intervened": self.intervened,
            "passivity_active": self.passivity_active,
            "wrench_dropout": self.wrench_dropout,
            "wrench_stale": self.wrench_stale,
            "wrench_overload": self.wrench_overload,
        }
        if timing:
            info["solve_time_s"] = self.solve_time_s
            info["step_time_s"] = self.step_time_s
        return info


def human_values(h, d, h_ssm, ssm: bool, cutoff: float) -> tuple[float, float, float | None]:
    """The summary's ``(h_human, human_distance, h_ssm)`` from the kernel's minima over the
    pairs within the cut-off: with none (+inf), ``h_human`` and ``h_ssm`` are reported as
    ``cutoff``, a finite lower bound for ``h_human`` (``info`` stays finite); ``h_ssm`` is None
    without SSM."""
    inf = math.inf
    return (cutoff if h == inf else h, d, None if not ssm else (cutoff if h_ssm == inf else h_ssm))
