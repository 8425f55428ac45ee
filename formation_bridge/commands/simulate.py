"""``formation-bridge sim``: the world and the bridge as separate processes over loopback UDP.

1. ``python -m formation_bridge.sim.flight_controller`` (follower FC, leader FC, relative sensor around the
   JSBSim twin; lockstep) binds three ephemeral loopback ports and reports them;
2. ``python -m formation_bridge.companion.bridge`` connects to them (``udpout:``), flies the follower
   with the policy (or the classical baseline) and logs ``mavlink.tlog`` + ``telemetry.csv``;
3. afterwards: SPEC metrics on the simulator's truth (``truth.csv`` from the FC process),
   truth columns joined into ``telemetry.csv``, ``summary.json``, PNG plots.

The run directory is ``<out>/<UTC timestamp>-<scenario>/`` (default ``runs/``).
"""

from __future__ import annotations

import csv
import datetime
import json
import math
import os
import select
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from formation_bridge import paths
from formation_bridge.errors import InputError
from formation_bridge.metrics import BAND_AZIMUTH_RAD, BAND_ELEVATION_RAD, BAND_RANGE_M

TRUTH_FILE = "truth.csv"


def utc_stamp() -> str:
    return datetime.datetime.now(datetime.timezone.utc).strftime("%Y%m%dT%H%M%SZ")


PARTIAL = ".partial"
"""Suffix of a run directory being written; it is renamed to its final name once complete."""


def make_run_dir(parent: Path, scenario: str, suffix: str = "") -> Path:
    """A new ``<parent>/<UTC timestamp>-<scenario>[-k]<suffix>`` (``-k`` if the name is taken this second).

    With ``suffix`` (:data:`PARTIAL`) the final name (without it) is free too, so the caller can
    rename the finished directory to it. A parent that cannot hold it is bad input.
    """
    stamp = f"{utc_stamp()}-{scenario}"
    for k in range(1000):
        name = stamp if k == 0 else f"{stamp}-{k}"
        run_dir = parent / (name + suffix)
        if (parent / name).exists() or (parent / (name + PARTIAL)).exists():
            continue  # taken, finished or being written (by sim, or by fly in the same second)
        try:
            run_dir.mkdir(parents=True, exist_ok=False)
            return run_dir
        except FileExistsError:
            continue
        except OSError as err:
            raise InputError(f"cannot create the run directory ({err.strerror})", source=str(parent)) from None
    raise InputError("too many runs with the same timestamp", source=str(parent))


def read_json_line(proc: subprocess.Popen, timeout_s: float) -> dict | None:
    """The next JSON line a child process (fc_sim) prints, None after ``timeout_s``, for a blank
    line or for a line that is not JSON (skipped, noted on stderr); EOFError once it has closed
    its output."""
    ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
    if not ready:
        return None
    line = proc.stdout.readline()
    if not line:
        raise EOFError
    if not line.strip():
        return None
    try:
        event = json.loads(line)
    except json.JSONDecodeError:
        event = None
    if isinstance(event, dict):
        return event
    # a stray print in the child: not an event; say so, one line per line, and carry on
    sys.stderr.write(f"note: not a JSON event from the child process (skipped): {line.strip()[:120]!r}\n")
    return None


def no_policy_note() -> str:
    """What ``sim`` and ``fly`` say when they fall back on the law for want of ``policies/default``."""
    return (f"note: no policy at {paths.policies_dir() / 'default'} yet: flying the classical baseline "
            "controller (formation_bridge.control.baseline) instead\n")


def resolve_controller(policy: str | None, controller: str | None = None) -> tuple[Any, str | None, str]:
    """(the loaded policy or None, its directory or None, a description): ``controller``
    "baseline" (``--controller baseline``) the classical guidance law, "mpc" the MPC, else ``policy``, else
    ``policies/default``, else the law (the caller writes :func:`no_policy_note`). A given but bad
    directory: InputError."""
    from formation_bridge.control.policy import load_policy

    if controller == "baseline":
        return None, None, "baseline"
    if controller == "mpc":  # (the bridge's name for it: companion.bridge.MPC_CONTROLLER)
        return None, "mpc", "mpc"
    if policy is not None:
        return load_policy(policy), str(policy), str(policy)  # InputError names what is wrong
    default = paths.policies_dir() / "default"
    if (default / "policy.yaml").is_file():
        return load_policy(default), str(default), str(default)
    return None, None, "baseline"


def check_controller(policy: str | None, controller: str | None,
                     law_gains: str | None) -> tuple[str | None, str, bool, str | None]:
    """The controller inputs of ``sim``, ``sim --follower-endpoint`` and ``fly`` checked, each file
    read once: the ``--law-gains`` file (:func:`~formation_bridge.companion.bridge.load_law_gains`), the
    policy (:func:`resolve_controller`) and the two together (a residual policy refuses other
    gains: :func:`~formation_bridge.companion.bridge.check_law_gains_policy`). Bad input: InputError (exit 2,
    before anything starts).

    Returns (policy directory or None, description, whether :func:`no_policy_note` is due, the
    gains file's absolute path or None). The note is the caller's to write, once nothing but a
    runtime failure (exit 1) can follow: a note before an exit-2 error line would make two lines."""
    from formation_bridge.companion.bridge import check_law_gains_policy, load_law_gains

    if law_gains is not None:
        load_law_gains(law_gains)  # a bad file: exit 2 before anything starts
    loaded, policy_dir, who = resolve_controller(policy, controller)
    if law_gains is not None:
        check_law_gains_policy(law_gains, loaded)  # a residual policy: exit 2
        law_gains = str(Path(law_gains).resolve())
    return policy_dir, who, policy_dir is None and controller is None, law_gains


@dataclass
class RunSetup:
    """What ``sim`` (:func:`run_sim`) and ``sim --follower-endpoint``
    (:func:`formation_bridge.sim.external_world.run_external_sim`) share before their processes start."""

    scn: Any
    duration: float
    run_dir: Path
    """Written under ``<name>.partial`` and renamed to ``final_dir`` once complete."""
    final_dir: Path
    scenario_arg: str
    env: dict[str, str]
    policy_dir: str | None
    who: str
    signing_key: str | None
    """The key file's absolute path (each process reads it itself; the key is never on a command line)."""
    law_gains: str | None = None
    """The ``--law-gains`` file's absolute path (checked here; the bridge process reads it itself)."""
    note_due: bool = False
    """:func:`no_policy_note` is to be written, by the caller, once no input error can follow."""


def prepare_run(scenario: str, policy: str | None, duration_s: float | None, out: str | None,
                signing_key: str | None, law_gains: str | None = None, controller: str | None = None) -> RunSetup:
    """Check the inputs (InputError, exit 2, before anything starts) and make the run directory.
    The no-policy note is left to the caller (``note_due``): the external mode still has an
    input to check once its world process runs (is the endpoint an ArduPlane?)."""
    from formation_bridge.physics.airframe import load_airframe
    from formation_bridge.scenarios import load_scenario, require_pair, scenario_path

    scn = load_scenario(scenario, load_airframe(None))  # unknown name, bad file, unflyable: InputError
    require_pair(scn, "sim", source=scenario)
    if signing_key is not None:
        from formation_bridge.companion.signing import load_key

        load_key(signing_key)  # a bad or too-open key file: exit 2 before anything starts
        signing_key = str(Path(signing_key).resolve())
    policy_dir, who, note_due, law_gains = check_controller(policy, controller, law_gains)
    # written under <name>.partial (a SIGKILL leaves it there, its logs readable to the last
    # packet) and renamed to <name> once complete: a run directory is never half-written under its name
    run_dir = make_run_dir(Path(out) if out else paths.runs_dir(), scn.name, PARTIAL)
    return RunSetup(scn, float(duration_s or scn.duration_s), run_dir, run_dir.with_name(run_dir.name[:-len(PARTIAL)]),
                    str(scenario_path(scenario).resolve()), {**os.environ, "MAVLINK20": "1"}, policy_dir, who,
                    signing_key, law_gains, note_due)


def start_world(setup: RunSetup, module: str, seed: int, extra: list[str], log_name: str) -> subprocess.Popen:
    """The world process (``python -m <module>``: fc_sim, or the external mode's world) flying the
    run's scenario, seed and duration, writing the truth log and ``log_name`` into the run directory."""
    cmd = [sys.executable, "-m", module, *extra, "--scenario", setup.scenario_arg, "--seed", str(seed),
           "--duration", repr(setup.duration), "--truth-log", str(setup.run_dir / TRUTH_FILE)]
    if setup.signing_key:
        cmd += ["--signing-key", setup.signing_key]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=open(setup.run_dir / log_name, "w"),  # noqa: SIM115
                            text=True, env=setup.env)


def start_bridge(setup: RunSetup, autopilot_port: int, leader_port: int, sensor_port: int,
                 extra: list[str]) -> subprocess.Popen:
    """The bridge process on the three loopback ports, logging into the run directory."""
    url = "udpout:127.0.0.1:{}"
    cmd = [sys.executable, "-m", "formation_bridge.companion.bridge", "--connect", url.format(autopilot_port),
           "--leader", url.format(leader_port), "--sensor", url.format(sensor_port),
           "--scenario", setup.scenario_arg, *extra, "--log", str(setup.run_dir)]
    if setup.policy_dir:
        cmd += ["--policy", setup.policy_dir]
    if setup.signing_key:
        cmd += ["--signing-key", setup.signing_key]
    if setup.law_gains:
        cmd += ["--law-gains", setup.law_gains]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=open(setup.run_dir / "bridge.log", "w"),  # noqa: SIM115
                            text=True, env=setup.env)


def status_text(line: dict, duration: float) -> str:
    """The live status line of a world's ``status`` event (with the speed-up when it reports wall time)."""
    speed = f"x{line['t_s'] / max(line['wall_s'], 1e-9):.1f} " if "wall_s" in line else ""
    return (f"\r t {line['t_s']:6.1f}/{duration:.0f} s  r {line['r']:6.1f} m  e_r {line['e_r']:+7.1f} m"
            f"  e_eta {line['e_eta_deg']:+7.1f} deg  e_xi {line['e_xi_deg']:+5.1f} deg  "
            f"{line['mode']}{' cmd' if line['forced'] else ''}  {speed}")


def bridge_failed(run_dir: Path, returncode: int | None) -> RuntimeError:
    """The error for a bridge that exited without its summary: its code and its log's last line."""
    log = run_dir / "bridge.log"
    last = log.read_text().strip().splitlines()[-1:] if log.is_file() else []
    return RuntimeError(f"the bridge exited with {returncode}{': ' + last[0] if last else ''} (see {log})")


def stop_processes(*procs: subprocess.Popen | None) -> None:
    """Terminate what still runs (10 s to exit, then killed)."""
    for proc in procs:
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()


def finish_run(setup: RunSetup, summary: dict[str, Any], truth: dict[str, np.ndarray], plots: bool,
               index_of=None) -> None:
    """Truth into telemetry.csv (:func:`join_truth`), summary.json, the plots; then the run
    directory takes its final name."""
    join_truth(setup.run_dir / "telemetry.csv", truth, index_of)
    (setup.run_dir / "summary.json").write_text(json.dumps(summary, indent=1, allow_nan=False))
    if plots:
        make_plots(setup.run_dir, truth)
    setup.run_dir.rename(setup.final_dir)


def run_sim(scenario: str = "circle_paper", policy: str | None = None, duration_s: float | None = None,
            seed: int = 0, realtime: bool = False, out: str | None = None, plots: bool = True,
            quiet: bool = False, signing_key: str | None = None, law_gains: str | None = None,
            controller: str | None = None) -> dict[str, Any]:
    """Run both processes; ``signing_key`` (a key file path, checked here first) turns on MAVLink 2
    signing in both: each process reads the file itself, the key never appears on a command line.
    ``law_gains`` (a YAML file, checked here first) sets the guidance law's gains in the bridge;
    ``controller`` "baseline" flies the law instead of a policy."""
    setup = prepare_run(scenario, policy, duration_s, out, signing_key, law_gains, controller)
    if setup.note_due:  # every input is good: only runtime failures (exit 1) from here on
        sys.stderr.write(no_policy_note())
    run_dir, duration = setup.run_dir, setup.duration
    fc = start_world(setup, "formation_bridge.sim.flight_controller", seed, ["--realtime"] if realtime else [],
                     "fc_sim.log")
    bridge = None
    try:
        try:
            ready = read_json_line(fc, 60.0)
        except EOFError:
            ready = None
        if not ready or ready.get("event") != "ready":
            raise RuntimeError(f"the simulated FC did not start: {ready}")
        ports = ready["ports"]
        bridge = start_bridge(setup, ports["follower"], ports["leader"], ports["sensor"],
                              ["--until", repr(duration), "--idle-timeout", "15"])
        done = None
        while done is None:
            try:
                line = read_json_line(fc, 30.0)
            except EOFError:
                raise RuntimeError(f"the simulated FC exited with {fc.wait(10)} (see {run_dir}/fc_sim.log)") from None
            if line is None:
                continue
            if line.get("event") == "status" and not quiet:
                sys.stderr.write(status_text(line, duration))
                sys.stderr.flush()
            elif line.get("event") == "done":
                done = line
        if not quiet:
            sys.stderr.write("\n")
        try:
            bridge.wait(20)
        except subprocess.TimeoutExpired:
            bridge.terminate()
            bridge.wait(10)
        if bridge.returncode != 0:
            raise bridge_failed(run_dir, bridge.returncode)
        bridge_out = bridge.stdout.read().strip().splitlines()
        bridge_summary = json.loads(bridge_out[-1]) if bridge_out else json.loads(
            (run_dir / "bridge.json").read_text())
    finally:
        stop_processes(fc, bridge)
    truth = read_truth(run_dir / TRUTH_FILE)
    summary = summarize(setup.scn, truth, done, bridge_summary, setup.who, duration)
    summary["run_dir"] = str(setup.final_dir)
    summary["sim_speedup"] = done.get("sim_speedup")
    summary["clock"] = "realtime" if realtime else "lockstep"
    summary["law_gains"] = setup.law_gains
    summary["signing"] = ({"fc": done.get("signing"),
                           "bridge": {k: v.get("signing") for k, v in (bridge_summary.get("links") or {}).items()}}
                          if setup.signing_key else None)
    finish_run(setup, summary, truth, plots)
    return summary


def read_truth(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    cols: dict[str, np.ndarray] = {}
    for key in rows[0] if rows else []:
        if key == "mode":
            cols[key] = np.array([r[key] for r in rows])
        else:
            cols[key] = np.array([float(r[key]) for r in rows])
    return cols


def truth_window(truth: dict[str, np.ndarray], t0_s: float, t1_s: float | None = None) -> dict[str, Any]:
    """RMS and max |error| of the truth between two FC times (to the end by default), whether every
    sample is inside the SPEC settle band (:func:`formation_bridge.metrics.in_band`), and the share
    of samples flown on the bridge's roll (``roll_forced``)."""
    from formation_bridge.metrics import in_band

    t = truth["t_s"]
    sel = (t >= t0_s) & (t <= (t[-1] if t1_s is None else t1_s))
    out: dict[str, Any] = {"from_s": t0_s, "to_s": float(t[sel][-1]) if sel.any() else None}
    for key in ("e_r_m", "e_eta_deg", "e_xi_deg"):
        x = truth[key][sel]
        out[f"{key}_rms"] = float(np.sqrt(np.mean(x ** 2)))
        out[f"{key}_max"] = float(np.max(np.abs(x)))
    out["in_band"] = bool(np.all(in_band(truth["e_r_m"][sel], np.radians(truth["e_eta_deg"][sel]),
                                         np.radians(truth["e_xi_deg"][sel]))))
    out["forced_share"] = float(np.mean(truth["roll_forced"][sel]))
    return out


def summarize(scn, truth: dict[str, np.ndarray], fc_done: dict, bridge: dict, who: str, duration: float) -> dict:
    from formation_bridge.metrics import aggregate, episode_metrics

    keep = truth["t_s"] > 0  # as eval: one sample after each control step
    t = truth["t_s"][keep]
    metrics = episode_metrics(
        t, truth["e_r_m"][keep], np.radians(truth["e_eta_deg"][keep]), np.radians(truth["e_xi_deg"][keep]),
        np.radians(truth["roll_sp_deg"][keep]), truth["airspeed_sp_mps"][keep],
        settle_by_s=min(scn.settle_by_s, duration), steady_window_s=min(scn.steady_window_s, duration),
        failed=bool(fc_done.get("failed")), range_m=truth["r_m"][keep], post_settle_from_s=scn.settle_by_s)
    entry = aggregate(scn.name, [metrics], bridge.get("step_us_median"))
    overall = dict(entry)
    overall.pop("scenario")

    def clean(obj):
        if isinstance(obj, float) and not math.isfinite(obj):
            return None
        if isinstance(obj, dict):
            return {k: clean(v) for k, v in obj.items()}
        if isinstance(obj, list):
            return [clean(v) for v in obj]
        return obj

    return clean({"scenarios": [entry], "overall": overall, "policy": who, "duration_s": duration,
                  "end_reason": fc_done.get("end_reason") or None,
                  "lockstep_timeouts": fc_done.get("lockstep_timeouts"),
                  "setpoint_latency_us": fc_done.get("setpoint_latency_us"),
                  "bridge": {k: bridge.get(k) for k in ("ticks", "commands", "denied", "failed_holds", "fixes",
                                                        "fixes_fused", "step_us_median", "step_us_p90", "events",
                                                        "tlog_packets", "estimator", "control_rate_hz",
                                                        "control_rate_warning", "limits")},
                  "control_rate_hz": bridge.get("control_rate_hz"),
                  "fc": fc_done.get("fc")})


TRUTH_JOIN = ("r_m", "eta_l_deg", "xi_f_deg", "e_r_m", "e_eta_deg", "e_xi_deg", "leader_n_m", "leader_e_m",
              "leader_d_m", "follower_n_m", "follower_e_m", "follower_d_m")


def join_truth(telemetry: Path, truth: dict[str, np.ndarray], index_of=None) -> None:
    """Add the simulator's truth to every row of telemetry.csv (atomic rewrite): the truth row
    ``index_of(row's time text)`` (None: no truth for that row); by default the row of the same
    autopilot time (sim's lockstep clock is the truth's)."""
    if not telemetry.is_file():
        return
    if index_of is None:
        index_of = {f"{t:.3f}": i for i, t in enumerate(truth["t_s"])}.get
    with open(telemetry, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        return
    head, body = rows[0], rows[1:]
    tmp = telemetry.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow([*head, *(f"truth_{k}" for k in TRUTH_JOIN)])
        for row in body:
            i = index_of(row[0]) if row else None
            w.writerow([*row, *(("" if i is None else f"{truth[k][i]:.4f}") for k in TRUTH_JOIN)])
    tmp.replace(telemetry)


def _break_at_wraps(e_deg: np.ndarray) -> np.ndarray:
    """An angle error with NaN where it jumps across the +-180 deg wrap, so no line is drawn there."""
    out = e_deg.copy()
    jumps = np.flatnonzero(np.abs(np.diff(e_deg)) > 180.0)
    out[jumps + 1] = np.nan
    return out


def _error_limits(e: np.ndarray, band: float) -> tuple[float, float]:
    """y-limits that show the steady state: the second half of the run (at least 3 bands), with margin."""
    tail = e[len(e) // 2:]
    tail = tail[np.isfinite(tail)]
    span = max(3.0 * band, float(np.max(np.abs(tail))) * 1.3 if tail.size else 0.0)
    return -span, span


def make_plots(run_dir: Path, truth: dict[str, np.ndarray]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = truth["t_s"]
    fig, ax = plt.subplots(figsize=(7, 7))
    ax.plot(truth["leader_e_m"], truth["leader_n_m"], color="red", label="leader")
    ax.plot(truth["follower_e_m"], truth["follower_n_m"], color="blue", label="follower")
    for who, color in (("leader", "red"), ("follower", "blue")):  # o: start, square: end
        ax.plot(truth[f"{who}_e_m"][:1], truth[f"{who}_n_m"][:1], "o", color=color)
        ax.plot(truth[f"{who}_e_m"][-1:], truth[f"{who}_n_m"][-1:], "s", color=color)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal")
    ax.legend()
    ax.set_title("top-down trajectory (truth; o start, square end)")
    fig.savefig(run_dir / "trajectory.png", dpi=100)
    plt.close(fig)

    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    axes[0].plot(t, truth["roll_sp_deg"], label="roll setpoint")
    axes[0].plot(t, truth["follower_roll_deg"], label="roll", alpha=0.7)
    axes[0].set_ylabel("deg")
    axes[1].plot(t, truth["airspeed_sp_mps"], label="airspeed setpoint")
    axes[1].plot(t, truth["follower_airspeed_mps"], label="airspeed", alpha=0.7)
    axes[1].plot(t, truth["leader_airspeed_mps"], label="leader airspeed", alpha=0.7)
    axes[1].set_ylabel("m/s")
    axes[2].plot(t, truth["altitude_sp_m"], label="altitude setpoint")
    axes[2].plot(t, -truth["follower_d_m"], label="altitude", alpha=0.7)
    axes[2].set_ylabel("m")
    axes[2].set_xlabel("t (s)")
    for a in axes:
        a.legend(loc="upper right", fontsize=8)
        a.grid(alpha=0.3)
    fig.suptitle("follower commands (as applied by the FC)")
    fig.savefig(run_dir / "commands.png", dpi=100)
    plt.close(fig)

    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    clipped = False
    for a, key, label, band in ((axes[0], "e_r_m", "e_r (m)", BAND_RANGE_M),
                                (axes[1], "e_eta_deg", "e_eta (deg)", math.degrees(BAND_AZIMUTH_RAD)),
                                (axes[2], "e_xi_deg", "e_xi (deg)", math.degrees(BAND_ELEVATION_RAD))):
        e = np.asarray(truth[key], dtype=float)
        a.plot(t, _break_at_wraps(e) if key != "e_r_m" else e)
        a.axhspan(-band, band, color="green", alpha=0.15)
        lo, hi = _error_limits(e, band)
        clipped |= bool(np.any((e < lo) | (e > hi)))
        a.set_ylim(lo, hi)
        a.set_ylabel(label)
        a.grid(alpha=0.3)
    axes[2].set_xlabel("t (s)")
    fig.suptitle("formation errors (truth; settle band shaded)"
                 + ("\ny-axis scaled to the run's second half: the approach runs off it" if clipped else ""))
    fig.savefig(run_dir / "errors.png", dpi=100)
    plt.close(fig)


def format_summary(summary: dict) -> str:
    from formation_bridge.learning.evaluate import format_table

    lines = [format_table(summary)]
    lat = summary.get("setpoint_latency_us") or {}
    b = summary.get("bridge") or {}
    law = f" (law gains {summary['law_gains']})" if summary.get("law_gains") else ""
    lines.append(f"controller: {paths.shown(summary['policy'])}{law}   "
                 f"sim speed-up x{summary.get('sim_speedup') or 0:.1f} ({summary.get('clock', 'lockstep')})   "
                 f"bridge step {b.get('step_us_median') or 0:.0f} µs median   setpoint latency "
                 f"{lat.get('median', float('nan')):.0f} µs median   "
                 f"lockstep timeouts {summary.get('lockstep_timeouts')}")
    lines.extend(bridge_lines(summary))
    if summary.get("end_reason"):
        lines.append(f"ended early: {summary['end_reason']}")
    lines.append(f"run directory: {paths.shown(summary['run_dir'])}")
    return "\n".join(lines)


def bridge_lines(summary: dict) -> list[str]:
    """The achieved control rate (and its warning), the limits flown inside with their sources, and
    the refused commands, for the human summaries of ``sim`` (both kinds)."""
    b = summary.get("bridge") or {}
    rate = b.get("control_rate_hz")
    lines = [f"control rate {rate:.2f} Hz achieved (setpoints per autopilot second)" if rate is not None
             else "control rate: no setpoints sent"]
    if b.get("control_rate_warning"):
        lines.append(b["control_rate_warning"])
    limits = b.get("limits") or {}
    if limits:
        lines.append("limits: " + ", ".join(f"{name} {v['value']:g} ({v['source']})" for name, v in limits.items()))
    lines.append(f"refused commands: {b.get('denied') or 0}")
    return lines


__all__ = ["bridge_lines", "format_summary", "join_truth", "make_plots", "read_truth", "resolve_controller", "run_sim",
           "summarize"]
