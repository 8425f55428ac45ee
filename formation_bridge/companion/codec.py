"""The MAVLink profile of formation_bridge: every message we send or read, packed and unpacked here.

Pure functions: builders take SI values (radians, metres, m/s, seconds) and return pymavlink
message objects; decoders take received message objects and return named tuples in SI units.
No sockets, clocks or files: the links (:mod:`formation_bridge.companion.bridge`,
:mod:`formation_bridge.sim.flight_controller`) own those and call ``conn.mav.send(msg)`` / :func:`pack`.
A builder never encodes NaN or inf: it raises :class:`NonFiniteFieldError` naming the field.

``MAVLINK20=1`` is set before pymavlink is imported (else mavutil links start as MAVLink 1).
docs/mavlink.md lists every message, field, sign convention and rate, and what we honour of
ArduPlane's GUIDED semantics (``ArduPlane/GCS_Mavlink.cpp`` ``handle_set_attitude_target``,
``handle_command_int_guided_slew_commands``).
"""

from __future__ import annotations

import math
import os
import struct
import sys

os.environ["MAVLINK20"] = "1"  # before any pymavlink import (mavutil reads it at import)

from typing import NamedTuple  # noqa: E402

from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

# -- identities -------------------------------------------------------------------------------------

FOLLOWER_SYSID = 1
LEADER_SYSID = 2
AUTOPILOT_COMPONENT = mavlink.MAV_COMP_ID_AUTOPILOT1  # 1
ONBOARD_COMPUTER_COMPONENT = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER  # 191: the bridge
SENSOR_COMPONENT = mavlink.MAV_COMP_ID_CAMERA  # 100: the relative sensor (LiDAR / stereo camera)
GCS_SYSID = 255

# -- ArduPlane custom modes (ArduPlane/mode.h) --------------------------------------------------------

MODE_MANUAL = 0
MODE_CIRCLE = 1
MODE_FBWA = 5
MODE_AUTO = 10
MODE_RTL = 11
MODE_LOITER = 12
MODE_GUIDED = 15
MODE_INITIALISING = 16
MODE_NAMES = {MODE_MANUAL: "MANUAL", MODE_CIRCLE: "CIRCLE", MODE_FBWA: "FBWA", MODE_AUTO: "AUTO", MODE_RTL: "RTL",
              MODE_LOITER: "LOITER", MODE_GUIDED: "GUIDED", MODE_INITIALISING: "INITIALISING"}

AIRSPEED_TARGET_MODES = frozenset({MODE_CIRCLE, 6, 7, MODE_AUTO, MODE_RTL, MODE_LOITER, 13, 14, MODE_GUIDED})
"""ArduPlane modes whose throttle flies an airspeed target (TECS): CIRCLE, FBWB 6, CRUISE 7, AUTO,
RTL, LOITER, TAKEOFF 13, AVOID_ADSB 14, GUIDED. In MANUAL, FBWA, STABILIZE, ACRO... the pilot's
stick sets the throttle, and NAV_CONTROLLER_OUTPUT's aspd_error is no target being flown."""

TYPE_MASK_ROLL_ONLY = 198
"""SET_ATTITUDE_TARGET type_mask: ignore attitude (bit 7), throttle (6), pitch rate (1) and yaw
rate (2). ArduPlane inverts the mask and, with the attitude "ignored", reads the rate bits as a
selection of Euler angles from q: 198 forces roll only (pitch and throttle stay with TECS)."""

SPEED_TYPE_AIRSPEED = 0
MIN_MESSAGE_INTERVAL_US = 25_000
"""ArduPlane 4.6+ refuses SET_MESSAGE_INTERVAL below 25 ms (40 Hz) at its 50 Hz loop."""

MSG_ID_HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT
MSG_ID_SYS_STATUS = mavlink.MAVLINK_MSG_ID_SYS_STATUS
MSG_ID_ATTITUDE = mavlink.MAVLINK_MSG_ID_ATTITUDE
MSG_ID_VFR_HUD = mavlink.MAVLINK_MSG_ID_VFR_HUD
MSG_ID_NAV_CONTROLLER_OUTPUT = mavlink.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT
MSG_ID_SET_MODE = mavlink.MAVLINK_MSG_ID_SET_MODE

RESULT_ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
RESULT_DENIED = mavlink.MAV_RESULT_DENIED
RESULT_UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
RESULT_FAILED = mavlink.MAV_RESULT_FAILED
RESULT_NAMES = {mavlink.MAV_RESULT_ACCEPTED: "ACCEPTED",
                mavlink.MAV_RESULT_TEMPORARILY_REJECTED: "TEMPORARILY_REJECTED",
                mavlink.MAV_RESULT_DENIED: "DENIED", mavlink.MAV_RESULT_UNSUPPORTED: "UNSUPPORTED",
                mavlink.MAV_RESULT_FAILED: "FAILED"}

_U32 = 2**32 - 1


FLOAT32_MAX = 3.4028234663852886e38
"""The largest finite float32: MAVLink's float fields cannot carry more (pymavlink raises OverflowError)."""


class NonFiniteFieldError(ValueError):
    """A builder was given NaN, inf or a value beyond float32 for a field; nothing was encoded."""


def wire_finite(value: float) -> bool:
    """Finite and representable in a MAVLink float (float32) field."""
    return math.isfinite(value) and abs(value) <= FLOAT32_MAX


def _finite(message: str, **fields: float) -> None:
    for name, value in fields.items():
        if not wire_finite(value):
            raise NonFiniteFieldError(f"{message}.{name} is {value!r}: NaN/inf (or a value beyond float32, which "
                                      "would be inf on the wire) is never encoded")


def _ms(t_s: float) -> int:
    """Seconds -> uint32 milliseconds (time_boot_ms)."""
    _finite("time", t_s=t_s)
    return int(round(t_s * 1000.0)) & _U32


def _us(t_s: float) -> int:
    _finite("time", t_s=t_s)
    return max(0, int(round(t_s * 1e6)))


# -- quaternions (w, x, y, z), body FRD relative to NED -------------------------------------------


def roll_quaternion(roll_rad: float) -> tuple[float, float, float, float]:
    """The attitude (roll, 0, 0): q = (cos(phi/2), sin(phi/2), 0, 0). + roll = right wing down."""
    h = 0.5 * roll_rad
    return (math.cos(h), math.sin(h), 0.0, 0.0)


def quaternion_to_euler(q) -> tuple[float, float, float]:
    """(roll, pitch, yaw) rad, 3-2-1, of a quaternion (w, x, y, z) (what ArduPilot's Quaternion::get_euler_* return)."""
    w, x, y, z = (float(v) for v in q)
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


# -- builders: what the bridge sends ------------------------------------------------------------------


def heartbeat_companion(mav_type: int = mavlink.MAV_TYPE_ONBOARD_CONTROLLER) -> mavlink.MAVLink_message:
    """HEARTBEAT of the bridge (component 191) or of a GCS (``mav_type=MAV_TYPE_GCS``)."""
    return mavlink.MAVLink_heartbeat_message(mav_type, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                             mavlink.MAV_STATE_ACTIVE, 3)


def set_attitude_target_roll(t_s: float, target_system: int, roll_rad: float,
                             target_component: int = AUTOPILOT_COMPONENT) -> mavlink.MAVLink_message:
    """SET_ATTITUDE_TARGET, type_mask 198: roll only from q = roll_quaternion(roll_rad).

    ``t_s`` (s) goes to time_boot_ms: the bridge stamps a setpoint with the autopilot time of
    the telemetry it answers. Body rates and thrust are zero (ignored under mask 198).
    """
    _finite("SET_ATTITUDE_TARGET", roll_rad=roll_rad)
    return mavlink.MAVLink_set_attitude_target_message(_ms(t_s), target_system, target_component,
                                                       TYPE_MASK_ROLL_ONLY, roll_quaternion(roll_rad),
                                                       0.0, 0.0, 0.0, 0.0)


def change_speed(target_system: int, airspeed_mps: float, accel_mps2: float = 0.0,
                 target_component: int = AUTOPILOT_COMPONENT) -> mavlink.MAVLink_message:
    """COMMAND_INT MAV_CMD_GUIDED_CHANGE_SPEED (43000): param1 0 = airspeed, param2 m/s, param3
    acceleration m/s^2 (0 = as fast as possible). GUIDED only; DENIED outside AIRSPEED_MIN/MAX."""
    _finite("GUIDED_CHANGE_SPEED", airspeed_mps=airspeed_mps, accel_mps2=accel_mps2)
    return mavlink.MAVLink_command_int_message(target_system, target_component, mavlink.MAV_FRAME_GLOBAL,
                                               mavlink.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0,
                                               float(SPEED_TYPE_AIRSPEED), airspeed_mps, accel_mps2, 0.0, 0, 0, 0.0)


def change_altitude(target_system: int, altitude_amsl_m: float, climb_rate_mps: float = 0.0,
                    frame: int = mavlink.MAV_FRAME_GLOBAL,
                    target_component: int = AUTOPILOT_COMPONENT) -> mavlink.MAVLink_message:
    """COMMAND_INT MAV_CMD_GUIDED_CHANGE_ALTITUDE (43001): altitude in z (m; MAV_FRAME_GLOBAL =
    above mean sea level, the VFR_HUD alt datum; MAV_FRAME_GLOBAL_RELATIVE_ALT = above home),
    param3 climb rate m/s (0 = as fast as possible)."""
    _finite("GUIDED_CHANGE_ALTITUDE", altitude_amsl_m=altitude_amsl_m, climb_rate_mps=climb_rate_mps)
    return mavlink.MAVLink_command_int_message(target_system, target_component, frame,
                                               mavlink.MAV_CMD_GUIDED_CHANGE_ALTITUDE, 0, 0,
                                               0.0, 0.0, climb_rate_mps, 0.0, 0, 0, altitude_amsl_m)


def _command_long(target_system: int, command: int, params: tuple[float, ...],
                  target_component: int = AUTOPILOT_COMPONENT) -> mavlink.MAVLink_message:
    p = (tuple(float(v) for v in params) + (0.0,) * 7)[:7]
    _finite(f"COMMAND_LONG({command})", **{f"param{i + 1}": v for i, v in enumerate(p)})
    return mavlink.MAVLink_command_long_message(target_system, target_component, command, 0, *p)


def set_message_interval(target_system: int, message_id: int, interval_s: float,
                         target_component: int = AUTOPILOT_COMPONENT) -> mavlink.MAVLink_message:
    """COMMAND_LONG MAV_CMD_SET_MESSAGE_INTERVAL: param1 message id, param2 interval in µs
    (-1 disables the stream, 0 restores the default). Acknowledged with COMMAND_ACK."""
    _finite("SET_MESSAGE_INTERVAL", interval_s=interval_s)
    interval_us = -1.0 if interval_s < 0 else float(round(interval_s * 1e6))
    return _command_long(target_system, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (message_id, interval_us),
                         target_component)


def do_set_mode(target_system: int, custom_mode: int,
                target_component: int = AUTOPILOT_COMPONENT) -> mavlink.MAVLink_message:
    """COMMAND_LONG MAV_CMD_DO_SET_MODE: param1 MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 the ArduPlane mode."""
    return _command_long(target_system, mavlink.MAV_CMD_DO_SET_MODE,
                         (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode), target_component)


def set_mode(target_system: int, custom_mode: int) -> mavlink.MAVLink_message:
    """SET_MODE (the message; ArduPilot acknowledges it with COMMAND_ACK command = 11)."""
    return mavlink.MAVLink_set_mode_message(target_system, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode)


def arm(target_system: int, armed: bool = True, force: bool = False,
        target_component: int = AUTOPILOT_COMPONENT) -> mavlink.MAVLink_message:
    """COMMAND_LONG MAV_CMD_COMPONENT_ARM_DISARM: param1 1 arm / 0 disarm, param2 21196 = force."""
    return _command_long(target_system, mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                         (1.0 if armed else 0.0, 21196.0 if force else 0.0), target_component)


def timesync(tc1_ns: int, ts1_ns: int) -> mavlink.MAVLink_message:
    """TIMESYNC: a request has tc1 = 0 and ts1 = the sender's time (ns); the answer carries tc1 =
    the responder's time and echoes ts1. The simulated FC's lockstep barrier (docs/mavlink.md)."""
    return mavlink.MAVLink_timesync_message(int(tc1_ns), int(ts1_ns))


# -- builders: what the simulated flight controllers and sensor send ----------------------------------


def heartbeat_autopilot(custom_mode: int, armed: bool) -> mavlink.MAVLink_message:
    """HEARTBEAT of an ArduPlane: MAV_TYPE_FIXED_WING, MAV_AUTOPILOT_ARDUPILOTMEGA, custom_mode, armed flag."""
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
    if custom_mode in (MODE_GUIDED, MODE_AUTO, MODE_RTL, MODE_LOITER, MODE_CIRCLE):
        base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    if custom_mode in (MODE_AUTO, MODE_RTL, MODE_LOITER, MODE_CIRCLE, MODE_GUIDED):
        base |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED
    if armed:
        base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                             base, custom_mode, mavlink.MAV_STATE_ACTIVE, 3)


def attitude(t_s: float, roll_rad: float, pitch_rad: float, yaw_rad: float, p_rad_s: float = 0.0,
             q_rad_s: float = 0.0, r_rad_s: float = 0.0) -> mavlink.MAVLink_message:
    """ATTITUDE: Euler angles (rad; yaw wrapped to (-pi, pi] as ArduPilot sends it) and body rates (rad/s)."""
    _finite("ATTITUDE", roll_rad=roll_rad, pitch_rad=pitch_rad, yaw_rad=yaw_rad, p_rad_s=p_rad_s,
            q_rad_s=q_rad_s, r_rad_s=r_rad_s)
    yaw = math.atan2(math.sin(yaw_rad), math.cos(yaw_rad))
    return mavlink.MAVLink_attitude_message(_ms(t_s), roll_rad, pitch_rad, yaw, p_rad_s, q_rad_s, r_rad_s)


def vfr_hud(airspeed_mps: float, groundspeed_mps: float, heading_rad: float, throttle: float,
            altitude_amsl_m: float, climb_mps: float) -> mavlink.MAVLink_message:
    """VFR_HUD: airspeed, groundspeed (m/s), heading (integer deg 0-359), throttle (0-1 -> %),
    altitude (m AMSL), climb rate (m/s, + up)."""
    _finite("VFR_HUD", airspeed_mps=airspeed_mps, groundspeed_mps=groundspeed_mps, heading_rad=heading_rad,
            throttle=throttle, altitude_amsl_m=altitude_amsl_m, climb_mps=climb_mps)
    heading_deg = int(round(math.degrees(heading_rad))) % 360
    return mavlink.MAVLink_vfr_hud_message(airspeed_mps, groundspeed_mps, heading_deg,
                                           int(round(100.0 * min(max(throttle, 0.0), 1.0))),
                                           altitude_amsl_m, climb_mps)


_SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | mavlink.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION
            | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mavlink.MAV_SYS_STATUS_AHRS)
"""What the simulated ArduPlane reports present, enabled and healthy (no GPS: GPS-denied)."""


def sys_status(load: float = 0.2, voltage_v: float = 16.0, battery_remaining_pct: int = -1) -> mavlink.MAVLink_message:
    """SYS_STATUS: the sensor bits of :data:`_SENSORS`, load (0-1 -> per mille), battery voltage (V -> mV)."""
    _finite("SYS_STATUS", load=load, voltage_v=voltage_v)
    return mavlink.MAVLink_sys_status_message(_SENSORS, _SENSORS, _SENSORS, int(round(1000 * min(max(load, 0), 1))),
                                              int(round(voltage_v * 1000)), -1, int(battery_remaining_pct),
                                              0, 0, 0, 0, 0, 0)


def nav_controller_output(nav_roll_rad: float, nav_pitch_rad: float, nav_bearing_rad: float,
                          target_bearing_rad: float, wp_dist_m: float, alt_error_m: float,
                          aspd_error_mps: float, xtrack_error_m: float = 0.0) -> mavlink.MAVLink_message:
    """NAV_CONTROLLER_OUTPUT as ArduPlane sends it: commanded roll/pitch (rad -> deg: the forced
    roll when an override holds, which confirms it took), bearings (rad -> integer deg), distances
    (m), alt error (m), and the airspeed error, target minus actual, given in m/s and put on the
    wire in **cm/s** (ArduPlane's ``airspeed_error * 100``, "incorrect units; see PR#7933", where
    the message definition says m/s: :data:`ARDUPILOT_ASPD_ERROR_PER_MPS`)."""
    _finite("NAV_CONTROLLER_OUTPUT", nav_roll_rad=nav_roll_rad, nav_pitch_rad=nav_pitch_rad,
            nav_bearing_rad=nav_bearing_rad, target_bearing_rad=target_bearing_rad, wp_dist_m=wp_dist_m,
            alt_error_m=alt_error_m, aspd_error_mps=aspd_error_mps, xtrack_error_m=xtrack_error_m)

    def deg(a: float) -> int:
        return int(round(math.degrees(math.atan2(math.sin(a), math.cos(a)))))

    return mavlink.MAVLink_nav_controller_output_message(
        math.degrees(nav_roll_rad), math.degrees(nav_pitch_rad), deg(nav_bearing_rad), deg(target_bearing_rad),
        int(min(max(round(wp_dist_m), 0), 65535)), alt_error_m, aspd_error_mps * ARDUPILOT_ASPD_ERROR_PER_MPS,
        xtrack_error_m)


ARDUPILOT_ASPD_ERROR_PER_MPS = 100.0
"""NAV_CONTROLLER_OUTPUT.aspd_error units per m/s as ArduPlane sends it (cm/s)."""


def decode_aspd_error(msg) -> float:
    """An ArduPlane's NAV_CONTROLLER_OUTPUT airspeed error (target minus actual), m/s (its cm/s divided out)."""
    return float(msg.aspd_error) / ARDUPILOT_ASPD_ERROR_PER_MPS


# -- the leader's intent: its next manoeuvre, as NAMED_VALUE_FLOATs (docs/mavlink.md, "The leader's intent")

INTENT_T_NEXT, INTENT_ROLL, INTENT_AIRSPEED, INTENT_CLIMB = "FB_TNEXT", "FB_NROLL", "FB_NASPD", "FB_NCLMB"
INTENT_NAMES = (INTENT_T_NEXT, INTENT_ROLL, INTENT_AIRSPEED, INTENT_CLIMB)
"""One intent broadcast: four NAMED_VALUE_FLOATs with the same time_boot_ms (the leader's clock):
the time (s) from that time to the start of its next segment, that segment's bank (deg on the wire,
+ right), airspeed (m/s) and climb rate (m/s, + up)."""
INTENT_RANGES = {INTENT_T_NEXT: (0.0, 3600.0), INTENT_ROLL: (-89.0, 89.0), INTENT_AIRSPEED: (1.0, 100.0),
                 INTENT_CLIMB: (-50.0, 50.0)}
"""The values accepted, per name, in the wire's units (closed intervals); anything else is refused."""


def intent_messages(t_s: float, t_next_s: float, roll_rad: float, airspeed_mps: float,
                    climb_mps: float) -> list[mavlink.MAVLink_message]:
    """The four NAMED_VALUE_FLOATs of one intent broadcast at the leader's time ``t_s``."""
    _finite("NAMED_VALUE_FLOAT", t_s=t_s, t_next_s=t_next_s, roll_rad=roll_rad, airspeed_mps=airspeed_mps,
            climb_mps=climb_mps)
    ms = _ms(t_s)
    values = (t_next_s, math.degrees(roll_rad), airspeed_mps, climb_mps)
    return [mavlink.MAVLink_named_value_float_message(ms, name.encode("ascii"), float(v))
            for name, v in zip(INTENT_NAMES, values, strict=True)]


def decode_intent_value(msg) -> tuple[int, str, float] | None:
    """(time_boot_ms, name, value in SI units: s, rad, m/s, m/s) of one intent NAMED_VALUE_FLOAT; None for
    another name, or a value that is not finite or outside :data:`INTENT_RANGES`."""
    name = msg.name.decode("ascii", "replace") if isinstance(msg.name, bytes) else str(msg.name)
    name = name.rstrip("\x00")
    limits = INTENT_RANGES.get(name)
    value = float(msg.value)
    if limits is None or not (math.isfinite(value) and limits[0] <= value <= limits[1]):
        return None
    return int(msg.time_boot_ms), name, math.radians(value) if name == INTENT_ROLL else value


def command_ack(command: int, result: int, target_system: int = 0, target_component: int = 0
                ) -> mavlink.MAVLink_message:
    """COMMAND_ACK: the command id (or 11 for a SET_MODE message) and MAV_RESULT."""
    return mavlink.MAVLink_command_ack_message(command, result, 0, 0, target_system, target_component)


def param_request_read(target_system: int, name: str,
                       target_component: int = AUTOPILOT_COMPONENT) -> mavlink.MAVLink_message:
    """PARAM_REQUEST_READ of one parameter by name (param_index -1). ArduPilot answers with a
    PARAM_VALUE, or not at all for a name it does not know (``GCS_Param.cpp``)."""
    return mavlink.MAVLink_param_request_read_message(target_system, target_component, name.encode(), -1)


def param_value(name: str, value: float, index: int = 0, count: int = 1) -> mavlink.MAVLink_message:
    """PARAM_VALUE (REAL32), as an autopilot answers a PARAM_REQUEST_READ or a PARAM_SET."""
    return mavlink.MAVLink_param_value_message(name.encode(), float(value), mavlink.MAV_PARAM_TYPE_REAL32,
                                               count, index)


def decode_param_value(msg) -> tuple[str, float]:
    """A PARAM_VALUE's (name, value); the name without its NUL padding."""
    name = msg.param_id.decode(errors="replace") if isinstance(msg.param_id, bytes) else str(msg.param_id)
    return name.rstrip("\x00"), float(msg.param_value)


def decode_param_request_read(msg) -> str:
    """The name a PARAM_REQUEST_READ asks for."""
    name = msg.param_id.decode(errors="replace") if isinstance(msg.param_id, bytes) else str(msg.param_id)
    return name.rstrip("\x00")


def landing_target_body_frd(t_sample_s: float, range_m: float, azimuth_rad: float,
                            elevation_rad: float) -> mavlink.MAVLink_message:
    """LANDING_TARGET in MAV_FRAME_BODY_FRD from a range/azimuth/elevation fix of the leader.

    ``time_usec`` = the *sample* time (µs, the autopilot's clock); x/y/z (m, FRD: forward,
    right, down) = r (cos el cos az, cos el sin az, -sin el); ``distance`` = r;
    ``angle_x`` = azimuth (rad, + right), ``angle_y`` = -elevation (rad, + down, the FRD z
    sense); ``position_valid`` = 1 (MAVLink 2 extension); type VISION_OTHER; q unused (1,0,0,0).
    """
    _finite("LANDING_TARGET", range_m=range_m, azimuth_rad=azimuth_rad, elevation_rad=elevation_rad)
    if range_m <= 0:
        raise ValueError(f"LANDING_TARGET.range_m must be > 0 (got {range_m})")
    ce = math.cos(elevation_rad)
    x, y, z = range_m * ce * math.cos(azimuth_rad), range_m * ce * math.sin(azimuth_rad), -range_m * math.sin(
        elevation_rad)
    return mavlink.MAVLink_landing_target_message(_us(t_sample_s), 0, mavlink.MAV_FRAME_BODY_FRD, azimuth_rad,
                                                  -elevation_rad, range_m, 0.0, 0.0, x, y, z, (1.0, 0.0, 0.0, 0.0),
                                                  mavlink.LANDING_TARGET_TYPE_VISION_OTHER, 1)


# -- decoders: what the receivers read ---------------------------------------------------------------


class Heartbeat(NamedTuple):
    mav_type: int
    autopilot: int
    custom_mode: int
    armed: bool
    is_autopilot: bool
    """A vehicle's flight controller (not a GCS, companion or MAV_AUTOPILOT_INVALID peer)."""


def decode_heartbeat(msg) -> Heartbeat:
    return Heartbeat(int(msg.type), int(msg.autopilot), int(msg.custom_mode),
                     bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED),
                     msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID and msg.type not in (
                         mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER))


class Attitude(NamedTuple):
    t_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    """(-pi, pi], + clockwise from north seen from above."""
    p_rad_s: float = 0.0
    q_rad_s: float = 0.0
    r_rad_s: float = 0.0
    """Body rates (rollspeed, pitchspeed, yawspeed), rad/s."""


def decode_attitude(msg) -> Attitude:
    return Attitude(msg.time_boot_ms / 1000.0, float(msg.roll), float(msg.pitch), float(msg.yaw),
                    float(msg.rollspeed), float(msg.pitchspeed), float(msg.yawspeed))


class VfrHud(NamedTuple):
    airspeed_mps: float
    groundspeed_mps: float
    heading_rad: float
    throttle: float
    altitude_amsl_m: float
    climb_mps: float


def decode_vfr_hud(msg) -> VfrHud:
    return VfrHud(float(msg.airspeed), float(msg.groundspeed), math.radians(msg.heading), msg.throttle / 100.0,
                  float(msg.alt), float(msg.climb))


class BodyFix(NamedTuple):
    """The leader seen by the follower's sensor (formation_bridge.sensors conventions)."""

    t_sample_s: float
    range_m: float
    azimuth_rad: float
    """atan2(y, x) in FRD: + leader right of the nose."""
    elevation_rad: float
    """atan2(-z, hypot(x, y)): + leader above the body x-y plane."""


def decode_landing_target(msg) -> BodyFix | None:
    """A LANDING_TARGET -> BodyFix from x/y/z; None unless BODY_FRD with position_valid = 1 and finite."""
    if msg.frame != mavlink.MAV_FRAME_BODY_FRD or not getattr(msg, "position_valid", 0):
        return None
    x, y, z = float(msg.x), float(msg.y), float(msg.z)
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        return None
    horizontal = math.hypot(x, y)
    r = math.hypot(horizontal, z)
    if r <= 0:
        return None
    return BodyFix(msg.time_usec / 1e6, r, math.atan2(y, x), math.atan2(-z, horizontal))


class AttitudeOverride(NamedTuple):
    """What ArduPlane takes from a SET_ATTITUDE_TARGET (GCS_Mavlink.cpp handle_set_attitude_target)."""

    t_s: float
    roll: bool
    pitch: bool
    yaw: bool
    throttle: bool
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    thrust: float


def decode_set_attitude_target(msg) -> AttitudeOverride:
    """ArduPlane's reading of type_mask: it inverts the mask (``mask ^ 0xFF``) and takes
    ``attitude_mask = inverted & 0b10000111``; an axis is forced if its "rate" bit is set in
    attitude_mask, or if attitude_mask == 0b10000000 (all three). Throttle is forced if bit 6
    is set in the inverted mask. Body rates are never used. Angles come from q (Euler 3-2-1)."""
    inverted = (int(msg.type_mask) ^ 0xFF) & 0xFF
    attitude_mask = inverted & 0b10000111
    every = attitude_mask == 0b10000000
    roll, pitch, yaw = quaternion_to_euler(msg.q)
    return AttitudeOverride(msg.time_boot_ms / 1000.0, bool(attitude_mask & 0b1) or every,
                            bool(attitude_mask & 0b10) or every, bool(attitude_mask & 0b100) or every,
                            bool(inverted & 0b01000000), roll, pitch, yaw, float(msg.thrust))


# -- wire helpers ----------------------------------------------------------------------------------


def new_mav(sysid: int, compid: int) -> mavlink.MAVLink:
    """A pymavlink encoder/parser (MAVLink 2) with no file behind it (pack into bytes, parse bytes)."""
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.robust_parsing = True
    return mav


def pack(msg: mavlink.MAVLink_message, mav: mavlink.MAVLink) -> bytes:
    """Encode ``msg`` with ``mav``'s identity and sequence number (advanced by one).

    The bytes of pymavlink's ``msg.pack(mav)``; on an unsigned link a message without text fields
    is framed here (:func:`_frame_unsigned`: the same header, trailing-zero trim and CRC, about
    half the time) and ``msg`` is left as it was (pymavlink's pack also stores the frame on it).
    A signing link goes through pymavlink (the signature and its timestamp)."""
    layout = None if mav.signing.sign_outgoing else _layout(type(msg))
    buf = msg.pack(mav) if layout is None else _frame_unsigned(msg, layout, mav)
    mav.seq = (mav.seq + 1) % 256
    return buf


class _Layout(NamedTuple):
    """A message class's wire layout, for :func:`_frame_unsigned` and :func:`_decode_unsigned`."""

    msg_id: int
    crc_extra: int
    unpacker: struct.Struct
    fields: tuple[tuple[int, int], ...]
    """Per field in constructor order: (index of its first value in the wire tuple, its number of values)."""
    wire: tuple[tuple[str, int], ...]
    """Per wire value in order: (field name, element index or -1 for a scalar)."""


_LAYOUTS: dict[type, _Layout | None] = {}
_HEADER_V2 = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")


def _layout(cls: type) -> _Layout | None:
    """The layout of a generated MAVLink 2 message class (None: one with text fields, or of a
    MAVLink 1 dialect: left to pymavlink). ``lengths``, ``array_lengths`` and ``ordered_fieldnames``
    are in wire order, ``orders`` maps a field (constructor order) to its wire position."""
    try:
        return _LAYOUTS[cls]
    except KeyError:
        pass
    layout = None
    module = sys.modules.get(cls.__module__)
    if (cls.fieldnames and "char" not in cls.fieldtypes
            and getattr(module, "WIRE_PROTOCOL_VERSION", None) == "2.0"):
        lengths = cls.lengths
        fields = tuple((sum(lengths[:cls.orders[i]]), lengths[cls.orders[i]]) for i in range(len(cls.fieldnames)))
        wire: list[tuple[str, int]] = []
        for name in cls.ordered_fieldnames:
            n = cls.array_lengths[cls.ordered_fieldnames.index(name)]
            wire.extend([(name, -1)] if n == 0 else [(name, k) for k in range(n)])
        layout = _Layout(cls.id, cls.crc_extra, cls.unpacker, fields, tuple(wire))
    _LAYOUTS[cls] = layout
    return layout


def _frame_unsigned(msg, layout: _Layout, mav) -> bytes:
    """pymavlink's MAVLink 2 ``MAVLink_message._pack`` without a signature: header, payload with
    its trailing zero bytes cut (at least one byte kept), CRC over header[1:] + payload + CRC_EXTRA."""
    values = [getattr(msg, name) if k < 0 else getattr(msg, name)[k] for name, k in layout.wire]
    payload = layout.unpacker.pack(*values)
    plen = len(payload)
    while plen > 1 and payload[plen - 1] == 0:
        plen -= 1
    payload = payload[:plen]
    msg_id = layout.msg_id
    frame = _HEADER_V2.pack(mavlink.PROTOCOL_MARKER_V2, plen, 0, 0, mav.seq, mav.srcSystem, mav.srcComponent,
                            msg_id & 0xFFFF, msg_id >> 16) + payload
    return frame + _CRC.pack(mavlink.x25crc(frame[1:] + bytes((layout.crc_extra,))).crc)


def parse(mav: mavlink.MAVLink, data: bytes) -> list:
    """Every complete, CRC-valid message in ``data`` (BAD_DATA dropped)."""
    return [m for m in (mav.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]


def drop_partial(mav: mavlink.MAVLink) -> int:
    """Forget the incomplete frame the parser holds at the end of what it was given; the number of bytes dropped."""
    n = mav.buf_len()
    if n:
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink.HEADER_LEN_V1 + 2  # what the parser starts from
    return n


_FRAME_V2_OVERHEAD = mavlink.HEADER_LEN_V2 + 2  # header + CRC around the payload
_DIALECTS: dict[type, tuple[type, type]] = {}
"""MAVLink class -> its module's (MAVError, MAVLink_bad_data)."""


def parse_datagram(mav: mavlink.MAVLink, data: bytes) -> list:
    """Every message of one UDP datagram, BAD_DATA included. A datagram carries whole frames, so
    a frame cut off at its end (or one whose corrupt length byte runs past it) is dropped with it:
    a byte-stream parser would complete it with the next datagram's bytes and lose that one too.

    A datagram that is exactly one MAVLink 2 frame (what every peer of ours sends) is decoded
    directly (:func:`_parse_one_frame`); anything else goes through pymavlink's byte parser."""
    if (len(data) >= _FRAME_V2_OVERHEAD and data[0] == mavlink.PROTOCOL_MARKER_V2 and not data[2] & ~1
            and len(data) == data[1] + _FRAME_V2_OVERHEAD + (mavlink.MAVLINK_SIGNATURE_BLOCK_LEN if data[2] & 1 else 0)
            and mav.buf_len() == 0):
        return [_parse_one_frame(mav, data)]
    out = mav.parse_buffer(data) or []
    drop_partial(mav)
    return out


def _parse_one_frame(mav: mavlink.MAVLink, data: bytes):
    """``mav.parse_buffer(data)`` for a datagram of exactly one MAVLink 2 frame with valid
    incompat flags, the parser's buffer empty: the same message (or BAD_DATA), counters and parser
    state, without its byte-by-byte bookkeeping (``MAVLink.parse_char`` and its legacy parser,
    pymavlink 2.4; tests/test_mavlink_codec.py compares the two)."""
    dialect = _DIALECTS.get(type(mav))
    if dialect is None:  # mavutil links may parse with another generated dialect (its own MAVError class)
        module = sys.modules[type(mav).__module__]
        dialect = _DIALECTS[type(mav)] = (module.MAVError, module.MAVLink_bad_data, module)
    module = dialect[2]
    mav.total_bytes_received += len(data)
    mav.have_prefix_error = False
    mav.expected_length = _FRAME_V2_OVERHEAD  # where the parser leaves it after a version 2 frame
    try:
        # the CRC, the signature (signing.py's check) and the fields
        m = _decode_unsigned(mav, bytearray(data), module) if not data[2] and mav.signing.secret_key is None \
            else None
        if m is None:
            m = mav.decode(bytearray(data))
    except dialect[0] as reason:  # robust_parsing (new_mav, mavutil links): a bad frame is BAD_DATA
        if not mav.robust_parsing:
            raise
        m = dialect[1](bytearray(data), reason.message)
        mav.total_receive_errors += 1
    mav.total_packets_received += 1
    if mav.callback is not None and mav.callback_args is not None and mav.callback_kwargs is not None:
        mav.callback(m, *mav.callback_args, **mav.callback_kwargs)
    return m


def _decode_unsigned(mav, msgbuf: bytearray, module):
    """``mav.decode(msgbuf)`` (pymavlink 2.4's generated ``MAVLink.decode``) for one unsigned
    MAVLink 2 frame on a link without a signing key: the same message object and attributes
    (``_msgbuf``, ``_payload``, ``_crc``, ``_header``, ``_signed``), its fields read through a
    precomputed layout. None (the caller then asks pymavlink) for an unknown id, a message with
    text fields, a length that does not match, or a bad CRC (pymavlink raises its own error)."""
    msg_id = msgbuf[7] | msgbuf[8] << 8 | msgbuf[9] << 16
    msgtype = module.mavlink_map.get(msg_id)
    if msgtype is None:
        return None
    layout = _layout(msgtype)
    mlen = msgbuf[1]
    if layout is None or mlen != len(msgbuf) - 12:
        return None
    crc = msgbuf[-2] | msgbuf[-1] << 8
    if crc != module.x25crc(msgbuf[1:-2] + bytes((layout.crc_extra,))).crc and not module.MAVLINK_IGNORE_CRC:
        return None
    unpacker = layout.unpacker
    payload = msgbuf[10:-2]
    if len(payload) < unpacker.size:
        payload.extend(bytes(unpacker.size - len(payload)))  # MAVLink 2 trims trailing zeros
    t = unpacker.unpack(payload[:unpacker.size])
    m = msgtype(*[t[tip] if n == 1 else list(t[tip:tip + n]) for tip, n in layout.fields])
    m._signed = False
    m._msgbuf = msgbuf
    m._payload = msgbuf[6:-2]  # (sic: pymavlink's offset)
    m._crc = crc
    m._header = module.MAVLink_header(msg_id, msgbuf[2], msgbuf[3], mlen, msgbuf[4], msgbuf[5], msgbuf[6])
    return m


__all__ = [name for name in dir() if not name.startswith("_") and name not in ("annotations", "math", "os")]
