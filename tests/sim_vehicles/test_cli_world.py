"""Smoke tests of the world's subcommands, run as a user would (a subprocess)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


def cuas(*args):
    return subprocess.run([sys.executable, "-m", "gcs", *args], capture_output=True, text=True, timeout=300)


def test_sim_json_and_plot(tmp_path):
    png = tmp_path / "t.png"
    proc = cuas("sim", "--scenario", "default", "--seed", "0", "--plot", str(png), "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["outcome"] in ("success", "defeat", "timeout") and out["ticks"] > 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_sim_baselines_give_a_scale():
    rnd = json.loads(cuas("sim", "--policy", "random", "--episodes", "30", "--json").stdout)
    pur = json.loads(cuas("sim", "--policy", "pursuit", "--episodes", "30", "--json").stdout)
    assert rnd["success_rate"] <= 0.15
    assert pur["success_rate"] >= 0.75


def test_bench_world_json():
    proc = cuas("bench", "world", "--quick", "--json")
    assert proc.returncode == 0, proc.stderr
    figures = json.loads(proc.stdout)
    assert figures["world_ticks_per_s_5v3"] > 0 and figures["world_ticks_per_s_50v100"] > 0
    # every benchmark carries the machine's own speed, to compare runs across machines
    assert 0 < figures["calib_numpy_small_op_us"] and 0 < figures["calib_python_loop_ns"]


@pytest.mark.timing
def test_bench_world_calibration_is_of_a_working_machine():
    figures = json.loads(cuas("bench", "world", "--quick", "--json").stdout)
    assert figures["calib_numpy_small_op_us"] < 100 and figures["calib_python_loop_ns"] < 10_000


def test_bad_arguments_exit_2():
    proc = cuas("sim", "--episodes", "0")
    assert proc.returncode == 2 and "--episodes" in proc.stderr and "Traceback" not in proc.stderr
    proc = cuas("sim", "--policy", "nosuch")
    assert proc.returncode == 2 and proc.stderr.count("\n") <= 2
