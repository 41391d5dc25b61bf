"""arm_sim: the pybullet plant — owns time, advances one servo step per torque command.

Publishes ``/clock`` (at ``clock_rate_hz``), ``/joint_states`` (measured:
encoder-quantised position, velocity, effort = applied torque), ``/ft_sensor/raw``
(sensor frame, 3 per step at 3 kHz),
``/ft_sensor/temperature`` and the ground truth ``/arm_sim/contact_wrench`` and
``/arm_sim/tip``. Step ``k+1`` happens when ``/surface_controller/joint_commands``
stamped ``t_k`` arrives. The run starts on ``/arm_sim/start`` (or once the graph matched,
with ``start_when_matched``) and the node exits when the scenario is over.

Safety (the drives' side; :mod:`surface_following.sim.actuator_safety`, docs/safety.md):

* Limits: the plant saturates every torque at ``torque_limits_nm`` and its speed governor
  brakes a joint above ``velocity_limit_radps``; both are counted.
* Bad commands: each command is checked before it reaches pybullet. A stale stamp (older
  than the awaited step: a repeat answering a retransmission) is ignored and counted. A
  wrong length, unknown joint names, NaN/inf efforts or a future stamp reject the command:
  the step is taken with the safe torque ``sat(-D qd_measured)``
  (``brake_damping_nms_per_rad``), counted per reason, and logged at most once per second
  per reason with the count.
* Watchdog: when the awaited command is more than ``command_timeout_s`` late (wall time;
  ``start_timeout_s`` for the first command of the run, while late DDS matching may still
  need retransmissions; both at least 2 x ``retransmit_after_s``, checked at start; a
  stall of arm_sim's own timer counts at most 0.5 s per poll), the node logs and publishes the
  fault, free-runs the plant with the brake torque -- publishing every step as usual, so a
  recorder sees the arm stop -- until the joints are still (``|qd| < 0.01 rad/s``) or
  ``brake_max_s`` of sim time passed, and exits with code 3 (``EXIT_COMMAND_TIMEOUT``).
  The last torque is never held.
* Stop: the first SIGINT or SIGTERM during a run brakes the same way, then the node exits
  with code 0; a second signal ends it at once. (rclpy's own handlers are replaced in
  ``main``: rclpy shuts the context down on SIGINT, after which nothing can be published.)
* Lifecycle (a managed node, :mod:`surface_following.nodes.managed`): no command reaches the
  plant unless the node is active; deactivate brakes a run under way the same way and ends
  it (the node stays, inactive).
* ``/arm_sim/safety`` (DiagnosticArray, transient local) reports the state, the fault and
  the counters, only when they change (rejections, state and fault at once, other counters
  at most every 100 servo steps), never every step.
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from types import FrameType

import numpy as np
import rclpy.signals
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.duration import Duration
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from surface_following.graph import contract, conversions, diagnostics, topics
from surface_following.graph.match_report import MatchReports
from surface_following.nodes.managed import ManagedNode
from surface_following.nodes.node_main import run_node
from surface_following.params import cores, settings
from surface_following.sim import actuator_safety
from surface_following.sim.actuator_safety import (
    CommandCheck,
    CommandWatchdog,
    LogThrottle,
    SafetyCounters,
    SafetyReport,
)
from surface_following.sim.deadline import CommandDeadline
from surface_following.sim.plant import ArmPlant, StepResult

MATCH_SETTLE_POLLS = 10  # x 50 ms
LATCHED_ACK_WAIT = Duration(seconds=1.0)  # at start, for the safety topic's 'waiting'
WAIT_LOG_PERIOD_S = 5.0  # started by hand: what the start still waits for, this often
GIL_SWITCH_INTERVAL_S = 0.0002  # free-running only (Python's default: 0.005 s)
LATENCY_WINDOW_STEPS = 1000  # free-running: commands this many steps late still timed
RETRANSMIT_CHECK_S = 0.1  # wall-time poll of the retransmission and the watchdog [s]
WATCHDOG_MAX_POLL_GAP_S = 0.5  # a longer gap between polls is a stall of arm_sim itself
REJECT_LOG_PERIOD_S = 1.0  # at most one log line per rejection reason and second (wall)
SAFETY_REPORT_EVERY_STEPS = 100  # counters other than rejections: at most every 100 steps
BRAKE_STEPS_PER_TICK = 20  # brake free-run: servo steps per executor callback
BRAKE_TICK_S = 0.001
TICK_JOIN_TIMEOUT_S = 1.0  # deactivate: the tick thread sees the stop within one period
EXIT_COMMAND_TIMEOUT = 3
_LEVELS = {
    "OK": DiagnosticStatus.OK,
    "WARN": DiagnosticStatus.WARN,
    "ERROR": DiagnosticStatus.ERROR,
}


class ArmSimNode(ManagedNode):
    """Converts commands to torques for the plant and the plant's results to messages.

    A managed node (:mod:`surface_following.nodes.managed`): configure builds the plant and
    the endpoints, activate lets a run start, deactivate brakes a run under way to a stop
    (the run is then over: cleanup and configure again for a new one). While not active,
    commands are counted and ignored: no torque reaches the plant.
    """

    def __init__(self) -> None:
        super().__init__("arm_sim", settings.SHARED + settings.ARM_SIM)
        self._start_when_matched = self.values["start_when_matched"]
        self._retransmit_after_s = self.values["retransmit_after_s"]
        self._lock = threading.RLock()  # free-running: the tick thread and the callbacks
        self._plant: ArmPlant | None = None  # configured
        self.ignored_commands = 0  # commands that came while the node was not active
        self.stop_requested = False
        self.done = False
        self.exit_code = 0
        self.create_service(Trigger, topics.relative(topics.START_SERVICE), self._on_start)
        # started by hand: the other nodes' reports say when every lockstep pair matched
        self._reports = MatchReports(self) if self._start_when_matched else None
        self.diagnostics = diagnostics.Updater(
            self, contract.ARM_SIM, self.summary, self.values["diagnostics_period_s"], self._sim_ns
        )

    def configure(self) -> None:
        """The plant at its initial state, a run not yet started, the endpoints."""
        core = cores.build_arm_sim(self.values, self.get_name())
        self._frames = cores.frames(self.get_name(), self.values)
        self._timing = core.timing
        self._last_step = core.last_step
        self._clock_every_steps = core.clock_every_steps
        self._start_timeout_s = core.start_timeout_s
        self._command_timeout_s = core.command_timeout_s
        self._brake_max_steps = core.brake_max_steps
        self._deadline = core.deadline  # None: lockstep
        self._step = -1  # not started
        self._matched_polls = 0
        self._recent: list[StepResult] = []
        self._published_at = 0.0
        self._watchdog = CommandWatchdog(WATCHDOG_MAX_POLL_GAP_S)
        self._arrived: dict[int, np.ndarray] = {}  # wall: the awaited step's command
        self._sent_at: dict[int, float] = {}  # wall: stamp → when its state was published
        self.latencies_s: list[float] = []  # wall: command arrival − its state's publication
        self._brake_steps = 0
        self._brake_exit_code: int | None = None
        self._ticks: threading.Thread | None = None  # free-running: the servo tick thread
        self._safety = SafetyCounters()
        self._report = SafetyReport(SAFETY_REPORT_EVERY_STEPS)
        self._reject_log = LogThrottle(REJECT_LOG_PERIOD_S)
        self._wait_log = LogThrottle(WAIT_LOG_PERIOD_S)
        self.retransmissions = 0
        self._plant = core.plant()
        self._clock_publisher = self.publisher(topics.CLOCK)
        self._joints = self.publisher(topics.JOINT_STATES)
        self._raw = self.publisher(topics.FT_RAW)
        self._temperature = self.publisher(topics.FT_TEMPERATURE)
        self._contact = self.publisher(topics.TRUE_CONTACT)
        self._tip = self.publisher(topics.TRUE_TIP)
        # the drives' state is visible in every state: not a lifecycle publisher
        self._safety_publisher = self.own(topics.create_publisher(self, topics.ARM_SAFETY))
        self.own(
            topics.create_subscription(
                self,
                topics.JOINT_COMMANDS,
                self._on_command,
                latest_only=self._deadline is not None,
            )
        )
        self._gate = topics.resolved_gate(self, topics.LOCKSTEP_MATCHES)
        self._match_timer = self.own(self.create_timer(0.05, self._start_if_matched))
        self._report_safety()

    def release(self) -> None:
        with self._lock:
            if self._plant is not None:
                self._plant.close()
            self._plant = None

    def deactivate(self) -> None:
        """Brake a run under way until the joints are still (published), then stop it; a
        brake already under way (a signal, the watchdog) is finished here, its exit code
        kept. The free-running tick thread has ended when this returns."""
        with self._lock:
            if self._safety.state == "running":
                self.get_logger().warn("deactivate: braking the run to a stop")
                self._start_brake(None)
            while self._safety.state == "braking":
                self._brake_tick()
        if self._ticks is not None:
            self._ticks.join(TICK_JOIN_TIMEOUT_S)

    @property
    def final_stamp_ns(self) -> int:
        """Once ``done``: the stamp of the run's last step [ns] (the plant's time)."""
        return self._sim_ns()

    def _sim_ns(self) -> int:
        return 0 if self._plant is None else self._plant.time_ns

    def summary(self) -> diagnostics.Summary:
        """``/diagnostics``: the drives' state, fault and counters (those of /arm_sim/safety),
        the step, the sim time and the retransmissions, at /arm_sim/safety's level."""
        lifecycle = {"lifecycle": self.lifecycle_state, "ignored_commands": self.ignored_commands}
        with self._lock:
            if self._plant is None:  # unconfigured: no plant, no run
                return diagnostics.summary_of("OK", self.lifecycle_state, lifecycle)
            safety = self._safety
            values = {
                **dict(safety.key_values()),
                "step": max(self._step, 0),
                "last_step": self._last_step,
                "sim_time_s": self._plant.time_ns / 1e9,
                "retransmissions": self.retransmissions,
                **lifecycle,
            }
        fault = "" if safety.fault == "none" else f": fault {safety.fault}"
        return diagnostics.summary_of(safety.level, safety.state + fault, values)

    def _start_if_matched(self) -> None:
        """With ``start_when_matched``: start once the four nodes' lockstep endpoints have
        been seen and every reporter's endpoints (the four nodes', a recorder's started
        before) have matched (``matching``), for a settling period."""
        if self._reports is None or self._step >= 0 or not self.active:
            return
        missing = topics.missing_matches(self, self._gate) or self._reports.missing(
            settings.NODE_NAMES, self._gate
        )
        if missing:
            self._matched_polls = 0
            if self._wait_log.event("waiting", time.monotonic()):
                self.get_logger().info(f"waiting to start for: {'; '.join(missing)}")
            return
        self._matched_polls += 1
        if self._matched_polls >= MATCH_SETTLE_POLLS:
            self._begin()

    def _on_start(self, _request: Trigger.Request, response: Trigger.Response):
        response.success = self.active and self._step < 0
        if not self.active:
            response.message = f"refused: arm_sim is {self.lifecycle_state}; activate it first"
        else:
            response.message = "started" if response.success else f"already at step {self._step}"
        if response.success:
            self._begin()
        return response

    def _begin(self) -> None:
        self._match_timer.cancel()
        # Every matched reader gets the latched "waiting" before "running" replaces it
        # (depth 1): a late-joiner's history sample is sent after the match, not at it.
        if not self._safety_publisher.wait_for_all_acked(LATCHED_ACK_WAIT):
            self.get_logger().warning("a reader of the safety topic did not acknowledge 'waiting'")
        self._step = 0
        self._safety.state = "running"
        self.get_logger().info(f"run starts: {self._last_step} servo steps")
        self._watchdog.restart(time.monotonic(), self._start_timeout_s)
        self._advance(self._plant.initial_result())
        self.own(self.create_timer(RETRANSMIT_CHECK_S, self._on_wall_timer))
        if self._deadline is not None:
            self._safety.deadline = self._deadline.counters
            self._period_s = self._timing.servo_period_ns / 1e9
            # the executor's callbacks hold the GIL at most this long before the ticks run
            sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
            self._ticks = threading.Thread(target=self._tick_loop, name="servo ticks", daemon=True)
            self._ticks.start()

    def _advance(self, result: StepResult) -> None:
        self._recent = [*self._recent[-1:], result]
        self._published_at = time.monotonic()
        if self._deadline is not None:  # a late command's latency is measured too
            self._sent_at[result.time_ns] = self._published_at
            self._sent_at.pop(
                result.time_ns - LATENCY_WINDOW_STEPS * self._timing.servo_period_ns, None
            )
        self._publish(result)
        self._report_safety()

    def _on_wall_timer(self) -> None:
        """While waiting for a command: the watchdog, then the retransmission."""
        with self._lock:
            if self._safety.state != "running":
                return
            if self._watchdog.waited_too_long(time.monotonic()):
                self._trip_watchdog()
            elif self._deadline is None:  # free-running: time does not wait, nothing to repeat
                self._retransmit_if_stalled()

    def _trip_watchdog(self) -> None:
        self._safety.watchdog_trips += 1
        self._safety.fault = "command_timeout"
        self.get_logger().error(
            f"watchdog: no command for step {self._step} within {self._watchdog.timeout_s} s "
            "(wall time; start_timeout_s for step 0, else command_timeout_s): braking, then "
            "exiting with code "
            f"{EXIT_COMMAND_TIMEOUT}"
        )
        self._start_brake(EXIT_COMMAND_TIMEOUT)

    def request_stop(self, reason: str) -> None:
        """Stop on request (a signal): brake first if a run is under way, then exit."""
        with self._lock:
            if self._plant is not None and self._safety.state == "running":
                self.get_logger().warn(f"{reason}: braking before exit")
                self._start_brake(self.exit_code)
            elif self._plant is None or self._safety.state != "braking":
                self.get_logger().info(f"{reason}: exiting")
                self.done = True

    def _start_brake(self, exit_code: int | None) -> None:
        """Brake to a stop, then exit with ``exit_code``: a few steps per executor callback.
        ``exit_code`` None (deactivate): brake at once, then stay, the run over."""
        self._safety.state = "braking"
        self._brake_exit_code = exit_code
        self._report_safety()
        if exit_code is not None:
            self.own(self.create_timer(BRAKE_TICK_S, self._brake_tick))
            return
        while self._safety.state == "braking":
            self._brake_tick()

    def _brake_tick(self) -> None:
        """Free-run the plant with the brake torque, a few steps per callback."""
        if self._safety.state != "braking":
            return
        for _ in range(BRAKE_STEPS_PER_TICK):
            qd = self._recent[-1].qd_radps
            if actuator_safety.brake_over(qd, self._brake_steps, self._brake_max_steps):
                self._finish_brake(qd)
                return
            self._brake_steps += 1
            self._safety.brake_steps = self._brake_steps
            self._step += 1
            self._advance(self._plant.step(self._plant.safe_torque()))

    def _finish_brake(self, qd: np.ndarray) -> None:
        still = "still" if actuator_safety.is_still(qd) else "NOT still"
        code = self._brake_exit_code
        after = "the run is over (inactive)" if code is None else f"exit code {code}"
        self.get_logger().warn(
            f"braked for {self._brake_steps} servo steps: joints {still} "
            f"(|qd| = {np.abs(qd).round(4).tolist()} rad/s); {after}"
        )
        self._safety.state = "stopped"
        self._report_safety()
        if code is not None:
            self.exit_code = code
        if code is not None or self.stop_requested:  # a signal during a deactivate's brake
            self.done = True

    def _retransmit_if_stalled(self) -> None:
        """Publish the last two steps again when their command is overdue.

        A message lost in transit (typically while DDS is still matching at the start)
        would stall the lockstep; every node answers a repeated input with the output it
        cached for that stamp, so a repeat changes no result.
        """
        if time.monotonic() - self._published_at < self._retransmit_after_s:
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

    def _tick_loop(self) -> None:
        """Free-running: the drives' own loop on the steady clock, a thread as a real
        driver's hardware loop is. One servo step per period; a tick more than a period late
        is an overrun and the schedule restarts from it (no burst of steps to catch up)."""
        next_tick = time.monotonic() + self._period_s
        while True:
            if (delay := next_tick - time.monotonic()) > 0:
                time.sleep(delay)
            with self._lock:
                if self._safety.state != "running":
                    return
                now = time.monotonic()
                overrun = now - next_tick > self._period_s
                self._on_tick(overrun)
            next_tick = (now if overrun else next_tick) + self._period_s

    def _on_tick(self, overrun: bool) -> None:
        """One free-running step, with the step's command if it came before the tick."""
        self._deadline.tick(overrun)
        torque = self._arrived.pop(self._timing.step_stamp(self._step), None)
        _, applied = self._deadline.at_tick(torque)
        self._arrived.clear()  # anything for an earlier step is late (counted on arrival)
        if self._step >= self._last_step:
            self._complete()
            return
        self._step += 1
        self._advance(self._plant.step(self._plant.safe_torque() if applied is None else applied))

    def _on_command(self, message: JointState) -> None:
        if not self.active:
            self.ignored_commands += 1  # inactive: no torque reaches the plant
            return
        if self._safety.state != "running":
            return  # not started, braking or over
        if self._deadline is not None:
            self._on_command_free_running(message)
            return
        check = actuator_safety.check_command(
            message.name,
            message.effort,
            conversions.from_time(message.header.stamp),
            self._timing.step_stamp(self._step),
        )
        if check.stale:
            self._safety.stale_commands += 1  # a repeat answering a retransmission
            return
        torque = check.torque_nm if check.accepted else self._reject(check)
        self._watchdog.restart(time.monotonic(), self._command_timeout_s)
        if self._step >= self._last_step:
            self._complete()
            return
        self._step += 1
        self._advance(self._plant.step(torque))

    def _on_command_free_running(self, message: JointState) -> None:
        """Keep the command for its step's tick; one for a step already taken is late."""
        with self._lock:
            self._keep_command(message)

    def _keep_command(self, message: JointState) -> None:
        now = time.monotonic()
        stamp_ns = conversions.from_time(message.header.stamp)
        if (sent := self._sent_at.get(stamp_ns)) is not None:
            self.latencies_s.append(now - sent)
        awaited = self._timing.step_stamp(self._step)
        check = actuator_safety.check_command(message.name, message.effort, stamp_ns, awaited)
        if check.stale:
            self._deadline.late()
            return
        torque = check.torque_nm if check.accepted else self._reject(check)
        self._watchdog.restart(now, self._command_timeout_s)
        self._arrived[stamp_ns] = torque

    def _reject(self, check: CommandCheck) -> np.ndarray:
        """Count and (rate-limited) log a rejected command; return the safe torque."""
        torque = self._plant.safe_torque()
        self._safety.rejected[check.reason] += 1
        if count := self._reject_log.event(check.reason, time.monotonic()):
            self.get_logger().warn(
                f"rejected the command for step {self._step} ({check.reason}: {check.detail}); "
                f"applying the brake torque {torque.round(3).tolist()} N·m "
                f"({count} {check.reason} rejection(s) since the last such line)"
            )
        return torque

    def _complete(self) -> None:
        self.get_logger().info(f"scenario complete after {self._step} steps")
        if self._deadline is not None:
            self.get_logger().info(free_running_summary(self._deadline, self.latencies_s))
        self._safety.state = "done"
        self._report_safety()
        self.done = True

    def _report_safety(self) -> None:
        """Publish ``/arm_sim/safety`` when :class:`SafetyReport` says it is due."""
        plant = self._plant
        self._safety.torque_saturations = plant.torque_saturation_count
        self._safety.speed_limit_events = plant.speed_limit_count
        self._safety.overspeed_steps = plant.velocity_limit_count
        pairs = self._report.due(self._safety, max(self._step, 0))
        if pairs is not None:
            self._safety_publisher.publish(
                safety_message(plant.time_ns, self._safety.level, self._safety.fault, pairs)
            )

    def _publish(self, result: StepResult) -> None:
        """The joint state first: it is all the controller waits for (critical path)."""
        stamp, base, sensor = result.time_ns, self._frames.base, self._frames.sensor
        self._joints.publish(
            conversions.joint_state(
                stamp, result.q_measured_rad, result.qd_measured_radps, result.tau_applied_nm, base
            )
        )
        if self._timing.temperature_due(stamp):
            celsius = result.ft_temperature_c[-1] if len(result.ft_temperature_c) else 25.0
            self._temperature.publish(conversions.temperature(stamp, celsius, sensor))
        for sample_ns, raw in zip(result.ft_time_ns, result.ft_raw, strict=True):
            self._raw.publish(conversions.wrench(int(sample_ns), raw, sensor))
        contact = -result.normal_force_n * self._plant.true_wall.normal
        wrench = np.array([*contact, 0.0, 0.0, 0.0, 0.0])
        self._contact.publish(conversions.wrench(stamp, wrench, base))
        self._tip.publish(conversions.point(stamp, result.tip_position_m, base))
        step = stamp // self._timing.servo_period_ns
        if step % self._clock_every_steps == 0 or step == self._last_step:
            self._clock_publisher.publish(conversions.clock(stamp))


def free_running_summary(deadline: CommandDeadline, latencies_s: list[float]) -> str:
    """One log line: the deadline counters and the command latency percentiles [µs]."""
    counts = ", ".join(f"{key} {value}" for key, value in deadline.counters.key_values())
    if not latencies_s:
        return f"free-running: {counts}; no command latency measured"
    p50, p99, top = np.percentile(np.array(latencies_s) * 1e6, [50, 99, 100])
    return (
        f"free-running: {counts}; command latency p50 {p50:.0f} us, p99 {p99:.0f} us, "
        f"max {top:.0f} us over {len(latencies_s)} commands"
    )


def safety_message(
    stamp_ns: int, level: str, fault: str, pairs: list[tuple[str, str]]
) -> DiagnosticArray:
    """``/arm_sim/safety``: one status ``arm_sim``, message = the fault, values = counters."""
    message = DiagnosticArray()
    message.header.stamp = conversions.to_time(stamp_ns)
    entry = DiagnosticStatus(level=_LEVELS[level], name="arm_sim", hardware_id="drives")
    entry.message = fault
    entry.values = [KeyValue(key=key, value=value) for key, value in pairs]
    message.status = [entry]
    return message


def node_that_brakes_on_signals() -> ArmSimNode:
    """The node, with SIGINT/SIGTERM routed to :meth:`ArmSimNode.request_stop`.

    rclpy's handlers would shut the context down before the node could publish its
    braking; the first signal requests the stop, a second one ends the process at once.
    """
    node = ArmSimNode()
    rclpy.signals.uninstall_signal_handlers()

    def on_signal(number: int, _frame: FrameType | None) -> None:
        if node.stop_requested:
            raise KeyboardInterrupt
        node.stop_requested = True
        node.request_stop(signal.Signals(number).name)

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    return node


def main(args: list[str] | None = None) -> int:
    return run_node(node_that_brakes_on_signals, args)


if __name__ == "__main__":
    raise SystemExit(main())
