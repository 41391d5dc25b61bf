"""A bag alone carries its run: a real recording (`record` beside a graph run, as
`experiment` records it, with the run's ``params.yaml``) loads as a run once the
``params.yaml`` beside it is deleted and the bag is moved elsewhere, its parameters taken
from the bag's custom_data; and nothing the bag says about itself (metadata.yaml, the
custom_data, the MCAP metadata) names a path of the recording machine. The messages are
data as published and are not searched (``/rosout`` may quote a path).
"""

from __future__ import annotations

import re
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from recording import SHORT_RUN, RecordedRun, record_graph, run_values

import surface_following
from surface_following import bags

ABSOLUTE_PATH = re.compile(r"/[\w.+-]+(?:/[\w.+-]+)*")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[RecordedRun, Path]:
    """One short graph run recorded with ``--params-file <elsewhere>/params.yaml``; returns
    the run and the parameter file it was given."""
    root = tmp_path_factory.mktemp("bag_alone")
    params = root / "inputs" / bags.RUN_PARAMS_FILE
    params.parent.mkdir()
    params.write_text(yaml.safe_dump(run_values(SHORT_RUN), sort_keys=True))
    bag = root / "recordings" / "short_run"
    bag.parent.mkdir()
    run = record_graph(bag, SHORT_RUN, ["--params-file", str(params)])
    assert run.bringup_returncode == 0, run.bringup_output
    assert run.recorder_returncode == 0, run.recorder_log
    return run, params


@pytest.fixture(scope="module")
def moved(recorded: tuple[RecordedRun, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The recorded bag copied to another directory without its ``params.yaml``."""
    run, _ = recorded
    assert (run.bag / bags.RUN_PARAMS_FILE).is_file()  # the recorder copied it beside the bag
    copy = tmp_path_factory.mktemp("elsewhere") / run.bag.name
    shutil.copytree(run.bag, copy)
    (copy / bags.RUN_PARAMS_FILE).unlink()
    return copy


def test_the_bag_without_its_params_yaml_loads_its_run_parameters(
    recorded: tuple[RecordedRun, Path], moved: Path
) -> None:
    run, params = recorded
    assert not (moved / bags.RUN_PARAMS_FILE).exists()
    loaded = bags.load_run(moved)
    assert loaded.params_source == "custom_data"
    assert dict(loaded.params) == yaml.safe_load(params.read_text())
    assert loaded.mode == "transition"
    assert loaded.cycles == 1
    assert not loaded.truncated
    steps = np.unique(loaded.joint_states.stamp_ns).size
    assert steps == run.steps


def test_the_bag_alone_gives_the_run_it_gives_with_its_params_yaml(
    recorded: tuple[RecordedRun, Path], moved: Path
) -> None:
    run, _ = recorded
    beside = bags.load_run(run.bag)
    alone = bags.load_run(moved)
    assert dict(alone.params) == dict(beside.params)
    np.testing.assert_array_equal(alone.penetration_m, beside.penetration_m)
    np.testing.assert_array_equal(alone.measured_normal_force_n, beside.measured_normal_force_n)


def test_the_recording_stores_names_not_paths_in_custom_data(moved: Path) -> None:
    custom = bags.inspect(moved).custom_data
    assert custom[bags.RECORD_COMMAND_KEY] == (
        f"record --all -o {moved.name} --params-file {bags.RUN_PARAMS_FILE}"
    )
    assert custom[bags.PARAMS_FILES_KEY] == bags.RUN_PARAMS_FILE


def machine_paths(recorded: tuple[RecordedRun, Path]) -> list[str]:
    """Directories of the recording machine a careless recorder would leak into a bag."""
    run, params = recorded
    candidates = {
        run.bag.parent,
        params.parent,
        Path.home(),
        Path.cwd(),
        Path(sys.prefix),
        Path(surface_following.__file__).resolve().parent,
    }
    return sorted(str(path) for path in candidates if len(path.parts) > 1)


def bag_descriptions(bag: Path) -> dict[str, str]:
    """Every text the bag holds about itself (not its messages): metadata.yaml, and the
    MCAP file's metadata records, channel metadata and schema names."""
    texts = {bags.METADATA_FILE: (bag / bags.METADATA_FILE).read_text()}
    (mcap_file,) = bag.glob("*.mcap")
    with mcap_file.open("rb") as stream:
        reader = make_reader(stream)
        for record in reader.iter_metadata():
            texts[f"MCAP metadata {record.name}"] = repr(record.metadata)
        summary = reader.get_summary()
    for channel in summary.channels.values():
        texts[f"MCAP channel {channel.topic}"] = repr(channel.metadata)
    return texts


def test_no_description_of_the_bag_holds_a_path_of_the_recording_machine(
    recorded: tuple[RecordedRun, Path],
) -> None:
    run, _ = recorded
    paths = machine_paths(recorded)
    assert str(run.bag.parent) in paths
    for name, text in bag_descriptions(run.bag).items():
        leaked = [path for path in paths if path in text]
        assert not leaked, f"{name} holds {leaked}"


def test_no_custom_data_value_names_an_existing_absolute_path(moved: Path) -> None:
    for key, value in bags.inspect(moved).custom_data.items():
        existing = [p for p in ABSOLUTE_PATH.findall(value) if Path(p).exists()]
        assert not existing, f"custom_data {key} names {existing}"
