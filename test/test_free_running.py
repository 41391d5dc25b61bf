"""Free-running pacing on the real graph: arm_sim steps on wall time whatever happens.

How many commands miss their deadline depends on the machine (docs/hardware.md measures
it with ``./sf bench``); what must hold on any machine is the rule: every servo step is
taken and published, each step applied either its own command, the last one held, or the
brake, and the counts on ``/arm_sim/safety`` add up.
"""

from __future__ import annotations

import numpy as np
import pytest
from graph_probe import Capture, run_graph
from test_graph_lockstep import SHORT

from surface_following.graph import conversions, topics

PERIOD_NS = 1_000_000  # config/paper.yaml: 1 kHz


def last_safety(capture: Capture) -> dict[str, str]:
    message = capture.messages(topics.ARM_SAFETY)[-1]
    return {pair.key: pair.value for pair in message.status[0].values}


@pytest.fixture(scope="module", params=[[], ["--composed"]], ids=["separate", "composed"])
def free_run(request) -> Capture:
    capture = run_graph(SHORT, bringup_args=["--pacing", "wall", *request.param])
    assert capture.returncode == 0, capture.output
    return capture


def test_every_servo_step_is_taken_and_published(free_run) -> None:
    stamps = [
        conversions.from_time(m.header.stamp) for m in free_run.messages(topics.JOINT_STATES)
    ]
    np.testing.assert_array_equal(np.diff(stamps), PERIOD_NS)
    assert stamps[0] == 0


def test_the_deadline_counts_add_up_and_the_run_ends_done(free_run) -> None:
    safety = last_safety(free_run)
    steps = len(free_run.payloads[topics.JOINT_STATES])
    assert safety["state"] == "done"
    assert int(safety["ticks"]) == steps
    misses = int(safety["deadline_misses"])
    assert misses == int(safety["held_steps"]) + int(safety["braked_steps"])
    assert 0 <= misses <= steps


def test_three_ft_samples_per_step_still_arrive_one_message_each(free_run) -> None:
    steps = len(free_run.payloads[topics.JOINT_STATES])
    assert len(free_run.payloads[topics.FT_RAW]) == 3 * (steps - 1)


def test_a_lockstep_run_reports_no_deadline_counters() -> None:
    capture = run_graph(SHORT)
    assert capture.returncode == 0, capture.output
    assert "deadline_misses" not in last_safety(capture)
