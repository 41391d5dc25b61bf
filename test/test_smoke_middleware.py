"""Two rclpy processes exchange messages over Fast DDS in this run's own domain."""

from __future__ import annotations

import os
import subprocess
import sys

from surface_following.cli.smoke import payload


def test_two_processes_exchange_every_message_in_order_over_fast_dds() -> None:
    count = 25
    command = [sys.executable, "-m", "surface_following.cli.smoke"]
    listener = subprocess.Popen(
        [*command, "listen", "--count", str(count), "--timeout", "30"],
        stdout=subprocess.PIPE,
        text=True,
    )
    talker = subprocess.Popen([*command, "talk", "--count", str(count), "--timeout", "30"])
    out, _ = listener.communicate(timeout=60)
    assert talker.wait(timeout=60) == 0
    assert listener.returncode == 0
    assert out.splitlines() == [payload(i) for i in range(count)]


def test_runs_use_fast_dds_on_localhost_in_a_claimed_domain() -> None:
    import rclpy
    from rclpy.utilities import get_rmw_implementation_identifier

    from surface_following.run.isolation import domain_is_claimed

    rclpy.init()
    try:
        assert get_rmw_implementation_identifier() == "rmw_fastrtps_cpp"
    finally:
        rclpy.try_shutdown()
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert domain_is_claimed(int(os.environ["ROS_DOMAIN_ID"]))


def test_a_listener_in_another_domain_hears_nothing() -> None:
    from surface_following.run.isolation import claim_domain_id

    env = dict(os.environ, ROS_DOMAIN_ID=str(claim_domain_id(set_environment=False)))
    command = [sys.executable, "-m", "surface_following.cli.smoke"]
    listener = subprocess.Popen(
        [*command, "listen", "--count", "1", "--timeout", "4"],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    talker = subprocess.Popen([*command, "talk", "--count", "5", "--timeout", "4"])
    out, _ = listener.communicate(timeout=30)
    talker.wait(timeout=30)
    assert out == ""
    assert listener.returncode == 1
    assert talker.returncode == 1  # no subscriber ever matched in the talker's domain
