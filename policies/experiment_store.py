"""A sweep's output directory on disk: its manifest (``sweep.json``), the job result files, the code version.

A job is done when its result file ``jobs/KEY.json`` exists; every file is written atomically,
so an interrupted sweep leaves only whole results behind.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from policies.experiment_plan import Profile, profile_from_mapping
from policies.files import replace_atomically
from sim_vehicles.config import to_mapping
from sim_vehicles.errors import UserError


def write_json_atomic(path: Path, obj: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(obj, indent=1, sort_keys=False) + "\n"
    replace_atomically(path, lambda tmp: tmp.write_text(text))


def result_path(out: Path, key: str) -> Path:
    return out / "jobs" / f"{key}.json"


def load_done(out: Path, jobs: list[dict]) -> dict[str, dict]:
    done = {}
    for j in jobs:
        p = result_path(out, j["key"])
        if p.exists():
            try:
                done[j["key"]] = json.loads(p.read_text())
            except json.JSONDecodeError:
                p.unlink()  # cannot happen with atomic writes; be safe
    return done


def code_version(also: tuple[str, ...] = ()) -> dict:
    """The git commit of the code running now, and whether its work tree has local changes
    (tracked files changed, or untracked files in the packages that run, or in the paths ``also``)."""
    import subprocess

    root = Path(__file__).resolve().parent.parent
    try:
        head = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10
        ).stdout.strip()
        status = subprocess.run(
            [
                "git",
                "status",
                "--porcelain",
                "--",
                "policies",
                "estimator",
                "sim_vehicles",
                "gcs",
                "pyproject.toml",
                *also,
            ],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None, "changed": []}
    changed = [line[3:] for line in status.splitlines() if line.strip()]
    return {
        "commit": head or None,
        "dirty": bool(changed) if head else None,
        "changed": changed[:20],
        "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def check_clean(code: dict, allow_dirty: bool) -> None:
    """A sweep runs on a committed tree, or with ``--allow-dirty`` (recorded in ``sessions.jsonl``)."""
    if code.get("dirty") and not allow_dirty:
        more = f" and {len(code['changed']) - 3} more" if len(code["changed"]) > 3 else ""
        raise UserError(
            f"the work tree has uncommitted changes ({', '.join(code['changed'][:3])}{more}): commit them, "
            "or pass --allow-dirty (the sweep records that it ran on a dirty tree)"
        )


def read_profile(out: Path, flag: str) -> Profile:
    """The profile of the sweep in ``out`` (its ``sweep.json``)."""
    manifest = out / "sweep.json"
    if not manifest.exists():
        raise UserError(f"{flag}: {out} holds no sweep (no sweep.json)")
    return profile_from_mapping(json.loads(manifest.read_text()).get("profile") or {})


def check_out_dir(profile: Profile, out: Path, resume: bool, code: dict | None = None) -> None:
    manifest = out / "sweep.json"
    wanted = to_mapping(profile)
    if resume:
        if not manifest.exists():
            if out.exists() and any(out.iterdir()):
                raise UserError(f"--resume: {out} holds no sweep (no sweep.json)")
        else:
            have = json.loads(manifest.read_text()).get("profile") or {}
            now = json.loads(json.dumps(wanted))
            if have != now:
                diff = sorted(k for k in have.keys() | now.keys() if have.get(k) != now.get(k))
                raise UserError(
                    f"--resume: {out} holds a sweep of profile {have.get('name')!r} that differs in "
                    f"{', '.join(diff[:4])}; use that --profile or another --out"
                )
            return
    elif out.exists() and any(out.iterdir()):
        raise UserError(f"--out {out}: exists and is not empty (use --resume to continue the sweep in it)")
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(
        manifest,
        {
            "profile": wanted,
            "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "code": code or code_version(),
        },
    )
