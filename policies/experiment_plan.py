"""The experiment sweep's plan: its profiles (the scale), the held-out test configurations, its jobs.

``plan(profile, out)`` lists every job of a sweep (``train`` runs, ``eval`` of each checkpoint on
each test configuration, ``episodes`` of the attacks) with its dependencies and an estimated
cost; ``policies.experiment`` runs them. See ``policies.experiment`` for the protocol.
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

# -- profiles ----------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class Profile:
    """The scale of a sweep. Every field is written into the outputs."""

    name: str
    advice: tuple[float, ...] = (0.0, 0.1, 0.2, 1.0)
    """Advice levels (the learner's ``advice``: batch share from B_H, phi_H and reward advice)."""
    runs: int = 10
    """Training runs per advice level (learner seeds 0 .. runs-1, the same for every level)."""
    trials: int = 1000
    """Training trials per run."""
    checkpoint_every: int = 10
    """A checkpoint every this many trials; each one is evaluated."""
    eval_episodes: int = 10
    """Evaluation episodes per checkpoint and test configuration."""
    test_configs: tuple[str, ...] = ("seen", "fast", "crowded")
    """Held-out test configurations (``TEST_CONFIGS``)."""
    tactic: str = "closest"
    """Tactics layer in training and in the evaluations (the paper's closest-enemy rule)."""
    train: tuple[tuple[str, Any], ...] = ()
    """Overrides of ``policies.train_config.TrainConfig`` (besides advice, trials, seed, ...)."""
    transfer_advice: float = 0.2
    """Advice level of the drone layer flown on the overloaded and decoy attacks (run 0, last checkpoint)."""
    overloaded_episodes: int = 20
    decoy_episodes: int = 20
    heuristic_episodes: int = 50
    """Episodes of the heuristic expert alone per test configuration (the reference line)."""
    attacks: tuple[str, ...] = (
        "overloaded-threat",
        "overloaded-closest",
        "overloaded-heuristic",
        "decoy-ai",
        "decoy-ai-threat",
        "decoy-hitl",
        "decoy-hitl-heuristic",
    )
    """Which attack runs the sweep includes (keys of the ``episodes`` jobs of ``plan``)."""

    def train_overrides(self) -> dict[str, Any]:
        return dict(self.train)

    def checkpoint_trials(self) -> list[int]:
        ks = list(range(self.checkpoint_every, self.trials + 1, self.checkpoint_every))
        if not ks or ks[-1] != self.trials:
            ks.append(self.trials)
        return ks

    def describe(self) -> str:
        n_ck = len(self.checkpoint_trials())
        return (
            f"profile {self.name}: advice {{{', '.join(f'{a:g}' for a in self.advice)}}} x {self.runs} runs x "
            f"{self.trials} trials, checkpoint every {self.checkpoint_every} trials ({n_ck} per run), each on "
            f"{len(self.test_configs)} test configurations ({', '.join(self.test_configs)}) x {self.eval_episodes} "
            f"episodes; tactic {self.tactic}; overloaded {self.overloaded_episodes} and decoy {self.decoy_episodes} "
            f"episodes"
        )


PROFILES: dict[str, Profile] = {
    "paper": Profile(name="paper"),
    "quick": Profile(
        name="quick",
        runs=3,
        trials=100,
        checkpoint_every=10,
        eval_episodes=4,
        train=(("eps_decay_trials", 30),),
        overloaded_episodes=3,
        decoy_episodes=5,
        heuristic_episodes=20,
    ),
    "smoke": Profile(
        name="smoke",
        advice=(0.0, 0.2),
        runs=1,
        trials=4,
        checkpoint_every=2,
        eval_episodes=1,
        test_configs=("seen", "fast"),
        train=(("eps_decay_trials", 2), ("learning_starts", 100), ("batch_size", 32)),
        overloaded_episodes=1,
        decoy_episodes=1,
        heuristic_episodes=1,
        attacks=("overloaded-threat", "decoy-ai", "decoy-hitl"),
    ),
}

# Held-out test configurations: modifications of the training scenario ``default``.
TEST_CONFIGS: dict[str, dict[str, Any]] = {
    "seen": {},  # the training distribution, on held-out seeds
    "fast": {"enemies": {"speed_m_s": (6.0, 9.0)}},  # faster enemies (training: 3-6 m/s)
    "crowded": {"enemies": {"count": (6, 10)}},  # more enemies (training: 1-5)
}
TEST_DESCRIPTIONS = {
    "seen": "default (3-6 allies vs 1-5 enemies at 3-6 m/s), held-out seeds",
    "fast": "default with enemies at 6-9 m/s (training: 3-6 m/s)",
    "crowded": "default with 6-10 enemies (training: 1-5)",
}
TRAIN_SCENARIO = "default"
EVAL_SEED = {"seen": 11, "fast": 12, "crowded": 13}  # evaluate's seeds: SEED * 100000 + i
TRANSFER_SEED = 21


def get_profile(name: str) -> Profile:
    if name not in PROFILES:
        raise UserError(f"--profile {name!r}: not one of {', '.join(PROFILES)}")
    return PROFILES[name]


def test_scenario(name: str):
    """The test configuration ``name`` as a ``Scenario``."""

    sc = load_scenario(TRAIN_SCENARIO)
    mods = TEST_CONFIGS[name]
    allies = dataclasses.replace(sc.allies, **mods.get("allies", {}))
    enemies = dataclasses.replace(sc.enemies, **mods.get("enemies", {}))
    return dataclasses.replace(
        sc, name=f"test-{name}", description=TEST_DESCRIPTIONS[name], allies=allies, enemies=enemies
    )


# -- the plan ----------------------------------------------------------------------------------


def adv_tag(a: float) -> str:
    return f"{a:g}"


def run_name(a: float, r: int) -> str:
    return f"a{adv_tag(a)}-r{r}"


def plan(profile: Profile, out: Path) -> list[dict]:
    """Every job of the sweep, with its dependencies (keys) and an estimated cost (core-seconds)."""

    out = out.resolve()
    jobs: list[dict] = []
    scenarios = {c: to_mapping(test_scenario(c)) for c in profile.test_configs}
    base = {
        "scenario": TRAIN_SCENARIO,
        "link": "inproc",
        "observation": "tracks",
        "tactic": profile.tactic,
        "expert": "heuristic",
        "checkpoint_every": profile.checkpoint_every,
        "trials": profile.trials,
    }
    base.update(profile.train_overrides())
    for r in range(profile.runs):
        for a in profile.advice:
            cfg = {**base, "advice": a, "seed": r}
            TrainConfig(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in cfg.items()})  # fail early
            name = run_name(a, r)
            jobs.append(
                {
                    "kind": "train",
                    "key": f"train-{name}",
                    "deps": [],
                    "cost": 1.1 * profile.trials,
                    "advice": a,
                    "run": r,
                    "config": cfg,
                    "run_dir": str(out / "runs" / name),
                }
            )
    for r in range(profile.runs):
        for a in profile.advice:
            name = run_name(a, r)
            for k in profile.checkpoint_trials():
                ck = out / "runs" / name / "checkpoints" / f"trial_{k:06d}.pt"
                for c in profile.test_configs:
                    jobs.append(
                        {
                            "kind": "eval",
                            "key": f"eval-{name}-t{k:06d}-{c}",
                            "deps": [f"train-{name}"],
                            "cost": 0.6 * profile.eval_episodes,
                            "advice": a,
                            "run": r,
                            "trial": k,
                            "test": c,
                            "policy": str(ck),
                            "scenario": scenarios[c],
                            "tactic": profile.tactic,
                            "episodes": profile.eval_episodes,
                            "seed": EVAL_SEED[c],
                        }
                    )
    for c in profile.test_configs:
        jobs.append(
            {
                "kind": "eval",
                "key": f"eval-heuristic-{c}",
                "deps": [],
                "cost": 0.5 * profile.heuristic_episodes,
                "test": c,
                "policy": "heuristic",
                "scenario": scenarios[c],
                "tactic": profile.tactic,
                "episodes": profile.heuristic_episodes,
                "seed": EVAL_SEED[c],
            }
        )
    if profile.transfer_advice in profile.advice and profile.attacks:
        name = run_name(profile.transfer_advice, 0)
        pol = str(out / "runs" / name / "checkpoints" / f"trial_{profile.trials:06d}.pt")
        dep = [f"train-{name}"]
        plots = out / "plots"
        common = {"deps": dep, "policy": pol, "seed": TRANSFER_SEED, "script": None}
        tag = f"{adv_tag(profile.transfer_advice * 100)} % advice"
        jobs += [
            {
                **common,
                "kind": "episodes",
                "key": "overloaded-threat",
                "cost": 4.0 * profile.overloaded_episodes,
                "scenario": "overloaded",
                "tactic": "threat",
                "episodes": profile.overloaded_episodes,
                "plot": str(plots / "fig5_overloaded.png"),
                "title": f"Fig. 5: overloaded 50 v 100, {tag}, threat tactic",
            },
            {
                **common,
                "kind": "episodes",
                "key": "overloaded-closest",
                "cost": 4.0 * profile.overloaded_episodes,
                "scenario": "overloaded",
                "tactic": "closest",
                "episodes": profile.overloaded_episodes,
                "plot": str(plots / "overloaded_closest.png"),
                "title": f"overloaded 50 v 100, {tag}, closest enemy",
            },
            {
                **common,
                "kind": "episodes",
                "key": "decoy-ai",
                "cost": 1.0 * profile.decoy_episodes,
                "scenario": "decoy",
                "tactic": "closest",
                "episodes": profile.decoy_episodes,
                "plot": str(plots / "fig6_decoy_ai.png"),
                "title": f"Fig. 6: decoy, AI alone ({tag}, closest enemy)",
            },
            {
                **common,
                "kind": "episodes",
                "key": "decoy-ai-threat",
                "cost": 3.0 * profile.decoy_episodes,
                "scenario": "decoy",
                "tactic": "threat",
                "episodes": profile.decoy_episodes,
                "plot": str(plots / "decoy_ai_threat.png"),
                "title": f"decoy, AI alone ({tag}, threat tactic)",
            },
            {
                **common,
                "kind": "episodes",
                "key": "decoy-hitl",
                "cost": 1.0 * profile.decoy_episodes,
                "scenario": "decoy",
                "tactic": "closest",
                "episodes": profile.decoy_episodes,
                "script": "decoy-operator",
                "plot": str(plots / "fig7_decoy_hitl.png"),
                "title": f"Fig. 7: decoy, operator script + AI ({tag})",
            },
        ]
        ref = {
            **common,
            "deps": [],
            "policy": "heuristic",
        }  # the expert alone: what the drone layer is measured against
        jobs += [
            {
                **ref,
                "kind": "episodes",
                "key": "overloaded-heuristic",
                "cost": 4.0 * profile.overloaded_episodes,
                "scenario": "overloaded",
                "tactic": "threat",
                "episodes": profile.overloaded_episodes,
                "plot": str(plots / "overloaded_heuristic.png"),
                "title": "overloaded 50 v 100, heuristic expert, threat tactic",
            },
            {
                **ref,
                "kind": "episodes",
                "key": "decoy-hitl-heuristic",
                "cost": 3.0 * profile.decoy_episodes,
                "scenario": "decoy",
                "tactic": "closest",
                "episodes": profile.decoy_episodes,
                "script": "decoy-operator",
                "plot": str(plots / "decoy_hitl_heuristic.png"),
                "title": "decoy, operator script + heuristic expert",
            },
        ]
        jobs = [j for j in jobs if j["kind"] != "episodes" or j["key"] in profile.attacks]
    return jobs


def job_priority(job: dict) -> tuple:
    """Short jobs of finished runs first (partial figures early), then trainings run by run."""
    if job["kind"] == "train":
        return (1, job["run"], job["advice"])
    return (0, job.get("run", -1), job.get("trial", 0))
