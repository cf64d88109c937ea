#include "uwb_novelty_ekf/pipeline/range_curvature.h"

#include "uwb_novelty_ekf/pipeline/health.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace uwb_novelty_ekf
{
void RangeCurvature::configure(const AnchorSet& anchors, double tag_height, double window)
{
  const std::size_t num_anchors = anchors.size();
  shortest_range_ = anchors.shortestRange(tag_height);
  if (last_used_.size() != num_anchors)
  {
    last_used_.assign(num_anchors, -std::numeric_limits<double>::infinity());
    weight_.assign(num_anchors, 0.0);
    newest_ = -std::numeric_limits<double>::infinity();
  }
  window_ = window;
}

void RangeCurvature::record(double stamp, const std::vector<RangeOutcome>& ranges,
                            const std::vector<std::size_t>& anchor_of_range)
{
  for (std::size_t i = 0; i < ranges.size() && i < anchor_of_range.size(); ++i)
  {
    const std::size_t a = anchor_of_range[i];
    if (!ranges[i].used || a >= last_used_.size() || !(ranges[i].variance > 0.0))
      continue;
    last_used_[a] = stamp;
    weight_[a] = 1.0 / ranges[i].variance;
    newest_ = stamp;
  }
}

Eigen::Matrix2d RangeCurvature::addition(const Eigen::Matrix2d& P, const Eigen::Vector2d& tag, double tag_height,
                                         const AnchorSet& anchors, double inflation) const
{
  if (!(inflation > 0.0) || !P.allFinite())
    return Eigen::Matrix2d::Zero();
  // The axes of the 2 x 2 covariance in closed form (one square root).
  const double half_trace = 0.5 * (P(0, 0) + P(1, 1)), half_difference = 0.5 * (P(0, 0) - P(1, 1));
  const double radius = std::sqrt(half_difference * half_difference + P(0, 1) * P(0, 1));  // variances: no overflow
  const double lambda_max = half_trace + radius, lambda_min = std::max(half_trace - radius, 0.0);
  // The common case in a room, without the anchors: the addition is at most
  // inflation x (lambda_max / shortest range)^2 (kappa <= 1 / range); below 1 % of the
  // smallest variance the ellipse changes by under 0.5 % across, nothing a consistency
  // test can see, and it is left out.
  constexpr double kNegligible = 0.01;
  const double bound = lambda_max / std::max(shortest_range_, kMinLinearisationDistance);
  if (inflation * bound * bound <= kNegligible * lambda_min)
    return Eigen::Matrix2d::Zero();
  // The long axis: (lambda_max - P11, P01) or, for a diagonal P, the larger variance's.
  Eigen::Vector2d along = radius > 0.0 ? Eigen::Vector2d(half_difference + radius, P(0, 1))
                                       : Eigen::Vector2d(1.0, 0.0);
  if (radius > 0.0 && along.squaredNorm() == 0.0)
    along = Eigen::Vector2d(0.0, 1.0);  // P00 < P11, P01 = 0
  along.normalize();
  const Eigen::Vector2d across(-along.y(), along.x());  // the short axis
  // kappa: the curvature along the long axis of each used anchor's circle, weighted by how
  // much that anchor fixes the short axis (its line of sight across it, its variance).
  double weighted_curvature = 0.0, weight = 0.0;
  for (std::size_t a = 0; a < anchors.size() && a < last_used_.size(); ++a)
  {
    if (!(newest_ - last_used_[a] <= window_))
      continue;
    const Eigen::Vector3d d = Eigen::Vector3d(tag.x(), tag.y(), tag_height) - anchors[a].position;
    const double distance = std::max(d.norm(), kMinLinearisationDistance);
    const Eigen::Vector2d u = d.head<2>() / distance;  // the range's gradient in the plane
    const double w = weight_[a] * u.dot(across) * u.dot(across);
    const double along_u = u.dot(along);
    weighted_curvature += w * (1.0 - along_u * along_u) / distance;  // along^T (d^2 range / d tag^2) along
    weight += w;
  }
  if (!(weight > 0.0))
    return Eigen::Matrix2d::Zero();
  const double offset = lambda_max * weighted_curvature / weight;  // m: kappa lambda_max
  return inflation * offset * offset * across * across.transpose();
}

Eigen::Matrix2d RangeCurvature::modelUncertainty(const Eigen::Vector2d& tag, double tag_height,
                                                 const AnchorSet& anchors, const std::vector<double>& combinations) const
{
  const std::size_t n = std::min(anchors.size(), last_used_.size());
  if (combinations.empty() || n == 0 || combinations.size() % (2 * anchors.size()) != 0)
    return Eigen::Matrix2d::Zero();
  // The weighted least-squares fix's information and each anchor's line of sight.
  Eigen::Matrix2d information = Eigen::Matrix2d::Zero();
  std::vector<Eigen::Vector2d> sight(n, Eigen::Vector2d::Zero());
  std::vector<double> distance(n, 0.0);
  for (std::size_t a = 0; a < n; ++a)
  {
    if (!(newest_ - last_used_[a] <= window_))
      continue;
    const Eigen::Vector3d d = Eigen::Vector3d(tag.x(), tag.y(), tag_height) - anchors[a].position;
    distance[a] = std::max(d.norm(), kMinLinearisationDistance);
    sight[a] = weight_[a] * d.head<2>() / distance[a];  // weighted gradient of the range in the plane
    information += sight[a] * d.head<2>().transpose() / distance[a];
  }
  // Fewer than two directions of sight: the ranges do not fix the position, nothing to move.
  if (!(information.determinant() > 1e-9 * information.trace() * information.trace()))
    return Eigen::Matrix2d::Zero();
  const Eigen::Matrix2d fix = information.inverse();
  Eigen::Matrix2d added = Eigen::Matrix2d::Zero();
  const std::size_t group = 2 * anchors.size();
  for (std::size_t c = 0; c + group <= combinations.size(); c += group)
  {
    Eigen::Vector2d pull = Eigen::Vector2d::Zero();
    for (std::size_t a = 0; a < n; ++a)
      pull += sight[a] * (combinations[c + a] + combinations[c + anchors.size() + a] * distance[a]);
    const Eigen::Vector2d move = fix * pull;
    added += move * move.transpose();
  }
  return added;
}
}  // namespace uwb_novelty_ekf
