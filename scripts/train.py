"""Train an SB3 agent on CollabUR10e-v0, with the tank-plus-CBF safety filter (default) or without.

Examples::

    python -m scripts.train --algo sac --timesteps 100000 --seed 0 --out runs/sac_filter_s0
    python -m scripts.train --algo sac --timesteps 100000 --seed 0 --no-filter \\
        --out runs/sac_nofilter_s0
    tensorboard --logdir runs/          # rollout/*, train/* and the safety/* figures

The run directory gets ``model.zip``, ``config.json`` (how to rebuild the env; read by
``scripts.evaluate``), ``training_safety.json``, ``tb/`` and ``monitor/``.
"""

from __future__ import annotations

import argparse
import shlex
import sys

from agents.env_factory import RL_FILTER_CONFIG, EnvConfig
from agents.training import ALGOS, train
from scripts._cli import json_dict


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m scripts.train",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--algo", choices=ALGOS, default="sac")
    p.add_argument(
        "--timesteps",
        type=int,
        default=100_000,
        help="policy steps (each is --action-repeat filter/physics steps)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--scenario", default="default")
    p.add_argument("--no-filter", action="store_true", help="train without the safety filter")
    p.add_argument(
        "--filter-config",
        type=json_dict,
        default={},
        help="the filter's settings as JSON, merged over agents.RL_FILTER_CONFIG: "
        "FilterConfig fields or wrapper keywords, e.g. '{\"D_min\": 0.3}'",
    )
    p.add_argument(
        "--action-repeat",
        type=int,
        default=10,
        help="500 Hz steps per policy step (10: the policy at 50 Hz)",
    )
    p.add_argument(
        "--env-kwargs", type=json_dict, default={}, help="more gym.make keyword arguments as JSON"
    )
    p.add_argument("--n-envs", type=int, default=1, help="parallel envs (SubprocVecEnv if > 1)")
    p.add_argument(
        "--hyperparams",
        type=json_dict,
        default={},
        help="SB3 constructor arguments as JSON, e.g. '{\"batch_size\": 128}'",
    )
    p.add_argument(
        "--out", default=None, help="run directory (default runs/<algo>_<filter>_s<seed>)"
    )
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--no-progress-bar", action="store_true")
    p.add_argument("--no-tensorboard", action="store_true")
    p.add_argument("--verbose", type=int, default=0)
    return p


def main(argv: list[str] | None = None) -> dict:
    args = build_parser().parse_args(argv)
    env_config = EnvConfig(
        scenario=args.scenario,
        use_filter=not args.no_filter,
        filter_config={**RL_FILTER_CONFIG, **args.filter_config},
        action_repeat=args.action_repeat,
        env_kwargs=args.env_kwargs,
    )
    out = args.out or f"runs/{args.algo}_{'nofilter' if args.no_filter else 'filter'}_s{args.seed}"
    argv_list = sys.argv[1:] if argv is None else argv
    _, run_config = train(
        args.algo,
        args.timesteps,
        out,
        seed=args.seed,
        env_config=env_config,
        n_envs=args.n_envs,
        hyperparams=args.hyperparams,
        progress_bar=not args.no_progress_bar,
        tensorboard=not args.no_tensorboard,
        torch_threads=args.threads,
        verbose=args.verbose,
        command="python -m scripts.train " + shlex.join(argv_list),
    )
    s = run_config["training_safety"]
    print(
        f"saved {out}/model.zip after {run_config['timesteps_done']} steps "
        f"({run_config['wall_time_s']} s); training: {s['episodes']} episodes, "
        f"{s['violation_steps_total']} violation steps (500 Hz), "
        f"{s['episodes_with_violation']} episodes with a violation"
    )
    return run_config


if __name__ == "__main__":
    main()
