"""The package graph: four layers importing only downwards, no cycles, no hidden imports.

``gcs`` (links, station, console, viewer, store, CLI) > ``policies`` (tactics, drone layer,
learner, experiments, the order language) > ``estimator`` > ``sim_vehicles`` (the world, its
vehicles, the MAVLink dialect and codec, the tick types, the shared errors and config). The
contracts are import-linter's, in ``pyproject.toml``; ``lint-imports`` checks them.
"""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("sim_vehicles", "estimator", "policies", "gcs")
LINT = str(Path(sys.executable).with_name("lint-imports"))


def _lint(cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [LINT, "--no-cache", "--config", str(cwd / "pyproject.toml")],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
        env={"PYTHONPATH": str(cwd), "PATH": "/usr/bin:/bin"},
    )


def test_the_layers_and_no_cycles_hold():
    r = _lint(ROOT)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert "2 kept, 0 broken" in r.stdout


def _copy_tree(dst: Path) -> None:
    shutil.copy(ROOT / "pyproject.toml", dst / "pyproject.toml")
    for pk in PACKAGES:
        for f in (ROOT / pk).rglob("*.py"):
            out = dst / f.relative_to(ROOT)
            out.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(f, out)


def test_a_planted_upward_import_breaks_the_contract(tmp_path):
    """The check can fail: the world importing the ground station's console is caught."""
    _copy_tree(tmp_path)
    geometry = tmp_path / "sim_vehicles" / "geometry.py"
    geometry.write_text(geometry.read_text() + "\nfrom gcs import console  # planted\n")
    r = _lint(tmp_path)
    assert r.returncode != 0 and "BROKEN" in r.stdout
    assert "sim_vehicles.geometry -> gcs.console" in r.stdout


def test_a_planted_cycle_breaks_the_contract(tmp_path):
    _copy_tree(tmp_path)
    params = tmp_path / "sim_vehicles" / "params.py"  # the world imports params: params importing it is a cycle
    params.write_text(params.read_text() + "\n\ndef _late():\n    from sim_vehicles import world  # planted\n")
    r = _lint(tmp_path)
    assert r.returncode != 0 and "No cycles are allowed in sim_vehicles" in r.stdout


def function_local_imports(path: Path) -> list[tuple[int, str, bool]]:
    """(line, module, explained) of each import of a project module inside a function. Explained: a
    comment with ``deferred:`` on its line or above it, over the imports and comments that lead to it."""
    src = path.read_text()
    lines = src.splitlines()
    out = []
    for fn in ast.walk(ast.parse(src)):
        if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        for node in ast.walk(fn):
            if not isinstance(node, (ast.Import, ast.ImportFrom)):
                continue
            mod = node.module if isinstance(node, ast.ImportFrom) else node.names[0].name
            if not mod or mod.split(".")[0] not in PACKAGES or getattr(node, "level", 0):
                continue
            explained, i = "deferred:" in lines[node.lineno - 1], node.lineno - 2
            while not explained and i >= 0:
                text = lines[i].strip()
                if text.startswith("#"):
                    explained = "deferred:" in text
                elif not (text.startswith(("from ", "import ")) or text == ""):
                    break
                i -= 1
            out.append((node.lineno, mod, explained))
    return out


def test_every_function_local_import_says_why():
    bad = [
        f"{f.relative_to(ROOT)}:{line} imports {mod}"
        for pk in PACKAGES
        for f in sorted((ROOT / pk).rglob("*.py"))
        for line, mod, explained in function_local_imports(f)
        if not explained
    ]
    assert not bad, "function-local imports without a '# deferred: why' comment:\n" + "\n".join(bad)


def test_the_check_of_reasons_can_fail(tmp_path):
    f = tmp_path / "m.py"
    f.write_text(
        "def a():\n    from gcs import console\n\n\ndef b():\n    # deferred: meshcat only with --viz\n"
        "    import numpy\n    from gcs import viewer\n"
    )
    assert function_local_imports(f) == [(2, "gcs", False), (8, "gcs", True)]
