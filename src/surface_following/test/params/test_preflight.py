"""Preflight: the whole configuration is checked as the nodes check it, before any starts."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from surface_following.params import merge, preflight
from surface_following.params.parameters import ParameterError
from surface_following.run.bringup import default_params_file

PAPER = default_params_file()


def write(tmp_path: Path, document: dict | str, name: str = "extra.yaml") -> Path:
    """A parameter file holding ``document`` (a mapping, or raw YAML text)."""
    path = tmp_path / name
    text = document if isinstance(document, str) else yaml.safe_dump(document)
    path.write_text(text)
    return path


def section(**parameters: object) -> dict:
    return {"ros__parameters": parameters}


def error_of(files: list[Path], overrides: list[str] = ()) -> str:
    with pytest.raises(ParameterError) as caught:
        preflight.check(files, overrides)
    return str(caught.value)


def test_paper_configuration_passes_and_gives_every_node_its_file_values() -> None:
    preflight.check([PAPER])
    values = merge.resolve([PAPER])
    assert set(values) == {"arm_sim", "ft_sensor", "phase_supervisor", "surface_controller"}
    assert values["surface_controller"]["desired_force_n"] == 45.0
    assert values["ft_sensor"]["temperature_coefficients_per_k"][2] == 0.03


def test_zero_desired_force_names_key_value_and_range() -> None:
    message = error_of([PAPER], ["desired_force_n:=0.0"])
    assert "'desired_force_n'" in message
    assert "= 0.0 is out of range [0.1, 200.0]" in message


def test_ft_rate_below_the_servo_rate_is_inconsistent() -> None:
    message = error_of([PAPER], ["ft_rate_hz:=500.0"])
    assert "ft_rate_hz=500.0 must be an integer multiple (>= 1) of servo_rate_hz=1000.0" in message


@pytest.mark.parametrize("frame", ["/base_link", "base link", "", "robot1//base"])
def test_a_frame_id_that_is_not_a_tf2_name_is_refused(frame: str) -> None:
    message = error_of([PAPER], [f"base_frame:={frame!r}"])
    assert f"'base_frame' of node 'arm_sim' = {frame!r} does not match" in message


def test_a_prefixed_frame_id_passes_and_reaches_every_node() -> None:
    overrides = ["base_frame:=robot1/base_link", "sensor_frame:=robot1/ati_mini45"]
    preflight.check([PAPER], overrides)
    values = merge.resolve([PAPER], overrides)
    assert {v["base_frame"] for v in values.values()} == {"robot1/base_link"}
    assert {v["sensor_frame"] for v in values.values()} == {"robot1/ati_mini45"}


def test_the_sensor_frame_equal_to_the_base_frame_is_refused() -> None:
    message = error_of([PAPER], ["sensor_frame:=base_link"])
    assert "base_frame and sensor_frame are both 'base_link'" in message


def test_a_wall_out_of_reach_names_the_wall_and_the_reach() -> None:
    message = error_of([PAPER], ["wall_d_m:=1.5"])
    assert "out of reach" in message
    assert "0.05 m <= |x| <= 0.75 m" in message
    assert "wall_d_m=1.5" in message


def test_a_string_for_a_float_names_the_type_and_the_range(tmp_path) -> None:
    extra = write(tmp_path, {"phase_supervisor": section(dwell_s="fast")})
    message = error_of([PAPER, extra])
    assert str(extra) in message
    assert "'dwell_s'" in message
    assert "'fast'" in message
    assert "allowed: float in [0.0, 10.0]" in message


def test_an_unknown_key_in_a_node_section_suggests_the_close_one(tmp_path) -> None:
    extra = write(tmp_path, {"ft_sensor": section(cutof_hz=150.0)})
    message = error_of([PAPER, extra])
    assert "unknown parameter 'cutof_hz' for node 'ft_sensor'" in message
    assert "did you mean 'cutoff_hz'?" in message


def test_another_nodes_key_in_a_node_section_names_its_owner(tmp_path) -> None:
    extra = write(tmp_path, {"ft_sensor": section(zeta_mm=1.0)})
    assert "only ['arm_sim'] declare(s) it" in error_of([PAPER, extra])


def test_a_node_only_key_under_the_wildcard_is_unknown_to_every_node(tmp_path) -> None:
    # every node would receive it and the three that do not declare it would refuse it
    extra = write(tmp_path, {"/**": section(cutoff_hz=150.0)})
    message = error_of([PAPER, extra])
    assert "unknown parameter 'cutoff_hz' for every node" in message
    assert "['ft_sensor']" in message


def test_an_unknown_node_section_lists_the_allowed_sections(tmp_path) -> None:
    extra = write(tmp_path, {"arm_simulator": section(zeta_mm=1.0)})
    message = error_of([PAPER, extra])
    assert "section 'arm_simulator' names no node of the graph" in message
    assert "'surface_controller'" in message


def test_a_section_without_ros_parameters_is_refused(tmp_path) -> None:
    extra = write(tmp_path, {"arm_sim": {"zeta_mm": 1.0}})
    assert "exactly one key, 'ros__parameters'" in error_of([PAPER, extra])


def test_shared_values_the_nodes_disagree_on_are_refused() -> None:
    message = error_of([PAPER], ["arm_sim.servo_rate_hz:=500.0"])
    assert "'servo_rate_hz' differs between nodes" in message
    assert "'arm_sim': 500.0" in message


def test_plant_and_clock_inconsistencies_are_found() -> None:
    assert "servo Nyquist" in error_of([PAPER], ["velocity_filter_cutoff_hz:=900.0"])
    assert "clock_rate_hz=300.0 must divide" in error_of([PAPER], ["clock_rate_hz:=300.0"])


def test_a_watchdog_shorter_than_two_retransmissions_is_found_before_arm_sim_starts() -> None:
    message = error_of([PAPER], ["command_timeout_s:=1.5"])
    assert "node 'arm_sim': command_timeout_s=1.5 must be at least 2 x" in message


def test_the_supervisors_force_thresholds_out_of_order_are_found() -> None:
    message = error_of([PAPER], ["sustained_force_limit_n:=140.0"])
    assert "node 'phase_supervisor'" in message
    assert "hard_force_limit_n (130.0) must exceed" in message


def test_a_builtin_parameter_of_the_wrong_type_is_refused(tmp_path) -> None:
    extra = write(tmp_path, {"ft_sensor": section(use_sim_time="yes")})
    assert "'use_sim_time'" in error_of([PAPER, extra])


def test_invalid_yaml_names_the_file_and_line(tmp_path) -> None:
    extra = write(tmp_path, "/**:\n  ros__parameters:\n    cycles: [1,\n")
    message = error_of([PAPER, extra])
    assert f"parameter file {extra}: invalid YAML at line" in message


def test_a_missing_file_is_a_parameter_error(tmp_path) -> None:
    assert "cannot be read" in error_of([tmp_path / "absent.yaml"])


@pytest.mark.parametrize(
    "overrides",
    [
        ["desired_force_n:=-3.0"],
        ["ft_rate_hz:=500.0"],
        ["wall_d_m:=1.5"],
        ["mode:=bouncy"],
        ["cycles:=2.5"],
        ["nonexistent_key:=1"],
        ["ft_bias:=[1.0, 2.0]"],
    ],
)
def test_every_error_is_one_line(overrides) -> None:
    message = error_of([PAPER], overrides)
    assert message
    assert "\n" not in message
