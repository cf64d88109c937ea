"""Wheel odometry of the simulated differential-drive robot (simulate --odometry)."""
import math

import numpy as np


ODOMETRY_SEED_STREAM = 7  # odometry draws from its own stream: the ranges do not change with it
DRIFT_SEED_STREAM = 1     # the heading drift from a stream of its own: the other draws do not change with it


def draw_errors(p, seed, errors=True):
    """The run's systematic odometry errors from the lab's `odometry` section `p`:
    {"radius": common wheel scale (1 = exact), "ratio": right/left diameter difference,
    "wheelbase": true / nominal wheelbase, "drift": yaw-rate bias (rad/s)}, and the run's
    random stream, positioned after the draws (slip and noise come next). The first three
    are the vehicle's with `vehicle_seed` (the same in every run), else the run's; the
    drift (`heading_drift_sigma`, deg/s, absent or 0: none) is always the run's (a gyro's
    or an IMU's bias changes from one start-up to the next) and comes from a stream of its
    own, so that a run's noise and slip are the same with it and without."""
    rng = np.random.default_rng([int(seed), ODOMETRY_SEED_STREAM])
    on = 1.0 if errors else 0.0
    vehicle = np.random.default_rng([int(p["vehicle_seed"]), ODOMETRY_SEED_STREAM]) if "vehicle_seed" in p else rng
    out = {"radius": 1.0 + on * vehicle.normal(0.0, p["wheel_radius_sigma"]),
           "ratio": on * vehicle.normal(0.0, p["wheel_ratio_sigma"]),
           "wheelbase": 1.0 + on * vehicle.normal(0.0, p["wheelbase_sigma"]), "drift": 0.0}
    sigma = float(p.get("heading_drift_sigma", 0.0))
    if sigma < 0:
        raise ValueError("odometry: heading_drift_sigma must be >= 0 (deg/s)")
    if errors and sigma > 0:
        drift_rng = np.random.default_rng([int(seed), ODOMETRY_SEED_STREAM, DRIFT_SEED_STREAM])
        out["drift"] = math.radians(drift_rng.normal(0.0, sigma))
    return out, rng


def simulate_odometry(gt, lab, seed, errors=True):
    """Wheel odometry of a differential-drive robot along the ground truth (t, x, y, yaw,
    vx, vy): [N x 6: t, x, y, yaw, v, w] in the odom frame, which starts at the robot's
    first pose (x forward, as a driver does at start-up), at lab["odometry"]["rate"].
    Each step's true travel (forward distance ds, turn dyaw) is split into the two wheels'
    travels with the true wheelbase; they are measured with the run's radius and
    diameter-ratio errors, wheel noise and slip, and integrated with the nominal wheelbase
    (see lab.yaml's `odometry`); a heading drift (`heading_drift_sigma`) adds the run's
    yaw-rate bias x dt to every step's turn, standing still too (a gyro-aided base's
    heading, or an IMU's). errors=False: exact odometry (tests, simulate --exact-odometry). The random draws
    come from their own stream (seed, ODOMETRY_SEED_STREAM; draw_errors). With
    `vehicle_seed` in the lab's `odometry` the systematic errors (radius, diameter ratio,
    wheelbase) are the vehicle's, the same in every run (drawn from that seed), and only
    the noise, the slip and the drift are the run's: one robot driven on several days;
    without it each run draws its own (the lab's runs: a stricter test, every run a
    differently calibrated robot). What the errors do to ds and dyaw, in closed form:
    simulation_truth.py."""
    p = lab["odometry"]
    e, rng = draw_errors(p, seed, errors)
    t = np.arange(gt[0, 0], gt[-1, 0], 1.0 / p["rate"])
    x, y = np.interp(t, gt[:, 0], gt[:, 1]), np.interp(t, gt[:, 0], gt[:, 2])
    yaw = np.interp(t, gt[:, 0], np.unwrap(gt[:, 3]))
    b_nominal = float(p["wheelbase"])
    scale_right, scale_left = e["radius"] * (1.0 + e["ratio"] / 2), e["radius"] * (1.0 - e["ratio"] / 2)
    b_true = b_nominal * e["wheelbase"]
    # Slip episodes: start times (Poisson), durations, which wheel, how much it loses.
    slip = np.zeros((len(t), 2))
    if errors and p["slip_rate"] > 0:
        start = t[0] + np.cumsum(rng.exponential(1.0 / p["slip_rate"], size=int(3 * p["slip_rate"] * (t[-1] - t[0])) + 2))
        for t0 in start[start < t[-1]]:
            length, wheel, loss = rng.uniform(*p["slip_duration"]), rng.integers(2), rng.uniform(*p["slip_loss"])
            slip[(t >= t0) & (t < t0 + length), wheel] = loss
    noise = rng.standard_normal((len(t), 2)) * (1.0 if errors else 0.0)
    out = np.zeros((len(t), 6))
    out[:, 0] = t
    ox = oy = oyaw = 0.0
    for k in range(1, len(t)):
        dx, dy = x[k] - x[k - 1], y[k] - y[k - 1]
        ds = math.cos(yaw[k - 1]) * dx + math.sin(yaw[k - 1]) * dy
        dyaw = yaw[k] - yaw[k - 1]
        dt = t[k] - t[k - 1]
        travel = np.array([ds + b_true / 2 * dyaw, ds - b_true / 2 * dyaw])  # right, left
        measured = travel * np.array([scale_right, scale_left]) * (1.0 - slip[k])
        measured += p["wheel_noise"] * np.sqrt(np.abs(travel)) * noise[k]
        m_ds, m_dyaw = measured.mean(), (measured[0] - measured[1]) / b_nominal
        if e["drift"]:
            m_dyaw += e["drift"] * dt
        ox += m_ds * math.cos(oyaw + m_dyaw / 2)
        oy += m_ds * math.sin(oyaw + m_dyaw / 2)
        oyaw += m_dyaw
        out[k, 1:] = ox, oy, oyaw, m_ds / dt, m_dyaw / dt
    return out
