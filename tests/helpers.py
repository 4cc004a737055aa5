"""What several test modules share: a small UR10e model (records without the simulator), the
numpy oracles of the barriers, finite differences, random records, report comparisons and the
seeded trajectory digest. No test module imports another one; they import this.

The model: TCP = flange (DH frame 6); one capsule per link between consecutive DH frame
origins; the robot points of the record are the capsules' closest points to the obstacle centre,
with translational Jacobians of points fixed to their link.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import SafetyMonitor, make_filtered

from envs.kinematics import dh_transforms
from filters import Barrier, RobotState, SafetyFilter

LINK_RADIUS = 0.06
DT = 0.002


def frames(q: np.ndarray) -> list[np.ndarray]:
    """Homogeneous transforms T_0 .. T_6 of the DH frames (T_0 = identity: base)."""
    T = np.eye(4)
    out = [T.copy()]
    for Ti in dh_transforms(q):  # UR10e DH (DESIGN.md section 3)
        T = T @ Ti
        out.append(T.copy())
    return out


def point_jacobian(Ts: list[np.ndarray], c: np.ndarray, link: int) -> np.ndarray:
    """(3, 6) translational Jacobian of a point ``c`` fixed to link ``link`` (1..6)."""
    Jp = np.zeros((3, 6))
    for j in range(link):
        z = Ts[j][:3, 2]
        o = Ts[j][:3, 3]
        Jp[:, j] = np.cross(z, c - o)
    return Jp


def tcp_jacobian(Ts: list[np.ndarray]) -> np.ndarray:
    """(6, 6) geometric Jacobian of the flange, rows [linear; angular]."""
    p = Ts[6][:3, 3]
    J = np.zeros((6, 6))
    J[:3] = point_jacobian(Ts, p, 6)
    for j in range(6):
        J[3:, j] = Ts[j][:3, 2]
    return J


def closest_on_segment(a: np.ndarray, b: np.ndarray, x: np.ndarray) -> np.ndarray:
    ab = b - a
    L2 = ab @ ab
    s = 0.0 if L2 < 1e-12 else float(np.clip((x - a) @ ab / L2, 0.0, 1.0))
    return a + s * ab


def robot_points(q: np.ndarray, obstacle_pos: np.ndarray):
    """(points (k, 3), point_jacobians (k, 3, 6), point_radii (k,)) as in the state record."""
    Ts = frames(q)
    pts = [Ts[6][:3, 3]]
    jacs = [point_jacobian(Ts, pts[0], 6)]
    radii = [0.0]
    for link in (2, 3, 4, 5, 6):  # link 1's capsule (base column) does not move with q in space
        a, b = Ts[link - 1][:3, 3], Ts[link][:3, 3]
        c = closest_on_segment(a, b, obstacle_pos)
        pts.append(c)
        jacs.append(point_jacobian(Ts, c, link))
        radii.append(LINK_RADIUS)
    return np.array(pts), np.array(jacs), np.array(radii)


def ur10e_state(
    q,
    obstacle_pos=(1.5, 1.5, 1.5),
    obstacle_vel=(0.0, 0.0, 0.0),
    wrench=(0.0,) * 6,
    goal_pos=(0.5, 0.5, 0.5),
    t=0.0,
    qd=None,
    obstacle_radius=0.05,
) -> RobotState:
    q = np.asarray(q, dtype=float)
    obstacle_pos = np.asarray(obstacle_pos, dtype=float)
    Ts = frames(q)
    pts, jacs, radii = robot_points(q, obstacle_pos)
    return RobotState(
        t=float(t),
        dt=DT,
        q=q.copy(),
        qd=np.zeros(6) if qd is None else np.asarray(qd, float),
        p=Ts[6][:3, 3].copy(),
        J=tcp_jacobian(Ts),
        points=pts,
        point_jacobians=jacs,
        point_radii=radii,
        obstacle_pos=obstacle_pos,
        obstacle_vel=np.asarray(obstacle_vel, float),
        obstacle_radius=float(obstacle_radius),
        goal_pos=np.asarray(goal_pos, float),
        wrench=np.asarray(wrench, dtype=float),
    )


Q_HOME = np.array([0.0, -1.2, 1.5, -1.9, -1.57, 0.0])


def robot_capsules(q: np.ndarray):
    """``(robot_capsules (5, 2, 3), robot_capsule_jacobians (5, 2, 3, 6), radii (5,))`` of the
    small model: links 2..6, each end's Jacobian as a point fixed to the link."""
    Ts = frames(np.asarray(q, dtype=float))
    ends, jacs = [], []
    for link in (2, 3, 4, 5, 6):
        a, b = Ts[link - 1][:3, 3], Ts[link][:3, 3]
        ends.append([a, b])
        jacs.append([point_jacobian(Ts, a, link), point_jacobian(Ts, b, link)])
    return np.array(ends), np.array(jacs), np.full(5, LINK_RADIUS)


def human_record(q, caps, vel=None, radii=None, regions=None, guiding=None, **kw) -> RobotState:
    """:func:`ur10e_state` with the robot's capsules and a person of ``m`` capsules ``caps``
    (m, 2, 3), their end points' velocities ``vel`` (0), radii (0.05 m), regions (forearm) and
    guiding flags (none)."""
    caps = np.asarray(caps, dtype=float)
    m = caps.shape[0]
    rc, rj, rr = robot_capsules(q)
    s = ur10e_state(q, **kw)
    return dataclasses.replace(
        s,
        robot_capsules=rc,
        robot_capsule_jacobians=rj,
        robot_capsule_radii=rr,
        human_capsules=caps,
        human_radii=np.full(m, 0.05) if radii is None else np.asarray(radii, dtype=float),
        human_capsule_vel=np.zeros((m, 2, 3)) if vel is None else np.asarray(vel, dtype=float),
        human_regions=np.array(["forearm"] * m if regions is None else regions),
        human_guiding=np.zeros(m, bool) if guiding is None else np.asarray(guiding, bool),
    )


def arm_near_robot(q, rng: np.random.Generator, m: int = 3, spread: float = 0.35):
    """``m`` random capsules (m, 2, 3) of 0.1-0.3 m around the middle of the robot's forearm
    (within ``spread``), and random end-point velocities (m, 2, 3) [m/s]."""
    rc, _, _ = robot_capsules(q)
    centre = 0.5 * (rc[1, 0] + rc[1, 1])
    a = centre + rng.uniform(-spread, spread, (m, 3))
    d = rng.normal(size=(m, 3))
    d *= rng.uniform(0.1, 0.3, (m, 1)) / np.linalg.norm(d, axis=1, keepdims=True)
    return np.stack([a, a + d], axis=1), rng.uniform(-1.0, 1.0, (m, 2, 3))


def cartesian_state(
    x,
    obstacle_pos=(5.0, 5.0, 5.0),
    obstacle_vel=(0.0, 0.0, 0.0),
    wrench=(0.0,) * 6,
    goal_pos=(0.0, 0.0, 0.0),
    t=0.0,
) -> RobotState:
    """A 6-DOF Cartesian robot (J = I, ``q`` = [position; small rotation]): the simplest record,
    where joint and task velocities coincide. Joint limits must be set wide for it."""
    x = np.asarray(x, dtype=float)
    J = np.eye(6)
    return RobotState(
        t=float(t),
        dt=DT,
        q=x.copy(),
        qd=np.zeros(6),
        p=x[:3].copy(),
        J=J,
        points=x[None, :3].copy(),
        point_jacobians=J[None, :3].copy(),
        point_radii=np.zeros(1),
        obstacle_pos=np.asarray(obstacle_pos, float),
        obstacle_vel=np.asarray(obstacle_vel, float),
        obstacle_radius=0.05,
        goal_pos=np.asarray(goal_pos, float),
        wrench=np.asarray(wrench, dtype=float),
    )


#: joint limits wide enough for the Cartesian robot never to meet them
WIDE = {"q_min": (-100.0,) * 6, "q_max": (100.0,) * 6}


H = 1e-6


def numeric_dhdq(barrier, make_state, q):
    """Central differences of h(q), the record rebuilt at each q (closest points recomputed)."""
    cols = []
    for j in range(q.shape[0]):
        dq = np.zeros_like(q)
        dq[j] = H
        cols.append(
            (
                barrier.compute_barrier(make_state(q + dq))
                - barrier.compute_barrier(make_state(q - dq))
            )
            / (2 * H)
        )
    return np.stack(cols, axis=1)


#: the report's values compared between two filters (not its timings; its barrier summary
#: through the properties it gives)
REPORT_FIELDS = [
    f.name
    for f in dataclasses.fields(__import__("filters").FilterReport)
    if f.name not in ("solve_time_s", "step_time_s", "summary")
] + ["cbf", "violation", "cost", "obstacle_distance"]


def random_states(seed: int, steps: int):
    """A random walk near the obstacle with a pushing, sometimes dropped-out or repeated
    wrench, and an occasional singular pose."""
    rng = np.random.default_rng(seed)
    q = Q_HOME.copy()
    F = np.zeros(6)
    for k in range(steps):
        q = q + rng.normal(0, 0.02, 6)
        if k % 17 == 5:
            q_pose = q.copy()
            q_pose[2] = 0.0  # elbow stretched: J singular
        else:
            q_pose = q
        p = ur10e_state(q_pose).p
        if k % 5:  # else repeated bit for bit (stale detection)
            F = rng.normal(0, 15, 6)
        w = F.copy()
        if k % 11 == 3:
            w[rng.integers(6)] = np.nan
        yield (
            ur10e_state(
                q_pose,
                obstacle_pos=p + rng.uniform(-0.35, 0.35, 3),
                obstacle_vel=rng.normal(0, 0.5, 3),
                wrench=w,
                t=k * 0.002,
                goal_pos=p + rng.uniform(-0.3, 0.3, 3),
            ),
            rng.uniform(-2, 2, 6),
        )


def assert_reports_close(r1, r2):
    for name in REPORT_FIELDS:
        a, b = getattr(r1, name), getattr(r2, name)
        if isinstance(a, dict):
            assert a.keys() == b.keys(), name
            for key in a:
                assert a[key] == pytest.approx(b[key], rel=1e-9, abs=1e-9), (name, key)
        elif isinstance(a, np.ndarray):
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-11, err_msg=name)
        elif isinstance(a, float):
            assert a == pytest.approx(b, rel=1e-9, abs=1e-11) or (math.isnan(a) and math.isnan(b))
        else:
            assert a == b, name


ENV_KW = {"ft_noise_std": (2.0, 0.2), "ft_dropout": 0.02}


def trajectory(env, seed: int, steps: int = 300) -> list[bytes]:
    """Observation, reward, tank, filter output and barrier values of each step, as bytes."""
    m = SafetyMonitor(env)
    obs, _ = m.reset(seed=seed)
    actions = np.random.default_rng(seed).uniform(-1.2, 1.2, (steps, 6))
    out = [obs.tobytes()]
    for a in actions:
        obs, r, te, tr, info = m.step(a)
        out.append(
            obs.tobytes()
            + np.array(
                [
                    r,
                    info["tank_energy"],
                    info["cbf"]["obstacle"],
                    info["cbf"]["joint_limits"],
                    te,
                    tr,
                ]
            ).tobytes()
            + info["q_dot_safe"].tobytes()
            + info["q_dot_ref"].tobytes()
        )
        if te or tr:
            break
    return out


def trajectory_digest(seed: int) -> str:
    return hashlib.sha256(
        b"".join(trajectory(make_filtered("default", env_kwargs=ENV_KW), seed))
    ).hexdigest()


# --------------------------------------------------------------------------------------------
# numpy oracles of the standard barriers (pink's compute_barrier / compute_jacobian): the
# formulas of DESIGN.md section 5 written plainly, to test the compiled functions against
# --------------------------------------------------------------------------------------------
class OracleObstacle(Barrier):
    name = "obstacle"

    def __init__(self, xi_s: float = 10.0, D_min: float = 0.25, alpha: float = 1.0):
        super().__init__(alpha)
        self.xi_s, self.D_min = float(xi_s), float(D_min)

    def n_rows(self, state) -> int:
        return state.points.shape[0]

    def compute_barrier(self, state):
        diff = state.points - state.obstacle_pos
        return self.xi_s * (np.sum(diff * diff, axis=1) - (self.D_min + state.point_radii) ** 2)

    def compute_jacobian(self, state):
        diff = state.points - state.obstacle_pos
        return 2.0 * self.xi_s * np.einsum("kd,kdn->kn", diff, state.point_jacobians)

    def compute_time_derivative(self, state):
        return -2.0 * self.xi_s * ((state.points - state.obstacle_pos) @ state.obstacle_vel)


class OracleJointLimits(Barrier):
    name = "joint_limits"

    def __init__(self, q_min, q_max, xi_l: float = 1.0, alpha: float = 1.0):
        super().__init__(alpha)
        self.q_min, self.q_max = np.asarray(q_min, float), np.asarray(q_max, float)
        self.xi_l = float(xi_l)

    def n_rows(self, state) -> int:
        return self.q_min.shape[0]

    def compute_barrier(self, state):
        q, lo, hi = state.q, self.q_min, self.q_max
        return self.xi_l * (hi - q) * (q - lo) / (hi - lo)

    def compute_jacobian(self, state):
        q, lo, hi = state.q, self.q_min, self.q_max
        return np.diag(self.xi_l * (hi + lo - 2.0 * q) / (hi - lo))


class OracleGoal(Barrier):
    name = "goal"

    def __init__(self, xi_p: float = 5.0, alpha: float = 1.0):
        super().__init__(alpha)
        self.xi_p = float(xi_p)

    def n_rows(self, state) -> int:
        return 1

    def compute_barrier(self, state):
        e = state.p - state.goal_pos
        return np.array([-self.xi_p * float(e @ e)])

    def compute_jacobian(self, state):
        e = state.p - state.goal_pos
        return (-2.0 * self.xi_p * (e @ state.J[:3]))[None, :]


class OracleTable(Barrier):
    name = "table"

    def __init__(self, margin: float = 0.0, alpha: float = 1.0):
        super().__init__(alpha)
        self.margin = float(margin)

    def n_rows(self, state) -> int:
        return state.table_points.shape[0]

    def compute_barrier(self, state):
        return state.table_points[:, 2] - (state.table_height + self.margin)

    def compute_jacobian(self, state):
        return state.table_point_jacobians[:, 2, :]


def oracle_barriers(f) -> dict[str, Barrier]:
    """The numpy oracles of filter ``f``'s standard barriers, with the same parameters."""
    b = f.barriers
    out: dict[str, Barrier] = {
        "obstacle": OracleObstacle(b["obstacle"].xi_s, b["obstacle"].D_min, b["obstacle"].alpha),
        "joint_limits": OracleJointLimits(
            b["joint_limits"].q_min,
            b["joint_limits"].q_max,
            b["joint_limits"].xi_l,
            b["joint_limits"].alpha,
        ),
        "goal": OracleGoal(b["goal"].xi_p, b["goal"].alpha),
    }
    if "table" in b:
        out["table"] = OracleTable(b["table"].margin, b["table"].alpha)
    return out


def oracle_filter(config=None, **overrides) -> SafetyFilter:
    """A filter whose barriers are the numpy oracles: the general path (build-then-solve)."""
    f = SafetyFilter(config, **overrides)
    f.barriers.update(oracle_barriers(f))
    return f


def assert_same_step(fast: SafetyFilter, ref: SafetyFilter, u_fast, u_ref) -> None:
    """Command, report, filter state and QP of two filters after the same step."""
    np.testing.assert_allclose(u_fast, u_ref, rtol=1e-9, atol=1e-11)
    assert_reports_close(fast.last_report, ref.last_report)
    assert fast.tank_energy == pytest.approx(ref.tank_energy, rel=1e-12, abs=1e-14)
    np.testing.assert_allclose(fast.admittance.v_a, ref.admittance.v_a, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(fast.admittance.F_rep, ref.admittance.F_rep, rtol=1e-12)
    np.testing.assert_array_equal(fast._wrench_last, ref._wrench_last)
    assert (fast._wrench_stale, fast._n_wrench_repeats) == (
        ref._wrench_stale,
        ref._n_wrench_repeats,
    )
    pa, pr = fast.last_problem, ref.last_problem
    for field in ("P", "q", "G", "h", "lb", "ub"):
        np.testing.assert_allclose(
            getattr(pa, field), getattr(pr, field), rtol=1e-9, atol=1e-11, err_msg=field
        )


# ------------------------------------------------------------------------------------------
# commands, as a user runs them
# ------------------------------------------------------------------------------------------
ROOT = Path(__file__).resolve().parent.parent


def run_command(module: str, *args: str, timeout: float = 600.0) -> subprocess.CompletedProcess:
    """``python -m <module> <args>`` from the repository root, as a user runs it; the completed
    process with its text output (``stdout``, ``stderr``, ``returncode``)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    env.setdefault("MUJOCO_GL", "osmesa")
    return subprocess.run(
        [sys.executable, "-m", module, *args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def check_command(module: str, *args: str, timeout: float = 600.0) -> str:
    """:func:`run_command`, which must succeed; its standard output."""
    r = run_command(module, *args, timeout=timeout)
    if r.returncode != 0:
        raise AssertionError(
            f"python -m {module} {' '.join(args)} exited with {r.returncode}:\n{r.stderr[-4000:]}"
        )
    return r.stdout
