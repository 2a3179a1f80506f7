"""The lossy-link proxy (``gcs.faults``) on its own: the faults it applies, both ways, seeded, bounded."""

from __future__ import annotations

import json
import socket
import struct
import subprocess
import sys
import threading
import time

import pytest

from gcs.faults import DOWN, UP, FaultConfig, LossyProxy, parse_addr

N = 2000
SEQ = struct.Struct("<Id")  # sequence number, send time


class Echo:
    """A loopback UDP server that records what arrives and echoes it back (numbered anew)."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.addr = self.sock.getsockname()
        self.got: list[int] = []
        self.peers: set = set()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            except OSError:
                return
            seq, _ = SEQ.unpack_from(data)
            self.got.append(seq)
            self.peers.add(addr)
            self.sock.sendto(SEQ.pack(seq, time.monotonic()) + data[SEQ.size :], addr)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2.0)
        self.sock.close()


def _client() -> socket.socket:
    c = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    c.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
    c.bind(("127.0.0.1", 0))
    c.settimeout(0.05)
    return c


def _run(cfg: FaultConfig, n: int = N, pace_every: int = 50) -> tuple[list[int], list[int], dict, float]:
    """Send n numbered datagrams through a proxy to an echo server; returns what each end saw."""
    echo = Echo()
    proxy = LossyProxy(echo.addr, cfg, duration_s=30.0).start()
    c = _client()
    back: list[int] = []
    t0 = time.monotonic()
    try:
        for i in range(n):
            c.sendto(SEQ.pack(i, time.monotonic()) + b"x" * 40, proxy.listen)
            if i % pace_every == pace_every - 1:
                time.sleep(0.002)  # stay well below the socket buffers
        quiet = 0.3 + 2 * (cfg.delay_ms + cfg.jitter_ms + cfg.reorder_hold_ms) / 1000.0
        last = time.monotonic()
        deadline = last + 15.0
        while time.monotonic() < deadline and time.monotonic() - last < quiet:
            try:
                data, _ = c.recvfrom(65535)
            except TimeoutError:
                continue
            back.append(SEQ.unpack_from(data)[0])
            last = time.monotonic()
        proxy.close(flush=True)
        return list(echo.got), back, proxy.stats(), time.monotonic() - t0
    finally:
        proxy.close()
        c.close()
        echo.close()


def _inversions(seq: list[int]) -> int:
    """Datagrams that arrived after a later-numbered one (a simple reordering count)."""
    best = -1
    inv = 0
    for s in seq:
        if s < best:
            inv += 1
        best = max(best, s)
    return inv


def test_clean_proxy_passes_everything_in_order_both_ways():
    up, down, st, elapsed = _run(FaultConfig(), n=500)
    assert up == list(range(500))
    assert sorted(down) == list(range(500))
    assert st[UP]["dropped"] == st[DOWN]["dropped"] == 0
    assert st[UP]["delivered"] == st[DOWN]["delivered"] == 500
    assert elapsed < 10.0


@pytest.mark.parametrize("loss", [0.05, 0.2, 0.5])
def test_loss_rate_within_tolerance_in_both_directions(loss):
    up, down, st, _ = _run(FaultConfig(loss=loss, seed=7))
    # what the proxy decided and what the far end saw agree (nothing else lost on loopback)
    assert len(up) == st[UP]["delivered"] == N - st[UP]["dropped"]
    assert len(down) == st[DOWN]["delivered"] == len(up) - st[DOWN]["dropped"]
    # within 4 binomial sigmas of the set rate (seeded, so the same figures every run)
    for d in (UP, DOWN):
        assert abs(st[d]["loss_rate"] - loss) < 4.0 * (loss * (1 - loss) / st[d]["received"]) ** 0.5, (d, st[d])
    assert len(set(up)) == len(up)  # no duplicates asked for, none made


def test_duplicates_within_tolerance_and_counted():
    up, down, st, _ = _run(FaultConfig(duplicate=0.1, seed=3))
    dups_up = len(up) - len(set(up))
    assert dups_up == st[UP]["duplicated"]
    assert abs(dups_up / N - 0.1) < 0.025
    assert set(up) == set(range(N))  # nothing lost
    # every datagram the echo server sent back (copies included) was duplicated at the rate too
    assert abs(st[DOWN]["duplicated"] / st[DOWN]["received"] - 0.1) < 0.025
    assert len(down) == st[DOWN]["received"] + st[DOWN]["duplicated"]


def test_reorder_holds_datagrams_behind_the_next_one():
    up, down, st, _ = _run(FaultConfig(reorder=0.1, seed=5))
    assert sorted(up) == list(range(N))  # reordered, none lost
    inv = _inversions(up)
    assert inv == st[UP]["reordered"]
    assert abs(inv / N - 0.1) < 0.025
    assert abs(st[DOWN]["reordered"] / N - 0.1) < 0.025


def test_delay_and_jitter_bounds():
    """One-way latency lies in [delay, delay + jitter] (plus scheduling slack), and jitter reorders."""
    cfg = FaultConfig(delay_ms=20.0, jitter_ms=30.0, seed=11)
    up, down, st, _ = _run(cfg, n=600, pace_every=5)
    assert sorted(up) == list(range(600))
    for d in (UP, DOWN):
        assert st[d]["delay_ms_mean"] == pytest.approx(35.0, abs=6.0)
        assert 45.0 <= st[d]["delay_ms_max"] < 50.0 + 100.0  # slack: a loaded 2-core machine schedules late
    assert _inversions(up) > 0  # jitter wider than the send interval reorders


def test_same_seed_same_faults_and_other_seed_other_faults():
    a = _run(FaultConfig(loss=0.2, duplicate=0.05, seed=42), n=1000)
    b = _run(FaultConfig(loss=0.2, duplicate=0.05, seed=42), n=1000)
    c = _run(FaultConfig(loss=0.2, duplicate=0.05, seed=43), n=1000)
    assert sorted(a[0]) == sorted(b[0])  # the up direction: the very same datagrams dropped and copied
    assert sorted(a[0]) != sorted(c[0])
    assert a[2][UP]["dropped"] == b[2][UP]["dropped"]


def test_many_clients_keep_their_own_sessions():
    """Each client is its own source address at the server, and replies go back to the right one."""
    echo = Echo()
    proxy = LossyProxy(echo.addr, FaultConfig(), duration_s=10.0).start()
    clients = [_client() for _ in range(5)]
    try:
        for k, c in enumerate(clients):
            c.sendto(SEQ.pack(k, 0.0), proxy.listen)
        for k, c in enumerate(clients):
            data, _ = c.recvfrom(100)
            assert SEQ.unpack_from(data)[0] == k
        assert len(echo.peers) == 5
        assert all(p[0] == "127.0.0.1" for p in echo.peers)
    finally:
        proxy.close()
        echo.close()
        for c in clients:
            c.close()


def test_bounded_stops_by_itself_and_on_close():
    echo = Echo()
    try:
        p = LossyProxy(echo.addr, FaultConfig(), duration_s=0.3).start()
        t0 = time.monotonic()
        p._thread.join(3.0)
        assert not p.running and time.monotonic() - t0 < 2.0
        p.close()
        q = LossyProxy(echo.addr, FaultConfig(), duration_s=None).start()
        t0 = time.monotonic()
        q.close()
        assert not q.running and time.monotonic() - t0 < 2.0
        with pytest.raises(OSError):
            q.sock.sendto(b"x", echo.addr)  # closed
    finally:
        echo.close()


def test_max_sessions_bounds_the_sockets():
    echo = Echo()
    proxy = LossyProxy(echo.addr, FaultConfig(), duration_s=10.0, max_sessions=3).start()
    clients = [_client() for _ in range(6)]
    try:
        for c in clients:
            c.sendto(SEQ.pack(0, 0.0), proxy.listen)
        time.sleep(0.3)
        st = proxy.stats()
        assert st["sessions"] == 3 and st["sessions_refused"] == 3
    finally:
        proxy.close()
        echo.close()
        for c in clients:
            c.close()


def test_loopback_only_unless_asked():
    with pytest.raises(ValueError, match="not loopback"):
        LossyProxy(("127.0.0.1", 9), FaultConfig(), listen=("0.0.0.0", 0))
    p = LossyProxy(("127.0.0.1", 9), FaultConfig())
    try:
        assert p.listen[0] == "127.0.0.1"
    finally:
        p.close()


@pytest.mark.parametrize("kw", [{"loss": 1.5}, {"duplicate": -0.1}, {"jitter_ms": -1.0}])
def test_bad_config_is_an_error(kw):
    with pytest.raises(ValueError):
        FaultConfig(**kw)


def test_parse_addr():
    assert parse_addr("127.0.0.1:14550") == ("127.0.0.1", 14550)
    assert parse_addr("14550") == ("127.0.0.1", 14550)
    with pytest.raises(ValueError):
        parse_addr("host:port")


def test_cli_runs_bounded_and_reports_json():
    echo = Echo()
    try:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "gcs.faults",
                "--forward",
                f"127.0.0.1:{echo.addr[1]}",
                "--listen",
                "127.0.0.1:0",
                "--loss",
                "0.2",
                "--jitter-ms",
                "100",
                "--duration",
                "1.0",
                "--json",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        out, err = proc.communicate(timeout=20)
        assert proc.returncode == 0, err
        st = json.loads(out)
        assert st["config"]["loss"] == 0.2 and st["config"]["jitter_ms"] == 100.0
        assert "-> 127.0.0.1:" in err
        bad = subprocess.run(
            [sys.executable, "-m", "gcs.faults", "--forward", "127.0.0.1:9", "--loss", "2"],
            capture_output=True,
            text=True,
            timeout=20,
        )
        assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "loss" in bad.stderr
    finally:
        echo.close()
