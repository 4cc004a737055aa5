"""The safety filter: state record + nominal joint velocity -> safe joint velocity + report.

One step (DESIGN.md section 5, docs/ARCHITECTURE.md "Timing of one step") is two compiled calls
around the solve (:mod:`filters._kernels`): the F/T sample, the admittance, the objective and the
rows before it; the checks of the answer, the command, the anti-wind-up and the tank after it.
Barriers of other classes (a user's) write their rows from the objects
(:meth:`filters.barriers.Barrier.compute_rows`) into the same problem; the rest is the same.

With a person in the record (``human_capsules`` not empty) and ``FilterConfig.human_D_min`` set
(the default), the families ``human`` (and ``ssm``, ``pfl`` if configured) get one row per pair
of capsules within the cut-off: their rows come in blocks of four (made larger on the step that
needs them, smaller after 250 steps that need fewer), the unused ones ``0 <= 0``.

Faults: a non-finite wrench entry is a dropout (the admittance sees 0, the tank the last valid
value and only losses); a sample repeated bit for bit ``wrench_stale_steps`` times is a frozen
sensor (a dropout of every entry); a non-finite entry in another field gives zero velocity and
``fault = "non_finite_state: <field>"``; a malformed command or record (shape, ``dt``) raises
:class:`~filters.exceptions.FilterInputError`; arrays of another dtype or layout are converted.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np
import qpsolvers

from . import _kernels as K
from .admittance import VariableAdmittance
from .barriers import (
    HUMAN_PARAMS,
    GoalBarrier,
    HumanBarrier,
    JointLimitBarrier,
    ObstacleBarrier,
    PFLBarrier,
    SSMBarrier,
    TableBarrier,
)
from .config import FilterConfig
from .evaluation import evaluate
from .exceptions import FilterInputError
from .qp import QPAssembler, QPLayout
from .report import BarrierSummary, FilterReport, human_values
from .solvers import make_backend
from .solvers.daqp import DaqpBackend
from .state import _as_float64, _NeedsConversion
from .tank import EnergyTank

__all__ = ["FilterReport", "SafetyFilter"]

_pc = time.perf_counter
_min_reduce = np.minimum.reduce
_NO_X = np.zeros(0)  # finish_step's x when the solver returned none
_STANDARD = {
    "obstacle": ObstacleBarrier, "joint_limits": JointLimitBarrier, "goal": GoalBarrier,
    "table": TableBarrier, "human": HumanBarrier, "ssm": SSMBarrier, "pfl": PFLBarrier,
}  # fmt: skip
#: finish_step's codes -> the report's qp_status (None: the solver's own status)
_STATUS = ("solved", None, "non_finite", "residual", None, "suboptimal")
_STATE_FIELDS: tuple[str, ...] = ("q", "p", "J", "points", "point_jacobians", "point_radii")
_STATE_FIELDS += ("obstacle_pos", "obstacle_vel")
_ROW_BLOCK, _SHRINK_STEPS = 4, 250  # a human family's rows: see the module's docstring
_NO_HUMAN = (None, None, None)  # the summary's human values without a person


def _blocks(count: float) -> int:
    """Rows for ``count`` pairs: whole blocks of :data:`_ROW_BLOCK`."""
    return -(-int(count) // _ROW_BLOCK) * _ROW_BLOCK


def _with_families(L: QPLayout, extra: list[tuple[str, int]], hard: Mapping[str, bool]) -> QPLayout:
    """``L`` with the row families ``extra`` (name, rows) after its own and before the
    passivity row, each with a slack per row unless ``hard[name]``."""
    if not extra:
        return L
    row, col = L.n_rows - (L.passivity is not None), L.n + L.n_slack
    fams = list(L.families)
    for name, m in extra:
        cols = None if hard.get(name, False) else slice(col, col + m)
        col += 0 if cols is None else m
        fams.append((name, slice(row, row + m), cols))
        row += m
    pas = None if L.passivity is None else row
    return dataclasses.replace(
        L, n_slack=col - L.n, n_rows=row + (pas is not None), passivity=pas, families=tuple(fams)
    )


class _Packed(NamedTuple):
    """What the compiled step needs for one problem layout (made again when one changes)."""

    asm: QPAssembler
    std: bool  # the standard barriers: their rows are written by the build kernel
    daqp: DaqpBackend | None  # the DAQP backend whose inputs the build kernel writes
    ib: np.ndarray
    dflat: np.ndarray  # its buffer (replaced if it sets up for another shape)
    rows: tuple[int, int, int]  # obstacle and table rows, rows of each human family
    M: np.ndarray  # the admittance's gains they were made for (compared by identity)
    D: np.ndarray
    version: int  # of the barriers (a barrier replaced) they were made for
    slack: np.ndarray  # views into fp
    F_rep: np.ndarray
    F_tank: np.ndarray


class SafetyFilter:
    """Tank-plus-CBF safety filter (Benzi and Secchi): ``step(state, q_dot_nominal) -> q_dot_safe``.

    Args:
        config: a :class:`~filters.config.FilterConfig` (defaults: the paper's values).
        **overrides: fields of the config to change, e.g. ``SafetyFilter(goal_task=True)``.

    Attributes: config, tank, admittance, barriers (name -> barrier object), backend,
    last_report (:class:`FilterReport` or None), last_solve_time_s, n_qp_failures.
    """

    def __init__(self, config: FilterConfig | None = None, **overrides: Any):
        cfg = config if config is not None else FilterConfig()
        if overrides:
            cfg = cfg.replace(**overrides)
        self.config = cfg
        self.n = n = cfg.n_joints
        self._shape_n = (n,)
        self.tank = EnergyTank(cfg.T0, cfg.eps, cfg.T_max, enforce=cfg.use_tank)
        self.admittance = VariableAdmittance(
            cfg.M, cfg.D, cfg.K_rep, cfg.D_star, cfg.gain_schedule, cfg.dls_threshold,
            cfg.dls_damping,
        )  # fmt: skip
        # the barriers keep D_min + D_margin and q_margin inside the limits; violations are
        # counted at D_min and at the limits
        q_lo, q_hi = np.add(cfg.q_min, cfg.q_margin), np.subtract(cfg.q_max, cfg.q_margin)
        self.barriers = _Barriers(
            {
                "obstacle": ObstacleBarrier(cfg.xi_s, cfg.D_min + cfg.D_margin, cfg.alpha_obstacle),
                "joint_limits": JointLimitBarrier(q_lo, q_hi, cfg.xi_l, cfg.alpha_joint_limits),
                "goal": GoalBarrier(cfg.xi_p, cfg.alpha_goal),
            }
        )
        self._slack_weights = {
            "obstacle": cfg.slack_weight_obstacle,
            "joint_limits": cfg.slack_weight_joint_limits,
            "goal": cfg.slack_weight_goal,
        }
        if cfg.table_margin is not None:  # the links off the table
            self.barriers["table"] = TableBarrier(cfg.table_margin, cfg.alpha_table)
            self._slack_weights["table"] = cfg.slack_weight_table
        self._table = cfg.table_margin is not None
        self._human = cfg.human_D_min is not None  # rows with the person's capsules
        if cfg.human_D_min is not None:
            self._add_human_barriers(cfg, cfg.human_D_min + cfg.human_margin)
        self._h_cap = self._h_low = 0  # rows per human family; steps that needed fewer
        self._v_max: dict[Any, np.ndarray] = {}  # PFL's speed limits by the regions
        self._qd_max = np.asarray(cfg.qd_max, dtype=float)
        # with a joint-limit margin the barrier's h < 0 no longer marks a violation: the limits
        self._q_limits = None if cfg.q_margin == 0.0 else (cfg.q_min, cfg.q_max)
        self._qdd_dt = None if cfg.qdd_max is None else np.asarray(cfg.qdd_max) * cfg.dt
        self.backend = make_backend(cfg.solver, cfg.solver_options)
        self.kernels = K.kernels()
        self._offsets = K.fp_offsets(n)  # of fp's arrays
        n_fam = len(self.barriers) - (0 if cfg.goal_task else 1)
        self._fp = np.zeros(self._offsets[-1] + n_fam)  # the kernels' floats
        self._no_table = (np.zeros((0, 3)), np.zeros((0, 3, n)), 0.0)
        self._no_human = (K._NO_RC, np.zeros((0, 2, 3, n)), K._NO_V, K._NO_RC, K._NO_RC, K._NO_V,
                          K._NO_HG, K._NO_V)  # fmt: skip
        self._assembler: QPAssembler | None = None
        self._packed: _Packed | None = None
        self.reset()

    def _add_human_barriers(self, cfg: FilterConfig, D: float) -> None:
        """The human rows, and SSM's and PFL's if configured (:class:`HumanBarrier`)."""
        ssm = (cfg.ssm_T_r, cfg.ssm_T_s, cfg.ssm_C, cfg.ssm_Z_d, cfg.ssm_Z_r) if cfg.ssm else None
        families = (("human", HumanBarrier, True), ("ssm", SSMBarrier, cfg.ssm))
        for name, cls, on in (*families, ("pfl", PFLBarrier, cfg.pfl)):
            if on:
                self.barriers[name] = cls(
                    D, cfg.alpha_human, cfg.human_cutoff,
                    cfg.human_guided_capsules, ssm, cfg.pfl_robot_mass, cfg.pfl_contact_area,
                    cfg.pfl_speed_limits,
                )  # fmt: skip
                self._slack_weights[name] = cfg.slack_weight_human

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Clear the filter's state: tank to T0, admittance at rest, previous command 0."""
        self.tank.reset()
        self.admittance.reset()
        o = self._offsets[0]
        self._fp[o : o + 6] = 0.0  # the last valid wrench
        self._fp[K.S_REPEATS] = self._fp[K.S_SEEN] = self._fp[K.O_STALE] = 0.0
        self._q_dot_prev = np.zeros(self.n)
        self._rep = False  # F_rep nonzero
        self.n_qp_failures = 0
        self.last_report: FilterReport | None = None
        self.last_solve_time_s = 0.0

    @property
    def _wrench_last(self) -> np.ndarray:
        """The last valid F/T sample (zero before any) [N; N m]."""
        o = self._offsets[0]
        return self._fp[o : o + 6].copy()

    @property
    def _wrench_stale(self) -> bool:
        return self._fp[K.O_STALE] != 0.0

    @property
    def _n_wrench_repeats(self) -> int:
        return int(self._fp[K.S_REPEATS])

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_backend"] = None  # solver objects may hold native handles: rebuilt on load
        state["kernels"] = state["_packed"] = None  # compiled functions, views: remade
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self.kernels = K.kernels()
        self.backend = make_backend(self.config.solver, self.config.solver_options)

    @property
    def backend(self) -> Any:
        """The solver (:func:`filters.solvers.make_backend`); replacing it packs the buffers
        again."""
        return self._backend

    @backend.setter
    def backend(self, backend: Any) -> None:
        self._backend, self._packed = backend, None

    @property
    def tank_energy(self) -> float:
        """Current tank energy T [J]."""
        return self.tank.energy

    @property
    def last_problem(self) -> qpsolvers.Problem | None:
        """A copy of the last QP built (``qpsolvers.Problem``), safe to keep and re-solve."""
        return None if self._assembler is None else self._assembler.snapshot()

    evaluate = evaluate  # filters.evaluation.evaluate(self, state), as a method

    def outside_limits(self, q) -> bool | None:
        """Whether a joint is outside ``[q_min, q_max]`` with a joint-limit margin, else None."""
        if self._q_limits is None:
            return None
        return any(not lo <= v <= hi for v, lo, hi in zip(q.tolist(), *self._q_limits, strict=True))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds on ``q_dot``: the speed limits, with ``qdd_max`` intersected with the
        acceleration limits around the previous command, widened to contain 0."""
        lb, ub = -self._qd_max, self._qd_max
        if self._qdd_dt is not None:
            prev = self._q_dot_prev
            lb = np.maximum(lb, np.minimum(prev - self._qdd_dt, 0.0))
            ub = np.minimum(ub, np.maximum(prev + self._qdd_dt, 0.0))
        return lb, ub

    # ------------------------------------------------------------------ the step
    def step(self, state, q_dot_nominal) -> np.ndarray:
        """Safe joint velocity (n,) [rad/s] for ``state``; the details go to :attr:`last_report`."""
        t_start = _pc()
        q_nom = np.asarray(q_dot_nominal, dtype=float)
        if q_nom.shape != self._shape_n:
            self._check_nominal(q_nom)  # raises, before the record is read
        try:
            return self._step(state, q_nom, t_start)
        except _NeedsConversion:  # arrays of another type or layout: no compiled signature
            self._check_nominal(q_nom)
            self._check_state(state)  # raises on a malformed record
            return self._step(_as_float64(state), np.ascontiguousarray(q_nom), t_start)

    def _step(self, state, q_nom: np.ndarray, t_start: float) -> np.ndarray:
        """:meth:`step`; raises :class:`_NeedsConversion` before any change if an array does
        not match the kernels' signatures."""
        points = state.points
        tp, tj, th = self._table_fields(state) if self._table else self._no_table
        hum = self._human_fields(state) if self._human else None
        if type(points) is not np.ndarray or points.ndim != 2 or type(tp) is not np.ndarray:
            raise _NeedsConversion
        pk, fp, adm, n, backend = self._packed, self._fp, self.admittance, self.n, self._backend
        rows = (points.shape[0], tp.shape[0], self._h_cap)
        if pk is None or pk.rows != rows or pk.version != self.barriers.version:
            pk = self._pack(*rows)
        elif pk.M is not adm.M or pk.D is not adm.D:  # new gain arrays
            pk = self._pack(*rows)
        if adm.schedule is not None:
            o_M, o_D = self._offsets[1:3]
            fp[o_M : o_M + 6], fp[o_D : o_D + 6] = adm.gains(state.t)
        if self._qdd_dt is not None:  # else constant: written once
            pk.asm.set_bounds(*self.bounds())
        T_before = fp[K.S_T] = self.tank.energy
        q_ref, v_new, q_safe = np.empty(n), np.empty(6), np.empty(n)
        code = self._build(state, q_nom, points, tp, tj, th, hum, pk, q_ref, v_new)
        if code == K.NEED_ROWS:  # more human pairs within the cut-off than rows: more rows
            self._h_cap, self._h_low = _blocks(fp[K.O_N_PAIRS]), 0
            pk = self._pack(rows[0], rows[1], self._h_cap)
            if self._qdd_dt is not None:
                pk.asm.set_bounds(*self.bounds())
            code = self._build(state, q_nom, points, tp, tj, th, hum, pk, q_ref, v_new)
        if code != K.OK:
            return self._bad_input(state, q_nom, T_before, t_start)
        if self._h_cap:  # fewer rows after _SHRINK_STEPS steps that needed fewer
            need = _blocks(fp[K.O_N_PAIRS])
            self._h_low = self._h_low + 1 if need < self._h_cap else 0
            if self._h_low >= _SHRINK_STEPS:
                self._h_cap, self._h_low = need, 0
        asm = pk.asm
        summary = None if pk.std else self._write_rows(state, asm, T_before)
        x, status, found = self._solve(asm, pk, backend)
        try:
            code = self.kernels.finish_step(
                x, found, asm._flat, fp, pk.ib, q_ref, q_nom, state.J, v_new, q_safe
            )
        except TypeError:  # an answer of another dtype or layout, or read-only: a copy
            x = np.array(x, dtype=float)
            code = self.kernels.finish_step(
                x, found, asm._flat, fp, pk.ib, q_ref, q_nom, state.J, v_new, q_safe
            )
        # fp's outputs, in the order of filters._kernels.O_W .. O_CORRECTION
        (W, W_raw, h_goal, h_obs, h_jl, h_table, dist, rep, dropout, stale, _, max_res,
         objective, flow, T, passive, correction, _, h_hum, d_hum, h_ssm,
         ) = fp[: K.N_OUTPUTS].tolist()  # fmt: skip
        cfg = self.config
        if summary is None:  # (_make: the tuple without NamedTuple's keyword handling)
            summary = BarrierSummary._make((
                h_obs, h_jl, h_goal, h_table if self._table else None, dist, T_before, cfg.eps,
                cfg.D_min, state.obstacle_radius,
                None if self._q_limits is None else self.outside_limits(state.q), False,
                *(_NO_HUMAN if hum is None else human_values(
                    h_hum, d_hum, h_ssm, cfg.ssm, cfg.human_cutoff)),
                cfg.human_D_min,
            ))  # fmt: skip
        status = _STATUS[code] or status
        fallback = status != "solved"
        self.n_qp_failures += fallback
        self.tank.energy = T
        adm.v_a = v_new
        if rep or self._rep:  # else F_rep stays 0
            adm.F_rep = pk.F_rep.copy()
        self._rep = rep != 0.0
        self._q_dot_prev = q_safe
        # pk.slack holds one value per slack name (_pack): zip's strict check cost 4 % of a step
        report = self.last_report = FilterReport(
            q_nom, q_ref, q_safe, v_new, T, T_before, flow,
            dict(zip(asm.slack_names, pk.slack.tolist(), strict=False)), status, fallback,
            max_res, objective, W, correction, correction > cfg.intervention_tol, passive != 0.0,
            pk.F_tank.copy(), dropout != 0.0, summary, self.last_solve_time_s, 0.0,
            self.n_qp_failures, stale != 0.0, W_raw > cfg.W_max,
        )  # fmt: skip
        report.step_time_s = _pc() - t_start
        return q_safe.copy()

    def _build(self, state, q_nom, points, tp, tj, th, hum, pk: _Packed, q_ref, v_new) -> int:
        """The build kernel for the record (with or without table rows and a person); raises
        :class:`_NeedsConversion` if no compiled signature matches (nothing ran)."""
        adm, fp, flat, ib, dflat = self.admittance, self._fp, pk.asm._flat, pk.ib, pk.dflat
        try:
            if self._table:
                return self.kernels.build_step(
                    state.dt, q_nom, state.q, state.p, state.J, points, state.point_jacobians,
                    state.point_radii, state.obstacle_pos, state.obstacle_vel, state.goal_pos,
                    state.wrench, adm.v_a, tp, tj, th, *(hum or self._no_human), flat, fp, ib,
                    dflat, q_ref, v_new,
                )  # fmt: skip
            if hum is not None:
                return self.kernels.build_step_human(
                    state.dt, q_nom, state.q, state.p, state.J, points, state.point_jacobians,
                    state.point_radii, state.obstacle_pos, state.obstacle_vel, state.goal_pos,
                    state.wrench, adm.v_a, *hum, flat, fp, ib, dflat, q_ref, v_new,
                )  # fmt: skip
            return self.kernels.build_step_free(
                state.dt, q_nom, state.q, state.p, state.J, points, state.point_jacobians,
                state.point_radii, state.obstacle_pos, state.obstacle_vel, state.goal_pos,
                state.wrench, adm.v_a, flat, fp, ib, dflat, q_ref, v_new,
            )  # fmt: skip
        except TypeError:  # no compiled signature matched: nothing ran
            raise _NeedsConversion from None

    def _human_fields(self, state) -> tuple | None:
        """The build kernel's human arrays of the record (:data:`filters.barriers.HUMAN_FIELDS`
        and PFL's speed limits), or None without a person; raises if the robot's capsules are
        missing, :class:`_NeedsConversion` for arrays of another type."""
        hc = getattr(state, "human_capsules", None)
        if hc is None:
            return None
        if type(hc) is not np.ndarray:
            raise _NeedsConversion
        m = hc.shape[0]
        if m == 0:
            return None
        rc = getattr(state, "robot_capsules", None)
        rj = getattr(state, "robot_capsule_jacobians", None)
        rr = getattr(state, "robot_capsule_radii", None)
        hvel, hr = state.human_capsule_vel, state.human_radii
        hg = getattr(state, "human_guiding", None)
        if rc is None or rj is None or rr is None:
            raise FilterInputError(
                "the human rows (FilterConfig.human_D_min) need the record's robot_capsules, "
                "robot_capsule_jacobians and robot_capsule_radii with a person in it "
                f"(human_capsules has {m} capsules); got None"
            )
        if hg is None:
            hg = np.zeros(m, dtype=bool)
        if self.config.pfl:
            r = state.human_regions  # the key: the regions' bytes (cheaper than a tuple)
            key = (r.dtype.str, r.shape, r.tobytes()) if type(r) is np.ndarray else tuple(r)
            v_max = self._v_max.get(key)
            if v_max is None:
                v_max = self._v_max[key] = self.barriers["pfl"].speed_limits(state)
        else:
            v_max = hr
        return rc, rj, rr, hc, hvel, hr, hg, v_max

    def _solve(self, asm: QPAssembler, pk: _Packed, backend) -> tuple[Any, str, bool]:
        """``(x, status, solved)`` of the backend on the problem (``x`` an array, empty for
        none); with ``pk.daqp``, its solve of the inputs the build kernel wrote."""
        t_solve = _pc()
        daqp = pk.daqp
        if daqp is backend and daqp is not None and daqp._dflat is pk.dflat:
            x, status = daqp.solve_prepared(asm.P, asm.q, asm.G, int(self._fp[K.O_DAQP_FLAGS]))
        else:
            x, status = backend.solve(asm.problem)
        self.last_solve_time_s = _pc() - t_solve
        if type(x) is not np.ndarray:
            x = _NO_X if x is None else np.asarray(x, dtype=float)
        return x, status, status == "found" or status == "solved"

    def _pack(self, k: int, c: int, h: int = 0) -> _Packed:
        """The assembler for ``k`` obstacle, ``c`` table and ``h`` rows per human family (made
        again when they change), the kernels' ``ib`` and parameters in ``fp``; with the standard
        barriers, DAQP and constant bounds, the DAQP backend whose inputs the build kernel
        writes."""
        cfg, fp, n, adm, backend = self.config, self._fp, self.n, self.admittance, self._backend
        asm = self._assembler
        if asm is None or asm.layout.obstacle.stop != k or self._packed_rows != (k, c, h):
            hard = {name: math.isinf(w) for name, w in self._slack_weights.items()}
            L = QPLayout.build(n, k, goal=cfg.goal_task, passivity=cfg.use_tank, hard=hard, table=c)
            fams = [f for f in K.HUMAN_FAMILIES if f in self.barriers] if h else []
            L = _with_families(L, [(f, h) for f in fams], hard)
            asm = self._assembler = QPAssembler(L, self._slack_weights)
            self._packed_rows = (k, c, h)
        if self._qdd_dt is None:  # constant bounds: written once, now
            asm.set_bounds(*self.bounds())
        std = all(type(b) is _STANDARD.get(name) for name, b in self.barriers.items())
        daqp = None
        if std and type(backend) is DaqpBackend and self._qdd_dt is None:
            backend.prepare(asm.problem)
            daqp = backend
        values: dict[str, Any] = {name: getattr(cfg, name, None) for name in K.FP_PARAMS}
        values["slack_weight_sum"] = asm.slack_weight_sum
        if std:  # the barriers' own parameters, for their rows
            values.update(self._barrier_params())
        values.update(self._human_params())  # the pairs are counted on every path
        fp[K.P_DT : K.P_DT + len(K.FP_PARAMS)] = [
            math.nan if values[name] is None else float(values[name]) for name in K.FP_PARAMS
        ]
        o_last, o_M, o_D, _, _, o_frep, _, _, o_ftank, o_slack = self._offsets
        fp[o_M : o_M + 6], fp[o_D : o_D + 6] = adm.M, adm.D
        self._packed = _Packed(
            asm, std, daqp, K.pack_layout(asm, c, std, daqp),
            _NO_X if daqp is None else daqp._dflat, (k, c, h), adm.M, adm.D, self.barriers.version,
            fp[o_slack : o_slack + len(asm.layout.families)], fp[o_frep : o_frep + 3],
            fp[o_ftank : o_ftank + 6],
        )  # fmt: skip
        return self._packed

    _packed_rows = (0, 0, 0)

    def _barrier_params(self) -> dict[str, float]:
        """The standard barriers' parameters (:data:`filters._kernels.FP_PARAMS`), and their
        joint limits written into ``fp``."""
        obs, jl, goal = (self.barriers[k] for k in ("obstacle", "joint_limits", "goal"))
        n, table = self.n, self.barriers.get("table")
        o_lim = self._offsets[3]
        self._fp[o_lim : o_lim + 3 * n] = np.concatenate([jl.q_min, jl.q_max, jl.scale])
        return {
            "xi_s": obs.xi_s, "D_min": obs.D_min, "alpha_obstacle": obs.alpha,
            "alpha_joint_limits": jl.alpha, "xi_p": goal.xi_p, "alpha_goal": goal.alpha,
            "alpha_table": math.nan if table is None else table.alpha,
            "table_margin": math.nan if table is None else table.margin,
        }  # fmt: skip

    def _human_params(self) -> dict[str, float]:
        """:data:`filters.barriers.HUMAN_PARAMS` of the human barrier (NaN without one)."""
        human = self.barriers.get("human")
        prm = [math.nan] * len(HUMAN_PARAMS) if human is None else human.params().tolist()
        return dict(zip(HUMAN_PARAMS, prm, strict=True))

    def _table_fields(self, state):
        """``(table_points, table_point_jacobians, table_height)`` of the record (raises on a
        missing or misshapen one)."""
        tp = getattr(state, "table_points", None)
        tj = getattr(state, "table_point_jacobians", None)
        if type(tp) is not np.ndarray or tp.ndim != 2 or tp.shape[0] < 1 or tj is None:
            self._check_table(state)  # raises
        return tp, tj, state.table_height

    def _write_rows(self, state, asm: QPAssembler, T_before: float) -> BarrierSummary:
        """The general path: each barrier's ``(G, h)`` (:meth:`Barrier.compute_rows`) into its
        rows of the problem; returns the step's barrier summary."""
        values = {}
        for name, _rows, _cols in asm.layout.families:
            G_view, h_view = asm.rows(name)
            G, h_rhs, values[name] = self.barriers[name].compute_rows(state)
            if name in K.HUMAN_FAMILIES:  # as many rows as pairs, the rest 0 <= 0
                G_view[...], h_view[...] = 0.0, 0.0
                G_view, h_view = G_view[: len(h_rhs)], h_view[: len(h_rhs)]
            G_view[...], h_view[...] = G, h_rhs
        h_goal = (
            values["goal"][0] if "goal" in values else GoalBarrier(self.config.xi_p).minimum(state)
        )
        human = self.barriers.get("human")
        h_human: tuple[float | None, float | None, float | None] = _NO_HUMAN
        if human is not None and self._human_fields(state) is not None:
            h, d, h_ssm, _ = human.minima(state)
            h_human = human_values(h, d, h_ssm, self.config.ssm, self.config.human_cutoff)
        cfg = self.config
        return BarrierSummary(
            float(_min_reduce(values["obstacle"])), float(_min_reduce(values["joint_limits"])),
            float(h_goal), float(_min_reduce(values["table"])) if "table" in values else None,
            ObstacleBarrier(1.0, 0.0).minima(state)[1],  # the distance: geometry
            T_before, cfg.eps, cfg.D_min, float(state.obstacle_radius),
            self.outside_limits(state.q), False, *h_human, cfg.human_D_min,
        )  # fmt: skip

    # ------------------------------------------------------------------ bad input
    def _bad_input(self, state, q_nom, T_before: float, t_start: float) -> np.ndarray:
        """A step on an input the build kernel refused: raise (a malformed command or record)
        or, for a non-finite field, zero velocity with nothing else changed."""
        self._check_nominal(q_nom)
        bad = self._check_state(state) or "state"  # finite entries whose sum overflows: "state"
        self.n_qp_failures += 1
        q_safe = self._q_dot_prev = np.zeros(self.n)
        self.last_solve_time_s = 0.0
        cfg, nan = self.config, math.nan
        unknown = BarrierSummary(  # its values unknown: no violation counted (fallback)
            nan, nan, nan, nan if self._table else None, nan, T_before, cfg.eps, cfg.D_min, nan,
            None, True,
        )  # fmt: skip
        self.last_report = FilterReport(
            q_nom, q_nom.copy(), q_safe, self.admittance.v_a, self.tank.energy, T_before, 0.0,
            {}, f"non_finite_state: {bad}", True, math.inf, math.nan, 1.0,
            float(np.linalg.norm(q_nom)), True, False, self._wrench_last, False,
            unknown, 0.0, 0.0, self.n_qp_failures,
        )  # fmt: skip
        self.last_report.step_time_s = _pc() - t_start
        return q_safe.copy()

    def _check_nominal(self, q_nom: np.ndarray) -> None:
        n = self.n
        if q_nom.shape != (n,):
            raise FilterInputError(f"q_dot_nominal has shape {q_nom.shape}, expected ({n},)")
        if not np.isfinite(q_nom).all():
            raise FilterInputError(f"q_dot_nominal is not finite: {q_nom}")

    def _check_state(self, state) -> str | None:
        """Shapes and dt (raises); returns the first non-finite field name, or None."""
        points = state.points
        shapes = {
            "q": "(n,)", "J": "(6, n)", "p": "(3,)", "points": "(k, 3)",
            "point_jacobians": "(k, 3, n)", "point_radii": "(k,)", "obstacle_pos": "(3,)",
            "obstacle_vel": "(3,)", "wrench": "(6,)",
        }  # fmt: skip
        k = points.shape[0] if getattr(points, "ndim", 0) == 2 else -1
        _check_shapes(state, "shapes", shapes, self.n, k=k)
        dt = self.config.dt
        if not abs(float(state.dt) - dt) <= 1e-9 * dt:
            raise FilterInputError(f"state.dt = {state.dt!r} differs from FilterConfig.dt = {dt!r}")
        bad = _non_finite(state, _STATE_FIELDS + (("goal_pos",) if self.config.goal_task else ()))
        bad = bad or (self._check_table(state) if self._table else None)
        return bad or (self._check_human(state) if self._human else None)

    def _check_human(self, state) -> str | None:
        """The record's human fields (raises on a misshapen one); the first non-finite field
        name, or None (also without a person)."""
        if self._human_fields(state) is None:
            return None
        shapes = {
            "robot_capsules": "(c, 2, 3)", "robot_capsule_jacobians": "(c, 2, 3, n)",
            "robot_capsule_radii": "(c,)", "human_capsules": "(m, 2, 3)",
            "human_capsule_vel": "(m, 2, 3)", "human_radii": "(m,)",
        }  # fmt: skip
        fields = tuple(shapes)  # human_guiding (bool) is always finite
        if getattr(state, "human_guiding", None) is not None:
            shapes["human_guiding"] = "(m,)"
        c = np.shape(state.robot_capsules)[0] if np.ndim(state.robot_capsules) == 3 else -1
        _check_shapes(state, "human shapes", shapes, self.n, c=c, m=len(state.human_capsules))
        return _non_finite(state, fields)

    def _check_table(self, state) -> str | None:
        """The record's table fields (raises on a missing or misshapen one); the first
        non-finite field name, or None."""
        tp = getattr(state, "table_points", None)
        if tp is None or getattr(state, "table_point_jacobians", None) is None:
            raise FilterInputError(
                "the table barrier (FilterConfig.table_margin) needs the record's table_points "
                "and table_point_jacobians (CollabUR10eEnv.robot_state(table_points=True)); "
                "got None"
            )
        shapes = {"table_points": "(c, 3)", "table_point_jacobians": "(c, 3, n)"}
        c = tp.shape[0] if getattr(tp, "ndim", 0) == 2 else -1
        _check_shapes(state, "table shapes", shapes, self.n, c=c)
        return _non_finite(state, (*shapes, "table_height"))


def _check_shapes(state, what: str, shapes: dict[str, str], n: int, **sizes: int) -> None:
    """Raise :class:`FilterInputError` naming every field's expected and actual shape unless the
    ``sizes`` (``k``, ``c``, ``m``) are >= 1 and each field has its shape in ``shapes``
    (``"(k, 3, n)"``, in those sizes and ``n``)."""
    dims = {**sizes, "n": n}

    def shape(spec: str) -> tuple[int, ...]:
        return tuple(dims[d] if d in dims else int(d) for d in spec[1:-1].replace(",", " ").split())

    if min(sizes.values()) < 1 or any(
        np.shape(getattr(state, f)) != shape(s) for f, s in shapes.items()
    ):
        expected = ", ".join(f"{f} {s}" for f, s in shapes.items())
        got = ", ".join(f"{f} {np.shape(getattr(state, f))}" for f in shapes)
        raise FilterInputError(
            f"state record has wrong {what}: expected {expected} with {', '.join(sizes)} >= 1 "
            f"and n = {n}; got {got}"
        )


def _non_finite(state, fields) -> str | None:
    """The first of ``fields`` with a non-finite entry in ``state``, or None."""
    return next((f for f in fields if not np.isfinite(getattr(state, f)).all()), None)


class _Barriers(dict):
    """name -> barrier object; assigning one counts in :attr:`version` (the filter then packs
    its buffers again: a standard barrier's rows are compiled, another class's come from it)."""

    version = 0

    def __setitem__(self, name: str, barrier: Any) -> None:
        super().__setitem__(name, barrier)
        self.version += 1
