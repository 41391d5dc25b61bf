"""The F/T low-pass against ``scipy.signal`` as an independent reference.

``test_ft_filters.py`` checks the filter against its own formulas (the pre-warped analog
prototype and a direct-form-I re-statement of the difference equation). Here the same
filter is designed by scipy (``butter`` with ``fs``: bilinear transform with pre-warping)
and run by scipy (``lfilter``, ``lfilter_zi``, ``freqz``), so an error shared by the
module's design formulas and its own tests would show. scipy is a test dependency only:
the last test shows that importing the core does not load it.
"""

from __future__ import annotations

import itertools
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

import surface_following_core
from surface_following_core.ft_filters import (
    BiquadCoefficients,
    LowPass2,
    butterworth2_coefficients,
    frequency_response,
)
from surface_following_core.ft_pipeline import FtPipeline, FtPipelineConfig

#: (sample rate [Hz], cut-off [Hz]): the paper's 3 kHz / 200 Hz, others down to 1 %
#: and up to 80 % of Nyquist.
DESIGNS = [(3000.0, 200.0), (3000.0, 100.0), (3000.0, 30.0), (1000.0, 250.0), (3000.0, 1200.0)]


def scipy_design(fs: float, fc: float) -> tuple[np.ndarray, np.ndarray]:
    """``(b, a)`` of scipy's 2nd-order digital Butterworth low-pass, ``a[0] == 1``."""
    b, a = signal.butter(2, fc, btype="lowpass", analog=False, output="ba", fs=fs)
    return np.asarray(b, dtype=float), np.asarray(a, dtype=float)


def as_ba(c: BiquadCoefficients) -> tuple[np.ndarray, np.ndarray]:
    """The module's biquad as scipy's ``(b, a)`` arrays."""
    return np.array([c.b0, c.b1, c.b2]), np.array([1.0, c.a1, c.a2])


def run_lowpass(filt: LowPass2, x: np.ndarray) -> np.ndarray:
    """Feed the rows of ``x`` (samples, channels) through ``filt``; return the outputs."""
    return np.array([filt.step(row) for row in x])


@pytest.mark.parametrize(("fs", "fc"), DESIGNS)
def test_coefficients_equal_scipy_butter(fs: float, fc: float) -> None:
    b_ref, a_ref = scipy_design(fs, fc)
    b, a = as_ba(butterworth2_coefficients(fs, fc))
    assert a_ref[0] == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_allclose(b, b_ref, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(a, a_ref, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize(("fs", "fc"), DESIGNS)
def test_coefficients_equal_scipy_second_order_section(fs: float, fc: float) -> None:
    sos = signal.butter(2, fc, btype="lowpass", output="sos", fs=fs)
    assert sos.shape == (1, 6)  # a 2nd-order design is a single biquad
    b, a = as_ba(butterworth2_coefficients(fs, fc))
    np.testing.assert_allclose(sos[0], np.concatenate([b, a]), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize(("fs", "fc"), DESIGNS)
def test_frequency_response_equals_scipy_freqz_of_scipy_design(fs: float, fc: float) -> None:
    freqs = np.array([0.0, 0.1 * fc, 0.5 * fc, fc, 1.2 * fc, 0.3 * fs, 0.45 * fs])
    b_ref, a_ref = scipy_design(fs, fc)
    w, h_ref = signal.freqz(b_ref, a_ref, worN=freqs, fs=fs)
    np.testing.assert_allclose(w, freqs)
    h = frequency_response(butterworth2_coefficients(fs, fc), freqs)
    np.testing.assert_allclose(h, h_ref, rtol=1e-10, atol=1e-13)


@pytest.mark.parametrize(("fs", "fc"), DESIGNS)
def test_scipy_puts_minus_3db_at_the_cutoff_of_the_module(fs: float, fc: float) -> None:
    # The module's own coefficients, evaluated by scipy rather than frequency_response.
    b, a = as_ba(butterworth2_coefficients(fs, fc))
    _, h = signal.freqz(b, a, worN=[0.0, fc], fs=fs)
    assert abs(h[0]) == pytest.approx(1.0, abs=1e-12)
    assert abs(h[1]) == pytest.approx(1.0 / np.sqrt(2.0), rel=1e-9)


@pytest.mark.parametrize(("fs", "fc"), DESIGNS)
def test_random_input_output_equals_scipy_lfilter(fs: float, fc: float) -> None:
    rng = np.random.default_rng(11)
    x = rng.normal(scale=20.0, size=(600, 6))
    b_ref, a_ref = scipy_design(fs, fc)
    expected = signal.lfilter(b_ref, a_ref, x, axis=0)
    np.testing.assert_allclose(run_lowpass(LowPass2(fs, fc), x), expected, atol=1e-10)


@pytest.mark.parametrize(("fs", "fc"), DESIGNS)
def test_step_response_equals_scipy_lfilter(fs: float, fc: float) -> None:
    x = np.zeros((400, 2))
    x[10:, 0] = 45.0  # a 45 N step after 10 samples
    x[:, 1] = -3.0  # a step at the first sample
    b_ref, a_ref = scipy_design(fs, fc)
    expected = signal.lfilter(b_ref, a_ref, x, axis=0)
    y = run_lowpass(LowPass2(fs, fc, channels=2), x)
    np.testing.assert_allclose(y, expected, atol=1e-11)
    np.testing.assert_allclose(y[-1], [45.0, -3.0], rtol=1e-6)  # unit DC gain, settled


def test_state_carried_across_chunks_equals_lfilter_with_zi() -> None:
    fs, fc = 3000.0, 200.0
    b_ref, a_ref = scipy_design(fs, fc)
    rng = np.random.default_rng(5)
    x = rng.normal(size=(1000, 3))
    bounds = [0, 1, 2, 37, 38, 250, 613, 999, 1000]  # chunks of 1, 35, 212, 363, ... samples
    filt = LowPass2(fs, fc, channels=3)
    zi = np.zeros((2, 3))  # lfilter's TDF-II state, one column per channel
    pieces = []
    for start, stop in itertools.pairwise(bounds):
        chunk = x[start:stop]
        expected, zi = signal.lfilter(b_ref, a_ref, chunk, axis=0, zi=zi)
        got = run_lowpass(filt, chunk)
        np.testing.assert_allclose(got, expected, atol=1e-12)
        pieces.append(got)
    whole = signal.lfilter(b_ref, a_ref, x, axis=0)
    np.testing.assert_allclose(np.concatenate(pieces), whole, atol=1e-12)


def test_reset_to_a_value_equals_lfilter_started_at_its_steady_state() -> None:
    fs, fc = 3000.0, 200.0
    b_ref, a_ref = scipy_design(fs, fc)
    initial = np.array([10.0, -3.0, 0.5, 0.0, 7.0, -45.0])
    zi = np.outer(signal.lfilter_zi(b_ref, a_ref), initial)  # (2, 6)
    rng = np.random.default_rng(9)
    x = initial + rng.normal(size=(300, 6))
    filt = LowPass2(fs, fc)
    filt.reset(initial=initial)
    expected, _ = signal.lfilter(b_ref, a_ref, x, axis=0, zi=zi)
    np.testing.assert_allclose(run_lowpass(filt, x), expected, atol=1e-11)


@pytest.mark.parametrize("freq_hz", [20.0, 200.0, 700.0])
def test_sine_steady_state_matches_scipy_freqz(freq_hz: float) -> None:
    fs, fc = 3000.0, 200.0
    b_ref, a_ref = scipy_design(fs, fc)
    _, h = signal.freqz(b_ref, a_ref, worN=[freq_hz], fs=fs)
    n = 3000
    t = np.arange(n) / fs
    x = np.sin(2.0 * np.pi * freq_hz * t)
    y = run_lowpass(LowPass2(fs, fc, channels=1), x[:, None])[:, 0]
    # In steady state a sine comes out scaled by |H| and shifted by arg H.
    expected = np.abs(h[0]) * np.sin(2.0 * np.pi * freq_hz * t + np.angle(h[0]))
    np.testing.assert_allclose(y[n // 2 :], expected[n // 2 :], atol=1e-9)


def test_pipeline_output_is_lfilter_of_the_compensated_input() -> None:
    # No tool mass and no drift, a one-sample tare on the bias alone: after the tare the
    # sensor-frame output is the filtered contact wrench, and base = R · sensor.
    fs, fc = 3000.0, 200.0
    config = FtPipelineConfig(
        sample_rate_hz=fs,
        cutoff_hz=fc,
        tare_samples=1,
        tool_mass_kg=0.0,
        tool_com_in_sensor_m=(0.0, 0.0, 0.0),
        temperature_coefficients_per_k=(0.0,) * 6,
    )
    bias = np.array([3.0, -1.5, 12.0, 0.2, -0.35, 0.05])
    angle = 0.3
    rotation = np.array(
        [[np.cos(angle), -np.sin(angle), 0.0], [np.sin(angle), np.cos(angle), 0.0], [0, 0, 1]]
    )
    rng = np.random.default_rng(2)
    contact = np.zeros((400, 6))
    contact[50:, 0] = 45.0
    contact += rng.normal(scale=0.05, size=contact.shape)
    pipeline = FtPipeline(config)
    assert not pipeline.step(bias, rotation, 25.0).tared
    samples = [pipeline.step(bias + row, rotation, 25.0) for row in contact]
    b_ref, a_ref = scipy_design(fs, fc)
    expected = signal.lfilter(b_ref, a_ref, contact, axis=0)
    in_sensor = np.array([s.wrench_in_sensor_compensated for s in samples])
    in_base = np.array([s.wrench_in_base for s in samples])
    np.testing.assert_allclose(in_sensor, expected, atol=1e-10)
    np.testing.assert_allclose(in_base[:, :3], expected[:, :3] @ rotation.T, atol=1e-10)
    np.testing.assert_allclose(in_base[:, 3:], expected[:, 3:] @ rotation.T, atol=1e-10)


def test_importing_the_core_does_not_load_scipy() -> None:
    code = (
        "import importlib, pkgutil, sys\n"
        "import surface_following_core as core\n"
        "for info in pkgutil.iter_modules(core.__path__):\n"
        "    importlib.import_module(f'surface_following_core.{info.name}')\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'scipy'))\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=False,
        cwd=Path(surface_following_core.__file__).resolve().parents[1],
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"
