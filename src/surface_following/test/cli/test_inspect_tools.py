"""Tests of the inspection tools themselves: the topic table and their argument errors."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from surface_following.cli import inspect_tools
from surface_following.cli.inspect_graph import TopicRow
from surface_following.graph.qos import LOCKSTEP


def offer(profile):
    return SimpleNamespace(qos_profile=profile)


def test_the_topic_table_lists_types_and_counts_in_columns() -> None:
    row = TopicRow(
        "/joint_states",
        ("sensor_msgs/msg/JointState",),
        (offer(LOCKSTEP),),
        (offer(LOCKSTEP),) * 3,
    )
    assert inspect_tools.format_table([row]).splitlines() == [
        "TOPIC          TYPE                        PUBS  SUBS",
        "/joint_states  sensor_msgs/msg/JointState     1     3",
    ]


@pytest.mark.parametrize(
    ("main", "arguments", "message"),
    [
        (inspect_tools.echo_main, ["/x", "--count", "0"], "expected a whole number >= 1"),
        (inspect_tools.echo_main, ["/x", "--once", "--count", "2"], "not allowed with argument"),
        (inspect_tools.echo_main, ["/x", "--field", "a..b"], "field names separated by dots"),
        (inspect_tools.echo_main, ["/x", "--max-wait", "1"], "--max-wait needs --once or --count"),
        (inspect_tools.echo_main, ["/x", "--timeout", "-1"], "expected a positive number"),
        (inspect_tools.hz_main, ["/x", "--window", "1"], "--window must be >= 2"),
        (inspect_tools.hz_main, ["/x", "--max-wait", "2"], "--max-wait needs --messages"),
        (inspect_tools.hz_main, [], "the following arguments are required: topic"),
        (inspect_tools.topics_main, ["--spin-time", "0"], "expected a positive number"),
    ],
)
def test_bad_arguments_exit_2_with_a_message(main, arguments, message, capsys) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(arguments)
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err
