"""Drone layer (paper Section VI): one small actor/critic pair shared by every drone, and the rules.

Learned: the motion (speed ratio u^SR in [0, 1], moving angle u^MA in [-pi, pi]) from the
relative position of the drone to its assigned track. One network, applied row-wise, serves any
number of drones (the state and action spaces do not depend on how many there are).

By rule (not learned): the effectors fire when the track is within ``r_N`` (plus a margin of
two RMS position errors of the track for the effectors that cost nothing when they miss; what
works on that target: jamming and hacking on a GCS-controlled track, i.e. one an RF sensor sees, spoofing
otherwise; after a few ticks without effect every non-EMP effector; the EMP last, because it may
destroy the drone); heading and EO camera are pointed at the target; radars stay on; a drone
without a target scans (turns its heading) and returns to its station.

Encodings (documented in docs/learning.md):

- observation x = [dx/d, dy/d, tanh(d/10 m), tanh(d/100 m), tanh(d/1000 m)] with (dx, dy) the
  track's position minus the drone's and d its norm; optionally the track's velocity / 10 m/s.
  The same relative position at three scales, so that both the approach (kilometres) and the
  final metres before r_N are resolved.
- action a = [u^SR, cos u^MA, sin u^MA]: the angle as a unit vector, so that the network has no
  discontinuity at +-pi. ``to_command`` and ``from_command`` convert.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from policies import kernels
from policies.tracks import TrackArrays
from sim_vehicles.geometry import columns

ACT_DIM = 3

try:  # the ufunc behind np.clip: its values (a zero's sign and NaN kept), without its Python-level overhead
    from numpy._core.umath import clip as fast_clip
except ImportError:  # pragma: no cover - numpy < 2
    fast_clip = np.clip


def obs_dim(obs_velocity: bool) -> int:
    return 7 if obs_velocity else 5


def observe(rel_m: np.ndarray, target_vel_m_s: np.ndarray | None = None) -> np.ndarray:
    """Observation rows from relative positions ``rel_m`` (M, 2) = target - drone."""
    rel = np.ascontiguousarray(rel_m, dtype=float).reshape(-1, 2)
    with_vel = target_vel_m_s is not None
    vel = np.ascontiguousarray(target_vel_m_s, dtype=float).reshape(-1, 2) if with_vel else rel
    if vel.shape[0] != rel.shape[0]:
        raise ValueError(f"observe: {rel.shape[0]} relative positions and {vel.shape[0]} velocities")
    # compiled up to the tanh (policies.kernels.observe_rows; the array code is the reference of
    # tests/policies/test_kernels.py), numpy's tanh for the three scales at once
    out, scales = kernels.observe_rows(rel, vel, with_vel)
    out[:, 2:5] = np.tanh(scales).T
    return out


def to_command(a: np.ndarray) -> np.ndarray:
    """Network action rows (M, 3) -> (speed ratio, moving angle) rows (M, 2)."""
    a = np.asarray(a, dtype=float).reshape(-1, ACT_DIM)
    return np.stack((np.clip(a[:, 0], 0.0, 1.0), np.arctan2(a[:, 2], a[:, 1])), axis=1)


def from_command(cmd: np.ndarray) -> np.ndarray:
    """(speed ratio, moving angle) rows (M, 2) -> network action rows (M, 3)."""
    cmd = np.asarray(cmd, dtype=float).reshape(-1, 2)
    out = np.empty((cmd.shape[0], ACT_DIM), dtype=np.float32)
    out[:, 0] = fast_clip(cmd[:, 0], 0.0, 1.0)
    out[:, 1] = np.cos(cmd[:, 1])
    out[:, 2] = np.sin(cmd[:, 1])
    return out


def mlp(n_in: int, n_out: int, hidden: tuple[int, ...]) -> nn.Sequential:
    layers: list[nn.Module] = []
    last = n_in
    for h in hidden:
        layers += [nn.Linear(last, h), nn.ReLU()]
        last = h
    layers.append(nn.Linear(last, n_out))
    return nn.Sequential(*layers)


def mlp_forward(net: nn.Sequential, x: torch.Tensor) -> torch.Tensor:
    """``net(x)`` for an ``mlp``: the same operations (``F.linear``, ``F.relu``) on the same
    parameters, without the six module calls, whose overhead is most of the time of a forward
    pass of a few rows through layers this small."""
    mods = list(net._modules.values())  # Linear, ReLU, ..., Linear
    z = x
    for k in range(0, len(mods) - 1, 2):
        z = F.relu(F.linear(z, mods[k].weight, mods[k].bias))
    last = mods[-1]
    return F.linear(z, last.weight, last.bias)


def flatten(params: list[torch.Tensor]) -> torch.Tensor:
    """The 1-D tensor over which ``params`` lie one after the other, in their order: the existing
    one when they already do (the learner's networks, ``Learner``), else a new one of which they
    are made views (their values kept)."""
    st = params[0].untyped_storage()
    at = params[0].storage_offset()
    laid_out = True
    for p in params:
        if p.untyped_storage().data_ptr() != st.data_ptr() or p.storage_offset() != at or not p.is_contiguous():
            laid_out = False
            break
        at += p.numel()
    n = sum(p.numel() for p in params)
    if laid_out:
        return torch.empty(0, dtype=params[0].dtype, device=params[0].device).set_(st, params[0].storage_offset(), (n,))
    with torch.no_grad():
        flat = torch.cat([p.detach().reshape(-1) for p in params])
        at = 0
        for p in params:
            p.data = flat[at : at + p.numel()].view_as(p)
            at += p.numel()
    return flat


def layer_sizes(net: nn.Sequential) -> np.ndarray:
    """An ``mlp``'s widths: input, hidden..., output."""
    lin = [m for m in net if isinstance(m, nn.Linear)]
    return np.array([lin[0].in_features, *(m.out_features for m in lin)], dtype=np.int64)


class Actor(nn.Module):
    """g(x): observation -> action [u^SR, cos u^MA, sin u^MA]."""

    def __init__(self, n_obs: int, hidden: tuple[int, ...] = (64, 64)) -> None:
        super().__init__()
        self.net = mlp(n_obs, ACT_DIM, hidden)

    def forward_raw(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(action, pre-activation output); the latter is what lambda_g regularises."""
        z = mlp_forward(self.net, x)
        sr = torch.sigmoid(z[:, :1])
        direction = z[:, 1:] / torch.clamp(torch.linalg.vector_norm(z[:, 1:], dim=1, keepdim=True), min=1e-6)
        return torch.cat((sr, direction), dim=1), z

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.forward_raw(x)[0]


class Critic(nn.Module):
    """Q(x, u)."""

    def __init__(self, n_obs: int, hidden: tuple[int, ...] = (64, 64)) -> None:
        super().__init__()
        self.net = mlp(n_obs + ACT_DIM, 1, hidden)

    def forward(self, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return mlp_forward(self.net, torch.cat((x, a), dim=1)).squeeze(1)


@dataclass(frozen=True, kw_only=True)
class RuleParams:
    """Knobs of the rule-based part of the drone layer."""

    fire_range_m: float = 10.0  # r_N: fire when the track is this close ...
    fire_sigmas: float = 2.0  # ... plus this many RMS position errors of the track (non-EMP effectors)
    fire_margin_max_m: float = 10.0  # cap of that uncertainty margin
    escalate_ticks: int = 3  # ticks in range without effect before every non-EMP effector fires
    emp_ticks: int = 8  # ticks in range without effect before the EMP (last resort)
    station_radius_m: float = 300.0  # a drone without a target returns within this of its station


@dataclass
class Effectors:
    """Effector and pointing commands for N drones (arrays)."""

    emp: np.ndarray
    jam: np.ndarray
    spoof: np.ndarray
    hack: np.ndarray
    heading_rate: np.ndarray
    eo_rate: np.ndarray


class DroneRules:
    """Effectors and pointing by rule; keeps per-drone engagement counters across ticks."""

    def __init__(self, prm: RuleParams, v_as_max_rad_s: float, v_eo_max_rad_s: float, eo_max_rad: float, dt_s: float) -> None:
        self.prm = prm
        self.v_as = v_as_max_rad_s
        self.v_eo = v_eo_max_rad_s
        self.eo_max = eo_max_rad
        self.dt = dt_s
        self.engaged = np.zeros(0, dtype=np.int64)
        self.engaged_id = np.zeros(0, dtype=np.int64)

    def reset(self) -> None:
        self.engaged = np.zeros(0, dtype=np.int64)
        self.engaged_id = np.zeros(0, dtype=np.int64)

    def counters(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """The engagement counters of ``n`` drones (ticks in range, the track engaged; new ones
        at zero when the number of drones changed), which ``kernels.rules_fire`` updates in place."""
        if self.engaged.shape[0] != n:
            self.engaged = np.zeros(n, dtype=np.int64)
            self.engaged_id = np.full(n, -1, dtype=np.int64)
        return self.engaged, self.engaged_id

    def apply(
        self,
        heading_rad: np.ndarray,
        eo_rad: np.ndarray,
        ally_pos_m: np.ndarray,
        ally_ok: np.ndarray,
        emp_allowed: np.ndarray,
        target_row: np.ndarray,
        tracks: TrackArrays,
    ) -> Effectors:
        n = heading_rad.shape[0]
        self.counters(n)
        # compiled (policies.kernels.rules_fire, rules_point): the same arithmetic as the array
        # code they replaced (tests/policies/test_kernels.py), numpy's arctan2 between them
        k = len(tracks)
        rel, has, emp, link, spoof = kernels.rules_fire(
            np.ascontiguousarray(ally_pos_m, dtype=float), np.ascontiguousarray(ally_ok, dtype=bool),
            np.ascontiguousarray(emp_allowed, dtype=bool), np.ascontiguousarray(target_row, dtype=np.int64),
            np.ascontiguousarray(tracks.pos_m, dtype=float).reshape(k, 2), np.ascontiguousarray(tracks.std(), dtype=float),
            np.ascontiguousarray(tracks.ids, dtype=np.int64), np.ascontiguousarray(tracks.gcs_controlled, dtype=bool),
            self.engaged, self.engaged_id, float(self.prm.fire_range_m), float(self.prm.fire_sigmas),
            float(self.prm.fire_margin_max_m), int(self.prm.escalate_ticks), int(self.prm.emp_ticks))
        # pointing: heading and EO at the target; without a target, scan (turn at full rate)
        bearing = np.arctan2(rel[:, 1], rel[:, 0])
        heading_rate, eo_rate = kernels.rules_point(
            bearing, np.ascontiguousarray(heading_rad, dtype=float), np.ascontiguousarray(eo_rad, dtype=float), has,
            self.v_as * self.dt, self.v_eo * self.dt, float(self.eo_max))
        return Effectors(emp=emp, jam=link, spoof=spoof, hack=link.copy(), heading_rate=heading_rate, eo_rate=eo_rate)


def station_motion(ally_pos_m: np.ndarray, station_m, radius_m: float, v_max_m_s: float, dt_s: float) -> np.ndarray:
    """(speed ratio, angle) that brings a drone without a target back within ``radius_m`` of its station."""
    # compiled up to the angle (policies.kernels.station_rows), numpy's arctan2 for it
    to, speed = kernels.station_rows(np.ascontiguousarray(ally_pos_m, dtype=float).reshape(-1, 2),
                                     np.ascontiguousarray(station_m, dtype=float).reshape(2), float(radius_m),
                                     float(v_max_m_s), float(dt_s))
    return columns(speed, np.arctan2(to[:, 1], to[:, 0]))
