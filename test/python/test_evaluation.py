"""Evaluation: metrics against hand-computed values, ground-truth alignment, the PCRB,
and `evaluate --bag` end to end through the real replay_bag."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import REPO, simulated_bag
from uwb_novelty_ekf import bag_io, evaluation

TOOLS = os.environ.get("UWB_TOOLS_DIR", os.path.join(REPO, ".ws", "devel", "lib", "uwb_novelty_ekf"))


def test_metrics_match_hand_computed_values():
    err = np.array([[0.0, 0.03, 0.04], [0.1, 0.0, 0.0], [0.2, -0.03, -0.04], [0.3, 0.0, 0.0]])
    m = evaluation.metrics(err)
    assert m["rmse_x"] == pytest.approx(100 * np.sqrt(2 * 0.03 ** 2 / 4))
    assert m["rmse_y"] == pytest.approx(100 * np.sqrt(2 * 0.04 ** 2 / 4))
    assert m["rmse_tot"] == pytest.approx(np.hypot(m["rmse_x"], m["rmse_y"]))
    assert m["mae_x"] == pytest.approx(1.5) and m["mae_y"] == pytest.approx(2.0)
    assert m["mae_tot"] == pytest.approx(2.5)  # mean Euclidean error: (5 + 0 + 5 + 0) / 4 cm
    assert m["p50"] == pytest.approx(2.5) and m["samples"] == 4


def test_errors_interpolate_the_ground_truth_and_skip_uninitialised_rows():
    gt = np.array([[0.0, 0.0, 1.0], [1.0, 1.0, 1.0], [2.0, 2.0, 3.0]])
    est = np.array([(0.5, 0.6, 1.0, 1, 0, 1), (1.5, np.nan, np.nan, 1, 0, 1), (1.5, 1.5, 2.5, 1, 0, 1),
                    (5.0, 0.0, 0.0, 1, 0, 1)],
                   dtype=[("stamp", float), ("x", float), ("y", float), ("var_x", float), ("cov_xy", float),
                          ("var_y", float)])
    e = evaluation.errors(est, gt)
    assert e.shape == (2, 6)  # NaN row and the row beyond the ground truth are dropped
    assert e[0, 1] == pytest.approx(0.1) and e[0, 2] == pytest.approx(0.0)
    assert e[1, 1] == pytest.approx(0.0) and e[1, 2] == pytest.approx(0.5)


def test_consistency_counts_errors_inside_their_own_95_percent_ellipse():
    # Diagonal covariances: NEES = ex^2 / sxx + ey^2 / syy; the 95 % bound is 5.991.
    err = np.array([[0, 0.1, 0.0, 0.01, 0.0, 0.01],    # NEES 1
                    [0, 0.0, 0.3, 0.01, 0.0, 0.01],    # NEES 9: outside
                    [0, 0.2, 0.2, 0.04, 0.0, 0.01],    # 1 + 4 = 5: inside
                    [0, 0.1, 0.1, 0.01, 0.005, 0.01]])  # correlated: hand-computed below
    c = evaluation.consistency(err)
    det = 0.01 * 0.01 - 0.005 ** 2
    nees4 = (0.01 * 0.01 - 2 * 0.005 * 0.01 + 0.01 * 0.01) / det
    assert c["inside_95"] == pytest.approx(0.75)
    assert c["mean_nees"] == pytest.approx((1 + 9 + 5 + nees4) / 4)


def test_largest_jump_ignores_steps_across_a_reported_reset():
    est = np.array([(0, 0.0, 0.0, 1), (1, 0.1, 0.0, 1), (2, 3.0, 0.0, 2), (3, 3.2, 0.0, 2), (4, np.nan, np.nan, 2)],
                   dtype=[("stamp", float), ("x", float), ("y", float), ("resets", float)])
    assert evaluation.largest_jump(est) == pytest.approx(0.2)


def test_pcrb_with_process_noise_equals_a_kalman_filters_covariance_on_a_moving_tag():
    """q > 0 and a moving tag: the bound of the information recursion (evaluation.pcrb)
    against the covariance recursion of a Kalman filter with the same model, linearised on
    the true trajectory (Joseph form, written here independently), epoch by epoch; and the
    bound tightens with the noise and loosens with q, as it must."""
    anchors = np.array([[0, 0, 1.5], [6, 0, 1.5], [6, 3, 2.0], [0, 3, 1.0]], float)
    t = np.linspace(0.0, 20.0, 201)
    gt = np.column_stack([t, 3.0 + 2.0 * np.sin(0.3 * t), 1.5 + np.sin(0.6 * t)])
    sigma, rate, q, p0 = 0.05, 10.0, 0.5, 2.0
    _, bound = evaluation.pcrb(gt, anchors, 0.3, sigma, rate, q=q, p0=p0)
    dt = 1.0 / rate
    F = np.eye(4)
    F[0, 2] = F[1, 3] = dt
    Q = np.kron(np.eye(2), q * np.array([[dt ** 3 / 3, dt ** 2 / 2], [dt ** 2 / 2, dt]]))
    Q = Q[[0, 2, 1, 3]][:, [0, 2, 1, 3]]  # the block per axis, in [x, y, vx, vy] order
    P = np.eye(4) * p0
    stamps = np.arange(gt[0, 0], gt[-1, 0], dt)
    expected = []
    for k, tk in enumerate(stamps):
        if k:
            P = F @ P @ F.T + Q
        x, y = np.interp(tk, gt[:, 0], gt[:, 1]), np.interp(tk, gt[:, 0], gt[:, 2])
        d = np.column_stack([x - anchors[:, 0], y - anchors[:, 1], 0.3 - anchors[:, 2]])
        H = np.zeros((len(anchors), 4))
        H[:, :2] = d[:, :2] / np.linalg.norm(d, axis=1)[:, None]
        R = np.eye(len(anchors)) * sigma ** 2
        K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
        I_KH = np.eye(4) - K @ H
        P = I_KH @ P @ I_KH.T + K @ R @ K.T
        expected.append(np.sqrt(P[0, 0] + P[1, 1]))
    assert len(bound) == len(expected)
    np.testing.assert_allclose(bound, expected, rtol=1e-9)
    assert evaluation.pcrb(gt, anchors, 0.3, 2 * sigma, rate, q=q, p0=p0)[0] > evaluation.pcrb(
        gt, anchors, 0.3, sigma, rate, q=q, p0=p0)[0]
    assert evaluation.pcrb(gt, anchors, 0.3, sigma, rate, q=4 * q, p0=p0)[0] > evaluation.pcrb(
        gt, anchors, 0.3, sigma, rate, q=q, p0=p0)[0]


def test_pcrb_at_rest_equals_the_accumulated_information():
    anchors = np.array([[0, 0, 1.5], [6, 0, 1.5], [6, 3, 2.0], [0, 3, 1.0]], float)
    gt = np.array([[0.0, 2.0, 1.0], [10.0, 2.0, 1.0]])
    sigma, rate = 0.05, 10.0
    _, bound = evaluation.pcrb(gt, anchors, 0.3, sigma, rate, q=0.0, p0=1.0)
    d = np.column_stack([2.0 - anchors[:, 0], 1.0 - anchors[:, 1], 0.3 - anchors[:, 2]])
    H = np.zeros((4, 4))
    H[:, :2] = d[:, :2] / np.linalg.norm(d, axis=1)[:, None]
    k = len(bound)
    # With q = 0 the velocity is never observed directly by one epoch; compare the bound
    # against the same recursion written as a batch: J_k = F^-T J_{k-1} F^-1 + H^T H / s^2.
    dt = 1.0 / rate
    F = np.eye(4)
    F[0, 2] = F[1, 3] = dt
    J = np.eye(4)
    for i in range(k):
        if i:
            Fi = np.linalg.inv(F)
            J = Fi.T @ J @ Fi
        J = J + H.T @ H / sigma ** 2
    P = np.linalg.inv(J)
    assert bound[-1] == pytest.approx(np.sqrt(P[0, 0] + P[1, 1]), rel=1e-6)
    assert bound[-1] < bound[0]  # information accumulates


def test_evaluate_end_to_end_on_a_simulated_bag(tmp_path):
    bag, _, epochs = simulated_bag(tmp_path, "s9_infinite_two_anchors.yaml", 25.0)
    out = tmp_path / "eval"
    env = dict(os.environ, UWB_TOOLS_DIR=TOOLS)
    proc = subprocess.run([sys.executable, os.path.join(REPO, "scripts", "evaluate"), "--bag", bag, "--config",
                           os.path.join(REPO, "models", "lab_6_anchors_config.yaml"), "--methods",
                           "static,novelty_full", "--output-dir", str(out), "--jobs", "2"],
                          capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stderr
    results = {r["method"]: r for r in json.load(open(out / "results.json"))}
    assert set(results) == {"static", "novelty_full"}
    # The reported metrics are those of replay_bag's CSV against the bag's ground truth.
    est = evaluation.read_estimates(results["novelty_full"]["estimates"])
    assert len(est) == len(epochs) - sum(1 for _, r in epochs if not r)
    recomputed = evaluation.metrics(evaluation.errors(est, bag_io.read_ground_truth(bag)))
    assert results["novelty_full"]["metrics"]["rmse_tot"] == pytest.approx(recomputed["rmse_tot"])
    assert results["novelty_full"]["metrics"]["rmse_tot"] < results["static"]["metrics"]["rmse_tot"]
    assert "mean" in results["novelty_full"]["novelty_summary"]
    assert (out / "results.md").read_text().count("|") > 20
    for fig in ("trajectories.png", "error_pdf_cdf.png", "xy_against_time.png", "novelty_per_anchor.png"):
        assert (out / "figures" / fig).stat().st_size > 5000


def test_replay_bag_rejects_a_missing_bag_and_a_bad_override(tmp_path):
    cfg = os.path.join(REPO, "models", "lab_6_anchors_config.yaml")
    tool = os.path.join(TOOLS, "replay_bag")
    p = subprocess.run([tool, "--bag", str(tmp_path / "none.bag"), "--config", cfg, "--output", str(tmp_path / "o.csv")],
                       capture_output=True, text=True)
    assert p.returncode == 1 and "none.bag" in p.stderr
    p = subprocess.run([tool, "--bag", "x.bag", "--config", cfg, "--output", "o.csv", "--set", "gate_threshold=-2"],
                       capture_output=True, text=True)
    assert p.returncode == 1 and "gate_threshold" in p.stderr
    p = subprocess.run([tool, "--help"], capture_output=True, text=True)
    assert p.returncode == 0 and "stamp,x,y,vx,vy,var_x,cov_xy,var_y" in p.stdout


def test_evaluate_set_changes_the_default_filter_only(tmp_path):
    # evaluate --set: the default Nov-EKF replays with the key, the baselines without it.
    bag, _, _ = simulated_bag(tmp_path, "s9_infinite_two_anchors.yaml", 10.0)
    env = dict(os.environ, UWB_TOOLS_DIR=TOOLS)
    cfg = os.path.join(REPO, "models", "lab_6_anchors_config.yaml")
    rmse = {}
    for name, extra in (("plain", []), ("set", ["--set", "accel_noise_density=5", "--set", "gate_threshold=16"])):
        out = tmp_path / name
        proc = subprocess.run([sys.executable, os.path.join(REPO, "scripts", "evaluate"), "--bag", bag, "--config", cfg,
                               "--methods", "static_robust,novelty_full", "--output-dir", str(out), "--jobs", "1"] + extra,
                              capture_output=True, text=True, env=env)
        assert proc.returncode == 0, proc.stderr
        results = {r["method"]: r["metrics"]["rmse_tot"] for r in json.load(open(out / "results.json"))}
        rmse[name] = results
    assert rmse["set"]["static_robust"] == rmse["plain"]["static_robust"]
    assert rmse["set"]["novelty_full"] != pytest.approx(rmse["plain"]["novelty_full"], rel=1e-3)
    bad = subprocess.run([sys.executable, os.path.join(REPO, "scripts", "evaluate"), "--bag", bag, "--config", cfg,
                          "--output-dir", str(tmp_path / "bad"), "--set", "novelty"], capture_output=True, text=True,
                         env=env)
    assert bad.returncode == 2 and "KEY=VALUE" in bad.stderr


def test_fault_test_correlation_is_one_for_opposite_anchors_of_a_square_and_a_third_for_eight():
    # At the centre of a square of anchors (same height as the tag) the residuals of a bias
    # on one anchor and on the opposite one are identical (correlation 1); with 8 anchors
    # on a circle the largest correlation is 1/3 (P = I - H H^T / 4, diagonal 3/4).
    gt = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    square = np.array([[1.0, 1.0, 0.3], [-1.0, 1.0, 0.3], [-1.0, -1.0, 0.3], [1.0, -1.0, 0.3]])
    assert np.allclose(evaluation.fault_test_correlation(gt, square, 0.3), 1.0, atol=1e-9)
    angles = np.arange(8) * np.pi / 4
    circle = np.column_stack([5 * np.cos(angles), 5 * np.sin(angles), np.full(8, 0.3)])
    assert np.allclose(evaluation.fault_test_correlation(gt, circle, 0.3), 1.0 / 3.0, atol=1e-9)
    # Off-centre the square's opposite anchors are no longer exactly confounded.
    assert evaluation.fault_test_correlation(gt + [0, 0.6, 0.3], square, 0.3).max() < 0.999


def test_range_bias_is_the_median_range_error_against_the_ground_truth():
    anchors = {"A": np.array([0.0, 0.0, 2.0]), "B": np.array([4.0, 0.0, 1.0])}
    gt = np.array([[0.0, 1.0, 1.0], [10.0, 3.0, 2.0]])  # t, x, y; the tag at height 0.5
    def true_range(t, a):
        p = np.array([1.0 + 0.2 * t, 1.0 + 0.1 * t, 0.5])
        return np.linalg.norm(p - anchors[a])
    offsets = {"A": 0.10, "B": 0.30}
    msgs = [(t, [(a, true_range(t, a) + offsets[a]) for a in "AB"] + [("unknown", 99.0)])
            for t in np.arange(0.0, 10.0, 0.5)]
    msgs.append((20.0, [("A", 50.0)]))  # outside the ground truth's span: ignored
    # 20 ranges at 0.10 and 20 at 0.30: the median is their midpoint.
    assert evaluation.range_bias(msgs, gt, anchors, 0.5) == pytest.approx(0.20, abs=1e-9)
    only_a = [(t, [r for r in ranges if r[0] == "A"]) for t, ranges in msgs]
    assert evaluation.range_bias(only_a, gt, anchors, 0.5) == pytest.approx(0.10, abs=1e-9)
    assert np.isnan(evaluation.range_bias([], gt, anchors, 0.5))


def test_heading_errors_against_the_orientation_or_else_the_direction_of_motion():
    # A robot on a circle (radius 1 m, 0.5 rad/s), facing its direction of motion.
    t = np.arange(0.0, 20.0, 0.01)
    x, y, yaw = np.cos(0.5 * t), np.sin(0.5 * t), 0.5 * t + np.pi / 2
    gt = np.column_stack([t, x, y])
    stamps = np.arange(1.0, 19.0, 0.1)
    est_yaw = np.interp(stamps, t, yaw) + 0.1
    est_yaw[:30] = np.nan  # heading not yet known
    estimates = np.zeros(len(stamps), dtype=[("stamp", float), ("x", float), ("yaw", float)])
    estimates["stamp"], estimates["x"], estimates["yaw"] = stamps, 0.0, np.angle(np.exp(1j * est_yaw))
    error, share, source = evaluation.heading_errors(estimates, gt, np.column_stack([t, yaw]))
    assert source == "orientation" and share == pytest.approx(1 - 30 / len(stamps))
    assert np.allclose(error, 0.1, atol=1e-6)  # wrapped across +-pi, no 2 pi jumps
    error, _, source = evaluation.heading_errors(estimates, gt, np.column_stack([t, np.zeros_like(t)]))
    assert source == "direction of motion"
    assert len(error) == len(stamps) - 30 and np.allclose(error, 0.1, atol=1e-3)
    # Standing still: no direction of motion, so nothing to compare with.
    still = np.column_stack([t, np.ones_like(t), np.zeros_like(t)])
    assert len(evaluation.heading_errors(estimates, still, np.empty((0, 2)))[0]) == 0
