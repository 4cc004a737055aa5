"""Closed-loop recordings of the filter's inputs (states, nominal commands, QPs) in the
benchmark's scenarios: what ``scripts.benchmark`` and ``scripts.bench_compare`` replay and the
tests compare solvers on (here, not in ``filters``: it needs the environment).
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import Any

import gymnasium as gym
import numpy as np

from agents import paper
from agents.policies import make_policy
from filters import FilterConfig, SafetyFilter

__all__ = ["SCENARIOS", "Recording", "record"]


@dataclasses.dataclass
class Recording:
    """States, nominal commands and QPs of one scripted run (``config``: its filter config)."""

    scenario: str
    config: Any
    states: list
    q_nominal: list
    problems: list  # (P, q, G, h, lb, ub) copies


def _scene(name: str):
    """``(env, FilterConfig, policy or None)`` of a benchmark scenario."""
    if name == "free_motion":
        env = gym.make("CollabUR10e-v0", scenario="default", max_episode_steps=10**9)
        u: Any = env.unwrapped
        cfg = FilterConfig(dt=u.dt, qd_max=tuple(u.qd_max))
        return env, cfg, make_policy("goal_p", env)
    exp = {
        "obstacle_pass": "obstacle",
        "human_interaction": "guided",
        "tank_at_floor": "passivity",
    }[name]
    env = gym.make("CollabUR10e-v0", scenario=paper.scenario_for(exp), max_episode_steps=10**9)
    u = env.unwrapped
    return env, paper.filter_config(exp, u.dt, u.qd_max), None


SCENARIOS = ("free_motion", "obstacle_pass", "human_interaction", "tank_at_floor")


def record(name: str, steps: int, total: int = 4500, seed: int = 0) -> Recording:
    """Run scenario ``name`` closed loop for ``total`` steps (env + filter, quadprog through
    qpsolvers) and keep ``steps`` of them, evenly spaced: states, nominal commands and QPs (the
    paper runs are 9-10 s, 4500-5000 steps; the operator, the obstacle pass and the tank at its
    floor come at different times)."""
    env, cfg, policy = _scene(name)
    u: Any = env.unwrapped
    flt = SafetyFilter(cfg.replace(solver="qpsolvers:quadprog"))
    stride = max(1, total // steps)
    obs, _ = env.reset(seed=seed)
    qd_max = np.asarray(u.qd_max)
    rec = Recording(name, cfg, [], [], [])
    for k in range(stride * steps):
        s = u.robot_state()
        a = np.zeros(6) if policy is None else np.asarray(policy.act(obs), dtype=float)
        q_nom = np.clip(a, -1, 1) * qd_max
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            q_safe = flt.step(s, q_nom)
        if k % stride == 0:
            p: Any = flt.last_problem  # a copy (its arrays copied again below)
            rec.states.append(s.copy())
            rec.q_nominal.append(q_nom)
            rec.problems.append(
                tuple(np.array(v, copy=True) for v in (p.P, p.q, p.G, p.h, p.lb, p.ub))
            )
        obs, _, term, trunc, _ = env.step(q_safe / qd_max)
        if term or trunc:
            obs, _ = env.reset(seed=seed + k + 1)
            flt.reset()
    env.close()
    return rec
