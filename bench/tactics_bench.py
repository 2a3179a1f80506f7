"""The learned tactics layer against the hand-written ones, on held-out decoy-family attacks.

    python bench/tactics_bench.py docs/results/tactics.json [--trials 100] [--seeds 3] [--episodes 100]
    python bench/tactics_bench.py docs/results/tactics.json --table     # the markdown table of docs/learning.md

Arms (the drone layer is the analytical interceptor in every one):

- ``closest`` and ``threat`` alone, and ``closest`` with the track-watching operator (the pseudo-human);
- the learned tactics layer trained ``trials`` trials (epsilon decaying over half of them) with
  20 % advice from the watch-operator (``cuas train --layer tactics --expert watch-operator
  --advice 0.2``), one run per seed, then alone; the same with 20 % advice from the pseudo-human
  tactic ``threat``; and with 0 % advice (epsilon-greedy self-learning only);
- the two advised arms and ``threat`` on ``default`` and on ``overloaded`` (50 v 100).

Every evaluation flies held-out seeds (``EVAL_SEED``, disjoint from the training seeds). Success
rates come with exact binomial 95 % intervals, pooled over the training seeds and per seed.
Writes one JSON with the settings, every figure, the machine's calibration and the commit.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench import provenance  # noqa: E402  (the code, machine and command every results JSON records)
from policies.experiment_outputs import rate as cell  # noqa: E402  (a binomial interval, as docs/RESULTS.md prints it)

EVAL_SEED = 41  # evaluate's seeds: EVAL_SEED * 100000 + i; training trials use 2^31 + ...
ARMS = {
    "operator-20": {"expert": "watch-operator", "advice": 0.2},
    "threat-20": {"expert": "threat", "advice": 0.2},
    "self-0": {"expert": "threat", "advice": 0.0},
}
ADVISED = ("operator-20", "threat-20")


def train_job(arm: str, seed: int, trials: int, root: str) -> dict:
    import torch

    from policies.tactics_learning import TacticsConfig, train_tactics

    torch.set_num_threads(1)
    out = Path(root) / f"{arm}-s{seed}"
    cfg = TacticsConfig(trials=trials, seed=seed, eps_decay_trials=max(1, trials // 2), **ARMS[arm])
    t0 = time.perf_counter()
    res = train_tactics(cfg, out)
    rows = [json.loads(s) for s in (out / "metrics.jsonl").read_text().splitlines() if s.strip()]
    return {
        "arm": arm,
        "seed": seed,
        "path": str(out / "tactics.pt"),
        "train_s": round(time.perf_counter() - t0, 1),
        "training_success_last_50": round(sum(r["outcome"] == "success" for r in rows[-50:]) / min(50, len(rows)), 3),
        "updates": res["updates"],
    }


def eval_job(name: str, scenario: str, tactic: str, episodes: int, script: str | None = None) -> dict:
    import torch

    from policies.experiment_stats import binomial_ci
    from policies.jobs import _episodes

    torch.set_num_threads(1)
    job = {"scenario": scenario, "policy": "heuristic", "tactic": tactic, "episodes": episodes, "seed": EVAL_SEED}
    if script:
        job["script"] = script
    t0 = time.perf_counter()
    r = _episodes(job)
    k = sum(o == "success" for o in r["outcomes"])
    return {
        "name": name,
        "scenario": scenario,
        "success": binomial_ci(k, episodes),
        "defeats": r["defeats"],
        "timeouts": r["timeouts"],
        "s_per_trial": round((time.perf_counter() - t0) / episodes, 3),
    }


def pooled(rows: list[dict]) -> dict:
    from policies.experiment_stats import binomial_ci

    return binomial_ci(sum(r["success"]["k"] for r in rows), sum(r["success"]["n"] for r in rows))


def run(a) -> dict:
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="tactics-") as root, ProcessPoolExecutor(a.workers) as pool:
        trains = [pool.submit(train_job, arm, s, a.trials, root) for arm in ARMS for s in range(a.seeds)]
        base = [
            pool.submit(eval_job, "closest", "decoy-family", "closest", a.episodes),
            pool.submit(eval_job, "threat", "decoy-family", "threat", a.episodes),
            pool.submit(eval_job, "closest + watch-operator", "decoy-family", "closest", a.episodes, "watch-operator"),
            pool.submit(eval_job, "threat", "default", "threat", a.episodes),
            pool.submit(eval_job, "threat", "overloaded", "threat", a.overloaded_episodes),
        ]
        trained = [f.result() for f in trains]
        evals = []
        for t in trained:
            spec = f"learned:{t['path']}"
            name = f"learned {t['arm']} s{t['seed']}"
            evals.append(pool.submit(eval_job, name, "decoy-family", spec, a.episodes))
            if t["arm"] in ADVISED:
                evals.append(pool.submit(eval_job, name, "default", spec, a.episodes))
                evals.append(pool.submit(eval_job, name, "overloaded", spec, a.overloaded_episodes))
        base = [f.result() for f in base]
        evals = [f.result() for f in evals]
    arms = {}
    for arm in ARMS:
        for sc in ("decoy-family", "default", "overloaded"):
            rows = [e for e in evals if e["name"].startswith(f"learned {arm} ") and e["scenario"] == sc]
            if rows:
                arms[f"learned {arm} on {sc}"] = {"pooled": pooled(rows), "per_seed": rows}
    return {
        "what": "the learned tactics layer (pair scorer + assignment) vs closest and threat on held-out decoy-family "
        "attacks, and on default and overloaded; drone layer: the analytical interceptor",
        "trials": a.trials,
        "seeds": a.seeds,
        "episodes": a.episodes,
        "overloaded_episodes": a.overloaded_episodes,
        "eval_seed": EVAL_SEED,
        "arms_config": ARMS,
        "training": trained,
        "baselines": base,
        "learned": arms,
        "wall_s": round(time.perf_counter() - t0, 1),
    }


def table(res: dict) -> str:
    lines = ["| arm | scenario | success [95 % interval] |", "|---|---|---|"]
    for b in res["baselines"]:
        label = f"`{b['name']}`" if "+" in b["name"] else f"`{b['name']}` alone"
        lines.append(f"| {label} | `{b['scenario']}` | {cell(b['success'])} |")
    for name, v in res["learned"].items():
        arm, _, sc = name.partition(" on ")
        per = ", ".join(f"{100 * r['success']['rate']:.0f} %" for r in v["per_seed"])
        lines.append(f"| {arm} ({res['trials']} trials; per seed {per}) | `{sc}` | {cell(v['pooled'])} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", help="the JSON to write (or, with --table, to read)")
    ap.add_argument("--trials", type=int, default=100, help="training trials per run")
    ap.add_argument("--seeds", type=int, default=3, help="training runs per learned arm")
    ap.add_argument("--episodes", type=int, default=100, help="held-out trials per evaluation")
    ap.add_argument("--overloaded-episodes", type=int, default=20, help="held-out trials on overloaded (50 v 100)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--table", action="store_true", help="print the markdown table of an existing JSON")
    a = ap.parse_args(argv)
    if a.table:
        print(table(json.loads(Path(a.out).read_text())))
        return 0
    code = provenance.start(("bench",))
    res = run(a)
    res.update(provenance.finish(code, "tactics_bench.py", argv, ("bench",)))
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(res, indent=1) + "\n")
    print(table(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
