"""The managed nodes' transitions in this process (rclpy's real lifecycle state machine):
what a transition that raises leaves, and how arm_sim's brakes end under a transition.

The real processes walk the lifecycle in test/test_lifecycle.py; these cases need a
callback or a fault at a moment a graph cannot pick.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
from rclpy.lifecycle import TransitionCallbackReturn
from std_srvs.srv import Trigger

from surface_following.graph import conversions
from surface_following.nodes import managed
from surface_following.nodes.arm_sim import EXIT_COMMAND_TIMEOUT, ArmSimNode
from surface_following.params import settings

NAMES = ["joint1", "joint2"]


class RaisingNode(managed.ManagedNode):
    """ft_sensor's parameters, and a configure that fails the way a bug would."""

    def __init__(self) -> None:
        super().__init__("ft_sensor", settings.SHARED + settings.FT_SENSOR)
        self.released = 0

    def configure(self) -> None:
        self.own(self.create_timer(10.0, lambda: None))
        raise RuntimeError("a pybullet connection failed")

    def release(self) -> None:
        self.released += 1


@pytest.fixture
def made(ros) -> Iterator[list]:
    nodes: list = []
    yield nodes
    for node in nodes:
        node.destroy_node()


def test_a_transition_that_raises_is_logged_released_and_left_unconfigured(made) -> None:
    node = RaisingNode()
    made.append(node)
    timers_before = len(list(node.timers))
    assert node.trigger_configure() == TransitionCallbackReturn.ERROR
    assert node.lifecycle_state == "unconfigured"
    assert isinstance(node.transition_error, RuntimeError)
    assert node.released >= 1  # its timer and whatever configure built are gone
    assert len(list(node.timers)) == timers_before  # the timer configure made is destroyed
    with pytest.raises(RuntimeError, match="pybullet connection failed"):
        managed.autostart(node)


def started_arm_sim() -> ArmSimNode:
    """arm_sim configured, active, its run started and one command applied (moving)."""
    node = ArmSimNode()
    managed.autostart(node)
    node._on_start(Trigger.Request(), Trigger.Response())
    node._on_command(conversions.joint_state(0, np.zeros(2), np.zeros(2), np.array([20.0, 2.0])))
    return node


def test_a_signal_during_a_deactivates_brake_still_ends_the_process(made) -> None:
    node = started_arm_sim()
    made.append(node)
    node.stop_requested = True  # the signal handler's flag; request_stop sees 'braking'
    assert node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
    assert node.lifecycle_state == "inactive"
    assert node.done  # without the flag's check the process would stay until a 2nd signal
    assert node.exit_code == 0


def test_a_shutdown_during_a_watchdog_brake_finishes_it_and_keeps_its_exit_code(made) -> None:
    node = started_arm_sim()
    made.append(node)
    node._trip_watchdog()  # brakes on a timer, a few steps per executor callback
    assert node.trigger_shutdown() == TransitionCallbackReturn.SUCCESS
    assert node.finalized
    assert node.done
    assert node.exit_code == EXIT_COMMAND_TIMEOUT
