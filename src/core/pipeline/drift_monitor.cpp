#include "uwb_novelty_ekf/pipeline/drift_monitor.h"

#include "uwb_novelty_ekf/filters/scalar_range_filter.h"

#include <algorithm>
#include <cmath>

namespace uwb_novelty_ekf
{
DriftMonitor::DriftMonitor(std::size_t anchor_count) : windows_(anchor_count), drift_(anchor_count)
{
}

void DriftMonitor::restart(std::size_t anchor)
{
  windows_[anchor] = Window{};
  drift_[anchor].judged = drift_[anchor].drifting = false;
  drift_[anchor].mean_innovation = drift_[anchor].mean_nis = 0.0;
}

void DriftMonitor::record(std::size_t anchor, double stamp, double innovation, double nis, const PipelineParams& params)
{
  if (!(params.drift_threshold > 0.0) || !std::isfinite(stamp) || !std::isfinite(innovation) || !std::isfinite(nis))
    return;
  Window& w = windows_[anchor];
  AnchorDrift& d = drift_[anchor];
  if (!w.started || stamp < w.last)
  {
    w = Window{true, stamp, stamp, 0.0, 0.0, 0.0};
    d.judged = d.drifting = false;
  }
  // Sums, not a running mean: divided by the sum of the weights, the mean is the plain
  // mean of the ranges so far while the window is still filling.
  // A steady rate repeats the step: its exp() is reused (the step equal to 1e-9 of the
  // window; exp() was most of this function's cost).
  const double dt = stamp - w.last;
  if (std::abs(dt - w.dt) > 1e-9 * params.drift_window)
  {
    w.dt = dt;
    w.decay = std::exp(-dt / params.drift_window);
  }
  const double decay = w.decay;
  w.weight = w.weight * decay + 1.0;
  w.innovation = w.innovation * decay + innovation;
  w.nis = w.nis * decay + std::min(nis, kNisClip);
  w.last = stamp;
  d.mean_innovation = w.innovation / w.weight;
  d.mean_nis = w.nis / w.weight;
  d.limit = params.drift_threshold * std::sqrt(params.nominalRangeVariance());
  d.judged = stamp - w.first >= 0.5 * params.drift_window;
  if (d.judged && std::abs(d.mean_innovation) > std::abs(d.largest))
    d.largest = d.mean_innovation;
  const bool drifting = d.judged && std::abs(d.mean_innovation) > d.limit;
  if (drifting && !d.drifting)
  {
    if (d.alarms++ == 0)
      d.first_alarm = stamp;
    d.since = stamp;
  }
  d.drifting = drifting;
}
}  // namespace uwb_novelty_ekf
