"""The relative-state EKF (formation_bridge.control.estimator): truths, consistency, timing, robustness.

The closed-loop cases fly the kinematic world through ``scripts/bench_estimator.py::simulate``
(the same harness that produces the benchmark figures).
"""

from __future__ import annotations

import importlib.util
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from formation_bridge.control.estimator import (
    EstimatorParams,
    Inputs,
    Measurement,
    NonFiniteInputError,
    RelativeEstimator,
    TimeOrderError,
    _scalar_updates,
    ekf_update_reference,
    initialize,
    predict,
    relative,
    update,
    update_heading,
)
from formation_bridge.physics.airframe import G_MPS2
from formation_bridge.physics.relative import relative_rates, relative_state, turn_rate, velocity_ned, wrap_pi
from formation_bridge.sensors import SensorProfile, measure_body, sensor_profile

_BENCH = Path(__file__).resolve().parents[1] / "scripts" / "bench_estimator.py"
_spec = importlib.util.spec_from_file_location("bench_estimator", _BENCH)
bench = importlib.util.module_from_spec(_spec)
sys.modules["bench_estimator"] = bench
_spec.loader.exec_module(bench)


def _chi2_quantile(p: float, dof: int) -> float:
    """Wilson-Hilferty approximation of the chi-square quantile (no scipy here)."""
    z = {0.005: -2.5758, 0.995: 2.5758, 0.025: -1.96, 0.975: 1.96}[p]
    a = 2.0 / (9.0 * dof)
    return dof * (1.0 - a + z * math.sqrt(a)) ** 3


# ---------------------------------------------------------------------------------------------
# A hand-placed pair (closed-form truths)

P_L = np.array([100.0, -50.0, -300.0])
P_F = np.array([80.0, -70.0, -295.0])  # behind-left of a north-flying leader, 5 m lower
CHI_L, PSI_F = 0.2, 0.1
ATT = (0.15, 0.03, PSI_F)


def _measurement(t_s: float = 0.0, p_l=P_L, p_f=P_F, att=ATT) -> Measurement:
    m = measure_body(p_l, p_f, *att)
    return Measurement(t_s, float(m.range_m), float(m.azimuth_rad), float(m.elevation_rad), *att)


def _inputs(**kw) -> Inputs:
    base = dict(airspeed_f=23.0, climb_f=0.5, phi_f=ATT[0], psi_f=PSI_F, airspeed_l=24.0, phi_l=0.1, climb_l=0.0)
    base.update(kw)
    # the coordinated turn of the given roll and airspeed, unless a test gives the rates
    base.setdefault("turn_rate_f", G_MPS2 * math.tan(base["phi_f"]) / base["airspeed_f"])
    base.setdefault("turn_rate_l", G_MPS2 * math.tan(base["phi_l"]) / base["airspeed_l"])
    return Inputs(**base)


PARAMS = EstimatorParams.from_profile(sensor_profile("paper"))


def test_initialize_from_noise_free_measurement_is_the_truth():
    s = initialize(_measurement(), CHI_L, PARAMS)
    np.testing.assert_allclose(s.xhat[:3], P_F - P_L, atol=1e-9)
    assert s.xhat[3] == pytest.approx(CHI_L)
    assert np.all(np.linalg.eigvalsh(s.P) > 0)


def test_relative_uses_the_project_symbols():
    """relative() of the true state equals relative_state / relative_rates of the geometry."""
    s = initialize(_measurement(), CHI_L, PARAMS)
    inp = _inputs()
    est = relative(s, inp)
    gamma_f = math.asin(inp.climb_f / inp.airspeed_f)
    v_l = velocity_ned(inp.airspeed_l, CHI_L, 0.0)
    v_f = velocity_ned(inp.airspeed_f, PSI_F, gamma_f)
    truth = relative_state(P_L, v_l, P_F, v_f)
    for name in ("r", "rho", "eta_l", "eta_f", "xi_f"):
        assert getattr(est, name) == pytest.approx(float(getattr(truth, name)), abs=1e-9), name
    rates = relative_rates(truth, inp.airspeed_l, 0.0, turn_rate(inp.airspeed_l, inp.phi_l),
                           inp.airspeed_f, gamma_f, turn_rate(inp.airspeed_f, inp.phi_f))
    for name in ("r_dot", "eta_l_dot", "eta_f_dot", "xi_f_dot"):
        assert getattr(est, name) == pytest.approx(float(getattr(rates, name)), abs=1e-9), name
    assert all(math.isfinite(v) and v > 0 for v in (est.sigma_r, est.sigma_eta_l, est.sigma_eta_f, est.sigma_xi_f))


@pytest.mark.parametrize("n", [4, 6])
def test_unrolled_update_equals_the_textbook_ekf(n, rng):
    """The sequential scalar update (unrolled) against the batch K = P H^T S^-1 in numpy."""
    A = rng.standard_normal((n, n))
    P = A @ A.T + n * np.eye(n)
    x = rng.standard_normal(n)
    H = rng.standard_normal((3, n))
    nu = rng.standard_normal(3)
    r = rng.uniform(0.1, 2.0, 3)
    x1, P1, nis1 = _scalar_updates(x.tolist(), P.tolist(), H.tolist(), nu.tolist(), r.tolist())
    x2, P2, nis2 = ekf_update_reference(x, P, H, nu, np.diag(r))
    np.testing.assert_allclose(x1, x2, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(P1, P2, rtol=1e-10, atol=1e-12)
    assert nis1 == pytest.approx(nis2, rel=1e-10)
    np.testing.assert_array_equal(np.array(P1), np.array(P1).T)  # bitwise symmetric


def test_predict_of_a_steady_turn_pair_is_exact():
    """Both aircraft in steady coordinated turns: 10 s of prediction in 50 ms steps lands on
    the analytic circle positions."""
    inp = _inputs(climb_f=0.0)
    s = initialize(_measurement(), CHI_L, PARAMS)

    def pos(p0, chi0, v, phi, t):
        w = G * math.tan(phi) / v
        return p0 + v / w * np.array([math.sin(chi0 + w * t) - math.sin(chi0), math.cos(chi0) - math.cos(chi0 + w * t),
                                      0.0])

    G = 9.80665
    w_f = G * math.tan(inp.phi_f) / inp.airspeed_f
    for k in range(1, 201):  # predict() takes psi_f at the start of each interval
        s = predict(s, inp._replace(psi_f=PSI_F + w_f * 0.05 * (k - 1)), 0.05 * k, PARAMS)
    d_true = pos(P_F, PSI_F, inp.airspeed_f, inp.phi_f, 10.0) - pos(P_L, CHI_L, inp.airspeed_l, inp.phi_l, 10.0)
    np.testing.assert_allclose(s.xhat[:3], d_true, atol=1e-6)
    assert s.xhat[3] == pytest.approx((CHI_L + G * math.tan(inp.phi_l) / inp.airspeed_l * 10.0) % (2 * math.pi))


@pytest.mark.parametrize("estimate_bias", [True, False])
def test_noise_free_measurements_give_the_truth(estimate_bias):
    profile = sensor_profile("none")
    params = EstimatorParams.from_profile(profile, estimate_bias=estimate_bias)
    res = bench.simulate(profile, n_worlds=2, duration_s=30.0, seed=3, params=params)
    e = bench.errors(res, "est", warmup_s=0.5)
    assert np.all(np.isfinite(e))
    assert np.max(np.abs(e[..., 0])) < 0.01  # m
    assert np.degrees(np.max(np.abs(e[..., 1:]))) < 0.02  # deg


def test_errors_are_consistent_with_the_covariance():
    """NEES over 24 seeded runs at 8 well-separated instants, within the 99 % chi-square band
    of 4 x 24 dof; and the EKF's sigma of r matches its actual error to +-30 %."""
    params = EstimatorParams.from_profile(sensor_profile("lidar"), q_velocity_m2_s3=1e-4, q_chi_l_rad2_s=1e-7)
    m = 24
    res = bench.simulate(sensor_profile("lidar"), n_worlds=m, duration_s=45.0, seed=11, params=params)
    lo, hi = _chi2_quantile(0.005, 4 * m) / m, _chi2_quantile(0.995, 4 * m) / m
    instants = [int(t / bench.DT_S) for t in np.arange(10.0, 45.0, 4.5)][:8]
    means = [float(np.mean(res.nees[k])) for k in instants]
    outside = [(k * bench.DT_S, v) for k, v in zip(instants, means, strict=True) if not lo <= v <= hi]
    assert len(outside) <= 1, f"NEES outside [{lo:.2f}, {hi:.2f}]: {outside} (all: {np.round(means, 2)})"
    keep = res.t_s >= 10.0
    e_r = bench.errors(res, "est")[..., 0]
    ratio = np.sqrt(np.mean(e_r**2)) / np.sqrt(np.mean(res.sigma[keep][..., 0] ** 2))
    assert 0.7 < ratio < 1.3, ratio


def test_beats_the_raw_measurement_by_a_wide_margin():
    res = bench.simulate(sensor_profile("paper"), n_worlds=4, duration_s=40.0, seed=5)
    raw, est = bench.rms(bench.errors(res, "raw")), bench.rms(bench.errors(res, "est"))
    assert raw[0] / est[0] > 20  # range (raw 1/r noise: ~9 m at 30 m, and a heavy tail)
    assert np.all(raw[1:] / est[1:] > 3), raw[1:] / est[1:]


def test_bias_states_absorb_an_airspeed_calibration_error():
    """A 1 m/s error on the leader's broadcast airspeed: the 4-state filter drifts and is
    overconfident; the bias states (b_along, b_cross) learn it."""
    profile = sensor_profile("lidar")
    kw = dict(n_worlds=4, duration_s=60.0, seed=5, airspeed_bias_l_mps=1.0)
    with_bias = bench.simulate(profile, **kw)
    without = bench.simulate(profile, params=EstimatorParams.from_profile(profile, estimate_bias=False), **kw)
    e_with, e_without = bench.rms(bench.errors(with_bias, "est")), bench.rms(bench.errors(without, "est"))
    assert e_with[0] < 0.1 and e_without[0] > 0.4, (e_with, e_without)
    late = with_bias.t_s >= 40.0
    assert np.mean(with_bias.nees[late]) < np.mean(without.nees[late]) / 5


def test_latency_compensation_beats_ignoring_it():
    profile = SensorProfile(sigma_range_m=0.1, sigma_eta_rad=0.0035, sigma_xi_rad=0.0035, sigma_v_mps=0.1,
                            latency_s=0.2, rate_hz=10)
    kw = dict(n_worlds=4, duration_s=40.0, seed=7)
    comp = bench.rms(bench.errors(bench.simulate(profile, **kw), "est"))
    naive = bench.rms(bench.errors(bench.simulate(profile, naive_latency=True, **kw), "est"))
    assert comp[0] < 0.5 * naive[0], (comp, naive)  # range
    assert comp[2] < 0.5 * naive[2], (comp, naive)  # eta_f: the follower turned during the latency


def test_rides_through_a_2s_dropout():
    profile = sensor_profile("lidar")
    res = bench.simulate(profile, n_worlds=4, duration_s=40.0, seed=9, dropout_s=(30.0, 32.0))
    t = res.t_s
    assert not res.arrived[(t >= 30.0) & (t < 32.0)].any()
    before = (t >= 25.0) & (t < 30.0)
    during = (t >= 30.0) & (t < 32.0)
    e = res.est - res.truth
    e[..., 1:3] = wrap_pi(e[..., 1:3])
    assert np.all(np.isfinite(res.est[during]))
    # bounded growth: range within 0.3 m and angles within 0.6 deg all through the gap (a filter
    # that stopped propagating would be off by ~1 m: the formation point moves at up to 0.7 m/s) ...
    assert np.max(np.abs(e[during][..., 0])) < 0.3
    assert np.degrees(np.max(np.abs(e[during][..., 1:]))) < 0.6
    # ... and the filter knows it is less sure: sigma_r grows through the gap, and the error stays inside 4 sigma
    k_end = np.nonzero(during)[0][-1]
    assert np.all(res.sigma[k_end, :, 0] > 1.5 * res.sigma[np.nonzero(before)[0][-1], :, 0])
    assert np.all(np.abs(e[during]) <= 4 * res.sigma[during] + 1e-9)


def _converged(n: int = 100) -> tuple:
    """A filter after n noise-free fixes of a pair flying straight and parallel (d constant)."""
    att = (0.0, 0.0, CHI_L)
    s = initialize(_measurement(0.0, P_L, P_F, att), CHI_L, PARAMS)
    inp = _inputs(climb_f=0.0, airspeed_f=24.0, phi_f=0.0, psi_f=CHI_L, phi_l=0.0)
    for k in range(1, n):
        s = predict(s, inp, 0.05 * k, PARAMS)
        s, ok = update(s, _measurement(0.05 * k, P_L, P_F, att), PARAMS)
        s, ok = update_heading(s, CHI_L, PARAMS)
    np.testing.assert_allclose(s.xhat[:4], [*(P_F - P_L), CHI_L], atol=1e-9)
    np.testing.assert_allclose(s.xhat[4:], 0.0, atol=1e-9)
    return s, inp, att


def test_outlier_is_refused_by_the_gate():
    s, inp, att = _converged()
    good = _measurement(s.t_s, P_L, P_F, att)
    s_ok, accepted = update(s, good, PARAMS)
    assert accepted
    outlier = good._replace(range_m=3 * good.range_m, azimuth_rad=good.azimuth_rad + math.radians(20))
    s2, accepted = update(s, outlier, PARAMS)
    assert not accepted
    np.testing.assert_array_equal(s2.xhat, s.xhat)
    np.testing.assert_array_equal(s2.P, s.P)
    assert s2.nis > PARAMS.gate_chi2 and s2.refused_in_row == 1


def test_outlier_in_closed_loop_does_not_move_the_estimate():
    profile = sensor_profile("stereo")
    clean = bench.simulate(profile, n_worlds=2, duration_s=25.0, seed=4)
    ticks = tuple(k for k in range(300, 400, 7) if clean.arrived[k].all())[:5]
    dirty = bench.simulate(profile, n_worlds=2, duration_s=25.0, seed=4, outlier_ticks=ticks)
    assert not dirty.accepted[list(ticks)].any()
    np.testing.assert_array_equal(dirty.est[: ticks[0]], clean.est[: ticks[0]])
    diff = np.abs(dirty.est - clean.est)[ticks[0]:]
    assert np.max(diff[..., 0]) < 0.05  # a few refused fixes cost a few cm, not metres


def test_lost_track_reinitialises():
    """After reinit_after refusals in a row the filter re-starts from the measurement."""
    s, inp, att = _converged()
    far = _measurement(s.t_s, P_L, P_F + np.array([40.0, 0.0, 0.0]), att)
    for _ in range(PARAMS.reinit_after):
        s, accepted = update(s, far, PARAMS)
        assert not accepted
    s, accepted = update(s, far, PARAMS)
    assert accepted and s.refused_in_row == 0
    assert relative(s, inp).r == pytest.approx(far.range_m, rel=1e-6)


def test_deterministic():
    a = bench.simulate(sensor_profile("stereo"), n_worlds=2, duration_s=10.0, seed=2)
    b = bench.simulate(sensor_profile("stereo"), n_worlds=2, duration_s=10.0, seed=2)
    np.testing.assert_array_equal(a.est, b.est)
    np.testing.assert_array_equal(a.sigma, b.sigma)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_inputs_never_reach_the_estimate(bad):
    s, inp, att = _converged(40)
    # functional core: predict refuses loudly, update refuses quietly (state unchanged)
    with pytest.raises(NonFiniteInputError):
        predict(s, inp._replace(airspeed_l=bad), s.t_s + 0.05, PARAMS)
    with pytest.raises(NonFiniteInputError):
        predict(s, inp, bad, PARAMS)
    for field in ("range_m", "azimuth_rad", "elevation_rad", "t_s", "psi_f"):
        s2, accepted = update(s, _measurement(s.t_s)._replace(**{field: bad}), PARAMS)
        assert not accepted and s2 is s
    s2, accepted = update_heading(s, bad, PARAMS)
    assert not accepted and s2 is s
    with pytest.raises(TimeOrderError):
        predict(s, inp, s.t_s - 1.0, PARAMS)
    # the bridge shell ignores them (and counts them)
    est = RelativeEstimator(PARAMS)
    t = 0.0
    for k in range(60):
        t = 0.05 * k
        est.on_attitude(t, *att)
        est.on_vfr_hud(t, 24.0, 0.0)
        est.on_leader_vfr_hud(t, 24.0 if k % 5 else bad, 0.0)
        est.on_leader_attitude(t, 0.1, bad if k % 7 == 0 else CHI_L)
        est.on_measurement(t, t, *(_measurement(t)[1:4]) if k % 3 else (bad, 0.1, 0.0))
        est.on_attitude(t, bad, 0.0, 0.0)
        out = est.estimate(t)
        if out is not None:
            assert all(math.isfinite(v) for v in out), out
    assert est.stats.ignored_non_finite > 60
    assert est.estimate(t + 1.0) is not None
    assert np.all(np.isfinite(est.state.xhat)) and np.all(np.isfinite(est.state.P))


def test_measurements_from_the_future_or_too_old_are_refused():
    s, inp, att = _converged(40)
    m = _measurement(s.t_s, P_L, P_F, att)
    assert not update(s, m._replace(t_s=s.t_s + 0.5), PARAMS)[1]
    assert not update(s, m._replace(t_s=s.t_s - 5 * PARAMS.history_s), PARAMS)[1]


def test_params_from_profile():
    p = EstimatorParams.from_profile(sensor_profile("lidar"))
    assert p.sigma_range_m == 0.10 and p.sigma_rho == 0.0
    assert p.sigma_azimuth_rad == 0.0035 and p.sigma_heading_l_rad == 0.0035
    assert p.history_s >= 4 * 0.05
    with pytest.raises(ValueError):
        EstimatorParams(q_velocity_m2_s3=-1.0)


def test_step_cost():
    """predict + update of one world in well under the 50 µs budget (median; generous for a busy CI)."""
    us = bench.core_step_us(sensor_profile("paper"), repeats=2000)
    assert us < 100.0, us


def test_estimator_imports_no_torch_jsbsim_or_pymavlink():
    code = ("import sys\nimport formation_bridge.control.estimator\n"
            "print(','.join(m for m in ('torch', 'jsbsim', 'pymavlink') if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == ""


@pytest.mark.parametrize("with_pitch", [True, False])
def test_headings_become_courses_in_banked_turns_with_angle_of_attack(with_pitch):
    """Both aircraft in level coordinated turns flying at 6.6 deg of angle of attack: each nose
    points off its airspeed vector by ``course_offset`` (-1.7 deg at 16 deg of bank). Fed its
    yaw *and pitch*, the filter turns the broadcast heading into the course and eta_l, eta_f
    come out right (noise-free: < 0.05 deg); fed the yaw alone (the older interface), the
    leader's heading is taken as its course and eta_l carries the offset."""
    from formation_bridge.physics.relative import course_offset_scalar

    g, alpha, dt = 9.80665, math.radians(6.6), 0.05
    legs = {"l": (np.array([0.0, 0.0, -300.0]), 0.3, 24.0, math.radians(16.3)),
            "f": (np.array([-21.0, -21.0, -300.0]), 0.3, 24.0, math.radians(16.3))}

    def state(who, t):
        p0, chi0, v, phi = legs[who]
        w = g * math.tan(phi) / v
        chi = chi0 + w * t
        p = p0 + v / w * np.array([math.sin(chi) - math.sin(chi0), math.cos(chi0) - math.cos(chi), 0.0])
        theta = alpha * math.cos(phi)  # level flight: the pitch the angle of attack needs, banked
        return p, chi, chi - course_offset_scalar(phi, theta, 0.0, v), phi, theta, v

    est = RelativeEstimator(EstimatorParams.from_profile(sensor_profile("none")))
    out = None
    for k in range(400):
        t = dt * k
        p_l, chi_l, psi_l, phi_l, theta_l, v_l = state("l", t)
        p_f, chi_f, psi_f, phi_f, theta_f, v_f = state("f", t)
        est.on_attitude(t, phi_f, theta_f, psi_f)
        est.on_vfr_hud(t, v_f, 0.0)
        est.on_leader_vfr_hud(t, v_l, 0.0)
        est.on_leader_attitude(t, phi_l, psi_l, theta_l if with_pitch else None)
        m = measure_body(p_l, p_f, phi_f, theta_f, psi_f)
        est.on_measurement(t, t, float(m.range_m), float(m.azimuth_rad), float(m.elevation_rad))
        out = est.estimate(t)
    truth = relative_state(p_l, velocity_ned(v_l, chi_l, 0.0), p_f, velocity_ned(v_f, chi_f, 0.0))
    offset = abs(math.degrees(course_offset_scalar(phi_l, theta_l, 0.0, v_l)))
    assert 1.5 < offset < 2.0
    err_l = abs(math.degrees(wrap_pi(out.eta_l - truth.eta_l)))
    err_f = abs(math.degrees(wrap_pi(out.eta_f - truth.eta_f)))
    if with_pitch:
        assert err_l < 0.05 and err_f < 0.05, (err_l, err_f)
    else:
        assert err_l == pytest.approx(offset, abs=0.1) and err_f < 0.05, (err_l, err_f)


def test_turns_banked_about_the_velocity_are_predicted_at_their_rate():
    """Both aircraft in steady level turns at an angle of attack (6.6 deg, as our airframe orbits):
    each turns at ``g tan(mu) / V``, ``mu`` its bank about its airspeed vector, 0.7 % slower than
    ``g tan(phi) / V``. From a noise-free fix, 5 s of prediction lands on the true circles, which are
    0.1 m from those of ``g tan(phi) / V``."""
    from formation_bridge.physics.relative import course_offset_scalar, turn_rate_about_velocity

    g, alpha, chi0 = 9.80665, math.radians(6.6), 0.3
    legs = {"l": (np.array([0.0, 0.0, -300.0]), 24.0, math.radians(16.3)),
            "f": (np.array([-21.0, -21.0, -300.0]), 21.0, math.radians(12.0))}
    theta = {who: math.atan(math.tan(alpha) * math.cos(phi)) for who, (_, _, phi) in legs.items()}  # level: gamma 0
    rates = {who: (turn_rate_about_velocity(phi, theta[who], 0.0, v), g * math.tan(phi) / v)
             for who, (_, v, phi) in legs.items()}
    assert 0.99 < rates["l"][0] / rates["l"][1] < 0.995  # the physics the test is about

    def pos(who, w, t):
        p0, v, _ = legs[who]
        return p0 + v / w * np.array([math.sin(chi0 + w * t) - math.sin(chi0), math.cos(chi0) - math.cos(chi0 + w * t),
                                      0.0])

    (p0_l, v_l, phi_l), (p0_f, v_f, phi_f) = legs["l"], legs["f"]
    psi = {who: chi0 - course_offset_scalar(legs[who][2], theta[who], 0.0, legs[who][1]) for who in legs}
    params = EstimatorParams.from_profile(sensor_profile("none"))
    est = RelativeEstimator(params)
    est.on_vfr_hud(0.0, v_f, 0.0)
    est.on_attitude(0.0, phi_f, theta["f"], psi["f"])
    est.on_leader_vfr_hud(0.0, v_l, 0.0)
    est.on_leader_attitude(0.0, phi_l, psi["l"], theta["l"])
    m = measure_body(p0_l, p0_f, phi_f, theta["f"], psi["f"])
    assert est.on_measurement(0.0, 0.0, float(m.range_m), float(m.azimuth_rad), float(m.elevation_rad))
    est.estimate(5.0)
    w_l, w_f = rates["l"][0], rates["f"][0]
    np.testing.assert_allclose(est.state.xhat[:3], pos("f", w_f, 5.0) - pos("l", w_l, 5.0), atol=1e-6)
    assert est.state.xhat[3] == pytest.approx(chi0 + w_l * 5.0)
    assert (est.inputs.turn_rate_l, est.inputs.turn_rate_f) == pytest.approx((w_l, w_f))
    # the two sets of circles are 0.1 m apart after 5 s: the test tells them apart
    true, coordinated = (pos("f", rates["f"][j], 5) - pos("l", rates["l"][j], 5) for j in (0, 1))
    assert np.linalg.norm(true - coordinated) > 0.05, true - coordinated


def test_without_the_leaders_pitch_its_turn_is_taken_about_the_nose():
    est = RelativeEstimator(EstimatorParams.from_profile(sensor_profile("none")))
    est.on_vfr_hud(0.0, 24.0, 0.0)
    est.on_attitude(0.0, 0.3, 0.1, 0.0)
    est.on_leader_vfr_hud(0.0, 24.0, 0.0)
    est.on_leader_attitude(0.0, 0.3, 0.0)  # the older interface: no pitch
    assert est.inputs.turn_rate_l == pytest.approx(9.80665 * math.tan(0.3) / 24.0)
    assert est.inputs.turn_rate_f < 0.999 * est.inputs.turn_rate_l  # own pitch 0.1 rad: about the velocity
