"""The range error states' estimator (range_error_states.py) on synthetic residuals whose
process is known: a first-order Gauss-Markov error per anchor plus white noise, at the
irregular stamps of real ranges (jitter, dropped ranges, gross outliers)."""
import math

import numpy as np
import pytest

from uwb_novelty_ekf import range_error_model, range_error_states


def synthetic(sigma, tau, white, runs=2, anchors=6, duration=60.0, rate=10.0, seed=0):
    """bag, anchor, stamp, residual, fold of ranges whose error is sigma's Gauss-Markov
    process (time constant tau) plus white noise; 5 % of the ranges dropped, stamps jittered
    by 10 ms, 0.3 % gross outliers of 1-5 m."""
    rng = np.random.default_rng(seed)
    parts = {"bag": [], "anchor": [], "stamp": [], "residual": []}
    for b in range(runs):
        for a in range(anchors):
            t = np.arange(0.0, duration, 1.0 / rate) + rng.uniform(-0.01, 0.01, int(round(duration * rate)))
            t = np.sort(t[rng.random(len(t)) > 0.05])
            e = np.empty(len(t))
            e[0] = rng.normal(0.0, sigma)
            for i in range(1, len(t)):
                phi = math.exp(-(t[i] - t[i - 1]) / tau)
                e[i] = phi * e[i - 1] + rng.normal(0.0, sigma * math.sqrt(1.0 - phi * phi))
            r = e + rng.normal(0.0, white, len(t))
            outliers = rng.random(len(t)) < 0.003
            r[outliers] += rng.uniform(1.0, 5.0, outliers.sum())
            for k, v in (("bag", np.full(len(t), b)), ("anchor", np.full(len(t), a)), ("stamp", t), ("residual", r)):
                parts[k].append(v)
    d = {k: np.concatenate(v) for k, v in parts.items()}
    return d["bag"], d["anchor"], d["stamp"], d["residual"], range_error_model.folds_of(d["bag"], d["stamp"])


def test_a_gauss_markov_error_is_recovered_and_modelled():
    logs = []
    out = range_error_states.calibrate(*synthetic(0.05, 2.0, 0.03), 6, log=logs.append)
    assert out["modelled"], out["why"]
    assert out["sigma"] == pytest.approx(0.05, rel=0.15)
    assert out["time_constant"] == pytest.approx(2.0, rel=0.3)
    assert out["white_sigma"] == pytest.approx(0.03, rel=0.15)
    # held out: each stretch's states' one-step error is below the white model's
    rms = out["held_out_one_step_rms"]
    assert len(rms["white"]) == range_error_model.FOLDS and all(s < w for w, s in zip(rms["white"], rms["states"]))
    assert rms["gain"] > rms["stderr"] and rms["gain"] >= rms["needed"]
    assert len(logs) == 1 and "modelled: the held-out one-step error improves" in logs[0]
    assert all(v == pytest.approx(0.05, rel=0.5) for v in out["sigma_per_anchor"])


def test_white_residuals_are_not_modelled():
    out = range_error_states.calibrate(*synthetic(1e-9, 2.0, 0.035, seed=1), 6, log=lambda *_: None)
    assert not out["modelled"]
    assert out["why"].startswith("not modelled")
    assert out["white_sigma"] == pytest.approx(0.035, rel=0.1)
    assert out["sigma"] < 0.01


def test_a_persistent_part_too_small_to_matter_is_not_modelled():
    # Real (a long series would show it) but a tenth of the white noise: the held-out
    # one-step error improves by far less than the 5 % a model must earn.
    out = range_error_states.calibrate(*synthetic(0.004, 2.0, 0.035, seed=2), 6, log=lambda *_: None)
    assert not out["modelled"]
    assert "below 5 % of the white model's" in out["why"]


def test_too_little_data_is_not_modelled_and_says_why():
    bag, anchor, stamp, residual, fold = synthetic(0.05, 2.0, 0.03, runs=1, anchors=2, duration=1.5)
    logs = []
    out = range_error_states.calibrate(bag, anchor, stamp, residual, fold, 2, log=logs.append)
    assert not out["modelled"] and out["sigma"] == 0.0
    assert out["why"] == "not modelled: no anchor has 20 nominal ranges in one run"
    assert logs == ["range error states: " + out["why"]]


def test_the_one_step_prediction_is_the_kalman_filters():
    t = np.array([0.0, 0.1, 0.2])
    r = np.array([0.1, 0.1, 0.1])
    # no persistent part: the prediction is 0, the error the residual
    assert np.allclose(range_error_states.one_step_errors(t, r, {"sigma": 0.0, "time_constant": 1.0,
                                                                 "white_sigma": 0.03}), r)
    # a constant error (tau 0) without white noise: known after the first range
    e = range_error_states.one_step_errors(t, r, {"sigma": 0.1, "time_constant": 0.0, "white_sigma": 0.0})
    assert e[0] == pytest.approx(0.1) and np.allclose(e[1:], 0.0, atol=1e-6)
    # Gauss-Markov: the first update moves the state by K = s2 / (s2 + w2), then decays by phi
    model = {"sigma": 0.04, "time_constant": 2.0, "white_sigma": 0.03}
    e = range_error_states.one_step_errors(t, r, model)
    k = 0.04 ** 2 / (0.04 ** 2 + 0.03 ** 2)
    assert e[1] == pytest.approx(0.1 - math.exp(-0.1 / 2.0) * k * 0.1)


def test_the_autocovariance_pairs_ranges_by_their_lag_at_irregular_stamps():
    # one series: r = 1, -1, 1 at 0, 0.5, 1.5 s: lags 0.5 (-1), 1.0 (-1), 1.5 (+1)
    series = [(0, np.array([0.0, 0.5, 1.5]), np.array([1.0, -1.0, 1.0]))]
    lags, cov, pairs = range_error_states.autocovariance(series, np.array([0.25, 0.75, 1.25, 1.75]))
    assert list(pairs) == [1, 1, 1]
    assert np.allclose(lags, [0.5, 1.0, 1.5]) and np.allclose(cov, [-1.0, -1.0, 1.0])
