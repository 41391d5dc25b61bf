"""What each node builds from its parameter values: one ``build_*`` function per node.

The node calls its builder at start, :mod:`surface_following.params.preflight` calls all
four to check a configuration before any process starts, and the in-process engine
(:mod:`surface_following.run.inprocess`) calls all four to run the same loop without ROS;
so the three build the same objects the same way. Each builder takes the node's checked
values (the in-process engine passes the whole graph's values) and returns the node's core
objects, freshly made; an inconsistent configuration is a :class:`ParameterError` naming
the node.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from surface_following.graph.lockstep import LockstepTiming
from surface_following.params import settings
from surface_following.params.parameters import ParameterError
from surface_following.sim import description
from surface_following.sim.deadline import CommandDeadline
from surface_following_core.ft_pipeline import FtPipelineConfig
from surface_following_core.task import ServoController, Supervisor
from surface_following_core.trajectory import CdabcTrajectory

if TYPE_CHECKING:
    from collections.abc import Mapping

    from surface_following.sim.plant import ArmPlant, PlantConfig


def timing(node: str, values: Mapping[str, Any]) -> LockstepTiming:
    """The lockstep's integer-ns timing (every node builds it)."""
    return settings.core_config(node, lambda: settings.timing(values))


@dataclass(frozen=True)
class Frames:
    """The frame ids a node stamps its messages with."""

    base: str
    sensor: str


def frames(node: str, values: Mapping[str, Any]) -> Frames:
    """``base_frame`` and ``sensor_frame`` (every node; they must differ)."""
    if values["base_frame"] == values["sensor_frame"]:
        raise ParameterError(
            f"node '{node}': base_frame and sensor_frame are both {values['base_frame']!r}; "
            "the sensor's frame must differ from the base's"
        )
    return Frames(values["base_frame"], values["sensor_frame"])


def trajectory(node: str, values: Mapping[str, Any]) -> CdabcTrajectory:
    """The CDABC trajectory on the arm for the nominal wall; the error names the wall."""
    try:
        return settings.core_config(
            node,
            lambda: CdabcTrajectory(
                settings.trajectory_config(values),
                description.arm(),
                settings.nominal_wall(values),
            ),
        )
    except ParameterError as error:
        raise ParameterError(
            f"{error} (nominal wall: wall_d_m={values['wall_d_m']!r}, "
            f"wall_alpha_deg={values['wall_alpha_deg']!r})"
        ) from None


@dataclass(frozen=True)
class ArmSimCore:
    """arm_sim's configuration: the plant's, and the scenario's length and safety bounds.

    Attributes:
        timing: the lockstep timing.
        trajectory: the planned CDABC trajectory (its length sets the run's).
        plant_config: the simulator's config, starting at the trajectory's first posture.
        last_step: index of the run's last servo step (trajectory plus ``tail_s``).
        clock_every_steps: servo steps per ``/clock`` message.
        start_timeout_s, command_timeout_s: watchdog bounds (wall time) [s].
        brake_max_steps: longest brake free-run, in servo steps (>= 1).
        deadline: with ``pacing: wall``, the drives' rule for a missed command (a new one
            per run: it counts); None in lockstep.
    """

    timing: LockstepTiming
    trajectory: CdabcTrajectory
    plant_config: PlantConfig
    last_step: int
    clock_every_steps: int
    start_timeout_s: float
    command_timeout_s: float
    brake_max_steps: int
    deadline: CommandDeadline | None = None

    def plant(self) -> ArmPlant:
        """A new pybullet plant of :attr:`plant_config` (the caller closes it)."""
        from surface_following.sim.plant import ArmPlant

        return ArmPlant(
            self.plant_config, description.urdf_path(), description.urdf_path("wall.urdf")
        )


def build_arm_sim(values: Mapping[str, Any], node: str = "arm_sim") -> ArmSimCore:
    """arm_sim's core objects (pybullet is imported, no physics server is started)."""
    lockstep = timing(node, values)
    planned = trajectory(node, values)
    q0 = tuple(float(v) for v in planned.sample(0.0).q)  # the plant starts on the plan
    plant_config = settings.plant_config(node, values, q0)
    clock_every_steps = settings.clock_every_steps(node, values)
    start_timeout_s, command_timeout_s = settings.watchdog_timeouts(node, values)
    period_ns = lockstep.servo_period_ns
    return ArmSimCore(
        timing=lockstep,
        trajectory=planned,
        plant_config=plant_config,
        last_step=round((planned.duration_s + values["tail_s"]) * 1e9) // period_ns,
        clock_every_steps=clock_every_steps,
        start_timeout_s=start_timeout_s,
        command_timeout_s=command_timeout_s,
        brake_max_steps=max(1, round(values["brake_max_s"] * 1e9) // period_ns),
        deadline=CommandDeadline(values["max_held_steps"]) if values["pacing"] == "wall" else None,
    )


@dataclass(frozen=True)
class FtSensorCore:
    """ft_sensor's timing and F/T pipeline config (``FtPipeline(pipeline_config)``)."""

    timing: LockstepTiming
    pipeline_config: FtPipelineConfig


def build_ft_sensor(values: Mapping[str, Any], node: str = "ft_sensor") -> FtSensorCore:
    return FtSensorCore(timing(node, values), settings.ft_pipeline_config(node, values))


@dataclass(frozen=True)
class PhaseSupervisorCore:
    """phase_supervisor's timing and a new supervisor (stateful: one per run)."""

    timing: LockstepTiming
    supervisor: Supervisor


def build_phase_supervisor(
    values: Mapping[str, Any], node: str = "phase_supervisor"
) -> PhaseSupervisorCore:
    lockstep = timing(node, values)
    trajectory(node, values)  # the wall-naming error before the supervisor's own
    phase = settings.phase_config(node, values)
    supervisor = settings.core_config(
        node,
        lambda: Supervisor(
            arm=description.arm(),
            nominal_wall=settings.nominal_wall(values),
            trajectory_config=settings.trajectory_config(values),
            phase_config=phase,
        ),
    )
    return PhaseSupervisorCore(lockstep, supervisor)


@dataclass(frozen=True)
class SurfaceControllerCore:
    """surface_controller's timing and a new servo controller (stateful: one per run);
    ``max_input_age_ns``: with ``pacing: wall``, how much older than the step the status and
    wrench may be (None in lockstep: they must be the previous step's)."""

    timing: LockstepTiming
    servo: ServoController
    max_input_age_ns: int | None = None


def build_surface_controller(
    values: Mapping[str, Any], node: str = "surface_controller"
) -> SurfaceControllerCore:
    lockstep = timing(node, values)
    trajectory(node, values)  # the wall-naming error before the controller's own
    gains = settings.control_gains(node, values)
    servo = settings.core_config(
        node,
        lambda: ServoController(
            arm=description.arm(),
            nominal_wall=settings.nominal_wall(values),
            trajectory_config=settings.trajectory_config(values),
            gains=gains,
            beta_0=np.array(values["beta_0"]),
            servo_period_s=lockstep.servo_period_ns / 1e9,
        ),
    )
    age_ns = values["max_input_age_steps"] * lockstep.servo_period_ns
    return SurfaceControllerCore(lockstep, servo, age_ns if values["pacing"] == "wall" else None)


# Each node's builder, by node name.
BUILDERS = {
    "arm_sim": build_arm_sim,
    "ft_sensor": build_ft_sensor,
    "phase_supervisor": build_phase_supervisor,
    "surface_controller": build_surface_controller,
}
