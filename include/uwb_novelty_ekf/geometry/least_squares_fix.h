// A baseline with no filter at all: one planar least-squares fix per message from every
// anchor's latest range (within a window), with the same range corrections as the
// pipeline's static mode. Used by replay_bag --least-squares to show what the EKF adds.
#pragma once

#include "uwb_novelty_ekf/geometry/anchors.h"
#include "uwb_novelty_ekf/pipeline/pipeline.h"
#include "uwb_novelty_ekf/geometry/trilateration.h"

#include <vector>

namespace uwb_novelty_ekf
{
class LeastSquaresFix
{
public:
  /// Uses params.tag_height, max_range, init_window (the window), static_variance (plus
  /// range_error_sigma^2: the range's whole variance), static_bias and anchor_bias.
  /// Throws ConfigError for invalid parameters.
  LeastSquaresFix(AnchorSet anchors, const PipelineParams& params);

  /// Adds the message's valid ranges and solves; `ok` is false until 3 anchors have a
  /// range within the window (or when the solver fails). Never throws.
  const TrilaterationResult& process(double stamp, const std::vector<RangeInput>& ranges) noexcept;

private:
  struct Latest
  {
    bool valid = false;
    double range = 0.0, stamp = 0.0;
  };
  AnchorSet anchors_;
  PipelineParams params_;
  std::vector<Latest> latest_;
  TrilaterationResult fix_;
  Eigen::Vector2d guess_ = Eigen::Vector2d::Zero();
};
}  // namespace uwb_novelty_ekf
