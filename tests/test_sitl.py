"""A short flight against a real ArduPlane: the SITL binary, through ``sim --follower-endpoint``.

Runs when an ArduPlane SITL binary is found: ``$FORMATION_BRIDGE_ARDUPLANE``, else
``../shared/sitl/arduplane`` beside the repository (with ``plane.parm``, ArduPilot's
``Tools/autotest/models/plane.parm``, next to it); skipped otherwise, so a user without SITL still
passes. Marker ``sitl`` (``-m "not sitl"`` leaves it out). About 2 min 20 s of wall time: SITL
boots and takes off (about a minute from its first connection), then 70 s of ``circle_paper`` in
GUIDED and the hand-back to LOITER.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from formation_bridge.commands.simulate import read_truth, truth_window
from formation_bridge.testing import sitl

ROOT = Path(__file__).resolve().parents[1]
ARDUPLANE = sitl.arduplane_binary()
FLIGHT_S = 70.0

pytestmark = [
    pytest.mark.sitl,
    pytest.mark.skipif(not sitl.usable(ARDUPLANE),
                       reason=f"no ArduPlane SITL binary at {ARDUPLANE} (set FORMATION_BRIDGE_ARDUPLANE)"),
]


def test_a_short_flight_against_arduplane_sitl(tmp_path):
    """Takeoff, GUIDED, 70 s of formation, hand-back: no speed change refused (AIRSPEED_MIN/MAX read
    and flown inside, the bridge stopped before the hand-back), the bridge at its 20 Hz whatever the
    phase of SITL's 40/60 ms ATTITUDE, the plane left in LOITER, exit 0; the elevation held against
    TECS (its height-for-speed trade)."""
    sitl_dir = tmp_path / "sitl"
    sitl_dir.mkdir()
    with sitl.run_sitl(ARDUPLANE, sitl.free_instance(20, 60), sitl_dir) as endpoint:
        proc = subprocess.run([sys.executable, "-m", "formation_bridge", "sim", "--scenario", "circle_paper",
                               "--follower-endpoint", endpoint, "--duration", repr(FLIGHT_S), "--seed", "0", "--json",
                               "--no-plots", "--out", str(tmp_path / "runs")],
                              cwd=ROOT, capture_output=True, text=True, timeout=600,
                              env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads(proc.stdout)
    ext = summary["external"]
    assert ext["start"]["took_off"] and ext["modes"][-2:] == ["GUIDED", "LOITER"], ext
    assert ext["hand_back"]["result"] == "LOITER" and summary["run_failed"] is None
    bridge = summary["bridge"]
    # none refused: inside the limits, and the bridge stopped before the world's LOITER took
    assert bridge["denied"] == 0 and bridge["failed_holds"] == 0, bridge["events"]
    assert bridge["limits"]["airspeed_max_mps"]["source"] == "AIRSPEED_MAX"
    assert summary["control_rate_hz"] == pytest.approx(20.0, rel=0.02)
    assert bridge["control_rate_warning"] is None
    entry = summary["scenarios"][0]
    assert entry["failures"] == 0 and entry["closest_approach_m"] > 10.0
    truth = read_truth(Path(summary["run_dir"]) / "truth.csv")
    tail = truth_window(truth, truth["t_s"][-1] - TAIL_S)
    assert tail["e_xi_deg_rms"] < ELEVATION_RMS_MAX_DEG and tail["forced_share"] > 0.95, tail


TAIL_S = 20.0
ELEVATION_RMS_MAX_DEG = 5.0
"""Elevation error RMS over the flight's last ``TAIL_S``: held, not settled. The formation does not
settle against SITL's plane (docs/arduplane.md, "The formation against SITL": an airspeed limit
cycle of ~2.9 s through TECS, +-1 m of height, 2.5-3 deg RMS of elevation); a speed demand the
plane cannot reach at its altitude target leaves it metres below, ~10 deg at this range."""
