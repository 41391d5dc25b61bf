"""Managed (lifecycle) nodes: the drivers ``arm_sim`` and ``ft_sensor``.

The ROS 2 lifecycle, as a driver implements it (docs/interfaces.md, "Lifecycle"):

* **unconfigured** — parameters declared and checked (``ros2 param describe`` works), no
  data endpoint, no plant or pipeline;
* **configure** — the core is built from the parameters, the data endpoints are created
  (publishers are lifecycle publishers: silent until activated);
* **activate** — publishers enabled, inputs processed, the run may start;
* **deactivate** — the node stops acting on inputs (``arm_sim`` brakes first);
* **cleanup** — every data endpoint and the core are released (back to unconfigured);
* **shutdown** — from any state; the process then exits with code 0.

With the ``autostart`` parameter (default true) the node configures and activates itself
when it starts, so ``ros2 run`` and the launch file run as plain nodes would; bringup sets
it false and drives the transitions through ``~/change_state`` (:mod:`.lifecycle_client`).
A configure that fails (a bad parameter combination, a QoS override no endpoint takes)
leaves the node unconfigured with one error line; with ``autostart`` it ends the process
with code 2, as a bad parameter always does.
"""

from __future__ import annotations

import traceback
from collections.abc import Callable
from typing import Any, TypeVar

from rclpy.lifecycle import LifecycleNode, LifecyclePublisher, LifecycleState
from rclpy.lifecycle import TransitionCallbackReturn as Result
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos_overriding_options import InvalidQosOverridesError
from rclpy.service import Service
from rclpy.subscription import Subscription
from rclpy.timer import Timer

from surface_following.graph import topics
from surface_following.graph.lifecycle import LifecycleError
from surface_following.params import settings
from surface_following.params.parameters import (
    ParameterError,
    ParameterSpec,
    declare_parameters,
    node_options,
)
from surface_following_core.errors import SurfaceFollowingError

Entity = TypeVar("Entity", Publisher, Subscription, Timer, Service)
CONFIGURE_ERRORS = (ParameterError, SurfaceFollowingError, InvalidQosOverridesError)


class ManagedNode(LifecycleNode):
    """A lifecycle node whose subclass builds its core and endpoints in :meth:`configure`.

    Endpoints made in :meth:`configure` go through :meth:`own`, so that cleanup (and a
    configure that failed half-way) releases them all. ``lifecycle_state`` is the current
    primary state's label; ``values`` the checked parameters, declared at construction;
    ``finalized`` is set by shutdown (a process ends when all its nodes are).
    """

    def __init__(self, name: str, specs: tuple[ParameterSpec, ...]) -> None:
        super().__init__(name, **node_options(name))
        self.values: dict[str, Any] = declare_parameters(self, specs)
        self.lifecycle_state = "unconfigured"
        self.transition_error: Exception | None = None
        self.finalized = False  # set by shutdown: its process exits once all are
        self._owned: list[Publisher | Subscription | Timer | Service] = []

    # -- for subclasses -------------------------------------------------------------------
    def configure(self) -> None:
        """Build the core and the data endpoints (raise a :data:`CONFIGURE_ERRORS` error)."""

    def release(self) -> None:
        """Drop what :meth:`configure` built besides the owned endpoints."""

    def deactivate(self) -> None:
        """Stop acting on inputs; called while the publishers are still enabled."""

    def own(self, entity: Entity) -> Entity:
        """Keep ``entity`` for release at cleanup; returns it."""
        self._owned.append(entity)
        return entity

    def publisher(self, name: str) -> Publisher:
        """An owned lifecycle publisher of contract topic ``name`` (silent while inactive)."""
        return self.own(topics.create_publisher(self, name, lifecycle=True))

    @property
    def active(self) -> bool:
        return self.lifecycle_state == "active"

    # -- the transitions ------------------------------------------------------------------
    # rclpy turns an exception escaping a transition callback into ERROR without a word;
    # each callback here logs it with its traceback first (and keeps it for autostart).
    def on_configure(self, state: LifecycleState) -> Result:
        def configure() -> Result:
            try:
                self.configure()
                check_qos_overrides(self)
            except CONFIGURE_ERRORS as error:
                self.transition_error = error
                self.get_logger().error(f"configure failed: {error}")
                self._release_all()
                return Result.FAILURE
            return self._entered("inactive", super(ManagedNode, self).on_configure(state))

        return self._logged("configure", configure)

    def on_activate(self, state: LifecycleState) -> Result:
        return self._logged(
            "activate",
            lambda: self._entered("active", super(ManagedNode, self).on_activate(state)),
        )

    def on_deactivate(self, state: LifecycleState) -> Result:
        def deactivate() -> Result:
            self.deactivate()
            return self._entered("inactive", super(ManagedNode, self).on_deactivate(state))

        return self._logged("deactivate", deactivate)

    def on_cleanup(self, state: LifecycleState) -> Result:
        def cleanup() -> Result:
            self._release_all()
            return self._entered("unconfigured", super(ManagedNode, self).on_cleanup(state))

        return self._logged("cleanup", cleanup)

    def on_shutdown(self, state: LifecycleState) -> Result:
        def shutdown() -> Result:
            if self.active:
                self.deactivate()
            self._release_all()
            self.finalized = True
            return self._entered("finalized", super(ManagedNode, self).on_shutdown(state))

        return self._logged("shutdown", shutdown)

    def on_error(self, state: LifecycleState) -> Result:
        """After a transition raised: release everything; the node is then unconfigured."""
        self._release_all()
        return self._entered("unconfigured", super().on_error(state))

    def _logged(self, name: str, transition: Callable[[], Result]) -> Result:
        self.transition_error = None
        try:
            return transition()
        except Exception as error:  # noqa: BLE001 - logged, kept, and handled by on_error
            self.transition_error = error
            self.get_logger().error(f"{name} raised:\n{traceback.format_exc()}")
            return Result.ERROR

    def _entered(self, label: str, result: Result) -> Result:
        if result == Result.SUCCESS:
            self.lifecycle_state = label
            self.get_logger().info(f"lifecycle: {label}")
        return result

    def _release_all(self) -> None:
        for entity in reversed(self._owned):
            if isinstance(entity, LifecyclePublisher):
                self.destroy_lifecycle_publisher(entity)
            elif isinstance(entity, Publisher):
                self.destroy_publisher(entity)
            elif isinstance(entity, Subscription):
                self.destroy_subscription(entity)
            elif isinstance(entity, Timer):
                self.destroy_timer(entity)
            else:
                self.destroy_service(entity)
        self._owned.clear()
        self.release()


def check_qos_overrides(node: Node) -> None:
    """Refuse ``qos_overrides.*`` parameters that none of ``node``'s endpoints takes.

    Raises:
        ParameterError: naming the node, the unused overrides and the overridable endpoints.
    """
    if unused := topics.unused_qos_overrides(node):
        raise ParameterError(
            f"node '{node.get_name()}': no endpoint takes the QoS override(s) {unused}; "
            f"overridable: {sorted(topics.overridable_endpoints(node))}"
        )


def autostart(node: ManagedNode) -> None:
    """Configure and activate ``node`` if its ``autostart`` parameter is true.

    Raises:
        the configure error (a :data:`CONFIGURE_ERRORS` error), or LifecycleError.
    """
    if not node.values[settings.AUTOSTART]:
        return
    node.trigger_configure()
    if node.transition_error is not None:
        raise node.transition_error
    if node.lifecycle_state != "inactive":
        raise LifecycleError(f"node '{node.get_name()}': configure did not succeed")
    node.trigger_activate()
    if node.transition_error is not None:
        raise node.transition_error
    if not node.active:
        raise LifecycleError(f"node '{node.get_name()}': activate did not succeed")
