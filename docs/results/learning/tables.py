"""Markdown tables of docs/learning.md from the outputs of reproduce.sh (run from the repository root).

Copies each training run's metrics.csv next to this file (train-aA-sS.csv) so that the tables can
be rebuilt without the runs, then prints the tables."""

from __future__ import annotations

import csv
import json
import shutil
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
RUNS = Path("runs/learning")
WINDOWS = ((1, 10), (11, 50), (51, 100), (101, 200), (201, 300))
GRID = [(a, s) for a in ("0.2", "0") for s in (0, 1, 2)]  # (advice as in the file names, seed)


def load(name: str) -> dict | None:
    p = HERE / f"{name}.json"
    return json.loads(p.read_text()) if p.exists() and p.stat().st_size else None


def trials(advice: str, seed: int) -> list[dict]:
    dst = HERE / f"train-a{advice}-s{seed}.csv"
    src = RUNS / f"a{advice}-s{seed}" / "metrics.csv"
    if src.exists():
        shutil.copyfile(src, dst)
    return list(csv.DictReader(dst.open())) if dst.exists() else []


def pct(x: float) -> str:
    return f"{100 * x:.0f} %"


def advice(a: str) -> str:
    return pct(float(a))


def main() -> None:
    out = sys.stdout
    out.write(
        "| advice | seed | eval success (50 held-out episodes, `threat`) | defeats / time-outs | "
        "training wall time | ticks | updates |\n|---|---|---|---|---|---|---|\n"
    )
    for a, s in GRID:
        ev, tr = load(f"eval-a{a}-s{s}"), load(f"train-a{a}-s{s}")
        if ev is None or tr is None:
            out.write(f"| {advice(a)} | {s} | (not run) | | | | |\n")
            continue
        out.write(
            f"| {advice(a)} | {s} | **{pct(ev['success_rate'])}** | {ev['defeats']} / {ev['timeouts']} | "
            f"{tr['wall_s'] / 60:.1f} min | {tr['ticks']:,} | {tr['updates']:,} |\n"
        )
    out.write(
        "\n| advice | seed | "
        + " | ".join(f"trials {a}-{b}" for a, b in WINDOWS)
        + " | first trial with 20-trial success ≥ 80 % |\n|---|---|"
        + "---|" * (len(WINDOWS) + 1)
        + "\n"
    )
    for a, s in GRID:
        rows = trials(a, s)
        if not rows:
            continue
        ok = [r["outcome"] == "success" for r in rows]
        cells = [pct(sum(ok[i - 1 : j]) / len(ok[i - 1 : j])) if len(ok) >= j else "" for i, j in WINDOWS]
        first = next(
            (int(r["trial"]) for r in rows if int(r["trial"]) >= 20 and float(r["success_rate_20"]) >= 0.8), None
        )
        out.write(f"| {advice(a)} | {s} | " + " | ".join(cells) + f" | {first if first else 'never'} |\n")
    out.write(
        "\n| advice | seed | greedy actor after 10 trials | after 30 | after 100 | after 300 |\n|---|---|---|---|---|---|\n"
    )
    for a, s in GRID:
        evs = [load(f"eval-a{a}-s{s}-t{k:06d}") for k in (10, 30, 100)] + [load(f"eval-a{a}-s{s}")]
        if any(evs):
            out.write(f"| {advice(a)} | {s} | " + " | ".join(pct(e["success_rate"]) if e else "" for e in evs) + " |\n")
    out.write("\n")
    for name, label in (
        ("eval-heuristic-default", "`heuristic` + `threat` on `default`"),
        ("eval-pretrained-default", "`pretrained` + `threat` on `default`"),
        ("eval-pretrained-overloaded", "`pretrained` + `threat` on `overloaded` (50 v 100)"),
    ):
        ev = load(name)
        if ev:
            out.write(
                f"- {label}: **{pct(ev['success_rate'])}** over {ev['episodes']} episodes "
                f"({ev['defeats']} defeats, {ev['timeouts']} time-outs, mean {ev['mean_steps']:.0f} ticks)\n"
            )
    q0, q1 = load("eval-away-qf0"), load("eval-away-qf1")
    if q0 and q1:
        out.write(
            f"- bad advice (`away`, advice 0.5, β 0.2, 40 trials, truth): without the Q-filter "
            f"**{pct(q0['success_rate'])}**, with it **{pct(q1['success_rate'])}** (20 episodes each)\n"
        )


if __name__ == "__main__":
    main()
