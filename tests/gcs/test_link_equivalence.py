"""In-process equivalence (docs/design.md, section 1): the same seed gives the same trial over both links.

3 seeds x 500 ticks of ``decoy`` with a fixed simple policy that reads the scans and uses every
command channel: ``InprocLink`` and ``MavlinkLink`` (a ``cuas swarm --lockstep`` subprocess over
UDP) must give bit-identical telemetry, scans, rewards and outcome.
"""

from __future__ import annotations

import numpy as np

from gcs.link.launch import SwarmProcess
from gcs.link.mavlink import MavlinkLink
from sim_vehicles.inproc import InprocLink
from sim_vehicles.ticks import TickData
from sim_vehicles.world import AllyActions


def chase_policy(data: TickData, n_gr: int) -> AllyActions:
    """Each ally flies at the nearest detection that is not an ally; jams and spoofs when close."""
    a = data.allies
    n = len(a)
    act = AllyActions.hold(n, n_gr)
    dets = [s.pos_m for s in data.scans if len(s)]
    if dets:
        pts = np.concatenate(dets)
        d_ally = np.linalg.norm(pts[:, None, :] - a.pos_m[None, :, :], axis=2)
        pts = pts[d_ally.min(axis=1) > 15.0]
    else:
        pts = np.zeros((0, 2))
    if len(pts):
        rel = pts[None, :, :] - a.pos_m[:, None, :]
        dist = np.linalg.norm(rel, axis=2)
        j = dist.argmin(axis=1)
        tgt = rel[np.arange(n), j]
        act.move_angle_rad = np.arctan2(tgt[:, 1], tgt[:, 0])
        act.speed_ratio = np.clip(dist[np.arange(n), j] / 10.0, 0.0, 1.0)
        close = dist[np.arange(n), j] < 12.0
        act.jam, act.spoof = close.copy(), close.copy()
    act.heading_rate = np.full(n, 0.3)
    act.eo_rate = np.full(n, 0.5)
    act.gr_rate = np.full(n_gr, -0.5)
    return act


def assert_same(x: TickData, y: TickData, k: int) -> None:
    ax, ay = x.allies, y.allies
    for f in ("sysid", "pos_m", "vel_m_s", "heading_rad", "eo_rad", "functional", "radar_on", "emp_used"):
        assert np.array_equal(getattr(ax, f), getattr(ay, f)), (k, f)
    assert x.t_s == y.t_s, k
    sx, sy = x.status, y.status
    assert (sx.tick, sx.outcome, sx.team_reward, sx.neutralized, sx.allies_lost) == (
        sy.tick,
        sy.outcome,
        sy.team_reward,
        sy.neutralized,
        sy.allies_lost,
    ), k
    assert np.array_equal(sx.ally_rewards, sy.ally_rewards), k
    assert [s.sensor_id for s in x.scans] == [s.sensor_id for s in y.scans], k
    for p, q in zip(x.scans, y.scans):
        assert p.sensor_kind == q.sensor_kind and p.t_s == q.t_s
        assert np.array_equal(p.sensor_pos_m, q.sensor_pos_m), (k, p.sensor_id)
        assert np.array_equal(p.pos_m, q.pos_m), (k, p.sensor_id)
        assert np.array_equal(p.payload, q.payload), (k, p.sensor_id)


def run_both(mav: MavlinkLink, inp: InprocLink, seed: int, ticks: int) -> tuple[int, str | None, int]:
    x, y = mav.reset(seed), inp.reset(seed)
    assert_same(x, y, 0)
    n_gr = len(inp.scenario.params.p_gr_m)
    dets = 0
    ended = None
    for k in range(1, ticks + 1):  # past the end too: the absorbing state must agree as well
        cmd = chase_policy(y, n_gr)
        x, y = mav.step(cmd), inp.step(cmd)
        assert_same(x, y, k)
        dets += sum(len(s) for s in y.scans)
        if y.status.done and ended is None:
            ended = k
    return ended or k, y.status.outcome, dets


def test_inproc_and_mavlink_give_the_same_trials():
    mav = MavlinkLink("decoy", listen=("127.0.0.1", 0), quiet=True, step_timeout_s=0.5)
    proc = SwarmProcess("decoy", 99, mav.address[1])
    try:
        inp = InprocLink("decoy")
        results = [run_both(mav, inp, seed, 500) for seed in (0, 1, 2)]
    finally:
        proc.close()
        mav.close()
    for ticks, _outcome, dets in results:
        assert ticks > 50 and dets > 100  # the trials did something: the policy saw detections
    assert mav.retransmits == 0


def test_equivalence_survives_lost_datagrams():
    """10 % of the datagrams in each direction dropped at the GCS: retries, same trajectory."""
    mav = MavlinkLink("decoy", listen=("127.0.0.1", 0), quiet=True, step_timeout_s=0.05, retries=200)
    rng = np.random.default_rng(5)
    real_sendto = mav._sendto
    real_datagram = mav._datagram

    def lossy_sendto(sock, data, addr):
        if rng.random() >= 0.1:
            real_sendto(sock, data, addr)

    def lossy_datagram(data, addr, clock=False):
        if rng.random() >= 0.1:
            real_datagram(data, addr, clock)

    proc = SwarmProcess("decoy", 0, mav.address[1])
    try:
        inp = InprocLink("decoy")
        mav.wait_for_clock()
        mav._sendto, mav._datagram = lossy_sendto, lossy_datagram
        ticks, _, _ = run_both(mav, inp, 7, 150)
    finally:
        proc.close()
        mav.close()
    assert ticks >= 100
    assert mav.retransmits > 0


def test_the_links_scans_carry_their_detections_as_flat_arrays_too():
    """``tick_data_from_wire`` gives a ``ScanList``: its flat arrays are the scans, in order."""
    from sim_vehicles.scans import KIND_CODES, ScanList

    link = InprocLink("overloaded")
    td = link.reset(seed=2)
    for _ in range(3):
        td = link.step(AllyActions.hold(td.allies.pos_m.shape[0]))
    scans = td.scans
    assert isinstance(scans, ScanList) and scans.flat is not None and len(scans) > 50
    codes, spos, lens, pos, payload = scans.flat
    assert codes.tolist() == [KIND_CODES[s.sensor_kind] for s in scans]
    assert lens.tolist() == [len(s) for s in scans]
    np.testing.assert_array_equal(spos, np.array([s.sensor_pos_m for s in scans]))
    np.testing.assert_array_equal(pos, np.concatenate([s.pos_m for s in scans]))
    np.testing.assert_array_equal(payload, np.concatenate([s.payload for s in scans]))
    assert pos.shape[0] > 500
