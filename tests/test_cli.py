"""Headless GL selection, the first-compile notice, and bad input to scripts.demo and
scripts.evaluate: one line on stderr, exit code 2, nothing written (issue 13, asks 1 and 6)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import types
from pathlib import Path

import pytest

from scripts import _gl
from scripts import demo as demo_script
from scripts import evaluate as evaluate_script

ROOT = Path(__file__).resolve().parents[1]


def _usage_error(capsys, main, argv) -> str:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--scenario", "nope"], "unknown scenario 'nope'; choose from"),
        (["--policy", "nope"], "unknown policy 'nope'"),
        (["--seconds", "-1"], "--seconds must be in (0, 3600]"),
        (["--seed", "x"], "argument --seed: invalid int value"),
        (["--render", "no/such/dir/x.png"], "--render: the directory of"),
        (["--gif", "no/such/dir/x.gif"], "--gif: the directory of"),
        (["--figure", "no/such/dir/x.png"], "--figure: the directory of"),
    ],
)
def test_demo_bad_input(capsys, in_tmp_dir, argv, message):
    err = _usage_error(capsys, demo_script.main, argv)
    assert err.startswith("python -m scripts.demo: error: ") and message in err
    assert list(in_tmp_dir.iterdir()) == []


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--model", "/nonexistent"], "--model: no model at /nonexistent"),
        (["--policy", "nope"], "unknown policy 'nope'"),
        (["--policy", "goal_p", "--scenario", "nope"], "unknown scenario 'nope'"),
        (["--policy", "goal_p", "--episodes", "0"], "--episodes must be >= 1"),
        (["--policy", "goal_p", "--filter-config", "{bad"], "--filter-config: not valid JSON"),
        (["--policy", "goal_p", "--filter-config", '{"D_min": -1}'], "FilterConfig.D_min = -1"),
        (["--policy", "goal_p", "--filter-config", '{"nope": 1}'], "nope"),
        (["--policy", "goal_p", "--env-config", '{"scenaro": "x"}'], "unknown EnvConfig keys"),
        (["--policy", "goal_p", "--env-config", "missing.json"], "--env-config: no such file"),
        (
            ["--policy", "goal_p", "--env-config", '{"env_kwargs": {"ft_dropuot": 0.1}}'],
            "did you mean 'ft_dropout'?",
        ),
        (["--training-curves", "no_such_run"], "--training-curves: no run directory"),
    ],
)
def test_evaluate_bad_input(capsys, in_tmp_dir, argv, message):
    err = _usage_error(capsys, evaluate_script.main, [*argv, "--out", "out"])
    assert err.startswith("python -m scripts.evaluate: error: ") and message in err, err
    assert not (in_tmp_dir / "out").exists()


def test_evaluate_a_foreign_model_needs_env_config(capsys, in_tmp_dir):
    pytest.importorskip("stable_baselines3")
    import gymnasium as gym
    import yaml
    from stable_baselines3 import PPO

    run = in_tmp_dir / "logs" / "ppo" / "Pendulum-v1_1"
    (run / "Pendulum-v1").mkdir(parents=True)
    PPO("MlpPolicy", gym.make("Pendulum-v1"), n_steps=64).save(run / "Pendulum-v1.zip")
    (run / "Pendulum-v1" / "args.yml").write_text(yaml.dump({"algo": "ppo", "env": "Pendulum-v1"}))
    err = _usage_error(capsys, evaluate_script.main, ["--model", str(run), "--out", "out"])
    assert "trained on Pendulum-v1, not one of ours: give the environment with --env-config" in err
    assert not (in_tmp_dir / "out").exists()


def test_bad_input_prints_no_traceback_in_a_real_process(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    for args in (
        ["scripts.evaluate", "--model", "/nonexistent"],
        ["scripts.demo", "--scenario", "nope"],
    ):
        done = subprocess.run(
            [sys.executable, "-m", *args],
            cwd=tmp_path,
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert done.returncode == 2 and done.stdout == ""
        assert len(done.stderr.splitlines()) == 1, done.stderr
    assert list(tmp_path.iterdir()) == []


# --- headless GL ------------------------------------------------------------------------------


def test_select_gl_keeps_the_users_choice_and_a_display(monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "egl")
    assert _gl.select_gl() == "egl"
    monkeypatch.delenv("MUJOCO_GL")
    monkeypatch.setattr(_gl, "headless", lambda: False)
    assert _gl.select_gl() == ""
    assert "MUJOCO_GL" not in os.environ


def test_select_gl_headless(monkeypatch):
    import mujoco  # noqa: F401 - loaded, as in any process that has made an environment

    monkeypatch.delenv("MUJOCO_GL")
    monkeypatch.setattr(_gl, "headless", lambda: True)
    assert _gl.select_gl() is None  # mujoco is loaded in this process: too late to choose
    monkeypatch.delitem(sys.modules, "mujoco")  # as in a fresh process (restored afterwards)
    tried = []
    monkeypatch.setattr(_gl, "backend_works", lambda b: tried.append(b) or b == "osmesa")
    assert _gl.select_gl() == "osmesa" and os.environ["MUJOCO_GL"] == "osmesa"
    assert tried == ["egl", "osmesa"]  # egl first
    monkeypatch.delenv("MUJOCO_GL")
    monkeypatch.setattr(_gl, "backend_works", lambda b: False)
    assert _gl.select_gl() is None and "MUJOCO_GL" not in os.environ


def test_select_gl_in_a_fresh_headless_process():
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY")}
    env.pop("WAYLAND_DISPLAY", None)
    env["PYTHONPATH"] = str(ROOT)
    code = "from scripts._gl import select_gl; print(select_gl())"
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300
    )
    chosen = out.stdout.strip()
    if chosen == "None" and not os.environ.get("CI"):
        pytest.skip("neither egl nor osmesa renders here: " + _gl.NO_GL_MESSAGE)
    assert chosen in _gl.HEADLESS_BACKENDS
    assert _gl.backend_works(chosen)


def test_human_rendering_without_a_display_is_a_clear_error(monkeypatch):
    import gymnasium as gym

    import envs  # noqa: F401

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    env = gym.make("CollabUR10e-v0", render_mode="human")
    with pytest.raises(RuntimeError, match="needs a display"):
        env.reset(seed=0)
    env.close()


# --- the first compile says so -----------------------------------------------------------------


def test_the_env_says_when_it_compiles_its_kernels(tmp_path, monkeypatch, capsys):
    import envs.collab_ur10e as m

    src = tmp_path / "_kernels.py"
    src.write_text("")
    fake = types.SimpleNamespace(__file__=str(src), kernels=lambda: None)
    monkeypatch.setattr(m, "_kernels", fake)
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    assert m._load_kernels() is None
    assert "compiling the environment's kernels, once" in capsys.readouterr().err
    (tmp_path / "__pycache__").mkdir()
    (tmp_path / "__pycache__" / "_kernels.update_state-1.py311.nbi").write_text("")
    m._load_kernels()
    assert capsys.readouterr().err == ""  # a cache newer than the source: no notice
    os.utime(src, (src.stat().st_mtime + 10, src.stat().st_mtime + 10))  # the source edited
    m._load_kernels()
    assert "compiling" in capsys.readouterr().err


def test_env_config_file(tmp_path):
    # --env-config takes a run's config.json (its "env" section) as well as an EnvConfig
    path = tmp_path / "config.json"
    path.write_text(json.dumps({"algo": "sac", "env": {"scenario": "paper_obstacle"}}))
    assert evaluate_script._env_config_arg(str(path)) == {"scenario": "paper_obstacle"}
    assert evaluate_script._env_config_arg('{"action_repeat": 5}') == {"action_repeat": 5}


def test_demo_figure_plots_the_persons_regions_and_the_tank(tmp_path, capsys):
    rows = demo_script.main(
        ["--scenario", "human_collab", "--seconds", "0.2", "--figure", str(tmp_path / "d.png")]
    )
    assert [r["filter"] for r in rows] == [True, False]
    assert all(0 < r["min_person_distance"] < 2.0 for r in rows)  # a person in the scene
    out = capsys.readouterr().out
    assert "person" in out and f"figure: {tmp_path / 'd.png'}" in out
    from PIL import Image

    assert Image.open(tmp_path / "d.png").size[0] > 1000  # two columns
