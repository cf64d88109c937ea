// The ROS layer over the core pipeline: parameters, topics, tf, rviz markers, diagnostics
// and dynamic_reconfigure. The nodelet and the standalone node only construct this class.
#pragma once

#include "uwb_novelty_ekf/NoveltyEkfConfig.h"
#include "uwb_novelty_ekf/UwbRanges.h"
#include "uwb_novelty_ekf/base_frame.h"
#include "uwb_novelty_ekf/config_file.h"
#include "uwb_novelty_ekf/pipeline.h"

#include <diagnostic_updater/diagnostic_updater.h>
#include <dynamic_reconfigure/server.h>
#include <geometry_msgs/PoseWithCovarianceStamped.h>
#include <ros/ros.h>
#include <sensor_msgs/Range.h>
#include <tf2_ros/buffer.h>
#include <tf2_ros/transform_broadcaster.h>
#include <tf2_ros/transform_listener.h>

#include <deque>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

namespace uwb_novelty_ekf
{
/// Reads the configuration from the private namespace (loaded there from the YAML file
/// with rosparam), validates it with the core's schema and refuses to start (throws
/// std::runtime_error after one ROS_FATAL naming the parameter) when it is invalid.
///
/// Frames (REP-105): the filter estimates the tag in world_frame; with odom_frame (the
/// default, "odom") the robot's own odom -> base_frame at the ranges' stamp gives the
/// heading (BaseFrameEstimator), the lever arm is taken off, and the tf published is
/// world -> odom. With odom_frame empty (a robot without odometry): world -> base, no
/// heading, the lever arm ignored.
class NoveltyEkfRos
{
public:
  NoveltyEkfRos(ros::NodeHandle nh, ros::NodeHandle private_nh);

private:
  void onRanges(const UwbRanges::ConstPtr& msg);
  void onRange(const sensor_msgs::Range::ConstPtr& msg);  // input_type: range
  void processRanges(const std_msgs::Header& header);      // ranges_ filled by the callback
  void resolveTagOffset(const std::string& tag_frame);     // from tf, when tag_offset is not set
  std::optional<Pose2D> lookupOdom(const ros::Time& stamp, double& odom_stamp);
  void onInitialPose(const geometry_msgs::PoseWithCovarianceStamped::ConstPtr& msg);
  void onReconfigure(NoveltyEkfConfig& cfg, uint32_t level);
  void onSilenceTimer();
  void publish(const std_msgs::Header& header, const PipelineOutput& out);
  void publishEstimate(const ros::Time& stamp, const PipelineOutput& out);  // odometry, pose, velocity, tf
  void publishMarkers(const std_msgs::Header& header, const PipelineOutput& out, const BaseEstimate& base);
  void diagnoseFilter(diagnostic_updater::DiagnosticStatusWrapper& stat);
  void diagnoseAnchor(std::size_t anchor, diagnostic_updater::DiagnosticStatusWrapper& stat);

  ros::NodeHandle nh_, pnh_;
  Config config_;
  std::string model_error_;  // why the configured model is not in use ("" = fine)
  std::unique_ptr<NoveltyPipeline> pipeline_;
  std::unique_ptr<BaseFrameEstimator> base_;  // tag -> base: heading, lever arm, world -> odom
  mutable std::mutex mutex_;  // pipeline, statistics, reconfiguration

  ros::Subscriber ranges_sub_, initial_pose_sub_;
  ros::Publisher odom_pub_, pose_pub_, velocity_pub_, novelty_pub_, markers_pub_;
  tf2_ros::Buffer tf_buffer_;
  std::unique_ptr<tf2_ros::TransformListener> tf_listener_;
  tf2_ros::TransformBroadcaster tf_broadcaster_;
  boost::recursive_mutex reconfigure_mutex_;  // the server's, so that updateConfig() cannot deadlock
  std::unique_ptr<dynamic_reconfigure::Server<NoveltyEkfConfig>> reconfigure_;
  diagnostic_updater::Updater diagnostics_;
  ros::Timer diagnostics_timer_, silence_timer_;

  // Statistics for diagnostics (under mutex_).
  ros::WallTime last_message_wall_;
  bool any_message_ = false;
  ros::Time last_range_stamp_;
  std::vector<ros::WallTime> anchor_last_wall_;  // per anchor: last valid range received
  std::vector<AnchorStatistics> stats_at_last_diagnostics_;
  ros::WallTime last_diagnostics_wall_;
  double nis_sum_ = 0.0;
  std::uint64_t nis_count_ = 0;
  std::deque<geometry_msgs::Point> trail_;
  std::vector<RangeInput> ranges_;  // per-message scratch, reused
  ros::WallTime last_markers_wall_;
  std::uint64_t divergences_reported_ = 0;
  std::vector<double> callback_us_;  // range-callback durations since the last report (us)
  // Frames (under mutex_).
  bool tag_offset_resolved_ = false;  // given by tag_offset, found in tf, or not needed
  ros::WallTime last_tag_lookup_wall_;
  std::string odom_problem_;          // why odom -> base was not usable for the last estimate ("" = fine)
  std::uint64_t odom_at_stamp_ = 0, odom_latest_used_ = 0, odom_missing_ = 0;
  bool warned_arm_ignored_ = false;
  bool heading_known_ = false, lever_arm_applied_ = false;
  std::uint64_t ranges_outside_limits_ = 0;  // sensor_msgs/Range outside [min_range, max_range]
};
}  // namespace uwb_novelty_ekf
