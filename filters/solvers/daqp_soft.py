"""``"daqp-soft"``: DAQP's ``Model`` with the slacked rows as DAQP soft constraints."""

from __future__ import annotations

from ctypes import c_int

import numpy as np

from .base import SOLVED, ShapedBackend
from .daqp import DAQP_INF

__all__ = ["DaqpSoftBackend"]


class DaqpSoftBackend(ShapedBackend):
    """DAQP's ``Model`` with the slacked rows as DAQP soft constraints: no slack columns.

    The problem has ``x = [z (n - k); delta (k)]``; slack ``delta_j`` appears only in row
    ``slack_rows[j]`` of ``G`` (:func:`~.base.slack_structure`) with coefficient -1, in ``P`` only
    on its diagonal (``P_jj = 2 l_j``), not in ``q``, with ``lb_j`` 0 or -inf and ``ub_j`` +inf.
    Then ``delta_j = max(0, G_i z - h_i)`` at the optimum and the problem equals
    ``min 1/2 z'Hz + f'z + sum_j l_j max(0, a_j z - b_j)^2`` over ``z`` alone, which is what
    DAQP's soft constraints solve: with per-row weights (``Model.soft_weights``) DAQP penalises a
    soft row's violation ``s`` by ``s^2 / (2 rho)`` (measured, see the tests), so
    ``rho_j = 1 / P_jj``. The slacks are rebuilt from ``z``. Every row is passed divided by its
    norm (see :class:`~.daqp.DaqpBackend`; a soft row divided by ``s_j = ||a_j||`` has violation
    ``delta_j / s_j``, hence ``rho_j = 1 / (P_jj s_j^2)``).
    """

    name = "daqp-soft"

    def _setup(self, n: int, m: int, slack_rows: np.ndarray) -> None:
        import daqp

        k = slack_rows.size
        if k > n - 1:
            raise ValueError(f"daqp-soft needs a variable besides the {k} slacks (n={n})")
        self.nz = nz = n - k
        self.slack_rows = slack_rows
        self._model = daqp.Model()
        self._bupper, self._blower = np.empty(nz + m), np.empty(nz + m)
        self._blower[nz:] = -DAQP_INF
        self._sense0 = np.zeros(nz + m, dtype=c_int)
        self._soft_idx = nz + slack_rows  # soft rows in DAQP's list (bounds first)
        self._sense0[self._soft_idx] = 8  # DAQP_SOFT, inactive
        self._sense = self._sense0.copy()
        self._rho = np.ones(nz + m)  # bounds and hard rows: unused
        self._H, self._f, self._A = np.empty((nz, nz)), np.empty(nz), np.empty((m, nz))
        self._As, self._s = np.empty((m, nz)), np.ones(m)  # the rows scaled, their norms
        self._ready = False

    def _solve(self, P, q, G, h, lb, ub):
        nz, rows = self.nz, self.slack_rows
        H, A, f, bu, bl = self._H, self._A, self._f, self._bupper, self._blower
        H[:] = P[:nz, :nz]
        f[:] = q[:nz]
        A[:] = G[:, :nz]
        np.minimum(ub[:nz], DAQP_INF, out=bu[:nz])
        np.maximum(lb[:nz], -DAQP_INF, out=bl[:nz])
        s = np.sqrt(np.einsum("ij,ij->i", A, A, out=self._s), out=self._s)
        np.maximum(s, 1e-150, out=s)  # a zero row stays zero, its bound +-huge
        np.divide(A, s[:, None], out=self._As)
        np.divide(h, s, out=bu[nz:])
        np.minimum(bu[nz:], DAQP_INF, out=bu[nz:])
        ss = s[rows]
        self._rho[self._soft_idx] = 1.0 / (np.diagonal(P)[nz:] * ss * ss)
        model = self._model
        if self._ready:  # None: unchanged; DAQP copies sense (as in DaqpBackend)
            sense = None if self.warm_start else self._sense0
            flag = model.update(H=H, f=f, A=self._As, bupper=bu, blower=bl, sense=sense)
        else:
            self._sense[:] = self._sense0
            flag, _ = model.setup(H, f, self._As, bu, bl, self._sense)
            model.settings = self.options
            self._ready = flag >= 0
        if flag < 0:
            self._ready = False
            return self._failed(f"daqp:setup {flag}")
        model.soft_weights(rho_u=self._rho)
        z, _, exitflag, info = model.solve()
        self.iterations = info["iterations"]
        if exitflag <= 0:
            self._ready = False
            return self._failed(f"daqp:{exitflag}")
        x = self.x
        x[:nz] = z
        # delta_j = max(0, a_j z - b_j), the optimum whether lb_j is 0 or -inf
        np.maximum(A[rows] @ z - h[rows], 0.0, out=x[nz:])
        self.last_status = SOLVED
        return x, SOLVED


BACKENDS = {"daqp-soft": DaqpSoftBackend}
