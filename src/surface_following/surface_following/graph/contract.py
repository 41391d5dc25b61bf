"""The graph's contract, ROS-free: every topic, who publishes it, who needs it, how often.

One row per topic in :data:`TOPICS`. Everything else that knows about topics is derived
from this table: the rclpy types and QoS profiles (``graph/topics.py``), the start gate's
expected matches (:func:`start_gate`), the bag loader's types and required topics
(:func:`bag_types`, :func:`required_in_bag`) and the transport benchmark's per-step flows.
Adding a topic means a row here, the publishing node and its conversion in
``graph/conversions.py``. A topic that every node publishes about itself (``/diagnostics``)
is a row of :data:`EVERY_NODE_TOPICS` instead: it has a type, a QoS and a place in the bag,
but no single publisher, no subscriber and no per-step rate.

Rates are named, not numbered, because they come from the run's parameters: ``servo``
(one message per servo step), ``ft`` (one per F/T sample, ``ft_rate_hz / servo_rate_hz``
per step), ``temperature`` and ``clock`` (their own periods, a whole number of steps),
``change`` (only when the value changes: a few per run).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

# The four nodes (their ``ros2 run`` names and node names).
ARM_SIM = "arm_sim"
FT_SENSOR = "ft_sensor"
PHASE_SUPERVISOR = "phase_supervisor"
SURFACE_CONTROLLER = "surface_controller"
NODES = (ARM_SIM, FT_SENSOR, PHASE_SUPERVISOR, SURFACE_CONTROLLER)
# The nodes that run on ``/clock`` (``use_sim_time: true`` in config/paper.yaml).
SIM_TIME_NODES = (FT_SENSOR, PHASE_SUPERVISOR, SURFACE_CONTROLLER)

CLOCK = "/clock"
JOINT_STATES = "/joint_states"
FT_RAW = "/ft_sensor/raw"
FT_TEMPERATURE = "/ft_sensor/temperature"
FT_WRENCH = "/ft_sensor/wrench"
FT_WRENCH_SERVO = "/ft_sensor/wrench_servo"
PHASE = "/phase_supervisor/phase"
SUPERVISOR_STATUS = "/phase_supervisor/status"
WALL_ESTIMATE = "/phase_supervisor/wall_estimate"
JOINT_COMMANDS = "/surface_controller/joint_commands"
DESIRED_TIP = "/surface_controller/desired_tip"
TRACKING_ERROR = "/surface_controller/tracking_error"
BETA_HAT = "/surface_controller/beta_hat"
NORMAL = "/surface_controller/normal"
TRUE_CONTACT = "/arm_sim/contact_wrench"
TRUE_TIP = "/arm_sim/tip"
ARM_SAFETY = "/arm_sim/safety"
START_SERVICE = "/arm_sim/start"
# Every node's summary for diagnostic_aggregator / rqt_robot_monitor (graph/diagnostics.py).
DIAGNOSTICS = "/diagnostics"
# Every process of a run reports its matched endpoints here (matching.py); not data.
MATCHES = "/_graph/matches"

Rate = Literal["servo", "ft", "temperature", "clock", "change"]
QosName = Literal["lockstep", "latched", "diagnostics"]


@dataclass(frozen=True)
class Topic:
    """One topic of the graph.

    ``subscribers``: the nodes of the graph that subscribe (for ``/clock``: the sim-time
    nodes' time source). ``gates_start``: the run may start only once this topic's
    publisher and every one of its subscribers are matched. ``first_step``: messages of
    step 0 when it differs from the rate (the F/T streams: no sample precedes step 0, and
    ``ft_sensor`` answers step 0 with one zero wrench). ``sample_stamps``: stamped per F/T
    sample inside the step rather than with the step's stamp. ``also_last``: also sent on
    a run's last step. ``in_bag``: whether a run's bag must hold it to be loaded.
    ``qos_override``: its endpoints take QoS overrides from parameters (``graph/qos.py``).
    """

    name: str
    type_name: str
    qos: QosName
    publisher: str
    rate: Rate
    subscribers: tuple[str, ...] = ()
    gates_start: bool = False
    first_step: int | None = None
    sample_stamps: bool = False
    also_last: bool = False
    in_bag: Literal["required", "optional"] = "required"
    qos_override: bool = False


_JOINTS = "sensor_msgs/msg/JointState"
_WRENCH = "geometry_msgs/msg/WrenchStamped"
_DIAGNOSTICS = "diagnostic_msgs/msg/DiagnosticArray"
_POINT = "geometry_msgs/msg/PointStamped"
_VECTOR = "geometry_msgs/msg/Vector3Stamped"

# In each publisher's order of publication within a step.
TOPICS: tuple[Topic, ...] = (
    Topic(
        JOINT_STATES,
        _JOINTS,
        "lockstep",
        ARM_SIM,
        "servo",
        (FT_SENSOR, PHASE_SUPERVISOR, SURFACE_CONTROLLER),
        gates_start=True,
        qos_override=True,
    ),
    Topic(
        FT_TEMPERATURE,
        "sensor_msgs/msg/Temperature",
        "lockstep",
        ARM_SIM,
        "temperature",
        (FT_SENSOR,),
        gates_start=True,
        in_bag="optional",
    ),
    Topic(
        FT_RAW,
        _WRENCH,
        "lockstep",
        ARM_SIM,
        "ft",
        (FT_SENSOR,),
        gates_start=True,
        first_step=0,
        sample_stamps=True,
        qos_override=True,
    ),
    Topic(TRUE_CONTACT, _WRENCH, "lockstep", ARM_SIM, "servo"),
    Topic(TRUE_TIP, _POINT, "lockstep", ARM_SIM, "servo"),
    Topic(
        CLOCK,
        "rosgraph_msgs/msg/Clock",
        "lockstep",
        ARM_SIM,
        "clock",
        SIM_TIME_NODES,
        also_last=True,
        in_bag="optional",
    ),
    Topic(ARM_SAFETY, _DIAGNOSTICS, "latched", ARM_SIM, "change", in_bag="optional"),
    Topic(FT_WRENCH, _WRENCH, "lockstep", FT_SENSOR, "ft", first_step=1, sample_stamps=True),
    Topic(
        FT_WRENCH_SERVO,
        _WRENCH,
        "lockstep",
        FT_SENSOR,
        "servo",
        (PHASE_SUPERVISOR, SURFACE_CONTROLLER),
        gates_start=True,
        in_bag="optional",
    ),
    Topic(
        SUPERVISOR_STATUS,
        _DIAGNOSTICS,
        "lockstep",
        PHASE_SUPERVISOR,
        "servo",
        (SURFACE_CONTROLLER,),
        gates_start=True,
    ),
    Topic(
        PHASE,
        "std_msgs/msg/String",
        "latched",
        PHASE_SUPERVISOR,
        "change",
        (FT_SENSOR,),  # its ~/tare refuses in contact
        gates_start=True,
        in_bag="optional",
    ),
    Topic(WALL_ESTIMATE, "geometry_msgs/msg/PoseStamped", "latched", PHASE_SUPERVISOR, "change"),
    Topic(
        JOINT_COMMANDS,
        _JOINTS,
        "lockstep",
        SURFACE_CONTROLLER,
        "servo",
        (ARM_SIM,),
        gates_start=True,
        qos_override=True,
    ),
    Topic(DESIRED_TIP, _POINT, "lockstep", SURFACE_CONTROLLER, "servo"),
    Topic(TRACKING_ERROR, _JOINTS, "lockstep", SURFACE_CONTROLLER, "servo"),
    Topic(BETA_HAT, _VECTOR, "lockstep", SURFACE_CONTROLLER, "servo"),
    Topic(NORMAL, _VECTOR, "lockstep", SURFACE_CONTROLLER, "servo"),
)

BY_NAME: dict[str, Topic] = {topic.name: topic for topic in TOPICS}


@dataclass(frozen=True)
class EveryNodeTopic:
    """A topic that every node of the graph publishes about itself, on its own steady-clock
    timer: ``period`` names the parameter that sets it [s]. Not lockstep data: no subscriber
    in the graph, not in the start gate or the transport flows, and how many messages a run
    holds depends on the machine (so two runs' payloads are not compared on it).
    ``in_bag`` as for :class:`Topic`."""

    name: str
    type_name: str
    qos: QosName
    period: str
    in_bag: Literal["required", "optional"] = "optional"


# Published by each of NODES (diagnostic_updater's convention: one /diagnostics for all).
EVERY_NODE_TOPICS: tuple[EveryNodeTopic, ...] = (
    EveryNodeTopic(DIAGNOSTICS, _DIAGNOSTICS, "diagnostics", "diagnostics_period_s"),
)


def published_by(node: str) -> tuple[Topic, ...]:
    """The topics ``node`` publishes, in its order of publication within a step."""
    return tuple(topic for topic in TOPICS if topic.publisher == node)


def subscribed_by(node: str) -> tuple[Topic, ...]:
    """The topics ``node`` subscribes to (``/clock`` included for a sim-time node)."""
    return tuple(topic for topic in TOPICS if node in topic.subscribers)


def start_gate() -> dict[str, tuple[int, int]]:
    """Topic → (publishers, subscribers) that must be matched before a run may start."""
    return {t.name: (1, len(t.subscribers)) for t in TOPICS if t.gates_start}


def bag_types() -> dict[str, str]:
    """Topic → ROS 2 type name of every topic a run's bag may hold."""
    return {topic.name: topic.type_name for topic in (*TOPICS, *EVERY_NODE_TOPICS)}


def required_in_bag() -> tuple[str, ...]:
    """The topics a run's bag must hold to be loaded; the others are loaded when present."""
    rows = (*TOPICS, *EVERY_NODE_TOPICS)
    return tuple(topic.name for topic in rows if topic.in_bag == "required")
