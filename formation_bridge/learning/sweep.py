"""Hyper-parameter sweeps on Optuna: a grid (default: the paper's 5 x 5 learning rates) or a search.

Every trial is one :func:`formation_bridge.learning.trainer.train` run of the sweep's preset with the
trial's parameters (dotted keys into the preset, e.g. ``train.actor_lr``) and the sweep's
``overrides`` (e.g. a shorter budget). Trials are coordinated only through an Optuna
storage: a SQLite file by default (local worker processes share it), or any URL Optuna
accepts — point ``--storage`` at a PostgreSQL database and run ``formation-bridge sweep``
with the same config on as many machines as you like. There is no job server of ours.

How a sweep survives interrupts:

- The command is a supervisor: it starts ``--workers`` worker processes and waits. Ctrl-C or
  SIGTERM makes it send SIGTERM to every worker; a worker stops its training at the next step
  and its trial is recorded FAIL (never COMPLETE with a partial score) and its trial directory
  removed. A worker still alive after :data:`STOP_GRACE_S` (or at a second Ctrl-C) is killed
  and its trial failed by the supervisor. The command then exits 130 (SPEC).
- A worker whose supervisor has gone (killed with SIGKILL) stops itself the same way.
- Every running trial sends a heartbeat; a trial left RUNNING by a killed machine is failed
  once its heartbeat is ``2 * heartbeat_s`` old (Optuna's ``fail_stale_trials``).
- A grid is a queue: the command queues (as Optuna trials with fixed parameters, WAITING) every
  grid point that has no finished trial (COMPLETE, or PRUNED for a non-finite score) and none
  RUNNING or WAITING; its workers take queued trials until none is left. A point whose trial
  failed is therefore run again when the sweep is joined again (the same command, on any
  machine). A search runs until ``n_trials`` trials have finished.
"""

from __future__ import annotations

import itertools
import math
import multiprocessing
import multiprocessing.connection
import os
import shutil
import signal
import socket
import sys
import threading
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TextIO

import numpy as np

from formation_bridge import paths
from formation_bridge.config import load_yaml, merge_dicts, require, to_dict
from formation_bridge.errors import InputError

OBJECTIVES = {
    "mean_return_last_10": "maximize",
    "eval_return": "maximize",
    "eval_success_rate": "maximize",
    "eval_range_rms_m": "minimize",
    "eval_azimuth_rms_deg": "minimize",
}
STOP_GRACE_S = 30.0
"""After Ctrl-C/SIGTERM, how long the supervisor waits for its workers to stop before killing them."""
EXIT_INTERRUPTED = 130


@dataclass(frozen=True)
class SearchParam:
    low: float
    high: float
    log: bool = False

    def __post_init__(self) -> None:
        require(self.low < self.high, "low", f"needs low < high (got {self.low}, {self.high})")
        require(not self.log or self.low > 0, "low", "a log range needs low > 0")


@dataclass(frozen=True)
class SweepConfig:
    preset: str = "paper"
    study_name: str = "paper-lr-grid"
    objective: Literal["mean_return_last_10", "eval_return", "eval_success_rate", "eval_range_rms_m",
                       "eval_azimuth_rms_deg"] = "mean_return_last_10"
    """What a trial scores; the paper ranks its grid by the final training reward."""
    grid: dict[str, tuple[float, ...]] = field(default_factory=lambda: {
        "train.actor_lr": (1e-6, 1e-7, 1e-8, 1e-9, 1e-10),
        "train.critic_lr": (1e-6, 1e-7, 1e-8, 1e-9, 1e-10)})
    """Dotted preset key -> values; every combination is one grid point, trained once."""
    search: dict[str, SearchParam] = field(default_factory=dict)
    """Dotted preset key -> range, searched with TPE for ``n_trials`` trials (instead of a grid)."""
    n_trials: int = 25
    overrides: dict[str, Any] = field(default_factory=dict)
    """Partial preset applied to every trial, e.g. {train: {total_steps: 20000}}."""
    seed: int = 0
    heartbeat_s: int = 30
    """Seconds between a running trial's heartbeats. A trial still RUNNING with a heartbeat older
    than twice this (its worker or machine was killed) is failed, and its grid point run again."""

    def __post_init__(self) -> None:
        require(bool(self.grid) != bool(self.search), "grid", "give a grid or a search, not both")
        for key in (*self.grid, *self.search):
            require(key.startswith(("train.", "env.")) and key.count(".") >= 1, key,
                    "parameters are dotted preset keys such as train.actor_lr")
        for key, values in self.grid.items():
            require(len(values) >= 1, key, "needs at least one value")
        require(self.n_trials >= 1, "n_trials", "must be >= 1")
        require(self.heartbeat_s >= 1, "heartbeat_s", "must be >= 1")


def _nested(dotted: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in dotted.items():
        node = out
        parts = key.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = value
    return out


def default_storage(config: SweepConfig) -> str:
    folder = paths.runs_dir() / "sweeps"
    folder.mkdir(parents=True, exist_ok=True)
    return f"sqlite:///{folder / (config.study_name + '.db')}"


def open_storage(url: str, heartbeat_s: int):
    """The Optuna database at ``url``, with trial heartbeats; InputError (one line) if it cannot be opened."""
    import optuna

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            return optuna.storages.RDBStorage(url, heartbeat_interval=heartbeat_s, grace_period=2 * heartbeat_s,
                                              heartbeat_stale_trial_callback=_remove_trial_dir)
    except Exception as err:  # SQLAlchemy's: an unknown scheme, a missing driver, an unreachable database
        text = str(err).strip().splitlines()
        raise InputError(f"cannot open the Optuna storage ({text[0] if text else err.__class__.__name__})",
                         source=url) from None


def _remove_trial_dir(study, trial) -> None:
    """A failed trial leaves no half-trained policy behind: its grid point is trained again."""
    trial_dir = trial.user_attrs.get("trial_dir")
    if trial_dir:
        shutil.rmtree(trial_dir, ignore_errors=True)


def _say(text: str, log: TextIO | None = None) -> None:
    """One progress line on stderr (a single write: lines of parallel workers do not mix)."""
    stream = log or sys.stderr
    stream.write(f"sweep: {text}\n")
    stream.flush()


def _duration(seconds: float) -> str:
    s = int(round(seconds))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


def _format_params(params: dict[str, Any]) -> str:
    return ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in params.items())


def _score(metrics: dict[str, Any], objective: str) -> float:
    if objective == "mean_return_last_10":
        value = metrics.get("mean_return_last_10")
    else:
        ev = (metrics.get("eval") or {})
        key = objective[len("eval_"):]
        value = ev.get("mean_return") if key == "return" else (ev.get("overall") or {}).get(key)
    return float("nan") if value is None else float(value)


# -- the state of a study ----------------------------------------------------------------------------


def _trial_params(trial) -> dict[str, Any]:
    """A trial's parameters, also while it waits in the queue (Optuna keeps those as fixed_params)."""
    return trial.system_attrs.get("fixed_params") or trial.params


def _grid_points(config: SweepConfig) -> list[dict[str, Any]]:
    keys = list(config.grid)
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*config.grid.values())]


def _grid_todo(study, config: SweepConfig) -> list[dict[str, Any]]:
    """The grid points with no finished trial (COMPLETE or PRUNED) and none RUNNING or WAITING."""
    import optuna

    states = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED,
              optuna.trial.TrialState.RUNNING, optuna.trial.TrialState.WAITING)
    keys = list(config.grid)
    claimed = {tuple(_trial_params(t).get(k) for k in keys) for t in study.get_trials(deepcopy=False, states=states)}
    return [p for p in _grid_points(config) if tuple(p[k] for k in keys) not in claimed]


def _finished(study) -> list:
    import optuna

    return study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,
                                                    optuna.trial.TrialState.PRUNED))


def _progress(study, config: SweepConfig) -> tuple[int, int]:
    """(done, total): grid points with a finished trial, or finished search trials."""
    if config.search:
        return len(_finished(study)), config.n_trials
    keys = list(config.grid)
    done = {tuple(_trial_params(t).get(k) for k in keys) for t in _finished(study)}
    points = _grid_points(config)
    return sum(tuple(p[k] for k in keys) in done for p in points), len(points)


# -- a worker process ----------------------------------------------------------------------------------


def _suggest(trial, config: SweepConfig) -> dict[str, Any]:
    if config.grid:  # the trial was queued with fixed parameters: these return them
        return {k: trial.suggest_categorical(k, list(v)) for k, v in config.grid.items()}
    return {k: trial.suggest_float(k, p.low, p.high, log=p.log) for k, p in config.search.items()}


def _trial_preset(config: SweepConfig, params: dict[str, Any]):
    from formation_bridge.learning.trainer import load_preset

    return load_preset(config.preset, overrides=merge_dicts(dict(config.overrides), _nested(params)))


def _objective_fn(config: SweepConfig, out_dir: Path):
    import optuna

    from formation_bridge.control.policy import load_policy
    from formation_bridge.learning.trainer import train

    def objective(trial: optuna.Trial) -> float:
        params = _suggest(trial, config)
        trial_dir = out_dir / f"trial-{trial.number:04d}"
        trial.set_user_attr("trial_dir", str(trial_dir))
        trial.set_user_attr("worker", _worker_id(os.getpid()))
        _say(f"trial {trial.number} started: {_format_params(params)}")
        try:
            result = train(_trial_preset(config, params), trial_dir, seed=config.seed, progress=False)
            if result.interrupted:
                raise KeyboardInterrupt
        except KeyboardInterrupt:  # a stop in the training loop or around it (its final evaluation)
            _ignore_stop_signals()  # first: the supervisor's SIGTERM may follow Ctrl-C while this one cleans up
            shutil.rmtree(trial_dir, ignore_errors=True)
            raise  # Optuna records the trial FAIL: a partial run is never scored
        metrics = load_policy(result.policy_dir).manifest.get("metrics", {})
        value = _score(metrics, config.objective)
        trial.set_user_attr("policy_dir", str(result.policy_dir))
        trial.set_user_attr("train_wall_s", result.wall_s)
        if not math.isfinite(value):
            raise optuna.TrialPruned(f"objective {config.objective} is not finite")
        return value

    return objective


def _report_fn(config: SweepConfig):
    """An Optuna callback: after each finished trial, one line with its score and the sweep's ETA."""
    import optuna

    def report(study, trial) -> None:
        done, total = _progress(study, config)
        walls = [(t.datetime_complete - t.datetime_start).total_seconds() for t in _finished(study)
                 if t.datetime_start and t.datetime_complete]
        # the trials running now approximate the workers of every machine on the study (+ this one)
        workers = 1 + len(study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)))
        eta = f", ETA {_duration((total - done) * float(np.mean(walls)) / workers)}" if walls and done < total else ""
        score = f"value {trial.value:.6g}" if trial.state == optuna.trial.TrialState.COMPLETE else "not finite"
        took = (trial.datetime_complete - trial.datetime_start).total_seconds()
        _say(f"trial {trial.number} {trial.state.name}: {score} ({_format_params(trial.params)}) in "
             f"{_duration(took)}; {done} of {total} done{eta}")

    return report


def _worker_id(pid: int) -> str:
    return f"{socket.gethostname()}:{pid}"


def _raise_interrupt(signum, frame) -> None:
    """The first SIGINT/SIGTERM stops the worker; any later one is ignored, so none lands in its exit."""
    _ignore_stop_signals()
    raise KeyboardInterrupt


def _ignore_stop_signals() -> None:
    # a handler that does nothing, not SIG_IGN: a signal already caught but not yet handled would
    # then end in Python's "OSError: Signal 15 ignored due to race condition"
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _already_stopping)


def _already_stopping(signum, frame) -> None:
    """The handler of a worker that is stopping already: a later signal changes nothing."""


def _stop_when_orphaned(supervisor_pid: int) -> None:
    """Stop this worker (as SIGTERM does) once its supervisor is gone, e.g. killed with SIGKILL."""

    def watch() -> None:
        while os.getppid() == supervisor_pid:
            time.sleep(1.0)
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=watch, name="supervisor-watch", daemon=True).start()


def _worker(config: SweepConfig, storage_url: str, out_dir: str, supervisor_pid: int) -> None:
    """A worker process: trains grid points (or search trials) until none is left.

    Exit code 0 when done, 130 when stopped by SIGINT/SIGTERM (its trial recorded FAIL), 1 when a
    trial failed (one line on stderr)."""
    signal.signal(signal.SIGINT, _raise_interrupt)
    signal.signal(signal.SIGTERM, _raise_interrupt)  # inside train() its own handler stops at the next step
    _stop_when_orphaned(supervisor_pid)
    code = 0
    try:
        _work(config, storage_url, Path(out_dir))
    except KeyboardInterrupt:
        _ignore_stop_signals()
        code = EXIT_INTERRUPTED
    except Exception as err:  # the trial is recorded FAIL by Optuna; the supervisor reports the exit code
        sys.stderr.write(f"sweep worker {os.getpid()}: failed: {err.__class__.__name__}: {err}\n")
        code = 1
    raise SystemExit(code)


def _work(config: SweepConfig, storage_url: str, out_dir: Path) -> None:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.ERROR)  # not its traceback of each interrupted trial
    study = optuna.load_study(study_name=config.study_name, storage=open_storage(storage_url, config.heartbeat_s),
                              sampler=_sampler(config))
    objective, report = _objective_fn(config, out_dir), _report_fn(config)
    if config.search:
        while len(_finished(study)) < config.n_trials:
            study.optimize(objective, n_trials=1, callbacks=[report])
        return
    while study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.WAITING,)):
        study.optimize(objective, n_trials=1, callbacks=[report])  # takes the oldest queued grid point


def _sampler(config: SweepConfig):
    import optuna

    if config.grid:
        # Every grid trial is queued with fixed parameters (run_sweep); the sampler only picks for a
        # trial that found the queue emptied by another worker an instant earlier (a grid value).
        return optuna.samplers.RandomSampler()
    return optuna.samplers.TPESampler(seed=config.seed)


# -- the supervisor ------------------------------------------------------------------------------------


def run_sweep(config: SweepConfig, storage: str | None = None, workers: int = 1,
              out_dir: str | Path | None = None, log: TextIO | None = None) -> dict[str, Any]:
    """Run (or join) the sweep in ``workers`` worker processes; returns the ranked trials of the
    whole study. Raises KeyboardInterrupt after a clean stop on SIGINT/SIGTERM (module docstring)."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    url = storage or default_storage(config)
    out = Path(out_dir) if out_dir else paths.runs_dir() / "sweeps" / config.study_name
    rdb = open_storage(url, config.heartbeat_s)
    try:
        study = optuna.create_study(study_name=config.study_name, storage=rdb, direction=OBJECTIVES[config.objective],
                                    load_if_exists=True)
    except ValueError as err:
        raise InputError(f"cannot open the study {config.study_name!r} ({err})", source=url) from None
    first = _grid_points(config)[0] if config.grid else {k: p.low for k, p in config.search.items()}
    _trial_preset(config, first)  # a bad preset or override: exit 2 before any worker starts
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        optuna.storages.fail_stale_trials(study)  # trials a killed run left RUNNING
    if config.grid:
        for point in _grid_todo(study, config):
            study.enqueue_trial(point)
    done, total = _progress(study, config)
    if config.grid:  # no more workers than queued points
        workers = min(workers, len(study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.WAITING,))))
    out.mkdir(parents=True, exist_ok=True)
    _say(f"study {config.study_name} on {url}: {done} of {total} {'grid points' if config.grid else 'trials'} "
         f"done; {workers} worker(s), trials in {out}; Ctrl-C stops them (unfinished trials are run again when "
         "the same command is run again)", log)
    if done < total and workers > 0:
        _run_workers(config, url, out, workers, rdb, log)
    return summarise(optuna.load_study(study_name=config.study_name, storage=rdb), config, out)


def _run_workers(config: SweepConfig, url: str, out: Path, workers: int, rdb, log: TextIO | None) -> None:
    import optuna

    study = optuna.load_study(study_name=config.study_name, storage=rdb)
    ctx = multiprocessing.get_context("spawn")
    stop: list[int] = []

    def on_signal(signum, frame) -> None:
        stop.append(signum)

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    procs: list[multiprocessing.process.BaseProcess] = []
    try:
        for _ in range(workers):
            if stop:
                break
            p = ctx.Process(target=_worker, args=(config, url, str(out), os.getpid()), name="sweep-worker")
            p.start()
            procs.append(p)
        while not stop and any(p.is_alive() for p in procs):
            multiprocessing.connection.wait([p.sentinel for p in procs], timeout=0.5)
        if stop:
            _stop_workers(procs, stop, log)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    killed = _fail_trials_of(study, rdb, procs)
    codes = [p.exitcode for p in procs]
    if stop or EXIT_INTERRUPTED in codes:
        failed = [t.number for t in study.get_trials(deepcopy=False)
                  if t.state.name == "FAIL" and t.user_attrs.get("worker") in {_worker_id(p.pid) for p in procs}]
        what = f"trial(s) {', '.join(map(str, failed))} recorded FAIL" if failed else "no trial was running"
        _say(f"interrupted: {what}{' (workers killed)' if killed else ''}; the same command runs what did not "
             "finish", log)
        raise KeyboardInterrupt
    bad = [c for c in codes if c]
    if bad:
        raise RuntimeError(f"{len(bad)} sweep worker(s) failed (exit codes {bad})")


def _stop_workers(procs: list, stop: list[int], log: TextIO | None) -> None:
    """SIGTERM every worker; SIGKILL those still alive after STOP_GRACE_S or at the next signal."""
    alive = [p for p in procs if p.is_alive()]
    if not alive:
        return
    _say(f"stopping {len(alive)} worker(s) (Ctrl-C again to kill them at once)", log)
    for p in alive:
        p.terminate()
    signals_seen, deadline = len(stop), time.monotonic() + STOP_GRACE_S
    while any(p.is_alive() for p in alive) and time.monotonic() < deadline and len(stop) == signals_seen:
        multiprocessing.connection.wait([p.sentinel for p in alive], timeout=0.2)
    for p in alive:
        if p.is_alive():
            p.kill()
        p.join()


def _fail_trials_of(study, rdb, procs: list) -> bool:
    """Record FAIL the trials the given (ended) workers left RUNNING (they were killed); whether any."""
    import optuna

    ours = {_worker_id(p.pid) for p in procs}
    left = [t for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,))
            if t.user_attrs.get("worker") in ours]
    for t in left:
        try:
            trial_id = rdb.get_trial_id_from_study_id_trial_number(rdb.get_study_id_from_name(study.study_name),
                                                                   t.number)
            rdb.set_trial_state_values(trial_id, state=optuna.trial.TrialState.FAIL)
        except optuna.exceptions.UpdateFinishedTrialError:
            continue
        _remove_trial_dir(study, t)
    return bool(left)


def summarise(study, config: SweepConfig, out: Path) -> dict[str, Any]:
    import optuna

    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    reverse = OBJECTIVES[config.objective] == "maximize"
    done.sort(key=lambda t: t.value, reverse=reverse)
    trials = [{"rank": i + 1, "number": t.number, "params": t.params, "value": t.value,
               "policy_dir": t.user_attrs.get("policy_dir"), "train_wall_s": t.user_attrs.get("train_wall_s")}
              for i, t in enumerate(done)]
    result = {"study": config.study_name, "objective": config.objective,
              "direction": OBJECTIVES[config.objective], "trials": trials,
              "failed_or_pruned": len(study.trials) - len(done), "config": to_dict(config)}
    if config.grid and len(config.grid) == 2 and done:
        result["heatmap"] = str(plot_heatmap(config, done, out / "heatmap.png"))
    return result


def plot_heatmap(config: SweepConfig, trials, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    (kx, xs), (ky, ys) = list(config.grid.items())
    grid = np.full((len(ys), len(xs)), np.nan)
    for t in trials:
        grid[ys.index(t.params[ky]), xs.index(t.params[kx])] = t.value
    fig, ax = plt.subplots(figsize=(6, 5), dpi=110)
    im = ax.imshow(grid, cmap="viridis" if OBJECTIVES[config.objective] == "maximize" else "viridis_r")
    ax.set_xticks(range(len(xs)), [f"{x:g}" for x in xs])
    ax.set_yticks(range(len(ys)), [f"{y:g}" for y in ys])
    ax.set_xlabel(kx)
    ax.set_ylabel(ky)
    for i in range(len(ys)):
        for j in range(len(xs)):
            if np.isfinite(grid[i, j]):
                ax.text(j, i, f"{grid[i, j]:.3g}", ha="center", va="center", color="w", fontsize=8)
    fig.colorbar(im, ax=ax, label=config.objective)
    ax.set_title(config.study_name)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def format_ranking(result: dict[str, Any], top: int = 25) -> str:
    lines = [f"study {result['study']}: {len(result['trials'])} trials complete, objective {result['objective']} "
             f"({result['direction']})", f"{'rank':>4}  {'value':>12}  params"]
    for t in result["trials"][:top]:
        params = ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in t["params"].items())
        lines.append(f"{t['rank']:>4}  {t['value']:>12.5g}  {params}")
    if "heatmap" in result:
        lines.append(f"heat map: {result['heatmap']}")
    return "\n".join(lines)


def load_sweep_config(path: str | Path | None) -> SweepConfig:
    if path is None:
        return SweepConfig()
    return load_yaml(SweepConfig, path)

