// The nodelet's output side: per message the NoveltyScores, and per estimate the odometry,
// pose and velocity messages, the error states' estimates (only while the configuration
// models one), the rviz markers (at most 20 Hz, only with subscribers), the trail and tf.
// Built from the pure functions of estimate_messages.h, error_estimates.h and markers.h.
#pragma once

#include "uwb_novelty_ekf/configuration/config_file.h"
#include "uwb_novelty_ekf/pipeline/pipeline.h"
#include "uwb_novelty_ekf/ros/diagnostics.h"

#include <geometry_msgs/Point.h>
#include <ros/ros.h>
#include <std_msgs/Header.h>
#include <tf2_ros/transform_broadcaster.h>

#include <cstdint>
#include <deque>

namespace uwb_novelty_ekf
{
/// Messages of one topic held for a subscriber that falls behind before the oldest are
/// dropped, in and out: 1 s of a 1 kHz driver. Every range message gives NoveltyScores and
/// usually an estimate, so the outputs burst as the input does; with roscpp's usual 10 a
/// few tens of ms without the network thread (a loaded machine) lost estimates.
constexpr std::uint32_t kMessageQueue = 1000;

class EstimatePublisher
{
public:
  /// Advertises the topics on `nh`. Keeps references to `config` and `pipeline`: they
  /// outlive it (members of the same NoveltyEkfRos).
  EstimatePublisher(ros::NodeHandle& nh, const Config& config, const NoveltyPipeline& pipeline);

  /// What the pipeline made of one message: its NoveltyScores, and the estimate when the
  /// message updated or initialised the filter (not for a stale or empty one: its stamp is
  /// not the estimate's).
  void publish(const std_msgs::Header& header, const PipelineOutput& out, FrameStatus& frames);
  /// The estimate at `stamp` (a message's, or the silence timer's prediction). tf only when
  /// its stamp advances: listeners refuse a repeated or older one (TF_REPEATED_DATA,
  /// TF_OLD_DATA), as when a driver stamps a cycle's anchors alike or the clock is frozen.
  void publishEstimate(const ros::Time& stamp, const PipelineOutput& out, FrameStatus& frames);
  /// A time jump back: the trail is of another run, and tf starts over from the new stamps.
  void startOver()
  {
    trail_.clear();
    last_tf_stamp_ = ros::Time();
  }

private:
  const Config& config_;
  const NoveltyPipeline& pipeline_;
  ros::Publisher odom_pub_, pose_pub_, velocity_pub_, novelty_pub_, markers_pub_, errors_pub_;
  tf2_ros::TransformBroadcaster tf_broadcaster_;
  std::deque<geometry_msgs::Point> trail_;
  ros::WallTime last_markers_wall_;
  ros::Time last_tf_stamp_;
  bool warned_arm_ignored_ = false;
};
}  // namespace uwb_novelty_ekf
