"""The relative sensor: what a LiDAR or stereo camera on the follower reports about the leader.

Measurement model
-----------------
The sensor sits at the follower's centre of mass, aligned with its body axes (FRD:
x forward, y right, z down). It reports the leader's

- ``range_m``   |p_l - p_f|, with noise on the inverse range (``sigma_rho``, 1/m: a stereo
  camera's error grows with r^2) and/or on the range itself (``sigma_range_m``: a LiDAR);
- ``azimuth_rad``  atan2(y_b, x_b) of the LOS in the body frame, positive right, noise ``sigma_eta_rad``;
- ``elevation_rad`` atan2(-z_b, hypot(x_b, y_b)), positive up, noise ``sigma_xi_rad``.

Airspeeds (the follower's own, and the leader's broadcast) carry ``sigma_v_mps``.
Timing: samples are taken at ``rate_hz``, each is lost with ``dropout_prob``, and a kept
sample is delivered ``latency_s`` after it was taken. Every random draw comes from a
``numpy.random.Generator`` the caller owns.

Named profiles live in ``configs/sensors.yaml``; a scenario names one or gives one inline.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from formation_bridge import paths
from formation_bridge.config import from_dict, read_yaml, require
from formation_bridge.errors import InputError


@dataclass(frozen=True)
class SensorProfile:
    sigma_rho: float = 0.0
    """Std of additive noise on the inverse range 1/r, 1/m (the paper's sigma_rho)."""
    sigma_range_m: float = 0.0
    """Std of additive noise on the range, m (LiDAR-class)."""
    sigma_eta_rad: float = 0.0
    """Std of the azimuth noise, rad."""
    sigma_xi_rad: float = 0.0
    """Std of the elevation noise, rad."""
    sigma_v_mps: float = 0.0
    """Std of the noise on both airspeeds (own and leader's broadcast), m/s."""
    dropout_prob: float = 0.0
    """Probability that a sample is lost, in [0, 1)."""
    latency_s: float = 0.0
    """Delay from sampling to delivery, s."""
    rate_hz: float = 20.0
    """Sampling rate, Hz."""

    def __post_init__(self) -> None:
        for name in ("sigma_rho", "sigma_range_m", "sigma_eta_rad", "sigma_xi_rad", "sigma_v_mps", "latency_s"):
            value = getattr(self, name)
            require(value >= 0, name, f"must be >= 0 (got {value})")
        require(0 <= self.dropout_prob < 1, "dropout_prob", f"must be in [0, 1) (got {self.dropout_prob})")
        require(0 < self.rate_hz <= 1000, "rate_hz", f"must be in (0, 1000] (got {self.rate_hz})")
        require(self.latency_s <= 5, "latency_s", f"must be <= 5 s (got {self.latency_s})")


def sensor_profiles() -> dict[str, SensorProfile]:
    """The named profiles of ``configs/sensors.yaml``."""
    path = paths.configs_dir() / "sensors.yaml"
    data = read_yaml(path)
    if not isinstance(data, dict):
        raise InputError("must be a mapping of profile names", source=str(path))
    return {str(name): from_dict(SensorProfile, body, source=f"{path}: {name}") for name, body in data.items()}


def sensor_profile(name_or_profile: str | SensorProfile) -> SensorProfile:
    """Resolve a profile name (or pass a profile through)."""
    if isinstance(name_or_profile, SensorProfile):
        return name_or_profile
    profiles = sensor_profiles()
    if name_or_profile not in profiles:
        raise InputError(f"unknown sensor profile {name_or_profile!r} (known: {', '.join(sorted(profiles))})")
    return profiles[name_or_profile]


class BodyMeasurement(NamedTuple):
    """The leader as seen by the follower's sensor, in the follower's body frame (FRD)."""

    range_m: np.ndarray
    azimuth_rad: np.ndarray
    """Positive: leader to the right of the nose."""
    elevation_rad: np.ndarray
    """Positive: leader above the body x-y plane."""


def ned_to_body(vec_ned: np.ndarray, phi: np.ndarray, theta: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """Rotate NED vectors (..., 3) into the body frame of attitude (phi, theta, psi) (3-2-1 Euler, rad)."""
    cphi, sphi = np.cos(phi), np.sin(phi)
    cth, sth = np.cos(theta), np.sin(theta)
    cps, sps = np.cos(psi), np.sin(psi)
    n, e, d = vec_ned[..., 0], vec_ned[..., 1], vec_ned[..., 2]
    # rows of R_b<-n (Beard & McLain eq. 2.5 transposed)
    x = cth * cps * n + cth * sps * e - sth * d
    y = (sphi * sth * cps - cphi * sps) * n + (sphi * sth * sps + cphi * cps) * e + sphi * cth * d
    z = (cphi * sth * cps + sphi * sps) * n + (cphi * sth * sps - sphi * cps) * e + cphi * cth * d
    return np.stack([x, y, z], axis=-1)


def body_to_ned(vec_body: np.ndarray, phi: np.ndarray, theta: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """Inverse of :func:`ned_to_body`."""
    cphi, sphi = np.cos(phi), np.sin(phi)
    cth, sth = np.cos(theta), np.sin(theta)
    cps, sps = np.cos(psi), np.sin(psi)
    x, y, z = vec_body[..., 0], vec_body[..., 1], vec_body[..., 2]
    n = cth * cps * x + (sphi * sth * cps - cphi * sps) * y + (cphi * sth * cps + sphi * sps) * z
    e = cth * sps * x + (sphi * sth * sps + cphi * cps) * y + (cphi * sth * sps - sphi * cps) * z
    d = -sth * x + sphi * cth * y + cphi * cth * z
    return np.stack([n, e, d], axis=-1)


def measure_body(p_leader, p_follower, phi_f, theta_f, psi_f) -> BodyMeasurement:
    """Noise-free body-frame measurement of the leader from the follower (NED positions, m; attitude, rad)."""
    los_b = ned_to_body(np.asarray(p_leader, float) - np.asarray(p_follower, float), phi_f, theta_f, psi_f)
    horizontal = np.hypot(los_b[..., 0], los_b[..., 1])
    return BodyMeasurement(
        range_m=np.sqrt(horizontal**2 + los_b[..., 2] ** 2),
        azimuth_rad=np.arctan2(los_b[..., 1], los_b[..., 0]),
        elevation_rad=np.arctan2(-los_b[..., 2], horizontal),
    )


def body_measurement_to_los_ned(m: BodyMeasurement, phi_f, theta_f, psi_f) -> np.ndarray:
    """The LOS follower->leader in NED (..., 3) from a body measurement and the follower's attitude."""
    ce = np.cos(m.elevation_rad)
    los_b = np.stack([m.range_m * ce * np.cos(m.azimuth_rad), m.range_m * ce * np.sin(m.azimuth_rad),
                      -m.range_m * np.sin(m.elevation_rad)], axis=-1)
    return body_to_ned(los_b, phi_f, theta_f, psi_f)


def add_noise(m: BodyMeasurement, profile: SensorProfile, rng: np.random.Generator) -> BodyMeasurement:
    """Corrupt a measurement with the profile's noise. Draws 3 normals per element, always, in a fixed order."""
    shape = np.shape(m.range_m)
    n_rho, n_range, n_az = rng.standard_normal((3, *shape))
    n_el = rng.standard_normal(shape)
    rho = 1.0 / m.range_m + profile.sigma_rho * n_rho
    # Inverse-range noise can push rho through zero (r -> inf); keep it a physical range reading.
    rho = np.maximum(rho, 1e-4)
    range_m = np.maximum(1.0 / rho + profile.sigma_range_m * n_range, 0.1)
    azimuth = np.mod(m.azimuth_rad + profile.sigma_eta_rad * n_az + np.pi, 2 * np.pi) - np.pi
    elevation = np.clip(m.elevation_rad + profile.sigma_xi_rad * n_el, -np.pi / 2, np.pi / 2)
    return BodyMeasurement(range_m=range_m, azimuth_rad=azimuth, elevation_rad=elevation)


def measure_body_one(p_leader, p_follower, phi_f: float, theta_f: float, psi_f: float) -> tuple[float, float, float]:
    """:func:`measure_body` of one pair in floats: (range m, azimuth rad, elevation rad), the same
    bits. Positions are (3,) NED; the arithmetic is the array version's, operation for operation,
    and every transcendental function is numpy's (on a scalar: the same loop as on an array; the
    math module's atan2 and hypot differ from numpy's in the last bit on some inputs)."""
    n, e, d = (float(a) - float(b) for a, b in zip(p_leader, p_follower, strict=True))
    cphi, sphi = float(np.cos(phi_f)), float(np.sin(phi_f))
    cth, sth = float(np.cos(theta_f)), float(np.sin(theta_f))
    cps, sps = float(np.cos(psi_f)), float(np.sin(psi_f))
    x = cth * cps * n + cth * sps * e - sth * d
    y = (sphi * sth * cps - cphi * sps) * n + (sphi * sth * sps + cphi * cps) * e + sphi * cth * d
    z = (cphi * sth * cps + sphi * sps) * n + (cphi * sth * sps - sphi * cps) * e + cphi * cth * d
    horizontal = float(np.hypot(x, y))
    return (float(np.sqrt(horizontal * horizontal + z * z)), float(np.arctan2(y, x)),
            float(np.arctan2(-z, horizontal)))


def add_noise_one(m: tuple[float, float, float], profile: SensorProfile, rng: np.random.Generator
                  ) -> tuple[float, float, float]:
    """:func:`add_noise` of one measurement (range, azimuth, elevation) in floats: the same draws
    in the same order and the same bits."""
    range_m, azimuth_rad, elevation_rad = m
    n_rho, n_range, n_az = rng.standard_normal(3).tolist()
    n_el = float(rng.standard_normal())
    inv = 1.0 / range_m if range_m != 0.0 else math.inf  # numpy's 1/0 (the array version's)
    rho = max(inv + profile.sigma_rho * n_rho, 1e-4)
    range_m = max(1.0 / rho + profile.sigma_range_m * n_range, 0.1)
    azimuth = float(np.mod(azimuth_rad + profile.sigma_eta_rad * n_az + np.pi, 2 * np.pi)) - np.pi
    elevation = min(max(elevation_rad + profile.sigma_xi_rad * n_el, -np.pi / 2), np.pi / 2)
    return range_m, azimuth, elevation


class SensorTiming:
    """Sample-and-hold timing of a sensor on a fixed control grid (rate, latency, dropouts).

    The caller steps it once per control period ``dt_s``. A sample is taken at control step
    ``k`` when ``floor(k dt rate)`` moves on (k = 0 included), lost with ``dropout_prob``, and
    delivered ``round(latency_s / dt_s)`` steps later. :meth:`step` returns, per world, whether
    a new sample arrived now and which control step's truth it carries (-1: none yet).
    """

    def __init__(self, profile: SensorProfile, dt_s: float, n_worlds: int) -> None:
        self.profile = profile
        self.dt_s = dt_s
        self.delay_steps = int(round(profile.latency_s / dt_s))
        self.history = self.delay_steps + 1
        self.n = n_worlds
        self._cols = np.arange(n_worlds)
        self.step_index = np.zeros(n_worlds, dtype=np.int64)
        self.taken = np.zeros((self.history, n_worlds), dtype=bool)  # ring: kept sample taken at step k
        self.delivered_step = np.full(n_worlds, -1, dtype=np.int64)

    def reset(self, mask: np.ndarray) -> None:
        """Restart the worlds in ``mask`` (bool, (N,)) at control step 0."""
        self.step_index[mask] = 0
        self.taken[:, mask] = False
        self.delivered_step[mask] = -1

    def step(self, rng: np.random.Generator, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Advance one control step (only the worlds in ``mask``, default all); returns (arrived
        mask, delivered control-step index). A world left out does not move: it arrives at nothing.

        Draws one uniform per world per call, whatever the profile and the mask, so the random
        stream does not depend on them.
        """
        k = self.step_index
        samples_per_step = self.dt_s * self.profile.rate_hz
        due = (k == 0) | (np.floor(k * samples_per_step + 1e-9) > np.floor((k - 1) * samples_per_step + 1e-9))
        keep = rng.random(self.n) >= self.profile.dropout_prob
        cols = self._cols if mask is None else self._cols[mask]
        self.taken[k[cols] % self.history, cols] = (due & keep)[cols]
        source = k - self.delay_steps
        arrived = (source >= 0) & self.taken[np.maximum(source, 0) % self.history, self._cols]
        if mask is not None:
            arrived &= mask
        self.delivered_step = np.where(arrived, source, self.delivered_step)
        self.step_index = k + (1 if mask is None else mask.astype(np.int64))
        return arrived, self.delivered_step

    def step_one(self, rng: np.random.Generator) -> int | None:
        """:meth:`step` of a single world (``n_worlds`` 1, no mask) in scalars: the control step
        whose sample arrives now, or None. The same draw and the same state afterwards."""
        k = int(self.step_index[0])
        samples_per_step = self.dt_s * self.profile.rate_hz
        due = k == 0 or math.floor(k * samples_per_step + 1e-9) > math.floor((k - 1) * samples_per_step + 1e-9)
        keep = float(rng.random()) >= self.profile.dropout_prob
        self.taken[k % self.history, 0] = due and keep
        source = k - self.delay_steps
        arrived = source >= 0 and bool(self.taken[max(source, 0) % self.history, 0])
        if arrived:
            self.delivered_step[0] = source
        self.step_index[0] = k + 1
        return source if arrived else None


class MeasuredRelative(NamedTuple):
    """Relative state reconstructed from one body-frame measurement (no filtering)."""

    r: np.ndarray
    eta_l: np.ndarray
    eta_f: np.ndarray
    xi_f: np.ndarray


def measurement_to_relative(m: BodyMeasurement, phi_f, theta_f, psi_f, heading_l, course_f=None) -> MeasuredRelative:
    """Invert a body measurement into (r, eta_l, eta_f, xi_f) with the follower's attitude and the
    leader's broadcast heading (rad). GPS-free: only the follower's own attitude is used.

    The SPEC's azimuths are taken against the airspeed directions: ``heading_l`` should be the
    leader's course and ``course_f`` the follower's (default: its heading ``psi_f``, which also
    rotates the body frame); a heading differs from the course by the bank-tilted angle of
    attack (:func:`formation_bridge.physics.relative.course_offset`) and the sideslip.
    """
    los = body_measurement_to_los_ned(m, phi_f, theta_f, psi_f)  # follower -> leader
    bearing_to_leader = np.arctan2(los[..., 1], los[..., 0])
    horizontal = np.hypot(los[..., 0], los[..., 1])
    two_pi = 2 * np.pi
    return MeasuredRelative(
        r=np.asarray(m.range_m, dtype=float),
        eta_l=np.mod(bearing_to_leader + np.pi - heading_l, two_pi),
        eta_f=np.mod(bearing_to_leader - (psi_f if course_f is None else course_f), two_pi),
        xi_f=np.arctan2(-los[..., 2], horizontal),
    )
