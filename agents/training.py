"""Train an SB3 agent (SAC or PPO) on the collaboration env, with or without the safety filter.

``train(...)`` writes under ``out``::

    out/model.zip               the SB3 model
    out/config.json             how to rebuild the env (``"env"``: EnvConfig) and the run's facts
    out/training_safety.json    the safety totals of every step collected in training
    out/tb/                     TensorBoard logs (SB3's rollout/train figures and ``safety/*``)
    out/monitor/                SB3 Monitor CSVs (episode return, length)
"""

from __future__ import annotations

import platform
import sys
import time
from functools import partial
from pathlib import Path
from typing import Any

from agents.algos import ALGOS, _algo_class, load_model
from agents.callbacks import SafetyLoggingCallback
from agents.env_factory import EnvConfig, git_state, make_env, save_run_config

__all__ = ["ALGOS", "DEFAULT_HYPERPARAMS", "load_model", "train"]

#: Defaults per algorithm (SB3's, except these); ``hyperparams`` overrides them key by key.
DEFAULT_HYPERPARAMS: dict[str, dict[str, Any]] = {
    # 128x128 rather than SB3's 256x256: about twice the steps per second on a small CPU
    "sac": {"learning_starts": 1000, "policy_kwargs": {"net_arch": [128, 128]}},
    "ppo": {"n_steps": 1024, "batch_size": 64, "policy_kwargs": {"net_arch": [64, 64]}},
    # the other algorithms of agents.algos.ALGOS: the same choices as their family's
    "td3": {"learning_starts": 1000, "policy_kwargs": {"net_arch": [128, 128]}},
    "tqc": {"learning_starts": 1000, "policy_kwargs": {"net_arch": [128, 128]}},
    "sbx_sac": {"learning_starts": 1000, "policy_kwargs": {"net_arch": [128, 128]}},
    "sbx_tqc": {"learning_starts": 1000, "policy_kwargs": {"net_arch": [128, 128]}},
    "sbx_ppo": {"n_steps": 1024, "batch_size": 64, "policy_kwargs": {"net_arch": [64, 64]}},
}


def train(
    algo: str,
    timesteps: int,
    out: str | Path,
    seed: int = 0,
    env_config: EnvConfig | None = None,
    n_envs: int = 1,
    hyperparams: dict[str, Any] | None = None,
    progress_bar: bool = True,
    tensorboard: bool = True,
    torch_threads: int = 1,
    verbose: int = 0,
    command: str | None = None,
):
    """Train and save; return ``(model, run_config)``.

    Args:
        algo: ``"sac"`` or ``"ppo"``.
        timesteps: policy steps (each is ``env_config.action_repeat`` filter/physics steps).
        out: run directory.
        seed: seed of SB3 (networks, exploration) and of the envs (env ``i`` gets ``seed + i``).
        env_config: the environment (default ``EnvConfig()``: default scenario, filter on, 50 Hz).
        n_envs: parallel envs; ``SubprocVecEnv`` when > 1.
        hyperparams: SB3 constructor arguments over ``DEFAULT_HYPERPARAMS[algo]``.
        torch_threads: ``torch.set_num_threads`` (1 is usually fastest for small MLPs).
    """
    import stable_baselines3
    import torch
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    cls = _algo_class(algo)
    if not isinstance(timesteps, int) or timesteps < 1:
        raise ValueError(f"timesteps must be a positive integer, got {timesteps!r}")
    if not isinstance(n_envs, int) or n_envs < 1:
        raise ValueError(f"n_envs must be a positive integer, got {n_envs!r}")
    env_config = env_config if env_config is not None else EnvConfig()
    params = {**DEFAULT_HYPERPARAMS[algo], **(hyperparams or {})}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(torch_threads)

    run_config: dict[str, Any] = {
        "algo": algo,
        "timesteps": timesteps,
        "seed": seed,
        "n_envs": n_envs,
        "env": env_config.to_dict(),
        "hyperparams": params,
        "command": command,
        "git": git_state(),
        "versions": {
            "python": sys.version.split()[0],
            "stable_baselines3": stable_baselines3.__version__,
            "torch": torch.__version__,
            "platform": platform.platform(),
        },
    }
    save_run_config(out / "config.json", run_config)

    vec_env = make_vec_env(
        partial(make_env, env_config, None, False),
        n_envs=n_envs,
        seed=seed,
        monitor_dir=str(out / "monitor"),
        vec_env_cls=SubprocVecEnv if n_envs > 1 else DummyVecEnv,
    )
    model = cls(
        "MlpPolicy",
        vec_env,
        seed=seed,
        verbose=verbose,
        device="cpu",
        tensorboard_log=str(out / "tb") if tensorboard else None,
        **params,
    )
    safety = SafetyLoggingCallback(save_path=out / "training_safety.json")
    t0 = time.perf_counter()
    try:
        model.learn(
            total_timesteps=timesteps, callback=safety, progress_bar=progress_bar, tb_log_name=algo
        )
    finally:
        wall = time.perf_counter() - t0
        vec_env.close()
    model.save(out / "model.zip")
    run_config.update(
        {
            "wall_time_s": round(wall, 1),
            "timesteps_done": int(model.num_timesteps),
            "inner_steps_done": int(model.num_timesteps) * env_config.action_repeat,
            "training_safety": safety.summary(),
        }
    )
    save_run_config(out / "config.json", run_config)
    return model, run_config
