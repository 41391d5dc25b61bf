"""The transport benchmark's worker processes: message-only stand-ins for the four nodes.

Each worker is an rclpy node with the real node's name that publishes and subscribes its
flows (``transport_flows.FLOWS``) with the contract's types and QoS, answers by the
lockstep's stamp gating (``surface_following.graph.lockstep``) and computes nothing: every
message is prebuilt once and only its stamp changes. The parent (``transport_bench``)
starts them as ``python -m surface_following.bench.transport_bench --worker NAME`` and
talks to them by lines on stdin/stdout.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import select
import signal
import sys
import time
from collections import Counter, deque
from collections.abc import Callable, Sequence
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String

from surface_following.bench.transport_flows import (
    ARM_SIM,
    FLOWS,
    FT_SENSOR,
    PHASE_SUPERVISOR,
    SIM_TIME_NODES,
    SURFACE_CONTROLLER,
    TIMING,
    Flow,
    flows_of,
    lever_flows,
)
from surface_following.graph import conversions, topics
from surface_following.graph.lockstep import NS_PER_S, StampStore
from surface_following.nodes.node_main import run_node
from surface_following_core.phase import Phase
from surface_following_core.task import SupervisorOutput

READY_POLL_S = 0.05
READY_SETTLE_POLLS = 6  # x READY_POLL_S with every match complete before "ready"
PROGRESS_EVERY_STEPS = 500
LINE_PREFIX = "transport_bench:"  # of every protocol line on a worker's stdout


# ------------------------------------------------------------------ prebuilt messages


def _prebuilt_messages() -> dict[str, Any]:
    """One message per topic of the contract, stamp 0.

    Realistic (the shapes ``conversions`` gives them) for the topics listed here; a topic
    added to the contract but not here travels as its type's default message, which is
    smaller than a real one: give it a realistic message to measure its true cost.
    """
    q, qd, tau = (0.61, 1.12), (0.05, -0.08), (12.4, -3.1)
    sensor = conversions.SENSOR_FRAME
    base = conversions.BASE_FRAME
    status = SupervisorOutput(
        stamp_ns=0,
        phase=Phase.CONSTRAINED,
        reason="impact detected (f_n 6.21 N > 5.0 N for 3 samples): TRANSITION",
        changed=False,
        wall_shift_m=-0.0049871,
        impact_stamp_ns=1_803_000_000,
        normal_force_n=44.8713,
        normal_velocity_mps=0.000213,
    )
    realistic = {
        topics.CLOCK: conversions.clock(0),
        topics.JOINT_STATES: conversions.joint_state(0, q, qd, tau),
        topics.FT_RAW: conversions.wrench(0, (1.2, -0.4, 52.3, 0.02, -0.31, 0.004), sensor),
        topics.FT_TEMPERATURE: conversions.temperature(0, 25.31),
        topics.TRUE_CONTACT: conversions.wrench(0, (-45.1, 0.0, 0.0, 0.0, 0.0, 0.0), base),
        topics.TRUE_TIP: conversions.point(0, (0.5451, 0.0712)),
        topics.FT_WRENCH: conversions.wrench(0, (-44.9, 0.3, 0.1, 0.0, 0.01, 0.0), base),
        topics.FT_WRENCH_SERVO: conversions.wrench(0, (-44.9, 0.3, 0.1, 0.0, 0.01, 0.0), base),
        topics.SUPERVISOR_STATUS: conversions.supervisor_status(status),
        topics.PHASE: String(data=Phase.CONSTRAINED.value),
        topics.WALL_ESTIMATE: conversions.wall_pose(0, 0.545, 0.0),
        topics.JOINT_COMMANDS: conversions.joint_state(0, q, qd, tau),
        topics.DESIRED_TIP: conversions.point(0, (0.545, 0.0715)),
        topics.TRACKING_ERROR: conversions.joint_state(0, (1e-4, -2e-4), (1e-3, 0.0), tau),
        topics.BETA_HAT: conversions.vector3(0, (1.93, 0.17, 0.23)),
        topics.NORMAL: conversions.vector3(0, (0.0003, 44.87, 0.0), base),
        topics.ARM_SAFETY: _safety_message(),
    }
    return {
        name: realistic[name] if name in realistic else topics.message_type(name)()
        for name in topics.GRAPH
    }


def _safety_message() -> DiagnosticArray:
    """Shaped like ``arm_sim.safety_message``: one ``arm_sim`` status, 15 counters."""
    counters = [("state", "running"), ("fault", "none")]
    for name in ("torque_saturations", "speed_limit_events", "overspeed_steps"):
        counters += [(f"{name}_{joint}", "0") for joint in conversions.JOINT_NAMES]
    reasons = ("wrong_length", "unknown_joint_names", "non_finite", "future_stamp")
    counters += [(f"rejected_{reason}", "0") for reason in reasons]
    counters += [("ignored_stale_commands", "0"), ("watchdog_trips", "0"), ("brake_steps", "0")]
    entry = DiagnosticStatus(level=DiagnosticStatus.OK, name="arm_sim", hardware_id="drives")
    entry.message = "none"
    entry.values = [KeyValue(key=key, value=value) for key, value in counters]
    message = DiagnosticArray()
    message.status = [entry]
    return message


def _stamp_of(message: Any) -> Any:
    """The ``builtin_interfaces/Time`` inside ``message`` that carries its stamp, if any."""
    if hasattr(message, "clock"):
        return message.clock
    return message.header.stamp if hasattr(message, "header") else None


def _ns(message: Any) -> int:
    """Header stamp of ``message`` [ns]."""
    stamp = message.header.stamp
    return stamp.sec * NS_PER_S + stamp.nanosec


# ------------------------------------------------------------------ worker processes


def _emit(kind: str, payload: Any = "") -> None:
    """One protocol line to the parent on stdout."""
    text = payload if isinstance(payload, str) else json.dumps(payload)
    print(f"{LINE_PREFIX}{kind} {text}", flush=True)


class _Worker(Node):
    """Publishes and subscribes per :data:`FLOWS`; reports ``ready`` once fully matched."""

    def __init__(
        self,
        name: str,
        cycles: int,
        warmup: int,
        expected: dict[str, tuple[int, int]],
        flows: tuple[Flow, ...] = FLOWS,
    ) -> None:
        overrides = [Parameter("use_sim_time", value=True)] if name in SIM_TIME_NODES else []
        super().__init__(name, parameter_overrides=overrides)
        self.worker_name = name
        self.done = False
        self.exit_code = 0
        self.cycles = cycles
        self.last = cycles - 1
        self.warmup = warmup
        self.period_ns = TIMING.servo_period_ns
        self.published: Counter[str] = Counter()
        self.received: Counter[str] = Counter()
        self.repeats = 0
        self.steps = 0
        self.cpu_steady_s = 0.0
        self.wall_steady_s = 0.0
        self._steady_start: tuple[float, float] | None = None
        self.finished_at = 0.0
        self._expected = expected
        self._ready_polls = 0
        self.own_flows = flows_of(name, flows)  # what this worker publishes, in order
        messages = _prebuilt_messages()
        self._out: dict[str, tuple[Any, Any, Any]] = {}
        for flow in self.own_flows:
            message = messages[flow.topic]
            publisher = topics.create_publisher(self, flow.topic)
            self._out[flow.topic] = (publisher, message, _stamp_of(message))
        for flow in self.own_flows:
            if flow.every_steps == 0:
                self.send(flow.topic, 0)  # latched, published at start-up (and on change)
        handlers = self.handlers()
        for flow in flows:
            if name not in flow.subscribers or flow.topic == topics.CLOCK:
                continue  # /clock: the time source subscribes (use_sim_time)
            topics.create_subscription(self, flow.topic, handlers[flow.topic])
        # A steady clock: with use_sim_time a ROS-time timer would wait for /clock.
        self.steady_clock = Clock(clock_type=ClockType.STEADY_TIME)
        self._ready_timer = self.create_timer(
            READY_POLL_S, self._check_ready, clock=self.steady_clock
        )

    def handlers(self) -> dict[str, Callable[[Any], None]]:
        """``topic -> callback`` of every flow this worker subscribes (not ``/clock``)."""
        return {}

    def send(self, topic: str, stamp_ns: int) -> None:
        """Publish the prebuilt message of ``topic`` stamped ``stamp_ns``."""
        publisher, message, stamp = self._out[topic]
        if stamp is not None:
            stamp.sec, stamp.nanosec = divmod(stamp_ns, NS_PER_S)
        publisher.publish(message)
        self.published[topic] += 1

    def step_done(self, k: int) -> None:
        """Bookkeeping after this worker's output for step ``k``: steady timing, the end."""
        self.steps += 1
        if k == self.warmup:
            self.steady_begins()
        if k == self.last:
            self.finish()

    def steady_begins(self) -> None:
        """Start the steady-state wall [s] and CPU [s] clocks."""
        self._steady_start = (time.perf_counter(), time.process_time())

    def finish(self) -> None:
        """Stop the steady clocks; ``run_node`` then waits for acks and exits."""
        if self._steady_start is not None:
            self.wall_steady_s = time.perf_counter() - self._steady_start[0]
            self.cpu_steady_s = time.process_time() - self._steady_start[1]
        self.finished_at = time.perf_counter()
        self.done = True

    def _matched(self) -> bool:
        if topics.missing_matches(self, self._expected):
            return False
        for publisher in self.publishers:
            need = self._expected.get(publisher.topic_name)
            if need is not None and publisher.get_subscription_count() < need[1]:
                return False
        for subscription in self.subscriptions:
            need = self._expected.get(subscription.topic_name)
            if need is not None and subscription.get_publisher_count() < need[0]:
                return False
        return True

    def _check_ready(self) -> None:
        """Every pair matched (graph counts and this node's own endpoints) for a while."""
        self._ready_polls = self._ready_polls + 1 if self._matched() else 0
        if self._ready_polls >= READY_SETTLE_POLLS:
            self._ready_timer.cancel()
            _emit("ready")
            self.on_ready()

    def on_ready(self) -> None:
        """Called once this worker is matched."""

    def report(self) -> dict:
        return {
            "name": self.worker_name,
            "steps": self.steps,
            "published": dict(self.published),
            "received": dict(self.received),
            "repeats": self.repeats,
            "cpu_steady_s": self.cpu_steady_s,
            "wall_steady_s": self.wall_steady_s,
        }


class _ArmSim(_Worker):
    """Publishes step ``k+1`` when the command stamped ``t_k`` arrives; starts on ``start``."""

    def __init__(self, *args: Any) -> None:
        super().__init__(ARM_SIM, *args)
        self._step = -1
        self._started_at = 0.0
        self.run_wall_s = 0.0
        self._start_timer = None

    def handlers(self) -> dict[str, Callable[[Any], None]]:
        return {topics.JOINT_COMMANDS: self._on_command}

    def on_ready(self) -> None:
        self._start_timer = self.create_timer(
            READY_POLL_S, self._poll_start, clock=self.steady_clock
        )

    def _poll_start(self) -> None:
        """Start on a ``start`` line from the parent on stdin; exit 1 if stdin closes."""
        if not select.select([sys.stdin], [], [], 0.0)[0]:
            return
        line = sys.stdin.readline()
        self._start_timer.cancel()
        if line.strip() != "start":
            self.exit_code = 1
            self.done = True
            return
        self._step = 0
        self._started_at = time.perf_counter()
        self._publish_step(0)

    def _publish_step(self, k: int) -> None:
        for flow in self.own_flows:
            for stamp_ns in flow.stamps(k, self.last, self.period_ns):
                self.send(flow.topic, stamp_ns)
        if k == self.warmup:
            self.steady_begins()
        if k % PROGRESS_EVERY_STEPS == 0:
            _emit("progress", str(k))

    def _on_command(self, message: Any) -> None:
        self.received[topics.JOINT_COMMANDS] += 1
        if self._step < 0 or _ns(message) != self._step * self.period_ns:
            self.repeats += 1
            return
        self.steps += 1  # steps whose command arrived
        if self._step >= self.last:
            self.run_wall_s = time.perf_counter() - self._started_at
            self.finish()
            return
        self._step += 1
        self._publish_step(self._step)

    def report(self) -> dict:
        return {**super().report(), "run_wall_s": self.run_wall_s}


class _FtSensor(_Worker):
    """Answers each raw sample once the joint state of its step and the temperature are in."""

    def __init__(self, *args: Any) -> None:
        super().__init__(FT_SENSOR, *args)
        self._rotations: StampStore[bool] = StampStore()
        self._temperatures: StampStore[bool] = StampStore()
        self._pending: deque[int] = deque()
        self._last_queued_ns = -1

    def handlers(self) -> dict[str, Callable[[Any], None]]:
        return {
            topics.JOINT_STATES: self._on_joints,
            topics.FT_RAW: self._on_raw,
            topics.FT_TEMPERATURE: self._on_temperature,
            topics.PHASE: self._on_phase,
        }

    def _on_phase(self, _message: Any) -> None:
        self.received[topics.PHASE] += 1  # the node keeps it for its tare service

    def _on_temperature(self, message: Any) -> None:
        self.received[topics.FT_TEMPERATURE] += 1
        self._temperatures.put(_ns(message), True)
        self._drain()

    def _on_joints(self, message: Any) -> None:
        self.received[topics.JOINT_STATES] += 1
        stamp_ns = _ns(message)
        self._rotations.put(stamp_ns, True)
        if stamp_ns == 0:  # step 0 has no sample: a zero wrench
            self._answer(0)
        self._drain()

    def _on_raw(self, message: Any) -> None:
        self.received[topics.FT_RAW] += 1
        stamp_ns = _ns(message)
        if stamp_ns <= self._last_queued_ns:
            self.repeats += 1
            return
        self._last_queued_ns = stamp_ns
        self._pending.append(stamp_ns)
        self._drain()

    def _answer(self, stamp_ns: int) -> None:
        self.send(topics.FT_WRENCH, stamp_ns)
        if stamp_ns % self.period_ns == 0:
            self.send(topics.FT_WRENCH_SERVO, stamp_ns)
            self.step_done(stamp_ns // self.period_ns)

    def _drain(self) -> None:
        while self._pending:
            stamp_ns = self._pending[0]
            step_ns = TIMING.sampled_during(stamp_ns)
            temperature_ns = TIMING.temperature_stamp(step_ns)
            if step_ns not in self._rotations or temperature_ns not in self._temperatures:
                return
            self._pending.popleft()
            self._answer(stamp_ns)
            self._rotations.drop_before(step_ns)
            self._temperatures.drop_before(temperature_ns)


class _PhaseSupervisor(_Worker):
    """Publishes status ``k`` on joint state ``k`` and servo wrench ``k``."""

    def __init__(self, *args: Any) -> None:
        super().__init__(PHASE_SUPERVISOR, *args)
        self._joints: StampStore[bool] = StampStore()
        self._wrenches: StampStore[bool] = StampStore()
        self._last_ns = -1

    def handlers(self) -> dict[str, Callable[[Any], None]]:
        return {topics.JOINT_STATES: self._on_joints, topics.FT_WRENCH_SERVO: self._on_wrench}

    def _on_joints(self, message: Any) -> None:
        self.received[topics.JOINT_STATES] += 1
        stamp_ns = _ns(message)
        self._joints.put(stamp_ns, True)
        self._try_step(stamp_ns)

    def _on_wrench(self, message: Any) -> None:
        self.received[topics.FT_WRENCH_SERVO] += 1
        stamp_ns = _ns(message)
        self._wrenches.put(stamp_ns, True)
        self._try_step(stamp_ns)

    def _try_step(self, stamp_ns: int) -> None:
        if stamp_ns <= self._last_ns:
            self.repeats += 1
            return
        if stamp_ns not in self._joints or stamp_ns not in self._wrenches:
            return
        self._last_ns = stamp_ns
        self.send(topics.SUPERVISOR_STATUS, stamp_ns)
        self._joints.drop_before(stamp_ns + 1)
        self._wrenches.drop_before(stamp_ns + 1)
        self.step_done(stamp_ns // self.period_ns)


class _SurfaceController(_Worker):
    """Publishes command ``k`` on joint state ``k``, status and servo wrench ``k−1``."""

    def __init__(self, *args: Any) -> None:
        super().__init__(SURFACE_CONTROLLER, *args)
        self._joints: StampStore[bool] = StampStore()
        self._statuses: StampStore[bool] = StampStore()
        self._wrenches: StampStore[bool] = StampStore()
        self._next_ns = 0

    def handlers(self) -> dict[str, Callable[[Any], None]]:
        return {
            topics.JOINT_STATES: self._on_joints,
            topics.SUPERVISOR_STATUS: self._on_status,
            topics.FT_WRENCH_SERVO: self._on_wrench,
        }

    def _on_joints(self, message: Any) -> None:
        self.received[topics.JOINT_STATES] += 1
        stamp_ns = _ns(message)
        if stamp_ns < self._next_ns:
            self.repeats += 1
            return
        self._joints.put(stamp_ns, True)
        self._try_step()

    def _on_status(self, message: Any) -> None:
        self.received[topics.SUPERVISOR_STATUS] += 1
        self._statuses.put(_ns(message), True)
        self._try_step()

    def _on_wrench(self, message: Any) -> None:
        self.received[topics.FT_WRENCH_SERVO] += 1
        self._wrenches.put(_ns(message), True)
        self._try_step()

    def _ready(self, stamp_ns: int) -> bool:
        if stamp_ns not in self._joints:
            return False
        previous = TIMING.previous(stamp_ns)
        return previous is None or (previous in self._statuses and previous in self._wrenches)

    def _try_step(self) -> None:
        while not self.done and self._ready(self._next_ns):
            stamp_ns = self._next_ns
            k = stamp_ns // self.period_ns
            for flow in self.own_flows:
                for stamp in flow.stamps(k, self.last, self.period_ns):
                    self.send(flow.topic, stamp)
            self._next_ns += self.period_ns
            for store in (self._joints, self._statuses, self._wrenches):
                store.drop_before(stamp_ns)
            self.step_done(k)


WORKER_CLASSES: dict[str, type[_Worker]] = {
    ARM_SIM: _ArmSim,
    FT_SENSOR: _FtSensor,
    PHASE_SUPERVISOR: _PhaseSupervisor,
    SURFACE_CONTROLLER: _SurfaceController,
}


def _die_with_parent() -> None:
    """Ask Linux to SIGKILL this worker if the benchmark process dies (no orphans)."""
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def worker_main(
    name: str, cycles: int, warmup: int, expected_json: str, levers: Sequence[str] = ()
) -> int:
    """Entry of one worker process: spin via ``node_main.run_node``, then report on stdout."""
    _die_with_parent()
    expected = {topic: (int(p), int(s)) for topic, (p, s) in json.loads(expected_json).items()}
    flows = lever_flows(levers)
    made: list[_Worker] = []

    def make() -> _Worker:
        made.append(WORKER_CLASSES[name](cycles, warmup, expected, flows))
        return made[0]

    def report_and_wait_for_turn(node: Node) -> None:
        worker = made[0]
        if worker.exit_code != 0:
            return
        acked_s = time.perf_counter() - worker.finished_at if worker.finished_at else 0.0
        _emit("result", {**worker.report(), "acked_s": acked_s})
        sys.stdin.readline()  # "exit" from the parent (or end of input)

    return run_node(make, args=[], before_teardown=report_and_wait_for_turn, report_matches=False)
