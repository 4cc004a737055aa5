"""The person in the workspace (envs.person): its sizes, its motions' velocities, the compiled
segment-segment closest points and distances against oracles, the record's and info's human
fields, the new scenarios' determinism, and the existing scenarios left as they were."""

from __future__ import annotations

import itertools
import math
import pickle

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import envs
from envs._kernels import kernels
from envs.human import HandWaypoints, PushPull, SimulatedHuman, TowardsObstacle, TowardsPoint
from envs.person import (
    CAPSULE_REGIONS,
    CAPSULES,
    CIRCUMFERENCES,
    REGIONS,
    STATURE,
    Oscillation,
    Person,
    Walk,
    body_dimensions,
    guide_target,
)
from envs.trajectories import LinearPass, Static, Waypoints

HUMAN_SCENARIOS = ("human_reach", "human_collab", "human_walkby")
OTHER_SCENARIOS = ("default", "paper_guided", "paper_obstacle", "paper_passivity")
ZERO = np.zeros(6, dtype=np.float32)


def _fd(f, t, h=1e-6):
    return (f(t + h) - f(t - h)) / (2 * h)


# ---------------------------------------------------------------------------------------------
# sizes
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("stature", [STATURE, 1.60, 1.90])
def test_sizes_are_the_tables_fractions_and_circumferences(stature):
    d = body_dimensions(stature)
    # Drillis and Contini (1966) via Winter (2009) Fig. 4.1
    assert d.upper_arm == pytest.approx(0.186 * stature)
    assert d.forearm == pytest.approx(0.146 * stature)
    assert d.hand == pytest.approx(0.108 * stature)
    assert d.shoulder_height == pytest.approx(0.818 * stature)
    assert d.chin_height == pytest.approx(0.870 * stature)
    assert d.hip_height == pytest.approx(0.530 * stature)
    assert 2 * d.shoulder_half_width == pytest.approx(0.259 * stature)
    assert 2 * d.radii["torso"] == pytest.approx(0.174 * stature)
    for k in ("head", "upper_arm", "forearm", "hand"):  # a circle of the same circumference
        assert 2 * math.pi * d.radii[k] == pytest.approx(CIRCUMFERENCES[k])
    assert STATURE == 1.75


def test_capsules_of_a_relaxed_pose_have_the_segment_lengths():
    p = Person(Static([1.2, 0.1, -0.85]), Static([0.3, -0.22, 0.95]), Static([0.3, 0.22, 0.95]))
    d = p.dims
    ends, vel, guiding = p.capsules(0.0)
    assert ends.shape == (8, 2, 3) and vel.shape == (8, 2, 3) and not guiding.any()
    assert np.all(vel == 0.0)  # nothing moves
    length = dict(zip(CAPSULES, np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1), strict=True))
    for side in ("right", "left"):
        assert length[f"upper_arm_{side}"] == pytest.approx(d.upper_arm)
        assert length[f"forearm_{side}"] == pytest.approx(d.forearm)
        assert length[f"hand_{side}"] == pytest.approx(d.hand - d.radii["hand"])
    r = dict(zip(CAPSULES, p.radii, strict=True))
    floor = -0.85
    # the head's caps end at the chin and at the top of the head, the torso's at the hip
    assert ends[1, 1, 2] + r["head"] == pytest.approx(floor + STATURE)
    assert ends[1, 0, 2] - r["head"] == pytest.approx(floor + d.chin_height)
    assert ends[0, 0, 2] - r["torso"] == pytest.approx(floor + d.hip_height)
    assert ends[0, 1, 2] == pytest.approx(floor + d.shoulder_height)
    # the shoulders half a shoulder width to each side, the right one at -y (facing +x)
    assert ends[2, 0] == pytest.approx([1.2, 0.1 - d.shoulder_half_width, ends[0, 1, 2]])
    assert ends[5, 0] == pytest.approx([1.2, 0.1 + d.shoulder_half_width, ends[0, 1, 2]])
    # the grip point (the middle of the hand) is at the target
    grip = ends[4, 0] + 0.5 * d.hand * (ends[4, 1] - ends[4, 0]) / length["hand_right"]
    assert grip == pytest.approx([1.5, 0.1 - 0.22, 0.10])
    assert CAPSULE_REGIONS == tuple(
        "torso head upper_arm forearm hand upper_arm forearm hand".split()
    )
    assert set(CAPSULE_REGIONS) == set(REGIONS)


def test_body_and_person_arguments_are_validated():
    with pytest.raises(ValueError, match="stature"):
        body_dimensions(0.5)
    with pytest.raises(ValueError, match="guiding"):
        Person(Static([0, 0, 0]), Static([0, 0, 1]), Static([0, 0, 1]), guiding="both")
    with pytest.raises(ValueError, match="ramp"):
        Walk([0, 0, 0], [1, 0, 0], 1.0, 0.1, ramp=0.5)


# ---------------------------------------------------------------------------------------------
# exact velocities
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "traj",
    [
        Oscillation([0.3, 0.2, 0.9], [0.1, 0.05, 0.12], 0.7, 0.4),
        Walk([1.2, -2.0, -0.85], [0.1, 1.0, 0.0], 1.4, 4.0, t_start=1.0, ramp=0.5),
    ],
)
def test_person_trajectories_velocity_is_the_derivative(traj):
    for t in np.linspace(0.0, 6.0, 241) + 0.0031:
        p, v = traj.pos_vel(t)
        assert np.allclose(v, _fd(lambda s: traj.pos_vel(s)[0], t), atol=1e-6), t


def test_walk_covers_its_distance_at_its_speed():
    w = Walk([1.0, -2.0, -0.85], [0.0, 1.0, 0.0], 1.5, 4.0, t_start=1.0, ramp=0.5)
    assert w.pos_vel(0.0)[0] == pytest.approx([1.0, -2.0, -0.85])
    assert w.pos_vel(w.t_end + 1.0)[0] == pytest.approx([1.0, 2.0, -0.85])
    assert w.pos_vel(2.0)[1] == pytest.approx([0.0, 1.5, 0.0])


@pytest.mark.parametrize(
    "path",
    [
        TowardsPoint(np.array([0.7, 0.1, 0.3]), duration=1.5),
        TowardsObstacle(stop_distance=0.2, duration=1.2),
        PushPull(np.array([1.0, 0.5, -0.2]), 0.1, 0.8),
        HandWaypoints(np.array([[0.6, 0.1, 0.4], [0.5, 0.3, 0.5]]), segment=0.9),
    ],
)
def test_intent_path_velocity_is_the_derivative(path):
    x0 = np.array([0.55, 0.17, 0.45])
    obs = LinearPass([1.0, -0.5, 0.4], [0.8, 0.6, 0.3], 0.0, 4.0)  # a moving obstacle
    for s in np.linspace(0.0, 2.5, 101) + 0.0017:
        o, ov = obs.pos_vel(s)
        fd = _fd(lambda u: path.hand(u, x0, obs.pos_vel(u)[0]), s)
        assert np.allclose(path.velocity(s, x0, o, ov), fd, atol=1e-6), s


@pytest.mark.parametrize("name", HUMAN_SCENARIOS)
def test_scenario_persons_capsule_velocities_are_the_derivatives(name):
    for seed in range(3):
        person = envs.make_scenario(name, np.random.default_rng(seed)).person
        ends_at = person.capsules
        for t in np.linspace(0.0, 10.0, 97) + 0.0043:
            ends, vel, _ = ends_at(t)
            fd = _fd(lambda s, f=ends_at: f(s)[0], t)
            assert np.abs(vel - fd).max() < 1e-5, (seed, t)


def test_guiding_hand_blend_velocity_is_the_derivative():
    """Reach (towards a moving TCP), hold (the operator's hand), let go: the blended target's
    velocity is exact, the hand and forearm flagged while the weight is positive."""
    human = SimulatedHuman(
        windows=(envs.InteractionWindow(2.0, 4.0, TowardsPoint(np.array([0.7, 0.3, 0.4]), 1.5)),)
    )
    tcp = Waypoints([[0.55, 0.17, 0.45], [0.65, 0.2, 0.35]], [0.5, 3.0])
    obs_pv = (np.array([2.0, 2.0, 1.0]), np.zeros(3))
    person = Person(
        Static([1.15, 0.2, -0.85]), Static([0.3, -0.22, 0.95]), Static([0.3, 0.22, 0.95]), np.pi
    )

    def capsules(t):
        if human.active_window(t) >= 0 and human.grab_point(0) is None:
            human.force(t, tcp.pos_vel(t)[0], np.zeros(3), obs_pv[0])  # the grab
        g = guide_target(human, t, *tcp.pos_vel(t), *obs_pv, 0.8, 0.8)
        return person.capsules(t, g)

    capsules(2.0)  # grab at t = 2 (the hand is at the tool)
    for t in np.concatenate([np.linspace(0.9, 1.99, 40), np.linspace(2.01, 5.5, 120)]):
        ends, vel, guiding = capsules(t)
        fd = _fd(lambda s: capsules(s)[0], t)
        assert np.abs(vel - fd).max() < 1e-5, t
        assert guiding.tolist() == [False] * 3 + [1.2 <= t < 4.8] * 2 + [False] * 3, t
    ends, _, _ = capsules(1.99999)  # at the grab the grip point is at the TCP
    d = person.dims
    e = (ends[4, 1] - ends[4, 0]) / np.linalg.norm(ends[4, 1] - ends[4, 0])
    assert np.allclose(ends[4, 0] + 0.5 * d.hand * e, tcp.pos_vel(1.99999)[0], atol=1e-4)


# ---------------------------------------------------------------------------------------------
# the compiled closest points and distances against oracles
# ---------------------------------------------------------------------------------------------
def _exact_segment_distance(a0, a1, b0, b1):
    """The segments' distance by enumeration (numpy): the unconstrained stationary point if it is
    inside the square, else the best of the four edges (each a clamped projection)."""
    d1, d2, r = a1 - a0, b1 - b0, a0 - b0
    cands = []
    A = np.array([[d1 @ d1, -d1 @ d2], [-d1 @ d2, d2 @ d2]])
    if abs(np.linalg.det(A)) > 1e-14 * max(1.0, A[0, 0] * A[1, 1]):
        s, t = np.linalg.solve(A, [-(d1 @ r), d2 @ r])
        if 0 <= s <= 1 and 0 <= t <= 1:
            cands.append((s, t))

    def proj(p, q0, dq):
        n = dq @ dq
        return 0.0 if n == 0 else float(np.clip((p - q0) @ dq / n, 0.0, 1.0))

    for s in (0.0, 1.0):
        cands.append((s, proj(a0 + s * d1, b0, d2)))
    for t in (0.0, 1.0):
        cands.append((proj(b0 + t * d2, a0, d1), t))
    return min(np.linalg.norm(a0 + s * d1 - b0 - t * d2) for s, t in cands)


def _grid_segment_distance(a0, a1, b0, b1, n=101):
    u = np.linspace(0.0, 1.0, n)[:, None]
    P, Q = a0 + u * (a1 - a0), b0 + u * (b1 - b0)
    return float(np.sqrt(((P[:, None, :] - Q[None, :, :]) ** 2).sum(-1)).min())


def _segment_cases(rng):
    for _ in range(150):  # random, from tiny to long
        yield [rng.normal(0, rng.choice([0.01, 0.3, 2.0]), 3) for _ in range(4)]
    a0, a1 = np.array([0.0, 0, 0]), np.array([1.0, 0, 0])
    yield [a0, a1, a0 + [0, 0.3, 0], a1 + [0, 0.3, 0]]  # parallel, overlapping
    yield [a0, a1, np.array([2.0, 0.2, 0]), np.array([3.0, 0.2, 0])]  # parallel, apart
    yield [a0, a1, np.array([3.0, 0, 0]), np.array([1.5, 0, 0])]  # collinear, reversed
    yield [a0, a1, np.array([0.5, -1.0, 0]), np.array([0.5, 1.0, 0])]  # crossing
    yield [a0, a0.copy(), np.array([0.3, 0.4, 0]), np.array([0.3, 0.4, 0])]  # two points
    yield [a0, a1, np.array([0.4, 0.5, 0.1]), np.array([0.4, 0.5, 0.1])]  # a point
    yield [np.array([0.2, 0.3, 0]), np.array([0.2, 0.3, 0]), a0, a1]  # a point, first
    for _ in range(30):  # nearly parallel
        d = rng.normal(size=3)
        p = rng.normal(size=3)
        yield [p, p + d, p + rng.normal(0, 0.2, 3), p + rng.normal(0, 0.2, 3) + d * (1 + 1e-9)]


def test_segment_closest_points_match_the_oracles():
    k = kernels()
    rng = np.random.default_rng(7)
    for a0, a1, b0, b1 in _segment_cases(rng):
        s, t = k.segment_params(*a0, *a1, *b0, *b1)
        assert 0.0 <= s <= 1.0 and 0.0 <= t <= 1.0
        d = float(np.linalg.norm(a0 + s * (a1 - a0) - b0 - t * (b1 - b0)))
        exact = _exact_segment_distance(a0, a1, b0, b1)
        assert d == pytest.approx(exact, abs=1e-9), (a0, a1, b0, b1)
        assert d <= _grid_segment_distance(a0, a1, b0, b1) + 1e-12
        s2, t2 = k.segment_params(*b0, *b1, *a0, *a1)  # symmetric in its distance
        d2 = float(np.linalg.norm(b0 + s2 * (b1 - b0) - a0 - t2 * (a1 - a0)))
        assert d2 == pytest.approx(d, abs=1e-9)


def test_human_distances_match_a_numpy_oracle_with_mujocos_point_velocities():
    """Per human capsule: the surface distance to the closest link capsule and the largest
    closing speed, the robot point's velocity from MuJoCo's ``mj_jac``."""
    env = gym.make("CollabUR10e-v0", scenario="human_reach")
    env.reset(seed=0)
    u = env.unwrapped
    m, d = u.model, u.data
    k = kernels()
    rng = np.random.default_rng(3)
    for _ in range(20):
        d.qpos[:] = rng.uniform(-np.pi, np.pi, 6)
        d.qvel[:] = rng.uniform(-2, 2, 6)
        mujoco.mj_forward(m, d)
        caps = rng.normal([0.6, 0, 0.5], 0.5, (8, 2, 3))
        caps_vel = rng.normal(0, 1, (8, 2, 3))
        radii = rng.uniform(0.03, 0.15, 8)
        guiding = rng.random(8) < 0.3
        region = np.array([REGIONS.index(r) for r in CAPSULE_REGIONS])
        dist, speed, rdist = np.zeros(8), np.zeros(8), np.zeros(len(REGIONS))
        dmin, vmax = k.human_distances(
            d.geom_xpos, d.geom_xmat, u._table_geoms, u._table_half, u._table_radii,
            u._cap_bodies, u._cap_roots, d.subtree_com, d.cvel, caps, caps_vel, radii,
            region, guiding, dist, speed, rdist,
        )  # fmt: skip
        want_d, want_v = np.full(8, np.inf), np.full(8, -np.inf)
        for i, g in enumerate(u._table_geoms):
            c, a = d.geom_xpos[g], d.geom_xmat[g].reshape(3, 3)[:, 2] * u._table_half[i]
            for j in range(8):
                s, t = k.segment_params(*(c - a), *(c + a), *caps[j, 0], *caps[j, 1])
                p, q = c - a + 2 * s * a, caps[j, 0] + t * (caps[j, 1] - caps[j, 0])
                jacp = np.zeros((3, 6))
                mujoco.mj_jac(m, d, jacp, None, p, u._cap_bodies[i])
                v_rel = jacp @ d.qvel - ((1 - t) * caps_vel[j, 0] + t * caps_vel[j, 1])
                n = (q - p) / np.linalg.norm(q - p)
                want_d[j] = min(want_d[j], np.linalg.norm(q - p) - u._table_radii[i] - radii[j])
                want_v[j] = max(want_v[j], v_rel @ n)
        assert np.allclose(dist, want_d, atol=1e-12) and np.allclose(speed, want_v, atol=1e-9)
        counted = ~guiding
        assert dmin == pytest.approx(want_d[counted].min() if counted.any() else np.inf)
        assert vmax == pytest.approx(max(want_v[counted].max(), 0.0) if counted.any() else 0.0)
        for r, name in enumerate(REGIONS):
            sel = counted & (np.array(CAPSULE_REGIONS) == name)
            assert rdist[r] == pytest.approx(want_d[sel].min() if sel.any() else np.inf)


# ---------------------------------------------------------------------------------------------
# the record, info and the scenarios
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", HUMAN_SCENARIOS + OTHER_SCENARIOS)
def test_record_carries_the_person_with_the_documented_shapes(name):
    env = gym.make("CollabUR10e-v0", scenario=name)
    env.reset(seed=0)
    env.step(ZERO)
    s = env.unwrapped.robot_state()
    m = 8 if name in HUMAN_SCENARIOS else 0
    assert s.human_capsules.shape == (m, 2, 3) and s.human_capsules.dtype == np.float64
    assert s.human_capsule_vel.shape == (m, 2, 3) and s.human_capsule_vel.dtype == np.float64
    assert s.human_radii.shape == (m,) and s.human_radii.dtype == np.float64
    assert s.human_regions.shape == (m,) and s.human_regions.dtype.kind == "U"
    assert s.human_guiding.shape == (m,) and s.human_guiding.dtype == bool
    if m:
        assert s.human_regions.tolist() == list(CAPSULE_REGIONS)
        assert np.array_equal(s.human_radii, body_dimensions().capsule_radii)
        assert np.all(np.isfinite(s.human_capsules)) and np.all(np.isfinite(s.human_capsule_vel))
    c = s.copy()
    env.step(ZERO)
    assert c.human_capsules is not s.human_capsules
    assert [f for f in envs.collab_ur10e.HUMAN_FIELDS if not hasattr(s, f)] == []


def test_info_carries_the_person_metrics_and_cost_counts_them():
    env = gym.make("CollabUR10e-v0", scenario="human_walkby")
    _, info = env.reset(seed=1)  # passes within 0.11 m of the still robot at t ~ 3.4 s
    u = env.unwrapped
    seen_close = seen_cost = 0
    for _ in range(2500):
        _, _, _, _, info = env.step(ZERO)
        region = info["human_region_distance"]
        assert list(region) == list(REGIONS)
        assert info["human_distance"] == min(region.values())
        assert info["human_max_relative_speed"] >= 0.0
        near = info["human_distance"] < u.safety_distance
        far_obstacle = info["obstacle_distance"] >= u.safety_distance
        if far_obstacle:
            assert info["cost"] == float(near)
        seen_close += near
        seen_cost += info["cost"] > 0
    assert seen_close > 0 and seen_cost >= seen_close  # the walker passed within D_min
    for name in OTHER_SCENARIOS:  # no person: no human keys, the info as before
        _, info = gym.make("CollabUR10e-v0", scenario=name).reset(seed=0)
        assert not [
            k for k in info if k.startswith("human_") and k not in ("human_active", "human_force")
        ]


def test_the_closest_capsule_gives_the_region_and_closing_speed_of_the_closest_approach():
    env = gym.make("CollabUR10e-v0", scenario="human_walkby")
    env.reset(seed=1)
    u = env.unwrapped
    seen = set()
    for _ in range(2500):
        _, _, _, _, info = env.step(ZERO)
        region = info["human_closest_region"]
        assert info["human_region_distance"][region] == info["human_distance"]
        j = int(np.argmin(np.where(u._h_guiding, np.inf, u._h_dist)))
        assert info["human_closing_speed"] == max(u._h_speed[j], 0.0)
        assert 0.0 <= info["human_closing_speed"] <= info["human_max_relative_speed"]
        seen.add(region)
    assert len(seen) >= 2  # the walker's torso, arms and hands pass by in turn


def test_walker_closing_speed_is_its_walking_speed_towards_a_still_robot():
    """With the robot holding still, the closing speed is the person's own speed along the
    separation: at most the walking speed plus the arm swing's."""
    env = gym.make("CollabUR10e-v0", scenario="human_walkby")
    env.reset(seed=1)
    walk = env.unwrapped.scenario.person.base
    top = 0.0
    for _ in range(2200):
        _, _, _, _, info = env.step(ZERO)
        top = max(top, info["human_max_relative_speed"])
    assert 0.3 * walk.speed < top < walk.speed + 2 * math.pi * 1.0 * 0.16 + 0.05


def test_the_guiding_hand_is_the_operators_hand_in_human_collab():
    env = gym.make("CollabUR10e-v0", scenario="human_collab")
    env.reset(seed=0)
    u = env.unwrapped
    d = u.scenario.person.dims
    hand_mocap = u.data.mocap_pos[u._mocap["hand"]]
    held = 0
    for _ in range(2000):
        _, _, _, _, info = env.step(ZERO)
        s = u.robot_state()
        if info["human_active"]:
            a, b = s.human_capsules[4]
            grip = a + 0.5 * d.hand * (b - a) / np.linalg.norm(b - a)
            assert np.allclose(grip, hand_mocap, atol=1e-9)  # at the spring-damper's anchor
            assert s.human_guiding.tolist() == [False] * 3 + [True] * 2 + [False] * 3
            held += 1
    assert held > 100


@pytest.mark.parametrize("name", HUMAN_SCENARIOS)
def test_record_velocities_match_differences_of_the_record(name):
    """Central differences of the record's end points over two 2 ms steps (the robot held
    still) agree with its velocities, but at the grab and the release (the hand's speed jumps
    there: it grabs a tool, it lets go)."""
    env = gym.make("CollabUR10e-v0", scenario=name)
    env.reset(seed=1)
    u = env.unwrapped
    prev = []
    for _ in range(1200):
        env.step(ZERO)
        s = u.robot_state()
        prev.append((s.t, s.human_capsules.copy(), s.human_capsule_vel.copy()))
    events = [w.t_start for w in u.scenario.human.windows] + [
        w.t_end for w in u.scenario.human.windows
    ]
    for (t0, e0, _), (t1, _, v1), (t2, e2, _) in itertools.islice(
        zip(prev, prev[1:], prev[2:], strict=False), 0, None, 7
    ):
        if any(abs(t1 - te) < 0.01 for te in events):
            continue
        assert np.abs((e2 - e0) / (t2 - t0) - v1).max() < 2e-3, t1


@pytest.mark.parametrize("name", HUMAN_SCENARIOS)
def test_new_scenarios_are_seeded(name):
    def run(seed):
        env = gym.make("CollabUR10e-v0", scenario=name)
        env.reset(seed=seed)
        rng = np.random.default_rng(5)
        out = []
        for _ in range(300):
            obs, r, _, _, info = env.step(rng.uniform(-1, 1, 6).astype(np.float32))
            s = env.unwrapped.robot_state()
            out.append(
                np.concatenate(
                    [
                        obs,
                        [r, info["cost"], info["human_distance"]],
                        s.human_capsules.ravel(),
                        s.human_capsule_vel.ravel(),
                    ]
                )
            )
        return np.array(out)

    a, b = run(4), run(4)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, run(5))


def test_pickled_human_scenario_continues_the_same_trajectory():
    env = gym.make("CollabUR10e-v0", scenario="human_collab")
    env.reset(seed=3)
    for _ in range(500):  # into the reach before the first window
        env.step(ZERO)
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(200):
        a = env.step(ZERO)
        b = clone.step(ZERO)
        assert np.array_equal(a[0], b[0]) and a[4]["human_distance"] == b[4]["human_distance"]
        sa, sb = env.unwrapped.robot_state(), clone.unwrapped.robot_state()
        assert np.array_equal(sa.human_capsules, sb.human_capsules)


def test_rendering_draws_the_person():
    env = gym.make(
        "CollabUR10e-v0", scenario="human_reach", render_mode="rgb_array", width=160, height=120
    )
    env.reset(seed=0)
    frame = env.render()
    scene = env.unwrapped._renderer.scene
    kinds = [scene.geoms[i].type for i in range(scene.ngeom)][-8:]
    assert kinds == [mujoco.mjtGeom.mjGEOM_CAPSULE] * 8 and frame.shape == (120, 160, 3)
    # the physics has no geom of the person: the model is the same as without one
    assert env.unwrapped.model.ngeom == gym.make("CollabUR10e-v0").unwrapped.model.ngeom
    env.close()


# ---------------------------------------------------------------------------------------------
# the existing scenarios as they were
# ---------------------------------------------------------------------------------------------
def _checksums(scenario, seed, n=400):
    """Sums over n random steps of |observation|, |reward|, cost, |F/T|, the obstacle distance,
    |robot points| and |Jacobians| (the points' and the TCP's)."""
    env = gym.make("CollabUR10e-v0", scenario=scenario)
    rng = np.random.default_rng(seed + 100)
    obs, info = env.reset(seed=seed)
    sums = np.zeros(7)
    for _ in range(n):
        obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, 6).astype(np.float32))
        s = env.unwrapped.robot_state()
        sums += [
            np.abs(obs).sum(), abs(r), info["cost"], np.abs(info["ee_force"]).sum(),
            info["obstacle_distance"], np.abs(s.points).sum(),
            np.abs(s.point_jacobians).sum() + np.abs(s.J).sum(),
        ]  # fmt: skip
        if term or trunc:
            obs, info = env.reset()
    return sums


# The scenarios before the person, to rounding. A bit-exact digest of these steps, recorded at
# 490bdaa (before the person), held through e256135 on the machine it was recorded on, but its
# bits differ on another CPU with the same code and packages; so these sums, recorded at d97da50
# (whose scenarios matched 490bdaa's bit for bit there), are compared to 1e-7 relative. A change
# in a scenario's draw or in the dynamics moves them by far more. The F/T sum is noise (no
# operator in these 400 steps): the absolute tolerance covers it.
GOLDEN = {
    ("default", 0): [6526.514318916973, 193.16727636761794, 0.0, 7.629295043214569e-12,
                     360.2279768886657, 3029.8554266342626, 10018.210414228053],
    ("default", 1): [5981.988851690665, 164.25840730318782, 0.0, 7.135794674606195e-12,
                     190.55496732041675, 3185.9938107977155, 10280.227199105027],
    ("paper_guided", 0): [7264.429541723858, 153.15318193288, 0.0, 6.8353271634235884e-12,
                          924.5330361654566, 3213.089444575318, 10203.434099050448],
    ("paper_obstacle", 0): [6195.00104803759, 153.15318193288, 0.0, 6.8353271634235884e-12,
                            245.563547178698, 2913.6173631196425, 10034.962380707797],
}  # fmt: skip


@pytest.mark.parametrize("key", list(GOLDEN))
def test_existing_scenarios_reproduce_as_before_the_person(key):
    np.testing.assert_allclose(_checksums(*key), GOLDEN[key], rtol=1e-7, atol=1e-9)


def test_default_never_draws_a_person():
    for seed in range(20):
        sc = envs.make_scenario("default", np.random.default_rng(seed))
        assert sc.person is None
