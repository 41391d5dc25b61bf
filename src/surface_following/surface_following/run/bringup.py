"""bringup: start the four nodes as processes, wait for the graph, run, stop cleanly.

The launch replacement (``ros2 launch`` is not available here). It starts ``arm_sim``,
``ft_sensor``, ``phase_supervisor`` and ``surface_controller`` through their executables
with the parameter file, configures the managed nodes (``arm_sim``, ``ft_sensor``: started
with ``autostart:=false``), waits until every expected publisher/subscriber pair has
matched, activates the managed nodes, calls ``/arm_sim/start``, waits for ``arm_sim`` to
finish the scenario, then stops the others (SIGINT, escalating to SIGTERM and SIGKILL
after a timeout). If a node exits early it stops the rest and exits non-zero, naming the
node and showing its last log lines; a node that reported a runtime fault (exit code 3: it
braked and kept answering) fails the run the same way once the scenario is over. The
supervisor's last phase decision (e.g. a SAFE_STOP and the limit that tripped) is printed
at the end.
"""

from __future__ import annotations

import argparse
import os
import shlex
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import rclpy
import yaml
from ament_index_python.packages import get_package_prefix, get_package_share_directory
from rclpy.exceptions import InvalidNamespaceException, InvalidTopicNameException
from rclpy.executors import ExternalShutdownException
from rclpy.qos import qos_profile_sensor_data
from rclpy.validate_namespace import validate_namespace
from rclpy.validate_topic_name import validate_topic_name
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from surface_following.graph import conversions, dds_profile, topics
from surface_following.graph.lifecycle import GOALS, LifecycleClient, LifecycleError
from surface_following.graph.match_report import MatchReporter, MatchReports
from surface_following.nodes.node_main import EXIT_RUNTIME_FAULT
from surface_following.params import settings
from surface_following.params.overrides import add_override_options, overrides_yaml, parse_override
from surface_following.params.parameters import ParameterError
from surface_following.run.isolation import DomainClaimError, choose_domain_id
from surface_following.run.procstats import ProcHistory, mapped_shm, remove_unmapped
from surface_following_core.phase import Phase

PACKAGE = "surface_following"
NODES = settings.NODE_NAMES

EXPECTED_MATCHES = topics.LOCKSTEP_MATCHES
# bringup drives the managed nodes' lifecycle and calls /arm_sim/start itself
MANAGED_ARGS = {name: ["-p", f"{settings.AUTOSTART}:=false"] for name in settings.MANAGED_NODES}
MANAGED_ARGS["arm_sim"] += ["-p", "start_when_matched:=false"]
PROGRESS = qos_profile_sensor_data  # best effort, depth 5: progress needs only the latest
PHASE_NAMES = {phase.value for phase in Phase}


class BringupError(RuntimeError):
    """The graph could not be formed or a node failed."""


def default_params_file() -> Path:
    return Path(get_package_share_directory(PACKAGE)) / "config" / "paper.yaml"


@dataclass
class Child:
    """One node process and its log file."""

    name: str
    process: subprocess.Popen
    log_path: Path
    log_file: object = field(repr=False)

    def tail(self, lines: int = 15) -> str:
        if not self.log_file.closed:
            self.log_file.flush()
        text = self.log_path.read_text(errors="replace").splitlines()
        return "\n".join(text[-lines:])


def executable(name: str) -> Path:
    return Path(get_package_prefix(PACKAGE)) / "lib" / PACKAGE / name


def composed_args(extra: dict[str, list[str]], log_dir: Path) -> list[str]:
    """The container's arguments for per-node ``-p key:=value`` arguments: a parameter file
    with one section per node (a ``-p`` on the container's command line would reach all
    four nodes)."""
    document: dict[str, dict] = {}
    for name, arguments in extra.items():
        pairs = list(zip(arguments[::2], arguments[1::2], strict=False))
        if len(arguments) % 2 or any(flag != "-p" for flag, _ in pairs):
            raise BringupError(f"composed: only -p arguments can go to one node, not {arguments}")
        for _, text in pairs:
            key, value = parse_override(text)
            document.setdefault(name, {"ros__parameters": {}})["ros__parameters"][key] = value
    if not document:
        return []
    path = log_dir / "composed_node_args.yaml"
    path.write_text(yaml.safe_dump(document))
    return ["--params-file", str(path)]


def start_nodes(
    param_files: Sequence[Path],
    log_dir: Path,
    extra: dict[str, list[str]],
    composed: bool = False,
    prefixes: dict[str, list[str]] | None = None,
    naming: Sequence[str] = (),
) -> list:
    """One process per node, or with ``composed`` the four in one ``container`` process.

    ``prefixes[name]`` goes before that node's command (as launch's ``prefix``): e.g.
    ``ip netns exec arm`` or ``ssh arm-pc`` to start it on another host. ``naming``
    (``-r`` rules, :func:`naming_args`) goes to every node.
    """
    children = []
    for name in ("container",) if composed else NODES:
        command = [*(prefixes or {}).get(name, []), str(executable(name)), "--ros-args"]
        for path in param_files:
            command += ["--params-file", str(path)]
        command += naming
        command += composed_args(extra, log_dir) if composed else extra.get(name, [])
        log_path = log_dir / f"{name}.log"
        log_file = open(log_path, "w", encoding="utf-8")  # noqa: SIM115 - closed in stop()
        process = subprocess.Popen(
            command, stdout=log_file, stderr=subprocess.STDOUT, start_new_session=True
        )
        children.append(Child(name, process, log_path, log_file))
    return children


def first_dead(children: Sequence[Child]) -> Child | None:
    return next((c for c in children if c.process.poll() is not None), None)


def stop(children: Sequence[Child], timeout_s: float = 5.0) -> None:
    """SIGINT every live child, then SIGTERM, then SIGKILL, each after ``timeout_s``."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        alive = [c for c in children if c.process.poll() is None]
        for child in alive:
            child.process.send_signal(sig)
        deadline = time.monotonic() + timeout_s
        while alive and time.monotonic() < deadline:
            alive = [c for c in alive if c.process.poll() is None]
            time.sleep(0.02)
        if not alive:
            break
    for child in children:
        child.log_file.close()


def exit_description(returncode: int) -> str:
    """``code 3`` or ``signal SIGKILL`` (Popen reports a signal as a negative code)."""
    if returncode < 0:
        try:
            return f"signal {signal.Signals(-returncode).name}"
        except ValueError:
            return f"signal {-returncode}"
    return f"code {returncode}"


def faults(children: Sequence[Child]) -> BringupError | None:
    """The error naming every stopped node that reported a runtime fault (exit code 3)."""
    faulted = [c for c in children if c.process.returncode == EXIT_RUNTIME_FAULT]
    if not faulted:
        return None
    parts = [f"node '{c.name}' reported a runtime fault and braked:\n{c.tail()}" for c in faulted]
    return BringupError("\n".join(parts))


def last_phase(log_path: Path) -> str | None:
    """The supervisor's last logged phase decision (``PHASE: reason``), if any."""
    if not log_path.is_file():
        return None
    last = None
    for line in log_path.read_text(errors="replace").splitlines():
        _, marker, text = line.partition("[phase_supervisor]: ")
        if marker and text.split(":", 1)[0] in PHASE_NAMES:
            last = text
    return last


def failure(child: Child) -> BringupError:
    return BringupError(
        f"node '{child.name}' exited early ({exit_description(child.process.returncode)}); "
        f"its last log lines:\n{child.tail()}"
    )


@dataclass(frozen=True)
class GraphRun:
    """What one run cost: wall time from start to arm_sim's exit, sim time reached, and
    each process's CPU and memory (``procstats.ProcHistory.summary``)."""

    wall_s: float
    sim_s: float
    processes: tuple[dict, ...]

    @property
    def real_time_factor(self) -> float:
        return self.sim_s / self.wall_s if self.wall_s > 0 else 0.0


def transition(
    managed: dict[str, LifecycleClient], label: str, timeout_s: float, children: Sequence[Child]
) -> None:
    """Take every managed node (name → client) through transition ``label``, in order.

    Raises:
        BringupError: a node did not reach the state (with its process's last log lines:
            a failed configure logs why), or did not answer.
    """
    for name, client in managed.items():
        try:
            client.wait_for_services(timeout_s)
            reached = client.change(label, timeout_s)
        except LifecycleError as error:
            raise BringupError(str(error)) from error
        if reached != GOALS[label]:
            child = next(c for c in children if c.name in (name, "container"))
            raise BringupError(
                f"{client.target}: {label} left it {reached}; the last log lines of "
                f"'{child.name}':\n{child.tail()}"
            )


def run_graph(
    param_files: Sequence[Path],
    log_dir: Path,
    expected: dict[str, tuple[int, int]] | None = None,
    match_timeout_s: float = 30.0,
    run_timeout_s: float = 3600.0,
    extra_args: dict[str, list[str]] | None = None,
    progress: Callable[[int], None] | None = None,
    watched: Sequence[Child] = (),
    shm_seen: set[str] | None = None,
    reporters: Sequence[str] = (),
    composed: bool = False,
    prefixes: dict[str, list[str]] | None = None,
    naming: Sequence[str] = (),
) -> GraphRun:
    """Form the graph, start the scenario, wait until arm_sim finishes; stop everything.

    ``progress(sim_time_ns)`` is called about every 50 ms while the run goes on. The run
    starts when the discovery counts reach ``expected`` and every node, every ``watched``
    process (a recorder) and every named extra ``reporters`` (a test probe) has reported all
    its endpoints matched (``matching``). ``watched`` processes are not stopped here, but
    their death fails the run like a node's. Any death is noticed within about 50 ms.
    With ``composed`` the four nodes run in one ``container`` process (one executor);
    ``prefixes`` start a node's process through another command (``start_nodes``).
    ``naming``: ``-r`` rules (namespace, remappings) given to every node and to bringup's
    own node, through which the start gate's names and the start service are resolved.
    When the nodes have stopped, the ``/dev/shm`` files they mapped and no live process
    maps any more are removed; their names are added to ``shm_seen`` (the caller removes a
    watched process's after stopping it, with ``procstats.remove_unmapped``).
    """
    extra = {
        name: [*MANAGED_ARGS.get(name, []), *args] for name, args in (extra_args or {}).items()
    }
    extra = {**MANAGED_ARGS, **extra}
    dds_profile.apply_default()  # before the children start: they inherit it
    children = start_nodes(param_files, log_dir, extra, composed, prefixes, naming)
    everyone = [*children, *watched]
    histories = [ProcHistory(c.name, c.process.pid) for c in everyone]
    rclpy.init(args=[])
    cli_args = ["--ros-args", *naming] if naming else None
    node = rclpy.create_node("bringup", cli_args=cli_args, start_parameter_services=False)
    expected = topics.resolved_gate(node, {**EXPECTED_MATCHES, **(expected or {})})
    start_service = node.resolve_service_name(topics.relative(topics.START_SERVICE))
    sim_time_ns = [0]

    clock_seen = [False]  # arm_sim publishes /clock from step 0: the run has started

    def on_clock(message: Clock) -> None:
        sim_time_ns[0] = conversions.from_time(message.clock)
        clock_seen[0] = True

    node.create_subscription(Clock, topics.CLOCK, on_clock, PROGRESS)
    # bringup's own readers (the /clock progress) count like any reporter's
    reports = MatchReports(node, own=MatchReporter(node))

    def spin_watching(seconds: float) -> None:
        """bringup's callbacks for ``seconds``; a dead child fails the run at once."""
        if (dead := first_dead(everyone)) is not None:
            raise failure(dead)
        rclpy.spin_once(node, timeout_sec=seconds)

    managed = {name: LifecycleClient(node, name, spin_watching) for name in settings.MANAGED_NODES}
    required = [*(NODES if composed else ()), *(c.name for c in everyone), *reporters]
    if composed:
        required.remove("container")
    try:
        transition(managed, "configure", match_timeout_s, children)
        deadline = time.monotonic() + match_timeout_s
        while missing := (
            topics.missing_matches(node, expected) or reports.missing(required, expected)
        ):
            if (dead := first_dead(everyone)) is not None:
                raise failure(dead)
            if time.monotonic() > deadline:
                raise BringupError(f"graph did not match in {match_timeout_s} s: {missing}")
            for history in histories:
                history.shm |= mapped_shm(history.pid)
            rclpy.spin_once(node, timeout_sec=0.05)
        transition(managed, "activate", match_timeout_s, children)
        client = node.create_client(Trigger, start_service)
        if not client.wait_for_service(timeout_sec=match_timeout_s):
            raise BringupError(f"service {start_service} did not appear")
        # The reply can be lost although the call was served: Fast DDS's rmw drops a response
        # when the client's reply reader has not matched yet ("failed to send response",
        # seen with both cores loaded). A /clock message says the run began all the same.
        future = client.call_async(Trigger.Request())
        deadline = time.monotonic() + match_timeout_s
        while not future.done() and not clock_seen[0] and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        refused = future.done() and not future.result().success
        if refused or not (future.done() or clock_seen[0]):
            raise BringupError(f"{start_service} refused or unanswered: {future.result()}")
        arm_sim = children[0]
        started = time.monotonic()
        deadline = started + run_timeout_s
        while arm_sim.process.poll() is None:
            now = time.monotonic()
            for history in histories:
                history.sample(now - started)
            dead = first_dead(everyone[1:])
            if dead is not None:
                raise failure(dead)
            if now > deadline:
                raise BringupError(f"the run did not finish in {run_timeout_s} s")
            rclpy.spin_once(node, timeout_sec=0.05)
            if progress is not None:
                progress(sim_time_ns[0])
        wall_s = time.monotonic() - started
        if arm_sim.process.returncode not in (0, EXIT_RUNTIME_FAULT if composed else 0):
            raise failure(arm_sim)
        stop(children)
        if (error := faults(children if composed else children[1:])) is not None:
            raise error
        return GraphRun(
            wall_s=wall_s,
            sim_s=sim_time_ns[0] / 1e9,
            processes=tuple(h.summary(wall_s) for h in histories),
        )
    finally:
        own = mapped_shm(os.getpid())
        node.destroy_node()
        rclpy.try_shutdown()
        stop(children)
        seen = own.union(*(h.shm for h in histories))
        remove_unmapped(seen)
        if shm_seen is not None:
            shm_seen |= seen


def add_pacing_option(parser: argparse.ArgumentParser) -> None:
    """``--pacing {lockstep,wall}``, shared by bringup and experiment."""
    parser.add_argument(
        "--pacing",
        choices=("lockstep", "wall"),
        default=None,
        help="wall: arm_sim steps on wall time at the servo rate, commands have deadlines "
        "(docs/hardware.md); default: the parameter files' pacing (lockstep)",
    )


def pacing_overrides(pacing: str | None) -> list[str]:
    """The ``-p`` override a ``--pacing`` option stands for (none if not given)."""
    return [] if pacing is None else [f"pacing:={pacing}"]


def parse_prefixes(texts: Sequence[str], composed: bool = False) -> dict[str, list[str]]:
    """``NODE=COMMAND`` texts as node → command words (COMMAND split as a shell would)."""
    known = ("container",) if composed else NODES
    prefixes: dict[str, list[str]] = {}
    for text in texts:
        name, equals, command = text.partition("=")
        if not equals or name not in known or not shlex.split(command):
            raise BringupError(
                f"--prefix {text!r}: expected NODE=COMMAND with NODE one of {list(known)}"
            )
        prefixes[name] = shlex.split(command)
    return prefixes


def add_wait_ready_option(parser: argparse.ArgumentParser) -> None:
    """``--wait-ready NODE`` (repeatable): ``run_graph``'s ``reporters``."""
    parser.add_argument(
        "--wait-ready",
        action="append",
        default=[],
        metavar="NODE",
        help="also wait for NODE's report that all its endpoints matched (a probe) before start",
    )


def add_naming_options(parser: argparse.ArgumentParser) -> None:
    """``--namespace`` and ``--remap``, shared by bringup and experiment."""
    parser.add_argument(
        "--namespace",
        default=None,
        metavar="NS",
        help="run every node in namespace NS (e.g. /robot1): its topics become NS/... "
        "(/clock stays global; docs/interfaces.md)",
    )
    parser.add_argument(
        "--remap",
        action="append",
        default=[],
        metavar="FROM:=TO",
        help="a remapping rule given to every node, e.g. /ft_sensor/raw:=/driver/ft/raw",
    )


def naming_args(namespace: str | None, remaps: Sequence[str]) -> list[str]:
    """``--ros-args`` words for a namespace and remapping rules, checked first: a bad name
    is a BringupError naming it, not a node that dies at start."""
    words = []
    if namespace is not None:
        try:
            validate_namespace(namespace)
        except InvalidNamespaceException as error:
            raise BringupError(f"--namespace {namespace!r}: {error}") from None
        words += ["-r", f"__ns:={namespace}"]
    for rule in remaps:
        source, sep, target = rule.partition(":=")
        try:
            if not sep:
                raise BringupError(f"--remap {rule!r}: expected FROM:=TO")
            validate_topic_name(source)
            validate_topic_name(target)
        except InvalidTopicNameException as error:
            raise BringupError(f"--remap {rule!r}: {error}") from None
        words += ["-r", rule]
    return words


def resolved_names(naming: Sequence[str], names: Sequence[str]) -> dict[str, str]:
    """Contract path → the name the graph's nodes resolve it to with ``naming`` (the same
    rules on a short-lived node of a context of its own)."""
    if not naming:
        return {name: name for name in names}
    context = rclpy.Context()
    rclpy.init(context=context, args=[])
    try:
        node = rclpy.create_node(
            "naming",
            context=context,
            cli_args=["--ros-args", *naming],
            start_parameter_services=False,
        )
        try:
            return {name: topics.resolved(node, name) for name in names}
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def extra_subscribers(topic_names: Sequence[str]) -> dict[str, tuple[int, int]]:
    """Expected matches raised by one subscriber per listed topic."""
    expected: dict[str, tuple[int, int]] = {}
    for topic in topic_names:
        publishers, subscribers = expected.get(topic, EXPECTED_MATCHES.get(topic, (1, 0)))
        expected[topic] = (publishers, subscribers + 1)
    return expected


def main(args: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bringup", description=__doc__.splitlines()[0])
    add_override_options(parser)
    parser.add_argument("--log-dir", type=Path, default=None, help="where node logs go")
    parser.add_argument(
        "--domain-id",
        type=int,
        default=None,
        help="run in this ROS domain (default: $ROS_DOMAIN_ID, else a free one is claimed; "
        "docs/architecture.md)",
    )
    parser.add_argument(
        "--wait-subscriber",
        action="append",
        default=[],
        metavar="TOPIC",
        help="also wait for one more subscriber on TOPIC (a recorder, a probe) before start",
    )
    add_wait_ready_option(parser)
    parser.add_argument(
        "--composed",
        action="store_true",
        help="the four nodes in one process with one executor (the container executable)",
    )
    parser.add_argument(
        "--prefix",
        action="append",
        default=[],
        metavar="NODE=COMMAND",
        help="start NODE through COMMAND, e.g. arm_sim='ip netns exec arm' (docs/hardware.md)",
    )
    add_pacing_option(parser)
    add_naming_options(parser)
    options = parser.parse_args(args)
    options.param += pacing_overrides(options.pacing)
    try:
        naming = naming_args(options.namespace, options.remap)
        params = options.params_file or default_params_file()
        if not params.is_file():
            raise ParameterError(f"parameter file {params} does not exist")
        from surface_following.params import preflight

        preflight.check([params], options.param)  # a bad configuration starts no node
        domain = choose_domain_id(options.domain_id)
        log_dir = options.log_dir or Path(tempfile.mkdtemp(prefix="surface_following-"))
        log_dir.mkdir(parents=True, exist_ok=True)
        files = [params]
        document = overrides_yaml(options.param)
        if document:
            override_path = log_dir / "overrides.yaml"
            override_path.write_text(yaml.safe_dump(document))
            files.append(override_path)
        print(f"bringup: ROS_DOMAIN_ID={domain}, logs in {log_dir}", flush=True)
        run_graph(
            files,
            log_dir,
            expected=extra_subscribers(options.wait_subscriber),
            reporters=options.wait_ready,
            composed=options.composed,
            prefixes=parse_prefixes(options.prefix, options.composed),
            naming=naming,
        )
    except (ParameterError, BringupError, DomainClaimError) as error:
        print(f"bringup: error: {error}", file=sys.stderr)
        return 1
    except (KeyboardInterrupt, ExternalShutdownException):  # SIGINT, or SIGTERM through rclpy
        print("bringup: stopped by a signal; the nodes were stopped", file=sys.stderr)
        return 130
    phase = last_phase(log_dir / ("container.log" if options.composed else "phase_supervisor.log"))
    if phase is not None:
        print(f"bringup: last phase decision: {phase}", flush=True)
    print("bringup: run complete", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
