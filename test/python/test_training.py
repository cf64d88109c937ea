"""Training on a tiny bag for one epoch gives a model that the C++ runner (score_ranges,
the same Autoencoder class as the filter) loads and that reproduces PyTorch's outputs."""
import os
import subprocess

import numpy as np
import pytest
import torch
import yaml

from conftest import REPO, simulated_bag
from uwb_novelty_ekf import training
from uwb_novelty_ekf.autoencoder_model import normalise

TOOLS = os.environ.get("UWB_TOOLS_DIR", os.path.join(REPO, ".ws", "devel", "lib", "uwb_novelty_ekf"))


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    work = tmp_path_factory.mktemp("training")
    bag, s, epochs = simulated_bag(work, "train_random_1.yaml", 12.0, "tiny.bag")
    ids = [a["id"] for a in s["lab"]["anchors"]]
    pos = np.array([a["position"] for a in s["lab"]["anchors"]], float)
    out = str(work / "tiny.onnx")
    result = training.train([bag], ids, pos, s["lab"]["tag_height"], out, epochs=1, log=lambda *_: None)
    return out, result, ids, epochs


def test_training_writes_model_sidecar_and_loss_curve(tiny_model):
    out, result, ids, _ = tiny_model
    assert os.path.getsize(out) > 1000
    side = yaml.safe_load(open(result["sidecar"]))
    assert side["anchor_ids"] == ids
    assert len(side["normalization"]["range_min"]) == len(ids)
    assert all(lo < hi for lo, hi in zip(side["normalization"]["range_min"], side["normalization"]["range_max"]))
    assert side["training"]["epochs"] == 1 and side["training"]["architecture"] == [6, 20, 40, 20, 6]
    assert side["format_version"] == 2
    assert set(side["score_percentiles"]) >= {"p50", "p95", "p99", "mean"}
    assert "m" in side["bias_fit"] and "q" in side["bias_fit"]  # the paper-style fit, for reference
    assert os.path.getsize(result["loss_png"]) > 1000
    assert result["opencv_max_abs_diff"] <= 1e-5


def test_denoising_amplitude_comes_from_the_sites_range_span(tiny_model):
    # Not a number of metres tuned for one site: a fifth of the median normalisation span,
    # so a site five times larger gets corruptions five times larger.
    _, result, _, _ = tiny_model
    side = yaml.safe_load(open(result["sidecar"]))
    span = np.median(np.array(side["normalization"]["range_max"]) - np.array(side["normalization"]["range_min"]))
    assert side["training"]["denoising_max_error_m"] == pytest.approx(0.2 * span, rel=1e-9)
    assert 0.3 < side["training"]["denoising_max_error_m"] < 2.0
    lo, hi = np.array([1.0, 2.0, 3.0]), np.array([5.0, 4.0, 8.0])
    assert training.denoising_amplitude(5 * lo, 5 * hi) == pytest.approx(5 * training.denoising_amplitude(lo, hi))


def test_cpp_runner_reproduces_pytorch(tiny_model, tmp_path):
    out, result, ids, epochs = tiny_model
    side = yaml.safe_load(open(result["sidecar"]))
    lo, hi = np.array(side["normalization"]["range_min"]), np.array(side["normalization"]["range_max"])
    rows = np.array([[dict(r)[a] for a in ids] for _, r in epochs if len(r) == len(ids)][:50])
    rows[10:20, 3] += 0.7  # some novel inputs too
    csv_in = tmp_path / "ranges.csv"
    csv_in.write_text(",".join(ids[::-1]) + "\n" + "\n".join(",".join("%.9f" % v for v in r[::-1]) for r in rows))
    csv_out = tmp_path / "scores.csv"
    subprocess.run([os.path.join(TOOLS, "score_ranges"), "--model", out, "--input", str(csv_in),
                    "--output", str(csv_out)], check=True)
    cpp = np.loadtxt(csv_out, delimiter=",", skiprows=1)
    x = torch.tensor(normalise(rows, lo, hi), dtype=torch.float32)
    with torch.no_grad():
        ref = result["model"](x).numpy().astype(float)
    n = len(ids)
    recon_norm = (cpp[:, :n] - lo) / (hi - lo)
    assert np.max(np.abs(recon_norm - ref)) <= 1e-5
    assert np.max(np.abs(cpp[:, n:] - np.abs(ref - x.numpy()))) <= 1e-5


def test_cpp_runner_refuses_a_csv_without_the_models_anchors(tiny_model, tmp_path):
    out = tiny_model[0]
    bad = tmp_path / "bad.csv"
    bad.write_text("A0,A1\n1,2\n")
    proc = subprocess.run([os.path.join(TOOLS, "score_ranges"), "--model", out, "--input", str(bad),
                           "--output", str(tmp_path / "o.csv")], capture_output=True, text=True)
    assert proc.returncode == 1
    assert "no column for anchor 'A2'" in proc.stderr


def test_too_little_data_is_a_clear_error(tmp_path):
    bag, _, _ = simulated_bag(tmp_path, "train_random_1.yaml", 12.0)
    with pytest.raises(ValueError, match="complete range vectors"):
        training.train([bag], ["X0", "X1", "X2"], np.zeros((3, 3)), 0.3, str(tmp_path / "m.onnx"), log=lambda *_: None)


def test_calibration_is_derived_from_the_sites_own_data(tiny_model):
    """The sidecar's calibration: per-anchor biases near the simulated antenna delays (plus
    the multipath the simulator adds, a few cm), the range noise near the simulator's
    3.5 cm, score thresholds from the held-out scores, no slope without NLoS data."""
    out, result, ids, _ = tiny_model
    cal = yaml.safe_load(open(result["sidecar"]))["calibration"]
    lab = {a["id"]: a for a in yaml.safe_load(open(os.path.join(REPO, "cfg", "scenarios", "lab.yaml")))["anchors"]}
    assert cal["source"] == "ground_truth"
    for a, b in zip(ids, cal["anchor_bias"]):
        assert lab[a]["bias"] - 0.03 < b < lab[a]["bias"] + 0.12, (a, b)
    sigma = np.array(cal["report"]["range_sigma_per_anchor"])
    assert np.all((sigma > 0.02) & (sigma < 0.06))
    assert cal["variance_min"] >= np.median(sigma) ** 2
    assert cal["variance_max"] == pytest.approx(100 * cal["variance_min"])
    assert cal["static_variance"] == pytest.approx(cal["variance_min"])
    assert 0.0 < cal["score_nominal"] < cal["score_saturation"]
    assert cal["bias_slope"] == 0.0 and cal["bias_offset"] == 0.0


def test_calibration_without_ground_truth_solves_the_path_and_the_model_together(tmp_path):
    """Without ground truth the biases and the noise come from the self-calibration of the
    training bag (path and range error model solved together): close to the ground-truth
    calibration of the same data."""
    bag, s, _ = simulated_bag(tmp_path, "train_random_2.yaml", 30.0, "nominal.bag")
    ids = [a["id"] for a in s["lab"]["anchors"]]
    pos = np.array([a["position"] for a in s["lab"]["anchors"]], float)
    cal = {}
    for use_gt in (True, False):
        r = training.train([bag], ids, pos, s["lab"]["tag_height"], str(tmp_path / ("m%d.onnx" % use_gt)), epochs=2,
                           use_ground_truth=use_gt, log=lambda *_: None)
        cal[use_gt] = r["calibration"]
    assert cal[False]["source"] == "self_calibration"
    # The lab has no scale error: both choose offsets (the held-out errors say a scale does not pay).
    for use_gt in (True, False):
        assert cal[use_gt]["report"]["range_error_model"]["choice"] in ("per_anchor_offset", "common_offset")
        assert "anchor_scale" not in cal[use_gt]
    gt_bias, inn_bias = np.array(cal[True]["anchor_bias"]), np.array(cal[False]["anchor_bias"])
    assert np.max(np.abs(inn_bias - gt_bias)) < 0.05
    assert 0.3 < cal[False]["variance_min"] / cal[True]["variance_min"] < 3.0


def test_a_slope_is_fitted_only_where_the_data_support_it():
    from uwb_novelty_ekf import calibration

    rng = np.random.default_rng(0)
    scores = rng.uniform(0.0, 0.2, 500)
    spans = np.full(6, 5.0)
    logs = []
    fitted = calibration.fit_novelty_slope(scores, 2.0 * scores + rng.normal(0, 0.01, 500), spans, logs.append)
    assert fitted == pytest.approx(2.0, abs=0.1)
    assert calibration.fit_novelty_slope(scores, -1.0 * scores, spans, logs.append) is None
    assert "not positive" in logs[-1]
    assert calibration.fit_novelty_slope(scores, 50.0 * scores, spans, logs.append) is None
    assert "implausibly large" in logs[-1]
    assert calibration.fit_novelty_slope(scores[:5], scores[:5], spans, logs.append) is None


def test_correlation_inflation_is_one_for_white_residuals_and_large_for_correlated_ones():
    from uwb_novelty_ekf import calibration

    rng = np.random.default_rng(1)
    t = np.arange(0, 60, 0.1)
    white = rng.normal(0, 0.05, len(t))
    assert calibration.correlation_inflation(t, white) == pytest.approx(1.0, abs=0.6)
    slow = np.repeat(rng.normal(0, 0.05, 60), 10)  # constant within each second
    assert calibration.correlation_inflation(t, slow) > 5.0


def test_odometry_noise_is_calibrated_from_a_nominal_run_with_odometry(tiny_model, tmp_path):
    """with /odom and ground truth in the training bag, the trainer scales the
    core's four odometry-noise defaults by one factor, the smallest at which the
    odometry-driven filter's estimates on that run lie inside their 95 % ellipse at least
    95 % of the time; replaying the run with the model's sidecar (which applies it) holds
    that. Without /odom (tiny_model's bag) the defaults stay."""
    from uwb_novelty_ekf import bag_io, evaluation, noise_calibration, simulator

    _, result, _, _ = tiny_model
    assert not any(k in result["calibration"] for k in noise_calibration.ODOMETRY_NOISE_KEYS)
    s = simulator.load_scenario(os.path.join(REPO, "cfg", "scenarios", "train_random_2.yaml"))
    s["trajectory"]["duration"] = 40.0
    gt, epochs = simulator.simulate(s)
    bag = str(tmp_path / "nominal_odometry.bag")
    simulator.write_bag(bag, gt, epochs, odometry=simulator.simulate_odometry(gt, s["lab"], seed=4))
    ids = [a["id"] for a in s["lab"]["anchors"]]
    pos = np.array([a["position"] for a in s["lab"]["anchors"]], float)
    model = str(tmp_path / "odo.onnx")
    r = training.train([bag], ids, pos, s["lab"]["tag_height"], model, epochs=2, log=lambda *_: None)
    cal = r["calibration"]
    # with ground truth the process noise is chosen too, from the grid, honest on the run
    assert cal["accel_noise_density"] in noise_calibration.ACCEL_NOISE_DENSITIES
    defaults = evaluation.core_parameters()
    scales = [cal[k] / defaults[k]["default"] for k in noise_calibration.ODOMETRY_NOISE_KEYS]
    assert np.allclose(scales, scales[0]) and min(abs(scales[0] / f - 1) for f in noise_calibration.ODOMETRY_SCALES) < 1e-9
    config = tmp_path / "site.yaml"
    config.write_text(yaml.safe_dump({"world_frame": "map", "tag_height": s["lab"]["tag_height"], "model": model,
                                      "anchors": [{"id": a["id"], "position": a["position"]}
                                                  for a in s["lab"]["anchors"]]}))
    est, _, _ = evaluation.run_replay_bag(bag, str(config), "static", {"motion_model": "odometry"},
                                          str(tmp_path / "replay"))
    rows = evaluation.read_estimates(est)
    assert np.isfinite(rows["yaw"]).mean() > 0.5  # the odometry model drove most of the run
    err = evaluation.errors(rows, bag_io.read_ground_truth(bag))
    assert evaluation.consistency(err)["inside_95"] >= noise_calibration.ODOMETRY_CONSISTENCY
