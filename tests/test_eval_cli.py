"""`formation-bridge eval` end to end on a tiny trained policy (SPEC JSON), and its bad-input paths."""

import json
import subprocess
import sys

import pytest

from formation_bridge.learning.trainer import load_preset, train

TINY = {"train": {"total_steps": 300, "learning_starts": 100, "batch_size": 32, "eval_every_steps": 300,
                  "checkpoint_every_steps": 300, "eval_episodes": 1, "actor_hidden": [16],
                  "critic_hidden": [16], "torch_threads": 1, "n_envs": 2, "random_steps": 100},
        "env": {"episode_steps": 100}}

KEYS = {"scenario", "episodes", "success_rate", "range_rms_m", "azimuth_rms_deg", "elevation_rms_deg", "range_max_m",
        "settling_time_s", "overshoot_pct", "control_effort", "policy_step_us"}


@pytest.fixture(scope="module")
def policy_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("pol") / "p"
    train(load_preset("default", overrides=TINY), out, seed=0, progress=False)
    return out


def _eval(*args):
    return subprocess.run([sys.executable, "-m", "formation_bridge", "eval", *args], capture_output=True, text=True,
                          timeout=600)


@pytest.mark.slow
def test_eval_json_follows_the_spec(policy_dir):
    proc = _eval("--policy", str(policy_dir), "--scenario", "circle_paper", "figure8", "--episodes", "2",
                 "--noise", "lidar", "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert [s["scenario"] for s in out["scenarios"]] == ["circle_paper", "figure8"]
    for entry in out["scenarios"]:
        assert KEYS <= set(entry)
        assert entry["episodes"] == 2
        assert set(entry["control_effort"]) == {"roll_deg", "airspeed_mps"}
        assert set(entry["post_settle"]) == {"range_rms_m", "azimuth_rms_deg", "elevation_rms_deg"}
    assert KEYS - {"scenario"} <= set(out["overall"])
    assert out["overall"]["episodes"] == 4
    assert out["overall"]["policy_step_us"] > 0
    assert "success" in proc.stderr  # the human table went to stderr


@pytest.mark.slow
def test_eval_is_deterministic(policy_dir):
    a = _eval("--policy", str(policy_dir), "--episodes", "2", "--seed", "5", "--json")
    b = _eval("--policy", str(policy_dir), "--episodes", "2", "--seed", "5", "--json")
    ja, jb = json.loads(a.stdout), json.loads(b.stdout)
    for j in (ja, jb):  # wall-clock timing is the one field allowed to differ
        for e in [*j["scenarios"], j["overall"]]:
            e.pop("policy_step_us")
    assert ja == jb


@pytest.mark.slow
def test_a_policy_is_scored_behind_the_scenarios_own_sensor(policy_dir):
    """Without --noise a scenario's own sensor applies (circle_paper's is `paper`), not the one the
    policy trained behind (the default preset's `estimate`): as `sim` and the bridge fly it."""
    def scored(*extra):
        proc = _eval("--policy", str(policy_dir), "--scenario", "circle_paper", "--episodes", "2", "--json", *extra)
        assert proc.returncode == 0, proc.stderr
        entries = json.loads(proc.stdout)["scenarios"]
        for e in entries:
            e.pop("policy_step_us")
        return entries

    own = scored()
    assert own == scored("--noise", "paper")
    assert own != scored("--noise", "estimate")


@pytest.mark.parametrize("args, phrase", [
    (["--policy", "/nonexistent"], "no such policy directory"),
    (["--policy", ".", "--scenario", "nowhere"], ""),
])
def test_eval_bad_input_exits_2(args, phrase):
    proc = _eval(*args)
    assert proc.returncode == 2, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert phrase in proc.stderr


@pytest.mark.slow
def test_eval_unknown_scenario_and_noise(policy_dir):
    for args in (["--scenario", "nowhere"], ["--noise", "sonar"]):
        proc = _eval("--policy", str(policy_dir), *args)
        assert proc.returncode == 2, proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_baseline_holds_the_paper_circle():
    proc = _eval("--controller", "baseline", "--scenario", "circle_paper", "--episodes", "4", "--noise", "none",
                 "--json")
    assert proc.returncode == 0, proc.stderr
    e = json.loads(proc.stdout)["scenarios"][0]
    # a steady circle with exact sensing: the virtual-point law settles and holds the band
    assert e["success_rate"] == 1.0
    assert e["range_rms_m"] < 0.1 and e["azimuth_rms_deg"] < 0.2


def test_random_manoeuvres_are_named_random_not_after_the_base_scenario():
    """A training preset's evaluation lists "random" among its scenarios: its entries say so (they
    were named after the env's base scenario, circle_paper, whose set-point they share)."""
    import numpy as np

    from formation_bridge.learning.env import EnvConfig
    from formation_bridge.learning.evaluate import evaluate_controller

    result = evaluate_controller(lambda obs: np.zeros((len(obs), 2)), EnvConfig(observation=("e_r",)),
                                 scenarios=("circle_paper", "random"), episodes=1, episode_steps=20)
    assert [e["scenario"] for e in result["scenarios"]] == ["circle_paper", "random"]
