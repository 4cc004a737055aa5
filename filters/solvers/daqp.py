"""``"daqp"``: DAQP's ``Model`` (dual active set) with the slacks as explicit variables."""

from __future__ import annotations

from collections.abc import Mapping
from ctypes import c_int
from typing import Any

import numpy as np

from .. import _kernels
from .._jit import f64
from .base import SOLVED, ShapedBackend

__all__ = ["DaqpBackend"]

#: DAQP's (and ours, for it) stand-in for an infinite bound.
DAQP_INF = 1e30
_SCALED, _NEW_H, _NEW_BL = _kernels.DAQP_SCALED, _kernels.DAQP_NEW_H, _kernels.DAQP_NEW_BL


class DaqpBackend(ShapedBackend):
    """DAQP's ``Model`` with the slacks as explicit variables.

    The bounds go first in DAQP's constraint list (``bupper = [ub; h]``, ``blower = [lb; -inf]``),
    the rows after, written by the compiled ``filters._kernels._daqp_inputs`` (inside the
    filter's build step when the filter solves with DAQP, then :meth:`solve_prepared`).
    ``Model.update`` takes the new data and refreshes DAQP's internal LDP form (one Cholesky of
    P); P and blower are passed only when they changed (a diagonal P equal bit for bit to the
    last one passed has that factor already: ~0.8 us a step less, the same answer bit for bit,
    tested).
    ``warm_start=True`` starts each solve from the previous step's active set; off (the
    default), from the empty set, at ~2 us more on this project's QPs (BENCHMARKS.md).

    ``scale_rows`` (``"hard"``, the default: the rows without a slack; ``True``: every row;
    ``False``: none): a row ``G_i x <= h_i`` is passed divided by ``||G_i||`` (the same
    half-space). DAQP does not rescale rows itself and declares a row whose ``||G_i P^-1/2||^2``
    is below its ``zero_tol`` (1e-11) linearly dependent: a hard row with coefficients ~1e-5
    against ``P ~ 1e4`` is then ignored (measured: violated by 2e-5). A soft row cannot be: its
    slack column alone gives it ``1 / (2 l)`` there. Scaling every row costs ~5 us a step
    (measured); a single hard row (the filter's passivity row) is scaled only when its norm is
    outside [1e-3, 1e3].
    """

    name = "daqp"

    def __init__(
        self,
        options: Mapping[str, Any] | None = None,
        warm_start: bool = False,
        scale_rows: bool | str = "hard",
    ) -> None:
        if scale_rows not in (True, False, "hard"):
            raise ValueError(f"scale_rows must be 'hard', True or False, got {scale_rows!r}")
        super().__init__(options, warm_start)
        self.scale_rows = scale_rows

    def _setup(self, n: int, m: int, slack_rows: np.ndarray) -> None:
        import daqp

        # the scaled rows, bupper, blower and the last P: views into one buffer (the filter's
        # build kernel fills them: filters._kernels.pack_layout reads dflat_offsets, _row_mode)
        sizes = {"G": m * n, "bupper": n + m, "blower": n + m, "P_last": n * n + 1}
        offsets, end = {}, 0
        for key, size in sizes.items():
            offsets[key] = end
            end += -(-size // 8) * 8
        self._dflat = np.zeros(end)
        self.dflat_offsets = offsets
        G, bu, bl, P_last = (self._dflat[offsets[k] : offsets[k] + sizes[k]] for k in sizes)
        self._G, self._bupper, self._blower, self._P_last = G.reshape(m, n), bu, bl, P_last
        self._blower[n:] = -DAQP_INF
        self._P_last[:] = np.nan  # the P last passed, flat, then 1.0 if diagonal (NaN: none yet)
        # per row, for _daqp_inputs: 0 as is, 1 scaled, 2 scaled if badly scaled
        self._row_mode = np.zeros(m, dtype=np.int64)
        if self.scale_rows == "hard":
            hard = np.setdiff1d(np.arange(m), slack_rows)
            self._row_mode[hard] = 2 if hard.size == 1 else 1
        elif self.scale_rows:
            self._row_mode[:] = 1
        self._model = daqp.Model()
        self._sense0 = np.zeros(n + m, dtype=c_int)  # all inactive (cold start)
        self._sense = self._sense0.copy()
        self._ready = False

    def _solve(self, P, q, G, h, lb, ub):
        inputs = _kernels.kernels().daqp_inputs
        buffers = (self._row_mode, self._G, self._bupper, self._blower)
        try:
            flags = inputs(G, h, lb, ub, *buffers, P, self._P_last)
        except TypeError:  # another dtype or layout: as float64 C arrays
            P, q, G, h, lb, ub = (f64(v) for v in (P, q, G, h, lb, ub))
            flags = inputs(G, h, lb, ub, *buffers, P, self._P_last)
        return self.solve_prepared(P, q, G, flags)

    def solve_prepared(self, P, q, G, flags: int) -> tuple[np.ndarray | None, str]:
        """:meth:`solve` once ``_daqp_inputs`` has filled this backend's buffers from ``P``,
        ``G``, ``h``, ``lb``, ``ub`` of the set-up shape (the filter's build kernel does):
        ``flags`` what it returned."""
        bu, model = self._bupper, self._model
        if flags & _SCALED:
            G = self._G
        if self._ready:  # None: unchanged; DAQP copies sense (never writes into it: tested)
            flag = model.update(
                H=P if flags & _NEW_H else None,
                f=q,
                A=G,
                bupper=bu,
                blower=self._blower if flags & _NEW_BL else None,
                sense=None if self.warm_start else self._sense0,
            )
        else:
            self._sense[:] = self._sense0
            flag, _ = model.setup(P, q, G, bu, self._blower, self._sense)
            model.settings = self.options
            self._ready = flag >= 0
        if flag < 0:
            self._ready = False  # set up from scratch next time
            return self._failed(f"daqp:setup {flag}")
        x, _, exitflag, info = model.solve()  # x: a fresh array each call
        self.iterations = info["iterations"]
        if exitflag <= 0:
            self._ready = False  # a failed solve can leave a bad working set: start clean
            return self._failed(f"daqp:{exitflag}")
        self.x = x
        self.last_status = SOLVED
        return x, SOLVED


BACKENDS = {"daqp": DaqpBackend}
