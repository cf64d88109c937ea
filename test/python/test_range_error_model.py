"""The range error model's candidates and their choice by blocked cross-validation, with
ground truth (range_error_model) and without (self_calibration: the path solved with the
model), on synthetic ranges whose true model is known."""
import os

import numpy as np
import pytest

from uwb_novelty_ekf import range_error_model, self_calibration

ANCHORS = np.array([[-4.0, -4.0, 2.5], [64.0, -4.0, 3.2], [64.0, 64.0, 2.0], [-4.0, 64.0, 2.8]])
TAG_HEIGHT = 1.2


def _site(scales, offsets, sigma=0.3, seconds=240.0, rate=5.0, seed=1, extent=60.0):
    """A tag wandering over the site (two sine paths), every anchor ranging each epoch."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, seconds, 1.0 / rate)
    xy = np.column_stack([extent * (0.5 + 0.45 * np.sin(0.031 * t)), extent * (0.5 + 0.45 * np.sin(0.047 * t + 1.0))])
    stamp, anchor, distance = np.repeat(t, 4), np.tile(np.arange(4), len(t)), []
    tag = np.column_stack([np.repeat(xy, 4, axis=0), np.full(len(stamp), TAG_HEIGHT)])
    distance = np.linalg.norm(tag - ANCHORS[anchor], axis=1)
    rng_ = (1.0 + np.asarray(scales)[anchor]) * distance + np.asarray(offsets)[anchor] + rng.normal(0, sigma, len(stamp))
    return t, xy, stamp, anchor, distance, rng_


def test_with_ground_truth_a_scale_error_is_found_and_chosen():
    scales, offsets = [0.07, 0.03, 0.08, 0.05], [0.3, -0.2, 0.5, 0.1]
    _, _, stamp, anchor, distance, rng = _site(scales, offsets)
    fold = range_error_model.folds_of(np.zeros(len(stamp), int), stamp)
    out = range_error_model.select(anchor, distance, rng - distance, fold, 4, log=lambda *_: None)
    assert out["choice"] == "per_anchor_affine"
    assert np.allclose(out["scales"], scales, atol=0.005)
    assert np.allclose(out["offsets"], offsets, atol=0.2)
    held = {c: v["held_out_rms"] for c, v in out["candidates"].items()}
    assert held["per_anchor_affine"] < 0.5 * held["per_anchor_offset"]


def test_without_a_scale_error_the_offsets_are_chosen_and_equal_the_medians():
    offsets = [0.3, -0.2, 0.5, 0.1]
    _, _, stamp, anchor, distance, rng = _site([0.0] * 4, offsets, seed=2)
    fold = range_error_model.folds_of(np.zeros(len(stamp), int), stamp)
    out = range_error_model.select(anchor, distance, rng - distance, fold, 4, log=lambda *_: None)
    assert out["choice"] == "per_anchor_offset"
    assert np.all(out["scales"] == 0.0)
    for a in range(4):
        assert out["offsets"][a] == np.median((rng - distance)[anchor == a])


def test_a_scale_the_distances_cannot_support_is_refused():
    # The tag stays within a metre: distances barely vary, a scale cannot be told from an offset.
    t = np.arange(0.0, 60.0, 0.2)
    xy = np.column_stack([30.0 + 0.5 * np.sin(t), 30.0 + 0.5 * np.cos(t)])
    stamp, anchor = np.repeat(t, 4), np.tile(np.arange(4), len(t))
    tag = np.column_stack([np.repeat(xy, 4, axis=0), np.full(len(stamp), TAG_HEIGHT)])
    distance = np.linalg.norm(tag - ANCHORS[anchor], axis=1)
    residual = 0.05 * distance + np.random.default_rng(3).normal(0, 0.3, len(stamp))
    fold = range_error_model.folds_of(np.zeros(len(stamp), int), stamp)
    out = range_error_model.select(anchor, distance, residual, fold, 4, log=lambda *_: None)
    assert "span too little" in out["candidates"]["per_anchor_affine"]["refused"]
    assert out["choice"] != "per_anchor_affine"


def test_without_ground_truth_the_self_calibration_recovers_the_scales():
    scales, offsets = [0.07, 0.03, 0.08, 0.05], [0.3, -0.2, 0.5, 0.1]
    t, xy, stamp, anchor, _, rng = _site(scales, offsets, seconds=180.0)
    # The starting path: the truth 3 m off in a random direction per epoch (a filter's
    # estimate through mis-modelled ranges is metres off on this site).
    start = xy + np.random.default_rng(4).normal(0.0, 3.0, xy.shape)
    problem = self_calibration.Problem(np.zeros(len(stamp), int), stamp, anchor, rng, ANCHORS, TAG_HEIGHT,
                                       {0: t}, {0: start})
    out = self_calibration.calibrate(problem, range_error_model.folds_of(np.zeros(len(stamp), int), stamp),
                                     log=lambda *_: None)
    assert out["choice"] == "per_anchor_affine"
    assert np.allclose(out["scales"], scales, atol=0.006)   # the common scale too (5.75 %)
    assert np.allclose(out["offsets"], offsets, atol=0.3)
    # The path absorbs two of four ranges per epoch: the noise comes back with the dof factor.
    sigma = range_error_model.robust_sigma(out["residuals"]) * np.sqrt(out["dof_factor"])
    assert sigma == pytest.approx(0.3, rel=0.2)
    assert np.sqrt(np.mean(np.sum((out["path"][:len(xy)] - xy) ** 2, axis=1))) < 0.5


def test_the_one_standard_error_rule_takes_the_fewest_parameters_first():
    # Per-anchor offsets (one per anchor) and one common affine model (two parameters) do
    # not nest: both within one standard error of the best (or 5 % of it), the
    # two-parameter one is taken, whatever order the candidates are listed in.
    scores = {"common_offset": [0.30, 0.32, 0.31], "per_anchor_offset": [0.205, 0.215, 0.21],
              "common_affine": [0.21, 0.20, 0.215], "per_anchor_affine": [0.20, 0.21, 0.205]}
    table = {c: {"scores": v, "held_out_rms": float(np.mean(v))} for c, v in scores.items()}
    assert range_error_model.one_standard_error_choice(table, range_error_model.CANDIDATES) == "common_affine"
    assert range_error_model.one_standard_error_choice(table, ["per_anchor_affine", "per_anchor_offset",
                                                               "common_affine"]) == "common_affine"
    table["common_affine"]["held_out_rms"] = None  # refused: the per-anchor offsets are next
    assert range_error_model.one_standard_error_choice(table, range_error_model.CANDIDATES) == "per_anchor_offset"
    assert sorted(range_error_model.CANDIDATES, key=range_error_model.parameter_order) == [
        "common_offset", "common_affine", "per_anchor_offset", "per_anchor_affine"]


def test_the_odometry_noise_scale_must_be_honest_overall_and_in_the_worst_stretch():
    from uwb_novelty_ekf import noise_calibration
    # (scale, inside overall, inside in the worst stretch, rms): the 60 m site's pattern,
    # where the overall share alone would choose 0.18
    table = [(0.1, 0.91, 0.45, 0.16), (0.18, 0.96, 0.71, 0.15), (0.32, 0.98, 0.86, 0.15),
             (0.56, 0.99, 0.93, 0.16), (1.0, 0.99, 0.95, 0.16)]
    assert noise_calibration.choose_odometry_scale(table) == (0.56, True)
    # no scale honest everywhere: the smallest within 1 % of the best worst stretch
    table = [(0.1, 0.80, 0.50, 0.1), (1.0, 0.90, 0.795, 0.1), (10.0, 0.93, 0.80, 0.2), (56.0, 0.94, 0.80, 0.3)]
    assert noise_calibration.choose_odometry_scale(table) == (1.0, False)


def test_the_process_noise_must_be_honest_and_earn_its_change_from_the_default():
    from uwb_novelty_ekf import noise_calibration
    # (q, inside overall, inside in the worst stretch, rms)
    lab = [(0.005, 0.97, 0.94, 0.019), (0.016, 0.97, 0.94, 0.019), (0.05, 0.98, 0.96, 0.020),
           (0.5, 0.98, 0.96, 0.024), (5.0, 0.97, 0.95, 0.027)]
    assert noise_calibration.choose_accel_noise(lab, 0.5)[0] == 0.005  # honest, 21 % better: the smallest error
    flat = [(0.05, 1.0, 0.98, 0.058), (0.5, 1.0, 1.0, 0.0581), (5.0, 1.0, 1.0, 0.059)]
    assert noise_calibration.choose_accel_noise(flat, 0.5)[0] == 0.5  # 0.2 % better does not earn a change
    dishonest_best = [(0.05, 0.82, 0.69, 0.40), (0.5, 0.98, 0.93, 0.31), (5.0, 0.99, 0.95, 0.36)]
    assert noise_calibration.choose_accel_noise(dishonest_best, 0.5)[0] == 0.5
    default_dishonest = [(0.05, 0.96, 0.92, 0.30), (0.5, 0.90, 0.70, 0.29), (5.0, 0.97, 0.95, 0.33)]
    assert noise_calibration.choose_accel_noise(default_dishonest, 0.5)[0] == 0.05
    # the Labyrinth's training runs: only the largest value honest, at 1.8x the default's error
    honest_but_worse = [(0.158, 0.949, 0.94, 0.128), (0.5, 0.949, 0.94, 0.140), (50.0, 0.96, 0.94, 0.246)]
    assert noise_calibration.choose_accel_noise(honest_but_worse, 0.5)[0] == 0.5
    honest_and_close = [(0.5, 0.949, 0.94, 0.140), (5.0, 0.96, 0.94, 0.145)]
    assert noise_calibration.choose_accel_noise(honest_and_close, 0.5)[0] == 5.0  # 3.6 % worse, honest: taken
    none_honest = [(0.05, 0.62, 0.14, 2.9), (0.5, 0.73, 0.27, 2.5), (5.0, 0.67, 0.42, 5.1)]
    assert noise_calibration.choose_accel_noise(none_honest, 0.5)[0] == 0.5  # not the best worst stretch at 2x the error


COMPACT = np.array([[0.0, 0.0, 0.5], [0.0, 0.3, 2.0], [2.0, 0.0, 0.5], [2.0, 0.3, 2.0]])  # cfg/scenarios/compact_array


def test_without_ground_truth_a_compact_arrays_common_offset_is_held_and_handed_to_the_covariance():
    # Seen from 5-30 m, a common offset of the four ranges is the robot further out on the
    # same bearing: the ranges alone cannot tell it. The relative offsets they can.
    offsets = np.array([0.10, 0.15, 0.05, 0.12])
    rng = np.random.default_rng(5)
    t = np.arange(0.0, 120.0, 0.2)
    xy = np.column_stack([17.5 + 12.5 * np.sin(0.05 * t), 10.0 * np.sin(0.083 * t + 0.5)])
    stamp, anchor = np.repeat(t, 4), np.tile(np.arange(4), len(t))
    tag = np.column_stack([np.repeat(xy, 4, axis=0), np.full(len(stamp), 0.5)])
    ranges = np.linalg.norm(tag - COMPACT[anchor], axis=1) + offsets[anchor] + rng.normal(0, 0.05, len(stamp))
    start = xy + rng.normal(0.0, 0.5, xy.shape)
    problem = self_calibration.Problem(np.zeros(len(stamp), int), stamp, anchor, ranges, COMPACT, 0.5,
                                       {0: t}, {0: start})
    out = self_calibration.calibrate(problem, range_error_model.folds_of(np.zeros(len(stamp), int), stamp),
                                     log=lambda *_: None)
    held = out["candidates"][out["choice"]]["held"]
    assert len(held) >= 1 and held[0] > 0.05  # standard error above the range noise: held
    assert out["uncertainty"].shape == (len(held), 8)
    common = out["uncertainty"][np.argmax(np.abs(out["uncertainty"][:, :4]).sum(axis=1))]
    assert np.ptp(common[:4]) < 0.1 * np.abs(common[:4]).mean()  # the same offset on every anchor
    # The fitted part: the relative offsets, to a few cm; the common part not invented.
    assert np.allclose(out["offsets"] - out["offsets"].mean(), offsets - offsets.mean(), atol=0.03)
    assert abs(out["offsets"].mean()) < 0.1
    # Where the array surrounds the robot nothing is held (the 60 m site's geometry).
    for name in range_error_model.CANDIDATES[:2]:
        assert not _held_on_the_large_site(name)


def test_with_a_combination_held_the_reduced_model_is_solved_down_the_valley():
    # A compact array's nominal ranges and the starting path a trainer had (two simulated
    # runs', test/data/compact_valley.npz; the nominal ranges of a trainer with an
    # experimental score scale): per-anchor offsets with their common offset solved free
    # put it at -1 m and the path that far out along the bearing; with it held at 0 the
    # solve from that path starts with every range a 1 m outlier, and at least-squares'
    # default tolerance the soft-L1 loss let it stop there with every offset 0. Holding a
    # combination the ranges cannot tell must cost the fit (almost) nothing. (The stall is a
    # knife edge of the solver's path: with f_scale rounded to 0.0646 the old settings do not
    # stop there; at the value calibrate() computes they do.)
    d = np.load(os.path.join(os.path.dirname(__file__), "..", "data", "compact_valley.npz"))
    bags = np.unique(d["bag"])
    problem = self_calibration.Problem(d["bag"], d["stamp"], d["anchor"], d["range"], d["anchor_positions"],
                                       float(d["tag_height"]), {b: d["knot_stamp"][d["knot_bag"] == b] for b in bags},
                                       {b: d["start"][d["knot_bag"] == b] for b in bags})
    # The robust loss's scale as calibrate() sets it, and the free fit's residual sigma at it
    # (0.0573 m, its common offset -1.05 m: measured once, a solve the test need not repeat).
    everything = np.arange(len(problem.range))
    columns = range_error_model.design_columns("per_anchor_offset", problem.n)
    f_scale = range_error_model.robust_sigma(self_calibration.solve(problem, columns, everything, f_scale=1.0)[3])
    free_sigma = 0.0573
    one_fold = np.zeros(len(everything), int)  # no held-out scoring: the fits on all data only
    entry = self_calibration._score_candidate(problem, "per_anchor_offset", one_fold, f_scale, 5 * f_scale, 1.2)
    offsets, _, residuals = entry["fit"][:3]
    assert len(entry["held"]) == 1
    assert range_error_model.robust_sigma(residuals) < 1.05 * free_sigma
    assert abs(np.median(residuals)) < 0.01  # the stall left every range 1 m long
    assert np.ptp(offsets) > 0.1 and abs(offsets.mean()) < 0.01  # relative offsets fitted, the common one 0


def _held_on_the_large_site(name):
    _, xy, stamp, anchor, _, rng = _site([0.0] * 4, [0.3, -0.2, 0.5, 0.1], seconds=120.0)
    problem = self_calibration.Problem(np.zeros(len(stamp), int), stamp, anchor, rng, ANCHORS, TAG_HEIGHT,
                                       {0: stamp[::4]}, {0: xy})
    columns = range_error_model.design_columns(name, 4)
    every = np.arange(len(stamp))
    path, _, _, e, _, jac = self_calibration.solve(problem, columns, every, f_scale=0.3)
    return len(self_calibration.held_combinations(problem, path, columns, e, jac)[1])
