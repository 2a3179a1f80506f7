"""The viewer's own meshcat server: on loopback only, stopped by ``Viewer.close``, never outliving its parent."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
from urllib.parse import urlparse
from urllib.request import urlopen

import numpy as np
import pytest

from gcs.viewer import Scene, Viewer
from sim_vehicles.params import WorldParams
from tests.gcs.test_signals import alive, end_leftovers, is_loopback, listening, wait_until

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")


def test_the_viewer_listens_on_loopback_only_and_close_ends_its_server():
    v = Viewer(WorldParams())
    pid = v.server.pid
    try:
        assert alive(pid)
        socks = listening({pid})
        web = urlparse(v.url)
        assert web.hostname == "127.0.0.1"
        assert (pid, "127.0.0.1", web.port) in socks, socks  # the page and its websocket
        assert len(socks) >= 2, socks  # and the command socket
        assert all(is_loopback(addr) for _, addr, _ in socks), f"listening beyond loopback: {socks}"
        page = urlopen(v.url, timeout=10).read().decode("utf-8")  # the page with the overlay, and meshcat's script
        assert 'id="cuas-legend"' in page and 'src="main.min.js"' in page
        assert urlopen(v.url + "main.min.js", timeout=10).status == 200
    finally:
        v.close()
    assert not alive(pid), "Viewer.close left its server running"
    v.close()  # twice: nothing
    # a closed viewer draws nothing (and does not wait on the server it stopped)
    assert v.update(Scene(ally_pos_m=np.zeros((1, 2)), ally_heading_rad=np.zeros(1))) is False
    assert v.frames == 0


def test_the_host_asked_for_is_the_one_listened_on():
    v = Viewer(WorldParams(), host="127.0.0.2")  # all of 127/8 is loopback on Linux
    pid = v.server.pid
    try:
        web = urlparse(v.url)
        assert web.hostname == "127.0.0.2"
        socks = listening({pid})
        assert (pid, "127.0.0.2", web.port) in socks, socks
        # the command socket stays on 127.0.0.1 whatever the page's host
        assert {addr for _, addr, port in socks if port != web.port} == {"127.0.0.1"}, socks
    finally:
        v.close()
    assert not alive(pid)


CHILD = textwrap.dedent("""
    import sys, threading, time
    from gcs.viewer import Viewer
    from sim_vehicles.params import WorldParams
    box = []
    def start():
        box.append(Viewer(WorldParams(), out=sys.stderr))
    if sys.argv[1] == "thread":  # no parent-death signal then: EOF on the server's stdin must do it
        t = threading.Thread(target=start)
        t.start()
        t.join()
    else:
        start()
    print(box[0].server.pid, flush=True)
    time.sleep(60)
""")


@pytest.mark.parametrize("where", ["main", "thread"])
def test_the_server_ends_when_its_parent_is_killed(where):
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, where],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    server = None
    try:
        line = child.stdout.readline()
        assert line.strip().isdigit(), (line, child.poll())
        server = int(line)
        assert alive(server)
        child.send_signal(signal.SIGKILL)
        child.wait(10)
        assert wait_until(lambda: not alive(server), 10.0), "the viewer's server outlived its killed parent"
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(10)
        if server is not None:
            end_leftovers({server})
