"""rl-zoo3 trains CollabUR10eSafe-v0 by id with the shipped hyperparameters (slow, issue 13)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("rl_zoo3")

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_rl_zoo3_trains_the_safe_id_and_evaluate_loads_it(tmp_path):
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    }
    cmd = [
        sys.executable,
        "-m",
        "rl_zoo3.train",
        "--algo",
        "sac",
        "--env",
        "CollabUR10eSafe-v0",
        "--gym-packages",
        "envs",
        "--conf-file",
        str(ROOT / "agents" / "hyperparams" / "sac.yml"),
        "-n",
        "200",
        "--seed",
        "0",
        "--device",
        "cpu",
        "--log-folder",
        "logs",
        "--tensorboard-log",
        "tb",
        "--eval-freq",
        "-1",
        "--env-kwargs",
        "inner_max_episode_steps:100",  # 10 policy steps per episode
        "-params",
        "learning_starts:50",
        "batch_size:32",
        "policy_kwargs:dict(net_arch=[16,16])",
    ]
    done = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    run = tmp_path / "logs" / "sac" / "CollabUR10eSafe-v0_1"
    assert (run / "CollabUR10eSafe-v0.zip").is_file()

    # the Monitor sits outside the ActionRepeat: episode lengths are policy steps
    lines = (run / "0.monitor.csv").read_text().splitlines()[2:]
    lengths = {int(line.split(",")[1]) for line in lines}
    assert lengths == {10}, lengths

    # the safety callback logged its figures
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    ev = EventAccumulator(str(next((tmp_path / "tb" / "CollabUR10eSafe-v0").iterdir())))
    ev.Reload()
    assert {"safety/ep_cost", "safety/ep_min_tank_energy"} <= set(ev.Tags()["scalars"])

    # evaluate takes the model, its environment rebuilt from the env id and env_kwargs
    from agents import EnvConfig, load_model
    from scripts import evaluate

    model, config = load_model(run)
    assert config["source"] == "rl_zoo3" and config["algo"] == "sac"
    assert EnvConfig.from_dict(config["env"]).env_kwargs == {"max_episode_steps": 100}
    # (evaluation runs the registered 10 s episodes: --max-steps keeps this one at 10 steps)
    report = evaluate.main(
        ["--model", str(run), "--episodes", "2", "--no-plot", "--out", str(tmp_path / "eval")]
        + ["--max-steps", "10"]
    )
    s = report["runs"]["filter_on"]["summary"]
    assert s["length_mean"] == 10 and s["qp_failures_total"] == 0
