"""A bounded burst of random and mutated datagrams at a live ``cuas swarm`` and at the GCS link.

During a lockstep trial of ``default`` (threat + heuristic, the stack of ``policies.evaluate``),
a seeded fuzzer sends a few thousand datagrams at every vehicle port (allies, ground radars,
the clock) and at the GCS link's port: random bytes, valid frames with one bit flipped in their
payload or CRC, and valid frames cut short. Each datagram holds at least one bad frame and no
good one. Checked: the swarm process and the link survive (zero crashes), every bad datagram
that arrived is counted on the side that got it, each kind of bad input is logged once, and the
trial is unaffected: the same trajectory, tick by tick, and the same outcome as a clean run of
the same seed.

A flipped bit anywhere in a frame (header, payload or CRC) makes it bad: the CRC catches any
single bit, and a message id turned unknown is counted too
(``test_fuzz_codec.test_unknown_message_id_is_counted``); so the counts are exact.
"""

from __future__ import annotations

import random
import socket
import threading
import time

from gcs.link.mavlink import MavlinkLink
from policies.evaluate import eval_seed
from sim_vehicles.protocol import codec
from tests.gcs._live import SwarmProcess, play_trial

BURST = 3000
SEED = eval_seed(0, 0)
SWARM_BAD = "malformed or unsigned packet"
LINK_BAD = "malformed or badly signed packet"


def _templates() -> tuple[list[bytes], list[bytes]]:
    """Valid frames as the GCS sends them (for vehicle ports) and as vehicles send them (for the GCS)."""
    d = codec.dialect()
    gcs = codec.Framer(codec.make_mav(codec.GCS_SYSID, codec.GCS_COMPID))
    to_vehicles = [
        gcs.encode(84, 1000, 1, 1, 1, 0b0000010111000111, 0.0, 0.0, 0.0, 7.0, -3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.1),
        gcs.encode(54003, 1, 0.5, 1, 1, 3),
        gcs.pack(d.MAVLink_command_long_message(1, 1, d.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0)),
        gcs.pack(d.MAVLink_command_long_message(1, 1, d.MAV_CMD_DO_SET_MODE, 0, 1, codec.MODE_RTL, 0, 0, 0, 0, 0)),
        gcs.pack(d.MAVLink_set_mode_message(1, 1, codec.MODE_RTL)),
        gcs.pack(d.MAVLink_param_set_message(1, 1, b"FS_GCS_TIMEOUT", 0.5, 9)),
        gcs.encode(54004, 1, 0.3, 201, codec.PERIPHERAL_COMPID),
        gcs.encode(54005, 7, 99, 1, 0, codec.CLOCK_SYSID, codec.CLOCK_COMPID, 1, 1, b"default"),
        gcs.pack(d.MAVLink_heartbeat_message(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0, d.MAV_STATE_ACTIVE, 3)),
    ]
    ally = codec.Framer(codec.make_mav(1, 1))
    clock = codec.Framer(codec.make_mav(codec.CLOCK_SYSID, codec.CLOCK_COMPID))
    to_gcs = [
        ally.pack(d.MAVLink_heartbeat_message(d.MAV_TYPE_QUADROTOR, d.MAV_AUTOPILOT_ARDUPILOTMEGA, 217, 4, 4, 3)),
        ally.pack(d.MAVLink_local_position_ned_message(1000, 10.0, 20.0, -50.0, 1.0, 2.0, 0.0)),
        ally.pack(d.MAVLink_attitude_message(1000, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)),
        ally.pack(d.MAVLink_cuas_detections_message(1, 100, 0, 1, 3, [5] * 48, [7] * 48, [16] * 48)),
        clock.pack(d.MAVLink_cuas_trial_status_message(5, 2, 1.0, 1.0, 4, 1, 0, 0, 12, 0, 0)),
    ]
    return to_vehicles, to_gcs


def _bad_datagram(rng: random.Random, templates: list[bytes]) -> tuple[str, bytes]:
    kind = rng.choice(("random", "flip", "flip", "truncate", "two"))
    if kind == "random":
        n = rng.randint(1, 300)
        first = rng.choice([b for b in range(256) if b != 0xFD])
        return kind, bytes([first]) + rng.randbytes(n - 1)
    f = bytearray(rng.choice(templates))
    if kind in ("flip", "two"):
        f[rng.randrange(len(f))] ^= 1 << rng.randrange(8)
        if kind == "two":  # two bad frames in one datagram
            g = bytearray(rng.choice(templates))
            g[rng.randrange(len(g))] ^= 1 << rng.randrange(8)
            f += g
        return kind, bytes(f)
    return kind, bytes(f[: rng.randrange(1, len(f))])


class Fuzzer(threading.Thread):
    """Sends ``BURST`` bad datagrams, paced, round-robin over the targets; counts per target."""

    def __init__(self, vehicle_ports: list[int], gcs_port: int, seed: int = 8) -> None:
        super().__init__(daemon=True)
        self.rng = random.Random(seed)
        self.to_vehicles, self.to_gcs = _templates()
        self.targets = [("vehicle", p) for p in vehicle_ports] + [("gcs", gcs_port)] * max(1, len(vehicle_ports) // 3)
        self.sent = {"vehicle": 0, "gcs": 0}
        self.kinds: dict[str, int] = {}
        self.started = threading.Event()

    def run(self) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.started.set()
            for k in range(BURST):
                side, port = self.targets[k % len(self.targets)]
                kind, data = _bad_datagram(self.rng, self.to_vehicles if side == "vehicle" else self.to_gcs)
                s.sendto(data, ("127.0.0.1", port))
                self.sent[side] += 1
                self.kinds[kind] = self.kinds.get(kind, 0) + 1
                if k % 20 == 19:
                    time.sleep(0.01)  # ~2,000 datagrams/s: a burst, not a socket-buffer overflow test
        finally:
            s.close()


def _session(fuzz: bool):
    link = MavlinkLink("default", listen=("127.0.0.1", 0), quiet=True, step_timeout_s=0.25, retries=40)
    try:
        with SwarmProcess("default", link.address[1], seed=0) as sw:
            ports = sw.ready["allies"] + sw.ready["sensors"] + [sw.ready["clock"]]
            fz = Fuzzer(ports, link.address[1]) if fuzz else None

            def start(tick):
                if fz is not None and not fz.started.is_set() and tick.status.tick >= 3:
                    fz.start()
                    fz.started.wait(2.0)

            rec = play_trial(link, SEED, deadline=time.monotonic() + 90.0, on_tick=start)
            if fz is not None:
                fz.join(30.0)
                assert not fz.is_alive()
            # afterwards the swarm still serves: a new trial and a few steps
            after = play_trial(link, SEED, max_ticks=5, deadline=time.monotonic() + 30.0)
            time.sleep(0.2)  # the swarm drains its vehicle sockets every 10 ms in lockstep
            link.pump(0.2)
            alive = sw.alive()
            stats = sw.stop()
        return rec, after, fz, stats, dict(link.counters), sw.stderr, alive
    finally:
        link.close()


def test_burst_of_bad_datagrams_counted_and_trial_unaffected():
    clean, _, _, clean_stats, clean_counters, _, _ = _session(fuzz=False)
    rec, after, fz, stats, counters, stderr, alive = _session(fuzz=True)
    assert alive, "cuas swarm died under the burst"
    assert stats.get("event") == "exit"
    assert clean.outcome in ("success", "defeat", "timeout") and clean.ticks > 50
    assert fz is not None and sum(fz.sent.values()) == BURST
    # the trial is unaffected: same trajectory and outcome as the clean run
    assert rec.same_trajectory(clean)
    assert after.ticks == 5
    # every bad datagram that reached a side is counted there, and nothing else is
    assert clean_stats["ignored"].get(SWARM_BAD, 0) == 0 and clean_counters.get(LINK_BAD, 0) == 0
    assert stats["ignored"][SWARM_BAD] == fz.sent["vehicle"], (stats["ignored"], fz.sent)
    assert counters[LINK_BAD] == fz.sent["gcs"], (counters, fz.sent)
    # logged once per kind, not once per datagram
    assert stderr.count(f"ignored {SWARM_BAD}") == 1
    print(
        {
            "burst": BURST,
            "sent": fz.sent,
            "kinds": fz.kinds,
            "ticks": rec.ticks,
            "outcome": rec.outcome,
            "swarm_counted": stats["ignored"][SWARM_BAD],
            "gcs_counted": counters[LINK_BAD],
        }
    )
