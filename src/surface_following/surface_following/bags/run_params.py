"""A run's parameters as its bag carries them, and the trajectory end they imply.

The run's parameters (its merged parameter values: ``zeta_mm``, ``mode``, ``wall_d_m``,
``wall_alpha_deg``, ``desired_force_n``, ``cycles``, ...) are the run's parameter file
:data:`~.format.RUN_PARAMS_FILE`: its text in the bag's ``custom_data`` under
:data:`~.format.PARAMS_KEY` (``record --params-file params.yaml`` stores it there), or, if
the bag has none, the file itself in the bag directory (the sidecar ``record`` copies
there). The text is JSON or YAML: a flat mapping, or a ROS 2 parameter file whose
``ros__parameters`` sections are merged, ``/**`` first.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from surface_following.bags.errors import ParamsError
from surface_following.bags.format import PARAMS_KEY, RUN_PARAMS_FILE
from surface_following_core.units import NS_PER_S

REQUIRED_PARAMS = ("zeta_mm", "mode", "wall_d_m", "wall_alpha_deg", "desired_force_n")
_CYCLE_KEYS = (
    "rest_s",
    "cd_duration_s",
    "da_duration_s",
    "a_dwell_s",
    "ab_duration_s",
    "bc_duration_s",
)


def parse_params_text(text: str, source: str) -> dict[str, Any]:
    """A params string (JSON, else YAML) as a flat mapping; ROS 2 parameter files are merged."""
    try:
        document = json.loads(text)
    except ValueError:
        try:
            document = yaml.safe_load(text)
        except yaml.YAMLError as error:
            raise ParamsError(f"{source}: not JSON or YAML: {error}") from None
    return flatten_params(document, source)


def flatten_params(document: object, source: str) -> dict[str, Any]:
    """A flat ``{name: value}`` mapping, or the merged ``ros__parameters`` of a ROS 2 file."""
    if not isinstance(document, dict) or not document:
        raise ParamsError(f"{source}: expected a mapping of parameter values, got {document!r}")
    sections = {
        key: value["ros__parameters"]
        for key, value in document.items()
        if isinstance(value, dict) and "ros__parameters" in value
    }
    if not sections:
        return {str(key): value for key, value in document.items()}
    merged: dict[str, Any] = {}
    for key in sorted(sections, key=lambda name: name != "/**"):
        values = sections[key]
        if not isinstance(values, dict):
            raise ParamsError(f"{source}: section {key!r} ros__parameters is not a mapping")
        merged.update(values)
    return merged


def run_params(bag_dir: Path, custom_data: Mapping[str, str]) -> tuple[dict[str, Any], str]:
    """The run's parameters and where they came from (``custom_data`` or the sidecar),
    checked: the required keys present, the wall and force finite numbers."""
    if PARAMS_KEY in custom_data:
        text = custom_data[PARAMS_KEY]
        values = parse_params_text(text, f"{bag_dir} custom_data {PARAMS_KEY}")
        source = "custom_data"
    elif (bag_dir / RUN_PARAMS_FILE).is_file():
        path = bag_dir / RUN_PARAMS_FILE
        try:
            text = path.read_text()
        except OSError as error:
            raise ParamsError(f"{path}: cannot read: {error.strerror}") from None
        values, source = parse_params_text(text, str(path)), RUN_PARAMS_FILE
    else:
        raise ParamsError(
            f"{bag_dir}: no run parameters: neither metadata custom_data {PARAMS_KEY!r} "
            f"nor a sidecar {RUN_PARAMS_FILE}"
        )
    missing = [key for key in REQUIRED_PARAMS if key not in values]
    if missing:
        raise ParamsError(f"{bag_dir}: run parameters ({source}) lack {missing}")
    for key in ("zeta_mm", "wall_d_m", "wall_alpha_deg", "desired_force_n"):
        value = values[key]
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
        ):
            raise ParamsError(f"{bag_dir}: parameter {key}={value!r} is not a finite number")
    if abs(float(values["wall_alpha_deg"])) >= 90.0:
        raise ParamsError(
            f"{bag_dir}: wall_alpha_deg={values['wall_alpha_deg']} must be in (-90, 90)"
        )
    return values, source


def trajectory_end_ns(params: Mapping[str, Any], servo_period_ns: int) -> int | None:
    """Stamp of the servo step at which the trajectory ends [ns] (None if params lack a key)."""
    keys = ("cycles", *_CYCLE_KEYS)
    if any(key not in params for key in keys):
        return None
    cycle_s = sum(float(params[key]) for key in _CYCLE_KEYS)
    total_ns = round(int(params["cycles"]) * cycle_s * NS_PER_S)
    return (total_ns // servo_period_ns) * servo_period_ns
