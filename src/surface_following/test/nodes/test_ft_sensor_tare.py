"""ft_sensor's tare rule (`request_tare`): accepted with the tool free, refused otherwise.

The rule is a plain function of the pipeline and the latest phase, so it is tested here on
a core pipeline without ROS; the graph test (test/test_ft_tare.py) calls the service.
"""

from __future__ import annotations

import numpy as np
import pytest

from surface_following.nodes.ft_sensor import request_tare
from surface_following_core.ft_pipeline import FtPipeline, FtPipelineConfig
from surface_following_core.phase import Phase

TARE_SAMPLES = 300
RATE_HZ = 3000.0


def pipeline(tared: bool = True) -> FtPipeline:
    """A weightless, drift-free pipeline of 300 tare samples at 3 kHz, tared on zeros."""
    made = FtPipeline(
        FtPipelineConfig(
            sample_rate_hz=RATE_HZ,
            cutoff_hz=100.0,
            tare_samples=TARE_SAMPLES,
            tool_mass_kg=0.0,
            tool_com_in_sensor_m=(0.0, 0.0, 0.0),
            temperature_coefficients_per_k=(0.0,) * 6,
        )
    )
    for _ in range(TARE_SAMPLES if tared else TARE_SAMPLES - 1):
        made.step(np.zeros(6), np.eye(3), 25.0)
    return made


@pytest.mark.parametrize("phase", [Phase.FREE.value, None])
def test_a_tare_with_the_tool_free_is_accepted_with_its_samples_and_duration(
    phase: str | None,
) -> None:
    tared = pipeline()
    success, message = request_tare(tared, phase)
    assert success is True
    assert message == "re-taring from the next 300 samples (0.1 s)"
    assert tared.retaring


@pytest.mark.parametrize("phase", [Phase.TRANSITION, Phase.CONSTRAINED, Phase.SAFE_STOP])
def test_a_tare_in_contact_or_stopped_is_refused_naming_the_phase(phase: Phase) -> None:
    tared = pipeline()
    success, message = request_tare(tared, phase.value)
    assert success is False
    assert message.startswith("refused")
    assert phase.value in message
    assert not tared.retaring


def test_a_tare_before_the_start_tare_is_done_is_refused() -> None:
    untared = pipeline(tared=False)
    success, message = request_tare(untared, Phase.FREE.value)
    assert success is False
    assert "start tare" in message
    assert not untared.retaring
    assert not untared.tared


def test_a_second_tare_while_one_collects_is_refused() -> None:
    tared = pipeline()
    assert request_tare(tared, Phase.FREE.value)[0]
    success, message = request_tare(tared, Phase.FREE.value)
    assert success is False
    assert "already" in message
    assert tared.retaring
