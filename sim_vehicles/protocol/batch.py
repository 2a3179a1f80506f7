"""The swarm's batch of a tick: every payload it sends, in wire order, laid out for ``frame_batch``.

Per ground radar a CUAS_SENSOR_STATE, per ally a LOCAL_POSITION_NED, an ATTITUDE and a
CUAS_ALLY_STATE, then each endpoint's CUAS_DETECTIONS parts; the packets go endpoint by endpoint
(the radars, then the allies), each endpoint's head messages before its detections. The payloads
are written by field name into records of the dialect's layout (``tick_payloads``, compiled by
``sim_vehicles.protocol.kernels.tick``; ``CUAS_KERNELS=0`` runs this one).
"""

from __future__ import annotations

import numpy as np

from sim_vehicles.compiled import kernel
from sim_vehicles.protocol.detections import DetWire, detection_records
from sim_vehicles.protocol.framer import Framer
from sim_vehicles.protocol.records import DET_DTYPE, BatchHeads, BatchLayout, WorldValues
from sim_vehicles.protocol.units import FLIGHT_ALT_M, tick_ms
from sim_vehicles.protocol.views import wire_values

# the batch's five messages (its blocks) and, in that order, the fields it sets
BATCH_FIELDS = (
    (54002, (("tick", "u4"), ("x", "f4"), ("y", "f4"), ("heading_rad", "f4"), ("active", "u1"), ("det_parts", "u1"))),
    (32, (("time_boot_ms", "u4"), ("x", "f4"), ("y", "f4"), ("z", "f4"), ("vx", "f4"), ("vy", "f4"))),
    (30, (("time_boot_ms", "u4"), ("yaw", "f4"))),
    (54001, (("tick", "u4"), ("eo_rad", "f4"), ("reward", "f8"), ("flags", "u1"), ("det_parts", "u1"))),
    (
        54000,
        (
            ("tick", "u4"),
            ("res_mm", "u2"),
            ("dx", "i2"),
            ("dy", "i2"),
            ("part", "u1"),
            ("parts", "u1"),
            ("count", "u1"),
            ("info", "u1"),
        ),
    ),
)
RADAR, POSITION, ATTITUDE, ALLY, DETECTIONS = range(5)
_BATCH_LAYOUT: BatchLayout | None = None


def batch_fields(fr: Framer) -> BatchLayout:
    """``BATCH_FIELDS`` as the dialect lays them out: each message's payload size, its fields'
    byte offsets (``(5, 8)``) and the message ids; a field of another type than the batch writes
    (or CUAS_DETECTIONS not laid out as ``DET_DTYPE``) is a dialect that does not match this code."""
    global _BATCH_LAYOUT
    if _BATCH_LAYOUT is None:
        size, at = np.zeros(5, dtype=np.int64), np.zeros((5, 8), dtype=np.int64)
        for b, (mid, fields) in enumerate(BATCH_FIELDS):
            dt = fr.spec(mid).dtype
            size[b] = dt.itemsize
            for f, (name, kind) in enumerate(fields):
                ftype, off = dt.fields[name][:2]
                if ftype.base != np.dtype("<" + kind) and ftype.base != np.dtype(kind):
                    raise AssertionError(f"message {mid}: field {name} is {ftype}, the batch writes {kind}")
                at[b, f] = off
        if fr.spec(BATCH_FIELDS[DETECTIONS][0]).dtype != DET_DTYPE:
            raise AssertionError("CUAS_DETECTIONS is not laid out as DET_DTYPE")
        _BATCH_LAYOUT = BatchLayout(size, at, np.array([mid for mid, _ in BATCH_FIELDS], dtype=np.int64))
    return _BATCH_LAYOUT


def _block(layout: BatchLayout, b: int, n: int) -> np.ndarray:
    """``n`` zero payloads of block ``b`` as records of the fields the batch sets, at their offsets."""
    fields = BATCH_FIELDS[b][1]
    return np.zeros(
        n,
        dtype=np.dtype(
            {
                "names": [name for name, _ in fields],
                "formats": ["<" + k for _, k in fields],
                "offsets": layout.at[b, : len(fields)].tolist(),
                "itemsize": int(layout.size[b]),
            }
        ),
    )


@kernel("sim_vehicles.protocol.kernels:tick_payloads")
def tick_payloads(world: WorldValues, heads: BatchHeads, layout: BatchLayout):
    """A tick's batch from the world's wire values (``wire_values``) and its ``heads``: the
    payloads block by block (radar states, positions, attitudes, ally states, detections as
    ``detection_records`` writes them; fields not set are zero) in one buffer, and the packets,
    endpoint by endpoint. Returns ``payload, endpoint, msgid, pstart, psize``: packet ``k`` is
    ``payload[pstart[k]:pstart[k] + psize[k]]``, sent by endpoint ``endpoint[k]``."""
    n, n_gr = world.pos_m.shape[0], world.gr_pos_m.shape[0]
    cols, flags, endpoint_pos, endpoint, offsets, info = wire_values(world)
    bounds = np.concatenate(([0], np.cumsum(np.bincount(endpoint, minlength=n_gr + n)))).astype(np.int64)
    dets, parts = detection_records(heads.tick, DetWire(world.res_mm, endpoint, offsets, info, bounds))
    radar = _block(layout, RADAR, n_gr)
    radar["tick"], radar["x"], radar["y"] = heads.tick, world.gr_pos_m[:, 0], world.gr_pos_m[:, 1]
    radar["heading_rad"], radar["active"], radar["det_parts"] = heads.gr_heading_rad, heads.gr_active, parts[:n_gr]
    position = _block(layout, POSITION, n)
    position["time_boot_ms"], position["x"], position["y"], position["z"] = (
        heads.time_boot_ms,
        cols[0],
        cols[1],
        heads.z_m,
    )
    position["vx"], position["vy"] = cols[2], cols[3]
    attitude = _block(layout, ATTITUDE, n)
    attitude["time_boot_ms"], attitude["yaw"] = heads.time_boot_ms, cols[4]
    ally = _block(layout, ALLY, n)
    ally["tick"], ally["eo_rad"], ally["reward"] = heads.tick, cols[5], heads.ally_rewards
    ally["flags"], ally["det_parts"] = flags, parts[n_gr:]
    blocks = (radar, position, attitude, ally, dets)
    payload = np.concatenate([b.view(np.uint8).reshape(-1) for b in blocks])
    base = np.cumsum([0] + [b.nbytes for b in blocks])
    first = np.cumsum(parts) - parts
    packets = []  # (endpoint, block, row)
    for e in range(n_gr + n):
        own = [(RADAR, e)] if e < n_gr else [(POSITION, e - n_gr), (ATTITUDE, e - n_gr), (ALLY, e - n_gr)]
        packets += [(e, b, row) for b, row in own] + [(e, DETECTIONS, first[e] + j) for j in range(parts[e])]
    endpoint_of, block, row = np.array(packets, dtype=np.int64).reshape(-1, 3).T
    size = layout.size[block]
    return (payload, endpoint_of.copy(), layout.ids[block], base[block] + row * size, size)


def batch_payload(fr: Framer, args: tuple, tick: int, dt_s: float, gr_heading_rad, gr_active, ally_rewards) -> tuple:
    """A tick's batch in wire order (``tick_payloads``) from ``vehicles.wire_args`` (the
    ``WorldValues``): ``payload, endpoint, msgid, pstart, psize`` for ``frame_batch``."""
    heads = BatchHeads(
        int(tick),
        tick_ms(tick, dt_s),
        -FLIGHT_ALT_M,
        np.asarray(gr_heading_rad, dtype=np.float64),
        np.asarray(gr_active, dtype=np.bool_),
        np.asarray(ally_rewards, dtype=np.float64),
    )
    world = args if isinstance(args, WorldValues) else WorldValues(*args)
    return tick_payloads(world, heads, batch_fields(fr))
