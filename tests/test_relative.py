"""Geometry and relative dynamics: hand-placed aircraft and finite differences."""

import math

import numpy as np
import pytest

from formation_bridge import relative_state
from formation_bridge.physics.relative import (
    course_and_flight_path,
    formation_offset_ned,
    relative_rates,
    turn_rate,
    velocity_ned,
    wrap_2pi,
    wrap_pi,
)

NORTH = np.array([20.0, 0.0, 0.0])
EAST = np.array([0.0, 20.0, 0.0])


@pytest.mark.parametrize(
    "p_f, v_f, eta_l_deg, eta_f_deg",
    [
        ((-30, 0, 0), NORTH, 180, 0),      # directly behind, same course: leader dead ahead
        ((0, 30, 0), NORTH, 90, 270),      # follower to the right; the leader is on its left
        ((0, -30, 0), NORTH, 270, 90),     # directly left (3 pi / 2)
        ((30, 0, 0), NORTH, 0, 180),       # ahead of the leader
        ((-30, -30, 0), NORTH, 225, 45),   # behind-left: the paper's formation
        ((-30, 0, 0), EAST, 180, 270),     # behind, follower heading east: leader on its left
    ],
)
def test_hand_placed_azimuths(p_f, v_f, eta_l_deg, eta_f_deg):
    s = relative_state([0, 0, 0], NORTH, p_f, v_f)
    assert math.degrees(s.eta_l) == pytest.approx(eta_l_deg, abs=1e-9)
    assert math.degrees(s.eta_f) == pytest.approx(eta_f_deg, abs=1e-9)
    assert s.r == pytest.approx(np.linalg.norm(p_f))
    assert s.rho == pytest.approx(1 / np.linalg.norm(p_f))
    assert s.xi_l == 0 and s.xi_f == 0


def test_elevation_signs():
    # Follower 10 m above the leader (NED down = -10) and 10 m behind: xi_l = +45 deg, xi_f = -45 deg.
    s = relative_state([0, 0, 0], NORTH, [-10, 0, -10], NORTH)
    assert math.degrees(s.xi_l) == pytest.approx(45)
    assert math.degrees(s.xi_f) == pytest.approx(-45)
    assert s.r == pytest.approx(math.sqrt(200))


def test_ranges_and_batching(rng):
    shape = (4, 5, 3)
    s = relative_state(rng.normal(size=shape) * 50, rng.normal(size=shape), rng.normal(size=shape) * 50,
                       rng.normal(size=shape))
    for name in s._fields:
        assert getattr(s, name).shape == (4, 5)
    assert np.all((s.eta_l >= 0) & (s.eta_l < 2 * np.pi))
    assert np.all((s.eta_f >= 0) & (s.eta_f < 2 * np.pi))
    assert np.all(np.abs(s.xi_l) <= np.pi / 2)
    np.testing.assert_array_equal(s.xi_f, -s.xi_l)
    # broadcasting a single leader against many followers
    one = relative_state(np.zeros(3), NORTH, rng.normal(size=(7, 3)) * 30, rng.normal(size=(7, 3)))
    assert one.r.shape == (7,)


def test_wrapping():
    assert wrap_2pi(np.array(-1e-18)) == 0.0
    assert wrap_2pi(np.array(2 * np.pi)) == 0.0
    assert wrap_pi(np.array(np.pi)) == pytest.approx(np.pi)
    assert wrap_pi(np.array(-np.pi)) == pytest.approx(np.pi)
    assert wrap_pi(np.array(3 * np.pi / 2)) == pytest.approx(-np.pi / 2)


def test_formation_offset_is_the_inverse(rng):
    p_l = rng.normal(size=(50, 3)) * 100
    chi = rng.uniform(0, 2 * np.pi, 50)
    r = rng.uniform(5, 200, 50)
    eta = rng.uniform(0, 2 * np.pi, 50)
    xi = rng.uniform(-1.2, 1.2, 50)
    p_f = formation_offset_ned(p_l, chi, r, eta, xi)
    v_l = velocity_ned(20.0, chi, rng.uniform(-0.2, 0.2, 50))
    s = relative_state(p_l, v_l, p_f, v_l)
    np.testing.assert_allclose(s.r, r, rtol=1e-12)
    np.testing.assert_allclose(wrap_pi(s.eta_l - eta), 0, atol=1e-9)
    np.testing.assert_allclose(s.xi_f, xi, atol=1e-12)


def test_velocity_round_trip(rng):
    V, chi, gamma = rng.uniform(10, 30, 20), rng.uniform(-np.pi, np.pi, 20), rng.uniform(-1, 1, 20)
    V2, chi2, gamma2 = course_and_flight_path(velocity_ned(V, chi, gamma))
    np.testing.assert_allclose(V2, V)
    np.testing.assert_allclose(chi2, chi, atol=1e-12)
    np.testing.assert_allclose(gamma2, gamma, atol=1e-12)


# ---- finite differences of relative_state along random 3D trajectories ---------------------------


class Trajectory:
    """p(t) = p0 + v0 t + a t^2 / 2 + A sin(w t + phase), per axis: smooth, 3D, turning and climbing."""

    def __init__(self, rng, n):
        self.p0 = rng.normal(size=(n, 3)) * np.array([80, 80, 20])
        self.v0 = rng.normal(size=(n, 3)) * np.array([15, 15, 2])
        self.a = rng.normal(size=(n, 3)) * np.array([0.5, 0.5, 0.1])
        self.A = rng.normal(size=(n, 3)) * np.array([30, 30, 5])
        self.w = rng.uniform(0.05, 0.3, size=(n, 3))
        self.phase = rng.uniform(0, 2 * np.pi, size=(n, 3))

    def p(self, t):
        return self.p0 + self.v0 * t + 0.5 * self.a * t**2 + self.A * np.sin(self.w * t + self.phase)

    def v(self, t):
        return self.v0 + self.a * t + self.A * self.w * np.cos(self.w * t + self.phase)

    def acc(self, t):
        return self.a - self.A * self.w**2 * np.sin(self.w * t + self.phase)


def _air_kinematics(traj, wind, t):
    """Airspeed, flight path and air-relative course rate of a trajectory flown in a uniform wind."""
    v_air = traj.v(t) - wind
    a = traj.acc(t)  # constant wind: the air-relative acceleration is the ground one
    V, _, gamma = course_and_flight_path(v_air)
    chi_dot = (v_air[:, 0] * a[:, 1] - v_air[:, 1] * a[:, 0]) / (v_air[:, 0] ** 2 + v_air[:, 1] ** 2)
    return v_air, V, gamma, chi_dot


def _finite_difference(fn, t, h):
    """Fourth-order central difference of fn at t (error O(h^4))."""
    return (8 * (fn(t + h) - fn(t - h)) - (fn(t + 2 * h) - fn(t - 2 * h))) / (12 * h)


def test_dynamics_match_finite_differences(rng):
    n = 400
    leader, follower = Trajectory(rng, n), Trajectory(rng, n)
    wind = rng.normal(size=3) * 5.0
    t = 3.7
    v_l, V_l, g_l, chi_dot_l = _air_kinematics(leader, wind, t)
    v_f, V_f, g_f, chi_dot_f = _air_kinematics(follower, wind, t)
    state = relative_state(leader.p(t), v_l, follower.p(t), v_f)
    keep = (state.r > 20) & (np.cos(state.xi_f) > 0.2)  # away from the singular geometries
    assert keep.sum() > 200
    rates = relative_rates(state, V_l, g_l, chi_dot_l, V_f, g_f, chi_dot_f)

    ref = relative_state(leader.p(t), v_l, follower.p(t), v_f)

    def field(name):
        def fn(tau):
            value = getattr(relative_state(leader.p(tau), leader.v(tau) - wind, follower.p(tau),
                                           follower.v(tau) - wind), name)
            if name.startswith("eta"):  # unwrap around the reference value
                value = getattr(ref, name) + wrap_pi(value - getattr(ref, name))
            return value
        return fn

    for name, rate in [("r", rates.r_dot), ("rho", rates.rho_dot), ("eta_l", rates.eta_l_dot),
                       ("eta_f", rates.eta_f_dot), ("xi_l", rates.xi_l_dot), ("xi_f", rates.xi_f_dot)]:
        fd = _finite_difference(field(name), t, 1e-3)
        scale = np.maximum(np.abs(fd), np.median(np.abs(fd)))
        rel_err = np.abs(rate - fd)[keep] / scale[keep]
        assert rel_err.max() <= 1e-6, f"{name}_dot: max relative error {rel_err.max():.2e}"


def test_typeset_1b_is_wrong_where_2b_is_right(rng):
    """Eq. (1b) as printed subtracts the course angle chi_f itself, not its rate: it fails the check."""
    n = 50
    leader, follower = Trajectory(rng, n), Trajectory(rng, n)
    t = 1.0
    v_l, V_l, g_l, chi_dot_l = _air_kinematics(leader, np.zeros(3), t)
    v_f, V_f, g_f, chi_dot_f = _air_kinematics(follower, np.zeros(3), t)
    s = relative_state(leader.p(t), v_l, follower.p(t), v_f)
    chi_f = course_and_flight_path(v_f)[1]
    bearing_rate = (V_f * np.cos(g_f) * np.sin(s.eta_f) + V_l * np.cos(g_l) * np.sin(s.eta_l)) / (s.r * np.cos(s.xi_f))
    typeset = bearing_rate - chi_f
    derived = relative_rates(s, V_l, g_l, chi_dot_l, V_f, g_f, chi_dot_f).eta_f_dot
    np.testing.assert_allclose(derived, bearing_rate - chi_dot_f)
    assert np.median(np.abs(typeset - derived)) > 0.1


def test_coordinated_turn_rate():
    assert turn_rate(20.0, math.radians(45)) == pytest.approx(9.80665 / 20.0)
    assert turn_rate(20.0, -0.3) < 0


def _rot_body_to_ned(phi, theta, psi):
    cf, sf, ct, st, cp, sp = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
    return np.array([[ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp],
                     [ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp],
                     [-st, sf * ct, cf * ct]])


def test_course_offset_recovers_the_airspeed_direction_of_a_zero_sideslip_attitude(rng):
    """Build the airspeed vector from an attitude and an angle of attack (no sideslip) with the
    3-2-1 rotation, and read back chi - psi from the attitude and the climb alone."""
    from formation_bridge.physics.relative import course_offset, course_offset_scalar

    for _ in range(300):
        phi, alpha = rng.uniform(-0.8, 0.8), rng.uniform(-0.1, 0.25)
        theta, psi, v = rng.uniform(-0.3, 0.4), rng.uniform(-np.pi, np.pi), rng.uniform(15, 35)
        vel = v * _rot_body_to_ned(phi, theta, psi) @ np.array([np.cos(alpha), 0.0, np.sin(alpha)])
        truth = wrap_pi(np.arctan2(vel[1], vel[0]) - psi)
        climb = -vel[2]
        assert course_offset_scalar(phi, theta, climb, v) == pytest.approx(truth, abs=1e-9)
        assert float(course_offset(phi, theta, climb, v)) == pytest.approx(truth, abs=1e-9)
    # wings level, or no angle of attack (pitch = flight path: the kinematic world): none
    assert course_offset_scalar(0.0, 0.1, 1.0, 24.0) == pytest.approx(0.0, abs=1e-12)
    gamma = 0.05
    assert course_offset_scalar(0.4, gamma, 24.0 * np.sin(gamma), 24.0) == pytest.approx(0.0, abs=1e-12)
    # banked right with the nose up: the airspeed vector is left of the nose, ~ -alpha sin(phi)
    off = course_offset_scalar(np.radians(16.3), np.radians(6.6), 0.0, 24.0)
    assert np.degrees(off) == pytest.approx(-6.6 * np.sin(np.radians(16.3)), rel=0.05)


def test_turn_rate_about_velocity_is_the_bank_of_the_lift_about_the_velocity():
    """Built from the rotation matrices, not the formula: the body frame from 3-2-1 Euler angles, the
    airspeed vector at the angle of attack below the nose (zero sideslip), the lift perpendicular to
    it in the plane of symmetry; its bank ``mu`` about the velocity gives ``g tan(mu) / V``. Right
    bank turns right; with the pitch on the flight path (no angle of attack) it is ``g tan(phi) / V``."""
    from formation_bridge.physics.relative import turn_rate_about_velocity, turn_rates_about_velocity

    def rot(phi, theta, psi):  # body -> NED
        cf, sf, ct, st, cp, sp = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
        rz = np.array([[cp, -sp, 0], [sp, cp, 0], [0, 0, 1]])
        ry = np.array([[ct, 0, st], [0, 1, 0], [-st, 0, ct]])
        rx = np.array([[1, 0, 0], [0, cf, -sf], [0, sf, cf]])
        return rz @ ry @ rx

    rng = np.random.default_rng(3)
    g, v = 9.80665, 24.0
    rows, expected = [], []
    for _ in range(300):
        phi, theta, psi = rng.uniform(-1.0, 1.0), rng.uniform(-0.4, 0.4), rng.uniform(-3, 3)
        alpha = rng.uniform(-0.2, 0.4)
        r = rot(phi, theta, psi)
        vel = r @ np.array([np.cos(alpha), 0.0, np.sin(alpha)])  # unit, NED
        lift = r @ np.array([np.sin(alpha), 0.0, -np.cos(alpha)])
        right = np.cross([0.0, 0.0, 1.0], vel)  # horizontal, to the right of the track
        right /= np.linalg.norm(right)
        up = np.cross(right, vel)  # perpendicular to the velocity in its vertical plane, upward (NED: z down)
        mu = math.atan2(lift @ right, lift @ up)
        if abs(mu) > math.radians(75):
            continue
        climb = -v * vel[2]
        rows.append((phi, theta, climb, v))
        expected.append(g * math.tan(mu) / v)
    assert len(rows) > 250  # (the skip above is for the 80 deg clamp's margin, not most of the sample)
    got = np.array([turn_rate_about_velocity(*row) for row in rows])
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-12)
    # the array version (numpy's trigonometry, vectorised) agrees with the scalar one (libm) to a few ulps,
    # fall-backs included: under MIN_AIRSPEED_MPS, a climb not below the airspeed, beyond 90 deg of bank
    # about the velocity, the 80 deg clamp, a non-finite roll
    odd = [(0.3, 0.05, 0.0, 3.0), (0.3, 0.05, 30.0, 24.0), (2.5, 0.1, 0.0, 24.0), (1.5, -0.3, 0.0, 24.0),
           (math.nan, 0.05, 0.0, 24.0), (0.0, 0.0, 0.0, 24.0)]
    all_rows = rows + odd
    scalar = np.array([turn_rate_about_velocity(*row) for row in all_rows])
    np.testing.assert_allclose(turn_rates_about_velocity(*np.array(all_rows).T), scalar, rtol=1e-14, atol=1e-15)
    np.testing.assert_array_equal(np.isnan(turn_rates_about_velocity(*np.array(all_rows).T)), np.isnan(scalar))
    assert turn_rate_about_velocity(0.3, 0.05, 0.0, v) > 0 > turn_rate_about_velocity(-0.3, 0.05, 0.0, v)
    gamma = 0.07
    assert turn_rate_about_velocity(0.3, gamma, v * math.sin(gamma), v) == pytest.approx(g * math.tan(0.3) / v,
                                                                                         rel=1e-12)
