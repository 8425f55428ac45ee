"""Inner-loop autopilot: what a flight controller offers a companion computer.

Setpoints (:class:`Setpoints`): roll angle, airspeed, altitude (held where it was when none is
given) and optionally a climb rate (the leader's programme). The law, by successive loop
closure (Beard & McLain 2012, ch. 6; the structure of ArduPlane's roll/pitch/TECS loops):

- roll:      aileron = s * (kp_roll * (phi_c - phi) + ki_roll * int(phi_c - phi) - kd_roll * p)
- altitude:  hdot_c = climb_c + k_alt * (h_ref - h), clipped to the envelope's climb/sink
             rates; the altitude reference h_ref integrates climb_c, so a climb command flies
             a ramp. gamma_c = asin(hdot_c / V).
- pitch:     theta_c = gamma_c + kp_gamma * (gamma_c - gamma) + theta_int,
             theta_int += ki_gamma * (gamma_c - gamma) dt  (learns the trim angle of attack).
             elevator = -s * (kp_pitch * (theta_c - theta) - kd_pitch * (q - q_turn)),
             q_turn = g/V sin(phi) tan(phi) is the pitch rate of a level turn (turn
             compensation: the damper must not resist it), and a feed-forward
             k_turn_elevator * (1/cos(phi) - 1) for the extra angle of attack of a turn.
- airspeed:  throttle = thr_int + kp_speed * (V_c - V), thr_int += ki_speed * (V_c - V) dt,
             with conditional integration (anti-windup) and the result clipped to [0, 1].
- yaw:       rudder = k_ay * ay + rud_int + kd_yaw * (r - r_turn), rud_int += ki_ay * ay dt,
             r_turn = g/V sin(phi): drives the lateral specific force ay to zero, i.e. a
             coordinated turn in which lift alone turns the aircraft.

s = (speed_scaling_mps / V)^2, clipped to [0.25, 4]: surface effectiveness grows with dynamic
pressure (ArduPlane's airspeed scaling). Signs follow JSBSim: + aileron rolls right,
+ elevator pitches nose down, + rudder yaws nose left.

Setpoints are clamped to the airframe's :class:`~formation_bridge.physics.airframe.Envelope`: airspeed
to [airspeed_min_mps, airspeed_max_mps], roll to +-bank_limit_rad(V) at the measured airspeed,
climb rate to the climb/sink limits.

Functional core: ``update(state, measurements, setpoints, gains, envelope, dt) -> (state, cmds)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

from formation_bridge.config import load_yaml, require
from formation_bridge.physics.airframe import G_MPS2, Envelope, airframe_dir


class SurfaceCmds(NamedTuple):
    """Normalised commands: surfaces in [-1, 1] (signs as in the property catalogue), throttle [0, 1]."""

    aileron: float = 0.0
    elevator: float = 0.0
    rudder: float = 0.0
    throttle: float = 0.0


class Measurements(NamedTuple):
    """What a flight controller knows about its own aircraft (IMU, air data, baro), per step."""

    phi_rad: float
    theta_rad: float
    p_rad_s: float
    q_rad_s: float
    r_rad_s: float
    airspeed_mps: float
    altitude_m: float
    """Altitude above the WGS-84 ellipsoid, m."""
    climb_rate_mps: float
    """-v_down, m/s."""
    ay_mps2: float
    """Lateral specific force at the CG, m/s^2, + right (zero in a coordinated turn)."""


@dataclass(frozen=True)
class Gains:
    """Autopilot gains; surface commands are normalised ([-1, 1]), angles in rad."""

    speed_scaling_mps: float = 20.0
    """Airspeed at which the surface gains below apply; scaled by (this / V)^2 elsewhere."""
    kp_roll: float = 5.0
    """Aileron per rad of roll error."""
    ki_roll: float = 0.3
    """Aileron per rad*s of integrated roll error (cancels the rolling moments of a turn)."""
    kd_roll: float = 0.6
    """Aileron per rad/s of roll rate (damping)."""
    roll_int_max: float = 0.3
    """Largest |aileron| from the roll integrator."""
    k_alt_per_s: float = 0.4
    """Climb-rate command (m/s) per m of altitude error."""
    kp_gamma: float = 1.0
    """Pitch command (rad) per rad of flight-path-angle error."""
    ki_gamma_per_s: float = 0.8
    """Pitch-integrator rate (rad/s) per rad of flight-path-angle error."""
    theta_int_init_rad: float = 0.1
    """Initial pitch-integrator value: a trim angle-of-attack guess."""
    theta_max_rad: float = 0.45
    """Pitch command limit, rad."""
    kp_pitch: float = 3.0
    """Elevator per rad of pitch error."""
    kd_pitch: float = 0.6
    """Elevator per rad/s of pitch rate (short-period damping)."""
    k_turn_elevator: float = 0.35
    """Elevator feed-forward (nose up) per unit of (1/cos(phi) - 1), the extra load factor of a
    level turn, at the scaling speed: the extra angle of attack a turn needs."""
    kp_speed: float = 0.3
    """Throttle per m/s of airspeed error."""
    ki_speed_per_s: float = 0.15
    """Throttle-integrator rate per m/s of airspeed error."""
    throttle_init: float = 0.3
    """Initial throttle-integrator value (trim throttle guess)."""
    k_ay: float = 0.05
    """Rudder per m/s^2 of lateral specific force."""
    ki_ay_per_s: float = 0.3
    """Rudder-integrator rate per m/s^2 of lateral specific force."""
    kd_yaw: float = 0.3
    """Rudder per rad/s of yaw rate in excess of the coordinated-turn rate (yaw damper)."""
    rudder_int_max: float = 0.8
    """Largest |rudder| from the rudder integrator."""

    def __post_init__(self) -> None:
        require(self.speed_scaling_mps > 0, "speed_scaling_mps", "must be > 0")
        for name in ("kp_roll", "ki_roll", "kd_roll", "roll_int_max", "k_alt_per_s", "kp_gamma",
                     "ki_gamma_per_s", "theta_max_rad", "kp_pitch", "kd_pitch", "k_turn_elevator", "kp_speed",
                     "ki_speed_per_s", "k_ay", "ki_ay_per_s", "kd_yaw", "rudder_int_max"):
            value = getattr(self, name)
            require(value >= 0, name, f"must be >= 0 (got {value})")
        require(0 <= self.throttle_init <= 1, "throttle_init", "must be in [0, 1]")


def load_gains(name_or_dir: str | Path | None = None) -> Gains:
    """``autopilot.yaml`` of a project airframe (by name) or of any directory; defaults if absent."""
    path = airframe_dir(name_or_dir) / "autopilot.yaml"
    return load_yaml(Gains, path) if path.is_file() else Gains()


class Setpoints(NamedTuple):
    """What the companion computer asks for. None: hold (altitude) or not used (climb rate)."""

    roll_rad: float = 0.0
    airspeed_mps: float = 20.0
    altitude_m: float | None = None
    """Altitude to hold (m above the ellipsoid); None: hold the altitude reference."""
    climb_rate_mps: float | None = None
    """Climb rate (m/s, + up); the altitude reference then moves at this rate."""


class AutopilotState(NamedTuple):
    """Integrators and the altitude reference."""

    roll_int: float
    theta_int: float
    throttle_int: float
    rudder_int: float
    altitude_ref_m: float


def initial_state(meas: Measurements, gains: Gains) -> AutopilotState:
    """Integrators at their trim guesses; altitude reference = current altitude."""
    return AutopilotState(0.0, gains.theta_int_init_rad, gains.throttle_init, 0.0, meas.altitude_m)


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else (hi if x > hi else x)


def bank_limit_rad(envelope: Envelope, airspeed_mps: float) -> float:
    """Scalar :meth:`Envelope.bank_limit_rad` (same formula; ~20x faster than the numpy one)."""
    v = max(airspeed_mps, 1e-6)
    cos_min = _clip(max((envelope.stall_margin * envelope.stall_mps / v) ** 2, 1.0 / envelope.load_factor_max),
                    0.0, 1.0)
    return min(math.radians(envelope.roll_limit_deg), math.acos(cos_min))


def clamp_setpoints(sp: Setpoints, envelope: Envelope, airspeed_mps: float) -> Setpoints:
    """Setpoints limited to the envelope (airspeed range, bank limit at the current airspeed)."""
    v_c = _clip(sp.airspeed_mps, envelope.airspeed_min_mps, envelope.airspeed_max_mps)
    phi_max = bank_limit_rad(envelope, airspeed_mps)
    climb = sp.climb_rate_mps
    if climb is not None:
        climb = _clip(climb, -envelope.sink_rate_max_mps, envelope.climb_rate_max_mps)
    return Setpoints(_clip(sp.roll_rad, -phi_max, phi_max), v_c, sp.altitude_m, climb)


def update(state: AutopilotState, meas: Measurements, sp: Setpoints, gains: Gains, envelope: Envelope,
           dt_s: float) -> tuple[AutopilotState, SurfaceCmds]:
    """One control step: new integrator state and normalised surface commands.

    ``sp`` is clamped to ``envelope`` first. ``dt_s`` is the control period (s).
    """
    g = gains
    v = max(meas.airspeed_mps, 1.0)
    sp = clamp_setpoints(sp, envelope, v)
    scale = _clip((g.speed_scaling_mps / v) ** 2, 0.25, 4.0)
    phi = meas.phi_rad
    cos_phi = max(math.cos(phi), 0.2)

    # Roll hold -> aileron.
    e_phi = sp.roll_rad - phi
    roll_int = _clip(state.roll_int + g.ki_roll * e_phi * dt_s * scale, -g.roll_int_max, g.roll_int_max)
    aileron = scale * (g.kp_roll * e_phi - g.kd_roll * meas.p_rad_s) + roll_int

    # Altitude (or climb rate) -> flight-path angle -> pitch -> elevator.
    h_ref = state.altitude_ref_m
    climb_ff = 0.0
    if sp.altitude_m is not None:
        h_ref = sp.altitude_m
    if sp.climb_rate_mps is not None:
        climb_ff = sp.climb_rate_mps
        h_ref += climb_ff * dt_s
    hdot_c = _clip(climb_ff + g.k_alt_per_s * (h_ref - meas.altitude_m),
                   -envelope.sink_rate_max_mps, envelope.climb_rate_max_mps)
    gamma_c = math.asin(_clip(hdot_c / v, -0.5, 0.5))
    gamma = math.asin(_clip(meas.climb_rate_mps / v, -1.0, 1.0))
    e_gamma = gamma_c - gamma
    theta_int = _clip(state.theta_int + g.ki_gamma_per_s * e_gamma * dt_s, -g.theta_max_rad, g.theta_max_rad)
    theta_c = _clip(gamma_c + g.kp_gamma * e_gamma + theta_int, -g.theta_max_rad, g.theta_max_rad)
    q_turn = G_MPS2 / v * math.sin(phi) * math.sin(phi) / cos_phi
    elevator = -scale * (g.kp_pitch * (theta_c - meas.theta_rad) - g.kd_pitch * (meas.q_rad_s - q_turn)
                         + g.k_turn_elevator * (1.0 / cos_phi - 1.0))

    # Airspeed -> throttle (PI, conditional integration).
    e_v = sp.airspeed_mps - meas.airspeed_mps
    thr_unsat = state.throttle_int + g.kp_speed * e_v
    throttle_int = state.throttle_int
    if not ((thr_unsat >= 1.0 and e_v > 0) or (thr_unsat <= 0.0 and e_v < 0)):
        throttle_int = _clip(throttle_int + g.ki_speed_per_s * e_v * dt_s, 0.0, 1.0)
    throttle = _clip(throttle_int + g.kp_speed * e_v, 0.0, 1.0)

    # Coordination: lateral specific force -> rudder, plus a yaw damper.
    r_turn = G_MPS2 / v * math.sin(phi)
    rudder_int = _clip(state.rudder_int + g.ki_ay_per_s * meas.ay_mps2 * dt_s * scale,
                       -g.rudder_int_max, g.rudder_int_max)
    rudder = scale * (g.k_ay * meas.ay_mps2 + g.kd_yaw * (meas.r_rad_s - r_turn)) + rudder_int

    new_state = AutopilotState(roll_int, theta_int, throttle_int, rudder_int,
                               h_ref if sp.altitude_m is None else sp.altitude_m)
    cmds = SurfaceCmds(_clip(aileron, -1.0, 1.0), _clip(elevator, -1.0, 1.0), _clip(rudder, -1.0, 1.0), throttle)
    return new_state, cmds
