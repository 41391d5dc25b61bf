"""Middleware smoke check: two processes exchange numbered messages over the RMW.

``smoke talk --count N`` publishes N numbered strings once a subscriber has matched;
``smoke listen --count N`` prints each message it receives and exits after N of them;
``smoke`` with no role runs both as separate processes and reports what arrived.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
from std_msgs.msg import String

TOPIC = "/smoke/chatter"
QOS = QoSProfile(
    depth=1000,
    reliability=QoSReliabilityPolicy.RELIABLE,
    durability=QoSDurabilityPolicy.VOLATILE,
)


def payload(index: int) -> str:
    """The text of message ``index``; the listener checks it."""
    return f"surface_following smoke {index}"


class SmokeTalker(Node):
    """Publishes ``count`` numbered messages once a subscriber matched."""

    def __init__(self, count: int) -> None:
        super().__init__("smoke_talker")
        self._count = count
        self._sent = 0
        self._publisher = self.create_publisher(String, TOPIC, QOS)
        self._timer = self.create_timer(0.01, self._on_timer)

    @property
    def done(self) -> bool:
        return self._sent >= self._count

    def _on_timer(self) -> None:
        if self._publisher.get_subscription_count() == 0 or self.done:
            return
        self._publisher.publish(String(data=payload(self._sent)))
        self._sent += 1


class SmokeListener(Node):
    """Records the messages it receives."""

    def __init__(self) -> None:
        super().__init__("smoke_listener")
        self.received: list[str] = []
        self.create_subscription(String, TOPIC, self._on_message, QOS)

    def _on_message(self, message: String) -> None:
        self.received.append(message.data)
        print(message.data, flush=True)


def _spin_until(node: Node, done, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not done() and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    return done()


def _run_role(role: str, count: int, timeout_s: float) -> int:
    rclpy.init()
    node: Node | None = None
    try:
        if role == "talk":
            node = SmokeTalker(count)
            ok = _spin_until(node, lambda: node.done, timeout_s)
            time.sleep(0.5)  # let reliable delivery finish before the writer goes away
        else:
            node = SmokeListener()
            ok = _spin_until(node, lambda: len(node.received) >= count, timeout_s)
        return 0 if ok else 1
    except (KeyboardInterrupt, ExternalShutdownException):
        return 130
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


def _run_both(count: int, timeout_s: float) -> int:
    command = [sys.executable, "-m", "surface_following.cli.smoke"]
    listener = subprocess.Popen(
        [*command, "listen", "--count", str(count), "--timeout", str(timeout_s)],
        stdout=subprocess.PIPE,
        text=True,
    )
    talker = subprocess.Popen([*command, "talk", "--count", str(count)])
    out, _ = listener.communicate(timeout=timeout_s + 10)
    talker.wait(timeout=timeout_s + 10)
    lines = out.splitlines()
    expected = [payload(i) for i in range(count)]
    ok = lines == expected and listener.returncode == 0 and talker.returncode == 0
    verdict = "ok" if ok else "FAILED"
    print(f"smoke: {len(lines)}/{count} messages received in order over the RMW: {verdict}")
    return 0 if ok else 1


def main(args: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="smoke", description=__doc__.splitlines()[0])
    parser.add_argument("role", nargs="?", choices=["talk", "listen"])
    parser.add_argument("--count", type=int, default=20)
    parser.add_argument("--timeout", type=float, default=20.0)
    options = parser.parse_args(args)
    if options.count < 1:
        parser.error(f"--count must be >= 1, got {options.count}")
    if options.role is None:
        return _run_both(options.count, options.timeout)
    return _run_role(options.role, options.count, options.timeout)


if __name__ == "__main__":
    sys.exit(main())
