"""A sweep's progress on a stream: one line per finished job, with the jobs and runs done and an ETA."""

from __future__ import annotations

import time
from typing import TextIO


def fmt_s(s: float) -> str:
    s = int(round(s))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}h{m:02d}m" if h else f"{m}m{sec:02d}s"


class SweepProgress:
    """One line per finished job on a stream: jobs and runs done, elapsed time, ETA (cost-weighted)."""

    def __init__(self, jobs: list[dict], done: dict[str, dict], stream: TextIO | None) -> None:
        self.stream = stream
        self.total = len(jobs)
        self.cost = {j["key"]: float(j["cost"]) for j in jobs}
        self.kind = {j["key"]: j["kind"] for j in jobs}
        self.n_kind = {k: sum(1 for j in jobs if j["kind"] == k) for k in ("train", "eval", "episodes")}
        self.done = set(done)
        self.cost_left = sum(c for k, c in self.cost.items() if k not in self.done)
        self.cost_session = 0.0
        self.t0 = time.perf_counter()
        self.failed = 0

    def counts(self) -> dict[str, int]:
        return {k: sum(1 for key in self.done if self.kind[key] == k) for k in self.n_kind}

    def eta_s(self) -> float | None:
        el = time.perf_counter() - self.t0
        if self.cost_session <= 0 or el <= 0:
            return None
        return self.cost_left * el / self.cost_session

    def line(self, note: str = "") -> str:
        c = self.counts()
        eta = self.eta_s()
        return (
            f"[{len(self.done)}/{self.total} jobs | runs {c['train']}/{self.n_kind['train']} | evals "
            f"{c['eval']}/{self.n_kind['eval']} | attacks {c['episodes']}/{self.n_kind['episodes']}"
            f"{' | failed ' + str(self.failed) if self.failed else ''} | elapsed "
            f"{fmt_s(time.perf_counter() - self.t0)} | ETA {fmt_s(eta) if eta is not None else '?'}] {note}"
        )

    def start(self, note: str) -> None:
        self._say(self.line(note))

    def finish(self, key: str, note: str, ok: bool = True) -> None:
        if ok:
            self.done.add(key)
        else:
            self.failed += 1
        self.cost_left -= self.cost[key]
        self.cost_session += self.cost[key]
        self._say(self.line(note))

    def _say(self, text: str) -> None:
        if self.stream is not None:
            self.stream.write(text + "\n")
            self.stream.flush()


def job_note(job: dict, res: dict | None, err: str | None) -> str:
    if err is not None:
        return f"FAILED {job['key']}: {err.splitlines()[0]}"
    if job["kind"] == "train":
        return (
            f"trained {job['key'].removeprefix('train-')}: {res['trials']} trials in {fmt_s(res['elapsed_s'])}, "
            f"training success {res['success_rate_all']:.0%}"
        )
    return f"{job['key']}: success {res['success_rate']:.0%} ({res['episodes']} ep, {res['elapsed_s']:.0f} s)"
