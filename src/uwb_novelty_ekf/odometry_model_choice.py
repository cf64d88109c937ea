"""The range error model without ground truth, judged a second time by the wheels (issue
32, item 2): each candidate the self-calibration fitted (self_calibration.py) replayed
in the odometry-aided static filter over the training runs, and scored by the spread of
that filter's one-step innovations (each range against the prediction from everything
before it), per contiguous stretch of each run.

Why a second judge: the self-calibration's own (blocked cross-validation over time)
keeps a candidate's parameters on the held-out stretch but solves the path there anew,
and a free path bends to whatever a wrong model does to the ranges where that looks like
a path. On a compact array seen from outside, a relative offset between its masts is a
turn of the bearing that changes with the bearing; a free path takes it, so the error
field's mean over the places the runs went makes relative offsets win the time folds
(measured on the persistent_errors compact array: per-anchor offsets of -0.13 to +0.13 m
against true ones of 0.05-0.15 m, 0.0778 m held out against 0.0840 m for one common
offset; the filter 2.9x less accurate with them). Wheel odometry is a rigid path over
seconds: a filter that follows it cannot bend to the wrong offsets, and pays for them in
its innovations (there: 0.130 m with the per-anchor offsets, 0.121 m with one common
offset). The one-step innovations are out of sample for the path (the prediction has not
seen the range), not for the model's few parameters, which all the ranges fitted. The
replays trust the wheels as the core's default odometry noise does: the more noise, the
more the filter follows the ranges as a free path would (measured there by the reviews:
one common offset against the per-anchor offsets 0.123 / 0.127 m at x4 of the defaults,
0.125 / 0.126 m at x16, and at x56, the ground-truth calibration's noise for that vehicle,
0.129 / 0.127 m: the order flips, though within MIN_IMPROVEMENT, so the rule still takes
the common offset there).

What the wheels cannot judge: what they do not measure. A common offset of every range
on a compact array is the robot further out along the same bearing (held at 0 by the
self-calibration either way); a common scale competes with the odometry's own distance
scale, which differs from run to run. And a filter that trusts the ranges more than the
wheels follows the ranges as a free path would: with the constant-velocity model instead
of the odometry the same innovations preferred the wrong per-anchor affine model there.

The rule: a term is kept only when both judges keep it, i.e. the candidate with the terms
the time folds' choice and this judge's share (range_error_model.shared_terms: per-anchor
offsets and one common scale share one common offset); this judge's choice is
range_error_model.one_standard_error_choice over the runs' stretches (paired: the same
stretches, by the bag's own range stamps, for every candidate). Without odometry in every
training bag, or with fewer than two stretches every candidate was scored on, the time
folds' choice stands. The replays carry the range variance the
calibration found for the time folds' choice (every candidate the same) and the core's
odometry noise (without ground truth nothing calibrates it). Cost: one replay per
candidate and bag (about 0.2 s each).
"""
import os

import numpy as np

from . import bag_io, evaluation, noise_calibration, range_error_model

MIN_STRETCH_RANGES = 20  # a stretch's robust sd needs this many innovations


def innovation_spreads(bags, cfg_path, offsets, scales, variance, work, tag):
    """The odometry-aided static filter with the range model (offsets, scales) and range
    variance over `bags`: the robust sd (MAD) of its one-step innovations in each
    contiguous stretch of each bag (range_error_model.folds_of over the bag's range
    stamps, the same for every model), {(bag index, stretch): sd} for the stretches with
    at least MIN_STRETCH_RANGES innovations."""
    overrides = dict(noise_calibration.range_model_overrides(
        {"static_variance": variance, "anchor_bias": offsets, "anchor_scale": scales, "range_error_sigma": 0.0,
         "range_error_time_constant": 0.0}), motion_model="odometry", range_model_uncertainty="[]")
    spreads = {}
    for i, bag in enumerate(bags):
        _, ranges_csv, _ = evaluation.run_replay_bag(bag, cfg_path, "static", overrides,
                                                     os.path.join(work, "wheels_%s_%d" % (tag, i)), novelty=True)
        rows = evaluation.read_ranges(ranges_csv)
        folds = range_error_model.folds_of(np.zeros(len(rows["stamp"]), int), rows["stamp"])
        for f in np.unique(folds):
            e = rows["innovation"][(folds == f) & np.isfinite(rows["innovation"])]
            if len(e) >= MIN_STRETCH_RANGES:
                spreads[(i, int(f))] = range_error_model.robust_sigma(e)
    return spreads


def choose(bags, cfg_path, model, variance, work, log):
    """The range error model's choice with the wheels' judge (module docstring): (the name
    of a candidate in model["fits"], self_calibration.calibrate's result, or model["choice"]
    when the bags cannot say; the judge's report for the sidecar, {} when it did not run)."""
    if not all(bag_io.has_topic(b, "/odom") for b in bags):
        log("range error model, the wheels' judge: not run (not every training bag has /odom): the time folds' choice")
        return model["choice"], {}
    spreads = {c: innovation_spreads(bags, cfg_path, model["fits"][c]["offsets"], model["fits"][c]["scales"],
                                     variance, work, c) for c in range_error_model.CANDIDATES if c in model["fits"]}
    common = sorted(set.intersection(*(set(v) for v in spreads.values()))) if spreads else []
    if len(common) < 2:
        log("range error model, the wheels' judge: fewer than two stretches every candidate was scored on: the time "
            "folds' choice")
        return model["choice"], {}
    table = {c: {"scores": [v[k] for k in common]} for c, v in spreads.items()}
    for entry in table.values():
        entry["held_out_rms"] = float(np.mean(entry["scores"]))
    judged = [c for c in range_error_model.CANDIDATES if c in table]
    wheels = range_error_model.one_standard_error_choice(table, judged)
    # Always fitted: one of the two, or one common offset, which no scale refusal touches.
    choice = range_error_model.shared_terms(model["choice"], wheels)
    log("range error model, the wheels' judge (the odometry-aided static filter's one-step innovations, robust sd over "
        "%d stretches): %s -> %s; the time folds chose %s -> %s%s"
        % (len(common), ", ".join("%s %.4f m" % (c, table[c]["held_out_rms"]) for c in judged), wheels,
           model["choice"], choice,
           "" if choice == model["choice"] else " (the terms both judges keep: a term is kept only when both keep it)"))
    return choice, {"wheels_innovation_sd_per_candidate": {c: table[c]["held_out_rms"] for c in judged},
                    "wheels_choice": wheels, "time_folds_choice": model["choice"]}
