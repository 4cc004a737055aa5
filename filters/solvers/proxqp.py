"""``"proxqp"``: ProxQP dense (``proxsuite.proxqp.dense.QP``, proximal ALM) with box constraints."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from .base import SOLVED, ShapedBackend, configured

__all__ = ["ProxqpBackend", "cap_redundant_rows"]

#: ProxQP's stand-in for an infinite bound (it does not accept inf).
PROXQP_INF = 1e20


def cap_redundant_rows(G, h, lb, ub, work: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``out = min(h, max_box(G x) + 1)``: the same feasible set, bounded right-hand sides.

    ``max_box(G_i x)`` (over ``lb <= x <= ub``) is ``sum_j max(G_ij lb_j, G_ij ub_j)``; a row
    with ``h_i`` above it is implied by the bounds. Interior-point solvers fail on such a row with
    a huge ``h_i`` (measured: PIQP at its iteration limit on the filter's passivity row written
    ``rhs / ||a||`` with ``||a|| ~ 1e-11``, ``h ~ 5e10``); capping it changes nothing else.
    """
    with np.errstate(invalid="ignore"):
        np.multiply(G, lb, out=work)
        np.maximum(work, G * ub, out=work)
    work[G == 0.0] = 0.0  # 0 * inf
    np.add.reduce(work, axis=1, out=out)
    out += 1.0
    return np.minimum(h, out, out=out)


class ProxqpBackend(ShapedBackend):
    """ProxQP dense with the rows as ``l <= C x <= u`` (``l = -1e20``, ProxQP's infinity), their
    right-hand sides capped (:func:`cap_redundant_rows`), the bounds as its box constraints.
    ``warm_start=True``: ``update`` and a start from the previous step's primal-dual solution;
    off (the default): ``init`` each step, so the answer depends on this step only."""

    name = "proxqp"

    def __init__(self, options: Mapping[str, Any] | None = None, warm_start: bool = False):
        from proxsuite import proxqp

        super().__init__(options, warm_start)
        self._proxqp = proxqp

    def _new_qp(self):
        qp = configured(self._proxqp.dense.QP(*self._dims, True), self.options)
        if self.warm_start:
            qp.settings.initial_guess = self._proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        return qp

    def _setup(self, n: int, m: int, slack_rows: np.ndarray) -> None:
        self._dims = (n, 0, m)
        self._qp = self._new_qp()
        self._l, self._u, self._work = np.full(m, -PROXQP_INF), np.empty(m), np.empty((m, n))
        self._lb, self._ub = np.empty(n), np.empty(n)
        self._ready = False

    def _solve(self, P, q, G, h, lb, ub):
        cap_redundant_rows(G, h, lb, ub, self._work, self._u)
        np.minimum(self._u, PROXQP_INF, out=self._u)
        np.maximum(lb, -PROXQP_INF, out=self._lb)
        np.minimum(ub, PROXQP_INF, out=self._ub)
        qp = self._qp
        if self._ready and self.warm_start:
            qp.update(P, q, None, None, G, self._l, self._u, self._lb, self._ub)
        else:
            qp.init(P, q, None, None, G, self._l, self._u, self._lb, self._ub)
            self._ready = True
        qp.solve()
        info = qp.results.info
        self.iterations = info.iter
        if info.status != self._proxqp.QPSolverOutput.PROXQP_SOLVED:
            self._qp = self._new_qp()
            self._ready = False
            return self._failed(f"proxqp:{info.status.name}")
        self.x[:] = qp.results.x
        self.last_status = SOLVED
        return self.x, SOLVED


BACKENDS = {"proxqp": ProxqpBackend}
