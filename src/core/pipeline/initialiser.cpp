#include "uwb_novelty_ekf/pipeline/initialiser.h"

#include "uwb_novelty_ekf/geometry/trilateration.h"
#include "uwb_novelty_ekf/pipeline/range_weighting.h"

#include <algorithm>
#include <cmath>

namespace uwb_novelty_ekf
{
namespace
{
/// d fix / d range (2 x n) of the weighted least-squares fix at `position`, whose
/// covariance (J^T W J)^-1 is `covariance`: (J^T W J)^-1 J^T W.
Eigen::Matrix<double, 2, Eigen::Dynamic> fixGain(const std::vector<Eigen::Vector3d>& anchors,
                                                 const std::vector<double>& variances, const Eigen::Vector2d& position,
                                                 const Eigen::Matrix2d& covariance, double tag_height)
{
  Eigen::Matrix<double, 2, Eigen::Dynamic> weighted_jacobian(2, static_cast<Eigen::Index>(anchors.size()));
  for (std::size_t i = 0; i < anchors.size(); ++i)
  {
    const Eigen::Vector3d d(position.x() - anchors[i].x(), position.y() - anchors[i].y(), tag_height - anchors[i].z());
    weighted_jacobian.col(static_cast<Eigen::Index>(i)) = d.head<2>() / (d.norm() * variances[i]);
  }
  return covariance * weighted_jacobian;
}

/// Index of anchor `a`'s state in `states`, or -1.
Eigen::Index stateOf(const RangeErrorStates* states, std::size_t a)
{
  if (!states)
    return -1;
  const auto it = std::find(states->anchors.begin(), states->anchors.end(), a);
  return it == states->anchors.end() ? -1 : static_cast<Eigen::Index>(it - states->anchors.begin());
}

/// The error states a fix from the anchors `used` (its ranges corrected by the states'
/// means) starts, given its gain: the states `current` as they are and, for a used anchor
/// without one, its prior; the fix's error is G (white + what the states do not know of
/// its ranges' errors), so their covariance with the position is -G P_e(used, all).
/// `used_covariance`: P_e(used, used), by which the fix's covariance grows (G P G^T).
RangeErrorStates errorStatesOfFix(const RangeErrorStates* current, const std::vector<std::size_t>& used,
                                  const Eigen::Matrix<double, 2, Eigen::Dynamic>& gain, double prior_variance,
                                  Eigen::MatrixXd& used_covariance)
{
  RangeErrorStates e = current ? *current : RangeErrorStates{};
  e.idle.resize(e.anchors.size(), 0.0);
  std::vector<Eigen::Index> index;
  for (std::size_t a : used)
  {
    Eigen::Index i = stateOf(&e, a);
    if (i < 0)
    {
      i = static_cast<Eigen::Index>(e.anchors.size());
      e.anchors.push_back(a);
      e.idle.push_back(0.0);
      e.mean.conservativeResize(i + 1);
      e.mean[i] = 0.0;
      e.covariance.conservativeResizeLike(Eigen::MatrixXd::Zero(i + 1, i + 1));
      e.covariance(i, i) = prior_variance;
    }
    index.push_back(i);
  }
  const Eigen::Index n = static_cast<Eigen::Index>(e.anchors.size()), k = static_cast<Eigen::Index>(index.size());
  Eigen::MatrixXd used_rows(k, n);
  for (Eigen::Index r = 0; r < k; ++r)
    used_rows.row(r) = e.covariance.row(index[static_cast<std::size_t>(r)]);
  e.position_cross = -gain * used_rows;
  used_covariance.resize(k, k);
  for (Eigen::Index c = 0; c < k; ++c)
    used_covariance.col(c) = used_rows.col(index[static_cast<std::size_t>(c)]);
  return e;
}
}  // namespace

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

std::optional<InitialFix> Initialiser::fix(const AnchorSet& anchors, const PipelineParams& params, bool* ambiguous,
                                           const RangeErrorStates* states) const
{
  if (ambiguous)
    *ambiguous = false;
  // Remove the bias the updates will remove from a nominal range.
  const double nominal_bias = RangeWeighting::nominalModeBias(params);
  std::vector<Eigen::Vector3d> positions;
  std::vector<double> ranges, variances;
  std::vector<std::size_t> used;
  Eigen::Vector2d centroid = Eigen::Vector2d::Zero();
  for (std::size_t a = 0; a < anchors.size(); ++a)
  {
    centroid += anchors[a].position.head<2>() / static_cast<double>(anchors.size());
    if (!buffer_[a].valid)
      continue;
    used.push_back(a);
    positions.push_back(anchors[a].position);
    const Eigen::Index state = stateOf(params.ekf.rangeErrorStates() ? states : nullptr, a);
    const double known_error = state < 0 ? 0.0 : states->mean[state];  // what the states know of it
    ranges.push_back(std::max(
        params.correctedRange(a, buffer_[a].range, nominal_bias + params.anchorBias(a)) - known_error, 0.0));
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
  if (params.ekf.rangeErrorStates())
  {
    const auto gain = fixGain(positions, variances, fix.position, fix.covariance, params.ekf.tag_height);
    Eigen::MatrixXd unknown;  // what the states do not know of the used ranges' errors
    out.range_errors = errorStatesOfFix(states, used, gain, std::pow(params.ekf.range_error_sigma, 2), unknown);
    // The residuals' expected variance is the white part and that.
    const double total_scale =
        std::max(1.0, fix.rms_residual * fix.rms_residual / (params.static_variance + unknown.diagonal().mean()));
    out.covariance.topLeftCorner<2, 2>() = (fix.covariance + gain * unknown * gain.transpose()) * total_scale;
  }
  out.covariance.bottomRightCorner<2, 2>() =
      Eigen::Matrix2d::Identity() * params.init_velocity_stddev * params.init_velocity_stddev;
  return out;
}
}  // namespace uwb_novelty_ekf
