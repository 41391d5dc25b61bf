"""Actuator safety of the simulated drives, ROS-free: command checks, brake, speed governor.

Used by :class:`surface_following.sim.plant.ArmPlant` (brake torque, speed governor) and by the
``arm_sim`` node (command checks, watchdog, counters of ``/arm_sim/safety``).

* **Safe torque (motor brake)**: ``tau = sat(-D qd_measured)`` per joint, ``D`` the brake
  damping [N·m·s/rad], ``qd_measured`` the encoder velocity the drive itself measures
  (the one ``/joint_states`` publishes), saturated at the motor limits.
* **Speed governor**: while a joint's measured speed is above the limit, the torque along
  its motion is at most ``-D (|qd| - v_limit)``: a torque that would push it further is
  replaced by one that brakes it back to the limit; below the limit nothing changes.
* **Command checks**, in this order (the first failure names the reason): a stamp older than
  the awaited step is a stale repeat (a lockstep retransmission: ignored, counted); then
  the number of names and efforts, the joint names (``joint1``, ``joint2``, any order, once
  each), finite efforts, and a stamp newer than the awaited step (future). A command failing
  one of these is rejected: the drive applies the safe torque for that step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from surface_following.sim.deadline import DeadlineCounters
from surface_following_core import control
from surface_following_core.names import JOINT_NAMES

STALE_STAMP = "stale_stamp"
WRONG_LENGTH = "wrong_length"
UNKNOWN_JOINT_NAMES = "unknown_joint_names"
NON_FINITE = "non_finite"
FUTURE_STAMP = "future_stamp"
#: Reasons that reject a command (the safe torque is applied for the step).
REJECT_REASONS = (WRONG_LENGTH, UNKNOWN_JOINT_NAMES, NON_FINITE, FUTURE_STAMP)
#: The joints are still when every true |qd| is below this [rad/s].
STILL_RADPS = 0.01


@dataclass(frozen=True)
class CommandCheck:
    """Outcome of :func:`check_command`.

    Attributes:
        torque_nm: the command's efforts in joint order (2,) [N·m]; None unless accepted.
        reason: None if accepted, else one of ``STALE_STAMP`` or ``REJECT_REASONS``.
        detail: what was wrong, for the log.
    """

    torque_nm: np.ndarray | None
    reason: str | None = None
    detail: str = ""

    @property
    def accepted(self) -> bool:
        return self.reason is None

    @property
    def stale(self) -> bool:
        return self.reason == STALE_STAMP


def check_command(
    names: Sequence[str], efforts: Sequence[float], stamp_ns: int, awaited_stamp_ns: int
) -> CommandCheck:
    """Check a torque command against the step the plant waits for (module docstring)."""
    if stamp_ns < awaited_stamp_ns:
        return CommandCheck(None, STALE_STAMP, f"stamp {stamp_ns} ns < awaited {awaited_stamp_ns}")
    if len(names) != len(JOINT_NAMES) or len(efforts) != len(names):
        detail = f"{len(names)} names and {len(efforts)} efforts, expected 2 and 2"
        return CommandCheck(None, WRONG_LENGTH, detail)
    if sorted(names) != sorted(JOINT_NAMES):
        return CommandCheck(None, UNKNOWN_JOINT_NAMES, f"names {list(names)}")
    values = [float(efforts[names.index(name)]) for name in JOINT_NAMES]
    if not all(math.isfinite(v) for v in values):
        return CommandCheck(None, NON_FINITE, f"efforts {values}")
    if stamp_ns > awaited_stamp_ns:
        return CommandCheck(
            None, FUTURE_STAMP, f"stamp {stamp_ns} ns > awaited {awaited_stamp_ns}"
        )
    return CommandCheck(np.array(values))


def brake_torque(
    qd_radps: np.ndarray, damping_nms_per_rad: Sequence[float], limits_nm: Sequence[float]
) -> np.ndarray:
    """Safe torque ``sat(-D qd)`` (2,) [N·m] for the velocity ``qd`` (2,) [rad/s].

    The core's brake law (:func:`surface_following_core.control.brake_torque`), the one the
    controller's SAFE_STOP applies with ``D = F_v``.
    """
    return control.brake_torque(qd_radps, damping_nms_per_rad, limits_nm).tau_nm


def govern_speed(
    tau_nm: tuple[float, float],
    qd_radps: Sequence[float],
    limit_radps: float,
    damping_nms_per_rad: Sequence[float],
    limits_nm: Sequence[float],
) -> tuple[tuple[float, float], tuple[bool, bool]]:
    """Speed governor (module docstring): ``(torque (2,) [N·m], per joint: changed)``."""
    out = [tau_nm[0], tau_nm[1]]
    changed = [False, False]
    for j in range(2):
        speed = abs(qd_radps[j])
        if speed <= limit_radps:
            continue
        direction = math.copysign(1.0, qd_radps[j])
        bound = -damping_nms_per_rad[j] * (speed - limit_radps)  # along the motion
        if direction * out[j] > bound:
            brake = max(bound, -limits_nm[j])
            out[j] = direction * brake
            changed[j] = True
    return (out[0], out[1]), (changed[0], changed[1])


def is_still(qd_radps: np.ndarray) -> bool:
    """Every joint slower than ``STILL_RADPS``."""
    return bool(np.max(np.abs(qd_radps)) < STILL_RADPS)


def brake_over(qd_radps: np.ndarray, steps: int, max_steps: int) -> bool:
    """The brake free-run ends once the joints are still or after ``max_steps`` steps."""
    return is_still(qd_radps) or steps >= max_steps


class CommandWatchdog:
    """Wall-time bound on the wait for the awaited command (one bound per wait).

    :meth:`waited_too_long` is polled by a timer; every poll adds the wall time since the
    previous one, but at most ``max_poll_gap_s``, so a stall of the polling process itself
    (the awaited command may sit unread in its queue) does not count in full.
    """

    def __init__(self, max_poll_gap_s: float) -> None:
        self.timeout_s = math.inf
        self._max_gap_s = max_poll_gap_s
        self._waited_s = 0.0
        self._polled_at = 0.0

    def restart(self, now_s: float, timeout_s: float) -> None:
        """A new wait starts at ``now_s`` [s], bounded by ``timeout_s`` [s]."""
        self.timeout_s = timeout_s
        self._waited_s = 0.0
        self._polled_at = now_s

    def waited_too_long(self, now_s: float) -> bool:
        """True once the awaited command is overdue by more than ``timeout_s``."""
        self._waited_s += min(max(now_s - self._polled_at, 0.0), self._max_gap_s)
        self._polled_at = now_s
        return self._waited_s > self.timeout_s

    @property
    def waited_s(self) -> float:
        """Wall time counted since the last restart [s]."""
        return self._waited_s


class LogThrottle:
    """At most one log line per key and ``period_s`` [s], with the count of events since."""

    def __init__(self, period_s: float) -> None:
        self._period_s = period_s
        self._last: dict[str, float] = {}
        self._pending: dict[str, int] = {}

    def event(self, key: str, now_s: float) -> int:
        """Record one event; return how many to report now (0: stay quiet)."""
        self._pending[key] = self._pending.get(key, 0) + 1
        last = self._last.get(key)
        if last is not None and now_s - last < self._period_s:
            return 0
        self._last[key] = now_s
        return self._pending.pop(key)


@dataclass
class SafetyCounters:
    """What ``/arm_sim/safety`` reports (counts since the run started)."""

    state: str = "waiting"  # waiting, running, braking, stopped, done
    fault: str = "none"  # none, command_timeout, shutdown
    torque_saturations: tuple[int, int] = (0, 0)
    speed_limit_events: tuple[int, int] = (0, 0)
    overspeed_steps: tuple[int, int] = (0, 0)
    watchdog_trips: int = 0
    stale_commands: int = 0
    brake_steps: int = 0
    deadline: DeadlineCounters | None = None  # free-running pacing only

    def __post_init__(self) -> None:
        self.rejected = dict.fromkeys(REJECT_REASONS, 0)

    def key_values(self) -> list[tuple[str, str]]:
        pairs = [("state", self.state), ("fault", self.fault)]
        for name in ("torque_saturations", "speed_limit_events", "overspeed_steps"):
            for joint, count in zip(JOINT_NAMES, getattr(self, name), strict=True):
                pairs.append((f"{name}_{joint}", str(count)))
        pairs += [(f"rejected_{reason}", str(n)) for reason, n in self.rejected.items()]
        pairs += [
            ("ignored_stale_commands", str(self.stale_commands)),
            ("watchdog_trips", str(self.watchdog_trips)),
            ("brake_steps", str(self.brake_steps)),
        ]
        if self.deadline is not None:
            pairs += self.deadline.key_values()
        return pairs

    @property
    def level(self) -> str:
        """``ERROR`` with a fault, ``WARN`` after a limit event or a rejection, else ``OK``."""
        if self.fault != "none":
            return "ERROR"
        events = sum(self.torque_saturations) + sum(self.speed_limit_events)
        if events or sum(self.rejected.values()):
            return "WARN"
        return "OK"


#: Keys of ``SafetyCounters.key_values`` whose change is published at once.
_URGENT_KEYS = frozenset(
    {"state", "fault", "watchdog_trips", *(f"rejected_{reason}" for reason in REJECT_REASONS)}
)


class SafetyReport:
    """When ``/arm_sim/safety`` is published: only on change (never every step).

    A change of the state, the fault, the watchdog trips or a rejection count is published at
    once; other counters (saturations, speed-limit events, stale repeats) at most once per
    ``every_steps`` servo steps, so that the report goes by sim time (deterministic).
    """

    def __init__(self, every_steps: int) -> None:
        self._every_steps = every_steps
        self._last: dict[str, str] | None = None
        self._last_step = 0

    def due(self, counters: SafetyCounters, step: int) -> list[tuple[str, str]] | None:
        """The key-value pairs to publish at servo step ``step``, or None."""
        pairs = counters.key_values()
        values = dict(pairs)
        last = self._last
        if last == values:
            return None
        urgent = last is None or any(values[k] != last.get(k) for k in _URGENT_KEYS)
        if not urgent and step - self._last_step < self._every_steps:
            return None
        self._last = values
        self._last_step = step
        return pairs
