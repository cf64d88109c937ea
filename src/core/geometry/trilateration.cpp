#include "uwb_novelty_ekf/geometry/trilateration.h"

#include <Eigen/Cholesky>
#include <Eigen/LU>

#include <cmath>

namespace uwb_novelty_ekf
{
namespace
{
constexpr int kMaxIterations = 30;
constexpr double kStepTolerance = 1e-7;  // m
constexpr double kMaxStep = 5.0;         // m: damp wild first steps from a poor guess
}  // namespace

TrilaterationResult trilaterate(const std::vector<Eigen::Vector3d>& anchors, const std::vector<double>& ranges,
                                const std::vector<double>& variances, double tag_height,
                                const Eigen::Vector2d& initial_guess)
{
  TrilaterationResult result;
  const std::size_t n = anchors.size();
  if (n < 3 || ranges.size() != n || variances.size() != n || !initial_guess.allFinite())
    return result;

  Eigen::Vector2d p = initial_guess;
  Eigen::Matrix2d JtWJ = Eigen::Matrix2d::Zero();
  for (result.iterations = 1; result.iterations <= kMaxIterations; ++result.iterations)
  {
    JtWJ.setZero();
    Eigen::Vector2d JtWr = Eigen::Vector2d::Zero();
    for (std::size_t i = 0; i < n; ++i)
    {
      const Eigen::Vector3d d(p.x() - anchors[i].x(), p.y() - anchors[i].y(), tag_height - anchors[i].z());
      const double h = std::max(d.norm(), 1e-9);
      const Eigen::Vector2d J = d.head<2>() / h;
      const double w = 1.0 / variances[i];
      JtWJ += w * J * J.transpose();
      JtWr += w * J * (ranges[i] - h);
    }
    const Eigen::LDLT<Eigen::Matrix2d> ldlt(JtWJ);
    if (ldlt.info() != Eigen::Success || !(ldlt.vectorD().minCoeff() > 0.0))
      return result;
    Eigen::Vector2d step = ldlt.solve(JtWr);
    if (!step.allFinite())
      return result;
    if (step.norm() > kMaxStep)
      step *= kMaxStep / step.norm();
    p += step;
    if (step.norm() < kStepTolerance)
      break;
  }
  double sum_sq = 0.0;
  for (std::size_t i = 0; i < n; ++i)
  {
    const double h = (Eigen::Vector3d(p.x(), p.y(), tag_height) - anchors[i]).norm();
    sum_sq += (ranges[i] - h) * (ranges[i] - h);
  }
  result.position = p;
  result.covariance = JtWJ.inverse();
  result.rms_residual = std::sqrt(sum_sq / static_cast<double>(n));
  result.ok = p.allFinite() && result.covariance.allFinite() && result.iterations <= kMaxIterations;
  return result;
}
}  // namespace uwb_novelty_ekf
