"""The Foxglove and PlotJuggler layouts of ``layouts/`` name real topics and fields.

Every topic a layout references must be a row of the graph's contract that a run's bag
always holds, and every field path must exist in that topic's ROS message class (walked
through ``get_fields_and_field_types()``), so a renamed topic, field or status key fails
here rather than as an empty panel. Key/value filters and PlotJuggler's series of a
``DiagnosticArray`` are also checked on a status message built by ``graph/conversions.py``.
"""

from __future__ import annotations

import importlib
import json
import re
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml
from ament_index_python.packages import get_package_share_directory

from surface_following.graph import contract
from surface_following.graph.conversions import STATUS_NAME, supervisor_status
from surface_following_core.phase import Phase
from surface_following_core.task import SupervisorOutput

PACKAGE = Path(__file__).resolve().parents[1]
LAYOUTS = PACKAGE / "layouts"
FOXGLOVE = LAYOUTS / "paper.foxglove.json"
PLOTJUGGLER = LAYOUTS / "paper.plotjuggler.xml"
PAPER_PARAMETERS = PACKAGE / "config" / "paper.yaml"

NUMERIC = {
    "boolean",
    "octet",
    "uint8",
    "int8",
    "uint16",
    "int16",
    "uint32",
    "int32",
    "uint64",
    "int64",
    "float",
    "double",
}
PRIMITIVE = NUMERIC | {"string"}
SEQUENCE = re.compile(r"sequence<([^,>]+)(?:,\s*\d+)?>$")
# One segment of a Foxglove message path: field, optional [index] or [:], optional filter.
FOXGLOVE_SEGMENT = re.compile(
    r'(?P<field>\w+)(?:\[(?P<index>\d+|:)\])?(?:\{(?P<key>\w+)=="(?P<value>[^"]*)"\})?$'
)
# The topics whose panels make the paper's figures: a layout without one of them lacks a figure.
PAPER_TOPICS = {
    contract.TRUE_TIP,
    contract.DESIRED_TIP,
    contract.NORMAL,
    contract.TRUE_CONTACT,
    contract.SUPERVISOR_STATUS,
}


def message_class(type_name: str) -> type:
    """The rosidl class of ``pkg/msg/Name`` or ``pkg/Name``."""
    package, *_, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


def walk_fields(type_name: str, segments: list[tuple[str, bool]]) -> str:
    """Follow ``(field, indexed)`` segments from a message type; return the leaf's type.

    ``indexed`` says the path takes an element (index, slice or filter) of the field,
    which must then be a sequence.
    """
    current = type_name
    walked = type_name
    for field, indexed in segments:
        if current in PRIMITIVE:
            raise AssertionError(f"{walked} is a {current}: it has no field {field!r}")
        fields = message_class(current).get_fields_and_field_types()
        if field not in fields:
            raise AssertionError(f"{walked} has no field {field!r}; it has {sorted(fields)}")
        current = fields[field]
        sequence = SEQUENCE.match(current)
        if indexed:
            if sequence is None:
                raise AssertionError(f"{walked}.{field} is a {current}, not a sequence")
            current = sequence.group(1)
        elif sequence is not None:
            raise AssertionError(f"{walked}.{field} is a sequence: the path must pick one")
        walked = f"{walked}.{field}"
    return current


def split_topic(name: str, separator: str) -> tuple[contract.Topic, str]:
    """The contract topic that ``name`` starts with (longest match) and the rest after it."""
    for topic in sorted(contract.TOPICS, key=lambda t: len(t.name), reverse=True):
        if name.startswith(topic.name + separator):
            return topic, name[len(topic.name) + len(separator) :]
    raise AssertionError(f"{name!r} names no topic of graph/contract.py")


def example_status() -> Any:
    """A supervisor status as the node publishes it (every key present, impact set)."""
    output = SupervisorOutput(
        stamp_ns=2_000_000,
        phase=Phase.CONSTRAINED,
        reason="contact",
        changed=False,
        wall_shift_m=-0.005,
        impact_stamp_ns=1_500_000,
        normal_force_n=44.5,
        normal_velocity_mps=0.001,
        force_limit_events=0,
        unplanned_contacts=0,
        segment="AB",
    )
    return supervisor_status(output)


def paper_parameter(name: str) -> float:
    """A shared (``/**``) parameter of ``config/paper.yaml``."""
    parameters = yaml.safe_load(PAPER_PARAMETERS.read_text())["/**"]["ros__parameters"]
    return float(parameters[name])


# ---- Foxglove ---------------------------------------------------------------------------


def foxglove_layout() -> dict[str, Any]:
    return json.loads(FOXGLOVE.read_text(encoding="utf-8"))


def foxglove_paths(layout: dict[str, Any]) -> Iterator[tuple[str, str, str]]:
    """``(panel id, role, message path)`` of every series, x axis and state path."""
    for panel_id, config in layout["configById"].items():
        for path in config.get("paths", []):
            yield panel_id, "series", path["value"]
        if config.get("xAxisVal") in ("custom", "currentCustom"):
            yield panel_id, "x axis", config["xAxisPath"]["value"]


def is_reference_line(value: str) -> bool:
    """Foxglove draws a plot path that parses as a number as a horizontal line."""
    try:
        float(value)
    except ValueError:
        return False
    return True


def foxglove_leaf(path: str) -> tuple[contract.Topic, str, list[re.Match[str]]]:
    """Resolve a Foxglove message path: its topic, the leaf's ROS type, its segments."""
    topic, rest = split_topic(path, ".")
    matches = []
    for segment in rest.split("."):
        match = FOXGLOVE_SEGMENT.match(segment)
        assert match is not None, f"{path}: cannot read the segment {segment!r}"
        matches.append(match)
    segments = [(m["field"], m["index"] is not None or m["key"] is not None) for m in matches]
    return topic, walk_fields(topic.type_name, segments), matches


def resolve_on_message(message: Any, matches: list[re.Match[str]]) -> list[Any]:
    """The values a Foxglove path picks from a message instance."""
    values = [message]
    for match in matches:
        picked = []
        for value in values:
            field = getattr(value, match["field"])
            if match["index"] is None and match["key"] is None:
                picked.append(field)
                continue
            items = list(field) if match["index"] in (None, ":") else [field[int(match["index"])]]
            if match["key"] is not None:
                items = [item for item in items if getattr(item, match["key"]) == match["value"]]
            picked.extend(items)
        values = picked
    return values


def test_foxglove_layout_has_the_sections_of_a_layout_file() -> None:
    layout = foxglove_layout()
    assert set(layout) >= {
        "configById",
        "layout",
        "globalVariables",
        "userNodes",
        "playbackConfig",
    }

    def leaves(node: Any) -> list[str]:
        if isinstance(node, str):
            return [node]
        assert node["direction"] in ("row", "column")
        return leaves(node["first"]) + leaves(node["second"])

    placed = leaves(layout["layout"])
    assert sorted(placed) == sorted(layout["configById"]), "every panel placed exactly once"
    assert {panel.split("!")[0] for panel in placed} == {"Plot", "StateTransitions"}


def test_foxglove_paths_name_contract_topics_and_message_fields() -> None:
    status = example_status()
    checked = 0
    for panel_id, role, path in foxglove_paths(foxglove_layout()):
        if role == "series" and panel_id.startswith("Plot!") and is_reference_line(path):
            continue
        topic, leaf, matches = foxglove_leaf(path)
        assert topic.in_bag == "required", f"{path}: {topic.name} may be missing from a bag"
        if panel_id.startswith("Plot!"):
            assert leaf in NUMERIC, f"{panel_id}: {path} is a {leaf}, which a plot cannot draw"
        else:
            assert leaf in PRIMITIVE, f"{panel_id}: {path} is a {leaf}, not a value"
        if topic.name == contract.SUPERVISOR_STATUS:
            picked = resolve_on_message(status, matches)
            assert len(picked) == 1, f"{path} picks {picked!r} from a supervisor status"
        checked += 1
    assert checked >= 8


def test_foxglove_series_are_timed_by_header_stamps_of_stamped_messages() -> None:
    # Header stamps are sim time at the servo step; a sim-time bag's log times follow the
    # 100 Hz /clock, so they would put ten steps at one time.
    for config in foxglove_layout()["configById"].values():
        for path in config.get("paths", []):
            assert path["timestampMethod"] == "headerStamp", path
            if not is_reference_line(path["value"]):
                topic, _ = split_topic(path["value"], ".")
                fields = message_class(topic.type_name).get_fields_and_field_types()
                assert fields.get("header") == "std_msgs/Header", f"{topic.name} has no header"


def test_foxglove_layout_shows_every_paper_quantity() -> None:
    topics = {
        foxglove_leaf(path)[0].name
        for panel_id, _, path in foxglove_paths(foxglove_layout())
        if not is_reference_line(path)
    }
    assert topics >= PAPER_TOPICS - {contract.TRUE_CONTACT}
    config = foxglove_layout()["configById"]
    phase_paths = [p["value"] for p in config["StateTransitions!phase"]["paths"]]
    assert f"{contract.SUPERVISOR_STATUS}.status[0].message" in phase_paths
    xy = [c for c in config.values() if c.get("xAxisVal") == "custom"]
    assert {c["xAxisPath"]["value"] for c in xy} == {
        f"{contract.TRUE_TIP}.point.x",
        f"{contract.DESIRED_TIP}.point.x",
    }


def test_foxglove_reference_lines_are_the_paper_parameters() -> None:
    config = foxglove_layout()["configById"]
    force_lines = [
        float(p["value"]) for p in config["Plot!fig5"]["paths"] if is_reference_line(p["value"])
    ]
    wall_lines = [
        float(p["value"]) for p in config["Plot!fig4"]["paths"] if is_reference_line(p["value"])
    ]
    assert force_lines == [paper_parameter("desired_force_n")]
    assert wall_lines == [paper_parameter("wall_d_m")]
    # The Fig. 4 panel plots x as the normal coordinate: right only for a wall along y.
    assert paper_parameter("wall_alpha_deg") == 0.0


def test_foxglove_path_check_rejects_a_renamed_field_and_topic() -> None:
    with pytest.raises(AssertionError, match=r"has no field 'pointt'"):
        foxglove_leaf(f"{contract.TRUE_TIP}.pointt.x")
    with pytest.raises(AssertionError, match=r"names no topic"):
        foxglove_leaf("/arm_sim/tipp.point.x")
    with pytest.raises(AssertionError, match=r"is a sequence: the path must pick one"):
        foxglove_leaf(f"{contract.SUPERVISOR_STATUS}.status.message")
    _, _, matches = foxglove_leaf(
        f'{contract.SUPERVISOR_STATUS}.status[0].values[:]{{key=="segmentt"}}.value'
    )
    assert resolve_on_message(example_status(), matches) == []


# ---- PlotJuggler ------------------------------------------------------------------------


def plotjuggler_root() -> ET.Element:
    return ET.parse(PLOTJUGGLER).getroot()


def plotjuggler_snippets(root: ET.Element) -> dict[str, ET.Element]:
    return {s.get("name", ""): s for s in root.iter("snippet")}


def plotjuggler_series_ok(name: str, status: Any) -> None:
    """Check one PlotJuggler series name of a bag's topic; it must be a number.

    PlotJuggler names a field ``/topic/field/subfield``; a ``DiagnosticArray`` becomes
    ``/topic/<hardware_id>/<name>/<key>`` (plus ``level`` and ``message``), numeric when
    the value parses as a number.
    """
    topic, rest = split_topic(name, "/")
    assert topic.in_bag == "required", f"{name}: {topic.name} may be missing from a bag"
    parts = rest.split("/")
    if topic.type_name == "diagnostic_msgs/msg/DiagnosticArray":
        assert topic.name == contract.SUPERVISOR_STATUS, f"{name}: no example for {topic.name}"
        assert len(parts) == 3, f"{name}: expected <hardware_id>/<name>/<key>"
        hardware_id, status_name, key = parts
        entries = [
            s for s in status.status if (s.hardware_id, s.name) == (hardware_id, status_name)
        ]
        assert len(entries) == 1, f"{name}: the status has no entry {hardware_id}/{status_name}"
        if key == "level":
            return
        values = {kv.key: kv.value for kv in entries[0].values}
        assert key in values, f"{name}: the status has no key {key!r}; it has {sorted(values)}"
        float(values[key])  # raises for a string value, which PlotJuggler cannot plot
        return
    leaf = walk_fields(topic.type_name, [(part, False) for part in parts])
    assert leaf in NUMERIC, f"{name} is a {leaf}, which PlotJuggler cannot plot"


def plotjuggler_curve_sources(root: ET.Element) -> Iterator[str]:
    """Every series a plot draws (XY curves: their x and y series)."""
    for curve in root.iter("curve"):
        if curve.get("curve_x") is not None:
            yield curve.get("curve_x", "")
            yield curve.get("curve_y", "")
        else:
            yield curve.get("name", "")


def test_plotjuggler_layout_has_the_sections_of_a_layout_file() -> None:
    root = plotjuggler_root()
    assert root.tag == "root"
    tabbed = root.find("tabbed_widget")
    assert tabbed is not None
    assert tabbed.get("parent") == "main_window"
    plots = list(root.iter("plot"))
    assert len(plots) == 5
    assert {p.get("mode") for p in plots} == {"TimeSeries", "XYPlot"}
    for splitter in root.iter("DockSplitter"):
        children = [c for c in splitter if c.tag in ("DockSplitter", "DockArea")]
        sizes = [float(s) for s in splitter.get("sizes", "").split(";")]
        assert int(splitter.get("count", "0")) == len(children) == len(sizes)
        assert sum(sizes) == pytest.approx(1.0)


def test_plotjuggler_curves_name_contract_topics_and_message_fields() -> None:
    root = plotjuggler_root()
    snippets = plotjuggler_snippets(root)
    status = example_status()
    sources = list(plotjuggler_curve_sources(root))
    for snippet in snippets.values():
        sources.append(snippet.findtext("linked_source", "").strip())
        additional = snippet.find("additional_sources")
        if additional is not None:
            sources.extend((v.text or "").strip() for v in additional)
    checked = 0
    for name in sources:
        if name in snippets:
            continue  # a custom series: its own sources are in the list
        plotjuggler_series_ok(name, status)
        checked += 1
    assert checked >= 14


def test_plotjuggler_layout_shows_every_paper_quantity() -> None:
    root = plotjuggler_root()
    snippets = plotjuggler_snippets(root)
    drawn = list(plotjuggler_curve_sources(root))
    assert set(snippets) <= set(drawn), "every custom series is drawn"
    linked = [s.findtext("linked_source", "").strip() for s in snippets.values()]
    topics = {split_topic(n, "/")[0].name for n in drawn + linked if n not in snippets}
    assert topics == PAPER_TOPICS


def test_plotjuggler_constants_are_the_paper_parameters() -> None:
    values: dict[str, float] = {}
    for snippet in plotjuggler_snippets(plotjuggler_root()).values():
        for line in snippet.findtext("global", "").splitlines():
            match = re.fullmatch(r"(\w+) = (?:math\.rad\()?([-0-9.]+)\)?", line.strip())
            if match:
                values.setdefault(match[1], float(match[2]))
                assert values[match[1]] == float(match[2]), f"{match[1]} differs between snippets"
    assert values == {
        "d_m": paper_parameter("wall_d_m"),
        "alpha": paper_parameter("wall_alpha_deg"),
        "zeta_mm": 0.0,
        "f_nd": paper_parameter("desired_force_n"),
    }


def test_plotjuggler_series_check_rejects_renamed_names_and_string_keys() -> None:
    status = example_status()
    with pytest.raises(AssertionError, match=r"has no field 'vectr'"):
        plotjuggler_series_ok(f"{contract.NORMAL}/vectr/x", status)
    with pytest.raises(AssertionError, match=r"has no key 'normal_force'"):
        plotjuggler_series_ok(
            f"{contract.SUPERVISOR_STATUS}/host/{STATUS_NAME}/normal_force", status
        )
    with pytest.raises(ValueError, match="could not convert string to float: 'AB'"):
        plotjuggler_series_ok(f"{contract.SUPERVISOR_STATUS}/host/{STATUS_NAME}/segment", status)
    with pytest.raises(AssertionError, match=r"is a string"):
        plotjuggler_series_ok(f"{contract.TRUE_TIP}/header/frame_id", status)


# ---- installed ---------------------------------------------------------------------------


def test_layouts_are_installed_in_the_share_directory() -> None:
    # the build installs the package before its tests run: not found is a failure
    share = Path(get_package_share_directory("surface_following"))
    for source in (FOXGLOVE, PLOTJUGGLER):
        installed = share / "layouts" / source.name
        assert installed.is_file(), f"{installed} missing: run ./sf setup"
        assert installed.read_bytes() == source.read_bytes(), f"{installed} is stale"
