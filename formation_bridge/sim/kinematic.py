"""The fast training world: N leader-follower pairs as point masses, advanced as one array.

Each aircraft is a point mass in a coordinated turn, flying in an air mass that moves with a
uniform wind. Its flight controller's closed-loop response to setpoints is modelled as
first-order lags with rate limits (:class:`~formation_bridge.physics.airframe.Response`), clamped to
the airframe's envelope (:class:`~formation_bridge.physics.airframe.Envelope`):

- roll:       phi' = clip((phi_c - phi) / tau_phi, +-p_max), |phi| <= bank_limit(V)
- airspeed:   V'   = clip((V_c - V) / tau_V, -a_down, +a_up), V in [V_min, V_max]
- climb rate: h''  = (h'_c - h') / tau_climb,                 h'_c in [-sink_max, climb_max]
- altitude hold (follower): h'_c = k_h (h_c - h)
- kinematics: chi' = g tan(phi) / V; gamma = asin(h' / V);
              p'   = V (cos gamma cos chi, cos gamma sin chi, -sin gamma) + wind.

The follower's roll delay, lags and climb/sink limits may come from a measured autopilot response profile
(:mod:`formation_bridge.physics.autopilot_profile`, ``EnvConfig.autopilot_profile``) instead of the
airframe's ``response``; the leader keeps the airframe's. Lags use their exact discretisation
(1 - exp(-dt/tau)); the position update integrates the arc exactly for the step's mean
airspeed, bank and climb (a sinc chord), so a steady turn is a circle of radius
V^2 / (g tan phi) to rounding error. Attitude for the sensor model:
theta = gamma (angle of attack neglected), psi = chi (no sideslip).

State layout: ``x`` has shape (7, 2, N): rows :data:`STATE_ROWS`, column 0 the leader and 1
the follower. :func:`transition` is the pure step (for any number of aircraft); :class:`KinematicWorld`
owns the arrays of a pair, :class:`FormationWorld` those of a leader and several followers.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from formation_bridge.physics.airframe import G_MPS2, Airframe, Response
from formation_bridge.physics.autopilot_profile import AutopilotProfile
from formation_bridge.physics.relative import velocity_ned

STATE_ROWS = ("north_m", "east_m", "down_m", "airspeed_mps", "chi_rad", "climb_mps", "phi_rad")
N_, E_, D_, V_, CHI_, CLIMB_, PHI_ = range(7)
LEADER, FOLLOWER = 0, 1


class Params(NamedTuple):
    """Per-aircraft constants, arrays broadcastable to (2, N). Build with :func:`params_for`."""

    roll_alpha: np.ndarray
    """1 - exp(-dt / roll_tau_s)."""
    roll_step_max: np.ndarray
    """Largest roll change per step, rad."""
    airspeed_alpha: np.ndarray
    airspeed_step_max: np.ndarray
    """Largest airspeed increase per step, m/s."""
    airspeed_step_down_max: np.ndarray
    """Largest airspeed decrease per step, m/s (positive)."""
    climb_alpha: np.ndarray
    airspeed_min: np.ndarray
    airspeed_max: np.ndarray
    climb_max: np.ndarray
    sink_max: np.ndarray
    roll_limit: np.ndarray
    """The flight controller's bank limit, rad."""
    cos_bank_min: np.ndarray
    """1 / load_factor_max: the bank limit's floor from the load factor."""
    stall_sq: np.ndarray
    """(stall_margin * stall_mps)^2: a level turn at V needs cos(phi) >= stall_sq / V^2."""
    altitude_gain: np.ndarray
    """Altitude hold gain, 1/s."""


def params_for(airframe: Airframe, dt_s: float, shape: tuple[int, ...] = (1, 1),
               follower_profile: AutopilotProfile | None = None) -> Params:
    """Constants of one airframe, broadcast to ``shape`` ((2, N) or broadcastable to it).

    With ``follower_profile`` the followers' rows (1, 2, ... of the leading axis) take that
    autopilot's measured lags, rate limits and climb/sink limits; the leader keeps the airframe's.
    """
    e = airframe.envelope
    leader = _channel_values(airframe.response, e.climb_rate_max_mps, e.sink_rate_max_mps, dt_s)
    follower = leader
    if follower_profile is not None:
        alt = follower_profile.altitude
        follower = _channel_values(follower_profile.response(airframe.response), alt.climb_rate_max_mps,
                                   alt.sink_rate_max_mps, dt_s)

    def per_aircraft(name: str) -> np.ndarray:
        if follower is leader:
            return np.full(shape, leader[name])
        column = np.full((shape[0], 1), follower[name])  # the followers' rows: 1, 2, ...
        column[LEADER] = leader[name]
        return np.broadcast_to(column, shape).copy()

    def full(value: float) -> np.ndarray:
        return np.full(shape, float(value))

    return Params(
        **{name: per_aircraft(name) for name in leader},
        airspeed_min=full(e.airspeed_min_mps),
        airspeed_max=full(e.airspeed_max_mps),
        roll_limit=full(e.roll_limit_rad),
        cos_bank_min=full(1.0 / e.load_factor_max),
        stall_sq=full((e.stall_margin * e.stall_mps) ** 2),
    )


def _channel_values(r: Response, climb_max_mps: float, sink_max_mps: float, dt_s: float) -> dict[str, float]:
    """The per-aircraft :class:`Params` fields of one autopilot response, for steps of ``dt_s``."""
    return {
        **r.per_step(dt_s),
        "climb_max": float(climb_max_mps),
        "sink_max": float(sink_max_mps),
        "altitude_gain": r.altitude_gain_per_s,
    }


def lag_step(x: np.ndarray, target: np.ndarray, alpha: np.ndarray | float, step_down_max: np.ndarray | float,
             step_up_max: np.ndarray | float) -> np.ndarray:
    """The change over one step of a first-order lag with a rate limit: (target - x) * alpha
    (alpha = 1 - exp(-dt / tau), the exact discretisation) clipped to [-step_down_max, step_up_max]."""
    return np.minimum(np.maximum((target - x) * alpha, -step_down_max), step_up_max)


def _clip(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    # np.clip costs ~4x a maximum+minimum pair on small arrays (numpy 2.x dispatch overhead).
    return np.minimum(np.maximum(x, lo), hi)


def _sinc(x: np.ndarray) -> np.ndarray:
    """sin(x) / x by its Taylor series: |error| < x^8/9! (2e-12 at |x| = 0.25 rad; a step turns
    the course by 2x, and 0.5 rad per step needs dt > 1.2 s at the tightest turn we allow)."""
    x2 = x * x
    return 1.0 - x2 * (1.0 / 6.0 - x2 * (1.0 / 120.0 - x2 * (1.0 / 5040.0)))


def bank_limit(params: Params, airspeed: np.ndarray) -> np.ndarray:
    """Largest bank for a level coordinated turn at this airspeed (see Envelope.bank_limit_rad);
    0 at zero airspeed (no lift to bank with)."""
    v2 = np.maximum(airspeed * airspeed, 1e-12)  # (the floor only keeps 0 m/s from dividing by zero)
    cos_min = np.minimum(np.maximum(params.stall_sq / v2, params.cos_bank_min), 1.0)
    return np.minimum(params.roll_limit, np.arccos(cos_min))


def transition(x: np.ndarray, cmd: np.ndarray, params: Params, wind_ned: np.ndarray, dt_s: float) -> np.ndarray:
    """One step of every aircraft: the pure dynamics.

    x: (7, 2, N) state (rows :data:`STATE_ROWS`); cmd: (3, 2, N) commanded roll (rad), airspeed
    (m/s) and climb rate (m/s); wind_ned: (3, N) m/s. Commands are clamped to the envelope
    here, as a flight controller would. Returns the new state (a new array).
    """
    V, chi, climb, phi = x[V_], x[CHI_], x[CLIMB_], x[PHI_]
    lim = bank_limit(params, V)
    roll_cmd = _clip(cmd[0], -lim, lim)
    airspeed_cmd = _clip(cmd[1], params.airspeed_min, params.airspeed_max)
    climb_cmd = _clip(cmd[2], -params.sink_max, params.climb_max)

    d_phi = lag_step(phi, roll_cmd, params.roll_alpha, params.roll_step_max, params.roll_step_max)
    d_v = lag_step(V, airspeed_cmd, params.airspeed_alpha, params.airspeed_step_down_max, params.airspeed_step_max)
    d_climb = (climb_cmd - climb) * params.climb_alpha

    # Mean values over the step drive the exact-arc position update: over a step of constant
    # course rate w the chord is (distance) * sinc(w dt / 2) along the mean course.
    v_mid = V + 0.5 * d_v
    climb_mid = _clip(climb + 0.5 * d_climb, -0.95 * v_mid, 0.95 * v_mid)
    d_chi = (G_MPS2 * dt_s) * np.tan(phi + 0.5 * d_phi) / v_mid
    chi_mid = chi + 0.5 * d_chi
    ground_dist = np.sqrt(v_mid * v_mid - climb_mid * climb_mid) * dt_s * _sinc(0.5 * d_chi)

    out = np.empty_like(x)
    out[N_] = x[N_] + ground_dist * np.cos(chi_mid) + wind_ned[0] * dt_s
    out[E_] = x[E_] + ground_dist * np.sin(chi_mid) + wind_ned[1] * dt_s
    out[D_] = x[D_] + (wind_ned[2] * dt_s - climb_mid * dt_s)
    out[V_] = V + d_v
    out[CHI_] = np.mod(chi + d_chi, 2.0 * np.pi)
    out[CLIMB_] = climb + d_climb
    out[PHI_] = phi + d_phi
    return out


class CommandDelay:
    """A fixed dead time of whole control steps on one command of N worlds (the follower's roll
    under a measured autopilot: ``AutopilotProfile.roll.delay_s``): :meth:`push` returns the
    command given ``steps`` steps before (0 steps: the command itself)."""

    def __init__(self, delay_s: float, dt_s: float, n_worlds: int) -> None:
        self.steps = int(round(delay_s / dt_s))
        self._ring = np.zeros((self.steps, n_worlds))
        self._k = 0

    def fill(self, mask: np.ndarray, value: np.ndarray) -> None:
        """The worlds in ``mask`` start as if ``value`` (M,) had been commanded all along."""
        self._ring[:, mask] = value

    def push(self, cmd: np.ndarray) -> np.ndarray:
        if self.steps == 0:
            return cmd
        k = self._k % self.steps
        out = self._ring[k].copy()
        self._ring[k] = cmd
        self._k += 1
        return out


class AircraftView(NamedTuple):
    """One aircraft of every world, read from the state (copies, shapes (N,) or (N, 3))."""

    position_ned: np.ndarray
    velocity_air_ned: np.ndarray
    airspeed_mps: np.ndarray
    chi_rad: np.ndarray
    gamma_rad: np.ndarray
    climb_mps: np.ndarray
    phi_rad: np.ndarray

    @property
    def altitude_m(self) -> np.ndarray:
        return -self.position_ned[:, 2]


def view(x: np.ndarray, which: int) -> AircraftView:
    """Named copy of aircraft ``which`` (LEADER or FOLLOWER) from state x (7, 2, N)."""
    a = x[:, which, :]
    gamma = np.arcsin(np.clip(a[CLIMB_] / a[V_], -1.0, 1.0))
    return AircraftView(
        position_ned=np.stack([a[N_], a[E_], a[D_]], axis=-1),
        velocity_air_ned=velocity_ned(a[V_], a[CHI_], gamma),
        airspeed_mps=a[V_].copy(),
        chi_rad=a[CHI_].copy(),
        gamma_rad=gamma,
        climb_mps=a[CLIMB_].copy(),
        phi_rad=a[PHI_].copy(),
    )


class PairViews:
    """The two aircraft of each pair-world, read from the world's state ``x`` (7, 2, N)."""

    x: np.ndarray

    @property
    def leader(self) -> AircraftView:
        """The aircraft each follower follows."""
        return view(self.x, LEADER)

    @property
    def follower(self) -> AircraftView:
        return view(self.x, FOLLOWER)


class KinematicWorld(PairViews):
    """N leader-follower worlds: state, clock, the leader's programme and the follower's setpoints.

    The leader flies its programme (``program.commands(t)``); the follower takes roll,
    airspeed and altitude setpoints (altitude hold through the climb-rate loop).
    """

    def __init__(self, airframe: Airframe, n_worlds: int, dt_s: float,
                 follower_profile: AutopilotProfile | None = None) -> None:
        self.airframe = airframe
        self.n = n_worlds
        self.dt_s = dt_s
        self.params = params_for(airframe, dt_s, (2, n_worlds), follower_profile)
        self.follower_roll_delay = CommandDelay(0.0 if follower_profile is None else follower_profile.roll.delay_s,
                                                dt_s, n_worlds)
        self.x = np.zeros((7, 2, n_worlds))
        self.x[V_] = airframe.envelope.airspeed_min_mps  # placeholder until reset
        self.t_s = np.zeros(n_worlds)
        self.wind_ned = np.zeros((3, n_worlds))
        self.altitude_cmd_m = np.zeros(n_worlds)
        self.program = None  # ProgramTable, set by the caller before stepping
        self._cmd = np.zeros((3, 2, n_worlds))

    def set_state(self, mask: np.ndarray, x_new: np.ndarray, wind_ned: np.ndarray) -> None:
        """Place the worlds in ``mask``: x_new (7, 2, M), wind (3, M); the clock restarts at 0."""
        self.x[:, :, mask] = x_new
        self.wind_ned[:, mask] = wind_ned
        self.t_s[mask] = 0.0
        self.altitude_cmd_m[mask] = -x_new[D_, FOLLOWER]
        self.follower_roll_delay.fill(mask, x_new[PHI_, FOLLOWER])

    def step(self, roll_cmd_rad: np.ndarray, airspeed_cmd_mps: np.ndarray,
             altitude_cmd_m: np.ndarray | None = None) -> None:
        """Advance every world by dt_s with the follower's setpoints (N,); altitude None = hold."""
        if altitude_cmd_m is not None:
            self.altitude_cmd_m = np.asarray(altitude_cmd_m, dtype=float)
        leader = self.program.commands(self.t_s)
        cmd = self._cmd
        cmd[0, LEADER], cmd[1, LEADER], cmd[2, LEADER] = leader.roll_rad, leader.airspeed_mps, leader.climb_mps
        cmd[0, FOLLOWER] = self.follower_roll_delay.push(np.asarray(roll_cmd_rad, dtype=float))
        cmd[1, FOLLOWER] = airspeed_cmd_mps
        cmd[2, FOLLOWER] = self.params.altitude_gain[FOLLOWER] * (self.altitude_cmd_m + self.x[D_, FOLLOWER])
        self.x = transition(self.x, cmd, self.params, self.wind_ned, self.dt_s)
        self.t_s = self.t_s + self.dt_s



class FormationWorld(PairViews):
    """N formations of a leader and K followers, seen as K * N pair-worlds.

    The state is (7, 1 + K, N): aircraft 0 the leader, k + 1 follower k. ``references[k]`` is the
    aircraft follower k follows (0: the leader). To the env the formations are K * N pairs
    (the aircraft followed, the follower): pair ``k * N + i`` is follower k of formation i, so
    :attr:`x`, :attr:`leader`, :attr:`follower`, :attr:`t_s` and :meth:`step` read and take
    what :class:`KinematicWorld` does, and with K = 1 and ``references = (0,)`` they are the same
    numbers (tests/test_formations.py).
    """

    def __init__(self, airframe: Airframe, n_formations: int, references: tuple[int, ...], dt_s: float,
                 follower_profile: AutopilotProfile | None = None) -> None:
        self.airframe = airframe
        self.n_formations = n_formations
        self.k = len(references)
        self.references = np.array(references, dtype=np.int64)
        self.n = self.k * n_formations
        self.dt_s = dt_s
        self.params = params_for(airframe, dt_s, (1 + self.k, n_formations), follower_profile)
        self.follower_roll_delay = CommandDelay(0.0 if follower_profile is None else follower_profile.roll.delay_s,
                                                dt_s, self.n)
        self.state = np.zeros((7, 1 + self.k, n_formations))
        self.state[V_] = airframe.envelope.airspeed_min_mps  # placeholder until placed
        self.clock_s = np.zeros(n_formations)
        self.wind_ned = np.zeros((3, n_formations))
        self.altitude_cmd_m = np.zeros(self.n)
        self.airspeed_target_mps = np.zeros((self.k, n_formations))
        """Each follower's airspeed target (its last command inside the envelope): what its autopilot
        broadcasts, as the leader's broadcasts its programme's."""
        self.program = None  # ProgramTable over the N formations, set by the caller before stepping
        self._cmd = np.zeros((3, 1 + self.k, n_formations))

    def place(self, rows: np.ndarray, state: np.ndarray, wind_ned: np.ndarray) -> None:
        """Place formations ``rows``: state (7, 1 + K, M), wind (3, M); their clocks restart at 0."""
        self.state[:, :, rows] = state
        self.wind_ned[:, rows] = wind_ned
        self.clock_s[rows] = 0.0
        pairs = (np.arange(self.k)[:, None] * self.n_formations + rows[None, :]).reshape(-1)
        self.altitude_cmd_m[pairs] = -state[D_, 1:].reshape(-1)
        self.airspeed_target_mps[:, rows] = state[V_, 1:]
        mask = np.zeros(self.n, dtype=bool)
        mask[pairs] = True
        self.follower_roll_delay.fill(mask, self.x[PHI_, FOLLOWER, mask])

    def step(self, roll_cmd_rad: np.ndarray, airspeed_cmd_mps: np.ndarray,
             altitude_cmd_m: np.ndarray | None = None) -> None:
        """Advance every formation by dt_s with the followers' setpoints (K * N,); altitude None = hold."""
        if altitude_cmd_m is not None:
            self.altitude_cmd_m = np.asarray(altitude_cmd_m, dtype=float)
        k, n = self.k, self.n_formations
        leader = self.program.commands(self.clock_s)
        cmd = self._cmd
        cmd[0, LEADER], cmd[1, LEADER], cmd[2, LEADER] = leader.roll_rad, leader.airspeed_mps, leader.climb_mps
        cmd[0, 1:] = self.follower_roll_delay.push(np.asarray(roll_cmd_rad, dtype=float)).reshape(k, n)
        cmd[1, 1:] = np.asarray(airspeed_cmd_mps, dtype=float).reshape(k, n)
        cmd[2, 1:] = self.params.altitude_gain[1:] * (self.altitude_cmd_m.reshape(k, n) + self.state[D_, 1:])
        self.airspeed_target_mps = _clip(cmd[1, 1:], self.params.airspeed_min[1:], self.params.airspeed_max[1:])
        self.state = transition(self.state, cmd, self.params, self.wind_ned, self.dt_s)
        self.clock_s = self.clock_s + self.dt_s

    def pairs(self, per_aircraft: np.ndarray) -> np.ndarray:
        """(..., 1 + K, N) values of every aircraft -> (..., 2, K * N): the aircraft followed and the follower."""
        followed = per_aircraft[..., self.references, :].reshape(*per_aircraft.shape[:-2], self.n)
        follower = per_aircraft[..., 1:, :].reshape(*per_aircraft.shape[:-2], self.n)
        return np.stack([followed, follower], axis=-2)

    def followed_airspeed_target(self) -> np.ndarray:
        """The airspeed target each follower's followed aircraft broadcasts (K * N,), m/s."""
        targets = np.concatenate([self.program.commands(self.clock_s).airspeed_mps[None], self.airspeed_target_mps])
        return targets[self.references].reshape(-1)

    def separations(self) -> np.ndarray:
        """(1 + K, 1 + K, N) distances between every two aircraft of each formation, m (inf on the diagonal)."""
        p = self.state[[N_, E_, D_]]
        gap = np.sqrt(np.sum(np.square(p[:, :, None, :] - p[:, None, :, :]), axis=0))
        gap[np.arange(1 + self.k), np.arange(1 + self.k)] = np.inf
        return gap

    @property
    def x(self) -> np.ndarray:
        """(7, 2, K * N): the pair-worlds' state."""
        return self.pairs(self.state)

    @property
    def t_s(self) -> np.ndarray:
        return np.tile(self.clock_s, self.k)

