"""The filter step of two source trees side by side, on the same recorded states (issue 12).

    python -m scripts.bench_compare --ref DIR [--rounds 4] [--reps 3] [--solver NAME]
    python -m scripts.bench_compare --ref DIR --env [--rounds 4] [--env-steps 2000]

``DIR`` is another checkout's root (e.g. ``git archive main | tar -x -C DIR``). Records the
states of :mod:`agents.recording` once (400 per scenario, this tree's environment), then
replays them through each tree's :class:`filters.SafetyFilter` in its own process, the trees
alternating ``--rounds`` times (one core, ``--reps`` passes per process): the median step of
each process, the ratio per round, and the largest difference of the commands.

With ``--env``, instead: each tree's ``scripts.benchmark.env_throughput`` (random actions, 5
interleaved blocks of ``--env-steps`` of each of its variants: a bare ``mj_step``, the raw and
the filtered ``CollabUR10e-v0``, PIQP's and four vectorised ones) in a process of its own, pinned
to one core, the trees alternating ``--rounds`` times: the filtered (DAQP) / raw step-time ratio
of each round, and the medians.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import subprocess
import sys
import tempfile
import time
import warnings

import numpy as np


def _record(path: str) -> None:
    from agents.recording import SCENARIOS, record

    recs = [record(name, 400) for name in SCENARIOS]
    with open(path, "wb") as fh:
        pickle.dump([(r.config, r.states, r.q_nominal) for r in recs], fh)


def _replay(tree: str, rec_path: str, out_path: str, reps: int, solver: str | None) -> None:
    """In a fresh process whose ``sys.path`` starts with ``tree``."""
    os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    sys.path.insert(0, tree)
    import filters
    from filters import SafetyFilter

    assert filters.__file__.startswith(tree), filters.__file__

    with open(rec_path, "rb") as fh:
        recs = pickle.load(fh)
    steps, cmds = [], []
    warnings.simplefilter("ignore")
    for cfg, states, q_noms in recs:
        f = SafetyFilter(cfg if solver is None else cfg.replace(solver=solver))
        for rep in range(reps):
            f.reset()
            for s, q_nom in zip(states, q_noms, strict=True):
                t0 = time.perf_counter()
                u = f.step(s, q_nom)
                steps.append(time.perf_counter() - t0)
                if rep == 0:
                    cmds.append(u)
    with open(out_path, "wb") as fh:
        pickle.dump((np.median(steps) * 1e6, np.array(cmds)), fh)


_ENV_CODE = """
import json, os
os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
from scripts.benchmark import env_throughput
r = env_throughput(%d, 5)
print("RESULT", json.dumps([r["raw_env"]["us_per_step"], r["filtered_env"]["us_per_step"]]))
"""


def _env_rounds(trees: dict[str, str], rounds: int, steps: int) -> None:
    """The filtered / raw environment ratio of each tree, the trees alternating (``--env``)."""
    ratios: dict[str, list[float]] = {k: [] for k in trees}
    for _ in range(rounds):
        for name, tree in trees.items():
            env = dict(os.environ, PYTHONPATH=tree)
            cmd = [sys.executable, "-c", _ENV_CODE % steps]
            out = subprocess.run(cmd, check=True, cwd=tree, env=env, capture_output=True, text=True)
            line = next(ln for ln in out.stdout.splitlines() if ln.startswith("RESULT"))
            raw, filtered = json.loads(line.split(" ", 1)[1])
            ratios[name].append(filtered / raw)
            print(f"{name}: raw {raw:.1f} us, filtered {filtered:.1f} us", flush=True)
    for name, r in ratios.items():
        print(f"{name}: filtered / raw per round {np.round(r, 3).tolist()}, median "
              f"{np.median(r):.3f}")  # fmt: skip
    print(f"this / ref, medians: {np.median(ratios['this']) / np.median(ratios['ref']):.3f}")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ref", required=True)
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--solver", default=None)
    ap.add_argument("--env", action="store_true", help="the filtered / raw environment ratio")
    ap.add_argument("--env-steps", type=int, default=2000)
    ap.add_argument("--replay", nargs=3, help=argparse.SUPPRESS)  # TREE REC OUT (internal)
    args = ap.parse_args(argv)
    if args.replay:
        return _replay(*args.replay, args.reps, args.solver)
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    trees = {"ref": os.path.abspath(args.ref), "this": here}
    if args.env:
        return _env_rounds(trees, args.rounds, args.env_steps)
    tmp = tempfile.mkdtemp()
    rec = os.path.join(tmp, "rec.pkl")
    _record(rec)
    med: dict[str, list[float]] = {k: [] for k in trees}
    cmds = {}
    for i in range(args.rounds):
        for name, tree in trees.items():
            out = os.path.join(tmp, f"{name}_{i}.pkl")
            cmd = [sys.executable, "-m", "scripts.bench_compare", "--ref", tree, "--reps"]
            cmd += [str(args.reps), "--replay", tree, rec, out]
            cmd += [] if args.solver is None else ["--solver", args.solver]
            env = dict(os.environ, PYTHONPATH=tree)
            subprocess.run(cmd, check=True, cwd=here, env=env)  # this script, the tree's filters
            with open(out, "rb") as fh:
                m, cmds[name] = pickle.load(fh)
            med[name].append(m)
    ratio = np.array(med["this"]) / np.array(med["ref"])
    for name in trees:
        print(f"{name}: step median per round [us] {np.round(med[name], 2).tolist()}")
    print(f"this / ref per round {np.round(ratio, 3).tolist()}, median {np.median(ratio):.3f}")
    d = np.abs(cmds["this"] - cmds["ref"])
    same = int((d == 0).all(axis=1).sum())
    print(f"largest |q_dot_safe difference| {d.max():.3g} rad/s, {same}/{len(d)} bit for bit")


if __name__ == "__main__":
    main()
