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

from .barriers import JointLimitBarrier, ObstacleBarrier
from .config import FilterConfig
from .core import SafetyFilter, _summary_dicts
from .exceptions import FilterConfigError

__all__ = ["TankCBFSafetyFilter"]


def _barrier_minima(points, radii, obs_pos, q, scale, q_max, q_min, D_min, xi_s, p, goal_pos,
                    xi_p):
    """``(min h_obstacle, obstacle distance, min h_joint_limits, h_goal, finite)`` of a state:
    the arithmetic of ``filters.core._evaluate_scalar`` and ``SafetyFilter._h_goal`` (the same
    operations in the same order), for the wrapper's ``info`` (see
    :meth:`TankCBFSafetyFilter._evaluate`). ``finite`` covers the obstacle and joint-limit
    values only, as ``_evaluate_scalar``'s test does (False also when ``p`` or ``goal_pos`` is
    not of length 3)."""
    ox, oy, oz = obs_pos[0], obs_pos[1], obs_pos[2]
    acc = 0.0
    h_obs_min = dist = math.inf
    for i in range(points.shape[0]):
        dx, dy, dz = points[i, 0] - ox, points[i, 1] - oy, points[i, 2] - oz
        sq = dx * dx + dy * dy + dz * dz
        r = radii[i]
        rr = r + D_min
        h = xi_s * (sq - rr * rr)
        d = math.sqrt(sq) - r if sq >= 0.0 else math.nan
        acc += h + d
        if h < h_obs_min:
            h_obs_min = h
        if d < dist:
            dist = d
    h_jl_min = math.inf
    for i in range(q.shape[0]):
        h = scale[i] * (q_max[i] - q[i]) * (q[i] - q_min[i])
        acc += h
        if h < h_jl_min:
            h_jl_min = h
    finite = math.isfinite(acc) and h_obs_min != math.inf and h_jl_min != math.inf
    if p.shape[0] != 3 or goal_pos.shape[0] != 3:  # not a position: filter.evaluate decides
        return h_obs_min, dist, h_jl_min, math.nan, False
    ex, ey, ez = p[0] - goal_pos[0], p[1] - goal_pos[1], p[2] - goal_pos[2]
    h_goal = -xi_p * (ex * ex + ey * ey + ez * ez)
    return h_obs_min, dist, h_jl_min, h_goal, finite


_MINIMA = None  # _barrier_minima compiled (numba), or False without numba; by the first wrapper


def _compiled_minima():
    global _MINIMA
    if _MINIMA is None:
        try:
            import numba
            from numba import types as t
        except ImportError:  # pragma: no cover - numba is a dependency
            _MINIMA = False
        else:
            f8 = t.float64
            v, m2 = t.Array(f8, 1, "C"), t.Array(f8, 2, "C")
            sig = t.Tuple((f8, f8, f8, f8, t.boolean))(m2, v, v, v, v, v, v, f8, f8, v, v, f8)
            _MINIMA = numba.njit(sig, cache=True, nogil=True,
                                 error_model="numpy")(_barrier_minima)
    return _MINIMA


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

    def __init__(self, env: gym.Env, config: FilterConfig | None = None, *,
                 include_tank_in_obs: bool = False, timing: bool = False):
        gym.utils.RecordConstructorArgs.__init__(self, config=config,
                                                 include_tank_in_obs=include_tank_in_obs,
                                                 timing=timing)
        gym.Wrapper.__init__(self, env)
        base = env.unwrapped
        if not callable(getattr(base, "robot_state", None)) or not hasattr(base, "qd_max"):
            raise TypeError(f"{type(base).__name__} provides no robot_state() and qd_max: "
                            "TankCBFSafetyFilter needs the state record of docs/ARCHITECTURE.md")
        qd_max = np.asarray(base.qd_max, dtype=np.float64).copy()
        space = env.action_space
        if not (isinstance(space, gym.spaces.Box) and space.shape == qd_max.shape
                and np.all(space.low == -1.0) and np.all(space.high == 1.0)):
            raise ValueError(f"TankCBFSafetyFilter needs an action space Box(-1, 1, "
                             f"{qd_max.shape}) (normalised joint velocity), got {space}")
        dt = float(base.dt)
        if config is None:
            config = FilterConfig(dt=dt, qd_max=tuple(qd_max))
        if not math.isclose(config.dt, dt, rel_tol=1e-9):
            raise FilterConfigError(f"FilterConfig.dt = {config.dt!r}: differs from the "
                                    f"environment's dt = {dt!r}")
        if len(config.qd_max) != qd_max.shape[0] or np.any(np.array(config.qd_max) > qd_max):
            raise FilterConfigError(f"FilterConfig.qd_max = {config.qd_max!r}: must not exceed "
                                    f"the environment's qd_max = {tuple(qd_max)}")
        self.filter = SafetyFilter(config)
        _compiled_minima()
        self.qd_max = qd_max
        self.include_tank_in_obs = bool(include_tank_in_obs)
        self.timing = bool(timing)
        if self.include_tank_in_obs:
            obs_space = env.observation_space
            if not (isinstance(obs_space, gym.spaces.Box) and len(obs_space.shape) == 1):
                raise ValueError("include_tank_in_obs needs a flat Box observation space, got "
                                 f"{obs_space}")
            low = config.eps if config.use_tank else -np.inf
            self.observation_space = gym.spaces.Box(
                low=np.append(obs_space.low, low).astype(obs_space.dtype),
                high=np.append(obs_space.high, config.T_max).astype(obs_space.dtype),
                dtype=obs_space.dtype)
        self._state = None
        self._n_clipped = 0
        self._base = env.unwrapped  # robot_state() without the wrapper chain's lookups

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self.filter.reset()
        self._n_clipped = 0
        self._state = self.env.unwrapped.robot_state()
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
        filt = self.filter
        q_dot_safe = filt.step(self._state, a * self.qd_max)
        report = filt.last_report
        obs, reward, terminated, truncated, info = self.env.step(q_dot_safe / self.qd_max)
        state = self._state = self._base.robot_state()
        cbf, violation, cost, dist = self._evaluate(state)
        # the keys in the order of _add_state_info and then the report's; "cost" stays where
        # the environment put it (item assignments: cheaper than dict.update with keywords)
        env_cost = float(info.get("cost", 0.0))
        info["tank_energy"] = filt.tank.energy  # the property, without its call
        info["cbf"] = cbf
        info["violation"] = violation
        info["cost"] = max(env_cost, cost)
        if "obstacle_distance" not in info:
            info["obstacle_distance"] = dist
        if "ee_force" not in info:
            info["ee_force"] = np.array(state.wrench, dtype=np.float64)
        info["slack"] = report.slack
        info["qp_status"] = report.qp_status
        info["qp_fallback"] = report.fallback
        info["qp_failures"] = report.n_qp_failures
        info["q_dot_nominal"] = report.q_dot_nominal
        info["q_dot_ref"] = report.q_dot_ref
        info["q_dot_safe"] = q_dot_safe
        info["correction_norm"] = report.correction_norm
        info["intervened"] = report.intervened
        info["passivity_active"] = report.passivity_active
        info["wrench_dropout"] = report.wrench_dropout
        info["wrench_stale"] = report.wrench_stale
        info["wrench_overload"] = report.wrench_overload
        info["action_clipped"] = clipped
        info["n_action_clipped"] = self._n_clipped
        if self.timing:
            info["solve_time_s"] = report.solve_time_s
            info["step_time_s"] = report.step_time_s
        if self.include_tank_in_obs:
            obs = self._observation(obs)
        return obs, reward, terminated, truncated, info

    # ------------------------------------------------------------------ helpers
    @property
    def tank_energy(self) -> float:
        """Current tank energy T [J]."""
        return self.filter.tank_energy

    def _validate(self, action) -> tuple[np.ndarray, list[float]]:
        """The action as an array (``np.asarray``: not copied, never written; its products with
        float64 arrays are float64, as those of a float64 copy would be) and as a list of
        floats; ``ValueError`` if it is not a finite real array of the action's shape (finite:
        the sum of the floats is, else the elementwise test decides: only an overflowing sum of
        finite entries gets there)."""
        try:
            a = np.asarray(action)
        except Exception as exc:  # noqa: BLE001 - e.g. ragged sequences
            raise ValueError(f"action must be a numeric array of shape {self.qd_max.shape}: "
                             f"{exc}") from exc
        if a.dtype.kind not in "fiu":
            raise ValueError(f"action must be a real numeric array, got dtype {a.dtype}")
        if a.shape != self.qd_max.shape:
            raise ValueError(f"action must have shape {self.qd_max.shape}, got shape {a.shape}")
        al = a.tolist()
        if not math.isfinite(sum(al)) and not np.isfinite(a).all():
            bad = np.flatnonzero(~np.isfinite(a)).tolist()
            raise ValueError(f"action has non-finite entries (NaN or inf) at indices {bad}: {a}")
        return a, al

    def _evaluate(self, state) -> tuple[dict[str, float], dict[str, bool], float, float]:
        """``self.filter.evaluate(state)``, the same values, cheaper: for the standard barriers
        (the case of ``SafetyFilter.evaluate``'s scalar path) the minima and ``h_goal`` come
        from one compiled call (:func:`_barrier_minima`), the dicts from the filter's own
        ``_summary_dicts``. Anything else (other barriers, a non-finite value, arrays of another
        type or layout, no numba) goes to ``filter.evaluate``."""
        filt = self.filter
        obstacle = filt.barriers["obstacle"]
        jl = filt.barriers["joint_limits"]
        if _MINIMA and type(obstacle) is ObstacleBarrier and type(jl) is JointLimitBarrier:
            cfg = filt.config
            try:
                h_obs, dist, h_jl, h_goal, finite = _MINIMA(
                    state.points, state.point_radii, state.obstacle_pos, state.q, jl._scale,
                    jl.q_max, jl.q_min, obstacle.D_min, obstacle.xi_s, state.p, state.goal_pos,
                    cfg.xi_p)
            except TypeError:  # another type or layout (no such compiled signature)
                finite = False
            if finite:
                return _summary_dicts(cfg, dist, h_obs, h_jl, h_goal, filt.tank.energy,
                                      state.obstacle_radius)
        return filt.evaluate(state)

    def _add_state_info(self, info: dict[str, Any]) -> None:
        cbf, violation, cost, dist = self._evaluate(self._state)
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
                self._state = self._base.robot_state()
            except RuntimeError:  # an environment that does not pickle its state: reset() first
                self._state = None
