"""Starting the swarm for the ground station: ``cuas swarm`` as a child process, and the links.

``SwarmProcess`` is the one launcher of a ``cuas swarm`` subprocess (``cuas run``, ``cuas demo``,
the benchmarks, headless training); on Linux it is sent SIGTERM when this process dies, even by
SIGKILL. ``SwarmLink`` is a lockstep swarm and the ``MavlinkLink`` to it for headless runs
(``--link mavlink``), and ``make_link`` the link named by ``--link``: the ground station's layer
hands it to the learner, the evaluations and the experiments (``policies`` never builds a
MAVLink link itself).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path

from gcs.link.mavlink import MavlinkLink
from sim_vehicles.errors import UserError
from sim_vehicles.inproc import InprocLink
from sim_vehicles.protocol import codec
from sim_vehicles.scenario import Scenario
from sim_vehicles.ticks import Link, TickData
from sim_vehicles.world import AllyActions

LINKS = ("mavlink", "inproc")


# run in the child before the real command: SIGTERM to it when its parent dies (Linux), even by SIGKILL;
# the parent gone already (it died between fork and prctl): exit at once. Kept across exec.
_DIE_WITH_PARENT = (
    "import ctypes, os, signal, sys\n"
    "ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM), 0, 0, 0)\n"  # 1: PR_SET_PDEATHSIG
    "sys.exit(1) if os.getppid() != int(sys.argv[1]) else os.execv(sys.argv[2], sys.argv[2:])\n"
)


def dies_with_parent(cmd: list[str]) -> list[str]:
    """``cmd`` run so that it gets SIGTERM when this process dies (Linux, started from the main thread:
    the kernel signals when the *thread* that started it ends); elsewhere ``cmd`` unchanged."""
    if not sys.platform.startswith("linux") or threading.current_thread() is not threading.main_thread():
        return cmd
    return [sys.executable, "-c", _DIE_WITH_PARENT, str(os.getpid()), *cmd]


class SwarmProcess:
    """``cuas swarm`` as a child process sending to the station's port (lockstep unless ``speedup``);
    stopped on ``close``. Its output is kept for ``failed``."""

    def __init__(
        self,
        scenario: str,
        seed: int,
        port: int,
        *,
        speedup: float | None = None,
        key_file: str | None = None,
        log_dir: Path | None = None,
        extra: Sequence[str] = (),
    ) -> None:
        cmd = [
            sys.executable,
            "-m",
            "gcs",
            "swarm",
            "--scenario",
            scenario,
            "--seed",
            str(seed),
            "--gcs",
            f"127.0.0.1:{port}",
        ]
        cmd += ["--lockstep"] if speedup is None else ["--speedup", f"{speedup:g}"]
        if key_file:
            cmd += ["--signing-key", key_file]
        cmd += list(extra)
        # its output goes to a temporary file, copied to LOG_DIR/swarm.log at close once a trial was
        # recorded there (a start that fails leaves no files behind)
        self.log = tempfile.TemporaryFile(mode="w+")
        self.log_dir = log_dir
        self.proc = subprocess.Popen(
            dies_with_parent(cmd), stdin=subprocess.DEVNULL, stdout=self.log, stderr=subprocess.STDOUT
        )

    def failed(self) -> str | None:
        """None while it runs; else why it stopped (its last line of output)."""
        if self.proc.poll() is None:
            return None
        self.log.flush()
        self.log.seek(0)
        lines = [ln.strip() for ln in self.log.read().splitlines() if ln.strip()]
        return f"exit {self.proc.returncode}" + (f": {lines[-1]}" if lines else "")

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
        try:
            if self.log_dir is not None and (self.log_dir / "trials.sqlite").exists():
                self.log.flush()
                self.log.seek(0)
                (self.log_dir / "swarm.log").write_text(self.log.read())
        except OSError:
            pass  # the swarm's log is a help, never a reason to lose the outcome
        self.log.close()


def wait_for_swarm(link, swarm: SwarmProcess, timeout_s: float) -> None:
    """Until the swarm's clock is heard; a swarm that dies first is a one-line error."""
    deadline = time.monotonic() + timeout_s
    while True:
        v = link.vehicles.get(codec.CLOCK_SYSID)
        if v is not None and v.addr is not None:
            return
        why = swarm.failed()
        if why is not None:
            raise UserError(f"the swarm stopped before the trial started ({why})")
        if time.monotonic() >= deadline:
            raise UserError(f"the swarm did not start within {timeout_s:g} s")
        link.pump(0.1)


class SwarmLink:
    """``--link mavlink`` for headless runs: a lockstep ``cuas swarm`` subprocess and the GCS's
    ``MavlinkLink`` to it on a free local port; ``close`` stops both."""

    def __init__(self, scenario_ref: str) -> None:
        self.link = MavlinkLink(scenario_ref, listen=("127.0.0.1", 0), quiet=True)
        self.scenario = self.link.scenario
        self.swarm: SwarmProcess | None = SwarmProcess(scenario_ref, 0, self.link.address[1])

    def reset(self, seed: int | None) -> TickData:
        return self.link.reset(seed)

    def step(self, commands: AllyActions) -> TickData:
        return self.link.step(commands)

    def close(self) -> None:
        if self.swarm is not None:
            self.swarm.close()
            self.swarm = None
        self.link.close()


def make_link(kind: str, scenario: Scenario | str) -> Link:
    """The link named by ``--link``: ``inproc`` drives a world in this process, ``mavlink`` starts a
    lockstep ``cuas swarm`` subprocess (pass the scenario's name or YAML path: the swarm loads it)."""
    if kind == "inproc":
        return InprocLink(scenario)
    if kind == "mavlink":
        if not isinstance(scenario, str):
            raise UserError("--link mavlink needs the scenario as a name or a YAML file (the swarm loads it)")
        if len(scenario.encode()) > 64:
            raise UserError(
                f"--link mavlink: the scenario reference {scenario!r} is longer than the 64 bytes "
                "the clock message carries; use a shorter path"
            )
        return SwarmLink(scenario)
    raise UserError(f"--link {kind!r}: not one of {', '.join(LINKS)}")
