"""Outcomes that a change meant to keep behaviour must not move: short bench trainings and the demo.

    python bench/fingerprint.py OUT.json

Runs ``cuas train`` for 3 trials of the 5v3 bench scenario (``cuas bench train``'s) with each
tactic over each link, and ``cuas demo --json``, through the ``cuas`` command of the current
environment, and writes one JSON: per training the per-trial rows of ``metrics.jsonl`` (wall
times dropped), a SHA-256 of ``updates.jsonl`` (the losses of the first 100 updates) and of the
final actor's parameters; per demo trial its outcome, ticks, kills and losses. Two trees give
the same JSON when their trainings and demo are the same bit for bit. Takes about 2 minutes.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
import tempfile
from pathlib import Path

BENCH_YAML = """
description: 5 allies vs 3 enemies, otherwise the default scenario (bench train)
allies: {count: [5, 5], spawn_radius_m: [0.0, 300.0]}
enemies: {count: [3, 3], spawn_distance_m: [1500.0, 2500.0], speed_m_s: [3.0, 6.0],
          payload_probs: [0.1, 0.2, 0.3, 0.4], gcs_controlled_prob: 0.5, plan: direct}
"""
CUAS = str(Path(sys.executable).with_name("cuas"))


def _actor_digest(policy: Path) -> str:
    import torch

    state = torch.load(policy, map_location="cpu", weights_only=False)["actor"]
    h = hashlib.sha256()
    for name in sorted(state):
        h.update(name.encode())
        h.update(state[name].detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def training(tmp: Path, link: str, tactic: str) -> dict:
    out = tmp / f"train-{link}-{tactic}"
    subprocess.run(
        [
            CUAS,
            "train",
            "--scenario",
            str(tmp / "5v3.yaml"),
            "--link",
            link,
            "--tactic",
            tactic,
            "--trials",
            "3",
            "--seed",
            "0",
            "--learning-starts",
            "0",
            "--out",
            str(out),
        ],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    for r in rows:
        r.pop("wall_s", None)
    return {
        "trials": rows,
        "updates_sha256": hashlib.sha256((out / "updates.jsonl").read_bytes()).hexdigest(),
        "actor_sha256": _actor_digest(out / "policy.pt"),
    }


def demo(tmp: Path) -> dict:
    res = subprocess.run(
        [CUAS, "demo", "--json", "--out", str(tmp / "demo")], check=True, capture_output=True, text=True
    )
    got = json.loads(res.stdout)
    keep = ("outcome", "ticks", "neutralized", "allies_lost", "interventions")
    return {way: {k: got[way][k] for k in keep if k in got[way]} for way in got}


def main() -> int:
    with tempfile.TemporaryDirectory(prefix="fp", dir="/tmp") as d:  # short: the path travels in a clock message
        tmp = Path(d)
        (tmp / "5v3.yaml").write_text(BENCH_YAML)
        result = {
            f"train_{link}_{tactic}": training(tmp, link, tactic)
            for link in ("inproc", "mavlink")
            for tactic in ("closest", "threat")
        }
        result["demo"] = demo(tmp)
    text = json.dumps(result, indent=1, sort_keys=True)
    if len(sys.argv) > 1:
        Path(sys.argv[1]).write_text(text + "\n")
    else:
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
