"""The table rows (FilterConfig.table_margin) on the compiled fast path: SafetyFilter._step_fast
with _kernels._build_packed_table against the general path (SafetyFilter._step_general), and
the records the fast path leaves to the general path. No timing here (scripts/benchmark.py)."""

from __future__ import annotations

import dataclasses
import math
import pickle
import time

import numpy as np
import pytest
from helpers import assert_reports_close, random_states

from filters import FilterInputError, SafetyFilter, _kernels

BUILD_TABLE, TABLE_MIN = _kernels.kernels()[6:8]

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
def test_fast_step_with_table_rows_equals_the_general_path(name, monkeypatch):
    """Command, report (cbf["table"], slack["table"], ...), tank, admittance and QP of the
    fast path against the general path, step by step on the same random states."""
    fast = SafetyFilter(**TABLE_CONFIGS[name])
    ref = SafetyFilter(**TABLE_CONFIGS[name])
    n_general = []
    general = fast._step_general
    monkeypatch.setattr(fast, "_step_general", lambda *a: n_general.append(1) or general(*a))
    n_table = n_both = n_tank = 0
    for s, q_nom in _table_states(3, 120):
        u_fast = fast.step(s, q_nom)
        u_ref = ref._step_general(s, np.asarray(q_nom, dtype=float), time.perf_counter())
        np.testing.assert_allclose(u_fast, u_ref, rtol=1e-9, atol=1e-11)
        assert_reports_close(fast.last_report, ref.last_report)
        assert "table" in fast.last_report.cbf and "table" in fast.last_report.slack
        assert fast.tank_energy == pytest.approx(ref.tank_energy, rel=1e-12, abs=1e-14)
        np.testing.assert_allclose(fast.admittance.v_a, ref.admittance.v_a, rtol=1e-9, atol=1e-12)
        np.testing.assert_array_equal(fast._wrench_last, ref._wrench_last)
        pa, pr = fast.last_problem, ref.last_problem
        for field in ("P", "q", "G", "h", "lb", "ub"):
            np.testing.assert_allclose(
                getattr(pa, field), getattr(pr, field), rtol=1e-9, atol=1e-11, err_msg=field
            )
        if not ref.last_report.fallback:
            table = _table_active(ref)
            n_table += table
            n_tank += ref.last_report.passivity_active
            n_both += table and ref.last_report.passivity_active
        h_table = float(np.minimum.reduce(ref.barriers["table"].compute_barrier(s)))
        assert fast.evaluate(s)[0]["table"] == h_table  # compiled, the numpy value
    assert not n_general  # every step took the compiled path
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


def test_unusual_table_fields_take_the_general_path(monkeypatch):
    """Arrays of another type or layout, a table height that is not a float: the general
    path, the same answer, nothing compiled mid-run; a changed number of table points: a new
    layout on the fast path."""
    s, q_nom = next(_table_states(2, 1))
    u_ref = SafetyFilter(table_margin=0.02).step(s, q_nom)
    for i, odd in enumerate(_odd_records(s)):
        f = SafetyFilter(table_margin=0.02)
        n_general = []
        general = f._step_general
        monkeypatch.setattr(
            f, "_step_general", lambda *a, g=general, n=n_general: n.append(1) or g(*a)
        )
        n_sigs = len(BUILD_TABLE.signatures)
        if i == 5:  # a list: the general path refuses it, as before
            with pytest.raises(FilterInputError, match="table shapes"):
                f.step(odd, q_nom)
            continue
        u = f.step(odd, q_nom)
        assert n_general and len(BUILD_TABLE.signatures) == n_sigs
        np.testing.assert_allclose(u, u_ref, rtol=1e-6, atol=1e-6)
    f, ref = SafetyFilter(table_margin=0.02), SafetyFilter(table_margin=0.02)
    for c in (6, 3, 3, 7):
        s, q_nom = next(_table_states(c, 1, c=c))
        u = f.step(s, q_nom)
        assert f._c == c and f._fast is not None and f._fast[0] is f._assembler
        np.testing.assert_allclose(
            u, ref._step_general(s, q_nom, time.perf_counter()), rtol=1e-9, atol=1e-11
        )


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
    f, ref = SafetyFilter(table_margin=0.02), SafetyFilter(table_margin=0.02)
    np.testing.assert_array_equal(f.step(s, q_nom), np.zeros(6))
    ref._step_general(s, q_nom, time.perf_counter())
    assert f.last_report.qp_status == ref.last_report.qp_status == f"non_finite_state: {field}"
    assert f.last_report.fallback


def test_the_filtered_env_with_table_rows_takes_the_fast_path(monkeypatch):
    """The wrapper's filter with table rows (its records from robot_state(table_points=True))
    on the fast path, every step the same as the general path's, and evaluate's table value
    the numpy one."""
    import gymnasium as gym

    import envs  # noqa: F401  (registers CollabUR10e-v0)
    from filters import FilterConfig, TankCBFSafetyFilter

    cfg = FilterConfig(table_margin=0.02)
    env = TankCBFSafetyFilter(gym.make("CollabUR10e-v0"), cfg)
    env.reset(seed=1)
    f, ref = env.filter, SafetyFilter(cfg)
    n_general, n_steps = [], []
    general, step = f._step_general, f.step
    monkeypatch.setattr(f, "_step_general", lambda *a: n_general.append(1) or general(*a))

    def checked_step(state, q_nom):
        u = step(state, q_nom)
        u_ref = ref._step_general(state, np.asarray(q_nom, dtype=float), time.perf_counter())
        np.testing.assert_allclose(u, u_ref, rtol=1e-9, atol=1e-11)
        assert_reports_close(f.last_report, ref.last_report)
        h = float(np.minimum.reduce(ref.barriers["table"].compute_barrier(state)))
        assert f.evaluate(state)[0]["table"] == h
        n_steps.append(1)
        return u

    monkeypatch.setattr(f, "step", checked_step)
    rng = np.random.default_rng(0)
    for _ in range(40):
        env.step(rng.uniform(-1, 1, 6))
    assert len(n_steps) >= 40 and not n_general


def test_pickled_filter_with_table_rows_continues_bit_for_bit():
    f = SafetyFilter(table_margin=0.02, goal_task=True)
    states = list(_table_states(6, 60))
    for s, q in states[:30]:
        f.step(s, q)
    g = pickle.loads(pickle.dumps(f))
    assert g._fast is None
    for s, q in states[30:]:
        np.testing.assert_array_equal(f.step(s, q), g.step(s, q))
        assert f.tank_energy == g.tank_energy
        assert f.last_report.cbf == g.last_report.cbf
    assert g._fast is not None  # back on the fast path
