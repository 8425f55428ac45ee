"""The run directory's plots: what they draw and how they scale."""


def test_error_plot_helpers_break_at_the_wrap_and_scale_to_the_steady_state():
    import numpy as np
    import pytest

    from formation_bridge.commands.simulate import _break_at_wraps, _error_limits

    e = np.array([-170.0, -178.0, 179.0, 170.0, 10.0])
    broken = _break_at_wraps(e)
    assert np.isnan(broken[2]) and np.isfinite(broken[[0, 1, 3, 4]]).all()  # no line across +-180
    approach_then_steady = np.r_[np.linspace(40.0, 0.0, 50), np.full(50, 0.5)]
    assert _error_limits(approach_then_steady, 2.0) == (-6.0, 6.0)  # 3 bands: the steady state readable
    assert _error_limits(np.r_[np.zeros(50), np.full(50, 10.0)], 2.0) == pytest.approx((-13.0, 13.0))
