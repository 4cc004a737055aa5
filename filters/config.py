"""One validated, frozen configuration for the whole filter: each value is checked, a bad one
raises :class:`~filters.exceptions.FilterConfigError` naming it; vectors are tuples of floats."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .exceptions import FilterConfigError
from .solvers import available_backends, unknown_options

__all__ = ["UR10E_Q_MAX", "UR10E_Q_MIN", "UR10E_QD_MAX", "FilterConfig"]

#: UR10e joint speed limits [rad/s]: 120 deg/s for pan and lift, 180 deg/s for the other four.
UR10E_QD_MAX: tuple[float, ...] = tuple(math.radians(v) for v in (120, 120, 180, 180, 180, 180))
#: UR10e joint position limits [rad]: +-2 pi, the elbow's usable range +-pi.
UR10E_Q_MAX: tuple[float, ...] = tuple(v * math.pi for v in (2, 2, 1, 2, 2, 2))
UR10E_Q_MIN: tuple[float, ...] = tuple(-v for v in UR10E_Q_MAX)

# fmt: off
_VECTOR_FIELDS = ("M", "D", "q_min", "q_max", "qd_max", "qdd_max")
_POSITIVE = (
    "dt", "xi_s", "xi_l", "xi_p", "alpha_obstacle", "alpha_joint_limits", "alpha_goal",
    "alpha_table", "D_star", "eps", "residual_tol", "W_max", "alpha_human", "human_cutoff",
    "ssm_T_s",
)
_NONNEGATIVE = (
    "D_min", "D_margin", "q_margin", "K_rep", "kappa", "dls_threshold", "dls_damping",
    "intervention_tol", "human_margin", "ssm_T_r", "ssm_C", "ssm_Z_d", "ssm_Z_r",
)
_SLACK_WEIGHTS = (
    "slack_weight_obstacle", "slack_weight_joint_limits", "slack_weight_goal",
    "slack_weight_table", "slack_weight_human",
)
# fmt: on


def _err(name: str, value: Any, why: str) -> FilterConfigError:
    return FilterConfigError(f"FilterConfig.{name} = {value!r}: {why}")


def _number(cfg, name: str, ok, why: str) -> None:
    """Raise unless ``cfg.<name>`` is a finite real number (not a bool) with ``ok(value)``."""
    v = getattr(cfg, name)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or not ok(v):
        raise _err(name, v, why)


@dataclass(frozen=True)
class FilterConfig:
    """Parameters of :class:`filters.SafetyFilter` (paper defaults, SI units; DESIGN.md
    section 5 gives each equation).

    - ``dt`` [s]: the control period; every state record must carry the same ``dt``.
    - CBFs (rows ``dh/dt + dh/dq q_dot + alpha h >= -delta``): gains ``xi_s``, ``xi_l``, ``xi_p``
      and ``alpha_*``; ``D_min`` [m] from the obstacle centre to each robot point's surface;
      ``D_margin`` [m] and ``q_margin`` [rad]: the barriers keep that much more, violations are
      still counted at ``D_min`` and the limits; ``table_margin`` [m] (None: no table rows):
      every link's lowest point this far above ``table_height``; ``goal_task``: the goal row
      (off: the policy supplies the nominal command).
    - Admittance ``M v_a_dot + D v_a + grad P = F_e``: diagonals ``M``, ``D`` (6,), an optional
      picklable ``gain_schedule`` ``t -> (M, D)``, the repulsion's ``K_rep`` [N m^3] and
      ``D_star`` [m], the damped pseudo-inverse's ``dls_threshold`` and ``dls_damping``,
      ``anti_windup``.
    - Tank: ``T0``, ``eps`` (floor), ``T_max`` [J]; ``use_tank=False`` drops the passivity row
      but keeps accounting (T may go below ``eps``: the loss of passivity shown).
    - QP ``min ||q_dot - q_dot_ref||^2_W + sum l delta^2``, ``W = min(1 + kappa ||F_e||^2,
      W_max)``; ``slack_weight_*`` > 0 (``math.inf``: hard rows); ``q_min``, ``q_max`` [rad],
      ``qd_max`` [rad/s] (bounds), ``qdd_max`` [rad/s^2] (bounds around the previous command,
      widened to contain 0).
    - Solver: ``solver`` (``"daqp"``, ``"piqp"``, ``"proxqp"``, ``"daqp-soft"``,
      ``"qpsolvers:<name>"`` or a name registered in :data:`filters.solvers.SOLVER_BACKENDS`),
      ``solver_options`` (names checked), ``residual_tol`` (the largest violation accepted,
      whatever the solver says), ``intervention_tol`` [rad/s].
    - ``wrench_stale_steps``: a wrench repeated bit for bit this many steps is a frozen sensor,
      treated as a dropout (0: off, since a noise-free simulated wrench repeats).
    - The person (rows only when the record has one: ``human_capsules`` not empty;
      :class:`filters.barriers.HumanBarrier`): ``human_D_min`` [m] (None: no rows with the
      person) the distance kept between the robot's and the person's capsule surfaces, 0.25 m
      as the environment's ``safety_distance``; ``human_margin`` [m] kept on top (violations
      still counted at ``human_D_min``); ``alpha_human`` [1/s]; ``human_cutoff`` [m]: pairs
      get rows when ``d < max(D, S_j) + human_cutoff`` (``D = human_D_min + human_margin``,
      ``S_j`` SSM's static part); ``human_guided_capsules``: None (default), the guiding hand
      and forearm (``human_guiding``: the operator) have no rows, as the environment's cost
      leaves them out; an integer k: they have no rows with the last k robot capsules of the
      record only (the tool end: with ``envs.POINT_GEOMS``, 4 is wrist 1, 2, 3 and the tool;
      0: rows with all of them); ``slack_weight_human`` for the three families below.
    - ISO/TS 15066 (:mod:`filters.iso15066`), both off by default: ``ssm`` (speed and
      separation monitoring, :class:`filters.barriers.SSMBarrier`) with ``ssm_T_r`` [s] the
      reaction time (default 0.1 s: our assumption, the robot's safety system gives the real
      one), ``ssm_T_s`` [s] the stopping time (default 0.3 s: assumed, of the order of UR's
      published category-1 stopping times at reduced speed; take the robot's own data),
      ``ssm_C`` [m] the intrusion distance of ISO 13855 (0: a tracked body model; ``C = 8 (d -
      14)`` mm for a sensor of detection capability ``d`` <= 40 mm), ``ssm_Z_d``, ``ssm_Z_r``
      [m] the person's (sensing) and the robot's position uncertainties (0.05 and 0.01 m:
      assumed); ``pfl`` (power and force limiting, :class:`filters.barriers.PFLBarrier`) with
      ``pfl_robot_mass`` [kg] the robot's effective mass ``M / 2 + m_L`` (None: the UR10e's,
      :data:`filters.iso15066.UR10E_EFFECTIVE_MASS`), ``pfl_contact_area`` [m^2] the robot's
      contact area for Table A.2's pressure limits (None: the force limits only), and
      ``pfl_speed_limits`` (region -> v_max [m/s], regions of
      :data:`filters.iso15066.REGION_AREAS`) to replace Annex A's speed of a region by one from
      a risk assessment (None: all from Annex A).
    """

    dt: float = 0.002
    # --- CBFs
    xi_s: float = 10.0
    D_min: float = 0.25
    D_margin: float = 0.0
    xi_l: float = 1.0
    q_margin: float = 0.0
    xi_p: float = 5.0
    alpha_obstacle: float = 1.0
    alpha_joint_limits: float = 1.0
    alpha_goal: float = 1.0
    goal_task: bool = False
    # --- admittance
    M: tuple[float, ...] = (0.75, 0.75, 0.75, 0.25, 0.25, 0.25)
    D: tuple[float, ...] = (0.05, 0.05, 0.05, 0.025, 0.025, 0.025)
    gain_schedule: Any = None
    K_rep: float = 0.3
    D_star: float = 0.5
    dls_threshold: float = 0.05
    dls_damping: float = 0.05
    anti_windup: bool = True
    # --- tank
    use_tank: bool = True
    T0: float = 1.0
    eps: float = 0.1
    T_max: float = 5.0
    # --- QP
    kappa: float = 0.01
    W_max: float = 1e3
    slack_weight_obstacle: float = 1e6
    slack_weight_joint_limits: float = 1e6
    slack_weight_goal: float = 1.0
    table_margin: float | None = None
    alpha_table: float = 1.0
    slack_weight_table: float = 1e4
    q_min: tuple[float, ...] = UR10E_Q_MIN
    q_max: tuple[float, ...] = UR10E_Q_MAX
    qd_max: tuple[float, ...] = UR10E_QD_MAX
    qdd_max: tuple[float, ...] | None = None
    # --- solver
    solver: str = "daqp"
    solver_options: Mapping[str, Any] = field(default_factory=dict)
    residual_tol: float = 1e-6
    intervention_tol: float = 1e-6
    # --- sensor faults
    wrench_stale_steps: int = 0
    # --- the person
    human_D_min: float | None = 0.25
    human_margin: float = 0.0
    alpha_human: float = 1.0
    human_cutoff: float = 0.3
    human_guided_capsules: int | None = None
    slack_weight_human: float = 1e6
    ssm: bool = False
    ssm_T_r: float = 0.1
    ssm_T_s: float = 0.3
    ssm_C: float = 0.0
    ssm_Z_d: float = 0.05
    ssm_Z_r: float = 0.01
    pfl: bool = False
    pfl_robot_mass: float | None = None
    pfl_contact_area: float | None = None
    pfl_speed_limits: Mapping[str, float] | None = None

    # ------------------------------------------------------------------ validation
    def __post_init__(self) -> None:
        self._check_vectors()
        self._check_scalars()
        self._check_relations()
        self._check_shapes()
        self._check_schedule()
        self._check_solver()

    def _check_vectors(self) -> None:
        for name in _VECTOR_FIELDS:
            value = getattr(self, name)
            if value is None and name == "qdd_max":
                continue
            try:
                vec = tuple(float(v) for v in np.asarray(value, dtype=float).reshape(-1))
            except (TypeError, ValueError) as exc:
                raise _err(name, value, "must be a sequence of numbers") from exc
            if not all(math.isfinite(v) for v in vec):
                raise _err(name, value, "must be finite")
            object.__setattr__(self, name, vec)
        object.__setattr__(self, "solver_options", dict(self.solver_options))

    def _check_scalars(self) -> None:
        for name in _POSITIVE:
            _number(self, name, lambda v: v > 0, "must be a finite number > 0")
        for name in _NONNEGATIVE + (("table_margin",) if self.table_margin is not None else ()):
            _number(self, name, lambda v: v >= 0, "must be a finite number >= 0")
        for name in ("T0", "T_max"):
            _number(self, name, lambda v: True, "must be a finite number")
        for name in _SLACK_WEIGHTS:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or math.isnan(v) or not v > 0:
                raise _err(name, v, "must be > 0 (math.inf makes the rows hard)")
        v = self.wrench_stale_steps
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise _err("wrench_stale_steps", v, "must be an integer >= 0 (0: no stale detection)")
        for name in ("goal_task", "use_tank", "anti_windup", "ssm", "pfl"):
            if not isinstance(getattr(self, name), bool):
                raise _err(name, getattr(self, name), "must be a bool")
        self._check_human()

    def _check_human(self) -> None:
        v = self.human_guided_capsules
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 0):
            raise _err(
                "human_guided_capsules",
                v,
                "must be None (no rows) or an integer >= 0 (0: none exempt)",
            )
        for name in ("human_D_min", "pfl_robot_mass", "pfl_contact_area"):
            if getattr(self, name) is not None:
                ok = (lambda v: v >= 0) if name == "human_D_min" else (lambda v: v > 0)
                cond = ">= 0" if name == "human_D_min" else "> 0"
                _number(self, name, ok, f"must be a finite number {cond} or None")
        if (self.ssm or self.pfl) and self.human_D_min is None:
            raise _err(
                "ssm" if self.ssm else "pfl", True, "needs the human rows (human_D_min not None)"
            )
        limits = self.pfl_speed_limits
        if limits is None:
            return
        from .iso15066 import REGION_AREAS

        if not isinstance(limits, Mapping):
            raise _err("pfl_speed_limits", limits, "must be a mapping region -> v_max [m/s]")
        for region, speed in limits.items():
            if region not in REGION_AREAS:
                raise _err(
                    "pfl_speed_limits", limits,
                    f"unknown body region {region!r}; known: {tuple(REGION_AREAS)}",
                )  # fmt: skip
            if (
                isinstance(speed, bool)
                or not isinstance(speed, int | float)
                or not (math.isfinite(speed) and speed > 0)
            ):
                raise _err("pfl_speed_limits", limits, f"v_max of {region!r} must be a number > 0")
        object.__setattr__(self, "pfl_speed_limits", {k: float(v) for k, v in limits.items()})

    def _check_relations(self) -> None:
        if self.W_max < 1.0:
            raise _err("W_max", self.W_max, "must be >= 1 (W = 1 in free motion)")
        if self.T0 < self.eps:
            raise _err(
                "T0", self.T0, f"must be >= eps = {self.eps} (the tank starts above its floor)"
            )
        if self.T_max < self.T0:
            raise _err("T_max", self.T_max, f"must be >= T0 = {self.T0}")
        if self.D_star <= self.D_min + self.D_margin:
            raise _err(
                "D_star",
                self.D_star,
                f"must be > D_min + D_margin = {self.D_min + self.D_margin} (paper: D* > D_min)",
            )

    def _check_shapes(self) -> None:
        n = len(self.qd_max)
        if n == 0:
            raise _err("qd_max", self.qd_max, "must not be empty")
        qdd = ("qdd_max",) if self.qdd_max is not None else ()
        for name in ("q_min", "q_max", *qdd):
            if len(getattr(self, name)) != n:
                raise _err(name, getattr(self, name), f"must have {n} entries like qd_max")
        for name in ("qd_max", *qdd):
            if not all(v > 0 for v in getattr(self, name)):
                raise _err(name, getattr(self, name), "entries must be > 0")
        limits = list(zip(self.q_min, self.q_max, strict=True))
        if not all(lo < hi for lo, hi in limits):
            raise _err("q_min", self.q_min, f"must be below q_max = {self.q_max} entrywise")
        if not all(hi - lo > 2.0 * self.q_margin for lo, hi in limits):
            raise _err(
                "q_margin", self.q_margin, "must be below half of every joint's range q_max - q_min"
            )
        for name in ("M", "D"):
            if len(getattr(self, name)) != 6:
                raise _err(name, getattr(self, name), "must have 6 entries (xyz, rotation xyz)")
        if not all(v > 0 for v in self.M):
            raise _err("M", self.M, "entries must be > 0")
        if not all(v >= 0 for v in self.D):
            raise _err("D", self.D, "entries must be >= 0")

    def _check_schedule(self) -> None:
        if self.gain_schedule is None:
            return
        if not callable(self.gain_schedule):
            raise _err("gain_schedule", self.gain_schedule, "must be callable t -> (M, D)")
        try:
            M0, D0 = self.gain_schedule(0.0)
            M0 = np.asarray(M0, dtype=float)
            D0 = np.asarray(D0, dtype=float)
        except Exception as exc:  # noqa: BLE001 - any failure is a config error here
            raise _err(
                "gain_schedule", self.gain_schedule, f"calling it at t = 0 failed: {exc}"
            ) from exc
        if M0.shape != (6,) or D0.shape != (6,) or not (M0 > 0).all() or not (D0 >= 0).all():
            raise _err(
                "gain_schedule",
                self.gain_schedule,
                "must return (M, D), two (6,) arrays with M > 0 and D >= 0",
            )

    def _check_solver(self) -> None:
        if not isinstance(self.solver, str) or self.solver not in available_backends():
            raise _err("solver", self.solver, f"unknown solver; available: {available_backends()}")
        bad = unknown_options(self.solver, self.solver_options)
        if bad:
            raise _err(
                "solver_options",
                self.solver_options,
                f"unknown option(s) {bad} for solver {self.solver!r}",
            )

    # ------------------------------------------------------------------ helpers
    @property
    def n_joints(self) -> int:
        """Number of joints ``n`` (the length of ``qd_max``)."""
        return len(self.qd_max)

    def replace(self, **changes: Any) -> FilterConfig:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)
