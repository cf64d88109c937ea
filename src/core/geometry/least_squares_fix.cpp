#include "uwb_novelty_ekf/geometry/least_squares_fix.h"

#include <cmath>

namespace uwb_novelty_ekf
{
LeastSquaresFix::LeastSquaresFix(AnchorSet anchors, const PipelineParams& params)
  : anchors_(std::move(anchors)), params_(params), latest_(anchors_.size())
{
  params_.validateFor(anchors_.size());
  for (std::size_t a = 0; a < anchors_.size(); ++a)
    guess_ += anchors_[a].position.head<2>() / static_cast<double>(anchors_.size());
}

const TrilaterationResult& LeastSquaresFix::process(double stamp, const std::vector<RangeInput>& ranges) noexcept
{
  fix_.ok = false;
  if (!std::isfinite(stamp))
    return fix_;
  for (const RangeInput& r : ranges)
  {
    const auto a = anchors_.indexOf(r.anchor_id);
    if (a && std::isfinite(r.range) && r.range > 0.0 && r.range <= params_.max_range)
      latest_[*a] = Latest{true, r.range, stamp};
  }
  // A fix per epoch cannot tell a persistent range error (the range error states, issue 30)
  // from noise: to it the range's whole variance is its noise, white part and states'.
  const double variance = params_.static_variance + params_.ekf.range_error_sigma * params_.ekf.range_error_sigma;
  std::vector<Eigen::Vector3d> positions;
  std::vector<double> corrected, variances;
  for (std::size_t a = 0; a < anchors_.size(); ++a)
  {
    Latest& l = latest_[a];
    if (l.valid && std::abs(stamp - l.stamp) > params_.init_window)
      l.valid = false;
    if (!l.valid)
      continue;
    const double bias = params_.static_bias + params_.anchorBias(a);
    positions.push_back(anchors_[a].position);
    corrected.push_back(std::max(params_.correctedRange(a, l.range, bias), 0.0));
    variances.push_back(params_.correctedVariance(a, variance));
  }
  if (positions.size() < 3)
    return fix_;
  fix_ = trilaterate(positions, corrected, variances, params_.ekf.tag_height, guess_);
  if (fix_.ok)
  {
    // The covariance assumes that variance; widen it by the residuals, as the EKF's
    // initial fix does.
    fix_.covariance *= std::max(1.0, fix_.rms_residual * fix_.rms_residual / variance);
    guess_ = fix_.position;
  }
  return fix_;
}
}  // namespace uwb_novelty_ekf
