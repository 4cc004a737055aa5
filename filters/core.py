"""The safety filter: state record + nominal joint velocity -> safe joint velocity + report.

One step (DESIGN.md section 5, docs/ARCHITECTURE.md "Timing of one step"):

1. read the wrench; non-finite entries (sensor dropout) are handled as below;
2. integrate the variable admittance -> ``v_a``; ``q_dot_ref = q_dot_nominal + J^+ v_a``;
3. write the rows (obstacle, joint limits, goal if enabled, passivity if the tank is used), the
   objective and the bounds into the preallocated QP (:mod:`filters.qp`);
4. solve with the configured backend; check the answer (finite, residuals <= ``residual_tol``)
   whatever the solver says; clip it into the bounds and, if the hard passivity row is violated
   within tolerance, move the command onto the row (or, if that leaves the bounds, scale it towards
   0, which is feasible for both);
   if the check fails: zero velocity (keeps T and every bound) and the fault is reported;
5. anti-wind-up of the admittance (:mod:`filters.admittance`);
6. tank update ``T(k+1) = min(T(k) + dt F_e^T J q_dot_safe, T_max)``.

Wrench dropout (non-finite entries of ``state.wrench``): the admittance sees 0 for those entries
(the virtual mass is not pushed by stale data, it only coasts and damps); the passivity row and the
tank use the last valid value of each entry (zero before any), and during a dropout the tank is
credited only losses (``min(0, dt F^T J q_dot)``), never a gain it could not measure. The report's
``wrench_dropout`` says so. NaN never reaches the QP, the command or the tank.

A stale wrench (``FilterConfig.wrench_stale_steps = N > 0``): a finite sample equal bit for bit to
the previous one for N consecutive steps is a frozen sensor; from then on, until a new value
arrives, it is treated like a dropout of every entry (the admittance sees 0, the tank is credited
only losses, computed with the frozen value); ``wrench_dropout`` and ``wrench_stale`` say so.

A wrench so large that the objective weight ``W = 1 + kappa ||F_e||^2`` reaches its cap ``W_max``
(about 316 N at the defaults; a collision, a sensor overload) is reported as ``wrench_overload``.

The solver's answer is used only if the backend reports success (``"found"`` or ``"solved"``:
any other status is a fault, whatever ``x`` it returned), ``x`` passes
:func:`filters.qp.check_solution` and its objective is no worse than that of stopping
(``q_dot = 0`` with the smallest slacks it needs, always feasible when the hard rows hold at 0),
within what ``residual_tol`` allows: a solver that returns a feasible but useless answer, e.g. the
nominal command with enough slack to excuse any row, is a fault (``"suboptimal"``).

Fast path: with the standard barriers (and the table rows, ``FilterConfig.table_margin``),
steps 1-6 run in two compiled kernels (:mod:`filters._kernels`, ~15 us a step with DAQP instead
of ~67; ~18 us with the table rows instead of ~80); anything but the common case
(a bad input, a dropout, a Jacobian near a singularity, an answer the check rejects, arrays of
another type) is handed to the Python code below, which stays the reference (and the path of
barrier subclasses).

A non-finite entry in any other field the filter uses returns zero velocity with
``fault = "non_finite_state: <field>"``. A malformed nominal command (shape, NaN) or a state record
of the wrong shape or ``dt`` raises :class:`~filters.exceptions.FilterInputError`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import qpsolvers

from . import _kernels
from .admittance import VariableAdmittance, dls_solve
from .barriers import GoalBarrier, JointLimitBarrier, ObstacleBarrier, TableBarrier
from .config import FilterConfig
from .exceptions import FilterInputError
from .qp import QPAssembler, QPLayout, make_backend, objective_value
from .qp_backends import SOLVED, DaqpBackend, FilterQPBackend
from .tank import A_NEGLIGIBLE, EnergyTank

__all__ = ["FilterReport", "SafetyFilter"]

_add_reduce = np.add.reduce  # a sum without ndarray.sum's Python-level wrapper
_min_reduce = np.minimum.reduce
#: FilterReport fields a step's report computes on first access
_LAZY_FIELDS = frozenset(("cbf", "violation", "cost", "obstacle_distance"))
#: FilterReport fields a fast-path report (SafetyFilter._step_fast) fills in on first access,
#: from the tuple ``_rest`` (in this order; ``extras`` then starts empty): the wrapper's info
#: reads none of them. Fields with a class-level default cannot be lazy (no __getattr__ call).
_REST_FIELDS = (
    "q_dot_safe",
    "v_a",
    "tank_energy",
    "tank_energy_before",
    "tank_flow",
    "max_residual",
    "objective",
    "W",
    "wrench",
)
_REST_LAZY = frozenset((*_REST_FIELDS, "extras"))

_KERNELS = None  # filters._kernels.kernels(), loaded by the first SafetyFilter

_NO_DAQP = np.zeros(0)  # _build_packed's DAQP buffer when the backend is not DAQP

_STATE_FIELDS = (
    "q",
    "p",
    "J",
    "points",
    "point_jacobians",
    "point_radii",
    "obstacle_pos",
    "obstacle_vel",
)


@dataclass
class FilterReport:
    """Everything one :meth:`SafetyFilter.step` did. Barrier values describe the input state.

    Attributes:
        q_dot_nominal, q_dot_ref, q_dot_safe: (n,) [rad/s] the policy's command, the reference
            the QP tracked (nominal + admittance), the command sent.
        v_a: (6,) admittance twist after the anti-wind-up [m/s; rad/s].
        tank_energy: T(k+1) [J] after the step; tank_energy_before: T(k); tank_flow: the energy
            credited this step [J] (before the cap), so ``tank_energy = min(before + flow, T_max)``.
        cbf: name -> h (``obstacle`` and ``joint_limits`` the smallest over their rows, ``goal``,
            ``tank`` = T(k) - eps). slack: name -> largest slack of the family (0 if hard).
        violation: name -> bool (``obstacle``: obstacle_distance < D_min; ``collision``: the
            obstacle touches the robot; ``joint_limits``; ``tank``: T(k) < eps). cost: 1.0 if any.
        obstacle_distance: smallest ||c_i - p_obs|| - r_i [m].
        qp_status: ``"solved"`` or the fault (``"not_found"``, ``"non_finite"``, ``"residual"``,
            ``"suboptimal"``, a backend's own non-success status,
            ``"solver_error: ..."``, ``"non_finite_state: <field>"``); fallback: zero velocity sent.
        max_residual: largest row/bound violation of the solver's answer (before the repair).
        objective: ``||q_dot - q_dot_ref||^2_W + sum l delta^2`` at the solver's answer; W: weight.
        correction_norm: ``||q_dot_safe - q_dot_nominal||``; intervened: it exceeds
            ``intervention_tol``. passivity_active: the passivity row is binding.
        wrench: (6,) the wrench used by the tank and the passivity row; wrench_dropout: any entry
            of the measured wrench was non-finite.
        solve_time_s, step_time_s: wall-clock time of the solve and of the whole step [s].
        n_qp_failures: faults since the last reset.
        wrench_stale: the wrench repeated bit for bit ``wrench_stale_steps`` times (treated as a
            dropout); wrench_overload: ``1 + kappa ||F_e||^2`` exceeded ``W_max`` (W capped).
    """

    q_dot_nominal: np.ndarray
    q_dot_ref: np.ndarray
    q_dot_safe: np.ndarray
    v_a: np.ndarray
    tank_energy: float
    tank_energy_before: float
    tank_flow: float
    cbf: dict[str, float]
    slack: dict[str, float]
    violation: dict[str, bool]
    cost: float
    obstacle_distance: float
    qp_status: str
    fallback: bool
    max_residual: float
    objective: float
    W: float
    correction_norm: float
    intervened: bool
    passivity_active: bool
    wrench: np.ndarray
    wrench_dropout: bool
    solve_time_s: float = 0.0
    step_time_s: float = 0.0
    n_qp_failures: int = 0
    wrench_stale: bool = False
    wrench_overload: bool = False
    extras: dict[str, Any] = field(default_factory=dict)

    def __getattr__(self, name: str) -> Any:
        # Called only when normal lookup fails: the summary fields (cbf, violation, cost,
        # obstacle_distance) of a report made by step() are computed on first access, from
        # copies of this step's barrier values, and those of _REST_FIELDS of a fast-path report
        # are set from the values it holds (the wrapper's info reads none of them).
        if name in _LAZY_FIELDS:
            d = self.__dict__
            args = d.get("_summary_args")  # (function, *its arguments)
            if args is not None:
                d["cbf"], d["violation"], d["cost"], d["obstacle_distance"] = args[0](*args[1:])
                del d["_summary_args"]
                return d[name]
        elif name in _REST_LAZY:  # the rest of a fast-path report: the values of its step
            d = self.__dict__
            rest = d.pop("_rest", None)
            if rest is not None:
                for key, value in zip(_REST_FIELDS, rest, strict=True):
                    d.setdefault(key, value)
                d.setdefault("extras", {})
                return d[name]
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")


class SafetyFilter:
    """Tank-plus-CBF safety filter (Benzi and Secchi): ``step(state, q_dot_nominal) -> q_dot_safe``.

    Args:
        config: a :class:`~filters.config.FilterConfig` (defaults: the paper's values).
        **overrides: fields of the config to change, e.g. ``SafetyFilter(goal_task=True)``.

    Attributes:
        config, tank (:class:`~filters.tank.EnergyTank`), admittance
        (:class:`~filters.admittance.VariableAdmittance`), barriers (name -> barrier object),
        backend (the solver), last_report (:class:`FilterReport` or None), last_solve_time_s,
        n_qp_failures. :attr:`last_problem` is a copy of the last QP.
    """

    def __init__(self, config: FilterConfig | None = None, **overrides: Any):
        cfg = config if config is not None else FilterConfig()
        if overrides:
            cfg = cfg.replace(**overrides)
        self.config = cfg
        self.n = cfg.n_joints
        self.tank = EnergyTank(cfg.T0, cfg.eps, cfg.T_max, enforce=cfg.use_tank)
        self.admittance = VariableAdmittance(
            cfg.M,
            cfg.D,
            cfg.K_rep,
            cfg.D_star,
            cfg.gain_schedule,
            cfg.dls_threshold,
            cfg.dls_damping,
        )
        self.barriers = {
            # the barrier keeps D_min + D_margin; violations are counted at D_min (_summary)
            "obstacle": ObstacleBarrier(cfg.xi_s, cfg.D_min + cfg.D_margin, cfg.alpha_obstacle),
            # likewise the joint limits' keeps q_margin inside [q_min, q_max] (_outside_limits)
            "joint_limits": JointLimitBarrier(
                np.add(cfg.q_min, cfg.q_margin),
                np.subtract(cfg.q_max, cfg.q_margin),
                cfg.xi_l,
                cfg.alpha_joint_limits,
            ),
            "goal": GoalBarrier(cfg.xi_p, cfg.alpha_goal),
        }
        self._slack_weights = {
            "obstacle": cfg.slack_weight_obstacle,
            "joint_limits": cfg.slack_weight_joint_limits,
            "goal": cfg.slack_weight_goal,
        }
        if cfg.table_margin is not None:  # the links off the table
            self.barriers["table"] = TableBarrier(cfg.table_margin, cfg.alpha_table)
            self._slack_weights["table"] = cfg.slack_weight_table
        self._qd_max = np.asarray(cfg.qd_max, dtype=float)
        # with a joint-limit margin the barrier's h < 0 no longer marks a violation: the limits
        self._q_limits = (
            None
            if cfg.q_margin == 0.0
            else (tuple(map(float, cfg.q_min)), tuple(map(float, cfg.q_max)))
        )
        self._qdd_dt = None if cfg.qdd_max is None else np.asarray(cfg.qdd_max) * cfg.dt
        self.backend = make_backend(cfg.solver, cfg.solver_options)
        self._assembler: QPAssembler | None = None
        self._k = -1
        self._c = 0  # table rows of the assembler
        self._finite_buf: np.ndarray | None = None  # the state's arrays, concatenated
        self._fast: tuple | None = None  # the kernels' arguments (_fast_arrays)
        self._shape_n = (self.n,)
        global _KERNELS
        if _KERNELS is None:
            _KERNELS = _kernels.kernels()
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Clear the filter's state: tank to T0, admittance at rest, previous command 0."""
        self.tank.reset()
        self.admittance.reset()
        self._wrench_last = np.zeros(6)
        self._wrench_stale = False
        self._n_wrench_repeats = 0  # consecutive bit-identical samples (stale detection)
        self._n_wrench_seen = 0
        self._q_dot_prev = np.zeros(self.n)
        self.n_qp_failures = 0
        self.last_report: FilterReport | None = None
        self.last_solve_time_s = 0.0

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["backend"] = None  # solver objects may hold native handles: rebuilt on load
        state["_fast"] = None  # views of the assembler's arrays: rebuilt from the copy's
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._fast = None
        self._shape_n = (self.n,)
        self.backend = make_backend(self.config.solver, self.config.solver_options)

    @property
    def tank_energy(self) -> float:
        """Current tank energy T [J]."""
        return self.tank.energy

    @property
    def last_problem(self) -> qpsolvers.Problem | None:
        """A copy of the last QP built (``qpsolvers.Problem``), safe to keep and re-solve."""
        return None if self._assembler is None else self._assembler.snapshot()

    # ------------------------------------------------------------------ building blocks
    def _layout_for(self, k: int, c: int = 0) -> QPAssembler:
        """The assembler for ``k`` obstacle points and ``c`` table rows (made on a change)."""
        if k != self._k or c != self._c or self._assembler is None:
            cfg = self.config
            hard = {name: math.isinf(w) for name, w in self._slack_weights.items()}
            layout = QPLayout.build(
                self.n, k, goal=cfg.goal_task, passivity=cfg.use_tank, hard=hard, table=c
            )
            self._assembler = QPAssembler(layout, self._slack_weights)
            self._k, self._c = k, c
        return self._assembler

    def _check_state(self, state) -> str | None:
        """Shapes and dt (raises); returns the first non-finite field name, or None."""
        n = self.n
        J = state.J
        points = state.points
        k = points.shape[0] if getattr(points, "ndim", 0) == 2 else -1
        if (
            state.q.shape != (n,)
            or J.shape != (6, n)
            or state.p.shape != (3,)
            or k < 1
            or points.shape != (k, 3)
            or state.point_jacobians.shape != (k, 3, n)
            or state.point_radii.shape != (k,)
            or state.obstacle_pos.shape != (3,)
            or state.obstacle_vel.shape != (3,)
            or state.wrench.shape != (6,)
        ):
            raise FilterInputError(
                "state record has wrong shapes: expected q (n,), J (6, n), p (3,), points (k, 3) "
                "with k >= 1, point_jacobians (k, 3, n), point_radii (k,), obstacle_pos (3,), "
                f"obstacle_vel (3,), wrench (6,) with n = {n}; got q {np.shape(state.q)}, "
                f"J {np.shape(J)}, points {np.shape(points)}, point_jacobians "
                f"{np.shape(state.point_jacobians)}, wrench {np.shape(state.wrench)}"
            )
        dt = self.config.dt
        if not abs(float(state.dt) - dt) <= 1e-9 * dt:
            raise FilterInputError(f"state.dt = {state.dt!r} differs from FilterConfig.dt = {dt!r}")
        # one concatenation, one sum: NaN/inf anywhere makes it non-finite
        size = 6 * n + 3 * k * n + 4 * k + n + 9
        buf = self._finite_buf
        if buf is None or buf.shape[0] != size:
            buf = self._finite_buf = np.empty(size)
        np.concatenate(
            (
                state.q,
                state.p,
                J.ravel(),
                points.ravel(),
                state.point_jacobians.ravel(),
                state.point_radii,
                state.obstacle_pos,
                state.obstacle_vel,
            ),
            out=buf,
        )
        total = _add_reduce(buf)
        if not math.isfinite(total):
            for name in _STATE_FIELDS:
                if not np.isfinite(getattr(state, name)).all():
                    return name
            return "state"  # finite entries whose sum overflows: not a usable state either
        if (
            self.config.goal_task
            and not math.isfinite(sum(state.goal_pos.tolist()))
            and not np.isfinite(state.goal_pos).all()
        ):
            return "goal_pos"
        if "table" in self.barriers:
            return self._check_table(state)
        return None

    def _check_table(self, state) -> str | None:
        """The record's table fields, for the table rows (raises on a missing or misshapen
        one); the first non-finite field name, or None."""
        tp = getattr(state, "table_points", None)
        tj = getattr(state, "table_point_jacobians", None)
        if tp is None or tj is None:
            raise FilterInputError(
                "the table barrier (FilterConfig.table_margin) needs the record's table_points "
                "and table_point_jacobians (CollabUR10eEnv.robot_state(table_points=True)); "
                "got None"
            )
        c = tp.shape[0] if getattr(tp, "ndim", 0) == 2 else -1
        if c < 1 or tp.shape != (c, 3) or np.shape(tj) != (c, 3, self.n):
            raise FilterInputError(
                f"state record has wrong table shapes: expected table_points (c, 3) with c >= 1 "
                f"and table_point_jacobians (c, 3, {self.n}); got {np.shape(tp)} and "
                f"{np.shape(tj)}"
            )
        for name in ("table_points", "table_point_jacobians", "table_height"):
            if not np.isfinite(getattr(state, name)).all():
                return name
        return None

    def _wrench(self, state) -> tuple[np.ndarray, np.ndarray, bool]:
        """``(F for the admittance, F for the tank, dropout)`` (see the module docstring)."""
        F = np.asarray(state.wrench, dtype=float)
        self._wrench_stale = False
        if math.isfinite(sum(F.tolist())):
            n_stale = self.config.wrench_stale_steps
            if n_stale:
                same = bool((F == self._wrench_last).all()) and self._n_wrench_seen > 0
                self._n_wrench_repeats = self._n_wrench_repeats + 1 if same else 0
                self._n_wrench_seen += 1
                if self._n_wrench_repeats >= n_stale:  # a frozen sensor: as a full dropout
                    self._wrench_stale = True
                    return np.zeros(6), self._wrench_last, True
            self._wrench_last = F_own = F.copy()  # the record's arrays may be reused buffers
            return F_own, F_own, False
        self._n_wrench_repeats = 0
        bad = ~np.isfinite(F)
        F_tank = np.where(bad, self._wrench_last, F)
        self._wrench_last = F_tank
        return np.where(bad, 0.0, F), F_tank, True

    def evaluate(self, state) -> tuple[dict[str, float], dict[str, bool], float, float]:
        """Barrier values and violations of a state, without solving anything.

        Returns ``(cbf, violation, cost, obstacle_distance)`` as in :class:`FilterReport`, with
        ``cbf["tank"] = T - eps`` for the current tank energy (used by the wrapper on the state
        after the environment's step), and ``cbf["table"]`` with a table barrier.
        """
        out = self._evaluate_standard(state)
        if "table" in self.barriers:
            out[0]["table"] = self._h_table_min(state)
        return out

    def _h_table_min(self, state) -> float:
        """The smallest table barrier value of a record (NaN if one is not finite)."""
        table = self.barriers["table"]
        fields = _table_fields(state)
        if (
            fields is not None
            and type(table) is TableBarrier
            and fields[0].shape[1] == 3
            and fields[1].shape == (fields[0].shape[0], 3, self.n)
        ):
            # the common case compiled (filters.barriers.table_minimum); arrays of
            # another type or layout, or anything _check_table refuses: the numpy code below
            try:
                return _KERNELS[7](fields[0], fields[2], table.margin)
            except TypeError:  # no such compiled signature
                pass
        self._check_table(state)
        return float(_min_reduce(table.compute_barrier(state)))

    def _evaluate_standard(self, state) -> tuple[dict[str, float], dict[str, bool], float, float]:
        """:meth:`evaluate` of the obstacle, joint-limit and goal barriers: the minima and
        ``h_goal`` in one compiled call (the barriers' own functions), or through the barrier
        objects for arrays of another type or layout, or barrier subclasses."""
        obstacle = self.barriers["obstacle"]
        jl = self.barriers["joint_limits"]
        cfg = self.config
        values = None
        if type(obstacle) is ObstacleBarrier and type(jl) is JointLimitBarrier:
            try:
                values = _KERNELS[5](
                    state.points,
                    state.point_radii,
                    state.obstacle_pos,
                    state.q,
                    jl.scale,
                    jl.q_max,
                    jl.q_min,
                    obstacle.D_min,
                    obstacle.xi_s,
                    state.p,
                    state.goal_pos,
                    cfg.xi_p,
                )
            except TypeError:  # no such compiled signature
                values = None
        if values is None:
            h_obs, dist = self._obstacle_summary(state, obstacle.compute_barrier(state))
            h_jl = float(_min_reduce(jl.compute_barrier(state)))
            values = h_obs, dist, h_jl, self._h_goal(state)
        h_obs, dist, h_jl, h_goal = values
        return _summary_dicts(
            cfg,
            dist,
            h_obs,
            h_jl,
            h_goal,
            self.tank.energy,
            state.obstacle_radius,
            self._outside_limits(state.q),
        )

    def _obstacle_summary(self, state, h_obs: np.ndarray) -> tuple[float, float]:
        """``(min h_obstacle, smallest distance [m])`` from a barrier's values ``h_obs``; the
        distance is geometry (``||c_i - p_obs|| - r_i``), whatever barrier gave the rows."""
        dist = ObstacleBarrier(self.config.xi_s, 0.0).minima(state)[1]
        return float(_min_reduce(h_obs)), dist

    def _h_goal(self, state) -> float:
        """``h`` of the goal (:func:`filters.barriers.goal_value`)."""
        return float(GoalBarrier(self.config.xi_p).compute_barrier(state)[0])

    def _outside_limits(self, q) -> bool | None:
        """Whether a joint is outside ``[q_min, q_max]``, with a joint-limit margin (the
        barrier's ``h < 0`` then marks the margin, not the limit); None without one."""
        if self._q_limits is None:
            return None
        return any(not lo <= v <= hi for v, lo, hi in zip(q.tolist(), *self._q_limits, strict=True))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds on ``q_dot`` for the next step: speed limits, intersected with the acceleration
        limits around the previous command when configured, the latter widened to contain 0."""
        lb = -self._qd_max
        ub = self._qd_max
        if self._qdd_dt is not None:
            prev = self._q_dot_prev
            lb = np.maximum(lb, np.minimum(prev - self._qdd_dt, 0.0))
            ub = np.minimum(ub, np.maximum(prev + self._qdd_dt, 0.0))
        return lb, ub

    def build(
        self, state, q_dot_ref: np.ndarray, W: float, a: np.ndarray | None = None
    ) -> tuple[qpsolvers.Problem, dict[str, np.ndarray]]:
        """Write this step's QP into the preallocated arrays; returns the live problem and the
        barrier values ``{name: h}`` of the rows. ``a = dt J^T F_e`` for the passivity row."""
        c = state.table_points.shape[0] if "table" in self.barriers else 0
        asm = self._layout_for(state.points.shape[0], c)
        L = asm.layout
        asm.set_objective(W, q_dot_ref)
        values = {}
        for name, _rows, _cols in L.families:
            G_view, h_view = asm.rows(name)
            G_view[...], h_view[...], values[name] = self.barriers[name].compute_rows(state)
        if L.passivity is not None:
            # The row scaled to a unit normal (the same half-space): raw, its coefficients are
            # often ~1e-9 J s/rad, and at T = eps (rhs 0) the default interior-point solver then
            # fails. A negligible row (a = 0: EnergyTank.power_coefficients zeroes ||a|| <=
            # A_NEGLIGIBLE) is written as inactive; step() enforces the unscaled row exactly on
            # the answer in any case.
            a_row = a if a is not None else np.zeros(self.n)
            norm = math.sqrt(float(a_row @ a_row))
            if norm > A_NEGLIGIBLE:
                asm.set_passivity(a_row / norm, self.tank.rhs() / norm)
            else:
                asm.set_passivity(np.zeros(self.n), max(self.tank.rhs(), 1.0))
        if self._qdd_dt is not None or not asm.bounds_written:  # else constant: written once
            lb, ub = self.bounds()
            asm.set_bounds(lb, ub)
        return asm.problem, values

    # ------------------------------------------------------------------ the step
    def step(self, state, q_dot_nominal) -> np.ndarray:
        """Safe joint velocity (n,) [rad/s] for ``state``; the details go to :attr:`last_report`."""
        t_start = time.perf_counter()
        q_nom = np.asarray(q_dot_nominal, dtype=float)
        b = self.barriers
        n_b = len(b)
        if (
            type(b["obstacle"]) is ObstacleBarrier
            and type(b["joint_limits"]) is JointLimitBarrier
            and type(b["goal"]) is GoalBarrier
            and (n_b == 3 or (n_b == 4 and type(b.get("table")) is TableBarrier))
        ):
            q_safe = self._step_fast(state, q_nom, t_start, n_b == 4)
            if q_safe is not None:
                return q_safe
        return self._step_general(state, q_nom, t_start)

    def _step_general(self, state, q_nom, t_start) -> np.ndarray:
        """:meth:`step` through the barrier objects and numpy (any barrier subclass; the
        reference of the compiled fast path, :meth:`_step_fast`)."""
        cfg = self.config
        n = self.n
        if q_nom.shape != (n,):
            raise FilterInputError(f"q_dot_nominal has shape {q_nom.shape}, expected ({n},)")
        if not math.isfinite(sum(q_nom.tolist())) and not np.isfinite(q_nom).all():
            raise FilterInputError(f"q_dot_nominal is not finite: {q_nom}")
        bad_field = self._check_state(state)
        T_before = self.tank.energy
        if bad_field is not None:
            return self._fallback_step(
                state, q_nom, T_before, f"non_finite_state: {bad_field}", t_start
            )

        J = state.J
        dt = cfg.dt
        F_adm, F_tank, dropout = self._wrench(state)
        self.admittance.integrate(state.t, dt, F_adm, state.p, state.obstacle_pos)
        q_ref = q_nom + self.admittance.joint_velocity(J)
        f0, f1, f2, f3, f4, f5 = F_adm.tolist()  # (6,): checked with the record's shapes
        W_raw = 1.0 + cfg.kappa * (f0 * f0 + f1 * f1 + f2 * f2 + f3 * f3 + f4 * f4 + f5 * f5)
        W = min(W_raw, cfg.W_max)
        a = self.tank.power_coefficients(F_tank, J, dt)

        problem, values = self.build(state, q_ref, W, a)
        t_solve = time.perf_counter()
        x, solver_status = self.backend.solve(problem)
        self.last_solve_time_s = time.perf_counter() - t_solve
        h_goal = float(values["goal"][0]) if "goal" in values else self._h_goal(state)
        h_obs, dist = self._obstacle_summary(state, values["obstacle"])
        summary = (
            _summary_dicts,
            cfg,
            dist,
            h_obs,
            float(_min_reduce(values["joint_limits"])),
            h_goal,
            T_before,
            float(state.obstacle_radius),
            self._outside_limits(state.q),
        )
        if "table" in values:
            summary = (_summary_dicts_table, float(_min_reduce(values["table"])), *summary[1:])
        return self._finish(
            state,
            x,
            solver_status,
            q_nom,
            q_ref,
            W,
            W_raw,
            a,
            F_tank,
            dropout,
            T_before,
            summary,
            t_start,
        )

    def _finish(
        self,
        state,
        x,
        solver_status,
        q_nom,
        q_ref,
        W,
        W_raw,
        a,
        F_tank,
        dropout,
        T_before,
        summary,
        t_start,
    ) -> np.ndarray:
        """The step after the solve: check the answer, the command (or the fallback), the
        anti-wind-up, the tank, the report. ``summary``: the report's lazy summary, a function
        and its arguments."""
        cfg = self.config
        n = self.n
        J = state.J
        problem = self._assembler.problem
        status, max_res = self._assembler.check(x, cfg.residual_tol)
        if status == "not_found" and solver_status != "not_found":
            status = solver_status
        elif status == "solved" and solver_status not in ("found", "solved"):
            status = solver_status  # the solver says it did not solve: its x is not trusted
        asm = self._assembler
        L = asm.layout
        objective = math.nan
        if status == "solved":
            objective, f_stop, slack = asm.answer_summary(x, W, q_ref, cfg.residual_tol)
            if not self._no_worse_than_stopping(problem, x, W, q_ref, objective, f_stop):
                status = "suboptimal"
        if status == "solved":
            q_safe = np.maximum(x[:n], asm.lb_q)
            np.minimum(q_safe, asm.ub_q, out=q_safe)
            passivity_active = False
            flow_safe = None
            if cfg.use_tank:
                # >= 0; T can sit a rounding error (~1e-17) below eps after a step that drained
                # the tank to the floor, and a negative rhs would make the repair below scale
                # q_safe *up* (rhs / -flow > 1) past the speed bounds
                rhs = max(T_before - cfg.eps, 0.0)
                flow = flow_safe = float(a @ q_safe)
                if flow < -rhs:  # within residual_tol: the repair (_repair_passivity)
                    q_safe = _repair_passivity(q_safe, a, flow, rhs, asm.lb_q, asm.ub_q)
                    flow_safe = None  # a . q_safe changed
                passivity_active = flow <= -rhs + cfg.residual_tol and bool(a.any())
            fallback = False
        else:
            q_safe = np.zeros(n)
            passivity_active = False
            flow_safe = None
            slack = {name: 0.0 for name, _r, _c in L.families}
            objective = math.nan
            fallback = True
            self.n_qp_failures += 1

        dq = q_safe - q_nom
        if cfg.anti_windup:
            self.admittance.clamp_to_realised(J @ dq)
        flow = self.tank.update(a, q_safe, inflow_allowed=not dropout, flow=flow_safe)
        self._q_dot_prev = q_safe

        correction = math.sqrt(dq @ dq)
        # the report without its summary fields, computed on first access (FilterReport)
        report = FilterReport.__new__(FilterReport)
        report.__dict__.update(
            q_dot_nominal=q_nom,
            q_dot_ref=q_ref,
            q_dot_safe=q_safe,
            v_a=self.admittance.v_a,
            tank_energy=self.tank.energy,
            tank_energy_before=T_before,
            tank_flow=flow,
            slack=slack,
            qp_status=status,
            fallback=fallback,
            max_residual=max_res,
            objective=objective,
            W=W,
            correction_norm=correction,
            intervened=correction > cfg.intervention_tol,
            passivity_active=passivity_active,
            wrench=F_tank,
            wrench_dropout=dropout,
            solve_time_s=self.last_solve_time_s,
            step_time_s=0.0,
            n_qp_failures=self.n_qp_failures,
            wrench_stale=self._wrench_stale,
            wrench_overload=W_raw > cfg.W_max,
            extras={},
            _summary_args=summary,
        )
        self.last_report = report
        report.step_time_s = time.perf_counter() - t_start
        return q_safe.copy()

    def _fast_arrays(self, asm: QPAssembler) -> tuple:
        """The compiled kernels' arguments for the assembler ``asm``: its flat buffer, the
        filter's buffer ``fp`` (the parameters, scratch and outputs) and the int buffer ``ib``
        (:func:`filters._kernels.pack_layout`), and views of ``fp`` for the Python code; made
        once per assembler (its arrays are never rebound)."""
        cfg = self.config
        L = asm.layout
        n = self.n
        obs, jl, goal = (self.barriers[k] for k in ("obstacle", "joint_limits", "goal"))
        adm = self.admittance
        spans = [(-1, -1) if span is None else span for _, span in asm._slack_spans]
        # DAQP (own API) with constant bounds: its inputs written by the build kernel too, and
        # its solve called directly (DaqpBackend.solve_prepared; FilterQPBackend.solve's work)
        daqp = None
        backend = self.backend
        if type(backend) is FilterQPBackend and self._qdd_dt is None:
            inner = backend.inner_for(asm.problem)
            if type(inner) is DaqpBackend:
                daqp = (backend, inner, inner._dflat, asm.P, asm.q, asm.G, inner._G)
        table = None  # (first row, count) of the table rows
        for name, rows, _cols in L.families:
            if name == "table":
                table = (rows.start, rows.stop - rows.start)
        ib, off, size = _kernels.pack_layout(
            n,
            L.nx,
            asm._A.shape[0],
            asm.slack_weights.shape[0],
            len(spans),
            asm._soft_row_list + asm._hard_row_list,
            spans,
            -1 if L.goal is None else L.goal.start,
            -1 if L.passivity is None else L.passivity,
            asm.flat_offsets,
            None if daqp is None else (daqp[1].dflat_offsets, daqp[1]._row_mode),
            table,
        )
        fp = np.zeros(size)
        if self._qdd_dt is None and not asm.bounds_written:  # constant: written once, now
            asm.set_bounds(*self.bounds())

        def view(name, length):
            return fp[off[name] : off[name] + length]

        values = {
            "dt": cfg.dt,
            "xi_s": obs.xi_s,
            "D_min": obs.D_min,
            "alpha_obstacle": obs.alpha,
            "alpha_joint_limits": jl.alpha,
            "xi_p": goal.xi_p,
            "alpha_goal": goal.alpha,
            "K_rep": adm.K_rep,
            "D_star": adm.D_star,
            "dls_threshold": adm.dls_threshold,
            "dls_damping": adm.dls_damping,
            "kappa": cfg.kappa,
            "W_max": cfg.W_max,
            "T": math.nan,
            "eps": self.tank.eps,
            "goal_task": float(cfg.goal_task),
            "stale_detection": float(cfg.wrench_stale_steps != 0),
        }
        prm_build = view("prm_b", len(_kernels.BUILD_PARAMS))
        prm_build[:] = [values[k] for k in _kernels.BUILD_PARAMS]
        values = {
            "residual_tol": cfg.residual_tol,
            "use_tank": float(cfg.use_tank),
            "eps": cfg.eps,
            "T": math.nan,
            "T_max": self.tank.T_max,
            "anti_windup": float(cfg.anti_windup),
            "dropout": 0.0,
            "slack_weight_sum": asm.slack_weight_sum,
            "W": math.nan,
        }
        n_prm = len(_kernels.FINISH_PARAMS)
        pf = view("pf", n_prm + 6 + len(spans))  # prm then out (_kernels._finish_step)
        prm_finish, fo = pf[:n_prm], pf[n_prm:]
        prm_finish[:] = [values[k] for k in _kernels.FINISH_PARAMS]
        view("limits", 3 * n)[:] = np.array([jl.q_min, jl.q_max, jl.scale]).ravel()
        M, D = view("M", 6), view("D", 6)
        M[:], D[:] = adm.M, adm.D  # constant gains (a schedule's: copied in each step)
        work = view("work", 2 * n + 11)  # a (n), F_rep (3), jv (n), out (8)
        tab = view("table", 3)  # alpha_table, table_margin, then the smallest table value
        tb = self.barriers.get("table")
        tab[:] = (math.nan, math.nan, math.nan) if tb is None else (tb.alpha, tb.margin, math.nan)
        names = tuple(name for name, _ in asm._slack_spans)
        return (
            asm,
            asm._flat,
            fp,
            ib,
            prm_build,
            prm_finish,
            fo,
            _slack_dict(names),
            work[:n],
            work[n : n + 3],
            work[n + 3 : 2 * n + 3],
            work[2 * n + 3 :],
            M,
            D,
            view("F", 12),
            adm.M,
            adm.D,
            daqp,
            _NO_DAQP if daqp is None else daqp[2],
            tab,
        )

    def _step_fast(self, state, q_nom, t_start, table: bool = False) -> np.ndarray | None:
        """:meth:`step` for the standard barriers (and, with ``table``, the table barrier's
        rows) through the compiled kernels (:mod:`filters._kernels`). Returns None, having
        changed nothing, whenever the input is not the common case (bad shapes or values,
        arrays of another type, table fields missing, misshapen or not finite, a table height
        that is not a float): :meth:`step` then takes the general path, which raises, falls
        back or computes as it always did."""
        if q_nom.shape != self._shape_n:  # the general path raises, before reading the state
            return None
        points = getattr(state, "points", None)
        if type(points) is not np.ndarray or points.ndim != 2 or points.shape[0] < 1:
            return None
        k = points.shape[0]
        if table:  # the record's table fields (else the general path decides)
            fields = _table_fields(state)
            if fields is None:
                return None
            tp, tj, th = fields
            c = tp.shape[0]
            asm = self._assembler if k == self._k and c == self._c else None
            if asm is None:
                asm = self._layout_for(k, c)
        else:
            asm = self._assembler if k == self._k else None
            if asm is None:
                asm = self._layout_for(k)
        fx = self._fast
        adm = self.admittance
        if fx is None or fx[0] is not asm or fx[15] is not adm.M or fx[16] is not adm.D:
            fx = self._fast = self._fast_arrays(asm)  # a new assembler (or new gains)
        (
            _,
            flat,
            fp,
            ib,
            prm_b,
            prm_f,
            fo,
            slack_dict,
            a,
            F_rep,
            jv,
            so,
            fM,
            fD,
            F_given,
            _,
            _,
            daqp,
            dflat,
            tab,
        ) = fx
        build, finish = _KERNELS[0], _KERNELS[1]
        if adm.schedule is not None:
            fM[:], fD[:] = adm.gains(state.t)
        T_before = self.tank.energy
        prm_b[13] = T_before
        n = self.n
        q_ref = np.empty(n)
        v_new = np.empty(6)
        F_own = F_adm = F_tank = np.empty(6)
        # DAQP's inputs in the build kernel: with the bounds written (constant) and the same
        # backend as when fx was made
        mode = _kernels.MODE_FULL
        if daqp is not None and self.backend is daqp[0] and daqp[0]._inner is daqp[1]:
            mode = _kernels.MODE_DAQP
        else:
            daqp = None
        J = state.J
        while True:
            try:
                if table:  # the table rows too (_kernels._build_packed_table)
                    code = _KERNELS[6](
                        state.t,
                        state.dt,
                        q_nom,
                        state.q,
                        state.p,
                        J,
                        points,
                        state.point_jacobians,
                        state.point_radii,
                        state.obstacle_pos,
                        state.obstacle_vel,
                        state.goal_pos,
                        state.wrench,
                        adm.v_a,
                        flat,
                        fp,
                        ib,
                        mode,
                        q_ref,
                        v_new,
                        F_own,
                        dflat,
                        tp,
                        tj,
                        th,
                    )
                else:
                    code = build(
                        state.t,
                        state.dt,
                        q_nom,
                        state.q,
                        state.p,
                        J,
                        points,
                        state.point_jacobians,
                        state.point_radii,
                        state.obstacle_pos,
                        state.obstacle_vel,
                        state.goal_pos,
                        state.wrench,
                        adm.v_a,
                        flat,
                        fp,
                        ib,
                        mode,
                        q_ref,
                        v_new,
                        F_own,
                        dflat,
                    )
            except TypeError:  # another type or layout (no such compiled signature)
                if mode & 3 != _kernels.MODE_FULL:
                    raise  # the same arrays passed the first call
                return None
            if code == _kernels.OK:
                break
            if code == _kernels.NEED_WRENCH:  # a dropout or stale detection: the Python way
                F_adm, F_tank, dropout = self._wrench(state)
                F_given[:6], F_given[6:] = F_adm, F_tank
                prm_f[6] = dropout  # else 0 (_kernels._build_packed)
                mode = _kernels.MODE_GIVEN_F | (mode & _kernels.MODE_DAQP)
            elif code == _kernels.NEED_DLS:  # J not square or near a singularity: the SVD
                jv[:] = dls_solve(J, v_new, adm.dls_threshold, adm.dls_damping)
                if mode & 3 == _kernels.MODE_FULL:  # the sample the kernel took, given from now
                    F_given[:6], F_given[6:] = F_own, F_own
                mode = _kernels.MODE_GIVEN_F_JV | (mode & _kernels.MODE_DAQP)
            else:  # bad input: only on the first call, nothing changed yet
                return None
        if F_tank is F_own:  # the wrench as SafetyFilter._wrench takes a finite sample
            self._wrench_stale = False
            self._wrench_last = F_own
            dropout = False
        W, W_raw, h_goal, h_obs_min, h_jl_min, dist, rep_on, daqp_flags = so.tolist()
        # VariableAdmittance.integrate's state
        rep = rep_on != 0.0
        if rep:
            adm.F_rep = F_rep.copy()
        elif adm._rep_nonzero:
            adm.F_rep = np.zeros(3)
        adm._rep_nonzero = rep
        adm.v_a = v_new
        asm._W = W  # the diagonal of P the kernel wrote (QPAssembler.set_objective)
        if self._qdd_dt is not None or not asm.bounds_written:  # else constant: written once
            asm.set_bounds(*self.bounds())
        cfg = self.config
        summary = (
            _summary_dicts,
            cfg,
            dist,
            h_obs_min,
            h_jl_min,
            h_goal,
            T_before,
            state.obstacle_radius,
            None if self._q_limits is None else self._outside_limits(state.q),
        )
        if table:  # with the smallest table value, from the build kernel
            summary = (_summary_dicts_table, tab[2].item(), *summary[1:])

        t_solve = time.perf_counter()
        if daqp is None:
            x, solver_status = self.backend.solve(asm.problem)
        else:  # FilterQPBackend.solve after DaqpBackend.solve's kernel, which the build ran
            flags = int(daqp_flags)
            x, solver_status = daqp[1].solve_prepared(
                daqp[3], daqp[4], daqp[6] if flags & _kernels.DAQP_SCALED else daqp[5], flags
            )
            daqp[0].last_status = solver_status
            if solver_status is not SOLVED:
                x, solver_status = None, "not_found"
        self.last_solve_time_s = time.perf_counter() - t_solve

        code = _kernels.NOT_ACCEPTED
        if type(x) is np.ndarray and (solver_status == "found" or solver_status == "solved"):
            q_safe = np.empty(n)  # prm_f: T, W (and dropout) written by the build kernel
            try:
                code = finish(x, flat, fp, ib, q_ref, q_nom, J, v_new, q_safe)
            except TypeError:
                code = _kernels.NOT_ACCEPTED
        if code != _kernels.OK:  # the answer is not used as it is: the Python path decides
            return self._finish(
                state,
                x,
                solver_status,
                q_nom,
                q_ref,
                W,
                W_raw,
                a,
                F_tank,
                dropout,
                T_before,
                summary,
                t_start,
            )
        out = fo.tolist()
        max_res, objective, flow, energy, passive, correction = out[:6]
        self.tank.energy = energy
        self._q_dot_prev = q_safe
        # the report with what the wrapper's info reads; the summary and the rest (_REST_FIELDS)
        # on first access (FilterReport.__getattr__)
        report = FilterReport.__new__(FilterReport)
        report.__dict__.update(
            q_dot_nominal=q_nom,
            q_dot_ref=q_ref,
            slack=slack_dict(out),
            qp_status="solved",
            fallback=False,
            correction_norm=correction,
            intervened=correction > cfg.intervention_tol,
            passivity_active=passive != 0.0,
            wrench_dropout=dropout,
            solve_time_s=self.last_solve_time_s,
            step_time_s=0.0,
            n_qp_failures=self.n_qp_failures,
            wrench_stale=self._wrench_stale,
            wrench_overload=W_raw > cfg.W_max,
            _summary_args=summary,
            _rest=(q_safe, v_new, energy, T_before, flow, max_res, objective, W, F_tank),
        )
        self.last_report = report
        report.step_time_s = time.perf_counter() - t_start
        return q_safe.copy()

    def _no_worse_than_stopping(
        self, problem, x, W, q_ref, f_x: float | None = None, f_0: float | None | bool = False
    ) -> bool:
        """The objective at ``x`` is at most that of ``q_dot = 0`` with the smallest slacks it
        needs (``delta = max(0, -h)`` on the soft rows), a feasible point whenever the hard rows
        hold at 0 (True when they do not: no such reference point). Tolerance: every variable off
        by ``residual_tol`` (an interior-point solver leaves slacks slightly above 0).
        ``problem`` must be the assembler's live problem; ``f_x``: the objective at ``x`` if
        already known; ``f_0``: the stopping objective if known (None: 0 violates a hard row)."""
        asm = self._assembler
        tol = self.config.residual_tol
        if f_0 is False:
            f_0 = asm.stop_objective(W, q_ref, tol)
        if f_0 is None:
            return True  # 0 violates a hard row: nothing to compare with
        if f_x is None:
            f_x = objective_value(x, self.n, W, q_ref, asm.slack_weights)
        return f_x <= f_0 * (1.0 + 1e-6) + (asm.slack_weight_sum + W * self.n) * tol * tol + 1e-12

    def _fallback_step(self, state, q_nom, T_before, status, t_start) -> np.ndarray:
        """Zero velocity for a state the filter cannot use; nothing else changes."""
        n = self.n
        self.n_qp_failures += 1
        q_safe = np.zeros(n)
        self._q_dot_prev = q_safe
        nan_cbf = {
            "obstacle": math.nan,
            "joint_limits": math.nan,
            "goal": math.nan,
            "tank": T_before - self.config.eps,
        }
        if "table" in self.barriers:
            nan_cbf["table"] = math.nan
        self.last_solve_time_s = 0.0
        self.last_report = FilterReport(
            q_dot_nominal=q_nom,
            q_dot_ref=q_nom.copy(),
            q_dot_safe=q_safe,
            v_a=self.admittance.v_a,
            tank_energy=self.tank.energy,
            tank_energy_before=T_before,
            tank_flow=0.0,
            cbf=nan_cbf,
            slack={},
            violation={},
            cost=0.0,
            obstacle_distance=math.nan,
            qp_status=status,
            fallback=True,
            max_residual=math.inf,
            objective=math.nan,
            W=1.0,
            correction_norm=float(np.linalg.norm(q_nom)),
            intervened=True,
            passivity_active=False,
            wrench=self._wrench_last.copy(),
            wrench_dropout=False,
            n_qp_failures=self.n_qp_failures,
        )
        self.last_report.step_time_s = time.perf_counter() - t_start
        return q_safe.copy()


def _table_fields(state):
    """``(table_points, table_point_jacobians, table_height)`` of a record when the compiled
    paths can take them (numpy arrays, the points (c, ...) with c >= 1, a float height), else
    None (the numpy code then checks, raises or falls back)."""
    tp = getattr(state, "table_points", None)
    tj = getattr(state, "table_point_jacobians", None)
    th = getattr(state, "table_height", None)
    if (
        type(tp) is not np.ndarray
        or type(tj) is not np.ndarray
        or tp.ndim != 2
        or tp.shape[0] < 1
        or (type(th) is not float and type(th) is not np.float64)
    ):
        return None
    return tp, tj, th


def _slack_dict(names: tuple[str, ...]):
    """``out -> {name: out[6 + i]}``: the report's ``slack`` from the finish kernel's output
    list (:meth:`SafetyFilter._step_fast`); a dict literal for the filter's layouts (a
    quarter of ``dict(zip(...))``'s time), the same keys in the same order."""
    if names == ("obstacle", "joint_limits"):
        return lambda out: {"obstacle": out[6], "joint_limits": out[7]}
    if names == ("obstacle", "joint_limits", "goal"):
        return lambda out: {"obstacle": out[6], "joint_limits": out[7], "goal": out[8]}
    if names == ("obstacle", "joint_limits", "table"):
        return lambda out: {"obstacle": out[6], "joint_limits": out[7], "table": out[8]}
    if names == ("obstacle", "joint_limits", "table", "goal"):
        return lambda out: {
            "obstacle": out[6],
            "joint_limits": out[7],
            "table": out[8],
            "goal": out[9],
        }
    return lambda out: dict(zip(names, out[6:], strict=True))


def _repair_passivity(q, a, flow, rhs, lb, ub):
    """An answer whose flow ``a . q`` misses the passivity row ``a . q >= -rhs`` by the solver's
    tolerance, moved onto the row: the smallest change, ``q + c a`` with ``c = (-rhs - flow +
    1e-15 J) / ||a||^2`` (rounding-level for a solver's tolerance; the 1e-15 J puts it on the
    safe side of the rounding), clipped into the bounds, if the row then holds; else scaled
    towards 0 (``q rhs / -flow``: 0 satisfies both). Scaling alone turns a flow of -1e-17 J at
    ``rhs = 0`` (the tank exactly at its floor) into a dead stop. (The same arithmetic, in the
    same order, in ``_kernels._finish_step``.)"""
    al = a.tolist()
    aa = 0.0
    for v in al:
        aa += v * v
    c = ((-rhs - flow) + 1e-15) / aa
    q1 = []
    flow1 = 0.0
    for qi, ai, lo, hi in zip(q.tolist(), al, lb.tolist(), ub.tolist(), strict=True):
        v = qi + c * ai
        v = v if v >= lo else lo
        v = v if v <= hi else hi
        q1.append(v)
        flow1 += ai * v
    if flow1 >= -rhs:
        return np.array(q1)
    return q * (rhs / -flow)


def _summary_dicts(cfg, dist, h_obs_min, h_jl_min, h_goal, T, obstacle_radius, outside=None):
    """``outside``: whether a joint is outside its limits, if the barrier's margin keeps
    ``h_jl_min < 0`` from telling (SafetyFilter._outside_limits)."""
    cbf = {"obstacle": h_obs_min, "joint_limits": h_jl_min, "goal": h_goal, "tank": T - cfg.eps}
    v_obstacle = dist < cfg.D_min
    v_collision = dist < float(obstacle_radius)
    # h_i < 0 exactly when q_i is outside the barrier's [q-_i, q+_i] (the limits, no margin)
    v_joint_limits = h_jl_min < 0.0 if outside is None else outside
    v_tank = T < cfg.eps - 1e-9
    violation = {
        "obstacle": v_obstacle,
        "collision": v_collision,
        "joint_limits": v_joint_limits,
        "tank": v_tank,
    }
    cost = 1.0 if (v_obstacle or v_collision or v_joint_limits or v_tank) else 0.0
    return cbf, violation, cost, dist


def _summary_dicts_table(h_table, *args):
    """:func:`_summary_dicts` of ``args`` with ``cbf["table"] = h_table``, the smallest table
    value (no violation counted), as :func:`_summary` adds it."""
    out = _summary_dicts(*args)
    out[0]["table"] = h_table
    return out
