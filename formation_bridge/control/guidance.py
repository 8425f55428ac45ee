"""The virtual-point formation guidance law, as a pure function of the observation inputs.

One law, three users: the classical baseline controller (:mod:`formation_bridge.control.baseline`),
the residual policies (``action.base: baseline`` — the learned actor adds a bounded
correction to this law's action, in the env during training and in the bridge in flight), and
the bridge. It needs only what the follower has without GPS (:class:`ObsInputs`).

Working in axes aligned with the leader's course (x along it, y to its right):

- follower position ``d = h (cos eta_l, sin eta_l)``, ``h = r cos xi_f``; the set-point
  ``d* = h_d (cos eta_l_d, sin eta_l_d)``; error ``e = d - d*``;
- the virtual point moves with the leader, which turns at ``omega_l``: the coordinated turn banked
  about its airspeed vector, from its broadcast roll, pitch and climb (``turn_rate_l``; else
  ``g tan(phi_l) / V_l``, its broadcast roll):
  ``v* = (V_l, 0) + omega_l z x d* = (V_l - omega_l d*_y, omega_l d*_x)``;
- commanded velocity ``v_c = v* - k_p sat(e)`` (the correction saturated at ``v_max``);
- airspeed command ``|v_c|``, overdriven against the flight controller's airspeed lag: beyond a
  0.5 m/s dead-band the gap ``|v_c| - V_f`` is commanded ``k_lead`` (3) times over; plus the
  leader's broadcast airspeed error (its target minus its airspeed), fading with the target's age
  (``leader_airspeed_feedforward``, ``leader_airspeed_feedforward_fade_s``);
- course command ``chi_c = atan2(v_c)``; the follower's course in these axes is
  ``eta_l - eta_f + pi`` (both azimuths measured from the airspeed vectors);
- turn-rate command ``omega_c = omega_l + k_chi wrap(chi_c - chi_f)``, roll command
  ``atan(V_f omega_c / g)``.

Collision avoidance (a collision cone about the leader). The virtual point is reached along
whatever line the correction draws, and that line can pass through the leader: a follower that
finds itself ahead of the leader (after the flight controller's failsafe loiter, say) with its
slot behind it flies straight back through the leader. So the law keeps a sphere of radius
``R = min(separation_m, separation_fraction * r_d)`` about the leader clear:

- relative velocity in the leader's (rotating) frame ``u = v_c - (V_l, 0) - omega_l z x d``;
- at the follower's vertical offset ``z = r sin xi_f`` the sphere's section has radius
  ``R_h = sqrt(R^2 - z^2)`` (none when ``|z| >= R``: stacked formations are already clear);
- first a braking-distance cap: ``u``'s closing rate on the leader is cut to the speed ``c`` the
  airframe can shed before the circle below, ``c tau + c^2 / (2 a) = dist - R_h`` (its airspeed
  slews at ``a`` = 1.15 m/s^2 after ``tau`` = 2.1 s; the sideways part is kept). Without it the
  saturated correction closed at ~11 m/s from 100 m out, and the cone acted 1.3 s from impact;
- the straight relative path ``d + t u`` is looked along for ``t`` up to the time it takes to
  cover the distance to the set-point (at most ``lookahead_s``), and so is the *actual* one
  ``d + t a`` (``a`` from the follower's airspeed and course; at most ``imminent_s``: the
  airspeed lags its command by seconds, so a follower still closing fast collides before a
  slower command takes effect);
- if the commanded path enters the circle of radius ``R_h``, ``u`` is replaced by its projection
  on the tangent of that circle on the side it was passing (the smallest change that makes it
  graze the circle; it never closes faster than the command) -- except that a follower behind
  the leader and more than 30 deg off its tail passes astern (it cannot outrun the leader to pass
  ahead; a JSBSim figure-8 follower that tried collided);
- if only the actual path enters (the command already falls back, the aircraft has not yet),
  the follower turns: it flies the course nearest its own whose
  straight relative path *at its present airspeed* stays clear for ``lookahead_s``, passing on
  the side below unless the other side needs a turn 30 deg smaller (a course whose relative path
  opens from the leader passes on neither side: no margin), at the commanded speed. (A
  side-step at the actual closing rate can ask for a speed the aircraft cannot reach -- ~11 m/s
  slower than the leader -- and a follower on the inside of a leader reversing its turn towards
  it then unbanks into the leader's path: docs/guidance.md.) The side:
  the one the command passes (it must not undo the law's own sideways intent; a command within
  ~15 deg of the line of sight takes the actual path's side);
- inside the circle: ``u``'s sideways part is kept, it moves outwards at least at ``|u|``, and a
  follower still closing side-steps at its actual closing rate towards the side its *actual* path
  passes (the command's side flipped as it passed and made in-trail followers chatter);
- ``v_c = u + (V_l, 0) + omega_l z x d`` is flown instead.

Away from a conflict (and below the cap) the law is unchanged, bit for bit (tests/test_guidance.py).

Neighbours (a formation, docs/formations.md): every other aircraft the follower's sensor sees is
kept clear the same way (:func:`avoid_neighbours`): the commanded velocity is turned into that
aircraft's course axes (the follower's course there is ``eta_l - eta_f + pi`` of their relative
state), :func:`avoid_leader` runs with that aircraft in the leader's place and a keep-out radius
of ``separation_m``, and the result is turned back; the farthest first, the nearest last.

Altitude is left to the altitude mode (the flight controller holds or follows the
formation's vertical offset), as for the 2D policies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from formation_bridge.config import require
from formation_bridge.physics.airframe import G_MPS2
from formation_bridge.physics.relative import wrap_pi

ASTERN_MIN_SIN = 0.5
"""A follower behind the leader and more than 30 deg off its tail passes astern. Closer to the
tail (overtaking in trail) the other rules choose: stepping across the tail there collided more."""
SIDEWAYS_FRACTION = 0.25
"""A command whose sideways part is under this fraction of its speed (within ~15 deg of the line
of sight) has no side of its own: a side-step then follows the actual path's side."""


LEADER_TARGET_STEP_MPS = 0.5
"""The leader's airspeed target counts as changed (its age restarts) when it moves by more than this
from where it last changed: a step, or every 0.5 m/s of a ramping target (an ArduPlane leader's TECS
rate-limits its speed demand), but not the last bits of a target computed from two broadcasts."""


def fade_factor(age_s, fade_s: float):
    """``exp(-age / fade)`` (arrays or floats), ``fade_s`` > 0."""
    if isinstance(age_s, float):
        return math.exp(-max(age_s, 0.0) / fade_s)
    return np.exp(-np.maximum(age_s, 0.0) / fade_s)


@dataclass(frozen=True)
class GuidanceGains:
    k_position_per_s: float = 0.25
    """Position error -> velocity correction, 1/s."""
    v_correction_max_mps: float = 8.0
    """Saturation of the correction (limits the closing speed far from the set-point)."""
    k_course_per_s: float = 0.8
    """Course error -> turn rate, 1/s."""
    separation_m: float = 10.0
    """Radius of the sphere about the leader the law keeps clear (0: no collision avoidance)."""
    separation_fraction: float = 0.5
    """...but at most this fraction of the formation range, so that the set-point stays outside it."""
    lookahead_s: float = 10.0
    """How far ahead (s) the commanded straight relative path is checked for a conflict."""
    imminent_s: float = 1.5
    """How far ahead (s) the *actual* relative path is checked (the airspeed lags its command by
    ~2 s: a follower still closing fast collides before its command takes effect). 3 s kept
    JSBSim figure-8 followers as clear but swung them much wider in the kinematic world
    (docs/guidance.md)."""

    airspeed_lead: float = 3.0
    """The airspeed command overdrives the speed change the law wants: with the gap
    ``g = |v_c| - V_f`` and the dead-band ``d``, ``|v_c| + (lead - 1) sign(g) max(|g| - d, 0)``. The flight
    controller's airspeed follows its command as a lag of ~2.1 s (docs/calibration.md); overdriven
    by ``lead`` it closes the gap ~``lead`` times sooner, until thrust or drag limit it (docs/guidance.md,
    "Airspeed lead")."""
    airspeed_lead_deadband_mps: float = 0.5
    """No overdrive within this gap (m/s): the gap's noise (the two airspeeds' sensor noise, 0.14
    m/s RMS under the shipped profiles) would otherwise reach the command ``lead`` times over."""

    leader_airspeed_feedforward: float = 1.0
    """Gain on the leader's broadcast airspeed error ``e_V = V_target - V_l`` (its own autopilot's:
    NAV_CONTROLLER_OUTPUT.aspd_error), added to the airspeed command after the lead: a speed change
    the leader has been commanded reaches the follower's command at once, not ~2 s later through
    the leader's airspeed. The two airframes then speed up or slow down together (both thrust- or
    drag-limited). A leader that does not broadcast it sends nothing: e_V = 0 (docs/guidance.md)."""

    leader_airspeed_feedforward_fade_s: float = 4.0
    """The feed-forward fades with the age of the leader's target, ``exp(-age / fade)``, age = time
    since the target last moved by more than :data:`LEADER_TARGET_STEP_MPS`: a leader reaches a
    commanded change in a few seconds (its airspeed's ~2.1 s lag, ~1.15 m/s^2 of slew), so an error
    still there long after is one it cannot fly away -- a drag-limited leader descending 2 m/s sits
    ~1 m/s above its target for as long as it descends, and the unfaded feed-forward held the
    follower 4.4 deg off its azimuth for the whole descending orbit of the spiral (docs/guidance.md,
    "Fading the feed-forward")."""

    velocity_bias_max_mps: float = 3.0
    """The EKF's estimate of the follower's velocity beyond its airspeed along its heading (the
    relative velocity's bias, ``EstimatedRelative.bias_along``/``bias_cross``) is taken out of the
    commanded velocity, bounded to this magnitude (m/s). An ArduPlane reports equivalent airspeed,
    which at altitude reads several per cent below the true airspeed; a law that took it as true
    airspeed would hold its slot ``bias / k_position_per_s`` metres off (docs/guidance.md, "The
    velocity bias")."""
    velocity_bias_floor_mps: float = 0.2
    """A bias of magnitude ``|b|`` counts with the weight ``max(0, 1 - (floor / |b|)^2)``: not at all
    below the floor, where it is the estimate's own scatter (the kinematic world's, with nothing to
    fly out: up to 0.1 m/s in a steady orbit, 1-sigma 0.03-0.04 m/s) and the position loop holds
    it within ``floor / k_position_per_s``; 99 % of the 1.8 m/s an ArduPlane's equivalent airspeed
    reads short."""

    brake_mps2: float = 1.15
    """The closing speed on the leader is capped at what the airframe can shed before the keep-out
    circle: ``c`` with ``c brake_lag_s + c^2 / (2 brake) = dist - R_h`` -- its airspeed slews at
    ~1.15 m/s^2 after a ~2.1 s lag (docs/calibration.md: ``accel_max_mps2``, ``airspeed_tau_s``);
    0: no cap (the collision cone's geometry alone)."""
    brake_lag_s: float = 2.1
    """The reaction time in the braking distance above (the airspeed's time constant)."""

    def __post_init__(self) -> None:
        require(self.brake_mps2 >= 0, "brake_mps2", f"must be >= 0 (got {self.brake_mps2})")
        require(self.brake_lag_s >= 0, "brake_lag_s", f"must be >= 0 (got {self.brake_lag_s})")
        require(math.isfinite(self.airspeed_lead_deadband_mps) and self.airspeed_lead_deadband_mps >= 0,
                "airspeed_lead_deadband_mps", f"must be finite and >= 0 (got {self.airspeed_lead_deadband_mps})")
        require(math.isfinite(self.airspeed_lead), "airspeed_lead", f"must be finite (got {self.airspeed_lead})")
        require(math.isfinite(self.leader_airspeed_feedforward) and self.leader_airspeed_feedforward >= 0,
                "leader_airspeed_feedforward", f"must be finite and >= 0 (got {self.leader_airspeed_feedforward})")
        require(math.isfinite(self.leader_airspeed_feedforward_fade_s) and self.leader_airspeed_feedforward_fade_s > 0,
                "leader_airspeed_feedforward_fade_s",
                f"must be finite and > 0 (got {self.leader_airspeed_feedforward_fade_s})")
        for name in ("k_position_per_s", "v_correction_max_mps", "k_course_per_s", "lookahead_s", "imminent_s",
                     "airspeed_lead", "velocity_bias_max_mps"):
            require(getattr(self, name) > 0, name, f"must be > 0 (got {getattr(self, name)})")
        require(math.isfinite(self.velocity_bias_floor_mps) and self.velocity_bias_floor_mps >= 0,
                "velocity_bias_floor_mps", f"must be finite and >= 0 (got {self.velocity_bias_floor_mps})")
        require(self.separation_m >= 0, "separation_m", f"must be >= 0 (got {self.separation_m})")
        require(0 < self.separation_fraction < 1, "separation_fraction",
                f"must be in (0, 1) (got {self.separation_fraction})")


def _clearance2(d_x, d_y, u_x, u_y, horizon):
    """Squared smallest distance to the leader along ``d + t u``, ``0 <= t <= horizon`` (arrays)."""
    speed2 = u_x * u_x + u_y * u_y
    t_ca = np.clip(-(d_x * u_x + d_y * u_y) / np.maximum(speed2, 1e-18), 0.0, horizon)
    q_x, q_y = d_x + t_ca * u_x, d_y + t_ca * u_y
    return q_x * q_x + q_y * q_y


def _enters(d_x, d_y, u_x, u_y, goal_dist, r_h2, lookahead_s):
    """Whether the straight relative path ``d + t u``, ``0 <= t <= min(lookahead, goal / |u|)``,
    comes within ``sqrt(r_h2)`` of the leader (arrays)."""
    horizon = np.minimum(lookahead_s, goal_dist / np.maximum(np.sqrt(u_x * u_x + u_y * u_y), 1e-9))
    return _clearance2(d_x, d_y, u_x, u_y, horizon) < r_h2


def closing_cap(room, gains: GuidanceGains):
    """The closing speed (m/s) that can be shed within ``room`` metres (arrays or floats):
    ``a (sqrt(tau^2 + 2 room / a) - tau)``, the root of ``c tau + c^2 / (2 a) = room``."""
    a, tau = gains.brake_mps2, gains.brake_lag_s
    return a * (np.sqrt(tau * tau + 2.0 * room / a) - tau)


TURN_STEP_RAD = math.radians(2.0)
"""Resolution of the course search of :func:`turn_to_clear`."""
_TURN_ORDER = np.array([0] + [k * sgn for k in range(1, 91) for sgn in (1, -1)], dtype=float)
"""The course offsets searched, nearest first (+k before -k), in TURN_STEP_RAD."""
OTHER_SIDE_RAD = math.radians(30.0)
"""The course search of :func:`turn_to_clear` passes the leader on the law's side (the command's, or astern) unless the
other side needs a turn this much smaller: a small margin for the law's intent (an overtaking
follower dead behind has two near-equal turns, and one that picked the other side chattered into the
leader), not so large that it forces a 52 deg turn astern when a 4 deg one clears ahead."""
_TURN_ORDER_LIST = _TURN_ORDER.tolist()


def turn_to_clear(d_x, d_y, f_x, f_y, a_x, a_y, r_h2, horizon, side):
    """The follower's course (unit vector, leader axes) nearest its own whose straight relative
    path at its present speed, ``|a + f|``, stays out of the circle ``r_h2`` for ``horizon`` s --
    a course passing the leader on the other side than ``side`` (+1: the normal to the line of
    sight to its left, as in :func:`avoid_leader`) counts :data:`OTHER_SIDE_RAD` farther, unless
    its path opens from the leader (none clear: the one passing farthest);
    arrays (N,). ``f``: the leader frame's velocity at the follower, ``a``: the follower's actual
    velocity relative to it."""
    d_x, d_y, f_x, f_y, a_x, a_y, r_h2, side = np.broadcast_arrays(
        *(np.asarray(v, dtype=float) for v in (d_x, d_y, f_x, f_y, a_x, a_y, r_h2, side)))
    v_x, v_y = a_x + f_x, a_y + f_y
    speed = np.hypot(v_x, v_y)
    chi = np.arctan2(v_y, v_x)
    theta = chi[..., None] + TURN_STEP_RAD * _TURN_ORDER  # (N, K)
    c, s = np.cos(theta), np.sin(theta)
    u_x, u_y = speed[..., None] * c - f_x[..., None], speed[..., None] * s - f_y[..., None]
    d_x, d_y = d_x[..., None], d_y[..., None]
    gap2 = _clearance2(d_x, d_y, u_x, u_y, horizon)
    other = np.where(d_x * u_y - d_y * u_x >= 0.0, 1.0, -1.0) != side[..., None]
    other &= d_x * u_x + d_y * u_y < 0.0
    cost = np.abs(_TURN_ORDER) + np.where(other, OTHER_SIDE_RAD / TURN_STEP_RAD, 0.0)
    clear = gap2 >= r_h2[..., None]
    k = np.where(clear.any(axis=-1), np.argmin(np.where(clear, cost, np.inf), axis=-1), np.argmax(gap2, axis=-1))
    return np.take_along_axis(c, k[..., None], -1)[..., 0], np.take_along_axis(s, k[..., None], -1)[..., 0]


def avoid_leader(d_x, d_y, z, u_x, u_y, a_x, a_y, goal_dist, r_d, gains: GuidanceGains, f_x, f_y):
    """The commanded relative velocity ``(u_x, u_y)`` (leader frame, m/s) capped at the braking
    distance and turned away from the leader where the straight path from ``(d_x, d_y)`` --
    commanded, or actual ``(a_x, a_y)`` (the follower's airspeed lags its command by seconds) --
    would enter the keep-out sphere (see the module doc), and where it was changed (a mask:
    capped or turned); arrays. ``z``: the follower's height above the leader; ``goal_dist``: its
    distance to the set-point. Never a faster closing rate on the leader than commanded, except
    where it turns (only the actual path enters): that course comes from
    the follower's present airspeed, not from the command, and is flown at the commanded speed,
    so its closing rate in the command's terms may exceed the command's (the aircraft's own
    closing rate is what it lowers). ``f``: the leader frame's velocity at the follower."""
    big_r = np.minimum(gains.separation_m, gains.separation_fraction * r_d)
    r_h2 = big_r * big_r - z * z
    dist = np.maximum(np.hypot(d_x, d_y), 1e-9)
    p_x, p_y = d_x / dist, d_y / dist
    # the braking-distance cap: no faster closing on the leader than can be shed before the circle
    room = np.maximum(dist - np.sqrt(np.clip(r_h2, 0.0, None)), 0.0)
    if gains.brake_mps2 > 0:
        excess = np.maximum(-(u_x * p_x + u_y * p_y) - closing_cap(room, gains), 0.0)
    else:
        excess = np.zeros_like(room)
    capped = (r_h2 > 0) & (excess > 0) & (room > 0)  # (inside the circle rule 7 moves it outwards)
    u_x, u_y = np.where(capped, u_x + excess * p_x, u_x), np.where(capped, u_y + excess * p_y, u_y)
    by_command = _enters(d_x, d_y, u_x, u_y, goal_dist, r_h2, gains.lookahead_s)
    by_actual = _enters(d_x, d_y, a_x, a_y, goal_dist, r_h2, gains.imminent_s)
    conflict = (r_h2 > 0) & (by_command | by_actual)
    if not np.any(conflict):
        return u_x, u_y, capped
    # the side: the one the command passes (a side-step must not undo the law's own sideways
    # intent); a command (nearly) along the line of sight takes the actual path's side
    cross_u, cross_a = p_x * u_y - p_y * u_x, p_x * a_y - p_y * a_x
    sideways = by_command | (np.abs(cross_u) > SIDEWAYS_FRACTION * np.hypot(u_x, u_y))
    side = np.where(np.where(sideways, cross_u, cross_a) >= 0.0, 1.0, -1.0)
    # a follower behind the leader passes astern (the side whose normal points backwards): it
    # cannot outrun the leader to pass ahead of it
    side = np.where((p_x < 0.0) & (np.abs(p_y) > ASTERN_MIN_SIN), np.sign(p_y), side)
    n_x, n_y = -side * p_y, side * p_x  # unit normal to the line of sight, towards that side
    sin_b = np.sqrt(np.clip(r_h2, 0.0, None)) / dist
    inside = sin_b >= 1.0
    sin_b = np.minimum(sin_b, 1.0)
    cos_b = np.sqrt(1.0 - sin_b * sin_b)
    t_x, t_y = -p_x * cos_b + n_x * sin_b, -p_y * cos_b + n_y * sin_b  # the tangent on that side
    radial = u_x * p_x + u_y * p_y  # > 0: moving away from the leader
    # the command's own path enters: its projection on the tangent (the smallest change; positive
    # inside the cone, and never closing faster than the command)
    along = np.maximum(u_x * t_x + u_y * t_y, 0.0)  # (the astern tangent can point away from u: then hold)
    # the actual closing rate (inside the circle the follower side-steps at it)
    step = np.maximum(-(a_x * p_x + a_y * p_y), 0.0)
    # inside: keep the sideways part, move outwards at least at the command's speed
    out = np.maximum(radial, np.hypot(u_x, u_y)) - radial
    # ...and, still closing, side-steps at that rate towards the side its actual path passes (that
    # side does not flip while it passes; the command's side did, and made in-trail followers chatter)
    # (an actual path along the line of sight has no side: the side of the leader's track it is on)
    side_a = np.where(np.abs(cross_a) > 1e-6 * np.hypot(a_x, a_y), np.sign(cross_a), np.where(p_y >= 0.0, 1.0, -1.0))
    in_x = u_x + out * p_x - step * side_a * p_y
    in_y = u_y + out * p_y + step * side_a * p_x
    # only the actual path enters: turn onto the nearest course that clears, at the commanded speed
    side_x, side_y = np.broadcast_arrays(u_x, u_y)
    turn = conflict & ~inside & ~by_command
    if np.any(turn):  # (the course search only for the worlds that turn)
        d_x, d_y, f_x, f_y, a_x, a_y, r_h2, side, u_x, u_y, side_x, side_y, turn = np.broadcast_arrays(
            d_x, d_y, f_x, f_y, a_x, a_y, r_h2, side, u_x, u_y, side_x, side_y, turn)
        c, s = turn_to_clear(d_x[turn], d_y[turn], f_x[turn], f_y[turn], a_x[turn], a_y[turn], r_h2[turn],
                             gains.lookahead_s, side[turn])
        speed_c = np.hypot(u_x[turn] + f_x[turn], u_y[turn] + f_y[turn])
        side_x, side_y = side_x.copy(), side_y.copy()
        side_x[turn] = speed_c * c - f_x[turn]
        side_y[turn] = speed_c * s - f_y[turn]
    new_x = np.where(inside, in_x, np.where(by_command, along * t_x, side_x))
    new_y = np.where(inside, in_y, np.where(by_command, along * t_y, side_y))
    return np.where(conflict, new_x, u_x), np.where(conflict, new_y, u_y), conflict | capped


def _clearance2_scalar(d_x: float, d_y: float, u_x: float, u_y: float, horizon: float) -> float:
    """:func:`_clearance2` for one world in ``math``."""
    speed2 = u_x * u_x + u_y * u_y
    t_ca = min(max(-(d_x * u_x + d_y * u_y) / max(speed2, 1e-18), 0.0), horizon)
    q_x, q_y = d_x + t_ca * u_x, d_y + t_ca * u_y
    return q_x * q_x + q_y * q_y


def _enters_scalar(d_x: float, d_y: float, u_x: float, u_y: float, goal_dist: float, r_h2: float,
                   lookahead_s: float) -> bool:
    horizon = min(lookahead_s, goal_dist / max(math.sqrt(u_x * u_x + u_y * u_y), 1e-9))
    return _clearance2_scalar(d_x, d_y, u_x, u_y, horizon) < r_h2


def _turn_to_clear_scalar(d_x: float, d_y: float, f_x: float, f_y: float, a_x: float, a_y: float, r_h2: float,
                          horizon: float, side: float) -> tuple[float, float]:
    """:func:`turn_to_clear` for one world in ``math`` (the same courses, costs and order)."""
    v_x, v_y = a_x + f_x, a_y + f_y
    speed, chi = math.hypot(v_x, v_y), math.atan2(v_y, v_x)
    penalty = OTHER_SIDE_RAD / TURN_STEP_RAD
    best, best_cost, far, far_gap2 = None, math.inf, (math.cos(chi), math.sin(chi)), -1.0
    for k in _TURN_ORDER_LIST:
        if abs(k) >= best_cost:  # (|k| never falls along the order: no later course costs less)
            break
        theta = chi + TURN_STEP_RAD * k
        c, s = math.cos(theta), math.sin(theta)
        u_x, u_y = speed * c - f_x, speed * s - f_y
        gap2 = _clearance2_scalar(d_x, d_y, u_x, u_y, horizon)
        if gap2 >= r_h2:
            other = (1.0 if d_x * u_y - d_y * u_x >= 0.0 else -1.0) != side
            if d_x * u_x + d_y * u_y >= 0.0:
                other = False
            cost = abs(k) + (penalty if other else 0.0)
            if cost < best_cost:
                best, best_cost = (c, s), cost
        elif best is None and gap2 > far_gap2:  # (k = 0 first: the own course if all are NaN)
            far, far_gap2 = (c, s), gap2
    return best if best is not None else far


def _avoid_scalar(d_x: float, d_y: float, z: float, u_x: float, u_y: float, a_x: float, a_y: float,
                  goal_dist: float, r_d: float, gains: GuidanceGains, f_x: float,
                  f_y: float) -> tuple[float, float] | None:
    """:func:`avoid_leader` for one world in ``math`` (the bridge's fast path); None: unchanged."""
    big_r = min(gains.separation_m, gains.separation_fraction * r_d)
    r_h2 = big_r * big_r - z * z
    if r_h2 <= 0.0:
        return None
    dist = max(math.hypot(d_x, d_y), 1e-9)
    p_x, p_y = d_x / dist, d_y / dist
    capped = False
    if gains.brake_mps2 > 0.0:
        a, tau = gains.brake_mps2, gains.brake_lag_s
        room = max(dist - math.sqrt(r_h2), 0.0)
        excess = -(u_x * p_x + u_y * p_y) - a * (math.sqrt(tau * tau + 2.0 * room / a) - tau)
        capped = excess > 0.0 and room > 0.0
    if capped:
        u_x, u_y = u_x + excess * p_x, u_y + excess * p_y
    by_command = _enters_scalar(d_x, d_y, u_x, u_y, goal_dist, r_h2, gains.lookahead_s)
    if not (by_command or _enters_scalar(d_x, d_y, a_x, a_y, goal_dist, r_h2, gains.imminent_s)):
        return (u_x, u_y) if capped else None
    sin_b = math.sqrt(r_h2) / dist
    cross = p_x * u_y - p_y * u_x
    if not (by_command or abs(cross) > SIDEWAYS_FRACTION * math.hypot(u_x, u_y)):
        cross = p_x * a_y - p_y * a_x
    side = 1.0 if cross >= 0.0 else -1.0
    if p_x < 0.0 and abs(p_y) > ASTERN_MIN_SIN:
        side = 1.0 if p_y > 0.0 else -1.0
    if sin_b >= 1.0:
        step = max(-(a_x * p_x + a_y * p_y), 0.0)
        radial = u_x * p_x + u_y * p_y
        out = max(radial, math.hypot(u_x, u_y)) - radial
        cross_a = p_x * a_y - p_y * a_x
        if abs(cross_a) > 1e-6 * math.hypot(a_x, a_y):
            side_a = 1.0 if cross_a > 0.0 else -1.0
        else:
            side_a = 1.0 if p_y >= 0.0 else -1.0
        return u_x + out * p_x - step * side_a * p_y, u_y + out * p_y + step * side_a * p_x
    if not by_command:
        c, s = _turn_to_clear_scalar(d_x, d_y, f_x, f_y, a_x, a_y, r_h2, gains.lookahead_s, side)
        speed_c = math.hypot(u_x + f_x, u_y + f_y)
        return speed_c * c - f_x, speed_c * s - f_y
    n_x, n_y = -side * p_y, side * p_x
    cos_b = math.sqrt(1.0 - sin_b * sin_b)
    t_x, t_y = -p_x * cos_b + n_x * sin_b, -p_y * cos_b + n_y * sin_b
    along = max(u_x * t_x + u_y * t_y, 0.0)
    return along * t_x, along * t_y


class Neighbours(NamedTuple):
    """The other aircraft a follower's sensor sees besides the one it follows, (M, N) arrays: each
    one's relative state with the follower as if it were the leader (``r``; ``eta_l`` the follower's
    azimuth from it, ``eta_f`` its azimuth from the follower, ``xi_f``; rad) and its broadcast
    airspeed (m/s) and roll (rad). ``seen`` is False where the sensor does not see it."""

    r: np.ndarray
    eta_l: np.ndarray
    eta_f: np.ndarray
    xi_f: np.ndarray
    airspeed: np.ndarray
    phi: np.ndarray
    seen: np.ndarray


NEIGHBOUR_R_D_M = math.inf
"""A neighbour is no set-point: its keep-out radius is ``separation_m`` itself (``separation_fraction * r_d`` is
a cap that keeps a follower's own slot outside the sphere of the aircraft it follows)."""


def avoid_neighbours(v_x, v_y, chi_f, airspeed_f, goal_dist, nb: Neighbours, gains: GuidanceGains):
    """The commanded velocity ``(v_x, v_y)`` (m/s, in the followed aircraft's course axes; ``chi_f``
    the follower's course in them) kept out of every seen neighbour's keep-out sphere by
    :func:`avoid_leader` in that neighbour's own axes, the farthest first and the nearest last (the
    nearest has the last word); and where it changed (a mask). ``goal_dist``: the distance to the
    follower's set-point (m). Unchanged, bit for bit, away from a conflict."""
    order = np.argsort(-np.where(nb.seen, nb.r, -np.inf), axis=0, kind="stable")  # farthest seen first
    nb = Neighbours(*(np.take_along_axis(np.broadcast_to(a, nb.r.shape), order, axis=0) for a in nb))
    changed = np.zeros(np.shape(v_x), dtype=bool)
    for j in range(nb.r.shape[0]):
        r = np.where(nb.seen[j], nb.r[j], 1e6)  # (an unseen neighbour: far away, and its result unused)
        h = r * np.cos(nb.xi_f[j])
        d_x, d_y = h * np.cos(nb.eta_l[j]), h * np.sin(nb.eta_l[j])
        chi_j = nb.eta_l[j] - nb.eta_f[j] + np.pi  # the follower's course in the neighbour's axes
        c, s = np.cos(chi_j - chi_f), np.sin(chi_j - chi_f)  # the followed aircraft's axes -> the neighbour's
        w_x, w_y = c * v_x - s * v_y, s * v_x + c * v_y
        omega = G_MPS2 * np.tan(nb.phi[j]) / np.maximum(nb.airspeed[j], 1.0)
        f_x, f_y = nb.airspeed[j] - omega * d_y, omega * d_x
        u_x, u_y, conflict = avoid_leader(d_x, d_y, r * np.sin(nb.xi_f[j]), w_x - f_x, w_y - f_y,
                                          airspeed_f * np.cos(chi_j) - f_x, airspeed_f * np.sin(chi_j) - f_y,
                                          goal_dist, NEIGHBOUR_R_D_M, gains, f_x, f_y)
        conflict = conflict & nb.seen[j]
        w_x, w_y = u_x + f_x, u_y + f_y
        v_x, v_y = np.where(conflict, c * w_x + s * w_y, v_x), np.where(conflict, -s * w_x + c * w_y, v_y)
        changed |= conflict
    return v_x, v_y, changed


def velocity_bias_flown(bias_along, bias_cross, gains: GuidanceGains):
    """The part of the EKF's velocity bias (leader's axes, m/s) a controller takes into account:
    bounded to ``velocity_bias_max_mps`` and weighted ``max(0, 1 - (floor / |b|)^2)``
    (``velocity_bias_floor_mps``); a non-finite bias counts as none. Arrays or floats; returns
    (along, across)."""
    finite = np.isfinite(bias_along) & np.isfinite(bias_cross)
    bias_along, bias_cross = np.where(finite, bias_along, 0.0), np.where(finite, bias_cross, 0.0)
    b_norm = np.maximum(np.hypot(bias_along, bias_cross), 1e-9)
    b_sat = np.minimum(1.0, gains.velocity_bias_max_mps / b_norm) * np.maximum(
        0.0, 1.0 - (gains.velocity_bias_floor_mps / b_norm) ** 2)
    return b_sat * bias_along, b_sat * bias_cross


def guidance_commands(r, eta_l, eta_f, xi_f, airspeed_l, airspeed_f, phi_l, r_d, eta_l_d, xi_f_d,
                      gains: GuidanceGains, airspeed_error_l=0.0, airspeed_target_age_l=0.0, turn_rate_l=math.nan,
                      bias_along=0.0, bias_cross=0.0, neighbours: Neighbours | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Airspeed (m/s) and roll (rad) commands, arrays broadcast to a common shape (N,);
    ``airspeed_error_l``: the leader's broadcast airspeed error (target - airspeed, m/s);
    ``airspeed_target_age_l``: the time since that target last changed (s; fades the feed-forward);
    ``turn_rate_l``: the leader's turn rate about its velocity (rad/s; NaN where not known);
    ``bias_along``, ``bias_cross``: the follower's velocity beyond its airspeed along its heading,
    in the leader's axes (m/s; the EKF's bias estimate): the follower moves by it whatever it is
    commanded, so the command leaves it out;
    ``neighbours``: the other aircraft the follower's sensor sees, each kept clear as the leader is
    (:func:`avoid_neighbours`; None: only the leader)."""
    h = r * np.cos(xi_f)
    h_d = r_d * np.cos(xi_f_d)
    d_x, d_y = h * np.cos(eta_l), h * np.sin(eta_l)
    s_x, s_y = h_d * np.cos(eta_l_d), h_d * np.sin(eta_l_d)
    omega_l = np.where(np.isfinite(turn_rate_l), turn_rate_l, G_MPS2 * np.tan(phi_l) / airspeed_l)
    v_x, v_y = airspeed_l - omega_l * s_y, omega_l * s_x
    c_x, c_y = gains.k_position_per_s * (d_x - s_x), gains.k_position_per_s * (d_y - s_y)
    norm = np.maximum(np.hypot(c_x, c_y), 1e-9)
    sat = np.minimum(1.0, gains.v_correction_max_mps / norm)
    v_x, v_y = v_x - sat * c_x, v_y - sat * c_y
    b_x, b_y = velocity_bias_flown(bias_along, bias_cross, gains)
    if gains.separation_m > 0:
        # the commanded velocity relative to the leader's rotating frame, kept out of the keep-out sphere
        f_x, f_y = airspeed_l - omega_l * d_y, omega_l * d_x
        goal = np.hypot(d_x - s_x, d_y - s_y)
        chi_f = eta_l - eta_f + np.pi  # the follower's heading-derived course in these axes (climb neglected)
        u_x, u_y, conflict = avoid_leader(d_x, d_y, r * np.sin(xi_f), v_x - f_x, v_y - f_y,
                                          airspeed_f * np.cos(chi_f) + b_x - f_x,
                                          airspeed_f * np.sin(chi_f) + b_y - f_y, goal, r_d, gains, f_x, f_y)
        v_x, v_y = np.where(conflict, u_x + f_x, v_x), np.where(conflict, u_y + f_y, v_y)
        if neighbours is not None:
            v_x, v_y, _ = avoid_neighbours(v_x, v_y, chi_f, airspeed_f, goal, neighbours, gains)
    v_x, v_y = v_x - b_x, v_y - b_y  # what the airspeed along the heading has to add to the bias
    airspeed_cmd = np.hypot(v_x, v_y)
    gap = airspeed_cmd - airspeed_f
    airspeed_cmd = airspeed_cmd + (gains.airspeed_lead - 1.0) * np.sign(gap) * np.maximum(
        np.abs(gap) - gains.airspeed_lead_deadband_mps, 0.0)
    airspeed_cmd = airspeed_cmd + gains.leader_airspeed_feedforward * airspeed_error_l * fade_factor(
        airspeed_target_age_l, gains.leader_airspeed_feedforward_fade_s)
    chi_c = np.arctan2(v_y, v_x)
    chi_f = eta_l - eta_f + np.pi
    omega_c = omega_l + gains.k_course_per_s * wrap_pi(chi_c - chi_f)
    roll_cmd = np.arctan(airspeed_f * omega_c / G_MPS2)
    return airspeed_cmd, roll_cmd


def guidance_action_scalar(r: float, eta_l: float, eta_f: float, xi_f: float, airspeed_l: float, airspeed_f: float,
                           phi_l: float, r_d: float, eta_l_d: float, xi_f_d: float, gains: GuidanceGains,
                           airspeed_range: tuple[float, float], roll_max_rad: float,
                           airspeed_error_l: float = 0.0, airspeed_target_age_l: float = 0.0,
                           turn_rate_l: float = math.nan, bias_along: float = 0.0,
                           bias_cross: float = 0.0) -> tuple[float, float]:
    """:func:`guidance_commands` + :func:`normalise_action` for one world, in ``math`` (no numpy).

    The companion computer's fast path (~10x faster than the array version on one world); equal
    to it to rounding (tests/test_residual.py)."""
    h, h_d = r * math.cos(xi_f), r_d * math.cos(xi_f_d)
    s_x, s_y = h_d * math.cos(eta_l_d), h_d * math.sin(eta_l_d)
    d_x, d_y = h * math.cos(eta_l), h * math.sin(eta_l)
    if math.isfinite(turn_rate_l):
        omega_l = turn_rate_l
    else:
        omega_l = G_MPS2 * math.tan(phi_l) / airspeed_l
    c_x = gains.k_position_per_s * (d_x - s_x)
    c_y = gains.k_position_per_s * (d_y - s_y)
    sat = min(1.0, gains.v_correction_max_mps / max(math.hypot(c_x, c_y), 1e-9))
    v_x, v_y = airspeed_l - omega_l * s_y - sat * c_x, omega_l * s_x - sat * c_y
    b_norm = max(math.hypot(bias_along, bias_cross), 1e-9)
    b_sat = min(1.0, gains.velocity_bias_max_mps / b_norm) * max(
        0.0, 1.0 - (gains.velocity_bias_floor_mps / b_norm) ** 2)
    b_x, b_y = b_sat * bias_along, b_sat * bias_cross
    if gains.separation_m > 0:
        f_x, f_y = airspeed_l - omega_l * d_y, omega_l * d_x
        chi_f = eta_l - eta_f + math.pi
        turned = _avoid_scalar(d_x, d_y, r * math.sin(xi_f), v_x - f_x, v_y - f_y,
                               airspeed_f * math.cos(chi_f) + b_x - f_x, airspeed_f * math.sin(chi_f) + b_y - f_y,
                               math.hypot(d_x - s_x, d_y - s_y), r_d, gains, f_x, f_y)
        if turned is not None:
            v_x, v_y = turned[0] + f_x, turned[1] + f_y
    v_x, v_y = v_x - b_x, v_y - b_y
    chi_err = math.atan2(v_y, v_x) - (eta_l - eta_f + math.pi)
    chi_err = math.pi - (math.pi - chi_err) % (2 * math.pi)  # wrap to (-pi, pi], as relative.wrap_pi
    roll_cmd = math.atan(airspeed_f * (omega_l + gains.k_course_per_s * chi_err) / G_MPS2)
    lo, hi = airspeed_range
    airspeed_cmd = math.hypot(v_x, v_y)
    gap = airspeed_cmd - airspeed_f
    beyond = abs(gap) - gains.airspeed_lead_deadband_mps
    if beyond > 0.0:
        airspeed_cmd += (gains.airspeed_lead - 1.0) * (beyond if gap > 0.0 else -beyond)
    airspeed_cmd += gains.leader_airspeed_feedforward * airspeed_error_l * fade_factor(
        airspeed_target_age_l, gains.leader_airspeed_feedforward_fade_s)
    a_v = 2.0 * (airspeed_cmd - lo) / (hi - lo) - 1.0
    return min(max(a_v, -1.0), 1.0), min(max(roll_cmd / roll_max_rad, -1.0), 1.0)


def normalise_action(airspeed_cmd, roll_cmd, airspeed_range: tuple[float, float], roll_max_rad: float) -> np.ndarray:
    """Physical commands -> actions in [-1, 1] (N, 2), the env's scaling inverted."""
    lo, hi = airspeed_range
    a_airspeed = 2.0 * (airspeed_cmd - lo) / (hi - lo) - 1.0
    a_roll = roll_cmd / roll_max_rad
    return np.clip(np.stack([a_airspeed, a_roll], axis=-1), -1.0, 1.0)


def guidance_action(o, airspeed_range: tuple[float, float], roll_max_rad: float,
                    gains: GuidanceGains, neighbours: Neighbours | None = None) -> np.ndarray:
    """The law on :class:`~formation_bridge.control.observations.ObsInputs` -> actions in [-1, 1] (N, 2)."""
    airspeed_cmd, roll_cmd = guidance_commands(o.r, o.eta_l, o.eta_f, o.xi_f, o.airspeed_l, o.airspeed_f, o.phi_l,
                                               o.r_d, o.eta_l_d, o.xi_f_d, gains, o.airspeed_error_l,
                                               o.airspeed_target_age_l, o.turn_rate_l, o.bias_along, o.bias_cross,
                                               neighbours)
    return normalise_action(airspeed_cmd, roll_cmd, airspeed_range, roll_max_rad)


def compose_residual(base: np.ndarray, residual: np.ndarray, scale) -> np.ndarray:
    """Applied action of a residual policy: ``clip(base + scale * clip(residual, -1, 1), -1, 1)``."""
    return np.clip(base + np.asarray(scale, dtype=float) * np.clip(residual, -1.0, 1.0), -1.0, 1.0)
