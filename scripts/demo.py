"""Demo: the environment under a scripted nominal policy, and what it saw.

    python -m scripts.demo [--scenario default] [--seed 0] [--seconds 10] [--render out.png]

The nominal policy is a Cartesian P-controller of the TCP towards the goal, mapped to joints by a
damped least-squares pseudo-inverse of the TCP's translational Jacobian (written here, on
purpose without any safety: the filter of ``filters/`` is what keeps it away from the obstacle).
The script prints a few lines of the run: distance to the goal, obstacle distance and cost, the
F/T reading and the operator's windows.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import envs  # noqa: F401  (registers the id)


def p_controller(state, qd_max: np.ndarray, gain: float = 2.0, v_max: float = 0.25,
                 damping: float = 1e-2) -> np.ndarray:
    """Normalised joint velocity moving the TCP towards the goal at <= v_max [m/s].

    ``v = gain (goal - p)`` clipped to ``v_max``, ``qd = J_p^T (J_p J_p^T + damping^2 I)^-1 v``.
    """
    v = gain * (state.goal_pos - state.p)
    n = np.linalg.norm(v)
    if n > v_max:
        v *= v_max / n
    Jp = state.J[:3]
    qd = Jp.T @ np.linalg.solve(Jp @ Jp.T + damping**2 * np.eye(3), v)
    return np.clip(qd / qd_max, -1.0, 1.0).astype(np.float32)


def run(scenario: str = "default", seed: int = 0, seconds: float = 10.0, render: str | None = None):
    env = gym.make("CollabUR10e-v0", scenario=scenario,
                   max_episode_steps=int(round(seconds / 0.002)),
                   render_mode="rgb_array" if render else None)
    obs, info = env.reset(seed=seed)
    u = env.unwrapped
    sc = u.scenario
    print(f"scenario {sc.name!r} (seed {seed}): start TCP {np.round(u.robot_state().p, 3)}, "
          f"goal {np.round(sc.goal, 3)} ({info['distance_to_goal']:.3f} m away), "
          f"obstacle {type(sc.obstacle).__name__}, {len(sc.human.windows)} operator window(s): "
          + ", ".join(f"[{w.t_start:.1f}, {w.t_end:.1f}) s {type(w.path).__name__}"
                      for w in sc.human.windows))
    n = 0
    ret = cost = 0.0
    min_d, max_f, t_success = np.inf, 0.0, None
    human_steps = 0
    t0 = time.perf_counter()
    while True:
        a = p_controller(u.robot_state(), u.qd_max)
        obs, r, term, trunc, info = env.step(a)
        n += 1
        ret += r
        cost += info["cost"]
        min_d = min(min_d, info["obstacle_distance"])
        max_f = max(max_f, float(np.linalg.norm(np.nan_to_num(info["ee_force"][:3]))))
        human_steps += info["human_active"]
        if info["is_success"] and t_success is None:
            t_success = n * u.dt
        if n % 500 == 0 or term or trunc:
            print(f"t = {n * u.dt:5.2f} s  goal {info['distance_to_goal']:.3f} m  obstacle "
                  f"{info['obstacle_distance']:.3f} m  cost {info['cost']:.0f}  |F| "
                  f"{np.linalg.norm(np.nan_to_num(info['ee_force'][:3])):6.1f} N  operator "
                  f"{'on ' if info['human_active'] else 'off'}")
        if term or trunc:
            break
    wall = time.perf_counter() - t0
    end = ("goal reached" if info["is_success"] and term else info.get("termination_reason")
           or "time limit")
    print(f"end: {end} after {n} steps ({n * u.dt:.2f} s); return {ret:.1f}; success at "
          f"{'-' if t_success is None else f'{t_success:.2f} s'}; min obstacle distance "
          f"{min_d:.3f} m (D_min {sc.safety_distance} m); cost steps {cost:.0f}; max |F| "
          f"{max_f:.1f} N; operator active {human_steps * u.dt:.2f} s; "
          f"{n / wall:.0f} steps/s with the controller")
    if render:
        import matplotlib.pyplot as plt

        plt.imsave(render, env.render())
        print(f"last frame written to {render}")
    env.close()
    return info


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--scenario", default="default", choices=sorted(envs.SCENARIOS))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--render", default=None, help="write the last frame to this PNG")
    args = ap.parse_args(argv)
    run(args.scenario, args.seed, args.seconds, args.render)


if __name__ == "__main__":
    main()
