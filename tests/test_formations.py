"""Formations of one leader and several followers: scenario validation, N = 1 is the pair, the law on v5."""

import copy
import json
import math
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
import yaml

from formation_bridge.control.baseline import Baseline, baseline_config
from formation_bridge.control.guidance import GuidanceGains, Neighbours, avoid_neighbours
from formation_bridge.learning.env import EnvConfig
from formation_bridge.learning.evaluate import evaluate_controller
from formation_bridge.learning.formation_env import FormationFleetEnv
from formation_bridge.physics.airframe import load_airframe
from formation_bridge.scenarios import (
    SLOT_SEPARATION_MIN_M,
    ProgramTable,
    load_scenario,
    nominal_slots_ned,
    sample_program,
    scenario_names,
    scenario_path,
)
from formation_bridge.sim.kinematic import FormationWorld, KinematicWorld

FORMATIONS = ("v5", "v5_racetrack", "echelon4", "echelon4_racetrack", "line_astern5", "line_astern5_racetrack")
V5 = yaml.safe_load(scenario_path("v5").read_text())


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "formation_bridge", *args], capture_output=True, text=True,
                          timeout=120)


def test_shipped_formations_load_with_separated_slots():
    assert set(FORMATIONS) <= set(scenario_names())
    for name in FORMATIONS:
        scn = load_scenario(name, load_airframe())
        assert scn.is_formation and len(scn.followers) >= 3
        slots = nominal_slots_ned(scn.followers)
        names = list(slots)
        gaps = [np.linalg.norm(slots[a] - slots[b]) for i, a in enumerate(names) for b in names[:i]]
        assert min(gaps) >= SLOT_SEPARATION_MIN_M, name


def test_slot_separation_is_twice_the_keep_out_radius():
    assert SLOT_SEPARATION_MIN_M == 2 * GuidanceGains().separation_m


def test_v5_slots_compose_along_the_wings():
    slots = nominal_slots_ned(load_scenario("v5").followers)
    h = 30 * math.cos(math.radians(45))
    np.testing.assert_allclose(slots["left2"], [-2 * h, -2 * h, 0], atol=1e-9)
    np.testing.assert_allclose(slots["right2"], [-2 * h, 2 * h, 0], atol=1e-9)


def _bad(mutate):
    data = copy.deepcopy(V5)
    mutate(data["followers"], data)
    return data


BAD = [
    ("unknown reference", lambda f, d: f[1].update(follows="lefty"), "followers[1].follows", "unknown aircraft"),
    ("cycle", lambda f, d: (f[0].update(follows="left2")), "followers[0].follows", "a cycle"),
    ("duplicate name", lambda f, d: f[3].update(name="left2"), "followers[3].name", "duplicate"),
    ("slots too close", lambda f, d: f[2]["formation"].update(eta_l_deg=200), "followers[2].formation",
     "at least 20 m apart"),
    ("a chain back onto the leader", lambda f, d: f[1]["formation"].update(eta_l_deg=45), "followers[1].formation",
     "from leader's"),
    ("no start and no default", lambda f, d: f[0].pop("start"), "followers[0].start", "missing"),
    ("a pair's formation too", lambda f, d: d.update(formation={"range_m": 30, "eta_l_deg": 225}), "formation",
     "not both"),
    ("start outside the envelope", lambda f, d: f[2]["start"].update(airspeed_mps=[10, 20]),
     "followers[2].start.airspeed_mps", "envelope"),
]


@pytest.mark.parametrize("case, mutate, key, phrase", BAD, ids=[c[0] for c in BAD])
def test_bad_formation_exits_2_naming_the_key(tmp_path, case, mutate, key, phrase):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(_bad(mutate)))
    proc = _cli("eval", "--controller", "baseline", "--scenario", str(path), "--episodes", "1")
    assert proc.returncode == 2, proc.stderr
    line = proc.stderr.strip()
    assert "\n" not in line and "Traceback" not in line, line
    assert f": {key}: " in line and phrase in line, line


def test_sim_refuses_a_formation():
    proc = _cli("sim", "--scenario", "v5", "--duration", "1", "--no-plots")
    assert proc.returncode == 2, proc.stderr
    assert "followers" in proc.stderr and "Traceback" not in proc.stderr


def test_formation_world_of_one_follower_is_the_pair_world():
    af, rng = load_airframe(), np.random.default_rng(4)
    pair, one = KinematicWorld(af, 5, 0.05), FormationWorld(af, 5, (0,), 0.05)
    programs = [sample_program(load_scenario("figure8"), rng) for _ in range(5)]
    pair.program, one.program = ProgramTable(programs), ProgramTable(programs)
    x0 = pair.x.copy()
    x0[:3] = rng.normal(0, 50, (3, 2, 5))
    x0[3] = rng.uniform(20, 28, (2, 5))
    x0[4] = rng.uniform(0, 6, (2, 5))
    pair.set_state(np.ones(5, bool), x0, np.zeros((3, 5)))
    one.place(np.arange(5), x0, np.zeros((3, 5)))
    for _ in range(200):
        roll, speed = rng.uniform(-0.5, 0.5, 5), rng.uniform(18, 30, 5)
        pair.step(roll, speed)
        one.step(roll, speed)
    assert np.array_equal(pair.x, one.x)


def _one_follower_file(tmp_path):
    data = yaml.safe_load(scenario_path("circle_paper").read_text())
    data["followers"] = [{"name": "solo", "follows": "leader", "formation": data.pop("formation"),
                          "start": data.pop("follower_start")}]
    path = tmp_path / "solo.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize("estimator", ["none", "ekf"])
def test_one_follower_formation_is_the_pair_bit_for_bit(tmp_path, estimator):
    cfg = baseline_config(EnvConfig())
    kw = dict(episodes=4, seed=11, episode_steps=400, factory=True, estimator=estimator)
    pair = evaluate_controller(Baseline.for_env, cfg, scenarios=("circle_paper",), **kw)
    solo = evaluate_controller(Baseline.for_env, cfg, scenarios=(str(_one_follower_file(tmp_path)),), **kw)
    p, s = pair["scenarios"][0], solo["scenarios"][0]
    follower = dict(s["followers"][0])
    assert follower.pop("name") == "solo"
    for key, value in p.items():
        if key != "scenario":
            assert s[key] == value, key
            assert follower.get(key, value) == value, key
    assert set(p) - set(follower) == {"scenario", "mean_return", "airspeed_clamp_fraction"}
    assert pair["overall"] == solo["overall"]


def test_the_law_flies_v5_into_its_slots_clear_of_every_aircraft():
    cfg = replace(baseline_config(EnvConfig()), scenarios=("v5",), estimator="ekf")
    env = FormationFleetEnv(cfg, 3, seed=2)
    law = Baseline.for_env(env)
    obs, _ = env.reset()
    nearest = np.inf
    for _ in range(int(70 * env.control_hz)):
        obs, _, terminated, _, info = env.step(law(obs))
        assert not terminated.any()
        nearest = min(nearest, float(info["nearest_m"].min()))
    assert np.all(np.abs(info["e_r"]) < 2.0), info["e_r"]
    assert np.all(np.abs(np.degrees(info["e_eta"])) < 3.0), info["e_eta"]
    assert nearest >= GuidanceGains().separation_m, nearest


def test_eval_json_of_a_formation_lists_every_follower():
    proc = _cli("eval", "--controller", "baseline", "--scenario", "echelon4", "--episodes", "2", "--json")
    assert proc.returncode == 0, proc.stderr
    entry = json.loads(proc.stdout)["scenarios"][0]
    assert [f["name"] for f in entry["followers"]] == ["left1", "left2", "left3"]
    for key in ("success_rate", "range_rms_m", "closest_approach_m", "post_settle", "in_band_pct"):
        assert key in entry and all(key in f for f in entry["followers"])
    assert entry["range_rms_m"] == max(f["range_rms_m"] for f in entry["followers"])
    assert entry["success_rate"] == min(f["success_rate"] for f in entry["followers"])
    assert entry["closest_approach_m"] == min(f["closest_approach_m"] for f in entry["followers"])
    assert entry["collisions"] == 0


def _neighbour(r, eta_l, eta_f, airspeed=24.0, seen=True):
    a = lambda v: np.array([[v]], dtype=float)  # noqa: E731
    return Neighbours(a(r), a(eta_l), a(eta_f), a(0.0), a(airspeed), a(0.0), np.array([[seen]]))


def test_a_neighbour_off_the_path_leaves_the_command_bit_for_bit():
    v_x, v_y = np.array([24.0]), np.array([1.0])
    out_x, out_y, changed = avoid_neighbours(v_x, v_y, np.array([0.0]), np.array([24.0]), np.array([40.0]),
                                             _neighbour(60.0, math.pi / 2, 3 * math.pi / 2), GuidanceGains())
    assert not changed.any() and out_x[0] == v_x[0] and out_y[0] == v_y[0]


def test_a_neighbour_dead_ahead_is_passed_clear_and_an_unseen_one_is_not():
    # the neighbour 30 m ahead on the same course, the command closing on it at 6 m/s
    v_x, v_y, chi_f = np.array([30.0]), np.array([0.0]), np.array([0.0])
    gains = GuidanceGains()
    args = (v_x, v_y, chi_f, np.array([24.0]), np.array([60.0]))
    out_x, out_y, changed = avoid_neighbours(*args, _neighbour(30.0, math.pi, 0.0), gains)
    assert changed.all()
    u_x, u_y = out_x[0] - 24.0, out_y[0]  # relative to the neighbour: its path misses the keep-out circle
    t = max(0.0, (30.0 * u_x) / (u_x * u_x + u_y * u_y))
    miss = math.hypot(-30.0 + t * u_x, t * u_y)
    assert miss >= gains.separation_m - 1e-6
    _, _, changed = avoid_neighbours(*args, _neighbour(30.0, math.pi, 0.0, seen=False), gains)
    assert not changed.any()


def _crossing(tmp_path):
    """right1 starts behind-left of the leader, beside left1's slot: its way to the right crosses left1."""
    data = copy.deepcopy(V5)
    left1, right1 = data["followers"][0], data["followers"][2]
    left1["start"] = {"range_m": [30, 32], "eta_l_deg": [224, 226], "airspeed_mps": 24}
    right1["start"] = {"range_m": [45, 50], "eta_l_deg": [250, 255], "airspeed_mps": [24, 26]}
    data["followers"] = [left1, right1]
    data["leader"]["program"] = [{"duration_s": 300, "airspeed_mps": 24}]
    path = tmp_path / "crossing.yaml"
    path.write_text(yaml.safe_dump(data))
    return replace(baseline_config(EnvConfig()), scenarios=(str(path),))


@pytest.mark.parametrize("avoid", [True, False])
def test_a_follower_crossing_another_keeps_clear_only_with_its_neighbours(tmp_path, avoid):
    env = FormationFleetEnv(_crossing(tmp_path), 10, seed=1)
    if not avoid:  # the law blind to the aircraft it does not follow: the same start comes within 3.2 m
        env.neighbours = lambda: None
    law = Baseline.for_env(env)
    obs, _ = env.reset()
    nearest = np.inf
    for _ in range(60 * 20):
        obs, _, terminated, _, info = env.step(law(obs))
        nearest = min(nearest, float(info["nearest_m"][~terminated].min(initial=np.inf)))
    if avoid:
        assert nearest >= GuidanceGains().separation_m, nearest
    else:
        assert nearest < 0.5 * GuidanceGains().separation_m, nearest


def test_same_seed_same_formation_bit_for_bit():
    cfg = replace(baseline_config(EnvConfig()), scenarios=("echelon4",))
    runs = []
    for _ in range(2):
        env = FormationFleetEnv(cfg, 2, seed=9)
        law = Baseline.for_env(env)
        obs, _ = env.reset()
        for _ in range(200):
            obs, _, _, _, info = env.step(law(obs))
        runs.append((env.world.state.copy(), obs.copy(), info["nearest_m"].copy()))
    for a, b in zip(*runs, strict=True):
        assert np.array_equal(a, b)


def test_the_pair_env_refuses_a_formation():
    from formation_bridge.errors import InputError
    from formation_bridge.learning.env import FormationVecEnv

    with pytest.raises(InputError, match="followers"):
        FormationVecEnv(EnvConfig(scenarios=("v5",)), 2, seed=0)
