#include "uwb_novelty_ekf/pipeline/health.h"

#include "uwb_novelty_ekf/filters/scalar_range_filter.h"  // kNisClip

#include <algorithm>
#include <cmath>

namespace uwb_novelty_ekf
{
void RecoveryMonitor::restart(double stamp)
{
  agreeing_ = ranges_seen_ = 0.0;
  stamp_ = since_stamp_ = stamp;
}

bool RecoveryMonitor::due(double stamp, const std::vector<RangeOutcome>& ranges, double tau)
{
  if (!(tau > 0.0))
    return false;
  const double decay = std::exp(-std::max(stamp - stamp_, 0.0) / tau);
  stamp_ = stamp;
  agreeing_ *= decay;
  ranges_seen_ *= decay;
  for (const RangeOutcome& r : ranges)
    if (std::isfinite(r.nis))
    {
      ranges_seen_ += 1.0;
      agreeing_ += (r.used && !r.down_weighted) ? 1.0 : 0.0;
    }
  return !(stamp - since_stamp_ < tau || !(ranges_seen_ > 0.0) || agreeing_ >= 0.5 * ranges_seen_);
}

void CovarianceScaler::restart()
{
  nis_sum_ = nis_count_ = 0.0;
  scale_ = 1.0;
}

void CovarianceScaler::update(double stamp, const std::vector<RangeOutcome>& ranges, double tau)
{
  if (!(tau > 0.0))
  {
    scale_ = 1.0;
    return;
  }
  const double decay = nis_count_ > 0.0 ? std::exp(-std::max(stamp - stamp_, 0.0) / tau) : 0.0;
  nis_sum_ *= decay;
  nis_count_ *= decay;
  stamp_ = stamp;
  for (const RangeOutcome& r : ranges)
    if (!std::isnan(r.nis))
    {
      nis_sum_ += std::min(r.nis, kNisClip);
      nis_count_ += 1.0;
    }
  scale_ = nis_count_ > 0.0 ? std::max(1.0, nis_sum_ / nis_count_) : 1.0;
}

double rangeLinearisationError(const Eigen::Matrix2d& P, const Eigen::Vector2d& tag, double tag_height,
                               const Eigen::Vector3d& anchor)
{
  const Eigen::Vector3d d = Eigen::Vector3d(tag.x(), tag.y(), tag_height) - anchor;
  const double distance = std::max(d.norm(), kMinLinearisationDistance);
  const Eigen::Vector2d u = d.head<2>() / distance;  // the line of sight in the plane (shortened by the height)
  const double across = std::max(P.trace() - u.dot(P * u), 0.0);
  return 0.5 * across / distance;
}

bool diverged(const Eigen::Vector4d& state, const Eigen::Matrix4d& covariance, double divergence_variance)
{
  return !state.allFinite() || !covariance.allFinite() || covariance(0, 0) + covariance(1, 1) > divergence_variance;
}
}  // namespace uwb_novelty_ekf
