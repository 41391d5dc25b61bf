"""matching: a run waits for every reported writer/reader pair, not for discovery counts."""

from __future__ import annotations

from surface_following.graph.matching import Endpoint, MatchReport, unmatched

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
    assert unmatched(graph, []) == [
        "arm_sim pub /joint_states: matched 1/2 (subs reported by probe, surface_controller)"
    ]


def test_a_reader_that_has_not_matched_the_writer_keeps_the_graph_waiting() -> None:
    graph = reports(report("arm_sim", (STATES, "pub", 1)), report("probe", (STATES, "sub", 0)))
    assert unmatched(graph, []) == [
        "probe sub /joint_states: matched 0/1 (pubs reported by arm_sim)"
    ]


def test_a_pending_subscription_holds_the_writer_before_the_reader_exists() -> None:
    # a recorder that has not subscribed to /clock yet reports it as matched 0
    graph = reports(
        report("arm_sim", (CLOCK, "pub", 3)),
        report("record", (CLOCK, "sub", 0)),
        *(report(n, (CLOCK, "sub", 1)) for n in ("ft_sensor", "phase_supervisor", "ctl")),
    )
    assert unmatched(graph, []) == [
        "arm_sim pub /clock: matched 3/4"
        " (subs reported by ctl, ft_sensor, phase_supervisor, record)",
        "record sub /clock: matched 0/1 (pubs reported by arm_sim)",
    ]


def test_expected_counts_hold_a_writer_whose_readers_have_not_reported() -> None:
    # bringup expects two subscribers (e.g. --wait-subscriber) though only one reported
    graph = reports(report("arm_sim", (STATES, "pub", 1)), report("ctl", (STATES, "sub", 1)))
    assert unmatched(graph, [], {STATES: (1, 2)}) == [
        "arm_sim pub /joint_states: matched 1/2 (subs reported by ctl)"
    ]
    assert unmatched(graph, [], {STATES: (1, 1)}) == []


def test_expected_publishers_hold_a_reader_whose_writer_has_not_reported() -> None:
    graph = reports(report("probe", (STATES, "sub", 0)))
    assert unmatched(graph, [], {STATES: (1, 0)}) == [
        "probe sub /joint_states: matched 0/1 (pubs reported by nobody)"
    ]


def test_more_matches_than_reported_counterparts_is_enough() -> None:
    # readers nobody reports (an echo tool) add matches, never missing ones
    graph = reports(report("arm_sim", (STATES, "pub", 5)), report("ctl", (STATES, "sub", 1)))
    assert unmatched(graph, ["arm_sim"]) == []


def test_an_endpoint_discovered_but_missing_from_its_nodes_report_keeps_the_graph_waiting() -> (
    None
):
    # a recorder's report from before it subscribed to /clock: discovery already shows it
    graph = reports(report("arm_sim", (CLOCK, "pub", 1)), report("record", (STATES, "sub", 1)))
    found = [("record", CLOCK, "sub"), ("record", STATES, "sub"), ("arm_sim", CLOCK, "pub")]
    assert unmatched(graph, [], discovered=found) == [
        "record sub /clock: discovered, not yet in its report"
    ]


def test_an_endpoint_of_a_node_without_a_report_is_left_to_the_missing_report() -> None:
    found = [("record", CLOCK, "sub")]
    assert unmatched({}, ["record"], discovered=found) == ["no match report from record"]
