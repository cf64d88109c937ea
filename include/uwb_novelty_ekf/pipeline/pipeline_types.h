// What flows through the pipeline's stages for one message: the ranges in, what became
// of each (RangeOutcome), the message's outcome and estimate (PipelineOutput), and the
// counters the drivers' diagnostics show.
#pragma once

#include "uwb_novelty_ekf/configuration/parameters.h"
#include "uwb_novelty_ekf/geometry/base_frame.h"

#include <Eigen/Core>

#include <array>
#include <cstdint>
#include <string>
#include <vector>

namespace uwb_novelty_ekf
{
/// The robot's odometry for one range epoch: the base's pose in the odom frame at `stamp`
/// (the ranges' stamp, interpolated between odometry messages, or the latest odometry
/// when it is a little older: drivers use OdometryTrack::at with odom_max_age).
struct OdometryPose
{
  Pose2D pose;
  double stamp = 0.0;
};

/// Why a range was not used. Counted per cause, per anchor and in total.
enum class RangeRejection : std::uint8_t
{
  kNone = 0,
  kNonFinite,       ///< NaN or inf
  kNonPositive,     ///< <= 0
  kAboveMaxRange,   ///< > max_range
  kUnknownAnchor,   ///< id not in the configuration
  kDuplicateAnchor, ///< a second range from the same anchor in one message (the first is kept)
  kStaleStamp,      ///< message older than the previous one (out of order)
  kInvalidStamp,    ///< message stamp not finite
  kGated,           ///< innovation gate (NIS above gate_threshold)
  kCount
};
constexpr std::size_t kNumRangeRejections = static_cast<std::size_t>(RangeRejection::kCount);
/// snake_case name of a cause ("non_finite", "gated", ...), as shown by diagnostics.
const char* toString(RangeRejection cause);

struct RangeInput
{
  std::string anchor_id;
  double range = 0.0;  ///< m, raw
};

/// What the pipeline made of one range: the content of one NoveltyScores entry.
/// Fields that were not computed are NaN (every field of a range whose anchor is unknown
/// or whose value is invalid; score and reconstruction in static mode).
struct RangeOutcome
{
  std::string anchor_id;
  double range = 0.0;          ///< m, raw input
  double reconstructed = 0.0;  ///< m, autoencoder reconstruction
  double score = 0.0;          ///< normalised units
  double effective_score = 0.0;  ///< the score the maps used (smoothed per anchor; = score without smoothing)
  double variance = 0.0;       ///< m^2 used in the update
  double bias = 0.0;           ///< m subtracted from the range
  double nis = 0.0;            ///< normalised innovation squared of the update (NaN if none)
  double innovation = 0.0;     ///< m, range minus the range predicted by the anchor's error model, (1 + anchor_scale) x distance + bias (NaN if none)
  bool down_weighted = false;  ///< the robust weighting inflated `variance` for this update
  bool inconsistent = false;   ///< the anchor's recent mean NIS was above consistency_threshold: `variance` raised
  bool used = false;           ///< applied in an update or in the initialisation
  RangeRejection rejection = RangeRejection::kNone;
};

enum class MessageOutcome
{
  kUpdated,                 ///< predicted to the stamp and updated (or predicted only, if no range was valid)
  kInitialised,             ///< this message completed the initialisation
  kAwaitingInitialisation,  ///< valid ranges buffered; fewer than 3 anchors so far
  kEmpty,                   ///< no range at all: filter untouched
  kStaleStamp,              ///< older than the previous message: filter untouched
  kInvalidStamp,            ///< non-finite stamp: filter untouched
};
const char* toString(MessageOutcome outcome);

struct PipelineOutput
{
  double stamp = 0.0;
  MessageOutcome outcome = MessageOutcome::kEmpty;
  bool reset_by_time_jump = false;  ///< the filter was reset before this message (looping bag)
  bool reset_by_divergence = false; ///< the filter was reset after this message
  bool reset_by_recovery = false;   ///< most ranges disagreed (recovery_timeout): re-initialised
  /// the prediction to this message was too uncertain for a linearised update (after a
  /// gap in the ranges): re-initialised from this message's ranges (or awaiting them)
  bool reset_by_gap = false;
  bool initialised = false;
  /// Which model predicted this estimate: odometry only while motion_model is odometry,
  /// the heading is known and this epoch had odometry.
  MotionModel motion = MotionModel::kConstantVelocity;
  Eigen::Vector4d state = Eigen::Vector4d::Zero();       ///< the tag's [x, y, vx, vy], world frame
  /// the filter's, times covariance_scale, plus the ranges' curvature and the range error
  /// model's undetermined part in the position block (PipelineParams::curvature_inflation,
  /// range_model_uncertainty; also in base.covariance)
  Eigen::Matrix4d covariance = Eigen::Matrix4d::Zero();
  double covariance_scale = 1.0;  ///< >= 1: the recent mean NIS (covariance_scaling), 1 when off
  std::vector<RangeOutcome> ranges;  ///< one per input range, input order
  /// The robot's base (valid while initialised): with the constant-velocity model the tag's
  /// estimate turned into the base's by BaseFrameEstimator (heading from the odometry given
  /// to process(), lever arm, world -> odom); with the odometry model, once it is engaged,
  /// the filter's own pose and heading (covariance times covariance_scale).
  BaseEstimate base;
  /// With range error states (range_error_sigma > 0): each anchor's estimated range error
  /// and its variance (the filter's, not scaled), in the anchors' order; empty without.
  std::vector<RangeErrorEstimate> range_errors;
  OdometryErrorEstimate odometry_errors;
};

/// What the drift monitor (DriftMonitor) says about one anchor: its ranges against the
/// calibration over the last drift_window.
struct AnchorDrift
{
  bool judged = false;           ///< the window holds drift_window / 2 of this anchor's ranges
  double mean_innovation = 0.0;  ///< m, over the window: the range minus what the calibration predicts
  double mean_nis = 0.0;         ///< over the window (each NIS clipped at kNisClip); about 1 when the ranges fit
  double limit = 0.0;            ///< m, drift_threshold x the nominal range sigma
  bool drifting = false;         ///< |mean_innovation| > limit
  double since = 0.0;            ///< stamp at which the current drift began
  double first_alarm = 0.0;      ///< stamp at which it first began to drift (with alarms > 0)
  double largest = 0.0;          ///< m, the judged mean innovation of the largest magnitude so far
  std::uint64_t alarms = 0;      ///< times this anchor began to drift
};

struct AnchorStatistics
{
  std::uint64_t received = 0;  ///< ranges naming this anchor, valid or not
  std::uint64_t used = 0;
  /// updates whose variance the consistency check raised (the anchor's recent innovations
  /// larger than its variances said: a persistent NLoS path, a moved anchor)
  std::uint64_t inconsistent = 0;
  std::array<std::uint64_t, kNumRangeRejections> rejected{};
  double last_stamp = 0.0;     ///< stamp of the last valid range
  bool has_range = false;
  double last_score = 0.0;     ///< NaN in static mode
  double score_sum = 0.0;      ///< sum of scores of valid ranges (for a running mean)
  std::uint64_t score_count = 0;
};

struct PipelineCounters
{
  std::uint64_t messages = 0;
  std::uint64_t empty_messages = 0;
  std::uint64_t stale_messages = 0;
  std::uint64_t invalid_stamp_messages = 0;
  std::uint64_t initialisations = 0;
  std::uint64_t time_jump_resets = 0;
  std::uint64_t divergence_resets = 0;
  std::uint64_t recovery_resets = 0;  ///< re-initialisations by the recovery rule
  std::uint64_t gap_resets = 0;       ///< re-initialisations after a prediction too uncertain to update
  std::uint64_t ambiguous_fixes = 0;  ///< initial fixes held back: a mirror fix explained the ranges as well
  std::uint64_t internal_errors = 0;  ///< exceptions caught inside process() (should stay 0)
  /// motion_model odometry: epochs predicted by the odometry, switches to the odometry
  /// model (heading fixed), epochs that had no odometry (predicted with constant
  /// velocity), and of those the ones that ended an odometry-driven stretch (fallbacks).
  std::uint64_t odometry_epochs = 0;
  std::uint64_t odometry_engagements = 0;
  std::uint64_t odometry_missing = 0;
  std::uint64_t odometry_fallbacks = 0;
  std::array<std::uint64_t, kNumRangeRejections> rejected{};  ///< all anchors, known or not
};

}  // namespace uwb_novelty_ekf
