"""The range error model the trainer calibrates: per anchor,
range = (1 + scale) x distance + offset (+ noise), the configuration's anchor_scale and
anchor_bias. Four candidate models (listed in CANDIDATES' order; by their number of
parameters in parameter_order), chosen by blocked
cross-validation over time (fit on some stretches of the nominal runs, score on the
others), because the place the nominal run happened to cover is not the place the robot
goes later: a model is judged by how well it predicts ranges it was not fitted on.

- common_offset:      one offset for every anchor
- per_anchor_offset:  one offset per anchor (the calibration before the scale existed)
- common_affine:      one scale and one offset for every anchor
- per_anchor_affine:  a scale and an offset per anchor

Without ground truth the same candidates are fitted by self_calibration.py, which solves
the path together with the model.

The choice is the simplest candidate (the fewest parameters: a per-anchor term costs one
per anchor, so one common affine model comes before per-anchor offsets, which do not nest
in it) whose held-out error is within one standard error (of the per-fold difference) of
the best one (Breiman's one-standard-error rule: a more flexible model must earn its
parameters on data it has not seen), or within MIN_IMPROVEMENT of it:
the folds are stretches of the same runs, and a scale that explains a few percent of the
error there (LIAS: 2 %) did not hold on another run of the same site (tried: worse there);
a scale grows with the distance, so the further the robot goes from where it was fitted,
the more a spurious one costs. The scale errors this model is for cut the held-out error
by a fifth and more (the 60 m site: 53 % with ground truth, 19 % without). Fits are least absolute
deviations (the offsets alone: medians), so that the few gross outliers of nominal data
do not set them. A scale is refused when the data cannot support it: |scale| above
MAX_SCALE (the core's kMaxAnchorScale), or a standard error above MAX_SCALE_STDERR (the
anchor's distances do not vary enough to tell a scale from an offset).
"""
import numpy as np

CANDIDATES = ("common_offset", "per_anchor_offset", "common_affine", "per_anchor_affine")
MAX_SCALE = 0.15         # = kMaxAnchorScale (parameters.h): beyond any real ranging system's scale error
MAX_SCALE_STDERR = 0.01  # a scale known to worse than 1 % is not told apart from an offset by the data
MIN_IMPROVEMENT = 0.05   # a freer model must cut the simpler one's held-out error by 5 % (module docstring)
FOLDS = 5                # contiguous stretches of each bag, held out in turn
CLIP_SIGMAS = 5.0        # held-out errors beyond this many robust sigmas count as this (gross outliers)
MAD_TO_SIGMA = 1.4826
LAD_ITERATIONS = 50


def robust_sigma(x):
    """The robust (MAD) standard deviation of the finite values of x; NaN without any: the
    one the calibration modules share."""
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(MAD_TO_SIGMA * np.median(np.abs(x - np.median(x)))) if len(x) else float("nan")


def design_columns(name, n):
    """The candidate's parameters -> [offsets (n), scales (n)]: a 2n x P matrix, the one
    description of a candidate that both fitters use (fit below, and self_calibration,
    which carries the parameters among the path's unknowns)."""
    eye, zero = np.eye(n), np.zeros((n, n))
    if name == "common_offset":
        return np.vstack([np.ones((n, 1)), np.zeros((n, 1))])
    if name == "per_anchor_offset":
        return np.vstack([eye, zero])
    if name == "common_affine":
        return np.vstack([np.column_stack([np.ones(n), np.zeros(n)]), np.column_stack([np.zeros(n), np.ones(n)])])
    return np.eye(2 * n)


# Each candidate's terms as (offsets, scales), each 0 none, 1 one common to every anchor,
# 2 one per anchor; CANDIDATES holds every combination two of them share (shared_terms).
TERMS = {"common_offset": (1, 0), "per_anchor_offset": (2, 0), "common_affine": (1, 1), "per_anchor_affine": (2, 2)}


def shared_terms(a, b):
    """The candidate with the terms candidates a and b both have (per-anchor offsets and one
    common scale share one common offset and no scale): not the simpler in CANDIDATES'
    order, since per_anchor_offset and common_affine do not nest."""
    both = tuple(min(x, y) for x, y in zip(TERMS[a], TERMS[b]))
    return next(c for c, t in TERMS.items() if t == both)


def split_parameters(full, n):
    """(offsets, scales) from design_columns(name, n) @ parameters."""
    return np.array(full[:n]), np.array(full[n:])


def anchors_of_columns(C, n):
    """Per column of a parameters -> [offsets, scales] matrix (design_columns, or a
    candidate reduced to some combinations of them): the anchors whose ranges depend on it."""
    return [np.nonzero((C[:n, j] != 0) | (C[n:, j] != 0))[0] for j in range(C.shape[1])]


def parameter_order(c):
    """A sort key by the candidate's number of parameters: a per-anchor term costs one per
    anchor, a common term one, so with three anchors and more common_offset, common_affine,
    per_anchor_offset, per_anchor_affine (CANDIDATES' order is not it: the two in the
    middle do not nest)."""
    return sum(t == 2 for t in TERMS[c]), sum(t == 1 for t in TERMS[c])


def one_standard_error_choice(table, candidates):
    """The simplest candidate (fewest parameters, parameter_order) whose held-out RMS exceeds
    the best's by at most one standard error of their difference over the folds (paired: the
    folds are the same for every candidate, and a fold that is hard for one is hard for all),
    or by at most MIN_IMPROVEMENT of its own;
    table[c]["held_out_rms"] None for a refused one, table[c]["scores"] per fold."""
    scored = sorted((c for c in candidates if table[c]["held_out_rms"] is not None), key=parameter_order)
    if not scored:
        raise ValueError("range error model: no candidate could be fitted")
    best = min(scored, key=lambda c: table[c]["held_out_rms"])
    for c in scored:
        d = np.array(table[c]["scores"]) - np.array(table[best]["scores"])
        se = float(np.std(d, ddof=1) / np.sqrt(len(d))) if len(d) > 1 else 0.0
        if float(np.mean(d)) <= max(se, MIN_IMPROVEMENT * table[c]["held_out_rms"]):
            return c
    return best


def fit(name, anchor, distance, residual, n):
    """Least-absolute-deviation fit of a candidate: (offsets[n], scales[n]). `anchor`:
    index per range, `distance`: m, `residual`: range minus distance (m). Anchors without
    data get offset and scale 0."""
    if name == "common_offset":
        return np.full(n, float(np.median(residual))), np.zeros(n)
    if name == "per_anchor_offset":
        return np.array([float(np.median(residual[anchor == a])) if np.any(anchor == a) else 0.0
                         for a in range(n)]), np.zeros(n)
    C = design_columns(name, n)
    onehot = np.zeros((len(anchor), n))
    onehot[np.arange(len(anchor)), anchor] = 1.0
    X = np.column_stack([onehot, onehot * distance[:, None]]) @ C
    keep = np.any(X != 0.0, axis=0)  # parameters of anchors without data stay 0
    X = X[:, keep]
    # Iteratively reweighted least squares for the L1 fit, the weights floored at a small
    # share of the residuals' own spread (the L1 weight 1/|r| diverges at a data point).
    floor = max(1e-3 * robust_sigma(residual), 1e-9)
    w = np.ones(len(residual))
    p = np.zeros(X.shape[1])
    for _ in range(LAD_ITERATIONS):
        sw = np.sqrt(w)
        p, *_ = np.linalg.lstsq(X * sw[:, None], residual * sw, rcond=None)
        w = 1.0 / np.maximum(np.abs(residual - X @ p), floor)
    full = np.zeros(len(keep))
    full[keep] = p
    return split_parameters(C @ full, n)


def predict(offsets, scales, anchor, distance):
    """The model's residual (range minus distance) of each range."""
    return offsets[anchor] + scales[anchor] * distance


def scale_support(anchor, distance, residual, n, inflation=1.0):
    """Per anchor: the standard error of a scale fitted on its ranges (the residual's
    robust sigma over the spread of its distances, with `inflation` samples per
    independent one), inf without data."""
    out = np.full(n, np.inf)
    for a in range(n):
        sel = anchor == a
        if sel.sum() < 10:
            continue
        spread = float(np.std(distance[sel]))
        if spread > 0.0:
            out[a] = robust_sigma(residual[sel]) / (spread * np.sqrt(sel.sum() / max(inflation, 1.0)))
    return out


def scale_refusal(name, support):
    """Why the data cannot support the candidate's scales (support: scale_support()), or
    None: a per-anchor scale needs every anchor's distances to span enough, a common one
    at least one anchor's."""
    if name == "per_anchor_affine" and np.any(support > MAX_SCALE_STDERR):
        worst = int(np.argmax(support))
        return ("anchor %d's distances span too little (scale standard error %.3f > %.2f)"
                % (worst, support[worst], MAX_SCALE_STDERR))
    if name == "common_affine" and np.all(support > MAX_SCALE_STDERR):
        return "no anchor's distances span enough for a scale"
    return None


def describe(table, candidates):
    """Every candidate's held-out RMS and standard error, or why it was refused: the log line."""
    def held(c):
        se = table[c].get("held") or []
        return (" (%d combination%s the ranges cannot tell, standard error %s m > the range sigma %.3f m: held at 0)"
                % (len(se), "" if len(se) == 1 else "s", "/".join("%.2f" % v for v in se), table[c]["range_sigma"])
                if se else "")
    return ", ".join("%s %s%s" % (c, "%.4f +- %.4f m" % (table[c]["held_out_rms"], table[c]["stderr"])
                                  if table[c]["held_out_rms"] is not None else "refused (%s)" % table[c]["refused"],
                                  held(c)) for c in candidates)


def folds_of(bag, stamps, folds=FOLDS):
    """Each range's fold: the contiguous stretch (1/folds of its bag's duration) it lies in."""
    fold = np.zeros(len(stamps), int)
    for b in np.unique(bag):
        sel = bag == b
        t0, t1 = stamps[sel].min(), stamps[sel].max()
        fold[sel] = np.minimum((folds * (stamps[sel] - t0) / max(t1 - t0, 1e-9)).astype(int), folds - 1)
    return fold


def select(anchor, distance, residual, fold, n, inflation=1.0, log=print):
    """Fits every candidate, scores it on held-out folds and chooses (module docstring).
    Returns a dict: choice, offsets, scales (of the choice fitted on all data), and the
    table of every candidate's held-out RMS (m), its standard error and why one was refused."""
    ok = np.isfinite(distance) & np.isfinite(residual)
    anchor, distance, residual, fold = anchor[ok], distance[ok], residual[ok], fold[ok]
    clip = CLIP_SIGMAS * robust_sigma(residual - fit("per_anchor_offset", anchor, distance, residual, n)[0][anchor])
    support = scale_support(anchor, distance, residual, n, inflation)
    table = {}
    for name in CANDIDATES:
        refused = scale_refusal(name, support)
        scores = []
        if refused is None:
            for f in np.unique(fold):
                train, test = fold != f, fold == f
                if train.sum() < 10 or test.sum() < 10:
                    continue
                o, s = fit(name, anchor[train], distance[train], residual[train], n)
                e = np.minimum(np.abs(residual[test] - predict(o, s, anchor[test], distance[test])), clip)
                scores.append(float(np.sqrt(np.mean(e ** 2))))
            offsets, scales = fit(name, anchor, distance, residual, n)
            if np.any(np.abs(scales) > MAX_SCALE):
                refused = "a fitted scale of %.3f exceeds +-%.2f" % (float(np.max(np.abs(scales))), MAX_SCALE)
        if refused is not None or not scores:
            table[name] = {"held_out_rms": None, "stderr": None, "refused": refused or "too few folds"}
            continue
        table[name] = {"held_out_rms": float(np.mean(scores)), "scores": scores,
                       "stderr": float(np.std(scores, ddof=1) / np.sqrt(len(scores))) if len(scores) > 1 else 0.0,
                       "refused": None, "offsets": offsets, "scales": scales}
    choice = one_standard_error_choice(table, CANDIDATES)
    log("range error model (held-out RMS over %d contiguous folds, errors clipped at %.2f m): %s -> %s"
        % (len(np.unique(fold)), clip, describe(table, CANDIDATES), choice))
    return {"choice": choice, "offsets": table[choice]["offsets"], "scales": table[choice]["scales"],
            "candidates": {c: {k: v for k, v in table[c].items() if k not in ("offsets", "scales", "scores")}
                           for c in CANDIDATES}}
