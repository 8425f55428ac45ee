"""Autopilot system identification: the fits, the profile file, the kinematic and JSBSim wiring,
and the flight against our simulated FC over real MAVLink sockets."""

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from formation_bridge.errors import InputError
from formation_bridge.physics.airframe import load_airframe
from formation_bridge.physics.autopilot_profile import (
    FORMAT_VERSION,
    AirspeedResponse,
    AltitudeResponse,
    AutopilotProfile,
    MeasuredOn,
    RollResponse,
    dump_profile,
    load_profile,
    write_profile,
)
from formation_bridge.scenarios import ProgramTable
from formation_bridge.sim import sysid
from formation_bridge.sim.kinematic import FOLLOWER, LEADER, V_, KinematicWorld

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "sysid_autopilot.py"
TRUE = {"roll_delay_s": 0.12, "roll_tau_s": 0.45, "roll_rate_deg_s": 55.0, "v_tau_s": 1.7, "up": 1.3, "down": 0.55,
        "h_tau_s": 4.5, "climb_tau_s": 0.9, "climb_max": 4.5, "sink_max": 2.5}


def synthetic_log(noise: float, seed: int = 0) -> list[sysid.LogRow]:
    """The plan flown by the profile model itself with TRUE's values, on ArduPilot-like 40/60 ms
    samples, measurements with Gaussian noise (rad / m/s / m scaled by ``noise``)."""
    plan = sysid.step_plan(sysid.PlanConfig(22.0))
    rng = np.random.default_rng(seed)
    t = np.cumsum(np.where(np.arange(6000) % 2 == 0, 0.04, 0.06))
    t = t[t < plan[-1].start_s]
    rows, phi, v, h, climb = [], 0.0, 22.0, 100.0, 0.0
    for i, ti in enumerate(t):
        ph = sysid.phase_at(plan, ti)
        rc, vc, hc = math.radians(ph.roll_deg), ph.airspeed_mps, 100.0 + ph.altitude_offset_m
        late = int(np.searchsorted(t, ti - TRUE["roll_delay_s"] + 1e-9, side="right")) - 1  # the dead time
        rc_now = math.radians(sysid.phase_at(plan, t[max(late, 0)]).roll_deg)
        rows.append(sysid.LogRow(ti, ph.name, rc, phi + noise * 0.01 * rng.normal(), vc, v + noise * 0.1 * rng.normal(),
                                 hc, h + noise * 0.1 * rng.normal(), climb, True))
        if i + 1 == len(t):
            break
        dt = t[i + 1] - ti
        rate = math.radians(TRUE["roll_rate_deg_s"]) * dt
        phi += max(-rate, min(rate, (rc_now - phi) * -math.expm1(-dt / TRUE["roll_tau_s"])))
        v += max(-TRUE["down"] * dt, min(TRUE["up"] * dt, (vc - v) * -math.expm1(-dt / TRUE["v_tau_s"])))
        demand = max(-TRUE["sink_max"], min(TRUE["climb_max"], (hc - h) / TRUE["h_tau_s"]))
        d_climb = (demand - climb) * -math.expm1(-dt / TRUE["climb_tau_s"])
        h += (climb + 0.5 * d_climb) * dt
        climb += d_climb
    return rows


@pytest.mark.parametrize("noise", [0.0, 1.0])
def test_fits_recover_known_parameters(noise):
    rows = synthetic_log(noise)
    roll, air, alt = sysid.fit_roll(rows), sysid.fit_airspeed(rows), sysid.fit_altitude(rows)
    tol = 0.03 if noise == 0 else 0.06  # the search stops within ~2 % in the altitude channel's long valley
    assert roll.delay_s == pytest.approx(TRUE["roll_delay_s"], abs=0.03)  # to within the 40/60 ms sampling
    for got, want in ((roll.tau_s, TRUE["roll_tau_s"]), (roll.rate_max_deg_s, TRUE["roll_rate_deg_s"]),
                      (air.tau_s, TRUE["v_tau_s"]), (air.accel_up_mps2, TRUE["up"]),
                      (air.accel_down_mps2, TRUE["down"]), (alt.tau_s, TRUE["h_tau_s"]),
                      (alt.climb_tau_s, TRUE["climb_tau_s"]), (alt.climb_rate_max_mps, TRUE["climb_max"]),
                      (alt.sink_rate_max_mps, TRUE["sink_max"])):
        assert got == pytest.approx(want, rel=tol)
    # residuals: zero without noise, the noise's RMS with it
    assert roll.residual_rms_deg == pytest.approx(noise * math.degrees(0.01), abs=0.02)
    assert air.residual_rms_mps == pytest.approx(noise * 0.1, abs=0.01)
    assert alt.residual_rms_m == pytest.approx(noise * 0.1, abs=0.01)


def test_overshoot_of_a_hand_built_response():
    t = np.arange(0.0, 12.0, 0.05)
    cmd = np.where(t < 6.0, math.radians(20.0), math.radians(-20.0))
    cmd[:20] = 0.0  # 0 -> 20 at t = 1 s, 20 -> -20 at t = 6 s
    roll = cmd.copy()
    roll[(t > 2) & (t < 2.5)] = math.radians(22.0)  # 2 deg past a 20 deg step: 10 %
    roll[(t > 7) & (t < 7.5)] = math.radians(-26.0)  # 6 deg past a 40 deg step: 15 %
    assert sysid.roll_overshoot_pct(t, cmd, roll) == pytest.approx(12.5)
    assert sysid.roll_overshoot_pct(t, cmd, np.where(t > 1.0, 0.5 * cmd, 0.0)) == 0.0  # never reaches it


def test_a_phase_missing_from_the_log_is_named():
    rows = [r for r in synthetic_log(0.0) if r.phase != "altitude"]
    with pytest.raises(ValueError, match="altitude phase"):
        sysid.fit_altitude(rows)


def profile(**changes) -> AutopilotProfile:
    base = AutopilotProfile(FORMAT_VERSION, "test", MeasuredOn("tcp:127.0.0.1:5760", "ArduPlane 4.7.0", "2026-01-01",
                                                               {"AIRSPEED_MAX": 30.0}),
                            RollResponse(0.1, 0.5, 60.0, 3.0, 0.5), AirspeedResponse(2.0, 1.2, 0.5, 0.2),
                            AltitudeResponse(4.0, 1.0, 5.0, 3.0, 0.3))
    return dataclasses.replace(base, **changes)


def test_profile_round_trips(tmp_path):
    p = profile()
    write_profile(p, tmp_path / "p.yaml", header="a header")
    assert load_profile(tmp_path / "p.yaml") == p
    assert dump_profile(p).count("format_version: 1") == 1


def _write(tmp_path, text: str) -> Path:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("edit, key, words", [
    (lambda t: t.replace("tau_s: 0.5\n", "tau_s: -0.5\n", 1), "roll.tau_s", "must be in"),
    (lambda t: t.replace("delay_s: 0.1\n", "delay_s: 5\n", 1), "roll.delay_s", "must be in"),
    (lambda t: t.replace("accel_down_mps2: 0.5", "accel_down_mps2: .nan"), "airspeed.accel_down_mps2", "finite"),
    (lambda t: t.replace("roll:\n", "roll:\n  lag_s: 0.1\n"), "roll.lag_s", "unknown key"),
    (lambda t: t.replace("format_version: 1", "format_version: 0"), "format_version", "sysid_autopilot.py"),
    (lambda t: t.replace("  climb_tau_s: 1.0\n", ""), "altitude.climb_tau_s", "missing"),
    (lambda t: t.replace("sink_rate_max_mps: 3.0", "sink_rate_max_mps: fast"), "altitude.sink_rate_max_mps",
     "number"),
])
def test_loader_rejects_bad_files_naming_the_key(tmp_path, edit, key, words):
    text = edit(dump_profile(profile()))
    with pytest.raises(InputError) as err:
        load_profile(_write(tmp_path, text))
    assert err.value.key == key and words in str(err.value) and "\n" not in str(err.value)


def test_unknown_profile_name_lists_the_shipped_ones():
    with pytest.raises(InputError, match="arduplane_sitl_plane"):
        load_profile("no_such_autopilot")


@pytest.mark.parametrize("name", ["arduplane_sitl_plane", "formation_bridge_fc"])
def test_shipped_profiles_load(name):
    p = load_profile(name)
    assert p.name == name and p.measured_on.autopilot
    assert p.response().altitude_gain_per_s == pytest.approx(1.0 / p.altitude.tau_s)


def _bad_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, timeout=60,
                          cwd=ROOT)


@pytest.mark.parametrize("args, words", [
    (("--connect", "bogus", "--out", "x.yaml"), "--connect bogus"),
    (("--connect", "udpout:127.0.0.1:9", "--out", "x.json"), "--out x.json"),
    (("--connect", "udpout:127.0.0.1:9", "--out", "x.yaml", "--airspeed-step", "nan"), "--airspeed-step"),
    (("--from-log", "/nonexistent.csv", "--out", "x.yaml"), "--from-log /nonexistent.csv"),
])
def test_cli_bad_input_is_one_line_and_exit_2(args, words, tmp_path):
    out = _bad_cli(*args)
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0] and "Traceback" not in out.stderr


def test_kinematic_follower_roll_is_delayed_by_the_profile():
    airframe = load_airframe()
    world = KinematicWorld(airframe, 1, 0.05, follower_profile=profile(roll=RollResponse(0.1, 0.2, 500.0, 0.0, 0.0)))
    x = np.zeros((7, 2, 1))
    x[V_], x[2] = 24.0, -300.0
    world.set_state(np.array([True]), x, np.zeros((3, 1)))
    world.program = ProgramTable([[(100.0, 24.0, 0.0, 0.0)]], 4)
    rolls = []
    for _ in range(4):
        world.step(np.full(1, 0.3), np.full(1, 24.0))
        rolls.append(float(world.x[6, FOLLOWER, 0]))
    assert rolls[0] == rolls[1] == 0.0 and rolls[2] > 0.0  # 0.1 s = two steps of dead time


def test_kinematic_follower_flies_the_profile_leader_the_airframe():
    airframe = load_airframe()
    p = profile(airspeed=AirspeedResponse(0.05, 2.0, 0.5, 0.0))
    world = KinematicWorld(airframe, 1, 0.05, follower_profile=p)
    x = np.zeros((7, 2, 1))
    x[V_] = 30.0
    x[2] = -300.0
    world.set_state(np.array([True]), x, np.zeros((3, 1)))
    world.program = ProgramTable([[(100.0, 20.0, 0.0, 0.0)]], 4)  # the leader slows to 20 m/s as well
    for _ in range(20):  # 1 s
        world.step(np.zeros(1), np.full(1, 20.0))
    assert 30.0 - world.x[V_, FOLLOWER, 0] == pytest.approx(0.5, rel=1e-9)  # the profile's deceleration limit
    assert 30.0 - world.x[V_, LEADER, 0] == pytest.approx(airframe.response.decel_mps2, rel=0.02)


@pytest.mark.slow
def test_jsbsim_twin_answers_a_slow_profile_slowly():
    from formation_bridge.sim.jsbsim_world import JSBSimWorld

    airframe = load_airframe()
    slow = profile(roll=RollResponse(0.0, 1.5, 200.0, 0.0, 0.0))
    roll_after = {}
    for label, prof in (("own", None), ("slow", slow)):
        world = JSBSimWorld(airframe, 1, 0.05, follower_profile=prof)
        x = np.zeros((7, 2, 1))
        x[V_], x[2], x[1, FOLLOWER] = 24.0, -300.0, 50.0
        world.set_state(np.array([True]), x, np.zeros((3, 1)))
        world.program = ProgramTable([[(100.0, 24.0, 0.0, 0.0)]], 4)
        for _ in range(20):  # 1 s of a 30 deg roll step
            world.step(np.full(1, math.radians(30.0)), np.full(1, 24.0))
        roll_after[label] = math.degrees(world.x[6, FOLLOWER, 0])
    assert roll_after["own"] > 27.0  # our loop: tau ~0.14 s
    # 1.5 s in all, of which ~0.14 s ours: the reference has reached 1 - exp(-1 / 1.36) = 52 % of the step
    assert 11.0 < roll_after["slow"] < 19.0, roll_after


@pytest.mark.slow
def test_sysid_flight_against_our_fc_over_mavlink_sockets():
    """The flight and the fit against fc_sim as its own process (lockstep driven by the tool's
    TIMESYNC answers): the roll fit lands on our FC's calibrated response, the altitude on its
    climb limit, and the autopilot is handed back in LOITER."""
    import json

    from formation_bridge.commands import sysid_flight as sf
    from formation_bridge.companion import codec as mc

    proc = subprocess.Popen([sys.executable, "-m", "formation_bridge.sim.flight_controller", "--scenario",
                             "circle_paper", "--duration", "300", "--seed", "1"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        port = json.loads(proc.stdout.readline())["ports"]["follower"]
        link = sf.connect(sf.FlightOptions(url=f"udpout:127.0.0.1:{port}"), lambda _: None)
        try:
            sf.request_streams(link, 20.0)
            plan = sysid.step_plan(sysid.PlanConfig(22.0, 4.0, 20.0, roll_hold_s=3.0, settle_s=4.0,
                                                    airspeed_hold_s=12.0, altitude_hold_s=18.0))
            rows = sf.fly_plan(link, plan, link.tm.altitude_m)
            assert sf.hand_back(link) == "handed back in LOITER" and link.tm.mode == mc.MODE_LOITER
        finally:
            link.close()
    finally:
        proc.terminate()
        proc.communicate(timeout=10)
    ticks = np.diff([r.t_s for r in rows])
    assert np.allclose(ticks, 0.05, atol=1e-6)  # one tick per 20 Hz step of the FC's clock, none skipped
    roll, alt = sysid.fit_roll(rows), sysid.fit_altitude(rows)
    own = load_airframe().response
    # our loop's roll: tau 0.136 s fitted without a dead time (docs/calibration.md); with one, the
    # two share it (0.05 + 0.09 s on the full plan, 0.13 + 0.08 s on this shortened one)
    assert 0.7 * own.roll_tau_s < roll.tau_s + roll.delay_s < 1.6 * own.roll_tau_s, roll
    assert roll.residual_rms_deg < 1.5
    assert 2.5 < alt.climb_rate_max_mps <= load_airframe().envelope.climb_rate_max_mps + 0.2, alt


@pytest.mark.slow
@pytest.mark.parametrize("name", ["arduplane_sitl_plane", "formation_bridge_fc"])
def test_shipped_profiles_refit_from_their_logs(name, tmp_path):
    """Each shipped profile is what the fit makes of the tick log shipped beside it."""
    folder = ROOT / "configs" / "autopilots"
    out = subprocess.run([sys.executable, str(SCRIPT), "--from-log", str(folder / f"{name}.csv"), "--out",
                          str(tmp_path / f"{name}.yaml")], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    refit, shipped = load_profile(tmp_path / f"{name}.yaml"), load_profile(name)
    assert (refit.roll, refit.airspeed, refit.altitude) == (shipped.roll, shipped.airspeed, shipped.altitude)
    assert refit.measured_on.parameters == shipped.measured_on.parameters
