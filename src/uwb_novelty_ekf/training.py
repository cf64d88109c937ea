"""Training the novelty autoencoder on nominal bags (PyTorch), export and self-check.

The paper trains on a few nominal runs (no labels), 10 epochs, Adam lr 1e-3, batch 32,
hidden layers 15/30/15 chosen by a grid search, inputs normalised to [0, 1]. When the
bags carry ground truth, the bias mapping zeta(e) = m e + q is fitted as the paper does:
per anchor, raw range minus the range computed from ground truth against the novelty
score, a first-degree polynomial, then m and q averaged over the anchors.
"""
import itertools
import os
import shutil
import tempfile

import numpy as np
import torch

from . import bag_io, partial_vectors
from .autoencoder_model import NoveltyAutoencoder, export_onnx, normalise, write_sidecar, write_yaml

PAPER_GRID = {"e1": [15, 20], "e2": [20, 30, 40], "batch": [16, 32, 64], "lr": [0.001, 0.01]}
ONNX_TOLERANCE = 1e-5


def load_training_data(bag_paths, anchor_ids, tag_height, anchor_positions, hold=None, with_stamps=False):
    """Samples of all bags: ranges [M x N] and, where the bag has ground truth, the true
    3D distances [M x N] (NaN rows without); with_stamps: also each sample's (bag index,
    stamp) [M x 2]. hold None: bag_io.automatic_hold per bag."""
    all_ranges, all_truth, per_bag, all_stamps = [], [], [], []
    for bag_index, path in enumerate(bag_paths):
        messages = bag_io.read_range_messages(path)
        try:
            bag_hold = bag_io.automatic_hold(messages, anchor_ids) if hold is None else hold
        except ValueError:
            bag_hold = 0.0  # none of the anchors in this bag: no vectors (reported below)
        stamps, ranges = bag_io.range_vectors(messages, anchor_ids, bag_hold)
        gt = bag_io.read_ground_truth(path)
        truth = np.full_like(ranges, np.nan)
        if len(gt) >= 2 and len(stamps):
            xy = bag_io.interpolate_ground_truth(gt, stamps)
            tag = np.column_stack([xy, np.full(len(xy), tag_height)])
            truth = np.linalg.norm(tag[:, None, :] - anchor_positions[None, :, :], axis=2)
        all_ranges.append(ranges)
        all_truth.append(truth)
        all_stamps.append(np.column_stack([np.full(len(stamps), bag_index), stamps]).reshape(-1, 2))
        per_bag.append((path, len(ranges), len(gt) >= 2))
    if with_stamps:
        return np.vstack(all_ranges), np.vstack(all_truth), per_bag, np.vstack(all_stamps)
    return np.vstack(all_ranges), np.vstack(all_truth), per_bag


VALIDATION_BLOCK = 5.0  # s


def blocked_split(stamps, val_fraction, rng, block=VALIDATION_BLOCK):
    """Validation = a random val_fraction of VALIDATION_BLOCK-second blocks of each bag.
    Neighbouring samples are nearly equal, so a split by single samples validates on
    what the network has seen and hides over-fitting; whole blocks do not. Returns
    (train_idx, val_idx, validation intervals [(bag index, t0, t1)])."""
    bag, t = stamps[:, 0].astype(int), stamps[:, 1]
    keys = np.column_stack([bag, np.floor((t - np.array([t[bag == b].min() for b in bag])) / block)]).astype(int)
    blocks, inverse = np.unique(keys, axis=0, return_inverse=True)
    inverse = np.asarray(inverse).reshape(-1)
    n_val = max(1, int(round(val_fraction * len(blocks))))
    chosen = np.zeros(len(blocks), bool)
    chosen[rng.permutation(len(blocks))[:n_val]] = True
    val = chosen[inverse]
    intervals = []
    for b, k in blocks[chosen]:
        t0 = t[bag == b].min() + k * block
        intervals.append((int(b), float(t0), float(t0 + block)))
    return np.flatnonzero(~val), np.flatnonzero(val), intervals


def corrupt(xb, spans, max_error, fraction, gen):
    """Denoising targets: in `fraction` of the rows, one random anchor's range is made
    longer by U(0, max_error) metres (what a blocked or reflected first path does), in
    normalised units of that anchor. The network learns to reconstruct the nominal
    vector anyway, so a corrupted anchor's score shows its error instead of being copied
    through (an overcomplete autoencoder trained on clean data alone tends to the
    identity). Only nominal data is needed."""
    n, d = xb.shape
    rows = torch.rand(n, generator=gen) < fraction
    anchor = torch.randint(0, d, (n,), generator=gen)
    err = torch.rand(n, generator=gen) * max_error / spans[anchor]
    out = xb.clone()
    out[rows, anchor[rows]] += err[rows]
    return out


def _train(x_train, x_val, e1, e2, batch, lr, epochs, seed, progress=None, spans=None, corruption=0.0,
           corruption_fraction=0.5, model=None):
    """Trains a new network, or `model` further (fine-tuning); returns it and the
    (training, validation) MSE per epoch."""
    torch.manual_seed(seed)
    model = NoveltyAutoencoder(x_train.shape[1], e1=e1, e2=e2, d1=e1) if model is None else model
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    loss_fn = torch.nn.MSELoss()
    gen = torch.Generator().manual_seed(seed)
    history = []
    for epoch in range(epochs):
        model.train()
        perm = torch.randperm(len(x_train), generator=gen)
        total = 0.0
        for i in range(0, len(x_train), batch):
            xb = x_train[perm[i:i + batch]]
            opt.zero_grad()
            xin = corrupt(xb, spans, corruption, corruption_fraction, gen) if corruption > 0 else xb
            loss = loss_fn(model(xin), xb)
            loss.backward()
            opt.step()
            total += loss.item() * len(xb)
        model.eval()
        with torch.no_grad():
            val = loss_fn(model(x_val), x_val).item()
        history.append((total / len(x_train), val))
        if progress is not None:
            progress.update(1)
            progress.set_postfix(train="%.2e" % history[-1][0], val="%.2e" % val)
    return model, history


def fit_bias(scores, errors):
    """Per anchor: least-squares line errors = m * score + q. Returns (m, q, per_anchor)."""
    per_anchor = []
    for i in range(scores.shape[1]):
        ok = np.isfinite(errors[:, i]) & np.isfinite(scores[:, i])
        if ok.sum() < 10:
            continue
        m, q = np.polyfit(scores[ok, i], errors[ok, i], 1)
        per_anchor.append((float(m), float(q)))
    if not per_anchor:
        return None
    ms, qs = zip(*per_anchor)
    return float(np.mean(ms)), float(np.mean(qs)), per_anchor


def check_onnx_with_opencv(onnx_path, model, x):
    """Max |OpenCV dnn - PyTorch| over the samples x (the C++ runner uses OpenCV dnn)."""
    import cv2

    net = cv2.dnn.readNetFromONNX(onnx_path)
    with torch.no_grad():
        ref = model(x).numpy()
    worst = 0.0
    for k in range(len(x)):  # one sample at a time, as the runner does
        net.setInput(x[k:k + 1].numpy())
        out = net.forward()
        worst = max(worst, float(np.max(np.abs(out.reshape(-1) - ref[k]))))
    return worst


def save_loss_curve(path, history, title):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h = np.array(history)
    fig, ax = plt.subplots(figsize=(5, 3.2))
    ax.semilogy(np.arange(1, len(h) + 1), h[:, 0], "o-", label="training")
    ax.semilogy(np.arange(1, len(h) + 1), h[:, 1], "s-", label="validation")
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE (normalised units$^2$)")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


# The denoising corruption's largest error, as a share of the site's range span (the median
# over anchors of the normalisation span): an NLoS excess path grows with the size of the
# site and of its obstacles, so a fixed number of metres would be tuned for one site. On
# the paper's lab (median span 4.9 m) it is 0.98 m, close to the 1.0 m used before.
DENOISE_SPAN_FRACTION = 0.2


def denoising_amplitude(range_min, range_max, fraction=DENOISE_SPAN_FRACTION):
    """m: the largest corruption of the denoising training for this site."""
    return float(fraction * np.median(np.asarray(range_max) - np.asarray(range_min)))


def warn_above_max_range(cfg, anchor_ids, longest, log):
    """A WARNING for each anchor whose nominal ranges (`longest`: the robust 99.5th
    percentile) reach beyond the configuration's max_range, which the filter rejects: the
    core's 100 m default was sized by rooms and yards, not by a campus."""
    import subprocess

    from . import evaluation

    if "max_range" in cfg:
        max_range = float(cfg["max_range"])
    else:
        try:
            max_range = float(evaluation.core_parameters()["max_range"]["default"])
        except (OSError, RuntimeError, KeyError, subprocess.SubprocessError):
            return  # no parameter table to read (list_parameters not built): nothing to compare with
    beyond = [(a, v) for a, v in zip(anchor_ids, longest) if v > max_range]
    if beyond:
        log("WARNING: the training ranges of %s reach beyond max_range (%.0f m), and the filter rejects those: set "
            "max_range to at least %.0f m in the configuration" % (", ".join("%s (%.0f m)" % (a, v) for a, v in beyond),
                                                                    max_range, 1.2 * max(v for _, v in beyond)))


def train(bag_paths, anchor_ids, anchor_positions, tag_height, output, epochs=200, batch=32, lr=3e-3,
          e1=20, e2=40, val_fraction=0.2, seed=0, grid_search=False, normalization="per-anchor", hold=None,
          log=print, config=None, calibrate=True, use_ground_truth=True, slope_bags=(), corruption=None,
          corruption_fraction=0.5):
    """Trains, exports OUTPUT (.onnx) and its sidecar, checks the export; returns a summary.
    corruption: m, the denoising corruption's largest error; None: from the site's range
    span (denoising_amplitude); 0: the paper's plain autoencoder."""
    from tqdm import tqdm

    cfg = dict(config or {})
    cfg.setdefault("anchors", [{"id": str(a), "position": [float(v) for v in p]}
                               for a, p in zip(anchor_ids, anchor_positions)])
    cfg.setdefault("tag_height", float(tag_height))
    share = partial_vectors.complete_share(bag_paths, anchor_ids, hold)
    heard = None
    if share is None or share >= partial_vectors.COMPLETE_SHARE:  # None: no range of these anchors at all
        ranges, truth, per_bag, stamps = load_training_data(bag_paths, anchor_ids, tag_height, anchor_positions, hold,
                                                            with_stamps=True)
        what = "complete range vectors"
    else:
        log("%.0f %% of the messages give a complete range vector: the anchors are heard locally, so each message "
            "is a sample and an unheard anchor gets the range from a reference position (partial_vectors.py)"
            % (100 * share))
        work = tempfile.mkdtemp(prefix="uwb_training_")
        reference_cfg = {k: v for k, v in cfg.items() if k != "model"}
        write_yaml(os.path.join(work, "reference.yaml"), reference_cfg)
        ranges, truth, per_bag, stamps, heard, xy = partial_vectors.load_filled(
            bag_paths, anchor_ids, tag_height, anchor_positions, os.path.join(work, "reference.yaml"), work,
            use_ground_truth=use_ground_truth, log=log)
        shutil.rmtree(work, ignore_errors=True)
        what = "samples with a reference position"
    if len(ranges) < 20:
        raise ValueError("only %d %s in the bags (need >= 20); is /uwb/ranges there and are the anchor ids %s?"
                         % (len(ranges), what, anchor_ids))
    # Robust span: gross outliers (a few per thousand ranges) would otherwise stretch the
    # normalisation; vectors with a range outside the span are dropped from training. Of
    # the heard ranges only where anchors are heard locally (the filled ones span the whole
    # site, and are in the span or not by where the reference was, not by an error).
    measured = ranges if heard is None else np.where(heard, ranges, np.nan)
    lo, hi = np.nanpercentile(measured, 0.5, axis=0), np.nanpercentile(measured, 99.5, axis=0)
    unheard = ~np.isfinite(lo)  # an anchor never heard: the span of its filled inputs
    warn_above_max_range(cfg, [a for a, u in zip(anchor_ids, unheard) if not u], hi[~unheard], log)
    lo[unheard], hi[unheard] = np.min(ranges[:, unheard], axis=0), np.max(ranges[:, unheard], axis=0)
    if normalization == "global":
        lo, hi = np.full(len(anchor_ids), lo.min()), np.full(len(anchor_ids), hi.max())
    elif normalization != "per-anchor":
        raise ValueError("normalization must be per-anchor or global")
    margin = 0.05 * (hi - lo)
    range_min, range_max = lo - margin, np.maximum(hi + margin, lo - margin + 1e-3)
    inside = np.all(~np.isfinite(measured) | ((measured >= range_min) & (measured <= range_max)), axis=1)
    log("dropped %d of %d vectors with a range outside the robust span (gross outliers)"
        % ((~inside).sum(), len(ranges)))
    ranges, truth, stamps = ranges[inside], truth[inside], stamps[inside]
    if heard is None:
        log("every anchor in each of the %d vectors (%s)" % (len(ranges), ", ".join(str(a) for a in anchor_ids)))
    else:
        heard, xy = heard[inside], xy[inside]
        partial_vectors.log_coverage(anchor_ids, heard, xy, log)
        os.makedirs(os.path.dirname(os.path.abspath(output)) or ".", exist_ok=True)
        partial_vectors.save_coverage_map(os.path.splitext(output)[0] + "_coverage.png", anchor_ids,
                                          anchor_positions, heard, xy)
    x_all = torch.tensor(normalise(ranges, range_min, range_max), dtype=torch.float32)
    rng = np.random.default_rng(seed)
    train_idx, val_idx, val_intervals = blocked_split(stamps, val_fraction, rng)
    if len(train_idx) < 10 or len(val_idx) < 2:
        raise ValueError("too little data for a blocked validation split (%d training, %d validation vectors)"
                         % (len(train_idx), len(val_idx)))
    x_train, x_val = x_all[train_idx], x_all[val_idx]
    spans_t = torch.tensor(range_max - range_min, dtype=torch.float32)
    if corruption is None:
        corruption = denoising_amplitude(range_min, range_max)
        log("denoising: corruptions up to %.2f m (%.2f of the median range span, %.2f m)"
            % (corruption, DENOISE_SPAN_FRACTION, corruption / DENOISE_SPAN_FRACTION))
    log("training data: %d vectors from %d bags (%d training, %d validation in %d blocks of %.0f s), %d anchors"
        % (len(x_all), len(bag_paths), len(train_idx), len(val_idx), len(val_intervals), VALIDATION_BLOCK,
           len(anchor_ids)))

    grid_results = []
    if grid_search:
        combos = list(itertools.product(PAPER_GRID["e1"], PAPER_GRID["e2"], PAPER_GRID["batch"], PAPER_GRID["lr"]))
        with tqdm(total=len(combos) * epochs, desc="grid search", unit="epoch") as bar:
            for c_e1, c_e2, c_batch, c_lr in combos:
                _, hist = _train(x_train, x_val, c_e1, c_e2, c_batch, c_lr, epochs, seed, bar, spans_t, corruption,
                                 corruption_fraction)
                grid_results.append({"e1": c_e1, "e2": c_e2, "batch": c_batch, "lr": c_lr, "val_loss": hist[-1][1]})
        best = min(grid_results, key=lambda r: r["val_loss"])
        e1, e2, batch, lr = best["e1"], best["e2"], best["batch"], best["lr"]
        log("grid search: best E1=D1=%d E2=%d batch=%d lr=%g (validation MSE %.3e)" % (e1, e2, batch, lr, best["val_loss"]))

    with tqdm(total=epochs, desc="training", unit="epoch") as bar:
        model, history = _train(x_train, x_val, e1, e2, batch, lr, epochs, seed, bar, spans_t, corruption,
                                corruption_fraction)
    model.eval()

    with torch.no_grad():
        recon = model(x_all).numpy()
    scores = np.abs(recon - x_all.numpy())
    if heard is not None:
        scores = np.where(heard, scores, np.nan)  # a filled input's score is no range's
    percentiles = {"p%d" % p: float(np.nanpercentile(scores, p)) for p in (50, 90, 95, 99)}
    percentiles["mean"] = float(np.nanmean(scores))
    percentiles["per_anchor_p95"] = [float(v) for v in np.nanpercentile(scores, 95, axis=0)]

    bias = fit_bias(scores, ranges - truth) if np.isfinite(truth).any() else None

    os.makedirs(os.path.dirname(os.path.abspath(output)) or ".", exist_ok=True)
    export_onnx(model, output)
    worst = check_onnx_with_opencv(output, model, x_val)
    if not worst <= ONNX_TOLERANCE:
        raise RuntimeError("%s: OpenCV dnn differs from PyTorch by %.2e (> %.0e) on the validation samples"
                           % (output, worst, ONNX_TOLERANCE))
    sidecar_path = os.path.splitext(output)[0] + ".yaml"
    loss_png = os.path.splitext(output)[0] + "_loss.png"
    training = {
        "bags": [os.path.basename(p) for p, _, _ in per_bag],
        "samples": int(len(x_all)), "training_samples": int(len(train_idx)), "validation_samples": int(len(val_idx)),
        "architecture": [len(anchor_ids), e1, e2, e1, len(anchor_ids)],
        "epochs": epochs, "batch": batch, "lr": lr, "seed": seed, "normalization": normalization,
        "denoising_max_error_m": corruption, "denoising_fraction": corruption_fraction if corruption > 0 else 0.0,
        "final_training_mse": float(history[-1][0]), "final_validation_mse": float(history[-1][1]),
        "opencv_max_abs_diff": worst, "torch_version": str(torch.__version__),
    }
    if heard is not None:  # a site whose anchors are heard locally: each anchor's share of the samples
        training["heard_share"] = {str(a): float(v) for a, v in zip(anchor_ids, heard.mean(axis=0))}
    extra = {"training": training, "score_percentiles": percentiles}
    if bias is not None:
        extra["bias_fit"] = {"m": bias[0], "q": bias[1], "per_anchor": [{"m": m, "q": q} for m, q in bias[2]]}
    if grid_results:
        extra["grid_search"] = grid_results
    write_sidecar(sidecar_path, anchor_ids, range_min, range_max, extra)
    if calibrate:
        # Replays the bags through the C++ filter with the model just written.
        from . import calibration

        extra["calibration"] = calibration.calibrate(
            bag_paths, cfg, output, anchor_ids, np.asarray(anchor_positions, float), tag_height,
            np.asarray(range_max) - np.asarray(range_min), use_ground_truth=use_ground_truth,
            slope_bags=slope_bags, held_out=val_intervals, log=log)
        write_sidecar(sidecar_path, anchor_ids, range_min, range_max, extra)
    save_loss_curve(loss_png, history, "autoencoder %s" % os.path.basename(output))
    log("exported %s (OpenCV dnn matches PyTorch to %.1e), sidecar %s, loss curve %s"
        % (output, worst, sidecar_path, loss_png))
    log("novelty scores on the training data: mean %.4f, p50 %.4f, p95 %.4f, p99 %.4f"
        % (percentiles["mean"], percentiles["p50"], percentiles["p95"], percentiles["p99"]))
    if bias is not None:
        log("paper-style bias fit on ground truth, for reference (paper: m = 0.885, q = 0.115 m): m = %.3f, q = %.3f m;"
            " not used: the calibration above replaces it" % bias[:2])
    return {"sidecar": sidecar_path, "calibration": extra.get("calibration"), "loss_png": loss_png, "history": history, "bias_fit": bias,
            "percentiles": percentiles, "opencv_max_abs_diff": worst, "model": model}
