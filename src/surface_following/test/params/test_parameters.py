"""Parameter tables: declared with descriptors; unknown, mistyped or out-of-range stop."""

from __future__ import annotations

import pytest
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter

from surface_following.params import settings
from surface_following.params.parameters import (
    ParameterError,
    ParameterSpec,
    command_line_parameters,
    declare_parameters,
    node_options,
)

SPECS = (
    ParameterSpec("zeta_mm", 0.0, "Uncertainty [mm].", -50.0, 50.0),
    ParameterSpec("cycles", 3, "Cycles.", 1, 100),
    ParameterSpec("mode", "transition", "Mode.", choices=("transition", "direct")),
    ParameterSpec("gains", [1.0, 2.0], "Gains.", 0.0, 10.0),
    ParameterSpec("enabled", True, "Flag."),
)


@pytest.fixture
def context():
    context = rclpy.Context()
    rclpy.init(context=context, args=[])
    yield context
    rclpy.try_shutdown(context=context)


def make_node(context, argv: tuple[str, ...] = (), **overrides) -> Node:
    """arm_sim with ``overrides`` as if from its parameter file, and its command line."""
    options = node_options("arm_sim", ["arm_sim", *argv])
    parameters = [Parameter(name, value=value) for name, value in overrides.items()]
    options["parameter_overrides"] = [*parameters, *options["parameter_overrides"]]
    return Node("arm_sim", context=context, **options)


def test_defaults_are_declared_with_description_and_range(context) -> None:
    node = make_node(context)
    values = declare_parameters(node, SPECS)
    assert values == {
        "zeta_mm": 0.0,
        "cycles": 3,
        "mode": "transition",
        "gains": [1.0, 2.0],
        "enabled": True,
    }
    descriptor = node.describe_parameter("zeta_mm")
    assert descriptor.description == "Uncertainty [mm]."
    assert descriptor.floating_point_range[0].from_value == -50.0
    assert descriptor.read_only
    node.destroy_node()


def test_an_integer_for_a_float_parameter_means_that_float(context) -> None:
    node = make_node(context, zeta_mm=5)
    assert declare_parameters(node, SPECS)["zeta_mm"] == 5.0
    assert node.get_parameter("zeta_mm").value == 5.0
    node.destroy_node()


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"zeta_mm": 80.0}, r"parameter 'zeta_mm' of node 'arm_sim' = 80.0 is out of range"),
        ({"cycles": 0}, r"parameter 'cycles' of node 'arm_sim' = 0 is out of range \[1, 100\]"),
        ({"mode": "bounce"}, r"'mode' of node 'arm_sim' = 'bounce' is not one of"),
        ({"zeta_mm": "five"}, r"'zeta_mm' of node 'arm_sim' must be of type float, got 'five'"),
        ({"gains": [1.0]}, r"'gains' of node 'arm_sim' must have 2 elements"),
        ({"gains": [1.0, 11.0]}, r"'gains' of node 'arm_sim' = \[1.0, 11.0\] is out of range"),
        ({"enabled": 1}, r"'enabled' of node 'arm_sim' must be of type bool"),
        ({"zeta": 5.0}, r"unknown parameter\(s\) \['zeta'\] for node 'arm_sim'"),
    ],
)
def test_bad_values_stop_the_node_naming_the_key(context, overrides: dict, message: str) -> None:
    node = make_node(context, **overrides)
    with pytest.raises(ParameterError, match=message):
        declare_parameters(node, SPECS)
    node.destroy_node()


def test_every_node_table_has_unique_names_and_documented_units() -> None:
    for name, table in settings.NODE_TABLES.items():
        names = [spec.name for spec in settings.SHARED + table]
        assert len(names) == len(set(names)), name
        for spec in table:
            assert spec.description.endswith("."), spec.name
            spec.check(name, spec.default)  # every default is within its own range


def test_command_line_pairs_after_ros_args_for_this_node_are_read_as_yaml() -> None:
    argv = [
        "exe",
        "-p",
        "ignored:=1",
        "--ros-args",
        "-p",
        "zeta_mm:=2.5",
        "--param",
        "mode:=direct",
        "-p",
        "arm_sim:cycles:=2",
        "-p",
        "ft_sensor:cutoff_hz:=90.0",
        "-p",
        "contact_stiffness_n_per_m:=1e6",
    ]
    assert command_line_parameters(argv, "arm_sim") == {
        "zeta_mm": 2.5,
        "mode": "direct",
        "cycles": 2,
        "contact_stiffness_n_per_m": 1e6,
    }


def test_command_line_override_beats_the_node_section_of_the_file(context) -> None:
    node = make_node(context, ("--ros-args", "-p", "zeta_mm:=5.0"), zeta_mm=0.0)
    values = declare_parameters(node, SPECS)
    assert values["zeta_mm"] == 5.0
    assert node.get_parameter("zeta_mm").value == 5.0
    node.destroy_node()


def test_an_unknown_key_on_the_command_line_stops_the_node(context) -> None:
    node = make_node(context, ("--ros-args", "-p", "zeta:=5.0"))
    with pytest.raises(ParameterError, match=r"unknown parameter\(s\) \['zeta'\]"):
        declare_parameters(node, SPECS)
    node.destroy_node()


def test_declared_parameters_are_read_only_and_typed_as_their_spec(context) -> None:
    node = make_node(context, cycles=5, gains=[1, 2])
    declare_parameters(node, SPECS)
    assert node.describe_parameter("cycles").read_only
    assert node.get_parameter("gains").value == [1.0, 2.0]
    assert node.get_parameter("gains").type_ == Parameter.Type.DOUBLE_ARRAY
    node.destroy_node()


def test_a_live_spec_is_declared_writable_and_says_so_in_its_description(context) -> None:
    live = ParameterSpec("gain", 2.0, "Gain [1/s].", 0.0, 10.0, live=True)
    node = make_node(context)
    declare_parameters(node, (*SPECS, live))
    descriptor = node.describe_parameter("gain")
    assert not descriptor.read_only
    assert descriptor.description == "Gain [1/s]. Live: ros2 param set applies it in free motion."
    assert node.describe_parameter("zeta_mm").read_only  # a spec is not live by default
    node.destroy_node()
