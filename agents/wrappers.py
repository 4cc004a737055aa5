"""Action repeat outside the safety filter, with the safety info aggregated over the inner steps.

The policy acts at a lower rate than the filter: ``ActionRepeat(filtered_env, repeat=10)`` holds
the policy's nominal command for 10 inner steps, and the filter (inside) runs on every one of them
at 500 Hz. So the filter's guarantees hold at 500 Hz whatever the policy's rate; the policy sees
one step of ``repeat * 0.002`` s (50 Hz for ``repeat=10``).

The ``info`` of one outer step aggregates the inner steps, keeping the worst value:

================================  ==========================================================
key                               over the inner steps
================================  ==========================================================
``cost``                          sum (the number of inner steps with a violation, cost 0/1)
``reward_*`` terms                sum (so they still sum to the returned reward)
``n_cost_steps``                  count of inner steps with ``cost > 0``
``tank_energy``                   min [J] (worst); ``tank_energy_last`` the last inner step's;
                                  ``tank_energy_mean`` the mean
``obstacle_distance``             min [m] (worst); ``obstacle_distance_last`` the last one's
``human_distance``                min [m] (worst); ``human_distance_last`` the last one's;
                                  ``human_closest_region`` and ``human_closing_speed``
                                  those of its inner step (the closest approach)
``human_region_distance``         per region, min [m]
``human_max_relative_speed``      max [m/s]
``cbf``                           per row, min of h (worst)
``slack``                         per row, max (worst)
``violation``                     per row, any
``human_active``, ``action_clipped``,  any
``passivity_active``
``n_interventions``               count of inner steps the filter changed the command: its
                                  ``intervened`` flag (``||q_dot_safe - q_dot_nominal|| >
                                  FilterConfig.intervention_tol``)
``correction_norm_sum`` / ``_max``  sum / max of the filter's ``correction_norm``
                                  (``||q_dot_safe - q_dot_nominal||``) [rad/s]
``n_qp_failures``                 count of inner steps the filter fell back to zero velocity
                                  (its ``qp_fallback`` flag)
``n_inner_steps``                 inner steps actually run (fewer if the episode ended)
``n_cost_steps_<cause>``          count of inner steps with that ``violation_cause`` (one per
                                  cause of ``agents.causes.CAUSES``), if the inner env has
                                  ``agents.causes.ViolationCause``
anything else                     the last inner step's value (``is_success``, ``q_dot_safe``,
                                  ``ee_force``, ``qp_status``, ``termination_reason``, ...)
================================  ==========================================================

``metadata["render_fps"]`` is the inner environment's divided by ``repeat`` (500 / 10 = 50): one
frame per policy step, so a video recorded outside (``gymnasium.wrappers.RecordVideo``) plays at
real time.

Keys the inner environment does not report (an unfiltered env has no ``tank_energy``) are not
added, except the counters, which are then 0. For a filter without ``intervened``,
``correction_norm`` or ``qp_fallback`` in its info, they are computed from ``q_dot_safe -
q_dot_ref`` (``intervention_tol``) and ``qp_status``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from agents.causes import CAUSES

__all__ = ["ActionRepeat", "qp_failed"]

_SUM_KEYS = ("cost",)
_MIN_KEYS = ("tank_energy", "obstacle_distance", "human_distance")
_MAX_KEYS = ("human_max_relative_speed",)
#: taken from the inner step of the smallest ``human_distance`` (the closest approach)
_AT_CLOSEST_HUMAN_KEYS = ("human_closest_region", "human_closing_speed")
_ANY_KEYS = ("human_active", "action_clipped", "passivity_active")
_QP_OK = {"solved", "optimal", "success", "ok", "passthrough", "pass_through", "pass-through"}


def qp_failed(status: Any) -> bool:
    """Whether a filter's ``qp_status`` reports a failed solve (and so a fallback command)."""
    if status is None:
        return False
    if isinstance(status, bool | np.bool_):
        return not bool(status)
    s = str(status).lower()
    return s not in _QP_OK and not s.startswith(("solved", "optimal"))


def _reduce(k: str, vals: list[Any], out: dict[str, Any]) -> None:
    """Put the aggregate of key ``k``'s inner-step values ``vals`` into ``out`` (the module
    docstring's table; the keys it does not name keep the last step's value)."""
    if k in _SUM_KEYS or k.startswith("reward_"):
        out[k] = float(np.sum(vals))
    elif k in _MIN_KEYS:
        out[k] = float(np.min(vals))
        out[f"{k}_last"] = float(vals[-1])
        if k == "tank_energy":
            out["tank_energy_mean"] = float(np.mean(vals))
    elif k in _MAX_KEYS:
        out[k] = float(np.max(vals))
    elif k in _ANY_KEYS:
        out[k] = bool(np.any(vals))
    elif k in ("cbf", "slack", "violation", "human_region_distance") and all(
        isinstance(v, dict) for v in vals
    ):
        names = set().union(*vals)
        per_name = {n: [v[n] for v in vals if n in v] for n in names}
        if k == "violation":
            out[k] = {n: bool(np.any(x)) for n, x in per_name.items()}
        else:  # slack: the worst is the largest; cbf, distances: the smallest
            worst = np.max if k == "slack" else np.min
            out[k] = {n: float(worst(x)) for n, x in per_name.items()}


class ActionRepeat(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Repeat each action ``repeat`` times; aggregate reward (sum) and safety info (worst value).

    Args:
        env: the (filtered or raw) environment; its action is repeated as is, so the filter sees
            the same nominal command on every inner step and filters each one.
        repeat: inner steps per outer step (>= 1).
        intervention_tol: only for a filter whose info has no ``intervened`` flag: a correction
            ``||q_dot_safe - q_dot_ref||`` above this counts as an intervention [rad/s].
    """

    def __init__(self, env: gym.Env, repeat: int = 10, intervention_tol: float = 1e-3) -> None:
        if not isinstance(repeat, int | np.integer) or repeat < 1:
            raise ValueError(f"repeat must be an integer >= 1, got {repeat!r}")
        if not intervention_tol >= 0:
            raise ValueError(f"intervention_tol must be >= 0, got {intervention_tol!r}")
        gym.utils.RecordConstructorArgs.__init__(
            self, repeat=int(repeat), intervention_tol=float(intervention_tol)
        )
        gym.Wrapper.__init__(self, env)
        self.repeat = int(repeat)
        self.intervention_tol = float(intervention_tol)
        # one frame per policy step: a video recorded outside plays at real time
        fps = env.metadata.get("render_fps")
        if fps:
            self.metadata = {**env.metadata, "render_fps": float(fps) / self.repeat}

    def step(self, action):
        total_reward = 0.0
        infos: list[dict[str, Any]] = []
        terminated = truncated = False
        obs = None
        for _ in range(self.repeat):
            obs, reward, terminated, truncated, info = self.env.step(action)
            total_reward += float(reward)
            infos.append(info)
            if terminated or truncated:
                break
        return obs, total_reward, terminated, truncated, self.aggregate(infos)

    def aggregate(self, infos: list[dict[str, Any]]) -> dict[str, Any]:
        """Aggregate the infos of consecutive inner steps into one (see the module docstring)."""
        out: dict[str, Any] = dict(infos[-1])
        keys = set().union(*infos)
        for k in keys:
            _reduce(k, [i[k] for i in infos if k in i], out)
        if "human_distance" in keys:
            closest = infos[int(np.argmin([i.get("human_distance", np.inf) for i in infos]))]
            out.update({k: closest[k] for k in _AT_CLOSEST_HUMAN_KEYS if k in closest})
        costs = [float(i.get("cost", 0.0)) for i in infos]
        out["n_cost_steps"] = int(np.sum(np.asarray(costs) > 0.0))
        if "violation_cause" in keys:
            causes = [i.get("violation_cause") for i in infos]
            for cause in CAUSES:
                out[f"n_cost_steps_{cause}"] = causes.count(cause)
        corrections, intervened, failed = [], [], []
        for i in infos:
            if "correction_norm" in i:  # the filter's own figure (vs q_dot_nominal)
                c = float(i["correction_norm"])
            elif "q_dot_safe" in i and "q_dot_ref" in i:
                c = float(np.linalg.norm(np.asarray(i["q_dot_safe"]) - np.asarray(i["q_dot_ref"])))
            else:
                continue
            corrections.append(c)
            intervened.append(
                bool(i["intervened"]) if "intervened" in i else c > self.intervention_tol
            )
        for i in infos:
            failed.append(
                bool(i["qp_fallback"]) if "qp_fallback" in i else qp_failed(i.get("qp_status"))
            )
        out["n_interventions"] = int(np.sum(intervened))
        out["correction_norm_sum"] = float(np.sum(corrections)) if corrections else 0.0
        out["correction_norm_max"] = float(np.max(corrections)) if corrections else 0.0
        out["n_qp_failures"] = int(np.sum(failed))
        out["n_inner_steps"] = len(infos)
        return out
