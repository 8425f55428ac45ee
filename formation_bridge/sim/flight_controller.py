"""Simulated ArduPlane-compatible flight controllers around the JSBSim twin, as a separate process.

One process, three loopback UDP endpoints (each a server: it answers every peer it has heard
from, as ArduPilot's ``udpin`` serial ports do):

- **follower FC** (sysid 1, component 1): HEARTBEAT (MAV_TYPE_FIXED_WING,
  MAV_AUTOPILOT_ARDUPILOTMEGA, custom_mode), SET_MODE / MAV_CMD_DO_SET_MODE, arm,
  SET_MESSAGE_INTERVAL (COMMAND_ACK; < 25 ms DENIED), streams ATTITUDE / VFR_HUD / SYS_STATUS /
  NAV_CONTROLLER_OUTPUT; SET_ATTITUDE_TARGET only in GUIDED with ArduPlane's type_mask
  reading (198 = roll only), the 3 s override timeout after which the roll returns to a loiter
  around the point where GUIDED was entered; GUIDED_CHANGE_SPEED / GUIDED_CHANGE_ALTITUDE as
  COMMAND_INT with ArduPlane's checks (FAILED outside GUIDED, DENIED outside the envelope);
  PARAM_REQUEST_READ of its limits by their ArduPlane names (:meth:`FcParams.parameters`).
- **leader FC** (sysid 2): broadcasts HEARTBEAT, ATTITUDE, VFR_HUD, NAV_CONTROLLER_OUTPUT (its
  airspeed target as ArduPlane's cm/s error) and, at 2 Hz, its intent (its next segment as four
  NAMED_VALUE_FLOATs: docs/mavlink.md, "The leader's intent"; ``--no-intent``: none) while flying the
  scenario's programme (its own autopilot, as in :class:`~formation_bridge.sim.jsbsim_world.JSBSimWorld`).
- **relative sensor** (sysid 1, component 100): LANDING_TARGET in MAV_FRAME_BODY_FRD at the
  scenario's sensor profile (rate, noise, dropouts, latency: :mod:`formation_bridge.sensors`);
  ``time_usec`` is the sample time.

Clock: every timestamp (time_boot_ms, time_usec) is SIM time. Lockstep (default): after the
messages of a world step the follower FC sends a TIMESYNC request (tc1 = 0, ts1 = sim time
ns) and advances one control period when a peer answers it (tc1 != 0, ts1 echoed) -- the
bridge answers after it has sent its setpoints for that step -- or when ``lockstep_timeout_s``
of wall time passes (counted; a plain ground station never answers). ``--realtime`` paces the
steps by the wall clock instead. Initial conditions are drawn exactly as ``eval --sim jsbsim``
draws them (:class:`~formation_bridge.learning.env.FormationVecEnv` with the same seed).

Order of the messages of one step (the bridge relies on it): leader link, sensor link, then
the follower link with ATTITUDE last before the TIMESYNC request; they are sent together once
the step's last one is built (the bridge is woken once, not once per datagram). While the bridge
computes a step's setpoints the FC does what does not depend on them: it writes the step's truth
row, flies the leader through the next period and packs its broadcast (the same draws of the
noise generator in the same order: the same datagrams and truth as stepping both aircraft after
the barrier).

Signing (``--signing-key FILE``): every endpoint signs what it sends and, like ArduPilot with a
key set, drops every frame not signed with that key (RADIO_STATUS / RADIO excepted), with the
verify-first check of :mod:`formation_bridge.companion.signing`; the counts are in the ``done`` line.

Run: ``python -m formation_bridge.sim.flight_controller --scenario circle_paper --follower-port 0 ...``;
it prints JSON lines on stdout: ``{"event": "ready", "ports": {...}}``, periodic
``status`` lines and a final ``done`` line with its statistics (also after SIGINT/SIGTERM,
which end the run at the current step).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import select
import signal
import socket
import struct
import sys
import time
from dataclasses import dataclass, field, replace
from typing import NamedTuple, TextIO

import numpy as np

from formation_bridge.companion import codec as mc
from formation_bridge.companion import signing
from formation_bridge.companion.signing import SigningKey
from formation_bridge.physics.airframe import Envelope
from formation_bridge.physics.relative import relative_state, wrap_pi
from formation_bridge.sensors import add_noise_one, measure_body_one

STREAMABLE = (mc.MSG_ID_HEARTBEAT, mc.MSG_ID_SYS_STATUS, mc.MSG_ID_ATTITUDE, mc.MSG_ID_VFR_HUD,
              mc.MSG_ID_NAV_CONTROLLER_OUTPUT)
DEFAULT_INTERVAL_US = {mc.MSG_ID_HEARTBEAT: 1_000_000, mc.MSG_ID_SYS_STATUS: 1_000_000,
                       mc.MSG_ID_ATTITUDE: 250_000, mc.MSG_ID_VFR_HUD: 250_000,
                       mc.MSG_ID_NAV_CONTROLLER_OUTPUT: 250_000}
"""Streams before anyone asks (ArduPilot's SRn_ defaults are of this order: a few Hz)."""
# Follower-link send order within a step: ATTITUDE last (the bridge ticks on it).
STREAM_ORDER = (mc.MSG_ID_HEARTBEAT, mc.MSG_ID_SYS_STATUS, mc.MSG_ID_NAV_CONTROLLER_OUTPUT, mc.MSG_ID_VFR_HUD,
                mc.MSG_ID_ATTITUDE)
# GLOBAL_POSITION_INT (this FC's GPS truth) only when asked, as ArduPlane streams it: for a world
# that stands this FC in for an external autopilot (formation_bridge.sim.external_world, `sim
# --follower-endpoint`). Off by default (ArduPlane's SR_POSITION is not), so the links of `sim` and
# `fly` stay GPS-free; sent before ATTITUDE, which stays last.
MSG_ID_GLOBAL_POSITION_INT = mc.mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
STREAMABLE = (*STREAMABLE, MSG_ID_GLOBAL_POSITION_INT)
DEFAULT_INTERVAL_US[MSG_ID_GLOBAL_POSITION_INT] = -1
STREAM_ORDER = (*STREAM_ORDER[:-1], MSG_ID_GLOBAL_POSITION_INT, STREAM_ORDER[-1])
# the messages this FC acts on that name a target system
ADDRESSED = frozenset(("SET_ATTITUDE_TARGET", "COMMAND_INT", "COMMAND_LONG", "SET_MODE", "PARAM_REQUEST_READ"))
ACCEPTED_MODES = (mc.MODE_GUIDED, mc.MODE_LOITER, mc.MODE_RTL, mc.MODE_AUTO, mc.MODE_CIRCLE)
"""Modes the simulated FC flies; MANUAL/FBWA etc. need RC sticks and are DENIED."""
FORCE_DISARM_MAGIC = 21196


# -- the flight controller's logic (no sockets: messages in, messages out) ------------------------------


@dataclass(frozen=True)
class FcParams:
    envelope: Envelope
    airspeed_cruise_mps: float
    """GUIDED/LOITER airspeed until a GUIDED_CHANGE_SPEED (ArduPlane AIRSPEED_CRUISE)."""
    sysid: int = mc.FOLLOWER_SYSID
    override_timeout_s: float = 3.0
    """ArduPlane's hard-coded expiry of a forced roll/pitch/yaw (mode_guided.cpp)."""
    loiter_radius_m: float = 80.0
    """WP_LOITER_RAD; clockwise."""
    altitude_min_m: float = 20.0
    """Our floor for GUIDED_CHANGE_ALTITUDE (height above home): DENIED below. ArduPlane only refuses 0 and -1."""
    home_altitude_amsl_m: float = 0.0
    pitch_limit_deg: float = 25.0
    """What this FC answers for PTCH_LIM_MAX_DEG and (negated) PTCH_LIM_MIN_DEG (its pitch command
    limit, ``theta_max_rad`` in autopilot.yaml, rounded down)."""

    def parameters(self) -> dict[str, float]:
        """The parameters this FC answers a PARAM_REQUEST_READ for (ArduPlane 4.5+ names): its
        envelope's limits, which it enforces as ArduPlane enforces its own. No TECS_SPDWEIGHT: its
        altitude hold is not TECS and trades no height for speed."""
        env = self.envelope
        return {"AIRSPEED_MIN": env.airspeed_min_mps, "AIRSPEED_MAX": env.airspeed_max_mps,
                "ROLL_LIMIT_DEG": env.roll_limit_deg, "PTCH_LIM_MAX_DEG": self.pitch_limit_deg,
                "PTCH_LIM_MIN_DEG": -self.pitch_limit_deg, "TECS_CLMB_MAX": env.climb_rate_max_mps,
                "TECS_SINK_MAX": env.sink_rate_max_mps}


class OwnState(NamedTuple):
    """What the FC knows about its own aircraft (its own nav solution; the bridge never sees position)."""

    north_m: float
    east_m: float
    up_m: float
    course_rad: float
    airspeed_mps: float


class Setpoints(NamedTuple):
    roll_rad: float
    airspeed_mps: float
    altitude_up_m: float
    roll_forced: bool
    """The roll comes from a SET_ATTITUDE_TARGET (not the loiter controller)."""


def loiter_roll(own: OwnState, centre_ne: tuple[float, float], radius_m: float, roll_limit_rad: float) -> float:
    """Clockwise loiter around ``centre_ne``: a vector field (course toward the circle's tangent,
    bent in by atan of the radial error) plus the circle's turn-rate feed-forward; roll, rad."""
    dn, de = own.north_m - centre_ne[0], own.east_m - centre_ne[1]
    d = math.hypot(dn, de)
    theta = math.atan2(de, dn)
    course_d = theta + 0.5 * math.pi + math.atan(2.0 * (d - radius_m) / radius_m)
    v = max(own.airspeed_mps, 1.0)
    omega = (v / radius_m if d < 3 * radius_m else 0.0) + 0.6 * float(wrap_pi(course_d - own.course_rad))
    return max(-roll_limit_rad, min(roll_limit_rad, math.atan(v * omega / 9.80665)))


class FlightController:
    """ArduPlane's GUIDED interface for one aircraft: mode, arming, overrides, targets, streams.

    ``handle(msg, t_s, own)`` applies one received message and returns the replies;
    ``setpoints(t_s, own)`` the inner-loop setpoints for the next world step;
    ``due_streams(t_us)`` which telemetry is due. All times are sim time.
    """

    def __init__(self, params: FcParams, t_s: float, own: OwnState, mode: int = mc.MODE_GUIDED,
                 armed: bool = True) -> None:
        self.p = params
        self.armed = armed
        self.mode = mc.MODE_INITIALISING
        self.intervals_us = dict(DEFAULT_INTERVAL_US)
        self.next_due_us = {m: 0 for m in STREAMABLE}
        self.forced_roll_rad = 0.0
        self.forced_roll_t_s = -math.inf
        self.stats = {"set_attitude_target": 0, "set_attitude_target_dropped": 0, "unsupported_axes": 0,
                      "change_speed": 0, "change_altitude": 0, "denied": 0, "failed_not_guided": 0}
        self._enter(mode, t_s, own)

    # -- modes ----------------------------------------------------------------------------------

    def _enter(self, mode: int, t_s: float, own: OwnState) -> None:
        self.mode = mode
        self.loiter_centre = (0.0, 0.0) if mode == mc.MODE_RTL else (own.north_m, own.east_m)
        self.target_airspeed_mps = self.p.airspeed_cruise_mps
        self.airspeed_accel_mps2 = 0.0
        self.target_altitude_up_m = own.up_m
        self.altitude_rate_mps = 0.0
        self.altitude_sp_up_m = own.up_m
        self.airspeed_sp_mps = self.p.airspeed_cruise_mps
        self.forced_roll_t_s = -math.inf  # a new mode drops any override

    def roll_forced(self, t_s: float) -> bool:
        return self.mode == mc.MODE_GUIDED and t_s - self.forced_roll_t_s < self.p.override_timeout_s - 1e-9

    # -- messages ----------------------------------------------------------------------------------

    def handle(self, msg, t_s: float, own: OwnState) -> list:
        kind = msg.get_type()
        if kind in ADDRESSED and msg.target_system not in (0, self.p.sysid):
            return []  # ArduPilot (MAVLink_routing.cpp) acts on its own system id and on broadcast (0)
        if kind == "SET_ATTITUDE_TARGET":
            if self.mode != mc.MODE_GUIDED:  # ArduPlane drops it silently outside GUIDED (no ACK)
                self.stats["set_attitude_target_dropped"] += 1
                return []
            o = mc.decode_set_attitude_target(msg)
            self.stats["set_attitude_target"] += 1
            if o.pitch or o.yaw or o.throttle:
                self.stats["unsupported_axes"] += 1  # honoured by ArduPlane, not by this sim (docs/mavlink.md)
            if o.roll and math.isfinite(o.roll_rad):
                lim = self.p.envelope.roll_limit_rad  # ROLL_LIMIT_DEG
                self.forced_roll_rad = max(-lim, min(lim, o.roll_rad))
                self.forced_roll_t_s = t_s
            return []
        if kind == "COMMAND_INT":
            return [self._ack(msg, self._command_int(msg, t_s))]
        if kind == "COMMAND_LONG":
            return [self._ack(msg, self._command_long(msg, t_s, own))]
        if kind == "PARAM_REQUEST_READ":  # by name; an unknown one is not answered (ArduPilot's GCS_Param.cpp)
            params = self.p.parameters()
            name = mc.decode_param_request_read(msg)
            if name not in params:
                return []
            return [mc.param_value(name, params[name], list(params).index(name), len(params))]
        if kind == "SET_MODE":
            result = self._set_mode(int(msg.custom_mode), t_s, own)
            return [mc.command_ack(mc.MSG_ID_SET_MODE, result, msg.get_srcSystem(), msg.get_srcComponent())]
        return []

    def _ack(self, msg, result: int):
        if result != mc.RESULT_ACCEPTED:
            self.stats["denied"] += 1  # every refusal; of them, FAILED = a GUIDED-only command outside GUIDED:
            if result == mc.RESULT_FAILED:  # a command in flight when the mode changed (the heartbeat is 1 Hz)
                self.stats["failed_not_guided"] += 1
        return mc.command_ack(msg.command, result, msg.get_srcSystem(), msg.get_srcComponent())

    def _set_mode(self, mode: int, t_s: float, own: OwnState) -> int:
        if mode not in ACCEPTED_MODES:
            return mc.RESULT_DENIED
        if mode != self.mode:
            self._enter(mode, t_s, own)
        return mc.RESULT_ACCEPTED

    def _command_long(self, msg, t_s: float, own: OwnState) -> int:
        cmd = msg.command
        m = mc.mavlink
        if cmd == m.MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id, interval = _as_int(msg.param1), msg.param2
            if msg_id not in STREAMABLE or not math.isfinite(interval):
                return mc.RESULT_UNSUPPORTED if msg_id not in STREAMABLE else mc.RESULT_DENIED
            if interval == 0:
                self.intervals_us[msg_id] = DEFAULT_INTERVAL_US[msg_id]
            elif interval < 0:
                self.intervals_us[msg_id] = -1
            elif interval < mc.MIN_MESSAGE_INTERVAL_US:
                return mc.RESULT_DENIED  # ArduPlane 4.6+: nothing faster than 40 Hz
            else:
                self.intervals_us[msg_id] = int(interval)
            self.next_due_us[msg_id] = 0
            return mc.RESULT_ACCEPTED
        if cmd == m.MAV_CMD_DO_SET_MODE:
            flags, mode = _as_int(msg.param1), _as_int(msg.param2)
            if flags is None or mode is None:
                return mc.RESULT_DENIED
            if not flags & m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return mc.RESULT_UNSUPPORTED
            return self._set_mode(mode, t_s, own)
        if cmd == m.MAV_CMD_COMPONENT_ARM_DISARM:
            if msg.param1 == 1:
                self.armed = True
                return mc.RESULT_ACCEPTED
            if _as_int(msg.param2) == FORCE_DISARM_MAGIC:
                self.armed = False
                return mc.RESULT_ACCEPTED
            return mc.RESULT_DENIED  # in flight: refuses to disarm without force
        return mc.RESULT_UNSUPPORTED

    def _command_int(self, msg, t_s: float) -> int:
        # ArduPlane/GCS_Mavlink.cpp handle_command_int_guided_slew_commands
        m = mc.mavlink
        env = self.p.envelope
        if msg.command == m.MAV_CMD_GUIDED_CHANGE_SPEED:
            if self.mode != mc.MODE_GUIDED:
                return mc.RESULT_FAILED
            if _as_int(msg.param1) != mc.SPEED_TYPE_AIRSPEED:
                return mc.RESULT_DENIED
            v = msg.param2
            if not math.isfinite(v) or v > env.airspeed_max_mps or v < env.airspeed_min_mps:
                return mc.RESULT_DENIED
            if v == self.target_airspeed_mps:  # identical repeat: accepted, nothing changes
                return mc.RESULT_ACCEPTED
            self.stats["change_speed"] += 1
            self.target_airspeed_mps = float(v)
            self.airspeed_accel_mps2 = abs(msg.param3) if math.isfinite(msg.param3) else 0.0
            return mc.RESULT_ACCEPTED
        if msg.command == m.MAV_CMD_GUIDED_CHANGE_ALTITUDE:
            if self.mode != mc.MODE_GUIDED:
                return mc.RESULT_FAILED
            z = msg.z
            if not math.isfinite(z) or z in (0.0, -1.0):
                return mc.RESULT_DENIED
            if msg.frame == m.MAV_FRAME_GLOBAL_RELATIVE_ALT:
                up = float(z)
            elif msg.frame == m.MAV_FRAME_GLOBAL:
                up = float(z) - self.p.home_altitude_amsl_m
            else:
                return mc.RESULT_DENIED
            if up < self.p.altitude_min_m:
                return mc.RESULT_DENIED
            if up == self.target_altitude_up_m:
                return mc.RESULT_ACCEPTED
            self.stats["change_altitude"] += 1
            self.target_altitude_up_m = up
            self.altitude_rate_mps = abs(msg.param3) if math.isfinite(msg.param3) else 0.0
            return mc.RESULT_ACCEPTED
        return mc.RESULT_UNSUPPORTED

    # -- outputs -----------------------------------------------------------------------------------

    def setpoints(self, t_s: float, own: OwnState, dt_s: float) -> Setpoints:
        """Inner-loop setpoints for the next ``dt_s``: forced roll (GUIDED, < 3 s old) or loiter;
        airspeed and altitude targets slewed at the commanded rates (0: at once)."""
        forced = self.roll_forced(t_s)
        roll = self.forced_roll_rad if forced else loiter_roll(
            own, self.loiter_centre, self.p.loiter_radius_m, self.p.envelope.roll_limit_rad)
        self.airspeed_sp_mps = _slew(self.airspeed_sp_mps, self.target_airspeed_mps, self.airspeed_accel_mps2, dt_s)
        self.altitude_sp_up_m = _slew(self.altitude_sp_up_m, self.target_altitude_up_m, self.altitude_rate_mps, dt_s)
        return Setpoints(roll, self.airspeed_sp_mps, self.altitude_sp_up_m, forced)

    def due_streams(self, t_us: int) -> list[int]:
        out = []
        for msg_id in STREAM_ORDER:
            interval = self.intervals_us[msg_id]
            if interval <= 0 or t_us < self.next_due_us[msg_id]:
                continue
            out.append(msg_id)
            nxt = self.next_due_us[msg_id] + interval
            self.next_due_us[msg_id] = nxt if nxt > t_us else t_us + interval
        return out


def _as_int(param: float) -> int | None:
    """A float command parameter read as an integer (ArduPilot casts it); None for NaN/inf, which
    have no integer value (in C the cast is undefined; here it would raise): the command is refused."""
    return int(param) if math.isfinite(param) else None


def _slew(value: float, target: float, rate: float, dt_s: float) -> float:
    if rate <= 0:
        return target
    step = rate * dt_s
    return value + max(-step, min(step, target - value))


def leader_streams(t_s: float, s, sensor, rng: np.random.Generator, target=None) -> list:
    """The leader autopilot's VFR_HUD and ATTITUDE at ``t_s`` for its state ``s`` (AircraftState),
    the heading and airspeed with the sensor profile's broadcast noise drawn from ``rng`` (yaw
    first, then airspeed); with ``target`` (its programme's :class:`~formation_bridge.scenarios.
    LeaderCommands` now, one world) also NAV_CONTROLLER_OUTPUT: the commanded roll and the airspeed
    error, target minus the airspeed it broadcasts (no draw of its own; in ArduPlane's cm/s on the
    wire). Shared by this FC and the external world (:mod:`formation_bridge.sim.external_world`)."""
    yaw = s.psi_rad + sensor.sigma_eta_rad * rng.standard_normal()
    vs = s.airspeed_mps + sensor.sigma_v_mps * rng.standard_normal()
    out = [mc.vfr_hud(vs, float(np.hypot(*s.velocity_ned_mps[:2])), s.psi_rad, 0.5, s.altitude_m,
                      -float(s.velocity_ned_mps[2])),
           mc.attitude(t_s, s.phi_rad, s.theta_rad, yaw, s.p_rad_s, s.q_rad_s, s.r_rad_s)]
    if target is not None:
        out.append(mc.nav_controller_output(float(target.roll_rad[0]), s.theta_rad, s.psi_rad, s.psi_rad, 0.0, 0.0,
                                            float(target.airspeed_mps[0]) - vs))
    return out


def leader_intent(t_s: float, program, world_t_s: np.ndarray) -> list:
    """The leader's intent broadcast at its time ``t_s``: its programme's next segment
    (:meth:`~formation_bridge.scenarios.ProgramTable.upcoming` at the world's clock ``world_t_s``, one
    world), the time to it counted from ``t_s``."""
    t_next, nxt = program.upcoming(world_t_s)
    return mc.intent_messages(t_s, float(t_next[0]), float(nxt.roll_rad[0]), float(nxt.airspeed_mps[0]),
                              float(nxt.climb_mps[0]))


def global_position_int(origin, t_s: float, s):
    """GLOBAL_POSITION_INT of a truth state ``s`` (AircraftState) in the NED frame of ``origin``
    (:class:`~formation_bridge.sim.jsbsim_aircraft.NedOrigin`): lat/lon 1e-7 deg, alt (ellipsoid) and
    relative_alt (above the origin) in mm, ground velocity NED in cm/s, heading in cdeg."""
    from formation_bridge.sim.jsbsim_aircraft import ecef_to_geodetic

    v = s.velocity_ned_mps
    mc._finite("GLOBAL_POSITION_INT", north=float(s.position_ned_m[0]), east=float(s.position_ned_m[1]),
               down=float(s.position_ned_m[2]), vn=float(v[0]), ve=float(v[1]), vd=float(v[2]), psi=float(s.psi_rad))
    lat, lon, h = ecef_to_geodetic(origin.ecef_from_ned(s.position_ned_m))

    def cm_s(x: float) -> int:
        return max(-32767, min(32767, int(round(x * 100))))

    return mc.mavlink.MAVLink_global_position_int_message(
        int(round(t_s * 1000)), int(round(math.degrees(lat) * 1e7)), int(round(math.degrees(lon) * 1e7)),
        int(round(h * 1000)), int(round(-float(s.position_ned_m[2]) * 1000)), cm_s(v[0]), cm_s(v[1]), cm_s(v[2]),
        int(round(math.degrees(s.psi_rad) * 100)) % 36000)


# -- the process: world, sockets, lockstep ------------------------------------------------------------


_SO_TIMESTAMPNS = 35 if sys.platform.startswith("linux") else None
"""Linux socket(7) ``SO_TIMESTAMPNS``: the kernel stamps each datagram's arrival (CLOCK_REALTIME,
ns). Python's socket module does not name it. Elsewhere a datagram's arrival is when it is read."""


def _arrival_s(ancillary) -> float | None:
    for level, kind, data in ancillary:
        if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(data) >= 16:
            sec, nsec = struct.unpack("qq", data[:16])
            return sec + nsec * 1e-9
    return None


class Endpoint:
    """One bound UDP socket that answers every peer it has heard from.

    Each message :meth:`receive` returns carries ``rx_wall_s``: the kernel's arrival time of its
    datagram (``time.time()``'s clock), or the time it was read where the kernel gives none. The
    setpoint latency is measured with it, so work the FC does before it reads its socket (the
    leader's look-ahead in lockstep) does not count as the bridge's."""

    def __init__(self, host: str, port: int, sysid: int, compid: int, key: SigningKey | None = None,
                 link_id: int = 0) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.stamped = False
        if _SO_TIMESTAMPNS is not None:
            try:
                self.sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
                self.stamped = True
            except OSError:
                pass
        self.port = self.sock.getsockname()[1]
        self.peers: list[tuple[str, int]] = []
        self.tx = mc.new_mav(sysid, compid)
        self.rx = mc.new_mav(sysid, compid)
        if key is not None:  # sign what we send, drop what is not signed with the key (signing.py)
            signing.enable(self.tx, key, link_id)
            signing.enable(self.rx, key, link_id)
        self.sent = 0
        self.datagrams = 0
        self.held: list[tuple[Endpoint, bytes]] | None = None
        """While set (:meth:`FcSim._emit`): frames are appended here, to be sent by :meth:`release`."""

    def send(self, msg, tx=None) -> None:
        self.transmit(mc.pack(msg, tx or self.tx))

    def transmit(self, buf: bytes) -> None:
        """One packed frame (:func:`~formation_bridge.companion.codec.pack`) to every peer, one datagram
        each (or into :attr:`held`)."""
        if self.held is not None:
            self.held.append((self, buf))
        else:
            self._sendto_peers(buf)
        self.sent += 1

    def _sendto_peers(self, buf: bytes) -> None:
        for peer in self.peers:
            try:
                self.sock.sendto(buf, peer)
            except OSError:
                pass

    @staticmethod
    def release(held: list[tuple[Endpoint, bytes]]) -> None:
        """Send held frames, in the order they were held (across endpoints), and forget them."""
        for ep, buf in held:
            ep._sendto_peers(buf)
        held.clear()

    def rx_stats(self) -> dict[str, int]:
        """Datagrams received, and the frames in them the parser took (parsed) and refused (bad)."""
        bad = self.rx.total_receive_errors
        return {"datagrams": self.datagrams, "parsed": self.rx.total_packets_received - bad, "bad": bad}

    def receive(self) -> list:
        out = []
        while True:
            try:
                if self.stamped:
                    data, ancillary, _, addr = self.sock.recvmsg(65535, 64)
                    arrived = _arrival_s(ancillary)
                else:
                    (data, addr), arrived = self.sock.recvfrom(65535), None
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:  # ICMP port unreachable from a peer that left
                continue
            if arrived is None:
                arrived = time.time()
            self.datagrams += 1
            if addr not in self.peers:
                self.peers.append(addr)
            for m in mc.parse_datagram(self.rx, data):
                if m.get_type() != "BAD_DATA":
                    m.rx_wall_s = arrived
                    out.append(m)


@dataclass
class FcSimConfig:
    scenario: str = "circle_paper"
    seed: int = 0
    duration_s: float | None = None
    host: str = "127.0.0.1"
    follower_port: int = 0
    leader_port: int = 0
    sensor_port: int = 0
    single_port: bool = False
    """Leader and sensor traffic on the follower's endpoint (one link)."""
    realtime: bool = False
    lockstep_timeout_s: float = 1.0
    start_timeout_s: float = 30.0
    initial_mode: int = mc.MODE_GUIDED
    truth_log: str | None = None
    signing_key: SigningKey | None = None
    """MAVLink 2 signing on all three endpoints: sign everything, accept only frames signed with this key."""
    status_interval_s: float = 0.5
    leader_interval_s: float = 0.05
    """Leader broadcast of ATTITUDE, VFR_HUD and NAV_CONTROLLER_OUTPUT (and HEARTBEAT at 1 Hz)."""
    leader_intent_interval_s: float | None = 0.5
    """The leader's intent (its next segment: codec ``intent_messages``) every this many seconds; None: none."""
    extra: dict = field(default_factory=dict)


_TRUTH_FORMATS = ("%.3f",) * 11 + ("%.4f",) * 7 + ("%s", "%d", "%.4f", "%.4f", "%.3f")
"""printf formats of the truth columns ("%.3f" % x is f"{x:.3f}")."""
_TRUTH_ROW = ",".join(_TRUTH_FORMATS) + "\r\n"
_CSV_PLAIN = frozenset(',"\r\n')
"""Characters that would make csv.writer quote a field (only the mode name is text)."""
TRUTH_COLUMNS = ("t_s", "leader_n_m", "leader_e_m", "leader_d_m", "follower_n_m", "follower_e_m", "follower_d_m",
                 "leader_airspeed_mps", "follower_airspeed_mps", "leader_roll_deg", "follower_roll_deg",
                 "r_m", "eta_l_deg", "eta_f_deg", "xi_f_deg", "e_r_m", "e_eta_deg", "e_xi_deg",
                 "mode", "roll_forced", "roll_sp_deg", "airspeed_sp_mps", "altitude_sp_m")


class FcSim:
    """The simulated follower FC, leader FC and relative sensor on one JSBSim twin (one world)."""

    def __init__(self, cfg: FcSimConfig, out: TextIO = sys.stdout) -> None:
        from formation_bridge.learning.env import EnvConfig, FormationVecEnv
        from formation_bridge.sensors import SensorTiming
        from formation_bridge.sim.kinematic import FOLLOWER, LEADER

        self.cfg = cfg
        self.out = out
        env = FormationVecEnv(replace(EnvConfig(), scenarios=(cfg.scenario,), sim="jsbsim"), 1, seed=cfg.seed,
                              autoreset=False)
        env.reset()
        self.env = env
        self.world = env.world
        self.scenario = env.base_scenario
        self.dt_s = env.dt_s
        self.duration_s = cfg.duration_s or self.scenario.duration_s
        self.n_steps = int(round(self.duration_s / self.dt_s))
        self.sensor = env.sensor
        self.rng = np.random.default_rng([cfg.seed, 0xFC])
        self.timing = SensorTiming(self.sensor, self.dt_s, 1)
        self._ring: list = [None] * self.timing.history
        self._LEADER, self._FOLLOWER = LEADER, FOLLOWER
        self._leader_frames: list[bytes] | None = None
        """The leader broadcast of the coming step, packed ahead (:meth:`_leader_broadcast`)."""
        self._truth_row: tuple | None = None
        self._leader_state = None
        """The leader's JSBSim state (AircraftState) after its last flight; None: not read yet."""
        self._held: list[tuple[Endpoint, bytes]] = []
        """The frames of one step, sent together at its end (:meth:`_emit`)."""
        self.origin_alt_m = self.world.origin.alt_m
        self._views_cache: tuple | None = None
        """(leader view, follower view) of the world as it is now; dropped by :meth:`_step_world`."""
        self._own_cache: OwnState | None = None
        own = self.own_state()
        self.fc = FlightController(FcParams(env.airframe.envelope, airspeed_cruise_mps=own.airspeed_mps,
                                            home_altitude_amsl_m=self.origin_alt_m),
                                   0.0, own, mode=cfg.initial_mode)
        key = cfg.signing_key
        self.follower_ep = Endpoint(cfg.host, cfg.follower_port, mc.FOLLOWER_SYSID, mc.AUTOPILOT_COMPONENT, key, 0)
        if cfg.single_port:
            self.leader_ep = self.sensor_ep = self.follower_ep
        else:
            self.leader_ep = Endpoint(cfg.host, cfg.leader_port, mc.LEADER_SYSID, mc.AUTOPILOT_COMPONENT, key, 1)
            self.sensor_ep = Endpoint(cfg.host, cfg.sensor_port, mc.FOLLOWER_SYSID, mc.SENSOR_COMPONENT, key, 2)
        # distinct identities even when the endpoints share a socket
        self.leader_tx = mc.new_mav(mc.LEADER_SYSID, mc.AUTOPILOT_COMPONENT)
        self.sensor_tx = mc.new_mav(mc.FOLLOWER_SYSID, mc.SENSOR_COMPONENT)
        if key is not None:
            signing.enable(self.leader_tx, key, 1)
            signing.enable(self.sensor_tx, key, 2)
        self.leader_next_us = 0
        self.leader_hb_next_us = 0
        self.leader_intent_next_us = 0
        self.k = 0
        self.lockstep_timeouts = 0
        self.setpoint_latency_s: list[float] = []
        self._attitude_sent: tuple[int, float | None] | None = None
        self._timesync_pending: int | None = None
        self.failed = False
        self.end_reason = ""
        self.stop_signal = 0
        """Set by SIGINT/SIGTERM (main): finish the current step, report, exit."""
        self.sp = self.fc.setpoints(0.0, own, 0.0)
        self._truth_file = open(cfg.truth_log, "w", newline="") if cfg.truth_log else None  # noqa: SIM115
        self._truth = csv.writer(self._truth_file) if self._truth_file else None
        if self._truth:
            self._truth.writerow(TRUTH_COLUMNS)
        self.last_truth: dict = {}

    # -- truth -------------------------------------------------------------------------------------

    @property
    def t_s(self) -> float:
        return self.k * self.dt_s

    def _state(self, who: int):
        twin = self.world.twins[0]
        return (twin.leader if who == self._LEADER else twin.follower).state()

    def _views(self) -> tuple:
        """(leader, follower) of the world now (:meth:`JSBSimWorld.aircraft_now
        <formation_bridge.sim.jsbsim_world.JSBSimWorld.aircraft_now>`): read once per world step."""
        views = self._views_cache
        if views is None:
            views = self._views_cache = (self.world.aircraft_now(self._LEADER), self.world.aircraft_now(self._FOLLOWER))
        return views

    def own_state(self) -> OwnState:
        own = self._own_cache
        if own is None:
            x = self.world.x[:, self._FOLLOWER, 0]
            v = self._views()[1].velocity_air_ned
            own = self._own_cache = OwnState(float(x[0]), float(x[1]), float(-x[2]), math.atan2(v[1], v[0]),
                                             float(x[3]))
        return own

    def _step_world(self) -> None:
        """One control period of the world with the current setpoints; the per-step caches go stale.

        The leader (which flies its programme, whatever the bridge says) has usually been flown
        through this period already, by :meth:`_fly_leader_ahead` while the bridge was computing:
        :meth:`JSBSimWorld.step <formation_bridge.sim.jsbsim_world.JSBSimWorld.step>` then finds its
        flight done and flies only the follower. The aircraft are separate JSBSim instances, so
        the order changes no bit of either (tests/test_fc_sim.py).
        """
        self._views_cache = self._own_cache = None
        self.world.step(np.array([self.sp.roll_rad]), np.array([self.sp.airspeed_mps]),
                        np.array([self.sp.altitude_up_m]))
        self._leader_state = None  # (read again when needed: a leader not flown ahead has moved)

    def _fly_leader_ahead(self) -> None:
        """The leader's flight of the next :meth:`_step_world`, done now
        (:meth:`JSBSimWorld.fly_leaders_ahead <formation_bridge.sim.jsbsim_world.JSBSimWorld.fly_leaders_ahead>`)."""
        self.world.fly_leaders_ahead()
        if not self.world.failed[0]:
            self._leader_state = self.world.twins[0].leader.state()  # for its broadcast (_leader_broadcast)

    def _record_truth(self) -> None:
        leader, follower = self._views()
        rel = relative_state(leader.position_ned, leader.velocity_air_ned, follower.position_ned,
                             follower.velocity_air_ned)
        f = self.scenario.formation
        e_r = float(rel.r - f.range_m)
        e_eta = float(wrap_pi(rel.eta_l - f.eta_l_rad))
        e_xi = float(rel.xi_f - f.xi_f_rad)
        self.last_truth = {"t_s": self.t_s, "r": float(rel.r), "e_r": e_r, "e_eta_deg": math.degrees(e_eta),
                           "e_xi_deg": math.degrees(e_xi)}
        if rel.r < self.env.config.collision_range_m:
            self.failed, self.end_reason = True, f"collision (r = {float(rel.r):.1f} m)"
        elif rel.r > self.env.config.lost_range_m:
            self.failed, self.end_reason = True, f"leader lost (r = {float(rel.r):.0f} m)"
        if self._truth:
            pl, pf = leader.position_ned, follower.position_ned
            mode = mc.MODE_NAMES.get(self.fc.mode, str(self.fc.mode))
            row = (self.t_s, pl[0], pl[1], pl[2], pf[0], pf[1], pf[2], leader.airspeed_mps,
                   follower.airspeed_mps, math.degrees(leader.phi_rad), math.degrees(follower.phi_rad),
                   float(rel.r), math.degrees(float(rel.eta_l)), math.degrees(float(rel.eta_f)),
                   math.degrees(float(rel.xi_f)), e_r, math.degrees(e_eta), math.degrees(e_xi),
                   mode, int(self.sp.roll_forced), math.degrees(self.sp.roll_rad), self.sp.airspeed_mps,
                   self.sp.altitude_up_m)
            self._write_truth()
            self._truth_row = row  # written by _write_truth, while the bridge computes (run)

    def _write_truth(self) -> None:
        """The truth row of the last :meth:`_record_truth` into the CSV (if not yet written)."""
        row, self._truth_row = self._truth_row, None
        if row is None:
            return
        if _CSV_PLAIN.isdisjoint(row[18]):
            # what csv.writer writes for this row (excel dialect: nothing to quote, "\r\n"), in one format
            self._truth_file.write(_TRUTH_ROW % row)
        else:
            self._truth.writerow([f % v for f, v in zip(_TRUTH_FORMATS, row, strict=True)])

    # -- outputs of one step -------------------------------------------------------------------------

    def _leader_broadcast(self, t_s: float, world_t_s: np.ndarray) -> list[bytes]:
        """The leader link's frames of the step at ``t_s`` (the leader's own autopilot broadcast),
        packed; the leader's JSBSim state must be the one at ``t_s``, ``world_t_s`` the world's clock
        then (its programme's time, a sum of steps: the airspeed target it will fly). Draws the broadcast's noise
        from :attr:`rng`: called in the same place of the draw sequence as if at the step itself
        (the step's first draws; :meth:`run` calls it ahead, after the previous step's last)."""
        t_us = int(round(t_s * 1e6))
        if t_us < self.leader_next_us:
            return []
        frames = []
        tx = self.leader_tx
        self.leader_next_us = t_us + int(round(self.cfg.leader_interval_s * 1e6))
        s = self._leader_state
        if s is None:
            s = self._leader_state = self._state(self._LEADER)
        if t_us >= self.leader_hb_next_us:
            self.leader_hb_next_us = t_us + 1_000_000
            frames.append(mc.pack(mc.heartbeat_autopilot(mc.MODE_AUTO, True), tx))
        target = self.world.program.commands(world_t_s)  # what the leader's autopilot flies from t_s
        frames.extend(mc.pack(msg, tx) for msg in leader_streams(t_s, s, self.sensor, self.rng, target))
        interval = self.cfg.leader_intent_interval_s
        if interval is not None and t_us >= self.leader_intent_next_us:
            self.leader_intent_next_us = t_us + int(round(interval * 1e6))
            frames.extend(mc.pack(msg, tx) for msg in leader_intent(t_s, self.world.program, world_t_s))
        return frames

    def _emit(self, lockstep: bool) -> None:
        """Send the step's messages (module doc for the order), all together at the end: the
        bridge is woken once per step, not once per datagram."""
        eps = self._endpoints()
        for ep in eps:
            ep.held = self._held
        try:
            self._emit_held(lockstep)
        finally:
            for ep in eps:
                ep.held = None
            Endpoint.release(self._held)
            if self._attitude_sent is not None and self._attitude_sent[1] is None:
                self._attitude_sent = (self._attitude_sent[0], time.time())  # sent now (the arrivals' clock)

    def _emit_held(self, lockstep: bool) -> None:
        t_s, t_us = self.t_s, int(round(self.t_s * 1e6))
        noise_v = self.sensor.sigma_v_mps
        # leader link: the leader's own autopilot broadcast (packed ahead by run, or now)
        frames, self._leader_frames = self._leader_frames, None
        for buf in self._leader_broadcast(t_s, self.world.t_s) if frames is None else frames:
            self.leader_ep.transmit(buf)
        # sensor link: a fix taken now enters the latency ring; what arrives now is sent
        self._sense()
        # follower link
        s = self._state(self._FOLLOWER)
        up = -float(self.world.x[2, self._FOLLOWER, 0])
        for msg_id in self.fc.due_streams(t_us):
            if msg_id == mc.MSG_ID_HEARTBEAT:
                self.follower_ep.send(mc.heartbeat_autopilot(self.fc.mode, self.fc.armed))
            elif msg_id == mc.MSG_ID_SYS_STATUS:
                self.follower_ep.send(mc.sys_status())
            elif msg_id == mc.MSG_ID_NAV_CONTROLLER_OUTPUT:
                own = self.own_state()
                centre = self.fc.loiter_centre
                bearing = math.atan2(centre[1] - own.east_m, centre[0] - own.north_m)
                self.follower_ep.send(mc.nav_controller_output(
                    self.sp.roll_rad, s.theta_rad, own.course_rad, bearing,
                    math.hypot(centre[0] - own.north_m, centre[1] - own.east_m),
                    self.sp.altitude_up_m - up, self.sp.airspeed_mps - s.airspeed_mps))
            elif msg_id == mc.MSG_ID_VFR_HUD:
                vs = s.airspeed_mps + noise_v * self.rng.standard_normal()
                throttle = self.world.twins[0].follower.last_cmds.throttle
                self.follower_ep.send(mc.vfr_hud(vs, float(np.hypot(*s.velocity_ned_mps[:2])), s.psi_rad, throttle,
                                                 up + self.origin_alt_m, -float(s.velocity_ned_mps[2])))
            elif msg_id == MSG_ID_GLOBAL_POSITION_INT:
                self.follower_ep.send(global_position_int(self.world.origin, t_s, s))
            elif msg_id == mc.MSG_ID_ATTITUDE:
                self.follower_ep.send(mc.attitude(t_s, s.phi_rad, s.theta_rad, s.psi_rad, s.p_rad_s, s.q_rad_s,
                                                  s.r_rad_s))
                self._attitude_sent = (int(round(t_s * 1000)), None)  # time stamped when sent (_emit)
        if lockstep:
            ts1 = int(round(t_s * 1e9)) + 1  # +1: never 0 (tc1 = 0 marks a request)
            self._timesync_pending = ts1
            self.follower_ep.send(mc.timesync(0, ts1))

    def _sense(self) -> None:
        # one world: the scalar forms of measure_body / add_noise / SensorTiming.step (same draws, same bits)
        leader, follower = self._views()
        m = add_noise_one(measure_body_one(leader.position_ned, follower.position_ned, follower.phi_rad,
                                           follower.theta_rad, follower.psi_rad), self.sensor, self.rng)
        k = int(self.timing.step_index[0])
        self._ring[k % self.timing.history] = (self.t_s, *m)
        source = self.timing.step_one(self.rng)
        if source is not None:
            t_sample, r, az, el = self._ring[source % self.timing.history]
            self.sensor_ep.send(mc.landing_target_body_frd(t_sample, r, az, el), self.sensor_tx)

    # -- inputs -------------------------------------------------------------------------------------

    def _endpoints(self) -> list[Endpoint]:
        eps = [self.follower_ep]
        for ep in (self.leader_ep, self.sensor_ep):
            if ep not in eps:
                eps.append(ep)
        return eps

    def _poll(self, endpoints: list[Endpoint] | None = None) -> bool:
        """Handle everything waiting on every endpoint (or on ``endpoints``, in the order of
        :meth:`_endpoints`); True if the lockstep barrier was answered."""
        answered = False
        own = None
        for ep in self._endpoints() if endpoints is None else endpoints:
            for msg in ep.receive():
                if ep is not self.follower_ep:
                    continue  # the leader's and the sensor's links only learn peers here
                kind = msg.get_type()
                if kind == "TIMESYNC":
                    if msg.tc1 == 0:  # a request: answer with our (sim) clock
                        self.follower_ep.send(mc.timesync(int(round(self.t_s * 1e9)) + 1, msg.ts1))
                    elif self._timesync_pending is not None and msg.ts1 == self._timesync_pending:
                        answered = True
                    continue
                if kind == "SET_ATTITUDE_TARGET" and self._attitude_sent is not None \
                        and msg.time_boot_ms == self._attitude_sent[0]:
                    self.setpoint_latency_s.append(msg.rx_wall_s - self._attitude_sent[1])
                    self._attitude_sent = None
                if own is None:
                    own = self.own_state()
                for reply in self.fc.handle(msg, self.t_s, own):
                    self.follower_ep.send(reply)
        return answered

    def _wait(self, until_wall: float, barrier: bool) -> bool:
        """Poll until the barrier is answered (if ``barrier``) or the wall time passes; True if answered."""
        eps = self._endpoints()
        socks = [ep.sock for ep in eps]
        ready = self._readable(eps, socks)
        while True:
            if ready and self._poll(ready) and barrier:
                return True
            left = until_wall - time.perf_counter()
            if left <= 0:
                return False
            readable = select.select(socks, [], [], left)[0]
            # only the sockets with something to read (a timeout: whatever came since, once more)
            ready = [ep for ep in eps if ep.sock in readable] if readable else self._readable(eps, socks)

    @staticmethod
    def _readable(eps: list[Endpoint], socks: list[socket.socket]) -> list[Endpoint]:
        """The endpoints with something to read now (one select, not a recv that finds nothing on each)."""
        readable = select.select(socks, [], [], 0)[0]
        return [ep for ep in eps if ep.sock in readable] if readable else []

    # -- main loop ------------------------------------------------------------------------------------

    def _say(self, event: str, **fields) -> None:
        self.out.write(json.dumps({"event": event, **fields}) + "\n")
        self.out.flush()

    def run(self) -> dict:
        cfg = self.cfg
        self._say("ready", ports={"follower": self.follower_ep.port, "leader": self.leader_ep.port,
                                  "sensor": self.sensor_ep.port}, dt_s=self.dt_s, steps=self.n_steps,
                  scenario=self.scenario.name)
        deadline = time.perf_counter() + cfg.start_timeout_s
        while not self.follower_ep.peers and time.perf_counter() < deadline and not self.stop_signal:
            self._wait(min(deadline, time.perf_counter() + 0.05), barrier=False)  # wait for a first peer
        self._wait(time.perf_counter() + 0.05, barrier=False)  # let it reach the other endpoints too
        lockstep = not cfg.realtime
        wall0 = time.perf_counter()
        next_status = wall0
        self._record_truth()
        while True:
            eps = self._endpoints()
            self._poll(self._readable(eps, [ep.sock for ep in eps]))
            if self.stop_signal and not self.end_reason:
                self.end_reason = f"stopped by {signal.Signals(self.stop_signal).name}"
            last = self.k >= self.n_steps or self.failed or self.world.failed[0] or bool(self.stop_signal)
            self._emit(lockstep and not last)
            if last:
                break
            # While the bridge computes this step's setpoints: what does not depend on them (the
            # truth row's write, the leader's next period and its broadcast; same results, same order)
            self._write_truth()
            self._fly_leader_ahead()
            # the next step's t_s, and the world's clock then (as JSBSimWorld.step will add it)
            self._leader_frames = self._leader_broadcast((self.k + 1) * self.dt_s, self.world.t_s + self.world.dt_s)
            if lockstep:
                if not self._wait(time.perf_counter() + cfg.lockstep_timeout_s, barrier=True):
                    self.lockstep_timeouts += 1
                self._timesync_pending = None
            else:
                self._wait(wall0 + (self.k + 1) * self.dt_s, barrier=False)
            own = self.own_state()
            self.sp = self.fc.setpoints(self.t_s, own, self.dt_s)
            self._step_world()
            self.k += 1
            self._record_truth()
            now = time.perf_counter()
            if now >= next_status:
                next_status = now + cfg.status_interval_s
                self._say("status", mode=mc.MODE_NAMES.get(self.fc.mode, self.fc.mode), forced=self.sp.roll_forced,
                          wall_s=now - wall0, **self.last_truth)
        if self.world.failed[0]:
            self.failed, self.end_reason = True, self.world.end_reason[0]
        wall = time.perf_counter() - wall0
        lat = np.array(self.setpoint_latency_s) * 1e6
        result = {"t_s": self.t_s, "steps": self.k, "wall_s": wall,
                  "sim_speedup": self.t_s / wall if wall > 0 else None,
                  "lockstep_timeouts": self.lockstep_timeouts, "failed": self.failed, "end_reason": self.end_reason,
                  "setpoint_latency_us": ({"median": float(np.median(lat)), "p90": float(np.percentile(lat, 90)),
                                           "p99": float(np.percentile(lat, 99)),
                                           "max": float(lat.max()), "n": len(lat)} if len(lat) else None),
                  "fc": dict(self.fc.stats), "sent": self.follower_ep.sent,
                  "received": {name: ep.rx_stats() for name, ep in (("follower", self.follower_ep),
                                                                     ("leader", self.leader_ep),
                                                                     ("sensor", self.sensor_ep))
                               if name == "follower" or ep is not self.follower_ep},
                  "signing": ({name: signing.stats(ep.rx) for name, ep in (("follower", self.follower_ep),
                                                                           ("leader", self.leader_ep),
                                                                           ("sensor", self.sensor_ep))
                               if name == "follower" or ep is not self.follower_ep}  # --single-port: once
                              if cfg.signing_key is not None else None)}
        self.close()
        self._say("done", **result)
        return result

    def close(self) -> None:
        if self._truth_file:
            self._write_truth()
            self._truth_file.close()
            self._truth_file = None
        for ep in self._endpoints():
            ep.sock.close()


def _mode(text: str) -> int:
    names = {v.lower(): k for k, v in mc.MODE_NAMES.items()}
    if text.lower() in names:
        return names[text.lower()]
    return int(text)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m formation_bridge.sim.flight_controller",
                                description=__doc__.split("\n")[0])
    p.add_argument("--scenario", default="circle_paper")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float)
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--follower-port", type=int, default=0)
    p.add_argument("--leader-port", type=int, default=0)
    p.add_argument("--sensor-port", type=int, default=0)
    p.add_argument("--single-port", action="store_true", help="leader and sensor on the follower's endpoint")
    p.add_argument("--realtime", action="store_true")
    p.add_argument("--lockstep-timeout", type=float, default=1.0, help="wall seconds to wait for the barrier")
    p.add_argument("--start-timeout", type=float, default=30.0)
    p.add_argument("--initial-mode", type=_mode, default=mc.MODE_GUIDED)
    p.add_argument("--truth-log", help="CSV of simulator truth per step")
    p.add_argument("--signing-key", metavar="FILE",
                   help="MAVLink 2 signing key file (32 raw bytes or 64 hex characters, mode 0600)")
    p.add_argument("--no-intent", action="store_true", help="the leader broadcasts no intent (its next segment)")
    a = p.parse_args(argv)
    try:
        key = signing.load_key(a.signing_key) if a.signing_key else None
        cfg = FcSimConfig(scenario=a.scenario, seed=a.seed, duration_s=a.duration, host=a.host,
                          follower_port=a.follower_port, leader_port=a.leader_port, sensor_port=a.sensor_port,
                          single_port=a.single_port, realtime=a.realtime, lockstep_timeout_s=a.lockstep_timeout,
                          start_timeout_s=a.start_timeout, initial_mode=a.initial_mode, truth_log=a.truth_log,
                          signing_key=key, leader_intent_interval_s=None if a.no_intent else 0.5)
        sim = FcSim(cfg)
    except Exception as err:  # bad scenario, key file etc.: one line for the parent
        sys.stdout.write(json.dumps({"event": "error", "message": f"{err.__class__.__name__}: {err}"}) + "\n")
        return 2

    def on_signal(signum, frame):  # finish the step, say "done" with the statistics, exit
        sim.stop_signal = signum

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, on_signal)
    try:
        sim.run()
    except BrokenPipeError:  # the parent went away
        sim.close()
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
