"""The one merge: what each node's parameters are, from the parameter files and overrides.

The order, later wins (checked against rclpy in ``test/params/test_merge.py``):

1. The parameter files, in order, as rcl merges them: they write into **one** list of
   sections. A section is a top-level name as written (``/**``, ``arm_sim`` and
   ``/arm_sim`` are three sections) and takes its place in the list where it first
   appears; a later file's key replaces the same key of the same section, which keeps its
   place. A node then takes, section by section in list order, every section that applies
   to it (``/**``, its name, ``/`` + its name). With ``config/paper.yaml`` (``/**`` first)
   that is: the ``/**`` section, then the node's section. But a later file's ``/**`` does
   not beat an earlier file's node section listed after its ``/**``.
2. ``bringup -p key:=value`` (and ``experiment``, the grid, the in-process engine): one
   more file, last (:func:`surface_following.params.overrides.overrides_yaml`): a shared
   key under ``/**``, a node's own key under that node, ``node.key`` under ``node``; it
   wins over ``config/paper.yaml`` (its node sections hold no shared key).
3. ``-p key:=value`` on a node's own command line (a node started by hand), last of all:
   the node passes it to rclpy as constructor overrides
   (:func:`surface_following.params.parameters.node_options`). rcl alone would file it
   under ``/**`` where a node section beats it; bringup passes no ``-p`` of the user's.

:func:`merge` and :func:`node_values` implement 1 and 2 (``resolve``, ``graph_values``); the
nodes get the same values from rcl and rclpy through ``declare_parameter``. The merged
values are checked as the nodes check them (:class:`ParameterSpec` tables): a section
naming no node of the graph, a key the node does not declare (``/**`` may hold only the
keys every node declares), a wrong type or an out-of-range value is a
:class:`ParameterError` naming the file, the section and the key.
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from surface_following.graph.qos import OVERRIDE_PREFIX, override_refusal
from surface_following.params import settings
from surface_following.params.overrides import WILDCARD, overrides_document, overrides_yaml
from surface_following.params.parameters import (
    BUILTIN_PARAMETERS,
    ParameterError,
    ParameterSpec,
    ros_yaml,
)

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
    """The YAML mapping of one parameter file (values typed as rcl types them), or
    ParameterError (missing, unreadable, not YAML, not a mapping)."""
    try:
        document = ros_yaml(Path(path).read_text(encoding="utf-8"))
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
    """The sections of parameter documents ``(document, source)`` merged in order as rcl
    merges parameter files (module docstring, step 1)."""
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
            for key, value in flattened(parameters):
                sections.setdefault(section, {})[key] = (value, where)
    return sections


def flattened(parameters: Mapping, prefix: str = "") -> list[tuple[str, Any]]:
    """``(dotted key, value)`` of nested parameter mappings, as rcl reads them
    (``qos_overrides: {/ft_sensor/raw: {subscription: {depth: 10}}}`` is the key
    ``qos_overrides./ft_sensor/raw.subscription.depth``)."""
    pairs: list[tuple[str, Any]] = []
    for key, value in parameters.items():
        name = f"{prefix}{key}"
        pairs += flattened(value, f"{name}.") if isinstance(value, Mapping) else [(name, value)]
    return pairs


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
    """Each node's checked values: its defaults overlaid by every section that applies to
    it, in list order (module docstring, step 1). rclpy's own parameters are checked and
    left out."""
    result: dict[str, dict[str, Any]] = {}
    for node, table in settings.NODE_TABLES.items():
        specs = {spec.name: spec for spec in (*settings.SHARED, *table)}
        values = {spec.name: spec.default for spec in specs.values()}
        qos_overrides: dict[str, tuple[Any, str]] = {}
        for section, parameters in sections.items():
            target = node_of_section(section, "")
            if target not in (WILDCARD, node):
                continue
            for key, (value, where) in parameters.items():
                if key in BUILTIN_SPECS:
                    checked(BUILTIN_SPECS[key], node, value, where)
                elif key.startswith(OVERRIDE_PREFIX):
                    qos_overrides[key] = (value, where)
                elif key not in specs or (target == WILDCARD and key not in SHARED_NAMES):
                    raise unknown_key(key, target, where)
                else:
                    values[key] = checked(specs[key], node, value, where)
        for key, (value, where) in qos_overrides.items():
            if (refusal := override_refusal(key, value, values["pacing"])) is not None:
                raise ParameterError(f"{where}: node '{node}': {refusal}")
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


def resolve(
    param_files: Sequence[Path], overrides: Sequence[str] = ()
) -> dict[str, dict[str, Any]]:
    """Every node's checked values from the files and the ``key:=value`` overrides, the
    overrides merged last as the file ``bringup`` writes for them."""
    documents = [(read_document(path), str(path)) for path in param_files]
    documents.append((overrides_yaml(overrides), OVERRIDES))
    return node_values(merge(documents))


def graph_values(param_file: Path, overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The whole graph's values as one mapping (every table's keys): what the in-process
    engine runs with.

    ``overrides`` (``{key: value}``, values already read) are merged last like
    ``bringup -p``. The nodes must agree on the shared keys; each node's own keys are its.
    """
    pairs = [(key, value, f"{key}:={value!r}") for key, value in (overrides or {}).items()]
    documents = [(read_document(param_file), str(param_file))]
    documents.append((overrides_document(pairs), OVERRIDES))
    values = node_values(merge(documents))
    agree_on_shared(values)
    return {key: value for own in values.values() for key, value in own.items()}
