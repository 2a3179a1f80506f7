"""``cuas run`` and ``cuas gcs`` in subprocesses, over the real MAVLink link (free ports only)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.gcs.conftest import free_udp_port

ROOT = Path(__file__).resolve().parents[2]


def cuas(*args: str, timeout: float = 120.0, stdin: str | None = None, cwd: Path | None = None):
    return subprocess.run(
        [sys.executable, "-m", "gcs", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        input=stdin,
        cwd=cwd,
        stdin=None if stdin is not None else subprocess.DEVNULL,
    )


def run_json(*args: str, **kw) -> dict:
    r = cuas(*args, "--json", **kw)
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stdout.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stdout  # one JSON object, nothing else on stdout
    return json.loads(lines[0])


@pytest.fixture(scope="module")
def decoy_runs(tmp_path_factory):
    """The decoy attack both ways over the link: the AI alone, then with the operator script."""
    rec = tmp_path_factory.mktemp("runs")
    alone = run_json("run", "--scenario", "decoy", "--tactic", "closest", "--record", str(rec), "--quiet")
    op = run_json(
        "run",
        "--scenario",
        "decoy",
        "--tactic",
        "closest",
        "--script",
        "decoy-operator",
        "--record",
        str(rec),
        "--quiet",
    )
    return rec, alone, op


def test_decoy_ai_alone_is_deceived_and_the_operator_wins(decoy_runs):
    _, alone, op = decoy_runs
    for d in (alone, op):
        assert {"outcome", "ticks", "neutralized", "allies_lost", "interventions"} <= set(d)
        assert d["clock"] == "lockstep"
    assert alone["outcome"] == "defeat" and alone["interventions"] == 0
    assert op["outcome"] == "success" and op["neutralized"] == 3 and op["interventions"] >= 9


def test_records_of_a_run(decoy_runs):
    rec, alone, op = decoy_runs
    for d in (alone, op):
        assert Path(d["png"]).is_file() and Path(d["png"]).stat().st_size > 10_000
        assert Path(d["tlog"]).is_file() and Path(d["record"]) == rec / "trials.sqlite"
    show = run_json("trials", "show", str(op["trial_id"]), "--record", str(rec))
    assert show["trial"]["outcome"] == "success" and show["trial"]["scenario"] == "decoy"
    assert show["trial"]["tlog_path"] == op["tlog"]
    kinds = [i["kind"] for i in show["interventions"]]
    assert kinds[:2] == ["assign", "assign"] and "goto" in kinds and "takeover" in kinds
    samples = show["samples"]
    counts = samples if isinstance(samples, dict) else {}
    flat = json.dumps(samples)
    assert "operator" in flat and "ai" in flat, samples
    if "operator" in counts:
        assert counts["operator"] > 0 and counts["ai"] > 0
    listing = run_json("trials", "list", "--record", str(rec))
    ids = [t["id"] for t in listing["trials"]]
    assert alone["trial_id"] in ids and op["trial_id"] in ids


def test_tlog_is_read_by_mavlogdump(decoy_runs):
    _, alone, _ = decoy_runs
    tool = shutil.which("mavlogdump.py") or str(Path(sys.executable).with_name("mavlogdump.py"))
    if not Path(tool).exists():
        pytest.skip("mavlogdump.py not installed")
    r = subprocess.run(
        [sys.executable, tool, "--types", "SET_POSITION_TARGET_LOCAL_NED,LOCAL_POSITION_NED,HEARTBEAT", alone["tlog"]],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    setpoints = [ln for ln in lines if "SET_POSITION_TARGET_LOCAL_NED" in ln]
    positions = [ln for ln in lines if "LOCAL_POSITION_NED" in ln and "TARGET" not in ln]
    assert len(setpoints) >= 5 * alone["ticks"] * 0.9  # 5 allies a tick
    assert len(positions) >= 5 * alone["ticks"] * 0.9
    assert any("HEARTBEAT" in ln for ln in lines)


def test_cuas_gcs_with_a_swarm_and_a_third_party_adsb_client(tmp_path):
    """``cuas swarm --lockstep`` + ``cuas gcs --mirror``: a pymavlink client sees the tracks as ADSB_VEHICLE."""
    from pymavlink import mavutil

    gcs_port, mirror_port = free_udp_port(), free_udp_port()
    client = mavutil.mavlink_connection(f"udpin:127.0.0.1:{mirror_port}", source_system=254)
    swarm = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "gcs",
            "swarm",
            "--scenario",
            "decoy",
            "--lockstep",
            "--gcs",
            f"127.0.0.1:{gcs_port}",
            "--duration",
            "110",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        stdin=subprocess.DEVNULL,
    )
    try:
        gcs = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "gcs",
                "gcs",
                "--scenario",
                "decoy",
                "--listen",
                f"127.0.0.1:{gcs_port}",
                "--mirror",
                f"127.0.0.1:{mirror_port}",
                "--max-ticks",
                "60",
                "--record",
                str(tmp_path / "runs"),
                "--json",
                "--quiet",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            stdin=subprocess.DEVNULL,
        )
        seen = []
        deadline = time.monotonic() + 100
        while time.monotonic() < deadline and gcs.poll() is None:
            m = client.recv_match(type=["ADSB_VEHICLE", "HEARTBEAT"], blocking=True, timeout=0.5)
            if m is not None:
                seen.append(m)
        out, err = gcs.communicate(timeout=60)
    finally:
        swarm.terminate()
        swarm.wait(10)
        client.close()
    assert gcs.returncode == 0, err
    res = json.loads(out.strip().splitlines()[-1])
    assert res["outcome"] == "stopped" and res["ticks"] == 60 and res["clock"] == "lockstep"
    adsb = [m for m in seen if m.get_type() == "ADSB_VEHICLE"]
    assert adsb, f"no ADSB_VEHICLE among {len(seen)} messages"
    assert all(m.callsign.startswith("T") and m.get_srcSystem() == 255 for m in adsb)
    assert any(m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 255 for m in seen)


def test_real_time_run_with_piped_console(tmp_path):
    """``--console`` with piped stdin: a bad line is answered with one line of help, good ones applied."""
    cmds = "fly away\nstatus\ntakeover 1\nvel 2 0.5 90\nfire 9 emp\nquit\n"
    r = cuas(
        "run",
        "--scenario",
        "decoy",
        "--console",
        "--speedup",
        "10",
        "--max-ticks",
        "40",
        "--record",
        str(tmp_path / "runs"),
        "--json",
        "--quiet",
        stdin=cmds,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert res["clock"] == "realtime"
    assert res["outcome"] == "aborted" and res["interventions"] == 3  # takeover, vel, quit
    assert "? unknown command 'fly'" in r.stderr and "no drone 9" in r.stderr
    assert (
        "tick 1 " in r.stderr and "  D1 " in r.stderr and "  D5 " in r.stderr
    )  # the status reply (stderr with --json)


def test_real_time_at_speedup_1_says_nothing_of_a_silent_swarm(tmp_path):
    """A swarm ticking once a second is not silent: no "no tick from the swarm", no clock restart."""
    import subprocess
    import sys

    p = subprocess.Popen(
        [sys.executable, "-m", "gcs", "run", "--scenario", "decoy", "--console", "--max-ticks", "7", "--no-record"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        out, err = p.communicate("status\n", timeout=90)  # stdin stays open until the end: the console lives
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, err
    assert "stopped after 7 ticks" in out + err
    assert "no tick from the swarm" not in err and "restarted" not in err, err


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["run", "--policy", "/nonexistent/policy.pt"], "--policy"),
        (["run", "--script", "no-such-script"], "no script"),
        (["run", "--episodes", "0"], "--episodes"),
        (["run", "--viz-truth"], "--viz-truth"),
        (["gcs", "--viz-truth"], "--viz-truth"),
        (["run", "--tactic", "nearest"], "--tactic"),
        (["gcs", "--listen", "nowhere"], "--listen"),
        (["run", "--scenario", "no-such-scenario"], "no-such-scenario"),
    ],
)
def test_bad_flags_are_one_line_errors(argv, needle, tmp_path):
    r = cuas(*argv, "--record", str(tmp_path / "runs"), timeout=60)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in r.stderr, r.stderr


def test_gcs_without_a_swarm_is_a_one_line_error(tmp_path):
    r = cuas(
        "gcs",
        "--listen",
        f"127.0.0.1:{free_udp_port()}",
        "--connect-timeout",
        "1",
        "--record",
        str(tmp_path / "runs"),
        timeout=60,
    )
    assert r.returncode == 2
    assert "no swarm heard" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.slow
def test_decoy_over_several_seeds(tmp_path):
    """The AI alone is deceived on every seed; the operator script wins most of them."""
    alone = run_json("run", "--scenario", "decoy", "--episodes", "5", "--record", str(tmp_path), "--quiet", timeout=600)
    op = run_json(
        "run",
        "--scenario",
        "decoy",
        "--script",
        "decoy-operator",
        "--episodes",
        "5",
        "--record",
        str(tmp_path),
        "--quiet",
        timeout=1200,
    )
    assert alone["outcomes"].count("defeat") == 5
    assert op["outcomes"].count("success") >= 3


@pytest.mark.slow
def test_run_with_viewer(tmp_path):
    pytest.importorskip("meshcat")
    r = cuas(
        "run",
        "--scenario",
        "decoy",
        "--viz",
        "--speedup",
        "20",
        "--max-ticks",
        "10",
        "--record",
        str(tmp_path),
        "--quiet",
        timeout=180,
    )
    assert r.returncode == 0, r.stderr
    assert "viewer: http" in r.stderr


@pytest.mark.slow
def test_demo_prints_both_outcomes(tmp_path):
    r = cuas("demo", "--out", str(tmp_path / "demo-out"), timeout=600)
    assert r.returncode == 0, r.stderr
    assert "AI alone" in r.stdout and "operator in the loop" in r.stdout
    assert "the closest-enemy tactic alone is deceived; the operator defeats the attack." in r.stdout
    assert len(list((tmp_path / "demo-out" / "plots").glob("*.png"))) == 2
    assert len(list((tmp_path / "demo-out" / "tlogs").glob("*.tlog"))) == 2
