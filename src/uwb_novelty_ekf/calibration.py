"""Site calibration from nominal data: everything the paper hand-set for its lab.

train_autoencoder calls calibrate() after exporting the model. It replays the training
bags through the C++ filter (replay_bag, the same pipeline as the nodelet) and derives:

- the score scale (score_nominal, score_saturation) from the distribution of the novelty
  scores the filter computes on the site's own nominal ranges;
- each anchor's range error model, range = (1 + anchor_scale) x distance + anchor_bias,
  chosen among a common offset, per-anchor offsets, a common affine model and per-anchor
  affine models by blocked cross-validation over time (range_error_model.py), and the
  nominal range variance (variance_min, = static_variance; variance_max = VARIANCE_RANGE
  x variance_min, the paper's ratio 0.1 / 0.001) from the residuals the model leaves:
  against the ground truth when every bag has it, otherwise by self-calibration, the
  robot's path and the model solved together from the ranges (self_calibration.py), the
  noise then from each anchor's out-of-sample residuals against the path of the other
  anchors (held_out_anchors.py: the solved path absorbs the errors it should measure);
  with wheel odometry in every bag the choice is judged a second time by the
  odometry-aided filter's innovations, and a freer model kept only when both judges keep
  it (odometry_model_choice.py: a free path also bends to a wrong model);
- the variance is inflated for the residuals' correlation in time (a filter averages its
  ranges as if they were independent; multipath errors are not), measured as the variance
  of block means over CORRELATION_WINDOW seconds;
- the range error states (range_error_sigma, range_error_time_constant:
  range_error_states.py, from the residuals' autocovariance, judged on held-out stretches;
  without ground truth from the out-of-sample residuals); when they are modelled the
  variance is their white part instead, not inflated (the states carry the correlated
  part), and variance_max = VARIANCE_RANGE x (white^2 + sigma^2);
- the constant-velocity model's process noise and the odometry model's noise, with ground
  truth only: noise_calibration.py (the honesty rule on the training runs);
- the novelty bias slope, only when the data support it: a fit on bags with NLoS ranges
  and ground truth (--slope-bag), with a positive and plausible slope; otherwise zero
  (no novelty bias: the paper's 0.885 m per unit was fitted in its lab for its
  normalisation and does not transfer; nominal data cannot show how NLoS biases ranges).

Robust statistics throughout (medians, MAD), so the few gross outliers of nominal data
do not set the site's noise.
"""
import os
import tempfile

import numpy as np

from . import (bag_io, evaluation, held_out_anchors, noise_calibration, odometry_model_choice, range_error_model,
               range_error_states, self_calibration)
from .autoencoder_model import write_yaml
from .range_error_model import robust_sigma

PAPER_SLOPE = 0.885            # m per unit score (the paper's fit, in its lab and its normalisation)
UNFITTED_SLOPE = 0.0           # without evidence, no novelty bias (the paper's slope does not transfer)
NOMINAL_QUANTILE = 0.99        # score_nominal: 99 % of nominal smoothed scores get the floor variance
SATURATION_QUANTILE = 0.995    # score_saturation: of the single scores (the clip of the smoothing)
VARIANCE_RANGE = 100.0         # variance_max / variance_min (paper: 0.1 / 0.001)
CORRELATION_WINDOW = 1.0       # s, block length of the correlation inflation (~ the filter's memory)
MAX_INFLATION = 50.0
MIN_NOVEL_RANGES = 30          # a bias slope needs at least this many ranges above score_saturation


def replay(bag, config, mode, overrides, work_dir):
    """replay_bag's per-range output for one bag (evaluation.read_ranges)."""
    base = os.path.join(work_dir, "%s_%s" % (os.path.splitext(os.path.basename(bag))[0], mode))
    _, ranges_csv, _ = evaluation.run_replay_bag(bag, config, mode, overrides, base, novelty=True)
    return evaluation.read_ranges(ranges_csv)


def correlation_inflation(stamps, residuals, window=CORRELATION_WINDOW):
    """n * Var(block mean) / Var(sample) over blocks of `window` seconds: 1 for white
    residuals, larger when they are correlated over the window."""
    ok = np.isfinite(residuals)
    t, r = stamps[ok], residuals[ok] - np.median(residuals[ok])
    if len(t) < 20:
        return 1.0
    block = np.floor((t - t[0]) / window).astype(int)
    counts = np.bincount(block)
    sums = np.bincount(block, weights=r)
    full = counts >= max(2, int(0.5 * np.median(counts[counts > 0])))
    if full.sum() < 5:
        return 1.0
    means = sums[full] / counts[full]
    n = float(np.median(counts[full]))
    var = robust_sigma(r) ** 2
    return float(np.clip(n * robust_sigma(means) ** 2 / var, 1.0, MAX_INFLATION)) if var > 0 else 1.0


def _anchor_index(rows, index):
    """Each row's anchor index in the configuration's order, -1 for an unknown anchor."""
    return np.array([index.get(str(a), -1) for a in rows["anchor_id"]], dtype=int)


def _self_calibrate(bags, scored, cfg_path, index, anchor_positions, tag_height, is_nominal, work, log):
    """The range error model without ground truth (self_calibration.py); its residuals, with
    the share the path absorbed put back (m / (m - p)), go into each row as
    rows["self_residual"] (NaN for the ranges it did not use) for _residual_statistics. The
    starting path is the static filter's, uncalibrated (the configuration's defaults).
    Returns (the model, a function that puts another fitted candidate's residuals into the
    rows instead, by its name in model["fits"])."""
    parts = {"bag": [], "stamp": [], "anchor": [], "range": []}
    start_stamps, start_xy, used = {}, {}, []
    for b, (bag, rows) in enumerate(zip(bags, scored)):
        est, _, _ = evaluation.run_replay_bag(bag, cfg_path, "static", {}, os.path.join(work, "start_%d" % b))
        e = evaluation.read_estimates(est)
        start_stamps[b], start_xy[b] = e["stamp"], np.column_stack([e["x"], e["y"]])
        idx = _anchor_index(rows, index)
        sel = (idx >= 0) & np.isfinite(rows["range"]) & is_nominal(rows)
        used.append(sel)
        parts["bag"].append(np.full(sel.sum(), b))
        parts["stamp"].append(rows["stamp"][sel])
        parts["anchor"].append(idx[sel])
        parts["range"].append(rows["range"][sel])
    data = {k: np.concatenate(v) for k, v in parts.items()}
    problem = self_calibration.Problem(data["bag"], data["stamp"], data["anchor"], data["range"], anchor_positions,
                                       tag_height, start_stamps, start_xy, anchor_ids=sorted(index, key=index.get),
                                       bag_names=[os.path.basename(b) for b in bags])
    model = self_calibration.calibrate(problem, range_error_model.folds_of(data["bag"], data["stamp"]), log=log,
                                       inflation_of=correlation_inflation)
    _attach_residuals(problem, model, data, scored, used, index, log)
    return model, lambda choice: _attach_residuals(problem, model["fits"][choice], data, scored, used, index, log)


def _attach_residuals(problem, model, data, scored, used, index, log):
    """The model's in-sample and out-of-sample residuals into each row (see _self_calibrate)."""
    residuals = model["residuals"] * np.sqrt(model["dof_factor"])
    capped = []
    held_out, leverage = held_out_anchors.residuals(problem, model["offsets"], model["scales"], model["path"],
                                                    model["f_scale"], capped=capped)
    held_out = held_out_anchors.scaled(held_out, leverage)
    for b, (rows, sel) in enumerate(zip(scored, used)):
        for key, values in (("self_residual", residuals), ("held_out_residual", held_out)):
            rows[key] = np.full(len(sel), np.nan)
            rows[key][sel] = values[data["bag"] == b]
    ok = np.isfinite(held_out)
    log("out-of-sample residuals (each anchor's ranges against the path solved from the other anchors, scaled by "
        "1/sqrt(1 + h) for the path's own error; held_out_anchors.py): %d of %d ranges (%s); leverage h median %.2f"
        % (ok.sum(), len(held_out), ", ".join("%s %d %%" % (a, 100.0 * np.mean(ok[data["anchor"] == i]))
                                               for a, i in sorted(index.items(), key=lambda kv: kv[1])),
           float(np.median(leverage[ok])) if ok.any() else float("nan")))
    if capped:
        names = sorted(index, key=index.get)
        log("out-of-sample residuals: the path without %s stopped at %d evaluations, not at its tolerance (a flat "
            "valley: the anchors left determine it weakly there; the residuals are those of that path)"
            % (", ".join(names[a] for a in capped), held_out_anchors.SOLVE_EVALUATIONS))


def _self_calibration_noise(scored, anchor_ids, is_nominal, log):
    """Without ground truth: each anchor's sigma and correlation inflation from its
    out-of-sample residuals (held_out_anchors.py), its in-sample ones where it has fewer
    than held_out_anchors.MIN_RANGES of them; both sigmas logged, with a WARNING where they
    differ by more than 2x (the in-sample one smaller: the path absorbs the errors it
    should measure).
    Returns (sigma, inflation, the in-sample sigma) per anchor."""
    _, inside, inside_inflation = _residual_statistics(scored, "self_residual", anchor_ids, is_nominal)
    sigma, inflation = inside.copy(), inside_inflation.copy()
    fallback = set()
    for i, a in enumerate(anchor_ids):
        count = sum(int(np.sum((r["anchor_id"] == a) & np.isfinite(r["held_out_residual"]) & is_nominal(r)))
                    for r in scored)
        if count >= held_out_anchors.MIN_RANGES:
            _, s, f = _residual_statistics(scored, "held_out_residual", [a], is_nominal)
            sigma[i], inflation[i] = s[0], f[0]
        else:
            fallback.add(a)
            log("anchor %s: %d out-of-sample residuals (fewer than %d: the other anchors do not determine the path "
                "where it was heard), its in-sample sigma is used" % (a, count, held_out_anchors.MIN_RANGES))
    log("range sigma per anchor, in-sample (the solved path's residuals x sqrt(m / (m - p))) / out-of-sample: %s m"
        % ", ".join("%s %.3f / %s" % (a, i, "(in-sample)" if a in fallback else "%.3f" % o)
                    for a, i, o in zip(anchor_ids, inside, sigma)))
    absorbed = [a for a, i, o in zip(anchor_ids, inside, sigma) if a not in fallback and o > 2.0 * i]
    if absorbed:
        log("WARNING: the out-of-sample range sigma is more than twice the in-sample one for anchor(s) %s: the solved "
            "path absorbs the ranges' persistent errors (they change slowly with the robot's place and look like a "
            "path); the out-of-sample sigma is used" % ", ".join(absorbed))
    narrower = [a for a, i, o in zip(anchor_ids, inside, sigma) if a not in fallback and i > 2.0 * o]
    if narrower:
        log("WARNING: the in-sample range sigma is more than twice the out-of-sample one for anchor(s) %s: the solved "
            "path is off where only they range, or their largest errors are where the other anchors do not determine "
            "the path (left out of the out-of-sample residuals); the out-of-sample sigma is used"
            % ", ".join(narrower))
    return sigma, inflation, inside


def _residual_statistics(rows_by_bag, residual_key, anchor_ids, nominal):
    """Per anchor: median residual, robust sigma and correlation inflation of the ranges
    whose score is nominal."""
    bias, sigma, inflation = [], [], []
    for a in anchor_ids:
        res, infl_parts, weights = [], [], []
        for rows in rows_by_bag:
            sel = (rows["anchor_id"] == a) & np.isfinite(rows[residual_key]) & nominal(rows)
            if sel.sum() == 0:
                continue
            res.append(rows[residual_key][sel])
            infl_parts.append(correlation_inflation(rows["stamp"][sel], rows[residual_key][sel]))
            weights.append(sel.sum())
        if not res:
            raise ValueError("no nominal range of anchor %s in the training bags" % a)
        r = np.concatenate(res)
        bias.append(float(np.median(r)))
        sigma.append(robust_sigma(r))
        inflation.append(float(np.average(infl_parts, weights=weights)))
    return np.array(bias), np.array(sigma), np.array(inflation)


def fit_novelty_slope(scores, residuals, spans, log):
    """The bias slope from ranges of bags with novel (NLoS) ranges and ground truth, or
    None with the reason logged. Plausible: 0 < slope <= 1.5 x the anchors' median
    normalisation span (a slope of one span means the bias equals the reconstruction error
    in metres). Nominal training data cannot support a slope: its few high scores are
    noise and gross outliers, not the NLoS that the slope is for."""
    ok = np.isfinite(scores) & np.isfinite(residuals)
    if ok.sum() < MIN_NOVEL_RANGES:
        log("bias slope: only %d ranges with ground truth in the NLoS bags (need %d); keeping %.3f"
            % (ok.sum(), MIN_NOVEL_RANGES, UNFITTED_SLOPE))
        return None
    m, _ = np.polyfit(scores[ok], residuals[ok], 1)
    limit = 1.5 * float(np.median(spans))
    if not (0.0 < m <= limit):
        log("bias slope: fitted %.3f m per unit score is %s (plausible: (0, %.2f]); refused, keeping %.3f"
            % (m, "not positive" if m <= 0 else "implausibly large", limit, UNFITTED_SLOPE))
        return None
    log("bias slope: %.3f m per unit score, fitted on %d ranges of the NLoS bags" % (m, ok.sum()))
    return float(m)


def _nominal_arrays(rows_by_bag, residual_key, distance_key, index, nominal):
    """The nominal ranges of every bag as arrays: anchor index, distance (NaN without
    `distance_key`), residual, bag index, stamp, fold (range_error_model.folds_of)."""
    parts = {"anchor": [], "distance": [], "residual": [], "bag": [], "stamp": []}
    for b, rows in enumerate(rows_by_bag):
        idx = _anchor_index(rows, index)
        distance = rows[distance_key] if distance_key else np.full(len(idx), np.nan)
        sel = (idx >= 0) & np.isfinite(rows[residual_key]) & nominal(rows)
        if distance_key:
            sel &= np.isfinite(distance)
        parts["anchor"].append(idx[sel])
        parts["distance"].append(distance[sel])
        parts["residual"].append(rows[residual_key][sel])
        parts["bag"].append(np.full(sel.sum(), b))
        parts["stamp"].append(rows["stamp"][sel])
    a = {k: np.concatenate(v) for k, v in parts.items()}
    a["fold"] = range_error_model.folds_of(a["bag"], a["stamp"])
    return a


def _model_inputs(rows_by_bag, residual_key, distance_key, index, nominal):
    """The nominal ranges as range_error_model.select's arrays: anchor, distance, residual, fold."""
    a = _nominal_arrays(rows_by_bag, residual_key, distance_key, index, nominal)
    return a["anchor"], a["distance"], a["residual"], a["fold"]


def _apply_model(rows_by_bag, residual_key, distance_key, index, offsets, scales, out_key):
    """rows[out_key] = residual minus the model's prediction (NaN for unknown anchors)."""
    for rows in rows_by_bag:
        idx = _anchor_index(rows, index)
        k = np.maximum(idx, 0)
        rows[out_key] = np.where(idx >= 0, rows[residual_key] - range_error_model.predict(
            offsets, scales, k, rows[distance_key]), np.nan)


def ground_truth_residuals(rows, gt, index, anchor_positions, tag_height):
    """Raw range minus the distance from the ground truth's tag position, per row (and the
    anchor index; rows["distance"] gets the distance)."""
    xy = bag_io.interpolate_ground_truth(gt, rows["stamp"])
    idx = _anchor_index(rows, index)
    tag = np.column_stack([xy, np.full(len(xy), tag_height)])
    dist = np.linalg.norm(tag - anchor_positions[np.maximum(idx, 0)], axis=1)
    rows["distance"] = np.where(idx >= 0, dist, np.nan)
    return np.where(idx >= 0, rows["range"] - dist, np.nan), idx


def calibrate(bags, config, model_path, anchor_ids, anchor_positions, tag_height, spans,
              use_ground_truth=True, slope_bags=(), held_out=(), log=print):
    """Returns the sidecar's `calibration` mapping (see the module docstring)."""
    work = tempfile.mkdtemp(prefix="uwb_calibration_")
    cfg = dict(config)
    cfg["model"] = os.path.abspath(model_path)
    for key in ("anchor_bias", "paper_defaults"):
        cfg.pop(key, None)
    cfg_path = os.path.join(work, "config.yaml")
    write_yaml(cfg_path, cfg)
    anchor_ids = [str(a) for a in anchor_ids]
    index = {a: i for i, a in enumerate(anchor_ids)}

    # 1. The score scale, from the scores the filter itself computes on nominal ranges the
    # network was not trained on (the held-out validation blocks): scores on training
    # samples are lower than on new runs, and the scale would then flag nominal ranges.
    def held_out_mask(bag_index, stamps):
        m = np.zeros(len(stamps), bool)
        for b, t0, t1 in held_out:
            if b == bag_index:
                m |= (stamps >= t0) & (stamps < t1)
        return m if m.sum() >= 50 else np.ones(len(stamps), bool)

    smoothing = float(config.get("score_smoothing", evaluation.core_parameters()["score_smoothing"]["default"]))
    plain = [replay(b, cfg_path, "novelty_full", {"paper_defaults": "true"}, work) for b in bags]
    single = np.concatenate([r["score"][held_out_mask(i, r["stamp"])] for i, r in enumerate(plain)])
    single = single[np.isfinite(single)]
    score_saturation = float(np.quantile(single, SATURATION_QUANTILE))
    # The maps read each anchor's smoothed score, clipped at score_saturation: its scale.
    scored = [replay(b, cfg_path, "novelty_full",
                     {"paper_defaults": "true", "score_nominal": "0", "score_smoothing": str(smoothing),
                      "score_saturation": "%.8f" % score_saturation}, work) for b in bags]  # in this order: each
    # override is validated on its own (score_nominal < score_saturation)
    effective = np.concatenate([r["effective_score"][held_out_mask(i, r["stamp"])] for i, r in enumerate(scored)])
    effective = effective[np.isfinite(effective)]
    score_nominal = float(min(np.quantile(effective, NOMINAL_QUANTILE), score_saturation / 1.5))
    log("score scale (held-out nominal ranges, %d): single scores p50 %.4f p99 %.4f; smoothed (%.1f s) p50 %.4f "
        "p%g %.4f -> score_nominal %.4f, score_saturation %.4f (single p%g)"
        % (len(single), np.median(single), np.quantile(single, 0.99), smoothing, np.median(effective),
           100 * NOMINAL_QUANTILE, np.quantile(effective, NOMINAL_QUANTILE), score_nominal, score_saturation,
           100 * SATURATION_QUANTILE))
    for r in scored:
        r["score"] = r["effective_score"]
    is_nominal = lambda rows: np.isfinite(rows["score"]) & (rows["score"] <= score_saturation)

    # 2. The range error model and the noise: against the ground truth, or self-calibrated.
    gts = [bag_io.read_ground_truth(b) for b in bags]
    wheels = {}  # the wheels' judge of the model choice, without ground truth (odometry_model_choice.py)
    if use_ground_truth and all(len(g) >= 2 for g in gts):
        source = "ground_truth"
        for rows, gt in zip(scored, gts):
            rows["residual"], _ = ground_truth_residuals(rows, gt, index, anchor_positions, tag_height)
        _, _, inflation = _residual_statistics(scored, "residual", anchor_ids, is_nominal)
        model = range_error_model.select(*_model_inputs(scored, "residual", "distance", index, is_nominal),
                                         len(anchor_ids), inflation=float(np.median(inflation)), log=log)
        bias, scale = model["offsets"], model["scales"]
        _apply_model(scored, "residual", "distance", index, bias, scale, "model_residual")
        _, sigma, inflation = _residual_statistics(scored, "model_residual", anchor_ids, is_nominal)
        a = _nominal_arrays(scored, "model_residual", "distance", index, is_nominal)
        states = range_error_states.calibrate(a["bag"], a["anchor"], a["stamp"], a["residual"], a["fold"],
                                              len(anchor_ids), log=log)
    else:
        source = "self_calibration"
        log("residuals: %s; calibrating by self-calibration (the path and the range error model solved together "
            "from the ranges alone)"
            % ("ground truth not used (--no-ground-truth)" if not use_ground_truth else "no ground truth in every bag"))
        model, switch_to = _self_calibrate(bags, scored, cfg_path, index, anchor_positions, tag_height, is_nominal,
                                           work, log)
        sigma, inflation, in_sample_sigma = _self_calibration_noise(scored, anchor_ids, is_nominal, log)
        choice, wheels = odometry_model_choice.choose(bags, cfg_path, model,
                                                      float(np.median(sigma ** 2) * np.median(inflation)), work, log)
        if choice != model["choice"]:  # the noise, the states and the report from the model in force
            switch_to(choice)
            model = dict(model["fits"][choice], candidates=model["candidates"])
            sigma, inflation, in_sample_sigma = _self_calibration_noise(scored, anchor_ids, is_nominal, log)
        bias, scale = model["offsets"], model["scales"]
        a = _nominal_arrays(scored, "held_out_residual", None, index, is_nominal)
        states = range_error_states.calibrate(a["bag"], a["anchor"], a["stamp"], a["residual"], a["fold"],
                                              len(anchor_ids), log=log, source=range_error_states.HELD_OUT_SOURCE)
    slope = None
    if slope_bags:
        scores_nlos, residuals_nlos = [], []
        for b in slope_bags:
            gt = bag_io.read_ground_truth(b)
            if len(gt) < 2:
                log("bias slope: %s has no ground truth, skipped" % b)
                continue
            rows = replay(b, cfg_path, "novelty_full", {"paper_defaults": "true"}, work)
            rows["residual"], _ = ground_truth_residuals(rows, gt, index, anchor_positions, tag_height)
            _apply_model([rows], "residual", "distance", index, bias, scale, "model_residual")
            scores_nlos.append(rows["score"])
            residuals_nlos.append(rows["model_residual"])
        if scores_nlos:
            slope = fit_novelty_slope(np.concatenate(scores_nlos), np.concatenate(residuals_nlos), spans, log)
    else:
        log("bias slope: not fitted (no --slope-bag with NLoS ranges and ground truth: nominal training data "
            "cannot show how novel ranges are biased); %.3f, no novelty bias (the paper's %.3f was fitted in its "
            "lab, for its normalisation)" % (UNFITTED_SLOPE, PAPER_SLOPE))
    slope = UNFITTED_SLOPE if slope is None else slope

    # Nominal ranges' share of the slope term is part of each anchor's constant bias.
    median_score = np.array([np.median(np.concatenate([r["score"][(r["anchor_id"] == a) & is_nominal(r)]
                                                       for r in scored])) for a in anchor_ids])
    anchor_bias = bias - slope * median_score
    inflation_all = float(np.median(inflation))
    variance_min = float(np.median(sigma ** 2)) * inflation_all
    # Without the states the range variance is the whole error's, inflated for its correlation;
    # with them its white part (the states carry the rest), and variance_max is the paper's
    # ratio to a nominal range's whole error variance (its white part and its state's prior).
    without_states = {"variance_min": variance_min, "variance_max": VARIANCE_RANGE * variance_min,
                      "static_variance": variance_min}
    modelled = bool(states and states["modelled"])
    variances = dict(without_states)
    if modelled:
        white = states["white_sigma"] ** 2
        variances = {"variance_min": white, "variance_max": VARIANCE_RANGE * (white + states["sigma"] ** 2),
                     "static_variance": white}
    calibration = {
        "source": source,
        "score_nominal": score_nominal,
        "score_saturation": score_saturation,
        **variances,
        "range_error_sigma": states["sigma"] if modelled else 0.0,
        "range_error_time_constant": states["time_constant"] if modelled else 0.0,
        "bias_slope": slope,
        "bias_offset": 0.0,
        "anchor_bias": [float(v) for v in anchor_bias],
        "report": {
            "range_error_model": {"choice": model["choice"], "held_out_rms_per_candidate": {
                c: v["held_out_rms"] for c, v in model["candidates"].items()}, **wheels},
            "range_sigma_per_anchor": [float(v) for v in sigma],
            "correlation_inflation_per_anchor": [float(v) for v in inflation],
            "correlation_inflation": inflation_all,
            "held_out_nominal_ranges": int(len(single)),
            "range_error_states": _states_report(states, without_states),
        },
    }
    if source == "self_calibration":  # what the out-of-sample sigma replaced (issue 32)
        calibration["report"]["range_sigma_in_sample_per_anchor"] = [float(v) for v in in_sample_sigma]
    if np.any(scale != 0.0):
        calibration["anchor_scale"] = [float(v) for v in scale]
    uncertainty = np.asarray(model.get("uncertainty", np.zeros((0, 2 * len(anchor_ids)))))
    if len(uncertainty):
        # What the ranges alone could not tell (self_calibration.held_combinations), held at 0
        # and given to the reported covariance: the estimates do not contain it.
        calibration["range_model_uncertainty"] = [float(v) for v in uncertainty.ravel()]
        log("WARNING: %d combination(s) of the range error model cannot be told from the ranges alone here (the "
            "largest: offsets [%s] m, scales [%s] per standard error), held at 0: the positions carry that unknown "
            "error, and the reported covariance holds it (range_model_uncertainty). Typical of anchors close "
            "together as seen from the robot (their common offset moves the position along the line to them); "
            "calibrating with ground truth, even one run, determines it"
            % (len(uncertainty), ", ".join("%.3f" % v for v in uncertainty[0][:len(anchor_ids)]),
               ", ".join("%.4f" % v for v in uncertainty[0][len(anchor_ids):])))
    if use_ground_truth:
        noises, before, keep = noise_calibration.calibrate_noises(bags, gts, cfg_path, calibration, work, log,
                                                                  without_states if modelled else None)
        if not keep:  # the states made no noise honest: the calibration without them
            calibration.update(without_states, range_error_sigma=0.0, range_error_time_constant=0.0)
            calibration["report"]["range_error_states"].update(
                choice="not modelled", why="fitted (below) but no process noise was honest with them in every "
                "stretch of the training runs, and one was without them", variances_without_the_states=without_states)
            noises, modelled = before, False
        calibration.update(noises)
        if before is not None:
            calibration["report"]["range_error_states"]["noises_without_the_states"] = before
    else:
        log("accel_noise_density and odometry noise: not calibrated (--no-ground-truth): the core's defaults")
    log("calibrated from %s: range error model %s, anchor_bias [%s] m, anchor_scale [%s]; range sigma [%s] m, "
        "correlation inflation x%.1f -> %s"
        % (source.replace("_", " "), model["choice"], ", ".join("%.3f" % v for v in anchor_bias),
           ", ".join("%.4f" % v for v in scale), ", ".join("%.3f" % v for v in sigma), inflation_all,
           "variance_min = static_variance %.5f m^2, variance_max %.4f m^2; range error states not modelled" % (
               variance_min, VARIANCE_RANGE * variance_min) if not modelled else
           "range error states range_error_sigma %.4f m, range_error_time_constant %.2f s; variance_min = "
           "static_variance %.5f m^2 (their white part; %.5f without the states), variance_max %.4f m^2" % (
               calibration["range_error_sigma"], calibration["range_error_time_constant"],
               calibration["variance_min"], variance_min, calibration["variance_max"])))
    return calibration


def _states_report(states, without_states):
    """The sidecar report's range_error_states: the choice and why, the fit, and the
    variances the range would have had without the states."""
    report = {"choice": "modelled" if states["modelled"] else "not modelled", "why": states["why"]}
    report.update({k: states[k] for k in ("sigma", "time_constant", "white_sigma", "total_sigma", "sigma_per_anchor",
                                          "held_out_one_step_rms")})
    if states["modelled"]:
        report["variances_without_the_states"] = without_states
    return report
