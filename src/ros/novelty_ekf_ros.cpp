#include "uwb_novelty_ekf/ros/novelty_ekf_ros.h"

#include "uwb_novelty_ekf/NoveltyScores.h"
#include "uwb_novelty_ekf/errors.h"
#include "uwb_novelty_ekf/ros/estimate_messages.h"
#include "uwb_novelty_ekf/ros/markers.h"
#include "uwb_novelty_ekf/ros/parameters.h"

#include <Eigen/Eigenvalues>
#include <opencv2/core/utility.hpp>
#include <geometry_msgs/TransformStamped.h>
#include <geometry_msgs/TwistWithCovarianceStamped.h>
#include <nav_msgs/Odometry.h>
#include <tf2/LinearMath/Quaternion.h>
#include <tf2/LinearMath/Transform.h>
#include <tf2/utils.h>
#include <tf2_geometry_msgs/tf2_geometry_msgs.h>
#include <visualization_msgs/MarkerArray.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

namespace uwb_novelty_ekf
{
namespace
{
constexpr double kMarkerPeriod = 0.05;  // s: markers at most at 20 Hz

}  // namespace

NoveltyEkfRos::NoveltyEkfRos(ros::NodeHandle nh, ros::NodeHandle private_nh)
  : nh_(nh), pnh_(private_nh),
    // Named after the nodelet, not the process: several nodelets share one manager.
    diagnostics_(nh, private_nh, private_nh.getNamespace())
{
  readConfiguration();
  buildPipeline();
  odom_pub_ = nh_.advertise<nav_msgs::Odometry>("uwb/odometry", 10);
  pose_pub_ = nh_.advertise<geometry_msgs::PoseWithCovarianceStamped>("uwb/pose", 10);
  velocity_pub_ = nh_.advertise<geometry_msgs::TwistWithCovarianceStamped>("uwb/velocity", 10);
  novelty_pub_ = nh_.advertise<NoveltyScores>("uwb/novelty", 10);
  markers_pub_ = nh_.advertise<visualization_msgs::MarkerArray>("uwb/novelty_markers", 2);
  startReconfigure();
  startDiagnostics();
  silence_timer_ = nh_.createTimer(ros::Duration(0.1), [this](const ros::TimerEvent&) { onSilenceTimer(); });
  // 1 s of a 1 kHz driver: bursts are buffered, not dropped.
  if (config_.node.input_type == "range")
    ranges_sub_ = nh_.subscribe("uwb/range", 1000, &NoveltyEkfRos::onRange, this, ros::TransportHints().tcpNoDelay());
  else
    ranges_sub_ = nh_.subscribe("uwb/ranges", 1000, &NoveltyEkfRos::onRanges, this, ros::TransportHints().tcpNoDelay());
  initial_pose_sub_ = nh_.subscribe("initialpose", 1, &NoveltyEkfRos::onInitialPose, this);
  if (usesOdometryTopic())
    odom_sub_ = nh_.subscribe("odom", 1000, &NoveltyEkfRos::onOdometry, this, ros::TransportHints().tcpNoDelay());
  const std::string odometry_input = usesOdometryTopic() ? " on " + odom_sub_.getTopic() : "";
  ROS_INFO("uwb_novelty_ekf: %zu anchors, mode %s, model %s, input %s, motion model %s%s, tf %s -> %s",
           config_.anchors.size(), toString(pipeline_->params().mode),
           pipeline_->hasModel() ? config_.model.c_str() : "(none)", ranges_sub_.getTopic().c_str(),
           toString(config_.params.motion_model), odometry_input.c_str(), config_.world_frame.c_str(),
           (config_.odom_frame.empty() ? config_.base_frame : config_.odom_frame).c_str());
}

void NoveltyEkfRos::readConfiguration()
{
  try
  {
    config_ = readParameters(pnh_);
  }
  catch (const ConfigError& e)
  {
    ROS_FATAL("uwb_novelty_ekf: invalid configuration, not starting: %s", e.what());
    throw std::runtime_error(e.what());
  }
  tf_listener_ = std::make_unique<tf2_ros::TransformListener>(tf_buffer_, nh_);
  if (config_.node.anchors_from_tf)
    for (Anchor& a : config_.anchors)
    {
      try
      {
        const auto t = tf_buffer_.lookupTransform(config_.world_frame, a.id, ros::Time(0), ros::Duration(5.0));
        a.position = Eigen::Vector3d(t.transform.translation.x, t.transform.translation.y, t.transform.translation.z);
      }
      catch (const tf2::TransformException& e)
      {
        ROS_FATAL("uwb_novelty_ekf: anchors_from_tf: no transform %s -> %s (%s), not starting",
                  config_.world_frame.c_str(), a.id.c_str(), e.what());
        throw std::runtime_error(e.what());
      }
    }
  if (config_.node.opencv_threads >= 0)
  {
    // Process-wide: every nodelet of this manager that uses OpenCV gets it too.
    cv::setNumThreads(config_.node.opencv_threads);
    ROS_INFO("uwb_novelty_ekf: OpenCV threads set to %d for the whole process (opencv_threads)",
             config_.node.opencv_threads);
  }
  // An explicit tag_offset wins; otherwise the ranges' frame is looked up in tf.
  tag_offset_resolved_ = config_.explicit_keys.count("tag_offset") > 0;
  if (config_.odom_frame.empty() && config_.base.tag_offset.squaredNorm() > 0.0)
    ROS_WARN("uwb_novelty_ekf: tag_offset is ignored without odom_frame: the ranges give no heading to turn it with");
}

void NoveltyEkfRos::buildPipeline()
{
  const FilterMode configured_mode = config_.params.mode;
  try
  {
    AssembledPipeline assembled = assemblePipeline(
        config_, config_.node.require_model ? ModelErrorPolicy::kRefuse : ModelErrorPolicy::kRunStatic);
    config_ = assembled.config;
    model_error_ = assembled.model_error;
    pipeline_ = std::make_unique<NoveltyPipeline>(std::move(assembled.pipeline));
    std::string applied;
    for (const std::string& key : assembled.calibrated)
      applied += (applied.empty() ? "" : ", ") + key;
    if (!applied.empty())
      ROS_INFO("uwb_novelty_ekf: site calibration from the model's sidecar: %s", applied.c_str());
  }
  catch (const ModelError& e)
  {
    ROS_FATAL("uwb_novelty_ekf: %s; require_model is true, not starting", e.what());
    throw std::runtime_error(e.what());
  }
  catch (const std::exception& e)
  {
    ROS_FATAL("uwb_novelty_ekf: %s, not starting", e.what());
    throw std::runtime_error(e.what());
  }
  if (!model_error_.empty() && configured_mode != FilterMode::kStatic)
  {
    ROS_ERROR("uwb_novelty_ekf: %s; running in static mode", model_error_.c_str());
    pnh_.setParam("mode", "static");  // what dynamic_reconfigure starts from
  }
  statistics_ = std::make_unique<NodeDiagnostics>(config_, *pipeline_);
}

void NoveltyEkfRos::startReconfigure()
{
  reconfigure_ = std::make_unique<dynamic_reconfigure::Server<NoveltyEkfConfig>>(reconfigure_mutex_, pnh_);
  // The .cfg has no ranges, so the server clamps nothing; the ranges it publishes are the
  // core's bounds, and onReconfigure refuses what is outside them.
  reconfigure_->setConfigMin(reconfigureBound(false));
  reconfigure_->setConfigMax(reconfigureBound(true));
  // The server starts from the parameter server or the .cfg defaults; the values in force
  // (the site calibration included) must be what it reports and what its first callback gets.
  NoveltyEkfConfig in_force;
  toReconfigure(pipeline_->params(), in_force);
  reconfigure_->updateConfig(in_force);
  reconfigure_->setCallback([this](NoveltyEkfConfig& cfg, uint32_t level) { onReconfigure(cfg, level); });
}

void NoveltyEkfRos::startDiagnostics()
{
  diagnostics_.setHardwareID("uwb:" + config_.world_frame);
  diagnostics_.add("filter", this, &NoveltyEkfRos::diagnoseFilter);
  for (std::size_t i = 0; i < config_.anchors.size(); ++i)
    diagnostics_.add("anchor " + config_.anchors[i].id,
                     [this, i](diagnostic_updater::DiagnosticStatusWrapper& s) { diagnoseAnchor(i, s); });
  // At the updater's period (~diagnostic_period, which diagnostic_updater reads itself).
  // update() would wait a full period after each report and so skip timer ticks that
  // come a little early: force_update() on the timer reports at exactly that period.
  diagnostics_timer_ = nh_.createTimer(ros::Duration(diagnostics_.getPeriod()),
                                       [this](const ros::TimerEvent&) { diagnostics_.force_update(); });
}

void NoveltyEkfRos::onRanges(const UwbRanges::ConstPtr& msg)
{
  std::lock_guard<std::mutex> lock(mutex_);
  ranges_.resize(msg->ranges.size());
  for (std::size_t i = 0; i < ranges_.size(); ++i)
  {
    ranges_[i].anchor_id = msg->ranges[i].anchor_id;
    ranges_[i].range = msg->ranges[i].range;
  }
  resolveTagOffset(msg->header.frame_id);
  acceptRanges(msg->header);
}

void NoveltyEkfRos::acceptRanges(const std_msgs::Header& header)
{
  if (!usesOdometryTopic())
  {
    processRanges(header);
    return;
  }
  waiting_.push_back({header, ranges_, ros::WallTime::now()});
  processWaitingRanges();
}

void NoveltyEkfRos::onOdometry(const nav_msgs::Odometry::ConstPtr& msg)
{
  std::lock_guard<std::mutex> lock(mutex_);
  const double stamp = msg->header.stamp.toSec();
  if (stamp < odom_track_.lastStamp())
    odom_track_.clear();  // a looping bag or a restarted robot: its odometry starts over
  odom_track_.add(stamp, Pose2D{msg->pose.pose.position.x, msg->pose.pose.position.y,
                                tf2::getYaw(msg->pose.pose.orientation)});
  processWaitingRanges();
}

void NoveltyEkfRos::processWaitingRanges()
{
  // In stamp order: a message waits for the odometry past its stamp (interpolated there),
  // or until odom_max_age has passed (the latest odometry, or none: counted, and the
  // filter predicts with constant velocity).
  const ros::WallTime now = ros::WallTime::now();
  while (!waiting_.empty())
  {
    WaitingRanges& w = waiting_.front();
    if (odom_track_.lastStamp() < w.header.stamp.toSec() && (now - w.arrived).toSec() <= config_.node.odom_max_age)
      return;
    ranges_.swap(w.ranges);
    const std_msgs::Header header = w.header;
    waiting_.pop_front();
    processRanges(header);
  }
  // Keep what interpolation at the next stamps can need.
  if (!odom_track_.empty())
    odom_track_.dropBefore(odom_track_.lastStamp() - std::max(2.0 * config_.node.odom_max_age, 1.0));
}

void NoveltyEkfRos::onRange(const sensor_msgs::Range::ConstPtr& msg)
{
  std::lock_guard<std::mutex> lock(mutex_);
  ranges_.resize(1);
  ranges_[0].anchor_id = msg->header.frame_id;  // one range per message, the anchor as its frame
  ranges_[0].range = msg->range;
  // sensor_msgs/Range: a value outside [min_range, max_range] is not a measurement.
  if (!(msg->range >= msg->min_range && msg->range <= msg->max_range))
  {
    const auto count = statistics_->recordRangeOutsideLimits();
    ROS_WARN_THROTTLE(5.0, "uwb_novelty_ekf: sensor_msgs/Range from '%s' outside [min_range, max_range] (%.3f not in "
                      "[%.3f, %.3f]): not used (%llu so far)", msg->header.frame_id.c_str(), msg->range,
                      msg->min_range, msg->max_range, static_cast<unsigned long long>(count));
    ranges_[0].range = std::numeric_limits<double>::quiet_NaN();
  }
  std_msgs::Header header = msg->header;
  header.frame_id.clear();  // the anchor's frame, not the tag's
  acceptRanges(header);
}

void NoveltyEkfRos::processRanges(const std_msgs::Header& header)
{
  const ros::WallTime start = ros::WallTime::now();
  const PipelineOutput& out = pipeline_->process(header.stamp.toSec(), ranges_, odometryAt(header.stamp));
  if (out.reset_by_time_jump)
  {
    // A looping bag or a restarted clock: forget tf history from the "future" too.
    ROS_WARN("uwb_novelty_ekf: time jumped back by more than %.1f s: filter reset", pipeline_->params().time_jump_reset);
    tf_buffer_.clear();
    trail_.clear();
  }
  frames_.motion = out.motion;
  const std::uint64_t missing = pipeline_->counters().odometry_missing;
  if (missing > odometry_missing_seen_)
    ROS_WARN_THROTTLE(5.0, "uwb_novelty_ekf: no odometry on %s for the ranges' stamp: predicting with constant "
                      "velocity (%llu epochs so far)", odom_sub_.getTopic().c_str(),
                      static_cast<unsigned long long>(missing));
  frames_.odometry_missing = missing > odometry_missing_seen_;
  odometry_missing_seen_ = missing;
  statistics_->recordMessage(out, start, header.stamp);
  publish(header, out);
  statistics_->recordCallback(start);
}

void NoveltyEkfRos::onSilenceTimer()
{
  std::lock_guard<std::mutex> lock(mutex_);
  if (usesOdometryTopic())
    processWaitingRanges();  // those whose odometry is late
  if (!statistics_->anyMessage() || statistics_->secondsSinceLastMessage() < config_.node.input_timeout)
    return;
  // Keep publishing the prediction, with its growing covariance, while the ranges are
  // silent, but only when ROS time and the ranges' stamps agree (not for a bag played
  // without simulated time, whose stamps are far from now).
  const ros::Time now = ros::Time::now();
  const double ahead = (now - statistics_->lastRangeStamp()).toSec();
  if (ahead <= 0.0 || ahead > 10.0 * config_.node.input_error_timeout)
    return;
  const PipelineOutput& out = pipeline_->predictTo(now.toSec(), odometryAt(now));
  if (out.outcome != MessageOutcome::kUpdated)
    return;
  publishEstimate(now, out);
}

void NoveltyEkfRos::publish(const std_msgs::Header& header, const PipelineOutput& out)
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
  if (!out.initialised)
    return;
  publishEstimate(header.stamp, out);
}

void NoveltyEkfRos::resolveTagOffset(const std::string& tag_frame)
{
  if (tag_offset_resolved_)
    return;
  if (tag_frame.empty() || tag_frame == config_.base_frame)
  {
    tag_offset_resolved_ = true;  // the ranges are measured at the base
    return;
  }
  const ros::WallTime now = ros::WallTime::now();
  if ((now - last_tag_lookup_wall_).toSec() < 1.0)  // a missing frame costs an exception: once a second
    return;
  last_tag_lookup_wall_ = now;
  try
  {
    const auto t = tf_buffer_.lookupTransform(config_.base_frame, tag_frame, ros::Time(0));
    const Eigen::Vector2d offset(t.transform.translation.x, t.transform.translation.y);
    pipeline_->setTagOffset(offset);
    tag_offset_resolved_ = true;
    ROS_INFO("uwb_novelty_ekf: tag offset from tf %s -> %s: (%.3f, %.3f) m", config_.base_frame.c_str(),
             tag_frame.c_str(), offset.x(), offset.y());
  }
  catch (const tf2::TransformException& e)
  {
    ROS_WARN_THROTTLE(30.0, "uwb_novelty_ekf: the ranges' frame '%s' has no tf from %s (%s): the tag is taken to be "
                      "at the base until it has; set tag_offset (e.g. [0, 0]) to say where it is",
                      tag_frame.c_str(), config_.base_frame.c_str(), e.what());
  }
}

std::optional<OdometryPose> NoveltyEkfRos::odometryAt(const ros::Time& stamp)
{
  if (usesOdometryTopic())
  {
    const auto pose = odom_track_.at(stamp.toSec(), config_.node.odom_max_age);
    if (!pose)
    {
      ++frames_.odom_missing;
      return std::nullopt;
    }
    ++(pose->second == stamp.toSec() ? frames_.odom_at_stamp : frames_.odom_latest_used);
    return OdometryPose{pose->first, pose->second};
  }
  if (config_.odom_frame.empty())
    return std::nullopt;
  double odom_stamp = stamp.toSec();
  const std::optional<Pose2D> pose = lookupOdom(stamp, odom_stamp);
  return pose ? std::optional<OdometryPose>(OdometryPose{*pose, odom_stamp}) : std::nullopt;
}

std::optional<Pose2D> NoveltyEkfRos::lookupOdom(const ros::Time& stamp, double& odom_stamp)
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
      ++frames_.odom_at_stamp;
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
        ++frames_.odom_latest_used;
      }
    }
  }
  catch (const tf2::TransformException& e)
  {
    why = e.what();
  }
  if (!why.empty() || t.header.frame_id.empty())
  {
    ++frames_.odom_missing;
    frames_.problem = "no " + odom + " -> " + base + " transform at the ranges' stamp (" + why + "): tf not published";
    ROS_WARN_THROTTLE(5.0, "uwb_novelty_ekf: %s (%llu estimates so far; set odom_frame to \"\" for a robot "
                      "without odometry)", frames_.problem.c_str(), static_cast<unsigned long long>(frames_.odom_missing));
    return std::nullopt;
  }
  frames_.problem.clear();
  odom_stamp = t.header.stamp.toSec();
  return Pose2D{t.transform.translation.x, t.transform.translation.y, tf2::getYaw(t.transform.rotation)};
}

void NoveltyEkfRos::publishEstimate(const ros::Time& stamp, const PipelineOutput& out)
{
  const BaseEstimate& base = out.base;
  frames_.heading_known = base.heading_known;
  frames_.lever_arm_applied = base.lever_arm_applied;
  const BaseFrameParams& base_params = pipeline_->baseFrameParams();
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
    markers_pub_.publish(buildNoveltyMarkers({header, pipeline_->anchors(), pipeline_->anchorStatistics(), out, base,
                                              pipeline_->params().mapping, pipeline_->params().ekf.tag_height,
                                              config_.node.anchor_timeout, trail_}));
  }
  if (config_.node.publish_tf)
    if (const auto t = estimateTransform(header, config_.odom_frame, config_.base_frame, base))
      tf_broadcaster_.sendTransform(*t);
}

void NoveltyEkfRos::onInitialPose(const geometry_msgs::PoseWithCovarianceStamped::ConstPtr& msg)
{
  if (msg->header.frame_id != config_.world_frame)
  {
    ROS_WARN("uwb_novelty_ekf: initialpose in frame '%s' ignored: expected '%s'", msg->header.frame_id.c_str(),
             config_.world_frame.c_str());
    return;
  }
  Eigen::Matrix2d cov;
  cov << msg->pose.covariance[0], msg->pose.covariance[1], msg->pose.covariance[6], msg->pose.covariance[7];
  std::lock_guard<std::mutex> lock(mutex_);
  try
  {
    // The pose is the base's (rviz: where the robot is, which way it faces); the filter's
    // state is the tag's, the lever arm ahead of it along that heading.
    const Eigen::Vector2d base(msg->pose.pose.position.x, msg->pose.pose.position.y);
    const double yaw = tf2::getYaw(msg->pose.pose.orientation);
    const Eigen::Vector2d tag =
        base + rotate(std::isfinite(yaw) ? yaw : 0.0, pipeline_->baseFrameParams().tag_offset);
    pipeline_->resetToPose(msg->header.stamp.toSec(), tag, cov);
    ROS_INFO("uwb_novelty_ekf: reset to (%.2f, %.2f)", base.x(), base.y());
  }
  catch (const ConfigError& e)
  {
    ROS_WARN("uwb_novelty_ekf: initialpose ignored: %s", e.what());
  }
}

void NoveltyEkfRos::onReconfigure(NoveltyEkfConfig& cfg, uint32_t /*level*/)
{
  std::lock_guard<std::mutex> lock(mutex_);
  try
  {
    // The server clamps nothing (the .cfg has no ranges): out-of-range values reach the
    // core's validation, which refuses the whole request with a message.
    pipeline_->setParams(fromReconfigure(cfg, pipeline_->params()));
  }
  catch (const ConfigError& e)
  {
    ROS_ERROR("uwb_novelty_ekf: reconfiguration refused, nothing changed: %s", e.what());
  }
  // Report back what is in force (unchanged where the request was refused).
  toReconfigure(pipeline_->params(), cfg);
}

void NoveltyEkfRos::diagnoseFilter(diagnostic_updater::DiagnosticStatusWrapper& stat)
{
  std::lock_guard<std::mutex> lock(mutex_);
  statistics_->reportFilter(stat, model_error_, frames_);
}

void NoveltyEkfRos::diagnoseAnchor(std::size_t anchor, diagnostic_updater::DiagnosticStatusWrapper& stat)
{
  std::lock_guard<std::mutex> lock(mutex_);
  statistics_->reportAnchor(anchor, stat);
}
}  // namespace uwb_novelty_ekf
