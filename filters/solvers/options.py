"""The one table of default solver options, and the option names each solver library has.

Names are checked against the installed library (:func:`known_options`): solvers, PIQP through
qpsolvers among them, silently ignore names they do not have.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["DEFAULT_OPTIONS", "check_options", "known_options", "library", "unknown_options"]

#: Tolerances that make every solver meet a 1e-6 row check on this project's QPs (conditioning:
#: slack weights 1e2..1e9), keyed by the solver library's name as qpsolvers spells it. Measured by
#: ``scripts/benchmark.py`` (BENCHMARKS.md, section 1).
DEFAULT_OPTIONS: dict[str, dict[str, Any]] = {
    "daqp": {"primal_tol": 1e-9, "iter_limit": 1000},
    "piqp": {"eps_abs": 1e-9, "eps_rel": 1e-10},
    # eps_abs alone leaves |q_dot - q_dot*| ~ 3e-5 on the recorded filter QPs; the duality-gap
    # test brings it to 1e-8 (measured)
    "proxqp": {
        "eps_abs": 1e-10,
        "eps_rel": 0.0,
        "check_duality_gap": True,
        "eps_duality_gap_abs": 1e-9,
        "eps_duality_gap_rel": 0.0,
        "max_iter": 1000,
    },
    # OSQP (first order) stops short of 1e-6 on these QPs at its defaults (slack weights 1e6
    # make P ill-conditioned): a relative tolerance of 0 makes the absolute one the test;
    # polishing with refinement reaches it within 100_000 iterations on more of the recorded
    # QPs (8 failures of 6000; it stays no default)
    "osqp": {
        "eps_abs": 1e-9,
        "eps_rel": 0.0,
        "max_iter": 100_000,
        "polishing": True,
        "polish_refine_iter": 10,
    },
    # its defaults (1e-8): tighter, it stops short (InsufficientProgress, AlmostSolved) on more
    # of the recorded filter QPs (1e-10: all of them; 1e-9: 46%; 1e-8: 28%, measured)
    "clarabel": {},
    "quadprog": {},
}


def library(name: str) -> str:
    """The solver library behind a backend name: ``"daqp-soft"`` and ``"qpsolvers:daqp"`` are
    ``"daqp"``."""
    name = name.removeprefix("qpsolvers:")
    return "daqp" if name == "daqp-soft" else name


#: how to make each library's settings object, whose public non-callable attributes are its
#: option names (read from the installed library, not from a list written here)
_SETTINGS: dict[str, Callable[[], Any]] = {
    "piqp": lambda: importlib.import_module("piqp").DenseSolver().settings,
    "proxqp": lambda: importlib.import_module("proxsuite").proxqp.dense.QP(1, 0, 0).settings,
    "osqp": lambda: importlib.import_module("osqp").ext_builtin.OSQPSettings(),
    "clarabel": lambda: importlib.import_module("clarabel").DefaultSettings(),
}


def known_options(solver: str) -> set[str]:
    """Option names the installed ``solver`` library really has; ``ValueError`` for a solver
    without such a list here."""
    if solver == "quadprog":
        return set()
    if solver == "daqp":
        return set(importlib.import_module("daqp").Model().settings.keys())
    if solver not in _SETTINGS:
        raise ValueError(f"no option list for solver {solver!r}")
    obj = _SETTINGS[solver]()
    return {a for a in dir(obj) if not a.startswith("_") and not callable(getattr(obj, a))}


def unknown_options(name: str, options: Mapping[str, Any]) -> list[str]:
    """The names in ``options`` that the solver behind backend ``name`` does not have (empty for
    a solver without an option list here: it reports its own errors)."""
    if not options:
        return []
    try:
        known = known_options(library(name))
    except ValueError:
        return []
    return sorted(k for k in options if k not in known)


def check_options(name: str, options: Mapping[str, Any] | None) -> dict[str, Any]:
    """:data:`DEFAULT_OPTIONS` of the solver behind ``name`` updated with ``options``; raises
    ``ValueError`` naming any option the solver does not have."""
    solver = library(name)
    merged = {**DEFAULT_OPTIONS.get(solver, {}), **(options or {})}
    unknown = unknown_options(name, merged)
    if unknown:
        raise ValueError(
            f"unknown {solver} option(s) {unknown}; {solver} has {sorted(known_options(solver))}"
        )
    return merged
