"""The algorithms ``--algo`` takes, and ``load_model`` for any model of the SB3 family.

``ALGOS`` maps a name to the class's import path, imported only when asked for, so a name costs
nothing until it is used and an algorithm whose package is missing fails with the extra to
install:

==============  ==============================  =================================================
name            class                           package (extra)
==============  ==============================  =================================================
``sac``         ``stable_baselines3.SAC``       stable-baselines3 (``train``)
``ppo``         ``stable_baselines3.PPO``       stable-baselines3 (``train``)
``td3``         ``stable_baselines3.TD3``       stable-baselines3 (``train``)
``tqc``         ``sb3_contrib.TQC``             sb3-contrib (``contrib``)
``sbx_sac``     ``sbx.SAC``                     sbx-rl, JAX (``sbx``)
``sbx_ppo``     ``sbx.PPO``                     sbx-rl, JAX (``sbx``)
``sbx_tqc``     ``sbx.TQC``                     sbx-rl, JAX (``sbx``)
``sac_lag``     ``agents.lagrangian.SACLag...`` stable-baselines3 (``train``); no filter: the
                                                constrained-RL baseline (cost from ``info``)
``ppo_lag``     ``agents.ppo_lagrangian.PPOL..`` the same for PPO (OmniSafe's PPOLag)
==============  ==============================  =================================================

One more algorithm is one line: ``ALGOS["name"] = "package.module:Class"``.

``load_model(path)`` takes:

* a run of ``scripts.train`` (its directory or ``model.zip``; ``config.json`` beside it names the
  algorithm and the environment);
* a model saved by rl-zoo3 (``logs/<algo>/<env>_<n>/`` or the ``.zip`` in it): the algorithm comes
  from the run's ``<env>/args.yml`` (or ``algo=``), the environment from its env id and
  ``env_kwargs`` when it is one of ours (else pass ``EnvConfig`` to evaluation yourself);
* any SB3-family ``.zip`` with ``algo=``.

When the run saved observation statistics (SB3's ``VecNormalize.save``: ``vecnormalize.pkl``
beside ``model.zip``, or in rl-zoo3's ``<env>/`` folder), the returned model normalises each
observation with them before ``predict`` (observations only, the statistics frozen).
"""

from __future__ import annotations

import importlib
import json
import pickle
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm

__all__ = [
    "ALGOS",
    "EXTRAS",
    "NormalizedModel",
    "algo_available",
    "algo_class",
    "available_algos",
    "load_model",
]

#: name -> ``"module:Class"``, imported on first use.
ALGOS: dict[str, str] = {
    "sac": "stable_baselines3:SAC",
    "ppo": "stable_baselines3:PPO",
    "td3": "stable_baselines3:TD3",
    "tqc": "sb3_contrib:TQC",
    "sbx_sac": "sbx:SAC",
    "sbx_ppo": "sbx:PPO",
    "sbx_tqc": "sbx:TQC",
    # the constrained-RL baseline (issue 16): SAC with a cost critic and a Lagrange multiplier
    "sac_lag": "agents.lagrangian:SACLagrangian",
    "ppo_lag": "agents.ppo_lagrangian:PPOLagrangian",
}

#: top-level package -> the pip extra of this project that installs it.
EXTRAS = {"stable_baselines3": "train", "sb3_contrib": "contrib", "sbx": "sbx", "agents": "train"}

VECNORMALIZE_FILE = "vecnormalize.pkl"

# What rl-zoo3's enjoy passes when it loads a model only to act: the schedules pickled with the
# model may not load on another Python version, and acting never needs them.
_ACT_ONLY_OBJECTS = {
    "learning_rate": 0.0,
    "lr_schedule": lambda _: 0.0,
    "clip_range": lambda _: 0.0,
}


def _unknown(algo: Any) -> ValueError:
    return ValueError(f"unknown algo {algo!r}; choose one of {sorted(ALGOS)}")


def algo_class(algo: str) -> type[BaseAlgorithm]:
    """The class of ``algo`` (a key of :data:`ALGOS`); ``ImportError`` names the extra to install
    when its package is missing."""
    if algo not in ALGOS:
        raise _unknown(algo)
    module, _, name = ALGOS[algo].partition(":")
    try:
        return getattr(importlib.import_module(module), name)
    except ImportError as exc:
        top = module.split(".")[0]
        extra = EXTRAS.get(top)
        hint = f'pip install -e ".[{extra}]"' if extra else f"install {top}"
        raise ImportError(f"algo {algo!r} needs {top}, which is not installed: {hint}") from exc


#: the former private name (agents.training imported it from here)
_algo_class = algo_class


def algo_available(algo: str) -> bool:
    """Whether ``algo``'s package can be imported here (without importing it)."""
    if algo not in ALGOS:
        raise _unknown(algo)
    import importlib.util

    top = ALGOS[algo].partition(":")[0].split(".")[0]
    return importlib.util.find_spec(top) is not None


def available_algos() -> list[str]:
    """The names of :data:`ALGOS` whose package is installed."""
    return [a for a in ALGOS if algo_available(a)]


class NormalizedModel:
    """A model whose ``predict`` first normalises the observation with frozen ``VecNormalize``
    statistics (``obs_rms``, ``clip_obs``, ``epsilon``); every other attribute is the model's.

    Args:
        model: an SB3-family model.
        vec_normalize: a ``VecNormalize`` (its venv may be None); it is set to ``training=False``.
    """

    def __init__(self, model: Any, vec_normalize: Any) -> None:
        vec_normalize.training = False
        self.model = model
        self.vec_normalize = vec_normalize

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = False):
        obs = self.vec_normalize.normalize_obs(observation)
        return self.model.predict(
            obs, state=state, episode_start=episode_start, deterministic=deterministic
        )

    def __getattr__(self, name: str):
        return getattr(self.__dict__["model"], name)

    def __repr__(self) -> str:
        return f"NormalizedModel({type(self.model).__name__})"


def _load_vec_normalize(path: Path) -> Any:
    # VecNormalize.load(path, venv) needs an env only to attach it; acting needs the statistics
    with open(path, "rb") as f:
        vec_normalize = pickle.load(f)
    from stable_baselines3.common.vec_env import VecNormalize

    if not isinstance(vec_normalize, VecNormalize):
        raise ValueError(f"{path} holds a {type(vec_normalize).__name__}, not a VecNormalize")
    return vec_normalize


def _zoo_params_dir(zip_path: Path) -> Path | None:
    """rl-zoo3's ``<env>/`` folder (``args.yml``, ``config.yml``, ``vecnormalize.pkl``) of a
    model saved in ``logs/<algo>/<env>_<n>/``, or None."""
    run_dir = zip_path.parent
    candidates = [run_dir / zip_path.stem, run_dir / run_dir.name.rpartition("_")[0]]
    candidates += sorted(p.parent for p in run_dir.glob("*/args.yml"))
    for c in candidates:
        if (c / "args.yml").is_file():
            return c
    return None


def _find_zip(path: Path) -> Path:
    if not path.exists():
        raise FileNotFoundError(f"no model at {path}")
    if path.is_file():
        if path.suffix != ".zip":
            raise ValueError(f"{path} is not a model .zip or a run directory")
        return path
    if (path / "model.zip").is_file():
        return path / "model.zip"
    # an rl-zoo3 run directory: <env>.zip beside the <env>/ folder of its arguments
    for args_yml in sorted(path.glob("*/args.yml")):
        z = path / f"{args_yml.parent.name}.zip"
        if z.is_file():
            return z
    raise FileNotFoundError(
        f"no model in {path}: expected model.zip (scripts.train) or <env>.zip beside "
        "<env>/args.yml (rl-zoo3)"
    )


def _zoo_run_config(params_dir: Path) -> dict[str, Any]:
    import yaml

    from agents.safe_rl import env_config_for_id

    args = yaml.load((params_dir / "args.yml").read_text(), Loader=yaml.UnsafeLoader)
    args = dict(args) if args is not None else {}
    env_id, env_kwargs = args.get("env"), dict(args.get("env_kwargs") or {})
    config = env_config_for_id(str(env_id), env_kwargs) if env_id else None
    return {
        "algo": args.get("algo"),
        "source": "rl_zoo3",
        "env_id": env_id,
        "env_kwargs": env_kwargs,
        "env": None if config is None else config.to_dict(),
        "seed": args.get("seed"),
    }


def load_model(path: str | Path, algo: str | None = None) -> tuple[Any, dict[str, Any]]:
    """Load any SB3-family model for acting: ``(model, run_config)``.

    Args:
        path: a run directory or a model ``.zip`` (of ``scripts.train`` or rl-zoo3; see the
            module docstring).
        algo: the algorithm (a key of :data:`ALGOS`); needed only when the run does not name it.

    Returns:
        The model (a :class:`NormalizedModel` when observation statistics were saved with it)
        and the run's config: ``config.json`` of ``scripts.train``; for another model a dict with
        ``"algo"``, ``"source"`` and ``"env"`` (an ``EnvConfig`` dict, or None when the model's
        environment is not one of ours).

    Raises:
        FileNotFoundError: no model at ``path``.
        ValueError: the algorithm is unknown, not given, or differs from the run's.
        ImportError: the algorithm's package is not installed (names the extra).
    """
    zip_path = _find_zip(Path(path))
    cfg_path = zip_path.with_name("config.json")
    params_dir = None
    if cfg_path.is_file():
        run_config = json.loads(cfg_path.read_text())
        run_config.setdefault("source", "scripts.train")
        stats = zip_path.with_name(VECNORMALIZE_FILE)
        custom_objects = None
    else:
        params_dir = _zoo_params_dir(zip_path)
        if params_dir is not None:
            run_config = _zoo_run_config(params_dir)
            stats = params_dir / VECNORMALIZE_FILE
        else:
            run_config = {"algo": None, "source": "zip", "env": None}
            stats = zip_path.with_name(VECNORMALIZE_FILE)
        custom_objects = _ACT_ONLY_OBJECTS
    saved = run_config.get("algo")
    if algo is not None and saved is not None and algo != saved:
        raise ValueError(f"algo {algo!r} given, but {zip_path} was trained with {saved!r}")
    name = algo or saved
    if name is None:
        raise ValueError(f"{zip_path} does not say its algorithm: pass algo (one of {list(ALGOS)})")
    run_config["algo"] = name
    model: BaseAlgorithm | NormalizedModel = algo_class(name).load(
        zip_path, device="cpu", custom_objects=custom_objects
    )
    if stats.is_file():
        model = NormalizedModel(model, _load_vec_normalize(stats))
        run_config["vecnormalize"] = str(stats)
    return model, run_config
