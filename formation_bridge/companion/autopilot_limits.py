"""The autopilot's own limits, read by PARAM_REQUEST_READ, intersected with our airframe's.

What the bridge may ask of an ArduPlane is bounded twice: by our airframe's envelope
(``aircraft/*/airframe.yaml``) and by the autopilot's parameters. ArduPlane answers a
GUIDED_CHANGE_SPEED outside ``AIRSPEED_MIN``..``AIRSPEED_MAX`` with FAILED (4.7,
``ArduPlane/mode_guided.cpp`` ``handle_change_airspeed``; DENIED on 4.4-4.6), clamps a forced roll
to ``ROLL_LIMIT_DEG`` and limits TECS's height-demand rate to ``TECS_CLMB_MAX`` / ``TECS_SINK_MAX``
(``libraries/AP_TECS/AP_TECS.cpp``). The bridge flies inside the intersection; each limit says
where its value came from (:class:`Limit`).

Parameter names (:data:`LIMIT_PARAMS`): ArduPlane 4.5+ first, then the 4.4 name where it differs
(``ARSPD_FBW_MIN``, ``LIM_ROLL_CD`` in centi-degrees...). ArduPilot does not answer a request for
a name it does not know (``GCS_Param.cpp``), so both names are asked for and whichever answers
counts (the 4.5+ one if both do).

``TECS_SPDWEIGHT`` is read too: it sets how TECS trades height for speed when the speed demand is
not met (:func:`tecs_height_for_speed_m`).

Pure functions and typed values only: the bridge core (:mod:`formation_bridge.companion.bridge`) sends the
requests and feeds the answers in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from formation_bridge.physics.airframe import Envelope

GRAVITY_MPS2 = 9.80665
AIRFRAME = "airframe"
"""The source of a limit the autopilot did not report (or reported wider than ours)."""


class ParamName(NamedTuple):
    name: str
    scale: float
    """Multiplies the parameter's value into the limit's unit (centi-degrees -> degrees: 0.01)."""


LIMIT_PARAMS: dict[str, tuple[ParamName, ...]] = {
    "tecs_speed_weight": (ParamName("TECS_SPDWEIGHT", 1.0),),
    "airspeed_min_mps": (ParamName("AIRSPEED_MIN", 1.0), ParamName("ARSPD_FBW_MIN", 1.0)),
    "airspeed_max_mps": (ParamName("AIRSPEED_MAX", 1.0), ParamName("ARSPD_FBW_MAX", 1.0)),
    "roll_limit_deg": (ParamName("ROLL_LIMIT_DEG", 1.0), ParamName("LIM_ROLL_CD", 0.01)),
    "pitch_max_deg": (ParamName("PTCH_LIM_MAX_DEG", 1.0), ParamName("LIM_PITCH_MAX", 0.01)),
    "pitch_min_deg": (ParamName("PTCH_LIM_MIN_DEG", 1.0), ParamName("LIM_PITCH_MIN", 0.01)),
    "climb_max_mps": (ParamName("TECS_CLMB_MAX", 1.0),),
    "sink_max_mps": (ParamName("TECS_SINK_MAX", 1.0),),
}
"""Each limit's parameters, the preferred (4.5+) name first. TECS_SPDWEIGHT first: asked first,
it is answered before the limits are settled (it is optional: an autopilot without TECS has none)."""

OPTIONAL_LIMITS = frozenset({"tecs_speed_weight"})
"""Limits the bridge does not wait for: without them it flies as without them."""

REQUESTED_PARAMS: tuple[str, ...] = tuple(p.name for names in LIMIT_PARAMS.values() for p in names)


class Limit(NamedTuple):
    value: float
    source: str
    """The parameter it came from (``AIRSPEED_MAX``), or :data:`AIRFRAME`."""


@dataclass(frozen=True)
class FlightLimits:
    """The limits the bridge flies inside: the intersection of the autopilot's and our airframe's."""

    airspeed_min_mps: Limit
    airspeed_max_mps: Limit
    roll_limit_deg: Limit
    pitch_max_deg: Limit
    pitch_min_deg: Limit
    climb_max_mps: Limit
    sink_max_mps: Limit
    tecs_speed_weight: Limit | None
    """TECS_SPDWEIGHT (None: not an ArduPilot TECS, or not reported): see :func:`tecs_height_for_speed_m`."""

    @property
    def roll_limit_rad(self) -> float:
        return math.radians(self.roll_limit_deg.value)

    def as_record(self) -> dict[str, dict[str, float | str]]:
        """``{limit: {"value": ..., "source": ...}}`` for summary.json (None-valued limits left out)."""
        return {name: {"value": lim.value, "source": lim.source}
                for name, lim in self.__dict__.items() if lim is not None}

    def describe(self) -> str:
        """One line naming each limit and its source, for the human summary."""
        def one(lim: Limit, unit: str) -> str:
            return f"{lim.value:g}{unit} ({lim.source})"

        return (f"airspeed {one(self.airspeed_min_mps, '')}..{one(self.airspeed_max_mps, ' m/s')}, "
                f"roll {one(self.roll_limit_deg, ' deg')}, pitch {one(self.pitch_min_deg, '')}.."
                f"{one(self.pitch_max_deg, ' deg')}, climb {one(self.climb_max_mps, ' m/s')}, "
                f"sink {one(self.sink_max_mps, ' m/s')}")


def airframe_limits(env: Envelope) -> FlightLimits:
    """Our airframe's limits alone (the autopilot reported none)."""
    return FlightLimits(Limit(env.airspeed_min_mps, AIRFRAME), Limit(env.airspeed_max_mps, AIRFRAME),
                        Limit(env.roll_limit_deg, AIRFRAME), Limit(25.0, AIRFRAME), Limit(-25.0, AIRFRAME),
                        Limit(env.climb_rate_max_mps, AIRFRAME), Limit(env.sink_rate_max_mps, AIRFRAME), None)


def reported_value(limit: str, params: dict[str, float]) -> Limit | None:
    """The autopilot's value of one limit from the parameters it answered (None: none answered)."""
    for p in LIMIT_PARAMS[limit]:
        value = params.get(p.name)
        if value is not None and math.isfinite(value):
            return Limit(value * p.scale, p.name)
    return None


def flight_limits(env: Envelope, params: dict[str, float]) -> FlightLimits:
    """The intersection of the autopilot's reported limits (``params``: name -> value as answered)
    and the airframe's: the narrower bound wins and names its source (the parameter, when they
    agree). A reported range that does not overlap ours (AIRSPEED_MAX below our minimum) keeps ours:
    flying outside our airframe's envelope is never the way into the autopilot's."""
    own = airframe_limits(env)

    def tighter(name: str, upper: bool) -> Limit:
        mine = getattr(own, name)
        theirs = reported_value(name, params)
        if theirs is None:
            return mine
        if upper:
            return theirs if 0 < theirs.value <= mine.value else mine
        return theirs if theirs.value >= mine.value else mine

    lo, hi = tighter("airspeed_min_mps", False), tighter("airspeed_max_mps", True)
    if not lo.value < hi.value:
        lo, hi = own.airspeed_min_mps, own.airspeed_max_mps
    pitch_min = reported_value("pitch_min_deg", params)  # negative: the larger (less nose-down) is tighter
    pitch_min = pitch_min if pitch_min is not None and pitch_min.value >= own.pitch_min_deg.value else \
        own.pitch_min_deg
    weight = reported_value("tecs_speed_weight", params)
    return FlightLimits(lo, hi, tighter("roll_limit_deg", True), tighter("pitch_max_deg", True), pitch_min,
                        tighter("climb_max_mps", True), tighter("sink_max_mps", True), weight)


def tecs_height_for_speed_m(weight: float, airspeed_demand_mps: float, airspeed_mps: float) -> float:
    """How far below its height demand ArduPlane's TECS settles while its airspeed is short of the
    demand, m (negative: above, while faster than the demand).

    TECS's pitch loop drives the specific energy balance SEB = w_h g h - w_v V^2 / 2 to its demand
    (``AP_TECS::_update_pitch``: w_v = min(TECS_SPDWEIGHT, 1), w_h = min(2 - TECS_SPDWEIGHT, 1)),
    so with the throttle unable to close the total-energy error (a speed not reached) the height
    error settles at (w_v / w_h) (V_dem^2 - V^2) / (2 g): with the default weight 1, 28.2 m/s
    demanded and 26.3 m/s flown give 5.3 m of height traded for speed. The bridge raises its
    altitude demand by this much so the formation's height holds (the weight 2 of TECS's
    underspeed mode gives up height control altogether: capped by the caller)."""
    w_v, w_h = min(max(weight, 0.0), 1.0), min(max(2.0 - weight, 0.0), 1.0)
    if w_h <= 0.0:
        return math.inf if airspeed_demand_mps > airspeed_mps else -math.inf
    return (w_v / w_h) * (airspeed_demand_mps ** 2 - airspeed_mps ** 2) / (2.0 * GRAVITY_MPS2)


def speed_refusal(airspeed_mps: float, params: dict[str, float]) -> str:
    """Why an autopilot refused a speed change, if the value is the cause: outside its reported
    AIRSPEED_MIN..MAX (``params``: what it answered). '' when the value is inside them (then the
    mode is the cause, ArduPlane's other FAILED), and '' when they were never reported (the cause is
    then not known to be the value)."""
    lo, hi = reported_value("airspeed_min_mps", params), reported_value("airspeed_max_mps", params)
    if lo is None or hi is None or lo.value <= airspeed_mps <= hi.value:
        return ""
    return f"airspeed {airspeed_mps:.1f} outside {lo.source}..{hi.source} {lo.value:g}..{hi.value:g}"


__all__ = ["AIRFRAME", "FlightLimits", "LIMIT_PARAMS", "Limit", "OPTIONAL_LIMITS", "REQUESTED_PARAMS",
           "airframe_limits", "flight_limits", "reported_value", "speed_refusal", "tecs_height_for_speed_m"]
