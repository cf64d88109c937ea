"""The range error states' calibration (issue 30): range_error_sigma and
range_error_time_constant, each anchor's persistent range error as a first-order
Gauss-Markov state of the filter, and the white part of the range error that is then left
to the range variance (variance_min, static_variance).

The data (calibration.calibrate): with ground truth, the residuals the calibrated range
error model leaves on the nominal ranges of the training runs (range minus the model's
prediction at the true position), one series per anchor and run. Without ground truth,
each anchor's out-of-sample residuals: against the path solved from the other anchors,
scaled for that path's own error (held_out_anchors.py; not the self-calibration's own
residuals, which its path has bent towards: a slowly varying error looks like a path).

The estimator: the empirical autocovariance of the residuals over time lags,
C(lag) = mean of r(t) r(t + lag) over the pairs of ranges of the same anchor and run whose
lag falls in a bin (ranges come at irregular stamps: pairs are binned by their lag, not by
index), in LAG_BINS log-spaced bins from half the ranges' interval to MAX_LAG (at most
MAX_LAG_SHARE of a run), fitted with
    C(lag) = white^2 [lag = 0] + sigma^2 exp(-lag / tau)
- the lagged products are of residuals winsorised at CLIP_SIGMAS robust sigmas (a gross
  outlier of nominal data would otherwise set a bin);
- sigma^2 and tau by least squares over the bins (for each tau of a log grid sigma^2 in
  closed form), every bin weighted alike: pairs of one series are strongly correlated, so
  a bin's count of pairs overstates what it knows, and log-spaced bins give each ratio of
  lags the same say. Only the bins before the first that is not positive: a Gauss-Markov
  process is positively correlated at every lag, and beyond its first zero crossing the
  residuals' correlation is the site's geometry (a bounded site is revisited, the offsets
  have absorbed each anchor's mean), which the model cannot represent and which would pull
  tau towards the crossing.
- white^2, the nugget, from the shortest lag: half the robust (MAD) variance of the
  differences of an anchor's consecutive ranges is white^2 + sigma^2 (1 - exp(-lag / tau))
  at their lag (the variogram), robust to outliers and to a field whose values over a
  short run are far from Gaussian (the lag-0 variance is not: a MAD variance of such
  residuals fell below the lagged means of products and left no white part).
- Pooled over anchors and runs: the filter has one range_error_sigma and one time constant
  for every anchor (the keys are scalars), and one anchor's 60 s run holds only some twenty
  correlation times (a variance known to about a quarter); the per-anchor sigma at the
  pooled tau is logged, to show the spread the pooled value stands for.

Judged on held-out time blocks (range_error_model.folds_of: five contiguous stretches of
every run, in turn): fitted on the other stretches, each model predicts every held-out
range one step ahead, the white model by 0 (the calibrated range model alone) and the
states' model by a scalar Kalman filter of the fitted process over the anchor's earlier
ranges in the stretch (what the filter's error state does, the position given). The
errors are clipped at CLIP_SIGMAS (gross outliers) and their RMS compared per stretch.

The rule (range_error_model's, for the same reason: a freer model must earn its
parameters on data it has not seen): the states are modelled when the held-out one-step
RMS improves by more than one standard error of the per-stretch difference AND by at least
range_error_model.MIN_IMPROVEMENT (5 %) of the white model's, in metres; otherwise
range_error_sigma is 0 (not modelled) and the log says which part failed. Measured on the
persistent_errors set's training runs (doc/results.md): the lab with its field improves by
21 %, the compact array by 11 %, the 60 m site by 1.3 % (real, more than its standard
error, but its 0.5 m white noise dominates: not modelled); the paper's lab without a field
(the shipped models' training runs) by 0.0 % (its walls' multipath persists but is 4 mm).
"""
import math

import numpy as np

from . import range_error_model
from .range_error_model import robust_sigma

MAX_LAG = 30.0         # s, the longest lag fitted
MAX_LAG_SHARE = 0.25   # ... and at most this share of the median run's span
LAG_BINS = 24
MIN_PAIRS = 50         # a bin with fewer pairs is left out of the fit
MIN_SERIES = 20        # ranges of one anchor and run, at least, to enter
TAU_GRID = 300         # log-spaced time constants tried, from the shortest lag fitted ...
TAU_SPAN = 10.0        # ... to this many times the longest
CLIP_SIGMAS = range_error_model.CLIP_SIGMAS
GROUND_TRUTH_SOURCE = "ground-truth residuals of the range error model"
HELD_OUT_SOURCE = ("out-of-sample residuals of the self-calibration (each anchor against the path of the others, "
                   "held_out_anchors.py)")


def series_of(bag, anchor, stamp, residual, select):
    """[(anchor, stamps, residuals)] per anchor and run of the rows in `select`, in time
    order; series with fewer than MIN_SERIES ranges are left out."""
    out = []
    for b in np.unique(bag[select]):
        for a in np.unique(anchor[select]):
            m = select & (bag == b) & (anchor == a)
            if m.sum() >= MIN_SERIES:
                order = np.argsort(stamp[m], kind="stable")
                out.append((int(a), stamp[m][order], residual[m][order]))
    return out


def lag_edges(series):
    """The lag bins' edges (s): LAG_BINS log-spaced from half the median interval between
    an anchor's ranges to MAX_LAG or MAX_LAG_SHARE of the median series' span."""
    interval = float(np.median([np.median(np.diff(t)) for _, t, _ in series]))
    span = float(np.median([t[-1] - t[0] for _, t, _ in series]))
    longest = min(MAX_LAG, MAX_LAG_SHARE * span)
    if not (interval > 0.0 and longest > interval):
        raise ValueError("the ranges' interval (%.3g s) and the runs' span (%.3g s) leave no lags to fit"
                         % (interval, span))
    return np.geomspace(0.5 * interval, longest, LAG_BINS + 1)


def autocovariance(series, edges):
    """Pooled over the series: per lag bin, the mean lag (s), the mean product of the pairs
    of ranges of one series whose lag lies in the bin (m^2) and their number."""
    nb = len(edges) - 1
    products, lags, pairs = np.zeros(nb), np.zeros(nb), np.zeros(nb)
    for _, t, r in series:
        for k in range(1, len(t)):
            lag = t[k:] - t[:-k]
            if lag.min() >= edges[-1]:  # each pair's lag grows with k: no later k has a pair in range
                break
            b = np.searchsorted(edges, lag, side="right") - 1
            ok = (b >= 0) & (b < nb)
            products += np.bincount(b[ok], weights=(r[k:] * r[:-k])[ok], minlength=nb)
            lags += np.bincount(b[ok], weights=lag[ok], minlength=nb)
            pairs += np.bincount(b[ok], minlength=nb)
    used = np.maximum(pairs, 1)
    return lags / used, products / used, pairs


def _fitted_bins(cov, pairs):
    ok = pairs >= MIN_PAIRS
    idx = np.flatnonzero(ok)
    nonpositive = idx[cov[idx] <= 0.0]
    if len(nonpositive):
        ok &= np.arange(len(cov)) < nonpositive[0]
    return ok


def white_variance(series, sigma2, tau):
    """The nugget white^2 (m^2) from consecutive ranges of each series, given the
    persistent part (module docstring)."""
    d = np.concatenate([np.diff(r) for _, _, r in series])
    lag = np.concatenate([np.diff(t) for _, t, _ in series])
    rho = float(np.mean(np.exp(-lag / tau))) if tau > 0.0 else 1.0
    return max(0.5 * robust_sigma(d) ** 2 - sigma2 * (1.0 - rho), 0.0)


def fit(series, edges):
    """sigma, tau, white (module docstring) of the series; sigma 0 when no bin before
    the first non-positive one has MIN_PAIRS pairs."""
    lags, cov, pairs = autocovariance(series, edges)
    ok = _fitted_bins(cov, pairs)
    if not ok.any():
        return {"sigma": 0.0, "time_constant": 0.0, "white_sigma": math.sqrt(white_variance(series, 0.0, 0.0)),
                "fitted_to": 0.0}
    x, y = lags[ok], cov[ok]
    taus = np.geomspace(x.min(), TAU_SPAN * x.max(), TAU_GRID)
    shape = np.exp(-x[None, :] / taus[:, None])
    s2 = np.maximum(shape @ y / np.sum(shape * shape, axis=1), 0.0)
    best = int(np.argmin(np.sum((y[None, :] - s2[:, None] * shape) ** 2, axis=1)))
    return {"sigma": math.sqrt(s2[best]), "time_constant": float(taus[best]), "fitted_to": float(x.max()),
            "white_sigma": math.sqrt(white_variance(series, s2[best], float(taus[best])))}


def sigma_per_anchor(series, edges, tau, n):
    """Each anchor's sigma at the pooled tau (its own bins, sigma^2 in closed form)."""
    out = np.full(n, np.nan)
    for a in range(n):
        lags, cov, pairs = autocovariance([s for s in series if s[0] == a], edges)
        ok = _fitted_bins(cov, pairs)
        if ok.any() and tau > 0.0:
            e = np.exp(-lags[ok] / tau)
            out[a] = math.sqrt(max(float(e @ cov[ok] / (e @ e)), 0.0))
    return out


def one_step_errors(t, r, model):
    """Each range's one-step prediction error under the fitted process: a scalar Kalman
    filter of the error state (prior N(0, sigma^2), Gauss-Markov over the stamps' gaps) with
    white noise white_sigma^2, predicting each range from the earlier ones."""
    s2, tau, w2 = model["sigma"] ** 2, model["time_constant"], max(model["white_sigma"] ** 2, 1e-12)
    x, p = 0.0, s2
    e = np.empty(len(r))
    for i in range(len(r)):
        if i:
            phi = math.exp(-(t[i] - t[i - 1]) / tau) if tau > 0.0 else 1.0
            x, p = phi * x, phi * phi * p + s2 * (1.0 - phi * phi)
        e[i] = r[i] - x
        k = p / (p + w2)
        x, p = x + k * e[i], (1.0 - k) * p
    return e


def held_out(bag, anchor, stamp, residual, fold, edges):
    """Per held-out stretch: (white model's RMS, states' RMS, the model fitted without it)."""
    rows = []
    for f in np.unique(fold):
        model = fit(series_of(bag, anchor, stamp, residual, fold != f), edges)
        test = series_of(bag, anchor, stamp, residual, fold == f)
        if not test:
            continue
        clip = CLIP_SIGMAS * math.sqrt(model["sigma"] ** 2 + model["white_sigma"] ** 2)
        white = np.concatenate([r for _, _, r in test])
        states = np.concatenate([one_step_errors(t, r, model) for _, t, r in test])
        rms = lambda e: float(np.sqrt(np.mean(np.minimum(np.abs(e), clip) ** 2)))
        rows.append((rms(white), rms(states), model))
    return rows


def calibrate(bag, anchor, stamp, residual, fold, n_anchors, log=print, source=GROUND_TRUTH_SOURCE):
    """The states' calibration from residuals of the calibrated range model (bag, anchor
    index, stamp, residual, fold per range; module docstring), `source` naming them in the log. Returns a dict:
    modelled, sigma, time_constant, white_sigma (the white part, m), total_sigma (the
    residuals' robust sigma), why, and the held-out table and the per-anchor sigmas."""
    ok = np.isfinite(residual)
    bag, anchor, stamp, residual, fold = bag[ok], anchor[ok], stamp[ok], residual[ok], fold[ok]
    total = robust_sigma(residual)
    residual = np.clip(residual, -CLIP_SIGMAS * total, CLIP_SIGMAS * total)
    everything = np.ones(len(residual), bool)
    series = series_of(bag, anchor, stamp, residual, everything)
    try:
        if not series:
            raise ValueError("no anchor has %d nominal ranges in one run" % MIN_SERIES)
        edges = lag_edges(series)
    except ValueError as e:  # too little data to fit: said, and not modelled (training goes on)
        why = "not modelled: %s" % e
        log("range error states: " + why)
        return {"modelled": False, "sigma": 0.0, "time_constant": 0.0, "white_sigma": total, "total_sigma": total,
                "why": why, "sigma_per_anchor": [], "held_out_one_step_rms": {}}
    model = fit(series, edges)
    per_anchor = sigma_per_anchor(series, edges, model["time_constant"], n_anchors)
    table = held_out(bag, anchor, stamp, residual, fold, edges)
    white = np.array([t[0] for t in table])
    gain = white - np.array([t[1] for t in table])
    mean_gain = float(np.mean(gain)) if len(gain) else 0.0
    stderr = float(np.std(gain, ddof=1) / np.sqrt(len(gain))) if len(gain) > 1 else float("inf")
    needed = range_error_model.MIN_IMPROVEMENT * float(np.mean(white)) if len(white) else float("inf")
    modelled = model["sigma"] > 0.0 and mean_gain > stderr and mean_gain >= needed
    if modelled:
        why = ("modelled: the held-out one-step error improves by %.4f m (%.1f %%), more than its standard error "
               "%.4f m and than %.0f %% of the white model's" % (mean_gain, 100 * mean_gain / np.mean(white), stderr,
                                                               100 * range_error_model.MIN_IMPROVEMENT))
    elif not len(white):
        why = "not modelled: no held-out stretch to judge it on"
    else:
        failed = [w for w, bad in (("not above its standard error %.4f m" % stderr, mean_gain <= stderr),
                                   ("below %.0f %% of the white model's (%.4f m)"
                                    % (100 * range_error_model.MIN_IMPROVEMENT, needed), mean_gain < needed)) if bad]
        why = "not modelled: the held-out one-step error improves by %.4f m (%.1f %%), %s" % (
            mean_gain, 100 * mean_gain / float(np.mean(white)), " and ".join(failed) or "no persistent part fitted")
    log("range error states (%s, autocovariance over %d lag bins %.2f-"
        "%.1f s pooled over %d series of anchors and runs, fitted up to %.1f s): sigma %.4f m, tau %.2f s, white "
        "%.4f m, all %.4f m (robust sd; per anchor at that tau: sigma %s m); held-out one-step RMS per stretch, "
        "white / states: %s -> %s" % (source, len(edges) - 1, edges[0], edges[-1], len(series), model["fitted_to"],
                                        model["sigma"], model["time_constant"], model["white_sigma"], total,
                                        ", ".join("%.3f" % v for v in per_anchor),
                                        ", ".join("%.4f / %.4f" % (w, s) for w, s, _ in table), why))
    return {"modelled": bool(modelled), "sigma": model["sigma"], "time_constant": model["time_constant"],
            "white_sigma": model["white_sigma"], "total_sigma": total, "why": why,
            "sigma_per_anchor": [float(v) for v in per_anchor],
            "held_out_one_step_rms": {"white": [float(v) for v in white],
                                      "states": [float(t[1]) for t in table], "gain": mean_gain,
                                      "stderr": stderr, "needed": needed}}
