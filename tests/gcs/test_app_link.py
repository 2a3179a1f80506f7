"""The ground station over the real MAVLink link to a swarm served from a thread (free ports)."""

from __future__ import annotations

import threading

from gcs import console as C
from gcs.app.station import Crew, Station, StationConfig
from gcs.link.mavlink import MavlinkLink
from policies.script_source import ScriptSource
from policies.supervision import Source
from sim_vehicles.protocol import codec
from sim_vehicles.scenario import load_scenario
from sim_vehicles.swarm import Swarm, SwarmConfig
from tests.gcs.conftest import free_udp_port


def test_an_ally_lost_over_the_link_is_replaced(tmp_path):
    """Real time: drone 1 chases the threat for the operator, then stops its heartbeats
    (MAV_CMD_SET_MESSAGE_INTERVAL HEARTBEAT -1, over the link): after 3 s it is out of the
    assignment and its target goes to another drone."""
    port = free_udp_port()
    sc = load_scenario("decoy")
    sw = Swarm(SwarmConfig(scenario="decoy", gcs=("127.0.0.1", port), lockstep=False, speedup=10.0))
    stop = threading.Event()
    th = threading.Thread(target=sw.run, kwargs={"stop": stop.is_set, "duration_s": 100.0}, daemon=True)
    th.start()
    link = MavlinkLink(sc, listen=("127.0.0.1", port), quiet=True)
    try:
        st = Station(
            link,
            Crew(link, sc),
            StationConfig(record=str(tmp_path / "runs"), status=False, max_ticks=90),
            sources=C.Sources([ScriptSource("@5 assign 1 bearing 0 45\n", "t.cuas")]),
        )
        seen = {}
        orig_before, orig_after = st.before_act, st.after_act

        def before_act(tick, tracks):
            if int(tick.status.tick) == 20:
                d = codec.dialect()
                assert link.command_long(1, d.MAV_CMD_SET_MESSAGE_INTERVAL, (0, -1)) == d.MAV_RESULT_ACCEPTED
            orig_before(tick, tracks)

        def after_act(tick, tracks, actions, decision):
            a = orig_after(tick, tracks, actions, decision)
            seen[int(tick.status.tick)] = (
                st.decision.target_id.copy(),
                tick.allies.link_up.copy(),
                st.decision.assign_source.copy(),
            )
            return a

        st.before_act, st.after_act = before_act, after_act
        res = st.run_trial(3)
        st.close()
    finally:
        stop.set()
        th.join(5.0)
        sw.close()
        link.close()
    assert res.clock == "realtime"
    assert seen[19][0][0] >= 0 and seen[19][1][0]  # drone 1 up and chasing a track before
    lost = [e for e in res.lost_links if e["event"] == "lost"]
    assert lost and lost[0]["drone"] == 1 and lost[0]["tick"] > 20, res.lost_links
    assert res.reassigned == 1 and lost[0]["to"] >= 2
    k, to = lost[0]["tick"], lost[0]["to"] - 1
    targets, up, _ = seen[k]
    assert not up[0] and all(seen[t][0][0] == -1 for t in seen if t >= k)  # out of the assignment from then on
    assert st.orders.designation[0] is None and st.orders.designation[to] is not None  # the operator's order moved
    assert any(seen[t][2][to] == Source.OPERATOR for t in seen if t >= k)  # and the new drone flies it
