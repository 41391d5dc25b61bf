"""Live parameters: the gains and thresholds ``ros2 param set`` may change while a node runs.

A :class:`~surface_following.params.parameters.ParameterSpec` with ``live=True`` is declared
writable; every other parameter stays read-only, and rclpy refuses a set of it
("Trying to set a read-only parameter"). A set of live parameters is accepted only if, in
this order:

1. each value passes its spec's :meth:`~ParameterSpec.check` (type, range; rclpy has
   already checked a number against the descriptor's range);
2. the node's core config, built by the node's own builder from all its current values with
   the change applied, is consistent (the builder's :class:`ParameterError` is the reason:
   the force limits must stay above the impact threshold, for instance);
3. the arm is not in contact or stopping: a set is refused while the phase the node knows
   is TRANSITION, CONSTRAINED or SAFE_STOP (:func:`phase_refusal`), and accepted in FREE
   motion, which includes before the run starts.

An accepted set reaches the running core object through the node's ``apply`` (the core uses
it from its next step) and is logged (node, key, old → new); rclpy announces it on
``/parameter_events``, which ``experiment`` records. An integer given for a float parameter
(``ros2 param set … lambda_tn_nm 1``) is taken as that float, as in a parameter file.
"""

from __future__ import annotations

import array
from collections.abc import Callable, Iterable, Mapping
from typing import Any, Generic, TypeVar

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from surface_following.params.parameters import ParameterError, ParameterSpec
from surface_following_core.phase import Phase

T = TypeVar("T")

# The phases in which the arm touches the wall or is being stopped: no live change then.
REFUSED_PHASES = frozenset({Phase.TRANSITION, Phase.CONSTRAINED, Phase.SAFE_STOP})


def phase_refusal(phase: Phase) -> str | None:
    """Why a live change is refused in ``phase``, or None if it is allowed (FREE)."""
    if phase in REFUSED_PHASES:
        return (
            f"refused while the arm is in {phase.value}: live parameters change only in "
            f"{Phase.FREE.value} motion or before the run starts"
        )
    return None


def _plain(value: Any) -> Any:
    """A parameter value as the specs check it (rclpy hands arrays as ``array.array``)."""
    return list(value) if isinstance(value, array.array) else value


def _as_float(parameter: Parameter) -> Parameter:
    """An integer (array) parameter as the double (array) of the same value."""
    if parameter.type_ is Parameter.Type.INTEGER:
        return Parameter(parameter.name, Parameter.Type.DOUBLE, float(parameter.value))
    if parameter.type_ is Parameter.Type.INTEGER_ARRAY:
        values = [float(v) for v in parameter.value]
        return Parameter(parameter.name, Parameter.Type.DOUBLE_ARRAY, values)
    return parameter


class LiveParameters(Generic[T]):
    """Validates, applies and logs the sets of ``node``'s live parameters.

    Args:
        node: the node; its parameters were declared with ``declare_parameters``.
        specs: the node's table; its ``live`` specs are handled here.
        values: every checked value the node started with, by name (all its tables).
        build: the node's config builder, values → core config (raises ParameterError).
        apply: hands a new config to the running core object.
        phase: the phase the node knows now (its own, or the latest status it received).
    """

    def __init__(
        self,
        node: Node,
        specs: Iterable[ParameterSpec],
        values: Mapping[str, Any],
        build: Callable[[Mapping[str, Any]], T],
        apply: Callable[[T], None],
        phase: Callable[[], Phase],
    ) -> None:
        self._node = node
        self._live = {spec.name: spec for spec in specs if spec.live}
        self._values = dict(values)
        self._build, self._apply, self._phase = build, apply, phase
        node.add_pre_set_parameters_callback(self._convert)
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._applied)

    @property
    def names(self) -> tuple[str, ...]:
        """The live parameters' names, in table order."""
        return tuple(self._live)

    def _convert(self, parameters: list[Parameter]) -> list[Parameter]:
        floats = {name for name, spec in self._live.items() if spec.kind in (float, list)}
        return [_as_float(p) if p.name in floats else p for p in parameters]

    def _changed(self, parameters: list[Parameter]) -> dict[str, Any]:
        """The live parameters among ``parameters``, checked by their specs (ParameterError)."""
        name = self._node.get_name()
        return {
            p.name: self._live[p.name].check(name, _plain(p.value))
            for p in parameters
            if p.name in self._live
        }

    def _validate(self, parameters: list[Parameter]) -> SetParametersResult:
        try:
            changed = self._changed(parameters)
            if changed:
                self._build({**self._values, **changed})
        except ParameterError as error:
            return SetParametersResult(successful=False, reason=str(error))
        if changed and (refusal := phase_refusal(self._phase())) is not None:
            keys = ", ".join(sorted(changed))
            reason = f"node '{self._node.get_name()}': {keys}: {refusal}"
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _applied(self, parameters: list[Parameter]) -> None:
        changed = self._changed(parameters)  # accepted: they passed _validate
        if not changed:
            return
        values = {**self._values, **changed}
        self._apply(self._build(values))
        logger, name = self._node.get_logger(), self._node.get_name()
        for key, new in changed.items():
            logger.info(f"live parameter of {name}: {key} {self._values[key]!r} -> {new!r}")
        self._values = values
