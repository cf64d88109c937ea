"""The wheels' judge of the range error model without ground truth
(odometry_model_choice.py): real replays of a simulated run with wheel odometry."""
import os

import numpy as np
import pytest
import yaml

from conftest import REPO
from uwb_novelty_ekf import odometry_model_choice, simulator

# Anchors whose true offsets differ by 0.3 m in turn: one common offset is 0.15 m off each.
TRUE_BIAS = np.array([0.0, 0.3, 0.0, 0.3, 0.0, 0.3])
WRONG = np.array([0.25, -0.25, 0.25, -0.25, 0.25, -0.25])


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    work = tmp_path_factory.mktemp("wheels")
    s = simulator.load_scenario(os.path.join(REPO, "cfg", "scenarios", "train_random_2.yaml"))
    s["trajectory"]["duration"] = 40.0
    for a, b in zip(s["lab"]["anchors"], TRUE_BIAS):
        a["bias"] = float(b)
    gt, epochs = simulator.simulate(s)
    with_odom, without_odom = str(work / "odometry.bag"), str(work / "ranges_only.bag")
    simulator.write_bag(with_odom, gt, epochs, odometry=simulator.simulate_odometry(gt, s["lab"], seed=4))
    simulator.write_bag(without_odom, gt, epochs)
    config = work / "site.yaml"
    config.write_text(yaml.safe_dump({
        "world_frame": "map", "tag_height": s["lab"]["tag_height"],
        "model": os.path.join(REPO, "test", "data", "test_autoencoder.onnx"),
        "anchors": [{"id": a["id"], "position": a["position"]} for a in s["lab"]["anchors"]]}))
    return with_odom, without_odom, str(config), work


def model_with(choice):
    """A self-calibration result whose time folds chose `choice`: one common offset 0.15 m
    off every anchor, the true per-anchor offsets, and per-anchor affine models with
    alternating 0.25 m errors."""
    zeros = np.zeros(len(TRUE_BIAS))
    fits = {"common_offset": np.full(len(TRUE_BIAS), TRUE_BIAS.mean()), "per_anchor_offset": TRUE_BIAS,
            "per_anchor_affine": TRUE_BIAS + WRONG}
    return {"choice": choice, "fits": {c: {"offsets": o, "scales": zeros} for c, o in fits.items()}}


def judged(bag, config, work, folds_choice):
    """(the choice in force when the time folds chose folds_choice, the judge's report, its
    last log line)"""
    logs = []
    choice, report = odometry_model_choice.choose([bag], config, model_with(folds_choice), 0.01, str(work), logs.append)
    return choice, report, logs[-1]


def test_the_wheels_keep_the_true_per_anchor_offsets(run):
    bag, _, config, work = run
    choice, report, line = judged(bag, config, work, "per_anchor_offset")
    assert choice == "per_anchor_offset" and report["wheels_choice"] == "per_anchor_offset"
    assert "robust sd over" in line


def test_the_wheels_alone_do_not_add_terms_the_time_folds_refused(run):
    """The time folds chose one common offset; the wheels prefer the true per-anchor offsets,
    but a term is kept only when both judges keep it."""
    bag, _, config, work = run
    choice, report, _ = judged(bag, config, work, "common_offset")
    assert report["wheels_choice"] == "per_anchor_offset" and choice == "common_offset"


def test_the_terms_both_judges_keep_for_models_that_do_not_nest():
    from uwb_novelty_ekf import range_error_model

    assert range_error_model.shared_terms("per_anchor_offset", "common_affine") == "common_offset"
    assert range_error_model.shared_terms("per_anchor_affine", "common_affine") == "common_affine"
    assert range_error_model.shared_terms("per_anchor_affine", "per_anchor_offset") == "per_anchor_offset"
    assert range_error_model.shared_terms("common_affine", "common_affine") == "common_affine"


def test_the_judge_replays_the_odometry_aided_filter(run, monkeypatch):
    """The replays run the odometry model (a filter that trusts the ranges more follows them
    as a free path does), each candidate's model in force."""
    from uwb_novelty_ekf import evaluation

    bag, _, config, work = run
    seen, real = [], evaluation.run_replay_bag
    monkeypatch.setattr(evaluation, "run_replay_bag",
                        lambda b, c, mode, overrides, *a, **k: seen.append((mode, overrides)) or real(b, c, mode, overrides,
                                                                                                      *a, **k))
    judged(bag, config, work, "per_anchor_offset")
    assert len(seen) == 3 and all(m == "static" and o["motion_model"] == "odometry" for m, o in seen)
    replayed = sorted(tuple(yaml.safe_load(o["anchor_bias"])) for _, o in seen)
    expected = sorted(tuple(f["offsets"]) for f in model_with("x")["fits"].values())
    np.testing.assert_allclose(replayed, expected, atol=1e-6)


def test_a_freer_model_the_wheels_reject_gives_way_to_the_simpler_one_they_keep(run):
    """The time folds chose per-anchor affine models with wrong offsets; the wheels' innovations
    are smallest with the true offsets: the terms both keep, the per-anchor offsets."""
    bag, _, config, work = run
    spreads = {c: np.mean(list(odometry_model_choice.innovation_spreads(
        [bag], config, f["offsets"], f["scales"], 0.01, str(work), "t_" + c).values()))
        for c, f in model_with("per_anchor_affine")["fits"].items()}
    assert spreads["per_anchor_offset"] < 0.9 * min(spreads["common_offset"], spreads["per_anchor_affine"])
    choice, _, line = judged(bag, config, work, "per_anchor_affine")
    assert choice == "per_anchor_offset" and "both judges keep" in line


def test_without_odometry_the_time_folds_choice_stands(run):
    _, bag, config, work = run
    choice, report, line = judged(bag, config, work, "per_anchor_affine")
    assert choice == "per_anchor_affine" and report == {} and "not every training bag has /odom" in line


def test_a_choice_the_wheels_change_is_the_calibration_in_force(run, monkeypatch):
    """When the wheels' judge changes the choice, the sidecar's model, its out-of-sample
    noise and its report are the new candidate's (here forced to one common offset, 0.15 m
    off every anchor: its out-of-sample residuals carry the offsets' error, 1.45x the true
    model's sigma when this was written; the same as it without the switch)."""
    from uwb_novelty_ekf import training

    bag, _, config, work = run
    cfg = yaml.safe_load(open(config))
    ids = [a["id"] for a in cfg["anchors"]]
    pos = np.array([a["position"] for a in cfg["anchors"]], float)
    cal = {}
    for forced in (None, "common_offset"):
        if forced:
            monkeypatch.setattr(odometry_model_choice, "choose", lambda *args, **kwargs: (forced, {}))
        cal[forced] = training.train([bag], ids, pos, cfg["tag_height"], str(work / ("m_%s.onnx" % forced)), epochs=2,
                                     use_ground_truth=False, log=lambda *_: None)["calibration"]
    assert cal[None]["report"]["range_error_model"]["choice"] == "per_anchor_offset"
    assert cal[None]["report"]["range_error_model"]["wheels_choice"] == "per_anchor_offset"
    assert np.allclose(cal[None]["anchor_bias"] - np.mean(cal[None]["anchor_bias"]),
                       TRUE_BIAS - TRUE_BIAS.mean(), atol=0.05)
    assert cal["common_offset"]["report"]["range_error_model"]["choice"] == "common_offset"
    assert np.ptp(cal["common_offset"]["anchor_bias"]) < 1e-9
    assert (np.median(cal["common_offset"]["report"]["range_sigma_per_anchor"])
            > 1.25 * np.median(cal[None]["report"]["range_sigma_per_anchor"]))
