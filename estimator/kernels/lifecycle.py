"""Compiled ``estimator.lifecycle``: the ground radars' beams, the life cycle of a tick (M-of-N,
the counters, the deletions, the duplicate search on a grid of cells) and the snapshot."""

from __future__ import annotations

import math

import numpy as np

from estimator.kernels.base import I64, grid, jit, mahalanobis2, pos_var, span
from estimator.kernels.classify import payload_of
from estimator.lifecycle import Snapshot


@jit
def ground_radar_beams(dets, codes):
    """``lifecycle.ground_radar_beams``: ``[sensor x, sensor y, centre, lo, hi]`` per beam."""
    pos, spos, scan, kind, gr_code = dets.pos_m, dets.sensor_pos_m, dets.scan, dets.kind, codes.ground_radar
    k = pos.shape[0]
    n_scan = 0
    for i in range(k):
        n_scan = max(n_scan, scan[i] + 1)
    count = np.zeros(n_scan, dtype=I64)
    sin_sum = np.zeros(n_scan)
    cos_sum = np.zeros(n_scan)
    first = np.full(n_scan, -1, dtype=I64)
    for i in range(k):
        if kind[i] == gr_code:
            s = scan[i]
            a = math.atan2(pos[i, 1] - spos[i, 1], pos[i, 0] - spos[i, 0])
            count[s] += 1
            sin_sum[s] += math.sin(a)
            cos_sum[s] += math.cos(a)
            if first[s] < 0:
                first[s] = i
    n_b = 0
    for s in range(n_scan):
        if count[s] >= 3:
            n_b += 1
    out = np.empty((n_b, 5))
    row = np.full(n_scan, -1, dtype=I64)
    j = 0
    for s in range(n_scan):
        if count[s] >= 3:
            i = first[s]
            out[j, 0], out[j, 1] = spos[i, 0], spos[i, 1]
            out[j, 2] = math.atan2(sin_sum[s] / count[s], cos_sum[s] / count[s])
            out[j, 3], out[j, 4] = np.inf, -np.inf
            row[s] = j
            j += 1
    for i in range(k):
        if kind[i] == gr_code and row[scan[i]] >= 0:
            r = row[scan[i]]
            a = math.atan2(pos[i, 1] - spos[i, 1], pos[i, 0] - spos[i, 0])
            rel = (a - out[r, 2] + math.pi) % (2 * math.pi) - math.pi
            out[r, 3] = min(out[r, 3], rel)
            out[r, 4] = max(out[r, 4], rel)
    return out


@jit
def _in_beam(pos, beams, max_range_m, margin_rad):
    """``lifecycle.in_beam``."""
    out = np.zeros(pos.shape[0], dtype=np.bool_)
    for b in range(beams.shape[0]):
        for i in range(pos.shape[0]):
            dx, dy = pos[i, 0] - beams[b, 0], pos[i, 1] - beams[b, 1]
            rel = (math.atan2(dy, dx) - beams[b, 2] + math.pi) % (2 * math.pi) - math.pi
            if beams[b, 3] + margin_rad <= rel <= beams[b, 4] - margin_rad and math.hypot(dx, dy) <= max_range_m:
                out[i] = True
    return out


@jit
def _merge_pair(x, p, hits, ids, i, j, merge_chi2, pos_var_m2, vel_var_m2, out):
    """Mark the worse of tracks i and j when they are close in position and velocity."""
    s0 = p[i, 0, 0] + p[j, 0, 0] + pos_var_m2
    s1 = p[i, 0, 1] + p[j, 0, 1]
    s2 = p[i, 1, 1] + p[j, 1, 1] + pos_var_m2
    a, b = x[i, 0] - x[j, 0], x[i, 1] - x[j, 1]
    if not mahalanobis2(a, b, s0, s1, s2, s0 * s2 - s1 * s1) <= merge_chi2:
        return
    s0 = p[i, 2, 2] + p[j, 2, 2] + vel_var_m2
    s1 = p[i, 2, 3] + p[j, 2, 3]
    s2 = p[i, 3, 3] + p[j, 3, 3] + vel_var_m2
    a, b = x[i, 2] - x[j, 2], x[i, 3] - x[j, 3]
    if not mahalanobis2(a, b, s0, s1, s2, s0 * s2 - s1 * s1) <= merge_chi2:
        return
    j_better = hits[j] > hits[i] or (hits[j] == hits[i] and ids[j] < ids[i])
    out[i if j_better else j] = True


@jit
def _duplicates(x, p, alive, hits, ids, merge_chi2, pos_var_m2, vel_var_m2, wide_m2):
    """``lifecycle.duplicates``, the neighbours found through a grid of cells."""
    m = x.shape[0]
    out = np.zeros(m, dtype=np.bool_)
    ok = np.zeros(m, dtype=np.bool_)
    lam_max = 0.0
    for i in range(m):
        lam = pos_var(p, i)
        ok[i] = alive[i] and math.isfinite(lam) and lam <= wide_m2
        if ok[i]:
            lam_max = max(lam_max, lam)
    # d^2 <= merge_chi2 needs |dx|, |dy| <= radius: the neighbours come from a grid of cells
    radius = math.sqrt(merge_chi2 * (2.0 * lam_max + pos_var_m2))
    order, start, x0, y0, inv, ncx, ncy = grid(x[:, :2].copy(), 2.0 * radius)
    for i in range(m):
        if not ok[i]:
            continue
        cx0, cx1 = span(x[i, 0], radius, x0, inv, ncx)
        cy0, cy1 = span(x[i, 1], radius, y0, inv, ncy)
        if cx1 < cx0:
            continue
        for cy in range(cy0, cy1 + 1):
            for jj in range(start[cy * ncx + cx0], start[cy * ncx + cx1 + 1]):
                j = order[jj]
                if j <= i or not ok[j]:
                    continue
                _merge_pair(x, p, hits, ids, i, j, merge_chi2, pos_var_m2, vel_var_m2, out)
    return out


@jit
def life_cycle(cols, states, rf_sensor_pos_m, beams, t_s, rules):
    """``lifecycle.life_cycle``: the counters in place; ``keep, merged, deleted``."""
    hist, hit, age, hits, confirmed, t_hit = cols.hist, cols.hit_now, cols.age, cols.hits, cols.confirmed, cols.t_hit
    gcs, rf_now, rf_miss, gr_miss, ids = cols.gcs, cols.rf_now, cols.rf_miss, cols.gr_miss, cols.ids
    x, p, rf_sensors = states.x, states.p, rf_sensor_pos_m
    confirm_n, confirm_m, max_var, max_coast_s = rules.confirm_n, rules.confirm_m, rules.max_var_m2, rules.max_coast_s
    rf_max_misses, rf_range_m, gr_max_misses = rules.rf_max_misses, rules.rf_range_m, rules.gr_max_misses
    gr_range_m, beam_margin_rad, wide_m2 = rules.gr_range_m, rules.beam_margin_rad, rules.wide_m2
    merge_chi2, merge_pos_var, merge_vel_var = rules.merge_chi2, rules.merge_pos_var_m2, rules.merge_vel_var_m2
    m = x.shape[0]
    keep = np.zeros(m, dtype=np.bool_)
    in_beam_all = _in_beam(x[:, :2].copy(), beams, gr_range_m, beam_margin_rad) if gr_max_misses > 0 else keep
    mask = (1 << confirm_n) - 1
    for i in range(m):
        hist[i] = ((hist[i] << 1) | (1 if hit[i] else 0)) & mask
        age[i] += 1
        if hit[i]:
            hits[i] += 1
        bits, h = 0, hist[i]
        while h:
            bits += h & 1
            h >>= 1
        if bits >= confirm_m:
            confirmed[i] = True
        ok = True
        for j in range(4):
            ok = ok and math.isfinite(x[i, j])
            for k in range(4):
                ok = ok and math.isfinite(p[i, j, k])
        ok = ok and pos_var(p, i) <= max_var
        ok = ok and (confirmed[i] or age[i] < confirm_n)
        ok = ok and (not confirmed[i] or t_s - t_hit[i] <= max_coast_s)
        if rf_max_misses > 0:
            expected = gcs[i] and not rf_now[i] and rf_sensors.shape[0] > 0
            if expected:
                d = np.inf
                for s in range(rf_sensors.shape[0]):
                    dx, dy = x[i, 0] - rf_sensors[s, 0], x[i, 1] - rf_sensors[s, 1]
                    d = min(d, math.sqrt(dx * dx + dy * dy))
                expected = not d > rf_range_m
            rf_miss[i] = 0 if rf_now[i] else rf_miss[i] + (1 if expected else 0)
            ok = ok and rf_miss[i] < rf_max_misses
        if gr_max_misses > 0:
            gr_miss[i] = 0 if hit[i] else gr_miss[i] + (1 if in_beam_all[i] else 0)
            ok = ok and gr_miss[i] < gr_max_misses
        keep[i] = ok
    merged = 0
    if merge_chi2 > 0 and m >= 2:
        dup = _duplicates(x, p, keep, hits, ids, merge_chi2, merge_pos_var, merge_vel_var, wide_m2)
        for i in range(m):
            if dup[i]:
                merged += 1
                keep[i] = False
    deleted = 0
    for i in range(m):
        deleted += not keep[i]
    return keep, merged, deleted


@jit
def _reported_confirmed(confirmed, p, max_var, onboard, t_hit, t_s, coast_onboard_s):
    """``lifecycle.reported_confirmed``."""
    out = np.empty(confirmed.shape[0], dtype=np.bool_)
    for m in range(confirmed.shape[0]):
        out[m] = confirmed[m] and pos_var(p, m) <= max_var and not (onboard[m] and t_s - t_hit[m] > coast_onboard_s)
    return out


@jit
def snapshot(cols, states, prob, t_s, rules):
    """``lifecycle.snapshot``: copies of the tracker's arrays, the payload decision and the
    confirmed tracks as reported."""
    ids, x, p, confirmed, onboard, t_hit = cols.ids, states.x, states.p, cols.confirmed, cols.onboard, cols.t_hit
    gcs, age, hits = cols.gcs, cols.age, cols.hits
    confident_prob, max_var, coast_onboard_s = rules.confident_prob, rules.max_var_m2, rules.coast_onboard_s
    m = ids.shape[0]
    pos, vel = np.empty((m, 2)), np.empty((m, 2))
    for q in range(m):
        pos[q, 0], pos[q, 1], vel[q, 0], vel[q, 1] = x[q, 0], x[q, 1], x[q, 2], x[q, 3]
    return Snapshot(
        ids.copy(),
        pos,
        vel,
        p.copy(),
        payload_of(prob, confident_prob),
        _reported_confirmed(confirmed, p, max_var, onboard, t_hit, t_s, coast_onboard_s),
        gcs.copy(),
        age.copy(),
        hits.copy(),
        t_hit.copy(),
    )
