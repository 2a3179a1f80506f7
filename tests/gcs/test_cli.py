"""The ``cuas`` entry point: help and subcommand dispatch."""

from __future__ import annotations

import subprocess
import sys

from gcs.cli import SUBCOMMANDS

PROBE = """
import sys
from gcs.cli import main
try:
    main(sys.argv[1:])
except SystemExit:
    pass
heavy = sorted(m for m in ("torch", "numba", "scipy", "matplotlib", "pymavlink") if m in sys.modules)
print("HEAVY=" + ",".join(heavy))
"""


def _heavy(*argv: str) -> tuple[str, list[str]]:
    r = subprocess.run([sys.executable, "-c", PROBE, *argv], capture_output=True, text=True, timeout=120)
    line = [ln for ln in r.stdout.splitlines() if ln.startswith("HEAVY=")][-1]
    return r.stdout, [m for m in line[6:].split(",") if m]


def test_top_level_help_lists_every_subcommand_without_importing_them():
    out, heavy = _heavy("--help")
    assert all(name in out for name in SUBCOMMANDS)
    assert heavy == []  # `cuas --help` imports no subcommand module (torch alone takes seconds)


def test_a_subcommands_help_imports_that_subcommand_only():
    out, heavy = _heavy("trials", "--help")
    assert "list" in out and "export" in out
    assert "torch" not in heavy and "numba" not in heavy
