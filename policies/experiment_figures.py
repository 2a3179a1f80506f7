"""A sweep's figures: every number (curves, finals, paired comparisons, attacks, time) from the job results, and the claims.

Missing results (a sweep running or interrupted) are NaN / None; means and intervals use the runs
that are done. Per run, ``final`` is the success rate of the last checkpoint (``final_episodes``
on ``seen``, ``unseen_episodes`` on each held-out configuration) and ``auc`` the mean over every
checkpoint on ``seen``. Comparisons are paired run by run (``policies.experiment_stats``);
``claims`` gives the paper's claims (a)-(e) with the test, the interval and the verdict.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from policies.experiment_plan import ARMS, TEST_DESCRIPTIONS, Profile, run_name
from policies.experiment_stats import binomial_ci, both, mean_ci, paired_diff, variance_test, verdict
from sim_vehicles.config import to_mapping


def _r(x, nd: int = 4):
    if isinstance(x, np.ndarray):
        x = x.tolist()
    if isinstance(x, (list, tuple)):
        return [_r(v, nd) for v in x]
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return None
    return round(float(x), nd)


def _rate(res: dict | None) -> float:
    return float("nan") if res is None else float(res["success_rate"])


def per_run(profile: Profile, done: dict[str, dict]) -> dict[str, dict[str, np.ndarray]]:
    """arm -> {"curve": (runs, checkpoints) on seen, "final_<config>": (runs,), "auc": (runs,)}."""
    cks = profile.checkpoint_trials()
    out = {}
    for arm in profile.arms:
        curve = np.array(
            [[_rate(done.get(f"eval-{run_name(arm, r)}-t{k:06d}-seen")) for k in cks] for r in range(profile.runs)]
        ).reshape(profile.runs, len(cks))
        entry = {"curve": curve, "final_seen": curve[:, -1]}
        with np.errstate(invalid="ignore"):
            entry["auc"] = np.where(np.isfinite(curve).all(axis=1), curve.mean(axis=1), np.nan)
        for c in profile.test_configs:
            entry[f"final_{c}"] = np.array(
                [_rate(done.get(f"eval-{run_name(arm, r)}-t{cks[-1]:06d}-{c}")) for r in range(profile.runs)]
            )
        if profile.test_configs:
            u = np.stack([entry[f"final_{c}"] for c in profile.test_configs], axis=1)
            entry["final_unseen"] = np.where(np.isfinite(u).all(axis=1), u.mean(axis=1), np.nan)
        out[arm] = entry
    return out


def build_figures(
    profile: Profile,
    out: Path,
    jobs: list[dict],
    done: dict[str, dict],
    failed: dict[str, str],
    *,
    wall_s: float,
    executor: str,
    slots: int,
    skipped: int,
) -> dict:
    """Every number of the sweep from the job results (missing results are NaN / None)."""
    cks = profile.checkpoint_trials()
    runs = per_run(profile, done)
    groups = ["seen", *profile.test_configs, *(["unseen"] if profile.test_configs else [])]
    curves: dict[str, Any] = {}
    finals: dict[str, Any] = {}
    training: dict[str, Any] = {}
    for arm in profile.arms:
        e = runs[arm]
        curves[arm] = {
            "trials": cks,
            "mean": _r([mean_ci(e["curve"][:, i])["mean"] for i in range(len(cks))]),
            "lo": _r([mean_ci(e["curve"][:, i])["lo"] for i in range(len(cks))]),
            "hi": _r([mean_ci(e["curve"][:, i])["hi"] for i in range(len(cks))]),
            "runs": _r(e["curve"]),
        }
        finals[arm] = {g: {**mean_ci(e[f"final_{g}"]), "runs": _r(e[f"final_{g}"])} for g in groups}
        finals[arm]["auc"] = {**mean_ci(e["auc"]), "runs": _r(e["auc"])}
        tr = [done.get(f"train-{run_name(arm, r)}") for r in range(profile.runs)]
        tr_ok = [t for t in tr if t is not None]
        training[arm] = {
            "label": ARMS[arm].label,
            "runs_done": len(tr_ok),
            "train_wall_s": _r([t["train_wall_s"] for t in tr_ok], 1),
            "success_rate_all": _r([t["success_rate_all"] for t in tr_ok]),
            "train_success_curve": _r(_rolling_mean([t["train_success"] for t in tr_ok], profile.checkpoint_every)),
        }
    experts = {
        "heuristic": {c: _slim(done.get(f"eval-heuristic-{c}")) for c in ("seen", *profile.test_configs)},
    }
    if profile.uses_trained_expert():
        experts["pseudo-human"] = {
            c: _slim(done.get(f"eval-pseudo-human-{c}")) for c in ("seen", *profile.test_configs)
        }
    for who in experts.values():
        for res in who.values():
            if res is not None:
                k = int(round(res["success_rate"] * res["episodes"]))
                res["interval"] = binomial_ci(k, res["episodes"])
    attacks = {key: _slim(done.get(key)) for key in profile.attacks}
    for res in attacks.values():
        if res is not None:
            res["success_interval"] = binomial_ci(round(res["success_rate"] * res["episodes"]), res["episodes"])
            res["not_defeated_interval"] = binomial_ci(res["episodes"] - res["defeats"], res["episodes"])
    kinds = ("train", "eval", "episodes")
    core_s = {
        k: round(sum(done[j["key"]]["elapsed_s"] for j in jobs if j["kind"] == k and j["key"] in done), 1)
        for k in kinds
    }
    cpu_s = {
        k: round(sum(done[j["key"]].get("cpu_s", 0.0) for j in jobs if j["kind"] == k and j["key"] in done), 1)
        for k in kinds
    }
    figures = {
        "profile": to_mapping(profile),
        "scale": profile.describe(),
        "arms": {a: ARMS[a].label for a in profile.arms},
        "test_configs": {c: TEST_DESCRIPTIONS[c] for c in ("seen", *profile.test_configs)},
        "intervals": "95 %: bootstrap percentile intervals over runs (10,000 resamples, seed 0) for means and "
        "paired differences; exact Clopper-Pearson intervals for success rates of single agents",
        "curves": curves,
        "final": finals,
        "comparisons": comparisons(profile, runs),
        "training": training,
        "experts": experts,
        "attacks": attacks,
        "time": {
            "wall_s_this_session": round(wall_s, 1),
            "core_s": core_s,
            "core_s_total": round(sum(core_s.values()), 1),
            "cpu_s": cpu_s,
            "cpu_s_total": round(sum(cpu_s.values()), 1),
            "core_s_note": "core_s: wall time inside the workers (inflated when the machine is shared); cpu_s: CPU time",
            "core_s_planned_estimate": round(sum(j["cost"] for j in jobs), 1),
            "executor": executor,
            "slots": slots,
            "jobs": len(jobs),
            "jobs_skipped_as_done": skipped,
            "jobs_done": sum(1 for j in jobs if j["key"] in done),
        },
        "failed": failed,
        "complete": not failed and all(j["key"] in done for j in jobs),
        "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    figures["claims"] = claims(profile, figures, runs)
    return figures


# which arm against which, on what (the ablations beside the claims)
COMPARISONS = (
    ("advice-10", "ai"),
    ("advice-20", "ai"),
    ("advice-20", "advice-10"),
    ("imitation", "advice-10"),
    ("imitation", "advice-20"),
    ("action-20", "advice-20"),
    ("reward-20", "ai"),
    ("action-20", "ai"),
    ("trained-20", "advice-20"),
    ("trained-20", "ai"),
    ("paper-reward-20", "advice-20"),
    ("paper-reward-20", "ai"),
)


def comparisons(profile: Profile, runs: dict) -> dict:
    """Paired differences ``x - y`` of the final success (every group) and of the AUC on seen."""
    out = {}
    keys = ["seen", *profile.test_configs, *(["unseen"] if profile.test_configs else []), "auc"]
    for x, y in COMPARISONS:
        if x not in runs or y not in runs:
            continue
        row = {}
        for g in keys:
            k = "auc" if g == "auc" else f"final_{g}"
            row[g] = paired_diff(runs[x][k], runs[y][k])
        out[f"{x} - {y}"] = row
    return out


def _slim(res: dict | None) -> dict | None:
    """A job result without its host and pid; attacks also get the share of trials not lost."""
    if res is None:
        return None
    out = {k: v for k, v in res.items() if k not in ("host", "pid")}
    if "outcomes" in out and out["outcomes"]:
        out["not_defeated_rate"] = round(1.0 - out["defeats"] / len(out["outcomes"]), 4)
    return out


def _rolling_mean(series: list[list[bool]], width: int) -> list[float]:
    if not series:
        return []
    n = min(len(s) for s in series)
    x = np.array([s[:n] for s in series], dtype=float).mean(axis=0)
    return [float(x[max(0, i - width + 1) : i + 1].mean()) for i in range(n)]


def claims(profile: Profile, f: dict, runs: dict) -> dict:
    """The paper's claims (a)-(e), each with its test, its interval and its verdict."""
    comp = f["comparisons"]
    out: dict[str, Any] = {}
    if "advice-10 - ai" in comp:
        fin, auc = comp["advice-10 - ai"]["seen"], comp["advice-10 - ai"]["auc"]
        out["a"] = {
            "claim": "10 % advice trains faster and reaches a higher success rate than AI alone",
            "test": "paired differences (10 % - AI alone) over runs of the final success on seen and of the mean "
            "success over every checkpoint (AUC, 'faster'); both intervals above 0",
            "final_diff": fin,
            "auc_diff": auc,
            "verdict": both(verdict(fin["lo"], fin["hi"]), verdict(auc["lo"], auc["hi"])),
        }
    if "advice-20 - advice-10" in comp:
        fin = comp["advice-20 - advice-10"]["seen"]
        var = variance_test(runs["advice-20"]["final_seen"], runs["advice-10"]["final_seen"])
        var_v = (
            "not measured"
            if var["p"] is None and var["ratio"] is None
            else "holds"
            if (var["p"] is not None and var["p"] < 0.05 and (var["ratio"] or 0) < 1)
            else "does not hold"
            if (var["p"] is not None and var["p"] < 0.05)
            else "inconclusive"
        )
        out["b"] = {
            "claim": "20 % advice does better than 10 %, with a lower variance across runs",
            "test": "paired difference (20 % - 10 %) of the final success on seen, interval above 0; "
            "Brown-Forsythe test of the spread across runs, p < 0.05 with the 20 % arm's std the lower",
            "final_diff": fin,
            "variance": var,
            "verdict_mean": verdict(fin["lo"], fin["hi"]),
            "verdict_variance": var_v,
            "verdict": both(verdict(fin["lo"], fin["hi"]), var_v),
        }
    if "imitation" in runs and profile.test_configs and ("advice-10" in runs or "advice-20" in runs):
        partners = [a for a in ("advice-10", "advice-20") if a in runs]
        mid = np.nanmean(np.stack([runs[a]["final_unseen"] for a in partners]), axis=0)
        d = paired_diff(runs["imitation"]["final_unseen"], mid)
        per = {c: paired_diff(runs["imitation"][f"final_{c}"], np.nanmean(np.stack([runs[a][f"final_{c}"] for a in partners]), axis=0)) for c in profile.test_configs}  # fmt: skip
        out["c"] = {
            "claim": "full imitation does poorly on test configurations it did not train on (vs 10-20 % advice)",
            "test": f"paired difference (full imitation - mean of {', '.join(partners)}) of the final success on the "
            "held-out configurations (their mean), interval below 0",
            "unseen_diff": d,
            "per_config": per,
            "seen_diff": paired_diff(
                runs["imitation"]["final_seen"],
                np.nanmean(np.stack([runs[a]["final_seen"] for a in partners]), axis=0),
            ),
            "verdict": verdict(d["lo"], d["hi"], above=False),
        }
    ov = f["attacks"].get("overloaded-threat")
    out["d"] = {
        "claim": f"a drone layer trained with {ARMS[profile.transfer_arm].label} defeats the overloaded attack (50 vs 100)",
        "test": "exact 95 % interval of the success rate (threat tactic; every enemy neutralized), above 0.5",
        "success": ov and ov["success_interval"],
        "success_closest": (f["attacks"].get("overloaded-closest") or {}).get("success_interval"),
        "success_heuristic_expert": (f["attacks"].get("overloaded-heuristic") or {}).get("success_interval"),
        "verdict": verdict(ov["success_interval"]["lo"], ov["success_interval"]["hi"], 0.5) if ov else "not measured",
    }
    ai, hitl = f["attacks"].get("decoy-ai"), f["attacks"].get("decoy-hitl")
    if ai and hitl:
        v = both(
            verdict(ai["success_interval"]["lo"], ai["success_interval"]["hi"], 0.5, above=False),
            verdict(hitl["success_interval"]["lo"], hitl["success_interval"]["hi"], 0.5),
        )
    else:
        v = "not measured"
    out["e"] = {
        "claim": "in the decoy attack the trained AI alone is deceived; a human operator working with it defeats it",
        "test": "exact 95 % intervals: AI alone (closest enemy) below 0.5, operator script + AI above 0.5",
        "success_ai": ai and ai["success_interval"],
        "success_hitl": hitl and hitl["success_interval"],
        "success_ai_threat": (f["attacks"].get("decoy-ai-threat") or {}).get("success_interval"),
        "success_operator_with_heuristic": (f["attacks"].get("decoy-hitl-heuristic") or {}).get("success_interval"),
        "success_ai_learned_tactics": (f["attacks"].get("decoy-ai-learned") or {}).get("success_interval"),
        "success_learned_tactics_with_heuristic": (f["attacks"].get("decoy-learned-heuristic") or {}).get(
            "success_interval"
        ),
        "not_defeated_ai": ai and ai["not_defeated_interval"],
        "not_defeated_hitl": hitl and hitl["not_defeated_interval"],
        "operator": "policies/scripts/decoy-operator.cuas applied in-process to the policies' Supervisor",
        "verdict": v,
    }
    return out
