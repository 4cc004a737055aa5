"""The table rows (FilterConfig.table_margin) in the compiled step against the general path with
the barriers' numpy oracles, and unusual table fields. No timing here (scripts/benchmark.py)."""

from __future__ import annotations

import dataclasses
import math
import pickle

import numpy as np
import pytest
from helpers import assert_same_step, oracle_filter, random_states

from filters import FilterInputError, SafetyFilter, _kernels

BUILD, TABLE_MIN = _kernels.kernels().build_step, _kernels.kernels().table_minimum

TABLE_CONFIGS = {
    "default": {"table_margin": 0.02},
    "goal_alphas": {
        "table_margin": 0.02,
        "goal_task": True,
        "alpha_obstacle": 2.0,
        "alpha_table": 3.0,
        "alpha_goal": 3.0,
    },
    # the tank near its floor: the passivity row binds with the table rows active
    "low_tank": {"table_margin": 0.01, "T0": 0.105, "alpha_table": 0.5},
    "hard_table_qdd": {"table_margin": 0.0, "slack_weight_table": math.inf, "qdd_max": (20.0,) * 6},
    "no_tank": {"table_margin": 0.02, "use_tank": False, "anti_windup": False},
    "stale_detection": {"table_margin": 0.02, "wrench_stale_steps": 2},
    "piqp": {"table_margin": 0.02, "solver": "piqp", "goal_task": True},
}


def _table_states(seed: int, steps: int, c: int = 6):
    """test_kernels._states with table points around the table top: heights from 5 cm below
    to 15 cm above it (every fourth state 1 m higher), random z Jacobians, so that the rows
    are often active."""
    rng = np.random.default_rng(1000 + seed)
    for i, (s, q_nom) in enumerate(random_states(seed, steps)):
        s.table_height = float(rng.uniform(-0.05, 0.05))
        z = s.table_height + rng.uniform(-0.05, 0.15, c) + (1.0 if i % 4 == 3 else 0.0)
        s.table_points = np.column_stack([rng.uniform(-1, 1, (c, 2)), z])
        s.table_point_jacobians = rng.normal(0.0, 0.3, (c, 3, 6))
        yield s, q_nom


def _table_active(f) -> bool:
    """A table row of the last QP binds at the filter's command (or needs slack)."""
    asm = f._assembler
    rows = dict((name, r) for name, r, _ in asm.layout.families)["table"]
    r = f.last_report
    g = asm.G[rows, : f.n] @ r.q_dot_safe - asm.h[rows]
    return bool(g.max() > -1e-6) or r.slack["table"] > 1e-9


@pytest.mark.parametrize("name", list(TABLE_CONFIGS))
def test_compiled_step_with_table_rows_equals_the_numpy_oracle(name):
    """Command, report (cbf["table"], slack["table"], ...), tank, admittance and QP of the
    compiled step against the general path with the numpy oracles, on the same random states."""
    fast, ref = SafetyFilter(**TABLE_CONFIGS[name]), oracle_filter(**TABLE_CONFIGS[name])
    n_table = n_both = n_tank = 0
    for s, q_nom in _table_states(3, 120):
        u_fast, u_ref = fast.step(s, q_nom), ref.step(s, q_nom)
        assert fast._packed[1] and not ref._packed[1]
        assert_same_step(fast, ref, u_fast, u_ref)
        assert "table" in fast.last_report.cbf and "table" in fast.last_report.slack
        if not ref.last_report.fallback:
            table = _table_active(ref)
            n_table += table
            n_tank += ref.last_report.passivity_active
            n_both += table and ref.last_report.passivity_active
        h_table = float(np.minimum.reduce(ref.barriers["table"].compute_barrier(s)))
        assert fast.evaluate(s)[0]["table"] == pytest.approx(h_table, abs=1e-15)
    assert fast.n_qp_failures == ref.n_qp_failures
    assert n_table > 30  # the table rows were active
    if name == "low_tank":  # the tank near its floor: the passivity row binds too
        assert n_tank > 3 and n_both > 0


def test_table_minimum_equals_numpy():
    rng = np.random.default_rng(4)
    for c in (1, 3, 8):
        tp = rng.normal(size=(c, 3))
        th = float(rng.normal())
        assert TABLE_MIN(tp, th, 0.02) == float(np.minimum.reduce(tp[:, 2] - (th + 0.02)))
        tp[rng.integers(c), 2] = np.nan
        assert math.isnan(TABLE_MIN(tp, th, 0.02))


def _odd_records(s):
    """Records the fast path leaves to the general path (no compiled signature, or not the
    common case), each with the general path's answer the same as for ``s``'s values."""
    tp, tj = s.table_points, s.table_point_jacobians
    return [
        dataclasses.replace(s, table_points=tp.astype(np.float32)),
        dataclasses.replace(s, table_points=np.asfortranarray(tp)),
        dataclasses.replace(s, table_point_jacobians=tj.astype(np.float32)),
        dataclasses.replace(s, table_point_jacobians=np.asfortranarray(tj)),
        dataclasses.replace(s, table_height=np.array(s.table_height)),
        dataclasses.replace(s, table_points=list(map(list, tp))),
    ]


def test_unusual_table_fields_are_converted():
    """Arrays of another type or layout, a table height that is not a float: converted, the
    same answer, nothing compiled mid-run; a changed number of table points: a new layout."""
    s, q_nom = next(_table_states(2, 1))
    u_ref = SafetyFilter(table_margin=0.02).step(s, q_nom)
    for i, odd in enumerate(_odd_records(s)):
        f = SafetyFilter(table_margin=0.02)
        n_sigs = len(BUILD.signatures)
        if i == 5:  # a list: refused, as before
            with pytest.raises(FilterInputError, match="table shapes"):
                f.step(odd, q_nom)
            continue
        u = f.step(odd, q_nom)
        assert len(BUILD.signatures) == n_sigs
        np.testing.assert_allclose(u, u_ref, rtol=1e-6, atol=1e-6)
    f, ref = SafetyFilter(table_margin=0.02), oracle_filter(table_margin=0.02)
    for c in (6, 3, 3, 7):
        s, q_nom = next(_table_states(c, 1, c=c))
        u = f.step(s, q_nom)
        assert f._packed.rows[1] == c and f._packed.asm is f._assembler
        np.testing.assert_allclose(u, ref.step(s, q_nom), rtol=1e-9, atol=1e-11)


@pytest.mark.parametrize(
    "field, value",
    [
        ("table_points", np.full((6, 3), np.nan)),
        ("table_point_jacobians", np.full((6, 3, 6), np.inf)),
        ("table_height", math.nan),
    ],
)
def test_non_finite_table_fields_fall_back_as_before(field, value):
    s, q_nom = next(_table_states(1, 1))
    s = dataclasses.replace(s, **{field: value})
    f, ref = SafetyFilter(table_margin=0.02), oracle_filter(table_margin=0.02)
    np.testing.assert_array_equal(f.step(s, q_nom), np.zeros(6))
    ref.step(s, q_nom)
    assert f.last_report.qp_status == ref.last_report.qp_status == f"non_finite_state: {field}"
    assert f.last_report.fallback


def test_the_filtered_env_with_table_rows_equals_the_numpy_oracle(monkeypatch):
    """The wrapper's filter with table rows (its records from robot_state(table_points=True)),
    every step the same as the numpy oracles', and evaluate's table value the numpy one."""
    import gymnasium as gym

    import envs  # noqa: F401  (registers CollabUR10e-v0)
    from filters import FilterConfig, TankCBFSafetyFilter

    cfg = FilterConfig(table_margin=0.02)
    env = TankCBFSafetyFilter(gym.make("CollabUR10e-v0"), cfg)
    env.reset(seed=1)
    f, ref = env.filter, oracle_filter(config=cfg)
    n_steps, step = [], f.step

    def checked_step(state, q_nom):
        u = step(state, q_nom)
        assert_same_step(f, ref, u, ref.step(state, q_nom))
        h = float(np.minimum.reduce(ref.barriers["table"].compute_barrier(state)))
        assert f.evaluate(state)[0]["table"] == pytest.approx(h, abs=1e-15)
        n_steps.append(1)
        return u

    monkeypatch.setattr(f, "step", checked_step)
    rng = np.random.default_rng(0)
    for _ in range(40):
        env.step(rng.uniform(-1, 1, 6))
    assert len(n_steps) >= 40 and f._packed[1]


def test_pickled_filter_with_table_rows_continues_bit_for_bit():
    f = SafetyFilter(table_margin=0.02, goal_task=True)
    states = list(_table_states(6, 60))
    for s, q in states[:30]:
        f.step(s, q)
    g = pickle.loads(pickle.dumps(f))
    assert g._packed is None
    for s, q in states[30:]:
        np.testing.assert_array_equal(f.step(s, q), g.step(s, q))
        assert f.tank_energy == g.tank_energy
        assert f.last_report.cbf == g.last_report.cbf
    assert g._packed is not None
