"""The link benchmark's socket floor: a bounded exchange over loopback that stops by itself."""

import math

from gcs.link.bench import floor


def test_the_socket_floor_exchanges_every_datagram_and_reports_a_rate():
    rate = floor(3, 4, 60, 300, 200)  # raises TimeoutError if a datagram went missing
    assert math.isfinite(rate) and rate > 0


def test_measure_drives_the_swarm_with_and_without_busy_polling():
    from gcs.link.bench import measure

    for bp in (None, 0.0):
        r = measure("decoy", 40, busy_poll_s=bp)
        assert r["ticks_per_s"] > 0 and r["retransmits"] == 0
        # 5 allies and a radar: a datagram each way per vehicle, plus the clock's (and, out, the
        # GCS heartbeat to the 7 systems once a second: a fraction of a datagram per tick)
        heartbeats = 7 * (40 / r["ticks_per_s"] + 1) / 40  # at most, per tick
        assert 7 <= r["datagrams_out_per_tick"] <= 7 + heartbeats and r["datagrams_in_per_tick"] >= 7
        assert all(math.isfinite(r[k]) and r[k] >= 0 for k in ("cpu_ms_per_tick_gcs", "cpu_ms_per_tick_swarm"))
