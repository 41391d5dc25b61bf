"""Free-running pacing at the drives (``pacing: wall``), ROS-free: a deadline per command.

In lockstep ``arm_sim`` waits for the command of step ``k`` before it advances; on wall
time it cannot. The drives tick at the servo rate whatever happens, and at the tick that
ends step ``k`` they apply:

* the command stamped ``t_k`` if it arrived before the tick (on time: exactly what the
  lockstep would have applied);
* else the last command applied, held for at most ``max_held_steps`` consecutive steps
  (a **deadline miss**: one missing command is a small error, a dead controller is not);
* after that the safe torque (the brake of ``actuator_safety``), until a command is on
  time again.

A command that arrives after its tick is **late**: never applied (its step is gone),
counted. The same rule serves a real arm's driver: it is the contract, not the simulation.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np


class Applied(Enum):
    """What the drives applied during one step."""

    COMMAND = "command"  # the step's own command, on time
    HELD = "held"  # the last applied command again (deadline miss)
    BRAKE = "brake"  # the safe torque (deadline missed more than max_held_steps in a row)


@dataclass
class DeadlineCounters:
    """Per-run counts, published on ``/arm_sim/safety``."""

    deadline_misses: int = 0  # steps whose command was not there at the tick
    held_steps: int = 0  # of those, steps that held the last command
    braked_steps: int = 0  # of those, steps that braked
    late_commands: int = 0  # commands that arrived after their tick (dropped)
    ticks: int = 0  # servo ticks of the run
    tick_overruns: int = 0  # ticks that came over 1.5 periods after the previous one

    def key_values(self) -> list[tuple[str, str]]:
        return [(name, str(value)) for name, value in vars(self).items()]


class CommandDeadline:
    """The torque rule of one free-running run (see the module's docstring)."""

    def __init__(self, max_held_steps: int) -> None:
        if max_held_steps < 0:
            raise ValueError(f"max_held_steps must be >= 0, got {max_held_steps}")
        self.max_held_steps = max_held_steps
        self.counters = DeadlineCounters()
        self._last: np.ndarray | None = None
        self._missed_in_a_row = 0

    def at_tick(self, on_time: np.ndarray | None) -> tuple[Applied, np.ndarray | None]:
        """What to apply for the step whose tick this is; ``on_time``: its command (2,)
        [N·m] if it arrived before the tick. Returns the kind and the torque (None: brake,
        which the caller computes from the drives' own velocity)."""
        if on_time is not None:
            self._last = np.array(on_time, dtype=float)
            self._missed_in_a_row = 0
            return Applied.COMMAND, self._last
        self.counters.deadline_misses += 1
        self._missed_in_a_row += 1
        if self._last is not None and self._missed_in_a_row <= self.max_held_steps:
            self.counters.held_steps += 1
            return Applied.HELD, self._last
        self.counters.braked_steps += 1
        return Applied.BRAKE, None

    def tick(self, overrun: bool) -> None:
        """A servo tick happened; ``overrun``: the simulator itself was late for it."""
        self.counters.ticks += 1
        self.counters.tick_overruns += int(overrun)

    def late(self) -> None:
        """A command arrived after its step's tick."""
        self.counters.late_commands += 1
