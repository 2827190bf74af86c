"""The paper's figures as PNG files (matplotlib, headless).

Figures 4-7 come from the offline models (`extras["offline"]` of a library), Figures 8-11 from
the online experiment's results.json.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: never needs a display
import matplotlib.pyplot as plt
import numpy as np

from learning.files import atomic_path

TAU_LABELS = ("tau_1 vertical", "tau_2 horizontal", "tau_3 clockwise", "tau_4 counterclockwise")


def _save(fig: plt.Figure, path: Path) -> Path:
    try:
        with atomic_path(path) as tmp:  # a reader never sees half a PNG
            fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    finally:
        plt.close(fig)
    return path


def reconstruction_bars(accuracy: Sequence[float], path: Path) -> Path:
    """Figure 4: x_i's reconstruction accuracy with pi_i against tau_i, and the paper's."""
    fig, ax = plt.subplots(figsize=(6, 3.5))
    x = np.arange(len(accuracy))
    ax.bar(x - 0.2, accuracy, 0.4, label="Bayes-Lab (this library)")
    ax.bar(x + 0.2, [0.80, 0.80, 0.44, 0.52], 0.4, label="paper, Figure 4", alpha=0.6)
    ax.set_xticks(x, [f"x_{i + 1}" for i in x])
    ax.set_ylim(0, 1)
    ax.set_ylabel("fraction of predator actions recovered")
    ax.set_title("Figure 4: opponent model reconstruction accuracy")
    ax.legend()
    return _save(fig, path)


def gaussian_grid(model: dict, title: str, xlabel: str, path: Path) -> Path:
    """Figures 5-7: the 16 Gaussians of one signal model, one panel per response policy."""
    mean, std = np.array(model["mean"]), np.array(model["std"])
    n = mean.shape[0]
    fig, axes = plt.subplots(1, n, figsize=(4 * n, 3.2), sharey=False)
    lo = (mean - 4 * std).min()
    hi = (mean + 4 * std).max()
    grid = np.linspace(lo, hi, 600)
    for j, ax in enumerate(np.atleast_1d(axes)):
        for i in range(n):
            density = np.exp(-0.5 * ((grid - mean[i, j]) / std[i, j]) ** 2) / (
                std[i, j] * np.sqrt(2 * np.pi))
            ax.plot(grid, density, label=TAU_LABELS[i] if j == 0 else None)
        ax.set_title(f"pi_{j + 1}")
        ax.set_xlabel(xlabel)
    fig.suptitle(title, y=1.03)
    fig.legend(loc="upper center", ncol=n, bbox_to_anchor=(0.5, -0.02))
    return _save(fig, path)


def reward_matrix(mean: np.ndarray, std: np.ndarray, path: Path) -> Path:
    """The 4x4 matrix of mean episodic reward of every pi_j against every tau_i."""
    fig, ax = plt.subplots(figsize=(5, 4.2))
    image = ax.imshow(mean, cmap="viridis")
    n = mean.shape[0]
    for i in range(n):
        for j in range(n):
            ax.text(j, i, f"{mean[i, j]:.1f}\n±{std[i, j]:.1f}", ha="center", va="center",
                    color="w" if mean[i, j] < mean.max() - 0.5 * np.ptp(mean) else "k", fontsize=8)
    ax.set_xticks(range(n), [f"pi_{j + 1}" for j in range(n)])
    ax.set_yticks(range(n), [f"tau_{i + 1}" for i in range(n)])
    ax.set_title("mean episodic reward (rows: predators, columns: prey policy)")
    fig.colorbar(image)
    return _save(fig, path)


def online_figures(results: dict, out: Path, interval: str = "10") -> list[Path]:
    """Figures 8, 9 and 10 at one interval, Figure 11 over all intervals and Figure 12,
    detection by step after a switch (at `interval`, or the first block measured by step)."""
    written = []
    per_detector = results["results"].get(interval)
    if per_detector is not None:
        for key, title, ylabel, cumulative, name in (
            ("episodic_reward", "Figure 8: episodic reward", "reward", False, "figure8.png"),
            ("episodic_reward", "Figure 9: accumulated reward", "accumulated reward", True,
             "figure9.png"),
            ("episodic_detection", "Figure 10: detection accuracy", "fraction of runs", False,
             "figure10.png"),
        ):
            fig, ax = plt.subplots(figsize=(9, 4))
            for detector, r in per_detector.items():
                y = np.array(r[key])
                ax.plot(np.cumsum(y) if cumulative else y, label=detector, lw=1.2)
            for k in range(0, len(y), int(interval)):
                ax.axvline(k, color="0.85", lw=0.6, zorder=0)
            ax.set_xlabel("episode")
            ax.set_ylabel(ylabel)
            ax.set_title(f"{title} (switch every {interval} episodes)")
            ax.legend(fontsize=8, ncol=2)
            written.append(_save(fig, out / name))
    intervals = sorted((k for k in results["results"] if k.isdigit()), key=int)
    if intervals:
        written.append(_interval_figure(results, intervals, out / "figure11.png"))
    block = interval if interval in results.get("steps", {}) else next(iter(results.get(
        "steps", {})), None)
    if block is not None:
        written.append(switch_figure(results["steps"][block], block, out / "figure12.png"))
    return written


def switch_figure(per_detector: dict, block: str, path: Path) -> Path:
    """Figure 12 (this project's): the fraction of switches whose new type each detector
    names, by step after the switch; every detector on one plot."""
    fig, ax = plt.subplots(figsize=(11, 4.5))
    colours = plt.get_cmap("tab10").colors
    for k, (detector, r) in enumerate(per_detector.items()):
        y = np.array([np.nan if v is None else v for v in r["detection_after_switch"]])
        # Ten colours, then the same colours dashed, then dotted: every line stays its own.
        ax.plot(np.arange(len(y)), y, label=detector, lw=1.3, color=colours[k % 10],
                linestyle=("-", "--", ":")[k // 10 % 3])
    ax.set_xlabel("steps after a switch")
    ax.set_ylabel("fraction of switches detected")
    where = f"every {block} episodes" if block.isdigit() else f"every {block}"
    ax.set_title(f"Figure 12: detection after a switch (predators switch {where})")
    ax.set_ylim(-0.02, 1.02)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return _save(fig, path)


def _interval_figure(results: dict, intervals: list[str], path: Path) -> Path:
    detectors = list(results["results"][intervals[0]])
    fig, ax = plt.subplots(figsize=(6, 4))
    for detector in detectors:
        acc = [results["results"][i][detector]["detection_accuracy"]["mean"] for i in intervals]
        ax.plot([int(i) for i in intervals], acc, marker="o", label=detector)
    ax.set_xlabel("switching interval (episodes)")
    ax.set_ylabel("detection accuracy")
    ax.set_title("Figure 11: switching interval vs detection accuracy")
    ax.legend(fontsize=8)
    return _save(fig, path)
