"""The counter-drone world of the paper (Section V): truth state, dynamics, sensing, reward.

One ``World`` holds every entity as numpy arrays and one seeded ``numpy.random.Generator``; the
same scenario and seed give the same trial bit for bit. ``step`` applies the allies' actions
``u_t`` to the state ``x_t`` and returns the reward ``r(x_t, u_t)``; the state becomes ``x_{t+1}``
and the sensors observe it. See ``docs/model.md`` for the equations and the choices made where
the paper is silent.

The tick's loops are kernels (``sim_vehicles.compiled``): their readable forms, with the model's
equations, are in ``motion`` (the actions' domain, the drones' motion), ``reward`` (r(x_t, u_t),
the effectors), ``sensors`` (the scene, the detections), ``attacker`` (the enemies' command) and
``onepass`` (the tick in two passes); ``CUAS_KERNELS=0`` runs them instead of the compiled ones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sim_vehicles.attacker import AttackPlan, EnemyState, attacker, spawn_enemies
from sim_vehicles.geometry import norm2d, wrap_angle
from sim_vehicles.motion import move_allies, move_enemies, sanitize
from sim_vehicles.onepass import step_actions, step_motion
from sim_vehicles.params import WorldParams
from sim_vehicles.reward import reward, track_distances
from sim_vehicles.scenario import Scenario
from sim_vehicles.sensors import Detections, SensorSetup, SensorState, SensorTable, allowed_pairs, sense, sensor_state
from sim_vehicles.state import Actions, Allies, Enemies, GroundRadars, ModelParams, TickInputs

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
    def hold(n_allies: int, n_gr: int = 1) -> AllyActions:
        """Hover in place, radars on and scanning, no effector."""
        z = np.zeros(n_allies)
        f = np.zeros(n_allies, dtype=bool)
        return AllyActions(
            speed_ratio=z.copy(),
            move_angle_rad=z.copy(),
            heading_rate=z.copy(),
            eo_rate=z.copy(),
            radar_on=np.ones(n_allies, dtype=bool),
            emp=f.copy(),
            jam=f.copy(),
            spoof=f.copy(),
            hack=f.copy(),
            gr_rate=np.ones(n_gr),
        )

    def sanitized(self) -> AllyActions:
        """A copy with every value in its domain: clipped, angles wrapped, NaN read as 0 / off
        (``motion.sanitize``)."""
        cols = [
            np.asarray(x)
            for x in (
                self.speed_ratio,
                self.move_angle_rad,
                self.heading_rate,
                self.eo_rate,
                self.radar_on,
                self.emp,
                self.jam,
                self.spoof,
                self.hack,
            )
        ]
        n = cols[0].shape
        if len(n) != 1 or len({c.shape for c in cols}) != 1:
            raise ValueError(
                f"AllyActions: the per-ally arrays differ in shape ({', '.join(str(c.shape) for c in cols)})"
            )
        gr = np.asarray(self.gr_rate, dtype=float).reshape(-1)
        return AllyActions(*sanitize(Actions(*cols, gr)))

    def arrays(self) -> Actions:
        """The same arrays as the kernels take them."""
        return Actions(
            self.speed_ratio,
            self.move_angle_rad,
            self.heading_rate,
            self.eo_rate,
            self.radar_on,
            self.emp,
            self.jam,
            self.spoof,
            self.hack,
            self.gr_rate,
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

    def set_state(
        self,
        allies: AllyState | None = None,
        enemies: EnemyState | None = None,
        gr_heading_rad: np.ndarray | None = None,
        tick: int | None = None,
    ) -> None:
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
        self._egcs_pos = np.nan_to_num(self.enemies.gcs_pos_m)
        rf = np.concatenate((np.zeros(n, dtype=bool), self.enemies.gcs_controlled))
        owner = np.concatenate((np.arange(n), np.full(ne, -2)))
        self._pair_allowed = allowed_pairs(self.sensors, rf, owner)
        self._target_payload = np.concatenate((np.full(n, -1), self.enemies.payload))
        self._sensing = SensorSetup.of(self.sensors, p, self._pair_allowed, self._target_payload, n)
        self._model_params = ModelParams.of(p)
        self._plan = AttackPlan.of(self.scenario.enemies, p, self.enemies)
        self._update_control()
        self.detections = self._sense()

    def _views(self) -> tuple[Allies, Enemies]:
        """The truth state x_t as the kernels take it (the state's own arrays, not copies)."""
        a, e = self.allies, self.enemies
        return (
            Allies(a.pos_m, a.heading_rad, a.eo_rad, a.functional, a.gcs_pos_m, a.radar_on, a.emp_used),
            Enemies(
                e.pos_m,
                e.payload,
                e.gcs_controlled,
                self._egcs_pos,
                e.functional,
                e.speed_m_s,
                e.launch_tick,
                e.role,
                e.spoof_immune,
            ),
        )

    # -- dynamics -------------------------------------------------------------------------

    def _update_control(self) -> None:
        a = self.allies
        d = norm2d(a.pos_m - a.gcs_pos_m)
        a.gcs_controlled = d <= self.params.r_gc_m

    def attacker_command(self) -> np.ndarray:
        """The scripted attacker's velocity command for every enemy at this tick, (E, 2) m/s
        (``attacker.attacker``).

        The red link carries exactly this to the enemy vehicles; ``step`` uses it when it is not
        given an ``enemy_vel_m_s`` of its own.
        """
        allies, enemies = self._views()
        return attacker(enemies, allies, self.tick, self._plan)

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

    def _emp_destroyed(self, fired: np.ndarray) -> np.ndarray:
        """EMP auto-destruction: one Bernoulli draw per ally firing its EMP (the indices ``fired``;
        see docs/model.md), and nothing else of the tick draws before the sensors. No draw when
        none fires (a draw of none leaves the generator as it was). Returns the allies destroyed."""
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
        one_pass = self._one_pass_actions(actions)
        if one_pass is not None:
            return self._step_one_pass(one_pass, enemy_vel_m_s)
        p, a, e = self.params, self.allies, self.enemies
        act = actions.sanitized()
        enemy_cmd = self.attacker_command() if enemy_vel_m_s is None else enemy_vel_m_s
        self._recall(act)
        f_a = a.functional
        act.emp &= f_a  # a dead ally fires nothing (and, below, does not move)
        destroyed = self._emp_destroyed(np.flatnonzero(act.emp))
        allies, enemies = self._views()
        u = act.arrays()
        # the attacker's command computed on x_t (within each enemy's speed already), or the red
        # link's, held to what each enemy can do
        own = enemy_vel_m_s is None
        vel = enemy_cmd if own else np.array(enemy_cmd, dtype=float).reshape(ne, 2)
        inputs = TickInputs(
            tanh_track=np.tanh(track_distances(a.pos_m, e.pos_m, p.tanh_scale_m)),
            tanh_control=np.tanh(np.abs(act.move_angle_rad) + np.abs(act.speed_ratio)),
            cos_move=np.cos(act.move_angle_rad),
            sin_move=np.sin(act.move_angle_rad),
            destroyed=destroyed,
            enemy_vel_m_s=vel,
            enemy_limited=not own,
            tick=self.tick,
        )

        # reward r(x_t, u_t) and neutralization f^ED_{t+1}
        r = reward(allies, enemies, u, inputs, self._model_params)
        e.functional = e.functional & ~r.hit & ~r.out_of_link
        a.emp_used = a.emp_used | act.emp
        a.functional = f_a.copy()
        a.functional[destroyed] = False

        # motion of the allies (only functional ones move), of the ground radars and of the enemies
        a.pos_m, a.vel_m_s, a.heading_rad, a.eo_rad, a.gcs_controlled = move_allies(
            allies, u, inputs, self._model_params
        )
        a.radar_on = act.radar_on.copy()
        self.gr_heading_rad = wrap_angle(self.gr_heading_rad + p.v_gr_max_rad_s * act.gr_rate * p.dt_s)
        flown = move_enemies(enemies._replace(functional=e.functional), inputs, self._model_params)
        e.pos_m, e.vel_m_s = flown.pos_m, vel
        self.tick += 1

        # termination on x_{t+1}
        terminated, truncated = self._end_tick(flown.in_area)
        return StepResult(
            reward=float(r.ally_rewards.sum()),
            ally_rewards=r.ally_rewards,
            neutralized=np.flatnonzero(r.hit),
            lost_link=np.flatnonzero(r.out_of_link),
            emp_destroyed=destroyed,
            terminated=terminated,
            truncated=truncated,
            outcome=self.outcome,
        )

    def _one_pass_actions(self, actions: AllyActions) -> Actions | None:
        """``actions`` as ``_step_one_pass`` takes them, or None when the general step must run:
        some ally is out of its GCS's range (it is recalled), or the actions are not arrays of the
        right lengths."""
        if type(actions) is AllyActions and self.allies.gcs_controlled.all():
            cols = actions.arrays()
            shape = (self.n_allies,)
            for c in cols[:-1]:
                if type(c) is not np.ndarray or c.shape != shape:
                    return None
            if type(cols[-1]) is np.ndarray and cols[-1].shape == (self.n_gr,):
                return cols
        return None

    def _step_one_pass(self, actions: Actions, enemy_vel_m_s: np.ndarray | None) -> StepResult:
        """``step`` when every ally is within its GCS's range (nothing to recall): the same
        operations in two kernels (``onepass.step_actions``, ``onepass.step_motion``) around
        numpy's tanh, cosine and sine and the EMP's draw (the same state and result bit for bit:
        ``tests/sim_vehicles/test_world_kernels.py``)."""
        a, e, params = self.allies, self.enemies, self._model_params
        allies, enemies = self._views()
        own = enemy_vel_m_s is None
        terms = step_actions(actions, allies, enemies, self.tick, self._plan, params)
        enemy_cmd = terms.attacker_vel_m_s if own else enemy_vel_m_s
        act = terms.actions
        destroyed = self._emp_destroyed(terms.emp_fired)
        vel = enemy_cmd if own else np.array(enemy_cmd, dtype=float).reshape(self.n_enemies, 2)
        inputs = TickInputs(
            np.tanh(terms.track_arg),
            np.tanh(terms.control_arg),
            np.cos(act.move_angle_rad),
            np.sin(act.move_angle_rad),
            destroyed,
            vel,
            not own,
            self.tick,
        )
        out = step_motion(allies, enemies, GroundRadars(self._gr_pos, self.gr_heading_rad), act, inputs, params)
        e.functional, e.pos_m, e.vel_m_s = out.enemy_functional, out.enemy_pos_m, vel
        a.functional, a.emp_used, a.radar_on = out.ally_functional, out.emp_used, act.radar_on.copy()
        a.pos_m, a.vel_m_s, a.heading_rad, a.eo_rad = out.ally_pos_m, out.ally_vel_m_s, out.heading_rad, out.eo_rad
        a.gcs_controlled, self.gr_heading_rad = out.gcs_controlled, out.gr_heading_rad
        self.tick += 1
        terminated, truncated = self._termination(out.in_area, out.any_enemy)
        self.detections = self._sense_of(out.scene)
        return StepResult(
            reward=out.reward,
            ally_rewards=out.ally_rewards,
            neutralized=out.neutralized,
            lost_link=out.lost_link,
            emp_destroyed=destroyed,
            terminated=terminated,
            truncated=truncated,
            outcome=self.outcome,
        )

    # -- sensing --------------------------------------------------------------------------

    def _sense(self) -> Detections:
        """The sensors' detections of the state as it is (``sensors.sensor_state``, ``sense``)."""
        allies, enemies = self._views()
        return self._sense_of(sensor_state(GroundRadars(self._gr_pos, self.gr_heading_rad), allies, enemies, self.tick))

    def _sense_of(self, scene: SensorState) -> Detections:
        """The sensors' detections of this tick's ``scene``."""
        return sense(self.rng, self.params, self.sensors, self._sensing, self.t_s, scene)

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
