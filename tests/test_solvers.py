"""filters.solvers: each backend against a reference on QPs of the filter's shape; the
protocol, the registry, the one table of default options, bad names, no import cycle.

x = [q_dot (6); slacks (14)]: 7 obstacle rows, 6 joint-limit rows, 1 goal row (soft, one slack
each), 1 hard passivity row, speed bounds, slacks >= 0 (or free). Well-posed problems must match
the reference (Clarabel at tight tolerance through qpsolvers) within 1e-6; badly scaled ones
(W up to 1e4, slack weights 1e9, rows from 1e-3 to 1e2, a passivity row of ~1e-5 at an almost
empty tank) must be feasible within 1e-6 and no worse than the reference's objective.
"""

from __future__ import annotations

import ast
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import qpsolvers

from filters import FilterConfig, FilterConfigError, SafetyFilter, check_solution
from filters import solvers as qb
from filters.solvers import MODULES, SOLVED, SOLVER_BACKENDS, available_backends, make_backend
from filters.solvers.qpsolvers_ import QpsolversBackend

QD_MAX = np.array([2.094, 2.094, 3.14, 3.14, 3.14, 3.14])
N_OBS, N_JL = 7, 6
N_SOFT = N_OBS + N_JL + 1
N, M = 6 + N_SOFT, N_SOFT + 1
SLACK_ROWS = np.arange(N_SOFT)
FAST = ["daqp", "daqp-soft", "piqp", "proxqp"]
TOL = 1e-6


def max_violation(x, G, h, lb, ub):
    return check_solution(qpsolvers.Problem(np.eye(x.size), x, G, h, None, None, lb, ub), x, 1)[1]


def solve(backend, P, q, G, h, lb, ub):
    """``(x, status)``: the solver's own status when it found nothing."""
    x, status = backend.solve(qpsolvers.Problem(P, q, G, h, None, None, lb, ub))
    return (x, status) if x is not None else (None, getattr(backend, "last_status", status))


def make_problem(rng, bad=False, slack_lb=0.0):
    """``(P, q, G, h, lb, ub)`` of the filter's shape; ``bad``: badly scaled."""
    w = 1.0 + (10 ** rng.uniform(0, 4) if bad else rng.uniform(0, 10))
    l = np.r_[np.full(N_OBS, 1e9 if bad else 1e6), np.full(N_JL, 1e8 if bad else 1e5), 1e2]
    P = np.zeros((N, N))
    P[:6, :6] = 2 * w * np.eye(6)
    P[6:, 6:] = np.diag(2 * l)
    q = np.zeros(N)
    q[:6] = -2 * w * rng.uniform(-1.5, 1.5, 6) * QD_MAX
    G = np.zeros((M, N))
    h = np.zeros(M)
    for i in range(N_SOFT):  # a q_dot + b >= -delta  ->  -a q_dot - delta <= b
        G[i, :6] = -rng.normal(size=6) * (10 ** rng.uniform(-3, 2) if bad else rng.uniform(0.1, 20))
        G[i, 6 + i] = -1.0
        h[i] = rng.normal() * (10 ** rng.uniform(-3, 1.5) if bad else rng.uniform(0.1, 10))
    # passivity (hard): dt F^T J q_dot >= eps - T with T >= eps, so q_dot = 0 is feasible
    G[-1, :6] = -0.002 * rng.normal(size=6) * (10 ** rng.uniform(-3, 2.2) if bad else 50.0)
    h[-1] = 10 ** rng.uniform(-8, 0) if bad else rng.uniform(0, 2)
    lb = np.r_[-QD_MAX, np.full(N_SOFT, slack_lb)]
    ub = np.r_[QD_MAX, np.full(N_SOFT, np.inf)]
    return P, q, G, h, lb, ub


def reference(P, q, G, h, lb, ub):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sol = qpsolvers.solve_problem(
            qpsolvers.Problem(P, q, G, h, None, None, lb, ub),
            solver="clarabel",
            tol_feas=1e-10,
            tol_gap_abs=1e-10,
            tol_gap_rel=1e-10,
        )
    return sol.x if sol.found else None


def objective(P, q, x):
    return 0.5 * x @ P @ x + q @ x


def _problems(seed, bad, count):
    rng = np.random.default_rng(seed)
    out = []
    for k in range(count):
        prob = make_problem(rng, bad=bad, slack_lb=0.0 if k % 2 == 0 else -np.inf)
        x_ref = reference(*prob)
        if x_ref is not None:
            out.append((prob, x_ref))
    return out


@pytest.fixture(scope="module")
def well_posed():
    return _problems(0, False, 30)


@pytest.fixture(scope="module")
def badly_scaled():
    return _problems(1, True, 30)


@pytest.mark.parametrize("name", FAST + ["qpsolvers:piqp", "qpsolvers:daqp"])
def test_well_posed_matches_reference(name, well_posed):
    """One backend object across all problems: the reused setup must not leak between them."""
    backend = make_backend(name)
    for (P, q, G, h, lb, ub), x_ref in well_posed:
        x, status = solve(backend, P, q, G, h, lb, ub)
        if name == "proxqp" and status != SOLVED:
            continue  # reported, not wrong (ProxQP often stops at max_iter on these)
        assert status == SOLVED
        assert max_violation(x, G, h, lb, ub) <= TOL
        assert np.abs(x[:6] - x_ref[:6]).max() <= TOL
        f, f_ref = objective(P, q, x), objective(P, q, x_ref)
        assert abs(f - f_ref) <= 1e-8 * abs(f_ref) + 1e-8  # slacks, through their cost


@pytest.mark.parametrize("name", FAST)
def test_badly_scaled_feasible_and_optimal(name, badly_scaled):
    # ProxQP: fewer iterations than its default 1000 (it gives up on most of these anyway)
    options = {"max_iter": 200} if name == "proxqp" else None
    backend = make_backend(name, options)
    solved = 0
    for (P, q, G, h, lb, ub), x_ref in badly_scaled:
        x, status = solve(backend, P, q, G, h, lb, ub)
        if status != SOLVED:
            assert name in ("piqp", "proxqp"), status  # DAQP must solve every one
            continue
        solved += 1
        assert max_violation(x, G, h, lb, ub) <= TOL
        f, f_ref = objective(P, q, x), objective(P, q, x_ref)
        assert f <= f_ref + 1e-6 * abs(f_ref) + 1e-6
    # ProxQP at the tolerances that make it agree on the filter's QPs (duality gap 1e-9) gives up
    # on most of these (reported as failures, never a wrong answer)
    assert solved >= (len(badly_scaled) // 3 if name != "proxqp" else 4)


def test_daqp_row_scaling_matters():
    """A tiny hard row against a large P: unscaled DAQP drops it (the reason for scale_rows)."""
    rng = np.random.default_rng(1)
    problems = [make_problem(rng, bad=True) for _ in range(40)]
    worst = {}
    for scale in (True, False):
        backend = make_backend("daqp", scale_rows=scale)
        v = 0.0
        for prob in problems:
            x, status = solve(backend, *prob)
            if status == SOLVED:
                v = max(v, max_violation(x, *prob[2:]))
        worst[scale] = v
    assert worst[True] <= TOL
    assert worst[False] > TOL


def test_daqp_cold_start_template_stays_empty():
    """The cold start passes the same all-inactive ``sense`` every step: DAQP must not write it."""
    backend = make_backend("daqp")  # its one hard row scaled if badly scaled
    rng = np.random.default_rng(5)
    for _ in range(10):
        _, status = solve(backend, *make_problem(rng))
        assert status == SOLVED
        assert not backend._sense0.any() and not backend._sense.any()


def test_daqp_soft_weight_is_one_over_rho():
    """DAQP's per-row soft weight: the violation s costs s^2 / (2 rho) (what DaqpSoftBackend uses).

    min 1/2 x^2 - 10 x + c/2 max(0, a x - 1)^2 has x = (10 + c a) / (1 + c a^2) when violated.
    """
    from ctypes import c_int

    import daqp

    for a, rho in ((1.0, 1e-2), (3.0, 1e-2), (0.5, 1e-6)):
        model = daqp.Model()
        model.setup(
            np.eye(1),
            np.array([-10.0]),
            np.array([[a]]),
            np.array([1e30, 1.0]),
            np.array([-1e30, -1e30]),
            np.array([0, 8], dtype=c_int),
        )
        model.soft_weights(rho_u=np.array([1.0, rho]))
        x = model.solve()[0][0]
        c = 1.0 / rho
        assert x == pytest.approx((10 + c * a) / (1 + c * a * a), rel=1e-9)


def test_failure_is_reported_not_returned():
    """An infeasible problem (hard row vs bounds): every backend says so."""
    P, q, G, h, lb, ub = make_problem(np.random.default_rng(3))
    G[-1, :] = 0.0
    G[-1, 0] = -1.0
    h[-1] = -10.0  # q_dot_0 >= 10 > its bound
    for name in FAST + ["qpsolvers:clarabel"]:
        backend = make_backend(name)
        P2, q2, G2, h2, lb2, ub2 = make_problem(np.random.default_rng(4))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            x, status = backend.solve(qpsolvers.Problem(P, q, G, h, None, None, lb, ub))
            assert x is None and status != SOLVED, name
            # and the backend recovers on the next, feasible problem
            x, status = solve(backend, P2, q2, G2, h2, lb2, ub2)
        if name != "proxqp":
            assert status == SOLVED, name
            assert max_violation(x, G2, h2, lb2, ub2) <= TOL


# ------------------------------------------------------------------ option names


@pytest.mark.parametrize("solver", sorted(qb.DEFAULT_OPTIONS))
def test_default_option_names_exist(solver):
    """Solvers drop unknown options silently (PIQP through qpsolvers): ours must all exist."""
    assert set(qb.DEFAULT_OPTIONS[solver]) <= qb.known_options(solver)


def test_known_options_come_from_the_library():
    assert {"eps_abs", "eps_rel", "max_iter"} <= qb.known_options("piqp")
    assert {"primal_tol", "iter_limit"} <= qb.known_options("daqp")
    assert "not_an_option" not in qb.known_options("piqp")


@pytest.mark.parametrize(
    "names",
    [
        ("daqp", "daqp-soft", "qpsolvers:daqp"),
        ("piqp", "qpsolvers:piqp"),
        ("proxqp", "qpsolvers:proxqp"),
        ("osqp", "qpsolvers:osqp"),
        ("clarabel", "qpsolvers:clarabel"),
    ],
)
def test_one_solver_gets_the_same_options_on_every_path(names):
    """Own API, qpsolvers, plain qpsolvers name, and the filter's: one table of defaults, and a
    user's option on top of it."""
    solver = names[-1].split(":")[1]
    mine = {"iter_limit": 7} if solver == "daqp" else {"max_iter": 7}
    for name in names:
        assert make_backend(name).options == qb.DEFAULT_OPTIONS[solver], name
        assert SafetyFilter(solver=name).backend.options == qb.DEFAULT_OPTIONS[solver], name
        assert make_backend(name, mine).options == {**qb.DEFAULT_OPTIONS[solver], **mine}, name


def test_osqp_gets_the_tables_tolerances_by_either_name():
    """Until issue 12 the filter's "osqp" had eps_rel 1e-9 and max_iter 10_000, "qpsolvers:osqp"
    eps_rel 0 and max_iter 100_000: both are now the latter, the table's."""
    for name in ("osqp", "qpsolvers:osqp"):
        options = SafetyFilter(solver=name).backend.options
        assert options["eps_rel"] == 0.0 and options["max_iter"] == 100_000, name
        assert options == qb.DEFAULT_OPTIONS["osqp"]


@pytest.mark.parametrize("name", FAST + ["qpsolvers:piqp", "qpsolvers:osqp", "osqp"])
def test_unknown_option_raises(name):
    with pytest.raises(ValueError, match="unknown .* option.*'eps_absolute'"):
        make_backend(name, {"eps_absolute": 1e-9})
    with pytest.raises(FilterConfigError, match="unknown option.*'eps_absolute'"):
        FilterConfig(solver=name, solver_options={"eps_absolute": 1e-9})


def test_own_api_options_reach_the_solver():
    piqp_backend = make_backend("piqp", {"max_iter": 7})
    assert piqp_backend._solver.settings.max_iter == 7
    daqp_backend = make_backend("daqp", {"iter_limit": 123})
    solve(daqp_backend, *make_problem(np.random.default_rng(0)))
    assert daqp_backend._model.settings["iter_limit"] == 123


# ------------------------------------------------------------------ names, protocol, imports


@pytest.mark.parametrize("name", ["nope", "qpsolvers:nope", "", "DAQP"])
def test_bad_solver_name_raises_naming_it(name):
    with pytest.raises(ValueError, match=f"unknown solver '{name}'; available: .*'daqp'"):
        make_backend(name)
    with pytest.raises(FilterConfigError, match=f"solver.*'{name}'.*unknown solver"):
        FilterConfig(solver=name)


def test_bad_arguments():
    with pytest.raises(ValueError, match="scale_rows"):
        make_backend("daqp", scale_rows="all")
    with pytest.raises(ValueError, match="G, h, lb, ub and no A, b"):
        make_backend("daqp").solve(qpsolvers.Problem(np.eye(2), np.zeros(2)))
    empty = qpsolvers.Problem(np.zeros((0, 0)), np.zeros(0), np.zeros((3, 0)), np.zeros(3))
    empty.lb, empty.ub = np.zeros(0), np.zeros(0)
    for name in FAST:
        with pytest.raises(ValueError, match=f"{name} needs a variable, got G of shape"):
            make_backend(name).solve(empty)
    # only slack columns: daqp-soft would have no variable left
    P, G = np.eye(1), -np.ones((1, 1))
    lb, ub = np.zeros(1), np.full(1, np.inf)
    slack_only = qpsolvers.Problem(P, np.zeros(1), G, np.zeros(1), None, None, lb, ub)
    with pytest.raises(ValueError, match="daqp-soft needs a variable besides the 1 slacks"):
        make_backend("daqp-soft").solve(slack_only)
    with pytest.raises(ValueError, match="not available"):
        QpsolversBackend("nope")


def test_registry_has_one_class_per_name_and_every_installed_solver():
    names = available_backends()
    assert set(FAST) <= set(names)
    for solver in qpsolvers.available_solvers:
        assert f"qpsolvers:{solver}" in names and solver in names
    classes = {name: type(make_backend(name)) for name in FAST}
    assert len(set(classes.values())) == len(FAST)
    assert all(classes[name].name == name for name in FAST)
    assert all(type(make_backend(f"qpsolvers:{s}")) is QpsolversBackend for s in ("daqp", "osqp"))
    with pytest.raises(ValueError, match="already registered"):
        qb.register("daqp")(object)


def test_a_registered_backend_serves_the_filter(monkeypatch):
    """Any object with ``solve(problem) -> (x | None, status)`` is a backend."""

    class Zero:
        def __init__(self, options):
            self.options = options

        def solve(self, problem):
            return np.zeros(problem.q.shape), SOLVED

    monkeypatch.setitem(SOLVER_BACKENDS, "zero", Zero)
    assert isinstance(make_backend("zero"), qb.QPBackend)
    f = SafetyFilter(solver="zero")
    P, q, G, h, lb, ub = make_problem(np.random.default_rng(0))
    assert not solve(f.backend, P, q, G, h, lb, ub)[0].any()


def test_every_backend_follows_the_protocol():
    P, q, G, h, lb, ub = make_problem(np.random.default_rng(0))
    for name in available_backends():
        backend = make_backend(name)
        assert isinstance(backend, qb.QPBackend), name
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            x, status = backend.solve(qpsolvers.Problem(P, q, G, h, None, None, lb, ub))
        assert (x is not None) == (status == SOLVED), (name, status)


@pytest.mark.parametrize("module", ["filters.solvers", *(f"filters.solvers.{m}" for m in MODULES)])
def test_each_solver_module_imports_first(module):
    """Each module imported first in a fresh interpreter, then the registry and ``filters``."""
    code = (
        f"import {module}\n"
        "import filters.solvers as s\n"
        "assert s.make_backend('daqp').name == 'daqp'\n"
        "import filters\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_importing_filters_registers_nothing():
    """The registry is filled on the first lookup, not as a side effect of an import."""
    code = "import filters, filters.solvers as s\nassert not s.SOLVER_BACKENDS, s.SOLVER_BACKENDS\n"
    subprocess.run([sys.executable, "-c", code], check=True)


def _imports(path: Path) -> set[str]:
    """Every module ``path`` imports, at its top or inside a function, as absolute names."""
    package = "filters" if path.parent.name == "filters" else "filters.solvers"
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = package.rsplit(".", node.level - 1)[0] if node.level else ""
            mod = ".".join(p for p in (base, node.module or "") if p)
            out |= {mod} if node.module else {f"{mod}.{a.name}" for a in node.names}
    return out


def test_qp_and_the_solver_modules_do_not_import_each_other():
    """No cycle to dodge: ``filters.qp`` imports no solver module, and no solver module imports
    ``filters.qp``, the filter or the registry (not even inside a function)."""
    root = Path(qb.__file__).parent
    assert not {m for m in _imports(root.parent / "qp.py") if m.startswith("filters.solvers")}
    allowed = {
        "filters._kernels",
        "filters._jit",
        "filters.solvers.base",
        "filters.solvers.options",
    }
    allowed |= {f"filters.solvers.{m}" for m in MODULES}
    for module in MODULES:
        imported = _imports(root / f"{module}.py")
        assert "filters.solvers.base" in imported, module
        bad = {m for m in imported if m.split(".")[0] == "filters" and m not in allowed}
        assert not bad, (module, bad)


def test_slack_structure_of_a_filter_problem():
    P, q, G, h, lb, ub = make_problem(np.random.default_rng(0))
    rows = qb.slack_structure(qpsolvers.Problem(P, q, G, h, None, None, lb, ub))
    np.testing.assert_array_equal(rows, SLACK_ROWS)
