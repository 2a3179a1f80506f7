"""The viewer's overlay messages: the labels of drones ("D3 op") and tracks ("T7"), their positions, the heads-up line.

``Overlay`` keeps what the page shows and sends only what changed: a label's text and look
when they change, all the labels' positions in one message a frame (when they moved), the
heads-up line when it changes. The page (``viewer_page``) places the labels on the 3-D canvas.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from gcs.viewer_colours import CONTROLLER_SUFFIX, CONTROLLERS
from gcs.viewer_page import OVERLAY


class Overlay:
    """What the page's overlay shows (labels, their order and positions, the heads-up line); ``draw`` once a frame."""

    def __init__(self) -> None:
        self._labels: dict[str, tuple[str, str]] = {}  # what the page shows: key -> (text, css classes)
        self._order: list[str] = []
        self._label_pos: np.ndarray | None = None
        self._label_what: tuple[np.ndarray, ...] | None = None
        self._hud: str | None = None

    def draw(
        self,
        sink: Callable[[dict], None],
        ally_ids: np.ndarray | None,
        hud: str | None,
        ally: np.ndarray,
        fin: np.ndarray,
        ok: np.ndarray,
        ctl: np.ndarray,
        ids: np.ndarray,
        tpos: np.ndarray,
        payload: np.ndarray | None,
        z: float,
    ) -> None:
        """Label texts only when they change, all their positions in one message, the heads-up line.

        ``ally``/``tpos``: (N, 2)/(M, 2) drone and track positions in scene units, ``fin`` the drones
        that have a fix, ``ok`` those that work, ``ctl`` who flies each (index into ``CONTROLLERS``),
        ``ids`` the track ids, ``payload`` theirs; ``sink`` takes one message to the page.
        """
        n = ally.shape[0]
        if ally_ids is not None and np.asarray(ally_ids).reshape(-1).size == n:
            drone = np.asarray(ally_ids).reshape(-1).astype(np.int64)
        else:
            drone = np.arange(1, n + 1)
        pay = np.full(ids.size, -1) if payload is None else np.clip(np.asarray(payload).astype(int), -1, 3)
        what = (drone, ctl, ok, ids, pay)  # all a label's text and look depend on
        last = self._label_what
        if last is None or any(a.shape != b.shape or not np.array_equal(a, b) for a, b in zip(what, last)):
            keys = [f"a{d}" for d in drone.tolist()] + [f"t{t}" for t in ids.tolist()]
            texts = [f"D{d}{CONTROLLER_SUFFIX[c]}" for d, c in zip(drone.tolist(), ctl.tolist())]
            texts += [f"T{t}" for t in ids.tolist()]
            classes = [
                f"ally ctl-{CONTROLLERS[c] if c < 3 else 'none'}{'' if good else ' lost'}"
                for c, good in zip(ctl.tolist(), ok.tolist())
            ]
            classes += [f"track pay{p}" for p in pay.tolist()]
            labels = dict(zip(keys, zip(texts, classes)))
            changed = {k: list(v) for k, v in labels.items() if self._labels.get(k) != v}
            gone = [k for k in self._labels if k not in labels]
            if changed or gone:
                self._send(sink, "labels", set=changed, drop=gone)
                self._labels = labels
            if keys != self._order:
                self._send(sink, "order", keys=keys)
                self._order = keys
            self._label_what = tuple(np.array(a, copy=True) for a in what)
        pos = np.full((n + ids.size, 3), np.nan, dtype=np.float32)
        pos[:n][fin, :2] = ally[fin]
        pos[n:, :2] = tpos
        pos[:, 2] = z
        pos[:n][~fin] = np.nan
        prev = self._label_pos
        if prev is None or prev.shape != pos.shape or not np.array_equal(prev, pos, equal_nan=True):
            self._send(sink, "pos", pos=pos)
            self._label_pos = pos
        hud = hud or ""
        if hud != self._hud:
            self._send(sink, "hud", text=hud)
            self._hud = hud

    @staticmethod
    def _send(sink: Callable[[dict], None], kind: str, **body: Any) -> None:
        sink({"type": OVERLAY, "kind": kind, **body})
