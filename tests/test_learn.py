"""The learner: paper network shapes, numpy == torch inference, artefact round trip, determinism."""

import numpy as np
import pytest
import torch
import yaml

from formation_bridge.control.policy import load_policy, mlp_manifest_layers, save_policy
from formation_bridge.errors import InputError
from formation_bridge.learning.trainer import Actor, PaperCritic, ReplayBuffer, load_preset, polyak_update, train

TINY = {"train": {"total_steps": 400, "learning_starts": 100, "batch_size": 32, "eval_every_steps": 200,
                  "checkpoint_every_steps": 200, "eval_episodes": 2, "actor_hidden": [16, 16],
                  "critic_hidden": [16, 16], "torch_threads": 1},
        "env": {"episode_steps": 150}}


def test_paper_preset_networks():
    preset = load_preset("paper")
    cfg = preset.train
    actor = Actor(5, 2, cfg.actor_hidden, cfg.actor_output)
    widths = [(layer.in_features, layer.out_features) for layer in actor.layers]
    assert widths == [(5, 256), (256, 400), (400, 400), (400, 400), (400, 400), (400, 2)]
    out = actor(torch.randn(100, 5) * 10)
    assert out.min() > -1 and out.max() < 1  # sigmoid -> (0, 1) -> 2s - 1
    critic = PaperCritic(5, 2)
    assert [(m.in_features, m.out_features) for m in (critic.obs_fc1, critic.obs_fc2, critic.action_fc, critic.q)] == \
        [(5, 256), (256, 400), (2, 400), (400, 1)]
    assert critic(torch.randn(7, 5), torch.randn(7, 2)).shape == (7, 1)
    assert (cfg.actor_lr, cfg.critic_lr, cfg.algorithm, cfg.total_steps, preset.env.episode_steps) == \
        (1e-7, 1e-5, "ddpg", 400_000, 1000)
    assert preset.env.observation == ("rho", "eta_l", "eta_f", "V_l", "V_f")
    assert preset.env.action.airspeed_mps == (2.0, 30.0) and preset.env.action.roll_deg == 45.0


def test_paper_preset_documents_every_open_choice():
    text = (load_preset.__globals__["paths"].presets_dir() / "paper.yaml").read_text()
    for key in ("gamma", "tau", "batch_size", "buffer_size", "exploration", "control_hz", "collision_range_m",
                "lost_range_m", "learning_starts"):
        line = next(ln for ln in text.splitlines() if ln.strip().startswith(key + ":"))
        assert "# open:" in line, f"{key} has no recorded reason"


def _manifest(actor, output):
    layers = mlp_manifest_layers("actor", [actor.layers[0].in_features,
                                           *[layer.out_features for layer in actor.layers]])
    return {"architecture": {"layers": layers, "output": output},
            "observation": {"features": ["rho", "eta_l", "eta_f", "V_l", "V_f"], "offset": [0.0] * 5,
                            "scale": [1.0] * 5},
            "action": {"names": ["airspeed_mps", "roll_rad"], "low": [2.0, -0.785], "high": [30.0, 0.785]},
            "control_hz": 10.0}


@pytest.mark.parametrize("output", ["sigmoid", "tanh"])
def test_numpy_inference_matches_torch(tmp_path, output):
    torch.manual_seed(0)
    actor = Actor(5, 2, (256, 400, 400, 400, 400), output)
    save_policy(tmp_path / "p", _manifest(actor, output), actor.numpy_weights())
    policy = load_policy(tmp_path / "p")
    obs = np.random.default_rng(0).normal(size=(500, 5)).astype(np.float32) * np.array([0.02, 3, 3, 20, 20], np.float32)
    with torch.no_grad():
        expected = actor(torch.from_numpy(obs)).numpy()
    np.testing.assert_allclose(policy.act(obs), expected, atol=1e-5)
    phys = policy.scale(policy.act(obs))
    assert phys[:, 0].min() >= 2.0 and phys[:, 0].max() <= 30.0


def test_artefact_rejects_corruption_and_mismatch(tmp_path):
    actor = Actor(5, 2, (8,), "tanh")
    d = save_policy(tmp_path / "p", _manifest(actor, "tanh"), actor.numpy_weights())
    load_policy(d)
    # corrupted weights
    w = (d / "policy.safetensors").read_bytes()
    (d / "policy.safetensors").write_bytes(w[:40] + b"\x00" * 16 + w[56:])
    with pytest.raises(InputError):
        load_policy(d)
    # a manifest that disagrees with the weights
    d = save_policy(tmp_path / "q", _manifest(actor, "tanh"), actor.numpy_weights())
    m = yaml.safe_load((d / "policy.yaml").read_text())
    m["architecture"]["layers"][0]["outputs"] = 9
    m["architecture"]["layers"][1]["inputs"] = 9
    m.pop("weights_sha256")
    (d / "policy.yaml").write_text(yaml.safe_dump(m))
    with pytest.raises(InputError, match="shape"):
        load_policy(d)
    with pytest.raises(InputError, match="no such policy directory"):
        load_policy(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="missing policy.yaml"):
        load_policy(tmp_path / "empty")


@pytest.mark.parametrize("edit, phrase", [
    (lambda m: m["observation"].update(features=["rho", "eta_l", "bogus", "V_l", "V_f"]), "unknown feature"),
    (lambda m: m["observation"].update(features=["rho", "eta_l", "eta_f"]), "make 3 inputs"),
    (lambda m: m["action"].update(names=["thrust", "roll_rad"]), "airspeed_mps"),
    (lambda m: m.update(observation=["rho"]), "must be a mapping"),
    (lambda m: m["observation"].update(offset=["a"] * 5), r"observation.offset\[0\]: must be a number"),
    (lambda m: m["observation"].update(offset=[float("nan")] * 5), r"observation.offset\[0\]: must be finite"),
    (lambda m: m.update(control_hz=float("inf")), "control_hz: must be finite"),
    (lambda m: m["architecture"]["layers"][0].update(inputs=True), r"layers\[0\].inputs: must be an integer"),
    (lambda m: m["architecture"]["layers"][1].update(inputs=7), r"layers\[1\].inputs: 7 does not match"),
    (lambda m: m["action"].update(low=[2.0, 0.9]), "action: needs low < high"),
])
def test_self_contradicting_manifest_is_refused(tmp_path, edit, phrase):
    actor = Actor(5, 2, (8,), "tanh")
    d = save_policy(tmp_path / "p", _manifest(actor, "tanh"), actor.numpy_weights())
    m = yaml.safe_load((d / "policy.yaml").read_text())
    edit(m)
    (d / "policy.yaml").write_text(yaml.safe_dump(m))
    with pytest.raises(InputError, match=phrase):
        load_policy(d)


def test_loading_executes_no_code(tmp_path):
    actor = Actor(5, 2, (8,), "tanh")
    d = save_policy(tmp_path / "p", _manifest(actor, "tanh"), actor.numpy_weights())
    text = (d / "policy.yaml").read_text()
    (d / "policy.yaml").write_text("!!python/object/apply:os.system ['touch pwned']\n" + text)
    with pytest.raises(InputError):
        load_policy(d)
    assert not (tmp_path / "pwned").exists()


def test_polyak_update():
    p = [torch.ones(3)]
    t = [torch.zeros(3)]
    polyak_update(p, t, 0.25)
    torch.testing.assert_close(t[0], torch.full((3,), 0.25))


def test_replay_buffer_wraps():
    rb = ReplayBuffer(5, 2, 1)
    for k in range(7):
        rb.add(np.full((1, 2), k), np.full((1, 2), k + 1), np.zeros((1, 1)), np.array([k]), np.array([0.0]))
    assert len(rb) == 5
    assert sorted(rb.rewards.tolist()) == [2, 3, 4, 5, 6]


@pytest.mark.slow
@pytest.mark.parametrize("preset_name", ["paper", "default"])
def test_short_training_runs_are_deterministic_and_loadable(tmp_path, preset_name):
    overrides = {"train": dict(TINY["train"]), "env": dict(TINY["env"])}
    if preset_name == "default":
        overrides["train"].update(n_envs=4, random_steps=100, critic_warmup_updates=20)
    preset = load_preset(preset_name, overrides=overrides)
    a = train(preset, tmp_path / "a", seed=3, progress=False)
    b = train(preset, tmp_path / "b", seed=3, progress=False)
    pa, pb = load_policy(a.policy_dir), load_policy(b.policy_dir)
    for (wa, ba, _), (wb, bb, _) in zip(pa._params, pb._params, strict=True):
        np.testing.assert_array_equal(wa, wb)
        np.testing.assert_array_equal(ba, bb)
    assert (tmp_path / "a" / "train" / "returns.png").stat().st_size > 1000
    assert (tmp_path / "a" / "train" / "metrics.csv").read_text().count("\n") > 2
    obs = np.zeros((1, pa.observation_size))
    assert np.all(np.abs(pa.act(obs)) <= 1)


@pytest.mark.slow
def test_resume_continues_from_the_checkpoint(tmp_path):
    preset = load_preset("default", overrides={"train": {**TINY["train"], "n_envs": 2, "random_steps": 50},
                                              "env": TINY["env"]})
    first = load_preset("default", overrides={"train": {**TINY["train"], "n_envs": 2, "random_steps": 50,
                                                        "total_steps": 200}, "env": TINY["env"]})
    train(first, tmp_path / "run", seed=1, progress=False)
    result = train(preset, tmp_path / "run", seed=1, resume=True, progress=False)
    assert result.global_step == 400
    load_policy(tmp_path / "run")


@pytest.mark.slow
def test_sigterm_leaves_a_usable_checkpoint(tmp_path):
    """A run stopped by SIGTERM (or Ctrl-C) writes its checkpoint and a loadable policy, then resumes."""
    import signal
    import subprocess
    import sys
    import time

    cfg = tmp_path / "long.yaml"
    cfg.write_text(yaml.safe_dump({"train": {**TINY["train"], "total_steps": 10_000_000, "eval_every_steps": 10**9,
                                             "checkpoint_every_steps": 10**9}, "env": TINY["env"]}))
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "formation_bridge", "train", "--preset", "paper", "--config",
                             str(cfg), "--out", str(out)], stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while not (out / "train" / "metrics.csv").exists() and time.time() < deadline:
        time.sleep(0.2)
    time.sleep(3.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted" in err
    policy = load_policy(out)
    step = policy.manifest["global_step"]
    assert step > 0
    assert (out / "train" / "checkpoint" / "progress.yaml").is_file()
    # --resume continues from the checkpoint; stop it the same way and check it went further
    proc = subprocess.Popen([sys.executable, "-m", "formation_bridge", "train", "--resume", str(out)],
                            stderr=subprocess.PIPE, text=True)
    time.sleep(8.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert load_policy(out).manifest["global_step"] > step


@pytest.mark.slow
def test_critic_warmup_moves_the_critic_targets_but_not_the_actor(tmp_path):
    from safetensors.numpy import load_file

    base = {**TINY["train"], "n_envs": 2, "random_steps": 0, "critic_warmup_updates": 10**9}
    no_updates = load_preset("default", overrides={"train": {**base, "learning_starts": 400}, "env": TINY["env"]})
    warmup = load_preset("default", overrides={"train": {**base, "learning_starts": 100}, "env": TINY["env"]})
    train(no_updates, tmp_path / "a", seed=2, progress=False)
    train(warmup, tmp_path / "b", seed=2, progress=False)
    a = load_file(str(tmp_path / "a" / "train" / "checkpoint" / "state.safetensors"))
    b = load_file(str(tmp_path / "b" / "train" / "checkpoint" / "state.safetensors"))
    actor = [k for k in a if k.startswith("actor.")]
    assert actor and all(np.array_equal(a[k], b[k]) for k in actor)  # the actor waited
    target = [k for k in a if k.startswith("qf1_target.")]
    assert any(not np.array_equal(a[k], b[k]) for k in target)  # the critic's targets tracked the critic


# -- the anchored actor (TrainConfig.actor_anchor) -----------------------------------------------------


def test_anchor_indices_are_the_set_point_error_features():
    from formation_bridge.learning.trainer import anchor_indices

    features = load_preset("default").env.observation
    idx = anchor_indices(features, 2)
    layout = [n for name in features for n in ([name] * 2 if name == "prev_action" else [name])]
    assert [layout[i] for i in idx] == [n for n in layout if n.startswith("e_")]
    assert {layout[i] for i in idx} == {"e_along_5m", "e_cross_5m", "e_along_m", "e_cross_m", "e_xi"}
    assert anchor_indices(("rho", "eta_l", "prev_action"), 3) == []


@pytest.mark.parametrize("output", ["sigmoid", "tanh"])
def test_an_anchored_actor_is_exactly_zero_at_zero_error_and_numpy_matches_torch(tmp_path, output):
    """Random (not zero) weights: the anchored output is 0 to the last bit wherever the anchored
    entries are 0, whatever the other entries; elsewhere it is a genuine function of them, and the
    numpy policy computes the same as torch."""
    torch.manual_seed(1)
    anchor = [0, 2]
    actor = Actor(5, 2, (32, 32), output, anchor)
    manifest = _manifest(actor, output)
    manifest["architecture"]["anchor_zero"] = anchor
    save_policy(tmp_path / "p", manifest, actor.numpy_weights())
    policy = load_policy(tmp_path / "p")
    rng = np.random.default_rng(1)
    obs = rng.normal(size=(400, 5)).astype(np.float32)
    at_zero = obs.copy()
    at_zero[:, anchor] = 0.0
    with torch.no_grad():
        assert torch.equal(actor(torch.from_numpy(at_zero)), torch.zeros(400, 2))
        expected = actor(torch.from_numpy(obs)).numpy()
    assert np.array_equal(policy.act(at_zero), np.zeros((400, 2)))
    for n in range(1, 40):  # every batch size (BLAS tiles rows by position), and one row as 1-D
        assert np.array_equal(policy.act(at_zero[:n]), np.zeros((n, 2))), n
    assert np.array_equal(policy.act(at_zero[0]), np.zeros(2)) and policy.act(obs[:0]).shape == (0, 2)
    np.testing.assert_allclose(policy.act(obs), expected, atol=1e-5)
    assert np.abs(expected).min(axis=0).max() > 0 and np.abs(expected).mean() > 1e-3  # not zero everywhere
    plain = Actor(5, 2, (32, 32), output)
    plain.load_state_dict(actor.state_dict())
    with torch.no_grad():
        assert torch.abs(plain(torch.from_numpy(at_zero))).mean() > 1e-3  # the anchor is what zeroes it


@pytest.mark.parametrize("bad", [[5], [-1], [0, 0], ["e_xi"], [True], "0"])
def test_a_bad_anchor_in_a_manifest_is_refused(bad):
    from formation_bridge.control.policy import FORMAT, _check_manifest

    actor = Actor(5, 2, (8,), "tanh")
    manifest = {**_manifest(actor, "tanh"), "format": FORMAT}
    _check_manifest(manifest, "test")  # (the manifest is good without it)
    manifest["architecture"]["anchor_zero"] = bad
    with pytest.raises(InputError, match="anchor_zero"):
        _check_manifest(manifest, "test")


def test_an_anchored_residual_trains_into_a_policy_that_is_its_law_at_the_set_point(tmp_path):
    """A short training run with actor_anchor: the artefact records the anchor, and the trained
    policy's correction is exactly 0 wherever the set-point errors are (the applied action is the
    law's), while it is not 0 elsewhere."""
    from formation_bridge.learning.trainer import anchor_indices

    preset = load_preset("default", overrides={"train": {**TINY["train"], "actor_anchor": True, "n_envs": 2,
                                                         "critic_warmup_updates": 20}, "env": TINY["env"]})
    train(preset, tmp_path / "p", seed=0, progress=False)
    policy = load_policy(tmp_path / "p")
    idx = anchor_indices(preset.env.observation, 2)
    assert policy.anchor_zero.tolist() == idx
    obs = np.random.default_rng(2).normal(size=(64, policy.observation_size))
    assert np.abs(policy.act(obs)).max() > 0
    obs[:, idx] = 0.0
    assert np.array_equal(policy.act(obs), np.zeros((64, 2)))


def test_an_anchor_without_set_point_error_features_is_refused_before_anything_is_written(tmp_path, capsys):
    from formation_bridge.commands.cli import main

    config = tmp_path / "anchor.yaml"
    config.write_text("train: {actor_anchor: true}\n")  # the paper's observation has no e_* feature
    with pytest.raises(InputError, match="actor_anchor"):
        load_preset("paper", config)
    assert main(["train", "--preset", "paper", "--config", str(config), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "train.actor_anchor" in err[0], err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("total_steps, evaluated_at", [(400, [200, 400]), (500, [200, 400, 500])])
def test_one_final_evaluation_each_shown_with_an_eta(tmp_path, monkeypatch, total_steps, evaluated_at):
    """The evaluation at the last step is the final one (no second one after it); every evaluation
    shows on the progress bar as it starts, with the run's ETA."""
    import io

    import formation_bridge.learning.trainer as learn

    steps = []
    real = learn.evaluate_controller

    def counting(controller, *args, **kwargs):
        steps.append(controller.__self__.manifest["global_step"])
        return real(controller, *args, **kwargs)

    monkeypatch.setattr(learn, "evaluate_controller", counting)
    preset = load_preset("paper", overrides={"train": {**TINY["train"], "total_steps": total_steps,
                                                       "eval_episodes": 1}, "env": TINY["env"]})
    log = io.StringIO()
    result = train(preset, tmp_path / "run", seed=0, log=log)
    assert steps == evaluated_at
    assert load_policy(result.policy_dir).manifest["metrics"]["eval"]["mean_return"] is not None
    text = log.getvalue()
    assert text.count("evaluating 0%, eta ") == len(evaluated_at), text


@pytest.mark.parametrize("layout", ["checkout", "worktree", "packed"])
def test_git_commit_of_a_checkout_a_linked_worktree_and_packed_refs(tmp_path, monkeypatch, layout):
    from formation_bridge import paths
    from formation_bridge.learning import trainer

    sha = "0123456789abcdef0123456789abcdef01234567"
    common = tmp_path / "main" / ".git"
    (common / "refs" / "heads").mkdir(parents=True)
    if layout == "packed":
        (common / "packed-refs").write_text(f"# pack-refs with: peeled\n{sha} refs/heads/ppo\n")
    else:
        (common / "refs" / "heads" / "ppo").write_text(sha + "\n")
    if layout == "worktree":
        gitdir = common / "worktrees" / "wt"
        gitdir.mkdir(parents=True)
        (gitdir / "HEAD").write_text("ref: refs/heads/ppo\n")
        (gitdir / "commondir").write_text("../..\n")
        root = tmp_path / "wt"
        root.mkdir()
        (root / ".git").write_text(f"gitdir: {gitdir}\n")
    else:
        (common / "HEAD").write_text("ref: refs/heads/ppo\n")
        root = tmp_path / "main"
    monkeypatch.setattr(paths, "project_root", lambda: root)
    assert trainer._git_commit() == sha
    monkeypatch.setattr(paths, "project_root", lambda: tmp_path / "nowhere")
    assert trainer._git_commit() == "unknown"
