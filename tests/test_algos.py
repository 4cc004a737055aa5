"""The algorithm registry and ``load_model`` for any SB3-family model (issue 13, ask 4)."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from agents import EnvConfig, algos, make_env, save_run_config  # noqa: E402
from agents.algos import ALGOS, NormalizedModel, algo_class, load_model  # noqa: E402

# short episodes (100 filter steps = 10 policy steps)
CONFIG = EnvConfig(env_kwargs={"max_episode_steps": 100})
OFF_POLICY = {
    "learning_starts": 20,
    "batch_size": 16,
    "buffer_size": 500,
    "policy_kwargs": {"net_arch": [8, 8]},
}
TINY = {
    "sac": OFF_POLICY,
    "td3": OFF_POLICY,
    "tqc": OFF_POLICY,
    "sbx_sac": OFF_POLICY,
    "ppo": {"n_steps": 32, "batch_size": 16, "n_epochs": 1, "policy_kwargs": {"net_arch": [8, 8]}},
}


def _train_tiny(algo: str, run_dir, steps: int = 40):
    """A model of ``algo`` trained ``steps`` steps, saved as a scripts.train run in ``run_dir``."""
    env = make_env(CONFIG, seed=0)
    # a copy: SB3 writes into the policy_kwargs it is given
    model = algo_class(algo)("MlpPolicy", env, seed=0, device="cpu", **copy.deepcopy(TINY[algo]))
    model.learn(steps)
    run_dir.mkdir(parents=True, exist_ok=True)
    model.save(run_dir / "model.zip")
    save_run_config(run_dir / "config.json", {"algo": algo, "env": CONFIG.to_dict()})
    env.close()
    return model


def test_registry_names_and_lazy_import():
    assert {"sac", "ppo", "td3", "tqc", "sbx_sac", "sbx_ppo"} <= set(ALGOS)
    from stable_baselines3 import SAC, TD3

    assert algo_class("sac") is SAC and algo_class("td3") is TD3
    with pytest.raises(ValueError, match="unknown algo 'sacc'"):
        algo_class("sacc")


def test_a_missing_package_names_its_extra(monkeypatch):
    monkeypatch.setitem(ALGOS, "fake", "no_such_rl_package_xyz:Algo")
    monkeypatch.setitem(algos.EXTRAS, "no_such_rl_package_xyz", "fakeextra")
    assert not algos.algo_available("fake")
    with pytest.raises(ImportError, match=r'pip install -e "\.\[fakeextra\]"'):
        algo_class("fake")


def test_one_more_algorithm_is_one_line(monkeypatch):
    monkeypatch.setitem(ALGOS, "sac_alias", "stable_baselines3:SAC")
    from stable_baselines3 import SAC

    assert algo_class("sac_alias") is SAC


def _zoo_available(algo):
    return pytest.param(
        algo,
        marks=pytest.mark.skipif(
            not algos.algo_available(algo), reason=f"{algo}'s package is not installed"
        ),
    )


@pytest.mark.parametrize(
    "algo", ["sac", "ppo", "td3", _zoo_available("tqc"), _zoo_available("sbx_sac")]
)
def test_load_model_of_each_algorithm(algo, tmp_path):
    model = _train_tiny(algo, tmp_path / algo)
    loaded, run_config = load_model(tmp_path / algo)
    assert run_config["algo"] == algo and run_config["source"] == "scripts.train"
    assert type(loaded) is type(model)
    env = make_env(CONFIG, monitor=False)
    obs, _ = env.reset(seed=3)
    for _ in range(3):
        a_ref, _ = model.predict(obs, deterministic=True)
        a, _ = loaded.predict(obs, deterministic=True)
        np.testing.assert_allclose(a, a_ref, rtol=1e-6, atol=1e-6)
        obs, *_ = env.step(a)
    env.close()
    # the zip itself works too; a wrong algo is refused
    assert type(load_model(tmp_path / algo / "model.zip")[0]) is type(model)
    other = "ppo" if algo != "ppo" else "sac"
    with pytest.raises(ValueError, match="was trained with"):
        load_model(tmp_path / algo, algo=other)


def test_load_model_applies_saved_vecnormalize(tmp_path):
    """Contract with --normalize: vecnormalize.pkl beside model.zip normalises the observations
    (obs only, the statistics frozen)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    model = _train_tiny("sac", tmp_path / "run")
    venv = VecNormalize(DummyVecEnv([lambda: make_env(CONFIG, monitor=False)]), norm_reward=True)
    venv.seed(0)
    venv.reset()
    for _ in range(30):  # statistics far from (0, 1)
        venv.step(np.array([venv.action_space.sample()]))
    venv.save(str(tmp_path / "run" / "vecnormalize.pkl"))
    mean, var = venv.obs_rms.mean.copy(), venv.obs_rms.var.copy()
    venv.close()

    loaded, run_config = load_model(tmp_path / "run")
    assert isinstance(loaded, NormalizedModel)
    assert run_config["vecnormalize"].endswith("vecnormalize.pkl")
    assert loaded.vec_normalize.training is False
    assert loaded.observation_space == model.observation_space  # attributes are the model's

    env = make_env(CONFIG, monitor=False)
    obs, _ = env.reset(seed=4)
    env.close()
    expected = np.clip((obs - mean) / np.sqrt(var + 1e-8), -10.0, 10.0)
    a, _ = loaded.predict(obs, deterministic=True)
    a_ref, _ = model.predict(expected, deterministic=True)
    np.testing.assert_allclose(a, a_ref, rtol=1e-6, atol=1e-6)
    a_raw, _ = model.predict(obs, deterministic=True)
    assert not np.allclose(a, a_raw)  # the statistics did change the action
    # frozen: acting does not update them
    np.testing.assert_array_equal(loaded.vec_normalize.obs_rms.mean, mean)


def _zoo_layout(tmp_path, algo, env_id, env_kwargs, model):
    """rl-zoo3's layout: logs/<algo>/<env>_1/<env>.zip and <env>/args.yml."""
    import yaml

    run = tmp_path / "logs" / algo / f"{env_id}_1"
    (run / env_id).mkdir(parents=True)
    model.save(run / f"{env_id}.zip")
    args = {"algo": algo, "env": env_id, "env_kwargs": env_kwargs, "seed": 0}
    (run / env_id / "args.yml").write_text(yaml.dump(args))
    return run


def test_load_model_of_an_rl_zoo3_run(tmp_path):
    model = _train_tiny("td3", tmp_path / "ours")
    run = _zoo_layout(tmp_path, "td3", "CollabUR10eSafe-v0", {"scenario": "paper_obstacle"}, model)
    for path in (run, run / "CollabUR10eSafe-v0.zip"):
        loaded, config = load_model(path)
        assert config["source"] == "rl_zoo3" and config["algo"] == "td3"
        env = EnvConfig.from_dict(config["env"])
        assert env.scenario == "paper_obstacle" and env.use_filter and env.action_repeat == 10
        assert type(loaded) is type(model)
    # another env id: no EnvConfig, the caller gives it
    other = _zoo_layout(tmp_path / "o", "td3", "Pendulum-v1", {}, model)
    assert load_model(other)[1]["env"] is None


def test_load_model_of_a_bare_zip_needs_the_algo(tmp_path):
    model = _train_tiny("sac", tmp_path / "run")
    bare = tmp_path / "bare" / "agent.zip"
    bare.parent.mkdir()
    model.save(bare)
    with pytest.raises(ValueError, match="does not say its algorithm"):
        load_model(bare)
    assert type(load_model(bare, algo="sac")[0]) is type(model)


def test_load_model_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="no model at"):
        load_model(tmp_path / "nonexistent")
    with pytest.raises(FileNotFoundError, match="no model in"):
        load_model(tmp_path)
    (tmp_path / "x.txt").write_text("")
    with pytest.raises(ValueError, match="not a model .zip"):
        load_model(tmp_path / "x.txt")
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "model.zip").write_text("")
    (tmp_path / "r" / "config.json").write_text(json.dumps({"algo": "nope", "env": {}}))
    with pytest.raises(ValueError, match="unknown algo 'nope'"):
        load_model(tmp_path / "r")


def test_train_script_takes_td3(tmp_path):
    from scripts import train as train_script

    out = tmp_path / "td3"
    train_script.main(
        [
            "--algo",
            "td3",
            "--timesteps",
            "40",
            "--out",
            str(out),
            "--env-kwargs",
            '{"max_episode_steps": 100}',
            "--hyperparams",
            json.dumps(OFF_POLICY),
            "--no-progress-bar",
            "--no-tensorboard",
        ]
    )
    model, config = load_model(out)
    assert config["algo"] == "td3" and type(model).__name__ == "TD3"


@pytest.mark.parametrize(
    "algo, params",
    [
        ("sac_lag", {"learning_starts": 50, "batch_size": 32}),
        ("ppo_lag", {"n_steps": 64, "batch_size": 32, "n_epochs": 1}),
    ],
)
def test_the_lagrangian_baselines_train_by_name_and_load_back(algo, params, tmp_path):
    from agents import EnvConfig
    from agents.algos import algo_class
    from agents.training import train

    env = EnvConfig(use_filter=False, env_kwargs={"max_episode_steps": 50})
    model, cfg = train(
        algo,
        100,
        tmp_path,
        env_config=env,
        hyperparams={**params, "cost_limit": 5.0},
        progress_bar=False,
        tensorboard=False,
    )
    cls = algo_class(algo)
    assert isinstance(model, cls) and model.cost_limit == 5.0
    loaded, run_config = load_model(tmp_path)
    assert isinstance(loaded, cls) and run_config["algo"] == algo
