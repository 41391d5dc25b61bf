"""``/diagnostics`` on the real graph: each node's summary, named as diagnostic_updater names it.

One short run (bringup, graph_probe's capture, which subscribes ``/diagnostics`` like every
topic of the contract). How many summaries a node sends depends on the machine (one per
second of the steady clock), so no count or rate is asserted; every node sends one more as
it ends, acknowledged before it exits, so each node's last summary is in the capture and
holds its final counts. Those are checked against the run's own per-step topics.
"""

from __future__ import annotations

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from graph_probe import Capture, run_end, run_graph

from surface_following.graph import contract, topics
from surface_following.params.presets import SHORT_RUN

# the wall 5 mm closer than planned: an impact the supervisor detects
OVERRIDES = [*SHORT_RUN, "mode:=direct", "zeta_mm:=5.0"]
# "<node name>: <task>" -> (hardware_id, keys the summary must hold)
EXPECTED = {
    "arm_sim: drives": (
        "sim_arm",
        {"state", "fault", "watchdog_trips", "brake_steps", "step", "sim_time_s", "lifecycle"},
    ),
    "ft_sensor: F/T pipeline": (
        "sim_ft_sensor",
        {"tared", "retaring", "samples_processed", "tare_service", "lifecycle"},
    ),
    "phase_supervisor: phase": (
        "none",
        {"phase", "segment", "impacts", "force_limit_events", "steps_answered"},
    ),
    "surface_controller: servo": (
        "sim_arm",
        {"mode", "phase", "steps_answered", "saturated_steps", "fault"},
    ),
}
# A managed node's status while unconfigured (no core yet): its lifecycle keys only.
UNCONFIGURED_KEYS = {
    "arm_sim: drives": {"lifecycle", "ignored_commands"},
    "ft_sensor: F/T pipeline": {"lifecycle", "ignored_inputs"},
}


@pytest.fixture(scope="module")
def capture() -> Capture:
    captured = run_graph(OVERRIDES)
    assert captured.returncode == 0, captured.output
    return captured


@pytest.fixture(scope="module")
def last(capture: Capture) -> dict[str, DiagnosticStatus]:
    """Each status name's last summary (in arrival order, which per node is send order)."""
    latest: dict[str, DiagnosticStatus] = {}
    for message in capture.messages(topics.DIAGNOSTICS):
        for status in message.status:
            latest[status.name] = status
    return latest


def values(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def distinct_stamps(capture: Capture, topic: str) -> int:
    return len(np.unique(capture.stamped(topic)))


def test_every_node_sends_one_status_per_message_named_node_colon_task(capture) -> None:
    messages = capture.messages(topics.DIAGNOSTICS)
    assert messages
    assert all(len(message.status) == 1 for message in messages)
    names = {message.status[0].name for message in messages}
    assert names == set(EXPECTED)
    assert len(names) == len(contract.NODES)


def test_each_status_has_its_hardware_id_and_keys(capture) -> None:
    """A managed node's status before its configure (bringup configures it once the probe
    listens) holds only its lifecycle state; every other status holds all its keys."""
    for message in capture.messages(topics.DIAGNOSTICS):
        (status,) = message.status
        hardware_id, keys = EXPECTED[status.name]
        assert status.hardware_id == hardware_id, status.name
        if values(status).get("lifecycle") == "unconfigured":
            assert status.message == "unconfigured", status.name
            assert set(values(status)) == UNCONFIGURED_KEYS[status.name]
        else:
            assert keys <= set(values(status)), status.name
        assert status.level in (DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR)


def test_arm_sim_ends_done_at_the_runs_last_step(capture, last) -> None:
    status = last["arm_sim: drives"]
    state, last_stamp_ns = run_end(capture.payloads)
    assert state == "done"
    assert values(status)["state"] == "done"
    assert status.message == "done"
    assert status.level != DiagnosticStatus.ERROR
    assert int(values(status)["step"]) * 1_000_000 == last_stamp_ns


def test_the_final_counts_equal_what_the_run_published(capture, last) -> None:
    ft = values(last["ft_sensor: F/T pipeline"])
    assert ft["tared"] == "True"
    assert int(ft["samples_processed"]) == distinct_stamps(capture, topics.FT_RAW)
    supervisor = values(last["phase_supervisor: phase"])
    assert int(supervisor["steps_answered"]) == distinct_stamps(capture, topics.SUPERVISOR_STATUS)
    assert supervisor["phase"] == capture.status()[-1].phase.value
    onsets = {s.impact_stamp_ns for s in capture.status()} - {None}
    assert int(supervisor["impacts"]) == len(onsets) >= 1
    controller = values(last["surface_controller: servo"])
    assert int(controller["steps_answered"]) == distinct_stamps(capture, topics.JOINT_COMMANDS)
    assert controller["mode"] == "direct"
    assert controller["fault"] == "none"


def test_the_stamps_are_sim_time_within_the_run(capture) -> None:
    _, last_stamp_ns = run_end(capture.payloads)
    stamps = capture.stamped(topics.DIAGNOSTICS)
    assert stamps.min() >= 0
    assert stamps.max() <= last_stamp_ns  # not wall time (~1.7e18 ns)
