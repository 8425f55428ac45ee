"""``formation-bridge fly``: the companion bridge against any MAVLink endpoint.

The same :func:`~formation_bridge.companion.bridge.make_bridge` core and
:func:`~formation_bridge.companion.bridge.run_bridge` shell that ``sim`` starts as its bridge process, in
the foreground, on pymavlink connection strings (checked first:
:func:`~formation_bridge.companion.bridge.parse_link_url`). Three inputs: the follower's autopilot
(``--connect``), the relative sensor (``--sensor``) and the leader's broadcast (``--leader``),
the last two by default on ``--connect``. The formation set-point and the sensor profile the
estimator assumes come from ``--scenario`` (default ``circle_paper``: 30 m, eta_l 225 deg,
xi_f 0); its leader programme is not used.

Run directory: ``--log DIR``, else ``runs/<UTC timestamp>-<scenario>/`` (SPEC): ``mavlink.tlog`` (every packet,
unbuffered), ``telemetry.csv`` (a row per tick, flushed per tick), ``bridge.json`` (the core's
record, which ``replay`` reads) and ``summary.json`` (the ``--json`` object). No plots: without
GPS there is no trajectory to draw, and the run has no truth; the summary's ``estimate`` block is
computed on the bridge's own estimate and says so.

While nothing has been heard from the autopilot it says what it is waiting for, every
:data:`WAIT_REPEAT_S` seconds. It ends on SIGINT/SIGTERM (the normal way to end a flight: a clean
stop, exit 130 per the SPEC) or after ``--idle-timeout`` seconds without a packet (exit 0 if the
autopilot had been heard, else the run failed: exit 1); the summary is printed in every case. A
flight that received nothing on any link leaves no run directory (if it made it). ``--profile
px4`` is refused (:data:`PX4_REFUSAL`).
"""

from __future__ import annotations

import csv
import json
import math
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from formation_bridge.errors import InputError

PX4_REFUSAL = ("not supported yet: PX4 fixed-wing OFFBOARD takes only full attitude + thrust setpoints (no "
               "roll-only form, no airspeed or altitude controller in that mode), so the bridge would have to close "
               "the altitude and airspeed loops itself; use --profile arduplane (ArduPlane GUIDED)")
ESTIMATE_WINDOW_S = 10.0
"""The summary's estimate block: RMS over the last this-many seconds of the flight."""
WAIT_REPEAT_S = 10.0
"""While the autopilot is silent, the waiting line is repeated this often."""
STOP_SIGNALS = ("SIGINT", "SIGTERM")
"""End reasons of a flight stopped by the user (exit 130)."""


@dataclass(frozen=True)
class FlyOptions:
    connect: str
    sensor: str | None = None
    leader: str | None = None
    policy: str | None = None
    scenario: str = "circle_paper"
    sysid: int = 1
    target_sysid: int = 1
    leader_sysid: int = 2
    rate_hz: float | None = None
    profile: str = "arduplane"
    signing_key: str | None = None
    log: str | None = None
    idle_timeout_s: float | None = 30.0
    """None: never stop for silence."""
    law_gains: str | None = None
    """A YAML file of the guidance law's gains (:func:`formation_bridge.companion.bridge.load_law_gains`); None:
    the defaults."""
    controller: str | None = None
    """"baseline" (``--controller baseline``): fly the classical guidance law, not a policy."""


class NoAutopilot(RuntimeError):
    """Nothing was heard from the autopilot before the idle timeout (exit 1)."""


def _check(opts: FlyOptions) -> None:
    from formation_bridge.companion.bridge import MAX_RATE_HZ

    if opts.profile == "px4":
        raise InputError(PX4_REFUSAL, source="--profile px4")
    if opts.profile != "arduplane":
        raise InputError(f"unknown profile {opts.profile!r} (arduplane)", source="--profile")
    if opts.leader_sysid == opts.target_sysid:
        raise InputError(f"the leader and the follower's autopilot cannot share system id {opts.target_sysid}",
                         source="--leader-sysid")
    if opts.sysid == opts.leader_sysid:
        raise InputError(f"the bridge cannot speak as the leader (system id {opts.sysid})", source="--sysid")
    if opts.rate_hz is not None and not opts.rate_hz <= MAX_RATE_HZ:
        raise InputError(f"{opts.rate_hz:g} Hz is above {MAX_RATE_HZ:g} Hz: the bridge ticks on the autopilot's "
                         f"ATTITUDE, which ArduPlane streams at most at {MAX_RATE_HZ:g} Hz", source="--rate")


def _run_dir(log: str | None, scenario: str) -> Path:
    from formation_bridge import paths
    from formation_bridge.commands.simulate import make_run_dir

    if log is None:
        return make_run_dir(paths.runs_dir(), scenario)
    d = Path(log)
    if d.exists() and not d.is_dir():
        raise InputError("exists and is not a directory", source=f"--log {log}")
    if (d / "mavlink.tlog").exists():
        raise InputError("already holds a flight log (mavlink.tlog); pick another --log", source=f"--log {log}")
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(f"cannot create the run directory ({err.strerror})", source=f"--log {log}") from None
    return d


def _status_printer(stream: TextIO, waiting_for: str):
    """Events as lines; what the bridge waits for; on a terminal also a one-line status that rewrites itself.

    ``waiting_for`` names what the bridge waits for before anything else (the autopilot's heartbeat):
    said at the first call (half a second into the flight) and every :data:`WAIT_REPEAT_S` until the
    autopilot is heard. After that, off a terminal, each new reason for not commanding is a line (on a terminal
    the status line shows it)."""
    from formation_bridge.companion import codec as mc

    seen = [0]
    tty = stream.isatty()
    t0 = time.monotonic()
    said = {"wait_s": -math.inf, "reason": ""}

    def say_waiting(core) -> None:
        now = time.monotonic()
        if core.last_heartbeat_s is None and core.t_s is None:
            if now - said["wait_s"] >= WAIT_REPEAT_S:
                since = f" ({now - t0:.0f} s so far)" if said["wait_s"] > -math.inf else ""
                said["wait_s"] = now
                stream.write(f"waiting for {waiting_for}{since}; Ctrl-C ends\n")
        elif not tty and not core.commanding and core.reason and core.reason != said["reason"]:
            said["reason"] = core.reason
            stream.write(f"not commanding yet: {core.reason}\n")

    def status(core) -> None:
        try:
            events = core.events[seen[0]:]
            seen[0] = len(core.events)
            if events and tty:
                stream.write("\r\033[K")
            for t, text in events:
                stream.write(f"[t {t:8.2f} s] {text}\n")
            say_waiting(core)
            if tty and core.t_s is not None:
                mode = mc.MODE_NAMES.get(core.mode, core.mode) if core.mode is not None else "-"
                cmd = core.last_command
                what = (f"cmd roll {math.degrees(cmd.roll_rad):+5.1f} deg  V {cmd.airspeed_mps:4.1f} m/s"
                        if core.commanding and cmd else f"idle: {core.reason}")
                fix = core.fix
                seen_fix = f"fix r {fix.range_m:6.1f} m" if fix else "no fix"
                stream.write(f"\r t {core.t_s:8.2f} s  {mode}  {what}  {seen_fix}  ticks {core.stats['ticks']}\033[K")
            stream.flush()
        except (BrokenPipeError, ValueError):
            pass

    return status


def estimate_summary(telemetry: Path, r_d_m: float, eta_l_d_rad: float, xi_f_d_rad: float,
                     window_s: float = ESTIMATE_WINDOW_S) -> dict[str, Any] | None:
    """Formation errors on the bridge's own estimate (telemetry.csv), set-point subtracted:
    settling time (SPEC band), RMS over the last ``window_s`` and the final errors. Not the
    SPEC metrics (those are on simulator truth, which a real flight does not have)."""
    import numpy as np

    from formation_bridge.metrics import in_band, settling_time
    from formation_bridge.physics.relative import wrap_pi

    if not telemetry.is_file():
        return None
    t, e_r, e_eta, e_xi, commanding = [], [], [], [], []
    with open(telemetry, newline="") as f:
        for row in csv.DictReader(f):
            try:
                r, eta, xi = float(row["est_r_m"]), float(row["est_eta_l_deg"]), float(row["est_xi_f_deg"])
                tt = float(row["t_s"])
            except (KeyError, TypeError, ValueError):
                continue  # no estimate yet (empty cells), or a cut-off last row
            t.append(tt)
            e_r.append(r - r_d_m)
            e_eta.append(float(wrap_pi(math.radians(eta) - eta_l_d_rad)))
            e_xi.append(math.radians(xi) - xi_f_d_rad)
            commanding.append(row.get("commanding") == "1")
    if not t:
        return None
    t_a, er, eeta, exi = (np.array(v) for v in (t, e_r, e_eta, e_xi))
    last = t_a >= t_a[-1] - window_s

    def rms(x):
        return float(np.sqrt(np.mean(x[last] ** 2)))

    return {"source": "the bridge's estimate (fly has no truth)", "ticks_with_estimate": len(t),
            "commanding_fraction": float(np.mean(commanding)),
            "settling_time_s": settling_time(t_a, in_band(er, eeta, exi)), "window_s": window_s,
            "range_rms_m": rms(er), "azimuth_rms_deg": math.degrees(rms(eeta)),
            "elevation_rms_deg": math.degrees(rms(exi)),
            "final": {"t_s": float(t_a[-1]), "e_r_m": float(er[-1]), "e_eta_deg": math.degrees(eeta[-1]),
                      "e_xi_deg": math.degrees(exi[-1])}}


def _clean(obj):
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return obj


def run_fly(opts: FlyOptions, stream: TextIO | None = None) -> dict[str, Any]:
    """Check everything, fly until stopped, write the run directory; the summary (``--json``).
    Human output goes to ``stream`` (default: stderr)."""
    from formation_bridge.commands.simulate import check_controller, no_policy_note
    from formation_bridge.companion.bridge import make_bridge, open_links, parse_link_url, run_bridge
    from formation_bridge.physics.airframe import load_airframe
    from formation_bridge.scenarios import load_scenario, require_pair

    stream = stream or sys.stderr
    _check(opts)
    for url, flag in ((opts.connect, "--connect"), (opts.sensor, "--sensor"), (opts.leader, "--leader")):
        if url is not None:
            parse_link_url(url, flag)  # a bad string: exit 2 before anything is loaded or created
    key = None
    if opts.signing_key:
        from formation_bridge.companion.signing import load_key

        key = load_key(opts.signing_key)
    scn = load_scenario(opts.scenario, load_airframe("aerosonde"))  # bad: exit 2 before anything exists
    require_pair(scn, "fly", source=opts.scenario)
    scn_name = scn.name
    # a bad gains file or policy, or both together: exit 2, nothing created; the note (no
    # policies/default) only once every input is good (the links open)
    policy_dir, who, note_due, law_gains = check_controller(opts.policy, opts.controller, opts.law_gains)
    created = opts.log is None or not Path(opts.log).exists()
    run_dir = _run_dir(opts.log, scn_name)
    links = None
    try:  # every input error before the first line of output, and no empty run directory left behind
        links = open_links(opts.connect, opts.sensor, opts.leader, sysid=opts.sysid, target_sysid=opts.target_sysid,
                           signing_key=key)
        setup = make_bridge(policy_dir, opts.scenario, target_sysid=opts.target_sysid,
                            leader_sysid=opts.leader_sysid, sysid=opts.sysid, rate_hz=opts.rate_hz,
                            law_gains=law_gains)
    except BaseException:
        for lk in {id(lk): lk for lk in (links or {}).values()}.values():
            lk.close()
        if created and run_dir.is_dir() and not any(run_dir.iterdir()):
            run_dir.rmdir()
        raise
    if note_due:
        stream.write(no_policy_note())
    if setup.controller_rate_hz and abs(setup.rate_hz - setup.controller_rate_hz) > 1e-9:
        stream.write(f"note: --rate {setup.rate_hz:g} Hz differs from the policy's control_hz "
                     f"{setup.controller_rate_hz:g} Hz it was trained at\n")
    core, scn = setup.core, setup.scenario
    f = scn.formation
    law = f" (law gains {law_gains})" if law_gains else ""
    stream.write(f"fly: {opts.connect} (sensor {opts.sensor or 'on --connect'}, leader "
                 f"{opts.leader or 'on --connect'}), autopilot sysid {opts.target_sysid}, leader sysid "
                 f"{opts.leader_sysid}, controller {who}{law}, set-point {scn.name} (r {f.range_m:g} m, eta_l "
                 f"{math.degrees(f.eta_l_rad):g} deg, xi_f {math.degrees(f.xi_f_rad):g} deg), {setup.rate_hz:g} Hz, "
                 f"signing {'on' if key else 'off'}; logging to {run_dir}; Ctrl-C ends the flight\n")
    waiting_for = f"a HEARTBEAT from the autopilot (sysid {opts.target_sysid}) on {opts.connect}"
    status = _status_printer(stream, waiting_for)
    bridge = run_bridge(core, log_dir=run_dir, idle_timeout_s=opts.idle_timeout_s, status=status, links=links)
    status(core)
    if stream.isatty():
        stream.write("\n")
    heard = core.last_heartbeat_s is not None or core.t_s is not None
    received = sum(lk["received"] + lk["bad"] for lk in bridge["links"].values())
    estimate = estimate_summary(run_dir / "telemetry.csv", f.range_m, f.eta_l_rad, f.xi_f_rad)
    kept = received > 0 or not created
    if not kept:  # nothing of a flight to keep: no run directory left behind
        shutil.rmtree(run_dir, ignore_errors=True)
        if opts.log is None and not any(run_dir.parent.iterdir()):
            run_dir.parent.rmdir()  # (the runs/ folder this flight made)
    summary = _clean({
        "run_dir": str(run_dir) if kept else None, "profile": opts.profile, "policy": who, "scenario": scn.name,
        "set_point": {"range_m": f.range_m, "eta_l_deg": math.degrees(f.eta_l_rad),
                      "xi_f_deg": math.degrees(f.xi_f_rad)},
        "rate_hz": setup.rate_hz, "sysid": opts.sysid, "target_sysid": opts.target_sysid,
        "leader_sysid": opts.leader_sysid, "connect": opts.connect, "sensor": opts.sensor, "leader": opts.leader,
        "signing": key is not None, "law_gains": law_gains, "end_reason": bridge["end_reason"],
        "autopilot_heard": heard,
        "wall_s": bridge["wall_s"], "autopilot_time_s": bridge.get("t_s"),
        "estimate": estimate,
        "bridge": {k: bridge.get(k) for k in ("ticks", "commands", "denied", "failed_holds", "fixes",
                                              "fixes_fused", "nonfinite_skipped", "ignored", "timesync_answered",
                                              "step_us_median", "step_us_p90", "events", "tlog_packets",
                                              "estimator", "links")}})
    if kept:
        (run_dir / "summary.json").write_text(json.dumps(summary, indent=1, allow_nan=False))
    if not heard and summary["end_reason"] not in STOP_SIGNALS:
        bad = sum(lk["bad"] for lk in bridge["links"].values())
        hint = (f"; {bad} frames failed the signature check: wrong --signing-key, or the autopilot does not sign?"
                if key is not None and bad else "")
        where = f"summary in {run_dir}" if kept else "no run directory kept: nothing was received"
        raise NoAutopilot(f"nothing heard from the autopilot (sysid {opts.target_sysid}) on {opts.connect} "
                          f"({bridge['end_reason']}{hint}); {where}")
    return summary


def format_fly_summary(summary: dict) -> str:
    from formation_bridge import paths

    b = summary.get("bridge") or {}
    est = summary.get("estimate") or {}
    lines = [f"fly ended: {summary['end_reason']} after {summary.get('autopilot_time_s') or 0:.1f} s autopilot time "
             f"({summary['wall_s']:.1f} s wall); {b.get('ticks', 0)} ticks, {b.get('commands', 0)} with setpoints, "
             f"{b.get('denied', 0)} commands denied, {b.get('fixes_fused', 0)}/{b.get('fixes', 0)} fixes fused; "
             f"bridge step {b.get('step_us_median') or 0:.0f} µs median"]
    if est:
        fin = est["final"]
        settle = est["settling_time_s"]
        lines.append(f"estimate (not truth): settled {'never' if settle is None else f'at {settle:.1f} s'}; last "
                     f"{est['window_s']:g} s RMS range {est['range_rms_m']:.2f} m, azimuth "
                     f"{est['azimuth_rms_deg']:.2f} deg, elevation {est['elevation_rms_deg']:.2f} deg; final e_r "
                     f"{fin['e_r_m']:+.2f} m, e_eta {fin['e_eta_deg']:+.2f} deg, e_xi {fin['e_xi_deg']:+.2f} deg")
    if not summary["autopilot_heard"]:
        lines.append(f"nothing heard from the autopilot (sysid {summary['target_sysid']}) on {summary['connect']}")
    lines.append(f"run directory: {paths.shown(summary['run_dir'])}" if summary["run_dir"] else
                 "no run directory kept: nothing was received")
    return "\n".join(lines)


__all__ = ["FlyOptions", "NoAutopilot", "PX4_REFUSAL", "estimate_summary", "format_fly_summary", "run_fly"]
