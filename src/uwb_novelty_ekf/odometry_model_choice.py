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
against true ones within 0.05 m of each other, 0.0778 m held out against 0.0840 m for
one common offset; the filter 2.9x less accurate with them). Wheel odometry is a rigid
path over seconds: a filter that follows it cannot bend to the wrong offsets, and pays
for them in its innovations (there: 0.131 m with the per-anchor offsets, 0.121 m with one
common offset). The one-step innovations are out of sample for the path (the prediction
has not seen the range), not for the model's few parameters, which all the ranges fitted.

What the wheels cannot judge: what they do not measure. A common offset of every range
on a compact array is the robot further out along the same bearing (held at 0 by the
self-calibration either way); a common scale competes with the odometry's own distance
scale, which differs from run to run. And a filter that trusts the ranges more than the
wheels follows the ranges as a free path would: with the constant-velocity model instead
of the odometry the same innovations preferred the wrong per-anchor affine model there.

The rule: a freer candidate is kept only when both judges keep it, i.e. the simpler (in
range_error_model.CANDIDATES' order) of the time folds' choice and this judge's, which is
range_error_model.one_standard_error_choice over the runs' stretches (paired: the same
stretches for every candidate). Without odometry in every training bag, or with fewer than
two stretches, the time folds' choice stands. The replays carry the range variance the
calibration found for the time folds' choice (every candidate the same) and the core's
odometry noise (without ground truth nothing calibrates it). Cost: one replay per
candidate and bag (about 0.2 s each).
"""
import os

import numpy as np

from . import bag_io, evaluation, range_error_model

MAD_TO_SIGMA = 1.4826


def _yaml_list(values):
    return "[" + ",".join("%.8g" % v for v in values) + "]"


def innovation_spreads(bags, cfg_path, offsets, scales, variance, work, tag):
    """The odometry-aided static filter with the range model (offsets, scales) and range
    variance over `bags`: the robust sd (MAD) of its one-step innovations in each
    contiguous stretch of each bag (range_error_model.folds_of), as a list."""
    overrides = {"motion_model": "odometry", "anchor_bias": _yaml_list(offsets), "anchor_scale": _yaml_list(scales),
                 "static_variance": "%.8g" % variance, "range_error_sigma": "0", "range_error_time_constant": "0",
                 "range_model_uncertainty": "[]"}
    spreads = []
    for i, bag in enumerate(bags):
        _, ranges_csv, _ = evaluation.run_replay_bag(bag, cfg_path, "static", overrides,
                                                     os.path.join(work, "wheels_%s_%d" % (tag, i)), novelty=True)
        rows = evaluation.read_ranges(ranges_csv)
        ok = np.isfinite(rows["innovation"])
        innovation, stamps = rows["innovation"][ok], rows["stamp"][ok]
        folds = range_error_model.folds_of(np.zeros(len(stamps), int), stamps)
        for f in np.unique(folds):
            e = innovation[folds == f]
            if len(e) >= 20:
                spreads.append(float(MAD_TO_SIGMA * np.median(np.abs(e - np.median(e)))))
    return spreads


def choose(bags, cfg_path, model, variance, work, log):
    """The range error model's choice with the wheels' judge (module docstring): the name
    of a candidate in model["fits"] (self_calibration.calibrate's result), model["choice"]
    when the bags cannot say."""
    if not all(bag_io.has_topic(b, "/odom") for b in bags):
        log("range error model, the wheels' judge: not run (not every training bag has /odom): the time folds' choice")
        return model["choice"]
    table = {}
    for name in range_error_model.CANDIDATES:
        fit = model["fits"].get(name)
        scores = innovation_spreads(bags, cfg_path, fit["offsets"], fit["scales"], variance, work, name) if fit else []
        table[name] = {"held_out_rms": float(np.mean(scores)) if len(scores) >= 2 else None, "scores": scores}
    judged = [c for c in range_error_model.CANDIDATES if table[c]["held_out_rms"] is not None]
    if not judged or any(len(table[c]["scores"]) != len(table[judged[0]]["scores"]) for c in judged):
        log("range error model, the wheels' judge: too few stretches to compare the candidates: the time folds' choice")
        return model["choice"]
    wheels = range_error_model.one_standard_error_choice(table, judged)
    order = range_error_model.CANDIDATES
    choice = min(model["choice"], wheels, key=order.index)
    log("range error model, the wheels' judge (the odometry-aided static filter's one-step innovations, robust sd over "
        "%d stretches): %s -> %s; the time folds chose %s -> %s%s"
        % (len(table[judged[0]]["scores"]),
           ", ".join("%s %.4f m" % (c, table[c]["held_out_rms"]) for c in judged), wheels, model["choice"], choice,
           "" if choice == model["choice"] else " (the simpler of the two: the freer model's terms are kept only "
           "when both judges keep them)"))
    return choice
