"""Property test of the whole in-process loop over the contacts the paper's task can meet.

Every contact is a phase decision (``surface_following_core.phase``, ``task``), so whatever
the wall's true position, angle and contact physics, and whichever mode, a run of
``surface_following.run.inprocess`` must

* finish without an exception, every servo step logged up to the end of the tail;
* command only finite torques within the motor limits ``torque_limit_nm`` (per joint);
* keep SAFE_STOP once it entered it (the brake is terminal);
* leave the arm at rest: the tip's speed stays below :data:`REST_SPEED_BOUND_MPS` on every
  servo step of the last :data:`REST_WINDOW_S` (ground-truth tip positions of the plant).

The check is :func:`check_contact_run`, one definition shared with the long hand-run fuzz
``fuzz_contacts.py`` beside this file. The CI run is derandomized (the same examples every
time, no example database written into the work tree), bounded in examples, with one short
cycle per run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from surface_following.run import inprocess

# One short cycle: the hold at C only needs to cover the F/T tare (300 samples at 3 kHz =
# 0.1 s), the hold at A the 0.03 s dwell of the transition; CD and BC keep the paper-like
# 1.0 s / 0.8 s (a faster free motion would test torque saturation, not contact).
SHORT_TRAJECTORY: dict[str, Any] = {
    "cycles": 1,
    "rest_s": 0.2,
    "a_dwell_s": 0.1,
    "ab_duration_s": 0.75,
    "tail_s": 0.7,
}

# Tip effective mass at the wall for the damping ratio (plant.py: 1.9-4.2 kg over the
# postures, 2.1 kg at the measured one) [kg].
TIP_EFFECTIVE_MASS_KG = 2.1

# "At rest": the tip slower than 5 mm/s on every servo step of the last 50 ms. The bound is
# two orders below the task's speeds (planned peaks 0.34-0.56 m/s on CD, DA, AB, BC) and 4x
# below the supervisor's delta = 20 mm/s for "no normal motion"; a tip held at C under
# control jitters by encoder counts (2 pi / 156,400 rad = 14-24 um at the tip), well under
# 1 mm/s. A braked arm (SAFE_STOP, fault) loses its speed as exp(-t / tau) with
# tau <= 0.107 s on the planned path (slowest eigenvalue of M(q)^-1 F_v, F_v = [20, 5]
# N m s/rad, URDF beta, sampled every 5 ms for alpha = -20, 0, 20 deg): from the fastest
# planned speed 0.56 m/s it falls below the bound within 0.107 ln(0.56 / 0.005) = 0.50 s,
# inside tail_s less the window (0.65 s) even for a stop at the very end of the plan.
# (fuzz_contacts.py, 1000 examples, seeds 1 and 2: the largest speed was 0.70 mm/s.)
REST_WINDOW_S = 0.05
REST_SPEED_BOUND_MPS = 0.005


@dataclass(frozen=True)
class RunSummary:
    """What one checked run did, for the fuzz script's statistics.

    Attributes:
        phases: the phases the run went through, in order of first appearance.
        final_phase: the phase at the last step.
        max_tau_ratio: largest ``|tau_i| / torque_limit_i`` over the run (<= 1).
        rest_speed_mps: largest tip speed over the last ``REST_WINDOW_S`` [m/s].
        max_true_normal_force_n: largest true contact normal force [N].
        steps: servo steps logged.
    """

    phases: tuple[str, ...]
    final_phase: str
    max_tau_ratio: float
    rest_speed_mps: float
    max_true_normal_force_n: float
    steps: int


def planned_duration_s(values: dict[str, Any]) -> float:
    """Simulated time a run of ``values`` lasts: the cycles of CDABC plus the tail [s]."""
    cycle_s = sum(
        values[name]
        for name in (
            "rest_s",
            "cd_duration_s",
            "da_duration_s",
            "a_dwell_s",
            "ab_duration_s",
            "bc_duration_s",
        )
    )
    return values["cycles"] * cycle_s + values["tail_s"]


def case_values(case: dict[str, Any]) -> dict[str, Any]:
    """Every parameter of a run: paper.yaml, then ``SHORT_TRAJECTORY``, then ``case``."""
    return inprocess.values_from_params_file(
        inprocess.default_params_file(), {**SHORT_TRAJECTORY, **case}
    )


def check_contact_run(case: dict[str, Any]) -> RunSummary:
    """Run the in-process loop on ``SHORT_TRAJECTORY`` + ``case`` (parameter overrides) and
    assert the properties of the module docstring; returns what the run did."""
    values = case_values(case)
    return check_run_log(values, inprocess.run(values).arrays())


def check_run_log(values: dict[str, Any], log: dict[str, np.ndarray]) -> RunSummary:
    """Assert the properties on ``log`` (``RunLog.arrays()``) of a run of ``values``."""
    stamps_ns = log["stamp_ns"].astype(np.int64)
    period_ns = round(1e9 / values["servo_rate_hz"])
    assert np.all(np.diff(stamps_ns) == period_ns), "servo stamps are not one period apart"
    end_ns = round(planned_duration_s(values) * 1e9)
    assert abs(int(stamps_ns[-1]) - end_ns) < period_ns, (
        f"the run stopped at {stamps_ns[-1]} ns, planned end {end_ns} ns"
    )

    tau_nm = log["tau_nm"]
    limit_nm = np.asarray(values["torque_limit_nm"], dtype=float)
    assert tau_nm.shape == (len(stamps_ns), 2)
    assert np.all(np.isfinite(tau_nm)), (
        f"non-finite torque at steps {np.argwhere(~np.isfinite(tau_nm))[:5].tolist()}"
    )
    ratio = np.abs(tau_nm) / limit_nm
    assert np.all(ratio <= 1.0), (
        f"torque above the motor limit {limit_nm}: max ratio {ratio.max(axis=0)}"
    )

    phases = [str(p) for p in log["phase"]]
    if "SAFE_STOP" in phases:
        first = phases.index("SAFE_STOP")
        later = set(phases[first:])
        assert later == {"SAFE_STOP"}, f"left SAFE_STOP after step {first}: {sorted(later)}"

    tip_m = log["tip_m"]
    speed_mps = np.linalg.norm(np.diff(tip_m, axis=0), axis=1) / (np.diff(stamps_ns) * 1e-9)
    window = stamps_ns[1:] >= stamps_ns[-1] - round(REST_WINDOW_S * 1e9)
    rest_speed = float(speed_mps[window].max())
    assert rest_speed < REST_SPEED_BOUND_MPS, (
        f"the arm is not at rest at the end: tip speed up to {rest_speed * 1e3:.2f} mm/s over "
        f"the last {REST_WINDOW_S * 1e3:.0f} ms (bound {REST_SPEED_BOUND_MPS * 1e3:.1f} mm/s), "
        f"final phase {phases[-1]}"
    )
    return RunSummary(
        phases=tuple(dict.fromkeys(phases)),
        final_phase=phases[-1],
        max_tau_ratio=float(ratio.max()),
        rest_speed_mps=rest_speed,
        max_true_normal_force_n=float(np.max(log["normal_force_true_n"])),
        steps=len(stamps_ns),
    )


@st.composite
def contact_cases(draw: st.DrawFn) -> dict[str, Any]:
    """Parameter overrides of one run: the wall's uncertainty and angle, the contact's
    physics, the impact speed, the noise and the mode.

    The nominal and the true wall share the angle (the uncertainty is the position, as in
    the paper). The stiffness is drawn on a log10 scale over 1e4-5e6 N/m, the damping as a
    ratio in [0, 1] of the critical ``2 sqrt(k m)`` with the tip's effective mass;
    ``da_duration_s`` 0.2-2 s sets the impact speed (up to 0.53 m/s at zeta = 20 mm).
    """
    stiffness = 10.0 ** draw(st.floats(4.0, math.log10(5e6)))
    damping_ratio = draw(st.floats(0.0, 1.0))
    return {
        "zeta_mm": draw(st.floats(-10.0, 20.0)),
        "wall_alpha_deg": draw(st.floats(-20.0, 20.0)),
        "contact_stiffness_n_per_m": stiffness,
        "contact_damping_ns_per_m": damping_ratio
        * 2.0
        * math.sqrt(stiffness * TIP_EFFECTIVE_MASS_KG),
        "restitution": draw(st.floats(0.0, 0.9)),
        "da_duration_s": draw(st.floats(0.2, 2.0)),
        "seed": draw(st.integers(0, 2**31 - 1)),
        "mode": draw(st.sampled_from(["direct", "transition"])),
    }


@settings(
    max_examples=12,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(case=contact_cases())
# Corners of the strategy, always run. The hardest impact: the wall 20 mm closer met in the
# fastest DA (0.53 m/s), the stiffest undamped, most elastic contact, either mode (2.5 kN
# peaks of the true normal force, too short for the filtered, clipped F/T reading to trip a
# force limit).
@example(
    case={
        "zeta_mm": 20.0,
        "wall_alpha_deg": 20.0,
        "contact_stiffness_n_per_m": 5e6,
        "contact_damping_ns_per_m": 0.0,
        "restitution": 0.9,
        "da_duration_s": 0.2,
        "seed": 0,
        "mode": "direct",
    }
)
@example(
    case={
        "zeta_mm": 20.0,
        "wall_alpha_deg": -20.0,
        "contact_stiffness_n_per_m": 5e6,
        "contact_damping_ns_per_m": 0.0,
        "restitution": 0.9,
        "da_duration_s": 0.2,
        "seed": 0,
        "mode": "transition",
    }
)
# The wall 10 mm beyond the plan: CONSTRAINED on arrival at A in free space, the force loop
# pulls the tip to the softest, critically damped wall.
@example(
    case={
        "zeta_mm": -10.0,
        "wall_alpha_deg": 0.0,
        "contact_stiffness_n_per_m": 1e4,
        "contact_damping_ns_per_m": 2.0 * math.sqrt(1e4 * TIP_EFFECTIVE_MASS_KG),
        "restitution": 0.0,
        "da_duration_s": 2.0,
        "seed": 0,
        "mode": "transition",
    }
)
def test_every_contact_run_ends_at_rest_with_bounded_torques(case: dict[str, Any]) -> None:
    check_contact_run(case)


def _quiet_log(values: dict[str, Any]) -> dict[str, np.ndarray]:
    """A log of the planned length in which nothing happens: zero torque, FREE, tip still."""
    period_ns = round(1e9 / values["servo_rate_hz"])
    steps = round(planned_duration_s(values) * 1e9) // period_ns + 1
    return {
        "stamp_ns": np.arange(steps, dtype=np.int64) * period_ns,
        "tau_nm": np.zeros((steps, 2)),
        "phase": np.array(["FREE"] * steps, dtype="<U11"),
        "tip_m": np.tile([0.5, 0.1], (steps, 1)),
        "normal_force_true_n": np.zeros(steps),
    }


def _moving_at_the_end(log: dict[str, np.ndarray]) -> None:
    # 6 mm/s along x over the last 20 ms: above the 5 mm/s bound
    log["tip_m"][-20:, 0] += 6e-3 * 1e-3 * np.arange(1, 21)


def _over_the_limit(log: dict[str, np.ndarray]) -> None:
    log["tau_nm"][1000, 1] = -40.001


def _not_finite(log: dict[str, np.ndarray]) -> None:
    log["tau_nm"][500, 0] = np.nan


def _left_safe_stop(log: dict[str, np.ndarray]) -> None:
    log["phase"][1000:1010] = "SAFE_STOP"


def _stopped_early(log: dict[str, np.ndarray]) -> None:
    for name in log:
        log[name] = log[name][:-2]


@pytest.mark.parametrize(
    ("spoil", "message"),
    [
        (_moving_at_the_end, "not at rest"),
        (_over_the_limit, "above the motor limit"),
        (_not_finite, "non-finite torque"),
        (_left_safe_stop, "left SAFE_STOP"),
        (_stopped_early, "the run stopped at"),
    ],
)
def test_the_check_rejects_a_log_that_breaks_one_property(spoil, message: str) -> None:
    values = case_values({})
    check_run_log(values, _quiet_log(values))
    log = _quiet_log(values)
    spoil(log)
    with pytest.raises(AssertionError, match=message):
        check_run_log(values, log)
