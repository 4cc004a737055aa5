"""Training callback that logs the safety figures of the episodes SB3 collects.

It reads the aggregated ``info`` of ``agents.ActionRepeat`` (one per policy step and env) and
logs to SB3's logger (so to TensorBoard) under ``safety/``:

* ``safety/ep_cost``: cost per episode, i.e. inner 500 Hz steps with a violation (mean of the
  last 100 episodes);
* ``safety/ep_min_tank_energy`` [J], ``safety/ep_min_obstacle_distance`` [m] (means of the
  per-episode minima);
* ``safety/ep_interventions``, ``safety/ep_intervention_rate`` (interventions / inner steps);
* ``safety/violations_total`` (inner steps with cost > 0 since training began),
  ``safety/episodes_with_violation`` (and ``safety/episodes_with_violation_operator_empty_tank``:
  those whose first violation came while the operator pulled and the passivity row was binding,
  see ``agents.evaluation.ONSET_OPERATOR_EMPTY_TANK``), ``safety/qp_failures_total``,
  ``safety/episodes``;
* ``safety/violations_<cause>`` for each cause of ``agents.causes.CAUSES`` (``robot_drove``,
  ``obstacle_reached_stopped_robot``, ``operator_pulled_empty_tank``): the inner steps with that
  cause since training began (only if the env classifies its violations,
  ``agents.causes.ViolationCause``).

``summary()`` returns the totals and, under ``violating_episodes``, one entry per episode with a
violation (its index, the env, the training timestep it ended at, its violation steps and
those of each cause, the onset's cause and violated rows (``onset_rows``, e.g.
``"joint_limits"``), its smallest obstacle distance and tank energy), and
the totals by cause under ``violation_steps_by_cause`` (None if the env does not classify them);
``save_path`` writes them as JSON when training ends.
"""

from __future__ import annotations

import json
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from agents.causes import CAUSES
from agents.evaluation import ONSET_OPERATOR_EMPTY_TANK, violated_rows, violation_onset

__all__ = ["SafetyLoggingCallback"]


class _Episode:
    __slots__ = (
        "cost_steps",
        "tank_min",
        "distance_min",
        "interventions",
        "inner_steps",
        "qp_failures",
        "onset",
        "onset_rows",
        "by_cause",
    )

    def __init__(self) -> None:
        self.cost_steps = 0
        self.tank_min = np.inf
        self.distance_min = np.inf
        self.interventions = 0
        self.inner_steps = 0
        self.qp_failures = 0
        self.onset = ""
        self.onset_rows = ""
        self.by_cause = dict.fromkeys(CAUSES, 0)


class SafetyLoggingCallback(BaseCallback):
    """Log per-episode and total safety figures during training.

    Args:
        save_path: JSON file written with ``summary()`` at the end of training (None: not written).
        window: number of recent episodes the logged means run over.
    """

    def __init__(
        self, save_path: str | Path | None = None, window: int = 100, verbose: int = 0
    ) -> None:
        super().__init__(verbose)
        self.save_path = Path(save_path) if save_path is not None else None
        self.window = int(window)
        self.total_cost_steps = 0
        self.total_inner_steps = 0
        self.total_interventions = 0
        self.total_qp_failures = 0
        self.episodes = 0
        self.episodes_with_violation = 0
        self.episodes_with_violation_operator_empty_tank = 0
        self.min_tank_energy = np.inf
        self.min_obstacle_distance = np.inf
        self.violating_episodes: list[dict[str, Any]] = []
        # inner steps by cause; None until an info carries the counts (agents.causes)
        self.total_by_cause: dict[str, int] | None = None
        self._recent: dict[str, deque] = {}
        self._current: list[_Episode] = []

    def _init_callback(self) -> None:
        self._current = [_Episode() for _ in range(self.training_env.num_envs)]
        keys = ("cost", "tank_min", "distance_min", "interventions", "intervention_rate")
        self._recent = {k: deque(maxlen=self.window) for k in keys}

    def _on_step(self) -> bool:
        infos = self.locals["infos"]
        dones = self.locals["dones"]
        for i, info in enumerate(infos):
            ep = self._current[i]
            n_cost = int(info.get("n_cost_steps", float(info.get("cost", 0.0)) > 0))
            if n_cost and not ep.cost_steps:  # the first violation of the episode: its cause
                ep.onset, ep.onset_rows = violation_onset(info), violated_rows(info)
            ep.cost_steps += n_cost
            if f"n_cost_steps_{CAUSES[0]}" in info:
                if self.total_by_cause is None:
                    self.total_by_cause = dict.fromkeys(CAUSES, 0)
                for c in CAUSES:
                    n = int(info[f"n_cost_steps_{c}"])
                    ep.by_cause[c] += n
                    self.total_by_cause[c] += n
            ep.inner_steps += int(info.get("n_inner_steps", 1))
            ep.interventions += int(info.get("n_interventions", 0))
            ep.qp_failures += int(info.get("n_qp_failures", 0))
            if "tank_energy" in info:
                ep.tank_min = min(ep.tank_min, float(info["tank_energy"]))
                self.min_tank_energy = min(self.min_tank_energy, ep.tank_min)
            if "obstacle_distance" in info:
                ep.distance_min = min(ep.distance_min, float(info["obstacle_distance"]))
                self.min_obstacle_distance = min(self.min_obstacle_distance, ep.distance_min)
            self.total_cost_steps += n_cost
            self.total_inner_steps += int(info.get("n_inner_steps", 1))
            self.total_interventions += int(info.get("n_interventions", 0))
            self.total_qp_failures += int(info.get("n_qp_failures", 0))
            if dones[i]:
                self._end_episode(ep, i)
                self._current[i] = _Episode()
        self.logger.record("safety/violations_total", self.total_cost_steps)
        self.logger.record("safety/episodes_with_violation", self.episodes_with_violation)
        self.logger.record(
            "safety/episodes_with_violation_operator_empty_tank",
            self.episodes_with_violation_operator_empty_tank,
        )
        self.logger.record("safety/qp_failures_total", self.total_qp_failures)
        for c, n in (self.total_by_cause or {}).items():
            self.logger.record(f"safety/violations_{c}", n)
        self.logger.record("safety/episodes", self.episodes)
        return True

    def _end_episode(self, ep: _Episode, env_index: int) -> None:
        self.episodes += 1
        self.episodes_with_violation += int(ep.cost_steps > 0)
        self.episodes_with_violation_operator_empty_tank += int(
            ep.onset == ONSET_OPERATOR_EMPTY_TANK
        )
        if ep.cost_steps:
            self.violating_episodes.append(
                {
                    "episode": self.episodes - 1,
                    "env": env_index,
                    "timestep": int(self.num_timesteps),
                    "violation_steps": ep.cost_steps,
                    **(
                        {f"violation_steps_{c}": n for c, n in ep.by_cause.items()}
                        if self.total_by_cause is not None
                        else {}
                    ),
                    "onset": ep.onset,
                    "onset_rows": ep.onset_rows,
                    "min_obstacle_distance": (
                        float(ep.distance_min) if np.isfinite(ep.distance_min) else None
                    ),
                    "min_tank_energy": float(ep.tank_min) if np.isfinite(ep.tank_min) else None,
                }
            )
        self._recent["cost"].append(ep.cost_steps)
        self._recent["interventions"].append(ep.interventions)
        self._recent["intervention_rate"].append(ep.interventions / max(ep.inner_steps, 1))
        if np.isfinite(ep.tank_min):
            self._recent["tank_min"].append(ep.tank_min)
        if np.isfinite(ep.distance_min):
            self._recent["distance_min"].append(ep.distance_min)
        for key, name in (
            ("cost", "ep_cost"),
            ("tank_min", "ep_min_tank_energy"),
            ("distance_min", "ep_min_obstacle_distance"),
            ("interventions", "ep_interventions"),
            ("intervention_rate", "ep_intervention_rate"),
        ):
            if self._recent[key]:
                self.logger.record(f"safety/{name}", float(np.mean(self._recent[key])))

    def summary(self) -> dict[str, Any]:
        """Totals since training began (inner steps are the 500 Hz filter/physics steps)."""

        def finite(x: float) -> float | None:
            return float(x) if np.isfinite(x) else None

        return {
            "violation_steps_total": int(self.total_cost_steps),
            "inner_steps_total": int(self.total_inner_steps),
            "episodes": int(self.episodes),
            "episodes_with_violation": int(self.episodes_with_violation),
            "episodes_with_violation_operator_empty_tank": int(
                self.episodes_with_violation_operator_empty_tank
            ),
            "interventions_total": int(self.total_interventions),
            "qp_failures_total": int(self.total_qp_failures),
            "min_tank_energy": finite(self.min_tank_energy),
            "min_obstacle_distance": finite(self.min_obstacle_distance),
            "violation_steps_by_cause": (
                None if self.total_by_cause is None else dict(self.total_by_cause)
            ),
            "violating_episodes": list(self.violating_episodes),
        }

    def _on_training_end(self) -> None:
        if self.save_path is not None:
            self.save_path.parent.mkdir(parents=True, exist_ok=True)
            self.save_path.write_text(json.dumps(self.summary(), indent=2) + "\n")
