"""The companion-computer loop: MAVLink in, relative estimate, policy, setpoints out.

Three inputs (by default all one pymavlink connection): the link to the follower's autopilot,
the relative sensor (LANDING_TARGET, BODY_FRD) and the datalink with the leader's broadcast
(its HEARTBEAT / ATTITUDE / VFR_HUD / NAV_CONTROLLER_OUTPUT, and its intent as
NAMED_VALUE_FLOATs, under its own sysid). A measurement goes:

    LANDING_TARGET --codec--> BodyFix --RelativeEstimator--> EstimatedRelative
        --observations.observe_one(policy features)--> Policy.act (numpy) --scale, clamp-->
        SET_ATTITUDE_TARGET (mask 198, roll) + GUIDED_CHANGE_SPEED (on change)
        + GUIDED_CHANGE_ALTITUDE (on change)

:class:`BridgeCore` is the decision logic: ``on_message(link, msg)`` returns the messages to
send. It reads no clock and no socket: its time is the autopilot's (ATTITUDE time_boot_ms),
so the decisions are a function of the received message stream and a replay of the tlog is
exact. Leader and sensor messages are held until the next own ATTITUDE, then used with the
attitude of their time; a control tick runs on the own ATTITUDE that reaches the next tick
time. Commands go out only in GUIDED, armed, with a fresh autopilot heartbeat, a leader
broadcast and a fix younger than the timeouts, and an estimate whose 1-sigma is inside the
limits; a heartbeat reporting another mode stops commanding at once. Commands are clamped to
the airframe envelope; NaN, inf and values beyond float32 are never sent (the tick is skipped
and counted). The autopilot clock only goes forward: a reordered or duplicated ATTITUDE is
dropped, and a jump of more than :data:`CLOCK_JUMP_S` is followed only once the next ATTITUDE
confirms it (a reboot restarts the estimate; a stray packet changes nothing). A requested
stream that does not flow is asked for again. A speed or altitude change answered FAILED
(ArduPlane's answer outside GUIDED) holds further ones back until the next autopilot heartbeat
settles the mode (:meth:`BridgeCore._on_ack`). Fixes come only from the follower's own system.
A learned controller flies only outside the separation guard: when the estimated range falls
below 1.5 x the guidance law's keep-out radius, the law (with its collision cone,
:mod:`formation_bridge.control.guidance`) flies instead until the range is back above 1.75 x (a
simplex-style safety supervisor; events and ``guard_ticks`` say when).

:func:`run_bridge` is the I/O shell: pymavlink connections (checked connection strings, one
connection per distinct string, a message's input told by :func:`link_role` when a link
carries several) with explicit target system and optional MAVLink 2 signing
(:mod:`formation_bridge.companion.signing`); every packet received (message hooks) and sent (send
callback) into ``mavlink.tlog`` (8-byte big-endian µs wall time + raw packet, unbuffered; UDP
parsed one datagram at a time, so a cut-off frame costs only its own datagram), a
row per tick into ``telemetry.csv`` (flushed before the bridge waits for input, and at the
latest one pass after its tick), so both survive a SIGKILL (the CSV less at most the last row). In the
simulator's lockstep it answers the FC's TIMESYNC requests after the tick's setpoints
(docs/mavlink.md). :func:`make_bridge` builds the core that ``sim`` and ``fly`` both run.
"""

from __future__ import annotations

import csv
import math
import os
import signal
import struct
import time
from collections import Counter, deque
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from formation_bridge.companion import codec as mc
from formation_bridge.companion.autopilot_limits import (
    GRAVITY_MPS2,
    LIMIT_PARAMS,
    OPTIONAL_LIMITS,
    REQUESTED_PARAMS,
    FlightLimits,
    airframe_limits,
    flight_limits,
    reported_value,
    speed_refusal,
    tecs_height_for_speed_m,
)
from formation_bridge.control.estimator import EstimatorParams, RelativeEstimator
from formation_bridge.control.guidance import LEADER_TARGET_STEP_MPS, GuidanceGains, guidance_action_scalar
from formation_bridge.control.observations import ObsInputs, formation_altitude_setpoint, observe_one
from formation_bridge.errors import InputError
from formation_bridge.physics.airframe import Airframe, Envelope, Response
from formation_bridge.physics.relative import MIN_AIRSPEED_MPS, turn_rate_about_velocity
from formation_bridge.sensors import SensorProfile

AUTOPILOT, SENSOR, LEADER = "autopilot", "sensor", "leader"

STREAM_CHECK_HEARTBEATS = 3
"""Autopilot heartbeats between two checks that the requested streams flow (:meth:`BridgeCore._check_streams`)."""
WATCHED_STREAMS = (mc.MSG_ID_ATTITUDE, mc.MSG_ID_VFR_HUD)
"""The streams the core reads (ATTITUDE is its clock): re-requested when they do not flow."""
MAX_LEADER_AIRSPEED_ERROR_MPS = 30.0
"""A leader's broadcast airspeed error beyond this (m/s) is not used: no airframe of this size
has such a range, so it is a corrupt field or a wrong unit."""
TECS_AIRSPEED_LEAD = 1.0
"""The law's airspeed lead against an autopilot with TECS (:meth:`BaselineController.fly_within`):
against SITL's ``plane`` the default 3 kept command, airspeed and height swinging with a 2.8 s period."""
TURN_GAIN_TAU_S = 20.0
"""Time constant (autopilot time) of the turn-gain estimate (:meth:`BridgeCore._learn_turn_gain`)."""
TURN_GAIN_MIN_ROLL_RAD = math.radians(8.0)
"""Turns shallower than this teach the turn gain nothing (the coordinated rate is near zero)."""
TURN_GAIN_RANGE = (0.5, 1.25)
TURN_GAIN_DEADBAND = 0.1
"""The gain is flown once it is this far from 1 (and until it is back within half of it): an
airframe that turns coordinated (our FC's JSBSim aircraft) keeps exactly the controller's roll."""
CLOCK_SILENCE_MESSAGES = 40
"""Autopilot messages in a row with no ATTITUDE moving the clock after which the core asks for its
streams and the HEARTBEAT again (:meth:`BridgeCore._watch_clock`). At the rates the bridge asks for,
two or three other messages arrive between two ATTITUDEs; at ArduPilot's default stream rates, before
the bridge's requests, about twenty."""
CLOCK_JUMP_S = 1.0
"""An autopilot ATTITUDE further than this from the last one jumps the bridge's clock only if the
next ATTITUDE confirms the new time (a reboot or an outage, not a stray packet)."""

GUIDED_CHANGE_COMMANDS = (mc.mavlink.MAV_CMD_GUIDED_CHANGE_SPEED, mc.mavlink.MAV_CMD_GUIDED_CHANGE_ALTITUDE)
"""The GUIDED-only commands the bridge sends: ArduPlane answers them FAILED outside GUIDED."""

RATE_GAP_S = 0.5
"""Two setpoints further apart than this (autopilot time) are two spells of commanding: the gap
between them does not count in the achieved control rate."""

GUARD_ENGAGE, GUARD_RELEASE = 1.5, 1.75
"""The separation guard's thresholds, in units of the guidance law's keep-out radius (hysteresis)."""

DEFAULT_STREAMS_S = {mc.MSG_ID_ATTITUDE: 0.05, mc.MSG_ID_VFR_HUD: 0.05, mc.MSG_ID_NAV_CONTROLLER_OUTPUT: 0.1,
                     mc.MSG_ID_SYS_STATUS: 1.0}


# -- controllers: a policy or the classical baseline, behind one interface ----------------------------


class Command(NamedTuple):
    airspeed_mps: float
    roll_rad: float
    altitude_offset_m: float | None
    """Policy's altitude action (m relative to own altitude), or None (2-D policy)."""


class LeaderIntent(NamedTuple):
    """The leader's last complete intent broadcast (codec ``INTENT_NAMES``), SI units."""

    t_next_s: float
    """From the broadcast to the start of its next segment, s."""
    roll_rad: float
    airspeed_mps: float
    climb_mps: float
    received_s: float
    """When the bridge had all of it (autopilot clock): its age is counted from here."""


class Setpoint(NamedTuple):
    """What goes on the wire in one tick (clamped, finite)."""

    airspeed_mps: float
    roll_rad: float
    altitude_amsl_m: float | None
    """GUIDED_CHANGE_ALTITUDE target (m AMSL), or None: leave the altitude to the FC."""


class Controller:
    """``features`` for observe(); ``act(obs, inputs) -> a in [-1, 1]``; ``command(a) -> Command``.

    ``inputs`` (:class:`ObsInputs`) are what ``obs`` was computed from: a residual policy's base
    law reads them. (The bridge hands the :class:`BaselineController` its inputs as floats
    rather than one-element arrays.)"""

    features: tuple[str, ...]
    action_size: int
    altitude_mode: str = "formation"
    name: str = ""

    def act(self, obs: np.ndarray, inputs: ObsInputs) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def command(self, action: np.ndarray) -> Command:  # pragma: no cover - interface
        raise NotImplementedError

    def normalise(self, cmd: Command) -> np.ndarray:
        """``command`` inverted: a physical command -> this controller's action in [-1, 1]."""
        raise NotImplementedError  # pragma: no cover - interface

    def fly_within(self, limits: FlightLimits, size_lead: bool = False) -> str | None:
        """Adapt to the autopilot's limits once they are read; what changed, for the event log."""
        return None


def tecs_lead(gains: GuidanceGains, limits: FlightLimits) -> GuidanceGains | None:
    """The law's gains with the airspeed lead :data:`TECS_AIRSPEED_LEAD`, for an autopilot with TECS
    (it reports ``TECS_SPDWEIGHT``): TECS shapes its own speed demand (rate-limited, ~0.5-0.7 m/s^2
    on SITL's ``plane``), so overdriving it only swings the command and the height; the default
    lead is sized for a flight controller whose airspeed lags its command. None: no change."""
    if limits.tecs_speed_weight is None or gains.airspeed_lead == TECS_AIRSPEED_LEAD:
        return None
    return replace(gains, airspeed_lead=TECS_AIRSPEED_LEAD)


class PolicyController(Controller):
    def __init__(self, policy) -> None:
        self.policy = policy
        self.features = tuple(policy.features)
        self.action_size = policy.action_size
        self.altitude_mode = str(policy.manifest.get("env", {}).get("altitude_mode", "formation"))
        self.name = policy.source
        names, low, high = policy.action_names, policy.action_low.tolist(), policy.action_high.tolist()
        self._scales = [(names.index(n), low[names.index(n)], high[names.index(n)]) if n in names else None
                        for n in Command._fields]
        """(action index, low, high) of each :class:`Command` field (None: not an output of the policy)."""

    def act(self, obs: np.ndarray, inputs: ObsInputs) -> np.ndarray:
        """The policy's applied action; ``inputs`` of one world as floats (the bridge's tick: the
        residual's base law in scalar math)."""
        return self.policy.applied_action_one(obs, inputs)

    def fly_within(self, limits: FlightLimits, size_lead: bool = False) -> str | None:
        """A residual policy's base law gets the lead sized for a TECS autopilot (:func:`tecs_lead`);
        its network's correction stays as trained."""
        gains = tecs_lead(self.policy.base_gains, limits) if size_lead and self.policy.base != "none" else None
        if gains is None:
            return None
        self.policy.base_gains = gains
        return f"base law's airspeed lead {TECS_AIRSPEED_LEAD:g} (TECS shapes its own speed demand)"

    def command(self, action: np.ndarray) -> Command:
        """:meth:`Policy.scale` of the action in floats (the same roundings), one value per command."""
        a = action.tolist()
        return Command(*(None if s is None else s[1] + 0.5 * (min(max(a[s[0]], -1.0), 1.0) + 1.0) * (s[2] - s[1])
                         for s in self._scales))

    def normalise(self, cmd: Command) -> np.ndarray:
        p = self.policy
        values = {"airspeed_mps": cmd.airspeed_mps, "roll_rad": cmd.roll_rad,
                  "altitude_offset_m": cmd.altitude_offset_m or 0.0}
        phys = np.array([values[name] for name in p.action_names], dtype=float)
        return np.clip(2.0 * (phys - p.action_low) / (p.action_high - p.action_low) - 1.0, -1.0, 1.0)


class BaselineController(Controller):
    """The classical virtual-point law of :mod:`formation_bridge.control.baseline` on the estimate."""

    def __init__(self, envelope: Envelope, r_d: float, eta_l_d: float, xi_f_d: float, roll_deg: float = 45.0,
                 gains: GuidanceGains | None = None) -> None:
        from formation_bridge.control.baseline import Baseline

        self.features = ()  # the law reads the ObsInputs directly (act)
        self.action_size = 2
        self.airspeed_range = (envelope.airspeed_min_mps, envelope.airspeed_max_mps)
        self.roll_max_rad = math.radians(roll_deg)
        self.law = Baseline(self.airspeed_range, self.roll_max_rad, r_d, eta_l_d, xi_f_d, gains)
        self.name = "baseline"

    def fly_within(self, limits: FlightLimits, size_lead: bool = False) -> str | None:
        """Scale the law's airspeed command to the autopilot's and the airframe's common range (the
        law then never asks for a speed outside it; its bank stays its own, inside the limit); with
        ``size_lead``, the lead sized for a TECS autopilot (:func:`tecs_lead`)."""
        self.airspeed_range = (limits.airspeed_min_mps.value, limits.airspeed_max_mps.value)
        self.law.airspeed_range = self.airspeed_range
        self.roll_max_rad = min(self.roll_max_rad, limits.roll_limit_rad)
        self.law.roll_max_rad = self.roll_max_rad
        gains = tecs_lead(self.law.gains, limits) if size_lead else None
        if gains is None:
            return None
        self.law.gains = gains
        return f"airspeed lead {TECS_AIRSPEED_LEAD:g} (TECS shapes its own speed demand)"

    def act(self, obs: np.ndarray, inputs: ObsInputs) -> np.ndarray:
        """The law in scalar math on the inputs of one world, as floats (obs is empty: features ==
        ()), ~10x the array version's speed."""
        law = self.law
        return np.array(guidance_action_scalar(*inputs[:7], law.r_d, law.eta_l_d, law.xi_f_d, law.gains,
                                               self.airspeed_range, self.roll_max_rad, inputs.airspeed_error_l,
                                               inputs.airspeed_target_age_l, inputs.turn_rate_l, inputs.bias_along,
                                               inputs.bias_cross))

    def command(self, action: np.ndarray) -> Command:
        a_airspeed, a_roll = float(action[0]), float(action[1])
        # np.clip's result, in floats (NaN stays NaN, as with np.clip)
        return self.command_scalar(min(max(a_airspeed, -1.0), 1.0), min(max(a_roll, -1.0), 1.0))

    def command_scalar(self, a_airspeed: float, a_roll: float) -> Command:
        """:meth:`command` on two floats in [-1, 1]."""
        lo, hi = self.airspeed_range
        return Command(lo + 0.5 * (a_airspeed + 1.0) * (hi - lo), a_roll * self.roll_max_rad, None)


MPC_CONTROLLER = "mpc"
"""The name under which ``--controller mpc`` is passed to the bridge and recorded (as "baseline" is)."""


class MPCController(Controller):
    """The model-predictive controller of :mod:`formation_bridge.control.mpc` on the estimate and, when the
    leader broadcasts it, its intent (the ``intent_*`` inputs; older than the MPC's bound: absent). Its
    follower model is the airframe's response; a failed or late solve flies the guidance law
    (``stats["mpc_fallbacks"]`` of the core)."""

    def __init__(self, envelope: Envelope, response: Response, r_d: float, eta_l_d: float, xi_f_d: float,
                 control_hz: float, gains: GuidanceGains | None = None, roll_deg: float = 45.0) -> None:
        from formation_bridge.control.mpc import MPC, MPCConfig, follower_model

        self.features = ()
        self.action_size = 2
        self.name = MPC_CONTROLLER
        self.airspeed_range = (envelope.airspeed_min_mps, envelope.airspeed_max_mps)
        self.roll_max_rad = math.radians(roll_deg)
        config = MPCConfig(gains=gains or GuidanceGains())
        airframe = Airframe(name="follower", envelope=envelope, response=response)
        self.mpc = MPC(airframe, follower_model(airframe, config.model_dt_s), self.airspeed_range, self.roll_max_rad,
                       1.0 / control_hz, config)
        self.set_point = (r_d, eta_l_d, xi_f_d)

    def fly_within(self, limits: FlightLimits, size_lead: bool = False) -> str | None:
        """As the law: commands inside the autopilot's and the airframe's common airspeed range and bank
        (the MPC models the autopilot's response itself: no lead to size)."""
        self.airspeed_range = (limits.airspeed_min_mps.value, limits.airspeed_max_mps.value)
        self.roll_max_rad = min(self.roll_max_rad, limits.roll_limit_rad)
        self.mpc.airspeed_range, self.mpc.roll_max_rad = self.airspeed_range, self.roll_max_rad
        return None

    def act(self, obs: np.ndarray, inputs: ObsInputs) -> np.ndarray:
        """The MPC on one world's inputs (floats -> one-element arrays)."""
        arrays = ObsInputs(*(np.asarray(v, dtype=float) if name == "prev_action" else
                             np.asarray(v, dtype=float).reshape(-1) for name, v in zip(ObsInputs._fields, inputs,
                                                                                        strict=True)))
        return self.mpc.act(arrays)[0]

    def command(self, action: np.ndarray) -> Command:
        lo, hi = self.airspeed_range
        a_airspeed, a_roll = min(max(float(action[0]), -1.0), 1.0), min(max(float(action[1]), -1.0), 1.0)
        return Command(lo + 0.5 * (a_airspeed + 1.0) * (hi - lo), a_roll * self.roll_max_rad, None)

    def normalise(self, cmd: Command) -> np.ndarray:
        lo, hi = self.airspeed_range
        return np.clip([2.0 * (cmd.airspeed_mps - lo) / (hi - lo) - 1.0, cmd.roll_rad / self.roll_max_rad], -1.0, 1.0)


_NO_OBSERVATION = np.zeros((1, 0))
"""The observation of a controller without features (the baseline reads its inputs directly)."""


# -- configuration --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BridgeConfig:
    envelope: Envelope
    sensor: SensorProfile
    r_d_m: float = 30.0
    eta_l_d_rad: float = math.radians(225.0)
    xi_f_d_rad: float = 0.0
    target_sysid: int = mc.FOLLOWER_SYSID
    leader_sysid: int = mc.LEADER_SYSID
    sysid: int = mc.FOLLOWER_SYSID
    compid: int = mc.ONBOARD_COMPUTER_COMPONENT
    control_hz: float = 20.0
    altitude_gain_per_s: float = 0.405
    """The autopilot's altitude-hold gain (airframe.yaml response:), for the leader-climb feedforward."""
    response: Response = field(default_factory=Response)
    """The follower autopilot's response (airframe.yaml ``response:``): the MPC's follower model."""
    streams_s: dict[int, float] = field(default_factory=lambda: dict(DEFAULT_STREAMS_S))
    heartbeat_timeout_s: float = 3.0
    """No autopilot HEARTBEAT for this long (autopilot time) -> stop commanding."""
    leader_timeout_s: float = 2.0
    """No leader broadcast, or no fused fix, for this long -> leader lost: stop commanding."""
    sigma_r_max_m: float = 25.0
    sigma_eta_max_rad: float = math.radians(25.0)
    airspeed_deadband_mps: float = 0.2
    """A new airspeed is sent only when it differs by this (each is a COMMAND_INT + ACK on the link)."""
    altitude_deadband_m: float = 0.5
    command_retry_s: float = 1.0
    """Re-send a speed/altitude change not acknowledged (ACCEPTED) within this."""
    sensor_clock_tolerance_s: float = 5.0
    """A fix stamped further than this from the autopilot clock is taken as sampled on arrival."""
    answer_timesync: bool = True
    until_s: float | None = None
    """Stop after this autopilot time (sim runs)."""
    separation_guard: bool = True
    """A learned controller hands over to the guidance law close to the leader (module doc)."""
    law_gains: GuidanceGains = field(default_factory=GuidanceGains)
    """The guidance law's gains: the baseline controller's, and the separation guard's (recorded in
    bridge.json, so that ``replay`` rebuilds the law that flew)."""
    law_gains_given: bool = False
    """The user chose ``law_gains`` (``--law-gains``): the bridge flies them as given. Otherwise the
    baseline's airspeed lead is sized for the autopilot once its parameters are read
    (:meth:`BaselineController.fly_within`)."""
    params_timeout_s: float = 5.0
    """How long (autopilot time from the first request) the bridge waits for the PARAM_VALUEs of the
    autopilot's limits (:mod:`formation_bridge.companion.autopilot_limits`) before it flies on our airframe's
    for the ones not answered. No command goes out before."""
    tecs_height_max_m: float = 10.0
    """Bound on the altitude demand added for TECS's height-for-speed trade (:meth:`BridgeCore._decide`)."""
    tecs_airspeed_tau_s: float = 0.5
    """Time constant (autopilot time) of the low-pass on the airspeed command to an autopilot with
    TECS (:meth:`BridgeCore._tecs_airspeed_mps`); 0: none."""
    tecs_height_tau_s: float = 10.0
    """Time constant (autopilot time) of the low-pass through which that trade is added
    (:meth:`BridgeCore._tecs_height_m`): twice TECS's default ``TECS_TIME_CONST``."""
    rate_warning_fraction: float = 0.95
    """An achieved control rate below this fraction of ``control_hz`` is a warning."""


# -- the decision logic -----------------------------------------------------------------------------------


TELEMETRY_COLUMNS = (
    "t_s", "mode", "armed", "commanding", "reason", "est_r_m", "est_eta_l_deg", "est_eta_f_deg", "est_xi_f_deg",
    "sigma_r_m", "sigma_eta_l_deg", "est_bias_along_mps", "est_bias_cross_mps",
    "fix_t_s", "fix_range_m", "fix_azimuth_deg", "fix_elevation_deg",
    "airspeed_f_mps", "airspeed_l_mps", "roll_f_deg", "roll_l_deg", "heading_l_deg", "airspeed_error_l_mps",
    "altitude_f_m",
    "cmd_roll_deg", "cmd_airspeed_mps", "cmd_altitude_m", "step_us")


CONFIG_FORMAT = "formation_bridge.companion.bridge/2"
"""The format of :meth:`BridgeCore.config_record` (``bridge.json`` "config"): ``replay`` refuses
another, since it could not rebuild the bridge that flew."""


class BridgeCore:
    """Received messages in, messages to send out; no clock, no sockets (see module docstring)."""

    def __init__(self, cfg: BridgeConfig, controller: Controller) -> None:
        self.cfg = cfg
        self.controller = controller
        self.estimator = RelativeEstimator(EstimatorParams.from_profile(cfg.sensor))
        self._estimator_past = [0, 0, 0, 0]
        """Estimator counts of the estimators replaced after an autopilot clock jump back."""
        self.period_s = 1.0 / cfg.control_hz
        self.t_s: float | None = None
        """Autopilot time (s) of the last own ATTITUDE: the bridge's clock."""
        self.next_tick_s = 0.0
        self.mode: int | None = None
        self.armed = False
        self.last_heartbeat_s: float | None = None
        self.last_leader_s: float | None = None
        self.last_fix_s: float | None = None
        self.streams_requested: dict[int, float | None] = {}
        """Message id -> autopilot time of the request (None: acknowledged)."""
        self._held: list[tuple[str, Any]] = []
        self.own: dict[str, float] = {}
        self.leader: dict[str, float] = {}
        self._airspeed_error_l: float | None = None
        """The leader's airspeed error given to the controller this tick (telemetry.csv; None: no decision)."""
        self._leader_flies_target_s: float | None = None
        """When the leader autopilot's last heartbeat named ArduPilot, armed, in a mode whose throttle
        flies its airspeed target (:data:`~formation_bridge.companion.codec.AIRSPEED_TARGET_MODES`);
        None: its last one did not. Its NAV_CONTROLLER_OUTPUT airspeed error is fed forward only while
        that heartbeat is fresh (``heartbeat_timeout_s``)."""
        self.leader_intent: LeaderIntent | None = None
        """The leader's last complete intent broadcast (None: none yet)."""
        self._intent_parts: dict = {}
        """The parts of the intent broadcast being received (its time_boot_ms under "stamp")."""
        self.fix: mc.BodyFix | None = None
        self.prev_action = np.zeros(controller.action_size)
        self.commanding = False
        self.reason = "starting"
        self.sent_airspeed: float | None = None
        self.sent_airspeed_s = 0.0
        self.airspeed_acked = False
        self.sent_altitude: float | None = None
        self.sent_altitude_s = 0.0
        self.altitude_acked = False
        self.change_hold: set[int] = set()
        """The GUIDED_CHANGE_* commands answered FAILED: no more of each until the next autopilot heartbeat."""
        self.last_command: Setpoint | None = None
        self.cmd_altitude_m: float | None = None
        self.events: list[tuple[float, str]] = []
        self.rows: list[list] = []
        """Telemetry rows not yet taken by the shell."""
        self.step_us: list[float] = []
        self.stats = {"ticks": 0, "commands": 0, "nonfinite_skipped": 0, "denied": 0, "fixes": 0, "fixes_fused": 0,
                      "timesync_answered": 0, "ignored": 0, "stale_attitude": 0, "clock_jumps_held": 0,
                      "controller_errors": 0, "failed_holds": 0, "acks_for_others": 0, "intents": 0,
                      "intent_refused": 0}
        self._clock_jump_s: float | None = None
        """Time of an ATTITUDE that jumped the clock, held until the next one confirms or refutes it."""
        self._streams_seen: Counter = Counter()
        """Autopilot messages per id since the last stream check (:meth:`_check_streams`)."""
        self._heartbeats_seen = -1
        self.done = False
        self._guard: BaselineController | None = None
        """The law that flies inside the separation guard (None: the controller is the law, or no guard)."""
        self.guarding = False
        if cfg.separation_guard and not isinstance(controller, BaselineController):
            self._guard = BaselineController(cfg.envelope, cfg.r_d_m, cfg.eta_l_d_rad, cfg.xi_f_d_rad,
                                             gains=cfg.law_gains)
            g = self._guard.law.gains
            radius = min(g.separation_m, g.separation_fraction * cfg.r_d_m)
            self._guard_in_m, self._guard_out_m = GUARD_ENGAGE * radius, GUARD_RELEASE * radius
        self.stats["guard_ticks"] = 0
        self.params: dict[str, float] = {}
        """The autopilot's answers to the limits' PARAM_REQUEST_READs (name -> value)."""
        self._params_asked_s: float | None = None
        """Autopilot time of the first tick after the first request (None: not asked yet)."""
        self._params_requested = False
        self.limits: FlightLimits = airframe_limits(cfg.envelope)
        self.limits_settled = False
        """All limits answered, or ``params_timeout_s`` passed: commanding may start."""
        self._reread_limits = False
        """A refusal named the value: ask for every limit again at the next heartbeat."""
        self._rate_span_s = 0.0
        self._rate_intervals = 0
        self._last_setpoint_s: float | None = None
        self.turn_gain = 1.0
        """Turn rate flown per turn rate of a coordinated turn at the same bank (:meth:`_learn_turn_gain`):
        the roll sent is ``atan(tan(roll) / turn_gain)``."""
        self._turn_fit = [0.0, 0.0, 0.0]
        """Low-passed sign(roll) x yaw rate, sign(roll) x g tan(roll) / V, and the weight of the data in them."""
        self._turn_t: float | None = None
        self.stats["turn_gain_samples"] = 0
        self._tecs_height: tuple[float, float] | None = None
        """(autopilot time, m): the low-passed height-for-speed trade of the last tick that added it."""
        self._tecs_airspeed: tuple[float, float] | None = None
        """(autopilot time, value) of the low-passed airspeed command to a TECS autopilot."""
        self._without_clock = 0
        """Autopilot messages since the last ATTITUDE that moved the clock (:meth:`_watch_clock`)."""
        self._heartbeat_asked_s: float | None = None
        """Autopilot time of the last request for the HEARTBEAT stream (:meth:`_watch_heartbeat`)."""
        self.stats["streams_rerequested"] = 0

    # -- messages -------------------------------------------------------------------------------

    def on_message(self, link: str, msg) -> list:
        kind = msg.get_type()
        src = msg.get_srcSystem()
        if kind == "BAD_DATA":
            return []
        if src == self.cfg.leader_sysid:
            if link == LEADER or kind in ("HEARTBEAT", "ATTITUDE", "VFR_HUD", "NAV_CONTROLLER_OUTPUT",
                                          "NAMED_VALUE_FLOAT"):
                self._held.append(("leader", msg))
            return []
        if kind == "LANDING_TARGET" and link == SENSOR:
            if src != self.cfg.target_sysid:  # the sensor is a component of the follower, not another vehicle
                self.stats["ignored"] += 1
                return []
            self._held.append(("fix", msg))
            return []
        if src != self.cfg.target_sysid or link != AUTOPILOT or msg.get_srcComponent() != mc.AUTOPILOT_COMPONENT:
            self.stats["ignored"] += 1
            return []
        self._streams_seen[msg.get_msgId()] += 1
        if kind == "ATTITUDE":
            t_before = self.t_s
            out = self._on_attitude(msg)
            return out if self.t_s != t_before else self._watch_clock() + out  # (held or stale: not the clock)
        return self._watch_clock() + self._on_autopilot(kind, msg)

    def _on_autopilot(self, kind: str, msg) -> list:
        """An autopilot message other than its ATTITUDE."""
        if kind == "HEARTBEAT":
            return self._on_heartbeat(msg)
        if kind == "VFR_HUD":
            hud = mc.decode_vfr_hud(msg)
            self.own.update(airspeed=hud.airspeed_mps, climb=hud.climb_mps, altitude=hud.altitude_amsl_m)
            if self.t_s is not None:
                self.estimator.on_vfr_hud(self.t_s, hud.airspeed_mps, hud.climb_mps)
            return []
        if kind == "COMMAND_ACK":
            self._on_ack(msg)
            return []
        if kind == "PARAM_VALUE":
            self._on_param(msg)
            return []
        if kind == "TIMESYNC" and msg.tc1 == 0 and self.cfg.answer_timesync:
            self.stats["timesync_answered"] += 1
            now_ns = int(round((self.t_s or 0.0) * 1e9)) + 1
            return [(AUTOPILOT, mc.timesync(now_ns, msg.ts1))]
        return []

    def _event(self, text: str) -> None:
        self.events.append((self.t_s if self.t_s is not None else 0.0, text))

    def _stop(self, reason: str) -> None:
        if self.commanding:
            self._event(f"stop commanding: {reason}")
        self.commanding = False
        self.reason = reason

    def _on_heartbeat(self, msg) -> list:
        hb = mc.decode_heartbeat(msg)
        if not hb.is_autopilot:
            return []
        self.last_heartbeat_s = self.t_s if self.t_s is not None else 0.0
        if self.change_hold:  # the heartbeat settles the mode: GUIDED resumes the changes, any other stops below
            self.change_hold.clear()
            if hb.custom_mode == mc.MODE_GUIDED:
                # The FAILED said the mode may have changed, and a GUIDED -> other -> GUIDED switch between
                # two heartbeats would not show here: ArduPlane then reset both targets (AIRSPEED_CRUISE, the
                # entry altitude), so both are sent again, as on a new GUIDED entry.
                self.sent_airspeed = self.sent_altitude = None
        if hb.custom_mode != self.mode:
            self._event(f"mode {mc.MODE_NAMES.get(hb.custom_mode, hb.custom_mode)}")
        self.mode, self.armed = hb.custom_mode, hb.armed
        if self.mode != mc.MODE_GUIDED:
            self._stop(f"mode {mc.MODE_NAMES.get(self.mode, self.mode)}")  # at once, not at the next tick
        elif not self.armed:
            self._stop("disarmed")
        now = self.last_heartbeat_s
        out = self._ask_limits()
        self._check_streams()
        for msg_id, interval in self.cfg.streams_s.items():
            sent = self.streams_requested.get(msg_id, -math.inf)
            if sent is not None and now - sent >= self.cfg.command_retry_s:
                self.streams_requested[msg_id] = now
                out.append((AUTOPILOT, mc.set_message_interval(self.cfg.target_sysid, msg_id, interval)))
        out.append((AUTOPILOT, mc.heartbeat_companion()))
        return out

    def _watch_clock(self) -> list:
        """Counts the autopilot's messages since its last ATTITUDE that moved the clock. After
        ``CLOCK_SILENCE_MESSAGES`` of them its ATTITUDE stream has stopped while its link still
        carries others: asks again for every stream the core reads and for the HEARTBEAT (its default
        rate). The stream check of :meth:`_check_streams` cannot do it then: it runs on heartbeats and
        is timed on the ATTITUDE clock, and a SET_MESSAGE_INTERVAL from someone else (a ground
        station's, or a spoof of the bridge's own ids on an unsigned link) may have stopped both. Counted
        in messages, not in wall time, so that ``replay`` makes the same requests from the tlog."""
        self._without_clock += 1
        if self._without_clock < CLOCK_SILENCE_MESSAGES or not self.streams_requested:
            return []  # (nothing asked yet: the first heartbeat asks)
        if self._without_clock == CLOCK_SILENCE_MESSAGES:
            self._event(f"no ATTITUDE in {CLOCK_SILENCE_MESSAGES} autopilot messages: asking for the streams "
                        "and the heartbeat again")
        elif self._without_clock % CLOCK_SILENCE_MESSAGES:
            return []
        self.stats["streams_rerequested"] += 1
        return [(AUTOPILOT, mc.set_message_interval(self.cfg.target_sysid, mc.MSG_ID_HEARTBEAT, 0.0)),
                *((AUTOPILOT, mc.set_message_interval(self.cfg.target_sysid, msg_id, interval))
                  for msg_id, interval in self.cfg.streams_s.items())]

    def _watch_heartbeat(self) -> list:
        """The ATTITUDE clock runs but the autopilot's heartbeat stopped (``heartbeat_timeout_s``): asks
        for the HEARTBEAT stream at its default rate, again every ``command_retry_s`` until one comes
        (a SET_MESSAGE_INTERVAL of someone else's may have stopped it: ArduPilot lets HEARTBEAT be set
        like any stream, ``GCS_MAVLINK::set_ap_message_interval``)."""
        t, c = self.t_s, self.cfg
        if self.last_heartbeat_s is None or t_fresh(self.last_heartbeat_s, t, c.heartbeat_timeout_s):
            return []
        if self._heartbeat_asked_s is not None and self.last_heartbeat_s < self._heartbeat_asked_s <= t and \
                t - self._heartbeat_asked_s < c.command_retry_s:
            return []
        self._heartbeat_asked_s = t
        self.stats["streams_rerequested"] += 1
        self._event("no autopilot heartbeat: asking for the HEARTBEAT stream again")
        return [(AUTOPILOT, mc.set_message_interval(c.target_sysid, mc.MSG_ID_HEARTBEAT, 0.0))]

    def _ask_limits(self) -> list:
        """PARAM_REQUEST_READ of every limit's parameters not answered yet, at each autopilot heartbeat
        until all are (or, after a refusal that named the value, of all of them once again). The wait
        for the answers is timed in :meth:`_limits_gate`."""
        if self._reread_limits:
            self._reread_limits = False
            return [(AUTOPILOT, mc.param_request_read(self.cfg.target_sysid, name)) for name in REQUESTED_PARAMS]
        if self.limits_settled:
            return []
        self._params_requested = True
        unanswered = [limit for limit in LIMIT_PARAMS if reported_value(limit, self.params) is None]
        return [(AUTOPILOT, mc.param_request_read(self.cfg.target_sysid, p.name))
                for limit in unanswered for p in LIMIT_PARAMS[limit]]

    def _limits_gate(self) -> str:
        """'' once the limits are settled; until then the reason not to command. The wait runs from the
        first tick after the first request: ``params_timeout_s`` later the airframe's limits stand in for
        the ones not answered."""
        if self.limits_settled:
            return ""
        t = self.t_s
        if self._params_asked_s is None or t < self._params_asked_s:  # (a clock that went back: a reboot)
            self._params_asked_s = t if self._params_requested else None
        if self._params_asked_s is not None and t - self._params_asked_s >= self.cfg.params_timeout_s:
            self._settle_limits("not all answered")
            return ""
        return "reading the autopilot's limits"

    def _on_param(self, msg) -> None:
        name, value = mc.decode_param_value(msg)
        if name not in REQUESTED_PARAMS or not math.isfinite(value):
            return
        changed = self.params.get(name) != value
        self.params[name] = value
        if self.limits_settled and changed:  # changed on the autopilot (a ground station): fly the new ones
            self._settle_limits(f"{name} = {value:g}")
        elif not self.limits_settled and all(reported_value(limit, self.params) is not None
                                             for limit in LIMIT_PARAMS if limit not in OPTIONAL_LIMITS):
            self._settle_limits("all answered")

    def _settle_limits(self, why: str) -> None:
        self.limits = flight_limits(self.cfg.envelope, self.params)
        self.limits_settled = True
        self._event(f"limits ({why}): {self.limits.describe()}")
        for law in (self.controller, self._guard):  # (the guard's law: a residual's base law, as the policy's)
            changed = law.fly_within(self.limits, size_lead=not self.cfg.law_gains_given) if law is not None else None
            if changed:
                self._event(changed)

    def _check_streams(self) -> None:
        """Every few autopilot heartbeats (1 Hz, ArduPilot's fixed rate: the clock here, since a
        stream that stopped would also stop the ATTITUDE clock), ask again for an acknowledged
        stream the core reads (ATTITUDE, VFR_HUD) arriving at less than half its rate. The ACK of
        SET_MESSAGE_INTERVAL does not say which request it answers, so on a lossy link one request
        lost beside an acknowledged one left ATTITUDE at the autopilot's default few Hz (and the
        bridge ticking at that rate)."""
        self._heartbeats_seen += 1
        if self._heartbeats_seen == 0:  # the first heartbeat opens the first window
            self._streams_seen.clear()
        if self._heartbeats_seen < STREAM_CHECK_HEARTBEATS:
            return
        for msg_id in WATCHED_STREAMS:
            interval = self.cfg.streams_s.get(msg_id)
            seen = self._streams_seen[msg_id]
            if interval and seen < 0.5 * self._heartbeats_seen / interval and self.streams_requested.get(msg_id, 0) \
                    is None:
                self.streams_requested[msg_id] = -math.inf
                self._event(f"stream {msg_id}: {seen} in {self._heartbeats_seen} s, {1 / interval:g} Hz asked: "
                            "asking again")
        self._heartbeats_seen = 0
        self._streams_seen.clear()

    def _on_ack(self, msg) -> None:
        """A refused speed or altitude change, reported with its cause (:meth:`_refusal`). ArduPlane
        answers FAILED outside GUIDED, and (4.7) to an airspeed outside AIRSPEED_MIN..MAX. A refusal
        whose cause is not the value holds the next changes *of that command* back until the next
        autopilot heartbeat settles the mode (1 Hz: without the hold every change of the ~1 s before
        it reported the new mode was sent and refused); per command, because a refusal about the
        value must not hold the altitude too. The roll setpoints go on (ArduPlane drops them silently
        outside GUIDED). In GUIDED both changes are then sent again, in any other mode commanding
        stops (:meth:`_on_heartbeat`)."""
        if (msg.target_system and msg.target_system != self.cfg.sysid) or (
                msg.target_component and msg.target_component != self.cfg.compid):
            # An answer to another sender on a shared link (a ground station's command): not ours to
            # count, and its FAILED must not hold our changes. 0 = unaddressed (MAVLink 1 senders).
            self.stats["acks_for_others"] += 1
            return
        ok = msg.result == mc.RESULT_ACCEPTED
        if not ok:
            self.stats["denied"] += 1
            self._event(f"command {msg.command} {mc.RESULT_NAMES.get(msg.result, msg.result)}: "
                        f"{self._refusal(msg.command, msg.result)}")
        if msg.command == mc.mavlink.MAV_CMD_GUIDED_CHANGE_SPEED:
            self.airspeed_acked = ok
        elif msg.command == mc.mavlink.MAV_CMD_GUIDED_CHANGE_ALTITUDE:
            self.altitude_acked = ok
        elif msg.command == mc.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            # which stream is not in the ACK; the requests go out together, so one ACK settles them all
            for msg_id in self.streams_requested:
                self.streams_requested[msg_id] = None

    def _refusal(self, command: int, result: int) -> str:
        """The cause of a refused command, as far as the bridge can tell, and what it does about it:
        a speed outside the autopilot's reported AIRSPEED_MIN..MAX names them (and they are read
        again: a ground station may have changed them); a FAILED otherwise means the mode (ArduPlane's
        answer outside GUIDED): the hold."""
        if command not in GUIDED_CHANGE_COMMANDS:
            return "not a GUIDED change"
        if command == mc.mavlink.MAV_CMD_GUIDED_CHANGE_SPEED and self.sent_airspeed is not None and (
                cause := speed_refusal(self.sent_airspeed, self.params)):
            self._reread_limits = True
            return f"{cause}; re-reading the autopilot's limits"
        mode = f"mode {mc.MODE_NAMES.get(self.mode, self.mode)}"
        if result != mc.RESULT_FAILED:
            return f"cause unknown ({mode}, value inside the limits flown)"
        if command not in self.change_hold:
            self.change_hold.add(command)
            self.stats["failed_holds"] += 1
        why = "not in GUIDED" if self.mode != mc.MODE_GUIDED else "out of GUIDED since the last heartbeat?"
        return f"{why} ({mode}): held until the next autopilot heartbeat"

    def _on_attitude(self, msg) -> list:
        att = mc.decode_attitude(msg)
        if self.t_s is not None:
            if abs(att.t_s - self.t_s) > CLOCK_JUMP_S:
                # The autopilot clock jumped: a reboot (back) or a link outage (forward) if the next
                # ATTITUDE carries on from the new time; a stray (replayed, corrupt or spoofed
                # packet) if it does not. Until then this one is held back, not used.
                held = self._clock_jump_s
                self._clock_jump_s = att.t_s
                if held is None or not held < att.t_s <= held + CLOCK_JUMP_S:
                    self.stats["clock_jumps_held"] += 1
                    return []
                if att.t_s < self.t_s:
                    self._rebooted()
            elif att.t_s <= self.t_s:
                self.stats["stale_attitude"] += 1  # reordered or duplicated on the link: time only goes forward
                return []
        self._clock_jump_s = None
        self._without_clock = 0
        self.t_s = att.t_s
        self.own.update(roll=att.roll_rad, pitch=att.pitch_rad, yaw=att.yaw_rad)
        self.estimator.on_attitude(att.t_s, att.roll_rad, att.pitch_rad, att.yaw_rad)
        if "airspeed" in self.own:
            self.estimator.on_vfr_hud(att.t_s, self.own["airspeed"], self.own["climb"])
        self._use_held()
        self._learn_turn_gain(att)
        out = self._watch_heartbeat()
        if self.t_s + 1e-9 < self.next_tick_s:
            return out
        self.next_tick_s = self._next_tick(self.t_s)
        out += self._tick()
        if self.cfg.until_s is not None and self.t_s >= self.cfg.until_s - 1e-9:
            self.done = True
        return out

    def _learn_turn_gain(self, att) -> None:
        """The controllers' roll is a coordinated turn's bank: turn rate g tan(roll) / V. An airframe
        that skids or slips turns at another rate for that bank: ArduPlane SITL's ``plane`` holds a
        200 m circle at 25.7 m/s with 23.6 deg of bank (coordinated: 16.4 deg), 0.72 of the rate, and
        a law that counts on 1 needs a standing position error to ask for the difference. The gain is
        the ratio of the yaw rate (Euler rate from ATTITUDE's body rates) to the coordinated rate,
        both low-passed over the turns (``TURN_GAIN_TAU_S``; bank above 8 deg, pitch within 20 deg),
        flown once it is clear of 1 by ``TURN_GAIN_DEADBAND``. Every sample of the turn counts: the
        yaw rate lags the roll, and keeping only the instants of steady bank (the turning points of a
        roll that moves) took the gain 9 % low against SITL (0.67 for the path's 0.74); over the
        20 s the lag averages out."""
        t, last = att.t_s, self._turn_t
        self._turn_t = t
        v = self.own.get("airspeed")
        phi, theta = att.roll_rad, att.pitch_rad
        values = (phi, theta, att.p_rad_s, att.q_rad_s, att.r_rad_s)
        if last is None or not 0.0 < t - last <= 1.0 or v is None or not math.isfinite(v) or v < MIN_AIRSPEED_MPS \
                or not all(math.isfinite(x) for x in values):
            return
        if abs(phi) < TURN_GAIN_MIN_ROLL_RAD or abs(theta) > math.radians(20.0):
            return
        sign = 1.0 if phi > 0 else -1.0
        yaw_rate = (att.q_rad_s * math.sin(phi) + att.r_rad_s * math.cos(phi)) / math.cos(theta)
        coordinated = GRAVITY_MPS2 * math.tan(phi) / v
        a = 1.0 - math.exp(-(t - last) / TURN_GAIN_TAU_S)
        fit = self._turn_fit
        for i, x in enumerate((sign * yaw_rate, sign * coordinated, 1.0)):
            fit[i] += a * (x - fit[i])
        self.stats["turn_gain_samples"] += 1
        if fit[2] < 0.6 or fit[1] <= 0.0:  # (less than ~one time constant of turning so far)
            return
        k = min(max(fit[0] / fit[1], TURN_GAIN_RANGE[0]), TURN_GAIN_RANGE[1])
        flying = self.turn_gain != 1.0
        if abs(k - 1.0) > TURN_GAIN_DEADBAND or (flying and abs(k - 1.0) > TURN_GAIN_DEADBAND / 2):
            if not flying:
                self._event(f"turn gain {k:.2f}: the airframe turns at {k:.2f} of a coordinated turn's rate "
                            "for its bank; the roll sent is scaled to it")
            self.turn_gain = k
        elif flying:
            self._event(f"turn gain back to 1 (estimate {k:.2f})")
            self.turn_gain = 1.0

    def _next_tick(self, t_s: float) -> float:
        """The next tick's time on the grid of ``period_s``: one slot on from the slot this tick served,
        but never more than a period behind ``t_s``. A tick runs on the first ATTITUDE at or after its
        slot, so a stream at the control rate whose phase or jitter is off the grid (ArduPlane's 40/60 ms
        at 20 Hz) still gives every slot its tick, on the freshest attitude; a stream slower than the
        control rate ticks on every ATTITUDE, without a backlog of ticks to catch up."""
        p = self.period_s
        slot = self.next_tick_s if self.next_tick_s > 0.0 else math.floor(t_s / p + 1e-6) * p
        return max(slot + p, (math.floor(t_s / p + 1e-6)) * p)

    def _rebooted(self) -> None:
        self._event("autopilot clock went back: reboot? re-requesting streams, restarting the estimate")
        self.streams_requested.clear()
        self.next_tick_s = 0.0
        # Everything stamped on the old clock goes: kept, the estimate and its attitude log would be
        # in the "future" of every later message (the filter would never predict again) and a
        # heartbeat stamped there would pass the heartbeat timeout until the new clock got there.
        self._estimator_past = [a + b for a, b in zip(self._estimator_past, self.estimator.stats, strict=True)]
        self.estimator = RelativeEstimator(self.estimator.params)
        self._held.clear()
        for key in ("airspeed_target", "airspeed_target_s", "airspeed_target_anchor",
                    "airspeed_target_since_s"):  # stamped on the old clock
            self.leader.pop(key, None)
        self._leader_flies_target_s = None
        self.leader_intent, self._intent_parts = None, {}
        self.last_heartbeat_s = self.last_leader_s = self.last_fix_s = None
        self.sent_airspeed = self.sent_altitude = None
        self._streams_seen.clear()
        self._heartbeats_seen = -1

    def _use_held(self) -> None:
        """Leader broadcasts and fixes received since the last own ATTITUDE, in order, on the autopilot clock."""
        t = self.t_s
        held, self._held = self._held, []
        # Leader broadcasts first, then fixes: the result must not depend on how the links interleaved.
        held = [h for h in held if h[0] == "leader"] + [h for h in held if h[0] == "fix"]
        for what, msg in held:
            if what == "leader":
                self.last_leader_s = t
                self._use_leader(msg.get_type(), msg, t)
                continue
            fix = mc.decode_landing_target(msg)
            if fix is None:
                continue
            self.stats["fixes"] += 1
            if abs(fix.t_sample_s - t) > self.cfg.sensor_clock_tolerance_s:
                fix = fix._replace(t_sample_s=t)
            t_sample = min(fix.t_sample_s, t)
            self.fix = fix
            if self.estimator.on_measurement(t, t_sample, fix.range_m, fix.azimuth_rad, fix.elevation_rad):
                self.stats["fixes_fused"] += 1
                self.last_fix_s = t

    def _use_leader(self, kind: str, msg, t: float) -> None:
        """One message of the leader's broadcast, at the bridge's time ``t``."""
        if kind == "ATTITUDE":
            att = mc.decode_attitude(msg)
            self.leader.update(roll=att.roll_rad, pitch=att.pitch_rad, heading=att.yaw_rad)
            self.estimator.on_leader_attitude(t, att.roll_rad, att.yaw_rad, att.pitch_rad)
        elif kind == "VFR_HUD":
            hud = mc.decode_vfr_hud(msg)
            self.leader.update(airspeed=hud.airspeed_mps, climb=hud.climb_mps)
            self.estimator.on_leader_vfr_hud(t, hud.airspeed_mps, hud.climb_mps)
        elif msg.get_srcComponent() != mc.AUTOPILOT_COMPONENT:
            pass  # the leader's companion, camera, gimbal...: not its autopilot
        elif kind == "HEARTBEAT":
            self._use_leader_heartbeat(msg, t)
        elif kind == "NAV_CONTROLLER_OUTPUT" and "airspeed" in self.leader:
            self._use_leader_airspeed_target(msg, t)
        elif kind == "NAMED_VALUE_FLOAT":
            self._use_leader_intent(msg, t)

    def _use_leader_heartbeat(self, msg, t: float) -> None:
        hb = mc.decode_heartbeat(msg)
        if hb.is_autopilot:  # an armed ArduPlane flying an airspeed target (docs/mavlink.md)
            ardupilot = hb.autopilot == mc.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
            flies = ardupilot and hb.armed and hb.custom_mode in mc.AIRSPEED_TARGET_MODES
            if flies and "airspeed_target" in self.leader and not t_fresh(
                    self._leader_flies_target_s, t, self.cfg.heartbeat_timeout_s):
                # it starts flying its target now: its age counts from here, not from
                # when it was first sent (in MANUAL, disarmed...)
                self.leader.update(airspeed_target_anchor=self.leader["airspeed_target"],
                                   airspeed_target_since_s=t)
            self._leader_flies_target_s = t if flies else None

    def _use_leader_airspeed_target(self, msg, t: float) -> None:
        # the leader autopilot's airspeed target, sent as an error against its airspeed (ArduPlane's
        # cm/s), kept as the target itself: the error against the *latest* airspeed is what the law
        # adds (the two messages come in different streams at different rates); absurd: not used
        e = mc.decode_aspd_error(msg)
        target = self.leader["airspeed"] + e
        if math.isfinite(target) and abs(e) <= MAX_LEADER_AIRSPEED_ERROR_MPS:
            self.leader.update(airspeed_target=target, airspeed_target_s=t)
            # where and when it last changed: its age fades the law's feed-forward
            anchor = self.leader.get("airspeed_target_anchor", math.nan)
            if not abs(target - anchor) <= LEADER_TARGET_STEP_MPS:  # (NaN: the first)
                self.leader.update(airspeed_target_anchor=target, airspeed_target_since_s=t)

    def _use_leader_intent(self, msg, t: float) -> None:
        """A part of the leader's intent (:func:`~formation_bridge.companion.codec.decode_intent_value`;
        a refused value or another name: nothing). The four parts of one broadcast share its
        time_boot_ms; once all four are in, the intent is the leader's, received at ``t``."""
        part = mc.decode_intent_value(msg)
        if part is None:
            self.stats["intent_refused"] += 1
            return
        stamp, name, value = part
        if self._intent_parts.get("stamp") != stamp:
            self._intent_parts = {"stamp": stamp}
        self._intent_parts[name] = value
        if all(n in self._intent_parts for n in mc.INTENT_NAMES):
            p = self._intent_parts
            self.leader_intent = LeaderIntent(p[mc.INTENT_T_NEXT], p[mc.INTENT_ROLL], p[mc.INTENT_AIRSPEED],
                                              p[mc.INTENT_CLIMB], t)
            self._intent_parts = {}
            self.stats["intents"] += 1

    # -- the control tick -------------------------------------------------------------------------

    def _gate(self, est) -> str:
        """Why not to command now ('' = go)."""
        t, c = self.t_s, self.cfg
        if not t_fresh(self.last_heartbeat_s, t, c.heartbeat_timeout_s):
            return "no autopilot heartbeat"
        if self.mode != mc.MODE_GUIDED:
            return f"mode {mc.MODE_NAMES.get(self.mode, self.mode)}"
        if not self.armed:
            return "disarmed"
        if limits := self._limits_gate():
            return limits
        if not t_fresh(self.last_leader_s, t, c.leader_timeout_s):
            return "leader broadcast lost"
        if not t_fresh(self.last_fix_s, t, c.leader_timeout_s):
            return "leader lost (no fused fix)"
        if est is None or "airspeed" not in self.leader or "airspeed" not in self.own:
            return "no estimate"
        if not (est.sigma_r <= c.sigma_r_max_m and est.sigma_eta_l <= c.sigma_eta_max_rad):
            return (f"estimate too uncertain (sigma_r {est.sigma_r:.1f} m, "
                    f"sigma_eta {math.degrees(est.sigma_eta_l):.1f} deg)")
        return ""

    def _tick(self) -> list:
        t0 = time.perf_counter()  # statistics only: never in a decision
        self.stats["ticks"] += 1
        self._airspeed_error_l = None  # (set by _decide: the leader's airspeed error given to the controller)
        est = self.estimator.estimate(self.t_s)
        reason = self._gate(est)
        out: list = []
        cmd = None
        if reason:
            self._stop(reason)
        else:
            cmd = self._decide(est)
            if cmd is None:
                self._stop("non-finite command")
            else:
                if not self.commanding:
                    self._event("start commanding")
                    self.sent_airspeed = self.sent_altitude = None  # a new GUIDED entry forgets targets
                self.commanding, self.reason = True, ""
                out = self._commands(cmd)
        self.step_us.append((time.perf_counter() - t0) * 1e6)
        self._row(est, cmd)
        return out

    def _decide(self, est) -> Setpoint | None:
        c, o, ld = self.cfg, self.own, self.leader
        # ObsInputs' fields in order (r, eta_l, eta_f, xi_f, V_l, V_f, phi_l, phi_f, climb_l, climb_f,
        # r_d, eta_l_d, xi_f_d), as floats: the baseline reads them directly (no features), a policy
        # gets its features from them (observe_one) and a residual's base law reads them in scalar math
        values = (est.r, est.eta_l, est.eta_f, est.xi_f, ld["airspeed"], o["airspeed"], ld.get("roll", 0.0), o["roll"],
                  ld.get("climb", 0.0), o.get("climb", 0.0), c.r_d_m, c.eta_l_d_rad, c.xi_f_d_rad)
        if not (all(map(math.isfinite, values)) and all(map(math.isfinite, self.prev_action.tolist()))):
            self.stats["nonfinite_skipped"] += 1
            return None
        e_v, age = self._leader_airspeed_error()
        self._airspeed_error_l = e_v
        # the leader's turn banked about its airspeed vector (roll, pitch, climb: values are finite here);
        # none below a flying airspeed: the law's own g tan(phi) / V then fails on it and the tick is skipped
        pitch_l = ld.get("pitch", math.nan)
        turn_rate_l = (turn_rate_about_velocity(values[6], pitch_l, values[8], values[4])
                       if math.isfinite(pitch_l) and values[4] >= MIN_AIRSPEED_MPS else math.nan)
        intent = self.leader_intent
        inputs = ObsInputs(*values, prev_action=self.prev_action[None, :], airspeed_error_l=e_v,
                           airspeed_target_age_l=age, turn_rate_l=turn_rate_l, bias_along=est.bias_along,
                           bias_cross=est.bias_cross, **({} if intent is None else intent_inputs(intent, self.t_s)))
        controller = self._guarded(est.r)
        try:
            obs = _NO_OBSERVATION
            if self.controller.features:  # (the policy's, also while the guard flies: its prev_action goes on)
                obs = observe_one(self.controller.features, inputs)
                if not np.all(np.isfinite(obs)):
                    self.stats["nonfinite_skipped"] += 1
                    return None
            action = np.asarray(controller.act(obs, inputs), dtype=float)
        except (ArithmeticError, ValueError) as err:  # scalar math on a finite but absurd input (airspeed 0)
            self.stats["controller_errors"] += 1
            if self.stats["controller_errors"] == 1:
                self._event(f"controller failed on its inputs ({err.__class__.__name__}: {err}): tick skipped")
            return None
        if not np.isfinite(action).all():
            self.stats["nonfinite_skipped"] += 1
            return None
        action = action.clip(-1.0, 1.0)
        cmd = controller.command(action)
        if controller is self.controller:
            self.prev_action = action
        else:  # the guard's law flew: the policy's next observation sees that command, in its own scaling
            normalise = getattr(self.controller, "normalise", None)
            self.prev_action = (normalise(cmd) if normalise is not None
                                else np.zeros_like(self.prev_action))
        lim = self.limits  # the autopilot's and the airframe's (autopilot_limits)
        airspeed = min(max(cmd.airspeed_mps, lim.airspeed_min_mps.value), lim.airspeed_max_mps.value)
        if lim.tecs_speed_weight is not None:
            airspeed = self._tecs_airspeed_mps(airspeed, guarded=controller is not self.controller)
        roll = cmd.roll_rad
        if self.turn_gain != 1.0 and abs(roll) < math.pi / 2:  # the turn rate the controller meant (_learn_turn_gain)
            roll = math.atan(math.tan(roll) / self.turn_gain)
        roll = min(max(roll, -lim.roll_limit_rad), lim.roll_limit_rad)
        altitude = None
        if "altitude" in o:
            if cmd.altitude_offset_m is not None:
                altitude = o["altitude"] + cmd.altitude_offset_m
            elif controller.altitude_mode == "formation":  # the one flying this tick (the guard's law: formation)
                # the leader's climb fed forward only as far as the autopilot climbs or sinks (TECS_CLMB_MAX/SINK_MAX)
                climb_l = min(max(ld.get("climb", 0.0), -lim.sink_max_mps.value), lim.climb_max_mps.value)
                altitude = float(formation_altitude_setpoint(o["altitude"], est.r, est.xi_f, c.r_d_m, c.xi_f_d_rad,
                                                             climb_l, c.altitude_gain_per_s))
            if altitude is not None and lim.tecs_speed_weight is not None:
                altitude += self._tecs_height_m(airspeed, o["airspeed"])
        values = (airspeed, roll) if altitude is None else (airspeed, roll, altitude)
        if not all(mc.wire_finite(v) for v in values):  # finite but beyond float32 (a leader climb of 3e38 / 0.405)
            self.stats["nonfinite_skipped"] += 1
            return None
        return Setpoint(airspeed, roll, altitude)

    def _leader_airspeed_error(self) -> tuple[float, float]:
        """(the leader's airspeed target minus its latest airspeed, the target's age) while the target
        is fresh and flown; (0, 0) for none, a stale one, or a leader that does not send it."""
        c, ld = self.cfg, self.leader
        if not (t_fresh(self._leader_flies_target_s, self.t_s, c.heartbeat_timeout_s)
                and t_fresh(ld.get("airspeed_target_s"), self.t_s, c.leader_timeout_s)):
            return 0.0, 0.0
        e_v = ld["airspeed_target"] - ld["airspeed"]
        age = self.t_s - ld["airspeed_target_since_s"]
        return (e_v if abs(e_v) <= MAX_LEADER_AIRSPEED_ERROR_MPS else 0.0), age

    def _tecs_height_m(self, airspeed_cmd_mps: float, airspeed_mps: float) -> float:
        """The height ArduPlane's TECS trades for a speed not yet reached (below its height demand
        while slower than the speed demand, above while faster:
        :func:`~formation_bridge.companion.autopilot_limits.tecs_height_for_speed_m`), added to the altitude
        demand so the height holds; bounded by ``tecs_height_max_m`` and low-passed with
        ``tecs_height_tau_s``. The speed demand is the one the autopilot holds (the last sent), else
        this tick's."""
        demand = self.sent_airspeed if self.sent_airspeed is not None else airspeed_cmd_mps
        h = tecs_height_for_speed_m(self.limits.tecs_speed_weight.value, demand, airspeed_mps)
        bound = self.cfg.tecs_height_max_m
        h = min(max(h, -bound), bound)
        # Through a low-pass (tecs_height_tau_s): the trade is TECS's steady one, and the instantaneous
        # value swings 2.6 m per m/s of airspeed (V / g). Added raw, against SITL's plane it drove a
        # 3 s limit cycle (climb rate +-5 m/s, the altitude demand +-5 m, throttle 3-100 %).
        t, last = self.t_s, self._tecs_height
        if last is None or not 0.0 <= t - last[0] <= 1.0:  # the first tick of a spell of commanding
            self._tecs_height = (t, h)
        else:
            a = 1.0 - math.exp(-(t - last[0]) / self.cfg.tecs_height_tau_s)
            self._tecs_height = (t, last[1] + a * (h - last[1]))
        return self._tecs_height[1]

    def _tecs_airspeed_mps(self, airspeed_mps: float, guarded: bool) -> float:
        """The airspeed command to an autopilot with TECS, through a low-pass (``tecs_airspeed_tau_s``;
        not while the separation guard flies: its brake goes out at once). The controllers' command
        carries the estimate's noise (0.2 m/s RMS in a steady orbit under the paper sensor); sent
        raw it crossed the speed dead-band every 0.2-0.4 s, and each change stepped TECS's speed
        demand at the fastest rate, which SITL's plane answered with pitch and throttle transients
        of up to 4 m/s of climb (its elevation's 1-3 deg spikes)."""
        t, last = self.t_s, self._tecs_airspeed
        if guarded or last is None or not 0.0 <= t - last[0] <= 1.0 or self.cfg.tecs_airspeed_tau_s <= 0.0:
            self._tecs_airspeed = (t, airspeed_mps)
        else:
            a = 1.0 - math.exp(-(t - last[0]) / self.cfg.tecs_airspeed_tau_s)
            self._tecs_airspeed = (t, last[1] + a * (airspeed_mps - last[1]))
        return self._tecs_airspeed[1]

    def _guarded(self, r_m: float) -> Controller:
        """The controller for this tick: the policy, or the guidance law inside the separation guard."""
        if self._guard is None:
            return self.controller
        if not self.guarding and r_m < self._guard_in_m:
            self.guarding = True
            self._event(f"separation guard: estimated range {r_m:.1f} m < {self._guard_in_m:g} m, "
                        "the guidance law flies")
        elif self.guarding and r_m > self._guard_out_m:
            self.guarding = False
            self._event(f"separation guard released at {r_m:.1f} m: {self.controller.name or 'the policy'} flies")
        if self.guarding:
            self.stats["guard_ticks"] += 1
            return self._guard
        return self.controller

    def _commands(self, cmd: Setpoint) -> list:
        out = self._changes(cmd)  # (none of a command held since a FAILED: the roll goes on)
        out.append((AUTOPILOT, mc.set_attitude_target_roll(self.t_s, self.cfg.target_sysid, cmd.roll_rad)))
        self.stats["commands"] += 1
        last, self._last_setpoint_s = self._last_setpoint_s, self.t_s
        if last is not None and self.t_s - last <= RATE_GAP_S:  # a pause in commanding is not a slow rate
            self._rate_span_s += self.t_s - last
            self._rate_intervals += 1
        self.last_command = cmd
        return out

    def _changes(self, cmd: Setpoint) -> list:
        """The tick's GUIDED_CHANGE_SPEED / _ALTITUDE: on a change beyond the dead-band, at (re)start, or
        again once one not ACCEPTED is :attr:`BridgeConfig.command_retry_s` old; none of a command held
        since a FAILED (:meth:`_on_ack`)."""
        c, t, held = self.cfg, self.t_s, self.change_hold
        out = []
        if mc.mavlink.MAV_CMD_GUIDED_CHANGE_SPEED not in held and (
                self.sent_airspeed is None or abs(cmd.airspeed_mps - self.sent_airspeed) >= c.airspeed_deadband_mps
                or (not self.airspeed_acked and t - self.sent_airspeed_s >= c.command_retry_s)):
            v = round(cmd.airspeed_mps, 2)
            out.append((AUTOPILOT, mc.change_speed(c.target_sysid, v)))
            self.sent_airspeed, self.sent_airspeed_s, self.airspeed_acked = v, t, False
        if cmd.altitude_amsl_m is not None and mc.mavlink.MAV_CMD_GUIDED_CHANGE_ALTITUDE not in held and (
                self.sent_altitude is None or abs(cmd.altitude_amsl_m - self.sent_altitude) >= c.altitude_deadband_m
                or (not self.altitude_acked and t - self.sent_altitude_s >= c.command_retry_s)):
            h = round(cmd.altitude_amsl_m, 1)
            out.append((AUTOPILOT, mc.change_altitude(c.target_sysid, h)))
            self.sent_altitude, self.sent_altitude_s, self.altitude_acked = h, t, False
        return out

    def _row(self, est, cmd: Setpoint | None) -> None:
        def f(v, scale=1.0, fmt=".4f"):
            return "" if v is None else format(v * scale, fmt)

        deg = 180.0 / math.pi
        fix, o, ld = self.fix, self.own, self.leader
        self.rows.append([
            f"{self.t_s:.3f}", mc.MODE_NAMES.get(self.mode, self.mode) if self.mode is not None else "",
            int(self.armed), int(self.commanding), self.reason,
            f(est and est.r), f(est and est.eta_l, deg), f(est and est.eta_f, deg), f(est and est.xi_f, deg),
            f(est and est.sigma_r), f(est and est.sigma_eta_l, deg), f(est and est.bias_along),
            f(est and est.bias_cross),
            f(fix and fix.t_sample_s, fmt=".3f"), f(fix and fix.range_m), f(fix and fix.azimuth_rad, deg),
            f(fix and fix.elevation_rad, deg), f(o.get("airspeed")), f(ld.get("airspeed")), f(o.get("roll"), deg),
            f(ld.get("roll"), deg), f(ld.get("heading"), deg), f(self._airspeed_error_l),
            f(o.get("altitude"), fmt=".2f"),
            f(cmd and cmd.roll_rad, deg), f(cmd and cmd.airspeed_mps), f(cmd and cmd.altitude_amsl_m, fmt=".2f"),
            f"{self.step_us[-1]:.1f}"])

    def summary(self) -> dict:
        est = type(self.estimator.stats)(*(a + b for a, b in zip(self._estimator_past, self.estimator.stats,
                                                                  strict=True)))
        steps = step_stats(self.step_us) or {"median": None, "p90": None}
        return {**self.stats, "estimator": est._asdict(), "control_rate_hz": self.control_rate_hz(),
                "control_rate_warning": self.control_rate_warning(), "limits": self.limits.as_record(),
                "limits_settled": self.limits_settled, "turn_gain": self.turn_gain,
                "turn_gain_estimate": self._turn_fit[0] / self._turn_fit[1] if self._turn_fit[1] > 0 else None,
                "step_us_median": steps["median"], "step_us_p90": steps["p90"],
                "events": [{"t_s": t, "event": e} for t, e in self.events], "t_s": self.t_s,
                **self._mpc_summary(), "config": self.config_record()}

    def _mpc_summary(self) -> dict:
        """The MPC's solves and fallbacks to the law (nothing for another controller)."""
        mpc = getattr(self.controller, "mpc", None)
        if mpc is None:
            return {}
        ms = np.asarray(mpc.solve_ms)
        return {"mpc": {"solves": mpc.solves, "fallbacks": mpc.fallbacks,
                        "solve_ms_median": float(np.median(ms)) if ms.size else None,
                        "solve_ms_p99": float(np.percentile(ms, 99)) if ms.size else None}}

    def control_rate_hz(self) -> float | None:
        """Setpoints sent per autopilot second while commanding (None: fewer than two)."""
        return self._rate_intervals / self._rate_span_s if self._rate_span_s > 0 else None

    def control_rate_warning(self) -> str | None:
        """A line when the achieved rate is short of ``control_hz`` by more than 5 % (None: it is not)."""
        rate = self.control_rate_hz()
        if rate is None or rate >= self.cfg.rate_warning_fraction * self.cfg.control_hz:
            return None
        return (f"warning: control rate {rate:.1f} Hz achieved, {self.cfg.control_hz:g} Hz configured "
                f"({100 * (1 - rate / self.cfg.control_hz):.0f} % short)")

    def config_record(self) -> dict:
        """The configuration as plain JSON data (``bridge.json`` "config"): what ``replay`` needs to
        rebuild this core exactly (floats survive JSON). Values that are not plain data, and any
        field named like a key or secret, are left out."""
        import dataclasses

        out: dict[str, Any] = {"format": CONFIG_FORMAT}
        for f in dataclasses.fields(self.cfg):
            value = getattr(self.cfg, f.name)
            if any(word in f.name for word in ("key", "secret", "password")):
                continue
            if dataclasses.is_dataclass(value):
                value = dataclasses.asdict(value)
            elif isinstance(value, dict):
                value = {str(k): v for k, v in value.items()}
            elif not (value is None or isinstance(value, (bool, int, float, str))):
                continue
            out[f.name] = value
        law = self.controller if isinstance(self.controller, BaselineController) else self._guard
        if law is not None:  # the gains of the law that flies (the controller, or the guard's)
            out["law_gains"] = dataclasses.asdict(law.law.gains)
        policy = getattr(self.controller, "policy", None)
        out["controller"] = self.controller.name
        out["controller_sha256"] = policy.manifest.get("weights_sha256") if policy is not None else None
        return out


# -- the I/O shell ---------------------------------------------------------------------------------------


_TLOG_STAMP = struct.Struct(">Q")
"""A tlog record's timestamp: µs since the epoch, big-endian."""


class TlogWriter:
    """Standard tlog: per packet, 8-byte big-endian µs (wall clock) + the raw MAVLink packet.

    Unbuffered: each record reaches the OS in one ``write`` as it happens, so a process killed
    at any moment (SIGKILL included) leaves a log readable up to its last packet. Nothing is
    fsync'ed: a power cut can still lose what the OS had not yet written to the disk."""

    def __init__(self, path: str | Path) -> None:
        self.f = open(path, "wb", buffering=0)  # noqa: SIM115
        self._fd = self.f.fileno()
        self.packets = 0

    def write(self, buf: bytes) -> None:
        record = _TLOG_STAMP.pack(int(time.time() * 1e6)) + buf
        written = os.write(self._fd, record)
        while written < len(record):  # a regular file takes it whole; loop for the rare short write (disk nearly full)
            written += os.write(self._fd, record[written:])
        self.packets += 1

    def flush(self) -> None:
        """Nothing is held back (unbuffered); kept for callers that flush."""

    def close(self) -> None:
        self._fd = -1  # a late write fails (EBADF), never lands in a file that reused the descriptor
        self.f.close()


class LinkAddress(NamedTuple):
    """A checked pymavlink connection string."""

    url: str
    kind: str
    """udpin, udpout, tcp, tcpin or serial."""
    device: str
    """What mavutil.mavlink_connection gets."""
    baud: int | None = None


CONNECTION_FORMS = ("udpin:HOST:PORT, udpout:HOST:PORT, udp:HOST:PORT (= udpin), tcp:HOST:PORT, tcpin:HOST:PORT "
                    "or a serial device /dev/...[,BAUD]")


def parse_link_url(url: str, flag: str = "--connect") -> LinkAddress:
    """Check a connection string before anything is opened; a bad one is an InputError naming it.

    Only live links: a file path (a tlog is for ``replay``; mavutil would even *execute* some
    files) and the other mavutil forms are refused."""
    where = f"{flag} {url}"
    scheme, sep, rest = url.partition(":")
    if sep and scheme in ("udpin", "udpout", "udp", "tcp", "tcpin"):
        host, sep2, port_text = rest.rpartition(":")
        if not sep2 or not host:
            raise InputError(f"expected {scheme}:HOST:PORT", source=where)
        try:
            port = int(port_text)
        except ValueError:
            raise InputError(f"port {port_text!r} is not a number", source=where) from None
        if not 1 <= port <= 65535:
            raise InputError(f"port {port} is outside 1-65535", source=where)
        kind = "udpin" if scheme == "udp" else scheme
        return LinkAddress(url, kind, f"{kind}:{host}:{port}")
    if url.startswith("/dev/") or url.upper().startswith("COM"):
        device, _, baud_text = url.partition(",")
        baud = 115200
        if baud_text:
            try:
                baud = int(baud_text)
            except ValueError:
                raise InputError(f"baud rate {baud_text!r} is not a number", source=where) from None
            if baud <= 0:
                raise InputError(f"baud rate {baud} must be positive", source=where)
        if url.startswith("/dev/"):
            try:
                st = os.stat(device)
            except OSError as err:
                raise InputError(f"no such serial device ({err.strerror})", source=where) from None
            import stat

            if not stat.S_ISCHR(st.st_mode):
                raise InputError("not a serial (character) device", source=where)
        return LinkAddress(url, "serial", device, baud)
    raise InputError(f"not a MAVLink connection string; use {CONNECTION_FORMS}", source=where)


def open_connection(addr: LinkAddress, source_system: int, source_component: int, flag: str = "--connect"):
    """A pymavlink connection for ``addr``; failures (port in use, unknown host, refused, no
    pyserial) are InputErrors naming the link. mavutil's own chatter goes to stderr, not stdout."""
    import contextlib
    import sys

    from pymavlink import mavutil

    where = f"{flag} {addr.url}"
    if addr.kind != "serial":
        import socket

        host, _, port = addr.device.partition(":")[2].rpartition(":")
        try:  # udpout would otherwise "send" to an unknown host without a word
            socket.getaddrinfo(host, int(port), socket.AF_INET)
        except OSError as err:
            raise InputError(f"unknown host {host!r} ({err.strerror or err})", source=where) from None
    try:
        with contextlib.redirect_stdout(sys.stderr):
            if addr.kind == "serial":
                return mavutil.mavlink_connection(addr.device, baud=addr.baud, source_system=source_system,
                                                  source_component=source_component, robust_parsing=True)
            return mavutil.mavlink_connection(addr.device, source_system=source_system,
                                              source_component=source_component, robust_parsing=True, retries=0)
    except ModuleNotFoundError as err:
        raise InputError(f"cannot open: {err.name} is not installed (pip install pyserial)", source=where) from None
    except (OSError, ValueError) as err:
        reason = getattr(err, "strerror", None) or str(err) or err.__class__.__name__
        raise InputError(f"cannot open ({reason})", source=where) from None


def step_stats(step_us: list[float]) -> dict[str, float] | None:
    """A bridge tick's cost (estimate + controller + encoding), µs median / p90 (None: no tick)."""
    if not step_us:
        return None
    return {"median": float(np.median(step_us)), "p90": float(np.percentile(step_us, 90))}


def t_fresh(stamp_s: float | None, now_s: float, timeout_s: float) -> bool:
    """A value stamped at ``stamp_s`` (None: never) is still current at ``now_s`` (not from its future)."""
    return stamp_s is not None and 0.0 <= now_s - stamp_s <= timeout_s


def link_role(roles: frozenset[str] | set[str], msg, leader_sysid: int) -> str:
    """Which of the bridge's inputs a message is, on a link that serves ``roles`` (one link may
    carry all three): a LANDING_TARGET is the sensor's, the leader's sysid the leader's, the rest
    the autopilot's (:meth:`BridgeCore.on_message` then filters by source)."""
    if SENSOR in roles and msg.get_type() == "LANDING_TARGET":
        return SENSOR
    if LEADER in roles and msg.get_srcSystem() == leader_sysid:
        return LEADER
    if AUTOPILOT in roles:
        return AUTOPILOT
    return SENSOR if SENSOR in roles else LEADER


class Link:
    """One pymavlink connection serving one or more of the bridge's inputs, logged both ways into the tlog.

    With a signing key it signs what it sends and drops (as BAD_DATA, counted) every frame not
    signed with that key, RADIO_STATUS excepted (:mod:`formation_bridge.companion.signing`)."""

    def __init__(self, addr: LinkAddress | str, roles: set[str] | str, *, sysid: int, target_sysid: int,
                 compid: int = mc.ONBOARD_COMPUTER_COMPONENT, tlog: TlogWriter | None = None, signing_key=None,
                 link_id: int = 0, flag: str = "--connect") -> None:
        self.addr = addr if isinstance(addr, LinkAddress) else parse_link_url(addr, flag)
        self.url = self.addr.url
        self.roles = {roles} if isinstance(roles, str) else set(roles)
        self.flag = flag
        self.conn = open_connection(self.addr, sysid, compid, flag)
        self.conn.target_system = target_sysid  # never the first heartbeat's (maybe the leader's)
        self.conn.target_component = mc.AUTOPILOT_COMPONENT
        self.signed = signing_key is not None
        if signing_key is not None:
            from formation_bridge.companion import signing

            signing.enable(self.conn.mav, signing_key, link_id)
        self.received = 0
        self.bad = 0
        """BAD_DATA: corrupt frames and, with signing, frames that failed the signature check."""
        self.datagrams = self.addr.kind in ("udpin", "udpout")
        """UDP: parsed a datagram at a time (:meth:`recv`); serial and TCP are byte streams."""
        self._parsed: deque = deque()
        self._fd = self.fileno() if self.datagrams else None
        """A UDP link's descriptor (its socket's, for the link's life): asked once, not every pass."""
        if tlog is not None:
            self.attach(tlog)

    def may_have_data(self, readable: set[int]) -> bool:
        """Whether :meth:`recv` may return a message, given the descriptors a zero-timeout poll
        found readable: a UDP link only if its socket is among them or a datagram it read still
        holds messages; any other link always (read and see)."""
        return not self.datagrams or bool(self._parsed) or self._fd in readable

    def attach(self, tlog: TlogWriter) -> None:
        def rx(conn, msg):
            if msg.get_type() != "BAD_DATA":
                tlog.write(msg.get_msgbuf())

        def tx(msg):
            tlog.write(msg.get_msgbuf())

        self.conn.message_hooks.append(rx)
        self.conn.mav.set_send_callback(tx)

    def fileno(self) -> int:
        """The descriptor that becomes readable when data arrives (for a tcpin link: the accepted
        connection once there is one, else the listening socket)."""
        port = getattr(self.conn, "port", None)
        if port is not None and hasattr(port, "fileno"):
            try:
                return port.fileno()
            except (OSError, ValueError):
                pass
        return self.conn.fd

    def recv(self):
        msg = self._recv_datagram() if self.datagrams else self.conn.recv_msg()
        if msg is not None:
            if msg.get_type() == "BAD_DATA":
                self.bad += 1
            else:
                self.received += 1
        return msg

    def _recv_datagram(self):
        """mavutil's UDP ``recv_msg`` feeds each datagram into one byte-stream parser, so a frame cut
        off at a datagram's end (a truncated or corrupted packet) swallowed the next datagram's
        frames. Here a datagram is parsed whole, what is left of it dropped
        (:func:`~formation_bridge.companion.codec.parse_datagram`), and its messages handed out one
        per call through mavutil's ``post_message`` (its state, the tlog hooks) as before."""
        while not self._parsed:
            data = self.conn.recv()
            if not data:
                return None
            if self.conn.first_byte:
                self.conn.auto_mavlink_version(data)
            self._parsed.extend(mc.parse_datagram(self.conn.mav, data))
        msg = self._parsed.popleft()
        self.conn.post_message(msg)
        return msg

    def send(self, msg) -> None:
        self.conn.mav.send(msg)

    def stats(self) -> dict:
        from formation_bridge.companion import signing

        return {"url": self.url, "roles": sorted(self.roles), "received": self.received, "bad": self.bad,
                "sent": self.conn.mav.total_packets_sent,
                "signing": signing.stats(self.conn.mav) if self.signed else None}

    def close(self) -> None:
        self.conn.close()


def open_links(connect: str, sensor: str | None = None, leader: str | None = None, *, sysid: int,
               target_sysid: int, compid: int = mc.ONBOARD_COMPUTER_COMPONENT, signing_key=None) -> dict[str, Link]:
    """The three inputs -> their Links (one Link per distinct connection string), speaking as
    ``sysid``/``compid`` to ``target_sysid``. All strings are checked before any is opened; on a
    failure the ones already open are closed."""
    urls = {AUTOPILOT: (connect, "--connect"), SENSOR: (sensor or connect, "--sensor" if sensor else "--connect"),
            LEADER: (leader or connect, "--leader" if leader else "--connect")}
    addrs = {role: parse_link_url(url, flag) for role, (url, flag) in urls.items()}
    by_device: dict[str, Link] = {}
    links: dict[str, Link] = {}
    try:
        for role in (AUTOPILOT, SENSOR, LEADER):
            addr = addrs[role]
            if addr.device not in by_device:
                by_device[addr.device] = Link(addr, set(), sysid=sysid, target_sysid=target_sysid, compid=compid,
                                              signing_key=signing_key, link_id=len(by_device), flag=urls[role][1])
            link = by_device[addr.device]
            link.roles.add(role)
            links[role] = link
    except BaseException:
        for link in by_device.values():
            link.close()
        raise
    return links


def run_bridge(core: BridgeCore, connect: str | None = None, sensor: str | None = None, leader: str | None = None,
               log_dir: str | Path | None = None, idle_timeout_s: float | None = None,
               status=None, signing_key=None, summary_file: str | None = "bridge.json",
               links: dict[str, Link] | None = None) -> dict:
    """Fly until the core is done, SIGINT/SIGTERM arrives, or (if set) no valid message was
    received for ``idle_timeout_s`` wall seconds. ``links`` (from :func:`open_links`) instead of
    the connection strings: already open (they are closed here). Returns the core's summary plus
    the shell's (end reason, wall time, per-link counts), also written to ``log_dir/summary_file``.

    ``mavlink.tlog`` is written unbuffered and ``telemetry.csv`` flushed every tick, so both
    survive a SIGKILL up to the last packet / tick (docs/mavlink.md "Logs")."""
    import json
    import select

    wall0 = time.monotonic()
    if links is None:
        c = core.cfg  # InputError before any file is made
        links = open_links(connect, sensor, leader, sysid=c.sysid, target_sysid=c.target_sysid, compid=c.compid,
                           signing_key=signing_key)
    unique = list({id(lk): lk for lk in links.values()}.values())
    log = Path(log_dir) if log_dir else None
    tlog = csv_file = writer = None
    try:
        if log:
            log.mkdir(parents=True, exist_ok=True)
            tlog = TlogWriter(log / "mavlink.tlog")
            csv_file = open(log / "telemetry.csv", "w", newline="")  # noqa: SIM115
            writer = csv.writer(csv_file)
            writer.writerow(TELEMETRY_COLUMNS)
            csv_file.flush()
            for lk in unique:
                lk.attach(tlog)
    except BaseException:
        for lk in unique:
            lk.close()
        if csv_file:
            csv_file.close()
        if tlog:
            tlog.close()
        raise
    stop: list[int] = []

    def on_signal(signum, frame):
        stop.append(signum)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
    autopilot = links[AUTOPILOT]
    others = [lk for lk in unique if lk is not autopilot]
    last_rx = last_status = time.monotonic()
    woken: set[int] | None = None
    """The descriptors the idle wait returned readable, for the next pass."""
    end_reason = ""
    leader_sysid = core.cfg.leader_sysid

    def feed(lk: Link, msg) -> None:
        for link_name, out in core.on_message(link_role(lk.roles, msg, leader_sysid), msg):
            links[link_name].send(out)

    try:
        # UDP sockets are read only when a poll finds them readable: one poll per pass instead of a
        # recv that finds nothing on each idle link before every autopilot message
        poller = select.poll()
        for lk in unique:
            if lk.datagrams:
                poller.register(lk.fileno(), select.POLLIN)
        for lk in [*others, autopilot]:  # the autopilot link last: the simulated FC starts when it hears us
            lk.send(mc.heartbeat_companion())
        while not core.done:
            if stop:
                end_reason = signal.Signals(stop[0]).name
                break
            got = valid = False  # BAD_DATA (e.g. a failed signature) is not traffic for the idle timeout
            rows_waiting = bool(core.rows)
            if woken is None:
                readable = {fd for fd, _ in poller.poll(0)}
            else:  # just woken by the wait below: what it found readable (no second poll)
                readable, woken = woken, None
            for lk in others:  # drain sensor and leader before each autopilot message (docs/mavlink.md)
                if not lk.may_have_data(readable):
                    continue
                while (msg := lk.recv()) is not None:
                    got = True
                    valid = valid or msg.get_type() != "BAD_DATA"
                    feed(lk, msg)
            msg = autopilot.recv() if autopilot.may_have_data(readable) else None
            if msg is not None:
                got = True
                valid = valid or msg.get_type() != "BAD_DATA"
                feed(autopilot, msg)
            now = time.monotonic()
            if valid:
                last_rx = now
            elif idle_timeout_s is not None and now - last_rx > idle_timeout_s:
                end_reason = f"idle timeout: no valid message for {idle_timeout_s:g} s"
                core._event(end_reason)
                break
            if writer and core.rows and (not got or rows_waiting):
                # every tick's row reaches the OS (survives a kill) before the bridge waits for input,
                # and at the latest one pass after its tick (a busy link never leaves the loop idle):
                # a kill loses at most the last tick's row. Not written in the pass of its own tick
                # unless the link is idle: the setpoints and the next messages come first.
                writer.writerows(core.rows)
                core.rows.clear()
                csv_file.flush()
            if not got:
                woken = set(select.select([lk.fileno() for lk in unique], [], [], 0.2)[0]) or None
            if status and now - last_status > 0.5:
                last_status = now
                status(core)
        else:
            end_reason = "done"
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        summary = core.summary()
        summary["tlog_packets"] = tlog.packets if tlog else None
        summary["end_reason"] = end_reason or "failed"
        summary["wall_s"] = time.monotonic() - wall0
        summary["links"] = {"+".join(sorted(lk.roles)): lk.stats() for lk in unique}
        summary["signing"] = any(lk.signed for lk in unique)
        if writer and core.rows:
            writer.writerows(core.rows)
            core.rows.clear()
        if csv_file:
            csv_file.close()
        if tlog:
            tlog.close()
        for lk in unique:
            lk.close()
        if log and summary_file:
            (log / summary_file).write_text(json.dumps(summary, indent=1))
    return summary


def intent_inputs(intent: LeaderIntent, t_s: float) -> dict[str, float]:
    """The ``intent_*`` fields of :class:`ObsInputs` from the leader's last intent, at the bridge's time
    ``t_s``: its age counts from its reception (the controller treats an old one as absent)."""
    return {"intent_t_next_s": intent.t_next_s, "intent_roll_rad": intent.roll_rad,
            "intent_airspeed_mps": intent.airspeed_mps, "intent_climb_mps": intent.climb_mps,
            "intent_age_s": t_s - intent.received_s}


def make_controller(policy_dir: str | None, envelope: Envelope, r_d: float, eta_l_d: float, xi_f_d: float,
                    gains: GuidanceGains | None = None, response: Response | None = None,
                    control_hz: float = 20.0) -> Controller:
    """A loaded policy (numpy; no torch), or the classical baseline (with ``gains``; None: the
    law's defaults) if ``policy_dir`` is None, or the MPC (:data:`MPC_CONTROLLER`: ``response`` its
    follower model, ``control_hz`` its tick)."""
    if policy_dir is None:
        return BaselineController(envelope, r_d, eta_l_d, xi_f_d, gains=gains)
    if policy_dir == MPC_CONTROLLER:
        return MPCController(envelope, response or Response(), r_d, eta_l_d, xi_f_d, control_hz, gains)
    from formation_bridge.control.policy import load_policy

    return PolicyController(load_policy(policy_dir))


LAW_GAINS_FLAG = "--law-gains"


def load_law_gains(path: str | Path) -> GuidanceGains:
    """``--law-gains FILE``: the guidance law's gains, a YAML mapping of :class:`GuidanceGains` fields
    merged on the defaults. Checked as every config file is (:func:`formation_bridge.config.load_yaml`:
    unknown key, wrong type, non-finite value, unreadable file) and by GuidanceGains' own ranges: an
    InputError naming the flag, the file, the key and the value."""
    from formation_bridge.config import load_yaml

    try:
        return load_yaml(GuidanceGains, path)
    except InputError as err:
        raise InputError(err.message, source=f"{LAW_GAINS_FLAG} {err.source}", key=err.key) from None


def law_gains_for(policy, chosen: GuidanceGains | None) -> GuidanceGains:
    """The gains of the law that flies as or beside a controller: a residual policy's own base law's
    (it refuses ``--law-gains``: :func:`check_law_gains_policy`), else ``chosen`` (the
    ``--law-gains`` file's), else the law's defaults. ``policy``: a loaded Policy or None (the law)."""
    if policy is not None and policy.base != "none":
        return policy.base_gains
    return chosen or GuidanceGains()


def check_law_gains_policy(path: str | Path, policy) -> None:
    """``--law-gains`` is refused with a residual policy (``env.action.base: baseline``): its base law
    flies with the gains it was trained on (its manifest's ``env.action.base_gains``), and its
    network learned to correct that law's action, not another's. (With any other policy the gains
    are the separation guard's law's.)"""
    if policy is not None and policy.base != "none":
        raise InputError(f"policy {policy.source} is residual on the guidance law (env.action.base: baseline): it "
                         "flies the law with the gains it was trained on (env.action.base_gains in its policy.yaml); "
                         "--controller baseline flies the law itself, with these gains",
                         source=f"{LAW_GAINS_FLAG} {path}")


MAX_RATE_HZ = 1e6 / mc.MIN_MESSAGE_INTERVAL_US
"""The bridge ticks on the autopilot's ATTITUDE, which ArduPlane streams at most at 40 Hz."""


class BridgeSetup(NamedTuple):
    core: BridgeCore
    scenario: Any
    """The loaded scenario: the formation set-point and the sensor profile."""
    rate_hz: float
    controller_rate_hz: float | None
    """The policy's own control rate (None for the baseline)."""


def make_bridge(policy_dir: str | None, scenario: str = "circle_paper", airframe: str | None = "aerosonde", *,
                target_sysid: int = mc.FOLLOWER_SYSID, leader_sysid: int = mc.LEADER_SYSID,
                sysid: int = mc.FOLLOWER_SYSID, rate_hz: float | None = None, until_s: float | None = None,
                flag: str = "--rate", law_gains: str | Path | None = None) -> BridgeSetup:
    """The BridgeCore that ``sim``'s bridge process and ``fly`` both run: set-point and sensor
    profile from the scenario, controller from the policy (or the baseline), the rate from
    ``rate_hz``, else the policy's ``control_hz``, else the scenario's, the guidance law's gains
    (the baseline's and the separation guard's) from the ``law_gains`` file (:func:`load_law_gains`),
    else a residual policy's base law's (the guard then flies the law the policy corrects), else the
    law's defaults. Bad input: InputError."""
    from formation_bridge.physics.airframe import load_airframe
    from formation_bridge.scenarios import load_scenario, require_pair

    af = load_airframe(airframe)
    scn = load_scenario(scenario, af)
    require_pair(scn, "the bridge", source=str(scenario))
    f = scn.formation
    gains = None if law_gains is None else load_law_gains(law_gains)
    controller = make_controller(policy_dir, af.envelope, f.range_m, f.eta_l_rad, f.xi_f_rad, gains, af.response,
                                 float(rate_hz or scn.control_hz))
    policy = getattr(controller, "policy", None)
    if law_gains is not None:
        check_law_gains_policy(law_gains, policy)
    policy_hz = getattr(policy, "control_hz", None)
    rate = float(rate_hz or policy_hz or scn.control_hz)
    if not (math.isfinite(rate) and 0 < rate <= MAX_RATE_HZ):
        raise InputError(f"{rate:g} Hz is outside (0, {MAX_RATE_HZ:g}] Hz: the bridge ticks on the autopilot's "
                         f"ATTITUDE, which ArduPlane streams at most at {MAX_RATE_HZ:g} Hz", source=flag)
    streams = dict(DEFAULT_STREAMS_S)
    streams[mc.MSG_ID_ATTITUDE] = min(streams[mc.MSG_ID_ATTITUDE], 1.0 / rate)  # at least one ATTITUDE per tick
    cfg = BridgeConfig(envelope=af.envelope, sensor=scn.sensor_profile, r_d_m=f.range_m, eta_l_d_rad=f.eta_l_rad,
                       xi_f_d_rad=f.xi_f_rad, target_sysid=target_sysid, leader_sysid=leader_sysid, sysid=sysid,
                       control_hz=rate, altitude_gain_per_s=af.response.altitude_gain_per_s, response=af.response,
                       streams_s=streams,
                       until_s=until_s, law_gains=law_gains_for(policy, gains),  # a residual's guard: its base law
                       law_gains_given=gains is not None)
    return BridgeSetup(BridgeCore(cfg, controller), scn, rate, policy_hz)


def main(argv: list[str] | None = None) -> int:
    """``python -m formation_bridge.companion.bridge``: the bridge as its own process (what ``sim`` starts).

    Bad input (a connection string, a key file, a policy): one line on stderr, exit 2."""
    import argparse
    import json
    import sys

    p = argparse.ArgumentParser(prog="python -m formation_bridge.companion.bridge")
    p.add_argument("--connect", required=True)
    p.add_argument("--sensor")
    p.add_argument("--leader")
    p.add_argument("--policy", help="policy directory; none: the classical baseline")
    p.add_argument("--scenario", default="circle_paper", help="formation set-point and sensor profile")
    p.add_argument("--airframe", default="aerosonde")
    p.add_argument("--target-sysid", type=int, default=1)
    p.add_argument("--leader-sysid", type=int, default=2)
    p.add_argument("--sysid", type=int, default=1)
    p.add_argument("--rate", type=float)
    p.add_argument("--until", type=float)
    p.add_argument("--idle-timeout", type=float)
    p.add_argument("--log")
    p.add_argument("--signing-key", metavar="FILE", help="MAVLink 2 signing key file (docs/mavlink.md)")
    p.add_argument(LAW_GAINS_FLAG, metavar="FILE", help="the guidance law's gains (YAML; default: the law's)")
    a = p.parse_args(argv)
    try:
        key = None
        if a.signing_key:
            from formation_bridge.companion.signing import load_key

            key = load_key(a.signing_key)
        setup = make_bridge(a.policy, a.scenario, a.airframe, target_sysid=a.target_sysid,
                            leader_sysid=a.leader_sysid, sysid=a.sysid, rate_hz=a.rate, until_s=a.until,
                            law_gains=a.law_gains)
        summary = run_bridge(setup.core, a.connect, a.sensor, a.leader, a.log, a.idle_timeout, signing_key=key)
    except InputError as err:
        sys.stderr.write(f"{p.prog}: error: {err.line()}\n")
        return 2
    sys.stdout.write(json.dumps({"event": "done", **summary}) + "\n")
    return 0


if __name__ == "__main__":
    os.environ["MAVLINK20"] = "1"
    raise SystemExit(main())
