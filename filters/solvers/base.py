"""The backend protocol, and the base class of the backends that keep a solver's setup.

A backend solves ``min 1/2 x^T P x + q^T x  s.t.  G x <= h,  lb <= x <= ub``, a
``qpsolvers.Problem`` of dense float64 arrays without equality rows (the filter's is the
assembler's live object, rewritten in place each step). :func:`filters.qp.check_solution` then
checks any answer, whatever the backend said.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np
import qpsolvers

from .options import check_options

__all__ = ["SOLVED", "QPBackend", "ShapedBackend", "configured", "slack_structure"]

SOLVED = "solved"


@runtime_checkable
class QPBackend(Protocol):
    """What the filter calls (any object with this method will do): ``(x, "solved")``, or
    ``(None, status)`` when there is no answer; ``x`` may be the backend's own buffer, valid until
    the next call. The filter also takes the status ``"found"`` for ``"solved"``."""

    def solve(self, problem: qpsolvers.Problem) -> tuple[np.ndarray | None, str]: ...


def _inequalities(problem: qpsolvers.Problem) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(G, lb, ub)`` of a problem with rows and bounds and no equality rows, else
    ``ValueError``."""
    G, lb, ub = problem.G, problem.lb, problem.ub
    if G is None or lb is None or ub is None or problem.A is not None:
        raise ValueError("the backends solve problems with G, h, lb, ub and no A, b")
    return G, lb, ub


def slack_structure(problem: qpsolvers.Problem) -> np.ndarray:
    """Row of ``G`` of each slack column of a filter QP (``x = [q_dot; delta]``), in column order.

    A slack column is one with bounds ``[0 or -inf, +inf]`` and a single nonzero, -1, in ``G``
    (``filters.qp.QPAssembler`` writes exactly that); the ``q_dot`` columns have finite bounds.
    Raises ``ValueError`` if the slack columns are not the trailing ones.
    """
    G, lb, ub = _inequalities(problem)
    is_slack = np.isinf(ub) & ((lb == 0.0) | np.isneginf(lb))
    is_slack &= (np.count_nonzero(G, axis=0) == 1) & (G.min(axis=0) == -1.0)
    cols = np.flatnonzero(is_slack)
    k = cols.size
    if k and not np.array_equal(cols, np.arange(G.shape[1] - k, G.shape[1])):
        raise ValueError(f"slack columns must be the last ones of x, found {cols}")
    return np.argmin(G[:, cols], axis=0) if k else np.zeros(0, dtype=np.intp)


def configured(solver: Any, options: Mapping[str, Any]) -> Any:
    """``solver`` with each of ``options`` set on its ``settings`` object."""
    for key, value in options.items():
        setattr(solver.settings, key, value)
    return solver


class ShapedBackend:
    """A solver's own API with its setup made for one problem shape and reused every step.

    Subclasses give ``name`` (the registered name, whose library's defaults it takes),
    ``_setup(n, m, slack_rows)`` (for ``G (m, n)``, ``slack_rows`` from :func:`slack_structure`)
    and ``_solve(P, q, G, h, lb, ub)``, which returns ``(x, SOLVED)`` or :meth:`_failed` of the
    solver's own status. The setup is made again only when the shape changes (a different number
    of obstacle points). The solver's own status of the last solve is ``last_status``; a failed
    solve returns ``(None, "not_found")``, the filter's word for it.

    ``warm_start`` (default off: every answer depends on that step's data only, so runs are
    reproducible bit for bit whatever came before, e.g. after unpickling a filter; ``True``: the
    solver's own warm start, described in each subclass).
    """

    name: ClassVar[str]

    def __init__(self, options: Mapping[str, Any] | None = None, warm_start: bool = False):
        self.options = check_options(self.name, options)  # checked now, not at the first step
        self.warm_start = warm_start
        self.shape: tuple[int, int] | None = None  # (m, n) of G at the last setup
        self.last_status = ""
        self.iterations = 0
        self.x = np.zeros(0)

    def prepare(self, problem: qpsolvers.Problem) -> None:
        """Set up for ``problem``'s shape (unless already set up for it)."""
        G = _inequalities(problem)[0]
        if G.shape != self.shape:
            m, n = G.shape
            if n < 1:
                raise ValueError(f"{self.name} needs a variable, got G of shape {G.shape}")
            self.x = np.zeros(n)
            self._setup(n, m, slack_structure(problem))
            self.shape = G.shape

    def solve(self, problem: qpsolvers.Problem) -> tuple[np.ndarray | None, str]:
        if problem.G is None or problem.G.shape != self.shape:
            self.prepare(problem)
        return self._solve(problem.P, problem.q, problem.G, problem.h, problem.lb, problem.ub)

    def _failed(self, status: str) -> tuple[None, str]:
        self.last_status = status
        return None, "not_found"

    def _setup(self, n: int, m: int, slack_rows: np.ndarray) -> None:
        raise NotImplementedError

    def _solve(self, P, q, G, h, lb, ub) -> tuple[np.ndarray | None, str]:
        raise NotImplementedError
