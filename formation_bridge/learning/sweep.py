"""Hyper-parameter sweeps on Optuna: a grid (default: the paper's 5 x 5 learning rates) or a search.

Every trial is one :func:`formation_bridge.learning.trainer.train` run of the sweep's preset with the
trial's parameters (dotted keys into the preset, e.g. ``train.actor_lr``) and the sweep's
``overrides`` (e.g. a shorter budget). Trials are coordinated only through an Optuna
storage: a SQLite file by default (local worker processes share it), or any URL Optuna
accepts — point ``--storage`` at a PostgreSQL database and run ``formation-bridge sweep``
with the same config on as many machines as you like. There is no job server of ours.
"""

from __future__ import annotations

import itertools
import math
import multiprocessing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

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
    """Dotted preset key -> values; every combination is one trial (Optuna GridSampler)."""
    search: dict[str, SearchParam] = field(default_factory=dict)
    """Dotted preset key -> range, searched with TPE for ``n_trials`` trials (instead of a grid)."""
    n_trials: int = 25
    overrides: dict[str, Any] = field(default_factory=dict)
    """Partial preset applied to every trial, e.g. {train: {total_steps: 20000}}."""
    seed: int = 0

    def __post_init__(self) -> None:
        require(bool(self.grid) != bool(self.search), "grid", "give a grid or a search, not both")
        for key in (*self.grid, *self.search):
            require(key.startswith(("train.", "env.")) and key.count(".") >= 1, key,
                    "parameters are dotted preset keys such as train.actor_lr")
        for key, values in self.grid.items():
            require(len(values) >= 1, key, "needs at least one value")
        require(self.n_trials >= 1, "n_trials", "must be >= 1")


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
    folder = paths.project_root() / "runs" / "sweeps"
    folder.mkdir(parents=True, exist_ok=True)
    return f"sqlite:///{folder / (config.study_name + '.db')}"


def _score(metrics: dict[str, Any], objective: str) -> float:
    if objective == "mean_return_last_10":
        value = metrics.get("mean_return_last_10")
    else:
        ev = (metrics.get("eval") or {})
        key = objective[len("eval_"):]
        value = ev.get("mean_return") if key == "return" else (ev.get("overall") or {}).get(key)
    return float("nan") if value is None else float(value)


def _objective_fn(config: SweepConfig, out_dir: Path):
    import optuna

    from formation_bridge.control.policy import load_policy
    from formation_bridge.learning.trainer import load_preset, train

    def objective(trial: optuna.Trial) -> float:
        if config.grid:
            params = {k: trial.suggest_categorical(k, list(v)) for k, v in config.grid.items()}
        else:
            params = {k: trial.suggest_float(k, p.low, p.high, log=p.log) for k, p in config.search.items()}
        preset = load_preset(config.preset, overrides=merge_dicts(dict(config.overrides), _nested(params)))
        result = train(preset, out_dir / f"trial-{trial.number:04d}", seed=config.seed, progress=False)
        metrics = load_policy(result.policy_dir).manifest.get("metrics", {})
        value = _score(metrics, config.objective)
        trial.set_user_attr("policy_dir", str(result.policy_dir))
        trial.set_user_attr("train_wall_s", result.wall_s)
        if not math.isfinite(value):
            raise optuna.TrialPruned(f"objective {config.objective} is not finite")
        return value

    return objective


def _sampler(config: SweepConfig):
    import optuna

    if config.grid:
        return optuna.samplers.GridSampler({k: list(v) for k, v in config.grid.items()}, seed=config.seed)
    return optuna.samplers.TPESampler(seed=config.seed)


def _worker(config: SweepConfig, storage: str, out_dir: str, n_trials: int) -> None:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.load_study(study_name=config.study_name, storage=storage, sampler=_sampler(config))
    if config.grid:
        # Joining a finished grid must add nothing (GridSampler would re-sample a visited point).
        n_trials = min(n_trials, _remaining_grid_points(study, config))
    if n_trials > 0:
        study.optimize(_objective_fn(config, Path(out_dir)), n_trials=n_trials)


def _remaining_grid_points(study, config: SweepConfig) -> int:
    import optuna

    keys = list(config.grid)
    combos = set(itertools.product(*config.grid.values()))
    alive = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.RUNNING, optuna.trial.TrialState.WAITING)
    seen = {tuple(t.params[k] for k in keys) for t in study.trials
            if t.state in alive and all(k in t.params for k in keys)}
    return len(combos - seen)


def _n_trials(config: SweepConfig) -> int:
    return int(np.prod([len(v) for v in config.grid.values()])) if config.grid else config.n_trials


def run_sweep(config: SweepConfig, storage: str | None = None, workers: int = 1,
              out_dir: str | Path | None = None) -> dict[str, Any]:
    """Run (or join) the sweep; returns the ranked trials of the whole study."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = storage or default_storage(config)
    out = Path(out_dir) if out_dir else paths.project_root() / "runs" / "sweeps" / config.study_name
    out.mkdir(parents=True, exist_ok=True)
    direction = OBJECTIVES[config.objective]
    try:
        optuna.create_study(study_name=config.study_name, storage=storage, direction=direction,
                            sampler=_sampler(config), load_if_exists=True)
    except (ValueError, ImportError, optuna.exceptions.StorageInternalError) as err:
        raise InputError(f"cannot open the Optuna storage ({err})", source=storage) from None
    total = _n_trials(config)
    per_worker = math.ceil(total / workers)
    if workers == 1:
        _worker(config, storage, str(out), per_worker)
    else:
        ctx = multiprocessing.get_context("spawn")
        procs = [ctx.Process(target=_worker, args=(config, storage, str(out), per_worker)) for _ in range(workers)]
        for p in procs:
            p.start()
        for p in procs:
            p.join()
        bad = [p.exitcode for p in procs if p.exitcode]
        if bad:
            raise RuntimeError(f"{len(bad)} sweep worker(s) failed (exit codes {bad})")
    study = optuna.load_study(study_name=config.study_name, storage=storage)
    return summarise(study, config, out)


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

