"""The companion-computer loop: MAVLink in, relative estimate, policy, setpoints out.

Three inputs (by default all one pymavlink connection): the link to the follower's autopilot,
the relative sensor (LANDING_TARGET, BODY_FRD) and the datalink with the leader's broadcast
(its HEARTBEAT / ATTITUDE / VFR_HUD under its own sysid). A measurement goes:

    LANDING_TARGET --codec--> BodyFix --RelativeEstimator--> EstimatedRelative
        --observations.observe(policy features)--> Policy.act (numpy) --scale, clamp-->
        SET_ATTITUDE_TARGET (mask 198, roll) + GUIDED_CHANGE_SPEED (on change)
        + GUIDED_CHANGE_ALTITUDE (on change)

:class:`BridgeCore` is the decision logic: ``on_message(link, msg)`` returns the messages to
send. It reads no clock and no socket: its time is the autopilot's (ATTITUDE time_boot_ms),
so the decisions are a function of the received message stream and a replay of the tlog is
exact. Leader and sensor messages are held until the next own ATTITUDE, then used with the
attitude of their time; a control tick runs on the own ATTITUDE that reaches the next tick
time. Commands go out only in GUIDED, armed, with a fresh autopilot heartbeat, a leader
broadcast and a fix younger than the timeouts, and an estimate whose 1-sigma is inside the
limits; a heartbeat reporting another mode stops commanding at once. Commands are clamped to
the airframe envelope; NaN is never sent (the tick is skipped and counted).

:func:`run_bridge` is the I/O shell: pymavlink connections with explicit target system, every
packet received (message hooks) and sent (send callback) into ``mavlink.tlog``
(8-byte big-endian µs wall time + raw packet), a row per tick into ``telemetry.csv``, both
flushed as they go. In the simulator's lockstep it answers the FC's TIMESYNC requests after
the tick's setpoints (docs/mavlink.md).
"""

from __future__ import annotations

import csv
import math
import os
import signal
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from formation_bridge import mavlink_codec as mc
from formation_bridge.airframe import Envelope
from formation_bridge.estimator import EstimatorParams, RelativeEstimator
from formation_bridge.observations import ObsInputs, formation_altitude_setpoint, observe
from formation_bridge.sensors import SensorProfile

AUTOPILOT, SENSOR, LEADER = "autopilot", "sensor", "leader"

DEFAULT_STREAMS_S = {mc.MSG_ID_ATTITUDE: 0.05, mc.MSG_ID_VFR_HUD: 0.05, mc.MSG_ID_NAV_CONTROLLER_OUTPUT: 0.1,
                     mc.MSG_ID_SYS_STATUS: 1.0}


# -- controllers: a policy or the classical baseline, behind one interface ----------------------------


class Command(NamedTuple):
    airspeed_mps: float
    roll_rad: float
    altitude_offset_m: float | None
    """Policy's altitude action (m relative to own altitude), or None (2-D policy)."""


class Setpoint(NamedTuple):
    """What goes on the wire in one tick (clamped, finite)."""

    airspeed_mps: float
    roll_rad: float
    altitude_amsl_m: float | None
    """GUIDED_CHANGE_ALTITUDE target (m AMSL), or None: leave the altitude to the FC."""


class Controller:
    """``features`` for observe(); ``act(obs) -> a in [-1, 1]``; ``command(a) -> Command``."""

    features: tuple[str, ...]
    action_size: int
    altitude_mode: str = "formation"
    name: str = ""

    def act(self, obs: np.ndarray) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def command(self, action: np.ndarray) -> Command:  # pragma: no cover - interface
        raise NotImplementedError


class PolicyController(Controller):
    def __init__(self, policy) -> None:
        self.policy = policy
        self.features = tuple(policy.features)
        self.action_size = policy.action_size
        self.altitude_mode = str(policy.manifest.get("env", {}).get("altitude_mode", "formation"))
        self.name = policy.source

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.policy.act(obs)[0]

    def command(self, action: np.ndarray) -> Command:
        phys = self.policy.scale(action)
        names = self.policy.action_names
        return Command(float(phys[names.index("airspeed_mps")]), float(phys[names.index("roll_rad")]),
                       float(phys[names.index("altitude_offset_m")]) if "altitude_offset_m" in names else None)


class BaselineController(Controller):
    """The classical virtual-point law of :mod:`formation_bridge.baseline` on the estimate."""

    def __init__(self, envelope: Envelope, r_d: float, eta_l_d: float, xi_f_d: float, roll_deg: float = 45.0) -> None:
        from formation_bridge.baseline import FEATURES, Baseline

        self.features = FEATURES
        self.action_size = 2
        self.airspeed_range = (envelope.airspeed_min_mps, envelope.airspeed_max_mps)
        self.roll_max_rad = math.radians(roll_deg)
        self.law = Baseline(self.airspeed_range, self.roll_max_rad, r_d, eta_l_d, xi_f_d)
        self.name = "baseline"

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.law(obs)[0]

    def command(self, action: np.ndarray) -> Command:
        a = np.clip(action, -1.0, 1.0)
        lo, hi = self.airspeed_range
        return Command(float(lo + 0.5 * (a[0] + 1.0) * (hi - lo)), float(a[1] * self.roll_max_rad), None)


# -- configuration --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BridgeConfig:
    envelope: Envelope
    sensor: SensorProfile
    r_d_m: float = 30.0
    eta_l_d_rad: float = math.radians(225.0)
    xi_f_d_rad: float = 0.0
    target_sysid: int = mc.FOLLOWER_SYSID
    leader_sysid: int = mc.LEADER_SYSID
    sysid: int = mc.FOLLOWER_SYSID
    compid: int = mc.ONBOARD_COMPUTER_COMPONENT
    control_hz: float = 20.0
    altitude_gain_per_s: float = 0.405
    """The autopilot's altitude-hold gain (airframe.yaml response:), for the leader-climb feedforward."""
    streams_s: dict[int, float] = field(default_factory=lambda: dict(DEFAULT_STREAMS_S))
    heartbeat_timeout_s: float = 3.0
    """No autopilot HEARTBEAT for this long (autopilot time) -> stop commanding."""
    leader_timeout_s: float = 2.0
    """No leader broadcast, or no fused fix, for this long -> leader lost: stop commanding."""
    sigma_r_max_m: float = 25.0
    sigma_eta_max_rad: float = math.radians(25.0)
    airspeed_deadband_mps: float = 0.05
    altitude_deadband_m: float = 0.5
    command_retry_s: float = 1.0
    """Re-send a speed/altitude change not acknowledged (ACCEPTED) within this."""
    sensor_clock_tolerance_s: float = 5.0
    """A fix stamped further than this from the autopilot clock is taken as sampled on arrival."""
    answer_timesync: bool = True
    until_s: float | None = None
    """Stop after this autopilot time (sim runs)."""


# -- the decision logic -----------------------------------------------------------------------------------


TELEMETRY_COLUMNS = (
    "t_s", "mode", "armed", "commanding", "reason", "est_r_m", "est_eta_l_deg", "est_eta_f_deg", "est_xi_f_deg",
    "sigma_r_m", "sigma_eta_l_deg", "fix_t_s", "fix_range_m", "fix_azimuth_deg", "fix_elevation_deg",
    "airspeed_f_mps", "airspeed_l_mps", "roll_f_deg", "roll_l_deg", "heading_l_deg", "altitude_f_m",
    "cmd_roll_deg", "cmd_airspeed_mps", "cmd_altitude_m", "step_us")


class BridgeCore:
    """Received messages in, messages to send out; no clock, no sockets (see module docstring)."""

    def __init__(self, cfg: BridgeConfig, controller: Controller) -> None:
        self.cfg = cfg
        self.controller = controller
        self.estimator = RelativeEstimator(EstimatorParams.from_profile(cfg.sensor))
        self.period_s = 1.0 / cfg.control_hz
        self.t_s: float | None = None
        """Autopilot time (s) of the last own ATTITUDE: the bridge's clock."""
        self.next_tick_s = 0.0
        self.mode: int | None = None
        self.armed = False
        self.last_heartbeat_s: float | None = None
        self.last_leader_s: float | None = None
        self.last_fix_s: float | None = None
        self.streams_requested: dict[int, float | None] = {}
        """Message id -> autopilot time of the request (None: acknowledged)."""
        self._held: list[tuple[str, Any]] = []
        self.own: dict[str, float] = {}
        self.leader: dict[str, float] = {}
        self.fix: mc.BodyFix | None = None
        self.prev_action = np.zeros(controller.action_size)
        self.commanding = False
        self.reason = "starting"
        self.sent_airspeed: float | None = None
        self.sent_airspeed_s = 0.0
        self.airspeed_acked = False
        self.sent_altitude: float | None = None
        self.sent_altitude_s = 0.0
        self.altitude_acked = False
        self.last_command: Setpoint | None = None
        self.cmd_altitude_m: float | None = None
        self.events: list[tuple[float, str]] = []
        self.rows: list[list] = []
        """Telemetry rows not yet taken by the shell."""
        self.step_us: list[float] = []
        self.stats = {"ticks": 0, "commands": 0, "nonfinite_skipped": 0, "denied": 0, "fixes": 0, "fixes_fused": 0,
                      "timesync_answered": 0, "ignored": 0}
        self.done = False

    # -- messages -------------------------------------------------------------------------------

    def on_message(self, link: str, msg) -> list:
        kind = msg.get_type()
        src = msg.get_srcSystem()
        if kind == "BAD_DATA":
            return []
        if src == self.cfg.leader_sysid:
            if link == LEADER or kind in ("HEARTBEAT", "ATTITUDE", "VFR_HUD"):
                self._held.append(("leader", msg))
            return []
        if kind == "LANDING_TARGET" and link == SENSOR:
            self._held.append(("fix", msg))
            return []
        if src != self.cfg.target_sysid or link != AUTOPILOT or msg.get_srcComponent() != mc.AUTOPILOT_COMPONENT:
            self.stats["ignored"] += 1
            return []
        if kind == "HEARTBEAT":
            return self._on_heartbeat(msg)
        if kind == "ATTITUDE":
            return self._on_attitude(msg)
        if kind == "VFR_HUD":
            hud = mc.decode_vfr_hud(msg)
            self.own.update(airspeed=hud.airspeed_mps, climb=hud.climb_mps, altitude=hud.altitude_amsl_m)
            if self.t_s is not None:
                self.estimator.on_vfr_hud(self.t_s, hud.airspeed_mps, hud.climb_mps)
            return []
        if kind == "COMMAND_ACK":
            self._on_ack(msg)
            return []
        if kind == "TIMESYNC" and msg.tc1 == 0 and self.cfg.answer_timesync:
            self.stats["timesync_answered"] += 1
            now_ns = int(round((self.t_s or 0.0) * 1e9)) + 1
            return [(AUTOPILOT, mc.timesync(now_ns, msg.ts1))]
        return []

    def _event(self, text: str) -> None:
        self.events.append((self.t_s if self.t_s is not None else 0.0, text))

    def _stop(self, reason: str) -> None:
        if self.commanding:
            self._event(f"stop commanding: {reason}")
        self.commanding = False
        self.reason = reason

    def _on_heartbeat(self, msg) -> list:
        hb = mc.decode_heartbeat(msg)
        if not hb.is_autopilot:
            return []
        self.last_heartbeat_s = self.t_s if self.t_s is not None else 0.0
        if hb.custom_mode != self.mode:
            self._event(f"mode {mc.MODE_NAMES.get(hb.custom_mode, hb.custom_mode)}")
        self.mode, self.armed = hb.custom_mode, hb.armed
        if self.mode != mc.MODE_GUIDED:
            self._stop(f"mode {mc.MODE_NAMES.get(self.mode, self.mode)}")  # at once, not at the next tick
        elif not self.armed:
            self._stop("disarmed")
        out = []
        now = self.last_heartbeat_s
        for msg_id, interval in self.cfg.streams_s.items():
            sent = self.streams_requested.get(msg_id, -math.inf)
            if sent is not None and now - sent >= self.cfg.command_retry_s:
                self.streams_requested[msg_id] = now
                out.append((AUTOPILOT, mc.set_message_interval(self.cfg.target_sysid, msg_id, interval)))
        out.append((AUTOPILOT, mc.heartbeat_companion()))
        return out

    def _on_ack(self, msg) -> None:
        ok = msg.result == mc.RESULT_ACCEPTED
        if not ok:
            self.stats["denied"] += 1
            self._event(f"command {msg.command} {mc.RESULT_NAMES.get(msg.result, msg.result)}")
        if msg.command == mc.mavlink.MAV_CMD_GUIDED_CHANGE_SPEED:
            self.airspeed_acked = ok
        elif msg.command == mc.mavlink.MAV_CMD_GUIDED_CHANGE_ALTITUDE:
            self.altitude_acked = ok
        elif msg.command == mc.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            # which stream is not in the ACK; the requests go out together, so one ACK settles them all
            for msg_id in self.streams_requested:
                self.streams_requested[msg_id] = None

    def _on_attitude(self, msg) -> list:
        att = mc.decode_attitude(msg)
        if self.t_s is not None and att.t_s < self.t_s - 1.0:
            self._event("autopilot clock went back: reboot? re-requesting streams")
            self.streams_requested.clear()
            self.next_tick_s = 0.0
        self.t_s = att.t_s
        self.own.update(roll=att.roll_rad, pitch=att.pitch_rad, yaw=att.yaw_rad)
        self.estimator.on_attitude(att.t_s, att.roll_rad, att.pitch_rad, att.yaw_rad)
        if "airspeed" in self.own:
            self.estimator.on_vfr_hud(att.t_s, self.own["airspeed"], self.own["climb"])
        self._use_held()
        if self.t_s + 1e-9 < self.next_tick_s:
            return []
        self.next_tick_s = (math.floor(self.t_s / self.period_s + 1e-6) + 1) * self.period_s
        out = self._tick()
        if self.cfg.until_s is not None and self.t_s >= self.cfg.until_s - 1e-9:
            self.done = True
        return out

    def _use_held(self) -> None:
        """Leader broadcasts and fixes received since the last own ATTITUDE, in order, on the autopilot clock."""
        t = self.t_s
        held, self._held = self._held, []
        # Leader broadcasts first, then fixes: the result must not depend on how the links interleaved.
        held = [h for h in held if h[0] == "leader"] + [h for h in held if h[0] == "fix"]
        for what, msg in held:
            kind = msg.get_type()
            if what == "leader":
                self.last_leader_s = t
                if kind == "ATTITUDE":
                    self.leader.update(roll=float(msg.roll), heading=float(msg.yaw))
                    self.estimator.on_leader_attitude(t, float(msg.roll), float(msg.yaw))
                elif kind == "VFR_HUD":
                    hud = mc.decode_vfr_hud(msg)
                    self.leader.update(airspeed=hud.airspeed_mps, climb=hud.climb_mps)
                    self.estimator.on_leader_vfr_hud(t, hud.airspeed_mps, hud.climb_mps)
                continue
            fix = mc.decode_landing_target(msg)
            if fix is None:
                continue
            self.stats["fixes"] += 1
            if abs(fix.t_sample_s - t) > self.cfg.sensor_clock_tolerance_s:
                fix = fix._replace(t_sample_s=t)
            t_sample = min(fix.t_sample_s, t)
            self.fix = fix
            if self.estimator.on_measurement(t, t_sample, fix.range_m, fix.azimuth_rad, fix.elevation_rad):
                self.stats["fixes_fused"] += 1
                self.last_fix_s = t

    # -- the control tick -------------------------------------------------------------------------

    def _gate(self, est) -> str:
        """Why not to command now ('' = go)."""
        t, c = self.t_s, self.cfg
        if self.last_heartbeat_s is None or t - self.last_heartbeat_s > c.heartbeat_timeout_s:
            return "no autopilot heartbeat"
        if self.mode != mc.MODE_GUIDED:
            return f"mode {mc.MODE_NAMES.get(self.mode, self.mode)}"
        if not self.armed:
            return "disarmed"
        if self.last_leader_s is None or t - self.last_leader_s > c.leader_timeout_s:
            return "leader broadcast lost"
        if self.last_fix_s is None or t - self.last_fix_s > c.leader_timeout_s:
            return "leader lost (no fused fix)"
        if est is None or "airspeed" not in self.leader or "airspeed" not in self.own:
            return "no estimate"
        if not (est.sigma_r <= c.sigma_r_max_m and est.sigma_eta_l <= c.sigma_eta_max_rad):
            return (f"estimate too uncertain (sigma_r {est.sigma_r:.1f} m, "
                    f"sigma_eta {math.degrees(est.sigma_eta_l):.1f} deg)")
        return ""

    def _tick(self) -> list:
        t0 = time.perf_counter()  # statistics only: never in a decision
        self.stats["ticks"] += 1
        est = self.estimator.estimate(self.t_s)
        reason = self._gate(est)
        out: list = []
        cmd = None
        if reason:
            self._stop(reason)
        else:
            cmd = self._decide(est)
            if cmd is None:
                self._stop("non-finite command")
            else:
                if not self.commanding:
                    self._event("start commanding")
                    self.sent_airspeed = self.sent_altitude = None  # a new GUIDED entry forgets targets
                self.commanding, self.reason = True, ""
                out = self._commands(cmd)
        self.step_us.append((time.perf_counter() - t0) * 1e6)
        self._row(est, cmd)
        return out

    def _decide(self, est) -> Setpoint | None:
        c, o, ld = self.cfg, self.own, self.leader
        one = np.ones(1)
        inputs = ObsInputs(r=one * est.r, eta_l=one * est.eta_l, eta_f=one * est.eta_f, xi_f=one * est.xi_f,
                           airspeed_l=one * ld["airspeed"], airspeed_f=one * o["airspeed"],
                           phi_l=one * ld.get("roll", 0.0), phi_f=one * o["roll"], climb_l=one * ld.get("climb", 0.0),
                           climb_f=one * o.get("climb", 0.0), r_d=one * c.r_d_m, eta_l_d=one * c.eta_l_d_rad,
                           xi_f_d=one * c.xi_f_d_rad, prev_action=self.prev_action[None, :])
        obs = observe(self.controller.features, inputs)
        if not np.all(np.isfinite(obs)):
            self.stats["nonfinite_skipped"] += 1
            return None
        action = np.asarray(self.controller.act(obs), dtype=float)
        if not np.all(np.isfinite(action)):
            self.stats["nonfinite_skipped"] += 1
            return None
        self.prev_action = np.clip(action, -1.0, 1.0)
        cmd = self.controller.command(self.prev_action)
        env = c.envelope
        airspeed = min(max(cmd.airspeed_mps, env.airspeed_min_mps), env.airspeed_max_mps)
        roll = min(max(cmd.roll_rad, -env.roll_limit_rad), env.roll_limit_rad)
        altitude = None
        if "altitude" in o:
            if cmd.altitude_offset_m is not None:
                altitude = o["altitude"] + cmd.altitude_offset_m
            elif self.controller.altitude_mode == "formation":
                altitude = float(formation_altitude_setpoint(o["altitude"], est.r, est.xi_f, c.r_d_m, c.xi_f_d_rad,
                                                             ld.get("climb", 0.0), c.altitude_gain_per_s))
        values = (airspeed, roll) if altitude is None else (airspeed, roll, altitude)
        if not all(math.isfinite(v) for v in values):
            self.stats["nonfinite_skipped"] += 1
            return None
        return Setpoint(airspeed, roll, altitude)

    def _commands(self, cmd: Setpoint) -> list:
        c, t = self.cfg, self.t_s
        out = []
        if self.sent_airspeed is None or abs(cmd.airspeed_mps - self.sent_airspeed) >= c.airspeed_deadband_mps or (
                not self.airspeed_acked and t - self.sent_airspeed_s >= c.command_retry_s):
            v = round(cmd.airspeed_mps, 2)
            out.append((AUTOPILOT, mc.change_speed(c.target_sysid, v)))
            self.sent_airspeed, self.sent_airspeed_s, self.airspeed_acked = v, t, False
        if cmd.altitude_amsl_m is not None and (
                self.sent_altitude is None or abs(cmd.altitude_amsl_m - self.sent_altitude) >= c.altitude_deadband_m
                or (not self.altitude_acked and t - self.sent_altitude_s >= c.command_retry_s)):
            h = round(cmd.altitude_amsl_m, 1)
            out.append((AUTOPILOT, mc.change_altitude(c.target_sysid, h)))
            self.sent_altitude, self.sent_altitude_s, self.altitude_acked = h, t, False
        out.append((AUTOPILOT, mc.set_attitude_target_roll(t, c.target_sysid, cmd.roll_rad)))
        self.stats["commands"] += 1
        self.last_command = cmd
        return out

    def _row(self, est, cmd: Setpoint | None) -> None:
        def f(v, scale=1.0, fmt=".4f"):
            return "" if v is None else format(v * scale, fmt)

        deg = 180.0 / math.pi
        fix, o, ld = self.fix, self.own, self.leader
        self.rows.append([
            f"{self.t_s:.3f}", mc.MODE_NAMES.get(self.mode, self.mode) if self.mode is not None else "",
            int(self.armed), int(self.commanding), self.reason,
            f(est and est.r), f(est and est.eta_l, deg), f(est and est.eta_f, deg), f(est and est.xi_f, deg),
            f(est and est.sigma_r), f(est and est.sigma_eta_l, deg),
            f(fix and fix.t_sample_s, fmt=".3f"), f(fix and fix.range_m), f(fix and fix.azimuth_rad, deg),
            f(fix and fix.elevation_rad, deg), f(o.get("airspeed")), f(ld.get("airspeed")), f(o.get("roll"), deg),
            f(ld.get("roll"), deg), f(ld.get("heading"), deg), f(o.get("altitude"), fmt=".2f"),
            f(cmd and cmd.roll_rad, deg), f(cmd and cmd.airspeed_mps), f(cmd and cmd.altitude_amsl_m, fmt=".2f"),
            f"{self.step_us[-1]:.1f}"])

    def summary(self) -> dict:
        steps = np.array(self.step_us) if self.step_us else np.zeros(0)
        return {**self.stats, "estimator": self.estimator.stats._asdict(),
                "step_us_median": float(np.median(steps)) if len(steps) else None,
                "step_us_p90": float(np.percentile(steps, 90)) if len(steps) else None,
                "events": [{"t_s": t, "event": e} for t, e in self.events], "t_s": self.t_s}


# -- the I/O shell ---------------------------------------------------------------------------------------


class TlogWriter:
    """Standard tlog: per packet, 8-byte big-endian µs (wall clock) + the raw MAVLink packet."""

    def __init__(self, path: str | Path) -> None:
        self.f = open(path, "wb")  # noqa: SIM115
        self.packets = 0

    def write(self, buf: bytes) -> None:
        self.f.write(struct.pack(">Q", int(time.time() * 1e6)) + bytes(buf))
        self.packets += 1

    def flush(self) -> None:
        self.f.flush()

    def close(self) -> None:
        self.f.close()


class Link:
    """One pymavlink connection, logged both ways into the tlog."""

    def __init__(self, url: str, name: str, cfg: BridgeConfig, tlog: TlogWriter | None) -> None:
        from pymavlink import mavutil

        self.url, self.name = url, name
        self.conn = mavutil.mavlink_connection(url, source_system=cfg.sysid, source_component=cfg.compid,
                                               robust_parsing=True)
        self.conn.target_system = cfg.target_sysid  # never the first heartbeat's (maybe the leader's)
        self.conn.target_component = mc.AUTOPILOT_COMPONENT
        if tlog is not None:
            def rx(conn, msg):
                if msg.get_type() != "BAD_DATA":
                    tlog.write(msg.get_msgbuf())

            def tx(msg):
                tlog.write(msg.get_msgbuf())

            self.conn.message_hooks.append(rx)
            self.conn.mav.set_send_callback(tx)

    def fileno(self) -> int:
        return self.conn.fd if getattr(self.conn, "fd", None) is not None else self.conn.port.fileno()

    def recv(self):
        return self.conn.recv_msg()

    def send(self, msg) -> None:
        self.conn.mav.send(msg)

    def close(self) -> None:
        self.conn.close()


def run_bridge(core: BridgeCore, connect: str, sensor: str | None = None, leader: str | None = None,
               log_dir: str | Path | None = None, idle_timeout_s: float | None = None,
               status=None) -> dict:
    """Fly until the core is done, a signal arrives, or (if set) nothing was received for
    ``idle_timeout_s`` wall seconds. Returns the core's summary (also written to bridge.json)."""
    import json
    import select

    log = Path(log_dir) if log_dir else None
    tlog = csv_file = writer = None
    if log:
        log.mkdir(parents=True, exist_ok=True)
        tlog = TlogWriter(log / "mavlink.tlog")
        csv_file = open(log / "telemetry.csv", "w", newline="")  # noqa: SIM115
        writer = csv.writer(csv_file)
        writer.writerow(TELEMETRY_COLUMNS)
    links: dict[str, Link] = {}
    by_url: dict[str, Link] = {}
    for name, url in ((SENSOR, sensor or connect), (LEADER, leader or connect), (AUTOPILOT, connect)):
        if url not in by_url:
            by_url[url] = Link(url, name, core.cfg, tlog)
        links[name] = by_url[url]
    stop = []

    def on_signal(signum, frame):
        stop.append(signum)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
    autopilot = links[AUTOPILOT]
    others = [lk for lk in by_url.values() if lk is not autopilot]
    names = {id(lk): n for n, lk in links.items() if lk is links[n]}
    names[id(autopilot)] = AUTOPILOT
    for lk in [*others, autopilot]:  # the autopilot link last: the simulated FC starts when it hears us
        lk.send(mc.heartbeat_companion())
    last_rx = time.monotonic()
    last_flush = last_status = time.monotonic()
    fds = [lk.fileno() for lk in by_url.values()]

    def feed(lk: Link, msg) -> None:
        for link_name, out in core.on_message(names[id(lk)], msg):
            links[link_name].send(out)

    try:
        while not stop and not core.done:
            got = False
            for lk in others:  # drain sensor and leader before each autopilot message (docs/mavlink.md)
                while (msg := lk.recv()) is not None:
                    got = True
                    feed(lk, msg)
            msg = autopilot.recv()
            if msg is not None:
                got = True
                feed(autopilot, msg)
            now = time.monotonic()
            if got:
                last_rx = now
            else:
                if idle_timeout_s is not None and now - last_rx > idle_timeout_s:
                    core._event("idle timeout: nothing received")
                    break
                select.select(fds, [], [], 0.2)
            if writer and core.rows:
                writer.writerows(core.rows)
                core.rows.clear()
            if now - last_flush > 0.5:
                last_flush = now
                if tlog:
                    tlog.flush()
                if csv_file:
                    csv_file.flush()
            if status and now - last_status > 0.5:
                last_status = now
                status(core)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        summary = core.summary()
        summary["tlog_packets"] = tlog.packets if tlog else None
        if writer and core.rows:
            writer.writerows(core.rows)
        if csv_file:
            csv_file.close()
        if tlog:
            tlog.close()
        for lk in by_url.values():
            lk.close()
        if log:
            (log / "bridge.json").write_text(json.dumps(summary, indent=1))
    return summary


def make_controller(policy_dir: str | None, envelope: Envelope, r_d: float, eta_l_d: float, xi_f_d: float
                    ) -> Controller:
    """A loaded policy (numpy; no torch), or the classical baseline if ``policy_dir`` is None."""
    if policy_dir is None:
        return BaselineController(envelope, r_d, eta_l_d, xi_f_d)
    from formation_bridge.policy import load_policy

    return PolicyController(load_policy(policy_dir))


def main(argv: list[str] | None = None) -> int:
    """``python -m formation_bridge.bridge``: the bridge as its own process (what ``sim`` starts)."""
    import argparse
    import json
    import sys

    from formation_bridge.airframe import load_airframe
    from formation_bridge.scenarios import load_scenario

    p = argparse.ArgumentParser(prog="python -m formation_bridge.bridge")
    p.add_argument("--connect", required=True)
    p.add_argument("--sensor")
    p.add_argument("--leader")
    p.add_argument("--policy", help="policy directory; none: the classical baseline")
    p.add_argument("--scenario", default="circle_paper", help="formation set-point and sensor profile")
    p.add_argument("--airframe", default="aerosonde")
    p.add_argument("--target-sysid", type=int, default=1)
    p.add_argument("--leader-sysid", type=int, default=2)
    p.add_argument("--sysid", type=int, default=1)
    p.add_argument("--rate", type=float)
    p.add_argument("--until", type=float)
    p.add_argument("--idle-timeout", type=float)
    p.add_argument("--log")
    a = p.parse_args(argv)
    airframe = load_airframe(a.airframe)
    scn = load_scenario(a.scenario, airframe)
    controller = make_controller(a.policy, airframe.envelope, scn.formation.range_m, scn.formation.eta_l_rad,
                                 scn.formation.xi_f_rad)
    rate = a.rate or (getattr(getattr(controller, "policy", None), "control_hz", None) or scn.control_hz)
    cfg = BridgeConfig(envelope=airframe.envelope, sensor=scn.sensor_profile, r_d_m=scn.formation.range_m,
                       eta_l_d_rad=scn.formation.eta_l_rad, xi_f_d_rad=scn.formation.xi_f_rad,
                       target_sysid=a.target_sysid, leader_sysid=a.leader_sysid, sysid=a.sysid, control_hz=rate,
                       altitude_gain_per_s=airframe.response.altitude_gain_per_s, until_s=a.until)
    summary = run_bridge(BridgeCore(cfg, controller), a.connect, a.sensor, a.leader, a.log, a.idle_timeout)
    sys.stdout.write(json.dumps({"event": "done", **summary}) + "\n")
    return 0


if __name__ == "__main__":
    os.environ["MAVLINK20"] = "1"
    raise SystemExit(main())
