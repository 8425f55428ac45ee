"""The classical baseline: a geometric virtual-point formation guidance law (no learning).

It flies the follower to a virtual point fixed in the leader's course frame, on the same
GPS-free relative state the policies see; the law itself is
:func:`formation_bridge.control.guidance.guidance_commands` (documented there), shared with the
residual policies that learn a correction on top of it.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from formation_bridge.control.guidance import GuidanceGains, guidance_commands, normalise_action
from formation_bridge.control.observations import ROLL_SCALE_RAD

if TYPE_CHECKING:  # (the companion computer flies the law without the training env)
    from formation_bridge.learning.env import EnvConfig, FormationVecEnv

FEATURES = ("rho", "eta_l", "eta_f", "V_l", "V_f", "phi_l", "xi_f", "V_err_l", "V_target_age_l", "omega_l",
            "b_along", "b_cross")

BaselineGains = GuidanceGains
"""The baseline's gains are the guidance law's (kept under this name for readers of this module)."""


def baseline_config(config: EnvConfig) -> EnvConfig:
    """The env configuration the baseline acts in: the caller's, with the baseline's observation."""
    return replace(config, observation=FEATURES, action=replace(config.action, altitude=False, base="none"))


class Baseline:
    """Callable controller: observations (N, 12) of :data:`FEATURES` -> actions in [-1, 1] (N, 2)."""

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
        """The baseline for an env's action scaling and its scenario's formation set-point (a formation's
        env: every follower's own, the env's arrays, filled in at each reset)."""
        if env.FORMATIONS:
            return cls(env.airspeed_range, env.roll_max_rad, env.r_d, env.eta_l_d, env.xi_f_d, gains)
        f = env.base_scenario.formation
        return cls(env.airspeed_range, env.roll_max_rad, f.range_m, f.eta_l_rad, f.xi_f_rad, gains)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        rho, eta_l, eta_f, v_l, v_f, phi_l_n, xi_f, v_err_l, age_l, omega_l, b_a, b_c = np.asarray(obs, dtype=float).T
        airspeed_cmd, roll_cmd = guidance_commands(1.0 / rho, eta_l, eta_f, xi_f, v_l, v_f, phi_l_n * ROLL_SCALE_RAD,
                                                   self.r_d, self.eta_l_d, self.xi_f_d, self.gains, v_err_l, age_l,
                                                   omega_l, b_a, b_c)
        return normalise_action(airspeed_cmd, roll_cmd, self.airspeed_range, self.roll_max_rad)
