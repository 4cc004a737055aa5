"""Run a sweep of training runs on Ray Tune: a grid of settings and seeds, each trial trained and
then evaluated, with the aggregate over seeds (mean and 95% CI) at the end.

Examples::

    python -m scripts.sweep sweep.yaml --out runs/sweep_sac          # a local Ray, 1 CPU a trial
    python -m scripts.sweep sweep.yaml --out runs/sweep_sac --resume # after Ctrl+C or a crash
    python -m scripts.sweep sweep.yaml --out /shared/sweep --address auto   # a running cluster

The config's schema: README, section "Sweeps" (and ``agents.sweep``). Under ``--out``:
``summary.json``, ``summary.md``, ``curves.png``, ``trials/<name>/`` (the run directories, the
curves, the results and errors) and ``tune/`` (Tune's state for ``--resume``).

A bad config or argument prints one line on stderr and exits with 2; an interrupted sweep exits
with 130 after saying how to continue it, a sweep with failed trials with 1.
"""

from __future__ import annotations

import argparse
import sys

from scripts.train import OneLineParser


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(
        prog="python -m scripts.sweep",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        allow_abbrev=False,
    )
    p.add_argument("config", help="the sweep's YAML config")
    p.add_argument("--out", required=True, help="the sweep directory")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the sweep in --out: finished trials are kept, unfinished ones continue "
        "from their last checkpoint",
    )
    p.add_argument(
        "--retry-failed", action="store_true", help="with --resume: run failed trials again"
    )
    p.add_argument(
        "--address",
        default=None,
        help="a running Ray cluster ('auto', or host:port of its head); default: a local Ray "
        "with this machine's CPUs",
    )
    p.add_argument("--cpus-per-trial", type=float, default=1.0, help="CPUs per trial (1)")
    p.add_argument("--verbose", type=int, default=1, choices=(0, 1, 2), help="Tune's output")
    return p


def main(argv: list[str] | None = None) -> dict:
    parser = build_parser()
    args = parser.parse_args(argv)
    from agents.sweep import SweepConfigError, run_sweep

    try:
        summary, trials = run_sweep(
            args.config,
            args.out,
            resume=args.resume,
            address=args.address,
            cpus_per_trial=args.cpus_per_trial,
            retry_failed=args.retry_failed,
            verbose=args.verbose,
        )
    except SweepConfigError as exc:
        parser.error(str(exc))
    done = sum(t["metrics"] is not None for t in trials)
    failed = [t for t in trials if t["error"] is not None]
    unfinished = len(trials) - done - len(failed)
    print(
        f"{done} of {len(trials)} trials finished, {len(failed)} failed; "
        f"wrote {args.out}/summary.json, summary.md, curves.png"
    )
    for t in failed:
        print(f"failed: {t['name']}: {t['error'].strip().splitlines()[-1]}", file=sys.stderr)
    if unfinished:
        parser.exit(
            130,
            f"{unfinished} trials unfinished; continue with: python -m scripts.sweep "
            f"{args.config} --out {args.out} --resume\n",
        )
    if failed:
        parser.exit(1)
    return summary


if __name__ == "__main__":
    main()
