"""Gymnasium wrapper: any policy's action is the nominal command; the filter's output is what
reaches the robot.

```python
import gymnasium as gym
import envs
from filters import TankCBFSafetyFilter

env = TankCBFSafetyFilter(gym.make("CollabUR10e-v0"))
obs, info = env.reset(seed=0)
obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
info["tank_energy"], info["cbf"]["obstacle"], info["cost"]
```

Each step: the action (the normalised nominal joint velocity, ``Box(-1, 1, (6,))``) is
validated (NaN/inf, shape or dtype: ``ValueError`` and nothing changes; outside the box: clipped
and counted), ``q_dot_nominal = action * env.unwrapped.qd_max``, ``q_dot_safe =
filter.step(state, q_dot_nominal)`` on the record ``env.unwrapped.robot_state()`` and
``q_dot_safe / qd_max`` goes to the wrapped environment. The state record is read once per step,
after ``reset()`` and after each ``step()``: it describes the state the next command acts on
(docs/ARCHITECTURE.md), and it also gives the barrier values reported for the new state.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from .config import FilterConfig
from .core import SafetyFilter
from .exceptions import FilterConfigError

__all__ = ["TankCBFSafetyFilter"]


class TankCBFSafetyFilter(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Tank-plus-CBF safety filter around an environment that provides the state record.

    Args:
        env: an environment whose ``unwrapped`` has ``robot_state()`` (the record of
            docs/ARCHITECTURE.md), ``qd_max`` (n,) [rad/s] and ``dt`` [s], and whose action space is
            ``Box(-1, 1, (n,))`` (normalised joint velocity), e.g. ``CollabUR10e-v0``.
        config: the :class:`~filters.config.FilterConfig`; default: the paper's values with the
            environment's ``dt`` and ``qd_max``. Its ``dt`` must equal the environment's, its
            speed limits must not exceed the environment's.
        include_tank_in_obs: append the tank energy T [J] to the observation (the observation
            space gets one more entry, bounds ``[eps, T_max]``, or ``[-inf, T_max]`` without the
            tank), so a policy can learn to use it.
        timing: put ``solve_time_s`` and ``step_time_s`` (wall clock, [s]) in ``info``. Off by
            default: Gymnasium's ``check_env`` compares the ``info`` of two seeded runs exactly.
            The last figures are always on ``wrapper.filter.last_report``.

    ``info`` of ``step()`` (the wrapped env's keys, plus; barrier values describe the state after
    the step, the command keys the step itself):

    ============================  =============================================================
    ``tank_energy``               T [J] after the step
    ``cbf``                       dict name -> h: ``obstacle``, ``joint_limits`` (smallest over
                                  rows), ``goal``, ``tank`` (T - eps)
    ``violation``                 dict name -> bool: ``obstacle`` (distance < D_min),
                                  ``collision``, ``joint_limits``, ``tank`` (T < eps)
    ``cost``                      1.0 if the environment's cost or any violation, else 0.0
    ``obstacle_distance``         [m] smallest over robot points (the env's value if it has one)
    ``ee_force``                  (6,) [N; N m] world-frame wrench (the env's value if it has one)
    ``slack``                     dict name -> largest slack of the QP's row family
    ``qp_status``                 ``"solved"`` or the fault; ``qp_fallback``: zero velocity sent
    ``qp_failures``               faults since reset
    ``q_dot_nominal``,            (n,) [rad/s] the policy's command, the QP's reference
    ``q_dot_ref``                 (nominal + admittance)
    ``q_dot_safe``                (n,) [rad/s] what was sent
    ``correction_norm``           ``||q_dot_safe - q_dot_nominal||`` [rad/s]
    ``intervened``                the correction exceeds ``config.intervention_tol``
    ``passivity_active``          the passivity row was binding
    ``wrench_dropout``            the F/T sample had non-finite entries (or was stale)
    ``wrench_stale``              the F/T sample repeated ``config.wrench_stale_steps`` times
    ``wrench_overload``           ``||F_e||`` so large that the weight W hit ``config.W_max``
    ``action_clipped``,           the policy's action was outside the box (clipped); count in
    ``n_action_clipped``          this episode
    ``solve_time_s``,             only with ``timing=True``
    ``step_time_s``
    ============================  =============================================================
    """

    def __init__(
        self,
        env: gym.Env,
        config: FilterConfig | None = None,
        *,
        include_tank_in_obs: bool = False,
        timing: bool = False,
    ):
        gym.utils.RecordConstructorArgs.__init__(
            self, config=config, include_tank_in_obs=include_tank_in_obs, timing=timing
        )
        gym.Wrapper.__init__(self, env)
        base: Any = env.unwrapped
        self._base = base  # robot_state() without the wrapper chain's lookups
        if not callable(getattr(base, "robot_state", None)) or not hasattr(base, "qd_max"):
            raise TypeError(
                f"{type(base).__name__} provides no robot_state() and qd_max: "
                "TankCBFSafetyFilter needs the state record of docs/ARCHITECTURE.md"
            )
        qd_max = np.asarray(base.qd_max, dtype=np.float64).copy()
        space = env.action_space
        if not (
            isinstance(space, gym.spaces.Box)
            and space.shape == qd_max.shape
            and np.all(space.low == -1.0)
            and np.all(space.high == 1.0)
        ):
            raise ValueError(
                f"TankCBFSafetyFilter needs an action space Box(-1, 1, "
                f"{qd_max.shape}) (normalised joint velocity), got {space}"
            )
        dt = float(base.dt)
        if config is None:
            config = FilterConfig(dt=dt, qd_max=tuple(qd_max))
        if not math.isclose(config.dt, dt, rel_tol=1e-9):
            raise FilterConfigError(
                f"FilterConfig.dt = {config.dt!r}: differs from the environment's dt = {dt!r}"
            )
        if len(config.qd_max) != qd_max.shape[0] or np.any(np.array(config.qd_max) > qd_max):
            raise FilterConfigError(
                f"FilterConfig.qd_max = {config.qd_max!r}: must not exceed "
                f"the environment's qd_max = {tuple(qd_max)}"
            )
        self.filter = SafetyFilter(config)
        self.qd_max = qd_max
        self.include_tank_in_obs = bool(include_tank_in_obs)
        self.timing = bool(timing)
        if self.include_tank_in_obs:
            obs_space = env.observation_space
            if not (isinstance(obs_space, gym.spaces.Box) and len(obs_space.shape) == 1):
                raise ValueError(
                    f"include_tank_in_obs needs a flat Box observation space, got {obs_space}"
                )
            low = config.eps if config.use_tank else -np.inf
            self.observation_space = gym.spaces.Box(
                low=np.append(obs_space.low, low).astype(obs_space.dtype),
                high=np.append(obs_space.high, config.T_max).astype(obs_space.dtype),
                dtype=obs_space.dtype,
            )
        self._state: Any = None
        self._n_clipped = 0
        # table rows read the record's table points, which the environment computes on request
        self._table = "table" in self.filter.barriers

    def _record(self):
        """The environment's state record, with the table points if the filter has table rows
        (``robot_state(table_points=True)``)."""
        if self._table:
            return self._base.robot_state(table_points=True)
        return self._base.robot_state()

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self.filter.reset()
        self._n_clipped = 0
        self._state = self._record()
        self._add_state_info(info)
        return self._observation(obs), info

    def step(self, action):
        a, al = self._validate(action)  # raises before anything changes
        if self._state is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        clipped = max(al) > 1.0 or min(al) < -1.0  # six floats: beats three numpy calls
        if clipped:
            a = np.minimum(np.maximum(a, -1.0), 1.0)
            self._n_clipped += 1
        qd_max = self.qd_max
        filt = self.filter
        q_dot_safe = filt.step(self._state, a * qd_max)
        report: Any = filt.last_report  # set by the step
        obs, reward, terminated, truncated, info = self.env.step(q_dot_safe / qd_max)
        self._state = self._record()
        env_cost = float(info.get("cost", 0.0))
        self._add_state_info(info)  # the new state's barrier values, the tank
        info["cost"] = max(env_cost, info["cost"])
        info.update(report.to_info(self.timing))
        info["q_dot_safe"] = q_dot_safe
        info["action_clipped"] = clipped
        info["n_action_clipped"] = self._n_clipped
        if self.include_tank_in_obs:
            obs = self._observation(obs)
        return obs, reward, terminated, truncated, info

    # ------------------------------------------------------------------ helpers
    def _validate(self, action) -> tuple[np.ndarray, list[float]]:
        """The action as an array (``np.asarray``: not copied, never written; its products with
        float64 arrays are float64, as a copy's would be) and as a list of floats; ``ValueError``
        if it is not a finite real array of the action's shape (finite: the sum of the floats
        is, else the elementwise test decides)."""
        try:
            a = np.asarray(action)
        except Exception as exc:  # noqa: BLE001 - e.g. ragged sequences
            raise ValueError(
                f"action must be a numeric array of shape {self.qd_max.shape}: {exc}"
            ) from exc
        if a.dtype.kind not in "fiu":
            raise ValueError(f"action must be a real numeric array, got dtype {a.dtype}")
        if a.shape != self.qd_max.shape:
            raise ValueError(f"action must have shape {self.qd_max.shape}, got shape {a.shape}")
        al = a.tolist()
        if not math.isfinite(sum(al)) and not np.isfinite(a).all():
            bad = np.flatnonzero(~np.isfinite(a)).tolist()
            raise ValueError(f"action has non-finite entries (NaN or inf) at indices {bad}: {a}")
        return a, al

    def _add_state_info(self, info: dict[str, Any]) -> None:
        cbf, violation, cost, dist = self.filter.evaluate(self._state)
        info["tank_energy"] = self.filter.tank_energy
        info["cbf"] = cbf
        info["violation"] = violation
        info["cost"] = cost
        info.setdefault("obstacle_distance", dist)
        if "ee_force" not in info:
            info["ee_force"] = np.array(self._state.wrench, dtype=np.float64)

    def _observation(self, obs):
        if not self.include_tank_in_obs:
            return obs
        return np.append(obs, self.filter.tank_energy).astype(obs.dtype, copy=False)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        # the record holds views into the environment's buffers: read anew from the unpickled
        # environment (which continues where this one is) in __setstate__
        state["_state"] = None
        state["_resume"] = self._state is not None
        state["_base"] = None  # the unpickled env's own unwrapped, set in __setstate__
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        state = dict(state)
        resume = state.pop("_resume", False)
        self.__dict__.update(state)
        self._base = self.env.unwrapped
        if resume:
            try:
                self._state = self._record()
            except RuntimeError:  # an environment that does not pickle its state: reset() first
                self._state = None
