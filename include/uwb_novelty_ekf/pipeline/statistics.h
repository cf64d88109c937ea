// The statistics stage: the pipeline's counters, each anchor's statistics and its drift
// (DriftMonitor), which the drivers' diagnostics show.
#pragma once

#include "uwb_novelty_ekf/geometry/anchors.h"
#include "uwb_novelty_ekf/pipeline/drift_monitor.h"
#include "uwb_novelty_ekf/pipeline/pipeline_types.h"

#include <vector>

namespace uwb_novelty_ekf
{
class PipelineStatistics
{
public:
  explicit PipelineStatistics(std::size_t anchor_count);

  const PipelineCounters& counters() const { return counters_; }
  /// For the stages that count events (messages, resets, odometry epochs).
  PipelineCounters& counters() { return counters_; }
  const std::vector<AnchorStatistics>& anchors() const { return anchors_; }
  const std::vector<AnchorDrift>& drift() const { return drift_.anchors(); }
  /// Restarts the drift monitor's window of `anchor` (DriftMonitor::restart).
  void restartDrift(std::size_t anchor) { drift_.restart(anchor); }

  /// A message whose every range was rejected for one cause (its stamp): per cause, and
  /// per known anchor received and rejected.
  void countRejectedMessage(const AnchorSet& anchors, const std::vector<RangeOutcome>& ranges);
  /// A processed message: rejections by cause; per anchor received, used, rejected, and
  /// for a valid (or gated) range its stamp and score. `anchor_of_range`: per outcome its
  /// anchor, or RangeIntake::kUnknownAnchor. Each innovation (used or gated) goes to the
  /// drift monitor.
  void record(double stamp, const std::vector<RangeOutcome>& ranges, const std::vector<std::size_t>& anchor_of_range,
              const PipelineParams& params);

private:
  PipelineCounters counters_;
  std::vector<AnchorStatistics> anchors_;
  DriftMonitor drift_;
};
}  // namespace uwb_novelty_ekf
