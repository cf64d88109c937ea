"""The range error model without ground truth: a batch self-calibration of the nominal
runs. Unknowns: the tag's path (positions at knots, linear in between) and the anchors'
range error model (range_error_model's candidates); data: every nominal range. With
more anchors ranging than the two coordinates of the tag, each instant says something
about the error model, and over a path that crosses the site the scales and offsets are
separated from the position (the path is what the filter would have had to follow for the
model to be right). Solved as one sparse robust least-squares problem (scipy's
least_squares, soft-L1 loss); the filter's own estimates are the starting path.

Why not the filter's innovations: an EKF's estimate follows the mis-modelled ranges, so
its innovations show only part of the model error, and a fixed-point iteration on them
(the previous calibration without ground truth) converged to a self-consistent but wrong
model on a 60 m site (common scale of the wrong sign, offsets of 5 m, 4.5 m RMSE). The batch
problem has no such freedom: the path is free, but it is one path for all anchors.

The knots are KNOTS_PER_CYCLE per anchor cycle (the time in which every anchor has ranged
once: the slowest anchor's median interval), so that each knot interval holds about as
many ranges as there are anchors, at most MAX_KNOTS per bag (a cost bound: the solve is
sparse but not free). The model is chosen by blocked cross-validation over time as with
ground truth: the candidate is fitted with its path on the other folds; on the held-out
fold its parameters are kept and only the path is solved, so that a model is judged by how
well it explains ranges it was not fitted on.

The residual spread of the solved problem underestimates the range noise by the share of
the data the path absorbs: the variance is scaled by m / (m - p) (m ranges, p unknowns).
That corrects the whole but not each anchor (an anchor alone in its direction carries a
knot's coordinate by itself and is left almost no residual), nor the errors' correlation
in time: the trainer takes the noise from out-of-sample residuals instead
(held_out_anchors.py) and logs this in-sample sigma beside it.

What the ranges cannot tell: some combinations of a candidate's parameters move the
ranges the way a different path would, and the batch cannot separate them from the path.
The clearest case is a compact array seen from outside (anchors within 2 m, the robot
3-40 m away): a common offset of every range is the robot a little further out along
the same bearing (measured: per-anchor offsets of -1.5 m solved there, against true
+0.05-0.15 m; 2.4 m RMSE and 1 % of the errors inside the 95 % ellipse after it). Each
candidate's parameters get their information once the path has taken its share (the
Schur complement of the Gauss-Newton information), measured per combination in ranges'
worth: a combination whose standard error on the ranges (rms of the correction it makes)
is larger than the range noise sigma, i.e. that the data know less well than a single
independent range, is held at 0 (no correction) and the rest is fitted. The trainer says
so and writes each held combination, one standard error of it, as
range_model_uncertainty: the filter's estimates do not know it, its reported covariance
does (through the geometry of the moment). With ground truth the distances are known and
nothing is held. On the 60 m site, LIAS and the Labyrinth the largest standard error of any
candidate's combination is 0.23 sigma (nothing is held, nothing changes there); on the
compact array the common offset is held (standard error 0.82 m, 14 sigma), the relative
offsets are fitted.
"""
import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu
from scipy.optimize import least_squares

from . import range_error_model

KNOTS_PER_CYCLE = 1.0
MAX_KNOTS = 4000
# A solve along a flat valley of the cost (a path with a combination of the parameters
# held, the path of the other anchors in held_out_anchors.py): least_squares' default
# tolerance (1e-8 of the cost) stops it early, so it runs to this one or to the cap.
VALLEY_TOLERANCE = 1e-12
VALLEY_EVALUATIONS = 300
# The freest candidate (per_anchor_affine) gives each anchor an offset and a scale: with no
# more ranges than that they are fitted exactly, nothing is left to tell them from the
# anchor's noise, and their information (held_combinations) is 0 (no ranges: a standard
# error of 1e13 m). One range more than its parameters is the least an anchor needs.
MIN_RANGES_PER_ANCHOR = range_error_model.design_columns("per_anchor_affine", 1).shape[1] + 1


class Problem:
    """The nominal ranges of the runs, their knots and the starting path. `anchor_ids` and
    `bag_names` (in the order of the indices in `anchor` and `bag`) name them in the
    errors. Raises ValueError for data it cannot calibrate from: an anchor with fewer than
    MIN_RANGES_PER_ANCHOR ranges, a bag whose ranges all share one stamp (one knot: no
    path), a bag without a starting estimate (the filter never initialised on it)."""

    def __init__(self, bag, stamp, anchor, rng, anchor_positions, tag_height, start_stamps, start_xy,
                 anchor_ids=None, bag_names=None):
        self.anchor_positions = np.asarray(anchor_positions, float)
        self.tag_height = float(tag_height)
        self.n = len(self.anchor_positions)
        self.anchor, self.range, self.bag, self.stamp = anchor, rng, bag, stamp
        anchor_name = lambda a: str(anchor_ids[a]) if anchor_ids is not None else "anchor %d" % a
        bag_name = lambda b: str(bag_names[b]) if bag_names is not None else "bag %d" % b
        counts = np.bincount(np.asarray(anchor, int), minlength=self.n)
        few = [a for a in range(self.n) if counts[a] < MIN_RANGES_PER_ANCHOR]
        if few:
            raise ValueError("self-calibration: %s in the nominal data; an anchor needs at least %d (one more than "
                             "the offset and scale it may be given) to be calibrated: record it ranging longer, or "
                             "leave it out of the configuration"
                             % (", ".join("%s: %d ranges" % (anchor_name(a), counts[a]) for a in few),
                                MIN_RANGES_PER_ANCHOR))
        knots, knot_bag = [], []
        for b in np.unique(bag):
            t = stamp[bag == b]
            intervals = [np.median(np.diff(np.sort(t[anchor[bag == b] == a])))
                         for a in range(self.n) if np.sum(anchor[bag == b] == a) > 2]
            cycle = max(intervals) if intervals else (t.max() - t.min())
            step = max(cycle / KNOTS_PER_CYCLE, (t.max() - t.min()) / MAX_KNOTS, 1e-6)
            k = np.arange(t.min(), t.max() + step, step)
            if t.max() <= t.min() or len(k) < 2:  # each range lies between two knots of its bag
                raise ValueError("self-calibration: %s: its %d nominal ranges all share one stamp (%.6f s): the path "
                                 "is solved over time and needs ranges at two stamps at least"
                                 % (bag_name(b), len(t), t.min()))
            knots.append(k)
            knot_bag.append(np.full(len(k), b))
        self.knot_stamp = np.concatenate(knots)
        self.knot_bag = np.concatenate(knot_bag)
        # Each range between two knots of its bag: index of the left knot and the weight of the right one.
        self.left = np.zeros(len(stamp), int)
        self.frac = np.zeros(len(stamp))
        offset = 0
        for b, k in zip(np.unique(bag), knots):
            sel = bag == b
            i = np.clip(np.searchsorted(k, stamp[sel], side="right") - 1, 0, len(k) - 2)
            self.left[sel] = offset + i
            self.frac[sel] = np.clip((stamp[sel] - k[i]) / (k[i + 1] - k[i]), 0.0, 1.0)
            offset += len(k)
        # The starting path: the filter's estimates at the knots (NaN before it initialised: the
        # nearest estimate of the bag).
        self.start = np.zeros((len(self.knot_stamp), 2))
        for b in np.unique(bag):
            sel = self.knot_bag == b
            ts, xy = np.asarray(start_stamps[b], float), np.asarray(start_xy[b], float).reshape(-1, 2)
            ok = np.isfinite(xy).all(axis=1) & np.isfinite(ts)
            if not ok.any():
                raise ValueError("self-calibration: %s: the starting filter never initialised on it (no estimate), so "
                                 "there is no starting path: too few anchors ranging at once, or too short a bag"
                                 % bag_name(b))
            for c in (0, 1):
                self.start[sel, c] = np.interp(self.knot_stamp[sel], ts[ok], xy[ok, c])

    def positions(self, path, rows):
        p = path.reshape(-1, 2)
        f = self.frac[rows][:, None]
        return (1.0 - f) * p[self.left[rows]] + f * p[self.left[rows] + 1]

    def distances(self, path, rows):
        xy = self.positions(path, rows)
        tag = np.column_stack([xy, np.full(len(xy), self.tag_height)])
        return np.linalg.norm(tag - self.anchor_positions[self.anchor[rows]], axis=1)


def solve(problem, columns, rows, model=None, f_scale=1.0, start=None, tolerance=1e-8, max_nfev=100, report=None):
    """Solves the path (and, without `model`, the parameters of the candidate whose
    parameters -> [offsets, scales] matrix is `columns`, range_error_model.design_columns)
    on `rows`, from the path `start` (default: the problem's), to least_squares' ftol, xtol
    and gtol `tolerance` in at most `max_nfev` evaluations (`report`, a dict, gets
    least_squares' status and nfev: status 0 is the evaluation cap). Returns (path, offsets,
    scales, residuals, unknowns, the Jacobian at the solution: the path's columns, then
    the parameters')."""
    n, K = problem.n, len(problem.knot_stamp)
    used_knots = np.unique(np.concatenate([problem.left[rows], problem.left[rows] + 1]))
    knot_index = -np.ones(K, int)
    knot_index[used_knots] = np.arange(len(used_knots))
    anchor = problem.anchor[rows]
    P = 0 if model is not None else columns.shape[1]

    initial = problem.start if start is None else start

    def unpack(x):
        path = initial.copy()
        path[used_knots] = x[:2 * len(used_knots)].reshape(-1, 2)
        if model is not None:
            return path.ravel(), model[0], model[1]
        offsets, scales = range_error_model.split_parameters(columns @ x[2 * len(used_knots):], n)
        return path.ravel(), offsets, scales

    def residual(x):
        path, offsets, scales = unpack(x)
        d = problem.distances(path, rows)
        return (1.0 + scales[anchor]) * d + offsets[anchor] - problem.range[rows]

    m = len(rows)
    l, r = knot_index[problem.left[rows]], knot_index[problem.left[rows] + 1]
    row_ids = [np.arange(m)] * 4
    col_ids = [2 * l, 2 * l + 1, 2 * r, 2 * r + 1]
    if P:
        for j, dependent in enumerate(range_error_model.anchors_of_columns(columns, n)):
            sel = np.nonzero(np.isin(anchor, dependent))[0]
            row_ids.append(sel)
            col_ids.append(np.full(len(sel), 2 * len(used_knots) + j))
    rows_all, cols_all = np.concatenate(row_ids), np.concatenate(col_ids)
    J = (sp.coo_matrix((np.ones(len(rows_all)), (rows_all, cols_all)), shape=(m, 2 * len(used_knots) + P)).tocsr() > 0).astype(float)
    x0 = np.concatenate([initial[used_knots].ravel(), np.zeros(P)])
    sol = least_squares(residual, x0, jac_sparsity=J, loss="soft_l1", f_scale=f_scale, x_scale="jac",
                        method="trf", max_nfev=max_nfev, ftol=tolerance, xtol=tolerance, gtol=tolerance)
    if report is not None:
        report.update(status=int(sol.status), nfev=int(sol.nfev))
    path, offsets, scales = unpack(sol.x)
    return path, offsets, scales, residual(sol.x), 2 * len(used_knots) + P, sol.jac


def held_combinations(problem, path, columns, residuals, jac, inflation=1.0):
    """The combinations of a candidate's parameters that the ranges alone do not
    determine (module docstring, "What the ranges cannot tell"). Returns (basis, held,
    uncertainty): basis (P x P') spans the combinations kept (columns @ basis is the
    candidate reduced to them), held the standard error (m, rms on the ranges) of each one
    held at 0, uncertainty (one row per held one) its standard error as [offsets, scales]
    (the configuration's range_model_uncertainty)."""
    P = columns.shape[1]
    if P == 0:
        return np.zeros((0, 0)), np.zeros(0), np.zeros((0, 2 * problem.n))
    J = sp.csc_matrix(jac)
    Jp, Jm = J[:, :-P], J[:, -P:].toarray()
    # The information about the parameters once the path has taken its share (Schur complement).
    A = (Jp.T @ Jp).tocsc()
    A = A + sp.identity(A.shape[0], format="csc") * 1e-12 * max(float(A.diagonal().max()), 1e-30)
    B = np.asarray(Jp.T @ Jm)
    information = Jm.T @ Jm - B.T @ splu(A).solve(B)
    # Each combination measured by its correction of the ranges: unit rms over the data.
    rows = np.arange(len(problem.range))
    distance = problem.distances(path.ravel(), rows)
    onehot = np.zeros((len(rows), problem.n))
    onehot[rows, problem.anchor] = 1.0
    X = np.column_stack([onehot, onehot * distance[:, None]]) @ columns
    G = X.T @ X / len(rows)
    L = np.linalg.cholesky(G + np.eye(P) * 1e-12 * max(float(np.trace(G)), 1e-30))
    Linv = np.linalg.inv(L)
    # mu: how many ranges' worth each combination is known to (its variance sigma^2 x
    # inflation / mu); fewer than one independent range's worth: held.
    mu, U = np.linalg.eigh(Linv @ information @ Linv.T)
    held = mu < max(inflation, 1.0)
    standard_error = range_error_model.robust_sigma(residuals) * np.sqrt(max(inflation, 1.0) / np.maximum(mu, 1e-30))
    directions = np.linalg.solve(L.T, U)  # parameter space, unit rms on the ranges
    return (directions[:, ~held], standard_error[held],
            (columns @ (directions[:, held] * standard_error[held])).T)


def _score_candidate(problem, name, fold, f_scale, clip, inflation):
    """A candidate's table entry: fitted on all data (its combinations the ranges cannot
    tell held at 0), then scored on each held-out fold with the parameters of the others."""
    everything = np.arange(len(problem.range))
    columns = range_error_model.design_columns(name, problem.n)
    # The candidate on all data first: its path starts the folds' solves (a path is a
    # nuisance the held-out solve re-optimises; the parameters are the training folds').
    path, o, s, e, p, jac = solve(problem, columns, everything, f_scale=f_scale)
    basis, held, uncertainty = held_combinations(problem, path, columns, e, jac, inflation)
    capped = False
    if len(held):
        # The path just solved holds what the held combinations took (on a compact array seen
        # from outside, the common offset's 1-2 m along the bearing), so with them at 0 every
        # range starts as a gross outlier and the soft-L1 loss flattens the cost: at the
        # default tolerance the solve stopped after 20 evaluations with every offset at 0, or
        # at the default cap 1-2.5 cm short. Hence the valley's settings. (From the problem's
        # starting path instead, tried: a higher cost on the same data, the filters less
        # accurate.)
        columns = columns @ basis
        outcome = {}
        path, o, s, e, p, _ = solve(problem, columns, everything, f_scale=f_scale, start=path.reshape(-1, 2),
                                    tolerance=VALLEY_TOLERANCE, max_nfev=VALLEY_EVALUATIONS, report=outcome)
        capped = outcome["status"] == 0
    if np.any(np.abs(s) > range_error_model.MAX_SCALE):
        return {"held_out_rms": None, "stderr": None, "fit": None, "refused": "a fitted scale of %.3f exceeds +-%.2f"
                % (float(np.max(np.abs(s))), range_error_model.MAX_SCALE)}
    start = path.reshape(-1, 2)
    scores = []
    for f in np.unique(fold):
        train, test = np.nonzero(fold != f)[0], np.nonzero(fold == f)[0]
        if len(train) < 20 or len(test) < 20:
            continue
        _, fo, fs, _, _, _ = solve(problem, columns, train, f_scale=f_scale, start=start)
        _, _, _, fe, _, _ = solve(problem, None, test, model=(fo, fs), f_scale=f_scale, start=start)
        scores.append(float(np.sqrt(np.mean(np.minimum(np.abs(fe), clip) ** 2))))
    return {"held_out_rms": float(np.mean(scores)) if scores else None, "scores": scores,
            "stderr": float(np.std(scores, ddof=1) / np.sqrt(len(scores))) if len(scores) > 1 else 0.0,
            "refused": None if scores else "too few folds", "fit": (o, s, e, p, path),
            "held": [float(v) for v in held], "range_sigma": range_error_model.robust_sigma(e), "uncertainty": uncertainty,
            "capped": capped}


def calibrate(problem, fold, log=print, inflation_of=None):
    """Chooses and fits the range error model (module docstring). Returns a dict: choice,
    offsets, scales, residuals (per range, of the chosen model's solve on all data),
    dof_factor m / (m - p), path (knots x 2), uncertainty (the chosen candidate's held
    combinations, held_combinations), the candidates' held-out RMS, and fits: the same
    dict (choice to uncertainty) for every fitted candidate.
    `inflation_of(stamps, residuals)`: ranges per independent one, for the scales' support."""
    everything = np.arange(len(problem.range))
    # The scale of the robust loss: the spread of the per-anchor-offset fit's residuals.
    first_path, _, _, first, _, _ = solve(problem, range_error_model.design_columns("per_anchor_offset", problem.n),
                                           everything, f_scale=1.0)
    f_scale = max(range_error_model.robust_sigma(first), 1e-6)
    clip = range_error_model.CLIP_SIGMAS * f_scale
    # A scale the anchor's distances cannot separate from its offset is not fitted (as with ground truth).
    # Ranges per independent one (inflation_of(stamps, residuals), the calibration's
    # correlation inflation, on the simplest fit's residuals of each bag and anchor).
    inflation = 1.0
    if inflation_of is not None:
        inflation = float(np.median([inflation_of(problem.stamp[s], first[s]) for s in (
            (problem.bag == b) & (problem.anchor == a) for b in np.unique(problem.bag) for a in range(problem.n))
            if s.sum() > 0]))
    support = range_error_model.scale_support(problem.anchor, problem.distances(first_path, everything), first,
                                              problem.n, inflation)
    candidates = range_error_model.CANDIDATES
    table = {}
    for name in candidates:
        refused = range_error_model.scale_refusal(name, support)
        table[name] = ({"held_out_rms": None, "stderr": None, "fit": None, "refused": refused} if refused else
                       _score_candidate(problem, name, fold, f_scale, clip, inflation))
    choice = range_error_model.one_standard_error_choice(table, candidates)
    log("range error model (no ground truth: self-calibration of the path and the model, held-out RMS over %d "
        "contiguous folds): %s -> %s" % (len(np.unique(fold)), range_error_model.describe(table, candidates), choice))
    capped = [c for c in candidates if table[c].get("capped")]
    if capped:
        log("range error model: the solve of %s with the held combinations at 0 stopped at %d evaluations, not at its "
            "tolerance (a flat valley; its parameters are those of that solve)" % (", ".join(capped), VALLEY_EVALUATIONS))
    m = len(problem.range)

    def fitted(c):
        o, s, e, p, path = table[c]["fit"]
        return {"choice": c, "offsets": o, "scales": s, "residuals": e, "dof_factor": m / max(m - p, 1.0),
                "f_scale": f_scale, "path": path.reshape(-1, 2), "uncertainty": table[c]["uncertainty"]}

    model = fitted(choice)
    model["candidates"] = {c: {k: v for k, v in table[c].items() if k not in ("fit", "scores", "uncertainty", "capped")}
                           for c in candidates}
    # Every fitted candidate, for a second judge of the choice (calibration.py: the wheels').
    model["fits"] = {c: fitted(c) for c in candidates if table[c]["fit"] is not None}
    return model
