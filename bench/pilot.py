"""The calibration of the study's training distribution (docs/RESULTS.md, "Pilot and calibration").

    python bench/pilot.py OUT.json [--episodes 100] [--trials 1000] [--check-every 250] [--final 200]

1. **Levers.** The analytical expert (``heuristic``) with the paper's closest-enemy tactic on the
   paper's training distribution (``default``) and on variants that move one lever at a time
   (enemy speed, detection probability, the ground radar's slew rate) and then all of them:
   ``episodes`` trials each on held-out seeds. The study wants a distribution on which that
   expert wins about 60-80 %: the drone layer's ceiling, with room above and below it.
2. **AI alone has headroom.** On the chosen distribution (the shipped ``contested`` scenario),
   one training run of ``trials`` trials without advice and one with 20 % advice (the study's
   settings: closest-enemy tactic, tracks, the target's velocity in the observation), each
   checkpoint every ``check_every`` trials flown alone on ``episodes`` held-out trials and the
   last one on ``final``.
3. **Which shaping.** The same two runs, ``potential_trials`` long (checkpoints on the same grid), with
   the exact potential-based reward (``--reward potential``: gamma Phi' - Phi) instead of the
   default progress reward (Phi' - Phi).

Writes one JSON with every figure, the commands' settings, the machine's calibration and the commit.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench import provenance  # noqa: E402  (the code, machine and command every results JSON records)

LEVERS = {
    "default (the paper's training distribution)": {},
    "enemies at 5-8 m/s": {"enemies": {"speed_m_s": (5.0, 8.0)}},
    "detection probability 0.8": {"params": {"pr_gr": 0.8, "pr_dr": 0.8, "pr_eo": 0.8, "pr_rf": 0.8}},
    "ground radar slew 0.05 rad/s": {"params": {"v_gr_max_rad_s": 0.05}},
    "enemies at 6-9 m/s": {"enemies": {"speed_m_s": (6.0, 9.0)}},
    "contested (5-8 m/s, Pd 0.8, slew 0.05)": "contested",
}
EVAL_SEED = 31  # disjoint from the study's (11-17) and from every training seed


def _scenario(mods):
    from sim_vehicles.scenario import load_scenario

    if isinstance(mods, str):
        return load_scenario(mods)
    sc = load_scenario("default")
    return dataclasses.replace(
        sc,
        allies=dataclasses.replace(sc.allies, **mods.get("allies", {})),
        enemies=dataclasses.replace(sc.enemies, **mods.get("enemies", {})),
        params=dataclasses.replace(sc.params, **mods.get("params", {})),
    )


def lever(name: str, episodes: int) -> dict:
    from policies.evaluate import evaluate
    from policies.experiment_stats import binomial_ci

    res = evaluate(
        scenario=_scenario(LEVERS[name]), tactic="closest", policy="heuristic", episodes=episodes, seed=EVAL_SEED
    )
    k = round(res["success_rate"] * episodes)
    return {"lever": name, "success": binomial_ci(k, episodes), "defeats": res["defeats"], "timeouts": res["timeouts"]}


def train_and_check(advice: float, reward: str, trials: int, every: int, episodes: int, final: int, root: str) -> dict:
    import torch

    from policies.evaluate import evaluate
    from policies.experiment_stats import binomial_ci
    from policies.train_config import config_from
    from policies.training import train

    torch.set_num_threads(1)
    cfg = {
        "scenario": "contested",
        "trials": trials,
        "advice": advice,
        "reward": reward,
        "seed": 0,
        "link": "inproc",
        "observation": "tracks",
        "tactic": "closest",
        "obs_velocity": True,
        "checkpoint_every": every,
    }
    run_dir = Path(root) / f"advice-{advice:g}-{reward}"
    t0 = time.perf_counter()
    res = train(config_from(cfg, "pilot"), run_dir)
    train_s = time.perf_counter() - t0
    rows = [json.loads(s) for s in (run_dir / "metrics.jsonl").read_text().splitlines() if s.strip()]
    points = []
    ks = list(range(every, trials + 1, every))
    for k in ks:
        n = final if k == ks[-1] else episodes
        ev = evaluate(
            scenario="contested",
            tactic="closest",
            policy=str(run_dir / "checkpoints" / f"trial_{k:06d}.pt"),
            episodes=n,
            seed=EVAL_SEED,
        )
        points.append({"trial": k, "success": binomial_ci(round(ev["success_rate"] * n), n)})
    return {
        "advice": advice,
        "reward": reward,
        "config": cfg,
        "train_s": round(train_s, 1),
        "ticks": res["ticks"],
        "training_success_last_100": round(
            sum(r["outcome"] == "success" for r in rows[-100:]) / min(100, len(rows)), 3
        ),
        "checkpoints": points,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", help="JSON file to write")
    ap.add_argument("--episodes", type=int, default=100, help="held-out trials per lever and per checkpoint")
    ap.add_argument("--trials", type=int, default=1000, help="training trials of the two runs")
    ap.add_argument("--check-every", type=int, default=250, help="a checkpoint flown alone every this many trials")
    ap.add_argument(
        "--potential-trials",
        type=int,
        default=250,
        help="training trials of the two potential-reward runs (checkpoints on the shaped runs' grid)",
    )
    ap.add_argument("--final", type=int, default=200, help="held-out trials of the last checkpoint")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    code = provenance.start()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="pilot-") as root, ProcessPoolExecutor(a.workers) as pool:
        runs = [
            pool.submit(train_and_check, adv, rew, n, every, a.episodes, a.final, root)
            for rew, n, every in (
                ("shaped", a.trials, a.check_every),
                ("potential", a.potential_trials, min(a.check_every, a.potential_trials)),
            )
            for adv in (0.0, 0.2)
        ]
        levers = [pool.submit(lever, name, a.episodes) for name in LEVERS]
        levers = [f.result() for f in levers]
        runs = [f.result() for f in runs]
    out = {
        "what": "calibration of the study's training distribution: the analytical expert per lever, then AI alone "
        "and 20 % advice on the chosen distribution (contested), with the shaped and the potential-based reward",
        "tactic": "closest",
        "eval_seed": EVAL_SEED,
        "episodes": a.episodes,
        "levers": levers,
        "runs": runs,
        "wall_s": round(time.perf_counter() - t0, 1),
        **provenance.finish(code, "pilot.py", argv),
    }
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=1) + "\n")
    for lv in levers:
        s = lv["success"]
        print(f"{lv['lever']:45s} {s['k']}/{s['n']} [{s['lo']:.2f}, {s['hi']:.2f}]")
    for r in runs:
        pts = ", ".join(f"{p['trial']}: {p['success']['rate']:.2f}" for p in r["checkpoints"])
        print(f"advice {r['advice']:g}, reward {r['reward']}: {pts} (training {r['train_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
