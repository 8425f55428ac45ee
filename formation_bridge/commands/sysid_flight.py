"""The system-identification flight against a MAVLink autopilot in GUIDED (the I/O shell of
:mod:`formation_bridge.sim.sysid`).

Speaks as the companion computer (``--sysid``, component 191) to the autopilot (component 1),
as the bridge does, with the messages of docs/mavlink.md: SET_ATTITUDE_TARGET type_mask 198
(roll only) every tick, MAV_CMD_GUIDED_CHANGE_SPEED / _ALTITUDE as COMMAND_INT at each phase
change (re-sent until ACCEPTED). Every time is the autopilot's (ATTITUDE ``time_boot_ms``), so
the flight is the same at any SITL ``--speedup`` or against a lockstep simulator: the tool
answers TIMESYNC requests after each tick's setpoints, which drives ``fc_sim``'s lockstep.

Before the plan: the autopilot's identity (AUTOPILOT_VERSION) and the parameters that bound it
(PARAM_REQUEST_READ), then, if asked, a take-off in TAKEOFF mode (:func:`take_off`; never
armed unless a heartbeat shows TAKEOFF, disarmed again if the mode changes on the ground) and
the switch to GUIDED. After it (or when stopped): LOITER if the autopilot is still in GUIDED.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from formation_bridge.companion import codec as mc
from formation_bridge.companion.bridge import open_connection, parse_link_url
from formation_bridge.sim.sysid import LogRow, Phase, PlanConfig, phase_at, step_plan

PARAMETERS = ("AIRSPEED_MIN", "AIRSPEED_MAX", "AIRSPEED_CRUISE", "ROLL_LIMIT_DEG", "PTCH_LIM_MAX_DEG",
              "PTCH_LIM_MIN_DEG", "TECS_CLMB_MAX", "TECS_SINK_MAX", "TECS_SINK_MIN", "TECS_TIME_CONST",
              "RLL2SRV_TCONST", "RLL2SRV_RMAX", "ARSPD_FBW_MIN", "ARSPD_FBW_MAX", "LIM_ROLL_CD")
"""Read at connect (4.5+ names, and the 4.4 ones where they differ); absent ones are left out."""
MODE_TAKEOFF = 13
PREARM_BIT = 0x10000000
"""MAV_SYS_STATUS_PREARM_CHECK in SYS_STATUS onboard_control_sensors_health: pre-arm checks pass."""
ACK_RESEND_S = 1.0
"""Autopilot seconds without an ACCEPTED answer before a speed/altitude change is sent again."""
STREAM_LOST_S = 3.0
"""Wall seconds without an ATTITUDE before the flight is abandoned."""


class FlightFailed(RuntimeError):
    """The identification flight could not be completed (the CLI's exit 1); the message says why."""


@dataclass(frozen=True)
class FlightOptions:
    url: str
    sysid: int = mc.FOLLOWER_SYSID
    """Our own system id: the autopilot's (a companion computer's), with component 191."""
    airspeed_mps: float | None = None
    """Base airspeed of the plan; None: the airspeed flown at the start, to 0.5 m/s."""
    airspeed_step_mps: float = 4.0
    altitude_step_m: float = 30.0
    rate_hz: float = 20.0
    takeoff_alt_m: float | None = None
    """Take off first (TAKEOFF mode to this height above the ground), then enter GUIDED."""
    enter_guided: bool = False
    """Switch an airborne autopilot to GUIDED (otherwise wait for the pilot to select it)."""
    guided_wait_s: float = 120.0
    connect_timeout_s: float = 10.0


@dataclass
class Telemetry:
    """The latest of what the autopilot said (SI units; None until heard)."""

    t_s: float | None = None
    roll_rad: float = math.nan
    airspeed_mps: float = math.nan
    altitude_m: float = math.nan
    climb_mps: float = math.nan
    vfr_count: int = 0
    mode: int | None = None
    armed: bool = False
    prearm_ok: bool = False
    last_attitude_wall: float = 0.0


class SysidLink:
    """One MAVLink link to the autopilot: pumps messages into :class:`Telemetry`, answers TIMESYNC."""

    def __init__(self, opts: FlightOptions, say: Callable[[str], None]) -> None:
        self.opts = opts
        self.say = say
        addr = parse_link_url(opts.url)
        self.conn = open_connection(addr, opts.sysid, mc.ONBOARD_COMPUTER_COMPONENT)
        self.target: int | None = None
        self.heartbeat: Any = None
        self.tm = Telemetry()
        self.acks: dict[int, int] = {}
        self.params: dict[str, float] = {}
        self.version: Any = None
        self.statustext: list[str] = []
        self.defer_timesync = False
        """Hold TIMESYNC answers until :meth:`flush_timesync` (after a tick's setpoints, as the bridge does)."""
        self._timesync: list[int] = []
        self._next_hb_wall = 0.0

    def send(self, msg) -> None:
        self.conn.mav.send(msg)

    def pump(self, timeout_s: float = 0.05) -> list:
        """Receive what is waiting (up to ``timeout_s`` for the first message); returns the autopilot's messages."""
        now = time.monotonic()
        if now >= self._next_hb_wall:
            self._next_hb_wall = now + 1.0
            self.send(mc.heartbeat_companion())
        out = []
        msg = self.conn.recv_match(blocking=True, timeout=timeout_s)
        while msg is not None:
            if self._accept(msg):
                out.append(msg)
            msg = self.conn.recv_match(blocking=False)
        return out

    def _accept(self, msg) -> bool:
        kind = msg.get_type()
        if kind == "BAD_DATA" or msg.get_srcComponent() != mc.AUTOPILOT_COMPONENT:
            return False
        if kind == "HEARTBEAT":
            hb = mc.decode_heartbeat(msg)
            if not hb.is_autopilot or (self.target is not None and msg.get_srcSystem() != self.target):
                return False
            self.target = msg.get_srcSystem()
            self.heartbeat, self.tm.mode, self.tm.armed = hb, hb.custom_mode, hb.armed
            return True
        if self.target is None or msg.get_srcSystem() != self.target:
            return False
        self._apply(kind, msg)
        return True

    def _apply(self, kind: str, msg) -> None:
        tm = self.tm
        if kind == "ATTITUDE":
            a = mc.decode_attitude(msg)
            if math.isfinite(a.roll_rad):
                tm.t_s, tm.roll_rad, tm.last_attitude_wall = a.t_s, a.roll_rad, time.monotonic()
        elif kind == "VFR_HUD":
            v = mc.decode_vfr_hud(msg)
            tm.airspeed_mps, tm.altitude_m, tm.climb_mps = v.airspeed_mps, v.altitude_amsl_m, v.climb_mps
            tm.vfr_count += 1
        elif kind == "SYS_STATUS":
            tm.prearm_ok = bool(msg.onboard_control_sensors_health & PREARM_BIT)
        elif kind == "COMMAND_ACK":
            self.acks[int(msg.command)] = int(msg.result)
        elif kind == "PARAM_VALUE":
            name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else str(msg.param_id)
            if math.isfinite(msg.param_value):
                self.params[name] = float(msg.param_value)
        elif kind == "AUTOPILOT_VERSION":
            self.version = msg
        elif kind == "STATUSTEXT":
            self.statustext.append(str(msg.text))
        elif kind == "TIMESYNC" and msg.tc1 == 0:
            self._timesync.append(int(msg.ts1))
            if not self.defer_timesync:
                self.flush_timesync()

    def flush_timesync(self) -> None:
        """Answer the TIMESYNC requests received (tc1 = our clock, ts1 echoed)."""
        for ts1 in self._timesync:
            self.send(mc.timesync(time.monotonic_ns() + 1, ts1))
        self._timesync.clear()

    def wait(self, condition: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Pump until ``condition()`` holds; FlightFailed after ``timeout_s`` wall seconds."""
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > deadline:
                raise FlightFailed(f"{what}: not within {timeout_s:g} s")
            self.pump()

    def command(self, msg, wait_s: float = 1.0) -> int | None:
        """Send a COMMAND_LONG/INT and wait up to ``wait_s`` wall seconds for its ACK; its result or None."""
        self.acks.pop(int(msg.command), None)
        self.send(msg)
        deadline = time.monotonic() + wait_s
        while int(msg.command) not in self.acks and time.monotonic() < deadline:
            self.pump()
        return self.acks.get(int(msg.command))

    def set_mode(self, mode: int, timeout_s: float = 10.0) -> None:
        """DO_SET_MODE once a second until a heartbeat shows ``mode``."""
        deadline = time.monotonic() + timeout_s
        while self.tm.mode != mode:
            if time.monotonic() > deadline:
                raise FlightFailed(f"mode {mc.MODE_NAMES.get(mode, mode)}: not shown within {timeout_s:g} s")
            self.command(mc.do_set_mode(self.target, mode))
            end = time.monotonic() + 1.0
            while self.tm.mode != mode and time.monotonic() < end:
                self.pump()

    def close(self) -> None:
        self.conn.close()


# -- before the plan ------------------------------------------------------------------------------


def connect(opts: FlightOptions, say: Callable[[str], None]) -> SysidLink:
    """Open the link and wait for the autopilot's first heartbeat; no heartbeat is bad input."""
    from formation_bridge.errors import InputError

    link = SysidLink(opts, say)
    deadline = time.monotonic() + opts.connect_timeout_s
    while link.target is None:
        if time.monotonic() > deadline:
            link.close()
            raise InputError(f"no autopilot HEARTBEAT within {opts.connect_timeout_s:g} s",
                             source=f"--connect {opts.url}")
        link.pump(0.1)
    say(f"autopilot: system {link.target}, mode {mc.MODE_NAMES.get(link.tm.mode, link.tm.mode)}, "
        f"{'armed' if link.tm.armed else 'disarmed'}")
    return link


def describe_autopilot(link: SysidLink) -> str:
    """Firmware and version from AUTOPILOT_VERSION (MAV_CMD_REQUEST_MESSAGE), else the heartbeat's type."""
    m = mc.mavlink
    link.command(mc._command_long(link.target, m.MAV_CMD_REQUEST_MESSAGE, (m.MAVLINK_MSG_ID_AUTOPILOT_VERSION,)))
    end = time.monotonic() + 1.0
    while link.version is None and time.monotonic() < end:
        link.pump()
    hb = link.heartbeat
    kind = f"{_enum_name('MAV_AUTOPILOT', hb.autopilot)} {_enum_name('MAV_TYPE', hb.mav_type)}"
    banner = next((t for t in link.statustext if t.startswith(("ArduPlane", "ArduPilot"))), "")
    v = link.version
    if v is None:
        return f"{kind}; {banner or 'no AUTOPILOT_VERSION'}"
    sw = int(v.flight_sw_version)
    git = bytes(v.flight_custom_version).decode("ascii", "replace").rstrip("\x00")
    return (f"{kind} {sw >> 24 & 0xFF}.{sw >> 16 & 0xFF}.{sw >> 8 & 0xFF} (type {sw & 0xFF}, git {git})"
            + (f"; {banner}" if banner else ""))


def _enum_name(enum: str, value: int) -> str:
    entry = mc.mavlink.enums.get(enum, {}).get(value)
    return entry.name if entry is not None else f"{enum}={value}"


def read_parameters(link: SysidLink, names: tuple[str, ...] = PARAMETERS, wait_s: float = 0.5) -> dict[str, float]:
    """PARAM_REQUEST_READ each name (twice at most); the ones the autopilot answered."""
    for _ in range(2):
        missing = [n for n in names if n not in link.params]
        for name in missing:
            link.send(mc.mavlink.MAVLink_param_request_read_message(link.target, mc.AUTOPILOT_COMPONENT,
                                                                     name.encode(), -1))
        end = time.monotonic() + wait_s
        while time.monotonic() < end and any(n not in link.params for n in missing):
            link.pump()
    return {n: link.params[n] for n in names if n in link.params}


def request_streams(link: SysidLink, rate_hz: float) -> None:
    """ATTITUDE at twice the tick rate (>= 25 ms), VFR_HUD at the tick rate, SYS_STATUS at 1 Hz."""
    for msg_id, interval in ((mc.MSG_ID_ATTITUDE, max(0.025, 0.5 / rate_hz)), (mc.MSG_ID_VFR_HUD, 1.0 / rate_hz),
                             (mc.MSG_ID_SYS_STATUS, 1.0)):
        for _ in range(3):
            if link.command(mc.set_message_interval(link.target, msg_id, interval)) == mc.RESULT_ACCEPTED:
                break


def take_off(link: SysidLink, alt_m: float, timeout_s: float = 240.0) -> None:
    """On the ground and disarmed: TKOFF_ALT, TAKEOFF mode, arm once pre-arm checks pass and a
    heartbeat shows TAKEOFF; climb to within 5 m of ``alt_m``. Disarms again if the autopilot
    leaves TAKEOFF on the ground (its boot may switch modes)."""
    if link.tm.armed:
        raise FlightFailed("already armed: not taking off (fly it to GUIDED and run without --takeoff-alt)")
    link.send(mc.mavlink.MAVLink_param_set_message(link.target, mc.AUTOPILOT_COMPONENT, b"TKOFF_ALT", alt_m,
                                                   mc.mavlink.MAV_PARAM_TYPE_REAL32))
    link.wait(lambda: abs(link.params.get("TKOFF_ALT", -1.0) - alt_m) < 0.01, 10.0, "TKOFF_ALT echo")
    deadline = time.monotonic() + timeout_s
    while not link.tm.armed:
        if time.monotonic() > deadline:
            raise FlightFailed("not armed in TAKEOFF (pre-arm checks?)")
        if link.tm.mode != MODE_TAKEOFF:
            link.command(mc.do_set_mode(link.target, MODE_TAKEOFF))
        elif link.tm.prearm_ok:
            link.command(mc.arm(link.target, True), wait_s=2.0)
        end = time.monotonic() + 1.0
        while time.monotonic() < end and not link.tm.armed:
            link.pump()
    ground_m = link.tm.altitude_m
    link.say(f"armed in TAKEOFF at {ground_m:.1f} m; climbing to {alt_m:g} m above it")
    while link.tm.altitude_m < ground_m + alt_m - 5.0:
        if link.tm.mode != MODE_TAKEOFF:
            if link.tm.altitude_m < ground_m + 2.0:
                link.command(mc.arm(link.target, False), wait_s=2.0)
            raise FlightFailed(f"left TAKEOFF for mode {link.tm.mode} during the climb")
        if time.monotonic() > deadline:
            raise FlightFailed(f"climb to {alt_m:g} m not done (at {link.tm.altitude_m - ground_m:.1f} m)")
        link.pump()


# -- the plan -------------------------------------------------------------------------------------


@dataclass
class _Channel:
    """A GUIDED_CHANGE_* command: the value wanted, when it was last sent and whether it was accepted."""

    command: int
    value: float = math.nan
    sent_t_s: float = -math.inf
    accepted: bool = False


def _keep_commanding(link: SysidLink, ch: _Channel, value: float, t_s: float, build: Callable[[float], Any]) -> None:
    if value != ch.value:
        ch.value, ch.accepted, ch.sent_t_s = value, False, -math.inf
    result = link.acks.pop(ch.command, None)
    if result is not None:
        if result != mc.RESULT_ACCEPTED:
            name = mc.RESULT_NAMES.get(result, str(result))
            raise FlightFailed(f"command {ch.command} ({value:g}) answered {name}: outside the autopilot's limits?")
        ch.accepted = True
    if not ch.accepted and t_s - ch.sent_t_s >= ACK_RESEND_S:
        ch.sent_t_s = t_s
        link.send(build(value))


def fly_plan(link: SysidLink, plan: tuple[Phase, ...], base_altitude_m: float,
             progress: Callable[[Phase], None] | None = None) -> list[LogRow]:
    """Fly ``plan`` in GUIDED, one tick per ATTITUDE at the tick rate; the log of every tick."""
    link.defer_timesync = True
    try:
        return _fly(link, plan, base_altitude_m, progress)
    finally:
        link.defer_timesync = False
        link.flush_timesync()


def _fly(link: SysidLink, plan: tuple[Phase, ...], base_altitude_m: float,
         progress: Callable[[Phase], None] | None) -> list[LogRow]:
    tm, period = link.tm, 1.0 / link.opts.rate_hz
    speed, alt = _Channel(mc.mavlink.MAV_CMD_GUIDED_CHANGE_SPEED), _Channel(mc.mavlink.MAV_CMD_GUIDED_CHANGE_ALTITUDE)
    rows: list[LogRow] = []
    t0 = next_tick = None
    last_t, last_vfr, last_phase = -math.inf, tm.vfr_count, None
    while True:
        link.flush_timesync()  # (a pump with no new tick: answer now)
        link.pump()
        if tm.mode != mc.MODE_GUIDED or not tm.armed:
            raise FlightFailed(f"the autopilot left GUIDED (mode {tm.mode}, armed {tm.armed}) at tick {len(rows)}")
        if time.monotonic() - tm.last_attitude_wall > STREAM_LOST_S:
            raise FlightFailed(f"no ATTITUDE for {STREAM_LOST_S:g} s")
        t = tm.t_s
        if t is None or t == last_t:
            continue
        if t < last_t:
            raise FlightFailed("the autopilot's clock went back (a reboot?)")
        last_t = t
        if next_tick is not None and t < next_tick - 0.25 * period:
            continue  # an ATTITUDE between ticks
        t0 = t if t0 is None else t0
        next_tick = t + period if next_tick is None or next_tick + period <= t else next_tick + period
        ph = phase_at(plan, t - t0)
        if ph.name == "end":
            return rows
        if ph is not last_phase and progress is not None:
            progress(ph)
        last_phase = ph
        roll_cmd = math.radians(ph.roll_deg)
        link.send(mc.set_attitude_target_roll(t, link.target, roll_cmd))
        _keep_commanding(link, speed, ph.airspeed_mps, t, lambda v: mc.change_speed(link.target, v))
        h_cmd = base_altitude_m + ph.altitude_offset_m
        _keep_commanding(link, alt, h_cmd, t, lambda h: mc.change_altitude(link.target, h))
        rows.append(LogRow(t, ph.name, roll_cmd, tm.roll_rad, ph.airspeed_mps, tm.airspeed_mps, h_cmd,
                           tm.altitude_m, tm.climb_mps, tm.vfr_count != last_vfr))
        last_vfr = tm.vfr_count


def hand_back(link: SysidLink) -> str:
    """LOITER if the autopilot is still in GUIDED (nothing commands it after the plan); what happened."""
    if link.target is None or link.tm.mode != mc.MODE_GUIDED:
        return f"left in mode {mc.MODE_NAMES.get(link.tm.mode, link.tm.mode)} (not ours to change)"
    try:
        link.set_mode(mc.MODE_LOITER, timeout_s=3.5)
    except FlightFailed as err:
        return f"LOITER not confirmed ({err})"
    return "handed back in LOITER"


def plan_for(opts: FlightOptions, tm: Telemetry, params: dict[str, float]) -> tuple[Phase, ...]:
    """The step plan around the airspeed flown now (or ``opts.airspeed_mps``), checked against
    AIRSPEED_MIN/MAX when the autopilot told them."""
    v0 = opts.airspeed_mps if opts.airspeed_mps is not None else round(tm.airspeed_mps * 2.0) / 2.0
    lo, hi = v0 - opts.airspeed_step_mps, v0 + opts.airspeed_step_mps
    if "AIRSPEED_MIN" in params and lo < params["AIRSPEED_MIN"] or "AIRSPEED_MAX" in params and hi > params[
            "AIRSPEED_MAX"]:
        raise FlightFailed(f"airspeed steps {lo:g}-{hi:g} m/s leave AIRSPEED_MIN/MAX "
                           f"{params.get('AIRSPEED_MIN')}/{params.get('AIRSPEED_MAX')}: use --airspeed/--airspeed-step")
    return step_plan(PlanConfig(v0, opts.airspeed_step_mps, opts.altitude_step_m))
