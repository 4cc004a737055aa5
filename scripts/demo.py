"""Demo: a scripted policy in the UR10e collaboration scene, with and without the safety filter.

    python -m scripts.demo [--scenario default] [--seed 5] [--seconds 10] [--policy goal_p]
                           [--no-compare] [--no-filter] [--render out.png]
                           [--video DIR] [--gif out.gif] [--figure out.png]

The nominal policy (default ``goal_p``: a Cartesian P-controller of the TCP towards the goal
through a damped pseudo-inverse, ``agents.policies``) knows nothing of the obstacle, the operator
or the tank. The same seeded episode runs twice: with ``filters.TankCBFSafetyFilter`` between the
policy and the robot, then without it. The script prints a line per simulated second (distance
to the goal and to the obstacle, cost, F/T reading, tank energy, the filter's correction) and a
comparison of the two runs. The default seed, 5, draws an episode of the default scene in which
the policy alone cuts through the obstacle's safety zone on its way to the goal.

``--video DIR`` records each run, at real time with a panel of the obstacle distance, the tank
energy and the filter's interventions, as ``DIR/with_filter-episode-0.mp4`` and
``DIR/without_filter-episode-0.mp4`` (needs moviepy: the ``video`` extra); ``--gif`` puts the runs
side by side in a small GIF; ``--figure`` plots the runs' distances (to the obstacle, and to each
body region of the person in the ``human_*`` scenarios) and tank energy. Without a display,
rendering picks ``MUJOCO_GL`` itself (egl, then osmesa). Bad input: one line on stderr, exit
code 2.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

# nothing here imports mujoco: MUJOCO_GL is chosen in main() before it loads (scripts._gl)
from scripts._gl import NO_GL_MESSAGE, select_gl
from scripts._usage import Parser, UsageError, exit_on_usage_error

RUN_NAMES = {True: "with_filter", False: "without_filter"}


def run(
    scenario: str = "default",
    seed: int = 0,
    seconds: float = 10.0,
    render: str | None = None,
    use_filter: bool = True,
    policy: str = "goal_p",
    video: str | None = None,
) -> dict:
    """One episode; prints its course and returns the last ``info`` plus a ``summary`` dict.

    ``video``: a folder; the episode is recorded there as ``<with|without>_filter-episode-0.mp4``.
    """
    import gymnasium as gym

    from agents.policies import make_policy
    from filters import TankCBFSafetyFilter

    env = gym.make(
        "CollabUR10e-v0",
        scenario=scenario,
        max_episode_steps=int(round(seconds / 0.002)),
        render_mode="rgb_array" if render or video else None,
    )
    if use_filter:
        env = TankCBFSafetyFilter(env)
    if video:
        from agents.video import record_video

        title = "with the filter" if use_filter else "without a filter"
        env = record_video(env, video, name_prefix=RUN_NAMES[use_filter], title=title)
    pol = make_policy(policy, env=env, seed=seed)
    obs, info = env.reset(seed=seed)
    u = env.unwrapped
    sc = u.scenario
    print(
        f"scenario {sc.name!r} (seed {seed}), policy {policy!r}, "
        f"{'WITH the filter' if use_filter else 'WITHOUT a filter'}: start TCP "
        f"{np.round(u.robot_state().p, 3)}, goal {np.round(sc.goal, 3)} "
        f"({info['distance_to_goal']:.3f} m away), obstacle {type(sc.obstacle).__name__}, "
        f"{len(sc.human.windows)} operator window(s)"
        + "".join(
            f", [{w.t_start:.1f}, {w.t_end:.1f}) s {type(w.path).__name__}"
            for w in sc.human.windows
        )
    )
    n, ret, cost, human_steps = 0, 0.0, 0.0, 0
    min_d, max_f, min_tank, t_success = np.inf, 0.0, np.inf, None
    min_person = np.inf  # without a person: stays inf
    trace: dict[str, list] = {"t": [], "obstacle": [], "tank": [], "person": []}
    t0 = time.perf_counter()
    while True:
        a, _ = pol.predict(obs)
        obs, r, term, trunc, info = env.step(a.astype(np.float32))
        n += 1
        ret += r
        cost += info["cost"]
        min_d = min(min_d, info["obstacle_distance"])
        f = float(np.linalg.norm(info["ee_force"][:3]))
        max_f = max(max_f, f)
        min_tank = min(min_tank, info.get("tank_energy", np.inf))
        human_steps += info["human_active"]
        min_person = min(min_person, info.get("human_distance", np.inf))
        trace["t"].append(n * u.dt)
        trace["obstacle"].append(info["obstacle_distance"])
        trace["tank"].append(info.get("tank_energy", np.nan))
        trace["person"].append(info.get("human_region_distance", {}))
        if info["is_success"] and t_success is None:
            t_success = n * u.dt
        if n % 500 == 0 or term or trunc:
            extra = (
                f"  tank {info['tank_energy']:.3f} J  correction "
                f"{info['correction_norm']:.2f} rad/s"
                if use_filter
                else ""
            )
            person = f"  person {info['human_distance']:.3f} m" if "human_distance" in info else ""
            print(
                f"  t = {n * u.dt:6.3f} s  goal {info['distance_to_goal']:.3f} m  obstacle "
                f"{info['obstacle_distance']:.3f} m{person}  cost {info['cost']:.0f}  |F| "
                f"{f:6.1f} N  operator {'on ' if info['human_active'] else 'off'}{extra}"
            )
        if term or trunc:
            break
    wall = time.perf_counter() - t0
    end = (
        "goal reached"
        if info["is_success"] and term
        else info.get("termination_reason") or "time limit"
    )
    summary = {
        "filter": use_filter,
        "end": end,
        "steps": n,
        "return": ret,
        "cost_steps": cost,
        "min_obstacle_distance": min_d,
        "min_person_distance": min_person,
        "safety_distance": sc.safety_distance,
        "max_force": max_f,
        "min_tank": min_tank,
        "t_success": t_success,
        "steps_per_s": n / wall,
    }
    print(
        f"  end: {end} after {n} steps ({n * u.dt:.2f} s); return {ret:.1f}; goal reached at "
        f"{'-' if t_success is None else f'{t_success:.2f} s'}; min obstacle distance "
        f"{min_d:.3f} m (D_min {sc.safety_distance} m)"
        + (f"; min person distance {min_person:.3f} m" if np.isfinite(min_person) else "")
        + f"; cost steps {cost:.0f}; max |F| "
        f"{max_f:.1f} N; operator active {human_steps * u.dt:.2f} s"
        + (f"; min tank {min_tank:.3f} J" if use_filter else "")
        + f"; {n / wall:.0f} steps/s"
    )
    if render:
        import matplotlib.pyplot as plt

        plt.imsave(render, env.render())
        print(f"  last frame written to {render}")
    env.close()
    info["summary"] = summary
    info["trace"] = trace
    return info


def _gif_crop(frame: np.ndarray, scene_height: int = 480) -> np.ndarray:
    """The middle of the default camera's 640 x 480 view (the arm, the goal and the obstacle of
    the demo's scenes) above the left of the panel (its text), for a GIF that stays small."""
    w = frame.shape[1]
    x0, x1 = int(0.16 * w), int(0.845 * w)
    scene = frame[int(0.1 * scene_height) : int(0.9 * scene_height), x0:x1]
    return np.concatenate([scene, frame[scene_height:, : x1 - x0]], axis=0)


def build_parser() -> Parser:
    ap = Parser(
        prog="python -m scripts.demo",
        description=__doc__,
        formatter_class=argparse.RawTextHelpFormatter,
    )
    ap.add_argument("--scenario", default="default", help="a name of envs.SCENARIOS")
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--policy", default="goal_p", help="a scripted policy (agents.list_policies())")
    ap.add_argument("--no-filter", action="store_true", help="only the run without the filter")
    ap.add_argument("--no-compare", action="store_true", help="only the run with the filter")
    ap.add_argument("--render", default=None, help="write the last frame to this PNG")
    ap.add_argument("--video", default=None, metavar="DIR", help="record each run into DIR")
    ap.add_argument(
        "--gif", default=None, metavar="PATH", help="the runs side by side as a small GIF"
    )
    ap.add_argument(
        "--figure", default=None, metavar="PATH", help="the runs' distances and tank as a PNG"
    )
    return ap


def _check_args(args) -> None:
    """Every check that needs no simulation, before anything runs or is written."""
    if not 0 < args.seconds <= 3600:
        raise UsageError(f"--seconds must be in (0, 3600], got {args.seconds}")
    for opt, path in (("--render", args.render), ("--gif", args.gif), ("--figure", args.figure)):
        if path is not None and not Path(path).resolve().parent.is_dir():
            raise UsageError(f"{opt}: the directory of {path!r} does not exist")
    if args.video is not None and Path(args.video).exists() and not Path(args.video).is_dir():
        raise UsageError(f"--video: {args.video!r} exists and is not a directory")
    if args.video or args.gif:
        import importlib.util

        if importlib.util.find_spec("moviepy") is None:
            raise UsageError('--video and --gif need moviepy: pip install -e ".[video]"')
    if args.render or args.video or args.gif:
        if select_gl() is None:
            raise UsageError(NO_GL_MESSAGE)
    import envs
    from agents.policies import list_policies

    if args.scenario not in envs.SCENARIOS:
        raise UsageError(
            f"unknown scenario {args.scenario!r}; choose from {sorted(envs.SCENARIOS)}"
        )
    if args.policy not in list_policies():
        raise UsageError(f"unknown policy {args.policy!r}; choose from {list_policies()}")


@exit_on_usage_error("python -m scripts.demo")
def main(argv=None) -> list[dict]:
    args = build_parser().parse_args(argv)
    _check_args(args)
    modes = [False] if args.no_filter else [True] if args.no_compare else [True, False]
    with tempfile.TemporaryDirectory() as tmp:
        video = args.video or (tmp if args.gif else None)
        runs = [
            run(args.scenario, args.seed, args.seconds, args.render, m, args.policy, video)
            for m in modes
        ]
        rows = [r["summary"] for r in runs]
        if args.figure:
            from agents.evaluation import plot_traces

            plot_traces(args.figure, runs)
            print(f"figure: {args.figure}")
        if video:
            files = [os.path.join(video, f"{RUN_NAMES[m]}-episode-0.mp4") for m in modes]
            if args.video:
                print("videos: " + ", ".join(files))
            if args.gif:
                from agents.video import video_gif

                gif = video_gif(files, args.gif, frame_filter=_gif_crop)
                print(f"GIF: {gif} ({gif.stat().st_size / 1e6:.2f} MB)")
    if len(rows) > 1:
        print(
            f"\n{'':16s}{'end':>14s}{'cost steps':>12s}{'min dist [m]':>14s}"
            f"{'min tank [J]':>14s}{'steps/s':>10s}"
        )
        for s in rows:
            print(
                f"{'with filter' if s['filter'] else 'without filter':16s}{s['end']:>14s}"
                f"{s['cost_steps']:12.0f}{s['min_obstacle_distance']:14.3f}"
                f"{s['min_tank'] if s['filter'] else float('nan'):14.3f}"
                f"{s['steps_per_s']:10.0f}"
            )
    return rows


if __name__ == "__main__":
    main()
