"""Scenarios: the leader's programme, the formation set-point and the follower's start.

A scenario flies a pair (``formation`` + ``follower_start``) or a formation of several
followers (``followers``: each :class:`FollowerSpec` follows the leader or another follower, its
slot and start relative to that aircraft; docs/formations.md). :meth:`Scenario.slots` gives
either as followers in flying order; a formation's references, cycles and slot separation
(:data:`SLOT_SEPARATION_MIN_M`, composed by :func:`nominal_slots_ned`) are checked on load.

A scenario file (SPEC "Scenario file") is loaded into the frozen dataclasses below, checked
for type errors on load and against an airframe's envelope by :func:`validate`. Numbers
given as ``[lo, hi]`` are sampled uniformly per episode (:class:`~formation_bridge.config.Interval`).

The leader's programme is a list of segments flown in order and repeated until
``duration_s``. Each segment holds an airspeed and a climb rate and either

- ``turn_radius_m`` + ``direction`` (a coordinated turn; the guidance law banks to
  ``atan(V^2 / (g R))``), or
- ``roll_deg`` (a constant bank, + right), or
- neither (straight),

for ``duration_s`` seconds or, in a turn, until the course has changed by
``heading_change_deg``. :func:`sample_program` draws one concrete programme and
:class:`ProgramTable` packs many of them into arrays for the batched world; the leader
guidance law (:meth:`ProgramTable.commands`) is a lookup of the current segment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal, NamedTuple

import numpy as np

from formation_bridge import paths
from formation_bridge.config import FieldError, Interval, load_yaml, require
from formation_bridge.errors import InputError
from formation_bridge.physics.airframe import G_MPS2, Airframe
from formation_bridge.sensors import SensorProfile, sensor_profile


@dataclass(frozen=True)
class LeaderStart:
    altitude_m: float
    airspeed_mps: float
    course_deg: Interval = Interval(0.0, 0.0)
    """Initial course; an interval is sampled per episode."""

    def __post_init__(self) -> None:
        require(self.altitude_m > 0, "altitude_m", f"must be > 0 (got {self.altitude_m})")


@dataclass(frozen=True)
class Segment:
    airspeed_mps: Interval
    duration_s: Interval | None = None
    heading_change_deg: Interval | None = None
    turn_radius_m: Interval | None = None
    direction: Literal["left", "right"] | None = None
    roll_deg: Interval | None = None
    climb_mps: Interval = Interval(0.0, 0.0)

    def __post_init__(self) -> None:
        require((self.duration_s is None) != (self.heading_change_deg is None), "duration_s",
                "give exactly one of duration_s and heading_change_deg")
        if self.duration_s is not None:
            require(self.duration_s.lo > 0, "duration_s", f"must be > 0 (got {self.duration_s.lo})")
        require(not (self.turn_radius_m is not None and self.roll_deg is not None), "roll_deg",
                "give turn_radius_m + direction, or roll_deg, or neither (straight)")
        if self.turn_radius_m is not None:
            require(self.turn_radius_m.lo > 0, "turn_radius_m", f"must be > 0 (got {self.turn_radius_m.lo})")
            require(self.direction is not None, "direction", "a turn_radius_m needs direction: left or right")
        else:
            require(self.direction is None, "direction", "direction only goes with turn_radius_m")
        if self.roll_deg is not None:
            require(-90 < self.roll_deg.lo and self.roll_deg.hi < 90, "roll_deg", "must be within (-90, 90)")
        if self.heading_change_deg is not None:
            require(self.heading_change_deg.lo > 0, "heading_change_deg", "must be > 0")
            turning = self.turn_radius_m is not None or (
                self.roll_deg is not None and (self.roll_deg.lo > 0 or self.roll_deg.hi < 0))
            require(turning, "heading_change_deg", "needs a turn (turn_radius_m, or a roll_deg that is never 0)")
        require(self.airspeed_mps.lo > 0, "airspeed_mps", f"must be > 0 (got {self.airspeed_mps.lo})")


@dataclass(frozen=True)
class LeaderSpec:
    start: LeaderStart
    program: tuple[Segment, ...]

    def __post_init__(self) -> None:
        require(len(self.program) > 0, "program", "needs at least one segment")


@dataclass(frozen=True)
class Formation:
    range_m: float
    eta_l_deg: float
    xi_f_deg: float = 0.0

    def __post_init__(self) -> None:
        require(self.range_m > 0, "range_m", f"must be > 0 (got {self.range_m})")
        require(0 <= self.eta_l_deg < 360, "eta_l_deg", f"must be in [0, 360) (got {self.eta_l_deg})")
        require(-90 < self.xi_f_deg < 90, "xi_f_deg", f"must be in (-90, 90) (got {self.xi_f_deg})")

    @property
    def rho(self) -> float:
        return 1.0 / self.range_m

    @property
    def eta_l_rad(self) -> float:
        return math.radians(self.eta_l_deg)

    @property
    def xi_f_rad(self) -> float:
        return math.radians(self.xi_f_deg)


@dataclass(frozen=True)
class FollowerStart:
    range_m: Interval
    eta_l_deg: Interval
    airspeed_mps: Interval
    xi_f_deg: Interval = Interval(0.0, 0.0)
    course_offset_deg: Interval = Interval(0.0, 0.0)

    def __post_init__(self) -> None:
        require(self.range_m.lo > 0, "range_m", f"must be > 0 (got {self.range_m.lo})")
        require(-90 < self.xi_f_deg.lo and self.xi_f_deg.hi < 90, "xi_f_deg", "must be within (-90, 90)")


LEADER_NAME = "leader"
"""What a follower's ``follows`` names to follow the leader."""


@dataclass(frozen=True)
class FollowerSpec:
    """One follower of a formation: whom it follows, its slot relative to that aircraft, its start."""

    name: str
    follows: str
    """``leader`` or another follower's name: the aircraft its sensor tracks and its slot is relative to."""
    formation: Formation
    """The slot: range, eta_l and xi_f of this follower seen from the aircraft it follows."""
    start: FollowerStart | None = None
    """Its start relative to the aircraft it follows; None: the scenario's ``follower_start``."""

    def __post_init__(self) -> None:
        require(self.name != LEADER_NAME and self.name.isidentifier(), "name",
                f"must be an identifier other than {LEADER_NAME!r} (got {self.name!r})")


SLOT_SEPARATION_MIN_M = 20.0
"""Least distance between any two nominal slots (and the leader): twice the guidance law's
keep-out radius (``GuidanceGains.separation_m`` = 10 m), so no two keep-out spheres overlap when
every aircraft holds its slot."""


def slot_offset_ned(f: Formation) -> np.ndarray:
    """A slot's offset from the aircraft followed in that aircraft's course frame (x along its
    course, y right, z down), m: straight and level, where every course is the same."""
    h = f.range_m * math.cos(f.xi_f_rad)
    return np.array([h * math.cos(f.eta_l_rad), h * math.sin(f.eta_l_rad), f.range_m * math.sin(f.xi_f_rad)])


def _formation_order(followers: tuple[FollowerSpec, ...]) -> tuple[int, ...]:
    """Indices of ``followers`` with every follower after the one it follows; FieldError naming
    the key of a duplicate name, an unknown reference or a cycle."""
    index: dict[str, int] = {}
    for i, f in enumerate(followers):
        require(f.name not in index, f"followers[{i}].name", f"duplicate follower name {f.name!r}")
        index[f.name] = i
    for i, f in enumerate(followers):
        require(f.follows == LEADER_NAME or f.follows in index, f"followers[{i}].follows",
                f"unknown aircraft {f.follows!r} (known: {', '.join([LEADER_NAME, *index])})")
    order: list[int] = []
    placed: set[str] = {LEADER_NAME}
    for i, f in enumerate(followers):
        chain, name = [], f.name
        while name not in placed:  # walk up to a placed aircraft, then place the chain top-down
            if name in chain:
                cycle = " -> ".join([*chain[chain.index(name):], name])
                raise FieldError(f"followers[{i}].follows", f"a cycle: {cycle}")
            chain.append(name)
            name = followers[index[name]].follows
        for name in reversed(chain):
            order.append(index[name])
            placed.add(name)
    return tuple(order)


def nominal_slots_ned(followers: tuple[FollowerSpec, ...]) -> dict[str, np.ndarray]:
    """Every aircraft's nominal position in the leader's frame (x along its course, y right, z
    down, m), composing the slots along the tree; the leader at the origin."""
    positions = {LEADER_NAME: np.zeros(3)}
    for i in _formation_order(followers):
        f = followers[i]
        positions[f.name] = positions[f.follows] + slot_offset_ned(f.formation)
    return positions


def _check_slot_separation(followers: tuple[FollowerSpec, ...]) -> None:
    positions = nominal_slots_ned(followers)
    names = list(positions)
    for j, name in enumerate(names[1:], start=1):
        for other in names[:j]:
            gap = float(np.linalg.norm(positions[name] - positions[other]))
            key = f"followers[{[f.name for f in followers].index(name)}].formation"
            require(gap >= SLOT_SEPARATION_MIN_M, key, f"the slot of {name} is {gap:.1f} m from "
                    f"{other}'s; slots must be at least {SLOT_SEPARATION_MIN_M:g} m apart")


@dataclass(frozen=True)
class Wind:
    north_mps: float = 0.0
    east_mps: float = 0.0
    down_mps: float = 0.0

    @property
    def ned(self) -> np.ndarray:
        return np.array([self.north_mps, self.east_mps, self.down_mps])


@dataclass(frozen=True)
class Scenario:
    name: str
    duration_s: float
    leader: LeaderSpec
    formation: Formation | None = None
    """A pair's set-point (the follower's slot relative to the leader); with ``followers``, absent."""
    follower_start: FollowerStart | None = None
    """A pair's follower start; with ``followers``, the start of those that give none."""
    followers: tuple[FollowerSpec, ...] = ()
    """A formation of several followers, instead of ``formation`` (docs/formations.md)."""
    control_hz: float = 20.0
    sensor: str | SensorProfile = "paper"
    wind: Wind = field(default_factory=Wind)
    settle_by_s: float = 90.0
    steady_window_s: float = 60.0

    def __post_init__(self) -> None:
        require(self.duration_s > 0, "duration_s", f"must be > 0 (got {self.duration_s})")
        require(0 < self.control_hz <= 200, "control_hz", f"must be in (0, 200] (got {self.control_hz})")
        require(0 < self.steady_window_s <= self.duration_s, "steady_window_s",
                f"must be in (0, duration_s={self.duration_s}] (got {self.steady_window_s})")
        require(0 < self.settle_by_s <= self.duration_s, "settle_by_s",
                f"must be in (0, duration_s={self.duration_s}] (got {self.settle_by_s})")
        self._check_followers()
        if isinstance(self.sensor, str):
            try:
                sensor_profile(self.sensor)
            except InputError as err:
                raise FieldError("sensor", err.message) from None

    def _check_followers(self) -> None:
        """A pair (``formation`` + ``follower_start``) or a formation (``followers``): its
        references, cycles and slot separation."""
        if not self.followers:
            require(self.formation is not None, "formation", "missing (or give followers)")
            require(self.follower_start is not None, "follower_start", "missing")
            return
        require(self.formation is None, "formation", "give formation (a pair) or followers, not both")
        for i, f in enumerate(self.followers):
            require(f.start is not None or self.follower_start is not None, f"followers[{i}].start",
                    "missing (and no follower_start to default to)")
        _formation_order(self.followers)
        _check_slot_separation(self.followers)

    @property
    def sensor_profile(self) -> SensorProfile:
        return sensor_profile(self.sensor)

    @property
    def is_formation(self) -> bool:
        """Several followers (a ``followers:`` list), not a pair."""
        return bool(self.followers)

    def slots(self) -> tuple[FollowerSpec, ...]:
        """The followers in flying order (each after the one it follows), every start filled in;
        a pair is one follower named ``follower``."""
        if not self.followers:
            return (FollowerSpec("follower", LEADER_NAME, self.formation, self.follower_start),)
        return tuple(replace(self.followers[i], start=self.followers[i].start or self.follower_start)
                     for i in _formation_order(self.followers))


def require_pair(scenario: Scenario, what: str, source: str = "") -> None:
    """InputError unless ``scenario`` is a pair: ``what`` (a command) flies one follower."""
    if scenario.is_formation:
        raise InputError(f"a formation of {len(scenario.followers)} followers; {what} flies a leader and one "
                         "follower (formations: eval --sim kinematic)", source=source or scenario.name, key="followers")


# ---------------------------------------------------------------------------------------------
# Loading and validation


def scenario_names() -> list[str]:
    """Names of the scenarios shipped in configs/scenarios/."""
    return sorted(p.stem for p in paths.scenarios_dir().glob("*.yaml"))


def scenario_path(name_or_file: str | Path) -> Path:
    p = Path(name_or_file)
    if p.suffix in (".yaml", ".yml") or p.exists():
        return p
    candidate = paths.scenarios_dir() / f"{name_or_file}.yaml"
    if candidate.exists():
        return candidate
    raise InputError(f"unknown scenario (names: {', '.join(scenario_names())}; or give a YAML file)",
                     source=str(name_or_file))


def load_scenario(name_or_file: str | Path, airframe: Airframe | None = None) -> Scenario:
    """Load a shipped scenario by name or any scenario file; validate it against ``airframe`` if given."""
    path = scenario_path(name_or_file)
    scenario = load_yaml(Scenario, path)
    if airframe is not None:
        validate(scenario, airframe, source=str(path))
    return scenario


def _airspeed_grid(interval: Interval) -> np.ndarray:
    return np.linspace(interval.lo, interval.hi, 1 if interval.fixed else 21)


def validate(scenario: Scenario, airframe: Airframe, source: str = "") -> None:
    """Physical checks against the airframe's envelope; raises InputError naming the key.

    Airspeeds must lie in the flight controller's [airspeed_min, airspeed_max]; a turn must
    not need more bank than :meth:`~formation_bridge.physics.airframe.Envelope.bank_limit_rad` gives
    at any airspeed of its interval; climb rates must be within the climb/sink limits.
    """
    env = airframe.envelope
    lo, hi = env.airspeed_min_mps, env.airspeed_max_mps

    def fail(key: str, message: str) -> None:
        raise InputError(message, source=source or scenario.name, key=key)

    def check_airspeed(key: str, interval: Interval) -> None:
        if interval.lo < lo or interval.hi > hi:
            fail(key, f"outside the {airframe.name} envelope [{lo}, {hi}] m/s (got {list(interval)})")

    check_airspeed("leader.start.airspeed_mps", Interval(scenario.leader.start.airspeed_mps,
                                                         scenario.leader.start.airspeed_mps))
    if scenario.follower_start is not None:
        check_airspeed("follower_start.airspeed_mps", scenario.follower_start.airspeed_mps)
    for i, f in enumerate(scenario.followers):
        if f.start is not None:
            check_airspeed(f"followers[{i}].start.airspeed_mps", f.start.airspeed_mps)
    for i, seg in enumerate(scenario.leader.program):
        key = f"leader.program[{i}]"
        check_airspeed(f"{key}.airspeed_mps", seg.airspeed_mps)
        if seg.climb_mps.hi > env.climb_rate_max_mps or -seg.climb_mps.lo > env.sink_rate_max_mps:
            fail(f"{key}.climb_mps", f"outside [-{env.sink_rate_max_mps}, {env.climb_rate_max_mps}] m/s "
                 f"(got {list(seg.climb_mps)})")
        for v in _airspeed_grid(seg.airspeed_mps):
            limit = env.bank_limit_rad(v)
            if seg.turn_radius_m is not None:
                needed = math.atan(v**2 / (G_MPS2 * seg.turn_radius_m.lo))
                if needed > limit + 1e-9:
                    fail(f"{key}.turn_radius_m", f"{seg.turn_radius_m.lo} m at {v:.1f} m/s needs "
                         f"{math.degrees(needed):.1f} deg of bank; the {airframe.name} can bank "
                         f"{math.degrees(limit):.1f} deg (min radius {env.min_turn_radius_m(v):.1f} m)")
            if seg.roll_deg is not None:
                worst = max(abs(seg.roll_deg.lo), abs(seg.roll_deg.hi))
                if math.radians(worst) > limit + 1e-9:
                    fail(f"{key}.roll_deg", f"{worst} deg at {v:.1f} m/s exceeds the bank limit "
                         f"{math.degrees(limit):.1f} deg of the {airframe.name}")


# ---------------------------------------------------------------------------------------------
# The leader's programme, concrete and batched


class ConcreteSegment(NamedTuple):
    """One programme segment with every interval sampled (SI units, radians)."""

    duration_s: float
    airspeed_mps: float
    roll_rad: float
    """Commanded bank, + right."""
    climb_mps: float


def sample_program(scenario: Scenario, rng: np.random.Generator) -> list[ConcreteSegment]:
    """Draw one concrete programme. Intervals are sampled in file order; fixed values draw nothing."""
    out = []
    for seg in scenario.leader.program:
        airspeed = float(seg.airspeed_mps.sample(rng))
        if seg.turn_radius_m is not None:
            radius = float(seg.turn_radius_m.sample(rng))
            sign = 1.0 if seg.direction == "right" else -1.0
            roll = sign * math.atan(airspeed**2 / (G_MPS2 * radius))
        elif seg.roll_deg is not None:
            roll = math.radians(float(seg.roll_deg.sample(rng)))
        else:
            roll = 0.0
        if seg.duration_s is not None:
            duration = float(seg.duration_s.sample(rng))
        else:
            # heading change / course rate of the coordinated turn, chi_dot = g tan(phi) / V
            change = math.radians(float(seg.heading_change_deg.sample(rng)))
            duration = change * airspeed / (G_MPS2 * abs(math.tan(roll)))
        climb = float(seg.climb_mps.sample(rng))
        out.append(ConcreteSegment(duration, airspeed, roll, climb))
    return out


class LeaderCommands(NamedTuple):
    """The leader guidance law's output, per world (N,)."""

    airspeed_mps: np.ndarray
    roll_rad: np.ndarray
    climb_mps: np.ndarray


class ProgramTable:
    """Many concrete programmes as padded (N, S) arrays, repeated until the episode ends.

    :meth:`commands` is the leader guidance law: a lookup of the segment active at time t.
    It caches each world's current segment, so the common step (no segment boundary crossed)
    costs two comparisons instead of an (N, S) search.
    """

    def __init__(self, programs: list[list[ConcreteSegment]], max_segments: int | None = None) -> None:
        n = len(programs)
        s = max_segments or max(len(p) for p in programs)
        self.end_s = np.full((n, s), np.inf)
        self.airspeed_mps = np.zeros((n, s))
        self.roll_rad = np.zeros((n, s))
        self.climb_mps = np.zeros((n, s))
        self.cycle_s = np.full(n, np.inf)
        self.n_segments = np.ones(n, dtype=np.int64)
        self._valid_from = np.full(n, np.inf)  # cache: world i's commands hold for t in [from, until)
        self._valid_until = np.full(n, -np.inf)
        self._cache = LeaderCommands(np.zeros(n), np.zeros(n), np.zeros(n))
        for i, prog in enumerate(programs):
            self.set_world(i, prog)

    def set_world(self, i: int, program: list[ConcreteSegment]) -> None:
        """Replace world i's programme (used on reset)."""
        s = self.end_s.shape[1]
        if len(program) > s:
            raise ValueError(f"programme of {len(program)} segments does not fit a table of {s}")
        arr = np.array(program, dtype=float).reshape(-1, 4)
        k = len(program)
        self.end_s[i] = np.inf
        self.end_s[i, :k] = np.cumsum(arr[:, 0])
        # Padding repeats the last segment so an index past the end reads valid commands.
        for table, column in ((self.airspeed_mps, 1), (self.roll_rad, 2), (self.climb_mps, 3)):
            table[i] = arr[-1, column]
            table[i, :k] = arr[:, column]
        self.cycle_s[i] = self.end_s[i, k - 1]
        self.n_segments[i] = k
        self._valid_from[i], self._valid_until[i] = np.inf, -np.inf

    def lookup(self, t_s: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For worlds ``rows`` at absolute times t_s (same shape): segment index, and the
        absolute times [from, until) during which that segment stays active."""
        end_s, cycle_s = self.end_s[rows], self.cycle_s[rows]
        cycles = np.floor(t_s / cycle_s)
        tm = t_s - cycles * cycle_s
        idx = np.minimum((tm[:, None] >= end_s).sum(axis=1), end_s.shape[1] - 1)
        k = np.arange(len(rows))
        start = np.where(idx > 0, end_s[k, np.maximum(idx - 1, 0)], 0.0)
        base = cycles * cycle_s
        return idx, base + start, base + end_s[k, idx]

    def upcoming(self, t_s: np.ndarray) -> tuple[np.ndarray, LeaderCommands]:
        """The leader's intent at time t_s (N,) of each world: the time (s) until its current segment
        ends, and the commands of the segment that follows (the programme repeats: after the last
        segment comes the first)."""
        t_s = np.asarray(t_s, dtype=float)
        rows = np.arange(len(t_s))
        idx, _, until = self.lookup(t_s, rows)
        nxt = (idx + 1) % self.n_segments
        return until - t_s, LeaderCommands(self.airspeed_mps[rows, nxt], self.roll_rad[rows, nxt],
                                           self.climb_mps[rows, nxt])

    def commands(self, t_s: np.ndarray) -> LeaderCommands:
        """Leader guidance: the commands of the segment active at time t_s (N,) of each world."""
        t_s = np.asarray(t_s, dtype=float)
        stale = (t_s < self._valid_from) | (t_s >= self._valid_until)
        if stale.any():
            rows = np.nonzero(stale)[0]
            idx, start, until = self.lookup(t_s[rows], rows)
            self._valid_from[rows], self._valid_until[rows] = start, until
            self._cache.airspeed_mps[rows] = self.airspeed_mps[rows, idx]
            self._cache.roll_rad[rows] = self.roll_rad[rows, idx]
            self._cache.climb_mps[rows] = self.climb_mps[rows, idx]
        return LeaderCommands(self._cache.airspeed_mps.copy(), self._cache.roll_rad.copy(),
                              self._cache.climb_mps.copy())


# ---------------------------------------------------------------------------------------------
# Random scenarios for training


def random_scenario(
    rng: np.random.Generator,
    airframe: Airframe,
    *,
    duration_s: float = 120.0,
    base: Scenario | None = None,
    name: str = "random",
) -> Scenario:
    """A random smooth leader manoeuvre inside the airframe's envelope, for training.

    Segments of 8-40 s: straight, constant-radius turns either way (radius from 1.3x the
    tightest allowed to 800 m), with airspeed steps and climbs/descents of up to 2 m/s.
    Formation, follower start, sensor and wind come from ``base`` (default: circle_paper).
    """
    env = airframe.envelope
    base = base or load_scenario("circle_paper")
    v_lo = max(env.airspeed_min_mps + 1.0, 0.85 * base.leader.start.airspeed_mps)
    v_hi = min(env.airspeed_max_mps - 3.0, 1.15 * base.leader.start.airspeed_mps)
    segments = []
    elapsed = 0.0
    while elapsed < duration_s:
        seg_duration = float(rng.uniform(8.0, 40.0))
        airspeed = float(rng.uniform(v_lo, v_hi))
        climb = float(rng.choice([0.0, 0.0, rng.uniform(-2.0, 2.0)]))
        kind = rng.integers(3)
        if kind == 0:
            seg = Segment(airspeed_mps=Interval(airspeed, airspeed), duration_s=Interval(seg_duration, seg_duration),
                          climb_mps=Interval(climb, climb))
        else:
            r_min = 1.3 * max(env.min_turn_radius_m(v) for v in _airspeed_grid(Interval(v_lo, v_hi)))
            radius = float(np.exp(rng.uniform(np.log(r_min), np.log(max(800.0, 2 * r_min)))))
            seg = Segment(airspeed_mps=Interval(airspeed, airspeed), duration_s=Interval(seg_duration, seg_duration),
                          turn_radius_m=Interval(radius, radius), direction="right" if kind == 1 else "left",
                          climb_mps=Interval(climb, climb))
        segments.append(seg)
        elapsed += seg_duration
    leader = LeaderSpec(start=replace(base.leader.start, course_deg=Interval(0.0, 360.0)),
                        program=tuple(segments))
    return replace(base, name=name, duration_s=duration_s, leader=leader,
                   settle_by_s=min(base.settle_by_s, duration_s), steady_window_s=min(base.steady_window_s, duration_s))
