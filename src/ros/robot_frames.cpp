#include "uwb_novelty_ekf/ros/robot_frames.h"

#include <geometry_msgs/TransformStamped.h>
#include <tf2/utils.h>

#include <algorithm>
#include <cmath>

namespace uwb_novelty_ekf
{
RobotFrames::RobotFrames(const Config& config, tf2_ros::Buffer& tf_buffer)
  : config_(config)
  , tf_buffer_(tf_buffer)
  // An explicit tag_offset wins; otherwise the ranges' frame is looked up in tf.
  , tag_offset_resolved_(config.explicit_keys.count("tag_offset") > 0)
{
}

std::optional<OdometryPose> RobotFrames::odometryAt(const ros::Time& stamp, FrameStatus& frames)
{
  if (config_.params.motion_model == MotionModel::kOdometry)
  {
    const auto pose = odom_track_.at(stamp.toSec(), config_.node.odom_max_age);
    if (!pose)
    {
      ++frames.odom_missing;
      return std::nullopt;
    }
    ++(pose->second == stamp.toSec() ? frames.odom_at_stamp : frames.odom_latest_used);
    return OdometryPose{pose->first, pose->second};
  }
  if (config_.odom_frame.empty())
    return std::nullopt;
  double odom_stamp = stamp.toSec();
  const std::optional<Pose2D> pose = lookupOdom(stamp, odom_stamp, frames);
  return pose ? std::optional<OdometryPose>(OdometryPose{*pose, odom_stamp}) : std::nullopt;
}

bool RobotFrames::addOdometry(const nav_msgs::Odometry& msg, StreamStatus& stream)
{
  const double stamp = msg.header.stamp.toSec();
  if (stamp < odom_track_.lastStamp())
    odom_track_.clear();  // a looping bag or a restarted robot: its odometry starts over
  const bool added = odom_track_.add(stamp, Pose2D{msg.pose.pose.position.x, msg.pose.pose.position.y,
                                                   tf2::getYaw(msg.pose.pose.orientation)});
  stream.odometry_refused = odom_track_.refused();
  stream.odometry_track = odom_track_.size();
  if (!added)
    ROS_WARN_THROTTLE(5.0, "uwb_novelty_ekf: odometry on the odom topic stamped %.3f, not after the last one: refused "
                      "(%zu so far; does its driver set header.stamp?)", stamp, odom_track_.refused());
  return added;
}

void RobotFrames::dropOldOdometry()
{
  // Keep what interpolation at the next stamps can need.
  if (!odom_track_.empty())
    odom_track_.dropBefore(odom_track_.lastStamp() - std::max(2.0 * config_.node.odom_max_age, 1.0));
}

std::optional<Pose2D> RobotFrames::lookupOdom(const ros::Time& stamp, double& odom_stamp, FrameStatus& frames)
{
  // canTransform() first: a missing transform is then a bool, not an exception per message.
  const std::string& odom = config_.odom_frame;
  const std::string& base = config_.base_frame;
  std::string why;
  geometry_msgs::TransformStamped t;
  try
  {
    if (tf_buffer_.canTransform(odom, base, stamp, &why))
    {
      t = tf_buffer_.lookupTransform(odom, base, stamp);
      ++frames.odom_at_stamp;
    }
    else if (tf_buffer_.canTransform(odom, base, ros::Time(0), &why))
    {
      // Odometry usually lags the ranges by a few ms: the latest one, if recent enough, is
      // paired with the estimate moved back to its stamp (BaseFrameEstimator).
      t = tf_buffer_.lookupTransform(odom, base, ros::Time(0));
      const double age = (stamp - t.header.stamp).toSec();
      if (std::abs(age) > config_.node.odom_max_age)
        why = "the latest is " + std::to_string(age) + " s from the ranges' stamp (odom_max_age " +
              std::to_string(config_.node.odom_max_age) + " s)";
      else
      {
        why.clear();
        ++frames.odom_latest_used;
      }
    }
  }
  catch (const tf2::TransformException& e)
  {
    why = e.what();
  }
  if (!why.empty() || t.header.frame_id.empty())
  {
    ++frames.odom_missing;
    frames.problem = "no " + odom + " -> " + base + " transform at the ranges' stamp (" + why + "): tf not published";
    ROS_WARN_THROTTLE(5.0, "uwb_novelty_ekf: %s (%llu estimates so far; set odom_frame to \"\" for a robot "
                      "without odometry)", frames.problem.c_str(), static_cast<unsigned long long>(frames.odom_missing));
    return std::nullopt;
  }
  frames.problem.clear();
  odom_stamp = t.header.stamp.toSec();
  return Pose2D{t.transform.translation.x, t.transform.translation.y, tf2::getYaw(t.transform.rotation)};
}

std::optional<Eigen::Vector2d> RobotFrames::resolveTagOffset(const std::string& tag_frame)
{
  if (tag_offset_resolved_)
    return std::nullopt;
  if (tag_frame.empty() || tag_frame == config_.base_frame)
  {
    tag_offset_resolved_ = true;  // the ranges are measured at the base
    return std::nullopt;
  }
  const ros::WallTime now = ros::WallTime::now();
  if ((now - last_tag_lookup_wall_).toSec() < 1.0)  // a missing frame costs an exception: once a second
    return std::nullopt;
  last_tag_lookup_wall_ = now;
  try
  {
    const auto t = tf_buffer_.lookupTransform(config_.base_frame, tag_frame, ros::Time(0));
    const Eigen::Vector2d offset(t.transform.translation.x, t.transform.translation.y);
    tag_offset_resolved_ = true;
    ROS_INFO("uwb_novelty_ekf: tag offset from tf %s -> %s: (%.3f, %.3f) m", config_.base_frame.c_str(),
             tag_frame.c_str(), offset.x(), offset.y());
    return offset;
  }
  catch (const tf2::TransformException& e)
  {
    ROS_WARN_THROTTLE(30.0, "uwb_novelty_ekf: the ranges' frame '%s' has no tf from %s (%s): the tag is taken to be "
                      "at the base until it has; set tag_offset (e.g. [0, 0]) to say where it is",
                      tag_frame.c_str(), config_.base_frame.c_str(), e.what());
  }
  return std::nullopt;
}
}  // namespace uwb_novelty_ekf
