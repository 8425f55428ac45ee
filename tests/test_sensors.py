"""The relative sensor: body-frame geometry, noise statistics, rate, latency and dropouts."""

import numpy as np
import pytest

from formation_bridge import relative_state
from formation_bridge.config import from_dict
from formation_bridge.errors import InputError
from formation_bridge.physics.relative import velocity_ned, wrap_pi
from formation_bridge.sensors import (
    BodyMeasurement,
    SensorProfile,
    SensorTiming,
    add_noise,
    body_to_ned,
    measure_body,
    measurement_to_relative,
    ned_to_body,
    sensor_profile,
    sensor_profiles,
)


def test_named_profiles():
    profiles = sensor_profiles()
    assert {"paper", "lidar", "none"} <= set(profiles)
    paper = profiles["paper"]
    assert (paper.sigma_rho, paper.sigma_eta_rad, paper.sigma_xi_rad, paper.sigma_v_mps) == (0.01, 0.01, 0.01, 0.1)
    with pytest.raises(InputError, match="unknown sensor profile"):
        sensor_profile("sonar")
    with pytest.raises(InputError, match="rate_hz"):
        from_dict(SensorProfile, {"rate_hz": 0})


def test_hand_placed_body_measurement():
    # Leader 30 m straight ahead of a level follower heading East: azimuth 0, elevation 0.
    m = measure_body([0, 30, 0], [0, 0, 0], 0.0, 0.0, np.pi / 2)
    assert (float(m.range_m), float(m.azimuth_rad), float(m.elevation_rad)) == pytest.approx((30, 0, 0), abs=1e-12)
    # Leader to the North of a follower heading East: on its left (-90 deg).
    m = measure_body([30, 0, 0], [0, 0, 0], 0.0, 0.0, np.pi / 2)
    assert float(m.azimuth_rad) == pytest.approx(-np.pi / 2)
    # Leader 10 m above (NED down -10), 10 m ahead of a follower heading North: +45 deg elevation.
    m = measure_body([10, 0, -10], [0, 0, 0], 0.0, 0.0, 0.0)
    assert float(m.elevation_rad) == pytest.approx(np.pi / 4)
    # Banked 90 deg right: a leader above appears to the left (-y body).
    m = measure_body([0, 0, -10], [0, 0, 0], np.pi / 2, 0.0, 0.0)
    assert float(m.azimuth_rad) == pytest.approx(-np.pi / 2)


def test_rotation_round_trip(rng):
    v = rng.normal(size=(100, 3))
    phi, theta, psi = rng.uniform(-1, 1, 100), rng.uniform(-1, 1, 100), rng.uniform(-3, 3, 100)
    np.testing.assert_allclose(body_to_ned(ned_to_body(v, phi, theta, psi), phi, theta, psi), v, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(ned_to_body(v, phi, theta, psi), axis=1), np.linalg.norm(v, axis=1))


def test_noise_free_measurement_inverts_to_the_relative_state(rng):
    n = 200
    p_l, p_f = rng.normal(size=(n, 3)) * 60, rng.normal(size=(n, 3)) * 60
    chi_l, chi_f = rng.uniform(0, 2 * np.pi, n), rng.uniform(0, 2 * np.pi, n)
    gamma_f = rng.uniform(-0.2, 0.2, n)
    phi_f = rng.uniform(-0.8, 0.8, n)
    m = measure_body(p_l, p_f, phi_f, gamma_f, chi_f)
    est = measurement_to_relative(m, phi_f, gamma_f, chi_f, chi_l)
    truth = relative_state(p_l, velocity_ned(20, chi_l, 0.0), p_f, velocity_ned(20, chi_f, gamma_f))
    np.testing.assert_allclose(est.r, truth.r, rtol=1e-12)
    np.testing.assert_allclose(wrap_pi(est.eta_l - truth.eta_l), 0, atol=1e-9)
    np.testing.assert_allclose(wrap_pi(est.eta_f - truth.eta_f), 0, atol=1e-9)
    np.testing.assert_allclose(est.xi_f, truth.xi_f, atol=1e-12)


def test_noise_statistics_match_sigma():
    n = 200_000
    r = np.full(n, 25.0)
    m = BodyMeasurement(r, np.full(n, 0.3), np.full(n, -0.1))
    prof = SensorProfile(sigma_rho=0.004, sigma_eta_rad=0.01, sigma_xi_rad=0.02)
    noisy = add_noise(m, prof, np.random.default_rng(1))
    tol = 4 / np.sqrt(2 * n)  # 4 sigma of a sample standard deviation
    assert np.std(1 / noisy.range_m) / 0.004 == pytest.approx(1, abs=tol)
    assert np.mean(1 / noisy.range_m) == pytest.approx(1 / 25, abs=4 * 0.004 / np.sqrt(n))
    assert np.std(noisy.azimuth_rad) / 0.01 == pytest.approx(1, abs=tol)
    assert np.std(noisy.elevation_rad) / 0.02 == pytest.approx(1, abs=tol)
    lidar = add_noise(m, SensorProfile(sigma_range_m=0.1), np.random.default_rng(2))
    assert np.std(lidar.range_m) / 0.1 == pytest.approx(1, abs=tol)
    np.testing.assert_allclose(lidar.azimuth_rad, m.azimuth_rad, atol=1e-15)


def test_noise_is_deterministic_from_the_seed():
    m = BodyMeasurement(np.full(10, 25.0), np.zeros(10), np.zeros(10))
    prof = SensorProfile(sigma_rho=0.01, sigma_eta_rad=0.01, sigma_xi_rad=0.01)
    a = add_noise(m, prof, np.random.default_rng(5))
    b = add_noise(m, prof, np.random.default_rng(5))
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


def test_timing_rate_latency_and_dropouts():
    dt = 0.05
    n = 4000
    timing = SensorTiming(SensorProfile(rate_hz=10, latency_s=0.1, dropout_prob=0.25), dt, n)
    rng = np.random.default_rng(0)
    arrivals = []
    for k in range(40):
        arrived, source = timing.step(rng)
        arrivals.append(arrived.copy())
        if arrived.any():
            # delivered 2 steps (0.1 s) after it was taken, and only samples taken on the 10 Hz grid
            assert np.all(source[arrived] == k - 2)
            assert (k - 2) % 2 == 0
    arrivals = np.array(arrivals)
    assert not arrivals[:2].any()  # nothing before the latency has elapsed
    kept = arrivals[2::2].mean()
    assert kept == pytest.approx(0.75, abs=0.01)
    assert not arrivals[3::2].any()  # 10 Hz on a 20 Hz grid: every other step
