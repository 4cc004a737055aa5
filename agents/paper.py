"""The paper's three experiments in simulation, and the failure the tank prevents.

Benzi and Secchi validate their architecture on a UR10e in three experiments (section
"Experiments", one figure each); this module defines them on the ``CollabUR10e-v0`` scenes, runs
them through the :class:`filters.TankCBFSafetyFilter` wrapper with a zero nominal command (the
robot is driven by the filter's own tasks and the admittance only, as in the paper), records one
row per 2 ms control step and checks the properties the paper describes:

============  ================================================================================
``guided``    goal CBF ``h_pos = -xi_p ||x - x_goal||^2`` (xi_p = 5); the operator grabs the tool,
              moves it around and releases it; the robot then resumes its way to the goal.
              Check: ``|h_pos| < 0.01`` at the end.
``obstacle``  the same task while an obstacle crosses the robot's path. Check: the distance never
              below ``D_min = 0.25 m`` (to 1 cm), ``|h_pos| < 0.01`` at the end.
``passivity`` variable admittance (M = 0.75 / 0.25 kg, D = 0.05 / 0.025) with the repulsive
              potential of the obstacle (D* = 0.5 m); the operator guides the tool towards the
              obstacle, feels the repulsion, and lets the tool come back. Check: the tank falls to
              within 0.05 J of ``eps = 0.1 J`` and never below.
``no_tank``   the same run without the passivity row: the energy the controller gives out is
              still accounted. Check: the tank it would have needed goes below 0.
============  ================================================================================

Choices made here (the paper gives no value; each is a :class:`filters.FilterConfig` field):

* goal slack weight ``l = 100`` (the library default 1 makes the goal row so soft near the goal that
  ``h_pos`` decays like ``1/t``), metric ``kappa = 0.1 1/N^2`` (the admittance outweighs the goal
  task as soon as the operator pulls with a few newtons, so the operator, not the goal task, leads),
  ``K_rep = 0`` in the first two experiments (the potential belongs to the third one).
* passivity: ``K_rep = 1 N m^3`` (about 30 N of repulsion at D_min), ``T(0) = T_max = 1 J``: the
  tank starts full and the cap keeps it from storing the energy the operator spends pushing the tool
  into the field, so the controller may give back at most ``T_max - eps = 0.9 J`` -- less than the
  potential's stored energy where the operator holds the tool (with the default ``T_max = 5 J`` the
  approach fills the tank to the cap and it never comes near eps; with ``K_rep = 0.3`` it stops at
  0.5 J). A static potential is conservative: energy flows back to the operator only when the tool
  leaves the field, so the operator's intent path here goes towards the obstacle, holds, and comes
  back (the env's ``paper_passivity`` scene only goes and holds; :func:`scenario_for` extends its
  window, same start, goal, obstacle and timing of the grab).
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

__all__ = [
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
    "write_csv",
]

EXPERIMENTS = ("guided", "obstacle", "passivity", "no_tank")
DT = 0.002  # [s] the environment's control period (checked against the env in run_experiment)

#: Trace columns (one row per control step, the state after the step) and their units.
COLUMNS: dict[str, str] = {
    "t": "s",
    "h_pos": "m^2 (xi_p = 5)",
    "goal_distance": "m",
    "force_norm": "N",  # ||F_e||, force part of the F/T reading
    "distance": "m",  # smallest over robot points (capsule surfaces), what D_min applies to
    "tcp_obstacle_distance": "m",  # ||p - p_obs||, the paper's d and the potential's
    "tank_energy": "J",
    "port_power": "W",  # F_e . J q_dot_safe: > 0 the operator gives energy to the robot
    "energy_to_operator": "J",  # -int port_power dt: what the robot gave out net
    "repulsive_force": "N",  # ||F_rep|| of the admittance's potential
    "human_active": "0/1",
    "human_force": "N",
    "passivity_active": "0/1",
    "qp_fallback": "0/1",
}


# ------------------------------------------------------------------------------------------
# the operator's intent path of the passivity experiment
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
    """

    name: str
    title: str
    paper: str
    scene: str
    duration: float
    config: dict[str, Any] = field(default_factory=dict)


_TASK = {"goal_task": True, "slack_weight_goal": 100.0, "kappa": 0.1, "K_rep": 0.0}
_PASSIVITY = {"goal_task": False, "kappa": 0.1, "K_rep": 1.0, "T0": 1.0, "T_max": 1.0}

_SPECS = {
    "guided": ExperimentSpec(
        "guided",
        "Guided: goal CBF while the operator moves the tool around",
        'Fig. "h_pos vs F_e": h_pos over time and the norm of the measured force',
        "paper_guided",
        10.0,
        dict(_TASK),
    ),
    "obstacle": ExperimentSpec(
        "obstacle",
        "Obstacle: goal CBF while an obstacle crosses the robot's path",
        'Fig. "h_pos vs d": h_pos over time and the distance to the obstacle',
        "paper_obstacle",
        10.0,
        dict(_TASK),
    ),
    "passivity": ExperimentSpec(
        "passivity",
        "Passivity: variable admittance with a repulsive potential, with the tank",
        'Fig. "tank energy": the tank approaches eps and the constraint keeps it there',
        "paper_passivity",
        9.0,
        dict(_PASSIVITY),
    ),
    "no_tank": ExperimentSpec(
        "no_tank",
        "No tank: the same run without the passivity constraint",
        "(ours) the energy the controller gives out without the tank",
        "paper_passivity",
        9.0,
        dict(_PASSIVITY, use_tank=False),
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


def scenario_for(name: str, time_scale: float = 1.0) -> Scenario:
    """The scene of experiment ``name``: the env's paper scenario, the passivity experiment's
    operator window extended (towards the obstacle, hold, back: :class:`TowardsObstacleAndBack`),
    every scheduled time multiplied by ``time_scale``."""
    sp = spec(name)
    sc = make_scenario(sp.scene, np.random.default_rng(0))
    if sp.scene == "paper_passivity":
        (w,) = sc.human.windows
        if not isinstance(w.path, TowardsObstacle):  # pragma: no cover - the env's scene
            raise TypeError(f"the passivity scene's path is {type(w.path).__name__}")
        path = TowardsObstacleAndBack(
            stop_distance=w.path.stop_distance, approach=2.0, hold=1.5, back=2.5
        )
        window = InteractionWindow(w.t_start, w.t_start + 6.5, path, ramp=w.ramp)
        sc = dataclasses.replace(sc, human=dataclasses.replace(sc.human, windows=(window,)))
    if time_scale != 1.0:
        s = float(time_scale)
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
        sc = dataclasses.replace(
            sc,
            obstacle=_scale_obstacle(sc.obstacle, s),
            human=dataclasses.replace(sc.human, windows=windows),
            duration=sc.duration * s,
        )
    return sc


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


def run_experiment(name: str, time_scale: float = 1.0, **overrides: Any) -> ExperimentResult:
    """Run experiment ``name`` (zero nominal command through the filter) and record it.

    ``overrides``: :class:`filters.FilterConfig` fields (e.g. ``solver="daqp"``).
    """
    from filters import TankCBFSafetyFilter  # the wrapper imports gymnasium lazily

    if not 0.0 < time_scale <= 1.0:
        raise ValueError(f"time_scale must be in (0, 1], got {time_scale!r}")
    sp = spec(name)
    sc = scenario_for(name, time_scale)
    n_steps = int(round(sp.duration * time_scale / DT))
    base_env = gym.make("CollabUR10e-v0", scenario=sc, max_episode_steps=n_steps)
    u = cast(CollabUR10eEnv, base_env.unwrapped)
    if not math.isclose(u.dt, DT):
        raise ValueError(f"the environment's dt = {u.dt} differs from {DT}")
    cfg = filter_config(name, u.dt, u.qd_max, time_scale, **overrides)
    env = TankCBFSafetyFilter(base_env, cfg)
    flt = env.filter
    rows = {k: np.full(n_steps, np.nan) for k in COLUMNS}
    env.reset(seed=0)
    a0 = np.zeros(6)
    e_out = 0.0
    k = 0
    t_wall = time.perf_counter()
    for k in range(n_steps):
        _, _, terminated, truncated, info = env.step(a0)
        rep = flt.last_report
        s = u.robot_state()
        power = rep.tank_flow / cfg.dt
        e_out -= rep.tank_flow
        F = np.nan_to_num(info["ee_force"][:3])
        rows["t"][k] = s.t
        rows["h_pos"][k] = info["cbf"]["goal"]
        rows["goal_distance"][k] = info["distance_to_goal"]
        rows["force_norm"][k] = math.sqrt(float(F @ F))
        rows["distance"][k] = info["obstacle_distance"]
        rows["tcp_obstacle_distance"][k] = float(np.linalg.norm(s.p - s.obstacle_pos))
        rows["tank_energy"][k] = info["tank_energy"]
        rows["port_power"][k] = power
        rows["energy_to_operator"][k] = e_out
        rows["repulsive_force"][k] = float(np.linalg.norm(flt.admittance.F_rep))
        rows["human_active"][k] = float(info["human_active"])
        rows["human_force"][k] = float(np.linalg.norm(info["human_force"]))
        rows["passivity_active"][k] = float(rep.passivity_active)
        rows["qp_fallback"][k] = float(rep.fallback)
        if terminated or truncated:
            break
    wall = time.perf_counter() - t_wall
    env.close()
    trace = {k2: v[: k + 1] for k2, v in rows.items()}
    summary = _summarize(name, trace, cfg, sc, wall)
    return ExperimentResult(name, trace, summary, cfg, sc)


def _summarize(
    name: str, tr: dict[str, np.ndarray], cfg: FilterConfig, sc: Scenario, wall: float
) -> dict[str, Any]:
    t = tr["t"]
    active = tr["human_active"] > 0
    out: dict[str, Any] = {
        "experiment": name,
        "duration_s": float(t[-1]),
        "steps": int(t.size),
        "wall_s": wall,
        "solver": cfg.solver,
        "h_pos_final": float(tr["h_pos"][-1]),
        "h_pos_min": float(tr["h_pos"].min()),
        "force_max_N": float(tr["force_norm"].max()),
        "force_max_free_N": float(tr["force_norm"][~active].max()) if (~active).any() else 0.0,
        "distance_min_m": float(tr["distance"].min()),
        "tank_min_J": float(tr["tank_energy"].min()),
        "tank_final_J": float(tr["tank_energy"][-1]),
        "energy_to_operator_max_J": float(tr["energy_to_operator"].max()),
        "repulsive_force_max_N": float(tr["repulsive_force"].max()),
        "passivity_active_s": float(tr["passivity_active"].sum() * cfg.dt),
        "qp_fallbacks": int(tr["qp_fallback"].sum()),
        "operator_window_s": [[w.t_start, w.t_end] for w in sc.human.windows],
        "config": {
            k: getattr(cfg, k)
            for k in (
                "goal_task",
                "use_tank",
                "xi_p",
                "xi_s",
                "D_min",
                "D_star",
                "K_rep",
                "kappa",
                "slack_weight_goal",
                "T0",
                "eps",
                "T_max",
                "alpha_goal",
                "alpha_obstacle",
            )
        },
        "config_M": list(cfg.M),
        "config_D": list(cfg.D),
    }
    out["checks"] = check(name, out)
    out["passed"] = all(out["checks"].values())
    return out


def check(name: str, s: dict[str, Any]) -> dict[str, bool]:
    """The issue's properties of experiment ``name`` on its summary ``s`` (name -> holds)."""
    c = s["config"]
    if name == "guided":
        return {
            "operator_pulled_>10N": s["force_max_N"] > 10.0,
            "moved_away_h_pos<-0.1": s["h_pos_min"] < -0.1,
            "|h_pos_final|<0.01": abs(s["h_pos_final"]) < 0.01,
        }
    if name == "obstacle":
        return {
            "d_min>=D_min-1cm": s["distance_min_m"] >= c["D_min"] - 0.01,
            "obstacle_came_within_D_min+5cm": s["distance_min_m"] < c["D_min"] + 0.05,
            "|h_pos_final|<0.01": abs(s["h_pos_final"]) < 0.01,
        }
    if name == "passivity":
        return {
            "repulsion_felt_>5N": s["repulsive_force_max_N"] > 5.0,
            "T_min>=eps": s["tank_min_J"] >= c["eps"] - 1e-9,
            "T_min-eps<=0.05J": s["tank_min_J"] - c["eps"] <= 0.05,
        }
    if name == "no_tank":
        return {
            "repulsion_felt_>5N": s["repulsive_force_max_N"] > 5.0,
            "T_min<0": s["tank_min_J"] < 0.0,
        }
    raise ValueError(f"unknown experiment {name!r}")


# ------------------------------------------------------------------------------------------
# output
# ------------------------------------------------------------------------------------------
def write_csv(result: ExperimentResult, path: str | Path) -> Path:
    """One row per control step, the columns of :data:`COLUMNS` (header: name [unit])."""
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
    """Dotted vertical lines with a label at the top of ``ax``: ``[(t, text), ...]``."""
    for t, text in events:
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
            rotation=0,
        )


def _window_events(result) -> list[tuple[float, str]]:
    ev = []
    for w in result.scenario.human.windows:
        ev.append((w.t_start, "grab"))
        if isinstance(w.path, TowardsObstacleAndBack):
            p = w.path
            ev.append((w.t_start + p.approach, f"hand stops\n{p.stop_distance} m from\nobstacle"))
            ev.append((w.t_start + p.approach + p.hold, "hand goes\nback"))
        ev.append((w.t_end, "release"))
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


def _plot_guided(result, fig):
    tr, t = result.trace, result.trace["t"]
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    _windows(ax1, tr)
    _plot_h_pos(ax1, tr)
    ax1.legend(loc="lower right", fontsize=8)
    _events(ax1, _window_events(result), y=0.2)
    _windows(ax2, tr)
    ax2.plot(
        t, tr["force_norm"], color="tab:red", lw=2, label=r"$\|F_e\|$ measured by the F/T sensor"
    )
    ax2.set_ylabel(r"$\|F_e\|$ [N]")
    ax2.set_xlabel("time [s]")
    ax2.legend(loc="upper right", fontsize=8)
    s = result.summary
    return (
        f"final h_pos = {s['h_pos_final']:+.4f} (|h_pos| < 0.01 required); largest operator "
        f"force {s['force_max_N']:.1f} N; largest F/T reading in free motion "
        f"{s['force_max_free_N']:.2g} N"
    )


def _plot_obstacle(result, fig):
    tr, t, cfg = result.trace, result.trace["t"], result.config
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    _plot_h_pos(ax1, tr)
    i = int(np.argmin(tr["distance"]))
    ax1.axvline(t[i], color="0.45", ls=":", lw=1)
    ax1.annotate(
        "the obstacle CBF pushes\nthe robot away from the goal",
        (t[int(np.argmin(tr["h_pos"]))], float(tr["h_pos"].min())),
        xytext=(t[i] + 1.0, float(tr["h_pos"].min()) + 0.05),
        fontsize=8,
        arrowprops={"arrowstyle": "->", "color": "0.3"},
    )
    ax1.legend(loc="lower right", fontsize=8)
    ax2.plot(
        t,
        tr["distance"],
        color="tab:blue",
        lw=2,
        label="d: robot (closest link surface) to obstacle centre",
    )
    ax2.plot(
        t,
        tr["tcp_obstacle_distance"],
        color="tab:gray",
        ls="--",
        label="tool tip to obstacle centre",
    )
    ax2.axhline(cfg.D_min, color="tab:red", lw=1.5, label=f"$D_{{min}}$ = {cfg.D_min} m")
    ax2.axvline(t[i], color="0.45", ls=":", lw=1)
    ax2.annotate(
        f"closest: d = {tr['distance'][i]:.3f} m",
        (t[i], tr["distance"][i]),
        xytext=(t[i] + 0.6, 0.12),
        fontsize=8,
        arrowprops={"arrowstyle": "->", "color": "0.3"},
    )
    ax2.set_ylim(0.0, float(np.nanmax(tr["tcp_obstacle_distance"])) * 1.05)
    ax2.set_ylabel("distance [m]")
    ax2.set_xlabel("time [s]")
    ax2.legend(loc="upper center", fontsize=8)
    s = result.summary
    return (
        f"min d = {s['distance_min_m']:.3f} m (D_min = {cfg.D_min} m); final h_pos = "
        f"{s['h_pos_final']:+.4f}; the obstacle (r = {result.scenario.obstacle_radius} m) "
        f"crosses at constant speed, no operator"
    )


def _plot_passivity(result, fig):
    tr, t, cfg = result.trace, result.trace["t"], result.config
    ax1, ax2 = fig.subplots(2, 1, sharex=True, height_ratios=[3, 2])
    _windows(ax1, tr)
    ax1.plot(t, tr["tank_energy"], color="tab:blue", lw=2, label="tank energy T(t)")
    ax1.axhline(cfg.eps, color="tab:red", lw=1.5, label=rf"$\varepsilon$ = {cfg.eps} J (floor)")
    ax1.axhline(
        cfg.T_max, color="tab:gray", lw=1, ls=":", label=f"$T_{{max}}$ = {cfg.T_max} J (cap)"
    )
    act = tr["passivity_active"] > 0
    if act.any():
        ax1.plot(
            t[act],
            np.full(act.sum(), cfg.eps),
            "|",
            color="tab:red",
            ms=8,
            label="passivity constraint binding",
        )
    ax1.set_ylim(0.0, cfg.T_max * 1.2)
    ax1.set_ylabel("T [J]")
    ax1.legend(loc="center left", fontsize=8)
    _events(ax1, _window_events(result))
    _windows(ax2, tr)
    ax2.plot(
        t, tr["tcp_obstacle_distance"], color="tab:blue", lw=2, label="tool tip to obstacle centre"
    )
    ax2.axhline(
        cfg.D_star,
        color="tab:purple",
        ls="--",
        lw=1,
        label=f"D* = {cfg.D_star} m (repulsion starts)",
    )
    ax2.axhline(cfg.D_min, color="tab:red", lw=1, label=f"$D_{{min}}$ = {cfg.D_min} m")
    ax2.set_ylabel("distance [m]")
    ax2.set_ylim(0.0, None)
    ax2.set_xlabel("time [s]")
    axr = ax2.twinx()
    axr.plot(
        t,
        tr["repulsive_force"],
        color="tab:green",
        lw=1.5,
        label=r"repulsive force $\|\partial P / \partial x\|$ (right axis)",
    )
    axr.set_ylabel(r"repulsion [N]", color="tab:green")
    axr.set_ylim(0.0, None)
    h1, l1 = ax2.get_legend_handles_labels()
    h2, l2 = axr.get_legend_handles_labels()
    ax2.legend(h1 + h2, l1 + l2, loc="lower left", fontsize=7.5)
    s = result.summary
    return (
        f"min T = {s['tank_min_J']:.4f} J (eps = {cfg.eps} J); chosen T(0) = {cfg.T0} J, "
        f"T_max = {cfg.T_max} J, K_rep = {cfg.K_rep} N m^3; M = 0.75 / 0.25 kg, "
        f"D = 0.05 / 0.025 N s/m"
    )


def _plot_no_tank(result, fig, reference: ExperimentResult | None):
    tr, t, cfg = result.trace, result.trace["t"], result.config
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    _windows(ax1, tr)
    ax1.plot(
        t,
        tr["tank_energy"],
        color="tab:red",
        lw=3,
        label=r"without: the tank it would have needed, $T(0) + \int F_e^T \dot x\,dt$",
    )
    if reference is not None:
        ax1.plot(
            reference.trace["t"],
            reference.trace["tank_energy"],
            color="tab:blue",
            lw=1.5,
            label="with the tank (passivity constraint on)",
        )
    ax1.axhline(cfg.eps, color="tab:red", lw=1, ls="--", label=rf"$\varepsilon$ = {cfg.eps} J")
    ax1.axhline(0.0, color="k", lw=0.8)
    i = int(np.argmin(tr["tank_energy"]))
    ax1.annotate(
        f"{tr['tank_energy'][i]:+.2f} J: the robot gave the operator\n"
        "energy it never had (not passive)",
        (t[i], tr["tank_energy"][i]),
        xytext=(t[i] - 3.5, tr["tank_energy"][i] + 0.15),
        fontsize=8,
        arrowprops={"arrowstyle": "->", "color": "0.3"},
    )
    ax1.set_ylabel("tank energy [J]")
    ax1.legend(loc="center left", fontsize=8)
    _events(ax1, _window_events(result))
    _windows(ax2, tr)
    ax2.plot(t, tr["port_power"], color="tab:red", lw=2.5, label="without the tank")
    if reference is not None:
        ax2.plot(
            reference.trace["t"],
            reference.trace["port_power"],
            color="tab:blue",
            lw=1,
            label="with the tank",
        )
    ax2.axhline(0.0, color="k", lw=0.8)
    ax2.text(
        0.01,
        0.04,
        "< 0: the robot pushes energy into the operator",
        fontsize=8,
        transform=ax2.transAxes,
        color="0.3",
    )
    ax2.set_ylabel(r"power at the tool $F_e^T \dot x$ [W]")
    ax2.set_xlabel("time [s]")
    ax2.legend(loc="upper right", fontsize=8)
    s = result.summary
    ref = "" if reference is None else (f" vs {reference.summary['tank_min_J']:.3f} J with it")
    return (
        f"min T = {s['tank_min_J']:+.3f} J without the passivity constraint{ref}; "
        f"same scene, T(0) = {cfg.T0} J, T_max = {cfg.T_max} J, K_rep = {cfg.K_rep} N m^3"
    )


_SUBTITLES = {
    "guided": 'the paper\'s Fig. "h_pos vs F_e": zero nominal command, goal CBF on',
    "obstacle": 'the paper\'s Fig. "h_pos vs d": zero nominal command, goal and obstacle CBFs',
    "passivity": 'the paper\'s Fig. "tank energy": zero nominal command, admittance + potential',
    "no_tank": "not in the paper: experiment 3 with the passivity constraint removed",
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
    fig = plt.figure(figsize=(9, 6.5), layout="constrained")
    if result.name == "guided":
        note = _plot_guided(result, fig)
    elif result.name == "obstacle":
        note = _plot_obstacle(result, fig)
    elif result.name == "passivity":
        note = _plot_passivity(result, fig)
    else:
        note = _plot_no_tank(result, fig, reference)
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
    ("h_pos_min", "{:+.3f}"),
    ("force_max_N", "{:.1f}"),
    ("distance_min_m", "{:.3f}"),
    ("tank_min_J", "{:+.3f}"),
    ("repulsive_force_max_N", "{:.1f}"),
    ("passivity_active_s", "{:.2f}"),
    ("qp_fallbacks", "{}"),
    ("wall_s", "{:.1f}"),
)


def format_table(summaries: Iterable[dict[str, Any]]) -> str:
    """A plain-text table of the summaries (one line per experiment)."""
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
    **overrides: Any,
) -> dict[str, ExperimentResult]:
    """Run the named experiments (all by default); with ``out_dir`` write per experiment
    ``<name>.png`` and ``<name>.csv`` and a ``summary.json``. The no_tank figure draws the
    passivity run next to it (run for the purpose if not among ``names``)."""
    names = list(EXPERIMENTS if not names else names)
    for n in names:
        spec(n)
    results: dict[str, ExperimentResult] = {}
    for n in names:
        if log:
            log(f"running {n} ...")
        results[n] = run_experiment(n, time_scale, **overrides)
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
            "experiments": {n: r.summary for n, r in results.items()},
        }
        (out / "summary.json").write_text(json.dumps(meta, indent=2, default=_json_default))
    return results


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, tuple):
        return list(o)
    return repr(o)
