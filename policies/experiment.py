"""The experiments of the paper (Section VII, Figs. 3-7) as a sweep of independent jobs.

``run_sweep(profile, out, executor)`` plans the jobs (``policies.experiment_plan``), runs every one
that has no result file yet, and turns the results into the figures: ``results.json`` (every
number), PNG plots and ``summary.md``. A job is done when its result file ``jobs/KEY.json``
exists (written atomically by the driver), so an interrupted sweep continues with ``resume=True``
without redoing finished jobs; an interrupted training run continues from its last checkpoint.

The protocol: every arm of the profile (AI alone, 10 % and 20 % advice, full imitation, and the
ablations of ``ARMS``) trains ``runs`` paired runs on the profile's training distribution
(``contested``: calibrated so that the analytical expert wins about 70 % there), each checkpoint
is evaluated on held-out seeds of that distribution and the last one also on held-out test
configurations (``TEST_CONFIGS``); the verdicts of the paper's claims come from intervals
(``policies.experiment_stats``). Then the overloaded attack (50 vs 100) and the decoy attack
without and with the operator (the ``decoy-operator`` script through the supervision layer,
in-process: ``policies.script_operator``), flown by run 0 of the profile's ``transfer_arm``.

Provenance: a sweep records the commit of every session (``sessions.jsonl``, ``results.json``)
and refuses to run on a work tree with uncommitted changes unless ``allow_dirty`` (recorded).

This module is the driver (``run_sweep``, ``report``). The parts: ``experiment_plan`` (arms,
profiles, test configurations, the jobs), ``experiment_store`` (the output directory: manifest,
result files), ``experiment_progress`` (the progress lines), ``experiment_figures`` and
``experiment_stats`` (every number, the intervals, the claims), ``experiment_plots`` and
``experiment_outputs`` (the PNGs, ``results.json``, ``summary.md``).
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TextIO

from policies.experiment_figures import build_figures
from policies.experiment_outputs import write_outputs
from policies.experiment_plan import Profile, job_priority, plan
from policies.experiment_progress import SweepProgress, fmt_s, job_note
from policies.experiment_store import (
    check_clean,
    check_out_dir,
    code_version,
    load_done,
    read_profile,
    result_path,
    write_json_atomic,
)


def report(out: str | Path) -> dict:
    """Write the figures from the jobs finished so far (a sweep running or interrupted); runs
    nothing. The profile is the one the sweep recorded (``sweep.json``)."""
    out = Path(out).resolve()
    profile = read_profile(out, "--report-only")
    jobs = plan(profile, out)
    done = load_done(out, jobs)
    figures = build_figures(profile, out, jobs, done, {}, wall_s=0.0, executor="none", slots=0, skipped=len(done))
    figures["code"] = _code(out)
    write_outputs(out, figures)
    return figures


def _code(out: Path) -> dict:
    """The commits that ran the sweep: at its creation, and of every session (``sessions.jsonl``)."""
    sessions = []
    if (out / "sessions.jsonl").exists():
        sessions = [json.loads(s) for s in (out / "sessions.jsonl").read_text().splitlines() if s.strip()]
    commits = sorted({s.get("commit") for s in sessions if s.get("jobs_run") and s.get("commit")})
    return {
        "sweep_created": json.loads((out / "sweep.json").read_text()).get("code"),
        "commits_that_ran_jobs": commits,
        "any_dirty_session": any(s.get("dirty") for s in sessions if s.get("jobs_run")),
        "sessions": len(sessions),
    }


def run_sweep(
    profile: Profile,
    out: str | Path,
    executor,
    *,
    resume: bool = False,
    allow_dirty: bool = False,
    stream: TextIO | None = sys.stderr,
    on_result: Callable[[dict, dict], None] | None = None,
) -> dict:
    """Run every unfinished job of the sweep, then write the figures; returns the figures.

    ``executor`` is an executor of ``policies.jobs`` or a function that makes one (called once
    the output directory has been checked, so that bad input starts no workers).
    """
    out = Path(out).resolve()
    session_code = code_version()
    check_clean(session_code, allow_dirty)
    check_out_dir(profile, out, resume, session_code)
    if callable(executor) and not hasattr(executor, "submit"):
        executor = executor()
    jobs = plan(profile, out)
    done = load_done(out, jobs)
    progress = SweepProgress(jobs, done, stream)
    skipped = len(done)
    skipped_keys = set(done)
    progress.start(
        f"{profile.describe()}; executor {executor.name} ({executor.slots} slots)"
        + (f"; {skipped} jobs already done, skipped" if skipped else "")
    )
    pending = sorted((j for j in jobs if j["key"] not in done), key=job_priority)
    failed: dict[str, str] = {}
    inflight: dict[int, dict] = {}
    t0 = time.perf_counter()
    try:
        while pending or inflight:
            ready = [j for j in pending if all(d in done for d in j["deps"])]
            while ready and len(inflight) < executor.slots:
                j = ready.pop(0)
                pending.remove(j)
                payload = {k: v for k, v in j.items() if k not in ("deps", "cost")}
                token = executor.submit(payload)
                inflight[token] = j
            blocked = [j for j in pending if any(d in failed for d in j["deps"])]
            for j in blocked:
                pending.remove(j)
                failed[j["key"]] = "a job it depends on failed"
                progress.finish(j["key"], f"skipped {j['key']}: a job it depends on failed", ok=False)
            if not inflight:
                if pending:  # nothing runs and nothing can start
                    raise RuntimeError(f"sweep stuck: {len(pending)} jobs wait for jobs that will not run")
                break
            for token, res, err in executor.wait(timeout=10.0):
                j = inflight.pop(token)
                if err is None:
                    write_json_atomic(result_path(out, j["key"]), res)
                    done[j["key"]] = res
                    if on_result is not None:
                        on_result(j, res)
                else:
                    failed[j["key"]] = err
                progress.finish(j["key"], job_note(j, res, err), ok=err is None)
    finally:
        executor.close()
    wall = time.perf_counter() - t0
    figures = build_figures(
        profile, out, jobs, done, failed, wall_s=wall, executor=executor.name, slots=executor.slots, skipped=skipped
    )
    with open(out / "sessions.jsonl", "a") as fh:  # which code ran which jobs, session after session
        fh.write(
            json.dumps(
                {
                    **session_code,
                    "allow_dirty": allow_dirty,
                    "wall_s": round(wall, 1),
                    "executor": executor.name,
                    "jobs_run": sorted(k for k in done if k not in skipped_keys),
                    "failed": sorted(failed),
                }
            )
            + "\n"
        )
    figures["code"] = _code(out)
    write_outputs(out, figures)
    if stream is not None:
        stream.write(
            f"sweep finished in {fmt_s(wall)}: {out / 'results.json'}, {out / 'summary.md'}, plots in {out / 'plots'}\n"
        )
        if failed:
            stream.write(
                f"{len(failed)} jobs failed or were skipped: {', '.join(sorted(failed)[:5])}"
                f"{' ...' if len(failed) > 5 else ''}\n"
            )
    return figures
