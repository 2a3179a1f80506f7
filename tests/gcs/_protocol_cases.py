"""Cases shared by the protocol's tests: odd float values, stepped worlds, framers, a deep comparison."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from hypothesis import HealthCheck, settings

from sim_vehicles.protocol import codec

FUZZ = settings(max_examples=150, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
KEY = bytes(range(32))
SPECIAL = [0.0, -0.0, 1.0, -1.0, 0.5, 1e300, -1e300, np.inf, -np.inf, np.nan, 1e-310, 3.5, -7.0, np.pi, -np.pi]


def framer(sysid: int = 1, key: bytes | None = None) -> codec.Framer:
    return codec.Framer(
        codec.make_mav(sysid, 1, key), raw_ids=(84, 54003, 54002, 54006), payload_ids=(32, 30, 54000, 54001)
    )


def values(g: np.random.Generator, n: int, scale: float) -> np.ndarray:
    """``n`` normal values times ``scale``, about a third of them replaced by ``SPECIAL`` ones."""
    v = g.normal(size=n) * scale
    pick = g.random(n) < 0.3
    v[pick] = g.choice(SPECIAL, size=int(pick.sum()))
    return v


def same(x, y, where: str = "") -> None:
    """``x`` and ``y`` are the same bit for bit: arrays of one shape and dtype, NaN where NaN, the
    signs of zeros; tuples (and NamedTuples) element by element; numbers by value."""
    if isinstance(x, tuple) or isinstance(y, tuple):
        assert isinstance(x, tuple) and isinstance(y, tuple) and len(x) == len(y), where
        for k, (a, b) in enumerate(zip(x, y)):
            same(a, b, f"{where}[{k}]")
        return
    if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
        x, y = np.asarray(x), np.asarray(y)
        assert x.shape == y.shape and x.dtype == y.dtype, (where, x.shape, y.shape, x.dtype, y.dtype)
        if x.dtype.names:
            x, y = x.view(np.uint8), y.view(np.uint8)
        assert np.array_equal(x, y, equal_nan=x.dtype.kind in "fc"), where
        if x.dtype.kind == "f":
            assert np.array_equal(np.signbit(x), np.signbit(y)), where
        return
    if isinstance(x, float) or isinstance(y, float):
        assert (math.isnan(x) and math.isnan(y)) or (x == y and math.copysign(1, x) == math.copysign(1, y)), where
        return
    assert x == y, where


def stepped_world(scenario: str, seed: int, ticks: int, scramble: bool):
    """A world after ``ticks`` random ticks, its allies' rewards and the generator; ``scramble``
    sets random status bits and moves some detections far beyond the int16 offsets' reach."""
    from sim_vehicles.scenario import load_scenario
    from sim_vehicles.world import AllyActions, World

    w = World(load_scenario(scenario), seed=seed)
    g = np.random.default_rng(seed)
    r = None
    for _ in range(ticks):
        act = AllyActions.hold(w.n_allies, max(w.n_gr, 1))
        act.speed_ratio[:], act.move_angle_rad[:] = g.random(w.n_allies), g.uniform(-4, 4, w.n_allies)
        act.heading_rate[:], act.radar_on[:] = g.uniform(-1, 1, w.n_allies), g.random(w.n_allies) < 0.7
        r = w.step(act)
    rewards = g.normal(size=w.n_allies) if r is None else r.ally_rewards
    if scramble:
        for k in ("functional", "radar_on", "emp_used", "gcs_controlled"):
            setattr(w.allies, k, g.random(w.n_allies) < 0.5)
        pos = w.detections.det_pos_m.copy()
        far = g.random(pos.shape[0]) < 0.1
        pos[far] += g.choice([-1e6, 1e6], size=(int(far.sum()), 2))
        w.detections = dataclasses.replace(w.detections, det_pos_m=pos)
    return w, rewards, g
