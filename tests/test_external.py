"""`sim --follower-endpoint`: the world around an external autopilot (formation_bridge.sim.external_world).

The external autopilot here is our simulated FC (``python -m formation_bridge.sim.flight_controller --realtime``)
run standalone as its own process on its own socket, standing in for ArduPlane SITL (not
installed here): real MAVLink 2 over real loopback sockets, but our FC's behaviour, not ArduPlane's.
"""

import csv
import io
import json
import math
import os
import re
import select
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")

from formation_bridge.companion import codec as mc  # noqa: E402
from formation_bridge.sim.external_world import (  # noqa: E402
    MODE_TAKEOFF,
    ROUTED_MESSAGES,
    StartSequence,
    decode_global_position_int,
    fix_position_ned,
    leader_start,
    routed_to_bridge,
)

ROOT = Path(__file__).resolve().parents[1]

NEAR = """\
name: circle_near
duration_s: 30
control_hz: 20
leader:
  start: {altitude_m: 300, airspeed_mps: 24, course_deg: 0}
  program:
    - {duration_s: 300, airspeed_mps: 24, turn_radius_m: 200, direction: right, climb_mps: 0}
formation: {range_m: 30, eta_l_deg: 225, xi_f_deg: 0}
follower_start: {range_m: 45, eta_l_deg: 225, xi_f_deg: 0, airspeed_mps: 24, course_offset_deg: 0}
sensor: paper
wind: {north_mps: 0, east_mps: 0, down_mps: 0}
settle_by_s: 30
steady_window_s: 10
"""


# -- the start sequence (pure) ---------------------------------------------------------------------------


def _kinds(actions):
    return [(a.kind, a.value, a.name) for a in actions]


def _accept(srv: socket.socket, stop: threading.Event) -> socket.socket | None:
    """The first TCP client of ``srv`` (None if ``stop`` is set first), retrying on timeouts."""
    while not stop.is_set():
        try:
            return srv.accept()[0]
        except OSError:
            continue
    return None


def test_start_from_the_ground_takes_off_then_guided():
    seq = StartSequence(takeoff_alt_m=100.0, retry_s=1.0)
    assert seq.update(0.0, None, False, None, bridge_ready=False) == []  # nothing heard yet
    acts = seq.update(0.1, mc.MODE_INITIALISING, False, 0.0, bridge_ready=False)
    assert seq.phase == "takeoff_param" and seq.took_off
    assert _kinds(acts) == [("param", 100.0, "TKOFF_ALT")]  # PARAM_SET before anything else
    assert seq.update(0.5, mc.MODE_INITIALISING, False, 0.0, False) == []  # retried once a second, not every call
    assert _kinds(seq.update(1.2, mc.MODE_INITIALISING, False, 0.0, False)) == [("param", 100.0, "TKOFF_ALT")]
    # the echo (here clamped by the autopilot) is the climb target; only then TAKEOFF
    assert _kinds(seq.update(1.3, mc.MODE_INITIALISING, False, 0.0, False, takeoff_alt_echo_m=90.0)) == [
        ("mode", MODE_TAKEOFF, "")]
    assert seq.phase == "takeoff_mode" and seq.takeoff_alt_m == 90.0
    acts = seq.update(1.5, MODE_TAKEOFF, False, 0.0, False)
    assert seq.phase == "arm" and _kinds(acts) == [("arm", None, "")]
    assert seq.update(1.7, MODE_TAKEOFF, False, 0.0, False) == []
    assert _kinds(seq.update(2.6, MODE_TAKEOFF, False, 0.0, False)) == [("arm", None, "")]  # pre-arm refused: again
    assert seq.update(3.0, MODE_TAKEOFF, True, 0.5, False) == [] and seq.phase == "climb"
    assert seq.update(20.0, MODE_TAKEOFF, True, 60.0, False) == [] and seq.phase == "climb"
    assert seq.update(30.0, MODE_TAKEOFF, True, 84.0, False) == [] and seq.phase == "climb"  # 90 - 5 m not yet
    assert seq.update(40.0, MODE_TAKEOFF, True, 86.0, False) == [] and seq.phase == "guided"
    assert seq.update(41.0, MODE_TAKEOFF, True, 100.0, bridge_ready=False) == []  # GUIDED waits for the bridge
    assert _kinds(seq.update(42.0, MODE_TAKEOFF, True, 100.0, True)) == [("mode", mc.MODE_GUIDED, "")]
    assert seq.update(42.5, mc.MODE_GUIDED, True, 100.0, True) == [] and seq.phase == "started"
    assert [p for _, p in seq.log] == ["takeoff_param", "takeoff_mode", "arm", "climb", "guided", "started"]


def test_start_fails_without_a_tkoff_alt_echo():
    seq = StartSequence(takeoff_alt_m=100.0, guided_timeout_s=5.0)
    for t in range(0, 8):
        seq.update(float(t), mc.MODE_INITIALISING, False, 0.0, False)
    assert seq.phase == "failed" and "PARAM_VALUE" in seq.reason


def test_start_in_the_air_goes_straight_to_guided():
    seq = StartSequence(takeoff_alt_m=100.0)
    acts = seq.update(0.0, mc.MODE_LOITER, True, 250.0, bridge_ready=True)
    assert _kinds(acts) == [("mode", mc.MODE_GUIDED, "")] and not seq.took_off
    seq.update(0.3, mc.MODE_GUIDED, True, 250.0, True)
    assert seq.phase == "started"


def test_a_takeoff_under_way_is_let_climb_first():
    seq = StartSequence(takeoff_alt_m=100.0)
    assert seq.update(0.0, MODE_TAKEOFF, True, 25.0, bridge_ready=True) == [] and seq.phase == "climb"
    seq.update(30.0, MODE_TAKEOFF, True, 97.0, True)
    assert seq.phase == "guided" and not seq.took_off


def test_start_fails_with_a_reason_when_the_autopilot_will_not_arm():
    seq = StartSequence(takeoff_alt_m=50.0, arm_timeout_s=10.0)
    seq.update(0.0, mc.MODE_INITIALISING, False, 0.0, True)
    seq.update(0.2, mc.MODE_INITIALISING, False, 0.0, True, takeoff_alt_echo_m=50.0)
    seq.update(0.5, MODE_TAKEOFF, False, 0.0, True)
    for t in range(1, 12):
        seq.update(float(t), MODE_TAKEOFF, False, 0.0, True)
    assert seq.phase == "failed" and "did not arm" in seq.reason
    assert seq.update(20.0, MODE_TAKEOFF, True, 0.0, True) == []  # failed stays failed


# -- geometry, router, GPS ---------------------------------------------------------------------------------


def test_leader_start_puts_the_follower_at_the_scenario_geometry_drawn_as_eval_draws_it():
    from dataclasses import replace

    from formation_bridge.learning.env import EnvConfig, FormationVecEnv
    from formation_bridge.physics.airframe import load_airframe
    from formation_bridge.physics.relative import relative_state
    from formation_bridge.scenarios import load_scenario
    from formation_bridge.sim.kinematic import FOLLOWER, LEADER

    scn = load_scenario("circle_paper", load_airframe(None))
    env = FormationVecEnv(replace(EnvConfig(), scenarios=("circle_paper",)), 1, seed=7, autoreset=False)
    env.reset()
    x = env.world.x
    v = lambda k: np.array([math.cos(x[4, k, 0]), math.sin(x[4, k, 0]), 0.0]) * x[3, k, 0]  # noqa: E731
    want = relative_state(x[:3, LEADER, 0], v(LEADER), x[:3, FOLLOWER, 0], v(FOLLOWER))

    p_f = np.array([120.0, -40.0, -280.0])
    course_f = math.radians(75.0)
    start = leader_start(scn, p_f, course_f, np.random.default_rng(7))
    v_l = start.airspeed_mps * np.array([math.cos(start.course_rad), math.sin(start.course_rad), 0.0])
    v_f = 24.0 * np.array([math.cos(course_f), math.sin(course_f), 0.0])
    got = relative_state(start.position_ned_m, v_l, p_f, v_f)
    for key in ("r", "eta_l", "xi_f"):
        assert abs(float(getattr(got, key)) - float(getattr(want, key))) < 1e-9, key
    assert start.airspeed_mps == scn.leader.start.airspeed_mps


def test_router_keeps_the_gps_family_and_our_own_replies_from_the_bridge():
    mav = mc.mavlink
    gpi = mav.MAVLink_global_position_int_message(1000, 470000000, 80000000, 300000, 300000, 0, 0, 0, 0)
    assert not routed_to_bridge(gpi)
    assert not routed_to_bridge(mav.MAVLink_gps_raw_int_message(0, 3, 1, 2, 3, 0, 0, 0, 0, 10))
    assert routed_to_bridge(mc.attitude(1.0, 0.1, 0.0, 0.0))
    assert routed_to_bridge(mc.heartbeat_autopilot(mc.MODE_GUIDED, True))
    assert not routed_to_bridge(mc.command_ack(mav.MAV_CMD_DO_SET_MODE, 0, 255, 190))  # the world's
    assert routed_to_bridge(mc.command_ack(mav.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 1, 191))  # the bridge's
    assert not routed_to_bridge(mav.MAVLink_statustext_message(6, b"hello"))  # not read by the bridge: kept


def _messages_with_position_fields():
    """Every message of pymavlink's shipped MAVLink 2 dialects that carries a position -- generated
    from the dialect definitions, not listed: a field named lat, lon, lng, latitude, longitude, alt
    or altitude (as a word of the field name: ``lat_int``, ``home_lat``, ``alt_msl``, ``altitude``),
    a field in degE7 (``gpsLat``), a field naming GPS, or x, y and z together (a local position,
    or lat/lon/alt as MISSION_ITEM_INT and COMMAND_INT carry them)."""
    import importlib
    import pkgutil

    import pymavlink.dialects.v20 as v20

    word = re.compile(r"(^|_)(lat|lon|lng|latitude|longitude|alt|altitude)(_|$|\d)|gps", re.IGNORECASE)
    found = {}
    for info in pkgutil.iter_modules(v20.__path__):
        if info.name in ("test", "python_array_test"):
            continue
        dialect = importlib.import_module(f"pymavlink.dialects.v20.{info.name}")
        for cls in dialect.mavlink_map.values():
            units = getattr(cls, "fieldunits_by_name", {})
            hits = [f for f in cls.fieldnames if word.search(f) or units.get(f) == "degE7"]
            if {"x", "y", "z"} <= set(cls.fieldnames):
                hits += ["x", "y", "z"]
            if hits:
                found[cls.msgname] = (cls, hits)
    return found


def test_no_message_with_a_position_field_reaches_the_bridge():
    """The router's allowlist against every position-carrying message of every shipped dialect (not
    against a list of our own). VFR_HUD is the one exception, on purpose: its ``alt`` is the
    autopilot's altitude (read by the bridge only as the base of altitude commands) and its
    ``groundspeed`` is never read (test_companion_side_reads_no_gps_field)."""
    from pymavlink.dialects.v20.ardupilotmega import MAVLink_message

    found = _messages_with_position_fields()
    assert len(found) > 70  # the generator works: these are all in there
    for name in ("GLOBAL_POSITION_INT", "GPS_RAW_INT", "HIGH_LATENCY2", "DEEPSTALL", "ADSB_VEHICLE", "AIS_VESSEL",
                 "CAMERA_FEEDBACK", "FOLLOW_TARGET", "HOME_POSITION", "TERRAIN_REPORT", "GPS_INPUT",
                 "GLOBAL_POSITION_SENSOR", "LOCAL_POSITION_NED", "MISSION_ITEM_INT",
                 "UAVIONIX_ADSB_OUT_DYNAMIC", "NAV_CONTROLLER_OUTPUT"):
        assert name in found, name
    passed = set()
    for name, (cls, _) in found.items():
        msg = cls.__new__(cls)
        MAVLink_message.__init__(msg, cls.id, cls.msgname)
        if routed_to_bridge(msg):
            passed.add(name)
    assert passed == {"VFR_HUD"}, passed
    assert ROUTED_MESSAGES == {"HEARTBEAT", "ATTITUDE", "VFR_HUD", "SYS_STATUS", "COMMAND_ACK", "TIMESYNC",
                               "PARAM_VALUE"}  # (the autopilot's limits: companion/autopilot_limits.py)


def test_companion_side_reads_no_gps_field():
    """docs/mavlink.md: no GPS field may feed the bridge's estimator. The router keeps them away;
    this keeps the code that would read them away too."""
    field = re.compile(r"\.(lat|lon|relative_alt|groundspeed|groundspeed_mps)\b|GLOBAL_POSITION|GPS_RAW|FOLLOW_TARGET|"
                       r"ADSB_VEHICLE")
    pkg = ROOT / "formation_bridge"
    # every module of the companion side but the codec, which also encodes the simulated FCs' GPS messages
    files = [*sorted(f for f in (pkg / "companion").glob("*.py") if f.name != "codec.py"),
             *sorted((pkg / "control").glob("*.py")), pkg / "commands" / "fly.py"]
    assert {"bridge.py", "estimator.py", "guidance.py", "fly.py", "replay.py"} <= {f.name for f in files}
    for f in files:
        name, text = f.name, f.read_text()
        code = re.sub(r'"""(.|\n)*?"""', "", text)  # docstrings may say "no GPS"
        assert not field.search(code), (name, field.search(code).group(0))


@pytest.fixture
def _fc():
    from formation_bridge.physics.airframe import load_airframe
    from formation_bridge.sim.flight_controller import FcParams, FlightController, OwnState

    own = OwnState(0.0, 0.0, 300.0, 0.0, 24.0)
    return FlightController(FcParams(load_airframe(None).envelope, 24.0), 0.0, own), own


def test_global_position_int_is_off_until_asked(_fc):
    from formation_bridge.sim.flight_controller import MSG_ID_GLOBAL_POSITION_INT

    fc, own = _fc
    assert MSG_ID_GLOBAL_POSITION_INT not in fc.due_streams(0)
    ack = fc.handle(mc.set_message_interval(1, MSG_ID_GLOBAL_POSITION_INT, 0.025), 0.0, own)
    assert ack[0].result == mc.RESULT_ACCEPTED
    due = fc.due_streams(1_000_000)
    assert MSG_ID_GLOBAL_POSITION_INT in due and due[-1] == mc.MSG_ID_ATTITUDE  # ATTITUDE still last


def test_global_position_int_round_trips_to_ned():
    from formation_bridge.sim.flight_controller import global_position_int
    from formation_bridge.sim.jsbsim_aircraft import DEFAULT_ORIGIN, AircraftState

    p = np.array([812.3, -1534.7, -301.2])
    v = np.array([12.34, -20.5, 1.25])
    s = AircraftState(0.0, p, v, v, 24.0, 0.1, 0.05, 1.0, 0, 0, 0, 0.05, 0, 0.05, 301.2, False, "")
    buf = mc.pack(global_position_int(DEFAULT_ORIGIN, 12.5, s), mc.new_mav(1, 1))
    msg = mc.parse(mc.new_mav(255, 190), buf)[0]
    fix = decode_global_position_int(msg)
    assert fix.t_ap_s == 12.5 and abs(fix.relative_alt_m - 301.2) < 1e-3
    assert np.allclose(fix.velocity_ned_mps, np.round(v * 100) / 100)
    assert np.allclose(fix_position_ned(DEFAULT_ORIGIN, fix), p, atol=0.02)  # 1e-7 deg ~ 1 cm


# -- the CLI -----------------------------------------------------------------------------------------------


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _run_group(cmd, timeout):
    """subprocess.run in its own process group, the whole group killed if it overruns or the test
    fails (the CLI's world and bridge are its children: no orphans)."""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # the group's stragglers, if any
        except ProcessLookupError:
            pass
        if proc.poll() is None:
            proc.communicate()
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


def _sim(args, tmp_path, timeout=90):
    return _run_group([sys.executable, "-m", "formation_bridge", "sim", *args, "--out", str(tmp_path / "runs")],
                      timeout)


@pytest.mark.parametrize("url", ["nonsense://x", "udpout:127.0.0.1:99999", "tcp:localhost"])
def test_a_garbled_url_is_one_line_and_exit_2(tmp_path, url):
    proc = _sim(["--follower-endpoint", url], tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "--follower-endpoint" in lines[0] and url in lines[0], lines
    assert "Traceback" not in proc.stderr and not (tmp_path / "runs").exists()


def test_an_unreachable_autopilot_is_one_line_and_exit_2(tmp_path):
    url = f"tcp:127.0.0.1:{_closed_port()}"
    proc = _sim(["--follower-endpoint", url, "--duration", "5"], tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()  # no "no policy" note before the error: one line
    assert len(lines) == 1 and url in lines[0] and "cannot open" in lines[0], lines
    assert "Traceback" not in proc.stderr
    assert not list((tmp_path / "runs").glob("*"))  # nothing ran: no run directory left


# -- end to end against our simulated FC standing in for ArduPlane SITL ------------------------------------


class TcpPort:
    """A TCP port (as SITL's serial0, ``tcp:127.0.0.1:5760``) in front of a UDP server (our FC): one
    client, as SITL takes one per port. The TCP byte stream is re-framed by a MAVLink parser, one
    frame per datagram (what the FC's datagram parser expects), so a frame split across two TCP
    reads cannot be cut in two; the FC's datagrams go into the stream as they are."""

    def __init__(self, udp_port: int) -> None:
        self.srv = socket.socket()
        self.srv.bind(("127.0.0.1", 0))
        self.srv.listen(1)
        self.srv.settimeout(0.5)
        self.port = self.srv.getsockname()[1]
        self.udp_port = udp_port
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._relay, daemon=True)
        self.thread.start()

    def _relay(self) -> None:
        conn = _accept(self.srv, self.stop)
        if conn is None:
            return
        parser = mc.new_mav(255, 0)
        udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        udp.connect(("127.0.0.1", self.udp_port))
        with conn, udp:
            while not self.stop.is_set():
                for sock in select.select([conn, udp], [], [], 0.5)[0]:
                    try:
                        data = sock.recv(65536)
                    except OSError:  # ICMP unreachable once the FC has gone
                        continue
                    if sock is conn and not data:
                        return
                    if sock is udp:
                        conn.sendall(data)
                        continue
                    for msg in parser.parse_buffer(data) or []:
                        if msg.get_type() != "BAD_DATA":
                            udp.send(msg.get_msgbuf())

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5)
        self.srv.close()


@pytest.mark.slow
def test_sim_flies_an_external_follower_into_formation(tmp_path):
    from formation_bridge.commands.simulate import read_truth, truth_window

    scenario = tmp_path / "near.yaml"
    scenario.write_text(NEAR)
    env = {**os.environ, "MAVLINK20": "1"}
    # the "external autopilot": our simulated follower FC as its own process, airborne in LOITER, on its own clock
    double = subprocess.Popen([sys.executable, "-m", "formation_bridge.sim.flight_controller", "--scenario",
                               str(scenario),
                               "--realtime", "--initial-mode", "loiter", "--duration", "120",
                               "--truth-log", str(tmp_path / "double_truth.csv")],
                              stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env,
                              start_new_session=True)
    relay = None
    try:
        assert select.select([double.stdout], [], [], 60)[0], "the simulated FC did not start"
        ready = json.loads(double.stdout.readline())
        relay = TcpPort(ready["ports"]["follower"])
        gains = tmp_path / "gains.yaml"  # a dead-band a little wider than the default: passed on to the bridge
        gains.write_text("airspeed_lead_deadband_mps: 0.6\n")
        proc = _sim(["--follower-endpoint", f"tcp:127.0.0.1:{relay.port}", "--scenario", str(scenario),
                     "--duration", "25", "--seed", "0", "--json", "--no-plots", "--law-gains", str(gains),
                     "--controller", "baseline"],
                    tmp_path, timeout=120)
        double.send_signal(signal.SIGTERM)
        double_out = double.communicate(timeout=30)[0]
    finally:
        _killpg(double)  # (whatever failed above: no orphan left behind)
        if relay is not None:
            relay.close()
    assert proc.returncode == 0, proc.stderr
    assert "note: no policy" not in proc.stderr  # --controller baseline asked for the law: nothing to note
    summary = json.loads(proc.stdout)
    run_dir = Path(summary["run_dir"])
    double_done = json.loads(double_out.strip().splitlines()[-1])
    assert double_done["event"] == "done"

    # taken into GUIDED by the world (airborne already: no takeoff), and left in LOITER at the end
    ext = summary["external"]
    assert ext["modes"] == ["LOITER", "GUIDED", "LOITER"]
    assert ext["start"] == {"phases": ["guided", "started"], "took_off": False, "takeoff_alt_m": None,
                            "mode_lost": 0, "prearm": None, "left": ext["start"]["left"]}
    assert ext["start"]["left"].startswith("armed in LOITER")
    assert ext["hand_back"] == {"sent": 1, "result": "LOITER", "came_back": False}  # the world chose GUIDED
    modes = [r["mode"] for r in csv.DictReader(open(tmp_path / "double_truth.csv"))]
    first_guided = modes.index("GUIDED")
    assert set(modes[:first_guided]) == {"LOITER"} and modes[-1] == "LOITER"
    assert summary["end_reason"] is None and summary["clock"] == "realtime"
    assert summary["law_gains"] == str(gains)
    assert json.loads((run_dir / "bridge.json").read_text())["config"]["law_gains"]["airspeed_lead_deadband_mps"] == 0.6
    # the bridge commanded it: the external FC took its roll (mask 198) and airspeed commands
    fc = double_done["fc"]
    # nothing refused but the speed and altitude changes that crossed the final switch to LOITER: FAILED,
    # as ArduPlane answers outside GUIDED. The bridge learns of the mode from the 1 Hz heartbeat, but a
    # FAILED holds further changes of its command until then: at worst the speed and the altitude change
    # of the tick that drew the first FAILED, and those of one more tick if the ACK's trip through the
    # router took longer than a tick: 4 (1 in each of 3 runs; up to 7 of ~1 s of changes without the hold).
    # A hold per command (speed, altitude): one or two holds once anything was refused
    assert fc["set_attitude_target"] > 300 and fc["change_speed"] > 0
    assert fc["denied"] == fc["failed_not_guided"] <= 4
    holds = summary["bridge"]["failed_holds"]
    assert (1 <= holds <= min(fc["failed_not_guided"], 2)) if fc["failed_not_guided"] else holds == 0, (holds, fc)
    assert ext["router"]["set_attitude_target"] >= fc["set_attitude_target"]

    # the bridge's tlog: the follower through the router, leader and sensor from the world, no GPS at all
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(run_dir / "mavlink.tlog"))
    seen = Counter()
    while (m := conn.recv_msg()) is not None:
        seen[(m.get_type(), m.get_srcSystem(), m.get_srcComponent())] += 1
        if m.get_type() == "SET_ATTITUDE_TARGET":
            assert m.type_mask == 198 and m.target_system == 1
    assert seen[("HEARTBEAT", 1, 1)] >= 20 and seen[("ATTITUDE", 1, 1)] >= 400
    assert seen[("ATTITUDE", 2, 1)] >= 400 and seen[("LANDING_TARGET", 1, 100)] >= 400
    assert seen[("SET_ATTITUDE_TARGET", 1, 191)] > 300
    from_autopilot = {k[0] for k in seen if k[1:] == (1, 1)}
    assert from_autopilot <= ROUTED_MESSAGES and "GLOBAL_POSITION_INT" not in from_autopilot, from_autopilot
    assert ext["router"]["kept"] > 100  # GLOBAL_POSITION_INT at 40 Hz was on the autopilot's link, and kept back

    # converged (truth): SPEC metrics over the steady window, and the last 5 s inside a band
    entry = summary["scenarios"][0]
    assert entry["range_rms_m"] < 3.0 and entry["azimuth_rms_deg"] < 5.0 and entry["elevation_rms_deg"] < 3.0
    truth = read_truth(run_dir / "truth.csv")
    assert truth["r_m"][0] == pytest.approx(45.0, abs=0.5)  # the scenario's start geometry, around the follower
    assert abs(truth["e_r_m"][0]) > 10  # it started outside the band
    tail = truth_window(truth, truth["t_s"][-1] - 5.0)
    assert tail["e_r_m_max"] < 3.0 and tail["e_eta_deg_max"] < 5.0 and tail["e_xi_deg_max"] < 3.0
    assert tail["forced_share"] > 0.95
    rows = list(csv.DictReader(open(run_dir / "telemetry.csv")))
    assert sum(1 for r in rows if r["truth_r_m"]) > 0.9 * len(rows)  # truth joined on the autopilot clock


# -- a scripted autopilot (ArduPlane-shaped, over TCP as SITL's serial0) and a stand-in bridge -----------


class FakePlane:
    """A TCP server (one client, as a SITL port) speaking MAVLink 2 as a minimal airborne ArduPlane in
    LOITER: HEARTBEAT at 2 Hz, GLOBAL_POSITION_INT and ATTITUDE at 25 Hz (flying north at 24 m/s,
    300 m up), DO_SET_MODE obeyed unless ``mode_lock``; ``script(plane, t_since_guided_s)`` is
    called each tick to misbehave; ``frozen`` stops it as SIGSTOP would. Every command received is logged
    with its time. Plus a stand-in
    bridge once :meth:`attach_bridge` is given the world's ports: a companion HEARTBEAT to each port
    every 0.2 s (until ``bridge_silent``), LANDING_TARGETs counted."""

    def __init__(self, mav_type=None, script=None, mode_lock=False):
        self.mav_type = mc.mavlink.MAV_TYPE_FIXED_WING if mav_type is None else mav_type
        self.script = script or (lambda plane, t: None)
        self.mode_lock = mode_lock
        self.mode = mc.MODE_LOITER
        self.srv = socket.socket()
        self.srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.srv.bind(("127.0.0.1", 0))
        self.srv.listen(1)
        self.port = self.srv.getsockname()[1]
        self.commands = []  # (t, command id, param1, param2)
        self.landing_targets = []
        self.send_gpi = self.send_att = self.send_hb = True
        self.nan_attitude = False
        self.close_now = False
        self.frozen = False  # SIGSTOP: nothing sent, nothing read (what arrives waits in the socket)
        self.bridge_silent = False
        self.guided_at = None
        self.bridge_ports = None
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def attach_bridge(self, ports):
        self.bridge_ports = ports

    def do_set_modes(self, mode=None):
        return [c for c in self.commands if c[1] == mc.mavlink.MAV_CMD_DO_SET_MODE and (mode is None or c[3] == mode)]

    def _run(self):
        import time

        tx, rx = mc.new_mav(1, 1), mc.new_mav(1, 1)
        br_tx, br_rx = mc.new_mav(1, 191), mc.new_mav(1, 191)
        udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        udp.setblocking(False)
        self.srv.settimeout(0.2)
        conn = None
        try:
            conn = _accept(self.srv, self.stop)
            if conn is None:
                return
            conn.setblocking(False)
            t0 = time.monotonic()
            next_hb = next_fast = next_br = t0
            n = 0
            while not self.stop.is_set():
                now = time.monotonic()
                t = now - t0
                if self.guided_at is not None:
                    self.script(self, now - self.guided_at)
                if self.close_now:
                    if self.close_now == "reset":  # RST, not FIN
                        conn.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
                    conn.close()
                    conn = None
                    return
                if self.frozen:
                    time.sleep(0.005)
                    continue
                out = []
                if now >= next_hb:
                    next_hb += 0.5
                    if self.send_hb:
                        out.append(mavlink_hb(self.mav_type, self.mode))
                if now >= next_fast:
                    next_fast += 0.04
                    n += 1
                    north = 24.0 * t
                    lat = 47.0 + north / 6371000.0 * 180 / math.pi
                    if self.send_gpi:
                        out.append(mc.mavlink.MAVLink_global_position_int_message(
                            int(t * 1000), int(round(lat * 1e7)), int(8e8), 300000, 300000, 2400, 0, 0, 0))
                    if self.send_att:
                        nan = float("nan") if self.nan_attitude else 0.0
                        out.append(mc.mavlink.MAVLink_attitude_message(int(t * 1000), nan, 0.0, 0.0, 0.0, 0.0, 0.0))
                for msg in out:
                    try:
                        conn.sendall(mc.pack(msg, tx))
                    except OSError:
                        return
                try:
                    data = conn.recv(65536)
                except BlockingIOError:
                    data = None
                except OSError:
                    return
                if data == b"":
                    return
                for msg in mc.parse(rx, data or b""):
                    if msg.get_type() == "COMMAND_LONG" and msg.get_srcSystem() == 255:
                        self.commands.append((now, msg.command, msg.param1, msg.param2))
                        if msg.command == mc.mavlink.MAV_CMD_DO_SET_MODE and not self.mode_lock:
                            self.mode = int(msg.param2)
                            if self.mode == mc.MODE_GUIDED and self.guided_at is None:
                                self.guided_at = now
                # the stand-in bridge
                if self.bridge_ports is not None:
                    if now >= next_br and not self.bridge_silent:
                        next_br = now + 0.2
                        for port in self.bridge_ports.values():
                            udp.sendto(mc.pack(mc.heartbeat_companion(), br_tx), ("127.0.0.1", port))
                    while True:
                        try:
                            data = udp.recv(65536)
                        except (BlockingIOError, OSError):
                            break
                        for msg in mc.parse(br_rx, data):
                            if msg.get_type() == "LANDING_TARGET":
                                self.landing_targets.append((now, msg.distance, msg.x, msg.y, msg.z))
                time.sleep(0.005)
        finally:
            udp.close()
            if conn is not None:
                conn.close()
            self.srv.close()

    def close(self):
        self.stop.set()
        self.thread.join(5)


def mavlink_hb(mav_type, mode):
    mav = mc.mavlink
    base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_SAFETY_ARMED
    return mav.MAVLink_heartbeat_message(mav_type, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, base, mode, mav.MAV_STATE_ACTIVE, 3)


def _world(plane, tmp_path, **cfg):
    """An in-process ExternalWorld around ``plane``; the stand-in bridge joins on "ready"."""
    from formation_bridge.sim.external_world import ExternalConfig, ExternalWorld

    scenario = tmp_path / "near.yaml"
    scenario.write_text(NEAR)

    class Out(io.StringIO):
        def write(self, text):
            event = json.loads(text)
            if event["event"] == "ready":
                plane.attach_bridge(event["ports"])
            self.events.append(event)
            return len(text)

    out = Out()
    out.events = []
    cfg = {"duration_s": 8.0, **cfg}
    world = ExternalWorld(ExternalConfig(f"tcp:127.0.0.1:{plane.port}", str(scenario), 0, **cfg), out=out)
    return world, out.events


def _fly(tmp_path, what=None, t_s: float = 0.6, **cfg):
    """An ExternalWorld flown around a new FakePlane, with ``what(plane)`` done ``t_s`` after
    GUIDED took (if given): (the world's done event, the plane, when ``what`` ran)."""
    plane = FakePlane()
    at = _after(plane, what, t_s) if what is not None else []
    world, _ = _world(plane, tmp_path, **cfg)
    try:
        done = world.run()
    finally:
        plane.close()
    return done, plane, at


def _after(plane, what, t_s):
    """A script: ``what(plane)`` once, ``t_s`` after the world's GUIDED took; the time it ran."""
    at = []

    def script(p, since_guided_s):
        if since_guided_s >= t_s and not at:
            at.append(time.monotonic())
            what(p)

    plane.script = script
    return at


def test_a_pilots_mode_is_never_overridden(tmp_path):
    """A pilot takes the aircraft to RTL mid-run: the run ends, and the world sends no DO_SET_MODE
    after that (pushing LOITER until LOITER showed would undo the pilot's RTL)."""
    plane = FakePlane()
    at = _after(plane, lambda p: setattr(p, "mode", mc.MODE_RTL), 0.6)
    world, events = _world(plane, tmp_path)
    try:
        done = world.run()
    finally:
        plane.close()
    assert at and "left GUIDED (mode RTL)" in done["end_reason"] and not done["failed"]
    assert plane.do_set_modes(mc.MODE_GUIDED) and not [c for c in plane.do_set_modes() if c[0] > at[0]]
    assert done["hand_back"]["sent"] == 0 and "left alone" in done["hand_back"]["result"]
    assert plane.mode == mc.MODE_RTL and events[-1]["event"] == "done"


def test_a_stop_signal_hands_back_at_most_once_a_second(tmp_path):
    """Ctrl-C / SIGTERM: the hand-back waits on time, DO_SET_MODE at most once a second (it was a
    busy loop: 75,088 of them in 2.5 s); here the autopilot ignores them, so the whole window runs."""
    plane = FakePlane()
    world, _ = _world(plane, tmp_path, hand_back_s=2.5)

    def stop(p):
        p.mode_lock = True
        world.stop_signal = signal.SIGTERM

    at = _after(plane, stop, 0.6)
    try:
        done = world.run()
    finally:
        plane.close()
    assert at and done["end_reason"] == "stopped by SIGTERM"
    loiter = [c[0] for c in plane.do_set_modes(mc.MODE_LOITER)]
    assert 2 <= len(loiter) <= 4, loiter  # 2.5 s at 1/s
    assert all(b - a > 0.8 for a, b in zip(loiter, loiter[1:], strict=False)), loiter
    assert done["hand_back"] == {"sent": len(loiter), "result": "still GUIDED after 2.5 s", "came_back": False}


def test_the_hand_back_runs_when_the_world_fails_inside(tmp_path, monkeypatch):
    """A bug inside the run still leaves the aircraft in LOITER, not on the last override."""
    plane = FakePlane()
    world, _ = _world(plane, tmp_path)
    real = world._record

    def broken(t_s, *args):
        if t_s > 0.5:
            raise RuntimeError("a bug")
        real(t_s, *args)

    monkeypatch.setattr(world, "_record", broken)
    try:
        with pytest.raises(RuntimeError, match="a bug"):
            world.run()
    finally:
        plane.close()
    assert plane.do_set_modes(mc.MODE_LOITER) and plane.mode == mc.MODE_LOITER
    assert world.hand_back == {"sent": 1, "result": "LOITER", "came_back": False}


def test_a_bridge_gone_silent_ends_the_run_and_hands_back(tmp_path):
    done, plane, at = _fly(tmp_path, lambda p: setattr(p, "bridge_silent", True), 0.6, bridge_silent_s=1.5)
    assert at and done["failed"] and done["end_reason"] == "the bridge went silent for 1.5 s"
    assert plane.mode == mc.MODE_LOITER and done["hand_back"]["result"] == "LOITER"


def test_a_stale_position_stops_the_sensor_then_fails_the_run(tmp_path):
    done, plane, at = _fly(tmp_path, lambda p: setattr(p, "send_gpi", False), 1.0)
    assert at and done["failed"] and done["end_reason"] == "position stream lost (no GLOBAL_POSITION_INT for 2 s)"
    before = [t for t, *_ in plane.landing_targets if t < at[0]]
    after = [t for t, *_ in plane.landing_targets if t > at[0] + 0.9]  # 0.5 s stale (this profile: no latency) + margin
    assert len(before) >= 5 and not after, (len(before), len(after))
    asked = [c for c in plane.commands if c[1] == mc.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL and c[2] == 33]
    assert any(c[0] > at[0] + 0.4 for c in asked)  # asked for again once stale
    loiter = [t for t, *_ in plane.do_set_modes(mc.MODE_LOITER)]  # the hand-back: right after the run ended
    assert loiter and 1.9 < loiter[0] - at[0] < 4.0 and plane.mode == mc.MODE_LOITER, loiter


def test_nan_attitude_never_reaches_the_wire(tmp_path):
    done, plane, at = _fly(tmp_path, lambda p: setattr(p, "nan_attitude", True), 1.0)
    assert at and done["end_reason"] == "attitude stream lost (no ATTITUDE for 2 s)"
    assert len(plane.landing_targets) > 10
    assert all(math.isfinite(v) for row in plane.landing_targets for v in row[1:])


def test_the_start_fails_without_a_position_stream(tmp_path):
    plane = FakePlane()
    plane.send_gpi = False
    world, _ = _world(plane, tmp_path, fix_timeout_s=1.5)
    try:
        done = world.run()
    finally:
        plane.close()
    assert done["failed"] and "no GLOBAL_POSITION_INT within 1.5 s" in done["end_reason"]
    assert not plane.do_set_modes() and done["hand_back"]["sent"] == 0


def test_the_start_fails_when_the_autopilot_goes_silent(tmp_path):
    """Silent during the start (here: GUIDED refused, then no heartbeat): the heartbeat-lost limit
    applies there too, and nothing is handed back (the world never got GUIDED)."""
    plane = FakePlane(mode_lock=True)
    world, _ = _world(plane, tmp_path, heartbeat_lost_s=1.5)
    timer = threading.Timer(1.5, lambda: setattr(plane, "send_hb", False))
    timer.start()
    try:
        done = world.run()
    finally:
        timer.cancel()
        plane.close()
    assert done["failed"] and done["end_reason"] == "start failed: external autopilot silent for 1.5 s"
    assert plane.do_set_modes(mc.MODE_GUIDED) and not plane.do_set_modes(mc.MODE_LOITER)


def test_not_an_arduplane_is_refused_with_exit_2(tmp_path):
    """A Copter would get ArduPlane's mode numbers (15 = Copter AUTOTUNE): refused before any command."""
    plane = FakePlane(mav_type=mc.mavlink.MAV_TYPE_QUADROTOR)
    try:
        proc = _sim(["--follower-endpoint", f"tcp:127.0.0.1:{plane.port}"], tmp_path, timeout=60)
    finally:
        plane.close()
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()  # the no-policy note only once the world is ready: never here
    assert len(lines) == 1 and lines[0].startswith("formation-bridge sim: error: --follower-endpoint tcp:"), lines
    assert "not an ArduPlane (type MAV_TYPE_QUADROTOR = 2, autopilot MAV_AUTOPILOT_ARDUPILOTMEGA = 3)" in lines[0]
    assert not plane.commands and not list((tmp_path / "runs").glob("*"))


def test_an_empty_endpoint_is_refused(tmp_path):
    proc = _sim(["--follower-endpoint", ""], tmp_path, timeout=60)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and "--follower-endpoint" in lines[0], proc.stderr


def test_read_json_line_skips_what_is_not_an_event(capsys):
    from formation_bridge.commands.simulate import read_json_line

    code = "print('EOF on TCP socket'); print(5); print(); print('{\"event\": \"done\"}')"
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        got = []
        with pytest.raises(EOFError):
            for _ in range(10):
                got.append(read_json_line(proc, 10.0))
    finally:
        proc.kill()
        proc.communicate()
    assert got == [None, None, None, {"event": "done"}]
    assert capsys.readouterr().err.count("not a JSON event") == 2


def _killpg(proc):
    """Kill ``proc``'s process group (started with start_new_session=True), whatever is left of it."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.communicate()


def test_a_closed_autopilot_link_ends_the_run_cleanly(tmp_path):
    """SITL exits (TCP EOF): pymavlink printed "EOF on TCP socket" to stdout on every read and the
    event pipe flooded. Now: one "done" with the reason, no hand-back, a handful of JSON lines,
    no traceback -- and the real world process never imported torch."""
    scenario = tmp_path / "near.yaml"
    scenario.write_text(NEAR)
    plane = FakePlane()
    at = _after(plane, lambda p: setattr(p, "close_now", True), 0.6)
    world = subprocess.Popen([sys.executable, "-m", "formation_bridge.sim.external_world", "--follower-endpoint",
                              f"tcp:127.0.0.1:{plane.port}", "--scenario", str(scenario), "--duration", "20"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             env={**os.environ, "MAVLINK20": "1"}, start_new_session=True)
    lines = []
    try:
        deadline = time.monotonic() + 45
        while time.monotonic() < deadline:
            if not select.select([world.stdout], [], [], 1.0)[0]:
                continue
            line = world.stdout.readline()
            if not line:
                break
            lines.append(line)
            if '"ready"' in line:
                plane.attach_bridge(json.loads(line)["ports"])
        world.wait(10)
        err = world.stderr.read()
    finally:
        _killpg(world)
        plane.close()
    events = [json.loads(ln) for ln in lines]  # every line is JSON
    assert at and world.returncode == 0 and len(events) < 100, (world.returncode, len(events))
    done = events[-1]
    assert done["event"] == "done" and done["failed"]
    assert done["end_reason"] == "autopilot lost: the autopilot closed the TCP connection"
    assert done["run_failed"] == done["end_reason"]
    assert done["hand_back"] == {"sent": 0, "result": "link lost"}
    assert "Traceback" not in err and "EOF on TCP socket" not in err
    assert done["torch_imported"] is False


def _child_pids(pid):
    try:
        return [int(p) for p in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def test_the_world_stops_when_the_bridge_dies(tmp_path):
    """The bridge killed mid-run: the parent sees the process go, stops the world at once (well inside
    the world's own 5 s bridge-silence limit), and the world hands back to LOITER."""
    scenario = tmp_path / "near.yaml"
    scenario.write_text(NEAR)
    plane = FakePlane()
    cmd = [sys.executable, "-m", "formation_bridge", "sim", "--follower-endpoint", f"tcp:127.0.0.1:{plane.port}",
           "--scenario", str(scenario), "--duration", "30", "--json", "--no-plots", "--out", str(tmp_path / "runs")]
    cli = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    killed = None
    try:
        deadline = time.monotonic() + 60
        while killed is None and time.monotonic() < deadline and cli.poll() is None:
            time.sleep(0.1)
            if plane.guided_at is not None and time.monotonic() - plane.guided_at > 1.0:
                for child in _child_pids(cli.pid):
                    if b"formation_bridge.companion.bridge" in Path(f"/proc/{child}/cmdline").read_bytes():
                        os.kill(child, signal.SIGKILL)
                        killed = time.monotonic()
        out, err = cli.communicate(timeout=60)
    finally:
        _killpg(cli)
        plane.close()
    assert killed is not None and cli.returncode == 1, err  # the run itself failed
    summary = json.loads(out)
    assert summary["end_reason"] == "the bridge exited (code -9) mid-run", summary["end_reason"]
    assert summary["run_failed"] == summary["end_reason"] and "the run failed: the bridge exited" in err
    loiter = [t for t, *_ in plane.do_set_modes(mc.MODE_LOITER)]
    assert loiter and loiter[0] - killed < 3.0 and plane.mode == mc.MODE_LOITER
    assert summary["external"]["hand_back"] == {"sent": 1, "result": "LOITER", "came_back": False}


def test_a_reset_autopilot_link_ends_the_run_without_a_traceback(tmp_path):
    plane = FakePlane()
    at = _after(plane, lambda p: setattr(p, "close_now", "reset"), 0.6)
    world, events = _world(plane, tmp_path)
    try:
        done = world.run()
    finally:
        plane.close()
    assert at and done["failed"] and done["autopilot_lost"] == "the TCP connection was reset", done["end_reason"]
    assert done["hand_back"] == {"sent": 0, "result": "link lost"} and events[-1]["event"] == "done"


def test_a_collision_is_the_formations_failure_not_the_runs(tmp_path):
    """A collision ends the run as failed (the formation failed) but is no run failure (exit 0): the
    autopilot and the bridge did what was asked. The check that marks a run failure once ran after
    the collision was set and took it for one."""
    plane = FakePlane()
    world, _ = _world(plane, tmp_path)
    world.collision_range_m = 1e6  # every step "collides"
    try:
        done = world.run()
    finally:
        plane.close()
    assert done["failed"] and done["end_reason"].startswith("collision") and done["run_failed"] is None
    assert done["hand_back"]["result"] == "LOITER"


def test_a_lost_stream_is_a_run_failure(tmp_path):
    done, plane, at = _fly(tmp_path, lambda p: setattr(p, "send_gpi", False), 1.0)
    assert at and done["run_failed"] == done["end_reason"] == "position stream lost (no GLOBAL_POSITION_INT for 2 s)"


def test_a_frozen_autopilot_fails_the_run_and_is_handed_back_when_it_comes_back(tmp_path):
    """SIGSTOP mid-run: the attitude stream is lost (the run failed) and the hand-back waits for the
    autopilot; when it resumes it first reads the LOITER sent meanwhile (as a stopped process finds
    its socket's backlog) and is not left in GUIDED with nothing commanding it."""
    plane = FakePlane()
    resumed = []

    def freeze(p):
        p.frozen = True
        timer = threading.Timer(4.0, lambda: (resumed.append(time.monotonic()), setattr(p, "frozen", False)))
        timer.daemon = True
        timer.start()

    at = _after(plane, freeze, 0.6)
    world, _ = _world(plane, tmp_path, duration_s=20.0)
    try:
        done = world.run()
    finally:
        plane.close()
    assert at and resumed and done["run_failed"] == done["end_reason"] == "attitude stream lost (no ATTITUDE for 2 s)"
    assert plane.mode == mc.MODE_LOITER and done["hand_back"]["came_back"] and done["hand_back"]["result"] == "LOITER"


def test_sim_exits_1_when_the_run_failed_and_0_when_the_formation_did(monkeypatch, capsys):
    """``sim --follower-endpoint``: a run failure (autopilot lost or frozen, the start, the bridge) is
    exit 1, with a line that says so; a collision or a lost leader is exit 0 (a flight that ran)."""
    from formation_bridge.commands import cli
    from formation_bridge.sim import external_world

    base = {"end_reason": None, "run_failed": None, "run_dir": "runs/x", "policy": "baseline", "scenarios": [],
            "external": {}}
    for case, code in (({"end_reason": "autopilot lost: the TCP connection was reset",
                         "run_failed": "autopilot lost: the TCP connection was reset"}, 1),
                       ({"end_reason": "collision (r = 2.0 m)"}, 0), ({}, 0)):
        monkeypatch.setattr(external_world, "run_external_sim", lambda *a, _c=case, **k: {**base, **_c})
        monkeypatch.setattr(external_world, "format_external_summary", lambda s: f"ended: {s['end_reason']}")
        assert cli.main(["sim", "--follower-endpoint", "tcp:127.0.0.1:5760", "--no-plots"]) == code, case
