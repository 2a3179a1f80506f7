"""The replay buffers' passes, compiled (``policies.buffers``: ``ring_add``, ``route_samples``,
``ring_gather``), on the buffers' record arrays.

Each function here is the compiled twin of the readable function of the same name in
``policies.buffers``, which is the reference (its docstring has the math); the tests hold this
one to it, value for value. ``route_samples``' cosine and sine are libm's (numpy's bits up to
AVX2). A twin that takes or gives NamedTuples enters its loop (``_NAME``) with plain tuples and
names what it gives, as in ``policies.kernels.stack`` (``LAYOUT``: the fields the loops were
written for).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from policies.buffers import Advice, Batch, Rows, Samples
from sim_vehicles.kernels.layout import check

TYPES = (Rows, Samples, Advice, Batch)
LAYOUT = 0x3783524E  # layout(TYPES) the loops below were written (and cached) for
check(__name__, TYPES, LAYOUT)

_jit = njit(cache=True, error_model="numpy")


@_jit
def _clip(x, lo, hi):
    """np.clip: NaN stays NaN, a value equal to a bound is kept (with its zero's sign)."""
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


def ring_add(sel: np.ndarray, rows: Rows, slots: np.ndarray, ptr: int) -> int:
    """``policies.buffers.ring_add``, compiled."""
    return _ring_add(sel, tuple(rows), slots, ptr)


@_jit
def _ring_add(sel, rows, slots, ptr):
    rows = Rows(*rows)
    cap = slots.shape[0]
    obs, act, nxt = slots.obs, slots.act, slots.next_obs
    rew, rew_h, done = slots.rew, slots.rew_h, slots.done
    m = 0
    for q in range(sel.shape[0]):
        if not sel[q]:
            continue
        r = (ptr + m) % cap
        for c in range(rows.obs.shape[1]):
            obs[r, c] = rows.obs[q, c]
            nxt[r, c] = rows.next_obs[q, c]
        for c in range(rows.act.shape[1]):
            act[r, c] = rows.act[q, c]
        rew[r] = np.float32(rows.rew[q])
        rew_h[r] = np.float32(rows.rew_h[q])
        done[r] = np.float32(rows.done[q])
        m += 1
    return m


def route_samples(
    samples: Samples, advice: Advice, b_h: np.ndarray, b_h_ptr: int, b_a: np.ndarray, b_a_ptr: int
) -> tuple[int, int]:
    """``policies.buffers.route_samples``, compiled."""
    return _route_samples(tuple(samples), tuple(advice), b_h, b_h_ptr, b_a, b_a_ptr)


@_jit
def _route_samples(samples, advice, b_h, b_h_ptr, b_a, b_a_ptr):
    samples, advice = Samples(*samples), Advice(*advice)
    m = samples.source.shape[0]
    rew_h = np.zeros(m)
    done = np.empty(m, dtype=np.float32)
    human = np.empty(m, dtype=np.bool_)
    ai = np.empty(m, dtype=np.bool_)
    cmd, act, neg_scale = advice.command, samples.act, advice.neg_scale
    g = 0
    for q in range(m):
        done[q] = np.float32(samples.done[q])
        human[q] = samples.source[q] == 2 or samples.source[q] == 3  # Source.EXPERT, Source.OPERATOR
        ai[q] = not human[q]
        if advice.graded[q] and cmd.shape[0]:
            u0 = np.float32(_clip(cmd[g, 0], 0.0, 1.0))
            u1 = np.float32(math.cos(cmd[g, 1]))
            u2 = np.float32(math.sin(cmd[g, 1]))
            d0, d1, d2 = act[q, 0] - u0, act[q, 1] - u1, act[q, 2] - u2
            rew_h[q] = neg_scale * ((d0 * d0 + d1 * d1) + d2 * d2)
            g += 1
    rows = (samples.obs, act, samples.rew, rew_h, samples.next_obs, done)
    return _ring_add(human, rows, b_h, b_h_ptr), _ring_add(ai, rows, b_a, b_a_ptr)


def ring_gather(idx_h: np.ndarray, idx_a: np.ndarray, b_h: np.ndarray, b_a: np.ndarray) -> Batch:
    """``policies.buffers.ring_gather``, compiled."""
    return Batch._make(_ring_gather(idx_h, idx_a, b_h, b_a))


@_jit
def _ring_gather(idx_h, idx_a, b_h, b_a):
    n_h, n = idx_h.shape[0], idx_h.shape[0] + idx_a.shape[0]
    d_obs, d_act = b_h.obs.shape[1], b_h.act.shape[1]
    obs, nxt = np.empty((n, d_obs), dtype=np.float32), np.empty((n, d_obs), dtype=np.float32)
    act = np.empty((n, d_act), dtype=np.float32)
    rew, rew_h, done = np.empty(n, dtype=np.float32), np.empty(n, dtype=np.float32), np.empty(n, dtype=np.float32)
    for q in range(n):
        src = b_h if q < n_h else b_a
        r = idx_h[q] if q < n_h else idx_a[q - n_h]
        slot = src[r]
        for c in range(d_obs):
            obs[q, c] = slot.obs[c]
            nxt[q, c] = slot.next_obs[c]
        for c in range(d_act):
            act[q, c] = slot.act[c]
        rew[q], rew_h[q], done[q] = slot.rew, slot.rew_h, slot.done
    return obs, act, rew, rew_h, nxt, done
