// The trilateration window: each anchor's latest valid range of the last init_window
// seconds (asynchronous drivers deliver one anchor per message, never three at once), and
// the initial fix from it, for the first estimate and for a re-initialisation.
#pragma once

#include "uwb_novelty_ekf/configuration/parameters.h"
#include "uwb_novelty_ekf/geometry/anchors.h"
#include "uwb_novelty_ekf/pipeline/pipeline_types.h"

#include <Eigen/Core>

#include <optional>
#include <vector>

namespace uwb_novelty_ekf
{
/// A constant-velocity state [x, y, vx, vy] (velocity zero) and its covariance, and with
/// range error states (range_error_sigma > 0) every error state, correlated with the
/// position as the fix made them (its ranges carry the errors).
struct InitialFix
{
  Eigen::Vector4d state = Eigen::Vector4d::Zero();
  Eigen::Matrix4d covariance = Eigen::Matrix4d::Identity();
  std::optional<RangeErrorStates> range_errors;
};

class Initialiser
{
public:
  explicit Initialiser(std::size_t anchor_count);

  /// Keeps this message's valid ranges (per anchor: `range_of_anchor` into `outcomes`) and
  /// forgets the ranges older than `window` seconds.
  void buffer(double stamp, const std::vector<int>& range_of_anchor, const std::vector<RangeOutcome>& outcomes,
              double window);
  /// Forgets every buffered range.
  void clear();
  /// The weighted trilateration of the buffered ranges, corrected by the bias the updates
  /// would remove from a nominal range; nullopt with fewer than 3 anchors, no fix or a
  /// covariance beyond divergence_variance. The fix's covariance is widened when its
  /// residuals say the ranges were worse than static_variance (NLoS at start-up). Also
  /// nullopt, with `*ambiguous` set, while a distinct fix explains the ranges as well (its
  /// chi2 within the 99 % quantile of chi-square with 2 degrees of freedom of the best's,
  /// in the fix's own noise): a mirror image across anchors nearly collinear in plan, or
  /// seen from outside their hull. Nothing is published as certain then; motion or more
  /// anchors decide (a geometry whose mirror explains every range for ever, anchors
  /// exactly collinear in plan, stays undecided: said in diagnostics).
  /// With range error states (`states`: the filter's, empty or null at the first fix) the
  /// ranges are corrected by their anchors' estimated errors, and the fix's error is its
  /// gain G times the ranges' white noise and what the states do not know of their errors:
  /// its covariance gets G P_e G^T over the used anchors, and the states (`range_errors`:
  /// those given, and a used anchor without one at its prior sigma^2) the cross-covariance
  /// -G P_e(used, all) with the position (started independent, each later range would
  /// count what the fix already knew of the errors a second time).
  std::optional<InitialFix> fix(const AnchorSet& anchors, const PipelineParams& params,
                                bool* ambiguous = nullptr, const RangeErrorStates* states = nullptr) const;

private:
  struct BufferedRange
  {
    bool valid = false;
    double range = 0.0;
    double stamp = 0.0;
  };
  std::vector<BufferedRange> buffer_;  // per anchor
};
}  // namespace uwb_novelty_ekf
