"""The learner's two replay buffers B_H and B_A (paper Section III, step 2): ring buffers of
per-drone transitions, the routing of a tick's samples into them by their source tag, and the
batches drawn from both (each row from B_H with the advice probability).

A buffer's slots are one record array (``Buffer.slots``, one record (x, u, r, r_H, x', done) per
slot, float32); ``Buffer.obs`` and the others are views of its fields. The compiled passes
(``policies.kernels``) read and write the record array itself.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from policies.drone import ACT_DIM, from_command
from policies.supervision import is_human
from sim_vehicles.compiled import kernel

_NO_ROWS = np.zeros(0, dtype=np.int64)


def slot_dtype(n_obs: int) -> np.dtype:
    """One slot of a buffer: a transition (x, u, r, r_H, x', done), float32."""
    f = np.float32
    return np.dtype(
        [("obs", f, (n_obs,)), ("act", f, (ACT_DIM,)), ("rew", f), ("rew_h", f), ("next_obs", f, (n_obs,)), ("done", f)]
    )


class Rows(NamedTuple):
    """Transitions to write into a buffer, one row each (``Buffer.FIELDS``; cast to float32 there)."""

    obs: np.ndarray  # (M, D)
    act: np.ndarray  # (M, 3)
    rew: np.ndarray  # (M,)
    rew_h: np.ndarray  # (M,)
    next_obs: np.ndarray  # (M, D)
    done: np.ndarray  # (M,)


class Samples(NamedTuple):
    """A tick's samples as ``route_samples`` reads them (``samples.Transitions``, M rows)."""

    obs: np.ndarray  # (M, D) float32
    act: np.ndarray  # (M, 3) float32
    rew: np.ndarray  # (M,) float64
    next_obs: np.ndarray  # (M, D) float32
    done: np.ndarray  # (M,) bool
    source: np.ndarray  # (M,) int8 Source of the motion


class Advice(NamedTuple):
    """The expert's reward advice on a tick's samples."""

    graded: np.ndarray  # (M,) bool: the samples it grades
    command: np.ndarray  # (G, 2) its (speed ratio, angle) for them, in order; (0, 2) when none
    neg_scale: np.float32  # -r_h_scale


class Batch(NamedTuple):
    """A batch's rows, field by field (``Buffer.FIELDS``), float32."""

    obs: np.ndarray
    act: np.ndarray
    rew: np.ndarray
    rew_h: np.ndarray
    next_obs: np.ndarray
    done: np.ndarray


class Buffer:
    """A ring buffer of per-drone transitions (x, u, r, r_H, x', done)."""

    FIELDS = ("obs", "act", "rew", "rew_h", "next_obs", "done")

    def __init__(self, capacity: int, n_obs: int) -> None:
        self.capacity = capacity
        self.slots = np.zeros(capacity, dtype=slot_dtype(n_obs))
        for name in self.FIELDS:  # views of the slots' fields
            setattr(self, name, self.slots[name])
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
        """``add`` of the rows ``sel`` (bool) of a tick's samples (``ring_add``)."""
        self.advance(ring_add(sel, Rows(obs, act, rew, rew_h, next_obs, done), self.slots, self.ptr))

    def advance(self, m: int) -> None:
        """Count ``m`` rows written at the slots from ``ptr`` on (``ring_add``'s)."""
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


@kernel("policies.kernels:ring_add")
def ring_add(sel: np.ndarray, rows: Rows, slots: np.ndarray, ptr: int) -> int:
    """The rows ``sel`` (bool, in order) of ``rows`` into the ring ``slots`` from slot ``ptr`` on:
    the j-th of them into slot ``(ptr + j) % capacity``, each value as float32. Returns how many
    were written (``Buffer.advance`` counts them)."""
    picked = np.flatnonzero(sel)
    at = (ptr + np.arange(picked.shape[0])) % slots.shape[0]
    for name in Buffer.FIELDS:
        slots[name][at] = getattr(rows, name)[picked]
    return int(picked.shape[0])


@kernel("policies.kernels:route_samples")
def route_samples(
    samples: Samples, advice: Advice, b_h: np.ndarray, b_h_ptr: int, b_a: np.ndarray, b_a_ptr: int
) -> tuple[int, int]:
    """Step 2 for a tick's samples: the reward advice of the samples ``advice.graded``,

        r_H = -r_h_scale |a - from_command(u_H)|^2   (float32; 0 for the samples not graded)

    then every sample into the human buffer B_H (the slots ``b_h``, from ``b_h_ptr``) when its
    motion came from the expert or the operator (``is_human``), into B_A otherwise
    (``ring_add``). Returns the rows added to B_H and to B_A."""
    rew_h = np.zeros(samples.source.shape[0])
    if advice.command.shape[0]:
        g = advice.graded
        rew_h[g] = advice.neg_scale * ((samples.act[g] - from_command(advice.command)) ** 2).sum(axis=1)
    rows = Rows(samples.obs, samples.act, samples.rew, rew_h, samples.next_obs, samples.done.astype(np.float32))
    human = is_human(samples.source)
    return ring_add(human, rows, b_h, b_h_ptr), ring_add(~human, rows, b_a, b_a_ptr)


@kernel("policies.kernels:ring_gather")
def ring_gather(idx_h: np.ndarray, idx_a: np.ndarray, b_h: np.ndarray, b_a: np.ndarray) -> Batch:
    """The slots ``idx_h`` of one ring (B_H) then the slots ``idx_a`` of the other (B_A), field by field."""
    rows = np.concatenate((b_h[idx_h], b_a[idx_a]))
    return Batch(*(np.ascontiguousarray(rows[name]) for name in Buffer.FIELDS))


def route(graded: np.ndarray, cmd_h: np.ndarray, neg_r_h: np.float32, tr, b_h: Buffer, b_a: Buffer) -> None:
    """Step 2 for a tick's transitions ``tr`` (``samples.Transitions``): the reward advice of the
    rows ``graded`` from the expert's commands ``cmd_h`` for them (``neg_r_h`` is ``-r_h_scale``
    as float32), and every sample into B_H or B_A by its source (``route_samples``)."""
    f = np.ascontiguousarray
    if cmd_h.shape[0] and cmd_h.shape[0] != np.count_nonzero(graded):  # the pass reads one row per graded sample
        raise ValueError(f"route: {cmd_h.shape[0]} expert commands for {np.count_nonzero(graded)} graded samples")
    samples = Samples(
        obs=f(tr.obs, dtype=np.float32),
        act=f(tr.act, dtype=np.float32),
        rew=f(tr.rew, dtype=float),
        next_obs=f(tr.next_obs, dtype=np.float32),
        done=f(tr.done, dtype=bool),
        source=f(tr.source, dtype=np.int8),
    )
    n_h, n_a = route_samples(
        samples, Advice(f(graded, dtype=bool), cmd_h, neg_r_h), b_h.slots, b_h.ptr, b_a.slots, b_a.ptr
    )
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
    batch = ring_gather(idx_h, idx_a, b_h.slots, b_a.slots)
    human = np.zeros(n, dtype=bool)
    human[:n_h] = True
    return dict(zip(Buffer.FIELDS, batch)), human
