// The estimate as ROS messages: pure functions of the base's estimate (BaseFrameEstimator)
// and the frames, tested without a master (test/ros/test_markers.cpp).
#pragma once

#include "uwb_novelty_ekf/geometry/base_frame.h"

#include <geometry_msgs/TransformStamped.h>
#include <geometry_msgs/TwistWithCovarianceStamped.h>
#include <nav_msgs/Odometry.h>

#include <optional>
#include <string>

namespace uwb_novelty_ekf
{
/// Variance reported for what the filter does not estimate (z, roll, pitch, yaw; the
/// twist while no heading is known).
constexpr double kUnobservedVariance = 1e6;

/// nav_msgs/Odometry in `header.frame_id` (the world frame), child `base_frame`: the base's
/// position and covariance; orientation identity and unobserved (the heading is
/// odometry's, which a fusing filter has already); the twist in `base_frame` as nav_msgs
/// defines it (rotated with the heading, angular z from odometry), or zero with
/// kUnobservedVariance while no heading is known.
nav_msgs::Odometry odometryMessage(const std_msgs::Header& header, const std::string& base_frame,
                                   const BaseEstimate& base);

/// The base's velocity in the world frame (needs no heading).
geometry_msgs::TwistWithCovarianceStamped worldVelocityMessage(const std_msgs::Header& header,
                                                               const BaseEstimate& base);

/// The transform to broadcast: world -> odom_frame (REP-105) when there was odometry for
/// this estimate; world -> base_frame when odom_frame is empty; none otherwise (a
/// world -> base would give the base a second parent).
std::optional<geometry_msgs::TransformStamped> estimateTransform(const std_msgs::Header& header,
                                                                 const std::string& odom_frame,
                                                                 const std::string& base_frame,
                                                                 const BaseEstimate& base);
}  // namespace uwb_novelty_ekf
