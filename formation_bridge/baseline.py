"""The classical baseline: a geometric virtual-point formation guidance law (no learning).

It flies the follower to a virtual point fixed in the leader's course frame, on the same
GPS-free relative state the policies see. Working in axes aligned with the leader's course
(x along it, y to its right):

- follower position ``d = h (cos eta_l, sin eta_l)``, ``h = r cos xi_f``; the set-point
  ``d* = h_d (cos eta_l_d, sin eta_l_d)``; error ``e = d - d*``;
- the virtual point moves with the leader, which turns at ``omega_l = g tan(phi_l) / V_l``
  (its broadcast roll): ``v* = (V_l, 0) + omega_l z x d* = (V_l - omega_l d*_y, omega_l d*_x)``;
- commanded velocity ``v_c = v* - k_p sat(e)`` (the correction saturated at ``v_max``);
- airspeed command ``|v_c|``; course command ``chi_c = atan2(v_c)``; the follower's course in
  these axes is ``eta_l - eta_f + pi`` (both azimuths measured from the airspeed vectors);
- turn-rate command ``omega_c = omega_l + k_chi wrap(chi_c - chi_f)``, roll command
  ``atan(V_f omega_c / g)``.

Altitude is left to the env's altitude mode (the flight controller holds or follows the
formation's vertical offset), as for the 2D policies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from formation_bridge.airframe import G_MPS2
from formation_bridge.env import EnvConfig, FormationVecEnv
from formation_bridge.observations import ROLL_SCALE_RAD
from formation_bridge.relative import wrap_pi

FEATURES = ("rho", "eta_l", "eta_f", "V_l", "V_f", "phi_l", "xi_f")


@dataclass(frozen=True)
class BaselineGains:
    k_position_per_s: float = 0.25
    """Position error -> velocity correction, 1/s."""
    v_correction_max_mps: float = 8.0
    """Saturation of the correction (limits the closing speed far from the set-point)."""
    k_course_per_s: float = 0.8
    """Course error -> turn rate, 1/s."""


def baseline_config(config: EnvConfig) -> EnvConfig:
    """The env configuration the baseline acts in: the caller's, with the baseline's observation."""
    return replace(config, observation=FEATURES, action=replace(config.action, altitude=False))


class Baseline:
    """Callable controller: observations (N, 7) of :data:`FEATURES` -> actions in [-1, 1] (N, 2)."""

    def __init__(self, airspeed_range: tuple[float, float], roll_max_rad: float, r_d: float, eta_l_d: float,
                 xi_f_d: float, gains: BaselineGains | None = None) -> None:
        """``airspeed_range``/``roll_max_rad``: the action scaling (m/s, rad); the set-point (m, rad)."""
        self.gains = gains or BaselineGains()
        self.airspeed_range = airspeed_range
        self.roll_max_rad = roll_max_rad
        self.r_d = r_d
        self.eta_l_d = eta_l_d
        self.xi_f_d = xi_f_d

    @classmethod
    def for_env(cls, env: FormationVecEnv, gains: BaselineGains | None = None) -> Baseline:
        """The baseline for an env's action scaling and its scenario's formation set-point."""
        f = env.base_scenario.formation
        return cls(env.airspeed_range, env.roll_max_rad, f.range_m, f.eta_l_rad, f.xi_f_rad, gains)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        g = self.gains
        rho, eta_l, eta_f, v_l, v_f, phi_l_n, xi_f = np.asarray(obs, dtype=float).T
        phi_l = phi_l_n * ROLL_SCALE_RAD  # the phi_l feature is normalised by 45 deg
        h = np.cos(xi_f) / rho
        d = np.stack([h * np.cos(eta_l), h * np.sin(eta_l)])
        h_d = self.r_d * math.cos(self.xi_f_d)
        d_star = np.array([h_d * math.cos(self.eta_l_d), h_d * math.sin(self.eta_l_d)])[:, None]
        e = d - d_star
        omega_l = G_MPS2 * np.tan(phi_l) / v_l
        v_star = np.stack([v_l - omega_l * d_star[1], omega_l * d_star[0]])
        correction = g.k_position_per_s * e
        norm = np.maximum(np.linalg.norm(correction, axis=0), 1e-9)
        correction = correction * np.minimum(1.0, g.v_correction_max_mps / norm)
        v_c = v_star - correction
        airspeed_cmd = np.linalg.norm(v_c, axis=0)
        chi_c = np.arctan2(v_c[1], v_c[0])
        chi_f = eta_l - eta_f + np.pi
        omega_c = omega_l + g.k_course_per_s * wrap_pi(chi_c - chi_f)
        roll_cmd = np.arctan(v_f * omega_c / G_MPS2)
        lo, hi = self.airspeed_range
        a_airspeed = 2.0 * (airspeed_cmd - lo) / (hi - lo) - 1.0
        a_roll = roll_cmd / self.roll_max_rad
        return np.clip(np.stack([a_airspeed, a_roll], axis=-1), -1.0, 1.0)
