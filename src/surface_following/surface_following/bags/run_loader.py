"""Load one run's rosbag2 bag into a :class:`~.run_data.RunData` (ROS-free).

:func:`load_run` opens a bag directory written by the recorder with the one reader
(:mod:`.reader`), takes the run's parameters from the bag (:mod:`.run_params`) and decodes
every topic into sorted, read-only arrays (:mod:`.decode`).

A bag is *truncated* when the reader finds it so (no ``metadata.yaml``, an MCAP file
without footer, fewer messages than ``metadata.yaml`` counts) or ``bag repair`` rebuilt it;
a recording is *incomplete* when a servo-rate topic does not start at 0, has a gap, or
stops before the trajectory ends (``cycles`` CDABC cycles; the simulator's ``tail_s`` after
that is not required: a recorder may miss the last messages of a graph that is shutting
down), or when an F/T topic has a gap (see :func:`incompleteness`). Both are refused
(:class:`~.errors.TruncatedBagError`) unless ``accept_truncated=True``; a cut MCAP file is
then read up to its first incomplete record.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from surface_following.bags.decode import Decoder, clock_stamp_ns
from surface_following.bags.errors import (
    BagError,
    MissingTopicError,
    TopicTypeError,
    TruncatedBagError,
)
from surface_following.bags.format import REPAIRED_KEY, TOPIC_NAMES_KEY
from surface_following.bags.reader import open_bag
from surface_following.bags.run_data import (
    REQUIRED_TOPICS,
    TOPIC_TYPES,
    NormalSeries,
    PhaseMessages,
    RunData,
    ground_truth,
)
from surface_following.bags.run_params import run_params, trajectory_end_ns
from surface_following.graph.contract import (
    BETA_HAT,
    CLOCK,
    DESIRED_TIP,
    FT_RAW,
    FT_WRENCH,
    JOINT_COMMANDS,
    JOINT_STATES,
    NORMAL,
    PHASE,
    SUPERVISOR_STATUS,
    TRACKING_ERROR,
    TRUE_CONTACT,
    TRUE_TIP,
)
from surface_following_core.units import NS_PER_S


def _read(
    path: Path, accept_truncated: bool
) -> tuple[dict[str, str], dict[str, str], dict[str, list[tuple[int, bytes]]], str | None]:
    """``(custom_data, topic → type, topic → [(bag timestamp, CDR)], truncation)``."""
    with open_bag(path, accept_truncated=accept_truncated) as bag:
        reason = bag.truncated_reason
        custom = bag.custom_data
        if reason is None and REPAIRED_KEY in custom:
            reason = f"repaired by `bag repair` ({custom[REPAIRED_KEY]})"
            if not accept_truncated:
                raise TruncatedBagError(f"{path}: truncated bag: {reason}")
        path_of = contract_paths(custom)
        types = {path_of(name): topic.msgtype for name, topic in bag.topics.items()}
        messages: dict[str, list[tuple[int, bytes]]] = {path_of(name): [] for name in bag.topics}
        for message in bag.messages():
            messages[path_of(message.topic)].append((message.stamp_ns, bytes(message.data)))
    return custom, types, messages, reason


def contract_paths(custom: dict[str, str]) -> Callable[[str], str]:
    """Recorded name → the contract's path (the same name unless the run was recorded
    under a namespace or remapping rules, :data:`TOPIC_NAMES_KEY`)."""
    try:
        recorded = json.loads(custom.get(TOPIC_NAMES_KEY, "{}"))
    except json.JSONDecodeError as error:
        raise BagError(f"custom_data {TOPIC_NAMES_KEY} is not JSON: {error}") from None
    if not isinstance(recorded, dict):
        raise BagError(f"custom_data {TOPIC_NAMES_KEY} is not a mapping: {recorded!r}")
    path_of = {name: path for path, name in recorded.items()}
    return lambda name: path_of.get(name, name)


def incompleteness(run: RunData) -> str | None:
    """Why a recorded run is incomplete, or None.

    Every servo-rate topic must start at stamp 0, hold one message per servo period without
    a gap and reach the end of the trajectory; the F/T topics must have no gap longer than
    1.5 F/T periods.
    """
    period = run.servo_period_ns
    end_ns = trajectory_end_ns(run.params, period)
    servo = {
        JOINT_STATES: run.joint_states.stamp_ns,
        JOINT_COMMANDS: run.joint_commands.stamp_ns,
        TRACKING_ERROR: run.tracking_error.stamp_ns,
        DESIRED_TIP: run.desired_tip.stamp_ns,
        BETA_HAT: run.beta_hat.stamp_ns,
        NORMAL: run.normal.stamp_ns,
        SUPERVISOR_STATUS: run.status.stamp_ns,
        TRUE_CONTACT: run.true_contact.stamp_ns,
        TRUE_TIP: run.true_tip.stamp_ns,
    }
    problems = []
    for topic, stamps in servo.items():
        if stamps[0] != 0:
            problems.append(f"{topic} starts at {stamps[0] / NS_PER_S:.3f} s, not 0")
        steps = np.diff(stamps)
        gaps = np.flatnonzero(steps != period)
        if gaps.size:
            lost = int(np.sum(steps[gaps] // period - 1))
            first = stamps[gaps[0]] / NS_PER_S
            problems.append(f"{topic} lost {lost} message(s), the first after {first:.3f} s")
        if end_ns is not None and stamps[-1] < end_ns:
            problems.append(
                f"{topic} stops at {stamps[-1] / NS_PER_S:.3f} s, the trajectory ends at "
                f"{end_ns / NS_PER_S:.3f} s"
            )
    if "ft_rate_hz" in run.params:
        ft_period = NS_PER_S / float(run.params["ft_rate_hz"])
        for topic, stamps in ((FT_RAW, run.ft_raw.stamp_ns), (FT_WRENCH, run.ft_wrench.stamp_ns)):
            steps = np.diff(stamps)
            gaps = np.flatnonzero(steps > 1.5 * ft_period)
            if stamps[0] > period:
                problems.append(f"{topic} starts at {stamps[0] / NS_PER_S:.3f} s")
            if gaps.size:
                lost = int(np.sum(np.round(steps[gaps] / ft_period) - 1))
                problems.append(
                    f"{topic} lost {lost} sample(s), the first after "
                    f"{stamps[gaps[0]] / NS_PER_S:.3f} s"
                )
    if not problems:
        return None
    shown = problems[:3]
    if len(problems) > 3:
        shown.append(f"and {len(problems) - 3} more topic problem(s)")
    return "; ".join(shown)


def _readonly(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


def _freeze(value: Any) -> Any:
    """Make every numpy array of a (nested) series read-only."""
    if isinstance(value, np.ndarray):
        return _readonly(value)
    if hasattr(value, "__dataclass_fields__"):
        for name in value.__dataclass_fields__:
            _freeze(getattr(value, name))
    return value


def load_run(bag_dir: Path | str, *, accept_truncated: bool = False) -> RunData:
    """Load one run's bag directory into a :class:`RunData`.

    Raises:
        NotABagError: the path is not a rosbag2 directory.
        BagReadError: a file cannot be read or a message cannot be decoded.
        MissingTopicError / TopicTypeError: a needed topic is absent, empty or mistyped.
        TruncatedBagError: the bag or the run is incomplete and ``accept_truncated`` is False.
        ParamsError: the run's parameters are missing or malformed.
    """
    path = Path(bag_dir)
    custom_data, types, messages, truncated_reason = _read(path, accept_truncated)
    params, params_source = run_params(path, custom_data)
    decoder = Decoder(path, types, messages)
    for topic in REQUIRED_TOPICS:  # name every missing or mistyped topic before decoding
        if topic not in types:
            raise MissingTopicError(
                f"{path}: topic {topic} ({TOPIC_TYPES[topic]}) is not in the bag"
            )
        if types[topic] != TOPIC_TYPES[topic]:
            raise TopicTypeError(
                f"{path}: topic {topic} has type {types[topic]}, expected {TOPIC_TYPES[topic]}"
            )
    joint_states = decoder.joints(JOINT_STATES)
    true_contact = decoder.wrenches(TRUE_CONTACT)
    true_tip = decoder.points(TRUE_TIP)
    ft_wrench = decoder.wrenches(FT_WRENCH)
    normal_vector = decoder.vectors(NORMAL)
    phase_items = decoder.optional(PHASE)
    clock_items = decoder.optional(CLOCK)
    temperature = decoder.temperature()
    run = RunData(
        bag_dir=path,
        params=MappingProxyType(dict(params)),
        params_source=params_source,
        truncated_reason=truncated_reason,
        joint_states=joint_states,
        joint_commands=decoder.joints(JOINT_COMMANDS),
        tracking_error=decoder.joints(TRACKING_ERROR),
        ft_raw=decoder.wrenches(FT_RAW),
        ft_wrench=ft_wrench,
        true_contact=true_contact,
        true_tip=true_tip,
        desired_tip=decoder.points(DESIRED_TIP),
        beta_hat=decoder.vectors(BETA_HAT),
        normal=NormalSeries(
            normal_vector.stamp_ns,
            normal_vector.values[:, 0].copy(),
            normal_vector.values[:, 1].copy(),
            normal_vector.values[:, 2] > 0.5,
        ),
        status=decoder.status(),
        wall_estimate=decoder.walls(),
        phase_messages=None
        if phase_items is None
        else PhaseMessages(
            np.array([t for t, _ in phase_items], dtype=np.int64),
            np.array([m.data for _, m in phase_items], dtype=str),
        ),
        clock_ns=None
        if clock_items is None
        else np.sort(np.array([clock_stamp_ns(m) for _, m in clock_items], dtype=np.int64)),
        temperature=temperature,
        true_normal_force_n=np.empty(0),
        in_contact=np.empty(0, dtype=bool),
        penetration_m=np.empty(0),
        measured_normal_force_n=np.empty(0),
    )
    derived = ground_truth(
        run.params, true_contact.force[:, :2], true_tip.xy, ft_wrench.force[:, :2]
    )
    run = replace(run, **derived)
    if truncated_reason is None:
        reason = incompleteness(run)
        if reason is not None:
            if not accept_truncated:
                raise TruncatedBagError(f"{path}: incomplete recording: {reason}")
            run = replace(run, truncated_reason=reason)
    return _freeze(run)
