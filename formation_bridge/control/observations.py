"""Observation features: what the policy sees, by name, with units and normalisation.

A policy's observation is a tuple of feature names (recorded in its manifest). Each feature
is a pure function of :class:`ObsInputs` — quantities the follower has without GPS: the
measured (or estimated) relative state, its own autopilot telemetry, the leader's broadcast,
the formation set-point and its previous action. The paper's five features are raw values
(``rho`` 1/m, angles in rad, airspeeds m/s); the others are scaled to O(1).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from formation_bridge.physics.relative import wrap_pi


class ObsInputs(NamedTuple):
    """Per-world inputs (N,) of the observation; angles in rad."""

    r: np.ndarray
    eta_l: np.ndarray
    eta_f: np.ndarray
    xi_f: np.ndarray
    airspeed_l: np.ndarray
    airspeed_f: np.ndarray
    phi_l: np.ndarray
    phi_f: np.ndarray
    climb_l: np.ndarray
    climb_f: np.ndarray
    r_d: np.ndarray
    eta_l_d: np.ndarray
    xi_f_d: np.ndarray
    prev_action: np.ndarray
    """(N, A) previous action in [-1, 1]."""
    airspeed_error_l: np.ndarray | float = 0.0
    """Leader's airspeed error, its target minus its airspeed (broadcast: NAV_CONTROLLER_OUTPUT), m/s;
    0 where the leader does not send it."""
    airspeed_target_age_l: np.ndarray | float = 0.0
    """Time since that target last changed (by more than ``guidance.LEADER_TARGET_STEP_MPS``), s: what
    fades the law's feed-forward of ``airspeed_error_l``; 0 where unknown."""
    turn_rate_l: np.ndarray | float = math.nan
    """The leader's turn rate about its airspeed vector from its broadcast roll, pitch, climb and
    airspeed (:func:`~formation_bridge.physics.relative.turn_rate_about_velocity`), rad/s; NaN where unknown
    (the law then takes ``g tan(phi_l) / V_l``)."""
    bias_along: np.ndarray | float = 0.0
    """The follower's velocity beyond its airspeed along its heading, along the leader's track, m/s:
    the EKF's bias estimate (``EstimatedRelative.bias_along``); 0 where nothing estimates it."""
    bias_cross: np.ndarray | float = 0.0
    """The same to the right of the leader's track, m/s."""
    intent_t_next_s: np.ndarray | float = math.nan
    """The leader's intent (its broadcast upcoming manoeuvre): the time from that broadcast to the start
    of its next programme segment, s; NaN where the leader broadcasts none. The next four fields are
    the rest of the same broadcast."""
    intent_roll_rad: np.ndarray | float = math.nan
    """The next segment's commanded bank, rad (+ right)."""
    intent_airspeed_mps: np.ndarray | float = math.nan
    """The next segment's airspeed, m/s."""
    intent_climb_mps: np.ndarray | float = math.nan
    """The next segment's climb rate, m/s (+ up)."""
    intent_age_s: np.ndarray | float = math.nan
    """How old that broadcast is now, s: the segment starts ``intent_t_next_s - intent_age_s`` from now.
    A controller treats an intent older than its bound as absent (:func:`intent_in_force`)."""


def intent_in_force(o: ObsInputs, max_age_s: float) -> np.ndarray:
    """Per world, whether the leader's intent is there, finite and at most ``max_age_s`` old (the
    staleness rule: an older one is treated as absent, and the leader is predicted from its state)."""
    values = np.stack(np.broadcast_arrays(o.intent_t_next_s, o.intent_roll_rad, o.intent_airspeed_mps,
                                          o.intent_climb_mps, o.intent_age_s))
    with np.errstate(invalid="ignore"):
        return np.isfinite(values).all(axis=0) & (values[4] >= 0.0) & (values[4] <= max_age_s)


def _intent_in_force_one(o: ObsInputs) -> bool | None:
    """:func:`intent_in_force` for an intent held as floats (the bridge's tick; None: arrays), in plain
    Python: the intent features cost ~1 us a tick instead of ~70 us through numpy."""
    values = (o.intent_t_next_s, o.intent_roll_rad, o.intent_airspeed_mps, o.intent_climb_mps, o.intent_age_s)
    if not all(isinstance(v, float) for v in values):
        return None
    return all(math.isfinite(v) for v in values) and 0.0 <= values[4] <= INTENT_MAX_AGE_S


def _intent_change(o: ObsInputs, next_value, now_value, scale: float):
    """(the leader's next segment's value - its value now) / scale, clipped to +-4, where its intent is
    in force, else 0 (no intent reads as no change coming): finite for finite leader telemetry."""
    on = _intent_in_force_one(o)
    if on is False:
        return 0.0
    if on and isinstance(now_value, float):
        return min(max((next_value - now_value) / scale, -4.0), 4.0)
    on = intent_in_force(o, INTENT_MAX_AGE_S)
    with np.errstate(invalid="ignore"):
        return np.where(on, np.clip((np.asarray(next_value, dtype=float) - now_value) / scale, -4.0, 4.0), 0.0)


def _intent_soon(o: ObsInputs):
    """1 - (time to the leader's next segment) / INTENT_HORIZON_S, in [0, 1]; 0 without an intent in force."""
    on = _intent_in_force_one(o)
    if on is not None:
        return min(max(1.0 - (o.intent_t_next_s - o.intent_age_s) / INTENT_HORIZON_S, 0.0), 1.0) if on else 0.0
    on = intent_in_force(o, INTENT_MAX_AGE_S)
    with np.errstate(invalid="ignore"):
        t_switch = np.asarray(o.intent_t_next_s, dtype=float) - o.intent_age_s
        return np.where(on, np.clip(1.0 - t_switch / INTENT_HORIZON_S, 0.0, 1.0), 0.0)


class Feature(NamedTuple):
    unit: str
    description: str
    fn: Callable[[ObsInputs], np.ndarray]
    width: int = 1


RANGE_SCALE_M = 50.0
FINE_SCALE_M = 5.0
AIRSPEED_CENTRE_MPS = 22.0
AIRSPEED_SCALE_MPS = 6.0
ROLL_SCALE_RAD = np.pi / 4
CLIMB_SCALE_MPS = 4.0
RATE_SCALE_MPS = 5.0
INTENT_HORIZON_S = 10.0
"""How far ahead the intent features see the leader's next manoeuvre (``intent_soon``)."""
INTENT_MAX_AGE_S = 2.0
"""An intent broadcast older than this is absent for the intent features (four missed at 2 Hz)."""
G_MPS2 = 9.80665

def _clip4(x):
    """``np.clip(x, -4, 4)``; on a float (one world, the bridge's tick) in plain Python, ~20x faster
    and the same value (NaN stays NaN)."""
    if isinstance(x, float):
        return min(max(x, -4.0), 4.0)
    return np.clip(x, -4.0, 4.0)


FEATURES: dict[str, Feature] = {
    # The paper's observation (raw values).
    "rho": Feature("1/m", "inverse range 1/r", lambda o: 1.0 / o.r),
    "eta_l": Feature("rad", "azimuth of the follower from the leader, [0, 2 pi)", lambda o: o.eta_l),
    "eta_f": Feature("rad", "azimuth of the leader from the follower, [0, 2 pi)", lambda o: o.eta_f),
    "V_l": Feature("m/s", "leader airspeed (broadcast)", lambda o: o.airspeed_l),
    "V_f": Feature("m/s", "follower airspeed (own)", lambda o: o.airspeed_f),
    "V_err_l": Feature("m/s", "leader airspeed error: its target minus its airspeed (broadcast)",
                       lambda o: o.airspeed_error_l),
    "omega_l": Feature("rad/s", "leader turn rate about its velocity, from its broadcast roll, pitch and climb "
                       "(raw, NaN where unknown: a law input, not a learning feature)", lambda o: o.turn_rate_l),
    "V_target_age_l": Feature("s", "time since the leader's airspeed target last changed (raw and unbounded: "
                              "what the law's feed-forward fades with, not a learning feature)",
                              lambda o: o.airspeed_target_age_l),
    "b_along": Feature("m/s", "the EKF's velocity bias along the leader's track (raw, 0 without the EKF: a law "
                       "input)", lambda o: o.bias_along),
    "b_cross": Feature("m/s", "the EKF's velocity bias to the right of the leader's track (raw, 0 without the "
                       "EKF: a law input)", lambda o: o.bias_cross),
    # Normalised features.
    "e_r": Feature(f"{RANGE_SCALE_M} m", "range error (r - r_d) / 50 m, clipped to +-4",
                   lambda o: _clip4((o.r - o.r_d) / RANGE_SCALE_M)),
    "sin_e_eta": Feature("1", "sin(eta_l - eta_l_d)", lambda o: np.sin(o.eta_l - o.eta_l_d)),
    "cos_e_eta": Feature("1", "cos(eta_l - eta_l_d)", lambda o: np.cos(o.eta_l - o.eta_l_d)),
    "sin_eta_f": Feature("1", "sin(eta_f)", lambda o: np.sin(o.eta_f)),
    "cos_eta_f": Feature("1", "cos(eta_f)", lambda o: np.cos(o.eta_f)),
    "e_xi": Feature("rad", "elevation error xi_f - xi_f_d", lambda o: o.xi_f - o.xi_f_d),
    "xi_f": Feature("rad", "elevation of the leader from the follower", lambda o: o.xi_f),
    "e_along_m": Feature(f"{RANGE_SCALE_M} m", "set-point error along the leader's course, /50 m, clipped",
                         lambda o: _clip4(_offset(o)[0] / RANGE_SCALE_M)),
    "e_cross_m": Feature(f"{RANGE_SCALE_M} m", "set-point error across the leader's course (+ right), /50 m",
                         lambda o: _clip4(_offset(o)[1] / RANGE_SCALE_M)),
    "e_along_5m": Feature(f"{FINE_SCALE_M} m", "set-point error along the leader's course, /5 m, clipped to +-4",
                          lambda o: _clip4(_offset(o)[0] / FINE_SCALE_M)),
    "e_cross_5m": Feature(f"{FINE_SCALE_M} m", "set-point error across the leader's course, /5 m, clipped to +-4",
                          lambda o: _clip4(_offset(o)[1] / FINE_SCALE_M)),
    "sin_dchi": Feature("1", "sin of the follower's course relative to the leader's, eta_l - eta_f + pi",
                        lambda o: np.sin(o.eta_l - o.eta_f + np.pi)),
    "cos_dchi": Feature("1", "cos of the follower's course relative to the leader's",
                        lambda o: np.cos(o.eta_l - o.eta_f + np.pi)),
    "sp_fwd_m": Feature(f"{RANGE_SCALE_M} m", "set-point ahead of the follower's nose (+) or behind, /50 m, clipped",
                        lambda o: _clip4(_setpoint_in_follower_axes(o)[0] / RANGE_SCALE_M)),
    "sp_right_m": Feature(f"{RANGE_SCALE_M} m", "set-point right (+) or left of the follower's track, /50 m, clipped",
                          lambda o: _clip4(_setpoint_in_follower_axes(o)[1] / RANGE_SCALE_M)),
    "e_along_rate": Feature(f"{RATE_SCALE_MPS} m/s",
                            "rate of the set-point error along the leader's course, in its turning frame, "
                            "/5 m/s, clipped to +-4", lambda o: _clip4(_offset_rate(o)[0] / RATE_SCALE_MPS)),
    "e_cross_rate": Feature(f"{RATE_SCALE_MPS} m/s",
                            "rate of the set-point error across the leader's course (+ right), "
                            "/5 m/s, clipped to +-4", lambda o: _clip4(_offset_rate(o)[1] / RATE_SCALE_MPS)),
    "dV": Feature(f"{AIRSPEED_SCALE_MPS} m/s", "(V_l - V_f) / 6 m/s",
                  lambda o: (o.airspeed_l - o.airspeed_f) / AIRSPEED_SCALE_MPS),
    "V_f_n": Feature(f"{AIRSPEED_SCALE_MPS} m/s", "(V_f - 22) / 6 m/s",
                     lambda o: (o.airspeed_f - AIRSPEED_CENTRE_MPS) / AIRSPEED_SCALE_MPS),
    "V_l_n": Feature(f"{AIRSPEED_SCALE_MPS} m/s", "(V_l - 22) / 6 m/s",
                     lambda o: (o.airspeed_l - AIRSPEED_CENTRE_MPS) / AIRSPEED_SCALE_MPS),
    "phi_l": Feature("pi/4 rad", "leader roll (broadcast) / 45 deg", lambda o: o.phi_l / ROLL_SCALE_RAD),
    "phi_f": Feature("pi/4 rad", "follower roll (own) / 45 deg", lambda o: o.phi_f / ROLL_SCALE_RAD),
    "climb_l": Feature(f"{CLIMB_SCALE_MPS} m/s", "leader climb rate (broadcast) / 4 m/s",
                       lambda o: o.climb_l / CLIMB_SCALE_MPS),
    "climb_f": Feature(f"{CLIMB_SCALE_MPS} m/s", "follower climb rate / 4 m/s", lambda o: o.climb_f / CLIMB_SCALE_MPS),
    # The leader's intent (its broadcast next manoeuvre), 0 where none is in force.
    "intent_soon": Feature("10 s", "how near the leader's next segment is: 1 - its start time from now / 10 s, "
                           "in [0, 1]; 0 without intent", _intent_soon),
    "intent_droll": Feature("pi/4 rad", "the leader's next roll minus its roll now, / 45 deg; 0 without intent",
                            lambda o: _intent_change(o, o.intent_roll_rad, o.phi_l, ROLL_SCALE_RAD)),
    "intent_dV": Feature(f"{AIRSPEED_SCALE_MPS} m/s", "the leader's next airspeed minus its airspeed now, / 6 m/s; "
                         "0 without intent",
                         lambda o: _intent_change(o, o.intent_airspeed_mps, o.airspeed_l, AIRSPEED_SCALE_MPS)),
    "intent_dclimb": Feature(f"{CLIMB_SCALE_MPS} m/s", "the leader's next climb minus its climb now, / 4 m/s; "
                             "0 without intent",
                             lambda o: _intent_change(o, o.intent_climb_mps, o.climb_l, CLIMB_SCALE_MPS)),
}

PAPER_FEATURES = ("rho", "eta_l", "eta_f", "V_l", "V_f")


def _offset(o: ObsInputs) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal set-point error in the leader's course frame: (along, across), m.

    Position of the follower relative to the leader minus the desired one, from (r, eta_l)
    and (r_d, eta_l_d) projected on the horizontal plane.
    """
    cos, sin = (math.cos, math.sin) if isinstance(o.r, float) else (np.cos, np.sin)  # one world: floats
    h = o.r * cos(o.xi_f)
    h_d = o.r_d * cos(o.xi_f_d)
    return h * cos(o.eta_l) - h_d * cos(o.eta_l_d), h * sin(o.eta_l) - h_d * sin(o.eta_l_d)


def _offset_rate(o: ObsInputs) -> tuple[np.ndarray, np.ndarray]:
    """Rate of :func:`_offset` in the leader's course frame, which turns with the leader: (along, across), m/s.

    The set-point is fixed in that frame, so the error's rate is the follower's position rate
    there: ``dp/dt = dv - omega x p`` with ``dv`` the horizontal air-relative velocity difference
    (uniform wind cancels), ``p = (h cos eta_l, h sin eta_l)`` and ``omega`` the leader's course
    rate about Down (``turn_rate_l``; ``g tan(phi_l) / V_l`` where unknown):
    ``(dv_along + omega p_cross, dv_cross - omega p_along)``.
    """
    one = isinstance(o.r, float)  # one world (the bridge's tick): plain floats
    cos, sin, sqrt, tan = (math.cos, math.sin, math.sqrt, math.tan) if one else (np.cos, np.sin, np.sqrt, np.tan)
    omega = o.turn_rate_l
    if one:
        omega = omega if math.isfinite(omega) else G_MPS2 * tan(o.phi_l) / max(o.airspeed_l, 1.0)
    else:
        fallback = G_MPS2 * tan(o.phi_l) / np.maximum(o.airspeed_l, 1.0)
        omega = np.where(np.isfinite(omega), omega, fallback)

    def horizontal(v, climb):
        return sqrt(max(v * v - climb * climb, 0.0)) if one else sqrt(np.maximum(v * v - climb * climb, 0.0))

    dchi = o.eta_l - o.eta_f + math.pi
    v_f, v_l = horizontal(o.airspeed_f, o.climb_f), horizontal(o.airspeed_l, o.climb_l)
    h = o.r * cos(o.xi_f)
    p_along, p_cross = h * cos(o.eta_l), h * sin(o.eta_l)
    return v_f * cos(dchi) - v_l + omega * p_cross, v_f * sin(dchi) - omega * p_along


def _setpoint_in_follower_axes(o: ObsInputs) -> tuple[np.ndarray, np.ndarray]:
    """Vector follower -> set-point in the follower's horizontal course axes (forward, right), m.

    The set-point error e (follower minus set-point, leader course axes) rotated by the
    follower's relative course dchi = eta_l - eta_f + pi and negated.
    """
    along, cross = _offset(o)
    dchi = o.eta_l - o.eta_f + np.pi
    c, s = np.cos(dchi), np.sin(dchi)
    return -(c * along + s * cross), -(-s * along + c * cross)


def check_features(names: tuple[str, ...]) -> None:
    unknown = [n for n in names if n not in FEATURES and n != "prev_action"]
    if unknown:
        raise KeyError(f"unknown observation features {unknown} (known: {', '.join(FEATURES)}, prev_action)")


def observe(names: tuple[str, ...], o: ObsInputs) -> np.ndarray:
    """Stack the named features into a (N, F) float32 observation."""
    cols = []
    for name in names:
        if name == "prev_action":
            cols.extend(o.prev_action.T)
        else:
            cols.append(np.broadcast_to(FEATURES[name].fn(o), o.r.shape))
    return np.stack(cols, axis=-1).astype(np.float32)


def observe_one(names: tuple[str, ...], o: ObsInputs) -> np.ndarray:
    """:func:`observe` for one world whose inputs are floats (the bridge's tick): (1, F) float32.
    The same feature functions on scalars, without building one-element arrays (several times
    faster on one world); equal to :func:`observe`'s row to float32 rounding (tests/test_residual.py)."""
    values: list[float] = []
    for name in names:
        if name == "prev_action":
            values.extend(np.asarray(o.prev_action, dtype=float).reshape(-1).tolist())
        else:
            values.append(float(FEATURES[name].fn(o)))
    return np.array([values], dtype=np.float32)


def observation_size(names: tuple[str, ...], action_size: int) -> int:
    return sum(action_size if n == "prev_action" else FEATURES[n].width for n in names)


def azimuth_error(eta_l: np.ndarray, eta_l_d: np.ndarray) -> np.ndarray:
    """e_eta = wrap(eta_l - eta_l_d) in (-pi, pi] (SPEC metrics)."""
    return wrap_pi(eta_l - eta_l_d)


def formation_altitude_setpoint(altitude_f, r, xi_f, r_d, xi_f_d, climb_l, altitude_gain_per_s):
    """Altitude setpoint (m) that realises the elevation set-point xi_f_d, for 2D policies.

    The leader is ``r sin(xi_f)`` above the follower and should be ``r_d sin(xi_f_d)`` above
    it, so the follower climbs by the difference. The leader's broadcast climb rate is fed
    forward through the altitude-hold gain (climb = gain * (h_cmd - h)), so a climbing
    leader is tracked without the steady lag climb_l / gain a pure set-point would leave.
    """
    return altitude_f + r * np.sin(xi_f) - r_d * np.sin(xi_f_d) + climb_l / altitude_gain_per_s
