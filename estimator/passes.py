"""The tracker's association passes over one batch of detections (the tick, or one scan).

1. ``first_pass``: the tracks of moderate spread (largest position variance ``lam <= wide_m2``)
   and the allies' own reported positions are the targets; the detections are gated against
   them (``gating``), the allies' gate and the tracks' gate each for its own pairs. Friend or foe
   first: each ally takes (at most) one detection per scan, its own, by global nearest neighbour
   (``association``); those are friendly and dropped. Then the tracks take what is left. A
   detection no one took is free unless it lies inside an ally's gate (it is not started as a
   new track: most likely the ally's).
2. ``weak_split``: a precise confirmed track fed only by much coarser detections (the fused
   detection covariance wider than ``ratio`` times the track's own) may have lost its target in
   a manoeuvre: its update waits for the rescue pass, which may find the precise ones.
3. ``rescue_pairs``: a second pass's problem, the free detections gated against some tracks
   (the wide, coasting ones, then confirmed tracks that got nothing), their position covariance
   widened by a velocity change over one tick.
4. ``fused_updates`` and ``mark_updated``: each track's detections fused into one measurement
   (``kalman.fuse_measurements``), and the bookkeeping after the update.

The compiled kernels are in ``estimator/kernels/passes.py`` (the first pass in one call).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from estimator.association import Assignment, Candidates, Limits, assign
from estimator.gating import GatedPairs, gate, max_eig, pos_cov
from estimator.kalman import fuse_measurements
from estimator.types import Detections, Gaussians, TrackStates, Updates
from sim_vehicles.compiled import kernel


class PassRules(NamedTuple):
    """The first pass's parameters."""

    wide_m2: float  # tracks with a wider position variance wait for the second pass
    gate_chi2: float  # the tracks' gate
    ally_gate_chi2: float  # the allies' gate
    friendly_code: int  # the label of a friendly detection in the tracker's ``last_detection_track``
    limits: Limits  # the assignment's


class FirstPass(NamedTuple):
    """What the first pass did."""

    lam: np.ndarray  # (M,) every track's largest position variance
    n_tight: int  # the tracks that were targets (lam <= wide_m2)
    n_friendly: int  # detections the allies took
    ambiguous_pairs: int  # of the tracks' assignment
    given: Updates  # the detections given to tracks
    free: np.ndarray  # the detections left (not given, not friendly, not inside an ally's gate)


def first_pass_targets(
    states: TrackStates, allies_pos_m: np.ndarray, wide_m2: float
) -> tuple[np.ndarray, np.ndarray, Gaussians]:
    """``lam`` (every track's largest position variance), the ``tight`` tracks (``lam <=
    wide_m2``), and the targets: the tight tracks' positions, then the allies' (zero covariance)."""
    x, p = states
    lam = max_eig(pos_cov(p))
    tight = np.flatnonzero(lam <= wide_m2)
    n_a = allies_pos_m.shape[0]
    return (
        lam,
        tight,
        Gaussians(
            np.concatenate((x[tight, :2], allies_pos_m)), np.concatenate((pos_cov(p[tight]), np.zeros((n_a, 3))))
        ),
    )


def split_pairs(
    pairs: GatedPairs,
    scan: np.ndarray,
    n_tight: int,
    n_allies: int,
    gate_chi2: float,
    ally_gate_chi2: float,
    n_det: int,
) -> tuple[Candidates, np.ndarray, Candidates]:
    """The gated pairs (targets ``0..n_tight-1`` tracks, then the allies), each under its own gate,
    as the allies' problem (columns ``scan * n_allies + ally``) and the tracks' (columns ``scan *
    n_tight + track``), costs ``d2 + ln det S``; also which detections are inside an ally's gate.
    Pairs keep their order."""
    to_ally = pairs.tgt >= n_tight
    cost = pairs.d2 + pairs.log_det_s
    scan_of = scan[pairs.det]
    a = to_ally & (pairs.d2 <= ally_gate_chi2)
    t = ~to_ally & (pairs.d2 <= gate_chi2)
    allies = Candidates(pairs.det[a], scan_of[a] * max(n_allies, 1) + (pairs.tgt[a] - n_tight), cost[a])
    tracks = Candidates(pairs.det[t], scan_of[t] * max(n_tight, 1) + pairs.tgt[t], cost[t])
    near_ally = np.zeros(n_det, dtype=bool)
    near_ally[allies.det] = True
    return allies, near_ally, tracks


def drop_friendly(
    ally_col: np.ndarray, pairs: Candidates, src: np.ndarray, det_track: np.ndarray, friendly_code: int
) -> tuple[np.ndarray, int, Candidates]:
    """The detections the allies took (``ally_col >= 0``) are friendly: marked ``friendly_code``
    in ``det_track`` (by input index ``src``); returns the mask, their number, and the tracks'
    pairs without them."""
    friendly = ally_col >= 0
    det_track[src[friendly]] = friendly_code
    keep = ~friendly[pairs.det]
    return friendly, int(friendly.sum()), Candidates(pairs.det[keep], pairs.col[keep], pairs.cost[keep])


def on_tracks(
    col_of_det: np.ndarray, friendly: np.ndarray, near_ally: np.ndarray, tight: np.ndarray, n_tight: int
) -> tuple[Updates, np.ndarray]:
    """The detections given a track (in order) and its row (``tight[col % n_tight]``), and the
    detections left free (neither assigned, nor friendly, nor inside an ally's gate)."""
    given = np.flatnonzero(~friendly & (col_of_det >= 0))
    free = np.flatnonzero(~friendly & (col_of_det < 0) & ~near_ally)
    return Updates(given, tight[col_of_det[given] % max(n_tight, 1)]), free


@kernel("estimator.kernels.passes:first_pass")
@np.errstate(all="ignore")  # as the kernel: inf and NaN, no warnings
def first_pass(
    states: TrackStates,
    allies_pos_m: np.ndarray,
    dets: Detections,
    cov: np.ndarray,
    det_track: np.ndarray,
    rules: PassRules,
) -> FirstPass:
    """The first pass over the detections ``dets`` (covariances ``cov``); marks the friendly ones
    in ``det_track`` (indexed by ``dets.src``)."""
    n_det = dets.pos_m.shape[0]
    lam, tight, targets = first_pass_targets(states, allies_pos_m, rules.wide_m2)
    pairs = gate(Gaussians(dets.pos_m, cov), targets, max(rules.gate_chi2, rules.ally_gate_chi2))
    ally_pairs, near_ally, track_pairs = split_pairs(
        pairs, dets.scan, tight.size, allies_pos_m.shape[0], rules.gate_chi2, rules.ally_gate_chi2, n_det
    )
    allies: Assignment = assign(ally_pairs, n_det, rules.limits)
    friendly, n_friendly, track_pairs = drop_friendly(
        allies.col_of_det, track_pairs, dets.src, det_track, rules.friendly_code
    )
    tracks: Assignment = assign(track_pairs, n_det, rules.limits)
    given, free = on_tracks(tracks.col_of_det, friendly, near_ally, tight, tight.size)
    return FirstPass(lam, int(tight.size), n_friendly, tracks.ambiguous_pairs, given, free)


@kernel("estimator.kernels.passes:rescue_pairs")
@np.errstate(all="ignore")  # as the kernel: inf and NaN, no warnings
def rescue_pairs(
    states: TrackStates,
    cand: np.ndarray,
    widen_m2: float,
    dets: Gaussians,
    scan: np.ndarray,
    free: np.ndarray,
    gate_chi2: float,
) -> Candidates:
    """A second pass's assignment problem: the detections ``free`` (rows of ``dets``, ``scan``)
    gated against the tracks ``cand``, their position variance widened by ``widen_m2`` on the
    diagonal; the pairs' detections are indices into ``free``, their columns ``scan * len(cand) +
    k``, their costs ``d2 + ln det S``."""
    x, p = states
    cov = pos_cov(p[cand])
    cov[:, 0] += widen_m2
    cov[:, 2] += widen_m2
    pairs = gate(Gaussians(dets.pos_m[free], dets.cov[free]), Gaussians(x[cand, :2], cov), gate_chi2)
    return Candidates(pairs.det, scan[free[pairs.det]] * cand.size + pairs.tgt, pairs.d2 + pairs.log_det_s)


@kernel("estimator.kernels.passes:weak_split")
@np.errstate(all="ignore")  # as the kernel: inf and NaN, no warnings
def weak_split(
    given: Updates, dets: Gaussians, cols: np.ndarray, lam: np.ndarray, ratio: float
) -> tuple[Updates, Updates]:
    """The updates ``given`` split into those made now and those that wait: a confirmed track
    (``cols``: the tracks' records) waits when the fused covariance of its detections is wider
    than ``ratio`` times its own (``lam``: the tracks' largest position variances)."""
    _, rf, count = fuse_measurements(given.track, dets.pos_m[given.det], dets.cov[given.det], lam.size)
    weak = cols["confirmed"] & (count > 0) & (max_eig(rf) > ratio * lam)
    w = weak[given.track]
    return Updates(given.det[~w], given.track[~w]), Updates(given.det[w], given.track[w])


@kernel("estimator.kernels.passes:fused_updates")
def fused_updates(given: Updates, dets: Gaussians, n_tracks: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The tracks that get a detection (ascending) and their fused measurement ``z_f``, ``R_f``."""
    zf, rf, count = fuse_measurements(given.track, dets.pos_m[given.det], dets.cov[given.det], n_tracks)
    upd = np.flatnonzero(count > 0)
    return upd, zf[upd], rf[upd]


@kernel("estimator.kernels.passes:mark_updated")
def mark_updated(
    upd: np.ndarray, given: Updates, cols: np.ndarray, t_s: float, det_track: np.ndarray, src: np.ndarray
) -> None:
    """After an update: the tracks ``upd`` (rows of the records ``cols``) were hit at ``t_s``; each
    detection ``given.det`` (input index ``src[det]``) is recorded as its track's id in ``det_track``."""
    cols["hit_now"][upd] = True
    cols["t_hit"][upd] = t_s
    det_track[src[given.det]] = cols["ids"][given.track]
