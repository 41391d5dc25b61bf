"""Whether every writer/reader pair of a graph has matched, judged from the nodes' reports.

Discovery counts (``count_subscribers``) only say that *one* participant has seen an
endpoint. A message reaches a reader only once that reader's writer and the reader have
matched each other, which under load can take a Fast DDS announcement period (seconds)
longer than another participant's discovery: a run started on discovery counts alone gave
a probe nothing of ``arm_sim``'s first 862 ms (measured in CI). So each process reports, for
each of its endpoints, how many counterparts it has matched (``match_report.MatchReporter``
on ``/graph/matches``), and the run starts only when every reported endpoint has matched
every counterpart the run expects or the reports hold. ROS-free.
"""

from __future__ import annotations

from collections import Counter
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
) -> list[str]:
    """What still keeps the graph from starting: missing reports, unmatched endpoints.

    ``reports``: the latest report of each node; ``required``: nodes whose report must be
    there; ``expected``: topic -> (publishers, subscribers) the run needs at least.
    Every reported endpoint must have matched as many counterparts as ``expected`` names
    and as the reports hold (a reported, not yet created subscription counts too, so a
    writer cannot start before a recorder has even subscribed). Endpoints only seen in
    discovery do not count: a SIGKILLed process's stay there until its lease runs out.
    """
    expected = expected or {}
    missing = [f"no match report from {name}" for name in required if name not in reports]
    reported = Counter(
        (endpoint.topic, endpoint.kind)
        for report in reports.values()
        for endpoint in report.endpoints
    )
    for report in reports.values():
        for endpoint in report.endpoints:
            counts = expected.get(endpoint.topic, (0, 0))
            floor = counts[1] if endpoint.kind == "pub" else counts[0]
            needed = max(floor, reported[(endpoint.topic, OTHER[endpoint.kind])])
            if endpoint.matched < needed:
                missing.append(
                    f"{report.node} {endpoint.kind} {endpoint.topic}: "
                    f"matched {endpoint.matched}/{needed}"
                )
    return missing
