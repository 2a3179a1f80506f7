"""Is a person's advice learned? Live HITL training with a scripted operator, then the AI alone.

    python bench/hitl.py OUT.json [--trials K] [--seeds 0 1 2] [--episodes E] [--arms operator reward none]
    python bench/hitl.py --table OUT.json          # the markdown table of docs/learning.md
    python bench/hitl.py OUT.json --at 5 10 20 --keep DIR   # also the AI alone after 5, 10, 20 trials; keep the runs
    python bench/hitl.py --curve DIR OUT.json --at 5 10 20  # the same from the runs kept in DIR
    python bench/hitl.py OUT.json --latency-only            # the loop's latency while training, alone

For each arm and learner seed S, one command trains the drone layer live, over the MAVLink link
against a lockstep swarm subprocess, with the ground station's learner beside the loop:

    cuas run --learn DIR --scenario default --episodes K --seed 1000000+1000*S \\
             --learn-config hitl.yaml [--script teach-intercept | teach-reward] --record DIR/rec --quiet

``hitl.yaml`` makes the operator the only human: the pseudo-human neither flies (phi_h 0) nor
grades (reward_advice 0); a batch row comes from B_H with probability 0.2 (only the operator's
samples are there). Arms: ``operator`` (the shipped ``teach-intercept`` script: takes over every
drone within 1200 m of its target and flies it in, and judges every approach with ``reward``),
``reward`` (``teach-reward``: the same judgement, never a takeover), ``none`` (no operator).
The drone layer starts as a fresh actor (``checkpoints/trial_000000.pt``). Then the AI alone,
greedy, on held-out seeds:

    cuas eval --policy CKPT --scenario default --tactic closest --episodes E --seed 1 --json

before training (the fresh actor) and after the K trials (``policy.pt``), and the analytical
interceptor (``--policy heuristic``) on the same seeds for reference. Plus the loop's latency
while training in real time: one 5v3 trial at ``--speedup 20`` with the operator script
(``cuas run --learn ... --episodes 3 --json``: ``loop_ms_p99`` of each trial). Writes one JSON with every figure, the
commands, the machine's calibration and the commit.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CUAS = str(Path(sys.executable).with_name("cuas"))
HITL_YAML = "phi_h: 0.0\nreward_advice: 0.0\nadvice: 0.2\nseed: {seed}\n"
SCRIPTS = {"operator": "teach-intercept", "reward": "teach-reward", "none": None}
BENCH_5V3 = """
description: 5 allies vs 3 enemies, otherwise the default scenario (bench train)
allies: {count: [5, 5], spawn_radius_m: [0.0, 300.0]}
enemies: {count: [3, 3], spawn_distance_m: [1500.0, 2500.0], speed_m_s: [3.0, 6.0],
          payload_probs: [0.1, 0.2, 0.3, 0.4], gcs_controlled_prob: 0.5, plan: direct}
"""


def cuas(*args: str, json_out: bool = False) -> dict | None:
    res = subprocess.run([CUAS, *args], check=True, capture_output=True, text=True)
    return json.loads(res.stdout) if json_out else None


def evaluate(policy: Path | str, episodes: int) -> dict:
    got = cuas(
        "eval",
        "--policy",
        str(policy),
        "--scenario",
        "default",
        "--tactic",
        "closest",
        "--episodes",
        str(episodes),
        "--seed",
        "1",
        "--json",
        json_out=True,
    )
    return {k: got[k] for k in ("success_rate", "defeats", "timeouts", "mean_steps")}


def curve(learn: Path, at: list[int], episodes: int) -> dict:
    """The AI alone after each of the trials ``at`` (their checkpoints)."""
    return {str(k): evaluate(learn / "checkpoints" / f"trial_{k:06d}.pt", episodes) for k in at}


def curve_of_kept(kept: Path, path: str, at: list[int]) -> None:
    """``--curve``: add the checkpoints' evaluations to a result file from its runs kept in ``kept``
    (and the analytical interceptor's reference, when the file has none)."""
    d = json.loads(Path(path).read_text())
    for r in d["runs"]:
        r["curve"] = {**r.get("curve", {}), **curve(kept / f"{r['arm']}-s{r['seed']}" / "learn", at, d["episodes"])}
        print(r["arm"], r["seed"], {k: v["success_rate"] for k, v in r["curve"].items()}, flush=True)
        Path(path).write_text(json.dumps(d, indent=1) + "\n")
    if "reference_heuristic" not in d:
        d["reference_heuristic"] = evaluate("heuristic", d["episodes"])
        Path(path).write_text(json.dumps(d, indent=1) + "\n")


def live_training(tmp: Path, arm: str, seed: int, trials: int) -> tuple[Path, list[str], float]:
    run = tmp / f"{arm}-s{seed}"
    cfg = tmp / f"hitl-s{seed}.yaml"
    cfg.write_text(HITL_YAML.format(seed=seed))
    cmd = ["run", "--learn", str(run / "learn"), "--scenario", "default", "--episodes", str(trials)]
    cmd += ["--seed", str(1_000_000 + 1000 * seed), "--learn-config", str(cfg), "--record", str(run / "rec")]
    cmd += ["--quiet", "--json"]
    if SCRIPTS[arm] is not None:
        cmd += ["--script", SCRIPTS[arm]]
    t0 = time.perf_counter()
    cuas(*cmd, json_out=True)
    return run / "learn", ["cuas", *cmd], time.perf_counter() - t0


def advice_counts(learn: Path) -> dict:
    """What the trial store of the run holds: samples by source, and those with reward advice."""
    import sqlite3

    con = sqlite3.connect(f"file:{learn.parent / 'rec' / 'trials.sqlite'}?mode=ro", uri=True)
    try:
        by_source = dict(con.execute("SELECT source, COUNT(*) FROM samples GROUP BY source").fetchall())
        rewarded = con.execute("SELECT COUNT(*) FROM samples WHERE reward_h != 0").fetchone()[0]
    finally:
        con.close()
    return {"samples_by_source": by_source, "samples_with_reward_advice": rewarded}


def realtime_latency(tmp: Path, episodes: int = 3) -> dict:
    """The GCS loop's latency (last datagram of a tick in -> its last setpoint out) while the
    learner trains beside it: ``episodes`` real-time 5v3 trials at speedup 20 with the operator
    script, updates from the first tick (``learning_starts: 0``). The first trial is the process's
    first (caches loading, buffers growing): reported, and the claim is on the others."""
    (tmp / "5v3.yaml").write_text(BENCH_5V3)
    cfg = tmp / "hitl-rt.yaml"
    cfg.write_text(HITL_YAML.format(seed=0) + "learning_starts: 0\n")
    cmd = ["run", "--learn", str(tmp / "rt"), "--scenario", str(tmp / "5v3.yaml"), "--speedup", "20"]
    cmd += ["--script", "teach-intercept", "--learn-config", str(cfg), "--record", str(tmp / "rt-rec")]
    cmd += ["--episodes", str(episodes), "--quiet", "--json"]
    got = cuas(*cmd, json_out=True)
    trials = got.get("trials", [got])
    keys = ("ticks", "outcome", "loop_ms_p50", "loop_ms_p99", "loop_ms_max")
    rows = [{k: t.get(k) for k in keys} for t in trials]
    warm = rows[1:] or rows
    return {
        "command": " ".join(["cuas", *cmd]),
        "trials": rows,
        "warm_loop_ms_p99_max": max(r["loop_ms_p99"] for r in warm),
    }


def calibration() -> dict:
    import numpy as np

    a = np.zeros(8)
    t0 = time.perf_counter()
    for _ in range(100_000):
        a += 1.0
    small_op_us = (time.perf_counter() - t0) * 10
    t0 = time.perf_counter()
    x = 0
    for i in range(1_000_000):
        x += i
    loop_ns = (time.perf_counter() - t0) * 1000
    return {"numpy_small_op_us": round(small_op_us, 3), "python_loop_ns": round(loop_ns, 1)}


ARM_NAMES = {
    "operator": "operator advice (`teach-intercept`: takeovers and reward)",
    "reward": "reward advice only (`teach-reward`)",
    "none": "no advice",
}


def table(path: str) -> str:
    """The markdown table of a result file: per arm and seed, success before and after."""
    d = json.loads(Path(path).read_text())
    k = d["trials"]
    at = sorted({int(x) for r in d["runs"] for x in r.get("curve", {})})
    lines = [
        "| arm | seed | AI alone before | "
        + "".join(f"after {x} | " for x in at)
        + f"after {k} trials | defeats / time-outs after {k} | operator samples | samples with r_H |",
        "|---|---|---|" + "---|" * len(at) + "---|---|---|---|",
    ]
    for r in d["runs"]:
        src = r["samples_by_source"]
        lines.append(
            f"| {ARM_NAMES[r['arm']]} | {r['seed']} | {r['before']['success_rate']:.0%} | "
            + "".join(f"{r['curve'][str(x)]['success_rate']:.0%} | " for x in at)
            + f"{r['after']['success_rate']:.0%} | {r['after']['defeats']} / {r['after']['timeouts']} | "
            f"{src.get('operator', 0):,} | {r['samples_with_reward_advice']:,} |"
        )
    return "\n".join(lines)


def main() -> int:
    if sys.argv[1:2] == ["--table"]:
        print(table(sys.argv[2]))
        return 0
    if sys.argv[1:2] == ["--curve"]:
        ap = argparse.ArgumentParser(description="the checkpoints' evaluations of kept runs")
        ap.add_argument("kept")
        ap.add_argument("result")
        ap.add_argument("--at", type=int, nargs="+", required=True)
        a = ap.parse_args(sys.argv[2:])
        curve_of_kept(Path(a.kept), a.result, a.at)
        return 0
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out")
    ap.add_argument("--trials", type=int, default=30, help="K: live training trials per run (default 30)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--episodes", type=int, default=20, help="held-out evaluation episodes (default 20)")
    ap.add_argument("--arms", nargs="+", default=list(SCRIPTS), choices=list(SCRIPTS))
    ap.add_argument("--no-latency", action="store_true", help="skip the real-time latency run")
    ap.add_argument("--latency-only", action="store_true", help="only the real-time latency run")
    ap.add_argument("--at", type=int, nargs="*", default=[], help="also evaluate the checkpoints after these trials")
    ap.add_argument("--keep", metavar="DIR", help="keep the run directories in DIR (default: a temporary one)")
    args = ap.parse_args()
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    dirty = bool(subprocess.run(["git", "status", "--porcelain"], capture_output=True, text=True).stdout.strip())
    out: dict = {
        "bench": "hitl",
        "commit": commit,
        "dirty": dirty,
        "date": time.strftime("%Y-%m-%d"),
        "machine": {"cpu": platform.processor() or platform.machine(), **calibration()},
        "trials": args.trials,
        "episodes": args.episodes,
        "runs": [],
    }
    with tempfile.TemporaryDirectory(prefix="bench-hitl-") as d:
        tmp = Path(args.keep or d)
        tmp.mkdir(parents=True, exist_ok=True)
        for arm in [] if args.latency_only else args.arms:
            for seed in args.seeds:
                learn, cmd, wall = live_training(tmp, arm, seed, args.trials)
                row = {
                    "arm": arm,
                    "seed": seed,
                    "command": " ".join(cmd),
                    "wall_s": round(wall, 1),
                    "before": evaluate(learn / "checkpoints" / "trial_000000.pt", args.episodes),
                    "after": evaluate(learn / "policy.pt", args.episodes),
                    "curve": curve(learn, args.at, args.episodes),
                    **advice_counts(learn),
                    "metrics": [json.loads(x) for x in (learn / "metrics.jsonl").read_text().splitlines()],
                }
                out["runs"].append(row)
                print(
                    f"{arm:9s} seed {seed}: before {row['before']['success_rate']:.0%}, "
                    f"after {args.trials} trials {row['after']['success_rate']:.0%} ({wall:.0f} s)",
                    flush=True,
                )
                Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
        if not args.latency_only:  # the pseudo-human's own score
            out["reference_heuristic"] = evaluate("heuristic", args.episodes)
        Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
        if not args.no_latency:
            out["realtime_5v3"] = realtime_latency(tmp)
            lat = out["realtime_5v3"]
            print(
                "real time 5v3 while training: loop p99 by trial "
                + ", ".join(f"{r['loop_ms_p99']:.1f}" for r in lat["trials"])
                + " ms",
                flush=True,
            )
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
