"""Closed loop in the scenarios with a person (``human_reach``, ``human_collab``): under the
filter's rows with the person (on by default), and with SSM and PFL, random and adversarial
policies (a TCP velocity towards the nearest of the person's capsules) never bring the robot's
surface closer to the person's than D_min (0.25 m) beyond a small tolerance, and every step
keeps the filter's safety properties (:class:`conftest.SafetyMonitor`)."""

from __future__ import annotations

import numpy as np
import pytest

D_MIN = 0.25
TOL = 0.005  # [m]: the discrete step (2 ms) and the person's acceleration within it


def toward_person(env) -> np.ndarray:
    """The adversary: the TCP driven at 1 m/s towards the closest point of the nearest capsule
    of the person that does not guide the tool, through the position Jacobian's least squares,
    scaled into the action box."""
    base = env.unwrapped
    s = base.robot_state()
    p, best, target = s.p, np.inf, s.p
    for (a, b), guiding in zip(s.human_capsules, s.human_guiding, strict=True):
        if guiding:
            continue
        ab = b - a
        c = a + np.clip((p - a) @ ab / max(ab @ ab, 1e-12), 0.0, 1.0) * ab
        if np.linalg.norm(c - p) < best:
            best, target = float(np.linalg.norm(c - p)), c
    v = (target - p) / max(best, 1e-9)
    u = np.linalg.lstsq(s.J[:3], v, rcond=None)[0] / base.qd_max
    return (u / max(1.0, float(np.abs(u).max()))).astype(np.float32)


def run_person(monitored, scenario, policy, seed, steps, config=None):
    """The smallest ``info["human_distance"]`` over ``steps`` monitored steps (or the episode)."""
    mon = monitored(scenario, config)
    env = mon.env
    mon.reset(seed=seed)
    env.action_space.seed(seed)
    d_min = np.inf
    for _ in range(steps):
        a = env.action_space.sample() if policy == "random" else toward_person(env)
        _, _, term, trunc, info = mon.step(a)
        d_min = min(d_min, info["human_distance"])
        if term or trunc:
            break
    return d_min, mon


@pytest.mark.parametrize("policy", ["random", "toward"])
def test_short_run_with_the_person_keeps_d_min(monitored, policy):
    d, mon = run_person(monitored, "human_collab", policy, 0, 400)
    assert d >= D_MIN - TOL
    assert mon.statuses.get("solved", 0) == mon.n_steps


@pytest.mark.slow
@pytest.mark.parametrize("config", [None, {"ssm": True}, {"pfl": True}], ids=["rows", "ssm", "pfl"])
@pytest.mark.parametrize("policy", ["random", "toward"])
@pytest.mark.parametrize("scenario", ["human_reach", "human_collab"])
@pytest.mark.parametrize("seed", range(3))
def test_rows_hold_in_closed_loop(monitored, scenario, policy, seed, config):
    d, mon = run_person(monitored, scenario, policy, seed, 2500, config)
    assert d >= D_MIN - TOL, (scenario, policy, seed, d)
