"""``key:=value`` overrides: typed as rcl types them, placed in the declaring node's section."""

from __future__ import annotations

import pytest

from surface_following.params.overrides import overrides_yaml, parse_override
from surface_following.params.parameters import ParameterError, ros_yaml


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("k:=1e6", 1e6),
        ("k:=2.5e-3", 2.5e-3),
        ("k:=-1E+2", -100.0),
        ("k:=.5e1", 5.0),
        ("k:=1.0e+6", 1e6),
        ("k:=1.5", 1.5),
    ],
)
def test_an_exponent_is_a_float_as_ros2_param_reads_it(text: str, expected: float) -> None:
    key, value = parse_override(text)
    assert key == "k"
    assert type(value) is float
    assert value == expected


def test_other_values_keep_their_yaml_type() -> None:
    assert parse_override("k:=5") == ("k", 5)
    assert parse_override("k:=true") == ("k", True)
    assert parse_override("k:=direct") == ("k", "direct")
    assert parse_override("k:='1e6'") == ("k", "1e6")  # quoted: a string, as in rcl
    assert parse_override("k:=[1e3, 2]") == ("k", [1000.0, 2])
    assert parse_override(" node.k := 1e6") == ("node.k", 1e6)


def test_a_parameter_file_reads_exponents_as_floats_too() -> None:
    document = ros_yaml("arm_sim:\n  ros__parameters:\n    contact_stiffness_n_per_m: 5.8e5\n")
    assert document["arm_sim"]["ros__parameters"]["contact_stiffness_n_per_m"] == 580000.0


def test_an_override_without_the_ros_separator_is_refused() -> None:
    with pytest.raises(ParameterError, match="must be written key:=value"):
        parse_override("zeta_mm=5")


def test_each_override_goes_to_the_sections_that_declare_it() -> None:
    document = overrides_yaml(
        ["cycles:=1", "zeta_mm:=2.5", "ft_sensor.cutoff_hz:=90", "arm_sim.cycles:=2"]
    )
    assert document == {
        "/**": {"ros__parameters": {"cycles": 1}},
        "arm_sim": {"ros__parameters": {"zeta_mm": 2.5, "cycles": 2}},
        "ft_sensor": {"ros__parameters": {"cutoff_hz": 90}},
    }


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("zeta:=5.0", "override 'zeta:=5.0': no node declares parameter 'zeta'"),
        ("ft_sensor.zeta_mm:=5.0", "no node declares parameter 'zeta_mm'"),
        ("arm_simulator.zeta_mm:=5.0", "no node named 'arm_simulator'"),
    ],
)
def test_an_override_no_node_declares_is_refused(text: str, message: str) -> None:
    with pytest.raises(ParameterError, match=message):
        overrides_yaml([text])
