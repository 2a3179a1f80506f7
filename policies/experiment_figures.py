"""A sweep's figures: every number (curves, finals, training, attacks, time) from the job results, and the claims.

Missing results (a sweep running or interrupted) are NaN / None; the means and standard
deviations across runs ignore them. ``claims`` gives the paper's claims (a)-(e) with their verdicts.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from policies.experiment_plan import TEST_DESCRIPTIONS, Profile, adv_tag, run_name
from sim_vehicles.config import to_mapping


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
            fin[g] = {
                "mean": _r(_mean(last)),
                "std": _r(_std(last)),
                "runs": int(np.isfinite(last).sum()),
                "auc": _r(_mean(m.mean(axis=1))),
                "trials_to_80": _first_at(cks, _mean(m), 0.8),
            }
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
    core_s = {
        k: round(sum(done[j["key"]]["elapsed_s"] for j in jobs if j["kind"] == k and j["key"] in done), 1)
        for k in ("train", "eval", "episodes")
    }
    cpu_s = {
        k: round(sum(done[j["key"]].get("cpu_s", 0.0) for j in jobs if j["kind"] == k and j["key"] in done), 1)
        for k in ("train", "eval", "episodes")
    }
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
    return [float(x[max(0, i - width + 1) : i + 1].mean()) for i in range(n)]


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
        out["a"] = {
            "claim": "10 % advice trains faster and reaches a higher success rate than AI alone (0 %)",
            "criterion": "final(0.1) > final(0) and mean over all checkpoints(0.1) > that of 0 (pooled test configurations)",
            "final_0": f0,
            "final_0.1": f1,
            "auc_0": u0,
            "auc_0.1": u1,
            "trials_to_80_0": t0,
            "trials_to_80_0.1": t1,
            "holds": bool(f1 > f0 and u1 > u0) if ok(f0, f1, u0, u1) else None,
        }
    if 0.1 in profile.advice and 0.2 in profile.advice:
        f1, f2, s1, s2 = g(0.1, "pooled"), g(0.2, "pooled"), g(0.1, "pooled", "std"), g(0.2, "pooled", "std")
        out["b"] = {
            "claim": "20 % advice does better than 10 % and with lower variance across runs",
            "criterion": "final(0.2) > final(0.1) and std across runs of final(0.2) < that of 0.1",
            "final_0.1": f1,
            "final_0.2": f2,
            "std_0.1": s1,
            "std_0.2": s2,
            "holds": bool(f2 > f1 and s2 < s1) if ok(f1, f2, s1, s2) else None,
        }
    if 1.0 in profile.advice and "unseen" in next(iter(fin.values()), {}):
        others = {adv_tag(a): g(a, "unseen") for a in profile.advice if a != 1.0}
        full, seen_full = g(1.0, "unseen"), g(1.0, "seen") if "seen" in profile.test_configs else None
        vals = [v for v in others.values() if v is not None]
        out["c"] = {
            "claim": "100 % advice (full imitation) does poorly on test configurations it did not train on",
            "criterion": "final(1.0) on the unseen configurations is below every other advice level's",
            "final_unseen_1": full,
            "final_seen_1": seen_full,
            "final_unseen_others": others,
            "holds": bool(full < min(vals)) if (full is not None and vals) else None,
        }
    ov = f["attacks"].get("overloaded-threat")
    ovc = f["attacks"].get("overloaded-closest")
    out["d"] = {
        "claim": f"a drone layer trained with {adv_tag(profile.transfer_advice * 100)} % advice defeats the overloaded attack (50 vs 100)",
        "criterion": "success rate >= 0.9 on overloaded (threat tactic)",
        "success_threat": ov and ov["success_rate"],
        "episodes": ov and ov["episodes"],
        "success_closest": ovc and ovc["success_rate"],
        "success_heuristic_expert": (f["attacks"].get("overloaded-heuristic") or {}).get("success_rate"),
        "holds": bool(ov["success_rate"] >= 0.9) if ov else None,
    }
    ai, hitl, ait = (f["attacks"].get(k) for k in ("decoy-ai", "decoy-hitl", "decoy-ai-threat"))
    out["e"] = {
        "claim": "in the decoy attack the trained AI alone is deceived; a human operator working with it defeats it",
        "criterion": "AI alone (closest enemy) succeeds in under half the trials, operator + AI in at least half",
        "success_ai": ai and ai["success_rate"],
        "success_ai_threat": ait and ait["success_rate"],
        "success_hitl": hitl and hitl["success_rate"],
        "episodes": hitl and hitl["episodes"],
        "not_defeated_ai": ai and ai.get("not_defeated_rate"),
        "not_defeated_hitl": hitl and hitl.get("not_defeated_rate"),
        "success_operator_with_heuristic": (f["attacks"].get("decoy-hitl-heuristic") or {}).get("success_rate"),
        "operator": "policies/scripts/decoy-operator.cuas applied in-process to the policies' Supervisor (policies/script_operator.py)",
        "holds": bool(ai["success_rate"] < 0.5 and hitl["success_rate"] >= 0.5) if (ai and hitl) else None,
        "holds_area_protected": bool(ai["not_defeated_rate"] < 0.5 and hitl["not_defeated_rate"] >= 0.5)
        if (ai and hitl and "not_defeated_rate" in ai and "not_defeated_rate" in hitl)
        else None,
    }
    return out
