#!/usr/bin/env python3
r"""The least formation error the follower's model can reach: preview and causal bounds.

    python scripts/oracle_bound.py [SCENARIO ...] [--episodes 1] [--seed 0] [--max-iter 1000]
                                   [--preview-s full|S] [--causal-horizon-s 4] [--no-causal] [--no-preview]
                                   [--slew-up A] [--slew-down A] [--airframe NAME|DIR] [--json]

Needs the ``bound`` extra (``pip install -e .[bound]``: CasADi, with IPOPT inside its wheel).

The problem
-----------
The follower is the kinematic world's aircraft (:mod:`formation_bridge.sim.kinematic`): state
``x = (north, east, down, V, chi, climb, phi)``, commands ``u = (phi_c, V_c, climb_c)``, one
control step ``x+ = f(x, u)`` of ``dt = 1 / control_hz``. The leader flies its scenario's
programme through the same transition (one episode of the env, drawn with ``--seed``: the
same leader the law flies beside). The follower starts *in its slot*, on the slot's velocity
(the bound is about holding, not the approach). With ``e_r, e_eta, e_xi`` the range,
azimuth and elevation errors after each step (simulator truth, as the metrics score them)::

    minimise    sum_k  e_r(x_k)^2 + (r_d e_eta(x_k))^2 + (r_d e_xi(x_k))^2
                     + w (d_phi_k / d_phi_max)^2 + w (d_V_k / (a_up dt))^2
    subject to  x_{k+1} = f(x_k, u_k),   x_0 = slot
                |phi_c| <= bank_limit(V_k),  V_c in [V_min, V_max],  climb_c in [-sink, climb]

the squared distance from the slot (to first order; ``r_d = formation.range_m``) plus a small
penalty ``w = --rate-weight`` m^2 on the roll rate and acceleration used (it makes the
optimum unique where the error is flat). The transition's clips (the roll-rate and airspeed
slew limits, the bank limit per airspeed, the command ranges) are non-smooth; the NLP takes
the step's increments ``d_phi, d_V`` as its decisions instead, constrained to the set a
command inside the envelope can produce (``|d_phi| <= d_phi_max`` and
``phi + d_phi / alpha_phi`` a bank the airframe allows at ``V_k``; ``-a_down dt <= d_V <=
a_up dt`` and ``V + d_V / alpha_V`` in ``[V_min, V_max]``): the same set the clips give, as
smooth constraints. :func:`transition_casadi` is the CasADi expression of the project's
numpy transition (``tests/test_oracle_bound.py`` holds them equal to 1e-9); the NLP is built
from its two halves.

(a) **Preview bound** (``--preview-s full``, the default): the leader's whole future known,
    one optimisation over every tick of the episode (CasADi + IPOPT), started from a
    dynamically feasible track (:func:`tracking_guess`, a pursuit of the slot) and stopped
    after ``--max-iter`` iterations. On a manoeuvring leader IPOPT's last iterations take
    small, regularised steps (the Hessian is indefinite and the objective falls by well under
    1 % per hundred iterations), so the figure is that of the flown iterate: an achievable RMS,
    a little above the optimum. ``--preview-s S`` instead re-plans every ``--replan-s`` over
    the next S s of the true leader.
(b) **Causal bound**: at every tick the leader is predicted from its broadcast state alone
    (its current bank, airspeed and climb held: a constant turn), the plan is re-optimised
    over ``--causal-horizon-s`` (warm-started from the last plan, shifted) and its first
    command flown. A solve stops after ``--receding-max-iter`` IPOPT iterations and its plan
    is flown as left: after a leader's reversal the follower is metres off the predicted slot
    and the solves converge slowly (as the full preview's last iterations do); a cap of 300
    costs about 1-2 s per tick there, 60 about 0.2 s (and on figure8 the follower is back on
    the slot about 10 s after each reversal). This is receding-horizon control with the
    follower's exact model; a longer horizon or a terminal cost could do a little better, so it estimates, not proves,
    what a controller without the leader's intent can reach.

Every figure is scored on a replay: the plan's commands are flown by the project's numpy
transition (the CasADi one where ``--slew-up`` differs from ``--slew-down``, which the
numpy world cannot express) and measured with the project's metrics, over the scenario's
steady window (its last ``steady_window_s``) and post-settle (``settle_by_s`` to the end).
Each window's figure is that of the one trajectory that minimises the whole episode's error.

The law's figures are the classical guidance law (``eval --controller baseline --sim
kinematic``) on the same episodes through :func:`formation_bridge.learning.evaluate.run_scenario`:
noise-free (sensor profile ``none``), through the EKF, from the scenario's own start
distribution (it must approach first; both windows open after ``settle_by_s``). With an
asymmetric slew the kinematic world cannot fly the law, and its column is empty.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import yaml

from formation_bridge.control.baseline import Baseline, baseline_config
from formation_bridge.control.observations import azimuth_error
from formation_bridge.errors import InputError
from formation_bridge.learning.env import EnvConfig, FormationVecEnv
from formation_bridge.learning.evaluate import run_scenario
from formation_bridge.metrics import aggregate, episode_metrics
from formation_bridge.physics.airframe import G_MPS2, Airframe, airframe_dir, load_airframe
from formation_bridge.physics.relative import formation_offset_ned, relative_state, velocity_ned
from formation_bridge.scenarios import Scenario, load_scenario
from formation_bridge.sim.kinematic import CHI_, CLIMB_, D_, E_, LEADER, N_, PHI_, V_, _sinc, params_for, transition

try:
    import casadi as ca
except ImportError:  # the bound extra
    ca = None

SCENARIOS = ["figure8", "racetrack", "speed_steps", "spiral", "random_smooth", "circle_paper"]


# ---------------------------------------------------------------------------------------------
# The follower's model: the kinematic world's transition, with the slew limit split up / down


@dataclass(frozen=True)
class Profile:
    """The follower's autopilot response per control step (:class:`~formation_bridge.sim.kinematic.Params`
    as scalars), with separate speed-up and slow-down slew limits."""

    dt_s: float
    roll_alpha: float
    roll_step_max: float
    """Largest roll change per step, rad."""
    airspeed_alpha: float
    airspeed_step_up: float
    """Largest airspeed gain per step, m/s (thrust-limited slew x dt)."""
    airspeed_step_down: float
    """Largest airspeed loss per step, m/s (drag-limited slew x dt)."""
    climb_alpha: float
    airspeed_min: float
    airspeed_max: float
    climb_max: float
    sink_max: float
    roll_limit: float
    cos_bank_min: float
    stall_sq: float

    @property
    def symmetric(self) -> bool:
        return self.airspeed_step_up == self.airspeed_step_down


def profile_for(airframe: Airframe, dt_s: float, slew_up_mps2: float | None = None,
                slew_down_mps2: float | None = None) -> Profile:
    """The airframe's response (``aircraft/<name>/airframe.yaml``), its slew optionally replaced."""
    p = params_for(airframe, dt_s, ())  # scalars
    a = airframe.response.accel_max_mps2
    up = a if slew_up_mps2 is None else slew_up_mps2
    down = a if slew_down_mps2 is None else slew_down_mps2
    return Profile(dt_s=dt_s, roll_alpha=float(p.roll_alpha), roll_step_max=float(p.roll_step_max),
                   airspeed_alpha=float(p.airspeed_alpha), airspeed_step_up=up * dt_s,
                   airspeed_step_down=down * dt_s, climb_alpha=float(p.climb_alpha),
                   airspeed_min=float(p.airspeed_min), airspeed_max=float(p.airspeed_max),
                   climb_max=float(p.climb_max), sink_max=float(p.sink_max), roll_limit=float(p.roll_limit),
                   cos_bank_min=float(p.cos_bank_min), stall_sq=float(p.stall_sq))


def _clip(x, lo, hi):
    return ca.fmin(ca.fmax(x, lo), hi)


def bank_limit_casadi(pr: Profile, airspeed):
    """:func:`formation_bridge.sim.kinematic.bank_limit` in CasADi (0 at zero airspeed)."""
    v2 = ca.fmax(airspeed * airspeed, 1e-12)
    return ca.fmin(pr.roll_limit, ca.acos(_clip(pr.stall_sq / v2, pr.cos_bank_min, 1.0)))


def response_increments(pr: Profile, x, cmd):
    """The flight controller's answer over one step, (d_phi, d_V, d_climb): the commands clamped
    to the envelope, each lag's exact step, then its rate limit (kinematic.transition)."""
    airspeed, climb, phi = x[V_], x[CLIMB_], x[PHI_]
    lim = bank_limit_casadi(pr, airspeed)
    roll_cmd = _clip(cmd[0], -lim, lim)
    airspeed_cmd = _clip(cmd[1], pr.airspeed_min, pr.airspeed_max)
    climb_cmd = _clip(cmd[2], -pr.sink_max, pr.climb_max)
    d_phi = _clip((roll_cmd - phi) * pr.roll_alpha, -pr.roll_step_max, pr.roll_step_max)
    d_v = _clip((airspeed_cmd - airspeed) * pr.airspeed_alpha, -pr.airspeed_step_down, pr.airspeed_step_up)
    d_climb = (climb_cmd - climb) * pr.climb_alpha
    return d_phi, d_v, d_climb


def integrate(pr: Profile, x, d_phi, d_v, d_climb, wind_ned):
    """The step's kinematics from its increments: the exact arc for the step's mean airspeed,
    bank and climb (kinematic.transition). The course is not wrapped (the NLP needs it smooth)."""
    airspeed, chi, climb, phi = x[V_], x[CHI_], x[CLIMB_], x[PHI_]
    dt = pr.dt_s
    v_mid = airspeed + 0.5 * d_v
    climb_mid = _clip(climb + 0.5 * d_climb, -0.95 * v_mid, 0.95 * v_mid)
    d_chi = (G_MPS2 * dt) * ca.tan(phi + 0.5 * d_phi) / v_mid
    chi_mid = chi + 0.5 * d_chi
    ground_dist = ca.sqrt(v_mid * v_mid - climb_mid * climb_mid) * dt * _sinc(0.5 * d_chi)
    return ca.vertcat(x[N_] + ground_dist * ca.cos(chi_mid) + wind_ned[0] * dt,
                      x[E_] + ground_dist * ca.sin(chi_mid) + wind_ned[1] * dt,
                      x[D_] + (wind_ned[2] * dt - climb_mid * dt),
                      airspeed + d_v, chi + d_chi, climb + d_climb, phi + d_phi)


def transition_casadi(pr: Profile, wind_ned=(0.0, 0.0, 0.0)):
    """``f(x (7), cmd (3)) -> x+ (7)``: one aircraft's kinematic step as a CasADi Function."""
    x, cmd = ca.SX.sym("x", 7), ca.SX.sym("cmd", 3)
    return ca.Function("transition", [x, cmd], [integrate(pr, x, *response_increments(pr, x, cmd), wind_ned)])


def commands_from_increments(pr: Profile, x: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The commands (phi_c, V_c, climb_c) that produce the NLP's decisions w = (d_phi, d_V, climb_c)
    from state x (both (.., K)): inside the envelope, so the clips reproduce the increments."""
    return np.stack([x[PHI_] + w[0] / pr.roll_alpha, x[V_] + w[1] / pr.airspeed_alpha, w[2]])


class FollowerWorld:
    """The true follower: the project's numpy transition (the CasADi one for an asymmetric slew)."""

    def __init__(self, airframe: Airframe, pr: Profile, wind_ned: np.ndarray) -> None:
        self.pr, self.wind = pr, np.asarray(wind_ned, float).reshape(3, 1)
        self.params = params_for(airframe, pr.dt_s, (1, 1)) if pr.symmetric else None
        self.f = None if pr.symmetric else transition_casadi(pr, tuple(self.wind[:, 0]))

    def step(self, x: np.ndarray, cmd: np.ndarray) -> np.ndarray:
        if self.params is not None:
            return transition(x.reshape(7, 1, 1), cmd.reshape(3, 1, 1), self.params, self.wind, self.pr.dt_s)[:, 0, 0]
        out = np.asarray(self.f(x, cmd)).ravel()
        out[CHI_] = np.mod(out[CHI_], 2 * np.pi)
        return out


# ---------------------------------------------------------------------------------------------
# The leader, the slot and the errors


class Episode(NamedTuple):
    """One episode's leader and set-point, as the env drew it."""

    leader: np.ndarray
    """(7, K+1) the leader's state at ticks 0..K (course unwrapped)."""
    wind_ned: np.ndarray
    r_d: float
    eta_d: float
    xi_d: float


def draw_episodes(scenario_name: str, config: EnvConfig, episodes: int, seed: int) -> list[Episode]:
    """The leaders of the env's first ``episodes`` episodes with this seed (what ``run_scenario``
    flies), each flown through the project's transition for the scenario's duration."""
    env = FormationVecEnv(replace(config, scenarios=(scenario_name,)), episodes, seed=seed, autoreset=False)
    env.reset()
    world, scn = env.world, env.base_scenario
    steps = int(round(scn.duration_s * env.control_hz))
    x = world.x.copy()
    t = np.zeros(episodes)
    track = np.zeros((steps + 1, 7, episodes))
    track[0] = x[:, LEADER]
    cmd = np.zeros((3, 2, episodes))
    for k in range(steps):
        c = world.program.commands(t)
        cmd[0, LEADER], cmd[1, LEADER], cmd[2, LEADER] = c.roll_rad, c.airspeed_mps, c.climb_mps
        x = transition(x, cmd, world.params, world.wind_ned, env.dt_s)
        t = t + env.dt_s
        track[k + 1] = x[:, LEADER]
    track[:, CHI_] = np.unwrap(track[:, CHI_], axis=0)
    f = scn.formation
    return [Episode(track[:, :, i].T.copy(), world.wind_ned[:, i].copy(), f.range_m, f.eta_l_rad, f.xi_f_rad)
            for i in range(episodes)]


def slot_state(leader: np.ndarray, ep: Episode) -> np.ndarray:
    """The follower's state (7, K) flying the slot exactly: its position, the velocity of a point
    fixed in the leader's turning course frame, the bank of that turn, the leader's climb."""
    omega = G_MPS2 * np.tan(leader[PHI_]) / leader[V_]
    h = ep.r_d * math.cos(ep.xi_d)
    dx, dy = h * math.cos(ep.eta_d), h * math.sin(ep.eta_d)
    vx, vy = leader[V_] - omega * dy, omega * dx
    v_h = np.hypot(vx, vy)
    out, k = np.empty_like(leader), leader.shape[1]
    out[[N_, E_, D_]] = formation_offset_ned(leader[[N_, E_, D_]].T, leader[CHI_], np.full(k, ep.r_d),
                                              np.full(k, ep.eta_d), np.full(k, ep.xi_d)).T
    out[V_] = np.sqrt(v_h**2 + leader[CLIMB_] ** 2)
    out[CHI_] = leader[CHI_] + np.arctan2(vy, vx)
    out[CLIMB_] = leader[CLIMB_]
    out[PHI_] = np.arctan(omega * v_h / G_MPS2)
    return out


def errors_casadi(x, leader4, r_d: float, eta_d: float, xi_d: float):
    """(e_r, e_eta, e_xi) of follower state x against the leader's (north, east, down, chi), as
    relative_state and azimuth_error compute them (the azimuth error without a wrap: atan2 of
    the offset in axes turned to the slot's bearing)."""
    dn, de, dd = x[N_] - leader4[0], x[E_] - leader4[1], x[D_] - leader4[2]
    chi = leader4[3]
    along, right = dn * ca.cos(chi) + de * ca.sin(chi), -dn * ca.sin(chi) + de * ca.cos(chi)
    h = ca.sqrt(along * along + right * right)
    e_eta = ca.atan2(-along * math.sin(eta_d) + right * math.cos(eta_d),
                     along * math.cos(eta_d) + right * math.sin(eta_d))
    return ca.sqrt(h * h + dd * dd) - r_d, e_eta, ca.atan2(dd, h) - xi_d


def errors_numpy(leader: np.ndarray, follower: np.ndarray, ep: Episode) -> tuple[np.ndarray, ...]:
    """(e_r, e_eta, e_xi) of state tracks (7, K) with the project's geometry."""
    def pv(s):
        gamma = np.arcsin(np.clip(s[CLIMB_] / s[V_], -1, 1))
        return s[[N_, E_, D_]].T, velocity_ned(s[V_], s[CHI_], gamma)

    (pl, vl), (pf, vf) = pv(leader), pv(follower)
    rel = relative_state(pl, vl, pf, vf)
    return rel.r - ep.r_d, azimuth_error(rel.eta_l, ep.eta_d), rel.xi_f - ep.xi_d


# ---------------------------------------------------------------------------------------------
# The optimisation


class Plan(NamedTuple):
    x: np.ndarray
    """(7, H) states after each step."""
    w: np.ndarray
    """(3, H) decisions: d_phi (rad), d_V (m/s), climb command (m/s)."""
    ok: bool
    status: str
    iterations: int


class HorizonSolver:
    """The NLP of the module docstring over ``steps`` ticks, built once; parameters: the start
    state x0 (7) and the slot's position (3, steps) after each step.

    The decisions are scaled to their limits (IPOPT does not scale variables): ``s = (d_phi /
    d_phi_max, d_V / (a dt), climb_c / climb_max)`` with ``a`` the larger slew."""

    def __init__(self, pr: Profile, wind_ned: np.ndarray, steps: int, rate_weight: float,
                 max_iter: int = 300, tol: float = 1e-8) -> None:
        self.pr, self.steps = pr, steps
        self.scale = np.array([pr.roll_step_max, max(pr.airspeed_step_up, pr.airspeed_step_down), pr.climb_max])
        x, s = ca.SX.sym("x", 7), ca.SX.sym("s", 3)
        d_phi, d_v, climb_cmd = (s[i] * self.scale[i] for i in range(3))
        x_next = integrate(pr, x, d_phi, d_v, (climb_cmd - x[CLIMB_]) * pr.climb_alpha, [float(v) for v in wind_ned])
        u_roll = x[PHI_] + d_phi / pr.roll_alpha
        # the bank the increment asks for must be one the airframe allows at this airspeed (bank_limit)
        path = ca.vertcat(u_roll, ca.cos(u_roll) * x[V_] ** 2 - pr.stall_sq, ca.cos(u_roll) - pr.cos_bank_min,
                          x[V_] + d_v / pr.airspeed_alpha)
        stage = ca.Function("stage", [x, s], [x_next, path])
        slot = ca.SX.sym("slot", 3)
        miss = x[[N_, E_, D_]] - slot
        cost = ca.sumsqr(miss) + rate_weight * (s[0] ** 2 + s[1] ** 2)
        stage_cost = ca.Function("stage_cost", [x, s, slot], [cost])

        X, S = ca.MX.sym("X", 7, steps), ca.MX.sym("S", 3, steps)
        x0, P = ca.MX.sym("x0", 7), ca.MX.sym("P", 3, steps)
        x_pred, g_path = stage.map(steps)(ca.horzcat(x0, X[:, :-1]), S)
        J = ca.sum2(stage_cost.map(steps)(X, S, P))
        nlp = {"x": ca.vertcat(ca.vec(X), ca.vec(S)), "p": ca.vertcat(x0, ca.vec(P)), "f": J,
               "g": ca.vertcat(ca.vec(X - x_pred), ca.vec(g_path))}
        opts = {"expand": True, "print_time": False,
                "ipopt": {"print_level": int(os.environ.get("OB_PL", "0")), "max_iter": max_iter, "tol": tol,
                          "acceptable_tol": 1e-6, "sb": "yes"}}
        self.solver = ca.nlpsol("oracle", "ipopt", nlp, opts)
        inf, k = np.inf, self.scale
        self.lbx = np.concatenate([np.full(7 * steps, -inf),
                                   np.tile([-1.0, -pr.airspeed_step_down / k[1], -pr.sink_max / k[2]], steps)])
        self.ubx = np.concatenate([np.full(7 * steps, inf),
                                   np.tile([1.0, pr.airspeed_step_up / k[1], 1.0], steps)])
        self.lbg = np.concatenate([np.zeros(7 * steps), np.tile([-pr.roll_limit, 0.0, 0.0, pr.airspeed_min], steps)])
        self.ubg = np.concatenate([np.zeros(7 * steps), np.tile([pr.roll_limit, inf, inf, pr.airspeed_max], steps)])
        self._lam_x: np.ndarray | None = None
        self._lam_g: np.ndarray | None = None

    def solve(self, x0: np.ndarray, slot: np.ndarray, guess: Plan | tuple[np.ndarray, np.ndarray],
              shift: int = 0) -> Plan:
        """Solve from state x0 against the slot's (3, steps) track, warm-started from ``guess``
        (with ``shift`` > 0: the previous plan, its first ``shift`` ticks dropped and the last
        repeated, and its multipliers likewise)."""
        n, k = self.steps, self.scale[:, None]
        gx, gs = guess[0], guess[1] / k
        if shift:
            gx, gs = _shifted(gx, shift), _shifted(gs, shift)
        args: dict[str, Any] = dict(x0=np.concatenate([gx.ravel("F"), gs.ravel("F")]),
                                    p=np.concatenate([x0, slot.ravel("F")]),
                                    lbx=self.lbx, ubx=self.ubx, lbg=self.lbg, ubg=self.ubg)
        if shift and self._lam_x is not None:
            args["lam_x0"] = _shifted_blocks(self._lam_x, ((7, n), (3, n)), shift)
            args["lam_g0"] = _shifted_blocks(self._lam_g, ((7, n), (4, n)), shift)
        sol = self.solver(**args)
        stats = self.solver.stats()
        z = np.asarray(sol["x"]).ravel()
        self._lam_x, self._lam_g = np.asarray(sol["lam_x"]).ravel(), np.asarray(sol["lam_g"]).ravel()
        ok = bool(stats["success"]) or stats["return_status"] == "Solved_To_Acceptable_Level"
        return Plan(z[:7 * n].reshape(7, n, order="F"), z[7 * n:].reshape(3, n, order="F") * k, ok,
                    str(stats["return_status"]), int(stats["iter_count"]))


def _shifted_blocks(v: np.ndarray, shapes: tuple[tuple[int, int], ...], k: int) -> np.ndarray:
    out, at = [], 0
    for rows, cols in shapes:
        out.append(_shifted(v[at:at + rows * cols].reshape(rows, cols, order="F"), k).ravel("F"))
        at += rows * cols
    return np.concatenate(out)


def _shifted(a: np.ndarray, k: int) -> np.ndarray:
    return np.concatenate([a[:, k:], np.repeat(a[:, -1:], k, axis=1)], axis=1)


def tracking_guess(pr: Profile, world: FollowerWorld, slot: np.ndarray, lookahead_m: float = 40.0,
                   course_gain: float = 0.5, along_gain: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """A dynamically feasible warm start: the follower flown from the slot's first state (7, K+1)
    by a simple pursuit of the slot (course to a point ``lookahead_m`` ahead of the slot's cross-
    track error, airspeed on the along-track error), through the true world. Its states after
    each step (course unwrapped) and the decisions (d_phi, d_V, climb command) it flew."""
    steps = slot.shape[1] - 1
    x = np.empty((7, steps + 1))
    x[:, 0] = slot[:, 0]
    w = np.empty((3, steps))
    for k in range(steps):
        s, f = slot[:, k + 1], x[:, k]
        dn, de, dd = s[N_] - f[N_], s[E_] - f[E_], s[D_] - f[D_]
        along = dn * math.cos(s[CHI_]) + de * math.sin(s[CHI_])
        cross = -dn * math.sin(s[CHI_]) + de * math.cos(s[CHI_])
        chi_d = s[CHI_] + math.atan2(cross, lookahead_m)
        chi_rate = G_MPS2 * math.tan(s[PHI_]) / s[V_] + course_gain * math.atan2(math.sin(chi_d - f[CHI_]),
                                                                                  math.cos(chi_d - f[CHI_]))
        cmd = np.array([math.atan(chi_rate * f[V_] / G_MPS2), s[V_] + along_gain * along,
                        float(np.clip(s[CLIMB_] - 0.5 * dd, -pr.sink_max, pr.climb_max))])
        x[:, k + 1] = world.step(f, cmd)
        w[:, k] = (x[PHI_, k + 1] - f[PHI_], x[V_, k + 1] - f[V_], cmd[2])
    x[CHI_] = np.unwrap(x[CHI_])
    x[CHI_] += 2 * np.pi * np.round((slot[CHI_, 0] - x[CHI_, 0]) / (2 * np.pi))
    return x[:, 1:], w


def constant_turn(state: np.ndarray, steps: int, leader_params, wind: np.ndarray, dt_s: float) -> np.ndarray:
    """The leader predicted from its broadcast state alone: bank, airspeed and climb held (the
    project's transition with the current values as commands: a constant turn). (7, steps)."""
    x = state.reshape(7, 1, 1).copy()
    cmd = np.array([state[PHI_], state[V_], state[CLIMB_]]).reshape(3, 1, 1)
    out = np.empty((7, steps))
    for k in range(steps):
        x = transition(x, cmd, leader_params, wind.reshape(3, 1), dt_s)
        out[:, k] = x[:, 0, 0]
    out[CHI_] = _unwrap_to(out[CHI_], state[CHI_])
    return out


class Flight(NamedTuple):
    """A follower's flown track and its commands, and how the solves went."""

    follower: np.ndarray
    """(7, K+1) states at ticks 0..K."""
    commands: np.ndarray
    """(3, K) commands flown."""
    solves: int
    failed_solves: int
    statuses: dict[str, int]
    wall_s: float


def fly(world: FollowerWorld, x0: np.ndarray, commands: np.ndarray) -> np.ndarray:
    """The follower's track (7, K+1) flying ``commands`` (3, K) from x0 in the true world."""
    out = np.empty((7, commands.shape[1] + 1))
    out[:, 0] = x0
    for k in range(commands.shape[1]):
        out[:, k + 1] = world.step(out[:, k], commands[:, k])
    return out


def preview_full(pr: Profile, world: FollowerWorld, ep: Episode, rate_weight: float, max_iter: int) -> Flight:
    """(a) The leader's whole future known: one optimisation over every tick."""
    t0 = time.perf_counter()
    steps = ep.leader.shape[1] - 1
    slot = slot_state(ep.leader, ep)
    solver = HorizonSolver(pr, ep.wind_ned, steps, rate_weight, max_iter=max_iter)
    plan = solver.solve(slot[:, 0], slot[[N_, E_, D_], 1:], tracking_guess(pr, world, slot))
    x_from = np.concatenate([slot[:, :1], plan.x[:, :-1]], axis=1)
    commands = commands_from_increments(pr, x_from, plan.w)
    return Flight(fly(world, slot[:, 0], commands), commands, 1, int(not plan.ok), {plan.status: 1},
                  time.perf_counter() - t0)


def receding(pr: Profile, world: FollowerWorld, ep: Episode, rate_weight: float, horizon_s: float,
             replan_ticks: int, predict: str, leader_params, progress: bool = True,
             max_iter: int = 60) -> Flight:
    """Re-plan every ``replan_ticks`` over ``horizon_s`` and fly the plan's first ticks in the true
    world; the leader over the horizon is its true future (``predict="preview"``) or a constant
    turn from its state now (``"causal"``). A failed solve's plan is flown as IPOPT left it."""
    t0 = time.perf_counter()
    steps = ep.leader.shape[1] - 1
    h = max(replan_ticks, int(round(horizon_s / pr.dt_s)))
    slot = slot_state(ep.leader, ep)
    solver = HorizonSolver(pr, ep.wind_ned, h, rate_weight, max_iter=max_iter)
    follower = np.empty((7, steps + 1))
    follower[:, 0] = slot[:, 0]
    commands = np.empty((3, steps))
    plan: Plan | tuple[np.ndarray, np.ndarray] = tracking_guess(pr, world, slot[:, :h + 1])
    statuses: dict[str, int] = {}
    solves = failed = 0
    shift = 0
    for k in range(0, steps, replan_ticks):
        x_now = follower[:, k]
        if predict == "preview":
            future = ep.leader[:, k + 1:k + 1 + h]
            future = np.concatenate([future, np.repeat(future[:, -1:], h - future.shape[1], axis=1)], axis=1)
        else:
            future = constant_turn(ep.leader[:, k], h, leader_params, ep.wind_ned, pr.dt_s)
        plan = solver.solve(x_now, slot_state(future, ep)[[N_, E_, D_]], plan, shift)
        solves += 1
        failed += not plan.ok
        statuses[plan.status] = statuses.get(plan.status, 0) + 1
        n = min(replan_ticks, steps - k)
        x_from = np.concatenate([x_now[:, None], plan.x[:, :n - 1]], axis=1)
        cmd = commands_from_increments(pr, x_from, plan.w[:, :n])
        for j in range(n):
            commands[:, k + j] = cmd[:, j]
            follower[:, k + j + 1] = world.step(follower[:, k + j], cmd[:, j])
        follower[CHI_, k + 1:k + n + 1] = _unwrap_to(follower[CHI_, k + 1:k + n + 1], follower[CHI_, k])
        shift = replan_ticks
        if progress and (k // replan_ticks + 1) % 400 == 0:
            print(f"oracle_bound: {predict} t = {(k + n) * pr.dt_s:.0f} s, {failed} of {solves} solves failed",
                  file=sys.stderr, flush=True)
    return Flight(follower, commands, solves, failed, statuses, time.perf_counter() - t0)


def _unwrap_to(chi: np.ndarray, reference: float) -> np.ndarray:
    """Course values moved by whole turns to continue from ``reference`` (the NLP's course is unwrapped)."""
    return np.unwrap(np.concatenate([[reference], chi]))[1:]


# ---------------------------------------------------------------------------------------------
# Scoring


def score(scn: Scenario, ep: Episode, flight: Flight) -> dict[str, Any]:
    """The project's metrics of a flown track: steady window and post-settle RMS."""
    e_r, e_eta, e_xi = errors_numpy(ep.leader[:, 1:], flight.follower[:, 1:], ep)
    steps = e_r.shape[0]
    t = (np.arange(steps) + 1) * flight_dt(scn)
    m = episode_metrics(t, e_r, e_eta, e_xi, flight.commands[0], flight.commands[1],
                        settle_by_s=scn.settle_by_s, steady_window_s=scn.steady_window_s)
    return m._asdict()


def flight_dt(scn: Scenario) -> float:
    return 1.0 / scn.control_hz


def windows(metrics: list[dict[str, Any]]) -> dict[str, list[float | None]]:
    """Pooled RMS (range m, azimuth deg, elevation deg) over episodes, per window."""
    def pool(keys):
        return [float(np.sqrt(np.mean([m[k] ** 2 for m in metrics]))) if metrics else None for k in keys]

    return {"steady": pool(("range_rms_m", "azimuth_rms_deg", "elevation_rms_deg")),
            "post_settle": pool(("post_settle_range_rms_m", "post_settle_azimuth_rms_deg",
                                 "post_settle_elevation_rms_deg"))}


def law_figures(name: str, config: EnvConfig, episodes: int, seed: int) -> dict[str, list[float | None]]:
    """The guidance law on the same episodes (``run_scenario``: noise-free, EKF, the scenario's starts)."""
    metrics, _, _ = run_scenario(Baseline.for_env, replace(config, scenarios=(name,)), episodes, seed, factory=True)
    entry = aggregate(name, metrics, None)
    ps = entry["post_settle"]
    return {"steady": [entry["range_rms_m"], entry["azimuth_rms_deg"], entry["elevation_rms_deg"]],
            "post_settle": [ps["range_rms_m"], ps["azimuth_rms_deg"], ps["elevation_rms_deg"]]}


def variant_airframe(base: Airframe, folder: Path, accel_max_mps2: float) -> str:
    """A copy of the airframe's folder with a symmetric slew ``accel_max_mps2`` (for the law's run)."""
    shutil.copytree(airframe_dir(base.name), folder)
    doc = yaml.safe_load((folder / "airframe.yaml").read_text())
    doc["response"]["accel_max_mps2"] = accel_max_mps2
    (folder / "airframe.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    return str(folder)


def bound_scenario(name: str, args: argparse.Namespace, airframe: Airframe, law_airframe: str | None) -> dict:
    scn = load_scenario(name, airframe)
    config = baseline_config(EnvConfig(airframe=args.airframe, sensor="none", estimator="ekf"))
    eps = draw_episodes(name, config, args.episodes, args.seed)
    pr = profile_for(airframe, 1.0 / scn.control_hz, args.slew_up, args.slew_down)
    leader_params = params_for(airframe, pr.dt_s, (1, 1))
    row: dict[str, Any] = {"scenario": scn.name, "episodes": args.episodes, "seed": args.seed}
    for kind in ("preview", "causal"):
        if (kind == "causal" and args.no_causal) or (kind == "preview" and args.no_preview):
            continue
        metrics, solves, failed, wall, statuses = [], 0, 0, 0.0, {}
        for ep in eps:
            world = FollowerWorld(airframe, pr, ep.wind_ned)
            if kind == "preview" and args.preview_s is None:
                flight = preview_full(pr, world, ep, args.rate_weight, args.max_iter)
            elif kind == "preview":
                flight = receding(pr, world, ep, args.rate_weight, args.preview_s,
                                  max(1, int(round(args.replan_s / pr.dt_s))), "preview", leader_params,
                                  max_iter=args.receding_max_iter)
            else:
                flight = receding(pr, world, ep, args.rate_weight, args.causal_horizon_s, 1, "causal", leader_params,
                                  max_iter=args.receding_max_iter)
            metrics.append(score(scn, ep, flight))
            solves, failed, wall = solves + flight.solves, failed + flight.failed_solves, wall + flight.wall_s
            for s, c in flight.statuses.items():
                statuses[s] = statuses.get(s, 0) + c
        row[kind] = {**windows(metrics), "solves": solves, "failed_solves": failed, "statuses": statuses,
                     "wall_s": round(wall, 1)}
    if law_airframe is not None:
        law_cfg = replace(config, airframe=law_airframe)
        row["law"] = law_figures(name, law_cfg, args.episodes, args.seed)
    return row


# ---------------------------------------------------------------------------------------------
# The table


def _fmt(v: list[float | None] | None) -> str:
    if v is None or v[0] is None:
        return "-"
    return f"{v[0]:.2f} m / {v[1]:.2f}° / {v[2]:.2f}°"


def _ratio(law: list[float | None] | None, bound: list[float | None] | None) -> str:
    if law is None or bound is None or law[0] is None or bound[0] is None:
        return "-"
    def r(a, b):
        return "inf" if b == 0 else f"{a / b:.1f}"
    return f"{r(law[0], bound[0])} / {r(law[1], bound[1])}"


def format_table(rows: list[dict]) -> str:
    head = ["scenario", "window", "preview bound", "causal bound", "law", "law/preview (r/az)",
            "law/causal (r/az)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        for window in ("steady", "post_settle"):
            pre = row["preview"][window] if "preview" in row else None
            cau = row["causal"][window] if "causal" in row else None
            law = row["law"][window] if "law" in row else None
            flags = []
            for kind in ("preview", "causal"):
                if kind in row and row[kind]["failed_solves"]:
                    flags.append(f"{kind}: {row[kind]['failed_solves']}/{row[kind]['solves']} solves failed")
            cells = [row["scenario"], window, _fmt(pre), _fmt(cau), _fmt(law), _ratio(law, pre), _ratio(law, cau)]
            lines.append("| " + " | ".join(cells) + " |" + (f"  ({'; '.join(flags)})" if flags else ""))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("scenarios", nargs="*", default=SCENARIOS, help="scenario names or YAML files")
    p.add_argument("--episodes", type=int, default=1, help="episodes per scenario (the env's draws with --seed)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--airframe", default="aerosonde", help="airframe name or folder (its response is the profile)")
    p.add_argument("--slew-up", type=float, default=None, help="speed-up slew limit, m/s^2 (default: the airframe's)")
    p.add_argument("--slew-down", type=float, default=None, help="slow-down slew limit, m/s^2")
    p.add_argument("--preview-s", default="full", help="'full' (one solve) or a receding preview, s")
    p.add_argument("--replan-s", type=float, default=1.0, help="re-plan interval of a receding preview, s")
    p.add_argument("--causal-horizon-s", type=float, default=4.0)
    p.add_argument("--no-causal", action="store_true")
    p.add_argument("--no-preview", action="store_true")
    p.add_argument("--no-law", action="store_true")
    p.add_argument("--max-iter", type=int, default=1000,
                   help="IPOPT iterations of the full preview's one solve (its plan is flown as IPOPT leaves it)")
    p.add_argument("--receding-max-iter", type=int, default=60,
                   help="IPOPT iterations per receding solve (causal, receding preview); a plan is flown as left")
    p.add_argument("--rate-weight", type=float, default=1e-3, help="m^2 per tick at full roll rate / slew")
    p.add_argument("--json", action="store_true", help="JSON on stdout instead of the table")
    args = p.parse_args(argv)
    try:
        args.preview_s = None if args.preview_s == "full" else float(args.preview_s)
        bad = [f for f, v in (("--slew-up", args.slew_up), ("--slew-down", args.slew_down),
                              ("--preview-s", args.preview_s), ("--replan-s", args.replan_s),
                              ("--causal-horizon-s", args.causal_horizon_s))
               if v is not None and not (math.isfinite(v) and v > 0)]
        if bad or args.episodes < 1 or args.rate_weight < 0:
            raise InputError("must be > 0 (episodes >= 1, rate weight >= 0)", source=", ".join(bad) or "options")
        if ca is None:
            raise InputError("needs CasADi: pip install -e .[bound]", source="oracle_bound")
        airframe = load_airframe(args.airframe)
        for name in args.scenarios:
            load_scenario(name, airframe)
    except (InputError, ValueError) as err:
        print(f"oracle_bound: {err}", file=sys.stderr)
        return 2
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        up = airframe.response.accel_max_mps2 if args.slew_up is None else args.slew_up
        down = airframe.response.accel_max_mps2 if args.slew_down is None else args.slew_down
        law_airframe = None
        if not args.no_law and up == down:
            law_airframe = args.airframe if up == airframe.response.accel_max_mps2 else \
                variant_airframe(airframe, Path(tmp) / "profile", up)
        for name in args.scenarios:
            t0 = time.perf_counter()
            row = bound_scenario(name, args, airframe, law_airframe)
            row["wall_s"] = round(time.perf_counter() - t0, 1)
            rows.append(row)
            print(f"oracle_bound: {row['scenario']} done in {row['wall_s']} s", file=sys.stderr)
    profile = {"airframe": airframe.name, "slew_up_mps2": up, "slew_down_mps2": down,
               "preview_s": args.preview_s or "full", "causal_horizon_s": args.causal_horizon_s,
               "rate_weight": args.rate_weight}
    if args.json:
        print(json.dumps({"profile": profile, "scenarios": rows}, indent=1))
    else:
        print(f"profile: {profile}")
        print(format_table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
