"""`formation-bridge fly`: the bridge as its own process against the simulated FCs (fc_sim in another).

The end-to-end tests fly a 30 s scenario whose follower starts 6 m off the set-point, in the FC's
lockstep (fly answers its TIMESYNC like sim's bridge does), and check the formation on the FC's
truth, the traffic in the tlog against the FC's own counts, and the ways a flight ends
(idle timeout, SIGTERM, SIGKILL with the logs intact).
"""

import csv
import json
import os
import select
import signal
import socket
import struct
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest

from formation_bridge.commands.cli import main
from formation_bridge.companion import codec as mc
from formation_bridge.companion.bridge import AUTOPILOT, LEADER, SENSOR, link_role, parse_link_url
from formation_bridge.errors import InputError
from formation_bridge.testing.netfault import TEST_KEY_HEX, write_near_scenario

os.environ.setdefault("MAVLINK20", "1")

KEY_HEX = TEST_KEY_HEX


def near_scenario(tmp_path: Path, duration: int = 30) -> Path:
    return write_near_scenario(tmp_path / "near_circle.yaml", duration)


def write_key(path: Path, text: str = KEY_HEX, mode: int = 0o600) -> Path:
    path.write_text(text + "\n")
    path.chmod(mode)
    return path


class FcProcess:
    """python -m formation_bridge.sim.flight_controller with its JSON-lines stdout."""

    def __init__(self, tmp_path: Path, scenario: Path, *extra: str) -> None:
        self.truth = tmp_path / "truth.csv"
        self.proc = subprocess.Popen([sys.executable, "-m", "formation_bridge.sim.flight_controller", "--scenario",
                                      str(scenario),
                                      "--truth-log", str(self.truth), *extra],
                                     stdout=subprocess.PIPE, stderr=open(tmp_path / "fc_sim.err", "w"), text=True)
        ready = self.line(60)
        assert ready and ready["event"] == "ready", ready
        self.ports = ready["ports"]
        self.done = None

    def line(self, timeout_s: float):
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout_s)
        if not ready:
            return None
        text = self.proc.stdout.readline()
        return json.loads(text) if text.strip() else None

    def wait_for(self, pred, timeout_s: float = 60.0):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            line = self.line(deadline - time.monotonic())
            if line is None:
                break
            if line.get("event") == "done":
                self.done = line
            if pred(line):
                return line
        raise AssertionError("the simulated FC did not report what was expected in time")

    def wait_done(self, timeout_s: float = 60.0) -> dict:
        if self.done is None:
            self.wait_for(lambda m: m.get("event") == "done", timeout_s)
        return self.done

    def interrupt(self) -> dict:
        """SIGINT: the FC finishes its step and reports."""
        self.proc.send_signal(signal.SIGINT)
        return self.wait_done(30)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(10)
        self.proc.stdout.close()


def fly_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "formation_bridge", "fly", *args]


def url(port: int) -> str:
    return f"udpout:127.0.0.1:{port}"


def read_tlog(path: Path):
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(path))
    msgs = []
    while (m := conn.recv_msg()) is not None:
        msgs.append(m)
    conn.close()
    return msgs


def walk_tlog(path: Path) -> tuple[int, int]:
    """(complete records, bytes left over): each record = 8-byte stamp + one MAVLink frame."""
    data = path.read_bytes()
    i = n = 0
    while i + 8 + 3 <= len(data):
        magic, length, flags = data[i + 8], data[i + 9], data[i + 10]
        assert magic in (0xFD, 0xFE), f"record {n}: not a MAVLink frame at byte {i + 8}"
        size = (12 + length + (13 if flags & 1 else 0)) if magic == 0xFD else 8 + length
        if i + 8 + size > len(data):
            break
        i += 8 + size
        n += 1
    return n, len(data) - i


def truth_tail(path: Path, last_s: float):
    rows = list(csv.DictReader(open(path)))
    t_end = float(rows[-1]["t_s"])
    return [r for r in rows if float(r["t_s"]) >= t_end - last_s]


def in_band(rows) -> bool:
    return all(abs(float(r["e_r_m"])) <= 2.0 and abs(float(r["e_eta_deg"])) <= 3.0 and abs(float(r["e_xi_deg"])) <= 3.0
               for r in rows)


# -- end to end -----------------------------------------------------------------------------------------


@pytest.mark.slow
def test_fly_settles_the_formation_and_logs_against_the_simulated_fc(tmp_path):
    fc = FcProcess(tmp_path, near_scenario(tmp_path))
    run = tmp_path / "run"
    try:
        proc = subprocess.run(fly_cmd("--connect", url(fc.ports["follower"]), "--sensor", url(fc.ports["sensor"]),
                                      "--leader", url(fc.ports["leader"]), "--scenario",
                                      str(tmp_path / "near_circle.yaml"), "--log", str(run), "--idle-timeout", "2",
                                      "--json"),
                              capture_output=True, text=True, timeout=120)
        done = fc.wait_done(30)
    finally:
        fc.close()
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)  # one JSON object on stdout, people's output on stderr
    assert json.loads((run / "summary.json").read_text()) == summary
    for name in ("mavlink.tlog", "telemetry.csv", "summary.json", "bridge.json"):
        assert (run / name).is_file(), name
    assert summary["end_reason"].startswith("idle timeout") and summary["autopilot_heard"]
    assert summary["autopilot_time_s"] == pytest.approx(30.0)
    # lockstep works with fly: every step waited for fly's TIMESYNC answer
    assert done["lockstep_timeouts"] == 0 and not done["failed"]
    # settled, on the FC's truth (the last 5 s inside the SPEC band) and on the bridge's own estimate
    assert in_band(truth_tail(fc.truth, 5.0))
    est = summary["estimate"]
    assert est["settling_time_s"] is not None and est["settling_time_s"] < 20.0
    assert est["commanding_fraction"] > 0.95
    # the tlog holds every setpoint the FC received, in standard format, no GPS
    msgs = read_tlog(run / "mavlink.tlog")
    seen = Counter((m.get_type(), m.get_srcSystem(), m.get_srcComponent()) for m in msgs)
    # (the setpoint answering the FC's very last ATTITUDE reaches it after it stopped reading)
    assert done["fc"]["set_attitude_target"] in (seen[("SET_ATTITUDE_TARGET", 1, 191)] - 1,
                                                 seen[("SET_ATTITUDE_TARGET", 1, 191)])
    assert done["fc"]["set_attitude_target"] >= 590
    assert seen[("LANDING_TARGET", 1, 100)] >= 590 and seen[("ATTITUDE", 2, 1)] >= 590
    assert seen[("TIMESYNC", 1, 191)] >= 590
    assert not any(k[0] in ("BAD_DATA", "GLOBAL_POSITION_INT", "GPS_RAW_INT") for k in seen)
    assert summary["bridge"]["tlog_packets"] == len(msgs) == walk_tlog(run / "mavlink.tlog")[0]


@pytest.mark.slow
def test_fly_signed_on_one_link_stops_cleanly_on_sigterm(tmp_path):
    key = write_key(tmp_path / "flight.key")
    fc = FcProcess(tmp_path, near_scenario(tmp_path), "--single-port", "--signing-key", str(key))
    run = tmp_path / "run"
    fly = subprocess.Popen(fly_cmd("--connect", url(fc.ports["follower"]), "--scenario",
                                   str(tmp_path / "near_circle.yaml"), "--signing-key", str(key), "--log", str(run),
                                   "--idle-timeout", "0", "--json"),
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        done = fc.wait_done(90)
        cmdlines = [Path(f"/proc/{p}/cmdline").read_bytes() for p in (fly.pid, fc.proc.pid)
                    if Path(f"/proc/{p}/cmdline").exists()]
        fly.send_signal(signal.SIGTERM)
        out, err = fly.communicate(timeout=30)
    finally:
        if fly.poll() is None:
            fly.kill()
        fc.close()
    assert fly.returncode == 130, err  # a clean stop by the user (SPEC)
    summary = json.loads(out)
    assert summary["end_reason"] == "SIGTERM" and summary["signing"] is True
    # everything on --connect: the shared link carried the sensor and the leader too
    (link,) = summary["bridge"]["links"].values()
    assert link["roles"] == ["autopilot", "leader", "sensor"]
    assert link["signing"]["good"] > 2000 and link["signing"]["rejected"] == 0
    assert done["signing"]["follower"]["good"] > 1000 and done["signing"]["follower"]["rejected"] == 0
    assert done["fc"]["set_attitude_target"] >= 590 and done["lockstep_timeouts"] == 0
    assert in_band(truth_tail(fc.truth, 5.0))
    # what went on the wire was signed (incompat flag bit 0), and the key is nowhere to be read
    msgs = read_tlog(run / "mavlink.tlog")
    assert msgs and all(m._header.incompat_flags & 1 for m in msgs)
    secret = bytes.fromhex(KEY_HEX)
    for text in (out, err, *(c.decode(errors="replace") for c in cmdlines),
                 *((run / n).read_text() for n in ("summary.json", "bridge.json", "telemetry.csv"))):
        assert KEY_HEX not in text.lower()
    assert secret not in (run / "mavlink.tlog").read_bytes()


@pytest.mark.slow
def test_sigkill_leaves_tlog_and_csv_readable_to_the_last_packet(tmp_path):
    fc = FcProcess(tmp_path, near_scenario(tmp_path, duration=60))
    run = tmp_path / "run"
    fly = subprocess.Popen(fly_cmd("--connect", url(fc.ports["follower"]), "--sensor", url(fc.ports["sensor"]),
                                   "--leader", url(fc.ports["leader"]), "--scenario",
                                   str(tmp_path / "near_circle.yaml"), "--log", str(run), "--idle-timeout", "0"),
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        fc.wait_for(lambda m: m.get("event") == "status" and m["t_s"] >= 10.0 and m["forced"], 60)
        os.kill(fly.pid, signal.SIGKILL)  # mid-flight, no chance to flush or close anything
        fly.wait(10)
        time.sleep(0.3)  # the FC takes in what was already on its socket
        done = fc.interrupt()
    finally:
        if fly.poll() is None:
            fly.kill()
        fc.close()
    assert fly.returncode == -signal.SIGKILL
    tlog = run / "mavlink.tlog"
    records, left = walk_tlog(tlog)
    assert left == 0 or left < 8 + 280  # at most a partial last record
    msgs = read_tlog(tlog)
    assert len(msgs) == records and not any(m.get_type() == "BAD_DATA" for m in msgs)
    sent = [m for m in msgs if m.get_type() == "SET_ATTITUDE_TARGET"]
    # every setpoint the FC received is in the log, but for one sent in the instant of the kill
    assert done["fc"]["set_attitude_target"] - 1 <= len(sent) <= done["fc"]["set_attitude_target"]
    assert len(sent) > 150
    with open(run / "telemetry.csv", newline="") as f:
        rows = list(csv.reader(f))
    head, body = rows[0], rows[1:]
    assert all(len(r) == len(head) for r in body[:-1]) and len(body[-1]) <= len(head)
    last_row_t = float(body[-1][0]) if len(body[-1]) == len(head) else float(body[-2][0])
    # the row of the last tick whose setpoint went out is there (at most that tick's row lost)
    assert last_row_t >= sent[-1].time_boot_ms / 1000.0 - 0.05 - 1e-6


# -- how a flight starts and ends, bad input -----------------------------------------------------------


def test_nothing_heard_fails_and_leaves_no_run_directory(tmp_path, capsys):
    quiet = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    quiet.bind(("127.0.0.1", 0))  # a peer that never answers
    try:
        rc = main(["fly", "--connect", url(quiet.getsockname()[1]), "--idle-timeout", "0.5",
                   "--log", str(tmp_path / "run"), "--json"])
    finally:
        quiet.close()
    captured = capsys.readouterr()
    assert rc == 1 and captured.out == ""
    last = captured.err.strip().splitlines()[-1]
    assert "nothing heard from the autopilot" in last and "idle timeout" in last and "nothing was received" in last
    assert not (tmp_path / "run").exists()


def test_sigint_while_waiting_for_the_autopilot_is_a_clean_stop(tmp_path):
    """fly says what it waits for; Ctrl-C then ends it with the summary and exit 130, and a flight
    that received nothing leaves no run directory (the default one, under the working directory)."""
    quiet = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    quiet.bind(("127.0.0.1", 0))  # a peer that never answers
    connect = url(quiet.getsockname()[1])
    fly = subprocess.Popen(fly_cmd("--connect", connect, "--json"), cwd=tmp_path, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    try:
        waiting, seen = f"waiting for a HEARTBEAT from the autopilot (sysid 1) on {connect}", []
        deadline = time.monotonic() + 60
        while not any(waiting in line for line in seen) and time.monotonic() < deadline:
            if select.select([fly.stderr], [], [], 1.0)[0]:
                seen.append(fly.stderr.readline())
        assert any(waiting in line for line in seen), "".join(seen)
        fly.send_signal(signal.SIGINT)
        out, err = fly.communicate(timeout=30)
    finally:
        if fly.poll() is None:
            fly.kill()
        quiet.close()
    err = "".join(seen) + err
    assert fly.returncode == 130, err
    summary = json.loads(out)
    assert summary["end_reason"] == "SIGINT" and summary["autopilot_heard"] is False and summary["run_dir"] is None
    assert "fly ended: SIGINT" in err and "no run directory kept" in err
    assert "Traceback" not in err and "failed" not in err
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize(("args", "names"), [
    (["--connect", "garbage"], "garbage"),
    (["--connect", "udpout:127.0.0.1"], "udpout:127.0.0.1"),
    (["--connect", "udpout:127.0.0.1:99999"], "99999"),
    (["--connect", "udpout:no-such-host.invalid:14550"], "no-such-host.invalid"),
    (["--connect", "tcp:127.0.0.1:1"], "refused"),
    (["--connect", "udpin:127.0.0.1:14550", "--sensor", "udp:foo"], "--sensor"),
    (["--connect", "udpin:127.0.0.1:14550", "--leader", "/dev/no_such_tty"], "/dev/no_such_tty"),
    (["--connect", "udpin:127.0.0.1:14550", "--profile", "px4"], "attitude + thrust"),
    (["--connect", "udpin:127.0.0.1:14550", "--leader-sysid", "1"], "--leader-sysid"),
    (["--connect", "udpin:127.0.0.1:14550", "--sysid", "2"], "--sysid"),
    (["--connect", "udpin:127.0.0.1:14550", "--rate", "100"], "40 Hz"),
    (["--connect", "udpin:127.0.0.1:14550", "--scenario", "no_such_scenario"], "no_such_scenario"),
    (["--connect", "udpin:127.0.0.1:14550", "--policy", "/no/such/policy"], "/no/such/policy"),
    (["--connect", "udpin:127.0.0.1:14550", "--idle-timeout", "-1"], "--idle-timeout"),
])
def test_bad_input_exits_2_with_one_line_and_creates_nothing(tmp_path, capsys, args, names):
    run = tmp_path / "run"
    try:
        rc = main(["fly", *args, "--log", str(run)])
    except SystemExit as exit_:  # argparse's own errors (a malformed number)
        rc = exit_.code
    captured = capsys.readouterr()
    assert rc == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and names in lines[0] and "Traceback" not in captured.err, captured.err
    assert captured.out == ""
    assert not run.exists()


def test_bad_files_exit_2(tmp_path, capsys):
    tlog = tmp_path / "old" / "mavlink.tlog"
    tlog.parent.mkdir()
    tlog.write_bytes(b"")
    key = write_key(tmp_path / "open.key", mode=0o644)
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    for args, names in ((["--connect", str(tlog)], str(tlog)),  # a log file is for replay (mavutil would open it)
                        (["--log", str(tlog.parent)], "already holds a flight log"),
                        (["--log", str(a_file)], "not a directory"),
                        (["--signing-key", str(key)], "chmod 600")):
        full = ["fly", "--connect", "udpin:127.0.0.1:14550", *args]
        if "--log" not in args:
            full += ["--log", str(tmp_path / "run")]
        assert main(full) == 2
        captured = capsys.readouterr()
        lines = captured.err.strip().splitlines()
        assert len(lines) == 1 and names in lines[0], captured.err
    assert not (tmp_path / "run").exists()


def test_connection_strings():
    assert parse_link_url("udpin:0.0.0.0:14550").device == "udpin:0.0.0.0:14550"
    assert parse_link_url("udp:127.0.0.1:14550").kind == "udpin"  # mavutil's legacy meaning
    assert parse_link_url("tcp:localhost:5760").device == "tcp:localhost:5760"
    for bad in ("udpout:host:0", "tcp::5760", "udpin:1.2.3.4:x", "serial:/dev/ttyS0", "x.tlog", "/bin/true"):
        with pytest.raises(InputError):
            parse_link_url(bad)


def test_one_link_carrying_all_three_inputs_routes_by_message():
    tx = {(1, 1): mc.new_mav(1, 1), (2, 1): mc.new_mav(2, 1), (1, 100): mc.new_mav(1, 100)}
    rx = mc.new_mav(1, 191)

    def wire(msg, ids):
        return mc.parse(rx, mc.pack(msg, tx[ids]))[0]

    every = {AUTOPILOT, SENSOR, LEADER}
    fix = wire(mc.landing_target_body_frd(1.0, 30.0, 0.5, 0.0), (1, 100))
    leader_att = wire(mc.attitude(1.0, 0.1, 0.0, 0.0), (2, 1))
    own_att = wire(mc.attitude(1.0, 0.1, 0.0, 0.0), (1, 1))
    assert [link_role(every, m, 2) for m in (fix, leader_att, own_att)] == [SENSOR, LEADER, AUTOPILOT]
    # on the autopilot's own link a LANDING_TARGET is still the sensor's only if that link is the sensor's
    assert link_role({AUTOPILOT, LEADER}, fix, 2) == AUTOPILOT
    assert link_role({SENSOR}, own_att, 2) == SENSOR


def test_log_writer_is_unbuffered(tmp_path):
    from formation_bridge.companion.bridge import TlogWriter

    w = TlogWriter(tmp_path / "x.tlog")
    frame = mc.pack(mc.heartbeat_companion(), mc.new_mav(1, 191))
    w.write(frame)
    data = (tmp_path / "x.tlog").read_bytes()  # before any flush or close
    assert len(data) == 8 + len(frame) and data[8:] == frame
    assert abs(struct.unpack(">Q", data[:8])[0] / 1e6 - time.time()) < 5
    w.close()


def test_status_lines_on_a_terminal():
    import io

    from formation_bridge.commands.fly import _status_printer
    from formation_bridge.companion.bridge import make_bridge

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    core = make_bridge(None, "circle_paper").core
    rx, fc = mc.new_mav(1, 191), mc.new_mav(1, 1)
    out = Terminal()
    status = _status_printer(out, "a HEARTBEAT from the autopilot")
    status(core)  # nothing heard yet: what it waits for
    assert out.getvalue() == "waiting for a HEARTBEAT from the autopilot; Ctrl-C ends\n"
    for msg in (mc.heartbeat_autopilot(mc.MODE_GUIDED, True), mc.attitude(0.05, 0.0, 0.0, 0.0)):
        core.on_message(AUTOPILOT, mc.parse(rx, mc.pack(msg, fc))[0])
    status(core)
    text = out.getvalue()
    assert "[t     0.00 s] mode GUIDED\n" in text and "GUIDED  idle: " in text and text.endswith("\033[K")
