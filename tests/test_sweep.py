"""A tiny sweep on SQLite: every grid point is trained once, ranked, and drawn; interrupts
(real signals to the real command and its worker processes) lose nothing."""

import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

from formation_bridge.learning.sweep import SweepConfig, _trial_params, load_sweep_config, run_sweep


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
                           "--storage", storage, "--json"], capture_output=True, text=True, timeout=300,
                          cwd=tmp_path)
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


def test_bad_storage_url_is_one_line_exit_2(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "formation_bridge", "sweep", "--storage", "bogus://nothing"],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == [proc.stderr.strip()] and "bogus://nothing" in proc.stderr
    assert not (tmp_path / "runs").exists()


# -- interrupts: real signals to the command and its workers ---------------------------------------

POINTS = [(1e-3, 1e-3), (1e-4, 1e-3)]


def _sweep_config(tmp_path: Path, total_steps: int) -> Path:
    """A two-point grid on a tiny net; ``total_steps`` sets how long a trial trains."""
    path = tmp_path / f"sweep-{total_steps}.yaml"
    path.write_text(yaml.safe_dump({
        "preset": "paper", "study_name": "tiny", "objective": "eval_return", "heartbeat_s": 1,
        "grid": {"train.actor_lr": [1e-3, 1e-4], "train.critic_lr": [1e-3]},
        "overrides": {"train": {"total_steps": total_steps, "learning_starts": 64, "batch_size": 16,
                                "actor_hidden": [8], "eval_every_steps": total_steps,
                                "checkpoint_every_steps": total_steps, "eval_episodes": 1, "torch_threads": 1},
                      "env": {"episode_steps": 100}}}))
    return path


class _Sweep:
    """``formation-bridge sweep --workers 2`` in a process group of its own, its stderr read line by line."""

    def __init__(self, tmp_path: Path, config: Path) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "formation_bridge", "sweep", "--config", str(config), "--storage",
             f"sqlite:///{tmp_path / 'tiny.db'}", "--workers", "2"],
            cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
        self.lines: list[str] = []
        self._queue: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stderr:
            self._queue.put(line)

    def wait_for(self, text: str, count: int, timeout: float = 300.0) -> None:
        deadline = time.monotonic() + timeout
        while sum(text in line for line in self.lines) < count:
            assert self.proc.poll() is None, "".join(self.lines)
            try:
                self.lines.append(self._queue.get(timeout=max(0.1, deadline - time.monotonic())))
            except queue.Empty:
                pytest.fail(f"no {count} lines with {text!r} in {timeout} s:\n{''.join(self.lines)}")

    def finish(self, timeout: float = 120.0) -> int:
        rc = self.proc.wait(timeout=timeout)
        time.sleep(0.2)
        while not self._queue.empty():
            self.lines.append(self._queue.get())
        return rc

    def group(self) -> list[int]:
        """Live processes of the command's process group (its workers, multiprocessing's helpers)."""
        alive = []
        for entry in Path("/proc").iterdir():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except (OSError, IndexError):
                continue
            if entry.name.isdigit() and int(fields[2]) == self.proc.pid and fields[0] != "Z":
                alive.append(int(entry.name))
        return alive

    def assert_no_process_left(self) -> None:
        deadline = time.monotonic() + 10.0
        while self.group() and time.monotonic() < deadline:
            time.sleep(0.2)
        left = self.group()
        if left:
            os.killpg(self.proc.pid, signal.SIGKILL)
        assert not left, f"processes left behind: {left}"

    def kill(self) -> None:
        if self.group():
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(timeout=30)


def _trials(tmp_path: Path):
    import optuna

    return optuna.load_study(study_name="tiny", storage=f"sqlite:///{tmp_path / 'tiny.db'}").trials


def _point(trial) -> tuple[float, float]:
    return trial.params["train.actor_lr"], trial.params["train.critic_lr"]


def _assert_every_point_trained_in_full(tmp_path: Path, total_steps: int) -> None:
    from formation_bridge.control.policy import load_policy

    complete = [t for t in _trials(tmp_path) if t.state.name == "COMPLETE"]
    assert sorted(_point(t) for t in complete) == sorted(POINTS)
    for t in complete:  # a COMPLETE trial's score is of a finished training run
        assert load_policy(t.user_attrs["policy_dir"]).manifest["global_step"] == total_steps


@pytest.mark.slow
def test_ctrl_c_and_sigterm_stop_every_worker_and_record_fail(tmp_path):
    long = _sweep_config(tmp_path, total_steps=10**7)  # never finishes in this test
    # Ctrl-C at a terminal: SIGINT to the whole process group, while both workers train
    sweep = _Sweep(tmp_path, long)
    try:
        sweep.wait_for("started:", 2)
        time.sleep(1.0)
        os.killpg(sweep.proc.pid, signal.SIGINT)
        assert sweep.finish() == 130, "".join(sweep.lines)
        sweep.assert_no_process_left()
    finally:
        sweep.kill()
    trials = _trials(tmp_path)
    # every point was claimed; one a worker had not started yet stays WAITING (when Optuna hands a racing
    # worker a sampled point instead of the queued one), and none is ever COMPLETE with a partial score
    assert {tuple(_trial_params(t).values()) for t in trials} == set(POINTS)
    assert "FAIL" in {t.state.name for t in trials} and {t.state.name for t in trials} <= {"FAIL", "WAITING"}
    assert not any(Path(t.user_attrs["trial_dir"]).exists() for t in trials if "trial_dir" in t.user_attrs)
    text = "".join(sweep.lines)
    assert "Traceback" not in text and "recorded FAIL" in text
    n_first = len(trials)

    # SIGTERM to the command alone (a batch scheduler): it stops its workers itself
    sweep = _Sweep(tmp_path, long)
    try:
        sweep.wait_for("started:", 2)
        time.sleep(1.0)
        sweep.proc.send_signal(signal.SIGTERM)
        assert sweep.finish() == 130, "".join(sweep.lines)
        sweep.assert_no_process_left()
    finally:
        sweep.kill()
    trials = _trials(tmp_path)
    # every failed point was queued and run again (one still WAITING stays queued: the next run takes it)
    assert {t.state.name for t in trials} <= {"FAIL", "WAITING"}, trials
    again = {tuple(_trial_params(t).values()) for t in trials[n_first:]}
    waiting = {tuple(_trial_params(t).values()) for t in trials if t.state.name == "WAITING"}
    assert len(trials) > n_first and again | waiting == set(POINTS), trials
    assert "Traceback" not in "".join(sweep.lines)


@pytest.mark.slow
def test_a_killed_sweep_is_rerun_when_joined_again(tmp_path):
    sweep = _Sweep(tmp_path, _sweep_config(tmp_path, total_steps=10**7))
    try:
        sweep.wait_for("started:", 2)
    finally:
        sweep.kill()  # SIGKILL to every process: nothing can clean up
    left = _trials(tmp_path)
    # (a grid point the storage had handed out but no worker had started yet stays WAITING)
    assert {t.state.name for t in left} <= {"RUNNING", "WAITING"}, [t.state.name for t in left]
    killed = [t for t in left if t.state.name == "RUNNING"]
    assert killed
    time.sleep(2.5)  # the killed trials' heartbeats are older than their grace period (2 x heartbeat_s)

    # joined again (with a shorter budget, to keep the test short: the study and its grid are the same)
    sweep = _Sweep(tmp_path, _sweep_config(tmp_path, total_steps=300))
    try:
        rc = sweep.finish(timeout=600)
        assert rc == 0, "".join(sweep.lines)
    finally:
        sweep.kill()
    by_number = {t.number: t for t in _trials(tmp_path)}
    assert all(by_number[t.number].state.name == "FAIL" for t in killed)
    assert not any(Path(t.user_attrs["trial_dir"]).exists() for t in killed)
    _assert_every_point_trained_in_full(tmp_path, total_steps=300)
    text = "".join(sweep.lines)
    assert "2 of 2 done" in text and "ETA" in text  # the per-trial progress lines
