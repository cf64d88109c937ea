// The ROS layer over the core pipeline: parameters, topics, tf, rviz markers, diagnostics
// and dynamic_reconfigure. The nodelet and the standalone node only construct this class.
#pragma once

#include "uwb_novelty_ekf/NoveltyEkfConfig.h"
#include "uwb_novelty_ekf/UwbRanges.h"
#include "uwb_novelty_ekf/config_file.h"
#include "uwb_novelty_ekf/pipeline.h"

#include <diagnostic_updater/diagnostic_updater.h>
#include <dynamic_reconfigure/server.h>
#include <geometry_msgs/PoseWithCovarianceStamped.h>
#include <ros/ros.h>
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
class NoveltyEkfRos
{
public:
  NoveltyEkfRos(ros::NodeHandle nh, ros::NodeHandle private_nh);

private:
  void onRanges(const UwbRanges::ConstPtr& msg);
  void onInitialPose(const geometry_msgs::PoseWithCovarianceStamped::ConstPtr& msg);
  static void reportParams(NoveltyEkfConfig& cfg, const PipelineParams& now);
  void onReconfigure(NoveltyEkfConfig& cfg, uint32_t level);
  void onSilenceTimer();
  void publish(const std_msgs::Header& header, const PipelineOutput& out);
  void publishEstimate(const std_msgs::Header& header, const PipelineOutput& out);  // odometry, pose, tf
  void publishMarkers(const std_msgs::Header& header, const PipelineOutput& out);
  void diagnoseFilter(diagnostic_updater::DiagnosticStatusWrapper& stat);
  void diagnoseAnchor(std::size_t anchor, diagnostic_updater::DiagnosticStatusWrapper& stat);

  ros::NodeHandle nh_, pnh_;
  Config config_;
  std::string model_error_;  // why the configured model is not in use ("" = fine)
  std::unique_ptr<NoveltyPipeline> pipeline_;
  mutable std::mutex mutex_;  // pipeline, statistics, reconfiguration

  ros::Subscriber ranges_sub_, initial_pose_sub_;
  ros::Publisher odom_pub_, pose_pub_, novelty_pub_, markers_pub_;
  tf2_ros::Buffer tf_buffer_;
  std::unique_ptr<tf2_ros::TransformListener> tf_listener_;
  tf2_ros::TransformBroadcaster tf_broadcaster_;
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
};
}  // namespace uwb_novelty_ekf
