"""The graph across hosts: every node in its own network namespace, discovery over the subnet.

Each "host" is a network namespace with one veth interface on a bridge (the bridge lives in
a namespace of its own, so nothing touches the machine's own interfaces); the test creates
them and removes them. Fast DDS is limited to UDPv4 (``FASTDDS_BUILTIN_TRANSPORTS``), so the
messages really travel between the namespaces' interfaces instead of through shared memory,
and discovery is multicast on the bridge (``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``). bringup
runs on its own host and starts each node through ``--prefix NODE='ip netns exec HOST'``,
the way it would start it through ``ssh`` on a real arm's computer. The recorder, on one
more host, writes the run; its torques must equal the in-process loop's on every step.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from recording import start_recorder, stop_recorder
from sensor_msgs.msg import JointState
from test_graph_lockstep import TRANSITION_5MM, reference

from surface_following import bags
from surface_following.graph import conversions, topics
from surface_following.run.bringup import executable

SUBNET = "10.213.77"
HOSTS = ("arm_sim", "ft_sensor", "phase_supervisor", "surface_controller", "bringup", "record")
RUN_TIMEOUT_S = 600.0


def _ip(*words: str) -> None:
    subprocess.run(["ip", *words], check=True, capture_output=True, text=True, timeout=30)


class Hosts:
    """Network namespaces on one bridge, one per host; removed by :meth:`remove`."""

    def __init__(self, names: tuple[str, ...]) -> None:
        tag = f"sf{os.getpid()}"
        self.bridge = f"{tag}-br"
        self.namespaces = {name: f"{tag}-{i}" for i, name in enumerate(names)}
        self.addresses = {name: f"{SUBNET}.{i + 1}" for i, name in enumerate(names)}
        self.created: list[str] = []
        self._make(tag)

    def _make(self, tag: str) -> None:
        _ip("netns", "add", self.bridge)
        self.created.append(self.bridge)
        _ip("-n", self.bridge, "link", "add", "br0", "type", "bridge")
        _ip("-n", self.bridge, "link", "set", "br0", "up")
        for i, (name, namespace) in enumerate(self.namespaces.items()):
            _ip("netns", "add", namespace)
            self.created.append(namespace)
            veth = f"v{tag[2:]}{i}"[:15]
            _ip("link", "add", veth, "type", "veth", "peer", "name", "eth0", "netns", namespace)
            _ip("link", "set", veth, "netns", self.bridge)
            _ip("-n", self.bridge, "link", "set", veth, "master", "br0")
            _ip("-n", self.bridge, "link", "set", veth, "up")
            _ip("-n", namespace, "addr", "add", f"{self.addresses[name]}/24", "dev", "eth0")
            _ip("-n", namespace, "link", "set", "eth0", "up")
            _ip("-n", namespace, "link", "set", "lo", "up")
            # DDS discovery is multicast: route it onto the bridge
            _ip("-n", namespace, "route", "add", "224.0.0.0/4", "dev", "eth0")

    def prefix(self, name: str) -> list[str]:
        return ["ip", "netns", "exec", self.namespaces[name]]

    def remove(self) -> None:
        for namespace in reversed(self.created):
            pids = subprocess.run(
                ["ip", "netns", "pids", namespace], capture_output=True, text=True, check=False
            ).stdout.split()
            for pid in pids:
                with contextlib.suppress(ProcessLookupError):  # exited meanwhile
                    os.kill(int(pid), signal.SIGKILL)
            subprocess.run(["ip", "netns", "del", namespace], check=False, capture_output=True)


@pytest.fixture(scope="module")
def hosts() -> Iterator[Hosts]:
    made = Hosts(HOSTS)
    try:
        yield made
    finally:
        made.remove()
    left = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert not [ns for ns in made.created if ns in left.split()], left


def network_environment() -> dict[str, str]:
    return {
        **os.environ,
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
        "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4",
    }


@pytest.fixture(scope="module")
def recorded_across_hosts(hosts: Hosts, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The transition run at ζ = 5 mm with every node on its own host, recorded."""
    work = tmp_path_factory.mktemp("multihost")
    bag = work / "bag"
    env = network_environment()
    recorder = start_recorder(bag, work / "record.log", prefix=hosts.prefix("record"), env=env)
    command = [*hosts.prefix("bringup"), str(executable("bringup"))]
    command += ["--domain-id", os.environ["ROS_DOMAIN_ID"], "--log-dir", str(work / "logs")]
    command += ["--wait-ready", "record"]
    for topic in topics.GRAPH:
        command += ["--wait-subscriber", topic]
    for node in HOSTS[:4]:
        command += ["--prefix", f"{node}={' '.join(hosts.prefix(node))}"]
    for key, value in TRANSITION_5MM.items():
        command += ["-p", f"{key}:={value}"]
    try:
        result = subprocess.run(
            command, capture_output=True, text=True, env=env, timeout=RUN_TIMEOUT_S, check=False
        )
    finally:
        code = stop_recorder(recorder)
    assert result.returncode == 0, result.stdout + result.stderr
    assert code == 0, (work / "record.log").read_text()
    return bag


def test_each_node_runs_in_its_own_network_namespace(hosts: Hosts) -> None:
    inodes = {os.stat(f"/run/netns/{ns}").st_ino for ns in hosts.namespaces.values()}
    assert len(inodes) == len(HOSTS)
    assert os.stat("/proc/self/ns/net").st_ino not in inodes


def test_the_run_across_hosts_equals_the_in_process_loop_on_every_step(
    recorded_across_hosts: Path,
) -> None:
    commands = [
        deserialize_message(raw.data, JointState)
        for raw in bags.read_raw(recorded_across_hosts, [topics.JOINT_COMMANDS])
    ]
    stamps = np.array([conversions.from_time(m.header.stamp) for m in commands])
    torques = np.array([list(m.effort) for m in commands])
    arrays = reference(TRANSITION_5MM)
    np.testing.assert_array_equal(stamps, arrays["stamp_ns"])
    np.testing.assert_array_equal(torques, arrays["tau_nm"])
