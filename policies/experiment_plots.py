"""A sweep's plots (PNG, matplotlib's Agg backend).

Success-rate curves per advice level, panels per test configuration, the training trials' success.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from policies.experiment_plan import TEST_DESCRIPTIONS

COLORS = {"0": "tab:gray", "0.1": "tab:orange", "0.2": "tab:blue", "1": "tab:red"}


def _label(tag: str) -> str:
    return "AI alone (0 % advice)" if tag == "0" else f"HITL, {float(tag) * 100:g} % advice"


def plot_curves(f: dict, tags: list[str], group: str, path: Path, title: str, heuristic: float | None = None) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=100)
    for tag in tags:
        c = f["curves"].get(tag)
        if c is None:
            continue
        x = np.array(c["trials"], dtype=float)
        m = np.array([np.nan if v is None else v for v in c[group]["mean"]], dtype=float)
        s = np.array([np.nan if v is None else v for v in c[group]["std"]], dtype=float)
        col = COLORS.get(tag)
        ax.plot(x, m, color=col, lw=1.6, label=_label(tag))
        ax.fill_between(x, np.clip(m - s, 0, 1), np.clip(m + s, 0, 1), color=col, alpha=0.18)
    if heuristic is not None:
        ax.axhline(heuristic, color="k", ls=":", lw=1, label="heuristic expert alone")
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("training trials")
    ax.set_ylabel("success rate (held-out test)")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_panels(f: dict, path: Path, tests: list[str]) -> Path:
    """All advice levels, one panel per test configuration (and pooled)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = [*tests, "pooled"]
    cols = 2
    rows = math.ceil(len(groups) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(9, 3.0 * rows), dpi=90, squeeze=False)
    for ax, grp in zip(axes.flat, groups):
        for tag, c in f["curves"].items():
            x = np.array(c["trials"], dtype=float)
            m = np.array([np.nan if v is None else v for v in c[grp]["mean"]], dtype=float)
            s = np.array([np.nan if v is None else v for v in c[grp]["std"]], dtype=float)
            col = COLORS.get(tag)
            ax.plot(x, m, color=col, lw=1.4, label=_label(tag))
            ax.fill_between(x, np.clip(m - s, 0, 1), np.clip(m + s, 0, 1), color=col, alpha=0.15)
        h = (f["heuristic"].get(grp) or {}).get("success_rate") if grp in f["heuristic"] else None
        if h is not None:
            ax.axhline(h, color="k", ls=":", lw=1, label="heuristic expert")
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(grp if grp == "pooled" else f"{grp}: {TEST_DESCRIPTIONS.get(grp, '')}", fontsize=8)
        ax.grid(alpha=0.3)
        ax.set_xlabel("training trials", fontsize=8)
    for ax in list(axes.flat)[len(groups) :]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_training(f: dict, path: Path, width: int) -> Path:
    """Success rate of the training trials themselves (rolling window, mean over runs)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=100)
    for tag, t in f["training"].items():
        y = np.array([np.nan if v is None else v for v in t["train_success_curve"]], dtype=float)
        if y.size:
            ax.plot(
                np.arange(1, y.size + 1),
                y,
                color=COLORS.get(tag),
                lw=1.4,
                label=f"{_label(tag)} ({t['runs_done']} runs)",
            )
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("training trial")
    ax.set_ylabel(f"training success (last {width} trials)")
    ax.set_title("success of the training trials (with exploration and the expert's advice)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
