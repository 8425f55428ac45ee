"""Autopilot response profile: how a flight controller in GUIDED answers the bridge's setpoints.

A profile is measured against a real autopilot by ``scripts/sysid_autopilot.py``
(:mod:`formation_bridge.sim.sysid`) and stored as YAML (``configs/autopilots/<name>.yaml``). It
holds the same lag-with-rate-limit model the kinematic world flies
(:mod:`formation_bridge.sim.kinematic`), per channel:

- roll:      phi' = clip((phi_c(t - roll.delay_s) - phi) / roll.tau_s, +-roll.rate_max_deg_s)
- airspeed:  V'   = clip((V_c - V) / airspeed.tau_s, -airspeed.accel_down_mps2, +airspeed.accel_up_mps2)
- altitude:  h'_c = clip((h_c - h) / altitude.tau_s, -altitude.sink_rate_max_mps, +altitude.climb_rate_max_mps),
             h''  = (h'_c - h') / altitude.climb_tau_s

plus figures the model does not fly (roll overshoot), the RMS residual of each fit, and where
and on what it was measured (``measured_on``: endpoint, autopilot and version, the parameters
read from it). Units are in the key names; angles in degrees at this YAML edge.

``format_version`` is :data:`FORMAT_VERSION`; a file of another version is refused with one
line saying how to measure it again. Unknown keys, missing keys and impossible values are an
:class:`~formation_bridge.errors.InputError` naming the key (the CLI's exit 2).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from formation_bridge import paths
from formation_bridge.config import from_dict, read_yaml, require, to_dict
from formation_bridge.errors import InputError
from formation_bridge.physics.airframe import Response

FORMAT_VERSION = 1
REMEASURE = "measure it again with scripts/sysid_autopilot.py --connect URL --out FILE"


@dataclass(frozen=True)
class RollResponse:
    delay_s: float
    """Dead time between a roll setpoint's tick and the start of the response (link, loop and
    attitude-controller latency as the bridge sees it), s."""
    tau_s: float
    """First-order time constant of roll to a roll setpoint (before the rate limit), s."""
    rate_max_deg_s: float
    """Largest |roll rate| of the response, deg/s."""
    overshoot_pct: float
    """Median over the roll steps of the excursion past the new setpoint, % of the step."""
    residual_rms_deg: float
    """RMS of measured minus fitted roll over the roll steps, deg."""

    def __post_init__(self) -> None:
        require(0 <= self.delay_s <= 2, "delay_s", f"must be in [0, 2] s (got {self.delay_s})")
        require(0 < self.tau_s <= 30, "tau_s", f"must be in (0, 30] s (got {self.tau_s})")
        require(0 < self.rate_max_deg_s <= 2000, "rate_max_deg_s", f"must be in (0, 2000] (got {self.rate_max_deg_s})")
        require(0 <= self.overshoot_pct <= 1000, "overshoot_pct", f"must be in [0, 1000] (got {self.overshoot_pct})")
        require(self.residual_rms_deg >= 0, "residual_rms_deg", f"must be >= 0 (got {self.residual_rms_deg})")


@dataclass(frozen=True)
class AirspeedResponse:
    tau_s: float
    """First-order time constant of airspeed to an airspeed setpoint, s."""
    accel_up_mps2: float
    """Largest dV/dt while speeding up (thrust-limited), m/s^2."""
    accel_down_mps2: float
    """Largest -dV/dt while slowing down (drag-limited), m/s^2 (a positive number)."""
    residual_rms_mps: float
    """RMS of measured minus fitted airspeed over the airspeed steps, m/s."""

    def __post_init__(self) -> None:
        require(0 < self.tau_s <= 60, "tau_s", f"must be in (0, 60] s (got {self.tau_s})")
        require(0 < self.accel_up_mps2 <= 50, "accel_up_mps2", f"must be in (0, 50] (got {self.accel_up_mps2})")
        require(0 < self.accel_down_mps2 <= 50, "accel_down_mps2",
                f"must be in (0, 50] (got {self.accel_down_mps2})")
        require(self.residual_rms_mps >= 0, "residual_rms_mps", f"must be >= 0 (got {self.residual_rms_mps})")


@dataclass(frozen=True)
class AltitudeResponse:
    tau_s: float
    """Altitude time constant: the climb-rate demand is (h_c - h) / tau_s before its limits, s."""
    climb_tau_s: float
    """First-order time constant of the climb rate to its demand, s."""
    climb_rate_max_mps: float
    """Largest climb rate flown toward a higher altitude setpoint, m/s."""
    sink_rate_max_mps: float
    """Largest sink rate flown toward a lower altitude setpoint, m/s (a positive number)."""
    residual_rms_m: float
    """RMS of measured minus fitted altitude over the altitude steps, m."""

    def __post_init__(self) -> None:
        require(0 < self.tau_s <= 120, "tau_s", f"must be in (0, 120] s (got {self.tau_s})")
        require(0 < self.climb_tau_s <= 30, "climb_tau_s", f"must be in (0, 30] s (got {self.climb_tau_s})")
        require(0 < self.climb_rate_max_mps <= 50, "climb_rate_max_mps",
                f"must be in (0, 50] (got {self.climb_rate_max_mps})")
        require(0 < self.sink_rate_max_mps <= 50, "sink_rate_max_mps",
                f"must be in (0, 50] (got {self.sink_rate_max_mps})")
        require(self.residual_rms_m >= 0, "residual_rms_m", f"must be >= 0 (got {self.residual_rms_m})")


@dataclass(frozen=True)
class MeasuredOn:
    endpoint: str
    """The MAVLink connection string the tool flew (``tcp:127.0.0.1:5760``, ``udpout:...``)."""
    autopilot: str
    """What the autopilot says it is: AUTOPILOT_VERSION (firmware version, git hash), else its HEARTBEAT."""
    date_utc: str
    """When it was measured (ISO 8601, UTC)."""
    parameters: dict[str, float] = field(default_factory=dict)
    """Parameters read from the autopilot (AIRSPEED_MIN, ROLL_LIMIT_DEG, TECS_CLMB_MAX, ...); empty
    if it answers no PARAM_REQUEST_READ."""
    notes: str = ""


@dataclass(frozen=True)
class AutopilotProfile:
    format_version: int
    name: str
    measured_on: MeasuredOn
    roll: RollResponse
    airspeed: AirspeedResponse
    altitude: AltitudeResponse

    def __post_init__(self) -> None:
        require(self.format_version == FORMAT_VERSION, "format_version",
                f"is {self.format_version}, this version reads {FORMAT_VERSION}: {REMEASURE}")
        require(bool(self.name.strip()), "name", "must not be empty")

    def response(self, base: Response | None = None) -> Response:
        """The kinematic world's :class:`~formation_bridge.physics.airframe.Response` for this autopilot."""
        return dataclasses.replace(
            base or Response(),
            roll_tau_s=self.roll.tau_s, roll_rate_max_deg_s=self.roll.rate_max_deg_s,
            airspeed_tau_s=self.airspeed.tau_s, accel_max_mps2=self.airspeed.accel_up_mps2,
            decel_max_mps2=self.airspeed.accel_down_mps2,
            altitude_gain_per_s=1.0 / self.altitude.tau_s, climb_tau_s=self.altitude.climb_tau_s)


def profile_path(name_or_file: str | Path) -> Path:
    """A shipped profile by name (``configs/autopilots/<name>.yaml``) or any YAML file by path."""
    p = Path(name_or_file)
    if p.suffix in (".yaml", ".yml") or p.exists():
        return p
    candidate = paths.configs_dir() / "autopilots" / f"{name_or_file}.yaml"
    if candidate.is_file():
        return candidate
    folder = candidate.parent
    known = ", ".join(sorted(f.stem for f in folder.glob("*.yaml"))) if folder.is_dir() else "none"
    raise InputError(f"no such autopilot profile (known: {known})", source=str(name_or_file))


def load_profile(name_or_file: str | Path) -> AutopilotProfile:
    """Read and validate a profile; any problem is one InputError naming the file and the key."""
    path = profile_path(name_or_file)
    data = read_yaml(path)
    if isinstance(data, dict) and data.get("format_version") not in (None, FORMAT_VERSION):
        raise InputError(f"is {data['format_version']!r}, this version reads {FORMAT_VERSION}: {REMEASURE}",
                         source=str(path), key="format_version")
    return from_dict(AutopilotProfile, data, source=str(path))


def _rounded(value: object) -> object:
    """Floats to 4 significant digits for the file (the fits are not better than that)."""
    if isinstance(value, float) and math.isfinite(value) and value != 0:
        return float(f"{value:.4g}")
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    return value


def dump_profile(profile: AutopilotProfile, header: str = "") -> str:
    """The YAML text of a profile (keys in the dataclasses' order), optionally after a comment header."""
    text = yaml.safe_dump(_rounded(to_dict(profile)), sort_keys=False, default_flow_style=False, width=100)
    comment = "".join(f"# {line}\n".replace("# \n", "#\n") for line in header.splitlines()) if header else ""
    return comment + text


def write_profile(profile: AutopilotProfile, path: str | Path, header: str = "") -> None:
    Path(path).write_text(dump_profile(profile, header), encoding="utf-8")
