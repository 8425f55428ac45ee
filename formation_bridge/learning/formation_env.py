"""A formation of one leader and K followers over the batched kinematic world (``followers:`` scenarios).

:class:`FormationFleetEnv` is :class:`~formation_bridge.learning.env.FormationVecEnv` on K * N
pair-worlds (:class:`~formation_bridge.sim.kinematic.FormationWorld`): pair ``k * N + i`` is
follower k of formation i with the aircraft it follows. Everything the pair env does per world
it does per follower, on that follower's own sensing only: its relative sensor's fixes of the
aircraft it follows (noise, rate, latency, dropouts; one EKF per follower with ``estimator:
ekf``), that aircraft's broadcast (airspeed, climb, roll, heading and its airspeed target: the
leader's programme, or a follower's last airspeed command), and its slot as the set-point.

Separation. Each follower's sensor also detects every other aircraft within
:data:`NEIGHBOUR_RANGE_M` (one noisy fix per control step, inverted with that aircraft's noisy
broadcast heading, as the followed one's); the guidance law keeps each clear as it keeps the
followed aircraft (:func:`~formation_bridge.control.guidance.avoid_neighbours`). Whatever the
controller (the law, a policy), where the law on those neighbours changes its command the law's
command is flown: the separation guard of the bridge, for the aircraft the follower does not
follow. Away from a neighbour the controller's own action is flown, bit for bit.

A formation ends as one: when any follower's pair ends (collision, lost), or when any two of its
aircraft come within ``collision_range_m``. ``info["nearest_m"]`` is each follower's distance to
the nearest other aircraft. With K = 1 every number is the pair env's (tests/test_formations.py).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from formation_bridge.control.guidance import Neighbours, guidance_action
from formation_bridge.errors import InputError
from formation_bridge.learning.env import MAX_SEGMENTS, EnvConfig, FormationVecEnv
from formation_bridge.physics.relative import formation_offset_ned
from formation_bridge.scenarios import (
    LEADER_NAME,
    SLOT_SEPARATION_MIN_M,
    FollowerSpec,
    ProgramTable,
    load_scenario,
    sample_program,
)
from formation_bridge.sensors import add_noise, measure_body, measurement_to_relative
from formation_bridge.sim.kinematic import CHI_, CLIMB_, D_, E_, N_, PHI_, V_, FormationWorld, view

NEIGHBOUR_RANGE_M = 100.0
"""How far a follower's sensor detects the aircraft it does not follow, m: 10 s of the law's lookahead
at 10 m/s of closing speed."""
START_SEPARATION_M = SLOT_SEPARATION_MIN_M
"""A start that puts a follower this close to any aircraft but the one it follows is drawn again."""
START_DRAWS = 100


def formation_references(slots: tuple[FollowerSpec, ...]) -> tuple[int, ...]:
    """The aircraft index each follower follows (0: the leader; k + 1: follower k of ``slots``)."""
    index = {LEADER_NAME: 0, **{f.name: k + 1 for k, f in enumerate(slots)}}
    return tuple(index[f.follows] for f in slots)


class FormationFleetEnv(FormationVecEnv):
    """``n_formations`` formations of one ``followers:`` scenario as K * N pair-worlds (module doc);
    no autoreset (evaluation). ``obs``, actions, rewards and ``info`` are per follower (K * N, ...)."""

    FORMATIONS = True

    def __init__(self, config: EnvConfig, n_formations: int, seed: int | None = None) -> None:
        if len(config.scenarios) != 1:
            raise InputError("a formation env flies one scenario", key="scenarios")
        if config.sim != "kinematic":
            raise InputError("formations fly in the kinematic world (eval --sim kinematic)", key="sim")
        self.scenario = load_scenario(config.scenarios[0])
        self.slots = self.scenario.slots()
        self.follower_names = tuple(f.name for f in self.slots)
        self.references = formation_references(self.slots)
        self.k, self.n_formations = len(self.slots), n_formations
        super().__init__(replace(config, start_range_m=None), self.k * n_formations, seed, autoreset=False)
        env = self.airframe.envelope
        self.world.program = ProgramTable([[(1.0, env.airspeed_min_mps, 0.0, 0.0)]] * n_formations, MAX_SEGMENTS)
        # each follower's neighbours: every aircraft but itself and the one it follows
        self._others = np.array([[a for a in range(1 + self.k) if a not in (k + 1, ref)]
                                 for k, ref in enumerate(self.references)], dtype=np.int64).reshape(self.k, -1)

    def _make_world(self, n_worlds: int) -> FormationWorld:
        return FormationWorld(self.airframe, self.n_formations, self.references, self.dt_s, self.autopilot_profile)

    def _followed_airspeed_target(self) -> np.ndarray:
        return self.world.followed_airspeed_target()

    # -- episode start ---------------------------------------------------------------------

    def _place(self, mask: np.ndarray, rows: np.ndarray) -> None:
        """Draw whole formations (``mask`` must cover all followers of each): each follower starts
        relative to the aircraft it follows, in flying order, drawn again if it starts within
        :data:`START_SEPARATION_M` of any other aircraft."""
        formations = np.unique(rows % self.n_formations)
        if not np.array_equal(np.sort(rows), np.sort(self._pairs_of(formations))):
            raise ValueError("FormationFleetEnv: reset whole formations only")
        state = np.zeros((7, 1 + self.k, len(formations)))
        wind = np.zeros((3, len(formations)))
        for j, i in enumerate(formations.tolist()):
            scn = self._draw_scenario()
            program = sample_program(scn, self.rng)
            self.world.program.set_world(i, program)
            start = scn.leader.start
            state[CHI_, 0, j] = math.radians(float(start.course_deg.sample(self.rng)))
            state[[N_, E_, D_], 0, j] = (0.0, 0.0, -start.altitude_m)
            state[V_, 0, j] = start.airspeed_mps
            state[PHI_, 0, j] = program[0].roll_rad  # the leader starts established on its programme
            state[CLIMB_, 0, j] = program[0].climb_mps
            for k, slot in enumerate(self.slots):
                self._place_follower(state[:, :, j], k, slot)
                p = k * self.n_formations + i
                self.r_d[p] = slot.formation.range_m
                self.eta_l_d[p] = slot.formation.eta_l_rad
                self.xi_f_d[p] = slot.formation.xi_f_rad
                self.episode_steps[p] = self.config.episode_steps or int(round(scn.duration_s * self.control_hz))
                self.scenario_names[p] = scn.name
            wind[:, j] = scn.wind.ned
        self.world.place(formations, state, wind)

    def _place_follower(self, x: np.ndarray, k: int, slot: FollowerSpec) -> None:
        """Draw follower k's start into ``x`` (7, 1 + K), relative to its placed reference (the pair's draws,
        in the pair's order); again while it starts too close to an aircraft it does not follow."""
        ref, fs = self.references[k], slot.start
        placed = [a for a in range(k + 1) if a != ref]  # the leader and the followers before k
        for _ in range(START_DRAWS):
            rng_m = float(fs.range_m.sample(self.rng))
            eta = math.radians(float(fs.eta_l_deg.sample(self.rng)))
            xi = math.radians(float(fs.xi_f_deg.sample(self.rng)))
            p_f = formation_offset_ned(x[[N_, E_, D_], ref], x[CHI_, ref], rng_m, eta, xi)
            gaps = [float(np.linalg.norm(p_f - x[[N_, E_, D_], a])) for a in placed]
            if all(g >= START_SEPARATION_M for g in gaps):
                break
        else:
            raise InputError(f"{START_DRAWS} draws of {slot.name}'s start all came within {START_SEPARATION_M:g} m "
                             "of another aircraft", source=self.scenario.name, key="followers")
        x[[N_, E_, D_], k + 1] = p_f
        x[V_, k + 1] = float(fs.airspeed_mps.sample(self.rng))
        x[CHI_, k + 1] = np.mod(x[CHI_, ref] + math.radians(float(fs.course_offset_deg.sample(self.rng))), 2 * np.pi)

    def _pairs_of(self, formations: np.ndarray) -> np.ndarray:
        return (np.arange(self.k)[:, None] * self.n_formations + formations[None, :]).reshape(-1)

    # -- separation --------------------------------------------------------------------------

    def neighbours(self) -> Neighbours | None:
        """What each follower's sensor detects of the aircraft it does not follow, (K - 1, K * N); None
        with one follower (there are none: nothing is drawn)."""
        if self._others.shape[1] == 0:
            return None
        n, m = self.n_formations, self._others.shape[1]
        st = self.world.state  # (7, 1 + K, N)
        own = view(self.world.x, 1)
        # neighbour j of follower k in formation i: aircraft others[k, j]; rows (M, K * N)
        idx = np.repeat(self._others.T, n, axis=1)  # (M, K * N)
        cols = np.tile(np.arange(n), self.k)[None, :].repeat(m, axis=0)
        p_nb = np.stack([st[N_][idx, cols], st[E_][idx, cols], st[D_][idx, cols]], axis=-1)
        gamma_f = own.gamma_rad
        meas = add_noise(measure_body(p_nb, own.position_ned, own.phi_rad, gamma_f, own.chi_rad), self.sensor, self.rng)
        heading = st[CHI_][idx, cols] + self.sensor.sigma_eta_rad * self.rng.standard_normal((m, self.n))
        rel = measurement_to_relative(meas, own.phi_rad, gamma_f, own.chi_rad, heading)
        airspeed = st[V_][idx, cols] + self.sensor.sigma_v_mps * self.rng.standard_normal((m, self.n))
        return Neighbours(rel.r, rel.eta_l, rel.eta_f, rel.xi_f, airspeed, st[PHI_][idx, cols],
                          rel.r <= NEIGHBOUR_RANGE_M)

    def separate(self, action: np.ndarray) -> np.ndarray:
        """``action`` (K * N, A) with the law's action where the law on the neighbours changes it."""
        nb = self.neighbours()
        if nb is None:
            return action
        gains = self.config.action.base_gains
        alone = guidance_action(self._last_inputs, self.airspeed_range, self.roll_max_rad, gains)
        clear = guidance_action(self._last_inputs, self.airspeed_range, self.roll_max_rad, gains, nb)
        changed = np.any(clear != alone, axis=1)
        out = np.array(action, dtype=float, copy=True)
        out[changed, :2] = clear[changed]
        self.guard_steps += changed
        return out

    def compose(self, residual: np.ndarray) -> np.ndarray:
        return self.separate(super().compose(residual))

    # -- stepping ----------------------------------------------------------------------------

    def reset(self, seed: int | None = None, mask: np.ndarray | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        out = super().reset(seed, mask)
        self.guard_steps = np.zeros(self.n, dtype=np.int64)
        return out

    def step(self, action: np.ndarray):
        action = np.asarray(action, dtype=float).reshape(self.n, self.action_size)
        if self.config.action.base == "none":  # (a residual's applied action is separated in compose)
            action = self.separate(np.clip(action, -1.0, 1.0)) if np.all(np.isfinite(action)) else action
        obs, rew, terminated, truncated, info = super().step(action)
        gap = self.world.separations()  # (1 + K, 1 + K, N)
        collided = gap.min(axis=(0, 1)) < self.config.collision_range_m
        ended = terminated.reshape(self.k, self.n_formations).any(axis=0) | collided
        terminated = np.tile(ended, self.k)
        truncated = truncated & ~terminated
        info["nearest_m"] = self._nearest(gap, info["e_r"])
        info["collision"] = np.tile(collided, self.k)
        return obs, rew, terminated, truncated, info

    def _nearest(self, gap: np.ndarray, e_r: np.ndarray) -> np.ndarray:
        """Each follower's distance to the nearest other aircraft (K * N,): the followed one's as the pair's
        metrics take it (e_r + r_d), the others' from the world."""
        followed = e_r + self.r_d
        if self._others.shape[1] == 0:
            return followed
        rows = np.arange(1, 1 + self.k)
        others = gap[rows[:, None], self._others].min(axis=1).reshape(-1)  # (K, N) -> (K * N,)
        return np.minimum(followed, others)
