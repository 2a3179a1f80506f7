"""Trajectory plots of a trial, drawn like the paper's figures (matplotlib, Agg backend).

Allies in blue, enemies in red (a cross where one was neutralized), the restricted area, the
ally GCS, the ground radars with their range and the field of view at the last tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sim_vehicles.params import WorldParams


@dataclass
class Trajectory:
    """Positions of every drone at every tick of a trial (NaN once it is not functional)."""

    params: WorldParams
    ally_pos_m: list[np.ndarray] = field(default_factory=list)
    enemy_pos_m: list[np.ndarray] = field(default_factory=list)
    enemy_alive: list[np.ndarray] = field(default_factory=list)
    gr_heading_rad: np.ndarray | None = None
    title: str = ""

    def record(self, world) -> None:
        """Append the world's current positions (call after reset and after every step)."""
        a, e = world.allies, world.enemies
        self.ally_pos_m.append(np.where(a.functional[:, None], a.pos_m, np.nan))
        self.enemy_pos_m.append(e.pos_m.copy())
        self.enemy_alive.append(e.functional.copy())
        self.gr_heading_rad = world.gr_heading_rad.copy()

    def record_arrays(
        self,
        ally_pos_m: np.ndarray,
        enemy_pos_m: np.ndarray,
        enemy_alive: np.ndarray,
        gr_heading_rad: np.ndarray | None = None,
    ) -> None:
        """Append positions given as arrays (for a GCS that logs what it saw)."""
        self.ally_pos_m.append(np.asarray(ally_pos_m, dtype=float).copy())
        self.enemy_pos_m.append(np.asarray(enemy_pos_m, dtype=float).copy())
        self.enemy_alive.append(np.asarray(enemy_alive, dtype=bool).copy())
        if gr_heading_rad is not None:
            self.gr_heading_rad = np.asarray(gr_heading_rad, dtype=float).copy()


def _draw_background(ax, params: WorldParams, gr_heading_rad: np.ndarray | None) -> None:
    from matplotlib.patches import Circle, Wedge

    ra = params.p_ra_m
    ax.add_patch(Circle(ra, params.r_ra_m, color="orange", alpha=0.35, label="restricted area"))
    ax.plot(*params.p_gc_m, marker="s", color="navy", ms=6, ls="none", label="ally GCS")
    for i, gr in enumerate(params.p_gr_m):
        ax.plot(*gr, marker="s", color="gold", mec="k", ms=8, ls="none", label="ground radar" if i == 0 else None)
        ax.add_patch(Circle(gr, params.r_gr_m, fill=False, ls=":", color="0.6"))
        if gr_heading_rad is not None:
            h = math.degrees(float(gr_heading_rad[i]))
            half = math.degrees(params.rho_gr_rad / 2)
            ax.add_patch(
                Wedge(
                    gr,
                    params.r_gr_m,
                    h - half,
                    h + half,
                    color="gold",
                    alpha=0.12,
                    label="radar field of view" if i == 0 else None,
                )
            )


def plot_trajectory(traj: Trajectory, path: str | Path, title: str | None = None) -> Path:
    """Write the trajectory plot as a PNG and return its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(8, 8), dpi=110)
    _draw_background(ax, traj.params, traj.gr_heading_rad)
    if traj.ally_pos_m:
        allies = np.stack(traj.ally_pos_m)  # (T, N, 2)
        for i in range(allies.shape[1]):
            ax.plot(
                allies[:, i, 0],
                allies[:, i, 1],
                color="tab:blue",
                lw=1.0,
                alpha=0.8,
                label="ally drones" if i == 0 else None,
            )
            ok = np.flatnonzero(~np.isnan(allies[:, i, 0]))
            if ok.size:
                ax.plot(*allies[ok[0], i], marker="o", color="tab:blue", ms=3)
    if traj.enemy_pos_m:
        enemies = np.stack(traj.enemy_pos_m)
        alive = np.stack(traj.enemy_alive)
        for j in range(enemies.shape[1]):
            last = int(np.flatnonzero(alive[:, j])[-1]) + 1 if alive[:, j].any() else 1
            seg = enemies[: last + 1, j]
            ax.plot(seg[:, 0], seg[:, 1], color="tab:red", lw=1.0, alpha=0.8, label="enemy drones" if j == 0 else None)
            ax.plot(*seg[0], marker="o", color="tab:red", ms=3)
            if not alive[-1, j]:
                ax.plot(*seg[-1], marker="x", color="k", ms=6, label="neutralized" if j == 0 else None)
    ax.set_aspect("equal")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.set_title(title if title is not None else traj.title)
    ax.grid(alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    uniq = dict(zip(labels, handles))
    ax.legend(uniq.values(), uniq.keys(), loc="upper right", fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def render_frame(world, size_px: int = 400) -> np.ndarray:
    """An RGB image (H, W, 3) uint8 of the world now (Gymnasium's rgb_array render)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(size_px / 100, size_px / 100), dpi=100)
    _draw_background(ax, world.params, world.gr_heading_rad)
    a, e = world.allies, world.enemies
    ax.plot(a.pos_m[a.functional, 0], a.pos_m[a.functional, 1], "o", color="tab:blue", ms=4)
    ax.plot(e.pos_m[e.functional, 0], e.pos_m[e.functional, 1], "o", color="tab:red", ms=4)
    ax.set_aspect("equal")
    ax.axis("off")
    fig.canvas.draw()
    img = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return img
