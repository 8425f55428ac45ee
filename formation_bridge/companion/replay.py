"""``formation-bridge replay``: the bridge's decisions re-run over a recorded tlog (docs/replay.md).

1. **Read.** :class:`TlogReader` reads the log through pymavlink's log connection,
   :class:`pymavlink.mavutil.mavlogfile`: the ``recv_msg`` interface of a live link, each
   message stamped ``_timestamp`` from its record's 8-byte big-endian µs header, garbage
   turned into BAD_DATA by the robust parser. (Not ``mavutil.mavlink_connection(path)``: its
   dispatch on the path runs a file whose path holds ``/bin/`` as a child process, opens
   ``a:b`` as UDP and ``*.bin`` as a DataFlash log.) It counts packets, bad packets and the
   bytes that are in no readable record.
2. **Configure.** The bridge's configuration comes from the run directory beside the log:
   ``bridge.json`` "config" (:meth:`BridgeCore.config_record`, exact) or, for a run without it,
   ``summary.json`` (scenario, controller, duration), rebuilt as ``python -m
   formation_bridge.companion.bridge`` does. The controller is the one that flew, or ``--policy``.
3. **Re-run.** Messages from the bridge's own (sysid, compid) are the *logged* commands.
   Every other message goes, in log order, to :meth:`BridgeCore.on_message` -- the live
   bridge's code path -- as the input the live bridge's :func:`link_role` makes it on a link
   that carries all three (LANDING_TARGET -> sensor; the leader's sysid -> leader; the rest ->
   autopilot, where the core filters other systems and components as live). The setpoints it
   returns are the *recomputed* commands.
4. **Compare.** Setpoints are keyed by (kind, autopilot tick time): roll
   (SET_ATTITUDE_TARGET; its time_boot_ms), airspeed (GUIDED_CHANGE_SPEED) and altitude
   (GUIDED_CHANGE_ALTITUDE; the tick of the SET_ATTITUDE_TARGET that follows them). *Exact*
   = every recomputed setpoint's MAVLink payload is byte-for-byte the logged one, and
   neither side has a setpoint the other lacks. Per logged tick, the roll and the airspeed
   in effect are compared (a recomputed roll is held for the FC's 3 s override timeout,
   an airspeed until the next), which also serves another controller and control rate.

The replay is open loop: a different controller's commands do not change what the aircraft
did, so the estimate -- and the formation errors it implies -- are those of the flight.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import struct
import time
from collections import Counter
from dataclasses import fields, replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from formation_bridge.companion import codec as mc  # sets MAVLINK20=1 before pymavlink.mavutil is imported
from formation_bridge.companion.bridge import (
    AUTOPILOT,
    CONFIG_FORMAT,
    LEADER,
    MPC_CONTROLLER,
    SENSOR,
    TELEMETRY_COLUMNS,
    BridgeConfig,
    BridgeCore,
    Controller,
    law_gains_for,
    link_role,
    make_bridge,
    make_controller,
    step_stats,
)
from formation_bridge.control.guidance import GuidanceGains
from formation_bridge.errors import InputError

ROLL, AIRSPEED, ALTITUDE = "roll", "airspeed", "altitude"
KINDS = (ROLL, AIRSPEED, ALTITUDE)
OVERRIDE_TIMEOUT_MS = 3000
"""ArduPlane drops a forced roll 3 s after the last SET_ATTITUDE_TARGET (notes/mavlink.md)."""
STEADY_WINDOW_S = 60.0
NOT_POLICIES = (None, "baseline", MPC_CONTROLLER)
"""Controllers recorded by name, not by a policy directory."""
RECORD_HEADER_BYTES = 8


# -- reading a tlog -------------------------------------------------------------------------------


def _log_connection(path: str):
    """pymavlink's tlog connection, minus the per-message link bookkeeping a replay never reads.

    ``mavfile.post_message`` keeps per-system state (last message of each type, sequence
    loss, flight mode, parameters) for an interactive link: a third of the read time here.
    This keeps only what ``mavlogfile`` itself needs (the record's timestamp, and the last good
    one that its resynchronisation after BAD_DATA compares against).
    """
    from pymavlink import mavutil

    class _TlogConnection(mavutil.mavlogfile):
        def post_message(self, msg) -> None:
            msg._timestamp = self._timestamp
            self.timestamp = msg._timestamp
            self._last_message = msg
            if msg.get_type() != "BAD_DATA":
                self._last_timestamp = msg._timestamp

    return _TlogConnection(path, robust_parsing=True)


class TlogReader:
    """The messages of a ``.tlog`` in file order, BAD_DATA counted and dropped.

    ``packets``: readable MAVLink packets (known types, CRC checked, plus ``unknown`` ones:
    message ids the dialect lacks, whose CRC pymavlink cannot check); ``bad_packets``: the
    parser's BAD_DATA (bad CRC, bad prefix, bad length); ``skipped_bytes``: bytes of the file in
    no readable record (8-byte stamp + packet).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise InputError("no such file", source=str(self.path))
        if not self.path.is_file():
            raise InputError("not a file (expected a .tlog)", source=str(self.path))
        self.file_bytes = self.path.stat().st_size
        if self.file_bytes == 0:
            raise InputError("empty file: no MAVLink to replay", source=str(self.path))
        try:
            self.conn = _log_connection(str(self.path))
        except OSError as err:
            raise InputError(f"cannot read ({err.strerror})", source=str(self.path)) from None
        self.packets = 0
        self.unknown_packets = 0
        self.bad_packets = 0
        self.reader_errors = 0
        self.good_bytes = 0
        self.systems: Counter[tuple[int, int]] = Counter()
        self.first_timestamp: float | None = None
        self.last_timestamp: float | None = None

    def __iter__(self):
        conn = self.conn
        while True:
            try:
                msg = conn.recv_msg()
            except Exception:  # pymavlink on garbage it does not expect: count it, read on
                self.reader_errors += 1
                self.bad_packets += 1
                if conn.f.tell() >= self.file_bytes and conn.mav.buf_len() == 0:
                    break
                continue
            if msg is None:
                break
            kind = msg.get_type()
            if kind == "BAD_DATA":
                self.bad_packets += 1
                continue
            self.packets += 1
            if kind.startswith("UNKNOWN"):
                self.unknown_packets += 1
            self.good_bytes += RECORD_HEADER_BYTES + len(msg.get_msgbuf())
            self.systems[(msg.get_srcSystem(), msg.get_srcComponent())] += 1
            ts = getattr(msg, "_timestamp", None)
            if ts is not None:
                if self.first_timestamp is None:
                    self.first_timestamp = ts
                self.last_timestamp = ts
            yield msg

    @property
    def known_packets(self) -> int:
        return self.packets - self.unknown_packets

    @property
    def skipped_bytes(self) -> int:
        return max(0, self.file_bytes - self.good_bytes)

    def close(self) -> None:
        self.conn.close()


# -- the bridge's configuration ---------------------------------------------------------------------


class ReplaySetup(NamedTuple):
    cfg: BridgeConfig
    controller: Controller
    policy: str
    """The controller that recomputes: a policy directory or "baseline"."""
    flown: str | None
    """The controller that flew, per the run files (None: unknown)."""
    same_controller: bool
    config_from: str
    notes: list[str]


def config_from_record(record: dict[str, Any], source: str) -> BridgeConfig:
    """:class:`BridgeConfig` from :meth:`BridgeCore.config_record` (``bridge.json`` "config")."""
    from formation_bridge.physics.airframe import Envelope, Response
    from formation_bridge.sensors import SensorProfile

    if record.get("format") != CONFIG_FORMAT:
        raise InputError(f"is format {record.get('format')!r}, this version replays {CONFIG_FORMAT!r}: the bridge "
                         "that flew it is not today's; fly the run again (or replay it with the version that "
                         "recorded it)", source=source, key="config.format")
    names = {f.name for f in fields(BridgeConfig)}
    kw = {k: v for k, v in record.items() if k in names}
    try:
        kw["envelope"] = Envelope(**record["envelope"])
        kw["sensor"] = SensorProfile(**record["sensor"])
        if "streams_s" in kw:
            kw["streams_s"] = {int(k): float(v) for k, v in kw["streams_s"].items()}
        kw["law_gains"] = GuidanceGains(**record["law_gains"])
        if "response" in record:
            kw["response"] = Response(**record["response"])
        return BridgeConfig(**kw)
    except (KeyError, TypeError, ValueError) as err:
        raise InputError(f"unusable bridge configuration ({err.__class__.__name__}: {err})", source=source,
                         key="config") from None


def config_from_scenario(scenario: str, policy_dir: str | None, until_s: float | None) -> BridgeConfig:
    """The configuration ``sim``'s bridge process builds (:func:`formation_bridge.companion.bridge.make_bridge`)."""
    return make_bridge(policy_dir, scenario, "aerosonde", until_s=until_s).core.cfg


def _read_json(path: Path, notes: list[str]) -> dict | None:
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError, UnicodeDecodeError) as err:
        notes.append(f"{path.name} unreadable ({err.__class__.__name__}): ignored")
        return None
    return data if isinstance(data, dict) else None


def _find_policy(name: str, log_dir: Path) -> Path | None:
    from formation_bridge import paths

    p = Path(name).expanduser()
    for candidate in ([p] if p.is_absolute() else [p, paths.project_root() / p, log_dir / p]):
        if (candidate / "policy.yaml").is_file():
            return candidate
    return None


def _same_path(a: str | Path | None, b: str | Path | None) -> bool:
    if a is None or b is None:
        return False
    try:
        return Path(a).resolve() == Path(b).resolve()
    except OSError:
        return False


def load_setup(log: Path, policy: str | None = None) -> ReplaySetup:
    """Configuration and controller for replaying ``log`` (see the module docstring). The same
    controller as flew replays with the recorded configuration, gains included (exact); another
    one with the law's gains :func:`what_if_gains` chooses for it."""
    notes: list[str] = []
    log_dir = log.parent
    bridge = _read_json(log_dir / "bridge.json", notes)
    summary = _read_json(log_dir / "summary.json", notes)
    record = bridge.get("config") if bridge else None
    flown: str | None = None
    flown_sha = None
    if isinstance(record, dict):
        flown = record.get("controller") or None
        flown_sha = record.get("controller_sha256")
        flown_dir = None if flown in NOT_POLICIES else _find_policy(flown, log_dir)
        cfg = config_from_record(record, str(log_dir / "bridge.json"))
        config_from = "bridge.json"
    elif summary is not None:
        try:
            scenario = str(summary["scenarios"][0]["scenario"])
        except (KeyError, IndexError, TypeError):
            raise InputError("no scenario in it", source=str(log_dir / "summary.json"), key="scenarios") from None
        flown = summary.get("policy") or None
        flown_dir = None if flown in NOT_POLICIES else _find_policy(flown, log_dir)
        if flown not in NOT_POLICIES and flown_dir is None and policy is None:
            raise InputError(f"the policy that flew ({flown}) is not found: pass --policy DIR",
                             source=str(log_dir / "summary.json"), key="policy")
        cfg = config_from_scenario(scenario, str(flown_dir) if flown_dir else None, summary.get("duration_s"))
        config_from = "summary.json"
    else:
        flown, flown_dir = None, None
        cfg = config_from_scenario("circle_paper", None, None)
        config_from = "defaults"
        notes.append("no bridge.json or summary.json beside the log: the bridge's defaults (circle_paper "
                     "set-point and sensor profile, baseline, ids 1/191, leader 2): exact only if the flight used them")

    if policy is None:
        if flown not in NOT_POLICIES and flown_dir is None:
            raise InputError(f"the policy that flew ({flown}) is not found: pass --policy DIR",
                             source=str(log_dir / config_from), key="controller")
        use_dir = Path(MPC_CONTROLLER) if flown == MPC_CONTROLLER else flown_dir
        same = config_from != "defaults"
    elif policy == MPC_CONTROLLER and not Path(policy).is_dir():
        use_dir = Path(MPC_CONTROLLER)
        same = flown == MPC_CONTROLLER
    elif policy == "baseline" and not Path(policy).is_dir():
        use_dir = None
        same = flown == "baseline"
    else:
        use_dir = Path(policy)
        same = flown_dir is not None and _same_path(use_dir, flown_dir)
    controller = make_controller(None if use_dir is None else str(use_dir), cfg.envelope, cfg.r_d_m,
                                 cfg.eta_l_d_rad, cfg.xi_f_d_rad, cfg.law_gains, cfg.response, cfg.control_hz)
    loaded = getattr(controller, "policy", None)
    if not same:  # another controller than flew: the law's gains as the bridge would choose them for it
        gains = what_if_gains(loaded, _flown_residual(flown, flown_dir), cfg.law_gains)
        if gains != cfg.law_gains:
            residual = loaded is not None and loaded.base != "none"
            whose = "the replayed policy's base law's" if residual else "the code defaults"
            notes.append(f"law gains: {whose}, not the recorded ones (see replay.what_if_gains)")
            cfg = replace(cfg, law_gains=gains)
            if loaded is None:
                controller = make_controller(None if use_dir is None else str(use_dir), cfg.envelope, cfg.r_d_m,
                                             cfg.eta_l_d_rad, cfg.xi_f_d_rad, gains, cfg.response, cfg.control_hz)
    if loaded is not None:
        if not same and loaded.control_hz != cfg.control_hz:
            notes.append(f"control rate {loaded.control_hz:g} Hz (the policy's) instead of the logged "
                         f"{cfg.control_hz:g} Hz")
            cfg = replace(cfg, control_hz=loaded.control_hz)
        if same and flown_sha and loaded.manifest.get("weights_sha256") != flown_sha:
            notes.append(f"the policy at {use_dir} changed since the flight (weights_sha256 differs): "
                         "exact replay is not expected")
    return ReplaySetup(cfg, controller, "baseline" if use_dir is None else str(use_dir), flown, same,
                       config_from, notes)


def what_if_gains(replayed, flown_residual: bool | None, recorded: GuidanceGains) -> GuidanceGains:
    """The guidance law's gains of a what-if replay (``--policy``, not the controller that flew),
    as :func:`~formation_bridge.companion.bridge.make_bridge` chooses them for that controller with the
    flight's options: a residual policy (``replayed.base != "none"``) flies its own base law
    (``base_gains``; it refuses ``--law-gains``). The baseline and a non-residual policy (the law
    that flies, or its separation guard's) keep the recorded gains if the flight's controller was
    not residual (``flown_residual`` False): those are then the flight's ``--law-gains`` file or
    the defaults, what the same command line gives any such controller. Otherwise -- the recorded
    gains were a residual's base law, no choice of the command line, or it is unknown whether the
    flown controller was residual (None) -- the code defaults, :class:`GuidanceGains`."""
    return law_gains_for(replayed, recorded if flown_residual is False else None)


def _flown_residual(flown: str | None, flown_dir: Path | None) -> bool | None:
    """Whether the controller that flew was a residual policy; None: unknown (not recorded, or its
    directory is not found or no longer loads)."""
    if flown == "baseline":
        return False
    if flown_dir is None:
        return None
    from formation_bridge.control.policy import load_policy

    try:
        return load_policy(flown_dir).base != "none"
    except InputError:
        return None


# -- setpoints on the wire --------------------------------------------------------------------------


class WireCommand(NamedTuple):
    kind: str
    """roll / airspeed / altitude."""
    tick_ms: int
    """Autopilot time (ms) of the control tick that sent it."""
    value: float
    """As on the wire (float32): roll rad (from q), airspeed m/s (param2), altitude m AMSL (z)."""
    payload: bytes
    """The MAVLink payload: what "bit for bit" compares."""


def _payload(buf: bytes | bytearray) -> bytes:
    header = 10 if buf[0] == mc.mavlink.PROTOCOL_MARKER_V2 else 6
    return bytes(buf[header:header + buf[1]])


_F32 = struct.Struct("<f")


def _f32(x: float) -> float:
    """``x`` as a MAVLink float field carries it (IEEE single precision)."""
    return _F32.unpack(_F32.pack(x))[0]


def setpoint_of(msg) -> tuple[str, float] | None:
    """(kind, value as on the wire) of a bridge setpoint message, None for anything else."""
    kind = msg.get_type()
    if kind == "SET_ATTITUDE_TARGET":
        return ROLL, mc.quaternion_to_euler([_f32(v) for v in msg.q])[0]
    if kind == "COMMAND_INT":
        if msg.command == mc.mavlink.MAV_CMD_GUIDED_CHANGE_SPEED:
            return AIRSPEED, _f32(msg.param2)
        if msg.command == mc.mavlink.MAV_CMD_GUIDED_CHANGE_ALTITUDE:
            return ALTITUDE, _f32(msg.z)
    return None


ALL_INPUTS = frozenset({AUTOPILOT, SENSOR, LEADER})


def link_of(msg, cfg: BridgeConfig) -> str:
    """The bridge input a logged message is: the live bridge's own routing for a link that carries
    all three inputs (:func:`formation_bridge.companion.bridge.link_role`), as a tlog does not say which link
    a packet came on. Same as separate links whenever each carried only its own input's traffic."""
    return link_role(ALL_INPUTS, msg, cfg.leader_sysid)


def _keyed(commands: list[WireCommand]) -> dict[tuple[str, int, int], WireCommand]:
    seen: Counter[tuple[str, int]] = Counter()
    out = {}
    for c in commands:
        n = seen[(c.kind, c.tick_ms)]
        seen[(c.kind, c.tick_ms)] += 1
        out[(c.kind, c.tick_ms, n)] = c
    return out


def compare_exact(logged: list[WireCommand], recomputed: list[WireCommand]) -> dict[str, Any]:
    """Per kind: counts, matched (same key), identical (same payload), and the first difference."""
    lk, rk = _keyed(logged), _keyed(recomputed)
    out: dict[str, Any] = {}
    first = None
    for kind in KINDS:
        lkeys = {k for k in lk if k[0] == kind}
        rkeys = {k for k in rk if k[0] == kind}
        both = lkeys & rkeys
        differing = sorted(k for k in both if lk[k].payload != rk[k].payload)
        out[kind] = {"logged": len(lkeys), "recomputed": len(rkeys), "matched": len(both),
                     "identical": len(both) - len(differing), "logged_only": len(lkeys - rkeys),
                     "recomputed_only": len(rkeys - lkeys)}
        candidates = [(k[1], "differs", lk[k].value, rk[k].value) for k in differing[:1]]
        candidates += [(k[1], "logged only", lk[k].value, None) for k in sorted(lkeys - rkeys)[:1]]
        candidates += [(k[1], "recomputed only", None, rk[k].value) for k in sorted(rkeys - lkeys)[:1]]
        for tick_ms, what, lv, rv in candidates:
            if first is None or tick_ms < first["t_s"] * 1000 - 0.5:
                scale = math.degrees(1.0) if kind == ROLL else 1.0
                first = {"t_s": tick_ms / 1000.0, "kind": kind, "what": what,
                         "logged": None if lv is None else lv * scale,
                         "recomputed": None if rv is None else rv * scale}
    exact = bool(logged) and all(v["identical"] == v["logged"] == v["recomputed"] for v in out.values())
    return {"exact": exact, "commands": out, "first_difference": first}


def _series(commands: list[WireCommand], kind: str) -> tuple[np.ndarray, np.ndarray]:
    pairs = sorted((c.tick_ms, c.value) for c in commands if c.kind == kind)
    return np.array([p[0] for p in pairs], dtype=np.int64), np.array([p[1] for p in pairs], dtype=float)


def _held(t_ms: np.ndarray, values: np.ndarray, at_ms: np.ndarray, max_age_ms: float) -> np.ndarray:
    """The value in effect at each ``at_ms`` (the latest at or before it, if not older than max_age)."""
    out = np.full(len(at_ms), np.nan)
    if len(t_ms) == 0:
        return out
    i = np.searchsorted(t_ms, at_ms, side="right") - 1
    ok = (i >= 0) & (at_ms - t_ms[np.clip(i, 0, None)] <= max_age_ms)
    out[ok] = values[i[ok]]
    return out


# -- the replay -------------------------------------------------------------------------------------


def _num(row: list[str], column: str) -> float:
    text = row[TELEMETRY_COLUMNS.index(column)]
    return float(text) if text else math.nan


def _clean(obj: Any) -> Any:
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, (np.floating, np.integer)):
        return _clean(obj.item())
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return obj


def _read_head(reader: TlogReader, messages, path: Path) -> list:
    """The log's packets up to its first of a known type: a file without one is refused (one line,
    exit 2) before anything is set up."""
    head = []
    for msg in messages:
        head.append(msg)
        if not msg.get_type().startswith("UNKNOWN"):
            break
    if reader.known_packets == 0:
        reader.close()
        raise InputError(f"no MAVLink packets in it ({reader.file_bytes} bytes, {reader.bad_packets} bad): "
                         "not a tlog", source=str(path))
    return head


def replay(log: str | Path, policy: str | None = None, plots: str | Path | None = None) -> dict[str, Any]:
    """Re-run the bridge over ``log``; the ``replay --json`` object (SPEC) with more detail.

    ``policy``: a policy directory or "baseline" instead of the controller that flew;
    ``plots``: a directory for the PNGs and the per-tick CSV.
    """
    path = Path(log)
    reader = TlogReader(path)
    t0 = time.perf_counter()
    messages = iter(reader)
    head = _read_head(reader, messages, path)
    read_s = time.perf_counter() - t0
    setup = load_setup(path, policy)
    cfg = setup.cfg
    core = BridgeCore(cfg, setup.controller)
    own = (cfg.sysid, cfg.compid)
    autopilot = (cfg.target_sysid, mc.AUTOPILOT_COMPONENT)
    scratch = mc.new_mav(*own)
    logged: list[WireCommand] = []
    pending: list[tuple[str, float, bytes]] = []  # logged speed/altitude commands awaiting their tick's roll
    recomputed: list[WireCommand] = []
    rows: list[list[str]] = []
    first_ms = last_ms = None
    t0 = time.perf_counter()
    try:
        for msg in itertools.chain(head, messages):
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            if src == own:
                sp = setpoint_of(msg)
                if sp is not None:
                    payload = _payload(msg.get_msgbuf())
                    if sp[0] == ROLL:
                        tick = int(msg.time_boot_ms)
                        logged.extend(WireCommand(k, tick, v, p) for k, v, p in pending)
                        pending.clear()
                        logged.append(WireCommand(ROLL, tick, sp[1], payload))
                    else:
                        pending.append((sp[0], sp[1], payload))
                continue
            if src == autopilot and msg.get_type() == "ATTITUDE":
                last_ms = int(msg.time_boot_ms)
                first_ms = last_ms if first_ms is None else first_ms
            if core.done:
                continue  # the live bridge stopped here (--until)
            for _link, out in core.on_message(link_of(msg, cfg), msg):
                if out.get_type() not in ("SET_ATTITUDE_TARGET", "COMMAND_INT"):
                    continue
                sp = setpoint_of(out)
                if sp is not None:  # encoded as the live link encodes it: the payload is what goes out
                    recomputed.append(WireCommand(sp[0], int(round(core.t_s * 1000)), sp[1],
                                                  _payload(mc.pack(out, scratch))))
            if core.rows:
                rows.extend(core.rows)
                core.rows.clear()
    finally:
        reader.close()
    wall_s = read_s + time.perf_counter() - t0
    if pending:  # the log ends (or its roll message is lost) after a speed/altitude command
        tick = last_ms if last_ms is not None else 0
        logged.extend(WireCommand(k, tick, v, p) for k, v, p in pending)
    notes = list(setup.notes)
    if first_ms is None:
        notes.append(f"no ATTITUDE from the follower's autopilot ({autopilot[0]}/{autopilot[1]}): nothing to replay")
    if not logged:
        notes.append(f"no setpoints from the bridge ({own[0]}/{own[1]}) in the log: nothing to compare")
    duration_s = (last_ms - first_ms) / 1000.0 if first_ms is not None else (
        (reader.last_timestamp or 0.0) - (reader.first_timestamp or 0.0))

    exact = compare_exact(logged, recomputed)
    ticks = per_tick(logged, recomputed, rows, cfg)
    compared = np.isfinite(ticks["recomputed_roll_deg"])
    roll_diff = np.abs(ticks["roll_diff_deg"][compared])
    speed_diff = ticks["airspeed_diff_mps"][compared]
    speed_diff = np.abs(speed_diff[np.isfinite(speed_diff)])
    report = {
        "log": str(path),
        "packets": reader.packets,
        "bad_packets": reader.bad_packets,
        "skipped_bytes": reader.skipped_bytes,
        "duration_s": duration_s,
        "commands_compared": int(compared.sum()),
        "max_roll_diff_deg": float(roll_diff.max()) if len(roll_diff) else None,
        "max_airspeed_diff_mps": float(speed_diff.max()) if len(speed_diff) else None,
        "policy": setup.policy,
        "logged_policy": setup.flown,
        "same_controller": setup.same_controller,
        "exact": exact["exact"],
        "first_difference": exact["first_difference"],
        "commands": exact["commands"],
        "rms_roll_diff_deg": float(np.sqrt(np.mean(roll_diff**2))) if len(roll_diff) else None,
        "rms_airspeed_diff_mps": float(np.sqrt(np.mean(speed_diff**2))) if len(speed_diff) else None,
        "unknown_packets": reader.unknown_packets,
        "reader_errors": reader.reader_errors,
        "file_bytes": reader.file_bytes,
        "log_wall_s": (reader.last_timestamp or 0.0) - (reader.first_timestamp or 0.0),
        "systems": {f"{s}/{c}": n for (s, c), n in sorted(reader.systems.items())},
        "config_from": setup.config_from,
        "control_hz": cfg.control_hz,
        "control_rate_hz": core.control_rate_hz(),
        "control_rate_warning": core.control_rate_warning(),
        "ticks": core.stats["ticks"],
        "estimated": estimated_metrics(rows, cfg),
        "replay_wall_s": wall_s,
        "bridge_step_us": step_stats(core.step_us),
        "speedup": duration_s / wall_s if wall_s > 0 else None,
        "plots": None,
        "notes": notes,
    }
    if plots is not None:
        report["plots"] = [str(p) for p in write_plots(Path(plots), ticks, logged, recomputed, rows, cfg)]
    return _clean(report)


def per_tick(logged: list[WireCommand], recomputed: list[WireCommand], rows: list[list[str]],
             cfg: BridgeConfig) -> dict[str, np.ndarray]:
    """Per logged control tick: logged and recomputed roll (deg) and airspeed in effect (m/s), their
    differences, and the replayed estimate's formation errors at that tick (NaN where absent)."""
    t_ms, roll = _series(logged, ROLL)
    r_ms, r_roll = _series(recomputed, ROLL)
    ls_ms, l_speed = _series(logged, AIRSPEED)
    rs_ms, r_speed = _series(recomputed, AIRSPEED)
    logged_roll = np.degrees(roll)
    recomputed_roll = np.degrees(_held(r_ms, r_roll, t_ms, OVERRIDE_TIMEOUT_MS))
    logged_speed = _held(ls_ms, l_speed, t_ms, math.inf)
    recomputed_speed = _held(rs_ms, r_speed, t_ms, math.inf)
    err = _errors(rows, cfg)
    at = {ms: i for i, ms in enumerate(err["t_ms"])}
    idx = np.array([at.get(int(ms), -1) for ms in t_ms], dtype=np.int64)

    def pick(a: np.ndarray) -> np.ndarray:
        out = np.full(len(idx), np.nan)
        out[idx >= 0] = a[idx[idx >= 0]]
        return out

    return {"t_s": t_ms / 1000.0, "logged_roll_deg": logged_roll, "recomputed_roll_deg": recomputed_roll,
            "roll_diff_deg": logged_roll - recomputed_roll, "logged_airspeed_mps": logged_speed,
            "recomputed_airspeed_mps": recomputed_speed, "airspeed_diff_mps": logged_speed - recomputed_speed,
            "est_e_r_m": pick(err["e_r_m"]), "est_e_eta_deg": pick(np.degrees(err["e_eta_rad"])),
            "est_e_xi_deg": pick(np.degrees(err["e_xi_rad"]))}


def _errors(rows: list[list[str]], cfg: BridgeConfig) -> dict[str, np.ndarray]:
    """Formation errors of the replayed estimate at every tick (SPEC conventions, on the estimate)."""
    from formation_bridge.physics.relative import wrap_pi

    t = np.array([_num(r, "t_s") for r in rows])
    r = np.array([_num(r, "est_r_m") for r in rows])
    eta_l = np.radians([_num(r, "est_eta_l_deg") for r in rows])
    xi_f = np.radians([_num(r, "est_xi_f_deg") for r in rows])
    return {"t_s": t, "t_ms": np.round(t * 1000).astype(np.int64) if len(t) else np.zeros(0, np.int64),
            "e_r_m": r - cfg.r_d_m, "e_eta_rad": wrap_pi(eta_l - cfg.eta_l_d_rad), "e_xi_rad": xi_f - cfg.xi_f_d_rad}


def estimated_metrics(rows: list[list[str]], cfg: BridgeConfig) -> dict[str, Any]:
    """The SPEC formation metrics computed on the replayed *estimate* (not truth)."""
    from formation_bridge.metrics import episode_metrics

    err = _errors(rows, cfg)
    ok = np.isfinite(err["e_r_m"]) & np.isfinite(err["e_eta_rad"]) & np.isfinite(err["e_xi_rad"])
    if not ok.any():
        return {"ticks": 0}
    t = err["t_s"][ok]
    window = min(STEADY_WINDOW_S, float(t[-1] - t[0]))
    zeros = np.zeros(int(ok.sum()))
    m = episode_metrics(t, err["e_r_m"][ok], err["e_eta_rad"][ok], err["e_xi_rad"][ok], zeros, zeros,
                        settle_by_s=math.inf, steady_window_s=window)
    return {"ticks": int(ok.sum()), "steady_window_s": window, "range_rms_m": m.range_rms_m,
            "azimuth_rms_deg": m.azimuth_rms_deg, "elevation_rms_deg": m.elevation_rms_deg,
            "range_max_m": m.range_max_m, "azimuth_max_deg": m.azimuth_max_deg,
            "elevation_max_deg": m.elevation_max_deg, "settling_time_s": m.settling_time_s,
            "set_point": {"range_m": cfg.r_d_m, "eta_l_deg": math.degrees(cfg.eta_l_d_rad),
                          "xi_f_deg": math.degrees(cfg.xi_f_d_rad)}}


# -- plots and the per-tick table -----------------------------------------------------------------


def write_plots(out: Path, ticks: dict[str, np.ndarray], logged: list[WireCommand], recomputed: list[WireCommand],
                rows: list[list[str]], cfg: BridgeConfig) -> list[Path]:
    """``replay_commands.png``, ``replay_errors.png`` and ``replay_ticks.csv`` into ``out``."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(f"cannot create the plots directory ({err.strerror})", source=str(out)) from None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    table = out / "replay_ticks.csv"
    with open(table, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(list(ticks))
        for i in range(len(ticks["t_s"])):
            w.writerow(["" if not np.isfinite(v[i]) else f"{v[i]:.6g}" for v in ticks.values()])
    written.append(table)

    kinds = [k for k in KINDS if any(c.kind == k for c in logged + recomputed)] or [ROLL, AIRSPEED]
    fig, axes = plt.subplots(len(kinds), 1, figsize=(9, 2.6 * len(kinds) + 0.6), sharex=True, squeeze=False)
    units = {ROLL: ("roll command", "deg", math.degrees(1.0)), AIRSPEED: ("airspeed command", "m/s", 1.0),
             ALTITUDE: ("altitude command", "m AMSL", 1.0)}
    for ax, kind in zip(axes[:, 0], kinds, strict=True):
        label, unit, scale = units[kind]
        for commands, who, style in ((logged, "logged", dict(color="black", lw=1.6)),
                                     (recomputed, "recomputed", dict(color="tab:orange", lw=1.0, ls="--"))):
            t_ms, v = _series(commands, kind)
            if len(t_ms):
                ax.step(t_ms / 1000.0, v * scale, where="post", label=who, **style)
        ax.set_ylabel(f"{label} ({unit})")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("autopilot time (s)")
    fig.suptitle("bridge setpoints: logged vs recomputed")
    path = out / "replay_commands.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    written.append(path)

    err = _errors(rows, cfg)
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for ax, key, label, scale, band in ((axes[0], "e_r_m", "e_r (m)", 1.0, 2.0),
                                        (axes[1], "e_eta_rad", "e_eta (deg)", math.degrees(1.0), 3.0),
                                        (axes[2], "e_xi_rad", "e_xi (deg)", math.degrees(1.0), 3.0)):
        ax.plot(err["t_s"], err[key] * scale)
        ax.axhspan(-band, band, color="green", alpha=0.15)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[2].set_xlabel("autopilot time (s)")
    fig.suptitle("formation errors of the replayed estimate (not truth; settle band shaded)")
    path = out / "replay_errors.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    written.append(path)
    return written


# -- human output -----------------------------------------------------------------------------------


def format_report(rep: dict[str, Any]) -> str:
    def f(v, fmt: str = ".3g", unit: str = "") -> str:
        return "-" if v is None else f"{v:{fmt}}{unit}"

    lines = [f"replay {rep['log']}",
             f"  read {rep['packets']} packets ({rep['unknown_packets']} of unknown type), {rep['bad_packets']} bad, "
             f"{rep['skipped_bytes']} bytes skipped of {rep['file_bytes']}; {rep['duration_s']:.1f} s of flight "
             f"(autopilot time; the log spans {rep['log_wall_s']:.1f} s of wall time)",
             "  systems (sysid/compid: packets): " + ", ".join(f"{k}: {v}" for k, v in rep["systems"].items()),
             f"  controller: {rep['policy']} (flew: {rep['logged_policy'] or 'unknown'}); configuration from "
             f"{rep['config_from']}; {rep['ticks']} ticks at {rep['control_hz']:g} Hz configured, "
             + (f"{rep['control_rate_hz']:.2f} Hz achieved" if rep.get("control_rate_hz") else "no setpoints sent"),
             *([f"  {rep['control_rate_warning']}"] if rep.get("control_rate_warning") else []),
             "",
             f"  {'setpoint':10s} {'logged':>7s} {'recomputed':>10s} {'matched':>8s} {'identical':>9s}",
             "  " + "-" * 48]
    for kind, c in rep["commands"].items():
        lines.append(f"  {kind:10s} {c['logged']:7d} {c['recomputed']:10d} {c['matched']:8d} {c['identical']:9d}")
    lines.append("")
    lines.append(f"  per tick ({rep['commands_compared']} logged ticks compared): roll diff max "
                 f"{f(rep['max_roll_diff_deg'], '.4g', ' deg')}, rms {f(rep['rms_roll_diff_deg'], '.4g', ' deg')}; "
                 f"airspeed diff max {f(rep['max_airspeed_diff_mps'], '.4g', ' m/s')}, "
                 f"rms {f(rep['rms_airspeed_diff_mps'], '.4g', ' m/s')}")
    if rep["exact"]:
        lines.append("  exact: yes -- every recomputed setpoint is bit for bit the logged one")
    else:
        d = rep["first_difference"]
        where = "" if d is None else (f" (first at t = {d['t_s']:.2f} s: {d['kind']} {d['what']}, logged "
                                      f"{f(d['logged'], '.6g')}, recomputed {f(d['recomputed'], '.6g')})")
        lines.append(f"  exact: no{where}")
    e = rep["estimated"]
    if e.get("ticks"):
        sp = e["set_point"]
        lines.append(f"  estimated formation vs set-point (r {sp['range_m']:g} m, eta_l {sp['eta_l_deg']:g} deg, "
                     f"xi_f {sp['xi_f_deg']:g} deg), last {e['steady_window_s']:.0f} s: range rms "
                     f"{e['range_rms_m']:.2f} m, azimuth rms {e['azimuth_rms_deg']:.2f} deg, elevation rms "
                     f"{e['elevation_rms_deg']:.2f} deg; settled {f(e['settling_time_s'], '.1f', ' s')}")
    if rep.get("speedup"):
        lines.append(f"  replay {rep['replay_wall_s']:.2f} s wall: x{rep['speedup']:.0f} real time")
    if rep.get("bridge_step_us"):
        lines.append(f"  bridge step in this process {rep['bridge_step_us']['median']:.0f} / "
                     f"{rep['bridge_step_us']['p90']:.0f} µs (median / p90)")
    for p in rep.get("plots") or []:
        lines.append(f"  wrote {p}")
    for note in rep["notes"]:
        lines.append(f"  note: {note}")
    return "\n".join(lines)


__all__ = ["ReplaySetup", "TlogReader", "WireCommand", "compare_exact", "config_from_record", "format_report",
           "link_of", "load_setup", "per_tick", "replay", "setpoint_of"]
