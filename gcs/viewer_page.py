"""The viewer's web page: meshcat's viewer (its ``main.min.js``) with an HTML overlay over the 3-D canvas.

The overlay holds the labels ("D3", "T7"), the legend and the heads-up line. Its messages
(``viewer_overlay``) come through the server (``viewer_server``) as commands of type ``OVERLAY``;
the page projects the labels through meshcat's camera every time it renders.
"""

from __future__ import annotations

import html
from collections.abc import Sequence

from gcs.viewer_colours import ASSIGN, BLUE, EXPERT, LOST, OPERATOR, PAYLOAD_RGB, WHITE

OVERLAY = "cuas_overlay"  # the command type of the overlay's messages (zmq frame 0, and "type" in the body)


def _css(rgb: Sequence[float]) -> str:
    return "#" + "".join(f"{int(round(255 * min(max(c, 0.0), 1.0))):02x}" for c in rgb)


def _legend_html() -> str:
    def sw(rgb: Sequence[float], text: str, cls: str = "sw") -> str:
        return f'<span class="{cls}" style="background:{_css(rgb)}"></span>{html.escape(text)}'

    payload = " ".join(
        f'<span style="color:{_css(c)}">{n}</span>'
        for c, n in zip(PAYLOAD_RGB[[1, 2, 3, 4, 0]], ("safe", "unknown", "moderate", "dangerous", "not identified"))
    )
    return "".join(
        (
            '<div class="row">',
            sw(BLUE, "AI"),
            sw(EXPERT, "expert (ex)"),
            sw(OPERATOR, "operator (op)"),
            sw(LOST, "lost / no link"),
            "</div>",
            f'<div class="row">{sw(WHITE, "track T7, ring: payload", "dot")} {payload}</div>',
            f'<div class="row">{sw(ASSIGN, "assignment: ally -> its track", "bar")}</div>',
        )
    )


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
    return (
        _PAGE.replace("__LEGEND__", _legend_html())
        .replace("__OVERLAY__", OVERLAY)
        .replace("__AI_TEXT__", _css(_lighter(BLUE, 0.35)))
        .replace("__EXPERT__", _css(EXPERT))
        .replace("__OPERATOR__", _css(OPERATOR))
        .replace("__LOST_TEXT__", _css(_lighter(LOST, 0.25)))
    )


def _lighter(rgb: Sequence[float], k: float) -> tuple[float, ...]:
    """``rgb`` a fraction ``k`` of the way to white: a label's text reads better on the dark ground."""
    return tuple(c + (1.0 - c) * k for c in rgb)
