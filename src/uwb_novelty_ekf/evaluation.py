"""Replay evaluation: runs replay_bag (the C++ filter) over bags in several modes, aligns
the estimates with ground truth, computes the paper's metrics, and the posterior
Cramer-Rao bound of the simulated line-of-sight scenarios."""
import csv
import os
import subprocess
import tempfile

import numpy as np

from . import bag_io, error_estimates

# Methods compared: the paper's filters (its constants: paper_defaults), the baselines,
# and the default filter. name -> (replay mode, config overrides, label). Every method
# except the paper's gets the site calibration from the model's sidecar (replay_bag
# applies it in static mode too), so that a baseline is as well calibrated as the Nov-EKF
# and the comparison isolates what novelty adds.
PAPER = {"paper_defaults": "true"}
PLAIN = {"robust_threshold": "0", "recovery_timeout": "0", "covariance_scaling": "0",
         "consistency_threshold": "0"}  # calibrated, nothing robust
METHODS = {
    "static": ("static", PAPER, "static EKF (paper)"),
    "static_gated": ("static", dict(PAPER, gate_threshold="9", recovery_timeout="2"), "static EKF + gate (9)"),
    "static_calibrated": ("static", PLAIN, "static EKF, calibrated biases + noise"),
    "static_calibrated_gated": ("static", dict(PLAIN, gate_threshold="9", recovery_timeout="2"),
                                "static EKF, calibrated + gate (9)"),
    "static_robust": ("static", {}, "static EKF, calibrated + robust (defaults)"),
    "least_squares": ("least_squares", {}, "per-epoch least squares (calibrated)"),
    "novelty_cov": ("novelty_cov", PAPER, "Nov-EKF (paper), covariance only"),
    "novelty_full_paper": ("novelty_full", PAPER, "Nov-EKF (paper)"),
    "novelty_full": ("novelty_full", {}, "Nov-EKF (default: calibrated + robust)"),
    # the same two filters with the robot's wheel odometry as the motion model
    # (bags with /odom; without it they are the constant-velocity filters).
    "static_robust_odometry": ("static", {"motion_model": "odometry"}, "static EKF, calibrated + robust + odometry"),
    "novelty_full_odometry": ("novelty_full", {"motion_model": "odometry"}, "Nov-EKF + odometry"),
}
# Methods that need the bag's odometry; evaluate runs them only on bags that have it.
ODOMETRY_METHODS = ["static_robust_odometry", "novelty_full_odometry"]


def override_default_filter(overrides):
    """evaluate --set: configuration keys (KEY -> VALUE text) for the default Nov-EKF only,
    e.g. to judge a setting against the unchanged baselines. Call before run_jobs (the
    worker processes are forked and inherit METHODS)."""
    mode, base, label = METHODS["novelty_full"]
    METHODS["novelty_full"] = (mode, dict(base, **overrides), label)


# The baselines the default Nov-EKF must not lose to (the rule: never worse than a simple
# robust filter), and the calibrated static ones it must beat where novelty matters.
BASELINES = ["static", "static_gated", "static_calibrated", "static_calibrated_gated", "static_robust", "least_squares"]
CALIBRATED_STATIC = ["static_calibrated", "static_calibrated_gated", "static_robust"]
CHI2_2DOF_95 = 5.991464547107979  # 95 % quantile of chi-square with 2 degrees of freedom


def find_tool(name):
    if os.environ.get("UWB_TOOLS_DIR"):
        return os.path.join(os.environ["UWB_TOOLS_DIR"], name)
    try:
        return subprocess.check_output(["catkin_find", "--first-only", "uwb_novelty_ekf", name], text=True).strip()
    except (OSError, subprocess.CalledProcessError):
        raise RuntimeError("cannot find the %s executable: build the workspace and source devel/setup.bash, "
                           "or set UWB_TOOLS_DIR" % name)


def config_value(config_path, key, default):
    import yaml

    with open(config_path) as f:
        return yaml.safe_load(f).get(key, default)


_CORE_PARAMETERS = None


def core_parameters():
    """The core's table of scalar parameters ({key: {default, min, max}}), from the C++
    side itself (list_parameters): the Python side keeps no copy of a default."""
    global _CORE_PARAMETERS
    if _CORE_PARAMETERS is None:
        import yaml

        _CORE_PARAMETERS = yaml.safe_load(subprocess.check_output([find_tool("list_parameters")], text=True))
    return _CORE_PARAMETERS


def run_replay_bag(bag, config, mode, overrides, base, novelty=False, errors=False):
    """Runs replay_bag (mode "least_squares": its --least-squares baseline) with
    `overrides` as --set KEY=VALUE, writing base.csv and, with novelty, base_novelty.csv,
    with errors base_errors.csv (the error states' estimates; not for the baseline).
    Returns (estimates CSV path, novelty CSV path or None, replay_bag's summary line)."""
    cmd = [find_tool("replay_bag"), "--bag", bag, "--config", config, "--output", base + ".csv"]
    cmd += ["--least-squares", "--mode", "static"] if mode == "least_squares" else ["--mode", mode]
    for key, value in overrides.items():
        cmd += ["--set", "%s=%s" % (key, value)]
    novelty = novelty and mode != "least_squares"
    if novelty:
        cmd += ["--novelty-output", base + "_novelty.csv"]
    if errors and mode != "least_squares":
        cmd += ["--errors-output", base + "_errors.csv"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError("replay_bag failed on %s (%s): %s" % (bag, mode, proc.stderr.strip()))
    summary = [l for l in proc.stderr.splitlines() if "real time" in l]
    return base + ".csv", (base + "_novelty.csv" if novelty else None), (summary[0] if summary else "")


def replay(bag, config, method, work_dir, novelty=False, errors=False):
    """run_replay_bag for one of METHODS."""
    mode, overrides, _ = METHODS[method]
    base = os.path.join(work_dir, "%s__%s" % (os.path.splitext(os.path.basename(bag))[0], method))
    return run_replay_bag(bag, config, mode, overrides, base, novelty, errors)


def read_ranges(path):
    """replay_bag's --novelty-output as a dict of column arrays (anchor ids as strings)."""
    d = np.atleast_1d(np.genfromtxt(path, delimiter=",", names=True, dtype=None, encoding="utf-8"))
    out = {k: d[k] for k in d.dtype.names}
    out["anchor_id"] = np.array([str(a) for a in out["anchor_id"]])  # numeric ids ("105") parse as numbers
    return out


def read_estimates(path):
    d = np.genfromtxt(path, delimiter=",", names=True)
    return np.atleast_1d(d)


def odometry_engagement(est_csv, after=60.0):
    """Share of the estimates made by the odometry model, of those more than `after`
    seconds after the first estimate (replay_bag's motion column); None without estimates."""
    stamps, motion = [], []
    with open(est_csv) as f:
        for r in csv.DictReader(f):
            if r["x"] not in ("nan", "") and r.get("motion"):
                stamps.append(float(r["stamp"]))
                motion.append(r["motion"])
    if not stamps:
        return None
    late = np.array(stamps) > stamps[0] + after
    return float(np.mean(np.array(motion)[late] == "odometry")) if late.any() else None


def oracle_method(site, anchor_ids):
    """The static EKF given the simulator's true range error model (a site file's anchors:
    bias, scale, and the white noise los_sigma): the reference a calibration is measured
    against. The floor and wall reflections' bias is not in it (the simulator has no
    closed form of it), nor the calibration's range error states (range_error_sigma 0: the
    oracle knows the constant model only; the one given the true error processes is issue
    30's error oracle)."""
    anchors = {a["id"]: a for a in site["anchors"]}
    missing = [a for a in anchor_ids if a not in anchors]
    if missing:
        raise ValueError("oracle: anchors %s are not in the site file" % missing)
    fmt = lambda key: "[" + ",".join("%.6f" % anchors[a].get(key, 0.0) for a in anchor_ids) + "]"
    overrides = {"anchor_bias": fmt("bias"), "anchor_scale": fmt("scale"), "range_model_uncertainty": "[]",
                 "static_variance": "%.8g" % site["range_model"]["los_sigma"] ** 2, "range_error_sigma": "0"}
    METHODS["static_oracle"] = ("static", overrides, "static EKF, true range error model (oracle)")


def _odometry_state_priors(odometry, default_noise=True):
    """--set overrides: the truth's spreads of the odometry errors as the odometry error
    states' priors, with default_noise the core's default odometry noise (a calibration's,
    inflated for the errors the states now carry, would count them twice); {} without the
    truth's, and for exact odometry (simulate --exact-odometry: its errors are 0, not drawn)."""
    if "distance_scale_sd" not in odometry or odometry.get("exact"):
        return {}
    out = {"odometry_scale_sigma": "%.6g" % odometry["distance_scale_sd"],
           "odometry_turn_scale_sigma": "%.6g" % odometry["turn_scale_sd"],
           "odometry_drift_sigma": "%.6g" % np.radians(odometry["heading_drift_deg_per_s_sd"])}
    if default_noise:
        for key in ("odometry_noise_along", "odometry_noise_across", "odometry_noise_turn", "odometry_noise_drift"):
            out[key] = "%.8g" % core_parameters()[key]["default"]
    return out


def error_oracle_methods(site, anchor_ids, truth_paths):
    """Issue 30's oracle: static_oracle's true range error model with the error states
    given the simulator's true processes: each anchor's error-field sd and its time constant
    (length scale / the run's mean speed, averaged over the runs' truth files), and, where
    the odometry errors are drawn per run, their spreads as the odometry error states'
    priors with the core's default odometry noise (a calibration's inflated one stood in for
    them). Adds error_oracle and error_oracle_odometry, and odometry_states_oracle: the
    default Nov-EKF + odometry with its calibration (its odometry noise too), given the true
    odometry error processes as states: what the states add to the calibrated filter."""
    import yaml

    oracle_method(site, anchor_ids)
    truths = []
    for path in truth_paths:
        with open(path) as f:
            truths.append(yaml.safe_load(f))
    fields = [t["range"]["anchors"][a] for t in truths for a in anchor_ids]
    overrides = dict(METHODS["static_oracle"][1])
    overrides["range_error_sigma"] = "%.6g" % np.mean([f["field_sigma"] for f in fields])
    overrides["range_error_time_constant"] = "%.6g" % np.mean([f["field_time_constant_s"] for f in fields])
    odometry = truths[0].get("odometry") or {}
    if odometry.get("drawn_per") == "run":
        overrides.update(_odometry_state_priors(odometry))
    METHODS["odometry_states_oracle"] = ("novelty_full", dict(_odometry_state_priors(odometry, default_noise=False),
                                                              motion_model="odometry"),
                                         "Nov-EKF + odometry, its calibration + the true odometry error processes as states")
    METHODS["error_oracle"] = ("static", overrides, "static EKF, true error model and processes (oracle)")
    METHODS["error_oracle_odometry"] = ("static", dict(overrides, motion_model="odometry"),
                                        "static EKF + odometry, true error model and processes (oracle)")
    # (errors_report.ERROR_ORACLE_LABELS names them where --error-oracle did not run)


def read_novelty(path):
    rows = []
    with open(path) as f:
        for r in csv.DictReader(f):
            rows.append(r)
    return rows


def errors(estimates, gt):
    """Per estimate (after initialisation, inside the ground truth's span): stamp, ex, ey,
    var_x, cov_xy, var_y."""
    ok = np.isfinite(estimates["x"]) & np.isfinite(estimates["y"])
    stamps = estimates["stamp"][ok]
    xy = bag_io.interpolate_ground_truth(gt, stamps)
    inside = np.isfinite(xy[:, 0])
    return np.column_stack([stamps[inside], estimates["x"][ok][inside] - xy[inside, 0],
                            estimates["y"][ok][inside] - xy[inside, 1], estimates["var_x"][ok][inside],
                            estimates["cov_xy"][ok][inside], estimates["var_y"][ok][inside]])


CHI2_2DOF_99 = 9.210340371976184  # 99 % quantile of chi-square with 2 degrees of freedom


def nees(err):
    """Each estimate's normalised estimation error squared (inf where its covariance is singular)."""
    ex, ey, sxx, sxy, syy = err[:, 1], err[:, 2], err[:, 3], err[:, 4], err[:, 5]
    det = sxx * syy - sxy ** 2
    ok = np.isfinite(det) & (det > 0)
    n = np.full(len(ex), np.inf)
    n[ok] = (syy[ok] * ex[ok] ** 2 - 2 * sxy[ok] * ex[ok] * ey[ok] + sxx[ok] * ey[ok] ** 2) / det[ok]
    return n


def consistency(err):
    """Whether the reported covariance contains the error: the share of estimates whose
    error lies inside their own 95 % ellipse (ideal 0.95) and the mean NEES (ideal 2)."""
    n = nees(err)
    ok = np.isfinite(n)
    return {"inside_95": float(np.mean(n <= CHI2_2DOF_95)), "mean_nees": float(np.mean(n[ok])) if ok.any()
            else float("nan")}


def initialisation_metrics(err, gt, moving_speed=error_estimates.MOVING_SPEED):
    """How the filter started: the longest stretch (s) of published estimates whose error
    lies outside their own 99 % ellipse (a confident wrong fix), and the time (s) from the
    robot's first motion (ground-truth speed above `moving_speed` m/s, a standing robot's
    noise level) to the first estimate inside its 99 % ellipse (0 when the fix before the
    motion already was); the first estimate's time from the bag's start."""
    if not len(err):
        return {}
    outside = nees(err) > CHI2_2DOF_99
    longest, start = 0.0, None
    for t, o in zip(err[:, 0], outside):
        if o and start is None:
            start = t
        if not o and start is not None:
            longest, start = max(longest, t - start), None
    if start is not None:
        longest = max(longest, err[-1, 0] - start)
    speed = np.hypot(np.gradient(gt[:, 1], gt[:, 0]), np.gradient(gt[:, 2], gt[:, 0]))
    moving = gt[np.argmax(speed > moving_speed), 0] if np.any(speed > moving_speed) else gt[0, 0]
    good = err[~outside, 0]
    first_good = good[0] if len(good) else float("nan")
    return {"longest_outside_99_s": float(longest), "first_estimate_s": float(err[0, 0] - gt[0, 0]),
            "correct_fix_after_motion_s": float(max(first_good - moving, 0.0))}


def largest_jump(estimates):
    """Largest position change (m) between consecutive estimates of one message each,
    where the filter reported no reset in between (the `resets` column)."""
    x, y = estimates["x"], estimates["y"]
    resets = estimates["resets"] if "resets" in estimates.dtype.names else np.zeros(len(x))
    ok = np.isfinite(x[1:]) & np.isfinite(x[:-1]) & (resets[1:] == resets[:-1])
    if not ok.any():
        return 0.0
    return float(np.max(np.hypot(np.diff(x), np.diff(y))[ok]))


def heading_errors(estimates, gt, gt_yaw, min_speed=0.1, window=0.25):
    """Errors (rad, wrapped) of the estimates' heading (the `yaw` column; NaN while it is
    unknown) against the ground truth's: its orientation when it has one (not the same
    everywhere), else its direction of motion (over +-`window` s, where it moves at least
    `min_speed` m/s). Returns (errors of the estimates with a heading and a reference, share
    of the estimates with a heading, "orientation" | "direction of motion")."""
    yaw = estimates["yaw"] if "yaw" in (estimates.dtype.names or ()) else np.full(len(estimates), np.nan)
    known = np.isfinite(yaw) & np.isfinite(estimates["x"])
    t = estimates["stamp"][known]
    if len(gt_yaw) > 1 and np.ptp(gt_yaw[:, 1]) > 1e-9:
        source = "orientation"
        inside = (t >= gt_yaw[0, 0]) & (t <= gt_yaw[-1, 0])
        reference = np.interp(t, gt_yaw[:, 0], np.unwrap(gt_yaw[:, 1]))
    else:
        source = "direction of motion"
        after = bag_io.interpolate_ground_truth(gt, t + window)
        before = bag_io.interpolate_ground_truth(gt, t - window)
        step = after - before
        inside = np.isfinite(step[:, 0]) & (np.hypot(step[:, 0], step[:, 1]) >= min_speed * 2 * window)
        reference = np.arctan2(step[:, 1], step[:, 0])
    error = np.angle(np.exp(1j * (yaw[known][inside] - reference[inside])))
    return error, float(np.mean(known)) if len(known) else 0.0, source


def metrics(err):
    """The paper's RMSE/MAE (cm) plus p50/p95 of the Euclidean error. RMSE_tot =
    sqrt(RMSE_x^2 + RMSE_y^2); MAE_tot = mean Euclidean error."""
    ex, ey = err[:, 1], err[:, 2]
    e = np.hypot(ex, ey)
    cm = 100.0
    return {
        "rmse_x": cm * float(np.sqrt(np.mean(ex ** 2))), "rmse_y": cm * float(np.sqrt(np.mean(ey ** 2))),
        "rmse_tot": cm * float(np.sqrt(np.mean(ex ** 2 + ey ** 2))),
        "mae_x": cm * float(np.mean(np.abs(ex))), "mae_y": cm * float(np.mean(np.abs(ey))),
        "mae_tot": cm * float(np.mean(e)),
        "p50": cm * float(np.percentile(e, 50)), "p95": cm * float(np.percentile(e, 95)),
        "samples": int(len(e)),
    }


def novelty_summary(novelty_rows):
    """Mean score over the ranges that got one (the analogue of the paper's Table 1), and
    per anchor."""
    scores = {}
    for r in novelty_rows:
        s = float(r["score"])
        if np.isfinite(s):
            scores.setdefault(r["anchor_id"], []).append(s)
    every = [s for v in scores.values() for s in v]
    return {"mean": float(np.mean(every)) if every else float("nan"),
            "per_anchor": {a: float(np.mean(v)) for a, v in sorted(scores.items())}}


def anchor_coverage(novelty_rows, gt):
    """Per anchor of the replay's per-range rows: {anchor: (ranges, used, share of the messages
    with a used range, share of the driven cells where it had one)} (partial_vectors.coverage
    over the ground truth's positions at the messages' stamps)."""
    from . import partial_vectors

    stamps = np.array(sorted({float(r["stamp"]) for r in novelty_rows}))
    anchors = sorted({r["anchor_id"] for r in novelty_rows})
    if len(stamps) == 0 or len(gt) < 2:
        return {}
    row_of, col_of = {t: i for i, t in enumerate(stamps)}, {a: j for j, a in enumerate(anchors)}
    heard = np.zeros((len(stamps), len(anchors)), bool)
    counts = {a: [0, 0] for a in anchors}
    for r in novelty_rows:
        counts[r["anchor_id"]][0] += 1
        if r["used"] == "1":
            counts[r["anchor_id"]][1] += 1
            heard[row_of[float(r["stamp"])], col_of[r["anchor_id"]]] = True
    xy = bag_io.interpolate_ground_truth(gt, stamps)
    ok = np.all(np.isfinite(xy), axis=1)
    cover = partial_vectors.coverage(heard[ok], xy[ok]) if ok.any() else [(0, 0.0, 0.0)] * len(anchors)
    return {a: (counts[a][0], counts[a][1], share, cells) for a, (_, share, cells) in zip(anchors, cover)}


def median_nominal_score(ranges):
    """Median score of the ranges the filter used (read_ranges' columns): on a run that is
    mostly nominal, the score of a nominal range, whatever the few NLoS ones do."""
    used = (ranges["used"] == 1) & np.isfinite(ranges["score"])
    return float(np.median(ranges["score"][used])) if np.any(used) else float("nan")


def evaluate_bag(job):
    """One (bag, config, method) job for a process pool. Returns a result dict."""
    bag, config, method, work_dir, label = job
    # The error states' CSV only where its distance scale is judged: odometry rows of a bag
    # whose truth has the run's odometry errors.
    truth_odometry = (error_estimates.truth_odometry(bag)
                      if METHODS[method][1].get("motion_model") == "odometry" else None)
    est_csv, nov_csv, summary = replay(bag, config, method, work_dir, novelty=(method == "novelty_full"),
                                       errors=truth_odometry is not None)
    gt = bag_io.read_ground_truth(bag)
    out = {"bag": bag, "label": label, "method": method, "estimates": est_csv, "novelty": nov_csv,
           "replay_summary": summary}
    if len(gt) < 2:
        out["metrics"] = None  # no ground truth: estimates only
    else:
        estimates = read_estimates(est_csv)
        err = errors(estimates, gt)
        out["metrics"] = metrics(err) if len(err) else None
        if out["metrics"]:
            out["metrics"].update(consistency(err))
            out["metrics"]["max_jump"] = 100.0 * largest_jump(estimates)
            out["metrics"].update(initialisation_metrics(err, gt))
            heading, share, source = heading_errors(estimates, gt, bag_io.read_ground_truth_yaw(bag))
            out["metrics"].update({"heading_known": share, "heading_reference": source, "heading_rmse_deg":
                                   float(np.degrees(np.sqrt(np.mean(heading ** 2)))) if len(heading) else None,
                                   "odometry_engaged": odometry_engagement(est_csv)})
            errors_csv = est_csv[:-len(".csv")] + "_errors.csv"  # run_replay_bag's base_errors.csv
            if truth_odometry is not None and os.path.exists(errors_csv):
                out["metrics"]["distance_scale"] = error_estimates.distance_scale_after(
                    error_estimates.read_errors(errors_csv), gt, truth_odometry["distance_scale"])
    if nov_csv:
        rows = read_novelty(nov_csv)
        out["novelty_summary"] = novelty_summary(rows)
        out["anchor_coverage"] = anchor_coverage(rows, gt)
    return out


def run_jobs(jobs, processes, desc="replaying"):
    from concurrent.futures import ProcessPoolExecutor

    from tqdm import tqdm

    results = []
    with ProcessPoolExecutor(max_workers=processes) as pool:
        for r in tqdm(pool.map(evaluate_bag, jobs), total=len(jobs), desc=desc, unit="run"):
            results.append(r)
    return results


# --------------------------------------------------------------------------- geometry

def trajectory_epochs(gt, rate):
    """Stamps at `rate` Hz over the ground truth's span and the true (x, y) at each."""
    t = np.arange(gt[0, 0], gt[-1, 0], 1.0 / rate)
    return t, np.interp(t, gt[:, 0], gt[:, 1]), np.interp(t, gt[:, 0], gt[:, 2])


def range_directions(x, y, anchors, tag_height):
    """Planar part of each range's Jacobian at the tag (x, y, tag_height): one row per
    anchor, the direction from the anchor to the tag divided by the 3D range."""
    d = np.column_stack([x - anchors[:, 0], y - anchors[:, 1], tag_height - anchors[:, 2]])
    return d[:, :2] / np.linalg.norm(d, axis=1)[:, None]


def fault_test_correlation(gt, anchors, tag_height, rate=10.0):
    """How well one epoch's ranges can tell which anchor is blocked, along the true
    trajectory: per epoch, the largest |correlation| between two anchors' single-fault
    tests (Baarda's w-tests of a least-squares planar fix, equal range variances: the
    correlation of columns i and j of the residual projector I - H (H^T H)^-1 H^T). At 1
    a bias on one anchor leaves the same residuals as a bias on the other: no residual
    (a least-squares one, or an autoencoder's reconstruction error) can say which of the
    two it is. The pipeline's score_sharing uses the same correlation. Returns the
    per-epoch values."""
    out = []
    for x, y in zip(*trajectory_epochs(gt, rate)[1:]):
        H = range_directions(x, y, anchors, tag_height)
        residual = np.eye(len(anchors)) - H @ np.linalg.solve(H.T @ H, H.T)
        diag = np.sqrt(np.diag(residual))
        corr = np.abs(residual / np.outer(diag, diag))
        np.fill_diagonal(corr, 0.0)
        out.append(corr.max())
    return np.array(out)


def range_bias(messages, gt, anchors_by_id, tag_height):
    """Median of (measured - true 3D range) over every range of `messages`
    (bag_io.read_range_messages) inside the ground truth's span, in m: the range bias that a
    filter which calibrates nothing carries (antenna delays plus the multipath of line of
    sight). Anchors missing from `anchors_by_id` are skipped; NaN without any range."""
    stamps = np.array([t for t, _ in messages], float)
    xy = bag_io.interpolate_ground_truth(gt, stamps) if len(stamps) else np.zeros((0, 2))
    errors = []
    for (t, ranges), (x, y) in zip(messages, xy):
        if not np.isfinite(x):
            continue
        for anchor, r in ranges:
            if anchor in anchors_by_id:
                errors.append(r - np.linalg.norm(np.array([x, y, tag_height]) - anchors_by_id[anchor]))
    return float(np.median(errors)) if errors else float("nan")


# --------------------------------------------------------------------------- PCRB

def pcrb(gt, anchors, tag_height, sigma, rate, q, p0=1.0):
    """Posterior Cramer-Rao bound (Tichavsky et al. 1998) of the planar position for the
    filter's own model: constant velocity with white acceleration of density q, ranges
    with white Gaussian noise sigma at `rate` Hz, evaluated along the true trajectory.
    Returns the RMS over the trajectory of sqrt(trace of the position block) (m), and the
    per-epoch values. Deterministic range biases are outside the bound: it is the floor of
    an estimator that knows them."""
    t, x, y = trajectory_epochs(gt, rate)
    dt = 1.0 / rate
    F = np.eye(4)
    F[0, 2] = F[1, 3] = dt
    Q = np.zeros((4, 4))
    for a in (0, 1):
        Q[a, a], Q[a, a + 2], Q[a + 2, a], Q[a + 2, a + 2] = q * dt ** 3 / 3, q * dt ** 2 / 2, q * dt ** 2 / 2, q * dt
    J = np.eye(4) / p0
    bound = []
    for k in range(len(t)):
        if k:
            J = np.linalg.inv(Q + F @ np.linalg.inv(J) @ F.T)
        H = np.zeros((len(anchors), 4))
        H[:, :2] = range_directions(x[k], y[k], anchors, tag_height)
        J = J + H.T @ H / sigma ** 2
        P = np.linalg.inv(J)
        bound.append(np.sqrt(P[0, 0] + P[1, 1]))
    bound = np.array(bound)
    return float(np.sqrt(np.mean(bound ** 2))), bound
