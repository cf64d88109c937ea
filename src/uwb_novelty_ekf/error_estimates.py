"""The filter's error-state estimates (replay_bag --errors-output) against a simulated run's
truth (simulation_truth.py): issue 30's "the estimated distance scale within 0.5 % of the
run's true one after 60 s of driving". Both in the filter's convention: the odometry's
travel is (1 + distance_scale) x the true travel."""
import os

import numpy as np

from . import simulation_truth

DRIVING_S = 60.0     # s of driving after which the distance scale is judged (issue 30)
MOVING_SPEED = 0.1   # m/s: slower is standing still (evaluation.initialisation_metrics' too)


def truth_odometry(bag):
    """The run's true odometry errors when its truth sidecar (simulation_truth.py) has them."""
    path = simulation_truth.truth_path(bag)
    return (simulation_truth.read_truth(path).get("odometry") or None) if os.path.exists(path) else None


def read_errors(path):
    """replay_bag's ERRORS.csv as a structured array (one row per message)."""
    return np.atleast_1d(np.genfromtxt(path, delimiter=",", names=True))


def driving_time(gt, stamps, moving_speed=MOVING_SPEED):
    """Seconds the ground truth (stamp, x, y) has moved faster than moving_speed up to each of `stamps`."""
    if len(gt) < 3:
        return np.zeros(len(stamps))
    speed = np.hypot(*np.gradient(gt[:, 1:3], gt[:, 0], axis=0).T)
    driven = np.concatenate([[0.0], np.cumsum(np.diff(gt[:, 0]) * (speed[1:] > moving_speed))])
    return np.interp(stamps, gt[:, 0], driven)


def distance_scale_after(errors, gt, true_scale, driving=DRIVING_S):
    """The estimate's error (estimate - truth) and its reported sd at the first message after
    `driving` seconds of driving, or at the run's last estimate when it drives less (a run of
    60 s at full speed); None where the filter never estimated the distance scale (its state
    not modelled, or no estimate)."""
    ok = np.isfinite(errors["distance_scale"])
    if not ok.any():
        return None
    rows = errors[ok]
    driven = driving_time(gt, rows["stamp"])
    i = min(int(np.searchsorted(driven, driving)), len(rows) - 1)
    return {"distance_scale_error": float(rows["distance_scale"][i] - true_scale), "true_distance_scale": true_scale,
            "distance_scale_sd": float(rows["distance_scale_sd"][i]), "driving_s": float(driven[i])}
