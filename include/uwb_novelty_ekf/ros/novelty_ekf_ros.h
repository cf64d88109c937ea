// The ROS layer over the core pipeline: parameters, topics, tf, rviz markers, diagnostics
// and dynamic_reconfigure. The nodelet and the standalone node only construct this class.
#pragma once

#include "uwb_novelty_ekf/NoveltyEkfConfig.h"
#include "uwb_novelty_ekf/UwbRanges.h"
#include "uwb_novelty_ekf/configuration/config_file.h"
#include "uwb_novelty_ekf/geometry/base_frame.h"
#include "uwb_novelty_ekf/pipeline/pipeline.h"
#include "uwb_novelty_ekf/ros/diagnostics.h"
#include "uwb_novelty_ekf/ros/estimate_publisher.h"
#include "uwb_novelty_ekf/ros/range_stream.h"
#include "uwb_novelty_ekf/ros/robot_frames.h"

#include <diagnostic_updater/diagnostic_updater.h>
#include <dynamic_reconfigure/server.h>
#include <geometry_msgs/PoseWithCovarianceStamped.h>
#include <nav_msgs/Odometry.h>
#include <ros/ros.h>
#include <sensor_msgs/Range.h>
#include <std_srvs/Trigger.h>
#include <tf2_ros/buffer.h>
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
/// heading (the pipeline's BaseFrameEstimator), the lever arm is taken off, and the tf
/// published is world -> odom. With odom_frame empty (a robot without odometry): world ->
/// base, no heading, the lever arm ignored.
///
/// With motion_model odometry the robot's odometry comes from the `odom` topic instead
/// (nav_msgs/Odometry, its pose: odom -> base): each range message waits (at most
/// odom_max_age) for the odometry that covers its stamp and is processed in stamp order
/// with the odometry interpolated there, as replay_bag does from a bag, so that both give
/// the same estimates.
///
/// A new model is swapped in live by the `~reload_model` service (std_srvs/Trigger; it
/// reads `~model`) or a reconfigure of `model`: loaded and checked outside the lock (the
/// ranges keep flowing), then swapped between two messages with its sidecar's calibration
/// (prepareModelSwap), the filter's state kept; on any failure the running model stays and
/// the reason is the answer (and an ERROR).
class NoveltyEkfRos
{
public:
  NoveltyEkfRos(ros::NodeHandle nh, ros::NodeHandle private_nh);
  /// Stops the subscribers and timers first (a callback running in another thread of the
  /// manager finishes), then the rest goes.
  ~NoveltyEkfRos();

private:
  // Start-up, in this order; each logs one FATAL and throws when it cannot go on.
  void readConfiguration();  // parameters, anchors from tf, OpenCV threads
  void buildPipeline();      // assemblePipeline: require_model refuses, else static on a model error
  void startReconfigure();
  void startDiagnostics();

  void onRanges(const UwbRanges::ConstPtr& msg);
  void onRange(const sensor_msgs::Range::ConstPtr& msg);  // input_type: range
  void onOdometry(const nav_msgs::Odometry::ConstPtr& msg);  // motion_model odometry
  void onInitialPose(const geometry_msgs::PoseWithCovarianceStamped::ConstPtr& msg);
  void onReconfigure(NoveltyEkfConfig& cfg, uint32_t level);
  bool onReloadModel(std_srvs::Trigger::Request& request, std_srvs::Trigger::Response& response);
  /// Loads, checks and swaps in the model the user asked for (`requested`, a path by
  /// resolveModelPath's rules); "" when it is in force, else why not (the running model
  /// kept). A swap in force is the user's setting from then on: recorded as such, so that
  /// the next start (a respawn) runs it and its sidecar, not the model of this start.
  /// Under reconfigure_mutex_.
  std::string swapModel(const std::string& requested);
  /// The values in force as the reconfigure server shows them (the parameters, the model).
  NoveltyEkfConfig reconfigureInForce() const;
  void onSilenceTimer();
  /// One message, in stamp order (RangeStream), through the pipeline; its outputs published.
  void processRanges(const std_msgs::Header& header, const std::vector<RangeInput>& ranges);
  /// What this node writes into its private namespace (the reconfigure server writes every
  /// key; a model error writes mode static), recorded so that the next start (a respawn)
  /// does not read it as the user's setting (readParameters).
  void recordWrittenParameters(const NoveltyEkfConfig& cfg);
  bool usesOdometryTopic() const { return config_.params.motion_model == MotionModel::kOdometry; }

  ros::NodeHandle nh_, pnh_;
  Config config_;
  Config user_config_;       // as read, before any model's calibration: a new model's starts from it
  XmlRpc::XmlRpcValue user_settings_;  // the user's parameters, as recordUserSettings keeps them for the next start
  std::string model_error_;  // why the configured model is not in use ("" = fine)
  std::unique_ptr<NoveltyPipeline> pipeline_;
  mutable std::mutex mutex_;  // pipeline, statistics, reconfiguration

  ros::Subscriber ranges_sub_, initial_pose_sub_, odom_sub_;
  ros::ServiceServer reload_service_;
  tf2_ros::Buffer tf_buffer_;
  std::unique_ptr<tf2_ros::TransformListener> tf_listener_;
  std::unique_ptr<RobotFrames> robot_frames_;      // odometry and the tag's offset from the robot
  std::unique_ptr<EstimatePublisher> publisher_;  // the outputs
  boost::recursive_mutex reconfigure_mutex_;  // the server's, so that updateConfig() cannot deadlock
  std::unique_ptr<dynamic_reconfigure::Server<NoveltyEkfConfig>> reconfigure_;
  diagnostic_updater::Updater diagnostics_;
  ros::Timer diagnostics_timer_, silence_timer_;

  // Under mutex_.
  std::unique_ptr<NodeDiagnostics> statistics_;  // what the diagnostics report
  FrameStatus frames_;                           // the frames of the last estimate
  std::vector<RangeInput> ranges_;  // per-message scratch, reused
  StreamStatus stream_status_;           // what was refused of the input
  std::unique_ptr<RangeStream> stream_;  // the input in stamp order, to processRanges
  std::uint64_t odometry_missing_seen_ = 0;  // PipelineCounters::odometry_missing at the last message
};
}  // namespace uwb_novelty_ekf
