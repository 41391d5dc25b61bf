"""The Jazzy ``main`` shape shared by every node: init, spin, clean shutdown, exit code."""

from __future__ import annotations

import sys
from collections.abc import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from surface_following.parameters import ParameterError
from surface_following_core.errors import SurfaceFollowingError

EXIT_CONFIG_ERROR = 2


def run_node(make_node: Callable[[], Node], args: list[str] | None = None) -> int:
    """Create the node, spin it until shutdown, and return the process exit code.

    A bad parameter exits with code 2 and one line naming the node, key and value
    (no traceback: it is the user's input, not a bug).
    """
    rclpy.init(args=args)
    node: Node | None = None
    try:
        node = make_node()
        # A node that finishes its job (arm_sim at the end of the scenario) sets `done`.
        while rclpy.ok() and not getattr(node, "done", False):
            rclpy.spin_once(node, timeout_sec=0.1)
    except (ParameterError, SurfaceFollowingError) as error:
        print(f"error: {error}", file=sys.stderr)
        return EXIT_CONFIG_ERROR
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return getattr(node, "exit_code", 0)
