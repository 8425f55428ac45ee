"""The virtual-point formation guidance law, as a pure function of the observation inputs.

One law, three users: the classical baseline controller (:mod:`formation_bridge.baseline`),
the residual policies (``action.base: baseline`` — the learned actor adds a bounded
correction to this law's action, in the env during training and in the bridge in flight), and
the bridge. It needs only what the follower has without GPS (:class:`ObsInputs`).

Working in axes aligned with the leader's course (x along it, y to its right):

- follower position ``d = h (cos eta_l, sin eta_l)``, ``h = r cos xi_f``; the set-point
  ``d* = h_d (cos eta_l_d, sin eta_l_d)``; error ``e = d - d*``;
- the virtual point moves with the leader, which turns at ``omega_l = g tan(phi_l) / V_l``
  (its broadcast roll): ``v* = (V_l, 0) + omega_l z x d* = (V_l - omega_l d*_y, omega_l d*_x)``;
- commanded velocity ``v_c = v* - k_p sat(e)`` (the correction saturated at ``v_max``);
- airspeed command ``|v_c|``; course command ``chi_c = atan2(v_c)``; the follower's course in
  these axes is ``eta_l - eta_f + pi`` (both azimuths measured from the airspeed vectors);
- turn-rate command ``omega_c = omega_l + k_chi wrap(chi_c - chi_f)``, roll command
  ``atan(V_f omega_c / g)``.

Altitude is left to the altitude mode (the flight controller holds or follows the
formation's vertical offset), as for the 2D policies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from formation_bridge.airframe import G_MPS2
from formation_bridge.config import require
from formation_bridge.relative import wrap_pi


@dataclass(frozen=True)
class GuidanceGains:
    k_position_per_s: float = 0.25
    """Position error -> velocity correction, 1/s."""
    v_correction_max_mps: float = 8.0
    """Saturation of the correction (limits the closing speed far from the set-point)."""
    k_course_per_s: float = 0.8
    """Course error -> turn rate, 1/s."""

    def __post_init__(self) -> None:
        for name in ("k_position_per_s", "v_correction_max_mps", "k_course_per_s"):
            require(getattr(self, name) > 0, name, f"must be > 0 (got {getattr(self, name)})")


def guidance_commands(r, eta_l, eta_f, xi_f, airspeed_l, airspeed_f, phi_l, r_d, eta_l_d, xi_f_d,
                      gains: GuidanceGains) -> tuple[np.ndarray, np.ndarray]:
    """Airspeed (m/s) and roll (rad) commands, arrays broadcast to a common shape (N,)."""
    h = r * np.cos(xi_f)
    h_d = r_d * np.cos(xi_f_d)
    d_x, d_y = h * np.cos(eta_l), h * np.sin(eta_l)
    s_x, s_y = h_d * np.cos(eta_l_d), h_d * np.sin(eta_l_d)
    omega_l = G_MPS2 * np.tan(phi_l) / airspeed_l
    v_x, v_y = airspeed_l - omega_l * s_y, omega_l * s_x
    c_x, c_y = gains.k_position_per_s * (d_x - s_x), gains.k_position_per_s * (d_y - s_y)
    norm = np.maximum(np.hypot(c_x, c_y), 1e-9)
    sat = np.minimum(1.0, gains.v_correction_max_mps / norm)
    v_x, v_y = v_x - sat * c_x, v_y - sat * c_y
    airspeed_cmd = np.hypot(v_x, v_y)
    chi_c = np.arctan2(v_y, v_x)
    chi_f = eta_l - eta_f + np.pi
    omega_c = omega_l + gains.k_course_per_s * wrap_pi(chi_c - chi_f)
    roll_cmd = np.arctan(airspeed_f * omega_c / G_MPS2)
    return airspeed_cmd, roll_cmd


def guidance_action_scalar(r: float, eta_l: float, eta_f: float, xi_f: float, airspeed_l: float, airspeed_f: float,
                           phi_l: float, r_d: float, eta_l_d: float, xi_f_d: float, gains: GuidanceGains,
                           airspeed_range: tuple[float, float], roll_max_rad: float) -> tuple[float, float]:
    """:func:`guidance_commands` + :func:`normalise_action` for one world, in ``math`` (no numpy).

    The companion computer's fast path (~10x faster than the array version on one world); equal
    to it to rounding (tests/test_residual.py)."""
    h, h_d = r * math.cos(xi_f), r_d * math.cos(xi_f_d)
    s_x, s_y = h_d * math.cos(eta_l_d), h_d * math.sin(eta_l_d)
    omega_l = G_MPS2 * math.tan(phi_l) / airspeed_l
    c_x = gains.k_position_per_s * (h * math.cos(eta_l) - s_x)
    c_y = gains.k_position_per_s * (h * math.sin(eta_l) - s_y)
    sat = min(1.0, gains.v_correction_max_mps / max(math.hypot(c_x, c_y), 1e-9))
    v_x, v_y = airspeed_l - omega_l * s_y - sat * c_x, omega_l * s_x - sat * c_y
    chi_err = math.atan2(v_y, v_x) - (eta_l - eta_f + math.pi)
    chi_err = math.pi - (math.pi - chi_err) % (2 * math.pi)  # wrap to (-pi, pi], as relative.wrap_pi
    roll_cmd = math.atan(airspeed_f * (omega_l + gains.k_course_per_s * chi_err) / G_MPS2)
    lo, hi = airspeed_range
    a_v = 2.0 * (math.hypot(v_x, v_y) - lo) / (hi - lo) - 1.0
    return min(max(a_v, -1.0), 1.0), min(max(roll_cmd / roll_max_rad, -1.0), 1.0)


def normalise_action(airspeed_cmd, roll_cmd, airspeed_range: tuple[float, float], roll_max_rad: float) -> np.ndarray:
    """Physical commands -> actions in [-1, 1] (N, 2), the env's scaling inverted."""
    lo, hi = airspeed_range
    a_airspeed = 2.0 * (airspeed_cmd - lo) / (hi - lo) - 1.0
    a_roll = roll_cmd / roll_max_rad
    return np.clip(np.stack([a_airspeed, a_roll], axis=-1), -1.0, 1.0)


def guidance_action(o, airspeed_range: tuple[float, float], roll_max_rad: float,
                    gains: GuidanceGains) -> np.ndarray:
    """The law on :class:`~formation_bridge.observations.ObsInputs` -> actions in [-1, 1] (N, 2)."""
    airspeed_cmd, roll_cmd = guidance_commands(o.r, o.eta_l, o.eta_f, o.xi_f, o.airspeed_l, o.airspeed_f, o.phi_l,
                                               o.r_d, o.eta_l_d, o.xi_f_d, gains)
    return normalise_action(airspeed_cmd, roll_cmd, airspeed_range, roll_max_rad)


def compose_residual(base: np.ndarray, residual: np.ndarray, scale) -> np.ndarray:
    """Applied action of a residual policy: ``clip(base + scale * clip(residual, -1, 1), -1, 1)``."""
    return np.clip(base + np.asarray(scale, dtype=float) * np.clip(residual, -1.0, 1.0), -1.0, 1.0)
