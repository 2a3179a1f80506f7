"""A lossy UDP proxy: drops, duplicates, reorders and delays datagrams, both ways, seeded.

Put it between two MAVLink peers to see how they cope with a bad link (the reliability tests do,
and so can a user)::

    python -m gcs.faults --listen 127.0.0.1:14551 --forward 127.0.0.1:14550 --loss 0.2 --jitter-ms 100

Clients send to ``listen``; the proxy forwards to ``forward`` from one socket per client (a UDP
"session", like NAT), so the server still sees every client at its own address and its replies
go back to the right client. The two directions are ``up`` (client -> server) and ``down``
(server -> client); each has its own seeded random stream, so the faults a direction suffers
depend only on the seed and that direction's traffic.

For each datagram, in order: drop with probability ``loss``; else send it after ``delay_ms``
plus a uniform ``[0, jitter_ms]``; with probability ``duplicate`` a second copy follows with its
own delay; with probability ``reorder`` it is held back until the next datagram of its direction
has gone (at most ``reorder_hold_ms``). Everything is counted per direction (``stats()``).

Loopback only unless ``allow_remote`` (``--allow-remote``) asks otherwise; bounded: it stops
by itself after ``duration_s`` (and on ``close()``), and it keeps at most ``max_sessions``
client sessions and ``max_queued`` datagrams in flight. Standard library only: no ``cuas``
import, so it runs next to any MAVLink program.
"""

from __future__ import annotations

import argparse
import heapq
import ipaddress
import json
import random
import selectors
import socket
import sys
import threading
import time
from dataclasses import asdict, dataclass, field

UP, DOWN = "up", "down"
MAX_DATAGRAM = 65535


@dataclass(frozen=True, kw_only=True)
class FaultConfig:
    """The faults of one run (the same in both directions)."""

    loss: float = 0.0
    """Probability that a datagram is dropped."""
    duplicate: float = 0.0
    """Probability that a delivered datagram is delivered twice."""
    reorder: float = 0.0
    """Probability that a datagram is held back behind the next one of its direction."""
    delay_ms: float = 0.0
    """Fixed one-way latency."""
    jitter_ms: float = 0.0
    """Extra one-way latency, uniform in [0, jitter_ms] per datagram (reorders by itself when large)."""
    reorder_hold_ms: float = 200.0
    """Longest a reordered datagram waits for the next one before it goes anyway."""
    seed: int = 0
    """Seed of the fault streams (one per direction)."""

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate", "reorder"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{name} {v!r}: a probability in [0, 1]")
        for name in ("delay_ms", "jitter_ms", "reorder_hold_ms"):
            v = getattr(self, name)
            if not 0.0 <= v <= 60_000.0:
                raise ValueError(f"{name} {v!r}: milliseconds in [0, 60000]")


@dataclass
class DirectionStats:
    """What the proxy did to one direction's datagrams."""

    received: int = 0
    dropped: int = 0
    duplicated: int = 0
    reordered: int = 0
    """Datagrams held back and sent after a later one of their direction."""
    delivered: int = 0
    """Datagrams sent on (copies included)."""
    overflow: int = 0
    """Dropped because ``max_queued`` datagrams were already in flight (not a configured fault)."""
    send_errors: int = 0
    bytes_in: int = 0
    bytes_out: int = 0
    delay_ms_max: float = 0.0
    delay_ms_sum: float = 0.0

    @property
    def loss_rate(self) -> float:
        return self.dropped / self.received if self.received else 0.0


@dataclass(order=True)
class _Pending:
    due: float
    seq: int
    sock: socket.socket = field(compare=False)
    dest: tuple = field(compare=False)
    data: bytes = field(compare=False)
    direction: str = field(compare=False)
    sent_at: float = field(compare=False)


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def free_udp_port(rng: random.Random | None = None) -> int:
    """A free loopback UDP port outside the kernel's ephemeral range, so that a socket bound to
    port 0 meanwhile (every swarm endpoint is one) can never take it before its user binds it."""
    try:
        with open("/proc/sys/net/ipv4/ip_local_port_range") as f:
            lo, hi = map(int, f.read().split())
    except (OSError, ValueError):
        lo, hi = 32768, 60999
    span = (1024, lo - 1) if lo - 1024 >= 2000 else (max(hi + 1, 1024), 65535)
    rng = rng or random.Random()
    for _ in range(200):
        port = rng.randint(*span)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            try:
                sock.bind(("127.0.0.1", port))
            except OSError:
                continue
        return port
    raise RuntimeError("no free UDP port outside the ephemeral range")


def parse_addr(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (or ``PORT``) -> (host, port); host defaults to 127.0.0.1."""
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = "127.0.0.1", text
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"{text!r}: expected HOST:PORT") from None
    if not 0 <= p <= 65535:
        raise ValueError(f"{text!r}: port out of range")
    return (host or "127.0.0.1"), p


class LossyProxy:
    """A UDP proxy from ``listen`` to ``forward`` that applies ``FaultConfig`` both ways.

    ``start()`` runs it in a daemon thread, ``run()`` in the caller's; ``close()`` stops it.
    ``tap(direction, data, dest)`` if given sees every datagram received (before the faults):
    the adversary tests use it to capture real traffic.
    """

    def __init__(
        self,
        forward: tuple[str, int],
        cfg: FaultConfig = FaultConfig(),
        *,
        listen: tuple[str, int] = ("127.0.0.1", 0),
        duration_s: float | None = 300.0,
        max_sessions: int = 512,
        max_queued: int = 100_000,
        allow_remote: bool = False,
        tap=None,
    ) -> None:
        if not allow_remote and not _is_loopback(listen[0]):
            raise ValueError(f"listen address {listen[0]}: not loopback (allow_remote to bind it)")
        self.cfg = cfg
        self.forward = forward
        self.duration_s = duration_s
        self.max_sessions = max_sessions
        self.max_queued = max_queued
        self.tap = tap
        self.stats_by_dir = {UP: DirectionStats(), DOWN: DirectionStats()}
        self.sessions_refused = 0
        self._rng = {UP: random.Random(f"{cfg.seed}/up"), DOWN: random.Random(f"{cfg.seed}/down")}
        self._held: dict[str, _Pending | None] = {UP: None, DOWN: None}
        self._heap: list[_Pending] = []
        self._seq = 0
        self._lock = threading.Lock()
        self._sel = selectors.DefaultSelector()
        self.sock = self._socket(listen[0], listen[1])
        self.listen = self.sock.getsockname()[:2]
        self._up_host = "127.0.0.1" if _is_loopback(forward[0]) else listen[0]
        self._sel.register(self.sock, selectors.EVENT_READ, None)
        self._sessions: dict[tuple, socket.socket] = {}  # client address -> its upstream socket
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.started_at: float | None = None
        self.stopped_at: float | None = None

    # -- lifecycle ------------------------------------------------------------------------

    @staticmethod
    def _socket(host: str, port: int) -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 21)
        s.bind((host, port))
        s.setblocking(False)
        return s

    def start(self) -> LossyProxy:
        self._thread = threading.Thread(target=self.run, name="lossy-proxy", daemon=True)
        self._thread.start()
        return self

    def __enter__(self) -> LossyProxy:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self, flush: bool = False) -> None:
        """Stop (after sending what is queued if ``flush``) and close every socket."""
        if flush:
            deadline = time.monotonic() + 5.0
            while time.monotonic() < deadline:
                with self._lock:
                    if not self._heap and not any(self._held.values()):
                        break
                time.sleep(0.01)
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        self._close_sockets()

    def _close_sockets(self) -> None:
        for s in [self.sock, *self._sessions.values()]:
            try:
                self._sel.unregister(s)
            except (KeyError, ValueError):
                pass
            s.close()
        self._sessions.clear()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # -- the loop -------------------------------------------------------------------------

    def run(self) -> None:
        """Serve until ``close()`` or ``duration_s`` of wall time."""
        self.started_at = time.monotonic()
        end = self.started_at + self.duration_s if self.duration_s is not None else None
        try:
            while not self._stop.is_set():
                now = time.monotonic()
                if end is not None and now >= end:
                    break
                self._send_due(now)
                timeout = 0.05
                with self._lock:
                    if self._heap:
                        timeout = min(timeout, max(0.0, self._heap[0].due - now))
                    for h in self._held.values():
                        if h is not None:
                            timeout = min(timeout, max(0.0, h.due - now))
                for key, _ in self._sel.select(timeout):
                    self._drain(key.fileobj, key.data)
        finally:
            self.stopped_at = time.monotonic()
            self._stop.set()

    def _drain(self, sock: socket.socket, client) -> None:
        for _ in range(256):  # bounded per wake-up: the other direction gets its turn
            try:
                data, addr = sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. ICMP port unreachable reported on a connected path
                return
            if client is None:  # from a client to the listen socket: up
                up = self._session(addr)
                if up is None:
                    continue
                self._submit(UP, data, up, self.forward)
            else:  # from the server to a session socket: down, to that session's client
                self._submit(DOWN, data, self.sock, client)

    def _session(self, client: tuple) -> socket.socket | None:
        s = self._sessions.get(client)
        if s is None:
            if len(self._sessions) >= self.max_sessions:
                self.sessions_refused += 1
                return None
            s = self._socket(self._up_host, 0)
            self._sessions[client] = s
            self._sel.register(s, selectors.EVENT_READ, client)
        return s

    def _submit(self, direction: str, data: bytes, sock: socket.socket, dest: tuple) -> None:
        st = self.stats_by_dir[direction]
        st.received += 1
        st.bytes_in += len(data)
        if self.tap is not None:
            try:
                self.tap(direction, data, dest)
            except Exception:  # a broken tap must not stop the proxy
                pass
        c = self.cfg
        rng = self._rng[direction]
        # draw every decision for every datagram, so the streams stay aligned whatever happens
        u_loss, u_dup, u_reo = rng.random(), rng.random(), rng.random()
        d1 = c.delay_ms + c.jitter_ms * rng.random()
        d2 = c.delay_ms + c.jitter_ms * rng.random()
        now = time.monotonic()
        with self._lock:
            if u_loss < c.loss:
                st.dropped += 1
                return
            held = self._held[direction]
            if held is not None:  # the one held back goes right after this one
                self._held[direction] = None
                held.due = now + d1 / 1000.0 + 1e-4
                st.reordered += 1
                self._push(held)
            item = self._pending(now, d1, sock, dest, data, direction)
            if u_reo < c.reorder and held is None:
                item.due = now + c.reorder_hold_ms / 1000.0  # a deadline; the next datagram frees it
                self._held[direction] = item
            else:
                self._push(item)
            if u_dup < c.duplicate:
                st.duplicated += 1
                self._push(self._pending(now, d2, sock, dest, data, direction))

    def _pending(self, now, delay_ms, sock, dest, data, direction) -> _Pending:
        self._seq += 1
        return _Pending(now + delay_ms / 1000.0, self._seq, sock, dest, data, direction, now)

    def _push(self, item: _Pending) -> None:
        if len(self._heap) >= self.max_queued:
            self.stats_by_dir[item.direction].overflow += 1
            return
        heapq.heappush(self._heap, item)

    def _send_due(self, now: float) -> None:
        out = []
        with self._lock:
            for direction, h in self._held.items():
                if h is not None and h.due <= now:  # nobody came after it in time: let it go
                    self._held[direction] = None
                    out.append(h)
            while self._heap and self._heap[0].due <= now:
                out.append(heapq.heappop(self._heap))
        for item in out:
            st = self.stats_by_dir[item.direction]
            try:
                item.sock.sendto(item.data, item.dest)
            except OSError:
                st.send_errors += 1
                continue
            st.delivered += 1
            st.bytes_out += len(item.data)
            lat = (now - item.sent_at) * 1000.0
            st.delay_ms_sum += lat
            st.delay_ms_max = max(st.delay_ms_max, lat)

    # -- figures --------------------------------------------------------------------------

    def stats(self) -> dict:
        """Counters per direction plus the configuration (one flat-ish JSON-able dict)."""
        out = {
            "listen": f"{self.listen[0]}:{self.listen[1]}",
            "forward": f"{self.forward[0]}:{self.forward[1]}",
            "config": asdict(self.cfg),
            "sessions": len(self._sessions),
            "sessions_refused": self.sessions_refused,
        }
        for d, st in self.stats_by_dir.items():
            s = asdict(st)
            s["loss_rate"] = st.loss_rate
            s["delay_ms_mean"] = st.delay_ms_sum / st.delivered if st.delivered else 0.0
            del s["delay_ms_sum"]
            out[d] = s
        return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m gcs.faults", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--listen",
        default="127.0.0.1:0",
        metavar="HOST:PORT",
        help="where clients send (default an ephemeral loopback port)",
    )
    p.add_argument("--forward", required=True, metavar="HOST:PORT", help="the server the datagrams go to")
    p.add_argument("--loss", type=float, default=0.0, help="drop probability per datagram")
    p.add_argument("--duplicate", type=float, default=0.0, help="duplicate probability per datagram")
    p.add_argument("--reorder", type=float, default=0.0, help="probability to hold a datagram behind the next one")
    p.add_argument("--delay-ms", type=float, default=0.0, help="fixed one-way latency")
    p.add_argument("--jitter-ms", type=float, default=0.0, help="extra one-way latency, uniform in [0, J]")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, default=3600.0, metavar="S", help="stop after S seconds (default 3600)")
    p.add_argument("--allow-remote", action="store_true", help="allow a listen address beyond loopback")
    p.add_argument("--json", action="store_true", help="print the counters as one JSON object at the end")
    args = p.parse_args(argv)
    try:
        listen = parse_addr(args.listen)
        forward = parse_addr(args.forward)
        cfg = FaultConfig(
            loss=args.loss,
            duplicate=args.duplicate,
            reorder=args.reorder,
            delay_ms=args.delay_ms,
            jitter_ms=args.jitter_ms,
            seed=args.seed,
        )
        proxy = LossyProxy(forward, cfg, listen=listen, duration_s=args.duration, allow_remote=args.allow_remote)
    except (ValueError, OSError) as exc:
        print(f"gcs.faults: error: {exc}", file=sys.stderr)
        return 2
    print(
        f"gcs.faults: {proxy.listen[0]}:{proxy.listen[1]} -> {forward[0]}:{forward[1]} "
        f"(loss {cfg.loss:g}, duplicate {cfg.duplicate:g}, reorder {cfg.reorder:g}, "
        f"delay {cfg.delay_ms:g} ms + jitter {cfg.jitter_ms:g} ms, seed {cfg.seed})",
        file=sys.stderr,
        flush=True,
    )
    try:
        proxy.run()
    except KeyboardInterrupt:
        pass
    finally:
        proxy.close()
    st = proxy.stats()
    if args.json:
        print(json.dumps(st))
    else:
        for d in (UP, DOWN):
            s = st[d]
            print(
                f"gcs.faults: {d}: {s['received']} in, {s['dropped']} dropped, {s['duplicated']} duplicated, "
                f"{s['reordered']} reordered, {s['delivered']} out",
                file=sys.stderr,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
