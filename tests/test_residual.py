"""Residual policies: the base law is the baseline's, and env, artefact and bridge compose alike."""

from pathlib import Path

import numpy as np
import pytest
import torch

from formation_bridge.baseline import FEATURES, Baseline
from formation_bridge.bridge import BaselineController, PolicyController
from formation_bridge.env import FormationVecEnv
from formation_bridge.learn import Actor, load_preset, policy_manifest
from formation_bridge.observations import ObsInputs, observe, observe_one
from formation_bridge.policy import Policy, load_policy, save_policy


def _env(seed=0, n=6, **env):
    preset = load_preset("default", overrides={"env": {"scenarios": ["figure8", "racetrack", "random"], **env}})
    return preset, FormationVecEnv(preset.env, n, seed=seed)


def test_zero_residual_applies_the_baseline_law():
    _, env = _env(obs_source="truth")
    env.reset(seed=1)
    inputs = env._last_inputs
    law = Baseline(env.airspeed_range, env.roll_max_rad, 0.0, 0.0, 0.0)
    for i in range(env.n):  # the baseline reads its set-point per scenario; here per world
        law.r_d, law.eta_l_d, law.xi_f_d = env.r_d[i], env.eta_l_d[i], env.xi_f_d[i]
        expected = law(observe(FEATURES, inputs)[i:i + 1].astype(np.float64))
        np.testing.assert_allclose(env.base_action()[i], expected[0], atol=1e-5)  # float32 features
    base = env.base_action()
    _, _, _, _, info = env.step(np.zeros((env.n, 2)))
    airspeed, roll, _ = env.scale_action(base)
    np.testing.assert_allclose(info["command_airspeed_mps"], airspeed, rtol=0, atol=1e-12)
    np.testing.assert_allclose(info["command_roll_rad"], roll, rtol=0, atol=1e-12)


def test_full_residual_is_bounded_by_its_scale():
    preset, env = _env()
    env.reset(seed=2)
    base = env.base_action()
    applied = env.compose(np.full((env.n, 2), 7.0))  # out-of-range residuals are clipped to 1 first
    scale = np.array(preset.env.action.residual_scale)
    np.testing.assert_allclose(applied, np.clip(base + scale, -1, 1), atol=1e-15)


def test_artefact_composes_exactly_as_the_env(tmp_path):
    preset, env = _env(seed=3)
    env.reset(seed=3)
    torch.manual_seed(0)
    actor = Actor(env.observation_size, env.action_size, preset.train.actor_hidden, "tanh")
    save_policy(tmp_path / "p", policy_manifest(preset, env, 0, 0, None), actor.numpy_weights())
    policy = load_policy(tmp_path / "p")
    assert policy.base == "baseline"
    for _ in range(40):
        obs = env._observe()
        residual = policy.act(obs)
        np.testing.assert_array_equal(policy.applied_action(obs, env._last_inputs), env.compose(residual))
        env.step(residual)


def test_bridge_controller_flies_the_composed_action(tmp_path):
    preset, env = _env(seed=4, n=1)
    env.reset(seed=4)
    torch.manual_seed(0)
    actor = Actor(env.observation_size, env.action_size, preset.train.actor_hidden, "tanh")
    with torch.no_grad():  # a zero actor: the policy must fly exactly the baseline
        actor.layers[-1].weight.zero_()
        actor.layers[-1].bias.zero_()
    policy = Policy(policy_manifest(preset, env, 0, 0, None), actor.numpy_weights())
    inputs = env._last_inputs
    one = ObsInputs(*(float(v[0]) for v in inputs[:13]), prev_action=inputs.prev_action[0:1],
                    airspeed_error_l=float(inputs.airspeed_error_l[0]),
                    airspeed_target_age_l=float(inputs.airspeed_target_age_l[0]),
                    turn_rate_l=float(inputs.turn_rate_l[0]))  # the bridge's tick passes floats
    baseline = BaselineController.__new__(BaselineController)
    baseline.law = Baseline(env.airspeed_range, env.roll_max_rad, env.r_d[0], env.eta_l_d[0], env.xi_f_d[0])
    baseline.airspeed_range, baseline.roll_max_rad = env.airspeed_range, env.roll_max_rad
    applied = PolicyController(policy).act(observe_one(policy.features, one), one)
    np.testing.assert_allclose(applied, baseline.act(np.zeros((1, 0)), one), atol=1e-12)
    np.testing.assert_allclose(applied, env.base_action()[0], atol=1e-9)  # and the env's array law


def test_scalar_law_equals_the_array_law():
    from formation_bridge.guidance import GuidanceGains, guidance_action, guidance_action_scalar

    rng = np.random.default_rng(5)
    n = 2000
    o = ObsInputs(r=rng.uniform(3, 1500, n), eta_l=rng.uniform(0, 2 * np.pi, n), eta_f=rng.uniform(0, 2 * np.pi, n),
                  xi_f=rng.uniform(-0.5, 0.5, n), airspeed_l=rng.uniform(15, 34, n), airspeed_f=rng.uniform(15, 34, n),
                  phi_l=rng.uniform(-0.7, 0.7, n), phi_f=np.zeros(n), climb_l=np.zeros(n), climb_f=np.zeros(n),
                  r_d=rng.uniform(10, 60, n), eta_l_d=rng.uniform(0, 2 * np.pi, n), xi_f_d=rng.uniform(-0.3, 0.3, n),
                  prev_action=np.zeros((n, 2)), airspeed_error_l=rng.uniform(-8, 8, n),
                  airspeed_target_age_l=rng.uniform(0, 20, n),
                  # a measured turn rate on most worlds, none (NaN: the coordinated turn) on a tenth
                  turn_rate_l=np.where(rng.uniform(size=n) < 0.1, np.nan, rng.uniform(-0.4, 0.4, n)))
    for gains in (GuidanceGains(), GuidanceGains(leader_airspeed_feedforward=0.0),
                  GuidanceGains(leader_airspeed_feedforward=0.6, airspeed_lead=1.0),
                  GuidanceGains(leader_airspeed_feedforward_fade_s=0.0),
                  GuidanceGains(leader_turn_rate_about_velocity=False)):
        array = guidance_action(o, (17.5, 34.0), np.radians(45.0), gains)
        scalar = np.array([guidance_action_scalar(*(float(getattr(o, k)[i]) for k in (
            "r", "eta_l", "eta_f", "xi_f", "airspeed_l", "airspeed_f", "phi_l", "r_d", "eta_l_d", "xi_f_d")),
            gains, (17.5, 34.0), np.radians(45.0), float(o.airspeed_error_l[i]), float(o.airspeed_target_age_l[i]),
            float(o.turn_rate_l[i])) for i in range(n)])
        np.testing.assert_allclose(scalar, array, rtol=0, atol=1e-9)


@pytest.mark.parametrize("edit, phrase", [
    (lambda m: m["env"]["action"].update(base="pid"), "env.action.base"),
    (lambda m: m["env"]["action"].update(residual_scale=[0.25]), "residual_scale"),
    (lambda m: m["env"]["action"]["base_gains"].update(k_course_per_s=-1.0), "k_course_per_s"),
    (lambda m: m["env"]["action"]["base_gains"].update(extra=1.0), "extra"),
])
def test_bad_residual_manifest_is_refused(tmp_path, edit, phrase):
    import yaml

    from formation_bridge.errors import InputError

    preset, env = _env()
    actor = Actor(env.observation_size, env.action_size, preset.train.actor_hidden, "tanh")
    save_policy(tmp_path / "p", policy_manifest(preset, env, 0, 0, None), actor.numpy_weights())
    path = tmp_path / "p" / "policy.yaml"
    m = yaml.safe_load(path.read_text())
    edit(m)
    path.write_text(yaml.safe_dump(m, sort_keys=False))
    with pytest.raises(InputError, match=phrase):
        load_policy(tmp_path / "p")


def test_a_manifest_from_before_the_airspeed_lead_keeps_the_law_it_was_trained_on(tmp_path):
    """A residual manifest whose base gains predate ``airspeed_lead`` flies the law without it
    (1), not the current default; a manifest written now records the lead and gets it back."""
    import yaml

    from formation_bridge.guidance import GuidanceGains

    preset, env = _env()
    actor = Actor(env.observation_size, env.action_size, preset.train.actor_hidden, "tanh")
    save_policy(tmp_path / "p", policy_manifest(preset, env, 0, 0, None), actor.numpy_weights())
    assert load_policy(tmp_path / "p").base_gains == GuidanceGains()  # recorded in full today
    path = tmp_path / "p" / "policy.yaml"
    m = yaml.safe_load(path.read_text())
    assert m["env"]["action"]["base_gains"]["airspeed_lead"] == GuidanceGains().airspeed_lead
    del m["env"]["action"]["base_gains"]["airspeed_lead"]
    path.write_text(yaml.safe_dump(m, sort_keys=False))
    old = load_policy(tmp_path / "p").base_gains
    assert old.airspeed_lead == 1.0 and old.k_course_per_s == GuidanceGains().k_course_per_s


@pytest.mark.parametrize("anchor", [False, True])
def test_the_bridges_one_world_path_equals_the_env_path(tmp_path, anchor):
    """The bridge's tick (float inputs: observe_one, the base law in scalar math, the anchored
    network in one pass) flies what the env's array path computes, to float32 rounding of the
    features, on states along real episodes (every world, every step)."""
    from formation_bridge.learn import anchor_indices
    from formation_bridge.observations import FEATURES as ALL

    preset, env = _env(seed=5, n=4)
    env.reset(seed=5)
    torch.manual_seed(1)
    names = tuple(env.config.observation)
    idx = anchor_indices(names, env.action_size) if anchor else None
    actor = Actor(env.observation_size, env.action_size, preset.train.actor_hidden, "tanh", idx)
    manifest = policy_manifest(preset, env, 0, 0, None)
    if anchor:
        manifest["architecture"]["anchor_zero"] = idx
    policy = Policy(manifest, actor.numpy_weights())
    controller = PolicyController(policy)
    every = tuple(n for n in ALL)  # every feature, not only the preset's
    for _ in range(60):
        inputs = env._last_inputs
        obs = observe(names, inputs)
        full = observe(every, inputs)
        expected = policy.applied_action(obs, inputs)
        for i in range(env.n):
            one = ObsInputs(*(float(v[i]) for v in inputs[:13]), prev_action=inputs.prev_action[i:i + 1],
                            airspeed_error_l=float(inputs.airspeed_error_l[i]),
                            airspeed_target_age_l=float(inputs.airspeed_target_age_l[i]),
                            turn_rate_l=float(inputs.turn_rate_l[i]))
            np.testing.assert_allclose(observe_one(every, one)[0], full[i], rtol=1e-6, atol=1e-6)
            obs_one = observe_one(names, one)
            np.testing.assert_allclose(obs_one[0], obs[i], rtol=1e-6, atol=1e-6)
            np.testing.assert_allclose(controller.act(obs_one, one), expected[i], atol=1e-5)
        env.step(policy.act(env._observe()))


@pytest.mark.parametrize("anchor", [None, [0, 2, 4]])
@pytest.mark.parametrize("identity_norm", [True, False])
def test_the_one_world_network_pass_is_bit_for_bit_the_batch_pass(anchor, identity_norm):
    """Policy.act_one (the bridge's tick) against Policy.act on the same row: equal to the last bit,
    at zero error (the anchor's exact 0) as elsewhere; PolicyController.command in floats equals
    Policy.scale."""
    from formation_bridge.policy import mlp_manifest_layers

    rng = np.random.default_rng(3)
    layers = mlp_manifest_layers("actor", [6, 16, 16, 2])
    weights = {}
    for layer in layers:
        weights[f"{layer['name']}.weight"] = rng.normal(0, 0.5, (layer["outputs"], layer["inputs"])).astype(np.float32)
        weights[f"{layer['name']}.bias"] = rng.normal(0, 0.1, layer["outputs"]).astype(np.float32)
    manifest = {"architecture": {"layers": layers, "output": "tanh"},
                "observation": {"features": ["e_along_5m", "e_cross_5m", "e_xi", "dV", "phi_l", "phi_f"],
                                "offset": [0.0] * 6 if identity_norm else [0.1, -0.2, 0.0, 0.3, 0.0, 0.05],
                                "scale": [1.0] * 6 if identity_norm else [2.0, 0.5, 1.0, 3.0, 1.5, 1.0]},
                "action": {"names": ["airspeed_mps", "roll_rad"], "low": [17.5, -0.785], "high": [34.0, 0.785]},
                "control_hz": 20.0}
    if anchor is not None:
        manifest["architecture"]["anchor_zero"] = anchor
    policy = Policy(manifest, weights)
    assert policy._identity_norm is identity_norm
    controller = PolicyController(policy)
    rows = rng.normal(0, 1.5, (200, 6)).astype(np.float32)
    if anchor is not None:
        rows[::4, anchor] = 0.0  # zero error: exactly 0 by the anchor
    for row in rows:
        one = policy.act_one(row[None, :])
        batch = policy.act(row[None, :])[0]
        assert one.tobytes() == batch.tobytes()
        if anchor is not None and not row[anchor].any():
            assert not one.any()
        cmd = controller.command(one * 1.3)  # beyond +-1 too: scale clips
        phys = policy.scale(one * 1.3)
        assert (cmd.airspeed_mps, cmd.roll_rad, cmd.altitude_offset_m) == (phys[0], phys[1], None)
    with pytest.raises(ValueError, match="NaN or inf"):
        policy.act_one(np.array([np.nan, 0, 0, 0, 0, 0], np.float32))


def test_a_policy_is_evaluated_with_the_base_law_it_flies(tmp_path):
    """eval builds its env from the manifest (Policy.env_config): a residual policy from before the
    leader's airspeed feed-forward keeps it off there as in the bridge, one trained with it keeps it."""
    import yaml
    from policy_helpers import tiny_policy

    from formation_bridge.guidance import LEGACY_GAIN_DEFAULTS, GuidanceGains

    old = load_policy(tiny_policy(tmp_path / "old", residual=True))
    assert old.base_gains.leader_airspeed_feedforward == 0.0
    assert old.env_config().action.base_gains == old.base_gains
    path = tmp_path / "old" / "policy.yaml"
    m = yaml.safe_load(path.read_text())
    m["env"]["action"]["base_gains"] = {"leader_airspeed_feedforward": 0.7}
    path.write_text(yaml.safe_dump(m, sort_keys=False))
    new = load_policy(tmp_path / "old")
    assert new.env_config().action.base_gains == new.base_gains == GuidanceGains(
        **{**LEGACY_GAIN_DEFAULTS, "leader_airspeed_feedforward": 0.7})
    assert new.base_gains.clear_by_turning is False and new.base_gains.leader_airspeed_feedforward_fade_s == 0.0
    shipped = load_policy(Path(__file__).resolve().parents[1] / "policies" / "default")
    assert shipped.env_config().action.base_gains == shipped.base_gains
