"""Scenario loading and validation: every shipped file loads; every bad case names its key."""

import copy
import math

import numpy as np
import pytest
import yaml

from formation_bridge.config import Interval, from_dict, to_dict
from formation_bridge.errors import InputError
from formation_bridge.physics.airframe import G_MPS2, load_airframe
from formation_bridge.scenarios import (
    ProgramTable,
    Scenario,
    load_scenario,
    random_scenario,
    sample_program,
    scenario_names,
    scenario_path,
)

AIRFRAME = load_airframe()
BASE = yaml.safe_load(scenario_path("circle_paper").read_text())


def test_shipped_scenarios_load_and_validate():
    names = scenario_names()
    for required in ("circle_paper", "figure8", "racetrack", "speed_steps", "spiral", "random_smooth"):
        assert required in names
    for name in names:
        scn = load_scenario(name, AIRFRAME)
        assert scn.name == name


def test_round_trip_through_plain_data():
    scn = load_scenario("figure8")
    assert from_dict(Scenario, to_dict(scn)) == scn


def _write(tmp_path, data):
    path = tmp_path / "scn.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _mutate(fn):
    data = copy.deepcopy(BASE)
    fn(data)
    return data


REJECTED = [
    ("unknown top-level key", lambda d: d.update(durration_s=10), "durration_s", "unknown key"),
    ("unknown nested key", lambda d: d["leader"]["program"][0].update(radius=5), "leader.program[0].radius",
     "unknown key"),
    ("wrong type", lambda d: d.update(duration_s="long"), "duration_s", "must be a number"),
    ("bool is not a number", lambda d: d.update(control_hz=True), "control_hz", "must be a number"),
    ("nan", lambda d: d.update(duration_s=float("nan")), "duration_s", "finite"),
    ("missing key", lambda d: d.pop("formation"), "formation", "missing"),
    ("negative radius", lambda d: d["leader"]["program"][0].update(turn_radius_m=-5),
     "leader.program[0].turn_radius_m", "> 0"),
    ("radius without direction", lambda d: d["leader"]["program"][0].pop("direction"),
     "leader.program[0].direction", "needs direction"),
    ("radius and roll", lambda d: d["leader"]["program"][0].update(roll_deg=10), "leader.program[0].roll_deg",
     "or neither"),
    ("bad direction", lambda d: d["leader"]["program"][0].update(direction="up"), "leader.program[0].direction",
     "one of"),
    ("no duration", lambda d: d["leader"]["program"][0].pop("duration_s"), "leader.program[0].duration_s",
     "exactly one"),
    ("empty program", lambda d: d["leader"].update(program=[]), "leader.program", "at least one"),
    ("reversed interval", lambda d: d["follower_start"].update(range_m=[150, 60]), "follower_start.range_m",
     "lo <= hi"),
    ("interval of three", lambda d: d["follower_start"].update(range_m=[1, 2, 3]), "follower_start.range_m",
     "[lo, hi]"),
    ("azimuth out of range", lambda d: d["formation"].update(eta_l_deg=400), "formation.eta_l_deg", "[0, 360)"),
    ("steady window too long", lambda d: d.update(steady_window_s=1000), "steady_window_s", "duration_s"),
    ("unknown sensor profile", lambda d: d.update(sensor="radar"), "sensor", "unknown sensor profile"),
    ("inline sensor bad value", lambda d: d.update(sensor={"dropout_prob": 1.5}), "sensor.dropout_prob", "[0, 1)"),
    ("inline sensor unknown key", lambda d: d.update(sensor={"sigma_x": 1}), "sensor.sigma_x", "unknown key"),
]


@pytest.mark.parametrize("case, mutate, key, phrase", REJECTED, ids=[c[0] for c in REJECTED])
def test_rejected_on_load(tmp_path, case, mutate, key, phrase):
    path = _write(tmp_path, _mutate(mutate))
    with pytest.raises(InputError) as err:
        load_scenario(path)
    line = str(err.value)
    assert line.startswith(str(path)), line
    assert f": {key}: " in line, line
    assert phrase in line, line
    assert "\n" not in line


PHYSICAL = [
    ("airspeed below the envelope", lambda d: d["leader"]["program"][0].update(airspeed_mps=10),
     "leader.program[0].airspeed_mps"),
    ("airspeed above the envelope", lambda d: d["follower_start"].update(airspeed_mps=[16, 60]),
     "follower_start.airspeed_mps"),
    ("turn tighter than the bank limit", lambda d: d["leader"]["program"][0].update(turn_radius_m=20),
     "leader.program[0].turn_radius_m"),
    ("roll beyond the bank limit", lambda d: d["leader"]["program"][0].update(
        roll_deg=60, turn_radius_m=None, direction=None) or _drop_none(d), "leader.program[0].roll_deg"),
    ("climb beyond the envelope", lambda d: d["leader"]["program"][0].update(climb_mps=30),
     "leader.program[0].climb_mps"),
]


def _drop_none(d):
    seg = d["leader"]["program"][0]
    for k in [k for k, v in seg.items() if v is None]:
        del seg[k]


@pytest.mark.parametrize("case, mutate, key", PHYSICAL, ids=[c[0] for c in PHYSICAL])
def test_rejected_against_the_envelope(tmp_path, case, mutate, key):
    path = _write(tmp_path, _mutate(mutate))
    load_scenario(path)  # well-formed ...
    with pytest.raises(InputError) as err:
        load_scenario(path, AIRFRAME)  # ... but not flyable
    assert f": {key}: " in str(err.value)


def test_unknown_name_and_missing_file(tmp_path):
    with pytest.raises(InputError, match="unknown scenario"):
        load_scenario("no_such_scenario")
    with pytest.raises(InputError, match="no such file"):
        load_scenario(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    with pytest.raises(InputError, match="line"):
        load_scenario(bad)


def test_program_sampling():
    scn = load_scenario("figure8")
    prog = sample_program(scn, np.random.default_rng(0))
    v = 24.0
    roll = math.atan(v**2 / (G_MPS2 * 150.0))
    assert prog[0].roll_rad == pytest.approx(roll)
    assert prog[1].roll_rad == pytest.approx(-roll)
    assert prog[0].duration_s == pytest.approx(2 * math.pi * 150.0 / v)  # a full orbit
    rnd = load_scenario("random_smooth")
    a = sample_program(rnd, np.random.default_rng(7))
    b = sample_program(rnd, np.random.default_rng(7))
    c = sample_program(rnd, np.random.default_rng(8))
    assert a == b and a != c
    for seg in a:
        assert 15 <= seg.duration_s <= 40 and 21 <= seg.airspeed_mps <= 28


def test_program_table_repeats_and_matches_brute_force():
    prog = sample_program(load_scenario("racetrack"), np.random.default_rng(0))
    table = ProgramTable([prog] * 3)
    ends = np.cumsum([s.duration_s for s in prog])
    cycle = ends[-1]
    for t in np.linspace(0, 3 * cycle, 500):
        k = int(np.searchsorted(ends, t % cycle, side="right"))
        cmd = table.commands(np.full(3, t))
        assert cmd.roll_rad[0] == prog[k].roll_rad


def test_interval_sampling_draws_nothing_when_fixed():
    rng = np.random.default_rng(0)
    state = rng.bit_generator.state
    assert Interval(3.0, 3.0).sample(rng) == 3.0
    assert rng.bit_generator.state == state


def test_random_scenarios_are_valid():
    rng = np.random.default_rng(3)
    from formation_bridge.scenarios import validate

    for _ in range(50):
        scn = random_scenario(rng, AIRFRAME, duration_s=120)
        validate(scn, AIRFRAME)
        assert sum(sample_program(scn, rng)[i].duration_s for i in range(len(scn.leader.program))) >= 120
