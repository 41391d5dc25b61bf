"""Wall geometry and joint-space projections against identities and finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest

from surface_following_core.constraint import (
    ConstraintState,
    Wall,
    constraint_state,
    wall_reachable,
)
from surface_following_core.errors import (
    ConfigError,
    NonFiniteError,
    ReachError,
    ShapeError,
    SingularityError,
)
from surface_following_core.kinematics import forward, inverse, jacobian
from surface_following_core.params import ArmParams

ARM = ArmParams(link1_length_m=0.4, link2_length_m=0.35, beta=(1.9, 0.18, 0.25))
WALL = Wall(d_m=0.55, alpha_rad=0.3)


def _random_state(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    q = np.array([rng.uniform(-math.pi, math.pi), rng.uniform(0.2, math.pi - 0.2)])
    q[1] *= rng.choice([-1.0, 1.0])
    return q, rng.uniform(-5.0, 5.0, size=2)


def test_wall_normal_and_tangent_follow_the_conventions() -> None:
    np.testing.assert_allclose(WALL.normal, [math.cos(0.3), math.sin(0.3)])
    np.testing.assert_allclose(WALL.tangent, [-math.sin(0.3), math.cos(0.3)])
    assert WALL.normal @ WALL.tangent == pytest.approx(0.0, abs=1e-16)
    # (n, t) is right-handed: t is n turned by +90 degrees.
    assert WALL.normal[0] * WALL.tangent[1] - WALL.normal[1] * WALL.tangent[0] == pytest.approx(1)


def test_wall_vectors_are_read_only() -> None:
    with pytest.raises(ValueError, match="read-only"):
        WALL.normal[0] = 2.0


def test_phi_is_signed_distance_negative_on_the_robot_side() -> None:
    assert WALL.phi(np.zeros(2)) == pytest.approx(-0.55 * math.cos(0.3))
    assert WALL.phi(WALL.point_m) == 0.0
    on_line = WALL.point_m + 0.37 * WALL.tangent
    assert WALL.phi(on_line) == pytest.approx(0.0, abs=1e-15)
    assert WALL.phi(on_line + 0.01 * WALL.normal) == pytest.approx(0.01)
    assert WALL.phi(on_line - 0.02 * WALL.normal) == pytest.approx(-0.02)


def test_closest_point_lies_on_the_wall_along_the_normal() -> None:
    x = np.array([0.2, 0.4])
    foot = WALL.closest_point(x)
    assert WALL.phi(foot) == pytest.approx(0.0, abs=1e-15)
    offset = x - foot
    assert offset @ WALL.tangent == pytest.approx(0.0, abs=1e-15)


@pytest.mark.parametrize("zeta", [0.0, 0.0025, 0.005, -0.003])
def test_shifted_wall_is_the_nominal_moved_by_zeta_towards_the_robot(zeta: float) -> None:
    true_wall = WALL.shifted_towards_robot(zeta)
    assert true_wall.alpha_rad == WALL.alpha_rad
    assert true_wall.d_m == pytest.approx(WALL.d_m - zeta / math.cos(WALL.alpha_rad))
    # Every point of the true wall sits at phi = -zeta of the nominal one.
    for s in (-0.3, 0.0, 0.2):
        point = true_wall.point_m + s * true_wall.tangent
        assert WALL.phi(point) == pytest.approx(-zeta, abs=1e-15)


def test_wall_rejects_bad_geometry() -> None:
    with pytest.raises(ConfigError, match=r"\|alpha\| < pi/2, got 1.5708"):
        Wall(d_m=0.5, alpha_rad=1.5708)
    with pytest.raises(ConfigError, match=r"Wall.d_m must be > 0, got -0.1"):
        Wall(d_m=-0.1, alpha_rad=0.0)
    with pytest.raises(NonFiniteError, match=r"Wall.alpha_rad must be finite"):
        Wall(d_m=0.5, alpha_rad=math.nan)
    with pytest.raises(NonFiniteError, match="zeta_m must be finite"):
        WALL.shifted_towards_robot(math.inf)
    with pytest.raises(ShapeError, match="x must have shape"):
        WALL.phi(np.zeros(3))


def test_projections_are_complementary_orthogonal_projectors() -> None:
    rng = np.random.default_rng(20)
    for _ in range(100):
        q, qd = _random_state(rng)
        s = constraint_state(ARM, WALL, q, qd)
        np.testing.assert_allclose(s.P, s.P.T, atol=1e-15)
        np.testing.assert_allclose(s.P @ s.P, s.P, atol=1e-12)
        np.testing.assert_allclose(s.Q @ s.Q, s.Q, atol=1e-12)
        np.testing.assert_allclose(s.P + s.Q, np.eye(2), atol=1e-15)
        np.testing.assert_allclose(s.P @ s.a, s.a, atol=1e-12)
        np.testing.assert_allclose(s.Q @ s.a, np.zeros(2), atol=1e-12)
        assert np.trace(s.P) == pytest.approx(1.0)
        assert s.v @ s.v_bar == pytest.approx(1.0)
        np.testing.assert_allclose(s.Q_dot, -s.P_dot, atol=0.0)


def test_constraint_state_matches_kinematics() -> None:
    rng = np.random.default_rng(21)
    for _ in range(50):
        q, qd = _random_state(rng)
        s = constraint_state(ARM, WALL, q, qd)
        j = jacobian(ARM, q)
        x = forward(ARM, q)
        np.testing.assert_allclose(s.jacobian, j, atol=1e-15)
        np.testing.assert_allclose(s.x_m, x, atol=1e-15)
        np.testing.assert_allclose(s.a, j.T @ WALL.normal, atol=1e-15)
        assert s.a_norm == pytest.approx(np.linalg.norm(j.T @ WALL.normal))
        assert s.phi_m == pytest.approx(WALL.phi(x), abs=1e-15)
        assert s.normal_velocity == pytest.approx(WALL.normal @ j @ qd, abs=1e-14)
        assert s.phi_dot_mps == s.normal_velocity
        assert s.tangential_velocity_mps == pytest.approx(WALL.tangent @ j @ qd, abs=1e-14)
        np.testing.assert_allclose(s.v, s.a, atol=0.0)
        np.testing.assert_allclose(s.v_bar, s.a / (s.a @ s.a), atol=1e-14)


def test_time_derivatives_match_central_differences_along_a_trajectory() -> None:
    rng = np.random.default_rng(22)
    h = 1e-6
    for _ in range(50):
        q0, qd0 = _random_state(rng)
        qdd0 = rng.uniform(-20.0, 20.0, size=2)

        def at(t: float, q0=q0, qd0=qd0, qdd0=qdd0) -> ConstraintState:
            return constraint_state(ARM, WALL, q0 + qd0 * t + 0.5 * qdd0 * t * t, qd0 + qdd0 * t)

        now, ahead, behind = at(0.0), at(h), at(-h)
        for name, rate in [
            ("P", "P_dot"),
            ("Q", "Q_dot"),
            ("v_bar", "v_bar_dot"),
            ("a", "a_dot"),
            ("jacobian", "jacobian_dot"),
        ]:
            numeric = (getattr(ahead, name) - getattr(behind, name)) / (2 * h)
            np.testing.assert_allclose(getattr(now, rate), numeric, atol=1e-6, err_msg=rate)
        assert now.phi_dot_mps == pytest.approx((ahead.phi_m - behind.phi_m) / (2 * h), abs=1e-8)


def test_constraint_state_fails_loudly_at_the_singularity() -> None:
    # Stretched arm (q2 = 0) with the wall normal along the arm: a = J^T n = 0.
    wall = Wall(d_m=0.8, alpha_rad=0.0)
    with pytest.raises(SingularityError, match=r"\|a\| = \|J\^T n\| = 0 m/rad < min_norm"):
        constraint_state(ARM, wall, np.zeros(2), np.zeros(2))
    # For q1 = 0 and n = +x, a = -l2 sin q2 (1, 1): |a| = sqrt(2) l2 |sin q2|.
    with pytest.raises(SingularityError, match=r"\|a\| = .* < min_norm = 0.01"):
        constraint_state(ARM, wall, np.array([0.0, 0.02]), np.zeros(2), min_norm=0.01)
    state = constraint_state(ARM, wall, np.array([0.0, 0.04]), np.zeros(2), min_norm=0.01)
    assert state.a_norm == pytest.approx(math.sqrt(2.0) * ARM.link2_length_m * math.sin(0.04))


def test_constraint_state_rejects_bad_inputs() -> None:
    with pytest.raises(ShapeError, match="qd must have shape"):
        constraint_state(ARM, WALL, np.zeros(2), np.zeros(3))
    with pytest.raises(NonFiniteError, match="q must be finite"):
        constraint_state(ARM, WALL, np.array([math.nan, 1.0]), np.zeros(2))
    with pytest.raises(ConfigError, match="min_norm must be > 0, got -1"):
        constraint_state(ARM, WALL, np.array([0.0, 1.0]), np.zeros(2), min_norm=-1)


def test_wall_reachable_returns_the_half_chord_inside_the_reach() -> None:
    reach = ARM.link1_length_m + ARM.link2_length_m
    distance = WALL.d_m * math.cos(WALL.alpha_rad)
    half = wall_reachable(ARM, WALL)
    assert half == pytest.approx(math.sqrt(reach**2 - distance**2))
    # Both chord ends are exactly at full reach, and a point inside it is reachable.
    foot = WALL.closest_point(np.zeros(2))
    for sign in (-1.0, 1.0):
        assert np.linalg.norm(foot + sign * half * WALL.tangent) == pytest.approx(reach)
    inner = foot + 0.9 * half * WALL.tangent
    np.testing.assert_allclose(forward(ARM, inverse(ARM, inner)), inner, atol=1e-12)
    shorter = wall_reachable(ARM, WALL, margin_m=0.05)
    assert shorter == pytest.approx(math.sqrt((reach - 0.05) ** 2 - distance**2))


def test_wall_reachable_raises_when_the_wall_is_out_of_reach() -> None:
    far = Wall(d_m=0.9, alpha_rad=0.2)
    with pytest.raises(ReachError, match=r"wall \(d=0.9 m, alpha=0.2 rad\) is .* beyond the"):
        wall_reachable(ARM, far)
    with pytest.raises(ReachError, match=r"reach l1 \+ l2 - margin = 0.45"):
        wall_reachable(ARM, WALL, margin_m=0.3)
    with pytest.raises(ReachError, match="leaves no reachable disc"):
        wall_reachable(ARM, WALL, margin_m=1.0)
    with pytest.raises(ConfigError, match="margin_m must be >= 0"):
        wall_reachable(ARM, WALL, margin_m=-0.1)
