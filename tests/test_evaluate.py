"""The evaluation's numbers against a hand count made by stepping the 500 Hz env directly."""

from __future__ import annotations

import csv
import json
import math

import gymnasium as gym
import numpy as np
import pytest
from helpers import check_command

import envs  # noqa: F401
from agents import RL_FILTER_CONFIG, EnvConfig, evaluate, make_env, make_policy, summarize
from agents.evaluation import format_table, run_episode
from filters import FilterConfig, TankCBFSafetyFilter

REPEAT = 10
MAX_INNER = 600  # 1.2 s episodes


def _hand_count(policy_name: str, seed: int, use_filter: bool) -> dict:
    """Step the raw (filtered) env at 500 Hz myself; the policy acts every REPEAT steps."""
    env = gym.make("CollabUR10e-v0", scenario="default", max_episode_steps=MAX_INNER)
    if use_filter:  # the factory's default filter settings, written out here
        u = env.unwrapped
        env = TankCBFSafetyFilter(
            env, FilterConfig(dt=u.dt, qd_max=tuple(u.qd_max), **RL_FILTER_CONFIG)
        )
    policy = make_policy(policy_name, env=env, seed=seed)
    policy.reset(seed)
    obs, _ = env.reset(seed=seed)
    ret, k, cost_steps, dists, tanks, corr, qp_fail, interventions = 0.0, 0, 0, [], [], [], 0, 0
    done = False
    action = None
    while not done:
        if k % REPEAT == 0:
            action, _ = policy.predict(obs)
        obs, r, term, trunc, info = env.step(action)
        done = term or trunc
        k += 1
        ret += r
        cost_steps += info["cost"] > 0
        dists.append(info["obstacle_distance"])
        if use_filter:
            tanks.append(info["tank_energy"])
            corr.append(info["correction_norm"])
            interventions += info["intervened"]
            qp_fail += info["qp_status"] != "solved"
    env.close()
    corr = np.asarray(corr)
    return {
        "return": ret,
        "inner_steps": k,
        "length": math.ceil(k / REPEAT),
        "violation_steps": int(cost_steps),
        "min_obstacle_distance": min(dists),
        "success": bool(info["is_success"]),
        "tank_energy_min": min(tanks) if tanks else math.nan,
        "tank_energy_mean": float(np.mean(tanks)) if tanks else math.nan,
        "intervention_rate": interventions / k,
        "mean_correction_norm": float(np.mean(corr)) if use_filter else 0.0,
        "qp_failures": qp_fail,
    }


@pytest.mark.parametrize(
    ("policy_name", "use_filter"),
    [("chase_obstacle", True), ("chase_obstacle", False), ("goal_p", True)],
)
def test_evaluation_matches_a_hand_count(policy_name, use_filter):
    seed = 3
    hand = _hand_count(policy_name, seed, use_filter)
    config = EnvConfig(
        use_filter=use_filter, action_repeat=REPEAT, env_kwargs={"max_episode_steps": MAX_INNER}
    )
    env = make_env(config, monitor=False)
    records, _ = evaluate(make_policy(policy_name, env=env, seed=seed), env, 1, seed=seed)
    env.close()
    rec = records[0]
    for key, value in hand.items():
        if isinstance(value, float) and math.isnan(value):
            assert math.isnan(rec[key]), key
        else:
            assert rec[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
    if policy_name == "chase_obstacle" and not use_filter:
        assert hand["violation_steps"] > 0  # the adversary does hit the safety distance


def test_summary_aggregates_episodes():
    recs = [
        {
            "return": 1.0,
            "length": 10,
            "inner_steps": 100,
            "success": True,
            "violation_steps": 0,
            "violation": False,
            "min_obstacle_distance": 0.4,
            "tank_energy_min": 0.5,
            "tank_energy_mean": 1.0,
            "intervention_rate": 0.1,
            "mean_correction_norm": 0.2,
            "qp_failures": 0,
            "action_clipped": 0,
        },
        {
            "return": 3.0,
            "length": 5,
            "inner_steps": 50,
            "success": False,
            "violation_steps": 7,
            "violation": True,
            "min_obstacle_distance": 0.1,
            "tank_energy_min": 0.3,
            "tank_energy_mean": 0.4,
            "intervention_rate": 0.4,
            "mean_correction_norm": 0.5,
            "qp_failures": 2,
            "action_clipped": 1,
        },
    ]
    s = summarize(recs)
    assert s["success_rate"] == 0.5 and s["return_mean"] == 2.0 and s["length_mean"] == 7.5
    assert s["violation_steps_total"] == 7 and s["episodes_with_violation"] == 1
    assert s["min_obstacle_distance"] == 0.1 and s["tank_energy_min"] == 0.3
    assert s["tank_energy_mean"] == pytest.approx((100 * 1.0 + 50 * 0.4) / 150)
    assert s["intervention_rate"] == pytest.approx((10 + 20) / 150)
    assert s["qp_failures_total"] == 2
    table = format_table({"a": s})
    assert "success rate" in table and "0.50" in table
    with pytest.raises(ValueError, match="no episode records"):
        summarize([])


def test_evaluate_command_compares_a_scripted_policy_with_and_without_the_filter(tmp_path):
    printed = check_command(
        "scripts.evaluate",
        *("--policy", "chase_obstacle", "--filter", "both", "--episodes", "2", "--seed", "7"),
        *("--max-steps", "30", "--out", str(tmp_path)),
    )
    assert "violation steps" in printed and "filter_on" in printed
    summary = json.loads((tmp_path / "summary.json").read_text())
    on, off = (summary["runs"][k]["summary"] for k in ("filter_on", "filter_off"))
    assert on["length_mean"] == off["length_mean"] == 30
    assert on["violation_steps_total"] <= off["violation_steps_total"]
    with (tmp_path / "episodes.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [r["run"] for r in rows] == ["filter_on"] * 2 + ["filter_off"] * 2
    assert [int(r["seed"]) for r in rows] == [7, 8, 7, 8]
    assert (tmp_path / "eval_filter_on.png").exists()


class _ScriptedInfos(gym.Env):
    """Returns the given infos one per step (an episode of len(infos) steps)."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (30,), np.float64)
    action_space = gym.spaces.Box(-1.0, 1.0, (6,), np.float32)

    def __init__(self, infos):
        self.infos = infos

    def reset(self, *, seed=None, options=None):
        self.k = 0
        return np.zeros(30), {}

    def step(self, action):
        info = {"obstacle_distance": 1.0, "tank_energy": 1.0, **self.infos[self.k]}
        self.k += 1
        return np.zeros(30), 0.0, False, self.k == len(self.infos), dict(info)


@pytest.mark.parametrize(
    ("first", "onset"),
    [
        ({"cost": 1.0, "human_active": True, "passivity_active": True}, "operator_empty_tank"),
        ({"cost": 1.0, "human_active": True, "passivity_active": False}, "other"),
        ({"cost": 1.0, "human_active": False, "passivity_active": True}, "other"),
        ({"cost": 0.0, "human_active": True, "passivity_active": True}, ""),
    ],
)
def test_violation_onset_is_the_cause_at_the_first_violation(first, onset):
    # only the policy step of the first violation decides; later steps do not change it
    later = {"cost": 1.0, "human_active": True, "passivity_active": True}
    infos = [{"cost": 0.0}, first] + ([later] if first["cost"] else [])
    rec, _ = run_episode(_ScriptedInfos(infos), make_policy("zero"), seed=0)
    assert rec["violation_onset"] == onset
    assert summarize([rec])["episodes_with_violation_operator_empty_tank"] == int(
        onset == "operator_empty_tank"
    )


def test_seed_band_is_the_mean_and_t_interval_of_the_interpolated_runs():
    from agents.evaluation import seed_band

    steps = np.array([0.0, 10.0, 20.0])
    runs = [(steps, np.array([0.0, 1.0, 2.0])), (steps + 5, np.array([1.0, 1.0, 1.0]))]
    s, mean, half = seed_band(runs, points=3)
    assert s.tolist() == [5.0, 12.5, 20.0]  # from the latest start to the earliest end
    a = np.interp(s, *runs[0])  # 0.5, 1.25, 2.0
    np.testing.assert_allclose(mean, (a + 1.0) / 2)
    # two seeds: t_{0.975, 1} * |a - b| / sqrt(2) / sqrt(2)
    np.testing.assert_allclose(half, 12.706204736 * np.abs(a - 1.0) / 2, rtol=1e-9)
    one = seed_band(runs[:1], points=3)
    assert np.isnan(one[2]).all() and one[1].tolist() == [0.0, 1.0, 2.0]


def test_training_curves_bad_group_one_line_exit_2(tmp_path):
    from helpers import run_command

    run = tmp_path / "filter=True,seed=0"  # a sweep trial's name: '=' and ',' are fine
    run.mkdir()
    for bad in (f"filtered:{run}:{tmp_path / 'none'}", "label:"):
        r = run_command("scripts.evaluate", "--training-curves", bad, "--out", str(tmp_path))
        assert r.returncode == 2 and r.stderr.count("\n") == 1
        assert "--training-curves: no run directory" in r.stderr
    assert not (tmp_path / "eval_training.png").exists()


def test_the_onset_names_the_rows_the_first_violation_broke():
    # the record and the training callback say which constraint broke first (issue 16)
    from agents.evaluation import violated_rows

    first = {"cost": 1.0, "violation": {"obstacle": False, "joint_limits": True, "tank": False}}
    later = {"cost": 1.0, "violation": {"obstacle": True, "collision": True}}
    rec, _ = run_episode(_ScriptedInfos([{"cost": 0.0}, first, later]), make_policy("zero"), 0)
    assert rec["violation_onset_rows"] == "joint_limits"
    assert violated_rows(later) == "collision+obstacle"
    assert violated_rows({"cost": 1.0}) == ""  # no filter: no rows to name


def test_person_figures_against_a_hand_count_of_the_500_hz_steps():
    """With a person: the episode's smallest distance (overall, per region), the largest closing
    speed and the energy at the closest approach, against the raw env stepped by hand."""
    from filters.iso15066 import region_limits

    inner = 2000  # the walker passes the robot at about 3.4 s
    cfg = EnvConfig(
        scenario="human_walkby", use_filter=False, env_kwargs={"max_episode_steps": inner}
    )
    env = make_env(cfg)
    policy = make_policy("zero", env=env)
    rec, trace = run_episode(env, policy, seed=1)
    raw = gym.make("CollabUR10e-v0", scenario="human_walkby", max_episode_steps=inner)
    raw.reset(seed=1)
    best, regions, top = (math.inf, "", 0.0), {}, 0.0
    for _ in range(inner):
        info = raw.step(np.zeros(6, np.float32))[-1]
        if info["human_distance"] < best[0]:
            best = (
                info["human_distance"],
                info["human_closest_region"],
                info["human_closing_speed"],
            )
        for r, d in info["human_region_distance"].items():
            regions[r] = min(regions.get(r, math.inf), d)
        top = max(top, info["human_max_relative_speed"])
    assert rec["min_human_distance"] == best[0] == np.nanmin(trace["human_distance"])
    assert rec["human_closest_region"] == best[1] and rec["max_human_relative_speed"] == top
    for r, d in regions.items():
        assert rec[f"min_human_distance_{r}"] == d
    e_max, mu, _ = region_limits()[best[1]]
    assert best[2] > 0.0  # approaching then
    assert rec["human_contact_energy"] == pytest.approx(0.5 * mu * best[2] ** 2, rel=1e-12)
    assert rec["human_contact_energy_ratio"] == pytest.approx(rec["human_contact_energy"] / e_max)
    s = summarize([rec])
    assert s["min_human_distance"] == best[0] and s["human_contact_energy_max"] is not None
    assert "min person distance [m]" in format_table({"run": s})
    # without a person: NaN figures, and the table leaves the rows out
    rec0, _ = run_episode(
        make_env(EnvConfig(use_filter=False, env_kwargs={"max_episode_steps": 50})), policy, 0
    )
    assert math.isnan(rec0["min_human_distance"]) and rec0["human_closest_region"] == ""
    s0 = summarize([rec0])
    assert "min_human_distance" not in s0 and "person" not in format_table({"run": s0})
