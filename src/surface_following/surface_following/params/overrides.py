"""``key:=value`` overrides: their YAML typing, and the parameter file they stand for.

``bringup -p``, ``experiment -p``, the grid and the tests all write overrides as
``key:=value`` (``node.key:=value`` for one node). :func:`overrides_yaml` turns a list of
them into the parameter document that ``bringup`` writes as the last ``--params-file``
and that :func:`surface_following.params.merge.resolve` merges last, so that a tool and
the nodes read the same overrides the same way.

Values are read as rcl reads a YAML value (:func:`surface_following.params.parameters.ros_yaml`):
like PyYAML's safe loader, except that a plain ``1e6`` or ``2.5e-3`` is a float, as
``ros2 param`` and a parameter file give it to a node.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from surface_following.params import settings
from surface_following.params.parameters import ParameterError, ParameterSpec, ros_yaml

WILDCARD = "/**"


def node_specs() -> dict[str, tuple[ParameterSpec, ...]]:
    """Each node's own parameter table (the shared table goes to every node)."""
    return settings.NODE_TABLES


def parse_override(text: str) -> tuple[str, Any]:
    """``key:=value`` (ROS style; ``node.key:=value`` for one node) with a YAML value."""
    if ":=" not in text:
        raise ParameterError(f"override {text!r} must be written key:=value")
    key, raw = text.split(":=", 1)
    return key.strip(), ros_yaml(raw)


def owners(key: str, text: str) -> tuple[list[str], str]:
    """The sections an override of ``key`` goes to, and the parameter's name.

    A shared key goes under ``/**``, a node's own key under the node(s) declaring it, and
    ``node.key`` under ``node`` only. ``text`` is the override as written, for the error.

    Raises:
        ParameterError: for a node or a key that no node of the graph declares.
    """
    specs = node_specs()
    node, _, name = key.rpartition(".")
    if node and node not in specs:
        raise ParameterError(
            f"override {text!r}: no node named {node!r} in {list(settings.NODE_NAMES)}"
        )
    if name in {spec.name for spec in settings.SHARED}:
        return ([node] if node else [WILDCARD]), name
    declaring = [n for n, table in specs.items() if name in {s.name for s in table}]
    if (node and node not in declaring) or not declaring:
        raise ParameterError(f"override {text!r}: no node declares parameter {name!r}")
    return ([node] if node else declaring), name


def overrides_document(pairs: Iterable[tuple[str, Any, str]]) -> dict:
    """The parameter document of ``(key, value, text)`` overrides, each key in the
    section(s) :func:`owners` gives (a later pair replaces an earlier one's key)."""
    document: dict[str, dict] = {}
    for key, value, text in pairs:
        sections, name = owners(key, text)
        for section in sections:
            document.setdefault(section, {"ros__parameters": {}})["ros__parameters"][name] = value
    return document


def overrides_yaml(overrides: Sequence[str]) -> dict:
    """The parameter document of ``key:=value`` texts; unknown keys fail here, before any
    node starts."""
    return overrides_document((*parse_override(text), text) for text in overrides)


def add_override_options(parser: argparse.ArgumentParser, scope: str = "") -> None:
    """``--params-file FILE`` and ``-p/--param KEY:=VALUE`` (repeatable), as every command
    that starts a run takes them; ``scope`` says where an override applies."""
    parser.add_argument("--params-file", type=Path, default=None, help="parameter YAML")
    parser.add_argument(
        "-p",
        "--param",
        action="append",
        default=[],
        metavar="KEY:=VALUE",
        help=f"override a parameter{scope} (YAML value; node.key:=value for one node)",
    )
