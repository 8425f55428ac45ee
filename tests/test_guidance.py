"""The guidance law's collision cone: geometry checked analytically, and the rollout it exists for."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from formation_bridge.control.guidance import (
    GuidanceGains,
    avoid_leader,
    closing_cap,
    guidance_action_scalar,
    guidance_commands,
    turn_to_clear,
)

R_D = 30.0


def _random_relative(n: int, seed: int, r_max: float = 60.0):
    rng = np.random.default_rng(seed)
    return dict(r=rng.uniform(1.0, r_max, n), eta_l=rng.uniform(-np.pi, np.pi, n), eta_f=rng.uniform(-np.pi, np.pi, n),
                xi_f=rng.uniform(-0.3, 0.3, n), airspeed_l=rng.uniform(18, 30, n), airspeed_f=rng.uniform(18, 30, n),
                phi_l=rng.uniform(-0.6, 0.6, n), r_d=np.full(n, R_D), eta_l_d=np.full(n, np.radians(225.0)),
                xi_f_d=np.zeros(n))


def _commands(x: dict, gains: GuidanceGains):
    return guidance_commands(x["r"], x["eta_l"], x["eta_f"], x["xi_f"], x["airspeed_l"], x["airspeed_f"], x["phi_l"],
                             x["r_d"], x["eta_l_d"], x["xi_f_d"], gains)


def test_away_from_a_conflict_the_law_is_unchanged_bit_for_bit():
    x = _random_relative(4000, 0)
    on, off = _commands(x, GuidanceGains()), _commands(x, GuidanceGains(separation_m=0.0))
    changed = (on[0] != off[0]) | (on[1] != off[1])
    assert 0.05 < changed.mean() < 0.95  # the sample holds both kinds
    # near the set-point (well outside the 10 m sphere) nothing is ever turned
    h = x["r"] * np.cos(x["xi_f"])
    d = np.stack([h * np.cos(x["eta_l"]), h * np.sin(x["eta_l"])])
    s = R_D * np.array([np.cos(np.radians(225.0)), np.sin(np.radians(225.0))])[:, None]
    near = np.hypot(*(d - s)) < 8.0
    assert near.sum() > 50 and not changed[near].any()


def test_a_turned_relative_velocity_is_tangent_to_the_keep_out_circle():
    rng = np.random.default_rng(1)
    n = 5000
    d_x, d_y, z = rng.uniform(-40, 40, n), rng.uniform(-40, 40, n), rng.uniform(-12, 12, n)
    u_x, u_y = rng.uniform(-10, 10, n), rng.uniform(-10, 10, n)
    goal = rng.uniform(0, 80, n)
    gains = GuidanceGains(brake_mps2=0.0)  # the cone's geometry alone (the cap: the next test)
    # actual = commanded: the actual path (looked along for less time) enters only where the command's
    # does, so nothing turns and the leader frame's velocity f plays no part
    t_x, t_y, conflict = avoid_leader(d_x, d_y, z, u_x, u_y, u_x, u_y, goal, R_D, gains, 24.0, 0.0)
    r_h = np.sqrt(np.clip(10.0**2 - z * z, 0, None))
    dist = np.hypot(d_x, d_y)
    assert conflict.sum() > 200
    assert not conflict[np.abs(z) >= 10.0].any()  # the sphere's section is empty there
    assert np.array_equal(t_x[~conflict], u_x[~conflict]) and np.array_equal(t_y[~conflict], u_y[~conflict])
    c = conflict
    out = c & (dist > r_h)
    speed = np.hypot(u_x, u_y)
    # the smallest change: the orthogonal projection on the tangent, never faster, never closing faster
    assert np.all(np.hypot(t_x, t_y)[out] <= speed[out] * (1 + 1e-12))
    moved = out & (np.hypot(t_x, t_y) > 0)
    np.testing.assert_allclose(((u_x - t_x) * t_x + (u_y - t_y) * t_y)[moved], 0.0, atol=1e-9)
    closing_old, closing_new = -(d_x * u_x + d_y * u_y) / dist, -(d_x * t_x + d_y * t_y) / dist
    assert np.all(closing_new[c] <= closing_old[c] + 1e-9)
    cross_new = d_x * t_y - d_y * t_x
    cross_old = d_x * u_y - d_y * u_x
    # the new straight path grazes the circle of radius R_h: miss distance |d x u| / |u| == R_h
    np.testing.assert_allclose(np.abs(cross_new[moved]) / np.hypot(t_x, t_y)[moved], r_h[moved], rtol=1e-9)
    # on the side it was passing; but from behind, more than 30 deg off the tail: astern
    astern = (d_x < 0) & (np.abs(d_y) > 0.5 * dist)
    same = moved & ~astern & (cross_old != 0)
    assert same.sum() > 100 and np.all(np.sign(cross_new[same]) == np.sign(cross_old[same]))
    behind = moved & astern
    # (the side whose normal to the line of sight points back, -x: round the leader's tail)
    assert behind.sum() > 50 and np.all(np.sign(cross_new[behind]) == np.sign(d_y[behind]))
    # inside the circle: outwards at least at the command's speed; the sideways part kept and, if
    # still closing, a side-step at the closing rate towards the side the (actual) path passes
    inside = c & (dist < r_h)
    assert inside.any()
    radial_new = (t_x * d_x + t_y * d_y)[inside] / dist[inside]
    assert np.all(radial_new >= speed[inside] * (1 - 1e-9))
    side = np.where(cross_old >= 0, 1.0, -1.0)
    expected = cross_old + dist * np.maximum(closing_old, 0.0) * side
    assert (inside & (closing_old > 0)).sum() > 10 and (inside & (closing_old <= 0)).sum() > 10
    np.testing.assert_allclose(cross_new[inside], expected[inside], rtol=1e-9, atol=1e-9)


def test_the_closing_speed_is_capped_at_the_braking_distance():
    """No output closes on the leader faster than the airframe can shed before the keep-out circle
    (after its reaction time); where the cap alone acts, only the closing part changes."""
    rng = np.random.default_rng(3)
    n = 5000
    d_x, d_y, z = rng.uniform(-80, 80, n), rng.uniform(-80, 80, n), rng.uniform(-12, 12, n)
    u_x, u_y = rng.uniform(-15, 15, n), rng.uniform(-15, 15, n)
    a_x, a_y = rng.uniform(-15, 15, n), rng.uniform(-15, 15, n)
    goal = rng.uniform(0, 80, n)
    # (the actual path looked at for no time: it never enters, so nothing turns -- a turn may close
    # faster in the command's terms, avoid_leader's doc)
    gains = GuidanceGains(imminent_s=1e-9)
    t_x, t_y, changed = avoid_leader(d_x, d_y, z, u_x, u_y, a_x, a_y, goal, R_D, gains, 24.0, 0.0)
    r_h2 = 10.0**2 - z * z
    dist = np.hypot(d_x, d_y)
    room = np.clip(dist - np.sqrt(np.clip(r_h2, 0, None)), 0, None)
    cap = closing_cap(room, gains)
    # the cap is the braking distance with a reaction time: c tau + c^2 / (2 a) == room
    np.testing.assert_allclose(cap * gains.brake_lag_s + cap**2 / (2 * gains.brake_mps2), room, rtol=1e-9, atol=1e-9)
    # no lag: the textbook stopping speed sqrt(2 a s)
    np.testing.assert_allclose(closing_cap(room, GuidanceGains(brake_lag_s=0.0)), np.sqrt(2 * 1.15 * room), rtol=1e-12)
    closing_old, closing_new = -(d_x * u_x + d_y * u_y) / dist, -(d_x * t_x + d_y * t_y) / dist
    flat = r_h2 > 0
    over = flat & (closing_old > cap)
    assert over.sum() > 500 and np.all(changed[over])
    assert np.all(closing_new[flat] <= np.maximum(cap[flat], 0.0) + 1e-9)
    assert not changed[~flat].any()  # stacked: no cap and no cone
    _, _, cone_only = avoid_leader(d_x, d_y, z, u_x, u_y, a_x, a_y, goal, R_D, GuidanceGains(brake_mps2=1e9,
                                                                                             imminent_s=1e-9),
                                  24.0, 0.0)
    alone = over & ~cone_only & (dist > np.sqrt(np.clip(r_h2, 0, None)))
    # a cap that leaves a clear path: the closing rate is the cap, the sideways part is kept
    cap_only = alone
    assert cap_only.sum() > 50
    np.testing.assert_allclose(closing_new[cap_only], cap[cap_only], rtol=1e-9)
    np.testing.assert_allclose((d_x * t_y - d_y * t_x)[cap_only], (d_x * u_y - d_y * u_x)[cap_only], rtol=1e-9)
    # inside the circle there is no room to brake: no cap, the follower moves out at the command's speed
    inside = flat & (dist < np.sqrt(np.clip(r_h2, 0, None)))
    assert inside.sum() > 20
    radial_new = (t_x * d_x + t_y * d_y)[inside] / dist[inside]
    assert np.all(radial_new >= np.hypot(u_x, u_y)[inside] * (1 - 1e-9))


def test_a_follower_still_closing_fast_turns_although_its_command_is_clear():
    """The command already says "fall back" (its path is clear), but the follower is still
    flying at the leader (its airspeed lags): the actual path, checked 1.5 s ahead, conflicts, and
    the follower turns onto the nearest course whose path at its present airspeed clears
    (:func:`turn_to_clear`), flown at the commanded speed; towards the side it is passing."""
    d_x, d_y = np.array([-20.0]), np.array([2.0])  # 20 m behind, 2 m right
    u_x, u_y = np.array([-6.0]), np.array([0.0])  # commanded: straight back, away from the leader
    a_x, a_y = np.array([8.0]), np.array([0.0])  # actual: 8 m/s at it, 2.5 s to the leader
    f_x, f_y = np.array([24.0]), np.array([0.0])  # a leader flying straight at 24 m/s
    gains = GuidanceGains()
    t_x, t_y, conflict = avoid_leader(d_x, d_y, 0.0, u_x, u_y, a_x, a_y, 50.0, R_D, gains, f_x, f_y)
    assert conflict[0]
    r_h2 = np.array([min(gains.separation_m, gains.separation_fraction * R_D) ** 2])
    # the side: the actual path's (the command is nearly along the line of sight), -1
    c, s = turn_to_clear(d_x, d_y, f_x, f_y, a_x, a_y, r_h2, gains.lookahead_s, np.array([-1.0]))
    commanded_speed = np.hypot(u_x + f_x, u_y + f_y)[0]
    np.testing.assert_allclose([t_x[0] + f_x[0], t_y[0] + f_y[0]], commanded_speed * np.array([c[0], s[0]]),
                               rtol=0, atol=1e-12)
    present = np.hypot(a_x + f_x, a_y + f_y)[0] * np.array([c[0], s[0]]) - [f_x[0], f_y[0]]
    assert _clear(np.array([d_x[0], d_y[0]]), present, np.sqrt(r_h2[0]), gains.lookahead_s)
    assert t_y[0] + f_y[0] > 0  # to its right, the side it is already on (d_y > 0)
    # at 2 m/s it is still 17 m away after the 1.5 s looked at: no conflict
    _, _, later = avoid_leader(d_x, d_y, 0.0, u_x, u_y, a_x / 4, a_y, 50.0, R_D, gains, f_x, f_y)
    assert not later[0]


# A JSBSim follower in a `random` training world (seed 0's evaluation, world 4, t = 81.3 s) as the
# law observed it: 17 m off the leader's left-rear (slot 30 m behind-left), 1.5 m/s faster, the
# leader 3 s into a hard reversal to the left (-27.6 deg of roll): turning towards it.
REVERSAL = dict(r=17.1037, eta_l=4.49284, eta_f=1.11421, xi_f=0.047696, airspeed_l=24.5515, airspeed_f=26.0625,
                phi_l=-0.481498, r_d=30.0, eta_l_d=3.92699, xi_f_d=0.0)


def _frame(x: dict):
    """(d, f, a): the follower's horizontal position, the leader frame's velocity there and the
    follower's velocity relative to it (leader axes), as guidance_commands computes them."""
    h = x["r"] * np.cos(x["xi_f"])
    d = np.array([h * np.cos(x["eta_l"]), h * np.sin(x["eta_l"])])
    w = 9.80665 * np.tan(x["phi_l"]) / x["airspeed_l"]
    f = np.array([x["airspeed_l"] - w * d[1], w * d[0]])
    chi = x["eta_l"] - x["eta_f"] + np.pi
    return d, f, x["airspeed_f"] * np.array([np.cos(chi), np.sin(chi)]) - f


def _clear(d, u, r: float, horizon: float) -> bool:
    t = np.clip(-(d @ u) / (u @ u), 0.0, horizon)
    return bool(np.hypot(*(d + t * u)) >= r)


def test_a_follower_the_leader_turns_into_banks_with_it_instead_of_unbanking():
    """The side-step asked this follower to drop back at ~11 m/s relative, a speed it cannot
    reach; the course of that command lay to its right, so it unbanked into the leader's path and
    collided 2 s later. Turning to clear at its present speed, the law banks it further left (the
    leader's way) than even the law without any cone, onto the nearest course whose straight path
    at that speed keeps out of the 10 m circle for the 10 s looked ahead. The nearest clear course
    is 4 deg left of its own (2 deg left does not clear; the nearest clear course to the right is
    52 deg away); the law takes the 16 deg one that opens from the leader (the next test)."""
    x = {k: np.array([v]) for k, v in REVERSAL.items()}
    _, roll_turn = _commands(x, GuidanceGains())
    _, roll_free = _commands(x, GuidanceGains(separation_m=0.0))
    assert roll_turn[0] < roll_free[0] < np.radians(-25.0)
    d, f, a = (v[:, 0] for v in _frame(x))
    speed, chi = np.hypot(*(a + f)), np.arctan2(*(a + f)[::-1])
    left4 = chi - np.radians(4.0)
    assert _clear(d, speed * np.array([np.cos(left4), np.sin(left4)]) - f, 10.0, 10.0)
    left2 = chi - np.radians(2.0)
    assert not _clear(d, speed * np.array([np.cos(left2), np.sin(left2)]) - f, 10.0, 10.0)
    right = [k for k in range(1, 91) if _clear(d, speed * np.array([np.cos(chi + np.radians(2 * k)),
                                                                    np.sin(chi + np.radians(2 * k))]) - f, 10.0, 10.0)]
    assert right and 2 * right[0] == 52


def test_a_course_that_opens_from_the_leader_pays_no_other_side_margin():
    """The same follower: the 4 deg turn left clears but still closes on the leader, passing it on
    the side other than the law's (-1), so it costs 4 + 30 deg; the 16 deg turn, the nearest whose
    relative path opens (d . u >= 0: it passes on neither side), costs 16 and wins. Every clear
    course nearer than it closes on the other side. Array and scalar search agree."""
    from formation_bridge.control.guidance import _turn_to_clear_scalar

    x = {k: np.array([v]) for k, v in REVERSAL.items()}
    d, f, a = (v[:, 0] for v in _frame(x))
    speed, chi = np.hypot(*(a + f)), np.arctan2(*(a + f)[::-1])
    c, s = turn_to_clear(*(np.array([v]) for v in (d[0], d[1], f[0], f[1], a[0], a[1], 100.0)), 10.0, np.array([-1.0]))
    assert np.degrees(np.arctan2(s[0], c[0]) - chi) == pytest.approx(-16.0, abs=1e-9)
    u = speed * np.array([c[0], s[0]]) - f
    assert d @ u >= 0.0 and _clear(d, u, 10.0, 10.0)
    for k in range(-7, 8):  # the nearer courses: clear ones close, on the other side
        th = chi + np.radians(2 * k)
        u_k = speed * np.array([np.cos(th), np.sin(th)]) - f
        if _clear(d, u_k, 10.0, 10.0):
            assert d @ u_k < 0.0 and d[0] * u_k[1] - d[1] * u_k[0] > 0.0
    assert _turn_to_clear_scalar(d[0], d[1], f[0], f[1], a[0], a[1], 100.0, 10.0, -1.0) == pytest.approx((c[0], s[0]))


def test_turning_to_clear_keeps_the_laws_side_unless_the_other_is_much_nearer():
    """Dead behind and overtaking, both sides need about the same turn: the law's side is kept
    (one that picked the other chattered into the leader). The other side wins only when its turn
    is at least OTHER_SIDE_RAD (30 deg) smaller: the reversal above, 4 against 52 deg."""
    d = np.array([[-15.0], [0.0]])
    f = np.array([[24.0], [0.0]])
    a = np.array([[4.0], [0.0]])  # 28 m/s dead at it
    args = (d[0], d[1], f[0], f[1], a[0], a[1], np.array([100.0]), 10.0)
    for side in (1.0, -1.0):
        c, s = turn_to_clear(*args, np.array([side]))
        u = 28.0 * np.array([c[0], s[0]]) - f[:, 0]
        assert np.sign(d[0, 0] * u[1] - d[1, 0] * u[0]) == side and _clear(d[:, 0], u, 10.0, 10.0)


@pytest.mark.parametrize("r_max, lead", [(20.0, {}), (20.0, {"separation_m": 15.0}), (1500.0, {}),
                                         (1500.0, {"airspeed_lead": 5.0, "airspeed_lead_deadband_mps": 0.0}),
                                         (60.0, {"airspeed_lead": 0.5, "airspeed_lead_deadband_mps": 2.0})])
def test_the_scalar_law_equals_the_array_law_through_conflicts(r_max, lead):
    x = _random_relative(3000, 2, r_max)
    gains = GuidanceGains(**lead)
    v, phi = _commands(x, gains)
    lo, hi, roll_max = 17.5, 34.0, np.radians(45.0)
    array = np.clip(np.stack([2 * (v - lo) / (hi - lo) - 1, phi / roll_max], -1), -1, 1)
    keys = ("r", "eta_l", "eta_f", "xi_f", "airspeed_l", "airspeed_f", "phi_l", "r_d", "eta_l_d", "xi_f_d")
    scalar = np.array([guidance_action_scalar(*(float(x[k][i]) for k in keys), gains, (lo, hi), roll_max)
                       for i in range(len(x["r"]))])
    np.testing.assert_allclose(scalar, array, rtol=0, atol=1e-9)


def test_the_airspeed_lead_overdrives_the_gap_beyond_its_dead_band_and_nothing_else():
    """The command is ``|v_c| + (k - 1) sign(gap) max(|gap| - deadband, 0)``, ``gap = |v_c| - V_f``:
    the plain law's speed inside the dead-band, continuous at its edge, the same roll everywhere."""
    x = _random_relative(3000, 3, 1500.0)
    plain_v, plain_phi = _commands(x, GuidanceGains(airspeed_lead=1.0))
    gap = plain_v - x["airspeed_f"]
    for k, band in ((3.0, 0.5), (5.0, 0.0), (0.5, 2.0)):
        v, phi = _commands(x, GuidanceGains(airspeed_lead=k, airspeed_lead_deadband_mps=band))
        expected = plain_v + (k - 1.0) * np.sign(gap) * np.maximum(np.abs(gap) - band, 0.0)
        np.testing.assert_allclose(v, expected, rtol=0, atol=1e-9)
        inside = np.abs(gap) <= band
        if band > 0:
            assert inside.sum() > 10 and (~inside).sum() > 10
            np.testing.assert_array_equal(v[inside], plain_v[inside])
        np.testing.assert_array_equal(phi, plain_phi)


def test_the_leaders_airspeed_error_is_fed_forward_one_for_one_after_the_lead():
    """The command is the law's (lead included) plus ``gain * e_V``; the roll is untouched, and a
    zero error or a zero gain leaves the law bit for bit as it was."""
    x = _random_relative(3000, 4, 1500.0)
    e_v = np.random.default_rng(9).uniform(-8.0, 8.0, 3000)
    args = [x[k] for k in ("r", "eta_l", "eta_f", "xi_f", "airspeed_l", "airspeed_f", "phi_l", "r_d", "eta_l_d",
                           "xi_f_d")]
    off = GuidanceGains(leader_airspeed_feedforward=0.0)
    plain_v, plain_phi = guidance_commands(*args, off)
    for gain in (1.0, 0.4):
        v, phi = guidance_commands(*args, GuidanceGains(leader_airspeed_feedforward=gain), e_v)
        np.testing.assert_allclose(v, plain_v + gain * e_v, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(phi, plain_phi)
        assert np.array_equal(guidance_commands(*args, GuidanceGains(leader_airspeed_feedforward=gain))[0], plain_v)
    assert np.array_equal(guidance_commands(*args, off, e_v)[0], plain_v)
    with pytest.raises(ValueError, match="leader_airspeed_feedforward"):
        GuidanceGains(leader_airspeed_feedforward=-1.0)


def test_the_airspeed_lead_shortens_the_lag_it_is_sized_for():
    """The law itself, flying the kinematic world's airspeed channel (the calibrated lag tau =
    2.12 s; the slew limit lifted so that the lag alone acts): a follower in its slot behind a
    straight leader 4 m/s faster closes the gap as the analytic solution says. Beyond the
    dead-band d the command is ``V + k g - (k - 1) d`` for the gap g, so g - d (k - 1) / k decays
    at k / tau and g reaches d at ``t = (tau / k) ln((g0 - d (k - 1) / k) / (d / k))``: 2.18 s
    at k = 3 against the plain command's ``tau ln(g0 / d)`` = 4.41 s."""
    import dataclasses

    from formation_bridge.physics.airframe import load_airframe
    from formation_bridge.sim.kinematic import V_, params_for, transition

    base = load_airframe("aerosonde")
    airframe = dataclasses.replace(base, response=dataclasses.replace(base.response, accel_max_mps2=100.0))
    dt, tau, g0, band = 0.05, airframe.response.airspeed_tau_s, 4.0, 0.5
    params = params_for(airframe, dt)
    eta_d = np.radians(225.0)

    def time_to_band(k: float) -> float:
        gains = GuidanceGains(airspeed_lead=k, airspeed_lead_deadband_mps=band)
        x = np.zeros((7, 2, 1))
        x[V_, 1] = 22.0
        leader_v = 22.0 + g0
        for step in range(1, 2000):
            # in the slot, flying the leader's course (eta_f = eta_l + pi): the law wants the leader's speed
            v_cmd, _ = guidance_commands(np.array([R_D]), np.array([eta_d]), np.array([eta_d - np.pi]), np.zeros(1),
                                         np.array([leader_v]), x[V_, 1, :], np.zeros(1), np.array([R_D]),
                                         np.array([eta_d]), np.zeros(1), gains)
            cmd = np.zeros((3, 2, 1))
            cmd[1, 1] = v_cmd
            x = transition(x, cmd, params, np.zeros((3, 1)), dt)
            if leader_v - x[V_, 1, 0] <= band:
                return step * dt
        raise AssertionError("never reached the band")

    for k in (1.0, 3.0):
        analytic = (tau / k) * np.log((g0 - band * (k - 1) / k) / (band / k))
        assert time_to_band(k) == pytest.approx(analytic, abs=dt)
    assert time_to_band(3.0) < 0.5 * time_to_band(1.0)


def test_bad_separation_gains_are_refused():
    from formation_bridge.config import FieldError

    for kwargs in ({"separation_m": -1.0}, {"separation_fraction": 1.0}, {"lookahead_s": 0.0}, {"brake_mps2": -1.0},
                   {"brake_lag_s": -0.5}, {"airspeed_lead": 0.0},
                   {"airspeed_lead": float("inf")}, {"airspeed_lead_deadband_mps": -0.1},
                   {"airspeed_lead_deadband_mps": float("nan")}):
        with pytest.raises(FieldError, match=next(iter(kwargs))):
            GuidanceGains(**kwargs)


SCENARIO = """name: close_start
duration_s: 60
control_hz: 20
leader:
  start: {altitude_m: 300, airspeed_mps: 24, course_deg: 0}
  program:
    - {duration_s: 60, airspeed_mps: 24, turn_radius_m: 200, direction: right, climb_mps: 0}
formation: {range_m: 30, eta_l_deg: 225, xi_f_deg: 0}
follower_start: {range_m: [10, 30], eta_l_deg: [0, 360], xi_f_deg: [0, 0], airspeed_mps: [22, 26],
                 course_offset_deg: [-10, 10]}
sensor: none
wind: {north_mps: 0, east_mps: 0, down_mps: 0}
settle_by_s: 50
steady_window_s: 10
"""


def _rollout(scenario_text: str, path, gains: GuidanceGains) -> tuple[int, float]:
    """64 kinematic truth-fed worlds of the law on a scenario written to ``path``: (collisions, closest range)."""
    from formation_bridge.control.baseline import Baseline, baseline_config
    from formation_bridge.learning.env import EnvConfig, FormationVecEnv

    path.write_text(scenario_text)
    env = FormationVecEnv(baseline_config(EnvConfig(scenarios=(str(path),), obs_source="truth")), 64, seed=0,
                          autoreset=False)
    law = Baseline.for_env(env, gains)
    obs, _ = env.reset()
    alive, collided, r_min = np.ones(64, bool), np.zeros(64, bool), np.inf
    for _ in range(int(env.episode_steps.max())):
        obs, _, terminated, truncated, info = env.step(law(obs))
        r_min = min(r_min, float(np.min(info["r"][alive])))
        collided |= alive & terminated
        alive &= ~(terminated | truncated)
    return int(collided.sum()), r_min


def test_followers_started_close_in_all_directions_never_collide(tmp_path):
    """Started 10-30 m from the leader at any azimuth with the slot behind-left: without the
    collision cone some fly through the leader (the env's 3 m collision); with it none come
    within 6 m (the sphere is 10 m; the follower's lag lets it cut inside a little)."""
    path = tmp_path / "close_start.yaml"
    collided_off, _ = _rollout(SCENARIO, path, GuidanceGains(separation_m=0.0))
    collided_on, r_min = _rollout(SCENARIO, path, GuidanceGains())
    assert collided_off >= 1
    assert collided_on == 0 and r_min >= 6.0, (collided_on, r_min)


BEHIND = """name: behind
duration_s: 30
control_hz: 20
leader:
  start: {{altitude_m: 300, airspeed_mps: 24, course_deg: 0}}
  program:
    - {{duration_s: 30, airspeed_mps: 24}}
formation: {{range_m: 30, eta_l_deg: {eta}, xi_f_deg: 0}}
follower_start: {{range_m: [12, 20], eta_l_deg: [170, 190], xi_f_deg: [0, 0], airspeed_mps: [26, 30],
                 course_offset_deg: [-3, 3]}}
sensor: none
wind: {{north_mps: 0, east_mps: 0, down_mps: 0}}
settle_by_s: 25
steady_window_s: 5
"""


def _collisions_from_behind(tmp_path, eta_deg: float, gains: GuidanceGains) -> tuple[int, float]:
    return _rollout(BEHIND.format(eta=eta_deg), tmp_path / f"behind_{eta_deg:g}.yaml", gains)


def test_followers_overtaking_from_close_behind(tmp_path):
    """Started 12-20 m dead behind the leader and 2-6 m/s faster (the airspeed lag lets them close for
    seconds whatever is commanded): no collision with the cone, and never closer than without it,
    for the slot behind-left (200, 225 deg) and dead behind (in trail, 180 deg: 15 of 64 collide
    without the cone; 2 of 64 did with it until the follower side-stepped inside the circle too)."""
    for eta in (180.0, 200.0, 225.0):
        off, r_off = _collisions_from_behind(tmp_path, eta, GuidanceGains(separation_m=0.0))
        on, r_on = _collisions_from_behind(tmp_path, eta, GuidanceGains())
        assert on == 0 and r_on >= r_off, (eta, on, r_on, r_off)
        if eta == 180.0:
            assert off >= 8, off  # the hard case is hard


def test_the_leaders_airspeed_error_fades_with_the_age_of_its_target():
    """``k_ff e_V exp(-age / fade)`` on the airspeed command: the whole error at age 0, 1/e of it one
    fade later; the roll is untouched. Array and scalar law agree. A fade must be > 0."""
    x = _random_relative(500, 3)
    lo, hi, roll_max = 17.5, 34.0, np.radians(45.0)
    for fade in (4.0, 10.0):
        gains = GuidanceGains(leader_airspeed_feedforward_fade_s=fade)
        v0, phi0 = _commands(x, gains)
        for age in (0.0, 4.0, 30.0):
            v, phi = guidance_commands(x["r"], x["eta_l"], x["eta_f"], x["xi_f"], x["airspeed_l"], x["airspeed_f"],
                                       x["phi_l"], x["r_d"], x["eta_l_d"], x["xi_f_d"], gains, 2.0, age)
            expected = 2.0 * np.exp(-age / fade)
            np.testing.assert_allclose(v - v0, expected, rtol=0, atol=1e-12)
            np.testing.assert_array_equal(phi, phi0)
            keys = ("r", "eta_l", "eta_f", "xi_f", "airspeed_l", "airspeed_f", "phi_l", "r_d", "eta_l_d", "xi_f_d")
            array = np.clip(np.stack([2 * (v - lo) / (hi - lo) - 1, phi / roll_max], -1), -1, 1)
            scalar = np.array([guidance_action_scalar(*(float(x[k][i]) for k in keys), gains, (lo, hi), roll_max,
                                                      2.0, age) for i in range(len(x["r"]))])
            np.testing.assert_allclose(scalar, array, rtol=0, atol=1e-9)
    for bad in (-1.0, 0.0):
        with pytest.raises(Exception, match="leader_airspeed_feedforward_fade_s"):
            GuidanceGains(leader_airspeed_feedforward_fade_s=bad)


def test_the_leaders_measured_turn_rate_replaces_the_coordinated_one():
    """``omega_l`` enters the law only as the leader's turn rate: a given rate ``w`` (``turn_rate_l``)
    flies exactly what the coordinated turn of the roll ``atan(V_l w / g)`` flies; NaN (not known)
    flies the broadcast roll's ``g tan(phi_l) / V_l``."""
    x = _random_relative(3000, 11)
    rng = np.random.default_rng(12)
    w = rng.uniform(-0.3, 0.3, 3000)
    w[::7] = np.nan
    args = [x[k] for k in ("r", "eta_l", "eta_f", "xi_f", "airspeed_l", "airspeed_f", "phi_l", "r_d", "eta_l_d",
                           "xi_f_d")]
    g = 9.80665
    as_roll = dict(x, phi_l=np.where(np.isnan(w), x["phi_l"], np.arctan(x["airspeed_l"] * w / g)))
    measured = guidance_commands(*args, GuidanceGains(), 0.0, 0.0, w)
    np.testing.assert_allclose(measured, _commands(as_roll, GuidanceGains()), rtol=0, atol=1e-9)
    coordinated = _commands(x, GuidanceGains())
    np.testing.assert_array_equal(np.array(measured)[:, ::7], np.array(coordinated)[:, ::7])
    assert (np.abs(np.array(measured) - np.array(coordinated))[1] > 1e-3).mean() > 0.5  # it does change the roll


def test_the_velocity_bias_is_left_out_of_the_command():
    """The follower moves by the EKF's bias whatever it is commanded: the biased command plus the
    bias is the unbiased command (the course taken back from the roll), in both versions of the law."""
    x = _random_relative(500, 7)
    gains = GuidanceGains(separation_m=0.0, airspeed_lead=1.0, airspeed_lead_deadband_mps=0.0,
                          velocity_bias_floor_mps=0.0)
    rng = np.random.default_rng(8)
    b_a, b_c = rng.uniform(-2.0, 2.0, 500), rng.uniform(-2.0, 2.0, 500)

    def velocity(airspeed_cmd, roll_cmd):
        omega_l = 9.80665 * np.tan(x["phi_l"]) / x["airspeed_l"]
        chi_f = x["eta_l"] - x["eta_f"] + np.pi
        chi_c = chi_f + (9.80665 * np.tan(roll_cmd) / x["airspeed_f"] - omega_l) / gains.k_course_per_s
        return airspeed_cmd * np.cos(chi_c), airspeed_cmd * np.sin(chi_c)

    args = [x[k] for k in ("r", "eta_l", "eta_f", "xi_f", "airspeed_l", "airspeed_f", "phi_l", "r_d", "eta_l_d",
                           "xi_f_d")]
    plain = velocity(*guidance_commands(*args, gains))
    biased = velocity(*guidance_commands(*args, gains, bias_along=b_a, bias_cross=b_c))
    # (a course error past +-pi/2 wraps, and the roll's arctan then hides it: those are left out)
    chi_err = np.abs(np.arctan2(plain[1], plain[0]) - (x["eta_l"] - x["eta_f"] + np.pi))
    ok = np.cos(chi_err) > 0.2
    assert ok.mean() > 0.3
    np.testing.assert_allclose(biased[0][ok] + b_a[ok], plain[0][ok], atol=1e-6)
    np.testing.assert_allclose(biased[1][ok] + b_c[ok], plain[1][ok], atol=1e-6)
    # a bias beyond velocity_bias_max_mps counts only up to it
    capped = guidance_commands(*args, gains, bias_along=10 * b_a, bias_cross=10 * b_c)
    norm = np.hypot(10 * b_a, 10 * b_c)
    scale = np.minimum(1.0, gains.velocity_bias_max_mps / norm)
    at_cap = guidance_commands(*args, gains, bias_along=10 * b_a * scale, bias_cross=10 * b_c * scale)
    np.testing.assert_allclose(capped[0], at_cap[0], rtol=1e-12)
    # below the floor the bias is left to the position loop (the command bit for bit the unbiased
    # one); above it, it counts with the weight 1 - (floor / |b|)^2
    floored = replace(gains, velocity_bias_floor_mps=0.2)
    small = guidance_commands(*args, floored, bias_along=0.1 * np.cos(b_a), bias_cross=0.1 * np.sin(b_a))
    assert (small[0] == guidance_commands(*args, floored)[0]).all()
    big = guidance_commands(*args, floored, bias_along=np.full(500, 1.8), bias_cross=np.zeros(500))
    weight = 1.0 - (0.2 / 1.8) ** 2
    np.testing.assert_allclose(big[0], guidance_commands(*args, gains, bias_along=np.full(500, 1.8 * weight),
                                                         bias_cross=np.zeros(500))[0], rtol=1e-12)
    # the scalar law agrees
    lo, hi, roll_max = 17.5, 34.0, np.radians(45.0)
    for i in range(20):
        one = guidance_action_scalar(*(float(a[i]) for a in args[:7]), float(x["r_d"][i]), float(x["eta_l_d"][i]),
                                     float(x["xi_f_d"][i]), floored, (lo, hi), roll_max,
                                     bias_along=float(b_a[i]), bias_cross=float(b_c[i]))
        v, phi = guidance_commands(*(a[i:i + 1] for a in args), floored, bias_along=b_a[i:i + 1],
                                   bias_cross=b_c[i:i + 1])
        a_v = float(np.clip(2.0 * (v[0] - lo) / (hi - lo) - 1.0, -1.0, 1.0))
        assert one == pytest.approx((a_v, float(np.clip(phi[0] / roll_max, -1.0, 1.0))), abs=1e-12)
