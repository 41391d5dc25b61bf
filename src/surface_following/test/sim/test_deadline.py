"""The drives' deadline rule of free-running pacing."""

from __future__ import annotations

import numpy as np
import pytest

from surface_following.sim.deadline import Applied, CommandDeadline

TAU = np.array([1.0, -2.0])


def test_a_command_on_time_is_applied_as_it_is() -> None:
    deadline = CommandDeadline(max_held_steps=2)
    kind, torque = deadline.at_tick(TAU)
    assert kind is Applied.COMMAND
    np.testing.assert_array_equal(torque, TAU)
    assert deadline.counters.deadline_misses == 0


def test_a_miss_holds_the_last_command_then_the_drives_brake() -> None:
    deadline = CommandDeadline(max_held_steps=2)
    deadline.at_tick(TAU)
    kinds = [deadline.at_tick(None)[0] for _ in range(4)]
    assert kinds == [Applied.HELD, Applied.HELD, Applied.BRAKE, Applied.BRAKE]
    counters = deadline.counters
    assert (counters.deadline_misses, counters.held_steps, counters.braked_steps) == (4, 2, 2)


def test_a_command_on_time_again_ends_the_braking_and_resets_the_hold() -> None:
    deadline = CommandDeadline(max_held_steps=1)
    deadline.at_tick(TAU)
    deadline.at_tick(None)
    assert deadline.at_tick(None)[0] is Applied.BRAKE
    assert deadline.at_tick(2 * TAU)[0] is Applied.COMMAND
    kind, torque = deadline.at_tick(None)
    assert kind is Applied.HELD
    np.testing.assert_array_equal(torque, 2 * TAU)


def test_a_miss_before_any_command_brakes() -> None:
    assert CommandDeadline(max_held_steps=3).at_tick(None) == (Applied.BRAKE, None)


def test_no_hold_brakes_at_the_first_miss() -> None:
    deadline = CommandDeadline(max_held_steps=0)
    deadline.at_tick(TAU)
    assert deadline.at_tick(None)[0] is Applied.BRAKE


def test_late_commands_are_counted_and_published_with_the_misses() -> None:
    deadline = CommandDeadline(max_held_steps=1)
    deadline.at_tick(None)
    deadline.late()
    assert dict(deadline.counters.key_values()) == {
        "deadline_misses": "1",
        "held_steps": "0",
        "braked_steps": "1",
        "late_commands": "1",
        "ticks": "0",
        "tick_overruns": "0",
    }


def test_ticks_and_the_simulators_own_overruns_are_counted() -> None:
    deadline = CommandDeadline(max_held_steps=1)
    for overrun in (False, True, False):
        deadline.tick(overrun)
    assert (deadline.counters.ticks, deadline.counters.tick_overruns) == (3, 1)


def test_a_held_command_is_a_copy_the_caller_cannot_change() -> None:
    deadline = CommandDeadline(max_held_steps=1)
    command = TAU.copy()
    deadline.at_tick(command)
    command[:] = 0.0
    np.testing.assert_array_equal(deadline.at_tick(None)[1], TAU)


def test_a_negative_hold_is_refused() -> None:
    with pytest.raises(ValueError, match="max_held_steps"):
        CommandDeadline(max_held_steps=-1)
