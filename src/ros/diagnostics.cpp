#include "uwb_novelty_ekf/ros/diagnostics.h"

#include <diagnostic_msgs/DiagnosticStatus.h>
#include <opencv2/core/utility.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

namespace uwb_novelty_ekf
{
namespace
{
using diagnostic_msgs::DiagnosticStatus;

void addCounters(diagnostic_updater::DiagnosticStatusWrapper& stat, const PipelineCounters& c)
{
  stat.add("messages", c.messages);
  stat.add("empty messages", c.empty_messages);
  stat.add("stale messages", c.stale_messages);
  stat.add("invalid stamp messages", c.invalid_stamp_messages);
  stat.add("initialisations", c.initialisations);
  stat.add("time jump resets", c.time_jump_resets);
  stat.add("divergence resets", c.divergence_resets);
  stat.add("recovery resets (re-initialised: every range disagreed for recovery_timeout)", c.recovery_resets);
  stat.add("gap resets (re-initialised: the prediction too uncertain for one update)", c.gap_resets);
  stat.add("initial fixes held back (a mirror fix explains the ranges as well)", c.ambiguous_fixes);
  stat.add("internal errors", c.internal_errors);
  for (std::size_t i = 1; i < kNumRangeRejections; ++i)
    stat.add(std::string("rejected ") + toString(static_cast<RangeRejection>(i)), c.rejected[i]);
}

void addFrames(diagnostic_updater::DiagnosticStatusWrapper& stat, const Config& config, const FrameStatus& f)
{
  stat.add("tf", config.world_frame + " -> " + (config.odom_frame.empty() ? config.base_frame : config.odom_frame));
  stat.add("heading known (from odometry)", f.heading_known);
  stat.add("lever arm applied", f.lever_arm_applied);
  // The odometry comes from tf odom -> base, or with motion_model odometry from the odom topic.
  const std::string source =
      config.params.motion_model == MotionModel::kOdometry ? "odometry (odom topic)" : "odom transform";
  stat.add(source + " at the ranges' stamp", f.odom_at_stamp);
  stat.add(source + ": latest used (within odom_max_age)", f.odom_latest_used);
  stat.add(source + (config.params.motion_model == MotionModel::kOdometry ? " missing" : " missing (tf not published)"),
           f.odom_missing);
}
void addStream(diagnostic_updater::DiagnosticStatusWrapper& stat, const StreamStatus& s)
{
  stat.add("refused range messages: zero stamp", s.zero_stamps);
  stat.add("refused range messages: stamped ahead of ROS time (max_stamp_ahead)", s.ahead_stamps);
  stat.add("range messages dropped as stale (later than the reorder window, or strays far behind)", s.late_messages);
  stat.add("reorder window (s)", s.reorder_window);
  stat.add("refused odometry: stamp not advancing", s.odometry_refused);
  stat.add("odometry poses held", s.odometry_track);
}
}  // namespace

NodeDiagnostics::NodeDiagnostics(const Config& config, const NoveltyPipeline& pipeline)
  : config_(config), pipeline_(pipeline), last_message_wall_(ros::WallTime::now()),
    anchor_last_wall_(pipeline.anchors().size(), ros::WallTime::now()),
    stats_at_last_report_(pipeline.anchorStatistics()), last_report_wall_(ros::WallTime::now())
{
}

void NodeDiagnostics::recordMessage(const PipelineOutput& out, ros::WallTime received, ros::Time stamp)
{
  if (filter_us_.size() < 100000)  // bounded even if diagnostics stop
    filter_us_.push_back(1e6 * (ros::WallTime::now() - received).toSec());
  for (const RangeOutcome& r : out.ranges)
  {
    if (std::isfinite(r.nis))
    {
      nis_sum_ += r.nis;
      ++nis_count_;
    }
    if (r.rejection == RangeRejection::kNone || r.rejection == RangeRejection::kGated)
      if (const auto i = pipeline_.anchors().indexOf(r.anchor_id))
        anchor_last_wall_[*i] = received;
  }
  covariance_scale_ = out.covariance_scale;
  range_errors_ = out.range_errors;
  odometry_errors_ = out.odometry_errors;
  any_message_ = true;
  last_message_wall_ = received;
  last_range_stamp_ = stamp;
}

void NodeDiagnostics::recordCallback(ros::WallTime start)
{
  if (callback_us_.size() < 100000)  // bounded even if diagnostics stop
    callback_us_.push_back(1e6 * (ros::WallTime::now() - start).toSec());
}

void NodeDiagnostics::addCallbackTimes(diagnostic_updater::DiagnosticStatusWrapper& stat)
{
  auto add = [&stat](std::vector<double>& us, const std::string& what) {
    if (us.empty())
      return;
    std::sort(us.begin(), us.end());
    auto pct = [&us](double p) { return us[static_cast<std::size_t>(p * static_cast<double>(us.size() - 1))]; };
    stat.add(what + " p50 (us)", pct(0.5));
    stat.add(what + " p99 (us)", pct(0.99));
    stat.add(what + " max (us)", us.back());
    us.clear();
  };
  if (!callback_us_.empty())
    stat.add("callbacks (since last report)", callback_us_.size());
  add(callback_us_, "callback time");
  add(filter_us_, "filter time");  // the pipeline's share of the callback
}

void NodeDiagnostics::reportFilter(diagnostic_updater::DiagnosticStatusWrapper& stat, const std::string& model_error,
                                   const FrameStatus& frames, const StreamStatus& stream)
{
  const PipelineCounters& c = pipeline_.counters();
  const double silence = secondsSinceLastMessage();
  stat.summary(DiagnosticStatus::OK, pipeline_.initialised() ? "tracking" : "not initialised");
  if (!pipeline_.initialised() && c.ambiguous_fixes > ambiguous_reported_)
    stat.mergeSummary(DiagnosticStatus::WARN, "initial fix ambiguous (a mirror fix explains the ranges as well): "
                                              "waiting for motion or more anchors");
  else if (!pipeline_.initialised() && any_message_)
    stat.mergeSummary(DiagnosticStatus::WARN, "waiting for ranges from 3 anchors");
  ambiguous_reported_ = c.ambiguous_fixes;
  if (silence > config_.node.input_error_timeout)
    stat.mergeSummary(DiagnosticStatus::ERROR, "no range message");
  else if (silence > config_.node.input_timeout)
    stat.mergeSummary(DiagnosticStatus::WARN, "no range message");
  if (!model_error.empty())
    stat.mergeSummary(DiagnosticStatus::ERROR, "model not usable: " + model_error);
  if (c.divergence_resets > divergences_reported_)
    stat.mergeSummary(DiagnosticStatus::ERROR, "filter diverged and was reset");
  divergences_reported_ = c.divergence_resets;
  if (!frames.problem.empty())
    stat.mergeSummary(DiagnosticStatus::WARN, frames.problem);
  const bool odometry_model = pipeline_.params().motion_model == MotionModel::kOdometry;
  if (odometry_model && pipeline_.initialised() && frames.odometry_missing)
    stat.mergeSummary(DiagnosticStatus::WARN, "no odometry: predicting with constant velocity");
  else if (odometry_model && pipeline_.initialised() && c.odometry_engagements == 0)
    stat.mergeSummary(DiagnosticStatus::WARN, "odometry model waiting for the heading (constant velocity until then)");
  stat.add("initialised", pipeline_.initialised());
  stat.add("motion model", toString(pipeline_.params().motion_model));
  stat.add("motion (last estimate)", toString(frames.motion));
  if (odometry_model)
  {
    stat.add("odometry epochs", c.odometry_epochs);
    stat.add("odometry engagements (heading fixed)", c.odometry_engagements);
    stat.add("epochs without odometry", c.odometry_missing);
    stat.add("fallbacks to constant velocity", c.odometry_fallbacks);
  }
  stat.add("mode", toString(pipeline_.params().mode));
  stat.add("model loaded", pipeline_.hasModel());
  stat.add("model", config_.model.empty() ? "(none)" : config_.model);
  stat.add("seconds since last message", silence);
  stat.add("OpenCV threads (process-wide)", cv::getNumThreads());
  addFrames(stat, config_, frames);
  addStream(stat, stream);
  if (stream.zero_stamps + stream.ahead_stamps > stream_refused_reported_)
    stat.mergeSummary(DiagnosticStatus::WARN, "range messages with a bad stamp refused");
  if (stream.odometry_refused > odometry_refused_reported_)
    stat.mergeSummary(DiagnosticStatus::WARN, "odometry with a stamp that does not advance refused");
  stream_refused_reported_ = stream.zero_stamps + stream.ahead_stamps;
  odometry_refused_reported_ = stream.odometry_refused;
  if (config_.node.input_type == "range")
    stat.add("ranges outside [min_range, max_range]", ranges_outside_limits_);
  stat.add("mean NIS (since last report)", nis_count_ ? nis_sum_ / static_cast<double>(nis_count_) : 0.0);
  nis_sum_ = 0.0;
  nis_count_ = 0;
  stat.add("covariance scale (recent mean NIS, covariance_scaling)", covariance_scale_);
  addCallbackTimes(stat);
  addCounters(stat, c);
  addDriftSummary(stat);
  addErrorStates(stat);
}

void NodeDiagnostics::addDriftSummary(diagnostic_updater::DiagnosticStatusWrapper& stat) const
{
  std::string drifting;
  for (std::size_t a = 0; a < pipeline_.anchorDrift().size(); ++a)
    if (pipeline_.anchorDrift()[a].drifting)
      drifting += (drifting.empty() ? "" : ", ") + config_.anchors[a].id;
  stat.add("anchors drifting (drift monitor)", drifting.empty() ? "none" : drifting);
  if (!drifting.empty())
    stat.mergeSummary(DiagnosticStatus::WARN, "ranges off the calibration (drift): " + drifting);
}

void NodeDiagnostics::addDrift(const AnchorDrift& d, const std::string& id, double window,
                               diagnostic_updater::DiagnosticStatusWrapper& stat)
{
  if (d.drifting)
  {
    char text[320];
    std::snprintf(text, sizeof(text),
                  "%s: ranges %+.2f m off the calibration (mean innovation over %.0f s, limit %.2f m) since %.1f: "
                  "moved, re-mounted, an obstacle in front of it, or its antenna delay changed; recalibrate "
                  "(doc/on-a-robot.md)", id.c_str(), d.mean_innovation, window, d.limit, d.since);
    stat.mergeSummary(DiagnosticStatus::WARN, text);
  }
  stat.add("drift: mean innovation (m, over drift_window)", d.judged ? d.mean_innovation : std::nan(""));
  stat.add("drift: mean NIS (over drift_window)", d.judged ? d.mean_nis : std::nan(""));
  stat.add("drift: limit (m)", d.limit);
  stat.add("drift: drifting", d.drifting);
  stat.add("drift: alarms", d.alarms);
}

void NodeDiagnostics::addRangeError(const RangeErrorEstimate& e, const std::string& id, double prior_sd,
                                    diagnostic_updater::DiagnosticStatusWrapper& stat)
{
  const double bound = kPriorBoundSigmas * prior_sd;
  if (e.estimated && outsidePriorBound(e.error, prior_sd))
  {
    char text[320];
    std::snprintf(text, sizeof(text),
                  "%s: range error %+.2f m outside its prior's 99 %% bound (+-%.2f m, %.3f x range_error_sigma): a "
                  "moved antenna, a new reflector or obstacle; recalibrate if it stays (doc/on-a-robot.md)",
                  id.c_str(), e.error, bound, kPriorBoundSigmas);
    stat.mergeSummary(DiagnosticStatus::WARN, text);
  }
  stat.add("range error (m)", e.estimated ? e.error : std::nan(""));
  stat.add("range error sd (m)", e.estimated ? std::sqrt(e.variance) : std::nan(""));
  stat.add("range error 99 % bound (m)", bound);
}

void NodeDiagnostics::addOdometryErrors(const OdometryErrorEstimate& e, const ErrorPriors& priors,
                                        diagnostic_updater::DiagnosticStatusWrapper& stat)
{
  if (!e.estimated)
    return;
  struct Shown
  {
    const char* name;  // as the WARN names it
    const char* unit;
    double scale;      // SI -> shown unit
    double value, variance, prior_sd;
    const char* key;   // the prior's parameter
    const char* causes;
  };
  const double deg_per_min = 60.0 * 180.0 / M_PI;  // rad/s -> deg/min
  const Shown shown[] = {
      {"odometry distance scale", "%", 100.0, e.distance_scale, e.distance_scale_variance, priors.distance_scale,
       "odometry_scale_sigma", "a flat or worn tyre, another wheel, a heavy load, a slipping floor"},
      {"odometry turn scale", "%", 100.0, e.turn_scale, e.turn_scale_variance, priors.turn_scale,
       "odometry_turn_scale_sigma", "unequal tyres, a changed wheelbase, a slipping floor"},
      {"odometry heading drift", "deg/min", deg_per_min, e.heading_drift, e.heading_drift_variance,
       priors.heading_drift, "odometry_drift_sigma", "unequal wheels, a gyro bias"}};
  for (const Shown& s : shown)
  {
    if (outsidePriorBound(s.value, s.prior_sd))
    {
      char text[320];
      std::snprintf(text, sizeof(text),
                    "%s %+.2f %s outside its prior's 99 %% bound (+-%.2f %s, %.3f x %s): %s", s.name,
                    s.scale * s.value, s.unit, s.scale * kPriorBoundSigmas * s.prior_sd, s.unit, kPriorBoundSigmas,
                    s.key, s.causes);
      stat.mergeSummary(DiagnosticStatus::WARN, text);
    }
    stat.add(std::string(s.name) + " (" + s.unit + ")", s.scale * s.value);
    stat.add(std::string(s.name) + " sd (" + s.unit + ")", s.scale * std::sqrt(s.variance));
  }
}

void NodeDiagnostics::addErrorStates(diagnostic_updater::DiagnosticStatusWrapper& stat) const
{
  const ErrorPriors priors = errorPriors(pipeline_.params());
  if (!range_errors_.empty())
  {
    std::string outside;
    for (std::size_t a = 0; a < range_errors_.size() && a < config_.anchors.size(); ++a)
      if (range_errors_[a].estimated && outsidePriorBound(range_errors_[a].error, priors.range_error))
        outside += (outside.empty() ? "" : ", ") + config_.anchors[a].id;
    stat.add("anchors whose range error is outside its prior's 99 % bound", outside.empty() ? "none" : outside);
    if (!outside.empty())
      stat.mergeSummary(DiagnosticStatus::WARN, "range error outside its prior's 99 % bound: " + outside);
  }
  addOdometryErrors(odometry_errors_, priors, stat);
}

void NodeDiagnostics::reportAnchor(std::size_t anchor, diagnostic_updater::DiagnosticStatusWrapper& stat)
{
  const AnchorStatistics& s = pipeline_.anchorStatistics()[anchor];
  AnchorStatistics& before = stats_at_last_report_[anchor];
  const ros::WallTime now = ros::WallTime::now();
  const double dt = std::max((now - last_report_wall_).toSec(), 1e-3);
  const double rate = static_cast<double>(s.received - before.received) / dt;
  const std::uint64_t n_scores = s.score_count - before.score_count;
  const double mean_score = n_scores ? (s.score_sum - before.score_sum) / static_cast<double>(n_scores)
                                     : std::numeric_limits<double>::quiet_NaN();
  const double age = s.has_range ? (now - anchor_last_wall_[anchor]).toSec() : std::numeric_limits<double>::infinity();
  stat.summary(DiagnosticStatus::OK, "ranging");
  if (!s.has_range)
    stat.summary(DiagnosticStatus::WARN, "no valid range yet");
  else if (age > config_.node.anchor_timeout)
    stat.summary(DiagnosticStatus::WARN, "stale: no valid range for " + std::to_string(age) + " s");
  stat.add("age of last range (s)", age);
  stat.add("rate (Hz)", rate);
  stat.add("last range stamp", s.last_stamp);
  stat.add("mean score (since last report)", mean_score);
  stat.add("last score", s.last_score);
  stat.add("received", s.received);
  stat.add("used", s.used);
  stat.add("variance raised by the consistency check (innovations larger than the variances say)", s.inconsistent);
  for (std::size_t i = 1; i < kNumRangeRejections; ++i)
    stat.add(std::string("rejected ") + toString(static_cast<RangeRejection>(i)), s.rejected[i]);
  addDrift(pipeline_.anchorDrift()[anchor], config_.anchors[anchor].id, pipeline_.params().drift_window, stat);
  if (anchor < range_errors_.size())
    addRangeError(range_errors_[anchor], config_.anchors[anchor].id, errorPriors(pipeline_.params()).range_error,
                  stat);
  before = s;
  // The updater runs the anchor tasks in order, after the filter's: the report period
  // ends with the last anchor.
  if (anchor + 1 == stats_at_last_report_.size())
    last_report_wall_ = now;
}
}  // namespace uwb_novelty_ekf
