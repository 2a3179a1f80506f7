"""The world's state and one tick's inputs as the world's kernels take them: NamedTuples of arrays.

``World`` keeps its truth state in dataclasses (``AllyState``, ``EnemyState``) whose fields it
rebinds every tick; a kernel takes a view of them: ``Allies``, ``Enemies`` and ``GroundRadars``
(the same field names), the allies' actions u_t as ``Actions`` (``AllyActions``' names), what
numpy computed and drew for the tick as ``TickInputs``, and ``WorldParams``' values as
``ModelParams``. A readable reference (``motion``, ``reward``, ``onepass``, ``sensors``,
``attacker``) and its compiled kernel (``sim_vehicles/kernels/``) take the same ones.

The compiled side gets them as plain tuples and takes the names back (``Allies(*allies)``): numba
types a NamedTuple argument by its class and field names at every call (~0.1 us a field), a plain
tuple by its values only. So the order of the fields is part of the compiled code, and numba's
cache keys on ``sim_vehicles/kernels/`` alone: the kernels check at import that the fields are
the ones they were compiled for (``kernels.LAYOUT``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sim_vehicles.params import WorldParams


class Allies(NamedTuple):
    """The allies' truth state x_t (``AllyState``'s arrays), one row per ally."""

    pos_m: np.ndarray  # (N, 2) p^i
    heading_rad: np.ndarray  # (N,) phi^i
    eo_rad: np.ndarray  # (N,) phi^{i,EO}, relative to the heading
    functional: np.ndarray  # (N,) bool f^i
    gcs_pos_m: np.ndarray  # (N, 2) p^{i,GC}
    radar_on: np.ndarray  # (N,) bool radar-enabled^i
    emp_used: np.ndarray  # (N,) bool emp-used^i


class Enemies(NamedTuple):
    """The enemies' truth state (``EnemyState``'s arrays), one row per enemy."""

    pos_m: np.ndarray  # (E, 2) p^ED
    payload: np.ndarray  # (E,) int l^ED
    gcs_controlled: np.ndarray  # (E,) bool g^ED
    gcs_pos_m: np.ndarray  # (E, 2) p^EGCS, (0, 0) for a pre-programmed enemy (NaN in EnemyState)
    functional: np.ndarray  # (E,) bool f^ED
    speed_m_s: np.ndarray  # (E,) its top speed
    launch_tick: np.ndarray  # (E,) int, first tick it flies
    role: np.ndarray  # (E,) int ROLE_THREAT | ROLE_DECOY
    spoof_immune: np.ndarray  # (E,) bool


class GroundRadars(NamedTuple):
    """The ground radars: where they stand and where they look."""

    pos_m: np.ndarray  # (G, 2) p_GR
    heading_rad: np.ndarray  # (G,) phi_GR


class Actions(NamedTuple):
    """The actions u_t of the allies and of the ground radars (``AllyActions``' arrays)."""

    speed_ratio: np.ndarray  # (N,) u^SR
    move_angle_rad: np.ndarray  # (N,) u^MA
    heading_rate: np.ndarray  # (N,) u^heading
    eo_rate: np.ndarray  # (N,) u^EO
    radar_on: np.ndarray  # (N,) u^ER
    emp: np.ndarray  # (N,) u^EMP
    jam: np.ndarray  # (N,) u^EJ
    spoof: np.ndarray  # (N,) u^GPSS
    hack: np.ndarray  # (N,) u^EH
    gr_rate: np.ndarray  # (G,) u^GR


class TickInputs(NamedTuple):
    """What the tick's kernels take as given: numpy's transcendental values of x_t and u_t (numpy's
    SIMD ``tanh``, ``cos`` and ``sin`` need not equal libm's, so they are computed outside the
    compiled loops), the EMP's draw and the enemies' command."""

    tanh_track: np.ndarray  # (N, E) tanh(||p^i - p^ED_j||_1 / s)
    tanh_control: np.ndarray  # (N,) tanh(|u^MA| + |u^SR|)
    cos_move: np.ndarray  # (N,) cos u^MA
    sin_move: np.ndarray  # (N,) sin u^MA
    destroyed: np.ndarray  # (K,) int64: the allies their own EMP destroys this tick
    enemy_vel_m_s: np.ndarray  # (E, 2) the enemies' commanded velocity (held in place to what each can do)
    enemy_limited: bool  # the command came over the red link: NaN read as 0, speed held to the enemy's own
    tick: int  # t


class ModelParams(NamedTuple):
    """The ``WorldParams`` values the tick's kernels read (same names; floats, ``p_ra_m`` an array)."""

    dt_s: float
    v_sr_max_m_s: float  # v^max_SR
    v_as_max_rad_s: float  # v^max_AS
    v_eo_max_rad_s: float  # v^max_ASEO
    eo_max_rad: float  # phi^max_EO
    v_gr_max_rad_s: float  # v^max_GR
    r_gc_m: float  # r_GC
    r_n_m: float  # r_N
    r_egcs_m: float  # r_EGCS
    tanh_scale_m: float  # s of tanh(d / s)
    p_ra_m: np.ndarray  # (2,) p_RA
    r_ra_m: float  # r_RA

    @classmethod
    def of(cls, p: WorldParams) -> ModelParams:
        return cls(
            dt_s=float(p.dt_s),
            v_sr_max_m_s=float(p.v_sr_max_m_s),
            v_as_max_rad_s=float(p.v_as_max_rad_s),
            v_eo_max_rad_s=float(p.v_eo_max_rad_s),
            eo_max_rad=float(p.eo_max_rad),
            v_gr_max_rad_s=float(p.v_gr_max_rad_s),
            r_gc_m=float(p.r_gc_m),
            r_n_m=float(p.r_n_m),
            r_egcs_m=float(p.r_egcs_m),
            tanh_scale_m=float(p.tanh_scale_m),
            p_ra_m=np.asarray(p.p_ra_m, dtype=float),
            r_ra_m=float(p.r_ra_m),
        )
