"""SPEC metrics on hand-made time series with known answers."""

import math

import numpy as np
import pytest

from formation_bridge.metrics import aggregate, episode_metrics, overshoot_pct, settling_time


def test_settling_time_is_the_last_entry_into_the_band():
    t = np.arange(10.0)
    band = np.array([0, 1, 1, 0, 1, 1, 1, 1, 1, 1], bool)
    assert settling_time(t, band) == 4.0
    assert settling_time(t, np.ones(10, bool)) == 0.0
    assert settling_time(t, np.r_[np.ones(9, bool), False]) is None


def test_overshoot_of_a_damped_oscillation():
    # e_r(t) = 100 exp(-t/5) cos(t): first crossing at pi/2, then the minimum near t = pi
    t = np.linspace(0, 30, 30001)
    e = 100 * np.exp(-t / 5) * np.cos(t)
    k = np.argmin(e)
    assert overshoot_pct(e) == pytest.approx(-e[k], rel=1e-9)
    assert overshoot_pct(np.linspace(50, 1, 100)) == 0.0  # never crosses


def test_episode_metrics_steady_window_and_effort():
    t = np.arange(0, 100, 0.05)
    e_r = np.where(t < 50, 80.0 * (1 - t / 50), 0.5 * np.sin(t))
    e_eta = np.where(t < 50, 0.5, 0.01)
    e_xi = np.zeros_like(t)
    roll = np.radians(np.arange(len(t)) % 2)  # alternating 0, 1 deg: per-step change 1 deg
    airspeed = np.full_like(t, 24.0)
    m = episode_metrics(t, e_r, e_eta, e_xi, roll, airspeed, settle_by_s=60, steady_window_s=20)
    assert m.success
    assert m.settling_time_s == pytest.approx(50.0)
    assert m.range_rms_m == pytest.approx(0.5 / math.sqrt(2), rel=0.02)
    assert m.azimuth_rms_deg == pytest.approx(math.degrees(0.01))
    assert m.range_max_m == pytest.approx(0.5, rel=1e-3)
    assert m.control_effort_roll_deg == pytest.approx(1.0)
    assert m.control_effort_airspeed_mps == 0.0
    late = episode_metrics(t, e_r, e_eta, e_xi, roll, airspeed, settle_by_s=40, steady_window_s=20)
    assert not late.success
    crashed = episode_metrics(t, e_r, e_eta, e_xi, roll, airspeed, settle_by_s=60, steady_window_s=20, failed=True)
    assert not crashed.success


def test_aggregate_pools_rms_and_takes_medians():
    t = np.arange(0, 10, 0.1)
    ms = [episode_metrics(t, np.full_like(t, v), np.zeros_like(t), np.zeros_like(t), np.zeros_like(t),
                          np.zeros_like(t), settle_by_s=5, steady_window_s=5) for v in (1.0, 3.0)]
    a = aggregate("x", ms, 12.0)
    assert a["range_rms_m"] == pytest.approx(math.sqrt((1 + 9) / 2))
    assert a["range_max_m"] == pytest.approx(3.0)
    assert a["success_rate"] == 0.5
    assert a["settling_time_s"] == 0.0
    assert a["policy_step_us"] == 12.0
    assert a["closest_approach_m"] is None  # no range series given


def test_closest_approach_is_the_least_range_over_episodes():
    t = np.linspace(0.0, 2 * np.pi, 201)  # holds pi and 3 pi / 2
    ranges = [30.0 + 20.0 * np.cos(t), 30.0 + 5.0 * np.sin(t)]  # least 10 m (t = pi) and 25 m (t = 3 pi / 2)
    ms = [episode_metrics(t, r - 30.0, np.zeros_like(t), np.zeros_like(t), np.zeros_like(t), np.zeros_like(t),
                          settle_by_s=5, steady_window_s=5, range_m=r) for r in ranges]
    assert ms[0].closest_approach_m == pytest.approx(10.0, abs=1e-12)
    assert ms[1].closest_approach_m == pytest.approx(25.0, abs=1e-12)
    assert aggregate("x", ms, None)["closest_approach_m"] == ms[0].closest_approach_m


def test_post_settle_rms_covers_settle_by_to_the_end():
    # a 2 m error from 30 s to 50 s, then 0.5 m: the steady window (last 20 s) sees only the 0.5 m,
    # the post-settle window (t >= 30 s) sees 20 s of 2 m and 50 s of 0.5 m
    t = np.arange(0, 100, 0.05)
    e_r = np.where(t < 30, 50.0, np.where(t < 50, 2.0, 0.5))
    e_eta = np.where(t < 50, math.radians(1.0), 0.0)
    zeros = np.zeros_like(t)
    m = episode_metrics(t, e_r, e_eta, zeros, zeros, zeros, settle_by_s=30, steady_window_s=20)
    assert m.range_rms_m == pytest.approx(0.5)
    assert m.post_settle_range_rms_m == pytest.approx(math.sqrt((20 * 4 + 50 * 0.25) / 70))
    assert m.post_settle_azimuth_rms_deg == pytest.approx(math.sqrt(20 / 70))
    assert m.post_settle_elevation_rms_deg == 0.0
    # an episode that ends before settle_by_s has no post-settle window: NaN, and null once pooled
    short = episode_metrics(t[t < 20], e_r[t < 20], e_eta[t < 20], zeros[t < 20], zeros[t < 20], zeros[t < 20],
                            settle_by_s=30, steady_window_s=20)
    assert math.isnan(short.post_settle_range_rms_m)
    assert aggregate("x", [short], None)["post_settle"]["range_rms_m"] is None
    pooled = aggregate("x", [m, short], None)["post_settle"]
    assert pooled["range_rms_m"] == pytest.approx(m.post_settle_range_rms_m)  # over the episode that has one


def test_post_settle_window_includes_the_sample_at_settle_by_and_pools_episodes():
    t = np.array([0.0, 10.0, 20.0, 30.0, 40.0])  # a sample exactly at settle_by_s = 20
    zeros = np.zeros_like(t)
    a = episode_metrics(t, np.array([9.0, 9.0, 3.0, 0.0, 0.0]), zeros, zeros, zeros, zeros,
                        settle_by_s=20, steady_window_s=10)
    assert a.post_settle_range_rms_m == pytest.approx(math.sqrt(9 / 3))  # 3, 0, 0: the 20 s sample counts
    b = episode_metrics(t, np.full_like(t, 2.0), zeros, zeros, zeros, zeros, settle_by_s=20, steady_window_s=10)
    assert aggregate("x", [a, b], None)["post_settle"]["range_rms_m"] == pytest.approx(math.sqrt((3 + 4) / 2))
    # its own start when given (sim with a --duration shorter than the scenario's settle_by_s)
    c = episode_metrics(t, np.full_like(t, 2.0), zeros, zeros, zeros, zeros, settle_by_s=20, steady_window_s=10,
                        post_settle_from_s=90)
    assert math.isnan(c.post_settle_range_rms_m) and c.success == b.success


def test_in_band_pct_is_the_share_of_the_post_settle_window_in_the_band_pooled_over_time():
    t = np.arange(0.0, 10.0, 1.0)
    e_r = np.array([9.0, 9.0, 0.0, 0.0, 3.0, 0.0, 0.0, 0.0, 3.0, 0.0])  # from 2 s: 6 of 8 samples in the band
    zeros = np.zeros_like(t)
    m = episode_metrics(t, e_r, zeros, zeros, zeros, zeros, settle_by_s=2.0, steady_window_s=5.0)
    assert m.in_band_pct == pytest.approx(75.0) and m.post_settle_samples == 8
    short = episode_metrics(t[:2], e_r[:2], zeros[:2], zeros[:2], zeros[:2], zeros[:2], settle_by_s=5.0,
                            steady_window_s=1.0)
    assert math.isnan(short.in_band_pct) and aggregate("x", [short], None)["in_band_pct"] is None
    half = episode_metrics(t[:6], np.r_[0.0, 0.0, 9.0, 9.0, 0.0, 0.0], zeros[:6], zeros[:6], zeros[:6], zeros[:6],
                           settle_by_s=2.0, steady_window_s=1.0)  # 2 of 4 samples in the band
    assert aggregate("x", [m, half, short], None)["in_band_pct"] == pytest.approx((6 + 2) / (8 + 4) * 100)
