"""Command checks, motor brake, speed governor, watchdog and safety report of the drives."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from surface_following.params import settings
from surface_following.params.parameters import ParameterError
from surface_following.sim.actuator_safety import (
    FUTURE_STAMP,
    NON_FINITE,
    STALE_STAMP,
    UNKNOWN_JOINT_NAMES,
    WRONG_LENGTH,
    CommandWatchdog,
    LogThrottle,
    SafetyCounters,
    SafetyReport,
    brake_over,
    brake_torque,
    check_command,
    govern_speed,
)
from surface_following.sim.plant import ArmPlant, PlantConfig
from surface_following_core.errors import ConfigError

URDF_DIR = Path(__file__).resolve().parents[3] / "surface_following_description" / "urdf"
MS = 1_000_000
LIMITS = (245.0, 40.0)
DAMPING = (50.0, 5.0)
V_LIMIT = 6.0 * math.pi


@pytest.fixture
def plant() -> Iterator[ArmPlant]:
    plant = ArmPlant(PlantConfig(), URDF_DIR / "two_link_arm.urdf", URDF_DIR / "wall.urdf")
    yield plant
    plant.close()


# -- command checks -------------------------------------------------------------------------


def test_a_command_for_the_awaited_step_is_accepted_in_joint_order() -> None:
    check = check_command(["joint2", "joint1"], [2.0, 1.0], 5 * MS, 5 * MS)
    assert check.accepted
    np.testing.assert_array_equal(check.torque_nm, [1.0, 2.0])


@pytest.mark.parametrize(
    ("names", "efforts", "stamp_ns", "reason"),
    [
        (["joint1", "joint2"], [1.0, 2.0], 4 * MS, STALE_STAMP),
        (["joint1", "joint2"], [math.nan, 2.0], 4 * MS, STALE_STAMP),  # a stale one is stale
        (["joint1", "joint2", "joint3"], [1.0, 2.0, 3.0], 5 * MS, WRONG_LENGTH),
        (["joint1", "joint2"], [1.0], 5 * MS, WRONG_LENGTH),
        (["joint1", "joint2"], [], 5 * MS, WRONG_LENGTH),
        (["joint1", "elbow"], [1.0, 2.0], 5 * MS, UNKNOWN_JOINT_NAMES),
        (["joint1", "joint1"], [1.0, 2.0], 5 * MS, UNKNOWN_JOINT_NAMES),
        (["joint1", "joint2"], [math.nan, 2.0], 5 * MS, NON_FINITE),
        (["joint1", "joint2"], [1.0, -math.inf], 5 * MS, NON_FINITE),
        (["joint1", "joint2"], [1.0, 2.0], 6 * MS, FUTURE_STAMP),
    ],
)
def test_a_bad_command_is_refused_with_its_reason(names, efforts, stamp_ns, reason) -> None:
    check = check_command(names, efforts, stamp_ns, 5 * MS)
    assert not check.accepted
    assert check.reason == reason
    assert check.torque_nm is None
    assert check.detail


# -- brake and speed governor ---------------------------------------------------------------


def test_brake_torque_is_minus_d_qd_saturated_at_the_motor_limits() -> None:
    np.testing.assert_array_equal(brake_torque([1.0, -2.0], DAMPING, LIMITS), [-50.0, 10.0])
    np.testing.assert_array_equal(brake_torque([10.0, -20.0], DAMPING, LIMITS), [-245.0, 40.0])


def test_governor_leaves_the_torque_alone_below_the_speed_limit() -> None:
    tau, changed = govern_speed(
        (100.0, -30.0), (V_LIMIT - 0.1, -V_LIMIT), V_LIMIT, DAMPING, LIMITS
    )
    assert tau == (100.0, -30.0)
    assert changed == (False, False)


def test_governor_brakes_a_joint_pushed_beyond_the_limit_back_towards_it() -> None:
    qd = (V_LIMIT + 0.5, -(V_LIMIT + 2.0))
    tau, changed = govern_speed((100.0, -30.0), qd, V_LIMIT, DAMPING, LIMITS)
    assert tau == pytest.approx((-25.0, 10.0))
    assert changed == (True, True)


def test_governor_keeps_a_stronger_braking_command_and_saturates_its_own() -> None:
    qd = (V_LIMIT + 0.5, V_LIMIT + 20.0)
    tau, changed = govern_speed((-200.0, 0.0), qd, V_LIMIT, DAMPING, LIMITS)
    assert tau == (-200.0, -40.0)  # joint 2: -D 20 = -100 N·m, saturated
    assert changed == (False, True)


def test_plant_safe_torque_brakes_on_the_published_velocity(plant: ArmPlant) -> None:
    plant.reset(qd0=(1.0, -2.0))
    np.testing.assert_array_equal(plant.safe_torque(), [-50.0, 10.0])
    result = plant.step(plant.safe_torque())
    np.testing.assert_array_equal(
        plant.safe_torque(), brake_torque(result.qd_measured_radps, DAMPING, LIMITS)
    )


def test_the_brake_stops_a_moving_arm_within_half_a_second(plant: ArmPlant) -> None:
    plant.reset(qd0=(2.0, -4.0))
    speeds = []
    for _ in range(500):
        result = plant.step(plant.safe_torque())
        speeds.append(np.abs(result.qd_radps).max())
    assert speeds[-1] < 0.01
    assert max(speeds[100:]) < 0.5 * max(speeds[:10])  # decays, does not ring up


def peak_speed_driving_joint2(plant: ArmPlant, steps: int = 30) -> float:
    """From just below the limit, 40 N·m on joint 2 for 30 ms (short of its 2.6 rad stop)."""
    plant.reset(qd0=(0.0, V_LIMIT - 1.0))
    return max(abs(plant.step(np.array([0.0, 40.0])).qd_radps[1]) for _ in range(steps))


def test_speed_governor_holds_a_driven_joint_near_the_limit(plant: ArmPlant) -> None:
    assert peak_speed_driving_joint2(plant) < 1.02 * V_LIMIT
    assert plant.speed_limit_count[1] > 10
    without = ArmPlant(
        PlantConfig(velocity_limit_radps=1000.0),
        URDF_DIR / "two_link_arm.urdf",
        URDF_DIR / "wall.urdf",
    )
    try:
        assert peak_speed_driving_joint2(without) > 1.2 * V_LIMIT  # the governor's doing
        assert without.speed_limit_count == (0, 0)
    finally:
        without.close()


def test_brake_damping_must_be_positive() -> None:
    with pytest.raises(ConfigError, match=r"brake_damping_nms_per_rad\[1\] must be > 0"):
        PlantConfig(brake_damping_nms_per_rad=(50.0, 0.0))


# -- watchdog, log throttle, report ---------------------------------------------------------


def test_watchdog_trips_only_after_the_timeout_and_restarts_on_a_command() -> None:
    watchdog = CommandWatchdog(max_poll_gap_s=0.5)
    watchdog.restart(0.0, timeout_s=1.0)
    assert not any(watchdog.waited_too_long(0.1 * i) for i in range(1, 11))
    assert watchdog.waited_too_long(1.1)
    watchdog.restart(1.2, timeout_s=0.5)
    assert not watchdog.waited_too_long(1.3)
    assert watchdog.waited_too_long(1.8)


def test_watchdog_counts_a_stall_of_its_own_poll_only_up_to_the_gap_bound() -> None:
    watchdog = CommandWatchdog(max_poll_gap_s=0.5)
    watchdog.restart(0.0, timeout_s=1.0)
    assert not watchdog.waited_too_long(5.0)  # the process itself did not run: 0.5 s
    assert watchdog.waited_s == pytest.approx(0.5)
    assert not watchdog.waited_too_long(5.4)
    assert watchdog.waited_too_long(5.6)


def test_log_throttle_reports_once_per_period_with_the_count_since() -> None:
    throttle = LogThrottle(period_s=1.0)
    assert throttle.event("nan", 0.0) == 1
    assert [throttle.event("nan", t) for t in (0.2, 0.4, 0.6)] == [0, 0, 0]
    assert throttle.event("future", 0.7) == 1  # per reason
    assert throttle.event("nan", 1.1) == 4


def test_safety_report_publishes_rejections_at_once_and_counters_throttled() -> None:
    counters = SafetyCounters()
    report = SafetyReport(every_steps=100)
    assert report.due(counters, 0) is not None  # the first report
    assert report.due(counters, 1) is None  # nothing changed
    counters.torque_saturations = (1, 0)
    assert report.due(counters, 50) is None  # throttled
    pairs = report.due(counters, 100)
    assert dict(pairs)["torque_saturations_joint1"] == "1"
    counters.rejected[NON_FINITE] += 1
    assert dict(report.due(counters, 101))["rejected_non_finite"] == "1"
    counters.state = "braking"
    assert dict(report.due(counters, 102))["state"] == "braking"


def test_safety_level_goes_from_ok_to_warn_to_error() -> None:
    counters = SafetyCounters()
    assert counters.level == "OK"
    counters.stale_commands = 3  # a lockstep repeat is normal
    assert counters.level == "OK"
    counters.rejected[FUTURE_STAMP] = 1
    assert counters.level == "WARN"
    counters.fault = "command_timeout"
    assert counters.level == "ERROR"


@pytest.mark.parametrize("key", ["command_timeout_s", "start_timeout_s"])
def test_a_timeout_below_twice_the_retransmission_is_refused_naming_both(key: str) -> None:
    values = {"command_timeout_s": 3.0, "start_timeout_s": 10.0, "retransmit_after_s": 1.0}
    with pytest.raises(ParameterError, match=rf"{key}=1\.5 .* retransmit_after_s=1\.0"):
        settings.watchdog_timeouts("arm_sim", {**values, key: 1.5})
    assert settings.watchdog_timeouts("arm_sim", {**values, key: 2.0}) == (
        {**values, key: 2.0}["start_timeout_s"],
        {**values, key: 2.0}["command_timeout_s"],
    )


def test_the_brake_runs_until_the_joints_are_still_or_the_step_bound() -> None:
    assert not brake_over(np.array([0.02, 0.0]), steps=10, max_steps=1000)
    assert brake_over(np.array([0.009, -0.009]), steps=10, max_steps=1000)
    assert brake_over(np.array([5.0, 0.0]), steps=1000, max_steps=1000)
