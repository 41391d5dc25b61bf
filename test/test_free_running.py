"""Free-running pacing on the real graph: arm_sim steps on wall time whatever happens.

How many commands miss their deadline depends on the machine (docs/hardware.md measures
it with ``./sf bench``); what must hold on any machine is the rule: every servo step is
taken, each step applied either its own command, the last one held, or the brake, and the
counts on ``/arm_sim/safety`` add up. Nothing waits for a slow reader when time does not
wait: a reader more than a queue (1000 messages) behind loses messages, so what the probe
received is checked for order and stamps, not for completeness.
"""

from __future__ import annotations

import numpy as np
import pytest
from graph_probe import Capture, run_graph
from test_graph_lockstep import SHORT

from surface_following.graph import conversions, topics
from surface_following.params import cores
from surface_following.params.overrides import parse_override
from surface_following.run import inprocess

PERIOD_NS = 1_000_000  # config/paper.yaml: 1 kHz


def last_safety(capture: Capture) -> dict[str, str]:
    message = capture.messages(topics.ARM_SAFETY)[-1]
    return {pair.key: pair.value for pair in message.status[0].values}


@pytest.fixture(scope="module", params=[[], ["--composed"]], ids=["separate", "composed"])
def free_run(request) -> Capture:
    capture = run_graph(SHORT, bringup_args=["--pacing", "wall", *request.param])
    assert capture.returncode == 0, capture.output
    return capture


def run_steps() -> int:
    """Servo steps of the SHORT scenario, steps 0 … last (the lockstep's count)."""
    values = inprocess.values_from_params_file(
        inprocess.default_params_file(), dict(map(parse_override, SHORT))
    )
    return cores.build_arm_sim(values).last_step + 1


def stamps_of(capture: Capture, topic: str) -> np.ndarray:
    return np.array([conversions.from_time(m.header.stamp) for m in capture.messages(topic)])


def test_every_servo_step_is_taken_and_the_run_ends_done(free_run) -> None:
    safety = last_safety(free_run)
    assert safety["state"] == "done"
    assert int(safety["ticks"]) == run_steps()


def test_the_deadline_counts_add_up(free_run) -> None:
    safety = last_safety(free_run)
    misses = int(safety["deadline_misses"])
    assert misses == int(safety["held_steps"]) + int(safety["braked_steps"])
    assert 0 <= misses <= int(safety["ticks"])


def test_joint_states_come_in_step_order_on_the_servo_grid(free_run) -> None:
    stamps = stamps_of(free_run, topics.JOINT_STATES)
    assert stamps[0] == 0
    assert np.all(np.diff(stamps) > 0)
    np.testing.assert_array_equal(stamps % PERIOD_NS, 0)
    assert stamps[-1] == (run_steps() - 1) * PERIOD_NS


def test_ft_samples_come_one_message_each_on_the_3_khz_grid(free_run) -> None:
    stamps = stamps_of(free_run, topics.FT_RAW)
    grid = np.array([i * PERIOD_NS // 3 for i in range(1, 3 * (run_steps() - 1) + 1)])
    assert np.all(np.diff(stamps) > 0)  # in order, none twice
    assert set(stamps.tolist()) <= set(grid.tolist())


def test_a_lockstep_run_reports_no_deadline_counters() -> None:
    capture = run_graph(SHORT)
    assert capture.returncode == 0, capture.output
    assert "deadline_misses" not in last_safety(capture)
