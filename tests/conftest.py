import os
import warnings

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
warnings.filterwarnings("ignore", message=".*Box observation space.*")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
