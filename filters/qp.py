"""One convex QP per step: its layout, its assembly into preallocated arrays, an answer's check.

Decision variable ``x = [q_dot (n); delta (n_s)]`` (one slack per soft CBF row). qpsolvers form
``min 1/2 x^T P x + q^T x  s.t.  G x <= h,  lb <= x <= ub`` with::

    P = 2 diag(W 1_n, l),   q = [-2 W q_dot_ref; 0]          (W = min(1 + kappa ||F_e||^2, W_max))

so ``1/2 x^T P x + q^T x + W ||q_dot_ref||^2 = ||q_dot - q_dot_ref||^2_W + sum_m l_m delta_m^2``.
Rows, in this order (:class:`QPLayout` keeps the slices): the obstacle rows (one per robot
point), the joint-limit rows, the goal row (if enabled), the passivity row (if the tank is used,
never a slack). Soft rows carry ``-1`` in their slack column, written once. Bounds: the joint speed
limits (and acceleration limits) on ``q_dot``, ``0 <= delta``.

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
        row = 0
        col = n
        fams = []
        slices = {}
        for name, m in sizes:
            rows = slice(row, row + m)
            cols = None if hard.get(name, False) else slice(col, col + m)
            if cols is not None:
                col += m
            fams.append((name, rows, cols))
            slices[name] = rows
            row += m
        pas = None
        if passivity:
            pas = row
            row += 1
        return QPLayout(
            n=n,
            n_slack=col - n,
            n_rows=row,
            obstacle=slices["obstacle"],
            joint_limits=slices["joint_limits"],
            goal=slices.get("goal"),
            passivity=pas,
            families=tuple(fams),
        )


#: QPAssembler's arrays in its flat buffer, in this order
FLAT_FIELDS = ("P", "q", "_A", "_b", "_r", "lb", "ub", "slack_weights")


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
        nx = L.nx
        m = L.n_rows
        # every array a contiguous view into one buffer, each starting on a 64-byte boundary
        # (the compiled fast path takes the buffer and FLAT_FIELDS' offsets as one argument)
        sizes = {
            "P": nx * nx,
            "q": nx,
            "_A": (m + 2 * nx) * nx,
            "_b": m + 2 * nx,
            "_r": m + 2 * nx,
            "lb": nx,
            "ub": nx,
            "slack_weights": L.n_slack,
        }
        offsets, end = {}, 0
        for name in FLAT_FIELDS:
            offsets[name] = end
            end += -(-sizes[name] // 8) * 8
        self._flat = np.zeros(end)
        #: offset of each array of FLAT_FIELDS in ``_flat`` (float64 entries)
        self.flat_offsets = offsets

        def view(name, shape):
            o = offsets[name]
            return self._flat[o : o + sizes[name]].reshape(shape)

        self.P = view("P", (nx, nx))
        self.q = view("q", (nx,))
        # G and h are the top of a stacked system [G; -I; I] x <= [h; -lb; ub]: the solution
        # check is then one matrix-vector product (:meth:`check`). G, h stay contiguous arrays.
        self._A = view("_A", (m + 2 * nx, nx))
        self._b = view("_b", (m + 2 * nx,))
        self._A[m : m + nx] = -np.eye(nx)
        self._A[m + nx :] = np.eye(nx)
        self._r = view("_r", (m + 2 * nx,))
        self.G = self._A[:m]
        self.h = self._b[:m]
        self.lb = view("lb", (nx,))
        self.ub = view("ub", (nx,))
        self.ub[:] = np.inf
        self._b[m + nx :] = np.inf
        self._diag_q = np.arange(L.n)
        self.slack_weights = view("slack_weights", (L.n_slack,))
        for name, rows, cols in L.families:
            if cols is None:
                continue
            k = rows.stop - rows.start
            self.G[rows.start + np.arange(k), cols.start + np.arange(k)] = -1.0
            self.slack_weights[cols.start - L.n : cols.stop - L.n] = slack_weights[name]
        sd = np.arange(L.n, nx)
        self.P[sd, sd] = 2.0 * self.slack_weights
        self.problem = qpsolvers.Problem(
            self.P, self.q, self.G, self.h, None, None, self.lb, self.ub
        )
        self._bind_views()

    def _bind_views(self) -> None:
        """Views computed once (rebuilt after unpickling, where views become copies)."""
        L = self.layout
        n = L.n
        self.A = self._A
        self._row_views = {name: (self.G[rows, :n], self.h[rows]) for name, rows, _ in L.families}
        #: the row of each slack column in column order, and the rows without slack
        self.soft_rows = [
            i for _, r, c in L.families if c is not None for i in range(r.start, r.stop)
        ]
        self.hard_rows = [i for _, r, c in L.families if c is None for i in range(r.start, r.stop)]
        self.slack_weight_sum = float(self.slack_weights.sum())
        #: ``(name, (start, stop))`` per family: its slack entries ``x[start:stop]`` (None: hard)
        self.slack_spans = tuple(
            (name, None if cols is None else (cols.start, cols.stop))
            for name, _rows, cols in L.families
        )
        self.slack_names = tuple(name for name, _ in self.slack_spans)
        self.bounds_written = False

    def __getstate__(self) -> dict[str, Any]:
        state = {
            k: v
            for k, v in self.__dict__.items()
            if k in ("layout", "_slack_weight_map", "P", "q", "_A", "_b", "lb", "ub")
        }
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        QPAssembler.__init__(self, state["layout"], state["_slack_weight_map"])
        for k in ("P", "q", "_A", "_b", "lb", "ub"):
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
        self.bounds_written = True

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
