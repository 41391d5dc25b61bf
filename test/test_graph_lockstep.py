"""The real graph (four processes, Fast DDS, pybullet) in lockstep: phases, contact, force.

One set of gains (config/paper.yaml) for every case; one CDABC cycle each.
"""

from __future__ import annotations

import numpy as np
import pytest
from graph_probe import Capture, run_graph

from surface_following import inprocess, topics
from surface_following.bringup import parse_override

NORMAL = np.array([1.0, 0.0])  # the paper.yaml wall: alpha = 0
F_ND = 45.0


def contact_losses_after_first_impact(capture: Capture, until_s: float) -> int:
    t, f_n = capture.true_normal_force(NORMAL)
    touching = f_n > 0.0
    first = int(np.argmax(touching))
    window = touching[first : int(np.searchsorted(t, until_s))]
    return int(np.count_nonzero(window[:-1] & ~window[1:]))


def leave_time_s(capture: Capture) -> float:
    """Stamp at which the supervisor went back to FREE after the constrained segment."""
    statuses = capture.status()
    seen_contact = False
    for status in statuses:
        if status.phase.value != "FREE":
            seen_contact = True
        elif seen_contact:
            return status.stamp_ns * 1e-9
    raise AssertionError("the supervisor never left the wall")


@pytest.fixture(scope="module")
def transition_5mm() -> Capture:
    capture = run_graph(["cycles:=1", "zeta_mm:=5.0", "mode:=transition"])
    assert capture.returncode == 0, capture.output
    return capture


def test_transition_control_goes_free_transition_constrained_free(transition_5mm) -> None:
    assert transition_5mm.phases() == ["FREE", "TRANSITION", "CONSTRAINED", "FREE"]


def test_transition_control_rebounds_at_most_once_after_the_first_impact(transition_5mm) -> None:
    losses = contact_losses_after_first_impact(transition_5mm, leave_time_s(transition_5mm))
    assert losses <= 1


def test_transition_control_presses_45_n_before_the_end_of_the_segment(transition_5mm) -> None:
    t, f_n = transition_5mm.true_normal_force(NORMAL)
    leave = leave_time_s(transition_5mm)
    late = (t > leave - 0.3) & (t < leave - 0.05)
    assert np.all(np.abs(f_n[late] - F_ND) < 0.1 * F_ND), f_n[late].min()


def test_wall_estimate_is_the_closer_wall(transition_5mm) -> None:
    shift = transition_5mm.status()[-1].wall_shift_m
    # f_n reaches the 5 N threshold 0.33 mm into the 15 kN/m tool: the estimate is short by that
    assert -0.005 < shift < -0.0045


def test_graph_torques_equal_the_in_process_reference(transition_5mm, tmp_path) -> None:
    # Same parameters through the same core objects in one process: identical torques
    # prove the graph used exactly the inputs the stamp contract names.
    values = inprocess.values_from_params_file(
        inprocess.default_params_file(), {"cycles": 1, "zeta_mm": 5.0, "mode": "transition"}
    )
    reference = inprocess.run(values).arrays()
    stamps, torques = transition_5mm.torques()
    n = min(len(stamps), len(reference["stamp_ns"]))
    assert n > 5000
    np.testing.assert_array_equal(stamps[:n], reference["stamp_ns"][:n])
    np.testing.assert_array_equal(torques[:n], reference["tau_nm"][:n])


def test_smooth_landing_without_uncertainty_settles_at_45_n() -> None:
    capture = run_graph(["cycles:=1", "zeta_mm:=0.0", "mode:=transition"])
    assert capture.returncode == 0, capture.output
    leave = leave_time_s(capture)
    assert contact_losses_after_first_impact(capture, leave) == 0
    t, f_n = capture.true_normal_force(NORMAL)
    late = (t > leave - 0.3) & (t < leave - 0.05)
    assert np.all(np.abs(f_n[late] - F_ND) < 0.1 * F_ND)


SHORT = [
    "cycles:=1",
    "zeta_mm:=5.0",
    "rest_s:=0.1",
    "cd_duration_s:=0.3",
    "da_duration_s:=0.4",
    "a_dwell_s:=0.1",
    "ab_duration_s:=0.3",
    "bc_duration_s:=0.3",
]


@pytest.fixture(scope="module")
def short_runs() -> tuple[Capture, Capture]:
    """The same short run twice; the second republishes any step 10 ms late (wall time)."""
    plain = run_graph(SHORT)
    assert plain.returncode == 0, plain.output
    repeated = run_graph([*SHORT, "arm_sim.retransmit_after_s:=0.01"])
    assert repeated.returncode == 0, repeated.output
    return plain, repeated


def test_two_runs_publish_identical_payloads(short_runs) -> None:
    plain, _ = short_runs
    again = run_graph(SHORT)
    assert again.returncode == 0, again.output
    for topic in plain.payloads:
        if topic == topics.CLOCK:
            continue
        # Compare decoded payloads: CDR alignment padding after strings is not initialised
        # by the serializer, so raw bytes may differ where no field does.
        first, second = plain.messages(topic), again.messages(topic)
        assert len(first) == len(second), topic
        assert first == second, topic


def test_republished_steps_change_no_result(short_runs) -> None:
    # Republishing makes repeats frequent; every node answers a repeat from its cache, so
    # the torques still equal the in-process reference exactly.
    _, repeated = short_runs
    overrides = dict(parse_override(text) for text in SHORT)
    values = inprocess.values_from_params_file(inprocess.default_params_file(), overrides)
    reference = inprocess.run(values).arrays()
    stamps, torques = repeated.torques()
    unique, first = np.unique(stamps, return_index=True)
    n = min(len(unique), len(reference["stamp_ns"]))
    assert n > 1500
    np.testing.assert_array_equal(unique[:n], reference["stamp_ns"][:n])
    np.testing.assert_array_equal(torques[first][:n], reference["tau_nm"][:n])
