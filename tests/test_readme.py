"""The README's quick start and .ci/run stay in step."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _readme_commands():
    text = (ROOT / "README.md").read_text()
    block = re.search(r"## Quick start.*?```(?:bash|sh)?\n(.*?)```", text, re.S)
    assert block, "README has no Quick start code block"
    return [line for line in block.group(1).splitlines() if line.strip() and not line.startswith("#")]


def test_two_setup_commands():
    commands = _readme_commands()
    assert len(commands) == 2, commands
    assert commands[0].rstrip().endswith("formation-bridge sim")
    assert "pytest" in commands[1]
    # the CPU build of torch is installed before anything that could pull a CUDA build
    for cmd in commands:
        if "torch" in cmd or "[train" in cmd:
            assert cmd.index("torch==") < cmd.index("pip install -q -e") if "pip install -q -e" in cmd else True


def test_ci_runs_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text().strip().splitlines()[-1]
    assert ci.strip() == _readme_commands()[1].strip()
