"""The fused tracks for third-party MAVLink clients: ADSB_VEHICLE messages (``--mirror HOST:PORT``)."""

from __future__ import annotations

import math
import socket
import time
from collections.abc import Sequence

import numpy as np

from policies.tracks import TrackArrays
from sim_vehicles.protocol import codec

ADSB_FLAGS = 1 | 2 | 4 | 8 | 16  # coords, altitude, heading, velocity, callsign valid
ADSB_EMITTER_UAV = 14
ADSB_COMPID = 156  # MAV_COMP_ID_ADSB: the GCS's "ADS-B receiver" component of the fused tracks
ICAO_BASE = 0x7C0000  # track id k is ICAO address ICAO_BASE + k (a real-aircraft block, so clients trust emitter_type)


class AdsbMirror:
    """Sends the confirmed tracks as ADSB_VEHICLE (and a GCS HEARTBEAT) to other MAVLink clients.

    MAVProxy's ``adsb`` module, QGroundControl or any pymavlink client listening at one of the
    ``targets`` (``udpin:HOST:PORT``) shows them. Sent unsigned (those clients do not hold the
    link's key), from sysid 255, at most ``rate_hz`` times a second of wall time.
    """

    def __init__(
        self, targets: Sequence[tuple[str, int]], *, rate_hz: float = 2.0, bind_host: str | None = None
    ) -> None:
        self.targets = [tuple(t) for t in targets]
        self.min_interval_s = 1.0 / rate_hz if rate_hz > 0 else 0.0
        self.d = codec.dialect()
        self.mav = codec.make_mav(codec.GCS_SYSID, ADSB_COMPID, None)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if bind_host is None:  # loopback unless a target is elsewhere (then the flag asked for it)
            local = all(str(h) == "localhost" or str(h).startswith("127.") for h, _ in self.targets)
            bind_host = "127.0.0.1" if local else "0.0.0.0"
        self.sock.bind((bind_host, 0))
        self.sock.setblocking(False)
        self._last = -math.inf
        self._last_hb = -math.inf
        self.sent = 0

    def update(self, tracks: TrackArrays, *, force: bool = False) -> bool:
        now = time.monotonic()
        if not self.targets or (not force and now - self._last < self.min_interval_s):
            return False
        self._last = now
        d = self.d
        msgs = []
        if now - self._last_hb >= 1.0:
            self._last_hb = now
            msgs.append(
                d.MAVLink_heartbeat_message(d.MAV_TYPE_ADSB, d.MAV_AUTOPILOT_INVALID, 0, 0, d.MAV_STATE_ACTIVE, 3)
            )
        if len(tracks):
            lat, lon = codec.local_to_geodetic(tracks.pos_m)
            v = tracks.vel_m_s
            hdg = (np.degrees(np.arctan2(v[:, 0], v[:, 1])) % 360.0) * 100.0
            spd = np.hypot(v[:, 0], v[:, 1]) * 100.0
            alt_mm = int((codec.ORIGIN_ALT_M + codec.FLIGHT_ALT_M) * 1000)
            for k in range(len(tracks)):
                tid = int(tracks.ids[k])
                msgs.append(
                    d.MAVLink_adsb_vehicle_message(
                        ICAO_BASE + tid % 0x240000,
                        int(round(lat[k] * 1e7)),
                        int(round(lon[k] * 1e7)),
                        d.ADSB_ALTITUDE_TYPE_GEOMETRIC,
                        alt_mm,
                        int(hdg[k]) % 36000,
                        min(int(spd[k]), 65535),
                        0,
                        f"T{tid}"[:8].encode(),
                        ADSB_EMITTER_UAV,
                        0,
                        ADSB_FLAGS,
                        0,
                    )
                )
        buf = b""
        for m in msgs:
            p = codec.pack(self.mav, m)
            if buf and len(buf) + len(p) > 1400:
                self._send(buf)
                buf = b""
            buf += p
        if buf:
            self._send(buf)
        self.sent += len(msgs)
        return True

    def _send(self, buf: bytes) -> None:
        for t in self.targets:
            try:
                self.sock.sendto(buf, t)
            except OSError:
                pass  # a client that went away must never stop the loop

    def close(self) -> None:
        self.sock.close()
