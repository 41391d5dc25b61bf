"""Control laws: closed forms, the Lyapunov function (17)/(19), and closed loops on RK4."""

from __future__ import annotations

import math

import numpy as np
import pytest

from surface_following_core.constraint import Wall, constraint_state
from surface_following_core.control import (
    ControlGains,
    ControllerState,
    JointReference,
    brake_torque,
    control_step,
    lyapunov,
    lyapunov_rate,
    lyapunov_rate_bound,
    smoothed_sign,
)
from surface_following_core.dynamics import (
    coriolis_matrix,
    inverse_dynamics,
    mass_matrix,
    regressor,
    rk4_step,
)
from surface_following_core.errors import ConfigError, NonFiniteError, ShapeError
from surface_following_core.kinematics import inverse
from surface_following_core.params import ArmParams, LinkParams
from surface_following_core.phase import Phase

ARM = ArmParams.from_links(
    LinkParams(length_m=0.40, mass_kg=9.0, com_m=0.20, inertia_kgm2=0.30),
    LinkParams(length_m=0.35, mass_kg=2.8, com_m=0.17, inertia_kgm2=0.04),
)
BETA = ARM.beta_array()
WALL = Wall(d_m=0.55, alpha_rad=0.0)
GAINS = ControlGains()


def sinusoid(t: float) -> JointReference:
    """A smooth joint trajectory inside the workspace, away from singularities."""
    q0 = np.array([-0.3, 1.4])
    amplitude = np.array([0.25, 0.3])
    omega = np.array([2.0, 3.0])
    return JointReference(
        q=q0 + amplitude * np.sin(omega * t),
        qd=amplitude * omega * np.cos(omega * t),
        qdd=-amplitude * omega**2 * np.sin(omega * t),
    )


def simulate(
    phase: Phase,
    gains: ControlGains,
    beta_0: np.ndarray,
    duration_s: float,
    dt_s: float = 1e-3,
    substeps: int = 4,
    q_offset: tuple[float, float] = (0.05, -0.05),
) -> dict[str, np.ndarray]:
    """Run the law on the core's own rigid-body model (RK4 of Eq. 23, no contact)."""
    state = ControllerState.initial(beta_0)
    ref = sinusoid(0.0)
    q = ref.q + np.asarray(q_offset)
    qd = ref.qd.copy()
    log: dict[str, list] = {"t": [], "e": [], "V": [], "Vdot": [], "bound": [], "tau": []}
    steps = round(duration_s / dt_s)
    for k in range(steps):
        t = k * dt_s
        ref = sinusoid(t)
        constraint = None if phase is Phase.FREE else constraint_state(ARM, WALL, q, qd)
        out = control_step(phase, gains, state, q, qd, ref, dt_s, constraint)
        log["t"].append(t)
        log["e"].append(np.linalg.norm(q - ref.q))
        log["V"].append(lyapunov(BETA, q, out.e_v, state.beta_hat, gains.gamma))
        log["Vdot"].append(lyapunov_rate(gains, out.e_v, constraint))
        log["bound"].append(lyapunov_rate_bound(gains, out.e_v, constraint))
        log["tau"].append(out.tau_nm)
        state = out.state
        for _ in range(substeps):
            q, qd = rk4_step(BETA, q, qd, out.tau_nm, dt_s / substeps)
    return {key: np.asarray(value) for key, value in log.items()}


def test_free_law_with_exact_parameters_is_computed_torque_on_the_reference() -> None:
    ref = sinusoid(0.3)
    q = ref.q + np.array([0.01, -0.02])
    qd = ref.qd + np.array([0.1, 0.05])
    out = control_step(Phase.FREE, GAINS, ControllerState.initial(BETA), q, qd, ref, 1e-3)
    lp = np.asarray(GAINS.lambda_p_per_s)
    qd_r = ref.qd - lp * (q - ref.q)
    qdd_r = ref.qdd - lp * (qd - ref.qd)
    expected = (
        mass_matrix(BETA, q) @ qdd_r
        + coriolis_matrix(BETA, q, qd) @ qd_r
        - np.asarray(GAINS.f_v_nms_per_rad) * (qd - qd_r)
    )
    np.testing.assert_allclose(out.tau_unsaturated_nm, expected, rtol=1e-12, atol=1e-12)


def test_adaptation_follows_minus_gamma_inverse_regressor_transpose_error() -> None:
    ref = sinusoid(0.1)
    q = ref.q + np.array([0.02, 0.01])
    qd = ref.qd
    state = ControllerState.initial(0.7 * BETA)
    out = control_step(Phase.FREE, GAINS, state, q, qd, ref, 1e-3)
    y = regressor(q, qd, out.qd_r, out.qdd_r)
    expected = 0.7 * BETA - (y.T @ out.e_v) / np.asarray(GAINS.gamma) * 1e-3
    np.testing.assert_allclose(out.state.beta_hat, expected, rtol=1e-12)


def test_adaptive_law_tracks_with_parameters_30_percent_wrong() -> None:
    log = simulate(Phase.FREE, GAINS, 0.7 * BETA, duration_s=6.0)
    start, end = log["e"][:50].max(), log["e"][-1000:].max()
    assert start > 0.05
    assert end < 2e-3, f"tracking error after 5 s: {end:.2e} rad"


def test_lyapunov_function_never_increases_in_free_motion() -> None:
    log = simulate(Phase.FREE, GAINS, 0.7 * BETA, duration_s=3.0, dt_s=2e-4, substeps=2)
    increments = np.diff(log["V"])
    # Sampled-data integration error only: far below the decrease of V over the run.
    assert increments.max() < 1e-5 * log["V"][0]
    # β̃ need not vanish (no persistent excitation), but the velocity-error part of V does.
    parameter_part_0 = 0.5 * np.sum(np.asarray(GAINS.gamma) * (0.3 * BETA) ** 2)
    kinetic_part_0 = log["V"][0] - parameter_part_0
    assert kinetic_part_0 > 0.1
    assert log["V"][0] - log["V"][-1] > 0.5 * kinetic_part_0


def test_transition_law_without_impact_obeys_the_bound_of_eq_19() -> None:
    gains = ControlGains(lambda_tn_nm=3.0)
    log = simulate(Phase.TRANSITION, gains, 0.7 * BETA, duration_s=1.0, dt_s=1e-4, substeps=1)
    assert np.all(log["Vdot"] <= log["bound"] + 1e-12)
    measured = np.diff(log["V"]) / np.diff(log["t"])
    # The finite-difference rate of V follows Eq. (18) and hence the bound (19).
    allowed = np.maximum(log["bound"][:-1], log["bound"][1:])
    scale = np.abs(log["bound"]).max()
    assert np.all(measured <= allowed + 0.02 * scale)
    assert log["V"][-1] < log["V"][0]


def test_transition_term_acts_only_along_the_wall_normal() -> None:
    ref = sinusoid(0.2)
    q = ref.q + np.array([0.01, 0.0])
    qd = ref.qd + np.array([0.2, -0.1])
    constraint = constraint_state(ARM, WALL, q, qd)
    state = ControllerState.initial(BETA)
    free = control_step(Phase.FREE, GAINS, state, q, qd, ref, 1e-3)
    transition = control_step(Phase.TRANSITION, GAINS, state, q, qd, ref, 1e-3, constraint)
    delta = transition.tau_unsaturated_nm - free.tau_unsaturated_nm
    expected = -GAINS.lambda_tn_nm * constraint.P @ np.sign(constraint.P @ free.e_v)
    np.testing.assert_allclose(delta, expected, atol=1e-12)
    np.testing.assert_allclose(constraint.Q @ delta, 0.0, atol=1e-12)


def test_motion_force_law_holds_45_n_statically_with_the_exact_feedforward() -> None:
    x = np.array([WALL.d_m, 0.05])
    q = inverse(ARM, x)
    zero = np.zeros(2)
    constraint = constraint_state(ARM, WALL, q, zero)
    ref = JointReference(q=q, qd=zero, qdd=zero)
    state = ControllerState.initial(BETA)
    out = control_step(
        Phase.CONSTRAINED, GAINS, state, q, zero, ref, 1e-3, constraint, f_n=GAINS.f_nd_n
    )
    jacobian_t_n = constraint.jacobian.T @ WALL.normal
    np.testing.assert_allclose(out.tau_nm, jacobian_t_n * 45.0, rtol=1e-12)
    assert out.state.force_error_integral_ns == 0.0


def test_force_integral_moves_the_reference_into_the_wall_when_force_is_low() -> None:
    x = np.array([WALL.d_m, 0.0])
    q = inverse(ARM, x)
    zero = np.zeros(2)
    constraint = constraint_state(ARM, WALL, q, zero)
    ref = JointReference(q=q, qd=zero, qdd=zero)
    state = ControllerState(beta_hat=BETA, force_error_integral_ns=-2.0, phase=Phase.CONSTRAINED)
    out = control_step(Phase.CONSTRAINED, GAINS, state, q, zero, ref, 1e-3, constraint, f_n=20.0)
    normal_speed = WALL.normal @ (constraint.jacobian @ out.qd_r)
    assert normal_speed == pytest.approx(GAINS.beta_f * 2.0, rel=1e-9)
    assert out.state.force_error_integral_ns == pytest.approx(-2.0 - 25.0 * 1e-3)


def test_force_integral_stops_while_the_torque_saturates() -> None:
    x = np.array([WALL.d_m, 0.0])
    q = inverse(ARM, x)
    qd = np.array([-15.0, 15.0])  # a violent bounce: the law saturates both motors
    constraint = constraint_state(ARM, WALL, q, qd)
    ref = JointReference(q=q, qd=np.zeros(2), qdd=np.zeros(2))
    state = ControllerState(beta_hat=BETA, force_error_integral_ns=1.5, phase=Phase.CONSTRAINED)
    out = control_step(Phase.CONSTRAINED, GAINS, state, q, qd, ref, 1e-3, constraint, f_n=0.0)
    assert out.saturated
    assert np.all(np.abs(out.tau_nm) <= np.asarray(GAINS.torque_limit_nm))
    assert out.state.force_error_integral_ns == 1.5


def test_force_integral_is_clamped_at_its_limit() -> None:
    gains = ControlGains(force_integral_limit_ns=0.01)
    x = np.array([WALL.d_m, 0.0])
    q = inverse(ARM, x)
    zero = np.zeros(2)
    constraint = constraint_state(ARM, WALL, q, zero)
    ref = JointReference(q=q, qd=zero, qdd=zero)
    state = ControllerState(beta_hat=BETA, phase=Phase.CONSTRAINED)
    out = control_step(Phase.CONSTRAINED, gains, state, q, zero, ref, 1e-3, constraint, f_n=0.0)
    assert out.state.force_error_integral_ns == -0.01


def test_integrals_restart_when_the_phase_changes() -> None:
    state = ControllerState(
        beta_hat=BETA,
        position_error_integral=np.array([1.0, 1.0]),
        force_error_integral_ns=3.0,
        phase=Phase.CONSTRAINED,
    )
    ref = sinusoid(0.0)
    out = control_step(Phase.FREE, GAINS, state, ref.q, ref.qd, ref, 1e-3)
    assert out.state.phase is Phase.FREE
    assert out.state.force_error_integral_ns == 0.0
    np.testing.assert_allclose(out.state.position_error_integral, 0.0)


def test_motion_force_law_tracks_along_a_moving_reference_with_its_own_derivatives() -> None:
    # tau must equal inverse dynamics on (q̇_r, q̈_r) with the law's feedback and feed-forward.
    q_wall = inverse(ARM, np.array([WALL.d_m, 0.0]))
    ref = JointReference(q=q_wall, qd=np.zeros(2), qdd=np.zeros(2))
    q = ref.q + np.array([0.002, -0.001])
    qd = np.array([0.3, -0.2])
    constraint = constraint_state(ARM, WALL, q, qd)
    state = ControllerState(beta_hat=BETA, force_error_integral_ns=0.5, phase=Phase.CONSTRAINED)
    out = control_step(Phase.CONSTRAINED, GAINS, state, q, qd, ref, 1e-3, constraint, f_n=40.0)
    expected = (
        mass_matrix(BETA, q) @ out.qdd_r
        + coriolis_matrix(BETA, q, qd) @ out.qd_r
        - np.asarray(GAINS.f_v_nms_per_rad) * out.e_v
        + constraint.v * GAINS.f_nd_n
    )
    np.testing.assert_allclose(out.tau_unsaturated_nm, expected, rtol=1e-12)
    # and inverse_dynamics agrees with M q̈ + C q̇ when q̇_r = q̇
    np.testing.assert_allclose(
        inverse_dynamics(BETA, q, qd, out.qdd_r),
        mass_matrix(BETA, q) @ out.qdd_r + coriolis_matrix(BETA, q, qd) @ qd,
        rtol=1e-12,
    )


def test_boundary_layer_makes_the_sign_linear_inside_it() -> None:
    x = np.array([-2.0, -0.05, 0.0, 0.05, 2.0])
    np.testing.assert_array_equal(smoothed_sign(x, 0.0), [-1.0, -1.0, 0.0, 1.0, 1.0])
    np.testing.assert_allclose(smoothed_sign(x, 0.1), [-1.0, -0.5, 0.0, 0.5, 1.0])


def test_lyapunov_function_is_the_closed_form_of_eq_17() -> None:
    q = np.array([0.2, 1.1])
    e_v = np.array([0.3, -0.4])
    beta_hat = BETA * 1.1
    m = mass_matrix(BETA, q)
    expected = 0.5 * e_v @ m @ e_v + 0.5 * np.sum(np.asarray(GAINS.gamma) * (0.1 * BETA) ** 2)
    assert lyapunov(BETA, q, e_v, beta_hat, GAINS.gamma) == pytest.approx(expected, rel=1e-12)


def test_transition_and_constrained_phases_need_the_constraint_state() -> None:
    ref = sinusoid(0.0)
    state = ControllerState.initial(BETA)
    with pytest.raises(ConfigError, match="TRANSITION needs the constraint state"):
        control_step(Phase.TRANSITION, GAINS, state, ref.q, ref.qd, ref, 1e-3)


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("lambda_p_per_s", (30.0, 0.0), r"lambda_p_per_s\[1\] must be > 0"),
        ("f_v_nms_per_rad", (-1.0, 5.0), r"f_v_nms_per_rad\[0\] must be > 0"),
        ("gamma", (1.0, 1.0), r"gamma must have shape \(3,\)"),
        ("f_nd_n", 0.0, "f_nd_n must be > 0"),
        ("lambda_tn_nm", -1.0, "lambda_tn_nm must be >= 0"),
        ("torque_limit_nm", (245.0, math.inf), "torque_limit_nm must be finite"),
    ],
)
def test_bad_gains_are_rejected_naming_the_field(field: str, value: object, message: str) -> None:
    with pytest.raises((ConfigError, ShapeError, NonFiniteError), match=message):
        ControlGains(**{field: value})


def test_bad_initial_parameters_are_rejected() -> None:
    with pytest.raises(NonFiniteError, match="beta_0 must be finite"):
        ControllerState.initial(np.array([1.0, math.nan, 0.1]))
    ref = sinusoid(0.0)
    with pytest.raises(ConfigError, match="dt_s must be > 0"):
        control_step(Phase.FREE, GAINS, ControllerState.initial(BETA), ref.q, ref.qd, ref, 0.0)


def test_brake_torque_is_minus_damping_times_velocity_below_the_limits() -> None:
    brake = brake_torque(np.array([0.5, -2.0]), (20.0, 5.0), (245.0, 40.0))
    np.testing.assert_array_equal(brake.tau_nm, [-10.0, 10.0])
    np.testing.assert_array_equal(brake.tau_unsaturated_nm, [-10.0, 10.0])
    assert not brake.saturated


def test_brake_torque_saturates_per_joint_and_keeps_the_unsaturated_value() -> None:
    brake = brake_torque(np.array([-20.0, 10.0]), (20.0, 5.0), (245.0, 40.0))
    np.testing.assert_array_equal(brake.tau_nm, [245.0, -40.0])
    np.testing.assert_array_equal(brake.tau_unsaturated_nm, [400.0, -50.0])
    assert brake.saturated


def test_brake_torque_exactly_at_the_limit_is_not_saturated() -> None:
    brake = brake_torque(np.array([0.0, -8.0]), (20.0, 5.0), (245.0, 40.0))
    np.testing.assert_array_equal(brake.tau_nm, [0.0, 40.0])
    assert not brake.saturated


def test_brake_torque_always_opposes_the_motion() -> None:
    rng = np.random.default_rng(3)
    for _ in range(100):
        qd = rng.uniform(-30.0, 30.0, size=2)
        brake = brake_torque(qd, GAINS.f_v_nms_per_rad, GAINS.torque_limit_nm)
        assert np.all(brake.tau_nm * qd <= 0.0)
        assert np.all(np.abs(brake.tau_nm) <= np.asarray(GAINS.torque_limit_nm))
