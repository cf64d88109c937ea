// Planar least-squares trilateration (weighted Gauss-Newton), used to initialise the EKF.
#pragma once

#include <Eigen/Core>

#include <optional>
#include <vector>

namespace uwb_novelty_ekf
{
struct TrilaterationResult
{
  bool ok = false;                                       ///< converged to a finite fix
  Eigen::Vector2d position = Eigen::Vector2d::Zero();    ///< m
  Eigen::Matrix2d covariance = Eigen::Matrix2d::Zero();  ///< (J^T W J)^-1, m^2
  double rms_residual = 0.0;                             ///< m
  double chi2 = 0.0;                                     ///< sum of the weighted squared residuals
  int iterations = 0;
};

/// A fix checked against the problem's other local minima.
struct CheckedFix
{
  TrilaterationResult best;  ///< the fix with the smallest chi2 (ok false: none)
  /// The distinct other local minimum with the smallest chi2 (nullopt: none found): when
  /// its chi2 is close to the best's, the ranges cannot tell the two apart.
  std::optional<TrilaterationResult> alternative;
};

/// Solves for the planar tag position (z fixed at tag_height) that best explains
/// `ranges` to `anchors`, each weighted by 1 / variances[i]. Needs at least 3 ranges.
/// Starts at `initial_guess` (the anchors' centroid is a good one for a robot inside their
/// hull; outside it, or with anchors nearly collinear in plan, a single start may land on
/// the mirror fix: trilaterateChecked).
TrilaterationResult trilaterate(const std::vector<Eigen::Vector3d>& anchors, const std::vector<double>& ranges,
                                const std::vector<double>& variances, double tag_height,
                                const Eigen::Vector2d& initial_guess);

/// trilaterate() from `initial_guess` and from kAmbiguityStarts points on a circle about
/// the anchors' centroid at the ranges' median horizontal distance: a robot outside the
/// anchors' hull, or anchors nearly collinear in plan (two poles, a compact array), has a
/// mirror fix that a single start can land on. The best fix is the guess's own unless
/// another start found a smaller chi2; `alternative` is the best fix distinct from it (more
/// than 3 of the best's standard deviations away).
CheckedFix trilaterateChecked(const std::vector<Eigen::Vector3d>& anchors, const std::vector<double>& ranges,
                              const std::vector<double>& variances, double tag_height,
                              const Eigen::Vector2d& initial_guess);
}  // namespace uwb_novelty_ekf
