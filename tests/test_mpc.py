"""The MPC: its model against the kinematic world, closing on the slot, fallbacks; the leader's intent."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from formation_bridge.control.baseline import baseline_config
from formation_bridge.control.mpc import MPC, MPCConfig, follower_model, rollout
from formation_bridge.control.observations import ObsInputs, intent_in_force
from formation_bridge.learning.env import EnvConfig, FormationVecEnv
from formation_bridge.physics.airframe import load_airframe
from formation_bridge.physics.autopilot_profile import load_profile
from formation_bridge.scenarios import ConcreteSegment, ProgramTable
from formation_bridge.sim.kinematic import CHI_, E_, FOLLOWER, N_, PHI_, V_, CommandDelay, params_for, transition


def _world_track(airframe, profile, dt_s, airspeed_cmd, roll_cmd, x0):
    """The kinematic world's follower (its transition, its roll dead time) under per-step commands."""
    params = params_for(airframe, dt_s, (2, 1), profile)
    delay = CommandDelay(0.0 if profile is None else profile.roll.delay_s, dt_s, 1)
    x = np.zeros((7, 2, 1))
    x[:, FOLLOWER, 0] = x0
    x[:, 0, 0] = x0  # (the leader column rides along)
    delay.fill(np.ones(1, dtype=bool), np.array([roll_cmd[0]]))
    out = []
    for v_c, phi_c in zip(airspeed_cmd, roll_cmd, strict=True):
        cmd = np.zeros((3, 2, 1))
        cmd[0, FOLLOWER], cmd[1, FOLLOWER] = delay.push(np.array([phi_c])), v_c
        cmd[0, 0], cmd[1, 0] = phi_c, v_c
        x = transition(x, cmd, params, np.zeros((3, 1)), dt_s)
        out.append(x[:, FOLLOWER, 0].copy())
    return np.array(out)


@pytest.mark.parametrize("profile_name", [None, "formation_bridge_fc"])
def test_the_model_is_the_kinematic_worlds_transition_at_its_step(profile_name):
    airframe = load_airframe("aerosonde")
    profile = None if profile_name is None else load_profile(profile_name)
    dt = 0.05
    rng = np.random.default_rng(1)
    # 20 s of commands that hit the slews, the roll rate and the bank limit
    v_cmd = np.repeat(rng.uniform(15.0, 36.0, 20), 20)
    roll_cmd = np.repeat(rng.uniform(-1.0, 1.0, 20), 20)
    x0 = np.array([10.0, -5.0, -300.0, 22.0, 0.3, 0.0, 0.1])
    world = _world_track(airframe, profile, dt, v_cmd, roll_cmd, x0)
    model = follower_model(airframe, dt, profile)
    track = rollout(model, x0[N_], x0[E_], x0[CHI_], x0[V_], x0[PHI_], 0.0, v_cmd, roll_cmd)
    # the model's axes: x north, y east when its course 0 is north (as here)
    np.testing.assert_allclose(track.x_m, world[:, N_], atol=1e-6)
    np.testing.assert_allclose(track.y_m, world[:, E_], atol=1e-6)
    np.testing.assert_allclose(np.mod(track.chi_rad, 2 * np.pi), world[:, CHI_], atol=1e-9)


def test_the_coarse_model_stays_near_the_world():
    """At the MPC's 0.25 s step the prediction of 14 s of manoeuvring stays within a few metres."""
    airframe = load_airframe("aerosonde")
    v_cmd = np.repeat([28.0, 20.0, 25.0, 25.0], 14 * 5)
    roll_cmd = np.repeat([0.4, -0.4, 0.0, 0.3], 14 * 5)
    x0 = np.array([0.0, 0.0, -300.0, 24.0, 0.0, 0.0, 0.0])
    world = _world_track(airframe, None, 0.05, v_cmd, roll_cmd, x0)
    coarse = rollout(follower_model(airframe, 0.25), 0.0, 0.0, 0.0, 24.0, 0.0, 0.0, v_cmd[::5], roll_cmd[::5])
    err = np.hypot(coarse.x_m - world[4::5, N_], coarse.y_m - world[4::5, E_])
    assert err.max() < 3.0, err.max()


def _mpc_config(**kw) -> EnvConfig:
    return replace(baseline_config(EnvConfig()), scenarios=("circle_paper",), **kw)


def test_mpc_closes_on_the_slot_of_circle_paper():
    """From the scenario's start, through the sensor and the EKF: within 1.5 m of the slot over the last
    10 s of 45 s, without a fallback."""
    env = FormationVecEnv(_mpc_config(estimator="ekf", leader_intent_hz=2.0), 1, seed=0, autoreset=False)
    ctl = MPC.for_env(env)
    obs, _ = env.reset()
    errors = []
    for _ in range(900):
        obs, _, term, _, info = env.step(ctl(obs))
        errors.append(math.hypot(info["e_r"][0], 30.0 * info["e_eta"][0]))
        assert not term[0]
    assert errors[0] > 20.0  # (it had to approach)
    assert max(errors[-200:]) < 1.5, max(errors[-200:])
    assert ctl.mpc.fallbacks == 0 and ctl.mpc.world_ticks == 900


def _inputs(n: int = 1, **kw) -> ObsInputs:
    base = dict(r=np.full(n, 30.0), eta_l=np.full(n, math.radians(225.0)), eta_f=np.full(n, math.radians(45.0)),
                xi_f=np.zeros(n), airspeed_l=np.full(n, 24.0), airspeed_f=np.full(n, 24.0), phi_l=np.zeros(n),
                phi_f=np.zeros(n), climb_l=np.zeros(n), climb_f=np.zeros(n), r_d=np.full(n, 30.0),
                eta_l_d=np.full(n, math.radians(225.0)), xi_f_d=np.zeros(n), prev_action=np.zeros((n, 2)))
    base.update(kw)
    return ObsInputs(**base)


def _mpc(config: MPCConfig | None = None) -> MPC:
    airframe = load_airframe("aerosonde")
    e = airframe.envelope
    return MPC(airframe, follower_model(airframe, 0.25), (e.airspeed_min_mps, e.airspeed_max_mps), math.radians(45),
               0.05, config)


def test_a_nan_input_falls_back_to_the_law_and_is_counted():
    mpc = _mpc()
    good = mpc.act(_inputs(2))
    assert mpc.fallbacks == 0 and np.isfinite(good).all()
    bad = _inputs(2, r=np.array([30.0, np.nan]))
    action = mpc.act(bad)
    assert mpc.fallbacks == 1 and mpc.world_ticks == 4
    assert np.isfinite(action[0]).all()
    # the NaN world flies the law's action (its own NaN in, the law's answer out), the other the plan
    from formation_bridge.control.guidance import guidance_action

    law = guidance_action(bad, mpc.airspeed_range, mpc.roll_max_rad, mpc.config.gains)
    np.testing.assert_array_equal(action[1], law[1])


def test_a_late_solve_falls_back_to_the_law_and_is_counted():
    mpc = _mpc(MPCConfig(deadline_ms=0.0))
    o = _inputs(3, phi_l=np.full(3, 0.3))
    from formation_bridge.control.guidance import guidance_action

    for k in range(3):
        action = mpc.act(o)
        assert mpc.fallbacks == 3 * (k + 1)
        np.testing.assert_array_equal(action, guidance_action(o, mpc.airspeed_range, mpc.roll_max_rad,
                                                              mpc.config.gains))


def test_the_mpc_is_deterministic_without_a_deadline():
    a, b = _mpc(), _mpc()
    o = _inputs(2, phi_l=np.array([0.2, -0.3]), r=np.array([45.0, 25.0]))
    for _ in range(5):
        np.testing.assert_array_equal(a.act(o), b.act(o))


def test_intent_changes_the_plan_before_the_leader_moves():
    """A leader about to slow down 6 m/s in 3 s: with the intent the follower plans to slow down with it."""
    causal, informed = _mpc(), _mpc()
    o = _inputs(1)
    with_intent = o._replace(intent_t_next_s=np.array([3.5]), intent_roll_rad=np.array([0.0]),
                             intent_airspeed_mps=np.array([18.0]), intent_climb_mps=np.array([0.0]),
                             intent_age_s=np.array([0.5]))
    for _ in range(5):
        a_causal, a_informed = causal.act(o), informed.act(with_intent)
    assert a_causal[0, 0] != a_informed[0, 0]
    starts = np.cumsum((0.0, *causal.config.knots_s[:-1]))
    later = starts >= 5.0  # (the leader's airspeed, 2.1 s behind its command, is ~21 m/s by then)
    assert np.all(informed._plan[0, 0, later] < 22.0) and np.all(causal._plan[0, 0, later] > 23.5)
    stale = with_intent._replace(intent_age_s=np.array([5.0]))
    assert not intent_in_force(stale, 2.0)[0] and intent_in_force(with_intent, 2.0)[0]


def test_program_table_upcoming_names_the_next_segment_and_wraps():
    seg = [ConcreteSegment(10.0, 24.0, 0.3, 0.0), ConcreteSegment(5.0, 20.0, -0.3, 1.0)]
    table = ProgramTable([seg, seg[:1]])
    t_next, nxt = table.upcoming(np.array([4.0, 4.0]))
    np.testing.assert_allclose(t_next, [6.0, 6.0])
    np.testing.assert_allclose(nxt.roll_rad, [-0.3, 0.3])  # world 1 repeats its one segment
    t_next, nxt = table.upcoming(np.array([12.0, 31.0]))
    np.testing.assert_allclose(t_next, [3.0, 9.0])
    np.testing.assert_allclose(nxt.airspeed_mps, [24.0, 24.0])  # after the last segment, the first again


def test_the_env_broadcasts_the_intent_at_its_rate_with_its_age():
    env = FormationVecEnv(replace(_mpc_config(leader_intent_hz=2.0), scenarios=("figure8",)), 2, seed=0,
                          autoreset=False)
    env.reset()
    ages, remaining = [], []
    for _ in range(25):
        env.step(np.zeros((2, 2)))
        o = env.last_inputs
        ages.append(float(o.intent_age_s[0]))
        remaining.append(float(o.intent_t_next_s[0] - o.intent_age_s[0]))
    assert max(ages) == pytest.approx(0.45) and min(ages) == pytest.approx(0.0, abs=1e-9)
    # the time left to the segment counts down with the clock, broadcast or not
    np.testing.assert_allclose(np.diff(remaining), -0.05, atol=1e-9)
    quiet = FormationVecEnv(_mpc_config(), 1, seed=0, autoreset=False)
    quiet.reset()
    assert not intent_in_force(quiet.last_inputs, 2.0).any()


def _eval(*args):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "formation_bridge", "eval", *args], capture_output=True, text=True,
                          timeout=600)


def test_eval_controller_mpc_end_to_end(tmp_path):
    import json

    import yaml

    from formation_bridge.scenarios import scenario_path

    doc = yaml.safe_load(scenario_path("circle_paper").read_text())
    doc.update(duration_s=30, settle_by_s=20, steady_window_s=10)
    short = tmp_path / "short_circle.yaml"
    short.write_text(yaml.safe_dump(doc))
    proc = _eval("--controller", "mpc", "--scenario", str(short), "--episodes", "2", "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["policy"] == "mpc" and out["mpc"]["world_ticks"] == 2 * 600 and out["mpc"]["fallbacks"] == 0
    assert "mpc solve:" in proc.stderr
    default = str(Path(__file__).resolve().parents[1] / "policies" / "default")
    for who in (("--controller", "baseline"), ("--policy", default)):  # neither reads the intent
        bad = _eval(*who, "--no-intent")
        lines = bad.stderr.strip().splitlines()
        assert bad.returncode == 2 and len(lines) == 1 and "--no-intent" in bad.stderr

