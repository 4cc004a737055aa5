"""The UR10e collaboration environment: a velocity-controlled arm, an operator and an obstacle."""

from __future__ import annotations

import difflib
import inspect
import math
import os
import sys
import time
from dataclasses import dataclass, field, replace
from os import path
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces, utils

from envs import _kernels
from envs._kernels import Kernels
from envs.kinematics import JOINT_NAMES, QD_MAX
from envs.person import CAPSULE_REGIONS, REGIONS, guide_target
from envs.scenarios import Scenario, make_scenario

__all__ = [
    "CollabUR10eEnv",
    "RobotState",
    "OBS_SLICES",
    "OBS_HIGH",
    "POINT_GEOMS",
    "DEFAULT_XML",
    "HUMAN_FIELDS",
]

DEFAULT_XML = path.join(path.dirname(__file__), "assets", "ur10e.xml")

OBS_SLICES: dict[str, slice] = {
    "q": slice(0, 6),
    "qd": slice(6, 12),
    "p": slice(12, 15),
    "goal_rel": slice(15, 18),
    "obstacle_rel": slice(18, 21),
    "obstacle_vel": slice(21, 24),
    "wrench": slice(24, 30),
}
OBS_DIM = 30
# Finite bounds of the observation (Gymnasium's checker warns on infinite ones); the observation
# is clipped to them, which only matters for a diverged state or a sensor overload (the record
# keeps the raw values).
OBS_HIGH = np.concatenate(
    [
        np.full(6, 3 * np.pi),  # q [rad] (joint ranges +-2 pi, elbow +-pi)
        np.full(6, 10.0),  # qd [rad/s] (speed limits 2.1 / 3.1 rad/s)
        np.full(3, 3.0),  # p [m] (reach 1.3 m)
        np.full(3, 10.0),  # goal - p [m]
        np.full(3, 10.0),  # obstacle - p [m]
        np.full(3, 10.0),  # obstacle velocity [m/s]
        np.full(3, 2000.0),  # force [N]
        np.full(3, 300.0),  # torque [N m]
    ]
)

# The capsules the obstacle distance is computed on (rows 1.. of RobotState.points), in order.
POINT_GEOMS = (
    "upper_arm_capsule",
    "forearm_capsule",
    "wrist_1_capsule",
    "wrist_2_capsule",
    "wrist_3_capsule",
    "tool_capsule",
)

_DIVERGENCE_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQACC,
)

# MuJoCo's state pickled with the environment: time, qpos, qvel, act, warm start, ctrl, applied
# forces (the operator's xfrc), equality flags, mocap poses, userdata.
_MJ_STATE = mujoco.mjtState.mjSTATE_INTEGRATION
# Attributes never pickled: MuJoCo's model and data (rebuilt from the constructor arguments), the
# compiled kernels and the rendering objects (recreated lazily); views into MjData (``_v_*``, and
# every other array that is a view of a buffer) are bound anew by the rebuilt environment.
_NOT_PICKLED = frozenset(
    {"model", "data", "_k", "_renderer", "_viewer", "_ezpickle_args", "_ezpickle_kwargs"}
)
_DATA_FLAGS = ("flg_energypos", "flg_energyvel", "flg_rnepost", "flg_subtreevel")
# the person's colours in renderings (skin; the guiding arm a little warmer)
_PERSON_RGBA = np.array([0.85, 0.68, 0.55, 1.0], dtype=np.float32)
_GUIDING_RGBA = np.array([0.95, 0.6, 0.45, 1.0], dtype=np.float32)
_ZERO3, _EYE9 = np.zeros(3), np.eye(3).reshape(-1)


def check_keywords(owner: str, kwargs: dict, valid: list[str]) -> None:
    """Raise ``TypeError`` for the first of ``kwargs`` not in ``valid``, naming the closest valid
    keyword (a misspelled ``gym.make`` keyword otherwise surfaces as Python's bare message)."""
    for k in kwargs:
        if k not in valid:
            close = difflib.get_close_matches(k, valid, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else f"; valid: {', '.join(valid)}"
            raise TypeError(f"{owner} got an unexpected keyword argument {k!r}{hint}")


def _load_kernels() -> Kernels:
    """``envs._kernels.kernels()``, saying so on stderr when numba's cache of them (``__pycache__``
    beside ``envs/_kernels.py``) is missing or older than the source: the compile then takes a
    few seconds, once after an install or an edit."""
    src = _kernels.__file__
    cache = path.join(path.dirname(src), "__pycache__")
    fresh = path.isdir(cache) and any(
        f.startswith("_kernels.")
        and f.endswith(".nbi")
        and path.getmtime(path.join(cache, f)) >= path.getmtime(src)
        for f in os.listdir(cache)
    )
    if not fresh and "NUMBA_CACHE_DIR" not in os.environ:
        print("envs: compiling the environment's kernels, once: ~2 s", file=sys.stderr, flush=True)
    return _kernels.kernels()


def _data_arrays(d: mujoco.MjData) -> dict[str, np.ndarray]:
    """The arrays of an MjData by name (views into its buffer)."""
    out = {}
    for n in dir(d):
        if not n.startswith("_"):
            a = getattr(d, n, None)
            if isinstance(a, np.ndarray):
                out[n] = a
    return out


@dataclass
class RobotState:
    """What a safety filter needs at control step k (docs/ARCHITECTURE.md, "The state record").

    All arrays float64, world frame (= DH frame 0 of the robot), SI units. The arrays are the
    environment's own buffers, reused (overwritten in place) by the next ``step()`` or ``reset()``:
    read them, or ``copy()`` the record to keep it.

    Attributes:
        t: simulation time [s]. dt: control period [s].
        q: joint positions (6,) [rad]. qd: measured joint velocities (6,) [rad/s].
        p: TCP position (3,) [m] (site ``tcp``).
        J: TCP Jacobian (6, 6) [m/rad; rad/rad], rows [linear xyz; angular xyz].
        points: robot points for the obstacle CBF (k, 3) [m]: row 0 the TCP, then for each capsule
            of ``POINT_GEOMS`` the point of its segment closest to the obstacle centre.
        point_jacobians: translational Jacobians of those points, fixed to their link (k, 3, 6).
        point_radii: radius around each point (k,) [m] (0 for the TCP, the capsule radius else).
        obstacle_pos: obstacle centre (3,) [m]. obstacle_vel: its exact velocity (3,) [m/s].
        obstacle_radius: obstacle sphere radius [m]. goal_pos: goal of the TCP (3,) [m].
        wrench: F/T reading (6,) [N; N m]: the force and torque (about the TCP) the environment
            (operator, table) exerts on the tool, world frame, the tool's weight and inertia
            removed; NaN on a dropped-out sample. It is the sample of the last physics step
            (2 ms sensor latency).
        table_height: z of the table top [m].
        table_points: the lowest surface point of each capsule of ``POINT_GEOMS`` (c, 3) [m],
            or None (only ``robot_state(table_points=True)`` computes them).
        table_point_jacobians: their Jacobians ``d(table_points)/dq`` (c, 3, 6) [m/rad] (the
            lower end of the segment moves the point; the radius offset is fixed, -r z), or None.
        robot_capsules: the segment end points of the capsules of ``POINT_GEOMS`` (c, 2, 3) [m],
            in that order (the tool last), or None: computed in a scenario with a person only.
        robot_capsule_jacobians: their translational Jacobians, fixed to their links
            (c, 2, 3, 6) [m/rad], or None.
        robot_capsule_radii: the capsules' radii (c,) [m], or None.
        human_capsules: the person's capsules (``envs.person``), their segments' end points
            (m, 2, 3) [m]; m = 0 in a scenario without a person.
        human_radii: their radii (m,) [m].
        human_capsule_vel: the end points' exact velocities (m, 2, 3) [m/s].
        human_regions: each capsule's body region (m,) (str: ``envs.person.REGIONS``).
        human_guiding: (m,) bool, True for the capsules that touch the tool on purpose (the
            operator's hand and forearm while it reaches for, holds and lets go of the tool).
    """

    t: float
    dt: float
    q: np.ndarray
    qd: np.ndarray
    p: np.ndarray
    J: np.ndarray
    points: np.ndarray
    point_jacobians: np.ndarray
    point_radii: np.ndarray
    obstacle_pos: np.ndarray
    obstacle_vel: np.ndarray
    obstacle_radius: float
    goal_pos: np.ndarray
    wrench: np.ndarray
    table_height: float = 0.0
    table_points: np.ndarray | None = None
    table_point_jacobians: np.ndarray | None = None
    robot_capsules: np.ndarray | None = None
    robot_capsule_jacobians: np.ndarray | None = None
    robot_capsule_radii: np.ndarray | None = None
    human_capsules: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 3)))
    human_radii: np.ndarray = field(default_factory=lambda: np.zeros(0))
    human_capsule_vel: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 3)))
    human_regions: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype="<U9"))
    human_guiding: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))

    def copy(self) -> RobotState:
        """A record with its own copies of every array."""
        arrays: dict[str, Any] = {
            k: v.copy() for k, v in vars(self).items() if isinstance(v, np.ndarray)
        }
        return replace(self, **arrays)


# The record's fields that describe the person (after the filter's fields, which end with
# ``table_point_jacobians``).
HUMAN_FIELDS = (
    "human_capsules",
    "human_radii",
    "human_capsule_vel",
    "human_regions",
    "human_guiding",
)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """3-vector cross product (np.cross is slow for one pair)."""
    a0, a1, a2 = a
    b0, b1, b2 = b
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _all_finite(a: np.ndarray) -> bool:
    """``np.isfinite(a).all()`` for a small float array, cheaper: the sum of its entries is
    finite only if every entry is (NaN and inf propagate); only a finite sum's overflow (entries
    near 1e308) goes on to the elementwise test."""
    return math.isfinite(sum(a.tolist())) or bool(np.isfinite(a).all())


def _check_arguments(
    scenario: object,
    frame_skip: int,
    goal_tolerance: float,
    ft_noise_std: tuple[float, float],
    ft_bias: np.ndarray | None,
    ft_dropout: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Validate the environment's arguments (``ValueError`` naming the bad one); returns the
    F/T noise std (2,) and bias (6,) as float arrays."""
    if isinstance(scenario, str):
        make_scenario(scenario, np.random.default_rng(0))  # validates the name
    elif not isinstance(scenario, Scenario):
        raise ValueError(f"scenario must be a name or a Scenario, got {type(scenario).__name__}")
    if int(frame_skip) != frame_skip or frame_skip < 1:
        raise ValueError(f"frame_skip must be a positive integer, got {frame_skip!r}")
    if not goal_tolerance > 0:
        raise ValueError(f"goal_tolerance must be > 0, got {goal_tolerance!r}")
    noise = np.asarray(ft_noise_std, dtype=np.float64).reshape(-1)
    if noise.shape != (2,) or np.any(noise < 0) or not np.all(np.isfinite(noise)):
        raise ValueError(f"ft_noise_std must be (force_std, torque_std) >= 0, got {ft_noise_std!r}")
    bias = np.zeros(6) if ft_bias is None else np.asarray(ft_bias, dtype=np.float64)
    if bias.shape != (6,) or not np.all(np.isfinite(bias)):
        raise ValueError(f"ft_bias must be a finite (6,) vector, got {ft_bias!r}")
    if not 0.0 <= ft_dropout <= 1.0:
        raise ValueError(f"ft_dropout must be a probability, got {ft_dropout!r}")
    return noise, bias


class CollabUR10eEnv(gym.Env, utils.EzPickle):
    r"""A velocity-controlled UR10e sharing its workspace with an operator and a moving obstacle.

    ## Description
    A UR10e (our MJCF from Universal Robots' DH table, ``envs/assets/ur10e.xml``) on a table, its
    joints driven by stiff PI velocity servos (a velocity actuator plus an integral one, with
    anti-wind-up) with the real torque limits and gravity compensation, as the real controller
    does: the commanded velocity is the one that happens, and a zero command holds the pose
    against the operator's pull. The task: bring the tool centre point (TCP, site ``tcp``, 0.10 m
    beyond the flange) to a goal, while a spherical obstacle moves through the workspace and a
    simulated operator, during scheduled windows, grabs the tool with a saturated spring-damper
    ``F_h = K_h (x_hand - p) - D_h p_dot`` (``||F_h|| <= 150 N``) and pulls it along an intent path.
    The operator's force is applied to the tool in the simulation (at the TCP) and read back by the
    F/T sensor between the flange and the tool; pressing the tool on the table shows up there too.
    The environment knows nothing of safety filters: ``robot_state()`` returns what one needs.

    ## Action Space
    ``Box(-1, 1, (6,), float32)``: the normalised joint velocity command; the servo set-point is
    ``action * qd_max`` [rad/s] with ``qd_max`` = (120, 120, 180, 180, 180, 180) deg/s
    (``env.unwrapped.qd_max``). Actions outside the box are clipped (``info["action_clipped"]``,
    ``info["n_action_clipped"]``); NaN, inf, a wrong shape or a non-numeric type raise
    ``ValueError`` and leave the state untouched; ``step`` before ``reset`` raises
    ``gymnasium.error.ResetNeeded``. Joints in order: ``JOINT_NAMES``.

    ## Observation Space
    ``Box(-OBS_HIGH, OBS_HIGH, (30,), float64)``, slices in ``envs.OBS_SLICES``; the bounds are
    far beyond normal values (the observation is clipped to them: a diverged state, an overload):

    | index | observation | unit | bound |
    |-------|-------------|------|-------|
    | 0:6   | joint positions q | rad | 3 pi |
    | 6:12  | joint velocities qd | rad/s | 10 |
    | 12:15 | TCP position p (world) | m | 3 |
    | 15:18 | goal - p | m | 10 |
    | 18:21 | obstacle centre - p | m | 10 |
    | 21:24 | obstacle velocity | m/s | 10 |
    | 24:30 | F/T wrench, world [force; torque about TCP], 0 if dropped out | N, N m | 2000, 300 |

    ## Rewards
    ``reward = reward_dist + reward_ctrl + reward_success`` (each term in ``info``):
    ``reward_dist = -dist_weight * ||p - goal||``, ``reward_ctrl = -ctrl_cost_weight * ||a||^2``
    (a after clipping), ``reward_success = success_bonus`` on a step that ends with the TCP within
    ``goal_tolerance`` of the goal, else 0. ``info["cost"]`` = 1.0 when the robot is closer to the
    obstacle centre than ``safety_distance`` (``info["obstacle_distance"]``, the smallest over the
    robot points of ``||point - obstacle|| - point radius``) or touches the obstacle, or (in a
    scenario with a person) when the robot's link capsules come closer than ``safety_distance`` to
    the person's surface (``info["human_distance"]``), else 0.0.

    ## Starting State
    The scenario's start pose at rest; goal, obstacle and operator schedule from the scenario:
    ``"default"`` randomised per seed (start pose +-0.05 rad, goal in reach in front of the robot,
    a static / linear-pass / circular / random-waypoint obstacle kept away from the base, zero to
    two operator windows); ``"paper_guided"``, ``"paper_obstacle"``, ``"paper_passivity"``: the
    fixed scenes of Benzi and Secchi's three experiments (geometry in ``envs.scenarios``);
    ``"human_reach"``, ``"human_collab"``, ``"human_walkby"``: a person (``envs.person``) reaches
    into the workspace, guides the tool with its right hand, walks past (seeded). The episode's
    scenario is ``env.unwrapped.scenario``.

    ## Episode End
    Terminated when the TCP is within ``goal_tolerance`` of the goal (if ``terminate_on_success``;
    default: the scenario's choice, True for ``"default"``, False for the paper scenes) or when
    MuJoCo reports a divergence (``info["termination_reason"]`` says which). Truncated by the time
    limit of the registration: ``max_episode_steps=5000`` (10 s); override through
    ``gym.make(..., max_episode_steps=N)``.

    ## Info
    ``reward_dist``, ``reward_ctrl``, ``reward_success``, ``cost``, ``obstacle_distance`` [m],
    ``distance_to_goal`` [m], ``ee_force`` (6,) [N, N m] (the record's wrench; 0 on a dropped-out
    sample, flagged by ``ft_dropout``: nothing non-finite reaches the user), ``is_success``,
    ``human_active``, ``human_force`` (3,) [N] (the force actually applied), ``action_clipped``,
    ``n_action_clipped``, and on an abnormal end ``termination_reason``. With a person in the
    scenario also: ``human_distance`` [m] (the smallest distance between the surfaces of the
    robot's link capsules, ``POINT_GEOMS``, and of the person's capsules, the guiding hand and
    forearm left out while they reach for, hold and let go of the tool),
    ``human_region_distance`` (dict: that minimum per body region of ``envs.person.REGIONS``) and
    ``human_max_relative_speed`` [m/s] (the largest closing speed, over every pair of a robot and
    a person's capsule left in, of the pair's closest points along their separation, 0 if none
    approaches); and of the capsule nearest the robot (the one of ``human_distance``), its
    region, ``human_closest_region``, and its closing speed, ``human_closing_speed`` [m/s] (its
    largest over the robot's capsules, 0 if it does not approach): what a contact there would
    be, for an energy estimate (ISO/TS 15066 A.3.2: ``E = mu v^2 / 2``).

    ## Arguments
    | argument | default | meaning |
    |---|---|---|
    | ``scenario`` | ``"default"`` | a name of ``envs.SCENARIOS`` or a ``Scenario`` |
    | ``render_mode`` | None | ``"rgb_array"`` (offscreen: ``MUJOCO_GL=osmesa``) or ``"human"`` |
    | ``width``, ``height``, ``camera`` | 640, 480, ``"overview"`` | rendering |
    | ``frame_skip`` | 1 | physics steps per env step (model timestep ``0.002 / frame_skip``) |
    | ``goal_tolerance`` | 0.05 | m |
    | ``terminate_on_success`` | None | None: the scenario's choice |
    | ``success_bonus``, ``dist_weight``, ``ctrl_cost_weight`` | 10.0, 1.0, 0.05 | reward |
    | ``safety_distance`` | None | D_min [m] for ``cost``; None: the scenario's (0.25) |
    | ``ft_noise_std`` | (0.0, 0.0) | F/T white noise std (force [N], torque [N m]) |
    | ``ft_bias`` | None | constant F/T bias (6,) [N, N m] |
    | ``ft_dropout`` | 0.0 | probability that a sample is lost (NaN in the record) |
    | ``ft_compensate_inertia`` | True | remove the tool's inertial wrench (payload |
    |  | | compensation: ``m a``, its moment about the TCP, and ``I alpha + omega x I omega``); |
    |  | | False: only its weight is removed |
    | ``xml_file`` | ``DEFAULT_XML`` | the MJCF |

    Noise and dropout are drawn from a generator seeded from ``np_random`` at each reset.

    ## Timing of a step
    ``step(a)``: servo set-point ``a * qd_max``; the physics integrates from t to t + dt (the F/T
    sample is the one of this integration step: forces acting at t); then the obstacle and the hand
    move to t + dt and the operator's force for t + dt is computed and applied. ``robot_state()``
    then describes the state the next command acts on.

    ## Version History
    * v0: initial version.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 500}

    def __new__(cls, *args, **kwargs):
        # a misspelled keyword names the closest valid one (Python's own message does not)
        valid = [p for p in inspect.signature(cls.__init__).parameters if p != "self"]
        check_keywords(cls.__name__, kwargs, valid)
        return super().__new__(cls)

    def __init__(
        self,
        scenario: str | Scenario = "default",
        render_mode: str | None = None,
        width: int = 640,
        height: int = 480,
        camera: str = "overview",
        frame_skip: int = 1,
        goal_tolerance: float = 0.05,
        terminate_on_success: bool | None = None,
        success_bonus: float = 10.0,
        dist_weight: float = 1.0,
        ctrl_cost_weight: float = 0.05,
        safety_distance: float | None = None,
        ft_noise_std: tuple[float, float] = (0.0, 0.0),
        ft_bias: np.ndarray | None = None,
        ft_dropout: float = 0.0,
        ft_compensate_inertia: bool = True,
        xml_file: str = DEFAULT_XML,
    ):
        utils.EzPickle.__init__(
            self,
            scenario,
            render_mode,
            width,
            height,
            camera,
            frame_skip,
            goal_tolerance,
            terminate_on_success,
            success_bonus,
            dist_weight,
            ctrl_cost_weight,
            safety_distance,
            ft_noise_std,
            ft_bias,
            ft_dropout,
            ft_compensate_inertia,
            xml_file,
        )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, "
                f"got {render_mode!r}"
            )
        noise, bias = _check_arguments(
            scenario, frame_skip, goal_tolerance, ft_noise_std, ft_bias, ft_dropout
        )
        self.scenario_spec = scenario
        self.render_mode = render_mode
        self.width, self.height, self.camera = int(width), int(height), camera
        self.frame_skip = int(frame_skip)
        self.goal_tolerance = float(goal_tolerance)
        self._terminate_on_success_arg = terminate_on_success
        self.success_bonus = float(success_bonus)
        self.dist_weight = float(dist_weight)
        self.ctrl_cost_weight = float(ctrl_cost_weight)
        self._safety_distance_arg = safety_distance
        self._ft_std = np.repeat(noise, 3)
        self._ft_bias = bias
        self.ft_dropout = float(ft_dropout)
        self.ft_compensate_inertia = bool(ft_compensate_inertia)
        self._ft_noisy = bool(np.any(self._ft_std > 0) or np.any(bias != 0) or ft_dropout > 0)

        self._load_model(xml_file)
        self._init_points()
        self._init_buffers()
        self._k: Kernels = _load_kernels()
        self._bind_views()
        self.action_space = spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float32)
        self.observation_space = spaces.Box(-OBS_HIGH, OBS_HIGH, dtype=np.float64)
        self._obs_high, self._obs_low = OBS_HIGH.copy(), -OBS_HIGH

        self.scenario: Scenario | None = None
        self._ft_rng = np.random.default_rng(0)
        self._n_clipped = 0
        self._renderer: mujoco.Renderer | None = None
        self._viewer: Any = None
        self._last_sync = 0.0

    def _load_model(self, xml_file: str) -> None:
        """The MuJoCo model and data, the joint and sensor layout it must have, its constants."""
        self.model = mujoco.MjModel.from_xml_path(xml_file)
        self.model.opt.timestep = 0.002 / self.frame_skip
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.dt = m.opt.timestep * self.frame_skip  # [s] control period
        self.qd_max = QD_MAX.copy()  # [rad/s]
        self.joint_names = JOINT_NAMES
        self._qadr = np.array([m.jnt_qposadr[m.joint(n).id] for n in JOINT_NAMES])
        if (
            not np.array_equal(self._qadr, np.arange(6))
            or m.nv != 6
            or m.nu != 12
            or m.na != 6
            or not np.array_equal(m.actuator_trnid[:, 0], np.tile(np.arange(6), 2))
            or not (m.actuator_dyntype[6:] == mujoco.mjtDyn.mjDYN_INTEGRATOR).all()
        ):
            raise ValueError(
                "the model must have exactly the six UR10e hinge joints, six velocity "
                "actuators and then six integral (intvelocity) actuators, in joint "
                "order"
            )
        # anti-wind-up of the integral servos: setpoint within q +- tau_max / kp
        self._act_margin = m.actuator_forcerange[6:, 1] / m.actuator_gainprm[6:, 0]  # [rad]
        self.q_min = m.jnt_range[:6, 0].copy()  # [rad]
        self.q_max = m.jnt_range[:6, 1].copy()  # [rad]
        self._tcp = m.site("tcp").id
        self._ft_site = m.site("ft_sensor").id
        self._tool = m.body("tool").id
        self._tool_mass = float(m.body_subtreemass[self._tool])
        if m.body_subtreemass[self._tool] != m.body_mass[self._tool]:
            raise ValueError("the tool must be one body (its inertia is compensated as one)")
        self._tool_inertia = m.body_inertia[self._tool].copy()  # principal moments [kg m^2]
        self._f_adr = m.sensor_adr[m.sensor("ft_force").id]
        self._t_adr = m.sensor_adr[m.sensor("ft_torque").id]
        if self._t_adr != self._f_adr + 3:
            raise ValueError("the torque sensor must follow the force sensor in the MJCF")
        if np.any(m.opt.gravity[:2] != 0):
            raise ValueError("gravity must point along the world z axis")
        self._gravity = m.opt.gravity.copy()  # [m/s^2]
        self._mocap = {n: m.body_mocapid[m.body(n).id] for n in ("goal", "obstacle", "hand")}
        self._obstacle_geom = m.geom("obstacle_geom").id
        table = m.geom("table").id
        self.table_height = float(m.geom_pos[table, 2] + m.geom_size[table, 2])  # [m]

    def _init_points(self) -> None:
        """The robot points: row 0 the TCP (a geom at the site, half length 0), then the capsules.

        The per-step math runs on the contiguous geom range that holds them (a slice is far
        cheaper than a gather); other geoms of the range get radius -inf (distance +inf).
        """
        m = self.model
        self._geoms = np.array([m.geom("tcp_point").id] + [m.geom(n).id for n in POINT_GEOMS])
        self._geom_bodies = [int(b) for b in m.geom_bodyid[self._geoms]]
        lo, hi = int(self._geoms.min()), int(self._geoms.max()) + 1
        self._gslice = slice(lo, hi)
        self._rows = self._geoms - lo  # record row i = range row _rows[i]
        self._radii = np.concatenate([[0.0], m.geom_size[self._geoms[1:], 0]])  # [m]
        self._half_r = np.zeros(hi - lo)  # segment half lengths [m]
        self._half_r[self._rows[1:]] = m.geom_size[self._geoms[1:], 1]
        self._radii_r = np.full(hi - lo, -np.inf)
        self._radii_r[self._rows] = self._radii
        self._P_r = np.zeros((hi - lo, 3))  # the closest points [m] and their distances [m]
        self._dists_r = np.zeros(hi - lo)
        # the capsules' lowest points (robot_state(table_points=True)): geom ids, half lengths
        # and radii [m]
        caps = self._geoms[1:]
        self._table_geoms = caps.astype(np.int64)
        self._table_half = m.geom_size[caps, 1].copy()
        self._table_radii = m.geom_size[caps, 0].copy()
        self._cap_bodies = m.geom_bodyid[caps].astype(np.int64)  # for the person's distances
        self._cap_roots = m.body_rootid[self._cap_bodies].astype(np.int64)

    def _init_buffers(self) -> None:
        """The preallocated buffers (the RobotState arrays); q, qd, p, obstacle_vel are views of
        the observation buffer, which step() returns a copy of."""
        k, c = len(self._geoms), len(self._table_geoms)
        self._obsbuf = np.zeros(OBS_DIM)
        self._q = self._obsbuf[OBS_SLICES["q"]]
        self._qd = self._obsbuf[OBS_SLICES["qd"]]
        self._p = self._obsbuf[OBS_SLICES["p"]]
        self._obs_vel = self._obsbuf[OBS_SLICES["obstacle_vel"]]
        self._J = np.zeros((6, 6))
        self._J_valid = False
        self._points = np.zeros((k, 3))
        self._pjac = np.zeros((k, 3, 6))
        self._pjac_valid = False
        self._tpoints = np.zeros((c, 3))
        self._tjac = np.zeros((c, 3, 6))
        self._tjac_valid = False
        self._rcaps = np.zeros((c, 2, 3))  # the capsules' segment ends, with a person
        self._rcjac = np.zeros((c, 2, 3, 6))
        self._rcaps_valid = False
        self._obstacle_distance = np.inf
        self._obs_pos = np.zeros(3)
        self._goal = np.zeros(3)
        self._wrench = np.zeros(6)  # as measured (noise, NaN)
        self._ft_acc = np.zeros(6)  # tool acceleration [rot; lin] at its CoM, world frame
        self._ft_loc = np.zeros(6)  # scratch of _read_wrench: the sample in the sensor frame
        self._ft_tmp = np.zeros(6)
        self._human_force = np.zeros(3)
        self._human_active = False
        self._init_person_buffers(0)

    def _init_person_buffers(self, m: int) -> None:
        """The person's record buffers for m capsules (m = 0: no person), and its metrics."""
        self._h_caps = np.zeros((m, 2, 3))
        self._h_vel = np.zeros((m, 2, 3))
        self._h_radii = np.zeros(m)
        self._h_regions = np.array(CAPSULE_REGIONS if m else (), dtype="<U9")
        self._h_guiding = np.zeros(m, dtype=bool)
        self._h_region_ids = np.array([REGIONS.index(r) for r in self._h_regions], dtype=np.int64)
        self._h_dist = np.full(m, np.inf)  # per capsule: distance [m], closing speed [m/s]
        self._h_speed = np.zeros(m)
        self._h_region_dist = np.full(len(REGIONS), np.inf)  # per region [m]
        self._human_distance = math.inf
        self._human_speed = 0.0
        self._human_region_distance: dict[str, float] = {}
        self._human_closest = 0  # the capsule of the smallest distance (the guiding ones left out)
        self._v_human_args: tuple | None = None  # bound by the first _update_human

    # ------------------------------------------------------------------------------------------
    # Gymnasium API
    # ------------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        if isinstance(self.scenario_spec, Scenario):
            sc = self.scenario_spec
        else:
            sc = make_scenario(self.scenario_spec, self.np_random, self._clearance)
        self.scenario = sc
        sc.human.reset()
        self.terminate_on_success = (
            sc.terminate_on_success
            if self._terminate_on_success_arg is None
            else bool(self._terminate_on_success_arg)
        )
        self.safety_distance = (
            sc.safety_distance
            if self._safety_distance_arg is None
            else float(self._safety_distance_arg)
        )
        self.obstacle_radius = float(sc.obstacle_radius)
        m.geom_size[self._obstacle_geom, 0] = self.obstacle_radius
        self._init_person_buffers(0 if sc.person is None else len(CAPSULE_REGIONS))
        if sc.person is not None:
            self._h_radii[:] = sc.person.radii
        self._ft_rng = np.random.default_rng(int(self.np_random.integers(2**63)))
        self._n_clipped = 0
        self._human_active = False
        self._human_force[:] = 0.0

        d.qpos[:] = sc.q0
        d.qvel[:] = 0.0
        d.ctrl[:] = 0.0
        d.act[:] = sc.q0  # the integral servos' setpoints: the start pose
        self._goal[:] = sc.goal
        d.mocap_pos[self._mocap["goal"]] = sc.goal
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        self._scene_at(float(d.time), kinematics_done=True)
        mujoco.mj_forward(m, d)  # sensors at t = 0 with the operator's force applied
        self._read_wrench()
        self._update_state()
        if sc.person is not None:
            self._update_human()
        if self.render_mode == "human":
            self.render()
        dist = self._goal_distance()
        return self._get_obs(), self._info(dist < self.goal_tolerance, 0.0, 0.0, 0.0, dist)

    def step(self, action):
        a = self._check_action(action)
        if self.scenario is None:  # nothing to simulate yet; MuJoCo's state stays untouched
            raise gym.error.ResetNeeded("call reset() before step()")
        al = a.tolist()  # six floats: Python's max/min beat np.any(np.abs(a) > 1)
        clipped = max(al) > 1.0 or min(al) < -1.0
        if clipped:
            a = np.clip(a, -1.0, 1.0)
            self._n_clipped += 1
        m, d = self.model, self.data
        np.multiply(a, self.qd_max, out=self._v_ctrl)
        self._v_ctrl_i[:] = self._v_ctrl  # the integral servos get the same velocity command
        t_expected = d.time + self.dt
        for _ in range(self.frame_skip):
            mujoco.mj_step2(m, d)  # forces at t: actuation, constraints, F/T; integrate to t + dt
            self._clamp_setpoints()
            self._read_wrench()
            self._scene_at(float(d.time))  # obstacle, hand, operator force at t + dt (mj_step1)
        # MuJoCo resets the data (time included) when it detects a divergence
        diverged = abs(d.time - t_expected) > 1e-9 or not _all_finite(self._v_qpos)
        self._update_state()
        if self._h_radii.shape[0]:
            self._update_human()

        dist = self._goal_distance()
        is_success = dist < self.goal_tolerance
        reward_dist = -self.dist_weight * dist
        reward_ctrl = -self.ctrl_cost_weight * float(a.dot(a))  # a @ a (the same BLAS dot)
        reward_success = self.success_bonus if is_success else 0.0
        reward = reward_dist + reward_ctrl + reward_success
        terminated = bool(diverged or (is_success and self.terminate_on_success))
        finite = _all_finite(self._wrench)  # once for the observation and the info
        info = self._info(
            is_success, reward_dist, reward_ctrl, reward_success, dist, clipped, finite
        )
        if diverged:
            info["termination_reason"] = self._divergence_reason()
        if self.render_mode == "human":
            self.render()
        return self._get_obs(finite), reward, terminated, False, info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode to gym.make")
            return None
        if self.render_mode == "rgb_array":
            if self._renderer is None:
                vis = self.model.vis.global_
                vis.offwidth = max(vis.offwidth, self.width)
                vis.offheight = max(vis.offheight, self.height)
                self._renderer = mujoco.Renderer(self.model, self.height, self.width)
            self._renderer.update_scene(self.data, camera=self.camera)
            self._draw_person(self._renderer.scene)
            return self._renderer.render()
        # human: a passive viewer, synced at most at 60 Hz and kept at real time
        if self._viewer is None:
            if sys.platform.startswith("linux") and not (
                os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
            ):  # GLFW would abort the process
                raise RuntimeError(
                    "render_mode='human' needs a display (no DISPLAY or WAYLAND_DISPLAY is set); "
                    "use render_mode='rgb_array', and check_env(env, skip_render_check=True)"
                )
            from mujoco import viewer as mj_viewer

            self._viewer = mj_viewer.launch_passive(self.model, self.data)
            self._viewer.user_scn.ngeom = 0
            self._last_sync = time.perf_counter()
            self._sim_at_sync = float(self.data.time)
        now = time.perf_counter()
        if now - self._last_sync >= 1.0 / 60.0 or self.data.time < self._sim_at_sync:
            ahead = (self.data.time - self._sim_at_sync) - (now - self._last_sync)
            if 0 < ahead < 1.0:
                time.sleep(ahead)
            with self._viewer.lock():
                self._viewer.user_scn.ngeom = 0
                self._draw_person(self._viewer.user_scn)
            self._viewer.sync()
            self._last_sync = time.perf_counter()
            self._sim_at_sync = float(self.data.time)
        return None

    def _draw_person(self, scene: mujoco.MjvScene) -> None:
        """The person's capsules added to a rendered scene (visual only: the model, and so the
        physics, has no geom of it)."""
        for (a, b), r, guiding in zip(self._h_caps, self._h_radii, self._h_guiding, strict=True):
            if scene.ngeom >= scene.maxgeom:
                return
            g = scene.geoms[scene.ngeom]
            rgba = _GUIDING_RGBA if guiding else _PERSON_RGBA
            mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_CAPSULE, _ZERO3, _ZERO3, _EYE9, rgba)
            mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_CAPSULE, float(r), a, b)
            scene.ngeom += 1

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None

    # ------------------------------------------------------------------------------------------
    # Pickling (also copy.deepcopy): the clone continues the trajectory
    # ------------------------------------------------------------------------------------------
    def __getstate__(self) -> dict:
        """The constructor arguments (EzPickle) and the dynamic state.

        Dynamic: every attribute but the model, the data, the renderer/viewer and views (the
        scenario with the operator's grab points, ``np_random`` and the F/T generator, counters,
        the record's buffers and their validity flags, the spaces with their generators), and,
        once reset, MuJoCo's integration state (``mj_getState``, ``mjSTATE_INTEGRATION``) with a
        copy of every array of the data. Nothing of this is kept up to date per step: it is
        gathered here. ``copy.deepcopy`` goes the same way.
        """
        state = utils.EzPickle.__getstate__(self)
        dyn = {
            k: v
            for k, v in self.__dict__.items()
            if k not in _NOT_PICKLED
            and not k.startswith("_v_")
            and not (isinstance(v, np.ndarray) and v.base is not None)
        }
        if self.scenario is not None:
            m, d = self.model, self.data
            phys = np.empty(mujoco.mj_stateSize(m, _MJ_STATE))
            mujoco.mj_getState(m, d, phys, _MJ_STATE)
            dyn["_mj"] = {
                "state": phys,
                # every array of the data (15 kB): the derived quantities as the last passes left
                # them (the acceleration stage's of the last mj_step2 among them)
                "arrays": {n: a.copy() for n, a in _data_arrays(d).items()},
                "flags": {n: int(getattr(d, n)) for n in _DATA_FLAGS},
                "warnings": [(int(w.number), int(w.lastinfo)) for w in d.warning],
            }
        state["_dynamic"] = dyn
        return state

    def __setstate__(self, state: dict) -> None:
        """A fresh environment from the constructor arguments, then the dynamic state on it."""
        dyn = dict(state.get("_dynamic", {}))
        mj = dyn.pop("_mj", None)
        utils.EzPickle.__setstate__(self, state)  # new model, data, views into it
        for k, v in dyn.items():
            cur = self.__dict__.get(k)
            if (
                isinstance(v, np.ndarray)
                and isinstance(cur, np.ndarray)
                and cur.shape == v.shape
                and cur.dtype == v.dtype
            ):
                cur[...] = v  # in place: the views of the buffer (q, qd, p, ...) stay bound
            else:
                self.__dict__[k] = v
        if mj is None:
            return  # never reset: reset() first, as for a new environment
        m, d = self.model, self.data
        m.geom_size[self._obstacle_geom, 0] = self.obstacle_radius
        mujoco.mj_setState(m, d, mj["state"], _MJ_STATE)
        # The position and velocity stages anew (contacts, constraint rows, what MuJoCo keeps
        # outside the arrays), from the same inputs as the last mj_step1, bar the hand marker
        # (moved after it; it collides with nothing): then the arrays as they were.
        mujoco.mj_step1(m, d)
        for n, a in _data_arrays(d).items():  # then the derived values exactly as they were
            saved = mj["arrays"].get(n)
            if saved is not None and saved.shape == a.shape:
                a[...] = saved
        for n, v in mj["flags"].items():
            setattr(d, n, v)
        for w, (number, lastinfo) in zip(d.warning, mj["warnings"], strict=True):
            w.number, w.lastinfo = number, lastinfo

    # ------------------------------------------------------------------------------------------
    # The filter's view
    # ------------------------------------------------------------------------------------------
    def robot_state(self, table_points: bool = False) -> RobotState:
        """The plain state record of the current step (docs/ARCHITECTURE.md).

        Cheap (no MuJoCo forward pass): every quantity is computed once per step; the point
        Jacobians on the first call of a step. The arrays are buffers reused by the next
        ``step()``/``reset()``; use ``.copy()`` to keep a record. ``table_points``: also the
        lowest point of each capsule and its Jacobian (for a barrier that keeps the links off
        the table; a few microseconds more).
        """
        if self.scenario is None:
            raise RuntimeError("call reset() before robot_state()")
        if not self._pjac_valid:  # the TCP's and the points' Jacobians, in one call
            self._k.jacobians(*self._v_jac_args)
            self._J_valid = self._pjac_valid = True
        tp = tj = None
        if table_points:
            if not self._tjac_valid:  # the lowest points and the Jacobians of the segment ends
                self._k.table_points(*self._v_table_args)
                self._tjac_valid = True
            tp, tj = self._tpoints, self._tjac
        rc = rj = rr = None
        if self._h_caps.shape[0]:  # the capsules' segments for the filter's rows with the person
            if not self._rcaps_valid:
                self._k.capsule_ends(*self._v_caps_args)
                self._rcaps_valid = True
            rc, rj, rr = self._rcaps, self._rcjac, self._table_radii
        # positional, in the field order: keywords cost twice as much
        return RobotState(
            float(self.data.time),
            self.dt,
            self._q,
            self._qd,
            self._p,
            self._J,
            self._points,
            self._pjac,
            self._radii,
            self._obs_pos,
            self._obs_vel,
            self.obstacle_radius,
            self._goal,
            self._wrench,
            self.table_height,
            tp,
            tj,
            rc,
            rj,
            rr,
            self._h_caps,
            self._h_radii,
            self._h_vel,
            self._h_regions,
            self._h_guiding,
        )

    # ------------------------------------------------------------------------------------------
    # internals
    # ------------------------------------------------------------------------------------------
    def _check_action(self, action) -> np.ndarray:
        try:
            a = np.asarray(action)
        except Exception as exc:  # e.g. ragged sequences
            raise ValueError(f"action must be a numeric array of shape (6,): {exc}") from exc
        if a.dtype.kind not in "fiu":
            raise ValueError(
                f"action must be a real numeric array, got dtype {a.dtype} "
                f"({type(action).__name__})"
            )
        if a.shape != (6,):
            raise ValueError(f"action must have shape (6,), got shape {a.shape}")
        a = a.astype(np.float64)
        if not _all_finite(a):
            bad = np.flatnonzero(~np.isfinite(a)).tolist()
            raise ValueError(f"action has non-finite entries (NaN or inf) at indices {bad}: {a}")
        return a

    def _bind_views(self) -> None:
        """Views into MjData (fixed buffers), the kernels' arguments and the F/T constants, once
        (again on unpickling, for the new data)."""
        d = self.data
        self._v_qpos, self._v_qvel, self._v_act = d.qpos, d.qvel, d.act
        self._v_ctrl, self._v_ctrl_i = d.ctrl[:6], d.ctrl[6:]
        self._v_tcp = d.site_xpos[self._tcp]
        self._v_ft = d.sensordata[self._f_adr : self._f_adr + 6]
        self._v_ft_R = d.site_xmat[self._ft_site].reshape(3, 3)
        self._v_ft_Rz = self._v_ft_R[2]  # the sensor frame's axes' world z components
        self._v_ft_RT = self._v_ft_R.T
        self._v_ft_loc23 = self._ft_loc.reshape(2, 3)
        self._v_wrench23 = self._wrench.reshape(2, 3)
        self._v_xfrc = d.xfrc_applied[self._tool]
        self._v_tool_com = d.xipos[self._tool]
        self._v_tool_R = d.ximat[self._tool]  # (9,) its principal axes, row-major
        self._v_tool_omega = d.cvel[self._tool, :3]  # its angular velocity, world frame
        self._v_mocap_obs = d.mocap_pos[self._mocap["obstacle"]]
        self._v_mocap_hand = d.mocap_pos[self._mocap["hand"]]
        self._v_goal_rel = self._obsbuf[OBS_SLICES["goal_rel"]]
        self._bind_kernel_args()
        self._ft_M, self._ft_G = self._ft_constants()

    def _bind_kernel_args(self) -> None:
        """The arguments of the kernels (``envs._kernels``), in their order: views and constants."""
        m, d = self.model, self.data

        def last_dof(body: int) -> int:  # the end of the body's dof chain (mj_jac's start)
            while body and not m.body_dofnum[body]:
                body = int(m.body_parentid[body])
            return int(m.body_dofadr[body] + m.body_dofnum[body] - 1) if body else -1

        def chains(bodies: list[int]) -> tuple[np.ndarray, np.ndarray]:  # (last dof, root) each
            last = np.array([last_dof(b) for b in bodies], dtype=np.int64)
            return last, m.body_rootid[bodies].astype(np.int64)

        dof_parent = m.dof_parentid.astype(np.int64)
        tcp_body = int(m.site_bodyid[self._tcp])
        point_last, point_root = chains(self._geom_bodies)
        table_last, table_root = chains([int(b) for b in m.geom_bodyid[self._table_geoms]])
        self._v_state_args = (
            d.qpos,
            d.qvel,
            self._v_tcp,
            self._goal,
            self._obs_pos,
            d.geom_xpos,
            d.geom_xmat,
            self._gslice.start,
            self._half_r,
            self._radii_r,
            self._obsbuf,
            self._P_r,
            self._dists_r,
        )
        self._v_tcp_jac_args = (
            d.cdof,
            d.subtree_com,
            dof_parent,
            self._v_tcp,
            last_dof(tcp_body),
            int(m.body_rootid[tcp_body]),
            self._J,
        )
        self._v_jac_args = (
            *self._v_tcp_jac_args[:-1],
            self._P_r,
            self._rows,
            point_last,
            point_root,
            self._J,
            self._points,
            self._pjac,
        )
        self._v_table_args = (
            d.geom_xpos,
            d.geom_xmat,
            self._table_geoms,
            self._table_half,
            self._table_radii,
            d.cdof,
            d.subtree_com,
            dof_parent,
            table_last,
            table_root,
            self._tpoints,
            self._tjac,
        )
        self._v_caps_args = (
            d.geom_xpos,
            d.geom_xmat,
            self._table_geoms,
            self._table_half,
            d.cdof,
            d.subtree_com,
            dof_parent,
            table_last,
            table_root,
            self._rcaps,
            self._rcjac,
        )

    def _ft_constants(self) -> tuple[np.ndarray, np.ndarray]:
        """The F/T conversion ``(M, G)``, in the sensor frame (fixed in the tool): with s =
        [force; torque about the sensor origin] the flange exerts on the tool and g_l the tool
        weight in that frame, the environment's wrench about the TCP is ``M s - G g_l`` (tool at
        quasi-equilibrium); the weight in the sensor frame is ``R^T (m g) = m g_z R[2, :]``
        (gravity along world z)."""
        m, d = self.model, self.data
        mujoco.mj_kinematics(m, d)
        R = d.site_xmat[self._ft_site].reshape(3, 3)
        tcp = d.site_xpos[self._tcp]
        r_l = R.T @ (d.site_xpos[self._ft_site] - tcp)  # sensor origin - TCP
        c_l = R.T @ (d.xipos[self._tool] - tcp)  # tool CoM - TCP

        def skew(v: np.ndarray) -> np.ndarray:
            return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])

        M = -np.block([[np.eye(3), np.zeros((3, 3))], [skew(r_l), np.eye(3)]])
        G = self._tool_mass * m.opt.gravity[2] * np.vstack([np.eye(3), skew(c_l)])
        return M, G

    def _clamp_setpoints(self) -> None:
        """Anti-wind-up: each integral servo's setpoint within ``q +- tau_max / kp`` of its joint
        (a joint held back, by the table or a torque limit, does not lurch when released).
        ``envs._kernels.clamp_setpoints``)."""
        self._k.clamp_setpoints(self._v_qpos, self._v_act, self._act_margin)

    def _divergence_reason(self) -> str:
        w = self.data.warning
        names = [mujoco.mjtWarning(i).name for i in _DIVERGENCE_WARNINGS if w[i].number > 0]
        return (
            "simulation diverged (MuJoCo "
            + ", ".join(names or ["non-finite qpos"])
            + "); MuJoCo reset the data, call reset()"
        )

    def _clearance(self, q: np.ndarray, pos: np.ndarray) -> float:
        """Distance [m] of the robot at joint positions q to a point: used when drawing scenes."""
        self.data.qpos[:] = q
        mujoco.mj_kinematics(self.model, self.data)
        self._obs_pos[:] = pos
        self._update_state()  # reset() writes the state anew once the scene is drawn
        return self._obstacle_distance

    def _scene_at(self, t: float, kinematics_done: bool = False) -> None:
        """Move obstacle and hand to time t, run the position/velocity stages, apply F_h(t)."""
        sc = self.scenario
        if sc is None:  # pragma: no cover - reset() draws the scenario first
            raise RuntimeError("no scenario: call reset()")
        pos, vel = sc.obstacle.pos_vel(t)
        self._obs_pos[:] = pos
        self._obs_vel[:] = vel
        self._v_mocap_obs[:] = pos
        if not kinematics_done:
            mujoco.mj_step1(self.model, self.data)
        self._J_valid = False
        self._apply_operator(t, pos)
        if sc.person is not None:
            self._move_person(t, pos, vel)

    def _apply_operator(self, t: float, pos: np.ndarray) -> None:
        """The operator's force F_h(t) on the tool and the hand marker (obstacle at ``pos``)."""
        human = self.scenario.human  # type: ignore[union-attr]
        if human.active_window(t) < 0 and not self._human_active:
            return  # free motion, nothing applied (and nothing to clear)
        p = self._v_tcp
        f, active, x_hand = human.force(t, p, self._tcp_jacobian()[:3] @ self._v_qvel, pos)
        self._human_force[:] = f
        self._human_active = active
        self._v_mocap_hand[:] = x_hand
        xf = self._v_xfrc
        if active:
            xf[:3] = f  # applied at the TCP: the torque about the tool's CoM
            xf[3:] = _cross(p - self._v_tool_com, f)
        else:
            xf[:] = 0.0

    def _move_person(self, t: float, obs_pos: np.ndarray, obs_vel: np.ndarray) -> None:
        """The person's capsules and their velocities at t (``envs.person``): its guiding hand
        drawn to the TCP before a window, to the operator's hand in it, away after it."""
        sc = self.scenario
        person = sc.person if sc is not None else None
        if sc is None or person is None:  # pragma: no cover - _scene_at checks
            raise RuntimeError("no person in the scenario")
        out = (self._h_caps, self._h_vel, self._h_guiding)
        if person.guiding is None or not sc.human.windows:
            person.capsules(t, out=out)
            return
        tcp_vel = self._tcp_jacobian()[:3] @ self._v_qvel
        guide = guide_target(
            sc.human,
            t,
            self._v_tcp.copy(),
            tcp_vel,
            obs_pos,
            obs_vel,
            person.reach_time,
            person.retract_time,
        )
        person.capsules(t, guide, out)

    def _update_human(self) -> None:
        """The person's distances and closing speeds to the robot's link capsules, and their
        minima (overall, per region) without the guiding capsules
        (``envs._kernels.human_distances``)."""
        args = self._v_human_args
        if args is None:  # views and buffers, bound once per reset (and after unpickling)
            d = self.data
            args = self._v_human_args = (
                d.geom_xpos,
                d.geom_xmat,
                self._table_geoms,
                self._table_half,
                self._table_radii,
                self._cap_bodies,
                self._cap_roots,
                d.subtree_com,
                d.cvel,
                self._h_caps,
                self._h_vel,
                self._h_radii,
                self._h_region_ids,
                self._h_guiding,
                self._h_dist,
                self._h_speed,
                self._h_region_dist,
            )
        self._human_distance, self._human_speed = self._k.human_distances(*args)
        self._human_region_distance = dict(zip(REGIONS, self._h_region_dist.tolist(), strict=True))
        self._human_closest = int(np.argmin(np.where(self._h_guiding, np.inf, self._h_dist)))

    def _tcp_jacobian(self) -> np.ndarray:
        """TCP Jacobian (6, 6) of the current kinematics, computed once per step."""
        if not self._J_valid:
            self._k.tcp_jacobian(*self._v_tcp_jac_args)
            self._J_valid = True
        return self._J

    def _read_wrench(self) -> None:
        """F/T sample of the forward pass just done (kinematics still of the same instant).

        The products run in preallocated buffers through ``ndarray.dot`` (the same BLAS calls,
        hence the same values, as ``loc = M @ s - G @ R[2]; w = loc.reshape(2, 3) @ R.T``, at
        less than half of ``np.matmul``'s call overhead); the inertial force and its
        moment in ``envs._kernels.add_inertial_wrench`` (the same operations, in the same order,
        as numpy's on the 3-vectors ``m (a + g)`` and ``(c - p) x f``).
        """
        loc = self._ft_loc
        self._ft_M.dot(self._v_ft, out=loc)
        np.subtract(loc, self._ft_G.dot(self._v_ft_Rz, out=self._ft_tmp), out=loc)
        w = self._wrench
        self._v_ft_loc23.dot(self._v_ft_RT, out=self._v_wrench23)  # to the world frame
        if self.ft_compensate_inertia:
            # Newton-Euler on the tool: F_env = (static reading) + m a_com, and the torque about
            # the CoM gains I alpha + omega x I omega. MuJoCo's accelerations carry -g (the world
            # is accelerated upwards), hence a_com = acc[3:] + g.
            acc = self._ft_acc
            mujoco.mj_objectAcceleration(
                self.model, self.data, mujoco.mjtObj.mjOBJ_BODY, self._tool, acc, 0
            )
            self._k.add_inertial_wrench(
                acc,
                self._tool_mass,
                self._gravity,
                self._v_tool_com,
                self._v_tcp,
                self._v_tool_omega,
                self._v_tool_R,
                self._tool_inertia,
                w,
            )
        if self._ft_noisy:
            rng = self._ft_rng
            w += self._ft_bias + self._ft_std * rng.standard_normal(6)
            if self.ft_dropout > 0 and rng.random() < self.ft_dropout:
                w[:] = np.nan

    def _update_state(self) -> None:
        """The observation buffer (but the wrench) and the robot points of the current
        kinematics (``envs._kernels.update_state``); the point Jacobians become stale."""
        self._obstacle_distance = self._k.update_state(*self._v_state_args)
        self._pjac_valid = False
        self._tjac_valid = False
        self._rcaps_valid = False

    def _get_obs(self, finite: bool | None = None) -> np.ndarray:
        """The clipped observation; ``finite``: whether the wrench is (None: tested here)."""
        obs = self._obsbuf
        w = self._wrench
        if finite is None:
            finite = _all_finite(w)
        obs[24:30] = w if finite else np.nan_to_num(w, nan=0.0)
        out = np.minimum(obs, self._obs_high)
        return np.maximum(out, self._obs_low, out=out)

    def _goal_distance(self) -> float:
        """``||p - goal||`` [m], as ``np.linalg.norm`` computes it (the square root of the dot
        product, here of ``goal - p``, already in the observation buffer: the same squares)."""
        e = self._v_goal_rel
        return math.sqrt(e.dot(e))

    def _info(
        self,
        is_success,
        reward_dist,
        reward_ctrl,
        reward_success,
        dist=None,
        clipped=False,
        finite=None,
    ) -> dict:
        if dist is None:
            dist = self._goal_distance()
        d_obs = self._obstacle_distance
        cost = 1.0 if (d_obs < self.safety_distance or d_obs < self.obstacle_radius) else 0.0
        d_h = self._human_distance  # +inf without a person
        if d_h < self.safety_distance:
            cost = 1.0
        w = self._wrench
        if finite is None:
            finite = _all_finite(w)
        info = {
            "reward_dist": reward_dist,
            "reward_ctrl": reward_ctrl,
            "reward_success": reward_success,
            "cost": cost,
            "obstacle_distance": d_obs,
            "distance_to_goal": dist,
            # a dropped-out sample (NaN in the record) reaches the user as 0, flagged
            "ee_force": (w.copy() if finite else np.nan_to_num(w, nan=0.0, posinf=0.0, neginf=0.0)),
            "ft_dropout": not finite,
            "is_success": bool(is_success),
            "human_active": self._human_active,
            "human_force": self._human_force.copy(),
            "action_clipped": clipped,
            "n_action_clipped": self._n_clipped,
        }
        if self._h_radii.shape[0]:  # a person in the scene
            info["human_distance"] = d_h
            info["human_region_distance"] = dict(self._human_region_distance)
            info["human_max_relative_speed"] = self._human_speed
            j = self._human_closest
            info["human_closest_region"] = str(self._h_regions[j])
            info["human_closing_speed"] = max(float(self._h_speed[j]), 0.0)
        return info
