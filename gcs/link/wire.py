"""The link's wire vocabulary: the message ids it reads, the payload layouts of the per-tick
messages (checked against the dialect when a ``MavlinkLink`` starts), and the clock's status.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sim_vehicles.protocol import codec

ID_HEARTBEAT, ID_ATTITUDE, ID_LPN, ID_ACK, ID_PARAM_VALUE = 0, 30, 32, 77, 22
ID_DET, ID_ALLY, ID_SENSOR, ID_STATUS, ID_SCENARIO = 54000, 54001, 54002, 54006, codec.ID_SCENARIO
STATE_REALTIME = 4  # CUAS_TRIAL_STATUS.state of a swarm that ticks by itself


# wire layouts of the per-tick messages (checked against the dialect at start)
LPN_DTYPE = np.dtype(
    [("time_boot_ms", "<u4"), ("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("vx", "<f4"), ("vy", "<f4"), ("vz", "<f4")]
)
ATT_DTYPE = np.dtype(
    [
        ("time_boot_ms", "<u4"),
        ("roll", "<f4"),
        ("pitch", "<f4"),
        ("yaw", "<f4"),
        ("rollspeed", "<f4"),
        ("pitchspeed", "<f4"),
        ("yawspeed", "<f4"),
    ]
)
ALLY_DTYPE = np.dtype([("reward", "<f8"), ("tick", "<u4"), ("eo_rad", "<f4"), ("flags", "u1"), ("det_parts", "u1")])
ALLY_TICK_AT, ALLY_PARTS_AT = ALLY_DTYPE.fields["tick"][1], ALLY_DTYPE.fields["det_parts"][1]
# the per-tick messages, filed in bulk (``MavlinkLink._flush``), and where their tick is
HOT_IDS = np.array([ID_LPN, ID_ATTITUDE, ID_ALLY, ID_DET, ID_SENSOR], dtype=np.int64)
HOT_TICK_AT = np.array([0, 0, ALLY_TICK_AT, 0, 0], dtype=np.int64)  # LPN/ATT: time_boot_ms


class Status(NamedTuple):
    """CUAS_TRIAL_STATUS: the clock's report that closes a tick's batch."""

    request_id: int
    tick: int
    team_reward: float
    dt_s: float
    n_allies: int
    n_sensors: int
    neutralized: int
    allies_lost: int
    n_msgs: int
    outcome: int
    state: int
    session: int
    trial: int

    @property
    def key(self) -> tuple[int, int]:
        return self.session, self.trial
