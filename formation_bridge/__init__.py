"""formation_bridge: GPS-denied leader-follower formation flight of fixed-wing UAVs.

The public geometry lives in :mod:`formation_bridge.physics.relative`; see its docstring for the
symbols (r, rho, eta_l, eta_f, xi_l, xi_f), frames and signs.
"""

from formation_bridge.physics.relative import RelativeState, relative_state

__version__ = "0.1.0"
__all__ = ["RelativeState", "relative_state", "__version__"]
