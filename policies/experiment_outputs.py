"""A sweep's outputs: ``results.json`` (every number), the plots, ``summary.md`` (tables, the claims' verdicts).

The tables are functions of ``results.json`` alone (``tables``), so that ``bench/results_doc.py``
regenerates ``docs/RESULTS.md`` from a committed sweep's JSON without typing a number.
"""

from __future__ import annotations

from pathlib import Path

from policies.experiment_plots import plot_curves, plot_finals, plot_training
from policies.experiment_progress import fmt_s
from policies.experiment_store import write_json_atomic


def write_outputs(out: Path, f: dict) -> None:
    plots = out / "plots"
    plots.mkdir(parents=True, exist_ok=True)
    arms = list(f["curves"])
    h = (f["experts"]["heuristic"].get("seen") or {}).get("success_rate")
    made = []
    name = f["profile"]["name"]
    runs = f["profile"]["runs"]
    if {"ai", "advice-10"} <= set(arms):
        made.append(plot_curves(f, ["ai", "advice-10"], plots / "fig3_advice_10.png",
                                f"Fig. 3: 10 % advice vs AI alone ({name}: {runs} runs, mean and 95 % interval)", h))  # fmt: skip
    if {"ai", "advice-20"} <= set(arms):
        made.append(plot_curves(f, [a for a in ("ai", "advice-10", "advice-20") if a in arms], plots / "fig4_advice_20.png",
                                f"Fig. 4: 20 % advice vs 10 % and AI alone ({name}: {runs} runs)", h))  # fmt: skip
    made.append(plot_curves(f, arms, plots / "arms.png", f"every arm on seen ({name})", h))
    made.append(plot_finals(f, plots / "finals_by_config.png", groups(f)))
    made.append(plot_training(f, plots / "training_success.png", f["profile"]["checkpoint_every"]))
    f["plots"] = sorted({p.name for p in made} | {p.name for p in plots.glob("*.png")})
    write_json_atomic(out / "results.json", f)
    (out / "summary.md").write_text(summary_markdown(f))


def groups(f: dict) -> list[str]:
    tests = [c for c in f["test_configs"] if c != "seen"]
    return ["seen", *tests, *(["unseen"] if tests else [])]


def pct(x) -> str:
    return "—" if x is None else f"{100 * x:.0f} %"


def ci(d: dict | None, signed: bool = False) -> str:
    """``mean [lo, hi]`` in points (percent)."""
    if not d or d.get("mean") is None:
        return "—"
    m = 100 * d["mean"]
    head = f"{m:+.0f}" if signed else f"{m:.0f}"
    if d.get("lo") is None:
        return head
    return f"{head} [{100 * d['lo']:.0f}, {100 * d['hi']:.0f}]"


def rate(d: dict | None) -> str:
    """A binomial ``k/n = rate [lo, hi]``."""
    if not d or d.get("rate") is None:
        return "—"
    return f"{d['k']}/{d['n']} = {100 * d['rate']:.0f} % [{100 * d['lo']:.0f}, {100 * d['hi']:.0f}]"


def tables(f: dict) -> dict[str, list[str]]:
    """The Markdown tables of a sweep (lines), by name: arms, experts, comparisons, attacks, claims, time."""
    gs = groups(f)
    out: dict[str, list[str]] = {}
    lines = ["| arm | " + " | ".join(f"final `{g}`" for g in gs) + " | AUC `seen` | runs | training time per run |"]
    lines.append("|---" * (len(gs) + 4) + "|")
    for arm, fin in f["final"].items():
        tw = f["training"][arm]["train_wall_s"]
        lines.append(
            f"| {f['arms'][arm]} (`{arm}`) | "
            + " | ".join(ci(fin.get(g)) for g in gs)
            + f" | {ci(fin['auc'])} | {fin['seen']['n']} | "
            + (f"{sum(tw) / len(tw):.0f} s" if tw else "—")
            + " |"
        )
    out["arms"] = lines
    tests = [c for c in f["test_configs"]]
    lines = ["| expert alone | " + " | ".join(f"`{c}`" for c in tests) + " |", "|---" * (len(tests) + 1) + "|"]
    for who, res in f["experts"].items():
        name = "analytical interceptor (`heuristic`)" if who == "heuristic" else "trained agent (pseudo-human)"
        lines.append(f"| {name} | " + " | ".join(rate((res.get(c) or {}).get("interval")) for c in tests) + " |")
    out["experts"] = lines
    keys = [*gs, "auc"]
    lines = ["| difference | " + " | ".join(f"`{g}`" for g in keys) + " |", "|---" * (len(keys) + 1) + "|"]
    for name, row in f["comparisons"].items():
        lines.append(f"| {name} | " + " | ".join(ci(row.get(g), signed=True) for g in keys) + " |")
    out["comparisons"] = lines
    names = {
        "overloaded-threat": ("overloaded 50 v 100", "threat", "trained", "—"),
        "overloaded-closest": ("overloaded 50 v 100", "closest", "trained", "—"),
        "overloaded-heuristic": ("overloaded 50 v 100", "threat", "analytical expert", "—"),
        "decoy-ai": ("decoy 5 v 3", "closest", "trained", "—"),
        "decoy-ai-threat": ("decoy 5 v 3", "threat", "trained", "—"),
        "decoy-hitl": ("decoy 5 v 3", "closest", "trained", "decoy-operator script"),
        "decoy-hitl-heuristic": ("decoy 5 v 3", "closest", "analytical expert", "decoy-operator script"),
        "decoy-ai-learned": ("decoy 5 v 3", "learned (shipped)", "trained", "—"),
        "decoy-learned-heuristic": ("decoy 5 v 3", "learned (shipped)", "analytical expert", "—"),
    }
    lines = [
        "| attack | tactic | drone layer | operator | success | not defeated | first trial (plot) |",
        "|---|---|---|---|---|---|---|",
    ]
    for key, r in f["attacks"].items():
        att, tac, layer, op = names[key]
        if r is None:
            lines.append(f"| {att} | {tac} | {layer} | {op} | not run | — | — |")
            continue
        lines.append(
            f"| {att} | {tac} | {layer} | {op} | {rate(r['success_interval'])} | {rate(r['not_defeated_interval'])} | "
            f"{r.get('plot_outcome', '—')}, {r.get('plot_enemies_neutralized', '—')}/{r.get('plot_enemies', '—')} "
            f"neutralized (`{r.get('plot', '')}`) |"
        )
    out["attacks"] = lines
    lines = ["| claim | test | measured | verdict |", "|---|---|---|---|"]
    for c, d in f["claims"].items():
        lines.append(f"| ({c}) {d['claim']} | {d['test']} | {measured(c, d)} | **{d['verdict']}** |")
    out["claims"] = lines
    t = f["time"]
    out["time"] = [
        f"Wall time of the last session: {fmt_s(t['wall_s_this_session'])} on {t['slots']} {t['executor']} worker slots "
        f"({t['jobs_skipped_as_done']} of {t['jobs']} jobs were already done). Wall time inside the jobs: training "
        f"{fmt_s(t['core_s']['train'])}, evaluation {fmt_s(t['core_s']['eval'])}, attacks {fmt_s(t['core_s']['episodes'])}; "
        f"CPU time {fmt_s(t['cpu_s_total'])} in all."
    ]
    return out


def measured(c: str, d: dict) -> str:
    if c == "a":
        return f"final {ci(d['final_diff'], True)} points, AUC {ci(d['auc_diff'], True)} points"
    if c == "b":
        v = d["variance"]
        sd = "—" if v["std_x"] is None else f"std {100 * v['std_x']:.1f} vs {100 * v['std_y']:.1f} points"
        return f"final {ci(d['final_diff'], True)} points; {sd}, Brown-Forsythe p = {v['p']}"
    if c == "c":
        per = "; ".join(f"{k} {ci(v, True)}" for k, v in d["per_config"].items())
        return f"held-out mean {ci(d['unseen_diff'], True)} points ({per}); seen {ci(d['seen_diff'], True)}"
    if c == "d":
        return f"{rate(d['success'])} (closest enemy: {rate(d['success_closest'])}; analytical expert: {rate(d['success_heuristic_expert'])})"
    return (
        f"AI alone {rate(d['success_ai'])}, operator + AI {rate(d['success_hitl'])} (not defeated: AI alone "
        f"{rate(d['not_defeated_ai'])}, with the operator {rate(d['not_defeated_hitl'])})"
    )


def summary_markdown(f: dict) -> str:
    tb = tables(f)
    p = f["profile"]
    code = f.get("code") or {}
    lines = [f"# Experiment sweep: profile `{p['name']}`", "", f"Scale: {f['scale']}.", ""]
    if code:
        made = code.get("sweep_created") or {}
        lines += [
            f"Code: the sweep was created at commit `{(made.get('commit') or '?')[:12]}`"
            f"{' (work tree with uncommitted changes)' if made.get('dirty') else ''}; its jobs ran at "
            + ", ".join(f"`{c[:12]}`" for c in code.get("commits_that_ran_jobs", []))
            + (" (at least one session on a dirty tree, --allow-dirty)" if code.get("any_dirty_session") else "")
            + f", in {code.get('sessions', 0)} session(s).",
            "",
        ]
    if not f["complete"]:
        lines += [
            f"**Partial results**: {f['time']['jobs_done']} of {f['time']['jobs']} jobs done; the verdicts below "
            "use only what is done.",
            "",
        ]
    lines += ["Test configurations (evaluation seeds never used in training):", ""]
    lines += [f"- `{c}`: {d}" for c, d in f["test_configs"].items()]
    lines += ["", f"Intervals: {f['intervals']}.", "", "## Arms (success rate, percent)", "", *tb["arms"], ""]
    lines += ["## The experts alone", "", *tb["experts"], ""]
    lines += ["## Paired differences (points)", "", *tb["comparisons"], ""]
    lines += ["## Attacks", "", *tb["attacks"], ""]
    lines += ["## The paper's claims", "", *tb["claims"], ""]
    lines += ["## Time", "", *tb["time"], ""]
    if f["failed"]:
        lines += (
            ["## Failed jobs", ""] + [f"- `{k}`: {v.splitlines()[0]}" for k, v in sorted(f["failed"].items())] + [""]
        )
    lines += ["Plots: " + ", ".join(f"`plots/{q}`" for q in f.get("plots", [])), ""]
    return "\n".join(lines)
