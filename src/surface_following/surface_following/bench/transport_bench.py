"""transport_bench: the transport ceiling of the node graph, in servo cycles per second.

Four worker processes named ``arm_sim``, ``ft_sensor``, ``phase_supervisor`` and
``surface_controller`` (rclpy nodes with those names) exchange exactly the real graph's
per-step messages — same topics, types, QoS (``topics.GRAPH``), per-step counts and
stamp gating (``surface_following.graph.lockstep``) — with no computation in the callbacks:
every message is prebuilt once and only its stamp changes. The rate the lockstep reaches
this way bounds what the real graph can reach with the same middleware and executor.

The per-step traffic is the single table :data:`FLOWS`; the workers publish and subscribe
from it, and a test checks it against the real node modules. ``--lever NAME`` runs a
variant of that traffic with fewer messages per step (:data:`LEVERS`: merged topics,
batched F/T samples) so that a change to the real graph can be chosen by its measured
effect before it is made. A merged or batched message keeps the prebuilt message of its
carrier topic: the variants measure the cost per message, not per byte.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import json
import os
import queue
import select
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import IO, Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String

from surface_following.graph import conversions, topics
from surface_following.graph.lockstep import NS_PER_S, LockstepTiming, StampStore
from surface_following.nodes.node_main import EXECUTOR_VARIABLE, EXECUTORS, run_node
from surface_following.run.procstats import mapped_shm, remove_unmapped
from surface_following_core.phase import Phase
from surface_following_core.task import SupervisorOutput

ARM_SIM = "arm_sim"
FT_SENSOR = "ft_sensor"
PHASE_SUPERVISOR = "phase_supervisor"
SURFACE_CONTROLLER = "surface_controller"
WORKER_NAMES = (ARM_SIM, FT_SENSOR, PHASE_SUPERVISOR, SURFACE_CONTROLLER)
SIM_TIME_NODES = (FT_SENSOR, PHASE_SUPERVISOR, SURFACE_CONTROLLER)  # config/paper.yaml

# The rates of config/paper.yaml [Hz].
SERVO_RATE_HZ = 1000.0
FT_RATE_HZ = 3000.0
TEMPERATURE_RATE_HZ = 10.0
CLOCK_RATE_HZ = 100.0
TIMING = LockstepTiming.from_rates(SERVO_RATE_HZ, FT_RATE_HZ, TEMPERATURE_RATE_HZ)
FT_PER_STEP = TIMING.ft_per_servo
TEMPERATURE_EVERY_STEPS = TIMING.temperature_period_ns // TIMING.servo_period_ns
CLOCK_EVERY_STEPS = round(SERVO_RATE_HZ / CLOCK_RATE_HZ)

DEFAULT_WARMUP_STEPS = 200
READY_POLL_S = 0.05
READY_SETTLE_POLLS = 6  # x READY_POLL_S with every match complete before "ready"
PROGRESS_EVERY_STEPS = 500
LINE_PREFIX = "transport_bench:"
LOG_TAIL_LINES = 15
EXIT_GAP_S = 0.2  # between one worker's exit and telling the next to exit
EXIT_TIMEOUT_S = 15.0  # for a worker to tear down once told to exit
MODULE = "surface_following.bench.transport_bench"  # the workers run `python -m MODULE --worker`


class TransportBenchError(RuntimeError):
    """The ceiling run failed: a worker died, timed out, or the recorder failed."""


@dataclass(frozen=True)
class Flow:
    """One topic's traffic in servo step ``k`` of a run of ``N`` steps (``last = N − 1``).

    ``per_step`` messages on the steps with ``k % every_steps == 0`` (and on the last step
    if ``also_last``); ``every_steps = 0``: ``per_step`` messages once, at start-up.
    ``step_0`` overrides the count of step 0. With ``sample_stamps`` the ``i``-th of the
    ``n`` messages of step ``k ≥ 1`` is stamped ``⌊((k−1)·n + i)·T/n⌋`` (F/T samples),
    else every message is stamped ``t_k``. ``subscribers``: the workers that subscribe
    (for ``/clock``: rclpy's time source of the ``use_sim_time`` nodes).
    """

    publisher: str
    topic: str
    per_step: int
    subscribers: tuple[str, ...] = ()
    every_steps: int = 1
    also_last: bool = False
    step_0: int | None = None
    sample_stamps: bool = False

    def count_at(self, k: int, last: int) -> int:
        """Messages published with step ``k`` (0 for start-up-only flows)."""
        if self.every_steps == 0:
            return 0
        if k == 0 and self.step_0 is not None:
            return self.step_0
        if k % self.every_steps == 0 or (self.also_last and k == last):
            return self.per_step
        return 0

    def total(self, cycles: int) -> int:
        """Messages published in a run of ``cycles`` steps."""
        if self.every_steps == 0:
            return self.per_step
        return sum(self.count_at(k, cycles - 1) for k in range(cycles))

    def stamps(self, k: int, last: int, period_ns: int = TIMING.servo_period_ns) -> list[int]:
        """Stamps [ns] of the messages published with step ``k``, in publication order."""
        n = self.count_at(k, last)
        if self.sample_stamps and k >= 1:
            return [((k - 1) * n + i) * period_ns // n for i in range(1, n + 1)]
        return [k * period_ns] * n


_ALL_SIM = SIM_TIME_NODES
# The real graph's per-step traffic, in each publisher's publication order.
FLOWS: tuple[Flow, ...] = (
    Flow(ARM_SIM, topics.JOINT_STATES, 1, (FT_SENSOR, PHASE_SUPERVISOR, SURFACE_CONTROLLER)),
    Flow(ARM_SIM, topics.FT_TEMPERATURE, 1, (FT_SENSOR,), every_steps=TEMPERATURE_EVERY_STEPS),
    Flow(ARM_SIM, topics.FT_RAW, FT_PER_STEP, (FT_SENSOR,), step_0=0, sample_stamps=True),
    Flow(ARM_SIM, topics.TRUE_CONTACT, 1),
    Flow(ARM_SIM, topics.TRUE_TIP, 1),
    Flow(ARM_SIM, topics.CLOCK, 1, _ALL_SIM, every_steps=CLOCK_EVERY_STEPS, also_last=True),
    Flow(ARM_SIM, topics.ARM_SAFETY, 1, every_steps=0),  # on change only: a few per run
    Flow(FT_SENSOR, topics.FT_WRENCH, FT_PER_STEP, step_0=1, sample_stamps=True),
    Flow(FT_SENSOR, topics.FT_WRENCH_SERVO, 1, (PHASE_SUPERVISOR, SURFACE_CONTROLLER)),
    Flow(PHASE_SUPERVISOR, topics.SUPERVISOR_STATUS, 1, (SURFACE_CONTROLLER,)),
    Flow(PHASE_SUPERVISOR, topics.PHASE, 1, every_steps=0),  # on change: a few per cycle
    Flow(PHASE_SUPERVISOR, topics.WALL_ESTIMATE, 1, every_steps=0),
    Flow(SURFACE_CONTROLLER, topics.JOINT_COMMANDS, 1, (ARM_SIM,)),
    Flow(SURFACE_CONTROLLER, topics.DESIRED_TIP, 1),
    Flow(SURFACE_CONTROLLER, topics.TRACKING_ERROR, 1),
    Flow(SURFACE_CONTROLLER, topics.BETA_HAT, 1),
    Flow(SURFACE_CONTROLLER, topics.NORMAL, 1),
)


@dataclass(frozen=True)
class Lever:
    """A variant of the per-step traffic with fewer messages and the same content.

    ``merge``: topics sent as one message, carried by the first topic's flow (the others
    are dropped). ``batch``: sample-stamped flows whose samples of a step travel as one
    message, stamped with the step's last sample (what the lockstep gates on).
    """

    description: str
    merge: tuple[str, ...] = ()
    batch: tuple[str, ...] = ()


# Measured against FLOWS to choose the next change to the real graph by numbers.
LEVERS: dict[str, Lever] = {
    "merge_controller_plots": Lever(
        "surface_controller's 4 plot topics as 1 message per step",
        merge=(topics.TRACKING_ERROR, topics.DESIRED_TIP, topics.BETA_HAT, topics.NORMAL),
    ),
    "merge_ground_truth": Lever(
        "arm_sim's true contact wrench and tip as 1 message per step",
        merge=(topics.TRUE_CONTACT, topics.TRUE_TIP),
    ),
    "batch_ft": Lever(
        "the 3 F/T samples of a step as 1 message, raw and filtered",
        batch=(topics.FT_RAW, topics.FT_WRENCH),
    ),
}


def lever_flows(levers: Sequence[str] = ()) -> tuple[Flow, ...]:
    """:data:`FLOWS` with the named :data:`LEVERS` applied (ValueError for unknown names)."""
    unknown = [name for name in levers if name not in LEVERS]
    if unknown:
        raise ValueError(f"lever {unknown[0]!r} is not one of {sorted(LEVERS)}")
    dropped = {t for name in levers for t in LEVERS[name].merge[1:]}
    batched = {t for name in levers for t in LEVERS[name].batch}
    return tuple(
        replace(flow, per_step=1) if flow.topic in batched else flow
        for flow in FLOWS
        if flow.topic not in dropped
    )


def messages_per_step(cycles: int, flows: Sequence[Flow] = FLOWS) -> float:
    """Messages published per servo step, averaged over a run of ``cycles`` steps."""
    return sum(flow.total(cycles) for flow in flows) / cycles


def flows_of(publisher: str, flows: Sequence[Flow] = FLOWS) -> tuple[Flow, ...]:
    """The flows ``publisher`` publishes, in publication order."""
    return tuple(flow for flow in flows if flow.publisher == publisher)


def expected_counts(cycles: int, flows: Sequence[Flow] = FLOWS) -> dict[str, int]:
    """Messages per topic the graph publishes in a run of ``cycles`` steps."""
    return {flow.topic: flow.total(cycles) for flow in flows}


def expected_matches(
    recorder: bool = False, flows: Sequence[Flow] = FLOWS
) -> dict[str, tuple[int, int]]:
    """``topic -> (publishers, subscribers)`` to be matched before the run starts.

    Every flow with a subscriber; with ``recorder`` every topic gets one subscriber more.
    """
    expected = {}
    for flow in flows:
        subscribers = len(flow.subscribers) + int(recorder)
        if subscribers:
            expected[flow.topic] = (1, subscribers)
    return expected


# ------------------------------------------------------------------ prebuilt messages


def _prebuilt_messages() -> dict[str, Any]:
    """One realistic message per topic (the shapes ``conversions`` gives them), stamp 0."""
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
    return {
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
            message_type, qos = topics.GRAPH[flow.topic]
            message = messages[flow.topic]
            publisher = self.create_publisher(message_type, flow.topic, qos)
            self._out[flow.topic] = (publisher, message, _stamp_of(message))
        for flow in self.own_flows:
            if flow.every_steps == 0:
                self.send(flow.topic, 0)  # latched, published at start-up (and on change)
        handlers = self.handlers()
        for flow in flows:
            if name not in flow.subscribers or flow.topic == topics.CLOCK:
                continue  # /clock: the time source subscribes (use_sim_time)
            message_type, qos = topics.GRAPH[flow.topic]
            self.create_subscription(message_type, flow.topic, handlers[flow.topic], qos)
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
        }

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


# ------------------------------------------------------------------ the parent


@dataclass
class _Process:
    """A started child: its Popen, log file and, once reaped, exit code and rusage."""

    name: str
    popen: subprocess.Popen
    log_path: Path
    log: IO[str]
    exit_code: int | None = None
    rusage: Any = None

    def reap(self, block: bool = False) -> bool:
        """Collect the exit status with ``os.wait4``; True once it has exited."""
        if self.exit_code is not None:
            return True
        pid, status, rusage = os.wait4(self.popen.pid, 0 if block else os.WNOHANG)
        if pid == 0:
            return False
        self.exit_code = os.waitstatus_to_exitcode(status)
        self.popen.returncode = self.exit_code
        self.rusage = rusage
        return True

    def kill(self) -> None:
        if self.exit_code is None:
            # os.kill, not Popen.kill: Popen would reap the child before os.wait4 can
            self.signal(signal.SIGKILL)
            self.reap(block=True)

    def signal(self, number: int) -> None:
        """Send signal ``number`` to the (unreaped, so still ours) child."""
        with contextlib.suppress(ProcessLookupError):
            os.kill(self.popen.pid, number)

    def usage(self) -> dict:
        """CPU seconds (user + system) and peak RSS [MiB] of the exited process."""
        if self.rusage is None:
            return {}
        return {
            "exit_code": self.exit_code,
            "cpu_s": self.rusage.ru_utime + self.rusage.ru_stime,
            "user_s": self.rusage.ru_utime,
            "system_s": self.rusage.ru_stime,
            "peak_rss_mib": self.rusage.ru_maxrss / 1024.0,
        }

    def tail(self) -> str:
        self.log.flush()
        lines = self.log_path.read_text(encoding="utf-8", errors="replace").splitlines()
        return "\n".join(f"  [{self.name}] {line}" for line in lines[-LOG_TAIL_LINES:])


def _read_lines(name: str, stream: IO[str], lines: queue.Queue) -> None:
    for line in stream:
        if line.startswith(LINE_PREFIX):
            kind, _, payload = line[len(LINE_PREFIX) :].rstrip("\n").partition(" ")
            lines.put((name, kind, payload))
    lines.put((name, "eof", ""))


def _environment(domain_id: int, executor: str) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env[EXECUTOR_VARIABLE] = executor
    return env


def _record_command(bag: Path) -> list[str]:
    from surface_following.run.bringup import executable  # ament lookup only when recording

    return [str(executable("record")), "-o", str(bag), *topics.GRAPH]


def _stop_recorder(recorder: _Process, timeout_s: float = 30.0) -> None:
    """SIGINT (the recorder closes its bag) and reap; kill after ``timeout_s``."""
    if recorder.exit_code is None:
        recorder.signal(signal.SIGINT)
    end = time.monotonic() + timeout_s
    while not recorder.reap():
        if time.monotonic() > end:
            recorder.kill()
            raise TransportBenchError(f"the recorder did not stop within {timeout_s} s")
        time.sleep(0.02)


def _recorded_counts(bag: Path) -> dict[str, int]:
    from surface_following.bags import bagio

    return {topic.name: topic.message_count for topic in bagio.inspect(bag).topics}


_claimed: list[int] = []


def _own_domain() -> int:
    """A ROS domain claimed for this process (once; ``isolation.claim_domain_id``)."""
    if not _claimed:
        from surface_following.run.isolation import claim_domain_id

        _claimed.append(claim_domain_id(set_environment=False))
    return _claimed[0]


def run_ceiling(
    cycles: int,
    executor: str = "events",
    recorder: bool = False,
    domain_id: int | None = None,
    timeout_s: float = 300.0,
    warmup: int = DEFAULT_WARMUP_STEPS,
    levers: Sequence[str] = (),
) -> dict:
    """Run the four message-only workers for ``cycles`` servo steps; return the measurements.

    ``cycles_per_s`` is measured over steps ``warmup … cycles−1`` (wall clock of
    ``arm_sim``, from publishing step ``warmup`` to receiving the last command).
    ``executor``: ``events`` (rclpy.experimental.EventsExecutor) or ``single``
    (SingleThreadedExecutor), via ``$SURFACE_FOLLOWING_EXECUTOR``. ``recorder`` also runs
    the project's ``record`` on every topic of ``topics.GRAPH`` (into a temporary bag).
    Raises TransportBenchError if a worker fails or the run exceeds ``timeout_s`` [s]
    (every child is killed first). ``levers``: names of :data:`LEVERS` applied to the
    per-step traffic (default: the real graph's :data:`FLOWS`).
    """
    flows = lever_flows(levers)
    if executor not in EXECUTORS:
        raise ValueError(f"executor {executor!r} is not one of {sorted(EXECUTORS)}")
    if cycles < 2:
        raise ValueError(f"cycles must be >= 2, got {cycles}")
    if not 0 <= warmup < cycles - 1:
        warmup = cycles // 4
    if domain_id is None:
        domain_id = _own_domain()
    env = _environment(domain_id, executor)
    expected = expected_matches(recorder, flows)
    load_before = os.getloadavg()
    started = time.monotonic()
    deadline = started + timeout_s
    children: dict[str, _Process] = {}
    recorder_process: _Process | None = None
    lines: queue.Queue = queue.Queue()
    results: dict[str, dict] = {}
    recorded: dict[str, int] = {}
    shm_seen: set[str] = set()
    with tempfile.TemporaryDirectory(prefix="transport_bench_") as tmp:
        tmp_dir = Path(tmp)
        bag = tmp_dir / "bag"
        try:
            if recorder:
                log_path = tmp_dir / "record.log"
                log = open(log_path, "w", encoding="utf-8")  # noqa: SIM115 - closed below
                popen = subprocess.Popen(
                    _record_command(bag), stdout=log, stderr=subprocess.STDOUT, env=env
                )
                recorder_process = _Process("record", popen, log_path, log)
            for name in WORKER_NAMES:
                log_path = tmp_dir / f"{name}.log"
                log = open(log_path, "w", encoding="utf-8")  # noqa: SIM115 - closed below
                command = [sys.executable, "-m", MODULE, "--worker", name]
                command += ["--cycles", str(cycles), "--warmup", str(warmup)]
                command += ["--expected", json.dumps(expected)]
                command += [f"--lever={lever}" for lever in levers]
                popen = subprocess.Popen(
                    command,
                    stdin=subprocess.PIPE,
                    stdout=subprocess.PIPE,
                    stderr=log,
                    env=env,
                    text=True,
                )
                children[name] = _Process(name, popen, log_path, log)
                threading.Thread(
                    target=_read_lines, args=(name, popen.stdout, lines), daemon=True
                ).start()
            stage = _wait_run(
                children, recorder_process, lines, results, deadline, started, shm_seen
            )
            logs = {name: process.tail() for name, process in children.items()}
            if recorder_process is not None:
                _stop_recorder(recorder_process)
                if recorder_process.exit_code != 0:
                    raise TransportBenchError(
                        f"the recorder exited with code {recorder_process.exit_code}\n"
                        f"{recorder_process.tail()}"
                    )
                recorded = _recorded_counts(bag)
        finally:
            everything = [*children.values(), *([recorder_process] if recorder_process else [])]
            for process in everything:
                if process.exit_code is None:
                    shm_seen |= mapped_shm(process.popen.pid)
                process.kill()
                process.log.close()
                if process.popen.stdin is not None:
                    with contextlib.suppress(OSError):
                        process.popen.stdin.close()
            remove_unmapped(shm_seen)  # what a killed process could not remove itself
    total_wall_s = time.monotonic() - started
    arm = results[ARM_SIM]
    steady_steps = cycles - warmup
    workers = {
        name: {**children[name].usage(), **{k: v for k, v in results[name].items() if k != "name"}}
        for name in WORKER_NAMES
    }
    summary = {
        "cycles": cycles,
        "warmup_steps": warmup,
        "executor": executor,
        "recorder": recorder,
        "levers": list(levers),
        "messages_per_step": messages_per_step(cycles, flows),
        "domain_id": domain_id,
        "cycles_per_s": steady_steps / arm["wall_steady_s"],
        "steady_wall_s": arm["wall_steady_s"],
        "run_wall_s": arm["run_wall_s"],
        "startup_s": stage["startup_s"],
        "ready_s": stage["ready_s"],
        "exited_s": stage["exited_s"],
        "total_wall_s": total_wall_s,
        "cpu_s_total": sum(w["cpu_s"] for w in workers.values()),
        "cpu_ms_per_cycle_steady": {
            name: 1e3 * w["cpu_steady_s"] / steady_steps for name, w in workers.items()
        },
        "workers": workers,
        "worker_logs": logs,
        "expected_published": expected_counts(cycles, flows),
        "load_average_before": load_before,
        "load_average_after": os.getloadavg(),
        "cpus": os.cpu_count(),
    }
    if recorder_process is not None:
        summary["recorder_process"] = recorder_process.usage()
        summary["recorded"] = recorded
    return summary


def _wait_run(
    children: dict[str, _Process],
    recorder: _Process | None,
    lines: queue.Queue,
    results: dict[str, dict],
    deadline: float,
    started: float,
    shm_seen: set[str],
) -> dict:
    """Start ``arm_sim`` once every worker is ready; fill ``results``; let the workers exit
    one at a time and reap them. The Fast DDS ``/dev/shm`` files the processes map once
    ready are added to ``shm_seen``.

    The workers tear down one after another, :data:`EXIT_GAP_S` apart: a Fast DDS 2.14
    participant destroyed while discovery callbacks about a participant that is leaving at
    the same moment are still running can spin for minutes in ``set_listener`` (seen here
    with all four workers exiting at once).
    """
    ready: set[str] = set()
    exit_order: list[str] = []
    exit_deadline = 0.0
    ready_s: dict[str, float] = {}
    exited_s: dict[str, float] = {}
    eof: set[str] = set()
    stage = "waiting for every pair to match"
    progress = -1
    startup_s = 0.0
    while True:
        with contextlib.suppress(queue.Empty):
            while True:
                name, kind, payload = lines.get(timeout=0.02)
                if kind == "ready":
                    ready.add(name)
                    ready_s[name] = time.monotonic() - started
                elif kind == "progress":
                    progress = int(payload)
                elif kind == "result":
                    results[name] = json.loads(payload)
                elif kind == "eof":
                    eof.add(name)
        if stage.startswith("waiting") and ready == set(children):
            startup_s = time.monotonic() - started
            stage = "running"
            _tell(children[ARM_SIM], "start")
            for process in [*children.values(), *([recorder] if recorder else [])]:
                shm_seen |= mapped_shm(process.popen.pid)
        if stage == "running" and set(results) == set(children):
            stage = "exiting"
            exit_order = list(WORKER_NAMES)
        for process in children.values():
            if process.exit_code is None and process.reap():
                exited_s[process.name] = time.monotonic() - started
            if process.exit_code not in (None, 0):
                raise TransportBenchError(
                    f"{process.name} exited with code {process.exit_code} while {stage}\n"
                    f"{process.tail()}"
                )
        if stage == "exiting" and exit_order:
            current = children[exit_order[0]]
            if current.popen.stdin is not None and not current.popen.stdin.closed:
                with contextlib.suppress(BrokenPipeError):  # it has exited already
                    _tell(current, "exit")
                    current.popen.stdin.close()
                exit_deadline = time.monotonic() + EXIT_TIMEOUT_S
            elif current.exit_code is not None:  # reaped above
                exit_order.pop(0)
                if exit_order:
                    time.sleep(EXIT_GAP_S)
            elif time.monotonic() > exit_deadline:
                raise TransportBenchError(
                    f"{current.name} did not exit within {EXIT_TIMEOUT_S} s of being told to "
                    f"(stuck destroying its DDS participant?)\n{current.tail()}"
                )
        if recorder is not None and recorder.reap():
            raise TransportBenchError(
                f"the recorder exited early with code {recorder.exit_code}\n{recorder.tail()}"
            )
        if all(p.exit_code is not None for p in children.values()) and eof == set(children):
            break
        if time.monotonic() > deadline:
            not_ready = sorted(set(children) - ready)
            detail = f"not ready: {not_ready}" if not_ready else f"last progress step {progress}"
            tails = "\n".join(p.tail() for p in children.values())
            raise TransportBenchError(f"timed out while {stage} ({detail})\n{tails}")
    missing = sorted(set(children) - set(results))
    if missing:
        raise TransportBenchError(f"no result from {missing}")
    return {"startup_s": startup_s, "ready_s": ready_s, "exited_s": exited_s}


def _tell(process: _Process, line: str) -> None:
    """One protocol line to a worker's stdin."""
    process.popen.stdin.write(line + "\n")
    process.popen.stdin.flush()


def _print_summary(result: dict) -> None:
    recorder = "with recorder" if result["recorder"] else "no recorder"
    levers = ", ".join(result["levers"]) or "the graph's traffic"
    print(
        f"transport ceiling ({result['executor']}, {recorder}, {levers}: "
        f"{result['messages_per_step']:.2f} messages/step): "
        f"{result['cycles_per_s']:,.0f} cycles/s over steps "
        f"{result['warmup_steps']}..{result['cycles'] - 1} "
        f"(steady {result['steady_wall_s']:.2f} s, run {result['run_wall_s']:.2f} s, "
        f"start-up {result['startup_s']:.2f} s, total {result['total_wall_s']:.2f} s)"
    )
    print(f"{'worker':<20} {'cpu s':>7} {'steady ms/cycle':>16} {'peak RSS MiB':>13}")
    for name, worker in result["workers"].items():
        print(
            f"{name:<20} {worker['cpu_s']:>7.2f} "
            f"{result['cpu_ms_per_cycle_steady'][name]:>16.3f} {worker['peak_rss_mib']:>13.1f}"
        )
    if "recorder_process" in result:
        usage = result["recorder_process"]
        print(f"{'record':<20} {usage['cpu_s']:>7.2f} {'':>16} {usage['peak_rss_mib']:>13.1f}")
    before, after = result["load_average_before"], result["load_average_after"]
    print(
        f"load average {before[0]:.2f} -> {after[0]:.2f} on {result['cpus']} CPUs "
        "(other load on the machine lowers the numbers)"
    )


def main(args: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="transport_bench", description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=3000, help="servo steps of the run")
    parser.add_argument("--executor", choices=sorted(EXECUTORS), default="events")
    parser.add_argument("--recorder", action="store_true", help="also run the recorder")
    parser.add_argument("--warmup", type=int, default=DEFAULT_WARMUP_STEPS, help="steps skipped")
    parser.add_argument("--domain-id", type=int, default=None)
    parser.add_argument("--timeout", type=float, default=300.0, help="[s]")
    parser.add_argument("--json", type=Path, default=None, help="also write the result here")
    parser.add_argument(
        "--lever",
        action="append",
        default=[],
        choices=sorted(LEVERS),
        help="apply this variant of the per-step traffic (repeatable): "
        + "; ".join(f"{name}: {lever.description}" for name, lever in LEVERS.items()),
    )
    parser.add_argument("--worker", choices=WORKER_NAMES, help=argparse.SUPPRESS)
    parser.add_argument("--expected", default="{}", help=argparse.SUPPRESS)
    options = parser.parse_args(args)
    if options.worker:
        return worker_main(
            options.worker, options.cycles, options.warmup, options.expected, options.lever
        )
    try:
        result = run_ceiling(
            options.cycles,
            options.executor,
            options.recorder,
            options.domain_id,
            options.timeout,
            options.warmup,
            options.lever,
        )
    except (TransportBenchError, ValueError) as error:
        print(f"transport_bench: error: {error}", file=sys.stderr)
        return 1
    _print_summary(result)
    if options.json is not None:
        options.json.write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
