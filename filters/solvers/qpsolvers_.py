"""``"qpsolvers:<solver>"``: ``qpsolvers.solve_problem`` with any installed solver (one-shot)."""

from __future__ import annotations

import functools
from collections.abc import Mapping
from typing import Any

import numpy as np
import qpsolvers

from .base import SOLVED
from .options import check_options

__all__ = ["QpsolversBackend"]


class QpsolversBackend:
    """``qpsolvers.solve_problem(problem, solver, **options)``: no setup reused (the reference
    path). Any exception of the solver is a failed solve (``"solver_error: ..."``)."""

    def __init__(self, solver: str, options: Mapping[str, Any] | None = None) -> None:
        if solver not in qpsolvers.available_solvers:
            raise ValueError(
                f"solver {solver!r} is not available; installed: {qpsolvers.available_solvers}"
            )
        self.solver = solver
        self.name = f"qpsolvers:{solver}"
        self.options = check_options(solver, options)
        self.solution: qpsolvers.Solution | None = None

    def solve(self, problem: qpsolvers.Problem) -> tuple[np.ndarray | None, str]:
        try:
            self.solution = qpsolvers.solve_problem(problem, solver=self.solver, **self.options)
        except Exception as exc:  # noqa: BLE001 - any solver failure becomes a reported fault
            return None, f"solver_error: {type(exc).__name__}: {exc}"
        x = self.solution.x
        if not self.solution.found or x is None:
            return None, "not_found"
        return np.asarray(x, dtype=float), SOLVED


BACKENDS = {
    f"qpsolvers:{s}": functools.partial(QpsolversBackend, s) for s in qpsolvers.available_solvers
}
