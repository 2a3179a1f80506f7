"""The estimator's parameters: one frozen dataclass, loaded from YAML with the rest of the configuration.

``TrackerConfig`` holds every knob of the tracker (motion model, gating, association, life
cycle, classification). The sensor noise comes from the world's parameters (paper Table I:
``d_de_m`` and ``d_ae_rad``) through ``SensorNoise``, so the tracker and the simulator agree on
``h(dp)`` by construction; a replay can load both from one YAML file (``estimator:`` and
``params:`` sections, see ``docs/estimator.md``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from sim_vehicles.config import from_mapping, load_yaml
from sim_vehicles.errors import ConfigError

POS = {"range": (0.0, None)}
PROB = {"range": (0.0, 1.0)}


@dataclass(frozen=True, kw_only=True)
class SensorNoise:
    """The measurement noise h(dp) of the paper (Section V-C), shared by every sensor kind."""

    d_de_m: float = field(default=10.0, metadata=POS)
    """d_DE: range error, uniform over +-d_DE/2 along the line of sight (variance d_DE^2/12)."""
    d_ae_rad: float = field(default=math.pi / 180.0, metadata=POS)
    """d_AE: angular error, uniform over +-d_AE/2 times the range across it (variance (r d_AE)^2/12)."""
    min_var_m2: float = field(default=0.01, metadata={"range": (1e-12, None)})
    """Floor on each axis' variance, so a target next to its sensor keeps an invertible covariance."""

    @staticmethod
    def from_params(params: Any) -> SensorNoise:
        """From any object with ``d_de_m`` and ``d_ae_rad`` (e.g. ``sim_vehicles.params.WorldParams``)."""
        if isinstance(params, SensorNoise):
            return params
        return SensorNoise(d_de_m=float(params.d_de_m), d_ae_rad=float(params.d_ae_rad))


@dataclass(frozen=True, kw_only=True)
class TrackerConfig:
    """Every parameter of ``estimator.tracker.Tracker`` (defaults tuned on the ``overloaded`` scenario)."""

    motion_model: Literal["cv", "imm", "cv-filterpy"] = "cv"
    """cv: constant velocity with white-noise acceleration; imm: two CV models (quiet, manoeuvre)
    mixed by an IMM; cv-filterpy: cv through a loop of filterpy objects (reference, slow)."""
    accel_std_m_s2: float = field(default=0.02, metadata=POS)
    """Process noise of the CV model: standard deviation of the white-noise acceleration."""
    imm_manoeuvre_accel_std_m_s2: float = field(default=3.0, metadata=POS)
    """IMM only: acceleration standard deviation of the manoeuvre model (the quiet one uses accel_std_m_s2)."""
    imm_switch_prob: float = field(default=0.05, metadata=PROB)
    """IMM only: probability per tick of switching model (symmetric Markov chain)."""

    init_speed_std_m_s: float = field(default=6.0, metadata=POS)
    """Standard deviation of each velocity component of a new track (it starts at rest)."""
    gate_chi2: float = field(default=16.0, metadata={"range": (0.1, 1e6)})
    """Mahalanobis gate d^2 <= gate_chi2 (2 degrees of freedom; 16 keeps 99.97 % of a Gaussian)."""
    ally_gate_chi2: float = field(default=16.0, metadata={"range": (0.1, 1e6)})
    """Gate around each ally's reported position (the noise is bounded: a true ally detection has d^2 <= 6)."""
    fusion: Literal["batch", "sequential"] = "batch"
    """How the scans of one tick are fused: batch (one information-form update, equal to the
    sequential updates for the same associations; fast) or sequential (scan by scan, each scan
    associated against the tracks updated by the previous ones; slow, the reference)."""

    confirm_m: int = field(default=2, metadata={"range": (1, 8)})
    """M of the M-of-N confirmation rule."""
    confirm_n: int = field(default=3, metadata={"range": (1, 8)})
    """N of the M-of-N confirmation rule (a tentative track not confirmed after N ticks is deleted)."""
    max_coast_s: float = field(default=35.0, metadata=POS)
    """A confirmed track is deleted after this long without a detection (about one turn of the ground radar)."""
    confirmed_max_pos_std_m: float = field(default=15.0, metadata={"range": (1e-3, None)})
    """A confirmed track whose position standard deviation (largest axis) has grown past this
    while coasting is reported unconfirmed until a detection tightens it again (it keeps its id)."""
    confirmed_coast_onboard_s: float = field(default=1.0, metadata=POS)
    """A confirmed track whose last detections came from onboard sensors (drone radar, EO, RF:
    continuous coverage) and that has had none for longer than this is reported unconfirmed
    (a neutralized drone vanishes from the policy's view at once); it keeps its id and comes
    back on the next detection. Tracks last seen by the ground radar alone coast normally (its
    beam comes back once a turn)."""
    max_pos_std_m: float = field(default=100.0, metadata={"range": (1e-3, None)})
    """A track is deleted when the largest standard deviation of its position exceeds this."""
    rescue_speed_m_s: float = field(default=20.0, metadata=POS)
    """Manoeuvre rescue: a confirmed track that no detection gated is tried once more against the
    leftover detections with its covariance widened by this velocity change over one tick
    (a decoy reversing at 10 m/s jumps 20 m); 0 turns it off."""
    weak_update_ratio: float = field(default=3.0, metadata=POS)
    """A confirmed track whose detections of the tick are all this much coarser than itself
    (largest variance) is treated as possibly manoeuvring: it joins the rescue, and takes a
    precise leftover detection in its widened gate if there is one; 0 turns it off."""
    rf_range_m: float = field(default=2000.0, metadata=POS)
    """RF sensor range (r_RF; taken from the sensor parameters when they have ``r_rf_m``)."""
    rf_max_misses: int = field(default=3, metadata={"range": (0, 1000)})
    """A GCS-controlled track is deleted after this many ticks in a row in which an RF sensor was
    within ``rf_range_m`` and none heard it (RF is omnidirectional: the drone is gone); 0: off."""
    gr_range_m: float = field(default=3000.0, metadata=POS)
    """Ground radar range (r_GR; taken from the sensor parameters when they have ``r_gr_m``)."""
    gr_max_misses: int = field(default=3, metadata={"range": (0, 1000)})
    """A track is deleted after this many ticks in a row inside a ground radar's beam without a
    detection. The beam's extent is inferred from the bearings of that radar's detections of
    the tick (their angular hull, within range), since the scan does not say where it points;
    0 turns it off."""
    merge_chi2: float = field(default=4.0, metadata=POS)
    """Two tracks closer than this in position and in velocity (each d^2 with both covariances
    plus the floors below) are one target: the one with fewer hits (then the younger) is deleted."""
    merge_pos_std_m: float = field(default=3.0, metadata=POS)
    """Position floor of the merge test: two tracks a sensor cannot tell apart (the range error
    is about 3 m) can split one target's detections between them and both stay tight."""
    merge_vel_std_m_s: float = field(default=1.0, metadata=POS)
    """Velocity floor of the merge test."""

    payload_correct_prob: float = field(default=0.9, metadata={"range": (0.25, 1.0)})
    """Bayesian payload update: probability that an EO report names the true class (the rest spread evenly)."""
    payload_confident_prob: float = field(default=0.8, metadata=PROB)
    """A track's payload is the most probable class once its probability reaches this, -1 before."""

    def validate(self, where: str = "") -> None:
        p = f"{where}." if where else ""
        if self.confirm_m > self.confirm_n:
            raise ConfigError(f"{p}confirm_m: {self.confirm_m} is above confirm_n {self.confirm_n}")


def load_tracker_config(path: str | Path | None) -> tuple[TrackerConfig, Mapping[str, Any]]:
    """Read ``estimator:`` (TrackerConfig) and ``params:`` (world parameters) from one YAML file.

    Returns the tracker config and the raw ``params`` mapping (possibly empty). Without a path,
    the defaults.
    """
    if path is None:
        return TrackerConfig(), {}
    data = load_yaml(path)
    if not isinstance(data, Mapping):
        raise ConfigError(f"{path}: expected a mapping at the top level")
    unknown = [k for k in data if k not in ("estimator", "params")]
    if unknown:
        raise ConfigError(f"{path}: {unknown[0]}: unknown key (known: estimator, params)")
    try:
        cfg = from_mapping(TrackerConfig, data.get("estimator") or {}, "estimator")
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    params = data.get("params") or {}
    if not isinstance(params, Mapping):
        raise ConfigError(f"{path}: params: expected a mapping")
    return cfg, params
