// Where the nodelet gets what the ranges cannot say from the robot itself: its odometry at
// a range stamp (tf odom -> base for the constant-velocity model, or the odom topic's
// track with motion_model odometry) and the tag's lever arm (tf base -> the ranges' frame,
// when tag_offset is not set).
#pragma once

#include "uwb_novelty_ekf/configuration/config_file.h"
#include "uwb_novelty_ekf/geometry/base_frame.h"
#include "uwb_novelty_ekf/pipeline/pipeline.h"
#include "uwb_novelty_ekf/ros/diagnostics.h"

#include <nav_msgs/Odometry.h>
#include <ros/ros.h>
#include <tf2_ros/buffer.h>

#include <optional>
#include <string>

namespace uwb_novelty_ekf
{
class RobotFrames
{
public:
  /// Keeps references to both: they outlive it (members of the same NoveltyEkfRos).
  RobotFrames(const Config& config, tf2_ros::Buffer& tf_buffer);

  /// The robot's odometry at `stamp`, counted in `frames` (at the stamp, the latest one
  /// used, missing); nullopt without odometry (odom_frame "") or when none is recent enough.
  std::optional<OdometryPose> odometryAt(const ros::Time& stamp, FrameStatus& frames);
  /// motion_model odometry: one message of the odom topic; false (counted in `stream`, with
  /// a throttled warning) when its stamp does not advance.
  bool addOdometry(const nav_msgs::Odometry& msg, StreamStatus& stream);
  /// The stamp of the latest odometry of the odom topic (-inf before the first).
  double lastOdometryStamp() const { return odom_track_.lastStamp(); }
  /// Forgets the odom topic's poses that interpolation at later stamps cannot need.
  void dropOldOdometry();
  std::size_t odometryPoses() const { return odom_track_.size(); }
  /// The tag's offset from tf base -> `tag_frame`, once: nullopt while it is not known (or
  /// needs no lookup: tag_offset set, or the ranges measured at the base: then resolved()).
  /// A missing frame is looked up at most once a second, with a throttled warning.
  std::optional<Eigen::Vector2d> resolveTagOffset(const std::string& tag_frame);

private:
  std::optional<Pose2D> lookupOdom(const ros::Time& stamp, double& odom_stamp, FrameStatus& frames);

  const Config& config_;
  tf2_ros::Buffer& tf_buffer_;
  OdometryTrack odom_track_;  // motion_model odometry: the odom topic's poses (the last seconds)
  bool tag_offset_resolved_ = false;  // given by tag_offset, found in tf, or not needed
  ros::WallTime last_tag_lookup_wall_;
};
}  // namespace uwb_novelty_ekf
