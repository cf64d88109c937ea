#include "uwb_novelty_ekf/ros/novelty_ekf_ros.h"

#include "uwb_novelty_ekf/NoveltyScores.h"
#include "uwb_novelty_ekf/errors.h"

#include <Eigen/Eigenvalues>
#include <geometry_msgs/TransformStamped.h>
#include <nav_msgs/Odometry.h>
#include <tf2/LinearMath/Quaternion.h>
#include <tf2/LinearMath/Transform.h>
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

std::string quoted(const std::string& s)
{
  std::string out = "\"";
  for (char c : s)
    out += (c == '"' || c == '\\') ? std::string("\\") + c : std::string(1, c);
  return out + "\"";
}

/// A parameter-server value as YAML text, for the core's configuration parser.
std::string toYaml(XmlRpc::XmlRpcValue& v)
{
  switch (v.getType())
  {
    case XmlRpc::XmlRpcValue::TypeBoolean: return static_cast<bool>(v) ? "true" : "false";
    case XmlRpc::XmlRpcValue::TypeInt: return std::to_string(static_cast<int>(v));
    case XmlRpc::XmlRpcValue::TypeDouble:
    {
      char buf[40];
      std::snprintf(buf, sizeof(buf), "%.17g", static_cast<double>(v));
      std::string s = buf;
      if (s.find_first_of(".eEn") == std::string::npos)
        s += ".0";
      return s;
    }
    case XmlRpc::XmlRpcValue::TypeString: return quoted(static_cast<std::string>(v));
    case XmlRpc::XmlRpcValue::TypeArray:
    {
      std::string s = "[";
      for (int i = 0; i < v.size(); ++i)
        s += (i ? ", " : "") + toYaml(v[i]);
      return s + "]";
    }
    case XmlRpc::XmlRpcValue::TypeStruct:
    {
      std::string s = "{";
      bool first = true;
      for (auto& member : v)
      {
        s += (first ? "" : ", ") + member.first + ": " + toYaml(member.second);
        first = false;
      }
      return s + "}";
    }
    default: return "null";
  }
}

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
  XmlRpc::XmlRpcValue params;
  std::string yaml;
  if (pnh_.getParam(pnh_.getNamespace(), params) && params.getType() == XmlRpc::XmlRpcValue::TypeStruct)
    for (auto& member : params)
      yaml += member.first + ": " + toYaml(member.second) + "\n";
  try
  {
    config_ = parseConfig(yaml, "parameters of " + pnh_.getNamespace(), ".");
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

  std::optional<Autoencoder> model;
  if (!config_.model.empty())
  {
    try
    {
      model = loadConfiguredModel(config_);
      std::string applied;
      for (const std::string& key : applyModelCalibration(config_, model->metadata()))
        applied += (applied.empty() ? "" : ", ") + key;
      if (!applied.empty())
        ROS_INFO("uwb_novelty_ekf: site calibration from the model's sidecar (%s): %s",
                 model->metadata().calibration->source.c_str(), applied.c_str());
    }
    catch (const std::exception& e)
    {
      model_error_ = e.what();
    }
  }
  else if (config_.params.mode != FilterMode::kStatic)
    model_error_ = std::string("mode '") + toString(config_.params.mode) + "' needs a model and 'model' is not set";
  if (!model_error_.empty())
  {
    if (config_.node.require_model)
    {
      ROS_FATAL("uwb_novelty_ekf: %s; require_model is true, not starting", model_error_.c_str());
      throw std::runtime_error(model_error_);
    }
    if (config_.params.mode != FilterMode::kStatic)
    {
      ROS_ERROR("uwb_novelty_ekf: %s; running in static mode", model_error_.c_str());
      config_.params.mode = FilterMode::kStatic;
      pnh_.setParam("mode", "static");  // what dynamic_reconfigure starts from
    }
  }
  try
  {
    pipeline_ = std::make_unique<NoveltyPipeline>(AnchorSet(config_.anchors), config_.params, std::move(model));
  }
  catch (const std::exception& e)
  {
    ROS_FATAL("uwb_novelty_ekf: %s, not starting", e.what());
    throw std::runtime_error(e.what());
  }
  stats_at_last_diagnostics_ = pipeline_->anchorStatistics();
  anchor_last_wall_.assign(config_.anchors.size(), ros::WallTime::now());

  odom_pub_ = nh_.advertise<nav_msgs::Odometry>("uwb/odometry", 10);
  pose_pub_ = nh_.advertise<geometry_msgs::PoseWithCovarianceStamped>("uwb/pose", 10);
  novelty_pub_ = nh_.advertise<NoveltyScores>("uwb/novelty", 10);
  markers_pub_ = nh_.advertise<visualization_msgs::MarkerArray>("uwb/novelty_markers", 2);

  reconfigure_ = std::make_unique<dynamic_reconfigure::Server<NoveltyEkfConfig>>(pnh_);
  // The server starts from the parameter server or the .cfg defaults; the values in force
  // (the site calibration included) must be what it reports and what its first callback gets.
  NoveltyEkfConfig in_force;
  reportParams(in_force, pipeline_->params());
  reconfigure_->updateConfig(in_force);
  reconfigure_->setCallback([this](NoveltyEkfConfig& cfg, uint32_t level) { onReconfigure(cfg, level); });

  diagnostics_.setHardwareID("uwb:" + config_.world_frame);
  diagnostics_.add("filter", this, &NoveltyEkfRos::diagnoseFilter);
  for (std::size_t i = 0; i < config_.anchors.size(); ++i)
    diagnostics_.add("anchor " + config_.anchors[i].id,
                     [this, i](diagnostic_updater::DiagnosticStatusWrapper& s) { diagnoseAnchor(i, s); });
  last_diagnostics_wall_ = ros::WallTime::now();
  last_message_wall_ = ros::WallTime::now();
  diagnostics_timer_ = nh_.createTimer(ros::Duration(0.5), [this](const ros::TimerEvent&) { diagnostics_.update(); });
  silence_timer_ = nh_.createTimer(ros::Duration(0.1), [this](const ros::TimerEvent&) { onSilenceTimer(); });

  // 1 s of a 1 kHz driver: bursts are buffered, not dropped.
  ranges_sub_ = nh_.subscribe("uwb/ranges", 1000, &NoveltyEkfRos::onRanges, this, ros::TransportHints().tcpNoDelay());
  initial_pose_sub_ = nh_.subscribe("initialpose", 1, &NoveltyEkfRos::onInitialPose, this);
  ROS_INFO("uwb_novelty_ekf: %zu anchors, mode %s, model %s", config_.anchors.size(),
           toString(pipeline_->params().mode), pipeline_->hasModel() ? config_.model.c_str() : "(none)");
}

void NoveltyEkfRos::onRanges(const UwbRanges::ConstPtr& msg)
{
  const ros::WallTime start = ros::WallTime::now();
  std::lock_guard<std::mutex> lock(mutex_);
  ranges_.resize(msg->ranges.size());
  for (std::size_t i = 0; i < ranges_.size(); ++i)
  {
    ranges_[i].anchor_id = msg->ranges[i].anchor_id;
    ranges_[i].range = msg->ranges[i].range;
  }
  const PipelineOutput& out = pipeline_->process(msg->header.stamp.toSec(), ranges_);
  if (out.reset_by_time_jump)
  {
    // A looping bag or a restarted clock: forget tf history from the "future" too.
    ROS_WARN("uwb_novelty_ekf: time jumped back by more than %.1f s: filter reset", pipeline_->params().time_jump_reset);
    tf_buffer_.clear();
    trail_.clear();
  }
  for (const RangeOutcome& r : out.ranges)
    if (std::isfinite(r.nis))
    {
      nis_sum_ += r.nis;
      ++nis_count_;
    }
  any_message_ = true;
  last_message_wall_ = start;
  last_range_stamp_ = msg->header.stamp;
  for (const RangeOutcome& r : out.ranges)
    if (r.rejection == RangeRejection::kNone || r.rejection == RangeRejection::kGated)
      if (const auto i = pipeline_->anchors().indexOf(r.anchor_id))
        anchor_last_wall_[*i] = start;
  publish(msg->header, out);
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
  std_msgs::Header header;
  header.stamp = now;
  publishEstimate(header, out);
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
  publishEstimate(header, out);

  if (config_.node.trail_length > 0)
  {
    trail_.push_back(point(out.state[0], out.state[1], 0.02));
    while (static_cast<int>(trail_.size()) > config_.node.trail_length)
      trail_.pop_front();
  }
  const ros::WallTime now = ros::WallTime::now();
  if (markers_pub_.getNumSubscribers() > 0 && (now - last_markers_wall_).toSec() >= kMarkerPeriod)
  {
    last_markers_wall_ = now;
    publishMarkers(header, out);
  }
}

void NoveltyEkfRos::publishEstimate(const std_msgs::Header& header, const PipelineOutput& out)
{
  const double x = out.state[0], y = out.state[1];
  nav_msgs::Odometry odom;
  odom.header.stamp = header.stamp;
  odom.header.frame_id = config_.world_frame;
  odom.child_frame_id = config_.base_frame;
  odom.pose.pose.position.x = x;
  odom.pose.pose.position.y = y;
  odom.pose.pose.orientation.w = 1.0;  // ranges say nothing about the heading
  auto& pc = odom.pose.covariance;
  pc[0] = out.covariance(0, 0);
  pc[1] = pc[6] = out.covariance(0, 1);
  pc[7] = out.covariance(1, 1);
  pc[14] = pc[21] = pc[28] = pc[35] = kUnobservedVariance;
  // The filter has no heading: the twist is the world-frame velocity.
  odom.twist.twist.linear.x = out.state[2];
  odom.twist.twist.linear.y = out.state[3];
  auto& tc = odom.twist.covariance;
  tc[0] = out.covariance(2, 2);
  tc[1] = tc[6] = out.covariance(2, 3);
  tc[7] = out.covariance(3, 3);
  tc[14] = tc[21] = tc[28] = tc[35] = kUnobservedVariance;
  odom_pub_.publish(odom);

  geometry_msgs::PoseWithCovarianceStamped pose;
  pose.header = odom.header;
  pose.pose = odom.pose;
  pose_pub_.publish(pose);

  if (config_.node.publish_tf)
  {
    geometry_msgs::TransformStamped t;
    t.header = odom.header;
    tf2::Transform world_base(tf2::Quaternion::getIdentity(), tf2::Vector3(x, y, 0.0));
    if (config_.odom_frame.empty())
    {
      t.child_frame_id = config_.base_frame;
    }
    else
    {
      // REP-105: publish world -> odom so that world -> odom -> base puts the base at the
      // estimate, keeping the heading that odometry gives.
      try
      {
        const auto ob = tf_buffer_.lookupTransform(config_.odom_frame, config_.base_frame, ros::Time(0));
        tf2::Transform odom_base;
        tf2::fromMsg(ob.transform, odom_base);
        world_base.setRotation(odom_base.getRotation());
        world_base = world_base * odom_base.inverse();
        t.child_frame_id = config_.odom_frame;
      }
      catch (const tf2::TransformException& e)
      {
        ROS_WARN_THROTTLE(5.0, "uwb_novelty_ekf: no %s -> %s transform yet (%s): tf not published",
                          config_.odom_frame.c_str(), config_.base_frame.c_str(), e.what());
        t.child_frame_id.clear();
      }
    }
    if (!t.child_frame_id.empty())
    {
      t.transform = tf2::toMsg(world_base);
      tf_broadcaster_.sendTransform(t);
    }
  }
}

void NoveltyEkfRos::publishMarkers(const std_msgs::Header& header, const PipelineOutput& out)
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

  Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(out.covariance.topLeftCorner<2, 2>());
  const Eigen::Vector2d l = eig.eigenvalues().cwiseMax(1e-12);
  const Eigen::Vector2d major = eig.eigenvectors().col(1);
  auto ellipse = make("covariance", 0, visualization_msgs::Marker::CYLINDER);
  ellipse.pose.position = point(out.state[0], out.state[1], 0.01);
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
    pipeline_->resetToPose(msg->header.stamp.toSec(), {msg->pose.pose.position.x, msg->pose.pose.position.y}, cov);
    ROS_INFO("uwb_novelty_ekf: reset to (%.2f, %.2f)", msg->pose.pose.position.x, msg->pose.pose.position.y);
  }
  catch (const ConfigError& e)
  {
    ROS_WARN("uwb_novelty_ekf: initialpose ignored: %s", e.what());
  }
}

void NoveltyEkfRos::onReconfigure(NoveltyEkfConfig& cfg, uint32_t /*level*/)
{
  std::lock_guard<std::mutex> lock(mutex_);
  PipelineParams p = pipeline_->params();
  try
  {
    p.mode = parseFilterMode(cfg.mode);
    p.mapping.score_nominal = cfg.score_nominal;
    p.mapping.score_saturation = cfg.score_saturation;
    p.mapping.variance_min = cfg.variance_min;
    p.mapping.variance_max = cfg.variance_max;
    p.mapping.bias_slope = cfg.bias_slope;
    p.mapping.bias_offset = cfg.bias_offset;
    p.mapping.bias_max = cfg.bias_max;
    p.mapping.score_smoothing = cfg.score_smoothing;
    p.static_variance = cfg.static_variance;
    p.static_bias = cfg.static_bias;
    p.ekf.accel_noise_density = cfg.accel_noise_density;
    p.ekf.gate_threshold = cfg.gate_threshold;
    p.ekf.robust_threshold = cfg.robust_threshold;
    p.recovery_timeout = cfg.recovery_timeout;
    pipeline_->setParams(p);
  }
  catch (const ConfigError& e)
  {
    ROS_ERROR("uwb_novelty_ekf: reconfiguration refused: %s", e.what());
  }
  // Report back what is in force (unchanged where the request was refused).
  reportParams(cfg, pipeline_->params());
}

void NoveltyEkfRos::reportParams(NoveltyEkfConfig& cfg, const PipelineParams& now)
{
  cfg.mode = toString(now.mode);
  cfg.score_nominal = now.mapping.score_nominal;
  cfg.score_saturation = now.mapping.score_saturation;
  cfg.variance_min = now.mapping.variance_min;
  cfg.variance_max = now.mapping.variance_max;
  cfg.bias_slope = now.mapping.bias_slope;
  cfg.bias_offset = now.mapping.bias_offset;
  cfg.bias_max = now.mapping.bias_max;
  cfg.score_smoothing = now.mapping.score_smoothing;
  cfg.static_variance = now.static_variance;
  cfg.static_bias = now.static_bias;
  cfg.accel_noise_density = now.ekf.accel_noise_density;
  cfg.gate_threshold = now.ekf.gate_threshold;
  cfg.robust_threshold = now.ekf.robust_threshold;
  cfg.recovery_timeout = now.recovery_timeout;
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
  divergences_reported_ = c.divergence_resets;
  stat.add("initialised", pipeline_->initialised());
  stat.add("mode", toString(pipeline_->params().mode));
  stat.add("model loaded", pipeline_->hasModel());
  stat.add("model", config_.model.empty() ? "(none)" : config_.model);
  stat.add("seconds since last message", silence);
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
