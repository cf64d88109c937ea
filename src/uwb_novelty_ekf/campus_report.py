"""The simulated campus's tables (evaluate --campus-report, issue 33): two `evaluate --bag`
results of the same test bags (the trainer calibrated with ground truth and without),
each with the oracle row (--oracle-site); per bag RMSE_tot, mean NEES and the share
inside the 95 % ellipse, the filter's initialisations and resets (replay_bag's summary
line), and issue 33's targets as measured. Optionally two more results of the same runs
simulated with exact odometry (simulate --exact-odometry; methods novelty_full with
motion_model odometry and the odometry noise 0, and novelty_full_odometry with the
calibration's noise: the trainer's with ground truth, the core's defaults without): what
exact odometry gives with the calibrated range model, beside the odometry target."""
import re

from .errors_report import _label, site_table, table_cell
from .site_report import DEFAULT, ODOMETRY, ORACLE, _by, _mean, _results, write_markdown

# replay_bag's summary: "initialisations N, resets N (time jump) N (divergence) N (recovery) N (gap)"
_COUNTS = re.compile(r"initialisations (\d+), resets (\d+) \(time jump\) (\d+) \(divergence\) (\d+) \(recovery\) "
                     r"(\d+) \(gap\)")
COUNT_KEYS = ("initialisations", "time_jump", "divergence", "recovery", "gap")
RESET_ROWS = [ORACLE, "static_robust", DEFAULT, "static_robust_odometry", ODOMETRY]
ODOMETRY_RATIO, ORACLE_RATIO, INSIDE = 0.6, 1.2, 0.90
# The exact-odometry runs' rows: evaluate --set motion_model=odometry and the four
# odometry_noise_* = 0 makes the default Nov-EKF trust the exact odometry fully.
EXACT_ROWS = ((DEFAULT, "Nov-EKF + exact odometry, odometry noise 0 (trusted fully)"),
              (ODOMETRY, "Nov-EKF + exact odometry, the calibration's odometry noise"))


def replay_counts(summary):
    """{initialisations, time_jump, divergence, recovery, gap} of a replay_bag summary
    line; None when the line has none (a replay that failed)."""
    m = _COUNTS.search(summary or "")
    return dict(zip(COUNT_KEYS, (int(v) for v in m.groups()))) if m else None


def _counts(path):
    """{method: {bag label: replay_counts}} of a results.json."""
    out = {}
    for r in _results(path):
        out.setdefault(r["method"], {})[r["label"]] = replay_counts(r.get("replay_summary"))
    return out


def resets_table(counts_gt, counts_ng, bags):
    """Per bag: initialisations / recovery resets / gap resets of each filter."""
    lines = ["| method | calibration | " + " | ".join(bags) + " |", "|---|---|" + "---|" * len(bags)]
    for label, counts in (("ground truth", counts_gt), ("none (self-calibration)", counts_ng)):
        for method in RESET_ROWS:
            if method not in counts or (method == ORACLE and counts is counts_ng):
                continue
            cells = ["%d / %d / %d" % (c["initialisations"], c["recovery"], c["gap"]) if c else "-"
                     for c in (counts[method].get(b) for b in bags)]
            lines.append("| %s | %s | %s |" % (_label(method), "true model" if method == ORACLE else label,
                                                " | ".join(cells)))
    return lines


def exact_odometry_table(gt, ng, exact_gt, exact_ng, bags):
    """The exact-odometry runs per bag (RMSE_tot / mean NEES / inside), with their ratio to
    the constant-velocity default of the same calibration on the bags as simulated."""
    lines = ["| method | calibration | " + " | ".join(bags) + " | average | / constant velocity |",
             "|---|---|" + "---|" * (len(bags) + 2)]
    for label, by, exact in (("ground truth", gt, exact_gt), ("none (self-calibration)", ng, exact_ng)):
        for method, text in EXACT_ROWS:
            if method not in exact:
                continue
            average = {k: _mean(exact, method, k) for k in ("rmse_tot", "mean_nees", "inside_95")}
            lines.append("| %s | %s | %s | %s | %.2fx |" % (
                text, label, " | ".join(table_cell(exact[method].get(b)) for b in bags), table_cell(average),
                average["rmse_tot"] / _mean(by, DEFAULT, "rmse_tot")))
    return lines


def targets(gt, ng, exact_gt=None, exact_ng=None):
    """Issue 33's targets on the simulated campus, today's figures: table rows (with the
    exact-odometry runs, their figure beside the odometry target)."""
    checks = []  # (target, measured, met)
    for label, by, exact in (("ground truth", gt, exact_gt or {}), ("none", ng, exact_ng or {})):
        default, oracle = _mean(by, DEFAULT, "rmse_tot"), _mean(gt, ORACLE, "rmse_tot")
        if DEFAULT in by and ORACLE in gt:
            checks.append(("default (constant velocity) within %.1fx the oracle static EKF (calibration: %s)"
                           % (ORACLE_RATIO, label), "%.2fx (%.1f vs %.1f cm)" % (default / oracle, default, oracle),
                           default / oracle <= ORACLE_RATIO))
        if DEFAULT in by and ODOMETRY in by:
            ratio = _mean(by, ODOMETRY, "rmse_tot") / default
            bound = ("; with exact odometry and odometry noise 0 %.2fx" % (_mean(exact, DEFAULT, "rmse_tot") / default)
                     if DEFAULT in exact else "")
            checks.append(("Nov-EKF + odometry <= %.1fx the constant-velocity default (calibration: %s)"
                           % (ODOMETRY_RATIO, label), "%.2fx%s" % (ratio, bound), ratio <= ODOMETRY_RATIO))
        for method in (DEFAULT, ODOMETRY):
            inside = [m["inside_95"] for m in by.get(method, {}).values() if m]
            if inside:
                checks.append((">= %.0f %% inside the 95 %% ellipse in every bag: %s (calibration: %s)"
                               % (100 * INSIDE, _label(method), label), "worst %.0f %%" % (100 * min(inside)),
                               min(inside) >= INSIDE))
    return ["| %s | %s | %s |" % (text, value, "yes" if ok else "**no**") for text, value, ok in checks]


def report(with_gt_json, without_gt_json, exact_gt_json=None, exact_ng_json=None, output_dir="."):
    gt, ng = _by(with_gt_json), _by(without_gt_json)
    exact_gt, exact_ng = (_by(p) if p else {} for p in (exact_gt_json, exact_ng_json))
    bags = sorted({b for rows in gt.values() for b in rows})
    for exact in (exact_gt, exact_ng):
        other = sorted({b for rows in exact.values() for b in rows})
        if exact and other != bags:
            raise ValueError("campus report: the exact-odometry results hold bags %s, the others %s: the same runs "
                             "are needed" % (", ".join(other), ", ".join(bags)))
    text = ["#### Simulated campus (300 m, 14 anchors heard within 110-140 m and not through the buildings, a "
            "vehicle at 2-7 m/s): RMSE_tot (cm) / mean NEES (ideal 2) / inside the 95 % ellipse, trainer-calibrated",
            ""] + site_table(gt, ng, bags)
    text += ["", "Initialisations / recovery resets / gap resets per bag (replay_bag's counters; the target \"no gap "
             "reset where the message's ranges agree with the prediction\" needs the ranges of each reset, not "
             "counted here):", ""] + resets_table(_counts(with_gt_json), _counts(without_gt_json), bags)
    if exact_gt or exact_ng:
        text += ["", "The same test runs simulated with exact odometry (`simulate --exact-odometry`: the same ranges, "
                 "the odometry without any error), RMSE_tot (cm) / mean NEES / inside the 95 % ellipse: what "
                 "exact odometry gives with the calibrated range model", ""]
        text += exact_odometry_table(gt, ng, exact_gt, exact_ng, bags)
    text += ["", "| target (issue 33) | measured | met |", "|---|---|---|"] + targets(gt, ng, exact_gt, exact_ng) + [""]
    write_markdown(output_dir, "campus.md", "\n".join(text))
    return 0
