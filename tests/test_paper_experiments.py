"""The paper's experiments (agents.paper, scripts.paper_experiments), shortened: same properties.

One run of the command on every experiment with ``--time-scale 0.5`` (every scheduled time
halved, CBF rates doubled); the properties are re-read from the CSVs it wrote, not taken from the
module's own verdict. Then every check of :data:`agents.paper.CHECKS` is run on a run built to
violate it, and must fail there.
"""

from __future__ import annotations

import csv
import dataclasses
import json

import numpy as np
import pytest
from helpers import run_command

from agents import paper
from envs.human import HandWaypoints, SimulatedHuman
from envs.trajectories import LinearPass
from filters import FilterConfig
from filters.admittance import repulsive_force

TIME_SCALE = 0.5
EPS, D_MIN, DT = 0.1, 0.25, 0.002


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
    for name in paper.EXPERIMENTS:
        png = out / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
        tr = traces[name]
        assert list(tr) == list(paper.COLUMNS)
        for col in tr:
            assert np.all(np.isfinite(tr[col])), (name, col)
        assert np.allclose(np.diff(tr["t"]), DT)
        assert tr["t"][-1] == pytest.approx(paper.spec(name).duration * TIME_SCALE)
        assert summary["experiments"][name]["passed"]
        assert set(summary["experiments"][name]["checks"]) == set(summary["checks"][name])
    assert summary["time_scale"] == TIME_SCALE


def test_the_checks_recomputed_from_the_csv_agree_with_the_command(run):
    traces, summary = run[2], run[3]
    for name in paper.EXPERIMENTS:
        s = _summary(name, traces[name])
        assert s["checks"] == summary["experiments"][name]["checks"], name


def test_new_columns_are_what_they_say(run):
    traces = run[2]
    # tip_distance is ||p - p_obs|| of the tip columns; the whole arm is never farther
    for name in ("obstacle", "passivity"):
        tr = traces[name]
        sc = paper.scenario_for(name, TIME_SCALE)
        obs = np.array([sc.obstacle.pos_vel(float(t))[0] for t in tr["t"]])
        tip = np.column_stack([tr["tip_x"], tr["tip_y"], tr["tip_z"]])
        np.testing.assert_allclose(np.linalg.norm(tip - obs, axis=1), tr["tip_distance"], atol=1e-5)
        assert np.all(tr["distance"] <= tr["tip_distance"] + 1e-5)
    # the potential's force of each step is the filter's formula at the tip of the step before
    tr, cfg = traces["passivity"], paper.spec("passivity").config
    sc = paper.scenario_for("passivity", TIME_SCALE)
    for k in range(1, tr["t"].size, 97):
        p = np.array([tr["tip_x"][k - 1], tr["tip_y"][k - 1], tr["tip_z"][k - 1]])
        o = sc.obstacle.pos_vel(float(tr["t"][k - 1]))[0]
        F = repulsive_force(p, o, cfg["K_rep"], 0.5)
        assert np.linalg.norm(F) == pytest.approx(tr["repulsive_force"][k], rel=1e-3, abs=1e-4)
    # cap_discarded: T(k-1) + F_e . x_dot dt - T(k), summed (guided: the tank hits its cap)
    tr = traces["guided"]
    T_prev = np.concatenate([[1.0], tr["tank_energy"][:-1]])
    lost = np.cumsum(T_prev + tr["port_power"] * DT - tr["tank_energy"])
    np.testing.assert_allclose(tr["cap_discarded"], lost, atol=1e-4)
    assert tr["cap_discarded"][-1] > 1.0 and np.all(np.diff(tr["cap_discarded"]) >= -1e-6)


def test_guided_returns_to_the_goal_after_the_operator_lets_go(run):
    tr = run[2]["guided"]
    held = tr["human_active"] > 0
    grab, release = np.flatnonzero(held)[0], np.flatnonzero(held)[-1]
    assert tr["force_norm"][held].max() > 10.0  # the operator pulled
    assert tr["force_norm"][~held].max() < 0.5  # free motion before and after
    assert tr["h_pos"][held].min() < tr["h_pos"][grab - 1] - 0.1  # moved away from the grab
    assert tr["h_pos"][-1] - tr["h_pos"][release] > 0.1  # then came back
    assert abs(tr["h_pos"][-1]) < 0.01
    assert np.all(tr["h_pos"] <= 0.0)


def test_obstacle_keeps_d_min_and_resumes_to_the_goal(run):
    tr = run[2]["obstacle"]
    assert tr["distance"].min() >= D_MIN - 0.01
    assert tr["distance"].min() < D_MIN + 0.05  # the obstacle did come into play
    i = int(np.argmin(tr["distance"]))
    assert tr["h_pos"][i:].min() < tr["h_pos"][i - int(0.5 / DT)]  # pushed off its way
    assert abs(tr["h_pos"][-1]) < 0.01
    assert np.all(tr["human_active"] == 0)


def test_passivity_the_moving_potential_drains_the_tank_to_eps(run):
    tr = run[2]["passivity"]
    T = tr["tank_energy"]
    k_in = int(np.argmax(tr["tip_distance"] < 0.5))  # the tip enters D*
    k_eps = int(np.argmax(T <= EPS + 1e-3))
    assert 0 < k_in < k_eps
    assert tr["repulsive_force"][k_in - 1] == 0.0 and tr["repulsive_force"].max() > 5.0
    assert T[k_in - 1] > 0.9  # full when the potential starts
    # no cap: the tank is exactly T(0) + the operator's work, and it was the potential's work
    np.testing.assert_allclose(T, 1.0 + np.cumsum(tr["port_power"]) * DT, atol=1e-4)
    assert tr["cap_discarded"][-1] == 0.0 and T.max() < 5.0
    pot = tr["potential_power"][k_in : k_eps + 1].sum() * DT
    op = tr["port_power"][k_in : k_eps + 1].sum() * DT
    assert op == pytest.approx(T[k_eps] - T[k_in - 1], abs=1e-3) and op < -0.8
    assert pot >= 0.95 * -op
    # the obstacle was moving while the tank fell, and the QP changed nothing but via the row
    sc = paper.scenario_for("passivity", TIME_SCALE)
    assert np.linalg.norm(sc.obstacle.pos_vel(float(tr["t"][k_eps]))[1]) > 0.05
    assert tr["correction"][tr["passivity_active"] == 0].max() < 1e-9
    # the floor holds, the row binds only there
    assert T.min() >= EPS - 1e-9
    act = tr["passivity_active"] > 0
    assert act.sum() > 100 and np.all(np.concatenate([[1.0], T[:-1]])[act] < EPS + 0.01)
    assert tr["distance"].min() >= D_MIN - 0.01


def test_without_the_tank_the_energy_goes_below_zero(run):
    traces = run[2]
    tr, ref = traces["no_tank"], traces["passivity"]
    assert tr["tank_energy"].min() < 0.0
    assert tr["passivity_active"].sum() == 0
    # identical until the tank reaches eps: the row is the only difference
    k = int(np.argmax(ref["passivity_active"] > 0))
    assert k > 0
    np.testing.assert_allclose(tr["tank_energy"][: k - 1], ref["tank_energy"][: k - 1], atol=1e-9)
    # what it gave out the potential had pushed: its work covers the energy given out
    pot = tr["potential_power"].sum() * DT
    assert pot >= 0.95 * tr["energy_to_operator"].max()


def test_passivity_capped_drains_through_the_cap(run):
    tr = run[2]["passivity_capped"]
    assert tr["tank_energy"].min() >= EPS - 1e-9 and tr["tank_energy"].min() < EPS + 0.05
    assert tr["cap_discarded"][-1] > 1.0  # what the operator put in and the cap threw away
    # a static potential gives back what was stored: its net work is not what drained the tank
    assert tr["potential_power"].sum() * DT < 0.5


def test_table_lists_every_experiment(run):
    s = run[3]["experiments"]
    table = paper.format_table(s[n] for n in paper.EXPERIMENTS)
    assert all(n in table for n in paper.EXPERIMENTS) and "FAILED" not in table


# ------------------------------------------------------------------------------------------
# every check can fail: each one on a run built to violate it
# ------------------------------------------------------------------------------------------
def _summary(name, trace, scenario=None, **overrides):
    cfg = paper.filter_config(name, DT, FilterConfig().qd_max, TIME_SCALE, **overrides)
    sc = scenario or paper.scenario_for(name, TIME_SCALE)
    return paper.summarize(name, trace, cfg, sc)


def _scene(name, **changes):
    return dataclasses.replace(paper.scenario_for(name, TIME_SCALE), **changes)


def _with_window(sc, **changes):
    (w,) = sc.human.windows
    return dataclasses.replace(
        sc, human=dataclasses.replace(sc.human, windows=(dataclasses.replace(w, **changes),))
    )


def _obstacle_lifted():
    o = paper.scenario_for("obstacle", TIME_SCALE).obstacle
    up = np.array([0.0, 0.0, 0.35])
    return _scene("obstacle", obstacle=LinearPass(o.start + up, o.end + up, o.t_start, o.t_end))


def _obstacle_fast():
    o = paper.scenario_for("passivity", TIME_SCALE).obstacle
    t_end = o.t_start + (o.t_end - o.t_start) / 4
    return _scene("passivity", obstacle=LinearPass(o.start, o.end, o.t_start, t_end))


def _hand_to(sc, stop_distance=None, points=None):
    (w,) = sc.human.windows
    if points is not None:
        return _with_window(sc, path=HandWaypoints(points=points, segment=w.path.segment))
    return _with_window(sc, path=dataclasses.replace(w.path, stop_distance=stop_distance))


def _run(name, scenario=None, env_kwargs=None, **overrides):
    r = paper.run_experiment(name, TIME_SCALE, scenario, env_kwargs, **overrides)
    return r.summary


def _as(name, source, **overrides):
    """The trace of experiment ``source`` (its own scene and config) judged as ``name``."""
    r = paper.run_experiment(source, TIME_SCALE, **overrides)
    return paper.summarize(name, r.trace, r.config, r.scenario)


def _edited(name, edit):
    """A real run of ``name`` with its trace edited by ``edit(trace)``."""
    r = paper.run_experiment(name, TIME_SCALE)
    tr = {k: v.copy() for k, v in r.trace.items()}
    edit(tr)
    return paper.summarize(name, tr, r.config, r.scenario)


def _bind_early(tr):
    tr["passivity_active"][10:60] = 1.0  # the row said binding with the tank full


g_sc = paper.scenario_for("guided", TIME_SCALE)


# builders used by several checks (run once: the test caches by builder)
def _no_goal_obstacle():
    return _run("obstacle", goal_task=False)


def _lifted_obstacle():
    return _run("obstacle", _obstacle_lifted())


def _no_potential():
    return _run("passivity", K_rep=0.0)


def _passivity_as_no_tank():
    return _as("no_tank", "passivity")


def _capped_uncapped():
    return _run("passivity_capped", T_max=50.0)


#: (experiment, check) -> a run built to violate it (a callable returning its summary)
VIOLATIONS = {
    ("guided", "operator_pulled_>10N"): lambda: _run(
        "guided", _scene("guided", human=SimulatedHuman())
    ),
    ("guided", "free_motion_F/T<0.5N"): lambda: _run(
        "guided", env_kwargs={"ft_bias": [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]}
    ),
    ("guided", "h_pos_fell_>0.1_below_grab"): lambda: _run(
        "guided", _hand_to(g_sc, points=np.array([g_sc.goal]))
    ),
    ("guided", "h_pos_rose_>0.1_after_release"): lambda: _run(
        "guided", _with_window(g_sc, t_end=20.0)
    ),
    ("guided", "|h_pos_final|<0.01"): lambda: _run("guided", goal_task=False),
    ("obstacle", "resting_tool_within_D_min"): _lifted_obstacle,
    ("obstacle", "d_min>=D_min-1cm"): lambda: _run("obstacle", slack_weight_obstacle=1e-3),
    ("obstacle", "h_pos_fell_>0.1_after_entry"): _lifted_obstacle,
    ("obstacle", "h_pos_rose_>0.1_after_closest"): _no_goal_obstacle,
    ("obstacle", "|h_pos_final|<0.01"): _no_goal_obstacle,
    ("passivity", "repulsion_>5N_from_0"): _no_potential,
    ("passivity", "tank_fell_to_eps_after_entry"): _no_potential,
    ("passivity", "potential_paid_>=90%_of_drain"): lambda: _as("passivity", "passivity_capped"),
    ("passivity", "T_min>=eps"): lambda: _as("passivity", "no_tank"),
    ("passivity", "row_binds_only_at_eps"): lambda: _edited("passivity", _bind_early),
    ("passivity", "cap_discarded_0J"): lambda: _run("passivity", T_max=1.0),
    ("passivity", "QP_passed_the_admittance"): lambda: _run("passivity", _obstacle_fast()),
    ("passivity", "d_min>=D_min-1cm"): lambda: _run(
        "passivity",
        _hand_to(paper.scenario_for("passivity", TIME_SCALE), stop_distance=0.1),
        slack_weight_obstacle=1e-6,
    ),
    ("no_tank", "repulsion_>5N_from_0"): lambda: _run("no_tank", K_rep=0.0),
    ("no_tank", "tank_went_below_0"): _passivity_as_no_tank,
    ("no_tank", "potential_paid_>=90%_of_drain"): lambda: _as(
        "no_tank", "passivity_capped", use_tank=False
    ),
    ("no_tank", "row_never_binds"): _passivity_as_no_tank,
    ("passivity_capped", "repulsion_>5N_from_0"): lambda: _run("passivity_capped", K_rep=0.0),
    ("passivity_capped", "tank_fell_to_eps"): _capped_uncapped,
    ("passivity_capped", "T_min>=eps"): lambda: _run("passivity_capped", use_tank=False),
    ("passivity_capped", "cap_discarded_>0.1J"): _capped_uncapped,
}
_BUILT: dict = {}


def test_every_check_has_a_run_that_violates_it():
    listed = {(n, c) for n in paper.EXPERIMENTS for c in paper.CHECKS[paper.spec(n).kind]}
    assert listed == set(VIOLATIONS)


@pytest.mark.parametrize(("name", "check"), sorted(VIOLATIONS))
def test_each_check_fails_on_a_run_that_violates_it(name, check):
    build = VIOLATIONS[(name, check)]
    if build not in _BUILT:
        _BUILT[build] = build()
    s = _BUILT[build]
    assert s["checks"][check] is False, s["checks"]


def test_a_check_on_a_quantity_the_run_lacks_fails():
    """No grab, no entry into D*: the quantities are NaN and the checks that read them fail."""
    r = paper.run_experiment("passivity", TIME_SCALE, K_rep=0.0)
    tr = dict(r.trace, tip_distance=np.full_like(r.trace["t"], 2.0))
    s = paper.summarize("passivity", tr, r.config, r.scenario)
    assert np.isnan(s["tank_at_entry_J"])
    assert not s["checks"]["repulsion_>5N_from_0"]
    assert not s["checks"]["tank_fell_to_eps_after_entry"]
    assert not s["checks"]["potential_paid_>=90%_of_drain"]


def test_bad_names_are_rejected():
    with pytest.raises(ValueError, match="unknown experiment 'nope'"):
        paper.spec("nope")
    r = run_command("scripts.paper_experiments", "--out", "/tmp/unused", "nope")
    assert r.returncode == 2 and "unknown experiment(s) ['nope']" in r.stderr
    r = run_command("scripts.paper_experiments", "--out", "/tmp/unused", "--filter-config", "[1]")
    assert r.returncode == 2
    with pytest.raises(ValueError, match="time_scale"):
        paper.run_experiment("guided", time_scale=0.0)


def test_passivity_scene_the_obstacle_walks_in_and_the_operator_holds_near_it():
    sc = paper.scenario_for("passivity")
    assert sc.name == "paper_passivity_moving"
    (w,) = sc.human.windows
    x0 = np.array([0.541, 0.174, 0.447])
    o0, v = sc.obstacle.pos_vel(0.5 * (sc.obstacle.t_start + sc.obstacle.t_end))
    assert 0.04 < np.linalg.norm(v) < 0.06 and float(v @ (x0 - o0)) > 0  # towards the tool
    assert np.linalg.norm(sc.obstacle.pos_vel(0.0)[0] - x0) > 0.8  # starts beyond D*
    assert 0.45 < np.linalg.norm(sc.obstacle.pos_vel(20.0)[0] - x0) < 0.55
    assert w.t_end > sc.duration  # held to the end
    assert D_MIN + 0.05 < w.path.stop_distance < 0.5


def test_passivity_capped_scene_goes_towards_the_obstacle_and_back():
    sc = paper.scenario_for("passivity_capped")
    assert sc.name == "paper_passivity"
    (w,) = sc.human.windows
    o, _ = sc.obstacle.pos_vel(0.0)
    x0 = np.array([0.54, 0.17, 0.45])
    p = w.path
    target = p.hand(p.approach + 0.5 * p.hold, x0, o)
    assert np.linalg.norm(target - o) == pytest.approx(p.stop_distance)
    np.testing.assert_allclose(p.hand(p.approach + p.hold + p.back + 1.0, x0, o), x0)
    assert w.t_start + p.approach + p.hold + p.back < w.t_end  # back before the release
    half = paper.scenario_for("passivity_capped", 0.5)
    assert half.human.windows[0].t_end == pytest.approx(0.5 * w.t_end)
    assert half.human.windows[0].path.back == pytest.approx(0.5 * p.back)
