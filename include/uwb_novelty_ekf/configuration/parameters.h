// The pipeline's parameters and the one table of its scalar parameters: key, bounds,
// unit, doc, reconfigure level, the paper's value and whether a site calibration sets it.
// The table serves validate(), the configuration file's key-by-key access, paper_defaults,
// the sidecar's calibration keys, dynamic_reconfigure's ranges in the ROS layer and
// list_parameters (doc/configuration.md's tables are its output).
#pragma once

#include "uwb_novelty_ekf/filters/odometry_ekf.h"
#include "uwb_novelty_ekf/filters/scalar_range_filter.h"
#include "uwb_novelty_ekf/novelty/novelty_mapping.h"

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

struct PipelineParams
{
  FilterMode mode = FilterMode::kNoveltyFull;
  EkfParams ekf;                 ///< accel_noise_density, tag_height, gate_threshold
  NoveltyMappingParams mapping;  ///< score -> variance, score -> bias
  double static_variance = 0.01;       ///< m^2, range variance in static mode (paper: 0.01)
  double static_bias = 0.0;            ///< m, constant bias subtracted in static mode (paper: none)
  double max_range = 100.0;            ///< m, longer ranges are rejected
  double time_jump_reset = 1.0;        ///< s, a stamp this much older than the last one resets the filter (ReorderBuffer: once confirmed)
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
  /// The reported position covariance also covers the curvature of the range constraints
  /// (RangeCurvature): across its long axis it grows by this x (lambda_max kappa)^2. 2: the
  /// 95 % ellipse then holds about 95 % of the curved spread of an error along the long
  /// axis (derived in RangeCurvature). Matters only where the ellipse is long against the
  /// distances (a compact anchor array seen from 30 m: measured, 83-84 % inside the 95 %
  /// ellipse without it, 93-96 % with it); in a room it changes the reported variances by
  /// far less than a percent. The estimate is unchanged. 0 disables it (the paper).
  double curvature_inflation = 2.0;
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
  /// ranges: how many of an anchor's latest ranges its running mean NIS, which the
  /// consistency check (EkfParams::consistency_threshold) reads, averages (an exponential
  /// mean, weight 2 / (window + 1) per range). A count, not a time: the threshold's false
  /// alarms depend on how many NIS values the mean holds, and an anchor ranges at 2 Hz on
  /// one robot and 10 Hz on another (measured: a 2 s time constant held about 4 ranges on
  /// the Labyrinth's one-range-per-message stream, raised nominal anchors and cost 2 %).
  /// 20: the mean of 20 consistent NIS values exceeds 3 with a probability of 1e-5; short
  /// against an NLoS episode of tens of seconds. Restarted at every (re)initialisation and
  /// clock jump; below 1 disables the check.
  double consistency_window = 20.0;
  /// s: the time constant of each anchor's long-window mean innovation (and NIS), which the
  /// drift monitor reads (DriftMonitor; diagnostics and replay_bag's summary only, the
  /// filter is untouched). Long against the noise and against most NLoS episodes (a person,
  /// a door), short enough to notice a moved anchor or a changed antenna delay within a
  /// minute (measured in the lab: 20-50 s for 0.4-0.5 m). An anchor is judged once the
  /// window holds half of this time of its ranges.
  double drift_window = 60.0;
  /// The drift monitor warns about an anchor whose mean innovation over drift_window is
  /// larger than this many standard deviations of the calibrated nominal range noise
  /// (sqrt of variance_min in the novelty modes, of static_variance in static mode): a
  /// threshold in the site's own units. 3: on the nominal runs of the lab, the 60 m site,
  /// LIAS and the Labyrinth no anchor exceeded 1.5 (doc/on-a-robot.md); 0 disables.
  double drift_threshold = 3.0;
  /// m, per anchor in the anchors' order (empty: none): each anchor's constant range
  /// offset (antenna-delay residual), removed from its ranges in every mode; the mode's
  /// own bias (static_bias, or the novelty bias) comes on top. Calibrated by the trainer.
  std::vector<double> anchor_bias;
  /// per anchor in the anchors' order (empty: none): each anchor's range scale error, the
  /// range error model being range = (1 + anchor_scale) * distance + anchor_bias (+ the
  /// mode's bias). A scale error is what a wrong antenna delay does not do but a wrong
  /// speed of light in the firmware, a clock drift or a long cable does: an error that
  /// grows with the distance, which one constant offset cannot follow across a large site.
  /// |anchor_scale| <= kMaxAnchorScale. Calibrated by the trainer (when its cross-validation
  /// says the data support it).
  std::vector<double> anchor_scale;
  /// Groups of 2 x the anchor count (empty: none): the combinations of the range error
  /// model that its calibration could not determine, each as one standard error of it,
  /// its offsets (m, per anchor) then its scales. The trainer without ground truth holds
  /// such a combination at 0 and writes it here (a compact array's common offset: the
  /// ranges alone cannot tell it from the distance to the array). The reported covariance
  /// adds what each does to the position through the current geometry (RangeCurvature::
  /// modelUncertainty); the estimates are unchanged.
  std::vector<double> range_model_uncertainty;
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
  /// validate(), anchor_bias and anchor_scale each empty or one value per anchor, and
  /// range_model_uncertainty whole groups of two values per anchor.
  void validateFor(std::size_t anchor_count) const;
  /// m^2, the variance of a nominal range in the mode: static_variance in static mode,
  /// variance_min in the novelty modes (what the drift monitor's limit and the prediction's
  /// linearisation test are measured in).
  double nominalRangeVariance() const { return mode == FilterMode::kStatic ? static_variance : mapping.variance_min; }
  /// anchor_bias[a], 0 when anchor_bias is empty.
  double anchorBias(std::size_t a) const { return anchor_bias.empty() ? 0.0 : anchor_bias[a]; }
  /// 1 + anchor_scale[a]: what a range, its offsets taken off, is divided by to be a distance.
  double rangeScale(std::size_t a) const { return anchor_scale.empty() ? 1.0 : 1.0 + anchor_scale[a]; }
  /// A range corrected by the anchor's error model: (range - bias) / (1 + anchor_scale).
  double correctedRange(std::size_t a, double range, double bias) const { return (range - bias) / rangeScale(a); }
  /// A range's variance (m^2) as the variance of its corrected range: / (1 + anchor_scale)^2.
  double correctedVariance(std::size_t a, double variance) const
  {
    const double k = rangeScale(a);
    return variance / (k * k);
  }
};

/// The largest |anchor_scale|: 15 %, far beyond a real ranging system's scale error (a few
/// percent), so that a fit that wants more is a sign of a bad fit, not of the radio.
constexpr double kMaxAnchorScale = 0.15;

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
  kLevelModel = 32,  ///< `model` (the ROS layer's live swap; not a scalar parameter)
};

/// One scalar (real-valued) parameter of PipelineParams: its configuration key, its
/// valid closed range, where it lives, and what a user reads about it. The one table of
/// them serves validate(), the configuration's key-by-key access, paper_defaults, the
/// sidecar's calibration keys, dynamic_reconfigure's ranges in the ROS layer, and
/// list_parameters (doc/configuration.md's table); tests check cfg/NoveltyEkf.cfg against it.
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

}  // namespace uwb_novelty_ekf
