r"""GPS-denied relative-state estimator: an EKF on the leader-follower line of sight.

What it fuses (everything a companion computer has, no GPS; docs/estimator.md)
------------------------------------------------------------------------------
- the relative sensor: range, azimuth and elevation of the leader in the follower's body
  frame (FRD), each stamped with its *sample* time (``formation_bridge.sensors``);
- the follower's own attitude ``phi_f, theta_f, psi_f`` (ATTITUDE), airspeed ``V_f`` and climb
  rate ``h_dot_f`` (VFR_HUD);
- the leader's broadcast airspeed ``V_l``, roll ``phi_l``, climb ``h_dot_l``, heading
  ``psi_l`` and pitch ``theta_l`` (its own ATTITUDE / VFR_HUD);
- both aircraft's turn rates: the coordinated turn banked about each airspeed vector, from
  roll, pitch and climb (:func:`formation_bridge.physics.relative.turn_rate_about_velocity`).

Headings are not courses: banked, the angle of attack turns the airspeed vector off the nose
to the outside of the turn -- the nose points into it (-1.7 deg in the circle scenario's 16 deg
bank). Where this module
needs a course -- the leader's, measured by its broadcast heading, and the follower's, along
which it moves and against which ``eta_f`` is taken -- it uses the heading plus
:func:`formation_bridge.physics.relative.course_offset_scalar` of that aircraft's attitude and climb
(zero sideslip assumed; the residual is the sideslip, ~0.2 deg). Body-frame rotations use the
true heading.

State (NED, m and rad; symbols of :mod:`formation_bridge.physics.relative`)
-------------------------------------------------------------------
``xhat = (d_N, d_E, d_D, chi_l, b_a, b_c)``, shape (6,) (or the first four with
``estimate_bias=False``); ``P`` (n, n) its covariance.

- ``d = p_f - p_l`` (m): the line of sight leader -> follower, NED.
- ``chi_l`` (rad): the leader's air-relative course (= heading without sideslip). In the state
  because ``eta_l`` is measured against it and the broadcast heading is as noisy as the
  sensor's angles: propagated with the broadcast turn rate, the broadcasts average out.
- ``b_a, b_c`` (m/s): a slowly varying bias of the predicted relative velocity, along and to
  the right of the leader's track (airspeed calibration errors, a heading offset, sideslip).
  Without it a 1 m/s airspeed error drifts the estimate by metres under the ``paper`` sensor
  and makes the filter overconfident (docs/estimator.md has the figures).

Process model (between any two event times, inputs held; exact for a steady turn)
----------------------------------------------------------------------------------
In a uniform wind ``d' = v_f - v_l`` (air-relative velocities; the wind cancels). Each
aircraft turns at ``chi_dot`` -- the coordinated turn banked about its airspeed vector, ``g tan(mu)
/ V`` with ``mu`` from its roll, pitch and climb (``turn_rates_about_velocity``; without the pitch,
or switched off, ``g tan(phi) / V``, which our 6-DOF airframe flies 0.6 % (level) to 1.6 %
(climbing) too slow) -- at horizontal airspeed ``V_h = sqrt(V^2 - h_dot^2)``, so over ``dt`` its
horizontal displacement is the chord::

    c(V, h_dot, chi, phi, dt) = V_h dt sinc(chi_dot dt / 2) (cos, sin)(chi + chi_dot dt / 2)

    d_NE(t + dt)  = d_NE + c_f(psi_f) - c_l(chi_l) + dt (b_a u_l + b_c u_l_right)   ( = d + s_NE )
    d_D(t + dt)   = d_D - (h_dot_f - h_dot_l) dt                                  ( = d + s_D  )
    chi_l(t + dt) = chi_l + chi_dot_l dt
    b(t + dt)     = b                                                             (random walk)

with ``u_l = (cos, sin)(chi_mid)``, ``u_l_right = (-sin, cos)(chi_mid)``, Jacobian
``F = I + G`` (G non-zero only in the d_N, d_E rows: -dc_l/dchi_l = (c_l,E, -c_l,N) and the
bias terms) and process noise ::

    Q = q_velocity dt I_3  +  sigma_v^2 dt^2 (u_f u_f^T + u_l u_l^T)  (+ 2 sigma_climb^2 dt^2 on d_D)
    Q_chi = q_chi_l dt,   Q_b = q_bias dt I_2

(``u`` the horizontal unit velocity vectors: airspeed errors move each aircraft along its
track; ``q_velocity`` is the unmodelled relative velocity, m^2/s^3; ``q_chi_l`` rad^2/s.)

Measurement model (the body-frame sensor, evaluated at the sample time)
------------------------------------------------------------------------
A measurement taken at ``t_m <= t`` sees ``d(t_m) = d(t) - (S(t) - S(t_m))``, where ``S`` is
the accumulated predicted displacement ``sum s`` (kept for ``history_s`` seconds): the update
is applied *now* to the state shifted back along the known relative motion (latency
compensation without re-running the filter). With the follower's attitude at ``t_m``::

    l_b = R_bn(phi_f, theta_f, psi_f) (-d(t_m))                     follower -> leader, FRD
    range     = |l_b|           (or rho = 1/|l_b| when the 1/r noise dominates)
    azimuth   = atan2(l_b,y, l_b,x)
    elevation = atan2(-l_b,z, hypot(l_b,x, l_b,y))

with ``R = diag(sigma_range^2, sigma_az^2, sigma_el^2)``. The range channel is processed in
the domain where its noise is Gaussian: the paper's profile puts noise on ``1/r``, which at
``r = 30 m`` makes the range reading skewed by +-30 % -- an EKF on ``r`` itself would be biased.
The leader's broadcast heading is a scalar measurement of ``chi_l``.

Gating: the innovation ``nu`` and ``S = H P H^T + R`` give ``NIS = nu^T S^-1 nu``; a
measurement with ``NIS > gate_chi2`` is refused (state unchanged). After ``reinit_after``
refusals in a row the filter assumes it has lost track and re-initialises from the next
measurement. The three channels are applied as sequential scalar updates with one
linearisation (exactly the batch EKF update, and its NIS, for diagonal ``R``).

Outputs: :func:`relative` gives ``r, rho, eta_l, eta_f, xi_f`` against the estimated leader
course and the follower's course (as :func:`formation_bridge.sensors.measurement_to_relative`
does with the raw ones), their 1-sigma from ``P`` through the Jacobian, and their rates.

Implementation: one world; the geometry (trig, chords, Jacobian rows) and the measurement
update in plain Python floats (unrolled on the unique entries of ``P``: numpy's ~1 µs per
call would cost more than the arithmetic), the prediction's ``F P F^T + Q`` in numpy.
Pure functions on :class:`EstimatorState`; :class:`RelativeEstimator` is the thin stateful
shell for the bridge's event loop. Non-finite inputs are never propagated: :func:`predict` raises
:class:`NonFiniteInputError`, :func:`update` refuses the measurement, the shell ignores it.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from formation_bridge.physics.airframe import G_MPS2
from formation_bridge.physics.relative import course_offset_scalar, turn_rate_about_velocity
from formation_bridge.sensors import SensorProfile

DN, DE, DD, CHI, BA, BC = range(6)
STATE_NAMES = ("d_north_m", "d_east_m", "d_down_m", "chi_l_rad", "b_along_mps", "b_cross_mps")
"""Names of the state components; the last two only with ``EstimatorParams.estimate_bias``."""

_TWO_PI = 2.0 * math.pi
_PHI_MAX = math.radians(80.0)  # |roll| used for the turn rate; beyond, tan() is meaningless for us
_V_MIN = 1.0  # m/s: floor on airspeeds in divisions


class NonFiniteInputError(ValueError):
    """An input or time to :func:`predict` was NaN or infinite; nothing was propagated."""


class TimeOrderError(ValueError):
    """:func:`predict` was asked to go back in time."""


# ---------------------------------------------------------------------------------------------
# Values


@dataclass(frozen=True)
class EstimatorParams:
    """Noise model and tuning of the EKF. Build from a sensor profile with :meth:`from_profile`."""

    sigma_rho: float = 0.01
    """Std of the sensor's inverse-range noise, 1/m."""
    sigma_range_m: float = 0.0
    """Std of the sensor's range noise, m."""
    sigma_azimuth_rad: float = 0.01
    """Std of the body-frame azimuth noise, rad."""
    sigma_elevation_rad: float = 0.01
    """Std of the body-frame elevation noise, rad."""
    sigma_attitude_rad: float = 0.0
    """Std of the follower's own attitude error, rad (adds to azimuth and elevation noise)."""
    sigma_heading_l_rad: float = 0.01
    """Std of the leader's broadcast heading, rad."""
    sigma_airspeed_mps: float = 0.1
    """Std of each airspeed reading (own and leader's), white per input sample, m/s."""
    sigma_climb_mps: float = 0.1
    """Std of each climb-rate reading, m/s."""
    q_velocity_m2_s3: float = 1e-3
    """PSD of the unmodelled relative velocity (sideslip, airspeed bias, gusts), m^2/s^3 per axis."""
    q_chi_l_rad2_s: float = 1e-6
    """PSD of the leader's unmodelled course rate (roll changes between broadcasts), rad^2/s."""
    gate_chi2: float = 16.27
    """NIS gate of a body measurement (chi-square, 3 dof: 16.27 = 0.1 % false refusals)."""
    gate_chi2_heading: float = 10.83
    """NIS gate of a heading broadcast (1 dof, 0.1 %)."""
    reinit_after: int = 20
    """Consecutive refused body measurements after which the next one re-initialises the filter."""
    history_s: float = 1.0
    """How far back a measurement's sample time may be (latency compensation window), s."""
    compensate_latency: bool = True
    """Shift the state back to each measurement's sample time (False: treat it as taken now)."""
    estimate_bias: bool = True
    """Add the relative-velocity bias (b_along, b_cross) in the leader's track frame (6 states)."""
    sigma_bias0_mps: float = 0.5
    """Prior std of each bias component, m/s."""
    q_bias_m2_s3: float = 1e-4
    """PSD of the bias random walk, m^2/s^3 (0.1 m/s of drift in 100 s)."""
    bias_control_tau_s: float = 20.0
    """Time constant of the low-pass through which :meth:`RelativeEstimator.estimate` hands the bias
    to the controllers (``EstimatedRelative.bias_along``), from 0 at the filter's start, s. While
    the follower joins up, the bias state takes up the unmodelled relative motion (up to 1.6 m/s
    against a true 0 in the kinematic world's first 10 s, 8 worlds, paper noise) though its 1-sigma
    is down to 0.1 m/s; a bias worth flying out (an equivalent airspeed read as true, a steady
    sideslip) lasts for the whole flight."""

    @property
    def n_state(self) -> int:
        """4, or 6 with the bias states."""
        return 6 if self.estimate_bias else 4

    def __post_init__(self) -> None:
        for name in ("sigma_rho", "sigma_range_m", "sigma_azimuth_rad", "sigma_elevation_rad",
                     "sigma_attitude_rad", "sigma_heading_l_rad", "sigma_airspeed_mps", "sigma_climb_mps",
                     "q_velocity_m2_s3", "q_chi_l_rad2_s", "history_s", "sigma_bias0_mps", "q_bias_m2_s3",
                     "bias_control_tau_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"EstimatorParams.{name} must be finite and >= 0 (got {value})")
        if self.gate_chi2 <= 0 or self.gate_chi2_heading <= 0:
            raise ValueError("EstimatorParams gates must be > 0")
        if self.reinit_after < 1:
            raise ValueError("EstimatorParams.reinit_after must be >= 1")

    @classmethod
    def from_profile(cls, profile: SensorProfile, **overrides: float) -> EstimatorParams:
        """The measurement noise of a sensor profile (configs/sensors.yaml), default tuning.

        Floors (1 mm, 0.1 mrad, 1 cm/s) keep ``R`` invertible for the noise-free ``none``
        profile. The leader's heading carries ``sigma_eta_rad`` (as in the env's sensor model).
        """
        values = dict(
            sigma_rho=profile.sigma_rho,
            sigma_range_m=max(profile.sigma_range_m, 1e-3 if profile.sigma_rho == 0 else 0.0),
            sigma_azimuth_rad=max(profile.sigma_eta_rad, 1e-4),
            sigma_elevation_rad=max(profile.sigma_xi_rad, 1e-4),
            sigma_heading_l_rad=max(profile.sigma_eta_rad, 1e-4),
            sigma_airspeed_mps=max(profile.sigma_v_mps, 0.01),
            sigma_climb_mps=max(profile.sigma_v_mps, 0.01),
            history_s=max(1.0, 4.0 * profile.latency_s + 2.0 / profile.rate_hz),
        )
        values.update(overrides)
        return cls(**values)


class Inputs(NamedTuple):
    """What drives the prediction, held between messages (SI units, radians)."""

    airspeed_f: float
    """Follower airspeed (own VFR_HUD), m/s."""
    climb_f: float
    """Follower climb rate (own VFR_HUD), m/s, + up."""
    phi_f: float
    """Follower roll (own ATTITUDE), rad, + right."""
    psi_f: float
    """Follower air-relative course, rad, clockwise from North: its heading (own ATTITUDE yaw)
    plus the course offset of its attitude (module doc; equal to the heading wings level)."""
    airspeed_l: float
    """Leader airspeed (broadcast VFR_HUD), m/s."""
    phi_l: float
    """Leader roll (broadcast ATTITUDE), rad."""
    climb_l: float
    """Leader climb rate (broadcast VFR_HUD), m/s."""
    turn_rate_f: float
    """Follower course rate, rad/s: ``turn_rate_about_velocity`` of its own attitude and climb, or
    ``g tan(phi_f) / V_f`` (:meth:`RelativeEstimator.inputs` chooses)."""
    turn_rate_l: float
    """Leader course rate, rad/s, likewise from its broadcast roll, pitch and climb."""


class Measurement(NamedTuple):
    """One body-frame fix of the leader, with its sample time and the body frame it is in."""

    t_s: float
    """Sample time, s, on the estimator's clock (not the arrival time)."""
    range_m: float
    azimuth_rad: float
    """atan2(y_b, x_b): + leader right of the nose."""
    elevation_rad: float
    """+ leader above the body x-y plane."""
    phi_f: float
    """Follower attitude at the sample time (3-2-1 Euler, rad)."""
    theta_f: float
    psi_f: float


class EstimatorState(NamedTuple):
    """The filter at time ``t_s``. Treat as immutable (functions return new states)."""

    t_s: float
    """Time of the estimate, s."""
    xhat: np.ndarray
    """(n,) estimate of (d_N, d_E, d_D, chi_l[, b_along, b_cross]): m, m, m, rad in [0, 2 pi), m/s, m/s."""
    P: np.ndarray
    """(n, n) covariance of xhat (n = EstimatorParams.n_state)."""
    history: tuple[tuple[float, float, float, float, float, float], ...] = ()
    """(t_s, S_N, S_E, S_D, L_N, L_E) over the last history_s: accumulated predicted relative
    displacement S and leader displacement L, m (for latency compensation)."""
    refused_in_row: int = 0
    """Body measurements refused by the gate since the last accepted one."""
    nis: float = 0.0
    """Normalised innovation squared of the last body measurement (accepted or not)."""


class EstimatedRelative(NamedTuple):
    """The relative state in the project's symbols, with 1-sigma and rates (SI, radians)."""

    t_s: float
    r: float
    rho: float
    eta_l: float
    eta_f: float
    xi_f: float
    sigma_r: float
    sigma_rho: float
    sigma_eta_l: float
    sigma_eta_f: float
    sigma_xi_f: float
    r_dot: float
    eta_l_dot: float
    eta_f_dot: float
    xi_f_dot: float
    chi_l: float
    """Estimated leader course, rad."""
    bias_along: float = 0.0
    """The relative velocity's bias ``b_a`` along the leader's track, m/s (0 without the bias states):
    what the follower moves beyond its airspeed along its heading (an airspeed that reads low, as an
    ArduPlane's equivalent airspeed does at altitude) -- the law flies it out (``guidance_commands``).
    From :meth:`RelativeEstimator.estimate`: through its ``bias_control_tau_s`` low-pass."""
    bias_cross: float = 0.0
    """The bias ``b_c`` to the right of the leader's track, m/s (sideslip, a heading offset)."""


# ---------------------------------------------------------------------------------------------
# Small helpers (floats)


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % _TWO_PI - math.pi


def _sinc(x: float) -> float:
    x2 = x * x
    return 1.0 - x2 * (1.0 / 6.0 - x2 * (1.0 / 120.0 - x2 * (1.0 / 5040.0)))


def _turn_rate(airspeed: float, phi: float) -> float:
    phi = min(max(phi, -_PHI_MAX), _PHI_MAX)
    return G_MPS2 * math.tan(phi) / max(airspeed, _V_MIN)


def _turn_rate_about_velocity(phi: float, theta: float, climb: float, airspeed: float) -> float:
    """:func:`~formation_bridge.physics.relative.turn_rate_about_velocity` with the roll limited as in
    :func:`_turn_rate` (a held absurd attitude never becomes an absurd rate)."""
    return turn_rate_about_velocity(min(max(phi, -_PHI_MAX), _PHI_MAX), theta, climb, max(airspeed, _V_MIN))


def _horizontal_speed(airspeed: float, climb: float) -> float:
    v = max(airspeed, _V_MIN)
    c = min(max(climb, -0.95 * v), 0.95 * v)
    return math.sqrt(v * v - c * c)


def _r_bn(phi: float, theta: float, psi: float) -> tuple[float, ...]:
    """Rows of R_b<-n (as sensors.ned_to_body), flattened row-major."""
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cps, sps = math.cos(psi), math.sin(psi)
    return (cth * cps, cth * sps, -sth,
            sphi * sth * cps - cphi * sps, sphi * sth * sps + cphi * cps, sphi * cth,
            cphi * sth * cps + sphi * sps, cphi * sth * sps - sphi * cps, cphi * cth)


def _finite(*values: float) -> bool:
    # A sum is finite iff every term is (NaN and inf propagate; only |values| ~ 1e308 would
    # overflow, and those are refused too). One C-level sum instead of a Python loop.
    return math.isfinite(sum(values))


# ---------------------------------------------------------------------------------------------
# The filter: pure functions


def initialize(measurement: Measurement, heading_l: float, params: EstimatorParams) -> EstimatorState:
    """A filter from one body measurement and one leader heading (rad) at the measurement's time.

    ``d`` is the measurement's inversion; ``P`` its noise mapped through the inversion's
    Jacobian (``sigma_r`` from the profile at the measured range). Raises
    :class:`NonFiniteInputError` on non-finite values.
    """
    m = measurement
    if not _finite(*m, heading_l):
        raise NonFiniteInputError("initialize: non-finite measurement or heading")
    r = max(m.range_m, 0.1)
    ca, sa = math.cos(m.azimuth_rad), math.sin(m.azimuth_rad)
    ce, se = math.cos(m.elevation_rad), math.sin(m.elevation_rad)
    R = _r_bn(m.phi_f, m.theta_f, m.psi_f)
    # Columns of d(los_b)/d(range, az, el), scaled by their sigmas, rotated to NED (R^T).
    sigma_r = math.hypot(params.sigma_range_m, params.sigma_rho * r * r)
    s_az = math.hypot(params.sigma_azimuth_rad, params.sigma_attitude_rad)
    s_el = math.hypot(params.sigma_elevation_rad, params.sigma_attitude_rad)
    cols_b = ((sigma_r * ce * ca, sigma_r * ce * sa, -sigma_r * se),
              (-s_az * r * ce * sa, s_az * r * ce * ca, 0.0),
              (-s_el * r * se * ca, -s_el * r * se * sa, -s_el * r * ce))
    los_b = (r * ce * ca, r * ce * sa, -r * se)

    def to_ned(v: tuple[float, float, float]) -> tuple[float, float, float]:
        return (R[0] * v[0] + R[3] * v[1] + R[6] * v[2],
                R[1] * v[0] + R[4] * v[1] + R[7] * v[2],
                R[2] * v[0] + R[5] * v[1] + R[8] * v[2])

    los_n = to_ned(los_b)
    cols_n = [to_ned(c) for c in cols_b]
    n = params.n_state
    P = np.zeros((n, n))
    for c in cols_n:
        P[:3, :3] += np.outer(c, c)
    P[CHI, CHI] = params.sigma_heading_l_rad**2 + 1e-8
    xhat = np.zeros(n)
    xhat[:4] = (-los_n[0], -los_n[1], -los_n[2], heading_l % _TWO_PI)
    if n == 6:
        P[BA, BA] = P[BC, BC] = params.sigma_bias0_mps**2
    return EstimatorState(t_s=float(m.t_s), xhat=xhat, P=P, history=((float(m.t_s), 0.0, 0.0, 0.0, 0.0, 0.0),))


def predict(state: EstimatorState, inputs: Inputs, t_s: float, params: EstimatorParams) -> EstimatorState:
    """Propagate to time ``t_s`` (>= state.t_s) with ``inputs`` held over the interval.

    ``inputs.psi_f`` is the follower's course at the *start* of the interval (``state.t_s``);
    it turns at ``inputs.turn_rate_f`` over the interval, as ``chi_l`` does at ``turn_rate_l``.

    The chords of both coordinated turns are exact for constant inputs (module docstring).
    Raises :class:`NonFiniteInputError` (non-finite inputs or time) or
    :class:`TimeOrderError` (``t_s < state.t_s``); the state is then not propagated.
    """
    if not _finite(t_s, *inputs):
        raise NonFiniteInputError(f"predict: non-finite input {inputs} at t={t_s}")
    dt = t_s - state.t_s
    if dt < 0.0:
        raise TimeOrderError(f"predict: t={t_s} is before the estimate's t={state.t_s}")
    if dt == 0.0:
        return state
    x = state.xhat.tolist()
    n = len(x)
    chi = x[CHI]
    w_l, w_f = inputs.turn_rate_l, inputs.turn_rate_f
    chord_l = _horizontal_speed(inputs.airspeed_l, inputs.climb_l) * dt * _sinc(0.5 * w_l * dt)
    chord_f = _horizontal_speed(inputs.airspeed_f, inputs.climb_f) * dt * _sinc(0.5 * w_f * dt)
    mid_l = chi + 0.5 * w_l * dt
    mid_f = inputs.psi_f + 0.5 * w_f * dt
    ul_n, ul_e = math.cos(mid_l), math.sin(mid_l)  # leader track; (-ul_e, ul_n) is its right
    uf_n, uf_e = math.cos(mid_f), math.sin(mid_f)
    l_n, l_e = chord_l * ul_n, chord_l * ul_e
    s_n = chord_f * uf_n - l_n
    s_e = chord_f * uf_e - l_e
    s_d = -(inputs.climb_f - inputs.climb_l) * dt
    # F = I + G; G's non-zeros sit in rows d_N, d_E: g = -d(chord_l)/d(chi) = (l_e, -l_n).
    g_n = {CHI: l_e}
    g_e = {CHI: -l_n}
    if n == 6:
        b_a, b_c = x[BA], x[BC]
        s_n += dt * (b_a * ul_n - b_c * ul_e)
        s_e += dt * (b_a * ul_e + b_c * ul_n)
        g_n = {CHI: l_e + dt * (-b_a * ul_e - b_c * ul_n), BA: dt * ul_n, BC: -dt * ul_e}
        g_e = {CHI: -l_n + dt * (b_a * ul_n - b_c * ul_e), BA: dt * ul_e, BC: dt * ul_n}
    x[DN] += s_n
    x[DE] += s_e
    x[DD] += s_d
    x[CHI] = (chi + w_l * dt) % _TWO_PI

    # P <- F P F^T + Q, F = I + G with G non-zero only in rows d_N, d_E. (numpy here: the
    # same in Python floats, exploiting the sparsity, measured slower at n = 6.)
    F = np.eye(n)
    for c, coef in g_n.items():
        F[DN, c] = coef
    for c, coef in g_e.items():
        F[DE, c] = coef
    # Q: unmodelled relative velocity (isotropic), airspeed noise along each track, climb noise.
    q = params.q_velocity_m2_s3 * dt
    sv2 = (params.sigma_airspeed_mps * dt) ** 2
    Q = np.zeros((n, n))
    Q[DN, DN] = q + sv2 * (uf_n * uf_n + ul_n * ul_n)
    Q[DE, DE] = q + sv2 * (uf_e * uf_e + ul_e * ul_e)
    Q[DN, DE] = Q[DE, DN] = sv2 * (uf_n * uf_e + ul_n * ul_e)
    Q[DD, DD] = q + 2.0 * (params.sigma_climb_mps * dt) ** 2
    Q[CHI, CHI] = params.q_chi_l_rad2_s * dt
    if n == 6:
        Q[BA, BA] = Q[BC, BC] = params.q_bias_m2_s3 * dt
    P = F @ state.P @ F.T + Q

    last = state.history[-1] if state.history else (state.t_s, 0.0, 0.0, 0.0, 0.0, 0.0)
    entry = (t_s, last[1] + s_n, last[2] + s_e, last[3] + s_d, last[4] + l_n, last[5] + l_e)
    hist = state.history + (entry,)
    cutoff = t_s - params.history_s
    k = 0
    while k + 1 < len(hist) and hist[k + 1][0] <= cutoff:
        k += 1
    if k:
        hist = hist[k:]
    return EstimatorState(t_s, np.array(x), P, hist, state.refused_in_row, state.nis)


def _shift_since(history, t_m: float) -> tuple[float, float, float, float, float] | None:
    """(S(now) - S(t_m), L(now) - L(t_m)) by linear interpolation; None if t_m is too old."""
    now = history[-1]
    if t_m >= now[0]:
        return 0.0, 0.0, 0.0, 0.0, 0.0
    for k in range(len(history) - 2, -1, -1):
        a = history[k]
        if a[0] <= t_m:
            b = history[k + 1]
            f = (t_m - a[0]) / (b[0] - a[0])
            return tuple(now[i] - (a[i] + f * (b[i] - a[i])) for i in range(1, 6))  # type: ignore[return-value]
    return None


def _scalar_updates_source(n: int) -> str:
    """Source of the unrolled sequential scalar EKF update for an n-state filter.

    For each row h of H (one linearisation): a = P h^T, s = h a + r, nu = nu0 - h dx,
    dx += a nu / s, P -= a a^T / s, NIS += nu^2 / s. With diagonal R this is exactly the batch
    EKF update and its NIS (the sequential innovations are the batch ones decorrelated).
    Unrolled on the n (n + 1) / 2 unique entries of P: in CPython that is ~3x cheaper than the
    same algebra in numpy calls at n = 6 (each numpy call costs ~1 µs whatever its size).
    """
    def p(i: int, j: int) -> str:
        return f"p{min(i, j)}{max(i, j)}"

    idx = range(n)
    upper = [(i, j) for i in idx for j in idx if j >= i]
    hs = ", ".join(f"h{i}" for i in idx)
    lines = [f"def _scalar_updates_{n}(x, P, rows, nus, rs):"]
    lines += [f"    {p(i, j)} = P[{i}][{j}]" for i, j in upper]
    lines += [f"    dx{i} = 0.0" for i in idx]
    lines += ["    nis = 0.0", "    for h, nu0, r in zip(rows, nus, rs):", f"        {hs} = h"]
    lines += [f"        a{i} = " + " + ".join(f"{p(i, j)} * h{j}" for j in idx) for i in idx]
    lines += ["        s = " + " + ".join(f"h{i} * a{i}" for i in idx) + " + r"]
    lines += ["        nu = nu0 - (" + " + ".join(f"h{i} * dx{i}" for i in idx) + ")"]
    lines += ["        nis += nu * nu / s", "        f = nu / s", "        w = 1.0 / s"]
    lines += [f"        dx{i} += a{i} * f" for i in idx]
    lines += [f"        {p(i, j)} -= a{i} * a{j} * w" for i, j in upper]
    lines += ["    return ([" + ", ".join(f"x[{i}] + dx{i}" for i in idx) + "],"]
    lines += ["            [" + ", ".join("[" + ", ".join(p(i, j) for j in idx) + "]" for i in idx) + "], nis)"]
    return "\n".join(lines) + "\n"


_SCALAR_UPDATES = {}
for _n in (4, 6):
    _namespace: dict = {}
    exec(compile(_scalar_updates_source(_n), f"<estimator scalar update n={_n}>", "exec"), _namespace)
    _SCALAR_UPDATES[_n] = _namespace[f"_scalar_updates_{_n}"]


def _scalar_updates(x: list[float], P: list[list[float]], rows, nus,
                    rs) -> tuple[list[float], list[list[float]], float]:
    """Sequential scalar EKF updates (see :func:`_scalar_updates_source`); lists in, lists out."""
    return _SCALAR_UPDATES[len(x)](x, P, rows, nus, rs)


def ekf_update_reference(xhat: np.ndarray, P: np.ndarray, H: np.ndarray, nu: np.ndarray,
                         R: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """The textbook batch EKF update in numpy (for tests): S = H P H^T + R, K = P H^T S^-1,
    returns (xhat + K nu, (I - K H) P, nu^T S^-1 nu)."""
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    return xhat + K @ nu, (np.eye(len(xhat)) - K @ H) @ P, float(nu @ np.linalg.solve(S, nu))


def update(state: EstimatorState, measurement: Measurement,
           params: EstimatorParams) -> tuple[EstimatorState, bool]:
    """Fuse one body-frame measurement (EKF, gated). Returns (new state, accepted).

    Refused (state returned unchanged but for ``nis``/``refused_in_row``): non-finite values,
    a sample time after ``state.t_s`` or older than the history, NIS above the gate. After
    ``reinit_after`` gate refusals in a row, the measurement re-initialises the filter (the
    leader heading estimate is kept) and counts as accepted.
    """
    m = measurement
    if not _finite(*m):
        return state, False
    if params.compensate_latency:
        if m.t_s > state.t_s + 1e-9:
            return state, False
        shift = _shift_since(state.history, m.t_s) if state.history else (0.0,) * 5
        if shift is None:
            return state, False
        b_n, b_e, b_d, bl_n, bl_e = shift
    else:
        b_n = b_e = b_d = bl_n = bl_e = 0.0
    x = state.xhat.tolist()
    n = len(x)
    lag = max(state.t_s - m.t_s, 0.0) if params.compensate_latency else 0.0
    ul_n, ul_e = math.cos(x[CHI]), math.sin(x[CHI])
    # d at the sample time and its sensitivity to chi_l (the leader's chord since then rotates).
    dm_n, dm_e, dm_d = x[DN] - b_n, x[DE] - b_e, x[DD] - b_d
    dchi_n, dchi_e = -bl_e, bl_n
    R = _r_bn(m.phi_f, m.theta_f, m.psi_f)
    # LOS follower -> leader in the body frame: l_b = R_bn (-d)
    lx = -(R[0] * dm_n + R[1] * dm_e + R[2] * dm_d)
    ly = -(R[3] * dm_n + R[4] * dm_e + R[5] * dm_d)
    lz = -(R[6] * dm_n + R[7] * dm_e + R[8] * dm_d)
    h2 = lx * lx + ly * ly
    hor = math.sqrt(h2)
    r2 = h2 + lz * lz
    r = math.sqrt(r2)
    if hor < 1e-6 or r < 0.1:
        return state, False  # degenerate geometry (leader straight above/below, or on top of us)
    az = math.atan2(ly, lx)
    el = math.atan2(-lz, hor)
    # Gradients w.r.t. l_b
    g_r = (lx / r, ly / r, lz / r)
    g_az = (-ly / h2, lx / h2, 0.0)
    g_el = (lz * lx / (hor * r2), lz * ly / (hor * r2), -hor / r2)

    def row_d(gb: tuple[float, float, float]) -> list[float]:
        # d f / d d = -R_bn^T g_b ; plus the chi_l column through d(t_m)'s dependence on chi_l
        gn = -(R[0] * gb[0] + R[3] * gb[1] + R[6] * gb[2])
        ge = -(R[1] * gb[0] + R[4] * gb[1] + R[7] * gb[2])
        gd = -(R[2] * gb[0] + R[5] * gb[1] + R[8] * gb[2])
        if n == 4:
            return [gn, ge, gd, gn * dchi_n + ge * dchi_e]
        # the shift back to t_m contains lag * (b_a u_l + b_c u_l_right)
        return [gn, ge, gd, gn * dchi_n + ge * dchi_e, -lag * (gn * ul_n + ge * ul_e),
                -lag * (ge * ul_n - gn * ul_e)]

    # Range channel in the domain where its noise is Gaussian.
    if params.sigma_rho * r2 >= params.sigma_range_m:
        h_r = [-v / r2 for v in row_d(g_r)]
        nu_r = 1.0 / max(m.range_m, 1e-3) - 1.0 / r
        var_r = params.sigma_rho**2 + (params.sigma_range_m / r2) ** 2
    else:
        h_r = row_d(g_r)
        nu_r = m.range_m - r
        var_r = params.sigma_range_m**2 + (params.sigma_rho * r2) ** 2
    att2 = params.sigma_attitude_rad**2
    rows = (h_r, row_d(g_az), row_d(g_el))
    nus = (nu_r, _wrap_pi(m.azimuth_rad - az), m.elevation_rad - el)
    rs = (var_r, params.sigma_azimuth_rad**2 + att2, params.sigma_elevation_rad**2 + att2)
    x_new, P_new, nis = _scalar_updates(x, state.P.tolist(), rows, nus, rs)
    if not nis <= params.gate_chi2:  # also refuses a NaN NIS
        refused = state.refused_in_row + 1
        if refused > params.reinit_after:
            fresh = initialize(m, x[CHI], params)
            return _reinitialised(state, fresh, b_n, b_e, b_d), True
        return state._replace(refused_in_row=refused, nis=nis), False
    x_new[CHI] %= _TWO_PI
    return EstimatorState(state.t_s, np.array(x_new), np.array(P_new), state.history, 0, nis), True


def _reinitialised(state: EstimatorState, fresh: EstimatorState, b_n: float, b_e: float,
                   b_d: float) -> EstimatorState:
    """A filter re-started from a measurement at t_m, moved to state.t_s along the known shift.

    The leader-course estimate and its variance are kept; the bias (if any) restarts at 0.
    """
    xhat = fresh.xhat.copy()
    xhat[:3] += (b_n, b_e, b_d)
    xhat[CHI] = state.xhat[CHI]
    P = fresh.P.copy()
    P[CHI, CHI] = state.P[CHI, CHI]
    return EstimatorState(state.t_s, xhat, P, state.history, 0, 0.0)


def update_heading(state: EstimatorState, heading_l: float, params: EstimatorParams, *,
                   t_s: float | None = None, turn_rate_l: float = 0.0) -> tuple[EstimatorState, bool]:
    """Fuse the leader's broadcast heading (rad), sampled at ``t_s`` (default: now).

    A sample older than the estimate is compared with ``chi_l - turn_rate_l (t - t_s)``
    (``turn_rate_l`` rad/s, e.g. g tan(phi_l) / V_l). Gated at ``gate_chi2_heading``;
    non-finite values are refused.
    """
    if not _finite(heading_l, turn_rate_l) or (t_s is not None and not math.isfinite(t_s)):
        return state, False
    lag = 0.0 if t_s is None else max(state.t_s - t_s, 0.0)
    x = state.xhat.tolist()
    P = state.P.tolist()
    var = params.sigma_heading_l_rad**2
    nu = _wrap_pi(heading_l - (x[CHI] - turn_rate_l * lag))
    if nu * nu / (P[CHI][CHI] + var) > params.gate_chi2_heading:
        return state, False
    h = [0.0] * len(x)
    h[CHI] = 1.0
    x, P, _ = _scalar_updates(x, P, (h,), (nu,), (var,))
    x[CHI] %= _TWO_PI
    return state._replace(xhat=np.array(x), P=np.array(P)), True


def relative(state: EstimatorState, inputs: Inputs) -> EstimatedRelative:
    """The estimate in the project's symbols (module :mod:`formation_bridge.physics.relative`).

    ``eta_l`` is taken against the estimated leader course ``chi_l``, ``eta_f`` against the
    follower's course ``inputs.psi_f``; sigmas from ``P`` through the Jacobian (``psi_f``
    taken as exact); rates from ``d' = v_f - v_l`` with the inputs.
    """
    x = state.xhat.tolist()
    d_n, d_e, d_d, chi = x[:4]
    b_a, b_c = (x[BA], x[BC]) if len(x) == 6 else (0.0, 0.0)
    P = state.P.tolist()
    h2 = max(d_n * d_n + d_e * d_e, 1e-12)
    hor = math.sqrt(h2)
    r2 = h2 + d_d * d_d
    r = math.sqrt(r2)
    bearing = math.atan2(d_e, d_n)
    xi_l = math.atan2(-d_d, hor)
    g_r = (d_n / r, d_e / r, d_d / r, 0.0)
    g_b = (-d_e / h2, d_n / h2, 0.0, 0.0)
    g_eta_l = (g_b[0], g_b[1], 0.0, -1.0)
    g_xi = (d_d * d_n / (hor * r2), d_d * d_e / (hor * r2), -hor / r2, 0.0)
    sigma_r = math.sqrt(max(_quad(P, g_r), 0.0))
    # rates
    vh_f = _horizontal_speed(inputs.airspeed_f, inputs.climb_f)
    vh_l = _horizontal_speed(inputs.airspeed_l, inputs.climb_l)
    cl, sl = math.cos(chi), math.sin(chi)
    dd_n = vh_f * math.cos(inputs.psi_f) - vh_l * cl + b_a * cl - b_c * sl
    dd_e = vh_f * math.sin(inputs.psi_f) - vh_l * sl + b_a * sl + b_c * cl
    dd_d = -(inputs.climb_f - inputs.climb_l)
    bearing_dot = (d_n * dd_e - d_e * dd_n) / h2
    xi_l_dot = g_xi[0] * dd_n + g_xi[1] * dd_e + g_xi[2] * dd_d
    return EstimatedRelative(
        t_s=state.t_s,
        r=r,
        rho=1.0 / r,
        eta_l=(bearing - chi) % _TWO_PI,
        eta_f=(bearing + math.pi - inputs.psi_f) % _TWO_PI,
        xi_f=-xi_l,
        sigma_r=sigma_r,
        sigma_rho=sigma_r / r2,
        sigma_eta_l=math.sqrt(max(_quad(P, g_eta_l), 0.0)),
        sigma_eta_f=math.sqrt(max(_quad(P, g_b), 0.0)),
        sigma_xi_f=math.sqrt(max(_quad(P, g_xi), 0.0)),
        r_dot=(d_n * dd_n + d_e * dd_e + d_d * dd_d) / r,
        eta_l_dot=bearing_dot - inputs.turn_rate_l,
        eta_f_dot=bearing_dot - inputs.turn_rate_f,
        xi_f_dot=-xi_l_dot,
        chi_l=chi,
        bias_along=b_a,
        bias_cross=b_c,
    )


def _quad(P: list[list[float]], g: tuple[float, float, float, float]) -> float:
    """g P g^T for a gradient g over the first four states (P symmetric, lists)."""
    total = 0.0
    for i in range(4):
        gi = g[i]
        if gi:
            row = P[i]
            total += gi * (row[0] * g[0] + row[1] * g[1] + row[2] * g[2] + row[3] * g[3])
    return total


# ---------------------------------------------------------------------------------------------
# The stateful shell for the bridge loop


class EstimatorStats(NamedTuple):
    accepted: int
    refused: int
    ignored_non_finite: int
    reinitialised: int


class RelativeEstimator:
    """Event-driven wrapper for the companion bridge: feed timestamped messages, read estimates.

    Times are the bridge's clock (s), e.g. message receive timestamps; a measurement's
    ``t_sample_s`` must be on the same clock (arrival time minus the sensor's latency).
    The leader's ATTITUDE (heading fusion), a measurement and :meth:`estimate` first predict
    the filter to their time with the inputs held so far. An input message (own ATTITUDE /
    VFR_HUD, leader VFR_HUD) only replaces the held value, which then drives the prediction
    from the last propagated time: a shift of the hold by less than one message period
    (millimetres), for one predict per control tick instead of one per message. Own ATTITUDE
    is also logged so that a measurement is inverted with the attitude at its sample time.
    Non-finite messages are ignored (counted in :attr:`stats`); events older than the
    estimate are used without propagating backwards. Nothing is estimated until the own
    attitude, both airspeeds and a leader heading have arrived: the first measurement after
    that initialises the filter.
    """

    def __init__(self, params: EstimatorParams, attitude_history: int = 64) -> None:
        self.params = params
        self.state: EstimatorState | None = None
        self._airspeed_f = self._climb_f = None
        self._attitude: tuple[float, float, float] | None = None
        self._inputs: Inputs | None = None
        """:attr:`inputs` as last built (the follower's course and both turn rates cost trigonometry):
        cleared by every message that changes one of them."""
        self._attitude_t_s = 0.0
        self._airspeed_l = None
        self._climb_l = 0.0
        self._phi_l = 0.0
        self._theta_l: float | None = None
        """The leader's broadcast pitch (None: not sent), for its turn rate."""
        self._heading_l: float | None = None
        self._att_log: deque[tuple[float, float, float, float]] = deque(maxlen=attitude_history)
        self._counts = [0, 0, 0, 0]
        self._bias_lp: tuple[float, float, float] | None = None
        """(t_s, b_along, b_cross): the bias handed to the controllers (``bias_control_tau_s``)."""

    # -- inputs -----------------------------------------------------------------------------

    @property
    def stats(self) -> EstimatorStats:
        return EstimatorStats(*self._counts)

    @property
    def inputs(self) -> Inputs | None:
        """The held inputs (heading as last received), or None until own attitude and both airspeeds arrived."""
        if self._inputs is not None:
            return self._inputs
        if self._attitude is None or self._airspeed_f is None or self._airspeed_l is None:
            return None
        phi_f, theta_f, psi_f = self._attitude
        course_f = psi_f + course_offset_scalar(phi_f, theta_f, self._climb_f, self._airspeed_f)
        # each course turns at the coordinated turn banked about its airspeed vector (the leader's
        # about its nose while its pitch has not been broadcast)
        w_f = _turn_rate_about_velocity(phi_f, theta_f, self._climb_f, self._airspeed_f)
        w_l = (_turn_rate(self._airspeed_l, self._phi_l) if self._theta_l is None
               else _turn_rate_about_velocity(self._phi_l, self._theta_l, self._climb_l, self._airspeed_l))
        self._inputs = Inputs(self._airspeed_f, self._climb_f, phi_f, course_f, self._airspeed_l,
                              self._phi_l, self._climb_l, w_f, w_l)
        return self._inputs

    def inputs_at(self, t_s: float) -> Inputs | None:
        """The held inputs with the follower's course carried to ``t_s`` along its turn rate.

        ``psi_f(t) = psi_f(t_att) + chi_dot_f (t - t_att)``: holding the last heading
        instead would bias the predicted relative velocity by ``V_f chi_dot_f`` times the
        attitude's age (0.14 m/s in a 200 m turn with 50 ms old attitude).
        """
        inputs = self.inputs
        if inputs is None:
            return None
        age = t_s - self._attitude_t_s
        if age == 0.0:
            return inputs
        return inputs._replace(psi_f=inputs.psi_f + inputs.turn_rate_f * age)

    def _ok(self, *values: float) -> bool:
        if _finite(*values):
            return True
        self._counts[2] += 1
        return False

    def advance(self, t_s: float) -> None:
        """Predict the filter to ``t_s`` with the held inputs (no-op before it has started or for t in the past)."""
        if self.state is None or not math.isfinite(t_s) or t_s <= self.state.t_s:
            return
        inputs = self.inputs_at(self.state.t_s)
        if inputs is not None:
            self.state = predict(self.state, inputs, t_s, self.params)

    def on_attitude(self, t_s: float, phi_f: float, theta_f: float, psi_f: float) -> None:
        """Own ATTITUDE (rad)."""
        if not self._ok(t_s, phi_f, theta_f, psi_f):
            return
        self._attitude = (phi_f, theta_f, psi_f)
        self._inputs = None
        self._attitude_t_s = t_s
        self._att_log.append((t_s, phi_f, theta_f, psi_f))

    def on_vfr_hud(self, t_s: float, airspeed_f: float, climb_f: float) -> None:
        """Own VFR_HUD: airspeed (m/s), climb (m/s, + up)."""
        if not self._ok(t_s, airspeed_f, climb_f):
            return
        self._airspeed_f, self._climb_f = airspeed_f, climb_f
        self._inputs = None

    def on_leader_vfr_hud(self, t_s: float, airspeed_l: float, climb_l: float) -> None:
        """The leader's VFR_HUD broadcast: airspeed (m/s), climb (m/s)."""
        if not self._ok(t_s, airspeed_l, climb_l):
            return
        self._airspeed_l, self._climb_l = airspeed_l, climb_l
        self._inputs = None

    def on_leader_attitude(self, t_s: float, phi_l: float, heading_l: float, theta_l: float | None = None) -> bool:
        """The leader's ATTITUDE broadcast: roll, yaw and pitch (rad). Returns whether the heading was fused.

        With the pitch (and a leader VFR_HUD already received) the yaw becomes a course
        measurement through :func:`~formation_bridge.physics.relative.course_offset_scalar`; without
        it the yaw is taken as the course."""
        if not self._ok(t_s, phi_l, heading_l):
            return False
        if theta_l is not None and not self._ok(theta_l):
            theta_l = None  # counted; the yaw is still a (less exact) measurement of the course
        if theta_l is not None and self._airspeed_l is not None:
            heading_l = heading_l + course_offset_scalar(phi_l, theta_l, self._climb_l, self._airspeed_l)
        self.advance(t_s)
        self._phi_l = phi_l
        self._theta_l = theta_l
        self._inputs = None
        self._heading_l = heading_l
        if self.state is None:
            return False
        self.state, accepted = update_heading(self.state, heading_l, self.params)
        return accepted

    def _attitude_at(self, t_s: float) -> tuple[float, float, float] | None:
        log = self._att_log
        if not log:
            return None
        if t_s >= log[-1][0] or len(log) == 1:
            return log[-1][1:]
        for k in range(len(log) - 2, -1, -1):
            a = log[k]
            if a[0] <= t_s:
                b = log[k + 1]
                f = (t_s - a[0]) / (b[0] - a[0]) if b[0] > a[0] else 0.0
                return (a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2]), a[3] + f * _wrap_pi(b[3] - a[3]))
        return log[0][1:]

    def on_measurement(self, t_arrival_s: float, t_sample_s: float, range_m: float, azimuth_rad: float,
                       elevation_rad: float) -> bool:
        """A body-frame fix (LANDING_TARGET): sample time and arrival time on the bridge clock.

        The follower's attitude at the sample time comes from the ATTITUDE log (interpolated).
        Returns whether it was fused (False: ignored, refused by the gate, or too early).
        """
        if not self._ok(t_arrival_s, t_sample_s, range_m, azimuth_rad, elevation_rad):
            return False
        self.advance(t_arrival_s)
        att = self._attitude_at(t_sample_s)
        if att is None or self.inputs is None or self._heading_l is None:
            return False
        m = Measurement(t_sample_s, range_m, azimuth_rad, elevation_rad, *att)
        if self.state is None:
            self.state = initialize(m, self._heading_l, self.params)
            self.advance(t_arrival_s)
            self._counts[0] += 1
            return True
        if m.t_s > self.state.t_s:
            self.advance(m.t_s)
        before = self.state.refused_in_row
        self.state, accepted = update(self.state, m, self.params)
        if accepted:
            self._counts[0] += 1
            if before >= self.params.reinit_after:
                self._counts[3] += 1
        else:
            self._counts[1] += 1
        return accepted

    def estimate(self, t_s: float | None = None) -> EstimatedRelative | None:
        """The relative state now (predicted to ``t_s`` first if given), or None before the first fix."""
        if t_s is not None:
            self.advance(t_s)
        inputs = self.inputs_at(self.state.t_s) if self.state is not None else None
        if self.state is None or inputs is None:
            return None
        out = relative(self.state, inputs)
        return out._replace(bias_along=self._bias_lp[1], bias_cross=self._bias_lp[2]) if self._low_pass_bias(out) \
            else out

    def _low_pass_bias(self, out: EstimatedRelative) -> bool:
        """Move the controllers' bias toward the filter's (``bias_control_tau_s``); False without bias states."""
        if not self.params.estimate_bias:
            return False
        t, last = out.t_s, self._bias_lp
        if last is None:
            last = (t, 0.0, 0.0)
        a = 1.0 - math.exp(-max(t - last[0], 0.0) / self.params.bias_control_tau_s) \
            if self.params.bias_control_tau_s > 0 else 1.0
        self._bias_lp = (max(t, last[0]), last[1] + a * (out.bias_along - last[1]),
                         last[2] + a * (out.bias_cross - last[2]))
        return True

    def reset(self) -> None:
        """Forget the estimate (inputs are kept); the controllers' bias starts again from 0."""
        self.state = None
        self._bias_lp = None


__all__ = [
    "EstimatedRelative", "EstimatorParams", "EstimatorState", "EstimatorStats", "Inputs", "Measurement",
    "NonFiniteInputError", "RelativeEstimator", "TimeOrderError", "initialize", "predict", "relative",
    "ekf_update_reference", "update", "update_heading",
]
