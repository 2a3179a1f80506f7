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

The server is the viewer's own (``python -m gcs.viewer --serve``, ``gcs.viewer_server``): meshcat's
server class with its web page and HTTP/websocket port bound to ``host`` (127.0.0.1 unless asked
otherwise) and its command socket always on 127.0.0.1. It ends with ``Viewer.close``, and also
when the process that started it dies by any signal.

This module draws the frames (``Scene``, ``Viewer``). The parts: ``viewer_colours``,
``viewer_meshes`` (the batched geometry), ``viewer_overlay`` (labels and heads-up line),
``viewer_page`` (the web page) and ``viewer_server``.
"""

from __future__ import annotations

import contextlib
import io
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, TextIO

import numpy as np

from gcs.viewer_colours import ASSIGN, CONTROLLER_INDEX, CONTROLLER_RGB, LOST, PAYLOAD_RGB, RED, TRAIL, TRUTH_TRAIL
from gcs.viewer_meshes import (
    SPHERE_F,
    SPHERE_V,
    arrow_mesh,
    circle_segments,
    ellipse_segments,
    fan_mesh,
    instances,
    lift,
)
from gcs.viewer_overlay import Overlay
from gcs.viewer_server import ViewerServer, serve
from sim_vehicles.params import WorldParams

KM = 1e-3  # scene units per metre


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


# -- the viewer ----------------------------------------------------------------------------------


class Viewer:
    """A meshcat window on the GCS's picture. ``update`` every tick; it draws at most ``max_fps``/s.

    ``visualizer``: an existing ``meshcat.Visualizer`` (or a stand-in with the same
    ``vis[path].set_object/set_transform/set_property`` calls, and optionally ``send_overlay(msg)``
    for the labels and the heads-up line); by default the viewer's server is started on ``host``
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
        self._overlay = Overlay()  # the labels and the heads-up line on the page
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

    def _mesh(
        self,
        path: str,
        verts: np.ndarray,
        faces: np.ndarray,
        rgb: np.ndarray | None = None,
        opacity: float = 1.0,
        color: int = 0xFFFFFF,
    ) -> None:
        if faces.shape[0] == 0:
            self._show(path, False)
            return
        g = self._g()
        geom = g.TriangularMeshGeometry(verts, faces, color=rgb)
        mat = g.MeshBasicMaterial(
            color=color,
            vertexColors=rgb is not None,
            opacity=opacity,
            transparent=opacity < 1.0,
            depthWrite=opacity >= 1.0,
        )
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
        self._vis[path].set_object(
            g.LineSegments(geom, g.LineBasicMaterial(vertexColors=True, opacity=opacity, transparent=opacity < 1.0))
        )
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
        self._lines("/cuas/grid", lift(np.array(grid), -0.001), (0.22, 0.3, 0.25))
        # restricted area (filled, red) and the ally GCS's operating range (a faint ring)
        verts, faces = fan_mesh(p.r_ra_m * KM, 0.0, 2 * math.pi, 48)
        self._mesh("/cuas/area", verts, faces, color=0xCC2222, opacity=0.6)
        self._lines(
            "/cuas/gcs_range", lift(circle_segments(np.zeros((1, 2)), p.r_gc_m * KM, 96), 0.0), (0.35, 0.5, 0.4)
        )
        # ground radars: a post and a sector that turns with the radar's heading
        verts, faces = fan_mesh(p.r_gr_m * KM, -p.rho_gr_rad / 2, p.rho_gr_rad / 2, 32)
        for k, xy in enumerate(gr):
            v[f"/cuas/radar/{k}/fov"].set_object(
                g.TriangularMeshGeometry(verts, faces),
                g.MeshBasicMaterial(color=0xE8D44D, opacity=0.12, transparent=True, depthWrite=False),
            )
            v[f"/cuas/radar/{k}/post"].set_object(g.Box([0.05, 0.05, 0.12]), g.MeshLambertMaterial(color=0xE8D44D))
            v[f"/cuas/radar/{k}/post"].set_transform(tf.translation_matrix([0, 0, 0.06]))
            v[f"/cuas/radar/{k}"].set_transform(tf.translation_matrix([xy[0], xy[1], 0.0]))
        # camera: above and south of the area, looking at it (meshcat's camera frame is y-up)
        v["/Cameras/default"].set_transform(tf.translation_matrix([0.0, 0.0, 0.0]))
        v["/Cameras/default/rotated/<object>"].set_property("position", list(self.camera_km))
        for path in (
            "/cuas/allies",
            "/cuas/control",
            "/cuas/tracks",
            "/cuas/ellipses",
            "/cuas/assign",
            "/cuas/trails",
            "/cuas/truth",
        ):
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
            self._lines("/cuas/control", lift(ring, z_air), np.repeat(CONTROLLER_RGB[ctl[taken]], 40, axis=0))
        else:
            self._show("/cuas/control", False)

        ids = (
            np.zeros(0, dtype=np.int64) if s.track_ids is None else np.asarray(s.track_ids, dtype=np.int64).reshape(-1)
        )
        tpos = self._xy(s.track_pos_m) if ids.size else np.zeros((0, 2))
        keep = np.isfinite(tpos).all(axis=1)
        payload_all = None if s.track_payload is None else np.asarray(s.track_payload).reshape(-1)
        cov_all = None if s.track_cov is None else np.asarray(s.track_cov, dtype=float).reshape(-1, 2, 2)
        if not keep.all():
            ids, tpos = ids[keep], tpos[keep]
            payload_all = None if payload_all is None else payload_all[keep]
            cov_all = None if cov_all is None else cov_all[keep]
        centers = np.column_stack((tpos, np.full(ids.size, z_air)))
        verts, faces = instances(SPHERE_V * (0.7 * m), SPHERE_F, centers)
        self._mesh("/cuas/tracks", verts, faces, np.ones_like(verts) if verts.size else None)

        # covariance ellipses and a payload ring around each track, one line set
        if ids.size:
            payload = np.full(ids.size, -1) if payload_all is None else np.clip(payload_all.astype(int), -1, 3)
            colour = PAYLOAD_RGB[payload + 1]
            parts = [circle_segments(tpos, 1.4 * m)]
            if cov_all is not None:
                cov = np.nan_to_num(cov_all, nan=0.0, posinf=0.0, neginf=0.0) * (KM * KM)
                parts.append(ellipse_segments(tpos, cov, self.sigma))
            pts = np.concatenate([lift(p, 0.004) for p in parts])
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
            self._lines("/cuas/assign", lift(seg, z_air), ASSIGN)
        else:
            self._show("/cuas/assign", False)

        # trails: consecutive recorded positions of each ally (and of the truth)
        segs, cols = [], []
        for hist, col in ((self._trail_allies, TRAIL), (self._trail_enemies if self.truth else [], TRUTH_TRAIL)):
            if len(hist) >= 2:
                h = np.stack(hist)  # (T, K, 2)
                seg = np.stack((h[:-1], h[1:]), axis=2).reshape(-1, 2, 2)
                seg = (seg[np.isfinite(seg).all(axis=(1, 2))] - self.origin_m) * KM
                segs.append(lift(seg, 0.01))
                cols.append(np.broadcast_to(np.asarray(col, dtype=float), (seg.shape[0] * 2, 3)))
        if segs:
            self._lines("/cuas/trails", np.concatenate(segs), np.concatenate(cols), opacity=0.8)
        else:
            self._show("/cuas/trails", False)

        # truth of the enemy, only if asked
        if self.truth and s.enemy_pos_m is not None:
            epos = self._xy(s.enemy_pos_m)
            alive = (
                np.ones(epos.shape[0], dtype=bool)
                if s.enemy_functional is None
                else np.asarray(s.enemy_functional, dtype=bool)
            ) & np.isfinite(epos).all(axis=1)
            centers = np.column_stack((epos[alive], np.full(int(alive.sum()), z_air)))
            verts, faces = instances(SPHERE_V * (0.45 * m), SPHERE_F, centers)
            self._mesh("/cuas/truth", verts, faces, np.broadcast_to(RED, verts.shape).copy() if verts.size else None)
        else:
            self._show("/cuas/truth", False)

        # the ground radars turn
        if s.gr_heading_rad is not None:
            import meshcat.transformations as tf

            for k, h in enumerate(np.asarray(s.gr_heading_rad, dtype=float).reshape(-1)):
                self._vis[f"/cuas/radar/{k}/fov"].set_transform(tf.rotation_matrix(float(h), [0, 0, 1]))

        if self._overlay_sink is not None:
            self._overlay.draw(self._overlay_sink, s.ally_ids, s.hud, ally, fin, ok, ctl, ids, tpos, payload_all, z_air)
        self._drawn = s
        self.frames += 1

    @staticmethod
    def _controllers(s: Scene, n: int) -> np.ndarray:
        """(N,) index into CONTROLLERS of who flies each ally (unknown or missing: "-")."""
        ctl = np.full(n, 3, dtype=np.int64)
        if s.ally_controller is not None:
            names = list(s.ally_controller)[:n]
            ctl[: len(names)] = [CONTROLLER_INDEX.get(str(c).strip().lower(), 3) for c in names]
        return ctl

    def close(self) -> None:
        """Stop the server this viewer started (if it started one); the viewer draws nothing after."""
        self._closed = True
        if self.server is not None:
            self.server.close()
            self.server = None
            self._overlay_sink = None


if __name__ == "__main__":
    sys.exit(serve(sys.argv[1:]))
