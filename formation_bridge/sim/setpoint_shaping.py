"""Setpoint shaping: make our JSBSim twin's follower answer like a measured autopilot.

The JSBSim twin flies our own inner-loop autopilot (:mod:`formation_bridge.sim.autopilot`), whose
closed-loop response is the airframe's ``response`` (roll tau 0.14 s, ...). To fly the twin
as if behind another autopilot (an :class:`~formation_bridge.physics.autopilot_profile.AutopilotProfile`,
e.g. ArduPlane's), its roll setpoint is first delayed by the profile's ``roll.delay_s``
(:class:`~formation_bridge.sim.kinematic.CommandDelay`, in the world; our own loop has none), then
its setpoints pass through a reference model of that profile: the
same lag-with-rate-limit channels as the kinematic world
(:func:`~formation_bridge.sim.kinematic.lag_step`), with each time constant reduced by our own
loop's (two first-order lags in series respond, to first order, like one with the sum of the
time constants) and the profile's rate limits and climb/sink limits applied to the reference.
Where the profile is faster than our own loop (a time constant or a limit beyond it), the
twin flies our loop's: shaping only slows a response down.

Pure: :func:`shaper_params` builds the constants, :func:`shape` advances the reference by one
control step.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from formation_bridge.physics.airframe import Response
from formation_bridge.physics.autopilot_profile import AutopilotProfile
from formation_bridge.sim.kinematic import lag_step

TAU_FLOOR_S = 1e-3
"""Shortest reference time constant (a profile as fast as our loop passes setpoints straight on)."""


class ShaperParams(NamedTuple):
    roll_alpha: float
    roll_step_max_rad: float
    airspeed_alpha: float
    airspeed_step_up_mps: float
    airspeed_step_down_mps: float
    altitude_alpha: float
    """1 - exp(-dt / tau) of the altitude reference (tau: profile's altitude tau minus our own)."""
    climb_step_m: float
    sink_step_m: float


class ShapedSetpoints(NamedTuple):
    """The reference model's state = the setpoints the twin's autopilot is given (arrays (N,))."""

    roll_rad: np.ndarray
    airspeed_mps: np.ndarray
    altitude_m: np.ndarray


def _alpha(profile_tau_s: float, own_tau_s: float, dt_s: float) -> float:
    return -math.expm1(-dt_s / max(profile_tau_s - own_tau_s, TAU_FLOOR_S))


def shaper_params(profile: AutopilotProfile, own: Response, dt_s: float) -> ShaperParams:
    """Reference-model constants for control steps of ``dt_s``; ``own``: our loop's response."""
    return ShaperParams(
        roll_alpha=_alpha(profile.roll.tau_s, own.roll_tau_s, dt_s),
        roll_step_max_rad=math.radians(profile.roll.rate_max_deg_s) * dt_s,
        airspeed_alpha=_alpha(profile.airspeed.tau_s, own.airspeed_tau_s, dt_s),
        airspeed_step_up_mps=profile.airspeed.accel_up_mps2 * dt_s,
        airspeed_step_down_mps=profile.airspeed.accel_down_mps2 * dt_s,
        altitude_alpha=_alpha(profile.altitude.tau_s, 1.0 / own.altitude_gain_per_s, dt_s),
        climb_step_m=profile.altitude.climb_rate_max_mps * dt_s,
        sink_step_m=profile.altitude.sink_rate_max_mps * dt_s,
    )


def shape(ref: ShapedSetpoints, roll_rad: np.ndarray, airspeed_mps: np.ndarray, altitude_m: np.ndarray,
          p: ShaperParams) -> ShapedSetpoints:
    """The reference one control step on, toward the commanded roll, airspeed and altitude."""
    return ShapedSetpoints(
        ref.roll_rad + lag_step(ref.roll_rad, roll_rad, p.roll_alpha, p.roll_step_max_rad, p.roll_step_max_rad),
        ref.airspeed_mps + lag_step(ref.airspeed_mps, airspeed_mps, p.airspeed_alpha, p.airspeed_step_down_mps,
                                    p.airspeed_step_up_mps),
        ref.altitude_m + lag_step(ref.altitude_m, altitude_m, p.altitude_alpha, p.sink_step_m, p.climb_step_m),
    )
