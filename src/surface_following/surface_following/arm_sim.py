"""arm_sim: the pybullet plant — owns time, advances one servo step per torque command.

Publishes ``/clock`` (at ``clock_rate_hz``), ``/joint_states`` (measured:
encoder-quantised position, velocity, effort = applied torque), ``/ft_sensor/raw``
(sensor frame, 3 per step at 3 kHz),
``/ft_sensor/temperature`` and the ground truth ``/arm_sim/contact_wrench`` and
``/arm_sim/tip``. Step ``k+1`` happens when ``/surface_controller/joint_commands``
stamped ``t_k`` arrives. The run starts on ``/arm_sim/start`` (or once the graph matched,
with ``start_when_matched``) and the node exits when the scenario is over.
"""

from __future__ import annotations

import time

import numpy as np
from geometry_msgs.msg import PointStamped, WrenchStamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, Temperature
from std_srvs.srv import Trigger

from surface_following import conversions, description, settings, topics
from surface_following.node_main import run_node
from surface_following.parameters import declare_parameters
from surface_following.plant import ArmPlant, StepResult
from surface_following.qos import LOCKSTEP
from surface_following_core.trajectory import CdabcTrajectory

MATCH_SETTLE_POLLS = 10  # x 50 ms
RETRANSMIT_CHECK_S = 0.1


class ArmSimNode(Node):
    """Converts commands to torques for the plant and the plant's results to messages."""

    def __init__(self) -> None:
        super().__init__("arm_sim")
        values = declare_parameters(self, settings.SHARED + settings.ARM_SIM)
        name = self.get_name()
        self._timing = settings.core_config(name, lambda: settings.timing(values))
        trajectory = settings.core_config(
            name,
            lambda: CdabcTrajectory(
                settings.trajectory_config(values),
                description.arm(),
                settings.nominal_wall(values),
            ),
        )
        q0 = tuple(float(v) for v in trajectory.sample(0.0).q)
        self._plant = ArmPlant(
            settings.plant_config(name, values, q0),
            description.urdf_path(),
            description.urdf_path("wall.urdf"),
        )
        self._last_step = round((trajectory.duration_s + values["tail_s"]) * 1e9) // (
            self._timing.servo_period_ns
        )
        self._clock_every_steps = settings.clock_every_steps(name, values)
        self._start_when_matched = values["start_when_matched"]
        self._step = -1  # not started
        self._matched_polls = 0
        self._recent: list[StepResult] = []
        self._published_at = 0.0
        self._retransmit_after_s = values["retransmit_after_s"]
        self.retransmissions = 0
        self.done = False
        self.exit_code = 0
        self._clock_publisher = self.create_publisher(Clock, topics.CLOCK, LOCKSTEP)
        self._joints = self.create_publisher(JointState, topics.JOINT_STATES, LOCKSTEP)
        self._raw = self.create_publisher(WrenchStamped, topics.FT_RAW, LOCKSTEP)
        self._temperature = self.create_publisher(Temperature, topics.FT_TEMPERATURE, LOCKSTEP)
        self._contact = self.create_publisher(WrenchStamped, topics.TRUE_CONTACT, LOCKSTEP)
        self._tip = self.create_publisher(PointStamped, topics.TRUE_TIP, LOCKSTEP)
        self.create_subscription(JointState, topics.JOINT_COMMANDS, self._on_command, LOCKSTEP)
        self.create_service(Trigger, topics.START_SERVICE, self._on_start)
        self._match_timer = self.create_timer(0.05, self._start_if_matched)

    def _start_if_matched(self) -> None:
        """With ``start_when_matched``: start once the lockstep graph has been complete for
        a settling period (discovery counts can run ahead of every pair's matching)."""
        if not self._start_when_matched or self._step >= 0:
            return
        if topics.missing_matches(self, topics.LOCKSTEP_MATCHES):
            self._matched_polls = 0
            return
        self._matched_polls += 1
        if self._matched_polls >= MATCH_SETTLE_POLLS:
            self._begin()

    def _on_start(self, _request: Trigger.Request, response: Trigger.Response):
        response.success = self._step < 0
        response.message = "started" if response.success else f"already at step {self._step}"
        if response.success:
            self._begin()
        return response

    def _begin(self) -> None:
        self._match_timer.cancel()
        self._step = 0
        self.get_logger().info(f"run starts: {self._last_step} servo steps")
        self._advance(self._plant.initial_result())
        self.create_timer(RETRANSMIT_CHECK_S, self._retransmit_if_stalled)

    def _advance(self, result: StepResult) -> None:
        self._recent = [*self._recent[-1:], result]
        self._published_at = time.monotonic()
        self._publish(result)

    def _retransmit_if_stalled(self) -> None:
        """Publish the last two steps again when their command is overdue.

        A message lost in transit (typically while DDS is still matching at the start)
        would stall the lockstep; every node answers a repeated input with the output it
        cached for that stamp, so a repeat changes no result.
        """
        if self.done or time.monotonic() - self._published_at < self._retransmit_after_s:
            return
        self.retransmissions += 1
        self.get_logger().warn(
            f"no command for step {self._step} after {self._retransmit_after_s} s: "
            f"republishing steps {[r.time_ns for r in self._recent]} "
            f"(retransmission {self.retransmissions})"
        )
        self._published_at = time.monotonic()
        for result in self._recent:
            self._publish(result)

    def _on_command(self, message: JointState) -> None:
        command = conversions.joint_sample(message)
        if self._step < 0 or command.stamp_ns != self._timing.step_stamp(self._step):
            return  # not the command this step waits for (e.g. a repeat): ignored
        if self._step >= self._last_step:
            self.get_logger().info(f"scenario complete after {self._step} steps")
            self.done = True
            return
        self._step += 1
        self._advance(self._plant.step(command.effort))

    def _publish(self, result: StepResult) -> None:
        """The joint state first: it is all the controller waits for (critical path)."""
        stamp = result.time_ns
        self._joints.publish(
            conversions.joint_state(
                stamp, result.q_measured_rad, result.qd_measured_radps, result.tau_applied_nm
            )
        )
        if self._timing.temperature_due(stamp):
            celsius = result.ft_temperature_c[-1] if len(result.ft_temperature_c) else 25.0
            self._temperature.publish(conversions.temperature(stamp, celsius))
        for sample_ns, raw in zip(result.ft_time_ns, result.ft_raw, strict=True):
            self._raw.publish(conversions.wrench(int(sample_ns), raw, conversions.SENSOR_FRAME))
        contact = -result.normal_force_n * self._plant.true_wall.normal
        self._contact.publish(
            conversions.wrench(stamp, np.array([*contact, 0.0, 0.0, 0.0, 0.0]), "base_link")
        )
        self._tip.publish(conversions.point(stamp, result.tip_position_m))
        step = stamp // self._timing.servo_period_ns
        if step % self._clock_every_steps == 0 or step == self._last_step:
            self._clock_publisher.publish(conversions.clock(stamp))


def main(args: list[str] | None = None) -> int:
    return run_node(ArmSimNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
