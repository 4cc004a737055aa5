"""The filter's rows with the person (``filters.barriers.human_rows``, one compiled function for
:class:`HumanBarrier`, :class:`SSMBarrier`, :class:`PFLBarrier`, the compiled step and
``evaluate``): closest points against a brute-force oracle, dh/dq and dh/dt against finite
differences, the cut-off and the guiding hand, any number of capsules, the compiled step equal
to the objects' rows, the pass-through, and the filter without a person (or without the rows)
unchanged bit for bit."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from helpers import (
    Q_HOME,
    H,
    arm_near_robot,
    assert_same_step,
    human_record,
    numeric_dhdq,
    random_states,
    robot_capsules,
)

from filters import (
    FilterInputError,
    HumanBarrier,
    ObstacleBarrier,
    PFLBarrier,
    SafetyFilter,
    SSMBarrier,
)
from filters import iso15066 as iso
from filters.barriers import capsule_pair

BIG = 10.0  # a cut-off that takes every pair: the pairs do not change under a finite difference
SSM = (0.1, 0.3, 0.0, 0.05, 0.01)  # T_r, T_s, C, Z_d, Z_r
REGIONS = ("head", "torso", "upper_arm", "forearm", "hand")


def _case(seed: int, m: int = 3):
    rng = np.random.default_rng(seed)
    q = Q_HOME + rng.uniform(-0.5, 0.5, 6)
    caps, vel = arm_near_robot(q, rng, m)
    regions = [REGIONS[i] for i in rng.integers(0, 5, m)]
    return q, caps, vel, regions


def brute_distance(a0, a1, b0, b1, ra, rb, n: int = 801) -> float:
    """Surface distance of two capsules on a grid of n x n segment points (an upper bound)."""
    s = np.linspace(0.0, 1.0, n)[:, None]
    pa, pb = a0 + s * (a1 - a0), b0 + s * (b1 - b0)
    d = np.linalg.norm(pa[:, None, :] - pb[None, :, :], axis=2)
    return float(d.min()) - ra - rb


def oracle_distances(state) -> np.ndarray:
    """(m, c) surface distances, each pair minimised by scipy from the grid's best point."""
    from scipy.optimize import minimize

    rc, rr = state.robot_capsules, state.robot_capsule_radii
    hc, hr = state.human_capsules, state.human_radii
    out = np.zeros((hc.shape[0], rc.shape[0]))
    for j in range(hc.shape[0]):
        for i in range(rc.shape[0]):
            (a0, a1), (b0, b1) = rc[i], hc[j]

            def f(x, a0=a0, a1=a1, b0=b0, b1=b1):
                s, t = np.clip(x, 0.0, 1.0)
                return np.linalg.norm(a0 + s * (a1 - a0) - b0 - t * (b1 - b0))

            grid = np.linspace(0, 1, 21)
            x0 = min(((s, t) for s in grid for t in grid), key=f)
            res = minimize(f, x0, bounds=[(0, 1), (0, 1)], method="L-BFGS-B", tol=1e-14)
            out[j, i] = min(res.fun, f(x0)) - rr[i] - hr[j]
    return out


# ------------------------------------------------------------------------------------------
# geometry
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(4))
def test_capsule_distance_is_the_smallest_over_the_segments(seed):
    q, caps, vel, _ = _case(seed, 4)
    s = human_record(q, caps, vel)
    want = oracle_distances(s)
    for j in range(caps.shape[0]):
        for i in range(s.robot_capsules.shape[0]):
            d = capsule_pair(
                s.robot_capsules, s.robot_capsule_radii, i, caps, vel, s.human_radii, j
            )[0]
            assert d == pytest.approx(want[j, i], abs=1e-7)
            assert d <= brute_distance(*s.robot_capsules[i], *caps[j], 0.06, 0.05) + 1e-12


def test_capsule_distance_of_parallel_crossing_and_point_segments():
    rc, rr = np.array([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]]), np.array([0.0])
    cases = {
        "parallel, overlapping": ([[0.5, 0.3, 0.0], [1.5, 0.3, 0.0]], 0.3),
        "parallel, beyond the end": ([[1.4, 0.0, 0.4], [2.0, 0.0, 0.4]], math.hypot(0.4, 0.4)),
        "crossing at a distance": ([[0.5, -1.0, 0.2], [0.5, 1.0, 0.2]], 0.2),
        "a point": ([[-0.3, 0.4, 0.0], [-0.3, 0.4, 0.0]], 0.5),
    }
    for name, (seg, want) in cases.items():
        hc = np.array([seg])
        d = capsule_pair(rc, rr, 0, hc, np.zeros((1, 2, 3)), np.zeros(1), 0)[0]
        assert d == pytest.approx(want, abs=1e-12), name


# ------------------------------------------------------------------------------------------
# derivatives
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("cls", [HumanBarrier, SSMBarrier, PFLBarrier])
@pytest.mark.parametrize("seed", range(4))
def test_human_rows_gradient_matches_finite_differences(cls, seed):
    """dh/dq = -n^T J at the robot's closest point (the same for the three families: their h
    differ from d by terms that do not depend on q)."""
    q, caps, vel, regions = _case(seed)
    b = cls(cutoff=BIG, ssm=SSM)

    def make(qq):
        return human_record(qq, caps, vel, regions=regions)

    assert b.n_rows(make(q)) == 5 * caps.shape[0]
    ref = HumanBarrier(cutoff=BIG, guided_capsules=0, ssm=SSM)
    np.testing.assert_allclose(
        b.compute_jacobian(make(q)), numeric_dhdq(ref, make, q), rtol=1e-5, atol=1e-6
    )


@pytest.mark.parametrize("seed", range(4))
def test_human_rows_time_derivative_matches_finite_differences(seed):
    """dh/dt from the end points' velocities: h along caps(t) = caps + t vel at fixed q; SSM's
    and PFL's rows take the person's approach only, min(0, dh/dt)."""
    q, caps, vel, regions = _case(seed)
    s = human_record(q, caps, vel, regions=regions)
    b = HumanBarrier(cutoff=BIG, guided_capsules=0)
    hp = b.compute_barrier(human_record(q, caps + H * vel, vel, regions=regions))
    hm = b.compute_barrier(human_record(q, caps - H * vel, vel, regions=regions))
    fd = (hp - hm) / (2 * H)
    np.testing.assert_allclose(b.compute_time_derivative(s), fd, rtol=1e-5, atol=1e-6)
    for cls in (SSMBarrier, PFLBarrier):
        got = cls(cutoff=BIG, guided_capsules=0, ssm=SSM).compute_time_derivative(s)
        np.testing.assert_allclose(got, np.minimum(fd, 0.0), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("seed", range(3))
def test_ssm_row_keeps_the_protective_separation_distance(seed):
    """h_ssm = d - (v_h (T_r + T_s) + C + Z_d + Z_r), v_h the capsule's fastest end; the row is
    min(0, dd/dt) + dh/dq q_dot + h / (T_r + T_s / 2) >= 0, so an admissible q_dot keeps
    d >= S_p(v_h, v_r) with v_r the robot's speed towards the person."""
    q, caps, vel, regions = _case(seed)
    s = human_record(q, caps, vel, regions=regions)
    human = HumanBarrier(cutoff=BIG, guided_capsules=0, ssm=SSM)
    ssm = SSMBarrier(cutoff=BIG, guided_capsules=0, ssm=SSM)
    d = human.compute_barrier(s) + human.D_min  # (m * c,), j-major
    v_h = np.repeat(np.linalg.norm(vel, axis=2).max(axis=1), 5)
    S = v_h * (0.1 + 0.3) + 0.0 + 0.05 + 0.01
    np.testing.assert_allclose(ssm.compute_barrier(s), d - S, rtol=1e-12, atol=1e-12)
    G, rhs = ssm.compute_qp_inequalities(s)
    np.testing.assert_allclose(
        rhs, ssm.compute_time_derivative(s) + (d - S) / 0.25, rtol=1e-12, atol=1e-12
    )
    # a q_dot on the rows' boundary: d = S_p exactly with v_r = G q_dot (the robot's approach)
    rng = np.random.default_rng(seed)
    for r in range(G.shape[0]):
        qd = rng.normal(size=6)
        qd *= rhs[r] / (G[r] @ qd)
        v_r = G[r] @ qd
        approach = min(0.0, ssm.compute_time_derivative(s)[r])
        S_p = iso.protective_separation(v_h[r], v_r - approach, *SSM)
        assert d[r] == pytest.approx(S_p, abs=1e-9)


@pytest.mark.parametrize("seed", range(3))
def test_pfl_row_bounds_the_closing_speed_by_the_regions_speed_limit(seed):
    """-dd/dq q_dot <= v_max(region) + min(0, dd/dt): at the bound, the closing speed of the two
    closest points is v_max and the energy 1/2 mu v^2 that of Annex A's limit."""
    q, caps, vel, regions = _case(seed)
    s = human_record(q, caps, vel, regions=regions)
    b = PFLBarrier(cutoff=BIG, guided_capsules=0)
    lim = iso.region_limits()
    v_max = np.repeat([lim[r][2] for r in regions], 5)
    G, rhs = b.compute_qp_inequalities(s)
    approach = b.compute_time_derivative(s)
    np.testing.assert_allclose(rhs, approach + v_max, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(b.compute_barrier(s), v_max)
    # the closing speed of a q_dot at the bound, by finite differences of d along q + t q_dot
    human = HumanBarrier(cutoff=BIG, guided_capsules=0)
    rng = np.random.default_rng(seed)
    qd = rng.normal(size=6)
    for r in range(3):
        qd_r = qd * rhs[r] / (G[r] @ qd)
        t = 1e-6
        dp = human.compute_barrier(human_record(q + t * qd_r, caps + t * vel, vel))[r]
        dm = human.compute_barrier(human_record(q - t * qd_r, caps - t * vel, vel))[r]
        closing = -(dp - dm) / (2 * t)
        human_part = human.compute_time_derivative(s)[r]
        assert closing == pytest.approx(v_max[r] + approach[r] - human_part, abs=1e-5)
        region = regions[r // 5]
        E, mu, _ = lim[region]
        assert 0.5 * mu * v_max[r] ** 2 == pytest.approx(E, rel=1e-12)


def test_pfl_options_replace_annex_a_speeds_and_apply_the_pressure_limit():
    q, caps, vel, _ = _case(0, 2)
    s = human_record(q, caps, vel, regions=["hand", "torso"])
    b = PFLBarrier(cutoff=BIG, guided_capsules=0, speed_limits={"hand": 0.2})
    np.testing.assert_allclose(
        b.compute_barrier(s), [0.2] * 5 + [iso.region_limits()["torso"][2]] * 5
    )
    small = PFLBarrier(cutoff=BIG, guided_capsules=0, contact_area=1e-4)
    assert small.compute_barrier(s)[-1] == pytest.approx(
        iso.region_limits(contact_area=1e-4)["torso"][2]
    )
    assert small.compute_barrier(s)[-1] < b.compute_barrier(s)[-1]


def test_unknown_region_in_the_record_is_an_input_error():
    q, caps, vel, _ = _case(1, 1)
    s = human_record(q, caps, vel, regions=["tail"])
    with pytest.raises(FilterInputError, match="'tail'"):
        PFLBarrier(cutoff=BIG).compute_barrier(s)
    with pytest.raises(ValueError, match="unknown body region 'tail'"):
        SafetyFilter(pfl=True).step(s, np.zeros(6))


# ------------------------------------------------------------------------------------------
# which pairs get rows
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(4))
def test_only_pairs_within_the_cut_off_get_rows(seed):
    q, caps, vel, _ = _case(seed, 6)
    caps = caps + np.random.default_rng(seed).uniform(-0.4, 0.4, (6, 1, 3))  # some far away
    s = human_record(q, caps, vel)
    d = oracle_distances(s)  # (m, c)
    for cutoff in (0.05, 0.2, 0.5):
        b = HumanBarrier(D_min=0.25, cutoff=cutoff, guided_capsules=0)
        inside = d < 0.25 + cutoff
        assert b.n_rows(s) == int(inside.sum())
        np.testing.assert_allclose(
            np.sort(b.compute_barrier(s)), np.sort(d[inside] - 0.25), atol=1e-7
        )
        h, dist, _, count = b.minima(s)
        assert count == inside.sum()
        assert dist == (pytest.approx(d[inside].min(), abs=1e-7) if count else math.inf)


def test_the_guiding_capsules_have_no_rows_or_none_with_the_tool_end():
    q = Q_HOME
    rc, _, _ = robot_capsules(q)
    tip = rc[-1, 1]  # the flange: the guiding hand holds it
    caps = np.array([[tip + [0.0, 0.0, 0.06], tip + [0.0, 0.0, 0.16]]] * 2)
    s = human_record(q, caps, guiding=[True, False])
    d = oracle_distances(s)
    inside = d < 0.55
    assert HumanBarrier(cutoff=0.3).n_rows(s) == int(inside[1].sum())  # the operator: none
    b = HumanBarrier(cutoff=0.3, guided_capsules=2)
    assert b.n_rows(s) == int(inside[0, :3].sum() + inside[1].sum()) < int(inside.sum())
    assert HumanBarrier(cutoff=0.3, guided_capsules=0).n_rows(s) == int(inside.sum())


@pytest.mark.parametrize("m", [0, 1, 8, 24])
def test_any_number_of_capsules_gets_its_rows_in_the_filter(m):
    """The rows grow in blocks as pairs come within the cut-off (the problem packed again):
    every row holds at the answer."""
    rng = np.random.default_rng(m)
    caps, vel = arm_near_robot(Q_HOME, rng, m, spread=0.3) if m else (np.zeros((0, 2, 3)),) * 2
    s = human_record(Q_HOME, caps, 0.1 * vel, regions=["hand"] * m)
    f = SafetyFilter(ssm=True, pfl=True)
    u = f.step(s, rng.uniform(-1, 1, 6))
    r = f.last_report
    assert r.qp_status == "solved" and np.isfinite(u).all()
    n_pairs = HumanBarrier(cutoff=0.3).n_rows(s) if m else 0
    names = {name for name, _, _ in f._assembler.layout.families}
    if n_pairs:
        assert {"human", "ssm", "pfl"} <= names
        assert f._h_cap >= n_pairs and f._h_cap % 4 == 0
    assert r.max_residual <= f.config.residual_tol


# ------------------------------------------------------------------------------------------
# the filter
# ------------------------------------------------------------------------------------------
class _Obstacle(ObstacleBarrier):
    """Another class: the filter writes every row from the objects (the general path)."""


def _moving_person(seed: int, steps: int, m: int = 4):
    rng = np.random.default_rng(seed)
    caps, vel = arm_near_robot(Q_HOME, rng, m, spread=0.4)
    q = Q_HOME.copy()
    for k in range(steps):
        q = q + rng.normal(0, 0.01, 6)
        c = caps + k * 0.002 * vel
        yield (
            human_record(q, c, vel, regions=["forearm", "hand", "torso", "head"][:m], t=k * 0.002),
            rng.uniform(-2, 2, 6),
        )


@pytest.mark.parametrize("options", [{}, {"ssm": True}, {"pfl": True}, {"ssm": True, "pfl": True}])
def test_compiled_step_equals_the_rows_of_the_objects(options):
    fast = SafetyFilter(**options)
    ref = SafetyFilter(**options)
    ref.barriers["obstacle"] = _Obstacle(ref.config.xi_s, ref.config.D_min)
    seen = 0
    for state, u in _moving_person(3, 60):
        u_f, u_r = fast.step(state, u), ref.step(state, u)
        assert_same_step(fast, ref, u_f, u_r)
        assert fast.last_report.cbf == pytest.approx(ref.last_report.cbf)
        seen += fast._h_cap > 0
        # evaluate: the same compiled minima
        cbf, viol, cost, _ = fast.evaluate(state)
        assert cbf["human"] == pytest.approx(fast.last_report.cbf["human"], rel=1e-12)
    assert seen > 0  # the human rows were in the problem


def test_a_safe_command_far_from_the_person_comes_back_unchanged():
    rng = np.random.default_rng(0)
    caps, vel = arm_near_robot(Q_HOME, rng, 8)
    caps = caps + np.array([3.0, 0.0, 0.0])  # 3 m away, walking
    f = SafetyFilter(ssm=True, pfl=True)
    for k in range(5):
        s = human_record(Q_HOME, caps, vel, regions=["hand"] * 8, t=k * 0.002)
        u = rng.uniform(-0.2, 0.2, 6)
        np.testing.assert_allclose(f.step(s, u), u, rtol=1e-14, atol=1e-16)  # the QP's rounding
        assert not f.last_report.intervened and f.last_report.qp_status == "solved"
        assert f.last_report.cbf["human"] == f.config.human_cutoff  # no pair within the cut-off


def test_a_command_into_the_person_is_stopped_by_the_rows():
    """A person's forearm 0.30 m from the robot's forearm capsule (h = 0.05 m) and a command
    driving into it: the human row holds at the answer (dh/dq q_dot >= -alpha h)."""
    q = Q_HOME
    rc, rj, _ = robot_capsules(q)
    mid = 0.5 * (rc[1, 0] + rc[1, 1])
    axis = rc[1, 1] - rc[1, 0]
    n = np.cross(axis, [0.0, 0.0, 1.0])
    n /= np.linalg.norm(n)
    a = mid + n * (0.06 + 0.05 + 0.30)
    caps = np.array(
        [[a - 0.1 * axis / np.linalg.norm(axis), a + 0.1 * axis / np.linalg.norm(axis)]]
    )
    s = human_record(q, caps)
    Jm = 0.5 * (rj[1, 0] + rj[1, 1])
    u = np.linalg.lstsq(Jm, 2.0 * n, rcond=None)[0]  # 2 m/s into the person
    f = SafetyFilter()
    q_safe = f.step(s, np.clip(u, -2, 2))
    b = HumanBarrier(f.config.human_D_min)
    G, rhs = b.compute_qp_inequalities(s)
    # soft rows (slack weight 1e6 against W = 1): held up to the slack, ~1e-5 here
    assert (G @ q_safe <= rhs + 1e-4).all()
    assert 0.0 < f.last_report.slack["human"] < 1e-4
    assert f.last_report.intervened
    assert f.last_report.cbf["human"] <= 0.05 + 1e-9


def test_without_a_person_or_without_the_rows_the_filter_is_unchanged_bit_for_bit():
    on, off = SafetyFilter(), SafetyFilter(human_D_min=None)
    for state, u in random_states(5, 80):
        np.testing.assert_array_equal(on.step(state, u), off.step(state, u))
        r1, r2 = on.last_report, off.last_report
        assert r1.cbf == r2.cbf and r1.violation == r2.violation and r1.slack == r2.slack
        assert "human" not in r1.cbf
    # a person in the record, the rows off: the same as without the person
    plain, person = SafetyFilter(human_D_min=None), SafetyFilter(human_D_min=None)
    for state, u in _moving_person(1, 30):
        bare = dataclasses.replace(state, human_capsules=None)
        np.testing.assert_array_equal(plain.step(bare, u), person.step(state, u))


def test_violation_and_cost_count_the_person_closer_than_D_min():
    q = Q_HOME
    rc, _, _ = robot_capsules(q)
    touching = np.array([[rc[1, 0] + [0.0, 0.0, 0.2], rc[1, 1] + [0.0, 0.0, 0.2]]])
    f = SafetyFilter()
    cbf, viol, cost, _ = f.evaluate(human_record(q, touching))
    assert viol["human"] and cost == 1.0 and cbf["human"] < 0
    far = touching + [0.0, 0.0, 2.0]
    cbf, viol, cost, _ = f.evaluate(human_record(q, far))
    assert not viol["human"] and cost == 0.0 and cbf["human"] == f.config.human_cutoff


def test_malformed_human_fields_raise():
    q, caps, vel, _ = _case(0, 2)
    s = human_record(q, caps, vel)
    f = SafetyFilter()
    with pytest.raises(FilterInputError, match="human"):
        f.step(dataclasses.replace(s, human_capsule_vel=np.zeros((3, 2, 3))), np.zeros(6))
    with pytest.raises(FilterInputError, match="robot_capsules"):
        f.step(dataclasses.replace(s, robot_capsules=None), np.zeros(6))
    bad = s.human_capsules.copy()
    bad[0, 0, 0] = np.nan
    f.step(dataclasses.replace(s, human_capsules=bad), np.zeros(6))
    assert f.last_report.qp_status == "non_finite_state: human_capsules"
