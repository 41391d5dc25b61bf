"""Rigid-body dynamics against pybullet, the paper's regressor and its own identities."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pybullet
import pytest

from surface_following_core.dynamics import (
    coriolis_matrix,
    forward_dynamics,
    inverse_dynamics,
    mass_matrix,
    mass_matrix_dot,
    regressor,
    rk4_step,
)
from surface_following_core.errors import (
    ConfigError,
    NonFiniteError,
    ShapeError,
    SingularityError,
)
from surface_following_core.params import ArmParams, LinkParams
from surface_following_core.urdf import arm_from_urdf

ARM_URDF = (
    Path(__file__).resolve().parents[2]
    / "surface_following_description"
    / "urdf"
    / "two_link_arm.urdf"
)
BETA = arm_from_urdf(ARM_URDF).beta_array()


def _state(rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    q = rng.uniform(-math.pi, math.pi, size=2)
    qd = rng.uniform(-18.85, 18.85, size=2)
    qdd = rng.uniform(-50.0, 50.0, size=2)
    return q, qd, qdd


def _printed_regressor(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    """Y(q, qd, qdd) exactly as printed in Section 4.1 of the paper."""
    c2, s2 = math.cos(q[1]), math.sin(q[1])
    return np.array(
        [
            [qdd[0], qdd[1], c2 * (2 * qdd[0] + qdd[1]) - s2 * qd[1] * (2 * qd[0] + qd[1])],
            [0.0, qdd[0] + qdd[1], qdd[0] * c2 + qd[0] ** 2 * s2],
        ]
    )


def _christoffel_coriolis(beta: np.ndarray, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """C_ij = sum_k c_ijk qd_k from numerical derivatives of M (independent of C's formula)."""
    h = 1e-6
    dm = [
        (mass_matrix(beta, q + h * e) - mass_matrix(beta, q - h * e)) / (2 * h) for e in np.eye(2)
    ]
    c = np.zeros((2, 2))
    for i in range(2):
        for j in range(2):
            for k in range(2):
                c[i, j] += 0.5 * (dm[k][i, j] + dm[j][i, k] - dm[i][j, k]) * qd[k]
    return c


@pytest.fixture(scope="module")
def arm_in_pybullet() -> Iterator[tuple[int, int]]:
    client = pybullet.connect(pybullet.DIRECT)
    # Gravity is on on purpose: with vertical joint axes it must not change any torque.
    pybullet.setGravity(0.0, 0.0, -9.81, physicsClientId=client)
    body = pybullet.loadURDF(
        str(ARM_URDF),
        useFixedBase=True,
        flags=pybullet.URDF_USE_INERTIA_FROM_FILE,
        physicsClientId=client,
    )
    movable = [
        i
        for i in range(pybullet.getNumJoints(body, physicsClientId=client))
        if pybullet.getJointInfo(body, i, physicsClientId=client)[2] != pybullet.JOINT_FIXED
    ]
    assert movable == [0, 1]
    yield client, body
    pybullet.disconnect(client)


def test_mass_matrix_matches_pybullet(arm_in_pybullet: tuple[int, int]) -> None:
    client, body = arm_in_pybullet
    rng = np.random.default_rng(10)
    for _ in range(100):
        q, _, _ = _state(rng)
        reference = np.array(
            pybullet.calculateMassMatrix(body, q.tolist(), physicsClientId=client)
        )
        np.testing.assert_allclose(mass_matrix(BETA, q), reference, rtol=1e-9, atol=0.0)


def test_inverse_dynamics_and_regressor_match_pybullet(arm_in_pybullet: tuple[int, int]) -> None:
    client, body = arm_in_pybullet
    rng = np.random.default_rng(11)
    for _ in range(100):
        q, qd, qdd = _state(rng)
        reference = np.array(
            pybullet.calculateInverseDynamics(
                body, q.tolist(), qd.tolist(), qdd.tolist(), physicsClientId=client
            )
        )
        scale = np.abs(reference).max()
        np.testing.assert_allclose(
            inverse_dynamics(BETA, q, qd, qdd), reference, rtol=0.0, atol=1e-9 * scale
        )
        np.testing.assert_allclose(
            regressor(q, qd, qd, qdd) @ BETA, reference, rtol=0.0, atol=1e-9 * scale
        )
        torque = mass_matrix(BETA, q) @ qdd + coriolis_matrix(BETA, q, qd) @ qd
        np.testing.assert_allclose(torque, reference, rtol=0.0, atol=1e-9 * scale)


def test_coriolis_vector_matches_pybullet_at_zero_acceleration(
    arm_in_pybullet: tuple[int, int],
) -> None:
    client, body = arm_in_pybullet
    rng = np.random.default_rng(12)
    for _ in range(50):
        q, qd, _ = _state(rng)
        reference = np.array(
            pybullet.calculateInverseDynamics(
                body, q.tolist(), qd.tolist(), [0.0, 0.0], physicsClientId=client
            )
        )
        np.testing.assert_allclose(
            coriolis_matrix(BETA, q, qd) @ qd, reference, rtol=1e-9, atol=1e-12
        )


def test_gravity_gives_no_joint_torque_in_pybullet(arm_in_pybullet: tuple[int, int]) -> None:
    client, body = arm_in_pybullet
    torque = pybullet.calculateInverseDynamics(
        body, [0.4, -1.1], [0.0, 0.0], [0.0, 0.0], physicsClientId=client
    )
    np.testing.assert_allclose(torque, [0.0, 0.0], atol=1e-12)


def test_coriolis_matrix_is_the_christoffel_one() -> None:
    rng = np.random.default_rng(13)
    for _ in range(50):
        q, qd, _ = _state(rng)
        np.testing.assert_allclose(
            coriolis_matrix(BETA, q, qd), _christoffel_coriolis(BETA, q, qd), atol=1e-7
        )


def test_mass_matrix_dot_minus_two_c_is_skew_symmetric() -> None:
    rng = np.random.default_rng(14)
    for _ in range(100):
        q, qd, _ = _state(rng)
        n = mass_matrix_dot(BETA, q, qd) - 2.0 * coriolis_matrix(BETA, q, qd)
        np.testing.assert_allclose(n + n.T, np.zeros((2, 2)), atol=1e-12)
        assert abs(n[0, 1]) > 0.0 or abs(math.sin(q[1])) < 1e-12


def test_mass_matrix_dot_matches_central_differences() -> None:
    rng = np.random.default_rng(15)
    h = 1e-6
    for _ in range(50):
        q, qd, _ = _state(rng)
        numeric = (mass_matrix(BETA, q + h * qd) - mass_matrix(BETA, q - h * qd)) / (2 * h)
        np.testing.assert_allclose(mass_matrix_dot(BETA, q, qd), numeric, atol=1e-6)


def test_slotine_li_regressor_equals_m_qdd_r_plus_c_qd_r() -> None:
    rng = np.random.default_rng(16)
    for _ in range(100):
        q, qd, qdd_r = _state(rng)
        qd_r = rng.uniform(-10.0, 10.0, size=2)
        beta = rng.uniform(0.1, 3.0, size=3)
        expected = mass_matrix(beta, q) @ qdd_r + coriolis_matrix(beta, q, qd) @ qd_r
        np.testing.assert_allclose(regressor(q, qd, qd_r, qdd_r) @ beta, expected, atol=1e-10)


def test_regressor_with_qd_r_equal_qd_is_the_printed_one() -> None:
    rng = np.random.default_rng(17)
    for _ in range(100):
        q, qd, qdd = _state(rng)
        np.testing.assert_allclose(
            regressor(q, qd, qd, qdd), _printed_regressor(q, qd, qdd), atol=1e-12
        )


def test_forward_dynamics_inverts_inverse_dynamics() -> None:
    rng = np.random.default_rng(18)
    for _ in range(100):
        q, qd, qdd = _state(rng)
        tau = inverse_dynamics(BETA, q, qd, qdd)
        np.testing.assert_allclose(forward_dynamics(BETA, q, qd, tau), qdd, rtol=1e-9, atol=1e-9)


def test_rk4_conserves_kinetic_energy_without_torque() -> None:
    q, qd = np.array([0.3, 1.2]), np.array([4.0, -7.0])
    energy0 = 0.5 * qd @ mass_matrix(BETA, q) @ qd
    for _ in range(1000):
        q, qd = rk4_step(BETA, q, qd, np.zeros(2), 1e-3)
    energy = 0.5 * qd @ mass_matrix(BETA, q) @ qd
    assert energy == pytest.approx(energy0, rel=1e-8)


def test_rk4_power_balance_with_constant_torque() -> None:
    # Work done by a constant torque equals tau^T (q_end - q_start).
    q0, qd0, tau = np.array([0.3, 1.2]), np.array([1.0, -2.0]), np.array([20.0, -3.0])
    q, qd = q0, qd0
    for _ in range(500):
        q, qd = rk4_step(BETA, q, qd, tau, 1e-3)
    gained = 0.5 * qd @ mass_matrix(BETA, q) @ qd - 0.5 * qd0 @ mass_matrix(BETA, q0) @ qd0
    assert gained == pytest.approx(tau @ (q - q0), rel=1e-8)


def test_rk4_error_shrinks_with_fourth_order() -> None:
    q0, qd0, tau = np.array([0.3, 1.2]), np.array([4.0, -7.0]), np.array([30.0, -5.0])

    def run(steps: int) -> np.ndarray:
        q, qd = q0, qd0
        for _ in range(steps):
            q, qd = rk4_step(BETA, q, qd, tau, 0.2 / steps)
        return np.concatenate([q, qd])

    reference = run(3200)
    coarse = np.abs(run(50) - reference).max()
    fine = np.abs(run(100) - reference).max()
    assert 12.0 < coarse / fine < 20.0


def test_dynamics_reject_bad_inputs() -> None:
    with pytest.raises(ShapeError, match=r"beta must have shape \(3,\), got \(2,\)"):
        mass_matrix(np.ones(2), np.zeros(2))
    with pytest.raises(NonFiniteError, match="beta must be finite"):
        coriolis_matrix(np.array([1.0, math.nan, 0.1]), np.zeros(2), np.zeros(2))
    with pytest.raises(ShapeError, match="qdd_r must have shape"):
        regressor(np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(3))
    with pytest.raises(NonFiniteError, match="tau must be finite"):
        forward_dynamics(BETA, np.zeros(2), np.zeros(2), np.array([math.inf, 0.0]))
    with pytest.raises(ConfigError, match=r"dt must be > 0, got 0.0"):
        rk4_step(BETA, np.zeros(2), np.zeros(2), np.zeros(2), 0.0)


def test_forward_dynamics_rejects_an_indefinite_mass_matrix() -> None:
    with pytest.raises(SingularityError, match="mass matrix is not positive definite: det M"):
        forward_dynamics(np.array([0.2, 0.18, 0.3]), np.zeros(2), np.zeros(2), np.ones(2))


def test_from_links_gives_the_eq_23_parameters_and_the_printed_mass_matrix() -> None:
    link1 = LinkParams(length_m=0.4, mass_kg=9.0, com_m=0.3, inertia_kgm2=0.1)
    link2 = LinkParams(length_m=0.35, mass_kg=2.5, com_m=0.2, inertia_kgm2=0.03)
    arm = ArmParams.from_links(link1, link2)
    p1, p2, p3 = arm.beta
    assert p2 == pytest.approx(0.03 + 2.5 * 0.2**2)
    assert p3 == pytest.approx(2.5 * 0.4 * 0.2)
    assert p1 == pytest.approx(0.1 + 9.0 * 0.3**2 + 0.03 + 2.5 * (0.4**2 + 0.2**2))
    assert arm.link1_length_m == 0.4
    assert arm.link2_length_m == 0.35
    # Kinetic energy of the two bodies computed from their COM velocities and spins.
    q, qd = np.array([0.2, 0.9]), np.array([1.3, -0.4])
    c1, s1 = math.cos(q[0]), math.sin(q[0])
    c12, s12 = math.cos(q.sum()), math.sin(q.sum())
    v1 = 0.3 * qd[0] * np.array([-s1, c1])
    v2 = 0.4 * qd[0] * np.array([-s1, c1]) + 0.2 * qd.sum() * np.array([-s12, c12])
    energy = 0.5 * (9.0 * v1 @ v1 + 0.1 * qd[0] ** 2 + 2.5 * v2 @ v2 + 0.03 * qd.sum() ** 2)
    assert 0.5 * qd @ mass_matrix(arm.beta_array(), q) @ qd == pytest.approx(energy, rel=1e-12)


def test_beta_array_is_a_fresh_copy() -> None:
    arm = arm_from_urdf(ARM_URDF)
    values = arm.beta_array()
    values[0] = -1.0
    assert arm.beta_array()[0] > 0.0
    assert arm.beta_array().shape == (3,)


def test_params_reject_non_physical_values() -> None:
    with pytest.raises(ConfigError, match=r"LinkParams.mass_kg must be > 0, got -1.0"):
        LinkParams(length_m=0.4, mass_kg=-1.0, com_m=0.2, inertia_kgm2=0.1)
    with pytest.raises(NonFiniteError, match=r"LinkParams.com_m must be finite"):
        LinkParams(length_m=0.4, mass_kg=1.0, com_m=math.nan, inertia_kgm2=0.1)
    with pytest.raises(ConfigError, match=r"ArmParams.link2_length_m must be > 0"):
        ArmParams(link1_length_m=0.4, link2_length_m=0.0, beta=(1.9, 0.18, 0.25))
    with pytest.raises(ConfigError, match=r"beta must hold 3 values .* got \(1.0, 2.0\)"):
        ArmParams(link1_length_m=0.4, link2_length_m=0.35, beta=(1.0, 2.0))  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"positive definite mass matrix .* beta=\(0.2, 0.18"):
        ArmParams(link1_length_m=0.4, link2_length_m=0.35, beta=(0.2, 0.18, 0.3))
    with pytest.raises(ConfigError, match="from_links needs two LinkParams, got float"):
        ArmParams.from_links(1.0, 2.0)  # type: ignore[arg-type]
