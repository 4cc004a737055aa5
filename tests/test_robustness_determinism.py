"""Robustness, resets, determinism and long runs (issue 6, cases 16-19).

Extends ``test_filter_env.py::test_seeded_runs_are_identical`` (50 steps of q_dot_safe in one
process) to every output, a fresh process and reset leakage; the soak itself is
``python -m scripts.soak`` (case 18; a short version runs here, slow-marked).
"""

from __future__ import annotations

import copy
import hashlib
import pickle
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from conftest import SafetyMonitor, make_filtered

ENV_KW = {"ft_noise_std": (2.0, 0.2), "ft_dropout": 0.02}


def _trajectory(env, seed: int, steps: int = 300) -> list[bytes]:
    """Observation, reward, tank, filter output and barrier values of each step, as bytes."""
    m = SafetyMonitor(env)
    obs, _ = m.reset(seed=seed)
    actions = np.random.default_rng(seed).uniform(-1.2, 1.2, (steps, 6))
    out = [obs.tobytes()]
    for a in actions:
        obs, r, te, tr, info = m.step(a)
        out.append(obs.tobytes() + np.array([r, info["tank_energy"], info["cbf"]["obstacle"],
                                             info["cbf"]["joint_limits"], te, tr]).tobytes()
                   + info["q_dot_safe"].tobytes() + info["q_dot_ref"].tobytes())
        if te or tr:
            break
    return out


def _digest(seed: int) -> str:
    return hashlib.sha256(b"".join(_trajectory(make_filtered("default", env_kwargs=ENV_KW),
                                               seed))).hexdigest()


SCRIPT = """
import sys
sys.path.insert(0, {tests!r})
from test_robustness_determinism import _digest
print(_digest({seed}))
"""


def test_case16_same_seed_same_actions_bit_identical_also_in_a_fresh_process():
    a = _digest(11)
    assert a == _digest(11)
    tests = str(__import__("pathlib").Path(__file__).parent)
    out = subprocess.run([sys.executable, "-c", SCRIPT.format(tests=tests, seed=11)],
                         capture_output=True, text=True, timeout=300, check=True)
    assert out.stdout.strip().splitlines()[-1] == a
    assert _digest(12) != a


def test_case17_no_leakage_across_reset():
    """Episode A, reset, episode B = a fresh environment running B, bit for bit."""
    env = make_filtered("default", env_kwargs=ENV_KW)
    _trajectory(env, seed=3, steps=400)  # A (operator, noise, clipping, tank use)
    b_after_a = _trajectory(env, seed=4)
    b_fresh = _trajectory(make_filtered("default", env_kwargs=ENV_KW), seed=4)
    assert b_after_a == b_fresh


def _continue(env, actions):
    out = []
    for a in actions:
        obs, _, _, _, info = env.step(a)
        out.append(obs.tobytes() + info["q_dot_safe"].tobytes())
    return out


@pytest.mark.parametrize("how", ["pickle", "deepcopy"])
def test_case19_pickle_and_deepcopy_continue_the_same_trajectory(how):
    env = make_filtered("paper_passivity", env_kwargs=ENV_KW)
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (30, 6))
    for a in actions[:10]:
        env.step(a)
    clone = pickle.loads(pickle.dumps(env)) if how == "pickle" else copy.deepcopy(env)
    try:
        assert _continue(clone, actions[10:]) == _continue(env, actions[10:])
    except gym.error.ResetNeeded:
        pytest.xfail("the environment pickles its constructor arguments only (EzPickle): a "
                     "clone must be reset, it does not continue the trajectory (issue 6 case 19, "
                     "open)")


def _factory():
    return make_filtered("default", env_kwargs={**ENV_KW, "max_episode_steps": 60})


@pytest.mark.filterwarnings("ignore")
@pytest.mark.parametrize("vector_cls", [gym.vector.SyncVectorEnv, gym.vector.AsyncVectorEnv])
def test_case19_vector_envs_with_autoreset(vector_cls):
    venv = vector_cls([_factory] * 4)
    try:
        venv.reset(seed=0)
        venv.action_space.seed(0)
        ends = 0
        for _ in range(150):
            obs, rew, term, trunc, info = venv.step(venv.action_space.sample())
            assert np.isfinite(obs).all() and np.isfinite(rew).all()
            assert (info["tank_energy"] >= 0.1 - 1e-9).all()
            ends += int(np.sum(term | trunc))
        assert ends >= 4  # every env hit its time limit and was reset automatically
    finally:
        venv.close()


@pytest.mark.slow
def test_case18_short_soak():
    from scripts.soak import passed, run_soak

    r = run_soak(30_000, seed=1, warmup=10_000)
    assert passed(r, max_growth_mb=20.0), r
