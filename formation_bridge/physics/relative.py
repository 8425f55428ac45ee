r"""Relative geometry of a leader-follower pair: the paper's symbols, made exact.

Frames and symbols (defined here once; every other module uses these names)
---------------------------------------------------------------------------
Shared frame
    Local North-East-Down (NED), metres, flat Earth. ``p_leader``, ``p_follower``: positions.
Air-relative velocity
    ``v = V * (cos(gamma) cos(chi), cos(gamma) sin(chi), -sin(gamma))`` in NED, where
    ``V`` (``V_a``, m/s) is the airspeed, ``gamma`` (rad) the air-relative flight-path angle
    (positive climbing) and ``chi`` (rad) the air-relative course: the direction of the
    horizontal airspeed vector, clockwise from North. In still air ``chi`` is the course; with
    no sideslip it is the heading ``psi``. The paper calls it "course angle psi".
Line of sight (LOS)
    ``d = p_follower - p_leader``; ``r = |d|`` (m); ``rho = 1 / r`` (1/m).
``eta_l`` in [0, 2 pi)
    Azimuth of the follower seen from the leader: the angle from the leader's horizontal
    airspeed direction ``chi_l`` to the horizontal projection of ``d``, positive right-handed
    about Down (clockwise from above). ``pi``: follower directly behind; ``pi/2``: to the
    right; ``3 pi/2``: to the left.
``eta_f`` in [0, 2 pi)
    The same for the leader seen from the follower (LOS ``-d`` against ``chi_f``).
``xi_l`` in [-pi/2, pi/2]
    Elevation of ``d`` above the horizontal plane: positive = follower above the leader.
``xi_f = -xi_l``
    Positive = leader above the follower.

Relative dynamics (paper eq. 1-2, derived here; see docs/relative_dynamics.md)
--------------------------------------------------------------------------------
In a uniform wind ``d' = v_f - v_l`` depends only on the two air-relative velocities. With
``c = cos``, ``s = sin`` and ``chi_dot`` the rate of the air-relative course::

    r_dot     = -V_l (c g_l c eta_l c xi_l + s g_l s xi_l) - V_f (c g_f c eta_f c xi_f + s g_f s xi_f)   (1a)
    rho_dot   = -rho^2 r_dot                                                                           (2a)
    beta_dot  = (V_f c g_f s eta_f + V_l c g_l s eta_l) / (r c xi)      (LOS bearing rate)
    eta_l_dot = beta_dot - chi_dot_l                                     (2c; typeset 1c has chi_l)
    eta_f_dot = beta_dot - chi_dot_f                                     (2b; typeset 1b has chi_f)
    xi_f_dot  = V_f/r (c g_f c eta_f s xi_f - s g_f c xi_f) + V_l/r (s g_l c xi_l - c g_l c eta_l s xi_l)  (1d)
    xi_l_dot  = -xi_f_dot

where ``g`` is gamma and ``c xi_l = c xi_f``. For a coordinated turn at bank ``phi``,
``chi_dot = g tan(phi) / V`` (see :func:`turn_rate`).

All functions are pure numpy, broadcast over leading dimensions, and take radians.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from formation_bridge.physics.airframe import G_MPS2

TWO_PI = 2.0 * np.pi


class RelativeState(NamedTuple):
    """Relative state of the pair; every field has the batch shape of the inputs."""

    r: np.ndarray
    """Range |p_f - p_l|, m."""
    rho: np.ndarray
    """Inverse range 1/r, 1/m."""
    eta_l: np.ndarray
    """Azimuth of the follower from the leader, rad in [0, 2 pi)."""
    eta_f: np.ndarray
    """Azimuth of the leader from the follower, rad in [0, 2 pi)."""
    xi_l: np.ndarray
    """Elevation of the follower above the leader's horizontal plane, rad in [-pi/2, pi/2]."""
    xi_f: np.ndarray
    """Elevation of the leader above the follower's horizontal plane (= -xi_l), rad."""


class RelativeRates(NamedTuple):
    """Time derivatives of the relative state (per second)."""

    r_dot: np.ndarray
    rho_dot: np.ndarray
    eta_l_dot: np.ndarray
    eta_f_dot: np.ndarray
    xi_l_dot: np.ndarray
    xi_f_dot: np.ndarray


def wrap_2pi(angle: np.ndarray) -> np.ndarray:
    """Wrap to [0, 2 pi)."""
    out = np.mod(angle, TWO_PI)
    # np.mod can return exactly 2 pi for tiny negative inputs (rounding); fold it to 0.
    return np.where(out >= TWO_PI, 0.0, out)


def wrap_pi(angle: np.ndarray) -> np.ndarray:
    """Wrap to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(angle, dtype=float), TWO_PI)


def velocity_ned(airspeed: np.ndarray, chi: np.ndarray, gamma: np.ndarray) -> np.ndarray:
    """Air-relative NED velocity (..., 3) from airspeed (m/s), course chi and flight path gamma (rad)."""
    airspeed, chi, gamma = np.broadcast_arrays(np.asarray(airspeed, float), np.asarray(chi, float),
                                               np.asarray(gamma, float))
    cg = np.cos(gamma)
    return np.stack([airspeed * cg * np.cos(chi), airspeed * cg * np.sin(chi), -airspeed * np.sin(gamma)], axis=-1)


def course_and_flight_path(v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(airspeed, chi, gamma) of velocity vectors v (..., 3) in NED."""
    v = np.asarray(v, dtype=float)
    horizontal = np.hypot(v[..., 0], v[..., 1])
    return np.linalg.norm(v, axis=-1), np.arctan2(v[..., 1], v[..., 0]), np.arctan2(-v[..., 2], horizontal)


MIN_AIRSPEED_MPS = 5.0
"""Below this airspeed :func:`course_offset` is zero (no flight: nothing to correct)."""
ALPHA_LIMITS_RAD = (-0.35, 0.52)
"""The angle of attack :func:`course_offset` solves for is clipped to these (-20 deg, +30 deg):
outside them the aircraft is stalled and the zero-sideslip model has nothing to say."""


def course_offset(phi, theta, climb_mps, airspeed_mps):
    """``chi - psi``: the horizontal direction of the airspeed vector minus the heading (rad),
    from the attitude and the climb rate, for zero sideslip (a coordinated turn).

    The airspeed vector lies at the angle of attack ``alpha`` below the nose in the body x-z
    plane; banked, that plane is tilted, so the vector points off the heading to the outside of
    the turn (the nose points into it): ``chi - psi = atan2(-sin(phi) sin(alpha), cos(theta) cos(alpha) + sin(theta)
    cos(phi) sin(alpha))``, about ``-alpha sin(phi)`` (-1.7 deg for our airframe at 6.6 deg of
    alpha in a 16 deg bank; docs/estimator.md). ``alpha`` solves the vertical component, the
    flight-path angle ``sin(gamma) = climb / V``:
    ``-sin(theta) cos(alpha) + cos(theta) cos(phi) sin(alpha) = -sin(gamma)``. Zero with wings
    level, and when ``theta`` equals the flight-path angle (the kinematic world: no alpha).
    Zero, too, where the inputs say nothing physical: airspeed under :data:`MIN_AIRSPEED_MPS` or a
    climb rate not below it. Arrays broadcast; see :func:`course_offset_scalar` for one aircraft."""
    phi, theta = np.asarray(phi, dtype=float), np.asarray(theta, dtype=float)
    alpha, valid = _alpha(phi, theta, climb_mps, airspeed_mps)
    offset = np.arctan2(-np.sin(phi) * np.sin(alpha),
                        np.cos(theta) * np.cos(alpha) + np.sin(theta) * np.cos(phi) * np.sin(alpha))
    return np.where(valid, offset, 0.0)


def _alpha(phi: np.ndarray, theta: np.ndarray, climb_mps, airspeed_mps) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_alpha_scalar` for arrays: the clipped angle of attack, and where it means something
    (False where the scalar version returns None)."""
    climb, airspeed = np.asarray(climb_mps, dtype=float), np.asarray(airspeed_mps, dtype=float)
    sin_gamma = np.clip(climb / np.maximum(airspeed, 1.0), -1.0, 1.0)
    a, b = -np.sin(theta), np.cos(theta) * np.cos(phi)
    alpha = np.arctan2(b, a) - np.arccos(np.clip(-sin_gamma / np.maximum(np.hypot(a, b), 1e-12), -1.0, 1.0))
    return np.clip(alpha, *ALPHA_LIMITS_RAD), (airspeed >= MIN_AIRSPEED_MPS) & (np.abs(climb) < airspeed)


def course_offset_scalar(phi: float, theta: float, climb_mps: float, airspeed_mps: float) -> float:
    """:func:`course_offset` for one aircraft in ``math`` (the estimator's per-message path)."""
    alpha = _alpha_scalar(phi, theta, climb_mps, airspeed_mps)
    if alpha is None:
        return 0.0
    sa, ca = math.sin(alpha), math.cos(alpha)
    return math.atan2(-math.sin(phi) * sa, math.cos(theta) * ca + math.sin(theta) * math.cos(phi) * sa)


def _alpha_scalar(phi: float, theta: float, climb_mps: float, airspeed_mps: float) -> float | None:
    """The angle of attack of zero sideslip that puts the airspeed vector on the flight path
    ``sin(gamma) = climb / V`` (:func:`course_offset`), clipped to :data:`ALPHA_LIMITS_RAD`; None where
    the inputs say nothing physical (airspeed under :data:`MIN_AIRSPEED_MPS`, a climb rate not
    below the airspeed)."""
    if not (airspeed_mps >= MIN_AIRSPEED_MPS and abs(climb_mps) < airspeed_mps):
        return None
    sin_gamma = min(max(climb_mps / max(airspeed_mps, 1.0), -1.0), 1.0)
    a, b = -math.sin(theta), math.cos(theta) * math.cos(phi)
    alpha = math.atan2(b, a) - math.acos(min(max(-sin_gamma / max(math.hypot(a, b), 1e-12), -1.0), 1.0))
    return min(max(alpha, ALPHA_LIMITS_RAD[0]), ALPHA_LIMITS_RAD[1])


def relative_state(p_leader, v_leader, p_follower, v_follower) -> RelativeState:
    """The relative state of the SPEC from NED positions (m) and air-relative velocities (m/s).

    Arrays of shape (..., 3), broadcast against each other. Only the horizontal direction of
    each velocity is used (for eta); its magnitude does not matter.
    """
    p_leader = np.asarray(p_leader, dtype=float)
    p_follower = np.asarray(p_follower, dtype=float)
    v_leader = np.asarray(v_leader, dtype=float)
    v_follower = np.asarray(v_follower, dtype=float)
    d = p_follower - p_leader
    horizontal = np.hypot(d[..., 0], d[..., 1])
    r = np.sqrt(horizontal**2 + d[..., 2] ** 2)
    bearing = np.arctan2(d[..., 1], d[..., 0])  # direction leader -> follower, clockwise from North
    chi_l = np.arctan2(v_leader[..., 1], v_leader[..., 0])
    chi_f = np.arctan2(v_follower[..., 1], v_follower[..., 0])
    eta_l = wrap_2pi(bearing - chi_l)
    eta_f = wrap_2pi(bearing + np.pi - chi_f)
    xi_l = np.arctan2(-d[..., 2], horizontal)
    with np.errstate(divide="ignore"):
        rho = 1.0 / r
    return RelativeState(r=r, rho=rho, eta_l=eta_l, eta_f=eta_f, xi_l=xi_l, xi_f=-xi_l)


def turn_rate(airspeed: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Course rate of a coordinated turn, chi_dot = g tan(phi) / V (rad/s; + right bank turns right)."""
    return G_MPS2 * np.tan(phi) / airspeed


def turn_rate_about_velocity(phi: float, theta: float, climb_mps: float, airspeed_mps: float) -> float:
    """Course rate of a coordinated turn banked ``mu`` about the airspeed vector, ``g tan(mu) / V``
    (rad/s, one aircraft, ``math``), from the Euler roll and pitch and the climb rate, zero sideslip.

    :func:`turn_rate` takes the body's roll for that bank; the lift is tilted about the *velocity*,
    which lies at the angle of attack ``alpha`` below the nose: ``sin(mu) cos(gamma) = cos(theta)
    sin(phi)``, ``cos(mu) cos(gamma) = cos(theta) cos(phi) cos(alpha) + sin(theta) sin(alpha)``, with
    ``alpha`` as in :func:`course_offset` (``sin(gamma) = climb / V``). Our 6-DOF airframe turns at
    0.994 of ``g tan(phi) / V`` in a level 200 m orbit (alpha 6.6 deg) and 0.984 climbing; this
    rate is within 0.1 % of the course's in both, and follows the roll through turn entries as
    ``g tan(phi) / V`` does (docs/guidance.md, "The leader's turn rate"). Equal to
    :func:`turn_rate` with no angle of attack (theta = gamma: the kinematic world, up to the
    airspeed noise in ``climb / V``); ``g tan(phi) / max(V, 1)`` where :func:`course_offset` returns
    0 (airspeed under :data:`MIN_AIRSPEED_MPS`, a climb rate not below the airspeed; the bridge
    passes no rate below that airspeed) and beyond 90 deg of bank about the velocity."""
    v = max(airspeed_mps, 1.0)
    alpha = _alpha_scalar(phi, theta, climb_mps, airspeed_mps)
    if alpha is None:
        return G_MPS2 * math.tan(phi) / v
    cos_t = math.cos(theta)
    den = cos_t * math.cos(phi) * math.cos(alpha) + math.sin(theta) * math.sin(alpha)
    if not den > 0.0:  # beyond 90 deg of bank about the velocity: not a turn this formula describes
        return G_MPS2 * math.tan(phi) / v
    tan_mu = min(max(cos_t * math.sin(phi) / den, -_TAN_BANK_MAX), _TAN_BANK_MAX)
    return G_MPS2 * tan_mu / v


_TAN_BANK_MAX = math.tan(math.radians(80.0))
"""|tan(mu)| used by :func:`turn_rate_about_velocity` (80 deg: beyond, a message is not a turn we fly)."""


def turn_rates_about_velocity(phi, theta, climb_mps, airspeed_mps) -> np.ndarray:
    """:func:`turn_rate_about_velocity` for arrays (the env's worlds, every step: vectorised, where
    a Python loop over 1,024 worlds cost 5 ms a step), the same fall-backs element by element."""
    phi, theta, climb, airspeed = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (phi, theta, climb_mps,
                                                                                             airspeed_mps)))
    v = np.maximum(airspeed, 1.0)
    alpha, valid = _alpha(phi, theta, climb, airspeed)
    cos_t = np.cos(theta)
    den = cos_t * np.cos(phi) * np.cos(alpha) + np.sin(theta) * np.sin(alpha)
    banked = valid & (den > 0.0)
    tan_mu = np.clip(cos_t * np.sin(phi) / np.where(banked, den, 1.0), -_TAN_BANK_MAX, _TAN_BANK_MAX)
    with np.errstate(invalid="ignore"):  # tan(+-inf): NaN, as the scalar version gives
        return np.where(banked, G_MPS2 * tan_mu / v, G_MPS2 * np.tan(phi) / v)


def relative_rates(
    state: RelativeState,
    airspeed_l: np.ndarray,
    gamma_l: np.ndarray,
    chi_dot_l: np.ndarray,
    airspeed_f: np.ndarray,
    gamma_f: np.ndarray,
    chi_dot_f: np.ndarray,
) -> RelativeRates:
    """Paper eq. (1)-(2) as derived in the module docstring: rates of (r, rho, eta_l, eta_f, xi_l, xi_f).

    ``airspeed_*`` m/s, ``gamma_*`` rad (climb positive), ``chi_dot_*`` rad/s (air-relative course
    rates). Singular when the LOS is vertical (cos xi = 0) or r = 0.
    """
    r, rho, eta_l, eta_f, xi_l, xi_f = state
    cg_l, sg_l = np.cos(gamma_l), np.sin(gamma_l)
    cg_f, sg_f = np.cos(gamma_f), np.sin(gamma_f)
    c_el, s_el = np.cos(eta_l), np.sin(eta_l)
    c_ef, s_ef = np.cos(eta_f), np.sin(eta_f)
    c_xl, s_xl = np.cos(xi_l), np.sin(xi_l)
    c_xf, s_xf = np.cos(xi_f), np.sin(xi_f)

    r_dot = -airspeed_l * (cg_l * c_el * c_xl + sg_l * s_xl) - airspeed_f * (cg_f * c_ef * c_xf + sg_f * s_xf)
    rho_dot = -(rho**2) * r_dot
    bearing_dot = rho / c_xf * (airspeed_f * cg_f * s_ef + airspeed_l * cg_l * s_el)
    xi_f_dot = (rho * airspeed_f * (cg_f * c_ef * s_xf - sg_f * c_xf)
                + rho * airspeed_l * (sg_l * c_xl - cg_l * c_el * s_xl))
    return RelativeRates(
        r_dot=r_dot,
        rho_dot=rho_dot,
        eta_l_dot=bearing_dot - chi_dot_l,
        eta_f_dot=bearing_dot - chi_dot_f,
        xi_l_dot=-xi_f_dot,
        xi_f_dot=xi_f_dot,
    )


def formation_offset_ned(
    p_leader: np.ndarray, chi_leader: np.ndarray, range_m: np.ndarray, eta_l: np.ndarray, xi_f: np.ndarray
) -> np.ndarray:
    """Follower position (..., 3) that realises (range, eta_l, xi_f) for a leader at p_leader with course chi.

    Inverse of :func:`relative_state` for placing aircraft: elevation xi_f > 0 puts the
    follower *below* the leader (leader above follower).
    """
    bearing = np.asarray(chi_leader) + np.asarray(eta_l)
    xi_l = -np.asarray(xi_f)
    h = range_m * np.cos(xi_l)
    d = np.stack([h * np.cos(bearing), h * np.sin(bearing), -range_m * np.sin(xi_l)], axis=-1)
    return np.asarray(p_leader, dtype=float) + d
