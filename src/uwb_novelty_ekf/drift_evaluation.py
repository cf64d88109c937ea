"""A site that changes after its calibration (cfg/scenarios/drift): the drift monitor and
recalibrate, measured.

The drift set is one three-minute run of the lab driven four times with the same
trajectory and noise: unchanged, A3's ranges 0.4 m longer from 90 s on (an antenna
delay), A3 moved 0.5 m away from the lab (its ranges longer) and A3 moved 0.5 m sideways
(across the lines of sight: its ranges change little). For each, with the shipped
configuration of 6 and 4 anchors:

- the drift monitor (replay_bag's drift line): which anchors it flags and when, after the
  change; its largest mean innovation against its limit;
- the RMSE of the last 45 s (135-180 s) with the configuration in use, after `recalibrate`
  on the 40 s before (95-135 s: the robot's own recent recording, no ground truth), and
  of the unchanged run's same 45 s with the configuration in use (the pre-change figure:
  the same path and noise). The recalibration is judged on time it was not fitted on.

And the false alarms: the drift monitor over every scenario of the evaluation grid
(the paper's scenarios and the training runs, 6/5/4 anchors) with the shipped
configurations.
"""
import glob
import json
import os
import re
import tempfile

from . import bag_io, evaluation, recalibration

CHANGE_AT = 90.0              # s into the run (the scenarios' anchor_changes)
RECENT = (95.0, 135.0)        # s: what recalibrate gets
TEST = (135.0, 181.0)         # s: where the recalibration is judged
RUNS = ("drift_unchanged", "drift_offset_a3", "drift_moved_a3", "drift_moved_a3_sideways")
NOMINAL = ("scenario_1", "scenario_2", "scenario_3", "train_random")  # no obstacle, nothing changed
TARGET_RATIO = 1.10           # RMSE after recalibration within 10 % of the pre-change figure


def rmse(bag, config, work):
    est, _, _ = evaluation.run_replay_bag(bag, config, "novelty_full", {},
                                          os.path.join(work, "%s__%s" % (os.path.basename(bag),
                                                                          os.path.basename(config))))
    err = evaluation.errors(evaluation.read_estimates(est), bag_io.read_ground_truth(bag))
    return evaluation.metrics(err)["rmse_tot"], evaluation.consistency(err)["inside_95"]


def false_alarms(grid_dir, models_dir, work):
    rows = []
    for bag in sorted(glob.glob(os.path.join(grid_dir, "*_[456]anchors.bag"))):
        name, n = re.match(r"(.*)_(\d)anchors\.bag", os.path.basename(bag)).groups()
        config = os.path.join(models_dir, "lab_%s_anchors_config.yaml" % n)
        flagged, limit, _ = recalibration.drift_verdict(bag, config, work)
        rows.append({"scenario": name, "anchors": int(n), "flagged": sorted(flagged), "limit": limit,
                     "nominal": name.startswith(NOMINAL)})
    return rows


def run(drift_dir, grid_dir, models_dir, output_dir, log=print):
    os.makedirs(output_dir, exist_ok=True)
    work = tempfile.mkdtemp(prefix="uwb_drift_")
    runs = []
    for n in (6, 4):
        config = os.path.join(models_dir, "lab_%d_anchors_config.yaml" % n)
        unchanged_test = bag_io.slice_bag(os.path.join(drift_dir, "drift_unchanged_%danchors.bag" % n),
                                          os.path.join(work, "unchanged_%d_test.bag" % n), *TEST)
        before = rmse(unchanged_test, config, work)
        for name in RUNS:
            bag = os.path.join(drift_dir, "%s_%danchors.bag" % (name, n))
            flagged, limit, largest = recalibration.drift_verdict(bag, config, work)
            start = bag_io.read_range_messages(bag)[0][0]
            recent = bag_io.slice_bag(bag, os.path.join(work, "%s_%d_recent.bag" % (name, n)), *RECENT)
            test = bag_io.slice_bag(bag, os.path.join(work, "%s_%d_test.bag" % (name, n)), *TEST)
            new_config = os.path.join(output_dir, "recalibrated", "%s_%danchors.yaml" % (name, n))
            lines = []
            changed = recalibration.recalibrate([recent], config, new_config, log=lines.append)
            with open(os.path.splitext(new_config)[0] + ".log", "w") as f:
                f.write("\n".join(lines) + "\n")
            as_is, after = rmse(test, config, work), rmse(test, new_config, work)
            runs.append({
                "run": name, "anchors": n, "limit_m": limit,
                "flagged": {a: {"after_change_s": v[0] - start - CHANGE_AT, "alarms": v[1], "largest_m": v[2]}
                            for a, v in flagged.items()},
                "largest_a3_m": largest.get("A3"),
                "recalibrated": {a: {"choice": c[0], "held_out_rms": c[1]} for a, c in changed.items()},
                "rmse_unchanged_cm": before[0], "rmse_as_is_cm": as_is[0], "rmse_recalibrated_cm": after[0],
                "inside_recalibrated": after[1], "ratio": after[0] / before[0],
            })
            log("%d anchors, %s: drift monitor %s; recalibrate changed %s; RMSE of the last 45 s: unchanged run "
                "%.2f cm, as is %.2f cm, recalibrated %.2f cm (%.2fx)" % (
                    n, name, ", ".join("%s at +%.1f s" % (a, v["after_change_s"]) for a, v in runs[-1]["flagged"].items())
                    or "none", ", ".join("%s (%s)" % (a, c["choice"]) for a, c in runs[-1]["recalibrated"].items())
                    or "nothing", before[0], as_is[0], after[0], after[0] / before[0]))
    alarms = false_alarms(grid_dir, models_dir, work)
    result = {"runs": runs, "grid": alarms}
    with open(os.path.join(output_dir, "drift.json"), "w") as f:
        json.dump(result, f, indent=1)
    text = report(result)
    with open(os.path.join(output_dir, "drift.md"), "w") as f:
        f.write(text)
    print(text)
    return result


def report(result):
    out = ["# A site that changes: the drift monitor and recalibrate", "",
           "Drift set (cfg/scenarios/drift), the change at 90 s; RMSE of the last 45 s (135-180 s); "
           "`recalibrate` on 95-135 s, no ground truth. Unchanged = the same 45 s of the unchanged run.", "",
           "| run | anchors | drift monitor (after the change) | largest A3 mean innovation / limit (m) | "
           "recalibrate changed | RMSE unchanged | as is | recalibrated | ratio | inside 95 % |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in result["runs"]:
        flagged = ", ".join("%s +%.1f s" % (a, v["after_change_s"]) for a, v in r["flagged"].items()) or "none"
        changed = ", ".join("%s (%s)" % (a, c["choice"]) for a, c in r["recalibrated"].items()) or "nothing"
        out.append("| %s | %d | %s | %+.3f / %.3f | %s | %.2f | %.2f | %.2f | %.2fx | %.0f %% |" % (
            r["run"], r["anchors"], flagged, r["largest_a3_m"] or float("nan"), r["limit_m"], changed,
            r["rmse_unchanged_cm"], r["rmse_as_is_cm"], r["rmse_recalibrated_cm"], r["ratio"],
            100 * r["inside_recalibrated"]))
    changed_runs = [r for r in result["runs"] if r["run"] != "drift_unchanged"]
    worst = max(r["ratio"] for r in changed_runs)
    out += ["", "- recalibrated RMSE within %.0f %% of the pre-change figure in every changed run: %s (worst %.2fx)"
            % (100 * (TARGET_RATIO - 1), "met" if worst <= TARGET_RATIO else "NOT met", worst)]
    late = [r for r in changed_runs if "A3" not in r["flagged"] or r["flagged"]["A3"]["after_change_s"] > 60]
    out.append("- drift WARN naming A3 within 60 s of the change: %s" % (
        "every changed run" if not late else "not in " + ", ".join("%s (%d anchors)" % (r["run"], r["anchors"])
                                                                     for r in late)))
    wrong = [r for r in result["runs"] if set(r["flagged"]) - {"A3"} or (r["run"] == "drift_unchanged" and r["flagged"])]
    out.append("- other anchors flagged in the drift set: %s" % (
        "none" if not wrong else ", ".join("%s (%d anchors): %s" % (r["run"], r["anchors"], sorted(r["flagged"]))
                                           for r in wrong)))
    nominal = [g for g in result["grid"] if g["nominal"]]
    nominal_alarms = [g for g in nominal if g["flagged"]]
    out.append("- false alarms on the evaluation grid's nominal runs (scenarios 1-3 and the training runs, no obstacle, "
               "%d runs): %s" % (len(nominal), "none" if not nominal_alarms else ", ".join(
                   "%s/%d: %s" % (g["scenario"], g["anchors"], g["flagged"]) for g in nominal_alarms)))
    obstacles = [g for g in result["grid"] if not g["nominal"]]
    out.append("- the grid's obstacle scenarios (4-9: a cabinet, a plate for 25 s, a pillar for the whole run), "
               "anchors flagged: " + "; ".join("%s/%d: %s" % (g["scenario"], g["anchors"], ", ".join(g["flagged"]) or
                                                               "none") for g in obstacles))
    return "\n".join(out) + "\n"
