// The curvature of the range constraints, and the range error model's undetermined part,
// which a linearised, calibrated filter leaves out of the covariance it reports.
#pragma once

#include "uwb_novelty_ekf/geometry/anchors.h"
#include "uwb_novelty_ekf/pipeline/pipeline_types.h"

#include <Eigen/Core>

#include <cstddef>
#include <limits>
#include <vector>

namespace uwb_novelty_ekf
{
/// What the reported position covariance misses where it is long and thin: the ranges
/// confine the position to (the intersection of) circles around the anchors, not to a
/// straight band. An estimate whose error runs s along the covariance's long axis (variance
/// lambda_max) lies off the circles by about kappa s^2 / 2 across it, kappa the curvature
/// of the circles of the anchors that fix that direction: far from a compact array (masts a
/// few metres apart, the robot 30 m away) the linearised ellipse is a few centimetres
/// across and 2 m long, and the error, a banana, leaves it across long before it leaves it
/// along. The variance across the long axis grows by `inflation` x (lambda_max kappa)^2:
/// with 2 (PipelineParams::curvature_inflation) the 95 % ellipse holds about 95 % of that
/// curved spread (NEES = k^2 + k^4 / (4 x inflation) for an error of k sigmas along the
/// axis: <= 5.99 up to k = 2.0), the 99 % one 98 %. A reported quantity only: the filter's
/// own covariance, and so every estimate, is unchanged. Negligible where the covariance is
/// round or small against the distances (lambda_max kappa against the variance across).
class RangeCurvature
{
public:
  /// `window` (s): an anchor whose last used range is older than this before the newest
  /// used range no longer counts (the pipeline's init_window, the span over which its
  /// ranges belong together). Measured from the newest range, not from the estimate's
  /// stamp: while the ranges are silent, the predictions' covariance keeps growing with
  /// the curvature of the circles that shaped it. The ranges
  /// recorded so far are kept while the number of anchors stays the same (a new parameter
  /// set, a live model swap). `anchors` and `tag_height` bound the ranges from below (the
  /// anchors' heights above or below the tag), for addition()'s shortcut.
  void configure(const AnchorSet& anchors, double tag_height, double window);
  /// The ranges of one message: each used range's anchor and variance (the weight of its
  /// circle).
  void record(double stamp, const std::vector<RangeOutcome>& ranges, const std::vector<std::size_t>& anchor_of_range);
  /// The addition to the position covariance `P` (m^2) of the tag at `tag` (its height
  /// `tag_height`), from the anchors with a used range in the window; zero without one,
  /// or with `inflation` 0.
  Eigen::Matrix2d addition(const Eigen::Matrix2d& P, const Eigen::Vector2d& tag, double tag_height,
                           const AnchorSet& anchors, double inflation) const;
  /// The other thing a calibrated filter's covariance leaves out: the range error model's
  /// combinations its calibration could not determine (PipelineParams::
  /// range_model_uncertainty, groups of 2 x anchors: one standard error's offsets, then
  /// scales). Each moves the ranges of the anchors in the window by offset + scale x
  /// distance, and the position by what a least-squares fix of those ranges (weighted by
  /// their variances) would move: a common offset of a compact array moves it along the
  /// line to the array by as much, and leaves the bearing alone. The sum of the moves'
  /// outer products (m^2); zero without a combination or without two directions of sight.
  Eigen::Matrix2d modelUncertainty(const Eigen::Vector2d& tag, double tag_height, const AnchorSet& anchors,
                                   const std::vector<double>& combinations) const;

private:
  std::vector<double> last_used_;  // s, per anchor: stamp of its last used range (-inf: none)
  std::vector<double> weight_;     // 1/m^2: its variance's inverse
  double newest_ = -std::numeric_limits<double>::infinity();  // s, the newest used range's stamp
  double window_ = 1.0;
  double shortest_range_ = 0.0;  // m, the smallest |anchor z - tag height|: no range is shorter
};
}  // namespace uwb_novelty_ekf
