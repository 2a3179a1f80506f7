"""The meshcat viewer: geometry, throttling, cost per frame, labels, controller colours, heads-up line,
and a real page in headless Chromium (pixels and DOM)."""

from __future__ import annotations

import math
import shutil
import subprocess
import tempfile
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.viewer import Scene, Viewer
from gcs.viewer_colours import EXPERT, OPERATOR
from gcs.viewer_meshes import arrow_mesh, circle_segments, ellipse_segments
from sim_vehicles.params import WorldParams


class FakeVis:
    """Records the meshcat calls a viewer makes, without a server."""

    def __init__(self) -> None:
        self.log: list[tuple[str, str]] = []
        self.objects: dict[str, tuple] = {}
        self.overlay: list[dict] = []

    def send_overlay(self, msg: dict) -> None:
        self.log.append((f"overlay {msg['kind']}", ""))
        self.overlay.append(msg)

    def __getitem__(self, path: str) -> FakeVis._Node:
        return FakeVis._Node(self, path)

    class _Node:
        def __init__(self, vis: FakeVis, path: str) -> None:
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
        assert vis.overlay and vis.overlay[0]["kind"] == "labels"  # labels, order, positions: sent, once
    assert counts[0] == counts[1] == counts[2] <= 8
    # a moving scene: one more message a frame, all the label positions at once, whatever the size
    counts = []
    for n, m in ((5, 3), (150, 300)):
        vis, clock = FakeVis(), Clock()
        v = Viewer(WorldParams(), truth=True, visualizer=vis, clock=clock)
        for t in range(3):
            v.update(make_scene(n, m, t_s=float(t), seed=t))
            clock.t += 1.0
        before = len(vis.log)
        v.update(make_scene(n, m, t_s=3.0, seed=3))
        counts.append(len(vis.log) - before)
        assert vis.log[before:].count(("overlay pos", "")) == 1
    assert counts[0] == counts[1] <= 9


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


# -- labels, controllers, heads-up line -----------------------------------------------------------


def _kinds(vis: FakeVis, since: int = 0) -> list[str]:
    return [m["kind"] for m in vis.overlay[since:]]


def test_labels_carry_the_console_ids_and_are_sent_only_when_their_text_changes():
    import dataclasses

    vis, clock = FakeVis(), Clock()
    v = Viewer(WorldParams(), visualizer=vis, clock=clock)
    sc = dataclasses.replace(make_scene(5, 3, seed=1), ally_controller=["ai"] * 5)
    v.update(sc)
    labels = {m["kind"]: m for m in vis.overlay}
    assert {k: t for k, (t, _) in labels["labels"]["set"].items()} == {
        "a1": "D1",
        "a2": "D2",
        "a3": "D3",
        "a4": "D4",
        "a5": "D5",
        "t100": "T100",
        "t101": "T101",
        "t102": "T102",
    }
    assert labels["order"]["keys"] == ["a1", "a2", "a3", "a4", "a5", "t100", "t101", "t102"]
    pos = labels["pos"]["pos"]
    assert pos.shape == (8, 3)
    np.testing.assert_allclose(pos[:5, :2], (sc.ally_pos_m - WorldParams().p_ra_m) * 1e-3, rtol=1e-5)
    np.testing.assert_allclose(pos[5:, :2], (sc.track_pos_m - WorldParams().p_ra_m) * 1e-3, rtol=1e-5)

    # the objects move: their labels move (one message), their texts are not sent again
    n0 = len(vis.overlay)
    clock.t += 1
    moved = dataclasses.replace(
        make_scene(5, 3, t_s=1.0, seed=2),
        ally_functional=sc.ally_functional,
        track_payload=sc.track_payload,
        ally_controller=["ai"] * 5,
    )  # only the places change
    v.update(moved)
    assert _kinds(vis, n0) == ["pos"]
    np.testing.assert_allclose(
        vis.overlay[-1]["pos"][:5, :2], (moved.ally_pos_m - WorldParams().p_ra_m) * 1e-3, rtol=1e-5
    )
    # nothing moves, nothing changes: nothing sent
    n0 = len(vis.overlay)
    clock.t += 1
    v.update(dataclasses.replace(moved, t_s=2.0))
    assert _kinds(vis, n0) == []

    # the operator takes D2 over: that one label is sent again (and nothing else)
    n0 = len(vis.overlay)
    clock.t += 1
    v.update(dataclasses.replace(moved, t_s=3.0, ally_controller=["ai", "operator", "ai", "ai", "ai"]))
    assert _kinds(vis, n0) == ["labels"]
    msg = vis.overlay[-1]
    assert list(msg["set"]) == ["a2"] and msg["drop"] == []
    text, cls = msg["set"]["a2"]
    assert text.startswith("D2") and "ctl-operator" in cls

    # a track is dropped: its label goes, the order changes, no other text is sent
    n0 = len(vis.overlay)
    clock.t += 1
    keep = np.array([True, False, True])
    v.update(
        dataclasses.replace(
            moved,
            t_s=4.0,
            ally_controller=["ai", "operator", "ai", "ai", "ai"],
            track_ids=moved.track_ids[keep],
            track_pos_m=moved.track_pos_m[keep],
            track_cov=moved.track_cov[keep],
            track_payload=moved.track_payload[keep],
        )
    )
    kinds = _kinds(vis, n0)
    assert kinds[:2] == ["labels", "order"]
    drop = vis.overlay[n0]
    assert drop["set"] == {} and drop["drop"] == ["t101"]
    assert vis.overlay[n0 + 1]["keys"] == ["a1", "a2", "a3", "a4", "a5", "t100", "t102"]


def test_ally_ids_lost_drones_and_no_fix():
    import dataclasses

    vis = FakeVis()
    v = Viewer(WorldParams(), visualizer=vis, clock=Clock())
    sc = make_scene(4, 0)
    pos = sc.ally_pos_m.copy()
    pos[2] = np.nan  # no fix: not drawn, its label hidden
    v.update(
        dataclasses.replace(
            sc,
            ally_pos_m=pos,
            ally_ids=np.array([3, 7, 9, 12]),
            ally_functional=np.array([True, False, True, True]),
            ally_controller=["expert", "operator", "ai", "-"],
        )
    )
    labels = next(m for m in vis.overlay if m["kind"] == "labels")["set"]
    assert [labels[k][0] for k in ("a3", "a7", "a9", "a12")] == ["D3 ex", "D7 op", "D9", "D12"]
    assert "lost" in labels["a7"][1] and "lost" not in labels["a3"][1]
    p = next(m for m in vis.overlay if m["kind"] == "pos")["pos"]
    assert np.isnan(p[2]).all() and np.isfinite(p[[0, 1, 3]]).all()


def test_controller_colours_and_rings():
    vis = FakeVis()
    v = Viewer(WorldParams(), visualizer=vis, clock=Clock())
    import dataclasses

    sc = dataclasses.replace(
        make_scene(5, 2),
        ally_functional=np.array([True, True, True, True, False]),
        ally_controller=["ai", "operator", "expert", "-", "operator"],
    )
    v.update(sc)
    rgb = np.asarray(vis.objects["/cuas/allies"][0].color)[::4]  # one colour per arrowhead (4 vertices)
    np.testing.assert_allclose(rgb[0], (0.15, 0.45, 1.0))
    np.testing.assert_allclose(rgb[1], OPERATOR)
    np.testing.assert_allclose(rgb[2], EXPERT)
    np.testing.assert_allclose(rgb[3], (0.15, 0.45, 1.0))
    np.testing.assert_allclose(rgb[4], (0.45, 0.45, 0.5))  # lost: grey whoever flies it
    # a ring round D2 (operator) and D3 (expert); none for the lost D5
    ring = vis.objects["/cuas/control"][0].geometry
    colours = np.unique(np.round(np.asarray(ring.color, dtype=float).T, 3), axis=0).tolist()
    assert sorted(colours) == sorted([list(np.round(OPERATOR, 3)), list(np.round(EXPERT, 3))])
    # no controllers (the callers of before): all blue, no ring
    vis2 = FakeVis()
    Viewer(WorldParams(), visualizer=vis2, clock=Clock()).update(make_scene(5, 2))
    ok = make_scene(5, 2).ally_functional
    rgb = np.asarray(vis2.objects["/cuas/allies"][0].color)[::4]
    np.testing.assert_allclose(rgb[ok], np.broadcast_to((0.15, 0.45, 1.0), (int(ok.sum()), 3)))
    assert "/cuas/control" not in vis2.objects


def test_heads_up_line_sent_when_it_changes():
    import dataclasses

    vis, clock = FakeVis(), Clock()
    v = Viewer(WorldParams(), visualizer=vis, clock=clock)
    sc = make_scene(3, 1)
    for t, hud in enumerate(["tick 1 | running", "tick 1 | running", "tick 2 | PAUSED | operator: D3 vel", None]):
        clock.t += 1
        v.update(dataclasses.replace(sc, t_s=float(t), hud=hud))
    assert [m["text"] for m in vis.overlay if m["kind"] == "hud"] == [
        "tick 1 | running",
        "tick 2 | PAUSED | operator: D3 vel",
        "",
    ]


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
    # the overlay's boxes (heads-up line top left, legend bottom left) and meshcat's "Open Controls"
    # button top right hold swatches of every colour: not counted as the scene's
    h, w = r.shape
    scene = np.ones((h, w), dtype=bool)
    scene[:45, :] = False
    scene[h - 110 :, :660] = False
    blue = (b > 180) & (r < 110) & (g < 170) & (b - r > 100) & scene  # AI-flown ally arrowheads
    white = (r > 225) & (g > 225) & (b > 225) & scene  # track spheres
    operator = (r > 200) & (g < 110) & (b > 150) & (r - g > 120) & scene  # the taken-over drone, its ring, label
    expert = (r < 80) & (g > 170) & (b > 190) & scene  # the expert-flown drone
    ground = (np.abs(g - 42) < 12) & (np.abs(r - 30) < 12)  # the ground plane, not the empty background
    return {
        "blue": int(blue.sum()),
        "white": int(white.sum()),
        "operator": int(operator.sum()),
        "expert": int(expert.sum()),
        "ground": float(ground.mean()),
        "colours": len(np.unique(img.reshape(-1, 3) // 8, axis=0)),
    }


def _drawn(px: dict[str, float]) -> bool:
    return px["blue"] > 30 and px["white"] > 30 and px["operator"] > 30 and px["ground"] > 0.2 and px["colours"] > 20


class _Overlay(HTMLParser):
    """The labels and the heads-up line of a dumped page: (text, classes, style) of each label."""

    def __init__(self) -> None:
        super().__init__()
        self.labels: list[tuple[str, str, str]] = []
        self.hud = ""
        self._in: tuple[str, str] | None = None

    def handle_starttag(self, tag, attrs) -> None:
        a = dict(attrs)
        if tag == "div" and "cuas-label" in (a.get("class") or ""):
            self._in = ("label", (a.get("class") or "") + "|" + (a.get("style") or ""))
            self.labels.append(("", a.get("class") or "", a.get("style") or ""))
        elif tag == "div" and a.get("id") == "cuas-hud":
            self._in = ("hud", "")

    def handle_endtag(self, tag) -> None:
        if tag == "div":
            self._in = None

    def handle_data(self, data) -> None:
        if self._in is None:
            return
        if self._in[0] == "label":
            text, cls, style = self.labels[-1]
            self.labels[-1] = (text + data, cls, style)
        else:
            self.hud += data


def _chromium_run(browser: str, url: str, budget_ms: int, *mode: str) -> subprocess.CompletedProcess:
    profile = tempfile.mkdtemp(prefix="cuas-chromium-")
    cmd = [
        browser,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--enable-unsafe-swiftshader",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        f"--user-data-dir={profile}",
        "--window-size=1280,800",
        f"--virtual-time-budget={budget_ms}",
        *mode,
        url,
    ]
    try:
        return subprocess.run(cmd, capture_output=True, text=True, timeout=90, check=False)
    finally:
        shutil.rmtree(profile, ignore_errors=True)


HUD = "tick 19 | running | neutralized 1 | allies up 5/5 | operator: D2 vel"


def _page_scene(t: int) -> Scene:
    import dataclasses

    spread = np.array([(-1400.0, 500.0), (-500.0, 1300.0), (300.0, -700.0), (1200.0, 400.0), (-200.0, -1700.0)])
    return dataclasses.replace(
        make_scene(5, 3, t_s=float(t), seed=1),
        ally_pos_m=np.asarray(WorldParams().p_ra_m) + spread + 20.0 * t,
        ally_functional=np.ones(5, dtype=bool),
        ally_controller=["ai", "operator", "ai", "expert", "ai"],
        hud=f"tick {t} | running | neutralized 1 | allies up 5/5 | operator: D2 vel",
    )


@pytest.mark.integration
def test_scene_drawn_in_headless_chromium(tmp_path):
    browser = _chromium()
    if browser is None:
        pytest.skip("Chromium is not installed (apt-get install -y chromium): cannot screenshot the meshcat page")
    pytest.importorskip("PIL")

    v = Viewer(WorldParams(), truth=True)
    px: dict[str, float] = {}
    page = _Overlay()
    try:
        assert v.url and v.url.startswith("http://127.0.0.1:")
        for t in range(20):
            v.update(_page_scene(t))
        v.flush()
        # the page is opened after the frames: what it shows is what the server replays to a new page
        for attempt, budget_ms in enumerate((5000, 15000)):  # a second, longer look on a loaded machine
            shot = tmp_path / f"viewer-{attempt}.png"
            _chromium_run(browser, v.url, budget_ms, f"--screenshot={shot}")
            assert shot.exists(), "Chromium wrote no screenshot"
            px = _pixels(shot)
            if _drawn(px):
                break
        for budget_ms in (5000, 15000):
            page = _Overlay()
            page.feed(_chromium_run(browser, v.url, budget_ms, "--dump-dom").stdout)
            if page.labels and all("left:" in style for _, _, style in page.labels):
                break
    finally:
        v.close()
    assert px["blue"] > 30, f"no AI-flown ally drawn ({px})"
    assert px["white"] > 30, f"no track drawn ({px})"
    assert px["operator"] > 30, f"the operator's drone is not drawn in the operator's colour ({px})"
    assert px["expert"] > 10, f"the expert's drone is not drawn in the expert's colour ({px})"
    assert px["ground"] > 0.2 and px["colours"] > 20, f"the scene looks blank ({px})"

    by_text = {text.strip(): (cls, style) for text, cls, style in page.labels}
    assert {"D1", "D2 op", "D3", "D4 ex", "D5", "T100", "T101", "T102"} <= set(by_text), page.labels
    assert "ctl-operator" in by_text["D2 op"][0] and "ctl-expert" in by_text["D4 ex"][0]
    assert "ctl-ai" in by_text["D1"][0] and "track" in by_text["T100"][0]
    for text, (_cls, style) in by_text.items():  # placed on the page (projected), and shown
        assert "left:" in style and "top:" in style and "display: none" not in style, (text, style)
    assert page.hud.strip() == HUD
