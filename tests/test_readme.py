"""The README's quick start and .ci/run stay in step; its commands and links are real."""

import argparse
import re
from pathlib import Path

import yaml

from formation_bridge.commands.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def _readme_commands():
    block = re.search(r"## Quick start.*?```(?:bash|sh)?\n(.*?)```", README, re.S)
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


def test_first_command_output_is_a_full_default_flight():
    # the output shown for a bare `formation-bridge sim` is a run of the default scenario's whole duration
    block = re.search(r"\$ formation-bridge sim\n(.*?)```", README, re.S)
    assert block, "README shows no output of `formation-bridge sim`"
    shown = re.search(r"t\s+[\d.]+/(\d+) s", block.group(1))
    assert shown, "the output has no status line"
    scenario = yaml.safe_load((ROOT / "configs" / "scenarios" / "circle_paper.yaml").read_text())
    assert float(shown.group(1)) == float(scenario["duration_s"])


def test_readme_subcommands_exist():
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    named = set(re.findall(r"formation-bridge (\w+)", README))
    assert named, "README names no subcommand"
    assert named <= set(sub.choices), named - set(sub.choices)


def _slug(heading: str) -> str:
    # GitHub's anchor for a heading: lower case, punctuation dropped, spaces to hyphens
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def test_links_to_benchmarks_sections_resolve():
    headings = re.findall(r"^#+ (.+)$", (ROOT / "BENCHMARKS.md").read_text(), re.M)
    anchors = {_slug(h) for h in headings}
    linked = set(re.findall(r"BENCHMARKS\.md#([\w\-]+)", README))
    assert linked, "README links to no BENCHMARKS section"
    assert linked <= anchors, linked - anchors


def test_readme_refers_to_nothing_outside_the_repository():
    assert "SPEC" not in README
    for target in re.findall(r"\]\(((?:docs|policies|configs)/[^)#]+)", README):
        assert (ROOT / target).exists(), target
