"""Autoencoder samples where a message holds only some of the anchors: a site larger than
one radio cell (a campus, a port, a warehouse aisle), where no message, nor any window,
holds every anchor's range.

The autoencoder's input is every configured anchor's range. At run time an anchor without
a range in a message gets the range it would report at the filter's predicted state
(NoveltyScorer: RangeWeighting::nominalRange), an input nominal by construction that
neither raises nor hides the novelty of the anchors that did report. Training does the
same: each message with at least one range is a sample, its ranges heard, every other
anchor filled (as at run time, a range of an earlier message is not carried over) with the
distance from a reference position plus the site's median offset over every heard range
(the network learns raw ranges, antenna delays and the site's typical excess included: the
common offset, the simplest of the calibration's range error models, which is what the
scorer fills with where the calibration chooses it; a per-anchor median would carry one
anchor's detours round buildings into its fill, measured on the simulated campus: 6.8 m
for an anchor whose antenna delay is 0.1 m). The reference is the ground truth where the
bag has it, otherwise the static filter's estimate replayed from the same bag (replay_bag,
no model: the position the filter predicts at run time, with the same kind of error);
messages where it has none (before it is initialised, after a reset) are left out.

Sites where every anchor is heard (COMPLETE_SHARE of the messages give a complete vector
or more) keep the complete vectors alone, as before: nothing changes for them.
"""
import os

import numpy as np

from . import bag_io

# Below this share of messages with a complete vector the site is one where anchors are
# heard locally (a room: ~1, an asynchronous driver sampled and held: ~1; a campus: ~0).
COMPLETE_SHARE = 0.5
COVERAGE_CELLS = 20  # the coverage grid: this many cells along the driven area's longer side


def heard_vectors(messages, anchor_ids, hold):
    """One row per message with at least one valid range of `anchor_ids`: each anchor's
    latest range no older than `hold` seconds, NaN where there is none. Returns (stamps [M],
    ranges [M x N])."""
    index = {a: i for i, a in enumerate(anchor_ids)}
    latest = np.full(len(anchor_ids), np.nan)
    latest_t = np.full(len(anchor_ids), -np.inf)
    stamps, rows = [], []
    for t, ranges in messages:
        fresh = False
        for a, r in ranges:
            i = index.get(a)
            if i is not None and np.isfinite(r) and r > 0:
                latest[i], latest_t[i] = r, t
                fresh = True
        if fresh:
            stamps.append(t)
            rows.append(np.where(t - latest_t <= hold, latest, np.nan))
    return np.array(stamps), np.array(rows).reshape(-1, len(anchor_ids))


def complete_share(bag_paths, anchor_ids, hold=None):
    """Share of the messages with a range of `anchor_ids` that give a complete vector
    (bag_io.range_vectors); None when no message has one."""
    complete = total = 0
    for path in bag_paths:
        messages = bag_io.read_range_messages(path)
        try:
            bag_hold = bag_io.automatic_hold(messages, anchor_ids) if hold is None else hold
        except ValueError:
            continue
        complete += len(bag_io.range_vectors(messages, anchor_ids, bag_hold)[0])
        total += len(heard_vectors(messages, anchor_ids, bag_hold)[0])
    return complete / total if total else None


def static_filter_path(bag, cfg_path, work):
    """(stamps, xy) of the static filter replayed over `bag` without a model (NaN before it
    is initialised)."""
    from . import evaluation

    est, _, _ = evaluation.run_replay_bag(bag, cfg_path, "static", {}, os.path.join(work, "reference_%s" % os.path.splitext(os.path.basename(bag))[0]))
    e = evaluation.read_estimates(est)
    return e["stamp"], np.column_stack([e["x"], e["y"]])


def _reference_xy(path, stamps, use_ground_truth, cfg_path, work):
    gt = bag_io.read_ground_truth(path) if use_ground_truth else np.zeros((0, 3))
    if len(gt) >= 2:
        return bag_io.interpolate_ground_truth(gt, stamps), "ground truth"
    t, xy = static_filter_path(path, cfg_path, work)
    if np.all(np.isfinite(xy), axis=1).sum() < 2:
        return np.full((len(stamps), 2), np.nan), "static filter (never initialised)"
    # Through the estimates' NaNs: a stamp next to one (no estimate then) gets none.
    out = np.column_stack([np.interp(stamps, t, xy[:, 0]), np.interp(stamps, t, xy[:, 1])])
    out[(stamps < t[0]) | (stamps > t[-1])] = np.nan
    return out, "static filter"


def load_filled(bag_paths, anchor_ids, tag_height, anchor_positions, cfg_path, work, use_ground_truth=True,
                log=print):
    """The samples of every bag, unheard anchors filled (see the module docstring). Returns
    (ranges [M x N], truth [M x N] (NaN without ground truth), per_bag, stamps [M x 2: bag
    index, stamp], heard [M x N] bool, reference xy [M x 2])."""
    anchor_positions = np.asarray(anchor_positions, float)
    parts = {k: [] for k in ("ranges", "truth", "stamps", "heard", "xy", "reference")}
    per_bag = []
    for bag_index, path in enumerate(bag_paths):
        stamps, ranges = heard_vectors(bag_io.read_range_messages(path), anchor_ids, 0.0)
        if not len(stamps):
            log("%s: no range of these anchors" % os.path.basename(path))
            per_bag.append((path, 0, False))
            continue
        xy, source = _reference_xy(path, stamps, use_ground_truth, cfg_path, work)
        ok = np.all(np.isfinite(xy), axis=1)
        log("%s: %d messages with ranges, %d with a reference position (%s)"
            % (os.path.basename(path), len(stamps), ok.sum(), source))
        tag = np.column_stack([xy[ok], np.full(ok.sum(), tag_height)])
        reference = np.linalg.norm(tag[:, None, :] - anchor_positions[None, :, :], axis=2)
        gt = bag_io.read_ground_truth(path)
        truth = reference if source == "ground truth" else np.full_like(reference, np.nan)
        if source != "ground truth" and len(gt) >= 2:
            gxy = bag_io.interpolate_ground_truth(gt, stamps[ok])
            gtag = np.column_stack([gxy, np.full(len(gxy), tag_height)])
            truth = np.linalg.norm(gtag[:, None, :] - anchor_positions[None, :, :], axis=2)
        parts["ranges"].append(ranges[ok])
        parts["truth"].append(truth)
        parts["stamps"].append(np.column_stack([np.full(ok.sum(), bag_index), stamps[ok]]).reshape(-1, 2))
        parts["heard"].append(np.isfinite(ranges[ok]))
        parts["xy"].append(xy[ok])
        parts["reference"].append(reference)
        per_bag.append((path, int(ok.sum()), len(gt) >= 2))
    if not parts["ranges"]:
        n = len(anchor_ids)
        return np.zeros((0, n)), np.zeros((0, n)), per_bag, np.zeros((0, 2)), np.zeros((0, n), bool), np.zeros((0, 2))
    ranges, reference = np.vstack(parts["ranges"]), np.vstack(parts["reference"])
    heard = np.vstack(parts["heard"])
    offset = float(np.median((ranges - reference)[heard])) if heard.any() else 0.0
    log("unheard anchors filled with the reference's distance + %.3f m (the median offset of the heard ranges)" % offset)
    never = [str(a) for a, h in zip(anchor_ids, heard.any(axis=0)) if not h]
    if never:
        log("WARNING: anchors never heard in the training data: %s (their scores are of filled inputs only)"
            % ", ".join(never))
    filled = np.where(heard, ranges, reference + offset)
    return filled, np.vstack(parts["truth"]), per_bag, np.vstack(parts["stamps"]), heard, np.vstack(parts["xy"])


def coverage(heard, xy, cells=COVERAGE_CELLS):
    """Per anchor: (ranges used, share of the samples, share of the driven cells where it was
    heard). The cells: a grid of `cells` along the longer side of the samples' extent."""
    lo, hi = np.nanmin(xy, axis=0), np.nanmax(xy, axis=0)
    size = max(float(np.max(hi - lo)), 1e-6) / cells
    cell = np.floor((xy - lo) / size).astype(int)
    key = cell[:, 0] * (cells + 1) + cell[:, 1]
    driven = np.unique(key)
    out = []
    for i in range(heard.shape[1]):
        out.append((int(heard[:, i].sum()), float(heard[:, i].mean()) if len(heard) else 0.0,
                    len(np.unique(key[heard[:, i]])) / len(driven) if len(driven) else 0.0))
    return out


def log_coverage(anchor_ids, heard, xy, log=print):
    """The per-anchor coverage lines (coverage()) and the anchors heard per sample."""
    per_sample = heard.sum(axis=1)
    log("anchors heard per sample: median %d, min %d, max %d (of %d); unheard anchors filled from the reference"
        % (np.median(per_sample), per_sample.min(), per_sample.max(), len(anchor_ids)))
    for a, (n, share, cells) in zip(anchor_ids, coverage(heard, xy)):
        log("  anchor %s: %d ranges used, heard in %.0f %% of the samples and in %.0f %% of the driven cells"
            % (a, n, 100 * share, 100 * cells))


def save_coverage_map(path, anchor_ids, anchor_positions, heard, xy):
    """PNG: the samples' reference positions coloured by the number of anchors heard, the
    anchors marked with the share of the samples they were heard in."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 5.5))
    sc = ax.scatter(xy[:, 0], xy[:, 1], c=heard.sum(axis=1), s=2, cmap="viridis")
    fig.colorbar(sc, ax=ax, label="anchors heard")
    p = np.asarray(anchor_positions, float)
    ax.plot(p[:, 0], p[:, 1], "r^", ms=7)
    for a, (x, y), share in zip(anchor_ids, p[:, :2], heard.mean(axis=0)):
        ax.annotate("%s %.0f %%" % (a, 100 * share), (x, y), textcoords="offset points", xytext=(4, 4), fontsize=7)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("training coverage: where each anchor was heard")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
