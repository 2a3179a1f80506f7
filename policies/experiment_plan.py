"""The experiment sweep's plan: the arms, the profiles (the scale), the test configurations, the jobs.

``plan(profile, out)`` lists every job of a sweep (``train`` runs, ``eval`` of each checkpoint on
the training distribution and of the final one on every held-out test configuration, ``episodes``
of the attacks) with its dependencies and an estimated cost; ``policies.experiment`` runs them.

An **arm** is one way of training the drone layer (``ARMS``): AI alone, the paper's advice levels
(10 %, 20 %: the expert acts on a share phi_H of the exploring ticks, a share of every batch comes
from B_H, and the expert grades a share of the samples with r_H), full imitation, and ablations
that move one part of advice at a time or change the expert or the reward. Every arm trains the
same ``runs`` runs: run r has learner seed r and the same training worlds in every arm, so the
arms are compared run by run (paired).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from policies.train_config import TrainConfig
from sim_vehicles.config import to_mapping
from sim_vehicles.errors import UserError
from sim_vehicles.scenario import load_scenario

# -- the arms ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Arm:
    """One way of training: ``TrainConfig`` overrides and the pseudo-human it learns from."""

    label: str
    train: tuple[tuple[str, Any], ...]
    expert: str = "heuristic"
    """``heuristic`` (the analytical interceptor) or ``trained`` (the sweep's briefly trained agent)."""


ARMS: dict[str, Arm] = {
    "ai": Arm("AI alone (no advice)", (("advice", 0.0),)),
    "advice-10": Arm("10 % advice", (("advice", 0.1),)),
    "advice-20": Arm("20 % advice", (("advice", 0.2),)),
    # the paper's "100 %, a full imitation mode" in which the AI "was not given an opportunity to
    # explore": the expert flies every tick of every training trial (epsilon = phi_H = 1), every
    # batch row is its own (B_H) and the actor only imitates (beta = 0): behaviour cloning
    "imitation": Arm(
        "full imitation (the expert flies every trial; beta = 0)",
        (("advice", 1.0), ("eps_start", 1.0), ("eps_end", 1.0), ("beta", 0.0)),
    ),
    "action-20": Arm("20 % action advice only (no reward advice)", (("advice", 0.2), ("reward_advice", 0.0))),
    "reward-20": Arm("20 % reward advice only (no expert actions)", (("advice", 0.0), ("reward_advice", 0.2))),
    "trained-20": Arm("20 % advice from a briefly trained agent", (("advice", 0.2),), expert="trained"),
    "paper-reward-20": Arm("20 % advice, the paper's reward r^i", (("advice", 0.2), ("reward", "paper"))),
}
PSEUDO_HUMAN = {"advice": 0.2, "seed": 1000}
"""The trained-agent pseudo-human: a run of ``pseudo_trials`` trials with 20 % advice from the
analytical expert (its own seed), whose last checkpoint then advises the ``trained-20`` arm."""

# -- test configurations ----------------------------------------------------------------------

# Held-out test configurations: modifications of the training scenario (``Profile.scenario``).
TEST_CONFIGS: dict[str, dict[str, Any]] = {
    "seen": {},  # the training distribution, on held-out seeds
    "faster": {"enemies": {"speed_m_s": (8.0, 9.5)}},
    "blind": {"params": {"pr_gr": 0.6, "pr_dr": 0.6, "pr_eo": 0.6, "pr_rf": 0.6}},
    "geometry": {"enemies": {"spawn_distance_m": (700.0, 1300.0)}, "allies": {"spawn_radius_m": (300.0, 800.0)}},
    "crowded": {"enemies": {"count": (6, 9)}},
    "manoeuvre": {"enemies": {"weave_rad": 0.9, "weave_period_s": 30.0}},
}
TEST_DESCRIPTIONS = {
    "seen": "the training distribution, held-out seeds",
    "faster": "enemies at 8-9.5 m/s (training: 5-8 m/s; the allies' top speed is 10 m/s)",
    "blind": "every sensor's detection probability 0.6 (training: 0.8)",
    "geometry": "enemies launched 700-1300 m from the area and allies spread 300-800 m from it (training: 1500-2500 m, 0-300 m)",
    "crowded": "6-9 enemies (training: 1-5)",
    "manoeuvre": "threats weave about their course, heading offset up to 0.9 rad with a 30 s period (training: straight)",
}
EVAL_SEED = {
    "seen": 11,
    "faster": 14,
    "blind": 15,
    "geometry": 16,
    "crowded": 13,
    "manoeuvre": 17,
}  # evaluate's seeds: SEED * 100000 + i
TRANSFER_SEED = 21


# -- profiles ----------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class Profile:
    """The scale of a sweep. Every field is written into the outputs."""

    name: str
    scenario: str = "contested"
    """The training distribution (a shipped scenario; its calibration is in docs/RESULTS.md)."""
    arms: tuple[str, ...] = tuple(ARMS)
    runs: int = 10
    """Training runs per arm (learner seeds 0 .. runs-1, the same training worlds in every arm)."""
    trials: int = 1000
    """Training trials per run."""
    checkpoint_every: int = 10
    """A checkpoint every this many trials; each one is evaluated on ``seen``."""
    eval_episodes: int = 20
    """Episodes per checkpoint on ``seen`` (the training distribution, held-out seeds)."""
    final_episodes: int = 200
    """Episodes of the final checkpoint on ``seen``."""
    unseen_episodes: int = 50
    """Episodes of the final checkpoint on each held-out test configuration."""
    test_configs: tuple[str, ...] = ("faster", "blind", "geometry", "crowded", "manoeuvre")
    """Held-out test configurations (``TEST_CONFIGS``), each reported on its own."""
    tactic: str = "closest"
    """Tactics layer in training and in the evaluations (the paper's closest-enemy rule)."""
    train: tuple[tuple[str, Any], ...] = (("obs_velocity", True),)
    """Overrides of ``policies.train_config.TrainConfig`` common to every arm."""
    pseudo_trials: int = 50
    """Training trials of the trained-agent pseudo-human (``PSEUDO_HUMAN``)."""
    transfer_arm: str = "advice-20"
    """The arm whose run 0 (last checkpoint) flies the overloaded and decoy attacks."""
    attack_episodes: int = 30
    """Trials per attack variant."""
    heuristic_episodes: int = 200
    """Episodes of the experts alone (analytical and trained) per test configuration (reference lines)."""
    attacks: tuple[str, ...] = (
        "overloaded-threat",
        "overloaded-closest",
        "overloaded-heuristic",
        "decoy-ai",
        "decoy-ai-threat",
        "decoy-hitl",
        "decoy-hitl-heuristic",
        "decoy-ai-learned",
        "decoy-learned-heuristic",
    )
    """Which attack runs the sweep includes (keys of the ``episodes`` jobs of ``plan``)."""

    def __post_init__(self) -> None:
        unknown = [a for a in self.arms if a not in ARMS]
        if unknown:
            raise ValueError(f"profile {self.name}: unknown arms {unknown}")
        bad = [c for c in self.test_configs if c not in TEST_CONFIGS or c == "seen"]
        if bad:
            raise ValueError(f"profile {self.name}: unknown test configurations {bad}")

    def train_overrides(self) -> dict[str, Any]:
        return dict(self.train)

    def checkpoint_trials(self) -> list[int]:
        ks = list(range(self.checkpoint_every, self.trials + 1, self.checkpoint_every))
        if not ks or ks[-1] != self.trials:
            ks.append(self.trials)
        return ks

    def uses_trained_expert(self) -> bool:
        return any(ARMS[a].expert == "trained" for a in self.arms)

    def describe(self) -> str:
        n_ck = len(self.checkpoint_trials())
        return (
            f"profile {self.name}: {len(self.arms)} arms ({', '.join(self.arms)}) x {self.runs} paired runs x "
            f"{self.trials} trials on {self.scenario}, checkpoint every {self.checkpoint_every} trials ({n_ck} per run) "
            f"on seen x {self.eval_episodes} episodes, the last on seen x {self.final_episodes} and on "
            f"{len(self.test_configs)} held-out configurations ({', '.join(self.test_configs)}) x "
            f"{self.unseen_episodes}; tactic {self.tactic}; {self.attack_episodes} trials per attack"
        )


PROFILES: dict[str, Profile] = {
    "paper": Profile(name="paper"),
    "study": Profile(
        name="study",
        trials=150,
        checkpoint_every=50,
        final_episodes=200,
        unseen_episodes=20,
        heuristic_episodes=100,
    ),
    "quick": Profile(
        name="quick",
        runs=2,
        trials=60,
        checkpoint_every=20,
        eval_episodes=10,
        final_episodes=30,
        unseen_episodes=10,
        pseudo_trials=20,
        attack_episodes=4,
        heuristic_episodes=30,
        attacks=("overloaded-threat", "decoy-ai", "decoy-hitl", "decoy-ai-learned"),
    ),
    "smoke": Profile(
        name="smoke",
        arms=("ai", "advice-20", "imitation"),
        runs=1,
        trials=4,
        checkpoint_every=2,
        eval_episodes=1,
        final_episodes=2,
        unseen_episodes=1,
        test_configs=("faster",),
        train=(("obs_velocity", True), ("eps_decay_trials", 2), ("learning_starts", 100), ("batch_size", 32)),
        attack_episodes=1,
        heuristic_episodes=1,
        attacks=("overloaded-threat", "decoy-ai", "decoy-hitl", "decoy-ai-learned"),
    ),
}
PROFILE_HELP = {
    "paper": "the paper's scale (10 runs x 1000 trials, a checkpoint every 10): for a Ray cluster",
    "study": "the study of docs/RESULTS.md (10 paired runs x 150 trials per arm), about 2 hours on 2 cores",
    "quick": "the same questions with less power (2 runs x 60 trials), about 10 minutes on 2 cores",
    "smoke": "a few trials of three arms, for tests",
}


def get_profile(name: str) -> Profile:
    if name not in PROFILES:
        raise UserError(f"--profile {name!r}: not one of {', '.join(PROFILES)}")
    return PROFILES[name]


def profile_from_mapping(data: dict) -> Profile:
    """The ``Profile`` a sweep's manifest recorded (``to_mapping``), for ``--report-only`` and ``--resume``."""
    fields = {f.name for f in dataclasses.fields(Profile)}
    kw = {}
    for k, v in data.items():
        if k not in fields:
            raise UserError(f"sweep.json: profile key {k!r} is not one of this version's ({', '.join(sorted(fields))})")
        if k == "train":
            v = tuple(tuple(x) for x in v)
        elif isinstance(v, list):
            v = tuple(v)
        kw[k] = v
    try:
        return Profile(**kw)
    except (TypeError, ValueError) as exc:
        raise UserError(f"sweep.json: {exc}") from None


def test_scenario(name: str, train_scenario: str = "contested"):
    """The test configuration ``name`` of the training scenario as a ``Scenario``."""

    sc = load_scenario(train_scenario)
    mods = TEST_CONFIGS[name]
    allies = dataclasses.replace(sc.allies, **mods.get("allies", {}))
    enemies = dataclasses.replace(sc.enemies, **mods.get("enemies", {}))
    params = dataclasses.replace(sc.params, **mods.get("params", {}))
    return dataclasses.replace(
        sc,
        name=f"{train_scenario}-{name}",
        description=TEST_DESCRIPTIONS[name],
        allies=allies,
        enemies=enemies,
        params=params,
    )


# -- the plan ----------------------------------------------------------------------------------


def run_name(arm: str, r: int) -> str:
    return f"{arm}-r{r}"


def pseudo_human_path(out: Path, profile: Profile) -> Path:
    return out / "runs" / "pseudo-human" / "checkpoints" / f"trial_{profile.pseudo_trials:06d}.pt"


def plan(profile: Profile, out: Path) -> list[dict]:
    """Every job of the sweep, with its dependencies (keys) and an estimated cost (core-seconds)."""

    out = out.resolve()
    jobs: list[dict] = []
    configs = ("seen", *profile.test_configs)
    scenarios = {c: to_mapping(test_scenario(c, profile.scenario)) for c in configs}
    base = {
        "scenario": profile.scenario,
        "link": "inproc",
        "observation": "tracks",
        "tactic": profile.tactic,
        "expert": "heuristic",
        "checkpoint_every": profile.checkpoint_every,
        "trials": profile.trials,
    }
    base.update(profile.train_overrides())

    def train_job(key: str, cfg: dict, run_dir: Path, deps: list[str], **extra) -> dict:
        TrainConfig(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in cfg.items()})  # fail early
        return {
            "kind": "train",
            "key": key,
            "deps": deps,
            "cost": 0.4 * cfg["trials"],
            "config": cfg,
            "run_dir": str(run_dir),
            **extra,
        }

    def eval_job(key: str, policy: str, c: str, episodes: int, deps: list[str], **extra) -> dict:
        return {
            "kind": "eval",
            "key": key,
            "deps": deps,
            "cost": 0.3 * episodes,
            "test": c,
            "policy": policy,
            "scenario": scenarios[c],
            "tactic": profile.tactic,
            "episodes": episodes,
            "seed": EVAL_SEED[c],
            **extra,
        }

    pseudo = pseudo_human_path(out, profile)
    if profile.uses_trained_expert():
        cfg = {
            **base,
            **PSEUDO_HUMAN,
            "trials": profile.pseudo_trials,
            "checkpoint_every": profile.pseudo_trials,
        }
        jobs.append(train_job("train-pseudo-human", cfg, out / "runs" / "pseudo-human", [], arm="pseudo-human", run=-1))
    for r in range(profile.runs):
        for arm in profile.arms:
            spec = ARMS[arm]
            cfg = {**base, **dict(spec.train), "seed": r}
            deps = []
            if spec.expert == "trained":
                cfg["expert"] = str(pseudo)
                deps = ["train-pseudo-human"]
            jobs.append(
                train_job(f"train-{run_name(arm, r)}", cfg, out / "runs" / run_name(arm, r), deps, arm=arm, run=r)
            )
    cks = profile.checkpoint_trials()
    for r in range(profile.runs):
        for arm in profile.arms:
            name = run_name(arm, r)
            dep = [f"train-{name}"]
            for k in cks:
                ck = str(out / "runs" / name / "checkpoints" / f"trial_{k:06d}.pt")
                n = profile.final_episodes if k == cks[-1] else profile.eval_episodes
                jobs.append(eval_job(f"eval-{name}-t{k:06d}-seen", ck, "seen", n, dep, arm=arm, run=r, trial=k))
            for c in profile.test_configs:
                jobs.append(
                    eval_job(
                        f"eval-{name}-t{cks[-1]:06d}-{c}",
                        ck,
                        c,
                        profile.unseen_episodes,
                        dep,
                        arm=arm,
                        run=r,
                        trial=cks[-1],
                    )
                )
    for c in configs:
        jobs.append(eval_job(f"eval-heuristic-{c}", "heuristic", c, profile.heuristic_episodes, []))
        if profile.uses_trained_expert():
            jobs.append(
                eval_job(f"eval-pseudo-human-{c}", str(pseudo), c, profile.heuristic_episodes, ["train-pseudo-human"])
            )
    if profile.transfer_arm in profile.arms and profile.attacks:
        name = run_name(profile.transfer_arm, 0)
        pol = str(out / "runs" / name / "checkpoints" / f"trial_{profile.trials:06d}.pt")
        plots = out / "plots"
        n = profile.attack_episodes
        trained = {"deps": [f"train-{name}"], "policy": pol}
        expert = {"deps": [], "policy": "heuristic"}
        tag = ARMS[profile.transfer_arm].label
        variants = {
            # key: (scenario, tactic, drone layer, operator script, cost per trial, plot, title)
            "overloaded-threat": ("overloaded", "threat", trained, None, 4.0, "fig5_overloaded.png",
                                  f"Fig. 5: overloaded 50 v 100, {tag}, threat tactic"),
            "overloaded-closest": ("overloaded", "closest", trained, None, 4.0, "overloaded_closest.png",
                                   f"overloaded 50 v 100, {tag}, closest enemy"),
            "overloaded-heuristic": ("overloaded", "threat", expert, None, 4.0, "overloaded_heuristic.png",
                                     "overloaded 50 v 100, heuristic expert, threat tactic"),
            "decoy-ai": ("decoy", "closest", trained, None, 1.0, "fig6_decoy_ai.png",
                         f"Fig. 6: decoy, AI alone ({tag}, closest enemy)"),
            "decoy-ai-threat": ("decoy", "threat", trained, None, 3.0, "decoy_ai_threat.png",
                                f"decoy, AI alone ({tag}, threat tactic)"),
            "decoy-hitl": ("decoy", "closest", trained, "decoy-operator", 1.0, "fig7_decoy_hitl.png",
                           f"Fig. 7: decoy, operator script + AI ({tag})"),
            "decoy-hitl-heuristic": ("decoy", "closest", expert, "decoy-operator", 3.0, "decoy_hitl_heuristic.png",
                                     "decoy, operator script + heuristic expert"),
            "decoy-ai-learned": ("decoy", "learned", trained, None, 3.0, "decoy_ai_learned.png",
                                 f"decoy, AI alone ({tag}, learned tactics)"),
            "decoy-learned-heuristic": ("decoy", "learned", expert, None, 3.0, "decoy_learned_heuristic.png",
                                        "decoy, learned tactics + heuristic expert"),
        }  # fmt: skip
        for key in profile.attacks:
            sc, tac, layer, script, cost, png, title = variants[key]
            jobs.append(
                {
                    **layer,
                    "kind": "episodes",
                    "key": key,
                    "cost": cost * n,
                    "seed": TRANSFER_SEED,
                    "script": script,
                    "scenario": sc,
                    "tactic": tac,
                    "episodes": n,
                    "plot": str(plots / png),
                    "title": title,
                }
            )
    return jobs


def job_priority(job: dict) -> tuple:
    """The pseudo-human first, short jobs of finished runs next (partial figures early), then
    trainings run by run (every arm's run 0 before any run 1: a partial sweep is paired)."""
    if job["key"] == "train-pseudo-human":
        return (-1, 0, 0)
    if job["kind"] == "train":
        return (1, job["run"], list(ARMS).index(job["arm"]))
    return (0, job.get("run", -1), job.get("trial", 0))
