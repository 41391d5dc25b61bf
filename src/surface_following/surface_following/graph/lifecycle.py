"""Driving a managed node's lifecycle from another node (what ``ros2 lifecycle set`` does).

A transition is asked for on the managed node's ``<node>/change_state`` service; the state
it reached is its reply, or, when no reply comes, what ``<node>/get_state`` says. Fast
DDS's rmw drops a reply whose reader has not matched the server yet ("failed to send
response", seen on a loaded machine) although the transition ran; the server answers
``get_state`` only after the transition's callback returned (one executor), so the state
read then is the one the transition left.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import rclpy
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.client import Client
from rclpy.node import Node
from rclpy.task import Future

from surface_following_core.errors import SurfaceFollowingError

# transition label -> the primary state it ends in when it succeeds
GOALS = {
    "configure": "inactive",
    "activate": "active",
    "deactivate": "inactive",
    "cleanup": "unconfigured",
    "shutdown": "finalized",
}
PRIMARY_STATES = frozenset({"unconfigured", "inactive", "active", "finalized"})
REPLY_WAIT_S = 2.0  # a reply not in after this long is taken as lost: the state is read
POLL_S = 0.05


class LifecycleError(SurfaceFollowingError):
    """A managed node's transition failed, or the node did not answer in time."""


class LifecycleClient:
    """``node``'s clients of managed node ``target`` (a name relative to ``node``'s
    namespace, e.g. ``arm_sim``); ``spin(seconds)`` serves ``node``'s callbacks meanwhile
    (default: ``rclpy.spin_once`` on it)."""

    def __init__(
        self, node: Node, target: str, spin: Callable[[float], None] | None = None
    ) -> None:
        self.target = node.resolve_service_name(target)
        self._change = node.create_client(ChangeState, f"{target}/change_state")
        self._get = node.create_client(GetState, f"{target}/get_state")
        self._spin = spin or (lambda seconds: rclpy.spin_once(node, timeout_sec=seconds))

    def wait_for_services(self, timeout_s: float) -> None:
        """Wait until both services are served.

        Raises:
            LifecycleError: naming the node, when they did not appear in ``timeout_s`` [s].
        """
        deadline = time.monotonic() + timeout_s
        while not (self._change.service_is_ready() and self._get.service_is_ready()):
            if time.monotonic() > deadline:
                raise LifecycleError(f"{self.target}: no lifecycle services in {timeout_s} s")
            self._spin(POLL_S)

    def state(self, timeout_s: float) -> str:
        """The node's primary state's label (a transition under way is waited out).

        Raises:
            LifecycleError: when no answer came in ``timeout_s`` [s].
        """
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:  # a reply lost as well: ask again
            reply_by = min(deadline, time.monotonic() + REPLY_WAIT_S)
            answer = self._answer(self._get, GetState.Request(), reply_by)
            if answer is not None and answer.current_state.label in PRIMARY_STATES:
                return answer.current_state.label
        raise LifecycleError(f"{self.target}: get_state unanswered for {timeout_s} s")

    def change(self, transition: str, timeout_s: float) -> str:
        """Ask for ``transition`` (a label of :data:`GOALS`); return the state it left.

        Raises:
            LifecycleError: for an unknown transition, or when the node did not answer.
        """
        if transition not in GOALS:
            raise LifecycleError(f"transition {transition!r} is not one of {sorted(GOALS)}")
        request = ChangeState.Request(transition=Transition(label=transition))
        deadline = time.monotonic() + timeout_s
        reply_by = min(deadline, time.monotonic() + REPLY_WAIT_S)
        answer = self._answer(self._change, request, reply_by)
        if answer is not None and answer.success:
            return GOALS[transition]
        return self.state(max(POLL_S, deadline - time.monotonic()))

    def _answer(self, client: Client, request: object, deadline: float) -> object | None:
        future: Future = client.call_async(request)
        while not future.done() and time.monotonic() < deadline:
            self._spin(POLL_S)
        if not future.done():
            client.remove_pending_request(future)
            return None
        return future.result()
