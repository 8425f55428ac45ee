"""Rewards built from named pure terms (dm_control style): reward = -sum_k weight_k * term_k.

The paper's reward (eq. 8) is ``rho_sq + eta_sq_unwrapped`` with unit weights:
r_t = -(rho - rho_d)^2 - (eta_l - eta_l_d)^2, the azimuth difference taken on [0, 2 pi)
without wrapping, exactly as typeset. The other terms weigh range in metres, wrap the
azimuth, add elevation and command smoothness: what the paper's conclusion asks for
("normalizing it so that ... various leader trajectories").

Unbounded costs (``position_abs``, ``range_abs``) make ending an episode early cheaper than
flying it far from the set-point, so a learner can prefer to lose the leader: the bounded
``position_log`` / ``*_fine`` terms (each in [0, 1]) with a ``terminal_penalty`` above
max-cost / (1 - gamma) do not have that flaw.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from formation_bridge.config import require
from formation_bridge.metrics import in_band
from formation_bridge.physics.relative import wrap_pi


class RewardInputs(NamedTuple):
    """Truth of the step (N,) and the action change (N, A)."""

    r: np.ndarray
    eta_l: np.ndarray
    xi_f: np.ndarray
    r_d: np.ndarray
    eta_l_d: np.ndarray
    xi_f_d: np.ndarray
    action_change: np.ndarray
    residual: np.ndarray | None = None
    """(N, A) a residual policy's own action in [-1, 1] (None: not a residual policy)."""


def term_rho_sq(x: RewardInputs) -> np.ndarray:
    """(rho - rho_d)^2, 1/m^2 (paper eq. 8)."""
    return (1.0 / x.r - 1.0 / x.r_d) ** 2


def term_eta_sq_unwrapped(x: RewardInputs) -> np.ndarray:
    """(eta_l - eta_l_d)^2 with eta on [0, 2 pi), unwrapped, rad^2 (paper eq. 8)."""
    return (x.eta_l - x.eta_l_d) ** 2


def term_eta_sq(x: RewardInputs) -> np.ndarray:
    """wrap(eta_l - eta_l_d)^2, rad^2."""
    return wrap_pi(x.eta_l - x.eta_l_d) ** 2


def term_range_abs(x: RewardInputs) -> np.ndarray:
    """|r - r_d| / 10 m: linear far away, so a distant follower still sees a useful gradient."""
    return np.abs(x.r - x.r_d) / 10.0


def term_range_sq(x: RewardInputs) -> np.ndarray:
    """((r - r_d) / 10 m)^2, capped at 100 (100 m error)."""
    return np.minimum(((x.r - x.r_d) / 10.0) ** 2, 100.0)


def term_position_abs(x: RewardInputs) -> np.ndarray:
    """Horizontal distance to the set-point position, / 10 m (range and azimuth in one metric term)."""
    return _position_error_m(x) / 10.0


def _position_error_m(x: RewardInputs) -> np.ndarray:
    dx = x.r * np.cos(x.eta_l) - x.r_d * np.cos(x.eta_l_d)
    dy = x.r * np.sin(x.eta_l) - x.r_d * np.sin(x.eta_l_d)
    return np.hypot(dx, dy)


def term_position_log(x: RewardInputs) -> np.ndarray:
    """log(1 + |dp| / 20 m) / log(1 + 1500 / 20), capped at 1: a pull that never vanishes out to
    the lost-leader range (a capped linear cost is flat beyond its cap and gives a follower that
    strayed no gradient back), yet bounded, so no episode is costlier than ending it."""
    return np.minimum(np.log1p(_position_error_m(x) / 20.0) / np.log1p(1500.0 / 20.0), 1.0)


def term_position_fine(x: RewardInputs) -> np.ndarray:
    """1 - exp(-|dp| / 5 m): sharp near the set-point, bounded by 1."""
    return -np.expm1(-_position_error_m(x) / 5.0)


def term_eta_fine(x: RewardInputs) -> np.ndarray:
    """1 - exp(-|wrap(eta_l - eta_l_d)| / 0.05 rad): sharp within a few degrees, bounded by 1."""
    return -np.expm1(-np.abs(wrap_pi(x.eta_l - x.eta_l_d)) / 0.05)


def term_xi_fine(x: RewardInputs) -> np.ndarray:
    """1 - exp(-|xi_f - xi_f_d| / 0.05 rad)."""
    return -np.expm1(-np.abs(x.xi_f - x.xi_f_d) / 0.05)


def term_xi_sq(x: RewardInputs) -> np.ndarray:
    """(xi_f - xi_f_d)^2, rad^2."""
    return (x.xi_f - x.xi_f_d) ** 2


def term_out_of_band(x: RewardInputs) -> np.ndarray:
    """1 outside the settle band (|e_r| <= 2 m, |e_eta| <= 3 deg, |e_xi| <= 3 deg; SPEC metrics), 0 inside:
    a bonus for holding the band, written as a cost."""
    e_eta = wrap_pi(x.eta_l - x.eta_l_d)
    return 1.0 - in_band(x.r - x.r_d, e_eta, x.xi_f - x.xi_f_d).astype(float)


PROXIMITY_RANGE_M = 15.0


def term_proximity(x: RewardInputs) -> np.ndarray:
    """max(0, 1 - r / 15 m): 0 beyond half the nearest shipped set-point range (30 m), 1 at contact;
    a dense cost of closing on the leader, where the collision penalty is one sparse event."""
    return np.maximum(0.0, 1.0 - x.r / PROXIMITY_RANGE_M)


def term_action_rate_sq(x: RewardInputs) -> np.ndarray:
    """Sum over action dimensions of the squared per-step change (normalised units)."""
    return np.sum(x.action_change**2, axis=-1)


def term_residual_sq(x: RewardInputs) -> np.ndarray:
    """Sum of the squared residual actions (normalised units): a residual policy pays for leaving
    its base law, so it corrects only where correcting pays (zero without a base law)."""
    if x.residual is None:
        return np.zeros_like(x.r)
    return np.sum(x.residual**2, axis=-1)


TERMS = {
    "rho_sq": term_rho_sq,
    "eta_sq_unwrapped": term_eta_sq_unwrapped,
    "eta_sq": term_eta_sq,
    "range_abs": term_range_abs,
    "range_sq": term_range_sq,
    "position_abs": term_position_abs,
    "position_log": term_position_log,
    "position_fine": term_position_fine,
    "eta_fine": term_eta_fine,
    "xi_fine": term_xi_fine,
    "xi_sq": term_xi_sq,
    "out_of_band": term_out_of_band,
    "proximity": term_proximity,
    "action_rate_sq": term_action_rate_sq,
    "residual_sq": term_residual_sq,
}


@dataclass(frozen=True)
class RewardConfig:
    """Weights of the named terms (zero: unused) and the penalty of an early termination."""

    rho_sq: float = 0.0
    eta_sq_unwrapped: float = 0.0
    eta_sq: float = 0.0
    range_abs: float = 0.0
    range_sq: float = 0.0
    position_abs: float = 0.0
    position_log: float = 0.0
    position_fine: float = 0.0
    eta_fine: float = 0.0
    xi_fine: float = 0.0
    xi_sq: float = 0.0
    out_of_band: float = 0.0
    proximity: float = 0.0
    action_rate_sq: float = 0.0
    residual_sq: float = 0.0
    terminal_penalty: float = 0.0
    """Subtracted once when an episode terminates (collision or lost leader)."""

    def __post_init__(self) -> None:
        for name in (*TERMS, "terminal_penalty"):
            require(getattr(self, name) >= 0, name, f"weights are >= 0 (got {getattr(self, name)})")


PAPER_REWARD = RewardConfig(rho_sq=1.0, eta_sq_unwrapped=1.0)


def reward(config: RewardConfig, x: RewardInputs) -> np.ndarray:
    """-sum of weighted terms, (N,)."""
    total = np.zeros_like(x.r)
    for name, fn in TERMS.items():
        weight = getattr(config, name)
        if weight:
            total = total - weight * fn(x)
    return total
