"""A sweep's plots (PNG, matplotlib's Agg backend).

Success-rate curves per arm on the training distribution (mean across runs with its 95 %
interval), the final success per arm on every test configuration, the training trials' success.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

COLORS = {
    "ai": "tab:gray",
    "advice-10": "tab:orange",
    "advice-20": "tab:blue",
    "imitation": "tab:red",
    "action-20": "tab:cyan",
    "reward-20": "tab:olive",
    "trained-20": "tab:purple",
    "paper-reward-20": "tab:brown",
}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _arr(v) -> np.ndarray:
    return np.array([np.nan if x is None else x for x in v], dtype=float)


def plot_curves(f: dict, arms: list[str], path: Path, title: str, heuristic: float | None = None) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=100)
    for arm in arms:
        c = f["curves"].get(arm)
        if c is None:
            continue
        x, m = np.array(c["trials"], dtype=float), _arr(c["mean"])
        lo, hi = _arr(c["lo"]), _arr(c["hi"])
        col = COLORS.get(arm)
        ax.plot(x, m, color=col, lw=1.6, marker="o", ms=3, label=f["arms"][arm])
        ax.fill_between(x, lo, hi, color=col, alpha=0.18)
    if heuristic is not None:
        ax.axhline(heuristic, color="k", ls=":", lw=1, label="analytical expert alone")
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("training trials")
    ax.set_ylabel("success rate on seen (held-out seeds)")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_finals(f: dict, path: Path, groups: list[str]) -> Path:
    """The final success of every arm on every test configuration (bars: mean, whiskers: 95 % interval)."""
    plt = _plt()
    arms = list(f["final"])
    fig, ax = plt.subplots(figsize=(max(6.4, 1.1 * len(groups) * len(arms) / 3), 4.0), dpi=100)
    width = 0.8 / max(1, len(arms))
    x0 = np.arange(len(groups), dtype=float)
    for i, arm in enumerate(arms):
        m = _arr([f["final"][arm][g]["mean"] for g in groups])
        lo = _arr([f["final"][arm][g]["lo"] for g in groups])
        hi = _arr([f["final"][arm][g]["hi"] for g in groups])
        err = np.vstack([np.nan_to_num(m - lo), np.nan_to_num(hi - m)])
        ax.bar(x0 + (i - (len(arms) - 1) / 2) * width, np.nan_to_num(m), width, yerr=err, capsize=2,
               color=COLORS.get(arm), label=f["arms"][arm])  # fmt: skip
    heur = f["experts"]["heuristic"]
    for j, g in enumerate(groups):
        h = (heur.get(g) or {}).get("success_rate")
        if h is not None:
            ax.hlines(h, j - 0.42, j + 0.42, colors="k", linestyles=":", lw=1)
    ax.set_xticks(x0, groups)
    ax.set_ylim(0, 1.02)
    ax.set_ylabel("final success rate (dotted: analytical expert)")
    ax.set_title("final checkpoint of every run, per test configuration (mean across runs, 95 % interval)", fontsize=9)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=6, loc="upper right", ncol=2)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_training(f: dict, path: Path, width: int) -> Path:
    """Success rate of the training trials themselves (rolling window, mean over runs)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=100)
    for arm, t in f["training"].items():
        y = _arr(t["train_success_curve"])
        if y.size:
            ax.plot(
                np.arange(1, y.size + 1),
                y,
                color=COLORS.get(arm),
                lw=1.2,
                label=f"{t['label']} ({t['runs_done']} runs)",
            )
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("training trial")
    ax.set_ylabel(f"training success (last {width} trials)")
    ax.set_title("success of the training trials (with exploration and the expert's advice)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, loc="best")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
