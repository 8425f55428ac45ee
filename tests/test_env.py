"""FormationEnv: the Gymnasium contract, determinism, scaling, terminated vs truncated."""

from dataclasses import replace

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from formation_bridge.control.observations import FEATURES
from formation_bridge.learning.env import ActionConfig, EnvConfig, FormationVecEnv
from formation_bridge.learning.gym_env import FormationEnv

RICH = EnvConfig(
    scenarios=("circle_paper", "random", "spiral"),
    observation=tuple(FEATURES) + ("prev_action",),
    action=ActionConfig(altitude=True),
    sensor="lidar",
)


@pytest.mark.parametrize("config", [EnvConfig(), RICH], ids=["paper", "rich"])
def test_check_env(config):
    check_env(FormationEnv(config), skip_render_check=True)


def _rollout(config, seed, steps=300):
    env = FormationEnv(config)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    act_rng = np.random.default_rng(99)
    for _ in range(steps):
        obs, rew, term, trunc, _ = env.step(act_rng.uniform(-1, 1, env.action_space.shape))
        out.append(np.append(obs, rew))
        if term or trunc:
            obs, _ = env.reset()
            out.append(obs)
    return out


@pytest.mark.parametrize("config", [EnvConfig(), RICH], ids=["paper", "rich"])
def test_two_seeded_rollouts_are_identical(config):
    a, b = _rollout(config, 7), _rollout(config, 7)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    c = _rollout(config, 8)
    assert any(not np.array_equal(x, y) for x, y in zip(a, c, strict=False))


def test_vec_env_determinism_and_autoreset():
    config = EnvConfig(scenarios=("random",), episode_steps=50)
    envs = [FormationVecEnv(config, 16, seed=3) for _ in range(2)]
    outs = []
    for env in envs:
        obs, _ = env.reset()
        traj = [obs]
        for k in range(120):
            obs, rew, term, trunc, info = env.step(np.full((16, 2), 0.3 * np.sin(k / 10)))
            traj.append(obs)
            if k == 49:
                assert trunc.all() and not term.any()
                assert "final_observation" in info
        outs.append(np.array(traj))
    np.testing.assert_array_equal(outs[0], outs[1])


def test_observations_do_not_alias_the_simulator():
    env = FormationEnv(EnvConfig(obs_source="truth"))
    obs, _ = env.reset(seed=0)
    snapshot = obs.copy()
    env.step(np.zeros(2))
    np.testing.assert_array_equal(obs, snapshot)


def test_no_observation_feature_is_constant():
    # (through the EKF: the velocity bias features are its estimates, 0 without it; the leader
    # broadcasting its intent: the intent features are 0 without it)
    env = FormationVecEnv(replace(RICH, estimator="ekf", leader_intent_hz=2.0), 64, seed=1)
    env.reset()
    rows = []
    rng = np.random.default_rng(0)
    for _ in range(100):
        obs, *_ = env.step(rng.uniform(-1, 1, (64, 3)))
        rows.append(obs)
    rows = np.concatenate(rows)
    assert np.all(rows.std(axis=0) > 0)


def test_action_scaling_at_the_edge():
    env = FormationVecEnv(EnvConfig(action=ActionConfig(airspeed_mps=(2.0, 30.0), roll_deg=45.0)), 1, seed=0)
    airspeed, roll, offset = env.scale_action(np.array([[-1.0, 1.0], [1.0, -1.0], [0.0, 0.0]]))
    np.testing.assert_allclose(airspeed, [2.0, 30.0, 16.0])
    np.testing.assert_allclose(np.degrees(roll), [45.0, -45.0, 0.0])
    assert offset is None


def test_paper_command_range_is_clamped_by_the_envelope():
    env = FormationVecEnv(EnvConfig(action=ActionConfig(airspeed_mps=(2.0, 30.0))), 1, seed=0)
    env.reset()
    _, _, _, _, info = env.step(np.array([[-1.0, 0.0]]))  # 2 m/s: below stall
    assert info["airspeed_clamped"][0]
    for _ in range(800):
        env.step(np.array([[-1.0, 0.0]]))
    assert env.world.follower.airspeed_mps[0] == pytest.approx(env.airframe.envelope.airspeed_min_mps, abs=1e-6)


def test_nan_action_is_refused():
    env = FormationVecEnv(EnvConfig(), 2, seed=0)
    env.reset()
    before = env.world.x.copy()
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.array([[np.nan, 0.0], [0.0, 0.0]]))
    np.testing.assert_array_equal(env.world.x, before)


def test_collision_terminates_with_penalty():
    from formation_bridge.learning.rewards import RewardConfig

    cfg = EnvConfig(obs_source="truth", collision_range_m=200.0, lost_range_m=5000.0,
                    reward=RewardConfig(rho_sq=1.0, terminal_penalty=100.0))
    env = FormationVecEnv(cfg, 1, seed=0, autoreset=False)
    env.reset()
    _, rew, term, trunc, _ = env.step(np.zeros((1, 2)))  # every start is within 150 m: collision at once
    assert term[0] and not trunc[0]
    assert rew[0] < -99


def test_paper_reward_value():
    from formation_bridge.learning.rewards import PAPER_REWARD, RewardInputs, reward

    x = RewardInputs(r=np.array([20.0]), eta_l=np.array([3.0]), xi_f=np.zeros(1), r_d=np.array([21.0]),
                     eta_l_d=np.array([3.5]), xi_f_d=np.zeros(1), action_change=np.zeros((1, 2)))
    assert reward(PAPER_REWARD, x)[0] == pytest.approx(-((1 / 20 - 1 / 21) ** 2) - 0.25)


def test_bounded_reward_terms():
    """The default preset's terms are in [0, 1], grow with the error, and still pull at 1000 m."""
    from formation_bridge.learning.rewards import RewardInputs, term_eta_fine, term_position_fine, term_position_log

    r = np.array([30.0, 35.0, 60.0, 300.0, 1000.0, 1400.0, 5000.0])
    n = len(r)
    x = RewardInputs(r=r, eta_l=np.full(n, np.radians(225.0)), xi_f=np.zeros(n), r_d=np.full(n, 30.0),
                     eta_l_d=np.full(n, np.radians(225.0)), xi_f_d=np.zeros(n), action_change=np.zeros((n, 2)))
    for term in (term_position_log, term_position_fine):
        v = term(x)
        assert v[0] == 0.0 and np.all((v >= 0) & (v <= 1)) and np.all(np.diff(v) >= 0)
    log = term_position_log(x)
    assert log[4] < log[5] < 1.0 and log[6] == 1.0  # a gradient out to the lost range, capped beyond
    eta = term_eta_fine(x._replace(eta_l=np.radians(225.0 + np.array([0, 1, 3, 10, 90, 180, -180]))))
    assert eta[0] == 0 and np.all(eta <= 1) and eta[3] > 0.9


def test_autoreset_leaves_the_other_worlds_sensor_and_inputs_alone():
    """World 0 is reset on its own (as autoreset does): world 1's sensor timing still counts its own
    steps (a second advance would make its latency ring deliver a stale sample), and the inputs
    behind its observation (what a residual policy's base law reads) are those of the
    observation it got, not a re-draw of the airspeed noise."""
    from formation_bridge.control.observations import observe

    cfg = EnvConfig(obs_source="sensor", sensor="paper", observation=("rho", "eta_l", "V_l", "V_f"))
    env = FormationVecEnv(cfg, 2, seed=3, autoreset=False)
    env.reset()
    for _ in range(5):
        obs, *_ = env.step(np.zeros((2, env.action_size)))
    before = env.timing.step_index.copy()
    new_obs, _ = env.reset(mask=np.array([True, False]))
    assert env.timing.step_index[0] == 1 and env.timing.step_index[1] == before[1]
    again = observe(cfg.observation, env._last_inputs)
    np.testing.assert_array_equal(again[1], obs[1])  # world 1: the inputs of the observation it had
    np.testing.assert_array_equal(again[0], new_obs[0])


def test_the_age_of_the_leaders_airspeed_target_restarts_when_it_changes():
    """speed_steps' leader is told 24 -> 28 m/s at 45 s: the age the law's feed-forward fades with
    counts from the episode's start until then, from the step after; a reset world starts at 0."""
    cfg = EnvConfig(scenarios=("speed_steps",))
    env = FormationVecEnv(cfg, 2, seed=0, autoreset=False)
    env.reset()
    ages, times = [], []
    for _ in range(int(50 * env.control_hz)):
        env.step(np.zeros((2, env.action_size)))
        ages.append(env._last_inputs.airspeed_target_age_l.copy())
        times.append(env.world.t_s.copy())
    ages, times = np.array(ages), np.array(times)
    k = int(np.flatnonzero(np.diff(ages[:, 0]) < 0)[0]) + 1  # the one restart
    assert times[k, 0] == pytest.approx(45.0, abs=0.06)  # (the programme's step: t >= 45 s on its float clock)
    np.testing.assert_allclose(ages[:k], times[:k], atol=1e-9)
    np.testing.assert_allclose(ages[k:], times[k:] - times[k], atol=1e-9)
    env.reset(mask=np.array([True, False]))
    assert env._last_inputs.airspeed_target_age_l[0] == 0.0 and env._last_inputs.airspeed_target_age_l[1] > 4.9
