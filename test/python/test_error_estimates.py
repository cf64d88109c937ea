"""The filter's error-state estimates against a simulated run's truth (error_estimates.py,
replay_bag --errors-output; issue 30's "the estimated distance scale within 0.5 % of the
run's true one after 60 s of driving") and that target in evaluate --errors-report."""
import json
import math
import os
import subprocess

import numpy as np
import pytest

from conftest import REPO
from uwb_novelty_ekf import error_estimates, errors_report, evaluation, simulation_truth

PE_LAB = os.path.join(REPO, "cfg", "scenarios", "persistent_errors", "lab")


def test_driving_time_counts_the_time_in_motion_only():
    t = np.arange(0.0, 40.0, 0.01)
    x = np.clip(t - 10.0, 0.0, 20.0) * 0.5  # still for 10 s, 20 s at 0.5 m/s, still again
    gt = np.column_stack([t, x, np.zeros_like(t)])
    driven = error_estimates.driving_time(gt, np.array([5.0, 20.0, 39.0]))
    assert driven == pytest.approx([0.0, 10.0, 20.0], abs=0.05)


def _errors(stamps, scale, sd):
    rows = np.zeros(len(stamps), dtype=[("stamp", float), ("distance_scale", float), ("distance_scale_sd", float)])
    rows["stamp"], rows["distance_scale"], rows["distance_scale_sd"] = stamps, scale, sd
    return rows


def test_the_distance_scale_is_judged_after_the_driving_time_or_at_the_runs_end():
    t = np.arange(0.0, 100.0, 0.01)
    gt = np.column_stack([t, np.clip(t - 20.0, 0.0, None), np.zeros_like(t)])  # moves from 20 s on
    stamps = np.arange(0.0, 100.0, 0.1)
    scale = np.where(stamps < 80.0, 0.05, 0.02)  # settles to the truth (0.02) at 80 s, 60 s of driving
    got = error_estimates.distance_scale_after(_errors(stamps, scale, 0.003), gt, 0.02)
    assert got["distance_scale_error"] == pytest.approx(0.0) and got["driving_s"] == pytest.approx(60.0, abs=0.2)
    # Not 60 s of driving in the run: its last estimate; never estimated: None.
    got = error_estimates.distance_scale_after(_errors(stamps, scale, 0.003), gt, 0.02, driving=500.0)
    assert got["driving_s"] == pytest.approx(80.0, abs=0.2) and got["distance_scale_error"] == pytest.approx(0.0)
    assert error_estimates.distance_scale_after(_errors(stamps, np.nan, np.nan), gt, 0.02) is None


def _without_the_field(tmp_path):
    """The persistent_errors lab's figure-8 run (its odometry errors drawn for the run, a
    +1.05 % distance scale) on the site without its range error field and its walls' and
    floor's reflections: what the distance scale state finds when the range model is right.
    (With the reflections and the true biases alone the ranges are long by the multipath a
    calibration would take, the path shrinks, and the scale comes out 1.3 % low, with
    exact odometry too.)"""
    (tmp_path / "site.yaml").write_text("base: %s\nwall_reflection: 0.0\nfloor_reflection: 0.0\n"
                                        "range_model: {error_field: null}\n" % os.path.join(PE_LAB, "site.yaml"))
    scenario = (open(os.path.join(PE_LAB, "p2_infinite_plate_a2.yaml")).read()
                .replace("lab: site.yaml", "lab: %s" % (tmp_path / "site.yaml")))
    (tmp_path / "run.yaml").write_text(scenario)
    return str(tmp_path / "run.yaml")


def test_replay_bag_writes_the_error_states_and_finds_the_runs_distance_scale(tmp_path):
    bag, site = str(tmp_path / "pe_lab_2.bag"), str(tmp_path / "config.yaml")
    subprocess.run(["/usr/bin/python3", os.path.join(REPO, "scripts", "simulate"), "--scenario",
                    _without_the_field(tmp_path), "--output", bag, "--odometry", "--config-output", site],
                   check=True, capture_output=True)
    truth = simulation_truth.read_truth(simulation_truth.truth_path(bag))
    anchors = truth["range"]["anchors"]
    model = {"anchor_bias": "[%s]" % ",".join("%.6f" % a["bias"] for a in anchors.values()),
             "anchor_scale": "[%s]" % ",".join("%.6f" % a["scale"] for a in anchors.values()),
             "motion_model": "odometry", "range_error_sigma": "0.02", "range_error_time_constant": "3"}
    o = truth["odometry"]
    states = {"odometry_scale_sigma": "%.6g" % o["distance_scale_sd"],
              "odometry_turn_scale_sigma": "%.6g" % o["turn_scale_sd"],
              "odometry_drift_sigma": "%.6g" % math.radians(o["heading_drift_deg_per_s_sd"])}
    gt = np.array(evaluation.bag_io.read_ground_truth(bag))
    evaluation.run_replay_bag(bag, site, "static", dict(model, **states), str(tmp_path / "with"), errors=True)
    rows = error_estimates.read_errors(str(tmp_path / "with_errors.csv"))
    ids = list(anchors)
    assert rows.dtype.names[:7] == ("stamp", "distance_scale", "distance_scale_sd", "turn_scale", "turn_scale_sd",
                                    "heading_drift", "heading_drift_sd")
    assert rows.dtype.names[7:] == tuple(n for a in ids for n in ("range_error_%s" % a, "range_error_sd_%s" % a))
    assert np.isfinite(rows["range_error_sd_%s" % ids[0]]).mean() > 0.9  # the anchors' states, once heard
    got = error_estimates.distance_scale_after(rows, gt, o["distance_scale"])
    # The run's 60 s of driving: its own +1.05 % found to within 0.5 % (0.07 % here), inside
    # 2 sd of what the filter reports (the draw is far from 0: the test could not pass by
    # leaving the state at its prior).
    assert abs(o["distance_scale"]) > 0.005
    assert got["driving_s"] > 55.0
    assert abs(got["distance_scale_error"]) < 0.005 and abs(got["distance_scale_error"]) < 2 * got["distance_scale_sd"]
    # A state whose prior sd is 0 is not modelled: NaN, not "0 +- 0", beside the others.
    evaluation.run_replay_bag(bag, site, "static", dict(model, **dict(states, odometry_drift_sigma="0")),
                              str(tmp_path / "no_drift"), errors=True)
    no_drift = error_estimates.read_errors(str(tmp_path / "no_drift_errors.csv"))
    assert np.isnan(no_drift["heading_drift"]).all() and np.isnan(no_drift["heading_drift_sd"]).all()
    assert np.isfinite(no_drift["distance_scale"]).any() and np.isfinite(no_drift["turn_scale_sd"]).any()
    # Without the odometry states: no estimate, and the row says so.
    evaluation.run_replay_bag(bag, site, "static", model, str(tmp_path / "without"), errors=True)
    assert error_estimates.distance_scale_after(error_estimates.read_errors(str(tmp_path / "without_errors.csv")),
                                                gt, o["distance_scale"]) is None
    # The least-squares baseline has no states: refused, with a usage error.
    proc = subprocess.run([evaluation.find_tool("replay_bag"), "--bag", bag, "--config", site, "--output",
                           str(tmp_path / "ls.csv"), "--least-squares", "--errors-output", str(tmp_path / "e.csv")],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "least-squares baseline has no error states" in proc.stderr
    # evaluate judges the distance scale on the odometry rows and writes the error states'
    # CSV for them only.
    calibrated = str(tmp_path / "calibrated.yaml")
    with open(calibrated, "w") as f:
        f.write(open(site).read() + "".join("%s: %s\n" % kv for kv in dict(model, **states).items()
                                            if kv[0] != "motion_model"))
    for method, judged in (("static_robust_odometry", True), ("static_robust", False)):
        out = evaluation.evaluate_bag((bag, calibrated, method, str(tmp_path), "pe_lab_2"))
        assert os.path.exists(out["estimates"][:-len(".csv")] + "_errors.csv") == judged
        assert ("distance_scale" in out["metrics"]) == judged
        if judged:
            assert abs(out["metrics"]["distance_scale"]["distance_scale_error"]) < 0.005


def test_the_errors_report_judges_the_distance_scale_beside_the_oracles(tmp_path):
    def results(path, rows):
        with open(path, "w") as f:
            json.dump([{"label": "run_%d" % i, "bag": "run_%d.bag" % i, "method": m,
                        "metrics": {"rmse_tot": 5.0, "mean_nees": 2.0, "inside_95": 0.95, "distance_scale": s}}
                       for (m, i), s in rows.items()], f)
        return path

    def scale(error, sd=0.004, truth=0.01):
        return {"distance_scale_error": error, "distance_scale_sd": sd, "driving_s": 60.0, "true_distance_scale": truth}

    gt = {("novelty_full_odometry", 1): scale(0.001), ("novelty_full_odometry", 2): scale(-0.006),
          ("error_oracle_odometry", 1): scale(0.002), ("error_oracle_odometry", 2): scale(-0.004),
          ("novelty_full", 1): None, ("novelty_full", 2): None}
    ng = {("novelty_full_odometry", 1): None, ("novelty_full_odometry", 2): scale(0.001),
          ("novelty_full", 1): None, ("novelty_full", 2): None}
    errors_report.report([(results(str(tmp_path / "gt.json"), gt), results(str(tmp_path / "ng.json"), ng))],
                         str(tmp_path))
    text = open(tmp_path / "persistent_errors.md").read()
    row = "| the estimated distance scale within 0.5 % of the run's true one after 60 s of driving (Nov-EKF + odometry, "
    assert row + "calibration: ground truth) | |error| 0.10-0.60 % (reported sd 0.40-0.40 %; the runs' true |scale| " \
        "1.00-1.00 %, after 60.00-60.00 s of driving) | **no** | |error| 0.20-0.40 % (reported sd 0.40-0.40 %; the " \
        "runs' true |scale| 1.00-1.00 %, after 60.00-60.00 s of driving) (meets it) |" in text
    # Not estimated in a run: said so; an oracle without the states shows "-", not a miss.
    assert row + "calibration: none) | not estimated in 1 of 2 runs (no distance scale state) | **no** | " \
        "|error| 0.20-0.40 %" in text
    gt = {k: (None if k[0] == "error_oracle_odometry" else v) for k, v in gt.items()}
    errors_report.report([(results(str(tmp_path / "gt.json"), gt), results(str(tmp_path / "ng.json"), ng))],
                         str(tmp_path))
    text = open(tmp_path / "persistent_errors.md").read()
    assert row + "calibration: ground truth) | |error| 0.10-0.60 %" in text
    assert "after 60.00-60.00 s of driving) | **no** | - |" in text
