"""bringup's composed mode: per-node arguments become per-node parameter sections."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from surface_following.run.bringup import BringupError, composed_args


def test_a_per_node_parameter_goes_to_that_nodes_section_only(tmp_path: Path) -> None:
    arguments = composed_args({"arm_sim": ["-p", "start_when_matched:=false"]}, tmp_path)
    assert arguments[0] == "--params-file"
    document = yaml.safe_load(Path(arguments[1]).read_text())
    assert document == {"arm_sim": {"ros__parameters": {"start_when_matched": False}}}


def test_no_per_node_argument_adds_no_file(tmp_path: Path) -> None:
    assert composed_args({}, tmp_path) == []
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("arguments", [["-r", "a:=b"], ["-p"], ["--log-level", "debug"]])
def test_other_per_node_arguments_are_refused_when_composed(
    tmp_path: Path, arguments: list[str]
) -> None:
    with pytest.raises(BringupError, match="composed"):
        composed_args({"ft_sensor": arguments}, tmp_path)
