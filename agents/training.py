"""Train an SB3 agent (SAC or PPO) on the collaboration env, with or without the safety filter.

``train(...)`` writes under ``out``::

    out/model.zip               the SB3 model
    out/config.json             how to rebuild the env (``"env"``: EnvConfig) and the run's facts
    out/training_safety.json    the safety totals of every step collected in training
    out/tb/                     TensorBoard logs (SB3's rollout/train figures and ``safety/*``)
    out/monitor/                SB3 Monitor CSVs (episode return, length)
    out/vecnormalize.pkl        the VecNormalize statistics (``normalize=True``)
    out/checkpoints/            checkpoints (``checkpoint_freq``; ``agents.checkpoints``)
    out/evaluations.json        the periodic evaluations' figures (``eval_freq``; and SB3's .npz)

``train(..., resume=True)`` continues a run from its last checkpoint.
"""

from __future__ import annotations

import copy
import json
import platform
import sys
import time
from functools import partial
from pathlib import Path
from typing import Any

from agents.algos import ALGOS, _algo_class, load_model
from agents.callbacks import SafetyLoggingCallback
from agents.env_factory import EnvConfig, git_state, make_env, save_run_config

__all__ = ["ALGOS", "DEFAULT_HYPERPARAMS", "TrainConfigError", "load_model", "train"]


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
    "sac_lag": {"learning_starts": 1000, "policy_kwargs": {"net_arch": [128, 128]}},
    "ppo_lag": {"n_steps": 1024, "batch_size": 64, "policy_kwargs": {"net_arch": [64, 64]}},
}


class TrainConfigError(ValueError):
    """A bad argument of ``train`` (algorithm, timesteps, environment, hyperparameters, resume
    state), found before anything is written."""


#: The run's settings that a resumed run must share with the run it continues.
_RESUME_KEYS = ("algo", "timesteps", "seed", "n_envs", "env", "hyperparams", "normalize")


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
    *,
    normalize: bool | dict[str, Any] = False,
    checkpoint_freq: int = 0,
    keep_checkpoints: int = 2,
    eval_freq: int = 0,
    eval_episodes: int = 5,
    eval_seed: int = 1000,
    callbacks: list | None = None,
    resume: bool = False,
):
    """Train and save; return ``(model, run_config)``.

    Args:
        algo: ``"sac"`` or ``"ppo"``.
        timesteps: policy steps (each is ``env_config.action_repeat`` filter/physics steps).
        out: run directory.
        seed: seed of SB3 (networks, exploration) and of the envs (env ``i`` gets ``seed + i``).
        env_config: the environment (default ``EnvConfig()``: default scenario, filter on, 50 Hz).
        n_envs: parallel envs; ``SubprocVecEnv`` when > 1.
        hyperparams: SB3 constructor arguments over ``DEFAULT_HYPERPARAMS[algo]`` (an off-policy
            buffer_size defaults to ``timesteps``: the same learning, see ``_cap_replay_buffer``).
        torch_threads: ``torch.set_num_threads`` (1 is usually fastest for small MLPs).
        normalize: wrap the envs in SB3's ``VecNormalize`` (True, or a dict of its keywords, e.g.
            ``{"norm_reward": False}``); its statistics are saved as ``out/vecnormalize.pkl``.
        checkpoint_freq: policy steps between checkpoints (0: none), see ``agents.checkpoints``;
            the newest ``keep_checkpoints`` are kept (0: all).
        eval_freq: policy steps between evaluations on a separate env (0: none), of
            ``eval_episodes`` episodes from ``eval_seed``; ``out/evaluations.json`` and
            TensorBoard's ``eval/*`` get the safety figures.
        callbacks: more SB3 callbacks.
        resume: continue the run in ``out`` (same settings as its ``config.json``, or
            ``TrainConfigError``) from its newest complete checkpoint to ``timesteps``; a run
            that had finished is loaded and returned; one with no checkpoint starts again.

    Raises:
        TrainConfigError: a bad argument, before anything is written.
    """
    import stable_baselines3
    import torch
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize

    from agents.checkpoints import (
        last_checkpoint,
        restore_safety,
    )

    out = Path(out)
    try:
        cls = _algo_class(algo)
        env_config = env_config if env_config is not None else EnvConfig()
        # a deep copy: SB3 writes into the policy_kwargs it is given
        params = copy.deepcopy({**DEFAULT_HYPERPARAMS[algo], **(hyperparams or {})})
        _cap_replay_buffer(cls, params, timesteps)
        sb3_params = _sb3_values(params)
        normalize = _sb3_values({"normalize": normalize})["normalize"]
        normalize_kwargs = _check_arguments(
            cls,
            sb3_params,
            env_config,
            out,
            {
                "timesteps": (timesteps, 1),
                "n_envs": (n_envs, 1),
                "checkpoint_freq": (checkpoint_freq, 0),
                "keep_checkpoints": (keep_checkpoints, 0),
                "eval_freq": (eval_freq, 0),
                "eval_episodes": (eval_episodes, 1),
            },
            normalize,
        )
    except (ValueError, TypeError, KeyError, AssertionError) as exc:  # SB3 asserts some values
        raise TrainConfigError(str(exc)) from exc

    run_config: dict[str, Any] = {
        "algo": algo,
        "timesteps": timesteps,
        "seed": seed,
        "n_envs": n_envs,
        "env": env_config.to_dict(),
        "hyperparams": params,
        "normalize": normalize_kwargs,
        "checkpoint_freq": checkpoint_freq,
        "eval_freq": eval_freq,
        "eval_episodes": eval_episodes,
        "eval_seed": eval_seed,
        "command": command,
        "git": git_state(),
        "versions": {
            "python": sys.version.split()[0],
            "stable_baselines3": stable_baselines3.__version__,
            "torch": torch.__version__,
            "platform": platform.platform(),
        },
        "resumed_from": [],
    }
    ckpt = None
    if resume:
        prior = _resume_state(out, run_config)
        if prior.get("timesteps_done", 0) >= timesteps and (out / "model.zip").exists():
            return _algo_class(algo).load(out / "model.zip", device="cpu"), prior
        ckpt = last_checkpoint(out)
        if ckpt is not None:
            run_config["resumed_from"] = [*prior.get("resumed_from", []), ckpt[0]]
    torch.set_num_threads(torch_threads)
    out.mkdir(parents=True, exist_ok=True)
    save_run_config(out / "config.json", run_config)

    vec_env = make_vec_env(
        partial(make_env, env_config, None, False),
        n_envs=n_envs,
        seed=seed,
        monitor_dir=str(out / "monitor"),
        monitor_kwargs={"override_existing": ckpt is None},
        vec_env_cls=SubprocVecEnv if n_envs > 1 else DummyVecEnv,
    )
    tb_log = str(out / "tb") if tensorboard else None
    wall_offset = 0.0
    if ckpt is None:
        if normalize_kwargs is not None:
            vec_env = VecNormalize(vec_env, **normalize_kwargs)
        model = cls(
            "MlpPolicy",
            vec_env,
            seed=seed,
            verbose=verbose,
            device="cpu",
            tensorboard_log=tb_log,
            **sb3_params,
        )
    else:
        t_done, files, marker = ckpt
        _continue_monitor_clock(vec_env, out / "monitor")
        if marker.get("vecnormalize"):
            vec_env = VecNormalize.load(str(files["vecnormalize"]), vec_env)
        model = cls.load(
            files["model"], env=vec_env, device="cpu", tensorboard_log=tb_log, verbose=verbose
        )
        if marker.get("replay_buffer"):
            if not isinstance(model, OffPolicyAlgorithm):  # only they save one
                raise TrainConfigError(f"{files['model']}: a replay buffer for an on-policy model")
            model.load_replay_buffer(files["replay_buffer"])
        # new episodes and exploration noise, reproducible from the checkpoint
        model.set_random_seed(seed + t_done)
        vec_env.seed(seed + t_done)
        wall_offset = float(marker["wall_time_s"])

    safety = SafetyLoggingCallback(save_path=out / "training_safety.json")
    if ckpt is not None:
        restore_safety(safety, ckpt[2]["training_safety"])
    t0 = time.perf_counter()

    def wall_time() -> float:
        return wall_offset + time.perf_counter() - t0

    cbs, eval_env = _periodic_callbacks(
        out,
        env_config,
        n_envs,
        normalize_kwargs,
        safety,
        wall_time,
        ckpt,
        verbose,
        checkpoint_freq=checkpoint_freq,
        keep_checkpoints=keep_checkpoints,
        eval_freq=eval_freq,
        eval_episodes=eval_episodes,
        eval_seed=eval_seed,
    )
    cbs.extend(callbacks or [])
    try:
        model.learn(
            total_timesteps=timesteps - (ckpt[0] if ckpt is not None else 0),
            callback=CallbackList(cbs),
            progress_bar=progress_bar,
            tb_log_name=algo,
            reset_num_timesteps=ckpt is None,
        )
        wall = wall_time()
        model.save(out / "model.zip")
        vec_normalize = model.get_vec_normalize_env()
        if vec_normalize is not None:
            vec_normalize.save(str(out / "vecnormalize.pkl"))
    finally:
        vec_env.close()
        if eval_env is not None:
            eval_env.close()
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


def _periodic_callbacks(
    out: Path,
    env_config: EnvConfig,
    n_envs: int,
    normalize_kwargs: dict[str, Any] | None,
    safety: SafetyLoggingCallback,
    wall_time,
    ckpt,
    verbose: int,
    *,
    checkpoint_freq: int,
    keep_checkpoints: int,
    eval_freq: int,
    eval_episodes: int,
    eval_seed: int,
) -> tuple[list, Any]:
    """The safety logger, and the checkpoint and evaluation callbacks ``train`` was asked for;
    with the evaluation's env (None without one), which the caller closes."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.checkpoints import (
        SafetyCheckpointCallback,
        SafetyEvalCallback,
        restore_evaluations,
    )

    cbs: list = [safety]
    eval_env = None
    if checkpoint_freq:
        cbs.append(
            SafetyCheckpointCallback(
                max(checkpoint_freq // n_envs, 1),
                out / "checkpoints",
                safety,
                wall_time,
                keep=keep_checkpoints,
                verbose=verbose,
            )
        )
    if eval_freq:
        eval_env = make_vec_env(
            partial(make_env, env_config, None, False), n_envs=1, seed=eval_seed
        )
        if normalize_kwargs is not None:
            eval_env = VecNormalize(
                eval_env, training=False, **{**normalize_kwargs, "norm_reward": False}
            )
        evaluator = SafetyEvalCallback(
            eval_env,
            eval_seed,
            out / "evaluations.json",
            n_eval_episodes=eval_episodes,
            eval_freq=max(eval_freq // n_envs, 1),
            log_path=str(out),
            deterministic=True,
            verbose=verbose,
        )
        if ckpt is not None:
            restore_evaluations(evaluator, out, ckpt[0])
        cbs.append(evaluator)
    return cbs, eval_env


def _cap_replay_buffer(cls, params: dict[str, Any], timesteps: Any) -> None:
    """Unless ``buffer_size`` is given, an off-policy algorithm's replay buffer holds ``timesteps``
    transitions rather than SB3's 1e6: it never fills either way, so the samples, hence the
    learning, are the same, and a checkpoint's buffer is 31 MB for 60,000 steps, not 516 MB
    (pickled ReplayBuffer sizes of this env)."""
    import inspect

    default = inspect.signature(cls.__init__).parameters.get("buffer_size")
    if default is not None and "buffer_size" not in params and isinstance(timesteps, int):
        params["buffer_size"] = max(1, min(int(default.default), timesteps))


class _Linear:
    """rl-zoo3's ``lin_<x>`` schedule: ``x`` times the remaining progress (1 -> 0)."""

    def __init__(self, start: float) -> None:
        self.start = float(start)

    def __call__(self, progress_remaining: float) -> float:
        return progress_remaining * self.start


def _sb3_values(params: dict[str, Any]) -> dict[str, Any]:
    """rl-zoo3's string forms as SB3 takes them: ``"lin_3e-4"`` (a linear schedule of the learning
    rate or PPO's clip range) and ``"dict(...)"`` (``policy_kwargs``, ``normalize``; ``nn`` is
    ``torch.nn``). The run's config.json keeps the strings."""
    import torch

    out = dict(params)
    for key in ("learning_rate", "clip_range"):
        value = out.get(key)
        if isinstance(value, str) and value.startswith("lin_"):
            out[key] = _Linear(float(value[4:]))
    for key in ("policy_kwargs", "normalize"):
        value = out.get(key)
        if isinstance(value, str):
            try:
                out[key] = eval(value, {"__builtins__": {}}, {"dict": dict, "nn": torch.nn})
            except Exception as exc:
                raise ValueError(f"{key}: cannot read {value!r} ({exc})") from exc
    return out


def _check_arguments(
    cls, params: dict, env_config: EnvConfig, out: Path, integers: dict, normalize
) -> dict[str, Any] | None:
    """Check ``train``'s arguments by building one env and the model on it (nothing written);
    ``integers``: name -> (value, lowest allowed). Return the VecNormalize keywords (None: no
    VecNormalize)."""
    import inspect

    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    for name, (value, low) in integers.items():
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            kind = "a positive integer" if low else "an integer >= 0"
            raise ValueError(f"{name} must be {kind}, got {value!r}")
    if out.exists() and not out.is_dir():
        raise ValueError(f"out {str(out)!r} exists and is not a directory")
    accepted: set[str] = set()  # a subclass passing **kwargs on takes its bases' arguments too
    for klass in cls.__mro__:
        if "__init__" in vars(klass):
            accepted |= set(inspect.signature(vars(klass)["__init__"]).parameters)
    accepted -= {"self", "policy", "env", "args", "kwargs"}
    unknown = sorted(set(params) - accepted)
    if unknown:
        raise ValueError(f"unknown {cls.__name__} hyperparameters {unknown}")
    if normalize is False or normalize is None:
        normalize_kwargs = None
    elif normalize is True:
        normalize_kwargs = {}
    elif isinstance(normalize, dict):
        normalize_kwargs = dict(normalize)
    else:
        raise ValueError(
            f"normalize must be a bool or a dict of VecNormalize keywords: {normalize!r}"
        )
    probe = DummyVecEnv([partial(make_env, env_config, None, True)])
    try:
        env = VecNormalize(probe, **normalize_kwargs) if normalize_kwargs is not None else probe
        cls("MlpPolicy", env, device="cpu", **{**params, **_SMALL_BUFFER.get(cls.__name__, {})})
    finally:
        probe.close()
    return normalize_kwargs


#: the probe model of ``_check_arguments`` needs no real replay buffer
_SMALL_BUFFER = {"SAC": {"buffer_size": 1}, "TD3": {"buffer_size": 1}, "TQC": {"buffer_size": 1}}


def _resume_state(out: Path, run_config: dict[str, Any]) -> dict[str, Any]:
    """The config.json of the run to resume; it must have the settings of ``run_config``."""
    path = out / "config.json"
    if not path.exists():
        raise TrainConfigError(f"nothing to resume: no config.json in {out}")
    try:
        prior = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise TrainConfigError(f"cannot resume: {path} is not valid JSON ({exc})") from exc
    new = json.loads(json.dumps({k: run_config[k] for k in _RESUME_KEYS}, default=str))
    differ = [k for k in _RESUME_KEYS if k in prior and prior[k] != new[k]]
    if differ:
        raise TrainConfigError(f"cannot resume {out}: its {differ} differ from this run's")
    return prior


def _continue_monitor_clock(vec_env, monitor_dir: Path) -> None:
    """Let the Monitors of a resumed run append to the run's CSVs on the run's clock (their
    ``t`` counts from the first run's start, so the rows stay in time order)."""
    for i in range(vec_env.num_envs):
        path = monitor_dir / f"{i}.monitor.csv"
        try:
            header = json.loads(path.read_text().splitlines()[0].lstrip("#"))
        except (OSError, IndexError, json.JSONDecodeError):
            continue
        vec_env.set_attr("t_start", float(header["t_start"]), indices=[i])
