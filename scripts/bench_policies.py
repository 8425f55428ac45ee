"""The one comparison table of the controllers, on the same scenarios, worlds and seeds, through
`formation-bridge eval` (so every figure is what a user gets from `eval`):

- the guidance law (`--controller baseline`): the reference every ratio is to;
- `policies/default`: the law plus a learned correction (residual TD3);
- `policies/scratch`: PPO from scratch, no law anywhere;
- `policies/paper_tuned`: the paper's DDPG with the learning rates of the wide grid;
- `policies/paper`: the paper's DDPG with its own learning rates;
- the MPC with the leader's intent (`--controller mpc`), with `--mpc`;
- any other policy directory, with `--extra NAME=DIR`; a policy that reads the leader's intent is
  flown with it and without it (`--no-intent`: the leader broadcasts none).

    python scripts/bench_policies.py [--sim kinematic|jsbsim] [--noise paper] [--episodes 20]
                                     [--scenario NAME ...] [--mpc] [--extra NAME=DIR ...]
                                     [--out FILE.json]

Prints, per scenario, a row per controller (success, steady RMS range / azimuth / elevation,
post-settle range RMS, in band, closest approach) and then the ratios to the law of the steady range and
azimuth RMS (< 1: better than the law). A policy directory that is absent is skipped, said so.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ["circle_paper", "circle_stacked", "figure8", "racetrack", "speed_steps", "spiral", "random_smooth"]
LAW = "law"


def _reads_intent(policy_dir: Path) -> bool:
    if not (policy_dir / "policy.yaml").is_file():
        return False
    from formation_bridge.control.policy import load_policy

    return any(f.startswith("intent_") for f in load_policy(policy_dir).features)


def controllers(with_mpc: bool, extra: list[str]) -> dict[str, list[str]]:
    dirs = {name: ROOT / "policies" / name for name in ("default", "scratch", "paper_tuned", "paper")}
    for item in extra:  # NAME=DIR: a policy trained elsewhere (an experiment), beside the shipped ones
        name, _, path = item.partition("=")
        dirs[name] = Path(path)
    roster = {LAW: ["--controller", "baseline"]}
    for name, path in dirs.items():
        roster[name] = ["--policy", str(path)]
        if _reads_intent(path):  # the same policy when the leader broadcasts no intent
            roster[f"{name}, no intent"] = ["--policy", str(path), "--no-intent"]
    if with_mpc:
        roster["mpc"] = ["--controller", "mpc"]
    return roster


def run_eval(who: list[str], args: argparse.Namespace) -> dict:
    cmd = [sys.executable, "-m", "formation_bridge", "eval", *who, "--sim", args.sim, "--episodes",
           str(args.episodes), "--seed", str(args.seed), "--scenario", *args.scenario, "--json"]
    if args.noise:
        cmd += ["--noise", args.noise]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if proc.returncode != 0:
        sys.exit(f"bench_policies: {' '.join(who)}: {proc.stderr.strip().splitlines()[-1]}")
    return json.loads(proc.stdout)


def _f(value, pattern: str) -> str:
    return "—" if value is None else pattern.format(value)


def _ratio(a, b) -> str:
    return "—" if a is None or b in (None, 0) else f"{a / b:.2f}"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sim", default="kinematic", choices=["kinematic", "jsbsim"])
    p.add_argument("--noise", default=None)
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--scenario", nargs="+", default=SCENARIOS)
    p.add_argument("--mpc", action="store_true", help="also the MPC with the leader's intent")
    p.add_argument("--extra", nargs="+", default=[], metavar="NAME=DIR",
                   help="also these policies (one reading the intent is flown with and without it)")
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)
    results: dict[str, dict] = {}
    for name, who in controllers(args.mpc, args.extra).items():
        if who[0] == "--policy" and not Path(who[1]).is_dir():
            print(f"skipping {name}: no {who[1]}", file=sys.stderr)
            continue
        print(f"evaluating {name} ...", file=sys.stderr)
        results[name] = run_eval(who, args)
    by = {name: {e["scenario"]: e for e in res["scenarios"]} for name, res in results.items()}
    print(f"sim {args.sim}, noise {args.noise or 'each scenario its own'}, EKF, {args.episodes} episodes per "
          f"scenario, seed {args.seed}\n")
    print("| scenario | controller | success | steady range m / az ° / el ° | post-settle range m | in band "
          "| closest m |")
    print("|---|---|---|---|---|---|---|")
    for scenario in args.scenario:
        for name in results:
            e = by[name].get(scenario, {})
            post = e.get("post_settle", {})
            print(f"| {scenario} | {name} | {_f(e.get('success_rate'), '{:.0%}')} | "
                  f"{_f(e.get('range_rms_m'), '{:.2f}')} / {_f(e.get('azimuth_rms_deg'), '{:.2f}')} / "
                  f"{_f(e.get('elevation_rms_deg'), '{:.2f}')} | {_f(post.get('range_rms_m'), '{:.2f}')} | "
                  f"{_f(e.get('in_band_pct'), '{:.0f} %')} | {_f(e.get('closest_approach_m'), '{:.1f}')} |")
    if LAW in results:
        others = [n for n in results if n != LAW]
        print("\nsteady RMS range / azimuth as ratios to the law (< 1: better)\n")
        print("| scenario | " + " | ".join(others) + " |")
        print("|---|" + "---|" * len(others))
        for scenario in args.scenario:
            law = by[LAW].get(scenario, {})
            cells = [f"{_ratio(by[n].get(scenario, {}).get('range_rms_m'), law.get('range_rms_m'))} / "
                     f"{_ratio(by[n].get(scenario, {}).get('azimuth_rms_deg'), law.get('azimuth_rms_deg'))}"
                     for n in others]
            print(f"| {scenario} | " + " | ".join(cells) + " |")
    if args.out:
        args.out.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
