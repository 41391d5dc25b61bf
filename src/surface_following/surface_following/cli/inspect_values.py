"""Message types and values for the inspection tools: classes by ROS type name, messages as
YAML, field paths, stamps read from serialised messages, and the rate window of ``hz``.

ROS-free apart from the generated message classes (no node, no graph); ``replay`` uses the
type and stamp helpers too.
"""

from __future__ import annotations

import array
import importlib
import struct
import sys
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import yaml

from surface_following_core.units import NS_PER_S


class InspectError(RuntimeError):
    """A user-facing failure: unknown topic or type, bad field, nothing received."""


class MessageTypeError(InspectError):
    """A message type name that cannot be imported in this environment."""


# --- message types and values (ROS-free apart from the generated message classes) ---


def message_class(type_name: str) -> type:
    """The Python class of ``pkg/msg/Type`` (or ``pkg/Type``)."""
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts):
        raise MessageTypeError(f"message type {type_name!r} is not of the form pkg/msg/Type")
    package, kind, name = parts
    try:
        module = importlib.import_module(f"{package}.{kind}")
    except ImportError:
        raise MessageTypeError(
            f"message type {type_name!r}: package '{package}' is not installed here"
        ) from None
    cls = getattr(module, name, None)
    if cls is None or not hasattr(cls, "get_fields_and_field_types"):
        raise MessageTypeError(f"message type {type_name!r}: '{package}.{kind}' has no {name}")
    return cls


def is_message(value: Any) -> bool:
    return hasattr(type(value), "get_fields_and_field_types")


def to_plain(value: Any) -> Any:
    """A message (or field value) as dicts, lists and Python scalars, in field order."""
    if is_message(value):
        return {
            name: to_plain(getattr(value, name)) for name in value.get_fields_and_field_types()
        }
    if isinstance(value, bytes):  # byte / octet fields
        return value[0] if len(value) == 1 else list(value)
    if isinstance(value, array.array | np.ndarray):
        return [to_plain(item) for item in value.tolist()]
    if isinstance(value, list | tuple):
        return [to_plain(item) for item in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def to_yaml(value: Any, flow_style: bool = False) -> str:
    """YAML text of a message or field value, as ``ros2 topic echo`` prints it."""
    text = yaml.safe_dump(
        to_plain(value),
        default_flow_style=flow_style,
        sort_keys=False,
        allow_unicode=True,
        width=sys.maxsize,
    )
    # a bare scalar is dumped as a document with an explicit end marker
    return text.removesuffix("...\n")


def nested_type(field_type: str) -> str | None:
    """``pkg/Type`` of a field that holds one nested message, else None."""
    if "/" in field_type and "<" not in field_type and "[" not in field_type:
        return field_type
    return None


def parse_field_path(text: str) -> list[str]:
    names = text.split(".")
    if not all(name.isidentifier() for name in names):
        raise InspectError(f"--field {text!r} must be field names separated by dots, e.g. a.b")
    return names


def check_field_path(cls: type, path: Sequence[str]) -> None:
    """Raise InspectError unless ``path`` names a field chain of ``cls``."""
    current: type | None = cls
    walked: list[str] = []
    for name in path:
        if current is None:
            raise InspectError(
                f"field '{'.'.join(walked)}' is not a message, so it has no field '{name}'"
            )
        fields = current.get_fields_and_field_types()
        if name not in fields:
            where = ".".join(walked) or "the message"
            raise InspectError(
                f"{where} of type {type_name_of(current)} has no field '{name}'; "
                f"fields: {', '.join(fields)}"
            )
        walked.append(name)
        inner = nested_type(fields[name])
        current = message_class(inner) if inner else None


def select_field(message: Any, path: Sequence[str]) -> Any:
    for name in path:
        message = getattr(message, name)
    return message


def type_name_of(cls: type) -> str:
    module = cls.__module__.split(".")
    return f"{module[0]}/{module[1]}/{cls.__name__}"


def has_leading_stamp(cls: type) -> bool:
    """True if the type's first field is a ``std_msgs/Header`` or a ``builtin_interfaces/Time``.

    Their stamp is then the first 8 bytes after the CDR encapsulation header.
    """
    fields = list(cls.get_fields_and_field_types().values())
    return bool(fields) and fields[0] in ("std_msgs/Header", "builtin_interfaces/Time")


def stamp_from_cdr(data: bytes) -> int:
    """The leading ``sec``/``nanosec`` of a serialised message [ns], without deserialising."""
    if len(data) < 12:
        raise InspectError(f"serialised message of {len(data)} bytes holds no stamp")
    little = data[1] & 0x01 == 0x01  # CDR_LE / PL_CDR_LE encapsulation
    sec, nanosec = struct.unpack("<iI" if little else ">iI", data[4:12])
    return sec * NS_PER_S + nanosec


# --- rates ---


@dataclass(frozen=True)
class RateStats:
    """Rate over a window: average rate [Hz] and the period's min, max, std [s]."""

    rate_hz: float
    min_s: float
    max_s: float
    std_s: float
    window: int

    def format(self) -> str:
        return (
            f"average rate: {self.rate_hz:.3f}\n"
            f"\tmin: {self.min_s:.3f}s max: {self.max_s:.3f}s "
            f"std dev: {self.std_s:.5f}s window: {self.window}"
        )


class RateWindow:
    """The last ``size`` message times [ns] and the statistics of their periods."""

    def __init__(self, size: int) -> None:
        if size < 2:
            raise InspectError(f"a rate window needs at least 2 messages, got {size}")
        self._times: deque[int] = deque(maxlen=size)

    def add(self, time_ns: int) -> None:
        self._times.append(time_ns)

    def __len__(self) -> int:
        return len(self._times)

    def stats(self) -> RateStats | None:
        """None until two messages are in the window or while their times do not advance."""
        if len(self._times) < 2:
            return None
        periods = np.diff(np.array(self._times, dtype=np.int64)) * 1e-9
        mean = float(periods.mean())
        if mean <= 0.0:
            return None
        return RateStats(
            rate_hz=1.0 / mean,
            min_s=float(periods.min()),
            max_s=float(periods.max()),
            std_s=float(periods.std()),
            window=len(self._times),
        )
