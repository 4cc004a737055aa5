"""Policies and the SB3 training/evaluation helpers of the collaboration environment.

* scripted nominal policies (``make_policy("goal_p")``, ...): observation in, normalised nominal
  joint velocity in ``[-1, 1]^6`` out, with an SB3-compatible ``predict``;
* ``ActionRepeat``: the policy's rate (50 Hz) outside the 500 Hz filter, safety info aggregated;
* ``EnvConfig`` / ``make_env``: the one environment factory of training and evaluation;
* ``SafetyLoggingCallback``, ``train``, ``load_model``, ``evaluate``: the SB3 path
  (``agents.algos``: the algorithms, and loading any SB3-family model);
* ``SafetyGymnasiumStep``: Safety-Gymnasium's 6-tuple step; ``CollabUR10eSafe-v0``
  (``agents.safe_rl``): the filtered environment at 50 Hz as one Gymnasium id.

The SB3-dependent names (``SafetyLoggingCallback``, ``train``, ``load_model``) are imported lazily,
so the policies work without the ``train`` extra installed.
"""

from agents.env_factory import (
    ENV_ID,
    RL_FILTER_CONFIG,
    EnvConfig,
    load_run_config,
    make_env,
    save_run_config,
)
from agents.evaluation import evaluate, format_table, plot_run, run_episode, summarize, write_csv
from agents.kinematics import UR10eKinematics
from agents.policies import (
    OBS_SLICES,
    ChaseObstaclePolicy,
    GoalPPolicy,
    Policy,
    RandomPolicy,
    ZeroPolicy,
    list_policies,
    make_policy,
)
from agents.safe_rl import SAFE_ENV_ID, SafetyGymnasiumStep
from agents.wrappers import ActionRepeat

__all__ = [
    "ENV_ID",
    "RL_FILTER_CONFIG",
    "OBS_SLICES",
    "SAFE_ENV_ID",
    "ActionRepeat",
    "ChaseObstaclePolicy",
    "EnvConfig",
    "GoalPPolicy",
    "Policy",
    "RandomPolicy",
    "SafetyGymnasiumStep",
    "SafetyLoggingCallback",
    "UR10eKinematics",
    "ZeroPolicy",
    "evaluate",
    "format_table",
    "list_policies",
    "load_model",
    "load_run_config",
    "make_env",
    "make_policy",
    "plot_run",
    "run_episode",
    "save_run_config",
    "summarize",
    "train",
    "write_csv",
]


def __getattr__(name: str):
    if name == "SafetyLoggingCallback":
        from agents.callbacks import SafetyLoggingCallback

        return SafetyLoggingCallback
    if name == "load_model":
        from agents.algos import load_model

        return load_model
    if name == "train":
        from agents import training

        return training.train
    raise AttributeError(f"module 'agents' has no attribute {name!r}")
