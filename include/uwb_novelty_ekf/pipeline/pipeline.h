// The per-message pipeline: the one class that the nodelet, the node and the offline
// replay tool drive. A message goes through its stages in order (process()):
//   range intake (stamp, validation) -> initialiser (trilateration window) ->
//   motion models (predict the epoch) -> novelty scorer (autoencoder, sharing, smoothing) ->
//   range weighting (variance and bias) -> update (one scalar EKF update per range) ->
//   health (covariance scaling, divergence, recovery) -> the base (heading, lever arm) ->
//   statistics.
// Each stage owns its state (src/core/pipeline/, one file each); this class only orders
// them and assembles the output.
#pragma once

#include "uwb_novelty_ekf/configuration/parameters.h"
#include "uwb_novelty_ekf/geometry/anchors.h"
#include "uwb_novelty_ekf/geometry/base_frame.h"
#include "uwb_novelty_ekf/novelty/autoencoder.h"
#include "uwb_novelty_ekf/pipeline/base_tracker.h"
#include "uwb_novelty_ekf/pipeline/health.h"
#include "uwb_novelty_ekf/pipeline/initialiser.h"
#include "uwb_novelty_ekf/pipeline/motion_models.h"
#include "uwb_novelty_ekf/pipeline/novelty_scorer.h"
#include "uwb_novelty_ekf/pipeline/pipeline_types.h"
#include "uwb_novelty_ekf/pipeline/range_curvature.h"
#include "uwb_novelty_ekf/pipeline/range_intake.h"
#include "uwb_novelty_ekf/pipeline/range_weighting.h"
#include "uwb_novelty_ekf/pipeline/statistics.h"

#include <Eigen/Core>

#include <optional>
#include <vector>

namespace uwb_novelty_ekf
{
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
  /// Swaps the autoencoder and the parameters that come with it (its sidecar's site
  /// calibration) from the next message on, and with `anchors` the anchors' positions
  /// (recalibrate re-surveys a moved one; the same ids in the same order); the filter's
  /// state is kept (a new model changes the scores, not where the robot is). Throws
  /// ModelError (the model's anchors differ) or ConfigError (invalid parameters, other
  /// anchor ids) with nothing changed.
  void replaceModel(Autoencoder model, const PipelineParams& params,
                    const std::optional<AnchorSet>& anchors = std::nullopt);

  /// Processes one ranging epoch. `odom`: the robot's odometry for it (nullopt: none, or
  /// none recent enough; non-finite values, coordinates beyond 1e6 m or a stamp more than
  /// 1 s from `stamp` count as none); it gives the base its heading, and with motion_model
  /// odometry it predicts the epoch. Never throws; the returned reference is valid until the next
  /// call. Not thread-safe: drivers serialise calls (and setParams) with a lock.
  const PipelineOutput& process(double stamp, const std::vector<RangeInput>& ranges,
                                const std::optional<OdometryPose>& odom = std::nullopt) noexcept;

  /// The estimate predicted to `stamp` without a range, committing nothing (the filter, the
  /// heading fit, the counters are as they were): for drivers that keep publishing while
  /// the input is silent, so that the covariance grows honestly. outcome kUpdated when
  /// there is a prediction to publish; kEmpty before initialisation, for a stamp not after
  /// the last message, or when the prediction has diverged. Never throws.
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
  const BaseFrameParams& baseFrameParams() const { return base_.params(); }

  bool initialised() const { return initialised_; }
  bool hasModel() const { return scorer_.hasModel(); }
  const AnchorSet& anchors() const { return anchors_; }
  const PipelineCounters& counters() const { return statistics_.counters(); }
  const std::vector<AnchorStatistics>& anchorStatistics() const { return statistics_.anchors(); }
  /// Per anchor: its ranges against the calibration over the last drift_window (DriftMonitor).
  const std::vector<AnchorDrift>& anchorDrift() const { return statistics_.drift(); }
  /// Current estimate (as of the last processed message); the filter's covariance times
  /// covariance_scale (PipelineParams::covariance_scaling). PipelineOutput::covariance, the
  /// one reported, also holds the ranges' curvature (PipelineParams::curvature_inflation) and
  /// the range error model's undetermined part (PipelineParams::range_model_uncertainty).
  /// The tag's [x, y, vx, vy] in the world frame, whichever model predicts.
  Eigen::Vector4d state() const { return motion_.tagState(); }
  Eigen::Matrix4d covariance() const { return motion_.tagCovariance() * scaler_.scale(); }

private:
  void processUnchecked(double stamp, const std::vector<RangeInput>& ranges, const std::optional<OdometryPose>& odom);
  /// A message with a valid, not stale stamp and at least one range.
  void processAccepted(double stamp, const std::vector<RangeInput>& ranges, const std::optional<OdometryPose>& odom);
  /// The initial fix from the trilateration window, when there is one.
  bool initialise();
  /// Novelty scores (novelty modes) and each valid range's variance and bias.
  void scoreRanges();
  /// One update per valid range, in input order, through the model that predicts the epoch.
  void updateFilter();
  /// Whether one linearised update from the epoch's prediction is reliable for every range
  /// of the message (rangeLinearisationError within the ranges' nominal noise).
  bool predictionLinearisable() const;
  /// m: anchor `a`'s nominal range error, `white_sd` and what its error state does not know
  /// (its variance, or its prior before it has one; none without range error states).
  double rangeNoise(std::size_t a, double white_sd) const;
  void checkDivergence();  // resets (and counts) a non-finite or exploded estimate
  void checkRecovery(double stamp);
  void publishEstimate();  // out_'s state and (reported) covariance
  /// What the filter's covariance leaves out (RangeCurvature: the ranges' curvature, the
  /// range error model's undetermined combinations) added to the reported position
  /// covariance of the tag, and of the base when `base_too` (it was computed for this output).
  void reportLeftOutCovariance(bool base_too);
  /// Innovations before a (re)initialisation were measured against another estimate.
  void restartInnovationHistory();
  void startOutput(double stamp);

  AnchorSet anchors_;
  PipelineParams params_;
  double min_anchor_height_ = 0.0;  // m, the anchors' smallest |z - tag_height| (predictionLinearisable)
  bool initialised_ = false;
  /// The next initial fix uses what the range error states know (after a gap reset only).
  bool fix_uses_error_states_ = false;
  RangeIntake intake_;
  Initialiser initialiser_;
  MotionModels motion_;
  NoveltyScorer scorer_;
  RangeWeighting weighting_;
  RecoveryMonitor recovery_;
  CovarianceScaler scaler_;
  RangeCurvature curvature_;
  BaseTracker base_;
  PipelineStatistics statistics_;
  PipelineOutput out_;
};
}  // namespace uwb_novelty_ekf
