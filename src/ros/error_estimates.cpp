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
  msg.distance_scale = o.estimated ? o.distance_scale : kNaN;
  msg.distance_scale_sd = o.estimated ? std::sqrt(o.distance_scale_variance) : kNaN;
  msg.turn_scale = o.estimated ? o.turn_scale : kNaN;
  msg.turn_scale_sd = o.estimated ? std::sqrt(o.turn_scale_variance) : kNaN;
  msg.heading_drift = o.estimated ? o.heading_drift : kNaN;
  msg.heading_drift_sd = o.estimated ? std::sqrt(o.heading_drift_variance) : kNaN;
  return msg;
}
}  // namespace uwb_novelty_ekf
