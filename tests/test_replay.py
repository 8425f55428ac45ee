"""`formation-bridge replay` on real tlogs parsed by real pymavlink: a `sim` run replayed bit for bit,
damaged copies of it, a log written by pymavlink itself with other traffic, a non-MAVLink file, and
another policy with plots. One 20 s sim run is shared by the whole module."""

import json
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import pytest
from policy_helpers import tiny_policy

from formation_bridge.commands.cli import main
from formation_bridge.companion import codec as mc
from formation_bridge.errors import InputError

DURATION_S = 20.0


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    from formation_bridge.commands.simulate import run_sim

    summary = run_sim(duration_s=DURATION_S, out=str(tmp_path_factory.mktemp("runs")), plots=False, quiet=True)
    return Path(summary["run_dir"])


def replay_json(capsys, *args):
    rc = main(["replay", *map(str, args), "--json"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    return json.loads(out), err


def records(data: bytes):
    """(offset, packet) of each tlog record: 8-byte big-endian µs stamp + one MAVLink 2 packet."""
    offset = 0
    while offset + 10 < len(data):
        frame = data[offset + 8:]
        n = 10 + frame[1] + 2 + (13 if frame[2] & 1 else 0)
        yield offset, frame[:n]
        offset += 8 + n


def own_attitude_records(data: bytes):
    parser = mc.new_mav(255, 0)
    for offset, frame in records(data):
        msgs = mc.parse(parser, frame)
        if msgs and msgs[0].get_type() == "ATTITUDE" and msgs[0].get_srcSystem() == 1:
            yield offset, msgs[0].time_boot_ms / 1000.0


def copy_run(run_dir, dest, data=None, keep=("bridge.json", "summary.json")):
    dest.mkdir()
    for name in keep:
        shutil.copy(run_dir / name, dest / name)
    (dest / "mavlink.tlog").write_bytes((run_dir / "mavlink.tlog").read_bytes() if data is None else data)
    return dest / "mavlink.tlog"


@pytest.mark.slow  # the shared run_dir fixture flies a 20 s `sim` (JSBSim + the bridge)
def test_replay_of_a_sim_log_is_exact(run_dir, capsys):
    rep, err = replay_json(capsys, run_dir / "mavlink.tlog")
    bridge = json.loads((run_dir / "bridge.json").read_text())
    summary = json.loads((run_dir / "summary.json").read_text())
    assert rep["exact"] is True and rep["first_difference"] is None
    assert rep["policy"] == rep["logged_policy"] == summary["policy"] and rep["same_controller"]
    assert rep["config_from"] == "bridge.json"
    # the rate replay reports is the one the flight achieved (setpoints per autopilot second)
    assert rep["control_rate_hz"] == pytest.approx(summary["control_rate_hz"]) == pytest.approx(20.0, rel=0.01)
    assert rep["control_rate_warning"] is None and "20.00 Hz achieved" in err
    assert (rep["packets"], rep["bad_packets"], rep["skipped_bytes"]) == (bridge["tlog_packets"], 0, 0)
    assert rep["duration_s"] == pytest.approx(DURATION_S, abs=0.06)
    # every setpoint the bridge sent, recomputed with identical payload bytes
    roll = rep["commands"]["roll"]
    assert roll["logged"] == roll["recomputed"] == roll["identical"] == bridge["commands"] > 300
    assert rep["commands"]["airspeed"]["identical"] == rep["commands"]["airspeed"]["logged"] > 0
    assert rep["commands_compared"] == bridge["commands"]
    assert rep["max_roll_diff_deg"] == 0.0 and rep["max_airspeed_diff_mps"] == 0.0
    assert rep["ticks"] == bridge["ticks"]
    assert rep["estimated"]["ticks"] > 0 and rep["estimated"]["range_rms_m"] > 0
    assert "exact: yes" in err


@pytest.mark.slow  # the shared run_dir fixture flies a 20 s `sim` (JSBSim + the bridge)
def test_older_run_directory_replays_from_summary_json(run_dir, tmp_path, capsys):
    log = copy_run(run_dir, tmp_path / "old", keep=("summary.json",))  # a run from before bridge.json "config"
    rep, _ = replay_json(capsys, log)
    assert rep["config_from"] == "summary.json" and rep["exact"] is True


@pytest.mark.slow  # the shared run_dir fixture flies a 20 s `sim` (JSBSim + the bridge)
def test_truncated_log_replays_what_is_there(run_dir, tmp_path, capsys):
    data = (run_dir / "mavlink.tlog").read_bytes()
    cut = int(len(data) * 0.6) + 5  # inside a record
    rep, _ = replay_json(capsys, copy_run(run_dir, tmp_path / "cut", data[:cut]))
    full, _ = replay_json(capsys, run_dir / "mavlink.tlog")
    assert 0 < rep["packets"] < full["packets"] and rep["skipped_bytes"] > 0
    assert rep["duration_s"] == pytest.approx(0.6 * DURATION_S, abs=2.0)
    for kind, c in rep["commands"].items():  # everything read is exact; at most the cut-off tick is missing
        assert c["identical"] == c["matched"] and c["logged_only"] == 0 and c["recomputed_only"] <= 1, kind
    assert rep["max_roll_diff_deg"] == 0.0 and rep["max_airspeed_diff_mps"] == 0.0


@pytest.mark.slow  # the shared run_dir fixture flies a 20 s `sim` (JSBSim + the bridge)
def test_bit_flipped_log_reports_bad_packets_and_stays_exact_until_the_damage(run_dir, tmp_path, capsys):
    data = bytearray((run_dir / "mavlink.tlog").read_bytes())
    attitudes = list(own_attitude_records(bytes(data)))
    offset, t_damage = next((o, t) for o, t in attitudes if t >= 10.0)
    data[offset + 8 + 14] ^= 0x10  # inside the payload of the follower's ATTITUDE at t = 10 s: CRC fails
    data[offset + 3000] ^= 0xFF
    data[len(data) * 3 // 4] ^= 0x01
    rep, _ = replay_json(capsys, copy_run(run_dir, tmp_path / "flipped", bytes(data)))
    full, _ = replay_json(capsys, run_dir / "mavlink.tlog")
    assert rep["bad_packets"] >= 1 and rep["skipped_bytes"] > 0 and rep["packets"] < full["packets"]
    assert rep["commands_compared"] > 0.9 * full["commands_compared"]
    # a lost input changes the estimate from then on; before it, the replay is exact
    assert rep["exact"] is False and rep["first_difference"]["t_s"] >= t_damage - 1e-9


def _unknown_frame(seq: int) -> bytes:
    """A MAVLink 2 packet with a message id no dialect defines (pymavlink yields UNKNOWN_<id>)."""
    from pymavlink import mavutil

    msgid = 41999
    assert msgid not in mavutil.mavlink.mavlink_map
    payload = bytes(range(7))
    header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, seq, 42, 1, msgid & 0xFFFF, msgid >> 16)
    return header + payload + b"\x00\x00"


@pytest.mark.slow  # the shared run_dir fixture flies a 20 s `sim` (JSBSim + the bridge)
def test_log_written_by_pymavlink_with_other_systems_and_unknown_messages(run_dir, tmp_path, capsys):
    """A ground station's log: pymavlink's own tlog writer (setup_logfile) saw the same traffic plus
    another vehicle (7/1, its camera 7/100), a GCS (MAVLink 1) and unknown messages."""
    from pymavlink import mavutil

    bridge_log = (run_dir / "mavlink.tlog").read_bytes()
    other, camera, gcs = mc.new_mav(7, 1), mc.new_mav(7, 100), mc.new_mav(255, 190)
    frames = []
    for i, (_, frame) in enumerate(records(bridge_log)):
        frames.append(frame)
        if i % 10 == 0:
            frames.append(mc.pack(mc.heartbeat_autopilot(mc.MODE_LOITER, True), other))
        if i % 10 == 3:
            frames.append(mc.pack(mc.attitude(0.01 * i, 0.4, 0.0, 1.0), other))
            frames.append(mc.pack(mc.vfr_hud(15.0, 15.0, 1.0, 0.3, 100.0, 0.0), other))
        if i % 50 == 7:
            frames.append(mc.pack(mc.heartbeat_companion(mc.mavlink.MAV_TYPE_CAMERA), camera))
            frames.append(_unknown_frame(i % 256))
        if i % 100 == 9:
            frames.append(mc.heartbeat_companion(mc.mavlink.MAV_TYPE_GCS).pack(gcs, force_mavlink1=True))
    stream = tmp_path / "capture.raw"
    stream.write_bytes(b"".join(frames))
    gcs_dir = tmp_path / "gcs"
    gcs_dir.mkdir()
    shutil.copy(run_dir / "bridge.json", gcs_dir / "bridge.json")
    conn = mavutil.mavlink_connection(str(stream), notimestamps=True)
    conn.setup_logfile(str(gcs_dir / "flight.tlog"))  # what a ground station does with every packet it parses
    while conn.recv_msg() is not None:
        pass
    conn.logfile.close()
    conn.close()

    rep, _ = replay_json(capsys, gcs_dir / "flight.tlog")
    full, _ = replay_json(capsys, run_dir / "mavlink.tlog")
    assert {"7/1", "7/100", "255/190"} <= set(rep["systems"]) and rep["unknown_packets"] > 0
    assert rep["bad_packets"] == 0 and rep["packets"] > full["packets"]
    assert rep["exact"] is True and rep["commands"] == full["commands"]


@pytest.mark.parametrize("content", [b"", b"hello, this is a text file\n" * 200, bytes(range(256)) * 64])
def test_non_mavlink_file_is_refused_with_one_line(tmp_path, capsys, content):
    path = tmp_path / "not.tlog"
    path.write_bytes(content)
    assert main(["replay", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(path) in err and "Traceback" not in err
    assert main(["replay", str(tmp_path / "missing.tlog")]) == 2
    assert "no such file" in capsys.readouterr().err


@pytest.mark.slow  # the shared run_dir fixture flies a 20 s `sim` (JSBSim + the bridge)
def test_another_policy_reports_differences_and_plots(run_dir, tmp_path, capsys):
    policy = tiny_policy(tmp_path / "tiny")
    plots = tmp_path / "plots"
    rep, err = replay_json(capsys, run_dir / "mavlink.tlog", "--policy", policy, "--plots", plots)
    assert rep["policy"] == str(policy) and not rep["same_controller"] and rep["exact"] is False
    assert rep["commands_compared"] > 300 and rep["max_roll_diff_deg"] > 0.1 and rep["max_airspeed_diff_mps"] > 0
    for name in ("replay_commands.png", "replay_errors.png"):
        assert (plots / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    lines = (plots / "replay_ticks.csv").read_text().splitlines()
    assert lines[0].startswith("t_s,logged_roll_deg,recomputed_roll_deg,roll_diff_deg")
    assert len(lines) - 1 == rep["commands"]["roll"]["logged"]
    # open loop: the estimate (and the formation errors it implies) does not depend on the controller
    flown, _ = replay_json(capsys, run_dir / "mavlink.tlog")
    assert rep["estimated"] == flown["estimated"]


@pytest.mark.slow  # the shared run_dir fixture flies a 20 s `sim` (JSBSim + the bridge)
def test_replay_never_imports_torch(run_dir, tmp_path):
    """SPEC: replay runs on numpy and pymavlink alone (a policy, plots and all)."""
    policy = tiny_policy(tmp_path / "tiny")
    code = ("import sys\nfrom formation_bridge.commands.cli import main\n"
            f"rc = main(['replay', {str(run_dir / 'mavlink.tlog')!r}, '--policy', {str(policy)!r}, "
            f"'--plots', {str(tmp_path / 'plots')!r}])\n"
            "print(rc, 'torch' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["0", "False"]


def test_the_law_gains_travel_through_bridge_json_and_another_format_is_refused():
    """bridge.json records its format and the law's gains (round trip through JSON); a record of
    another format (a bridge whose decisions may differ from today's) is refused in one line."""
    from formation_bridge.companion.bridge import CONFIG_FORMAT, make_bridge
    from formation_bridge.companion.replay import config_from_record
    from formation_bridge.control.guidance import GuidanceGains

    core = make_bridge(None, "circle_paper", law_gains=None).core
    record = json.loads(json.dumps(core.config_record()))
    assert record["format"] == CONFIG_FORMAT
    assert record["law_gains"]["airspeed_lead"] == GuidanceGains().airspeed_lead
    assert config_from_record(record, "bridge.json").law_gains == GuidanceGains()
    for old in ("formation_bridge.companion.bridge/1", None):
        record["format"] = old
        with pytest.raises(InputError, match="config.format.*fly the run again") as err:
            config_from_record(record, "bridge.json")
        assert "\n" not in str(err.value)


def _recorded_run(tmp_path, name: str, policy_dir, law_gains=None) -> Path:
    """A run directory holding only bridge.json (what load_setup reads), as make_bridge records it."""
    from formation_bridge.companion.bridge import make_bridge

    core = make_bridge(None if policy_dir is None else str(policy_dir), "circle_paper", law_gains=law_gains).core
    run = tmp_path / name
    run.mkdir()
    (run / "bridge.json").write_text(json.dumps({"config": core.config_record()}))
    return run / "mavlink.tlog"


def test_a_what_if_replay_flies_the_law_gains_the_bridge_would_choose(tmp_path):
    """--policy replays with the gains make_bridge gives that controller: a residual policy its base
    law's; the baseline or a plain policy the recorded ones if the flight's controller was not
    residual (its --law-gains file), else the defaults. The controller that flew: the record's."""
    from formation_bridge.companion.replay import load_setup
    from formation_bridge.control.guidance import GuidanceGains

    # a residual trained on a law with other gains than the code defaults
    residual = tiny_policy(tmp_path / "residual", residual=True, base_gains={"airspeed_lead": 2.0})
    plain = tiny_policy(tmp_path / "plain")
    base_gains = GuidanceGains(airspeed_lead=2.0)
    tuned = GuidanceGains(airspeed_lead=1.7, k_position_per_s=0.3)
    gains_file = tmp_path / "gains.yaml"
    gains_file.write_text("airspeed_lead: 1.7\nk_position_per_s: 0.3\n")

    by_baseline = _recorded_run(tmp_path, "baseline", None, gains_file)
    exact = load_setup(by_baseline)
    assert exact.same_controller and exact.cfg.law_gains == exact.controller.law.gains == tuned
    assert load_setup(by_baseline, "baseline").cfg.law_gains == tuned  # the same controller: as recorded
    what_if = load_setup(by_baseline, str(residual))
    assert not what_if.same_controller and what_if.cfg.law_gains == base_gains
    assert any("base law" in n for n in what_if.notes), what_if.notes
    assert load_setup(by_baseline, str(plain)).cfg.law_gains == tuned  # the guard: the flight's file

    by_residual = _recorded_run(tmp_path, "residual_run", residual)
    assert load_setup(by_residual).cfg.law_gains == base_gains  # exact: unchanged
    law = load_setup(by_residual, "baseline")
    assert law.cfg.law_gains == law.controller.law.gains == GuidanceGains()
    assert any("code defaults" in n for n in law.notes), law.notes
    assert load_setup(by_residual, str(plain)).cfg.law_gains == GuidanceGains()


def test_a_flight_with_the_leaders_airspeed_target_fed_forward_replays_exactly(tmp_path, capsys):
    """speed_steps flown by the law (its leader steps 24 -> 28 m/s at 45 s and broadcasts the target):
    the feed-forward acts (telemetry.csv's airspeed_error_l_mps), and every setpoint replays bit for bit."""
    import csv

    from formation_bridge.commands.simulate import run_sim

    summary = run_sim(scenario="speed_steps", controller="baseline", duration_s=50.0, out=str(tmp_path), plots=False,
                      quiet=True)
    run = Path(summary["run_dir"])
    with open(run / "telemetry.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    used = [float(r["airspeed_error_l_mps"]) for r in rows if r["airspeed_error_l_mps"] and float(r["t_s"]) > 45.2]
    assert used and max(used) > 2.0  # the leader's new target, ahead of its airspeed
    rep, err = replay_json(capsys, run / "mavlink.tlog")
    assert rep["exact"] is True and rep["first_difference"] is None, err
    assert rep["commands"]["airspeed"]["identical"] == rep["commands"]["airspeed"]["logged"] > 0


def test_a_flight_of_the_mpc_with_the_leaders_intent_replays_exactly(tmp_path, capsys):
    """figure8 flown by `--controller mpc` through the bridge: the leader FC's intent arrives (2 Hz),
    no solve falls back, and every setpoint replays bit for bit (the MPC reads no clock)."""
    from formation_bridge.commands.simulate import run_sim

    summary = run_sim(scenario="figure8", controller="mpc", duration_s=20.0, out=str(tmp_path), plots=False,
                      quiet=True)
    run = Path(summary["run_dir"])
    bridge = json.loads((run / "bridge.json").read_text())
    assert bridge["config"]["controller"] == "mpc" and bridge["intents"] >= 35
    assert bridge["mpc"]["solves"] > 0 and bridge["mpc"]["fallbacks"] == 0
    rep, err = replay_json(capsys, run / "mavlink.tlog")
    assert rep["exact"] is True and rep["first_difference"] is None, err
