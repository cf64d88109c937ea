"""The self-calibration's out-of-sample residuals (held_out_anchors.py, issue 32): each
anchor against the path of the other anchors, scaled for that path's own error. On
synthetic ranges with a known error: the scaled residuals' spread is the ranges' error on a
60 m site and on a compact array seen from outside, the raw ones are wider by the path's
share, an anchor's own ranges do not move its residuals' path, and the block tridiagonal
inverse is the dense one."""
import numpy as np
import pytest
import scipy.sparse as sp

from uwb_novelty_ekf import held_out_anchors, range_error_model, self_calibration

TAG_HEIGHT = 1.2
SITE = np.array([[-4.0, -4.0, 2.5], [64.0, -4.0, 3.2], [64.0, 64.0, 2.0], [-4.0, 64.0, 2.8], [30.0, 70.0, 2.2]])
COMPACT = np.array([[0.0, 0.0, 2.0], [5.2, 0.0, 2.2], [5.2, 1.7, 2.1], [0.0, 1.7, 2.3]])


def wander(t):
    return np.column_stack([60 * (0.5 + 0.45 * np.sin(0.031 * t)), 60 * (0.5 + 0.45 * np.sin(0.047 * t + 1))])


def outside(t):  # 15-25 m from the compact array, all round it
    radius = 25.0 * (0.6 + 0.4 * np.sin(0.13 * t))
    return np.column_stack([2.6 + radius * np.cos(0.05 * t), 0.85 + radius * np.sin(0.05 * t)])


def problem(anchors, path_of, sigma, t=np.arange(0.0, 120.0, 0.2), shift=None, seed=1):
    """Every anchor ranging once per epoch (10 ms apart) with white noise `sigma`, plus
    `shift` (m, per anchor) on its ranges; the starting path 0.3 m off the truth."""
    n = len(anchors)
    stamp = np.repeat(t, n) + np.tile(np.arange(n) * 0.01, len(t))
    anchor = np.tile(np.arange(n), len(t))
    tag = np.column_stack([path_of(stamp), np.full(len(stamp), TAG_HEIGHT)])
    error = np.random.default_rng(seed).normal(0.0, sigma, len(stamp))
    if shift is not None:
        error = error + np.asarray(shift)[anchor]
    ranges = np.linalg.norm(tag - anchors[anchor], axis=1) + error
    p = self_calibration.Problem(np.zeros(len(stamp), int), stamp, anchor, ranges, anchors, TAG_HEIGHT,
                                 {0: t}, {0: path_of(t) + 0.3})
    return p, error


def solved(p, f_scale=1.0):
    zero = np.zeros(p.n)
    path, _, _, residual, _, _ = self_calibration.solve(p, None, np.arange(len(p.range)), model=(zero, zero),
                                                        f_scale=f_scale)
    return path, residual


def robust_scale(p):
    """The soft-L1 scale the calibration gives its solves: the robust sd of a first fit's
    residuals (a typical range then has its loss well away from quadratic)."""
    return range_error_model.robust_sigma(solved(p)[1])


@pytest.mark.parametrize("anchors, path_of", [(SITE, wander), (COMPACT, outside)], ids=["60 m site", "compact array"])
def test_the_scaled_residuals_have_the_spread_of_the_ranges_error(anchors, path_of):
    p, error = problem(anchors, path_of, 0.3)
    f_scale = robust_scale(p)
    path, _ = solved(p, f_scale)
    zero = np.zeros(p.n)
    r, h = held_out_anchors.residuals(p, zero, zero, path, f_scale)
    scaled = held_out_anchors.scaled(r, h)
    assert np.mean(np.isfinite(scaled)) > 0.9
    true = range_error_model.robust_sigma(error)
    # within 6 % (seeds 1-3: 0.96-1.02 of the truth; with least_squares' loss-weighted
    # Jacobian for h, 0.87-0.90 on the 60 m site)
    assert range_error_model.robust_sigma(scaled) == pytest.approx(true, rel=0.06)
    # unscaled, the other anchors' path error is in them: wider by a fifth at least here
    assert range_error_model.robust_sigma(r) > 1.2 * true
    assert np.nanmedian(h) > 0.3


def test_an_anchors_own_ranges_do_not_move_the_path_it_is_judged_against():
    """A 1 m error added to every range of one anchor: its out-of-sample residuals move by
    the whole metre (the path it is judged against is the other anchors'), its in-sample
    ones by less (the path bends towards it)."""
    zero = np.zeros(len(SITE))
    before, _ = problem(SITE, wander, 0.05)
    after, _ = problem(SITE, wander, 0.05, shift=[0.0, 0.0, 1.0, 0.0, 0.0])
    moved = []
    for p in (before, after):
        path, inside = solved(p)
        r, _ = held_out_anchors.residuals(p, zero, zero, path, 1.0)
        moved.append((r, inside))
    (r0, in0), (r1, in1) = moved
    mine = before.anchor == 2
    assert np.nanmedian(r1[mine] - r0[mine]) == pytest.approx(1.0, abs=0.02)
    assert abs(np.median(in1[mine] - in0[mine])) < 0.8  # solve's residual: model minus range


def test_knots_only_the_left_out_anchor_touches_are_not_measured():
    """A 10 s stretch in which only anchor 0 ranges: the other anchors' path has no knots
    there, so its ranges there get no residual (NaN), and the rest are measured as before."""
    p_all, error = problem(SITE, wander, 0.3)
    alone = (p_all.stamp > 50.0) & (p_all.stamp < 60.0)
    keep = ~alone | (p_all.anchor == 0)
    t = np.unique(p_all.stamp[p_all.anchor == 0])
    p = self_calibration.Problem(np.zeros(keep.sum(), int), p_all.stamp[keep], p_all.anchor[keep],
                                 p_all.range[keep], SITE, TAG_HEIGHT, {0: t}, {0: wander(t) + 0.3})
    f_scale = robust_scale(p)
    path, _ = solved(p, f_scale)
    zero = np.zeros(p.n)
    scaled = held_out_anchors.scaled(*held_out_anchors.residuals(p, zero, zero, path, f_scale))
    gap = (p.stamp > 50.5) & (p.stamp < 59.5)
    assert gap.sum() > 40 and np.all(np.isnan(scaled[gap]))
    assert np.mean(np.isfinite(scaled[~gap])) > 0.9
    assert range_error_model.robust_sigma(scaled) == pytest.approx(range_error_model.robust_sigma(error[keep]), rel=0.1)


def test_the_block_tridiagonal_inverse_is_the_dense_one():
    rng = np.random.default_rng(3)
    K = 9
    A = np.zeros((2 * K, 2 * K))
    for i in range(K):
        M = rng.normal(size=(3, 2))
        A[2 * i:2 * i + 2, 2 * i:2 * i + 2] += M.T @ M + 0.1 * np.eye(2)
        if i < K - 1 and i != 4:  # knots 4 and 5 not coupled (a gap, or two bags)
            J = rng.normal(size=(2, 4))
            A[2 * i:2 * i + 4, 2 * i:2 * i + 4] += J.T @ J
    S, T = held_out_anchors._selected_inverse(*held_out_anchors._tridiagonal_blocks(sp.csr_matrix(A)))
    C = np.linalg.inv(A)
    for i in range(K):
        np.testing.assert_allclose(S[i], C[2 * i:2 * i + 2, 2 * i:2 * i + 2], atol=1e-12)
        if i < K - 1:
            np.testing.assert_allclose(T[i], C[2 * i:2 * i + 2, 2 * i + 2:2 * i + 4], atol=1e-12)


def test_the_scaled_residuals_carry_the_errors_time_constant():
    """Errors that persist (a Gauss-Markov process per anchor, 6 cm, 2 s, beside 2 cm of white
    noise) on eight anchors round a 12 m site: the range error states fitted on the
    out-of-sample residuals find the process as they do on the true errors."""
    from uwb_novelty_ekf import range_error_model, range_error_states

    rng = np.random.default_rng(4)
    n, dt, tau, sd, white = 8, 0.1, 2.0, 0.06, 0.02
    angle = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    anchors = np.column_stack([5 + 6 * np.cos(angle), 5 + 6 * np.sin(angle), np.full(n, 2.0)])
    t = np.arange(0.0, 200.0, dt)
    path_of = lambda s: np.column_stack([5 + 3 * np.sin(0.05 * s) + np.sin(0.31 * s),
                                         5 + 3 * np.sin(0.037 * s + 1) + np.cos(0.23 * s)])
    a = np.exp(-dt / tau)
    process = np.zeros((len(t), n))
    process[0] = rng.normal(0.0, sd, n)
    for k in range(1, len(t)):
        process[k] = a * process[k - 1] + rng.normal(0.0, sd * np.sqrt(1 - a * a), n)
    stamp = np.repeat(t, n) + np.tile(np.arange(n) * dt / n, len(t))
    anchor = np.tile(np.arange(n), len(t))
    error = process.ravel() + rng.normal(0.0, white, len(stamp))
    tag = np.column_stack([path_of(stamp), np.full(len(stamp), TAG_HEIGHT)])
    p = self_calibration.Problem(np.zeros(len(stamp), int), stamp, anchor,
                                 np.linalg.norm(tag - anchors[anchor], axis=1) + error, anchors, TAG_HEIGHT,
                                 {0: t}, {0: path_of(t) + 0.05})
    path, _ = solved(p)
    zero = np.zeros(n)
    scaled = held_out_anchors.scaled(*held_out_anchors.residuals(p, zero, zero, path, 0.1))
    fold = range_error_model.folds_of(p.bag, stamp)
    fits = [range_error_states.calibrate(p.bag, anchor, stamp, r, fold, n, log=lambda *_: None)
            for r in (error, scaled)]
    truth, held_out = fits
    assert truth["modelled"] and held_out["modelled"]
    assert held_out["time_constant"] == pytest.approx(truth["time_constant"], rel=0.15)
    assert held_out["sigma"] == pytest.approx(truth["sigma"], rel=0.1)
    assert held_out["white_sigma"] == pytest.approx(truth["white_sigma"], rel=0.15)


def test_a_solve_stopped_by_its_evaluation_cap_is_named(monkeypatch):
    p, _ = problem(SITE, wander, 0.3, t=np.arange(0.0, 60.0, 0.2))
    f_scale = robust_scale(p)
    path, _ = solved(p, f_scale)
    zero = np.zeros(p.n)
    capped = []
    held_out_anchors.residuals(p, zero, zero, path, f_scale, capped=capped)
    assert capped == []  # five anchors round the site: every path converges by its tolerance
    monkeypatch.setattr(held_out_anchors, "SOLVE_EVALUATIONS", 1)
    held_out_anchors.residuals(p, zero, zero, path, f_scale, capped=capped)
    assert capped == list(range(p.n))
