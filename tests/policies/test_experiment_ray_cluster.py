"""``cuas experiment --ray ADDRESS`` on a real two-node Ray cluster on this machine, whose worker node dies mid-sweep.

The cluster: a head node and a worker node started with the venv's ``ray start`` (one CPU each, each with
its own short temporary directory). The sweep (the ``smoke`` profile, whatever it holds) runs through the
CLI against the head's address; once a job result is on disk and a job runs on the worker node, that
node's raylet and every process under it are SIGKILLed. The sweep must still finish with every planned
job's result exactly once (Ray retries the tasks of a dead node: ``RayExecutor``'s ``max_retries``), whole
checkpoints in the run directories, and the same numbers as an inline (``--workers 0``) sweep.

Teardown kills this cluster's processes by id (those naming its temporary directories, and their
descendants): ``ray stop`` would stop every Ray instance on the machine, not only this one.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.integration]

pytest.importorskip("ray", reason="ray is not installed (pip install 'hitl-cuas[ray]')")
psutil = pytest.importorskip("psutil", reason="psutil (a dependency of ray) is not installed")

from policies import experiment as E  # noqa: E402
from policies import experiment_plan as EP  # noqa: E402
from policies.jobs import InlineExecutor  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
RAY_CLI = Path(sys.executable).with_name("ray")
TASK_TITLE = "ray::_run_job_safe"  # a Ray worker's process title while it runs a job
# this test runs on whatever work tree it is in: a sweep that refuses a dirty tree is told to go on
# the numbers of a job's result that do not depend on where or how fast it ran
PLACE_AND_TIME = {"elapsed_s", "cpu_s", "host", "pid", "train_wall_s"}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def ray_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_")}
    env["RAY_USAGE_STATS_ENABLED"] = "0"
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")  # the workers import this tree
    return env


def cmdline(p) -> str:
    try:
        return " ".join(p.cmdline())
    except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
        return ""


def with_descendants(procs) -> list:
    out = {}
    for p in procs:
        out[p.pid] = p
        try:
            out.update((c.pid, c) for c in p.children(recursive=True))
        except psutil.NoSuchProcess:
            pass
    return list(out.values())


def kill_all(procs, timeout: float = 15.0) -> list:
    """SIGKILL every process of ``procs``; the ones still alive after ``timeout`` seconds."""
    for p in procs:
        try:
            p.kill()
        except psutil.NoSuchProcess:
            pass
    _, alive = psutil.wait_procs(procs, timeout=timeout)
    return alive


class Cluster:
    """Two Ray nodes on this machine, one CPU each; every process of it is found by its temporary directory."""

    def __init__(self) -> None:
        self.port = free_port()
        self.address = f"127.0.0.1:{self.port}"
        # Ray's socket paths (DIR/session_<date>_<pid>/sockets/plasma_store) must stay under ~107 characters
        self.head_dir = tempfile.mkdtemp(prefix="r")
        self.worker_dir = tempfile.mkdtemp(prefix="r")
        self.env = ray_env()
        self.log: list[str] = []

    def ray(self, *args: str, timeout: float = 90.0) -> subprocess.CompletedProcess:
        proc = subprocess.run(
            [str(RAY_CLI), *args], capture_output=True, text=True, timeout=timeout, env=self.env, cwd=ROOT
        )
        self.log.append(f"$ ray {' '.join(args)} -> {proc.returncode}\n{proc.stdout[-2000:]}{proc.stderr[-2000:]}")
        return proc

    def start(self) -> None:
        common = ["--num-cpus", "1", "--disable-usage-stats", "--node-ip-address", "127.0.0.1"]
        head = self.ray(
            "start", "--head", "--port", str(self.port), "--include-dashboard=false", "--temp-dir", self.head_dir,
            *common,
        )  # fmt: skip
        assert head.returncode == 0, self.log[-1]
        worker = self.ray("start", "--address", self.address, "--temp-dir", self.worker_dir, *common)
        assert worker.returncode == 0, self.log[-1]
        deadline = time.monotonic() + 60.0
        while True:  # both nodes registered: 2 CPUs in the cluster
            status = self.ray("status", "--address", self.address, timeout=30.0)
            if status.returncode == 0 and "/2.0 CPU" in status.stdout:
                return
            assert time.monotonic() < deadline, "the two Ray nodes did not register within 60 s:\n" + self.log[-1]
            time.sleep(1.0)

    def raylet(self, temp_dir: str):
        for p in psutil.process_iter():
            if f"--raylet_socket_name={temp_dir}/" in cmdline(p):
                return p
        return None

    def worker_node_tasks(self) -> list:
        """The worker node's processes that run a job now."""
        raylet = self.raylet(self.worker_dir)
        if raylet is None:
            return []
        return [p for p in with_descendants([raylet]) if cmdline(p).startswith(TASK_TITLE)]

    def kill_worker_node(self) -> list[int]:
        """SIGKILL the worker node's raylet and every process under it (its workers, its agents)."""
        raylet = self.raylet(self.worker_dir)
        assert raylet is not None, "the worker node's raylet is gone already"
        procs = with_descendants([raylet])
        assert not kill_all(procs, timeout=15.0), "the worker node's processes survived SIGKILL"
        return [p.pid for p in procs]

    def driver_logs(self) -> list[Path]:
        return sorted(Path(self.head_dir).glob("session_*/logs/python-core-driver-*.log"))

    def processes(self) -> list:
        dirs = (self.head_dir + "/", self.worker_dir + "/")
        return with_descendants([p for p in psutil.process_iter() if any(d in cmdline(p) for d in dirs)])

    def stop(self) -> None:
        try:
            alive = kill_all(self.processes(), timeout=20.0)
            assert not alive, f"Ray processes survived SIGKILL: {[p.pid for p in alive]}"
        finally:
            shutil.rmtree(self.head_dir, ignore_errors=True)
            shutil.rmtree(self.worker_dir, ignore_errors=True)


@pytest.fixture
def cluster():
    if not RAY_CLI.exists():
        pytest.skip(f"no ray CLI next to {sys.executable}")
    c = Cluster()
    try:
        c.start()
        yield c
    finally:
        c.stop()


def run_dir_is_whole(run: Path, profile) -> None:
    """Every checkpoint of a training run on disk and loadable; one metrics row per trial, none twice."""
    from policies import checkpoint

    names = sorted(p.name for p in (run / "checkpoints").glob("trial_*.pt"))
    assert names == [f"trial_{k:06d}.pt" for k in profile.checkpoint_trials()], run
    for name in names:
        assert checkpoint.read(run / "checkpoints" / name)["trials_done"] == int(name[6:12])
    assert checkpoint.read(run / "last.pt")["trials_done"] == profile.trials
    trials = [json.loads(line)["trial"] for line in (run / "metrics.jsonl").read_text().splitlines() if line.strip()]
    assert trials == list(range(1, profile.trials + 1)), run
    assert not list(run.rglob(".*.tmp*")), "a temporary file of an atomic write was left behind"


def numbers(res: dict) -> dict:
    return {k: v for k, v in res.items() if k not in PLACE_AND_TIME}


def test_sweep_survives_a_dead_worker_node(cluster, tmp_path):
    profile = EP.get_profile("smoke")
    out = tmp_path / "ray"
    jobs = EP.plan(profile, out)
    keys = sorted(j["key"] for j in jobs)
    assert len(keys) == len(set(keys))
    # the reference: the same sweep in this process (first: it also fills numba's disk cache of the kernels,
    # which the Ray workers of this tree read instead of compiling them each)
    t1 = time.monotonic()
    inline = tmp_path / "inline"
    ref = E.run_sweep(profile, inline, InlineExecutor(), stream=None, allow_dirty=True)  # a developer's tree
    inline_s = time.monotonic() - t1
    assert ref["complete"]
    log_path = tmp_path / "sweep.log"
    t0 = time.monotonic()
    with open(log_path, "w") as log:
        cli = ["-m", "gcs", "experiment", "--profile", "smoke", "--out", str(out), "--ray", cluster.address]
        cli += ["--allow-dirty"]
        sweep = subprocess.Popen(
            [sys.executable, *cli], stdout=log, stderr=subprocess.STDOUT, cwd=ROOT, env=cluster.env
        )
    killed: list[int] = []
    try:
        deadline = time.monotonic() + 120.0
        while not killed:
            assert sweep.poll() is None, f"the sweep ended before the worker node died:\n{log_path.read_text()}"
            assert time.monotonic() < deadline, f"no job ran on the worker node within 120 s:\n{log_path.read_text()}"
            results_so_far = list((out / "jobs").glob("*.json")) if (out / "jobs").is_dir() else []
            running = cluster.worker_node_tasks()
            if results_so_far and running:
                done_before = {p.stem for p in results_so_far}
                running_pids = {p.pid for p in running}
                killed = cluster.kill_worker_node()
                assert running_pids <= set(killed)
                kill_s = time.monotonic() - t0
            else:
                time.sleep(0.05)
        rc = sweep.wait(timeout=150.0)
    finally:
        if sweep.poll() is None:
            sweep.kill()
            sweep.wait(timeout=30.0)
    sweep_s = time.monotonic() - t0
    text = log_path.read_text()
    assert rc == 0, text
    assert len(done_before) < len(jobs), "every job was done before the worker node died"
    # the driver's core log (on the head node): the job running there failed with the node and was resubmitted
    driver_logs = "".join(p.read_text(errors="replace") for p in cluster.driver_logs())
    assert "NODE_DIED" in driver_logs and "resubmit" in driver_logs, "no task of the dead node was retried"

    # complete, every planned job's result exactly once, nothing failed
    figures = json.loads((out / "results.json").read_text())
    assert figures["complete"] and not figures["failed"], figures["failed"]
    assert figures["time"]["executor"] == "ray" and figures["time"]["slots"] == 2  # the sweep saw both nodes
    assert sorted(p.stem for p in (out / "jobs").glob("*.json")) == keys
    assert not list((out / "jobs").glob(".*")), "a temporary result file was left behind"
    sessions = [json.loads(line) for line in (out / "sessions.jsonl").read_text().splitlines()]
    assert len(sessions) == 1 and sessions[0]["jobs_run"] == keys and sessions[0]["failed"] == []
    results = {k: json.loads((out / "jobs" / f"{k}.json").read_text()) for k in keys}
    # a job the killed worker finished before it died keeps that result; the job it was running has another
    assert all(k in done_before for k, r in results.items() if r["pid"] in running_pids)
    for j in jobs:
        if j["kind"] == "train":
            run_dir_is_whole(Path(j["run_dir"]), profile)
            assert results[j["key"]]["checkpoints"] == [f"trial_{k:06d}.pt" for k in profile.checkpoint_trials()]

    # the same numbers as the same sweep in this process
    for k in keys:
        assert numbers(results[k]) == numbers(json.loads((inline / "jobs" / f"{k}.json").read_text())), k
    assert figures.get("curves") == json.loads(json.dumps(ref.get("curves")))
    print(
        f"\ncluster up; worker node killed {kill_s:.1f} s into the sweep ({len(done_before)}/{len(jobs)} results on disk, "
        f"{len(killed)} processes); sweep {sweep_s:.1f} s; inline sweep {inline_s:.1f} s"
    )
