"""The link benchmark's socket floor: a bounded exchange over loopback that stops by itself."""

import math

from gcs.link.bench import floor


def test_the_socket_floor_exchanges_every_datagram_and_reports_a_rate():
    rate = floor(3, 4, 60, 300, 200)  # raises TimeoutError if a datagram went missing
    assert math.isfinite(rate) and rate > 0
