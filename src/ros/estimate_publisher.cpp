#include "uwb_novelty_ekf/ros/estimate_publisher.h"

#include "uwb_novelty_ekf/NoveltyScores.h"
#include "uwb_novelty_ekf/ros/error_estimates.h"
#include "uwb_novelty_ekf/ros/estimate_messages.h"
#include "uwb_novelty_ekf/ros/markers.h"

#include <geometry_msgs/PoseWithCovarianceStamped.h>
#include <geometry_msgs/TwistWithCovarianceStamped.h>
#include <nav_msgs/Odometry.h>
#include <visualization_msgs/MarkerArray.h>

namespace uwb_novelty_ekf
{
namespace
{
constexpr double kMarkerPeriod = 0.05;  // s: markers at most at 20 Hz
}  // namespace

EstimatePublisher::EstimatePublisher(ros::NodeHandle& nh, const Config& config, const NoveltyPipeline& pipeline)
  : config_(config), pipeline_(pipeline)
{
  odom_pub_ = nh.advertise<nav_msgs::Odometry>("uwb/odometry", kMessageQueue);
  pose_pub_ = nh.advertise<geometry_msgs::PoseWithCovarianceStamped>("uwb/pose", kMessageQueue);
  velocity_pub_ = nh.advertise<geometry_msgs::TwistWithCovarianceStamped>("uwb/velocity", kMessageQueue);
  novelty_pub_ = nh.advertise<NoveltyScores>("uwb/novelty", kMessageQueue);
  markers_pub_ = nh.advertise<visualization_msgs::MarkerArray>("uwb/novelty_markers", 2);  // rviz wants the latest
  // Advertised always (a reconfigure or a model's calibration may switch error states on
  // later), published only while the output carries one.
  errors_pub_ = nh.advertise<ErrorEstimates>("uwb/error_estimates", kMessageQueue);
}

void EstimatePublisher::publish(const std_msgs::Header& header, const PipelineOutput& out, FrameStatus& frames)
{
  NoveltyScores scores;
  scores.header = header;
  for (const RangeOutcome& r : out.ranges)
  {
    scores.anchor_ids.push_back(r.anchor_id);
    scores.ranges.push_back(r.range);
    scores.reconstructed.push_back(r.reconstructed);
    scores.scores.push_back(r.score);
    scores.variances.push_back(r.variance);
    scores.biases.push_back(r.bias);
    scores.used.push_back(r.used);
  }
  novelty_pub_.publish(scores);
  if (!out.initialised || (out.outcome != MessageOutcome::kUpdated && out.outcome != MessageOutcome::kInitialised))
    return;
  publishEstimate(header.stamp, out, frames);
}

void EstimatePublisher::publishEstimate(const ros::Time& stamp, const PipelineOutput& out, FrameStatus& frames)
{
  const BaseEstimate& base = out.base;
  frames.heading_known = base.heading_known;
  frames.lever_arm_applied = base.lever_arm_applied;
  const BaseFrameParams& base_params = pipeline_.baseFrameParams();
  if (!base.heading_known && base_params.tag_offset.squaredNorm() > 0.0 && !warned_arm_ignored_)
  {
    warned_arm_ignored_ = true;
    ROS_WARN("uwb_novelty_ekf: the tag's lever arm is ignored until the heading is known (odometry and about %.1f m "
             "of path); the estimate is the tag's position until then", base_params.alignment_min_spread);
  }

  std_msgs::Header header;
  header.stamp = stamp;
  header.frame_id = config_.world_frame;
  const nav_msgs::Odometry odom = odometryMessage(header, config_.base_frame, base);
  odom_pub_.publish(odom);
  geometry_msgs::PoseWithCovarianceStamped pose;
  pose.header = header;
  pose.pose = odom.pose;
  pose_pub_.publish(pose);
  velocity_pub_.publish(worldVelocityMessage(header, base));
  if (hasErrorStates(out) && errors_pub_.getNumSubscribers() > 0)
    errors_pub_.publish(errorEstimatesMessage(header, pipeline_.anchors(), out));

  if (config_.node.trail_length > 0)
  {
    trail_.push_back(point(base.position.x(), base.position.y(), 0.02));
    while (static_cast<int>(trail_.size()) > config_.node.trail_length)
      trail_.pop_front();
  }
  const ros::WallTime now = ros::WallTime::now();
  if (markers_pub_.getNumSubscribers() > 0 && (now - last_markers_wall_).toSec() >= kMarkerPeriod)
  {
    last_markers_wall_ = now;
    markers_pub_.publish(buildNoveltyMarkers({header, pipeline_.anchors(), pipeline_.anchorStatistics(), out, base,
                                              pipeline_.params().mapping, pipeline_.params().ekf.tag_height,
                                              config_.node.anchor_timeout, trail_}));
  }
  if (config_.node.publish_tf && stamp > last_tf_stamp_)
    if (const auto t = estimateTransform(header, config_.odom_frame, config_.base_frame, base))
    {
      tf_broadcaster_.sendTransform(*t);
      last_tf_stamp_ = stamp;
    }
}
}  // namespace uwb_novelty_ekf
