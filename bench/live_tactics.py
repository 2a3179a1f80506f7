"""The live HITL training of the tactics layer, once, as a user would run it in two terminals.

    python bench/live_tactics.py docs/results/live_tactics.json [--trials 20] [--episodes 50]

1. Before: the AI alone on the ``decoy`` attack (held-out seeds, analytical drone layer) with
   ``closest`` and with the untrained pair scorer (the run's ``checkpoints/trial_000000.pt``).
2. Live: ``cuas swarm --scenario decoy`` in one process and ``cuas gcs --learn DIR --layer tactics
   --script policies/scripts/decoy-operator.cuas --episodes TRIALS`` in another, over MAVLink/UDP on
   loopback: the operator script's ``assign`` orders are the layer's advice.
3. After: the AI alone with ``--tactic learned --tactic-policy DIR/tactics.pt`` on the same seeds.

Writes one JSON (settings, the three evaluations with exact binomial intervals, the training's
rows, the machine's calibration and the commit) and prints a markdown table.
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench import provenance  # noqa: E402  (the code, machine and command every results JSON records)
from policies.experiment_outputs import rate as cell  # noqa: E402  (a binomial interval, as docs/RESULTS.md prints it)

EVAL_SEED = 43  # evaluate's seeds: EVAL_SEED * 100000 + i (the live trials use seeds 0 .. TRIALS-1)
SCRIPT = "policies/scripts/decoy-operator.cuas"


def evaluate(name: str, tactic: str, episodes: int) -> dict:
    from policies.experiment_stats import binomial_ci
    from policies.jobs import _episodes

    r = _episodes(
        {"scenario": "decoy", "policy": "heuristic", "tactic": tactic, "episodes": episodes, "seed": EVAL_SEED}
    )
    k = sum(o == "success" for o in r["outcomes"])
    return {"name": name, "tactic": tactic, "success": binomial_ci(k, episodes),
            "not_defeated": binomial_ci(episodes - r["defeats"], episodes),
            "defeats": r["defeats"], "timeouts": r["timeouts"]}  # fmt: skip


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def live(run_dir: Path, trials: int) -> dict:
    """The two terminals: a swarm, and a station learning the tactics layer from the script's orders."""
    cuas = [sys.executable, "-m", "gcs"]
    gcs_at = f"127.0.0.1:{free_port()}"
    t0 = time.perf_counter()
    swarm = subprocess.Popen([*cuas, "swarm", "--scenario", "decoy", "--gcs", gcs_at], cwd=ROOT,
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        station = subprocess.run(
            [*cuas, "gcs", "--listen", gcs_at, "--scenario", "decoy", "--seed", "0", "--learn", str(run_dir),
             "--layer", "tactics", "--script", SCRIPT, "--episodes", str(trials), "--no-record", "--quiet"],
            cwd=ROOT, capture_output=True, text=True, timeout=3600, check=False,
        )  # fmt: skip
    finally:
        swarm.terminate()
        swarm.wait(timeout=30)
    if station.returncode != 0:
        raise SystemExit(f"cuas gcs failed ({station.returncode}): {station.stderr.strip()[-2000:]}")
    rows = [json.loads(s) for s in (run_dir / "metrics.jsonl").read_text().splitlines() if s.strip()]
    return {
        "command_swarm": f"cuas swarm --scenario decoy --gcs {gcs_at}",
        "command_gcs": f"cuas gcs --listen {gcs_at} --scenario decoy --seed 0 --learn DIR --layer tactics "
        f"--script {SCRIPT} --episodes {trials} --no-record",
        "wall_s": round(time.perf_counter() - t0, 1),
        "trials": rows,
        "outcomes": [r["outcome"] for r in rows],
    }


def table(res: dict) -> str:
    lines = ["| `decoy`, AI alone | success [95 %] | not defeated [95 %] |", "|---|---|---|"]
    for e in res["evaluations"]:
        lines.append(f"| {e['name']} | {cell(e['success'])} | {cell(e['not_defeated'])} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", help="the JSON to write (or, with --table, to read)")
    ap.add_argument("--trials", type=int, default=20, help="live trials advised by the operator script")
    ap.add_argument("--episodes", type=int, default=50, help="held-out trials per evaluation")
    ap.add_argument("--table", action="store_true", help="print the markdown table of an existing JSON")
    a = ap.parse_args(argv)
    if a.table:
        print(table(json.loads(Path(a.out).read_text())))
        return 0
    code = provenance.start(("bench",))
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="live-tactics-") as tmp:
        run_dir = Path(tmp) / "tac"
        trained = live(run_dir, a.trials)
        evals = [
            evaluate("`closest`", "closest", a.episodes),
            evaluate(
                "learned, untrained (trial 0)", f"learned:{run_dir / 'checkpoints' / 'trial_000000.pt'}", a.episodes
            ),
            evaluate(f"learned, after {a.trials} live trials", f"learned:{run_dir / 'tactics.pt'}", a.episodes),
        ]
    res = {
        "what": "the tactics layer trained live over MAVLink by a scripted operator's assign orders, then alone on decoy",
        "trials": a.trials,
        "episodes": a.episodes,
        "eval_seed": EVAL_SEED,
        "live": trained,
        "evaluations": evals,
        "wall_s": round(time.perf_counter() - t0, 1),
        **provenance.finish(code, "live_tactics.py", argv, ("bench",)),
    }
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(res, indent=1) + "\n")
    print(table(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
