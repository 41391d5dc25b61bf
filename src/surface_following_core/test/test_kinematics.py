"""Planar kinematics against analytic values, finite differences and pybullet."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pybullet
import pytest

from surface_following_core.errors import ConfigError, NonFiniteError, ReachError, ShapeError
from surface_following_core.kinematics import (
    forward,
    inverse,
    jacobian,
    jacobian_dot,
    sensor_rotation,
    singularity_distance,
)
from surface_following_core.params import ArmParams
from surface_following_core.urdf import arm_from_urdf

ARM_URDF = (
    Path(__file__).resolve().parents[2]
    / "surface_following_description"
    / "urdf"
    / "two_link_arm.urdf"
)
ARM = ArmParams(link1_length_m=0.4, link2_length_m=0.35, beta=(1.9, 0.18, 0.25))


def _random_q(rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(-math.pi, math.pi, size=2)


def test_forward_matches_hand_computed_poses() -> None:
    l1, l2 = ARM.link1_length_m, ARM.link2_length_m
    np.testing.assert_allclose(forward(ARM, np.zeros(2)), [l1 + l2, 0.0], atol=1e-15)
    np.testing.assert_allclose(
        forward(ARM, np.array([math.pi / 2, -math.pi / 2])), [l2, l1], atol=1e-15
    )
    np.testing.assert_allclose(forward(ARM, np.array([0.0, math.pi])), [l1 - l2, 0.0], atol=1e-15)


def test_jacobian_matches_central_differences() -> None:
    rng = np.random.default_rng(1)
    h = 1e-6
    for _ in range(50):
        q = _random_q(rng)
        numeric = np.column_stack(
            [(forward(ARM, q + h * e) - forward(ARM, q - h * e)) / (2 * h) for e in np.eye(2)]
        )
        np.testing.assert_allclose(jacobian(ARM, q), numeric, atol=1e-9)


def test_jacobian_dot_matches_central_differences_along_the_motion() -> None:
    rng = np.random.default_rng(2)
    h = 1e-6
    for _ in range(50):
        q = _random_q(rng)
        qd = rng.uniform(-5.0, 5.0, size=2)
        numeric = (jacobian(ARM, q + h * qd) - jacobian(ARM, q - h * qd)) / (2 * h)
        np.testing.assert_allclose(jacobian_dot(ARM, q, qd), numeric, atol=1e-7)


@pytest.mark.parametrize(("elbow", "sign"), [("right", 1.0), ("left", -1.0)])
def test_inverse_recovers_q_on_its_branch(elbow: str, sign: float) -> None:
    rng = np.random.default_rng(3)
    for _ in range(200):
        q = np.array([rng.uniform(-math.pi, math.pi), sign * rng.uniform(0.05, math.pi - 0.05)])
        q_back = inverse(ARM, forward(ARM, q), elbow=elbow)
        np.testing.assert_allclose(q_back, q, atol=1e-9)


@pytest.mark.parametrize("elbow", ["right", "left"])
def test_inverse_puts_the_tip_on_the_target(elbow: str) -> None:
    rng = np.random.default_rng(4)
    l1, l2 = ARM.link1_length_m, ARM.link2_length_m
    for _ in range(200):
        radius = rng.uniform(abs(l1 - l2) + 1e-6, l1 + l2 - 1e-6)
        angle = rng.uniform(-math.pi, math.pi)
        target = radius * np.array([math.cos(angle), math.sin(angle)])
        np.testing.assert_allclose(forward(ARM, inverse(ARM, target, elbow)), target, atol=1e-12)


@pytest.mark.parametrize(("elbow", "side"), [("right", -1.0), ("left", 1.0)])
def test_elbow_name_tells_on_which_side_of_the_base_tip_line_the_elbow_lies(
    elbow: str, side: float
) -> None:
    target = np.array([0.5, 0.2])
    q = inverse(ARM, target, elbow)
    elbow_xy = ARM.link1_length_m * np.array([math.cos(q[0]), math.sin(q[0])])
    # z of (target x elbow): < 0 means the elbow is to the right of the base->tip ray.
    cross_z = target[0] * elbow_xy[1] - target[1] * elbow_xy[0]
    assert math.copysign(1.0, cross_z) == side


def test_inverse_accepts_a_target_exactly_at_full_reach() -> None:
    target = (ARM.link1_length_m + ARM.link2_length_m) * np.array([math.cos(0.3), math.sin(0.3)])
    np.testing.assert_allclose(inverse(ARM, target), [0.3, 0.0], atol=1e-7)


@pytest.mark.parametrize("target", [[0.76, 0.0], [0.0, -0.9], [0.03, 0.02], [0.0, 0.0]])
def test_inverse_of_unreachable_target_raises_reach_error_naming_it(target: list[float]) -> None:
    with pytest.raises(ReachError, match=rf"target x=\[{target[0]}, {target[1]}\].*out of reach"):
        inverse(ARM, np.array(target))


def test_inverse_rejects_an_unknown_elbow_name() -> None:
    with pytest.raises(ConfigError, match=r"elbow must be one of .* got 'up'"):
        inverse(ARM, np.array([0.5, 0.1]), elbow="up")


def test_kinematics_reject_wrong_shapes_and_non_finite_values() -> None:
    with pytest.raises(ShapeError, match=r"q must have shape \(2,\), got \(3,\)"):
        forward(ARM, np.zeros(3))
    with pytest.raises(NonFiniteError, match=r"q must be finite, got \[nan, 0.0\]"):
        jacobian(ARM, np.array([math.nan, 0.0]))
    with pytest.raises(NonFiniteError, match="qd must be finite"):
        jacobian_dot(ARM, np.zeros(2), np.array([0.0, math.inf]))
    with pytest.raises(ShapeError, match="x must have shape"):
        inverse(ARM, np.zeros((2, 1)))


def test_sensor_rotation_at_q1_plus_q2_of_pi_over_2_is_a_quarter_turn_about_z() -> None:
    rotation = sensor_rotation(np.array([math.pi / 6.0, math.pi / 3.0]))
    np.testing.assert_allclose(rotation @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(rotation @ [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(rotation @ [0.0, 0.0, 1.0], [0.0, 0.0, 1.0], atol=0.0)


def test_sensor_x_axis_points_along_link_2_from_the_elbow_to_the_tip() -> None:
    rng = np.random.default_rng(7)
    for _ in range(50):
        q = _random_q(rng)
        elbow = ARM.link1_length_m * np.array([math.cos(q[0]), math.sin(q[0])])
        along_link2 = (forward(ARM, q) - elbow) / ARM.link2_length_m
        rotation = sensor_rotation(q)
        np.testing.assert_allclose(rotation[:2, 0], along_link2, atol=1e-12)
        np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-15)
        assert np.linalg.det(rotation) == pytest.approx(1.0, abs=1e-15)


def test_singularity_distance_is_abs_sin_q2_and_scales_det_j() -> None:
    assert singularity_distance(ARM, np.array([0.7, 0.0])) == 0.0
    assert singularity_distance(ARM, np.array([0.7, math.pi])) == pytest.approx(0.0, abs=1e-15)
    assert singularity_distance(ARM, np.array([-1.0, -math.pi / 2])) == pytest.approx(1.0)
    rng = np.random.default_rng(5)
    for _ in range(20):
        q = _random_q(rng)
        det = abs(np.linalg.det(jacobian(ARM, q)))
        scale = ARM.link1_length_m * ARM.link2_length_m
        assert singularity_distance(ARM, q) == pytest.approx(det / scale, rel=1e-9, abs=1e-15)


@pytest.fixture(scope="module")
def arm_in_pybullet() -> Iterator[tuple[int, int]]:
    client = pybullet.connect(pybullet.DIRECT)
    pybullet.setGravity(0.0, 0.0, -9.81, physicsClientId=client)
    body = pybullet.loadURDF(
        str(ARM_URDF),
        useFixedBase=True,
        flags=pybullet.URDF_USE_INERTIA_FROM_FILE,
        physicsClientId=client,
    )
    yield client, body
    pybullet.disconnect(client)


def test_forward_matches_pybullet_tool_link_position(arm_in_pybullet: tuple[int, int]) -> None:
    client, body = arm_in_pybullet
    names = [
        pybullet.getJointInfo(body, i, physicsClientId=client)[12].decode()
        for i in range(pybullet.getNumJoints(body, physicsClientId=client))
    ]
    tool = names.index("tool_link")
    arm = arm_from_urdf(ARM_URDF)
    rng = np.random.default_rng(6)
    for _ in range(50):
        q = _random_q(rng)
        for joint in range(2):
            pybullet.resetJointState(body, joint, q[joint], physicsClientId=client)
        state = pybullet.getLinkState(
            body, tool, computeForwardKinematics=True, physicsClientId=client
        )
        tip = np.array(state[4])
        np.testing.assert_allclose(tip[:2], forward(arm, q), atol=1e-7)
        assert tip[2] == pytest.approx(0.10, abs=1e-7)
