"""One convex QP per step: its layout, its assembly into preallocated arrays, an answer's check.

Decision variable ``x = [q_dot (n); delta (n_s)]`` (one slack per soft CBF row). qpsolvers form
``min 1/2 x^T P x + q^T x  s.t.  G x <= h,  lb <= x <= ub`` with::

    P = 2 diag(W 1_n, l),   q = [-2 W q_dot_ref; 0]          (W = min(1 + kappa ||F_e||^2, W_max))

so ``1/2 x^T P x + q^T x + W ||q_dot_ref||^2 = ||q_dot - q_dot_ref||^2_W + sum_m l_m delta_m^2``.
Rows, in this order (:class:`QPLayout` keeps the slices): the obstacle rows (one per robot
point), the joint-limit rows, the table rows (if any), the goal row (if enabled), the passivity
row (if the tank is used, never a slack). Soft rows carry ``-1`` in their slack column, written
once. Bounds: the joint speed limits (and acceleration limits) on ``q_dot``, ``0 <= delta``.

Building and solving are separate (mink's ``build_ik`` / ``solve_ik``): :class:`QPAssembler`
fills one ``qpsolvers.Problem`` whose arrays are allocated once per layout; a backend of
:mod:`filters.solvers` solves it; :func:`check_solution` then checks the answer (finite, every
row and bound within ``tol``) whatever status the solver reported.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import qpsolvers

__all__ = ["FLAT_FIELDS", "QPAssembler", "QPLayout", "check_solution"]


@dataclass(frozen=True)
class QPLayout:
    """Sizes and row/column slices of the QP, fixed for a number ``k`` of obstacle points.

    ``families``: ``(name, rows slice, slack column slice or None for hard rows)``.
    """

    n: int
    n_slack: int
    n_rows: int
    obstacle: slice
    joint_limits: slice
    goal: slice | None
    passivity: int | None
    families: tuple[tuple[str, slice, slice | None], ...]

    @property
    def nx(self) -> int:
        return self.n + self.n_slack

    @staticmethod
    def build(
        n: int, k: int, goal: bool, passivity: bool, hard: Mapping[str, bool], table: int = 0
    ) -> QPLayout:
        """Layout for ``n`` joints, ``k`` obstacle points, ``table`` table rows (links);
        ``hard[name]`` rows get no slack."""
        sizes = (
            [("obstacle", k), ("joint_limits", n)]
            + ([("table", table)] if table else [])
            + ([("goal", 1)] if goal else [])
        )
        fams: list[tuple[str, slice, slice | None]] = []
        row, col = 0, n
        for name, m in sizes:
            cols = None if hard.get(name, False) else slice(col, col + m)
            fams.append((name, slice(row, row + m), cols))
            row, col = row + m, col if cols is None else col + m
        slices = {name: rows for name, rows, _ in fams}
        return QPLayout(
            n=n,
            n_slack=col - n,
            n_rows=row + 1 if passivity else row,
            obstacle=slices["obstacle"],
            joint_limits=slices["joint_limits"],
            goal=slices.get("goal"),
            passivity=row if passivity else None,
            families=tuple(fams),
        )


#: QPAssembler's arrays in its flat buffer, in this order
FLAT_FIELDS = ("P", "q", "_A", "_b", "_r", "lb", "ub", "slack_weights")
#: the arrays a pickle keeps (the rest is made again from the layout)
_PICKLED = ("P", "q", "_A", "_b", "lb", "ub")


class QPAssembler:
    """Preallocated ``P, q, G, h, lb, ub`` and the one ``qpsolvers.Problem`` over them.

    Per step, only values are written (no new matrices): the compiled build step writes the
    objective and the rows (:mod:`filters._kernels`; a user's barrier classes theirs into
    :meth:`rows` views), :meth:`set_bounds` the bounds. ``problem`` is the live object
    (overwritten next step).
    """

    def __init__(self, layout: QPLayout, slack_weights: Mapping[str, float]):
        self.layout = L = layout
        self._slack_weight_map = dict(slack_weights)
        n, nx, m = L.n, L.nx, L.n_rows
        # every array a contiguous view into one buffer, each starting on a 64-byte boundary
        # (the compiled fast path takes the buffer and FLAT_FIELDS' offsets as one argument)
        shapes = {
            "P": (nx, nx),
            "q": (nx,),
            "_A": (m + 2 * nx, nx),
            "_b": (m + 2 * nx,),
            "_r": (m + 2 * nx,),
            "lb": (nx,),
            "ub": (nx,),
            "slack_weights": (L.n_slack,),
        }
        offsets, end = {}, 0
        for name in FLAT_FIELDS:
            offsets[name] = end
            end += -(-math.prod(shapes[name]) // 8) * 8
        self._flat = np.zeros(end)
        #: offset of each array of FLAT_FIELDS in ``_flat`` (float64 entries)
        self.flat_offsets = offsets
        view = {
            k: self._flat[o : o + math.prod(shapes[k])].reshape(shapes[k])
            for k, o in offsets.items()
        }
        self.P, self.q, self._A, self._b = view["P"], view["q"], view["_A"], view["_b"]
        self.lb, self.ub, self.slack_weights = view["lb"], view["ub"], view["slack_weights"]
        # G and h are the top of a stacked system A x <= b, [G; -I; I] x <= [h; -lb; ub]: the
        # solution check is then one matrix-vector product. G, h stay contiguous arrays.
        self.A, self.G, self.h = self._A, self._A[:m], self._b[:m]
        self._A[m : m + nx] = -np.eye(nx)
        self._A[m + nx :] = np.eye(nx)
        self.ub[:] = np.inf
        self._b[m + nx :] = np.inf
        #: the row of each slack column in column order, and the rows without slack
        self.soft_rows = [
            i for _, r, c in L.families if c is not None for i in range(r.start, r.stop)
        ]
        self.hard_rows = [i for _, r, c in L.families if c is None for i in range(r.start, r.stop)]
        sd = np.arange(n, nx)
        self.G[self.soft_rows, sd] = -1.0
        for name, _, cols in L.families:
            if cols is not None:
                self.slack_weights[cols.start - n : cols.stop - n] = slack_weights[name]
        self.P[sd, sd] = 2.0 * self.slack_weights
        self.slack_weight_sum = float(self.slack_weights.sum())
        self.problem = qpsolvers.Problem(
            self.P, self.q, self.G, self.h, None, None, self.lb, self.ub
        )
        self._row_views = {name: (self.G[rows, :n], self.h[rows]) for name, rows, _ in L.families}
        #: ``(name, (start, stop))`` per family: its slack entries ``x[start:stop]`` (None: hard)
        self.slack_spans = tuple(
            (name, None if cols is None else (cols.start, cols.stop))
            for name, _rows, cols in L.families
        )
        self.slack_names = tuple(name for name, _ in self.slack_spans)

    def __getstate__(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in ("layout", "_slack_weight_map", *_PICKLED)}

    def __setstate__(self, state: dict[str, Any]) -> None:
        QPAssembler.__init__(self, state["layout"], state["_slack_weight_map"])
        for k in _PICKLED:
            getattr(self, k)[...] = state[k]

    def rows(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Views ``(G[rows, :n], h[rows])`` of a row family, for its barrier to write into
        (the same view objects every step)."""
        return self._row_views[name]

    def set_bounds(self, lb: np.ndarray, ub: np.ndarray) -> None:
        L = self.layout
        n, m = L.n, L.n_rows
        self.lb[:n] = lb
        self.ub[:n] = ub
        np.negative(self.lb, out=self._b[m : m + L.nx])
        self._b[m + L.nx :] = self.ub

    def snapshot(self) -> qpsolvers.Problem:
        """A deep copy of the current problem (safe to keep across steps)."""
        return copy.deepcopy(self.problem)


def check_solution(
    problem: qpsolvers.Problem, x: np.ndarray | None, tol: float
) -> tuple[str, float]:
    """Check ``x`` against every row and bound: returns ``(status, max_violation)``.

    ``status`` is ``"solved"`` if ``x`` is finite, has the right shape and violates no row or
    bound by more than ``tol`` (absolute, in the units of each row); otherwise ``"not_found"``,
    ``"non_finite"`` or ``"residual"``. ``max_violation`` is ``max(G x - h, lb - x, x - ub, 0)``.
    """
    if x is None:
        return "not_found", math.inf
    if x.shape != problem.q.shape or not np.isfinite(x).all():
        return "non_finite", math.inf
    viol = 0.0
    if problem.G is not None and problem.G.shape[0]:
        viol = max(viol, float((problem.G @ x - problem.h).max()))
    if problem.lb is not None:
        viol = max(viol, float((problem.lb - x).max()))
    if problem.ub is not None:
        viol = max(viol, float((x - problem.ub).max()))
    return ("solved" if viol <= tol else "residual"), viol
