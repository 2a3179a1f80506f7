"""The tracker: detections of every sensor in, tracks of the enemy drones out.

Composed from the small parts of this package, in the manner of Stone Soup's
``MultiTargetTracker``; each ``step(t, scans, ally_pos)``:

1. checks and flattens the scans (``detections``; bad scans and detections are dropped and
   counted, never raised);
2. predicts every track to ``t`` (``filters``, ``kalman``);
3. gives each detection its covariance from its sensor's position (``measurement``);
4. gates detections against the tracks and against the allies' own reported positions
   (``gating``); assigns them per scan by global nearest neighbour (``association``) to the
   allies first (a detection an ally takes is friendly and dropped: friend or foe), then what
   is left to the tracks (``passes.first_pass``);
5. fuses each track's detections of the tick and updates the track (``kalman``); classifies
   (``classify``: payload from EO, GCS control from RF);
6. second passes over the detections left: the wide (coasting) tracks, then a manoeuvre rescue
   of confirmed tracks that got nothing (a wider gate, an update from the widened covariance;
   ``passes``);
7. starts tracks from the detections nobody took (``initiator``), except those inside an ally's
   gate;
8. runs the life cycle (``lifecycle``): M-of-N confirmation, deletion after ``max_coast_s``
   without detection (confirmed) or N ticks unconfirmed (tentative) or when the position
   covariance passes ``max_pos_std_m``, or after ``rf_max_misses`` / ``gr_max_misses`` ticks in
   a row in which an RF sensor was in range / the track was inside a ground radar's beam and
   nothing came, and merging of duplicate tracks. Ids are never reused.

With ``fusion: sequential`` steps 3-7 run once per scan, each scan seeing the tracks updated by
the scans before it; with ``batch`` (the default) once for the whole tick.

Each part's hot loops are kernels (``sim_vehicles.compiled``): readable NumPy functions with
their math in their docstrings, run as the compiled twins of ``estimator/kernels/`` unless
``CUAS_KERNELS=0``. The tracker hands them the arrays of ``estimator.types`` (the detections,
the filter states, one record per track) and parameters bundled once per tracker.
"""

from __future__ import annotations

import operator
from dataclasses import dataclass, field

import numpy as np

from estimator import classify
from estimator.association import LIMITS, assign
from estimator.config import SensorNoise, TrackerConfig
from estimator.detections import ScanArrays, flatten
from estimator.filters import IMMCV, FilterpyCV, KalmanCV
from estimator.gating import rows
from estimator.initiator import births
from estimator.lifecycle import LifeRules, ReportRules, ground_radar_beams, life_cycle, snapshot
from estimator.measurement import NoiseVariances, detection_cov
from estimator.passes import PassRules, first_pass, fused_updates, mark_updated, rescue_pairs, weak_split
from estimator.types import (
    SENSOR_CODES,
    Detections,
    Gaussians,
    TrackStates,
    Updates,
    join_tracks,
    new_tracks,
    no_detections,
)
from sim_vehicles.scans import KIND_CODES, Scan


def i64(a: np.ndarray) -> np.ndarray:
    """``a`` as a contiguous int64 array (the kernels' index type; no copy when it is one)."""
    return np.ascontiguousarray(a, dtype=np.int64)


def f64(a: np.ndarray) -> np.ndarray:
    """``a`` as a contiguous float64 array (the kernels' type; no copy when it is one)."""
    return np.ascontiguousarray(a, dtype=float)


_SCAN_FIELDS = operator.attrgetter("sensor_kind", "sensor_pos_m", "pos_m", "payload")
EO_CODE, RF_CODE, GR_CODE = SENSOR_CODES.eo, SENSOR_CODES.rf, SENSOR_CODES.ground_radar
WIDE_TRACK_M2 = (
    400.0  # tracks with a wider position variance (20 m std) are gated in a second pass, against the leftovers
)
NOT_TRACKED, FRIENDLY = -1, -2  # values of Tracker.last_detection_track besides track ids
MAX_ABS_POS_M = 1e7  # a coordinate beyond this (or NaN) is a bad detection
BEAM_MARGIN_RAD = 0.02  # a track is inside a ground radar's beam this far inside its edges
NO_UPDATES = Updates(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))


@dataclass(frozen=True)
class Tracks:
    """A snapshot of the tracks after one step, as arrays (row m is one track).

    ``cov`` is the full state covariance over ``[x, y, vx, vy]``; ``pos_cov_m2`` its position
    block. ``payload`` is -1 while unknown; ``payload_prob`` the class probabilities (M, 4).
    """

    t_s: float
    ids: np.ndarray  # (M,) int, stable, never reused
    pos_m: np.ndarray  # (M, 2)
    vel_m_s: np.ndarray  # (M, 2)
    cov: np.ndarray  # (M, 4, 4)
    payload: np.ndarray  # (M,) int, -1 unknown
    payload_prob: np.ndarray  # (M, 4)
    gcs_controlled: np.ndarray  # (M,) bool: heard by an RF sensor
    confirmed: np.ndarray  # (M,) bool
    age_ticks: np.ndarray  # (M,) ticks since birth (1 at birth)
    hits: np.ndarray  # (M,) ticks with at least one detection
    t_last_update_s: np.ndarray  # (M,)

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    @property
    def pos_cov_m2(self) -> np.ndarray:
        """(M, 2, 2) position covariance (for ellipses)."""
        return self.cov[:, :2, :2]

    @property
    def payload_confidence(self) -> np.ndarray:
        """(M,) probability of the most probable class."""
        return self.payload_prob.max(axis=1) if len(self) else np.zeros(0)

    def select(self, mask: np.ndarray) -> Tracks:
        """The tracks where ``mask`` (bool or index array) holds."""
        return Tracks(self.t_s, *(getattr(self, f)[mask] for f in _ARRAY_FIELDS))

    def confirmed_only(self) -> Tracks:
        return self.select(self.confirmed)

    def records(self, confirmed_only: bool = False) -> list[dict]:
        """Track dicts in the output format of docs/design.md, section 5."""
        out = []
        for m in range(len(self)):
            if confirmed_only and not self.confirmed[m]:
                continue
            out.append(
                {
                    "id": int(self.ids[m]),
                    "pos": [float(self.pos_m[m, 0]), float(self.pos_m[m, 1])],
                    "vel": [float(self.vel_m_s[m, 0]), float(self.vel_m_s[m, 1])],
                    "payload": int(self.payload[m]),
                    "confirmed": bool(self.confirmed[m]),
                }
            )
        return out


_ARRAY_FIELDS = (
    "ids",
    "pos_m",
    "vel_m_s",
    "cov",
    "payload",
    "payload_prob",
    "gcs_controlled",
    "confirmed",
    "age_ticks",
    "hits",
    "t_last_update_s",
)


@dataclass
class TrackerStats:
    """Counters of what the tracker dropped or did (since construction)."""

    ticks: int = 0
    bad_ticks: int = 0  # step() with a non-finite time or a time going backwards
    bad_scans: int = 0  # unknown sensor kind, bad sensor position or shapes
    bad_detections: int = 0  # non-finite or absurd (> 1e7 m) positions
    friendly_detections: int = 0  # assigned to an ally
    detections: int = 0  # accepted detections
    births: int = 0
    deletions: int = 0
    merges: int = 0
    rescues: int = 0
    ambiguous_pairs: int = 0
    extra: dict = field(default_factory=dict)


class Tracker:
    """Multi-sensor multi-target tracker of the enemy drones.

    ``sensor_params`` is anything with ``d_de_m`` and ``d_ae_rad`` (``WorldParams`` or
    ``SensorNoise``). ``step`` never raises on bad detections; it counts them in ``stats``.
    """

    def __init__(self, config: TrackerConfig | None = None, sensor_params=None) -> None:
        self.config = config or TrackerConfig()
        self.noise = SensorNoise.from_params(sensor_params) if sensor_params is not None else SensorNoise()
        c = self.config
        self.rf_range_m = float(getattr(sensor_params, "r_rf_m", c.rf_range_m))
        self.gr_range_m = float(getattr(sensor_params, "r_gr_m", c.gr_range_m))
        self._beams = np.zeros((0, 5))
        self._rf_sensors = np.zeros((0, 2))
        if c.motion_model == "imm":
            self.filter = IMMCV(
                (c.accel_std_m_s2, c.imm_manoeuvre_accel_std_m_s2), c.imm_switch_prob, c.init_speed_std_m_s
            )
        elif c.motion_model == "cv-filterpy":
            self.filter = FilterpyCV(c.accel_std_m_s2, c.init_speed_std_m_s)
        else:
            self.filter = KalmanCV(c.accel_std_m_s2, c.init_speed_std_m_s)
        # the kernels' parameters, built once (their types fixed: each kernel is compiled for them)
        self._noise_var = NoiseVariances.of(self.noise)
        self._likelihoods = classify.log_likelihoods(c.payload_correct_prob)
        self._pass_rules = PassRules(WIDE_TRACK_M2, float(c.gate_chi2), float(c.ally_gate_chi2), FRIENDLY, LIMITS)
        self._life_rules = LifeRules(
            int(c.confirm_n),
            int(c.confirm_m),
            float(c.max_pos_std_m**2),
            float(c.max_coast_s),
            int(c.rf_max_misses),
            self.rf_range_m,
            int(c.gr_max_misses),
            self.gr_range_m * 0.98,
            BEAM_MARGIN_RAD,
            float(c.merge_chi2),
            float(c.merge_pos_std_m**2),
            float(c.merge_vel_std_m_s**2),
            WIDE_TRACK_M2,
        )
        self._report_rules = ReportRules(
            float(c.payload_confident_prob), float(c.confirmed_max_pos_std_m**2), float(c.confirmed_coast_onboard_s)
        )
        self.stats = TrackerStats()
        self.t_s: float | None = None
        self._next_id = 1
        self._st = self.filter.empty()
        self._cols = new_tracks(np.zeros(0, dtype=np.int64), 0.0, classify.prior(0))  # one record per track
        self._snapshot = self._make_snapshot(0.0)
        self._n_input = 0
        self.last_detection_track = np.zeros(0, dtype=np.int64)
        """For each input detection of the last step (scans in order): the id of the track it
        updated or started, ``FRIENDLY`` (-2) for an ally's, ``NOT_TRACKED`` (-1) otherwise."""

    # -- state ------------------------------------------------------------------------------

    @property
    def n_tracks(self) -> int:
        return int(self._cols.shape[0])

    @property
    def tracks(self) -> Tracks:
        """The tracks after the last step."""
        return self._snapshot

    def _states(self) -> TrackStates:
        """The filter's (combined) states as the kernels take them."""
        x, p = self.filter.combined(self._st)
        return TrackStates(x, p)  # float64, C-contiguous: the filters' arrays

    def _keep(self, mask: np.ndarray) -> None:
        for k in self._st:
            self._st[k] = self._st[k][mask]
        self._cols = self._cols.compress(mask)  # (a mask index of records is three times slower)

    def _append(self, st_new: dict, n: int, t_s: float) -> np.ndarray:
        """Append n new tracks; returns their indices."""
        m0 = self.n_tracks
        for k in self._st:
            self._st[k] = np.concatenate((self._st[k], st_new[k]))
        ids = np.arange(self._next_id, self._next_id + n)
        self._next_id += n
        self._cols = join_tracks(self._cols, new_tracks(ids, t_s, classify.prior(n)))
        self.stats.births += n
        return np.arange(m0, m0 + n)

    # -- input ------------------------------------------------------------------------------

    def _flatten(self, scans: list[Scan], flat: tuple | None = None) -> Detections:
        """Scans to flat arrays: a compiled path for well-formed input (from the flat arrays of a
        ``ScanList`` when it has them), a checking one otherwise."""
        try:
            fast = self._flatten_arrays(*flat) if flat is not None and len(flat) == 5 else None
            if fast is None:
                fast = self._flatten_fast(scans)
        except (ValueError, TypeError, AttributeError, IndexError):
            fast = None
        if fast is not None:
            b, self._rf_sensors, self._n_input, n_bad = fast
            self.stats.bad_detections += n_bad
            return b
        b = self._flatten_checked(scans)
        self._rf_sensors = self._rf_positions(scans)
        ok = (np.abs(b.pos_m) <= MAX_ABS_POS_M).all(axis=1) & (np.abs(b.sensor_pos_m) <= MAX_ABS_POS_M).all(axis=1)
        if not ok.all():
            self.stats.bad_detections += int((~ok).sum())
            b = b.take(ok)
        return b

    @staticmethod
    def _flatten_fast(scans: list[Scan]) -> tuple[Detections, np.ndarray, int, int] | None:
        """``(detections, RF sensor positions, input detections, bad detections)``, or None for
        input that needs the checking path."""
        if not scans:
            return None
        kinds_raw, spos_l, pos_l, pay_l = zip(*map(_SCAN_FIELDS, scans))
        kinds_l = list(map(KIND_CODES.get, kinds_raw))
        if None in kinds_l:
            return None
        lens_l = list(map(len, pos_l))
        if lens_l != list(map(len, pay_l)):
            return None
        return Tracker._flatten_arrays(
            np.array(kinds_l, dtype=np.int64),
            np.concatenate(spos_l),
            np.array(lens_l),
            np.concatenate(pos_l),
            np.concatenate(pay_l),
        )

    @staticmethod
    def _flatten_arrays(
        kinds: np.ndarray, spos: np.ndarray, lens: np.ndarray, pos: np.ndarray, payload: np.ndarray
    ) -> tuple[Detections, np.ndarray, int, int] | None:
        """``_flatten_fast`` from the scans' arrays already concatenated (kind codes, sensor
        positions, lengths) and their detections' (positions, payloads); None when malformed."""
        kinds, lens = np.asarray(kinds), np.asarray(lens)
        spos = np.asarray(spos).astype(float, copy=False).reshape(-1, 2)
        pos = np.asarray(pos).astype(float, copy=False)
        payload = np.asarray(payload)
        if (
            kinds.dtype.kind not in "iu"
            or lens.dtype.kind not in "iu"
            or kinds.shape != lens.shape
            or kinds.ndim != 1
            or spos.shape[0] != kinds.shape[0]
            or pos.ndim != 2
            or pos.shape[1] != 2
            or payload.shape != (pos.shape[0],)
            or payload.dtype.kind not in "iu"
        ):
            return None
        out = flatten(ScanArrays(i64(kinds), f64(spos), i64(lens), f64(pos), i64(payload)), SENSOR_CODES, MAX_ABS_POS_M)
        if out.n_bad < 0:  # malformed scans (kinds, sensor positions, lengths)
            return None
        return out.dets, out.rf_sensor_pos_m, pos.shape[0], out.n_bad

    def _flatten_checked(self, scans: list[Scan]) -> Detections:
        pos, spos, scan_i, kind, payload, src = [], [], [], [], [], []
        offset = 0
        for i, s in enumerate(scans):
            start = offset
            try:
                offset += len(s.pos_m)
            except (TypeError, AttributeError):
                pass
            try:
                code = KIND_CODES.get(s.sensor_kind)
                sp = np.asarray(s.sensor_pos_m, dtype=float).reshape(2)
                p = np.asarray(s.pos_m, dtype=float)
                if p.size == 0:
                    continue
                p = p.reshape(-1, 2)
                pl = np.asarray(s.payload).reshape(-1) if s.payload is not None else np.full(p.shape[0], -1)
                if code is None or not (np.abs(sp) <= MAX_ABS_POS_M).all() or pl.shape[0] != p.shape[0]:
                    raise ValueError
                pl = np.where(np.isfinite(pl.astype(float)), pl, -1).astype(np.int64)
                pl = np.where((pl >= 0) & (pl <= 3), pl, -1)
            except (ValueError, TypeError, AttributeError):
                self.stats.bad_scans += 1
                continue
            pos.append(p)
            spos.append(np.broadcast_to(sp, p.shape))
            scan_i.append(np.full(p.shape[0], i, dtype=np.int64))
            kind.append(np.full(p.shape[0], code, dtype=np.int64))
            payload.append(pl)
            src.append(np.arange(start, start + p.shape[0]))
        self._n_input = offset
        if not pos:
            return no_detections()
        return Detections(
            np.concatenate(pos),
            np.concatenate(spos),
            np.concatenate(scan_i),
            np.concatenate(kind),
            np.concatenate(payload),
            np.concatenate(src),
        )

    @staticmethod
    def _rf_positions(scans: list[Scan]) -> np.ndarray:
        out = []
        for s in scans:
            if getattr(s, "sensor_kind", None) == "rf":
                try:
                    sp = np.asarray(s.sensor_pos_m, dtype=float).reshape(2)
                except (ValueError, TypeError):
                    continue
                if np.isfinite(sp).all():
                    out.append(sp)
        return np.array(out).reshape(-1, 2)

    # -- one tick ---------------------------------------------------------------------------

    def step(self, t_s: float, scans: list[Scan], ally_pos_m: np.ndarray | None = None) -> Tracks:
        """Fuse the scans of time ``t_s`` given the allies' own positions (N, 2); returns the tracks."""
        self.stats.ticks += 1
        self.last_detection_track = np.zeros(0, dtype=np.int64)
        try:
            t_s = float(t_s)
        except (TypeError, ValueError):
            t_s = float("nan")
        if not np.isfinite(t_s) or (self.t_s is not None and t_s < self.t_s):
            self.stats.bad_ticks += 1
            return self._snapshot
        allies = np.zeros((0, 2)) if ally_pos_m is None else np.asarray(ally_pos_m, dtype=float).reshape(-1, 2)
        allies = f64(allies[np.isfinite(allies).all(axis=1)])
        flat = getattr(scans, "flat", None)
        if flat is None:  # a ScanList with its flat arrays is read through them alone (its Scans unbuilt)
            scans = list(scans or [])
        dets = self._flatten(scans, flat)
        self.last_detection_track = np.full(max(self._n_input, dets.pos_m.shape[0]), NOT_TRACKED, dtype=np.int64)
        self.stats.detections += dets.pos_m.shape[0]

        if self.t_s is not None and t_s > self.t_s and self.n_tracks:
            self.filter.predict(self._st, t_s - self.t_s)
        self.t_s = t_s
        self._cols["hit_now"] = False
        self._cols["rf_now"] = False
        cov = detection_cov(dets.sensor_pos_m, dets.pos_m, self._noise_var)
        self._beams = (
            ground_radar_beams(dets, SENSOR_CODES)
            if self.config.gr_max_misses > 0 and dets.pos_m.shape[0]
            else np.zeros((0, 5))
        )
        if self.config.fusion == "sequential" and dets.pos_m.shape[0]:
            bounds = np.flatnonzero(np.diff(dets.scan)) + 1
            for idx in np.split(np.arange(dets.pos_m.shape[0]), bounds):
                self._process(dets.take(idx), rows(cov, idx), allies, t_s)
        else:
            self._process(dets, cov, allies, t_s)
        self._life_cycle(t_s)
        self._snapshot = self._make_snapshot(t_s)
        return self._snapshot

    def _process(self, b: Detections, cov: np.ndarray, allies: np.ndarray, t_s: float) -> None:
        """Associate and update for one batch of detections (the tick, or one scan): the passes of
        ``estimator.passes``, then births from what is left."""
        c = self.config
        if b.pos_m.shape[0] == 0:
            return
        m = self.n_tracks
        meas = Gaussians(b.pos_m, cov)
        # pass 1: tracks of moderate spread and the allies (friend or foe first); wide (coasting)
        # tracks wait for pass 2
        fp = first_pass(self._states(), allies, b, cov, self.last_detection_track, self._pass_rules)
        self.stats.friendly_detections += fp.n_friendly
        self.stats.ambiguous_pairs += fp.ambiguous_pairs
        given, pending, free = fp.given, NO_UPDATES, fp.free
        if given.det.size:
            if c.rescue_speed_m_s > 0 and c.weak_update_ratio > 0:
                given, pending = weak_split(given, meas, self._cols, fp.lam, float(c.weak_update_ratio))
            if given.det.size:
                self._update(b, meas, given, m, t_s, 0.0)
        # pass 2: the wide tracks against what is left
        if free.size and fp.n_tight < m:
            wide = np.flatnonzero(~(fp.lam <= WIDE_TRACK_M2))  # the rows not in the first pass
            free = self._second_pass(b, meas, free, wide, m, t_s, 0.0, NO_UPDATES)
        # pass 3: manoeuvre rescue of confirmed tracks still without a detection (or with weak ones)
        if free.size and c.rescue_speed_m_s > 0 and m:
            cand = np.flatnonzero(self._cols["confirmed"][:m] & ~self._cols["hit_now"][:m])
            free = self._second_pass(b, meas, free, cand, m, t_s, c.rescue_speed_m_s, pending)
        elif pending.det.size:
            self._update(b, meas, pending, m, t_s, 0.0)
        # new tracks from what is left (not next to an ally)
        if free.size:
            leftover = Gaussians(rows(b.pos_m, free), rows(cov, free))
            z, r, member = births(leftover, b.scan.take(free), float(c.gate_chi2))
            if z.shape[0]:
                new_idx = self._append(self.filter.init(z, r), z.shape[0], t_s)
                used = member >= 0
                self.last_detection_track[b.src.take(free[used])] = self._cols["ids"].take(new_idx[member[used]])
                self._classify(Updates(free[used], new_idx[member[used]]), b)

    def _update(self, b: Detections, meas: Gaussians, given: Updates, m: int, t_s: float, inflate_m_s: float) -> None:
        """Fuse the detections ``given.det`` into their tracks ``given.track`` and update those tracks."""
        upd, zu, ru = fused_updates(given, meas, m)
        if inflate_m_s > 0:
            self.filter.inflate(self._st, upd, inflate_m_s)
            self.stats.rescues += int(upd.size)
        self.filter.update(self._st, upd, zu, ru)
        self._classify(given, b)
        mark_updated(upd, given, self._cols, float(t_s), self.last_detection_track, b.src)

    def _second_pass(
        self,
        b: Detections,
        meas: Gaussians,
        free: np.ndarray,
        cand: np.ndarray,
        m: int,
        t_s: float,
        inflate_m_s: float,
        pending: Updates,
    ) -> np.ndarray:
        """Associate the free detections to the tracks ``cand``, their covariance widened by a
        velocity change ``inflate_m_s`` over one tick (0: as they are); update those that get
        one (from the widened covariance: a manoeuvring target's track jumps to it), with their
        ``pending`` updates too; tracks with pending updates and nothing new are updated from
        those as usual. Returns the detections still free."""
        got_t = self._rescue_assign(b, meas, free, cand, inflate_m_s)
        if got_t is None:
            if pending.det.size:
                self._update(b, meas, pending, m, t_s, 0.0)
            return free
        got, ti = got_t
        rescued = np.zeros(m, dtype=bool)
        rescued[ti] = True
        with_new = rescued.take(pending.track) if pending.track.size else np.zeros(0, dtype=bool)
        if pending.det.size and (~with_new).any():
            self._update(b, meas, Updates(pending.det[~with_new], pending.track[~with_new]), m, t_s, 0.0)
        self._update(
            b,
            meas,
            Updates(np.concatenate((free[got], pending.det[with_new])), np.concatenate((ti, pending.track[with_new]))),
            m,
            t_s,
            inflate_m_s,
        )
        return free[~got]

    def _rescue_assign(
        self, b: Detections, meas: Gaussians, free: np.ndarray, cand: np.ndarray, inflate_m_s: float
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """GNN of the free detections to the widened tracks ``cand``: (mask over free, track rows) or None."""
        if cand.size == 0 or free.size == 0:
            return None
        pairs = rescue_pairs(
            self._states(), cand, float(inflate_m_s**2), meas, b.scan, free, float(self.config.gate_chi2)
        )
        if pairs.det.size == 0:
            return None
        col_of = assign(pairs, free.size, LIMITS).col_of_det
        got = col_of >= 0
        if not got.any():
            return None
        return got, cand[col_of[got] % cand.size]

    def _classify(self, given: Updates, b: Detections) -> None:
        """Onboard/ground flags, GCS control from RF and the payload update (``classify``) of
        the tracks ``given.track`` from their detections ``given.det`` of ``b``."""
        classify.update(given, b, self._cols, SENSOR_CODES, self._likelihoods)

    def _life_cycle(self, t_s: float) -> None:
        if self.n_tracks == 0:
            return
        keep, merged, deleted = life_cycle(
            self._cols,
            self._states(),
            self._rf_sensors,
            self._beams,
            float(t_s),
            self._life_rules,
        )
        self.stats.merges += merged
        self.stats.deletions += deleted
        if deleted:
            self._keep(keep)

    def _make_snapshot(self, t_s: float) -> Tracks:
        # the payload class probabilities (from a contiguous copy: numpy's contiguous loop, as before the records);
        # the decision is the snapshot's
        prob = np.exp(np.ascontiguousarray(self._cols["logp"]))
        s = snapshot(self._cols, self._states(), prob, float(t_s), self._report_rules)
        return Tracks(
            t_s=t_s,
            ids=s.ids,
            pos_m=s.pos_m,
            vel_m_s=s.vel_m_s,
            cov=s.cov,
            payload=s.payload,
            payload_prob=prob,
            gcs_controlled=s.gcs,
            confirmed=s.confirmed,
            age_ticks=s.age,
            hits=s.hits,
            t_last_update_s=s.t_hit,
        )
