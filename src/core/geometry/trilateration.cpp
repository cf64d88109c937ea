#include "uwb_novelty_ekf/geometry/trilateration.h"

#include <Eigen/Cholesky>
#include <Eigen/LU>

#include <algorithm>
#include <cmath>

namespace uwb_novelty_ekf
{
namespace
{
constexpr int kMaxIterations = 30;
constexpr double kStepTolerance = 1e-7;  // m
// Starts of the ambiguity check: every 45 degrees about the anchors (a mirror fix lies
// across the anchors from the true one; eight directions find it for any orientation).
constexpr int kAmbiguityStarts = 8;
constexpr double kPi = 3.14159265358979323846;
}  // namespace

TrilaterationResult trilaterate(const std::vector<Eigen::Vector3d>& anchors, const std::vector<double>& ranges,
                                const std::vector<double>& variances, double tag_height,
                                const Eigen::Vector2d& initial_guess)
{
  TrilaterationResult result;
  const std::size_t n = anchors.size();
  if (n < 3 || ranges.size() != n || variances.size() != n || !initial_guess.allFinite())
    return result;

  // Wild first steps from a poor guess are damped to the longest range: the tag is within
  // that distance of its anchor, so no sensible step is longer (a bound that grows with
  // the site, not a number of metres).
  const double max_step = std::max(*std::max_element(ranges.begin(), ranges.end()), kStepTolerance);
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
    if (step.norm() > max_step)
      step *= max_step / step.norm();
    p += step;
    if (step.norm() < kStepTolerance)
      break;
  }
  double sum_sq = 0.0;
  for (std::size_t i = 0; i < n; ++i)
  {
    const double h = (Eigen::Vector3d(p.x(), p.y(), tag_height) - anchors[i]).norm();
    sum_sq += (ranges[i] - h) * (ranges[i] - h);
    result.chi2 += (ranges[i] - h) * (ranges[i] - h) / variances[i];
  }
  result.position = p;
  result.covariance = JtWJ.inverse();
  result.rms_residual = std::sqrt(sum_sq / static_cast<double>(n));
  result.ok = p.allFinite() && result.covariance.allFinite() && result.iterations <= kMaxIterations;
  return result;
}

CheckedFix trilaterateChecked(const std::vector<Eigen::Vector3d>& anchors, const std::vector<double>& ranges,
                              const std::vector<double>& variances, double tag_height,
                              const Eigen::Vector2d& initial_guess)
{
  CheckedFix out;
  out.best = trilaterate(anchors, ranges, variances, tag_height, initial_guess);
  if (anchors.size() < 3 || ranges.size() != anchors.size())
    return out;
  Eigen::Vector2d centroid = Eigen::Vector2d::Zero();
  for (const Eigen::Vector3d& a : anchors)
    centroid += a.head<2>() / static_cast<double>(anchors.size());
  std::vector<double> horizontal;
  for (std::size_t i = 0; i < anchors.size(); ++i)
  {
    const double dz = tag_height - anchors[i].z();
    horizontal.push_back(std::sqrt(std::max(ranges[i] * ranges[i] - dz * dz, 0.0)));
  }
  std::nth_element(horizontal.begin(), horizontal.begin() + horizontal.size() / 2, horizontal.end());
  const double radius = std::max(horizontal[horizontal.size() / 2], 1e-3);
  std::vector<TrilaterationResult> found;
  if (out.best.ok)
    found.push_back(out.best);
  for (int k = 0; k < kAmbiguityStarts; ++k)
  {
    const double angle = 2.0 * kPi * k / kAmbiguityStarts;
    const TrilaterationResult r = trilaterate(anchors, ranges, variances, tag_height,
                                              centroid + radius * Eigen::Vector2d(std::cos(angle), std::sin(angle)));
    if (r.ok)
      found.push_back(r);
  }
  if (found.empty())
    return out;
  std::size_t best = 0;
  for (std::size_t i = 1; i < found.size(); ++i)
    if (found[i].chi2 < found[best].chi2 - 1e-9)
      best = i;
  out.best = found[best];
  const Eigen::Matrix2d information = out.best.covariance.inverse();
  for (const TrilaterationResult& r : found)
  {
    const Eigen::Vector2d d = r.position - out.best.position;
    const bool distinct = d.dot(information * d) > 9.0;  // beyond 3 standard deviations
    if (distinct && (!out.alternative || r.chi2 < out.alternative->chi2))
      out.alternative = r;
  }
  return out;
}
}  // namespace uwb_novelty_ekf
