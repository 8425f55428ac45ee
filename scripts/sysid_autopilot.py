#!/usr/bin/env python3
"""Identify an autopilot in GUIDED and write its response profile.

    python scripts/sysid_autopilot.py --connect URL --out FILE.yaml [--name NAME] [--log FILE.csv]
        [--airspeed MPS] [--airspeed-step MPS] [--altitude-step M] [--sysid N]
        [--takeoff-alt M | --enter-guided]
    python scripts/sysid_autopilot.py --from-log FILE.csv --out FILE.yaml [--name NAME]

Flies, in GUIDED, roll steps (+20, 0, -20, 0, +30, -30, +30, 0 deg, 6 s each; SET_ATTITUDE_TARGET
type_mask 198), then, in a 15 deg turn, airspeed steps up and down (base + step, base - step, base; 25 s each;
MAV_CMD_GUIDED_CHANGE_SPEED) and an altitude step up and back (35 s each;
MAV_CMD_GUIDED_CHANGE_ALTITUDE), logs every ATTITUDE tick with the latest VFR_HUD (``--log``,
default FILE.csv beside ``--out``), fits the lag-with-rate-limit model of each channel
(formation_bridge.sim.sysid) and writes the profile (formation_bridge.physics.autopilot_profile). About
3.5 minutes of autopilot time after GUIDED; hands the autopilot back in LOITER at the end.

``--takeoff-alt M``: from the ground (SITL, a bench): TAKEOFF mode, arm, climb, GUIDED.
``--enter-guided``: switch an airborne autopilot to GUIDED; otherwise the tool waits (2 min)
for the pilot to select it. ``--from-log``: fit a logged flight again, without flying.

A script beside calibrate_kinematic.py rather than a ``formation-bridge`` subcommand: it is a
calibration flight made once per autopilot and airframe, whose result is a config file the
twin and the training env read, not part of the formation-flight surface.

Exit codes: 0 done; 2 bad input (one line: a bad URL, no heartbeat, a bad option or file);
1 the flight failed (left GUIDED, lost telemetry, a command refused); 130 interrupted.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import datetime
import math
import signal
import sys
from pathlib import Path

from formation_bridge.errors import InputError
from formation_bridge.physics.autopilot_profile import FORMAT_VERSION, AutopilotProfile, MeasuredOn, write_profile
from formation_bridge.sim.sysid import LogRow, fit_airspeed, fit_altitude, fit_roll

LOG_COLUMNS = LogRow._fields


def say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def write_log(rows: list[LogRow], path: Path, header: dict[str, str]) -> None:
    with path.open("w", newline="", encoding="utf-8") as f:
        for key, value in header.items():
            f.write(f"# {key}: {value}\n")
        w = csv.writer(f)
        w.writerow(LOG_COLUMNS)
        for r in rows:
            w.writerow([r.t_s, r.phase, *(f"{v:.6g}" for v in r[2:9]), int(r.vfr_fresh)])


def read_log(path: Path) -> tuple[list[LogRow], dict[str, str]]:
    """Rows and the ``# key: value`` header of a log written by :func:`write_log`."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as err:
        raise InputError(f"cannot read ({err.strerror})", source=f"--from-log {path}") from None
    header = dict(line[2:].split(": ", 1) for line in lines if line.startswith("# ") and ": " in line)
    body = [line for line in lines if not line.startswith("#")]
    reader = csv.reader(body)
    if next(reader, None) != list(LOG_COLUMNS):
        raise InputError(f"not a sysid log (columns must be {','.join(LOG_COLUMNS)})", source=f"--from-log {path}")
    rows = []
    for n, rec in enumerate(reader, start=2):
        try:
            values = [float(v) for v in (rec[0], *rec[2:9])]
            if not all(math.isfinite(v) for v in values[:2]):
                raise ValueError
            rows.append(LogRow(values[0], rec[1], *values[1:], rec[9] == "1"))
        except (ValueError, IndexError):
            raise InputError(f"row {n}: not a log row", source=f"--from-log {path}") from None
    return rows, header


def fit_profile(rows: list[LogRow], name: str, measured_on: MeasuredOn) -> AutopilotProfile:
    finite = [r for r in rows if all(math.isfinite(v) for v in r[2:9])]
    try:
        return AutopilotProfile(FORMAT_VERSION, name, measured_on, fit_roll(finite), fit_airspeed(finite),
                                fit_altitude(finite))
    except ValueError as err:
        raise InputError(str(err), source="log") from None


def fly(args: argparse.Namespace) -> tuple[list[LogRow], MeasuredOn]:
    from formation_bridge.commands import sysid_flight as sf
    from formation_bridge.companion import codec as mc

    opts = sf.FlightOptions(url=args.connect, sysid=args.sysid, airspeed_mps=args.airspeed,
                            airspeed_step_mps=args.airspeed_step, altitude_step_m=args.altitude_step,
                            takeoff_alt_m=args.takeoff_alt, enter_guided=args.enter_guided)
    link = sf.connect(opts, say)
    try:
        autopilot = sf.describe_autopilot(link)
        params = sf.read_parameters(link)
        say(f"{autopilot}; parameters: {params or 'none answered'}")
        sf.request_streams(link, opts.rate_hz)
        if opts.takeoff_alt_m is not None:
            sf.take_off(link, opts.takeoff_alt_m)
        if link.tm.mode != mc.MODE_GUIDED and (opts.enter_guided or opts.takeoff_alt_m is not None):
            link.set_mode(mc.MODE_GUIDED)
        link.wait(lambda: link.tm.mode == mc.MODE_GUIDED and link.tm.armed, opts.guided_wait_s, "GUIDED (armed)")
        link.wait(lambda: math.isfinite(link.tm.altitude_m) and math.isfinite(link.tm.airspeed_mps), 5.0, "VFR_HUD")
        plan = sf.plan_for(opts, link.tm, params)
        say(f"in GUIDED at {link.tm.airspeed_mps:.1f} m/s, {link.tm.altitude_m:.1f} m; "
            f"flying {plan[-1].start_s:.0f} s of steps")
        rows = sf.fly_plan(link, plan, link.tm.altitude_m, lambda ph: say(
            f"  {ph.name}: roll {ph.roll_deg:g} deg, airspeed {ph.airspeed_mps:g} m/s, "
            f"altitude +{ph.altitude_offset_m:g} m"))
        measured = MeasuredOn(endpoint=args.connect, autopilot=autopilot,
                              date_utc=datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
                              parameters=params)
        return rows, measured
    finally:
        say(sf.hand_back(link))
        link.close()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--connect", metavar="URL", help="pymavlink connection string (tcp:, udpin:, udpout:, /dev/...)")
    src.add_argument("--from-log", metavar="FILE.csv", type=Path, help="fit a logged flight again")
    p.add_argument("--out", required=True, type=Path, metavar="FILE.yaml")
    p.add_argument("--name", help="profile name (default: the --out file's stem)")
    p.add_argument("--log", type=Path, metavar="FILE.csv", help="tick log (default: --out with .csv)")
    p.add_argument("--notes", default="", help="free text stored in measured_on.notes")
    p.add_argument("--sysid", type=int, default=1, help="our system id (the autopilot's; component 191)")
    p.add_argument("--airspeed", type=float, help="base airspeed m/s (default: the one flown at the start)")
    p.add_argument("--airspeed-step", type=float, default=4.0)
    p.add_argument("--altitude-step", type=float, default=30.0)
    start = p.add_mutually_exclusive_group()
    start.add_argument("--takeoff-alt", type=float, metavar="M", help="take off first (TAKEOFF mode), then GUIDED")
    start.add_argument("--enter-guided", action="store_true", help="switch the (airborne) autopilot to GUIDED")
    args = p.parse_args(argv)
    signal.signal(signal.SIGTERM, _interrupt)  # a stop signal ends the flight as Ctrl-C does (LOITER, exit 130)
    try:
        return run(args)
    except InputError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        say("interrupted")
        return 130


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def _check(args: argparse.Namespace) -> None:
    for flag, value, lo, hi in (("--airspeed", args.airspeed, 1.0, 100.0), ("--airspeed-step", args.airspeed_step,
                                0.5, 20.0), ("--altitude-step", args.altitude_step, 5.0, 200.0),
                                ("--takeoff-alt", args.takeoff_alt, 10.0, 500.0)):
        if value is not None and not (math.isfinite(value) and lo <= value <= hi):
            raise InputError(f"must be in [{lo:g}, {hi:g}] (got {value})", source=flag)
    if not 1 <= args.sysid <= 255:
        raise InputError(f"must be in 1-255 (got {args.sysid})", source="--sysid")
    if args.out.suffix not in (".yaml", ".yml") or not args.out.parent.is_dir():
        raise InputError("must be a .yaml file in an existing directory", source=f"--out {args.out}")


def run(args: argparse.Namespace) -> int:
    from formation_bridge.commands.sysid_flight import FlightFailed

    _check(args)
    name = args.name or args.out.stem
    if args.from_log is not None:
        rows, header = read_log(args.from_log)
        measured = MeasuredOn(endpoint=header.get("endpoint", "?"), autopilot=header.get("autopilot", "?"),
                              date_utc=header.get("date_utc", "?"), notes=args.notes)
        params = {k[6:]: float(v) for k, v in header.items() if k.startswith("param ")}
        measured = dataclasses.replace(measured, parameters=params)
    else:
        try:
            rows, measured = fly(args)
        except FlightFailed as err:
            print(f"error: the identification flight failed: {err}", file=sys.stderr)
            return 1
        measured = dataclasses.replace(measured, notes=args.notes)
        log = args.log or args.out.with_suffix(".csv")
        write_log(rows, log, {"endpoint": measured.endpoint, "autopilot": measured.autopilot,
                              "date_utc": measured.date_utc,
                              **{f"param {k}": f"{v:g}" for k, v in measured.parameters.items()}})
        say(f"log: {log} ({len(rows)} ticks)")
        rows = read_log(log)[0]  # fit what the log holds, so that --from-log LOG gives the same profile
    profile = fit_profile(rows, name, measured)
    write_profile(profile, args.out,
                  header=f"Autopilot response profile '{name}' (formation_bridge.physics.autopilot_profile).\n"
                  "Measured with scripts/sysid_autopilot.py; the model and the fit: formation_bridge/sim/sysid.py.")
    r, a, h = profile.roll, profile.airspeed, profile.altitude
    say(f"roll: delay {r.delay_s:.3f} s, tau {r.tau_s:.3f} s, rate <= {r.rate_max_deg_s:.0f} deg/s, "
        f"overshoot {r.overshoot_pct:.1f} %, "
        f"residual {r.residual_rms_deg:.2f} deg")
    say(f"airspeed: tau {a.tau_s:.2f} s, +{a.accel_up_mps2:.2f} / -{a.accel_down_mps2:.2f} m/s^2, "
        f"residual {a.residual_rms_mps:.2f} m/s")
    say(f"altitude: tau {h.tau_s:.2f} s, climb tau {h.climb_tau_s:.2f} s, climb {h.climb_rate_max_mps:.2f} / "
        f"sink {h.sink_rate_max_mps:.2f} m/s, residual {h.residual_rms_m:.2f} m")
    say(f"profile: {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
