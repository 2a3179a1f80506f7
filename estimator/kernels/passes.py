"""Compiled ``estimator.passes``: the tracker's association passes over one batch of detections.

``first_pass`` is the readable form's steps in one call (the targets, the gate under the wider
of the two gates, the split into the allies' and the tracks' problems, both assignments, the
friendly detections dropped and marked, the detections given and left), so that a tick pays one
call instead of a dozen.
"""

from __future__ import annotations

import numpy as np

from estimator.association import Candidates
from estimator.kernels.association import assign
from estimator.kernels.base import I64, jit, max_eig, pos_var
from estimator.kernels.gating import gate
from estimator.kernels.kalman import fuse_at
from estimator.passes import FirstPass
from estimator.types import Gaussians, Updates


@jit
def _first_pass_targets(x, p, allies, wide_m2):
    """``passes.first_pass_targets``: ``lam`` (every track), ``tight``, the targets."""
    m, n_a = x.shape[0], allies.shape[0]
    lam = np.empty(m)
    n_tight = 0
    for i in range(m):
        lam[i] = pos_var(p, i)
        if lam[i] <= wide_m2:
            n_tight += 1
    tight = np.empty(n_tight, dtype=I64)
    pos = np.empty((n_tight + n_a, 2))
    cov = np.zeros((n_tight + n_a, 3))
    j = 0
    for i in range(m):
        if lam[i] <= wide_m2:
            tight[j] = i
            pos[j, 0], pos[j, 1] = x[i, 0], x[i, 1]
            cov[j, 0], cov[j, 1], cov[j, 2] = p[i, 0, 0], p[i, 0, 1], p[i, 1, 1]
            j += 1
    for a in range(n_a):
        pos[n_tight + a, 0], pos[n_tight + a, 1] = allies[a, 0], allies[a, 1]
    return lam, tight, Gaussians(pos, cov)


@jit
def _split_pairs(pairs, scan, n_tight, n_allies, gate_chi2, ally_gate_chi2, n_det):
    """``passes.split_pairs``: the allies' problem, which detections are inside an ally's gate,
    the tracks' problem."""
    d, t, d2, logdet = pairs.det, pairs.tgt, pairs.d2, pairs.log_det_s
    n = d.shape[0]
    a_d = np.empty(n, dtype=I64)
    a_c = np.empty(n, dtype=I64)
    a_w = np.empty(n)
    t_d = np.empty(n, dtype=I64)
    t_c = np.empty(n, dtype=I64)
    t_w = np.empty(n)
    near = np.zeros(n_det, dtype=np.bool_)
    na = nt = 0
    n_a, n_t = max(n_allies, 1), max(n_tight, 1)
    for i in range(n):
        if t[i] >= n_tight:
            if d2[i] <= ally_gate_chi2:
                a_d[na], a_c[na], a_w[na] = d[i], scan[d[i]] * n_a + (t[i] - n_tight), d2[i] + logdet[i]
                near[d[i]] = True
                na += 1
        elif d2[i] <= gate_chi2:
            t_d[nt], t_c[nt], t_w[nt] = d[i], scan[d[i]] * n_t + t[i], d2[i] + logdet[i]
            nt += 1
    return Candidates(a_d[:na], a_c[:na], a_w[:na]), near, Candidates(t_d[:nt], t_c[:nt], t_w[:nt])


@jit
def _drop_friendly(ally_col, pairs, src, det_track, friendly_code):
    """``passes.drop_friendly``: the friendly mask and count, the pairs without them; marks ``det_track``."""
    det, col, cost = pairs.det, pairs.col, pairs.cost
    friendly = ally_col >= 0
    n = 0
    for i in range(friendly.shape[0]):
        if friendly[i]:
            det_track[src[i]] = friendly_code
            n += 1
    keep = 0
    for i in range(det.shape[0]):
        if not friendly[det[i]]:
            keep += 1
    o_d = np.empty(keep, dtype=I64)
    o_c = np.empty(keep, dtype=I64)
    o_w = np.empty(keep)
    j = 0
    for i in range(det.shape[0]):
        if not friendly[det[i]]:
            o_d[j], o_c[j], o_w[j] = det[i], col[i], cost[i]
            j += 1
    return friendly, n, Candidates(o_d, o_c, o_w)


@jit
def _on_tracks(col_of_det, friendly, near_ally, tight, n_tight):
    """``passes.on_tracks``: the detections given a track and the detections left free."""
    k = col_of_det.shape[0]
    n_on = n_free = 0
    for i in range(k):
        if friendly[i]:
            continue
        if col_of_det[i] >= 0:
            n_on += 1
        elif not near_ally[i]:
            n_free += 1
    on = np.empty(n_on, dtype=I64)
    ti = np.empty(n_on, dtype=I64)
    free = np.empty(n_free, dtype=I64)
    a = b = 0
    nt = max(n_tight, 1)
    for i in range(k):
        if friendly[i]:
            continue
        if col_of_det[i] >= 0:
            on[a], ti[a] = i, tight[col_of_det[i] % nt]
            a += 1
        elif not near_ally[i]:
            free[b] = i
            b += 1
    return Updates(on, ti), free


@jit
def first_pass(states, allies_pos_m, dets, cov, det_track, rules):
    """``passes.first_pass`` in one call."""
    n_det = dets.pos_m.shape[0]
    lam, tight, targets = _first_pass_targets(states.x, states.p, allies_pos_m, rules.wide_m2)
    n_tight = tight.shape[0]
    pairs = gate(Gaussians(dets.pos_m, cov), targets, max(rules.gate_chi2, rules.ally_gate_chi2))
    ally_pairs, near_ally, track_pairs = _split_pairs(
        pairs, dets.scan, n_tight, allies_pos_m.shape[0], rules.gate_chi2, rules.ally_gate_chi2, n_det
    )
    allies = assign(ally_pairs, n_det, rules.limits)
    friendly, n_friendly, track_pairs = _drop_friendly(
        allies.col_of_det, track_pairs, dets.src, det_track, rules.friendly_code
    )
    tracks = assign(track_pairs, n_det, rules.limits)
    given, free = _on_tracks(tracks.col_of_det, friendly, near_ally, tight, n_tight)
    return FirstPass(lam, n_tight, n_friendly, tracks.ambiguous_pairs, given, free)


@jit
def rescue_pairs(states, cand, widen_m2, dets, scan, free, gate_chi2):
    """``passes.rescue_pairs``: the free detections gated against the widened tracks ``cand``."""
    x, p, pos, cov = states.x, states.p, dets.pos_m, dets.cov
    n_c, n_f = cand.shape[0], free.shape[0]
    tp = np.empty((n_c, 2))
    tc = np.empty((n_c, 3))
    for k in range(n_c):
        m = cand[k]
        tp[k, 0], tp[k, 1] = x[m, 0], x[m, 1]
        tc[k, 0], tc[k, 1], tc[k, 2] = p[m, 0, 0] + widen_m2, p[m, 0, 1], p[m, 1, 1] + widen_m2
    dp = np.empty((n_f, 2))
    dc = np.empty((n_f, 3))
    for i in range(n_f):
        q = free[i]
        dp[i, 0], dp[i, 1] = pos[q, 0], pos[q, 1]
        dc[i, 0], dc[i, 1], dc[i, 2] = cov[q, 0], cov[q, 1], cov[q, 2]
    pairs = gate(Gaussians(dp, dc), Gaussians(tp, tc), gate_chi2)
    d, t, d2, ld = pairs.det, pairs.tgt, pairs.d2, pairs.log_det_s
    col = np.empty(d.shape[0], dtype=I64)
    cost = np.empty(d.shape[0])
    for q in range(d.shape[0]):
        col[q] = scan[free[d[q]]] * n_c + t[q]
        cost[q] = d2[q] + ld[q]
    return Candidates(d, col, cost)


@jit
def weak_split(given, dets, cols, lam, ratio):
    """``passes.weak_split``: the updates now, and those that wait."""
    on_track, track, confirmed = given.det, given.track, cols.confirmed
    n_tracks = lam.shape[0]
    _, rf, count = fuse_at(track, on_track, dets.pos_m, dets.cov, n_tracks)
    weak = np.zeros(n_tracks, dtype=np.bool_)
    for m in range(n_tracks):
        if confirmed[m] and count[m] > 0:
            a, b, c = rf[m, 0], rf[m, 1], rf[m, 2]
            weak[m] = max_eig(a, b, c) > ratio * lam[m]
    n_w = 0
    for i in range(track.shape[0]):
        if weak[track[i]]:
            n_w += 1
    n_k = track.shape[0] - n_w
    kd, kt = np.empty(n_k, dtype=I64), np.empty(n_k, dtype=I64)
    wd, wt = np.empty(n_w, dtype=I64), np.empty(n_w, dtype=I64)
    a = b = 0
    for i in range(track.shape[0]):
        if weak[track[i]]:
            wd[b], wt[b] = on_track[i], track[i]
            b += 1
        else:
            kd[a], kt[a] = on_track[i], track[i]
            a += 1
    return Updates(kd, kt), Updates(wd, wt)


@jit
def fused_updates(given, dets, n_tracks):
    """``passes.fused_updates``: the tracks that get a detection (ascending), their fused ``z_f``, ``R_f``."""
    zf, rf, count = fuse_at(given.track, given.det, dets.pos_m, dets.cov, n_tracks)
    upd = np.flatnonzero(count > 0)
    return upd, zf[upd], rf[upd]


@jit
def mark_updated(upd, given, cols, t_s, det_track, src):
    """``passes.mark_updated``: hits, update times and detection labels, in place."""
    hit_now, t_hit, ids = cols.hit_now, cols.t_hit, cols.ids
    for m in upd:
        hit_now[m] = True
        t_hit[m] = t_s
    for i in range(given.det.shape[0]):
        det_track[src[given.det[i]]] = ids[given.track[i]]
