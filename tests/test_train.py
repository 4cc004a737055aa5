"""Tiny SAC and PPO runs under the filter: train, save, reload, evaluate (SB3's test_run habit)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from helpers import check_command, run_command  # noqa: E402

from agents import EnvConfig, load_run_config, make_env  # noqa: E402
from agents.training import load_model  # noqa: E402

# short episodes (100 filter steps = 10 policy steps) so a few hundred steps finish episodes
ENV_KWARGS = '{"max_episode_steps": 100}'
TINY = {
    "sac": {
        "learning_starts": 50,
        "batch_size": 32,
        "buffer_size": 1000,
        "policy_kwargs": {"net_arch": [16, 16]},
    },
    "ppo": {
        "n_steps": 64,
        "batch_size": 32,
        "n_epochs": 2,
        "policy_kwargs": {"net_arch": [16, 16]},
    },
}


@pytest.mark.parametrize("algo", ["sac", "ppo"])
def test_tiny_training_under_the_filter(algo, tmp_path):
    out = tmp_path / algo
    check_command(
        "scripts.train",
        *("--algo", algo, "--timesteps", "200", "--seed", "0", "--out", str(out)),
        *("--env-kwargs", ENV_KWARGS, "--hyperparams", json.dumps(TINY[algo]), "--no-progress-bar"),
    )
    # saved: model, config that rebuilds the env, safety totals, TensorBoard events
    assert (out / "model.zip").exists() and (out / "training_safety.json").exists()
    assert list((out / "tb").rglob("events.out.tfevents.*"))
    config = load_run_config(out)
    assert config["algo"] == algo and config["env"]["use_filter"] is True
    assert config["timesteps_done"] >= 200 and config["wall_time_s"] > 0
    safety = json.loads((out / "training_safety.json").read_text())
    assert safety == config["training_safety"]
    assert safety["episodes"] >= 10 and safety["inner_steps_total"] >= 2000
    assert safety["qp_failures_total"] == 0
    assert safety["min_tank_energy"] is not None and safety["min_tank_energy"] >= 0.1 - 1e-9

    # the TensorBoard log has the safety figures
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    ev = EventAccumulator(str(next((out / "tb").iterdir())))
    ev.Reload()
    tags = set(ev.Tags()["scalars"])
    assert {
        "safety/ep_cost",
        "safety/ep_min_tank_energy",
        "safety/ep_interventions",
        "safety/violations_total",
    } <= tags

    # reload: same actions; the env is rebuilt from the config
    model, cfg = load_model(out / "model.zip")
    env = make_env(EnvConfig.from_dict(cfg["env"]), monitor=False)
    obs, _ = env.reset(seed=5)
    a1, _ = model.predict(obs, deterministic=True)
    model2, _ = load_model(out)
    np.testing.assert_array_equal(a1, model2.predict(obs, deterministic=True)[0])
    env.close()

    # evaluate the saved model with and without the filter (evaluation runs the registered 10 s
    # episodes, not the training horizon: --max-steps keeps this one short)
    eval_dir = tmp_path / f"eval_{algo}"
    check_command(
        "scripts.evaluate",
        *("--model", str(out), "--filter", "both", "--episodes", "2", "--out", str(eval_dir)),
        *("--max-steps", "10"),
    )
    report = json.loads((eval_dir / "summary.json").read_text())
    assert set(report["runs"]) == {"filter_on", "filter_off"}
    for label, run_report in report["runs"].items():
        s = run_report["summary"]
        assert s["episodes"] == 2 and s["length_mean"] == 10
        assert (eval_dir / f"eval_{label}.png").stat().st_size > 10_000
    assert report["runs"]["filter_off"]["summary"]["tank_energy_min"] is None
    assert report["runs"]["filter_on"]["summary"]["tank_energy_min"] >= 0.1 - 1e-9
    lines = (eval_dir / "episodes.csv").read_text().splitlines()
    assert len(lines) == 1 + 4 and lines[0].startswith("run,episode,seed,return")
    check_command("scripts.evaluate", "--training-curves", str(out), "--out", str(eval_dir))
    assert (eval_dir / "eval_training.png").stat().st_size > 10_000
    (eval_dir / "eval_training.png").unlink()
    grouped = f"two seeds:{out}:{out}"  # a condition over seeds: mean and 95% CI band
    check_command("scripts.evaluate", "--training-curves", grouped, "--out", str(eval_dir))
    assert (eval_dir / "eval_training.png").stat().st_size > 10_000


def test_train_rejects_bad_arguments(tmp_path):
    r = run_command("scripts.train", "--algo", "dqn", "--out", str(tmp_path))
    assert r.returncode == 2 and "invalid choice: 'dqn'" in r.stderr
    r = run_command("scripts.train", "--hyperparams", "[1, 2]", "--out", str(tmp_path))
    assert r.returncode == 2 and "--hyperparams" in r.stderr
    from agents.training import train

    with pytest.raises(ValueError, match="timesteps must be a positive integer"):
        train("sac", 0, tmp_path)


@pytest.mark.slow
def test_tiny_training_with_subprocess_envs(tmp_path):
    out = tmp_path / "sac2"
    check_command(
        "scripts.train",
        *("--algo", "sac", "--timesteps", "200", "--n-envs", "2", "--out", str(out)),
        *("--env-kwargs", ENV_KWARGS, "--hyperparams", json.dumps(TINY["sac"])),
        "--no-progress-bar",
    )
    run = load_run_config(out)
    assert run["n_envs"] == 2 and (out / "model.zip").exists()
    assert run["training_safety"]["episodes"] >= 10


def test_env_config_survives_the_run_config_round_trip(tmp_path):
    from agents import save_run_config

    cfg = EnvConfig(
        scenario="paper_obstacle",
        use_filter=False,
        action_repeat=5,
        env_kwargs={"max_episode_steps": 50},
    )
    save_run_config(tmp_path / "config.json", {"env": cfg.to_dict(), "algo": "sac"})
    loaded = load_run_config(tmp_path)
    assert EnvConfig.from_dict(loaded["env"]) == cfg
    env = make_env(EnvConfig.from_dict(loaded["env"]), seed=1)
    obs, _ = env.reset(seed=1)
    _, _, _, _, info = env.step(np.zeros(6, np.float32))
    assert info["n_inner_steps"] == 5 and "tank_energy" not in info
    env.close()
    with pytest.raises(ValueError, match="unknown EnvConfig keys"):
        EnvConfig.from_dict({"scenario": "default", "typo": 1})
    with pytest.raises(ValueError, match="action_repeat"):
        EnvConfig(action_repeat=0)
    with pytest.raises(FileNotFoundError):
        load_run_config(tmp_path / "nowhere")


def test_callback_lists_the_violating_episodes_by_hand_count():
    # three episodes of one env, fed as ActionRepeat infos: 0 and 2 have violations (2 and 3
    # inner steps), episode 2's begun while the operator pulled with the tank at its floor
    from stable_baselines3.common.logger import configure

    from agents.callbacks import SafetyLoggingCallback

    class FakeModel:
        num_timesteps = 0
        logger = configure(None, [])

        def get_env(self):
            return type("E", (), {"num_envs": 1})()

    def info(cost, human=False, passive=False, tank=1.0, dist=0.5, rows=()):
        return {
            "violation": {r: True for r in rows},
            "n_cost_steps": cost,
            "cost": float(cost > 0),
            "n_inner_steps": 10,
            "tank_energy": tank,
            "obstacle_distance": dist,
            "human_active": human,
            "passivity_active": passive,
        }

    episodes = [
        [info(0), info(2, dist=0.2, rows=("joint_limits",)), info(0)],
        [info(0), info(0)],
        [info(0, tank=0.1), info(3, human=True, passive=True, tank=0.1, dist=0.24)],
    ]
    model, cb = FakeModel(), SafetyLoggingCallback()
    cb.init_callback(model)
    for ep in episodes:
        for j, inf in enumerate(ep):
            model.num_timesteps += 1
            cb.update_locals({"infos": [inf], "dones": [j == len(ep) - 1]})
            cb.on_step()
    s = cb.summary()
    assert s["episodes"] == 3 and s["violation_steps_total"] == 5
    assert s["episodes_with_violation"] == 2
    assert s["episodes_with_violation_operator_empty_tank"] == 1
    assert s["violating_episodes"] == [
        {
            "episode": 0,
            "env": 0,
            "timestep": 3,
            "violation_steps": 2,
            "onset": "other",
            "onset_rows": "joint_limits",
            "min_obstacle_distance": 0.2,
            "min_tank_energy": 1.0,
        },
        {
            "episode": 2,
            "env": 0,
            "timestep": 7,
            "violation_steps": 3,
            "onset": "operator_empty_tank",
            "onset_rows": "",
            "min_obstacle_distance": 0.24,
            "min_tank_energy": 0.1,
        },
    ]
