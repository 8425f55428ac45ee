"""The JSBSim 6-DOF twin: model loading, shared frame, command safety, determinism, envelope."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formation_bridge import paths
from formation_bridge.errors import InputError
from formation_bridge.sim.aircraft_check import (
    OPEN_ENVELOPE,
    check_aircraft,
    fit_circle,
    roll_step,
    steady_turn,
    step_metrics,
)
from formation_bridge.sim.autopilot import Setpoints, load_gains
from formation_bridge.sim.jsbsim_aircraft import (
    THROTTLE_CMD_NORM,
    EndLimits,
    InitialState,
    JSBSimAircraft,
    NedOrigin,
    SurfaceCmds,
    ecef_to_geodetic,
    geodetic_to_ecef,
    resolve_model,
)
from formation_bridge.sim.twin import PilotedAircraft, TwinSim


def _level(n: float = 0.0, e: float = 0.0, alt: float = 300.0, v: float = 22.0, psi: float = 0.0) -> InitialState:
    return InitialState((n, e, -alt), v, psi, 0.0, 0.0, 0.14)


def test_airframe_loads_from_project_folder():
    spec = resolve_model("aerosonde")
    assert spec.model_dir == (paths.aircraft_dir() / "aerosonde").resolve()
    assert resolve_model(None) == spec
    ac = JSBSimAircraft("aerosonde")
    s = ac.reset(_level())
    assert ac.mass_kg() == pytest.approx(13.5, rel=1e-6)
    assert ac.wing_area_m2() == pytest.approx(0.55, rel=1e-6)
    assert s.airspeed_mps == pytest.approx(22.0, abs=1e-9)
    assert s.altitude_m == pytest.approx(300.0, abs=0.01)
    assert not s.ended


def test_model_from_any_directory_and_bad_input(tmp_path):
    spec = resolve_model(paths.aircraft_dir() / "aerosonde")
    assert spec.name == "aerosonde"
    with pytest.raises(InputError, match="no such aircraft"):
        resolve_model("no-such-plane")
    with pytest.raises(InputError, match="not a JSBSim model directory"):
        resolve_model(tmp_path)
    (tmp_path / f"{tmp_path.name}.xml").write_text("<fdm_config>broken")
    with pytest.raises(InputError):
        JSBSimAircraft(tmp_path).reset(_level())
    with pytest.raises(InputError):
        check_aircraft(tmp_path / "nope")


def test_geodesy_round_trip():
    for lat, lon, h in [(0.3, -2.0, 0.0), (-1.2, 0.5, 1234.5), (0.82, 0.14, 300.0)]:
        lat2, lon2, h2 = ecef_to_geodetic(geodetic_to_ecef(lat, lon, h))
        assert abs(lat2 - lat) < 1e-12 and abs(lon2 - lon) < 1e-12 and abs(h2 - h) < 1e-6


@pytest.mark.parametrize("origin", [NedOrigin(), NedOrigin(-33.9, 151.2, 50.0)])
def test_known_ned_offsets_read_back_in_the_shared_frame(origin):
    leader = JSBSimAircraft(dt_s=1 / 120, origin=origin)
    follower = JSBSimAircraft(dt_s=1 / 120, origin=origin)
    p_l = np.array([120.0, -40.0, -300.0])
    offset = np.array([-21.213, -21.213, 5.0])  # 30 m behind-left and 5 m below
    s_l = leader.reset(InitialState(tuple(p_l), 20.0, 0.3))
    s_f = follower.reset(InitialState(tuple(p_l + offset), 20.0, 0.3))
    assert np.max(np.abs(s_l.position_ned_m - p_l)) < 0.01
    assert np.max(np.abs(s_f.position_ned_m - s_l.position_ned_m - offset)) < 0.01
    far = np.array([3000.0, 4000.0, -150.0])
    s_far = follower.reset(InitialState(tuple(far), 20.0))
    assert np.max(np.abs(s_far.position_ned_m - far)) < 0.01
    # velocity: heading 0.3 rad at 20 m/s, level -> air velocity along the heading
    v = s_l.air_velocity_ned_mps
    assert math.hypot(v[0], v[1]) == pytest.approx(20.0, abs=1e-6)
    assert math.atan2(v[1], v[0]) == pytest.approx(0.3, abs=1e-4)  # local vs shared north: ~1e-5 rad


def test_nan_command_is_rejected_and_ends_the_episode():
    ac = JSBSimAircraft()
    ac.reset(_level())
    assert ac.step(SurfaceCmds(0.0, -0.35, 0.0, 0.2), 10)
    assert not ac.step(SurfaceCmds(0.0, -0.35, 0.0, math.nan))
    assert ac.ended and ac.end_reason == "nan_command"
    assert ac.get(THROTTLE_CMD_NORM) == pytest.approx(0.2)  # the NaN was never written
    s = ac.state()
    assert s.ended and np.all(np.isfinite(s.position_ned_m)) and math.isfinite(s.airspeed_mps)
    assert not ac.step(SurfaceCmds(0.0, 0.0, 0.0, 0.5))  # stays ended
    ac.reset(_level())
    assert not ac.ended
    assert not ac.step(SurfaceCmds(math.inf, 0.0, 0.0, 0.2))
    assert ac.end_reason == "nan_command"


def test_commands_are_clipped():
    ac = JSBSimAircraft()
    ac.reset(_level())
    ac.step(SurfaceCmds(5.0, -7.0, 3.0, 1e9), 30)
    assert ac.get("fcs/throttle-cmd-norm") == 1.0
    assert ac.get("fcs/aileron-cmd-norm") == 1.0
    assert ac.get("fcs/elevator-cmd-norm") == -1.0
    assert not ac.ended and math.isfinite(ac.state().airspeed_mps)


def test_ground_contact_ends_the_episode():
    ac = JSBSimAircraft()
    ac.reset(InitialState((0.0, 0.0, -5.0), 20.0, 0.0, -0.2))
    for _ in range(600):
        if not ac.step(SurfaceCmds(0.0, 0.5, 0.0, 0.0)):
            break
    assert ac.end_reason == "ground"
    assert ac.state().altitude_m < 1.0


def test_stall_ends_the_episode():
    ac = JSBSimAircraft(limits=EndLimits(alpha_stall_rad=math.radians(23.7), stall_mps=14.0))
    ac.reset(_level(v=20.0))
    for _ in range(3000):
        if not ac.step(SurfaceCmds(0.0, -1.0, 0.0, 0.0)):
            break
    assert ac.end_reason == "stall"


def test_uniform_wind():
    ac = JSBSimAircraft()
    ac.reset(_level(v=22.0), wind_ned_mps=(0.0, 5.0, 0.0))
    ac.step(SurfaceCmds(0.0, -0.35, 0.0, 0.2), 2)
    s = ac.state()
    assert s.airspeed_mps == pytest.approx(22.0, abs=0.05)
    assert np.allclose(s.velocity_ned_mps - s.air_velocity_ned_mps, [0.0, 5.0, 0.0])
    assert s.velocity_ned_mps[1] == pytest.approx(5.0, abs=0.2)


def _twin_run(seconds: float) -> list[np.ndarray]:
    twin = TwinSim(control_hz=20.0)
    twin.reset(_level(), _level(-30.0, -30.0, 305.0))
    out = []
    for i in range(int(seconds * 20)):
        roll = 0.4 if i > 20 else 0.0
        s = twin.step(roll, 22.0, 0.5, -0.3, 21.0, 300.0)
        out.append(np.concatenate([s.leader.position_ned_m, s.follower.position_ned_m,
                                   s.leader.velocity_ned_mps, [s.follower.phi_rad, s.leader.alpha_rad]]))
    assert not twin.ended
    return out


@pytest.mark.slow
def test_fresh_lockstep_runs_are_bitwise_identical():
    a, b = _twin_run(15.0), _twin_run(15.0)
    assert len(a) == len(b) == 300
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert np.linalg.norm(a[-1][:2] - a[0][:2]) > 100.0  # it actually flew


def test_twin_follows_setpoints():
    twin = TwinSim(control_hz=20.0)
    twin.reset(_level(), _level(-30.0, -30.0, 300.0))
    for _ in range(20 * 12):
        s = twin.step(math.radians(20.0), 22.0, 1.0, math.radians(-15.0), 24.0, 295.0)
    assert math.degrees(s.leader.phi_rad) == pytest.approx(20.0, abs=1.0)
    assert -s.leader.velocity_ned_mps[2] == pytest.approx(1.0, abs=0.2)
    assert math.degrees(s.follower.phi_rad) == pytest.approx(-15.0, abs=1.0)
    assert s.follower.airspeed_mps == pytest.approx(24.0, abs=0.3)
    assert s.follower.altitude_m == pytest.approx(295.0, abs=0.5)


def test_helpers_against_closed_forms():
    th = np.linspace(0, 2 * np.pi, 50, endpoint=False)
    cx, cy, r = fit_circle(np.column_stack([3 + 7 * np.cos(th), -2 + 7 * np.sin(th)]))
    assert (cx, cy, r) == pytest.approx((3.0, -2.0, 7.0))
    t = np.linspace(0.01, 5, 500)
    y = 1 - np.exp(-t)  # first order, tau 1 s: rise ln(9) s, settle to 2 % at ln(50) s
    m = step_metrics(t, y, 1.0, 0.02)
    assert m["rise_s"] == pytest.approx(math.log(9), abs=0.02)
    assert m["settle_s"] == pytest.approx(math.log(50), abs=0.02)
    assert m["overshoot_pct"] == 0.0


@pytest.mark.slow
@pytest.mark.parametrize("airspeed", [24.0, 30.0])
@pytest.mark.parametrize("bank_deg", [20.0, 45.0])
def test_coordinated_turn_radius_and_altitude(airspeed, bank_deg):
    t = steady_turn(None, load_gains(None), airspeed, bank_deg)
    assert abs(t["radius_error_pct"]) < 2.0, t
    assert abs(t["roll_deg"] - bank_deg) < 1.0, t
    assert t["altitude_dev_m"] < 1.0 and t["entry_altitude_dev_m"] < 1.0, t
    assert t["sideslip_deg"] < 1.0, t


@pytest.mark.slow
@pytest.mark.parametrize("airspeed", [20.0, 30.0])
def test_roll_step_targets(airspeed):
    m = roll_step(None, load_gains(None), airspeed)
    assert m["settle_s"] <= 2.0 and m["overshoot_pct"] <= 15.0, m
    assert 0.05 < m["rise_s"] < 1.0, m


def test_an_unfinished_roll_step_is_null_in_json_and_dashes_in_the_table(monkeypatch):
    """A roll that never reaches 90 % / never settles (here: the record cut to its first 20 samples)
    is None in the report: ``aircraft --json`` writes it as null (allow_nan=False), the table as --."""
    import json

    from formation_bridge.sim import aircraft_check

    real = aircraft_check.step_metrics
    monkeypatch.setattr(aircraft_check, "step_metrics", lambda t, y, *a, **kw: real(t[:20], y[:20], *a, **kw))
    m = roll_step(None, load_gains(None), 22.0)
    assert m["rise_s"] is None and m["settle_s"] is None and math.isfinite(m["overshoot_pct"]), m
    report = {"aircraft": "x", "stall_mps": 15.0, "cl_max": 1.7, "alpha_stall_deg": 15.0, "level_min_mps": None,
              "level_max_mps": 36.0, "reference_airspeed_mps": 22.0, "roll_step": m, "bank_limit_deg": [],
              "turns": []}
    assert json.loads(json.dumps(report, allow_nan=False))["roll_step"]["rise_s"] is None
    text = aircraft_check.format_report(report)
    assert "rise --, settle (+-1 deg) --" in text, text
    assert "level flight up to 36.0 m/s (no steady level trim found)" in text, text


@pytest.mark.slow
def test_check_aircraft_output_format_and_envelope():
    r = check_aircraft()
    for key in ("aircraft", "stall_mps", "level_min_mps", "level_max_mps", "roll_step", "turns"):
        assert key in r
    assert r["aircraft"] == "aerosonde"
    assert set(r["roll_step"]) == {"rise_s", "settle_s", "overshoot_pct"}
    assert len(r["turns"]) == 6
    for t in r["turns"]:
        assert {"airspeed_mps", "roll_deg", "radius_error_pct", "altitude_dev_m", "sideslip_deg"} <= set(t)
    # 1-g stall from the published CL data: sqrt(2 m g / (rho S CL_max)) with CL_max ~ 1.76
    assert 14.5 < r["stall_mps"] < 16.0
    assert r["stall_mps"] < r["level_min_mps"] < 19.0
    assert 34.0 < r["level_max_mps"] < 40.0
    assert OPEN_ENVELOPE.airspeed_max_mps > r["level_max_mps"]


@pytest.mark.slow
def test_piloted_aircraft_hold_and_setpoint_clamping():
    pa = PilotedAircraft()
    pa.reset(_level(v=22.0))
    pa.fly(Setpoints(math.radians(80.0), 50.0, 310.0), 120 * 25)  # clamped: 45 deg, 34 m/s
    s = pa.state()
    assert not pa.ended
    assert math.degrees(s.phi_rad) == pytest.approx(45.0, abs=1.5)
    assert s.airspeed_mps == pytest.approx(34.0, abs=0.5)
    assert s.altitude_m == pytest.approx(310.0, abs=1.0)
