"""scripts/oracle_bound.py: its CasADi model is the kinematic world's transition, and a short
problem solves to a bound no worse than the law's (skipped without the ``bound`` extra)."""

import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

ca = pytest.importorskip("casadi")

from formation_bridge.physics.airframe import load_airframe  # noqa: E402
from formation_bridge.sim.kinematic import CHI_, params_for, transition  # noqa: E402

_SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "oracle_bound.py"
_spec = importlib.util.spec_from_file_location("oracle_bound", _SCRIPT)
ob = importlib.util.module_from_spec(_spec)
sys.modules["oracle_bound"] = ob
_spec.loader.exec_module(ob)

DT_S = 0.05


def _random_states(rng, n):
    x = np.empty((7, n))
    x[0:3] = rng.uniform(-500, 500, (3, n))
    x[3] = rng.uniform(16, 36, n)
    x[4] = rng.uniform(0, 2 * np.pi, n)
    x[5] = rng.uniform(-4, 4, n)
    x[6] = rng.uniform(-0.9, 0.9, n)
    return x


def test_casadi_transition_equals_numpy(rng):
    airframe = load_airframe("aerosonde")
    pr = ob.profile_for(airframe, DT_S)
    params = params_for(airframe, DT_S, (1, 1))
    n = 500
    x = _random_states(rng, n)
    # commands inside and outside the envelope: every clip of the transition is exercised
    cmd = np.stack([rng.uniform(-1.5, 1.5, n), rng.uniform(10, 45, n), rng.uniform(-10, 10, n)])
    for wind in ((0.0, 0.0, 0.0), (4.0, -3.0, 0.5)):
        f = ob.transition_casadi(pr, wind)
        got = np.asarray(f.map(n)(x, cmd))
        want = transition(x[:, None, :], cmd[:, None, :], params, np.tile(np.reshape(wind, (3, 1)), (1, n)),
                          DT_S)[:, 0, :]
        d_chi = np.angle(np.exp(1j * (got[CHI_] - want[CHI_])))
        got[CHI_], want[CHI_] = 0.0, 0.0
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
        assert np.max(np.abs(d_chi)) < 1e-9


def test_commands_from_increments_reproduce_them(rng):
    """The NLP's decisions (d_phi, d_V, climb_c), turned into commands, are what the numpy world flies."""
    airframe = load_airframe("aerosonde")
    pr = ob.profile_for(airframe, DT_S)
    params = params_for(airframe, DT_S, (1, 1))
    n = 200
    x = _random_states(rng, n)
    x[3] = rng.uniform(20, 30, n)
    x[6] = rng.uniform(-0.3, 0.3, n)
    w = np.stack([rng.uniform(-1, 1, n) * pr.roll_step_max, rng.uniform(-1, 1, n) * pr.airspeed_step_up,
                  rng.uniform(-pr.sink_max, pr.climb_max, n)])
    cmd = ob.commands_from_increments(pr, x, w)
    flown = transition(x[:, None, :], cmd[:, None, :], params, np.zeros((3, n)), DT_S)[:, 0, :]
    np.testing.assert_allclose(flown[6] - x[6], w[0], atol=1e-12)
    np.testing.assert_allclose(flown[3] - x[3], w[1], atol=1e-12)


def test_short_circle_bound_is_zero_and_below_the_law(tmp_path, capsys):
    """A 20 s circle: the slot of a steady turn is flyable, so both bounds are ~0; the law must
    approach from the scenario's start and can only be worse."""
    src = Path(__file__).resolve().parents[1] / "configs" / "scenarios" / "circle_paper.yaml"
    text = (src.read_text().replace("name: circle_paper", "name: circle_short")
            .replace("duration_s: 300", "duration_s: 20").replace("settle_by_s: 90", "settle_by_s: 10")
            .replace("steady_window_s: 60", "steady_window_s: 10"))
    scenario = tmp_path / "circle_short.yaml"
    scenario.write_text(text)
    assert ob.main([str(scenario), "--causal-horizon-s", "1", "--json"]) == 0
    row = json.loads(capsys.readouterr().out)["scenarios"][0]
    for kind in ("preview", "causal"):
        assert row[kind]["failed_solves"] == 0, row[kind]["statuses"]
        for window in ("steady", "post_settle"):
            r, az, el = row[kind][window]
            assert r < 1e-3 and az < 1e-2 and el < 1e-2, (kind, window, row[kind][window])
            law = row["law"][window]
            assert r <= law[0] and az <= law[1] and el <= law[2] + 1e-9
    assert math.isfinite(row["law"]["steady"][0])
