// The health stage: whether the estimate still agrees with the anchors (the recovery
// rule), how far the reported covariance must grow for the ranges' disagreement
// (covariance_scaling), and whether the estimate has diverged.
#pragma once

#include "uwb_novelty_ekf/pipeline/pipeline_types.h"

#include <Eigen/Core>

#include <vector>

namespace uwb_novelty_ekf
{
/// Decayed counts of the ranges that agreed (neither gated nor down-weighted) and of all
/// ranges (PipelineParams::recovery_timeout).
class RecoveryMonitor
{
public:
  /// Counts from zero, and no recovery sooner than `recovery_timeout` after `stamp` (a
  /// (re)initialisation).
  void restart(double stamp);
  /// Adds this message's updated ranges; true when most ranges (a share decaying with time
  /// constant `tau`, below one half) have disagreed for longer than `tau`: the estimate is
  /// wrong (a jump the gate cannot follow, a bad start), not most anchors at once. Always
  /// false for tau <= 0.
  bool due(double stamp, const std::vector<RangeOutcome>& ranges, double tau);

private:
  double agreeing_ = 0.0, ranges_seen_ = 0.0, stamp_ = 0.0, since_stamp_ = 0.0;
};

/// The a-posteriori variance factor: the decayed mean of the recent ranges' NIS, each
/// clipped at 25 (5 sigma) so that one gross outlier counts as no more than that.
class CovarianceScaler
{
public:
  /// Forgets the NIS history (a (re)initialisation): the scale is 1.
  void restart();
  /// Adds this message's ranges (gated ones count, clipped: sustained gating is
  /// disagreement too) with time constant `tau`; tau <= 0: the scale is 1.
  void update(double stamp, const std::vector<RangeOutcome>& ranges, double tau);
  /// >= 1: the factor on the filter's covariance.
  double scale() const { return scale_; }

private:
  double nis_sum_ = 0.0, nis_count_ = 0.0, stamp_ = 0.0, scale_ = 1.0;
};

/// The expected error of linearising the range to `anchor` at the predicted tag position
/// `tag` (at `tag_height`) under its position covariance `P` (m): half the variance across
/// the line of sight over the distance, the second-order term of the range's Taylor
/// series. A linearised (EKF) update is only as good as this is small against the range's
/// own noise: after a gap the prior is so wide that one update lands metres off with a
/// small covariance.
/// m: distances below this are taken as this in rangeLinearisationError. A numerical guard
/// (no division by zero), physical rather than tuned: no tag comes within a millimetre of
/// a mounted anchor.
constexpr double kMinLinearisationDistance = 1e-3;

double rangeLinearisationError(const Eigen::Matrix2d& P, const Eigen::Vector2d& tag, double tag_height,
                               const Eigen::Vector3d& anchor);

/// A non-finite estimate, or a position variance (x + y) above `divergence_variance`.
bool diverged(const Eigen::Vector4d& state, const Eigen::Matrix4d& covariance, double divergence_variance);
}  // namespace uwb_novelty_ekf
