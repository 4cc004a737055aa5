"""The filter's fast QP paths (filters.solvers' own-API backends behind FilterConfig.solver)
against the qpsolvers path, on states recorded from closed-loop runs of the environment (no
timing here: the figures are scripts/benchmark.py's job)."""

from __future__ import annotations

import dataclasses
import pickle
import warnings

import numpy as np
import pytest

from agents.recording import record
from filters import FilterConfig, SafetyFilter, available_backends, make_backend
from filters.solvers.base import ShapedBackend

TOL = 1e-6


@pytest.fixture(scope="module")
def recordings():
    """States, nominal commands and QPs: an obstacle pass and the tank at its floor (operator
    pushing), 150 states each, spread over the runs."""
    return [record("obstacle_pass", 150, total=4500), record("tank_at_floor", 150, total=4500)]


def _replay(rec, solver):
    f = SafetyFilter(rec.config.replace(solver=solver))
    out = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for s, q_nom in zip(rec.states, rec.q_nominal, strict=True):
            out.append(f.step(s, q_nom))
            assert f.last_report.qp_status == "solved", (solver, f.last_report.qp_status)
    return np.array(out)


@pytest.mark.parametrize("fast", ["daqp", "daqp-soft", "piqp"])
def test_fast_path_filter_gives_the_reference_commands(fast, recordings):
    """Replayed through the filter: the commands of the quadprog filter (exact active set)."""
    for rec in recordings:
        u_fast = _replay(rec, fast)
        u_ref = _replay(rec, "qpsolvers:quadprog")
        assert np.abs(u_fast - u_ref).max() <= TOL


@pytest.mark.parametrize("fast", ["daqp", "daqp-soft", "piqp"])
def test_fast_path_solves_the_recorded_problems_like_qpsolvers(fast, recordings):
    """Every recorded QP through the fast path and through qpsolvers with the same solver: the
    same q_dot wherever qpsolvers finds one; the fast path finds one for every problem (PIQP
    through qpsolvers does not on the tank-at-floor problems: see cap_redundant_rows)."""
    import qpsolvers

    solver = fast.split("-")[0]
    fast_be = make_backend(fast)
    qps_be = make_backend(f"qpsolvers:{solver}")
    compared = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for rec in recordings:
            for P, q, G, h, lb, ub in rec.problems:
                problem = qpsolvers.Problem(P, q, G, h, None, None, lb, ub)
                x_fast, status = fast_be.solve(problem)
                assert status == "solved"
                x_qps, status = qps_be.solve(problem)
                if x_qps is None:
                    continue
                compared += 1
                assert np.abs(x_fast[:6] - x_qps[:6]).max() <= TOL
    assert compared >= 0.8 * sum(len(r.problems) for r in recordings)


def test_recorded_problems_exercise_the_rows(recordings):
    """The recordings are not trivial: some commands are changed by the filter."""
    rec = recordings[0]
    u = _replay(rec, "daqp")
    assert np.abs(u - np.array(rec.q_nominal)).max() > 1e-3


def test_default_solver_is_a_fast_path():
    cfg = FilterConfig()
    assert cfg.solver in available_backends()
    assert isinstance(SafetyFilter(cfg).backend, ShapedBackend)


@pytest.mark.parametrize("name", ["piqp", "daqp", "daqp-soft", "proxqp"])
def test_fast_paths_one_option_away(name):
    assert isinstance(SafetyFilter(solver=name).backend, ShapedBackend)
    backend = SafetyFilter(solver=f"qpsolvers:{name.split('-')[0]}").backend
    assert not isinstance(backend, ShapedBackend)


def test_unknown_fast_path_option_raises():
    with pytest.raises(ValueError, match="unknown.*option.*'primal_tolerance'"):
        SafetyFilter(solver="daqp", solver_options={"primal_tolerance": 1e-9})


def test_pickled_filter_continues_bit_for_bit(recordings):
    """The fast paths start cold each step: a restored filter gives the same commands."""
    rec = recordings[1]
    f = SafetyFilter(rec.config.replace(solver="daqp"))
    for s, q in zip(rec.states[:50], rec.q_nominal[:50], strict=True):
        f.step(s, q)
    g = pickle.loads(pickle.dumps(f))
    for s, q in zip(rec.states[50:80], rec.q_nominal[50:80], strict=True):
        np.testing.assert_array_equal(f.step(s, q), g.step(s, q))


def test_number_of_points_changes_rebuilds_the_backend(recordings):
    """A state with fewer obstacle points (another QP shape) mid-run is solved the same way."""
    rec = recordings[0]
    f = SafetyFilter(rec.config.replace(solver="daqp"))
    ref = SafetyFilter(rec.config.replace(solver="qpsolvers:quadprog"))
    for i, (s, q) in enumerate(zip(rec.states[:40], rec.q_nominal[:40], strict=True)):
        if i % 2:
            s = dataclasses.replace(
                s,
                points=s.points[:1],
                point_jacobians=s.point_jacobians[:1],
                point_radii=s.point_radii[:1],
            )
        assert np.abs(f.step(s, q) - ref.step(s, q)).max() <= TOL
