// The drift monitor: whether each anchor's ranges still fit the calibration. Per anchor,
// the mean innovation (the range minus what the range error model and the filter's
// estimate predict, after the bias applied) and the mean NIS over a long exponential
// window (PipelineParams::drift_window) of every range that got an innovation, used or
// gated. A calibration that fits keeps the mean near zero; a moved or re-mounted anchor,
// a changed antenna delay or a new obstacle in front of the anchor does not (the monitor
// cannot tell these apart: all of them mean the calibration no longer fits where the
// robot is now). Diagnostics only: nothing here changes the estimate.
#pragma once

#include "uwb_novelty_ekf/configuration/parameters.h"
#include "uwb_novelty_ekf/pipeline/pipeline_types.h"

#include <vector>

namespace uwb_novelty_ekf
{
class DriftMonitor
{
public:
  explicit DriftMonitor(std::size_t anchor_count);

  /// One range of `anchor` at `stamp` with its innovation (m) and NIS; non-finite ones
  /// are ignored. A stamp older than the anchor's last restarts its window (a new stream).
  void record(std::size_t anchor, double stamp, double innovation, double nis, const PipelineParams& params);
  const std::vector<AnchorDrift>& anchors() const { return drift_; }
  /// The anchor's window starts again from its next range (its calibration changed: the
  /// old window measured the old one); judged again after drift_window / 2. Its alarm
  /// history (alarms, first_alarm, largest) stays.
  void restart(std::size_t anchor);

private:
  struct Window
  {
    bool started = false;
    double first = 0.0, last = 0.0;  // stamps
    double weight = 0.0, innovation = 0.0, nis = 0.0;  // exponentially weighted sums
    double dt = -1.0, decay = 0.0;  // the last step's decay, reused while the rate holds
  };
  std::vector<Window> windows_;
  std::vector<AnchorDrift> drift_;
};
}  // namespace uwb_novelty_ekf
