#include "uwb_novelty_ekf/ros/novelty_ekf_ros.h"

#include "uwb_novelty_ekf/NoveltyScores.h"
#include "uwb_novelty_ekf/errors.h"
#include "uwb_novelty_ekf/ros/parameters.h"

#include <Eigen/Eigenvalues>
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
// Variance reported for what the filter does not estimate (z, roll, pitch, yaw).
constexpr double kUnobservedVariance = 1e6;
// 95 % of a 2-dof Gaussian lies inside sqrt(5.991) sigma.
constexpr double kEllipseSigmas = 2.4477;
constexpr double kMarkerPeriod = 0.05;  // s: markers at most at 20 Hz

/// green (nominal) -> yellow -> red (saturated) over [score_nominal, score_saturation];
/// grey when there is no score (static mode, rejected range).
std_msgs::ColorRGBA scoreColour(double score, const NoveltyMappingParams& m, float alpha = 1.0f)
{
  std_msgs::ColorRGBA c;
  c.a = alpha;
  if (!std::isfinite(score))
  {
    c.r = c.g = c.b = 0.6f;
    return c;
  }
  const double t = std::clamp((score - m.score_nominal) / (m.score_saturation - m.score_nominal), 0.0, 1.0);
  c.r = static_cast<float>(std::min(1.0, 2.0 * t));
  c.g = static_cast<float>(std::min(1.0, 2.0 * (1.0 - t)));
  c.b = 0.0f;
  return c;
}

geometry_msgs::Point point(double x, double y, double z)
{
  geometry_msgs::Point p;
  p.x = x;
  p.y = y;
  p.z = z;
  return p;
}
}  // namespace

NoveltyEkfRos::NoveltyEkfRos(ros::NodeHandle nh, ros::NodeHandle private_nh)
  : nh_(nh), pnh_(private_nh),
    // Named after the nodelet, not the process: several nodelets share one manager.
    diagnostics_(nh, private_nh, private_nh.getNamespace())
{
  try
  {
    config_ = readParameters(pnh_);
    base_ = std::make_unique<BaseFrameEstimator>(config_.base);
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
  stats_at_last_diagnostics_ = pipeline_->anchorStatistics();
  anchor_last_wall_.assign(config_.anchors.size(), ros::WallTime::now());

  // An explicit tag_offset wins; otherwise the ranges' frame is looked up in tf.
  tag_offset_resolved_ = config_.explicit_keys.count("tag_offset") > 0;
  if (config_.odom_frame.empty() && config_.base.tag_offset.squaredNorm() > 0.0)
    ROS_WARN("uwb_novelty_ekf: tag_offset is ignored without odom_frame: the ranges give no heading to turn it with");

  odom_pub_ = nh_.advertise<nav_msgs::Odometry>("uwb/odometry", 10);
  pose_pub_ = nh_.advertise<geometry_msgs::PoseWithCovarianceStamped>("uwb/pose", 10);
  velocity_pub_ = nh_.advertise<geometry_msgs::TwistWithCovarianceStamped>("uwb/velocity", 10);
  novelty_pub_ = nh_.advertise<NoveltyScores>("uwb/novelty", 10);
  markers_pub_ = nh_.advertise<visualization_msgs::MarkerArray>("uwb/novelty_markers", 2);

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

  diagnostics_.setHardwareID("uwb:" + config_.world_frame);
  diagnostics_.add("filter", this, &NoveltyEkfRos::diagnoseFilter);
  for (std::size_t i = 0; i < config_.anchors.size(); ++i)
    diagnostics_.add("anchor " + config_.anchors[i].id,
                     [this, i](diagnostic_updater::DiagnosticStatusWrapper& s) { diagnoseAnchor(i, s); });
  last_diagnostics_wall_ = ros::WallTime::now();
  last_message_wall_ = ros::WallTime::now();
  // At the updater's period (~diagnostic_period, which diagnostic_updater reads itself).
  // update() would wait a full period after each report and so skip timer ticks that
  // come a little early: force_update() on the timer reports at exactly that period.
  diagnostics_timer_ = nh_.createTimer(ros::Duration(diagnostics_.getPeriod()),
                                       [this](const ros::TimerEvent&) { diagnostics_.force_update(); });
  silence_timer_ = nh_.createTimer(ros::Duration(0.1), [this](const ros::TimerEvent&) { onSilenceTimer(); });

  // 1 s of a 1 kHz driver: bursts are buffered, not dropped.
  if (config_.node.input_type == "range")
    ranges_sub_ = nh_.subscribe("uwb/range", 1000, &NoveltyEkfRos::onRange, this, ros::TransportHints().tcpNoDelay());
  else
    ranges_sub_ = nh_.subscribe("uwb/ranges", 1000, &NoveltyEkfRos::onRanges, this, ros::TransportHints().tcpNoDelay());
  initial_pose_sub_ = nh_.subscribe("initialpose", 1, &NoveltyEkfRos::onInitialPose, this);
  ROS_INFO("uwb_novelty_ekf: %zu anchors, mode %s, model %s, input %s, tf %s -> %s", config_.anchors.size(),
           toString(pipeline_->params().mode), pipeline_->hasModel() ? config_.model.c_str() : "(none)",
           ranges_sub_.getTopic().c_str(), config_.world_frame.c_str(),
           (config_.odom_frame.empty() ? config_.base_frame : config_.odom_frame).c_str());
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
  processRanges(msg->header);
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
    ++ranges_outside_limits_;
    ROS_WARN_THROTTLE(5.0, "uwb_novelty_ekf: sensor_msgs/Range from '%s' outside [min_range, max_range] (%.3f not in "
                      "[%.3f, %.3f]): not used (%llu so far)", msg->header.frame_id.c_str(), msg->range,
                      msg->min_range, msg->max_range, static_cast<unsigned long long>(ranges_outside_limits_));
    ranges_[0].range = std::numeric_limits<double>::quiet_NaN();
  }
  std_msgs::Header header = msg->header;
  header.frame_id.clear();  // the anchor's frame, not the tag's
  processRanges(header);
}

void NoveltyEkfRos::processRanges(const std_msgs::Header& header)
{
  const ros::WallTime start = ros::WallTime::now();
  const PipelineOutput& out = pipeline_->process(header.stamp.toSec(), ranges_);
  if (out.reset_by_time_jump)
  {
    // A looping bag or a restarted clock: forget tf history from the "future" too.
    ROS_WARN("uwb_novelty_ekf: time jumped back by more than %.1f s: filter reset", pipeline_->params().time_jump_reset);
    tf_buffer_.clear();
    trail_.clear();
    base_->reset();
  }
  if (out.reset_by_divergence)
    base_->reset();  // the path it fitted the heading on was the diverged one
  for (const RangeOutcome& r : out.ranges)
    if (std::isfinite(r.nis))
    {
      nis_sum_ += r.nis;
      ++nis_count_;
    }
  any_message_ = true;
  last_message_wall_ = start;
  last_range_stamp_ = header.stamp;
  for (const RangeOutcome& r : out.ranges)
    if (r.rejection == RangeRejection::kNone || r.rejection == RangeRejection::kGated)
      if (const auto i = pipeline_->anchors().indexOf(r.anchor_id))
        anchor_last_wall_[*i] = start;
  publish(header, out);
  if (callback_us_.size() < 100000)  // bounded even if diagnostics stop
    callback_us_.push_back(1e6 * (ros::WallTime::now() - start).toSec());
}

void NoveltyEkfRos::onSilenceTimer()
{
  std::lock_guard<std::mutex> lock(mutex_);
  if (!any_message_ || (ros::WallTime::now() - last_message_wall_).toSec() < config_.node.input_timeout)
    return;
  // Keep publishing the prediction, with its growing covariance, while the ranges are
  // silent, but only when ROS time and the ranges' stamps agree (not for a bag played
  // without simulated time, whose stamps are far from now).
  const ros::Time now = ros::Time::now();
  const double ahead = (now - last_range_stamp_).toSec();
  if (ahead <= 0.0 || ahead > 10.0 * config_.node.input_error_timeout)
    return;
  const PipelineOutput& out = pipeline_->predictTo(now.toSec());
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
    BaseFrameParams p = base_->params();
    p.tag_offset = Eigen::Vector2d(t.transform.translation.x, t.transform.translation.y);
    base_ = std::make_unique<BaseFrameEstimator>(p);
    tag_offset_resolved_ = true;
    ROS_INFO("uwb_novelty_ekf: tag offset from tf %s -> %s: (%.3f, %.3f) m", config_.base_frame.c_str(),
             tag_frame.c_str(), p.tag_offset.x(), p.tag_offset.y());
  }
  catch (const tf2::TransformException& e)
  {
    ROS_WARN_THROTTLE(30.0, "uwb_novelty_ekf: the ranges' frame '%s' has no tf from %s (%s): the tag is taken to be "
                      "at the base until it has; set tag_offset (e.g. [0, 0]) to say where it is",
                      tag_frame.c_str(), config_.base_frame.c_str(), e.what());
  }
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
      ++odom_at_stamp_;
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
        ++odom_latest_used_;
      }
    }
  }
  catch (const tf2::TransformException& e)
  {
    why = e.what();
  }
  if (!why.empty() || t.header.frame_id.empty())
  {
    ++odom_missing_;
    odom_problem_ = "no " + odom + " -> " + base + " transform at the ranges' stamp (" + why + "): tf not published";
    ROS_WARN_THROTTLE(5.0, "uwb_novelty_ekf: %s (%llu estimates so far; set odom_frame to \"\" for a robot "
                      "without odometry)", odom_problem_.c_str(), static_cast<unsigned long long>(odom_missing_));
    return std::nullopt;
  }
  odom_problem_.clear();
  odom_stamp = t.header.stamp.toSec();
  return Pose2D{t.transform.translation.x, t.transform.translation.y, tf2::getYaw(t.transform.rotation)};
}

void NoveltyEkfRos::publishEstimate(const ros::Time& stamp, const PipelineOutput& out)
{
  double odom_stamp = stamp.toSec();
  std::optional<Pose2D> odom_base;
  if (!config_.odom_frame.empty())
    odom_base = lookupOdom(stamp, odom_stamp);
  const BaseEstimate& base = base_->update(stamp.toSec(), out.state, out.covariance, odom_base, odom_stamp);
  heading_known_ = base.heading_known;
  lever_arm_applied_ = base.lever_arm_applied;
  if (!base.heading_known && base_->params().tag_offset.squaredNorm() > 0.0 && !warned_arm_ignored_)
  {
    warned_arm_ignored_ = true;
    ROS_WARN("uwb_novelty_ekf: the tag's lever arm is ignored until the heading is known (odometry and about %.1f m "
             "of path); the estimate is the tag's position until then", base_->params().alignment_min_spread);
  }

  nav_msgs::Odometry odom;
  odom.header.stamp = stamp;
  odom.header.frame_id = config_.world_frame;
  odom.child_frame_id = config_.base_frame;
  odom.pose.pose.position.x = base.position.x();
  odom.pose.pose.position.y = base.position.y();
  // The heading comes from odometry, not from the ranges: a fusing filter has it
  // already, so the orientation stays unobserved here.
  odom.pose.pose.orientation.w = 1.0;
  auto& pc = odom.pose.covariance;
  pc[0] = base.covariance(0, 0);
  pc[1] = pc[6] = base.covariance(0, 1);
  pc[7] = base.covariance(1, 1);
  pc[14] = pc[21] = pc[28] = pc[35] = kUnobservedVariance;
  // nav_msgs/Odometry: the twist is in child_frame_id, the base's frame.
  auto& tc = odom.twist.covariance;
  if (base.heading_known)
  {
    const double c = std::cos(base.yaw), s = std::sin(base.yaw);
    Eigen::Matrix2d world_to_base;
    world_to_base << c, s, -s, c;
    const Eigen::Vector2d v = world_to_base * base.velocity;
    const Eigen::Matrix2d cov = world_to_base * base.covariance.bottomRightCorner<2, 2>() * world_to_base.transpose();
    odom.twist.twist.linear.x = v.x();
    odom.twist.twist.linear.y = v.y();
    odom.twist.twist.angular.z = base.yaw_rate;
    tc[0] = cov(0, 0);
    tc[1] = tc[6] = cov(0, 1);
    tc[7] = cov(1, 1);
  }
  else
  {
    tc[0] = tc[7] = kUnobservedVariance;  // no heading to express the velocity in
  }
  tc[14] = tc[21] = tc[28] = tc[35] = kUnobservedVariance;
  odom_pub_.publish(odom);

  geometry_msgs::PoseWithCovarianceStamped pose;
  pose.header = odom.header;
  pose.pose = odom.pose;
  pose_pub_.publish(pose);

  // The velocity in the world frame, which needs no heading.
  geometry_msgs::TwistWithCovarianceStamped velocity;
  velocity.header = odom.header;
  velocity.twist.twist.linear.x = base.velocity.x();
  velocity.twist.twist.linear.y = base.velocity.y();
  auto& vc = velocity.twist.covariance;
  vc[0] = base.covariance(2, 2);
  vc[1] = vc[6] = base.covariance(2, 3);
  vc[7] = base.covariance(3, 3);
  vc[14] = vc[21] = vc[28] = vc[35] = kUnobservedVariance;
  velocity_pub_.publish(velocity);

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
    std_msgs::Header header = odom.header;
    publishMarkers(header, out, base);
  }

  if (!config_.node.publish_tf)
    return;
  geometry_msgs::TransformStamped t;
  t.header = odom.header;
  if (config_.odom_frame.empty())
  {
    t.child_frame_id = config_.base_frame;
    t.transform.translation.x = base.position.x();
    t.transform.translation.y = base.position.y();
    t.transform.rotation.w = 1.0;
  }
  else if (base.has_odom)
  {
    // REP-105: world -> odom, so that world -> odom -> base puts the base at the estimate.
    t.child_frame_id = config_.odom_frame;
    t.transform.translation.x = base.world_to_odom.x;
    t.transform.translation.y = base.world_to_odom.y;
    t.transform.rotation = tf2::toMsg(tf2::Quaternion(tf2::Vector3(0, 0, 1), base.world_to_odom.yaw));
  }
  else
    return;  // no odom -> base: a world -> base would give the base a second parent
  tf_broadcaster_.sendTransform(t);
}

void NoveltyEkfRos::publishMarkers(const std_msgs::Header& header, const PipelineOutput& out, const BaseEstimate& base)
{
  const NoveltyMappingParams& m = pipeline_->params().mapping;
  const auto& stats = pipeline_->anchorStatistics();
  const double tag_z = pipeline_->params().ekf.tag_height;
  visualization_msgs::MarkerArray array;
  auto make = [&](const std::string& ns, int id, int type) {
    visualization_msgs::Marker mk;
    mk.header.stamp = header.stamp;
    mk.header.frame_id = config_.world_frame;
    mk.ns = ns;
    mk.id = id;
    mk.type = type;
    mk.action = visualization_msgs::Marker::ADD;
    mk.pose.orientation.w = 1.0;
    return mk;
  };
  const double now = header.stamp.toSec();
  for (std::size_t i = 0; i < config_.anchors.size(); ++i)
  {
    const Anchor& a = config_.anchors[i];
    const bool stale = !stats[i].has_range || now - stats[i].last_stamp > config_.node.anchor_timeout;
    auto sphere = make("anchors", static_cast<int>(i), visualization_msgs::Marker::SPHERE);
    sphere.pose.position = point(a.position.x(), a.position.y(), a.position.z());
    sphere.scale.x = sphere.scale.y = sphere.scale.z = 0.25;
    sphere.color = scoreColour(stale ? std::numeric_limits<double>::quiet_NaN() : stats[i].last_score, m);
    array.markers.push_back(sphere);
    auto label = make("labels", static_cast<int>(i), visualization_msgs::Marker::TEXT_VIEW_FACING);
    label.pose.position = point(a.position.x(), a.position.y(), a.position.z() + 0.35);
    label.scale.z = 0.15;
    label.color.r = label.color.g = label.color.b = label.color.a = 1.0f;
    double variance = std::numeric_limits<double>::quiet_NaN();
    for (const RangeOutcome& r : out.ranges)
      if (r.anchor_id == a.id)
        variance = r.variance;
    char text[128];
    std::snprintf(text, sizeof(text), "%s%s\nscore %.3f\nvar %.4f", a.id.c_str(), stale ? " (stale)" : "",
                  stats[i].last_score, variance);
    label.text = text;
    array.markers.push_back(label);
  }
  auto rays = make("rays", 0, visualization_msgs::Marker::LINE_LIST);
  rays.scale.x = 0.02;
  auto rejected = make("rejected_rays", 0, visualization_msgs::Marker::LINE_LIST);
  rejected.scale.x = 0.01;
  std_msgs::ColorRGBA grey;
  grey.r = grey.g = grey.b = 0.5f;
  grey.a = 0.6f;
  rejected.color = grey;
  const geometry_msgs::Point tag = point(out.state[0], out.state[1], tag_z);
  for (const RangeOutcome& r : out.ranges)
  {
    const auto idx = pipeline_->anchors().indexOf(r.anchor_id);
    if (!idx)
      continue;
    const Eigen::Vector3d& p = config_.anchors[*idx].position;
    auto& target = r.used ? rays : rejected;
    target.points.push_back(tag);
    target.points.push_back(point(p.x(), p.y(), p.z()));
    if (r.used)
    {
      const auto c = scoreColour(r.score, m);
      rays.colors.push_back(c);
      rays.colors.push_back(c);
    }
  }
  // rviz flags an empty LINE_LIST as an error: delete the previous one instead.
  for (auto* lines : {&rays, &rejected})
  {
    if (lines->points.empty())
      lines->action = visualization_msgs::Marker::DELETE;
    array.markers.push_back(*lines);
  }

  Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(base.covariance.topLeftCorner<2, 2>());
  const Eigen::Vector2d l = eig.eigenvalues().cwiseMax(1e-12);
  const Eigen::Vector2d major = eig.eigenvectors().col(1);
  auto ellipse = make("covariance", 0, visualization_msgs::Marker::CYLINDER);
  ellipse.pose.position = point(base.position.x(), base.position.y(), 0.01);
  tf2::Quaternion q;
  q.setRPY(0, 0, std::atan2(major.y(), major.x()));
  ellipse.pose.orientation = tf2::toMsg(q);
  ellipse.scale.x = 2 * kEllipseSigmas * std::sqrt(l[1]);
  ellipse.scale.y = 2 * kEllipseSigmas * std::sqrt(l[0]);
  ellipse.scale.z = 0.01;
  ellipse.color.b = 1.0f;
  ellipse.color.a = 0.35f;
  array.markers.push_back(ellipse);

  auto trail = make("trail", 0, visualization_msgs::Marker::LINE_STRIP);
  trail.scale.x = 0.02;
  trail.color.r = 0.1f;
  trail.color.g = 0.4f;
  trail.color.b = 1.0f;
  trail.color.a = 1.0f;
  trail.points.assign(trail_.begin(), trail_.end());
  array.markers.push_back(trail);
  markers_pub_.publish(array);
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
    const Eigen::Vector2d tag = base + rotate(std::isfinite(yaw) ? yaw : 0.0, base_->params().tag_offset);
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
  const PipelineCounters& c = pipeline_->counters();
  const double silence = (ros::WallTime::now() - last_message_wall_).toSec();
  stat.summary(diagnostic_msgs::DiagnosticStatus::OK, pipeline_->initialised() ? "tracking" : "not initialised");
  if (!pipeline_->initialised() && any_message_)
    stat.mergeSummary(diagnostic_msgs::DiagnosticStatus::WARN, "waiting for ranges from 3 anchors");
  if (silence > config_.node.input_error_timeout)
    stat.mergeSummary(diagnostic_msgs::DiagnosticStatus::ERROR, "no range message");
  else if (silence > config_.node.input_timeout)
    stat.mergeSummary(diagnostic_msgs::DiagnosticStatus::WARN, "no range message");
  if (!model_error_.empty())
    stat.mergeSummary(diagnostic_msgs::DiagnosticStatus::ERROR, "model not usable: " + model_error_);
  if (c.divergence_resets > divergences_reported_)
    stat.mergeSummary(diagnostic_msgs::DiagnosticStatus::ERROR, "filter diverged and was reset");
  if (!odom_problem_.empty())
    stat.mergeSummary(diagnostic_msgs::DiagnosticStatus::WARN, odom_problem_);
  divergences_reported_ = c.divergence_resets;
  stat.add("initialised", pipeline_->initialised());
  stat.add("mode", toString(pipeline_->params().mode));
  stat.add("model loaded", pipeline_->hasModel());
  stat.add("model", config_.model.empty() ? "(none)" : config_.model);
  stat.add("seconds since last message", silence);
  stat.add("tf", config_.world_frame + " -> " + (config_.odom_frame.empty() ? config_.base_frame : config_.odom_frame));
  stat.add("heading known (from odometry)", heading_known_);
  stat.add("lever arm applied", lever_arm_applied_);
  stat.add("odom transform at the ranges' stamp", odom_at_stamp_);
  stat.add("odom transform: latest used (within odom_max_age)", odom_latest_used_);
  stat.add("odom transform missing (tf not published)", odom_missing_);
  if (config_.node.input_type == "range")
    stat.add("ranges outside [min_range, max_range]", ranges_outside_limits_);
  stat.add("mean NIS (since last report)", nis_count_ ? nis_sum_ / static_cast<double>(nis_count_) : 0.0);
  nis_sum_ = 0.0;
  nis_count_ = 0;
  if (!callback_us_.empty())
  {
    std::sort(callback_us_.begin(), callback_us_.end());
    auto pct = [this](double p) { return callback_us_[static_cast<std::size_t>(p * (callback_us_.size() - 1))]; };
    stat.add("callback time p50 (us)", pct(0.5));
    stat.add("callback time p99 (us)", pct(0.99));
    stat.add("callback time max (us)", callback_us_.back());
    stat.add("callbacks (since last report)", callback_us_.size());
    callback_us_.clear();
  }
  stat.add("messages", c.messages);
  stat.add("empty messages", c.empty_messages);
  stat.add("stale messages", c.stale_messages);
  stat.add("invalid stamp messages", c.invalid_stamp_messages);
  stat.add("initialisations", c.initialisations);
  stat.add("time jump resets", c.time_jump_resets);
  stat.add("divergence resets", c.divergence_resets);
  stat.add("recovery resets (re-initialised: every range disagreed for recovery_timeout)", c.recovery_resets);
  stat.add("internal errors", c.internal_errors);
  for (std::size_t i = 1; i < kNumRangeRejections; ++i)
    stat.add(std::string("rejected ") + toString(static_cast<RangeRejection>(i)), c.rejected[i]);
}

void NoveltyEkfRos::diagnoseAnchor(std::size_t anchor, diagnostic_updater::DiagnosticStatusWrapper& stat)
{
  std::lock_guard<std::mutex> lock(mutex_);
  const AnchorStatistics& s = pipeline_->anchorStatistics()[anchor];
  AnchorStatistics& before = stats_at_last_diagnostics_[anchor];
  const ros::WallTime now = ros::WallTime::now();
  const double dt = std::max((now - last_diagnostics_wall_).toSec(), 1e-3);
  const double rate = static_cast<double>(s.received - before.received) / dt;
  const std::uint64_t n_scores = s.score_count - before.score_count;
  const double mean_score = n_scores ? (s.score_sum - before.score_sum) / static_cast<double>(n_scores)
                                     : std::numeric_limits<double>::quiet_NaN();
  const double age = s.has_range ? (now - anchor_last_wall_[anchor]).toSec() : std::numeric_limits<double>::infinity();
  stat.summary(diagnostic_msgs::DiagnosticStatus::OK, "ranging");
  if (!s.has_range)
    stat.summary(diagnostic_msgs::DiagnosticStatus::WARN, "no valid range yet");
  else if (age > config_.node.anchor_timeout)
    stat.summary(diagnostic_msgs::DiagnosticStatus::WARN, "stale: no valid range for " + std::to_string(age) + " s");
  stat.add("age of last range (s)", age);
  stat.add("rate (Hz)", rate);
  stat.add("last range stamp", s.last_stamp);
  stat.add("mean score (since last report)", mean_score);
  stat.add("last score", s.last_score);
  stat.add("received", s.received);
  stat.add("used", s.used);
  for (std::size_t i = 1; i < kNumRangeRejections; ++i)
    stat.add(std::string("rejected ") + toString(static_cast<RangeRejection>(i)), s.rejected[i]);
  before = s;
  // The updater runs the anchor tasks in order, after the filter's: the report period
  // ends with the last anchor.
  if (anchor + 1 == stats_at_last_diagnostics_.size())
    last_diagnostics_wall_ = now;
}
}  // namespace uwb_novelty_ekf
