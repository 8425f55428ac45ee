"""FormationVecEnv: the leader-follower task over the batched worlds (kinematic or JSBSim).

Observation
    The features named in ``EnvConfig.observation`` (:mod:`formation_bridge.control.observations`
    lists each with its unit), float32. With ``obs_source: sensor`` (default) the relative
    state comes from the body-frame sensor model (noise, rate, latency, dropouts of the
    profile; sample-and-hold between deliveries) inverted with the follower's attitude and the
    leader's broadcast heading; airspeeds carry ``sigma_v_mps``. ``truth`` gives exact values.
    With ``estimator: ekf`` (sensor only) the relative state is instead the estimate of one
    :class:`~formation_bridge.control.estimator.RelativeEstimator` per world, fed every control step
    with what the companion bridge receives (own attitude and airspeed/climb, the leader's
    broadcast airspeed/climb/roll/noisy heading, and each delivered body-frame fix with its
    sample and arrival times): what a deployed follower flies (docs/estimator.md, "The EKF in
    evaluation"). Until a world's filter has its first fix it falls back to the held raw value.
Action
    In [-1, 1] per dimension, scaled at the edge: airspeed command
    ``lo + (a + 1) / 2 * (hi - lo)`` m/s (default: the envelope's range), roll command
    ``a * roll_deg`` and, with ``action.altitude``, an altitude setpoint
    ``h_f + a * altitude_offset_m``. The flight controller then clamps to the envelope;
    ``info["airspeed_clamped"]``/``info["roll_clamped"]`` flag when it had to.
    With ``action.base: baseline`` the policy is a residual: the applied action is the
    guidance law's on the observation's inputs (:mod:`formation_bridge.control.guidance`) plus
    ``residual_scale`` times the policy's action, clipped to [-1, 1] (:meth:`FormationVecEnv.compose`).
    Without an altitude action the follower's altitude follows ``altitude_mode``: ``hold``
    (ArduPlane GUIDED keeps the entry altitude) or ``formation`` (a geometric altitude
    setpoint from the measured range and elevation that realises ``xi_f_d``, with the leader's
    broadcast climb rate fed forward: :func:`formation_altitude_setpoint`).
Reward
    :mod:`formation_bridge.learning.rewards` on simulator truth, minus ``terminal_penalty`` on a
    termination.
Termination vs truncation
    ``terminated``: the follower came within ``collision_range_m`` of the leader or lost it
    beyond ``lost_range_m``, or (JSBSim) an aircraft's simulation ended early — NaN state,
    stall or ground contact — flagged by ``info["failure"]`` (always False on the kinematic
    world; the reason is in ``info["failure_reason"]``). ``truncated``: the episode reached
    its length (a time limit: learners must bootstrap).
World backend (``EnvConfig.sim``)
    ``kinematic`` (default): :class:`~formation_bridge.sim.kinematic.KinematicWorld`, the batched
    lag model for training. ``jsbsim``: :class:`~formation_bridge.sim.jsbsim_world.JSBSimWorld`,
    one 6-DOF :class:`~formation_bridge.sim.twin.TwinSim` per world behind its autopilots, for
    evaluation (imported only then: this module does not import jsbsim). Both start from the
    same initial-condition sampling and take the same setpoints; on JSBSim the sensor model
    uses the follower's real pitch and heading and the leader's real heading (the kinematic
    world has theta = gamma, psi = chi).

:class:`FormationVecEnv` steps N worlds as one array with automatic reset;
:class:`~formation_bridge.learning.gym_env.FormationEnv` is the single-world ``gymnasium.Env``
(``check_env`` passes); this module does not import gymnasium.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from formation_bridge.config import FieldError, Interval, require
from formation_bridge.control.estimator import EstimatorParams, RelativeEstimator
from formation_bridge.control.guidance import LEADER_TARGET_STEP_MPS, GuidanceGains, compose_residual, guidance_action
from formation_bridge.control.observations import (
    PAPER_FEATURES,
    ObsInputs,
    azimuth_error,
    check_features,
    formation_altitude_setpoint,
    observe,
)
from formation_bridge.control.observations import observation_size as _observation_size
from formation_bridge.learning.rewards import PAPER_REWARD, RewardConfig, RewardInputs, reward
from formation_bridge.physics.airframe import Airframe, load_airframe
from formation_bridge.physics.autopilot_profile import AutopilotProfile, load_profile
from formation_bridge.physics.relative import (
    course_offset,
    formation_offset_ned,
    relative_state,
    turn_rates_about_velocity,
)
from formation_bridge.scenarios import (
    ProgramTable,
    Scenario,
    load_scenario,
    random_scenario,
    require_pair,
    sample_program,
    validate,
)
from formation_bridge.sensors import (
    BodyMeasurement,
    SensorTiming,
    add_noise,
    measure_body,
    measurement_to_relative,
    sensor_profile,
)
from formation_bridge.sim.kinematic import CHI_, CLIMB_, D_, E_, FOLLOWER, LEADER, N_, PHI_, V_, KinematicWorld

RANDOM = "random"
MAX_SEGMENTS = 32


@dataclass(frozen=True)
class ActionConfig:
    airspeed_mps: tuple[float, float] | None = None
    """Airspeed command range [lo, hi] m/s; None: the airframe envelope's [min, max]."""
    roll_deg: float = 45.0
    """Roll command range +-roll_deg."""
    altitude: bool = False
    """Third action: altitude setpoint (3D formation)."""
    altitude_offset_m: float = 30.0
    """Altitude action range: own altitude +- this."""
    base: Literal["none", "baseline"] = "none"
    """``baseline``: a residual policy. The applied action is the guidance law's
    (:mod:`formation_bridge.control.guidance`) plus ``residual_scale`` times the policy's, clipped to [-1, 1]."""
    residual_scale: tuple[float, ...] = (0.25, 0.25)
    """Per action: the largest correction a residual policy adds, in normalised action units."""
    base_gains: GuidanceGains = field(default_factory=GuidanceGains)
    """Gains of the base law (recorded in the policy manifest, so a policy flies as trained)."""

    def __post_init__(self) -> None:
        if self.airspeed_mps is not None:
            lo, hi = self.airspeed_mps
            require(0 < lo < hi, "airspeed_mps", f"needs 0 < lo < hi (got {list(self.airspeed_mps)})")
        require(0 < self.roll_deg < 90, "roll_deg", f"must be in (0, 90) (got {self.roll_deg})")
        require(self.altitude_offset_m > 0, "altitude_offset_m", "must be > 0")
        require(self.base in ("none", "baseline"), "base", f"must be none or baseline (got {self.base!r})")
        if self.base != "none":
            require(not self.altitude, "base", "a residual policy is 2-D (airspeed, roll): set altitude: false")
            require(len(self.residual_scale) == self.size and all(0 < s <= 2 for s in self.residual_scale),
                    "residual_scale", f"needs {self.size} values in (0, 2] (got {list(self.residual_scale)})")

    @property
    def size(self) -> int:
        return 3 if self.altitude else 2


@dataclass(frozen=True)
class EnvConfig:
    scenarios: tuple[str, ...] = ("circle_paper",)
    """Scenario names or files, drawn uniformly per episode; "random" = a new random manoeuvre."""
    airframe: str = "aerosonde"
    sensor: str | None = None
    """Sensor profile name overriding the scenarios' (one profile per env)."""
    obs_source: Literal["truth", "sensor"] = "sensor"
    observation: tuple[str, ...] = PAPER_FEATURES
    action: ActionConfig = field(default_factory=ActionConfig)
    reward: RewardConfig = PAPER_REWARD
    altitude_mode: Literal["hold", "formation"] = "formation"
    episode_steps: int | None = None
    """Steps per episode; None: the scenario's duration_s * control_hz."""
    control_hz: float | None = None
    """Control rate; None: the first scenario's control_hz."""
    collision_range_m: float = 3.0
    lost_range_m: float = 1500.0
    start_range_m: Interval | None = None
    """Initial range of the follower, overriding the scenarios' ``follower_start.range_m``
    (training curricula; evaluation keeps the scenarios')."""
    random_duration_s: float = 120.0
    """Length of the programme of a "random" scenario (it repeats after)."""
    autopilot_profile: str | None = None
    """The follower autopilot's measured response (a profile name in ``configs/autopilots`` or a
    YAML file, :mod:`formation_bridge.physics.autopilot_profile`): the kinematic world's follower flies its
    lags, rate limits and climb/sink limits; the JSBSim twin's follower setpoints are shaped to it.
    None: the airframe's ``response`` (our own flight controller)."""
    airspeed_reads: float = 1.0
    """The follower's airspeed as its autopilot reports and holds it, per true airspeed. An
    ArduPlane's is equivalent airspeed: SITL's ``plane`` reports 0.933 of its true airspeed at
    760 m above sea level (docs/arduplane.md). The EKF and the controller see the reported value,
    and the follower flies the command as the reported one (true airspeed = command / reads)."""
    sim: Literal["kinematic", "jsbsim"] = "kinematic"
    """World backend: the batched kinematic lag model, or JSBSim 6-DOF twins (evaluation)."""
    estimator: Literal["none", "ekf"] = "none"
    """Relative state of a ``sensor`` observation: ``none`` the held raw inversion of the last
    delivered fix; ``ekf`` the relative-state EKF the bridge runs, one per world (per-world Python:
    slower; for evaluation). Needs ``obs_source: sensor``."""
    leader_intent_hz: float | None = None
    """The leader broadcasts its intent (the time to its next programme segment and that segment's
    roll, airspeed and climb: :meth:`~formation_bridge.scenarios.ProgramTable.upcoming`) at this rate,
    on its own clock, into the ``intent_*`` fields of the controllers' inputs (ObsInputs), each with its
    age; None: no intent (those fields NaN)."""
    estimator_tuning: dict[str, Any] = field(default_factory=dict)
    """With ``estimator: ekf``: fields of :class:`~formation_bridge.control.estimator.EstimatorParams`
    set over the sensor profile's (e.g. ``q_bias_m2_s3``), for experiments; empty: the bridge's
    filter exactly."""

    def __post_init__(self) -> None:
        require(len(self.scenarios) > 0, "scenarios", "needs at least one scenario")
        try:
            check_features(self.observation)
        except KeyError as err:
            raise FieldError("observation", str(err.args[0])) from None
        if self.episode_steps is not None:
            require(self.episode_steps > 0, "episode_steps", "must be > 0")
        if self.control_hz is not None:
            require(0 < self.control_hz <= 200, "control_hz", "must be in (0, 200]")
        require(0 < self.collision_range_m < self.lost_range_m, "collision_range_m",
                "needs 0 < collision_range_m < lost_range_m")
        require(0.5 <= self.airspeed_reads <= 1.5, "airspeed_reads",
                f"must be in [0.5, 1.5] (got {self.airspeed_reads})")
        if self.leader_intent_hz is not None:
            require(0 < self.leader_intent_hz <= 200, "leader_intent_hz", "must be in (0, 200] or null")
        require(self.sim in ("kinematic", "jsbsim"), "sim", f"must be kinematic or jsbsim (got {self.sim!r})")
        require(self.estimator in ("none", "ekf"), "estimator", f"must be none or ekf (got {self.estimator!r})")
        require(self.estimator == "none" or self.obs_source == "sensor", "estimator",
                "ekf needs obs_source: sensor (there is nothing to estimate from truth)")
        if self.estimator_tuning:
            require(self.estimator == "ekf", "estimator_tuning", "needs estimator: ekf")
            from dataclasses import fields

            from formation_bridge.sensors import sensor_profile

            known = {f.name for f in fields(EstimatorParams)}
            for name in self.estimator_tuning:
                require(name in known, f"estimator_tuning.{name}", f"not an estimator parameter (known: "
                        f"{', '.join(sorted(known))})")
            try:
                EstimatorParams.from_profile(sensor_profile("paper"), **self.estimator_tuning)
            except (TypeError, ValueError) as err:
                raise FieldError("estimator_tuning", str(err)) from None


def make_world(sim: str, airframe: Airframe, n_worlds: int, dt_s: float,
               follower_profile: AutopilotProfile | None = None) -> Any:
    """The world backend: a :class:`KinematicWorld`, or a JSBSim world (imported only here);
    ``follower_profile``: the follower's autopilot response (None: the airframe's)."""
    if sim == "jsbsim":
        from formation_bridge.sim.jsbsim_world import JSBSimWorld  # imports jsbsim: only on demand

        return JSBSimWorld(airframe, n_worlds, dt_s, follower_profile=follower_profile)
    return KinematicWorld(airframe, n_worlds, dt_s, follower_profile)


class FormationVecEnv:
    """N formation worlds stepped as one array, with automatic reset of ended worlds.

    ``step`` returns ``(obs, reward, terminated, truncated, info)`` with arrays of shape (N, ...).
    A world that ended is reset at once and ``obs`` holds its new first observation; its last
    observation is in ``info["final_observation"]`` (rows of ended worlds) for bootstrapping.
    """

    FORMATIONS = False
    """Whether ``followers:`` scenarios fly here (``formation_env.FormationFleetEnv``)."""

    def __init__(self, config: EnvConfig, n_worlds: int = 1, seed: int | None = None, *,
                 autoreset: bool = True, rng: np.random.Generator | None = None) -> None:
        self.config = config
        self.n = n_worlds
        self.autoreset = autoreset
        self.airframe: Airframe = load_airframe(config.airframe)
        self._scenarios: dict[str, Scenario] = {}
        for name in config.scenarios:
            if name != RANDOM:
                self._scenarios[name] = load_scenario(name, self.airframe)
                if not self.FORMATIONS:
                    require_pair(self._scenarios[name], "training")
        first = next(iter(self._scenarios.values()), None) or load_scenario("circle_paper", self.airframe)
        self.base_scenario = first
        self.control_hz = config.control_hz or first.control_hz
        self.dt_s = 1.0 / self.control_hz
        self.sensor = sensor_profile(config.sensor or first.sensor)
        env = self.airframe.envelope
        lo, hi = config.action.airspeed_mps or (env.airspeed_min_mps, env.airspeed_max_mps)
        self.airspeed_range = (float(lo), float(hi))
        self.roll_max_rad = math.radians(config.action.roll_deg)
        self.action_size = config.action.size
        self.observation_size = _observation_size(config.observation, self.action_size)

        self.autopilot_profile = None if config.autopilot_profile is None else load_profile(config.autopilot_profile)
        self.world = self._make_world(n_worlds)
        self._jsbsim = config.sim == "jsbsim"
        self._no_failure = np.zeros(n_worlds, dtype=bool)
        self._read_world()
        self.world.program = ProgramTable([[(1.0, env.airspeed_min_mps, 0.0, 0.0)]] * n_worlds, MAX_SEGMENTS)
        self.timing = SensorTiming(self.sensor, self.dt_s, n_worlds)
        self.rng = rng if rng is not None else np.random.default_rng(seed)
        self.steps = np.zeros(n_worlds, dtype=np.int64)
        self.episode_steps = np.zeros(n_worlds, dtype=np.int64)
        self.r_d = np.zeros(n_worlds)
        self.eta_l_d = np.zeros(n_worlds)
        self.xi_f_d = np.zeros(n_worlds)
        self.prev_action = np.zeros((n_worlds, self.action_size))
        self.scenario_names = [""] * n_worlds
        # The sensor's delivered measurement (sample-and-hold), and the ring of taken samples.
        self._ring = np.zeros((self.timing.history, 4, n_worlds))
        self._held = np.zeros((4, n_worlds))
        self._rel = self._held
        """(4, N) r, eta_l, eta_f, xi_f of the latest observation (held raw, or the EKF's estimate)."""
        self._bias = np.zeros((2, n_worlds))
        """(2, N) the EKF's velocity bias along and across the leader's track (0 without it), m/s."""
        self._arrived = np.zeros(n_worlds, dtype=bool)
        self._source = np.full(n_worlds, -1, dtype=np.int64)
        self._last_inputs: ObsInputs | None = None
        """What the latest observation was computed from (a residual policy's base law reads it)."""
        # The leader's airspeed target where it last changed, and when (the age that fades the law's
        # feed-forward: GuidanceGains.leader_airspeed_feedforward_fade_s); NaN: none yet this episode.
        self._target_anchor = np.full(n_worlds, np.nan)
        self._target_since_s = np.zeros(n_worlds)
        self._intent = np.full((5, n_worlds), np.nan)
        """The leader's last intent broadcast per world: time to its next segment, that segment's roll,
        airspeed and climb, and when it was sent (episode clock, s); NaN: none yet this episode."""
        self.estimators: list[RelativeEstimator] | None = None
        """With ``estimator: ekf``: each world's filter (a fresh one per episode)."""
        if config.estimator == "ekf":
            # as the bridge builds it, unless an experiment tunes it
            self._estimator_params = EstimatorParams.from_profile(self.sensor, **config.estimator_tuning)
            self.estimators = [self._new_estimator() for _ in range(n_worlds)]
            # The body-frame fixes behind the ring's inversions, and each one's sample time (s, episode clock).
            self._ring_body = np.zeros((self.timing.history, 3, n_worlds))
            self._ring_t = np.zeros((self.timing.history, n_worlds))
            self._last_fix_t = np.full(n_worlds, -np.inf)

    # -- episode start ---------------------------------------------------------------------

    def _make_world(self, n_worlds: int) -> Any:
        return make_world(self.config.sim, self.airframe, n_worlds, self.dt_s, self.autopilot_profile)

    def _followed_airspeed_target(self) -> np.ndarray:
        """The airspeed target the followed aircraft broadcasts (N,): the leader's programme's."""
        return self.world.program.commands(self.world.t_s).airspeed_mps

    def _draw_scenario(self) -> Scenario:
        name = self.config.scenarios[int(self.rng.integers(len(self.config.scenarios)))]
        if name == RANDOM:
            return random_scenario(self.rng, self.airframe, duration_s=self.config.random_duration_s,
                                   base=self.base_scenario)
        return self._scenarios[name]

    def reset(self, seed: int | None = None, mask: np.ndarray | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Start new episodes in every world (or in ``mask``); ``seed`` restarts the generator."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        mask = np.ones(self.n, dtype=bool) if mask is None else mask
        rows = np.nonzero(mask)[0]
        self._place(mask, rows)
        self._read_world()
        self.steps[mask] = 0
        self.prev_action[mask] = 0.0
        self._target_anchor[mask] = np.nan
        self._intent[:, mask] = np.nan
        self.timing.reset(mask)
        meas = self._measure()
        # The sensor has been tracking before the episode: its first delivery is the current truth.
        self._ring[:, :, mask] = meas[None][:, :, mask]
        self._held[:, mask] = meas[:, mask]
        if self.estimators is not None:
            # A fresh filter per episode (the bridge's starts cold): it initialises from the first
            # fix delivered in this episode, and the raw value stands in until then.
            self._ring_body[:, :, mask] = self._body[None][:, :, mask]
            self._ring_t[:, mask] = 0.0
            self._last_fix_t[mask] = -np.inf
            self._bias[:, mask] = 0.0
            for i in rows:
                self.estimators[i] = self._new_estimator()
        # only the new episodes' sensors move on; the other worlds keep this step's deliveries
        arrived, source = self.timing.step(self.rng, mask)
        self._arrived, self._source = np.where(mask, arrived, self._arrived), np.where(mask, source, self._source)
        kept = self._last_inputs
        obs = self._observe(feed=mask)
        if kept is not None and not mask.all():  # the other worlds keep their inputs, hence their observation
            self._last_inputs = ObsInputs(*(np.where(mask if new.ndim == 1 else mask[:, None], new, old)
                                            for new, old in zip(self._last_inputs, kept, strict=True)))
            obs = observe(self.config.observation, self._last_inputs)
        return obs, {}

    def _place(self, mask: np.ndarray, rows: np.ndarray) -> None:
        """Draw the worlds ``rows`` (``mask``) a scenario, programme, set-point and start, and place them."""
        x_new = np.zeros((7, 2, len(rows)))
        wind = np.zeros((3, len(rows)))
        for j, i in enumerate(rows):
            scn = self._draw_scenario()
            program = sample_program(scn, self.rng)
            self.world.program.set_world(int(i), program)
            start, fs = scn.leader.start, scn.follower_start
            chi_l = math.radians(float(start.course_deg.sample(self.rng)))
            p_l = np.array([0.0, 0.0, -start.altitude_m])
            rng_m = float((self.config.start_range_m or fs.range_m).sample(self.rng))
            eta = math.radians(float(fs.eta_l_deg.sample(self.rng)))
            xi = math.radians(float(fs.xi_f_deg.sample(self.rng)))
            p_f = formation_offset_ned(p_l, chi_l, rng_m, eta, xi)
            x_new[[N_, E_, D_], LEADER, j] = p_l
            x_new[[N_, E_, D_], FOLLOWER, j] = p_f
            x_new[V_, LEADER, j] = start.airspeed_mps
            x_new[V_, FOLLOWER, j] = float(fs.airspeed_mps.sample(self.rng))
            x_new[CHI_, LEADER, j] = chi_l
            x_new[CHI_, FOLLOWER, j] = np.mod(chi_l + math.radians(float(fs.course_offset_deg.sample(self.rng))),
                                              2 * np.pi)
            x_new[PHI_, LEADER, j] = program[0].roll_rad  # the leader starts established on its programme
            x_new[CLIMB_, LEADER, j] = program[0].climb_mps
            wind[:, j] = scn.wind.ned
            self.r_d[i] = scn.formation.range_m
            self.eta_l_d[i] = scn.formation.eta_l_rad
            self.xi_f_d[i] = scn.formation.xi_f_rad
            self.episode_steps[i] = self.config.episode_steps or int(round(scn.duration_s * self.control_hz))
            self.scenario_names[i] = scn.name
        self.world.set_state(mask, x_new, wind)

    def _read_world(self) -> None:
        """Read both aircraft views once per world change (sensing, reward and observation share them)."""
        self._views = (self.world.leader, self.world.follower)

    # -- sensing -----------------------------------------------------------------------------

    def _measure(self) -> np.ndarray:
        """One noisy measurement of every world, as (4, N): r, eta_l, eta_f, xi_f. Truth if obs_source=truth."""
        leader, follower = self._views
        if self.config.obs_source == "truth":
            rel = relative_state(leader.position_ned, leader.velocity_air_ned, follower.position_ned,
                                 follower.velocity_air_ned)
            return np.stack([rel.r, rel.eta_l, rel.eta_f, rel.xi_f])
        if self._jsbsim:  # the real attitude of the 6-DOF aircraft
            theta_f, psi_f = self.world.theta_rad[FOLLOWER].copy(), self.world.psi_rad[FOLLOWER].copy()
            theta_l, heading_l = self.world.theta_rad[LEADER].copy(), self.world.psi_rad[LEADER].copy()
        else:  # the kinematic world has no angle of attack and no sideslip: pitch = flight path, heading = course
            theta_f, psi_f, heading_l = follower.gamma_rad, follower.chi_rad, leader.chi_rad
            theta_l = leader.gamma_rad
        m = add_noise(measure_body(leader.position_ned, follower.position_ned, follower.phi_rad, theta_f, psi_f),
                      self.sensor, self.rng)
        heading_l = heading_l + self.sensor.sigma_eta_rad * self.rng.standard_normal(self.n)
        # What the bridge would receive this step besides the fix: own ATTITUDE, the leader's broadcast
        # heading and pitch.
        self._body = np.stack(m)
        self._attitude_f = np.stack([follower.phi_rad, theta_f, psi_f])
        self._heading_l, self._theta_l = heading_l, theta_l
        course_l, course_f = heading_l, psi_f
        if self._jsbsim:  # headings -> air-relative courses, as the bridge's estimator does (kinematic: equal)
            course_l = heading_l + course_offset(leader.phi_rad, theta_l, leader.climb_mps, leader.airspeed_mps)
            course_f = psi_f + course_offset(follower.phi_rad, theta_f, follower.climb_mps, follower.airspeed_mps)
        rel = measurement_to_relative(BodyMeasurement(*m), follower.phi_rad, theta_f, psi_f, course_l,
                                      course_f=course_f)
        return np.stack([rel.r, rel.eta_l, rel.eta_f, rel.xi_f])

    def _sense(self) -> None:
        """Take this step's sample into the ring and deliver what arrives now (sample-and-hold)."""
        k = self.timing.step_index
        slot, cols = k % self.timing.history, np.arange(self.n)
        self._ring[slot, :, cols] = self._measure().T
        if self.estimators is not None:
            self._ring_body[slot, :, cols] = self._body.T
            self._ring_t[slot, cols] = self.steps * self.dt_s
        arrived, source = self.timing.step(self.rng)
        self._arrived, self._source = arrived, source
        if arrived.any():
            cols = np.nonzero(arrived)[0]
            self._held[:, cols] = self._ring[source[cols] % self.timing.history, :, cols].T

    def _new_estimator(self) -> RelativeEstimator:
        # The attitude log must reach back to the oldest fix still in flight (latency).
        return RelativeEstimator(self._estimator_params, attitude_history=max(64, self.timing.history + 4))

    def _estimate(self, airspeed_l: np.ndarray, airspeed_f: np.ndarray, feed: np.ndarray) -> np.ndarray:
        """Feed the filters of the worlds in ``feed`` this step's messages; (4, N) relative state.

        At ``t = steps * dt_s`` (the episode clock, s) each filter gets, in the bridge's order
        (:class:`~formation_bridge.companion.bridge.BridgeCore`): own ATTITUDE (this step's attitude, as
        the sensor model uses it), own VFR_HUD (``airspeed_f`` as observed, climb), the leader's
        VFR_HUD (``airspeed_l`` as observed, climb) and ATTITUDE (roll, the noisy broadcast
        heading), then the fix delivered now, if any, stamped with its sample time (the
        estimator compensates the latency), then ``estimate(t)``. Each fix is fused once.
        Columns of worlds not fed keep their previous value; a world without an estimate yet
        (or a non-finite one) gets the held raw inversion.
        """
        leader, follower = self._views
        rel = self._rel.copy()
        t = (self.steps * self.dt_s).tolist()
        attitude = self._attitude_f.T.tolist()
        own = np.stack([airspeed_f, follower.climb_mps]).T.tolist()
        broadcast = np.stack([airspeed_l, leader.climb_mps, leader.phi_rad, self._heading_l, self._theta_l]).T.tolist()
        history = self.timing.history
        for i in np.nonzero(feed)[0].tolist():
            e, t_i = self.estimators[i], t[i]
            v_l, climb_l, phi_l, heading_l, theta_l = broadcast[i]
            e.on_attitude(t_i, *attitude[i])
            e.on_vfr_hud(t_i, *own[i])
            e.on_leader_vfr_hud(t_i, v_l, climb_l)
            e.on_leader_attitude(t_i, phi_l, heading_l, theta_l)
            if self._arrived[i]:
                slot = int(self._source[i]) % history
                t_sample = float(self._ring_t[slot, i])
                if t_sample > self._last_fix_t[i]:  # never the same fix twice
                    self._last_fix_t[i] = t_sample
                    e.on_measurement(t_i, t_sample, *self._ring_body[slot, :, i].tolist())
            out = e.estimate(t_i)
            if out is not None and math.isfinite(out.r + out.eta_l + out.eta_f + out.xi_f):
                rel[:, i] = (out.r, out.eta_l, out.eta_f, out.xi_f)
                self._bias[:, i] = (out.bias_along, out.bias_cross)
            else:
                rel[:, i] = self._held[:, i]
                self._bias[:, i] = 0.0
        return rel

    def _observe(self, feed: np.ndarray | None = None) -> np.ndarray:
        """The observation of every world; ``feed`` (bool (N,), default all): whose filters take this step."""
        leader, follower = self._views
        v_l, v_f = leader.airspeed_mps, follower.airspeed_mps * self.config.airspeed_reads
        if self.config.obs_source == "sensor" and self.sensor.sigma_v_mps > 0:
            noise = self.sensor.sigma_v_mps * self.rng.standard_normal((2, self.n))
            v_l, v_f = v_l + noise[0], v_f + noise[1]
        if self.estimators is None:
            self._rel = self._held
        else:
            self._rel = self._estimate(v_l, v_f, np.ones(self.n, dtype=bool) if feed is None else feed)
        r, eta_l, eta_f, xi_f = self._rel
        # the leader's autopilot broadcasts its airspeed target as an error against the airspeed it
        # broadcasts (fc_sim: NAV_CONTROLLER_OUTPUT beside VFR_HUD); its target is the programme's
        target_l = self._followed_airspeed_target()
        # (NaN anchors compare False: a fresh episode's first target is a change)
        moved = ~(np.abs(target_l - self._target_anchor) <= LEADER_TARGET_STEP_MPS)
        self._target_anchor = np.where(moved, target_l, self._target_anchor)
        self._target_since_s = np.where(moved, self.world.t_s, self._target_since_s)
        t_next, roll_next, airspeed_next, climb_next, intent_age = self._leader_intent()
        self._last_inputs = ObsInputs(
            r=r, eta_l=eta_l, eta_f=eta_f, xi_f=xi_f, airspeed_l=v_l, airspeed_f=v_f,
            phi_l=leader.phi_rad, phi_f=follower.phi_rad, climb_l=leader.climb_mps, climb_f=follower.climb_mps,
            r_d=self.r_d, eta_l_d=self.eta_l_d, xi_f_d=self.xi_f_d, prev_action=self.prev_action,
            airspeed_error_l=target_l - v_l, airspeed_target_age_l=self.world.t_s - self._target_since_s,
            # its turn banked about its airspeed vector, from what it broadcasts (roll, pitch, climb,
            # airspeed as observed), as the bridge computes it; the kinematic world: pitch = flight path
            turn_rate_l=turn_rates_about_velocity(leader.phi_rad, self.world.theta_rad[LEADER] if self._jsbsim
                                                  else leader.gamma_rad, leader.climb_mps, v_l),
            bias_along=self._bias[0].copy(), bias_cross=self._bias[1].copy(),
            intent_t_next_s=t_next, intent_roll_rad=roll_next, intent_airspeed_mps=airspeed_next,
            intent_climb_mps=climb_next, intent_age_s=intent_age,
        )
        return observe(self.config.observation, self._last_inputs)

    def _leader_intent(self) -> np.ndarray:
        """(5, N): the leader's latest intent broadcast (time to its next segment, that segment's roll,
        airspeed, climb) and its age, s. The leader sends one every ``1 / leader_intent_hz`` of its
        episode clock, the first at the episode's start; all NaN without ``leader_intent_hz``."""
        hz = self.config.leader_intent_hz
        if hz is None:
            return np.full((5, self.n), np.nan)
        t = self.world.t_s
        due = ~(t - self._intent[4] < 1.0 / hz - 1e-9)  # (NaN: none sent yet this episode)
        if due.any():
            t_next, nxt = self.world.program.upcoming(t)
            sent = np.stack([t_next, nxt.roll_rad, nxt.airspeed_mps, nxt.climb_mps, t])
            self._intent[:, due] = sent[:, due]
        return np.concatenate([self._intent[:4], (t - self._intent[4])[None]])

    @property
    def last_inputs(self) -> ObsInputs:
        """What the latest observation was computed from (:class:`ObsInputs`, arrays (N,)): the inputs
        of a controller that reads them directly (the MPC), beside the observation's features."""
        return self._last_inputs

    # -- stepping ---------------------------------------------------------------------------

    def scale_action(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Actions in [-1, 1] (N, A) -> (airspeed m/s, roll rad, altitude offset m or None)."""
        lo, hi = self.airspeed_range
        airspeed = lo + 0.5 * (action[:, 0] + 1.0) * (hi - lo)
        roll = action[:, 1] * self.roll_max_rad
        offset = action[:, 2] * self.config.action.altitude_offset_m if self.action_size == 3 else None
        return airspeed, roll, offset

    def base_action(self) -> np.ndarray:
        """The base law's action (N, 2) on the inputs of the latest observation."""
        a = self.config.action
        return guidance_action(self._last_inputs, self.airspeed_range, self.roll_max_rad, a.base_gains)

    def compose(self, residual: np.ndarray) -> np.ndarray:
        """Applied action of a residual policy for the latest observation."""
        return compose_residual(self.base_action(), residual, self.config.action.residual_scale)

    def step(self, action: np.ndarray):
        action = np.asarray(action, dtype=float).reshape(self.n, self.action_size)
        if not np.all(np.isfinite(action)):
            raise ValueError("FormationVecEnv.step: action contains NaN or inf; nothing was applied")
        action = np.clip(action, -1.0, 1.0)
        residual = None
        if self.config.action.base == "baseline":  # residual policy: the law's action plus the correction
            residual = action
            action = self.compose(action)
        airspeed_cmd, roll_cmd, offset = self.scale_action(action)
        altitude_f = -self.world.x[D_, FOLLOWER]
        if offset is not None:
            altitude_cmd = altitude_f + offset
        elif self.config.altitude_mode == "formation":  # on the observed relative state, as the bridge does
            r, _, _, xi_f = self._rel
            altitude_cmd = formation_altitude_setpoint(altitude_f, r, xi_f, self.r_d, self.xi_f_d,
                                                       self.world.x[CLIMB_, LEADER],
                                                       self.airframe.response.altitude_gain_per_s)
        else:
            altitude_cmd = None
        env = self.airframe.envelope
        v_f = self.world.x[V_, FOLLOWER]
        info: dict[str, Any] = {
            "airspeed_clamped": (airspeed_cmd < env.airspeed_min_mps) | (airspeed_cmd > env.airspeed_max_mps),
            "roll_clamped": np.abs(roll_cmd) > env.bank_limit_rad(v_f),
        }
        # the autopilot holds its reported airspeed at the command
        self.world.step(roll_cmd, airspeed_cmd / self.config.airspeed_reads, altitude_cmd)
        self._read_world()
        self.steps += 1
        action_change = action - self.prev_action
        self.prev_action = action

        leader, follower = self._views
        truth = relative_state(leader.position_ned, leader.velocity_air_ned, follower.position_ned,
                               follower.velocity_air_ned)
        rew = reward(self.config.reward, RewardInputs(truth.r, truth.eta_l, truth.xi_f, self.r_d, self.eta_l_d,
                                                      self.xi_f_d, action_change, residual))
        failure = self.world.failed.copy() if self._jsbsim else self._no_failure.copy()
        terminated = (truth.r < self.config.collision_range_m) | (truth.r > self.config.lost_range_m) | failure
        rew = rew - self.config.reward.terminal_penalty * terminated
        truncated = (self.steps >= self.episode_steps) & ~terminated
        info.update(e_r=truth.r - self.r_d, e_eta=azimuth_error(truth.eta_l, self.eta_l_d),
                    e_xi=truth.xi_f - self.xi_f_d, r=truth.r, t_s=self.world.t_s.copy(),
                    command_airspeed_mps=airspeed_cmd, command_roll_rad=roll_cmd, failure=failure,
                    failure_reason=np.array(self.world.end_reason, dtype=str) if self._jsbsim else np.full(self.n, ""))
        self._sense()
        obs = self._observe()
        done = terminated | truncated
        if self.autoreset and done.any():
            info["final_observation"] = obs.copy()
            obs_new, _ = self.reset(mask=done)
            obs = np.where(done[:, None], obs_new, obs)
        return obs, rew, terminated, truncated, info

    def validate_scenarios(self) -> None:
        for scn in self._scenarios.values():
            validate(scn, self.airframe)
