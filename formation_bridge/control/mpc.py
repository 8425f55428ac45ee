"""Model-predictive formation control (``--controller mpc``): numpy only, warm-started, one world or many.

Each control tick the controller plans the follower's airspeed and roll set-points over the next
:attr:`MPCConfig.horizon_s` seconds and flies the plan's first set-points. It works on the same
inputs as the guidance law (:class:`~formation_bridge.control.observations.ObsInputs`: the EKF's
relative state, own and broadcast telemetry) plus, when the leader sends it, its intent.

The prediction, in the leader's course axes at the tick (x along its course, y to its right; both
aircraft in the one air mass, so a uniform wind drops out):

- the leader starts at the origin on course 0 at its broadcast airspeed and roll. It flies its
  current segment -- its bank held, its airspeed target (broadcast airspeed plus the broadcast
  airspeed error, faded with the target's age as the law fades it) -- and, with an intent in force
  (:func:`~formation_bridge.control.observations.intent_in_force`), switches to the next segment's
  roll and airspeed ``intent_t_next_s - intent_age_s`` from now. Without one it keeps a constant
  turn rate and its airspeed target (the causal prediction);
- the follower starts at ``h (cos eta_l, sin eta_l)`` on course ``eta_l - eta_f + pi`` at its own
  airspeed and roll, and moves by the EKF's velocity bias besides (its ground velocity beyond its
  airspeed, e.g. an autopilot that reports equivalent airspeed), counted as the law counts it
  (:func:`~formation_bridge.control.guidance.velocity_bias_flown`) and held constant in these axes;
- both fly the kinematic world's point-mass model (:mod:`formation_bridge.sim.kinematic`), written
  here over a plan of steps ``model_dt_s``: roll and airspeed as first-order lags (exact
  discretisation) with rate limits, the commands clamped to the envelope (airspeed range, the bank
  limit per airspeed), the course rate ``g tan(phi) / V``, the exact arc per step at its mean
  airspeed and bank. The leader has the airframe's response, the follower the active autopilot
  profile's (lags, slews, roll dead time). ``tests/test_mpc.py`` holds this model equal to the
  world's transition at the world's step.

The plan is piecewise constant over :attr:`MPCConfig.knots_s` (short knots first: the near future
is flown, the far one only shapes it). It minimises the least-squares cost

    sum_k |R(-chi_l,k) (p_f,k - p_l,k) - d*|^2 / K                 (the slot error, m^2)
    + w_V sum_j (V_c,j - V_c,j-1)^2 + w_phi sum_j (phi_c,j - phi_c,j-1)^2    (effort)
    + w_keep sum_k max(R_keep - |p_f,k - p_l,k|, 0)^2 / K          (the keep-out circle)

(``j - 1`` of the first knot: the set-points flown last tick; ``R_keep`` the law's keep-out radius
``min(separation_m, separation_fraction r_d)``). The airspeed range and the bank limit bound the
decisions (the model clamps commands as the flight controller does; each step's decisions are
projected back into the range). A Levenberg-Marquardt step per iteration: a forward-difference
Jacobian from one batched rollout (every world, every decision perturbed, as one array), the
damped normal equations, then a line search over three step lengths in one more batched rollout.
The next tick starts from this plan shifted by one tick (warm start); the first tick, and the
first after the law flew, from the law's set-points held.

Fallback: a world whose inputs are not finite, whose solve gives a non-finite plan, or every world
when the solve raises or takes longer than :attr:`MPCConfig.deadline_ms`, flies the guidance law's
action this tick; :attr:`MPC.stats` counts the ticks, the solves and the fallbacks, and keeps the
solve's wall time per call (statistics only: with ``deadline_ms`` None no decision reads a clock,
so a run is reproducible bit for bit and ``replay`` recomputes it exactly).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from formation_bridge.config import require
from formation_bridge.control.guidance import (
    GuidanceGains,
    fade_factor,
    guidance_action,
    normalise_action,
    velocity_bias_flown,
)
from formation_bridge.control.observations import INTENT_MAX_AGE_S, ObsInputs, intent_in_force
from formation_bridge.physics.airframe import G_MPS2, Airframe, Response

if TYPE_CHECKING:
    from formation_bridge.physics.autopilot_profile import AutopilotProfile


@dataclass(frozen=True)
class MPCConfig:
    knots_s: tuple[float, ...] = (0.5, 0.5, 0.5, 0.5, 1.0, 1.0, 1.0, 1.0, 2.0, 2.0, 2.0, 2.0)
    """Durations of the plan's pieces, s, each a whole number of ``model_dt_s``; their sum is the horizon."""
    model_dt_s: float = 0.25
    """The prediction's step, s."""
    iterations: int = 1
    """Levenberg-Marquardt iterations per tick (from the warm start)."""
    airspeed_change_weight: float = 0.5
    """``w_V``: cost per (m/s)^2 of set-point change between pieces, m^2 of slot error per (m/s)^2."""
    roll_change_weight: float = 20.0
    """``w_phi``: cost per rad^2 of roll set-point change between pieces."""
    keepout_weight: float = 10000.0
    """``w_keep``: cost per m^2 inside the keep-out circle (per unit of slot error): large, so that it
    outweighs the slot error of an approach from 100 m."""
    keepout_factor: float = 1.0
    """The keep-out circle's radius in units of the law's keep-out radius. 1.5x (where the bridge's
    separation guard hands over to the law) kept figure8's approaches 15 m clear, but without intent
    the plan then swung wide at every reversal (azimuth RMS 15.4 deg against 7.5 at 1x: docs/mpc.md)."""
    damping: float = 1e-2
    """Levenberg-Marquardt damping, relative to the normal matrix's diagonal."""
    intent_max_age_s: float = INTENT_MAX_AGE_S
    """An intent older than this is treated as absent (four missed broadcasts at 2 Hz)."""
    deadline_ms: float | None = None
    """A solve (all worlds) that takes longer than this falls back to the law; None: no deadline (a
    run then depends on its inputs alone: reproducible bit for bit)."""
    gains: GuidanceGains = field(default_factory=GuidanceGains)
    """The law it falls back to (and starts from), and the keep-out radius it shares."""

    def __post_init__(self) -> None:
        require(len(self.knots_s) >= 2, "knots_s", "needs at least two pieces")
        require(0 < self.model_dt_s <= 1.0, "model_dt_s", f"must be in (0, 1] s (got {self.model_dt_s})")
        for d in self.knots_s:
            n = d / self.model_dt_s
            require(d > 0 and abs(n - round(n)) < 1e-9, "knots_s",
                    f"each piece must be a whole number of model_dt_s = {self.model_dt_s} s (got {d})")
        require(self.iterations >= 1, "iterations", f"must be >= 1 (got {self.iterations})")
        for name in ("airspeed_change_weight", "roll_change_weight", "keepout_weight", "keepout_factor", "damping"):
            require(getattr(self, name) >= 0, name, f"must be >= 0 (got {getattr(self, name)})")
        require(self.intent_max_age_s >= 0, "intent_max_age_s", "must be >= 0")
        require(self.deadline_ms is None or self.deadline_ms >= 0, "deadline_ms", "must be >= 0 or null")

    @property
    def horizon_s(self) -> float:
        return float(sum(self.knots_s))


# ---------------------------------------------------------------------------------------------
# The prediction model


class AircraftModel(NamedTuple):
    """One aircraft's response per prediction step (the kinematic world's :class:`Params`, scalars)."""

    dt_s: float
    roll_alpha: float
    roll_step_max: float
    airspeed_alpha: float
    airspeed_step_up: float
    airspeed_step_down: float
    airspeed_min: float
    airspeed_max: float
    roll_limit: float
    cos_bank_min: float
    stall_sq: float
    roll_delay_steps: int
    """Whole prediction steps of roll dead time (the profile's ``roll.delay_s``, rounded)."""


def aircraft_model(airframe: Airframe, dt_s: float, response: Response | None = None,
                   roll_delay_s: float = 0.0) -> AircraftModel:
    """The model of an aircraft of this airframe flying ``response`` (default: the airframe's)."""
    step, e = (response or airframe.response).per_step(dt_s), airframe.envelope
    return AircraftModel(dt_s=dt_s, roll_alpha=step["roll_alpha"], roll_step_max=step["roll_step_max"],
                         airspeed_alpha=step["airspeed_alpha"], airspeed_step_up=step["airspeed_step_max"],
                         airspeed_step_down=step["airspeed_step_down_max"],
                         airspeed_min=e.airspeed_min_mps, airspeed_max=e.airspeed_max_mps,
                         roll_limit=e.roll_limit_rad, cos_bank_min=1.0 / e.load_factor_max,
                         stall_sq=(e.stall_margin * e.stall_mps) ** 2,
                         roll_delay_steps=int(round(roll_delay_s / dt_s)))


def follower_model(airframe: Airframe, dt_s: float, profile: AutopilotProfile | None = None) -> AircraftModel:
    """The follower's model: the airframe's response, or the autopilot profile's (as the world flies it)."""
    if profile is None:
        return aircraft_model(airframe, dt_s)
    return aircraft_model(airframe, dt_s, profile.response(airframe.response), profile.roll.delay_s)


class Track(NamedTuple):
    """A predicted planar track, arrays (..., K) at the ends of the K steps."""

    x_m: np.ndarray
    y_m: np.ndarray
    chi_rad: np.ndarray


def _lags(m: AircraftModel, airspeed0, roll0, airspeed_cmd, roll_cmd):
    """Airspeed and roll through their lags and rate limits: the step means (..., K) of both."""
    steps = airspeed_cmd.shape[-1]
    v, phi = np.array(airspeed0, dtype=float), np.array(roll0, dtype=float)
    v_mid, phi_mid = np.empty(airspeed_cmd.shape), np.empty(airspeed_cmd.shape)
    v_cmd = np.minimum(np.maximum(airspeed_cmd, m.airspeed_min), m.airspeed_max)
    for k in range(steps):
        cos_min = np.minimum(np.maximum(m.stall_sq / np.maximum(v * v, 1e-12), m.cos_bank_min), 1.0)
        lim = np.minimum(m.roll_limit, np.arccos(cos_min))
        phi_c = np.minimum(np.maximum(roll_cmd[..., k], -lim), lim)
        d_phi = np.minimum(np.maximum((phi_c - phi) * m.roll_alpha, -m.roll_step_max), m.roll_step_max)
        d_v = np.minimum(np.maximum((v_cmd[..., k] - v) * m.airspeed_alpha, -m.airspeed_step_down),
                         m.airspeed_step_up)
        v_mid[..., k] = v + 0.5 * d_v
        phi_mid[..., k] = phi + 0.5 * d_phi
        v = v + d_v
        phi = phi + d_phi
    return v_mid, phi_mid


def _sinc(x):
    """sin(x) / x by its Taylor series (as the kinematic world's)."""
    x2 = x * x
    return 1.0 - x2 * (1.0 / 6.0 - x2 * (1.0 / 120.0 - x2 * (1.0 / 5040.0)))


def rollout(m: AircraftModel, x0, y0, chi0, airspeed0, roll0, climb, airspeed_cmd, roll_cmd) -> Track:
    """One aircraft's planar track under commands (..., K) (airspeed m/s, roll rad) from its state
    (broadcastable to (...)); ``climb`` (m/s, constant) shortens the ground distance. The roll command
    reaches the response ``roll_delay_steps`` later (the earlier steps hold ``roll_cmd[..., 0]``)."""
    if m.roll_delay_steps:
        d = min(m.roll_delay_steps, roll_cmd.shape[-1])
        held = np.repeat(roll_cmd[..., :1], d, axis=-1)
        roll_cmd = np.concatenate([held, roll_cmd[..., :roll_cmd.shape[-1] - d]], axis=-1)
    v_mid, phi_mid = _lags(m, airspeed0, roll0, airspeed_cmd, roll_cmd)
    climb = np.asarray(climb, dtype=float)[..., None]
    climb_mid = np.minimum(np.maximum(climb, -0.95 * v_mid), 0.95 * v_mid)
    d_chi = (G_MPS2 * m.dt_s) * np.tan(phi_mid) / v_mid
    chi = np.asarray(chi0, dtype=float)[..., None] + np.cumsum(d_chi, axis=-1)
    chi_mid = chi - 0.5 * d_chi
    ground = np.sqrt(v_mid * v_mid - climb_mid * climb_mid) * m.dt_s * _sinc(0.5 * d_chi)
    x = np.asarray(x0, dtype=float)[..., None] + np.cumsum(ground * np.cos(chi_mid), axis=-1)
    y = np.asarray(y0, dtype=float)[..., None] + np.cumsum(ground * np.sin(chi_mid), axis=-1)
    return Track(x, y, chi)


# ---------------------------------------------------------------------------------------------
# The controller


class MPCStats(NamedTuple):
    ticks: int
    solves: int
    fallbacks: int
    """World-ticks flown by the law instead of the plan."""
    world_ticks: int
    solve_ms: list[float]
    """Wall time of each solve call (all worlds of the call), ms."""


class _Problem(NamedTuple):
    """One tick's data per world (N,) or (N, K): what the cost of a plan is computed from."""

    follower0: tuple
    """(x, y, chi, V, phi) of the follower at the tick (N,)."""
    climb: np.ndarray
    leader: Track
    slot: tuple
    """(along, across) of the set-point, m (N,)."""
    keepout_m: np.ndarray
    last: np.ndarray
    """(N, 2) the airspeed and roll set-points flown last tick."""
    bias_path: tuple
    """(x, y) the follower moves by its velocity bias up to each step, m (N, K): the EKF's bias as
    the law counts it (:func:`~formation_bridge.control.guidance.velocity_bias_flown`), held
    constant in the leader's axes of this tick."""


class MPC:
    """The model-predictive controller for N worlds: :meth:`act` on :class:`ObsInputs` (arrays (N,))
    -> actions in [-1, 1] (N, 2) (the airspeed and roll scaling of ``airspeed_range``, ``roll_max_rad``)."""

    def __init__(self, airframe: Airframe, follower: AircraftModel, airspeed_range: tuple[float, float],
                 roll_max_rad: float, tick_s: float, config: MPCConfig | None = None) -> None:
        self.config = config or MPCConfig()
        c = self.config
        self.follower = follower
        self.leader_model = aircraft_model(airframe, c.model_dt_s)
        self.airspeed_range = airspeed_range
        self.roll_max_rad = roll_max_rad
        self.tick_s = tick_s
        knots = np.asarray(c.knots_s, dtype=float)
        self.n_knots = len(knots)
        steps_per = np.rint(knots / c.model_dt_s).astype(int)
        self.steps = int(steps_per.sum())
        self._knot_of_step = np.repeat(np.arange(self.n_knots), steps_per)
        starts = np.concatenate([[0.0], np.cumsum(knots)[:-1]])
        # warm start: piece j of the next tick is the piece this tick's plan flies at its start + tick
        self._shift = np.minimum(np.searchsorted(np.cumsum(knots), starts + tick_s + 1e-9, side="right"),
                                 self.n_knots - 1)
        self._step_t = (np.arange(self.steps) + 0.5) * c.model_dt_s
        self._plan: np.ndarray | None = None
        """(N, 2, M) the last plan (airspeed, roll per piece); NaN rows: none (cold start)."""
        self._last = None
        self.ticks = self.solves = self.fallbacks = self.world_ticks = 0
        self.solve_ms: list[float] = []

    @classmethod
    def for_env(cls, env: Any, config: MPCConfig | None = None):
        """An eval controller for a :class:`~formation_bridge.learning.env.FormationVecEnv` (not
        imported: ``control`` sits below ``learning``): a callable on its observations that reads the
        env's ``last_inputs``."""
        mpc = cls(env.airframe, follower_model(env.airframe, (config or MPCConfig()).model_dt_s,
                                               env.autopilot_profile),
                  env.airspeed_range, env.roll_max_rad, env.dt_s, config)

        def controller(obs: np.ndarray) -> np.ndarray:
            return mpc.act(env.last_inputs)

        controller.mpc = mpc  # type: ignore[attr-defined]  (the bench reads its statistics)
        return controller

    @property
    def stats(self) -> MPCStats:
        return MPCStats(self.ticks, self.solves, self.fallbacks, self.world_ticks, self.solve_ms)

    def reset(self) -> None:
        """Forget the plans (the next tick starts cold)."""
        self._plan = None
        self._last = None

    # -- one tick --------------------------------------------------------------------------

    def act(self, o: ObsInputs) -> np.ndarray:
        """The actions (N, 2) for the inputs of N worlds (arrays (N,))."""
        o = ObsInputs(*(v if name == "prev_action" else np.atleast_1d(np.asarray(v, dtype=float))
                        for name, v in zip(ObsInputs._fields, o, strict=True)))
        law = guidance_action(o, self.airspeed_range, self.roll_max_rad, self.config.gains)
        n = law.shape[0]
        self.ticks += 1
        self.world_ticks += n
        ok = self._finite(o)
        law_cmd = self._physical(law)
        if self._plan is None or self._plan.shape[0] != n:
            self._plan = np.full((n, 2, self.n_knots), np.nan)
            self._last = law_cmd.copy()
        start = self._warm_start(law_cmd)
        plan = None
        t0 = time.perf_counter()
        try:
            with np.errstate(all="ignore"):
                plan = self._solve(self._problem(o, ok), start)
        except (ArithmeticError, ValueError, np.linalg.LinAlgError):
            plan = None
        elapsed_ms = (time.perf_counter() - t0) * 1e3  # statistics (and the optional deadline)
        self.solve_ms.append(elapsed_ms)
        self.solves += 1
        if plan is None or (self.config.deadline_ms is not None and elapsed_ms > self.config.deadline_ms):
            plan = np.full_like(start, np.nan)
        good = ok & np.isfinite(plan).all(axis=(1, 2))
        self.fallbacks += int(n - good.sum())
        self._plan = np.where(good[:, None, None], plan, np.nan)
        cmd = np.where(good[:, None], plan[:, :, 0], law_cmd)
        self._last = cmd
        action = normalise_action(cmd[:, 0], cmd[:, 1], self.airspeed_range, self.roll_max_rad)
        return np.where(good[:, None], action, law)

    def _finite(self, o: ObsInputs) -> np.ndarray:
        values = np.stack(np.broadcast_arrays(o.r, o.eta_l, o.eta_f, o.xi_f, o.airspeed_l, o.airspeed_f, o.phi_l,
                                              o.phi_f, o.climb_l, o.r_d, o.eta_l_d, o.xi_f_d))
        return np.isfinite(values).all(axis=0) & (values[4] > 1.0) & (values[5] > 1.0)

    def _physical(self, action: np.ndarray) -> np.ndarray:
        """Actions (N, 2) -> (N, 2) airspeed m/s, roll rad (the env's scaling)."""
        lo, hi = self.airspeed_range
        return np.stack([lo + 0.5 * (action[:, 0] + 1.0) * (hi - lo), action[:, 1] * self.roll_max_rad], axis=-1)

    def _warm_start(self, law_cmd: np.ndarray) -> np.ndarray:
        """(N, 2, M): the last plan shifted by one tick; the law's set-points held where there is none."""
        shifted = self._plan[:, :, self._shift]
        cold = ~np.isfinite(shifted).all(axis=(1, 2))
        return np.where(cold[:, None, None], np.repeat(law_cmd[:, :, None], self.n_knots, axis=2), shifted)

    # -- the problem -----------------------------------------------------------------------

    def _leader_commands(self, o: ObsInputs, ok: np.ndarray):
        """The leader's predicted commands (N, K): airspeed, roll, climb; the intent's from its switch on."""
        g = self.config.gains
        target = o.airspeed_l + o.airspeed_error_l * fade_factor(o.airspeed_target_age_l,
                                                                 g.leader_airspeed_feedforward_fade_s)
        n = o.r.shape[0]
        shape = (n, self.steps)
        v_cmd = np.broadcast_to(target[:, None], shape).copy()
        roll_cmd = np.broadcast_to(o.phi_l[:, None], shape).copy()
        climb = np.broadcast_to(o.climb_l[:, None], shape).copy()
        intent = intent_in_force(o, self.config.intent_max_age_s) & ok
        if intent.any():
            t_switch = np.broadcast_to(o.intent_t_next_s - o.intent_age_s, (n,))
            after = intent[:, None] & (self._step_t[None, :] >= t_switch[:, None])
            v_cmd = np.where(after, np.broadcast_to(o.intent_airspeed_mps, (n,))[:, None], v_cmd)
            roll_cmd = np.where(after, np.broadcast_to(o.intent_roll_rad, (n,))[:, None], roll_cmd)
            climb = np.where(after, np.broadcast_to(o.intent_climb_mps, (n,))[:, None], climb)
        return v_cmd, roll_cmd, climb

    def _problem(self, o: ObsInputs, ok: np.ndarray) -> _Problem:
        # worlds with unusable inputs get harmless stand-ins (their plan is not flown)
        r = np.where(ok, o.r, 30.0)
        v_l, v_f = np.where(ok, o.airspeed_l, 20.0), np.where(ok, o.airspeed_f, 20.0)
        o = o._replace(r=r, airspeed_l=v_l, airspeed_f=v_f)
        v_cmd, roll_cmd, climb = self._leader_commands(o, ok)
        zero = np.zeros_like(r)
        leader = rollout(self.leader_model, zero, zero, zero, v_l, o.phi_l, climb[:, 0], v_cmd, roll_cmd)
        h, h_d = r * np.cos(o.xi_f), o.r_d * np.cos(o.xi_f_d)
        follower0 = (h * np.cos(o.eta_l), h * np.sin(o.eta_l), o.eta_l - o.eta_f + np.pi, v_f, o.phi_f)
        g = self.config.gains
        radius = np.minimum(g.separation_m, g.separation_fraction * o.r_d)
        keepout = self.config.keepout_factor * radius * np.ones_like(r)
        b_along, b_cross = velocity_bias_flown(np.where(ok, o.bias_along, 0.0), np.where(ok, o.bias_cross, 0.0), g)
        # held constant in this tick's axes: turned with the leader's predicted course instead, the
        # kinematic check of docs/mpc.md gave 0.94 deg / 0.68 m instead of 0.46 deg / 0.27 m
        t_end = (np.arange(self.steps) + 1.0) * self.config.model_dt_s  # where the rollout's positions are
        bias_path = (b_along[:, None] * t_end, b_cross[:, None] * t_end)
        return _Problem(follower0, o.climb_l, leader, (h_d * np.cos(o.eta_l_d), h_d * np.sin(o.eta_l_d)),
                        keepout, self._last, bias_path)

    def residuals(self, p: _Problem, plan: np.ndarray) -> np.ndarray:
        """The cost's residual vector (N, C, R) of plans (N, C, 2, M) (C candidates per world)."""
        c = self.config
        expand = (slice(None), None)
        x0, y0, chi0, v0, phi0 = (a[expand] for a in p.follower0)
        per_step = plan[..., self._knot_of_step]
        track = rollout(self.follower, x0, y0, chi0, v0, phi0, p.climb[expand], per_step[..., 0, :],
                        per_step[..., 1, :])
        lx, ly, lchi = (a[:, None, :] for a in p.leader)
        dx, dy = track.x_m + p.bias_path[0][:, None, :] - lx, track.y_m + p.bias_path[1][:, None, :] - ly
        cos, sin = np.cos(lchi), np.sin(lchi)
        scale = 1.0 / math.sqrt(self.steps)
        along = (cos * dx + sin * dy - p.slot[0][:, None, None]) * scale
        across = (-sin * dx + cos * dy - p.slot[1][:, None, None]) * scale
        inside = np.maximum(p.keepout_m[:, None, None] - np.sqrt(dx * dx + dy * dy), 0.0)
        keep = math.sqrt(c.keepout_weight) * scale * inside
        previous = np.concatenate([p.last[:, None, :, None] * np.ones_like(plan[..., :1]), plan[..., :-1]], axis=-1)
        change = plan - previous
        effort_v = math.sqrt(c.airspeed_change_weight) * change[..., 0, :]
        effort_phi = math.sqrt(c.roll_change_weight) * change[..., 1, :]
        return np.concatenate([along, across, keep, effort_v, effort_phi], axis=-1)

    def _bounds(self) -> tuple[np.ndarray, np.ndarray]:
        roll = min(self.follower.roll_limit, self.roll_max_rad)
        lo = np.array([[max(self.follower.airspeed_min, self.airspeed_range[0])], [-roll]])
        hi = np.array([[min(self.follower.airspeed_max, self.airspeed_range[1])], [roll]])
        return lo, hi

    def _solve(self, p: _Problem, start: np.ndarray) -> np.ndarray:
        """``iterations`` Levenberg-Marquardt steps from ``start`` (N, 2, M) -> the plan (N, 2, M)."""
        lo, hi = self._bounds()
        u = np.minimum(np.maximum(start, lo), hi)
        n, m2 = u.shape[0], 2 * self.n_knots
        step = np.array([[0.05], [0.005]]) * np.ones((2, self.n_knots))
        step = np.where(u + step > hi, -step, step).reshape(n, m2)  # perturb inwards at a bound
        for _ in range(self.config.iterations):
            flat = u.reshape(n, 1, m2)
            candidates = np.repeat(flat, m2 + 1, axis=1)
            candidates[:, 1:, :] += np.eye(m2)[None] * step[:, None, :]
            res = self.residuals(p, candidates.reshape(n, m2 + 1, 2, self.n_knots))
            f0 = res[:, 0, :]
            jac = (res[:, 1:, :] - f0[:, None, :]) / step[:, :, None]  # (N, m2, R): J transposed
            jtj = jac @ jac.transpose(0, 2, 1)
            grad = jac @ f0[:, :, None]
            diag = np.diagonal(jtj, axis1=1, axis2=2)
            damped = jtj + (self.config.damping * diag + 1e-9)[:, :, None] * np.eye(m2)[None]
            delta = -np.linalg.solve(damped, grad)[:, :, 0]
            u = self._line_search(p, u, delta.reshape(n, 2, self.n_knots), f0, lo, hi)
        return u

    def _line_search(self, p: _Problem, u, delta, f0, lo, hi):
        """The best of the full, half and quarter step (projected into the bounds), or none."""
        alphas = np.array([1.0, 0.5, 0.25])
        trial = np.minimum(np.maximum(u[:, None] + alphas[None, :, None, None] * delta[:, None], lo), hi)
        cost = np.sum(self.residuals(p, trial) ** 2, axis=-1)  # (N, 3)
        best = np.argmin(cost, axis=1)
        rows = np.arange(u.shape[0])
        better = cost[rows, best] < np.sum(f0 * f0, axis=-1)
        return np.where(better[:, None, None], trial[rows, best], u)
