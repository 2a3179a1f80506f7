"""The test tiers, and the markers that select them.

- unit (no marker): in-process tests, no child process and no socket of the internet families.
- ``integration``: a test that starts a process (the ``cuas`` CLI, a swarm, Chromium, MAVProxy,
  ``lint-imports``, a worker pool) or talks UDP/TCP over loopback. Marked here, by module
  (``INTEGRATION_MODULES``) or by fixture (``INTEGRATION_FIXTURES``), or in the test file with
  ``@pytest.mark.integration`` where a module mixes both. ``make test`` runs it with the unit tier;
  ``-m 'not integration'`` runs the unit tier alone.
- ``timing``: an assertion on the machine's speed (ticks/s, ms per tick, a speed-up ratio, a wall-clock
  bound on a quick call), which a loaded machine breaks without any bug. Kept out of the default run
  (``addopts``); ``make test-timing`` runs it. The correctness part of such a test stays in a test of its own.
- ``slow``: long tests (minutes each), out of the default run; ``-m slow`` runs them.

``pytest --tier-audit`` checks the marks (it watches ``subprocess``, ``os.fork``/``posix_spawn`` and the
internet sockets' bind/connect/sendto): a test that starts a process or opens an internet socket
without the integration mark fails the run; the in-process tests of the integration modules are listed.
"""

from __future__ import annotations

import os
import socket
import subprocess
import threading

import pytest

# modules whose tests start a process or talk over loopback (paths from tests/); a few in-process tests among
# them are counted with them (`--tier-audit` lists them)
INTEGRATION_MODULES = {
    "gcs/test_adversary.py",
    "gcs/test_app_link.py",
    "gcs/test_cli.py",
    "gcs/test_cli_run.py",
    "gcs/test_cli_track.py",
    "gcs/test_cli_train_eval.py",
    "gcs/test_cli_user_errors.py",
    "gcs/test_console_pty.py",
    "gcs/test_faults.py",
    "gcs/test_faults_app.py",
    "gcs/test_faults_link.py",
    "gcs/test_fleet_link.py",
    "gcs/test_fuzz_live.py",
    "gcs/test_link_bench.py",
    "gcs/test_link_equivalence.py",
    "gcs/test_link_mavlink.py",
    "gcs/test_link_receive.py",
    "gcs/test_mavlogdump.py",
    "gcs/test_readme_tour.py",
    "gcs/test_signals.py",
    "gcs/test_third_party_mavlogdump.py",
    "gcs/test_third_party_mavproxy.py",
    "gcs/test_third_party_mavsdk.py",
    "gcs/test_third_party_pymavlink.py",
    "gcs/test_viewer_server.py",
    "policies/test_bench.py",
    "sim_vehicles/test_cli_world.py",
    "sim_vehicles/test_redlink.py",
    "sim_vehicles/test_swarm_cli.py",
    "sim_vehicles/test_swarm_intake.py",
    "test_layers.py",
}

# fixtures that give a test a loopback port, or the outputs of a process (a module-scoped run)
INTEGRATION_FIXTURES = {"udp_port", "swept"}

# the expensive module-scoped fixtures (a training, a sweep, a recorded run, the README tour), by module:
# under `pytest -n N --dist loadgroup` (make test) the tests that use one stay on one worker, so that it is built
# once; a test using several goes with the first named. The other tests of those modules are spread as any.
SHARED_FIXTURES = {
    "gcs/test_cli_run.py": ("decoy_runs",),
    "gcs/test_cli_train_eval.py": ("run_dir",),
    "gcs/test_mavlogdump.py": ("tlog",),
    "gcs/test_readme_tour.py": ("tour",),  # one directory the tour's commands run in, in the README's order
    "policies/test_experiment.py": ("swept",),
}

_TESTS_DIR = os.path.dirname(os.path.abspath(__file__))


def _rel(item: pytest.Item) -> str:
    return os.path.relpath(str(item.path), _TESTS_DIR).replace(os.sep, "/")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark the integration tests and the worker groups; then order the modules for the workers.

    The grouped modules first, the other integration modules next, the unit modules last (a module's
    tests stay together, in their order): the long indivisible pieces start early and the many short
    unit tests fill the workers' ends, so that two workers finish close together.
    """
    rank: dict[str, int] = {}
    for item in items:
        rel = _rel(item)
        names = getattr(item, "fixturenames", ())
        if rel in INTEGRATION_MODULES or INTEGRATION_FIXTURES.intersection(names):
            item.add_marker(pytest.mark.integration)
        shared = [f for f in SHARED_FIXTURES.get(rel, ()) if f in names]
        if shared:
            item.add_marker(pytest.mark.xdist_group(f"{rel}::{shared[0]}"))
        integration = item.get_closest_marker("integration") is not None
        rank[rel] = min(rank.get(rel, 2), 0 if rel in SHARED_FIXTURES else 1 if integration else 2)
    items.sort(key=lambda item: rank[_rel(item)])  # stable: the order within a rank is the collection's


# -- the audit of the integration marks (--tier-audit) ------------------------------------------------


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--tier-audit",
        action="store_true",
        help="fail a test whose integration mark does not match what it did (a process, an internet socket)",
    )


class _Audit:
    """Records, per test, whether it (or a thread it started) spawned a process or used an internet socket."""

    INET = (socket.AF_INET, socket.AF_INET6)

    def __init__(self) -> None:
        self.current: str | None = None
        self.seen: dict[str, set[str]] = {}
        self.lock = threading.Lock()

    def note(self, what: str) -> None:
        if self.current is not None:
            with self.lock:
                self.seen.setdefault(self.current, set()).add(what)

    def install(self, mp: pytest.MonkeyPatch) -> None:
        audit = self
        popen_init = subprocess.Popen.__init__

        def popen(self, *a, **kw):
            audit.note("process")
            popen_init(self, *a, **kw)

        mp.setattr(subprocess.Popen, "__init__", popen)
        for name in ("fork", "forkpty", "posix_spawn", "posix_spawnp"):
            if hasattr(os, name):
                mp.setattr(os, name, self._wrap(getattr(os, name), "process"))
        for name in ("bind", "connect", "connect_ex", "sendto"):
            orig = getattr(socket.socket, name)

            def sock(self, *a, _orig=orig, **kw):
                if self.family in audit.INET:
                    audit.note("socket")
                return _orig(self, *a, **kw)

            mp.setattr(socket.socket, name, sock)

    def _wrap(self, fn, what):
        def wrapped(*a, **kw):
            self.note(what)
            return fn(*a, **kw)

        return wrapped


_AUDIT = pytest.StashKey[_Audit]()


def pytest_configure(config: pytest.Config) -> None:
    if config.getoption("--tier-audit"):
        audit = _Audit()
        audit.mp = pytest.MonkeyPatch()
        audit.install(audit.mp)
        config.stash[_AUDIT] = audit


def pytest_unconfigure(config: pytest.Config) -> None:
    audit = config.stash.get(_AUDIT, None)
    if audit is not None:
        audit.mp.undo()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_setup(item: pytest.Item):
    audit = item.config.stash.get(_AUDIT, None)
    if audit is not None:
        audit.current = item.nodeid
    return (yield)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item: pytest.Item):
    try:
        return (yield)
    finally:
        audit = item.config.stash.get(_AUDIT, None)
        if audit is not None:
            did = sorted(audit.seen.get(item.nodeid, ()))
            marked = item.get_closest_marker("integration") is not None
            by_fixture = INTEGRATION_FIXTURES.intersection(getattr(item, "fixturenames", ()))
            if did and not marked:
                item.user_properties.append(("tier_audit", f"FAIL not marked integration, but did {did}"))
            elif marked and not did and not by_fixture:  # a module-scoped fixture's work shows on its first test only
                item.user_properties.append(("tier_audit", "note: in-process, counted with its integration module"))


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    for key, value in report.user_properties:
        if key == "tier_audit" and report.when == "call":
            _found.append((report.nodeid, value))


_found: list[tuple[str, str]] = []


def _failures() -> int:
    return sum(what.startswith("FAIL") for _, what in _found)


def pytest_terminal_summary(terminalreporter, exitstatus, config: pytest.Config) -> None:
    if not config.getoption("--tier-audit"):
        return
    terminalreporter.section("tier audit")
    for nodeid, what in sorted(_found, key=lambda f: (not f[1].startswith("FAIL"), f[0])):
        terminalreporter.write_line(f"{nodeid}: {what}")
    terminalreporter.write_line(
        f"{_failures()} tests not marked integration that are; "
        f"{len(_found) - _failures()} in-process tests in integration modules"
    )


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    if session.config.getoption("--tier-audit") and _failures() and exitstatus == 0:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
