"""The filter's QP solvers, laid out like qpsolvers' ``solvers/`` package.

One protocol, :class:`~.base.QPBackend`: ``solve(problem) -> (x | None, status)`` on a
``qpsolvers.Problem`` (``min 1/2 x'Px + q'x  s.t.  Gx <= h, lb <= x <= ub``), ``x`` None when
there is no answer. One module per solver, each defining one class and the names it is
registered under (its ``BACKENDS`` dict). One table of default options,
:data:`~.options.DEFAULT_OPTIONS`, keyed by the solver library: every path to a library (its own
API, ``"qpsolvers:<solver>"``, its plain qpsolvers name) starts from the same entry, and the
names in it and in a user's ``options`` are checked against the installed library.

| name | module, class | what it calls | setup reused |
|---|---|---|---|
| ``"daqp"`` | :mod:`.daqp`, ``DaqpBackend`` | ``daqp.Model``, slacks as variables | workspace |
| ``"daqp-soft"`` | :mod:`.daqp_soft`, ``DaqpSoftBackend`` | ``daqp.Model``, soft rows | workspace |
| ``"piqp"`` | :mod:`.piqp`, ``PiqpBackend`` | ``piqp.DenseSolver`` | solver object |
| ``"proxqp"`` | :mod:`.proxqp`, ``ProxqpBackend`` | ``proxsuite.proxqp.dense.QP`` | model object |
| ``"qpsolvers:<s>"`` | :mod:`.qpsolvers_`, ``QpsolversBackend`` | any installed solver | no |

A plain qpsolvers name without an own-API module here (``"osqp"``, ``"clarabel"``,
``"quadprog"``) is its ``"qpsolvers:<solver>"`` backend. The own-API backends derive from
:class:`~.base.ShapedBackend` (set up for one shape of ``G``, made again when it changes); the
filter's compiled step writes DAQP's inputs itself and calls ``DaqpBackend.solve_prepared``
(:mod:`filters.core`).

Registration: importing this package (or ``filters``) registers nothing. The first lookup
(:func:`make_backend`, :func:`available_backends`) imports the modules of :data:`MODULES` and
registers each module's ``BACKENDS``; :func:`register` adds any other factory (a user's solver, a
test's fake), and :data:`SOLVER_BACKENDS` is the registry itself. The solver modules import
only :mod:`.base`, :mod:`.options` and the compiled kernels, never the registry nor
:mod:`filters.qp`: there is no import cycle (``tests/test_solvers.py`` imports each one first in
a fresh interpreter).

Adding a solver (as in qpsolvers):

1. a module ``filters/solvers/<solver>.py`` with one class: for a solver whose setup can be
   reused, a :class:`~.base.ShapedBackend` with ``name``, ``_setup(n, m, slack_rows)`` and
   ``_solve(P, q, G, h, lb, ub) -> (x, SOLVED)`` or ``self._failed(<its status>)``; otherwise any
   class with ``solve(problem)``, taking ``options`` as its first argument;
2. at its end ``BACKENDS = {"<name>": TheClass}``, and the module's name in :data:`MODULES`;
3. its library's defaults in :data:`~.options.DEFAULT_OPTIONS` and the way to read its option
   names in :func:`~.options.known_options`;
4. tests in ``tests/test_solvers.py``: it joins the parametrised ones (protocol, options, bad
   names) by its name; add it to their reference comparisons.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any

import qpsolvers

from .base import SOLVED, QPBackend, slack_structure
from .options import DEFAULT_OPTIONS, check_options, known_options, unknown_options

__all__ = [
    "DEFAULT_OPTIONS",
    "MODULES",
    "SOLVED",
    "SOLVER_BACKENDS",
    "QPBackend",
    "available_backends",
    "check_options",
    "known_options",
    "make_backend",
    "register",
    "slack_structure",
    "unknown_options",
]

#: name -> factory ``(options, **kwargs) -> backend``: the built-in modules' (after the first
#: lookup) and any registered with :func:`register` (the injection point for tests).
SOLVER_BACKENDS: dict[str, Callable[..., Any]] = {}
#: the modules of this package that define solvers, each with its ``BACKENDS`` dict
MODULES = ("daqp", "daqp_soft", "piqp", "proxqp", "qpsolvers_")
_loaded = False


def register(name: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Decorator: register a backend factory (a class taking ``options`` first) under ``name``
    (``ValueError`` if another one has it)."""

    def add(factory: Callable[..., Any]) -> Callable[..., Any]:
        if SOLVER_BACKENDS.get(name, factory) is not factory:
            raise ValueError(f"solver name {name!r} is already registered")
        SOLVER_BACKENDS[name] = factory
        return factory

    return add


def _load_builtin() -> None:
    global _loaded
    if not _loaded:
        _loaded = True
        for module in MODULES:
            for name, factory in importlib.import_module(f"{__name__}.{module}").BACKENDS.items():
                register(name)(factory)


def available_backends() -> list[str]:
    """Names accepted by :func:`make_backend` (and ``FilterConfig.solver``)."""
    _load_builtin()
    return sorted(set(SOLVER_BACKENDS) | set(qpsolvers.available_solvers))


def make_backend(name: str, options: Mapping[str, Any] | None = None, **kwargs: Any) -> Any:
    """The backend for a solver name, with :data:`DEFAULT_OPTIONS` updated by ``options`` (names
    checked: ``ValueError``); ``kwargs`` go to its constructor (e.g. ``warm_start=True``)."""
    _load_builtin()
    if name not in SOLVER_BACKENDS and name in qpsolvers.available_solvers:
        name = f"qpsolvers:{name}"
    if name not in SOLVER_BACKENDS:
        raise ValueError(f"unknown solver {name!r}; available: {available_backends()}")
    return SOLVER_BACKENDS[name](dict(options or {}), **kwargs)
