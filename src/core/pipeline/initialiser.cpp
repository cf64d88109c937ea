#include "uwb_novelty_ekf/pipeline/initialiser.h"

#include "uwb_novelty_ekf/geometry/trilateration.h"
#include "uwb_novelty_ekf/pipeline/range_weighting.h"

#include <algorithm>

namespace uwb_novelty_ekf
{
Initialiser::Initialiser(std::size_t anchor_count) : buffer_(anchor_count)
{
}

void Initialiser::buffer(double stamp, const std::vector<int>& range_of_anchor,
                         const std::vector<RangeOutcome>& outcomes, double window)
{
  for (std::size_t a = 0; a < buffer_.size(); ++a)
  {
    BufferedRange& b = buffer_[a];
    if (range_of_anchor[a] >= 0)
      b = BufferedRange{true, outcomes[static_cast<std::size_t>(range_of_anchor[a])].range, stamp};
    else if (b.valid && stamp - b.stamp > window)
      b.valid = false;
  }
}

void Initialiser::clear()
{
  for (BufferedRange& b : buffer_)
    b.valid = false;
}

std::optional<InitialFix> Initialiser::fix(const AnchorSet& anchors, const PipelineParams& params,
                                           bool* ambiguous) const
{
  if (ambiguous)
    *ambiguous = false;
  // Remove the bias the updates will remove from a nominal range.
  const double nominal_bias = RangeWeighting::nominalModeBias(params);
  std::vector<Eigen::Vector3d> positions;
  std::vector<double> ranges, variances;
  Eigen::Vector2d centroid = Eigen::Vector2d::Zero();
  for (std::size_t a = 0; a < anchors.size(); ++a)
  {
    centroid += anchors[a].position.head<2>() / static_cast<double>(anchors.size());
    if (!buffer_[a].valid)
      continue;
    positions.push_back(anchors[a].position);
    ranges.push_back(std::max(params.correctedRange(a, buffer_[a].range, nominal_bias + params.anchorBias(a)), 0.0));
    variances.push_back(params.correctedVariance(a, params.static_variance));
  }
  if (positions.size() < 3)
    return std::nullopt;
  const CheckedFix checked = trilaterateChecked(positions, ranges, variances, params.ekf.tag_height, centroid);
  const TrilaterationResult& fix = checked.best;
  if (!fix.ok || !(fix.covariance.trace() <= params.divergence_variance))
    return std::nullopt;
  const double scale = std::max(1.0, fix.rms_residual * fix.rms_residual / params.static_variance);
  constexpr double kNinetyNinePercent2Dof = 9.21;  // chi-square quantile, 2 degrees of freedom
  if (checked.alternative && (checked.alternative->chi2 - fix.chi2) / scale <= kNinetyNinePercent2Dof)
  {
    if (ambiguous)
      *ambiguous = true;
    return std::nullopt;
  }
  InitialFix out;
  out.state = Eigen::Vector4d(fix.position.x(), fix.position.y(), 0.0, 0.0);
  out.covariance = Eigen::Matrix4d::Zero();
  out.covariance.topLeftCorner<2, 2>() = fix.covariance * scale;
  out.covariance.bottomRightCorner<2, 2>() =
      Eigen::Matrix2d::Identity() * params.init_velocity_stddev * params.init_velocity_stddev;
  return out;
}
}  // namespace uwb_novelty_ekf
