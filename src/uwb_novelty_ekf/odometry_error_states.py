"""The odometry's error states from the spread over the training runs (issue 30): the priors
of the odometry filter's distance scale, turn scale and heading drift states
(odometry_scale_sigma, odometry_turn_scale_sigma, odometry_drift_sigma), with ground truth.

Each run's own errors, in the filter's terms (OdometryEkf's trueIncrement: the odometry's
travel is (1 + k_d) x the true one, its turn (1 + k_t) x the true turn + b x dt), are fitted
by least squares over WINDOW-second steps of the run: the odometry's travel against the
ground truth's (k_d), the odometry's turn against the ground truth's turn and the step's
duration (k_t, b). A wheel's radius, the wheelbase and a gyro's bias differ from run to run
(tyre pressure, load, temperature) and no run tells the next one's: the prior of each state
is the root mean square of the runs' values around zero (not their spread around their
mean: the filter starts every run at zero, so a common error is part of what it must find),
raised to its one-sigma upper bound for the number of runs (sqrt(n / chi2_n(0.16)): x2.4
for two runs, x1.9 for three, x1.3 for ten): a few runs' values underestimate the spread
as often as not, and a prior narrower than the next run's error makes the filter's
covariance a lie until it has found it (measured on the persistent_errors 60 m site: the
plain rms of its two training runs, 0.9 % of distance, against test runs of 1.4-1.9 %).
At least MIN_RUNS runs with odometry and ground truth; fewer say nothing about a spread.
The states' random walks stay 0 (constant within a run).

noise_calibration.calibrate_odometry_noise chooses the odometry noise with and without
them and keeps them only where they make the training runs' ellipses honest, or as honest
and more accurate.
"""
import numpy as np

from . import bag_io

WINDOW = 1.0      # s, the step over which a run's travel and turn are compared
MIN_RUNS = 2
SUBSTEP = 0.5     # s, the chords a step's travel is summed over
MIN_STEP = 0.02   # m: steps shorter than this (standing still) say nothing of the distance scale
MAX_SCALE_ERROR = 0.45  # the filter's own bound on |k_d|, |k_t| (kMaxScaleError): a run beyond it is a bad fit
ONE_SIGMA_LOWER_TAIL = 0.16  # the chi-square quantile of the prior's upper bound


def run_errors(odometry, gt, gt_yaw, window=WINDOW, tag_offset=(0.0, 0.0)):
    """(k_d, k_t, b) of one run: odometry N x 4 (stamp, x, y, yaw), ground truth (stamp, x, y)
    of the tag and (stamp, yaw), `tag_offset` the tag in the base frame (the configuration's
    lever arm: the base's travel is what the wheels measure, and turning on the spot moves
    the tag); None where the run cannot tell (too short, no motion, no turns). The travel
    of a step is the sum of chords over SUBSTEP seconds: short enough for the two paths'
    curvatures not to matter, long enough for a ground truth's centimetre of noise not to
    add its own length (1 cm of noise at 100 Hz: -0.3 % at 0.5 s, -2.9 % at 0.1 s, the travel
    doubled at 50 Hz)."""
    t0, t1 = max(odometry[0, 0], gt[0, 0], gt_yaw[0, 0]), min(odometry[-1, 0], gt[-1, 0], gt_yaw[-1, 0])
    if t1 - t0 < 10 * window:
        return None
    t = np.arange(t0, t1, SUBSTEP)
    true_yaw = np.interp(t, gt_yaw[:, 0], np.unwrap(gt_yaw[:, 1]))
    c, s_ = np.cos(true_yaw), np.sin(true_yaw)
    dx, dy = tag_offset
    true_xy = np.column_stack([np.interp(t, gt[:, 0], gt[:, 1]) - (c * dx - s_ * dy),
                               np.interp(t, gt[:, 0], gt[:, 2]) - (s_ * dx + c * dy)])
    odo_xy = np.column_stack([np.interp(t, odometry[:, 0], odometry[:, 1]), np.interp(t, odometry[:, 0], odometry[:, 2])])
    odo_yaw = np.interp(t, odometry[:, 0], np.unwrap(odometry[:, 3]))
    step = np.floor((t[1:] - t0) / window).astype(int)  # each substep's step
    def per_step(values):
        return np.bincount(step, weights=values)
    ds_odo = per_step(np.linalg.norm(np.diff(odo_xy, axis=0), axis=1))
    ds_true = per_step(np.linalg.norm(np.diff(true_xy, axis=0), axis=1))
    dyaw_odo, dyaw_true = per_step(np.diff(odo_yaw)), per_step(np.diff(true_yaw))
    dt = per_step(np.diff(t))
    moving = ds_true > MIN_STEP
    if moving.sum() < 10 or np.std(dyaw_true) < 1e-3:
        return None
    k_d = float(np.dot(ds_odo[moving], ds_true[moving]) / np.dot(ds_true[moving], ds_true[moving]) - 1.0)
    (turn, b), *_ = np.linalg.lstsq(np.column_stack([dyaw_true, dt]), dyaw_odo, rcond=None)
    return k_d, float(turn - 1.0), float(b)


def calibrate(bags, gts, log=print, tag_offset=(0.0, 0.0)):
    """The three priors ({key: value}) from the runs' own errors, {} when fewer than
    MIN_RUNS runs have odometry and ground truth; logs each run's errors. A run whose fit
    is beyond the filter's bounds (a ground truth of another point, a clock offset) is left
    out, with a warning."""
    per_run = []
    for bag, gt in zip(bags, gts):
        if len(gt) < 2 or not bag_io.has_topic(bag, "/odom"):
            continue
        yaw = bag_io.read_ground_truth_yaw(bag)
        e = run_errors(bag_io.read_odometry(bag), gt, yaw, tag_offset=tag_offset) if len(yaw) >= 2 else None
        if e is not None and (abs(e[0]) >= MAX_SCALE_ERROR or abs(e[1]) >= MAX_SCALE_ERROR or abs(e[2]) >= 1.0):
            log("WARNING: odometry error states: %s left out, its fit is beyond the filter's bounds (distance scale "
                "%+.1f %%, turn scale %+.1f %%, drift %.3f rad/s): is the ground truth the tag's, the lever arm "
                "tag_offset right, the clocks aligned?" % (bag, 100 * e[0], 100 * e[1], e[2]))
            e = None
        if e is not None:
            per_run.append(e)
    if len(per_run) < MIN_RUNS:
        log("odometry error states: not calibrated (%d training runs with odometry, a ground truth with its heading, "
            "and turns; a spread needs %d)" % (len(per_run), MIN_RUNS))
        return {}
    e = np.array(per_run)
    from scipy.stats import chi2

    upper = np.sqrt(len(e) / chi2.ppf(ONE_SIGMA_LOWER_TAIL, len(e)))
    rms = upper * np.sqrt(np.mean(e ** 2, axis=0))
    log("odometry error states (each run's odometry against its ground truth over %.0f s steps): distance scale %s %%, "
        "turn scale %s %%, heading drift %s deg/min -> priors (rms over the runs x%.2f, its upper bound) %.2f %%, %.2f %%, %.2f deg/min"
        % (WINDOW, ", ".join("%+.2f" % (100 * v) for v in e[:, 0]), ", ".join("%+.2f" % (100 * v) for v in e[:, 1]),
           ", ".join("%+.2f" % np.degrees(60 * v) for v in e[:, 2]), upper, 100 * rms[0], 100 * rms[1],
           np.degrees(60 * rms[2])))
    return {"odometry_scale_sigma": float(rms[0]), "odometry_turn_scale_sigma": float(rms[1]),
            "odometry_drift_sigma": float(rms[2])}
