"""The world's parameters: the paper's Table I (distances in metres, angles in radians, dt = 1 s).

Names follow the paper's symbols with the unit appended; the docstring of each field gives the
symbol. Everything the paper leaves open (enemy speed, EO payload range, ...) is a field too, with
the choice documented in ``docs/model.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from sim_vehicles.errors import ConfigError

POS = {"range": (0.0, None)}
PROB = {"range": (0.0, 1.0)}
ANGLE = {"range": (0.0, 2 * math.pi)}


@dataclass(frozen=True, kw_only=True)
class WorldParams:
    """Table I of the paper, plus the choices the paper leaves open."""

    dt_s: float = field(default=1.0, metadata={"range": (1e-3, 60.0)})
    """Time step of one tick."""
    timeout_ticks: int = field(default=2000, metadata={"range": (1, 10_000_000)})
    """timelimit: a trial times out when t > timelimit."""

    # areas and stations
    p_ra_m: tuple[float, float] = (3000.0, 3000.0)
    """p_RA: centre of the restricted area."""
    r_ra_m: float = field(default=100.0, metadata=POS)
    """r_RA: radius of the restricted area."""
    p_gc_m: tuple[float, float] = (3000.0, 3000.0)
    """p^GC: position of the ally GCS (at the restricted area)."""
    r_gc_m: float = field(default=3000.0, metadata=POS)
    """r_GC: operating range of the ally GCS."""
    r_egcs_m: float = field(default=3000.0, metadata=POS)
    """r_EGCS: operating range of an enemy GCS."""

    # ground radars
    p_gr_m: tuple[tuple[float, float], ...] = ((2000.0, 3000.0),)
    """p_GR: positions of the ground radars."""
    r_gr_m: float = field(default=3000.0, metadata=POS)
    """r_GR: ground radar range."""
    rho_gr_rad: float = field(default=math.pi / 2, metadata=ANGLE)
    """rho_GR: ground radar field of view."""
    v_gr_max_rad_s: float = field(default=0.2, metadata=POS)
    """v^max_GR: ground radar maximum rotation rate."""
    pr_gr: float = field(default=0.95, metadata=PROB)
    """pr_GR: ground radar detection probability."""

    # ally drones
    v_sr_max_m_s: float = field(default=10.0, metadata=POS)
    """v^max_SR: ally maximum speed."""
    v_as_max_rad_s: float = field(default=0.2, metadata=POS)
    """v^max_AS: ally maximum heading rate."""
    r_n_m: float = field(default=10.0, metadata=POS)
    """r_N: neutralization range."""
    pr_empd: float = field(default=0.25, metadata=PROB)
    """pr_EMPD: probability that firing the EMP destroys the ally itself."""
    r_ad_m: float = field(default=500.0, metadata=POS)
    """r_AD: drone radar range."""
    rho_ad_rad: float = field(default=math.pi / 2, metadata=ANGLE)
    """rho (rho_AD): drone radar field of view, centred on the heading."""
    pr_dr: float = field(default=0.95, metadata=PROB)
    """pr_DR: drone radar detection probability."""
    r_eo_m: float = field(default=250.0, metadata=POS)
    """r_EO: EO sensor range."""
    r_eo_payload_m: float = field(default=150.0, metadata=POS)
    """r_EO-payload: range within which the EO sensor identifies the payload (not in Table I)."""
    rho_eo_rad: float = field(default=math.pi / 3, metadata=ANGLE)
    """rho_EO: EO field of view, centred on heading + EO angle."""
    eo_max_rad: float = field(default=300.0 / 180.0 * math.pi, metadata=ANGLE)
    """phi^max_EO: clamp of the EO angle relative to the heading."""
    v_eo_max_rad_s: float = field(default=math.pi, metadata=POS)
    """v^max_ASEO: EO maximum rotation rate."""
    pr_eo: float = field(default=0.95, metadata=PROB)
    """pr_EO: EO detection probability."""
    r_rf_m: float = field(default=2000.0, metadata=POS)
    """r_RF: RF sensor range (omnidirectional, sees GCS-controlled enemies only)."""
    pr_rf: float = field(default=0.95, metadata=PROB)
    """pr_RF: RF detection probability."""

    # measurement noise h(dp)
    d_de_m: float = field(default=10.0, metadata=POS)
    """d_DE: range error (uniform over +-d_DE/2 along the line of sight)."""
    d_ae_rad: float = field(default=math.pi / 180.0, metadata=POS)
    """d_AE: angular error (uniform over +-d_AE/2 times the range, across the line of sight)."""
    clutter_per_scan: float = field(default=0.0, metadata={"range": (0.0, 1000.0)})
    """Mean number of false alarms per sensor scan (Poisson), uniform over the sensor's coverage."""

    # reward
    tanh_scale_m: float = field(default=1.0, metadata={"range": (1e-6, None)})
    """Distance scale inside tanh(||dp||_1 / scale) of r_tracking; the paper's value is 1 m."""

    def validate(self, where: str = "") -> None:
        if not self.p_gr_m:
            raise ConfigError(f"{where + '.' if where else ''}p_gr_m: at least one ground radar is required")
