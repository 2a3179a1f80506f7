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
from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from policies.tracks import TrackRows
from sim_vehicles.compiled import kernel
from sim_vehicles.geometry import columns, wrap_angle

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
    out, scales = observe_rows(rel, vel, with_vel)
    out[:, 2:5] = np.tanh(scales).T  # numpy's tanh of the three scales at once, in either form
    return out


@kernel("policies.kernels:observe_rows")
def observe_rows(rel_m: np.ndarray, vel_m_s: np.ndarray, with_vel: bool) -> tuple[np.ndarray, np.ndarray]:
    """``observe`` up to its ``tanh``: the rows (M, 5 or 7) float32 with the direction
    ``(dx, dy) / max(d, 1e-6)``, zeros where the ``tanh`` columns go, and the target's velocity
    / 10 m/s when ``with_vel``; and the float64 arguments ``d / 10, d / 100, d / 1000`` (3, M) of
    those columns, d = sqrt(dx^2 + dy^2)."""
    x, y = rel_m[:, 0], rel_m[:, 1]
    d = np.sqrt(x * x + y * y)
    s = np.maximum(d, 1e-6)
    out = np.zeros((rel_m.shape[0], 7 if with_vel else 5), dtype=np.float32)
    out[:, 0] = x / s
    out[:, 1] = y / s
    if with_vel:
        out[:, 5] = vel_m_s[:, 0] / 10.0
        out[:, 6] = vel_m_s[:, 1] / 10.0
    scales = np.empty((3, rel_m.shape[0]))
    scales[0], scales[1], scales[2] = d / 10.0, d / 100.0, d / 1000.0
    return out, scales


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


def actor_head(z: torch.Tensor) -> torch.Tensor:
    """The actor's action rows ``g = [sigmoid(z_0), z_12 / max(|z_12|, 1e-6)]`` from its output rows z."""
    sr = torch.sigmoid(z[:, :1])
    direction = z[:, 1:] / torch.clamp(torch.linalg.vector_norm(z[:, 1:], dim=1, keepdim=True), min=1e-6)
    return torch.cat((sr, direction), dim=1)


class Actor(nn.Module):
    """g(x): observation -> action [u^SR, cos u^MA, sin u^MA]."""

    def __init__(self, n_obs: int, hidden: tuple[int, ...] = (64, 64)) -> None:
        super().__init__()
        self.net = mlp(n_obs, ACT_DIM, hidden)

    def forward_raw(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(action, pre-activation output); the latter is what lambda_g regularises."""
        z = mlp_forward(self.net, x)
        return actor_head(z), z

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.forward_raw(x)[0]


class Critic(nn.Module):
    """Q(x, u)."""

    def __init__(self, n_obs: int, hidden: tuple[int, ...] = (64, 64)) -> None:
        super().__init__()
        self.net = mlp(n_obs + ACT_DIM, 1, hidden)

    def forward(self, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return mlp_forward(self.net, torch.cat((x, a), dim=1)).squeeze(1)


@kernel("policies.kernels:actor_command")
def actor_command(obs: np.ndarray, flat: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """The actor's commands (M, 2) for observation rows ``obs`` (M, sizes[0]) float32: its MLP of
    widths ``sizes`` (input, hidden..., 3) over the flat parameters ``flat`` (each layer's weight
    (out, in), then its bias, in ``parameters()`` order, float32), ``z = W_L relu(... relu(W_1 x
    + b_1) ...) + b_L``, its head ``actor_head(z)``, then ``to_command``: torch's forward pass of
    ``Actor`` on those parameters. (The compiled pass sums with fused multiply-adds: torch's
    commands to within about 2e-7, not its bits.)"""
    with torch.no_grad():
        z, w = torch.from_numpy(obs), torch.from_numpy(flat)
        at, n_layers = 0, len(sizes) - 1
        for layer in range(n_layers):
            n_in, n_out = int(sizes[layer]), int(sizes[layer + 1])
            weight, bias = w[at : at + n_out * n_in].view(n_out, n_in), w[at + n_out * n_in : at + n_out * (n_in + 1)]
            at += n_out * (n_in + 1)
            z = F.linear(z, weight, bias)
            if layer < n_layers - 1:
                z = F.relu(z)
        return to_command(actor_head(z).numpy())


@dataclass(frozen=True, kw_only=True)
class RuleParams:
    """Knobs of the rule-based part of the drone layer."""

    fire_range_m: float = 10.0  # r_N: fire when the track is this close ...
    fire_sigmas: float = 2.0  # ... plus this many RMS position errors of the track (non-EMP effectors)
    fire_margin_max_m: float = 10.0  # cap of that uncertainty margin
    escalate_ticks: int = 3  # ticks in range without effect before every non-EMP effector fires
    emp_ticks: int = 8  # ticks in range without effect before the EMP (last resort)
    station_radius_m: float = 300.0  # a drone without a target returns within this of its station


class DroneRows(NamedTuple):
    """The drones of a tick as the drone layer's passes read them (N rows, each array contiguous)."""

    pos_m: np.ndarray  # (N, 2)
    heading_rad: np.ndarray  # (N,)
    eo_rad: np.ndarray  # (N,) EO camera angle relative to the heading
    ok: np.ndarray  # (N,) bool: functional and commandable (may be given a target)
    functional: np.ndarray  # (N,) bool


class RuleKnobs(NamedTuple):
    """``RuleParams`` and the drones' turn rates, as the rules' passes read them (``DroneRules.knobs``)."""

    fire_range_m: float  # r_N
    fire_sigmas: float
    fire_margin_max_m: float
    escalate_ticks: int
    emp_ticks: int
    turn_per_tick_rad: float  # v_AS dt: the heading's largest turn in one tick
    eo_turn_per_tick_rad: float  # v_EO dt
    eo_max_rad: float


class StationKnobs(NamedTuple):
    """Where a drone without a target goes back to, and how fast (``station_rows``)."""

    station_m: np.ndarray  # (2,) the team's station
    radius_m: float
    v_max_m_s: float
    dt_s: float


class Engagement(NamedTuple):
    """Per drone: ticks in range of its track so far, and that track's id (-1: none). Updated in place."""

    ticks: np.ndarray  # (N,) int64
    track_id: np.ndarray  # (N,) int64


class Fire(NamedTuple):
    """What ``rules_fire`` decides, per drone."""

    rel_m: np.ndarray  # (N, 2) target track - drone (zero without a target)
    has: np.ndarray  # (N,) bool: ok, with a target row
    emp: np.ndarray  # (N,) bool
    link: np.ndarray  # (N,) bool: jamming and hacking
    spoof: np.ndarray  # (N,) bool


class Pointing(NamedTuple):
    """Heading and EO rates in [-1, 1] of their maxima (``rules_point``)."""

    heading_rate: np.ndarray  # (N,)
    eo_rate: np.ndarray  # (N,)


class DroneRules:
    """Effectors and pointing by rule (``rules_fire``, ``rules_point``); keeps the per-drone
    engagement counters across ticks."""

    def __init__(
        self, prm: RuleParams, v_as_max_rad_s: float, v_eo_max_rad_s: float, eo_max_rad: float, dt_s: float
    ) -> None:
        self.prm = prm
        self.knobs = RuleKnobs(
            fire_range_m=float(prm.fire_range_m),
            fire_sigmas=float(prm.fire_sigmas),
            fire_margin_max_m=float(prm.fire_margin_max_m),
            escalate_ticks=int(prm.escalate_ticks),
            emp_ticks=int(prm.emp_ticks),
            turn_per_tick_rad=float(v_as_max_rad_s * dt_s),
            eo_turn_per_tick_rad=float(v_eo_max_rad_s * dt_s),
            eo_max_rad=float(eo_max_rad),
        )
        self.reset()

    def reset(self) -> None:
        self.engagement = Engagement(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))

    def counters(self, n: int) -> Engagement:
        """The engagement counters of ``n`` drones (new ones at zero when the number of drones
        changed), which ``rules_fire`` updates in place."""
        if self.engagement.ticks.shape[0] != n:
            self.engagement = Engagement(np.zeros(n, dtype=np.int64), np.full(n, -1, dtype=np.int64))
        return self.engagement


@kernel("policies.kernels:rules_fire")
def rules_fire(
    drones: DroneRows,
    target_row: np.ndarray,
    emp_allowed: np.ndarray,
    tracks: TrackRows,
    engagement: Engagement,
    rules: RuleKnobs,
) -> Fire:
    """The effectors of drones with a target row (``has``: ok and ``target_row >= 0``; a row may
    be claimed without tracks, at distance 0), with d the distance to the target track and
    sigma its RMS position error:

        in range  d <= r_N + min(fire_sigmas sigma, fire_margin_max)   (effectors that cost nothing when they miss)
        sure      d <= r_N
        engaged   +1 per tick in range of the same track, 1 on another, 0 out of range (``engagement``, in place)
        jam, hack in range and (the track is seen by an RF sensor, or engaged > escalate_ticks)
        spoof     in range and (it is not, or engaged > escalate_ticks)
        EMP       sure and engaged > emp_ticks and ``emp_allowed``   (the last resort: it may destroy the drone)
    """
    n = target_row.shape[0]
    has = (target_row >= 0) & drones.ok
    rel, margin = np.zeros((n, 2)), np.zeros(n)
    track_id, rf = np.full(n, -1, dtype=np.int64), np.zeros(n, dtype=bool)
    if tracks.ids.shape[0]:
        r = target_row[has]
        rel[has] = tracks.pos_m[r] - drones.pos_m[has]
        margin[has] = np.minimum(rules.fire_sigmas * tracks.pos_std_m[r], rules.fire_margin_max_m)
        track_id[has] = tracks.ids[r]
        rf[has] = tracks.gcs_controlled[r]
    d = np.sqrt(rel[:, 0] * rel[:, 0] + rel[:, 1] * rel[:, 1])
    in_range = has & (d <= rules.fire_range_m + margin)
    sure = has & (d <= rules.fire_range_m)
    engagement.ticks[:] = np.where(in_range, np.where(track_id == engagement.track_id, engagement.ticks + 1, 1), 0)
    engagement.track_id[:] = np.where(in_range, track_id, -1)
    escalated = engagement.ticks > rules.escalate_ticks
    link = in_range & (rf | escalated)
    spoof = in_range & (~rf | escalated)
    emp = sure & (engagement.ticks > rules.emp_ticks) & emp_allowed
    return Fire(rel_m=rel, has=has, emp=emp, link=link, spoof=spoof)


@kernel("policies.kernels:rules_point")
def rules_point(bearing_rad: np.ndarray, drones: DroneRows, has: np.ndarray, rules: RuleKnobs) -> Pointing:
    """Heading and EO camera at the target, from the bearings to it (``np.arctan2`` of
    ``Fire.rel_m``); a drone without a target scans (turns at full rate), its EO straight ahead:

        heading_rate = clip(wrap(bearing - heading) / (v_AS dt), -1, 1)       (1 without a target)
        eo_rate      = clip((clip(wrap(bearing - heading'), -eo_max, eo_max) - eo) / (v_EO dt), -1, 1)

    with heading' the heading after this tick's turn (the EO's want 0 without a target)."""
    turn = wrap_angle(bearing_rad - drones.heading_rad) / max(rules.turn_per_tick_rad, 1e-9)
    heading_rate = np.where(has, np.clip(turn, -1.0, 1.0), 1.0)
    new_heading = drones.heading_rad + rules.turn_per_tick_rad * heading_rate
    want = np.where(has, np.clip(wrap_angle(bearing_rad - new_heading), -rules.eo_max_rad, rules.eo_max_rad), 0.0)
    eo_rate = np.clip((want - drones.eo_rad) / max(rules.eo_turn_per_tick_rad, 1e-9), -1.0, 1.0)
    return Pointing(heading_rate=heading_rate, eo_rate=eo_rate)


@kernel("policies.kernels:station_rows")
def station_rows(ally_pos_m: np.ndarray, station: StationKnobs) -> tuple[np.ndarray, np.ndarray]:
    """``station_motion`` before its angle: the vectors to the station (N, 2) and the speed ratios
    (N,): ``clip((d - radius / 2) / (v_max dt), 0, 1)`` beyond ``radius``, 0 within it."""
    to = station.station_m[None, :] - ally_pos_m
    d = np.sqrt(to[:, 0] * to[:, 0] + to[:, 1] * to[:, 1])
    back = np.clip((d - station.radius_m * 0.5) / (station.v_max_m_s * station.dt_s), 0.0, 1.0)
    ratio = np.where(d > station.radius_m, back, 0.0)
    return to, ratio


def station_motion(ally_pos_m: np.ndarray, station: StationKnobs) -> np.ndarray:
    """(speed ratio, angle) that brings a drone without a target back within the radius of its station."""
    to, speed = station_rows(np.ascontiguousarray(ally_pos_m, dtype=float).reshape(-1, 2), station)
    return columns(speed, np.arctan2(to[:, 1], to[:, 0]))
