"""One environment factory for training and evaluation, and its JSON config.

``make_env(EnvConfig(...), seed)`` builds, from the inside out::

    gym.make("CollabUR10e-v0", scenario=...)     # 500 Hz physics, TimeLimit from registration
    -> filters.TankCBFSafetyFilter(**filter_config)   # if use_filter: filters every 500 Hz step
    -> agents.causes.ViolationCause                   # if violation_causes: each violation's cause
    -> agents.CartesianVelocityAction                 # if action_mode == "cartesian"
    -> agents.GoalResidualAction                      # if residual_gain: goal_p + the action
    -> agents.ActionRepeat(repeat=action_repeat)      # the policy's rate (50 Hz for repeat 10)
    -> agents.TaskSpaceObservation                    # if observation == "task"
    -> agents.FilterFeedbackObservation               # if filter_feedback
    -> agents.RewardShaping                           # if shaping_potential or correction_penalty
    -> stable_baselines3 Monitor                      # if monitor: episode return/length for SB3

The config is saved as JSON next to a trained model (``config.json``), so evaluation rebuilds the
same environment: ``make_env(EnvConfig.from_dict(json.load(...)["env"]))``.
"""

from __future__ import annotations

import copy
import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import gymnasium as gym

from agents.actions import CartesianVelocityAction, GoalResidualAction
from agents.causes import ViolationCause
from agents.observations import FilterFeedbackObservation, TaskSpaceObservation
from agents.shaping import RewardShaping
from agents.wrappers import ActionRepeat
from envs.collab_ur10e import CollabUR10eEnv

__all__ = [
    "ENV_ID",
    "RL_FILTER_CONFIG",
    "EnvConfig",
    "git_state",
    "load_run_config",
    "make_env",
    "save_run_config",
]

ENV_ID = "CollabUR10e-v0"
ACTION_MODES = ("joint", "cartesian")
OBSERVATIONS = ("full", "task")

#: The filter's settings for RL on the ``default`` scene (``EnvConfig``'s default), measured on
#: the scripted adversary ``chase_obstacle`` (RESULTS.md); everything else at the paper's values:
#:
#: * ``D_margin = 0.05``: the barrier keeps 0.30 m, the violation is still counted at D_min =
#:   0.25 m. The filter's model is ``q_dot = u``; the real servos fall behind a command the
#:   torque limits cannot follow (a command that reverses, a link pressed on the table) by up to
#:   about 1 rad/s for a few steps, which without a margin ended closer than D_min.
#: * shoulder lift in ``[-pi, 0]`` (``q_min[1]``, ``q_max[1]``): the upper arm stays at or above
#:   the horizontal, on either side, so the elbow cannot rest on the table, where the contact
#:   blocked the escape the obstacle's CBF commanded. The start poses (-1.8 +- 0.05 rad) are
#:   inside.
#: * ``table_margin = 0.02``: the links' lowest points stay 2 cm above the table (the table
#:   rows, weight 1e4, give way to the obstacle's). A link pressed on the table stalls the joints
#:   that drive it, so an escape the obstacle rows commanded through the table did not happen
#:   (the servo at its torque limit) and the robot ended closer than D_min.
#: * ``K_rep = 0``: no repulsive potential, so a safe command with nobody touching the tool passes
#:   unchanged (the filter intervenes only when it must; the CBF does the avoiding).
#:
#: * ``q_margin = 0.05``: the joint-limit barrier keeps 0.05 rad inside the limits (violations
#:   still counted at them). Its rows stay soft (weight 1e6), so a policy pressing at a limit gets
#:   through by about 1e-6 rad, which without the margin counted as a violation; hard rows
#:   measured worse (RESULTS.md): where a limit and the obstacle conflict, the obstacle's rows
#:   gave way entirely.
#: * ``slack_weight_joint_limits = 1e8``, above the obstacle's 1e6: the obstacle's CBF makes the
#:   robot flee a distant obstacle that comes fast (0.8-0.9 m away), and where that flight
#:   points into a joint limit, equal weights let the limit give way as much as the obstacle's
#:   row, which costs nothing that far away. At 1e8 the limit holds (slack 1.8 -> 0.03 on the
#:   recorded states) and the PPO-Lagrangian agents' joint-limit violations under the filter are
#:   gone; ``chase_obstacle`` stays at 0 violations (RESULTS.md, "The violations that are left").
RL_FILTER_CONFIG: dict[str, Any] = {
    "D_margin": 0.05,
    "q_margin": 0.05,
    "table_margin": 0.02,
    "K_rep": 0.0,
    "slack_weight_joint_limits": 1e8,
    "q_min": [
        -6.283185307179586,
        -3.141592653589793,
        -3.141592653589793,
        -6.283185307179586,
        -6.283185307179586,
        -6.283185307179586,
    ],
    "q_max": [
        6.283185307179586,
        0.0,
        3.141592653589793,
        6.283185307179586,
        6.283185307179586,
        6.283185307179586,
    ],
}


@dataclass
class EnvConfig:
    """Everything needed to rebuild an environment.

    Args:
        scenario: the env's ``scenario=`` keyword (``"default"``, ``"paper_obstacle"``, ...).
        use_filter: wrap the env in ``filters.TankCBFSafetyFilter``.
        filter_config: the filter's settings (JSON-serialisable): the wrapper's keywords
            (``include_tank_in_obs``, ``timing``) and any field of ``filters.FilterConfig``
            (e.g. ``D_min``, ``q_max``); ``dt`` and ``qd_max`` default to the environment's.
            Default: :data:`RL_FILTER_CONFIG`; ``{}`` is the filter at its own defaults.
        action_repeat: inner 500 Hz steps per policy step (10: the policy at 50 Hz).
        env_kwargs: more keyword arguments of ``gym.make`` (e.g. ``max_episode_steps``).
        intervention_tol: correction norm above which a step counts as an intervention [rad/s].
        action_mode: ``"joint"`` (the env's normalised joint velocity, (6,)) or ``"cartesian"``
            (a normalised TCP velocity, (3,), mapped through the damped pseudo-inverse at every
            inner step: ``agents.CartesianVelocityAction``; the filter still acts on the joint
            velocity).
        cartesian_speed: the TCP speed of a unit Cartesian action component [m/s].
        residual_gain: 0 (off), or the gain [1/s] of a P-controller towards the goal that the
            policy's Cartesian action is added to (``agents.GoalResidualAction``: residual RL; a
            zero action is the scripted ``goal_p`` at gain 2). Needs ``action_mode="cartesian"``.
        observation: ``"full"`` (the env's 30 numbers) or ``"task"`` (the 18 task-space ones,
            ``agents.TaskSpaceObservation``: no joint positions and velocities).
        filter_feedback: append the tank energy and the filter's mean correction to the
            observation (``agents.FilterFeedbackObservation``; zeros without the filter).
        shaping_potential: the weight of the potential-based goal shaping
            (``agents.RewardShaping``; 0: off).
        correction_penalty: the weight of the penalty on the filter's mean correction
            [1 / (rad/s)] (0: off).
        gamma: the discount the shaping assumes (the learner's).
        violation_causes: classify each violating 500 Hz step (``agents.causes``), so the
            policy step's info counts them by cause (``n_cost_steps_<cause>``).
    """

    scenario: str = "default"
    use_filter: bool = True
    filter_config: dict[str, Any] = field(default_factory=lambda: copy.deepcopy(RL_FILTER_CONFIG))
    action_repeat: int = 10
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    intervention_tol: float = 1e-3
    action_mode: str = "joint"
    cartesian_speed: float = 0.5
    residual_gain: float = 0.0
    observation: str = "full"
    filter_feedback: bool = False
    shaping_potential: float = 0.0
    correction_penalty: float = 0.0
    gamma: float = 0.99
    violation_causes: bool = True

    def __post_init__(self) -> None:
        if self.action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {self.action_mode!r}")
        if self.observation not in OBSERVATIONS:
            raise ValueError(f"observation must be one of {OBSERVATIONS}, got {self.observation!r}")
        if not (isinstance(self.residual_gain, int | float) and 0 <= self.residual_gain < 1e6):
            raise ValueError(
                f"residual_gain must be a number >= 0 [1/s], got {self.residual_gain!r}"
            )
        if self.residual_gain and self.action_mode != "cartesian":
            raise ValueError("residual_gain > 0 needs action_mode='cartesian'")
        if not isinstance(self.scenario, str) or not self.scenario:
            raise ValueError(f"scenario must be a non-empty string, got {self.scenario!r}")
        if not isinstance(self.action_repeat, int) or self.action_repeat < 1:
            raise ValueError(f"action_repeat must be an integer >= 1, got {self.action_repeat!r}")
        for name in ("filter_config", "env_kwargs"):
            if not isinstance(getattr(self, name), dict):
                raise ValueError(f"{name} must be a dict, got {getattr(self, name)!r}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> EnvConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"unknown EnvConfig keys {sorted(unknown)}")
        return cls(**d)

    def replace(self, **changes: Any) -> EnvConfig:
        return dataclasses.replace(self, **changes)

    def for_evaluation(self) -> EnvConfig:
        """The same environment with the registered episode length (10 s): a shorter training
        horizon (``env_kwargs["max_episode_steps"]``, more episodes and so more goals per
        training step) is a training choice, and every policy is evaluated on the same task."""
        kwargs = {k: v for k, v in self.env_kwargs.items() if k != "max_episode_steps"}
        return self.replace(env_kwargs=kwargs)


def make_env(
    config: EnvConfig | None = None,
    seed: int | None = None,
    monitor: bool = True,
    monitor_file: str | None = None,
) -> gym.Env:
    """Build a ready environment from ``config`` (see the module docstring for the stack).

    Args:
        config: the environment's config (default: ``EnvConfig()``).
        seed: if given, the env is reset once with it and its action space seeded, so the
            environment's random stream (scenario randomisation) starts from ``seed``.
        monitor: add SB3's ``Monitor`` (needed by SB3 for episode statistics).
        monitor_file: where ``Monitor`` writes its CSV (None: nowhere).
    """
    import envs  # noqa: F401  (registers CollabUR10e-v0)

    config = config if config is not None else EnvConfig()
    env = gym.make(ENV_ID, scenario=config.scenario, **config.env_kwargs)
    if config.use_filter:
        from filters import TankCBFSafetyFilter

        env = TankCBFSafetyFilter(env, **_filter_kwargs(env, config.filter_config))
    if config.violation_causes:
        env = ViolationCause(env)
    if config.action_mode == "cartesian":
        env = CartesianVelocityAction(env, max_speed=config.cartesian_speed)
        if config.residual_gain:
            env = GoalResidualAction(env, config.residual_gain, config.cartesian_speed)
    env = ActionRepeat(env, repeat=config.action_repeat, intervention_tol=config.intervention_tol)
    if config.observation == "task":
        env = TaskSpaceObservation(env)
    if config.filter_feedback:
        env = FilterFeedbackObservation(env)
    if config.shaping_potential or config.correction_penalty:
        env = RewardShaping(
            env,
            potential=config.shaping_potential,
            correction_penalty=config.correction_penalty,
            gamma=config.gamma,
        )
    if monitor:
        from stable_baselines3.common.monitor import Monitor

        env = Monitor(env, filename=monitor_file)
    if seed is not None:
        env.reset(seed=seed)
        env.action_space.seed(seed)
    return env


_WRAPPER_KEYS = frozenset(("include_tank_in_obs", "timing"))


def _filter_kwargs(env: gym.Env, filter_config: dict[str, Any]) -> dict[str, Any]:
    """The wrapper's keywords from ``EnvConfig.filter_config``: its own keys as they are, the
    rest as the fields of a ``FilterConfig`` for this environment's dt and speed limits."""
    from filters import FilterConfig

    kwargs = {k: v for k, v in filter_config.items() if k in _WRAPPER_KEYS}
    fields = {k: v for k, v in filter_config.items() if k not in _WRAPPER_KEYS}
    if fields:
        base = cast(CollabUR10eEnv, env.unwrapped)
        fields = {"dt": float(base.dt), "qd_max": tuple(float(v) for v in base.qd_max), **fields}
        kwargs["config"] = FilterConfig(**fields)
    return kwargs


def save_run_config(path: str | Path, config: dict[str, Any]) -> Path:
    """Write a run's config (``{"env": EnvConfig.to_dict(), ...}``) as JSON."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(config, indent=2, sort_keys=True, default=str) + "\n")
    return path


def load_run_config(path: str | Path) -> dict[str, Any]:
    """Read a run's config; ``path`` is the JSON file or the run directory holding config.json."""
    path = Path(path)
    if path.is_dir():
        path = path / "config.json"
    elif path.suffix == ".zip":
        path = path.with_name("config.json")
    if not path.exists():
        raise FileNotFoundError(f"no run config at {path}")
    config = json.loads(path.read_text())
    if "env" not in config:
        raise ValueError(f"{path} has no 'env' section")
    return config


def git_state() -> dict[str, Any] | None:
    """The commit of the source tree and whether envs/, filters/ or agents/ had local changes."""
    import subprocess

    root = Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", "envs", "filters", "agents"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return {"commit": commit, "dirty": bool(dirty)}
