"""The airframe's flight envelope and the closed-loop response of its flight controller.

``aircraft/<name>/airframe.yaml`` holds two things about one aircraft:

- ``envelope`` — what the aircraft can fly: stall speed, the airspeed range the flight
  controller accepts, its roll limit, load factor and climb/sink limits. Scenario
  validation, command clamping and the kinematic world all read it.
- ``response`` — how the aircraft *with its autopilot* answers roll, airspeed and
  altitude setpoints, as first-order lags with rate limits. This is the kinematic world's
  stand-in for the JSBSim 6-DOF twin, fitted to it (``scripts/calibrate_kinematic.py``).

Units are in the names; angles are degrees only here at the YAML edge.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from formation_bridge import paths
from formation_bridge.config import load_yaml, require
from formation_bridge.errors import InputError

G_MPS2 = 9.80665

DEFAULT_AIRFRAME = "aerosonde"


@dataclass(frozen=True)
class Envelope:
    stall_mps: float
    """Level-flight (1 g) stall speed, m/s."""
    airspeed_min_mps: float
    """Lowest airspeed the flight controller accepts as a command (ArduPlane AIRSPEED_MIN)."""
    airspeed_max_mps: float
    """Highest airspeed the flight controller accepts as a command (ArduPlane AIRSPEED_MAX)."""
    roll_limit_deg: float
    """Flight controller's bank limit (ArduPlane ROLL_LIMIT_DEG)."""
    load_factor_max: float = 2.0
    """Structural/controller load-factor limit n = 1/cos(phi) in a level turn."""
    stall_margin: float = 1.1
    """A level turn at bank phi needs V >= stall_margin * stall_mps * sqrt(1/cos(phi))."""
    climb_rate_max_mps: float = 4.0
    sink_rate_max_mps: float = 4.0
    alpha_stall_deg: float | None = None
    """Angle of attack at CL_max (deg); the JSBSim twin ends an episode past it. None: unknown."""

    def __post_init__(self) -> None:
        require(self.stall_mps > 0, "stall_mps", f"must be > 0 (got {self.stall_mps})")
        require(self.airspeed_min_mps > self.stall_mps, "airspeed_min_mps",
                f"must exceed stall_mps {self.stall_mps} (got {self.airspeed_min_mps})")
        require(self.airspeed_max_mps > self.airspeed_min_mps, "airspeed_max_mps",
                f"must exceed airspeed_min_mps {self.airspeed_min_mps} (got {self.airspeed_max_mps})")
        require(0 < self.roll_limit_deg < 90, "roll_limit_deg", f"must be in (0, 90) (got {self.roll_limit_deg})")
        require(self.load_factor_max >= 1, "load_factor_max", f"must be >= 1 (got {self.load_factor_max})")
        require(self.stall_margin >= 1, "stall_margin", f"must be >= 1 (got {self.stall_margin})")
        require(self.climb_rate_max_mps > 0, "climb_rate_max_mps", "must be > 0")
        require(self.sink_rate_max_mps > 0, "sink_rate_max_mps", "must be > 0")
        require(self.alpha_stall_deg is None or 0 < self.alpha_stall_deg < 90, "alpha_stall_deg",
                f"must be in (0, 90) (got {self.alpha_stall_deg})")

    @property
    def roll_limit_rad(self) -> float:
        return math.radians(self.roll_limit_deg)

    def bank_limit_rad(self, airspeed_mps: np.ndarray | float) -> np.ndarray | float:
        """Largest bank (rad) for a level coordinated turn at this airspeed.

        min(roll limit, acos(max((margin*V_stall/V)^2, 1/n_max))): the lift needed in a level
        turn is n = 1/cos(phi) times the weight, and n is bounded by (V / (margin*V_stall))^2
        and by the load-factor limit. Zero at or below margin*V_stall.
        """
        v = np.maximum(np.asarray(airspeed_mps, dtype=float), 1e-6)
        cos_min = np.clip(np.maximum((self.stall_margin * self.stall_mps / v) ** 2, 1.0 / self.load_factor_max),
                          0.0, 1.0)
        out = np.minimum(self.roll_limit_rad, np.arccos(cos_min))
        return float(out) if np.ndim(out) == 0 else out

    def min_turn_radius_m(self, airspeed_mps: float) -> float:
        """Tightest level coordinated-turn radius at this airspeed, V^2 / (g tan(phi_max))."""
        phi = self.bank_limit_rad(airspeed_mps)
        return math.inf if phi <= 0 else airspeed_mps**2 / (G_MPS2 * math.tan(phi))


@dataclass(frozen=True)
class Response:
    """Closed-loop autopilot response as lags with rate limits (the kinematic stand-in)."""

    roll_tau_s: float = 0.35
    """Roll-angle time constant: dphi/dt = (phi_cmd - phi) / tau, before the rate limit."""
    roll_rate_max_deg_s: float = 60.0
    airspeed_tau_s: float = 2.0
    accel_max_mps2: float = 2.0
    """Largest dV/dt speeding up (thrust-limited), m/s^2; also slowing down unless ``decel_max_mps2``."""
    decel_max_mps2: float | None = None
    """Largest -dV/dt slowing down (drag-limited), m/s^2; None: ``accel_max_mps2``."""
    altitude_gain_per_s: float = 0.25
    """Altitude hold: climb-rate command = gain * (h_cmd - h), clipped to the envelope."""
    climb_tau_s: float = 1.0
    """Climb-rate time constant (pitch loop + TECS)."""

    def __post_init__(self) -> None:
        for name in ("roll_tau_s", "roll_rate_max_deg_s", "airspeed_tau_s", "accel_max_mps2",
                     "altitude_gain_per_s", "climb_tau_s"):
            value = getattr(self, name)
            require(value > 0, name, f"must be > 0 (got {value})")
        require(self.decel_max_mps2 is None or self.decel_max_mps2 > 0, "decel_max_mps2",
                f"must be > 0 (got {self.decel_max_mps2})")

    @property
    def decel_mps2(self) -> float:
        """The deceleration limit in force, m/s^2."""
        return self.accel_max_mps2 if self.decel_max_mps2 is None else self.decel_max_mps2

    def per_step(self, dt_s: float) -> dict[str, float]:
        """The response over one step of ``dt_s``: each lag's exact step fraction ``1 - exp(-dt / tau)``
        and each rate limit as a largest change per step (the kinematic world's and the MPC's model)."""
        return {
            "roll_alpha": float(-np.expm1(-dt_s / self.roll_tau_s)),
            "roll_step_max": float(np.radians(self.roll_rate_max_deg_s) * dt_s),
            "airspeed_alpha": float(-np.expm1(-dt_s / self.airspeed_tau_s)),
            "airspeed_step_max": self.accel_max_mps2 * dt_s,
            "airspeed_step_down_max": self.decel_mps2 * dt_s,
            "climb_alpha": float(-np.expm1(-dt_s / self.climb_tau_s)),
        }


@dataclass(frozen=True)
class Airframe:
    name: str
    envelope: Envelope
    response: Response = Response()
    jsbsim_model: str = ""
    """JSBSim model name in the same folder (``<dir>/<jsbsim_model>.xml``); empty: none."""


def airframe_dir(name_or_dir: str | Path | None = None) -> Path:
    """The folder of a named project airframe, or a directory given by path."""
    if name_or_dir is None:
        name_or_dir = DEFAULT_AIRFRAME
    p = Path(name_or_dir)
    if p.is_dir():
        return p
    candidate = paths.aircraft_dir() / str(name_or_dir)
    if candidate.is_dir():
        return candidate
    known = ", ".join(sorted(d.name for d in paths.aircraft_dir().iterdir() if d.is_dir())) \
        if paths.aircraft_dir().is_dir() else "none"
    raise InputError(f"no such airframe (known: {known})", source=str(name_or_dir))


def load_airframe(name_or_dir: str | Path | None = None) -> Airframe:
    """Load ``airframe.yaml`` of a project airframe (by name) or of any directory."""
    folder = airframe_dir(name_or_dir)
    return load_yaml(Airframe, folder / "airframe.yaml")
