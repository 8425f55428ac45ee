import os
import warnings
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
warnings.filterwarnings("ignore", message=".*Box observation space.*")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


# -- the suite leaves nothing in the checkout -------------------------------------------------------------

_ROOT = Path(__file__).resolve().parents[1]
_CACHES = {"__pycache__", ".pytest_cache", ".ruff_cache", ".hypothesis", ".venv", ".git"}


def _checkout_files() -> set[str]:
    """Top-level entries and every file under configs/, policies/ and docs/ (caches excepted)."""
    files = {p.name for p in _ROOT.iterdir() if p.name not in _CACHES and not p.name.endswith(".egg-info")}
    for folder in ("configs", "policies", "docs"):
        files |= {str(p.relative_to(_ROOT)) for p in (_ROOT / folder).rglob("*")
                  if p.is_file() and not _CACHES & set(p.parts)}
    return files


def pytest_sessionstart(session):
    session.config.stash[_BEFORE] = _checkout_files()


def pytest_sessionfinish(session, exitstatus):
    before = session.config.stash.get(_BEFORE, None)
    if before is None or getattr(session.config.option, "collectonly", False):
        return
    left = sorted(_checkout_files() - before)
    if left:
        session.config.pluginmanager.get_plugin("terminalreporter").write_line(
            f"the test suite left files in the checkout: {', '.join(left)}", red=True)
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


_BEFORE = pytest.StashKey[set]()
