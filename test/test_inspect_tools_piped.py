"""echo, hz and topics with their output in a pipe or a file, stopped by SIGINT or SIGTERM.

A user runs ``./sf hz /joint_states > file`` or ``./sf echo … | grep …``: every line must
reach the pipe or the file when it is printed, not at exit, and a signal must end the
tool the way its help says (exit 130 "interrupted", no traceback). The installed
executables (what ``./sf`` runs) are started against publishers in the test process, in
this session's own ROS domain (conftest), with ``PYTHONUNBUFFERED`` removed from their
environment (a user's shell does not set it), and signalled once their first line has
arrived.

Three topics. ``LATCHED`` holds a few messages and gets no more: echo receives them when
it subscribes, and they sit in its output buffer until exit unless it flushes them.
``TICK`` at 20 Hz gives hz a rate to print (a line a second, also too little to fill a
buffer). ``FLOOD``, sent back to back, keeps the tool busy with messages rather than
waiting in rclpy when the signal lands. With rclpy's own SIGTERM handler the
tool's next rclpy call then failed with ``RCLError: … context is not valid`` (a
traceback, exit 1), as ``timeout 12 ./sf hz /joint_states`` did on the 1 kHz topic.
"""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import IO

import pytest
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
from recording import wait_until
from spinner import Spinner
from std_msgs.msg import String

from surface_following.run.bringup import executable

LATCHED = "/inspect_piped/latched"
LATCHED_COUNT = 5
TICK = "/inspect_piped/tick"
FLOOD = "/inspect_piped/flood"
TICK_HZ = 20.0
TRANSIENT_LOCAL = QoSDurabilityPolicy.TRANSIENT_LOCAL
EXIT_INTERRUPTED = 130  # the inspection tools' documented code for an interruption
FIRST_LINE_TIMEOUT_S = 60.0  # failure guards only: discovery on a loaded machine
EXIT_TIMEOUT_S = 30.0
SIGNALS = {"SIGINT": signal.SIGINT, "SIGTERM": signal.SIGTERM}
TOOLS = ("echo", "hz")
QUIET_TOPIC = {"echo": LATCHED, "hz": TICK}  # too little output to fill a buffer
# lines to wait for: echo's documents of the latched messages (data, ---), hz's first report
EXPECTED = {"echo": 2 * LATCHED_COUNT, "hz": 1}


class Publishers:
    """``LATCHED`` (its ``LATCHED_COUNT`` messages), ``TICK`` and ``FLOOD`` (std_msgs/String
    "k", k = 0, 1, …; each from a thread)."""

    def __init__(self, node: Node) -> None:
        self.node = node
        latched = self.node.create_publisher(
            String, LATCHED, QoSProfile(depth=LATCHED_COUNT, durability=TRANSIENT_LOCAL)
        )
        for k in range(LATCHED_COUNT):
            latched.publish(String(data=str(k)))
        qos = QoSProfile(depth=1000, reliability=QoSReliabilityPolicy.RELIABLE)
        self._stop = threading.Event()
        self._threads = [
            threading.Thread(target=self._publish, args=(topic, qos, hz), daemon=True)
            for topic, hz in ((TICK, TICK_HZ), (FLOOD, None))
        ]
        for thread in self._threads:
            thread.start()

    def _publish(self, topic: str, qos: QoSProfile, rate_hz: float | None) -> None:
        """Publish on ``topic`` at ``rate_hz`` (an absolute schedule), or back to back."""
        publisher = self.node.create_publisher(String, topic, qos)
        start = time.monotonic()
        k = 0
        while not self._stop.is_set():
            publisher.publish(String(data=str(k)))
            k += 1
            if rate_hz is not None:
                self._stop.wait(max(0.0, start + k / rate_hz - time.monotonic()))

    def stop(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=5.0)


@pytest.fixture(scope="module")
def publishers() -> Iterator[Publishers]:
    spinner = Spinner()
    running = Publishers(spinner.node("inspect_piped_publisher"))
    try:
        yield running
    finally:
        running.stop()
        spinner.close()


class PipeReader:
    """Collects a pipe's lines in a thread; ``first_line`` is set when one has arrived."""

    def __init__(self, stream: IO[str]) -> None:
        self.lines: list[str] = []
        self.first_line = threading.Event()
        self._thread = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self._thread.start()

    def _read(self, stream: IO[str]) -> None:
        for line in stream:
            self.lines.append(line)
            self.first_line.set()

    def join(self) -> list[str]:
        self._thread.join(timeout=EXIT_TIMEOUT_S)
        return list(self.lines)


def start(arguments: list[str], stdout: int | IO[str]) -> subprocess.Popen:
    """The installed executable ``arguments[0]`` with the rest, as a user's shell starts it."""
    name, *rest = arguments
    env = {key: value for key, value in os.environ.items() if key != "PYTHONUNBUFFERED"}
    return subprocess.Popen(
        [str(executable(name)), *rest], stdout=stdout, stderr=subprocess.PIPE, text=True, env=env
    )


def streaming(tool: str, topic: str) -> list[str]:
    return [tool, topic, "--timeout", "30"]


def stop(process: subprocess.Popen, signum: int) -> tuple[int, str]:
    """Send ``signum`` and wait; returns the exit code and stderr."""
    process.send_signal(signum)
    try:
        _, stderr = process.communicate(timeout=EXIT_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        process.kill()
        _, stderr = process.communicate()
        pytest.fail(f"{process.args[0]} did not exit within {EXIT_TIMEOUT_S} s of the signal")
    return process.returncode, stderr


def run_piped(
    tool: str, topic: str, signum: int, lines_before: int = 1
) -> tuple[int, list[str], str]:
    """Start ``tool`` on ``topic`` into a pipe, signal it once ``lines_before`` lines have
    arrived; returns the exit code, every line and stderr."""
    process = start(streaming(tool, topic), subprocess.PIPE)
    reader = PipeReader(process.stdout)
    arrived = reader.first_line.wait(timeout=FIRST_LINE_TIMEOUT_S) and wait_until(
        lambda: len(reader.lines) >= lines_before, FIRST_LINE_TIMEOUT_S, 0.05
    )
    code, stderr = stop(process, signum)
    lines = reader.join()
    assert arrived, f"{tool}: {len(lines)} line(s) reached the pipe, not {lines_before}; {stderr}"
    return code, lines, stderr


def check_output(tool: str, lines: list[str]) -> None:
    """What a tool printed is whole: echo's YAML documents end with ``---``, hz's lines
    are its statistics."""
    assert lines, tool
    assert all(line.endswith("\n") for line in lines), lines[-1:]
    if tool == "echo":
        assert lines[0].startswith("data: "), lines[0]
        assert lines[-1] == "---\n", lines[-3:]
    else:
        for line in lines:
            assert line == "no new messages\n" or line.startswith(("average rate: ", "\tmin: "))


@pytest.mark.parametrize("tool", TOOLS)
def test_each_line_reaches_a_pipe_while_the_tool_runs(publishers: Publishers, tool: str) -> None:
    code, lines, stderr = run_piped(tool, QUIET_TOPIC[tool], signal.SIGINT, EXPECTED[tool])
    assert code == EXIT_INTERRUPTED, stderr
    assert "Traceback" not in stderr, stderr
    check_output(tool, lines)


@pytest.mark.parametrize("tool", TOOLS)
def test_each_line_reaches_a_file_while_the_tool_runs(
    publishers: Publishers, tool: str, tmp_path: Path
) -> None:
    path = tmp_path / f"{tool}.txt"
    with path.open("w", encoding="utf-8") as output:
        process = start(streaming(tool, QUIET_TOPIC[tool]), output)
        arrived = wait_until(
            lambda: path.read_text().count("\n") >= EXPECTED[tool], FIRST_LINE_TIMEOUT_S, 0.05
        )
        code, stderr = stop(process, signal.SIGTERM)
    text = path.read_text()
    assert arrived, f"{tool}: {path.name} got {text!r} while the tool ran; {stderr}"
    assert code == EXIT_INTERRUPTED, stderr
    assert "Traceback" not in stderr, stderr
    check_output(tool, text.splitlines(keepends=True))


@pytest.mark.parametrize("signal_name", list(SIGNALS))
@pytest.mark.parametrize("tool", TOOLS)
def test_a_tool_busy_with_messages_exits_130_on_a_signal(
    publishers: Publishers, tool: str, signal_name: str
) -> None:
    code, lines, stderr = run_piped(tool, FLOOD, SIGNALS[signal_name])
    assert code == EXIT_INTERRUPTED, stderr
    assert "Traceback" not in stderr, stderr
    check_output(tool, lines)


def test_topics_into_a_pipe_prints_the_table_and_exits_0(publishers: Publishers) -> None:
    process = start(["topics", "--spin-time", "10"], subprocess.PIPE)
    stdout, stderr = process.communicate(timeout=FIRST_LINE_TIMEOUT_S)
    assert process.returncode == 0, stderr
    rows = {line.split()[0]: line.split()[1:] for line in stdout.splitlines()[1:]}
    for topic in (TICK, FLOOD, LATCHED):
        assert rows[topic] == ["std_msgs/msg/String", "1", "0"], stdout


@pytest.mark.parametrize("signal_name", list(SIGNALS))
def test_topics_waiting_for_a_topic_exits_130_on_a_signal(
    publishers: Publishers, signal_name: str
) -> None:
    process = start(["topics", "/inspect_piped/never", "--timeout", "120"], subprocess.PIPE)
    tool_node = f"_sf_inspect_{process.pid}"  # inspect_graph's hidden node: it is waiting
    seen = wait_until(
        lambda: tool_node in publishers.node.get_node_names(), FIRST_LINE_TIMEOUT_S, 0.05
    )
    code, stderr = stop(process, SIGNALS[signal_name])
    assert seen, f"topics' node {tool_node} did not appear; {stderr}"
    assert code == EXIT_INTERRUPTED, stderr
    assert "Traceback" not in stderr, stderr
