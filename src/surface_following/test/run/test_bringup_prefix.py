"""bringup's --prefix: a node's process started through another command (another host)."""

from __future__ import annotations

import pytest

from surface_following.run.bringup import BringupError, parse_prefixes


def test_a_prefix_is_split_as_a_shell_would() -> None:
    prefixes = parse_prefixes(["arm_sim=ssh -o 'BatchMode yes' arm-pc"])
    assert prefixes == {"arm_sim": ["ssh", "-o", "BatchMode yes", "arm-pc"]}


def test_the_container_takes_the_prefix_when_composed() -> None:
    assert parse_prefixes(["container=ip netns exec a"], composed=True) == {
        "container": ["ip", "netns", "exec", "a"]
    }


@pytest.mark.parametrize(
    ("text", "composed"),
    [("arm_sim", False), ("nobody=ssh x", False), ("arm_sim=", False), ("arm_sim=ssh x", True)],
)
def test_a_prefix_naming_no_node_or_no_command_is_refused(text: str, composed: bool) -> None:
    with pytest.raises(BringupError, match="NODE=COMMAND"):
        parse_prefixes([text], composed)
