"""A live gain set with the parameter service during a real `experiment` run, and its bag.

The test joins the run's ROS domain (the session's, which `experiment` takes from
``ROS_DOMAIN_ID``) and watches ``/phase_supervisor/status``; the run starts only once that
reader has matched (``--wait-ready``: without it, a probe that matched late saw its first
FREE status only as the run ended). On the first status of the run in FREE motion it sets
``lambda_p_per_s`` on ``/surface_controller`` as ``ros2 param set`` would. The bag must
hold that change on ``/parameter_events`` and still load as a run; the controller's log
names the old and the new value. Timeouts only guard against a run that never gets there.
"""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import rclpy
from rcl_interfaces.msg import ParameterEvent
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import QoSProfile, QoSReliabilityPolicy
from rclpy.serialization import deserialize_message

from surface_following import bags
from surface_following.graph import conversions, topics
from surface_following.graph.match_report import MatchReporter
from surface_following.params import presets
from surface_following.run.bringup import executable
from surface_following_core.phase import Phase

EVENT_TIMEOUT_S = 300.0  # failure guards, not triggers
RUN_TIMEOUT_S = 600.0
NEW_GAINS = [12.0, 12.0]  # config/paper.yaml: lambda_p_per_s [10, 10]
PROBE = "live_parameter_test"  # the test's node, reported on /_graph/matches
STATUS_QOS = QoSProfile(depth=10, reliability=QoSReliabilityPolicy.BEST_EFFORT)  # no pushback


def experiment_command(bags_dir: Path) -> list[str]:
    command = [str(executable("experiment")), "--zeta-mm", "0", "--modes", "direct"]
    command += ["--cycles", "1", "--no-report", "--bags", str(bags_dir), "--name", "live"]
    command += ["--wait-ready", PROBE]
    for override in presets.QUICK_SEGMENTS:
        command += ["-p", override]
    return command


def set_gain_in_free_motion(experiment: subprocess.Popen) -> tuple[int, bool, str]:
    """On the run's first FREE status, set the gain: (that status's stamp, result, reason)."""
    context = rclpy.Context()
    rclpy.init(context=context, args=[])
    node = rclpy.create_node(PROBE, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    free: list[int] = []

    def on_status(message) -> None:
        if not free and conversions.status_from_message(message).phase is Phase.FREE:
            free.append(conversions.from_time(message.header.stamp))

    try:
        message_type = topics.message_type(topics.SUPERVISOR_STATUS)
        node.create_subscription(message_type, topics.SUPERVISOR_STATUS, on_status, STATUS_QOS)
        MatchReporter(node)  # the run waits until this reader has matched the supervisor
        client = AsyncParameterClient(node, "/surface_controller")
        deadline = time.monotonic() + EVENT_TIMEOUT_S
        while not free:
            assert experiment.poll() is None, "the experiment ended before a FREE status"
            assert time.monotonic() < deadline, f"no FREE status in {EVENT_TIMEOUT_S} s"
            executor.spin_once(timeout_sec=0.05)
        future = client.set_parameters([Parameter("lambda_p_per_s", value=NEW_GAINS)])
        executor.spin_until_future_complete(future, timeout_sec=EVENT_TIMEOUT_S)
        assert future.done(), "the parameter service did not answer"
        (result,) = future.result().results
        return free[0], result.successful, result.reason
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_a_gain_set_in_free_motion_is_applied_logged_and_in_the_bag(tmp_path: Path) -> None:
    experiment = subprocess.Popen(
        experiment_command(tmp_path), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    try:
        stamp_ns, successful, reason = set_gain_in_free_motion(experiment)
        output, _ = experiment.communicate(timeout=RUN_TIMEOUT_S)
    finally:
        if experiment.poll() is None:
            experiment.kill()
            experiment.wait()
    assert successful, f"refused at the FREE status of {stamp_ns / 1e9:.3f} s: {reason}"
    assert experiment.returncode == 0, output[-3000:]
    run_dir = tmp_path / "live" / "zeta_0mm_direct"
    log = (tmp_path / "live" / "logs" / "zeta_0mm_direct" / "surface_controller.log").read_text()
    assert "live parameter of surface_controller: lambda_p_per_s [10.0, 10.0] -> [12.0, 12.0]" in (
        log
    )
    with bags.open_bag(run_dir) as bag:
        assert bag.topics["/parameter_events"].msgtype == "rcl_interfaces/msg/ParameterEvent"
        events = [
            deserialize_message(bytes(m.data), ParameterEvent)
            for m in bag.messages(["/parameter_events"])
        ]
        assert bag.custom_data["surface_following.lost_messages"] == "0"
    changes = [
        (event.node, p.name, list(p.value.double_array_value))
        for event in events
        for p in event.changed_parameters
    ]
    assert ("/surface_controller", "lambda_p_per_s", NEW_GAINS) in changes, changes
    run = bags.load_run(run_dir)  # the extra topic does not stop the loader
    assert run.joint_states.stamp_ns[0] == 0
