"""``cuas bench track``: time per tick of the tracker on recorded workloads (one process, one core).

- ``track_ms_per_tick_100``: the ``overloaded`` scenario (100 enemies, 1 ground radar and the
  radar, EO and RF sensors of 50 hovering drones: about 2000-3500 detections per tick, a third
  of them of allies);
- ``track_ms_per_tick_10``: the same sensors of 50 drones against 10 enemies;
- ``filterpy_ms_per_tick_100`` and ``filterpy_ratio``: the 100-target workload with the batched
  filter replaced by a loop of filterpy ``KalmanFilter`` objects (same gating, association and
  life cycle; the ratio is filterpy / batched), and the filter alone (predict and update of 100
  tracks per tick: ``filter_ms_per_tick_100``, ``filterpy_filter_ms_per_tick_100``, ``filter_only_ratio``).

The workload is recorded first; only ``Tracker.step`` is timed, as CPU time of the calling
thread (``time.thread_time``: one core, and robust to other processes sharing the machine) and
as wall time (``*_wall_*``). Each figure is the mean over the ticks of a run, the best of
``repeats`` runs.
"""

from __future__ import annotations

import os
import time

import numpy as np

from estimator.config import TrackerConfig
from estimator.filters import FilterpyCV, KalmanCV
from estimator.scenario_run import record
from estimator.tracker import Tracker
from sim_vehicles.config import to_mapping
from sim_vehicles.params import WorldParams
from sim_vehicles.scenario import load_scenario, scenario_from_mapping


def _workload(n_enemies: int, ticks: int, seed: int = 0):

    sc = to_mapping(load_scenario("overloaded"))
    sc["enemies"]["count"] = [n_enemies, n_enemies]
    sc["name"] = f"bench-{n_enemies}"
    return record(scenario_from_mapping(sc), seed=seed, ticks=ticks), WorldParams()


def _time(data, config: TrackerConfig, params, repeats: int) -> tuple[float, float]:
    """(CPU ms, wall ms) per tick of ``Tracker.step``, the best run of ``repeats``."""
    best_cpu = best_wall = float("inf")
    warm = Tracker(config, params)  # loads the compiled kernels outside the timing
    for td in data[:3]:
        warm.step(td.t_s, td.scans, td.ally_pos_m)
    for _ in range(repeats):
        tr = Tracker(config, params)
        cpu = wall = 0.0
        for td in data:
            c0, w0 = time.thread_time(), time.perf_counter()
            tr.step(td.t_s, td.scans, td.ally_pos_m)
            cpu += time.thread_time() - c0
            wall += time.perf_counter() - w0
        best_cpu = min(best_cpu, cpu / len(data))
        best_wall = min(best_wall, wall / len(data))
    return best_cpu * 1e3, best_wall * 1e3


def _filter_only(n_tracks: int, ticks: int) -> tuple[float, float]:
    """CPU ms per tick of predict + update of ``n_tracks`` tracks: batched numpy vs filterpy loop."""

    rng = np.random.default_rng(0)
    z0 = rng.uniform(0, 5000, (n_tracks, 2))
    r = np.tile([9.0, 1.0, 16.0], (n_tracks, 1))
    idx = np.arange(n_tracks)
    out = []
    for filt in (KalmanCV(0.02, 6.0), FilterpyCV(0.02, 6.0)):
        st = filt.init(z0, r)
        c0 = time.thread_time()
        for _ in range(ticks):
            filt.predict(st, 1.0)
            filt.update(st, idx, st["x"][:, :2] + 1.0, r)
        out.append((time.thread_time() - c0) / ticks * 1e3)
    return out[0], out[1]


def run(quick: bool = False) -> dict:
    ticks = 40 if quick else 200
    repeats = 1 if quick else 3
    data100, params = _workload(100, ticks)
    data10, _ = _workload(10, ticks)
    cfg = TrackerConfig()
    cpu100, wall100 = _time(data100, cfg, params, repeats)
    cpu10, wall10 = _time(data10, cfg, params, repeats)
    short = data100[: max(10, ticks // 4)]
    fp_cpu, fp_wall = _time(short, TrackerConfig(motion_model="cv-filterpy"), params, 1)
    same_cpu, _ = _time(short, cfg, params, repeats)
    dets = float(np.mean([sum(len(s) for s in td.scans) for td in data100]))
    kf_ms, fp_kf_ms = _filter_only(100, 20 if quick else 200)
    return {
        "track_ms_per_tick_100": cpu100,
        "track_ms_per_tick_10": cpu10,
        "track_wall_ms_per_tick_100": wall100,
        "track_wall_ms_per_tick_10": wall10,
        "filterpy_ms_per_tick_100": fp_cpu,
        "filterpy_ratio": fp_cpu / same_cpu,
        "filter_ms_per_tick_100": kf_ms,
        "filterpy_filter_ms_per_tick_100": fp_kf_ms,
        "filter_only_ratio": fp_kf_ms / kf_ms,
        "detections_per_tick_100": dets,
        "ticks": ticks,
        "cpus": os.cpu_count() or 1,
        "load_avg_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan"),
    }
