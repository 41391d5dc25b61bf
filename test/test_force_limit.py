"""Fault injection: a contact force above the safety limit stops the task on the real graph.

With ``max_contact_force_n`` set below the desired 45 N, pressing on the wall must trip the
supervisor's limit: the phase becomes SAFE_STOP for the rest of the run, the controller
commands only the brake ``sat(-F_v q̇)`` of the state it answers, the status says so at
ERROR level with the event count, and the arm comes to rest.
"""

from __future__ import annotations

import numpy as np
import pytest
from bag_fixtures import SHORT_RUN
from diagnostic_msgs.msg import DiagnosticStatus
from graph_probe import run_graph

from surface_following import conversions, topics

LIMIT_N = 30.0
F_V = np.array([20.0, 5.0])  # config/paper.yaml f_v_nms_per_rad
TORQUE_LIMIT = np.array([245.0, 40.0])


@pytest.fixture(scope="module")
def capture():
    result = run_graph([*SHORT_RUN, "zeta_mm:=0.0", f"max_contact_force_n:={LIMIT_N}"])
    assert result.returncode == 0, result.output[-3000:]
    return result


def test_force_above_the_limit_ends_in_safe_stop(capture) -> None:
    phases = capture.phases()
    assert phases[-1] == "SAFE_STOP", phases
    assert phases.count("SAFE_STOP") == 1  # terminal
    statuses = capture.messages(topics.SUPERVISOR_STATUS)
    first = next(i for i, m in enumerate(statuses) if m.status[0].message == "SAFE_STOP")
    entry = statuses[first].status[0]
    assert entry.level == DiagnosticStatus.ERROR
    values = {kv.key: kv.value for kv in entry.values}
    assert f"above max_contact_force_n={LIMIT_N:g} N" in values["reason"]
    assert int(values["force_limit_events"]) >= 1
    # the measured force that tripped it was above the limit, the one before was not
    wrenches = {
        conversions.from_time(m.header.stamp): np.hypot(m.wrench.force.x, m.wrench.force.y)
        for m in capture.messages(topics.FT_WRENCH_SERVO)
    }
    stamp = conversions.from_time(statuses[first].header.stamp)
    assert wrenches[stamp] > LIMIT_N
    assert wrenches[stamp - 1_000_000] <= LIMIT_N


def test_after_safe_stop_the_controller_only_brakes(capture) -> None:
    statuses = capture.status()
    stop_ns = next(s.stamp_ns for s in statuses if s.phase.value == "SAFE_STOP")
    joints = {
        conversions.from_time(m.header.stamp): np.array(m.velocity)
        for m in capture.messages(topics.JOINT_STATES)
    }
    stamps, torques = capture.torques()
    after = stamps > stop_ns  # the controller uses the status of the previous step
    assert after.sum() > 100
    expected = np.array(
        [np.clip(-F_V * joints[s], -TORQUE_LIMIT, TORQUE_LIMIT) for s in stamps[after]]
    )
    np.testing.assert_allclose(torques[after], expected, rtol=1e-12, atol=1e-12)
    last = joints[max(joints)]
    assert np.all(np.abs(last) < 0.05), last
