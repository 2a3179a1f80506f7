"""Lockstep trials over a lossy MAVLink link: 20 % loss and 100 ms jitter both ways (``gcs.faults``).

The swarm (``cuas swarm --lockstep``, a subprocess) sends to the proxy, the proxy forwards to the
GCS link (``MavlinkLink``), and the GCS-side stack of ``policies.evaluate`` (tracker, ``threat``
tactic, ``heuristic`` drone layer) plays whole trials through it. What is checked: every trial
reaches its end (no hang: each test has a wall-time budget, and the link's retries are bounded),
the swarm never dies, the proxy really dropped about 20 % of the datagrams in each direction,
and the success rate stays within 10 points of the clean link's.

Under loss the trial is not bit-identical to the clean one: heartbeats run on wall time, and a
vehicle whose heartbeats are lost for 3 s is marked lost, so the decision stack leaves it out of
the assignment for a while (``DecisionStack.act``: ``functional & link_up``). The tests count
those ticks.

The default run keeps one short variant (two trials of a small scenario with close enemies);
``-m slow`` runs the 30 trials of ``default`` the issue asks for, on parallel lanes.
"""

from __future__ import annotations

import json
import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from gcs.faults import DOWN, UP, FaultConfig, LossyProxy
from gcs.link.launch import SwarmProcess
from gcs.link.mavlink import MavlinkLink
from policies.evaluate import eval_seed, load_drone_policy
from policies.rollout import Observer, run_episode
from policies.stack import DecisionStack
from sim_vehicles.scenario import load_scenario
from tests.gcs.conftest import free_udp_port

LOSSY = FaultConfig(loss=0.2, jitter_ms=100.0, seed=2026)
SHORT_SCENARIO = """\
description: short trials for the lossy-link smoke test (the default's randomness, enemies spawn close)
allies:
  count: [3, 4]
  spawn_radius_m: [0.0, 200.0]
enemies:
  count: [1, 3]
  spawn_distance_m: [420.0, 520.0]
  speed_m_s: [3.0, 6.0]
  payload_probs: [0.1, 0.2, 0.3, 0.4]
  gcs_controlled_prob: 0.5
  plan: direct
"""


class OverBudget(RuntimeError):
    pass


@dataclass
class Trial:
    seed: int
    outcome: str
    ticks: int
    lost_ticks: int  # ticks on which some functional ally was seen with its link down
    wall_s: float


class Lane:
    """A swarm subprocess, optionally a lossy proxy, and a GCS link: one lockstep session."""

    def __init__(self, scenario_spec: str, faults: FaultConfig | None, *, step_timeout_s: float = 0.15) -> None:
        self.scenario = load_scenario(scenario_spec)
        self.link = MavlinkLink(
            self.scenario,
            listen=("127.0.0.1", 0),
            quiet=True,
            step_timeout_s=step_timeout_s,
            retries=400,
            connect_timeout_s=20.0,
        )
        self.proxy = LossyProxy(self.link.address, faults, duration_s=3600.0).start() if faults else None
        port = self.proxy.listen[1] if self.proxy else self.link.address[1]
        self.proc = SwarmProcess(scenario_spec, 0, port)

    def play(self, seeds: list[int], deadline: float) -> list[Trial]:
        sc = self.scenario
        ai, obs_velocity = load_drone_policy("heuristic", sc)
        observer = Observer("tracks", self.link, sc)
        stack = DecisionStack(sc.params, ai, tactic="threat", obs_velocity=obs_velocity)
        out = []
        for seed in seeds:
            lost = 0
            t0 = time.monotonic()

            def on_tick(tick, tracks, decision, seed=seed):
                nonlocal lost
                a = tick.allies
                lost += bool((a.functional & ~a.link_up).any())
                if time.monotonic() > deadline:
                    raise OverBudget(f"trial {seed} still running at tick {tick.status.tick}")

            r = run_episode(self.link, stack, observer, seed, on_tick=on_tick)
            out.append(Trial(seed, r.outcome, r.ticks, lost, time.monotonic() - t0))
        return out

    def alive(self) -> bool:
        return self.proc.failed() is None

    def close(self) -> None:
        self.proc.close()
        if self.proxy is not None:
            self.proxy.close()
        self.link.close()


def _run_lanes(scenario_spec: str, faults: FaultConfig | None, seeds: list[int], lanes: int, budget_s: float):
    """Play ``seeds`` split over ``lanes`` parallel sessions; returns trials, proxy stats, link stats."""
    deadline = time.monotonic() + budget_s
    parts = [seeds[k::lanes] for k in range(lanes)]
    sessions = [Lane(scenario_spec, faults) for _ in parts]
    results: list = [None] * lanes
    errors: list = []

    def work(k: int) -> None:
        try:
            results[k] = sessions[k].play(parts[k], deadline)
        except BaseException as exc:  # reported below, with the lane
            errors.append((k, exc))

    threads = [threading.Thread(target=work, args=(k,), daemon=True) for k in range(lanes)]
    try:
        for t in threads:
            t.start()
        for t in threads:
            t.join(max(1.0, deadline + 30.0 - time.monotonic()))
        assert not any(t.is_alive() for t in threads), "a lane hung past its budget"
        assert not errors, f"lane errors: {errors!r}"
        assert all(s.alive() for s in sessions), "a swarm process died"
        trials = sorted((t for r in results for t in r), key=lambda t: t.seed)
        proxy = [s.proxy.stats() for s in sessions if s.proxy is not None]
        link = [s.link.stats() for s in sessions]
        return trials, proxy, link
    finally:
        for s in sessions:
            s.close()


def _loss_held(proxy_stats: list[dict]) -> dict:
    out = {}
    for d in (UP, DOWN):
        rec = sum(p[d]["received"] for p in proxy_stats)
        drop = sum(p[d]["dropped"] for p in proxy_stats)
        out_n = sum(p[d]["delivered"] for p in proxy_stats)
        out[d] = {
            "received": rec,
            "dropped": drop,
            "loss_rate": drop / rec if rec else 0.0,
            "delay_ms_max": max(p[d]["delay_ms_max"] for p in proxy_stats),
            "delay_ms_mean": sum(p[d]["delay_ms_mean"] * p[d]["delivered"] for p in proxy_stats) / max(1, out_n),
        }
    return out


def _report(name: str, figures: dict) -> None:
    """Print the figures (``-s``) and append them to $CUAS_RELIABILITY_OUT when set (docs/reliability.md)."""
    line = json.dumps({"test": name, **figures})
    print(line)
    path = os.environ.get("CUAS_RELIABILITY_OUT")
    if path:
        with open(path, "a") as f:
            f.write(line + "\n")


def _success(trials: list[Trial]) -> float:
    return sum(t.outcome == "success" for t in trials) / len(trials)


def _compare(name: str, spec: str, n: int, lanes: int, budget_s: float) -> None:
    seeds = [eval_seed(0, i) for i in range(n)]
    clean, _, clean_link = _run_lanes(spec, None, seeds, min(lanes, 2), budget_s)
    lossy, proxy, lossy_link = _run_lanes(spec, LOSSY, seeds, lanes, budget_s)
    assert [t.seed for t in lossy] == seeds and len(clean) == n  # every trial reached its end
    held = _loss_held(proxy)
    for d in (UP, DOWN):
        tol = 4.0 * (0.2 * 0.8 / held[d]["received"]) ** 0.5  # 4 sigma of a binomial
        assert abs(held[d]["loss_rate"] - 0.2) < tol, held
        assert held[d]["delay_ms_max"] > 80.0  # the jitter was there
    retransmits = sum(s["retransmits"] for s in lossy_link)
    # the retransmits come from the loss; a clean link retransmits only when a tick stalls past the
    # step timeout (0.25 s), which a loaded machine does now and then (2 against 295 seen)
    clean_retransmits = sum(s["retransmits"] for s in clean_link)
    assert retransmits > 0 and clean_retransmits * 10 <= retransmits, (clean_retransmits, retransmits)
    s_clean, s_lossy = _success(clean), _success(lossy)
    _report(
        name,
        {
            "episodes": n,
            "success_clean": s_clean,
            "success_lossy": s_lossy,
            "same_outcome": sum(a.outcome == b.outcome for a, b in zip(clean, lossy)),
            "ticks_clean": sum(t.ticks for t in clean),
            "ticks_lossy": sum(t.ticks for t in lossy),
            "ticks_with_an_ally_link_down": sum(t.lost_ticks for t in lossy),
            "retransmits": retransmits,
            "loss": held,
            "wall_s_per_tick_lossy": sum(t.wall_s for t in lossy) / max(1, sum(t.ticks for t in lossy)),
        },
    )
    assert s_lossy >= s_clean - 0.10, f"success {s_clean:.0%} clean vs {s_lossy:.0%} at 20 % loss"


def test_short_trials_survive_20_percent_loss_and_100ms_jitter(tmp_path: Path):
    spec = tmp_path / "short.yaml"
    spec.write_text(SHORT_SCENARIO)
    _compare("short", str(spec), n=2, lanes=2, budget_s=120.0)


@pytest.mark.slow
def test_default_30_trials_success_within_10_points_at_20_percent_loss():
    _compare("default-30", "default", n=30, lanes=10, budget_s=1500.0)


def test_next_trial_with_more_allies_than_the_last_one_clean_link():
    """``default`` draws 3 to 6 allies per trial. A reset to a trial with more allies than the
    previous one must work: the new allies' first batch arrives before the clock's status that
    announces them, and ``MavlinkLink._handle`` judges sysids against the *previous* trial's ally
    count (``_max_ally``, set in ``_tick_data``); it used to drop them as "packet from an unknown
    system", the batch never completed and ``reset`` failed with LinkError after its retries
    (found by the 30-trial test; fixed in MavlinkLink.reset). Seeds 1 (4 allies) then 0 (6 allies)."""
    link = MavlinkLink("default", listen=("127.0.0.1", 0), quiet=True, step_timeout_s=0.1, retries=20)
    proc = SwarmProcess("default", 0, link.address[1])
    try:
        assert len(link.reset(1).allies) == 4
        assert len(link.reset(0).allies) == 6
        assert link.counters.get("packet from an unknown system", 0) == 0
    finally:
        proc.close()
        link.close()


@pytest.mark.slow
def test_cuas_gcs_through_the_lossy_proxy_plays_its_trials_to_the_end(tmp_path: Path):
    """The ground-station application itself (``cuas gcs``, default link settings) behind the proxy."""
    import subprocess
    import sys

    spec = tmp_path / "short.yaml"
    spec.write_text(SHORT_SCENARIO)
    gcs_port = free_udp_port()
    proxy = LossyProxy(("127.0.0.1", gcs_port), LOSSY, duration_s=600.0).start()
    sw = SwarmProcess(str(spec), 0, proxy.listen[1])
    try:
        r = subprocess.run(
            [
                sys.executable,
                "-m",
                "gcs",
                "gcs",
                "--listen",
                f"127.0.0.1:{gcs_port}",
                "--scenario",
                str(spec),
                "--episodes",
                "2",
                "--tactic",
                "threat",
                "--no-record",
                "--quiet",
                "--json",
            ],
            capture_output=True,
            text=True,
            timeout=400,
        )
        assert r.returncode == 0, r.stderr[-800:]
        assert sw.failed() is None, "the swarm died"
        lines = [json.loads(x) for x in r.stdout.splitlines() if x.startswith("{")]
        assert lines, r.stdout
        st = proxy.stats()
    finally:
        sw.close()
        proxy.close()
    res = lines[-1]
    assert res["episodes"] == 2 and all(o in ("success", "defeat", "timeout") for o in res["outcomes"]), res
    for d in (UP, DOWN):
        tol = 4.0 * (0.2 * 0.8 / st[d]["received"]) ** 0.5
        assert abs(st[d]["loss_rate"] - 0.2) < tol, st[d]
    _report("cuas-gcs-lossy", {"stdout": lines[-1], "loss_up": st[UP]["loss_rate"], "loss_down": st[DOWN]["loss_rate"]})
