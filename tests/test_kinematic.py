"""The batched kinematic world: circles, lags, envelope clamps, wind."""

import math

import numpy as np
import pytest

from formation_bridge.physics.airframe import G_MPS2, load_airframe
from formation_bridge.scenarios import ProgramTable, load_scenario, sample_program
from formation_bridge.sim.kinematic import (
    CHI_,
    CLIMB_,
    D_,
    E_,
    FOLLOWER,
    LEADER,
    N_,
    PHI_,
    V_,
    KinematicWorld,
    params_for,
    transition,
)


@pytest.fixture(scope="module")
def airframe():
    return load_airframe()


def _steady_turn(airframe, airspeed, phi, dt, steps):
    n = len(airspeed)
    p = params_for(airframe, dt, (2, n))
    x = np.zeros((7, 2, n))
    x[V_], x[PHI_], x[D_] = airspeed, phi, -300.0
    cmd = np.stack([np.broadcast_to(phi, (2, n)), np.broadcast_to(airspeed, (2, n)), np.zeros((2, n))])
    track = [x[[N_, E_], FOLLOWER].copy()]
    for _ in range(steps):
        x = transition(x, cmd, p, np.zeros((3, n)), dt)
        track.append(x[[N_, E_], FOLLOWER].copy())
    return x, np.array(track)  # (steps+1, 2, n)


@pytest.mark.parametrize("dt", [0.05, 0.01])
def test_coordinated_turn_radius_and_rate(airframe, dt):
    airspeed = np.array([18.0, 20.0, 25.0, 29.0])
    phi = np.radians([20.0, 30.0, -45.0, 10.0])
    radius = airspeed**2 / (G_MPS2 * np.tan(np.abs(phi)))
    period = 2 * np.pi * radius / airspeed
    steps = 4000
    x, track = _steady_turn(airframe, airspeed, phi, dt, steps)
    # turn rate: the course advanced by g tan(phi) / V * t
    expected_chi = np.mod(G_MPS2 * np.tan(phi) / airspeed * steps * dt, 2 * np.pi)
    np.testing.assert_allclose(np.cos(x[CHI_, FOLLOWER] - expected_chi), 1.0, atol=1e-12)
    # radius: every point of the track lies on the circle through the start
    for k in range(len(airspeed)):
        side = 1.0 if phi[k] > 0 else -1.0
        centre = np.array([0.0, side * radius[k]])  # start at the origin heading North
        dist = np.linalg.norm(track[:, :, k] - centre, axis=1)
        assert np.max(np.abs(dist / radius[k] - 1)) < 1e-9, (k, np.max(np.abs(dist / radius[k] - 1)))
        assert steps * dt > 0.5 * period[k] or k == 3


def test_roll_lag_and_rate_limit(airframe):
    dt = 0.01
    n = 2
    p = params_for(airframe, dt, (2, n))
    tau = airframe.response.roll_tau_s
    x = np.zeros((7, 2, n))
    x[V_], x[D_] = 25.0, -300.0
    cmd = np.zeros((3, 2, n))
    cmd[1] = 25.0
    cmd[0, :, 0] = math.radians(5)    # small step: linear lag
    cmd[0, :, 1] = math.radians(40)   # large step: rate limited first
    step_max = math.radians(airframe.response.roll_rate_max_deg_s) * dt
    x = transition(x, cmd, p, np.zeros((3, n)), dt)
    assert x[PHI_, FOLLOWER, 1] == pytest.approx(step_max, rel=1e-12)  # the large step starts rate-limited
    steps = max(2, int(round(tau / dt)))
    for _ in range(steps - 1):
        x = transition(x, cmd, p, np.zeros((3, n)), dt)
    # the small step is a pure first-order lag: 1 - exp(-t / tau) of the step at t = steps * dt
    assert x[PHI_, FOLLOWER, 0] == pytest.approx(math.radians(5) * (1 - math.exp(-steps * dt / tau)), rel=1e-9)
    assert x[PHI_, FOLLOWER, 1] <= step_max * steps + 1e-12


def test_envelope_clamps(airframe):
    env = airframe.envelope
    dt = 0.05
    n = 3
    p = params_for(airframe, dt, (2, n))
    x = np.zeros((7, 2, n))
    x[V_], x[D_] = 20.0, -300.0
    cmd = np.zeros((3, 2, n))
    cmd[1] = [5.0, 100.0, 20.0]       # below min, above max, fine
    cmd[0] = [0.0, 0.0, math.radians(80)]
    cmd[2] = [0.0, 0.0, 50.0]
    for _ in range(2000):
        x = transition(x, cmd, p, np.zeros((3, n)), dt)
    assert x[V_, FOLLOWER, 0] == pytest.approx(env.airspeed_min_mps)
    assert x[V_, FOLLOWER, 1] == pytest.approx(env.airspeed_max_mps)
    assert abs(x[PHI_, FOLLOWER, 2]) == pytest.approx(env.bank_limit_rad(20.0), rel=1e-9)
    assert x[CLIMB_, FOLLOWER, 2] == pytest.approx(env.climb_rate_max_mps)


def test_airspeed_acceleration_limit(airframe):
    dt = 0.05
    p = params_for(airframe, dt, (2, 1))
    x = np.zeros((7, 2, 1))
    x[V_] = 16.0
    cmd = np.zeros((3, 2, 1))
    cmd[1] = 30.0
    x1 = transition(x, cmd, p, np.zeros((3, 1)), dt)
    assert x1[V_, FOLLOWER, 0] - 16.0 == pytest.approx(airframe.response.accel_max_mps2 * dt)


def test_wind_moves_both_aircraft_alike(airframe):
    dt = 0.05
    n = 1
    p = params_for(airframe, dt, (2, n))
    x = np.zeros((7, 2, n))
    x[V_], x[D_] = 20.0, -300.0
    x[N_, FOLLOWER] = -30.0
    cmd = np.zeros((3, 2, n))
    cmd[1] = 20.0
    still, windy = x.copy(), x.copy()
    wind = np.array([[3.0], [-4.0], [0.5]])
    for _ in range(200):
        still = transition(still, cmd, p, np.zeros((3, n)), dt)
        windy = transition(windy, cmd, p, wind, dt)
    drift = windy[[N_, E_, D_]] - still[[N_, E_, D_]]
    np.testing.assert_allclose(drift[:, LEADER, 0], wind[:, 0] * 200 * dt, atol=1e-9)
    np.testing.assert_allclose(drift[:, LEADER], drift[:, FOLLOWER], atol=1e-9)


def test_leader_flies_the_paper_circle(airframe):
    scn = load_scenario("circle_paper", airframe)
    dt = 1 / scn.control_hz
    world = KinematicWorld(airframe, 1, dt)
    program = sample_program(scn, np.random.default_rng(0))
    world.program = ProgramTable([program])
    x = np.zeros((7, 2, 1))
    x[V_] = program[0].airspeed_mps
    x[D_] = -300.0
    x[PHI_, LEADER] = program[0].roll_rad
    x[N_, FOLLOWER] = -100.0
    world.set_state(np.ones(1, bool), x, np.zeros((3, 1)))
    pts = []
    for _ in range(int(60 / dt)):
        world.step(np.zeros(1), np.full(1, 24.0))
        pts.append(world.leader.position_ned[0, :2])
    pts = np.array(pts)
    centre = np.array([0.0, 200.0])
    np.testing.assert_allclose(np.linalg.norm(pts - centre, axis=1), 200.0, rtol=1e-9)
    assert world.leader.altitude_m[0] == pytest.approx(300.0)


def test_follower_altitude_hold_converges(airframe):
    scn = load_scenario("circle_paper", airframe)
    world = KinematicWorld(airframe, 1, 0.05)
    world.program = ProgramTable([sample_program(scn, np.random.default_rng(0))])
    x = np.zeros((7, 2, 1))
    x[V_], x[D_] = 20.0, -300.0
    world.set_state(np.ones(1, bool), x, np.zeros((3, 1)))
    for _ in range(1200):
        world.step(np.zeros(1), np.full(1, 20.0), np.full(1, 320.0))
    assert world.follower.altitude_m[0] == pytest.approx(320.0, abs=0.05)


def test_bank_limit_at_zero_airspeed_is_zero_without_a_warning():
    import warnings

    import numpy as np

    from formation_bridge.physics.airframe import load_airframe
    from formation_bridge.sim.kinematic import bank_limit, params_for

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        limit = bank_limit(params_for(load_airframe(), 0.05, (2,)), np.array([0.0, 20.0]))
    assert limit[0] == 0.0 and 0.3 < limit[1] < 1.2
