"""Paired rounds of a ``cuas bench`` between two trees of the project, on the same machine.

Machines here differ by 2-4x from one session to the next, and a shared host moves between
phases every few minutes: a change is measured against the code it changes in the same run,
one bench of each tree after the other, round after round. Each tree runs with its own code on
``PYTHONPATH`` (the benches start their swarm subprocesses with the same environment), with the
interpreter of this environment::

    git worktree add /tmp/old <commit>          # and compile its kernels: see the Makefile
    python bench/paired.py link --old /tmp/old --rounds 4 --out docs/results/paired-link.json

Writes every run's figures, and per figure the medians and the median of the new/old ratios.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent


def run_bench(tree: Path, name: str, timeout_s: float) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    r = subprocess.run(
        [sys.executable, "-m", "gcs", "bench", name, "--json"],
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )
    if r.returncode != 0:
        raise SystemExit(f"bench {name} in {tree} failed ({r.returncode}): {r.stderr.strip()[-400:]}")
    return json.loads(r.stdout)


def git_head(tree: Path) -> str:
    r = subprocess.run(["git", "-C", str(tree), "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    dirty = subprocess.run(
        ["git", "-C", str(tree), "status", "--porcelain", "--untracked-files=no"], capture_output=True, text=True
    ).stdout.strip()
    return r.stdout.strip() + ("+dirty" if dirty else "")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("bench", help="the `cuas bench` name (world, link, track, train, gcs)")
    p.add_argument("--old", type=Path, required=True, help="the tree to compare with (a git worktree)")
    p.add_argument("--new", type=Path, default=HERE, help="the tree measured (default: this one)")
    p.add_argument("--rounds", type=int, default=4)
    p.add_argument("--timeout", type=float, default=600.0, help="seconds per bench run")
    p.add_argument("--out", type=Path, required=True, help="the JSON of every run")
    args = p.parse_args(argv)
    if args.rounds < 1:
        p.error("--rounds: at least 1")
    runs: list[dict] = []
    for k in range(args.rounds):
        for side, tree in (("old", args.old), ("new", args.new)):
            t0 = time.time()
            fig = run_bench(tree, args.bench, args.timeout)
            runs.append({"round": k, "side": side, "started": t0, "figures": fig})
            print(
                f"round {k + 1}/{args.rounds} {side}: "
                + ", ".join(f"{n} {v:g}" for n, v in fig.items() if isinstance(v, (int, float)) and "per_s" in n),
                flush=True,
            )
    summary = {}
    names = [n for n, v in runs[0]["figures"].items() if isinstance(v, (int, float))]
    for n in names:
        old = [r["figures"][n] for r in runs if r["side"] == "old" and n in r["figures"]]
        new = [r["figures"][n] for r in runs if r["side"] == "new" and n in r["figures"]]
        ratios = [b / a for a, b in zip(old, new) if a]
        summary[n] = {
            "old_median": statistics.median(old),
            "new_median": statistics.median(new),
            "ratio_median": statistics.median(ratios) if ratios else None,
        }
    out = {
        "what": f"paired rounds of `cuas bench {args.bench}`, old then new, {args.rounds} rounds (bench/paired.py)",
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "machine": f"{os.uname().machine}, {os.cpu_count()} CPUs",
        "old": git_head(args.old),
        "new": git_head(args.new),
        "summary": summary,
        "runs": runs,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    for n in names:
        if "per_s" in n or "_ms" in n:
            s = summary[n]
            print(f"{n}: old {s['old_median']:g}, new {s['new_median']:g}, ratio {s['ratio_median']:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
