"""The stamp contract of the deterministic lockstep (ROS-free).

``arm_sim`` owns time. Servo step ``k`` has stamp ``t_k = k·T`` (integer ns). The F/T
sensor samples ``N = ft_per_servo`` times per servo period; the samples taken while the
command of step ``k−1`` is applied are stamped ``⌊((k−1)·N + j)·T/N⌋``, ``j = 1 … N``, so
the last one is stamped ``t_k``. Step 0 has no sample: ``ft_sensor`` answers the joint
state stamped 0 with a zero wrench stamped 0 (the DSP has nothing to report yet), so
every consumer finds a filtered wrench at every step stamp.

Who waits for what before acting (enforced with :class:`StampStore`):

- ``arm_sim`` advances to step ``k+1`` on the command stamped ``t_k``.
- ``ft_sensor`` processes the F/T sample stamped ``s ∈ (t_{k−1}, t_k]`` once it has the
  joint state stamped ``t_{k−1}`` (the sensor's orientation while it was taken) and the
  temperature reading in force then (stamped at the last multiple of the temperature
  period at or before ``t_{k−1}``).
- ``phase_supervisor`` runs step ``k`` on the joint state and the filtered wrench stamped
  ``t_k``.
- ``surface_controller`` runs step ``k`` on the joint state stamped ``t_k`` and, for
  ``k ≥ 1``, the supervisor status and the filtered wrench stamped ``t_{k−1}``.

The controller thus uses the phase and force of the previous step, so that the F/T DSP and
the host run pipelined, off the servo's critical path, as on the paper's three processors.
Because every input is selected by stamp, never by arrival order, the outcome does not
depend on message timing or CPU load.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Generic, TypeVar

from surface_following_core.units import NS_PER_S

T = TypeVar("T")


class LockstepError(ValueError):
    """Rates that do not form a lockstep (e.g. F/T rate not a multiple of the servo rate)."""


@dataclass(frozen=True)
class LockstepTiming:
    """Servo period and F/T sub-sampling, in integer nanoseconds."""

    servo_period_ns: int
    ft_per_servo: int
    temperature_period_ns: int

    @classmethod
    def from_rates(
        cls, servo_rate_hz: float, ft_rate_hz: float, temperature_rate_hz: float = 10.0
    ) -> LockstepTiming:
        period_ns = round(NS_PER_S / servo_rate_hz)
        if abs(period_ns - NS_PER_S / servo_rate_hz) > 1e-6:
            raise LockstepError(f"servo_rate_hz={servo_rate_hz} gives a non-integer period in ns")
        ratio = ft_rate_hz / servo_rate_hz
        if ratio < 1.0 or abs(ratio - round(ratio)) > 1e-9:
            raise LockstepError(
                f"ft_rate_hz={ft_rate_hz} must be an integer multiple (>= 1) of "
                f"servo_rate_hz={servo_rate_hz}"
            )
        steps = servo_rate_hz / temperature_rate_hz
        if steps < 1.0 or abs(steps - round(steps)) > 1e-9:
            raise LockstepError(
                f"temperature_rate_hz={temperature_rate_hz} must divide "
                f"servo_rate_hz={servo_rate_hz} into an integer number of steps"
            )
        return cls(
            servo_period_ns=period_ns,
            ft_per_servo=round(ratio),
            temperature_period_ns=period_ns * round(steps),
        )

    def step_stamp(self, k: int) -> int:
        """Stamp of servo step ``k`` [ns]."""
        return k * self.servo_period_ns

    def sampled_during(self, sample_stamp_ns: int) -> int:
        """Stamp of the servo step whose command was applied when the sample was taken."""
        if sample_stamp_ns <= 0:
            return 0
        return ((sample_stamp_ns - 1) // self.servo_period_ns) * self.servo_period_ns

    def temperature_stamp(self, step_stamp_ns: int) -> int:
        """Stamp of the temperature reading that holds during the given servo step."""
        return (step_stamp_ns // self.temperature_period_ns) * self.temperature_period_ns

    def temperature_due(self, step_stamp_ns: int) -> bool:
        """True if arm_sim publishes a temperature reading with this step."""
        return step_stamp_ns % self.temperature_period_ns == 0

    def previous(self, stamp_ns: int) -> int | None:
        return None if stamp_ns == 0 else stamp_ns - self.servo_period_ns


class StampStore(Generic[T]):
    """Items keyed by integer stamp; old ones are dropped explicitly."""

    def __init__(self) -> None:
        self._items: dict[int, T] = {}

    def put(self, stamp_ns: int, item: T) -> None:
        self._items[stamp_ns] = item

    def get(self, stamp_ns: int) -> T | None:
        return self._items.get(stamp_ns)

    def __contains__(self, stamp_ns: int) -> bool:
        return stamp_ns in self._items

    def __len__(self) -> int:
        return len(self._items)

    def drop_before(self, stamp_ns: int) -> None:
        for stamp in [s for s in self._items if s < stamp_ns]:
            del self._items[stamp]

    def stamps(self) -> list[int]:
        return sorted(self._items)

    def latest(self, at_or_before_ns: int, max_age_ns: int) -> tuple[int, T] | None:
        """The newest item stamped in ``[at_or_before_ns − max_age_ns, at_or_before_ns]``
        and its stamp, or None (free-running pacing: the latest input that is not stale)."""
        fresh = [s for s in self._items if at_or_before_ns - max_age_ns <= s <= at_or_before_ns]
        if not fresh:
            return None
        stamp = max(fresh)
        return stamp, self._items[stamp]


class RecentAnswers(Generic[T]):
    """The outputs a node published for its last ``size`` input stamps.

    When ``arm_sim`` republishes a step (a message was lost), a node that already answered
    that stamp publishes the cached answer again instead of computing it twice, so a
    repeat never changes a result.
    """

    def __init__(self, size: int = 64) -> None:
        self._items: dict[int, T] = {}
        self._size = size

    def put(self, stamp_ns: int, item: T) -> None:
        self._items[stamp_ns] = item
        if len(self._items) > self._size:
            del self._items[next(iter(self._items))]

    def get(self, stamp_ns: int) -> T | None:
        return self._items.get(stamp_ns)
