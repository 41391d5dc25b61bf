"""Parameters declared from one table per node, with descriptors, checked at start.

Configuration flows one way: ``config/*.yaml`` → parameters declared here (description and
range visible to ``ros2 param describe``) → one frozen config object of the core. Unknown
keys, wrong types and out-of-range values stop the node before it does anything, with a
message naming the node, the key, the value and the allowed range.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, MutableMapping, Sequence
from dataclasses import dataclass
from typing import Any

import yaml
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.node import Node
from rclpy.parameter import Parameter

# Parameters rclpy itself declares or accepts on every node.
BUILTIN_PARAMETERS = frozenset({"use_sim_time", "start_type_description_service"})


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
    """

    name: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] | None = None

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
        descriptor = ParameterDescriptor(name=self.name, description=text, read_only=True)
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
        return value


def command_line_parameters(argv: Sequence[str]) -> dict[str, Any]:
    """``-p name:=value`` / ``--param name:=value`` pairs after ``--ros-args`` (YAML values)."""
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
            if sep:
                values[name] = yaml.safe_load(raw)
    return values


def declare_parameters(
    node: Node, specs: Iterable[ParameterSpec], argv: Sequence[str] | None = None
) -> dict[str, Any]:
    """Declare every spec on ``node`` and return the checked values by name.

    ``-p name:=value`` on the command line (``argv``, default ``sys.argv``) overrides the
    parameter file even where the file sets the key in the node's own section: rcl ranks a
    node's section above ``-p`` (which it files under ``/**``), which is not what a user
    typing an override expects.

    Raises:
        ParameterError: for an override (YAML or ``-p``) that no spec declares, a wrong
            type, or a value outside its range.
    """
    table = {spec.name: spec for spec in specs}
    # rclpy keeps YAML and command-line values in this mapping until they are declared;
    # it has no public accessor, and undeclared keys would otherwise be ignored silently.
    overrides: MutableMapping[str, Parameter] = node._parameter_overrides
    for name, value in command_line_parameters(sys.argv if argv is None else argv).items():
        overrides[name] = Parameter(name, value=value)
    unknown = sorted(set(overrides) - set(table) - BUILTIN_PARAMETERS)
    if unknown:
        raise ParameterError(
            f"unknown parameter(s) {unknown} for node '{node.get_name()}'; "
            f"it declares: {sorted(table)}"
        )
    values: dict[str, Any] = {}
    for name, spec in table.items():
        raw = overrides[name].value if name in overrides else spec.default
        value = spec.check(node.get_name(), raw)
        if name in overrides:
            overrides[name] = Parameter(name, value=value)  # type as declared (5 -> 5.0)
        default = list(spec.default) if spec.kind is list else spec.default
        node.declare_parameter(name, default, spec.descriptor())
        values[name] = value
    return values
