#include "uwb_novelty_ekf/pipeline.h"

#include "uwb_novelty_ekf/errors.h"
#include "uwb_novelty_ekf/trilateration.h"

#include <Eigen/Cholesky>

#include <cmath>
#include <cstdio>
#include <limits>

namespace uwb_novelty_ekf
{
namespace
{
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr std::size_t kUnknown = std::numeric_limits<std::size_t>::max();
// m/s: odometry that moved the base faster than this between two epochs was reset or is
// corrupt (no ground robot drives that fast): the epoch is predicted without it.
constexpr double kMaxOdometrySpeed = 20.0;
// rad: the odometry model takes over once the fitted heading is this certain (1 sigma).
// Not the heading the constant-velocity model publishes (alignment_max_stddev, which
// the lever arm needs): the odometry filter refines the heading from the motion itself
// and only needs a start its linearisation converges from (gtest: from 0.5 rad off).
constexpr double kEngageHeadingStddev = 0.3;

#define UWB_FIELD(expr) [](PipelineParams& p) -> double& { return p.expr; }
}  // namespace

const std::vector<ScalarParameter>& scalarParameters()
{
  constexpr double kNotPaper = std::numeric_limits<double>::quiet_NaN();
  constexpr bool kCal = true, kFixed = false;
  // 0 disables: gate_threshold, robust_threshold, innovation_agreement, recovery_timeout, covariance_scaling,
  // agreement_memory, score_smoothing, score_sharing.
  static const std::vector<ScalarParameter> table = {
      {"score_nominal", 0.0, 1e6, UWB_FIELD(mapping.score_nominal), "",
       "score at or below which the variance is variance_min (paper: close to nominal)", kLevelMapping, 0.025, kCal},
      {"score_saturation", 0.0, 1e6, UWB_FIELD(mapping.score_saturation), "",
       "score at or above which the variance is variance_max (not in the paper)", kLevelMapping, 0.10, kCal},
      {"variance_min", 1e-9, 1e6, UWB_FIELD(mapping.variance_min), "m^2",
       "range variance of a nominal range (novelty modes)", kLevelMapping, 0.001, kCal},
      {"variance_max", 1e-9, 1e6, UWB_FIELD(mapping.variance_max), "m^2",
       "range variance at and above score_saturation (novelty modes)", kLevelMapping, 0.1, kCal},
      {"bias_slope", -1e6, 1e6, UWB_FIELD(mapping.bias_slope), "m",
       "novelty bias per unit score (novelty_full; calibrated: 0 unless fitted on NLoS data)", kLevelMapping, 0.885,
       kCal},
      {"bias_offset", -100.0, 100.0, UWB_FIELD(mapping.bias_offset), "m",
       "novelty bias at score 0 (novelty_full; calibrated: 0, anchor_bias carries it)", kLevelMapping, 0.115, kCal},
      {"bias_max", 0.0, 100.0, UWB_FIELD(mapping.bias_max), "m", "largest novelty bias", kLevelMapping, 0.5, kCal},
      {"score_smoothing", 0.0, 1e4, UWB_FIELD(mapping.score_smoothing), "s",
       "time constant of each anchor's smoothed score read by the maps, 0 = the single score (paper)", kLevelMapping,
       0.0, kFixed},
      {"score_sharing", 0.0, 1.0, UWB_FIELD(mapping.score_sharing), "",
       "1: each anchor also gets the scores of anchors its fault test is confounded with (times c^2), 0 = off (paper)",
       kLevelMapping, 0.0, kFixed},
      {"static_variance", 1e-9, 1e6, UWB_FIELD(static_variance), "m^2", "range variance in static mode",
       kLevelStatic, 0.01, kCal},
      {"static_bias", -100.0, 100.0, UWB_FIELD(static_bias), "m", "constant bias subtracted in static mode",
       kLevelStatic, 0.0, kCal},
      {"accel_noise_density", 0.0, 1e6, UWB_FIELD(ekf.accel_noise_density), "m^2/s^3",
       "white-acceleration spectral density per axis (constant-velocity model)", kLevelProcess, kNotPaper, kFixed},
      {"tag_height", -1e3, 1e3, UWB_FIELD(ekf.tag_height), "m", "z of the tag in the world frame",
       kNotReconfigurable, kNotPaper, kFixed},
      {"gate_threshold", 0.0, 1e6, UWB_FIELD(ekf.gate_threshold), "",
       "NIS threshold of the innovation gate (25 = 5 sigma), 0 = off (paper)", kLevelGate, 0.0, kFixed},
      {"robust_threshold", 0.0, 1e3, UWB_FIELD(ekf.robust_threshold), "",
       "Huber threshold in innovation sigmas, 0 = off (paper)", kLevelGate, 0.0, kFixed},
      {"innovation_agreement", 0.0, 1.0, UWB_FIELD(ekf.innovation_agreement), "",
       "1: a raised (novelty) variance only as far as the range's own innovation supports it; 0 = off (paper)",
       kLevelGate, 0.0, kFixed},
      {"recovery_timeout", 0.0, 1e6, UWB_FIELD(recovery_timeout), "s",
       "time constant of the recovery rule (re-initialise when most ranges disagree), 0 = off (paper)", kLevelGate,
       0.0, kFixed},
      {"covariance_scaling", 0.0, 1e4, UWB_FIELD(covariance_scaling), "s",
       "time constant of the mean NIS that scales the reported covariance when above 1, 0 = off (paper)",
       kLevelGate, 0.0, kFixed},
      {"agreement_memory", 0.0, 1e4, UWB_FIELD(agreement_memory), "s",
       "time constant of each anchor's recent innovations the innovation agreement reads, 0 = this range's only",
       kLevelGate, 0.0, kFixed},
      {"odometry_noise_along", 0.0, 1e3, UWB_FIELD(odometry_noise.along), "m^2/m",
       "odometry model: variance of the travel along the motion, per metre driven", kLevelProcess, kNotPaper,
       kCal},
      {"odometry_noise_across", 0.0, 1e3, UWB_FIELD(odometry_noise.across), "m^2/m",
       "odometry model: variance across the motion, per metre driven", kLevelProcess, kNotPaper, kCal},
      {"odometry_noise_turn", 0.0, 1e3, UWB_FIELD(odometry_noise.heading_per_turn), "rad^2/rad",
       "odometry model: heading variance per radian turned", kLevelProcess, kNotPaper, kCal},
      {"odometry_noise_drift", 0.0, 1e3, UWB_FIELD(odometry_noise.heading_per_metre), "rad^2/m",
       "odometry model: heading variance per metre driven (unequal wheels)", kLevelProcess, kNotPaper, kCal},
      {"max_range", 1e-3, 1e6, UWB_FIELD(max_range), "m", "longer ranges are rejected", kNotReconfigurable,
       kNotPaper, kFixed},
      {"time_jump_reset", 1e-6, 1e9, UWB_FIELD(time_jump_reset), "s",
       "a stamp this much older than the previous one resets the filter", kNotReconfigurable, kNotPaper, kFixed},
      {"init_window", 1e-6, 1e6, UWB_FIELD(init_window), "s",
       "ranges of different messages combined for the initial fix", kNotReconfigurable, kNotPaper, kFixed},
      {"init_velocity_stddev", 1e-6, 1e3, UWB_FIELD(init_velocity_stddev), "m/s", "initial velocity uncertainty",
       kNotReconfigurable, kNotPaper, kFixed},
      {"divergence_variance", 1e-6, 1e12, UWB_FIELD(divergence_variance), "m^2",
       "position variance (x + y) above which the filter re-initialises", kNotReconfigurable, kNotPaper, kFixed},
  };
  return table;
}
#undef UWB_FIELD

const ScalarParameter* findScalarParameter(const std::string& key)
{
  for (const ScalarParameter& p : scalarParameters())
    if (key == p.key)
      return &p;
  return nullptr;
}

const char* toString(FilterMode mode)
{
  switch (mode)
  {
    case FilterMode::kStatic: return "static";
    case FilterMode::kNoveltyCov: return "novelty_cov";
    case FilterMode::kNoveltyFull: return "novelty_full";
  }
  return "unknown";
}

FilterMode parseFilterMode(const std::string& name)
{
  for (FilterMode m : {FilterMode::kStatic, FilterMode::kNoveltyCov, FilterMode::kNoveltyFull})
    if (name == toString(m))
      return m;
  throw ConfigError("mode: '" + name + "' is not one of static, novelty_cov, novelty_full");
}

const char* toString(MotionModel model)
{
  switch (model)
  {
    case MotionModel::kConstantVelocity: return "constant_velocity";
    case MotionModel::kOdometry: return "odometry";
  }
  return "unknown";
}

MotionModel parseMotionModel(const std::string& name)
{
  for (MotionModel m : {MotionModel::kConstantVelocity, MotionModel::kOdometry})
    if (name == toString(m))
      return m;
  throw ConfigError("motion_model: '" + name + "' is not one of constant_velocity, odometry");
}

const char* toString(RangeRejection cause)
{
  switch (cause)
  {
    case RangeRejection::kNone: return "none";
    case RangeRejection::kNonFinite: return "non_finite";
    case RangeRejection::kNonPositive: return "non_positive";
    case RangeRejection::kAboveMaxRange: return "above_max_range";
    case RangeRejection::kUnknownAnchor: return "unknown_anchor";
    case RangeRejection::kDuplicateAnchor: return "duplicate_anchor";
    case RangeRejection::kStaleStamp: return "stale_stamp";
    case RangeRejection::kInvalidStamp: return "invalid_stamp";
    case RangeRejection::kGated: return "gated";
    case RangeRejection::kCount: break;
  }
  return "unknown";
}

const char* toString(MessageOutcome outcome)
{
  switch (outcome)
  {
    case MessageOutcome::kUpdated: return "updated";
    case MessageOutcome::kInitialised: return "initialised";
    case MessageOutcome::kAwaitingInitialisation: return "awaiting_initialisation";
    case MessageOutcome::kEmpty: return "empty";
    case MessageOutcome::kStaleStamp: return "stale_stamp";
    case MessageOutcome::kInvalidStamp: return "invalid_stamp";
  }
  return "unknown";
}

void PipelineParams::validate() const
{
  for (const ScalarParameter& p : scalarParameters())
    requireInRange(p.key, p.get(*this), p.min, p.max);
  if (!(mapping.score_saturation > mapping.score_nominal))
    throw ConfigError("score_saturation: must be greater than score_nominal (" +
                      numberForMessage(mapping.score_nominal) + "), got " +
                      numberForMessage(mapping.score_saturation));
  if (!(mapping.variance_max >= mapping.variance_min))
    throw ConfigError("variance_max: must be at least variance_min (" + numberForMessage(mapping.variance_min) +
                      "), got " + numberForMessage(mapping.variance_max));
  for (std::size_t i = 0; i < anchor_bias.size(); ++i)
    requireInRange("anchor_bias[" + std::to_string(i) + "]", anchor_bias[i], -100.0, 100.0);
}

void PipelineParams::validateFor(std::size_t anchor_count) const
{
  validate();
  if (!anchor_bias.empty() && anchor_bias.size() != anchor_count)
    throw ConfigError("anchor_bias: one value per anchor (" + std::to_string(anchor_count) + "), got " +
                      std::to_string(anchor_bias.size()));
}

NoveltyPipeline::NoveltyPipeline(AnchorSet anchors, const PipelineParams& params, std::optional<Autoencoder> model,
                                 const BaseFrameParams& base)
  : anchors_(std::move(anchors))
  , model_(std::move(model))
  , ekf_(params.ekf)
  , odometry_ekf_(params.ekf, OdometryNoise{}, base.tag_offset)  // the noise once validated (setParams)
  , heading_fit_(base)
{
  if (anchors_.size() < 3)
    throw ConfigError("anchors: at least 3 anchors are needed, got " + std::to_string(anchors_.size()));
  if (model_)
    model_->checkAnchors(anchors_.ids());
  setParams(params);
  const std::size_t n = anchors_.size();
  anchor_stats_.assign(n, AnchorStatistics{});
  init_buffer_.assign(n, BufferedRange{});
  range_of_anchor_.assign(n, -1);
  ae_input_.assign(n, 0.0);
  ae_reconstruction_.assign(n, 0.0);
  ae_scores_.assign(n, 0.0);
  shared_scores_.assign(n, 0.0);
  directions_.assign(n, Eigen::Vector2d::Zero());
  smoothed_.assign(n, RunningMean{});
  excess_memory_.assign(n, RunningMean{});
}

void NoveltyPipeline::setParams(const PipelineParams& params)
{
  params.validateFor(anchors_.size());
  if (params.mode != FilterMode::kStatic && !model_)
    throw ConfigError(std::string("mode: '") + toString(params.mode) +
                      "' needs an autoencoder model, and none is loaded (set 'model' or use mode 'static')");
  params_ = params;
  ekf_.setParams(params_.ekf);
  odometry_ekf_.setParams(params_.ekf, params_.odometry_noise);
}

void NoveltyPipeline::setTagOffset(const Eigen::Vector2d& tag_offset)
{
  BaseFrameParams p = heading_fit_.params();
  p.tag_offset = tag_offset;
  heading_fit_ = BaseFrameEstimator(p);  // validates
  if (odometry_active_)
    fallBackToConstantVelocity();  // its state is the base's under the old offset
  odometry_ekf_.setTagOffset(tag_offset);
}

void NoveltyPipeline::reset()
{
  initialised_ = false;
  odometry_active_ = false;
  // A benign state, so that outputs stay finite until the next initialisation even when
  // the reset was caused by a non-finite or exploded estimate.
  ekf_.reset(Eigen::Vector4d::Zero(), Eigen::Matrix4d::Identity());
  restartInnovationHistory();
  for (BufferedRange& b : init_buffer_)
    b.valid = false;
}

void NoveltyPipeline::resetToPose(double stamp, const Eigen::Vector2d& position, const Eigen::Matrix2d& position_covariance)
{
  // Beyond these the estimate could not be used anyway (and would overflow on prediction).
  constexpr double kMaxCoordinate = 1e6;  // m
  if (!std::isfinite(stamp) || !position.allFinite() || !position_covariance.allFinite())
    throw ConfigError("reset pose: stamp, position and covariance must be finite");
  if (position.cwiseAbs().maxCoeff() > kMaxCoordinate)
    throw ConfigError("reset pose: position beyond 1e6 m");
  const Eigen::Matrix2d sym = 0.5 * position_covariance + 0.5 * position_covariance.transpose();
  if (sym.llt().info() != Eigen::Success || !(sym.trace() <= params_.divergence_variance))
    throw ConfigError("reset pose: the position covariance must be positive definite with a trace up to "
                      "divergence_variance");
  Eigen::Matrix4d P = Eigen::Matrix4d::Zero();
  P.topLeftCorner<2, 2>() = sym;
  P.bottomRightCorner<2, 2>() = Eigen::Matrix2d::Identity() * params_.init_velocity_stddev * params_.init_velocity_stddev;
  ekf_.reset(Eigen::Vector4d(position.x(), position.y(), 0.0, 0.0), P);
  odometry_active_ = false;  // the heading is not given: the odometry model engages once it is known
  restartInnovationHistory();
  initialised_ = true;
  has_last_stamp_ = true;
  last_stamp_ = stamp;
  restartRecovery(stamp);
}

const PipelineOutput& NoveltyPipeline::process(double stamp, const std::vector<RangeInput>& ranges,
                                               const std::optional<OdometryPose>& odom) noexcept
{
  try
  {
    processUnchecked(stamp, ranges, usable(odom, stamp));
  }
  catch (const std::exception&)
  {
    // Nothing in the pipeline is expected to throw (inputs are validated first). Should an
    // OpenCV or MRPT call fail anyway, drop this message's effect and start over cleanly.
    ++counters_.internal_errors;
    reset();
    out_.initialised = false;
  }
  return out_;
}

const PipelineOutput& NoveltyPipeline::predictTo(double stamp, const std::optional<OdometryPose>& odom_in) noexcept
{
  try
  {
    out_.ranges.clear();
    out_.stamp = stamp;
    out_.reset_by_time_jump = false;
    out_.reset_by_divergence = false;
    out_.reset_by_recovery = false;
    out_.outcome = MessageOutcome::kEmpty;
    const std::optional<OdometryPose> odom = usable(odom_in, stamp);
    std::optional<OdometryPose> filter_odom = odometry_active_ ? std::optional<OdometryPose>(last_odom_) : odom;
    if (initialised_ && std::isfinite(stamp) && stamp > last_stamp_)
    {
      // Not committed: the next message predicts from the last one itself, so a range
      // stamped a little before `stamp` (driver latency) is still in order. The odometry
      // model moves by the odometry so far (none: the estimate stays where it was).
      if (odometry_active_ && odom && odom->stamp >= last_odom_.stamp)
      {
        odometry_ekf_.beginEpoch(odometryIncrement(last_odom_.pose.x, last_odom_.pose.y, last_odom_.pose.yaw,
                                                   odom->pose.x, odom->pose.y, odom->pose.yaw));
        filter_odom = odom;
      }
      else if (!odometry_active_)
        ekf_.beginEpoch(stamp - last_stamp_);
      out_.outcome = MessageOutcome::kUpdated;
      checkDivergence();
    }
    publishEstimate();
    if (out_.reset_by_divergence)
      heading_fit_.reset();
    if (initialised_ && out_.outcome == MessageOutcome::kUpdated)
      updateBase(filter_odom, odom);
    ekf_.beginEpoch(0.0);
    odometry_ekf_.beginEpoch(OdometryIncrement{});
  }
  catch (const std::exception&)
  {
    ++counters_.internal_errors;
    reset();
    out_.initialised = false;
  }
  return out_;
}

std::optional<OdometryPose> NoveltyPipeline::usable(const std::optional<OdometryPose>& odom, double stamp)
{
  // Beyond these it is not this epoch's odometry of a robot (and would overflow the fit's
  // sums): none, counted like missing odometry.
  constexpr double kMaxCoordinate = 1e6;  // m
  constexpr double kMaxOffset = 1.0;      // s between the odometry's stamp and the ranges'
  if (odom && std::isfinite(odom->pose.yaw) && std::abs(odom->pose.x) <= kMaxCoordinate &&
      std::abs(odom->pose.y) <= kMaxCoordinate && std::abs(odom->stamp - stamp) <= kMaxOffset)
    return odom;
  return std::nullopt;
}

Eigen::Vector4d NoveltyPipeline::state() const
{
  if (!odometry_active_)
    return ekf_.state();
  const OdometryEkf::Vector3 x = odometry_ekf_.state();
  const Eigen::Vector2d tag = odometry_ekf_.tagPosition(x);
  // v_tag = v_base + omega x arm, the base's velocity from the odometry (base frame).
  const Eigen::Vector2d arm = tag - x.head<2>();
  const Eigen::Vector2d v = rotate(x[2], odom_velocity_) + odom_yaw_rate_ * Eigen::Vector2d(-arm.y(), arm.x());
  return Eigen::Vector4d(tag.x(), tag.y(), v.x(), v.y());
}

Eigen::Matrix4d NoveltyPipeline::tagCovariance() const
{
  if (!odometry_active_)
    return ekf_.covariance();
  const OdometryEkf::Vector3 x = odometry_ekf_.state();
  const OdometryEkf::Matrix3 P = odometry_ekf_.covariance();
  Eigen::Matrix<double, 2, 3> J;
  J << 1.0, 0.0, 0.0, 0.0, 1.0, 0.0;
  J.col(2) = odometry_ekf_.tagPositionYawDerivative(x);
  Eigen::Matrix4d C = Eigen::Matrix4d::Zero();
  C.topLeftCorner<2, 2>() = J * P * J.transpose();
  C.bottomRightCorner<2, 2>() = Eigen::Matrix2d::Identity() * odom_velocity_variance_;
  return C;
}

Eigen::Vector2d NoveltyPipeline::predictedTagPosition() const
{
  return odometry_active_ ? odometry_ekf_.tagPosition(odometry_ekf_.state()) : Eigen::Vector2d(ekf_.state().head<2>());
}

double NoveltyPipeline::predictedRange(const Eigen::Vector3d& anchor) const
{
  return odometry_active_ ? odometry_ekf_.predictedRange(anchor) : ekf_.predictedRange(anchor);
}

void NoveltyPipeline::beginEpoch(double stamp, const std::optional<OdometryPose>& odom)
{
  out_.motion = MotionModel::kConstantVelocity;
  const bool odometry_model = params_.motion_model == MotionModel::kOdometry;
  if (odometry_model && !odom)
    ++counters_.odometry_missing;
  if (odometry_active_ && odometry_model && odom && odom->stamp >= last_odom_.stamp)
  {
    const OdometryPose& from = last_odom_;
    const OdometryIncrement u =
        odometryIncrement(from.pose.x, from.pose.y, from.pose.yaw, odom->pose.x, odom->pose.y, odom->pose.yaw);
    const double dt = odom->stamp - from.stamp, travel = std::hypot(u.dx, u.dy);
    if (travel <= kMaxOdometrySpeed * dt + 1e-3)
    {
      if (dt > 0.0)
      {
        odom_velocity_ = Eigen::Vector2d(u.dx, u.dy) / dt;
        odom_yaw_rate_ = u.dyaw / dt;
        odom_velocity_variance_ = (params_.odometry_noise.along * travel + params_.odometry_noise.floor) / (dt * dt);
      }
      last_odom_ = *odom;
      odometry_ekf_.beginEpoch(u);
      ++counters_.odometry_epochs;
      out_.motion = MotionModel::kOdometry;
      return;
    }
    heading_fit_.reset();  // an odometry reset: its frame moved, so did the heading fit's
  }
  if (odometry_active_)
    fallBackToConstantVelocity();
  ekf_.beginEpoch(stamp - last_stamp_);
}

void NoveltyPipeline::engageOdometry(double yaw, double yaw_variance, const OdometryPose& odom)
{
  // The base at the odometry's instant (the estimate is the ranges'), with the heading of
  // the fit (or the one kept through a recovery); the covariance is the filter's own
  // (unscaled) with the heading's share, the base's position correlated with its heading
  // through the lever arm.
  const Eigen::Vector2d arm = rotate(yaw, heading_fit_.params().tag_offset);
  const Eigen::Vector2d d_base(arm.y(), -arm.x());  // d base / d yaw
  const Eigen::Vector4d tag = ekf_.state();
  const Eigen::Vector2d position = tag.head<2>() + tag.tail<2>() * (odom.stamp - out_.stamp) - arm;
  OdometryEkf::Matrix3 P = OdometryEkf::Matrix3::Zero();
  P.topLeftCorner<2, 2>() = ekf_.covariance().topLeftCorner<2, 2>() + d_base * d_base.transpose() * yaw_variance;
  P.block<2, 1>(0, 2) = d_base * yaw_variance;
  P.block<1, 2>(2, 0) = (d_base * yaw_variance).transpose();
  P(2, 2) = yaw_variance;
  odometry_ekf_.reset(OdometryEkf::Vector3(position.x(), position.y(), yaw), P);
  last_odom_ = odom;
  // The base's velocity in its own frame, until the first increment measures it.
  odom_velocity_ = rotate(-yaw, tag.tail<2>());
  odom_yaw_rate_ = 0.0;
  odom_velocity_variance_ = ekf_.covariance()(2, 2);
  odometry_active_ = true;
  ++counters_.odometry_engagements;
}

void NoveltyPipeline::fallBackToConstantVelocity()
{
  // The tag where the odometry filter has it, moving as the odometry last said; how fast
  // it moves now is as uncertain as at an initialisation (the robot may have stopped).
  const Eigen::Vector4d tag = state();
  Eigen::Matrix4d P = tagCovariance();
  P.bottomRightCorner<2, 2>() = Eigen::Matrix2d::Identity() * params_.init_velocity_stddev * params_.init_velocity_stddev;
  ekf_.reset(tag, P);
  odometry_active_ = false;
  ++counters_.odometry_fallbacks;
}

void NoveltyPipeline::updateBase(const std::optional<OdometryPose>& filter_odom,
                                 const std::optional<OdometryPose>& odom)
{
  const std::optional<Pose2D> pose = odom ? std::optional<Pose2D>(odom->pose) : std::nullopt;
  // The fit also follows the odometry filter, so that its heading is current when the
  // constant-velocity model has to take over and hand back.
  const BaseEstimate& fitted = heading_fit_.update(out_.stamp, out_.state, out_.covariance, pose,
                                                   odom ? odom->stamp : out_.stamp);
  if (!odometry_active_)
  {
    out_.base = fitted;
    return;
  }
  const OdometryEkf::Vector3 x = odometry_ekf_.state();
  const OdometryEkf::Matrix3 P = odometry_ekf_.covariance() * covariance_scale_;
  BaseEstimate& b = out_.base;
  b = BaseEstimate{};
  b.position = x.head<2>();
  b.velocity = rotate(x[2], odom_velocity_);
  b.covariance.topLeftCorner<2, 2>() = P.topLeftCorner<2, 2>();
  b.covariance.bottomRightCorner<2, 2>() = out_.covariance.bottomRightCorner<2, 2>();
  b.heading_known = true;
  b.yaw = x[2];
  b.yaw_variance = P(2, 2);
  b.yaw_rate = odom_yaw_rate_;
  b.lever_arm_applied = odometry_ekf_.tagOffset().squaredNorm() > 0.0;
  b.has_odom = filter_odom.has_value();
  if (filter_odom)
  {
    // world -> odom from the filter's pose and the odometry's at the same instant.
    b.world_to_odom.yaw = wrapAngle(x[2] - filter_odom->pose.yaw);
    const Eigen::Vector2d t =
        b.position - rotate(b.world_to_odom.yaw, Eigen::Vector2d(filter_odom->pose.x, filter_odom->pose.y));
    b.world_to_odom.x = t.x();
    b.world_to_odom.y = t.y();
  }
}

void NoveltyPipeline::checkDivergence()
{
  const Eigen::Matrix4d P = tagCovariance();
  if (!state().allFinite() || !P.allFinite() || P(0, 0) + P(1, 1) > params_.divergence_variance)
  {
    ++counters_.divergence_resets;
    out_.reset_by_divergence = true;
    reset();
  }
}

void NoveltyPipeline::processUnchecked(double stamp, const std::vector<RangeInput>& ranges,
                                       const std::optional<OdometryPose>& odom)
{
  ++counters_.messages;
  out_.stamp = stamp;
  out_.reset_by_time_jump = false;
  out_.reset_by_divergence = false;
  out_.reset_by_recovery = false;
  out_.ranges.resize(ranges.size());

  if (!std::isfinite(stamp))
  {
    ++counters_.invalid_stamp_messages;
    rejectAll(ranges, RangeRejection::kInvalidStamp);
    out_.outcome = MessageOutcome::kInvalidStamp;
  }
  else if (ranges.empty())
  {
    ++counters_.empty_messages;
    out_.outcome = MessageOutcome::kEmpty;
  }
  else if (has_last_stamp_ && stamp < last_stamp_ && last_stamp_ - stamp <= params_.time_jump_reset)
  {
    ++counters_.stale_messages;
    rejectAll(ranges, RangeRejection::kStaleStamp);
    out_.outcome = MessageOutcome::kStaleStamp;
  }
  else
    processAccepted(stamp, ranges, odom);
  publishEstimate();
  if (out_.reset_by_time_jump || out_.reset_by_divergence)
    heading_fit_.reset();  // the path it fitted the heading on was another (or the diverged) one
  if (!initialised_ || out_.outcome == MessageOutcome::kInvalidStamp)
    return;  // the base of the last message stands (a non-finite stamp is no instant)
  updateBase(odometry_active_ ? std::optional<OdometryPose>(last_odom_) : odom, odom);
  // The ranges have fixed the heading well enough for the odometry filter to refine it:
  // the odometry predicts from the next epoch on.
  if (params_.motion_model == MotionModel::kOdometry && !odometry_active_ && odom &&
      out_.outcome == MessageOutcome::kUpdated)
    if (const auto heading = heading_fit_.odomHeading())
      if (heading->second <= kEngageHeadingStddev * kEngageHeadingStddev)
        engageOdometry(wrapAngle(heading->first + odom->pose.yaw), heading->second, *odom);
}

void NoveltyPipeline::publishEstimate()
{
  out_.initialised = initialised_;
  out_.state = state();
  out_.covariance_scale = covariance_scale_;
  out_.covariance = tagCovariance() * covariance_scale_;
}

// A message with a valid, not stale stamp and at least one range.
void NoveltyPipeline::processAccepted(double stamp, const std::vector<RangeInput>& ranges,
                                      const std::optional<OdometryPose>& odom)
{
  if (has_last_stamp_ && stamp < last_stamp_)
  {
    // A large jump backwards: a looping bag or a restarted clock. Start over.
    ++counters_.time_jump_resets;
    out_.reset_by_time_jump = true;
    reset();
  }
  validateRanges(ranges);
  bufferRanges(stamp);
  out_.motion = MotionModel::kConstantVelocity;
  if (initialised_)
  {
    beginEpoch(stamp, odom);
    computeNovelty();
    updateFilter();
    updateCovarianceScale(stamp);
    out_.outcome = MessageOutcome::kUpdated;
    checkDivergence();
    if (initialised_)
      checkRecovery(stamp);
  }
  else if (tryInitialise())
  {
    computeNovelty();  // scores for the output; the ranges were spent on the fix
    for (RangeOutcome& r : out_.ranges)
      r.used = r.rejection == RangeRejection::kNone;
    out_.outcome = MessageOutcome::kInitialised;
    restartRecovery(stamp);
  }
  else
  {
    out_.outcome = MessageOutcome::kAwaitingInitialisation;
  }
  has_last_stamp_ = true;
  last_stamp_ = stamp;
  recordStatistics(stamp);
}

void NoveltyPipeline::rejectAll(const std::vector<RangeInput>& ranges, RangeRejection cause)
{
  for (std::size_t i = 0; i < ranges.size(); ++i)
  {
    RangeOutcome& r = out_.ranges[i];
    r = RangeOutcome{ranges[i].anchor_id, ranges[i].range, kNaN, kNaN, kNaN, kNaN, kNaN, kNaN, kNaN, false, false, cause};
    ++counters_.rejected[static_cast<std::size_t>(cause)];
    if (const auto a = anchors_.indexOf(ranges[i].anchor_id))
    {
      ++anchor_stats_[*a].received;
      ++anchor_stats_[*a].rejected[static_cast<std::size_t>(cause)];
    }
  }
}

void NoveltyPipeline::validateRanges(const std::vector<RangeInput>& ranges)
{
  std::fill(range_of_anchor_.begin(), range_of_anchor_.end(), -1);
  anchor_of_range_.resize(ranges.size());
  for (std::size_t i = 0; i < ranges.size(); ++i)
  {
    const RangeInput& in = ranges[i];
    RangeOutcome& r = out_.ranges[i];
    r = RangeOutcome{in.anchor_id, in.range, kNaN, kNaN, kNaN, kNaN, kNaN, kNaN, kNaN, false, false, RangeRejection::kNone};
    const auto a = anchors_.indexOf(in.anchor_id);
    anchor_of_range_[i] = a ? *a : kUnknown;
    if (!a)
      r.rejection = RangeRejection::kUnknownAnchor;
    else if (!std::isfinite(in.range))
      r.rejection = RangeRejection::kNonFinite;
    else if (!(in.range > 0.0))
      r.rejection = RangeRejection::kNonPositive;
    else if (in.range > params_.max_range)
      r.rejection = RangeRejection::kAboveMaxRange;
    else if (range_of_anchor_[*a] >= 0)
      r.rejection = RangeRejection::kDuplicateAnchor;
    else
    {
      range_of_anchor_[*a] = static_cast<int>(i);
  }
  }
}

void NoveltyPipeline::bufferRanges(double stamp)
{
  // Asynchronous (one anchor per message) drivers never deliver 3 ranges at once: keep
  // the latest valid range per anchor for init_window seconds, for the initial fix and
  // for a re-initialisation by the recovery rule.
  for (std::size_t a = 0; a < anchors_.size(); ++a)
  {
    BufferedRange& b = init_buffer_[a];
    if (range_of_anchor_[a] >= 0)
      b = BufferedRange{true, out_.ranges[static_cast<std::size_t>(range_of_anchor_[a])].range, stamp};
    else if (b.valid && stamp - b.stamp > params_.init_window)
      b.valid = false;
  }
}

void NoveltyPipeline::restartRecovery(double stamp)
{
  agreeing_ = ranges_seen_ = 0.0;
  recovery_stamp_ = since_stamp_ = stamp;
}

void NoveltyPipeline::checkRecovery(double stamp)
{
  const double tau = params_.recovery_timeout;
  if (!(tau > 0.0))
    return;
  const double decay = std::exp(-std::max(stamp - recovery_stamp_, 0.0) / tau);
  recovery_stamp_ = stamp;
  agreeing_ *= decay;
  ranges_seen_ *= decay;
  for (const RangeOutcome& r : out_.ranges)
    if (std::isfinite(r.nis))
    {
      ranges_seen_ += 1.0;
      agreeing_ += (r.used && !r.down_weighted) ? 1.0 : 0.0;
    }
  if (stamp - since_stamp_ < tau || !(ranges_seen_ > 0.0) || agreeing_ >= 0.5 * ranges_seen_)
    return;
  // Most anchors have disagreed with the estimate for a while: the estimate is wrong (a
  // jump the gate cannot follow, a bad start), not most anchors at once.
  // The odometry model keeps its heading: the odometry's own is continuous, and waiting
  // for a new fit would leave the wheels out for as long as that takes (minutes in a tight
  // labyrinth). Its variance grows by the engagement's bound: the position was wrong, the
  // heading may be too.
  const bool keep_heading = odometry_active_ && params_.motion_model == MotionModel::kOdometry;
  const double yaw = odometry_ekf_.state()[2];
  const double yaw_variance = odometry_ekf_.covariance()(2, 2) + kEngageHeadingStddev * kEngageHeadingStddev;
  initialised_ = false;
  if (tryInitialise())
  {
    ++counters_.recovery_resets;
    out_.reset_by_recovery = true;
    if (keep_heading)
      engageOdometry(yaw, yaw_variance, last_odom_);
  }
  else
    initialised_ = true;  // too few recent anchors for a fix: keep tracking
  restartRecovery(stamp);
}

void NoveltyPipeline::restartInnovationHistory()
{
  // Innovations before a (re)initialisation were measured against another estimate.
  nis_sum_ = nis_count_ = 0.0;
  covariance_scale_ = 1.0;
  for (RunningMean& m : excess_memory_)
    m.valid = false;
}

void NoveltyPipeline::updateCovarianceScale(double stamp)
{
  const double tau = params_.covariance_scaling;
  if (!(tau > 0.0))
  {
    covariance_scale_ = 1.0;
    return;
  }
  constexpr double kNisClip = 25.0;  // 5 sigma: a gross outlier weighs no more than that
  const double decay = nis_count_ > 0.0 ? std::exp(-std::max(stamp - nis_stamp_, 0.0) / tau) : 0.0;
  nis_sum_ *= decay;
  nis_count_ *= decay;
  nis_stamp_ = stamp;
  for (const RangeOutcome& r : out_.ranges)
    if (!std::isnan(r.nis))  // gated ranges count (clipped): sustained gating is disagreement too
    {
      nis_sum_ += std::min(r.nis, kNisClip);
      nis_count_ += 1.0;
    }
  covariance_scale_ = nis_count_ > 0.0 ? std::max(1.0, nis_sum_ / nis_count_) : 1.0;
}

bool NoveltyPipeline::tryInitialise()
{
  // Remove the bias the updates will remove from a nominal range: in novelty_full mode the
  // bias at score 0 (walls and furniture bias even line-of-sight ranges).
  const double nominal_bias = params_.mode == FilterMode::kNoveltyFull ? biasFromScore(params_.mapping, 0.0)
                              : params_.mode == FilterMode::kStatic    ? params_.static_bias
                                                                       : 0.0;
  std::vector<Eigen::Vector3d> positions;
  std::vector<double> ranges, variances;
  Eigen::Vector2d centroid = Eigen::Vector2d::Zero();
  for (std::size_t a = 0; a < anchors_.size(); ++a)
  {
    centroid += anchors_[a].position.head<2>() / static_cast<double>(anchors_.size());
    if (!init_buffer_[a].valid)
      continue;
    positions.push_back(anchors_[a].position);
    ranges.push_back(std::max(init_buffer_[a].range - nominal_bias - params_.anchorBias(a), 0.0));
    variances.push_back(params_.static_variance);
  }
  if (positions.size() < 3)
    return false;
  const TrilaterationResult fix = trilaterate(positions, ranges, variances, params_.ekf.tag_height, centroid);
  if (!fix.ok || !(fix.covariance.trace() <= params_.divergence_variance))
    return false;
  // The fix's covariance assumes static_variance; widen it when the residuals say the
  // ranges were worse than that (NLoS at start-up).
  const double scale = std::max(1.0, fix.rms_residual * fix.rms_residual / params_.static_variance);
  Eigen::Matrix4d P = Eigen::Matrix4d::Zero();
  P.topLeftCorner<2, 2>() = fix.covariance * scale;
  P.bottomRightCorner<2, 2>() = Eigen::Matrix2d::Identity() * params_.init_velocity_stddev * params_.init_velocity_stddev;
  ekf_.reset(Eigen::Vector4d(fix.position.x(), fix.position.y(), 0.0, 0.0), P);
  odometry_active_ = false;  // the fix has no heading: the odometry model engages once it is known
  restartInnovationHistory();
  initialised_ = true;
  ++counters_.initialisations;
  return true;
}

void NoveltyPipeline::computeNovelty()
{
  const bool novelty = usesModel() && model_;
  if (novelty)
  {
    // The autoencoder sees every configured anchor. An anchor without a valid range in
    // this message gets the range predicted from the filter's predicted state: that
    // input is nominal by construction, so it neither raises nor hides the novelty of
    // the anchors that did report.
    for (std::size_t a = 0; a < anchors_.size(); ++a)
      ae_input_[a] = range_of_anchor_[a] >= 0 ? out_.ranges[static_cast<std::size_t>(range_of_anchor_[a])].range
                                              : predictedRange(anchors_[a].position);
    model_->run(ae_input_.data(), ae_reconstruction_.data(), ae_scores_.data());
  }
  const std::vector<double>& mapped = novelty ? shareScores() : ae_scores_;
  for (std::size_t a = 0; a < anchors_.size(); ++a)
  {
    if (range_of_anchor_[a] < 0)
      continue;
    RangeOutcome& r = out_.ranges[static_cast<std::size_t>(range_of_anchor_[a])];
    if (novelty)
    {
      r.reconstructed = ae_reconstruction_[a];
      r.score = ae_scores_[a];
      r.effective_score = effectiveScore(a, mapped[a], out_.stamp);
    }
    switch (params_.mode)
    {
      case FilterMode::kStatic:
        r.variance = params_.static_variance;
        r.bias = params_.static_bias;
        break;
      case FilterMode::kNoveltyCov:
        r.variance = varianceFromScore(params_.mapping, r.effective_score);
        r.bias = 0.0;
        break;
      case FilterMode::kNoveltyFull:
        r.variance = varianceFromScore(params_.mapping, r.effective_score);
        r.bias = biasFromScore(params_.mapping, r.effective_score);
        break;
    }
    r.bias += params_.anchorBias(a);
  }
}

const std::vector<double>& NoveltyPipeline::shareScores()
{
  const double w = params_.mapping.score_sharing;
  if (!(w > 0.0))
    return ae_scores_;
  // Entries of the residual projector I - H (H^T H)^-1 H^T of a planar fix at the
  // predicted position: P_ij = [i == j] - h_i^T (H^T H)^-1 h_j, h_i the unit direction
  // (in the plane) from anchor i to the tag.
  const std::size_t n = anchors_.size();
  const Eigen::Vector2d x = predictedTagPosition();
  Eigen::Matrix2d info = Eigen::Matrix2d::Zero();
  for (std::size_t a = 0; a < n; ++a)
  {
    const Eigen::Vector3d d = Eigen::Vector3d(x[0], x[1], params_.ekf.tag_height) - anchors_[a].position;
    directions_[a] = d.head<2>() / std::max(d.norm(), 1e-3);
    info += directions_[a] * directions_[a].transpose();
  }
  if (!(std::abs(info.determinant()) > 1e-9))
    return ae_scores_;  // all anchors in one direction: no fix, nothing to compare
  const Eigen::Matrix2d covariance = info.inverse();
  const auto residual = [&](std::size_t i, std::size_t j) {
    return (i == j ? 1.0 : 0.0) - directions_[i].dot(covariance * directions_[j]);
  };
  for (std::size_t i = 0; i < n; ++i)
  {
    const double pii = residual(i, i);
    double shared = ae_scores_[i];
    for (std::size_t j = 0; j < n; ++j)
    {
      const double pjj = residual(j, j), pij = residual(i, j);
      if (j != i && pii > 1e-9 && pjj > 1e-9)
        shared = std::max(shared, pij * pij / (pii * pjj) * ae_scores_[j]);  // a NaN score stays on its anchor
    }
    shared_scores_[i] = ae_scores_[i] + w * (shared - ae_scores_[i]);
  }
  return shared_scores_;
}

double NoveltyPipeline::effectiveScore(std::size_t anchor, double score, double stamp)
{
  const double tau = params_.mapping.score_smoothing;
  if (!(tau > 0.0) || !std::isfinite(score))
    return score;  // a non-finite score stays maximally novel
  const double clipped = std::min(score, params_.mapping.score_saturation);
  RunningMean& s = smoothed_[anchor];
  const double weight = s.advance(stamp, tau, clipped);  // restarted: the mean is this score
  s.value += weight * (clipped - s.value);
  // A single high score still counts in full (an outlier the gate missed).
  return std::max(s.value, score >= params_.mapping.score_saturation ? score : 0.0);
}

double* NoveltyPipeline::excessMemory(std::size_t anchor, double stamp, double& weight)
{
  const double tau = params_.agreement_memory;
  if (!(tau > 0.0))
    return nullptr;
  RunningMean& m = excess_memory_[anchor];
  // A fresh memory (first range, restart, clock jump, long silence) starts at "agrees":
  // an anchor is not de-weighted before its innovations have said so.
  weight = m.advance(stamp, tau, 0.0);
  return &m.value;
}

double NoveltyPipeline::RunningMean::advance(double now, double tau, double restart)
{
  const double dt = now - stamp;
  stamp = now;
  if (!valid || !(dt >= 0.0) || dt > 10.0 * tau)
  {
    *this = RunningMean{true, restart, now};
    return 0.0;
  }
  return 1.0 - std::exp(-dt / tau);
}

void NoveltyPipeline::updateFilter()
{
  // The variance without novelty, for the innovation agreement (novelty modes only).
  const double nominal = params_.mode == FilterMode::kStatic ? 0.0 : params_.mapping.variance_min;
  bool any = false;
  for (std::size_t i = 0; i < out_.ranges.size(); ++i)
  {
    RangeOutcome& r = out_.ranges[i];
    if (r.rejection != RangeRejection::kNone)
      continue;
    const std::size_t a = anchor_of_range_[i];
    double weight = 1.0;
    double* memory = nominal > 0.0 ? excessMemory(a, out_.stamp, weight) : nullptr;
    const RangeUpdate u =
        odometry_active_
            ? odometry_ekf_.update(anchors_[a].position, r.range - r.bias, r.variance, nominal, memory, weight)
            : ekf_.update(anchors_[a].position, r.range - r.bias, r.variance, nominal, memory, weight);
    any = true;
    r.nis = u.nis;
    r.innovation = u.innovation;
    r.variance = u.variance;
    r.down_weighted = u.down_weighted;
    r.used = u.applied;
    if (!u.applied)
      r.rejection = RangeRejection::kGated;
  }
  if (!any && odometry_active_)
    odometry_ekf_.predictOnly();
  else if (!any)
    ekf_.predictOnly();
}

void NoveltyPipeline::recordStatistics(double stamp)
{
  for (std::size_t i = 0; i < out_.ranges.size(); ++i)
  {
    const RangeOutcome& r = out_.ranges[i];
    const auto cause = static_cast<std::size_t>(r.rejection);
    if (r.rejection != RangeRejection::kNone)
      ++counters_.rejected[cause];
    if (anchor_of_range_[i] == kUnknown)
      continue;
    AnchorStatistics& s = anchor_stats_[anchor_of_range_[i]];
    ++s.received;
    if (r.rejection != RangeRejection::kNone)
      ++s.rejected[cause];
    if (r.used)
      ++s.used;
    if (r.rejection == RangeRejection::kNone || r.rejection == RangeRejection::kGated)
    {
      s.has_range = true;
      s.last_stamp = stamp;
      s.last_score = r.score;
      if (std::isfinite(r.score))
      {
        s.score_sum += r.score;
        ++s.score_count;
      }
    }
  }
}
}  // namespace uwb_novelty_ekf
