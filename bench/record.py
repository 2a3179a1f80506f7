"""Every ``cuas bench`` of this tree, recorded as one JSON under ``docs/results/``.

    python bench/record.py [docs/results/bench-DATE.json] [--names world,track,...] [--quick]

Runs ``cuas bench NAME --json`` for each benchmark one after the other (each in its own process,
so one's warm-up does not help another), and writes the figures with the commit they ran on
(and whether the tree was clean), the date, the machine's CPU count and load average, and each
run's calibration (``calib_*``: the same machine moves by up to 2x between sessions). The README's
performance table is read from the newest such file.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CUAS = str(Path(sys.executable).with_name("cuas"))
NAMES = ("world", "track", "link", "train", "gcs")


def _git(*args: str) -> str:
    return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out", nargs="?", default=str(ROOT / "docs" / "results" / f"bench-{time.strftime('%Y-%m-%d')}.json"))
    p.add_argument("--names", default=",".join(NAMES), help="comma-separated benchmarks (default: all)")
    p.add_argument("--quick", action="store_true", help="fewer repetitions (a smoke run)")
    args = p.parse_args()
    record = {
        "commit": _git("rev-parse", "HEAD"),
        "clean_tree": _git("status", "--porcelain", "--untracked-files=no") == "",
        "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "cpus": os.cpu_count(),
        "command": "python bench/record.py" + (" --quick" if args.quick else ""),
        "benches": {},
    }
    for name in args.names.split(","):
        t0 = time.perf_counter()
        load = os.getloadavg()[0]
        res = subprocess.run(
            [CUAS, "bench", name, "--json"] + (["--quick"] if args.quick else []), capture_output=True, text=True
        )
        if res.returncode != 0:
            print(f"cuas bench {name}: exit {res.returncode}: {res.stderr.strip()[-500:]}", file=sys.stderr)
            return 1
        figures = json.loads(res.stdout)
        figures["load_avg_1min_at_start"] = round(load, 2)
        figures["bench_wall_s"] = round(time.perf_counter() - t0, 1)
        record["benches"][name] = figures
        print(f"{name}: {figures['bench_wall_s']} s", flush=True)
    Path(args.out).write_text(json.dumps(record, indent=1) + "\n")
    print(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
