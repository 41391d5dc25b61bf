"""ft_sensor: the F/T sensor DSP — tare, tool-weight offset, temperature, filter, rotation.

Subscribes ``/ft_sensor/raw`` (sensor frame), ``/ft_sensor/temperature`` and
``/joint_states`` (for the sensor's orientation); publishes ``/ft_sensor/wrench`` in
``base_link`` at the F/T rate, one output per raw sample with the same stamp, and the
samples stamped at servo steps once more on ``/ft_sensor/wrench_servo`` for the supervisor
and the controller (which use only those: a servo-rate topic spares them two deliveries of
three).

``~/tare`` (std_srvs/Trigger) re-tares from the next ``tare_samples`` samples while the
output keeps the old bias; it follows ``/phase_supervisor/phase`` to refuse in contact
(:func:`request_tare`) and cancels a running re-tare when the phase leaves FREE.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState, Temperature
from std_msgs.msg import String
from std_srvs.srv import Trigger

from surface_following.graph import contract, conversions, diagnostics, topics
from surface_following.graph.lockstep import RecentAnswers, StampStore
from surface_following.nodes.managed import ManagedNode
from surface_following.nodes.node_main import run_node
from surface_following.params import cores, settings
from surface_following_core.ft_pipeline import FtPipeline
from surface_following_core.kinematics import sensor_rotation
from surface_following_core.phase import Phase

# The re-tare service (std_srvs/Trigger): /ft_sensor/tare in the root namespace.
TARE_SERVICE = "~/tare"


class FtSensorNode(ManagedNode):
    """Runs every raw sample through the core's F/T pipeline, in stamp order.

    A managed node (:mod:`surface_following.nodes.managed`): configure builds the pipeline
    and the endpoints, activate starts processing; while not active every input is counted
    and dropped, and nothing is published.
    """

    def __init__(self) -> None:
        super().__init__("ft_sensor", settings.SHARED + settings.FT_SENSOR)
        self._pipeline: FtPipeline | None = None  # configured
        self._samples = 0  # raw samples through the pipeline
        self.ignored_inputs = 0  # messages that came while the node was not active
        self._phase: str | None = None  # the supervisor's latest phase; None before a run
        self.create_service(Trigger, TARE_SERVICE, self._on_tare)
        period_s = self.values["diagnostics_period_s"]
        self.diagnostics = diagnostics.Updater(self, contract.FT_SENSOR, self.summary, period_s)

    def configure(self) -> None:
        """A new pipeline (untared), empty queues, the endpoints."""
        core = cores.build_ft_sensor(self.values, self.get_name())
        self._frames = cores.frames(self.get_name(), self.values)
        self._timing = core.timing
        self._pipeline = FtPipeline(core.pipeline_config)
        self._samples = 0
        self._rotations: StampStore[np.ndarray] = StampStore()
        self._pending: list[tuple[int, np.ndarray]] = []
        self._temperatures: StampStore[float] = StampStore()
        self._answers: RecentAnswers[WrenchStamped] = RecentAnswers(size=256)
        self._last_queued_ns = -1
        self.answered_ns = -1  # the stamp of the newest sample answered [ns]
        self._publisher = self.publisher(topics.FT_WRENCH)
        self._servo_publisher = self.publisher(topics.FT_WRENCH_SERVO)
        for name, callback in (
            (topics.JOINT_STATES, self._on_joints),
            (topics.FT_RAW, self._on_raw),
            (topics.FT_TEMPERATURE, self._on_temperature),
        ):
            self.own(topics.create_subscription(self, name, self._when_active(callback)))
        # the phase is followed in every state: it is published only when it changes, and
        # the tare's rule needs the current one after an activation
        self._phase = None
        self.own(topics.create_subscription(self, topics.PHASE, self._on_phase))

    def release(self) -> None:
        self._pipeline = None

    def _when_active(self, callback: Callable[[Any], None]) -> Callable[[Any], None]:
        """``callback``, run only while the node is active (else the input is counted)."""

        def guarded(message: Any) -> None:
            if self.active:
                callback(message)
            else:
                self.ignored_inputs += 1

        return guarded

    def summary(self) -> diagnostics.Summary:
        """``/diagnostics``: the tare's state and the samples processed; WARN untared."""
        lifecycle = {"lifecycle": self.lifecycle_state, "ignored_inputs": self.ignored_inputs}
        pipeline = self._pipeline
        if pipeline is None:  # unconfigured
            return diagnostics.summary_of("OK", self.lifecycle_state, lifecycle)
        needed = pipeline.config.tare_samples
        values = {
            "tared": pipeline.tared,
            "retaring": pipeline.retaring,
            "tare_samples": needed,
            "samples_processed": self._samples,
            "samples_pending": len(self._pending),
            "tare_service": self.resolve_service_name(TARE_SERVICE),
            **lifecycle,
        }
        untared = f"not tared: start tare at {min(self._samples, needed)}/{needed} samples"
        ok = "re-taring" if pipeline.retaring else "tared"
        return diagnostics.summarize(values, ok, [(not pipeline.tared, "WARN", untared)])

    def _on_phase(self, message: String) -> None:
        self._phase = message.data
        if self._phase != Phase.FREE and self._pipeline.cancel_retare():
            self.get_logger().warning(f"re-tare cancelled in {self._phase}: the old bias stays")

    def _on_tare(self, _request: Trigger.Request, response: Trigger.Response):
        if self._pipeline is None or not self.active:
            response.success = False
            response.message = f"refused: ft_sensor is {self.lifecycle_state}; activate it first"
        else:
            response.success, response.message = request_tare(self._pipeline, self._phase)
        self.get_logger().info(f"tare request: {response.message}")
        return response

    def _on_temperature(self, message: Temperature) -> None:
        self._temperatures.put(conversions.from_time(message.header.stamp), message.temperature)
        self._drain()

    def _on_joints(self, message: JointState) -> None:
        sample = conversions.joint_sample(message)
        self._rotations.put(sample.stamp_ns, sensor_rotation(sample.position))
        if sample.stamp_ns == 0:  # no sample before the first step: report zero
            self._answer(0, np.zeros(6))
        self._drain()

    def _on_raw(self, message: WrenchStamped) -> None:
        stamp_ns, raw = conversions.wrench_values(message)
        if stamp_ns <= self._last_queued_ns:  # a repeat: answer it again, never re-filter
            if (answer := self._answers.get(stamp_ns)) is not None:
                self._publish(stamp_ns, answer)
            return
        self._last_queued_ns = stamp_ns
        self._pending.append((stamp_ns, raw))
        self._drain()

    def _answer(self, stamp_ns: int, wrench_in_base: np.ndarray) -> None:
        message = conversions.wrench(stamp_ns, wrench_in_base, self._frames.base)
        self.answered_ns = stamp_ns
        self._answers.put(stamp_ns, message)
        self._publish(stamp_ns, message)

    def _publish(self, stamp_ns: int, message: WrenchStamped) -> None:
        self._publisher.publish(message)
        if stamp_ns % self._timing.servo_period_ns == 0:
            self._servo_publisher.publish(message)

    def _drain(self) -> None:
        """Process pending samples in order while their orientation and temperature are known."""
        while self._pending:
            stamp_ns, raw = self._pending[0]
            step_ns = self._timing.sampled_during(stamp_ns)
            temperature_ns = self._timing.temperature_stamp(step_ns)
            rotation = self._rotations.get(step_ns)
            temperature_c = self._temperatures.get(temperature_ns)
            if rotation is None or temperature_c is None:
                return
            self._pending.pop(0)
            retaring = self._pipeline.retaring
            result = self._pipeline.step(raw, rotation, temperature_c)
            self._samples += 1
            if retaring and not self._pipeline.retaring:
                self._log_retare_done(stamp_ns)
            self._answer(stamp_ns, result.wrench_in_base)
            self._rotations.drop_before(step_ns)
            self._temperatures.drop_before(temperature_ns)

    def _log_retare_done(self, stamp_ns: int) -> None:
        bias = np.round(self._pipeline.bias, 4).tolist()
        self.get_logger().info(f"re-tare done at sample {stamp_ns} ns: bias [N, N·m] {bias}")


def request_tare(pipeline: FtPipeline, phase: str | None) -> tuple[bool, str]:
    """Start a re-tare of ``pipeline`` if the run allows it; ``(success, message)`` of the
    ``~/tare`` Trigger.

    Accepted only once the start tare is done, while no re-tare is collecting, and with
    the tool free: phase FREE, or no phase yet (no run has started). Refused in contact or
    in a stop (TRANSITION, CONSTRAINED, SAFE_STOP): the samples would hold contact force.
    """
    samples = pipeline.config.tare_samples
    if not pipeline.tared:
        return False, f"refused: the start tare is still collecting its {samples} samples"
    if phase is not None and phase != Phase.FREE:
        return False, f"refused in phase {phase}: a tare needs the tool free (phase FREE)"
    if not pipeline.request_retare():
        return False, f"refused: a re-tare is already collecting its {samples} samples"
    seconds = samples / pipeline.config.sample_rate_hz
    return True, f"re-taring from the next {samples} samples ({seconds:.3g} s)"


def main(args: list[str] | None = None) -> int:
    return run_node(FtSensorNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
