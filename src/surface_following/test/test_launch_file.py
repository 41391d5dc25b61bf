"""launch/paper.launch.py starts what exists, with what the nodes declare.

``launch`` and ``launch_ros`` are not installable here, so the file is read with ``ast``:
every executable it names is installed where ``ros2 launch`` looks, every parameter file it
names is in the installed share, the node names are the contract's, and every launch
argument reaches a parameter that its node declares. What each node then gets is worked out
as launch_ros would hand it over (one more parameter file per node, filed under the node's
full name when it has a namespace, else under ``/**``) and merged as rcl merges parameter
files (:mod:`surface_following.params.merge`, checked against rclpy in its own tests). Each
check is shown to fail on a copy of the file with one mistake in it. Where ``launch`` is
importable (a Jazzy install) the file is also loaded with the launch API.
"""

from __future__ import annotations

import ast
import copy
import importlib.util
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import rclpy
import yaml
from ament_index_python.packages import get_package_prefix, get_package_share_directory
from rclpy.node import Node

from surface_following.graph import contract
from surface_following.params import merge, settings
from surface_following.params.parameters import ParameterError, ParameterSpec

PACKAGE = "surface_following"
LAUNCH_FILE = Path(__file__).resolve().parents[1] / "launch" / "paper.launch.py"
SOURCE = LAUNCH_FILE.read_text(encoding="utf-8")
VALUE_TYPES = {"float": float, "int": int, "str": str}  # launch converts with type(text)
NODE_ACTIONS = frozenset({"Node", "LifecycleNode"})  # launch_ros's actions that start a node


class UnreadableLaunchFileError(Exception):
    """Something of the launch file that the static reading cannot follow."""


@dataclass
class LaunchNode:
    """One ``Node(...)`` action as written: its keywords, parameter files and overrides."""

    package: Any
    executable: Any
    name: Any
    namespace: Any
    action: str = "Node"  # or LifecycleNode
    files: list[ast.expr] = field(default_factory=list)
    overrides: dict[str, ast.expr] = field(default_factory=dict)


@dataclass
class LaunchArgument:
    """One ``DeclareLaunchArgument(...)``: its name, default expression and choices."""

    name: str
    default: ast.expr | None
    choices: list[str] | None


class LaunchFileReader:
    """The file's Node actions and launch arguments, names resolved to what they hold."""

    def __init__(self, source: str) -> None:
        tree = ast.parse(source)
        self.assigned: dict[str, ast.expr] = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.Assign) and len(node.targets) == 1:
                target = node.targets[0]
                if isinstance(target, ast.Name):
                    self.assigned[target.id] = node.value
        calls = [node for node in ast.walk(tree) if isinstance(node, ast.Call)]
        self.nodes = [self._node(call) for call in node_calls(tree)]
        self.arguments = {
            argument.name: argument
            for argument in (
                self._argument(call) for call in calls if _called(call) == "DeclareLaunchArgument"
            )
        }

    def resolve(self, expr: ast.expr) -> ast.expr:
        """``expr`` with a variable replaced by the expression assigned to it."""
        while isinstance(expr, ast.Name) and expr.id in self.assigned:
            expr = self.assigned[expr.id]
        return expr

    def literal(self, expr: ast.expr | None) -> Any:
        return None if expr is None else ast.literal_eval(self.resolve(expr))

    def default_text(self, argument: LaunchArgument) -> str:
        """An argument's default as launch gives it: a string, or a file of a share."""
        if argument.default is None:
            raise UnreadableLaunchFileError(f"launch argument {argument.name!r} has no default")
        expr = self.resolve(argument.default)
        return expr.value if isinstance(expr, ast.Constant) else str(self.share_file(expr))

    def _node(self, call: ast.Call) -> LaunchNode:
        keywords = {k.arg: k.value for k in call.keywords}
        node = LaunchNode(
            *(self.literal(keywords.get(key)) for key in ("package", "executable", "name")),
            namespace=self.literal(keywords.get("namespace")),
            action=_called(call),
        )
        parameters = self.resolve(keywords.get("parameters", ast.List(elts=[])))
        if not isinstance(parameters, ast.List):
            raise UnreadableLaunchFileError(f"line {call.lineno}: parameters is not a list")
        for element in parameters.elts:
            if isinstance(self.resolve(element), ast.Dict):
                node.overrides.update(self.entries(element))
            else:
                node.files.append(self.resolve(element))
        return node

    def entries(self, expr: ast.expr) -> dict[str, ast.expr]:
        """The ``key: value`` entries of a dictionary display, ``**`` merges followed."""
        expr = self.resolve(expr)
        if not isinstance(expr, ast.Dict):
            raise UnreadableLaunchFileError(
                f"line {expr.lineno}: expected a dictionary of parameters"
            )
        entries: dict[str, ast.expr] = {}
        for key, value in zip(expr.keys, expr.values, strict=True):
            if key is None:
                entries.update(self.entries(value))
            else:
                entries[ast.literal_eval(key)] = value
        return entries

    def _argument(self, call: ast.Call) -> LaunchArgument:
        keywords = {k.arg: k.value for k in call.keywords}
        name = call.args[0] if call.args else keywords["name"]
        return LaunchArgument(
            ast.literal_eval(name),
            keywords.get("default_value"),
            self.literal(keywords.get("choices")),
        )

    def share_file(self, expr: ast.expr) -> Path:
        """The path ``os.path.join(get_package_share_directory(PKG), *parts)`` names."""
        expr = self.resolve(expr)
        if (
            isinstance(expr, ast.Call)
            and _called(expr) == "join"
            and expr.args
            and isinstance(expr.args[0], ast.Call)
            and _called(expr.args[0]) == "get_package_share_directory"
        ):
            package = self.literal(expr.args[0].args[0])
            parts = [self.literal(part) for part in expr.args[1:]]
            return Path(get_package_share_directory(package), *parts)
        raise UnreadableLaunchFileError(f"line {expr.lineno}: not a file of an installed share")

    def launch_configuration(self, expr: ast.expr) -> tuple[str, type | None] | None:
        """``(argument, value_type)`` of ``LaunchConfiguration(arg)``, bare or inside
        ``ParameterValue(..., value_type=T)``; None for anything else."""
        expr = self.resolve(expr)
        if not isinstance(expr, ast.Call):
            return None
        if _called(expr) == "LaunchConfiguration":
            return self.literal(expr.args[0]), None
        if _called(expr) == "ParameterValue":
            inner = self.launch_configuration(expr.args[0])
            value_type = {k.arg: k.value for k in expr.keywords}.get("value_type")
            if inner is not None and isinstance(value_type, ast.Name):
                if value_type.id not in VALUE_TYPES:
                    raise UnreadableLaunchFileError(
                        f"line {expr.lineno}: value_type {value_type.id}"
                    )
                return inner[0], VALUE_TYPES[value_type.id]
            return inner
        return None


class _Bind(ast.NodeTransformer):
    """Replaces a loop variable by one of its values."""

    def __init__(self, name: str, value: Any) -> None:
        self.name, self.value = name, value

    def visit_Name(self, node: ast.Name) -> ast.expr:
        return ast.Constant(self.value) if node.id == self.name else node


def node_calls(tree: ast.AST) -> list[ast.Call]:
    """Every ``Node(...)`` call; one written in ``(Node(...) for name in (literals))`` is
    taken once per value, with ``name`` bound to it."""
    expanded: list[ast.Call] = []
    looped: set[int] = set()
    for comp in ast.walk(tree):
        if (
            isinstance(comp, ast.ListComp | ast.GeneratorExp)
            and isinstance(comp.elt, ast.Call)
            and _called(comp.elt) in NODE_ACTIONS
        ):
            (loop,) = comp.generators
            if not isinstance(loop.target, ast.Name):
                raise UnreadableLaunchFileError(f"line {comp.lineno}: a loop over a tuple")
            for value in ast.literal_eval(loop.iter):
                expanded.append(_Bind(loop.target.id, value).visit(copy.deepcopy(comp.elt)))
            looped.add(id(comp.elt))
    plain = [
        node
        for node in ast.walk(tree)
        if isinstance(node, ast.Call) and _called(node) in NODE_ACTIONS and id(node) not in looped
    ]
    return plain + expanded


def _called(call: ast.Call) -> str:
    func = call.func
    return func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")


def declared(node: str) -> dict[str, ParameterSpec]:
    """The parameters ``node`` declares: the shared table and its own."""
    return {spec.name: spec for spec in (*settings.SHARED, *settings.NODE_TABLES[node])}


def typed(text: str, value_type: type | None) -> Any:
    """A launch argument's text as launch_ros hands it to the node: converted to
    ``value_type``, else read by YAML rules."""
    return yaml.safe_load(text) if value_type is None else value_type(text)


def spec_of(name: str) -> ParameterSpec | None:
    """The spec of a parameter any node declares (a shared one is the same in every node)."""
    return next((declared(node)[name] for node in contract.NODES if name in declared(node)), None)


def structure_problems(reader: LaunchFileReader) -> list[str]:
    """Executables, node names, namespaces, files and overridden keys against the package."""
    problems = []
    names = [node.name for node in reader.nodes]
    if sorted(map(str, names)) != sorted(contract.NODES):
        problems.append(f"node names {names} are not the contract's {list(contract.NODES)}")
    scripts = Path(get_package_prefix(PACKAGE)) / "lib" / PACKAGE
    for node in reader.nodes:
        if node.package != PACKAGE:
            problems.append(f"node {node.name}: package {node.package!r}, not {PACKAGE!r}")
        if not (scripts / str(node.executable)).is_file():
            problems.append(f"node {node.name}: no executable {node.executable!r} in {scripts}")
        elif node.executable != node.name:  # contract.NODES: ros2 run names and node names
            problems.append(f"node {node.name} runs executable {node.executable!r}")
        action = "LifecycleNode" if node.name in settings.MANAGED_NODES else "Node"
        if node.action != action:
            problems.append(f"node {node.name}: started by {node.action}, not {action}")
        if node.namespace != "":
            problems.append(
                f"node {node.name}: namespace {node.namespace!r}: without namespace='' "
                "launch_ros files its parameters under /**, below paper.yaml's node sections"
            )
        for expr in node.files:
            used = reader.launch_configuration(expr)
            if used is not None and used[0] not in reader.arguments:
                problems.append(f"node {node.name}: file from undeclared argument {used[0]!r}")
                continue
            path = Path(
                reader.default_text(reader.arguments[used[0]]) if used else reader.share_file(expr)
            )
            if not path.is_file():
                problems.append(f"node {node.name}: no file {path}")
        for key, expr in node.overrides.items():
            problems += override_problems(reader, node, key, expr)
    return problems


def override_problems(
    reader: LaunchFileReader, node: LaunchNode, key: str, expr: ast.expr
) -> list[str]:
    """One entry of a node's dictionary: a parameter it declares, from the argument of the
    same name, of the parameter's type."""
    spec = declared(node.name).get(key) if node.name in settings.NODE_TABLES else None
    if spec is None:
        return [f"node {node.name} does not declare parameter {key!r}"]
    used = reader.launch_configuration(expr)
    if used is None:
        return []
    if used[0] not in reader.arguments:
        return [f"node {node.name}: {key} takes undeclared argument {used[0]!r}"]
    if used[0] != key:
        return [f"node {node.name}: parameter {key} takes argument {used[0]!r}"]
    if used[1] not in (None, spec.kind):
        return [f"node {node.name}: {key} is a {spec.kind.__name__}, not {used[1].__name__}"]
    return []


def receivers(reader: LaunchFileReader) -> dict[str, list[str]]:
    """Launch argument → the nodes it is passed to (as a file or a parameter)."""
    found: dict[str, list[str]] = {name: [] for name in reader.arguments}
    for node in reader.nodes:
        for expr in [*node.files, *node.overrides.values()]:
            used = reader.launch_configuration(expr)
            if used is not None:
                found[used[0]].append(node.name)
    return found


def argument_problems(reader: LaunchFileReader) -> list[str]:
    """Each launch argument is passed on; a parameter's choices and default are its
    node's; a shared parameter goes to every node."""
    problems = []
    paper = merge.resolve([default_paper_yaml()])
    for name, nodes in receivers(reader).items():
        argument = reader.arguments[name]
        spec = spec_of(name)
        if not nodes:
            problems.append(f"launch argument {name!r} is passed to no node")
        if spec is None:
            continue  # a parameter file: structure_problems checked its default exists
        if name in merge.SHARED_NAMES and sorted(nodes) != sorted(contract.NODES):
            problems.append(f"shared parameter {name!r} goes only to {nodes}")
        if sorted(argument.choices or ()) != sorted(spec.choices or ()):
            problems.append(f"{name}: choices {argument.choices} are not {spec.choices}")
        default = typed(reader.default_text(argument), spec.kind)
        for node in nodes:
            if default != paper[node][name]:
                problems.append(
                    f"{name}: default {default!r} is not config/paper.yaml's "
                    f"{paper[node][name]!r} for {node}"
                )
    return problems


def default_paper_yaml() -> Path:
    """The installed config/paper.yaml (the launch file's and bringup's)."""
    return Path(get_package_share_directory(PACKAGE)) / "config" / "paper.yaml"


def launch_values(reader: LaunchFileReader, given: Mapping[str, str]) -> dict[str, dict]:
    """Each node's parameter values for ``ros2 launch ... name:=text`` (``given``): its
    parameter files, then its dictionary as the one more file launch_ros writes for it,
    filed under the node's full name (namespace ``""``, checked before)."""
    texts = {name: reader.default_text(argument) for name, argument in reader.arguments.items()}
    texts |= dict(given)
    values = {}
    for node in reader.nodes:
        documents = []
        for expr in node.files:
            used = reader.launch_configuration(expr)
            path = Path(texts[used[0]]) if used else reader.share_file(expr)
            documents.append((merge.read_document(path), str(path)))
        overrides = {}
        for key, expr in node.overrides.items():
            used = reader.launch_configuration(expr)
            overrides[key] = typed(texts[used[0]], used[1]) if used else reader.literal(expr)
        documents.append(({f"/{node.name}": {"ros__parameters": overrides}}, "launch"))
        values[node.name] = merge.node_values(merge.merge(documents))[node.name]
    return values


def other_text(spec: ParameterSpec) -> str:
    """A launch argument's text for a value of ``spec`` other than its default."""
    if spec.choices:
        return next(choice for choice in spec.choices if choice != spec.default)
    return str((spec.default + spec.high) / 2)


def value_problems(reader: LaunchFileReader) -> list[str]:
    """Without arguments each node gets what bringup gives it; with arguments, what
    bringup's ``-p`` of the same values gives it; arm_sim starts by itself."""
    problems = []
    try:
        by_default = launch_values(reader, {})
        expected = merge.resolve([default_paper_yaml()])
        for node, got in by_default.items():
            changed = {k: v for k, v in got.items() if v != expected[node][k]}
            if changed:
                problems.append(f"without arguments node {node} gets {changed}")
        given = {n: other_text(spec) for n in reader.arguments if (spec := spec_of(n))}
        expected = merge.resolve([default_paper_yaml()], [f"{n}:={t}" for n, t in given.items()])
        for node, got in launch_values(reader, given).items():
            for name in given:
                if name in got and got[name] != expected[node][name]:
                    problems.append(
                        f"node {node}: {name}:={given[name]} gives {got[name]!r}, "
                        f"not {expected[node][name]!r}"
                    )
        if by_default[contract.ARM_SIM].get("start_when_matched") is not True:
            problems.append("arm_sim waits for /arm_sim/start: under launch nobody calls it")
    except (ParameterError, ValueError) as error:
        problems.append(f"the nodes would refuse their parameters: {error}")
    return problems


def problems(source: str) -> list[str]:
    """Every problem found; the values are worked out only for a sound structure."""
    try:
        reader = LaunchFileReader(source)
        found = structure_problems(reader)
    except (UnreadableLaunchFileError, KeyError, ValueError) as error:
        return [f"cannot read the launch file: {error!r}"]
    return found or [*argument_problems(reader), *value_problems(reader)]


# --------------------------------------------------------------------------- static


def test_the_launch_file_names_what_is_installed_and_declared() -> None:
    assert problems(SOURCE) == []


def test_it_is_installed_in_the_package_share_where_ros2_launch_finds_it() -> None:
    installed = Path(get_package_share_directory(PACKAGE)) / "launch" / LAUNCH_FILE.name
    assert installed.read_text(encoding="utf-8") == SOURCE


def test_it_starts_the_contracts_four_nodes_with_three_parameter_arguments() -> None:
    reader = LaunchFileReader(SOURCE)
    assert sorted(node.name for node in reader.nodes) == sorted(contract.NODES)
    defaults = {name: reader.default_text(a) for name, a in reader.arguments.items()}
    assert defaults == {
        "zeta_mm": "0.0",
        "mode": "transition",
        "pacing": "lockstep",
        "params_file": str(default_paper_yaml()),
    }


ARM_SIM_NAMESPACE = 'name="arm_sim",\n                namespace="",'


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        ('executable="arm_sim"', 'executable="arm_simm"', "no executable 'arm_simm'"),
        ('("phase_supervisor",', '("phase_supervisr",', "not the contract's"),
        ("LifecycleNode(\n", "Node(\n", "arm_sim: started by Node, not LifecycleNode"),
        ("executable=name", 'executable="ft_sensor"', "runs executable 'ft_sensor'"),
        ('"config", "paper.yaml"', '"config", "paper.yml"', "no file"),
        ('"zeta_mm": ParameterValue', '"zeta_m": ParameterValue', "does not declare"),
        ('LaunchConfiguration("zeta_mm")', 'LaunchConfiguration("zeta")', "undeclared argument"),
        ("value_type=float", "value_type=int", "is a float, not int"),
        (ARM_SIM_NAMESPACE, 'name="arm_sim",', "namespace None"),
        ('default_value="0.0"', 'default_value="2.5"', "not config/paper.yaml's"),
        ('["lockstep", "wall"]', '["lockstep", "wall", "fast"]', "choices"),
        ('"start_when_matched": True', '"start_when_matched": False', "/arm_sim/start"),
        ("[paper_yaml, extra_params, task],\n", "[paper_yaml, extra_params],\n", "goes only"),
    ],
)
def test_each_check_fails_on_a_launch_file_with_that_mistake(
    old: str, new: str, expected: str
) -> None:
    assert old in SOURCE, f"the test's mistake {old!r} no longer matches the launch file"
    found = problems(SOURCE.replace(old, new, 1))
    assert any(expected in problem for problem in found), found


@pytest.mark.parametrize(("section", "zeta_mm"), [("/**", 0.0), ("/arm_sim", 2.5)])
def test_rclpy_ranks_a_later_wildcard_below_paper_yamls_node_section(
    tmp_path: Path, section: str, zeta_mm: float
) -> None:
    """Why every node has namespace="": launch_ros writes a node's dictionary as one more
    file, under ``/**`` without a namespace, else under the node's full name."""
    launch_file = tmp_path / "launch_params.yaml"
    launch_file.write_text(yaml.safe_dump({section: {"ros__parameters": {"zeta_mm": 2.5}}}))
    args = ["--ros-args", "-r", "__ns:=/", "--params-file", str(default_paper_yaml())]
    args += ["--params-file", str(launch_file)]
    context = rclpy.Context()
    rclpy.init(context=context, args=args)
    try:
        node = Node(
            "arm_sim",
            context=context,
            start_parameter_services=False,
            automatically_declare_parameters_from_overrides=True,
        )
        assert node.get_parameter("zeta_mm").value == zeta_mm
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


# --------------------------------------------------------------------------- launch API


@pytest.mark.skipif(
    importlib.util.find_spec("launch") is None or importlib.util.find_spec("launch_ros") is None,
    reason="launch/launch_ros are not installed on this machine (the ast checks stand in)",
)
def test_the_launch_api_loads_four_nodes_and_the_arguments_with_defaults() -> None:
    from launch import LaunchContext
    from launch.actions import DeclareLaunchArgument
    from launch.launch_description_sources import get_launch_description_from_python_launch_file
    from launch.utilities import perform_substitutions
    from launch_ros.actions import Node as LaunchRosNode

    description = get_launch_description_from_python_launch_file(str(LAUNCH_FILE))
    nodes = [e for e in description.entities if isinstance(e, LaunchRosNode)]
    assert sorted(n.node_executable for n in nodes) == sorted(contract.NODES)
    assert {n.node_package for n in nodes} == {PACKAGE}
    defaults = {
        a.name: perform_substitutions(LaunchContext(), a.default_value)
        for a in description.entities
        if isinstance(a, DeclareLaunchArgument)
    }
    assert defaults == {
        "zeta_mm": "0.0",
        "mode": "transition",
        "pacing": "lockstep",
        "params_file": str(default_paper_yaml()),
    }
