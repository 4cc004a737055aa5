"""Raw speed of the environment: env steps per second (random actions, one core), one mj_step.

    python -m scripts.env_speed [--steps 20000] [--scenario default]

Prints the time of one ``mj_step`` of the model, of one raw ``env.unwrapped.step``, of one step
through ``gym.make``'s wrappers, and of ``robot_state()`` (fresh, i.e. with the point Jacobians).
Each figure is the best of 5 repeats (the least disturbed by other processes). Not a test.
"""

from __future__ import annotations

import argparse
import os
import timeit

import gymnasium as gym
import mujoco
import numpy as np

import envs  # noqa: F401  (registers the id)


def _best(fn, n: int, repeat: int = 5) -> float:
    """Best time of one call of fn [s] over ``repeat`` runs of ``n`` calls."""
    return min(timeit.repeat(fn, number=n, repeat=repeat)) / n


def measure(steps: int = 20000, scenario: str = "default", seed: int = 0) -> dict[str, float]:
    """Time (seconds per call) of mj_step, a raw env step, a wrapped env step, robot_state()."""
    env = gym.make("CollabUR10e-v0", scenario=scenario, max_episode_steps=10**9)
    env.reset(seed=seed)
    u = env.unwrapped
    actions = np.random.default_rng(seed).uniform(-1, 1, (steps, 6)).astype(np.float32)
    it = iter(range(10**12))

    def wrapped():
        _, _, term, trunc, _ = env.step(actions[next(it) % steps])
        if term or trunc:
            env.reset()

    def raw():
        _, _, term, _, _ = u.step(actions[next(it) % steps])
        if term:
            u.reset()

    def state():
        u._pjac_valid = u._J_valid = False  # as on a fresh step
        u.robot_state()

    out = {
        "env_step_wrapped": _best(wrapped, steps),
        "env_step_raw": _best(raw, steps),
        "robot_state": _best(state, steps),
    }
    # a bare mj_step of the model, from the start pose, zero command
    m = mujoco.MjModel.from_xml_path(envs.DEFAULT_XML)
    d = mujoco.MjData(m)
    d.qpos[:] = envs.scenarios.Q_START
    mujoco.mj_forward(m, d)
    out["mj_step"] = _best(lambda: mujoco.mj_step(m, d), steps)
    env.close()
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--steps", type=int, default=20000, help="calls per repeat")
    ap.add_argument("--scenario", default="default")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core
    r = measure(args.steps, args.scenario, args.seed)
    print(f"mj_step (bare model)          {r['mj_step'] * 1e6:8.2f} us")
    print(
        f"env.unwrapped.step (raw)      {r['env_step_raw'] * 1e6:8.2f} us  "
        f"= {1 / r['env_step_raw']:9.0f} steps/s"
    )
    print(
        f"env.step (gym.make wrappers)  {r['env_step_wrapped'] * 1e6:8.2f} us  "
        f"= {1 / r['env_step_wrapped']:9.0f} steps/s  ({1 / r['env_step_wrapped'] * 0.002:.0f}x "
        f"real time at dt = 2 ms)"
    )
    print(f"robot_state() (fresh)         {r['robot_state'] * 1e6:8.2f} us")


if __name__ == "__main__":
    main()
