"""The core's configs are built field by field from the parameters of the same name."""

from __future__ import annotations

import dataclasses

import pytest

from surface_following.params import settings
from surface_following.run.inprocess import default_params_file, values_from_params_file
from surface_following.sim.plant import PlantConfig
from surface_following_core.control import ControlGains
from surface_following_core.ft_pipeline import FtPipelineConfig
from surface_following_core.phase import PhaseConfig
from surface_following_core.trajectory import TrajectoryConfig

VALUES = values_from_params_file(default_params_file())
PARAMETERS = {spec.name for table in settings.ALL_TABLES for spec in table}

# config -> (its builder, fields given by hand, fields no parameter sets: core knobs)
BUILT = {
    TrajectoryConfig: (
        settings.trajectory_config,
        set(),
        {"min_singularity_distance", "later_cycles_use_actual_wall"},
    ),
    FtPipelineConfig: (
        lambda values: settings.ft_pipeline_config("ft_sensor", values),
        {"sample_rate_hz"},
        {"gravity_mps2", "reference_temperature_c", "rotation_tolerance"},
    ),
    PhaseConfig: (
        lambda values: settings.phase_config("phase_supervisor", values),
        {"penetration_threshold_m"},
        set(),
    ),
    ControlGains: (
        lambda values: settings.control_gains("surface_controller", values),
        {"f_nd_n"},
        set(),
    ),
    PlantConfig: (
        lambda values: settings.plant_config("arm_sim", values, (0.1, 1.2)),
        {"servo_rate_hz", "ft_rate_hz", "wall_alpha_rad", "zeta_m", "q0_rad"},
        {"gravity_mps2"},
    ),
}


def init_fields(config: type) -> set[str]:
    return {field.name for field in dataclasses.fields(config) if field.init}


@pytest.mark.parametrize("config", list(BUILT), ids=lambda c: c.__name__)
def test_only_the_core_knobs_keep_the_cores_default(config: type) -> None:
    _, given, knobs = BUILT[config]
    assert init_fields(config) - PARAMETERS - given == knobs


@pytest.mark.parametrize("config", list(BUILT), ids=lambda c: c.__name__)
def test_every_field_named_like_a_parameter_takes_its_value(config: type) -> None:
    build, given, _ = BUILT[config]
    built = build(VALUES)
    for name in init_fields(config) & PARAMETERS - given:
        value = VALUES[name]
        expected = tuple(value) if isinstance(value, list) else value
        assert getattr(built, name) == expected, name


def test_fields_from_other_units_are_converted() -> None:
    values = {**VALUES, "zeta_mm": 2.5, "wall_alpha_deg": 10.0, "penetration_threshold_m": 0.0}
    plant = settings.plant_config("arm_sim", values, (0.1, 1.2))
    assert plant.zeta_m == pytest.approx(2.5e-3)
    assert plant.wall_alpha_rad == pytest.approx(0.17453292519943295)
    assert plant.q0_rad == (0.1, 1.2)
    assert settings.phase_config("phase_supervisor", values).penetration_threshold_m is None
    assert settings.control_gains("surface_controller", values).f_nd_n == 45.0
    pipeline = settings.ft_pipeline_config("ft_sensor", values)
    assert pipeline.sample_rate_hz == 3000.0
