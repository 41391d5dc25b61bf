"""bringup starts a run only when every reported writer/reader pair has matched.

A probe named with ``--wait-ready`` reports a subscription it has not created yet (as a
recorder does before it has seen a topic's publisher). bringup must hold the start until
the probe subscribes and its reader and ``arm_sim``'s writer have matched; the probe then
receives the run from its first step. Started on discovery counts alone, the run would
be seconds along before the probe subscribed (checked: with the gate removed, this test
fails).
"""

from __future__ import annotations

import os
import subprocess
import time

from recording import SHORT_RUN, servo_steps
from sensor_msgs.msg import JointState
from spinner import Spinner

from surface_following.graph import conversions, topics
from surface_following.graph.match_report import MatchReporter
from surface_following.graph.qos import LOCKSTEP
from surface_following.run.bringup import executable

PROBE_NAME = "late_probe"
SUBSCRIBE_AFTER_S = 2.0  # after the graph formed: a run not held back would be under way


def test_bringup_holds_the_start_until_a_late_subscriber_has_matched(tmp_path) -> None:
    spinner = Spinner()
    node = spinner.node(PROBE_NAME)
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
        # the graph has formed (the last node's publisher is visible), then a while longer
        deadline = time.monotonic() + 60.0
        while node.count_publishers(topics.JOINT_COMMANDS) < 1:
            assert time.monotonic() < deadline, "the graph did not form"
            assert bringup.poll() is None, bringup.communicate()[0]
            time.sleep(0.05)
        time.sleep(SUBSCRIBE_AFTER_S)
        assert bringup.poll() is None, bringup.communicate()[0]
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
