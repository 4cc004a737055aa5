"""Evaluate a trained model or a scripted policy on CollabUR10e-v0, with and without the filter.

Examples::

    python -m scripts.evaluate --model runs/sac_filter_s0 --episodes 50 --out runs/eval/sac_filter
    python -m scripts.evaluate --model runs/sac_nofilter_s0 --filter both --out runs/eval/nof
    python -m scripts.evaluate --policy goal_p --filter both --episodes 20 --out runs/eval/goal_p

A model is rebuilt with the environment of its ``config.json`` (scenario, action repeat, filter
config); ``--filter`` chooses filter on, off or both (default: as trained for a model, on for a
scripted policy). Episode ``i`` is reset with ``--seed + i``, the same seeds for every run.

``--training-curves RUN [RUN ...]`` plots the training curves of runs instead
(``eval_training.png``: cumulative violation steps, episode return and length).

Writes under ``--out``: ``summary.json`` (one summary per run), ``episodes.csv`` (one row per run
and episode, column ``run``) and one plot per run, ``eval_<run>.png``; prints a table.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from agents.env_factory import EnvConfig, git_state, make_env
from agents.evaluation import evaluate, format_table, plot_run, summarize, write_csv
from agents.policies import list_policies, make_policy
from scripts._cli import json_dict


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m scripts.evaluate",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument(
        "--training-curves",
        nargs="+",
        metavar="RUN",
        help="instead: plot the training curves of these run directories "
        "(violations, return, length) into --out/eval_training.png",
    )
    src.add_argument("--model", help="a run directory of scripts.train or its model.zip")
    src.add_argument("--policy", choices=list_policies(), help="a scripted policy")
    p.add_argument(
        "--filter",
        choices=("on", "off", "both"),
        default=None,
        help="evaluate with the filter, without, or both (default: as trained / on)",
    )
    p.add_argument("--no-filter", action="store_true", help="same as --filter off")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--seed", type=int, default=1000, help="episode i is reset with seed + i")
    p.add_argument("--scenario", default=None, help="override the scenario")
    p.add_argument("--action-repeat", type=int, default=None, help="override the action repeat")
    p.add_argument(
        "--filter-config",
        type=json_dict,
        default=None,
        help="the filter's settings as JSON, merged over the run's (a model's "
        "config.json, else agents.RL_FILTER_CONFIG)",
    )
    p.add_argument("--max-steps", type=int, default=None, help="cap on policy steps per episode")
    p.add_argument("--stochastic", action="store_true", help="sample actions (default: mode)")
    p.add_argument("--out", default=None, help="output directory (default runs/eval/<name>)")
    p.add_argument("--no-plot", action="store_true")
    return p


def main(argv: list[str] | None = None) -> dict:
    args = build_parser().parse_args(argv)
    if args.training_curves:
        from agents.evaluation import plot_training

        out = Path(args.out or "runs/eval")
        png = plot_training(
            out / "eval_training.png", {Path(r).name: r for r in args.training_curves}
        )
        print(f"wrote {png}")
        return {"training_curves": [str(r) for r in args.training_curves]}
    if args.episodes < 1:
        raise SystemExit(f"--episodes must be >= 1, got {args.episodes}")
    if args.model:
        from agents.training import load_model

        policy, run_config = load_model(args.model)
        base = EnvConfig.from_dict(run_config["env"])
        name = Path(args.model).stem if args.model.endswith(".zip") else Path(args.model).name
        source = {
            "model": str(args.model),
            "algo": run_config["algo"],
            "trained_with_filter": base.use_filter,
        }
    else:
        base = EnvConfig()
        name = args.policy
        policy = None
        source = {"policy": args.policy}
    mode = "off" if args.no_filter else (args.filter or ("on" if base.use_filter else "off"))
    overrides = {}
    if args.scenario is not None:
        overrides["scenario"] = args.scenario
    if args.action_repeat is not None:
        overrides["action_repeat"] = args.action_repeat
    if args.filter_config is not None:
        overrides["filter_config"] = {**base.filter_config, **args.filter_config}
    base = base.replace(**overrides)
    out = Path(args.out or f"runs/eval/{name}")
    out.mkdir(parents=True, exist_ok=True)

    runs = {"on": ["filter_on"], "off": ["filter_off"], "both": ["filter_on", "filter_off"]}[mode]
    summaries, all_rows, result = {}, [], {}
    for label in runs:
        config = base.replace(use_filter=label == "filter_on")
        env = make_env(config, monitor=False)
        try:
            pol = (
                policy if policy is not None else make_policy(args.policy, env=env, seed=args.seed)
            )
            records, traces = evaluate(
                pol,
                env,
                args.episodes,
                seed=args.seed,
                deterministic=not args.stochastic,
                max_steps=args.max_steps,
            )
            safety_distance = float(getattr(env.unwrapped, "safety_distance", 0.25))
        finally:
            env.close()
        summary = summarize(records)
        summaries[label] = summary
        result[label] = {"env": config.to_dict(), "summary": summary}
        all_rows.extend({"run": label, **r} for r in records)
        if not args.no_plot:
            tank_floor = float(config.filter_config.get("eps", 0.1))
            plot_run(
                out / f"eval_{label}.png",
                records,
                traces,
                title=f"{name}, {label.replace('_', ' ')}",
                safety_distance=safety_distance,
                tank_floor=tank_floor,
            )

    report = {
        "source": source,
        "episodes": args.episodes,
        "seed": args.seed,
        "deterministic": not args.stochastic,
        "git": git_state(),
        "runs": result,
    }
    (out / "summary.json").write_text(json.dumps(report, indent=2) + "\n")
    write_csv(out / "episodes.csv", all_rows)
    print(f"{name}: {args.episodes} episodes, seeds {args.seed}..{args.seed + args.episodes - 1}")
    print(format_table(summaries))
    print(
        f"wrote {out}/summary.json, {out}/episodes.csv"
        + ("" if args.no_plot else f", {', '.join(f'eval_{r}.png' for r in runs)}")
    )
    return report


if __name__ == "__main__":
    main()
