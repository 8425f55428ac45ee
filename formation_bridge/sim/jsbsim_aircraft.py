"""JSBSim 6-DOF twin: the only module that imports jsbsim.

One :class:`JSBSimAircraft` is one aircraft with lifecycle state (a JSBSim ``FGFDMExec``).
Every :meth:`JSBSimAircraft.reset` builds a *fresh* instance, because JSBSim's own
``reset_to_initial_conditions`` is not bitwise reproducible (two resets of one instance differ)
while fresh instances are, across instances and processes.

Frames and units
----------------
- Shared frame: local North-East-Down (NED), metres, tangent to the WGS-84 ellipsoid at a
  fixed reference origin (:class:`NedOrigin`, geodetic lat/lon/alt) that every aircraft of a
  run shares. Positions come from JSBSim's ECEF position (``position/ecef-*``), never from
  ``position/from-start-*`` (which has a per-instance origin).
- Velocities: inertial (Earth-relative) velocity from JSBSim's ECEF velocity rotated into the
  shared NED axes; air-relative velocity = inertial velocity - wind (uniform wind).
- Angles in radians; body rates in rad/s about body axes (x forward, y right, z down).
- The terrain is flat at the origin's altitude.

Safety of the command path
--------------------------
JSBSim does not clip throttle and one NaN command poisons the whole state irrecoverably. So
:meth:`JSBSimAircraft.step` rejects a non-finite command *before* anything is written (the
episode ends with reason ``"nan_command"``) and clips every command to its range.

Episode end (``ended`` / ``end_reason``): ``"nan_command"``, ``"nan_state"``, ``"ground"``
(any contact point touches the terrain), ``"stall"`` (alpha above the stall angle, or
airspeed below the stall speed, for longer than ``EndLimits.stall_persist_s``).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from formation_bridge import paths
from formation_bridge.errors import InputError
from formation_bridge.sim.autopilot import Measurements, SurfaceCmds  # noqa: F401  (re-exported)

os.environ.setdefault("JSBSIM_DEBUG", "0")

import jsbsim  # noqa: E402  (after JSBSIM_DEBUG: it is read when the library loads)

jsbsim.set_logger(jsbsim.DefaultLogger(jsbsim.LogLevel.ERROR))

FT_M = 0.3048
"""Metres per foot."""
G_MPS2 = 9.80665

# --------------------------------------------------------------------------------------------
# Property catalogue: every JSBSim property string used by formation_bridge, units in the names.
# --------------------------------------------------------------------------------------------

# Commands (written). Surfaces are normalised to [-1, 1], throttle to [0, 1].
AILERON_CMD_NORM = "fcs/aileron-cmd-norm"
"""Aileron command, [-1, 1], + rolls right."""
ELEVATOR_CMD_NORM = "fcs/elevator-cmd-norm"
"""Elevator command, [-1, 1], + pitches nose down."""
RUDDER_CMD_NORM = "fcs/rudder-cmd-norm"
"""Rudder command, [-1, 1], + yaws nose left (JSBSim / trailing-edge-left convention)."""
THROTTLE_CMD_NORM = "fcs/throttle-cmd-norm"
"""Throttle command, [0, 1]. NOT clipped by JSBSim: clipped here."""
ENGINES_RUNNING = "propulsion/set-running"
"""-1 starts every JSBSim engine (models that have them)."""

# Wind (written), NED axes, ft/s.
WIND_NORTH_FPS = "atmosphere/wind-north-fps"
WIND_EAST_FPS = "atmosphere/wind-east-fps"
WIND_DOWN_FPS = "atmosphere/wind-down-fps"

# Initial conditions (written before run_ic).
IC_LAT_GEOD_RAD = "ic/lat-geod-rad"
IC_LONG_GC_RAD = "ic/long-gc-rad"
IC_H_SL_FT = "ic/h-sl-ft"
IC_TERRAIN_ELEVATION_FT = "ic/terrain-elevation-ft"
IC_PSI_TRUE_RAD = "ic/psi-true-rad"
IC_THETA_RAD = "ic/theta-rad"
IC_PHI_RAD = "ic/phi-rad"
IC_U_FPS = "ic/u-fps"
"""Earth-relative velocity along body x, ft/s (likewise v, w)."""
IC_V_FPS = "ic/v-fps"
IC_W_FPS = "ic/w-fps"
IC_P_RAD_SEC = "ic/p-rad_sec"
IC_Q_RAD_SEC = "ic/q-rad_sec"
IC_R_RAD_SEC = "ic/r-rad_sec"

# State (read).
ECEF_X_FT = "position/ecef-x-ft"
ECEF_Y_FT = "position/ecef-y-ft"
ECEF_Z_FT = "position/ecef-z-ft"
V_ECEF_X_FPS = "velocities/ecef-x-fps"
V_ECEF_Y_FPS = "velocities/ecef-y-fps"
V_ECEF_Z_FPS = "velocities/ecef-z-fps"
V_DOWN_FPS = "velocities/v-down-fps"
"""Inertial down velocity in the aircraft's local NED, ft/s."""
H_SL_M = "position/h-sl-meters"
"""Altitude above sea level (the WGS-84 ellipsoid), m."""
H_AGL_FT = "position/h-agl-ft"
VTRUE_FPS = "velocities/vtrue-fps"
"""True airspeed, ft/s."""
PHI_RAD = "attitude/phi-rad"
THETA_RAD = "attitude/theta-rad"
PSI_RAD = "attitude/psi-rad"
P_RAD_SEC = "velocities/p-rad_sec"
Q_RAD_SEC = "velocities/q-rad_sec"
R_RAD_SEC = "velocities/r-rad_sec"
ALPHA_RAD = "aero/alpha-rad"
BETA_RAD = "aero/beta-rad"
GAMMA_RAD = "flight-path/gamma-rad"
NY_NORM = "accelerations/Ny"
"""Lateral specific force at the CG in g (what an IMU's y accelerometer measures), + right."""
QBAR_PSF = "aero/qbar-psf"
FWZ_AERO_LBS = "forces/fwz-aero-lbs"
"""Aerodynamic lift (JSBSim's wind-axis 'z' force component), lbf, + up for the aircraft."""
WING_AREA_SQFT = "metrics/Sw-sqft"
WEIGHT_LBS = "inertia/weight-lbs"
RHO_SLUGS_FT3 = "atmosphere/rho-slugs_ft3"
GEAR_WOW = "gear/wow"
SIM_TIME_S = "simulation/sim-time-sec"
GEAR_WOW_FMT = "gear/unit[{}]/WOW"
"""Weight-on-wheels of landing-gear contact i (BOGEY)."""
CONTACT_WOW_FMT = "contact/unit[{}]/WOW"
"""Weight-on-wheels of structure contact i (STRUCTURE points share the gear numbering)."""
GEAR_COUNT = "gear/num-units"

_SLUG_FT3_TO_KG_M3 = 515.378818
_LBS_TO_N = 4.4482216152605


# --------------------------------------------------------------------------------------------
# WGS-84 geodesy for the shared NED frame (JSBSim's ellipsoid is WGS-84 too).
# --------------------------------------------------------------------------------------------

WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)


def geodetic_to_ecef(lat_rad: float, lon_rad: float, h_m: float) -> np.ndarray:
    """WGS-84 geodetic (rad, rad, m above the ellipsoid) -> ECEF position (m), shape (3,)."""
    s, c = math.sin(lat_rad), math.cos(lat_rad)
    n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s * s)
    return np.array([(n + h_m) * c * math.cos(lon_rad), (n + h_m) * c * math.sin(lon_rad),
                     (n * (1.0 - WGS84_E2) + h_m) * s])


def ecef_to_geodetic(ecef_m: np.ndarray) -> tuple[float, float, float]:
    """ECEF (m) -> WGS-84 geodetic (lat rad, lon rad, h m); fixed-point iteration to < 1e-9 m."""
    x, y, z = (float(v) for v in ecef_m)
    lon = math.atan2(y, x)
    rho = math.hypot(x, y)
    lat = math.atan2(z, rho * (1.0 - WGS84_E2))
    h = 0.0
    for _ in range(10):
        s = math.sin(lat)
        n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s * s)
        h = rho / math.cos(lat) - n
        lat = math.atan2(z, rho * (1.0 - WGS84_E2 * n / (n + h)))
    return lat, lon, h


def ecef_to_ned_rotation(lat_rad: float, lon_rad: float) -> np.ndarray:
    """Rotation matrix R (3x3) with ned = R @ ecef_vector at geodetic (lat, lon)."""
    sl, cl = math.sin(lat_rad), math.cos(lat_rad)
    so, co = math.sin(lon_rad), math.cos(lon_rad)
    return np.array([[-sl * co, -sl * so, cl],
                     [-so, co, 0.0],
                     [-cl * co, -cl * so, -sl]])


@dataclass(frozen=True)
class NedOrigin:
    """Reference origin of the shared NED frame; also where the (flat) terrain is."""

    lat_deg: float = 47.0
    lon_deg: float = 8.0
    alt_m: float = 0.0
    """Altitude of the origin above the WGS-84 ellipsoid, m (= terrain elevation)."""
    ecef_m: np.ndarray = field(init=False, repr=False, compare=False)
    rotation: np.ndarray = field(init=False, repr=False, compare=False)
    """ECEF -> NED rotation at the origin."""

    def __post_init__(self) -> None:
        lat, lon = math.radians(self.lat_deg), math.radians(self.lon_deg)
        object.__setattr__(self, "ecef_m", geodetic_to_ecef(lat, lon, self.alt_m))
        object.__setattr__(self, "rotation", ecef_to_ned_rotation(lat, lon))

    def ned_from_ecef(self, ecef_m: np.ndarray) -> np.ndarray:
        """ECEF position (m) -> shared NED position (m)."""
        return self.rotation @ (np.asarray(ecef_m, dtype=float) - self.ecef_m)

    def ecef_from_ned(self, ned_m: np.ndarray) -> np.ndarray:
        """Shared NED position (m) -> ECEF position (m)."""
        return self.ecef_m + self.rotation.T @ np.asarray(ned_m, dtype=float)


DEFAULT_ORIGIN = NedOrigin()


# --------------------------------------------------------------------------------------------
# Values in and out (SurfaceCmds and Measurements live in the jsbsim-free autopilot module).
# --------------------------------------------------------------------------------------------




class InitialState(NamedTuple):
    """Where and how an aircraft starts (air-relative quantities, shared NED frame)."""

    position_ned_m: tuple[float, float, float]
    airspeed_mps: float
    heading_rad: float = 0.0
    """True heading psi, rad from north, + clockwise from above."""
    gamma_rad: float = 0.0
    """Flight-path angle, rad, + climbing."""
    roll_rad: float = 0.0
    alpha_rad: float = 0.0
    """Initial angle of attack (a trim guess shortens the settle period)."""


class AircraftState(NamedTuple):
    """Simulator truth. Arrays are fresh copies, shape (3,), in the shared NED frame."""

    t_s: float
    position_ned_m: np.ndarray
    velocity_ned_mps: np.ndarray
    """Inertial (Earth-relative) velocity, m/s."""
    air_velocity_ned_mps: np.ndarray
    """Velocity relative to the air mass (inertial - wind), m/s."""
    airspeed_mps: float
    phi_rad: float
    theta_rad: float
    psi_rad: float
    """Heading in [0, 2 pi)."""
    p_rad_s: float
    q_rad_s: float
    r_rad_s: float
    alpha_rad: float
    beta_rad: float
    gamma_rad: float
    altitude_m: float
    """Altitude above the WGS-84 ellipsoid, m."""
    ended: bool
    end_reason: str


@dataclass(frozen=True)
class EndLimits:
    """When an episode ends besides NaN and ground contact."""

    alpha_stall_rad: float | None = None
    """Stall when alpha exceeds this (rad) for stall_persist_s; None: no alpha check."""
    stall_mps: float | None = None
    """Stall when airspeed is below this (m/s) for stall_persist_s; None: no check."""
    stall_persist_s: float = 0.5
    ground: bool = True


class ModelSpec(NamedTuple):
    """A JSBSim model on disk: ``<aircraft_path>/<name>/<name>.xml``."""

    name: str
    model_dir: Path
    aircraft_path: Path
    engine_path: Path
    systems_path: Path


def resolve_model(name_or_dir: str | Path | None = None) -> ModelSpec:
    """Find a JSBSim model: a name in the project's ``aircraft/`` folder, or any model directory.

    A model directory ``D`` holds ``D/<basename(D)>.xml``; engines and systems are looked up in
    ``D/../../engine`` and ``D/../../systems`` (a JSBSim root) if those exist, else in ``D``.
    Raises :class:`InputError` naming what is missing.
    """
    if name_or_dir is None:
        name_or_dir = "aerosonde"
    p = Path(name_or_dir).expanduser()
    if not p.is_dir():
        candidate = paths.aircraft_dir() / str(name_or_dir)
        if not candidate.is_dir():
            folder = paths.aircraft_dir()
            known = ", ".join(sorted(d.name for d in folder.iterdir() if d.is_dir())) if folder.is_dir() else ""
            raise InputError(f"no such aircraft or directory (known: {known or 'none'})", source=str(name_or_dir))
        p = candidate
    p = p.resolve()
    xml = p / f"{p.name}.xml"
    if not xml.is_file():
        raise InputError(f"not a JSBSim model directory: no {p.name}.xml in it", source=str(p))
    root = p.parent.parent
    engine = root / "engine" if (root / "engine").is_dir() else p
    systems = root / "systems" if (root / "systems").is_dir() else p
    return ModelSpec(p.name, p, p.parent, engine, systems)


def _new_fdm(spec: ModelSpec, dt_s: float) -> jsbsim.FGFDMExec:
    fdm = jsbsim.FGFDMExec(None)
    fdm.set_debug_level(0)
    fdm.set_aircraft_path(str(spec.aircraft_path))
    fdm.set_engine_path(str(spec.engine_path))
    fdm.set_systems_path(str(spec.systems_path))
    fdm.set_dt(dt_s)
    try:
        ok = fdm.load_model(spec.name)
    except Exception as err:  # JSBSim raises its own exception types for malformed XML
        raise InputError(f"JSBSim cannot load the model ({err})", source=str(spec.model_dir)) from None
    if not ok:
        raise InputError("JSBSim cannot load the model", source=str(spec.model_dir))
    return fdm


def euler_to_dcm(phi_rad: float, theta_rad: float, psi_rad: float) -> np.ndarray:
    """Direction-cosine matrix C (3x3) with body = C @ ned (3-2-1 Euler angles)."""
    sf, cf = math.sin(phi_rad), math.cos(phi_rad)
    st, ct = math.sin(theta_rad), math.cos(theta_rad)
    sp, cp = math.sin(psi_rad), math.cos(psi_rad)
    return np.array([[ct * cp, ct * sp, -st],
                     [sf * st * cp - cf * sp, sf * st * sp + cf * cp, sf * ct],
                     [cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct]])


def _initial_body_velocity(initial: InitialState, wind_ned_mps: np.ndarray
                           ) -> tuple[float, float, float, np.ndarray]:
    """(phi, theta, psi, Earth-relative body velocity m/s) for an initial state at zero sideslip.

    The air-relative body velocity is V (cos alpha, 0, sin alpha); theta is chosen so that the
    flight-path angle is gamma at bank phi: sin(gamma) = cos(a) sin(theta) - cos(phi) sin(a) cos(theta).
    """
    v, a, phi, psi = initial.airspeed_mps, initial.alpha_rad, initial.roll_rad, initial.heading_rad
    big_a, big_b = math.cos(a), math.cos(phi) * math.sin(a)
    norm = math.hypot(big_a, big_b)
    theta = math.atan2(big_b, big_a) + math.asin(max(-1.0, min(1.0, math.sin(initial.gamma_rad) / norm)))
    air_body = np.array([v * math.cos(a), 0.0, v * math.sin(a)])
    return phi, theta, psi, air_body + euler_to_dcm(phi, theta, psi) @ wind_ned_mps


def _contact_properties(fdm: jsbsim.FGFDMExec) -> tuple[str, ...]:
    """The WOW property of every contact point of a loaded model."""
    props = []
    for i in range(int(fdm[GEAR_COUNT])):
        for fmt in (GEAR_WOW_FMT, CONTACT_WOW_FMT):
            name = fmt.format(i)
            if fdm.get_property_manager().hasNode(name):
                props.append(name)
                break
    return tuple(props)


_STATE_PROPERTIES = (ECEF_X_FT, ECEF_Y_FT, ECEF_Z_FT, V_ECEF_X_FPS, V_ECEF_Y_FPS, V_ECEF_Z_FPS, PSI_RAD, VTRUE_FPS,
                     PHI_RAD, THETA_RAD, P_RAD_SEC, Q_RAD_SEC, R_RAD_SEC, ALPHA_RAD, BETA_RAD, GAMMA_RAD, H_SL_M)
"""What :meth:`JSBSimAircraft.state` reads, in its order (property nodes, read once per call)."""


class JSBSimAircraft:
    """One JSBSim aircraft in the shared NED frame.

    ``JSBSimAircraft(model, dt_s=1/120, origin=NedOrigin(...), limits=EndLimits(...))``; then
    ``reset(InitialState(...))``, ``step(SurfaceCmds(...))`` repeatedly, ``measure()`` for the
    flight controller and ``state()`` for the truth.
    """

    def __init__(self, model: str | Path | None = None, *, dt_s: float = 1.0 / 120.0,
                 origin: NedOrigin = DEFAULT_ORIGIN, limits: EndLimits = EndLimits()) -> None:
        if not (math.isfinite(dt_s) and 0 < dt_s <= 0.1):
            raise InputError(f"physics step must be in (0, 0.1] s (got {dt_s})", key="dt_s")
        self.spec = resolve_model(model)
        self.dt_s = float(dt_s)
        self.origin = origin
        self.limits = limits
        self._fdm: jsbsim.FGFDMExec | None = None
        self._wind_ned_mps = np.zeros(3)
        self._contact_props: tuple[str, ...] = ()
        self._cmd_setters: tuple = ()
        self._meas_getters: tuple = ()
        self._check_getters: tuple = ()
        self._state_getters: tuple = ()
        self._state_memo: AircraftState | None = None
        """The truth at the current physics step (:meth:`state` hands out copies of it)."""
        self._stall_s = 0.0
        self.ended = False
        self.end_reason = ""
        self.steps = 0

    # -- lifecycle ---------------------------------------------------------------------------

    def reset(self, initial: InitialState, wind_ned_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
              ) -> AircraftState:
        """Start a new episode on a fresh JSBSim instance (bitwise reproducible)."""
        values = [*initial.position_ned_m, initial.airspeed_mps, initial.heading_rad, initial.gamma_rad,
                  initial.roll_rad, initial.alpha_rad, *wind_ned_mps]
        if not all(math.isfinite(float(v)) for v in values):
            raise InputError(f"initial state and wind must be finite (got {initial}, wind {wind_ned_mps})")
        fdm = _new_fdm(self.spec, self.dt_s)
        lat, lon, h = ecef_to_geodetic(self.origin.ecef_from_ned(np.asarray(initial.position_ned_m, float)))
        wind = np.asarray(wind_ned_mps, dtype=float)
        phi, theta, psi, uvw = _initial_body_velocity(initial, wind)
        fdm[IC_TERRAIN_ELEVATION_FT] = self.origin.alt_m / FT_M
        fdm[IC_LAT_GEOD_RAD] = lat
        fdm[IC_LONG_GC_RAD] = lon
        fdm[IC_H_SL_FT] = h / FT_M
        # Attitude, then the Earth-relative body velocity: JSBSim's own wind-IC handling
        # reinterprets ic/vt-fps depending on the order of writes, and run_ic() zeroes the
        # atmosphere's wind, so the wind is written after run_ic() below.
        fdm[IC_PHI_RAD] = phi
        fdm[IC_THETA_RAD] = theta
        fdm[IC_PSI_TRUE_RAD] = psi
        fdm[IC_U_FPS], fdm[IC_V_FPS], fdm[IC_W_FPS] = (float(x) / FT_M for x in uvw)
        fdm[IC_P_RAD_SEC] = fdm[IC_Q_RAD_SEC] = fdm[IC_R_RAD_SEC] = 0.0
        fdm.run_ic()
        fdm[WIND_NORTH_FPS], fdm[WIND_EAST_FPS], fdm[WIND_DOWN_FPS] = (float(w) / FT_M for w in wind)
        try:
            fdm[ENGINES_RUNNING] = -1
        except Exception:  # models without engines
            pass
        self._fdm = fdm
        self._wind_ned_mps = wind
        self._contact_props = _contact_properties(fdm)
        pm = fdm.get_property_manager()
        # Property nodes: ~7x faster than fdm[name] = value on the per-step path.
        self._cmd_setters = tuple(pm.get_node(name).set_double_value for name in
                                  (AILERON_CMD_NORM, ELEVATOR_CMD_NORM, RUDDER_CMD_NORM, THROTTLE_CMD_NORM))
        self._meas_getters = tuple(pm.get_node(name).get_double_value for name in
                                   (PHI_RAD, THETA_RAD, P_RAD_SEC, Q_RAD_SEC, R_RAD_SEC, VTRUE_FPS, H_SL_M,
                                    V_DOWN_FPS, NY_NORM))
        self._check_getters = tuple(pm.get_node(name).get_double_value for name in
                                    (VTRUE_FPS, ALPHA_RAD, H_AGL_FT, PHI_RAD, THETA_RAD, ECEF_X_FT))
        self._state_getters = tuple(pm.get_node(name).get_double_value for name in _STATE_PROPERTIES)
        self._state_memo = None
        self._stall_s = 0.0
        self.ended = False
        self.end_reason = ""
        self.steps = 0
        self._check_state()
        return self.state()

    @property
    def fdm(self) -> jsbsim.FGFDMExec:
        if self._fdm is None:
            raise RuntimeError("call reset() before using the aircraft")
        return self._fdm

    @property
    def t_s(self) -> float:
        return self.steps * self.dt_s

    def _end(self, reason: str) -> None:
        if not self.ended:
            self.ended = True
            self.end_reason = reason
            self._state_memo = None

    # -- stepping ----------------------------------------------------------------------------

    def step(self, cmds: SurfaceCmds, n_steps: int = 1) -> bool:
        """Write clipped commands and advance ``n_steps`` physics steps; False once ended.

        A non-finite command is never written: the episode ends with ``"nan_command"``.
        """
        if self.ended:
            return False
        a, e, r, t = float(cmds[0]), float(cmds[1]), float(cmds[2]), float(cmds[3])
        if not math.isfinite(a + e + r + t):  # inf - inf and nan both land here
            self._end("nan_command")
            return False
        set_a, set_e, set_r, set_t = self._cmd_setters
        set_a(-1.0 if a < -1.0 else (1.0 if a > 1.0 else a))
        set_e(-1.0 if e < -1.0 else (1.0 if e > 1.0 else e))
        set_r(-1.0 if r < -1.0 else (1.0 if r > 1.0 else r))
        set_t(0.0 if t < 0.0 else (1.0 if t > 1.0 else t))
        run = self.fdm.run
        self._state_memo = None
        for _ in range(n_steps):
            run()
            self.steps += 1
            if not self._check_state():
                return False
        return True

    def _check_state(self) -> bool:
        get_vt, get_alpha, get_h_agl, get_phi, get_theta, get_ecef_x = self._check_getters
        vt = get_vt() * FT_M
        alpha = get_alpha()
        h_agl_ft = get_h_agl()
        if not math.isfinite(vt + alpha + h_agl_ft + get_phi() + get_theta() + get_ecef_x()):
            self._end("nan_state")
            return False
        if self.limits.ground and h_agl_ft < 10.0 and self._touching():
            self._end("ground")
            return False
        lim = self.limits
        stalled = ((lim.alpha_stall_rad is not None and alpha > lim.alpha_stall_rad)
                   or (lim.stall_mps is not None and vt < lim.stall_mps))
        if stalled:
            self._stall_s += self.dt_s
            if self._stall_s >= lim.stall_persist_s:
                self._end("stall")
                return False
        else:
            self._stall_s = 0.0
        return True

    def _touching(self) -> bool:
        fdm = self._fdm
        if fdm[GEAR_WOW]:
            return True
        return any(fdm[prop] for prop in self._contact_props)

    def set_wind(self, wind_ned_mps: tuple[float, float, float]) -> None:
        """Uniform wind (m/s, NED) from now on."""
        wind = np.asarray(wind_ned_mps, dtype=float)
        if not np.all(np.isfinite(wind)):
            raise InputError(f"wind must be finite (got {wind_ned_mps})")
        fdm = self.fdm
        fdm[WIND_NORTH_FPS], fdm[WIND_EAST_FPS], fdm[WIND_DOWN_FPS] = (float(w) / FT_M for w in wind)
        self._wind_ned_mps = wind
        self._state_memo = None

    # -- reading -----------------------------------------------------------------------------

    def measure(self) -> Measurements:
        """The flight controller's view (cheap: called every physics step)."""
        if self._fdm is None:
            raise RuntimeError("call reset() before using the aircraft")
        phi, theta, p, q, r, vt, h, vd, ny = (get() for get in self._meas_getters)
        return Measurements(phi, theta, p, q, r, vt * FT_M, h, -vd * FT_M, ny * G_MPS2)

    def position_ned_m(self) -> np.ndarray:
        fdm = self.fdm
        ecef = np.array([fdm[ECEF_X_FT], fdm[ECEF_Y_FT], fdm[ECEF_Z_FT]]) * FT_M
        return self.origin.ned_from_ecef(ecef)

    def state(self) -> AircraftState:
        """Simulator truth in the shared NED frame (arrays: fresh copies).

        Read from JSBSim once per physics step: a second call before the next :meth:`step`
        (the twin's and the FC's readers of one control period) copies the first one's result."""
        s = self._state_memo
        if s is None:
            s = self._state_memo = self._read_state()
        return s._replace(position_ned_m=s.position_ned_m.copy(), velocity_ned_mps=s.velocity_ned_mps.copy(),
                          air_velocity_ned_mps=s.air_velocity_ned_mps.copy())

    def _read_state(self) -> AircraftState:
        if self._fdm is None:
            raise RuntimeError("call reset() before using the aircraft")
        (x_ft, y_ft, z_ft, vx_fps, vy_fps, vz_fps, psi, vt_fps, phi, theta, p, q, r, alpha, beta, gamma,
         h_sl_m) = (get() for get in self._state_getters)
        pos = self.origin.ned_from_ecef(np.array([x_ft, y_ft, z_ft]) * FT_M)
        v_ecef = np.array([vx_fps, vy_fps, vz_fps]) * FT_M
        vel = self.origin.rotation @ v_ecef
        psi = psi % (2.0 * math.pi)  # JSBSim reads 2 pi instead of 0 right after reset
        return AircraftState(
            t_s=self.t_s, position_ned_m=pos, velocity_ned_mps=vel,
            air_velocity_ned_mps=vel - self._wind_ned_mps, airspeed_mps=vt_fps * FT_M,
            phi_rad=phi, theta_rad=theta, psi_rad=psi, p_rad_s=p, q_rad_s=q, r_rad_s=r,
            alpha_rad=alpha, beta_rad=beta, gamma_rad=gamma, altitude_m=h_sl_m, ended=self.ended,
            end_reason=self.end_reason)

    def lift_coefficient(self) -> float:
        """CL = lift / (qbar S) from JSBSim's wind-axis aerodynamic force (nan at qbar = 0)."""
        fdm = self.fdm
        qs = fdm[QBAR_PSF] * fdm[WING_AREA_SQFT]
        return fdm[FWZ_AERO_LBS] / qs if qs > 0 else math.nan

    def mass_kg(self) -> float:
        return self.fdm[WEIGHT_LBS] * _LBS_TO_N / G_MPS2

    def wing_area_m2(self) -> float:
        return self.fdm[WING_AREA_SQFT] * FT_M * FT_M

    def air_density_kg_m3(self) -> float:
        return self.fdm[RHO_SLUGS_FT3] * _SLUG_FT3_TO_KG_M3

    def get(self, prop: str) -> float:
        """Raw JSBSim property (for diagnostics; prefer the catalogue above)."""
        return float(self.fdm[prop])
