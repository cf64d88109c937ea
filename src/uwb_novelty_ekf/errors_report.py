"""The persistent-errors set's tables (evaluate --errors-report, issue 30): per site, two
`evaluate --bag` results of the same test bags (the trainer calibrated with ground truth
and without), each with the oracle row (--oracle-site); per bag RMSE_tot, mean NEES and
the share inside the 95 % ellipse, the run's true errors from the truth sidecars beside
the bags (simulation_truth.py), and issue 30's targets as measured."""
import os

import numpy as np

from . import error_estimates, evaluation, simulation_truth
from .site_report import DEFAULT, LABELS, ODOMETRY, ORACLE, STATIC, _by, _mean, _results, write_markdown

# Issue 30: the oracle given the simulator's true error processes as error states
# (evaluate --error-oracle), one row each; like ORACLE shown once, with the true model.
ERROR_ORACLE_ROWS = ["error_oracle", "error_oracle_odometry"]
ERROR_ORACLE_LABELS = {"error_oracle": "static EKF, true error model and processes (oracle)",
                       "error_oracle_odometry": "static EKF + odometry, true error model and processes (oracle)",
                       "odometry_states_oracle": "Nov-EKF + odometry, its calibration + the true odometry error "
                                                 "processes as states"}
# The default filter given the true odometry error processes on top of each calibration
# (evaluate --error-oracle): in each calibration's rows, after the odometry filter.
STATES_ORACLE = "odometry_states_oracle"
# The rows in order (a method of the results not listed follows them).
ROWS = [ORACLE] + ERROR_ORACLE_ROWS + [STATIC, DEFAULT, "least_squares", "static_robust_odometry", ODOMETRY,
                                       STATES_ORACLE]
TIGHT_NEES, TIGHT_INSIDE = (1.3, 3.0), (0.90, 0.98)


def _label(method):
    return LABELS.get(method) or ERROR_ORACLE_LABELS.get(method) or evaluation.METHODS.get(method, (None, None, method))[2]


def _bags(by):
    return sorted({b for rows in by.values() for b in rows})


def _truth(paths):
    """{bag label: truth document} of the bags that have a sidecar."""
    out = {}
    for label, path in paths.items():
        sidecar = simulation_truth.truth_path(path)
        if os.path.exists(sidecar):
            out[label] = simulation_truth.read_truth(sidecar)
    return out


def truth_table(truth):
    lines = ["| bag | distance scale | turn scale | heading drift (yaw-rate bias) | heading drift per metre (wheel "
             "ratio) | range error field: sd along the run (mean of the anchors) / time constant |",
             "|---|---|---|---|---|---|"]
    for bag, doc in sorted(truth.items()):
        o = doc.get("odometry")
        anchors = list(doc["range"]["anchors"].values())
        field = "%.3f m / %.1f s" % (np.mean([a["field_sd_m"] for a in anchors]), anchors[0]["field_time_constant_s"]) \
            if anchors and anchors[0]["field_sigma"] > 0 else "none"
        odometry = ["%+.2f %%" % (100 * o["distance_scale"]), "%+.2f %%" % (100 * o["turn_scale"]),
                    "%+.3f deg/s" % o["heading_drift_deg_per_s"], "%+.3f deg/m" % o["heading_drift_deg_per_m"]] \
            if o else ["-"] * 4
        lines.append("| %s | %s | %s |" % (bag, " | ".join(odometry), field))
    return lines


def table_cell(metrics):
    """RMSE_tot (cm) / mean NEES / share inside the 95 % ellipse of one bag's metrics, "-" without."""
    if not metrics:
        return "-"
    return "%.1f / %.2f / %.0f %%" % (metrics["rmse_tot"], metrics["mean_nees"], 100 * metrics["inside_95"])


def site_table(gt, ng, bags):
    """RMSE_tot (cm) / mean NEES / inside the 95 % ellipse per bag, both calibrations."""
    lines = ["| method | calibration | " + " | ".join(bags) + " | average |", "|---|---|" + "---|" * (len(bags) + 1)]
    methods = ROWS + sorted(m for m in set(gt) | set(ng) if m not in ROWS)
    for label, by in (("ground truth", gt), ("none (self-calibration)", ng)):
        for method in methods:
            true_model = method == ORACLE or method in ERROR_ORACLE_ROWS
            if method not in by or (true_model and by is ng):
                continue
            average = {k: _mean(by, method, k) for k in ("rmse_tot", "mean_nees", "inside_95")}
            cells = " | ".join(table_cell(by[method].get(b)) for b in bags)
            lines.append("| %s | %s | %s | %s |" % (_label(method), "true model" if true_model else label, cells,
                                                    table_cell(average)))
    return lines


# Each motion model's oracle given the true error processes (the reachability column).
ORACLE_OF = {DEFAULT: "error_oracle", ODOMETRY: "error_oracle_odometry"}
WITHIN_ORACLE = 1.15  # issue 30: the new scenario set within 1.15x its oracle row
ODOMETRY_RATIO = 0.55  # ... and odometry <= 0.55x constant velocity


def _runs(by, method):
    """{bag: metrics} of `method`'s bags with metrics."""
    return {b: m for b, m in by.get(method, {}).items() if m}


def _honesty(by, method):
    """(whether every bag is tight and honest, "NEES a-b, c-d %") of `method`, None without it.
    The shares with one decimal: rounded to whole percent, 98.4 % would read as inside the band."""
    runs = list(_runs(by, method).values())
    if not runs:
        return None
    nees = [m["mean_nees"] for m in runs]
    inside = [m["inside_95"] for m in runs]
    ok = all(TIGHT_NEES[0] <= n <= TIGHT_NEES[1] for n in nees) and \
        all(TIGHT_INSIDE[0] <= i <= TIGHT_INSIDE[1] for i in inside)
    return ok, "NEES %.2f-%.2f, %.1f-%.1f %%" % (min(nees), max(nees), 100 * min(inside), 100 * max(inside))


def _ratio(numerator, denominator):
    """Mean RMSE_tot of two {bag: metrics} over the bags both have, None without any."""
    bags = sorted(set(numerator) & set(denominator))
    if not bags:
        return None
    return float(np.mean([numerator[b]["rmse_tot"] for b in bags]) /
                 np.mean([denominator[b]["rmse_tot"] for b in bags]))


DISTANCE_SCALE_WITHIN = 0.005  # issue 30: the estimated distance scale within 0.5 % ... after 60 s of driving


def _distance_scale(by, method, estimated_only=False):
    """(whether every bag's estimate is within DISTANCE_SCALE_WITHIN of its truth, "...") after
    error_estimates.DRIVING_S of driving (evaluation.evaluate_bag's metrics; the runs' true
    scales beside: a run whose scale is within the bound passes with the state at its prior),
    None without the method or the runs' truth; "not estimated" where the filter has no
    distance scale state (with estimated_only: None)."""
    runs = _runs(by, method)
    if not runs or not any("distance_scale" in m for m in runs.values()):
        return None
    found = [m["distance_scale"] for m in runs.values() if m.get("distance_scale")]
    if len(found) < len(runs):
        return None if estimated_only else (False, "not estimated in %d of %d runs (no distance scale state)" % (
            len(runs) - len(found), len(runs)))
    def span(key, scale=100.0):
        values = [scale * abs(f[key]) for f in found]
        return "%.2f-%.2f" % (min(values), max(values))
    return max(abs(f["distance_scale_error"]) for f in found) <= DISTANCE_SCALE_WITHIN, \
        "|error| %s %% (reported sd %s %%; the runs' true |scale| %s %%, after %s s of driving)" % (
            span("distance_scale_error"), span("distance_scale_sd"), span("true_distance_scale"),
            span("driving_s", 1.0))


def targets(gt, ng):
    """Issue 30's targets for this site, today's figures, and beside each what the oracle
    given the simulator's true error processes reaches ("-" where evaluate --error-oracle did
    not run). Each calibration's rows against its own oracle rows (the oracle takes the
    sidecar's keys other than the range model and the states, e.g. an odometry noise the
    truth does not give), the ground truth's where a result has none. The oracle is the
    filter's model set from the truth, not a bound (a first-order Gauss-Markov state is not
    the smooth field the simulator draws, and its true parameters are not the model's best
    ones): a target it misses says the model at its true setting does not reach it."""
    rows = []

    def target(text, value, ok, oracle):
        reach = "-" if oracle is None else "%s (%s)" % (oracle[1], "meets it" if oracle[0] else "misses it")
        rows.append("| %s | %s | %s | %s |" % (text, value, "yes" if ok else "**no**", reach))

    def ratio_target(text, value, bound, oracle_value):
        if value is not None:
            target(text, "%.2fx" % value, value <= bound,
                   None if oracle_value is None else (oracle_value <= bound, "%.2fx" % oracle_value))

    for label, by in (("ground truth", gt), ("none", ng)):
        oracles = by if any(ORACLE_OF[m] in by for m in ORACLE_OF) else gt
        for method in (DEFAULT, ODOMETRY):
            honesty = _honesty(by, method)
            if honesty is not None:
                target("tight and honest in every bag (mean NEES 1.3-3.0, 90-98 %% inside): %s (calibration: %s)"
                       % (_label(method), label), honesty[1], honesty[0], _honesty(oracles, ORACLE_OF[method]))
            ratio_target("within %.2fx its oracle row (%s / %s, calibration: %s)" % (
                WITHIN_ORACLE, _label(method), _label(ORACLE_OF[method]), label),
                _ratio(_runs(by, method), _runs(oracles, ORACLE_OF[method])), WITHIN_ORACLE, None)
        for method in (ODOMETRY, STATES_ORACLE):
            scale = _distance_scale(by, method)
            if scale is not None:
                target("the estimated distance scale within %.1f %% of the run's true one after %.0f s of driving (%s, "
                       "calibration: %s)" % (100 * DISTANCE_SCALE_WITHIN, error_estimates.DRIVING_S, _label(method),
                                             label),
                       scale[1], scale[0],
                       _distance_scale(oracles, ORACLE_OF[ODOMETRY], estimated_only=True) if method == ODOMETRY else None)
        ratio_target("odometry <= %.2fx constant velocity (Nov-EKF, calibration: %s)" % (ODOMETRY_RATIO, label),
                     _ratio(_runs(by, ODOMETRY), _runs(by, DEFAULT)), ODOMETRY_RATIO,
                     _ratio(_runs(oracles, ORACLE_OF[ODOMETRY]), _runs(oracles, ORACLE_OF[DEFAULT])))
    return rows


def report(pairs, output_dir):
    """pairs: [(with-ground-truth results.json, without results.json), ...], one per site."""
    text = []
    for with_gt, without_gt in pairs:
        gt, ng = _by(with_gt), _by(without_gt)
        paths = {r["label"]: r["bag"] for r in _results(with_gt)}
        truth = _truth(paths)
        site = next(iter(truth.values()))["run"]["site"] if truth else os.path.basename(os.path.dirname(with_gt))
        bags = _bags(gt)
        text += ["#### %s: RMSE_tot (cm) / mean NEES (ideal 2) / inside the 95 %% ellipse, trainer-calibrated" % site, ""]
        text += site_table(gt, ng, bags) + [""]
        if truth:
            text += ["The runs' true errors (RUN.truth.yaml):", ""] + truth_table(truth) + [""]
        rows = targets(gt, ng)
        if ORACLE in gt and DEFAULT in gt:  # not the oracle: that one is given the error processes
            r = _mean(gt, DEFAULT, "rmse_tot") / _mean(gt, ORACLE, "rmse_tot")
            rows.append("| (for reference) default, constant velocity / the static oracle (true bias and scale, no "
                        "field, no multipath) | %.2fx | - | - |" % r)
        text += ["| target (issue 30) | measured | met | the oracle given the true error processes |",
                 "|---|---|---|---|"] + rows + [""]
    write_markdown(output_dir, "persistent_errors.md", "\n".join(text))
    return 0
