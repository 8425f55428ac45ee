"""The simulated FC's scalar fast paths (issue #6: sim speed) are bit-for-bit the array code they
replace: the sensor model of one world, the sensor's timing, the per-step truth memo of a JSBSim
aircraft and the one-aircraft reading of the world."""

from __future__ import annotations

import io
import math
from dataclasses import replace

import numpy as np
import pytest

from formation_bridge.sensors import (
    SensorTiming,
    add_noise,
    add_noise_one,
    measure_body,
    measure_body_one,
    sensor_profile,
)


@pytest.mark.parametrize("profile", ["paper", "lidar", "stereo"])
def test_one_world_sensor_model_is_the_array_model(profile):
    prof = sensor_profile(profile)
    rng = np.random.default_rng(11)
    draws_array, draws_one = np.random.default_rng(2), np.random.default_rng(2)
    for _ in range(3000):
        p_l = rng.uniform(-800, 800, 3)
        p_f = p_l + rng.uniform(-200, 200, 3) * rng.choice([1.0, 1e-3, 1e-9])  # far, close, almost coincident
        phi, theta, psi = rng.uniform(-1.2, 1.2), rng.uniform(-0.6, 0.6), rng.uniform(-7, 7)
        m = add_noise(measure_body(p_l[None], p_f[None], np.array([phi]), np.array([theta]), np.array([psi])),
                      prof, draws_array)
        got = add_noise_one(measure_body_one(p_l, p_f, phi, theta, psi), prof, draws_one)
        assert got == (float(m.range_m[0]), float(m.azimuth_rad[0]), float(m.elevation_rad[0]))
    assert draws_array.random() == draws_one.random()  # the same number of draws


def test_one_world_sensor_noise_at_zero_range_is_the_array_noise():
    """Coincident aircraft (range 0): the array code's 1/0 is inf (clamped to 0.1 m), not an error."""
    prof = sensor_profile("paper")
    draws_array, draws_one = np.random.default_rng(4), np.random.default_rng(4)
    p = np.array([10.0, -20.0, -300.0])
    with np.errstate(divide="ignore", invalid="ignore"):
        m = add_noise(measure_body(p[None], p[None], np.zeros(1), np.zeros(1), np.zeros(1)), prof, draws_array)
    with np.errstate(divide="ignore", invalid="ignore"):
        got = add_noise_one(measure_body_one(p, p.copy(), 0.0, 0.0, 0.0), prof, draws_one)
    assert got[0] == float(m.range_m[0]) == 0.1
    np.testing.assert_array_equal(got[1:], (m.azimuth_rad[0], m.elevation_rad[0]))  # (NaN equals NaN here)


@pytest.mark.parametrize("changes", [{}, {"rate_hz": 10.0, "dropout_prob": 0.3, "latency_s": 0.15},
                                     {"rate_hz": 7.0, "dropout_prob": 0.9, "latency_s": 0.5}])
def test_one_world_sensor_timing_is_the_array_timing(changes):
    prof = replace(sensor_profile("paper"), **changes)
    array, one = SensorTiming(prof, 0.05, 1), SensorTiming(prof, 0.05, 1)
    draws_array, draws_one = np.random.default_rng(5), np.random.default_rng(5)
    for _ in range(2000):
        arrived, source = array.step(draws_array)
        assert one.step_one(draws_one) == (int(source[0]) if arrived[0] else None)
        for name in ("step_index", "taken", "delivered_step"):
            assert np.array_equal(getattr(array, name), getattr(one, name)), name
    assert draws_array.random() == draws_one.random()


def test_state_is_read_once_per_physics_step_and_handed_out_as_copies():
    from formation_bridge.sim.flight_controller import FcSim, FcSimConfig

    sim = FcSim(FcSimConfig(seed=1, duration_s=2.0), out=io.StringIO())
    try:
        aircraft = sim.world.twins[0].follower.aircraft
        for _ in range(5):
            first = aircraft.state()
            first.position_ned_m[:] = math.nan  # a caller scribbling on its copy
            first.air_velocity_ned_mps[:] = math.nan
            second, fresh = aircraft.state(), aircraft._read_state()
            assert all(np.array_equal(a, b) for a, b in zip(second, fresh, strict=True))
            assert second.position_ned_m is not aircraft.state().position_ned_m
            sim._fly_leader_ahead()
            sim._step_world()
            assert aircraft.state().t_s > second.t_s
    finally:
        sim.close()


def test_aircraft_now_reads_what_the_views_give():
    from formation_bridge.sim.flight_controller import FcSim, FcSimConfig
    from formation_bridge.sim.kinematic import FOLLOWER, LEADER

    sim = FcSim(FcSimConfig(seed=3, duration_s=2.0), out=io.StringIO())
    try:
        world = sim.world
        for _ in range(10):
            for k, view in ((LEADER, world.leader), (FOLLOWER, world.follower)):
                now = world.aircraft_now(k)
                assert np.array_equal(now.position_ned, view.position_ned[0])
                assert np.array_equal(now.velocity_air_ned, view.velocity_air_ned[0])
                assert (now.airspeed_mps, now.phi_rad) == (float(view.airspeed_mps[0]), float(view.phi_rad[0]))
                assert (now.theta_rad, now.psi_rad) == (float(world.theta_rad[k, 0]), float(world.psi_rad[k, 0]))
            sim._fly_leader_ahead()
            sim._step_world()
    finally:
        sim.close()
