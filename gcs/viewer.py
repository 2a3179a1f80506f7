"""The meshcat view of the ground station (``--viz``): what the GCS believes, drawn in 3-D.

Ground plane, restricted area, ally GCS range, ground radars with their rotating field of view,
ally drones (blue arrowheads along their heading, grey when lost), tracks (white spheres, a
covariance ellipse and a ring in the payload's colour: green safe, grey unknown, orange
moderate, red dangerous, white not identified), assignment lines ally -> track, short trails,
and the enemies' truth (red) only when asked (``--viz-truth``).

The scene is drawn in kilometres, centred on the restricted area (x east, y north, z up).
``Viewer.update(scene)`` is cheap and may be called every tick: it draws at most ``max_fps``
times a second whatever the tick rate. Each kind of object is one batched geometry (all allies
in one mesh, all ellipses in one line set, ...), so a frame costs a handful of meshcat messages
whatever the number of drones and tracks; one message per object would cost ~0.2 ms each, i.e.
over 50 ms a frame for 150 drones and 100 tracks.

What an operator reads off it: each drone carries its console number ("D3") and each track its
id ("T7") as a text label, each drone is coloured by who controls it (AI blue, expert cyan,
operator magenta; lost grey), a legend says so, and a heads-up line (tick, state, operator) sits
at the top of the page. The labels, the legend and the heads-up line are HTML over the 3-D
canvas (crisp at any zoom, one message a frame for all the label positions, a label's text sent
only when it changes); the page projects the labels through meshcat's camera every time it
renders, so they move with their objects and with the camera.

The server is this module's own (``python -m gcs.viewer --serve``): meshcat's server class with
its web page and HTTP/websocket port bound to ``host`` (127.0.0.1 unless asked otherwise; the
stock server listens on every interface) and its command socket always on 127.0.0.1. It ends with
``Viewer.close``, and also when the process that started it dies by any signal: it stops at EOF on
its stdin (the parent's end of a pipe) and, on Linux, asks for SIGTERM when its parent dies
(``PR_SET_PDEATHSIG``).
"""

from __future__ import annotations

import atexit
import contextlib
import functools
import html
import io
import math
import os
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence, TextIO

import numpy as np

from sim_vehicles.params import WorldParams

KM = 1e-3  # scene units per metre

BLUE = (0.15, 0.45, 1.0)  # an ally flown by the AI (or by nobody: "-")
EXPERT = (0.0, 0.85, 0.95)  # an ally flown by the expert (pseudo-human: heuristic or checkpoint)
OPERATOR = (1.0, 0.15, 0.85)  # an ally the operator has taken over
LOST = (0.45, 0.45, 0.5)
WHITE = (1.0, 1.0, 1.0)
RED = (0.9, 0.1, 0.1)
ASSIGN = (1.0, 0.85, 0.1)
TRAIL = (0.45, 0.7, 1.0)
TRUTH_TRAIL = (0.85, 0.35, 0.35)
PAYLOAD_RGB = np.array([
    (1.0, 1.0, 1.0),  # -1: not identified
    (0.1, 0.85, 0.2),  # 0 safe
    (0.6, 0.6, 0.6),  # 1 unknown
    (1.0, 0.55, 0.0),  # 2 moderate
    (0.95, 0.1, 0.1),  # 3 dangerous
])
CONTROLLERS = ("ai", "expert", "operator", "-")  # Scene.ally_controller's values ("none" reads as "-")
CONTROLLER_RGB = np.array([BLUE, EXPERT, OPERATOR, BLUE])
_CONTROLLER_INDEX = {"ai": 0, "expert": 1, "operator": 2, "-": 3, "none": 3, "": 3}
_CONTROLLER_SUFFIX = ("", " ex", " op", "")  # after "D3" in the label: the controller by more than colour


@dataclass(frozen=True, kw_only=True)
class Scene:
    """What one frame shows, as plain arrays (metres, radians, local frame). Optional parts may be None."""

    t_s: float = 0.0
    ally_pos_m: np.ndarray  # (N, 2)
    ally_heading_rad: np.ndarray  # (N,)
    ally_functional: np.ndarray | None = None  # (N,) bool: False drawn grey
    track_ids: np.ndarray | None = None  # (M,) int
    track_pos_m: np.ndarray | None = None  # (M, 2)
    track_cov: np.ndarray | None = None  # (M, 2, 2) position covariance, m^2
    track_payload: np.ndarray | None = None  # (M,) int: -1 not identified, 0..3
    assignments: np.ndarray | None = None  # (N,) int: ally i's track id, -1 none
    gr_heading_rad: np.ndarray | None = None  # (G,) centre of each ground radar's field of view
    enemy_pos_m: np.ndarray | None = None  # (E, 2) truth: drawn only by a Viewer(truth=True)
    enemy_functional: np.ndarray | None = None  # (E,) bool
    ally_ids: np.ndarray | None = None  # (N,) int: the drone numbers the console uses ("D3"); default 1..N
    ally_controller: Sequence[str] | None = None  # (N,) "ai" | "expert" | "operator" | "-": who flies each
    hud: str | None = None  # one heads-up line, e.g. "tick 120 | running | neutralized 1 | operator: D3 vel"


# -- geometry (vectorised over objects) -----------------------------------------------------------


def _icosphere() -> tuple[np.ndarray, np.ndarray]:
    t = (1.0 + math.sqrt(5.0)) / 2.0
    v = np.array([(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t), (0, -1, -t), (0, 1, -t),
                  (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)], dtype=float)
    f = np.array([(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2),
                  (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5),
                  (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)])
    # one subdivision: 42 vertices, 80 faces, round enough at a few pixels
    edges: dict[tuple[int, int], int] = {}
    verts = list(v / np.linalg.norm(v, axis=1, keepdims=True))

    def mid(a: int, b: int) -> int:
        key = (min(a, b), max(a, b))
        if key not in edges:
            m = verts[a] + verts[b]
            verts.append(m / np.linalg.norm(m))
            edges[key] = len(verts) - 1
        return edges[key]

    faces = []
    for a, b, c in f:
        ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
        faces += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
    return np.array(verts), np.array(faces)


SPHERE_V, SPHERE_F = _icosphere()
# an arrowhead in the xy plane pointing along +x, unit length: nose, left wing, notch, right wing
ARROW_V = np.array([(1.0, 0.0), (-0.7, 0.65), (-0.35, 0.0), (-0.7, -0.65)])
ARROW_F = np.array([(0, 1, 2), (0, 2, 3)])


def _instances(template_v: np.ndarray, template_f: np.ndarray, centers: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Copies of a (V, 3) template at (K, 3) centres: (K*V, 3) vertices and (K*F, 3) faces."""
    k, nv = centers.shape[0], template_v.shape[0]
    verts = (template_v[None, :, :] + centers[:, None, :]).reshape(-1, 3)
    faces = (template_f[None, :, :] + (np.arange(k) * nv)[:, None, None]).reshape(-1, 3)
    return verts, faces


def arrow_mesh(pos: np.ndarray, heading: np.ndarray, size: float, z: float) -> tuple[np.ndarray, np.ndarray]:
    """(N*4, 3) vertices and (N*2, 3) faces of arrowheads of length ``2*size`` along each heading."""
    c, s = np.cos(heading)[:, None], np.sin(heading)[:, None]
    x = ARROW_V[None, :, 0] * size
    y = ARROW_V[None, :, 1] * size
    vx = pos[:, 0:1] + c * x - s * y
    vy = pos[:, 1:2] + s * x + c * y
    verts = np.stack((vx, vy, np.full_like(vx, z)), axis=2).reshape(-1, 3)
    faces = (ARROW_F[None, :, :] + (np.arange(pos.shape[0]) * 4)[:, None, None]).reshape(-1, 3)
    return verts, faces


def ellipse_segments(center: np.ndarray, cov: np.ndarray, scale: float, n: int = 32) -> np.ndarray:
    """(M, n, 2, 2) line segments of the ``scale``-sigma ellipses of (M, 2, 2) covariances."""
    cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
    lam, vec = np.linalg.eigh(cov)
    lam = np.sqrt(np.clip(lam, 0.0, None)) * scale  # (M, 2) semi-axes
    a = np.linspace(0.0, 2 * math.pi, n + 1)
    unit = np.stack((np.cos(a), np.sin(a)), axis=1)  # (n+1, 2)
    pts = center[:, None, :] + np.einsum("mij,mj,kj->mki", vec, lam, unit)  # (M, n+1, 2)
    return np.stack((pts[:, :-1], pts[:, 1:]), axis=2)


def circle_segments(center: np.ndarray, radius: float, n: int = 24) -> np.ndarray:
    """(K, n, 2, 2) segments of circles of one radius around (K, 2) centres."""
    a = np.linspace(0.0, 2 * math.pi, n + 1)
    ring = radius * np.stack((np.cos(a), np.sin(a)), axis=1)
    pts = center[:, None, :] + ring[None, :, :]
    return np.stack((pts[:, :-1], pts[:, 1:]), axis=2)


def fan_mesh(radius: float, a0: float, a1: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """A flat sector (apex at the origin) from angle a0 to a1."""
    a = np.linspace(a0, a1, n + 1)
    verts = np.vstack(([0.0, 0.0, 0.0], np.stack((radius * np.cos(a), radius * np.sin(a), np.zeros_like(a)), 1)))
    faces = np.stack((np.zeros(n, dtype=int), np.arange(1, n + 1), np.arange(2, n + 2)), axis=1)
    return verts, faces


def _lift(seg2: np.ndarray, z: float) -> np.ndarray:
    """(..., 2) points to (K, 3) at height z."""
    flat = seg2.reshape(-1, 2)
    return np.column_stack((flat, np.full(flat.shape[0], z)))


# -- the page: meshcat's viewer plus an HTML overlay (labels, legend, heads-up line) -----------------

OVERLAY = "cuas_overlay"  # the command type of the overlay's messages (zmq frame 0, and "type" in the body)


def _css(rgb: Sequence[float]) -> str:
    return "#" + "".join(f"{int(round(255 * min(max(c, 0.0), 1.0))):02x}" for c in rgb)


def _legend_html() -> str:
    def sw(rgb: Sequence[float], text: str, cls: str = "sw") -> str:
        return f'<span class="{cls}" style="background:{_css(rgb)}"></span>{html.escape(text)}'

    payload = " ".join(f'<span style="color:{_css(c)}">{n}</span>' for c, n in zip(
        PAYLOAD_RGB[[1, 2, 3, 4, 0]], ("safe", "unknown", "moderate", "dangerous", "not identified")))
    return "".join((
        '<div class="row">', sw(BLUE, "AI"), sw(EXPERT, "expert (ex)"), sw(OPERATOR, "operator (op)"),
        sw(LOST, "lost / no link"), "</div>",
        f'<div class="row">{sw(WHITE, "track T7, ring: payload", "dot")} {payload}</div>',
        f'<div class="row">{sw(ASSIGN, "assignment: ally -> its track", "bar")}</div>',
    ))


_PAGE = """<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<title>cuas viewer</title>
<style>
body { margin: 0; background: #05060a; }
#meshcat-pane { width: 100vw; height: 100vh; overflow: hidden; }
#cuas-overlay { position: absolute; left: 0; top: 0; width: 100vw; height: 100vh; overflow: hidden;
  pointer-events: none; font: 13px/1.25 "DejaVu Sans Mono", Menlo, Consolas, monospace; color: #dde4ec; }
.cuas-label { position: absolute; white-space: nowrap; font-weight: bold; transform: translate(7px, -115%);
  text-shadow: 0 0 3px #000, 0 0 2px #000, 1px 1px 1px #000; }
.cuas-label.track { color: #d8d8d8; font-weight: normal; transform: translate(7px, 15%); }
.ctl-ai, .ctl-none { color: __AI_TEXT__; }
.ctl-expert { color: __EXPERT__; }
.ctl-operator { color: __OPERATOR__; font-size: 15px; }
.cuas-label.lost { color: __LOST_TEXT__; }
#cuas-hud { position: absolute; left: 10px; top: 8px; padding: 4px 8px; background: rgba(0, 0, 0, 0.6);
  border-radius: 4px; font-size: 14px; color: #e2e8ee; white-space: pre; }
#cuas-hud:empty { display: none; }
#cuas-legend { position: absolute; left: 10px; bottom: 10px; padding: 5px 8px; background: rgba(0, 0, 0, 0.6);
  border-radius: 4px; font-size: 12px; color: #cfd6de; }
#cuas-legend .row { margin: 2px 0; }
#cuas-legend .sw, #cuas-legend .dot, #cuas-legend .bar { display: inline-block; width: 11px; height: 11px;
  margin: 0 4px 0 8px; vertical-align: -1px; }
#cuas-legend .row > span:first-child { margin-left: 0; }
#cuas-legend .dot { border-radius: 50%; }
#cuas-legend .bar { height: 3px; width: 16px; vertical-align: 3px; }
</style>
</head>
<body>
<div id="meshcat-pane"></div>
<div id="cuas-overlay"><div id="cuas-labels"></div><div id="cuas-hud"></div><div id="cuas-legend">__LEGEND__</div></div>
<script src="main.min.js"></script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
(function () {
  var THREE = MeshCat.THREE, box = document.getElementById("cuas-labels"), hud = document.getElementById("cuas-hud");
  var els = {}, order = [], placed = new Set(), pos = null, v = new THREE.Vector3();
  function place() {
    if (!pos) return;
    var root = viewer.scene_tree.find(["meshcat", "cuas"]).object, cam = viewer.camera;
    var canvas = viewer.renderer.domElement, w = canvas.clientWidth, h = canvas.clientHeight;
    for (var i = 0; i < order.length; i++) {
      var el = els[order[i]];
      if (!el) continue;
      var x = pos[3 * i], y = pos[3 * i + 1], z = pos[3 * i + 2];
      if (!(isFinite(x) && isFinite(y) && isFinite(z))) { el.style.display = "none"; continue; }
      v.set(x, y, z).applyMatrix4(root.matrixWorld).project(cam);
      if (v.z < -1 || v.z > 1) { el.style.display = "none"; continue; }
      el.style.display = "";
      el.style.left = ((v.x + 1) / 2 * w).toFixed(1) + "px";
      el.style.top = ((1 - v.y) / 2 * h).toFixed(1) + "px";
    }
    for (var k in els) if (!placed.has(k)) els[k].style.display = "none";
  }
  var render = viewer.render.bind(viewer);
  viewer.render = function () { render(); place(); };
  var handle = viewer.handle_command.bind(viewer);
  viewer.handle_command = function (cmd) {
    if (cmd.type !== "__OVERLAY__") return handle(cmd);
    if (cmd.kind === "labels") {
      if (cmd.reset) { box.replaceChildren(); els = {}; }
      (cmd.drop || []).forEach(function (k) { if (els[k]) { els[k].remove(); delete els[k]; } });
      var set = cmd.set || {};
      Object.keys(set).forEach(function (k) {
        var el = els[k];
        if (!el) { el = els[k] = document.createElement("div"); el.style.display = "none"; box.appendChild(el); }
        el.textContent = set[k][0];
        el.className = "cuas-label " + set[k][1];
        el.dataset.key = k;
      });
    } else if (cmd.kind === "order") {
      order = cmd.keys || [];
      placed = new Set(order);
    } else if (cmd.kind === "pos") {
      pos = cmd.pos;
    } else if (cmd.kind === "hud") {
      hud.textContent = cmd.text || "";
    }
    viewer.set_dirty();
  };
  try { viewer.connect(); } catch (e) { console.info("Not connected to the viewer's websocket server: ", e); }
})();
</script>
</body>
</html>
"""


def page_html() -> str:
    """The viewer's web page: meshcat's viewer (its ``main.min.js``) with the overlay."""
    return (_PAGE.replace("__LEGEND__", _legend_html()).replace("__OVERLAY__", OVERLAY)
            .replace("__AI_TEXT__", _css(_lighter(BLUE, 0.35))).replace("__EXPERT__", _css(EXPERT))
            .replace("__OPERATOR__", _css(OPERATOR)).replace("__LOST_TEXT__", _css(_lighter(LOST, 0.25))))


def _lighter(rgb: Sequence[float], k: float) -> tuple[float, ...]:
    """``rgb`` a fraction ``k`` of the way to white: a label's text reads better on the dark ground."""
    return tuple(c + (1.0 - c) * k for c in rgb)


# -- the server -----------------------------------------------------------------------------------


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
    """This module's meshcat server as a child process (``python -m gcs.viewer --serve``).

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
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._log, env=env,
                                     start_new_session=True)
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
                    raise RuntimeError(f"the viewer's server exited ({self.proc.returncode})"
                                       + (f": {tail[-1].strip()}" if tail else ""))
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

        body = {k: umsgpack.Ext(0x17, np.ascontiguousarray(v, dtype=np.float32).tobytes())  # a Float32Array
                if isinstance(v, np.ndarray) else v for k, v in msg.items()}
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
    """meshcat's server with this module's page, its web side bound to ``web_host`` and the overlay."""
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
            return App([
                (r"/static/(?:index\.html)?", Page),
                (r"/static/(.*)", zs.StaticFileHandlerNoCache, {"path": zs.VIEWER_ROOT,
                                                                "default_filename": zs.VIEWER_HTML}),
                (r"/", zs.WebSocketHandler, {"bridge": self}),
            ])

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
            websocket.write_message(umsgpack.packb({"type": OVERLAY, "kind": "labels", "reset": True,
                                                    "set": self.labels}), binary=True)
            for kind in ("order", "pos", "hud"):
                if kind in self.last:
                    websocket.write_message(self.last[kind], binary=True)

    return Bridge()


def _serve(argv: Sequence[str]) -> int:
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


# -- the viewer ----------------------------------------------------------------------------------


class Viewer:
    """A meshcat window on the GCS's picture. ``update`` every tick; it draws at most ``max_fps``/s.

    ``visualizer``: an existing ``meshcat.Visualizer`` (or a stand-in with the same
    ``vis[path].set_object/set_transform/set_property`` calls, and optionally ``send_overlay(msg)``
    for the labels and the heads-up line); by default this module's server is started on ``host``
    (127.0.0.1: loopback only; ``port`` None: the first free from 7000), and its URL is printed on
    ``out`` (stderr by default, so that ``--json`` output stays clean). ``close`` stops it.
    """

    def __init__(
        self,
        params: WorldParams,
        *,
        truth: bool = False,
        max_fps: float = 30.0,
        trail_s: float = 30.0,
        marker_m: float = 80.0,
        camera_km: tuple[float, float] = (3.2, 2.0),
        sigma: float = 2.0,
        visualizer: Any | None = None,
        host: str = "127.0.0.1",
        port: int | None = None,
        out: TextIO | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.params = params
        self.truth = truth
        self.min_interval_s = 1.0 / max_fps if max_fps > 0 else 0.0
        self.trail_s = trail_s
        self.marker = marker_m * KM
        self.sigma = sigma
        self.clock = clock
        up, south = camera_km
        self.camera_km = (0.0, float(up), float(south))  # meshcat's camera frame: y up, z south
        self.origin_m = np.asarray(params.p_ra_m, dtype=float)
        self.server: ViewerServer | None = None
        self._overlay_sink: Callable[[dict], None] | None = getattr(visualizer, "send_overlay", None)
        if visualizer is None:
            import meshcat

            self.server = ViewerServer(host=host, port=port)
            try:
                with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints the URL on stdout
                    visualizer = meshcat.Visualizer(zmq_url=self.server.zmq_url)
                self.server.bound(visualizer.window)
            except BaseException:
                self.server.close()
                raise
            self._overlay_sink = self.server.send_overlay
        self._vis = visualizer
        self.url: str | None = getattr(visualizer, "url", lambda: None)()
        if self.url:
            print(f"viewer: {self.url}", file=out if out is not None else sys.stderr, flush=True)
        self._visible: dict[str, bool] = {}
        self._last_draw = -math.inf
        self._pending: Scene | None = None
        self._drawn: Scene | None = None
        self.frames = 0
        self._trail_t: list[float] = []
        self._trail_allies: list[np.ndarray] = []
        self._trail_enemies: list[np.ndarray] = []
        self._labels: dict[str, tuple[str, str]] = {}  # what the page shows: key -> (text, css classes)
        self._order: list[str] = []
        self._label_pos: np.ndarray | None = None
        self._label_what: tuple[np.ndarray, ...] | None = None
        self._hud: str | None = None
        self._closed = False
        self._static()

    def set_params(self, params: WorldParams) -> None:
        """Another scenario on the link (a restarted swarm): redraw the static scene for it."""
        if params == self.params:
            return
        self.params = params
        self.origin_m = np.asarray(params.p_ra_m, dtype=float)
        self._vis["/cuas/radar"].delete()
        self._trail_t.clear()
        self._trail_allies.clear()
        self._trail_enemies.clear()
        self._static()

    # -- meshcat plumbing --------------------------------------------------------------------------

    @staticmethod
    def _g():
        import meshcat.geometry as g

        return g

    def _show(self, path: str, on: bool) -> None:
        if self._visible.get(path) is not on:
            self._vis[path].set_property("visible", on)
            self._visible[path] = on

    def _mesh(self, path: str, verts: np.ndarray, faces: np.ndarray, rgb: np.ndarray | None = None,
              opacity: float = 1.0, color: int = 0xFFFFFF) -> None:
        if faces.shape[0] == 0:
            self._show(path, False)
            return
        g = self._g()
        geom = g.TriangularMeshGeometry(verts, faces, color=rgb)
        mat = g.MeshBasicMaterial(color=color, vertexColors=rgb is not None, opacity=opacity,
                                  transparent=opacity < 1.0, depthWrite=opacity >= 1.0)
        self._vis[path].set_object(geom, mat)
        self._show(path, True)

    def _lines(self, path: str, points: np.ndarray, rgb: np.ndarray | tuple, opacity: float = 1.0) -> None:
        """``points`` (2K, 3): consecutive pairs are segments; ``rgb`` one colour or (2K, 3)."""
        if points.shape[0] == 0:
            self._show(path, False)
            return
        g = self._g()
        rgb = np.broadcast_to(np.asarray(rgb, dtype=np.float32), points.shape)
        geom = g.PointsGeometry(points.T.astype(np.float32), color=np.ascontiguousarray(rgb.T, dtype=np.float32))
        self._vis[path].set_object(g.LineSegments(geom, g.LineBasicMaterial(vertexColors=True, opacity=opacity,
                                                                             transparent=opacity < 1.0)))
        self._show(path, True)

    def _xy(self, pos_m: np.ndarray) -> np.ndarray:
        return (np.asarray(pos_m, dtype=float).reshape(-1, 2) - self.origin_m) * KM

    def _static(self) -> None:
        import meshcat.transformations as tf

        p, v, g = self.params, self._vis, self._g()
        gr = self._xy(np.asarray(p.p_gr_m, dtype=float))
        half = max(p.r_gc_m * KM, float(np.abs(gr).max(initial=0.0)) + p.r_gr_m * KM) + 0.5
        v["/Background"].set_property("top_color", [0.08, 0.09, 0.12])
        v["/Background"].set_property("bottom_color", [0.02, 0.02, 0.04])
        v["/Axes"].set_property("visible", False)
        v["/Grid"].set_property("visible", False)
        ground = np.array([[-half, -half, 0], [half, -half, 0], [half, half, 0], [-half, half, 0]], dtype=float)
        ground[:, 2] = -0.002
        self._mesh("/cuas/ground", ground, np.array([[0, 1, 2], [0, 2, 3]]), color=0x1E2A22)
        # a 1 km grid on the ground
        ticks = np.arange(-math.floor(half), math.floor(half) + 1, 1.0)
        grid = [((x, -half), (x, half)) for x in ticks] + [((-half, y), (half, y)) for y in ticks]
        self._lines("/cuas/grid", _lift(np.array(grid), -0.001), (0.22, 0.3, 0.25))
        # restricted area (filled, red) and the ally GCS's operating range (a faint ring)
        verts, faces = fan_mesh(p.r_ra_m * KM, 0.0, 2 * math.pi, 48)
        self._mesh("/cuas/area", verts, faces, color=0xCC2222, opacity=0.6)
        self._lines("/cuas/gcs_range", _lift(circle_segments(np.zeros((1, 2)), p.r_gc_m * KM, 96), 0.0),
                    (0.35, 0.5, 0.4))
        # ground radars: a post and a sector that turns with the radar's heading
        verts, faces = fan_mesh(p.r_gr_m * KM, -p.rho_gr_rad / 2, p.rho_gr_rad / 2, 32)
        for k, xy in enumerate(gr):
            v[f"/cuas/radar/{k}/fov"].set_object(g.TriangularMeshGeometry(verts, faces),
                                                 g.MeshBasicMaterial(color=0xE8D44D, opacity=0.12, transparent=True,
                                                                     depthWrite=False))
            v[f"/cuas/radar/{k}/post"].set_object(g.Box([0.05, 0.05, 0.12]), g.MeshLambertMaterial(color=0xE8D44D))
            v[f"/cuas/radar/{k}/post"].set_transform(tf.translation_matrix([0, 0, 0.06]))
            v[f"/cuas/radar/{k}"].set_transform(tf.translation_matrix([xy[0], xy[1], 0.0]))
        # camera: above and south of the area, looking at it (meshcat's camera frame is y-up)
        v["/Cameras/default"].set_transform(tf.translation_matrix([0.0, 0.0, 0.0]))
        v["/Cameras/default/rotated/<object>"].set_property("position", list(self.camera_km))
        for path in ("/cuas/allies", "/cuas/control", "/cuas/tracks", "/cuas/ellipses", "/cuas/assign", "/cuas/trails",
                     "/cuas/truth"):
            self._visible[path] = True  # unknown: the first frame sets it either way
            self._show(path, False)

    # -- frames -------------------------------------------------------------------------------------

    def _record_trail(self, scene: Scene) -> None:
        if self._trail_t and scene.t_s <= self._trail_t[-1]:
            if scene.t_s < self._trail_t[-1]:  # a new trial: the clock went back
                self._trail_t.clear()
                self._trail_allies.clear()
                self._trail_enemies.clear()
            else:
                return
        allies = np.asarray(scene.ally_pos_m, dtype=float).reshape(-1, 2)
        if self._trail_allies and self._trail_allies[-1].shape != allies.shape:
            self._trail_t.clear()
            self._trail_allies.clear()
            self._trail_enemies.clear()
        self._trail_t.append(scene.t_s)
        self._trail_allies.append(allies.copy())
        if self.truth and scene.enemy_pos_m is not None:
            enemies = np.asarray(scene.enemy_pos_m, dtype=float).reshape(-1, 2)
            if self._trail_enemies and self._trail_enemies[-1].shape != enemies.shape:
                self._trail_enemies.clear()
            self._trail_enemies.append(enemies.copy())
        while self._trail_t and self._trail_t[0] < scene.t_s - self.trail_s:
            self._trail_t.pop(0)
            self._trail_allies.pop(0)
            if self._trail_enemies:
                self._trail_enemies.pop(0)

    def update(self, scene: Scene) -> bool:
        """Take this tick's scene; draw it if a frame is due (True), else keep it for later (False)."""
        if self._closed:
            return False
        self._record_trail(scene)
        self._pending = scene
        now = self.clock()
        if now - self._last_draw < self.min_interval_s:
            return False
        self._draw(scene)
        self._last_draw = now
        return True

    def flush(self) -> None:
        """Draw the latest scene now if it was not drawn (e.g. when the loop pauses or ends)."""
        if self._closed:
            return
        if self._pending is not None and self._pending is not self._drawn:
            self._draw(self._pending)
            self._last_draw = self.clock()

    def _draw(self, s: Scene) -> None:
        m, z_air = self.marker, 0.06
        ally = self._xy(s.ally_pos_m)
        n = ally.shape[0]
        ok = np.ones(n, dtype=bool) if s.ally_functional is None else np.asarray(s.ally_functional, dtype=bool)
        heading = np.asarray(s.ally_heading_rad, dtype=float).reshape(-1)
        fin = np.isfinite(ally).all(axis=1) & np.isfinite(heading)  # a drone without a fix is not drawn
        ctl = self._controllers(s, n)
        verts, faces = arrow_mesh(ally[fin], heading[fin], m, z_air)
        rgb = np.repeat(np.where(ok[fin, None], CONTROLLER_RGB[ctl[fin]], LOST), 4, axis=0)
        self._mesh("/cuas/allies", verts, faces, rgb)
        # a ring in the controller's colour round each drone the expert or the operator flies
        taken = fin & ok & ((ctl == 1) | (ctl == 2))
        if taken.any():
            ring = circle_segments(ally[taken], 1.5 * m, 20)
            self._lines("/cuas/control", _lift(ring, z_air), np.repeat(CONTROLLER_RGB[ctl[taken]], 40, axis=0))
        else:
            self._show("/cuas/control", False)

        ids = np.zeros(0, dtype=np.int64) if s.track_ids is None else np.asarray(s.track_ids, dtype=np.int64).reshape(-1)
        tpos = self._xy(s.track_pos_m) if ids.size else np.zeros((0, 2))
        keep = np.isfinite(tpos).all(axis=1)
        payload_all = None if s.track_payload is None else np.asarray(s.track_payload).reshape(-1)
        cov_all = None if s.track_cov is None else np.asarray(s.track_cov, dtype=float).reshape(-1, 2, 2)
        if not keep.all():
            ids, tpos = ids[keep], tpos[keep]
            payload_all = None if payload_all is None else payload_all[keep]
            cov_all = None if cov_all is None else cov_all[keep]
        centers = np.column_stack((tpos, np.full(ids.size, z_air)))
        verts, faces = _instances(SPHERE_V * (0.7 * m), SPHERE_F, centers)
        self._mesh("/cuas/tracks", verts, faces, np.ones_like(verts) if verts.size else None)

        # covariance ellipses and a payload ring around each track, one line set
        if ids.size:
            payload = np.full(ids.size, -1) if payload_all is None else np.clip(payload_all.astype(int), -1, 3)
            colour = PAYLOAD_RGB[payload + 1]
            parts = [circle_segments(tpos, 1.4 * m)]
            if cov_all is not None:
                cov = np.nan_to_num(cov_all, nan=0.0, posinf=0.0, neginf=0.0) * (KM * KM)
                parts.append(ellipse_segments(tpos, cov, self.sigma))
            pts = np.concatenate([_lift(p, 0.004) for p in parts])
            per_track = np.concatenate([np.repeat(colour, p.shape[1] * 2, axis=0) for p in parts])
            self._lines("/cuas/ellipses", pts, per_track)
        else:
            self._show("/cuas/ellipses", False)

        # assignment lines ally -> its track
        if s.assignments is not None and ids.size and n:
            target = np.asarray(s.assignments, dtype=np.int64).reshape(-1)
            order = np.argsort(ids)
            k = np.clip(np.searchsorted(ids, target, sorter=order), 0, ids.size - 1)
            j = order[k]
            has = (target >= 0) & (ids[j] == target) & ok & fin
            seg = np.stack((ally[has], tpos[j[has]]), axis=1)
            self._lines("/cuas/assign", _lift(seg, z_air), ASSIGN)
        else:
            self._show("/cuas/assign", False)

        # trails: consecutive recorded positions of each ally (and of the truth)
        segs, cols = [], []
        for hist, col in ((self._trail_allies, TRAIL), (self._trail_enemies if self.truth else [], TRUTH_TRAIL)):
            if len(hist) >= 2:
                h = np.stack(hist)  # (T, K, 2)
                seg = np.stack((h[:-1], h[1:]), axis=2).reshape(-1, 2, 2)
                seg = (seg[np.isfinite(seg).all(axis=(1, 2))] - self.origin_m) * KM
                segs.append(_lift(seg, 0.01))
                cols.append(np.broadcast_to(np.asarray(col, dtype=float), (seg.shape[0] * 2, 3)))
        if segs:
            self._lines("/cuas/trails", np.concatenate(segs), np.concatenate(cols), opacity=0.8)
        else:
            self._show("/cuas/trails", False)

        # truth of the enemy, only if asked
        if self.truth and s.enemy_pos_m is not None:
            epos = self._xy(s.enemy_pos_m)
            alive = (np.ones(epos.shape[0], dtype=bool) if s.enemy_functional is None
                     else np.asarray(s.enemy_functional, dtype=bool)) & np.isfinite(epos).all(axis=1)
            centers = np.column_stack((epos[alive], np.full(int(alive.sum()), z_air)))
            verts, faces = _instances(SPHERE_V * (0.45 * m), SPHERE_F, centers)
            self._mesh("/cuas/truth", verts, faces, np.broadcast_to(RED, verts.shape).copy() if verts.size else None)
        else:
            self._show("/cuas/truth", False)

        # the ground radars turn
        if s.gr_heading_rad is not None:
            import meshcat.transformations as tf

            for k, h in enumerate(np.asarray(s.gr_heading_rad, dtype=float).reshape(-1)):
                self._vis[f"/cuas/radar/{k}/fov"].set_transform(tf.rotation_matrix(float(h), [0, 0, 1]))

        if self._overlay_sink is not None:
            self._draw_overlay(s, ally, fin, ok, ctl, ids, tpos, payload_all, z_air)
        self._drawn = s
        self.frames += 1

    @staticmethod
    def _controllers(s: Scene, n: int) -> np.ndarray:
        """(N,) index into CONTROLLERS of who flies each ally (unknown or missing: "-")."""
        ctl = np.full(n, 3, dtype=np.int64)
        if s.ally_controller is not None:
            names = list(s.ally_controller)[:n]
            ctl[:len(names)] = [_CONTROLLER_INDEX.get(str(c).strip().lower(), 3) for c in names]
        return ctl

    # -- the overlay: labels and the heads-up line ---------------------------------------------------

    def _draw_overlay(self, s: Scene, ally: np.ndarray, fin: np.ndarray, ok: np.ndarray, ctl: np.ndarray,
                      ids: np.ndarray, tpos: np.ndarray, payload: np.ndarray | None, z: float) -> None:
        """Label texts only when they change, all their positions in one message, the heads-up line."""
        n = ally.shape[0]
        if s.ally_ids is not None and np.asarray(s.ally_ids).reshape(-1).size == n:
            drone = np.asarray(s.ally_ids).reshape(-1).astype(np.int64)
        else:
            drone = np.arange(1, n + 1)
        pay = np.full(ids.size, -1) if payload is None else np.clip(np.asarray(payload).astype(int), -1, 3)
        what = (drone, ctl, ok, ids, pay)  # all a label's text and look depend on
        last = self._label_what
        if last is None or any(a.shape != b.shape or not np.array_equal(a, b) for a, b in zip(what, last)):
            keys = [f"a{d}" for d in drone.tolist()] + [f"t{t}" for t in ids.tolist()]
            texts = [f"D{d}{_CONTROLLER_SUFFIX[c]}" for d, c in zip(drone.tolist(), ctl.tolist())]
            texts += [f"T{t}" for t in ids.tolist()]
            classes = [f"ally ctl-{CONTROLLERS[c] if c < 3 else 'none'}{'' if good else ' lost'}"
                       for c, good in zip(ctl.tolist(), ok.tolist())]
            classes += [f"track pay{p}" for p in pay.tolist()]
            labels = dict(zip(keys, zip(texts, classes)))
            changed = {k: list(v) for k, v in labels.items() if self._labels.get(k) != v}
            gone = [k for k in self._labels if k not in labels]
            if changed or gone:
                self._overlay("labels", set=changed, drop=gone)
                self._labels = labels
            if keys != self._order:
                self._overlay("order", keys=keys)
                self._order = keys
            self._label_what = tuple(np.array(a, copy=True) for a in what)
        pos = np.full((n + ids.size, 3), np.nan, dtype=np.float32)
        pos[:n][fin, :2] = ally[fin]
        pos[n:, :2] = tpos
        pos[:, 2] = z
        pos[:n][~fin] = np.nan
        prev = self._label_pos
        if prev is None or prev.shape != pos.shape or not np.array_equal(prev, pos, equal_nan=True):
            self._overlay("pos", pos=pos)
            self._label_pos = pos
        hud = s.hud or ""
        if hud != self._hud:
            self._overlay("hud", text=hud)
            self._hud = hud

    def _overlay(self, kind: str, **body: Any) -> None:
        assert self._overlay_sink is not None
        self._overlay_sink({"type": OVERLAY, "kind": kind, **body})

    def close(self) -> None:
        """Stop the server this viewer started (if it started one); the viewer draws nothing after."""
        self._closed = True
        if self.server is not None:
            self.server.close()
            self.server = None
            self._overlay_sink = None


if __name__ == "__main__":
    sys.exit(_serve(sys.argv[1:]))
