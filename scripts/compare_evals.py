#!/usr/bin/env python3
"""Compare saved `formation-bridge eval --json` results figure by figure, as BENCHMARKS.md does.

    python scripts/compare_evals.py law=law_a.json,law_b.json ours=pol_a.json,pol_b.json
                                    [--ref law] [--metric range_rms_m azimuth_rms_deg ...]
                                    [--decimals 2] [--json]

Each argument is ``NAME=FILE[,FILE...]``: one controller's results, possibly split over several
``eval`` runs (the 200-episode protocol runs its seven scenarios as two commands, one per core);
a scenario may appear in only one of a controller's files. The first name is the reference unless
``--ref`` names another. Prints one markdown table (a row per scenario, each metric as
``ref / other / ...``), then, for every other controller, the count of figures where it **leads**
(lower than the reference), **ties** or **trails**, compared at ``--decimals`` decimals as
printed (BENCHMARKS.md's rounding), and the ratio other / reference
of each figure. Only scenarios every controller has are compared; a metric that is null in
either (a median settling time that never came) is not counted.

The default metrics are the SPEC's three steady-state RMS figures, 21 over the seven shipped
scenarios; a dotted name reaches a nested figure (``post_settle.range_rms_m``). Lower is better
for every metric except ``success_rate``, ``closest_approach_m`` and ``mean_return``, which are
counted the other way round. A figure that is missing, null or not finite is not counted.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path


class BadInput(Exception):
    """A file or argument this script cannot use: one line, exit code 2."""


RMS_METRICS = ("range_rms_m", "azimuth_rms_deg", "elevation_rms_deg")
HIGHER_IS_BETTER = {"success_rate", "closest_approach_m", "mean_return"}
UNITS = {"range_rms_m": "m", "azimuth_rms_deg": "°", "elevation_rms_deg": "°", "range_max_m": "m",
         "azimuth_max_deg": "°", "elevation_max_deg": "°", "settling_time_s": "s", "overshoot_pct": "%",
         "success_rate": "", "closest_approach_m": "m", "roll_deg": "°", "airspeed_mps": "m/s"}


def load_results(files: list[Path]) -> dict[str, dict]:
    """Scenario name -> its entry of ``scenarios``, merged over ``files`` (a later file's entry
    for the same scenario replaces an earlier one's)."""
    merged: dict[str, dict] = {}
    for f in files:
        try:
            data = json.loads(Path(f).read_text())
            entries = {str(entry["scenario"]): entry for entry in data["scenarios"]}
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise BadInput(f"{f}: not an `eval --json` result ({exc.__class__.__name__}: {exc})") from None
        merged.update(entries)
    return merged


def figure(entry: dict, metric: str) -> float | None:
    """``entry[metric]``, a dotted name reaching into a nested figure (``post_settle.range_rms_m``,
    ``control_effort.roll_deg``); None where the result has no such figure (an older `eval`)."""
    value = entry
    for key in metric.split("."):
        if not isinstance(value, dict) or key not in value:
            return None
        value = value[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return None
    return value


def verdict(ref: float | None, other: float | None, decimals: int, metric: str) -> str | None:
    """"lead", "tie" or "trail" for ``other`` against ``ref`` at ``decimals`` decimals; None if
    either is missing (null in the JSON)."""
    if ref is None or other is None:
        return None
    a, b = round(float(ref), decimals), round(float(other), decimals)
    if a == b:
        return "tie"
    better = b > a if metric in HIGHER_IS_BETTER else b < a
    return "lead" if better else "trail"


def compare(results: dict[str, dict[str, dict]], ref: str, metrics: list[str], decimals: int) -> dict:
    """The comparison as data: the scenarios every controller has (in the reference's order), each
    controller's figures, and per non-reference controller its verdicts, counts and ratios."""
    names = list(results)
    scenarios = [s for s in results[ref] if all(s in results[n] for n in names)]
    table = {s: {n: {m: figure(results[n][s], m) for m in metrics} for n in names} for s in scenarios}
    out = {"reference": ref, "decimals": decimals, "metrics": metrics, "scenarios": scenarios, "table": table,
           "against_reference": {}}
    for n in names:
        if n == ref:
            continue
        counts = {"lead": 0, "tie": 0, "trail": 0}
        per: dict[str, dict[str, dict]] = {}
        for s in scenarios:
            for m in metrics:
                a, b = table[s][ref][m], table[s][n][m]
                v = verdict(a, b, decimals, m)
                if v is None:
                    continue
                counts[v] += 1
                ratio = None if not a else float(b) / float(a)
                per.setdefault(s, {})[m] = {"verdict": v, "ratio": ratio}
        out["against_reference"][n] = {"counts": counts, "figures": per}
    return out


def _unit(metric: str) -> str:
    return UNITS.get(metric.rsplit(".", 1)[-1], "")


def _fmt(value, decimals: int) -> str:
    return "—" if value is None else f"{value:.{decimals}f}"


def _ratio(r: float | None) -> str:
    return "—" if r is None else f"{r:.3f}×"


def markdown(cmp: dict) -> str:
    names = list(next(iter(cmp["table"].values())).keys()) if cmp["table"] else [cmp["reference"]]
    d, metrics = cmp["decimals"], cmp["metrics"]
    head = " / ".join(names)
    lines = [f"| scenario | {' | '.join(f'{m} ({head})' for m in metrics)} |",
             "|---|" + "---|" * len(metrics)]
    for s in cmp["scenarios"]:
        cells = []
        for m in metrics:
            unit = _unit(m)
            cells.append(" / ".join(_fmt(cmp["table"][s][n][m], d) for n in names) + (f" {unit}" if unit else ""))
        lines.append(f"| {s} | {' | '.join(cells)} |")
    for n, res in cmp["against_reference"].items():
        c = res["counts"]
        total = sum(c.values())
        lines.append("")
        lines.append(f"{n} against {cmp['reference']} at {d} decimals: leads on {c['lead']} of {total}, "
                     f"ties {c['tie']}, trails on {c['trail']}")
        for s, figs in res["figures"].items():
            parts = [f"{m} {f['verdict']} ({_ratio(f['ratio'])})" for m, f in figs.items()]
            lines.append(f"- {s}: " + ", ".join(parts))
    return "\n".join(lines)


def parse_spec(spec: str) -> tuple[str, list[Path]]:
    name, sep, files = spec.partition("=")
    paths = [Path(f) for f in files.split(",") if f]
    if not sep or not name or not paths:
        raise BadInput(f"{spec!r}: expected NAME=FILE[,FILE...]")
    return name, paths


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", metavar="NAME=FILE[,FILE...]")
    p.add_argument("--ref", default=None, help="the reference controller's NAME (default: the first)")
    p.add_argument("--metric", nargs="+", default=list(RMS_METRICS))
    p.add_argument("--decimals", type=int, default=2)
    p.add_argument("--json", action="store_true", help="print the comparison as JSON instead")
    args = p.parse_args(argv)
    try:
        return _run(args)
    except BadInput as exc:
        print(f"compare_evals: {exc}", file=sys.stderr)
        return 2


def _run(args: argparse.Namespace) -> int:
    results = {}
    for spec in args.runs:
        name, files = parse_spec(spec)
        if name in results:
            raise BadInput(f"{name!r} named twice")
        results[name] = load_results(files)
    ref = args.ref or next(iter(results))
    if ref not in results:
        raise BadInput(f"--ref {ref!r} is not one of {', '.join(results)}")
    if args.decimals < 0:
        raise BadInput(f"--decimals {args.decimals}: must be 0 or more")
    cmp = compare(results, ref, args.metric, args.decimals)
    for m in args.metric:
        if all(v[m] is None for row in cmp["table"].values() for v in row.values()):
            raise BadInput(f"--metric {m}: no result has this figure (a typo? e.g. range_rms_m, "
                           "post_settle.azimuth_rms_deg)")
    print(json.dumps(cmp, indent=1) if args.json else markdown(cmp))
    return 0


if __name__ == "__main__":
    sys.exit(main())
