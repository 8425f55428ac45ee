"""PPO from scratch: the preset trains, runs are bit-reproducible, numpy flies what torch learned, no law."""

import dataclasses

import numpy as np
import pytest
import torch

from formation_bridge.control import guidance
from formation_bridge.control.observations import FEATURES, ObsInputs, observe_one
from formation_bridge.control.policy import load_policy
from formation_bridge.learning.env import EnvConfig, FormationVecEnv
from formation_bridge.learning.ppo import PPOConfig, curriculum_stage, make_agent
from formation_bridge.learning.rewards import RewardConfig, RewardInputs, reward
from formation_bridge.learning.trainer import load_preset, train

TINY = {"ppo": {"total_steps": 16 * 8 * 3, "n_envs": 16, "num_steps": 8, "num_minibatches": 2, "update_epochs": 2,
                "actor_hidden": [16, 16], "critic_hidden": [16, 16], "eval_every_iterations": 2,
                "eval_scenarios": ["circle_paper"], "eval_episodes": 2, "eval_episode_steps": 40},
        "env": {"episode_steps": 20}}


def _tiny_run(tmp_path, name, seed):
    return train(load_preset("scratch", overrides=TINY), tmp_path / name, seed=seed, progress=False)


def _weights(directory):
    return [(w, b) for w, b, _ in load_policy(directory)._params]


def test_the_scratch_preset_trains_and_is_bit_reproducible_from_its_seed(tmp_path):
    a, b, c = _tiny_run(tmp_path, "a", 5), _tiny_run(tmp_path, "b", 5), _tiny_run(tmp_path, "c", 6)
    assert a.global_step == 16 * 8 * 3 and not a.interrupted
    for (wa, ba), (wb, bb) in zip(_weights(a.policy_dir), _weights(b.policy_dir), strict=True):
        np.testing.assert_array_equal(wa, wb)
        np.testing.assert_array_equal(ba, bb)
    assert any(not np.array_equal(wa, wc) for (wa, _), (wc, _) in zip(_weights(a.policy_dir), _weights(c.policy_dir),
                                                                          strict=True))
    rec = tmp_path / "a" / "train"
    assert (rec / "returns.png").stat().st_size > 1000
    assert (rec / "metrics.csv").read_text().count("\n") == 4  # header + one row per iteration
    assert (rec / "eval.csv").read_text().count("\n") == 3  # header + evaluations at iterations 2 and 3


def test_exported_policy_acts_in_numpy_as_the_torch_mean_does(tmp_path):
    preset = load_preset("scratch", overrides=TINY)
    env = FormationVecEnv(preset.env, 1, seed=0)
    torch.manual_seed(0)
    agent = make_agent(env.observation_size, env.action_size, preset.ppo)
    with torch.no_grad():  # weights large enough that the output is not near-linear
        for p in agent.actor_mean.parameters():
            p.mul_(30.0)
    from formation_bridge.control.policy import save_policy
    from formation_bridge.learning.trainer import policy_manifest

    save_policy(tmp_path / "p", policy_manifest(preset, env, 0, 0, None), agent.numpy_weights())
    policy = load_policy(tmp_path / "p")
    obs = np.random.default_rng(1).normal(size=(500, env.observation_size)).astype(np.float32)
    with torch.no_grad():
        expected = agent.mean(torch.from_numpy(obs)).numpy()
    assert np.abs(expected).max() > 0.9
    np.testing.assert_allclose(policy.act(obs), expected, atol=1e-5)
    np.testing.assert_allclose(policy.act_one(obs[0]), expected[0], atol=1e-5)


def test_no_guidance_law_in_the_scratch_action_path(tmp_path, monkeypatch):
    run = _tiny_run(tmp_path, "a", 0)
    policy = load_policy(run.policy_dir)
    action = policy.manifest["env"]["action"]
    assert action["base"] == "none" and "base_gains" not in action and "residual_scale" not in action
    assert policy.base == "none" and policy.base_gains is None
    assert "anchor_zero" not in policy.manifest["architecture"]
    obs = np.random.default_rng(0).normal(size=(64, policy.observation_size))
    before = policy.act(obs)

    def no_law(*args, **kwargs):
        raise AssertionError("the guidance law was called")

    for name in ("guidance_action", "guidance_action_scalar", "compose_residual"):
        monkeypatch.setattr(f"formation_bridge.control.policy.{name}", no_law)
        monkeypatch.setattr(guidance, name, no_law)
    monkeypatch.setattr("formation_bridge.learning.env.guidance_action", no_law)
    np.testing.assert_array_equal(policy.applied_action(obs, None), before)
    # other gains for the law change nothing: the same episodes, the same actions
    config = policy.env_config()
    other = dataclasses.replace(config, action=dataclasses.replace(
        config.action, base_gains=guidance.GuidanceGains(k_position_per_s=1.0, k_course_per_s=3.0)))
    flown = []
    for cfg in (config, other):
        env = FormationVecEnv(cfg, 4, seed=0)
        o, _ = env.reset()
        actions = []
        for _ in range(20):
            actions.append(policy.applied_action(o, env._last_inputs))
            o, *_ = env.step(actions[-1])
        flown.append(np.array(actions))
    np.testing.assert_array_equal(flown[0], flown[1])


def test_curriculum_stages_follow_the_fraction_of_training():
    cfg = load_preset("scratch").ppo
    first, last = cfg.curriculum[0], cfg.curriculum[-1]
    assert curriculum_stage(cfg, 0.0) is first
    assert curriculum_stage(cfg, first.until_fraction) is cfg.curriculum[1]
    assert curriculum_stage(cfg, 0.999) is last
    assert curriculum_stage(PPOConfig(), 0.5) is None


def test_a_preset_names_exactly_one_algorithm():
    from formation_bridge.errors import InputError

    with pytest.raises(InputError, match="exactly one of train: and ppo:"):
        load_preset("scratch", overrides={"train": {"total_steps": 10}})


def test_error_rate_features_are_the_time_derivative_of_the_set_point_error():
    """e_along_rate / e_cross_rate against finite differences of e_along_m / e_cross_m on truth."""
    features = ("e_along_m", "e_cross_m", "e_along_rate", "e_cross_rate")
    env = FormationVecEnv(EnvConfig(scenarios=("figure8",), obs_source="truth", observation=features), 64, seed=2)
    obs, _ = env.reset()
    dt, rng, checked = env.dt_s, np.random.default_rng(0), 0
    action = rng.uniform(-0.3, 0.3, (64, 2))
    for _ in range(200):
        nxt, _, term, trunc, _ = env.step(action)
        # every feature off its +-4 clip at both ends of the step
        inside = (np.abs(obs).max(axis=1) < 3.9) & (np.abs(nxt).max(axis=1) < 3.9) & ~(term | trunc)
        fd = (nxt[inside, :2] - obs[inside, :2]).astype(float) * 50.0 / dt  # m/s
        mid = 0.5 * (nxt[inside, 2:] + obs[inside, 2:]).astype(float) * 5.0
        assert np.all(np.abs(fd - mid) <= 0.05 + 0.02 * np.abs(mid))
        checked += int(inside.sum())
        obs = nxt
    assert checked > 1000


def test_error_rate_features_on_one_world_match_the_batch():
    rng = np.random.default_rng(3)
    n = 20
    arrays = ObsInputs(r=rng.uniform(10, 100, n), eta_l=rng.uniform(0, 6.28, n), eta_f=rng.uniform(0, 6.28, n),
                       xi_f=rng.uniform(-0.2, 0.2, n), airspeed_l=rng.uniform(18, 30, n),
                       airspeed_f=rng.uniform(18, 30, n), phi_l=rng.uniform(-0.6, 0.6, n),
                       phi_f=rng.uniform(-0.6, 0.6, n), climb_l=rng.uniform(-2, 2, n), climb_f=rng.uniform(-2, 2, n),
                       r_d=np.full(n, 30.0), eta_l_d=np.full(n, 3.9), xi_f_d=np.zeros(n), prev_action=np.zeros((n, 2)),
                       turn_rate_l=np.where(np.arange(n) % 2 == 0, rng.uniform(-0.2, 0.2, n), np.nan))
    for name in ("e_along_rate", "e_cross_rate"):
        batch = FEATURES[name].fn(arrays)
        for i in range(n):
            one = ObsInputs(*(float(v[i]) if v.ndim == 1 else v[i] for v in arrays[:14]),
                            turn_rate_l=float(arrays.turn_rate_l[i]))
            assert FEATURES[name].fn(one) == pytest.approx(batch[i], abs=1e-12)


def test_out_of_band_is_the_settle_band():
    n = 4
    x = RewardInputs(r=np.array([31.9, 32.1, 30.0, 30.0]), eta_l=np.radians([225, 225, 228.5, 227.0]),
                     xi_f=np.radians([0, 0, 0, 3.5]), r_d=np.full(n, 30.0), eta_l_d=np.full(n, np.radians(225)),
                     xi_f_d=np.zeros(n), action_change=np.zeros((n, 2)))
    np.testing.assert_array_equal(reward(RewardConfig(out_of_band=1.0), x), [0.0, -1.0, -1.0, -1.0])
    assert dataclasses.fields(RewardConfig)  # the term is a named weight like every other


def test_proximity_costs_only_inside_15_m_and_is_1_at_contact():
    r = np.array([0.0, 7.5, 15.0, 30.0])
    n = len(r)
    x = RewardInputs(r=r, eta_l=np.zeros(n), xi_f=np.zeros(n), r_d=np.full(n, 30.0), eta_l_d=np.zeros(n),
                     xi_f_d=np.zeros(n), action_change=np.zeros((n, 2)))
    np.testing.assert_allclose(reward(RewardConfig(proximity=2.0), x), [-2.0, -1.0, 0.0, 0.0])


def test_randomised_response_slows_down_as_it_speeds_up_unless_told_otherwise():
    """The kinematic world has its own deceleration limit: a draw sets it too (the same value by default)."""
    import numpy as np

    from formation_bridge.config import Interval
    from formation_bridge.learning.ppo import ResponseRandomisation, randomise_response
    from formation_bridge.physics.airframe import load_airframe
    from formation_bridge.sim.kinematic import FOLLOWER, params_for

    dt = 0.1
    params = params_for(load_airframe(), dt, (2, 4))
    mask = np.array([True, True, False, True])
    randomise_response(params, mask, ResponseRandomisation(accel_max_mps2=Interval(1.0, 3.0)), dt,
                       np.random.default_rng(0))
    up = params.airspeed_step_max[FOLLOWER, mask]
    np.testing.assert_array_equal(params.airspeed_step_down_max[FOLLOWER, mask], up)
    randomise_response(params, mask, ResponseRandomisation(accel_max_mps2=Interval(1.0, 3.0),
                                                           decel_max_mps2=Interval(0.5, 0.6)), dt,
                       np.random.default_rng(1))
    down = params.airspeed_step_down_max[FOLLOWER, mask] / dt
    assert np.all((down >= 0.5) & (down <= 0.6)) and np.all(params.airspeed_step_max[FOLLOWER, mask] / dt >= 1.0)


def test_intent_features_read_the_next_segment_and_are_0_without_an_intent_in_force():
    """In force: how soon and what changes; absent, NaN or older than INTENT_MAX_AGE_S: 0 (finite for the network)."""
    from formation_bridge.control.observations import INTENT_MAX_AGE_S, observe

    n = 5
    base = dict(r=np.full(n, 30.0), eta_l=np.full(n, 3.9), eta_f=np.full(n, 0.8), xi_f=np.zeros(n),
                airspeed_l=np.full(n, 22.0), airspeed_f=np.full(n, 22.0), phi_l=np.full(n, 0.2), phi_f=np.zeros(n),
                climb_l=np.full(n, 1.0), climb_f=np.zeros(n), r_d=np.full(n, 30.0), eta_l_d=np.full(n, 3.9),
                xi_f_d=np.zeros(n), prev_action=np.zeros((n, 2)))
    # in force (4 s away, 1 s old), in force at the switch, NaN, too old, never sent
    o = ObsInputs(**base, intent_t_next_s=np.array([5.0, 0.5, np.nan, 5.0, np.nan]),
                  intent_roll_rad=np.array([-0.2, 0.6, 0.1, -0.2, np.nan]),
                  intent_airspeed_mps=np.array([25.0, 19.0, 25.0, 25.0, np.nan]),
                  intent_climb_mps=np.array([0.0, 1.0, 0.0, 0.0, np.nan]),
                  intent_age_s=np.array([1.0, 1.0, 1.0, INTENT_MAX_AGE_S + 0.1, np.nan]))
    names = ("intent_soon", "intent_droll", "intent_dV", "intent_dclimb")
    obs = observe(names, o)
    assert np.isfinite(obs).all()
    np.testing.assert_allclose(obs[0], [0.6, -0.4 / (np.pi / 4), 3.0 / 6.0, -0.25], rtol=1e-6)
    np.testing.assert_allclose(obs[1], [1.0, 0.4 / (np.pi / 4), -0.5, 0.0], rtol=1e-6, atol=1e-7)
    np.testing.assert_array_equal(obs[2:], 0.0)
    without = ObsInputs(**base)  # no intent fields at all (the bridge before any broadcast)
    np.testing.assert_array_equal(observe(names, without), 0.0)
    for i in range(n):  # the bridge's one-world path gives the batch's row
        one = ObsInputs(**{k: (v[i] if k == "prev_action" else float(v[i])) for k, v in o._asdict().items()
                           if isinstance(v, np.ndarray)})
        np.testing.assert_allclose(observe_one(names, one)[0], obs[i], rtol=1e-6, atol=1e-7)


def test_the_scratch_intent_override_hands_the_policy_the_leaders_intent():
    import yaml

    from formation_bridge.paths import configs_dir

    override = yaml.safe_load((configs_dir() / "overrides" / "scratch_intent.yaml").read_text())
    preset = load_preset("scratch", overrides=override)
    assert preset.env.leader_intent_hz and any(n.startswith("intent_") for n in preset.env.observation)
    env = FormationVecEnv(dataclasses.replace(preset.env, scenarios=("figure8",)), 4, seed=0)
    env.reset(seed=0)
    soon = preset.env.observation.index("intent_soon")
    seen = [env.step(np.zeros((4, 2), dtype=np.float32))[0][:, soon] for _ in range(400)]
    assert np.max(seen) > 0.9 and np.min(seen) == 0.0  # figure8's reversals come into view and pass
