"""The paper's figure set (Figs. 6-8) for our policy and the paper reproduction.

    python scripts/make_figures.py [--out docs/figures] [--scenario circle_paper] [--seed 0]

- ``fig6_returns.png``: episode return over training episodes (from each policy's
  train/metrics.csv), with a 10-episode moving mean;
- ``fig7_trajectory_<policy>.png``: top-down trajectory on one episode of the scenario, leader in
  red, follower in blue (kinematic world; a controller that observes a sensor sees the scenario's
  through the EKF, as ``eval`` scores it and the bridge flies it; ``policies/paper``, trained on
  truth, observes truth, as ``eval`` scores it without ``--noise``);
- ``fig8_commands_<policy>.png``: the airspeed and roll commands over time, with the range and
  azimuth errors.
"""

from __future__ import annotations

import argparse
import csv
import math
from dataclasses import replace
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from formation_bridge.control.baseline import Baseline, baseline_config  # noqa: E402
from formation_bridge.control.policy import load_policy  # noqa: E402
from formation_bridge.learning.env import EnvConfig, FormationVecEnv  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def returns(policy_dir: Path) -> np.ndarray:
    path = policy_dir / "train" / "metrics.csv"
    if not path.is_file():
        return np.zeros(0)
    with open(path, newline="") as f:
        return np.array([float(r["episode_return"]) for r in csv.DictReader(f) if r["episode_return"]])


def rollout(controller, config: EnvConfig, scenario: str, seed: int, factory: bool) -> dict[str, np.ndarray]:
    # through the relative-state EKF, as `eval` (its default) and the bridge see the sensor
    cfg = replace(config, scenarios=(scenario,), episode_steps=None,
                  estimator="ekf" if config.obs_source == "sensor" else "none")
    env = FormationVecEnv(cfg, 1, seed=seed, autoreset=False)
    act = controller(env) if factory else controller
    obs, _ = env.reset()
    rows = []
    for _ in range(int(env.episode_steps[0])):
        obs, _, terminated, truncated, info = env.step(act(obs))
        lp, fp = env.world.leader.position_ned[0], env.world.follower.position_ned[0]
        rows.append([info["t_s"][0], lp[0], lp[1], fp[0], fp[1], info["command_airspeed_mps"][0],
                     math.degrees(info["command_roll_rad"][0]), info["e_r"][0], math.degrees(info["e_eta"][0])])
        if terminated[0] or truncated[0]:
            break
    a = np.array(rows)
    return dict(zip(("t", "ln", "le", "fn", "fe", "v", "phi", "e_r", "e_eta"), a.T, strict=True))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "figures")
    p.add_argument("--scenario", default="circle_paper")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    controllers = {"baseline": (Baseline.for_env, baseline_config(EnvConfig()), True)}
    for name in ("default", "paper"):
        d = ROOT / "policies" / name
        if d.is_dir():
            pol = load_policy(d)
            controllers[name] = (pol.act, pol.env_config(), False)  # (behind the scenario's own sensor)

    fig, ax = plt.subplots(figsize=(7, 4))
    for name in ("default", "paper"):
        r = returns(ROOT / "policies" / name)
        if len(r):
            ax.plot(r, lw=0.6, alpha=0.4)
            k = min(10, len(r))
            ax.plot(np.arange(k - 1, len(r)), np.convolve(r, np.ones(k) / k, "valid"), label=f"{name} (10-ep mean)")
    ax.set(xlabel="episode", ylabel="episode return (each preset's own reward)", title="Fig. 6: training")
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.out / "fig6_returns.png", dpi=110)
    plt.close(fig)

    for name, (controller, config, factory) in controllers.items():
        tr = rollout(controller, config, args.scenario, args.seed, factory)
        fig, ax = plt.subplots(figsize=(6, 6))
        ax.plot(tr["le"], tr["ln"], "r-", lw=1.0, label="leader")
        ax.plot(tr["fe"], tr["fn"], "b-", lw=1.0, label="follower")
        ax.set(xlabel="east m", ylabel="north m", title=f"Fig. 7: {name} on {args.scenario}", aspect="equal")
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.out / f"fig7_trajectory_{name}.png", dpi=110)
        plt.close(fig)
        fig, axs = plt.subplots(4, 1, figsize=(7, 8), sharex=True)
        for axis, key, label in zip(axs, ("v", "phi", "e_r", "e_eta"),
                                    ("airspeed cmd m/s", "roll cmd °", "range error m", "azimuth error °"),
                                    strict=True):
            axis.plot(tr["t"], tr[key], lw=0.8)
            axis.set_ylabel(label)
            axis.grid(alpha=0.3)
        axs[-1].set_xlabel("time s")
        axs[0].set_title(f"Fig. 8: {name} on {args.scenario}: commands and errors")
        fig.tight_layout()
        fig.savefig(args.out / f"fig8_commands_{name}.png", dpi=110)
        plt.close(fig)
        print(f"{name}: {len(tr['t'])} steps, final |e_r| {abs(tr['e_r'][-1]):.2f} m")
    print(f"figures in {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
