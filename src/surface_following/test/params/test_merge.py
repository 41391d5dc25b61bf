"""The one merge: files and overrides give each node what rcl and rclpy give it."""

from __future__ import annotations

from pathlib import Path

import pytest
import rclpy
import yaml
from rclpy.node import Node

from surface_following.params import merge, settings
from surface_following.params.parameters import (
    ParameterError,
    command_line_parameters,
    declare_parameters,
    node_options,
)
from surface_following.run.bringup import default_params_file

PAPER = default_params_file()


def write(tmp_path: Path, document: dict, name: str = "extra.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    return path


def section(**parameters: object) -> dict:
    return {"ros__parameters": parameters}


def merged(files: list[Path]) -> dict[str, dict]:
    return merge.node_values(merge.merge([(merge.read_document(f), str(f)) for f in files]))


def test_a_later_file_replaces_an_earlier_files_key(tmp_path) -> None:
    later = write(tmp_path, {"/**": section(desired_force_n=30.0)})
    values = merge.resolve([PAPER, later])
    assert {v["desired_force_n"] for v in values.values()} == {30.0}


def test_a_later_files_wildcard_beats_an_earlier_section_listed_before_it(tmp_path) -> None:
    first = write(tmp_path, {"arm_sim": section(cycles=2)}, "first.yaml")
    second = write(tmp_path, {"/**": section(cycles=5)}, "second.yaml")
    assert merge.resolve([first, second])["arm_sim"]["cycles"] == 5


def test_a_node_section_listed_after_the_wildcard_keeps_winning_over_later_files(
    tmp_path,
) -> None:
    # rcl keeps one list of sections in order of first appearance: /** comes first here
    first = write(tmp_path, {"/**": section(cycles=5), "arm_sim": section(cycles=2)}, "a.yaml")
    second = write(tmp_path, {"/**": section(cycles=9)}, "b.yaml")
    values = merged([first, second])
    assert values["arm_sim"]["cycles"] == 2
    assert values["ft_sensor"]["cycles"] == 9


def test_a_leading_slash_in_a_node_section_names_the_same_node(tmp_path) -> None:
    extra = write(tmp_path, {"/arm_sim": section(zeta_mm=5.0)})
    assert merge.resolve([PAPER, extra])["arm_sim"]["zeta_mm"] == 5.0


def test_overrides_win_over_the_files_and_go_to_the_declaring_node() -> None:
    values = merge.resolve([PAPER], ["zeta_mm:=2.5", "cycles:=1", "ft_sensor.cutoff_hz:=90"])
    assert values["arm_sim"]["zeta_mm"] == 2.5
    assert {v["cycles"] for v in values.values()} == {1}
    assert values["ft_sensor"]["cutoff_hz"] == 90.0  # an int in YAML for a float parameter
    assert values["phase_supervisor"]["cycles"] == 1


def test_graph_values_hold_every_tables_keys_with_the_overrides_merged_last() -> None:
    values = merge.graph_values(PAPER, {"zeta_mm": 5.0, "cutoff_hz": 90, "mode": "direct"})
    names = {spec.name for table in settings.ALL_TABLES for spec in table}
    assert set(values) == names
    assert (values["zeta_mm"], values["cutoff_hz"], values["mode"]) == (5.0, 90.0, "direct")
    assert values["lambda_tn_nm"] == 0.6  # config/paper.yaml's, not the table's 2.0


def test_graph_values_refuse_a_file_whose_nodes_disagree_on_a_task_key(tmp_path) -> None:
    extra = write(tmp_path, {"arm_sim": section(cycles=2)})
    with pytest.raises(ParameterError, match="'cycles' differs between nodes"):
        merge.graph_values(extra)


def test_graph_values_refuse_an_unknown_override() -> None:
    with pytest.raises(ParameterError, match="no node declares parameter 'zeta'"):
        merge.graph_values(PAPER, {"zeta": 5.0})


def node_values_from_rclpy(args: list[str], with_node_options: bool) -> dict:
    """What ``arm_sim`` gets from rclpy for ``args``: through the nodes' own
    :func:`node_options` and :func:`declare_parameters`, or rcl's merge alone."""
    context = rclpy.Context()
    rclpy.init(context=context, args=args)
    try:
        options = (
            node_options("arm_sim", args)
            if with_node_options
            else {"automatically_declare_parameters_from_overrides": True}
        )
        node = Node("arm_sim", context=context, start_parameter_services=False, **options)
        if with_node_options:
            values = declare_parameters(node, settings.SHARED + settings.ARM_SIM)
        else:
            names = node.list_parameters([], 0).names
            values = {name: node.get_parameter(name).value for name in names}
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    return values


# (parameter files, -p of arm_sim's command line)
LAYERINGS = [
    ([{"arm_sim": section(cycles=2)}, {"/**": section(cycles=5)}], []),
    ([{"/**": section(cycles=5), "arm_sim": section(cycles=2)}, {"/**": section(cycles=9)}], []),
    (
        [
            {"/arm_sim": section(cycles=2)},
            {"/**": section(cycles=5)},
            {"arm_sim": section(cycles=7)},
        ],
        [],
    ),
    ([{"arm_sim": section(zeta_mm=1.0), "/arm_sim": section(zeta_mm=2.0)}], []),
    ([{"/**": section(cycles=5), "arm_sim": section(zeta_mm=1.0)}], ["zeta_mm:=3.0"]),
    (
        [{"arm_sim": section(zeta_mm=1.0), "/**": section(cycles=5)}],
        ["cycles:=4", "arm_sim:seed:=7", "ft_sensor:cutoff_hz:=90.0"],
    ),
]


@pytest.mark.parametrize(("documents", "command_line"), LAYERINGS)
def test_merged_values_are_those_the_node_declares(tmp_path, documents, command_line) -> None:
    files = [write(tmp_path, d, f"{i}.yaml") for i, d in enumerate(documents)]
    args = ["--ros-args"]
    for path in files:
        args += ["--params-file", str(path)]
    for rule in command_line:
        args += ["-p", rule]
    expected = merged(files)["arm_sim"]
    expected.update(command_line_parameters(args, "arm_sim"))  # the node's -p, last
    assert node_values_from_rclpy(args, with_node_options=True) == expected


def test_plain_rcl_files_a_command_line_override_under_the_wildcard(tmp_path) -> None:
    # why the nodes apply their own -p: with rcl alone the node's section beats it
    path = write(tmp_path, {"/**": section(rest_s=0.2), "arm_sim": section(cycles=2)})
    args = ["--ros-args", "--params-file", str(path), "-p", "cycles:=4", "-p", "rest_s:=0.3"]
    as_wildcard = write(tmp_path, {"/**": section(cycles=4, rest_s=0.3)}, "p.yaml")
    expected = merged([path, as_wildcard])["arm_sim"]
    given = node_values_from_rclpy(args, with_node_options=False)
    assert given["cycles"] == expected["cycles"] == 2
    assert given["rest_s"] == expected["rest_s"] == 0.3
