"""Benchmarks of the safety filter and the environment (issue 5; DESIGN.md section 7).

    python -m scripts.benchmark [--out FILE.json] [--steps 1500] [--profile] [--quick]

Pinned to one core. Prints three tables and writes them as JSON with the machine (CPU model,
cores, load average, library versions, git commit):

1. **Filter step on recorded problems.** States recorded from scripted runs of four scenarios
   (free motion: ``default`` scene with the goal P-controller; obstacle pass, human interaction
   and tank at the floor: the paper's experiments ``obstacle``, ``guided``, ``passivity``), replayed
   through :class:`filters.SafetyFilter` once per solver, the solvers taking turns every 250
   states (so the machine's load hits all alike): median and p99 of a whole ``step`` and of its
   solve. Then every
   recorded QP solved alone by every backend (own APIs cold and warm, qpsolvers one-shot): time,
   the largest ``|q_dot - q_dot_ref|`` against a reference (Clarabel at tight tolerance, quadprog
   where Clarabel fails) and the largest row/bound violation. A backend *agrees* when it solves
   every problem, within 1e-6 of the reference and of every row.
2. **Environment throughput**, random actions, in one run (blocks interleaved): ``mj_step`` alone,
   the raw env (``gym.make``), the filtered env (``TankCBFSafetyFilter``, default config, full
   ``info``), their ratio, the filtered env with PIQP, 4 filtered copies in a ``SyncVectorEnv``.
3. **Scaling**: filter step against the number of obstacle rows (the TCP only, every link, two
   obstacles = every link twice).
4. Primitives the fast path chose between (np.clip vs np.minimum, DAQP one-shot vs Model).
5. With ``--profile``: cProfile of the raw and the filtered env, the functions with most own time.

Timings on a shared machine are noisy: compare figures of one run (ratios), not across runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import subprocess
import sys
import time
import warnings
from importlib import metadata
from typing import Any

import numpy as np

from agents.recording import SCENARIOS, Recording, record  # shared with the tests

#: Solvers compared; the own-API backends are those of filters.solvers.
QPSOLVERS = ("piqp", "daqp", "quadprog", "proxqp", "osqp", "clarabel")
OWN_API = ("daqp", "daqp-soft", "piqp", "proxqp")
TOL = 1e-6

_pc = time.perf_counter


# ------------------------------------------------------------------------------------------
# machine
# ------------------------------------------------------------------------------------------
def machine() -> dict[str, Any]:
    cpu = platform.processor() or "?"
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    versions = {}
    for pkg in (
        "numpy",
        "scipy",
        "mujoco",
        "gymnasium",
        "qpsolvers",
        "piqp",
        "daqp",
        "quadprog",
        "proxsuite",
        "osqp",
        "clarabel",
    ):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = None
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=False
        ).stdout.strip()
    except OSError:
        commit = ""
    return {
        "cpu": cpu,
        "logical_cpus": os.cpu_count(),
        "pinned_to": sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "versions": versions,
        "git_commit": commit,
    }


def _pin_one_core() -> None:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})


def _stats(t: list[float] | np.ndarray, block: int = 250) -> dict[str, float]:
    """Median, p99 and mean [us]; ``p99_quiet_us``: the smallest p99 of consecutive runs of
    ``block`` samples (the least disturbed stretch: on a shared machine the overall p99 is the
    scheduler's, a few ms whenever another process takes the core)."""
    a = np.asarray(t) * 1e6
    chunks = [a[i : i + block] for i in range(0, a.size - block + 1, block)] or [a]
    return {
        "median_us": float(np.median(a)),
        "p99_us": float(np.percentile(a, 99)),
        "p99_quiet_us": float(min(np.percentile(c, 99) for c in chunks)),
        "mean_us": float(a.mean()),
    }


# ------------------------------------------------------------------------------------------
# 1a. whole filter step, replayed
# ------------------------------------------------------------------------------------------
BLOCK = 250  # states per timing block: solvers take turns block by block


def _blocks(n: int) -> list[slice]:
    return [slice(i, min(i + BLOCK, n)) for i in range(0, n, BLOCK)]


def replay_filters(recs: list[Recording], solvers: list[str]) -> dict[str, dict[str, Any]]:
    """Each solver's filter replays every recording in order; the solvers take turns every
    :data:`BLOCK` states (so slow drifts of the machine's load hit all of them alike, while each
    runs with its own data in cache, as it would in use)."""
    from filters import SafetyFilter

    out = {s: {"step": [], "solve": [], "fallbacks": 0, "commands": []} for s in solvers}
    for rec in recs:
        filters_ = {s: SafetyFilter(rec.config.replace(solver=s)) for s in solvers}
        for blk in _blocks(len(rec.states)):
            states, q_noms = rec.states[blk], rec.q_nominal[blk]
            for name, flt in filters_.items():
                o = out[name]
                step, solve, cmds = o["step"], o["solve"], o["commands"]
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    for s_k, q_nom in zip(states, q_noms, strict=True):
                        t0 = _pc()
                        u = flt.step(s_k, q_nom)
                        step.append(_pc() - t0)
                        solve.append(flt.last_solve_time_s)
                        cmds.append(u)
        for name, flt in filters_.items():
            out[name]["fallbacks"] += flt.n_qp_failures
    return out


# ------------------------------------------------------------------------------------------
# 1b. recorded QPs solved alone
# ------------------------------------------------------------------------------------------
def _reference(problems: list) -> tuple[list, dict[str, int]]:
    """quadprog (Goldfarb-Idnani, exact active set) where its answer is feasible within 1e-9 and
    agrees with Clarabel (tol 1e-9) within 1e-6; else Clarabel; None if both fail."""
    from filters.qp import check_solution
    from filters.solvers import make_backend

    clarabel = make_backend("qpsolvers:clarabel")
    quadprog = make_backend("qpsolvers:quadprog")
    ref, counts = [], {"quadprog": 0, "clarabel": 0, "none": 0, "disagree": 0}
    for prob in problems:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            xq, _ = quadprog.solve(prob)
            xc, _ = clarabel.solve(prob)
        xq = xq.copy() if check_solution(prob, xq, 1e-9)[0] == "solved" else None
        xc = xc.copy() if xc is not None else None
        if xq is not None and xc is not None and np.abs(xq - xc)[:6].max() > TOL:
            counts["disagree"] += 1
        if xq is not None:
            ref.append(xq)
            counts["quadprog"] += 1
        else:
            ref.append(xc)
            counts["clarabel" if xc is not None else "none"] += 1
    return ref, counts


def solve_alone(recs: list[Recording], variants: list[tuple[str, str, dict]]) -> dict[str, Any]:
    """``variants``: (label, backend name, make_backend kwargs); turns every BLOCK problems."""
    import qpsolvers

    from filters.qp import check_solution
    from filters.solvers import make_backend

    res = {
        label: {"solve": [], "dq": 0.0, "viol": 0.0, "failures": 0, "problems": 0}
        for label, _, _ in variants
    }
    ref_counts = {"quadprog": 0, "clarabel": 0, "none": 0, "disagree": 0}
    for rec in recs:
        probs = [qpsolvers.Problem(*p[:4], None, None, *p[4:]) for p in rec.problems]
        ref, counts = _reference(probs)
        for k, v in counts.items():
            ref_counts[k] += v
        backends = {label: make_backend(name, **kw) for label, name, kw in variants}
        nq = rec.states[0].q.shape[0]
        for blk in _blocks(len(probs)):
            for label, be in backends.items():
                r = res[label]
                answers = []
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    for prob in probs[blk]:
                        t0 = _pc()
                        x, _ = be.solve(prob)
                        r["solve"].append(_pc() - t0)
                        answers.append(None if x is None else x.copy())
                for prob, x_ref, x in zip(probs[blk], ref[blk], answers, strict=True):
                    r["problems"] += 1
                    if x is None:
                        r["failures"] += 1
                        continue
                    r["viol"] = max(r["viol"], check_solution(prob, x, TOL)[1])
                    if x_ref is not None:
                        r["dq"] = max(r["dq"], float(np.abs(x[:nq] - x_ref[:nq]).max()))
    out = {}
    for label, r in res.items():
        out[label] = {
            **_stats(r["solve"]),
            "max_dq": r["dq"],
            "max_violation": r["viol"],
            "failures": r["failures"],
            "problems": r["problems"],
            "agrees": r["failures"] == 0 and r["dq"] <= TOL and r["viol"] <= TOL,
        }
    out["_reference"] = ref_counts
    return out


# ------------------------------------------------------------------------------------------
# 2. environment throughput
# ------------------------------------------------------------------------------------------
def _episode_runner(env, actions: np.ndarray, seed: int):
    """A function timing one pass of ``actions`` through ``env`` [s per step]."""
    env.reset(seed=seed)

    def run():
        t0 = _pc()
        for a in actions:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()
        return (_pc() - t0) / len(actions)

    return run


def _vec_runner(venv, actions: np.ndarray, seed: int):
    """A function timing one pass of ``actions`` (steps, n, 6) through ``venv`` [s per env step]."""
    venv.reset(seed=seed)

    def run():
        t0 = _pc()
        for a in actions:
            venv.step(a)
        return (_pc() - t0) / actions.shape[0] / actions.shape[1]

    return run


def _mj_step_runner(steps: int):
    """A function timing ``steps`` bare ``mj_step`` of the model from the start pose [s each]."""
    import mujoco

    import envs

    model = mujoco.MjModel.from_xml_path(envs.DEFAULT_XML)
    data = mujoco.MjData(model)
    data.qpos[:] = envs.scenarios.Q_START
    mujoco.mj_forward(model, data)

    def run():
        t0 = _pc()
        for _ in range(steps):
            mujoco.mj_step(model, data)
        return (_pc() - t0) / steps

    return run


def _filtered_step_parts(filt_env, actions: np.ndarray, seed: int) -> dict[str, float]:
    """Where the filtered step goes [us]: each part timed inside the wrapper's step (wall
    clock), the methods replaced on this environment by timed ones."""
    parts: dict[str, float] = {}

    def timed(obj, name, key):
        fn = getattr(obj, name)

        def wrapper(*a, **k):
            t0 = _pc()
            r = fn(*a, **k)
            parts[key] = parts.get(key, 0.0) + _pc() - t0
            return r

        setattr(obj, name, wrapper)

    timed(filt_env.filter, "step", "filter.step")
    timed(filt_env.env, "step", "env.step (gym.make stack)")
    timed(filt_env.env.unwrapped, "robot_state", "env.robot_state()")
    timed(filt_env.filter, "evaluate", "filter.evaluate (the new state, for info)")
    filt_env.reset(seed=seed)
    t0 = _pc()
    for a in actions:
        filt_env.step(a)
    whole = (_pc() - t0) / len(actions)
    out = {k: v / len(actions) * 1e6 for k, v in parts.items()}
    out["rest of the wrapper"] = whole * 1e6 - sum(out.values())
    out["whole filtered step"] = whole * 1e6
    return out


def env_throughput(steps: int, blocks: int, seed: int = 0) -> dict[str, Any]:
    """The raw, filtered (DAQP, PIQP) and vectorised filtered environment's step and a bare
    ``mj_step``, interleaved in ``blocks`` blocks of ``steps`` steps (the medians), with the
    ratios and the parts of the filtered step."""
    import gymnasium as gym

    import envs  # noqa: F401  (registers the id)
    from filters import FilterConfig, TankCBFSafetyFilter

    def make_raw():
        return gym.make("CollabUR10e-v0", max_episode_steps=10**9)

    def make_filtered(solver=None):
        cfg = None if solver is None else FilterConfig(solver=solver)
        return TankCBFSafetyFilter(make_raw(), cfg)

    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, (steps, 6)).astype(np.float32)
    raw_env, filt_env, piqp_env = make_raw(), make_filtered(), make_filtered("piqp")
    venv = gym.vector.SyncVectorEnv([make_filtered for _ in range(4)])
    vec_actions = rng.uniform(-1, 1, (steps, 4, 6)).astype(np.float32)
    variants = {
        "mj_step": _mj_step_runner(steps),
        "raw_env": _episode_runner(raw_env, actions, seed),
        "filtered_env": _episode_runner(filt_env, actions, seed),
        "filtered_env_piqp": _episode_runner(piqp_env, actions, seed),
        "filtered_vec4": _vec_runner(venv, vec_actions, seed),
    }
    times: dict[str, list[float]] = {k: [] for k in variants}
    for _ in range(blocks):
        for k, fn in variants.items():
            times[k].append(fn())
    parts = _filtered_step_parts(filt_env, actions[: min(steps, 2000)], seed)
    for e in (raw_env, filt_env, piqp_env, venv):
        e.close()
    out: dict[str, Any] = {}
    for k, t in times.items():
        med = float(np.median(t))
        out[k] = {
            "us_per_step": med * 1e6,
            "steps_per_s": 1.0 / med,
            "blocks_us": [x * 1e6 for x in t],
        }
    raw = out["raw_env"]["us_per_step"]
    out["ratio_filtered_over_raw"] = out["filtered_env"]["us_per_step"] / raw
    out["ratio_filtered_piqp_over_raw"] = out["filtered_env_piqp"]["us_per_step"] / raw
    out["filtered_step_parts_us"] = parts
    out["default_solver"] = FilterConfig().solver
    return out


# ------------------------------------------------------------------------------------------
# 3. scaling
# ------------------------------------------------------------------------------------------
def _points_variant(s, kind: str):
    """The record with its obstacle points: ``tcp`` (row 0 only), ``links`` (as recorded),
    ``two_obstacles`` (every point twice: the second copy's rows are those of a second obstacle
    of the same radius and velocity, at a fixed offset, written relative to the first)."""
    if kind == "links":
        return s
    if kind == "tcp":
        return dataclasses.replace(
            s,
            points=s.points[:1].copy(),
            point_jacobians=s.point_jacobians[:1].copy(),
            point_radii=s.point_radii[:1].copy(),
        )
    offset = np.array([0.0, 0.6, 0.3])  # second obstacle = first + offset
    return dataclasses.replace(
        s,
        points=np.concatenate([s.points, s.points - offset]),
        point_jacobians=np.concatenate([s.point_jacobians] * 2),
        point_radii=np.concatenate([s.point_radii] * 2),
    )


def scaling(rec: Recording, solvers: list[str], n_states: int) -> dict[str, Any]:
    from filters import SafetyFilter

    out = {}
    for kind in ("tcp", "links", "two_obstacles"):
        states = [_points_variant(s, kind) for s in rec.states[:n_states]]
        res = {}
        filters_ = {s: SafetyFilter(rec.config.replace(solver=s)) for s in solvers}
        t = {s: [] for s in solvers}
        sv = {s: [] for s in solvers}
        q_noms = rec.q_nominal[:n_states]
        for blk in _blocks(len(states)):
            for name, flt in filters_.items():
                for s_k, q_nom in zip(states[blk], q_noms[blk], strict=True):
                    t0 = _pc()
                    flt.step(s_k, q_nom)
                    t[name].append(_pc() - t0)
                    sv[name].append(flt.last_solve_time_s)
        L = next(iter(filters_.values()))._assembler.layout
        for name in solvers:
            res[name] = {
                "step": _stats(t[name]),
                "solve": _stats(sv[name]),
                "fallbacks": int(filters_[name].n_qp_failures),
            }
        out[kind] = {
            "obstacle_rows": int(states[0].points.shape[0]),
            "qp_rows": L.n_rows,
            "qp_vars": L.nx,
            "solvers": res,
        }
    return out


# ------------------------------------------------------------------------------------------
# 5. where the time goes (cProfile)
# ------------------------------------------------------------------------------------------
def profile_envs(steps: int, top: int = 18) -> dict[str, Any]:
    """cProfile of the raw and the filtered env (random actions): the functions with the most
    own time, as [us per env step] under the profiler (which inflates Python calls: read the
    shares, and the unprofiled per-step time next to them)."""
    import cProfile
    import pstats

    import gymnasium as gym

    from filters import TankCBFSafetyFilter

    actions = np.random.default_rng(0).uniform(-1, 1, (steps, 6)).astype(np.float32)
    out = {}
    for label, env in (
        ("raw_env", gym.make("CollabUR10e-v0", max_episode_steps=10**9)),
        ("filtered_env", TankCBFSafetyFilter(gym.make("CollabUR10e-v0", max_episode_steps=10**9))),
    ):
        env.reset(seed=0)

        def run(env=env):
            for a in actions:
                _, _, term, trunc, _ = env.step(a)
                if term or trunc:
                    env.reset()

        run()
        t0 = _pc()
        run()
        unprofiled = (_pc() - t0) / steps * 1e6
        prof = cProfile.Profile()
        prof.enable()
        run()
        prof.disable()
        st = pstats.Stats(prof)
        total = sum(v[2] for v in st.stats.values())  # own time of everything
        rows = sorted(st.stats.items(), key=lambda kv: -kv[1][2])[:top]
        out[label] = {
            "unprofiled_us_per_step": unprofiled,
            "profiled_us_per_step": total / steps * 1e6,
            "top_own_time": [
                {
                    "function": f"{os.path.relpath(k[0]) if k[0].startswith('/') else k[0]}:"
                    f"{k[1]}({k[2]})",
                    "own_us": v[2] / steps * 1e6,
                    "cum_us": v[3] / steps * 1e6,
                    "share": v[2] / total,
                }
                for k, v in rows
            ],
        }
        env.close()
    return out


# ------------------------------------------------------------------------------------------
# 4. the small things, timed in the same run
# ------------------------------------------------------------------------------------------
def micro(rec: Recording) -> dict[str, float]:
    """Median [us] of a few primitives the fast path chose between, on a recorded QP."""
    import timeit

    import daqp

    P, q, G, h, lb, ub = rec.problems[len(rec.problems) // 2]
    n, m = P.shape[0], G.shape[0]
    out = {}
    buf = np.empty(n)

    def t(fn, number=2000):
        return min(timeit.repeat(fn, number=number, repeat=5)) / number * 1e6

    out["np.clip (n,)"] = t(lambda: np.clip(ub, -1e30, 1e30, out=buf))
    out["np.minimum (n,)"] = t(lambda: np.minimum(ub, 1e30, out=buf))
    bu = np.r_[np.minimum(ub, 1e30), h]
    bl = np.r_[np.maximum(lb, -1e30), np.full(m, -1e30)]
    out["daqp.solve (one-shot, own API)"] = t(lambda: daqp.solve(P, q, G, bu, bl), 500)
    model = daqp.Model()
    model.setup(P, q, G, bu, bl)
    out["daqp.Model.update + solve"] = t(
        lambda: (model.update(H=P, f=q, A=G, bupper=bu, blower=bl), model.solve()), 500
    )
    return out


# ------------------------------------------------------------------------------------------
# report
# ------------------------------------------------------------------------------------------
def _fmt_table(header: list[str], rows: list[list[Any]]) -> str:
    cells = [[str(c) for c in r] for r in [header] + rows]
    w = [max(len(r[i]) for r in cells) for i in range(len(header))]
    lines = ["| " + " | ".join(c.ljust(w[i]) for i, c in enumerate(r)) + " |" for r in cells]
    lines.insert(1, "|" + "|".join("-" * (x + 2) for x in w) + "|")
    return "\n".join(lines)


def _g(x: float) -> str:
    return f"{x:.1e}" if (x != 0 and (abs(x) < 1e-2 or abs(x) >= 1e4)) else f"{x:.3g}"


def report(res: dict[str, Any]) -> str:
    out = []
    m = res["machine"]
    out.append(
        f"machine: {m['cpu']}, {m['logical_cpus']} logical CPUs, pinned to "
        f"{m['pinned_to']}, load average {m['load_average']}"
    )
    out.append("versions: " + ", ".join(f"{k} {v}" for k, v in m["versions"].items()))
    f = res["filter"]
    out.append(
        f"\n1. Filter step on {f['n_states']} recorded states "
        f"({', '.join(f'{k} {v}' for k, v in f['states_per_scenario'].items())})"
    )
    rows = []
    for name, r in f["replay"].items():
        rows.append(
            [
                name,
                _g(r["step"]["median_us"]),
                _g(r["step"]["p99_us"]),
                _g(r["step"]["p99_quiet_us"]),
                _g(r["solve"]["median_us"]),
                _g(r["solve"]["p99_us"]),
                _g(r["max_du_vs_quadprog_filter"]),
                r["fallbacks"],
            ]
        )
    out.append(
        _fmt_table(
            [
                "filter solver",
                "step med [us]",
                "step p99",
                "p99 quiet",
                "solve med",
                "solve p99",
                "max |u - u_quadprog|",
                "fallbacks",
            ],
            rows,
        )
    )
    out.append(
        f"\n   Recorded QPs solved alone ({f['n_states']} problems; reference: "
        f"{f['alone']['_reference']})"
    )
    rows = []
    for label, r in f["alone"].items():
        if label.startswith("_"):
            continue
        rows.append(
            [
                label,
                _g(r["median_us"]),
                _g(r["p99_us"]),
                _g(r["p99_quiet_us"]),
                _g(r["max_dq"]),
                _g(r["max_violation"]),
                r["failures"],
                "yes" if r["agrees"] else "NO",
            ]
        )
    out.append(
        _fmt_table(
            [
                "backend",
                "solve med [us]",
                "p99",
                "p99 quiet",
                "max |dq| vs ref",
                "max row viol",
                "failures",
                "agrees",
            ],
            rows,
        )
    )
    e = res.get("env")
    if e:
        out.append(
            f"\n2. Environment throughput (one core, random actions, median of "
            f"{len(e['raw_env']['blocks_us'])} interleaved blocks)"
        )
        rows = [
            [k, _g(e[k]["us_per_step"]), f"{e[k]['steps_per_s']:.0f}"]
            for k in ("mj_step", "raw_env", "filtered_env", "filtered_env_piqp", "filtered_vec4")
        ]
        out.append(_fmt_table(["", "us/step", "steps/s"], rows))
        out.append(
            f"   filtered / raw step time: {e['ratio_filtered_over_raw']:.2f} "
            f"(default solver {e['default_solver']!r}); with PIQP: "
            f"{e['ratio_filtered_piqp_over_raw']:.2f}"
        )
        out.append(
            "   inside the filtered step (mean us): "
            + ", ".join(f"{k} {v:.1f}" for k, v in e["filtered_step_parts_us"].items())
        )
    s = res.get("scaling")
    if s:
        out.append("\n3. Scaling: filter step against the obstacle rows (obstacle-pass states)")
        rows = []
        for kind, r in s.items():
            for name, rr in r["solvers"].items():
                rows.append(
                    [
                        kind,
                        r["obstacle_rows"],
                        f"{r['qp_vars']}x{r['qp_rows']}",
                        name,
                        _g(rr["step"]["median_us"]),
                        _g(rr["step"]["p99_quiet_us"]),
                        _g(rr["solve"]["median_us"]),
                        rr["fallbacks"],
                    ]
                )
        out.append(
            _fmt_table(
                [
                    "points",
                    "obstacle rows",
                    "QP vars x rows",
                    "solver",
                    "step med [us]",
                    "step p99 quiet",
                    "solve med",
                    "fallbacks",
                ],
                rows,
            )
        )
    if res.get("profile"):
        for label, r in res["profile"].items():
            out.append(
                f"\n5. cProfile of {label}: {r['unprofiled_us_per_step']:.1f} us/step "
                f"unprofiled, {r['profiled_us_per_step']:.1f} profiled; most own time:"
            )
            out.append(
                _fmt_table(
                    ["function", "own [us/step]", "cum", "share"],
                    [
                        [
                            e["function"],
                            f"{e['own_us']:.1f}",
                            f"{e['cum_us']:.1f}",
                            f"{100 * e['share']:.0f}%",
                        ]
                        for e in r["top_own_time"]
                    ],
                )
            )
    if res.get("micro"):
        out.append(
            "\n4. Primitives (best of 5, us): "
            + "; ".join(f"{k} {v:.2f}" for k, v in res["micro"].items())
        )
    return "\n".join(out)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--out", help="write the results as JSON here")
    ap.add_argument("--steps", type=int, default=1500, help="recorded states per scenario")
    ap.add_argument("--env-steps", type=int, default=2000, help="env steps per timing block")
    ap.add_argument("--blocks", type=int, default=5, help="interleaved timing blocks (env)")
    ap.add_argument("--quick", action="store_true", help="small sizes (a smoke run)")
    ap.add_argument("--skip-env", action="store_true", help="leave out part 2")
    ap.add_argument(
        "--profile",
        action="store_true",
        help="add part 5: cProfile of the raw and the filtered env",
    )
    args = ap.parse_args(argv)
    if args.quick:
        args.steps, args.env_steps, args.blocks = 100, 200, 2
    _pin_one_core()
    import qpsolvers

    from filters import FilterConfig

    t_start = _pc()
    res: dict[str, Any] = {
        "machine": machine(),
        "command": " ".join(["python -m scripts.benchmark"] + (argv or sys.argv[1:])),
    }
    recs = []
    for name in SCENARIOS:
        print(f"recording {name} ...", file=sys.stderr, flush=True)
        recs.append(record(name, args.steps, total=args.steps if args.quick else 4500))
    n_states = sum(len(r.states) for r in recs)

    solvers = list(OWN_API) + [
        f"qpsolvers:{s}" for s in QPSOLVERS if s in qpsolvers.available_solvers
    ]
    print("replaying through the filter ...", file=sys.stderr, flush=True)
    rep = replay_filters(recs, solvers)
    ref_cmd = np.array(rep["qpsolvers:quadprog"]["commands"])
    replay = {}
    for name, r in rep.items():
        dq = float(np.abs(np.array(r["commands"]) - ref_cmd).max())
        replay[name] = {
            "step": _stats(r["step"]),
            "solve": _stats(r["solve"]),
            "fallbacks": r["fallbacks"],
            "max_du_vs_quadprog_filter": dq,
        }

    variants = []
    for name in OWN_API:
        variants.append((f"{name} (own API, cold)", name, {}))
        variants.append((f"{name} (own API, warm)", name, {"warm_start": True}))
    variants += [
        ("daqp (own API, cold, every row scaled)", "daqp", {"scale_rows": True}),
        ("daqp (own API, cold, no row scaled)", "daqp", {"scale_rows": False}),
    ]
    variants += [
        (f"qpsolvers:{s}", f"qpsolvers:{s}", {})
        for s in QPSOLVERS
        if s in qpsolvers.available_solvers
    ]
    print("solving the recorded QPs alone ...", file=sys.stderr, flush=True)
    alone = solve_alone(recs, variants)
    res["filter"] = {
        "n_states": n_states,
        "states_per_scenario": {r.scenario: len(r.states) for r in recs},
        "replay": replay,
        "alone": alone,
        "tolerance": TOL,
        "default_solver": FilterConfig().solver,
    }
    if not args.skip_env:
        print("environment throughput ...", file=sys.stderr, flush=True)
        res["env"] = env_throughput(args.env_steps, args.blocks)
    print("scaling ...", file=sys.stderr, flush=True)
    res["scaling"] = scaling(recs[1], ["daqp", "piqp"], min(len(recs[1].states), 1000))
    res["micro"] = micro(recs[1])
    if args.profile:
        print("profiling the envs ...", file=sys.stderr, flush=True)
        res["profile"] = profile_envs(args.env_steps)
    res["wall_time_s"] = _pc() - t_start
    text = report(res)
    print(text)
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(
                res,
                fh,
                indent=1,
                default=lambda o: (
                    o.tolist()
                    if hasattr(o, "tolist")
                    else (None if isinstance(o, float) and math.isnan(o) else str(o))
                ),
            )
    return res


if __name__ == "__main__":
    main()
