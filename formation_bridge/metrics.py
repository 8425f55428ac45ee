"""Formation metrics of the SPEC, from per-step time series of simulator truth.

All functions are pure. Inputs are one episode's arrays sampled every control step:
``t_s`` (T,), errors ``e_r`` (m), ``e_eta`` and ``e_xi`` (rad, e_eta already wrapped to
(-pi, pi]), and the commands (roll rad, airspeed m/s).

- Settle band: |e_r| <= 2 m, |e_eta| <= 3 deg, |e_xi| <= 3 deg. ``settling_time_s``: the
  earliest time after which the state stays in the band to the end (None if never).
- ``success``: settled by ``settle_by_s`` and no crash/NaN/stall/envelope violation.
- Steady state: the last ``steady_window_s``: RMS and max of |e_r|, |e_eta|, |e_xi|.
- Post-settle: RMS of the same errors from ``settle_by_s`` to the end (NaN if the episode ends
  first): every manoeuvre after the time an episode must have settled by, where the steady
  window sees only its last ``steady_window_s`` (a scenario's leader may do its hardest part
  before that window opens).
- ``in_band_pct``: % of the post-settle window spent inside the settle band: how much of the
  time the formation was held; on manoeuvring scenarios the figure to read beside ``success``.
- ``overshoot_pct``: largest excursion of e_r past zero after its first zero crossing, in %
  of |e_r(0)| (0 if it never crosses).
- ``control_effort``: RMS of the per-step change of each command (roll in deg, airspeed m/s).
- ``closest_approach_m``: the smallest range to the leader over the whole episode (given the
  range series; a safety figure: the env ends an episode as a collision below 3 m). In a
  formation, each follower's is to the nearest other aircraft.

A formation (several followers) is scored per follower (:func:`aggregate` of its episodes) and
as a whole by :func:`formation_aggregate`: each top-level figure is the worst follower's.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

BAND_RANGE_M = 2.0
BAND_AZIMUTH_RAD = math.radians(3.0)
BAND_ELEVATION_RAD = math.radians(3.0)


class EpisodeMetrics(NamedTuple):
    success: bool
    settling_time_s: float | None
    range_rms_m: float
    azimuth_rms_deg: float
    elevation_rms_deg: float
    range_max_m: float
    azimuth_max_deg: float
    elevation_max_deg: float
    overshoot_pct: float
    control_effort_roll_deg: float
    control_effort_airspeed_mps: float
    failed: bool
    """Crash, NaN, stall, lost leader or envelope violation."""
    closest_approach_m: float = float("nan")
    """Smallest range to the leader over the episode (NaN when no range series was given)."""
    post_settle_range_rms_m: float = float("nan")
    """RMS range error from ``settle_by_s`` to the end (NaN if the episode ends before it)."""
    post_settle_azimuth_rms_deg: float = float("nan")
    post_settle_elevation_rms_deg: float = float("nan")
    in_band_pct: float = float("nan")
    """% of the samples from ``settle_by_s`` to the end inside the settle band (NaN if none)."""
    post_settle_samples: int = 0
    """How many samples that window holds (``aggregate`` weighs ``in_band_pct`` by it)."""


def in_band(e_r: np.ndarray, e_eta: np.ndarray, e_xi: np.ndarray) -> np.ndarray:
    return (np.abs(e_r) <= BAND_RANGE_M) & (np.abs(e_eta) <= BAND_AZIMUTH_RAD) & (np.abs(e_xi) <= BAND_ELEVATION_RAD)


def settling_time(t_s: np.ndarray, band: np.ndarray) -> float | None:
    """Earliest time after which ``band`` holds to the end; None if it does not hold at the end."""
    if len(band) == 0 or not band[-1]:
        return None
    outside = np.nonzero(~band)[0]
    first = 0 if len(outside) == 0 else outside[-1] + 1
    return float(t_s[first])


def overshoot_pct(e_r: np.ndarray) -> float:
    """Largest excursion past zero after the first zero crossing of e_r, in % of |e_r(0)|."""
    if len(e_r) == 0 or e_r[0] == 0:
        return 0.0
    sign0 = np.sign(e_r[0])
    crossed = np.nonzero(np.sign(e_r) != sign0)[0]
    if len(crossed) == 0:
        return 0.0
    after = e_r[crossed[0]:]
    excursion = np.max(-sign0 * after)
    return float(max(excursion, 0.0) / abs(e_r[0]) * 100.0)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else float("nan")


def episode_metrics(
    t_s: np.ndarray,
    e_r: np.ndarray,
    e_eta: np.ndarray,
    e_xi: np.ndarray,
    roll_cmd_rad: np.ndarray,
    airspeed_cmd_mps: np.ndarray,
    *,
    settle_by_s: float,
    steady_window_s: float,
    failed: bool = False,
    range_m: np.ndarray | None = None,
    post_settle_from_s: float | None = None,
) -> EpisodeMetrics:
    """The SPEC metrics of one episode (module docstring); the post-settle window starts at
    ``post_settle_from_s`` (None: ``settle_by_s``; ``sim`` passes the scenario's own when a short
    ``--duration`` moves ``settle_by_s`` to the end)."""
    t_s = np.asarray(t_s, dtype=float)
    band = in_band(e_r, e_eta, e_xi)
    settle = settling_time(t_s, band)
    steady = t_s >= (t_s[-1] - steady_window_s + 1e-9) if len(t_s) else np.zeros(0, bool)
    post = t_s >= (settle_by_s if post_settle_from_s is None else post_settle_from_s) - 1e-9
    success = (not failed) and settle is not None and settle <= settle_by_s
    return EpisodeMetrics(
        success=bool(success),
        settling_time_s=settle,
        range_rms_m=_rms(e_r[steady]),
        azimuth_rms_deg=math.degrees(_rms(e_eta[steady])),
        elevation_rms_deg=math.degrees(_rms(e_xi[steady])),
        range_max_m=float(np.max(np.abs(e_r[steady]))) if steady.any() else float("nan"),
        azimuth_max_deg=math.degrees(float(np.max(np.abs(e_eta[steady])))) if steady.any() else float("nan"),
        elevation_max_deg=math.degrees(float(np.max(np.abs(e_xi[steady])))) if steady.any() else float("nan"),
        overshoot_pct=overshoot_pct(np.asarray(e_r)),
        control_effort_roll_deg=math.degrees(_rms(np.diff(roll_cmd_rad))) if len(roll_cmd_rad) > 1 else 0.0,
        control_effort_airspeed_mps=_rms(np.diff(airspeed_cmd_mps)) if len(airspeed_cmd_mps) > 1 else 0.0,
        failed=bool(failed),
        closest_approach_m=float(np.min(range_m)) if range_m is not None and len(range_m) else float("nan"),
        post_settle_range_rms_m=_rms(e_r[post]),
        post_settle_azimuth_rms_deg=math.degrees(_rms(e_eta[post])),
        post_settle_elevation_rms_deg=math.degrees(_rms(e_xi[post])),
        in_band_pct=float(100.0 * np.mean(band[post])) if post.any() else float("nan"),
        post_settle_samples=int(np.count_nonzero(post)),
    )


def _median(values: list[float | None]) -> float | None:
    finite = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.median(finite)) if finite else None


def _least(values: list[float]) -> float | None:
    finite = [v for v in values if math.isfinite(v)]
    return float(min(finite)) if finite else None


def _pooled_rms(values: list[float]) -> float | None:
    finite = [v for v in values if math.isfinite(v)]
    return float(np.sqrt(np.mean(np.square(finite)))) if finite else None


def aggregate(scenario: str, episodes: list[EpisodeMetrics], policy_step_us: float | None) -> dict[str, Any]:
    """One SPEC ``scenarios[]`` entry: success rate, pooled RMS, worst max, median settling/overshoot.

    RMS values pool the episodes' mean squares (the post-settle ones over the episodes that
    reached ``settle_by_s``); maxima take the worst episode; settling time and overshoot are
    medians (over the episodes that settled, for the settling time).
    """
    def worst(name: str) -> float | None:
        vals = [getattr(m, name) for m in episodes if math.isfinite(getattr(m, name))]
        return float(max(vals)) if vals else None

    return {
        "scenario": scenario,
        "episodes": len(episodes),
        "success_rate": float(np.mean([m.success for m in episodes])) if episodes else 0.0,
        "range_rms_m": _pooled_rms([m.range_rms_m for m in episodes]),
        "azimuth_rms_deg": _pooled_rms([m.azimuth_rms_deg for m in episodes]),
        "elevation_rms_deg": _pooled_rms([m.elevation_rms_deg for m in episodes]),
        "range_max_m": worst("range_max_m"),
        "azimuth_max_deg": worst("azimuth_max_deg"),
        "elevation_max_deg": worst("elevation_max_deg"),
        "settling_time_s": _median([m.settling_time_s for m in episodes]),
        "overshoot_pct": _median([m.overshoot_pct for m in episodes]),
        "control_effort": {
            "roll_deg": _pooled_rms([m.control_effort_roll_deg for m in episodes]),
            "airspeed_mps": _pooled_rms([m.control_effort_airspeed_mps for m in episodes]),
        },
        "policy_step_us": policy_step_us,
        "failures": int(sum(m.failed for m in episodes)),
        "closest_approach_m": _least([m.closest_approach_m for m in episodes]),
        "post_settle": {
            "range_rms_m": _pooled_rms([m.post_settle_range_rms_m for m in episodes]),
            "azimuth_rms_deg": _pooled_rms([m.post_settle_azimuth_rms_deg for m in episodes]),
            "elevation_rms_deg": _pooled_rms([m.post_settle_elevation_rms_deg for m in episodes]),
        },
        "in_band_pct": _weighted_mean([(m.in_band_pct, m.post_settle_samples) for m in episodes]),
    }


def _weighted_mean(pairs: list[tuple[float, int]]) -> float | None:
    """Mean of the finite values weighted by their counts: ``in_band_pct`` pooled over time."""
    kept = [(v, n) for v, n in pairs if math.isfinite(v) and n > 0]
    return float(sum(v * n for v, n in kept) / sum(n for _, n in kept)) if kept else None


_BEST_IS_HIGH = ("success_rate", "in_band_pct")
"""Figures where the worst follower has the least (every other figure: the most)."""


def _worst(values: list[Any], high_is_good: bool) -> Any:
    if values and all(isinstance(v, dict) for v in values):
        return {k: _worst([v[k] for v in values], high_is_good) for k in values[0]}
    finite = [v for v in values if isinstance(v, (int, float)) and math.isfinite(v)]
    if not finite:
        return None
    return min(finite) if high_is_good else max(finite)


def formation_aggregate(scenario: str, followers: dict[str, list[EpisodeMetrics]], policy_step_us: float | None,
                        collision_range_m: float) -> dict[str, Any]:
    """One SPEC ``scenarios[]`` entry of a formation: ``followers`` (each follower's :func:`aggregate`,
    with its ``name``); the top-level figures the worst follower's, figure by figure (the least
    success rate and time in band, the largest errors, settling times, overshoots, efforts and
    failures); ``closest_approach_m`` the least separation between any two aircraft; ``collisions``
    the episodes in which any two came within ``collision_range_m``."""
    entries = [{"name": name, **aggregate(scenario, ms, policy_step_us)} for name, ms in followers.items()]
    for e in entries:
        e.pop("scenario")
    top: dict[str, Any] = {"scenario": scenario}
    for key in entries[0]:
        if key == "name":
            continue
        top[key] = _worst([e[key] for e in entries], key in _BEST_IS_HIGH)
    top["episodes"] = entries[0]["episodes"]
    top["policy_step_us"] = policy_step_us
    top["closest_approach_m"] = _least([e["closest_approach_m"] for e in entries
                                        if e["closest_approach_m"] is not None])
    per_episode = zip(*followers.values(), strict=True)
    top["collisions"] = int(sum(min(m.closest_approach_m for m in ms) < collision_range_m for ms in per_episode))
    top["followers"] = entries
    return top
