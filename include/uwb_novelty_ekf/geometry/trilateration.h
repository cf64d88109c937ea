// Planar least-squares trilateration (weighted Gauss-Newton), used to initialise the EKF.
#pragma once

#include <Eigen/Core>

#include <vector>

namespace uwb_novelty_ekf
{
struct TrilaterationResult
{
  bool ok = false;                                       ///< converged to a finite fix
  Eigen::Vector2d position = Eigen::Vector2d::Zero();    ///< m
  Eigen::Matrix2d covariance = Eigen::Matrix2d::Zero();  ///< (J^T W J)^-1, m^2
  double rms_residual = 0.0;                             ///< m
  int iterations = 0;
};

/// Solves for the planar tag position (z fixed at tag_height) that best explains
/// `ranges` to `anchors`, each weighted by 1 / variances[i]. Needs at least 3 ranges.
/// Starts at `initial_guess` (the anchors' centroid is a good one: it lies inside the
/// area, on the right side of every mirror ambiguity).
TrilaterationResult trilaterate(const std::vector<Eigen::Vector3d>& anchors, const std::vector<double>& ranges,
                                const std::vector<double>& variances, double tag_height,
                                const Eigen::Vector2d& initial_guess);
}  // namespace uwb_novelty_ekf
