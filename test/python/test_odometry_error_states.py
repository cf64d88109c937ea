"""The trainer's odometry error states (odometry_error_states.py, issue 30): each run's
distance scale, turn scale and heading drift fitted from its odometry against its ground
truth, against the simulator's own draws (simulation_truth), and the priors' rule."""
import math
import os

import numpy as np
import pytest

from conftest import REPO
from uwb_novelty_ekf import odometry_error_states, simulation_truth, simulator

SITE = os.path.join(REPO, "cfg", "scenarios", "persistent_errors", "lab")


def _run(seed, **odometry):
    s = simulator.load_scenario(os.path.join(SITE, "train_random_1.yaml"))
    s["trajectory"]["duration"] = 90.0
    lab = s["lab"]
    lab["odometry"].update(odometry)
    gt = simulator.trajectory(s["trajectory"], lab["area"], lab["robot"], 100.0)
    odom = simulator.simulate_odometry(gt, lab, seed=seed)
    return gt, odom, simulation_truth.odometry_truth(lab, seed)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_runs_errors_are_its_simulated_draws(seed):
    # Without the per-metre drift (equal wheels), slip and wheel noise the filter's three
    # terms are the whole model: the fit is the draw.
    gt, odom, truth = _run(seed, wheel_ratio_sigma=0.0, slip_rate=0.0, wheel_noise=0.0)
    k_d, k_t, b = odometry_error_states.run_errors(odom[:, :4], gt[:, :3], gt[:, [0, 3]])
    assert k_d == pytest.approx(truth["distance_scale"], abs=0.001)
    assert k_t == pytest.approx(truth["turn_scale"], abs=0.0005)
    assert b == pytest.approx(math.radians(truth["heading_drift_deg_per_s"]), abs=math.radians(0.002))
    assert abs(truth["distance_scale"]) > 0.005  # the draws are not all zero
    # With the site's wheel noise the scales are still found; the drift of a 90 s run only to
    # about 0.1 deg/s, the size of the drift itself: its heading noise integrates over the
    # run (the prior then holds that uncertainty too).
    gt, odom, truth = _run(seed, wheel_ratio_sigma=0.0, slip_rate=0.0)
    k_d, k_t, b = odometry_error_states.run_errors(odom[:, :4], gt[:, :3], gt[:, [0, 3]])
    assert k_d == pytest.approx(truth["distance_scale"], abs=0.003)
    assert k_t == pytest.approx(truth["turn_scale"], abs=0.003)
    assert b == pytest.approx(math.radians(truth["heading_drift_deg_per_s"]), abs=math.radians(0.15))


def test_a_lever_arm_and_a_noisy_ground_truth_leave_the_scales():
    # The ground truth is the tag's, 0.3 m ahead of the base, with 1 cm of noise (RTK):
    # the base's travel is what the wheels measure.
    gt, odom, truth = _run(2, wheel_ratio_sigma=0.0, slip_rate=0.0, wheel_noise=0.0)
    offset = np.array([0.3, 0.1])
    c, s = np.cos(gt[:, 3]), np.sin(gt[:, 3])
    tag = gt[:, :3].copy()
    tag[:, 1] += c * offset[0] - s * offset[1] + np.random.default_rng(0).normal(0.0, 0.01, len(gt))
    tag[:, 2] += s * offset[0] + c * offset[1] + np.random.default_rng(1).normal(0.0, 0.01, len(gt))
    k_d, k_t, _ = odometry_error_states.run_errors(odom[:, :4], tag, gt[:, [0, 3]], tag_offset=offset)
    assert k_d == pytest.approx(truth["distance_scale"], abs=0.005)
    assert k_t == pytest.approx(truth["turn_scale"], abs=0.002)
    # Without the lever arm the turns on the spot move the "base": the fit is off.
    k_d_wrong, _, _ = odometry_error_states.run_errors(odom[:, :4], tag, gt[:, [0, 3]])
    assert abs(k_d_wrong - truth["distance_scale"]) > 0.01


def test_a_run_standing_still_cannot_tell():
    t = np.arange(0.0, 30.0, 0.02)
    still = np.column_stack([t, np.zeros_like(t), np.zeros_like(t), np.zeros_like(t)])
    assert odometry_error_states.run_errors(still, still[:, :3], still[:, [0, 3]]) is None


def test_the_prior_is_the_runs_rms_raised_to_its_upper_bound(monkeypatch):
    values = [(0.01, 0.0, 0.0), (-0.02, 0.01, 0.001)]
    runs = iter(values + values[:1])
    monkeypatch.setattr(odometry_error_states, "run_errors", lambda *a, **k: next(runs))
    monkeypatch.setattr(odometry_error_states.bag_io, "read_odometry", lambda bag: None)
    monkeypatch.setattr(odometry_error_states.bag_io, "has_topic", lambda bag, topic: True)
    monkeypatch.setattr(odometry_error_states.bag_io, "read_ground_truth_yaw", lambda bag: np.zeros((5, 2)))
    gts = [np.zeros((5, 3))] * 2
    priors = odometry_error_states.calibrate(["a.bag", "b.bag"], gts, log=lambda *_: None)
    factor = math.sqrt(2 / 0.3487)  # chi2_2(0.16) = -2 ln(0.84)
    assert priors["odometry_scale_sigma"] == pytest.approx(factor * math.sqrt((0.01 ** 2 + 0.02 ** 2) / 2), rel=1e-3)
    assert priors["odometry_drift_sigma"] == pytest.approx(factor * math.sqrt(0.001 ** 2 / 2), rel=1e-3)
    assert odometry_error_states.calibrate(["a.bag"], gts[:1], log=lambda *_: None) == {}
