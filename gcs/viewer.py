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
"""

from __future__ import annotations

import contextlib
import io
import math
import sys
import time
from dataclasses import dataclass
from typing import Any, Callable, TextIO

import numpy as np

from sim_vehicles.params import WorldParams

KM = 1e-3  # scene units per metre

BLUE = (0.15, 0.45, 1.0)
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


# -- the viewer ----------------------------------------------------------------------------------


class Viewer:
    """A meshcat window on the GCS's picture. ``update`` every tick; it draws at most ``max_fps``/s.

    ``visualizer``: an existing ``meshcat.Visualizer`` (or a stand-in with the same
    ``vis[path].set_object/set_transform/set_property`` calls); by default one is started, with
    its own server on localhost, and its URL is printed on ``out`` (stderr by default, so that
    ``--json`` output stays clean).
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
        self._server = None
        if visualizer is None:
            import meshcat

            with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints its URL on stdout
                visualizer = meshcat.Visualizer()
            self._server = visualizer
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
        for path in ("/cuas/allies", "/cuas/tracks", "/cuas/ellipses", "/cuas/assign", "/cuas/trails", "/cuas/truth"):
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
        verts, faces = arrow_mesh(ally[fin], heading[fin], m, z_air)
        rgb = np.repeat(np.where(ok[fin, None], BLUE, LOST), 4, axis=0)
        self._mesh("/cuas/allies", verts, faces, rgb)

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
        self._drawn = s
        self.frames += 1

    def close(self) -> None:
        """Stop the meshcat server this viewer started (if it started one)."""
        if self._server is None:
            return
        window = self._server.window
        proc = getattr(window, "server_proc", None)
        with contextlib.suppress(Exception):
            window.zmq_socket.close(linger=0)
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5)
        self._server = None
