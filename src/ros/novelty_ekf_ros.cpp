#include "uwb_novelty_ekf/ros/novelty_ekf_ros.h"

#include "uwb_novelty_ekf/errors.h"
#include "uwb_novelty_ekf/ros/parameters.h"

#include <opencv2/core/utility.hpp>
#include <tf2/utils.h>

#include <cmath>
#include <limits>

namespace uwb_novelty_ekf
{
NoveltyEkfRos::NoveltyEkfRos(ros::NodeHandle nh, ros::NodeHandle private_nh)
  : nh_(nh), pnh_(private_nh),
    // Named after the nodelet, not the process: several nodelets share one manager.
    diagnostics_(nh, private_nh, private_nh.getNamespace())
{
  readConfiguration();
  buildPipeline();
  publisher_ = std::make_unique<EstimatePublisher>(nh_, config_, *pipeline_);
  startReconfigure();
  startDiagnostics();
  silence_timer_ = nh_.createTimer(ros::Duration(0.1), [this](const ros::TimerEvent&) { onSilenceTimer(); });
  // Bursts are buffered, not dropped (kMessageQueue).
  const ros::TransportHints no_delay = ros::TransportHints().tcpNoDelay();
  if (config_.node.input_type == "range")
    ranges_sub_ = nh_.subscribe("uwb/range", kMessageQueue, &NoveltyEkfRos::onRange, this, no_delay);
  else
    ranges_sub_ = nh_.subscribe("uwb/ranges", kMessageQueue, &NoveltyEkfRos::onRanges, this, no_delay);
  initial_pose_sub_ = nh_.subscribe("initialpose", 1, &NoveltyEkfRos::onInitialPose, this);
  reload_service_ = pnh_.advertiseService("reload_model", &NoveltyEkfRos::onReloadModel, this);
  if (usesOdometryTopic())
    odom_sub_ = nh_.subscribe("odom", kMessageQueue, &NoveltyEkfRos::onOdometry, this, no_delay);
  const std::string odometry_input = usesOdometryTopic() ? " on " + odom_sub_.getTopic() : "";
  ROS_INFO("uwb_novelty_ekf: %zu anchors, mode %s, model %s, input %s, motion model %s%s, tf %s -> %s",
           config_.anchors.size(), toString(pipeline_->params().mode),
           pipeline_->hasModel() ? config_.model.c_str() : "(none)", ranges_sub_.getTopic().c_str(),
           toString(config_.params.motion_model), odometry_input.c_str(), config_.world_frame.c_str(),
           (config_.odom_frame.empty() ? config_.base_frame : config_.odom_frame).c_str());
}

NoveltyEkfRos::~NoveltyEkfRos()
{
  // Nothing may call into members being destroyed: the inputs and timers go first.
  ranges_sub_.shutdown();
  odom_sub_.shutdown();
  initial_pose_sub_.shutdown();
  reload_service_.shutdown();
  silence_timer_.stop();
  diagnostics_timer_.stop();
  reconfigure_.reset();
}

void NoveltyEkfRos::readConfiguration()
{
  try
  {
    config_ = readParameters(pnh_, &user_settings_);
    recordUserSettings(pnh_, user_settings_);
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
  if (config_.odom_frame.empty() && config_.base.tag_offset.squaredNorm() > 0.0)
    ROS_WARN("uwb_novelty_ekf: tag_offset is ignored without odom_frame: the ranges give no heading to turn it with");
}

void NoveltyEkfRos::buildPipeline()
{
  const FilterMode configured_mode = config_.params.mode;
  user_config_ = config_;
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
  }
  statistics_ = std::make_unique<NodeDiagnostics>(config_, *pipeline_);
  robot_frames_ = std::make_unique<RobotFrames>(config_, tf_buffer_);
  stream_ = std::make_unique<RangeStream>(
      config_, *robot_frames_, stream_status_,
      [this](const std_msgs::Header& header, const std::vector<RangeInput>& ranges) { processRanges(header, ranges); });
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
  const NoveltyEkfConfig in_force = reconfigureInForce();
  reconfigure_->updateConfig(in_force);
  recordWrittenParameters(in_force);
  reconfigure_->setCallback([this](NoveltyEkfConfig& cfg, uint32_t level) { onReconfigure(cfg, level); });
}

void NoveltyEkfRos::startDiagnostics()
{
  diagnostics_.setHardwareID("uwb:" + config_.world_frame);
  diagnostics_.add("filter", [this](diagnostic_updater::DiagnosticStatusWrapper& s) {
    std::lock_guard<std::mutex> lock(mutex_);
    stream_status_.reorder_window = stream_->window();
    statistics_->reportFilter(s, model_error_, frames_, stream_status_);
  });
  for (std::size_t i = 0; i < config_.anchors.size(); ++i)
    diagnostics_.add("anchor " + config_.anchors[i].id, [this, i](diagnostic_updater::DiagnosticStatusWrapper& s) {
      std::lock_guard<std::mutex> lock(mutex_);
      statistics_->reportAnchor(i, s);
    });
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
  if (const auto offset = robot_frames_->resolveTagOffset(msg->header.frame_id))
    pipeline_->setTagOffset(*offset);
  stream_->accept(msg->header, ranges_);
}

void NoveltyEkfRos::onOdometry(const nav_msgs::Odometry::ConstPtr& msg)
{
  std::lock_guard<std::mutex> lock(mutex_);
  robot_frames_->addOdometry(*msg, stream_status_);
  stream_->odometryArrived();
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
  stream_->accept(header, ranges_);
}

void NoveltyEkfRos::processRanges(const std_msgs::Header& header, const std::vector<RangeInput>& ranges)
{
  const ros::WallTime start = ros::WallTime::now();
  const PipelineOutput& out =
      pipeline_->process(header.stamp.toSec(), ranges, robot_frames_->odometryAt(header.stamp, frames_));
  if (out.reset_by_time_jump)
  {
    // A looping bag or a restarted clock: forget tf history from the "future" too.
    ROS_WARN("uwb_novelty_ekf: time jumped back by more than %.1f s: filter reset", pipeline_->params().time_jump_reset);
    tf_buffer_.clear();
    publisher_->startOver();
  }
  if (out.reset_by_gap)
    ROS_WARN_THROTTLE(5.0, "uwb_novelty_ekf: the prediction to %.3f was too uncertain for one update (a gap in the "
                      "ranges): re-initialised from the ranges (%llu so far)", header.stamp.toSec(),
                      static_cast<unsigned long long>(pipeline_->counters().gap_resets));
  frames_.motion = out.motion;
  const std::uint64_t missing = pipeline_->counters().odometry_missing;
  if (missing > odometry_missing_seen_)
    ROS_WARN_THROTTLE(5.0, "uwb_novelty_ekf: no odometry on %s for the ranges' stamp: predicting with constant "
                      "velocity (%llu epochs so far)", odom_sub_.getTopic().c_str(),
                      static_cast<unsigned long long>(missing));
  frames_.odometry_missing = missing > odometry_missing_seen_;
  odometry_missing_seen_ = missing;
  statistics_->recordMessage(out, start, header.stamp);
  publisher_->publish(header, out, frames_);
  statistics_->recordCallback(start);
}

void NoveltyEkfRos::onSilenceTimer()
{
  std::lock_guard<std::mutex> lock(mutex_);
  stream_->release();  // those held while the input fell silent, and those whose odometry is late
  if (!statistics_->anyMessage() || statistics_->secondsSinceLastMessage() < config_.node.input_timeout)
    return;
  // Keep publishing the prediction, with its growing covariance, while the ranges are
  // silent, but only when ROS time and the ranges' stamps agree (not for a bag played
  // without simulated time, whose stamps are far from now).
  const ros::Time now = ros::Time::now();
  const double ahead = (now - statistics_->lastRangeStamp()).toSec();
  if (ahead <= 0.0 || ahead > 10.0 * config_.node.input_error_timeout)
    return;
  const PipelineOutput& out = pipeline_->predictTo(now.toSec(), robot_frames_->odometryAt(now, frames_));
  if (out.outcome != MessageOutcome::kUpdated)
    return;
  publisher_->publishEstimate(now, out, frames_);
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

void NoveltyEkfRos::onReconfigure(NoveltyEkfConfig& cfg, uint32_t level)
{
  // The server holds reconfigure_mutex_ here, which swapModel needs; mutex_ it takes itself.
  // A request that changes the model applies the model with its calibration and nothing
  // else: its other values are the old calibration's, which would undo the new one.
  bool swapped = false;
  if ((level & kLevelModel) && cfg.model != config_.model)
  {
    const std::string why = swapModel(cfg.model);
    swapped = why.empty();
    if (!swapped)
      ROS_ERROR("uwb_novelty_ekf: model change refused, still running %s: %s", config_.model.c_str(), why.c_str());
  }
  std::lock_guard<std::mutex> lock(mutex_);
  try
  {
    // The server clamps nothing (the .cfg has no ranges): out-of-range values reach the
    // core's validation, which refuses the whole request with a message.
    if (!swapped)
      pipeline_->setParams(fromReconfigure(cfg, pipeline_->params()));
  }
  catch (const ConfigError& e)
  {
    ROS_ERROR("uwb_novelty_ekf: reconfiguration refused, nothing changed: %s", e.what());
  }
  // Report back what is in force (unchanged where the request was refused).
  cfg = reconfigureInForce();
  recordWrittenParameters(cfg);
}

NoveltyEkfConfig NoveltyEkfRos::reconfigureInForce() const
{
  NoveltyEkfConfig cfg;
  toReconfigure(pipeline_->params(), cfg);
  cfg.model = config_.model;
  return cfg;
}

bool NoveltyEkfRos::onReloadModel(std_srvs::Trigger::Request& /*request*/, std_srvs::Trigger::Response& response)
{
  boost::recursive_mutex::scoped_lock reconfiguring(reconfigure_mutex_);  // one change at a time
  std::string path;
  try
  {
    if (!pnh_.getParam("model", path))
      throw ConfigError("~model is not set");
    response.message = swapModel(path);
  }
  catch (const ConfigError& e)
  {
    response.message = e.what();
  }
  response.success = response.message.empty();
  if (!response.success)
  {
    ROS_ERROR("uwb_novelty_ekf: reload_model refused, still running %s: %s", config_.model.c_str(),
              response.message.c_str());
    return true;
  }
  response.message = "running " + config_.model;
  NoveltyEkfConfig cfg;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    cfg = reconfigureInForce();
  }
  reconfigure_->updateConfig(cfg);  // the server and ~ show the new model and its calibration
  recordWrittenParameters(cfg);
  return true;
}

std::string NoveltyEkfRos::swapModel(const std::string& requested)
{
  PipelineParams in_force;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    in_force = pipeline_->params();
  }
  if (!model_error_.empty())
    in_force.mode = user_config_.params.mode;  // a start degraded to static: the configured mode again
  try
  {
    const std::string path = resolveModelPath(requested, pnh_.resolveName("model"));
    const ros::WallTime start = ros::WallTime::now();
    ModelSwap swap = prepareModelSwap(user_config_, in_force, path);  // the slow part, outside the lock
    // Re-surveyed positions (recalibrate) come with the model, from ~anchors; with
    // anchors_from_tf the positions stay tf's of the start.
    std::optional<AnchorSet> anchors;
    if (!config_.node.anchors_from_tf)
      anchors = AnchorSet(readAnchorParameter(pnh_));
    FilterMode mode;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      pipeline_->replaceModel(std::move(swap.model), swap.params, anchors);
      mode = pipeline_->params().mode;
      config_.model = path;
      if (anchors)
        user_config_.anchors = config_.anchors = anchors->anchors();
      model_error_.clear();
    }
    // The user asked for this model: the next start takes it (and its sidecar), even though
    // the reconfigure server now writes the same path as the node's own.
    user_settings_["model"] = requested;
    recordUserSettings(pnh_, user_settings_);
    std::string applied;
    for (const std::string& key : swap.calibrated)
      applied += (applied.empty() ? "" : ", ") + key;
    ROS_INFO("uwb_novelty_ekf: model %s in force from the next message (loaded and checked in %.0f ms); mode %s; "
             "its calibration: %s", path.c_str(), (ros::WallTime::now() - start).toSec() * 1e3, toString(mode),
             applied.empty() ? "(none)" : applied.c_str());
    return "";
  }
  catch (const std::exception& e)  // ModelError, ConfigError, cv::Exception
  {
    return e.what();
  }
}

void NoveltyEkfRos::recordWrittenParameters(const NoveltyEkfConfig& cfg)
{
  // The same keys and values the reconfigure server writes, under a key of their own.
  cfg.__toServer__(ros::NodeHandle(pnh_, kWrittenByNode));
}
}  // namespace uwb_novelty_ekf
