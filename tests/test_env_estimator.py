"""FormationVecEnv with ``estimator: ekf``: the observation carries the bridge's EKF estimate.

Closed loop under the classical baseline (the controller the eval scores first): the EKF's
range beats the held raw inversion by a wide margin under the paper's 1/r noise, seeded runs
repeat bit for bit, a masked reset restarts only the reset worlds' filters, the lidar
profile's latency and dropouts reach the filter as sample times, and truth + ekf is refused.
"""

from dataclasses import replace

import numpy as np
import pytest

from formation_bridge.config import FieldError
from formation_bridge.control.baseline import Baseline, baseline_config
from formation_bridge.control.estimator import RelativeEstimator
from formation_bridge.learning.env import EnvConfig, FormationVecEnv

WARMUP_S = 10.0


def _env(sensor: str = "paper", estimator: str = "ekf", n: int = 4, seed: int = 3, steps: int = 1200,
         **kw) -> FormationVecEnv:
    cfg = replace(baseline_config(EnvConfig()), sensor=sensor, estimator=estimator, episode_steps=steps, **kw)
    return FormationVecEnv(cfg, n, seed=seed, autoreset=False)


def _fly(env: FormationVecEnv, steps: int):
    """Baseline rollout: per step the observed and the raw held range, and the true one, (T, N) each."""
    controller = Baseline.for_env(env)
    obs, _ = env.reset()
    observed, raw, truth, trace = [], [], [], [obs]
    for _ in range(steps):
        obs, rew, term, trunc, info = env.step(controller(obs))
        assert not term.any()
        observed.append(env._last_inputs.r.copy())
        raw.append(env._held[0].copy())
        truth.append(info["r"])
        trace.append(np.column_stack([obs, rew]))
    return np.array(observed), np.array(raw), np.array(truth), trace


def _rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(e**2)))


def test_ekf_range_beats_the_raw_inversion_under_the_paper_noise():
    env = _env("paper")
    steps = 900  # 45 s
    observed, raw, truth, _ = _fly(env, steps)
    keep = np.arange(1, steps + 1) * env.dt_s >= WARMUP_S
    ekf_rms, raw_rms = _rms(observed[keep] - truth[keep]), _rms(raw[keep] - truth[keep])
    # Measured: raw ~300-550 m (the 1/r tail), EKF < 1 m. Median too: the tail is not the whole story.
    assert ekf_rms < 2.0
    assert raw_rms >= 5 * ekf_rms, (raw_rms, ekf_rms)
    assert np.median(np.abs(raw[keep] - truth[keep])) >= 5 * np.median(np.abs(observed[keep] - truth[keep]))
    assert all(e.stats.accepted > 0.9 * steps for e in env.estimators)


def test_default_is_the_raw_inversion():
    env = _env("paper", estimator="none", n=2)
    observed, raw, _, _ = _fly(env, 50)
    assert env.estimators is None
    np.testing.assert_array_equal(observed, raw)


def test_two_seeded_ekf_rollouts_are_identical():
    _, _, _, a = _fly(_env("paper", n=3, seed=11), 300)
    _, _, _, b = _fly(_env("paper", n=3, seed=11), 300)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


def test_ekf_draws_the_same_random_stream_as_the_raw_env():
    """The filter consumes no random numbers: with exact sensing both envs fly alike."""
    ekf, raw = _env("paper", n=2, seed=5), _env("paper", estimator="none", n=2, seed=5)
    ekf.reset(), raw.reset()
    ekf.step(np.zeros((2, 2))), raw.step(np.zeros((2, 2)))
    assert ekf.rng.bit_generator.state == raw.rng.bit_generator.state


def test_masked_reset_restarts_only_the_reset_worlds_estimators():
    env = _env("paper", n=3, steps=2000)
    controller = Baseline.for_env(env)
    obs, _ = env.reset()
    for _ in range(100):
        obs, *_ = env.step(controller(obs))
    before = list(env.estimators)
    states = [e.state for e in before]
    rel = env._rel.copy()
    mask = np.array([False, True, False])
    obs_new, _ = env.reset(mask=mask)
    assert env.estimators[1] is not before[1]
    # The new filter starts cold: initialised at t = 0 from the episode's first fix (paper: no
    # latency, no dropouts) and has fused that fix alone.
    assert env.estimators[1].state.t_s == 0.0 and env.estimators[1].stats.accepted == 1
    for i in (0, 2):  # untouched: same object, same state, same observed relative state
        assert env.estimators[i] is before[i] and env.estimators[i].state is states[i]
        np.testing.assert_array_equal(env._rel[:, i], rel[:, i])
    # and the episode goes on in every world: the reset one's clock restarted
    obs = np.where(mask[:, None], obs_new, obs)
    for _ in range(20):
        obs, *_ = env.step(controller(obs))
    t = [e.state.t_s for e in env.estimators]
    assert t[1] == pytest.approx(20 * env.dt_s) and t[0] == t[2] == pytest.approx(120 * env.dt_s)


def test_lidar_latency_and_dropouts_reach_the_filter(monkeypatch):
    """lidar: 10 Hz, 50 ms latency (1 control step), 5 % dropouts; every fix is stamped with its sample time."""
    env = _env("lidar", n=4, steps=600)
    fixes = []
    original = RelativeEstimator.on_measurement

    def spy(self, t_arrival_s, t_sample_s, *rest):
        fixes.append((t_arrival_s, t_sample_s))
        return original(self, t_arrival_s, t_sample_s, *rest)

    monkeypatch.setattr(RelativeEstimator, "on_measurement", spy)
    observed, raw, truth, _ = _fly(env, 600)
    lag = np.array([a - s for a, s in fixes])
    np.testing.assert_allclose(lag, 0.05, atol=1e-9)  # sampled one control step before arrival
    # 10 Hz over 30 s in 4 worlds, 5 % lost (the first sample of each episode arrives at step 1)
    assert 0.85 * 4 * 300 < len(fixes) < 4 * 300
    keep = np.arange(1, 601) * env.dt_s >= WARMUP_S
    ekf_rms, raw_rms = _rms(observed[keep] - truth[keep]), _rms(raw[keep] - truth[keep])
    assert ekf_rms < 0.1 and ekf_rms < raw_rms, (ekf_rms, raw_rms)
    assert sum(e.stats.refused for e in env.estimators) <= 0.01 * len(fixes)


def test_ekf_runs_on_the_jsbsim_world():
    pytest.importorskip("jsbsim")
    env = _env("lidar", n=1, steps=200, sim="jsbsim")
    observed, raw, truth, _ = _fly(env, 200)
    assert np.all(np.isfinite(observed))
    assert _rms(observed[-100:] - truth[-100:]) < 0.5


def test_ekf_with_truth_observations_is_refused():
    with pytest.raises(FieldError) as err:
        EnvConfig(obs_source="truth", estimator="ekf")
    assert err.value.key == "estimator"
    with pytest.raises(FieldError) as err:
        EnvConfig(estimator="kalman")
    assert err.value.key == "estimator"


def _eval(*args):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "formation_bridge", "eval", "--controller", "baseline", *args],
                          capture_output=True, text=True, timeout=600)


@pytest.mark.slow
def test_eval_cli_flies_the_ekf_by_default_and_reports_it():
    import json

    runs = {est: _eval("--episodes", "1", "--noise", "paper", "--json", *(["--estimator", est] if est else []))
            for est in (None, "none")}
    out = {}
    for est, proc in runs.items():
        assert proc.returncode == 0, proc.stderr
        out[est] = json.loads(proc.stdout)
    assert out[None]["estimator"] == "ekf" and out["none"]["estimator"] == "none"
    assert out[None]["obs_source"] == "sensor"
    # the paper sensor's raw 1/r tail costs the baseline its settling; the estimate does not
    assert out[None]["overall"]["range_rms_m"] < out["none"]["overall"]["range_rms_m"]


def test_eval_cli_refuses_an_unknown_estimator():
    proc = _eval("--estimator", "kalman")
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "estimator" in proc.stderr


def test_check_env_with_the_ekf():
    from gymnasium.utils.env_checker import check_env

    from formation_bridge.learning.gym_env import FormationEnv

    check_env(FormationEnv(EnvConfig(estimator="ekf", sensor="stereo")), skip_render_check=True)


def test_the_env_takes_estimator_parameters_and_refuses_unknown_ones():
    """``EnvConfig.estimator_tuning`` reaches every world's EKF; an unknown name or a bad value is a
    FieldError naming the key."""
    from formation_bridge.config import FieldError
    from formation_bridge.learning.env import EnvConfig, FormationVecEnv

    env = FormationVecEnv(EnvConfig(estimator="ekf", estimator_tuning={"q_bias_m2_s3": 3e-4}), 2, seed=0)
    env.reset()
    assert all(e.params.q_bias_m2_s3 == 3e-4 for e in env.estimators)
    assert FormationVecEnv(EnvConfig(estimator="ekf"), 1, seed=0)._estimator_params.q_bias_m2_s3 == 1e-4
    with pytest.raises(FieldError, match="estimator_tuning.q_bias"):
        EnvConfig(estimator="ekf", estimator_tuning={"q_bias": 1.0})
    with pytest.raises(FieldError, match="estimator_tuning"):
        EnvConfig(estimator="ekf", estimator_tuning={"sigma_bias0_mps": -1.0})
    with pytest.raises(FieldError, match="needs estimator: ekf"):
        EnvConfig(estimator_tuning={"q_bias_m2_s3": 1.0})


def _law(env, gains):
    return Baseline.for_env(env, gains)


def _mpc(env, gains):
    from formation_bridge.control.mpc import MPC, MPCConfig

    return MPC.for_env(env, MPCConfig(gains=gains))


@pytest.mark.parametrize("make_controller", [_law, _mpc], ids=["law", "mpc"])
def test_the_controllers_fly_out_an_airspeed_that_reads_low(make_controller):
    """An autopilot reporting 0.93 of its true airspeed (ArduPlane's equivalent airspeed at 760 m):
    the EKF's velocity bias takes up the 7 % and the law leaves it out of its command (the MPC out of
    its follower's predicted motion). Without that (the bias capped at ~0) the follower holds its slot
    metres ahead (SITL: +12 deg of azimuth)."""
    from formation_bridge.control.guidance import GuidanceGains

    def azimuth_rms(gains):
        env = _env("paper", n=2, seed=5, steps=2400, airspeed_reads=0.933)
        controller = make_controller(env, gains)
        obs, _ = env.reset()
        errs = []
        for k in range(2400):
            obs, _, term, _, info = env.step(controller(obs))
            assert not term.any()
            if k >= 1800:  # the last 30 s
                errs.append(info["e_eta"])
        return float(np.degrees(_rms(np.array(errs))))

    with_bias = azimuth_rms(GuidanceGains())
    without = azimuth_rms(GuidanceGains(velocity_bias_max_mps=1e-9))
    assert with_bias < 3.0 and without > 2.0 * with_bias, (with_bias, without)
