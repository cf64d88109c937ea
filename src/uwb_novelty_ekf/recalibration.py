"""Recalibration from the robot's own recent recordings, without ground truth.

A site changes after training: an anchor re-mounted or knocked, a new antenna cable, a
firmware update. The drift monitor (DriftMonitor) says which anchor no longer fits;
`recalibrate` refits that anchor from bags the robot recorded since, starting from the
configuration in use, and trusts the rest of the calibration:

1. the anchors examined: those given, else all of them when there are four or more (so
   that three are left to fix the path without the one examined), else those the drift
   monitor flags when the recent bags are replayed with the configuration in use (its
   verdict is printed either way: it misses a move across the lines of sight, which the
   estimate absorbs, and which the leave-one-out check below finds; with the monitor off,
   drift_threshold 0, there is no verdict);
2. per anchor examined, the robot's path from the filter with the configuration in use
   and that anchor's ranges left out (the others are trusted); its ranges less the
   novelty bias the filter removes besides anchor_bias (0 with a calibrated model; the
   core's bias_offset and bias_slope without a calibration);
3. per anchor examined, three candidates, chosen by held-out error over the two halves of
   its ranging time in the recent data (fit on one, score on the other, both ways; the
   simplest within range_error_model.MIN_IMPROVEMENT of the best): `unchanged` (the
   offset in force), `offset` (a new anchor_bias: a changed antenna delay) and `moved` (a
   new horizontal position, the offset kept: a re-mounted anchor keeps its antenna delay;
   a ground robot's ranges cannot tell a height change from an offset, so the height
   stays; not a candidate when no offset was ever set, a sidecar without a calibration:
   there is no antenna delay to keep, and an offset error would look like a move). An
   anchor with too few ranges, or none in a half, is reported as not judged, with the
   reason; nothing judged at all is an error. Refitting every anchor and the path
   together instead (the trainer's self-calibration) was tried and refused: a moved
   anchor made it shift the offsets of the unchanged anchors, and the estimate got worse
   (measured: 9.9 -> 22.5 cm, with four anchors), although its innovations looked better;
4. optionally (`fine_tune_epochs` > 0, the default when an anchor changed) the
   autoencoder is trained further from its current weights (read back from its ONNX file)
   on the recent range vectors, in the current normalisation and with its training's
   denoising, validated on held-out blocks of the recent data before and after: the
   changed anchor's new ranges are novel to the old network, which would otherwise keep
   de-weighting it;
5. the result is a new model pair (a copy of the ONNX, or the fine-tuned one, with its
   sidecar: the calibration with the new offsets, one made for a sidecar without) and a
   configuration that uses it (with the new positions, and the new offsets when it sets
   anchor_bias itself: that one wins), ready for `evaluate` and `~reload_model`.
"""
import copy
import os
import re
import shutil
import subprocess
import tempfile

import numpy as np
import torch
import yaml

from . import bag_io, evaluation, range_error_model, training
from .autoencoder_model import NoveltyAutoencoder, export_onnx, normalise, write_sidecar, write_yaml

CANDIDATES = ("unchanged", "offset", "moved")  # in order of freedom
DEFAULT_FINE_TUNE_EPOCHS = 50
HALVES = 2
MIN_RANGES = 20       # an anchor's ranges (inside the path the others give) below which it is not refitted
MIN_HALF_RANGES = 10  # ranges a held-out half needs, and the rest to fit on


def load_current(config_path):
    """(configuration dict, absolute model path, sidecar dict) of the configuration in use."""
    with open(config_path) as f:
        cfg = yaml.safe_load(f)
    if not cfg.get("model"):
        raise ValueError("%s: no model; recalibrate starts from a configuration that uses one" % config_path)
    model = cfg["model"]
    if not os.path.isabs(model):
        model = os.path.join(os.path.dirname(os.path.abspath(config_path)), model)
    with open(os.path.splitext(model)[0] + ".yaml") as f:
        sidecar = yaml.safe_load(f)
    ids = [str(a["id"]) for a in cfg["anchors"]]
    if [str(a) for a in sidecar["anchor_ids"]] != ids:
        raise ValueError("%s: the model's anchors %s differ from the configuration's %s"
                         % (model, sidecar["anchor_ids"], ids))
    return cfg, model, sidecar


def network_from_onnx(onnx_path, architecture):
    """The PyTorch network with the weights of an exported model (the initialisers carry
    the state_dict's names)."""
    import onnx
    from onnx import numpy_helper

    n, e1, e2, d1, _ = architecture
    net = NoveltyAutoencoder(n, e1=e1, e2=e2, d1=d1)
    weights = {i.name: torch.tensor(numpy_helper.to_array(i).copy()) for i in onnx.load(onnx_path).graph.initializer}
    net.load_state_dict(weights)
    return net


def fine_tune(bags, cfg, model_path, sidecar, output, epochs, lr, seed, log):
    """Trains the current network further on the recent bags; exports `output`. Returns the
    validation intervals (the calibration's held-out blocks) and the sidecar's record."""
    ids = [str(a["id"]) for a in cfg["anchors"]]
    positions = np.array([a["position"] for a in cfg["anchors"]], float)
    ranges, _, _, stamps = training.load_training_data(bags, ids, float(cfg.get("tag_height", 0.0)), positions,
                                                       with_stamps=True)
    lo, hi = np.percentile(ranges, 0.5, axis=0), np.percentile(ranges, 99.5, axis=0)
    inside = np.all((ranges >= lo) & (ranges <= hi), axis=1)  # gross outliers out, as in training
    ranges, stamps = ranges[inside], stamps[inside]
    norm = sidecar["normalization"]
    range_min, range_max = np.array(norm["range_min"], float), np.array(norm["range_max"], float)
    x = torch.tensor(normalise(ranges, range_min, range_max), dtype=torch.float32)
    train_idx, val_idx, intervals = training.blocked_split(stamps, 0.2, np.random.default_rng(seed))
    if len(train_idx) < 10 or len(val_idx) < 2:
        raise ValueError("too little recent data to fine-tune (%d training, %d validation vectors)"
                         % (len(train_idx), len(val_idx)))
    done = sidecar.get("training", {})
    arch = done.get("architecture", [len(ids), 15, 30, 15, len(ids)])
    net = network_from_onnx(model_path, arch)
    loss = torch.nn.MSELoss()
    with torch.no_grad():
        before = float(loss(net(x[val_idx]), x[val_idx]))
    net, history = training._train(x[train_idx], x[val_idx], arch[1], arch[2], int(done.get("batch", 32)), lr, epochs,
                                   seed, spans=torch.tensor(range_max - range_min, dtype=torch.float32),
                                   corruption=float(done.get("denoising_max_error_m", 0.0)),
                                   corruption_fraction=float(done.get("denoising_fraction", 0.5)) or 0.5, model=net)
    net.eval()
    after = history[-1][1]
    export_onnx(net, output)
    worst = training.check_onnx_with_opencv(output, net, x[val_idx])
    if not worst <= training.ONNX_TOLERANCE:
        raise RuntimeError("%s: OpenCV dnn differs from PyTorch by %.2e" % (output, worst))
    log("fine-tuned the autoencoder on %d recent vectors (%d validation in %d blocks), %d epochs at lr %g: "
        "validation MSE %.3e before, %.3e after" % (len(x), len(val_idx), len(intervals), epochs, lr, before, after))
    record = {"bags": [os.path.basename(b) for b in bags], "samples": int(len(x)), "epochs": epochs, "lr": lr,
              "validation_mse_before": before, "validation_mse_after": after, "opencv_max_abs_diff": worst}
    return intervals, record


def drift_verdict(bag, config, work):
    """replay_bag's drift lines for `bag` with `config`: ({anchor: (first alarm stamp,
    alarms, largest mean innovation)} for the anchors that drifted, the limit (m),
    {anchor: largest mean innovation}); ({}, None, {}) when replay_bag prints no drift
    line (the monitor is off: drift_threshold 0)."""
    cmd = [evaluation.find_tool("replay_bag"), "--bag", bag, "--config", config, "--output",
           os.path.join(work, os.path.basename(bag) + ".csv")]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError("replay_bag failed on %s: %s" % (bag, proc.stderr.strip()))
    err = proc.stderr
    line = next((l for l in err.splitlines() if l.startswith("replay_bag: drift (")), None)
    if line is None:
        return {}, None, {}
    limit = float(re.search(r"limit ([0-9.]+) m", line).group(1))
    flagged = {m.group(1): (float(m.group(2)), int(m.group(3)), float(m.group(4)))
               for m in re.finditer(r" (\S+?)=([-0-9.]+)/(\d+)/([-+0-9.]+)", line.split("):", 1)[1])}
    largest_line = next(l for l in err.splitlines() if "largest mean innovation per anchor" in l)
    largest = {m.group(1): float(m.group(2)) for m in re.finditer(r" (\S+?)=([-+0-9.]+)", largest_line.split(":", 2)[2])}
    return flagged, limit, largest


def drifted_anchors(bags, config_path, work, log=lambda *_: None):
    """The anchors the drift monitor flags on any of `bags` with the configuration in use,
    and the bags on which it gives no verdict (drift_verdict); both logged."""
    flagged, silent = [], []
    for bag in bags:
        drifted, limit, _ = drift_verdict(bag, config_path, work)
        flagged += [a for a in drifted if a not in flagged]
        if limit is None:
            silent.append(bag)
    no_verdict = ("no verdict on %s (replay_bag printed no drift line: drift_threshold 0 turns the monitor off)"
                  % ", ".join(os.path.basename(b) for b in silent))
    verdict = ", ".join(flagged) + " drifted" if flagged else "no anchor drifted"
    log("the drift monitor on the recent bags: " + (no_verdict if len(silent) == len(bags) else
                                                     verdict + ("; " + no_verdict if silent else "")))
    return flagged, silent


def configured_mode(config_path):
    """The filter mode the configuration runs (the core's default, novelty_full, when it sets
    none): the paths and the biases recalibrate measures are the ones the filter has."""
    return evaluation.config_value(config_path, "mode", None) or "novelty_full"


def nominal_novelty_bias(bags, config_path, bias, ids, work):
    """The bias (m) the filter removes from a nominal range besides its anchor's
    anchor_bias, in the configured mode: novelty_full's bias_offset + bias_slope x score,
    static_bias in static mode, 0 in novelty_cov (replay_bag's per-range `bias` less the
    anchor_bias `bias` in force). 0 with a calibrated model (its
    calibration sets bias_offset and bias_slope to 0, the offsets are in anchor_bias); the
    core's defaults without a calibration (0.115 m + 0.885 m per unit score), which the
    candidates' anchor_bias must not count again. The median over every anchor's ranges,
    not each anchor's own: a changed anchor's ranges are novel to the network, which
    scores them high, so its own would be the network's reaction to the change."""
    index = {a: i for i, a in enumerate(ids)}
    values = []
    for k, bag in enumerate(bags):
        _, novelty_csv, _ = evaluation.run_replay_bag(bag, config_path, configured_mode(config_path), {},
                                                      os.path.join(work, "novelty_%d" % k), novelty=True)
        rows = evaluation.read_ranges(novelty_csv)
        known = np.array([a in index for a in rows["anchor_id"]], bool)
        in_force = np.array([bias[index[a]] for a in rows["anchor_id"][known]], float)
        values.append(np.asarray(rows["bias"], float)[known] - in_force)
    values = np.concatenate(values) if values else np.zeros(0)
    values = values[np.isfinite(values)]
    return float(np.median(values)) if len(values) else 0.0


def without_anchors(bag, ids, target):
    """A copy of `bag` whose range messages leave out the anchors `ids`."""
    import rosbag

    with rosbag.Bag(bag) as src, rosbag.Bag(target, "w") as out:
        for topic, msg, t in src.read_messages():
            if topic == "/uwb/ranges":
                msg.ranges = [r for r in msg.ranges if r.anchor_id not in ids]
                if not msg.ranges:
                    continue
            out.write(topic, msg, t)
    return target


def anchor_observations(bags, config_path, anchor, work, novelty_bias=0.0):
    """The anchor's ranges in `bags`, less the filter's `novelty_bias`
    (nominal_novelty_bias: what is left is for its anchor_bias to explain), and which half
    of the anchor's ranging time in its bag each is in, with the tag's position then, from
    the filter with the configuration in use and this anchor's ranges left out (a
    leave-one-out path: the anchor's own ranges cannot pull it). The halves are of the
    anchor's own ranges, not of the recording: an anchor that stopped ranging halfway (a
    flat battery) still has two halves to hold out."""
    obs = {"half": [], "range": [], "tag": []}
    for k, bag in enumerate(bags):
        trimmed = without_anchors(bag, {anchor}, os.path.join(work, "without_%s_%d.bag" % (anchor, k)))
        est_csv, _, _ = evaluation.run_replay_bag(trimmed, config_path, configured_mode(config_path), {},
                                                  os.path.join(work, "path_%s_%d" % (anchor, k)))
        est = evaluation.read_estimates(est_csv)
        ok = np.isfinite(est["x"]) & np.isfinite(est["y"])
        if ok.sum() < 2:
            continue
        path = np.column_stack([est["stamp"][ok], est["x"][ok], est["y"][ok]])
        t0, t1 = path[0, 0], path[-1, 0]
        mine = [(stamp, r) for stamp, ranges in bag_io.read_range_messages(bag) if t0 <= stamp <= t1
                for anchor_id, r in ranges if anchor_id == anchor and np.isfinite(r)]
        if not mine:
            continue
        stamps, ranges = np.array(mine, float).T
        first, last = stamps.min(), stamps.max()
        obs["half"] += list(k * HALVES + np.minimum((HALVES * (stamps - first) / max(last - first, 1e-9)).astype(int),
                                                    HALVES - 1))
        obs["range"] += list(ranges - novelty_bias)
        obs["tag"] += list(np.column_stack([np.interp(stamps, path[:, 0], path[:, 1]),
                                            np.interp(stamps, path[:, 0], path[:, 2])]))
    return {k: np.asarray(v, float).reshape(len(v), -1) if k == "tag" else np.asarray(v, float)
            for k, v in obs.items()}


def held_out_halves(half):
    """The halves a refit can be scored on: MIN_HALF_RANGES ranges in it, as many in the rest."""
    return [h for h in np.unique(half) if min(np.sum(half == h), np.sum(half != h)) >= MIN_HALF_RANGES]


def why_not_judged(obs):
    """Why the anchor's observations (anchor_observations) cannot judge it, or None."""
    if len(obs["range"]) < MIN_RANGES:
        return "only %d ranges in the recent bags while the others give a path (need %d)" % (
            len(obs["range"]), MIN_RANGES)
    if not held_out_halves(obs["half"]):
        counts = [int(np.sum(obs["half"] == h)) for h in np.unique(obs["half"])]
        return ("its %d ranges fall in the halves of its ranging time as %s: none holds %d with as many in the "
                "rest, so no refit can be scored on ranges it was not fitted on"
                % (len(obs["range"]), "/".join(map(str, counts)), MIN_HALF_RANGES))
    return None


def _fit(candidate, tag, ranges, position, bias, scale, tag_height):
    """(position, bias) of `candidate` fitted to the ranges (least absolute deviations),
    the anchor's range scale kept: range = (1 + scale) x distance + bias."""
    from scipy.optimize import least_squares

    def distance(xy):
        return (1.0 + scale) * np.sqrt(np.sum((tag - xy) ** 2, axis=1) + (tag_height - position[2]) ** 2)

    if candidate == "unchanged":
        return position, bias
    if candidate == "offset":
        return position, float(np.median(ranges - distance(position[:2])))
    # A re-mounted anchor keeps its antenna delay: the offset stays, the position moves
    # (fitting both is degenerate here: from one side of an anchor, moving it towards the
    # robot and lengthening its ranges look alike; measured, it extrapolated 0.37 m off).
    residual = ranges - distance(position[:2]) - bias
    spread = max(float(np.median(np.abs(residual - np.median(residual)))), 1e-6)
    sol = least_squares(lambda xy: ranges - distance(xy) - bias, position[:2], loss="soft_l1", f_scale=spread)
    return np.r_[sol.x, position[2]], bias


def refit_anchor(obs, position, bias, scale, tag_height, candidates=CANDIDATES):
    """The candidates' held-out RMS (fit on one half of the recent data, scored on the
    other, both ways; errors clipped at range_error_model.CLIP_SIGMAS robust sigmas) and
    the choice: the simplest within MIN_IMPROVEMENT of the best, refitted on all of it.
    Observations that why_not_judged refuses have no half to hold out: ValueError."""
    halves = held_out_halves(obs["half"])
    if not halves:
        raise ValueError("no half of the anchor's ranges can be held out (why_not_judged)")
    table = {}
    for c in candidates:
        errors = []
        for h in halves:
            fit_on, test_on = obs["half"] != h, obs["half"] == h
            p, b = _fit(c, obs["tag"][fit_on], obs["range"][fit_on], position, bias, scale, tag_height)
            d = (1.0 + scale) * np.sqrt(np.sum((obs["tag"][test_on] - p[:2]) ** 2, axis=1) + (tag_height - p[2]) ** 2)
            errors.append(obs["range"][test_on] - d - b)
        e = np.concatenate(errors)
        limit = range_error_model.CLIP_SIGMAS * max(range_error_model.robust_sigma(e), 1e-9)
        table[c] = float(np.sqrt(np.mean(np.clip(e, -limit, limit) ** 2)))
    best = min(table.values())
    choice = next(c for c in candidates if table[c] <= best * (1.0 + range_error_model.MIN_IMPROVEMENT))
    p, b = _fit(choice, obs["tag"], obs["range"], position, bias, scale, tag_height)
    return choice, table, p, b


def range_model_in_force(cfg, sidecar, n):
    """(anchor_bias, anchor_scale, whether the offsets were ever set) as the filter has
    them: the configuration's own lists win over the model's calibration, which
    paper_defaults turns off (config_file.cpp, applyModelCalibration); a list that neither
    gives is 0 for every anchor, and for the offsets that 0 is no antenna delay anyone
    measured (a sidecar without a calibration: format 1), not a calibrated one."""
    calib = {} if cfg.get("paper_defaults") else (sidecar.get("calibration") or {})

    def in_force(key):
        if key in cfg:
            return [float(v) for v in cfg[key]] or [0.0] * n, True
        if calib.get(key):
            return [float(v) for v in calib[key]], True
        return [0.0] * n, False

    bias, offsets_known = in_force("anchor_bias")
    return bias, in_force("anchor_scale")[0], offsets_known


def recalibrate(bags, config_path, config_output, model_output=None, fine_tune_epochs=None, lr=1e-3, seed=0,
                anchors=None, log=print):
    """Writes model_output (.onnx + sidecar) and config_output; returns what changed per
    anchor ({id: (choice, held-out table, position, bias)})."""
    cfg, model_path, sidecar = load_current(config_path)
    ids = [str(a["id"]) for a in cfg["anchors"]]
    model_output = model_output or os.path.splitext(config_output)[0] + "_model.onnx"
    if os.path.abspath(model_output) == os.path.abspath(model_path):
        raise ValueError("the new model would overwrite the one in use (%s): give another --output" % model_path)
    if os.path.abspath(os.path.splitext(model_output)[0] + ".yaml") == os.path.abspath(config_output):
        raise ValueError("the new model's sidecar would be %s, the configuration to write: give another --output"
                         % config_output)
    unknown = [a for a in (anchors or []) if a not in ids]
    if unknown:
        raise ValueError("--anchors: %s not in the configuration (%s)" % (", ".join(unknown), ", ".join(ids)))
    work = tempfile.mkdtemp(prefix="uwb_recalibration_")
    flagged, silent = drifted_anchors(bags, config_path, work, log)
    unjudged = {}  # anchor: why it could not be judged
    # Every anchor is checked when the others can fix the path without it (three left):
    # the drift monitor misses a move across the lines of sight, which the estimate absorbs.
    examined = list(anchors) if anchors else (ids if len(ids) >= 4 else flagged)
    if not anchors and len(ids) < 4 and len(silent) == len(bags):
        for a in ids:
            unjudged[a] = ("the drift monitor gave no verdict and with %d anchors the others cannot give a path "
                           "without it (give --anchors)" % len(ids))
            log("%s: not judged: %s" % (a, unjudged[a]))
    calib = copy.deepcopy(sidecar.get("calibration", {}) or {})
    bias, scales, offsets_known = range_model_in_force(cfg, sidecar, len(ids))
    candidates = CANDIDATES
    if not offsets_known:
        # `moved` keeps the anchor's offset (a re-mounted anchor keeps its antenna delay):
        # without one ever set there is none to keep, and from one side of an anchor an
        # offset error looks like a move (measured: unchanged anchors moved 0.13-0.15 m
        # from the core's nominal bias, 0.55 m from offsets of 0 in force).
        candidates = tuple(c for c in CANDIDATES if c != "moved")
        log("no anchor_bias in force (%s): the antenna delays were never calibrated, so a move cannot be told from "
            "an offset error here; new offsets only (calibrate the site, train_autoencoder, to check for moves)"
            % ("paper_defaults" if cfg.get("paper_defaults") else "the model's sidecar has no calibration"
               if not calib else "its calibration has none"))
    out_cfg = copy.deepcopy(cfg)
    out_cfg["model"] = model_path
    working = os.path.join(work, "working_0.yaml")
    write_yaml(working, dict(out_cfg, anchor_bias=[float(v) for v in bias]))
    novelty_bias = nominal_novelty_bias(bags, working, bias, ids, work)
    if novelty_bias != 0.0:
        log("the filter removes %+.3f m of novelty bias from a nominal range besides anchor_bias (the model has %s): "
            "the candidates' anchor_bias is what is left" % (novelty_bias, "a calibration with a novelty bias" if calib
                                                            else "no calibration: the core's bias_offset and bias_slope"))
    result, judged = {}, set()
    # Greedy, one anchor at a time: a changed anchor biases the paths the others are
    # checked against (with four anchors a moved one made a second look moved), so the
    # change that explains its anchor's ranges best (the lowest held-out RMS after it) is
    # taken first and the rest checked again with it mended. (Taking the largest gain over
    # `unchanged` instead chose the wrong anchor with four: its path, from three anchors
    # of which one had moved, was the worse, so its gain the larger.)
    while examined:
        working = os.path.join(work, "working_%d.yaml" % len(result))
        write_yaml(working, dict(out_cfg, anchor_bias=[float(v) for v in bias]))
        best = None
        for a in examined:
            i = ids.index(a)
            obs = anchor_observations(bags, working, a, work, novelty_bias)
            why = why_not_judged(obs)
            if why:
                unjudged[a] = why
                log("%s: not judged: %s" % (a, why))
                continue
            judged.add(a)
            position = np.array(out_cfg["anchors"][i]["position"], float)
            fit = refit_anchor(obs, position, bias[i], scales[i], float(cfg.get("tag_height", 0.0)), candidates)
            log("%s: held-out RMS over the halves of the recent data: %s -> %s" % (
                a, ", ".join("%s %.4f m" % kv for kv in fit[1].items()), fit[0]))
            if fit[0] != "unchanged" and (best is None or fit[1][fit[0]] < best[0]):
                best = (fit[1][fit[0]], a, position, fit)
        examined = [x for x in examined if x not in unjudged]
        if best is None:
            break
        _, a, position, (choice, table, p, b) = best
        i = ids.index(a)
        log("%s: %s: anchor_bias %+.3f -> %+.3f m (%+.3f), position [%s] -> [%s] (moved %.3f m)" % (
            a, choice, bias[i], b, b - bias[i], ", ".join("%.3f" % v for v in position),
            ", ".join("%.3f" % v for v in p), float(np.linalg.norm(p - position))))
        bias[i] = b
        out_cfg["anchors"][i]["position"] = [round(float(v), 4) for v in p]
        result[a] = (choice, table, p, b)
        examined = [x for x in examined if x != a]
    # With fewer than four anchors and none given, the drift monitor's verdict is the
    # judgement of the anchors it did not flag.
    by_the_monitor = [a for a in ids if a not in unjudged] if not anchors and len(ids) < 4 and len(silent) < len(
        bags) else []
    if not judged and not by_the_monitor:
        raise ValueError("nothing could be judged, nothing written: %s"
                         % "; ".join("%s: %s" % kv for kv in unjudged.items()))
    changed = list(result)
    log("changed: %s" % (", ".join("%s (%s)" % (a, r[0]) for a, r in result.items()) or "none"))
    if "anchor_bias" in cfg or cfg.get("paper_defaults"):
        # The configuration's own anchor_bias wins over the sidecar's, and paper_defaults
        # ignores the sidecar's calibration: the new offsets go into the configuration too,
        # or they would not be in force.
        out_cfg["anchor_bias"] = [float(v) for v in bias]
        if changed:
            log("%s in %s (the model's calibration is not in force over it): the new offsets are written there too"
                % ("anchor_bias is set" if "anchor_bias" in cfg else "paper_defaults is true", config_path))
    new_sidecar = copy.deepcopy(sidecar)
    # The offsets go into the new model's calibration, a sidecar without one (format 1)
    # included: there they are all it calibrates (the rest stays the core's defaults).
    if calib or any(bias):
        calib["source"] = ("recalibration from %s" % calib["source"] if calib.get("source") else
                           "recalibration (the model had no calibration)")
        calib["anchor_bias"] = [float(v) for v in bias]
        new_sidecar["calibration"] = calib
    epochs = (DEFAULT_FINE_TUNE_EPOCHS if changed else 0) if fine_tune_epochs is None else fine_tune_epochs
    os.makedirs(os.path.dirname(os.path.abspath(model_output)) or ".", exist_ok=True)
    record = {"from": os.path.abspath(model_path), "bags": [os.path.basename(b) for b in bags],
              "anchors": {a: {"choice": r[0], "held_out_rms": r[1]} for a, r in result.items()}}
    if unjudged:
        record["not_judged"] = dict(unjudged)
    if epochs > 0:
        record["fine_tuning"] = fine_tune(bags, out_cfg, model_path, sidecar, model_output, epochs, lr, seed, log)[1]
    else:
        shutil.copyfile(model_path, model_output)
        log("autoencoder kept as it is: copied to %s" % model_output)
    new_sidecar["recalibration"] = record
    norm = new_sidecar["normalization"]
    write_sidecar(os.path.splitext(model_output)[0] + ".yaml", ids, norm["range_min"], norm["range_max"],
                  {k: v for k, v in new_sidecar.items() if k not in ("format_version", "anchor_ids", "normalization")})
    out_cfg["model"] = os.path.relpath(os.path.abspath(model_output), os.path.dirname(os.path.abspath(config_output)))
    write_yaml(config_output, out_cfg)
    log("wrote %s (and its sidecar) and %s" % (model_output, config_output))
    return result
