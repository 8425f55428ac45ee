"""MAVLink 2 signing: key files, accept/reject rules, the pymavlink lock-out weakness, both processes."""

import json
import os
import select
import signal
import socket
import subprocess
import sys
import time

import pytest

from formation_bridge.companion import codec as mc
from formation_bridge.companion import signing
from formation_bridge.companion.signing import SigningKey, load_key
from formation_bridge.errors import InputError

os.environ.setdefault("MAVLINK20", "1")

SECRET = bytes(range(1, 33))
KEY = SigningKey(SECRET)
OTHER = SigningKey(bytes(range(101, 133)))
FUTURE = 10**11  # ~11.6 days ahead, in 10 µs units


def write(path, data, mode=0o600):
    path.write_bytes(data)
    path.chmod(mode)
    return path


# -- the key file ----------------------------------------------------------------------------------------


def test_key_file_raw_or_hex(tmp_path):
    assert load_key(write(tmp_path / "raw", SECRET)).secret == SECRET
    assert load_key(write(tmp_path / "hex", SECRET.hex().encode() + b"\n")).secret == SECRET
    assert load_key(write(tmp_path / "HEX", b"  " + SECRET.hex().upper().encode() + b"\r\n")).secret == SECRET
    assert load_key(write(tmp_path / "strict", SECRET, mode=0o400)).secret == SECRET


@pytest.mark.parametrize("mode", [0o644, 0o640, 0o604, 0o660, 0o601, 0o620])
def test_key_file_open_to_group_or_others_is_refused(tmp_path, mode):
    path = write(tmp_path / "key", SECRET.hex().encode(), mode)
    with pytest.raises(InputError) as err:
        load_key(path)
    assert f"{mode:04o}" in str(err.value) and "chmod 600" in str(err.value) and str(path) in str(err.value)


@pytest.mark.parametrize("data", [SECRET[:31], SECRET + b"\n" + b"x", b"zz" * 32, SECRET.hex()[:-2].encode(),
                                  bytes(32), b"00" * 32, b""])
def test_key_file_contents_are_checked_and_never_echoed(tmp_path, data):
    path = write(tmp_path / "key", data)
    with pytest.raises(InputError) as err:
        load_key(path)
    text = str(err.value)
    assert str(path) in text and len(text.splitlines()) == 1
    if len(data) > 4:
        assert data.decode(errors="replace") not in text and data.hex() not in text


def test_key_file_must_exist_and_be_a_file(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        load_key(tmp_path / "missing")
    os.chmod(tmp_path, 0o700)
    with pytest.raises(InputError, match="not a regular file"):
        load_key(tmp_path)


def test_key_never_shows_in_repr():
    assert SECRET.hex() not in repr(KEY) and str(SECRET) not in str(KEY)


# -- accept / reject, and the check order --------------------------------------------------------------


def signer(key, sysid=1, compid=191, link_id=0, timestamp=None):
    mav = mc.new_mav(sysid, compid)
    signing.enable(mav, key, link_id, initial_timestamp=timestamp)
    return mav


def receiver(key=KEY):
    mav = mc.new_mav(1, 1)
    signing.enable(mav, key)
    return mav


def got(rx, frame):
    return [m.get_type() for m in rx.parse_buffer(frame) or []]


CMD = mc.change_speed(1, 25.0)


def test_right_key_accepted_unsigned_and_wrong_key_rejected():
    rx, tx = receiver(), signer(KEY)
    assert got(rx, mc.pack(CMD, tx)) == ["COMMAND_INT"]
    assert got(rx, mc.pack(CMD, mc.new_mav(1, 191))) == ["BAD_DATA"]  # unsigned
    assert got(rx, mc.pack(CMD, signer(OTHER))) == ["BAD_DATA"]  # wrong key
    frame = bytearray(mc.pack(CMD, tx))
    frame[-1] ^= 1  # tampered signature
    assert got(rx, bytes(frame)) == ["BAD_DATA"]
    assert got(rx, mc.pack(CMD, tx)) == ["COMMAND_INT"]
    assert signing.stats(rx) == {"signed_seen": 4, "good": 2, "bad": 2, "unsigned_accepted": 0, "rejected": 3}


def test_replayed_frame_rejected_and_radio_status_accepted_unsigned():
    rx, tx = receiver(), signer(KEY)
    frame = mc.pack(CMD, tx)
    assert got(rx, frame) == ["COMMAND_INT"]
    assert got(rx, frame) == ["BAD_DATA"]  # same timestamp again: a replay
    radio = mc.mavlink.MAVLink_radio_status_message(200, 190, 80, 10, 5, 0, 0)
    assert got(rx, mc.pack(radio, mc.new_mav(3, 68))) == ["RADIO_STATUS"]  # as ArduPilot's accept_list
    assert got(rx, mc.pack(mc.heartbeat_companion(), mc.new_mav(1, 191))) == ["BAD_DATA"]


def test_forged_future_timestamp_does_not_lock_out_the_signed_stream():
    """A forger (no key) sends one frame on the real stream's ids with a far-future timestamp."""
    rx, tx = receiver(), signer(KEY)
    forger = signer(OTHER, timestamp=signing.timestamp_now() + FUTURE)
    assert got(rx, mc.pack(CMD, tx)) == ["COMMAND_INT"]
    assert got(rx, mc.pack(CMD, forger)) == ["BAD_DATA"]
    for _ in range(5):  # the genuine stream carries on
        assert got(rx, mc.pack(CMD, tx)) == ["COMMAND_INT"]
    # a forged frame that opens a "new" stream leaves no trace either
    assert got(rx, mc.pack(CMD, signer(OTHER, compid=100, timestamp=signing.timestamp_now() + FUTURE))) == ["BAD_DATA"]
    assert got(rx, mc.pack(CMD, signer(KEY, compid=100))) == ["COMMAND_INT"]
    assert all(ts < signing.timestamp_now() + FUTURE // 2 for ts in rx.signing.stream_timestamps.values())


def test_pymavlink_own_check_is_locked_out_by_the_same_forgery():
    """Why signing.check_signature exists: the generated check stores the timestamp before verifying."""
    rx, tx = receiver(), signer(KEY)
    del rx.check_signature  # back to pymavlink's MAVLink.check_signature
    forger = signer(OTHER, timestamp=signing.timestamp_now() + FUTURE)
    assert got(rx, mc.pack(CMD, tx)) == ["COMMAND_INT"]
    assert got(rx, mc.pack(CMD, forger)) == ["BAD_DATA"]
    if got(rx, mc.pack(CMD, tx)) == ["COMMAND_INT"]:
        pytest.skip("this pymavlink verifies before storing the timestamp: the defence is no longer needed")
    assert got(rx, mc.pack(CMD, tx)) == ["BAD_DATA"]  # locked out


def test_outgoing_timestamp_follows_the_newest_genuine_one():
    rx = receiver()
    ahead = signer(KEY, timestamp=signing.timestamp_now() + 5 * 100_000)  # a peer 5 s ahead
    before = rx.signing.timestamp
    got(rx, mc.pack(CMD, ahead))
    assert rx.signing.timestamp >= before + 4 * 100_000
    stale = signer(KEY, compid=50, timestamp=signing.timestamp_now() - 120 * 100_000)  # a new stream 2 min old
    assert got(rx, mc.pack(CMD, stale)) == ["BAD_DATA"]


# -- the simulated FC process ---------------------------------------------------------------------------


def start_fc(tmp_path, *extra):
    proc = subprocess.Popen([sys.executable, "-m", "formation_bridge.sim.flight_controller", "--scenario",
                             "circle_paper",
                             "--duration", "120", *extra], stdout=subprocess.PIPE,
                            stderr=open(tmp_path / "fc.err", "w"), text=True)
    ready = json.loads(proc.stdout.readline())
    assert ready["event"] == "ready", ready
    return proc, ready["ports"]


def fc_done(proc, timeout_s=30):
    proc.send_signal(signal.SIGINT)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        r, _, _ = select.select([proc.stdout], [], [], deadline - time.monotonic())
        if not r:
            break
        line = proc.stdout.readline()
        if not line:
            break
        msg = json.loads(line)
        if msg["event"] == "done":
            return msg
    raise AssertionError("no done line from the simulated FC")


def test_simulated_fc_acts_only_on_frames_signed_with_its_key(tmp_path):
    key_file = write(tmp_path / "key", SECRET.hex().encode())
    proc, ports = start_fc(tmp_path, "--signing-key", str(key_file), "--lockstep-timeout", "0.02")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.connect(("127.0.0.1", ports["follower"]))
    rx = receiver()  # reads the FC's (signed) replies
    good = signer(KEY)
    try:
        sock.send(mc.pack(mc.heartbeat_companion(), good))

        def acks_after(frame, wait_s=0.6):
            sock.send(frame)
            out, deadline = [], time.monotonic() + wait_s
            while (left := deadline - time.monotonic()) > 0:
                if select.select([sock], [], [], left)[0]:
                    out += [m for m in mc.parse(rx, sock.recv(65535)) if m.get_type() == "COMMAND_ACK"]
            return [a.result for a in out if a.command == mc.mavlink.MAV_CMD_GUIDED_CHANGE_SPEED]

        forger = signer(OTHER, timestamp=signing.timestamp_now() + FUTURE)
        assert acks_after(mc.pack(CMD, mc.new_mav(1, 191))) == []  # unsigned: dropped
        assert acks_after(mc.pack(CMD, signer(OTHER))) == []  # wrong key: dropped
        assert acks_after(mc.pack(CMD, forger)) == []  # forged, far-future timestamp: dropped ...
        assert acks_after(mc.pack(CMD, good)) == [mc.RESULT_ACCEPTED]  # ... and the real stream still works
        for tx in (mc.new_mav(1, 191), signer(OTHER), forger):  # setpoints too
            sock.send(mc.pack(mc.set_attitude_target_roll(0.0, 1, 0.3), tx))
        sock.send(mc.pack(mc.set_attitude_target_roll(0.0, 1, 0.3), good))
        time.sleep(0.3)
        done = fc_done(proc)
    finally:
        sock.close()
        if proc.poll() is None:
            proc.kill()
        proc.wait(10)
    assert done["fc"]["set_attitude_target"] == 1
    assert done["signing"]["follower"]["rejected"] == 6 and done["signing"]["follower"]["good"] >= 3


def test_fly_with_the_wrong_key_gets_nothing_through_and_says_why(tmp_path):
    fc_key = write(tmp_path / "fc.key", SECRET)
    fly_key = write(tmp_path / "fly.key", OTHER.secret.hex().encode())
    proc, ports = start_fc(tmp_path, "--signing-key", str(fc_key), "--lockstep-timeout", "0.05")
    try:
        fly = subprocess.run([sys.executable, "-m", "formation_bridge", "fly",
                              "--connect", f"udpout:127.0.0.1:{ports['follower']}",
                              "--sensor", f"udpout:127.0.0.1:{ports['sensor']}",
                              "--leader", f"udpout:127.0.0.1:{ports['leader']}", "--signing-key", str(fly_key),
                              "--idle-timeout", "1.5", "--log", str(tmp_path / "run")],
                             capture_output=True, text=True, timeout=60)
        done = fc_done(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(10)
    assert fly.returncode == 1, fly.stderr
    assert "signature" in fly.stderr.strip().splitlines()[-1]
    assert done["fc"]["set_attitude_target"] == 0 and done["signing"]["follower"]["rejected"] > 0
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["bridge"]["links"]["autopilot"]["bad"] > 0 and summary["bridge"]["ticks"] == 0


@pytest.mark.slow
def test_sim_signing_key_reaches_both_processes(tmp_path):
    key_file = write(tmp_path / "key", SECRET.hex().encode())
    proc = subprocess.run([sys.executable, "-m", "formation_bridge", "sim", "--duration", "10",
                           "--signing-key", str(key_file), "--out", str(tmp_path), "--no-plots", "--json"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    fc = summary["signing"]["fc"]
    assert fc["follower"]["good"] > 200 and all(v["rejected"] == 0 for v in fc.values())
    bridge = summary["signing"]["bridge"]
    assert bridge["autopilot"]["good"] > 200 and all(v["rejected"] == 0 for v in bridge.values())
    assert summary["lockstep_timeouts"] == 0 and summary["bridge"]["commands"] > 150
    assert SECRET.hex() not in proc.stdout + proc.stderr


def test_sim_refuses_an_open_key_file(tmp_path):
    key_file = write(tmp_path / "key", SECRET.hex().encode(), mode=0o644)
    proc = subprocess.run([sys.executable, "-m", "formation_bridge", "sim", "--duration", "1",
                           "--signing-key", str(key_file), "--out", str(tmp_path / "runs")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "chmod 600" in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not (tmp_path / "runs").exists()
