"""The learner's two replay buffers B_H and B_A (paper Section III, step 2): ring buffers of
per-drone transitions, the routing of a tick's samples into them by their source tag, and the
batches drawn from both (each row from B_H with the advice probability).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from policies import kernels
from policies.drone import ACT_DIM


class Buffer:
    """A ring buffer of per-drone transitions (x, u, r, r_H, x', done)."""

    FIELDS = ("obs", "act", "rew", "rew_h", "next_obs", "done")

    def __init__(self, capacity: int, n_obs: int) -> None:
        self.capacity = capacity
        self.obs = np.zeros((capacity, n_obs), dtype=np.float32)
        self.act = np.zeros((capacity, ACT_DIM), dtype=np.float32)
        self.rew = np.zeros(capacity, dtype=np.float32)
        self.rew_h = np.zeros(capacity, dtype=np.float32)
        self.next_obs = np.zeros((capacity, n_obs), dtype=np.float32)
        self.done = np.zeros(capacity, dtype=np.float32)
        self.size = 0
        self.ptr = 0

    def __len__(self) -> int:
        return self.size

    def add(self, **rows: np.ndarray) -> None:
        m = len(rows["rew"])
        if m == 0:
            return
        if self.ptr + m <= self.capacity:  # no wrap: a slice
            idx = slice(self.ptr, self.ptr + m)
        else:
            idx = (self.ptr + np.arange(m)) % self.capacity
        for name in self.FIELDS:
            getattr(self, name)[idx] = rows[name]
        self.ptr = int((self.ptr + m) % self.capacity)
        self.size = int(min(self.capacity, self.size + m))

    def add_selected(self, sel: np.ndarray, obs, act, rew, rew_h, next_obs, done) -> None:
        """``add`` of the rows ``sel`` (bool) of a tick's samples, in one compiled pass
        (``kernels.ring_add``: the same slots and values)."""
        self.advance(kernels.ring_add(sel, obs, act, rew, rew_h, next_obs, done, self.obs, self.act, self.rew,
                                      self.rew_h, self.next_obs, self.done, self.ptr, self.capacity))

    def advance(self, m: int) -> None:
        """Count ``m`` rows written at the slots from ``ptr`` on (``kernels.ring_add``'s)."""
        self.ptr = int((self.ptr + m) % self.capacity)
        self.size = int(min(self.capacity, self.size + m))

    def get(self, idx: np.ndarray) -> dict[str, np.ndarray]:
        return {name: getattr(self, name)[idx] for name in self.FIELDS}

    def state(self) -> dict[str, Any]:
        return {"size": self.size, "ptr": self.ptr, **{n: getattr(self, n)[: self.size].copy() for n in self.FIELDS}}

    def load(self, st: dict[str, Any]) -> None:
        self.size, self.ptr = int(st["size"]), int(st["ptr"])
        for n in self.FIELDS:
            getattr(self, n)[: self.size] = st[n]


_NO_ROWS = np.zeros(0, dtype=np.int64)


def route(graded: np.ndarray, cmd_h: np.ndarray, neg_r_h: np.float32, tr, b_h: "Buffer", b_a: "Buffer") -> None:
    """Step 2 for a tick's transitions ``tr``: the reward advice of the rows ``graded``, from the
    expert's commands ``cmd_h`` for them, ``r_H = -r_h_scale |a - u_H|^2`` (``neg_r_h`` is
    ``-r_h_scale`` as float32; 0 for the rows not graded); then every sample into B_H when its
    motion came from a human source (``Source.is_human``: expert or operator), into B_A
    otherwise. One compiled pass (``kernels.route_samples``; the array code is its reference in
    tests/policies/test_learner.py)."""
    f = np.ascontiguousarray
    if cmd_h.shape[0] and cmd_h.shape[0] != np.count_nonzero(graded):  # the pass reads one row per graded sample
        raise ValueError(f"route: {cmd_h.shape[0]} expert commands for {np.count_nonzero(graded)} graded samples")
    n_h, n_a = kernels.route_samples(
        f(graded, dtype=bool), cmd_h, neg_r_h, f(tr.source, dtype=np.int8), f(tr.obs, dtype=np.float32),
        f(tr.act, dtype=np.float32), f(tr.rew, dtype=float), f(tr.next_obs, dtype=np.float32), f(tr.done, dtype=bool),
        b_h.obs, b_h.act, b_h.rew, b_h.rew_h, b_h.next_obs, b_h.done, b_h.ptr, b_h.capacity,
        b_a.obs, b_a.act, b_a.rew, b_a.rew_h, b_a.next_obs, b_a.done, b_a.ptr, b_a.capacity)
    b_h.advance(n_h)
    b_a.advance(n_a)


def sample_batch(rng: np.random.Generator, b_h: Buffer, b_a: Buffer, n: int, advice: float) -> tuple[dict, np.ndarray]:
    """Step 2: each row from B_H with probability ``advice`` (from B_A when B_H is empty, and back)."""
    n_h = int(rng.binomial(n, advice)) if len(b_h) else 0
    if len(b_a) == 0:
        n_h = n
    n_a = n - n_h
    idx_h = rng.integers(0, len(b_h), size=n_h) if n_h else _NO_ROWS
    idx_a = rng.integers(0, len(b_a), size=n_a) if n_a else _NO_ROWS
    # the rows gathered in one pass (kernels.ring_gather: Buffer.get's, B_H's first)
    cols = kernels.ring_gather(idx_h, idx_a, b_h.obs, b_h.act, b_h.rew, b_h.rew_h, b_h.next_obs, b_h.done,
                               b_a.obs, b_a.act, b_a.rew, b_a.rew_h, b_a.next_obs, b_a.done)
    human = np.zeros(n, dtype=bool)
    human[:n_h] = True
    return dict(zip(Buffer.FIELDS, cols)), human
