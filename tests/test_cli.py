"""The command line: help everywhere, exit codes, one-line errors, no traceback."""

import subprocess
import sys

import pytest

from formation_bridge.commands.cli import main

COMMANDS = ["sim", "train", "eval", "sweep", "fly", "replay", "aircraft"]


def _run(*args):
    return subprocess.run([sys.executable, "-m", "formation_bridge", *args], capture_output=True, text=True,
                          timeout=120)


@pytest.mark.parametrize("command", COMMANDS)
def test_every_subcommand_has_help(command, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([command, "--help"])
    assert exit_.value.code == 0
    assert command in capsys.readouterr().out


def test_eval_help_lists_the_scenarios(capsys):
    with pytest.raises(SystemExit):
        main(["eval", "--help"])
    assert "circle_paper" in capsys.readouterr().out


def test_train_help_lists_every_preset_and_eval_help_its_defaults(capsys):
    from formation_bridge import paths

    with pytest.raises(SystemExit):
        main(["train", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    presets = sorted(f.stem for f in paths.presets_dir().glob("*.yaml"))
    assert len(presets) >= 3 and all(name in out for name in presets)
    with pytest.raises(SystemExit):
        main(["eval", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    for default in ("(default: kinematic)", "(default: circle_paper)", "(default: 10)", "(default: 0)"):
        assert default in out


@pytest.mark.parametrize("args", [
    ["sim", "--duration", "-3"],
    ["sim", "--duration", "nan"],
    ["sim", "--seed", "abc"],
    ["eval", "--episodes", "0", "--controller", "baseline"],
    ["fly", "--connect", "udp:127.0.0.1:14550", "--sysid", "300"],
    ["fly"],
    ["sim", "--policy", "policies/paper", "--controller", "baseline"],
    ["fly", "--connect", "udp:127.0.0.1:14550", "--policy", "policies/paper", "--controller", "baseline"],
    ["sim", "--controller", "pid"],
    ["train", "--preset", "fastest"],
    ["nonsense"],
])
def test_bad_arguments_exit_2_with_one_line(args):
    proc = _run(*args)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert proc.stdout == ""


def test_no_command_prints_help_and_exits_2():
    proc = _run()
    assert proc.returncode == 2
    assert "sim" in proc.stderr


def test_controller_baseline_flies_the_law_whatever_policies_default_holds(capsys):
    """--controller baseline (sim, fly) is the law, named so, with no note about policies/default,
    though the shipped policies/default is there and is what no flag resolves to."""
    from formation_bridge import paths
    from formation_bridge.commands.simulate import check_controller, resolve_controller

    default = paths.policies_dir() / "default"
    assert (default / "policy.yaml").is_file()
    assert resolve_controller(None)[1:] == (str(default), str(default))
    assert resolve_controller(None, "baseline") == (None, None, "baseline")
    assert check_controller(None, "baseline", None) == (None, "baseline", False, None)
    assert capsys.readouterr().err == ""
