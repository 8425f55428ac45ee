"""The ``formation-bridge`` command line (SPEC "Command line").

Exit codes: 0 done; 2 bad input (one line on stderr naming what is wrong, no traceback);
1 the run itself failed (or the subcommand is not built yet). ``--json`` prints one JSON
object on stdout; everything meant for people goes to stderr.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import traceback
from collections.abc import Callable, Sequence
from typing import Any, NoReturn

from formation_bridge.errors import InputError, NotImplementedYet

PROG = "formation-bridge"


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors and exit code 2 (argparse prints the whole usage)."""

    def error(self, message: str) -> NoReturn:
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


# -- argument types: each rejects a bad value with a message naming it ---------------------------


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive finite number (got {text!r})")
    return value


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if not 0 <= value < 2**63:
        raise argparse.ArgumentTypeError(f"must be in [0, 2^63) (got {text!r})")
    return value


def _count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1 (got {text!r})")
    return value


def _seconds_or_zero(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0 seconds (got {text!r})")
    return value


def _sysid(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if not 1 <= value <= 255:
        raise argparse.ArgumentTypeError(f"a MAVLink system id is 1-255 (got {text!r})")
    return value


LAW_GAINS_HELP = ("the classical guidance law's gains: a YAML mapping of "
                  "formation_bridge.control.guidance.GuidanceGains fields (e.g. airspeed_lead: 2), merged on the "
                  "defaults; the law flown as the baseline and by the "
                  "separation guard (refused for a residual policy: it keeps the gains it was trained on); size "
                  "airspeed_lead for the autopilot's airspeed lag (docs/guidance.md, \"Airspeed lead\")")


CONTROLLER_HELP = ("baseline: fly the classical guidance law (formation_bridge.control.guidance) instead of a policy; "
                   "mpc: the model-predictive controller (docs/mpc.md)")


# -- subcommands ---------------------------------------------------------------------------------


def _not_implemented(name: str) -> Callable[[argparse.Namespace], int]:
    def run(args: argparse.Namespace) -> int:
        raise NotImplementedYet(f"{PROG} {name}: not implemented yet")

    return run


def _emit_json(obj: Any) -> None:
    sys.stdout.write(json.dumps(obj, allow_nan=False) + "\n")


def _cmd_aircraft(args: argparse.Namespace) -> int:
    from formation_bridge.sim.aircraft_check import check_aircraft, format_report

    report = check_aircraft(args.aircraft)
    sys.stderr.write(format_report(report) + "\n")
    if args.json:
        _emit_json(report)
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    from pathlib import Path

    from formation_bridge import paths

    if args.resume:
        run = Path(args.resume)
        saved = run / "train" / "preset.yaml"
        if not saved.is_file():
            raise InputError("not a training directory (no train/preset.yaml)", source=str(run))
        from formation_bridge.learning.trainer import load_preset, train

        preset = load_preset(saved)
        import yaml

        seed = int(yaml.safe_load((run / "train" / "seed.yaml").read_text())["seed"])
        out = run
    else:
        from formation_bridge.learning.trainer import load_preset, train

        preset = load_preset(args.preset, args.config)
        seed = args.seed
        from formation_bridge.commands.simulate import utc_stamp

        out = Path(args.out) if args.out else paths.runs_dir() / f"train-{utc_stamp()}-{preset.name}"
        if (out / "train" / "checkpoint").exists():
            raise InputError("already holds a training run; use --resume to continue it or pick another --out",
                             source=str(out))
        _write_run_config(out, preset, seed)
    sys.stderr.write(f"training preset {preset.name!r} (seed {seed}) into {out}\n")
    result = train(preset, out, seed=seed, resume=bool(args.resume))
    tail = "interrupted; checkpoint saved, continue with --resume" if result.interrupted else "done"
    final = "n/a" if result.final_return is None else f"{result.final_return:.1f}"
    sys.stderr.write(f"{tail}: {result.global_step} steps, {result.episodes} episodes, mean return of the last 10 "
                     f"episodes {final}, {result.wall_s:.0f} s; policy in {result.policy_dir}\n")
    return 130 if result.interrupted else 0


def _write_run_config(out, preset, seed: int) -> None:
    import yaml

    from formation_bridge.config import to_dict

    rec = out / "train"
    rec.mkdir(parents=True, exist_ok=True)
    (rec / "preset.yaml").write_text(yaml.safe_dump(to_dict(preset), sort_keys=False))
    (rec / "seed.yaml").write_text(yaml.safe_dump({"seed": seed}))


def _cmd_eval(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from formation_bridge.learning.env import EnvConfig
    from formation_bridge.learning.evaluate import evaluate_controller, format_table
    from formation_bridge.physics.airframe import load_airframe
    from formation_bridge.scenarios import load_scenario
    from formation_bridge.sensors import sensor_profile

    mpc_stats: list = []
    if args.no_intent and args.controller == "baseline":
        raise InputError("--no-intent goes with --controller mpc or a policy that reads the intent (the law does not)")
    if args.controller == "baseline":
        from formation_bridge.control.baseline import Baseline, baseline_config

        config = baseline_config(EnvConfig())
        controller, factory, who = Baseline.for_env, True, "baseline"
    elif args.controller == "mpc":
        from formation_bridge.control.baseline import baseline_config
        from formation_bridge.control.mpc import MPC

        # the leader broadcasts its intent at 2 Hz (as the simulated leader FC does) unless --no-intent
        config = replace(baseline_config(EnvConfig()), leader_intent_hz=None if args.no_intent else 2.0)

        def controller(env):
            built = MPC.for_env(env)
            mpc_stats.append(built.mpc)
            return built

        factory, who = True, "mpc" if not args.no_intent else "mpc (no intent)"
    else:
        from formation_bridge.control.policy import load_policy

        policy = load_policy(args.policy)
        config = policy.env_config(source=f"{args.policy}/policy.yaml: env")
        controller, factory, who = policy.act, False, str(args.policy)
        if tuple(config.observation) != policy.features:
            raise InputError(f"manifest env.observation {list(config.observation)} differs from observation.features "
                             f"{list(policy.features)}", source=f"{args.policy}/policy.yaml")
        if args.no_intent:
            if not any(f.startswith("intent_") for f in policy.features):
                raise InputError(f"--no-intent: the policy {args.policy} does not read the leader's intent")
            config, who = replace(config, leader_intent_hz=None), f"{args.policy} (no intent)"
    config = replace(config, sim=args.sim)  # (the world asked for, also over a policy manifest's training world)
    airframe = load_airframe(config.airframe)
    for name in args.scenario:
        load_scenario(name, airframe)  # bad names/files and unflyable scenarios: exit 2 before any work
    if args.noise:
        sensor_profile(args.noise)
        # A noise test observes through the sensor, also for a policy trained on truth (the bridge
        # always does); without this the profile would be silently unused.
        config = replace(config, obs_source="sensor")
    # The estimator only exists between a sensor and the controller: truth needs none.
    estimator = args.estimator if config.obs_source == "sensor" else "none"
    result = evaluate_controller(controller, config, scenarios=tuple(args.scenario), episodes=args.episodes,
                                 seed=args.seed, noise=args.noise, time_policy=args.controller != "mpc",
                                 factory=factory, estimator=estimator)
    if mpc_stats:
        result["mpc"] = _mpc_summary(mpc_stats)
    result["policy"] = who
    result["sim"] = args.sim
    result["noise"] = args.noise
    result["obs_source"] = config.obs_source
    result["estimator"] = estimator
    sys.stderr.write(format_table(result) + "\n")
    if mpc_stats:
        m = result["mpc"]
        sys.stderr.write(f"mpc solve: {m['solve_ms_median']:.2f} ms median, {m['solve_ms_p99']:.2f} ms p99 per call "
                         f"({args.episodes} worlds); fallbacks to the law {m['fallbacks']} of {m['world_ticks']} "
                         f"ticks\n")
    if args.json:
        _emit_json(result)
    return 0


def _mpc_summary(controllers: list) -> dict:
    """The MPC's solve time (ms per call: one call solves the episodes of a scenario together) and its
    fallbacks to the law over an evaluation."""
    import numpy as np

    times = np.concatenate([m.solve_ms for m in controllers])
    ticks = sum(m.world_ticks for m in controllers)
    fallbacks = sum(m.fallbacks for m in controllers)
    return {"solve_ms_median": float(np.median(times)), "solve_ms_p99": float(np.percentile(times, 99)),
            "world_ticks": ticks, "fallbacks": fallbacks, "fallback_pct": 100.0 * fallbacks / max(ticks, 1)}


def _cmd_sim(args: argparse.Namespace) -> int:
    from formation_bridge.commands.simulate import format_summary, run_sim

    if args.follower_endpoint is not None:  # an external autopilot runs on its own clock: realtime, --realtime or not
        from formation_bridge.sim.external_world import format_external_summary, run_external_sim

        summary = run_external_sim(args.follower_endpoint, args.scenario, args.policy, args.duration, args.seed,
                                   args.out, plots=not args.no_plots, signing_key=args.signing_key,
                                   law_gains=args.law_gains, controller=args.controller)
        sys.stderr.write(format_external_summary(summary) + "\n")
        if args.json:
            _emit_json(summary)
        return 1 if summary.get("run_failed") else 0  # the autopilot, its streams, the start or the bridge lost

    summary = run_sim(args.scenario, args.policy, args.duration, args.seed, args.realtime, args.out,
                      plots=not args.no_plots, signing_key=args.signing_key, law_gains=args.law_gains,
                      controller=args.controller)
    sys.stderr.write(format_summary(summary) + "\n")
    if args.json:
        _emit_json(summary)
    return 0


def _cmd_fly(args: argparse.Namespace) -> int:
    from formation_bridge.commands.fly import STOP_SIGNALS, FlyOptions, format_fly_summary, run_fly

    opts = FlyOptions(connect=args.connect, sensor=args.sensor, leader=args.leader, policy=args.policy,
                      scenario=args.scenario, sysid=args.sysid, target_sysid=args.target_sysid,
                      leader_sysid=args.leader_sysid, rate_hz=args.rate, profile=args.profile,
                      signing_key=args.signing_key, log=args.log, idle_timeout_s=args.idle_timeout or None,
                      law_gains=args.law_gains, controller=args.controller)
    summary = run_fly(opts)
    sys.stderr.write(format_fly_summary(summary) + "\n")
    if args.json:
        _emit_json(summary)
    return 130 if summary["end_reason"] in STOP_SIGNALS else 0  # Ctrl-C/SIGTERM: a clean stop (SPEC)


def _cmd_replay(args: argparse.Namespace) -> int:
    from formation_bridge.companion.replay import format_report, replay

    report = replay(args.log, policy=args.policy, plots=args.plots)
    sys.stderr.write(format_report(report) + "\n")
    if args.json:
        _emit_json(report)
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from formation_bridge.learning.sweep import format_ranking, load_sweep_config, run_sweep

    config = load_sweep_config(args.config)
    result = run_sweep(config, storage=args.storage, workers=args.workers)
    sys.stderr.write(format_ranking(result) + "\n")
    if args.json:
        _emit_json(result)
    return 0


def _scenario_epilog() -> str:
    try:
        from formation_bridge.scenarios import scenario_names

        return "shipped scenarios: " + ", ".join(scenario_names())
    except Exception:  # the help text must never fail
        return ""


def build_parser() -> argparse.ArgumentParser:
    from formation_bridge import __version__

    parser = _Parser(prog=PROG, description="GPS-denied leader-follower formation flight: "
                     "JSBSim 6-DOF, learned controllers, a MAVLink companion bridge.")
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    epilog = _scenario_epilog()

    p = sub.add_parser("sim", help="the main job: fly a scenario in JSBSim through the MAVLink bridge",
                       description="Leader and follower flown by JSBSim 6-DOF behind simulated flight "
                       "controllers; the bridge flies the follower through MAVLink over loopback.", epilog=epilog)
    p.add_argument("--scenario", default="circle_paper", metavar="NAME|FILE")
    who = p.add_mutually_exclusive_group()
    who.add_argument("--policy", metavar="DIR", help="policy directory (default: policies/default)")
    who.add_argument("--controller", choices=["baseline", "mpc"], help=CONTROLLER_HELP)
    p.add_argument("--duration", type=_positive_float, metavar="S", help="simulated seconds (default: the scenario's)")
    p.add_argument("--seed", type=_seed, default=0, help="the one seed of every random generator (default: 0)")
    p.add_argument("--realtime", action="store_true", help="run at wall-clock speed (default: lockstep)")
    p.add_argument("--out", metavar="DIR", help="parent of the run directory (default: runs/)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--follower-endpoint", metavar="URL",
                   help="the follower is an external autopilot (e.g. ArduPlane SITL, tcp:127.0.0.1:5760): the world "
                   "simulates the leader and the sensor around it, takes it off and into GUIDED, and relays its link "
                   "to the bridge (GPS messages kept back); realtime only (docs/mavlink.md)")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--signing-key", metavar="FILE", help="MAVLink 2 signing in both processes (they read the file; "
                   "32 raw bytes or 64 hex characters, mode 0600)")
    p.add_argument("--law-gains", metavar="FILE", help=LAW_GAINS_HELP)
    p.set_defaults(run=_cmd_sim)

    p = sub.add_parser("train", help="train a policy", description="Train a policy; writes a policy directory.")
    from formation_bridge import paths

    presets = sorted(f.stem for f in paths.presets_dir().glob("*.yaml"))
    p.add_argument("--preset", default="default", metavar="|".join([*presets, "FILE"]),
                   help=f"a preset of configs/presets ({', '.join(presets)}) or a preset file (default: default)")
    p.add_argument("--config", metavar="FILE", help="YAML overriding the preset")
    p.add_argument("--out", metavar="DIR")
    p.add_argument("--seed", type=_seed, default=0, help="the one seed of every random generator (default: 0)")
    p.add_argument("--resume", metavar="DIR", help="continue from the last checkpoint in DIR")
    p.set_defaults(run=_cmd_train)

    p = sub.add_parser("eval", help="score a policy or the classical baseline", epilog=epilog,
                       description="Score a policy or the classical baseline on scenarios (the metrics of "
                       "docs/reference.md).")
    who = p.add_mutually_exclusive_group(required=True)
    who.add_argument("--policy", metavar="DIR")
    who.add_argument("--controller", choices=["baseline", "mpc"],
                     help="baseline: the classical guidance law; mpc: the model-predictive controller (docs/mpc.md)")
    p.add_argument("--no-intent", action="store_true",
                   help="the leader broadcasts no intent (its next manoeuvre): the mpc then predicts it from its "
                   "state alone (a constant turn); a policy that reads the intent sees none (no change coming)")
    p.add_argument("--sim", choices=["kinematic", "jsbsim"], default="kinematic",
                   help="the world: the batched kinematic model or the JSBSim 6-DOF twin (default: kinematic)")
    p.add_argument("--scenario", nargs="+", default=["circle_paper"], metavar="NAME|FILE",
                   help="scenarios of configs/scenarios or scenario files (default: circle_paper)")
    p.add_argument("--episodes", type=_count, default=10, metavar="N", help="episodes per scenario (default: 10)")
    p.add_argument("--noise", metavar="NAME", help="sensor profile overriding the scenarios' (configs/sensors.yaml); "
                   "the controller then observes through the sensor, also a policy trained on truth")
    p.add_argument("--estimator", choices=["ekf", "none"], default="ekf",
                   help="what the controller sees of the sensor: ekf (default; what the bridge flies) the estimate "
                   "of the relative-state EKF, one per world, fed every fix with its latency (it also runs with "
                   "--noise none); none the raw inversion of the last delivered fix, held (the training env's "
                   "default). No effect on a truth observation (a truth-trained policy without --noise)")
    p.add_argument("--seed", type=_seed, default=0, help="the one seed of every random generator (default: 0)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_cmd_eval)

    p = sub.add_parser("sweep", help="hyper-parameter grid or search (Optuna)",
                       description="Hyper-parameter grid (default: the paper's 5 x 5 learning-rate grid).")
    p.add_argument("--config", metavar="FILE")
    p.add_argument("--storage", metavar="URL", help="Optuna storage (default: a SQLite file)")
    p.add_argument("--workers", type=_count, default=1, metavar="N")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_cmd_sweep)

    p = sub.add_parser("fly", help="companion-computer mode against any MAVLink endpoint", epilog=epilog,
                       description="Fly the follower through a MAVLink endpoint: the bridge of `sim` against a "
                       "real or SITL ArduPlane in GUIDED. Connection strings: udpin:HOST:PORT, udpout:HOST:PORT, "
                       "tcp:HOST:PORT, tcpin:HOST:PORT or a serial device /dev/...[,BAUD]. Ctrl-C (or SIGTERM) ends "
                       "the flight and writes the summary (exit 130).")
    p.add_argument("--connect", required=True, metavar="URL", help="the link to the follower's autopilot")
    p.add_argument("--sensor", metavar="URL", help="relative sensor (LANDING_TARGET); default: --connect")
    p.add_argument("--leader", metavar="URL", help="datalink with the leader's broadcast; default: --connect")
    who = p.add_mutually_exclusive_group()
    who.add_argument("--policy", metavar="DIR", help="policy directory (default: policies/default, else the "
                     "classical baseline)")
    who.add_argument("--controller", choices=["baseline", "mpc"], help=CONTROLLER_HELP)
    p.add_argument("--scenario", default="circle_paper", metavar="NAME|FILE",
                   help="where the formation set-point (range, eta_l, xi_f) and the sensor profile come from "
                   "(default: circle_paper)")
    p.add_argument("--sysid", type=_sysid, default=1, metavar="N", help="the bridge's own system id (default 1)")
    p.add_argument("--target-sysid", type=_sysid, default=1, metavar="N",
                   help="the follower autopilot's system id (default 1)")
    p.add_argument("--leader-sysid", type=_sysid, default=2, metavar="N",
                   help="the leader's system id: its broadcast is taken by this source id only (default 2)")
    p.add_argument("--rate", type=_positive_float, metavar="HZ",
                   help="control rate, at most 40 (default: the policy's control_hz, else the scenario's)")
    p.add_argument("--profile", choices=["arduplane", "px4"], default="arduplane",
                   help="autopilot interface (px4: not supported yet)")
    p.add_argument("--signing-key", metavar="FILE",
                   help="MAVLink 2 signing on every link: 32 raw bytes or 64 hex characters, mode 0600")
    p.add_argument("--log", metavar="DIR", help="the run directory (default: runs/<UTC timestamp>-<scenario>)")
    p.add_argument("--law-gains", metavar="FILE", help=LAW_GAINS_HELP)
    p.add_argument("--idle-timeout", type=_seconds_or_zero, default=30.0, metavar="S",
                   help="stop after S seconds without a valid message (default 30; 0: never)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_cmd_fly)

    p = sub.add_parser("replay", help="re-run estimator and policy over a recorded log",
                       description="Re-run the estimator and a controller over a recorded .tlog through the "
                       "live bridge's code path; with the controller that flew, the recomputed setpoints must "
                       "equal the logged ones bit for bit (docs/replay.md).")
    p.add_argument("log", metavar="LOG.tlog", help="a tlog of the bridge (a run directory's mavlink.tlog) or of "
                   "a ground station that saw the same traffic")
    p.add_argument("--policy", metavar="DIR", help="recompute with this policy directory (or 'baseline') instead "
                   "of the controller that flew")
    p.add_argument("--plots", metavar="DIR", help="write replay_commands.png, replay_errors.png and "
                   "replay_ticks.csv here")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_cmd_replay)

    p = sub.add_parser("aircraft", help="check an airframe: envelope, trim, inner loops, turns",
                       description="Check an airframe (ours by default, or any JSBSim model directory).")
    p.add_argument("aircraft", nargs="?", metavar="NAME|DIR")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_cmd_aircraft)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(args.run(args) or 0)
    except InputError as err:
        sys.stderr.write(f"{PROG} {args.command}: error: {err.line()}\n")
        return 2
    except NotImplementedYet as err:
        sys.stderr.write(f"{err}\n")
        return 1
    except KeyboardInterrupt:
        sys.stderr.write(f"{PROG} {args.command}: interrupted\n")
        return 130
    except Exception as err:  # the run failed: say so in one line; the traceback on request
        if os.environ.get("FORMATION_BRIDGE_DEBUG"):
            traceback.print_exc()
        sys.stderr.write(f"{PROG} {args.command}: failed: {err.__class__.__name__}: {err} "
                         "(set FORMATION_BRIDGE_DEBUG=1 for the traceback)\n")
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
