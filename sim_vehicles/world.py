"""The counter-drone world of the paper (Section V): truth state, dynamics, sensing, reward.

One ``World`` holds every entity as numpy arrays and one seeded ``numpy.random.Generator``; the
same scenario and seed give the same trial bit for bit. ``step`` applies the allies' actions
``u_t`` to the state ``x_t`` and returns the reward ``r(x_t, u_t)``; the state becomes ``x_{t+1}``
and the sensors observe it. See ``docs/model.md`` for the equations and the choices made where
the paper is silent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sim_vehicles.attacker import ROLE_DECOY, EnemyState, spawn_enemies
from sim_vehicles.params import WorldParams
from sim_vehicles.scenario import Scenario
from sim_vehicles.geometry import norm2d, wrap_angle
from sim_vehicles.sensors import Detections, SensorTable, allowed_pairs, kernels, sense

OUTCOMES = ("success", "defeat", "timeout")


@dataclass
class AllyActions:
    """The action u_t of every ally (paper Section V-A3) and of the ground radars.

    Arrays of length n_allies (``gr_rate``: n_ground_radars). Out-of-range values are clipped and
    NaN is read as 0 / off, so that a bad command can never corrupt the state.
    """

    speed_ratio: np.ndarray  # u^SR in [0, 1]
    move_angle_rad: np.ndarray  # u^MA in [-pi, pi]
    heading_rate: np.ndarray  # u^heading in [-1, 1]
    eo_rate: np.ndarray  # u^EO in [-1, 1]
    radar_on: np.ndarray  # u^ER
    emp: np.ndarray  # u^EMP
    jam: np.ndarray  # u^EJ
    spoof: np.ndarray  # u^GPSS
    hack: np.ndarray  # u^EH
    gr_rate: np.ndarray  # u^GR in [-1, 1]

    @staticmethod
    def hold(n_allies: int, n_gr: int = 1) -> "AllyActions":
        """Hover in place, radars on and scanning, no effector."""
        z = np.zeros(n_allies)
        f = np.zeros(n_allies, dtype=bool)
        return AllyActions(
            speed_ratio=z.copy(), move_angle_rad=z.copy(), heading_rate=z.copy(), eo_rate=z.copy(),
            radar_on=np.ones(n_allies, dtype=bool), emp=f.copy(), jam=f.copy(), spoof=f.copy(),
            hack=f.copy(), gr_rate=np.ones(n_gr),
        )

    def sanitized(self) -> "AllyActions":
        """A copy with every value in its domain: clipped, angles wrapped, NaN read as 0 / off
        (one compiled pass, ``kernels.sanitize``)."""
        cols = [np.asarray(x) for x in (self.speed_ratio, self.move_angle_rad, self.heading_rate, self.eo_rate,
                                        self.radar_on, self.emp, self.jam, self.spoof, self.hack)]
        n = cols[0].shape
        if len(n) != 1 or len({c.shape for c in cols}) != 1:
            raise ValueError(f"AllyActions: the per-ally arrays differ in shape ({', '.join(str(c.shape) for c in cols)})")
        gr = np.asarray(self.gr_rate, dtype=float).reshape(-1)
        sr, ma, hr, eo, flags, gr = kernels().sanitize(*cols, gr)
        return AllyActions(
            speed_ratio=sr, move_angle_rad=ma, heading_rate=hr, eo_rate=eo,
            radar_on=flags[0], emp=flags[1], jam=flags[2], spoof=flags[3], hack=flags[4], gr_rate=gr,
        )


@dataclass
class AllyState:
    """Truth state of the ally drones (paper Section V-A3), one row per ally."""

    pos_m: np.ndarray  # (N, 2) p^i
    heading_rad: np.ndarray  # (N,) phi^i
    eo_rad: np.ndarray  # (N,) phi^{i,EO} relative to the heading
    functional: np.ndarray  # (N,) f^i
    gcs_controlled: np.ndarray  # (N,) g^i: within the ally GCS's operating range
    gcs_pos_m: np.ndarray  # (N, 2) p^{i,GC}
    radar_on: np.ndarray  # (N,) radar-enabled^i
    emp_used: np.ndarray  # (N,) emp-used^i
    home_m: np.ndarray  # (N, 2) spawn point (return-home target of the MAVLink failsafe)
    vel_m_s: np.ndarray  # (N, 2) velocity of the last tick


@dataclass
class StepResult:
    """What one tick produced."""

    reward: float  # team reward x_ab (r_tracking + r_neutralization)
    ally_rewards: np.ndarray  # (N,) the same, decomposed per ally
    neutralized: np.ndarray  # enemy indices neutralized by an effector this tick
    lost_link: np.ndarray  # enemy indices that died leaving their GCS's range this tick
    emp_destroyed: np.ndarray  # ally indices destroyed by their own EMP this tick
    terminated: bool
    truncated: bool
    outcome: str | None  # success | defeat | timeout, once terminated or truncated


@dataclass
class World:
    """The simulated world of one trial. ``reset`` draws a configuration; ``step`` advances a tick."""

    scenario: Scenario
    seed: int | None = None
    allies: AllyState = field(init=False)
    enemies: EnemyState = field(init=False)
    gr_heading_rad: np.ndarray = field(init=False)
    tick: int = field(init=False)
    alive: bool = field(init=False)  # x_ab
    outcome: str | None = field(init=False)
    detections: Detections = field(init=False)
    sensors: SensorTable = field(init=False)

    def __post_init__(self) -> None:
        self.reset(self.seed)

    @property
    def params(self) -> WorldParams:
        return self.scenario.params

    @property
    def n_allies(self) -> int:
        return self.allies.pos_m.shape[0]

    @property
    def n_enemies(self) -> int:
        return self.enemies.pos_m.shape[0]

    @property
    def n_gr(self) -> int:
        return self.gr_heading_rad.shape[0]

    @property
    def t_s(self) -> float:
        return self.tick * self.params.dt_s

    def reset(self, seed: int | None = None) -> None:
        """Draw a new configuration from the scenario with a fresh generator seeded by ``seed``."""
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        p = self.params
        spec = self.scenario.allies
        rng = self.rng
        n = int(rng.integers(spec.count[0], spec.count[1] + 1))
        r = rng.uniform(*spec.spawn_radius_m, size=n)
        a = rng.uniform(-math.pi, math.pi, size=n)
        gc = np.asarray(p.p_gc_m, dtype=float)
        pos = gc + r[:, None] * np.stack((np.cos(a), np.sin(a)), axis=1)
        self.allies = AllyState(
            pos_m=pos,
            heading_rad=rng.uniform(-math.pi, math.pi, size=n),
            eo_rad=np.zeros(n),
            functional=np.ones(n, dtype=bool),
            gcs_controlled=np.ones(n, dtype=bool),
            gcs_pos_m=np.repeat(gc[None, :], n, axis=0),
            radar_on=np.ones(n, dtype=bool),
            emp_used=np.zeros(n, dtype=bool),
            home_m=pos.copy(),
            vel_m_s=np.zeros((n, 2)),
        )
        self.enemies = spawn_enemies(rng, self.scenario.enemies, p)
        self.gr_heading_rad = rng.uniform(-math.pi, math.pi, size=len(p.p_gr_m))
        self.tick = 1
        self.alive = True
        self.outcome = None
        self._derive()

    def set_state(self, allies: AllyState | None = None, enemies: EnemyState | None = None,
                  gr_heading_rad: np.ndarray | None = None, tick: int | None = None) -> None:
        """Replace parts of the truth state (hand-built test cases, replays); the rest is kept."""
        if allies is not None:
            self.allies = allies
        if enemies is not None:
            self.enemies = enemies
        if gr_heading_rad is not None:
            self.gr_heading_rad = np.asarray(gr_heading_rad, dtype=float)
        if tick is not None:
            self.tick = tick
        self.alive, self.outcome = True, None
        self._derive()

    def _derive(self) -> None:
        """Caches that depend on the configuration, and the sensors' view of tick 1."""
        p = self.params
        n, ne = self.n_allies, self.n_enemies
        self.sensors = SensorTable.build(p, n)
        self._gr_pos = np.asarray(p.p_gr_m, dtype=float).reshape(-1, 2)
        self._p_ra = np.asarray(p.p_ra_m, dtype=float)
        self._egcs_pos = np.nan_to_num(self.enemies.gcs_pos_m)
        rf = np.concatenate((np.zeros(n, dtype=bool), self.enemies.gcs_controlled))
        owner = np.concatenate((np.arange(n), np.full(ne, -2)))
        self._pair_allowed = allowed_pairs(self.sensors, rf, owner)
        self._target_payload = np.concatenate((np.full(n, -1), self.enemies.payload))
        self._update_control()
        self.detections = self._sense()

    # -- dynamics -------------------------------------------------------------------------

    def _update_control(self) -> None:
        a = self.allies
        d = norm2d(a.pos_m - a.gcs_pos_m)
        a.gcs_controlled = d <= self.params.r_gc_m

    def attacker_command(self) -> np.ndarray:
        """The scripted attacker's velocity command for every enemy at this tick, (E, 2) m/s.

        The red link carries exactly this to the enemy vehicles; ``step`` uses it when it is not
        given an ``enemy_vel_m_s`` of its own.
        """
        a, e, spec = self.allies, self.enemies, self.scenario.enemies
        return kernels().attacker(e.pos_m, e.speed_m_s, e.role, e.functional, e.launch_tick, self.tick, a.pos_m,
                                  a.functional, self._p_ra, self.params.dt_s, ROLE_DECOY, spec.decoy.standoff_m,
                                  spec.decoy.evade_range_m)

    def _recall(self, act: AllyActions) -> None:
        """An ally out of its GCS's range is not controlled (g = 0): it flies back toward the GCS
        at full speed and fires nothing (changes the sanitized ``act`` in place)."""
        a = self.allies
        lost = ~a.gcs_controlled
        if lost.any():
            back = a.gcs_pos_m[lost] - a.pos_m[lost]
            act.speed_ratio[lost] = 1.0
            act.move_angle_rad[lost] = np.arctan2(back[:, 1], back[:, 0])
            act.emp[lost] = act.jam[lost] = act.spoof[lost] = act.hack[lost] = False

    def _end_tick(self, in_ra: bool) -> tuple[bool, bool]:
        """Termination on x_{t+1} (an enemy in the restricted area: defeat; none left: success;
        past the time-out: truncated), then the sensors' view of it. Returns ``terminated,
        truncated``."""
        ends = self._termination(in_ra, bool(self.enemies.functional.any()))
        self.detections = self._sense()
        return ends

    def _emp_destroyed(self, emp: np.ndarray) -> np.ndarray:
        """EMP auto-destruction: one Bernoulli draw per ally firing its EMP (``emp``; see
        docs/model.md), and nothing else of the tick draws before the sensors. No draw when none
        fires (a draw of none leaves the generator as it was). Returns the allies destroyed."""
        fired = np.flatnonzero(emp)
        return fired[self.rng.random(fired.size) < self.params.pr_empd] if fired.size else fired

    def _termination(self, in_ra: bool, any_enemy: bool) -> tuple[bool, bool]:
        """Termination on x_{t+1}: an enemy in the restricted area is a defeat, none left a
        success, past the time-out truncated. Sets ``outcome`` and ``alive``; returns
        ``terminated, truncated``."""
        terminated = truncated = False
        if in_ra:
            self.outcome, terminated = "defeat", True
        elif not any_enemy:
            self.outcome, terminated = "success", True
        elif self.tick > self.params.timeout_ticks:
            self.outcome, truncated = "timeout", True
        self.alive = not (terminated or truncated)
        return terminated, truncated

    def step(self, actions: AllyActions, enemy_vel_m_s: np.ndarray | None = None) -> StepResult:
        """Apply u_t to x_t: reward r(x_t, u_t), then x_{t+1}, then the sensors' o_{t+1}.

        ``enemy_vel_m_s`` is the enemies' commanded velocity as it arrived over the red link;
        by default the scripted attacker's command of this tick. Dead or grounded enemies and
        speeds above each enemy's own top speed are held to what the enemy can do.
        """
        n, ne = self.n_allies, self.n_enemies
        if not self.alive:  # absorbing state: nothing moves, nothing is earned
            empty = np.zeros(0, dtype=np.int64)
            return StepResult(0.0, np.zeros(n), empty, empty, empty, True, False, self.outcome)
        p = self.params
        a, e = self.allies, self.enemies
        if type(actions) is AllyActions and a.gcs_controlled.all():
            cols = (actions.speed_ratio, actions.move_angle_rad, actions.heading_rate, actions.eo_rate, actions.radar_on,
                    actions.emp, actions.jam, actions.spoof, actions.hack, actions.gr_rate)
            shape, gr_shape = (n,), (self.n_gr,)
            if all(type(c) is np.ndarray and c.shape == shape for c in cols[:-1]) and type(cols[-1]) is np.ndarray \
                    and cols[-1].shape == gr_shape:
                return self._step_one_pass(cols, enemy_vel_m_s)
        act = actions.sanitized()
        enemy_cmd = self.attacker_command() if enemy_vel_m_s is None else enemy_vel_m_s
        self._recall(act)
        f_a = a.functional
        act.emp &= f_a  # a dead ally fires nothing (and, below, does not move)
        destroyed = self._emp_destroyed(act.emp)
        k = kernels()

        # reward r(x_t, u_t) and neutralization f^ED_{t+1} (compiled; the tanh stays numpy's)
        tanh_d = np.tanh(k.track_distances(a.pos_m, e.pos_m, p.tanh_scale_m))
        tanh_u = np.tanh(np.abs(act.move_angle_rad) + np.abs(act.speed_ratio))
        ally_rewards, hit, out_of_link = k.reward(
            a.pos_m, e.pos_m, f_a, e.functional, e.payload, act.emp, act.jam, act.hack, act.spoof, e.spoof_immune,
            e.gcs_controlled, tanh_d, tanh_u, p.r_n_m, self._egcs_pos, p.r_egcs_m)
        e.functional = e.functional & ~hit & ~out_of_link
        a.emp_used = a.emp_used | act.emp
        a.functional = f_a.copy()
        a.functional[destroyed] = False

        # motion of the allies (only functional ones move) and of the ground radars
        a.pos_m, a.vel_m_s, a.heading_rad, a.eo_rad, a.gcs_controlled = k.move_allies(
            a.pos_m, a.heading_rad, a.eo_rad, f_a, act.speed_ratio, np.cos(act.move_angle_rad), np.sin(act.move_angle_rad),
            act.heading_rate, act.eo_rate,
            p.v_sr_max_m_s, p.v_as_max_rad_s, p.v_eo_max_rad_s, p.eo_max_rad, p.dt_s, a.gcs_pos_m, p.r_gc_m)
        a.radar_on = act.radar_on.copy()
        self.gr_heading_rad = wrap_angle(self.gr_heading_rad + p.v_gr_max_rad_s * act.gr_rate * p.dt_s)

        # motion of the enemies: the attacker's command computed on x_t (within each enemy's
        # speed already), or the red link's, held to what each enemy can do
        own = enemy_vel_m_s is None
        vel = enemy_cmd if own else np.array(enemy_cmd, dtype=float).reshape(ne, 2)
        e.pos_m, in_ra = k.move_enemies(e.pos_m, vel, not own, e.speed_m_s, e.functional, e.launch_tick, self.tick,
                                        p.dt_s, self._p_ra, p.r_ra_m)
        e.vel_m_s = vel
        self.tick += 1

        # termination on x_{t+1}
        terminated, truncated = self._end_tick(in_ra)
        return StepResult(
            reward=float(ally_rewards.sum()),
            ally_rewards=ally_rewards,
            neutralized=np.flatnonzero(hit),
            lost_link=np.flatnonzero(out_of_link),
            emp_destroyed=destroyed,
            terminated=terminated,
            truncated=truncated,
            outcome=self.outcome,
        )

    def _step_one_pass(self, cols: tuple, enemy_vel_m_s: np.ndarray | None) -> StepResult:
        """``step`` when every ally is within its GCS's range (nothing to recall) and the actions
        are arrays of the right lengths: the same operations in two compiled passes
        (``kernels.step_actions``, ``kernels.step_motion``) around numpy's tanh, cosine and sine
        and the EMP's draw (the same state and result bit for bit:
        ``tests/sim_vehicles/test_world_kernels.py``)."""
        p, a, e, k = self.params, self.allies, self.enemies, kernels()
        enemy_cmd = self.attacker_command() if enemy_vel_m_s is None else enemy_vel_m_s
        f_a = a.functional
        sr, ma, hr, eo, flags, gr, d, u = k.step_actions(*cols, f_a, a.pos_m, e.pos_m, p.tanh_scale_m)
        destroyed = self._emp_destroyed(flags[1])
        own = enemy_vel_m_s is None
        vel = enemy_cmd if own else np.array(enemy_cmd, dtype=float).reshape(self.n_enemies, 2)
        (ally_rewards, hit, out_of_link, e.functional, a.emp_used, a.functional, a.pos_m, a.vel_m_s, a.heading_rad,
         a.eo_rad, a.gcs_controlled, self.gr_heading_rad, e.pos_m, in_ra, any_enemy, sensor_pos, sensor_heading, active,
         target_pos, visible) = k.step_motion(
            a.pos_m, e.pos_m, f_a, e.functional, e.payload, flags, e.spoof_immune, e.gcs_controlled, np.tanh(d),
            np.tanh(u), p.r_n_m, self._egcs_pos, p.r_egcs_m, a.emp_used, destroyed, a.heading_rad, a.eo_rad, sr,
            np.cos(ma), np.sin(ma), hr, eo, p.v_sr_max_m_s, p.v_as_max_rad_s, p.v_eo_max_rad_s, p.eo_max_rad, p.dt_s,
            a.gcs_pos_m, p.r_gc_m, self._gr_pos, self.gr_heading_rad, p.v_gr_max_rad_s, gr, vel, not own, e.speed_m_s,
            e.launch_tick, self.tick, self._p_ra, p.r_ra_m)
        a.radar_on = flags[0].copy()
        e.vel_m_s = vel
        self.tick += 1
        terminated, truncated = self._termination(in_ra, any_enemy)
        self.detections = self._sense_of(sensor_pos, sensor_heading, active, target_pos, visible)
        return StepResult(
            reward=float(ally_rewards.sum()), ally_rewards=ally_rewards, neutralized=np.flatnonzero(hit),
            lost_link=np.flatnonzero(out_of_link), emp_destroyed=destroyed, terminated=terminated,
            truncated=truncated, outcome=self.outcome,
        )

    # -- sensing --------------------------------------------------------------------------

    def _sense(self) -> Detections:
        a, e = self.allies, self.enemies
        # every sensor's position, heading and activity, the targets and their visibility (compiled)
        sensor_pos, sensor_heading, active, target_pos, visible = kernels().sensor_state(
            self._gr_pos, self.gr_heading_rad, a.pos_m, a.heading_rad, a.eo_rad, a.functional, a.radar_on, e.pos_m,
            e.functional, e.launch_tick, self.tick)
        return self._sense_of(sensor_pos, sensor_heading, active, target_pos, visible)

    def _sense_of(self, sensor_pos, sensor_heading, active, target_pos, visible) -> Detections:
        """The sensors' detections of this tick from their inputs (``kernels.sensor_state``'s)."""
        return sense(self.rng, self.params, self.sensors, self.t_s, sensor_pos, sensor_heading, active,
                     target_pos, visible, self._pair_allowed, self._target_payload, self.n_allies)

    # -- views ----------------------------------------------------------------------------

    def summary(self) -> dict:
        """Counts of the trial so far (for printing and JSON)."""
        return {
            "outcome": self.outcome,
            "ticks": self.tick - 1,
            "allies": self.n_allies,
            "enemies": self.n_enemies,
            "neutralized": int((~self.enemies.functional).sum()),
            "allies_lost": int((~self.allies.functional).sum()),
        }
