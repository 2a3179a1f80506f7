"""Every process ``cuas run`` starts ends with it, whatever signal ends it.

SIGTERM takes Ctrl-C's clean path (the trial in play recorded as ``aborted``, exit code 143); a
SIGKILL cannot be cleaned up after, but the swarm and the viewer's server still end (the kernel's
parent-death signal, EOF on the server's stdin). Processes are found through /proc only: the
children of every thread (``/proc/PID/task/*/children``), their state, their listening sockets.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gcs.store import DB_NAME, TrialStore

pytestmark = pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc")


# -- processes and sockets from /proc ------------------------------------------------------------


def children(pid: int) -> set[int]:
    kids: set[int] = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            kids.update(int(k) for k in (task / "children").read_text().split())
        except OSError:
            pass
    return kids


def descendants(pid: int) -> set[int]:
    found: set[int] = set()
    todo = [pid]
    while todo:
        for kid in children(todo.pop()):
            if kid not in found:
                found.add(kid)
                todo.append(kid)
    return found


def alive(pid: int) -> bool:
    """Running (a zombie is dead, only not yet reaped by its parent)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] not in ("Z", "X")


def cmdline(pid: int) -> list[str]:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().decode("utf-8", "replace").split("\0")
    except OSError:
        return []


def _socket_inodes(pid: int) -> set[str]:
    inodes = set()
    try:
        fds = list(Path(f"/proc/{pid}/fd").iterdir())
    except OSError:
        return inodes
    for fd in fds:
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    return inodes


def _addr(hex_addr: str) -> str:
    """/proc/net/tcp{,6}'s little-endian hex address as text."""
    import ipaddress

    raw = bytes.fromhex(hex_addr)
    if len(raw) == 4:
        return str(ipaddress.IPv4Address(raw[::-1]))
    words = b"".join(raw[i : i + 4][::-1] for i in range(0, 16, 4))
    return str(ipaddress.IPv6Address(words))


def listening(pids: set[int]) -> list[tuple[int, str, int]]:
    """(pid, address, port) of every TCP socket in LISTEN state held by one of ``pids``."""
    owner = {inode: pid for pid in pids for inode in _socket_inodes(pid)}
    out = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            f = line.split()
            if f[3] != "0A":  # LISTEN
                continue
            inode = f[9]
            if inode in owner:
                addr, port = f[1].split(":")
                out.append((owner[inode], _addr(addr), int(port, 16)))
    return out


def is_loopback(addr: str) -> bool:
    import ipaddress

    ip = ipaddress.ip_address(addr)
    return ip.is_loopback or (ip.version == 6 and ip.ipv4_mapped is not None and ip.ipv4_mapped.is_loopback)


def wait_until(cond, timeout_s: float, step_s: float = 0.1) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(step_s)
    return bool(cond())


def end_leftovers(pids: set[int]) -> None:
    """A failing test must not leave its own processes behind: SIGKILL each by its pid (if that pid
    is still one of ours: a swarm, a viewer's server, or the wrapper that starts a swarm)."""
    for pid in pids:
        line = " ".join(cmdline(pid))
        if alive(pid) and ("gcs" in line or "meshcat" in line or "PDEATHSIG" in line or "prctl" in line):
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass


# -- cuas run under signals ----------------------------------------------------------------------


def is_viewer_server(pid: int) -> bool:
    line = " ".join(cmdline(pid))
    return "gcs.viewer" in line or "meshcat.servers" in line


def _start(record: Path, *extra: str) -> subprocess.Popen:
    cmd = [
        sys.executable,
        "-m",
        "gcs",
        "run",
        "--scenario",
        "decoy",
        "--seed",
        "0",
        "--max-ticks",
        "100000",
        "--record",
        str(record),
        "--quiet",
        *extra,
    ]
    # a session of its own: the signal goes to this one process, as from a service manager or `kill PID`
    return subprocess.Popen(
        cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    )


def _running_trial(
    proc: subprocess.Popen, record: Path, viz: bool, seen: set[int], timeout_s: float = 25.0
) -> set[int]:
    """Wait until the trial is in play (its record begun) with the swarm (and the viewer's server) up.

    ``seen`` collects every descendant met on the way (for the clean-up of a failed test)."""

    def ready() -> bool:
        if proc.poll() is not None:
            return True
        kids = descendants(proc.pid)
        seen.update(kids)
        swarm = any("swarm" in cmdline(k) for k in kids)
        server = any(is_viewer_server(k) for k in kids)
        if not (swarm and (server or not viz) and (record / DB_NAME).exists()):
            return False
        try:
            return len(TrialStore(record, create=False).trials()) >= 1
        except Exception:  # the store's file is there but its tables not yet
            return False

    assert wait_until(ready, timeout_s, 0.2), "cuas run did not start its trial"
    assert proc.poll() is None, f"cuas run ended early ({proc.returncode}): {proc.communicate()[1][-600:]}"
    time.sleep(0.5)  # a few ticks in play
    kids = descendants(proc.pid)
    seen.update(kids)
    return kids


@pytest.mark.parametrize("viz", [True, False], ids=["viz", "no-viz"])
def test_sigterm_ends_everything_and_keeps_the_record(tmp_path, viz):
    record = tmp_path / "rec"
    extra = ["--viz"] if viz else ["--speedup", "1"]  # real time either way: the trial stays in play
    proc = _start(record, *extra)
    kids: set[int] = set()
    seen: set[int] = set()
    try:
        kids = _running_trial(proc, record, viz, seen)
        names = [" ".join(cmdline(k)) for k in kids]
        assert any("swarm" in n for n in names), names
        if viz:
            assert any(is_viewer_server(k) for k in kids), names
            socks = listening(kids | {proc.pid})
            assert socks, "the viewer listens on nothing"
            assert all(is_loopback(addr) for _, addr, _ in socks), f"listening beyond loopback: {socks}"
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=25)
        assert proc.returncode == 143, (proc.returncode, err[-800:])
        assert "terminated (SIGTERM)" in err
        assert "Traceback" not in err, err[-1500:]
        left = {k for k in kids if alive(k)}
        assert wait_until(lambda: not {k for k in kids if alive(k)}, 5.0), (
            f"still alive after cuas run ended: {[(k, cmdline(k)) for k in left if alive(k)]}"
        )
        trials = TrialStore(record, create=False).trials()
        assert [t.outcome for t in trials] == ["aborted"], trials
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        end_leftovers(kids | seen)


def test_sigkill_still_ends_the_swarm_and_the_viewer(tmp_path):
    record = tmp_path / "rec"
    proc = _start(record, "--viz")
    kids: set[int] = set()
    seen: set[int] = set()
    try:
        kids = _running_trial(proc, record, True, seen)
        assert len(kids) >= 2, [cmdline(k) for k in kids]
        proc.kill()
        proc.wait(10)
        assert wait_until(lambda: not {k for k in kids if alive(k)}, 10.0), (
            f"outlived a killed cuas run: {[(k, cmdline(k)) for k in kids if alive(k)]}"
        )
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        end_leftovers(kids | seen)


def test_sigterm_handler_is_ctrl_c_in_process():
    """``sigterm_as_interrupt``: SIGTERM raises Terminated (a KeyboardInterrupt) once; then restored."""
    from gcs.cli.signals import Terminated, sigterm_as_interrupt

    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt) as info:
        with sigterm_as_interrupt():
            with sigterm_as_interrupt():  # nested: the outer one owns the handler
                assert signal.getsignal(signal.SIGTERM) not in (signal.SIG_DFL, before)  # never kill pytest
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(2.0)  # the handler runs at once: this sleep is cut short
    assert isinstance(info.value, Terminated) and info.value.exit_code == 143
    assert signal.getsignal(signal.SIGTERM) == before

    seen = []
    with sigterm_as_interrupt():
        assert signal.getsignal(signal.SIGTERM) not in (signal.SIG_DFL, before)
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(2.0)
        except Terminated:
            seen.append("first")
            os.kill(os.getpid(), signal.SIGTERM)  # a second one while unwinding: ignored
            time.sleep(0.05)
            seen.append("second ignored")
    assert seen == ["first", "second ignored"]
    assert signal.getsignal(signal.SIGTERM) == before
