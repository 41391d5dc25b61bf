"""The composed deployment (the four nodes in one `container` process, one executor) is the
same graph: a lockstep run equals the in-process loop on every step and publishes the same
payloads, topic by topic, as the four separate processes."""

from __future__ import annotations

import pytest
from graph_probe import UNSTEPPED_TOPICS, Capture, run_graph
from test_graph_lockstep import SHORT, TRANSITION_5MM, assert_every_step_equal, reference

from surface_following.graph import topics

COMPOSED = ["--composed"]


@pytest.fixture(scope="module")
def composed_5mm() -> Capture:
    capture = run_graph(["cycles:=1", "zeta_mm:=5.0", "mode:=transition"], bringup_args=COMPOSED)
    assert capture.returncode == 0, capture.output
    return capture


def test_composed_run_equals_the_in_process_loop_on_every_step(composed_5mm) -> None:
    assert_every_step_equal(composed_5mm, reference(TRANSITION_5MM))


def test_composed_run_goes_through_the_transition(composed_5mm) -> None:
    assert composed_5mm.phases() == ["FREE", "TRANSITION", "CONSTRAINED", "FREE"]


def test_composed_and_separate_processes_publish_identical_payloads() -> None:
    composed = run_graph(SHORT, bringup_args=COMPOSED)
    assert composed.returncode == 0, composed.output
    separate = run_graph(SHORT)
    assert separate.returncode == 0, separate.output
    for topic in separate.payloads:
        if topic == topics.CLOCK or topic in UNSTEPPED_TOPICS:
            continue  # as in test_graph_lockstep's comparison of two runs
        first, second = separate.messages(topic), composed.messages(topic)
        assert len(first) == len(second), topic
        assert first == second, topic
