"""``formation-bridge sim --follower-endpoint URL``: our leader and sensor around an external follower.

The follower is somebody else's autopilot (ArduPlane SITL on ``tcp:127.0.0.1:5760``, say); the
world process (``python -m formation_bridge.sim.external_world``) simulates everything else:

- **leader**: one JSBSim aircraft behind its own autopilot flying the scenario's programme
  (as in ``sim``), broadcasting HEARTBEAT / ATTITUDE / VFR_HUD / NAV_CONTROLLER_OUTPUT under its own system id on the
  *leader* port;
- **relative sensor**: LANDING_TARGET (MAV_FRAME_BODY_FRD, the scenario's sensor profile) under
  the follower's system id, component 100, on the *sensor* port. Its truth is the leader's JSBSim
  state and the external follower's own navigation solution: GLOBAL_POSITION_INT (position,
  ground velocity) and ATTITUDE, requested with SET_MESSAGE_INTERVAL. That GPS truth is the
  simulator's, used here only; the bridge never sees it (below);
- **router**: the world holds the one connection to the external autopilot (``URL``; a TCP
  port of SITL takes one client) and relays it to the bridge over a loopback UDP *autopilot*
  port, frames passed through byte for byte (signatures included) in both directions; from the
  autopilot only what the bridge reads (:data:`ROUTED_MESSAGES`, an allowlist: no message with
  a position in it, VFR_HUD's altitude aside) and never the replies addressed to the world's own
  ground-station identity (sysid 255, component 190).

Start (:class:`StartSequence`): wait for the autopilot's HEARTBEAT -- an ArduPlane's
(MAV_TYPE_FIXED_WING, MAV_AUTOPILOT_ARDUPILOTMEGA) or exit 2: the mode numbers are Plane's -- (its
system id becomes the bridge's target) and a position fix (none within ``fix_timeout_s``: the
start fails). On the ground (disarmed, or below 20 m): ``TKOFF_ALT`` by PARAM_SET until its
PARAM_VALUE echo (the echoed value is the climb target; the parameter stays changed on the
autopilot), mode TAKEOFF (13), arm (retried while the pre-arm checks refuse) and wait for the
climb -- ArduPlane's TAKEOFF mode takes off once armed and loiters at TKOFF_ALT
(``ArduPlane/mode_takeoff.cpp``; MAV_CMD_NAV_TAKEOFF is QuadPlane-only). Airborne already:
straight on. Then, once the bridge is connected on all three of its links, GUIDED (15) by
MAV_CMD_DO_SET_MODE, retried until a HEARTBEAT shows it. The scenario's t = 0 is the moment the
world sees that heartbeat: the leader is placed from the follower's latest fix, moved to that
moment by its velocity, by the scenario's initial geometry read backwards (``follower_start``
drawn as ``eval`` draws it with the same seed, then the leader put where that geometry puts it,
in a local NED frame whose origin is under that fix at home altitude).

End: ``--duration``; the follower leaving GUIDED (a pilot or a failsafe); a collision or a lost
leader (range, as ``sim``: the formation's failure); a stop signal. The run itself fails
(``run_failed``; ``sim`` exits 1) on: the autopilot silent (heartbeats) or its link closed; its
attitude or position stream stale for ``stream_lost_s`` (after ``stale_s`` already no sensor sample
and the streams asked for again); a failed start; the bridge silent for ``bridge_silent_s`` (the
parent also stops the world when the bridge process exits). Hand-back (:meth:`ExternalWorld._hand_back`,
also after an exception): LOITER, only if the world itself put the aircraft into GUIDED and the
last heartbeat still shows GUIDED, once the bridge's commands have stopped (the event "ending": the
parent stops the bridge), DO_SET_MODE at most once a second; an autopilot gone silent
(frozen) is waited for up to ``frozen_wait_s`` and handed back when it comes back; otherwise nothing
is sent (a pilot's RTL stays RTL), and nothing over a lost link.

Clock: realtime only -- the external autopilot runs on its own. Scenario time counts wall
seconds from the GUIDED heartbeat's arrival; LANDING_TARGET ``time_usec`` is stamped on the
autopilot's clock (its ATTITUDE / GLOBAL_POSITION_INT boot time; offset = the largest of
autopilot minus wall time over the last 5 s), so the bridge's latency compensation works as in
``sim``. A fix's or an attitude's age is taken from its own time stamp on that clock. Truth
(``truth.csv``, the columns of :mod:`formation_bridge.sim.flight_controller` plus ``autopilot_t_s``) is the
leader's JSBSim state and the follower's last fix extrapolated to the step by its velocity (at
most ``stale_s``); air-relative velocities take the scenario's wind off (the external
simulator's wind should be set to match).

The world's events are JSON lines on a private copy of its original stdout; its stdout proper
goes to stderr (world.log), so nothing a library prints can reach the event pipe.

Tested against our own simulated FC run standalone (``python -m formation_bridge.sim.flight_controller
--realtime --initial-mode loiter``), standing in for ArduPlane SITL; see docs/mavlink.md
"External follower" for what a SITL run still has to show.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import select
import signal
import subprocess
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, NamedTuple, TextIO

import numpy as np

from formation_bridge.companion import codec as mc
from formation_bridge.errors import InputError
from formation_bridge.physics.relative import formation_offset_ned, relative_state, wrap_pi
from formation_bridge.sensors import add_noise, measure_body

MODE_TAKEOFF = 13
"""ArduPlane's TAKEOFF mode (custom_mode): takes off on arming, climbs to TKOFF_ALT, loiters there."""
GCS_SYSID = 255
GCS_COMPID = mc.mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190: the world talks to the autopilot as a ground station
MSG_ID_GLOBAL_POSITION_INT = mc.mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT

ROUTED_MESSAGES = frozenset({"HEARTBEAT", "ATTITUDE", "VFR_HUD", "SYS_STATUS", "COMMAND_ACK", "TIMESYNC",
                             "PARAM_VALUE"})
"""What the router hands on from the autopilot to the bridge: an allowlist, exactly what
:meth:`~formation_bridge.companion.bridge.BridgeCore.on_message` reads (HEARTBEAT, ATTITUDE, VFR_HUD,
COMMAND_ACK, TIMESYNC, PARAM_VALUE: the autopilot's limits) plus SYS_STATUS (a stream the bridge
asks for and counts). Everything else stays with the world: GLOBAL_POSITION_INT and every other
message with a position in it, but also NAV_CONTROLLER_OUTPUT (``wp_dist`` / ``xtrack_error`` come
from the position solution; the bridge reads nothing in it) and STATUSTEXT (logged to world.log
instead). VFR_HUD is the one
message here with a navigation-derived field: ``groundspeed`` (GPS velocity on a real autopilot;
the bridge never reads it) and ``alt`` (the EKF's altitude, baro-led by ArduPlane's default
``EK3_SRC1_POSZ`` = 1; the bridge reads it only as the base of a GUIDED_CHANGE_ALTITUDE command,
an altitude on the autopilot's own scale, and never feeds it to the estimator). docs/mavlink.md
"External follower"."""

CLOCK_WINDOW_S = 5.0
"""The autopilot clock offset is the largest over this many seconds of ATTITUDE / GLOBAL_POSITION_INT."""
LINK_ERRORS = (ConnectionResetError, ConnectionAbortedError, BrokenPipeError)

AIRBORNE_MIN_ALT_M = 20.0
"""Armed and at least this high above home: airborne, no takeoff."""
FOLLOWER_STREAMS_S = {MSG_ID_GLOBAL_POSITION_INT: 0.025, mc.MSG_ID_ATTITUDE: 0.025, mc.MSG_ID_VFR_HUD: 0.05}
"""What the world asks the autopilot for (40 Hz: ArduPlane's floor). The bridge asks for its own
streams on the same link; the last request for a message wins (ArduPilot keeps one interval per
channel), so ATTITUDE may end at the bridge's rate: the world extrapolates by the body rates."""


def _enum(prefix: str, value: int) -> str:
    """A MAVLink enum value by its name (``MAV_TYPE_QUADROTOR = 2``), for messages."""
    entry = mc.mavlink.enums.get(prefix, {}).get(value)
    return f"{entry.name} = {value}" if entry is not None else str(value)


def routed_to_bridge(msg) -> bool:
    """Whether the router hands an autopilot message on to the bridge: one of
    :data:`ROUTED_MESSAGES`, and not a reply addressed to the world's own ground-station identity."""
    if msg.get_type() not in ROUTED_MESSAGES:
        return False
    return getattr(msg, "target_system", None) != GCS_SYSID


# -- the follower's truth from its own navigation solution --------------------------------------------


class FollowerFix(NamedTuple):
    """One GLOBAL_POSITION_INT, as read (SI units)."""

    t_ap_s: float
    """Autopilot time (time_boot_ms), s."""
    lat_rad: float
    lon_rad: float
    alt_m: float
    """Altitude (AMSL as ArduPilot reports it; our FC: above the ellipsoid), m."""
    relative_alt_m: float
    """Above home, m."""
    velocity_ned_mps: np.ndarray
    """Ground velocity, m/s (3,)."""


def decode_global_position_int(msg) -> FollowerFix:
    return FollowerFix(msg.time_boot_ms / 1000.0, math.radians(msg.lat * 1e-7), math.radians(msg.lon * 1e-7),
                       msg.alt / 1000.0, msg.relative_alt / 1000.0,
                       np.array([msg.vx, msg.vy, msg.vz], dtype=float) / 100.0)


def fix_position_ned(origin, fix: FollowerFix) -> np.ndarray:
    """The fix in the NED frame of ``origin`` (:class:`~formation_bridge.sim.jsbsim_aircraft.NedOrigin`), m (3,)."""
    from formation_bridge.sim.jsbsim_aircraft import geodetic_to_ecef

    return origin.ned_from_ecef(geodetic_to_ecef(fix.lat_rad, fix.lon_rad, fix.alt_m))


class LeaderStart(NamedTuple):
    position_ned_m: np.ndarray
    course_rad: float
    """Air-relative course (= heading at zero sideslip), rad."""
    airspeed_mps: float
    program: list
    """The concrete leader programme (:func:`~formation_bridge.scenarios.sample_program`)."""


def leader_start(scenario, p_follower: np.ndarray, course_follower_rad: float, rng: np.random.Generator,
                 min_up_m: float = 30.0) -> LeaderStart:
    """Where the leader starts so the external follower sits at the scenario's initial geometry.

    Draws as :meth:`~formation_bridge.learning.env.FormationVecEnv.reset` draws (same order, same seed:
    the same ``follower_start``), then reads it backwards: the leader's course is the follower's
    minus the drawn course offset, its position the follower's minus the formation offset
    (:func:`~formation_bridge.physics.relative.formation_offset_ned`). Never lower than ``min_up_m``
    above the origin (a follower just off a takeoff; the elevation is then off by that much)."""
    from formation_bridge.scenarios import sample_program

    rng.integers(1)  # env: which scenario (one here)
    program = sample_program(scenario, rng)
    start, fs = scenario.leader.start, scenario.follower_start
    start.course_deg.sample(rng)  # env: the leader's course (here it follows from the follower's)
    r = float(fs.range_m.sample(rng))
    eta = math.radians(float(fs.eta_l_deg.sample(rng)))
    xi = math.radians(float(fs.xi_f_deg.sample(rng)))
    fs.airspeed_mps.sample(rng)  # env: the follower's airspeed (here the external one flies its own)
    offset = math.radians(float(fs.course_offset_deg.sample(rng)))
    chi_l = float(np.mod(course_follower_rad - offset, 2 * math.pi))
    p_l = np.asarray(p_follower, dtype=float) - formation_offset_ned(np.zeros(3), chi_l, r, eta, xi)
    p_l[2] = min(p_l[2], -min_up_m)
    return LeaderStart(p_l, chi_l, float(start.airspeed_mps), program)


# -- the start: arm, take off, GUIDED (decisions only; the shell sends) ------------------------------------


class StartAction(NamedTuple):
    kind: str
    """"param" (name, value), "mode" (custom mode), "arm", "disarm"."""
    value: Any = None
    name: str = ""


@dataclass
class StartSequence:
    """ArduPlane's way into GUIDED from the ground or from the air, as a function of what the
    autopilot reports (``update``); times are the caller's (wall) seconds.

    Phases: ``wait`` (a heartbeat and a fix) -> ``takeoff_param`` (PARAM_SET TKOFF_ALT until its
    PARAM_VALUE echo; the echoed value becomes :attr:`takeoff_alt_m`, the climb target) ->
    ``takeoff_mode`` -> ``arm`` -> ``climb`` (ground) -> ``guided`` -> ``started``; ``failed`` with
    ``reason`` after a timeout. It arms only while the heartbeat shows TAKEOFF: a mode that leaves
    TAKEOFF before arming, or on the runway after it (SITL's boot reverts to MANUAL), sends it back to
    ``takeoff_mode``, through ``disarm`` if it was armed."""

    takeoff_alt_m: float
    retry_s: float = 1.0
    arm_timeout_s: float = 120.0
    """SITL's pre-arm checks wait for the EKF (tens of seconds after boot)."""
    climb_timeout_s: float = 180.0
    guided_timeout_s: float = 15.0
    climb_margin_m: float = 5.0
    phase: str = "wait"
    reason: str = ""
    took_off: bool = False
    prearm: str = ""
    """The autopilot's last pre-arm complaint (STATUSTEXT "Arm: ..."), for the arm timeout's reason."""
    mode_lost: int = 0
    """How often the mode left TAKEOFF before the climb (the boot's MANUAL)."""
    _since: float | None = None
    _last_sent: float = -math.inf
    log: list = field(default_factory=list)

    def _go(self, phase: str, now: float) -> None:
        self.phase, self._since, self._last_sent = phase, now, -math.inf
        self.log.append((now, phase))

    def _due(self, now: float) -> bool:
        if now - self._last_sent >= self.retry_s:
            self._last_sent = now
            return True
        return False

    def _timeout(self, now: float, limit: float, what: str) -> bool:
        if self._since is not None and now - self._since > limit:
            self.phase, self.reason = "failed", f"{what} within {limit:g} s"
            self.log.append((now, f"failed: {self.reason}"))
            return True
        return False

    def _back_to_takeoff_mode(self, now: float, armed: bool, where: str) -> list[StartAction]:
        """The mode left TAKEOFF before the climb (SITL's boot puts MANUAL back): disarm first if armed,
        then ask for TAKEOFF again; the arm timeout keeps running (``_since`` of ``arm`` is kept)."""
        self.mode_lost += 1
        self.log.append((now, f"mode left TAKEOFF {where}" + (": disarming" if armed else "")))
        since = self._since
        if armed:
            self.phase = "disarm"
            self._last_sent = now
            return [StartAction("disarm")]
        self._go("takeoff_mode", now)
        self._since = since if since is not None else now
        return []

    def update(self, now: float, mode: int | None, armed: bool, relative_alt_m: float | None,
               bridge_ready: bool, takeoff_alt_echo_m: float | None = None) -> list[StartAction]:
        """``takeoff_alt_echo_m``: TKOFF_ALT as the autopilot's last PARAM_VALUE for it said (None: not
        heard since the PARAM_SET)."""
        if self.phase in ("started", "failed"):
            return []
        if self.phase == "wait":
            if mode is None or relative_alt_m is None:
                return []
            if armed and mode == MODE_TAKEOFF:
                self._go("climb", now)  # taking off already (somebody else started it): let it climb
            elif armed and relative_alt_m >= AIRBORNE_MIN_ALT_M:
                self._go("guided", now)
            else:
                self.took_off = True
                self._go("takeoff_param", now)
        if self.phase == "takeoff_param":
            if takeoff_alt_echo_m is not None and math.isfinite(takeoff_alt_echo_m):
                self.takeoff_alt_m = float(takeoff_alt_echo_m)  # what the autopilot will climb to
                self._go("takeoff_mode", now)
            elif self._timeout(now, self.guided_timeout_s, "no PARAM_VALUE echo of TKOFF_ALT"):
                return []
            else:
                return [StartAction("param", float(self.takeoff_alt_m), "TKOFF_ALT")] if self._due(now) else []
        if self.phase == "disarm":  # armed in a mode we did not ask for, on the ground
            if not armed:
                self._go("takeoff_mode", now)
            elif self._timeout(now, self.guided_timeout_s, "the autopilot armed outside TAKEOFF and did not disarm"):
                return []
            else:
                return [StartAction("disarm")] if self._due(now) else []
        if self.phase == "takeoff_mode":
            if mode == MODE_TAKEOFF:
                self._go("arm", now)
            elif self._timeout(now, self.guided_timeout_s, "no TAKEOFF mode"):
                return []
            elif self._due(now):
                return [StartAction("mode", MODE_TAKEOFF)]
            else:
                return []
        if self.phase == "arm":
            if mode != MODE_TAKEOFF:  # the autopilot's boot (or a pilot) changed the mode: follow it, never race it
                return self._back_to_takeoff_mode(now, armed, "before arming")
            if armed:
                self._go("climb", now)
            elif self._timeout(now, self.arm_timeout_s,
                               f"the autopilot did not arm ({self.prearm or 'pre-arm checks?'})"):
                return []
            else:
                return [StartAction("arm")] if self._due(now) else []
        if self.phase == "climb":
            on_ground = relative_alt_m is None or relative_alt_m < AIRBORNE_MIN_ALT_M
            if mode != MODE_TAKEOFF and on_ground and self.took_off:
                return self._back_to_takeoff_mode(now, armed, "on the runway")
            if relative_alt_m is not None and relative_alt_m >= self.takeoff_alt_m - self.climb_margin_m:
                self._go("guided", now)
            elif self._timeout(now, self.climb_timeout_s, f"the takeoff did not reach {self.takeoff_alt_m:g} m"):
                return []
            else:
                return []
        if self.phase == "guided":
            if not bridge_ready:
                self._since = now  # the GUIDED timeout runs once the bridge is there
                return []
            if mode == mc.MODE_GUIDED:
                self._go("started", now)
                return []
            if self._timeout(now, self.guided_timeout_s, "no GUIDED"):
                return []
            return [StartAction("mode", mc.MODE_GUIDED)] if self._due(now) else []
        return []


# -- the world process ----------------------------------------------------------------------------------


class ExternalUnreachable(Exception):
    """Nothing (or not an ArduPlane) heard from the external autopilot (bad input for the CLI: exit 2)."""


class AutopilotLost(Exception):
    """The link to the external autopilot closed (TCP EOF) or was reset: the run ends, no hand-back."""


@dataclass
class ExternalConfig:
    url: str
    scenario: str = "circle_paper"
    seed: int = 0
    duration_s: float | None = None
    host: str = "127.0.0.1"
    heartbeat_timeout_s: float = 10.0
    start_timeout_s: float = 420.0
    """The whole start (takeoff included) must be done within this."""
    bridge_timeout_s: float = 30.0
    heartbeat_lost_s: float = 5.0
    bridge_quiet_s: float = 0.3
    bridge_quiet_max_s: float = 2.0
    """At the end, the hand-back waits until no roll setpoint came from the bridge for ``bridge_quiet_s``
    (the parent stops the bridge on the "ending" event), at most ``bridge_quiet_max_s``: a speed change
    still on its way when LOITER takes would be answered FAILED, out of GUIDED."""
    heartbeat_silent_s: float = 1.5
    """The autopilot counts as silent (its main loop stopped: frozen) once its last heartbeat (ArduPilot: 1 Hz)
    is older than this: at the end, the hand-back then waits up to ``frozen_wait_s`` for it."""
    fix_timeout_s: float = 15.0
    """No GLOBAL_POSITION_INT this long after the first heartbeat: the start fails (stream refused, no GPS?)."""
    stale_s: float = 0.5
    """A fix or attitude older than this (autopilot clock): no sensor sample, streams asked for again."""
    stream_lost_s: float = 2.0
    """... older than this: the run fails (position / attitude stream lost)."""
    bridge_silent_s: float = 5.0
    """No frame from the bridge this long during the scenario: the run ends (the bridge is gone)."""
    hand_back_s: float = 3.5
    """How long the hand-back to ``end_mode`` waits for a heartbeat showing it (DO_SET_MODE once a second)."""
    frozen_wait_s: float = 30.0
    """How long the hand-back waits for a silent (frozen) autopilot to come back (:meth:`ExternalWorld._hand_back`)."""
    truth_log: str | None = None
    signing_key: Any = None
    status_interval_s: float = 0.5
    leader_interval_s: float = 0.05
    end_mode: int = mc.MODE_LOITER


TRUTH_COLUMNS_EXTERNAL = ("t_s", "leader_n_m", "leader_e_m", "leader_d_m", "follower_n_m", "follower_e_m",
                          "follower_d_m", "leader_airspeed_mps", "follower_airspeed_mps", "leader_roll_deg",
                          "follower_roll_deg", "r_m", "eta_l_deg", "eta_f_deg", "xi_f_deg", "e_r_m", "e_eta_deg",
                          "e_xi_deg", "mode", "roll_forced", "roll_sp_deg", "airspeed_sp_mps", "altitude_sp_m",
                          "autopilot_t_s")
"""fc_sim's truth columns (so ``sim``'s metrics and plots read them) plus the autopilot's clock.
``roll_forced`` / ``roll_sp_deg`` / ``airspeed_sp_mps`` / ``altitude_sp_m`` are the bridge's last
commands as the router relayed them (a roll counts as forced for ArduPlane's 3 s in GUIDED)."""


class ExternalWorld:
    """Leader, sensor and router around one external autopilot (module docstring)."""

    def __init__(self, cfg: ExternalConfig, out: TextIO = sys.stdout) -> None:
        from formation_bridge.companion.bridge import Link, parse_link_url
        from formation_bridge.learning.env import EnvConfig
        from formation_bridge.physics.airframe import load_airframe
        from formation_bridge.scenarios import load_scenario

        self.cfg = cfg
        self.out = out
        self.airframe = load_airframe(None)
        self.scenario = load_scenario(cfg.scenario, self.airframe)
        self.sensor = self.scenario.sensor_profile
        env_cfg = EnvConfig()
        self.collision_range_m, self.lost_range_m = env_cfg.collision_range_m, env_cfg.lost_range_m
        self.dt_s = 1.0 / self.scenario.control_hz
        self.duration_s = float(cfg.duration_s or self.scenario.duration_s)
        self.n_steps = int(round(self.duration_s / self.dt_s))
        self.rng_start = np.random.default_rng(cfg.seed)
        self.rng = np.random.default_rng([cfg.seed, 0xE7])
        """Sensor noise, dropouts and the leader broadcast's noise."""
        self.wind_ned = np.asarray(self.scenario.wind.ned, dtype=float)
        addr = parse_link_url(cfg.url, "--follower-endpoint")
        self.ext = Link(addr, {"autopilot"}, sysid=GCS_SYSID, target_sysid=0, compid=GCS_COMPID,
                        signing_key=cfg.signing_key, link_id=3, flag="--follower-endpoint")
        if hasattr(self.ext.conn, "handle_eof"):  # TCP: pymavlink prints (to stdout) and reads on after EOF
            self.ext.conn.handle_eof = self._lost_eof
            self.ext.conn.handle_disconnect = self._lost_reset
        self.target_sysid: int | None = None
        self.mode: int | None = None
        self.armed = False
        self.last_heartbeat_wall: float | None = None
        self.modes_seen: list[str] = []
        self.fix: FollowerFix | None = None
        self.att: Any = None
        self.airspeed_f: float | None = None
        self.clock_offset_s: float | None = None
        """Autopilot time minus wall (monotonic) time, s: the largest over the last
        :data:`CLOCK_WINDOW_S` (the least delayed message; a window, so a drift either way is followed)."""
        self._offsets: deque = deque()
        self.guided_by_world = False
        """The world's DO_SET_MODE put the aircraft into GUIDED and no heartbeat has shown another mode since."""
        self._guided_asked = False
        self.lost = ""
        """Why the link to the autopilot is gone (TCP EOF / reset), or empty."""
        self.hand_back: dict = {"sent": 0, "result": "not needed"}
        self.params: dict[str, float] = {}
        """PARAM_VALUEs heard (name -> value)."""
        self.last_bridge_wall: float | None = None
        self.router = self.leader_ep = self.sensor_ep = None
        self.bridge_cmds = {"roll_rad": None, "roll_wall": -math.inf, "airspeed_mps": None, "altitude_amsl_m": None}
        self.stats = {"from_autopilot": 0, "to_bridge": 0, "kept": 0, "from_bridge": 0, "set_attitude_target": 0,
                      "change_speed": 0, "change_altitude": 0, "samples_skipped": 0}
        self.stop_signal = 0
        self.seq: StartSequence | None = None
        self.failed = False
        self.run_failed = ""
        """Why the run itself failed (the autopilot, its link or its telemetry lost; the start; the bridge):
        exit 1. Empty for a flight that ran (a collision or a lost leader is the formation's failure)."""
        self.autopilot_silent = False
        """The run ended on the autopilot's heartbeat or ATTITUDE going silent (frozen, say): the hand-back
        waits up to ``frozen_wait_s`` for it to come back (:meth:`_hand_back`)."""
        self.end_reason = ""
        self._truth_file = None
        self._truth = None
        self.last_truth: dict = {}

    # -- the link to the autopilot, and the router ---------------------------------------------------

    def _lost_eof(self) -> None:
        self.lost = "the autopilot closed the TCP connection"
        raise AutopilotLost(self.lost)

    def _lost_reset(self) -> None:
        self.lost = "the TCP connection was reset"
        raise AutopilotLost(self.lost)

    def _send_ext(self, msg) -> None:
        if self.lost:
            return
        try:
            self.ext.send(msg)
        except LINK_ERRORS as err:
            self.lost = f"sending failed ({err.strerror or err})"
            raise AutopilotLost(self.lost) from None

    def _on_ext(self, msg, now: float) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return
        self.stats["from_autopilot"] += 1
        src = msg.get_srcSystem()
        if kind == "HEARTBEAT":
            hb = mc.decode_heartbeat(msg)
            if hb.is_autopilot and msg.get_srcComponent() == mc.AUTOPILOT_COMPONENT and (
                    self.target_sysid is None or src == self.target_sysid):
                if self.target_sysid is None:
                    mav = mc.mavlink
                    if hb.mav_type != mav.MAV_TYPE_FIXED_WING or hb.autopilot != mav.MAV_AUTOPILOT_ARDUPILOTMEGA:
                        raise ExternalUnreachable(f"not an ArduPlane (type {_enum('MAV_TYPE', hb.mav_type)}, "
                                                  f"autopilot {_enum('MAV_AUTOPILOT', hb.autopilot)})")
                    self.target_sysid = src
                    self.ext.conn.target_system = src
                if hb.custom_mode != self.mode:
                    self.modes_seen.append(mc.MODE_NAMES.get(hb.custom_mode, str(hb.custom_mode))
                                           if hb.custom_mode != MODE_TAKEOFF else "TAKEOFF")
                    if hb.custom_mode == mc.MODE_GUIDED:
                        self.guided_by_world = self._guided_asked
                    else:  # out of GUIDED (a pilot, a failsafe, or the hand-back): no longer ours to hand back
                        self.guided_by_world = self._guided_asked = False
                self.mode, self.armed, self.last_heartbeat_wall = hb.custom_mode, hb.armed, now
        elif src == self.target_sysid and msg.get_srcComponent() == mc.AUTOPILOT_COMPONENT:
            if kind == "GLOBAL_POSITION_INT":
                self.fix = decode_global_position_int(msg)
                self._clock(self.fix.t_ap_s, now)
            elif kind == "ATTITUDE":
                if all(math.isfinite(v) for v in (msg.roll, msg.pitch, msg.yaw, msg.rollspeed, msg.pitchspeed,
                                                   msg.yawspeed)):
                    self.att = msg  # a non-finite one is dropped: the last good one ages (stale rule)
                    self._clock(msg.time_boot_ms / 1000.0, now)
            elif kind == "VFR_HUD":
                if math.isfinite(msg.airspeed):
                    self.airspeed_f = float(msg.airspeed)
            elif kind == "PARAM_VALUE":
                name = msg.param_id.decode(errors="replace") if isinstance(msg.param_id, bytes) else msg.param_id
                self.params[name.rstrip("\x00")] = float(msg.param_value)
            elif kind == "STATUSTEXT":
                sys.stderr.write(f"autopilot: {msg.text}\n")
                text = str(msg.text)
                if text.startswith(("Arm: ", "PreArm: ")) and self.seq is not None:
                    self.seq.prearm = text
        if self.router is not None and routed_to_bridge(msg):
            self.router.transmit(msg.get_msgbuf())
            self.stats["to_bridge"] += 1
        elif getattr(msg, "target_system", None) != GCS_SYSID:
            self.stats["kept"] += 1

    def _clock(self, t_ap_s: float, now: float) -> None:
        offset = t_ap_s - now
        q = self._offsets
        if self.clock_offset_s is not None and offset < self.clock_offset_s - 2.0:
            q.clear()  # a jump back of > 2 s: the autopilot rebooted
        while q and q[-1][1] <= offset:  # a sliding-window maximum: the deque's offsets decrease
            q.pop()
        q.append((now, offset))
        while q[0][0] < now - CLOCK_WINDOW_S:
            q.popleft()
        self.clock_offset_s = q[0][1]

    def _on_bridge(self, msg, now: float) -> None:
        """A frame from the bridge: passed on unchanged; its commands noted for the truth log."""
        self.stats["from_bridge"] += 1
        self.last_bridge_wall = now
        if not self.lost:
            try:
                self.ext.conn.write(msg.get_msgbuf())
            except LINK_ERRORS as err:
                self.lost = f"sending failed ({err.strerror or err})"
                raise AutopilotLost(self.lost) from None
        kind = msg.get_type()
        if kind == "SET_ATTITUDE_TARGET":
            o = mc.decode_set_attitude_target(msg)
            self.stats["set_attitude_target"] += 1
            if o.roll and math.isfinite(o.roll_rad):
                self.bridge_cmds.update(roll_rad=o.roll_rad, roll_wall=now)
        elif kind == "COMMAND_INT" and msg.command == mc.mavlink.MAV_CMD_GUIDED_CHANGE_SPEED:
            self.stats["change_speed"] += 1
            if math.isfinite(msg.param2):
                self.bridge_cmds["airspeed_mps"] = float(msg.param2)
        elif kind == "COMMAND_INT" and msg.command == mc.mavlink.MAV_CMD_GUIDED_CHANGE_ALTITUDE:
            self.stats["change_altitude"] += 1
            if math.isfinite(msg.z):
                self.bridge_cmds["altitude_amsl_m"] = float(msg.z)

    def _pump(self, until_wall: float, stop_early: bool = True) -> None:
        """Relay and read everything until ``until_wall`` (monotonic s); with ``stop_early``, return at
        once after a stop signal. AutopilotLost when the autopilot's link closes."""
        while True:
            now = time.monotonic()
            if not self.lost:
                try:
                    while (msg := self.ext.recv()) is not None:
                        self._on_ext(msg, now)
                except AutopilotLost as err:
                    self.lost = str(err)
                    raise
                except LINK_ERRORS as err:
                    self.lost = f"the connection failed ({err.strerror or err})"
                    raise AutopilotLost(self.lost) from None
            for ep in (self.router, self.leader_ep, self.sensor_ep):
                if ep is None:
                    continue
                for msg in ep.receive():
                    if ep is self.router:
                        self._on_bridge(msg, now)
            left = until_wall - time.monotonic()
            if left <= 0 or (stop_early and self.stop_signal):
                return
            socks = ([] if self.lost else [self.ext.fileno()]) + [
                ep.sock for ep in (self.router, self.leader_ep, self.sensor_ep) if ep is not None]
            try:
                select.select(socks, [], [], left)
            except (OSError, ValueError):
                time.sleep(min(left, 0.01))

    # -- start ------------------------------------------------------------------------------------------

    def _say(self, event: str, **fields) -> None:
        self.out.write(json.dumps({"event": event, **fields}) + "\n")
        self.out.flush()

    def _open(self) -> None:
        from formation_bridge.sim.flight_controller import Endpoint

        deadline = time.monotonic() + self.cfg.heartbeat_timeout_s
        try:
            self._send_ext(mc.heartbeat_companion(mc.mavlink.MAV_TYPE_GCS))  # a udpout peer learns us from this
            next_hb = time.monotonic() + 1.0
            while self.target_sysid is None:
                if time.monotonic() > deadline:
                    raise ExternalUnreachable(f"no autopilot HEARTBEAT within {self.cfg.heartbeat_timeout_s:g} s")
                if self.stop_signal:
                    raise ExternalUnreachable("stopped before the autopilot was heard")
                self._pump(min(deadline, time.monotonic() + 0.1))
                if time.monotonic() > next_hb:
                    next_hb += 1.0
                    self._send_ext(mc.heartbeat_companion(mc.mavlink.MAV_TYPE_GCS))
        except AutopilotLost as err:
            raise ExternalUnreachable(f"{err} before a HEARTBEAT") from None
        self.first_heartbeat_wall = time.monotonic()
        from formation_bridge.sim.jsbsim_world import envelope_trim

        envelope_trim(self.airframe)  # the leader's start trim, flown now (~1 s; cached), not at the scenario's start
        sysid = self.target_sysid
        self.leader_sysid = mc.LEADER_SYSID if sysid != mc.LEADER_SYSID else mc.LEADER_SYSID + 1
        key = self.cfg.signing_key
        self.router = Endpoint(self.cfg.host, 0, GCS_SYSID, GCS_COMPID)  # pass-through: never signs or checks
        self.leader_ep = Endpoint(self.cfg.host, 0, self.leader_sysid, mc.AUTOPILOT_COMPONENT, key, 1)
        self.sensor_ep = Endpoint(self.cfg.host, 0, sysid, mc.SENSOR_COMPONENT, key, 2)

    def _request_streams(self) -> None:
        for msg_id, interval in FOLLOWER_STREAMS_S.items():
            self._send_ext(mc.set_message_interval(self.target_sysid, msg_id, interval))

    def _start(self) -> StartSequence:
        seq = self.seq
        deadline = time.monotonic() + self.cfg.start_timeout_s
        bridge_deadline = time.monotonic() + self.cfg.bridge_timeout_s
        next_streams = next_hb = time.monotonic()
        while seq.phase not in ("started", "failed"):
            now = time.monotonic()
            if self.stop_signal:
                seq.phase, seq.reason = "failed", f"stopped by {signal.Signals(self.stop_signal).name}"
                break
            if now > deadline:
                seq.phase, seq.reason = "failed", f"start not done within {self.cfg.start_timeout_s:g} s"
                break
            if self.last_heartbeat_wall is not None and now - self.last_heartbeat_wall > self.cfg.heartbeat_lost_s:
                seq.phase, seq.reason = "failed", f"external autopilot silent for {self.cfg.heartbeat_lost_s:g} s"
                break
            if self.fix is None and now - self.first_heartbeat_wall > self.cfg.fix_timeout_s:
                seq.phase, seq.reason = "failed", (f"no GLOBAL_POSITION_INT within {self.cfg.fix_timeout_s:g} s "
                                                   "(stream refused, or no GPS fix?)")
                break
            # all three of the bridge's links heard from (its heartbeats): the leader and the sensor reach it too
            bridge_ready = bool(self.router.peers and self.leader_ep.peers and self.sensor_ep.peers)
            if not bridge_ready and now > bridge_deadline:
                seq.phase, seq.reason = "failed", f"the bridge did not connect within {self.cfg.bridge_timeout_s:g} s"
                break
            if now >= next_streams and (self.fix is None or self._age(self.fix.t_ap_s, now) > self.cfg.stale_s):
                next_streams = now + 1.0  # until the position flows (an ACK does not say which request)
                self._request_streams()
            if now >= next_hb:
                next_hb = now + 1.0
                self._send_ext(mc.heartbeat_companion(mc.mavlink.MAV_TYPE_GCS))
            rel_alt = (self.fix.relative_alt_m if self.fix is not None and self._age(self.fix.t_ap_s, now) < 1.0
                       else None)
            phase = seq.phase
            for action in seq.update(now, self.mode, self.armed, rel_alt, bridge_ready, self.params.get("TKOFF_ALT")):
                self._send_ext(self._action_message(action))
            if seq.phase != phase:
                self._say("start", phase=seq.phase, mode=self.modes_seen[-1:], relative_alt_m=rel_alt)
            self._pump(now + 0.05)
        return seq

    def _action_message(self, action: StartAction):
        t = self.target_sysid
        if action.kind == "param":
            self.params.pop(action.name, None)  # the echo of this PARAM_SET is what counts
            return mc.mavlink.MAVLink_param_set_message(t, mc.AUTOPILOT_COMPONENT, action.name.encode(),
                                                        float(action.value), mc.mavlink.MAV_PARAM_TYPE_REAL32)
        if action.kind == "mode":
            if int(action.value) == mc.MODE_GUIDED and self.mode != mc.MODE_GUIDED:
                self._guided_asked = True
            return mc.do_set_mode(t, int(action.value))
        return mc.arm(t, action.kind == "arm")

    # -- the scenario ------------------------------------------------------------------------------------

    def _place(self) -> float:
        """The origin under the follower's fix (at home altitude) and the leader around it; returns
        the wall time the follower's position was taken for (the scenario's t = 0)."""
        from formation_bridge.scenarios import ProgramTable
        from formation_bridge.sim.jsbsim_aircraft import InitialState, NedOrigin
        from formation_bridge.sim.jsbsim_world import AUTOPILOT_HZ, envelope_trim, physics_hz_for
        from formation_bridge.sim.twin import AutopilotTrim, PilotedAircraft

        fix = self.fix
        self.origin = NedOrigin(math.degrees(fix.lat_rad), math.degrees(fix.lon_rad), fix.alt_m - fix.relative_alt_m)
        self.home_amsl_m = fix.alt_m - fix.relative_alt_m
        model = self.airframe.jsbsim_model
        physics_hz = physics_hz_for(1.0 / self.dt_s)
        self.steps_per_control = max(1, round(physics_hz / (1.0 / self.dt_s)))
        self.leader = PilotedAircraft(model, dt_s=1.0 / physics_hz, origin=self.origin,
                                      autopilot_every=max(1, round(physics_hz / AUTOPILOT_HZ)))
        trim = envelope_trim(self.airframe)
        # the follower where it is now (the first step follows at once): the geometry holds at t = 0
        t0_wall = time.monotonic()
        p_f, v_f = self._follower_now(t0_wall)
        v_air = v_f - self.wind_ned
        start = leader_start(self.scenario, p_f, math.atan2(v_air[1], v_air[0]), self.rng_start)
        seg = start.program[0]
        alpha, theta_int, throttle_int = trim.at(start.airspeed_mps, seg.roll_rad)
        gamma = math.asin(max(-0.95, min(0.95, seg.climb_mps / start.airspeed_mps)))
        self.leader.reset(InitialState(tuple(float(x) for x in start.position_ned_m), start.airspeed_mps,
                                       start.course_rad, gamma, seg.roll_rad, alpha),
                          tuple(float(w) for w in self.wind_ned), trim=AutopilotTrim(theta_int, throttle_int))
        self.program = ProgramTable([start.program])
        self.leader_state = self.leader.state()
        from formation_bridge.sensors import SensorTiming

        self.timing = SensorTiming(self.sensor, self.dt_s, 1)
        self._ring: list = [None] * self.timing.history
        self.follower_start = {"position_ned_m": [float(x) for x in p_f],
                               "leader_position_ned_m": [float(x) for x in start.position_ned_m],
                               "origin": [self.origin.lat_deg, self.origin.lon_deg, self.origin.alt_m]}
        return t0_wall

    def _age(self, t_ap_s: float, now: float) -> float:
        """How old a message stamped ``t_ap_s`` on the autopilot clock is at wall time ``now``, s."""
        return self._autopilot_time(now) - t_ap_s

    def _follower_now(self, now: float) -> tuple[np.ndarray, np.ndarray]:
        """The follower's NED position at wall time ``now`` (its last fix moved by its velocity from
        the fix's own time stamp, by at most ``stale_s`` either way) and its ground velocity."""
        fix = self.fix
        p = fix_position_ned(self.origin, fix)
        lim = self.cfg.stale_s
        return p + fix.velocity_ned_mps * min(max(self._age(fix.t_ap_s, now), -lim), lim), fix.velocity_ned_mps

    def _follower_attitude(self, now: float) -> tuple[float, float, float]:
        a = self.att
        if a is None:
            return 0.0, 0.0, 0.0
        dt = min(max(self._age(a.time_boot_ms / 1000.0, now), -0.2), 0.2)
        return float(a.roll + a.rollspeed * dt), float(a.pitch + a.pitchspeed * dt), float(a.yaw + a.yawspeed * dt)

    def _autopilot_time(self, now: float) -> float:
        return now + (self.clock_offset_s or 0.0)

    def _step(self, k: int, now: float, sense: bool = True) -> None:
        """Sense, broadcast and log at scenario step ``k`` (the leader already stepped to it). Without
        ``sense`` (the follower's fix or attitude is stale) no sample enters the sensor's ring."""
        t_s = k * self.dt_s
        s = self.leader_state
        p_f, v_f = self._follower_now(now)
        phi_f, theta_f, psi_f = self._follower_attitude(now)
        from formation_bridge.sim.flight_controller import leader_intent, leader_streams

        # leader broadcast (its own autopilot's streams, as fc_sim sends them)
        t_us = int(round(t_s * 1e6))
        if t_us >= self._leader_next_us:
            self._leader_next_us = t_us + int(round(self.cfg.leader_interval_s * 1e6))
            if t_us >= self._leader_hb_next_us:
                self._leader_hb_next_us = t_us + 1_000_000
                self.leader_ep.send(mc.heartbeat_autopilot(mc.MODE_AUTO, True))
            for msg in leader_streams(t_s, s, self.sensor, self.rng, self.program.commands(np.array([t_s]))):
                self.leader_ep.send(msg)
            if t_us >= self._leader_intent_next_us:  # its intent at 2 Hz, as fc_sim's leader sends it
                self._leader_intent_next_us = t_us + 500_000
                for msg in leader_intent(t_s, self.program, np.array([t_s])):
                    self.leader_ep.send(msg)
        # sensor: a sample now enters the latency ring, what arrives now goes out, stamped on the autopilot clock
        m = add_noise(measure_body(s.position_ned_m[None], p_f[None], np.array([phi_f]), np.array([theta_f]),
                                   np.array([psi_f])), self.sensor, self.rng)
        kk = self.timing.step_index[0]
        sample = (self._autopilot_time(now), float(m.range_m[0]), float(m.azimuth_rad[0]), float(m.elevation_rad[0]))
        ok = sense and sample[1] > 0 and all(math.isfinite(v) for v in sample)  # NaN never reaches the wire
        self._ring[kk % self.timing.history] = sample if ok else None
        arrived, source = self.timing.step(self.rng)
        if arrived[0] and (held := self._ring[int(source[0]) % self.timing.history]) is not None:
            t_sample, r, az, el = held
            self.sensor_ep.send(mc.landing_target_body_frd(max(t_sample, 0.0), r, az, el))
        self.stats["samples_skipped"] += int(not ok)
        self._record(t_s, now, s, p_f, v_f, phi_f)

    def _record(self, t_s: float, now: float, s, p_f: np.ndarray, v_f: np.ndarray, phi_f: float) -> None:
        v_air_f = v_f - self.wind_ned
        rel = relative_state(s.position_ned_m, s.air_velocity_ned_mps, p_f, v_air_f)
        f = self.scenario.formation
        e_r = float(rel.r - f.range_m)
        e_eta = float(wrap_pi(rel.eta_l - f.eta_l_rad))
        e_xi = float(rel.xi_f - f.xi_f_rad)
        self.last_truth = {"t_s": t_s, "r": float(rel.r), "e_r": e_r, "e_eta_deg": math.degrees(e_eta),
                           "e_xi_deg": math.degrees(e_xi)}
        if rel.r < self.collision_range_m:
            self.failed, self.end_reason = True, f"collision (r = {float(rel.r):.1f} m)"
        elif rel.r > self.lost_range_m:
            self.failed, self.end_reason = True, f"leader lost (r = {float(rel.r):.0f} m)"
        if self._truth is None:
            return
        c = self.bridge_cmds
        forced = self.mode == mc.MODE_GUIDED and now - c["roll_wall"] < 3.0
        roll_sp = c["roll_rad"] if forced else phi_f
        airspeed_f = self.airspeed_f if self.airspeed_f is not None else float(np.linalg.norm(v_air_f))
        airspeed_sp = c["airspeed_mps"] if c["airspeed_mps"] is not None else airspeed_f
        alt_sp = (c["altitude_amsl_m"] - self.home_amsl_m) if c["altitude_amsl_m"] is not None else -float(p_f[2])
        mode = mc.MODE_NAMES.get(self.mode, "TAKEOFF" if self.mode == MODE_TAKEOFF else str(self.mode))
        row = (t_s, *s.position_ned_m, *p_f, s.airspeed_mps, airspeed_f, math.degrees(s.phi_rad), math.degrees(phi_f),
               float(rel.r), math.degrees(float(rel.eta_l)), math.degrees(float(rel.eta_f)),
               math.degrees(float(rel.xi_f)), e_r, math.degrees(e_eta), math.degrees(e_xi))
        self._truth.writerow([f"{v:.3f}" if i < 11 else f"{v:.4f}" for i, v in enumerate(row)]
                             + [mode, int(forced), f"{math.degrees(roll_sp):.4f}", f"{airspeed_sp:.4f}",
                                f"{alt_sp:.3f}", f"{self._autopilot_time(now):.3f}"])

    def run(self) -> dict:
        self._open()
        self._say("ready", ports={"autopilot": self.router.port, "leader": self.leader_ep.port,
                                  "sensor": self.sensor_ep.port}, target_sysid=self.target_sysid,
                  leader_sysid=self.leader_sysid, dt_s=self.dt_s, steps=self.n_steps, scenario=self.scenario.name)
        takeoff_alt = min(max(float(self.scenario.leader.start.altitude_m), 30.0), 200.0)  # TKOFF_ALT: 0-200 m
        self.seq = seq = StartSequence(takeoff_alt)
        result: dict[str, Any] = {}
        self._k = 0
        wall0 = time.monotonic()
        try:
            wall0 = self._fly(result)
        except AutopilotLost:
            self.failed, self.end_reason = True, f"autopilot lost: {self.lost}"
            self.run_failed = self.end_reason
        finally:  # whatever ended the run (an exception included): the hand-back, by rule 1 (_hand_back)
            self._hand_back()
        k = self._k
        result["start"] = {"phases": [p for _, p in seq.log], "took_off": seq.took_off,
                           "takeoff_alt_m": seq.takeoff_alt_m if seq.took_off else None,
                           "mode_lost": seq.mode_lost, "prearm": seq.prearm or None,
                           "left": self.left_state()}
        wall = time.monotonic() - wall0
        t_s = k * self.dt_s
        result.update({"t_s": t_s, "steps": k, "wall_s": wall, "sim_speedup": t_s / wall if wall > 0 else None,
                       "clock": "realtime", "lockstep_timeouts": None, "failed": self.failed,
                       "end_reason": self.end_reason, "target_sysid": self.target_sysid,
                       "leader_sysid": getattr(self, "leader_sysid", None), "modes": self.modes_seen,
                       "router": dict(self.stats), "fc": None, "external": self.cfg.url,
                       "link": self.ext.stats(), "hand_back": self.hand_back, "autopilot_lost": self.lost or None,
                       "run_failed": self.run_failed or None,
                       "torch_imported": "torch" in sys.modules})
        self.close()
        self._say("done", **result)
        return result

    def _fly(self, result: dict) -> float:
        """The start, then the scenario; returns the scenario's wall-clock origin."""
        from formation_bridge.sim.autopilot import Setpoints

        cfg = self.cfg
        seq = self._start()
        if seq.phase == "failed":
            self.failed, self.end_reason = True, f"start failed: {seq.reason}"
            self.run_failed = self.end_reason
            self._disarm_on_ground(seq)
            return time.monotonic()
        t0_wall = self._place()
        if cfg.truth_log:
            self._truth_file = open(cfg.truth_log, "w", newline="")  # noqa: SIM115
            self._truth = csv.writer(self._truth_file)
            self._truth.writerow(TRUTH_COLUMNS_EXTERNAL)
        self._leader_next_us = self._leader_hb_next_us = self._leader_intent_next_us = 0
        # Scenario time k dt is wall time wall0 + k dt, for both aircraft: the leader steps by it, the
        # follower's fix is moved to it (the step itself runs a little later: _pump waits for it)
        wall0 = t0_wall
        next_status = next_gcs_hb = next_streams = wall0
        if self.last_bridge_wall is None:
            self.last_bridge_wall = wall0
        k = 0
        while True:
            now = wall0 + k * self.dt_s
            fix_age = self._age(self.fix.t_ap_s, now)
            att_age = self._age(self.att.time_boot_ms / 1000.0, now) if self.att is not None else now - wall0
            stale = fix_age > cfg.stale_s or att_age > cfg.stale_s
            self._step(k, now, sense=not stale)
            self._k = k
            now = time.monotonic()
            if stale and now >= next_streams:
                next_streams = now + 1.0  # the streams may have been reset (a reboot) or cut: ask again
                self._request_streams()
            if self.stop_signal and not self.end_reason:
                self.end_reason = f"stopped by {signal.Signals(self.stop_signal).name}"
            # the run itself failed (exit 1): the autopilot, its streams or the bridge lost; a collision or
            # a lost leader (set by _step) is the formation's failure, not the run's
            fault = ""
            if self.last_heartbeat_wall is not None and now - self.last_heartbeat_wall > cfg.heartbeat_lost_s:
                fault = f"external autopilot silent for {cfg.heartbeat_lost_s:g} s"
            elif att_age > cfg.stream_lost_s:
                fault = f"attitude stream lost (no ATTITUDE for {cfg.stream_lost_s:g} s)"
            elif fix_age > cfg.stream_lost_s:
                fault = f"position stream lost (no GLOBAL_POSITION_INT for {cfg.stream_lost_s:g} s)"
            elif now - self.last_bridge_wall > cfg.bridge_silent_s and not self.end_reason:
                fault = f"the bridge went silent for {cfg.bridge_silent_s:g} s"
            if fault:
                self.failed, self.end_reason = True, fault
                self.run_failed = self.run_failed or fault
                # its main loop stopped (frozen) or its heartbeat or attitude was cut: the hand-back waits for it
                self.autopilot_silent = not fault.startswith(("position", "the bridge"))
                if self.last_heartbeat_wall is not None and now - self.last_heartbeat_wall > cfg.heartbeat_silent_s:
                    self.autopilot_silent = True  # (all of its streams stop together: the first one seen is any)
            elif self.mode != mc.MODE_GUIDED and not self.end_reason:
                self.end_reason = f"the external follower left GUIDED (mode {self.modes_seen[-1]})"
            if k >= self.n_steps or self.failed or self.end_reason or self.leader.ended:
                break
            if now >= next_status:
                next_status = now + cfg.status_interval_s
                self._say("status", mode=self.modes_seen[-1] if self.modes_seen else "",
                          forced=self.mode == mc.MODE_GUIDED and now - self.bridge_cmds["roll_wall"] < 3.0,
                          wall_s=now - wall0, **self.last_truth)
            cmds = self.program.commands(np.array([k * self.dt_s]))
            self.leader.fly(Setpoints(float(cmds.roll_rad[0]), float(cmds.airspeed_mps[0]), None,
                                      float(cmds.climb_mps[0])), self.steps_per_control)
            self.leader_state = self.leader.state()
            k += 1
            self._k = k
            if now >= next_gcs_hb:  # a ground station's heartbeat (ArduPilot's GCS failsafe, if enabled)
                next_gcs_hb = now + 1.0
                self._send_ext(mc.heartbeat_companion(mc.mavlink.MAV_TYPE_GCS))
            self._pump(wall0 + k * self.dt_s)
        if self.leader.ended and not self.end_reason:
            self.failed, self.end_reason = True, f"leader {self.leader.aircraft.end_reason}"
        result["follower_start"] = self.follower_start
        return wall0

    def left_state(self) -> str:
        """The state the autopilot was last seen in (armed or not, mode, height above home)."""
        if self.target_sysid is None or self.mode is None:
            return "never heard"
        mode = mc.MODE_NAMES.get(self.mode, "TAKEOFF" if self.mode == MODE_TAKEOFF else str(self.mode))
        height = f" at {self.fix.relative_alt_m:.0f} m" if self.fix is not None else ""
        stale = " (then lost)" if self.lost else ""
        return f"{'armed' if self.armed else 'disarmed'} in {mode}{height}{stale}"

    def _disarm_on_ground(self, seq: StartSequence) -> None:
        """After a failed start: a plane the world armed that is still on the ground is disarmed
        (MAV_CMD_COMPONENT_ARM_DISARM once a second until a heartbeat shows it, for ``hand_back_s``)."""
        on_ground = self.fix is None or self.fix.relative_alt_m < AIRBORNE_MIN_ALT_M
        if not (seq.took_off and self.armed and on_ground) or self.lost:
            return
        until, next_send = time.monotonic() + self.cfg.hand_back_s, -math.inf
        try:
            while self.armed and (now := time.monotonic()) < until:
                if now >= next_send:
                    next_send = now + 1.0
                    self._send_ext(mc.arm(self.target_sysid, False))
                self._pump(min(until, next_send), stop_early=False)
        except (AutopilotLost, ExternalUnreachable):
            pass

    def _hand_back(self) -> None:
        """Off the bridge's overrides into ``end_mode`` (LOITER): only if the world itself put the
        aircraft into GUIDED and the last heartbeat still shows GUIDED -- a pilot's RTL, a failsafe's
        mode or a GUIDED somebody else chose are left alone -- and never over a lost link.
        DO_SET_MODE at most once a second (a heartbeat shows the mode at 1 Hz), for ``hand_back_s``.
        An autopilot that went silent (frozen, not disconnected) is waited for up to ``frozen_wait_s``:
        when its heartbeats come back, still in GUIDED with nothing commanding it, it gets the hand-back
        then (``hand_back_s`` from its first heartbeat back)."""
        cfg = self.cfg
        self._say("ending", reason=self.end_reason)  # the parent stops the bridge: its commands end first
        if self.lost or self.target_sysid is None or cfg.end_mode is None:
            self.hand_back = {"sent": 0, "result": "link lost" if self.lost else "not needed"}
            return
        if not (self.guided_by_world and self.mode == mc.MODE_GUIDED):
            self.hand_back = {"sent": 0, "result": "left alone (not in a GUIDED the world chose)"}
            return
        sent, next_send = 0, -math.inf
        start = time.monotonic()
        silent = (self.autopilot_silent or self.last_heartbeat_wall is None
                  or start - self.last_heartbeat_wall > cfg.heartbeat_silent_s)
        heard_before = self.last_heartbeat_wall
        until = start + (cfg.frozen_wait_s if silent else cfg.hand_back_s)
        came_back = False
        """A silent autopilot's heartbeats came back during the wait."""
        try:
            quiet_by = start + cfg.bridge_quiet_max_s
            while (now := time.monotonic()) < quiet_by and now - self.bridge_cmds["roll_wall"] < cfg.bridge_quiet_s:
                self._pump(min(quiet_by, now + 0.05), stop_early=False)
            until += time.monotonic() - start
            while (now := time.monotonic()) < until:
                if silent and self.last_heartbeat_wall != heard_before:  # back: the hand-back's own time from now
                    silent, came_back, until, next_send = False, True, now + cfg.hand_back_s, -math.inf
                if self.mode != mc.MODE_GUIDED:  # (a frozen autopilot may come back in the mode sent meanwhile)
                    break
                if now >= next_send:
                    next_send = now + 1.0
                    self._send_ext(mc.do_set_mode(self.target_sysid, cfg.end_mode))
                    sent += 1
                self._pump(min(until, next_send), stop_early=False)  # waits on the sockets, stop signal or not
        except AutopilotLost:
            pass
        except ExternalUnreachable:
            pass
        mode = mc.MODE_NAMES.get(self.mode, str(self.mode))
        if self.mode != mc.MODE_GUIDED:
            result = mode if not silent else f"{mode} (not heard since)"
        elif silent:
            result = f"still GUIDED: the autopilot stayed silent for {cfg.frozen_wait_s:g} s"
        else:
            result = f"still GUIDED after {cfg.hand_back_s:g} s"
        self.hand_back = {"sent": sent, "result": result, "came_back": came_back}

    def close(self) -> None:
        if self._truth_file:
            self._truth_file.close()
            self._truth_file = None
        for ep in (self.router, self.leader_ep, self.sensor_ep):
            if ep is not None:
                ep.sock.close()
        self.ext.close()


def main(argv: list[str] | None = None) -> int:
    """The world process. Its JSON events go to a private copy of the original stdout descriptor;
    stdout itself (Python's and the descriptor) is pointed at stderr, so nothing else -- pymavlink's
    prints, a library's chatter -- can reach the event pipe."""
    events = os.fdopen(os.dup(sys.stdout.fileno()), "w", buffering=1)
    sys.stdout.flush()
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())
    sys.stdout = sys.stderr

    def event(**fields) -> None:
        events.write(json.dumps(fields) + "\n")
        events.flush()

    p = argparse.ArgumentParser(prog="python -m formation_bridge.sim.external_world",
                                description=__doc__.split("\n")[0])
    p.add_argument("--follower-endpoint", required=True, metavar="URL")
    p.add_argument("--scenario", default="circle_paper")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float)
    p.add_argument("--heartbeat-timeout", type=float, default=10.0)
    p.add_argument("--truth-log")
    p.add_argument("--signing-key", metavar="FILE")
    a = p.parse_args(argv)
    try:
        key = None
        if a.signing_key:
            from formation_bridge.companion import signing

            key = signing.load_key(a.signing_key)
        world = ExternalWorld(ExternalConfig(a.follower_endpoint, a.scenario, a.seed, a.duration,
                                             heartbeat_timeout_s=a.heartbeat_timeout, truth_log=a.truth_log,
                                             signing_key=key), out=events)
    except InputError as err:
        event(event="error", input=True, message=err.line())
        return 2
    except Exception as err:
        event(event="error", message=f"{err.__class__.__name__}: {err}")
        return 1

    def on_signal(signum, frame):
        world.stop_signal = signum

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, on_signal)
    try:
        world.run()
    except ExternalUnreachable as err:
        world.close()
        event(event="error", input=True, message=f"--follower-endpoint {a.follower_endpoint}: {err}")
        return 2
    except BrokenPipeError:  # the parent has gone
        world.close()
        return 1
    except Exception as err:  # a bug: the hand-back has run (run's finally); one line for the parent
        import traceback

        traceback.print_exc()  # to stderr: world.log
        world.close()
        try:
            event(event="error", message=f"{err.__class__.__name__}: {err}")
        except BrokenPipeError:
            pass
        return 1
    return 0


# -- the parent: world and bridge as processes, then the run directory (as simrun.run_sim) ---------------


def nearest_truth_row(truth: dict[str, np.ndarray], tolerance_s: float = 0.06):
    """The row lookup for :func:`~formation_bridge.commands.simulate.join_truth`: the truth row of the nearest
    autopilot time (the bridge's clock) within ``tolerance_s``, or None (sim's default matches exact
    sim times)."""
    t_ap = truth.get("autopilot_t_s")

    def nearest(text: str) -> int | None:
        if t_ap is None or not len(t_ap):
            return None
        try:
            t = float(text)
        except ValueError:
            return None
        if not math.isfinite(t):
            return None
        i = int(np.clip(np.searchsorted(t_ap, t), 1, len(t_ap) - 1)) if len(t_ap) > 1 else 0
        if len(t_ap) > 1 and abs(t_ap[i - 1] - t) < abs(t_ap[i] - t):
            i -= 1
        return i if abs(t_ap[i] - t) <= tolerance_s else None

    return nearest


def run_external_sim(follower_endpoint: str, scenario: str = "circle_paper", policy: str | None = None,
                     duration_s: float | None = None, seed: int = 0, out: str | None = None, plots: bool = True,
                     quiet: bool = False, signing_key: str | None = None,
                     law_gains: str | None = None, controller: str | None = None) -> dict[str, Any]:
    """``sim --follower-endpoint``: the world (:class:`ExternalWorld`) and the bridge as processes;
    the run directory as ``sim`` writes it (``law_gains``, ``controller``: as in ``sim``). Bad input
    (the URL, an autopilot that never answers): InputError."""
    from formation_bridge.commands.simulate import (
        TRUTH_FILE,
        bridge_failed,
        finish_run,
        no_policy_note,
        prepare_run,
        read_json_line,
        read_truth,
        start_bridge,
        start_world,
        status_text,
        stop_processes,
        summarize,
    )
    from formation_bridge.companion.bridge import parse_link_url

    parse_link_url(follower_endpoint, "--follower-endpoint")  # a garbled URL: exit 2 before anything starts
    setup = prepare_run(scenario, policy, duration_s, out, signing_key, law_gains, controller)
    run_dir, duration = setup.run_dir, setup.duration
    world = start_world(setup, "formation_bridge.sim.external_world", seed, ["--follower-endpoint", follower_endpoint],
                        "world.log")
    bridge = None
    try:
        ready = None
        deadline = time.monotonic() + 120.0  # the world gives up on a silent autopilot well before
        while ready is None and time.monotonic() < deadline:
            try:
                ready = read_json_line(world, 5.0)
            except EOFError:
                break
        if ready and ready.get("event") == "error":
            world.wait(10)
            if ready.get("input"):
                import shutil

                shutil.rmtree(run_dir, ignore_errors=True)  # nothing ran: no run directory is left behind
                raise InputError(ready["message"])
            raise RuntimeError(f"the world process failed: {ready['message']}")
        if not ready or ready.get("event") != "ready":
            raise RuntimeError(f"the world process did not start (see {run_dir}/world.log)")
        if setup.note_due:  # an ArduPlane answered: no input error (exit 2) can follow
            sys.stderr.write(no_policy_note())
        ports = ready["ports"]
        bridge = start_bridge(setup, ports["autopilot"], ports["leader"], ports["sensor"],
                              ["--target-sysid", str(ready["target_sysid"]), "--leader-sysid",
                               str(ready["leader_sysid"]), "--idle-timeout", "30"])
        done = None
        bridge_exit = None
        ending = False
        while done is None:
            if bridge_exit is None and not ending and bridge.poll() is not None:  # died: the world must not fly on
                bridge_exit = bridge.returncode
                world.send_signal(signal.SIGTERM)  # it ends the run and hands back (ExternalWorld._hand_back)
            try:
                line = read_json_line(world, 0.5)
            except EOFError:
                raise RuntimeError(f"the world process exited with {world.wait(10)} "
                                   f"(see {run_dir}/world.log)") from None
            if line is None:
                continue
            event = line.get("event")
            if event == "error":
                raise RuntimeError(f"the world process failed: {line.get('message')} (see {run_dir}/world.log)")
            if event == "ending":  # the run is over: the bridge stops before the world hands back
                ending = True
                bridge.terminate()
            elif event == "start" and not quiet:
                sys.stderr.write(f"external follower: {line['phase']} (mode {', '.join(line['mode'])})\n")
            elif event == "status" and not quiet:
                sys.stderr.write(status_text(line, duration))
                sys.stderr.flush()
            elif event == "done":
                done = line
        if not quiet:
            sys.stderr.write("\n")
        bridge.terminate()  # the bridge flies until told (it has no scenario clock of its own here)
        try:
            bridge.wait(20)
        except subprocess.TimeoutExpired:
            bridge.kill()
            bridge.wait(10)
        bridge_out = bridge.stdout.read().strip().splitlines()
        bridge_json = run_dir / "bridge.json"
        if bridge_exit is not None:  # what ended the run, whatever the world said
            why = f"the bridge exited (code {bridge_exit}) mid-run"
            done = {**done, "failed": True, "end_reason": why, "run_failed": why}
        try:
            bridge_summary = json.loads(bridge_out[-1]) if bridge_out else None
        except json.JSONDecodeError:
            bridge_summary = None
        if bridge_summary is None and bridge_json.is_file():
            bridge_summary = json.loads(bridge_json.read_text())
        if bridge_summary is None and bridge_exit is not None:
            bridge_summary = {}  # killed: no summary of its own
        elif bridge_summary is None:
            raise bridge_failed(run_dir, bridge.returncode)
    finally:
        stop_processes(world, bridge)
    if not (run_dir / TRUTH_FILE).is_file():
        raise RuntimeError(f"the scenario never started: {done.get('end_reason')} (see {run_dir}/world.log)")
    truth = read_truth(run_dir / TRUTH_FILE)
    if not truth or len(truth["t_s"]) < 2:
        raise RuntimeError(f"the scenario ended at once: {done.get('end_reason')}")
    summary = summarize(setup.scn, truth, done, bridge_summary, setup.who, duration)
    summary["run_dir"] = str(setup.final_dir)
    summary["sim_speedup"] = done.get("sim_speedup")
    summary["clock"] = "realtime"
    summary["law_gains"] = setup.law_gains
    summary["follower_endpoint"] = follower_endpoint
    summary["run_failed"] = done.get("run_failed")  # the autopilot, its streams, the start or the bridge: exit 1
    summary["external"] = {k: done.get(k) for k in ("target_sysid", "leader_sysid", "modes", "start", "router",
                                                    "follower_start", "hand_back", "autopilot_lost",
                                                    "torch_imported")}
    summary["signing"] = ({"world": (done.get("link") or {}).get("signing"),
                           "bridge": {k: v.get("signing") for k, v in (bridge_summary.get("links") or {}).items()}}
                          if setup.signing_key else None)
    finish_run(setup, summary, truth, plots, nearest_truth_row(truth))
    return summary


def format_external_summary(summary: dict) -> str:
    """The human summary of ``sim --follower-endpoint`` (stderr)."""
    from formation_bridge import paths
    from formation_bridge.learning.evaluate import format_table

    b = summary.get("bridge") or {}
    ext = summary.get("external") or {}
    router = ext.get("router") or {}
    start = ext.get("start") or {}
    how = "took off" if start.get("took_off") else "airborne at the start"
    lines = [format_table(summary),
             f"controller: {paths.shown(summary['policy'])}   external follower {summary.get('follower_endpoint')} "
             f"(sysid {ext.get('target_sysid')}; modes {' > '.join(ext.get('modes') or [])}; {how})   realtime   "
             f"bridge step {b.get('step_us_median') or 0:.0f} µs median   "
             f"router: {router.get('set_attitude_target', 0)} roll setpoints relayed, "
             f"{router.get('kept', 0)} autopilot messages kept from the bridge (GPS among them)"]
    from formation_bridge.commands.simulate import bridge_lines

    lines.extend(bridge_lines(summary))
    hand_back = ext.get("hand_back") or {}
    lines.append(f"hand-back: {hand_back.get('result', 'n/a')}")
    if summary.get("end_reason"):
        lines.append(f"ended early: {summary['end_reason']}")
    lines.append(f"run directory: {paths.shown(summary['run_dir'])}")
    if summary.get("run_failed"):
        lines.append(f"the run failed: {summary['run_failed']} (exit 1)")
    return "\n".join(lines)


__all__ = [
    "ExternalConfig",
    "ExternalWorld",
    "ROUTED_MESSAGES",
    "StartSequence",
    "format_external_summary",
    "nearest_truth_row",
    "leader_start",
    "routed_to_bridge",
    "run_external_sim",
]


if __name__ == "__main__":
    os.environ["MAVLINK20"] = "1"
    raise SystemExit(main())
