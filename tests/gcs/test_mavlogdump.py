"""pymavlink's ``mavlogdump.py`` on a swarm's tlog shows the project's messages by name the way
``docs/link.md`` (*Reading a tlog*) says: ``python -m gcs.tlog mavlogdump``."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.gcs.conftest import free_udp_port

ROOT = Path(__file__).resolve().parents[2]
MAVLOGDUMP = Path(sys.executable).with_name("mavlogdump.py")
ENV = dict(
    os.environ, PYTHONPATH=str(ROOT) + (os.pathsep + os.environ["PYTHONPATH"] if os.environ.get("PYTHONPATH") else "")
)


def _run(*argv: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(list(argv), capture_output=True, text=True, timeout=120, env=ENV, cwd=cwd)


@pytest.fixture(scope="module")
def tlog(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("tlog") / "blue.tlog"
    r = _run(
        sys.executable,
        "-m",
        "gcs",
        "swarm",
        "--scenario",
        "decoy",
        "--seed",
        "0",
        "--speedup",
        "20",
        "--gcs",
        f"127.0.0.1:{free_udp_port()}",
        "--duration",
        "1.5",
        "--tlog",
        str(path),
    )
    assert r.returncode == 0, r.stderr
    assert path.stat().st_size > 1000
    return path


def _documented_command() -> list[str]:
    """The first dump command of docs/link.md's *Reading a tlog*, as words."""
    text = (ROOT / "docs" / "link.md").read_text()
    section = text.split("## Reading a tlog", 1)[1].split("\n## ", 1)[0]
    line = next(ln for ln in section.splitlines() if ln.startswith("python -m gcs.tlog mavlogdump "))
    return line.split("#", 1)[0].split()


def test_plain_mavlogdump_does_not_know_the_dialect(tlog):
    """The problem the documented way solves (pymavlink's default dialect is ardupilotmega)."""
    r = _run(sys.executable, str(MAVLOGDUMP), str(tlog))
    assert r.returncode == 0, r.stderr
    assert "UNKNOWN_54" in r.stdout


def test_the_documented_way_names_the_project_messages(tlog):
    words = _documented_command()
    assert words[:4] == ["python", "-m", "gcs.tlog", "mavlogdump"]
    r = _run(sys.executable, *words[1:4], *words[4:-1], str(tlog))
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert "UNKNOWN_54" not in out and "UNKNOWN" not in out
    status = [ln for ln in out.splitlines() if ": CUAS_TRIAL_STATUS {" in ln]
    ally = [ln for ln in out.splitlines() if ": CUAS_ALLY_STATE {" in ln]
    assert len(status) >= 5 and len(ally) >= 5 * 5
    ticks = [int(re.search(r"\btick : (\d+)", ln).group(1)) for ln in status]
    assert ticks == sorted(ticks) and ticks[0] >= 1
    assert all(f"{k} : " in status[0] for k in ("outcome", "neutralized", "n_allies", "team_reward"))
    assert all(f"{k} : " in ally[0] for k in ("eo_rad", "reward", "flags"))
    assert any(": CUAS_DETECTIONS {" in ln for ln in out.splitlines())
    assert any(": HEARTBEAT {" in ln for ln in out.splitlines())  # common.xml's as before


def test_mavlogdump_options_pass_through(tlog):
    r = _run(
        sys.executable, "-m", "gcs.tlog", "mavlogdump", "--types", "CUAS_TRIAL_STATUS", "--format", "csv", str(tlog)
    )
    assert r.returncode == 0, r.stderr
    rows = r.stdout.splitlines()
    assert rows[0].startswith("timestamp,CUAS_TRIAL_STATUS.request_id,CUAS_TRIAL_STATUS.tick,")
    assert len(rows) >= 6 and all(row.count(",") == rows[0].count(",") for row in rows[1:])


def test_bad_input_is_one_line(tmp_path):
    for argv, words in (
        (["mavlogdump", str(tmp_path / "missing.tlog")], "missing.tlog: No such file or directory"),
        (["frobnicate"], "unknown command 'frobnicate'"),
        ([], "say what to do"),
        (["dialect-path", "extra"], "takes no arguments"),
    ):
        r = _run(sys.executable, "-m", "gcs.tlog", *argv, cwd=tmp_path)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1 and "Traceback" not in r.stderr, (argv, r.stderr)
        assert lines[0].startswith("python -m gcs.tlog: error: ") and words in lines[0], (argv, lines)
    assert list(tmp_path.iterdir()) == []


def test_dialect_path_is_the_generated_module():
    r = _run(sys.executable, "-m", "gcs.tlog", "dialect-path")
    assert r.returncode == 0, r.stderr
    path = Path(r.stdout.strip())
    assert path.name == "cuas.py" and path.is_file()
    assert "CUAS_TRIAL_STATUS" in path.read_text()
