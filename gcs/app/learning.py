"""Live HITL training in the ground station (``cuas gcs --learn DIR``, ``cuas run --learn DIR``).

The learner of the paper (Section III) runs beside the live loop, on the station's own ticks: the
same ``policies.training_run.TrainingRun`` that ``cuas train`` runs, fed by the station instead
of a headless loop. Every source keeps its tag:

- action advice: the drones the operator flies (``takeover``, ``vel``, ``goto``, ``intercept``)
  and those the pseudo-human flies while exploring (step 1, w.p. epsilon_k phi_H) are B_H samples
  (sources ``operator`` and ``expert``); the AI's are B_A samples;
- reward advice: the operator's ``reward D +1|-1`` (or ``reward D approach``) is r_H =
  ``r_h_scale`` x (+1|-1) on drone D's sample of that tick; the pseudo-human grades the other
  samples as in ``cuas train``;
- demonstrations: ``demo start|stop`` marks the spans ``cuas trials export`` writes out.

``--layer tactics`` trains the tactics layer instead (``LiveTactics``): the station flies the pair
scorer being trained (``policies.tactics_learning.TacticsRun``), the operator's ``assign`` orders
(console or ``--script``), which outrank the layer, are its advice (B_H) for the drones they
name; the drone layer is fixed (``--policy``).

The station flies a frozen drone layer: the newest checkpoint, loaded from its file between
trials (hot swap), never the networks being updated. ``last.pt`` is written after every trial,
so a station killed mid-training loses at most the trial in play (``--resume``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from policies import checkpoint
from policies.experts import ActorPolicy
from policies.samples import Transitions
from policies.tactics_learning import TacticsConfig, TacticsRun, tactics_config
from policies.train_config import TrainConfig, config_from
from policies.train_outputs import _read_checkpoint_for_resume
from policies.training import prepare
from policies.training_run import TrainingRun
from sim_vehicles.config import load_yaml
from sim_vehicles.errors import UserError
from sim_vehicles.scenario import Scenario

# what the station decides, not the learner's configuration (given, they must agree with the station)
STATION_KEYS = ("scenario", "link", "observation", "tactic", "trials")


def learn_config(path: str | None, overrides: dict, *, scenario: str, tactic: str) -> TrainConfig:
    """The learner's configuration: the defaults of ``cuas train``, then ``--learn-config FILE``
    (any ``TrainConfig`` key but the station's), then the flags; the scenario and the tactic are
    the station's."""
    data = _station_data(path, overrides, STATION_KEYS, scenario=scenario, tactic=tactic)
    return config_from(data, path or "--learn")


def _station_data(path: str | None, overrides: dict, station_keys: tuple[str, ...], **station) -> dict:
    """A live learner's knobs as a mapping: ``--learn-config FILE`` (none of ``station_keys``),
    then the flags given (``overrides``, None: not given), then what the station decides
    (``station``, over MAVLink)."""
    data: dict = {}
    if path:
        loaded = load_yaml(path)
        if not isinstance(loaded, dict):
            raise UserError(f"{path}: expected a mapping at the top level")
        bad = sorted(set(loaded) & set(station_keys))
        if bad:
            raise UserError(f"{path}: {', '.join(bad)}: the station decides (use the cuas gcs/run flags)")
        data.update(loaded)
    data.update({k: v for k, v in overrides.items() if v is not None})
    data.update(station, link="mavlink")
    return data


# what the station decides for a tactics-layer training
TACTICS_STATION_KEYS = ("scenario", "link", "observation", "trials", "drone_policy")


def learn_tactics_config(path: str | None, overrides: dict, *, scenario: str, drone_policy: str) -> TacticsConfig:
    """``--layer tactics``: the defaults of ``cuas train --layer tactics``, then ``--learn-config
    FILE`` (any ``TacticsConfig`` key but the station's), then the flags."""
    data = _station_data(path, overrides, TACTICS_STATION_KEYS, scenario=scenario, drone_policy=drone_policy)
    cfg = tactics_config(data, path or "--learn")
    if cfg.expert != "threat":
        raise UserError(
            f"{path or '--learn'}: expert {cfg.expert!r}: in the station the operator is the console (or --script); "
            "the pseudo-human that advises exploring decisions is threat"
        )
    return cfg


def check_run_dir(out: Path, *, resume: bool) -> None:
    """``--learn DIR``: new or empty, or with ``--resume`` a run directory with its ``last.pt``."""
    if resume:
        if not out.is_dir():
            raise UserError(f"--learn {out} --resume: no such run directory")
        if not (out / "last.pt").is_file():
            raise UserError(f"--learn {out} --resume: no checkpoint (last.pt) in that directory")
    elif out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise UserError(f"--learn {out}: exists and is not empty (add --resume to continue it)")


class LiveLearning:
    """A ``TrainingRun`` in ``out_dir`` fed by a station flying ``scenario``, and the frozen drone
    layer it flies."""

    def __init__(self, cfg: TrainConfig, out_dir: str | Path, *, scenario: Scenario, resume: bool = False) -> None:
        out = Path(out_dir)
        ckpt = None
        check_run_dir(out, resume=resume)
        if resume:
            ckpt = _read_checkpoint_for_resume(out)
            saved = config_from(ckpt["config"], f"{out}/last.pt config")
            # the saved run's knobs; the station's own (scenario, tactic) may move with the swarm
            cfg = dataclasses.replace(saved, scenario=cfg.scenario, tactic=cfg.tactic)
        if cfg.demonstrations and resume:
            cfg = dataclasses.replace(cfg, demonstrations="", pretrain_updates=0)  # loaded in the first session
        _, device, self.expert, demos = prepare(cfg, scenario)
        self.cfg, self.out_dir = cfg, out
        self.run = TrainingRun(cfg, device, demos, out, ckpt)
        self.run.open_outputs()
        if ckpt is None:
            self.run.save()  # trial 0: the fresh actor is a checkpoint too, and --resume works from the start
        self.flying_path = self._newest()
        self.policy = self._load(self.flying_path)
        self.operator_ticks = 0
        self.ticks = 0

    # -- what the station flies -------------------------------------------------------------------

    def _newest(self) -> Path:
        ckpts = sorted((self.out_dir / "checkpoints").glob("trial_*.pt"))
        return ckpts[-1] if ckpts else self.out_dir / "last.pt"

    def _load(self, path: Path) -> ActorPolicy:
        actor, obs_velocity, _ = checkpoint.load_policy(path)
        return ActorPolicy(actor, obs_velocity, name=str(path))

    @property
    def flying(self) -> str:
        """The checkpoint the station flies, as the status line names it."""
        return self.flying_path.name

    # -- per trial --------------------------------------------------------------------------------

    def begin_trial(self, params) -> None:
        self.run.begin_trial(params.v_sr_max_m_s * params.dt_s)
        self.operator_ticks = 0
        self.ticks = 0

    def trial_done(self, res, team_return: float) -> ActorPolicy | None:
        """The trial's metrics row and checkpoints (``last.pt`` every trial, a numbered one every
        ``checkpoint_every``); returns the newest checkpoint's drone layer when it is not the one
        flying (the station swaps it in before the next trial), else None."""
        self.run.trial_done(
            {
                "seed": res.seed,
                "outcome": res.outcome,
                "ticks": res.ticks,
                "team_return": round(team_return, 4),
                "neutralized": res.neutralized,
                "allies_lost": res.allies_lost,
            },
            resumable_every_trial=True,
        )
        newest = self._newest()
        if newest == self.flying_path:
            return None
        self.flying_path = newest
        self.policy = self._load(newest)
        return self.policy

    # -- per tick ---------------------------------------------------------------------------------

    def explore(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        return self.run.explore(n)

    def tick(self, operator: bool) -> None:
        """A tick decided; ``operator``: the operator flew a drone or gave reward advice in it (the
        status line's share; the learner counts the link's ticks itself, ``TrainingRun.count_tick``)."""
        self.ticks += 1
        self.operator_ticks += bool(operator)

    def learn(self, tr: Transitions, reward_h: np.ndarray) -> None:
        self.run.learn(tr, self.expert, reward_h)

    @property
    def operator_share(self) -> float:
        return self.operator_ticks / self.ticks if self.ticks else 0.0

    def status(self) -> str:
        return f"flying {self.flying} | operator advice {self.operator_share:.0%} of ticks"

    def close(self) -> None:
        self.run.close()


class LiveTactics:
    """A tactics-layer training (``TacticsRun`` with ``console=True``) in ``out_dir``, fed by a
    station flying ``scenario``: the station flies ``tactic``, the scorer being trained."""

    def __init__(self, cfg: TacticsConfig, out_dir: str | Path, *, scenario: Scenario, resume: bool = False) -> None:
        out = Path(out_dir)
        check_run_dir(out, resume=resume)
        station = {"scenario": cfg.scenario, "drone_policy": cfg.drone_policy}
        self.run = TacticsRun(cfg, out, resume=resume, console=True, station=station, scenario=scenario)
        self.cfg, self.out_dir = self.run.cfg, out
        self.tactic, self.hooks = self.run.tactic, self.run.hooks
        self.decisions = self.advised = 0

    @property
    def trials_done(self) -> int:
        return self.run.trials_done

    def begin_trial(self, stack) -> None:
        self.run.begin_trial(stack)

    def trial_done(self, res) -> None:
        self.decisions += self.hooks.decisions
        self.advised += self.hooks.advised_decisions
        self.run.trial_done(res, res.seed)

    def status(self) -> str:
        h = self.hooks
        share = (self.advised + h.advised_decisions) / max(1, self.decisions + h.decisions)
        return f"tactics trial {self.trials_done + 1} eps {h.eps:.2f} | operator advice in {share:.0%} of decisions"

    def close(self) -> None:
        """``tactics.pt``: the scorer as it is now (``--tactic learned --tactic-policy DIR/tactics.pt``)."""
        self.run.save_scorer()
