"""The paper's three experiments in simulation, and the failure the tank prevents.

Benzi and Secchi validate their architecture on a UR10e in three experiments (section
"Experiments", one figure each); this module defines them on the ``CollabUR10e-v0`` scenes, runs
them through the :class:`filters.TankCBFSafetyFilter` wrapper with a zero nominal command (the
robot is driven by the filter's own tasks and the admittance only, as in the paper), records one
row per 2 ms control step (:data:`COLUMNS`) and checks the properties the paper describes. Each
check compares with the state just before the effect it claims (h_pos at the grab, not at t = 0;
the tank when the tool enters the potential's range, ...); :data:`CHECKS` lists them.

====================  ==========================================================================
``guided``            goal CBF ``h_pos = -xi_p ||x - x_goal||^2`` (xi_p = 5); the operator grabs
                      the tool, moves it around and releases it; the robot then resumes its way to
                      the goal (scene ``paper_guided``).
``obstacle``          the same task while an obstacle crosses the robot's path; the obstacle CBF
                      keeps D_min = 0.25 m (scene ``paper_obstacle``).
``passivity``         the paper's mechanism: variable admittance (M = 0.75 / 0.25 kg, D = 0.05 /
                      0.025 N s/m) with the repulsive potential of an obstacle that walks in at
                      0.05 m/s (scene ``paper_passivity_moving``). The potential moves with the
                      obstacle, so it is time-varying and does work on the tool that nobody put in:
                      the tank pays for it while the operator holds the tool near the obstacle,
                      falls to eps, and the passivity row keeps it there. ``T_max = 5 J`` is never
                      reached (the cap discards nothing).
``no_tank``           the same run without the passivity row: the tank it would have needed goes
                      below 0.
``passivity_capped``  the earlier variant: static obstacle (scene ``paper_passivity``), the tank
                      started full at ``T(0) = T_max = 1 J``; the operator pushes the tool into the
                      field and lets it come back. A static potential is conservative: it gives
                      back only what the operator stored in it, so the tank falls to eps only
                      because the cap discarded that energy on the way in (``cap_discarded``).
====================  ==========================================================================

Choices made here (the paper gives no value; each is a :class:`filters.FilterConfig` field):

* goal slack weight ``l = 100`` (the library default 1 makes the goal row so soft near the goal that
  ``h_pos`` decays like ``1/t``), metric ``kappa = 0.1 1/N^2`` (the admittance outweighs the goal
  task as soon as the operator pulls with a few newtons, so the operator, not the goal task, leads),
  ``K_rep = 0`` in the first two experiments (the potential belongs to the third one).
* passivity: ``K_rep = 2 N m^3`` (about 11 N at the tool where the operator holds it), ``T(0) =
  1 J``, ``T_max = 5 J`` (the library defaults), goal task off (the admittance alone moves the
  robot).
* the tank is charged with the commanded task velocity (``gamma = J q_dot``, as in the paper); the
  stiff PI servos deliver it against the operator's pull up to their tracking error, so the tank's
  account is that of the motion the robot performs.

``time_scale < 1`` compresses every scheduled time of a scene (operator windows, intent paths,
obstacle trajectory) and the run's duration, and speeds the CBFs up by the same factor
(``alpha / time_scale``), so a shortened run shows the same story (the tests use it).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import gymnasium as gym
import numpy as np

import envs  # noqa: F401  (registers CollabUR10e-v0)
from envs.collab_ur10e import CollabUR10eEnv
from envs.human import (
    HandWaypoints,
    IntentPath,
    InteractionWindow,
    PushPull,
    TowardsObstacle,
    TowardsPoint,
)
from envs.scenarios import Scenario, make_scenario
from envs.trajectories import Circle, LinearPass, Static, Waypoints, min_jerk
from filters import FilterConfig
from filters.admittance import repulsive_force

__all__ = [
    "CHECKS",
    "COLUMNS",
    "EXPERIMENTS",
    "ExperimentResult",
    "ExperimentSpec",
    "TowardsObstacleAndBack",
    "check",
    "filter_config",
    "format_table",
    "plot_experiment",
    "run_experiment",
    "run_experiments",
    "scenario_for",
    "spec",
    "summarize",
    "write_csv",
]

EXPERIMENTS = ("guided", "obstacle", "passivity", "no_tank", "passivity_capped")
DT = 0.002  # [s] the environment's control period (checked against the env in run_experiment)

#: Trace columns and their units: one row per control step; the state after the step, and the
#: step's own command (powers, correction, weight) computed on the state the command acted on.
COLUMNS: dict[str, str] = {
    "t": "s",
    "h_pos": "m^2 (xi_p = 5)",
    "goal_distance": "m",
    "force_norm": "N",  # ||F_e||, force part of the F/T reading
    "distance": "m",  # whole arm: smallest over robot points (capsule surfaces), what D_min holds
    "tip_distance": "m",  # ||p - p_obs||, tool tip (TCP) to obstacle centre: the paper's d
    "tip_x": "m",
    "tip_y": "m",
    "tip_z": "m",
    "tank_energy": "J",
    "port_power": "W",  # F_e . J q_dot_safe: > 0 the operator gives energy to the robot
    "potential_power": "W",  # F_rep . v (v the tool's commanded velocity): > 0 the potential
    #                          pushes the tool back, which is what drains the tank
    "energy_to_operator": "J",  # -int port_power dt: what the robot gave out net
    "cap_discarded": "J",  # cumulative: what the T_max cap has thrown away so far
    "repulsive_force": "N",  # ||F_rep|| of the admittance's potential
    "admittance_speed": "m/s",  # ||v_a|| (translation) after the anti-wind-up
    "correction": "rad/s",  # ||q_dot_safe - q_dot_ref||: what the QP changed
    "qp_weight": "1",  # W = min(1 + kappa ||F_e||^2, W_max)
    "at_speed_bound": "0/1",  # some |q_dot_safe_i| at its bound qd_max_i
    "jacobian_sigma_min": "m/rad",  # smallest singular value of J (damped inverse below 0.05)
    "human_active": "0/1",
    "human_force": "N",
    "passivity_active": "0/1",
    "qp_fallback": "0/1",
}


# ------------------------------------------------------------------------------------------
# the operator's intent path of the passivity_capped experiment
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TowardsObstacleAndBack(IntentPath):
    """Hand: min-jerk from the grab point towards the obstacle (stopping ``stop_distance`` [m] from
    its centre) in ``approach`` [s], hold for ``hold`` [s], min-jerk back to the grab point in
    ``back`` [s], then stay there."""

    stop_distance: float = 0.2
    approach: float = 2.0
    hold: float = 1.5
    back: float = 2.5

    def hand(self, s, x0, obstacle_pos):
        r = obstacle_pos - x0
        n = float(np.linalg.norm(r))
        target = x0 if n <= self.stop_distance else obstacle_pos - (self.stop_distance / n) * r
        if s < self.approach:
            b, _ = min_jerk(s / self.approach)
        elif s < self.approach + self.hold:
            b = 1.0
        else:
            b = 1.0 - min_jerk((s - self.approach - self.hold) / self.back)[0]
        return x0 + b * (target - x0)


# ------------------------------------------------------------------------------------------
# definitions
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ExperimentSpec:
    """One experiment: its scene, its filter configuration and its length.

    Attributes:
        name: one of :data:`EXPERIMENTS`. title: figure title. paper: what the paper shows.
        scene: name of the env scenario it starts from. duration: run length [s] at time_scale 1.
        config: :class:`filters.FilterConfig` fields changed from the defaults.
        kind: which checks apply (``guided``, ``obstacle``, ``passivity``, ``no_tank``,
            ``passivity_capped``).
    """

    name: str
    title: str
    paper: str
    scene: str
    duration: float
    config: dict[str, Any] = field(default_factory=dict)
    kind: str = ""


_TASK = {"goal_task": True, "slack_weight_goal": 100.0, "kappa": 0.1, "K_rep": 0.0}
_PASSIVITY = {"goal_task": False, "kappa": 0.1, "K_rep": 2.0, "T0": 1.0, "T_max": 5.0}
_CAPPED = {"goal_task": False, "kappa": 0.1, "K_rep": 1.0, "T0": 1.0, "T_max": 1.0}

_SPECS = {
    "guided": ExperimentSpec(
        "guided",
        "Guided: goal CBF while the operator moves the tool around",
        'Fig. "h_pos vs F_e": h_pos over time and the norm of the measured force',
        "paper_guided",
        10.0,
        dict(_TASK),
        "guided",
    ),
    "obstacle": ExperimentSpec(
        "obstacle",
        "Obstacle: goal CBF while an obstacle crosses the robot's path",
        'Fig. "h_pos vs d": h_pos over time and the distance to the obstacle',
        "paper_obstacle",
        10.0,
        dict(_TASK),
        "obstacle",
    ),
    "passivity": ExperimentSpec(
        "passivity",
        "Passivity: variable admittance with the time-varying potential of a moving obstacle",
        'Fig. "tank energy": the tank approaches eps and the constraint keeps it there',
        "paper_passivity_moving",
        10.0,
        dict(_PASSIVITY),
        "passivity",
    ),
    "no_tank": ExperimentSpec(
        "no_tank",
        "No tank: the same run without the passivity constraint",
        "(ours) the energy the controller gives out without the tank",
        "paper_passivity_moving",
        10.0,
        dict(_PASSIVITY, use_tank=False),
        "no_tank",
    ),
    "passivity_capped": ExperimentSpec(
        "passivity_capped",
        "Passivity, capped variant: static obstacle, tank started full at T(0) = T_max = 1 J",
        "(ours) the tank drained through the cap, not through the potential",
        "paper_passivity",
        9.0,
        dict(_CAPPED),
        "passivity_capped",
    ),
}


def spec(name: str) -> ExperimentSpec:
    """The :class:`ExperimentSpec` of experiment ``name``."""
    if name not in _SPECS:
        raise ValueError(f"unknown experiment {name!r}; choose from {list(EXPERIMENTS)}")
    return _SPECS[name]


def _scale_path(path: IntentPath, s: float) -> IntentPath:
    if isinstance(path, TowardsObstacleAndBack):
        return dataclasses.replace(
            path, approach=path.approach * s, hold=path.hold * s, back=path.back * s
        )
    if isinstance(path, TowardsObstacle | TowardsPoint):
        return dataclasses.replace(path, duration=path.duration * s)
    if isinstance(path, HandWaypoints):
        return dataclasses.replace(path, segment=path.segment * s)
    if isinstance(path, PushPull):
        return dataclasses.replace(path, frequency=path.frequency / s)
    raise ValueError(f"cannot time-scale an intent path of type {type(path).__name__}")


def _scale_obstacle(traj, s: float):
    if isinstance(traj, Static):
        return traj
    if isinstance(traj, LinearPass):
        return LinearPass(traj.start, traj.end, traj.t_start * s, traj.t_end * s)
    if isinstance(traj, Waypoints):
        return Waypoints(traj.points, traj.times * s)
    if isinstance(traj, Circle):
        return Circle(traj.center, traj.radius, traj.period * s, traj.phase)
    raise ValueError(f"cannot time-scale an obstacle trajectory of type {type(traj).__name__}")


def time_scaled(sc: Scenario, s: float) -> Scenario:
    """``sc`` with every scheduled time (windows, intent paths, obstacle, duration) times ``s``."""
    if s == 1.0:
        return sc
    windows = tuple(
        dataclasses.replace(
            w,
            t_start=w.t_start * s,
            t_end=w.t_end * s,
            ramp=w.ramp * s,
            path=_scale_path(w.path, s),
        )
        for w in sc.human.windows
    )
    return dataclasses.replace(
        sc,
        obstacle=_scale_obstacle(sc.obstacle, s),
        human=dataclasses.replace(sc.human, windows=windows),
        duration=sc.duration * s,
    )


def scenario_for(name: str, time_scale: float = 1.0) -> Scenario:
    """The scene of experiment ``name``: the env's paper scenario (for ``passivity_capped`` the
    operator's window extended: towards the obstacle, hold, back, :class:`TowardsObstacleAndBack`),
    every scheduled time multiplied by ``time_scale``."""
    sp = spec(name)
    sc = make_scenario(sp.scene, np.random.default_rng(0))
    if sp.name == "passivity_capped":
        (w,) = sc.human.windows
        if not isinstance(w.path, TowardsObstacle):  # pragma: no cover - the env's scene
            raise TypeError(f"the passivity scene's path is {type(w.path).__name__}")
        path = TowardsObstacleAndBack(
            stop_distance=w.path.stop_distance, approach=2.0, hold=1.5, back=2.5
        )
        window = InteractionWindow(w.t_start, w.t_start + 6.5, path, ramp=w.ramp)
        sc = dataclasses.replace(sc, human=dataclasses.replace(sc.human, windows=(window,)))
    return time_scaled(sc, float(time_scale))


def filter_config(
    name: str,
    dt: float,
    qd_max: Sequence[float] | np.ndarray,
    time_scale: float = 1.0,
    **overrides: Any,
) -> FilterConfig:
    """The :class:`filters.FilterConfig` of experiment ``name`` (paper defaults + the spec's
    changes + ``overrides``), the CBF rates divided by ``time_scale``."""
    changes = dict(spec(name).config)
    if time_scale != 1.0:
        base = FilterConfig()
        for a in ("alpha_obstacle", "alpha_joint_limits", "alpha_goal"):
            changes[a] = getattr(base, a) / time_scale
    changes.update(overrides)
    return FilterConfig(dt=float(dt), qd_max=tuple(float(v) for v in qd_max), **changes)


# ------------------------------------------------------------------------------------------
# running
# ------------------------------------------------------------------------------------------
@dataclass
class ExperimentResult:
    """A run: ``trace`` (column -> (N,) array, :data:`COLUMNS`), ``summary`` (numbers and checks),
    the ``config`` used and the scenario."""

    name: str
    trace: dict[str, np.ndarray]
    summary: dict[str, Any]
    config: FilterConfig
    scenario: Scenario


def run_experiment(
    name: str,
    time_scale: float = 1.0,
    scenario: Scenario | None = None,
    env_kwargs: dict[str, Any] | None = None,
    video_dir: str | Path | None = None,
    **overrides: Any,
) -> ExperimentResult:
    """Run experiment ``name`` (zero nominal command through the filter) and record it.

    ``video_dir``: also record the run as ``video_dir/<name>-episode-0.mp4`` (real time, with
    the safety panel: ``agents.video.record_video``; offscreen GL and moviepy needed).

    ``scenario``: a scene to use instead of :func:`scenario_for` (already time-scaled; e.g. one
    modified with ``dataclasses.replace``). ``env_kwargs``: more ``gym.make`` keyword arguments
    (e.g. ``ft_noise_std``). ``overrides``: :class:`filters.FilterConfig` fields (e.g.
    ``solver="daqp"``).
    """
    from filters import TankCBFSafetyFilter  # the wrapper imports gymnasium lazily

    if not 0.0 < time_scale <= 1.0:
        raise ValueError(f"time_scale must be in (0, 1], got {time_scale!r}")
    sp = spec(name)
    sc = scenario_for(name, time_scale) if scenario is None else scenario
    n_steps = int(round(sp.duration * time_scale / DT))
    if video_dir is not None:
        env_kwargs = {"render_mode": "rgb_array", **(env_kwargs or {})}
    base_env = gym.make(
        "CollabUR10e-v0", scenario=sc, max_episode_steps=n_steps, **(env_kwargs or {})
    )
    u = cast(CollabUR10eEnv, base_env.unwrapped)
    if not math.isclose(u.dt, DT):
        raise ValueError(f"the environment's dt = {u.dt} differs from {DT}")
    cfg = filter_config(name, u.dt, u.qd_max, time_scale, **overrides)
    filtered = TankCBFSafetyFilter(base_env, cfg)
    flt = filtered.filter  # taken before a recorder wraps it (wrappers do not forward attributes)
    env: gym.Env = filtered
    if video_dir is not None:
        from agents.video import record_video

        env = record_video(env, video_dir, name_prefix=name, title=name)
    qd_bound = np.asarray(cfg.qd_max) * (1.0 - 1e-9)
    rows = {k: np.full(n_steps, np.nan) for k in COLUMNS}
    env.reset(seed=0)
    s = u.robot_state()
    # the record the next command acts on (the record's arrays are reused by the env: copies)
    p, p_obs, J = s.p.copy(), s.obstacle_pos.copy(), s.J.copy()
    a0 = np.zeros(6)
    e_out = 0.0
    discarded = 0.0
    k = 0
    t_wall = time.perf_counter()
    for k in range(n_steps):
        _, _, terminated, truncated, info = env.step(a0)
        rep = flt.last_report
        q_dot = rep.q_dot_safe
        v = J @ q_dot  # (6,) the tool's commanded twist on the record it acted on
        F_rep = repulsive_force(p, p_obs, cfg.K_rep, cfg.D_star) if cfg.K_rep > 0 else np.zeros(3)
        e_out -= rep.tank_flow
        discarded += rep.tank_energy_before + rep.tank_flow - rep.tank_energy
        s = u.robot_state()
        F = np.nan_to_num(info["ee_force"][:3])
        rows["t"][k] = s.t
        rows["h_pos"][k] = info["cbf"]["goal"]
        rows["goal_distance"][k] = info["distance_to_goal"]
        rows["force_norm"][k] = math.sqrt(float(F @ F))
        rows["distance"][k] = info["obstacle_distance"]
        rows["tip_distance"][k] = float(np.linalg.norm(s.p - s.obstacle_pos))
        rows["tip_x"][k], rows["tip_y"][k], rows["tip_z"][k] = s.p.tolist()
        rows["tank_energy"][k] = info["tank_energy"]
        rows["port_power"][k] = rep.tank_flow / cfg.dt
        rows["potential_power"][k] = float(F_rep @ v[:3])
        rows["energy_to_operator"][k] = e_out
        rows["cap_discarded"][k] = discarded
        rows["repulsive_force"][k] = float(np.linalg.norm(F_rep))
        rows["admittance_speed"][k] = float(np.linalg.norm(rep.v_a[:3]))
        rows["correction"][k] = float(np.linalg.norm(q_dot - rep.q_dot_ref))
        rows["qp_weight"][k] = rep.W
        rows["at_speed_bound"][k] = float(np.any(np.abs(q_dot) >= qd_bound))
        rows["jacobian_sigma_min"][k] = float(np.linalg.svd(J, compute_uv=False)[-1])
        rows["human_active"][k] = float(info["human_active"])
        rows["human_force"][k] = float(np.linalg.norm(info["human_force"]))
        rows["passivity_active"][k] = float(rep.passivity_active)
        rows["qp_fallback"][k] = float(rep.fallback)
        p, p_obs, J = s.p.copy(), s.obstacle_pos.copy(), s.J.copy()
        if terminated or truncated:
            break
    wall = time.perf_counter() - t_wall
    env.close()
    trace = {k2: v2[: k + 1] for k2, v2 in rows.items()}
    summary = summarize(name, trace, cfg, sc, wall)
    return ExperimentResult(name, trace, summary, cfg, sc)


# ------------------------------------------------------------------------------------------
# what a run shows, and the checks
# ------------------------------------------------------------------------------------------
def _first(mask: np.ndarray) -> int:
    """Index of the first True of ``mask``, -1 if none."""
    i = np.flatnonzero(mask)
    return int(i[0]) if i.size else -1


def _last(mask: np.ndarray) -> int:
    """Index of the last True of ``mask``, -1 if none."""
    i = np.flatnonzero(mask)
    return int(i[-1]) if i.size else -1


def _at(a: np.ndarray, k: int) -> float:
    """``a[k]`` for a valid index ``k >= 0``, else NaN (a comparison with NaN fails a check)."""
    return float(a[k]) if 0 <= k < a.size else math.nan


def _max(a: np.ndarray) -> float:
    return float(a.max()) if a.size else math.nan


def _min(a: np.ndarray) -> float:
    return float(a.min()) if a.size else math.nan


_CONFIG_KEYS = (
    "goal_task",
    "use_tank",
    "anti_windup",
    "xi_p",
    "xi_s",
    "D_min",
    "D_star",
    "K_rep",
    "kappa",
    "W_max",
    "slack_weight_goal",
    "slack_weight_obstacle",
    "T0",
    "eps",
    "T_max",
    "alpha_goal",
    "alpha_obstacle",
    "dls_threshold",
)


def summarize(
    name: str,
    tr: dict[str, np.ndarray],
    cfg: FilterConfig,
    sc: Scenario,
    wall: float = math.nan,
) -> dict[str, Any]:
    """The numbers a run shows, the state each check compares with, and :func:`check`'s verdict.

    ``tr``: the trace (:data:`COLUMNS`) of experiment ``name`` run with ``cfg`` on ``sc``.
    """
    t, T, dt = tr["t"], tr["tank_energy"], cfg.dt
    held = tr["human_active"] > 0
    active = tr["passivity_active"] > 0
    T_before = np.concatenate([[cfg.T0], T[:-1]])  # T(k), the tank the step's row saw
    tip = np.column_stack([tr["tip_x"], tr["tip_y"], tr["tip_z"]])
    kr = _last(held)  # the last step held: what the tool does once let go
    travel = speed = math.nan
    if 0 <= kr < t.size - 1:
        travel = float(np.linalg.norm(tip[-1] - tip[kr]))
        speed = float(np.linalg.norm(np.diff(tip[kr:], axis=0), axis=1).max() / dt)
    out: dict[str, Any] = {
        "experiment": name,
        "duration_s": float(t[-1]),
        "steps": int(t.size),
        "wall_s": wall,
        "solver": cfg.solver,
        "h_pos_final": float(tr["h_pos"][-1]),
        "h_pos_min": float(tr["h_pos"].min()),
        "t_h_pos_min_s": float(t[int(np.argmin(tr["h_pos"]))]),
        "force_max_N": float(tr["force_norm"].max()),
        "force_max_free_N": _max(tr["force_norm"][~held]) if (~held).any() else 0.0,
        "distance_min_m": float(tr["distance"].min()),
        "tip_distance_min_m": float(tr["tip_distance"].min()),
        "tip_distance_at_distance_min_m": float(tr["tip_distance"][int(np.argmin(tr["distance"]))]),
        "tank_min_J": float(T.min()),
        "tank_max_J": float(T.max()),
        "tank_final_J": float(T[-1]),
        "energy_to_operator_max_J": float(tr["energy_to_operator"].max()),
        "repulsive_force_max_N": float(tr["repulsive_force"].max()),
        "passivity_active_steps": int(active.sum()),
        "passivity_active_s": float(active.sum() * dt),
        "tank_before_binding_max_J": _max(T_before[active]),
        "cap_discarded_J": float(tr["cap_discarded"][-1]),
        "steps_at_cap": int((T >= cfg.T_max - 1e-12).sum()),
        "correction_max_row_inactive": _max(tr["correction"][~active]),
        "admittance_speed_max_m_s": float(tr["admittance_speed"].max()),
        "tip_travel_after_release_m": travel,
        "tip_speed_max_after_release_m_s": speed,
        "qp_weight_max": float(tr["qp_weight"].max()),
        "steps_W_capped": int((tr["qp_weight"] >= cfg.W_max * (1.0 - 1e-12)).sum()),
        "steps_at_speed_bound": int(tr["at_speed_bound"].sum()),
        "jacobian_sigma_min": float(tr["jacobian_sigma_min"].min()),
        "steps_damped_inverse": int(
            ((tr["jacobian_sigma_min"] < cfg.dls_threshold) & (tr["admittance_speed"] > 0)).sum()
        ),
        "qp_fallbacks": int(tr["qp_fallback"].sum()),
        "operator_window_s": [[w.t_start, w.t_end] for w in sc.human.windows],
        "config": {k: getattr(cfg, k) for k in _CONFIG_KEYS},
        "config_M": list(cfg.M),
        "config_D": list(cfg.D),
    }
    kind = spec(name).kind
    if kind == "guided":
        out.update(_guided_measures(tr))
    elif kind == "obstacle":
        out.update(_obstacle_measures(tr, cfg, sc))
    else:
        out.update(_passivity_measures(tr, cfg))
    out["checks"] = check(name, out)
    out["passed"] = all(out["checks"].values())
    return out


def _guided_measures(tr) -> dict[str, float]:
    """The state at the grab (the step before it) and at the release (the last step held)."""
    t, h, f = tr["t"], tr["h_pos"], tr["force_norm"]
    held = tr["human_active"] > 0
    kg, kr = _first(held), _last(held)
    k_min = kg + int(np.argmin(h[held])) if kg >= 0 else -1
    return {
        "t_grab_s": _at(t, kg),
        "t_release_s": _at(t, kr),
        "force_at_grab_N": _at(f, kg - 1) if kg > 0 else math.nan,
        "force_max_held_N": _max(f[held]),
        "h_pos_at_grab": _at(h, kg - 1) if kg > 0 else math.nan,
        "h_pos_min_held": _min(h[held]),
        "t_h_pos_min_held_s": _at(t, k_min),
        "h_pos_at_release": _at(h, kr),
    }


def _obstacle_measures(tr, cfg: FilterConfig, sc: Scenario) -> dict[str, float]:
    """The state when the obstacle comes within D* of the robot (the step before) and when it
    leaves; where the obstacle passes relative to the tool tip at rest at the entry."""
    t, h = tr["t"], tr["h_pos"]
    near = tr["distance"] < cfg.D_star
    k_in, k_out = _first(near), _last(near)
    resting = math.nan
    if k_in > 0:
        tip = np.array([tr["tip_x"][k_in - 1], tr["tip_y"][k_in - 1], tr["tip_z"][k_in - 1]])
        obs = np.array([sc.obstacle.pos_vel(float(tt))[0] for tt in t[k_in:]])
        resting = float(np.linalg.norm(obs - tip, axis=1).min())
    return {
        "t_entry_s": _at(t, k_in),
        "t_exit_s": _at(t, k_out),
        "h_pos_at_entry": _at(h, k_in - 1) if k_in > 0 else math.nan,
        "h_pos_min_near": _min(h[k_in : k_out + 1]) if k_in >= 0 else math.nan,
        "h_pos_at_exit": _at(h, k_out),
        "t_closest_s": float(t[int(np.argmin(tr["distance"]))]),
        "h_pos_at_closest": float(h[int(np.argmin(tr["distance"]))]),
        "resting_tip_obstacle_min_m": resting,
    }


def _passivity_measures(tr, cfg: FilterConfig) -> dict[str, float]:
    """The state when the tool tip enters the potential's range D* (the step before), and the
    energy balance from then until the tank is first within 10 mJ of its lowest value."""
    t, T, dt = tr["t"], tr["tank_energy"], cfg.dt
    k_in = _first(tr["tip_distance"] < cfg.D_star)
    out = {
        "t_entry_s": _at(t, k_in),
        "repulsive_force_at_entry_N": math.nan,
        "tank_at_entry_J": math.nan,
        "t_drained_s": math.nan,
        "drain_J": math.nan,
        "potential_work_J": math.nan,
        "operator_work_J": math.nan,
    }
    if k_in <= 0:
        return out
    after = T[k_in:]
    k_end = k_in + _first(after <= after.min() + 0.01)
    span = slice(k_in, k_end + 1)
    out.update(
        repulsive_force_at_entry_N=float(tr["repulsive_force"][k_in - 1]),
        tank_at_entry_J=float(T[k_in - 1]),
        t_drained_s=float(t[k_end]),
        drain_J=float(T[k_in - 1] - T[k_end]),
        potential_work_J=float(tr["potential_power"][span].sum() * dt),
        operator_work_J=float(tr["port_power"][span].sum() * dt),
    )
    return out


#: The checks of each kind of experiment: name -> what it claims (and what it compares with).
CHECKS: dict[str, dict[str, str]] = {
    "guided": {
        "operator_pulled_>10N": "the largest force while held exceeds the one just before the "
        "grab by 10 N",
        "free_motion_F/T<0.5N": "outside the operator's window the F/T reading stays below 0.5 N",
        "h_pos_fell_>0.1_below_grab": "while held, h_pos falls 0.1 below its value at the grab",
        "h_pos_rose_>0.1_after_release": "after the release, h_pos rises 0.1 above its value at "
        "the release",
        "|h_pos_final|<0.01": "the robot is back at the goal at the end",
    },
    "obstacle": {
        "resting_tool_within_D_min": "the obstacle passes within D_min of where the tool tip was "
        "when it came within D* (holding D_min needed a retreat)",
        "d_min>=D_min-1cm": "every robot point stays D_min from the obstacle (to 1 cm)",
        "h_pos_fell_>0.1_after_entry": "h_pos falls 0.1 below its value when the obstacle came "
        "within D*",
        "h_pos_rose_>0.1_after_closest": "h_pos rises 0.1 above its value at the obstacle's "
        "closest approach",
        "|h_pos_final|<0.01": "the robot is back at the goal at the end",
    },
    "passivity": {
        "repulsion_>5N_from_0": "the potential's force, 0 just before the tip enters D*, "
        "exceeds 5 N",
        "tank_fell_to_eps_after_entry": "the tank, more than 0.5 J above eps when the tip entered "
        "D*, comes within 10 mJ of eps",
        "potential_paid_>=90%_of_drain": "from the entry until the tank bottoms out, it lost more "
        "than 0.5 J and the potential's work F_rep . v is at least 90 % of that loss",
        "T_min>=eps": "the tank never goes below eps",
        "row_binds_only_at_eps": "the passivity row binds (at least 25 steps), and only with the "
        "tank within 10 mJ of eps",
        "cap_discarded_0J": "the T_max cap never acts (nothing discarded, T < T_max)",
        "QP_passed_the_admittance": "on every step where the passivity row does not bind, the QP "
        "sends the admittance's reference unchanged (no CBF acted)",
        "d_min>=D_min-1cm": "every robot point stays D_min from the obstacle (to 1 cm)",
    },
    "no_tank": {
        "repulsion_>5N_from_0": "the potential's force, 0 just before the tip enters D*, "
        "exceeds 5 N",
        "tank_went_below_0": "the tank it would need, more than 0.5 J above eps when the tip "
        "entered D*, goes below 0",
        "potential_paid_>=90%_of_drain": "from the entry until the tank bottoms out, it lost more "
        "than 0.5 J and the potential's work F_rep . v is at least 90 % of that loss",
        "row_never_binds": "there is no passivity row",
    },
    "passivity_capped": {
        "repulsion_>5N_from_0": "the potential's force, 0 just before the tip enters D*, "
        "exceeds 5 N",
        "tank_fell_to_eps": "the tank comes within 50 mJ of eps",
        "T_min>=eps": "the tank never goes below eps",
        "cap_discarded_>0.1J": "the cap discarded more than 0.1 J (this variant's mechanism)",
    },
}


def check(name: str, s: dict[str, Any]) -> dict[str, bool]:
    """The checks of :data:`CHECKS` for experiment ``name`` on its summary ``s`` (name -> holds).

    A quantity a run does not have (no grab, the tip never in D*, ...) is NaN, and every
    comparison with it fails.
    """
    c = s["config"]
    eps, D_min = c["eps"], c["D_min"]
    kind = spec(name).kind
    safe = s["distance_min_m"] >= D_min - 0.01
    if kind == "guided":
        return {
            "operator_pulled_>10N": s["force_max_held_N"] - s["force_at_grab_N"] > 10.0,
            "free_motion_F/T<0.5N": s["force_max_free_N"] < 0.5,
            "h_pos_fell_>0.1_below_grab": s["h_pos_min_held"] < s["h_pos_at_grab"] - 0.1,
            "h_pos_rose_>0.1_after_release": s["h_pos_final"] - s["h_pos_at_release"] > 0.1,
            "|h_pos_final|<0.01": abs(s["h_pos_final"]) < 0.01,
        }
    if kind == "obstacle":
        return {
            "resting_tool_within_D_min": s["resting_tip_obstacle_min_m"] < D_min,
            "d_min>=D_min-1cm": safe,
            "h_pos_fell_>0.1_after_entry": s["h_pos_min_near"] < s["h_pos_at_entry"] - 0.1,
            "h_pos_rose_>0.1_after_closest": s["h_pos_final"] - s["h_pos_at_closest"] > 0.1,
            "|h_pos_final|<0.01": abs(s["h_pos_final"]) < 0.01,
        }
    repulsion = s["repulsive_force_at_entry_N"] == 0.0 and s["repulsive_force_max_N"] > 5.0
    paid = s["drain_J"] > 0.5 and s["potential_work_J"] >= 0.9 * s["drain_J"]
    high_at_entry = s["tank_at_entry_J"] - eps > 0.5
    if kind == "passivity":
        return {
            "repulsion_>5N_from_0": repulsion,
            "tank_fell_to_eps_after_entry": high_at_entry and s["tank_min_J"] - eps <= 0.01,
            "potential_paid_>=90%_of_drain": paid,
            "T_min>=eps": s["tank_min_J"] >= eps - 1e-9,
            "row_binds_only_at_eps": s["passivity_active_steps"] >= 25
            and s["tank_before_binding_max_J"] - eps <= 0.01,
            "cap_discarded_0J": s["cap_discarded_J"] <= 1e-12 and s["tank_max_J"] < c["T_max"],
            "QP_passed_the_admittance": s["correction_max_row_inactive"] <= 1e-6,
            "d_min>=D_min-1cm": safe,
        }
    if kind == "no_tank":
        return {
            "repulsion_>5N_from_0": repulsion,
            "tank_went_below_0": high_at_entry and s["tank_min_J"] < 0.0,
            "potential_paid_>=90%_of_drain": paid,
            "row_never_binds": s["passivity_active_steps"] == 0,
        }
    return {
        "repulsion_>5N_from_0": repulsion,
        "tank_fell_to_eps": s["tank_min_J"] - eps <= 0.05,
        "T_min>=eps": s["tank_min_J"] >= eps - 1e-9,
        "cap_discarded_>0.1J": s["cap_discarded_J"] > 0.1,
    }


# ------------------------------------------------------------------------------------------
# output
# ------------------------------------------------------------------------------------------
def write_csv(result: ExperimentResult, path: str | Path) -> Path:
    """One row per control step, the columns of :data:`COLUMNS` (header: their names)."""
    path = Path(path)
    cols = list(COLUMNS)
    data = np.column_stack([result.trace[c] for c in cols])
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for row in data:
            w.writerow([f"{v:.6g}" for v in row])
    return path


def _windows(ax, tr, color="tab:orange", label="operator holds the tool"):
    """Shade the intervals where the operator holds the tool."""
    t, on = tr["t"], tr["human_active"] > 0
    edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(int), [0]])))
    for i, (a, b) in enumerate(zip(edges[::2], edges[1::2], strict=True)):
        ax.axvspan(t[a], t[b - 1], color=color, alpha=0.12, lw=0, label=label if i == 0 else None)


def _events(ax, events, y=0.97):
    """Dotted vertical lines with a label at the top of ``ax``: ``[(t, text), ...]``; events
    closer than 0.3 s share one line and one label."""
    merged: list[list] = []
    for t, text in sorted(e for e in events if np.isfinite(e[0])):
        if merged and t - merged[-1][0] < 0.3:
            merged[-1][1] += "\n" + text
        else:
            merged.append([t, text])
    for t, text in merged:
        ax.axvline(t, color="0.45", ls=":", lw=1)
        ax.text(
            t,
            y,
            " " + text,
            transform=ax.get_xaxis_transform(),
            fontsize=7.5,
            color="0.3",
            va="top",
            ha="left",
        )


def _window_events(result) -> list[tuple[float, str]]:
    ev = []
    t_end = float(result.trace["t"][-1])
    for w in result.scenario.human.windows:
        ev.append((w.t_start, "grab"))
        if isinstance(w.path, TowardsObstacleAndBack):
            p = w.path
            ev.append((w.t_start + p.approach, f"hand stops\n{p.stop_distance} m from\nobstacle"))
            ev.append((w.t_start + p.approach + p.hold, "hand goes\nback"))
        if w.t_end <= t_end:
            ev.append((w.t_end, "release"))
    return ev


def _passivity_events(result) -> list[tuple[float, str]]:
    s, ev = result.summary, _window_events(result)
    ev.append((s["t_entry_s"], "tip enters D*"))
    if result.config.use_tank and s["tank_min_J"] - result.config.eps <= 0.01:
        ev.append((s["t_drained_s"], "tank at eps"))
    obs = result.scenario.obstacle
    if isinstance(obs, LinearPass):
        speed = float(np.linalg.norm(obs.velocity))
        ev.append((obs.t_start, f"obstacle walks in\n({speed:.2f} m/s)"))
        ev.append((obs.t_end, "obstacle stops"))
    return ev


def _plot_h_pos(ax, tr):
    ax.plot(
        tr["t"],
        tr["h_pos"],
        color="tab:blue",
        lw=2,
        label=r"$h_{pos} = -\xi_p\,\|x - x_{goal}\|^2$",
    )
    ax.axhline(0.0, color="k", lw=0.8)
    ax.axhspan(-0.01, 0.01, color="tab:green", alpha=0.3, label=r"$|h_{pos}| < 0.01$ (at the goal)")
    ax.set_ylabel(r"$h_{pos}$ [m$^2$]  ($\xi_p = 5$)")


def _plot_distances(ax, tr, cfg, d_star=False):
    """The paper's d (tool tip to obstacle centre) beside the whole-arm minimum, and D_min."""
    t = tr["t"]
    ax.plot(t, tr["tip_distance"], color="tab:blue", lw=2, label="d: tool tip to obstacle (paper)")
    ax.plot(
        t,
        tr["distance"],
        color="tab:orange",
        lw=1.5,
        ls="--",
        label="whole arm: closest link surface (what the CBF holds)",
    )
    ax.axhline(cfg.D_min, color="tab:red", lw=1.5, label=f"$D_{{min}}$ = {cfg.D_min} m")
    if d_star:
        ax.axhline(
            cfg.D_star, color="tab:purple", ls=":", lw=1.2, label=f"D* = {cfg.D_star} m (potential)"
        )
    ax.set_ylim(0.0, float(np.nanmax(tr["tip_distance"])) * 1.05)
    ax.set_ylabel("distance [m]")


def _plot_guided(result, fig):
    tr, t, s = result.trace, result.trace["t"], result.summary
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    _windows(ax1, tr)
    _plot_h_pos(ax1, tr)
    ax1.plot(
        [s["t_grab_s"], s["t_h_pos_min_held_s"], s["t_release_s"]],
        [s["h_pos_at_grab"], s["h_pos_min_held"], s["h_pos_at_release"]],
        "o",
        color="k",
        ms=4,
        label="at the grab, lowest while held, at the release",
    )
    ax1.annotate(
        f"{s['h_pos_min_held']:+.3f} at {s['t_h_pos_min_held_s']:.2f} s\n"
        f"(grab: {s['h_pos_at_grab']:+.3f})",
        (s["t_h_pos_min_held_s"], s["h_pos_min_held"]),
        xytext=(s["t_h_pos_min_held_s"] - 0.15, s["h_pos_min_held"] - 0.01),
        fontsize=8,
        ha="right",
        va="top",
    )
    ax1.legend(loc="lower right", fontsize=8)
    _events(ax1, _window_events(result), y=0.2)
    _windows(ax2, tr)
    ax2.plot(
        t, tr["force_norm"], color="tab:red", lw=2, label=r"$\|F_e\|$ measured by the F/T sensor"
    )
    ax2.set_ylabel(r"$\|F_e\|$ [N]")
    ax2.set_xlabel("time [s]")
    ax2.legend(loc="upper right", fontsize=8)
    return (
        f"final h_pos = {s['h_pos_final']:+.4f} (|h_pos| < 0.01 required); h_pos "
        f"{s['h_pos_at_grab']:+.3f} at the grab, {s['h_pos_min_held']:+.3f} at the lowest "
        "while held, "
        f"{s['h_pos_at_release']:+.3f} at the release;\nlargest operator force "
        f"{s['force_max_N']:.1f} N; F/T in free motion <= {s['force_max_free_N']:.2g} N; the tank "
        f"at its cap T_max = {result.config.T_max:g} J for {s['steps_at_cap']} steps "
        f"({s['cap_discarded_J']:.2f} J discarded)"
    )


def _plot_obstacle(result, fig):
    tr, t, cfg, s = result.trace, result.trace["t"], result.config, result.summary
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    _plot_h_pos(ax1, tr)
    ev = [
        (s["t_entry_s"], "obstacle within\nD* of the robot"),
        (s["t_exit_s"], "obstacle\nleaves D*"),
    ]
    i = int(np.argmin(tr["distance"]))
    ax1.annotate(
        f"the obstacle CBF pushes the robot away from the goal:\nh_pos {s['h_pos_at_entry']:+.2f} "
        f"when the obstacle came within D*, {s['h_pos_min_near']:+.2f} at the lowest",
        (t[int(np.argmin(tr["h_pos"]))], float(tr["h_pos"].min())),
        xytext=(t[i] + 1.0, float(tr["h_pos"].min()) + 0.05),
        fontsize=8,
        arrowprops={"arrowstyle": "->", "color": "0.3"},
    )
    ax1.legend(loc="center right", fontsize=8)
    _events(ax1, ev, y=0.5)
    _plot_distances(ax2, tr, cfg)
    ax2.axvline(t[i], color="0.45", ls=":", lw=1)
    ax2.annotate(
        f"closest: whole arm {tr['distance'][i]:.3f} m, tip {tr['tip_distance'][i]:.3f} m",
        (t[i], tr["distance"][i]),
        xytext=(t[i] + 0.6, 0.08),
        fontsize=8,
        arrowprops={"arrowstyle": "->", "color": "0.3"},
    )
    ax2.set_xlabel("time [s]")
    ax2.legend(loc="upper center", fontsize=8)
    return (
        f"min d: whole arm {s['distance_min_m']:.3f} m, tool tip {s['tip_distance_min_m']:.3f} m "
        f"(D_min = {cfg.D_min} m; had the tool stayed where it was, the obstacle would have passed "
        f"{s['resting_tip_obstacle_min_m']:.3f} m from its tip);\nfinal h_pos = "
        f"{s['h_pos_final']:+.4f}; the obstacle (r = {result.scenario.obstacle_radius} m) crosses "
        f"at constant speed, no operator"
    )


def _plot_tank(ax, result, color="tab:blue", label="tank energy T(t)", lw=2.0):
    tr, cfg = result.trace, result.config
    ax.plot(tr["t"], tr["tank_energy"], color=color, lw=lw, label=label)
    act = tr["passivity_active"] > 0
    if act.any():
        ax.plot(
            tr["t"][act],
            np.full(act.sum(), cfg.eps),
            "|",
            color="tab:red",
            ms=8,
            label="passivity row binding",
        )


def _plot_powers(ax, result, lw=1.8, suffix=""):
    tr = result.trace
    ax.plot(
        tr["t"],
        tr["port_power"],
        color="tab:red",
        lw=lw,
        label=r"operator's: $F_e^T \dot x$ (< 0: into the operator)" + suffix,
    )
    ax.plot(
        tr["t"],
        tr["potential_power"],
        color="tab:green",
        lw=lw,
        label=r"potential's: $F_{rep}^T \dot x$ (> 0: pushes the tool back)" + suffix,
    )
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_ylabel("power at the tool [W]")


def _plot_passivity(result, fig):
    tr, t, cfg, s = result.trace, result.trace["t"], result.config, result.summary
    ax1, ax2, ax3 = fig.subplots(3, 1, sharex=True, height_ratios=[3, 2, 2])
    _windows(ax1, tr)
    _plot_tank(ax1, result)
    ax1.axhline(cfg.eps, color="tab:red", lw=1.5, label=rf"$\varepsilon$ = {cfg.eps} J (floor)")
    ax1.set_ylim(0.0, max(1.3, s["tank_max_J"] * 1.15))
    ax1.text(
        0.99,
        0.62,
        f"$T_{{max}}$ = {cfg.T_max:g} J (the cap): never reached,\n"
        f"peak {s['tank_max_J']:.2f} J; the cap discards {s['cap_discarded_J']:.0f} J",
        transform=ax1.transAxes,
        ha="right",
        fontsize=8,
        color="0.2",
    )
    ax1.set_ylabel("T [J]")
    ax1.legend(loc="center left", fontsize=8)
    _events(ax1, _passivity_events(result))
    _windows(ax2, tr, label=None)
    _plot_powers(ax2, result)
    ax2.legend(loc="upper left", fontsize=7.5)
    _windows(ax3, tr, label=None)
    _plot_distances(ax3, tr, cfg, d_star=True)
    ax3.set_xlabel("time [s]")
    axr = ax3.twinx()
    axr.plot(t, tr["repulsive_force"], color="tab:green", lw=1.2, label=r"$\|F_{rep}\|$ (right)")
    axr.set_ylabel(r"repulsion [N]", color="tab:green")
    axr.set_ylim(0.0, None)
    h1, l1 = ax3.get_legend_handles_labels()
    h2, l2 = axr.get_legend_handles_labels()
    ax3.legend(h1 + h2, l1 + l2, loc="lower left", fontsize=7, ncol=2)
    return (
        f"tip entering D* ({s['t_entry_s']:.2f} s, T = {s['tank_at_entry_J']:.3f} J) to tank at "
        f"eps ({s['t_drained_s']:.2f} s): the tank lost {s['drain_J']:.3f} J, the potential did "
        f"{s['potential_work_J']:.3f} J of work on the tool;\nmin T = {s['tank_min_J']:.4f} J, "
        f"row binding {s['passivity_active_s']:.2f} s; K_rep = {cfg.K_rep:g} N m^3, D* = "
        f"{cfg.D_star} m, T(0) = {cfg.T0:g} J; M = {cfg.M[0]:g} / {cfg.M[3]:g} kg, "
        f"D = {cfg.D[0]:g} / {cfg.D[3]:g} N s/m; the operator holds the tool near the obstacle"
    )


def _plot_no_tank(result, fig, reference: ExperimentResult | None):
    tr, t, cfg, s = result.trace, result.trace["t"], result.config, result.summary
    ax1, ax2, ax3 = fig.subplots(3, 1, sharex=True, height_ratios=[3, 2, 2])
    _windows(ax1, tr)
    ax1.plot(
        t,
        tr["tank_energy"],
        color="tab:red",
        lw=3,
        label=r"without: the tank it would have needed, $T(0) + \int F_e^T \dot x\,dt$",
    )
    if reference is not None:
        _plot_tank(ax1, reference, lw=1.5, label="with the tank (passivity row on)")
    ax1.axhline(cfg.eps, color="tab:red", lw=1, ls="--", label=rf"$\varepsilon$ = {cfg.eps} J")
    ax1.axhline(0.0, color="k", lw=0.8)
    i = int(np.argmin(tr["tank_energy"]))
    ax1.annotate(
        f"{tr['tank_energy'][i]:+.2f} J: the robot gave the operator\n"
        "energy it never had (not passive)",
        (t[i], tr["tank_energy"][i]),
        xytext=(t[i] - 4.0, tr["tank_energy"][i] + 0.1),
        fontsize=8,
        arrowprops={"arrowstyle": "->", "color": "0.3"},
    )
    ax1.set_ylim(min(-0.1, float(tr["tank_energy"].min()) - 0.1), 1.5)
    ax1.set_ylabel("tank energy [J]")
    ax1.legend(loc="lower left", fontsize=7.5)
    _events(ax1, _passivity_events(result))
    _windows(ax2, tr, label=None)
    _plot_powers(ax2, result, suffix=", without")
    if reference is not None:
        ax2.plot(
            reference.trace["t"],
            reference.trace["port_power"],
            color="0.2",
            lw=0.8,
            label=r"operator's with the tank",
        )
    ax2.legend(loc="upper left", fontsize=7)
    _windows(ax3, tr, label=None)
    _plot_distances(ax3, tr, cfg, d_star=True)
    ax3.set_xlabel("time [s]")
    ax3.legend(loc="upper right", fontsize=7)
    ref = "" if reference is None else f" (with it: {reference.summary['tank_min_J']:.3f} J)"
    return (
        f"min T = {s['tank_min_J']:+.3f} J without the passivity row{ref}; from the tip entering "
        f"D* to the minimum the potential did {s['potential_work_J']:.3f} J of work on the tool, "
        "the "
        f"tank lost {s['drain_J']:.3f} J\nsame scene and settings: K_rep = {cfg.K_rep:g} N m^3, "
        f"T(0) = {cfg.T0:g} J, T_max = {cfg.T_max:g} J (never reached)"
    )


def _plot_passivity_capped(result, fig):
    tr, t, cfg, s = result.trace, result.trace["t"], result.config, result.summary
    ax1, ax2 = fig.subplots(2, 1, sharex=True, height_ratios=[3, 2])
    _windows(ax1, tr)
    _plot_tank(ax1, result)
    ax1.axhline(cfg.eps, color="tab:red", lw=1.5, label=rf"$\varepsilon$ = {cfg.eps} J (floor)")
    ax1.axhline(
        cfg.T_max, color="tab:gray", lw=1, ls=":", label=f"$T_{{max}}$ = {cfg.T_max} J (cap)"
    )
    ax1.plot(
        t, tr["cap_discarded"], color="tab:gray", lw=1.5, label="energy the cap has discarded [J]"
    )
    ax1.set_ylim(0.0, max(cfg.T_max, float(tr["cap_discarded"].max())) * 1.2)
    ax1.set_ylabel("T [J]")
    ax1.legend(loc="center left", fontsize=8)
    _events(ax1, _window_events(result))
    _windows(ax2, tr, label=None)
    _plot_distances(ax2, tr, cfg, d_star=True)
    ax2.set_xlabel("time [s]")
    axr = ax2.twinx()
    axr.plot(t, tr["repulsive_force"], color="tab:green", lw=1.2, label=r"$\|F_{rep}\|$ (right)")
    axr.set_ylabel(r"repulsion [N]", color="tab:green")
    axr.set_ylim(0.0, None)
    h1, l1 = ax2.get_legend_handles_labels()
    h2, l2 = axr.get_legend_handles_labels()
    ax2.legend(h1 + h2, l1 + l2, loc="lower left", fontsize=7)
    return (
        f"min T = {s['tank_min_J']:.4f} J (eps = {cfg.eps} J); T(0) = T_max = {cfg.T_max:g} J: "
        f"the cap discarded {s['cap_discarded_J']:.2f} J of what the operator put in while pushing "
        f"the tool into the static field,\nso the potential's give-back drains the tank; K_rep = "
        f"{cfg.K_rep:g} N m^3 (compare the passivity figure: moving obstacle, no cap)"
    )


_SUBTITLES = {
    "guided": 'the paper\'s Fig. "h_pos vs F_e": zero nominal command, goal CBF on',
    "obstacle": 'the paper\'s Fig. "h_pos vs d": zero nominal command, goal and obstacle CBFs',
    "passivity": 'the paper\'s Fig. "tank energy": zero nominal command, admittance + potential',
    "no_tank": "not in the paper: the passivity experiment with the passivity row removed",
    "passivity_capped": "not in the paper: a static potential drains the tank only through the cap",
}


def plot_experiment(
    result: ExperimentResult, path: str | Path, reference: ExperimentResult | None = None
) -> Path:
    """Write the figure of ``result`` to ``path`` (PNG); ``reference``: the passivity run drawn
    for comparison in the no_tank figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    sp = spec(result.name)
    three = sp.kind in ("passivity", "no_tank")
    fig = plt.figure(figsize=(9, 8.5 if three else 6.5), layout="constrained")
    if sp.kind == "guided":
        note = _plot_guided(result, fig)
    elif sp.kind == "obstacle":
        note = _plot_obstacle(result, fig)
    elif sp.kind == "passivity":
        note = _plot_passivity(result, fig)
    elif sp.kind == "no_tank":
        note = _plot_no_tank(result, fig, reference)
    else:
        note = _plot_passivity_capped(result, fig)
    fig.suptitle(f"{sp.title}\nsimulated UR10e at 500 Hz; {_SUBTITLES[result.name]}", fontsize=10)
    fig.supxlabel(note, fontsize=7.5, color="0.3")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ------------------------------------------------------------------------------------------
# all of them
# ------------------------------------------------------------------------------------------
_TABLE = (
    ("experiment", "{}"),
    ("passed", "{}"),
    ("h_pos_final", "{:+.4f}"),
    ("force_max_N", "{:.1f}"),
    ("distance_min_m", "{:.3f}"),
    ("tip_distance_min_m", "{:.3f}"),
    ("tank_min_J", "{:+.3f}"),
    ("tank_max_J", "{:.3f}"),
    ("cap_discarded_J", "{:.3f}"),
    ("repulsive_force_max_N", "{:.1f}"),
    ("passivity_active_s", "{:.2f}"),
    ("qp_fallbacks", "{}"),
    ("wall_s", "{:.1f}"),
)


def format_table(summaries: Iterable[dict[str, Any]]) -> str:
    """A plain-text table of the summaries (one line per experiment), and the failed checks."""
    summaries = list(summaries)
    cells = [[k for k, _ in _TABLE]] + [[f.format(s[k]) for k, f in _TABLE] for s in summaries]
    widths = [max(len(r[i]) for r in cells) for i in range(len(_TABLE))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)) for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    for s in summaries:
        failed = [k for k, ok in s["checks"].items() if not ok]
        if failed:
            lines.append(f"{s['experiment']}: FAILED {', '.join(failed)}")
    return "\n".join(lines)


def run_experiments(
    names: Sequence[str] | None = None,
    out_dir: str | Path | None = None,
    time_scale: float = 1.0,
    log: Callable[[str], None] | None = None,
    video_dir: str | Path | None = None,
    **overrides: Any,
) -> dict[str, ExperimentResult]:
    """Run the named experiments (all by default); with ``out_dir`` write per experiment
    ``<name>.png`` and ``<name>.csv`` and a ``summary.json``; with ``video_dir`` a video of each
    run (``<name>-episode-0.mp4``). The no_tank figure draws the
    passivity run next to it (run for the purpose if not among ``names``)."""
    names = list(EXPERIMENTS if not names else names)
    for n in names:
        spec(n)
    results: dict[str, ExperimentResult] = {}
    for n in names:
        if log:
            log(f"running {n} ...")
        results[n] = run_experiment(n, time_scale, video_dir=video_dir, **overrides)
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        reference = None
        if "no_tank" in results:
            reference = results.get("passivity") or run_experiment(
                "passivity", time_scale, **overrides
            )
        for n, r in results.items():
            write_csv(r, out / f"{n}.csv")
            plot_experiment(r, out / f"{n}.png", reference if n == "no_tank" else None)
        meta = {
            "time_scale": time_scale,
            "overrides": {k: repr(v) for k, v in overrides.items()},
            "columns": COLUMNS,
            "checks": {n: CHECKS[spec(n).kind] for n in results},
            "experiments": {n: _finite(r.summary) for n, r in results.items()},
        }
        (out / "summary.json").write_text(json.dumps(meta, indent=2, default=_json_default))
    return results


def _finite(o):
    """``o`` with NaN floats as None (standard JSON has no NaN)."""
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_finite(v) for v in o]
    if isinstance(o, float | np.floating) and not math.isfinite(o):
        return None
    return o


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, tuple):
        return list(o)
    return repr(o)
