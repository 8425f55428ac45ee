"""The 6-DOF world: N leader-follower pairs, each a JSBSim :class:`~formation_bridge.sim.twin.TwinSim`.

Same interface as :class:`~formation_bridge.sim.kinematic.KinematicWorld`, so
:class:`~formation_bridge.learning.env.FormationVecEnv` can run on either (``EnvConfig.sim``):

- ``set_state(mask, x_new, wind_ned)`` places both aircraft of the worlds in ``mask`` from a
  kinematic-layout state (7, 2, M) (:data:`~formation_bridge.sim.kinematic.STATE_ROWS`: NED
  position, airspeed, air-relative course chi, climb rate, roll) and a uniform wind (3, M);
  every JSBSim aircraft starts on a fresh instance (bitwise reproducible).
- ``step(roll_cmd, airspeed_cmd, altitude_cmd_or_None)`` advances one control period: the
  leader flies ``program.commands(t)`` (roll, airspeed, climb rate) through its autopilot, the
  follower takes the setpoints (altitude None: hold the last one; the entry altitude at first).
- ``x`` (7, 2, N) mirrors the truth in the kinematic layout; ``leader`` / ``follower`` are
  :class:`~formation_bridge.sim.kinematic.AircraftView` s built from JSBSim truth (exact NED
  positions and air-relative velocity vectors); ``theta_rad`` / ``psi_rad`` (2, N) hold the
  real pitch and heading for the sensor model (which the kinematic world approximates by
  gamma and chi).
- ``failed`` (N,) flags worlds whose episode ended inside JSBSim (NaN, stall, ground
  contact; reason in ``end_reason``). A failed world keeps its last finite state until it is
  placed again.

With a follower autopilot profile (``follower_profile``, ``EnvConfig.autopilot_profile``) the
follower's setpoints pass through that autopilot's reference model first
(:mod:`formation_bridge.sim.setpoint_shaping`): the twin answers with the profile's lags and limits
where they are slower than our own loop's.

Start states: the aircraft start at zero sideslip with the angle of attack and autopilot
integrators of a steady level turn at their airspeed and bank, interpolated in a trim table
flown once per model (:func:`trim_table`), so the start transient is small.
Frames: the shared NED of one :class:`~formation_bridge.sim.jsbsim_aircraft.NedOrigin`. Its down axis
differs from the autopilot's altitude above the ellipsoid by the Earth's curvature (~0.08 m
at 1 km), so altitude setpoints are converted at the follower's position.

This module imports jsbsim (through :mod:`formation_bridge.sim.jsbsim_aircraft`); the env imports it lazily.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np

from formation_bridge.physics.airframe import Airframe
from formation_bridge.physics.autopilot_profile import AutopilotProfile
from formation_bridge.scenarios import ProgramTable
from formation_bridge.sim.autopilot import Setpoints
from formation_bridge.sim.jsbsim_aircraft import DEFAULT_ORIGIN, AircraftState, InitialState, NedOrigin
from formation_bridge.sim.kinematic import (
    CHI_,
    CLIMB_,
    D_,
    E_,
    FOLLOWER,
    LEADER,
    N_,
    PHI_,
    V_,
    AircraftView,
    CommandDelay,
)
from formation_bridge.sim.setpoint_shaping import ShapedSetpoints, shape, shaper_params
from formation_bridge.sim.twin import AutopilotTrim, PilotedAircraft, TwinSim

PHYSICS_HZ_NOMINAL = 120.0
"""Physics rate aimed at; the actual one is a whole multiple of the control rate (see :func:`physics_hz_for`)."""
AUTOPILOT_HZ = 60.0
TRIM_POINTS = 6
"""Airspeeds of the start-trim table, evenly spaced over the envelope's command range."""
TRIM_SETTLE_S = 20.0
"""Level flight under the autopilot per trim point (the integrators settle in ~15 s)."""


def physics_hz_for(control_hz: float) -> float:
    """A physics rate near 120 Hz that is a whole multiple of the control rate (one control
    period = a whole number of physics steps, so the world's clock is exact)."""
    return control_hz * max(1, round(PHYSICS_HZ_NOMINAL / control_hz))


class TrimTable(NamedTuple):
    """Steady level flight under the autopilot, per airspeed (arrays of shape (K,))."""

    airspeed_mps: np.ndarray
    alpha_rad: np.ndarray
    theta_int_rad: np.ndarray
    """The autopilot's pitch integrator (it absorbs the trim angle of attack and elevator)."""
    throttle_int: np.ndarray

    def at(self, airspeed_mps: float, roll_rad: float) -> tuple[float, float, float]:
        """(alpha, theta_int, throttle_int) for a steady level turn at bank ``roll_rad``.

        A level turn at load factor n = 1/cos(phi) flies the lift coefficient of level flight at
        V sqrt(cos(phi)); its pitch integrator sits at theta ~ alpha cos(phi) plus the elevator
        share of level flight at that speed. Throttle: the level value at V (induced drag neglected).
        """
        v_eq = airspeed_mps * math.sqrt(max(math.cos(roll_rad), 0.3))
        alpha = float(np.interp(v_eq, self.airspeed_mps, self.alpha_rad))
        theta_int = float(np.interp(v_eq, self.airspeed_mps, self.theta_int_rad))
        theta_int -= alpha * (1.0 - math.cos(roll_rad))
        return alpha, theta_int, float(np.interp(airspeed_mps, self.airspeed_mps, self.throttle_int))


def envelope_trim(airframe) -> TrimTable:
    """:func:`trim_table` of an airframe's model over its airspeed envelope (:data:`TRIM_POINTS`)."""
    env = airframe.envelope
    return trim_table(airframe.jsbsim_model,
                      tuple(np.linspace(env.airspeed_min_mps, env.airspeed_max_mps, TRIM_POINTS)))


@functools.lru_cache(maxsize=8)
def trim_table(model: str, airspeeds_mps: tuple[float, ...], altitude_m: float = 300.0) -> TrimTable:
    """Fly the model level at each airspeed for :data:`TRIM_SETTLE_S` under its autopilot and
    read angle of attack and integrators (deterministic: fresh instances; ~0.3 s, cached)."""
    rows = []
    for v in airspeeds_mps:
        pilot = PilotedAircraft(model, dt_s=1.0 / PHYSICS_HZ_NOMINAL,
                                autopilot_every=round(PHYSICS_HZ_NOMINAL / AUTOPILOT_HZ))
        pilot.reset(InitialState((0.0, 0.0, -altitude_m), v, 0.0, 0.0, 0.0, 0.1))
        pilot.fly(Setpoints(0.0, v, None), round(TRIM_SETTLE_S * PHYSICS_HZ_NOMINAL))
        s, st = pilot.state(), pilot.ap_state
        if pilot.ended or st is None:
            raise RuntimeError(f"trim of {model} at {v} m/s failed: {pilot.aircraft.end_reason}")
        rows.append((v, s.alpha_rad, st.theta_int, st.throttle_int))
    a = np.array(rows)
    return TrimTable(a[:, 0], a[:, 1], a[:, 2], a[:, 3])


def _row(s: AircraftState) -> np.ndarray:
    """Kinematic-layout state (7,) of one JSBSim truth: air-relative course and climb rate."""
    v = s.air_velocity_ned_mps
    return np.array([s.position_ned_m[0], s.position_ned_m[1], s.position_ned_m[2], s.airspeed_mps,
                     math.atan2(v[1], v[0]) % (2.0 * math.pi), -v[2], s.phi_rad])


def _finite(s: AircraftState) -> bool:
    # one sum: NaN or inf anywhere makes it non-finite (cheaper than np.isfinite on each array)
    return math.isfinite(float(s.position_ned_m.sum() + s.air_velocity_ned_mps.sum()) + s.airspeed_mps + s.phi_rad
                         + s.theta_rad + s.psi_rad)


class AircraftNow(NamedTuple):
    """One aircraft of one world (:meth:`JSBSimWorld.aircraft_now`): shared NED frame, SI units."""

    position_ned: np.ndarray
    """(3,), m."""
    velocity_air_ned: np.ndarray
    """(3,), m/s, relative to the air mass."""
    airspeed_mps: float
    phi_rad: float
    theta_rad: float
    psi_rad: float


class JSBSimWorld:
    """N JSBSim leader-follower twins stepped in a Python loop (N small: evaluation, not training)."""

    def __init__(self, airframe: Airframe, n_worlds: int, dt_s: float, *,
                 origin: NedOrigin = DEFAULT_ORIGIN, follower_profile: AutopilotProfile | None = None) -> None:
        if not airframe.jsbsim_model:
            raise ValueError(f"airframe {airframe.name!r} names no JSBSim model (jsbsim_model)")
        self.airframe = airframe
        self.n = n_worlds
        self.dt_s = dt_s
        control_hz = 1.0 / dt_s
        self.physics_hz = physics_hz_for(control_hz)
        model = airframe.jsbsim_model
        self.twins = [TwinSim(model, control_hz=control_hz, physics_hz=self.physics_hz, autopilot_hz=AUTOPILOT_HZ,
                              origin=origin) for _ in range(n_worlds)]
        self.origin = origin
        self.trim = envelope_trim(airframe)
        self.x = np.zeros((7, 2, n_worlds))
        self.x[V_] = airframe.envelope.airspeed_min_mps  # placeholder until placed
        self.theta_rad = np.zeros((2, n_worlds))
        self.psi_rad = np.zeros((2, n_worlds))
        self.t_s = np.zeros(n_worlds)
        self.wind_ned = np.zeros((3, n_worlds))
        self.altitude_cmd_m = np.zeros(n_worlds)
        """Follower altitude setpoint, m up in the shared NED frame (= -down)."""
        self.failed = np.zeros(n_worlds, dtype=bool)
        self._leaders_flown = False  # by fly_leaders_ahead, for the next step
        self.end_reason = [""] * n_worlds
        self._pos = np.zeros((2, n_worlds, 3))
        self._vel_air = np.zeros((2, n_worlds, 3))
        self._placed = np.zeros(n_worlds, dtype=bool)
        self.program: ProgramTable | None = None  # set by the caller before stepping
        self._shaper = None if follower_profile is None else shaper_params(follower_profile, airframe.response, dt_s)
        self.shaped = ShapedSetpoints(np.zeros(n_worlds), np.zeros(n_worlds), np.zeros(n_worlds))
        self.follower_roll_delay = CommandDelay(0.0 if follower_profile is None else follower_profile.roll.delay_s,
                                                dt_s, n_worlds)
        """The follower's shaped setpoints (roll rad, airspeed m/s, altitude m up), with a profile."""

    # -- placing -------------------------------------------------------------------------

    def _initial(self, row: np.ndarray) -> tuple[InitialState, AutopilotTrim]:
        """Start state of one aircraft from its kinematic row, and the autopilot's trim integrators."""
        v, climb, phi = float(row[V_]), float(row[CLIMB_]), float(row[PHI_])
        gamma = math.asin(max(-0.95, min(0.95, climb / v)))
        alpha, theta_int, throttle_int = self.trim.at(v, phi)
        return (InitialState((float(row[N_]), float(row[E_]), float(row[D_])), v, float(row[CHI_]), gamma, phi,
                             alpha), AutopilotTrim(theta_int, throttle_int))

    def set_state(self, mask: np.ndarray, x_new: np.ndarray, wind_ned: np.ndarray) -> None:
        """Place the worlds in ``mask``: x_new (7, 2, M) kinematic layout, wind (3, M) m/s NED."""
        if self._leaders_flown:
            raise RuntimeError("JSBSimWorld.set_state: called between fly_leaders_ahead and step")
        rows = np.nonzero(np.asarray(mask, dtype=bool))[0]
        for j, i in enumerate(rows):
            twin = self.twins[i]
            wind = tuple(float(w) for w in wind_ned[:, j])
            leader, trim_l = self._initial(x_new[:, LEADER, j])
            follower, trim_f = self._initial(x_new[:, FOLLOWER, j])
            states = twin.reset(leader, follower, wind, leader_trim=trim_l, follower_trim=trim_f)
            self.wind_ned[:, i] = wind
            self.t_s[i] = 0.0
            self.failed[i] = False
            self.end_reason[i] = ""
            self._placed[i] = True
            self._record(i, states.leader, states.follower)
            self.altitude_cmd_m[i] = -self.x[D_, FOLLOWER, i]
            # the shaping reference starts where the follower flies
            self.shaped.roll_rad[i] = self.x[PHI_, FOLLOWER, i]
            self.shaped.airspeed_mps[i] = self.x[V_, FOLLOWER, i]
            self.shaped.altitude_m[i] = -self.x[D_, FOLLOWER, i]
        self.follower_roll_delay.fill(rows, self.x[PHI_, FOLLOWER, rows])

    # -- stepping ------------------------------------------------------------------------

    def fly_leaders_ahead(self) -> None:
        """Fly every leader through the coming control period now: its programme does not depend
        on the follower's setpoints, so a caller waiting for them (fc_sim in lockstep) can do this
        while it waits; the next :meth:`step` then flies only the followers, with the same bits."""
        if self.program is None:
            raise RuntimeError("JSBSimWorld.fly_leaders_ahead: set .program (a ProgramTable) first")
        if not self._placed.all():
            raise RuntimeError("JSBSimWorld.fly_leaders_ahead: place every world with set_state() first")
        if self._leaders_flown:
            raise RuntimeError("JSBSimWorld.fly_leaders_ahead: the leaders are flown ahead already (step first)")
        leader = self.program.commands(self.t_s)
        for i, twin in enumerate(self.twins):
            if not self.failed[i]:
                twin.fly_leader(leader.roll_rad[i], leader.airspeed_mps[i], leader.climb_mps[i])
        self._leaders_flown = True

    def step(self, roll_cmd_rad: np.ndarray, airspeed_cmd_mps: np.ndarray,
             altitude_cmd_m: np.ndarray | None = None) -> None:
        """Advance every world one control period with the follower's setpoints (N,); altitude
        (m up in the shared frame) None = hold the last setpoint."""
        if self.program is None:
            raise RuntimeError("JSBSimWorld.step: set .program (a ProgramTable) first")
        if not self._placed.all():
            raise RuntimeError("JSBSimWorld.step: place every world with set_state() first")
        roll = np.asarray(roll_cmd_rad, dtype=float).reshape(self.n)
        airspeed = np.asarray(airspeed_cmd_mps, dtype=float).reshape(self.n)
        if altitude_cmd_m is not None:
            self.altitude_cmd_m = np.array(altitude_cmd_m, dtype=float).reshape(self.n)
        altitude = self.altitude_cmd_m
        if self._shaper is not None:
            roll = self.follower_roll_delay.push(roll)
            self.shaped = shape(self.shaped, roll, airspeed, altitude, self._shaper)
            roll, airspeed, altitude = self.shaped
        flown, self._leaders_flown = self._leaders_flown, False  # (cleared even if a twin raises)
        leader = None if flown else self.program.commands(self.t_s)  # (flown ahead: read then)
        for i, twin in enumerate(self.twins):
            if self.failed[i]:
                continue
            # The autopilot holds altitude above the ellipsoid; the setpoint is height in the
            # shared (tangent-plane) frame: convert at the follower's current position.
            h_offset = twin.follower.aircraft.measure().altitude_m + self.x[D_, FOLLOWER, i]
            leader_cmd = (0.0, 0.0, None) if leader is None else (leader.roll_rad[i], leader.airspeed_mps[i],
                                                                  leader.climb_mps[i])
            states = twin.step(*leader_cmd, roll[i], airspeed[i], float(altitude[i] + h_offset),
                               leader_flown=flown)
            if twin.ended:
                self.failed[i] = True
                ends = (twin.leader.aircraft.end_reason, twin.follower.aircraft.end_reason)
                self.end_reason[i] = f"leader {ends[0]}" if ends[0] else f"follower {ends[1]}"
            if _finite(states.leader) and _finite(states.follower):
                self._record(i, states.leader, states.follower)
        self.t_s = self.t_s + self.dt_s

    def _record(self, i: int, leader: AircraftState, follower: AircraftState) -> None:
        for k, s in ((LEADER, leader), (FOLLOWER, follower)):
            self.x[:, k, i] = _row(s)
            self._pos[k, i] = s.position_ned_m
            self._vel_air[k, i] = s.air_velocity_ned_mps
            self.theta_rad[k, i] = s.theta_rad
            self.psi_rad[k, i] = s.psi_rad

    # -- reading -------------------------------------------------------------------------

    def _view(self, k: int) -> AircraftView:
        a = self.x[:, k, :]
        v = self._vel_air[k]
        speed = np.linalg.norm(v, axis=-1)
        return AircraftView(
            position_ned=self._pos[k].copy(),
            velocity_air_ned=v.copy(),
            airspeed_mps=a[V_].copy(),
            chi_rad=a[CHI_].copy(),
            gamma_rad=np.arcsin(np.clip(-v[:, 2] / np.maximum(speed, 1e-9), -1.0, 1.0)),
            climb_mps=a[CLIMB_].copy(),
            phi_rad=a[PHI_].copy(),
        )

    @property
    def leader(self) -> AircraftView:
        return self._view(LEADER)

    def aircraft_now(self, k: int, i: int = 0) -> AircraftNow:
        """Aircraft ``k`` (LEADER or FOLLOWER) of world ``i`` as the views give it, for one world
        (copies; what fc_sim reads each step, without building both whole views)."""
        return AircraftNow(self._pos[k, i].copy(), self._vel_air[k, i].copy(), float(self.x[V_, k, i]),
                           float(self.x[PHI_, k, i]), float(self.theta_rad[k, i]), float(self.psi_rad[k, i]))

    @property
    def follower(self) -> AircraftView:
        return self._view(FOLLOWER)
