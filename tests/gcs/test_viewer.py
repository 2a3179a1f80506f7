"""The meshcat viewer: geometry, throttling, cost per frame, and a real page in headless Chromium."""

from __future__ import annotations

import math
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from gcs.viewer import Scene, Viewer, arrow_mesh, circle_segments, ellipse_segments
from sim_vehicles.params import WorldParams


class FakeVis:
    """Records the meshcat calls a viewer makes, without a server."""

    def __init__(self) -> None:
        self.log: list[tuple[str, str]] = []
        self.objects: dict[str, tuple] = {}

    def __getitem__(self, path: str) -> "FakeVis._Node":
        return FakeVis._Node(self, path)

    class _Node:
        def __init__(self, vis: "FakeVis", path: str) -> None:
            self.vis, self.path = vis, path

        def set_object(self, *args) -> None:
            self.vis.log.append(("set_object", self.path))
            self.vis.objects[self.path] = args

        def set_transform(self, *args) -> None:
            self.vis.log.append(("set_transform", self.path))

        def set_property(self, key, value) -> None:
            self.vis.log.append((f"set_property {key}={value}", self.path))


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def make_scene(n: int, m: int, t_s: float = 0.0, seed: int = 0, truth: bool = True) -> Scene:
    rng = np.random.default_rng(seed)
    a = rng.normal(0.0, 1.0, (m, 2, 2))
    return Scene(
        t_s=t_s,
        ally_pos_m=3000.0 + rng.normal(0, 300, (n, 2)),
        ally_heading_rad=rng.uniform(-math.pi, math.pi, n),
        ally_functional=rng.random(n) > 0.1,
        track_ids=np.arange(m) + 100,
        track_pos_m=3000.0 + rng.normal(0, 1000, (m, 2)),
        track_cov=a @ np.swapaxes(a, 1, 2) * 400.0 + np.eye(2) * 25.0,
        track_payload=rng.integers(-1, 4, m),
        assignments=np.where(rng.random(n) < 0.8, rng.integers(100, 100 + max(m, 1), n), -1),
        gr_heading_rad=np.array([0.3 * t_s]),
        enemy_pos_m=3000.0 + rng.normal(0, 1000, (m, 2)) if truth else None,
    )


# -- geometry ----------------------------------------------------------------------------------


@settings(max_examples=50, deadline=None)
@given(st.floats(1.0, 1e4), st.floats(1.0, 1e4), st.floats(-0.99, 0.99), st.floats(0.5, 3.0))
def test_ellipse_is_the_sigma_contour(sx, sy, rho, scale):
    cov = np.array([[[sx * sx, rho * sx * sy], [rho * sx * sy, sy * sy]]])
    center = np.array([[10.0, -5.0]])
    seg = ellipse_segments(center, cov, scale)
    pts = seg.reshape(-1, 2) - center
    q = np.einsum("ki,ij,kj->k", pts, np.linalg.inv(cov[0]), pts)
    np.testing.assert_allclose(q, scale * scale, rtol=1e-6)


def test_circle_and_arrow():
    seg = circle_segments(np.array([[1.0, 2.0]]), 3.0, n=16)
    assert seg.shape == (1, 16, 2, 2)
    np.testing.assert_allclose(np.hypot(*(seg.reshape(-1, 2) - [1.0, 2.0]).T), 3.0)
    verts, faces = arrow_mesh(np.array([[0.0, 0.0], [5.0, 5.0]]), np.array([0.0, math.pi / 2]), 1.0, 0.1)
    assert verts.shape == (8, 3) and faces.shape == (4, 3) and faces.max() == 7
    np.testing.assert_allclose(verts[0], [1.0, 0.0, 0.1], atol=1e-12)  # the nose points along the heading
    np.testing.assert_allclose(verts[4], [5.0, 6.0, 0.1], atol=1e-12)


# -- throttle and cost ---------------------------------------------------------------------------


def test_update_draws_at_most_max_fps():
    vis, clock = FakeVis(), Clock()
    v = Viewer(WorldParams(), visualizer=vis, clock=clock, max_fps=30.0)
    drawn = 0
    for k in range(1000):  # 1000 ticks in one second of wall time
        clock.t = k / 1000.0
        drawn += v.update(make_scene(5, 3, t_s=float(k)))
    assert 29 <= drawn <= 31 and v.frames == drawn
    assert v._drawn is not v._pending
    v.flush()
    assert v.frames == drawn + 1 and v._drawn is v._pending
    v.flush()  # nothing new: no frame
    assert v.frames == drawn + 1


def test_cost_of_a_frame_does_not_grow_with_the_scene():
    counts = []
    for n, m in ((5, 3), (50, 100), (150, 300)):
        vis, clock = FakeVis(), Clock()
        v = Viewer(WorldParams(), truth=True, visualizer=vis, clock=clock)
        for t in range(3):
            v.update(make_scene(n, m, t_s=float(t)))
            clock.t += 1.0
        before = len(vis.log)
        v.update(make_scene(n, m, t_s=3.0))
        counts.append(len(vis.log) - before)
    assert counts[0] == counts[1] == counts[2] <= 8


def test_empty_parts_are_hidden_and_truth_only_when_asked():
    vis, clock = FakeVis(), Clock()
    v = Viewer(WorldParams(), visualizer=vis, clock=clock)  # truth=False
    v.update(make_scene(4, 0))
    drawn = {p for op, p in vis.log if op == "set_object"}
    assert "/cuas/allies" in drawn and "/cuas/tracks" not in drawn and "/cuas/truth" not in drawn
    clock.t += 1
    v.update(make_scene(4, 6, t_s=1.0))
    assert ("set_object", "/cuas/tracks") in vis.log and ("set_property visible=True", "/cuas/tracks") in vis.log
    assert ("set_object", "/cuas/truth") not in vis.log
    clock.t += 1
    vis.log.clear()
    v.update(make_scene(4, 0, t_s=2.0))
    assert ("set_property visible=False", "/cuas/tracks") in vis.log


def test_missing_values_are_not_drawn():
    vis = FakeVis()
    v = Viewer(WorldParams(), truth=True, visualizer=vis, clock=Clock())
    sc = make_scene(4, 3)
    pos, tpos = sc.ally_pos_m.copy(), sc.track_pos_m.copy()
    pos[1] = np.nan
    tpos[0] = np.inf
    cov = sc.track_cov.copy()
    cov[2] = np.nan
    import dataclasses

    v.update(dataclasses.replace(sc, ally_pos_m=pos, track_pos_m=tpos, track_cov=cov))
    v.update(dataclasses.replace(sc, t_s=1.0, ally_pos_m=pos, track_pos_m=tpos, track_cov=cov))
    v.flush()
    assert v.frames >= 1
    for path in ("/cuas/allies", "/cuas/tracks", "/cuas/ellipses", "/cuas/trails", "/cuas/assign"):
        if path not in vis.objects:
            continue
        obj = vis.objects[path][0]
        pts = obj.vertices if hasattr(obj, "vertices") else obj.geometry.position
        assert np.isfinite(pts).all(), path
    assert vis.objects["/cuas/allies"][0].vertices.shape[0] == 3 * 4  # 3 of 4 allies have a fix


def test_trails_are_short_and_restart_with_a_new_trial():
    v = Viewer(WorldParams(), visualizer=FakeVis(), clock=Clock(), trail_s=10.0)
    for t in range(50):
        v.update(make_scene(3, 2, t_s=float(t)))
    assert len(v._trail_t) == 11 and v._trail_t[0] == 39.0
    v.update(make_scene(3, 2, t_s=0.0))  # the clock went back: a new trial
    assert v._trail_t == [0.0]


# -- the real page -------------------------------------------------------------------------------


def _chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        path = shutil.which(name)
        if path:
            return path
    return None


def _pixels(shot: Path) -> dict[str, float]:
    from PIL import Image

    img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    blue = (b > 180) & (r < 110) & (g < 170) & (b - r > 100)  # ally arrowheads
    white = (r > 225) & (g > 225) & (b > 225)  # track spheres
    white[:30, 1000:] = False  # meshcat's "Open Controls" button
    ground = (np.abs(g - 42) < 12) & (np.abs(r - 30) < 12)  # the ground plane, not the empty background
    return {"blue": int(blue.sum()), "white": int(white.sum()), "ground": float(ground.mean()),
            "colours": len(np.unique(img.reshape(-1, 3) // 8, axis=0))}


def _drawn(px: dict[str, float]) -> bool:
    return px["blue"] > 30 and px["white"] > 30 and px["ground"] > 0.2 and px["colours"] > 20


def test_scene_drawn_in_headless_chromium(tmp_path):
    browser = _chromium()
    if browser is None:
        pytest.skip("Chromium is not installed (apt-get install -y chromium): cannot screenshot the meshcat page")
    pytest.importorskip("PIL")

    v = Viewer(WorldParams(), truth=True)
    px: dict[str, float] = {}
    try:
        assert v.url and v.url.startswith("http://127.0.0.1:")
        for t in range(20):
            v.update(make_scene(5, 3, t_s=float(t), seed=1))
        v.flush()
        for attempt, budget_ms in enumerate((5000, 15000)):  # a second, longer look on a loaded machine
            shot = tmp_path / f"viewer-{attempt}.png"
            profile = tempfile.mkdtemp(prefix="cuas-chromium-")
            cmd = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
                   "--disable-background-networking", "--disable-component-update", "--disable-sync",
                   "--no-first-run", f"--user-data-dir={profile}", f"--screenshot={shot}", "--window-size=1280,800",
                   f"--virtual-time-budget={budget_ms}", v.url]
            try:
                subprocess.run(cmd, capture_output=True, timeout=90, check=False)
            finally:
                shutil.rmtree(profile, ignore_errors=True)
            assert shot.exists(), "Chromium wrote no screenshot"
            px = _pixels(shot)
            if _drawn(px):
                break
    finally:
        v.close()
    assert px["blue"] > 30, f"no ally drawn ({px})"
    assert px["white"] > 30, f"no track drawn ({px})"
    assert px["ground"] > 0.2 and px["colours"] > 20, f"the scene looks blank ({px})"
