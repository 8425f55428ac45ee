"""`formation-bridge sim` end to end: two processes over loopback UDP, tlog read back with pymavlink."""

import json
import os
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")


@pytest.mark.slow
def test_sim_60s_settles_and_logs_the_expected_traffic(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "formation_bridge", "sim", "--duration", "60", "--seed", "0",
                           "--out", str(tmp_path), "--json"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    run_dir = Path(summary["run_dir"])
    # written as <name>.partial, renamed when complete: only the final name is left
    assert [p.name for p in tmp_path.iterdir()] == [run_dir.name] and not run_dir.name.endswith(".partial")
    for name in ("mavlink.tlog", "telemetry.csv", "summary.json", "trajectory.png", "commands.png", "errors.png"):
        assert (run_dir / name).is_file(), name
    assert summary["sim_speedup"] > 0  # (its figure is a benchmark's: BENCHMARKS.md, not a test's)
    # a lockstep timeout (the bridge late on a loaded 2-core machine) costs one setpoint: allow 1 %
    assert summary["lockstep_timeouts"] <= 12
    entry = summary["scenarios"][0]
    assert entry["scenario"] == "circle_paper" and entry["success_rate"] == 1.0
    assert entry["settling_time_s"] is not None and entry["settling_time_s"] < 60

    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(run_dir / "mavlink.tlog"))
    seen = Counter()
    rolls, last_att = [], None
    while (m := conn.recv_msg()) is not None:
        key = (m.get_type(), m.get_srcSystem(), m.get_srcComponent())
        seen[key] += 1
        if key[0] == "SET_ATTITUDE_TARGET":
            assert m.type_mask == 198 and m.target_system == 1
            rolls.append(m)
        if key == ("ATTITUDE", 1, 1):
            last_att = m
    assert seen[("HEARTBEAT", 1, 1)] >= 59 and seen[("HEARTBEAT", 2, 1)] >= 59
    assert seen[("ATTITUDE", 1, 1)] >= 1150 and seen[("ATTITUDE", 2, 1)] >= 1150
    assert seen[("LANDING_TARGET", 1, 100)] >= 1150
    assert seen[("SET_ATTITUDE_TARGET", 1, 191)] > 1000
    assert seen[("COMMAND_INT", 1, 191)] > 10 and seen[("COMMAND_ACK", 1, 1)] > 10
    assert seen[("TIMESYNC", 1, 191)] >= 1150
    assert not any(k[0] in ("GLOBAL_POSITION_INT", "GPS_RAW_INT") for k in seen)  # GPS-denied
    assert last_att.time_boot_ms == 60000  # sim time
    # settled: the truth columns joined into telemetry.csv end inside the band
    import csv

    rows = list(csv.DictReader(open(run_dir / "telemetry.csv")))
    tail = rows[-200:]
    assert all(abs(float(r["truth_e_r_m"])) < 2.0 and abs(float(r["truth_e_eta_deg"])) < 3.0 for r in tail)


def test_sim_bad_input_exits_2(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "formation_bridge", "sim", "--scenario", "no_such_scenario",
                           "--out", str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "no_such_scenario" in proc.stderr and "Traceback" not in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "formation_bridge", "sim", "--policy", str(tmp_path / "nope"),
                           "--out", str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert "nope" in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    # an --out that cannot hold a run directory (it is a file) is bad input too
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    proc = subprocess.run([sys.executable, "-m", "formation_bridge", "sim", "--duration", "1",
                           "--out", str(blocker / "runs")], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "a_file" in proc.stderr and "Traceback" not in proc.stderr


def test_run_dir_names_skip_a_taken_final_name(tmp_path):
    from formation_bridge.commands.simulate import PARTIAL, make_run_dir

    first = make_run_dir(tmp_path, "x", PARTIAL)
    first.rename(first.with_name(first.name[:-len(PARTIAL)]))  # a finished run holds the name
    second = make_run_dir(tmp_path, "x", PARTIAL)
    assert second.name.endswith(PARTIAL)
    assert not second.with_name(second.name[:-len(PARTIAL)]).exists()
