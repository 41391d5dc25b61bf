"""A run's data as arrays: one frozen series per topic and :class:`RunData`, what
:func:`~.run_loader.load_run` returns.

Stamps are the messages' header stamps in integer nanoseconds of sim time, values in SI
units, every series sorted by stamp. From the run's parameters :class:`RunData` carries
the ground truth the report needs: the true normal force ``f_n = -nᵀ F`` of
``/arm_sim/contact_wrench`` (≥ 0, docs/conventions.md), contact as ``f_n > 0`` and the
tip's signed distance from the true wall ``φ_true = nᵀ(x − (d − ζ/cos α, 0))`` (> 0 =
penetration).

The topics a run's bag may hold and must hold come from the graph's contract
(``graph/contract.py``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from surface_following.graph import contract
from surface_following_core.units import NS_PER_S

# Every topic of the graph and its ROS 2 type; the topics a run must have (the others are
# loaded when present).
TOPIC_TYPES: dict[str, str] = contract.bag_types()
REQUIRED_TOPICS: tuple[str, ...] = contract.required_in_bag()
OPTIONAL_TOPICS: frozenset[str] = frozenset(TOPIC_TYPES) - frozenset(REQUIRED_TOPICS)


def wall_normal_of(params: Mapping[str, Any]) -> np.ndarray:
    """Unit normal ``n = (cos α, sin α)`` into the wall, (2,); the true wall is parallel."""
    alpha = math.radians(float(params["wall_alpha_deg"]))
    return np.array([math.cos(alpha), math.sin(alpha)])


def true_wall_d_m_of(params: Mapping[str, Any]) -> float:
    """``d − ζ / cos α``: the nominal wall moved by ζ towards the robot [m]."""
    alpha = math.radians(float(params["wall_alpha_deg"]))
    return float(params["wall_d_m"]) - float(params["zeta_mm"]) * 1e-3 / math.cos(alpha)


def ground_truth(
    params: Mapping[str, Any],
    contact_force_xy: np.ndarray,
    tip_xy: np.ndarray,
    ft_force_xy: np.ndarray,
) -> dict[str, np.ndarray]:
    """A run's derived ground truth, keyed by :class:`RunData`'s field names.

    The one definition for a bag (``load_run``) and an in-process run (``run.grid_case``):
    ``contact_force_xy`` (N, 2) [N] the true contact force, ``tip_xy`` (M, 2) [m] the true
    tip, ``ft_force_xy`` (K, 2) [N] the filtered F/T force, all in the base frame.
    """
    n = wall_normal_of(params)
    true_force = -(contact_force_xy @ n)
    return {
        "true_normal_force_n": true_force,
        "in_contact": true_force > 0.0,
        "penetration_m": (tip_xy - np.array([true_wall_d_m_of(params), 0.0])) @ n,
        "measured_normal_force_n": -(ft_force_xy @ n),
    }


@dataclass(frozen=True)
class JointSeries:
    """``sensor_msgs/JointState`` samples in ``joint1, joint2`` order.

    For ``/joint_states``: measured q [rad], q̇ [rad/s], applied τ [N·m]; for the commands:
    q_d, q̇_d, the saturated τ; for the tracking error: e [rad], e_v [rad/s], the
    unsaturated τ [N·m].
    """

    stamp_ns: np.ndarray  # (N,) int64
    position: np.ndarray  # (N, 2)
    velocity: np.ndarray  # (N, 2)
    effort: np.ndarray  # (N, 2)


@dataclass(frozen=True)
class WrenchSeries:
    """``geometry_msgs/WrenchStamped`` samples: force [N] and torque [N·m], (N, 3) each."""

    stamp_ns: np.ndarray
    force: np.ndarray
    torque: np.ndarray
    frame_id: str


@dataclass(frozen=True)
class PointSeries:
    """``geometry_msgs/PointStamped`` samples in the base frame: (N, 3) [m]."""

    stamp_ns: np.ndarray
    position: np.ndarray

    @property
    def xy(self) -> np.ndarray:
        """The planar part, (N, 2) [m]."""
        return self.position[:, :2]


@dataclass(frozen=True)
class VectorSeries:
    """``geometry_msgs/Vector3Stamped`` samples, (N, 3)."""

    stamp_ns: np.ndarray
    values: np.ndarray


@dataclass(frozen=True)
class NormalSeries:
    """``/surface_controller/normal``: the controller's normal-direction signals."""

    stamp_ns: np.ndarray
    position_error_m: np.ndarray  # normal position error of the tip [m]
    force_n: np.ndarray  # the measured f_n the controller used [N]
    saturated: np.ndarray  # bool: a motor saturated in this step


@dataclass(frozen=True)
class StatusSeries:
    """``/phase_supervisor/status``: the supervisor's answer of every servo step."""

    stamp_ns: np.ndarray
    phase: np.ndarray  # (N,) str: FREE / TRANSITION / CONSTRAINED / SAFE_STOP
    reason: np.ndarray  # (N,) str
    wall_shift_m: np.ndarray  # estimated wall shift along n [m]
    impact_stamp_ns: np.ndarray  # int64, -1 = no impact yet
    normal_force_n: np.ndarray  # f_n the supervisor saw [N]
    normal_velocity_mps: np.ndarray  # nᵀẋ [m/s]


@dataclass(frozen=True)
class WallSeries:
    """``/phase_supervisor/wall_estimate``: the estimated wall line, one per change."""

    stamp_ns: np.ndarray
    d_m: np.ndarray  # crossing of the base x axis [m]
    alpha_rad: np.ndarray  # angle from the y axis [rad]


@dataclass(frozen=True)
class PhaseMessages:
    """``/phase_supervisor/phase`` (unstamped): the bag timestamps and the phases."""

    bag_stamp_ns: np.ndarray
    phase: np.ndarray


@dataclass(frozen=True)
class ScalarSeries:
    """A stamped scalar, e.g. the F/T temperature [°C]."""

    stamp_ns: np.ndarray
    value: np.ndarray


@dataclass(frozen=True)
class RunData:
    """One recorded run. Stamps are int64 ns of sim time; every series is sorted by stamp.

    Derived ground truth (from the parameters' nominal wall and ζ):

    - ``true_normal_force_n``: ``-nᵀ F_xy`` of ``true_contact`` [N], ≥ 0 pushing;
    - ``in_contact``: ``true_normal_force_n > 0``;
    - ``penetration_m``: signed distance of ``true_tip`` from the true wall [m], > 0 inside;
    - ``measured_normal_force_n``: ``-nᵀ F_xy`` of the filtered ``ft_wrench`` [N].
    """

    bag_dir: Path
    params: Mapping[str, Any]
    params_source: str
    truncated_reason: str | None
    joint_states: JointSeries
    joint_commands: JointSeries
    tracking_error: JointSeries
    ft_raw: WrenchSeries
    ft_wrench: WrenchSeries
    true_contact: WrenchSeries
    true_tip: PointSeries
    desired_tip: PointSeries
    beta_hat: VectorSeries
    normal: NormalSeries
    status: StatusSeries
    wall_estimate: WallSeries
    phase_messages: PhaseMessages | None
    clock_ns: np.ndarray | None
    temperature: ScalarSeries | None
    true_normal_force_n: np.ndarray
    in_contact: np.ndarray
    penetration_m: np.ndarray
    measured_normal_force_n: np.ndarray

    @property
    def name(self) -> str:
        return self.bag_dir.name

    @property
    def truncated(self) -> bool:
        """True if the bag or the run is incomplete (loaded with ``accept_truncated``)."""
        return self.truncated_reason is not None

    @property
    def zeta_mm(self) -> float:
        return float(self.params["zeta_mm"])

    @property
    def mode(self) -> str:
        return str(self.params["mode"])

    @property
    def desired_force_n(self) -> float:
        return float(self.params["desired_force_n"])

    @property
    def cycles(self) -> int | None:
        return int(self.params["cycles"]) if "cycles" in self.params else None

    @property
    def wall_alpha_rad(self) -> float:
        return math.radians(float(self.params["wall_alpha_deg"]))

    @property
    def wall_normal(self) -> np.ndarray:
        """Unit normal ``n = (cos α, sin α)`` into the wall (the true wall is parallel)."""
        return wall_normal_of(self.params)

    @property
    def nominal_wall_d_m(self) -> float:
        return float(self.params["wall_d_m"])

    @property
    def true_wall_d_m(self) -> float:
        """``d − ζ / cos α``: the nominal wall moved by ζ towards the robot [m]."""
        return true_wall_d_m_of(self.params)

    @property
    def servo_period_ns(self) -> int:
        """Servo period [ns], from ``servo_rate_hz`` or else the joint-state stamps."""
        if "servo_rate_hz" in self.params:
            return round(NS_PER_S / float(self.params["servo_rate_hz"]))
        return int(np.median(np.diff(self.joint_states.stamp_ns)))
