"""The large-site table and its targets (evaluate --site-report): two `evaluate --bag`
results of the same test bags, one with the configuration the trainer calibrated with
ground truth, one without (--no-ground-truth), each with the oracle row
(--oracle-site). Every ratio is against a row of the same table, so a figure can be
traced to two cells."""
import json
import os

import numpy as np

ORACLE, DEFAULT, STATIC, ODOMETRY = "static_oracle", "novelty_full", "static_robust", "novelty_full_odometry"
LABELS = {ORACLE: "static EKF, true range error model (oracle)", "static_calibrated": "static EKF, calibrated",
          STATIC: "static EKF, calibrated + robust", "least_squares": "per-epoch least squares (calibrated)",
          DEFAULT: "Nov-EKF (default, constant velocity)", "static_robust_odometry": "static EKF + odometry",
          ODOMETRY: "Nov-EKF + odometry"}


def _results(path):
    """The result rows of an `evaluate` results.json (--bag's list, or --grid's "results")."""
    with open(path) as f:
        doc = json.load(f)
    return doc["results"] if isinstance(doc, dict) and "results" in doc else doc


def _by(path):
    by = {}
    for r in _results(path):
        by.setdefault(r["method"], {})[r["label"]] = r["metrics"]
    return by


def _mean(by, method, key):
    vals = [m[key] for m in by.get(method, {}).values() if m and m.get(key) is not None]
    return float(np.mean(vals)) if vals else float("nan")


def write_markdown(output_dir, name, text):
    """A report's Markdown to output_dir/name, and to the terminal."""
    os.makedirs(output_dir, exist_ok=True)
    with open(os.path.join(output_dir, name), "w") as f:
        f.write(text)
    print(text)


def _worst(by, method, key):
    vals = [m[key] for m in by.get(method, {}).values() if m and m.get(key) is not None]
    return float(np.min(vals)) if vals else float("nan")


def report(with_gt_json, without_gt_json, output_dir):
    gt, ng = _by(with_gt_json), _by(without_gt_json)
    bags = sorted(gt[DEFAULT])
    lines = ["#### Large site (60 m, 4 anchors, range scale errors 3-8 %, 0.5 m noise, a vehicle at 1-4 m/s): "
             "RMSE_tot (cm) / inside the 95 % ellipse, trainer-calibrated", "",
             "| method | calibration | " + " | ".join(bags) + " | average |",
             "|---|---|" + "---|" * (len(bags) + 1)]
    for label, by in (("ground truth", gt), ("none (self-calibration)", ng)):
        for method in LABELS:
            if method not in by or (method == ORACLE and by is ng):
                continue
            cells = ["%.1f / %.0f %%" % (by[method][b]["rmse_tot"], 100 * by[method][b]["inside_95"])
                     if by[method].get(b) else "-" for b in bags]
            lines.append("| %s | %s | %s | %.1f / %.0f %% |" % (
                LABELS[method], "true model" if method == ORACLE else label, " | ".join(cells),
                _mean(by, method, "rmse_tot"), 100 * _mean(by, method, "inside_95")))
    engaged = [m.get("odometry_engaged") for m in gt.get(ODOMETRY, {}).values() if m]
    engaged_ng = [m.get("odometry_engaged") for m in ng.get(ODOMETRY, {}).values() if m]
    rows = []

    def target(text, value, ok):
        rows.append("| %s | %s | %s |" % (text, value, "yes" if ok else "**no**"))

    r = _mean(gt, DEFAULT, "rmse_tot") / _mean(gt, ORACLE, "rmse_tot")
    target("default (constant velocity) <= 1.10x the oracle static EKF", "%.2fx (%.1f vs %.1f cm)"
           % (r, _mean(gt, DEFAULT, "rmse_tot"), _mean(gt, ORACLE, "rmse_tot")), r <= 1.10)
    if engaged:
        low = min(min(engaged), min(engaged_ng) if engaged_ng else 1.0)
        target("odometry model engaged on >= 90 % of the estimates after the first minute (every bag, both "
               "calibrations)", "worst %.0f %%" % (100 * low), low >= 0.90)
        for label, by in (("ground truth", gt), ("none", ng)):
            r = _mean(by, ODOMETRY, "rmse_tot") / _mean(by, DEFAULT, "rmse_tot")
            target("Nov-EKF + odometry <= 0.80x the constant-velocity default (calibration: %s)" % label,
                   "%.2fx" % r, r <= 0.80)
    for label, by in (("ground truth", gt), ("none", ng)):
        for method in (DEFAULT, ODOMETRY):
            if method in by:
                w = _worst(by, method, "inside_95")
                target(">= 85 %% inside the 95 %% ellipse in every bag: %s (calibration: %s)" % (LABELS[method], label),
                       "worst %.0f %%" % (100 * w), w >= 0.85)
    r = _mean(ng, DEFAULT, "rmse_tot") / _mean(gt, DEFAULT, "rmse_tot")
    target("without ground truth within 1.3x the ground-truth calibration (default)", "%.2fx" % r, r <= 1.3)
    lines += ["", "| target | measured | met |", "|---|---|---|"] + rows
    text = "\n".join(lines) + "\n"
    write_markdown(output_dir, "large_site.md", text)
    return 0


def compact_report(results_json, output_dir, without_gt_json=None):
    """The compact-array table and its targets: no estimate outside its own 99 % ellipse
    for more than 1 s, a correct fix within 5 s of the robot's first motion, and with
    `without_gt_json` (the same bags, the trainer calibrated with --no-ground-truth) the
    large site's two: within 1.3x the ground-truth calibration, >= 85 % inside."""
    # (the table's calibration column, the targets' name for it, results by method)
    calibrations = [("ground truth", "ground truth", _by(results_json))]
    if without_gt_json:
        calibrations.append(("none (self-calibration)", "none", _by(without_gt_json)))
    bags = sorted(calibrations[0][2][DEFAULT])
    lines = ["#### Compact array (two masts 2 m apart, the robot 3-40 m away, standing still for 13 s): "
             "RMSE_tot (cm) / inside the 95 % ellipse / longest stretch outside the 99 % ellipse (s) / "
             "first estimate (s) / correct fix after the first motion (s)", "",
             "| method | calibration | " + " | ".join(bags) + " |", "|---|---|" + "---|" * len(bags)]
    rows = []
    for label, _, by in calibrations:
        for method in (ORACLE, STATIC, DEFAULT, ODOMETRY):
            if method not in by or (method == ORACLE and by is not calibrations[0][2]):
                continue
            cells = []
            for b in bags:
                m = by[method].get(b)
                cells.append("%.1f / %.0f %% / %.1f / %.1f / %.1f" % (
                    m["rmse_tot"], 100 * m["inside_95"], m["longest_outside_99_s"], m["first_estimate_s"],
                    m["correct_fix_after_motion_s"]) if m else "-")
            lines.append("| %s | %s | %s |" % (LABELS[method], "true model" if method == ORACLE else label,
                                                " | ".join(cells)))
    for _, short, by in calibrations:
        for method in (DEFAULT, ODOMETRY):
            if method not in by:
                continue
            worst = max(m["longest_outside_99_s"] for m in by[method].values() if m)
            late = max(m["correct_fix_after_motion_s"] for m in by[method].values() if m)
            rows.append("| %s (calibration: %s): no estimate outside its 99 %% ellipse for more than 1 s | "
                        "longest %.1f s | %s |" % (LABELS[method], short, worst, "yes" if worst <= 1.0 else "**no**"))
            rows.append("| %s (calibration: %s): a correct fix within 5 s of the first motion | worst %.1f s | %s |"
                        % (LABELS[method], short, late, "yes" if late <= 5.0 else "**no**"))
            if without_gt_json:
                w = _worst(by, method, "inside_95")
                rows.append("| %s (calibration: %s): >= 85 %% inside the 95 %% ellipse in every bag | worst %.0f %% | "
                            "%s |" % (LABELS[method], short, 100 * w, "yes" if w >= 0.85 else "**no**"))
    if without_gt_json:
        gt, ng = calibrations[0][2], calibrations[1][2]
        r = _mean(ng, DEFAULT, "rmse_tot") / _mean(gt, DEFAULT, "rmse_tot")
        rows.append("| without ground truth within 1.3x the ground-truth calibration (default) | %.2fx | %s |"
                    % (r, "yes" if r <= 1.3 else "**no**"))
    lines += ["", "| target | measured | met |", "|---|---|---|"] + rows
    text = "\n".join(lines) + "\n"
    write_markdown(output_dir, "compact_array.md", text)
    return 0
