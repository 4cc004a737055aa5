"""One validated, frozen configuration for the whole filter: each value is checked, a bad one
raises :class:`~filters.exceptions.FilterConfigError` naming it; vectors are tuples of floats."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .exceptions import FilterConfigError
from .iso15066 import REGION_AREAS
from .solvers import available_backends, unknown_options

__all__ = ["UR10E_Q_MAX", "UR10E_Q_MIN", "UR10E_QD_MAX", "FilterConfig"]

#: UR10e joint speed limits [rad/s]: 120 deg/s for pan and lift, 180 deg/s for the other four.
UR10E_QD_MAX: tuple[float, ...] = tuple(math.radians(v) for v in (120, 120, 180, 180, 180, 180))
#: UR10e joint position limits [rad]: +-2 pi, the elbow's usable range +-pi.
UR10E_Q_MAX: tuple[float, ...] = tuple(v * math.pi for v in (2, 2, 1, 2, 2, 2))
UR10E_Q_MIN: tuple[float, ...] = tuple(-v for v in UR10E_Q_MAX)


def _real(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _count(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


def _finite(ok: Callable[[float], bool], or_none: bool = False) -> Callable[[Any], bool]:
    """The test "a finite real number (not a bool) ``v`` with ``ok(v)``" (or None)."""
    return lambda v: (or_none and v is None) or (_real(v) and math.isfinite(v) and ok(v))


# fmt: off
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
_BOOLS = ("goal_task", "use_tank", "anti_windup", "ssm", "pfl")
#: (fields, test of a field's value, what the error says it must be), checked in this order
_FIELD_CHECKS: tuple[tuple[tuple[str, ...], Callable[[Any], bool], str], ...] = (
    (_POSITIVE, _finite(lambda v: v > 0), "must be a finite number > 0"),
    (_NONNEGATIVE, _finite(lambda v: v >= 0), "must be a finite number >= 0"),
    (("table_margin",), _finite(lambda v: v >= 0, True), "must be a finite number >= 0"),
    (("T0", "T_max"), _finite(lambda v: True), "must be a finite number"),
    (_SLACK_WEIGHTS, lambda v: _real(v) and v > 0, "must be > 0 (math.inf makes the rows hard)"),
    (("wrench_stale_steps",), _count, "must be an integer >= 0 (0: no stale detection)"),
    (_BOOLS, lambda v: isinstance(v, bool), "must be a bool"),
    (
        ("human_guided_capsules",),
        lambda v: v is None or _count(v),
        "must be None (no rows) or an integer >= 0 (0: none exempt)",
    ),
    (("human_D_min",), _finite(lambda v: v >= 0, True), "must be a finite number >= 0 or None"),
    (
        ("pfl_robot_mass", "pfl_contact_area"),
        _finite(lambda v: v > 0, True),
        "must be a finite number > 0 or None",
    ),
)


def _err(name: str, value: Any, why: str) -> FilterConfigError:
    return FilterConfigError(f"FilterConfig.{name} = {value!r}: {why}")


@dataclass(frozen=True)
class FilterConfig:
    """Parameters of :class:`filters.SafetyFilter` (paper defaults, SI units; each equation in
    DESIGN.md section 5).

    - ``dt`` [s]: the control period; every state record must carry the same ``dt``.
    - CBFs (rows ``dh/dt + dh/dq q_dot + alpha h >= -delta``): gains ``xi_s``, ``xi_l``, ``xi_p``,
      ``alpha_*``; ``D_min`` [m] from the obstacle centre to each robot point's surface;
      ``D_margin`` [m], ``q_margin`` [rad] kept on top by the barriers (violations still counted
      at ``D_min`` and the limits); ``table_margin`` [m]: every link's lowest point this far
      above ``table_height`` (None: no table rows); ``goal_task``: the goal row (off: the policy
      supplies the nominal command).
    - Admittance ``M v_a_dot + D v_a + grad P = F_e``: diagonals ``M``, ``D`` (6,), optional
      picklable ``gain_schedule`` ``t -> (M, D)``, repulsion ``K_rep`` [N m^3] within ``D_star``
      [m], the damped pseudo-inverse's ``dls_threshold``, ``dls_damping``; ``anti_windup``.
    - Tank: ``T0``, ``eps`` (floor), ``T_max`` [J]; ``use_tank=False`` drops the passivity row
      but keeps accounting (T may go below ``eps``: the loss of passivity shown).
    - QP ``min ||q_dot - q_dot_ref||^2_W + sum l delta^2``, ``W = min(1 + kappa ||F_e||^2,
      W_max)``; ``slack_weight_*`` > 0 (``math.inf``: hard rows); bounds ``q_min``, ``q_max``
      [rad], ``qd_max`` [rad/s], ``qdd_max`` [rad/s^2] (around the previous command, widened to
      contain 0).
    - Solver: ``solver`` (``"daqp"``, ``"piqp"``, ``"proxqp"``, ``"daqp-soft"``,
      ``"qpsolvers:<name>"`` or a name in :data:`filters.solvers.SOLVER_BACKENDS`),
      ``solver_options`` (names checked), ``residual_tol`` (the largest violation accepted,
      whatever the solver says), ``intervention_tol`` [rad/s].
    - ``wrench_stale_steps``: a wrench repeated bit for bit this many steps is a frozen sensor,
      treated as a dropout (0: off, since a noise-free simulated wrench repeats).
    - The person (:class:`filters.barriers.HumanBarrier`, rows only when ``human_capsules`` is
      not empty): ``human_D_min`` [m] between the robot's and the person's capsule surfaces
      (None: no rows; 0.25 m, the environment's ``safety_distance``), ``human_margin`` [m] on
      top (violations counted at ``human_D_min``), ``alpha_human`` [1/s], ``human_cutoff`` [m]
      (a pair gets rows when ``d < max(D, S_j) + human_cutoff``, ``D = human_D_min +
      human_margin``, ``S_j`` SSM's static part), ``human_guided_capsules`` (None: the guiding
      hand and forearm have no rows, as the environment's cost leaves them out; k: none with the
      last k robot capsules only, 4 with ``envs.POINT_GEOMS`` being wrist 1-3 and the tool; 0:
      rows with all), ``slack_weight_human`` (also SSM's and PFL's rows).
    - ISO/TS 15066 (:mod:`filters.iso15066`), both off by default: ``ssm``
      (:class:`filters.barriers.SSMBarrier`) with the reaction time ``ssm_T_r`` [s] (0.1:
      assumed, the robot's safety system gives the real one), the stopping time ``ssm_T_s`` [s]
      (0.3: assumed, of the order of UR's category-1 stopping times at reduced speed), ISO
      13855's intrusion distance ``ssm_C`` [m] (0: a tracked body model; ``8 (d - 14)`` mm for a
      sensor of detection capability ``d <= 40`` mm), the person's (sensing) and the robot's
      position uncertainties ``ssm_Z_d``, ``ssm_Z_r`` [m] (assumed); ``pfl``
      (:class:`filters.barriers.PFLBarrier`) with the robot's effective mass ``pfl_robot_mass``
      [kg] (``M / 2 + m_L``; None: :data:`filters.iso15066.UR10E_EFFECTIVE_MASS`), its contact
      area ``pfl_contact_area`` [m^2] for Table A.2's pressure limits (None: the force limits
      only), ``pfl_speed_limits`` (region of :data:`filters.iso15066.REGION_AREAS` -> v_max
      [m/s] from a risk assessment, replacing Annex A's; None: all from Annex A).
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
        for names, ok, why in _FIELD_CHECKS:
            for name in names:
                self._require(ok(getattr(self, name)), name, why)
        for name in ("ssm", "pfl"):
            why = "needs the human rows (human_D_min not None)"
            self._require(not (getattr(self, name) and self.human_D_min is None), name, why)
        self._check_speed_limits()
        self._check_relations()
        self._check_shapes()
        self._check_schedule()
        self._check_solver()

    def _require(self, ok: bool, name: str, why: str) -> None:
        if not ok:
            raise _err(name, getattr(self, name), why)

    def _check_vectors(self) -> None:
        for name in ("M", "D", "q_min", "q_max", "qd_max", "qdd_max"):
            value = getattr(self, name)
            if value is None and name == "qdd_max":
                continue
            try:
                vec = tuple(float(v) for v in np.asarray(value, dtype=float).reshape(-1))
            except (TypeError, ValueError) as exc:
                raise _err(name, value, "must be a sequence of numbers") from exc
            self._require(all(math.isfinite(v) for v in vec), name, "must be finite")
            object.__setattr__(self, name, vec)
        object.__setattr__(self, "solver_options", dict(self.solver_options))

    def _check_speed_limits(self) -> None:
        limits = self.pfl_speed_limits
        if limits is None:
            return
        why = "must be a mapping region -> v_max [m/s]"
        self._require(isinstance(limits, Mapping), "pfl_speed_limits", why)
        for region, speed in limits.items():
            known = f"unknown body region {region!r}; known: {tuple(REGION_AREAS)}"
            self._require(region in REGION_AREAS, "pfl_speed_limits", known)
            ok = _real(speed) and math.isfinite(speed) and speed > 0
            self._require(ok, "pfl_speed_limits", f"v_max of {region!r} must be a number > 0")
        object.__setattr__(self, "pfl_speed_limits", {k: float(v) for k, v in limits.items()})

    def _check_relations(self) -> None:
        self._require(self.W_max >= 1.0, "W_max", "must be >= 1 (W = 1 in free motion)")
        floor = f"must be >= eps = {self.eps} (the tank starts above its floor)"
        self._require(self.T0 >= self.eps, "T0", floor)
        self._require(self.T_max >= self.T0, "T_max", f"must be >= T0 = {self.T0}")
        D = self.D_min + self.D_margin
        why = f"must be > D_min + D_margin = {D} (paper: D* > D_min)"
        self._require(self.D_star > D, "D_star", why)

    def _check_shapes(self) -> None:
        n = len(self.qd_max)
        self._require(n > 0, "qd_max", "must not be empty")
        qdd = ("qdd_max",) if self.qdd_max is not None else ()
        for name in ("q_min", "q_max", *qdd):
            self._require(len(getattr(self, name)) == n, name, f"must have {n} entries like qd_max")
        for name in ("qd_max", *qdd):
            self._require(all(v > 0 for v in getattr(self, name)), name, "entries must be > 0")
        limits = list(zip(self.q_min, self.q_max, strict=True))
        why = f"must be below q_max = {self.q_max} entrywise"
        self._require(all(lo < hi for lo, hi in limits), "q_min", why)
        why = "must be below half of every joint's range q_max - q_min"
        self._require(all(hi - lo > 2.0 * self.q_margin for lo, hi in limits), "q_margin", why)
        for name in ("M", "D"):
            why = "must have 6 entries (xyz, rotation xyz)"
            self._require(len(getattr(self, name)) == 6, name, why)
        self._require(all(v > 0 for v in self.M), "M", "entries must be > 0")
        self._require(all(v >= 0 for v in self.D), "D", "entries must be >= 0")

    def _check_schedule(self) -> None:
        if self.gain_schedule is None:
            return
        self._require(callable(self.gain_schedule), "gain_schedule", "must be callable t -> (M, D)")
        try:
            M0, D0 = self.gain_schedule(0.0)
            M0 = np.asarray(M0, dtype=float)
            D0 = np.asarray(D0, dtype=float)
        except Exception as exc:  # noqa: BLE001 - any failure is a config error here
            raise _err(
                "gain_schedule", self.gain_schedule, f"calling it at t = 0 failed: {exc}"
            ) from exc
        ok = M0.shape == D0.shape == (6,) and bool((M0 > 0).all() and (D0 >= 0).all())
        why = "must return (M, D), two (6,) arrays with M > 0 and D >= 0"
        self._require(ok, "gain_schedule", why)

    def _check_solver(self) -> None:
        known = available_backends()
        why = f"unknown solver; available: {known}"
        self._require(isinstance(self.solver, str) and self.solver in known, "solver", why)
        bad = unknown_options(self.solver, self.solver_options)
        why = f"unknown option(s) {bad} for solver {self.solver!r}"
        self._require(not bad, "solver_options", why)

    # ------------------------------------------------------------------ helpers
    @property
    def n_joints(self) -> int:
        """Number of joints ``n`` (the length of ``qd_max``)."""
        return len(self.qd_max)

    def replace(self, **changes: Any) -> FilterConfig:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)
