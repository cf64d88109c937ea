// The per-message pipeline: the one class that the nodelet, the node and the offline
// replay tool drive. Validate ranges -> autoencoder novelty scores -> variance and bias
// per range -> predict to the stamp -> one EKF update per range.
#pragma once

#include "uwb_novelty_ekf/anchors.h"
#include "uwb_novelty_ekf/autoencoder.h"
#include "uwb_novelty_ekf/base_frame.h"
#include "uwb_novelty_ekf/novelty_mapping.h"
#include "uwb_novelty_ekf/odometry_ekf.h"
#include "uwb_novelty_ekf/range_ekf.h"

#include <Eigen/Core>

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace uwb_novelty_ekf
{
enum class FilterMode
{
  kStatic,       ///< fixed variance (static_variance), no bias, no autoencoder: the paper's baseline
  kNoveltyCov,   ///< variance from the novelty score, no bias
  kNoveltyFull,  ///< variance and bias from the novelty score: the paper's Nov-EKF
};
const char* toString(FilterMode mode);
/// "static" | "novelty_cov" | "novelty_full"; throws ConfigError otherwise.
FilterMode parseFilterMode(const std::string& name);

/// How the filter predicts between range epochs (configuration key motion_model).
enum class MotionModel
{
  kConstantVelocity,  ///< RangeEkf: the tag's [x, y, vx, vy], white acceleration (the paper's; the default)
  kOdometry,          ///< OdometryEkf: the base's [x, y, yaw], driven by the robot's wheel odometry
};
const char* toString(MotionModel model);
/// "constant_velocity" | "odometry"; throws ConfigError otherwise.
MotionModel parseMotionModel(const std::string& name);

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

struct PipelineParams
{
  FilterMode mode = FilterMode::kNoveltyFull;
  EkfParams ekf;                 ///< accel_noise_density, tag_height, gate_threshold
  NoveltyMappingParams mapping;  ///< score -> variance, score -> bias
  double static_variance = 0.01;       ///< m^2, range variance in static mode (paper: 0.01)
  double static_bias = 0.0;            ///< m, constant bias subtracted in static mode (paper: none)
  double max_range = 100.0;            ///< m, longer ranges are rejected
  double time_jump_reset = 1.0;        ///< s, a stamp this much older than the last one resets the filter
  double init_window = 1.0;            ///< s, ranges of different messages combined for initialisation
  double init_velocity_stddev = 1.0;   ///< m/s, initial velocity uncertainty
  double divergence_variance = 1.0e4;  ///< m^2, position variance (trace) above which the filter re-initialises
  /// s: when most ranges (a share decaying with this time constant, below one half) were
  /// gated or down-weighted, the estimate disagrees with most anchors: the filter
  /// re-initialises by trilateration of each anchor's latest range instead of waiting for
  /// the covariance to grow (one blocked anchor of four or more never triggers it). Not
  /// sooner than this long after an initialisation. 0 disables it (the paper).
  double recovery_timeout = 2.0;
  /// s: the reported covariance (PipelineOutput::covariance, covariance()) is the filter's
  /// own times the mean NIS of the recent ranges when that mean is above 1: an a-posteriori
  /// variance factor, averaged with this time constant, each NIS clipped at 25 (5 sigma)
  /// so that one gross outlier counts as no more than that. When the ranges disagree with
  /// the estimate more than their variances say (biased NLoS ranges that the maps under-
  /// rate, two blocked anchors of four), the reported uncertainty grows with the
  /// disagreement. The estimate, the gate and the weighting are unchanged. 0 disables it
  /// (the paper).
  double covariance_scaling = 2.0;
  /// s: the innovation agreement (EkfParams::innovation_agreement) compares a raised
  /// novelty variance with each anchor's recent innovations, averaged with this time
  /// constant, instead of the range's own innovation alone. Why: with four anchors one
  /// epoch cannot say which of two confounded anchors is blocked (score_sharing), and the
  /// autoencoder may score the wrong one. The blocked anchor's innovations have been large
  /// since the obstacle appeared; the other's were small until the estimate began to
  /// follow the blocked one. The memory keeps the history that tells them apart, so the
  /// shared score de-weights the anchor whose innovations say it is off, and not the
  /// anchor that was right. Restarted at every (re)initialisation. 0: the single
  /// innovation (as before; the paper has no agreement at all).
  double agreement_memory = 1.0;
  /// m, per anchor in the anchors' order (empty: none): each anchor's constant range
  /// offset (antenna-delay residual), removed from its ranges in every mode; the mode's
  /// own bias (static_bias, or the novelty bias) comes on top. Calibrated by the trainer.
  std::vector<double> anchor_bias;
  /// constant_velocity (default) or odometry. With odometry the filter starts as the
  /// constant-velocity one, switches to OdometryEkf once the ranges have fixed the heading
  /// (BaseFrameEstimator's fit of the odom frame, with its variance), and falls back to the
  /// constant-velocity prediction for as long as an epoch has no odometry.
  MotionModel motion_model = MotionModel::kConstantVelocity;
  /// The odometry model's noise (its four terms are scalar parameters, odometry_noise_*).
  OdometryNoise odometry_noise;

  /// Throws ConfigError naming the first invalid parameter: outside its bounds
  /// (scalarParameters()), or score_saturation <= score_nominal, variance_max < variance_min.
  void validate() const;
  /// validate(), and anchor_bias empty or one value per anchor.
  void validateFor(std::size_t anchor_count) const;
  /// anchor_bias[a], 0 when anchor_bias is empty.
  double anchorBias(std::size_t a) const { return anchor_bias.empty() ? 0.0 : anchor_bias[a]; }
};

/// dynamic_reconfigure level bits of cfg/NoveltyEkf.cfg: which part of the filter a change
/// touches (all of them apply from the next range message). kNotReconfigurable: the key is
/// read at start-up only.
enum ReconfigureLevel : int
{
  kNotReconfigurable = 0,
  kLevelMode = 1,
  kLevelMapping = 2,
  kLevelStatic = 4,
  kLevelProcess = 8,
  kLevelGate = 16,
};

/// One scalar (real-valued) parameter of PipelineParams: its configuration key, its
/// valid closed range, where it lives, and what a user reads about it. The one table of
/// them serves validate(), the configuration's key-by-key access, paper_defaults, the
/// sidecar's calibration keys, dynamic_reconfigure's ranges in the ROS layer, and
/// list_parameters (the README's table); tests check cfg/NoveltyEkf.cfg against it.
/// The bounds keep every product of the filter far from overflow and underflow; they are
/// orders of magnitude beyond any sensible value.
struct ScalarParameter
{
  const char* key;
  double min, max;
  double& (*field)(PipelineParams&);
  const char* unit;  ///< "m", "m^2", "s", ...; "" when dimensionless
  const char* doc;   ///< one line
  int level;         ///< ReconfigureLevel
  double paper;      ///< the paper's value, which paper_defaults restores; NaN: not one of its constants
  bool calibrated;   ///< a model's site calibration (its sidecar) may set it
  double get(const PipelineParams& p) const { return field(const_cast<PipelineParams&>(p)); }
  /// The default: the value in a default-constructed PipelineParams (its initialisers).
  double defaultValue() const { return get(PipelineParams{}); }
  bool isPaperConstant() const { return paper == paper; }  // not NaN
};
const std::vector<ScalarParameter>& scalarParameters();
/// The entry of `key`, nullptr if `key` is not a scalar parameter of PipelineParams.
const ScalarParameter* findScalarParameter(const std::string& key);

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
  double innovation = 0.0;     ///< m, corrected range minus predicted range (NaN if none)
  bool down_weighted = false;  ///< the robust weighting inflated `variance` for this update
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
  bool initialised = false;
  /// Which model predicted this estimate: odometry only while motion_model is odometry,
  /// the heading is known and this epoch had odometry.
  MotionModel motion = MotionModel::kConstantVelocity;
  Eigen::Vector4d state = Eigen::Vector4d::Zero();       ///< the tag's [x, y, vx, vy], world frame
  Eigen::Matrix4d covariance = Eigen::Matrix4d::Zero();  ///< the filter's, times covariance_scale
  double covariance_scale = 1.0;  ///< >= 1: the recent mean NIS (covariance_scaling), 1 when off
  std::vector<RangeOutcome> ranges;  ///< one per input range, input order
  /// The robot's base (valid while initialised): with the constant-velocity model the tag's
  /// estimate turned into the base's by BaseFrameEstimator (heading from the odometry given
  /// to process(), lever arm, world -> odom); with the odometry model, once it is engaged,
  /// the filter's own pose and heading (covariance times covariance_scale).
  BaseEstimate base;
};

struct AnchorStatistics
{
  std::uint64_t received = 0;  ///< ranges naming this anchor, valid or not
  std::uint64_t used = 0;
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

class NoveltyPipeline
{
public:
  /// Throws ConfigError for invalid parameters, or a novelty mode without a model, and
  /// ModelError when the model's anchors differ from `anchors`.
  /// `base`: the tag's lever arm and the heading fit (BaseFrameEstimator) that turn the
  /// estimate into the base's (PipelineOutput::base).
  NoveltyPipeline(AnchorSet anchors, const PipelineParams& params, std::optional<Autoencoder> model,
                  const BaseFrameParams& base = BaseFrameParams{});

  /// Replaces the parameters from the next message on (validated as in the constructor;
  /// on error nothing changes). The filter state is kept.
  void setParams(const PipelineParams& params);
  const PipelineParams& params() const { return params_; }

  /// Processes one ranging epoch. `odom`: the robot's odometry for it (nullopt: none, or
  /// none recent enough; non-finite values, coordinates beyond 1e6 m or a stamp more than
  /// 1 s from `stamp` count as none); it gives the base its heading, and with motion_model
  /// odometry it predicts the epoch. Never throws; the returned reference is valid until the next
  /// call. Not thread-safe: drivers serialise calls (and setParams) with a lock.
  const PipelineOutput& process(double stamp, const std::vector<RangeInput>& ranges,
                                const std::optional<OdometryPose>& odom = std::nullopt) noexcept;

  /// The estimate predicted to `stamp` without a range (not committed to the filter): for
  /// drivers that keep publishing while the input is silent, so that the covariance grows
  /// honestly. A prediction whose covariance exceeds divergence_variance resets the filter.
  /// Ignored before initialisation or for a stamp not after the last message. Never throws.
  const PipelineOutput& predictTo(double stamp, const std::optional<OdometryPose>& odom = std::nullopt) noexcept;

  /// Forgets the state: the next messages re-initialise by trilateration.
  void reset();
  /// Sets the position (velocity zero) with the given position covariance, as at `stamp`.
  /// Throws ConfigError for a non-finite pose or a covariance that is not positive definite.
  void resetToPose(double stamp, const Eigen::Vector2d& position, const Eigen::Matrix2d& position_covariance);

  /// The tag's offset in the base frame (a driver that learns it from tf); forgets the
  /// heading fit, and the odometry model starts again from the constant-velocity one.
  /// Throws ConfigError for an invalid offset.
  void setTagOffset(const Eigen::Vector2d& tag_offset);
  const BaseFrameParams& baseFrameParams() const { return heading_fit_.params(); }

  bool initialised() const { return initialised_; }
  bool hasModel() const { return model_.has_value(); }
  const AnchorSet& anchors() const { return anchors_; }
  const PipelineCounters& counters() const { return counters_; }
  const std::vector<AnchorStatistics>& anchorStatistics() const { return anchor_stats_; }
  /// Current estimate (as of the last processed message); the covariance as reported
  /// (times covariance_scale, see PipelineParams::covariance_scaling).
  /// The tag's [x, y, vx, vy] in the world frame, whichever model predicts.
  Eigen::Vector4d state() const;
  Eigen::Matrix4d covariance() const { return tagCovariance() * covariance_scale_; }

private:
  struct BufferedRange
  {
    bool valid = false;
    double range = 0.0;
    double stamp = 0.0;
  };

  void processUnchecked(double stamp, const std::vector<RangeInput>& ranges, const std::optional<OdometryPose>& odom);
  void processAccepted(double stamp, const std::vector<RangeInput>& ranges, const std::optional<OdometryPose>& odom);
  void validateRanges(const std::vector<RangeInput>& ranges);
  void rejectAll(const std::vector<RangeInput>& ranges, RangeRejection cause);
  void bufferRanges(double stamp);
  bool tryInitialise();
  void checkRecovery(double stamp);
  void computeNovelty();
  void updateFilter();
  void checkDivergence();  // resets (and counts) a non-finite or exploded estimate
  void recordStatistics(double stamp);
  bool usesModel() const { return params_.mode != FilterMode::kStatic; }

  AnchorSet anchors_;
  PipelineParams params_;
  std::optional<Autoencoder> model_;
  RangeEkf ekf_;
  // motion_model odometry: the odometry-driven filter, active once engaged; the
  // odometry of its last epoch, and the base's velocity it implied (base frame).
  OdometryEkf odometry_ekf_;
  bool odometry_active_ = false;
  OdometryPose last_odom_;
  Eigen::Vector2d odom_velocity_ = Eigen::Vector2d::Zero();
  double odom_yaw_rate_ = 0.0;
  double odom_velocity_variance_ = 0.0;
  BaseFrameEstimator heading_fit_;  // the heading (and, without the odometry model, the base)
  /// Starts the epoch in the model that predicts it (dt since the last message).
  void beginEpoch(double stamp, const std::optional<OdometryPose>& odom);
  /// The odometry filter takes over from the constant-velocity one at the base estimate.
  void engageOdometry(double yaw, double yaw_variance, const OdometryPose& odom);
  /// The constant-velocity filter takes over from the odometry one (no odometry).
  void fallBackToConstantVelocity();
  /// The odometry, or none when it is non-finite, beyond 1e6 m or more than 1 s from `stamp`.
  static std::optional<OdometryPose> usable(const std::optional<OdometryPose>& odom, double stamp);
  Eigen::Vector2d predictedTagPosition() const;
  double predictedRange(const Eigen::Vector3d& anchor) const;
  Eigen::Matrix4d tagCovariance() const;  // of the tag's [x, y, vx, vy], unscaled
  /// out_.base; `filter_odom`: the odometry the odometry filter's state is at (world ->
  /// odom), `odom`: this message's, for the heading fit.
  void updateBase(const std::optional<OdometryPose>& filter_odom, const std::optional<OdometryPose>& odom);
  bool initialised_ = false;
  bool has_last_stamp_ = false;
  double last_stamp_ = 0.0;
  // Decayed counts of ranges that agreed (neither gated nor down-weighted) and of all
  // ranges, for the recovery rule; since_stamp_: the last (re)initialisation.
  double agreeing_ = 0.0, ranges_seen_ = 0.0, recovery_stamp_ = 0.0, since_stamp_ = 0.0;
  void restartRecovery(double stamp);
  // Decayed sum and count of the clipped NIS of recent ranges (covariance_scaling).
  double nis_sum_ = 0.0, nis_count_ = 0.0, nis_stamp_ = 0.0, covariance_scale_ = 1.0;
  void updateCovarianceScale(double stamp);
  void restartInnovationHistory();
  void publishEstimate();  // out_'s state and (reported) covariance
  PipelineOutput out_;
  PipelineCounters counters_;
  std::vector<AnchorStatistics> anchor_stats_;
  std::vector<BufferedRange> init_buffer_;  // per anchor: its latest valid range within init_window
  // Per-message scratch, sized to the anchors once.
  std::vector<int> range_of_anchor_;        // index in out_.ranges of the valid range, or -1
  std::vector<std::size_t> anchor_of_range_;  // anchor index per out_.ranges entry (max: unknown id)
  std::vector<double> ae_input_, ae_reconstruction_, ae_scores_;
  // score_sharing: the scores after sharing, and each anchor's direction to the tag.
  std::vector<double> shared_scores_;
  std::vector<Eigen::Vector2d> directions_;
  /// The scores the maps read: ae_scores_, or shared_scores_ when score_sharing > 0.
  const std::vector<double>& shareScores();
  /// An exponential running mean of one anchor's values, stamped (score_smoothing,
  /// agreement_memory).
  struct RunningMean
  {
    bool valid = false;
    double value = 0.0, stamp = 0.0;
    /// Moves to `stamp` with time constant `tau` and returns the weight a new value gets
    /// (1 - exp(-dt / tau)); the first value, a clock jump or a silence longer than 10 tau
    /// restarts the mean at `restart` (weight 0).
    double advance(double stamp, double tau, double restart);
  };
  std::vector<RunningMean> smoothed_;  // per anchor (score_smoothing)
  std::vector<RunningMean> excess_memory_;  // per anchor, m^2 (agreement_memory)
  /// The anchor's excess memory moved to `stamp`: its address and the weight update()
  /// gives this range (nullptr without a memory: agreement_memory 0 or static mode).
  double* excessMemory(std::size_t anchor, double stamp, double& weight);
  double effectiveScore(std::size_t anchor, double score, double stamp);
};
}  // namespace uwb_novelty_ekf
