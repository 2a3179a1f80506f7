"""Sensor models of the paper (Section V-C), over every sensor-target pair (one compiled pass).

Every sensor is a row of a ``SensorTable`` (ground radars first, then for each ally its radar,
its EO camera and its RF sensor). A sensor detects a target when the target is within its range
and field of view, passes the kind's filter (RF: GCS-controlled enemies only; a drone's sensors
never report the drone itself) and a Bernoulli draw with the sensor's detection probability.
The detected position is ``o = p_TA + h(dp)`` with the paper's noise ``h``:

    dp_D = dp / |dp| * d_DE * U(-0.5, 0.5)        (along the line of sight)
    dp_A = dp_perp   * d_AE * U(-0.5, 0.5)        (across it; dp_perp = (dp_y, -dp_x))

so the range error has variance d_DE^2 / 12 and the cross-range error (|dp| d_AE)^2 / 12.

``sense`` runs one tick of it. Its loops are kernels (``sim_vehicles.compiled``): ``sensor_state``
(every sensor's pose and activity, every target's position and visibility, from the state),
``count_pairs`` and ``detect_pairs`` (the pairs within range and allowed, then those in the field
of view that pass the draw) and ``place`` (the noise h(dp) and the payloads). The readable forms
are here; the compiled ones in ``sim_vehicles.kernels`` walk the pairs sensor by sensor, target by
target, with the same arithmetic (detections equal bit for bit), and leave the random draws and
the headings' cosines and sines to numpy, so that the world's random stream is the same.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from sim_vehicles.compiled import kernel
from sim_vehicles.geometry import TWO_PI, wrap_angle  # noqa: F401  (re-exported)
from sim_vehicles.params import WorldParams
from sim_vehicles.state import Allies, Enemies, GroundRadars

GROUND_RADAR, DRONE_RADAR, EO, RF = 0, 1, 2, 3
SENSOR_KINDS = ("ground_radar", "drone_radar", "eo", "rf")
KIND_PREFIX = ("gr", "dr", "eo", "rf")

TRUTH_ALLY, TRUTH_ENEMY, TRUTH_CLUTTER = 0, 1, 2
NO_PAYLOAD = -1


@dataclass(frozen=True)
class SensorTable:
    """Static description of every sensor of a world: ids, kinds, owners, per-sensor constants."""

    ids: tuple[str, ...]
    kind: np.ndarray  # (S,) int
    owner: np.ndarray  # (S,) ally index, -1 for ground radars
    range_m: np.ndarray  # (S,)
    half_fov_rad: np.ndarray  # (S,) pi or more = omnidirectional
    prob: np.ndarray  # (S,)
    range2_m2: np.ndarray  # (S,) range squared
    cos_half_fov: np.ndarray  # (S,) -1 for omnidirectional sensors
    is_rf: np.ndarray  # (S,) bool

    @staticmethod
    def build(params: WorldParams, n_allies: int) -> SensorTable:
        n_gr = len(params.p_gr_m)
        kinds = [GROUND_RADAR] * n_gr
        owners = [-1] * n_gr
        ids = [f"gr-{i + 1}" for i in range(n_gr)]
        for i in range(n_allies):
            for kind in (DRONE_RADAR, EO, RF):
                kinds.append(kind)
                owners.append(i)
                ids.append(f"{KIND_PREFIX[kind]}-{i + 1}")
        kind = np.array(kinds, dtype=np.int64)
        per_kind_range = np.array([params.r_gr_m, params.r_ad_m, params.r_eo_m, params.r_rf_m])
        per_kind_fov = np.array([params.rho_gr_rad, params.rho_ad_rad, params.rho_eo_rad, TWO_PI])
        per_kind_prob = np.array([params.pr_gr, params.pr_dr, params.pr_eo, params.pr_rf])
        half_fov = np.minimum(per_kind_fov[kind] / 2.0, math.pi)
        return SensorTable(
            ids=tuple(ids),
            kind=kind,
            owner=np.array(owners, dtype=np.int64),
            range_m=per_kind_range[kind],
            half_fov_rad=half_fov,
            prob=per_kind_prob[kind],
            range2_m2=per_kind_range[kind] ** 2,
            cos_half_fov=np.where(half_fov >= math.pi, -1.0, np.cos(half_fov)),
            is_rf=kind == RF,
        )

    def __len__(self) -> int:
        return len(self.ids)


@dataclass(frozen=True)
class Detections:
    """One tick of sensor output: every active sensor's scan, as flat arrays.

    ``det_*`` rows are sorted by sensor. ``truth_*`` say what caused each detection; they are for
    logs and metrics only, never for the ground station.
    """

    t_s: float
    sensors: SensorTable
    sensor_pos_m: np.ndarray  # (S, 2)
    sensor_heading_rad: np.ndarray  # (S,) centre of the field of view
    sensor_active: np.ndarray  # (S,) bool
    det_sensor: np.ndarray  # (K,) sensor row
    det_pos_m: np.ndarray  # (K, 2)
    det_payload: np.ndarray  # (K,) -1 when not identified
    truth_kind: np.ndarray  # (K,) TRUTH_ALLY | TRUTH_ENEMY | TRUTH_CLUTTER
    truth_index: np.ndarray  # (K,) ally or enemy index, -1 for clutter

    def __len__(self) -> int:
        return int(self.det_sensor.shape[0])

    def scan_bounds(self) -> np.ndarray:
        """Row offsets: the detections of sensor s are rows ``bounds[s]:bounds[s+1]``."""
        return np.searchsorted(self.det_sensor, np.arange(len(self.sensors) + 1))

    def scans(self) -> Iterator[dict]:
        """The active sensors' scans in the JSON-lines form of docs/design.md, section 5."""
        bounds = self.scan_bounds()
        for s in np.flatnonzero(self.sensor_active):
            lo, hi = bounds[s], bounds[s + 1]
            dets = []
            for k in range(lo, hi):
                det = {"pos": [float(self.det_pos_m[k, 0]), float(self.det_pos_m[k, 1])]}
                if self.det_payload[k] >= 0:
                    det["payload"] = int(self.det_payload[k])
                dets.append(det)
            yield {
                "t": self.t_s,
                "sensor_id": self.sensors.ids[s],
                "sensor_kind": SENSOR_KINDS[self.sensors.kind[s]],
                "sensor_pos": [float(self.sensor_pos_m[s, 0]), float(self.sensor_pos_m[s, 1])],
                "detections": dets,
            }

    def truth_records(self) -> Iterator[dict]:
        """Per scan, what caused each detection (same order as ``scans``)."""
        bounds = self.scan_bounds()
        names = ("ally", "enemy", "clutter")
        for s in np.flatnonzero(self.sensor_active):
            lo, hi = bounds[s], bounds[s + 1]
            yield {
                "t": self.t_s,
                "sensor_id": self.sensors.ids[s],
                "causes": [
                    {"kind": names[self.truth_kind[k]], "index": int(self.truth_index[k])} for k in range(lo, hi)
                ],
            }


def noise(dp: np.ndarray, dist: np.ndarray, u: np.ndarray, params: WorldParams | Readout) -> np.ndarray:
    """The paper's h(dp) for rows of relative positions ``dp`` with uniform draws ``u`` in [0,1)^2
    (``params``: anything with ``d_de_m`` and ``d_ae_rad``).

    h = dp / |dp| * d_DE * (u0 - 1/2) + (dp_y, -dp_x) * d_AE * (u1 - 1/2)
    """
    a = (u[:, 0] - 0.5) * params.d_de_m / dist
    b = (u[:, 1] - 0.5) * params.d_ae_rad
    out = np.empty_like(dp)
    out[:, 0] = dp[:, 0] * a + dp[:, 1] * b
    out[:, 1] = dp[:, 1] * a - dp[:, 0] * b
    return out


def allowed_pairs(table: SensorTable, target_rf: np.ndarray, target_owner: np.ndarray) -> np.ndarray:
    """(S, T) pairs a sensor may ever report: not its own drone; RF only GCS-controlled enemies.

    ``target_rf`` marks the targets an RF sensor can see; ``target_owner`` is the ally index of a
    target, -2 for enemies. Constant during a trial.
    """
    allowed = table.owner[:, None] != target_owner[None, :]
    allowed[table.is_rf] &= target_rf[None, :]
    return allowed


class SensorState(NamedTuple):
    """Every sensor's pose and activity and every target's position and visibility at one tick:
    the scene the sensors look at (targets: the allies, then the enemies)."""

    sensor_pos_m: np.ndarray  # (S, 2)
    sensor_heading_rad: np.ndarray  # (S,) centre of the field of view, wrapped
    sensor_active: np.ndarray  # (S,) bool
    target_pos_m: np.ndarray  # (T, 2)
    target_visible: np.ndarray  # (T,) bool: functional allies, enemies in flight


class Coverage(NamedTuple):
    """Which (sensor, target) pairs a trial's sensors may detect, and how likely: what the pair
    loops read (constant during the trial)."""

    range2_m2: np.ndarray  # (S,) range squared
    cos_half_fov: np.ndarray  # (S,) -1 for omnidirectional sensors
    prob: np.ndarray  # (S,) detection probability
    pair_allowed: np.ndarray  # (S, T) bool, ``allowed_pairs``


class Readout(NamedTuple):
    """How a detection is reported: the noise h(dp) and the payloads (constant during the trial)."""

    kind: np.ndarray  # (S,) int GROUND_RADAR | DRONE_RADAR | EO | RF
    target_payload: np.ndarray  # (T,) int l^ED of the enemies, -1 for the allies
    n_allies: int  # targets 0..n_allies-1 are the allies
    d_de_m: float  # d_DE of h(dp)
    d_ae_rad: float  # d_AE of h(dp)
    r_eo_payload_m: float  # an EO sensor reads an enemy's payload within this range


class SensorSetup(NamedTuple):
    """A trial's sensors and targets as ``sense`` reads them."""

    coverage: Coverage
    readout: Readout

    @classmethod
    def of(
        cls,
        table: SensorTable,
        params: WorldParams,
        pair_allowed: np.ndarray,
        target_payload: np.ndarray,
        n_allies: int,
    ) -> SensorSetup:
        coverage = Coverage(table.range2_m2, table.cos_half_fov, table.prob, pair_allowed)
        readout = Readout(
            kind=table.kind,
            target_payload=np.asarray(target_payload, dtype=np.int64),
            n_allies=int(n_allies),
            d_de_m=float(params.d_de_m),
            d_ae_rad=float(params.d_ae_rad),
            r_eo_payload_m=float(params.r_eo_payload_m),
        )
        return cls(coverage, readout)


class Boresight(NamedTuple):
    """numpy's cosine and sine of every sensor's heading (the unit vector of its boresight)."""

    cos_heading: np.ndarray  # (S,)
    sin_heading: np.ndarray  # (S,)


class Pairs(NamedTuple):
    """The detected (sensor, target) pairs, sensor by sensor, target by target."""

    sensor: np.ndarray  # (K,) int64 sensor row
    target: np.ndarray  # (K,) int64 target row
    dx_m: np.ndarray  # (K,) dp = target - sensor
    dy_m: np.ndarray  # (K,)
    dist_m: np.ndarray  # (K,) |dp|


class Placed(NamedTuple):
    """Each detection's reported position, payload and cause."""

    pos_m: np.ndarray  # (K, 2) p_TA + h(dp)
    payload: np.ndarray  # (K,) int64, NO_PAYLOAD when not identified
    truth_kind: np.ndarray  # (K,) int64 TRUTH_ALLY | TRUTH_ENEMY
    truth_index: np.ndarray  # (K,) int64 ally or enemy index


@kernel("sim_vehicles.kernels:sensor_state")
def sensor_state(radars: GroundRadars, allies: Allies, enemies: Enemies, tick: int) -> SensorState:
    """The scene of tick ``tick``: the ground radars, then each ally's radar, EO (boresight heading
    + EO angle) and RF at the ally's position, headings wrapped; a ground radar always active, an
    ally's sensors when it is functional (its radar also only when on); the targets' positions and
    which are visible (functional allies, enemies functional and launched)."""
    n_gr, n = radars.pos_m.shape[0], allies.pos_m.shape[0]
    heading = np.repeat(allies.heading_rad, 3)
    heading[1::3] += allies.eo_rad
    active = np.ones(n_gr + 3 * n, dtype=bool)
    drone_active = np.repeat(allies.functional, 3)
    drone_active[0::3] &= allies.radar_on
    active[n_gr:] = drone_active
    flying = enemies.functional & (enemies.launch_tick <= tick)
    return SensorState(
        sensor_pos_m=np.concatenate((radars.pos_m, np.repeat(allies.pos_m, 3, axis=0))),
        sensor_heading_rad=np.concatenate((radars.heading_rad, wrap_angle(heading))),
        sensor_active=active,
        target_pos_m=np.concatenate((allies.pos_m, enemies.pos_m)),
        target_visible=np.concatenate((allies.functional, flying)),
    )


def _pairs_in_reach(scene: SensorState, coverage: Coverage) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``dx, dy, d2, mask`` of every (sensor, target) pair: dp = target - sensor, its squared
    length, and the pairs within range and allowed, with the sensor active and the target visible."""
    dx = scene.target_pos_m[None, :, 0] - scene.sensor_pos_m[:, 0, None]
    dy = scene.target_pos_m[None, :, 1] - scene.sensor_pos_m[:, 1, None]
    d2 = dx * dx + dy * dy
    mask = d2 <= coverage.range2_m2[:, None]
    mask &= coverage.pair_allowed
    mask &= scene.sensor_active[:, None]
    mask &= scene.target_visible[None, :]
    return dx, dy, d2, mask


@kernel("sim_vehicles.kernels:count_pairs")
def count_pairs(scene: SensorState, coverage: Coverage) -> int:
    """How many pairs are within range and allowed (sensor active, target visible): the number of
    detection draws of the tick."""
    return int(np.count_nonzero(_pairs_in_reach(scene, coverage)[3]))


@kernel("sim_vehicles.kernels:detect_pairs")
def detect_pairs(scene: SensorState, boresight: Boresight, coverage: Coverage, draws: np.ndarray) -> Pairs:
    """The pairs of ``count_pairs`` (in the order of ``np.flatnonzero`` of their mask), the q-th
    drawing ``draws[q]``, that are detected: in the field of view, i.e. the angle between dp and
    the boresight b at most half the field of view (``dp . b >= |dp| cos(fov / 2)``;
    omnidirectional sensors have cos = -1), and ``draws[q] < prob``."""
    dx, dy, d2, mask = _pairs_in_reach(scene, coverage)
    idx = np.flatnonzero(mask)
    si, ti = np.divmod(idx, mask.shape[1])
    dpx, dpy = dx.ravel()[idx], dy.ravel()[idx]
    dist = np.sqrt(d2.ravel()[idx])
    keep = dpx * boresight.cos_heading[si] + dpy * boresight.sin_heading[si] >= dist * coverage.cos_half_fov[si]
    keep &= draws < coverage.prob[si]
    return Pairs(sensor=si[keep], target=ti[keep], dx_m=dpx[keep], dy_m=dpy[keep], dist_m=dist[keep])


@kernel("sim_vehicles.kernels:place")
def place(target_pos_m: np.ndarray, pairs: Pairs, readout: Readout, draws: np.ndarray) -> Placed:
    """Each detection's reported position ``p_TA + h(dp)`` with the uniform ``draws`` (K, 2), its
    payload (an EO sensor within ``r_eo_payload_m`` of an enemy reads it) and its cause."""
    t = pairs.target
    dp = np.stack((pairs.dx_m, pairs.dy_m), axis=1)
    pos = target_pos_m[t] + noise(dp, np.maximum(pairs.dist_m, 1e-9), draws, readout)
    is_enemy = t >= readout.n_allies
    payload = np.full(t.shape[0], NO_PAYLOAD, dtype=np.int64)
    ident = is_enemy & (readout.kind[pairs.sensor] == EO) & (pairs.dist_m <= readout.r_eo_payload_m)
    payload[ident] = readout.target_payload[t[ident]]
    return Placed(
        pos_m=pos,
        payload=payload,
        truth_kind=np.where(is_enemy, TRUTH_ENEMY, TRUTH_ALLY),
        truth_index=np.where(is_enemy, t - readout.n_allies, t),
    )


def sense(
    rng: np.random.Generator,
    params: WorldParams,
    table: SensorTable,
    setup: SensorSetup,
    t_s: float,
    scene: SensorState,
) -> Detections:
    """Run every sensor against every target once: the tick's detections of ``scene``.

    The draws, in this order: one per pair within range and allowed, two per detection (its
    noise), then the clutter's.
    """
    heading = scene.sensor_heading_rad
    n_draws = count_pairs(scene, setup.coverage)
    pairs = detect_pairs(scene, Boresight(np.cos(heading), np.sin(heading)), setup.coverage, rng.random(n_draws))
    si = pairs.sensor
    pos, payload, truth_kind, truth_index = place(
        scene.target_pos_m, pairs, setup.readout, rng.random((si.shape[0], 2))
    )
    sensor_active, sensor_pos_m, sensor_heading_rad = scene.sensor_active, scene.sensor_pos_m, heading
    if params.clutter_per_scan > 0.0:
        counts = rng.poisson(params.clutter_per_scan, size=len(table)) * sensor_active
        cs = np.repeat(np.arange(len(table)), counts)
        if cs.size:
            r = table.range_m[cs] * np.sqrt(rng.random(cs.size))
            a = sensor_heading_rad[cs] + table.half_fov_rad[cs] * (2.0 * rng.random(cs.size) - 1.0)
            cpos = sensor_pos_m[cs] + np.stack((r * np.cos(a), r * np.sin(a)), axis=1)
            si = np.concatenate((si, cs))
            pos = np.concatenate((pos, cpos))
            payload = np.concatenate((payload, np.full(cs.size, NO_PAYLOAD, dtype=np.int64)))
            truth_kind = np.concatenate((truth_kind, np.full(cs.size, TRUTH_CLUTTER)))
            truth_index = np.concatenate((truth_index, np.full(cs.size, -1)))
            order = np.argsort(si, kind="stable")
            si, pos, payload = si[order], pos[order], payload[order]
            truth_kind, truth_index = truth_kind[order], truth_index[order]

    return Detections(
        t_s=t_s,
        sensors=table,
        sensor_pos_m=sensor_pos_m,
        sensor_heading_rad=sensor_heading_rad,
        sensor_active=sensor_active,
        det_sensor=si,
        det_pos_m=pos,
        det_payload=payload,
        truth_kind=truth_kind,
        truth_index=truth_index,
    )
