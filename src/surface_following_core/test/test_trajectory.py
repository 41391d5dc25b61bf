"""Tests of the CDABC desired trajectory (paper Fig. 3) and its re-projection."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from surface_following_core import kinematics
from surface_following_core.constraint import Wall, constraint_state
from surface_following_core.errors import ConfigError, NonFiniteError, ReachError, SingularityError
from surface_following_core.params import ArmParams
from surface_following_core.trajectory import (
    CdabcTrajectory,
    TrajectoryConfig,
    TrajectorySample,
    project_onto_wall,
)


def beta_from_masses() -> tuple[float, float, float]:
    """``(p1, p2, p3)`` of a 9 kg link 1 and a 2.8 kg link 2 body carrying a 1 kg tool.

    Both links are uniform rods (I = m l^2 / 12 about the COM); the tool (F/T sensor and tip)
    is a point mass at the tip, lumped into link 2 as params.py prescribes.
    """
    l1, l2 = 0.40, 0.35
    m1, m2_body, m_tool = 9.0, 2.8, 1.0
    i1 = m1 * l1**2 / 12.0
    m2 = m2_body + m_tool
    lc2 = (m2_body * l2 / 2.0 + m_tool * l2) / m2
    i2 = m2_body * l2**2 / 12.0 + m2_body * (l2 / 2.0 - lc2) ** 2 + m_tool * (l2 - lc2) ** 2
    p2 = i2 + m2 * lc2**2
    p1 = i1 + m1 * (l1 / 2.0) ** 2 + p2 + m2 * l1**2
    p3 = m2 * l1 * lc2
    return (p1, p2, p3)


ARM = ArmParams(link1_length_m=0.40, link2_length_m=0.35, beta=beta_from_masses())
WALL = Wall(d_m=0.55, alpha_rad=0.0)
CFG = TrajectoryConfig()
TRAJ = CdabcTrajectory(CFG, ARM, WALL)
ZETA = 0.005
ACTUAL = WALL.shifted_towards_robot(ZETA)
MAX_JOINT_SPEED_RAD_S = 3.0 * 2.0 * math.pi  # 3 rev/s
TORQUE_LIMITS_NM = (245.0, 40.0)
PRESS_N = 45.0


def span(traj: CdabcTrajectory, segment: str, cycle: int) -> tuple[float, float]:
    for item in traj.segment_times:
        if item.segment == segment and item.cycle == cycle:
            return item.start_s, item.end_s
    raise AssertionError(f"no span {segment} in cycle {cycle}")


def arrival_at_a(traj: CdabcTrajectory, cycle: int) -> float:
    return span(traj, "AB", cycle)[0]


def knot_times(traj: CdabcTrajectory) -> list[float]:
    """Every segment boundary, plus the end of the dwell at A inside each AB."""
    times = {item.start_s for item in traj.segment_times}
    times |= {item.end_s for item in traj.segment_times}
    for cycle in range(traj.config.cycles):
        times.add(arrival_at_a(traj, cycle) + traj.config.a_dwell_s)
    return sorted(times)


def state_arrays(sample: TrajectorySample) -> list[np.ndarray]:
    return [sample.x, sample.xd, sample.xdd, sample.q, sample.qd, sample.qdd]


def interior_times(traj: CdabcTrajectory, count: int, margin_s: float) -> np.ndarray:
    """``count`` times spread over the run, each at least ``margin_s`` from every knot."""
    knots = np.array(knot_times(traj))
    times = np.linspace(0.0, traj.duration_s, count) + 0.0123
    times = times[times < traj.duration_s]
    keep = np.min(np.abs(times[:, None] - knots[None, :]), axis=1) > margin_s
    return times[keep]


def normal_acceleration(wall: Wall, sample: TrajectorySample) -> float:
    """``n^T (J qdd + Jdot qd)`` from the joint-space state."""
    jac = kinematics.jacobian(ARM, sample.q)
    jac_dot = kinematics.jacobian_dot(ARM, sample.q, sample.qd)
    return float(wall.normal @ (jac @ sample.qdd + jac_dot @ sample.qd))


def paper_regressor(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    """The 2-link regressor printed in the paper's Section 4.1."""
    c2, s2 = math.cos(q[1]), math.sin(q[1])
    return np.array(
        [
            [qdd[0], qdd[1], c2 * (2 * qdd[0] + qdd[1]) - s2 * qd[1] * (2 * qd[0] + qd[1])],
            [0.0, qdd[0] + qdd[1], qdd[0] * c2 + qd[0] ** 2 * s2],
        ]
    )


# --- timing and labels -------------------------------------------------------------------


def test_duration_is_cycles_times_sum_of_segment_times() -> None:
    cycle = 0.5 + 1.0 + 0.8 + 0.3 + 1.5 + 0.8
    assert TRAJ.cycle_duration_s == pytest.approx(cycle)
    assert TRAJ.duration_s == pytest.approx(3 * cycle)
    spans = TRAJ.segment_times
    assert [s.segment for s in spans[:5]] == ["REST", "CD", "DA", "AB", "BC"]
    assert len(spans) == 15
    for before, after in itertools.pairwise(spans):
        assert after.start_s == pytest.approx(before.end_s)
    assert spans[-1].end_s == pytest.approx(TRAJ.duration_s)


def test_labels_name_the_segment_cycle_and_wall_contact() -> None:
    for item in TRAJ.segment_times:
        sample = TRAJ.sample(0.5 * (item.start_s + item.end_s))
        assert sample.segment == item.segment
        assert sample.cycle == item.cycle
        assert sample.on_wall is (item.segment == "AB")
    dwell = TRAJ.sample(arrival_at_a(TRAJ, 1) + 0.5 * CFG.a_dwell_s)
    assert (dwell.segment, dwell.cycle, dwell.on_wall) == ("AB", 1, True)
    before = TRAJ.sample(-1.0)
    after = TRAJ.sample(TRAJ.duration_s + 1.0)
    assert (before.segment, before.cycle, before.on_wall) == ("REST", 0, False)
    assert (after.segment, after.cycle, after.on_wall) == ("REST", 2, False)


def test_rest_holds_c_and_zero_rest_has_no_rest_span() -> None:
    c = np.array([0.55 - 0.06, 0.09])
    for t in (-1.0, 0.0, 0.25, TRAJ.cycle_duration_s + 0.1, TRAJ.duration_s + 1.0):
        sample = TRAJ.sample(t)
        np.testing.assert_allclose(sample.x, c, atol=1e-15)
        np.testing.assert_allclose(sample.xd, 0.0, atol=1e-15)
        np.testing.assert_allclose(sample.qd, 0.0, atol=1e-15)
    no_rest = CdabcTrajectory(dataclasses.replace(CFG, rest_s=0.0), ARM, WALL)
    assert "REST" not in {s.segment for s in no_rest.segment_times}
    assert no_rest.sample(0.0).segment == "CD"
    assert no_rest.sample(-0.1).segment == "REST"


def test_cycles_repeat_exactly() -> None:
    period = TRAJ.cycle_duration_s
    for t in np.linspace(0.0, period, 97)[:-1]:
        first = TRAJ.sample(t)
        for k in (1, 2):
            later = TRAJ.sample(t + k * period)
            assert later.cycle == k
            assert later.segment == first.segment
            for a, b in zip(state_arrays(first), state_arrays(later), strict=True):
                np.testing.assert_allclose(a, b, atol=1e-9)


# --- geometry ----------------------------------------------------------------------------


def test_knots_sit_at_the_configured_points() -> None:
    n, t = WALL.normal, WALL.tangent
    origin = np.array([WALL.d_m, 0.0])
    expected = {
        "CD": origin + 0.09 * t - 0.06 * n,  # C
        "DA": origin - 0.09 * t - 0.06 * n,  # D
        "AB": origin - 0.09 * t,  # A
        "BC": origin + 0.09 * t,  # B
    }
    for segment, point in expected.items():
        start = span(TRAJ, segment, 1)[0]
        np.testing.assert_allclose(TRAJ.sample(start).x, point, atol=1e-15)
    np.testing.assert_allclose(TRAJ.sample(span(TRAJ, "BC", 1)[1]).x, expected["CD"], atol=1e-15)


def test_joint_angles_reproduce_the_cartesian_path() -> None:
    for t in np.linspace(-0.1, TRAJ.duration_s + 0.1, 301):
        sample = TRAJ.sample(t)
        np.testing.assert_allclose(kinematics.forward(ARM, sample.q), sample.x, atol=1e-12)
        jac = kinematics.jacobian(ARM, sample.q)
        np.testing.assert_allclose(jac @ sample.qd, sample.xd, atol=1e-12)
        jac_dot = kinematics.jacobian_dot(ARM, sample.q, sample.qd)
        np.testing.assert_allclose(jac @ sample.qdd + jac_dot @ sample.qd, sample.xdd, atol=1e-11)
        assert sample.q[1] > 0.0  # default elbow "right"


def test_left_elbow_branch_gives_negative_q2_on_the_same_path() -> None:
    left = CdabcTrajectory(dataclasses.replace(CFG, elbow="left"), ARM, WALL)
    for t in np.linspace(0.0, left.duration_s, 101):
        a, b = TRAJ.sample(t), left.sample(t)
        assert b.q[1] < 0.0
        np.testing.assert_allclose(b.x, a.x, atol=1e-15)
        np.testing.assert_allclose(kinematics.forward(ARM, b.q), a.x, atol=1e-12)
        np.testing.assert_allclose(kinematics.jacobian(ARM, b.q) @ b.qd, a.xd, atol=1e-12)


# --- smoothness --------------------------------------------------------------------------


@pytest.mark.parametrize("traj", [TRAJ, TRAJ.reprojected(ACTUAL, TRAJ.wall_crossing(ZETA).time_s)])
def test_state_is_continuous_across_every_knot(traj: CdabcTrajectory) -> None:
    for t in knot_times(traj):
        before, after = traj.sample(t - 1e-9), traj.sample(t + 1e-9)
        for a, b in zip(state_arrays(before), state_arrays(after), strict=True):
            np.testing.assert_allclose(a, b, atol=1e-7)


def test_velocity_and_acceleration_are_derivatives_between_knots() -> None:
    h = 1e-5
    for t in interior_times(TRAJ, 1500, margin_s=1e-4):
        lo, mid, hi = TRAJ.sample(t - h), TRAJ.sample(t), TRAJ.sample(t + h)
        np.testing.assert_allclose((hi.x - lo.x) / (2 * h), mid.xd, atol=1e-8)
        np.testing.assert_allclose((hi.xd - lo.xd) / (2 * h), mid.xdd, atol=1e-7)
        np.testing.assert_allclose((hi.q - lo.q) / (2 * h), mid.qd, atol=1e-7)
        np.testing.assert_allclose((hi.qd - lo.qd) / (2 * h), mid.qdd, atol=1e-6)


def test_state_is_c2_at_knots_by_finite_differences() -> None:
    h = 1e-5
    for t in knot_times(TRAJ):
        lo, mid, hi = TRAJ.sample(t - h), TRAJ.sample(t), TRAJ.sample(t + h)
        np.testing.assert_allclose((hi.q - lo.q) / (2 * h), mid.qd, atol=1e-7)
        # The jerk jumps at a knot, so the centred difference of qd is only O(h) accurate.
        np.testing.assert_allclose((hi.qd - lo.qd) / (2 * h), mid.qdd, atol=1e-3)
        np.testing.assert_allclose((hi.xd - lo.xd) / (2 * h), mid.xdd, atol=1e-3)


# --- wall contact ------------------------------------------------------------------------


@pytest.mark.parametrize("alpha", [0.0, 0.2, -0.15])
def test_tip_lands_at_a_with_zero_normal_velocity_and_acceleration(alpha: float) -> None:
    wall = Wall(d_m=0.55, alpha_rad=alpha)
    traj = CdabcTrajectory(CFG, ARM, wall)
    for cycle in range(CFG.cycles):
        t_a = arrival_at_a(traj, cycle)
        # 1 ns away from A the DA jerk (60 L / T^3 = 7 m/s^3) leaves ~7e-9 m/s^2.
        for dt, acc_tol in ((-1e-9, 2e-8), (0.0, 1e-12), (1e-9, 2e-8)):
            sample = traj.sample(t_a + dt)
            assert wall.phi(kinematics.forward(ARM, sample.q)) == pytest.approx(0.0, abs=1e-12)
            state = constraint_state(ARM, wall, sample.q, sample.qd)
            assert state.phi_dot_mps == pytest.approx(0.0, abs=1e-12)
            assert normal_acceleration(wall, sample) == pytest.approx(0.0, abs=acc_tol)
        approach = traj.sample(t_a - 0.3)
        assert approach.segment == "DA"
        assert wall.phi(approach.x) < -1e-3
        assert float(wall.normal @ approach.xd) > 1e-3


@pytest.mark.parametrize("alpha", [0.0, 0.2])
def test_phi_and_normal_motion_vanish_along_ab(alpha: float) -> None:
    wall = Wall(d_m=0.55, alpha_rad=alpha)
    traj = CdabcTrajectory(CFG, ARM, wall)
    start, end = span(traj, "AB", 1)
    tangential_speeds = []
    for t in np.linspace(start, end, 200, endpoint=False):
        sample = traj.sample(t)
        assert sample.on_wall
        assert wall.phi(kinematics.forward(ARM, sample.q)) == pytest.approx(0.0, abs=1e-12)
        state = constraint_state(ARM, wall, sample.q, sample.qd)
        np.testing.assert_allclose(state.P @ sample.qd, 0.0, atol=1e-12)
        assert normal_acceleration(wall, sample) == pytest.approx(0.0, abs=1e-9)
        tangential_speeds.append(state.tangential_velocity_mps)
    # A -> B covers b_along - a_along = 0.18 m in 1.5 s: peak 1.875 L / T.
    assert max(tangential_speeds) == pytest.approx(1.875 * 0.18 / 1.5, rel=1e-3)


def test_joint_speed_and_torque_stay_within_the_motor_limits() -> None:
    beta = np.array(ARM.beta)
    peak_speed = 0.0
    peak_torque = np.zeros(2)
    for t in np.linspace(0.0, TRAJ.duration_s, 4001):
        sample = TRAJ.sample(t)
        torque = paper_regressor(sample.q, sample.qd, sample.qdd) @ beta
        if sample.on_wall:
            torque = torque + kinematics.jacobian(ARM, sample.q).T @ WALL.normal * PRESS_N
        peak_speed = max(peak_speed, float(np.max(np.abs(sample.qd))))
        peak_torque = np.maximum(peak_torque, np.abs(torque))
    assert peak_speed < MAX_JOINT_SPEED_RAD_S
    assert peak_torque[0] < TORQUE_LIMITS_NM[0]
    assert peak_torque[1] < TORQUE_LIMITS_NM[1]
    # The inertial part is not negligible: the check is not vacuous.
    assert peak_speed > 0.3


# --- impact speed ------------------------------------------------------------------------


def test_wall_crossing_matches_the_sampled_approach() -> None:
    crossing = TRAJ.wall_crossing(ZETA, cycle=1)
    # Independent: bisect the sampled trajectory for phi_actual = 0 inside DA of cycle 1.
    low, high = span(TRAJ, "DA", 1)
    for _ in range(60):
        mid = 0.5 * (low + high)
        if ACTUAL.phi(TRAJ.sample(mid).x) < 0.0:
            low = mid
        else:
            high = mid
    assert crossing.time_s == pytest.approx(low, abs=1e-9)
    sample = TRAJ.sample(crossing.time_s)
    assert crossing.normal_speed_mps == pytest.approx(float(WALL.normal @ sample.xd), rel=1e-7)
    assert TRAJ.wall_crossing(0.0).normal_speed_mps == pytest.approx(0.0, abs=1e-12)
    assert TRAJ.wall_crossing(0.0).time_s == pytest.approx(arrival_at_a(TRAJ, 0))


def test_shorter_approach_gives_proportionally_faster_impact() -> None:
    fast = CdabcTrajectory(dataclasses.replace(CFG, da_duration_s=0.4), ARM, WALL)
    slow_speed = TRAJ.wall_crossing(ZETA).normal_speed_mps
    assert fast.wall_crossing(ZETA).normal_speed_mps == pytest.approx(2.0 * slow_speed)
    # Crossing u = 1 - tau before A solves sigma(u) = zeta / standoff; v = 30 u^2 (1-u)^2 L / T.
    roots = np.roots([6.0, -15.0, 10.0, 0.0, 0.0, -ZETA / 0.06])
    (u,) = [r.real for r in roots if abs(r.imag) < 1e-12 and 0.0 < r.real < 1.0]
    assert slow_speed == pytest.approx(30 * u**2 * (1 - u) ** 2 * 0.06 / 0.8, rel=1e-9)
    assert TRAJ.wall_crossing(ZETA).time_s == pytest.approx(arrival_at_a(TRAJ, 0) - 0.8 * u)


# --- re-projection -----------------------------------------------------------------------


def impact_time(traj: CdabcTrajectory = TRAJ, cycle: int = 0) -> float:
    return traj.wall_crossing(ZETA, cycle).time_s


def test_reprojection_puts_the_contact_on_the_actual_wall() -> None:
    t_i = impact_time()
    re = TRAJ.reprojected(ACTUAL, t_i)
    _, end = span(re, "AB", 0)
    for t in np.linspace(t_i, end, 300, endpoint=False):
        sample = re.sample(t)
        assert sample.on_wall
        assert ACTUAL.phi(kinematics.forward(ARM, sample.q)) == pytest.approx(0.0, abs=1e-12)
        state = constraint_state(ARM, ACTUAL, sample.q, sample.qd)
        np.testing.assert_allclose(state.P @ sample.qd, 0.0, atol=1e-12)
        assert normal_acceleration(ACTUAL, sample) == pytest.approx(0.0, abs=1e-9)
    # The nominal AB lies 5 mm inside the actual wall.
    assert ACTUAL.phi(TRAJ.sample(0.5 * (t_i + end)).x) == pytest.approx(ZETA, abs=1e-12)


def test_reprojection_keeps_the_past_and_the_tangential_motion() -> None:
    t_i = impact_time()
    re = TRAJ.reprojected(ACTUAL, t_i)
    for t in np.linspace(0.0, t_i, 50, endpoint=False):
        for a, b in zip(state_arrays(TRAJ.sample(t)), state_arrays(re.sample(t)), strict=True):
            np.testing.assert_array_equal(a, b)
    before, after = TRAJ.sample(t_i - 1e-9), re.sample(t_i + 1e-9)
    tangent = WALL.tangent
    for a, b in ((before.x, after.x), (before.xd, after.xd), (before.xdd, after.xdd)):
        assert float(tangent @ a) == pytest.approx(float(tangent @ b), abs=1e-8)
    assert float(WALL.normal @ before.xd) > 0.01  # approaching at impact ...
    assert float(WALL.normal @ after.xd) == pytest.approx(0.0, abs=1e-15)  # ... then stopped
    assert (before.on_wall, after.on_wall, after.segment) == (False, True, "DA")


def test_reprojected_samples_equal_project_onto_wall_of_nominal_samples() -> None:
    t_i = impact_time()
    re = TRAJ.reprojected(ACTUAL, t_i)
    _, end = span(re, "AB", 0)
    for t in np.linspace(t_i, end, 60, endpoint=False):
        projected = project_onto_wall(TRAJ.sample(t), ARM, ACTUAL)
        sample = re.sample(t)
        for a, b in zip(state_arrays(projected), state_arrays(sample), strict=True):
            np.testing.assert_allclose(a, b, atol=1e-12)
        assert (projected.segment, projected.cycle, projected.on_wall) == (
            sample.segment,
            sample.cycle,
            True,
        )


def test_project_onto_wall_removes_only_the_normal_components() -> None:
    free = TRAJ.sample(0.5 * sum(span(TRAJ, "CD", 0)))
    projected = project_onto_wall(free, ARM, ACTUAL)
    assert ACTUAL.phi(kinematics.forward(ARM, projected.q)) == pytest.approx(0.0, abs=1e-12)
    state = constraint_state(ARM, ACTUAL, projected.q, projected.qd)
    np.testing.assert_allclose(state.P @ projected.qd, 0.0, atol=1e-12)
    for a, b in ((free.x, projected.x), (free.xd, projected.xd), (free.xdd, projected.xdd)):
        assert float(ACTUAL.tangent @ a) == pytest.approx(float(ACTUAL.tangent @ b), abs=1e-15)
    assert float(ACTUAL.normal @ projected.xdd) == pytest.approx(0.0, abs=1e-15)
    left = project_onto_wall(free, ARM, ACTUAL, elbow="left")
    assert left.q[1] < 0.0 < projected.q[1]
    np.testing.assert_allclose(left.x, projected.x, atol=1e-15)


def test_nominal_later_cycles_are_unchanged_after_reprojection() -> None:
    re = TRAJ.reprojected(ACTUAL, impact_time())
    assert not re.config.later_cycles_use_actual_wall
    bc_start, bc_end = span(re, "BC", 0)
    np.testing.assert_allclose(
        re.sample(bc_start).x, ACTUAL.closest_point(TRAJ.sample(bc_start).x)
    )
    for t in np.linspace(bc_end, re.duration_s + 0.5, 200):
        for a, b in zip(state_arrays(TRAJ.sample(t)), state_arrays(re.sample(t)), strict=True):
            np.testing.assert_array_equal(a, b)


def test_learned_wall_makes_later_landings_smooth() -> None:
    learn = CdabcTrajectory(dataclasses.replace(CFG, later_cycles_use_actual_wall=True), ARM, WALL)
    re = learn.reprojected(ACTUAL, impact_time(learn))
    shift = -ZETA * WALL.normal
    for t in np.linspace(span(re, "REST", 1)[0], re.duration_s + 0.5, 200):
        np.testing.assert_allclose(re.sample(t).x, learn.sample(t).x + shift, atol=1e-15)
    for cycle in (1, 2):
        t_a = arrival_at_a(re, cycle)
        sample = re.sample(t_a)
        assert ACTUAL.phi(kinematics.forward(ARM, sample.q)) == pytest.approx(0.0, abs=1e-12)
        assert float(ACTUAL.normal @ sample.xd) == pytest.approx(0.0, abs=1e-15)
        assert float(ACTUAL.normal @ sample.xdd) == pytest.approx(0.0, abs=1e-12)
        assert ACTUAL.phi(re.sample(t_a - 0.1).x) < -1e-4  # approached from free space
        mid_ab = re.sample(0.5 * sum(span(re, "AB", cycle)))
        assert ACTUAL.phi(mid_ab.x) == pytest.approx(0.0, abs=1e-15)
    np.testing.assert_allclose(re.sample(re.duration_s + 1.0).x, learn.sample(-1.0).x + shift)


def test_reprojection_can_follow_each_cycles_impact() -> None:
    first = TRAJ.reprojected(ACTUAL, impact_time(cycle=0))
    other = WALL.shifted_towards_robot(0.0025)
    t_2 = TRAJ.wall_crossing(0.0025, cycle=1).time_s
    second = first.reprojected(other, t_2)
    ab0 = 0.5 * sum(span(second, "AB", 0))
    ab1 = 0.5 * sum(span(second, "AB", 1))
    assert ACTUAL.phi(second.sample(ab0).x) == pytest.approx(0.0, abs=1e-15)
    assert other.phi(second.sample(ab1).x) == pytest.approx(0.0, abs=1e-15)
    assert WALL.phi(second.sample(0.5 * sum(span(second, "AB", 2))).x) == pytest.approx(0.0)
    for t in [*knot_times(second), t_2]:
        before, after = second.sample(t - 1e-9), second.sample(t + 1e-9)
        tangent = WALL.tangent
        assert float(tangent @ before.xd) == pytest.approx(float(tangent @ after.xd), abs=1e-7)


# --- q1 branch cut -----------------------------------------------------------------------


def test_q1_stays_continuous_where_atan2_wraps() -> None:
    # A steep wall behind the base: the left-elbow q1 passes pi on the way from C to B.
    wall = Wall(d_m=0.3, alpha_rad=1.2)
    cfg = TrajectoryConfig(
        c_along_m=0.3,
        c_standoff_m=0.05,
        d_along_m=0.5,
        d_standoff_m=0.05,
        a_along_m=0.5,
        b_along_m=0.3,
        cycles=1,
        elbow="left",
    )
    traj = CdabcTrajectory(cfg, ARM, wall)
    times = np.linspace(0.0, traj.duration_s, 3001)
    q1 = np.array([traj.sample(t).q[0] for t in times])
    assert q1.max() > math.pi  # the wrapped angle would have jumped here
    assert np.max(np.abs(np.diff(q1))) < 0.01


# --- bad input ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("field", "value", "error", "match"),
    [
        ("cd_duration_s", -1.0, ConfigError, "cd_duration_s must be > 0"),
        ("da_duration_s", 0.0, ConfigError, "da_duration_s must be > 0"),
        ("rest_s", -0.1, ConfigError, "rest_s must be >= 0"),
        ("a_dwell_s", float("nan"), NonFiniteError, "a_dwell_s must be finite"),
        ("c_standoff_m", 0.0, ConfigError, "c_standoff_m must be > 0"),
        ("d_standoff_m", -0.01, ConfigError, "d_standoff_m must be > 0"),
        ("b_along_m", -0.09, ConfigError, "b_along_m must differ from a_along_m"),
        ("a_along_m", float("inf"), NonFiniteError, "a_along_m must be finite"),
        ("cycles", 0, ConfigError, "cycles must be an int >= 1"),
        ("cycles", 2.0, ConfigError, "cycles must be an int >= 1"),
        ("cycles", True, ConfigError, "cycles must be an int >= 1"),
        ("elbow", "up", ConfigError, "elbow must be one of"),
        ("min_singularity_distance", 1.0, ConfigError, "min_singularity_distance"),
        ("min_singularity_distance", 0.0, ConfigError, "min_singularity_distance"),
        ("later_cycles_use_actual_wall", 1, ConfigError, "later_cycles_use_actual_wall"),
    ],
)
def test_bad_config_names_the_field(field: str, value: object, error: type, match: str) -> None:
    with pytest.raises(error, match=match):
        TrajectoryConfig(**{field: value})


def test_unreachable_point_raises_reach_error_naming_the_point() -> None:
    with pytest.raises(ReachError, match=r"point A \(a_along_m=-0.6\).*out of reach"):
        CdabcTrajectory(dataclasses.replace(CFG, a_along_m=-0.6), ARM, WALL)
    with pytest.raises(ReachError, match="point C"):
        CdabcTrajectory(CFG, ARM, Wall(d_m=0.9, alpha_rad=0.0))


def test_segment_through_the_workspace_hole_raises_reach_error() -> None:
    cfg = TrajectoryConfig(
        c_along_m=0.2, c_standoff_m=0.03, d_along_m=-0.2, d_standoff_m=0.03, a_along_m=-0.2
    )
    with pytest.raises(ReachError, match=r"segment CD \(c_along_m, c_standoff_m / d_along_m"):
        CdabcTrajectory(cfg, ARM, Wall(d_m=0.06, alpha_rad=0.0))


def test_near_singular_path_raises_singularity_error() -> None:
    with pytest.raises(SingularityError, match=r"min_singularity_distance = 0\.999"):
        CdabcTrajectory(dataclasses.replace(CFG, min_singularity_distance=0.999), ARM, WALL)


def test_bad_arguments_raise_config_errors() -> None:
    with pytest.raises(ConfigError, match="config must be a TrajectoryConfig"):
        CdabcTrajectory({}, ARM, WALL)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="arm must be an ArmParams"):
        CdabcTrajectory(CFG, None, WALL)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="wall must be a Wall"):
        CdabcTrajectory(CFG, ARM, 0.55)  # type: ignore[arg-type]
    with pytest.raises(NonFiniteError, match="t_s must be finite"):
        TRAJ.sample(float("nan"))
    with pytest.raises(ConfigError, match=r"zeta_m must be in \[0, d_standoff_m"):
        TRAJ.wall_crossing(0.06)
    with pytest.raises(ConfigError, match="cycle must be in"):
        TRAJ.wall_crossing(ZETA, cycle=3)


def test_bad_reprojection_requests_raise_config_errors() -> None:
    with pytest.raises(ConfigError, match=r"actual_wall\.alpha_rad=0\.1 differs"):
        TRAJ.reprojected(Wall(d_m=0.545, alpha_rad=0.1), impact_time())
    with pytest.raises(ConfigError, match="falls in segment BC of cycle 1"):
        TRAJ.reprojected(ACTUAL, 0.5 * sum(span(TRAJ, "BC", 1)))
    with pytest.raises(ConfigError, match="falls in segment REST of cycle 0"):
        TRAJ.reprojected(ACTUAL, 0.1)
    with pytest.raises(ConfigError, match="from_time_s must be in"):
        TRAJ.reprojected(ACTUAL, TRAJ.duration_s)
    with pytest.raises(ConfigError, match="actual_wall must be a Wall"):
        TRAJ.reprojected(0.545, impact_time())  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="elbow must be one of"):
        project_onto_wall(TRAJ.sample(1.0), ARM, ACTUAL, elbow="up")


def test_reprojection_onto_an_unreachable_wall_raises_reach_error() -> None:
    far = Wall(d_m=0.8, alpha_rad=0.0)
    with pytest.raises(ReachError, match="re-projected point"):
        TRAJ.reprojected(far, 0.5 * sum(span(TRAJ, "AB", 0)))
