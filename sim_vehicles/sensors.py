"""Sensor models of the paper (Section V-C), over every sensor-target pair (one compiled pass).

Every sensor is a row of a ``SensorTable`` (ground radars first, then for each ally its radar,
its EO camera and its RF sensor). A sensor detects a target when the target is within its range
and field of view, passes the kind's filter (RF: GCS-controlled enemies only; a drone's sensors
never report the drone itself) and a Bernoulli draw with the sensor's detection probability.
The detected position is ``o = p_TA + h(dp)`` with the paper's noise ``h``:

    dp_D = dp / |dp| * d_DE * U(-0.5, 0.5)        (along the line of sight)
    dp_A = dp_perp   * d_AE * U(-0.5, 0.5)        (across it; dp_perp = (dp_y, -dp_x))

so the range error has variance d_DE^2 / 12 and the cross-range error (|dp| d_AE)^2 / 12.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterator

import numpy as np

from sim_vehicles.geometry import TWO_PI, wrap_angle  # noqa: F401  (re-exported)
from sim_vehicles.params import WorldParams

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
    def build(params: WorldParams, n_allies: int) -> "SensorTable":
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


def noise(dp: np.ndarray, dist: np.ndarray, u: np.ndarray, params: WorldParams) -> np.ndarray:
    """The paper's h(dp) for rows of relative positions ``dp`` with uniform draws ``u`` in [0,1)^2.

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


_KERNELS = None


def kernels():
    """``sim_vehicles.kernels``, the world's compiled loops (numba: imported on first use)."""
    global _KERNELS
    if _KERNELS is None:
        # deferred: numba and the compiled kernels load on first use
        from sim_vehicles import kernels as k

        _KERNELS = k
    return _KERNELS


def sense(
    rng: np.random.Generator,
    params: WorldParams,
    table: SensorTable,
    t_s: float,
    sensor_pos_m: np.ndarray,
    sensor_heading_rad: np.ndarray,
    sensor_active: np.ndarray,
    target_pos_m: np.ndarray,
    target_visible: np.ndarray,
    pair_allowed: np.ndarray,
    target_payload: np.ndarray,
    n_allies: int,
) -> Detections:
    """Run every sensor against every target once.

    Targets are the allies (rows ``0..n_allies-1``) followed by the enemies; ``pair_allowed`` is
    ``allowed_pairs(...)`` of the trial.
    """
    k = kernels()
    # the pairs in range and allowed, and the field of view: the angle between dp and the
    # boresight is at most half the field of view, i.e. cos(angle) >= cos(half_fov)
    # (omnidirectional sensors have cos(half_fov) = -1); then the detection draws, the noise
    # h(dp) and the payloads: compiled passes over the pairs, the random draws from numpy
    n_draws = k.count_pairs(sensor_pos_m, table.range2_m2, sensor_active, target_pos_m, target_visible, pair_allowed)
    si, ti, dpx, dpy, dist = k.detect_pairs(
        sensor_pos_m, np.cos(sensor_heading_rad), np.sin(sensor_heading_rad), table.cos_half_fov, table.range2_m2,
        sensor_active, target_pos_m, target_visible, pair_allowed, rng.random(n_draws), table.prob)
    u = rng.random((si.shape[0], 2))
    pos, payload, truth_kind, truth_index = k.place(
        si, ti, dpx, dpy, dist, u, target_pos_m, params.d_de_m, params.d_ae_rad, table.kind, EO,
        params.r_eo_payload_m, n_allies, target_payload, NO_PAYLOAD, TRUTH_ALLY, TRUTH_ENEMY)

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
