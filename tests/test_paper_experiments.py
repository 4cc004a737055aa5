"""The paper's experiments (agents.paper, scripts.paper_experiments), shortened: same properties.

One run of the command on all four experiments with ``--time-scale 0.5`` (every scheduled time
halved, CBF rates doubled); the properties are re-read from the CSVs it wrote, not taken from the
module's own verdict.
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from helpers import run_command

from agents import paper

TIME_SCALE = 0.5
EPS, D_MIN = 0.1, 0.25


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    code = run_command(
        "scripts.paper_experiments", "--out", str(out), "--time-scale", str(TIME_SCALE)
    ).returncode
    traces = {}
    for name in paper.EXPERIMENTS:
        with (out / f"{name}.csv").open() as f:
            rows = list(csv.DictReader(f))
        traces[name] = {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}
    summary = json.loads((out / "summary.json").read_text())
    return out, code, traces, summary


def test_command_writes_one_figure_and_one_csv_per_experiment(run):
    out, code, traces, summary = run
    assert code == 0
    for name in ("guided", "obstacle", "passivity", "no_tank"):
        png = out / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
        tr = traces[name]
        for col in ("t", "h_pos", "force_norm", "distance", "tank_energy"):
            assert col in tr and np.all(np.isfinite(tr[col])), (name, col)
        assert np.allclose(np.diff(tr["t"]), 0.002)
        assert tr["t"][-1] == pytest.approx(paper.spec(name).duration * TIME_SCALE)
        assert summary["experiments"][name]["passed"]
    assert summary["time_scale"] == TIME_SCALE


def test_guided_returns_to_the_goal_after_the_operator_lets_go(run):
    tr = run[2]["guided"]
    held = tr["human_active"] > 0
    assert tr["force_norm"][held].max() > 10.0  # the operator pulled
    assert tr["force_norm"][~held].max() < 0.5  # free motion before and after
    release = tr["t"][held][-1]
    after = tr["t"] > release
    assert tr["h_pos"][held].min() < -0.1 and tr["h_pos"][after][0] < -0.1  # moved away
    assert abs(tr["h_pos"][-1]) < 0.01  # back at the goal
    assert np.all(tr["h_pos"] <= 0.0)


def test_obstacle_keeps_d_min_and_resumes_to_the_goal(run):
    tr = run[2]["obstacle"]
    assert tr["distance"].min() >= D_MIN - 0.01
    assert tr["distance"].min() < D_MIN + 0.05  # the obstacle did come into play
    i = int(np.argmin(tr["distance"]))
    assert tr["h_pos"][i:].min() < tr["h_pos"][i - int(0.5 / 0.002)]  # pushed off its way
    assert abs(tr["h_pos"][-1]) < 0.01
    assert np.all(tr["human_active"] == 0)


def test_passivity_tank_falls_to_eps_and_stays_above(run):
    tr = run[2]["passivity"]
    assert tr["repulsive_force"].max() > 5.0  # the operator felt the repulsion
    assert tr["tcp_obstacle_distance"].min() < 0.5  # inside D*
    assert tr["tank_energy"].min() >= EPS - 1e-9
    assert tr["tank_energy"].min() - EPS <= 0.05
    assert tr["passivity_active"].sum() > 0
    assert tr["distance"].min() >= D_MIN - 0.01


def test_without_the_tank_the_energy_goes_below_zero(run):
    traces = run[2]
    tr, ref = traces["no_tank"], traces["passivity"]
    assert tr["tank_energy"].min() < 0.0
    assert tr["passivity_active"].sum() == 0
    # identical until the tank reaches eps: the constraint is the only difference
    k = int(np.argmax(ref["passivity_active"] > 0))
    assert k > 0
    np.testing.assert_allclose(tr["tank_energy"][: k - 1], ref["tank_energy"][: k - 1], atol=1e-9)


def test_table_lists_every_experiment(run):
    s = run[3]["experiments"]
    table = paper.format_table(s[n] for n in paper.EXPERIMENTS)
    assert all(n in table for n in paper.EXPERIMENTS) and "FAILED" not in table


def test_unknown_experiment_names_are_rejected():
    with pytest.raises(ValueError, match="unknown experiment 'nope'"):
        paper.spec("nope")
    r = run_command("scripts.paper_experiments", "--out", "/tmp/unused", "nope")
    assert r.returncode == 2 and "unknown experiment(s) ['nope']" in r.stderr
    with pytest.raises(ValueError, match="time_scale"):
        paper.run_experiment("guided", time_scale=0.0)


def test_passivity_scene_goes_towards_the_obstacle_and_back():
    sc = paper.scenario_for("passivity")
    (w,) = sc.human.windows
    o, _ = sc.obstacle.pos_vel(0.0)
    x0 = np.array([0.54, 0.17, 0.45])
    p = w.path
    target = p.hand(p.approach + 0.5 * p.hold, x0, o)
    assert np.linalg.norm(target - o) == pytest.approx(p.stop_distance)
    np.testing.assert_allclose(p.hand(p.approach + p.hold + p.back + 1.0, x0, o), x0)
    assert w.t_start + p.approach + p.hold + p.back < w.t_end  # back before the release
    half = paper.scenario_for("passivity", 0.5)
    assert half.human.windows[0].t_end == pytest.approx(0.5 * w.t_end)
    assert half.human.windows[0].path.back == pytest.approx(0.5 * p.back)
