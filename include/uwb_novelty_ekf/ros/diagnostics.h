// The nodelet's diagnostics: the statistics between two reports (wall-clock ages, NIS,
// callback durations, the counters at the last report) and the filter and per-anchor
// statuses made of them and of the pipeline's own counters.
#pragma once

#include "uwb_novelty_ekf/configuration/config_file.h"
#include "uwb_novelty_ekf/pipeline/pipeline.h"
#include "uwb_novelty_ekf/ros/error_estimates.h"

#include <diagnostic_updater/DiagnosticStatusWrapper.h>
#include <ros/time.h>

#include <cstdint>
#include <string>
#include <vector>

namespace uwb_novelty_ekf
{
/// The frames' state for the latest estimate, as the ROS layer saw it.
struct FrameStatus
{
  std::string problem;  ///< why odom -> base was not usable ("" = fine): WARN
  std::uint64_t odom_at_stamp = 0, odom_latest_used = 0, odom_missing = 0;
  bool heading_known = false, lever_arm_applied = false;
  MotionModel motion = MotionModel::kConstantVelocity;  ///< the model that predicted the last estimate
  bool odometry_missing = false;  ///< motion_model odometry: the last message had no odometry
};

/// What the nodelet refused of the input stream before the pipeline, and the order it
/// restored.
struct StreamStatus
{
  std::uint64_t zero_stamps = 0;      ///< range messages stamped 0 (a driver that sets no stamp)
  std::uint64_t ahead_stamps = 0;     ///< stamped more than max_stamp_ahead after ROS time
  std::uint64_t late_messages = 0;    ///< older than a message already processed (beyond the reorder window)
  std::uint64_t odometry_refused = 0; ///< odometry whose stamp did not advance
  std::size_t odometry_track = 0;     ///< odometry poses held for interpolation
  double reorder_window = 0.0;        ///< s, in force
};

/// Not thread-safe: the ROS layer calls it under the lock it holds for the pipeline.
class NodeDiagnostics
{
public:
  /// Keeps references to both: they outlive it (members of the same NoveltyEkfRos).
  NodeDiagnostics(const Config& config, const NoveltyPipeline& pipeline);

  /// After each processed message: its outcome, when it arrived (wall clock, just before
  /// the pipeline ran: the time since is the filter's share of the callback), its stamp.
  void recordMessage(const PipelineOutput& out, ros::WallTime received, ros::Time stamp);
  /// The range callback took from `start` until now.
  void recordCallback(ros::WallTime start);
  /// A sensor_msgs/Range outside [min_range, max_range]; returns the count so far.
  std::uint64_t recordRangeOutsideLimits() { return ranges_outside_limits_ += 1; }

  bool anyMessage() const { return any_message_; }
  double secondsSinceLastMessage() const { return (ros::WallTime::now() - last_message_wall_).toSec(); }
  ros::Time lastRangeStamp() const { return last_range_stamp_; }

  void reportFilter(diagnostic_updater::DiagnosticStatusWrapper& stat, const std::string& model_error,
                    const FrameStatus& frames, const StreamStatus& stream);
  void reportAnchor(std::size_t anchor, diagnostic_updater::DiagnosticStatusWrapper& stat);
  /// The anchors the drift monitor says drift (the filter's status: WARN naming them).
  void addDriftSummary(diagnostic_updater::DiagnosticStatusWrapper& stat) const;
  /// The drift monitor's verdict on one anchor: WARN naming it and the size of the change.
  static void addDrift(const AnchorDrift& drift, const std::string& id, double window,
                       diagnostic_updater::DiagnosticStatusWrapper& stat);
  /// With range error states: the anchor's estimated range error and its sd (NaN before
  /// it has a state) and its prior's 99 % bound; WARN naming the anchor when the error is
  /// outside the bound (outsidePriorBound with range_error_sigma).
  static void addRangeError(const RangeErrorEstimate& error, const std::string& id, double prior_sd,
                            diagnostic_updater::DiagnosticStatusWrapper& stat);
  /// When the odometry's errors are estimated: each in % (scales) or deg/min (drift) with
  /// its sd; WARN naming each that is outside its prior's 99 % bound (a prior of 0, or a
  /// key the parameters do not have, is not checked).
  static void addOdometryErrors(const OdometryErrorEstimate& errors, const ErrorPriors& priors,
                                diagnostic_updater::DiagnosticStatusWrapper& stat);
  /// The filter's status: the anchors whose range error is outside its prior's bound (WARN
  /// naming them), and the odometry's errors (addOdometryErrors).
  void addErrorStates(diagnostic_updater::DiagnosticStatusWrapper& stat) const;

private:
  void addCallbackTimes(diagnostic_updater::DiagnosticStatusWrapper& stat);

  const Config& config_;
  const NoveltyPipeline& pipeline_;
  ros::WallTime last_message_wall_;
  bool any_message_ = false;
  ros::Time last_range_stamp_;
  std::vector<ros::WallTime> anchor_last_wall_;  // per anchor: last valid range received
  std::vector<AnchorStatistics> stats_at_last_report_;
  ros::WallTime last_report_wall_;
  double nis_sum_ = 0.0;
  std::uint64_t nis_count_ = 0;
  double covariance_scale_ = 1.0;  // of the last message
  std::vector<RangeErrorEstimate> range_errors_;  // of the last message (empty: not modelled)
  OdometryErrorEstimate odometry_errors_;         // of the last message
  std::uint64_t divergences_reported_ = 0;
  std::uint64_t ambiguous_reported_ = 0;  // held-back initial fixes seen by the last status
  std::uint64_t stream_refused_reported_ = 0, odometry_refused_reported_ = 0;  // WARN while they grow
  std::uint64_t ranges_outside_limits_ = 0;
  // Durations since the last report (us): the whole range callback, and the pipeline in it
  // (the rest is building and publishing the outputs and tf).
  std::vector<double> callback_us_, filter_us_;
};
}  // namespace uwb_novelty_ekf
