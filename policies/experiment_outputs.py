"""A sweep's outputs: ``results.json`` (every number), the plots, ``summary.md`` (tables, the claims' verdicts)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from policies.experiment_plan import Profile, adv_tag
from policies.experiment_plots import plot_curves, plot_panels, plot_training
from policies.experiment_progress import fmt_s
from policies.experiment_store import write_json_atomic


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
        made.append(
            plot_curves(
                f,
                ["0", "0.1"],
                "pooled",
                plots / "fig3_advice_10.png",
                f"Fig. 3: HITL with 10 % advice vs AI alone ({profile.name}: {profile.runs} runs, mean +-1 std)",
                h,
            )
        )
    if "0" in tags and "0.2" in tags:
        made.append(
            plot_curves(
                f,
                ["0", "0.2"],
                "pooled",
                plots / "fig4_advice_20.png",
                f"Fig. 4: HITL with 20 % advice vs AI alone ({profile.name}: {profile.runs} runs, mean +-1 std)",
                h,
            )
        )
    made.append(
        plot_curves(
            f,
            tags,
            "pooled",
            plots / "advice_levels.png",
            f"every advice level, pooled test configurations ({profile.name})",
            h,
        )
    )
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
        lines += [
            f"**Partial results**: {f['time']['jobs_done']} of {f['time']['jobs']} jobs done; the verdicts below "
            "use only what is done.",
            "",
        ]
    lines += ["Test configurations (held out: evaluation seeds never used in training):", ""]
    lines += [f"- `{c}`: {d}" for c, d in f["test_configs"].items()]
    k = f["final_window_checkpoints"]
    lines += [
        "",
        f"## Success rate of the drone layer (tactic `{profile.tactic}`)",
        "",
        f"Final = mean over the last {k} checkpoints of each run, then mean ± std across the {profile.runs} runs; "
        "AUC = mean over every checkpoint; trials to 80 % = first checkpoint where the mean across runs (pooled) "
        "reaches 80 %.",
        "",
    ]
    lines.append(
        "| advice | "
        + " | ".join(f"final `{g}`" for g in groups)
        + " | AUC pooled | trials to 80 % | training time per run |"
    )
    lines.append("|---" * (len(groups) + 4) + "|")
    for tag, fin in f["final"].items():
        tw = f["training"][tag]["train_wall_s"]
        lines.append(
            f"| {float(tag) * 100:g} % | "
            + " | ".join(_pm(fin.get(g)) for g in groups)
            + f" | {_pct(fin['pooled']['auc'])} | {fin['pooled']['trials_to_80'] or 'not reached'} | "
            + (f"{np.mean(tw):.0f} s" if tw else "—")
            + " |"
        )
    hs = " | ".join(_pct((f["heuristic"].get(c) or {}).get("success_rate")) for c in tests)
    lines += ["", f"Heuristic expert alone (the pseudo-human), per test configuration ({', '.join(tests)}): {hs}.", ""]
    lines += [
        "## Attacks",
        "",
        "Success: every enemy neutralized before the time-out; not defeated: no enemy reached the "
        "restricted area (success or time-out).",
        "",
        "| attack | tactic | drone layer | operator | episodes | success | not defeated | first trial (plot) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    trained = f"{adv_tag(profile.transfer_advice * 100)} % advice, run 0"
    names = {
        "overloaded-threat": ("overloaded 50 vs 100", "threat", trained, "—"),
        "overloaded-closest": ("overloaded 50 vs 100", "closest", trained, "—"),
        "overloaded-heuristic": ("overloaded 50 vs 100", "threat", "heuristic expert", "—"),
        "decoy-ai": ("decoy 5 vs 3", "closest", trained, "—"),
        "decoy-ai-threat": ("decoy 5 vs 3", "threat", trained, "—"),
        "decoy-hitl": ("decoy 5 vs 3", "closest", trained, "decoy-operator script"),
        "decoy-hitl-heuristic": ("decoy 5 vs 3", "closest", "heuristic expert", "decoy-operator script"),
    }
    for key in profile.attacks:
        att, tac, layer, op = names[key]
        r = f["attacks"].get(key)
        if r is None:
            lines.append(f"| {att} | {tac} | {layer} | {op} | — | not run | — | — |")
            continue
        lines.append(
            f"| {att} | {tac} | {layer} | {op} | {r['episodes']} | "
            f"{_pct(r['success_rate'])} | {_pct(r.get('not_defeated_rate'))} | {r.get('plot_outcome', '—')}, {r.get('plot_enemies_neutralized', '—')}/"
            f"{r.get('plot_enemies', '—')} enemies neutralized (`{r.get('plot', '')}`) |"
        )
    lines += ["", "## The paper's claims", "", "| claim | criterion | verdict |", "|---|---|---|"]
    for c, d in f["claims"].items():
        v = "**" + {True: "holds", False: "does not hold", None: "not measured"}[d["holds"]] + "**"
        if d.get("holds_area_protected") is not None:
            v += (
                f"; with 'defeats' read as 'no enemy reaches the area': "
                f"**{'holds' if d['holds_area_protected'] else 'does not hold'}**"
            )
        lines.append(f"| ({c}) {d['claim']} | {d['criterion']} | {v} |")
    t = f["time"]
    lines += [
        "",
        "## Time",
        "",
        f"Wall time of this session: {fmt_s(t['wall_s_this_session'])} on {t['slots']} {t['executor']} worker slots "
        f"({t['jobs_skipped_as_done']} of {t['jobs']} jobs were already done). Wall time inside the jobs: training "
        f"{fmt_s(t['core_s']['train'])}, evaluation {fmt_s(t['core_s']['eval'])}, attacks {fmt_s(t['core_s']['episodes'])}; "
        f"CPU time: {fmt_s(t['cpu_s_total'])} in all.",
        "",
    ]
    if f["failed"]:
        lines += (
            ["## Failed jobs", ""] + [f"- `{k}`: {v.splitlines()[0]}" for k, v in sorted(f["failed"].items())] + [""]
        )
    lines += ["Plots: " + ", ".join(f"`plots/{p}`" for p in f.get("plots", [])), ""]
    return "\n".join(lines)
