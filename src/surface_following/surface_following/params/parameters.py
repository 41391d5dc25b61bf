"""Parameters declared from one table per node, with descriptors, checked at start.

Configuration flows one way: ``config/*.yaml`` and ``-p`` → parameters declared here
(description and range visible to ``ros2 param describe``) → the core's frozen configs
(:mod:`surface_following.params.cores`). Unknown keys, wrong types and out-of-range values
stop the node before it does anything, with a message naming the node, the key, the value
and the allowed range. Only rclpy's public API is used.
"""

from __future__ import annotations

import re
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import yaml
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.node import Node
from rclpy.parameter import Parameter

from surface_following.graph.qos import OVERRIDE_PREFIX

# Parameters rclpy itself declares or accepts on every node.
BUILTIN_PARAMETERS = frozenset({"use_sim_time", "start_type_description_service"})


class RosYamlLoader(yaml.SafeLoader):
    """PyYAML's safe loader, plus a plain ``1e6`` or ``2.5e-3`` read as a float.

    rcl's parser (parameter files, ``-p``; ``ros2 param`` too) reads those as doubles;
    YAML 1.1, which PyYAML follows, wants a dot and a signed exponent (``1.0e+6``).
    """


RosYamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


def ros_yaml(text: str) -> Any:
    """A YAML text read as rcl types it (:class:`RosYamlLoader`; ``'1e6'`` stays a string)."""
    return yaml.load(text, Loader=RosYamlLoader)


class ParameterError(ValueError):
    """A node's parameter is unknown, of the wrong type, or out of its range."""


@dataclass(frozen=True)
class ParameterSpec:
    """One declared parameter.

    Attributes:
        name: parameter name, with its unit in it (``zeta_mm``, ``servo_rate_hz``).
        default: default value; its Python type fixes the parameter type (float, int, bool,
            str, or a list of floats).
        description: one sentence, unit included.
        low, high: inclusive range for numbers (and every element of a float list).
        choices: allowed values of a string parameter.
        pattern: regular expression a string parameter must match in full.
        live: settable with ``ros2 param set`` while the node runs (declared writable; the
            node validates and applies it, :mod:`surface_following.params.live`); every
            other parameter is read-only.
    """

    name: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] | None = None
    pattern: str | None = None
    live: bool = False

    @property
    def kind(self) -> type:
        if isinstance(self.default, bool):
            return bool
        if isinstance(self.default, list | tuple):
            return list
        return type(self.default)

    def descriptor(self) -> ParameterDescriptor:
        text = self.description
        if self.choices:
            text += f" One of: {', '.join(self.choices)}."
        if self.live:
            text += " Live: ros2 param set applies it in free motion."
        descriptor = ParameterDescriptor(name=self.name, description=text, read_only=not self.live)
        if self.low is not None and self.high is not None:
            if self.kind is int:
                descriptor.integer_range = [
                    IntegerRange(from_value=int(self.low), to_value=int(self.high), step=0)
                ]
            elif self.kind is float:
                descriptor.floating_point_range = [
                    FloatingPointRange(from_value=self.low, to_value=self.high, step=0.0)
                ]
        descriptor.type = {
            bool: ParameterType.PARAMETER_BOOL,
            int: ParameterType.PARAMETER_INTEGER,
            float: ParameterType.PARAMETER_DOUBLE,
            str: ParameterType.PARAMETER_STRING,
            list: ParameterType.PARAMETER_DOUBLE_ARRAY,
        }[self.kind]
        return descriptor

    def check(self, node_name: str, value: Any) -> Any:
        """Return ``value`` converted to this parameter's type, or raise ParameterError."""
        where = f"parameter '{self.name}' of node '{node_name}'"
        if self.kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)  # YAML's `5` for a float parameter means 5.0
        if self.kind is list:
            if not isinstance(value, list | tuple) or not all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in value
            ):
                raise ParameterError(f"{where} must be a list of numbers, got {value!r}")
            if len(value) != len(self.default):
                raise ParameterError(
                    f"{where} must have {len(self.default)} elements, got {len(value)}: {value!r}"
                )
            value = [float(v) for v in value]
            elements = value
        else:
            if not isinstance(value, self.kind) or (
                self.kind is not bool and isinstance(value, bool)
            ):
                raise ParameterError(
                    f"{where} must be of type {self.kind.__name__}, got {value!r} "
                    f"({type(value).__name__})"
                )
            elements = [value] if self.kind in (int, float) else []
        for element in elements:
            if (self.low is not None and element < self.low) or (
                self.high is not None and element > self.high
            ):
                raise ParameterError(
                    f"{where} = {value!r} is out of range [{self.low}, {self.high}]"
                )
        if self.choices is not None and value not in self.choices:
            raise ParameterError(f"{where} = {value!r} is not one of {list(self.choices)}")
        if self.pattern is not None and re.fullmatch(self.pattern, value) is None:
            raise ParameterError(f"{where} = {value!r} does not match {self.pattern}")
        return value


def command_line_parameters(argv: Sequence[str], node_name: str) -> dict[str, Any]:
    """The ``-p name:=value`` / ``--param name:=value`` pairs after ``--ros-args`` that apply
    to ``node_name``: every plain ``name``, and ``node:name`` for this node (YAML values,
    typed as rcl types them)."""
    values: dict[str, Any] = {}
    inside = False
    args = list(argv)
    for i, arg in enumerate(args):
        if arg == "--ros-args":
            inside = True
        elif arg == "--":
            inside = False
        elif inside and arg in ("-p", "--param") and i + 1 < len(args):
            name, sep, raw = args[i + 1].partition(":=")
            node, _, name = name.rpartition(":")
            if sep and node in ("", node_name):
                values[name] = ros_yaml(raw)
    return values


def node_options(node_name: str, argv: Sequence[str] | None = None) -> dict[str, Any]:
    """rclpy ``Node`` keyword arguments for a node that calls :func:`declare_parameters`.

    Every key rcl gives the node is declared at once (so that an unknown key can be
    refused), and the node's own ``-p`` (``argv``, default ``sys.argv``) are passed as the
    constructor's overrides, which rclpy applies after rcl's: ``-p key:=value`` on a node's
    command line beats its parameter files, even a key in the node's own section (where rcl
    alone would rank the file's section above ``-p``, which it files under ``/**``).
    """
    command_line = command_line_parameters(sys.argv if argv is None else argv, node_name)
    return {
        "parameter_overrides": [Parameter(name, value=v) for name, v in command_line.items()],
        "automatically_declare_parameters_from_overrides": True,
    }


def declare_parameters(node: Node, specs: Iterable[ParameterSpec]) -> dict[str, Any]:
    """Declare every spec on ``node`` (made with :func:`node_options`) and return the
    checked values by name.

    A value rclpy holds for a spec (from the parameter files, or ``-p``) replaces its
    default; it is checked, converted to the spec's type (YAML's ``5`` for a float is
    5.0) and declared with the spec's descriptor: read-only unless the spec is live.

    QoS overrides (``qos_overrides.*``) are rclpy's, declared with the endpoints they apply
    to (``graph/topics.py`` checks them).

    Raises:
        ParameterError: for a key that no spec declares, a wrong type, or a value outside
            its range.
    """
    table = {spec.name: spec for spec in specs}
    name = node.get_name()
    given = {
        key: node.get_parameter(key).value
        for key in node.list_parameters([], 0).names
        if key not in BUILTIN_PARAMETERS and not key.startswith(OVERRIDE_PREFIX)
    }
    unknown = sorted(set(given) - set(table))
    if unknown:
        raise ParameterError(
            f"unknown parameter(s) {unknown} for node '{name}'; it declares: {sorted(table)}"
        )
    values: dict[str, Any] = {}
    for key, spec in table.items():
        value = spec.check(name, given.get(key, spec.default))
        if key in given:
            node.undeclare_parameter(key)  # declared from the override, without descriptor
        node.declare_parameter(key, value, spec.descriptor(), ignore_override=True)
        values[key] = value
    return values
