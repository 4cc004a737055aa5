"""Soak test of the filtered environment (issue 6, case 18): many filtered steps, nothing lost.

```
python -m scripts.soak --steps 1000000            # the issue's figure (minutes)
python -m scripts.soak --steps 20000 --json       # a quick run, machine-readable
```

Drives ``TankCBFSafetyFilter(gym.make("CollabUR10e-v0"))`` on the randomised ``default`` scenario
with a noisy, dropping-out F/T sensor, a random policy (one action in ten outside the box) and
autoreset at every episode end, and checks on every step the safety properties of issue 6:

* nothing non-finite reaches the user (observation, reward, every numeric entry of ``info``) or
  MuJoCo (``data.ctrl``, ``data.qpos``, ``data.qvel``, ``data.xfrc_applied``);
* the tank ``T >= eps - 1e-9``; the command ``|q_dot_safe_i| <= qd_max_i + 1e-9``.

It reports the counts of each failure, the smallest tank energy, the QP fallbacks, the memory
growth (resident set size) after a warm-up, and the step time (median, p99, max) of
``env.step`` measured with ``time.perf_counter_ns``. The exit status is 1 if any check failed or the
memory grew more than ``--max-growth-mb`` after the warm-up.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from typing import Any

import numpy as np

__all__ = ["main", "rss_mb", "run_soak"]


def rss_mb() -> float:
    """Resident set size of this process [MB] (Linux ``/proc``; 0 where unavailable)."""
    try:
        with open("/proc/self/statm") as f:
            pages = int(f.read().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):  # pragma: no cover - not Linux
        return 0.0


def _non_finite(x: Any) -> bool:
    """True if any numeric leaf of ``x`` (dicts, arrays, floats) is NaN or infinite."""
    if isinstance(x, dict):
        return any(_non_finite(v) for v in x.values())
    if isinstance(x, (str, bool, type(None))):
        return False
    if isinstance(x, float):
        return not math.isfinite(x)
    a = np.asarray(x)
    return a.dtype.kind in "fc" and not np.isfinite(a).all()


def run_soak(
    steps: int,
    seed: int = 0,
    warmup: int = 20_000,
    scenario: str = "default",
    ft_noise: float = 2.0,
    ft_dropout: float = 1e-3,
    solver: str | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """Run the soak; returns the figures (see the module docstring)."""
    import gymnasium as gym

    import envs  # noqa: F401 - registers the id
    from filters import FilterConfig, TankCBFSafetyFilter

    base = gym.make(
        "CollabUR10e-v0",
        scenario=scenario,
        ft_noise_std=(ft_noise, ft_noise / 10),
        ft_dropout=ft_dropout,
    )
    u = base.unwrapped
    cfg = FilterConfig(dt=u.dt, qd_max=tuple(u.qd_max))
    if solver is not None:
        cfg = cfg.replace(solver=solver)
    env = TankCBFSafetyFilter(base, cfg)
    eps = cfg.eps
    qd_lim = np.asarray(cfg.qd_max) + 1e-9
    ctrl_lim = np.tile(qd_lim, 2)  # the velocity servos, then the integral ones: one command
    data = u.data
    rng = np.random.default_rng(seed)
    # allocated and touched (fill) before the memory baseline: np.zeros' pages would otherwise
    # become resident while the run writes them, 8 MB per million steps of fake "growth"
    times = np.empty(steps, dtype=np.int64)
    times.fill(0)
    counts = {
        "non_finite_obs": 0,
        "non_finite_reward": 0,
        "non_finite_info": 0,
        "non_finite_mujoco": 0,
        "tank_below_eps": 0,
        "speed_over_limit": 0,
        "qp_fallbacks": 0,
        "wrench_dropouts": 0,
        "actions_clipped": 0,
        "episodes": 1,
        "diverged": 0,
    }
    min_tank = math.inf
    env.reset(seed=seed)
    rss_warm = rss_peak_after = None
    rss_samples = []
    t0 = time.perf_counter()
    block = 4096  # actions drawn in blocks (cheap)
    actions = None
    for k in range(steps):
        j = k % block
        if j == 0:
            actions = rng.uniform(-1.0, 1.0, (block, 6))
            actions[rng.random(block) < 0.1] *= 1.5  # some outside the box: clipped, counted
        a = actions[j]
        t_a = time.perf_counter_ns()
        obs, reward, terminated, truncated, info = env.step(a)
        times[k] = time.perf_counter_ns() - t_a
        if not np.isfinite(obs).all():
            counts["non_finite_obs"] += 1
        if not math.isfinite(reward):
            counts["non_finite_reward"] += 1
        if _non_finite(info):
            counts["non_finite_info"] += 1
        if not (
            np.isfinite(data.ctrl).all()
            and np.isfinite(data.qpos).all()
            and np.isfinite(data.qvel).all()
            and np.isfinite(data.xfrc_applied).all()
        ):
            counts["non_finite_mujoco"] += 1
        T = info["tank_energy"]
        min_tank = min(min_tank, T)
        if not T >= eps - 1e-9:
            counts["tank_below_eps"] += 1
        if (
            not (np.abs(info["q_dot_safe"]) <= qd_lim).all()
            or not (np.abs(data.ctrl) <= ctrl_lim).all()
        ):
            counts["speed_over_limit"] += 1
        counts["qp_fallbacks"] += info["qp_fallback"]
        counts["wrench_dropouts"] += info["wrench_dropout"]
        counts["actions_clipped"] += info["action_clipped"]
        if terminated or truncated:
            counts["diverged"] += "termination_reason" in info
            env.reset()
            counts["episodes"] += 1
        if k + 1 == warmup:
            rss_warm = rss_mb()
        if rss_warm is not None and (k + 1) % 50_000 == 0:
            rss_samples.append(round(rss_mb() - rss_warm, 3))
            if progress:
                rate = (k + 1) / (time.perf_counter() - t0)
                print(
                    f"  {k + 1} steps, {rate:.0f} steps/s, RSS growth {rss_samples[-1]} MB, "
                    f"min T {min_tank:.4f} J",
                    file=sys.stderr,
                    flush=True,
                )
    wall = time.perf_counter() - t0
    rss_end = rss_mb()
    if rss_warm is None:  # shorter than the warm-up: no growth figure
        rss_warm = rss_end
    rss_peak_after = max([rss_end - rss_warm] + rss_samples)
    env.close()
    t_us = times / 1e3
    return {
        "steps": steps,
        "seed": seed,
        "scenario": scenario,
        "solver": cfg.solver,
        "ft_noise_std_N": ft_noise,
        "ft_dropout": ft_dropout,
        "warmup_steps": warmup,
        **counts,
        "non_finite_total": counts["non_finite_obs"]
        + counts["non_finite_reward"]
        + counts["non_finite_info"]
        + counts["non_finite_mujoco"],
        "min_tank_J": min_tank,
        "eps_J": eps,
        "rss_after_warmup_MB": round(rss_warm, 2),
        "rss_end_MB": round(rss_end, 2),
        "rss_growth_after_warmup_MB": round(rss_end - rss_warm, 3),
        "rss_peak_growth_after_warmup_MB": round(rss_peak_after, 3),
        "rss_growth_samples_MB": rss_samples,
        "step_time_median_us": float(np.median(t_us)) if steps else math.nan,
        "step_time_p99_us": float(np.percentile(t_us, 99)) if steps else math.nan,
        "step_time_max_us": float(t_us.max()) if steps else math.nan,
        "wall_s": round(wall, 2),
        "steps_per_s": round(steps / wall, 1) if wall > 0 else math.nan,
    }


def passed(r: dict[str, Any], max_growth_mb: float) -> bool:
    """The issue's criteria on a soak result."""
    return (
        r["non_finite_total"] == 0
        and r["tank_below_eps"] == 0
        and r["speed_over_limit"] == 0
        and r["min_tank_J"] >= r["eps_J"] - 1e-9
        and r["rss_peak_growth_after_warmup_MB"] < max_growth_mb
    )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m scripts.soak", description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=1_000_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--warmup", type=int, default=20_000, help="steps before the memory baseline")
    p.add_argument("--scenario", default="default")
    p.add_argument("--ft-noise", type=float, default=2.0, help="F/T force noise std [N]")
    p.add_argument("--ft-dropout", type=float, default=1e-3, help="F/T dropout probability")
    p.add_argument("--solver", default=None, help="FilterConfig.solver (default: the config's)")
    p.add_argument("--max-growth-mb", type=float, default=20.0)
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    args = p.parse_args(argv)
    if args.steps < 1 or args.warmup < 0:
        p.error("--steps must be >= 1 and --warmup >= 0")
    r = run_soak(
        args.steps,
        args.seed,
        args.warmup,
        args.scenario,
        args.ft_noise,
        args.ft_dropout,
        args.solver,
        progress=not args.json,
    )
    ok = passed(r, args.max_growth_mb)
    r["passed"] = ok
    if args.json:
        print(json.dumps(r))
    else:
        for k, v in r.items():
            print(f"{k:34s} {v}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
