"""The simulator's persistent errors (issue 30): a heading drift drawn per run, the truth
sidecar beside each bag (its definitions checked against the odometry it describes), the
sites built on a base site, and shipped scenarios unchanged by the new keys."""
import hashlib
import math
import os
import subprocess

import numpy as np
import pytest

from conftest import REPO
from uwb_novelty_ekf import bag_io, simulated_odometry, simulation_truth, simulator

SCENARIOS = os.path.join(REPO, "cfg", "scenarios")
PE_LAB = os.path.join(SCENARIOS, "persistent_errors", "lab", "site.yaml")


def _lab(**odometry):
    lab = simulator.load_site(PE_LAB)
    lab["odometry"].update(odometry)
    return lab


def _straight(duration=60.0, speed=0.5, rate=100.0):
    """Ground truth of a straight drive along x at constant speed (t, x, y, yaw, vx, vy)."""
    t = np.arange(0.0, duration, 1.0 / rate)
    return np.column_stack([t, speed * t, np.zeros_like(t), np.zeros_like(t), np.full_like(t, speed), np.zeros_like(t)])


def _true_increments(gt, odom):
    """The true forward travel and turn summed over the odometry's span."""
    t = odom[:, 0]
    x, y = np.interp(t, gt[:, 0], gt[:, 1]), np.interp(t, gt[:, 0], gt[:, 2])
    yaw = np.interp(t, gt[:, 0], np.unwrap(gt[:, 3]))
    return float(np.sum(np.hypot(np.diff(x), np.diff(y)))), float(yaw[-1] - yaw[0])


def test_the_heading_drift_is_drawn_per_run_even_for_one_vehicle():
    p = _lab()["odometry"]
    drifts = np.degrees([simulated_odometry.draw_errors(p, seed)[0]["drift"] for seed in range(400)])
    assert len(set(drifts)) == 400
    assert np.std(drifts) == pytest.approx(0.1, rel=0.12) and abs(np.mean(drifts)) < 0.02
    vehicle = dict(p, vehicle_seed=5)
    draws = [simulated_odometry.draw_errors(vehicle, seed)[0] for seed in (1, 2)]
    assert all(draws[0][k] == draws[1][k] for k in ("radius", "ratio", "wheelbase"))
    assert draws[0]["drift"] != draws[1]["drift"]
    for off in (dict(p, heading_drift_sigma=0.0), {k: v for k, v in p.items() if k != "heading_drift_sigma"}):
        assert simulated_odometry.draw_errors(off, 3)[0]["drift"] == 0.0
    assert simulated_odometry.draw_errors(p, 3, errors=False)[0]["drift"] == 0.0
    with pytest.raises(ValueError, match="heading_drift_sigma"):
        simulated_odometry.draw_errors(dict(p, heading_drift_sigma=-0.1), 3)


def test_the_drift_adds_to_the_same_run_slip_episodes_included():
    s = simulator.load_scenario(os.path.join(SCENARIOS, "persistent_errors", "lab", "p3_random_cabinet.yaml"))
    gt = simulator.trajectory(s["trajectory"], s["lab"]["area"], s["lab"]["robot"], 100.0)
    lab = _lab(slip_rate=0.2)  # many slip episodes
    with_drift = simulator.simulate_odometry(gt, lab, seed=9)
    without = simulator.simulate_odometry(gt, _lab(slip_rate=0.2, heading_drift_sigma=0.0), seed=9)
    drift = math.radians(simulation_truth.odometry_truth(lab, 9)["heading_drift_deg_per_s"])
    assert abs(drift) > 1e-4
    # The wheels measure the same travel (the same noise and slip), the heading turns by the drift.
    assert np.array_equal(with_drift[:, 4], without[:, 4])
    assert np.allclose(with_drift[1:, 5] - without[1:, 5], drift, atol=1e-9)
    assert np.allclose(with_drift[:, 3] - without[:, 3], drift * (with_drift[:, 0] - with_drift[0, 0]), atol=1e-9)
    # ... and the slips happened, the drift with them: without the wheel noise, the
    # measured travel differs from the slip-free run's in the episodes only.
    quiet = simulator.simulate_odometry(gt, _lab(slip_rate=0.2, wheel_noise=0.0), seed=9)
    no_slip = simulator.simulate_odometry(gt, _lab(slip_rate=0.0, wheel_noise=0.0), seed=9)
    slipped = np.abs(quiet[:, 4] - no_slip[:, 4]) > 1e-9
    assert 0.05 < slipped.mean() < 0.5
    assert np.allclose(quiet[1:, 5][~slipped[1:]], no_slip[1:, 5][~slipped[1:]], atol=1e-9)


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_the_integrated_heading_error_of_a_straight_run_is_the_truths_drift(seed):
    gt = _straight()
    exact = _lab(wheel_noise=0.0, slip_rate=0.0)
    truth = simulation_truth.odometry_truth(exact, seed)
    odom = simulator.simulate_odometry(gt, exact, seed)
    travel = np.concatenate([[0.0], np.cumsum(odom[1:, 4] * np.diff(odom[:, 0]))])  # the odometry's own
    expected = math.radians(truth["heading_drift_deg_per_s"]) * (odom[:, 0] - odom[0, 0]) + \
        math.radians(truth["heading_drift_deg_per_m"]) * travel
    assert np.allclose(odom[:, 3], expected, atol=1e-9)  # a straight run: no turn to scale
    assert abs(odom[-1, 3]) > math.radians(0.2)
    # With the wheel noise: within four of its sds (its variance grows with the travel).
    noisy = _lab(slip_rate=0.0)
    odom = simulator.simulate_odometry(gt, noisy, seed)
    sd = math.sqrt(2.0) * noisy["odometry"]["wheel_noise"] * math.sqrt(travel[-1]) / noisy["odometry"]["wheelbase"]
    assert abs(odom[-1, 3] - expected[-1]) < 4 * sd


@pytest.mark.parametrize("seed", [5, 6, 7])
def test_the_truths_distance_and_turn_scales_are_the_odometrys(seed):
    s = simulator.load_scenario(os.path.join(SCENARIOS, "persistent_errors", "lab", "p1_rectangle.yaml"))
    gt = simulator.trajectory(s["trajectory"], s["lab"]["area"], s["lab"]["robot"], 100.0)
    for lab, tolerance in ((_lab(wheel_noise=0.0, slip_rate=0.0), 2e-4), (s["lab"], 2e-3)):
        truth = simulation_truth.odometry_truth(lab, seed)
        odom = simulator.simulate_odometry(gt, lab, seed)
        travel, turn = _true_increments(gt, odom)
        measured = float(np.sum(odom[1:, 4] * np.diff(odom[:, 0])))
        assert measured / travel - 1.0 == pytest.approx(truth["distance_scale"], abs=tolerance)
        assert measured * truth["distance_factor"] == pytest.approx(travel, rel=tolerance)
        if lab is s["lab"]:  # with the noise and the slips: the distance only
            continue
        assert abs(truth["distance_scale"]) > 5 * tolerance and abs(truth["turn_scale"]) > 5 * tolerance
        # The heading: the truth's model of m_dyaw summed over the run, and the factor undoes it.
        drift = math.radians(truth["heading_drift_deg_per_m"]) * measured + \
            math.radians(truth["heading_drift_deg_per_s"]) * (odom[-1, 0] - odom[0, 0])
        assert odom[-1, 3] == pytest.approx((1 + truth["turn_scale"]) * turn + drift, abs=1e-6)
        assert truth["turn_factor"] * (odom[-1, 3] - drift) == pytest.approx(turn, abs=1e-6)


def _md5(path):
    with open(path, "rb") as f:
        return hashlib.md5(f.read()).hexdigest()


def _simulate(tmp_path, scenario, name, *extra):
    out = str(tmp_path / name)
    subprocess.run(["/usr/bin/python3", os.path.join(REPO, "scripts", "simulate"), "--scenario", scenario,
                    "--output", out] + list(extra), check=True, capture_output=True)
    return out


# Bags of shipped scenarios simulated before the persistent-error keys (605e2a4): every new
# key is opt-in, so they stay byte-identical (a deliberate change of the simulator's draws
# updates these digests).
SHIPPED = [("s5_rectangle_plate_a2.yaml", ["--odometry", "--duration", "30"], "868622b7820a74ed40cf1a35f056d650"),
           ("compact_array/c1_start_still.yaml", ["--anchors", "4", "--odometry", "--duration", "30"],
            "02d0cb43613949b92a27074f7a9eb2de")]


@pytest.mark.parametrize("scenario, extra, digest", SHIPPED)
def test_absent_or_zero_keys_simulate_todays_bags(tmp_path, scenario, extra, digest):
    path = os.path.join(SCENARIOS, scenario)
    assert _md5(_simulate(tmp_path, path, "absent.bag", *extra)) == digest
    # The same site through `base` with the new keys at 0: the same bytes.
    s = simulator.load_yaml(path)
    site = tmp_path / "site.yaml"
    site.write_text("base: %s\nrange_model: {error_field: {sigma: 0.0, length_scale: 2.0}}\n"
                    "odometry: {heading_drift_sigma: 0.0}\n" % os.path.join(os.path.dirname(path), s["lab"]))
    copy_of = tmp_path / "scenario.yaml"
    copy_of.write_text(open(path).read().replace("lab: %s" % s["lab"], "lab: site.yaml"))
    assert _md5(_simulate(tmp_path, str(copy_of), "zero.bag", *extra)) == digest


def test_simulate_writes_the_runs_truth_beside_its_bag(tmp_path):
    scenario = os.path.join(SCENARIOS, "persistent_errors", "large", "p1_rectangle.yaml")
    bag = _simulate(tmp_path, scenario, "large_1.bag", "--anchors", "4", "--odometry", "--duration", "20")
    path = simulation_truth.truth_path(bag)
    assert path == str(tmp_path / "large_1.truth.yaml")
    text = open(path).read()
    assert text.startswith(simulation_truth.HEADER)
    truth = simulation_truth.read_truth(path)
    s = simulator.load_scenario(scenario)
    run = truth["run"]
    assert (run["scenario"], run["seed"]) == ("pe_large_1", s["seed"])
    assert run["mean_speed_mps"] == pytest.approx(run["distance_m"] / run["duration_s"])
    assert list(truth["range"]["anchors"]) == s["lab"]["anchor_sets"][4]
    field = s["lab"]["range_model"]["error_field"]
    for anchor in s["lab"]["anchors"]:
        row = truth["range"]["anchors"][anchor["id"]]
        assert (row["bias"], row["scale"], row["field_sigma"]) == (anchor["bias"], anchor["scale"], field["sigma"])
        assert row["field_time_constant_s"] == pytest.approx(field["length_scale"] / run["mean_speed_mps"])
        assert 0.0 < row["field_sd_m"] < 3 * field["sigma"]
    assert truth["odometry"] == simulation_truth.odometry_truth(s["lab"], s["seed"])  # floats round-trip
    assert truth["odometry"]["drawn_per"] == "run" and truth["odometry"]["heading_drift_deg_per_s_sd"] == 0.1
    # Without odometry or a field the sidecar says so.
    plain = simulation_truth.read_truth(simulation_truth.truth_path(
        _simulate(tmp_path, os.path.join(SCENARIOS, "s1_line.yaml"), "s1.bag", "--duration", "5")))
    assert "odometry" not in plain
    assert all(a["field_sigma"] == 0.0 and a["field_time_constant_s"] == 0.0 for a in plain["range"]["anchors"].values())


def _ranges_and_odometry(bag):
    import rosbag
    with rosbag.Bag(bag) as b:
        ranges = [(m.header.stamp.to_sec(), tuple((r.anchor_id, r.range) for r in m.ranges))
                  for _, m, _ in b.read_messages(topics=["/uwb/ranges"])]
    return ranges, bag_io.read_odometry(bag), bag_io.read_ground_truth(bag), bag_io.read_ground_truth_yaw(bag)


def _odometry_error(odometry, gt, gt_yaw):
    """Largest distance (m) between the odometry's pose composed with the first true pose
    and the true pose at the odometry's stamps."""
    yaw0 = np.interp(odometry[0, 0], gt_yaw[:, 0], np.unwrap(gt_yaw[:, 1]))
    x0, y0 = (np.interp(odometry[0, 0], gt[:, 0], gt[:, k]) for k in (1, 2))
    x = x0 + math.cos(yaw0) * odometry[:, 1] - math.sin(yaw0) * odometry[:, 2]
    y = y0 + math.sin(yaw0) * odometry[:, 1] + math.cos(yaw0) * odometry[:, 2]
    return float(np.max(np.hypot(x - np.interp(odometry[:, 0], gt[:, 0], gt[:, 1]),
                                 y - np.interp(odometry[:, 0], gt[:, 0], gt[:, 2]))))


def test_exact_odometry_is_the_ground_truth_with_the_same_ranges(tmp_path):
    scenario = os.path.join(SCENARIOS, "persistent_errors", "large", "p1_rectangle.yaml")
    args = ("--anchors", "4", "--odometry", "--duration", "30")
    with_errors = _ranges_and_odometry(_simulate(tmp_path, scenario, "errors.bag", *args))
    exact_bag = _simulate(tmp_path, scenario, "exact.bag", *args, "--exact-odometry")
    exact = _ranges_and_odometry(exact_bag)
    assert exact[0] == with_errors[0] and len(exact[0]) > 100  # the ranges are the same draws
    assert _odometry_error(*exact[1:]) < 0.03  # the integration's own error (8 mm over these 30 s at up to 4 m/s)
    assert _odometry_error(*with_errors[1:]) > 0.2  # the site's errors (2 % distance, 1 % turn, drift, slip)
    truth = simulation_truth.read_truth(simulation_truth.truth_path(exact_bag))["odometry"]
    assert truth["exact"] is True and truth["slip_rate_per_s"] == 0.0
    assert truth["distance_scale"] == truth["turn_scale"] == truth["heading_drift_deg_per_s"] == 0.0
    refused = subprocess.run(["/usr/bin/python3", os.path.join(REPO, "scripts", "simulate"), "--scenario", scenario,
                              "--output", str(tmp_path / "x.bag"), "--exact-odometry"], capture_output=True, text=True)
    assert refused.returncode == 2 and "--exact-odometry needs --odometry" in refused.stderr


def test_a_site_on_a_base_merges_its_sections_and_null_removes_a_key(tmp_path):
    lab = simulator.load_yaml(os.path.join(SCENARIOS, "lab.yaml"))
    site = simulator.load_site(PE_LAB)
    assert site["anchors"] == lab["anchors"] and site["walls"] == lab["walls"]
    assert site["range_model"] == dict(lab["range_model"], error_field=site["range_model"]["error_field"])
    assert site["odometry"]["wheel_radius_sigma"] == 0.02 and site["odometry"]["rate"] == lab["odometry"]["rate"]
    large = simulator.load_site(os.path.join(SCENARIOS, "persistent_errors", "large", "site.yaml"))
    assert "vehicle_seed" not in large["odometry"] and "base" not in large
    assert simulator.load_site(os.path.join(SCENARIOS, "lab.yaml")) == lab
    nested = tmp_path / "nested.yaml"
    nested.write_text("base: %s\nname: nested\nodometry: {heading_drift_sigma: null}\n" % PE_LAB)
    twice = simulator.load_site(str(nested))
    assert twice["name"] == "nested" and "heading_drift_sigma" not in twice["odometry"]
    assert twice["range_model"]["error_field"] == site["range_model"]["error_field"]


def test_the_errors_report_tables_rmse_nees_and_inside_per_bag_with_the_runs_truth(tmp_path):
    import json

    from uwb_novelty_ekf import errors_report

    s = simulator.load_scenario(os.path.join(SCENARIOS, "persistent_errors", "lab", "p1_rectangle.yaml"))
    s["trajectory"]["duration"] = 5.0
    gt = simulator.trajectory(s["trajectory"], s["lab"]["area"], s["lab"]["robot"], 100.0)
    bags = [str(tmp_path / ("run_%d.bag" % i)) for i in (1, 2)]
    truth = simulation_truth.run_truth(s, s["lab"]["anchor_sets"][6], gt, 8, odometry=True)
    simulation_truth.write_truth(simulation_truth.truth_path(bags[0]), truth)

    def results(path, rows):
        with open(path, "w") as f:
            json.dump([{"label": "run_%d" % i, "bag": bags[i - 1], "method": m,
                        "metrics": {"rmse_tot": r, "mean_nees": n, "inside_95": p}}
                       for (m, i), (r, n, p) in rows.items()], f)
        return path

    gt_rows = {("static_oracle", 1): (5.0, 2.0, 0.95), ("static_oracle", 2): (7.0, 2.2, 0.93),
               ("novelty_full", 1): (6.0, 1.2, 0.94), ("novelty_full", 2): (8.0, 2.0, 0.92),
               ("novelty_full_odometry", 1): (3.0, 2.0, 0.95), ("novelty_full_odometry", 2): (4.0, 1.5, 0.91),
               ("a_future_oracle", 1): (2.0, 2.0, 0.95), ("a_future_oracle", 2): (2.0, 2.0, 0.95),
               ("error_oracle", 1): (4.0, 2.0, 0.95), ("error_oracle", 2): (6.0, 3.5, 0.85),
               ("error_oracle_odometry", 1): (2.0, 2.0, 0.95), ("error_oracle_odometry", 2): (3.0, 2.5, 0.93)}
    oracles = ("static_oracle", "error_oracle", "error_oracle_odometry")
    # Without ground truth twice the error, and no oracle rows of its own: the ground truth's.
    ng_rows = {k: (2 * r, n, p) for k, (r, n, p) in gt_rows.items() if k[0] not in oracles}
    pair = (results(str(tmp_path / "gt.json"), gt_rows), results(str(tmp_path / "ng.json"), ng_rows))
    errors_report.report([pair], str(tmp_path))
    text = open(tmp_path / "persistent_errors.md").read()
    assert text.startswith("#### pe_lab_sim:")
    assert "| Nov-EKF (default, constant velocity) | ground truth | 6.0 / 1.20 / 94 % | 8.0 / 2.00 / 92 % | " \
           "7.0 / 1.60 / 93 % |" in text
    assert text.count("true model") == 3 and text.count("a_future_oracle") == 2  # unknown methods follow
    assert text.index("static EKF, true range error model") < text.index("Nov-EKF (default")
    o = truth["odometry"]
    assert "| run_1 | %+.2f %% | %+.2f %% |" % (100 * o["distance_scale"], 100 * o["turn_scale"]) in text
    assert "run_2 |" not in text.split("true errors")[1].split("| target")[0]  # no sidecar, no row
    # Odometry 0.5x constant velocity meets the 0.55x target; a mean NEES of 1.2 is not tight.
    # Beside each target what the oracle given the true error processes reaches: the
    # odometry oracle 2.5 / 5 = 0.50x, the constant-velocity one 85 % inside in one run.
    assert "| odometry <= 0.55x constant velocity (Nov-EKF, calibration: ground truth) | 0.50x | yes | " \
           "0.50x (meets it) |" in text
    assert "Nov-EKF (default, constant velocity) (calibration: ground truth) | NEES 1.20-2.00, 92.0-94.0 % | **no** | " \
           "NEES 2.00-3.50, 85.0-95.0 % (misses it) |" in text
    assert "Nov-EKF + odometry (calibration: ground truth) | NEES 1.50-2.00, 91.0-95.0 % | yes | " \
           "NEES 2.00-2.50, 93.0-95.0 % (meets it) |" in text
    # Within 1.15x the oracle row: 7.0 / 5.0 = 1.40x (no); odometry 3.5 / 2.5 = 1.40x; the
    # self-calibrated rows against the same oracle (it is in the ground-truth results only).
    assert "| within 1.15x its oracle row (Nov-EKF (default, constant velocity) / static EKF, true error model and " \
           "processes (oracle), calibration: ground truth) | 1.40x | **no** | - |" in text
    assert "static EKF + odometry, true error model and processes (oracle), calibration: none) | 2.80x | **no** | - |" \
        in text
    # A calibration with oracle rows of its own is judged against them (they take its other
    # keys); the ranges are rounded to one decimal, so that 98.4 % does not read as 98 %.
    ng_rows.update({("error_oracle", 1): (14.0, 2.0, 0.95), ("error_oracle", 2): (14.0, 2.0, 0.984),
                    ("error_oracle_odometry", 1): (7.0, 2.0, 0.95), ("error_oracle_odometry", 2): (7.0, 2.0, 0.95)})
    errors_report.report([(pair[0], results(str(tmp_path / "ng.json"), ng_rows))], str(tmp_path))
    text = open(tmp_path / "persistent_errors.md").read()
    assert "(oracle), calibration: none) | 1.00x | yes | - |" in text  # 14 / 14 and 7 / 7
    assert "Nov-EKF (default, constant velocity) (calibration: none) | NEES 1.20-2.00, 92.0-94.0 % | **no** | " \
           "NEES 2.00-2.00, 95.0-98.4 % (misses it) |" in text
    # Without any oracle rows: "-" beside the targets, no row against an oracle.
    keep = {k: v for k, v in gt_rows.items() if k[0] not in oracles}
    errors_report.report([(results(str(tmp_path / "gt.json"), keep), results(str(tmp_path / "ng.json"), keep))],
                         str(tmp_path))
    text = open(tmp_path / "persistent_errors.md").read()
    assert "| odometry <= 0.55x constant velocity (Nov-EKF, calibration: ground truth) | 0.50x | yes | - |" in text
    assert "within 1.15x" not in text


def test_the_error_oracle_is_given_the_truths_processes_and_the_default_odometry_noise(tmp_path):
    scenario = os.path.join(SCENARIOS, "persistent_errors", "large", "p1_rectangle.yaml")
    bags = [_simulate(tmp_path, scenario, "large_%d.bag" % i, "--anchors", "4", "--odometry", "--duration", "10",
                      "--seed", str(40 + i)) for i in (1, 2)]
    truths = [simulation_truth.read_truth(simulation_truth.truth_path(b)) for b in bags]
    site = simulator.load_site(os.path.join(SCENARIOS, "persistent_errors", "large", "site.yaml"))
    ids = site["anchor_sets"][4]
    evaluation = pytest.importorskip("uwb_novelty_ekf.evaluation")
    evaluation.error_oracle_methods(site, ids, [simulation_truth.truth_path(b) for b in bags])
    mode, overrides, _ = evaluation.METHODS["error_oracle"]
    assert mode == "static" and evaluation.METHODS["error_oracle_odometry"][1]["motion_model"] == "odometry"
    # The static oracle's true range model, plus the states given the true processes.
    assert overrides["anchor_bias"] == evaluation.METHODS["static_oracle"][1]["anchor_bias"]
    assert float(overrides["range_error_sigma"]) == pytest.approx(site["range_model"]["error_field"]["sigma"])
    taus = [t["range"]["anchors"][a]["field_time_constant_s"] for t in truths for a in ids]
    assert float(overrides["range_error_time_constant"]) == pytest.approx(np.mean(taus), rel=1e-5)
    odometry = truths[0]["odometry"]
    assert float(overrides["odometry_scale_sigma"]) == pytest.approx(odometry["distance_scale_sd"], rel=1e-5)
    assert float(overrides["odometry_drift_sigma"]) == pytest.approx(math.radians(0.1), rel=1e-5)
    defaults = evaluation.core_parameters()
    assert float(overrides["odometry_noise_along"]) == pytest.approx(defaults["odometry_noise_along"]["default"])
    # The default filter given the true odometry processes on its own calibration: the
    # same priors, the calibration's range model and odometry noise (what the states add),
    # and a colour in the figures for every method the oracle adds.
    mode, states, _ = evaluation.METHODS["odometry_states_oracle"]
    assert mode == "novelty_full" and states["motion_model"] == "odometry"
    assert "anchor_bias" not in states and "odometry_noise_along" not in states
    assert all(states[k] == overrides[k] for k in ("odometry_scale_sigma", "odometry_turn_scale_sigma",
                                                   "odometry_drift_sigma"))
    from uwb_novelty_ekf import plots
    assert {"error_oracle", "error_oracle_odometry", "odometry_states_oracle"} <= set(plots.COLOURS)
    # Exact odometry has no error processes: no odometry states for either.
    exact = [_simulate(tmp_path, scenario, "exact_%d.bag" % i, "--anchors", "4", "--odometry", "--duration", "10",
                       "--seed", str(40 + i), "--exact-odometry") for i in (1, 2)]
    evaluation.error_oracle_methods(site, ids, [simulation_truth.truth_path(b) for b in exact])
    for method in ("error_oracle", "odometry_states_oracle"):
        assert "odometry_scale_sigma" not in evaluation.METHODS[method][1]
