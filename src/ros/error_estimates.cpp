#include "uwb_novelty_ekf/ros/error_estimates.h"

#include <cmath>
#include <limits>

namespace uwb_novelty_ekf
{
namespace
{
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

/// The value of the scalar parameter `key`, 0 when the table has no such key.
double priorOf(const PipelineParams& params, const char* key)
{
  const ScalarParameter* p = findScalarParameter(key);
  return p ? p->get(params) : 0.0;
}
}  // namespace

ErrorPriors errorPriors(const PipelineParams& params)
{
  ErrorPriors priors;
  priors.range_error = priorOf(params, "range_error_sigma");
  priors.distance_scale = priorOf(params, "odometry_scale_sigma");
  priors.turn_scale = priorOf(params, "odometry_turn_scale_sigma");
  priors.heading_drift = priorOf(params, "odometry_drift_sigma");
  return priors;
}

bool outsidePriorBound(double value, double prior_sd)
{
  return prior_sd > 0.0 && std::isfinite(value) && std::abs(value) > kPriorBoundSigmas * prior_sd;
}

bool hasErrorStates(const PipelineOutput& out)
{
  return !out.range_errors.empty() || out.odometry_errors.estimated;
}

ErrorEstimates errorEstimatesMessage(const std_msgs::Header& header, const AnchorSet& anchors,
                                     const PipelineOutput& out)
{
  ErrorEstimates msg;
  msg.header = header;
  const std::size_t n = anchors.size();
  msg.anchor_ids.reserve(n);
  msg.range_error.assign(n, kNaN);
  msg.range_error_sd.assign(n, kNaN);
  msg.range_error_estimated.assign(n, false);
  for (std::size_t a = 0; a < n; ++a)
  {
    msg.anchor_ids.push_back(anchors[a].id);
    if (a >= out.range_errors.size() || !out.range_errors[a].estimated)
      continue;
    msg.range_error[a] = out.range_errors[a].error;
    msg.range_error_sd[a] = std::sqrt(out.range_errors[a].variance);
    msg.range_error_estimated[a] = true;
  }
  const OdometryErrorEstimate& o = out.odometry_errors;
  msg.odometry_errors_estimated = o.estimated;
  // The three are estimated together (one flag); a component with no variance is a state
  // known exactly, one whose prior sd is 0: not modelled, NaN like the rest without a state.
  const auto modelled = [&](double variance) { return o.estimated && variance > 0.0; };
  const auto value = [&](double v, double variance) { return modelled(variance) ? v : kNaN; };
  const auto sd = [&](double variance) { return modelled(variance) ? std::sqrt(variance) : kNaN; };
  msg.distance_scale = value(o.distance_scale, o.distance_scale_variance);
  msg.distance_scale_sd = sd(o.distance_scale_variance);
  msg.turn_scale = value(o.turn_scale, o.turn_scale_variance);
  msg.turn_scale_sd = sd(o.turn_scale_variance);
  msg.heading_drift = value(o.heading_drift, o.heading_drift_variance);
  msg.heading_drift_sd = sd(o.heading_drift_variance);
  return msg;
}
}  // namespace uwb_novelty_ekf
