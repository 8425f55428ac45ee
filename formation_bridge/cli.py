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


def _sysid(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if not 1 <= value <= 255:
        raise argparse.ArgumentTypeError(f"a MAVLink system id is 1-255 (got {text!r})")
    return value


# -- subcommands ---------------------------------------------------------------------------------


def _not_implemented(name: str) -> Callable[[argparse.Namespace], int]:
    def run(args: argparse.Namespace) -> int:
        raise NotImplementedYet(f"{PROG} {name}: not implemented yet")

    return run


def _emit_json(obj: Any) -> None:
    sys.stdout.write(json.dumps(obj, allow_nan=False) + "\n")


def _cmd_aircraft(args: argparse.Namespace) -> int:
    try:
        from formation_bridge.aircraft_check import check_aircraft, format_report
    except ImportError:
        raise NotImplementedYet(f"{PROG} aircraft: not implemented yet") from None
    report = check_aircraft(args.aircraft)
    sys.stderr.write(format_report(report) + "\n")
    if args.json:
        _emit_json(report)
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
    p.add_argument("--policy", metavar="DIR", help="policy directory (default: policies/default)")
    p.add_argument("--duration", type=_positive_float, metavar="S", help="simulated seconds (default: the scenario's)")
    p.add_argument("--seed", type=_seed, default=0)
    p.add_argument("--realtime", action="store_true", help="run at wall-clock speed (default: lockstep)")
    p.add_argument("--out", metavar="DIR", help="parent of the run directory (default: runs/)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--follower-endpoint", metavar="URL", help="fly an external autopilot (e.g. ArduPlane SITL)")
    p.add_argument("--no-plots", action="store_true")
    p.set_defaults(run=_not_implemented("sim"))

    p = sub.add_parser("train", help="train a policy", description="Train a policy; writes a policy directory.")
    p.add_argument("--preset", choices=["default", "paper"], default="default")
    p.add_argument("--config", metavar="FILE", help="YAML overriding the preset")
    p.add_argument("--out", metavar="DIR")
    p.add_argument("--seed", type=_seed, default=0)
    p.add_argument("--resume", metavar="DIR", help="continue from the last checkpoint in DIR")
    p.set_defaults(run=_not_implemented("train"))

    p = sub.add_parser("eval", help="score a policy or the classical baseline", epilog=epilog,
                       description="Score a policy or the classical baseline on scenarios (SPEC metrics).")
    who = p.add_mutually_exclusive_group(required=True)
    who.add_argument("--policy", metavar="DIR")
    who.add_argument("--controller", choices=["baseline"])
    p.add_argument("--sim", choices=["kinematic", "jsbsim"], default="kinematic")
    p.add_argument("--scenario", nargs="+", default=["circle_paper"], metavar="NAME|FILE")
    p.add_argument("--episodes", type=_count, default=10, metavar="N")
    p.add_argument("--noise", metavar="NAME", help="sensor profile overriding the scenarios'")
    p.add_argument("--seed", type=_seed, default=0)
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_not_implemented("eval"))

    p = sub.add_parser("sweep", help="hyper-parameter grid or search (Optuna)",
                       description="Hyper-parameter grid (default: the paper's 5 x 5 learning-rate grid).")
    p.add_argument("--config", metavar="FILE")
    p.add_argument("--storage", metavar="URL", help="Optuna storage (default: a SQLite file)")
    p.add_argument("--workers", type=_count, default=1, metavar="N")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_not_implemented("sweep"))

    p = sub.add_parser("fly", help="companion-computer mode against any MAVLink endpoint",
                       description="Fly the follower through a MAVLink endpoint (pymavlink connection strings).")
    p.add_argument("--connect", required=True, metavar="URL", help="the link to the follower's autopilot")
    p.add_argument("--sensor", metavar="URL", help="relative sensor (LANDING_TARGET); default: --connect")
    p.add_argument("--leader", metavar="URL", help="datalink with the leader's broadcast; default: --connect")
    p.add_argument("--policy", metavar="DIR")
    p.add_argument("--sysid", type=_sysid, default=1, metavar="N", help="the bridge's own system id")
    p.add_argument("--target-sysid", type=_sysid, default=1, metavar="N", help="the follower autopilot's system id")
    p.add_argument("--leader-sysid", type=_sysid, default=2, metavar="N")
    p.add_argument("--rate", type=_positive_float, default=20.0, metavar="HZ")
    p.add_argument("--profile", choices=["arduplane", "px4"], default="arduplane")
    p.add_argument("--signing-key", metavar="FILE")
    p.add_argument("--log", metavar="DIR")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_not_implemented("fly"))

    p = sub.add_parser("replay", help="re-run estimator and policy over a recorded log",
                       description="Re-run the estimator and a policy over a recorded .tlog.")
    p.add_argument("log", metavar="LOG.tlog")
    p.add_argument("--policy", metavar="DIR")
    p.add_argument("--plots", metavar="DIR")
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=_not_implemented("replay"))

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
