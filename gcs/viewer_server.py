"""The viewer's meshcat server (``python -m gcs.viewer --serve``) and its handle in the viewer's process.

meshcat's server class with this project's page (``viewer_page``) and the overlay's messages,
its web page and HTTP/websocket port bound to ``host`` (127.0.0.1 unless asked otherwise; the
stock server listens on every interface) and its command socket always on 127.0.0.1. It ends with
``ViewerServer.close``, and also when the process that started it dies by any signal: it stops at
EOF on its stdin (the parent's end of a pipe) and, on Linux, asks for SIGTERM when its parent dies
(``PR_SET_PDEATHSIG``).
"""

from __future__ import annotations

import atexit
import contextlib
import functools
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gcs.viewer_page import OVERLAY, page_html


def _url_host(host: str) -> str:
    """How a URL names ``host`` (a wildcard address is reached on loopback from this machine)."""
    if host in ("", "0.0.0.0", "::"):
        return "127.0.0.1"
    return f"[{host}]" if ":" in host else host


def _end_process(proc: subprocess.Popen) -> None:
    """EOF on its stdin (it stops by itself), then SIGKILL if it has not within 2 s; bounded waits."""
    with contextlib.suppress(Exception):
        proc.stdin.close()
    if proc.poll() is None:
        try:
            proc.wait(2.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5.0)
    with contextlib.suppress(Exception):
        proc.stdout.close()


class ViewerServer:
    """The viewer's meshcat server (``serve``) as a child process (``python -m gcs.viewer --serve``).

    Its web page and websocket listen on ``host`` only (default 127.0.0.1), its command socket on
    127.0.0.1. It stops on ``close``, at exit, at EOF on its stdin (so when this process dies, by
    any signal), and on Linux by SIGTERM when this process dies (``PR_SET_PDEATHSIG``; asked only
    when started from the main thread, since the kernel sends it when the starting *thread* ends).
    """

    def __init__(self, host: str = "127.0.0.1", port: int | None = None, timeout_s: float = 30.0) -> None:
        cmd = [sys.executable, "-u", "-m", "gcs.viewer", "--serve", "--host", host]
        if port is not None:
            cmd += ["--port", str(int(port))]
        if sys.platform.startswith("linux") and threading.current_thread() is threading.main_thread():
            cmd += ["--parent", str(os.getpid())]
        env = dict(os.environ)
        root = str(Path(__file__).resolve().parents[1])  # the checkout holding gcs/, installed or not
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        self.host = host
        self._window: Any = None
        self._log = tempfile.TemporaryFile()
        # a session of its own: a Ctrl-C at the terminal reaches this process, which then stops the
        # server after its last frame, rather than the server first (a frame would wait on it)
        self.proc = subprocess.Popen(
            cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._log, env=env, start_new_session=True
        )
        self._atexit = functools.partial(_end_process, self.proc)
        atexit.register(self._atexit)
        try:
            self.zmq_url, self.web_url = self._read_urls(timeout_s)
        except BaseException:
            self.close()
            raise

    @property
    def pid(self) -> int:
        return self.proc.pid

    def _read_urls(self, timeout_s: float) -> tuple[str, str]:
        import selectors

        fd = self.proc.stdout.fileno()
        buf = b""
        found: dict[str, str] = {}
        deadline = time.monotonic() + timeout_s
        with selectors.DefaultSelector() as sel:
            sel.register(fd, selectors.EVENT_READ)
            while not ("zmq_url" in found and "web_url" in found):
                left = deadline - time.monotonic()
                if left <= 0:
                    raise RuntimeError(f"the viewer's server did not start within {timeout_s:g} s")
                if not sel.select(left):
                    continue
                chunk = os.read(fd, 4096)
                if not chunk:
                    self.proc.wait(5.0)
                    self._log.seek(0)
                    tail = [ln for ln in self._log.read().decode("utf-8", "replace").splitlines() if ln.strip()]
                    raise RuntimeError(
                        f"the viewer's server exited ({self.proc.returncode})"
                        + (f": {tail[-1].strip()}" if tail else "")
                    )
                buf += chunk
                *lines, buf = buf.split(b"\n")
                for ln in lines:
                    key, _, value = ln.decode("utf-8", "replace").strip().partition("=")
                    if key in ("zmq_url", "web_url"):
                        found[key] = value
        return found["zmq_url"], found["web_url"]

    def bound(self, window: Any) -> None:
        """The meshcat window talking to this server: its frames wait at most 5 s for an answer."""
        import zmq

        self._window = window
        sock = window.zmq_socket
        sock.setsockopt(zmq.LINGER, 0)
        sock.setsockopt(zmq.RCVTIMEO, 5000)
        sock.setsockopt(zmq.SNDTIMEO, 5000)

    def send_overlay(self, msg: dict) -> None:
        """One overlay message (labels, order, positions, heads-up line) to the page, through the server."""
        import umsgpack

        body = {
            k: umsgpack.Ext(0x17, np.ascontiguousarray(v, dtype=np.float32).tobytes())  # a Float32Array
            if isinstance(v, np.ndarray)
            else v
            for k, v in msg.items()
        }
        sock = self._window.zmq_socket
        sock.send_multipart([OVERLAY.encode(), str(msg.get("kind", "")).encode(), umsgpack.packb(body)])
        sock.recv()

    def close(self) -> None:
        if self._window is not None:
            with contextlib.suppress(Exception):
                self._window.zmq_socket.close(linger=0)
            self._window = None
        _end_process(self.proc)
        atexit.unregister(self._atexit)
        with contextlib.suppress(Exception):
            self._log.close()


def _die_with_parent(parent: int) -> None:
    """SIGTERM when the parent dies (Linux); gone already (re-parented before the call): exit now."""
    import ctypes
    import signal

    pr_set_pdeathsig = 1
    with contextlib.suppress(Exception):
        ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, int(signal.SIGTERM), 0, 0, 0)
    if os.getppid() != parent:
        sys.exit(0)


def _bridge(web_host: str, port: int | None):
    """meshcat's server with the viewer's page (``viewer_page``), its web side bound to ``web_host`` and the overlay."""
    import tornado.web
    import umsgpack
    from meshcat.servers import zmqserver as zs

    page = page_html().encode("utf-8")

    class Page(tornado.web.RequestHandler):
        def get(self) -> None:
            self.set_header("Content-Type", "text/html; charset=utf-8")
            self.set_header("Cache-Control", "no-store, no-cache, must-revalidate, max-age=0")
            self.write(page)

    class App(tornado.web.Application):
        def listen(self, port: int, address: str | None = None, **kwargs: Any):  # type: ignore[override]
            return super().listen(port, address=web_host, **kwargs)

    class Bridge(zs.ZMQWebSocketBridge):
        def __init__(self) -> None:
            self.labels: dict[str, list] = {}
            self.last: dict[str, bytes] = {}  # kind -> the latest message of that kind, for a page opened later
            super().__init__(host="127.0.0.1", port=port)  # host: the command socket's, always loopback
            self.web_url = f"http://{_url_host(web_host)}:{self.fileserver_port}/static/"

        def make_app(self):
            return App(
                [
                    (r"/static/(?:index\.html)?", Page),
                    (
                        r"/static/(.*)",
                        zs.StaticFileHandlerNoCache,
                        {"path": zs.VIEWER_ROOT, "default_filename": zs.VIEWER_HTML},
                    ),
                    (r"/", zs.WebSocketHandler, {"bridge": self}),
                ]
            )

        def handle_zmq(self, frames) -> None:
            if frames[0] != OVERLAY.encode():
                return super().handle_zmq(frames)
            if len(frames) != 3:
                self.zmq_socket.send(b"error: expected 3 frames")
                return
            kind, data = frames[1].decode("utf-8"), frames[2]
            if kind == "labels":
                msg = umsgpack.unpackb(data)
                if msg.get("reset"):
                    self.labels.clear()
                for k in msg.get("drop") or ():
                    self.labels.pop(k, None)
                self.labels.update(msg.get("set") or {})
            else:
                self.last[kind] = data
            for ws in self.websocket_pool:
                ws.write_message(data, binary=True)
            self.zmq_socket.send(b"ok")

        def send_scene(self, websocket) -> None:
            super().send_scene(websocket)
            websocket.write_message(
                umsgpack.packb({"type": OVERLAY, "kind": "labels", "reset": True, "set": self.labels}), binary=True
            )
            for kind in ("order", "pos", "hud"):
                if kind in self.last:
                    websocket.write_message(self.last[kind], binary=True)

    return Bridge()


def serve(argv: Sequence[str]) -> int:
    """``python -m gcs.viewer --serve [--host H] [--port P] [--parent PID]``: the server, until EOF on stdin."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m gcs.viewer", description="the cuas viewer's meshcat server")
    ap.add_argument("--serve", action="store_true", required=True)
    ap.add_argument("--host", default="127.0.0.1", help="address of the web page and websocket (default 127.0.0.1)")
    ap.add_argument("--port", type=int, default=None, help="its port (default: the first free from 7000)")
    ap.add_argument("--parent", type=int, default=None, help="end when this process (our parent) dies")
    a = ap.parse_args(argv)
    if a.parent is not None:
        _die_with_parent(a.parent)
    bridge = _bridge(a.host, a.port)
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    null = os.open(os.devnull, os.O_WRONLY)  # nobody reads our stdout any more: never block on a full pipe
    os.dup2(null, 1)
    os.close(null)
    loop = bridge.ioloop

    def on_stdin(fd: int, events: int) -> None:
        try:
            data = os.read(fd, 4096)
        except OSError:
            data = b""
        if not data:  # EOF: the viewer closed, or the process that started us is gone
            loop.stop()

    loop.add_handler(sys.stdin.fileno(), on_stdin, loop.READ | loop.ERROR)
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass
    return 0
