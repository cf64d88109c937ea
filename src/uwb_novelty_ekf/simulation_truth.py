"""The true errors of one simulated run, written beside its bag (`simulate` writes
RUN.truth.yaml beside RUN.bag): what an oracle is given and what an estimate of the
errors is checked against. The file's header (HEADER below) defines every value."""
import math
import os

import numpy as np
import yaml

from .error_field import RangeErrorField
from .simulated_odometry import draw_errors

HEADER = """\
# The true errors of one simulated run (uwb_novelty_ekf/simulation_truth.py), beside the
# bag of the same name. Per-run values are this run's draws; *_sd are the spreads they
# were drawn with (the site file's). Definitions:
# run: distance_m = the ground truth's path length; mean_speed_mps = distance_m / duration_s.
# range (per anchor of the bag, in the configuration's order): a range is
#   (1 + scale) * distance + bias + field(tag's x, y) + multipath + white noise (white_sigma)
#   [+ NLoS, outliers]; field_sigma (m) and field_length_scale (m): the anchor's Gaussian
#   process over the tag's place (squared-exponential, range_model.error_field; 0: none);
#   field_time_constant_s = field_length_scale / the run's mean speed (the time the robot
#   at its mean speed takes to cross one length scale; the field's correlation at that lag
#   along a straight path is exp(-1/2)), 0 without a field; field_mean_m / field_sd_m:
#   the field's mean and sd over this run's ground truth (what a constant bias absorbs,
#   what is left).
# odometry (bags with /odom): with ds, dyaw the true forward travel (m) and turn (rad) of
#   a step of dt seconds and m_ds, m_dyaw the odometry's (before wheel noise and slip):
#     m_ds   = (1 + distance_scale) * ds           (+ (1 + distance_scale) * ratio * b * dyaw / 4,
#                                                    b the true wheelbase: under 1e-3 m per turn)
#     m_dyaw = (1 + turn_scale) * dyaw + drift_per_m * m_ds + drift_per_s * dt
#   the filter's corrections, exact up to that cross term:
#     ds   = distance_factor * m_ds                  distance_factor = 1 / (1 + distance_scale)
#     dyaw = turn_factor * (m_dyaw - drift_per_m * m_ds - drift_per_s * dt)
#                                                    turn_factor = 1 / (1 + turn_scale)
#   distance_scale = the mean wheel scale - 1 (wheel_radius); turn_scale = wheel_radius x
#   (true / nominal wheelbase) x (1 - ratio^2 / 4) - 1 (the radius error acts on turns too);
#   drift_per_m = ratio / nominal wheelbase (right/left diameter difference; per metre of
#   the odometry's travel), drift_per_s = the yaw-rate bias (heading_drift_sigma), both
#   here in degrees (heading_drift_deg_per_m, heading_drift_deg_per_s); positive: the
#   odometry's heading turns counterclockwise more than the robot. drawn_per: run, or
#   vehicle (vehicle_seed: the same radius, ratio and wheelbase in every run; the drift is
#   always the run's). slip_rate_per_s: episodes per second in which one wheel loses part of
#   its travel (random, not a persistent error).
"""


def truth_path(bag):
    """RUN.truth.yaml beside RUN.bag."""
    root, ext = os.path.splitext(bag)
    return (root if ext == ".bag" else bag) + ".truth.yaml"


def _path_length(gt):
    return float(np.sum(np.hypot(np.diff(gt[:, 1]), np.diff(gt[:, 2]))))


def range_truth(lab, anchor_ids, gt):
    """The range section: the white noise and, per anchor, its constant error model and
    its error field's parameters and statistics along the run's ground truth `gt`."""
    m = lab["range_model"]
    spec = m.get("error_field")
    field = RangeErrorField(spec, [a["id"] for a in lab["anchors"]]) \
        if spec and float(spec.get("sigma", 0.0)) > 0.0 else None
    duration = float(gt[-1, 0] - gt[0, 0])
    speed = _path_length(gt) / duration if duration > 0 else 0.0
    by_id = {a["id"]: a for a in lab["anchors"]}
    anchors = {}
    for anchor_id in anchor_ids:
        a = by_id[anchor_id]
        row = {"bias": float(a.get("bias", 0.0)), "scale": float(a.get("scale", 0.0)),
               "field_sigma": 0.0, "field_length_scale": 0.0, "field_time_constant_s": 0.0,
               "field_mean_m": 0.0, "field_sd_m": 0.0}
        if field is not None:
            values = field(anchor_id, gt[:, 1:3])
            row.update(field_sigma=field.sigma, field_length_scale=field.length_scale,
                       field_time_constant_s=field.length_scale / speed if speed > 0 else float("inf"),
                       field_mean_m=float(np.mean(values)), field_sd_m=float(np.std(values)))
        anchors[str(anchor_id)] = row
    return {"white_sigma": float(m["los_sigma"]), "anchors": anchors}


def odometry_truth(lab, seed, errors=True):
    """The odometry section: the run's systematic errors (draw_errors) in the terms of the
    header, and the spreads they were drawn from (errors=False: exact odometry, its errors
    0 and `exact: true`)."""
    p = lab["odometry"]
    e, _ = draw_errors(p, seed, errors)
    b = float(p["wheelbase"])
    turn = e["radius"] * e["wheelbase"] * (1.0 - e["ratio"] ** 2 / 4.0)
    drift_sd = float(p.get("heading_drift_sigma", 0.0))
    doc = {
        "drawn_per": "vehicle" if "vehicle_seed" in p else "run",
        "distance_scale": e["radius"] - 1.0, "distance_factor": 1.0 / e["radius"],
        "turn_scale": turn - 1.0, "turn_factor": 1.0 / turn,
        "heading_drift_deg_per_m": math.degrees(e["ratio"] / b),
        "heading_drift_deg_per_s": math.degrees(e["drift"]),
        "wheel_radius": e["radius"], "wheel_ratio": e["ratio"], "wheelbase_ratio": e["wheelbase"],
        "distance_scale_sd": float(p["wheel_radius_sigma"]),
        "turn_scale_sd": math.hypot(p["wheel_radius_sigma"], p["wheelbase_sigma"]),
        "heading_drift_deg_per_m_sd": math.degrees(p["wheel_ratio_sigma"] / b),
        "heading_drift_deg_per_s_sd": drift_sd,
        "slip_rate_per_s": float(p["slip_rate"]) if errors else 0.0,
    }
    return doc if errors else dict(doc, exact=True)


def run_truth(scenario, anchor_ids, gt, seed, odometry=False, odometry_errors=True):
    """The whole document of one run (seed: the one its ranges and odometry were drawn with;
    odometry_errors=False: its odometry exact)."""
    duration = float(gt[-1, 0] - gt[0, 0])
    distance = _path_length(gt)
    doc = {"run": {"scenario": scenario["name"], "site": scenario["lab"]["name"], "seed": int(seed),
                   "duration_s": duration, "distance_m": distance,
                   "mean_speed_mps": distance / duration if duration > 0 else 0.0},
           "range": range_truth(scenario["lab"], anchor_ids, gt)}
    if odometry:
        doc["odometry"] = odometry_truth(scenario["lab"], seed, odometry_errors)
    return doc


class _Row(dict):
    """A mapping written on one line (an anchor's values)."""


class _Dumper(yaml.SafeDumper):
    pass


_Dumper.add_representer(_Row, lambda dumper, row: dumper.represent_mapping("tag:yaml.org,2002:map", row.items(),
                                                                           flow_style=True))


def write_truth(path, doc):
    doc = dict(doc, range=dict(doc["range"], anchors={k: _Row(v) for k, v in doc["range"]["anchors"].items()}))
    with open(path, "w") as f:
        f.write(HEADER)
        yaml.dump(doc, f, Dumper=_Dumper, sort_keys=False, default_flow_style=False, width=200)


def read_truth(path):
    with open(path) as f:
        return yaml.safe_load(f)
