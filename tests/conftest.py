"""Shared fixtures of the test suite.

The robustness suite (``tests/test_robustness_*.py``, issue 6) drives the filtered environment
through bad input, faults and long runs; every step it takes goes through :class:`SafetyMonitor`,
which asserts the issue's safety properties:

* tank ``T >= eps - 1e-9``;
* the command ``|q_dot_i| <= qd_max_i + 1e-9``, both in ``info["q_dot_safe"]`` and in what reached
  MuJoCo's velocity servos (``data.ctrl``);
* nothing non-finite reaches MuJoCo (``ctrl``, ``qpos``, ``qvel``, ``xfrc_applied``) or the user
  (observation, reward, every numeric entry of ``info``).
"""

from __future__ import annotations

import math
import os

# Offscreen rendering for the render test, before anything imports mujoco: OSMesa (Debian's
# libosmesa6) works on a machine without a display; a user's own MUJOCO_GL (egl, glfw) wins.
os.environ.setdefault("MUJOCO_GL", "osmesa")
from typing import Any

import numpy as np
import pytest


def non_finite_paths(x: Any, path: str = "info") -> list[str]:
    """Paths of the numeric leaves of ``x`` (nested dicts, arrays, floats) that are NaN or inf."""
    if isinstance(x, dict):
        out = []
        for k, v in x.items():
            out += non_finite_paths(v, f"{path}[{k!r}]")
        return out
    if isinstance(x, (str, bool, type(None))):
        return []
    a = np.asarray(x)
    if a.dtype.kind in "fc" and not np.isfinite(a).all():
        return [path]
    return []


class SafetyMonitor:
    """Steps a ``TankCBFSafetyFilter`` environment and asserts the safety properties each step.

    Attributes (over the steps taken): ``n_steps``, ``min_tank``, ``max_speed_ratio`` (largest
    ``|ctrl_i| / qd_max_i``), ``statuses`` (count of each ``qp_status``), ``infos`` (the last info).
    """

    def __init__(self, env):
        self.env = env
        self.base = env.unwrapped
        cfg = env.filter.config
        self.eps = cfg.eps
        self.use_tank = cfg.use_tank
        self.qd_max = np.asarray(cfg.qd_max, dtype=float)
        self.n_steps = 0
        self.min_tank = math.inf
        self.max_speed_ratio = 0.0
        self.statuses: dict[str, int] = {}
        self.info: dict[str, Any] = {}

    def check_mujoco(self) -> None:
        d = self.base.data
        for name in ("ctrl", "qpos", "qvel", "xfrc_applied"):
            assert np.isfinite(getattr(d, name)).all(), f"non-finite data.{name} reached MuJoCo"

    def check(self, obs, reward=0.0, info=None) -> None:
        info = {} if info is None else info
        assert np.isfinite(obs).all(), "non-finite observation"
        assert math.isfinite(reward), "non-finite reward"
        bad = non_finite_paths(info)
        assert not bad, f"non-finite info entries: {bad}"
        self.check_mujoco()
        T = info["tank_energy"]
        if self.use_tank:
            assert T >= self.eps - 1e-9, f"tank {T} below eps {self.eps}"
        self.min_tank = min(self.min_tank, T)
        self.info = info

    def step(self, action):
        out = self.env.step(action)
        obs, reward, terminated, truncated, info = out
        self.check(obs, reward, info)
        u = info["q_dot_safe"]
        lim = self.qd_max + 1e-9
        assert (np.abs(u) <= lim).all(), f"q_dot_safe {u} over the limits"
        ctrl = self.base.data.ctrl[: len(lim)]
        if "termination_reason" not in info:  # MuJoCo resets the data when it diverges
            # the filter's output is what reached MuJoCo (through a / qd_max * qd_max), the same
            # command for the velocity servos and the integral ones
            np.testing.assert_allclose(ctrl, u, rtol=1e-12, atol=1e-300)
            np.testing.assert_array_equal(self.base.data.ctrl[len(lim) :], ctrl)
        assert (np.abs(ctrl) <= lim).all(), f"ctrl {ctrl} over the limits"
        self.max_speed_ratio = max(self.max_speed_ratio, float(np.max(np.abs(ctrl) / self.qd_max)))
        self.statuses[info["qp_status"]] = self.statuses.get(info["qp_status"], 0) + 1
        self.n_steps += 1
        return out

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.check(obs, 0.0, info)
        return obs, info

    def run(self, policy, steps: int, stop_on_end: bool = True) -> list[dict[str, Any]]:
        """``steps`` steps of ``policy(k, obs) -> action``; returns the infos."""
        infos = []
        obs = self.base._get_obs()
        for k in range(steps):
            obs, _, terminated, truncated, info = self.step(policy(k, obs))
            infos.append(info)
            if (terminated or truncated) and stop_on_end:
                break
        return infos


def make_filtered(
    scenario: Any = "default", config=None, env_kwargs: dict | None = None, **wrapper_kwargs
):
    """``TankCBFSafetyFilter(gym.make("CollabUR10e-v0", scenario=..., **env_kwargs), config)``,
    with the config's ``dt`` and ``qd_max`` taken from the environment when ``config`` is a dict of
    overrides."""
    import gymnasium as gym

    import envs  # noqa: F401 - registers the id
    from filters import FilterConfig, TankCBFSafetyFilter

    base = gym.make("CollabUR10e-v0", scenario=scenario, **(env_kwargs or {}))
    if config is None or isinstance(config, dict):
        u = base.unwrapped
        config = FilterConfig(**{"dt": u.dt, "qd_max": tuple(u.qd_max), **(config or {})})
    return TankCBFSafetyFilter(base, config, **wrapper_kwargs)


@pytest.fixture
def monitored():
    """``monitored(scenario, config, env_kwargs, **wrapper_kwargs) -> SafetyMonitor`` of a new
    filtered environment (see :func:`make_filtered`); closes the environments afterwards."""
    made = []

    def factory(*args, **kwargs) -> SafetyMonitor:
        env = make_filtered(*args, **kwargs)
        made.append(env)
        return SafetyMonitor(env)

    yield factory
    for env in made:
        env.close()


@pytest.fixture
def in_tmp_dir(tmp_path, monkeypatch):
    """Run in a temporary directory (MuJoCo writes MUJOCO_LOG.TXT into the working directory)."""
    monkeypatch.chdir(tmp_path)
    return tmp_path
