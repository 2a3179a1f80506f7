"""What a ``bench/`` script that writes a ``docs/results`` JSON records beside its figures.

    code = provenance.start()          # before the first job: the tree may change while it runs
    ...
    res.update(provenance.finish(code, "pilot.py", argv))

``finish`` gives the machine (its calibration, as every docs/results JSON carries), the code at the
start and again at the end (``policies.experiment_store.code_version``: commit, and whether the
tree had changes), the command and the time. ``also``: more paths whose changes make the tree dirty.
"""

from __future__ import annotations

import platform
import sys
import time

from gcs.cli.bench import calibration
from policies.experiment_store import code_version


def start(also: tuple[str, ...] = ()) -> dict:
    return code_version(also)


def finish(code: dict, script: str, argv: list[str] | None, also: tuple[str, ...] = ()) -> dict:
    return {
        "machine": {"cpu": platform.processor() or platform.machine(), **calibration()},
        "code": {**code, "at_end": code_version(also)},
        "command": f"python bench/{script} " + " ".join(argv if argv is not None else sys.argv[1:]),
        "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
