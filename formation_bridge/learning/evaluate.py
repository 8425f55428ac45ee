"""Scoring a controller on scenarios: episodes in parallel worlds, SPEC metrics on simulator truth.

A controller is any function from observations (N, F) to actions in [-1, 1] (N, A) — a
loaded :class:`~formation_bridge.control.policy.Policy`'s ``act``, or the classical baseline. The
episodes of one scenario run side by side as the worlds of one :class:`FormationVecEnv`
(no autoreset); a world that terminates (collision, lost leader, JSBSim failure) is a failed
episode and stops being recorded.

A ``followers:`` scenario's episodes are formations
(:class:`~formation_bridge.learning.formation_env.FormationFleetEnv`, one pair-world per
follower): scored per follower and as the worst follower (:func:`~formation_bridge.metrics.formation_aggregate`).

What the controller sees is the env's observation: with ``estimator="ekf"`` and sensor
observations, the relative state is the estimate of the relative-state EKF the companion
bridge runs (one per world), not the raw sensor inversion (docs/estimator.md, "The EKF in
evaluation").
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from formation_bridge.learning.env import RANDOM, EnvConfig, FormationVecEnv
from formation_bridge.learning.formation_env import FormationFleetEnv
from formation_bridge.metrics import EpisodeMetrics, aggregate, episode_metrics, formation_aggregate
from formation_bridge.scenarios import load_scenario

Controller = Callable[[np.ndarray], np.ndarray]


ControllerFactory = Callable[[FormationVecEnv], Controller]


def run_scenario(controller: Controller | ControllerFactory, config: EnvConfig, episodes: int, seed: int,
                 episode_steps: int | None = None, *, factory: bool = False,
                 progress: Callable[[float], None] | None = None
                 ) -> tuple[list[EpisodeMetrics], list[float], dict[str, Any]]:
    """Fly ``episodes`` episodes of ``config`` (one scenario) at once; per-episode metrics and returns.

    With ``factory``, ``controller(env)`` builds the controller for this scenario's env (the
    baseline reads the formation set-point from it). ``progress(fraction)`` is called after every
    step (it may raise, e.g. KeyboardInterrupt, to stop the evaluation).
    """
    cfg = replace(config, episode_steps=episode_steps)
    env = make_env(cfg, episodes, seed)
    if factory:
        controller = controller(env)
    scenario = env.base_scenario
    obs, _ = env.reset()
    n, steps = env.n, int(env.episode_steps.max())
    t = np.zeros((steps, n))
    near = np.zeros((steps, n)) if env.FORMATIONS else None
    e_r, e_eta, e_xi = np.zeros((steps, n)), np.zeros((steps, n)), np.zeros((steps, n))
    roll, airspeed = np.zeros((steps, n)), np.zeros((steps, n))
    alive = np.ones(n, dtype=bool)
    length = np.zeros(n, dtype=np.int64)
    failed = np.zeros(n, dtype=bool)
    returns = np.zeros(n)
    clamps = 0
    for k in range(steps):
        action = controller(obs)
        obs, rew, terminated, truncated, info = env.step(action)
        t[k], e_r[k], e_eta[k], e_xi[k] = info["t_s"], info["e_r"], info["e_eta"], info["e_xi"]
        roll[k], airspeed[k] = info["command_roll_rad"], info["command_airspeed_mps"]
        if near is not None:
            near[k] = info["nearest_m"]
        clamps += int(np.sum(info["airspeed_clamped"][alive]))
        returns += np.where(alive, rew, 0.0)
        length += alive
        failed |= alive & terminated
        alive &= ~(terminated | truncated)
        if progress is not None:
            progress((k + 1) / steps)
        if not alive.any():
            break
    if near is None:  # a pair: the range to the leader
        near = e_r + env.r_d
    metrics = []
    for i in range(n):
        m = int(length[i])
        metrics.append(episode_metrics(t[:m, i], e_r[:m, i], e_eta[:m, i], e_xi[:m, i], roll[:m, i], airspeed[:m, i],
                                       settle_by_s=scenario.settle_by_s, steady_window_s=scenario.steady_window_s,
                                       failed=bool(failed[i]), range_m=near[:m, i]))
    # (random manoeuvres are named so, not after the env's base scenario, whose set-point they share)
    name = RANDOM if cfg.scenarios == (RANDOM,) else scenario.name
    extra = {"airspeed_clamp_fraction": clamps / max(1, int(length.sum())), "name": name}
    if env.FORMATIONS:
        extra["followers"] = env.follower_names
        extra["collision_range_m"] = cfg.collision_range_m
        extra["guard_fraction"] = float(env.guard_steps.sum() / max(1, int(length.sum())))
    return metrics, returns.tolist(), extra


def make_env(config: EnvConfig, episodes: int, seed: int) -> FormationVecEnv:
    """The env of one scenario's evaluation: ``episodes`` worlds of a pair, or ``episodes`` formations
    (one pair-world per follower) of a ``followers:`` scenario."""
    name = config.scenarios[0]
    if name != RANDOM and load_scenario(name).is_formation:
        return FormationFleetEnv(config, episodes, seed=seed)
    return FormationVecEnv(config, episodes, seed=seed, autoreset=False)


def policy_step_us(controller: Controller, obs_size: int, repeats: int = 2000) -> float:
    """Median wall time of one single-observation controller call, microseconds."""
    obs = np.zeros((1, obs_size), dtype=np.float32)
    with np.errstate(all="ignore"):  # an all-zero observation means rho = 0 (r = inf) to the baseline
        for _ in range(50):
            controller(obs)
        times = np.empty(repeats)
        for i in range(repeats):
            t0 = time.perf_counter()
            controller(obs)
            times[i] = time.perf_counter() - t0
    return float(np.median(times) * 1e6)


def evaluate_controller(controller: Controller | ControllerFactory, config: EnvConfig, *,
                        scenarios: tuple[str, ...] | None = None, episodes: int = 10, seed: int = 0,
                        noise: str | None = None, episode_steps: int | None = None, time_policy: bool = False,
                        factory: bool = False, estimator: str | None = None,
                        progress: Callable[[float], None] | None = None) -> dict[str, Any]:
    """The SPEC's eval JSON: per scenario and pooled; plus ``mean_return`` over all episodes.

    ``noise``: a sensor profile overriding the config's; ``estimator``: ``EnvConfig.estimator``
    (``"ekf"`` or ``"none"``) overriding the config's (None: keep it). ``progress(fraction)``:
    called after every step of every scenario with the fraction of the evaluation done.

    Episode ``k`` of scenario ``j`` sees the same initial conditions for every controller
    evaluated with the same seed (the env draws them before the first action).
    """
    names = scenarios or config.scenarios
    step_us = None
    results, pooled, all_returns = [], [], []
    for j, name in enumerate(names):
        # the scenario's own initial conditions: a training curriculum's start_range_m is not evaluated
        cfg = replace(config, scenarios=(name,), sensor=noise or config.sensor,
                      estimator=estimator or config.estimator, start_range_m=None)
        def scenario_progress(fraction: float, j: int = j) -> None:
            progress((j + fraction) / len(names))

        metrics, returns, extra = run_scenario(controller, cfg, episodes, seed + 7919 * j, episode_steps,
                                               factory=factory, progress=scenario_progress if progress else None)
        if time_policy and step_us is None:  # (the step does not depend on the scenario: a formation's times a pair)
            one = FormationVecEnv(replace(cfg, scenarios=("circle_paper",)) if "followers" in extra else cfg, 1, seed=0)
            step_us = policy_step_us(controller(one) if factory else controller, one.observation_size)
        if "followers" in extra:
            k = len(extra["followers"])
            per_follower = {name: metrics[f * episodes:(f + 1) * episodes] for f, name in enumerate(extra["followers"])}
            entry = formation_aggregate(extra["name"], per_follower, step_us, extra["collision_range_m"])
            entry["guard_fraction"] = extra["guard_fraction"]
            returns = np.asarray(returns).reshape(k, episodes).mean(axis=0).tolist()
        else:
            entry = aggregate(extra["name"], metrics, step_us)
        entry["mean_return"] = float(np.mean(returns))
        entry["airspeed_clamp_fraction"] = extra["airspeed_clamp_fraction"]
        results.append(entry)
        pooled.extend(metrics)
        all_returns.extend(returns)
    overall = aggregate("overall", pooled, step_us)
    overall.pop("scenario")
    overall["mean_return"] = float(np.mean(all_returns))
    return {"scenarios": results, "overall": overall, "mean_return": float(np.mean(all_returns))}


def format_table(result: dict[str, Any]) -> str:
    """Human table of an evaluation (stderr)."""
    head = (f"{'scenario':<16}{'eps':>4}{'success':>9}{'in band':>9}{'range rms':>11}{'az rms':>9}{'el rms':>9}"
            f"{'settle s':>10}{'overshoot':>11}{'closest':>10}{'return':>10}")
    lines = [head, "-" * len(head)]

    rows = []
    for e in [*result["scenarios"], {**result["overall"], "scenario": "overall"}]:
        rows.append((e["scenario"], e))
        rows.extend((f"  {follower['name']}", follower) for follower in e.get("followers", ()))
    lines.extend(_table_row(label, e) for label, e in rows)
    if result["overall"].get("policy_step_us") is not None:
        lines.append(f"policy step: {result['overall']['policy_step_us']:.1f} µs median (numpy, one observation)")
    return "\n".join(lines)


def _table_row(label: str, e: dict[str, Any]) -> str:
    def f(v: Any, fmt: str) -> str:
        return "-" if v is None else format(v, fmt)

    in_band = "-" if e.get("in_band_pct") is None else f"{e['in_band_pct']:.0f}%"
    return (f"{label:<16}{e['episodes']:>4}{e['success_rate']:>9.0%}{in_band:>9}"
            f"{f(e['range_rms_m'], '.2f'):>9} m{f(e['azimuth_rms_deg'], '.2f'):>7} °"
            f"{f(e['elevation_rms_deg'], '.2f'):>7} °{f(e['settling_time_s'], '.1f'):>10}"
            f"{f(e['overshoot_pct'], '.1f'):>10}%{f(e.get('closest_approach_m'), '.1f'):>8} m"
            f"{f(e.get('mean_return'), '.1f'):>10}")
