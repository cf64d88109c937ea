// The error states' outputs (issue 30): the ErrorEstimates message and the rule by which
// the diagnostics warn about an estimated error, pure functions of the pipeline's output
// and parameters, tested without a master (test/ros/test_error_estimates.cpp).
#pragma once

#include "uwb_novelty_ekf/ErrorEstimates.h"
#include "uwb_novelty_ekf/configuration/parameters.h"
#include "uwb_novelty_ekf/geometry/anchors.h"
#include "uwb_novelty_ekf/pipeline/pipeline_types.h"

#include <std_msgs/Header.h>

namespace uwb_novelty_ekf
{
/// 99 % of a 1-dof Gaussian lies inside 2.576 sigma: an estimated error further from 0
/// than this many of its prior's standard deviations is one its prior calls unlikely (a
/// moved antenna, a new reflector, a flat tyre).
constexpr double kPriorBoundSigmas = 2.576;

/// The error states' prior standard deviations in force, read from the one parameter
/// table by key: range_error_sigma (m), odometry_scale_sigma and odometry_turn_scale_sigma
/// (dimensionless), odometry_drift_sigma (rad/s, as OdometryErrorEstimate::heading_drift).
/// A key the table does not have reads 0: no prior, no check.
struct ErrorPriors
{
  double range_error = 0.0;
  double distance_scale = 0.0;
  double turn_scale = 0.0;
  double heading_drift = 0.0;
};
ErrorPriors errorPriors(const PipelineParams& params);

/// |value| > kPriorBoundSigmas x prior_sd; false without a prior (prior_sd not > 0) and for
/// a non-finite value (no estimate).
bool outsidePriorBound(double value, double prior_sd);

/// The output carries an error state: range errors (range_error_sigma > 0) or the
/// odometry's (OdometryErrorEstimate::estimated). Only then is ErrorEstimates published.
bool hasErrorStates(const PipelineOutput& out);

/// The estimate's ErrorEstimates: every anchor in the anchors' order (range_error_estimated
/// false and NaN values for one without a state, or every one when the range errors are
/// not modelled); the odometry's errors, NaN unless estimated, and each NaN whose prior sd
/// is 0 (not modelled beside the others). Standard deviations are the square roots of the
/// core's variances. replay_bag --errors-output writes the same values.
ErrorEstimates errorEstimatesMessage(const std_msgs::Header& header, const AnchorSet& anchors,
                                     const PipelineOutput& out);
}  // namespace uwb_novelty_ekf
