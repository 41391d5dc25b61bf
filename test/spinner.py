"""Nodes of one rclpy context spun in a background thread (probes in the test process)."""

from __future__ import annotations

import threading

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node


class Spinner:
    """One context, its nodes spun in a thread; `close` destroys them and the context.

    ``domain_id``: the context's ROS domain (None: ``ROS_DOMAIN_ID``, as rclpy takes it).
    """

    def __init__(self, domain_id: int | None = None) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, args=[], domain_id=domain_id)
        self.executor = SingleThreadedExecutor(context=self.context)
        self._nodes: list[Node] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def node(self, name: str) -> Node:
        node = rclpy.create_node(name, context=self.context, start_parameter_services=False)
        self.executor.add_node(node)
        self._nodes.append(node)
        return node

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.02)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.executor.shutdown()
        for node in self._nodes:
            node.destroy_node()  # a node destroyed earlier is skipped by rclpy
        rclpy.try_shutdown(context=self.context)
