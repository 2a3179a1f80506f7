"""The experiments of the paper (Section VII, Figs. 3-7) as a sweep of independent jobs.

``run_sweep(profile, out, executor)`` plans the jobs (``policies.jobs``), runs every one that has
no result file yet, and turns the results into the figures: ``results.json`` (every number),
PNG plots and ``summary.md``. A job is done when its result file ``jobs/KEY.json`` exists (written
atomically by the driver), so an interrupted sweep continues with ``resume=True`` without redoing
finished jobs; an interrupted training run continues from its last checkpoint.

The protocol (``--profile paper``): for each advice level in {0, 0.1, 0.2, 1.0}, 10 training runs
of 1000 trials on ``default`` with a checkpoint every 10 trials; every checkpoint evaluated on
the held-out test configurations (``TEST_CONFIGS``: other seeds, and configurations with other
counts and enemy speeds than training), 10 episodes each; mean and standard deviation across the
runs. Then the overloaded attack (50 vs 100) with a drone layer trained with 20 % advice, and the
decoy attack without and with the operator (the ``decoy-operator`` script through the
supervision layer, in-process: ``policies.script_operator``). ``--profile quick`` is the same
protocol scaled down (the scale is written in every output); ``smoke`` is for tests.

Tactics: the paper uses the closest-enemy tactic (Section VI) and so does the sweep; the
overloaded attack is also run with ``threat`` (closest-enemy sends every ally after the same
few enemies there, whatever the drone layer).
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, TextIO

import numpy as np

from policies.files import replace_atomically
from sim_vehicles.config import to_mapping
from sim_vehicles.errors import UserError
from sim_vehicles.scenario import load_scenario
from policies.learner import TrainConfig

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
    """Overrides of ``policies.learner.TrainConfig`` (besides advice, trials, seed, ...)."""
    transfer_advice: float = 0.2
    """Advice level of the drone layer flown on the overloaded and decoy attacks (run 0, last checkpoint)."""
    overloaded_episodes: int = 20
    decoy_episodes: int = 20
    heuristic_episodes: int = 50
    """Episodes of the heuristic expert alone per test configuration (the reference line)."""
    attacks: tuple[str, ...] = ("overloaded-threat", "overloaded-closest", "overloaded-heuristic", "decoy-ai",
                                "decoy-ai-threat", "decoy-hitl", "decoy-hitl-heuristic")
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
        return (f"profile {self.name}: advice {{{', '.join(f'{a:g}' for a in self.advice)}}} x {self.runs} runs x "
                f"{self.trials} trials, checkpoint every {self.checkpoint_every} trials ({n_ck} per run), each on "
                f"{len(self.test_configs)} test configurations ({', '.join(self.test_configs)}) x {self.eval_episodes} "
                f"episodes; tactic {self.tactic}; overloaded {self.overloaded_episodes} and decoy {self.decoy_episodes} "
                f"episodes")


PROFILES: dict[str, Profile] = {
    "paper": Profile(name="paper"),
    "quick": Profile(
        name="quick", runs=3, trials=100, checkpoint_every=10, eval_episodes=4,
        train=(("eps_decay_trials", 30),),
        overloaded_episodes=3, decoy_episodes=5, heuristic_episodes=20,
    ),
    "smoke": Profile(
        name="smoke", advice=(0.0, 0.2), runs=1, trials=4, checkpoint_every=2, eval_episodes=1,
        test_configs=("seen", "fast"),
        train=(("eps_decay_trials", 2), ("learning_starts", 100), ("batch_size", 32)),
        overloaded_episodes=1, decoy_episodes=1, heuristic_episodes=1,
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
    return dataclasses.replace(sc, name=f"test-{name}", description=TEST_DESCRIPTIONS[name], allies=allies, enemies=enemies)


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
    base = {"scenario": TRAIN_SCENARIO, "link": "inproc", "observation": "tracks", "tactic": profile.tactic,
            "expert": "heuristic", "checkpoint_every": profile.checkpoint_every, "trials": profile.trials}
    base.update(profile.train_overrides())
    for r in range(profile.runs):
        for a in profile.advice:
            cfg = {**base, "advice": a, "seed": r}
            TrainConfig(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in cfg.items()})  # fail early
            name = run_name(a, r)
            jobs.append({"kind": "train", "key": f"train-{name}", "deps": [], "cost": 1.1 * profile.trials,
                         "advice": a, "run": r, "config": cfg, "run_dir": str(out / "runs" / name)})
    for r in range(profile.runs):
        for a in profile.advice:
            name = run_name(a, r)
            for k in profile.checkpoint_trials():
                ck = out / "runs" / name / "checkpoints" / f"trial_{k:06d}.pt"
                for c in profile.test_configs:
                    jobs.append({"kind": "eval", "key": f"eval-{name}-t{k:06d}-{c}", "deps": [f"train-{name}"],
                                 "cost": 0.6 * profile.eval_episodes, "advice": a, "run": r, "trial": k, "test": c,
                                 "policy": str(ck), "scenario": scenarios[c], "tactic": profile.tactic,
                                 "episodes": profile.eval_episodes, "seed": EVAL_SEED[c]})
    for c in profile.test_configs:
        jobs.append({"kind": "eval", "key": f"eval-heuristic-{c}", "deps": [], "cost": 0.5 * profile.heuristic_episodes,
                     "test": c, "policy": "heuristic", "scenario": scenarios[c], "tactic": profile.tactic,
                     "episodes": profile.heuristic_episodes, "seed": EVAL_SEED[c]})
    if profile.transfer_advice in profile.advice and profile.attacks:
        name = run_name(profile.transfer_advice, 0)
        pol = str(out / "runs" / name / "checkpoints" / f"trial_{profile.trials:06d}.pt")
        dep = [f"train-{name}"]
        plots = out / "plots"
        common = {"deps": dep, "policy": pol, "seed": TRANSFER_SEED, "script": None}
        tag = f"{adv_tag(profile.transfer_advice * 100)} % advice"
        jobs += [
            {**common, "kind": "episodes", "key": "overloaded-threat", "cost": 4.0 * profile.overloaded_episodes,
             "scenario": "overloaded", "tactic": "threat", "episodes": profile.overloaded_episodes,
             "plot": str(plots / "fig5_overloaded.png"),
             "title": f"Fig. 5: overloaded 50 v 100, {tag}, threat tactic"},
            {**common, "kind": "episodes", "key": "overloaded-closest", "cost": 4.0 * profile.overloaded_episodes,
             "scenario": "overloaded", "tactic": "closest", "episodes": profile.overloaded_episodes,
             "plot": str(plots / "overloaded_closest.png"),
             "title": f"overloaded 50 v 100, {tag}, closest enemy"},
            {**common, "kind": "episodes", "key": "decoy-ai", "cost": 1.0 * profile.decoy_episodes,
             "scenario": "decoy", "tactic": "closest", "episodes": profile.decoy_episodes,
             "plot": str(plots / "fig6_decoy_ai.png"),
             "title": f"Fig. 6: decoy, AI alone ({tag}, closest enemy)"},
            {**common, "kind": "episodes", "key": "decoy-ai-threat", "cost": 3.0 * profile.decoy_episodes,
             "scenario": "decoy", "tactic": "threat", "episodes": profile.decoy_episodes,
             "plot": str(plots / "decoy_ai_threat.png"),
             "title": f"decoy, AI alone ({tag}, threat tactic)"},
            {**common, "kind": "episodes", "key": "decoy-hitl", "cost": 1.0 * profile.decoy_episodes,
             "scenario": "decoy", "tactic": "closest", "episodes": profile.decoy_episodes,
             "script": "decoy-operator", "plot": str(plots / "fig7_decoy_hitl.png"),
             "title": f"Fig. 7: decoy, operator script + AI ({tag})"},
        ]
        ref = {**common, "deps": [], "policy": "heuristic"}  # the expert alone: what the drone layer is measured against
        jobs += [
            {**ref, "kind": "episodes", "key": "overloaded-heuristic", "cost": 4.0 * profile.overloaded_episodes,
             "scenario": "overloaded", "tactic": "threat", "episodes": profile.overloaded_episodes,
             "plot": str(plots / "overloaded_heuristic.png"), "title": "overloaded 50 v 100, heuristic expert, threat tactic"},
            {**ref, "kind": "episodes", "key": "decoy-hitl-heuristic", "cost": 3.0 * profile.decoy_episodes,
             "scenario": "decoy", "tactic": "closest", "episodes": profile.decoy_episodes, "script": "decoy-operator",
             "plot": str(plots / "decoy_hitl_heuristic.png"), "title": "decoy, operator script + heuristic expert"},
        ]
        jobs = [j for j in jobs if j["kind"] != "episodes" or j["key"] in profile.attacks]
    return jobs


def _priority(job: dict) -> tuple:
    """Short jobs of finished runs first (partial figures early), then trainings run by run."""
    if job["kind"] == "train":
        return (1, job["run"], job["advice"])
    return (0, job.get("run", -1), job.get("trial", 0))


# -- results on disk ---------------------------------------------------------------------------

def write_json_atomic(path: Path, obj: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(obj, indent=1, sort_keys=False) + "\n"
    replace_atomically(path, lambda tmp: tmp.write_text(text))


def result_path(out: Path, key: str) -> Path:
    return out / "jobs" / f"{key}.json"


def load_done(out: Path, jobs: list[dict]) -> dict[str, dict]:
    done = {}
    for j in jobs:
        p = result_path(out, j["key"])
        if p.exists():
            try:
                done[j["key"]] = json.loads(p.read_text())
            except json.JSONDecodeError:
                p.unlink()  # cannot happen with atomic writes; be safe
    return done


def code_version() -> dict:
    """The git commit of the code running now, and whether the work tree had local changes."""
    import subprocess

    root = Path(__file__).resolve().parent.parent
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True,
                              timeout=10).stdout.strip()
        dirty = bool(subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                                    capture_output=True, text=True, timeout=10).stdout.strip())
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}
    return {"commit": head or None, "dirty": dirty,
            "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def _check_out_dir(profile: Profile, out: Path, resume: bool) -> None:
    manifest = out / "sweep.json"
    wanted = to_mapping(profile)
    if resume:
        if not manifest.exists():
            if out.exists() and any(out.iterdir()):
                raise UserError(f"--resume: {out} holds no sweep (no sweep.json)")
        else:
            have = json.loads(manifest.read_text()).get("profile") or {}
            now = json.loads(json.dumps(wanted))
            if any(have[k] != now[k] for k in have.keys() & now.keys()):
                raise UserError(f"--resume: {out} holds a sweep of profile {have.get('name')!r} with another scale; "
                                f"use the same --profile or another --out")
            return
    elif out.exists() and any(out.iterdir()):
        raise UserError(f"--out {out}: exists and is not empty (use --resume to continue the sweep in it)")
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(manifest, {"profile": wanted, "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                                 "code": code_version()})


# -- progress ----------------------------------------------------------------------------------

def _fmt_s(s: float) -> str:
    s = int(round(s))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}h{m:02d}m" if h else f"{m}m{sec:02d}s"


class SweepProgress:
    """One line per finished job on a stream: jobs and runs done, elapsed time, ETA (cost-weighted)."""

    def __init__(self, jobs: list[dict], done: dict[str, dict], stream: TextIO | None) -> None:
        self.stream = stream
        self.total = len(jobs)
        self.cost = {j["key"]: float(j["cost"]) for j in jobs}
        self.kind = {j["key"]: j["kind"] for j in jobs}
        self.n_kind = {k: sum(1 for j in jobs if j["kind"] == k) for k in ("train", "eval", "episodes")}
        self.done = set(done)
        self.cost_left = sum(c for k, c in self.cost.items() if k not in self.done)
        self.cost_session = 0.0
        self.t0 = time.perf_counter()
        self.failed = 0

    def counts(self) -> dict[str, int]:
        return {k: sum(1 for key in self.done if self.kind[key] == k) for k in self.n_kind}

    def eta_s(self) -> float | None:
        el = time.perf_counter() - self.t0
        if self.cost_session <= 0 or el <= 0:
            return None
        return self.cost_left * el / self.cost_session

    def line(self, note: str = "") -> str:
        c = self.counts()
        eta = self.eta_s()
        return (f"[{len(self.done)}/{self.total} jobs | runs {c['train']}/{self.n_kind['train']} | evals "
                f"{c['eval']}/{self.n_kind['eval']} | attacks {c['episodes']}/{self.n_kind['episodes']}"
                f"{' | failed ' + str(self.failed) if self.failed else ''} | elapsed "
                f"{_fmt_s(time.perf_counter() - self.t0)} | ETA {_fmt_s(eta) if eta is not None else '?'}] {note}")

    def start(self, note: str) -> None:
        self._say(self.line(note))

    def finish(self, key: str, note: str, ok: bool = True) -> None:
        if ok:
            self.done.add(key)
        else:
            self.failed += 1
        self.cost_left -= self.cost[key]
        self.cost_session += self.cost[key]
        self._say(self.line(note))

    def _say(self, text: str) -> None:
        if self.stream is not None:
            self.stream.write(text + "\n")
            self.stream.flush()


def _note(job: dict, res: dict | None, err: str | None) -> str:
    if err is not None:
        return f"FAILED {job['key']}: {err.splitlines()[0]}"
    if job["kind"] == "train":
        return (f"trained {run_name(job['advice'], job['run'])}: {res['trials']} trials in {_fmt_s(res['elapsed_s'])}, "
                f"training success {res['success_rate_all']:.0%}")
    return f"{job['key']}: success {res['success_rate']:.0%} ({res['episodes']} ep, {res['elapsed_s']:.0f} s)"


# -- the driver --------------------------------------------------------------------------------

def report(profile: Profile, out: str | Path) -> dict:
    """Write the figures from the jobs finished so far (a sweep running or interrupted); runs nothing."""
    out = Path(out).resolve()
    if not (out / "sweep.json").exists():
        raise UserError(f"--report-only: {out} holds no sweep (no sweep.json)")
    _check_out_dir(profile, out, resume=True)
    jobs = plan(profile, out)
    done = load_done(out, jobs)
    figures = build_figures(profile, out, jobs, done, {}, wall_s=0.0, executor="none", slots=0, skipped=len(done))
    write_outputs(profile, out, figures)
    return figures


def run_sweep(profile: Profile, out: str | Path, executor, *, resume: bool = False,
              stream: TextIO | None = sys.stderr, on_result: Callable[[dict, dict], None] | None = None) -> dict:
    """Run every unfinished job of the sweep, then write the figures; returns the figures.

    ``executor`` is an executor of ``policies.jobs`` or a function that makes one (called once
    the output directory has been checked, so that bad input starts no workers).
    """
    out = Path(out).resolve()
    _check_out_dir(profile, out, resume)
    if callable(executor) and not hasattr(executor, "submit"):
        executor = executor()
    session_code = code_version()
    jobs = plan(profile, out)
    by_key = {j["key"]: j for j in jobs}
    done = load_done(out, jobs)
    progress = SweepProgress(jobs, done, stream)
    skipped = len(done)
    skipped_keys = set(done)
    progress.start(f"{profile.describe()}; executor {executor.name} ({executor.slots} slots)"
                   + (f"; {skipped} jobs already done, skipped" if skipped else ""))
    pending = sorted((j for j in jobs if j["key"] not in done), key=_priority)
    failed: dict[str, str] = {}
    inflight: dict[int, dict] = {}
    t0 = time.perf_counter()
    try:
        while pending or inflight:
            ready = [j for j in pending if all(d in done for d in j["deps"])]
            while ready and len(inflight) < executor.slots:
                j = ready.pop(0)
                pending.remove(j)
                payload = {k: v for k, v in j.items() if k not in ("deps", "cost")}
                token = executor.submit(payload)
                inflight[token] = j
            blocked = [j for j in pending if any(d in failed for d in j["deps"])]
            for j in blocked:
                pending.remove(j)
                failed[j["key"]] = "a job it depends on failed"
                progress.finish(j["key"], f"skipped {j['key']}: a job it depends on failed", ok=False)
            if not inflight:
                if pending:  # nothing runs and nothing can start
                    raise RuntimeError(f"sweep stuck: {len(pending)} jobs wait for jobs that will not run")
                break
            for token, res, err in executor.wait(timeout=10.0):
                j = inflight.pop(token)
                if err is None:
                    write_json_atomic(result_path(out, j["key"]), res)
                    done[j["key"]] = res
                    if on_result is not None:
                        on_result(j, res)
                else:
                    failed[j["key"]] = err
                progress.finish(j["key"], _note(j, res, err), ok=err is None)
    finally:
        executor.close()
    wall = time.perf_counter() - t0
    figures = build_figures(profile, out, jobs, done, failed, wall_s=wall, executor=executor.name,
                            slots=executor.slots, skipped=skipped)
    figures["code"] = {"sweep_created": json.loads((out / "sweep.json").read_text()).get("code"),
                       "this_session": session_code}
    with open(out / "sessions.jsonl", "a") as fh:  # which code ran which jobs, session after session
        fh.write(json.dumps({**session_code, "wall_s": round(wall, 1), "executor": executor.name,
                             "jobs_run": sorted(k for k in done if k not in skipped_keys),
                             "failed": sorted(failed)}) + "\n")
    write_outputs(profile, out, figures)
    if stream is not None:
        stream.write(f"sweep finished in {_fmt_s(wall)}: {out / 'results.json'}, {out / 'summary.md'}, plots in {out / 'plots'}\n")
        if failed:
            stream.write(f"{len(failed)} jobs failed or were skipped: {', '.join(sorted(failed)[:5])}"
                         f"{' ...' if len(failed) > 5 else ''}\n")
    del by_key
    return figures


# -- figures -----------------------------------------------------------------------------------

def _mean(x: np.ndarray, axis: int = 0) -> np.ndarray:
    """Mean across runs, ignoring runs not evaluated yet (NaN where none is)."""
    x = np.asarray(x, dtype=float)
    n = np.isfinite(x).sum(axis=axis)
    tot = np.where(np.isfinite(x), x, 0.0).sum(axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, tot / np.maximum(n, 1), np.nan)


def _std(x: np.ndarray, axis: int = 0) -> np.ndarray:
    """Sample standard deviation across runs (ddof=1; 0 with a single run), ignoring missing runs."""
    x = np.asarray(x, dtype=float)
    n = np.isfinite(x).sum(axis=axis)
    m = np.expand_dims(_mean(x, axis), axis)
    ss = np.where(np.isfinite(x), (x - m) ** 2, 0.0).sum(axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 1, np.sqrt(ss / np.maximum(n - 1, 1)), np.where(n == 1, 0.0, np.nan))


def _r(x, nd: int = 4):
    if isinstance(x, np.ndarray):
        x = x.tolist()
    if isinstance(x, (list, tuple)):
        return [_r(v, nd) for v in x]
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return None
    return round(float(x), nd)


def build_figures(profile: Profile, out: Path, jobs: list[dict], done: dict[str, dict], failed: dict[str, str],
                  *, wall_s: float, executor: str, slots: int, skipped: int) -> dict:
    """Every number of the sweep from the job results (missing results are NaN / None)."""
    cks = profile.checkpoint_trials()
    tests = list(profile.test_configs)
    k_last = min(3, len(cks))
    curves: dict[str, Any] = {}
    finals: dict[str, Any] = {}
    training: dict[str, Any] = {}
    for a in profile.advice:
        tag = adv_tag(a)
        sr = np.full((profile.runs, len(cks), len(tests)), np.nan)
        for r in range(profile.runs):
            for i, k in enumerate(cks):
                for c_i, c in enumerate(tests):
                    res = done.get(f"eval-{run_name(a, r)}-t{k:06d}-{c}")
                    if res is not None:
                        sr[r, i, c_i] = res["success_rate"]
        entry: dict[str, Any] = {"trials": cks}
        fin: dict[str, Any] = {}
        groups = {c: sr[:, :, ci] for ci, c in enumerate(tests)}
        groups["pooled"] = sr.mean(axis=2)
        unseen = [ci for ci, c in enumerate(tests) if c != "seen"]
        if unseen:
            groups["unseen"] = sr[:, :, unseen].mean(axis=2)
        for g, m in groups.items():
            entry[g] = {"mean": _r(_mean(m)), "std": _r(_std(m)), "runs": _r(m)}
            last = m[:, -k_last:].mean(axis=1)  # per run: mean over the last checkpoints (NaN: not done)
            fin[g] = {"mean": _r(_mean(last)), "std": _r(_std(last)), "runs": int(np.isfinite(last).sum()),
                      "auc": _r(_mean(m.mean(axis=1))), "trials_to_80": _first_at(cks, _mean(m), 0.8)}
        curves[tag] = entry
        finals[tag] = fin
        tr = [done.get(f"train-{run_name(a, r)}") for r in range(profile.runs)]
        tr_ok = [t for t in tr if t is not None]
        training[tag] = {
            "runs_done": len(tr_ok),
            "train_wall_s": _r([t["train_wall_s"] for t in tr_ok], 1),
            "success_rate_all": _r([t["success_rate_all"] for t in tr_ok]),
            "train_success_curve": _r(_rolling_mean([t["train_success"] for t in tr_ok], profile.checkpoint_every)),
        }
    heuristic = {c: _slim(done.get(f"eval-heuristic-{c}")) for c in tests}
    attacks = {key: _slim(done.get(key)) for key in profile.attacks}
    core_s = {k: round(sum(done[j["key"]]["elapsed_s"] for j in jobs if j["kind"] == k and j["key"] in done), 1)
              for k in ("train", "eval", "episodes")}
    cpu_s = {k: round(sum(done[j["key"]].get("cpu_s", 0.0) for j in jobs if j["kind"] == k and j["key"] in done), 1)
             for k in ("train", "eval", "episodes")}
    figures = {
        "profile": to_mapping(profile),
        "scale": profile.describe(),
        "test_configs": {c: TEST_DESCRIPTIONS[c] for c in tests},
        "final_window_checkpoints": k_last,
        "std": "sample standard deviation across training runs (ddof=1)",
        "curves": curves,
        "final": finals,
        "training": training,
        "heuristic": heuristic,
        "attacks": attacks,
        "time": {"wall_s_this_session": round(wall_s, 1), "core_s": core_s, "core_s_total": round(sum(core_s.values()), 1),
                 "cpu_s": cpu_s, "cpu_s_total": round(sum(cpu_s.values()), 1),
                 "core_s_note": "core_s: wall time inside the workers (inflated when the machine is shared); cpu_s: CPU time",
                 "core_s_planned_estimate": round(sum(j["cost"] for j in jobs), 1),
                 "executor": executor, "slots": slots, "jobs": len(jobs), "jobs_skipped_as_done": skipped,
                 "jobs_done": sum(1 for j in jobs if j["key"] in done)},
        "failed": failed,
        "complete": not failed and all(j["key"] in done for j in jobs),
        "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    figures["claims"] = claims(profile, figures)
    return figures


def _slim(res: dict | None) -> dict | None:
    """A job result without its host and pid; attacks also get the share of trials not lost."""
    if res is None:
        return None
    out = {k: v for k, v in res.items() if k not in ("host", "pid")}
    if "outcomes" in out and out["outcomes"]:
        out["not_defeated_rate"] = round(1.0 - out["defeats"] / len(out["outcomes"]), 4)
    return out


def _first_at(trials: list[int], mean: np.ndarray, level: float) -> int | None:
    for k, m in zip(trials, mean):
        if np.isfinite(m) and m >= level:
            return int(k)
    return None


def _rolling_mean(series: list[list[bool]], width: int) -> list[float]:
    if not series:
        return []
    n = min(len(s) for s in series)
    x = np.array([s[:n] for s in series], dtype=float).mean(axis=0)
    return [float(x[max(0, i - width + 1): i + 1].mean()) for i in range(n)]


def claims(profile: Profile, f: dict) -> dict:
    """The paper's claims (a)-(e), each with the numbers, the criterion and the verdict."""
    fin = f["final"]
    out: dict[str, Any] = {}

    def g(a, grp, what="mean"):
        return (fin.get(adv_tag(a)) or {}).get(grp, {}).get(what)

    def ok(*vals):
        return all(v is not None for v in vals)

    if 0.0 in profile.advice and 0.1 in profile.advice:
        f0, f1, u0, u1 = g(0.0, "pooled"), g(0.1, "pooled"), g(0.0, "pooled", "auc"), g(0.1, "pooled", "auc")
        t0, t1 = g(0.0, "pooled", "trials_to_80"), g(0.1, "pooled", "trials_to_80")
        out["a"] = {"claim": "10 % advice trains faster and reaches a higher success rate than AI alone (0 %)",
                    "criterion": "final(0.1) > final(0) and mean over all checkpoints(0.1) > that of 0 (pooled test configurations)",
                    "final_0": f0, "final_0.1": f1, "auc_0": u0, "auc_0.1": u1, "trials_to_80_0": t0, "trials_to_80_0.1": t1,
                    "holds": bool(f1 > f0 and u1 > u0) if ok(f0, f1, u0, u1) else None}
    if 0.1 in profile.advice and 0.2 in profile.advice:
        f1, f2, s1, s2 = g(0.1, "pooled"), g(0.2, "pooled"), g(0.1, "pooled", "std"), g(0.2, "pooled", "std")
        out["b"] = {"claim": "20 % advice does better than 10 % and with lower variance across runs",
                    "criterion": "final(0.2) > final(0.1) and std across runs of final(0.2) < that of 0.1",
                    "final_0.1": f1, "final_0.2": f2, "std_0.1": s1, "std_0.2": s2,
                    "holds": bool(f2 > f1 and s2 < s1) if ok(f1, f2, s1, s2) else None}
    if 1.0 in profile.advice and "unseen" in next(iter(fin.values()), {}):
        others = {adv_tag(a): g(a, "unseen") for a in profile.advice if a != 1.0}
        full, seen_full = g(1.0, "unseen"), g(1.0, "seen") if "seen" in profile.test_configs else None
        vals = [v for v in others.values() if v is not None]
        out["c"] = {"claim": "100 % advice (full imitation) does poorly on test configurations it did not train on",
                    "criterion": "final(1.0) on the unseen configurations is below every other advice level's",
                    "final_unseen_1": full, "final_seen_1": seen_full, "final_unseen_others": others,
                    "holds": bool(full < min(vals)) if (full is not None and vals) else None}
    ov = f["attacks"].get("overloaded-threat")
    ovc = f["attacks"].get("overloaded-closest")
    out["d"] = {"claim": f"a drone layer trained with {adv_tag(profile.transfer_advice * 100)} % advice defeats the overloaded attack (50 vs 100)",
                "criterion": "success rate >= 0.9 on overloaded (threat tactic)",
                "success_threat": ov and ov["success_rate"], "episodes": ov and ov["episodes"],
                "success_closest": ovc and ovc["success_rate"],
                "success_heuristic_expert": (f["attacks"].get("overloaded-heuristic") or {}).get("success_rate"),
                "holds": bool(ov["success_rate"] >= 0.9) if ov else None}
    ai, hitl, ait = (f["attacks"].get(k) for k in ("decoy-ai", "decoy-hitl", "decoy-ai-threat"))
    out["e"] = {"claim": "in the decoy attack the trained AI alone is deceived; a human operator working with it defeats it",
                "criterion": "AI alone (closest enemy) succeeds in under half the trials, operator + AI in at least half",
                "success_ai": ai and ai["success_rate"], "success_ai_threat": ait and ait["success_rate"],
                "success_hitl": hitl and hitl["success_rate"], "episodes": hitl and hitl["episodes"],
                "not_defeated_ai": ai and ai.get("not_defeated_rate"), "not_defeated_hitl": hitl and hitl.get("not_defeated_rate"),
                "success_operator_with_heuristic": (f["attacks"].get("decoy-hitl-heuristic") or {}).get("success_rate"),
                "operator": "policies/scripts/decoy-operator.cuas applied in-process to the policies' Supervisor (policies/script_operator.py)",
                "holds": bool(ai["success_rate"] < 0.5 and hitl["success_rate"] >= 0.5) if (ai and hitl) else None,
                "holds_area_protected": bool(ai["not_defeated_rate"] < 0.5 and hitl["not_defeated_rate"] >= 0.5)
                if (ai and hitl and "not_defeated_rate" in ai and "not_defeated_rate" in hitl) else None}
    return out


# -- outputs -----------------------------------------------------------------------------------

COLORS = {"0": "tab:gray", "0.1": "tab:orange", "0.2": "tab:blue", "1": "tab:red"}


def _label(tag: str) -> str:
    return "AI alone (0 % advice)" if tag == "0" else f"HITL, {float(tag) * 100:g} % advice"


def plot_curves(f: dict, tags: list[str], group: str, path: Path, title: str, heuristic: float | None = None) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=100)
    for tag in tags:
        c = f["curves"].get(tag)
        if c is None:
            continue
        x = np.array(c["trials"], dtype=float)
        m = np.array([np.nan if v is None else v for v in c[group]["mean"]], dtype=float)
        s = np.array([np.nan if v is None else v for v in c[group]["std"]], dtype=float)
        col = COLORS.get(tag)
        ax.plot(x, m, color=col, lw=1.6, label=_label(tag))
        ax.fill_between(x, np.clip(m - s, 0, 1), np.clip(m + s, 0, 1), color=col, alpha=0.18)
    if heuristic is not None:
        ax.axhline(heuristic, color="k", ls=":", lw=1, label="heuristic expert alone")
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("training trials")
    ax.set_ylabel("success rate (held-out test)")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_panels(f: dict, path: Path, tests: list[str]) -> Path:
    """All advice levels, one panel per test configuration (and pooled)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = [*tests, "pooled"]
    cols = 2
    rows = math.ceil(len(groups) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(9, 3.0 * rows), dpi=90, squeeze=False)
    for ax, grp in zip(axes.flat, groups):
        for tag, c in f["curves"].items():
            x = np.array(c["trials"], dtype=float)
            m = np.array([np.nan if v is None else v for v in c[grp]["mean"]], dtype=float)
            s = np.array([np.nan if v is None else v for v in c[grp]["std"]], dtype=float)
            col = COLORS.get(tag)
            ax.plot(x, m, color=col, lw=1.4, label=_label(tag))
            ax.fill_between(x, np.clip(m - s, 0, 1), np.clip(m + s, 0, 1), color=col, alpha=0.15)
        h = (f["heuristic"].get(grp) or {}).get("success_rate") if grp in f["heuristic"] else None
        if h is not None:
            ax.axhline(h, color="k", ls=":", lw=1, label="heuristic expert")
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(grp if grp == "pooled" else f"{grp}: {TEST_DESCRIPTIONS.get(grp, '')}", fontsize=8)
        ax.grid(alpha=0.3)
        ax.set_xlabel("training trials", fontsize=8)
    for ax in list(axes.flat)[len(groups):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_training(f: dict, path: Path, width: int) -> Path:
    """Success rate of the training trials themselves (rolling window, mean over runs)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=100)
    for tag, t in f["training"].items():
        y = np.array([np.nan if v is None else v for v in t["train_success_curve"]], dtype=float)
        if y.size:
            ax.plot(np.arange(1, y.size + 1), y, color=COLORS.get(tag), lw=1.4,
                    label=f"{_label(tag)} ({t['runs_done']} runs)")
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("training trial")
    ax.set_ylabel(f"training success (last {width} trials)")
    ax.set_title("success of the training trials (with exploration and the expert's advice)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def _pooled_heuristic(f: dict) -> float | None:
    vals = [v["success_rate"] for v in f["heuristic"].values() if v]
    return float(np.mean(vals)) if vals else None


def write_outputs(profile: Profile, out: Path, f: dict) -> None:
    plots = out / "plots"
    plots.mkdir(parents=True, exist_ok=True)
    made = []
    tags = list(f["curves"])
    h = _pooled_heuristic(f)
    if "0" in tags and "0.1" in tags:
        made.append(plot_curves(f, ["0", "0.1"], "pooled", plots / "fig3_advice_10.png",
                                f"Fig. 3: HITL with 10 % advice vs AI alone ({profile.name}: {profile.runs} runs, mean +-1 std)", h))
    if "0" in tags and "0.2" in tags:
        made.append(plot_curves(f, ["0", "0.2"], "pooled", plots / "fig4_advice_20.png",
                                f"Fig. 4: HITL with 20 % advice vs AI alone ({profile.name}: {profile.runs} runs, mean +-1 std)", h))
    made.append(plot_curves(f, tags, "pooled", plots / "advice_levels.png",
                            f"every advice level, pooled test configurations ({profile.name})", h))
    made.append(plot_panels(f, plots / "advice_levels_by_test.png", list(profile.test_configs)))
    made.append(plot_training(f, plots / "training_success.png", profile.checkpoint_every))
    f["plots"] = sorted({p.name for p in made} | {p.name for p in plots.glob("*.png")})
    write_json_atomic(out / "results.json", f)
    (out / "summary.md").write_text(summary_markdown(profile, f))


def _pct(x) -> str:
    return "—" if x is None else f"{100 * x:.0f} %"


def _pm(d: dict | None) -> str:
    if not d or d.get("mean") is None:
        return "—"
    return f"{100 * d['mean']:.0f} ± {100 * (d.get('std') or 0):.0f} %"


def summary_markdown(profile: Profile, f: dict) -> str:
    tests = list(profile.test_configs)
    groups = [*tests, *(["unseen"] if any(c != "seen" for c in tests) else []), "pooled"]
    lines = [f"# Experiment sweep: profile `{profile.name}`", "", f"Scale: {f['scale']}.", ""]
    if not f["complete"]:
        lines += [f"**Partial results**: {f['time']['jobs_done']} of {f['time']['jobs']} jobs done; the verdicts below "
                  "use only what is done.", ""]
    lines += ["Test configurations (held out: evaluation seeds never used in training):", ""]
    lines += [f"- `{c}`: {d}" for c, d in f["test_configs"].items()]
    k = f["final_window_checkpoints"]
    lines += ["", f"## Success rate of the drone layer (tactic `{profile.tactic}`)", "",
              f"Final = mean over the last {k} checkpoints of each run, then mean ± std across the {profile.runs} runs; "
              "AUC = mean over every checkpoint; trials to 80 % = first checkpoint where the mean across runs (pooled) "
              "reaches 80 %.", ""]
    lines.append("| advice | " + " | ".join(f"final `{g}`" for g in groups) + " | AUC pooled | trials to 80 % | training time per run |")
    lines.append("|---" * (len(groups) + 4) + "|")
    for tag, fin in f["final"].items():
        tw = f["training"][tag]["train_wall_s"]
        lines.append(f"| {float(tag) * 100:g} % | " + " | ".join(_pm(fin.get(g)) for g in groups)
                     + f" | {_pct(fin['pooled']['auc'])} | {fin['pooled']['trials_to_80'] or 'not reached'} | "
                     + (f"{np.mean(tw):.0f} s" if tw else "—") + " |")
    hs = " | ".join(_pct((f['heuristic'].get(c) or {}).get('success_rate')) for c in tests)
    lines += ["", f"Heuristic expert alone (the pseudo-human), per test configuration ({', '.join(tests)}): {hs}.", ""]
    lines += ["## Attacks", "", "Success: every enemy neutralized before the time-out; not defeated: no enemy reached the "
              "restricted area (success or time-out).", "",
              "| attack | tactic | drone layer | operator | episodes | success | not defeated | first trial (plot) |",
              "|---|---|---|---|---|---|---|---|"]
    trained = f"{adv_tag(profile.transfer_advice * 100)} % advice, run 0"
    names = {"overloaded-threat": ("overloaded 50 vs 100", "threat", trained, "—"),
             "overloaded-closest": ("overloaded 50 vs 100", "closest", trained, "—"),
             "overloaded-heuristic": ("overloaded 50 vs 100", "threat", "heuristic expert", "—"),
             "decoy-ai": ("decoy 5 vs 3", "closest", trained, "—"),
             "decoy-ai-threat": ("decoy 5 vs 3", "threat", trained, "—"),
             "decoy-hitl": ("decoy 5 vs 3", "closest", trained, "decoy-operator script"),
             "decoy-hitl-heuristic": ("decoy 5 vs 3", "closest", "heuristic expert", "decoy-operator script")}
    for key in profile.attacks:
        att, tac, layer, op = names[key]
        r = f["attacks"].get(key)
        if r is None:
            lines.append(f"| {att} | {tac} | {layer} | {op} | — | not run | — | — |")
            continue
        lines.append(f"| {att} | {tac} | {layer} | {op} | {r['episodes']} | "
                     f"{_pct(r['success_rate'])} | {_pct(r.get('not_defeated_rate'))} | {r.get('plot_outcome', '—')}, {r.get('plot_enemies_neutralized', '—')}/"
                     f"{r.get('plot_enemies', '—')} enemies neutralized (`{r.get('plot', '')}`) |")
    lines += ["", "## The paper's claims", "", "| claim | criterion | verdict |", "|---|---|---|"]
    for c, d in f["claims"].items():
        v = "**" + {True: "holds", False: "does not hold", None: "not measured"}[d["holds"]] + "**"
        if d.get("holds_area_protected") is not None:
            v += (f"; with 'defeats' read as 'no enemy reaches the area': "
                  f"**{'holds' if d['holds_area_protected'] else 'does not hold'}**")
        lines.append(f"| ({c}) {d['claim']} | {d['criterion']} | {v} |")
    t = f["time"]
    lines += ["", "## Time", "",
              f"Wall time of this session: {_fmt_s(t['wall_s_this_session'])} on {t['slots']} {t['executor']} worker slots "
              f"({t['jobs_skipped_as_done']} of {t['jobs']} jobs were already done). Wall time inside the jobs: training "
              f"{_fmt_s(t['core_s']['train'])}, evaluation {_fmt_s(t['core_s']['eval'])}, attacks {_fmt_s(t['core_s']['episodes'])}; "
              f"CPU time: {_fmt_s(t['cpu_s_total'])} in all.", ""]
    if f["failed"]:
        lines += ["## Failed jobs", ""] + [f"- `{k}`: {v.splitlines()[0]}" for k, v in sorted(f["failed"].items())] + [""]
    lines += ["Plots: " + ", ".join(f"`plots/{p}`" for p in f.get("plots", [])), ""]
    return "\n".join(lines)
