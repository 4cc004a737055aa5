"""Reproduce the paper's three experiments (and our counter-example and variant) as figures.

    python -m scripts.paper_experiments --out DIR [NAME ...] [--time-scale S] [--solver NAME]
                                        [--filter-config JSON]

NAME: any of guided, obstacle, passivity, no_tank, passivity_capped (default: all). Writes under
DIR, per experiment, ``NAME.png`` (the figure) and ``NAME.csv`` (one row per 2 ms control step: t,
h_pos, force_norm, distance, tip_distance, tank_energy, port_power, potential_power,
cap_discarded, ...), and ``summary.json`` (numbers, checks, configuration); prints a summary
table. ``--filter-config`` changes :class:`filters.FilterConfig` fields in every experiment run,
as in ``scripts.train`` and ``scripts.evaluate`` (e.g. ``--filter-config '{"anti_windup": false}'``:
how much a choice of ours matters). Exit status 1 if a check fails. The experiments and their
checks are defined in ``agents.paper``.
"""

from __future__ import annotations

import argparse
import sys

from agents import paper
from scripts._cli import json_dict


def build_parser() -> argparse.ArgumentParser:
    """The command's argument parser (add options here; :func:`main` reads them)."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("names", nargs="*", metavar="NAME", help=f"any of {list(paper.EXPERIMENTS)}")
    ap.add_argument("--out", required=True, help="output directory (created)")
    ap.add_argument(
        "--time-scale",
        type=float,
        default=1.0,
        help="compress every scheduled time by this factor in (0, 1] (quick runs)",
    )
    ap.add_argument("--solver", default=None, help="QP solver (default: the filter's)")
    ap.add_argument(
        "--filter-config",
        type=json_dict,
        default={},
        metavar="JSON",
        help="FilterConfig fields changed in every run, e.g. '{\"anti_windup\": false}'",
    )
    ap.add_argument(
        "--video",
        default=None,
        metavar="DIR",
        help="also record each run as DIR/<name>-episode-0.mp4 (real time, with a safety panel)",
    )
    return ap


def main(argv=None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    bad = [n for n in args.names if n not in paper.EXPERIMENTS]
    if bad:
        ap.error(f"unknown experiment(s) {bad}; choose from {list(paper.EXPERIMENTS)}")
    if args.video is not None:
        from scripts._gl import NO_GL_MESSAGE, select_gl

        if select_gl() is None:
            ap.error(NO_GL_MESSAGE)
    overrides = dict(args.filter_config)
    if args.solver is not None:
        overrides["solver"] = args.solver
    results = paper.run_experiments(
        args.names or None,
        args.out,
        args.time_scale,
        log=lambda m: print(m, flush=True),
        video_dir=args.video,
        **overrides,
    )
    print(paper.format_table(r.summary for r in results.values()))
    print(f"figures, CSVs and summary.json written to {args.out}")
    return 0 if all(r.summary["passed"] for r in results.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
