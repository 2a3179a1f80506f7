"""The ``cuas`` command as a user meets it, run as a real subprocess: bad seeds and mistyped flags
are one line naming the subcommand (exit 2), a failed start leaves no file behind, a reader that
closes stdout early ends the command quietly (exit 141), and Ctrl-C on ``cuas swarm`` is the
same "interrupted", exit 130, as on every other subcommand.
"""

from __future__ import annotations

import argparse
import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gcs.cli import SEED_MAX, seed_type
from tests.gcs.conftest import free_udp_port

ROOT = Path(__file__).resolve().parents[2]
CUAS = Path(sys.executable).with_name("cuas")
COMMAND = [str(CUAS)] if CUAS.is_file() else [sys.executable, "-m", "gcs"]


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def cuas(*args: str, cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([*COMMAND, *args], cwd=cwd, capture_output=True, text=True, timeout=timeout, env=_env())


def popen(*args: str, cwd: Path, **kw) -> subprocess.Popen:
    return subprocess.Popen([*COMMAND, *args], cwd=cwd, text=True, env=_env(), **kw)


def one_line_error(r: subprocess.CompletedProcess, *words: str) -> str:
    """The run failed with exit 2 and exactly one line on stderr holding ``words``; that line."""
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr, r.stderr
    assert len(lines) == 1, r.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def _error_lines(stderr: str) -> list[str]:
    """The error lines of stderr (the GCS also announces what it does: listening, the swarm heard)."""
    return [ln for ln in stderr.splitlines() if "error" in ln.lower()]


# -- item 1: a negative --seed ------------------------------------------------------------------


@pytest.mark.parametrize(
    "argv",
    [
        ["sim", "--seed", "-1"],
        ["eval", "--seed", "-1", "--episodes", "1", "--no-progress"],
        ["swarm", "--seed", "-1", "--lockstep", "--duration", "1"],
        ["train", "--seed", "-1", "--trials", "1", "--link", "inproc", "--out", "run"],
        ["sim", "--seed", "2147483648"],
        ["sim", "--seed", "seven"],
        ["run", "--seed", "-1", "--scenario", "decoy", "--record", "rec"],
        ["demo", "--seed", "-2", "--out", "out"],
        ["gcs", "--seed", "-3", "--record", "rec"],
    ],
)
def test_a_bad_seed_is_one_line_naming_the_subcommand(argv, tmp_path):
    r = cuas(*argv, cwd=tmp_path)
    line = one_line_error(r, f"cuas {argv[0]}: error: argument --seed:", argv[2])
    assert "numpy" not in line
    assert list(tmp_path.iterdir()) == []  # no run directory, no store, no log


def test_seed_type():
    assert seed_type("0") == 0 and seed_type("42") == 42 and seed_type(str(SEED_MAX)) == SEED_MAX
    for bad in ("-1", str(SEED_MAX + 1), "1.5", "x", ""):
        with pytest.raises(argparse.ArgumentTypeError):
            seed_type(bad)


# -- item 2: a failed start leaves no file ------------------------------------------------------


def test_gcs_without_a_swarm_leaves_no_store(tmp_path):
    r = cuas("gcs", "--connect-timeout", "1", "--listen", f"127.0.0.1:{free_udp_port()}", cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    errors = _error_lines(r.stderr)
    assert len(errors) == 1 and errors[0].startswith("cuas gcs: error: ") and "no swarm heard" in errors[0], r.stderr
    assert list(tmp_path.iterdir()) == []  # the default --record runs/ was not created


@pytest.mark.parametrize("sub", ["gcs", "run"])
@pytest.mark.parametrize("value", ["-1", "0", "nan", "x"])
def test_a_connect_timeout_that_is_not_a_positive_duration_is_refused(sub, value, tmp_path):
    r = cuas(sub, "--connect-timeout", value, "--record", "rec", cwd=tmp_path)
    one_line_error(r, f"cuas {sub}: error: argument --connect-timeout:", value)
    assert list(tmp_path.iterdir()) == []


def test_gcs_with_a_negative_seed_leaves_no_store(tmp_path):
    r = cuas(
        "gcs",
        "--seed",
        "-1",
        "--connect-timeout",
        "1",
        "--listen",
        f"127.0.0.1:{free_udp_port()}",
        "--record",
        "store",
        cwd=tmp_path,
    )
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert len(_error_lines(r.stderr)) == 1, r.stderr
    assert list(tmp_path.iterdir()) == []


def _start_swarm(port: int, cwd: Path) -> subprocess.Popen:
    p = popen(
        "swarm",
        "--scenario",
        "decoy",
        "--seed",
        "0",
        "--lockstep",
        "--json",
        "--gcs",
        f"127.0.0.1:{port}",
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    ready, _, _ = select.select([p.stdout], [], [], 60)
    assert ready, "the swarm did not start"
    assert json.loads(p.stdout.readline())["event"] == "ready"
    return p


def _stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        p.send_signal(signal.SIGTERM)
        try:
            p.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            p.kill()
            p.communicate()


def test_an_operator_script_naming_a_missing_drone_leaves_no_store(tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    (work / "op.cuas").write_text("@0 takeover 9\n")
    port = free_udp_port()
    swarm = _start_swarm(port, tmp_path)
    try:
        r = cuas(
            "gcs",
            "--listen",
            f"127.0.0.1:{port}",
            "--scenario",
            "decoy",
            "--script",
            "op.cuas",
            "--connect-timeout",
            "30",
            "--quiet",
            cwd=work,
        )
    finally:
        _stop(swarm)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    errors = _error_lines(r.stderr)
    assert errors == ["cuas gcs: error: op.cuas:1: no drone 9 (this trial has drones 1..5)"], r.stderr
    assert sorted(p.name for p in work.iterdir()) == ["op.cuas"]  # no runs/, no trials.sqlite, no tlog


def test_trials_on_a_missing_store_is_one_line_and_creates_nothing(tmp_path):
    for argv in (["trials", "list"], ["trials", "show", "1"], ["trials", "list", "--record", "nowhere"]):
        r = cuas(*argv, cwd=tmp_path)
        one_line_error(r, "cuas trials: error: no trial store at", "trials.sqlite")
    assert list(tmp_path.iterdir()) == []


# -- item 4: stdout closed by its reader ---------------------------------------------------------


def test_a_reader_closing_stdout_early_ends_the_command_quietly(tmp_path):
    """``cuas track --out - | head -1``: one line read, the pipe closed, then exit 141 and no traceback."""
    det = tmp_path / "det.jsonl"
    scan = {"sensor_id": "gr-1", "sensor_kind": "ground_radar", "sensor_pos": [0, 0], "detections": []}
    det.write_text("".join(json.dumps({"t": float(t), **scan}) + "\n" for t in range(1, 30_001)))
    p = popen(
        "track",
        "--detections",
        str(det),
        "--out",
        "-",
        "--no-allies",
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        first = p.stdout.readline()
        p.stdout.close()  # what head does after its line: ~1 MB of track lines are still to come
        err = p.stderr.read()
        p.wait(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert json.loads(first) == {"t": 1.0, "tracks": []}
    assert p.returncode == 141, err
    assert err == ""  # no BrokenPipeError traceback, no "Exception ignored" at exit


def test_a_reader_closing_stdout_early_through_the_shell(tmp_path):
    """The same through a real shell pipeline with ``head``; the exit status is the pipeline's first."""
    det = tmp_path / "det.jsonl"
    scan = {"sensor_id": "gr-1", "sensor_kind": "ground_radar", "sensor_pos": [0, 0], "detections": []}
    det.write_text("".join(json.dumps({"t": float(t), **scan}) + "\n" for t in range(1, 30_001)))
    cmd = " ".join(f"'{c}'" for c in COMMAND)
    r = subprocess.run(
        [
            "bash",
            "-c",
            f'{cmd} track --detections det.jsonl --out - --no-allies | head -n 1; echo "status ${{PIPESTATUS[0]}}"',
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        env=_env(),
    )
    assert r.stdout.splitlines() == ['{"t": 1.0, "tracks": []}', "status 141"], r.stdout
    assert r.stderr == ""


# -- item 5: Ctrl-C on cuas swarm ---------------------------------------------------------------


@pytest.mark.parametrize("json_lines", [False, True])
def test_ctrl_c_on_swarm_is_interrupted_exit_130(tmp_path, json_lines):
    argv = ["swarm", "--scenario", "default", "--seed", "0", "--speedup", "1", "--gcs", f"127.0.0.1:{free_udp_port()}"]
    p = popen(*argv, *(["--json"] if json_lines else []), cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        ready, _, _ = select.select([p.stdout], [], [], 60)
        assert ready, "the swarm printed nothing"
        line = p.stdout.readline()
        if json_lines:
            assert json.loads(line)["event"] == "ready"
        else:
            assert line.startswith("cuas swarm: default, ") and "sending to 127.0.0.1:" in line, line
        time.sleep(0.3)
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 130, err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1] == "cuas swarm: interrupted", err
    if json_lines:  # stopped cleanly first: the exit counters are still printed
        assert json.loads(out.splitlines()[-1])["event"] == "exit"


# -- item 6: mistyped flags name the subcommand ---------------------------------------------------


@pytest.mark.parametrize(
    "argv, prog",
    [
        (["gcs", "--foo"], "cuas gcs"),
        (["sim", "--foo"], "cuas sim"),
        (["swarm", "--lockstep", "--foo", "bar"], "cuas swarm"),
        (["track", "--detections", "d.jsonl", "--out", "o.jsonl", "--foo"], "cuas track"),
        (["trials", "list", "--foo"], "cuas trials list"),
        (["--foo", "sim"], "cuas sim"),
    ],
)
def test_a_mistyped_flag_names_the_subcommand(argv, prog, tmp_path):
    r = cuas(*argv, cwd=tmp_path)
    extra = " ".join(a for a in argv if a in ("--foo", "bar"))
    assert one_line_error(r) == f"{prog}: error: unrecognized arguments: {extra}"
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "argv, start",
    [
        (["sim", "--episodes", "0"], "cuas sim: error: --episodes"),  # a UserError of the subcommand
        (["eval", "--tactic", "foo"], "cuas eval: error: argument --tactic: invalid choice"),  # argparse
        (["swarm", "--speedup", "0"], "cuas swarm: error: --speedup"),
        (["track", "--out", "o.jsonl"], "cuas track: error: the following arguments are required: --detections"),
        (["trials"], "cuas trials: error: say what to do"),
        (["train", "--trials", "many"], "cuas train: error: argument --trials: invalid int value"),
    ],
)
def test_every_one_line_error_reads_cuas_subcommand_error(argv, start, tmp_path):
    assert one_line_error(cuas(*argv, cwd=tmp_path)).startswith(start)


# -- live training flags ------------------------------------------------------------------------


@pytest.mark.parametrize(
    "argv, words",
    [
        (["run", "--learn", "L", "--policy", "pretrained"], "--policy and --learn"),
        (["run", "--resume"], "--resume: only with --learn DIR"),
        (["run", "--r-h-scale", "2"], "--r-h-scale: only with --learn DIR"),
        (["run", "--learn", "L", "--checkpoint-every", "0"], "--checkpoint-every 0: at least 1"),
        (["run", "--learn", "L", "--resume"], "no such run directory"),
        (["run", "--learn", "L", "--resume", "--r-h-scale", "2"], "--r-h-scale cannot change them"),
        (["gcs", "--learn", "L", "--learn-config", "missing.yaml"], "missing.yaml"),
    ],
)
def test_bad_live_training_flags_are_one_line_and_write_nothing(argv, words, tmp_path):
    r = cuas(*argv, "--record", "rec", cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    errors = _error_lines(r.stderr)
    assert len(errors) == 1 and errors[0].startswith(f"cuas {argv[0]}: error: ") and words in errors[0], r.stderr
    assert list(tmp_path.iterdir()) == []  # no run directory, no store
