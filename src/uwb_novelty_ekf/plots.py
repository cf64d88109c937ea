"""Figures of the replay evaluation, in the paper's style (matplotlib, PNG)."""
import os

import numpy as np

from . import bag_io
from .evaluation import METHODS, errors, read_estimates, read_novelty

COLOURS = {"ground_truth": "tab:red", "static": "tab:blue", "static_gated": "tab:purple",
           "static_calibrated": "tab:gray", "static_calibrated_gated": "tab:brown", "static_robust": "tab:cyan",
           "least_squares": "tab:pink", "novelty_cov": "tab:orange", "novelty_full_paper": "tab:olive",
           "novelty_full": "tab:green", "static_robust_odometry": "navy", "novelty_full_odometry": "darkgreen",
           "static_oracle": "black", "error_oracle": "dimgray", "error_oracle_odometry": "darkslategray",
           "odometry_states_oracle": "olivedrab"}


class _Names(dict):
    """Each method's label, read from METHODS when asked (evaluate --oracle-site adds one)."""

    def __missing__(self, method):
        return METHODS[method][2]


NAMES = _Names()


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path):
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _plt().close(fig)
    return path


def trajectories(runs, path, anchors=None):
    """runs: [(title, bag, {method: estimates_csv})] -> one panel per run."""
    plt = _plt()
    cols = min(3, len(runs))
    rows = int(np.ceil(len(runs) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 3.4 * rows), squeeze=False)
    for ax, (title, bag, est) in zip(axes.ravel(), runs):
        gt = bag_io.read_ground_truth(bag)
        ax.plot(gt[:, 1], gt[:, 2], color=COLOURS["ground_truth"], lw=1.5, label="ground truth")
        for method, csv_path in est.items():
            e = read_estimates(csv_path)
            ax.plot(e["x"], e["y"], color=COLOURS[method], lw=0.9, label=NAMES[method])
        if anchors is not None:
            ax.plot(anchors[:, 0], anchors[:, 1], "k^", ms=6)
        ax.set_title(title)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[len(runs):]:
        ax.axis("off")
    axes[0, 0].legend(fontsize=7, loc="best")
    return _save(fig, path)


def xy_against_time(runs, path):
    plt = _plt()
    fig, axes = plt.subplots(len(runs), 2, figsize=(11, 2.6 * len(runs)), squeeze=False)
    for row, (title, bag, est) in enumerate(runs):
        gt = bag_io.read_ground_truth(bag)
        t0 = gt[0, 0]
        for col, key in enumerate(("x", "y")):
            ax = axes[row, col]
            ax.plot(gt[:, 0] - t0, gt[:, 1 + col], color=COLOURS["ground_truth"], lw=1.5, label="ground truth")
            for method, csv_path in est.items():
                e = read_estimates(csv_path)
                ax.plot(e["stamp"] - t0, e[key], color=COLOURS[method], lw=0.9, label=NAMES[method])
            ax.set_title("%s: %s" % (title, key.upper()))
            ax.set_xlabel("t (s)")
            ax.set_ylabel("%s (m)" % key)
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    return _save(fig, path)


def error_distributions(runs, path):
    """PDF and CDF of the Euclidean error per method, one row per run."""
    plt = _plt()
    fig, axes = plt.subplots(len(runs), 2, figsize=(10, 2.6 * len(runs)), squeeze=False)
    for row, (title, bag, est) in enumerate(runs):
        gt = bag_io.read_ground_truth(bag)
        for method, csv_path in est.items():
            err = errors(read_estimates(csv_path), gt)
            e = 100 * np.hypot(err[:, 1], err[:, 2])
            axes[row, 0].hist(e, bins=40, density=True, histtype="step", color=COLOURS[method], label=NAMES[method])
            s = np.sort(e)
            axes[row, 1].plot(s, np.arange(1, len(s) + 1) / len(s), color=COLOURS[method], label=NAMES[method])
        axes[row, 0].set_title("%s: error PDF" % title)
        axes[row, 1].set_title("%s: error CDF" % title)
        for ax in axes[row]:
            ax.set_xlabel("position error (cm)")
            ax.grid(alpha=0.3)
    axes[0, 1].legend(fontsize=7)
    return _save(fig, path)


def novelty_grid(novelty_csv, bag, area, cells=(4, 4)):
    """Mean novelty score per cell of a cells[0] x cells[1] grid over `area` (x0, y0, x1,
    y1), placing each range at the ground-truth position of its stamp."""
    gt = bag_io.read_ground_truth(bag)
    rows = [r for r in read_novelty(novelty_csv) if np.isfinite(float(r["score"]))]
    stamps = np.array([float(r["stamp"]) for r in rows])
    scores = np.array([float(r["score"]) for r in rows])
    xy = bag_io.interpolate_ground_truth(gt, stamps)
    x0, y0, x1, y1 = area
    ix = np.clip(((xy[:, 0] - x0) / (x1 - x0) * cells[0]).astype(int), 0, cells[0] - 1)
    iy = np.clip(((xy[:, 1] - y0) / (y1 - y0) * cells[1]).astype(int), 0, cells[1] - 1)
    grid = np.full((cells[1], cells[0]), np.nan)
    for j in range(cells[1]):
        for i in range(cells[0]):
            sel = (ix == i) & (iy == j) & np.isfinite(xy[:, 0])
            if sel.any():
                grid[j, i] = scores[sel].mean()
    return grid


def novelty_heatmaps(runs, path, area):
    """runs: [(title, bag, novelty_csv)]; one shared colour scale."""
    plt = _plt()
    grids = [novelty_grid(n, b, area) for _, b, n in runs]
    vmax = np.nanmax([np.nanmax(g) for g in grids])
    cols = min(3, len(runs))
    rows = int(np.ceil(len(runs) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 2.9 * rows), squeeze=False)
    for ax, (title, _, _), grid in zip(axes.ravel(), runs, grids):
        im = ax.imshow(grid, origin="lower", extent=[area[0], area[2], area[1], area[3]], vmin=0, vmax=vmax,
                       cmap="viridis", aspect="equal")
        ax.set_title(title)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    for ax in axes.ravel()[len(runs):]:
        ax.axis("off")
    fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.8, label="mean novelty score")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def novelty_per_anchor(runs, path):
    """Per-anchor novelty score against time: runs = [(title, novelty_csv)]."""
    plt = _plt()
    fig, axes = plt.subplots(len(runs), 1, figsize=(10, 2.6 * len(runs)), squeeze=False)
    for ax, (title, nov) in zip(axes[:, 0], runs):
        rows = read_novelty(nov)
        t0 = float(rows[0]["stamp"])
        for a in sorted({r["anchor_id"] for r in rows}):
            sel = [(float(r["stamp"]) - t0, float(r["score"])) for r in rows if r["anchor_id"] == a]
            sel = np.array([s for s in sel if np.isfinite(s[1])])
            if len(sel):
                ax.plot(sel[:, 0], sel[:, 1], ".", ms=2.5, label=a)
        ax.set_title(title)
        ax.set_xlabel("t (s)")
        ax.set_ylabel("novelty score")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=8, markerscale=3)
    return _save(fig, path)


def ablation(table, path, methods=("static", "novelty_cov", "novelty_full_paper", "static_robust", "novelty_full")):
    """table[scenario][n_anchors][method] = RMSE_tot (cm): one panel per scenario."""
    plt = _plt()
    scenarios = sorted(table)
    cols = 3
    rows = int(np.ceil(len(scenarios) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 2.8 * rows), squeeze=False)
    for ax, sc in zip(axes.ravel(), scenarios):
        for m in methods:
            ns = sorted(n for n in table[sc] if m in table[sc][n])
            ax.plot(ns, [table[sc][n][m] for n in ns], "o-", color=COLOURS[m], label=NAMES[m])
        ax.set_title(sc)
        ax.set_xticks([4, 5, 6])
        ax.set_xlabel("anchors")
        ax.set_ylabel("RMSE (cm)")
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[len(scenarios):]:
        ax.axis("off")
    axes[0, 0].legend(fontsize=7)
    return _save(fig, path)
