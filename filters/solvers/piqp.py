"""``"piqp"``: PIQP's dense interior-point solver, on the QP without the rows the bounds imply."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from .. import _kernels
from .._jit import f64
from .base import SOLVED, ShapedBackend, configured

__all__ = ["PiqpBackend"]


class PiqpBackend(ShapedBackend):
    """PIQP's ``DenseSolver``: ``setup`` each step (the default: the answer depends on this
    step's data only, at the same cost on this project's QPs, BENCHMARKS.md), or ``update``
    (``warm_start=True``).

    Each step PIQP gets the QP without the rows the bounds imply, the same solution
    (``filters._kernels._piqp_reduce``, then ``_piqp_expand``): most often the filter's
    joint-limit rows, some obstacle rows and the passivity row, 103 -> 60 us per solve on the
    benchmark's recorded QPs. The kept rows have bounded right-hand sides (PIQP stops at its
    iteration limit on a huge ``h_i``: see :func:`~.proxqp.cap_redundant_rows`). PIQP reads
    ``P``'s upper triangle and wants column-major matrices: the reduced ``P`` and ``G`` are.
    """

    name = "piqp"

    def __init__(self, options: Mapping[str, Any] | None = None, warm_start: bool = False):
        import piqp

        super().__init__(options, warm_start)
        self._piqp = piqp
        self._solver = configured(piqp.DenseSolver(), self.options)

    def _setup(self, n: int, m: int, slack_rows: np.ndarray) -> None:
        self._slack_col = np.full(m, -1, dtype=np.int64)  # the slack column of each row
        self._slack_col[slack_rows] = np.arange(n - slack_rows.size, n)
        self._Pr = np.empty(n * n)
        self._qr, self._lbr, self._ubr = np.empty(n), np.empty(n), np.empty(n)
        self._Gr, self._hr = np.empty(max(m * n, 1)), np.empty(max(m, 1))
        self._cols, self._rows = np.empty(n, dtype=np.int64), np.empty(max(m, 1), dtype=np.int64)
        self._dims: tuple[int, int] | None = None  # (nr, mr) of the last PIQP setup

    def _solve(self, P, q, G, h, lb, ub):
        k = _kernels.kernels()
        reduce, expand = k.piqp_reduce, k.piqp_expand
        buffers = (self._slack_col, self._Pr, self._qr, self._Gr, self._hr, self._lbr, self._ubr)
        try:
            nr, mr = reduce(P, q, G, h, lb, ub, *buffers, self._cols, self._rows)
        except TypeError:  # another dtype or layout: as float64 C arrays
            P, q, G, h, lb, ub = (f64(v) for v in (P, q, G, h, lb, ub))
            nr, mr = reduce(P, q, G, h, lb, ub, *buffers, self._cols, self._rows)
        Pr = self._Pr[: nr * nr].reshape(nr, nr).T  # column-major views
        Gr = self._Gr[: mr * nr].reshape(nr, mr).T if mr else None
        hr = self._hr[:mr] if mr else None
        qr, lbr, ubr = self._qr[:nr], self._lbr[:nr], self._ubr[:nr]
        solver = self._solver
        if self.warm_start and self._dims == (nr, mr):
            solver.update(P=Pr, c=qr, G=Gr, h_u=hr, x_l=lbr, x_u=ubr)
        else:
            solver.setup(Pr, qr, None, None, Gr, None, hr, lbr, ubr)
            self._dims = (nr, mr)
        status = solver.solve()
        result = solver.result
        self.iterations = result.info.iter
        if status != self._piqp.PIQP_SOLVED:
            # a failed solve may leave a bad state
            self._solver = configured(self._piqp.DenseSolver(), self.options)
            self._dims = None
            return self._failed(f"piqp:{status.name}")
        xr = np.array(result.x, dtype=float)  # result.x: read-only
        expand(xr, nr, self._cols, G, h, self._slack_col, self.x)
        self.last_status = SOLVED
        return self.x, SOLVED


BACKENDS = {"piqp": PiqpBackend}
