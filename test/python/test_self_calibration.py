"""The self-calibration (no ground truth) on data it cannot calibrate from: an anchor with
too few ranges, a bag whose ranges all share one stamp, a bag on which the starting filter
never initialised. Each is refused with a ValueError that names the anchor or the bag,
never solved into numbers (a standard error of 1e13 m, NaN interpolation weights)."""
import numpy as np
import pytest

from uwb_novelty_ekf import range_error_model, self_calibration

ANCHORS = np.array([[-4.0, -4.0, 2.5], [64.0, -4.0, 3.2], [64.0, 64.0, 2.0], [-4.0, 64.0, 2.8], [30.0, 70.0, 2.2]])
IDS = ["B0", "B1", "B2", "B3", "B4"]
TAG_HEIGHT = 1.2


def _ranges(t, ranging, sigma=0.3, seed=1):
    """The tag wandering over the 60 m site; every anchor of `ranging` ranges each epoch.
    Returns (stamp, anchor, range, the true path)."""
    xy = np.column_stack([60.0 * (0.5 + 0.45 * np.sin(0.031 * t)), 60.0 * (0.5 + 0.45 * np.sin(0.047 * t + 1.0))])
    k = len(ranging)
    stamp, anchor = np.repeat(t, k), np.tile(np.asarray(ranging), len(t))
    tag = np.column_stack([np.repeat(xy, k, axis=0), np.full(len(stamp), TAG_HEIGHT)])
    noise = np.random.default_rng(seed).normal(0.0, sigma, len(stamp))
    return stamp, anchor, np.linalg.norm(tag - ANCHORS[anchor], axis=1) + noise, xy


def _problem(bags, starts):
    """A Problem of several bags: bags = [(stamp, anchor, range)], starts = [(stamps, xy)]."""
    bag = np.concatenate([np.full(len(s), b) for b, (s, _, _) in enumerate(bags)])
    stamp, anchor, rng = (np.concatenate([part[i] for part in bags]) for i in range(3))
    return self_calibration.Problem(bag, stamp, anchor, rng, ANCHORS, TAG_HEIGHT,
                                    {b: s for b, (s, _) in enumerate(starts)}, {b: xy for b, (_, xy) in enumerate(starts)},
                                    anchor_ids=IDS, bag_names=["first.bag", "second.bag"][:len(bags)])


def test_an_anchor_with_too_few_ranges_is_refused_by_name():
    t = np.arange(0.0, 60.0, 0.2)
    stamp, anchor, rng, xy = _ranges(t, [0, 1, 2, 3])  # B4 never ranges
    with pytest.raises(ValueError, match=r"B4: 0 ranges"):
        _problem([(stamp, anchor, rng)], [(t, xy)])
    # Two ranges of B4: its offset and scale would fit them exactly (nothing left to tell
    # them from its noise): refused as well.
    extra_stamp, extra_anchor, extra_range, _ = _ranges(t[:2], [4], seed=2)
    with pytest.raises(ValueError, match=r"B4: 2 ranges"):
        _problem([(np.r_[stamp, extra_stamp], np.r_[anchor, extra_anchor], np.r_[rng, extra_range])], [(t, xy)])


def test_an_anchor_with_enough_ranges_gets_a_finite_standard_error():
    # Three ranges of B4 (the fewest accepted): whatever is held of its offset gets a
    # standard error on the scale of the range noise, not 1e13 m.
    t = np.arange(0.0, 60.0, 0.2)
    stamp, anchor, rng, xy = _ranges(t, [0, 1, 2, 3])
    extra_stamp, extra_anchor, extra_range, _ = _ranges(t[::100], [4], seed=2)
    assert len(extra_stamp) == self_calibration.MIN_RANGES_PER_ANCHOR
    problem = _problem([(np.r_[stamp, extra_stamp], np.r_[anchor, extra_anchor], np.r_[rng, extra_range])], [(t, xy)])
    out = self_calibration.calibrate(problem, range_error_model.folds_of(problem.bag, problem.stamp),
                                     log=lambda *_: None)
    for c in out["candidates"].values():
        assert all(np.isfinite(v) and v < 10.0 for v in c.get("held") or [])  # m
    assert np.all(np.isfinite(out["uncertainty"])) and np.all(np.abs(out["uncertainty"]) < 10.0)


def test_a_bag_whose_ranges_share_one_stamp_is_refused_by_name():
    t = np.arange(1000.0, 1060.0, 0.2)
    good = _ranges(t, [0, 1, 2, 3, 4])
    one = _ranges(np.array([1000.0]), [0, 1, 2, 3, 4], seed=3)
    with pytest.raises(ValueError, match=r"second\.bag.*one stamp"):
        _problem([good[:3], one[:3]], [(t, good[3]), (np.array([1000.0]), one[3])])


def test_a_bag_whose_start_never_initialised_is_refused_by_name():
    t = np.arange(0.0, 60.0, 0.2)
    first, second = _ranges(t, [0, 1, 2, 3, 4]), _ranges(t, [0, 1, 2, 3, 4], seed=4)
    never = np.full((len(t), 2), np.nan)  # the static filter's estimates: none published
    with pytest.raises(ValueError, match=r"second\.bag.*never initialised"):
        _problem([first[:3], second[:3]], [(t, first[3]), (t, never)])
