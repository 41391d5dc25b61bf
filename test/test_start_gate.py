"""bringup starts a run only when every reported writer/reader pair has matched.

A probe named with ``--wait-ready`` reports a subscription it has not created yet (as a
recorder does before it has seen a topic's publisher). bringup must hold the start until
the probe subscribes and its reader and ``arm_sim``'s writer have matched; the probe then
receives the run from its first step. The probe subscribes late, counted in events, not
seconds: once every other report has all its pairs matched (nothing but the probe holds
the start) and bringup, polling its gate, has since published ``GATE_LOOPS`` reports of its
own (each from inside its waiting loop, every ``REPEAT_AFTER_S``). A run not held back
would be under way by then (checked: with the probe's report left out of the gate, this
test fails), and ``arm_sim``'s latched safety state must still be 'waiting'.
"""

from __future__ import annotations

import os
import subprocess
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from recording import SHORT_RUN, servo_steps
from sensor_msgs.msg import JointState
from spinner import Spinner

from surface_following.graph import conversions, matching, topics
from surface_following.graph.match_report import READER_QOS, MatchReporter, MatchReports
from surface_following.graph.qos import LOCKSTEP
from surface_following.run.bringup import EXPECTED_MATCHES, NODES, executable

PROBE_NAME = "late_probe"
# the reports bringup waits for besides the probe's: the nodes' and its own
OTHER_REPORTERS = (*NODES, "bringup")
GATE_LOOPS = 3  # bringup's own reports while only the probe holds the start


class Observer:
    """Every match report's sender, in order of arrival, and arm_sim's safety states."""

    def __init__(self, node: Node) -> None:
        self.reports = MatchReports(node)
        self.senders: list[str] = []
        self.safety_states: list[str] = []
        node.create_subscription(
            DiagnosticStatus, topics.MATCHES, lambda m: self.senders.append(m.name), READER_QOS
        )
        node.create_subscription(
            DiagnosticArray, topics.ARM_SAFETY, self._on_safety, topics.GRAPH[topics.ARM_SAFETY][1]
        )

    def _on_safety(self, message: DiagnosticArray) -> None:
        (status,) = message.status
        self.safety_states.append({kv.key: kv.value for kv in status.values}["state"])


def only_the_probe_holds_the_start(reports: MatchReports) -> bool:
    """Every report but the probe's has all its pairs matched, the probe's has not."""
    latest = reports.latest
    others = {name: report for name, report in latest.items() if name != PROBE_NAME}
    if matching.unmatched(others, OTHER_REPORTERS, EXPECTED_MATCHES):
        return False
    return bool(matching.unmatched(latest, [PROBE_NAME], EXPECTED_MATCHES))


def test_bringup_holds_the_start_until_a_late_subscriber_has_matched(tmp_path) -> None:
    spinner = Spinner()
    node = spinner.node(PROBE_NAME)
    observer = Observer(spinner.node("gate_observer"))  # no reporter: nobody waits for it
    pending = [topics.JOINT_STATES]
    MatchReporter(node, pending=lambda: pending)
    command = [str(executable("bringup")), "--domain-id", os.environ["ROS_DOMAIN_ID"]]
    command += ["--log-dir", str(tmp_path), "--wait-ready", PROBE_NAME]
    for override in SHORT_RUN:
        command += ["-p", override]
    bringup = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    received: list[JointState] = []
    try:
        # wait until only the probe's pending subscription holds the start ...
        deadline = time.monotonic() + 60.0
        while not only_the_probe_holds_the_start(observer.reports):
            assert time.monotonic() < deadline, f"no graph formed: {observer.reports.latest}"
            assert bringup.poll() is None, bringup.communicate()[0]
            time.sleep(0.05)
        # ... and bringup has gone round its gate loop a few times since
        since = len(observer.senders)
        while observer.senders[since:].count("bringup") < GATE_LOOPS:
            assert time.monotonic() < deadline, "bringup stopped reporting"
            assert bringup.poll() is None, bringup.communicate()[0]
            time.sleep(0.05)
        assert observer.safety_states[-1:] == ["waiting"]  # the run has not started
        node.create_subscription(JointState, topics.JOINT_STATES, received.append, LOCKSTEP)
        pending.clear()
        output, _ = bringup.communicate(timeout=300.0)
        assert bringup.returncode == 0, output
        steps = servo_steps(SHORT_RUN)
        deadline = time.monotonic() + 30.0
        while len({conversions.from_time(m.header.stamp) for m in received}) < steps:
            assert time.monotonic() < deadline, f"{len(received)} of {steps} joint states"
            time.sleep(0.1)
    finally:
        if bringup.poll() is None:
            bringup.kill()
            bringup.wait()
        spinner.close()
    stamps = sorted({conversions.from_time(m.header.stamp) for m in received})
    assert stamps[0] == 0  # the run's first step, though the probe subscribed late
    assert len(stamps) == steps
