"""Preflight: check a whole configuration the way the four nodes will see it, before any starts.

Each node checks its own parameters when it starts; ``bringup`` and ``experiment`` call
:func:`check` first, so that a bad file or ``-p`` override stops them before a process runs.
It merges the parameter files as rcl and rclpy do: the files, in order, fill one list of
sections (``/**``, ``arm_sim``, ``/arm_sim``, ... — each name a separate section, listed where
it first appears), a later file's key replacing an earlier one's in the same section; a node
then takes, section by section in that order, every section that applies to it, the later
section winning. So a later file's ``/**`` does *not* beat an earlier file's node section if
that file listed ``/**`` first. The ``-p key:=value`` overrides come as a last file, placed
by :func:`surface_following.run.bringup.overrides_yaml` exactly as ``bringup`` writes them.
Then, per node, it rejects what the node would reject and builds every config it builds:

- a section that names no node of the graph, or a key that node does not declare (``/**``
  may hold only the keys every node declares);
- a wrong type or an out-of-range value (the :class:`ParameterSpec` tables);
- inconsistent values: the lockstep timing (F/T rate a multiple of the servo rate), the
  CDABC trajectory on the arm (the wall within reach), the F/T pipeline, the phase config,
  the control gains (``f_nd > 0``), the plant and the ``/clock`` divider;
- a task parameter (``settings.SHARED``) that the nodes would not all agree on.

No ROS context, node or process is created (rclpy is imported, through the parameter
tables and ``bringup``, but never initialised).
"""

from __future__ import annotations

import difflib
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from surface_following.params import settings
from surface_following.params.parameters import BUILTIN_PARAMETERS, ParameterError, ParameterSpec
from surface_following.run.bringup import overrides_yaml
from surface_following.sim import description
from surface_following_core.task import ServoController, Supervisor
from surface_following_core.trajectory import CdabcTrajectory

WILDCARD = "/**"
OVERRIDES = "-p overrides"
BUILTIN_SPECS = {
    name: ParameterSpec(name, False, f"rclpy's {name}.") for name in sorted(BUILTIN_PARAMETERS)
}
SHARED_NAMES = tuple(spec.name for spec in settings.SHARED)

# section name as written -> key -> (value, where it was set); in order of first appearance
Sections = dict[str, dict[str, tuple[Any, str]]]


def allowed(spec: ParameterSpec) -> str:
    """What ``spec`` accepts, in words: type, and range or choices."""
    text = f"a list of {len(spec.default)} numbers" if spec.kind is list else spec.kind.__name__
    if spec.choices is not None:
        text += f" one of {list(spec.choices)}"
    elif spec.low is not None and spec.high is not None:
        text += f" in [{spec.low}, {spec.high}]"
    return text


def checked(spec: ParameterSpec, node: str, value: Any, where: str) -> Any:
    """``spec.check`` with the value's origin and, if it does not say so, the allowed range."""
    try:
        return spec.check(node, value)
    except ParameterError as error:
        message = str(error)
        stated = (
            str(list(spec.choices)) if spec.choices is not None else f"[{spec.low}, {spec.high}]"
        )
        if stated not in message:
            message += f"; allowed: {allowed(spec)}"
        raise ParameterError(f"{where}: {message}") from None


def node_of_section(section: Any, where: str) -> str:
    """The node a top-level section applies to (``/**`` for the wildcard)."""
    if section == WILDCARD:
        return WILDCARD
    name = section[1:] if isinstance(section, str) and section.startswith("/") else section
    if name in settings.NODE_NAMES:
        return name
    raise ParameterError(
        f"{where}: section {section!r} names no node of the graph; "
        f"allowed sections: {[WILDCARD, *settings.NODE_NAMES]}"
    )


def read_document(path: Path) -> Mapping:
    """The YAML mapping of one parameter file, or ParameterError (missing, unreadable, bad)."""
    try:
        document = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except OSError as error:
        raise ParameterError(f"parameter file {path}: cannot be read: {error}") from None
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        line = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(error, "problem", None) or type(error).__name__
        raise ParameterError(f"parameter file {path}: invalid YAML{line}: {problem}") from None
    if document is None:
        return {}
    if not isinstance(document, Mapping):
        raise ParameterError(
            f"parameter file {path}: must map node names to sections, "
            f"got a {type(document).__name__}"
        )
    return document


def merge(documents: Sequence[tuple[Mapping, str]]) -> Sections:
    """Merge parameter documents in order (later wins per section and key), as rcl does."""
    sections: Sections = {}
    for document, source in documents:
        for section, body in document.items():
            node_of_section(section, source)
            where = f"{source} [{section}]"
            if not isinstance(body, Mapping) or set(body) != {"ros__parameters"}:
                raise ParameterError(
                    f"{where}: a section must hold exactly one key, 'ros__parameters'"
                )
            parameters = body["ros__parameters"] or {}
            if not isinstance(parameters, Mapping):
                raise ParameterError(f"{where}: ros__parameters must be a mapping of keys")
            for key, value in parameters.items():
                sections.setdefault(section, {})[key] = (value, where)
    return sections


def unknown_key(key: Any, section: str, where: str) -> ParameterError:
    """The error for ``key`` in ``section`` (a node, or ``/**``: keys every node declares)."""
    owners = [n for n, table in settings.NODE_TABLES.items() if key in {s.name for s in table}]
    if owners:
        hint = f"only {owners} declare(s) it"
        if section == WILDCARD:
            hint += ": set it in that node's section"
    else:
        declared = [*SHARED_NAMES, *(s.name for s in settings.NODE_TABLES.get(section, ()))]
        close = difflib.get_close_matches(str(key), declared, n=1)
        hint = f"did you mean {close[0]!r}?" if close else f"declared: {declared}"
    target = "every node" if section == WILDCARD else f"node '{section}'"
    return ParameterError(f"{where}: unknown parameter {key!r} for {target}; {hint}")


def node_values(sections: Sections) -> dict[str, dict[str, Any]]:
    """Each node's checked values: its defaults overlaid by every section that applies to it."""
    result: dict[str, dict[str, Any]] = {}
    for node, table in settings.NODE_TABLES.items():
        specs = {spec.name: spec for spec in (*settings.SHARED, *table)}
        values = {spec.name: spec.default for spec in specs.values()}
        for section, parameters in sections.items():
            target = node_of_section(section, "")
            if target not in (WILDCARD, node):
                continue
            for key, (value, where) in parameters.items():
                if key in BUILTIN_SPECS:
                    checked(BUILTIN_SPECS[key], node, value, where)
                elif key not in specs or (target == WILDCARD and key not in SHARED_NAMES):
                    raise unknown_key(key, target, where)
                else:
                    values[key] = checked(specs[key], node, value, where)
        result[node] = values
    return result


def agree_on_shared(values: Mapping[str, Mapping[str, Any]]) -> None:
    """Raise ParameterError if the nodes would run with different task parameters."""
    for key in SHARED_NAMES:
        seen = {node: own[key] for node, own in values.items()}
        if len(set(map(repr, seen.values()))) > 1:
            raise ParameterError(
                f"parameter {key!r} differs between nodes {seen}; every node must agree on "
                f"it: set it once under {WILDCARD}"
            )


def trajectory(node: str, values: Mapping[str, Any]) -> CdabcTrajectory:
    """The node's CDABC trajectory on the arm; the error names the nominal wall."""
    try:
        return settings.core_config(
            node,
            lambda: CdabcTrajectory(
                settings.trajectory_config(values),
                description.arm(),
                settings.nominal_wall(values),
            ),
        )
    except ParameterError as error:
        raise ParameterError(
            f"{error} (nominal wall: wall_d_m={values['wall_d_m']!r}, "
            f"wall_alpha_deg={values['wall_alpha_deg']!r})"
        ) from None


def import_pybullet_quietly() -> None:
    """Import pybullet (for the plant's config) without its build-time banner on stderr.

    The banner is written by pybullet's C code straight to file descriptor 2, so it would
    precede a one-line error message; it is silenced at the descriptor for the import.
    """
    if "pybullet" in sys.modules:
        return
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w", encoding="utf-8") as null:
            os.dup2(null.fileno(), 2)
            import pybullet  # noqa: F401
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def build_arm_sim(node: str, values: dict[str, Any]) -> None:
    import_pybullet_quietly()
    q0 = tuple(float(v) for v in trajectory(node, values).sample(0.0).q)
    settings.plant_config(node, values, q0)
    settings.clock_every_steps(node, values)


def build_ft_sensor(node: str, values: dict[str, Any]) -> None:
    settings.ft_pipeline_config(node, values)


def build_phase_supervisor(node: str, values: dict[str, Any]) -> None:
    trajectory(node, values)
    phase = settings.phase_config(node, values)
    settings.core_config(
        node,
        lambda: Supervisor(
            description.arm(),
            settings.nominal_wall(values),
            settings.trajectory_config(values),
            phase,
        ),
    )


def build_surface_controller(node: str, values: dict[str, Any]) -> None:
    trajectory(node, values)
    gains = settings.control_gains(node, values)
    period_s = settings.timing(values).servo_period_ns / 1e9
    settings.core_config(
        node,
        lambda: ServoController(
            description.arm(),
            settings.nominal_wall(values),
            settings.trajectory_config(values),
            gains,
            np.asarray(values["beta_0"], dtype=float),
            period_s,
        ),
    )


# What each node builds from its values at start (after the lockstep timing, which all do).
BUILDERS: dict[str, Callable[[str, dict[str, Any]], None]] = {
    "arm_sim": build_arm_sim,
    "ft_sensor": build_ft_sensor,
    "phase_supervisor": build_phase_supervisor,
    "surface_controller": build_surface_controller,
}


def check_values(values: Mapping[str, dict[str, Any]]) -> None:
    """Build every node's configs from its values; raise ParameterError on inconsistency."""
    agree_on_shared(values)
    for node, own in values.items():
        settings.core_config(node, lambda own=own: settings.timing(own))
        BUILDERS[node](node, own)


def resolve(
    param_files: Sequence[Path], overrides: Sequence[str] = ()
) -> dict[str, dict[str, Any]]:
    """Every node's checked values from the files and the ``-p key:=value`` overrides."""
    documents = [(read_document(path), str(path)) for path in param_files]
    documents.append((overrides_yaml(overrides), OVERRIDES))
    return node_values(merge(documents))


def check(param_files: Sequence[Path], overrides: Sequence[str] = ()) -> None:
    """Check the configuration of the whole graph; raise ParameterError (one line) if bad.

    Args:
        param_files: ROS 2 parameter files, in the order the nodes get them.
        overrides: ``key:=value`` / ``node.key:=value`` texts, as given to ``bringup -p``.
    """
    check_values(resolve(param_files, overrides))
