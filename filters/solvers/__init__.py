"""The filter's QP solvers, laid out like qpsolvers' ``solvers/`` package.

One protocol, :class:`~.base.QPBackend` (``solve(problem) -> (x | None, status)``); one module
per solver, each defining one class and the names it is registered under (its ``BACKENDS``);
one table of default options, :data:`~.options.DEFAULT_OPTIONS`, keyed by the solver library,
so every path to a library (its own API, ``"qpsolvers:<solver>"``, its plain qpsolvers name)
gets the same options, their names checked against the installed library.

| name | module, class | what it calls | setup reused |
|---|---|---|---|
| ``"daqp"`` | :mod:`.daqp`, ``DaqpBackend`` | ``daqp.Model``, slacks as variables | workspace |
| ``"daqp-soft"`` | :mod:`.daqp_soft`, ``DaqpSoftBackend`` | ``daqp.Model``, soft rows | workspace |
| ``"piqp"`` | :mod:`.piqp`, ``PiqpBackend`` | ``piqp.DenseSolver`` | solver object |
| ``"proxqp"`` | :mod:`.proxqp`, ``ProxqpBackend`` | ``proxsuite.proxqp.dense.QP`` | model object |
| ``"qpsolvers:<s>"`` | :mod:`.qpsolvers_`, ``QpsolversBackend`` | any installed solver | no |

A plain qpsolvers name without a module here (``"osqp"``, ``"clarabel"``, ``"quadprog"``) is
its ``"qpsolvers:<solver>"`` backend.

Registration: importing this package (or ``filters``) registers nothing. The first lookup
(:func:`make_backend`, :func:`available_backends`) registers the ``BACKENDS`` of each module of
:data:`MODULES`; :func:`register` adds any other factory (a user's solver, a test's fake). The
solver modules import only :mod:`.base`, :mod:`.options` and the compiled kernels: no import
cycle (``tests/test_solvers.py`` imports each one first in a fresh interpreter).

Adding a solver (as in qpsolvers): a module ``filters/solvers/<solver>.py`` with one class (a
:class:`~.base.ShapedBackend` if its setup can be reused, else any class with ``solve(problem)``
taking ``options`` first), ending with ``BACKENDS = {"<name>": TheClass}``; its name in
:data:`MODULES`; its defaults in :data:`~.options.DEFAULT_OPTIONS` and its option names in
:func:`~.options.known_options`; its name in the parametrised tests of ``tests/test_solvers.py``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any

import qpsolvers

from .base import SOLVED, QPBackend, slack_structure
from .options import DEFAULT_OPTIONS, check_options, known_options, unknown_options

# fmt: off
__all__ = [
    "DEFAULT_OPTIONS", "MODULES", "SOLVED", "SOLVER_BACKENDS", "QPBackend", "available_backends",
    "check_options", "known_options", "make_backend", "register", "slack_structure",
    "unknown_options",
]
# fmt: on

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
