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


CHECKOUT_BEFORE = _checkout_files()
"""The checkout as the suite found it (conftest is imported before any test runs);
tests/test_zz_checkout.py, collected last, compares it with what the suite leaves."""
