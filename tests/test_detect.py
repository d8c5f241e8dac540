"""Event detection on residuals with known steps, noise, gaps and spikes."""

from __future__ import annotations

import numpy as np
import pytest

from ftcollide.stages.detect import DetectionOptions, Noise, detect_events, estimate_noise

RATE = 1000.0


def residual_with(steps, duration=10.0, sigma=0.2, seed=0, quantum=0.0):
    """Noise plus force steps [(t0, t1, magnitude)] along a fixed direction."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(duration * RATE)) / RATE
    r = rng.normal(size=(6, t.size)) * np.array([sigma] * 3 + [sigma / 10] * 3)[:, None]
    direction = np.array([0.6, -0.8, 0.0])
    for t0, t1, mag in steps:
        on = (t >= t0) & (t < t1)
        r[:3, on] += mag * direction[:, None]
    if quantum:
        r = np.round(r / quantum) * quantum
    return t, r


def test_each_step_is_one_event_with_its_onset_end_and_peak():
    t, r = residual_with([(2.0, 2.3, 20.0), (5.0, 5.5, 40.0)])
    d = detect_events(t, r)
    assert len(d.events) == 2
    for ev, (t0, t1, mag) in zip(d.events, [(2.0, 2.3, 20.0), (5.0, 5.5, 40.0)], strict=True):
        assert ev.t_onset == pytest.approx(t0, abs=1.5e-3)
        assert ev.t_end == pytest.approx(t1 - 1e-3, abs=1.5e-3)
        assert ev.peak_force_n == pytest.approx(mag, abs=1.5)


def test_pure_noise_gives_no_event_in_ten_minutes():
    t, r = residual_with([], duration=600.0, seed=1)
    assert detect_events(t, r).events == []


def test_noise_is_measured_robustly_even_on_a_quantized_sensor():
    t, r = residual_with([], duration=2.0, sigma=0.2, quantum=0.6, seed=2)
    noise = estimate_noise(t, r, 0.5)
    # quantization adds variance (step²/12 on top of σ²), the estimate must not collapse
    assert np.all(noise.sigma[:3] > 0.15) and np.all(noise.sigma[:3] < 0.45)


def test_a_spike_in_the_quiet_window_does_not_inflate_the_noise():
    t, r = residual_with([], duration=2.0, seed=3)
    r[:3, 100] += 50.0
    assert np.all(estimate_noise(t, r, 0.5).sigma[:3] < 0.25)


def test_runs_closer_than_the_merge_gap_are_one_event():
    t, r = residual_with([(2.0, 2.2, 20.0), (2.23, 2.4, 20.0)])
    assert len(detect_events(t, r, DetectionOptions(merge_gap_s=0.05)).events) == 1
    assert len(detect_events(t, r, DetectionOptions(merge_gap_s=0.01)).events) == 2


def test_events_shorter_than_the_minimum_duration_are_dropped():
    t, r = residual_with([(3.0, 3.002, 30.0)])
    assert detect_events(t, r, DetectionOptions(min_duration_s=0.005)).events == []
    assert len(detect_events(t, r, DetectionOptions(min_duration_s=0.001)).events) == 1


def test_absolute_threshold_ignores_forces_below_it():
    t, r = residual_with([(2.0, 2.3, 8.0), (5.0, 5.3, 25.0)])
    d = detect_events(t, r, DetectionOptions(threshold_n=15.0))
    assert len(d.events) == 1 and d.on_n == 15.0 and d.off_n == 7.5


def test_moment_threshold_catches_a_pure_torque():
    t, r = residual_with([])
    on = (t >= 4.0) & (t < 4.2)
    r[3, on] += 5.0
    assert detect_events(t, r).events == []
    assert len(detect_events(t, r, DetectionOptions(moment_threshold_nm=2.0)).events) == 1


def test_given_noise_sets_the_levels():
    t, r = residual_with([(2.0, 2.3, 20.0)])
    d = detect_events(t, r, noise=Noise(np.array([0.5] * 3 + [0.05] * 3), "given"))
    assert d.on_n == pytest.approx(8.0 * np.sqrt(3 * 0.25))
