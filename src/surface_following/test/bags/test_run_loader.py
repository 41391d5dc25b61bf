"""The run loader (`surface_following.bags.load_run`) on synthetic bags written with rosbags."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import synthetic_bag as sb
import yaml

from surface_following import bags
from surface_following.bags import (
    BagReadError,
    MissingTopicError,
    NotABagError,
    ParamsError,
    TopicTypeError,
    TruncatedBagError,
    load_run,
)
from surface_following.graph import contract, topics


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    return sb.write_bag(tmp_path_factory.mktemp("bags") / "run")


@pytest.fixture(scope="module")
def run(bag) -> bags.RunData:
    return load_run(bag)


def test_topic_table_matches_the_graph_table() -> None:
    expected = {
        topic: f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"
        for topic, (cls, _) in topics.GRAPH.items()
    }
    assert expected == bags.TOPIC_TYPES


def test_every_series_is_stamped_in_integer_nanoseconds_and_sorted(run) -> None:
    step_stamps = np.arange(sb.STEPS, dtype=np.int64) * sb.MS
    for series in (
        run.joint_states,
        run.joint_commands,
        run.tracking_error,
        run.true_contact,
        run.true_tip,
        run.desired_tip,
        run.beta_hat,
        run.normal,
        run.status,
    ):
        assert series.stamp_ns.dtype == np.int64
        np.testing.assert_array_equal(series.stamp_ns, step_stamps)
    assert run.ft_wrench.stamp_ns.size == 3 * (sb.STEPS - 1) + 1
    assert run.ft_raw.stamp_ns.size == 3 * (sb.STEPS - 1)
    assert np.all(np.diff(run.ft_raw.stamp_ns) > 0)
    np.testing.assert_array_equal(run.clock_ns, step_stamps)


def test_joint_and_controller_signals_keep_their_values(run) -> None:
    k = 412
    np.testing.assert_allclose(run.joint_states.position[k], sb.joint_position(k))
    np.testing.assert_allclose(run.joint_states.effort[k], [1.0, 0.5])
    np.testing.assert_allclose(run.joint_commands.effort[k], [2.0, 1.0])
    np.testing.assert_allclose(run.tracking_error.velocity[k], sb.tracking_velocity(k))
    np.testing.assert_allclose(run.tracking_error.effort[k], [2.5, 1.2])
    np.testing.assert_allclose(run.beta_hat.values[k], sb.beta_hat(k))
    assert run.normal.force_n[k] == 40.0
    assert not run.normal.saturated.any()
    assert run.ft_raw.frame_id == "ft_sensor_link"
    assert run.temperature is not None
    assert run.temperature.stamp_ns.size == 11


def test_status_is_decoded_per_step(run) -> None:
    assert run.status.phase[299] == "FREE"
    assert run.status.phase[300] == "TRANSITION"
    assert run.status.phase[799] == "CONSTRAINED"
    assert run.status.phase[800] == "FREE"
    assert run.status.impact_stamp_ns[299] == -1
    assert run.status.impact_stamp_ns[300] == 298 * sb.MS
    assert run.status.wall_shift_m[500] == -0.002
    assert run.status.reason[0] == "synthetic"
    assert run.phase_messages is not None
    assert run.phase_messages.phase.tolist() == ["FREE", "TRANSITION", "CONSTRAINED", "FREE"]
    np.testing.assert_allclose(run.wall_estimate.alpha_rad, sb.ALPHA)
    assert run.wall_estimate.d_m[-1] == pytest.approx(0.55 - 0.002 / math.cos(sb.ALPHA))


def test_ground_truth_is_derived_along_the_tilted_true_wall(run) -> None:
    assert run.true_wall_d_m == pytest.approx(sb.TRUE_D)
    np.testing.assert_allclose(run.wall_normal, sb.NORMAL)
    expected_force = np.array([sb.true_force(k) for k in range(sb.STEPS)])
    np.testing.assert_allclose(run.true_normal_force_n, expected_force, atol=1e-12)
    np.testing.assert_array_equal(run.in_contact, expected_force > 0.0)
    expected_depth = np.array([sb.penetration(k) for k in range(sb.STEPS)])
    np.testing.assert_allclose(run.penetration_m, expected_depth, atol=1e-12)
    expected_measured = [sb.measured_force(int(s)) for s in run.ft_wrench.stamp_ns]
    np.testing.assert_allclose(run.measured_normal_force_n, expected_measured, atol=1e-12)


def test_parameters_come_from_custom_data(run) -> None:
    assert run.params_source == "custom_data"
    assert run.zeta_mm == 2.0
    assert run.mode == "transition"
    assert run.desired_force_n == 45.0
    assert run.cycles == 1
    assert run.servo_period_ns == sb.MS
    assert not run.truncated


def test_arrays_and_parameters_are_read_only(run) -> None:
    with pytest.raises(ValueError, match="read-only"):
        run.joint_states.position[0, 0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        run.true_normal_force_n[0] = 1.0
    with pytest.raises(TypeError):
        run.params["zeta_mm"] = 3.0  # type: ignore[index]


@pytest.mark.parametrize("mode", ["custom_yaml", "sidecar_flat", "sidecar_ros"])
def test_parameters_are_read_from_yaml_custom_data_or_a_sidecar(tmp_path, mode) -> None:
    loaded = load_run(sb.write_bag(tmp_path / "run", params_mode=mode))
    assert loaded.zeta_mm == 2.0
    assert list(loaded.params["gamma"]) == [50.0, 40.0, 30.0]
    assert loaded.params_source == ("custom_data" if mode == "custom_yaml" else "params.yaml")


def test_custom_data_wins_over_the_sidecar(tmp_path) -> None:
    loaded = load_run(sb.write_bag(tmp_path / "run", params_mode="both"))
    assert loaded.zeta_mm == 2.0


def test_a_bag_without_parameters_is_refused(tmp_path) -> None:
    with pytest.raises(ParamsError, match="no run parameters"):
        load_run(sb.write_bag(tmp_path / "run", params_mode="none"))


def test_parameters_without_zeta_are_refused_naming_the_key(tmp_path) -> None:
    params = {k: v for k, v in sb.PARAMS.items() if k != "zeta_mm"}
    with pytest.raises(ParamsError, match="zeta_mm"):
        load_run(sb.write_bag(tmp_path / "run", params=params))


def test_a_malformed_sidecar_is_refused(tmp_path) -> None:
    bag = sb.write_bag(tmp_path / "run", params_mode="none")
    (bag / "params.yaml").write_text("- just\n- a list\n")
    with pytest.raises(ParamsError, match="mapping"):
        load_run(bag)


def test_joint_names_in_another_order_are_reordered(tmp_path) -> None:
    loaded = load_run(sb.write_bag(tmp_path / "run", joint_names=("joint2", "joint1")))
    np.testing.assert_allclose(loaded.joint_states.position[7], sb.joint_position(7))


def test_messages_of_changing_layout_decode_to_the_same_arrays(tmp_path, run) -> None:
    varied = load_run(sb.write_bag(tmp_path / "run", vary_frames=True))
    for name in ("position", "velocity", "effort"):
        np.testing.assert_array_equal(
            getattr(varied.joint_states, name), getattr(run.joint_states, name)
        )
    np.testing.assert_array_equal(varied.joint_states.stamp_ns, run.joint_states.stamp_ns)
    np.testing.assert_array_equal(varied.true_contact.force, run.true_contact.force)
    np.testing.assert_array_equal(varied.true_contact.stamp_ns, run.true_contact.stamp_ns)


def test_a_missing_topic_is_named(tmp_path) -> None:
    bag = sb.write_bag(tmp_path / "run", omit=[contract.TRUE_CONTACT])
    with pytest.raises(MissingTopicError, match="/arm_sim/contact_wrench"):
        load_run(bag)


def test_a_topic_with_another_type_is_named(tmp_path) -> None:
    bag = sb.write_bag(
        tmp_path / "run", retype={contract.TRUE_CONTACT: "geometry_msgs/msg/PointStamped"}
    )
    with pytest.raises(
        TopicTypeError, match="contact_wrench has type geometry_msgs/msg/PointStamped"
    ):
        load_run(bag)


def test_optional_topics_may_be_missing(tmp_path) -> None:
    bag = sb.write_bag(
        tmp_path / "run", omit=[contract.CLOCK, contract.PHASE, contract.FT_TEMPERATURE]
    )
    loaded = load_run(bag)
    assert loaded.clock_ns is None
    assert loaded.phase_messages is None
    assert loaded.temperature is None


def parameter_event(stamp_ns: int, node: str, name: str, value: float):
    """A ``/parameter_events`` message: ``node`` changed the double ``name`` to ``value``."""
    types = sb.TS.types
    double = types["rcl_interfaces/msg/ParameterValue"](
        type=3,  # PARAMETER_DOUBLE
        bool_value=False,
        integer_value=0,
        double_value=value,
        string_value="",
        byte_array_value=np.zeros(0, dtype=np.uint8),
        bool_array_value=np.zeros(0, dtype=bool),
        integer_array_value=np.zeros(0, dtype=np.int64),
        double_array_value=np.zeros(0),
        string_array_value=[],
    )
    return types["rcl_interfaces/msg/ParameterEvent"](
        stamp=types["builtin_interfaces/msg/Time"](
            sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9
        ),
        node=node,
        new_parameters=[],
        changed_parameters=[types["rcl_interfaces/msg/Parameter"](name=name, value=double)],
        deleted_parameters=[],
    )


def test_a_topic_the_loader_does_not_know_is_ignored(tmp_path, run) -> None:
    event = parameter_event(400 * sb.MS, "/surface_controller", "beta_f", 0.02)
    extra = {"/parameter_events": ("rcl_interfaces/msg/ParameterEvent", [(400 * sb.MS, event)])}
    with_events = load_run(sb.write_bag(tmp_path / "run", extra=extra))
    with bags.open_bag(tmp_path / "run") as bag:
        assert bag.topics["/parameter_events"].msgtype == "rcl_interfaces/msg/ParameterEvent"
    np.testing.assert_array_equal(with_events.joint_states.position, run.joint_states.position)
    np.testing.assert_array_equal(with_events.normal.force_n, run.normal.force_n)
    assert with_events.params == run.params


def test_a_repeated_lockstep_message_is_read_once(tmp_path) -> None:
    once = load_run(sb.write_bag(tmp_path / "once"))
    repeated = load_run(sb.write_bag(tmp_path / "repeated", duplicate=contract.TRUE_TIP))
    np.testing.assert_array_equal(repeated.penetration_m, once.penetration_m)


def test_two_runs_in_one_bag_are_refused(tmp_path) -> None:
    refused = r"1001 repeated stamps of 2002, .*\(two runs in one bag\?\)"
    with pytest.raises(BagReadError, match=refused):
        load_run(sb.write_bag(tmp_path / "run", run_twice=contract.TRUE_TIP))


def test_paths_that_are_not_bags_are_refused(tmp_path) -> None:
    with pytest.raises(NotABagError, match="no such file"):
        load_run(tmp_path / "absent")
    (tmp_path / "file.txt").write_text("hello")
    with pytest.raises(NotABagError, match="not a directory"):
        load_run(tmp_path / "file.txt")
    (tmp_path / "empty").mkdir()
    with pytest.raises(NotABagError, match="not a rosbag2 bag"):
        load_run(tmp_path / "empty")
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "metadata.yaml").write_text("name: something else\n")
    with pytest.raises(NotABagError, match="rosbag2_bagfile_information"):
        load_run(tmp_path / "other")


def test_an_unreadable_storage_file_is_a_read_error(tmp_path, bag) -> None:
    copy = tmp_path / "run"
    shutil.copytree(bag, copy)
    sb.mcap_file(copy).write_bytes(b"this is not an mcap file" + bags.MCAP_MAGIC)
    with pytest.raises(BagReadError, match="is not an MCAP file"):
        load_run(copy)


def test_a_cut_mcap_file_is_refused_as_truncated(tmp_path, bag) -> None:
    copy = tmp_path / "run"
    shutil.copytree(bag, copy)
    sb.cut(copy, 0.7)
    with pytest.raises(TruncatedBagError, match="without its footer"):
        load_run(copy)


def test_a_cut_mcap_file_loads_its_complete_prefix_when_accepted(tmp_path, bag, run) -> None:
    copy = tmp_path / "run"
    shutil.copytree(bag, copy)
    sb.cut(copy, 0.7)
    partial = load_run(copy, accept_truncated=True)
    assert partial.truncated
    n = partial.joint_states.stamp_ns.size
    assert 0 < n < run.joint_states.stamp_ns.size
    np.testing.assert_array_equal(partial.joint_states.stamp_ns, run.joint_states.stamp_ns[:n])
    np.testing.assert_array_equal(partial.joint_states.position, run.joint_states.position[:n])


def test_a_bag_without_metadata_is_truncated_and_loads_with_the_sidecar(tmp_path) -> None:
    bag = sb.write_bag(tmp_path / "run", params_mode="sidecar_flat")
    (bag / "metadata.yaml").unlink()
    with pytest.raises(TruncatedBagError, match=r"metadata\.yaml is missing"):
        load_run(bag)
    loaded = load_run(bag, accept_truncated=True)
    assert loaded.truncated
    assert loaded.params_source == "params.yaml"
    assert loaded.joint_states.stamp_ns.size == sb.STEPS


def test_a_killed_recording_carries_its_parameters_in_the_mcap_file(tmp_path, bag) -> None:
    """No metadata.yaml, no sidecar: the custom_data the writer put into the MCAP file."""
    killed = tmp_path / "killed"
    writer = bags.BagWriter(killed, custom_data={bags.PARAMS_KEY: json.dumps(sb.PARAMS)}).open()
    with bags.open_bag(bag) as source:
        ids = {
            name: writer.add_topic(bags.TopicSpec(name, topic.msgtype))
            for name, topic in source.topics.items()
        }
        writer.write_many((ids[m.topic], m.stamp_ns, m.data) for m in source.messages())
    writer.flush()
    writer.abort()
    assert not (killed / "metadata.yaml").exists()
    loaded = load_run(killed, accept_truncated=True)
    assert loaded.truncated
    assert loaded.params_source == "custom_data"
    assert loaded.zeta_mm == sb.PARAMS["zeta_mm"]
    assert loaded.joint_states.stamp_ns.size == sb.STEPS


def test_metadata_counting_more_messages_than_the_file_holds_is_truncated(tmp_path, bag) -> None:
    copy = tmp_path / "run"
    shutil.copytree(bag, copy)
    path = copy / "metadata.yaml"
    document = yaml.safe_load(path.read_text())
    for entry in document["rosbag2_bagfile_information"]["topics_with_message_count"]:
        if entry["topic_metadata"]["name"] == contract.TRUE_TIP:
            entry["message_count"] += 5
    path.write_text(yaml.safe_dump(document))
    with pytest.raises(TruncatedBagError, match="/arm_sim/tip 1001/1006"):
        load_run(copy)


def test_a_run_that_stops_before_the_trajectory_ends_is_truncated(tmp_path) -> None:
    bag = sb.write_bag(tmp_path / "run", steps=700)
    with pytest.raises(
        TruncatedBagError, match=r"joint_states stops at 0\.699 s, the trajectory ends at 0\.800 s"
    ):
        load_run(bag)
    loaded = load_run(bag, accept_truncated=True)
    assert loaded.truncated
    assert "0.699" in loaded.truncated_reason


def test_a_run_missing_only_part_of_the_tail_after_the_trajectory_is_complete(tmp_path) -> None:
    loaded = load_run(sb.write_bag(tmp_path / "run", steps=900))
    assert not loaded.truncated


def test_a_gap_in_a_servo_rate_topic_makes_the_recording_incomplete(tmp_path) -> None:
    bag = sb.write_bag(tmp_path / "run", drop={contract.TRUE_CONTACT: range(400, 410)})
    with pytest.raises(
        TruncatedBagError, match=r"contact_wrench lost 10 message\(s\), the first after 0\.399 s"
    ):
        load_run(bag)
    loaded = load_run(bag, accept_truncated=True)
    assert loaded.true_contact.stamp_ns.size == sb.STEPS - 10


def test_a_recording_that_starts_late_is_incomplete(tmp_path) -> None:
    bag = sb.write_bag(tmp_path / "run", drop={contract.SUPERVISOR_STATUS: range(5)})
    with pytest.raises(TruncatedBagError, match=r"status starts at 0\.005 s, not 0"):
        load_run(bag)


def test_a_gap_in_the_raw_ft_samples_makes_the_recording_incomplete(tmp_path) -> None:
    bag = sb.write_bag(tmp_path / "run", drop={contract.FT_RAW: range(30, 36)})
    with pytest.raises(TruncatedBagError, match=r"/ft_sensor/raw lost 6 sample\(s\)"):
        load_run(bag)


def test_params_text_may_be_a_ros_parameter_file() -> None:
    text = yaml.safe_dump(
        {
            "/**": {"ros__parameters": {"mode": "direct", "zeta_mm": 1.0}},
            "arm_sim": {"ros__parameters": {"zeta_mm": 5.0}},
        }
    )
    assert bags.parse_params_text(text, "test") == {"mode": "direct", "zeta_mm": 5.0}
