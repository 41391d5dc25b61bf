"""matching: a run waits for every reported writer/reader pair, not for discovery counts."""

from __future__ import annotations

from surface_following.matching import Endpoint, MatchReport, unmatched

STATES = "/joint_states"
CLOCK = "/clock"


def report(node: str, *endpoints: tuple[str, str, int]) -> MatchReport:
    return MatchReport(node, tuple(sorted(Endpoint(*e) for e in endpoints)))


def reports(*items: MatchReport) -> dict[str, MatchReport]:
    return {r.node: r for r in items}


def test_a_graph_whose_reported_pairs_all_matched_may_start() -> None:
    graph = reports(
        report("arm_sim", (STATES, "pub", 2)),
        report("surface_controller", (STATES, "sub", 1)),
        report("probe", (STATES, "sub", 1)),
    )
    assert unmatched(graph, ["arm_sim", "surface_controller", "probe"]) == []


def test_a_missing_report_keeps_the_graph_waiting() -> None:
    graph = reports(report("arm_sim", (STATES, "pub", 0)))
    assert unmatched(graph, ["arm_sim", "record"]) == ["no match report from record"]


def test_a_writer_that_has_not_matched_a_reported_reader_keeps_the_graph_waiting() -> None:
    # the probe's reader sees the writer, but the writer has matched only the controller
    graph = reports(
        report("arm_sim", (STATES, "pub", 1)),
        report("surface_controller", (STATES, "sub", 1)),
        report("probe", (STATES, "sub", 1)),
    )
    assert unmatched(graph, []) == ["arm_sim pub /joint_states: matched 1/2"]


def test_a_reader_that_has_not_matched_the_writer_keeps_the_graph_waiting() -> None:
    graph = reports(report("arm_sim", (STATES, "pub", 1)), report("probe", (STATES, "sub", 0)))
    assert unmatched(graph, []) == ["probe sub /joint_states: matched 0/1"]


def test_a_pending_subscription_holds_the_writer_before_the_reader_exists() -> None:
    # a recorder that has not subscribed to /clock yet reports it as matched 0
    graph = reports(
        report("arm_sim", (CLOCK, "pub", 3)),
        report("record", (CLOCK, "sub", 0)),
        *(report(n, (CLOCK, "sub", 1)) for n in ("ft_sensor", "phase_supervisor", "ctl")),
    )
    assert unmatched(graph, []) == [
        "arm_sim pub /clock: matched 3/4",
        "record sub /clock: matched 0/1",
    ]


def test_expected_counts_hold_a_writer_whose_readers_have_not_reported() -> None:
    # bringup expects two subscribers (e.g. --wait-subscriber) though only one reported
    graph = reports(report("arm_sim", (STATES, "pub", 1)), report("ctl", (STATES, "sub", 1)))
    assert unmatched(graph, [], {STATES: (1, 2)}) == ["arm_sim pub /joint_states: matched 1/2"]
    assert unmatched(graph, [], {STATES: (1, 1)}) == []


def test_expected_publishers_hold_a_reader_whose_writer_has_not_reported() -> None:
    graph = reports(report("probe", (STATES, "sub", 0)))
    assert unmatched(graph, [], {STATES: (1, 0)}) == ["probe sub /joint_states: matched 0/1"]


def test_more_matches_than_reported_counterparts_is_enough() -> None:
    # readers nobody reports (an echo tool) add matches, never missing ones
    graph = reports(report("arm_sim", (STATES, "pub", 5)), report("ctl", (STATES, "sub", 1)))
    assert unmatched(graph, ["arm_sim"]) == []
