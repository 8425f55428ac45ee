"""FormationEnv on the JSBSim 6-DOF twin (EnvConfig.sim = "jsbsim"): the same contract as the
kinematic env, truths of the shared frame, command safety, wind, early ends."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
import yaml
from gymnasium.utils.env_checker import check_env

from formation_bridge import paths
from formation_bridge.learning.env import ActionConfig, EnvConfig, FormationVecEnv
from formation_bridge.learning.gym_env import FormationEnv
from formation_bridge.physics.relative import formation_offset_ned, relative_state
from formation_bridge.sim.kinematic import CHI_, D_, E_, FOLLOWER, LEADER, N_, PHI_, V_

JSBSIM = EnvConfig(sim="jsbsim")


def _scenario_file(tmp_path, **changes) -> str:
    """circle_paper with top-level keys replaced (a leader.start dict is merged)."""
    data = yaml.safe_load((paths.scenarios_dir() / "circle_paper.yaml").read_text())
    for key, value in changes.items():
        if key == "leader_start":
            data["leader"]["start"].update(value)
        else:
            data[key] = value
    path = tmp_path / f"scn_{abs(hash(str(sorted(changes.items()))))}.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


def test_env_module_does_not_import_jsbsim():
    code = "import sys, formation_bridge.learning.env\nprint('jsbsim' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "False"


def test_check_env_jsbsim():
    check_env(FormationEnv(JSBSIM), skip_render_check=True)


def test_kinematic_env_reports_no_failure():
    env = FormationVecEnv(EnvConfig(), 4, seed=0)
    env.reset()
    _, _, _, _, info = env.step(np.zeros((4, 2)))
    assert info["failure"].dtype == bool and not info["failure"].any()


def _rollout(config: EnvConfig, seed: int, steps: int = 200) -> list[np.ndarray]:
    env = FormationEnv(config)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    act_rng = np.random.default_rng(5)
    for _ in range(steps):
        obs, rew, term, trunc, info = env.step(act_rng.uniform(-1, 1, env.action_space.shape))
        w = env.vec.world
        out.append(np.concatenate([obs, [rew], w.x.ravel(), w.theta_rad.ravel(), w.psi_rad.ravel()]))
        if term or trunc:
            obs, _ = env.reset()
            out.append(obs)
    return out


@pytest.mark.slow
def test_two_seeded_jsbsim_rollouts_are_bitwise_identical():
    config = EnvConfig(sim="jsbsim", scenarios=("circle_paper", "random"))
    a, b = _rollout(config, 11), _rollout(config, 11)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    c = _rollout(config, 12)
    assert any(not np.array_equal(x, y) for x, y in zip(a, c, strict=False))


def test_hand_placed_pair_reads_back_the_known_geometry():
    """Follower placed 30 m at eta_l = 225 deg, 5 deg below: the JSBSim views give that geometry."""
    env = FormationVecEnv(JSBSIM, 1, seed=0)
    env.reset()
    world = env.world
    chi_l = math.radians(40.0)
    p_l = np.array([100.0, -50.0, -300.0])
    p_f = formation_offset_ned(p_l, chi_l, 30.0, math.radians(225.0), math.radians(5.0))
    x = np.zeros((7, 2, 1))
    x[[N_, E_, D_], LEADER, 0], x[[N_, E_, D_], FOLLOWER, 0] = p_l, p_f
    x[V_], x[CHI_], x[PHI_] = 24.0, chi_l, 0.0
    world.set_state(np.ones(1, dtype=bool), x, np.zeros((3, 1)))
    leader, follower = world.leader, world.follower
    np.testing.assert_allclose(leader.position_ned[0], p_l, atol=0.01)
    np.testing.assert_allclose(follower.position_ned[0], p_f, atol=0.01)
    rel = relative_state(leader.position_ned, leader.velocity_air_ned, follower.position_ned,
                         follower.velocity_air_ned)
    assert rel.r[0] == pytest.approx(30.0, abs=0.01)
    assert math.degrees(rel.eta_l[0]) == pytest.approx(225.0, abs=0.05)
    assert math.degrees(rel.xi_f[0]) == pytest.approx(5.0, abs=0.05)
    assert math.degrees(world.psi_rad[LEADER, 0]) == pytest.approx(40.0, abs=0.01)


def test_relative_state_from_jsbsim_truth_matches_relative_state():
    """The env's truth (reward, info, obs_source=truth) is relative_state of the JSBSim states."""
    env = FormationVecEnv(EnvConfig(sim="jsbsim", obs_source="truth", sensor="none"), 2, seed=4)
    env.reset()
    rng = np.random.default_rng(0)
    for _ in range(60):
        obs, _, term, _, info = env.step(rng.uniform(-1, 1, (2, 2)))
    assert not term.any()
    for i, twin in enumerate(env.world.twins):
        s_l, s_f = twin.leader.state(), twin.follower.state()
        rel = relative_state(s_l.position_ned_m, s_l.air_velocity_ned_mps, s_f.position_ned_m,
                             s_f.air_velocity_ned_mps)
        assert info["r"][i] == pytest.approx(float(rel.r), rel=1e-12)
        assert info["e_xi"][i] + env.xi_f_d[i] == pytest.approx(float(rel.xi_f), abs=1e-12)
        # paper observation: rho, eta_l, eta_f, V_l, V_f (float32)
        np.testing.assert_allclose(obs[i, :3], [rel.rho, rel.eta_l, rel.eta_f], rtol=1e-6)
        np.testing.assert_allclose(obs[i, 3:5], [s_l.airspeed_mps, s_f.airspeed_mps], rtol=1e-6)


def test_nan_action_is_refused_before_jsbsim():
    env = FormationVecEnv(JSBSIM, 2, seed=0)
    env.reset()
    env.step(np.zeros((2, 2)))
    before = env.world.x.copy()
    sim_steps = [t.follower.aircraft.steps for t in env.world.twins]
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.array([[0.0, np.nan], [0.0, 0.0]]))
    np.testing.assert_array_equal(env.world.x, before)
    assert [t.follower.aircraft.steps for t in env.world.twins] == sim_steps
    assert not any(t.ended for t in env.world.twins)
    _, _, term, _, info = env.step(np.zeros((2, 2)))  # still flying
    assert not term.any() and not info["failure"].any()


def test_wind_drifts_both_aircraft_alike(tmp_path):
    wind = {"north_mps": 3.0, "east_mps": -5.0, "down_mps": 0.0}
    calm_file = _scenario_file(tmp_path)
    windy_file = _scenario_file(tmp_path, wind=wind)
    traj = {}
    for name, scn in (("calm", calm_file), ("windy", windy_file)):
        env = FormationVecEnv(EnvConfig(sim="jsbsim", scenarios=(scn,), obs_source="truth"), 1, seed=2)
        env.reset()
        start = (env.world.leader.position_ned[0], env.world.follower.position_ned[0])
        for _ in range(200):  # 10 s
            _, _, _, _, info = env.step(np.array([[0.2, 0.1]]))
        traj[name] = (start, (env.world.leader.position_ned[0], env.world.follower.position_ned[0]), info["r"][0])
    t_s = 10.0
    w = np.array([wind["north_mps"], wind["east_mps"], wind["down_mps"]])
    for k in (0, 1):  # leader, follower
        np.testing.assert_allclose(traj["windy"][0][k], traj["calm"][0][k], atol=1e-6)  # same start
        drift = (traj["windy"][1][k] - traj["windy"][0][k]) - (traj["calm"][1][k] - traj["calm"][0][k])
        # 50 m of drift to within 0.5 m: JSBSim applies the wind only from the first step, so the
        # start transient (air-relative velocity off by the wind for one step, then re-trimmed by
        # the autopilot) leaves a few decimetres on a turning aircraft.
        np.testing.assert_allclose(drift, w * t_s, atol=0.5)
    assert traj["windy"][2] == pytest.approx(traj["calm"][2], abs=0.2)  # the formation does not see the wind


@pytest.mark.slow
def test_ground_contact_terminates_with_failure(tmp_path):
    scn = _scenario_file(tmp_path, leader_start={"altitude_m": 15},
                         follower_start={"range_m": 80, "eta_l_deg": 200, "xi_f_deg": 0, "airspeed_mps": 24})
    cfg = EnvConfig(sim="jsbsim", scenarios=(scn,), action=ActionConfig(altitude=True), altitude_mode="hold")
    env = FormationVecEnv(cfg, 1, seed=0, autoreset=False)
    env.reset()
    for _ in range(400):
        _, rew, term, trunc, info = env.step(np.array([[0.0, 0.0, -1.0]]))  # 30 m below itself: dive
        if term[0]:
            break
    assert term[0] and not trunc[0]
    assert info["failure"][0] and info["failure_reason"][0] == "follower ground"
    assert np.isfinite(rew[0])
    assert env.world.failed[0]


@pytest.mark.parametrize("control_hz", [20.0, 50.0, 7.0])
def test_jsbsim_clock_matches_the_env_clock(control_hz):
    """One control period is a whole number of physics steps at any control rate."""
    env = FormationVecEnv(EnvConfig(sim="jsbsim", control_hz=control_hz), 1, seed=0)
    env.reset()
    for _ in range(int(control_hz)):
        _, _, _, _, info = env.step(np.zeros((1, 2)))
    twin = env.world.twins[0]
    assert info["t_s"][0] == pytest.approx(int(control_hz) / control_hz, abs=1e-9)
    assert twin.follower.aircraft.t_s == pytest.approx(info["t_s"][0], abs=1e-9)
    assert twin.leader.aircraft.t_s == pytest.approx(info["t_s"][0], abs=1e-9)


def test_the_6dof_leader_turns_banked_about_its_velocity():
    """In circle_paper's steady orbit the leader's air-relative course turns at the coordinated turn
    banked about its airspeed vector (``relative.turn_rate_about_velocity`` of its roll, pitch and
    climb, the observation's ``turn_rate_l``) to 0.15 %, while ``g tan(phi) / V`` overstates it by
    0.6 % (pitch 6.4 deg; docs/guidance.md). (The follower is still closing on its slot here.)"""
    from dataclasses import replace

    from formation_bridge.control.baseline import Baseline, baseline_config

    cfg = replace(baseline_config(JSBSIM), obs_source="truth", scenarios=("circle_paper",))
    env = FormationVecEnv(cfg, 1, seed=0, autoreset=False)
    law = Baseline.for_env(env)
    obs, _ = env.reset()
    chi, rate, coordinated = [], [], []
    for _ in range(int(40.0 / env.dt_s)):
        obs, *_ = env.step(law(obs))
        x = env.world.x[:, LEADER, 0]
        chi.append(x[CHI_])
        rate.append(env._last_inputs.turn_rate_l[0])
        coordinated.append(9.80665 * np.tan(x[PHI_]) / x[V_])
    late = slice(int(20.0 / env.dt_s), None)  # the leader's start transient is over by 20 s
    actual = np.gradient(np.unwrap(np.array(chi)), env.dt_s)[late].mean()
    assert np.mean(rate[late]) / actual == pytest.approx(1.0, abs=1.5e-3)
    assert np.mean(coordinated[late]) / actual == pytest.approx(1.006, abs=1e-3)
