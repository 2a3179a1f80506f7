"""Soak: the ``overloaded`` scenario (50 allies vs 100 enemies) in real time through a lossy link.

Three processes on loopback, as a user would run them::

    cuas swarm --scenario overloaded --seed S --speedup X --gcs 127.0.0.1:PROXY --json
    python -m gcs.faults --listen 127.0.0.1:PROXY --forward 127.0.0.1:GCS --loss L --seed S --json
    cuas gcs --listen 127.0.0.1:GCS --episodes N --max-ticks K --record DIR --console --json

The lossy proxy (``gcs/faults.py``) drops ``--loss`` of the datagrams both ways (swarm -> GCS is
its ``up`` direction). The GCS plays trials of at most ``--max-ticks`` ticks one after another
until the recorded trials hold ``--minutes-sim`` of simulated time (dt is 1 s a tick); then this
script types ``quit`` on the GCS's console (its stdin, a pipe): the trial in play ends
``aborted``, recorded like the others, and the GCS exits with its ``--json`` summary.

Every ``--sample-s`` seconds, and at every trial's end: the resident memory (VmRSS of
/proc/PID/status) of the swarm, the GCS and the proxy, the trial store's size (``trials.sqlite``
and its ``-wal``/``-shm``), the tlogs' and plots' sizes, the trials recorded and their ticks.

The GCS loop's latency is what ``cuas bench gcs`` measures (``gcs/app/bench.py``): per tick, from
the arrival of the tick's last datagram to the sending of its last setpoint. ``cuas gcs --json``
does not report it, but the GCS's own tlog of each trial is written by the same socket tap that
times it (``station.TlogTap``: every packet in and out, stamped as it is read or sent), so it is
read back from there: per burst of setpoints, the stamp of its last SET_POSITION_TARGET_LOCAL_NED
minus the stamp of the last packet received before it (checked against the station's own
``loop_ms`` in process: the same values to 2 us). The first ``WARM_TICKS`` of each trial are
left out, as the bench leaves out its first ticks. A tick the GCS never gets whole (in real time
a lost datagram is not sent again) gets no setpoints: the ticks answered are counted too.

The JSON (``--out``, default ``docs/results/soak-DATE.json``) has the samples, each trial, the
proxy's counters, the machine's calibration (``gcs.cli.bench.calibration``, as in the other
``docs/results`` JSONs) before and after, and a verdict: RSS slope per trial of each process
(trials 2.., the first being the warm-up), the store's growth per tick in the first and second
half of the trials (linear, nothing beyond what the trials record), every trial played recorded
and finished with its ticks. Not part of ``make test``: ``.venv/bin/python bench/soak.py``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import random
import re
import select
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from datetime import date
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gcs.cli.bench import calibration  # noqa: E402  (the same figures as the other docs/results JSONs)
from gcs.faults import free_udp_port  # noqa: E402  (ports outside the ephemeral range)

WARM_TICKS = 5  # of each trial, left out of the loop percentiles (cuas bench gcs leaves out its first 5)
RSS_SLOPE_MAX_MB = 0.5  # per trial: above it a process's memory is taken to grow with the trials
STORE_RATE_RATIO_MAX = 1.5  # the store's bytes per tick, second half of the trials over the first
GCS_SYSID, SETPOINT_MSGID = 255, 84
SILENT = re.compile(r"tick (\d+) \| no tick from the swarm for (\d+) s")  # the GCS's status line when starved


# -- small helpers -------------------------------------------------------------------------------


def rss_kb(pid: int) -> int | None:
    """VmRSS of a live process, kB (None once it is gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def size_of(paths) -> int:
    total = 0
    for p in paths:
        try:
            total += p.stat().st_size
        except OSError:
            pass
    return total


def dir_size(d: Path) -> int:
    return size_of(p for p in d.rglob("*") if p.is_file()) if d.is_dir() else 0


def store_files(record: Path) -> list[Path]:
    return [record / "trials.sqlite", record / "trials.sqlite-wal", record / "trials.sqlite-shm"]


def store_pages_bytes(record: Path) -> int | None:
    """The store's logical size (page_count x page_size as a reader sees it, WAL included): what
    the trials hold, whatever the WAL file's size (reused, never shrunk, between checkpoints)."""
    db = record / "trials.sqlite"
    if not db.exists():
        return None
    try:
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5.0)
        try:
            return con.execute("PRAGMA page_count").fetchone()[0] * con.execute("PRAGMA page_size").fetchone()[0]
        finally:
            con.close()
    except sqlite3.Error:
        return None


def recorded(record: Path, *, with_samples: bool = False) -> list[dict]:
    """The store's trials (read-only; the GCS writes meanwhile, WAL mode lets both). Counting
    the samples scans their table: only for the report, not while the soak runs."""
    db = record / "trials.sqlite"
    if not db.exists():
        return []
    try:
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5.0)
    except sqlite3.Error:
        return []
    try:
        rows = con.execute("SELECT id, seed, outcome, ticks, ended_at, tlog_path FROM trials ORDER BY id").fetchall()
        samples = (
            dict(con.execute("SELECT trial_id, count(*) FROM samples GROUP BY trial_id").fetchall())
            if with_samples
            else {}
        )
    except sqlite3.Error:
        return []
    finally:
        con.close()
    return [
        {
            "id": r[0],
            "seed": r[1],
            "outcome": r[2],
            "ticks": r[3],
            "finished": r[4] is not None,
            "tlog": r[5],
            "samples": samples.get(r[0]),
        }
        for r in rows
    ]


def tlog_loop_ms(path: str | Path) -> tuple[np.ndarray, int]:
    """The ticks the GCS answered in one trial's tlog (8-byte big-endian microseconds, then the
    packet), and per answered tick the station's ``loop_ms`` read back from it: from the last
    packet received before the tick's first SET_POSITION_TARGET_LOCAL_NED to its last one (a
    setpoint's ``time_boot_ms`` is its tick's). The first tick of a trial has no packet in
    before it in the trial's tlog (it was read before the file opened): no latency."""
    data = Path(path).read_bytes()
    o, n = 0, len(data)
    last_in = None
    spans: dict[int, list] = {}  # tick stamp -> [last packet in before its first setpoint, its last setpoint]
    while o + 8 + 10 <= n:
        stamp = int.from_bytes(data[o : o + 8], "big")
        o += 8
        magic = data[o]
        if magic == 0xFD:
            head, plen = 10, data[o + 1]
            size = 12 + plen + (13 if data[o + 2] & 1 else 0)
            sysid, msgid = data[o + 5], data[o + 7] | data[o + 8] << 8 | data[o + 9] << 16
        elif magic == 0xFE:
            head, plen = 6, data[o + 1]
            size = 8 + plen
            sysid, msgid = data[o + 3], data[o + 5]
        else:  # not a packet: the file is cut here (a trial killed mid-write)
            break
        if o + size > n:
            break
        if sysid == GCS_SYSID:
            if msgid == SETPOINT_MSGID:
                tb = int.from_bytes(data[o + head : o + head + min(plen, 4)].ljust(4, b"\0"), "little")
                span = spans.get(tb)
                if span is None:
                    spans[tb] = [last_in, stamp]
                else:
                    span[1] = stamp
        else:
            last_in = stamp
        o += size
    loop = [(b - a) / 1000.0 for a, b in (spans[k] for k in sorted(spans)) if a is not None]
    return np.asarray(loop, dtype=float), len(spans)


def pct(x: np.ndarray, q: float) -> float | None:
    return round(float(np.percentile(x, q)), 3) if x.size else None


def slope(xs, ys) -> float | None:
    """Least-squares slope of ys on xs (None with fewer than 3 points)."""
    xs, ys = np.asarray(xs, dtype=float), np.asarray(ys, dtype=float)
    if xs.size < 3 or np.ptp(xs) == 0:
        return None
    return float(np.polyfit(xs, ys, 1)[0])


class LineLog:
    """A child's stream read by a daemon thread into a file and a list of its last lines."""

    def __init__(self, stream, path: Path) -> None:
        self.lines: list[str] = []
        self.f = open(path, "w")
        self.t = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self.t.start()

    def _read(self, stream) -> None:
        for line in stream:
            self.f.write(line)
            self.f.flush()
            self.lines.append(line.rstrip("\n"))
            del self.lines[:-200]

    def close(self) -> None:
        self.t.join(5.0)
        self.f.close()


# -- the soak ----------------------------------------------------------------------------------


def _commit() -> str:
    """The commit of the code measured, "+dirty" when tracked files differ from it."""
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    dirty = subprocess.run(
        ["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"], capture_output=True, text=True
    )
    return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


def run(args: argparse.Namespace) -> dict:
    cuas = str(Path(sys.executable).with_name("cuas"))
    if not Path(cuas).is_file():
        cuas = "cuas"
    work = Path(args.work) if args.work else Path("/tmp") / f"cuas-soak-{os.getpid()}"
    work.mkdir(parents=True, exist_ok=True)
    record = work / "runs"
    dt_s = 1.0  # the overloaded scenario's dt (Table I)
    target_ticks = int(math.ceil(args.minutes_sim * 60.0 / dt_s))
    episodes = int(math.ceil(target_ticks / args.max_ticks)) * 2 + 5  # a ceiling: the script quits at the target
    expected_wall = target_ticks * dt_s / args.speedup
    budget_s = 3.0 * expected_wall + 30.0 * episodes / 2 + 120.0
    rng = random.Random(os.getpid())
    gcs_port, proxy_port = free_udp_port(rng), free_udp_port(rng)
    env = dict(os.environ, MPLBACKEND="Agg")
    calib_start = calibration()
    started = time.time()
    procs: dict[str, subprocess.Popen] = {}
    logs: list[LineLog] = []
    samples: list[dict] = []
    trial_samples: list[dict] = []
    quit_sent_at = None
    stalled = None
    error = None
    gcs_json = None
    proxy_stats = None
    swarm_ready = None
    try:
        procs["proxy"] = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "gcs.faults",
                "--listen",
                f"127.0.0.1:{proxy_port}",
                "--forward",
                f"127.0.0.1:{gcs_port}",
                "--loss",
                f"{args.loss:g}",
                "--seed",
                str(args.seed),
                "--duration",
                f"{budget_s + 60:.0f}",
                "--json",
            ],
            cwd=work,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=open(work / "proxy.log", "w"),
            text=True,
        )
        procs["gcs"] = subprocess.Popen(
            [
                cuas,
                "gcs",
                "--listen",
                f"127.0.0.1:{gcs_port}",
                "--episodes",
                str(episodes),
                "--max-ticks",
                str(args.max_ticks),
                "--record",
                str(record),
                "--tactic",
                args.tactic,
                "--policy",
                args.policy,
                "--console",
                "--json",
                "--connect-timeout",
                "60",
            ],
            cwd=work,
            env=env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        gcs_err = LineLog(procs["gcs"].stderr, work / "gcs.log")
        logs.append(gcs_err)
        procs["swarm"] = subprocess.Popen(
            [
                cuas,
                "swarm",
                "--scenario",
                "overloaded",
                "--seed",
                str(args.seed),
                "--speedup",
                f"{args.speedup:g}",
                "--gcs",
                f"127.0.0.1:{proxy_port}",
                "--json",
            ],
            cwd=work,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=open(work / "swarm.log", "w"),
            text=True,
        )
        r, _, _ = select.select([procs["swarm"].stdout], [], [], 60.0)
        if not r:
            raise RuntimeError("cuas swarm did not print its ready line within 60 s")
        swarm_ready = json.loads(procs["swarm"].stdout.readline())
        t0 = time.monotonic()
        finished_seen = 0
        next_sample = t0
        while True:
            now = time.monotonic()
            if procs["gcs"].poll() is not None:
                break
            if now - t0 > budget_s:
                raise RuntimeError(f"over the wall-time budget of {budget_s:.0f} s")
            if quit_sent_at is not None and now - t0 - quit_sent_at > 60.0:
                raise RuntimeError("cuas gcs did not exit within 60 s of quit")
            if procs["swarm"].poll() is not None:
                raise RuntimeError(f"cuas swarm exited {procs['swarm'].returncode} mid-soak")
            last_status = next((ln for ln in reversed(gcs_err.lines[-10:]) if ln.startswith("tick ")), "")
            silent = SILENT.match(last_status)
            if stalled is None and silent is not None and int(silent.group(2)) >= args.stall_s:
                # the GCS has had no tick it could use for that long: the soak ends here (quit, below)
                stalled = {
                    "at_s": round(now - t0, 1),
                    "tick": int(silent.group(1)),
                    "silent_s": int(silent.group(2)),
                    "trials_finished": finished_seen,
                    "line": silent.group(0),
                }
                print(f"  {now - t0:6.0f} s  the GCS stalled: {silent.group(0)}; quitting", flush=True)
            trials = recorded(record)
            done = [t for t in trials if t["finished"]]
            boundary = len(done) > finished_seen
            if now >= next_sample or boundary:
                s = sample(procs, record, work, now - t0, trials, gcs_err.lines)
                samples.append(s)
                if boundary:
                    finished_seen = len(done)
                    trial_samples.append({**s, "trials_finished": finished_seen})
                    print(
                        f"  {now - t0:6.0f} s  trial {finished_seen} recorded ({done[-1]['outcome']}, "
                        f"{done[-1]['ticks']} ticks; {sum(t['ticks'] for t in done)}/{target_ticks} ticks)  "
                        f"RSS swarm {fmt_mb(s['rss_kb']['swarm'])} gcs {fmt_mb(s['rss_kb']['gcs'])}  "
                        f"store {s['store_bytes'] / 1e6:.1f} MB",
                        flush=True,
                    )
                next_sample = now + args.sample_s
            if quit_sent_at is None and (stalled is not None or sum(t["ticks"] for t in done) >= target_ticks):
                procs["gcs"].stdin.write("quit\n")
                procs["gcs"].stdin.flush()
                quit_sent_at = now - t0
            time.sleep(0.5)
        out = procs["gcs"].stdout.read()  # its stderr is the LineLog's to read
        procs["gcs"].wait(60)
        lines = [ln for ln in out.splitlines() if ln.strip()]
        gcs_json = json.loads(lines[-1]) if lines else None
        samples.append(sample(procs, record, work, time.monotonic() - t0, recorded(record), gcs_err.lines))
    except Exception as exc:  # reported in the JSON (verdict not ok), with what was sampled until then
        error = f"{type(exc).__name__}: {exc}"
        print(f"soak: {error}", file=sys.stderr, flush=True)
    finally:
        # SIGTERM ends the swarm and the GCS normally (exit 0); the proxy prints its counters on SIGINT
        for name, sig in (("gcs", signal.SIGTERM), ("swarm", signal.SIGTERM), ("proxy", signal.SIGINT)):
            p = procs.get(name)
            if p is not None and p.poll() is None:
                p.send_signal(sig)
        for name in ("gcs", "swarm", "proxy"):
            p = procs.get(name)
            if p is None:
                continue
            try:
                p.wait(20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(10)
            o = p.stdout.read() if name == "proxy" else ""
            for f in (p.stdin, p.stdout):
                if f is not None:
                    f.close()
            if name == "proxy" and o:
                try:
                    proxy_stats = json.loads(o.strip().splitlines()[-1])
                except (ValueError, IndexError):
                    pass
        for log in logs:
            log.close()
    res = report(
        args,
        work,
        record,
        samples,
        trial_samples,
        gcs_json,
        proxy_stats,
        swarm_ready,
        calib_start,
        started,
        target_ticks,
        episodes,
        quit_sent_at,
        {k: p.returncode for k, p in procs.items()},
    )
    res["stalled"] = stalled
    res["error"] = error
    res["verdict"]["no_stall"] = stalled is None
    res["verdict"]["no_error"] = error is None
    res["verdict"]["ok"] = all(v for k, v in res["verdict"].items() if k != "ok")
    return res


def gcs_lines_all(work: Path) -> list[str]:
    try:
        return (work / "gcs.log").read_text().splitlines()
    except OSError:
        return []


def fmt_mb(kb) -> str:
    return "-" if kb is None else f"{kb / 1024:.0f} MB"


def sample(procs, record: Path, work: Path, t_s: float, trials: list[dict], gcs_lines: list[str]) -> dict:
    status = next((ln for ln in reversed(gcs_lines) if ln.startswith("tick ")), "")
    return {
        "t_s": round(t_s, 2),
        "rss_kb": {k: rss_kb(p.pid) for k, p in procs.items()},
        "store_bytes": size_of(store_files(record)),
        "store_pages_bytes": store_pages_bytes(record),
        "store_files": {p.name: size_of([p]) for p in store_files(record)},
        "tlogs_bytes": dir_size(record / "tlogs"),
        "plots_bytes": dir_size(record / "plots"),
        "trials_recorded": len(trials),
        "trials_finished": sum(t["finished"] for t in trials),
        "ticks_recorded": sum(t["ticks"] for t in trials),
        "status": status,
    }


def report(
    args,
    work,
    record,
    samples,
    trial_samples,
    gcs_json,
    proxy_stats,
    swarm_ready,
    calib_start,
    started,
    target_ticks,
    episodes,
    quit_sent_at,
    exits,
) -> dict:
    trials = recorded(record, with_samples=True)
    played = (gcs_json or {}).get("trials") or ([gcs_json] if gcs_json and "trial_id" in gcs_json else [])
    per_trial = []
    all_loop = []
    answered_total = 0
    for t in trials:
        loop, answered = tlog_loop_ms(t["tlog"]) if t["tlog"] and Path(t["tlog"]).is_file() else (np.zeros(0), 0)
        answered_total += answered
        warm = loop[WARM_TICKS:]
        all_loop.append(warm)
        per_trial.append(
            {
                "id": t["id"],
                "seed": t["seed"],
                "outcome": t["outcome"],
                "ticks": t["ticks"],
                "ticks_answered": answered,
                "samples": t["samples"],
                "finished": t["finished"],
                "loop_ticks": int(warm.size),
                "loop_ms_p50": pct(warm, 50),
                "loop_ms_p99": pct(warm, 99),
                "loop_ms_max": round(float(warm.max()), 3) if warm.size else None,
            }
        )
    loop = np.concatenate(all_loop) if all_loop else np.zeros(0)
    later = np.concatenate(all_loop[1:]) if len(all_loop) > 1 else np.zeros(0)
    # per-trial series at each trial's end (trial k's row is taken once k trials are finished)
    ts = [s for s in trial_samples]
    k = [s["trials_finished"] for s in ts]
    verdict = {}
    growth = {}
    for name in ("swarm", "gcs", "proxy"):
        pts = [(kk, s["rss_kb"][name] / 1024) for kk, s in zip(k, ts) if s["rss_kb"].get(name) is not None and kk >= 2]
        sl = slope([p[0] for p in pts], [p[1] for p in pts])
        rss = [s["rss_kb"].get(name) for s in samples if s["rss_kb"].get(name) is not None]
        growth[name] = {
            "rss_mb_first": round(rss[0] / 1024, 1) if rss else None,
            "rss_mb_after_trial_1": round(ts[0]["rss_kb"][name] / 1024, 1)
            if ts and ts[0]["rss_kb"].get(name)
            else None,
            "rss_mb_last": round(rss[-1] / 1024, 1) if rss else None,
            "rss_mb_max": round(max(rss) / 1024, 1) if rss else None,
            "rss_slope_mb_per_trial": None if sl is None else round(sl, 4),
        }
        if name != "proxy":
            verdict[f"{name}_rss_bounded"] = sl is not None and sl <= RSS_SLOPE_MAX_MB
    # the store: bytes per recorded tick, first half of the trials against the second
    st = []  # (ticks, store bytes, trials) at each trial's end that added ticks (not a 0-tick abort)
    for s in ts:
        if not st or s["ticks_recorded"] > st[-1][0]:
            st.append((s["ticks_recorded"], s["store_pages_bytes"] or 0, s["trials_finished"]))
    store_slope = slope([x[2] for x in st], [x[1] for x in st])
    rate = None
    if len(st) >= 4:
        h = len(st) // 2
        a = (st[h][1] - st[0][1]) / max(st[h][0] - st[0][0], 1)
        b = (st[-1][1] - st[h][1]) / max(st[-1][0] - st[h][0], 1)
        rate = {
            "bytes_per_tick_first_half": round(a, 1),
            "bytes_per_tick_second_half": round(b, 1),
            "ratio": round(b / a, 3) if a > 0 else None,
        }
        verdict["store_growth_linear"] = a > 0 and b / a <= STORE_RATE_RATIO_MAX
    else:
        verdict["store_growth_linear"] = False
    wal = [s["store_files"].get("trials.sqlite-wal", 0) for s in samples]
    ticks_total = sum(t["ticks"] for t in trials)
    by_id = {t["id"]: t for t in trials}
    verdict["every_trial_recorded"] = (
        bool(played)
        and len(played) == len(trials)
        and all(t["finished"] for t in trials)
        and all(p.get("trial_id") in by_id and by_id[p["trial_id"]]["ticks"] == p["ticks"] for p in played)
    )
    verdict["simulated_minutes_reached"] = ticks_total >= target_ticks
    # the GCS answers (sends setpoints for) every tick whose status reaches it (a vehicle's lost
    # messages are its last ones); a tick whose status is lost is skipped: at loss L about 1 - L
    # of the ticks are answered, and the verdict asks for 1 - 1.5 L
    verdict["gcs_answered_the_ticks_it_heard"] = (
        ticks_total > 0 and answered_total >= (1 - 1.5 * args.loss) * ticks_total
    )
    verdict["gcs_exit_0"] = exits.get("gcs") == 0
    verdict["ok"] = all(verdict.values())
    up = (proxy_stats or {}).get("up", {})
    down = (proxy_stats or {}).get("down", {})
    result = {
        "what": "soak: overloaded (50 allies vs 100 enemies), cuas swarm in real time -> gcs.faults lossy proxy -> "
        "cuas gcs, many trials; RSS, trial store and GCS loop latency over time (bench/soak.py)",
        "date": date.today().isoformat(),
        "commit": _commit(),
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip() + f", {os.cpu_count()} CPUs, "
        f"Python {platform.python_version()}, load {os.getloadavg()[0]:.2f} at the end",
        **calib_start,
        "calib_end": calibration(),
        "config": {
            "scenario": "overloaded",
            "seed": args.seed,
            "speedup": args.speedup,
            "loss": args.loss,
            "minutes_sim_target": args.minutes_sim,
            "target_ticks": target_ticks,
            "max_ticks": args.max_ticks,
            "episodes_ceiling": episodes,
            "tactic": args.tactic,
            "policy": args.policy,
            "sample_s": args.sample_s,
            "work": str(work),
            "loop_warm_ticks_left_out": WARM_TICKS,
            "rss_slope_max_mb_per_trial": RSS_SLOPE_MAX_MB,
            "store_rate_ratio_max": STORE_RATE_RATIO_MAX,
        },
        "swarm_ready": swarm_ready,
        "wall_s": round(time.time() - started, 1),
        "quit_sent_at_s": None if quit_sent_at is None else round(quit_sent_at, 1),
        "exit_codes": exits,
        "figures": {
            "trials_played": len(played),
            "trials_recorded": len(trials),
            "trials_finished": sum(t["finished"] for t in trials),
            "outcomes": {
                o: sum(t["outcome"] == o for t in trials) for o in sorted({str(t["outcome"]) for t in trials})
            },
            "ticks_total": ticks_total,
            "simulated_minutes": round(ticks_total * 1.0 / 60.0, 2),
            "ticks_answered_by_gcs": answered_total,
            "ticks_answered_share": round(answered_total / ticks_total, 4) if ticks_total else None,
            "gcs_silence_lines": sum("no tick from the swarm" in ln for ln in gcs_lines_all(work)),
            "gcs_link_lost_lines": sum("link lost" in ln for ln in gcs_lines_all(work)),
            "loop_ms_p50": pct(loop, 50),
            "loop_ms_p99": pct(loop, 99),
            "loop_ms_max": round(float(loop.max()), 3) if loop.size else None,
            "loop_ticks": int(loop.size),
            "loop_ms_p99_after_trial_1": pct(later, 99),
            "rss": growth,
            "store_bytes_end": samples[-1]["store_bytes"] if samples else None,
            "store_pages_bytes_end": samples[-1]["store_pages_bytes"] if samples else None,
            "store_slope_bytes_per_trial": None if store_slope is None else round(store_slope, 1),
            "store_rate": rate,
            "wal_bytes_max": max(wal) if wal else None,
            "tlogs_bytes_end": samples[-1]["tlogs_bytes"] if samples else None,
            "plots_bytes_end": samples[-1]["plots_bytes"] if samples else None,
            "loss_up": up.get("loss_rate"),
            "loss_down": down.get("loss_rate"),
            "datagrams_up": up.get("received"),
            "datagrams_down": down.get("received"),
        },
        "verdict": verdict,
        "trials": per_trial,
        "trial_samples": trial_samples,
        "samples": samples,
        "proxy": proxy_stats,
        "gcs_summary": {k: v for k, v in (gcs_json or {}).items() if k != "trials"},
    }
    return result


def print_summary(res: dict, out: Path) -> None:
    f = res["figures"]
    rss = f["rss"]
    rows = [("", "swarm", "gcs", "proxy")]
    for key, label in (
        ("rss_mb_first", "RSS first sample, MB"),
        ("rss_mb_after_trial_1", "RSS after trial 1, MB"),
        ("rss_mb_last", "RSS last sample, MB"),
        ("rss_mb_max", "RSS max, MB"),
        ("rss_slope_mb_per_trial", "RSS slope, MB/trial (2..)"),
    ):
        rows.append((label, *(str(rss[p][key]) for p in ("swarm", "gcs", "proxy"))))
    w = [max(len(r[i]) for r in rows) for i in range(4)]
    print()
    for r in rows:
        print("  " + "  ".join(c.ljust(w[i]) if i == 0 else c.rjust(w[i]) for i, c in enumerate(r)))
    rate = f["store_rate"] or {}
    print(
        f"  trials played {f['trials_played']}, recorded {f['trials_recorded']} (finished {f['trials_finished']}); "
        f"outcomes {f['outcomes']}"
    )
    print(
        f"  simulated {f['simulated_minutes']} min ({f['ticks_total']} ticks) in {res['wall_s']:.0f} s of wall time "
        f"at x{res['config']['speedup']:g}, loss up {f['loss_up']} / down {f['loss_down']}"
    )
    print(
        f"  ticks the GCS answered {f['ticks_answered_by_gcs']} ({f['ticks_answered_share']} of the swarm's); "
        f"'no tick from the swarm' lines {f['gcs_silence_lines']}, 'link lost' lines {f['gcs_link_lost_lines']}"
    )
    print(
        f"  GCS loop (ms, {f['loop_ticks']} ticks): p50 {f['loop_ms_p50']}  p99 {f['loop_ms_p99']}  max {f['loop_ms_max']}"
        f"  (p99 after trial 1: {f['loop_ms_p99_after_trial_1']})"
    )
    print(
        f"  store {f['store_pages_bytes_end']} bytes of pages ({f['store_bytes_end']} in its files) at the end, "
        f"{f['store_slope_bytes_per_trial']} bytes/trial; "
        f"bytes/tick {rate.get('bytes_per_tick_first_half')} then {rate.get('bytes_per_tick_second_half')}; "
        f"WAL max {f['wal_bytes_max']}; tlogs {f['tlogs_bytes_end']}, plots {f['plots_bytes_end']}"
    )
    print(
        f"  calibration: numpy small op {res['calib_numpy_small_op_us']} us, python loop {res['calib_python_loop_ns']} ns "
        f"(end: {res['calib_end']['calib_numpy_small_op_us']} us, {res['calib_end']['calib_python_loop_ns']} ns)"
    )
    if res.get("stalled"):
        print(f"  STALLED: {res['stalled']}")
    if res.get("error"):
        print(f"  ERROR: {res['error']}")
    print(f"  verdict: {res['verdict']}")
    print(f"  written to {out}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench/soak.py", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--minutes-sim", type=float, default=30.0, help="simulated minutes to play, over all trials (default 30)"
    )
    p.add_argument("--speedup", type=float, default=10.0, help="the swarm's real-time speedup (default 10)")
    p.add_argument("--loss", type=float, default=0.1, help="datagram loss of the proxy, both ways (default 0.1)")
    p.add_argument("--out", default=None, help="the JSON (default docs/results/soak-DATE.json)")
    p.add_argument("--max-ticks", type=int, default=100, help="ticks per trial at most (default 100)")
    p.add_argument("--seed", type=int, default=0, help="the swarm's and the proxy's seed (default 0)")
    p.add_argument("--sample-s", type=float, default=5.0, help="seconds between samples (default 5)")
    p.add_argument("--tactic", default="closest", choices=("closest", "threat"))
    p.add_argument("--policy", default="heuristic")
    p.add_argument(
        "--stall-s",
        type=float,
        default=60.0,
        help="end the soak when the GCS has had no usable tick for this long (default 60 s)",
    )
    p.add_argument("--work", default=None, help="where the trial store and logs go (default /tmp/cuas-soak-PID)")
    args = p.parse_args(argv)
    if not (
        args.minutes_sim > 0 and args.speedup > 0 and 0 <= args.loss < 1 and args.max_ticks >= 1 and args.sample_s > 0
    ):
        p.error("--minutes-sim, --speedup, --sample-s positive; --loss in [0, 1); --max-ticks at least 1")
    out = Path(args.out) if args.out else ROOT / "docs" / "results" / f"soak-{date.today().isoformat()}.json"
    print(
        f"soak: overloaded x{args.speedup:g}, {args.loss:.0%} loss both ways, {args.minutes_sim:g} simulated minutes "
        f"in trials of at most {args.max_ticks} ticks",
        flush=True,
    )
    res = run(args)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1) + "\n")
    print_summary(res, out)
    return 0 if res["verdict"]["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
