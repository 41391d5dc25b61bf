"""Whether every writer/reader pair of a graph has matched, judged from the nodes' reports.

Discovery counts (``count_subscribers``) only say that *one* participant has seen an
endpoint. A message reaches a reader only once that reader's writer and the reader have
matched each other, which under load can take a Fast DDS announcement period (seconds)
longer than another participant's discovery: a run started on discovery counts alone gave
a probe nothing of ``arm_sim``'s first 862 ms (measured in CI). So each process reports, for
each of its endpoints, how many counterparts it has matched (``match_report.MatchReporter``
on ``/_graph/matches``), and the run starts only when every reported endpoint has matched
every counterpart the run expects or the reports hold. ROS-free.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Literal

Kind = Literal["pub", "sub"]
KINDS: tuple[Kind, ...] = ("pub", "sub")
OTHER: dict[Kind, Kind] = {"pub": "sub", "sub": "pub"}


@dataclass(frozen=True, order=True)
class Endpoint:
    """One publisher (``pub``) or subscription (``sub``) and how many counterparts it has
    matched; a subscription the process will create but has not yet reports 0."""

    topic: str
    kind: Kind
    matched: int


@dataclass(frozen=True)
class MatchReport:
    """A process's endpoints (sorted), by node name."""

    node: str
    endpoints: tuple[Endpoint, ...]


def unmatched(
    reports: Mapping[str, MatchReport],
    required: Iterable[str],
    expected: Mapping[str, tuple[int, int]] | None = None,
    discovered: Iterable[tuple[str, str, Kind]] = (),
) -> list[str]:
    """What still keeps the graph from starting: missing reports, unmatched endpoints.

    ``reports``: the latest report of each node; ``required``: nodes whose report must be
    there; ``expected``: topic -> (publishers, subscribers) the run needs at least;
    ``discovered``: ``(node, topic, kind)`` endpoints that discovery shows for reporting
    nodes, each of which their report must hold (a recorder's report can lag behind its
    new subscriptions). Every reported endpoint must have matched as many counterparts as
    ``expected`` names and as the reports hold (a reported, not yet created subscription
    counts too, so a writer cannot start before a recorder has even subscribed). Endpoints
    only seen in discovery are not counted: a SIGKILLed process's stay there until its
    lease runs out.
    """
    expected = expected or {}
    missing = [f"no match report from {name}" for name in required if name not in reports]
    holders: dict[tuple[str, Kind], list[str]] = {}
    for report in reports.values():
        for endpoint in report.endpoints:
            holders.setdefault((endpoint.topic, endpoint.kind), []).append(report.node)
    for node, topic, kind in dict.fromkeys(discovered):
        if node in reports and node not in holders.get((topic, kind), []):
            missing.append(f"{node} {kind} {topic}: discovered, not yet in its report")
    for report in reports.values():
        for endpoint in report.endpoints:
            other = OTHER[endpoint.kind]
            counts = expected.get(endpoint.topic, (0, 0))
            floor = counts[1] if endpoint.kind == "pub" else counts[0]
            counterparts = holders.get((endpoint.topic, other), [])
            needed = max(floor, len(counterparts))
            if endpoint.matched < needed:
                reported = f"{other}s reported by {', '.join(sorted(counterparts)) or 'nobody'}"
                missing.append(
                    f"{report.node} {endpoint.kind} {endpoint.topic}: "
                    f"matched {endpoint.matched}/{needed} ({reported})"
                )
    return missing
