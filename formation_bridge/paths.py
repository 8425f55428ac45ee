"""Where the project's data lives: scenarios, sensor profiles, presets, airframes, policies.

formation_bridge is used from a checkout (``pip install -e .``): the artefacts sit beside the
package, not inside it (STYLE: "artefacts outside the package code"). ``FORMATION_BRIDGE_HOME``
points elsewhere if the package is installed on its own.
"""

from __future__ import annotations

import os
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent


def project_root() -> Path:
    env = os.environ.get("FORMATION_BRIDGE_HOME")
    if env:
        return Path(env).expanduser().resolve()
    return PACKAGE_DIR.parent


def runs_dir() -> Path:
    """Where run directories go by default: ``runs/`` under the current working directory (SPEC)."""
    return Path.cwd() / "runs"


def shown(path: str | Path | None) -> str | None:
    """A path as the summaries print it: relative to the working directory when it lies under it."""
    if path is None or not Path(path).is_absolute():
        return None if path is None else str(path)
    try:
        return str(Path(path).relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def configs_dir() -> Path:
    return project_root() / "configs"


def scenarios_dir() -> Path:
    return configs_dir() / "scenarios"


def presets_dir() -> Path:
    return configs_dir() / "presets"


def aircraft_dir() -> Path:
    return project_root() / "aircraft"


def policies_dir() -> Path:
    return project_root() / "policies"
