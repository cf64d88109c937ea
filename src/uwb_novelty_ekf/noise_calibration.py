"""The motion models' noise from the training runs with ground truth: the noises that keep
the static filter's ellipse honest where the training runs went (calibration.calibrate
calls calibrate_noises once the range model and the range variance are known).

- the constant-velocity model's process noise accel_noise_density (only with ground
  truth in every bag): among ACCEL_NOISE_DENSITIES, the value whose static filter keeps
  its ellipse honest on the training runs (the odometry noise's rule below) with the
  lowest error, if that beats the default's by range_error_model.MIN_IMPROVEMENT; else the
  default (also when no value is honest: the compact array). A slow lab robot and a
  vehicle at 4 m/s do not share one value (measured: the lab x5 chose 0.016, the 60 m
  site's vehicle keeps 0.5; on the Labyrinth 0.16 would be 9 % better on the training run
  but no value reaches 95 % inside there (the best fall just short), so the default
  stays). Not from the innovations: their one-step likelihood preferred a filter that
  follows the lab's correlated multipath (it chose 50 there);
- the odometry model's noise (only when every bag has /odom and ground truth):
  the core's four defaults scaled together, by the smallest factor of ODOMETRY_SCALES at
  which the odometry-driven static filter's estimates on the training runs lie inside their
  own 95 % ellipse at least ODOMETRY_CONSISTENCY of the time overall and at least
  ODOMETRY_WORST_STRETCH in every one of the runs' contiguous stretches
  (range_error_model.folds_of): the worst stretch too, because a filter that is honest on
  average can be far off for a minute where the ranges stay biased (measured on the 60 m
  site: 96 % overall but 71 % in one stretch at the scale the average chose, and 57 %
  inside on a test run). The stretch's bar is a choice, measured on two sites: 95 % in
  every stretch made the Labyrinth's odometry 15 % worse (x32 of the defaults, 9.0 cm
  against 7.7), 85 % left the 60 m site's slow run at 85 % inside. The robot's wheels, not
  our lab's, set how much the odometry is trusted; without ground truth the defaults stay.

With two or more training runs with odometry the odometry error states' priors come from
their spread (odometry_error_states.py), kept at the noise chosen without them only where
they pay (calibrate_odometry_noise).

With range error states (range_error_states.py: range_error_sigma > 0, the range variance
then its white part) the replays run with them on, and calibrate_noises chooses the
noises a second time without them (today's variance, inflated for the residuals'
correlation, and no states) to log how the choice changes: the issue the states are for
(issue 30) is that a white-noise range model had to push the noises up by an order of
magnitude to stay honest.
"""
import os

import numpy as np
import yaml

from . import bag_io, evaluation, odometry_error_states, range_error_model

ODOMETRY_NOISE_KEYS = ("odometry_noise_along", "odometry_noise_across", "odometry_noise_turn", "odometry_noise_drift")
ODOMETRY_SCALES = tuple(10.0 ** (k / 4.0) for k in range(-4, 8))  # 0.1 .. 56, four per decade
ODOMETRY_CONSISTENCY = 0.95    # share inside the 95 % ellipse the odometry noise must give on the training runs
ODOMETRY_WORST_STRETCH = 0.90  # ... and in each of their contiguous stretches (folds_of)
ACCEL_NOISE_DENSITIES = tuple(0.5 * 10.0 ** (k / 2.0) for k in range(-4, 5))  # m^2/s^3: 0.005 .. 50, the default 0.5 among them


def _yaml_list(values):
    return "[" + ",".join("%.6f" % v for v in values) + "]"


def _training_consistency(bags, gts, cfg_path, overrides, work, tag):
    """The static filter with `overrides` on the training runs, against their ground truth:
    (share inside the 95 % ellipse overall, the same in the worst of the runs' contiguous
    stretches (range_error_model.folds_of), rms error in m)."""
    inside_by_fold, inside_all, squared, count = [], 0.0, 0.0, 0
    for i, (b, gt) in enumerate(zip(bags, gts)):
        est, _, _ = evaluation.run_replay_bag(b, cfg_path, "static", overrides, os.path.join(work, "%s_%d" % (tag, i)))
        err = evaluation.errors(evaluation.read_estimates(est), gt)
        if len(err):
            inside = evaluation.nees(err) <= evaluation.CHI2_2DOF_95
            folds = range_error_model.folds_of(np.zeros(len(err), int), err[:, 0])
            inside_by_fold += [float(np.mean(inside[folds == f])) for f in np.unique(folds)]
            inside_all += float(np.sum(inside))
            squared += float(np.sum(err[:, 1] ** 2 + err[:, 2] ** 2))
            count += len(err)
    return (inside_all / max(count, 1), min(inside_by_fold) if inside_by_fold else 0.0,
            float(np.sqrt(squared / max(count, 1))))


def _honest(row):
    """A (setting, inside overall, inside in the worst stretch, rms) row that keeps the
    ellipse honest where the training runs went: ODOMETRY_CONSISTENCY overall and
    ODOMETRY_WORST_STRETCH in every stretch."""
    return row[1] >= ODOMETRY_CONSISTENCY and row[2] >= ODOMETRY_WORST_STRETCH


def choose_accel_noise(table, default):
    """From rows (q, inside overall, inside in the worst stretch, rms): the honest q with the
    lowest rms error when it beats the default's by range_error_model.MIN_IMPROVEMENT
    (one scalar fitted on the runs that judge it: it must earn the change), else the
    default when that is honest; when the default is not, the honest q with the lowest
    error unless that error is more than MIN_IMPROVEMENT above the default's (honesty
    bought with accuracy: a large q keeps a long ellipse around a lagging estimate, which
    the reported covariance's own guards, covariance_scaling and curvature_inflation, do
    not need; measured on the Labyrinth: 50, honest there once the curvature was in the
    covariance, doubled the error); when none is (a geometry no process noise makes
    honest: the compact array), the default, whose error is known. Returns (q, why)."""
    by_q = dict((t[0], t) for t in table)
    honest = [t for t in table if _honest(t)]
    best = min(honest, key=lambda t: t[3]) if honest else None
    if default in by_q and _honest(by_q[default]):
        if best is not None and best[3] <= (1.0 - range_error_model.MIN_IMPROVEMENT) * by_q[default][3]:
            return best[0], "the honest value with the lowest error, %.0f %% below the default's" % (
                100 * (1 - best[3] / by_q[default][3]))
        return default, "the default: no honest value is %.0f %% better" % (100 * range_error_model.MIN_IMPROVEMENT)
    if best is not None and (default not in by_q
                             or best[3] <= (1.0 + range_error_model.MIN_IMPROVEMENT) * by_q[default][3]):
        return best[0], "the honest value with the lowest error (the default is not honest here)"
    if best is not None:
        return default, "the honest values cost more than %.0f %% of the default's error: the default" % (
            100 * range_error_model.MIN_IMPROVEMENT)
    return default, "none is honest in every stretch: the default"


def calibrate_accel_noise(bags, gts, cfg_path, range_calibration, work, log, honesty=None):
    """accel_noise_density (module docstring), {} when the bags cannot say; `honesty` (a
    list) gets whether any value was honest in every stretch of the training runs."""
    if not all(len(g) >= 2 for g in gts):
        log("accel_noise_density: not calibrated (needs ground truth in every training bag): the core's default")
        return {}
    default = float(evaluation.core_parameters()["accel_noise_density"]["default"])
    base = range_model_overrides(range_calibration)
    table = [(q,) + _training_consistency(bags, gts, cfg_path, dict(base, accel_noise_density="%.8g" % q), work,
                                          "accel_%g" % q) for q in ACCEL_NOISE_DENSITIES]
    q, why = choose_accel_noise(table, default)
    if honesty is not None:
        honesty.append(any(_honest(t) for t in table))
    log("accel_noise_density (static constant-velocity filter on the training runs: inside overall / in the worst "
        "stretch, rms): " + ", ".join("%.3g: %.0f / %.0f %%, %.1f cm" % (q_, 100 * a_, 100 * w_, 100 * r_)
                                      for q_, a_, w_, r_ in table) + " -> %.3g m^2/s^3 (%s)" % (q, why))
    return {"accel_noise_density": q}


def range_model_overrides(range_calibration):
    """--set overrides that give a replay the calibrated range model and variance."""
    base = {"static_variance": "%.8g" % range_calibration["static_variance"],
            "anchor_bias": _yaml_list(range_calibration["anchor_bias"])}
    for key in ("anchor_scale", "range_model_uncertainty"):
        if key in range_calibration:
            base[key] = _yaml_list(range_calibration[key])
    for key in ("accel_noise_density", "range_error_sigma", "range_error_time_constant"):
        if key in range_calibration:
            base[key] = "%.8g" % range_calibration[key]
    return base


def choose_odometry_scale(table):
    """From rows (scale, share inside overall, share inside in the worst stretch, rms):
    the smallest scale with >= ODOMETRY_CONSISTENCY overall and >= ODOMETRY_WORST_STRETCH
    in every stretch, and True; else the smallest within 1 % of the best worst stretch,
    and False."""
    good = [t for t in table if _honest(t)]
    if good:
        return min(good)[0], True
    best_worst = max(t[2] for t in table)
    return min(t for t in table if t[2] >= best_worst - 0.01)[0], False


def _odometry_noise_sweep(bags, gts, cfg_path, base, work, log, tag):
    """The odometry noise scale chosen over ODOMETRY_SCALES with `base` overrides; logs the
    table. Returns (noise keys, the chosen row: (scale, inside overall, in the worst stretch,
    rms))."""
    defaults = {k: float(evaluation.core_parameters()[k]["default"]) for k in ODOMETRY_NOISE_KEYS}
    table = []
    for scale in ODOMETRY_SCALES:
        overrides = dict(base, **{k: "%.8g" % (scale * v) for k, v in defaults.items()})
        table.append((scale,) + _training_consistency(bags, gts, cfg_path, overrides, work, "%s_%g" % (tag, scale)))
    scale, good = choose_odometry_scale(table)
    log("odometry noise (static filter with the odometry model on the training runs: inside overall / in the worst "
        "stretch, rms): "
        + ", ".join("x%.2g: %.0f / %.0f %%, %.1f cm" % (s_, 100 * a_, 100 * w_, 100 * r_) for s_, a_, w_, r_ in table)
        + " -> x%.2g of the defaults (%s)" % (scale, "the smallest with >= %.0f %% inside overall and >= %.0f %% in "
                                               "every stretch" % (100 * ODOMETRY_CONSISTENCY,
                                                                  100 * ODOMETRY_WORST_STRETCH) if good else
                                               "none reaches that: the smallest within 1 % of the best worst "
                                               "stretch"))
    return {k: scale * v for k, v in defaults.items()}, dict((t[0], t) for t in table)[scale]


def _noise_multiple(noise):
    """The odometry noise keys' factor on the core's defaults (they are scaled together)."""
    return noise[ODOMETRY_NOISE_KEYS[0]] / float(evaluation.core_parameters()[ODOMETRY_NOISE_KEYS[0]]["default"])


def calibrate_odometry_noise(bags, gts, cfg_path, range_calibration, work, log):
    """The odometry noise keys and, where they pay, the odometry error states' priors
    (odometry_error_states.py) (module docstring), {} when the bags cannot say. The states
    are kept when, at the noise chosen without them, the training runs are as honest with
    them (overall and in the worst stretch) and either MIN_IMPROVEMENT more accurate or
    honest where they were not."""
    if not all(bag_io.has_topic(b, "/odom") for b in bags):
        log("odometry noise: not calibrated (not every training bag has /odom): the core's defaults")
        return {}
    if not all(len(g) >= 2 for g in gts):
        log("odometry noise: not calibrated (needs ground truth in every training bag): the core's defaults")
        return {}
    base = dict(range_model_overrides(range_calibration), motion_model="odometry")
    noise, row = _odometry_noise_sweep(bags, gts, cfg_path, base, work, log, "odometry")
    with open(cfg_path) as f:
        tag_offset = (yaml.safe_load(f) or {}).get("tag_offset", [0.0, 0.0])
    states = odometry_error_states.calibrate(bags, gts, log, tag_offset=tuple(float(v) for v in tag_offset[:2]))
    if not states:
        return noise
    # With the noise chosen without them: the runs the states' priors came from cannot tell
    # how far the states let the noise shrink (measured on the persistent_errors 60 m site:
    # the noise they chose there, x1 of the defaults against x5.6, left 76 % and 77 % of two
    # test runs inside their ellipses; x5.6 with the states 92 % and 83 %, without 92 / 81 %).
    overrides = dict(base, **{k: "%.8g" % v for k, v in dict(noise, **states).items()})
    with_states = _training_consistency(bags, gts, cfg_path, overrides, work, "odometry_states")
    as_honest = with_states[0] >= row[1] and with_states[1] >= row[2]
    # They must earn their cost (1.5x per message): 5 % less error, or honest where the
    # noise alone is not.
    keep = as_honest and (with_states[2] <= (1.0 - range_error_model.MIN_IMPROVEMENT) * row[3]
                          or (_honest((None,) + with_states) and not _honest(row)))
    log("odometry error states: %s (the training runs at x%.2g of the default noise, inside overall / in the worst "
        "stretch, rms: with them %.0f / %.0f %%, %.1f cm; without them %.0f / %.0f %%, %.1f cm)"
        % ("modelled" if keep else "not modelled: not %.0f %% more accurate nor honest only with them"
           % (100 * range_error_model.MIN_IMPROVEMENT), _noise_multiple(noise),
           100 * with_states[0], 100 * with_states[1], 100 * with_states[2], 100 * row[1], 100 * row[2], 100 * row[3]))
    return dict(noise, **states) if keep else noise


def calibrate_noises(bags, gts, cfg_path, range_calibration, work, log, without_states=None):
    """accel_noise_density, then the odometry noise with it (each {} when the bags cannot
    say), with the range model and variance of `range_calibration`. without_states: the
    variance keys without the range error states, when they are modelled: the noises are
    then chosen a second time with those and no states, logged beside, and returned too.
    Returns (noises, noises without the states or None, whether to keep the states): they
    are dropped when with them no process noise is honest in every stretch of the training
    runs and without them one is (the states then make the covariance a lie where the
    training runs went, measured on the persistent_errors lab: 82 % inside on its test runs).
    """
    def choose(cal, say, honesty):
        out = calibrate_accel_noise(bags, gts, cfg_path, cal, work, say, honesty)
        out.update(calibrate_odometry_noise(bags, gts, cfg_path, dict(cal, **out), work, say))
        return out

    honest_with, honest_without = [], []
    chosen = choose(range_calibration, log, honest_with)
    if not without_states:
        return chosen, None, True
    plain = dict(range_calibration, range_error_sigma=0.0, range_error_time_constant=0.0, **without_states)
    before = choose(plain, lambda line: log("without the range error states: " + line), honest_without)
    keep = not (honest_with == [False] and honest_without == [True])
    def describe(noises, variance):
        parts = ["static_variance %.5f m^2" % variance]
        if "accel_noise_density" in noises:
            parts.append("accel_noise_density %.3g m^2/s^3" % noises["accel_noise_density"])
        if ODOMETRY_NOISE_KEYS[0] in noises:
            parts.append("odometry noise x%.2g of the defaults" % _noise_multiple(noises))
        return ", ".join(parts)
    log("chosen noises with the range error states (sigma %.4f m, tau %.2f s): %s; without them: %s"
        % (range_calibration["range_error_sigma"], range_calibration["range_error_time_constant"],
           describe(chosen, range_calibration["static_variance"]), describe(before, without_states["static_variance"])))
    if not keep:
        log("range error states: not kept: with them no accel_noise_density is honest in every stretch of the training "
            "runs, without them one is (their Gauss-Markov model does not fit these errors well enough)")
    return chosen, before, keep
