"""surface_controller: the servo DSP — publishes the torque command of every servo step.

Step ``k`` waits for ``/joint_states`` stamped ``t_k`` and, for ``k ≥ 1``, for the
supervisor status and the filtered wrench stamped ``t_{k−1}`` (the pipelined stamp
contract, see ``surface_following.graph.lockstep``); it then runs the core's law for the phase
and publishes ``/surface_controller/joint_commands`` stamped ``t_k``. For plots it also
publishes the desired tip, the tracking error, ``β̂`` and the normal-direction signals.

A core error during a step is a fault: the controller logs it, commands only the brake
``sat(−F_v q̇)`` from then on and exits with code 3 when stopped.

The law's gains (Λ_p, F_v, Γ, λ_tn and its boundary layer, β_f) are live: ``ros2 param
set`` changes them from the next step, refused while the newest status says TRANSITION,
CONSTRAINED or SAFE_STOP (:mod:`surface_following.params.live`).
"""

from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState

from surface_following.graph import contract, conversions, diagnostics, topics
from surface_following.graph.lockstep import RecentAnswers, StampStore
from surface_following.nodes.node_main import EXIT_RUNTIME_FAULT, run_node
from surface_following.params import cores, settings
from surface_following.params.live import LiveParameters
from surface_following.params.parameters import declare_parameters, node_options
from surface_following_core.errors import SurfaceFollowingError
from surface_following_core.phase import Phase

# Free-running: the step's status and wrench are older than max_input_age_steps, so the
# step is taken as SAFE_STOP (the brake), with no impact news.
STALE = conversions.SupervisorStatus(
    stamp_ns=-1,
    phase=Phase.SAFE_STOP,
    reason="stale inputs",
    wall_shift_m=0.0,
    impact_stamp_ns=None,
)


class SurfaceControllerNode(Node):
    """Converts the step's inputs, calls the core's servo controller, publishes the torque."""

    def __init__(self) -> None:
        super().__init__("surface_controller", **node_options("surface_controller"))
        values = declare_parameters(self, settings.SHARED + settings.SURFACE_CONTROLLER)
        core = cores.build_surface_controller(values, self.get_name())
        self._base_frame = cores.frames(self.get_name(), values).base
        self._timing = core.timing
        self._servo = core.servo
        self._status_phase = (-1, Phase.FREE)  # the newest status received: stamp [ns], phase
        self.live = LiveParameters(
            self,
            settings.SURFACE_CONTROLLER,
            values,
            lambda changed: settings.control_gains(self.get_name(), changed),
            self._servo.set_gains,
            lambda: self._status_phase[1],
        )
        self._max_age_ns = core.max_input_age_ns  # None: lockstep
        self.free_running = {"older_inputs": 0, "stale_braked": 0, "skipped": 0}
        self._joints: StampStore[conversions.JointSample] = StampStore()
        self._statuses: StampStore[conversions.SupervisorStatus] = StampStore()
        self._wrenches: StampStore[np.ndarray] = StampStore()
        self._next_ns = 0
        self.exit_code = 0
        self._answers: RecentAnswers[JointState] = RecentAnswers()
        self._command = topics.create_publisher(self, topics.JOINT_COMMANDS)
        self._desired = topics.create_publisher(self, topics.DESIRED_TIP)
        self._tracking = topics.create_publisher(self, topics.TRACKING_ERROR)
        self._beta = topics.create_publisher(self, topics.BETA_HAT)
        self._normal = topics.create_publisher(self, topics.NORMAL)
        free_running = self._max_age_ns is not None
        topics.create_subscription(self, topics.JOINT_STATES, self._on_joints, free_running)
        topics.create_subscription(self, topics.SUPERVISOR_STATUS, self._on_status)
        topics.create_subscription(self, topics.FT_WRENCH_SERVO, self._on_wrench)
        self._mode, self._phase, self._fault = values["mode"], Phase.FREE, "none"
        self._saturated_steps = 0
        period_s = values["diagnostics_period_s"]
        self.diagnostics = diagnostics.Updater(
            self, contract.SURFACE_CONTROLLER, self.summary, period_s
        )

    def summary(self) -> diagnostics.Summary:
        """``/diagnostics``: mode, phase, steps answered, saturated steps (and free-running,
        the steps on older or stale inputs); ERROR after a fault, WARN while braking."""
        period_ns = self._timing.servo_period_ns
        values = {
            "mode": self._mode,
            "phase": self._phase.value,
            "steps_answered": self._next_ns // period_ns - self.free_running["skipped"],
            "sim_time_s": max(self._next_ns - period_ns, 0) / 1e9,
            "saturated_steps": self._saturated_steps,
            "fault": self._fault,
        }
        if self._max_age_ns is not None:
            values.update({f"{key}_steps": n for key, n in self.free_running.items()})
        stale = self.free_running["stale_braked"]
        return diagnostics.summarize(
            values,
            f"{self._phase.value} ({self._mode})",
            [
                (self._fault != "none", "ERROR", f"fault: {self._fault}: braking"),
                (self._phase is Phase.SAFE_STOP, "WARN", "braking: the supervisor's SAFE_STOP"),
                (stale > 0, "WARN", f"{stale} steps braked on stale inputs"),
            ],
        )

    @property
    def answered_ns(self) -> int:
        """The stamp of the newest step answered [ns]; -1 before the first."""
        return self._next_ns - self._timing.servo_period_ns

    def _on_joints(self, message: JointState) -> None:
        sample = conversions.joint_sample(message)
        if sample.stamp_ns < self._next_ns:  # arm_sim repeated a step: repeat its command
            if (answer := self._answers.get(sample.stamp_ns)) is not None:
                self._command.publish(answer)
            return
        self._joints.put(sample.stamp_ns, sample)
        self._try_step()

    def _on_status(self, message: DiagnosticArray) -> None:
        status = conversions.status_from_message(message)
        self._statuses.put(status.stamp_ns, status)
        if status.stamp_ns >= self._status_phase[0]:  # a repeated older one is not news
            self._status_phase = (status.stamp_ns, status.phase)
        self._try_step()

    def _on_wrench(self, message: WrenchStamped) -> None:
        stamp_ns, values = conversions.wrench_values(message)
        self._wrenches.put(stamp_ns, values)
        self._try_step()

    def _try_step(self) -> None:
        """Run every step whose inputs (by the stamp contract) have all arrived; free-running,
        only the newest joint state's step, on the latest inputs that are not stale."""
        if self._max_age_ns is not None and (stamps := self._joints.stamps()):
            newest = max(self._next_ns, stamps[-1])
            self.free_running["skipped"] += (
                newest - self._next_ns
            ) // self._timing.servo_period_ns
            self._next_ns = newest
        while (inputs := self._inputs(self._next_ns)) is not None:
            joints, status, force = inputs
            out = self._step(joints, status, force)
            self._publish(joints.stamp_ns, out)
            self._next_ns += self._timing.servo_period_ns
            keep_from = joints.stamp_ns - (self._max_age_ns or 0)
            for store in (self._joints, self._statuses, self._wrenches):
                store.drop_before(keep_from)

    def _step(self, joints, status, force):
        """The core's step; a core error or a fault the core latched means braking for good."""
        q, qd = joints.position, joints.velocity
        self._phase = status.phase if status else Phase.FREE
        try:
            out = self._servo.step(
                joints.stamp_ns,
                q,
                qd,
                self._phase,
                force,
                status.impact_stamp_ns if status else None,
                status.wall_shift_m if status else 0.0,
            )
        except SurfaceFollowingError as error:
            out = self._servo.fault(joints.stamp_ns, q, qd, force, str(error))
        self._saturated_steps += int(out.saturated)
        if out.fault is not None and self.exit_code == 0:
            self.exit_code, self._fault = EXIT_RUNTIME_FAULT, out.fault
            self.get_logger().error(f"fault: {out.fault}: braking for the rest of the run")
        return out

    def _inputs(self, stamp_ns: int):
        joints = self._joints.get(stamp_ns)
        previous = self._timing.previous(stamp_ns)
        if joints is None:
            return None
        if previous is None:
            return joints, None, np.zeros(3)
        status, wrench = self._statuses.get(previous), self._wrenches.get(previous)
        if status is not None and wrench is not None:
            return joints, status, wrench[:3]
        if self._max_age_ns is None:
            return None  # lockstep: wait for them
        status_at = self._statuses.latest(previous, self._max_age_ns)
        wrench_at = self._wrenches.latest(previous, self._max_age_ns)
        if status_at is None or wrench_at is None:
            self.free_running["stale_braked"] += 1
            return joints, STALE, np.zeros(3)
        self.free_running["older_inputs"] += 1
        return joints, status_at[1], wrench_at[1][:3]

    def destroy_node(self) -> None:
        if self._max_age_ns is not None:
            counts = ", ".join(f"{key} {value}" for key, value in self.free_running.items())
            self.get_logger().info(f"free-running: steps with {counts}")
        super().destroy_node()

    def _publish(self, stamp_ns: int, out) -> None:
        base = self._base_frame
        self._command.publish(
            conversions.joint_state(stamp_ns, out.q_d, out.qd_d, out.tau_nm, base)
        )
        self._desired.publish(conversions.point(stamp_ns, out.x_d, base))
        self._tracking.publish(
            conversions.joint_state(stamp_ns, out.e, out.e_v, out.tau_unsaturated_nm, base)
        )
        self._beta.publish(conversions.vector3(stamp_ns, out.beta_hat))
        normal = np.array([out.normal_position_error_m, out.normal_force_n, float(out.saturated)])
        self._normal.publish(conversions.vector3(stamp_ns, normal, base))


def main(args: list[str] | None = None) -> int:
    return run_node(SurfaceControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
