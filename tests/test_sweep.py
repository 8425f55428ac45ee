"""A tiny sweep on SQLite: every grid point is trained once, ranked, and drawn."""

import json
import subprocess
import sys

import pytest
import yaml

from formation_bridge.learning.sweep import SweepConfig, load_sweep_config, run_sweep


def test_default_is_the_papers_grid():
    cfg = SweepConfig()
    assert cfg.preset == "paper"
    assert cfg.grid["train.actor_lr"] == cfg.grid["train.critic_lr"] == (1e-6, 1e-7, 1e-8, 1e-9, 1e-10)


@pytest.mark.slow
def test_tiny_grid_on_sqlite(tmp_path):
    cfg_path = tmp_path / "sweep.yaml"
    cfg_path.write_text(yaml.safe_dump({
        "preset": "paper", "study_name": "tiny", "objective": "eval_return",
        "grid": {"train.actor_lr": [1e-3, 1e-4], "train.critic_lr": [1e-3]},
        "overrides": {"train": {"total_steps": 200, "learning_starts": 64, "batch_size": 16,
                                "actor_hidden": [8], "eval_every_steps": 200, "checkpoint_every_steps": 200,
                                "eval_episodes": 1, "torch_threads": 1},
                      "env": {"episode_steps": 100}},
    }))
    cfg = load_sweep_config(cfg_path)
    storage = f"sqlite:///{tmp_path / 'tiny.db'}"
    result = run_sweep(cfg, storage=storage, workers=2, out_dir=tmp_path / "out")
    # two workers race on a two-point grid: each point is trained (Optuna may duplicate one under the race)
    assert {t["params"]["train.actor_lr"] for t in result["trials"]} == {1e-4, 1e-3}
    n_done = len(result["trials"])
    values = [t["value"] for t in result["trials"]]
    assert values == sorted(values, reverse=True)
    assert (tmp_path / "out" / "heatmap.png").stat().st_size > 1000
    # joining the finished study adds nothing and reports the same ranking (through the CLI, --json)
    proc = subprocess.run([sys.executable, "-m", "formation_bridge", "sweep", "--config", str(cfg_path),
                           "--storage", storage, "--json"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert len(json.loads(proc.stdout)["trials"]) == n_done


def test_bad_sweep_config(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump({"grid": {"actor_lr": [1e-3]}}))
    proc = subprocess.run([sys.executable, "-m", "formation_bridge", "sweep", "--config", str(p)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "grid.actor_lr" in proc.stderr or "actor_lr" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
