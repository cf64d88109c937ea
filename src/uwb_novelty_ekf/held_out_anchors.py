"""Out-of-sample range residuals without ground truth (issue 32): each anchor's ranges
against the path solved from the other anchors' ranges alone (leave one anchor out).

Why: the self-calibration's residuals (self_calibration.py) are in-sample. Its path has a
knot per anchor cycle, so it bends towards whatever the ranges share over a few knots, and a
range error that moves slowly with the robot's place (multipath, antenna patterns: most of
a real site's error) looks like a path. What is left looks like noise several times smaller
than it is (a real compact array: 0.012-0.059 m against 0.15-0.20 m with ground truth), and
a filter given that variance is overconfident. An anchor's ranges cannot move a path they
were not part of: against the path of the other anchors they show their whole error, white
and persistent, plus the error of that path along the anchor's line of sight.

The path's share, and why the estimate is unbiased for the error the filter meets: the
residual of a range is r = e + u . dp, e its own error, dp the other anchors' path error and
u the range's derivative with respect to the path (its two knots). With the path solved by
least squares from ranges of the same error sd sigma, independent of e, Var(u . dp) =
h sigma^2 with the leverage h = u^T (J^T J)^-1 u (J the plain Jacobian of the other
anchors' ranges on the path at the solution), so E[r^2] = (1 + h) sigma^2 and
r / sqrt(1 + h) has the variance of a range's error (measured: E[r^2] / E[(1 + h) sigma^2]
1.01 on a 60 m site, 1.04 on a compact array). The same holds at every lag when the
anchors' errors are independent of each other and share one process (the filter's model:
one range_error_sigma and time constant for all anchors), so the scaled
residuals also carry the errors' autocovariance (range_error_states.calibrate reads them as
it reads ground-truth residuals) and their correlation in time (the inflation). A range
whose path the other anchors determine badly (h > MAX_LEVERAGE: its residual would say more
about the path than about the range, and the linearisation behind h weakens) is left out,
as is one with a knot no other anchor's range touches; how many were used is logged.

What it cannot see, and where it is biased: an error every anchor shares at the same
moment (a tag antenna's delay that depends on its heading, a common NLoS) moves the other
anchors' path as it moves the left-out range, so it is not in the residual (a compact array
seen from outside with a common 0.3 m error read 0.05-0.06 m; the in-sample sigma is as
small, so no warning says so; the held combinations of self_calibration.py are the same
blind spot for constant errors). Anchors of different noise are pulled towards a common
value (the others' path is fitted with equal weights and h assumes one sigma: one anchor
at 0.5 m among anchors at 0.05 m read 0.83x, the quiet ones 1.7-3.3x); the calibration's
range variance is the median over anchors, which such a pull makes wider, not narrower.
The residuals are range minus model (the ground-truth residuals' sign; the
self-calibration's own are model minus range).

(J^T J)^-1 is needed only in the 2 x 2 blocks of each knot and its successor: the path's
information is block tridiagonal over the knots (a range lies between two), and those
blocks of its inverse come from one forward and one backward pass over them (the
Rauch-Tung-Striebel recursion), linear in the number of knots.
"""
import numpy as np
import scipy.sparse as sp

from . import self_calibration

MAX_LEVERAGE = 3.0      # path variance along the range at most 3x the range's own
MIN_RANGES = 20         # an anchor needs this many out-of-sample residuals to be measured
# The path of the other anchors starts from the path of all (near it, the solve is quick), so
# it must be solved to convergence: least_squares' default tolerance (1e-8 of the cost) stops
# it in a flat valley, still bent towards the left-out anchor (a compact array: its residuals'
# sd 0.052 m there against 0.147 m converged, the cost 6.03 against 3.59). The price: some
# 200 trust-region steps per anchor where the others leave a valley (112 s of CPU for the
# campus's 14 anchors, 60 s for all its candidates' fits; a Levenberg-Marquardt with exact
# steps, tried, converged no faster along the valleys' curve). On a compact array every
# solve stops at the cap, its result the same from 100 to 3000 evaluations (the review's
# measurement); the trainer logs which anchors' solves did.
SOLVE_TOLERANCE = self_calibration.VALLEY_TOLERANCE
SOLVE_EVALUATIONS = self_calibration.VALLEY_EVALUATIONS


def _tridiagonal_blocks(A):
    """The 2 x 2 diagonal blocks D and superdiagonal blocks B (B[i] couples knots i and i+1)
    of the block tridiagonal information A (2K x 2K, sparse)."""
    A = A.tocsr()
    K = A.shape[0] // 2
    diag = [np.concatenate([A.diagonal(k), np.zeros(k)]) for k in range(4)]
    D = np.empty((K, 2, 2))
    D[:, 0, 0], D[:, 1, 1] = diag[0][0::2], diag[0][1::2]
    D[:, 0, 1] = D[:, 1, 0] = diag[1][0::2]
    B = np.zeros((K, 2, 2))
    B[:, 0, 0], B[:, 0, 1] = diag[2][0::2], diag[3][0::2]
    B[:, 1, 0], B[:, 1, 1] = diag[1][1::2], diag[2][1::2]
    B[-1] = 0.0
    return D, B


def _selected_inverse(D, B):
    """The diagonal blocks S and the superdiagonal blocks T of the inverse of the block
    tridiagonal matrix with diagonal blocks D and superdiagonal blocks B (K x 2 x 2 each)."""
    K = len(D)
    G = np.empty_like(D)  # inverse of the forward pass's Schur complements
    G[0] = np.linalg.inv(D[0])
    for i in range(1, K):
        G[i] = np.linalg.inv(D[i] - B[i - 1].T @ G[i - 1] @ B[i - 1])
    S, T = np.empty_like(D), np.zeros_like(D)
    S[-1] = G[-1]
    for i in range(K - 2, -1, -1):
        F = G[i] @ B[i]
        T[i] = -F @ S[i + 1]
        S[i] = G[i] - T[i] @ F.T
    return S, T


def _range_derivatives(problem, path, rows, scales):
    """Each range's derivatives with respect to the x and y of its left and right knots (m x
    4): the bearing from its anchor times (1 + its scale), split (1 - frac, frac)."""
    xy = problem.positions(path, rows)
    delta = np.column_stack([xy, np.full(len(rows), problem.tag_height)]) - problem.anchor_positions[problem.anchor[rows]]
    bearing = (1.0 + scales[problem.anchor[rows]])[:, None] * delta[:, :2] / np.maximum(
        np.linalg.norm(delta, axis=1), 1e-9)[:, None]
    f = problem.frac[rows][:, None]
    return np.column_stack([(1.0 - f) * bearing, f * bearing])


def _leverage(problem, path, others, scales, index, mine):
    """h = u^T (J^T J)^-1 u for each range of `mine`, u its derivatives with respect to its
    two knots, J the Jacobian of the ranges `others` on the knots they touch (`index`: a
    knot's column pair among them). J is the plain least-squares one, not least_squares'
    loss-weighted jac: that scales each row by (1 + z)^-3/4 (z the squared residual over the
    soft-L1 scale, about 1 for a typical range here) and nearly doubled h (0.89 against a
    Monte Carlo path variance of 0.44 sigma^2 on a 60 m site: the sigma 4-9 % low)."""
    left = index[problem.left[others]]
    cols = np.concatenate([2 * left, 2 * left + 1, 2 * left + 2, 2 * left + 3])
    J = sp.csr_matrix((_range_derivatives(problem, path, others, scales).T.ravel(),
                       (np.tile(np.arange(len(others)), 4), cols)), shape=(len(others), 2 * int(index.max() + 1)))
    u = _range_derivatives(problem, path, mine, scales)
    l = index[problem.left[mine]]
    A = (J.T @ J).tocsr()
    scale = float(np.median(A.diagonal()[A.diagonal() > 0])) if np.any(A.diagonal() > 0) else 1.0
    D, B = _tridiagonal_blocks(A)
    D = D + np.eye(2) * 1e-9 * scale  # a knot only one range touches: a huge, finite variance
    S, T = _selected_inverse(D, B)
    block = np.empty((len(l), 4, 4))
    block[:, :2, :2], block[:, 2:, 2:] = S[l], S[l + 1]
    block[:, :2, 2:] = T[l]
    block[:, 2:, :2] = np.transpose(T[l], (0, 2, 1))
    return np.einsum("ri,rij,rj->r", u, block, u)


def residuals(problem, offsets, scales, path, f_scale, capped=None):
    """Per range of the problem (self_calibration.Problem): range minus the calibrated model's
    prediction from the path solved without its anchor, and the leverage h of that path
    along it (module docstring); NaN where it is not measured. `capped` (a list) gets the
    anchors whose solve stopped at SOLVE_EVALUATIONS rather than by its tolerance."""
    r = np.full(len(problem.range), np.nan)
    h = np.full(len(problem.range), np.nan)
    for a in range(problem.n):
        mine = np.nonzero(problem.anchor == a)[0]
        others = np.nonzero(problem.anchor != a)[0]
        if not len(mine) or len(others) < 4:
            continue
        outcome = {}
        path_a = self_calibration.solve(problem, None, others, model=(offsets, scales), f_scale=f_scale,
                                        start=path.reshape(-1, 2), tolerance=SOLVE_TOLERANCE,
                                        max_nfev=SOLVE_EVALUATIONS, report=outcome)[0]
        if capped is not None and outcome["status"] == 0:
            capped.append(a)
        used = np.unique(np.concatenate([problem.left[others], problem.left[others] + 1]))
        index = -np.ones(len(problem.knot_stamp), int)
        index[used] = np.arange(len(used))
        left, right = index[problem.left[mine]], index[problem.left[mine] + 1]
        mine = mine[(left >= 0) & (right >= 0)]
        if not len(mine):
            continue
        r[mine] = problem.range[mine] - ((1.0 + scales[a]) * problem.distances(path_a, mine) + offsets[a])
        h[mine] = _leverage(problem, path_a, others, scales, index, mine)
    return r, h


def scaled(r, h):
    """r / sqrt(1 + h) where the path is determined well enough (h <= MAX_LEVERAGE), else NaN."""
    ok = np.isfinite(r) & np.isfinite(h) & (h >= 0.0) & (h <= MAX_LEVERAGE)
    return np.where(ok, r / np.sqrt(1.0 + np.where(ok, h, 0.0)), np.nan)
