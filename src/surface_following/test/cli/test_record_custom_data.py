"""What `record` stores in a bag's custom_data: names, never the recording machine's paths,
and the run's parameter file under the key the run loader reads."""

from __future__ import annotations

from pathlib import Path

import pytest

from surface_following import bags
from surface_following.cli.record import parse_args, portable_command, run_custom_data


@pytest.fixture
def params_file(tmp_path: Path) -> Path:
    path = tmp_path / "inputs" / bags.RUN_PARAMS_FILE
    path.parent.mkdir()
    path.write_text("zeta_mm: 2.5\nmode: transition\n")
    return path


def test_the_command_line_keeps_the_bag_and_parameter_file_names_only(
    tmp_path: Path, params_file: Path
) -> None:
    output = tmp_path / "bags" / "run_1"
    argv = ["--all", "-o", str(output), "--params-file", str(params_file), "/joint_states"]
    options = parse_args(argv)
    assert portable_command(argv, options) == [
        "--all",
        "-o",
        "run_1",
        "--params-file",
        "params.yaml",
        "/joint_states",
    ]


def test_options_written_with_equals_signs_are_reduced_too(
    tmp_path: Path, params_file: Path
) -> None:
    output = tmp_path / "run_2"
    argv = ["-a", f"--output={output}", f"--params-file={params_file}", f"-o{output}"]
    options = parse_args(argv[:3])
    assert portable_command(argv, options) == [
        "-a",
        "--output=run_2",
        "--params-file=params.yaml",
        "-orun_2",
    ]


def test_another_absolute_path_of_this_machine_is_reduced_to_its_name(
    tmp_path: Path, params_file: Path
) -> None:
    ros_params = tmp_path / "recorder.yaml"
    ros_params.write_text("record: {}\n")
    argv = ["-e", "^/ft_sensor/", "--ros-args", "--params-file", str(ros_params)]
    options = parse_args(argv[:2])
    assert portable_command(argv, options) == [
        "-e",
        "^/ft_sensor/",
        "--ros-args",
        "--params-file",
        "recorder.yaml",
    ]


def test_custom_data_holds_the_run_parameters_under_the_loaders_key(
    tmp_path: Path, params_file: Path
) -> None:
    argv = ["--all", "-o", str(tmp_path / "run"), "--params-file", str(params_file)]
    data = run_custom_data(parse_args(argv), argv, sim_time=False)
    assert data[bags.PARAMS_KEY] == params_file.read_text()
    assert data[bags.PARAMS_FILES_KEY] == "params.yaml"
    assert data[bags.RECORD_COMMAND_KEY] == "record --all -o run --params-file params.yaml"
    assert all(str(tmp_path) not in value for value in data.values())
