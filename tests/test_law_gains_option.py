"""`--law-gains FILE` on `sim` and `fly`: the guidance law's gains from YAML (merged on the defaults),
bad files refused in one line with exit 2, refused with a residual policy, flown and replayed exactly."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from policy_helpers import tiny_policy

from formation_bridge.commands.cli import main
from formation_bridge.control.guidance import GuidanceGains
from formation_bridge.errors import InputError


def _gains(tmp_path: Path, text: str, name: str = "gains.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _one_line_exit_2(capsys, argv) -> str:
    assert main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in captured.err and captured.out == "", captured.err
    return lines[0]


@pytest.mark.parametrize(("text", "names"), [
    ("airspeed_lead: -1\n", ["airspeed_lead", "-1"]),
    ("airspeed_lead: .inf\n", ["airspeed_lead", "inf"]),
    ("airspeed_lead: .nan\n", ["airspeed_lead", "nan"]),
    ("airspeed_lead_deadband_mps: fast\n", ["airspeed_lead_deadband_mps", "'fast'"]),
    ("separation_fraction: 1.5\n", ["separation_fraction", "1.5"]),
    ("k_position_per_s: true\n", ["k_position_per_s", "True"]),
    ("airspeed_leed: 2\n", ["airspeed_leed", "unknown key"]),
    ("- airspeed_lead\n", ["must be a mapping"]),
    ("airspeed_lead: [2\n", ["line 2", "expected"]),  # not YAML
])
@pytest.mark.parametrize("command", ["sim", "fly"])
def test_a_bad_gains_file_is_one_line_naming_file_key_and_value_exit_2(tmp_path, capsys, command, text, names):
    path = _gains(tmp_path, text)
    out = tmp_path / "runs"
    argv = (["sim", "--out", str(out)] if command == "sim" else
            ["fly", "--connect", "udpin:127.0.0.1:14550", "--log", str(out)])
    line = _one_line_exit_2(capsys, [*argv, "--law-gains", str(path)])
    assert f"--law-gains {path}" in line and all(n in line for n in names), line
    assert not out.exists()


@pytest.mark.parametrize("command", ["sim", "fly"])
def test_an_unreadable_gains_file_is_one_line_exit_2(tmp_path, capsys, command):
    argv = (["sim", "--out", str(tmp_path / "runs")] if command == "sim" else
            ["fly", "--connect", "udpin:127.0.0.1:14550", "--log", str(tmp_path / "runs")])
    for path, phrase in ((tmp_path / "missing.yaml", "no such file"), (tmp_path, "is a directory")):
        line = _one_line_exit_2(capsys, [*argv, "--law-gains", str(path)])
        assert str(path) in line and phrase in line, line
    assert not (tmp_path / "runs").exists()


def test_a_partial_file_merges_on_the_defaults_into_the_law_and_the_record(tmp_path):
    from formation_bridge.companion.bridge import make_bridge

    path = _gains(tmp_path, "airspeed_lead: 2\nairspeed_lead_deadband_mps: 0.3\n")
    core = make_bridge(None, "circle_paper", law_gains=path).core
    expected = GuidanceGains(airspeed_lead=2.0, airspeed_lead_deadband_mps=0.3)
    assert core.controller.law.gains == expected == core.cfg.law_gains
    assert core.config_record()["law_gains"] == json.loads(json.dumps(expected.__dict__))
    assert make_bridge(None, "circle_paper", law_gains=_gains(tmp_path, "", "empty.yaml")).core.cfg.law_gains \
        == GuidanceGains()


def test_with_a_learned_policy_the_gains_are_the_separation_guards(tmp_path):
    from formation_bridge.companion.bridge import make_bridge

    core = make_bridge(str(tiny_policy(tmp_path / "p", residual=False)), "circle_paper",
                       law_gains=_gains(tmp_path, "separation_m: 8\n")).core
    assert core._guard.law.gains == GuidanceGains(separation_m=8.0) == core.cfg.law_gains
    assert core._guard_in_m == pytest.approx(1.5 * 8.0)


def test_a_residual_policys_guard_flies_its_base_law(tmp_path):
    """Without --law-gains, the separation guard of a residual policy flies the law the policy
    corrects (its manifest's base gains), not the code's defaults; bridge.json records those gains
    for replay."""
    from formation_bridge.companion.bridge import make_bridge

    trained_on = {"airspeed_lead": 1.5, "leader_airspeed_feedforward": 0.5}
    core = make_bridge(str(tiny_policy(tmp_path / "r", residual=True, base_gains=trained_on)), "circle_paper").core
    base_law = GuidanceGains(**trained_on)
    assert base_law != GuidanceGains()
    assert core._guard.law.gains == base_law == core.cfg.law_gains
    assert core.config_record()["law_gains"]["airspeed_lead"] == 1.5
    assert core.config_record()["law_gains"]["leader_airspeed_feedforward"] == 0.5
    plain = make_bridge(str(tiny_policy(tmp_path / "p", residual=False)), "circle_paper").core
    assert plain._guard.law.gains == GuidanceGains()


def test_a_residual_policy_refuses_law_gains(tmp_path, capsys):
    """A residual policy learned to correct the law with the gains of its training (its manifest's
    env.action.base_gains): another law under it is not the policy that was trained. Refused in
    sim and fly before anything starts, and by the bridge itself (the default policy's path)."""
    from formation_bridge.companion.bridge import make_bridge

    policy = tiny_policy(tmp_path / "residual", residual=True)
    gains = _gains(tmp_path, "airspeed_lead: 2\n")
    for argv in (["sim", "--out", str(tmp_path / "runs")],
                 ["fly", "--connect", "udpin:127.0.0.1:14550", "--log", str(tmp_path / "runs")]):
        line = _one_line_exit_2(capsys, [*argv, "--policy", str(policy), "--law-gains", str(gains)])
        assert f"--law-gains {gains}" in line and "residual" in line and "base_gains" in line, line
    assert not (tmp_path / "runs").exists()
    with pytest.raises(InputError, match="residual"):
        make_bridge(str(policy), "circle_paper", law_gains=gains)
    assert make_bridge(str(policy), "circle_paper").core.controller.policy.base == "baseline"  # fine without


def test_the_external_mode_checks_the_gains_file_before_anything_starts(tmp_path, capsys):
    """sim --follower-endpoint takes --law-gains as sim does (prepare_run checks it, start_bridge
    passes it on): a bad file is one line, exit 2, before any connection or run directory."""
    line = _one_line_exit_2(capsys, ["sim", "--follower-endpoint", "udpout:127.0.0.1:14560", "--law-gains",
                                     str(_gains(tmp_path, "airspeed_lead: -2\n")), "--out", str(tmp_path / "runs")])
    assert "--law-gains" in line and "airspeed_lead" in line
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("command", ["sim", "fly"])
def test_help_lists_law_gains(command, capsys):
    with pytest.raises(SystemExit):
        main([command, "--help"])
    assert "--law-gains FILE" in capsys.readouterr().out


@pytest.mark.slow  # a 10 s `sim` (JSBSim + the bridge process)
def test_a_sim_flown_with_other_gains_records_them_and_replays_exactly(tmp_path, capsys):
    """The file reaches the bridge process (bridge.json records what flew), the flight differs from
    the default law's, and replay rebuilds the law from the record: exact. The same log replayed with
    the default gains in the record is not: the gains are really read back."""
    from formation_bridge.commands.simulate import run_sim

    gains = _gains(tmp_path, "airspeed_lead: 1.7\nk_position_per_s: 0.3\n")
    summary = run_sim(duration_s=10.0, out=str(tmp_path / "runs"), plots=False, quiet=True, law_gains=str(gains),
                      controller="baseline")
    run = Path(summary["run_dir"])
    assert summary["law_gains"] == str(gains.resolve())
    bridge = json.loads((run / "bridge.json").read_text())
    assert bridge["config"]["law_gains"] == json.loads(json.dumps(
        GuidanceGains(airspeed_lead=1.7, k_position_per_s=0.3).__dict__))
    assert main(["replay", str(run / "mavlink.tlog"), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["exact"] is True and rep["commands"]["airspeed"]["identical"] > 0

    default = tmp_path / "default"
    default.mkdir()
    (default / "mavlink.tlog").write_bytes((run / "mavlink.tlog").read_bytes())
    bridge["config"]["law_gains"] = GuidanceGains().__dict__
    (default / "bridge.json").write_text(json.dumps(bridge))
    assert main(["replay", str(default / "mavlink.tlog"), "--json"]) == 0
    other = json.loads(capsys.readouterr().out)
    assert other["exact"] is False and other["max_airspeed_diff_mps"] > 0


def test_the_bridge_process_takes_the_file_too(tmp_path):
    """What `sim` starts (python -m formation_bridge.companion.bridge): a bad file is its one line and exit 2."""
    proc = subprocess.run([sys.executable, "-m", "formation_bridge.companion.bridge", "--connect", "udpout:127.0.0.1:9",
                           "--law-gains", str(_gains(tmp_path, "brake_mps2: -1\n"))],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "brake_mps2" in proc.stderr, proc.stderr


def test_fly_records_the_gains_files_absolute_path_and_notes_once(tmp_path, capsys, monkeypatch):
    """fly's summary names the file as sim's does (resolved), whatever the working directory was;
    with no policies/default, the note comes once, after every input check."""
    import socket

    from formation_bridge import paths

    monkeypatch.setattr(paths, "policies_dir", lambda: tmp_path / "policies")  # no policies/default there
    monkeypatch.chdir(tmp_path)
    _gains(tmp_path, "airspeed_lead: 1.5\n")
    quiet = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    quiet.bind(("127.0.0.1", 0))  # a peer that never answers
    try:
        rc = main(["fly", "--connect", f"udpout:127.0.0.1:{quiet.getsockname()[1]}", "--idle-timeout", "0.5",
                   "--log", str(tmp_path / "run"), "--law-gains", "gains.yaml"])
    finally:
        quiet.close()
    err = capsys.readouterr().err
    assert rc == 1 and err.count("note: no policy") == 1, err
    assert not (tmp_path / "run").exists()  # nothing was received: no run directory kept
    assert f"controller baseline (law gains {tmp_path / 'gains.yaml'})" in err, err


def test_check_controller_reads_each_input_once(tmp_path, monkeypatch):
    """sim, the external mode and fly check the controller through one helper: the policy loaded
    once, the gains file's absolute path returned, the note due only for the fallback on the law."""
    from formation_bridge.commands.simulate import check_controller
    from formation_bridge.control import policy as policy_module

    loads = []
    real = policy_module.load_policy
    monkeypatch.setattr(policy_module, "load_policy", lambda p: loads.append(p) or real(p))
    plain = tiny_policy(tmp_path / "plain")
    gains = _gains(tmp_path, "separation_m: 8\n")
    assert check_controller(str(plain), None, str(gains)) == (str(plain), str(plain), False, str(gains.resolve()))
    assert len(loads) == 1
    assert check_controller(None, "baseline", None) == (None, "baseline", False, None)
    with pytest.raises(InputError, match="residual"):
        check_controller(str(tiny_policy(tmp_path / "r", residual=True)), None, str(gains))
