"""An adversary on the link: a third process with no key (or the wrong one) tries to fly our drones.

Setup, loopback only: ``cuas swarm --lockstep --signing-key FILE`` (a subprocess) sends to a
clean ``gcs.faults`` proxy, which forwards to the real GCS link (``MavlinkLink`` with the same
key); the proxy's tap keeps a copy of the real GCS's signed traffic to the vehicles. A third
process (``python -c ATTACKER``) then floods every vehicle port with unsigned and wrongly signed
velocity setpoints, effector commands, SET_MODE and COMMAND_LONG (mode RTL, return to launch,
disarm), parameter writes, radar commands and clock resets and steps, spoofs unsigned telemetry
at the GCS port, and replays the captured signed datagrams of the real GCS (a signed RTL command
among them) while the real GCS plays a trial.

Checked: the trial is the same, tick by tick, as a clean run of the same seed (nothing moved),
every ally stays GUIDED and armed, the replays are rejected and counted, every forged frame is
counted, and telemetry keeps flowing to the real GCS (every tick arrives, every ally link up).
Also: without a key both ends say once, at start, that the link is unauthenticated; and nothing
binds beyond loopback unless ``--host`` asks for it.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gcs.faults import DOWN, FaultConfig, LossyProxy
from gcs.link.mavlink import MavlinkLink
from policies.evaluate import eval_seed
from sim_vehicles.protocol import codec
from tests.gcs._live import SwarmProcess, play_trial, udp_binds
from tests.gcs.conftest import free_udp_port

KEY = bytes(range(100, 132))
SEED = eval_seed(0, 0)
TICKS = 60

ATTACKER = r"""
import json, sys, time, socket
from sim_vehicles.protocol import codec
cfg = json.loads(sys.argv[1])
d = codec.dialect()
wrong = codec.Framer(codec.make_mav(255, 190, bytes(range(32))))   # another key, same sysid as our GCS
plain = codec.Framer(codec.make_mav(255, 190))                     # no key at all
fake_ally = codec.Framer(codec.make_mav(1, 1))
replays = [bytes.fromhex(h) for h in cfg["replays"]]
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
sent = {"forged_vehicle": 0, "forged_gcs": 0, "replayed": 0, "forged_frames": 0, "replayed_frames": 0}

def frames(fr, sysid):
    return [
        fr.encode(84, 0, sysid, 1, 1, 0b0000010111000111, 0, 0, 0, 12.0, 12.0, 0, 0, 0, 0, 0, 0),   # fly away
        fr.encode(54003, 0, 1.0, sysid, 1, codec.E_EMP | codec.E_JAM),                         # fire, radar off
        fr.pack(d.MAVLink_set_mode_message(sysid, 1, codec.MODE_RTL)),
        fr.pack(d.MAVLink_command_long_message(sysid, 1, d.MAV_CMD_DO_SET_MODE, 0, 1, codec.MODE_RTL, 0, 0, 0, 0, 0)),
        fr.pack(d.MAVLink_command_long_message(sysid, 1, d.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0, 0)),
        fr.pack(d.MAVLink_command_long_message(sysid, 1, d.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0)),
        fr.pack(d.MAVLink_param_set_message(sysid, 1, b"FS_GCS_TIMEOUT", 0.5, 9)),
        fr.pack(d.MAVLink_heartbeat_message(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3)),
    ]

print("attacking", flush=True)
end = time.monotonic() + cfg["duration_s"]
while time.monotonic() < end:
    for fr in (plain, wrong):
        for i, port in enumerate(cfg["allies"]):
            fs = frames(fr, i + 1)
            s.sendto(b"".join(fs), ("127.0.0.1", port))
            sent["forged_vehicle"] += 1; sent["forged_frames"] += len(fs)
        for g, port in enumerate(cfg["sensors"]):
            s.sendto(fr.encode(54004, 0, -1.0, 201 + g, 158), ("127.0.0.1", port))
            sent["forged_vehicle"] += 1; sent["forged_frames"] += 1
        clock = [fr.encode(54005, 999, 10**6, 0, 0, 250, 250, 1, 1, b""),   # reset with the attacker's seed
                 fr.encode(54005, 0, 10**6 + 1, 0, 0, 250, 250, 0, 0, b"")]  # step
        s.sendto(b"".join(clock), ("127.0.0.1", cfg["clock"]))
        sent["forged_vehicle"] += 1; sent["forged_frames"] += 2
    # unsigned telemetry spoofing ally 1 at the GCS
    s.sendto(fake_ally.pack(d.MAVLink_local_position_ned_message(0, 9999.0, 9999.0, -50, 0, 0, 0)), ("127.0.0.1", cfg["gcs"]))
    sent["forged_gcs"] += 1
    for data, port in zip(replays, cfg["replay_ports"]):
        s.sendto(data, ("127.0.0.1", port))
        sent["replayed"] += 1; sent["replayed_frames"] += len(codec.Framer(codec.make_mav(1, 1)).parse(data)[0])
    time.sleep(0.01)
print(json.dumps(sent), flush=True)
"""


def _key_file(tmp_path: Path) -> Path:
    p = tmp_path / "link.key"
    p.write_bytes(KEY)
    return p


class Session:
    """Signed swarm -> clean proxy (tapping the GCS's traffic) -> signed GCS link."""

    def __init__(self, key_file: Path) -> None:
        self.link = MavlinkLink(
            "default", listen=("127.0.0.1", 0), signing_key=KEY, quiet=True, step_timeout_s=0.25, retries=40
        )
        self.captured: list[tuple[bytes, tuple]] = []
        self.tapping = True

        def tap(direction, data, dest):
            if direction == DOWN and self.tapping:
                self.captured.append((data, dest))

        self.proxy = LossyProxy(self.link.address, FaultConfig(), duration_s=300.0, tap=tap).start()
        self.sw = SwarmProcess("default", self.proxy.listen[1], seed=0, extra=("--signing-key", str(key_file)))
        self.ports = {
            "allies": self.sw.ready["allies"],
            "sensors": self.sw.ready["sensors"],
            "clock": self.sw.ready["clock"],
        }

    def warm_up(self) -> None:
        """A first trial where the real GCS sends a signed RTL, then GUIDED, to ally 1 (captured)."""
        self.link.reset(SEED)
        d = codec.dialect()
        assert self.link.command_long(1, d.MAV_CMD_DO_SET_MODE, (1, codec.MODE_RTL)) == d.MAV_RESULT_ACCEPTED
        assert self.link.command_long(1, d.MAV_CMD_DO_SET_MODE, (1, codec.MODE_GUIDED)) == d.MAV_RESULT_ACCEPTED
        self.tapping = False

    def close(self) -> dict:
        stats = self.sw.stop()
        self.proxy.close()
        self.link.close()
        return stats


def _play(session: Session, attacker: subprocess.Popen | None) -> dict:
    link = session.link
    modes_ok = []

    def on_tick(tick):
        time.sleep(0.02)  # lockstep does not care; it keeps the trial inside the attack window
        modes_ok.append(
            all(
                link.vehicles[s].mode == codec.MODE_GUIDED and link.vehicles[s].armed
                for s in range(1, len(tick.allies) + 1)
            )
        )

    rec = play_trial(link, SEED, max_ticks=TICKS, deadline=time.monotonic() + 60.0, on_tick=on_tick)
    return {"rec": rec, "modes_ok": modes_ok}


def test_forged_and_replayed_commands_move_nothing_and_are_counted(tmp_path):
    key_file = _key_file(tmp_path)
    # the clean run
    clean = Session(key_file)
    try:
        clean.warm_up()
        ref = _play(clean, None)
    finally:
        clean_stats = clean.close()
    assert ref["rec"].ticks == TICKS

    s = Session(key_file)
    attacker = None
    try:
        s.warm_up()
        assert s.captured, "the proxy saw none of the GCS's traffic"
        by_port = {p: "ally" for p in s.ports["allies"]} | {s.ports["clock"]: "clock"}
        to_vehicle = [(data, dest[1]) for data, dest in s.captured if dest[1] in by_port]
        rtl = [x for x in to_vehicle if codec.MODE_RTL in _command_modes(x[0])]
        assert rtl, "the signed RTL command was not captured"
        replays = rtl + to_vehicle[-40:]
        cfg = {
            **s.ports,
            "gcs": s.link.address[1],
            "duration_s": 4.0,
            "replays": [data.hex() for data, _ in replays],
            "replay_ports": [port for _, port in replays],
        }
        attacker = subprocess.Popen(
            [sys.executable, "-c", ATTACKER, json.dumps(cfg)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        assert attacker.stdout.readline().strip() == "attacking"
        time.sleep(0.3)
        got = _play(s, attacker)
        sent = json.loads(attacker.communicate(timeout=30)[0].strip().splitlines()[-1])
        assert attacker.returncode == 0
        time.sleep(0.3)
        s.link.pump(0.3)
        alive = s.sw.alive()
        link_stats = s.link.stats()
    finally:
        if attacker is not None and attacker.poll() is None:
            attacker.kill()
        stats = s.close()

    assert alive, "cuas swarm died"
    rec = got["rec"]
    # nothing moved: the very same trial as without the attacker
    assert rec.same_trajectory(ref["rec"]), "the attacker changed the trial"
    assert all(got["modes_ok"]) and len(got["modes_ok"]) == TICKS  # GUIDED and armed throughout
    # telemetry kept flowing to the real GCS: every tick, every ally's link up
    assert rec.ticks == TICKS and rec.link_down_ticks == 0
    # the counters show it
    ign = stats["ignored"]
    assert sent["forged_frames"] > 1000 and sent["replayed_frames"] > 100
    assert ign["replays_rejected"] >= sent["replayed_frames"] * 0.99, (ign, sent)
    assert ign["signing_rejected"] >= sent["forged_frames"] + ign["replays_rejected"] - 5, (ign, sent)
    assert clean_stats["ignored"].get("replays_rejected", 0) == 0
    assert link_stats["signing_rejected"] >= sent["forged_gcs"] * 0.99
    print(
        {
            "forged_frames_sent": sent["forged_frames"],
            "replayed_frames_sent": sent["replayed_frames"],
            "forged_at_gcs": sent["forged_gcs"],
            "swarm_signing_rejected": ign["signing_rejected"],
            "swarm_replays_rejected": ign["replays_rejected"],
            "gcs_signing_rejected": link_stats["signing_rejected"],
        }
    )


def _command_modes(data: bytes) -> set[int]:
    """The custom modes of the DO_SET_MODE commands in a datagram (signature not checked)."""
    d = codec.dialect()
    fr = codec.Framer(codec.make_mav(1, 1))
    out = set()
    for mid, _, _, m in fr.parse(data)[0]:
        if mid == 76 and m.command == d.MAV_CMD_DO_SET_MODE:
            out.add(int(m.param2))
    return out


# -- unauthenticated links say so, once --------------------------------------------------------


def _swarm_stderr(*extra: str) -> str:
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "gcs",
            "swarm",
            "--scenario",
            "decoy",
            "--lockstep",
            "--duration",
            "0.5",
            "--gcs",
            "127.0.0.1:9",
            *extra,
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    return r.stderr


def test_swarm_without_a_key_says_once_it_is_unauthenticated(tmp_path):
    err = _swarm_stderr()
    assert err.count("unauthenticated") == 1, err
    assert "unauthenticated" in err.splitlines()[0] or err.index("unauthenticated") < 200
    assert "unauthenticated" not in _swarm_stderr("--signing-key", str(_key_file(tmp_path)))


def test_cuas_gcs_without_a_key_says_once_it_is_unauthenticated(tmp_path):
    def run(*extra: str) -> str:
        r = subprocess.run(
            [
                sys.executable,
                "-m",
                "gcs",
                "gcs",
                "--no-record",
                "--quiet",
                "--connect-timeout",
                "0.3",
                "--listen",
                f"127.0.0.1:{free_udp_port()}",
                *extra,
            ],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert r.returncode == 2 and "no swarm heard" in r.stderr, r.stderr  # nobody there: a clean error
        return r.stderr

    err = run()  # (with a key it says nothing: test_gcs_link_without_a_key_... checks the link that prints it)
    assert err.count("unauthenticated") == 1 and "unauthenticated" in err.splitlines()[0], err


def test_gcs_link_without_a_key_says_once_it_is_unauthenticated(capfd):
    link = MavlinkLink("decoy", listen=("127.0.0.1", 0))
    try:
        link.pump(0.1)
        link.pump(0.1)
    finally:
        link.close()
    err = capfd.readouterr().err
    assert err.count("unauthenticated") == 1, err
    keyed = MavlinkLink("decoy", listen=("127.0.0.1", 0), signing_key=KEY)
    keyed.close()
    assert "unauthenticated" not in capfd.readouterr().err


def test_bad_key_file_is_a_one_line_error(tmp_path):
    bad = tmp_path / "short.key"
    bad.write_bytes(b"0123")
    r = subprocess.run(
        [sys.executable, "-m", "gcs", "swarm", "--signing-key", str(bad), "--duration", "0.1"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "32 bytes" in r.stderr and "Traceback" not in r.stderr


# -- nothing binds beyond loopback unless asked ----------------------------------------------------


@pytest.mark.skipif(not Path("/proc/self/net/udp").exists(), reason="needs Linux /proc/<pid>/net/udp")
def test_swarm_binds_loopback_only_unless_host_asks(tmp_path):
    with SwarmProcess("decoy", 9, seed=0) as sw:
        binds = udp_binds(sw.pid)
        ports = set(sw.ready["allies"] + sw.ready["sensors"] + [sw.ready["clock"], sw.ready["red_attacker"]])
        assert ports <= {p for _, p in binds}, (binds, ports)
        assert binds and all(a == "127.0.0.1" for a, _ in binds), binds
    with SwarmProcess("decoy", 9, seed=0, extra=("--host", "0.0.0.0")) as sw:  # the flag that asks for it
        binds = udp_binds(sw.pid)
        assert any(a == "0.0.0.0" for a, _ in binds), binds


def test_gcs_link_and_proxy_bind_loopback_by_default():
    link = MavlinkLink("decoy", listen=("127.0.0.1", 0), quiet=True)
    proxy = LossyProxy(link.address, FaultConfig()).start()
    try:
        mine = {link.sock.getsockname()[1], link.ctrl.getsockname()[1], proxy.listen[1]}
        binds = [b for b in udp_binds(_pid()) if b[1] in mine]
        assert len(binds) == 3 and all(a == "127.0.0.1" for a, _ in binds), binds
        import inspect

        assert inspect.signature(MavlinkLink).parameters["listen"].default[0] == "127.0.0.1"
    finally:
        proxy.close()
        link.close()


def _pid() -> int:
    import os

    return os.getpid()


@pytest.mark.skipif(not Path("/proc/self/net/udp").exists(), reason="needs Linux /proc/<pid>/net/udp")
def test_adsb_mirror_to_loopback_binds_loopback():
    """``cuas gcs --mirror 127.0.0.1:PORT``: a mirror to loopback targets binds 127.0.0.1. (Its
    socket used to be left unbound, so its first ``sendto`` bound it to 0.0.0.0; fixed.)"""
    import socket

    from gcs.app.station import AdsbMirror
    from policies.tracks import TrackArrays

    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    m = AdsbMirror([sink.getsockname()], rate_hz=0.0)
    try:
        m.update(TrackArrays.empty(), force=True)
        port = m.sock.getsockname()[1]
        binds = [b for b in udp_binds(_pid()) if b[1] == port]
        assert binds and all(a == "127.0.0.1" for a, _ in binds), binds
    finally:
        m.sock.close()
        sink.close()
