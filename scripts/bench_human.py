"""The filter's step time against the number of the person's capsules (issue 17, ask 6).

    python -m scripts.bench_human [--states 1500] [--rounds 5] [--out FILE.json]

Pinned to one core. Records ``--states`` states of the ``human_collab`` scenario (seed 0, the
filtered environment under random actions, the person guiding the tool and reaching past the
robot), then replays them through :class:`filters.SafetyFilter` with the record's person cut to
its first ``m`` capsules (``envs.person.CAPSULES``' order: torso, head, right upper arm,
forearm, hand, left upper arm, forearm, hand), m = 0, 2, 4, 8 (the whole body) and 16 (the
body twice, the second copy 0.3 m to the side: a second person), each with the human rows
alone and with SSM and PFL on too. The variants take turns every 250 states, ``--rounds``
times over (so the machine's load hits all alike). Prints, per variant, the median step, its
ratio to the 0-capsule step of the same run, and the mean number of pairs within the cut-off
(the rows per family); the JSON adds p99 and the machine (scripts.benchmark's record).

Timings on a shared machine are noisy: compare the ratios within one run.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
import warnings
from typing import Any

import numpy as np

from scripts.benchmark import _pin_one_core, _stats, machine

_pc = time.perf_counter
BLOCK = 250
SIZES = (0, 2, 4, 8, 16)
OPTIONS: dict[str, dict[str, Any]] = {"rows": {}, "rows+ssm+pfl": {"ssm": True, "pfl": True}}


def record(n_states: int, seed: int = 0) -> tuple[list, np.ndarray, Any]:
    """``(states, q_nominal, config)`` of the filtered ``human_collab`` under random actions."""
    import gymnasium as gym

    import envs  # noqa: F401 - registers the id
    from filters import FilterConfig, TankCBFSafetyFilter

    base = gym.make("CollabUR10e-v0", scenario="human_collab")
    u = base.unwrapped
    cfg = FilterConfig(dt=u.dt, qd_max=tuple(u.qd_max))
    env = TankCBFSafetyFilter(base, cfg)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    states, noms = [], []
    while len(states) < n_states:
        a = env.action_space.sample()
        states.append(u.robot_state().copy())
        noms.append(np.asarray(a, dtype=float) * u.qd_max)
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    env.close()
    return states, np.array(noms), cfg


def with_capsules(s, m: int):
    """The record with the first ``m`` of the person's capsules (16: the body and a copy of it
    0.3 m to the side along y)."""
    fields = ("human_capsules", "human_radii", "human_capsule_vel", "human_regions")
    if m > s.human_capsules.shape[0]:
        shift = np.zeros((1, 1, 3))
        shift[..., 1] = 0.3
        two = {
            "human_capsules": np.concatenate([s.human_capsules, s.human_capsules + shift]),
            "human_guiding": np.concatenate([s.human_guiding, np.zeros_like(s.human_guiding)]),
        }
        for f in fields[1:]:
            two[f] = np.concatenate([getattr(s, f)] * 2)
        return dataclasses.replace(s, **two)
    cut = {f: np.ascontiguousarray(getattr(s, f)[:m]) for f in (*fields, "human_guiding")}
    return dataclasses.replace(s, **cut)


def run(n_states: int, rounds: int) -> dict[str, Any]:
    from filters import SafetyFilter
    from filters._kernels import O_N_PAIRS

    states, noms, cfg = record(n_states)
    variants = {f"{m} capsules, {opt}": (m, kw) for opt, kw in OPTIONS.items() for m in SIZES}
    recs = {name: [with_capsules(s, m) for s in states] for name, (m, _) in variants.items()}
    filt = {name: SafetyFilter(cfg.replace(**kw)) for name, (_, kw) in variants.items()}
    times: dict[str, list[float]] = {name: [] for name in variants}
    pairs: dict[str, list[float]] = {name: [] for name in variants}
    for r in range(rounds):
        for f in filt.values():
            f.reset()
        for k in range(0, n_states, BLOCK):
            for name, f in filt.items():
                rec = recs[name]
                for i in range(k, min(k + BLOCK, n_states)):
                    t0 = _pc()
                    f.step(rec[i], noms[i])
                    times[name].append(_pc() - t0)
                    if r == 0:  # the pairs within the cut-off (the build kernel's count)
                        pairs[name].append(f._fp[O_N_PAIRS])
        print(f"round {r + 1}/{rounds}", file=sys.stderr, flush=True)
    out: dict[str, Any] = {}
    for opt in OPTIONS:
        base = float(np.median(times[f"0 capsules, {opt}"]))
        for m in SIZES:
            name = f"{m} capsules, {opt}"
            st = _stats(times[name])
            out[name] = {
                "capsules": m,
                "options": opt,
                **st,
                "ratio_to_0": st["median_us"] / (base * 1e6),
                "mean_pairs": float(np.mean(pairs[name])),
                "max_pairs": float(np.max(pairs[name])),
                "fallbacks": int(filt[name].n_qp_failures),
            }
    return out


def table(res: dict[str, Any]) -> str:
    lines = [
        "| capsules | rows | median step [us] | ratio to 0 capsules | pairs in the cut-off "
        "(mean / max) | fallbacks |",
        "|---|---|---|---|---|---|",
    ]
    for v in res.values():
        lines.append(
            f"| {v['capsules']} | {v['options']} | {v['median_us']:.1f} | {v['ratio_to_0']:.2f} "
            f"| {v['mean_pairs']:.1f} / {v['max_pairs']:.0f} | {v['fallbacks']} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--states", type=int, default=1500)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--out", default=None, help="write the results as JSON here")
    args = ap.parse_args(argv)
    _pin_one_core()
    warnings.simplefilter("ignore")
    info = machine()
    res = run(args.states, args.rounds)
    info["load_average_end"] = machine()["load_average"]
    print(table(res))
    load = f"{info['load_average']} -> {info['load_average_end']}"
    print(f"\n(commit {info['git_commit']}, load {load})")
    if args.out:
        with open(args.out, "w") as fh:
            json.dump({"machine": info, "results": res}, fh, indent=1)
    return res


if __name__ == "__main__":
    main()
