"""Write docs/RESULTS.md from a finished sweep and the pilot: no number in it is typed by hand.

    python bench/results_doc.py --sweep runs/study --pilot docs/results/study/pilot.json
        # copies the sweep's record (results.json, summary.md, sweep.json, sessions.jsonl, plots/)
        # into docs/results/study/ and writes docs/RESULTS.md from those copies
    python bench/results_doc.py --check      # docs/RESULTS.md is what the committed JSONs give

Every figure in the document comes from ``docs/results/study/results.json`` (the sweep's
``policies.experiment_figures``) or from the pilot's JSON (``bench/pilot.py``); the sentences
around them only name which is which, and a verdict is the sweep's own (its test on its interval).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from policies.experiment_outputs import ci, pct, rate, tables  # noqa: E402  (the sweep's own tables)
from policies.experiment_plan import ARMS  # noqa: E402

RECORD = ROOT / "docs" / "results" / "study"
DOC = ROOT / "docs" / "RESULTS.md"
COPIED = ("results.json", "summary.md", "sweep.json", "sessions.jsonl")


def copy_record(sweep: Path, pilot: Path, record: Path) -> None:
    record.mkdir(parents=True, exist_ok=True)
    for name in COPIED:
        shutil.copy2(sweep / name, record / name)
    if (record / "plots").exists():
        shutil.rmtree(record / "plots")
    shutil.copytree(sweep / "plots", record / "plots")
    if pilot.resolve() != (record / "pilot.json").resolve():
        shutil.copy2(pilot, record / "pilot.json")


def _arm_knobs(arm: str) -> str:
    spec = ARMS[arm]
    knobs = ", ".join(f"`{k}` {v}" for k, v in spec.train)
    return knobs + ("; expert: the trained pseudo-human" if spec.expert == "trained" else "; expert: `heuristic`")


def pilot_section(p: dict) -> list[str]:
    lines = [
        "## Pilot and calibration",
        "",
        "The calibration, `bench/pilot.py`, measures where the drone layer has room to learn "
        f"([`pilot.json`](results/study/pilot.json), commit `{p['code']['commit'][:12]}`"
        f"{', dirty tree' if p['code']['dirty'] else ''}; `{p['command']}`, {p['wall_s'] / 60:.0f} min). "
        f"First the analytical interceptor alone with the closest-enemy tactic, {p['episodes']} held-out "
        "trials per setting (success, exact 95 % interval):",
        "",
        "| training distribution | analytical expert wins |",
        "|---|---|",
    ]
    lines += [f"| {lv['lever']} | {rate(lv['success'])} |" for lv in p["levers"]]
    chosen = p["levers"][-1]["success"]
    band = "inside" if 0.6 <= chosen["rate"] <= 0.8 else "outside"
    lines += [
        "",
        f"The study trains on the last row, the shipped scenario `contested`: with the three levers together "
        f"the expert wins {rate(chosen)}, {band} the 60-80 % band the study asked for (an arm can end above "
        "or below its teacher). Then one training run per row below on `contested` (learner seed 0, the "
        "study's settings), each checkpoint flown alone on held-out trials:",
        "",
    ]
    pts = sorted({pt["trial"] for r in p["runs"] for pt in r["checkpoints"]})
    lines += ["| run | " + " | ".join(f"trial {k}" for k in pts) + " | training trials won (last 100) |"]
    lines += ["|---" * (len(pts) + 2) + "|"]
    for r in p["runs"]:
        at = {pt["trial"]: pt["success"] for pt in r["checkpoints"]}
        name = ("AI alone" if r["advice"] == 0 else f"{100 * r['advice']:g} % advice") + f", reward `{r['reward']}`"
        lines.append(
            f"| {name} | "
            + " | ".join(rate(at[k]) if k in at else "—" for k in pts)
            + f" | {pct(r['training_success_last_100'])} |"
        )
    lines += [
        "",
        "The `shaped` reward (the learner's default: progress toward the target, Φ′ − Φ with Φ = −d / (v_max dt), "
        "plus the kill bonus) is not the potential-based shaping of Ng et al. at the learner's discount: "
        "Φ′ − Φ = (γΦ′ − Φ) + (1 − γ)Φ′, the exact shaping plus a cost (1 − γ) d′ / (v_max dt) for the "
        "distance left, which asks for a quick intercept. The exact form is `--reward potential` (γΦ′ − Φ, "
        "Φ = 0 once the target is destroyed); the last rows compare the two with the same learner. The "
        "study keeps `shaped` and reports this comparison as the reason; the paper's own reward r^i is "
        "the `paper-reward-20` arm.",
        "",
    ]
    return lines


def claim_paragraphs(f: dict) -> list[str]:
    c = f["claims"]
    out = []
    if "a" in c:
        a = c["a"]
        out.append(
            f"- **(a)** {a['claim']}: final success on `seen`, 10 % minus AI alone, "
            f"{ci(a['final_diff'], True)} points; mean over every checkpoint {ci(a['auc_diff'], True)} "
            f"points. Verdict: **{a['verdict']}**."
        )
    if "b" in c:
        b = c["b"]
        v = b["variance"]
        out.append(
            f"- **(b)** {b['claim']}: 20 % minus 10 %, {ci(b['final_diff'], True)} points (mean: "
            f"**{b['verdict_mean']}**); spread across runs: std {pct(v['std_x'])} (20 %) vs {pct(v['std_y'])} "
            f"(10 %), Brown-Forsythe p = {v['p']} (variance: **{b['verdict_variance']}**). Verdict: "
            f"**{b['verdict']}**."
        )
    if "c" in c:
        cc = c["c"]
        per = "; ".join(f"`{k}` {ci(v, True)}" for k, v in cc["per_config"].items())
        out.append(
            f"- **(c)** {cc['claim']}: full imitation minus 10-20 % advice on the held-out configurations, "
            f"{ci(cc['unseen_diff'], True)} points ({per}); on `seen` {ci(cc['seen_diff'], True)}. "
            f"Verdict: **{cc['verdict']}**."
        )
    d = c["d"]
    out.append(
        f"- **(d)** {d['claim']}: {rate(d['success'])} with the threat tactic; with the closest-enemy tactic "
        f"{rate(d['success_closest'])}; the analytical expert with the threat tactic {rate(d['success_heuristic_expert'])}. "
        f"Verdict: **{d['verdict']}**."
    )
    e = c["e"]
    out.append(
        f"- **(e)** {e['claim']}: AI alone {rate(e['success_ai'])} (with the threat tactic "
        f"{rate(e['success_ai_threat'])}), operator script + AI {rate(e['success_hitl'])}, operator script + "
        f"analytical expert {rate(e['success_operator_with_heuristic'])}. Not defeated (no enemy reached the area): "
        f"AI alone {rate(e['not_defeated_ai'])}, with the operator {rate(e['not_defeated_hitl'])}. Verdict: "
        f"**{e['verdict']}**."
    )
    return out


def document(f: dict, p: dict, sessions: list[dict]) -> str:
    tb = tables(f)
    prof = f["profile"]
    code = f["code"]
    made = code["sweep_created"] or {}
    commits = ", ".join(f"`{x[:12]}`" for x in code["commits_that_ran_jobs"])
    wall = sum(s.get("wall_s", 0.0) for s in sessions)
    lines = [
        "# Results: the paper's experiments (§VII) on this system",
        "",
        "What was run, what came out, and what it says about the claims (a)–(e) of Section VII of *A "
        "Systematic Approach to Design Real-World Human-in-the-Loop Deep Reinforcement Learning: Salient "
        "Features, Challenges and Trade-offs* (Arabneydi, Islam, Das, Gottipati, Duguay, Mars, Taylor, "
        "Guzdial, Fagette and Zerouali), the paper this system implements. "
        "This file is written by `python bench/results_doc.py` from "
        "[`results/study/results.json`](results/study/results.json) and "
        "[`results/study/pilot.json`](results/study/pilot.json); no number in it is typed by hand.",
        "",
        f"- **Code**: the sweep was created at commit `{(made.get('commit') or '?')[:12]}`"
        f"{' on a dirty tree' if made.get('dirty') else ' (clean tree)'}; its jobs ran at {commits}"
        f"{' (a session ran on a dirty tree)' if code['any_dirty_session'] else ', every session on a clean tree'}.",
        f"- **Command**: `cuas experiment --profile {prof['name']} --out runs/study --workers 2` "
        f"({code['sessions']} session(s), {wall / 3600:.1f} h of wall time on 2 worker processes of a 2-core machine); "
        f"`cuas experiment --out runs/study --resume` continues it after an interruption, "
        "`--report-only` rewrites the figures, `--ray ADDRESS` runs the same jobs on a Ray cluster.",
        f"- **Scale**: {f['scale']}.",
        "",
        *pilot_section(p),
        "## The study",
        "",
        "Every arm trains the same runs: run r has learner seed r and the same training worlds in every "
        "arm, so the arms are compared run by run (paired differences). Each checkpoint is flown alone, "
        "greedy, on held-out seeds of the training distribution (`seen`); the last one also on held-out "
        "configurations that change what the drone layer faces, each reported on its own:",
        "",
    ]
    lines += [f"- `{k}`: {v}" for k, v in f["test_configs"].items()]
    lines += ["", "| arm | knobs (`cuas train` flags) |", "|---|---|"]
    lines += [f"| {f['arms'][a]} (`{a}`) | {_arm_knobs(a)} |" for a in f["arms"]]
    lines += [
        "",
        "Common to every arm: the closest-enemy tactic (the paper's), tracks from the estimator, the "
        "target's velocity in the observation (the expert uses it; without it the actor cannot learn a "
        "lead), the learner's other defaults. The paper's \"100 %, a full imitation mode\" in which the "
        'AI "was not given an opportunity to explore" is read as `imitation`: the expert flies every '
        "tick of every training trial and the actor is cloned from it (β = 0). The trained-agent "
        f"pseudo-human is a {prof['pseudo_trials']}-trial run with 20 % advice from the analytical expert.",
        "",
        f"Intervals: {f['intervals']}.",
        "",
        "## The claims",
        "",
        *claim_paragraphs(f),
        "",
        *tb["claims"],
        "",
        "## Every arm (success rate, percent; mean across runs [95 % interval])",
        "",
        *tb["arms"],
        "",
        "The experts alone on the same seeds (success, exact 95 % interval):",
        "",
        *tb["experts"],
        "",
        "## Ablations and comparisons (paired differences, points)",
        "",
        *tb["comparisons"],
        "",
        "## Attacks",
        "",
        f"Flown by run 0 of `{prof['transfer_arm']}` (its last checkpoint); success: every enemy neutralized "
        "before the time-out; not defeated: no enemy reached the restricted area.",
        "",
        *tb["attacks"],
        "",
        "## Figures",
        "",
    ]
    for png, cap in (
        ("fig3_advice_10.png", "Fig. 3: 10 % advice vs AI alone"),
        ("fig4_advice_20.png", "Fig. 4: 20 % advice vs 10 % and AI alone"),
        ("arms.png", "every arm on seen"),
        ("finals_by_config.png", "the final checkpoint per test configuration"),
        ("training_success.png", "the training trials themselves"),
        ("fig5_overloaded.png", "Fig. 5: the overloaded attack"),
        ("fig6_decoy_ai.png", "Fig. 6: the decoy attack, AI alone"),
        ("fig7_decoy_hitl.png", "Fig. 7: the decoy attack with the operator"),
    ):
        if png in f.get("plots", []):
            lines += [f"![{cap}](results/study/plots/{png})", ""]
    lines += [
        "## Time",
        "",
        *tb["time"],
        "",
        "## Caveats",
        "",
        f"- **Budget.** {prof['trials']} training trials per run, not the paper's 1000 (the `paper` profile, "
        "`--ray ADDRESS`); the pilot's 1000-trial runs above show how AI alone and 20 % advice go on.",
        "- **One pseudo-human at a time.** The operator of (e) is the shipped script "
        "`policies/scripts/decoy-operator.cuas` applied in-process to the supervision layer "
        "(`policies/script_operator.py`), not a person; the decoy attack is one shipped configuration "
        "on different seeds.",
        f"- **Power.** {prof['runs']} runs per arm; a difference whose interval contains 0 is reported "
        "as inconclusive, not as a null effect.",
        "",
    ]
    return "\n".join(lines)


def build(record: Path = RECORD) -> str:
    f = json.loads((record / "results.json").read_text())
    p = json.loads((record / "pilot.json").read_text())
    sessions = [json.loads(s) for s in (record / "sessions.jsonl").read_text().splitlines() if s.strip()]
    return document(f, p, sessions)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sweep", type=Path, help="a finished sweep's directory: copy its record into docs/results/study")
    ap.add_argument("--pilot", type=Path, help="the pilot's JSON (bench/pilot.py)")
    ap.add_argument("--check", action="store_true", help="exit 1 if docs/RESULTS.md is not what the JSONs give")
    ap.add_argument("--record", type=Path, default=RECORD, help="the record directory (default docs/results/study)")
    ap.add_argument("--doc", type=Path, default=DOC, help="the document (default docs/RESULTS.md)")
    a = ap.parse_args(argv)
    if a.sweep is not None:
        if a.pilot is None:
            ap.error("--sweep needs --pilot")
        copy_record(a.sweep, a.pilot, a.record)
    text = build(a.record)
    if a.check:
        if not a.doc.exists() or a.doc.read_text() != text:
            print(f"{a.doc} differs from what bench/results_doc.py writes from {a.record}")
            return 1
        print(f"{a.doc} is what {a.record} gives")
        return 0
    a.doc.write_text(text)
    print(f"wrote {a.doc} ({len(text)} bytes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
