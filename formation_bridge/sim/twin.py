"""Aircraft flown by their autopilots, and the leader-follower lockstep of two of them.

:class:`PilotedAircraft` is one :class:`~formation_bridge.sim.jsbsim_aircraft.JSBSimAircraft` behind the
inner-loop :mod:`~formation_bridge.sim.autopilot`, which runs at the physics rate (default
120 Hz). :class:`TwinSim` advances a leader and a follower together, one control period per
:meth:`TwinSim.step`, from plain-float setpoints, and returns both truths.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple

from formation_bridge.errors import InputError
from formation_bridge.physics.airframe import Envelope, load_airframe
from formation_bridge.sim import autopilot
from formation_bridge.sim.autopilot import AutopilotState, Gains, Setpoints
from formation_bridge.sim.jsbsim_aircraft import (
    DEFAULT_ORIGIN,
    AircraftState,
    EndLimits,
    InitialState,
    JSBSimAircraft,
    NedOrigin,
    SurfaceCmds,
)


class AutopilotTrim(NamedTuple):
    """Start values of the autopilot's trim integrators (as after a settled flight)."""

    theta_int_rad: float
    """Pitch integrator (absorbs the trim angle of attack and elevator), rad."""
    throttle: float
    """Throttle integrator, [0, 1]."""


def end_limits(envelope: Envelope) -> EndLimits:
    """Episode-end limits from an airframe envelope (stall by airspeed and by alpha)."""
    alpha = getattr(envelope, "alpha_stall_deg", None)
    return EndLimits(alpha_stall_rad=None if alpha is None else math.radians(alpha),
                     stall_mps=envelope.stall_mps * 0.95)


class PilotedAircraft:
    """A JSBSim aircraft with its flight controller (autopilot at every physics step)."""

    def __init__(self, model: str | Path | None = None, *, dt_s: float = 1.0 / 120.0,
                 origin: NedOrigin = DEFAULT_ORIGIN, envelope: Envelope | None = None,
                 gains: Gains | None = None, limits: EndLimits | None = None,
                 autopilot_every: int = 1) -> None:
        if envelope is None or gains is None:
            try:
                frame = load_airframe(model)
                envelope = envelope or frame.envelope
            except InputError:
                if envelope is None:
                    raise
            gains = gains or autopilot.load_gains(model)
        self.envelope = envelope
        self.gains = gains
        self.aircraft = JSBSimAircraft(model, dt_s=dt_s, origin=origin,
                                       limits=end_limits(envelope) if limits is None else limits)
        if autopilot_every < 1:
            raise InputError(f"autopilot_every must be >= 1 (got {autopilot_every})", key="autopilot_every")
        self.autopilot_every = int(autopilot_every)
        """Physics steps per autopilot update (commands held in between)."""
        self.ap_state: AutopilotState | None = None
        self.last_cmds = SurfaceCmds()

    @property
    def dt_s(self) -> float:
        return self.aircraft.dt_s

    @property
    def ended(self) -> bool:
        return self.aircraft.ended

    def reset(self, initial: InitialState, wind_ned_mps: tuple[float, float, float] = (0.0, 0.0, 0.0),
              throttle: float | None = None, trim: AutopilotTrim | None = None) -> AircraftState:
        """New episode; the autopilot's integrators start at the gains' guesses, or at ``trim``
        (``throttle`` alone overrides the throttle integrator)."""
        s = self.aircraft.reset(initial, wind_ned_mps)
        st = autopilot.initial_state(self.aircraft.measure(), self.gains)
        if trim is not None:
            st = st._replace(theta_int=float(trim.theta_int_rad), throttle_int=float(trim.throttle))
        if throttle is not None:
            st = st._replace(throttle_int=throttle)
        self.ap_state = st
        return s

    def fly(self, setpoints: Setpoints, n_steps: int = 1) -> bool:
        """Autopilot + physics for ``n_steps`` physics steps; False once the episode has ended.

        The autopilot runs every ``autopilot_every`` physics steps (a multiple of it is best).
        """
        ac, g, env, k = self.aircraft, self.gains, self.envelope, self.autopilot_every
        dt = ac.dt_s * k
        st = self.ap_state
        if st is None:
            raise RuntimeError("call reset() first")
        cmds = self.last_cmds
        ok = not ac.ended
        done = 0
        while done < n_steps and ok:
            st, cmds = autopilot.update(st, ac.measure(), setpoints, g, env, dt)
            n = min(k, n_steps - done)
            ok = ac.step(cmds, n)
            done += n
        self.ap_state = st
        self.last_cmds = cmds
        return ok

    def state(self) -> AircraftState:
        return self.aircraft.state()


class TwinStates(NamedTuple):
    leader: AircraftState
    follower: AircraftState


class TwinSim:
    """Leader and follower in lockstep, each behind its autopilot, in one shared NED frame.

    ``step(...)`` advances one control period (``round(physics_hz / control_hz)`` physics steps);
    the autopilots run at ``autopilot_hz`` (default 60 Hz, commands held between updates; a
    flight controller's attitude loop runs at 50-400 Hz) on 120 Hz physics.
    """

    def __init__(self, model: str | Path | None = None, *, control_hz: float = 20.0,
                 physics_hz: float = 120.0, autopilot_hz: float = 60.0, origin: NedOrigin = DEFAULT_ORIGIN,
                 follower_model: str | Path | None = None) -> None:
        if not (math.isfinite(control_hz) and 0 < control_hz <= physics_hz):
            raise InputError(f"control_hz must be in (0, physics_hz] (got {control_hz})", key="control_hz")
        dt = 1.0 / physics_hz
        self.steps_per_control = max(1, round(physics_hz / control_hz))
        every = max(1, round(physics_hz / autopilot_hz))
        self.leader = PilotedAircraft(model, dt_s=dt, origin=origin, autopilot_every=every)
        self.follower = PilotedAircraft(follower_model if follower_model is not None else model,
                                        dt_s=dt, origin=origin, autopilot_every=every)
        self.origin = origin

    @property
    def control_dt_s(self) -> float:
        return self.steps_per_control * self.leader.dt_s

    @property
    def ended(self) -> bool:
        return self.leader.ended or self.follower.ended

    def reset(self, leader: InitialState, follower: InitialState,
              wind_ned_mps: tuple[float, float, float] = (0.0, 0.0, 0.0), *,
              leader_trim: AutopilotTrim | None = None, follower_trim: AutopilotTrim | None = None) -> TwinStates:
        """Both aircraft on fresh JSBSim instances in the same uniform wind (m/s, NED)."""
        return TwinStates(self.leader.reset(leader, wind_ned_mps, trim=leader_trim),
                          self.follower.reset(follower, wind_ned_mps, trim=follower_trim))

    def fly_leader(self, roll_rad: float, airspeed_mps: float, climb_mps: float | None,
                   altitude_m: float | None = None) -> None:
        """The leader's half of :meth:`step`: one control period of the leader alone."""
        self.leader.fly(Setpoints(float(roll_rad), float(airspeed_mps), altitude_m,
                                  None if climb_mps is None else float(climb_mps)), self.steps_per_control)

    def step(self, leader_roll_rad: float, leader_airspeed_mps: float, leader_climb_mps: float | None,
             follower_roll_rad: float, follower_airspeed_mps: float, follower_altitude_m: float | None,
             leader_altitude_m: float | None = None, *, leader_flown: bool = False) -> TwinStates:
        """One control period. Leader: roll, airspeed, climb rate (None: hold altitude, or
        ``leader_altitude_m``); follower: roll, airspeed, altitude (None: hold). ``leader_flown``:
        the leader has been flown through this period already (:meth:`fly_leader`); the two
        aircraft are separate JSBSim instances, so the order changes no bit of either."""
        if not leader_flown:
            self.fly_leader(leader_roll_rad, leader_airspeed_mps, leader_climb_mps, leader_altitude_m)
        self.follower.fly(Setpoints(float(follower_roll_rad), float(follower_airspeed_mps),
                                    None if follower_altitude_m is None else float(follower_altitude_m)),
                          self.steps_per_control)
        return TwinStates(self.leader.state(), self.follower.state())
