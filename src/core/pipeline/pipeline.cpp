#include "uwb_novelty_ekf/pipeline/pipeline.h"

#include "uwb_novelty_ekf/errors.h"

#include <Eigen/Cholesky>

#include <algorithm>
#include <cmath>
#include <limits>

namespace uwb_novelty_ekf
{
namespace
{
AnchorSet requireThreeAnchors(AnchorSet anchors)
{
  if (anchors.size() < 3)
    throw ConfigError("anchors: at least 3 anchors are needed, got " + std::to_string(anchors.size()));
  return anchors;
}

/// Whether what every anchor's drift is measured against changed: the innovation is the
/// range minus the prediction after the mode's bias (in novelty_full a map of the score),
/// its limit a multiple of the nominal range sigma.
bool driftReferenceChanged(const PipelineParams& a, const PipelineParams& b)
{
  const bool score_bias = a.mode == FilterMode::kNoveltyFull &&
                          (a.mapping.bias_slope != b.mapping.bias_slope || a.mapping.bias_max != b.mapping.bias_max);
  return a.mode != b.mode || a.nominalRangeVariance() != b.nominalRangeVariance() ||
         RangeWeighting::nominalModeBias(a) != RangeWeighting::nominalModeBias(b) || score_bias ||
         a.drift_threshold != b.drift_threshold;
}
}  // namespace

NoveltyPipeline::NoveltyPipeline(AnchorSet anchors, const PipelineParams& params, std::optional<Autoencoder> model,
                                 const BaseFrameParams& base)
  : anchors_(requireThreeAnchors(std::move(anchors)))
  , intake_(anchors_.size())
  , initialiser_(anchors_.size())
  , motion_(params.ekf, base.tag_offset)  // the odometry noise once validated (setParams)
  , scorer_(std::move(model), anchors_)
  , weighting_(anchors_.size())
  , base_(base)
  , statistics_(anchors_.size())
{
  setParams(params);
}

void NoveltyPipeline::setParams(const PipelineParams& params)
{
  params.validateFor(anchors_.size());
  if (params.mode != FilterMode::kStatic && !scorer_.hasModel())
    throw ConfigError(std::string("mode: '") + toString(params.mode) +
                      "' needs an autoencoder model, and none is loaded (set 'model' or use mode 'static')");
  // A changed calibration (a reconfigure, a model swap with its sidecar) restarts the drift
  // windows it concerns: they measured the old one, and would keep its WARN for a window.
  // So do the range error states (they are measured against the range error model).
  const bool every_anchor = driftReferenceChanged(params_, params);
  bool range_model_changed = false;
  for (std::size_t a = 0; a < anchors_.size(); ++a)
    if (every_anchor || params_.anchorBias(a) != params.anchorBias(a) || params_.rangeScale(a) != params.rangeScale(a))
    {
      statistics_.restartDrift(a);
      range_model_changed = true;
    }
  if (range_model_changed)
    motion_.restartRangeErrors();
  params_ = params;
  motion_.setParams(params_.ekf, params_.odometry_noise);
  curvature_.configure(anchors_, params_.ekf.tag_height, params_.init_window);
  min_anchor_height_ = anchors_.shortestRange(params_.ekf.tag_height);
}

void NoveltyPipeline::replaceModel(Autoencoder model, const PipelineParams& params,
                                   const std::optional<AnchorSet>& anchors)
{
  model.checkAnchors(anchors_.ids());
  params.validateFor(anchors_.size());  // the mode's need of a model is met by this one
  if (anchors && anchors->ids() != anchors_.ids())
    throw ConfigError("anchors: a live swap keeps the anchors' ids and order (restart for other anchors)");
  scorer_.replaceModel(std::move(model), anchors_);
  if (anchors)
  {
    for (std::size_t a = 0; a < anchors_.size(); ++a)
      if (anchors_[a].position != (*anchors)[a].position)
      {
        statistics_.restartDrift(a);  // re-surveyed: its ranges are measured against another place
        motion_.restartRangeErrors();
      }
    anchors_ = *anchors;
  }
  setParams(params);  // min_anchor_height_ from the anchors in force
}

void NoveltyPipeline::setTagOffset(const Eigen::Vector2d& tag_offset)
{
  base_.setTagOffset(tag_offset);  // validates
  motion_.setTagOffset(tag_offset, params_.init_velocity_stddev, statistics_.counters());
}

void NoveltyPipeline::reset()
{
  initialised_ = false;
  fix_uses_error_states_ = false;
  // A benign state, so that outputs stay finite until the next initialisation even when
  // the reset was caused by a non-finite or exploded estimate.
  motion_.reset(Eigen::Vector4d::Zero(), Eigen::Matrix4d::Identity());
  restartInnovationHistory();
  initialiser_.clear();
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
  // The heading is not given: the odometry model engages once it is known.
  motion_.reset(Eigen::Vector4d(position.x(), position.y(), 0.0, 0.0), P);
  restartInnovationHistory();
  initialised_ = true;
  intake_.accept(stamp);
  recovery_.restart(stamp);
}

const PipelineOutput& NoveltyPipeline::process(double stamp, const std::vector<RangeInput>& ranges,
                                               const std::optional<OdometryPose>& odom) noexcept
{
  try
  {
    processUnchecked(stamp, ranges, usableOdometry(odom, stamp));
  }
  catch (const std::exception&)
  {
    // Nothing in the pipeline is expected to throw (inputs are validated first). Should an
    // OpenCV or MRPT call fail anyway, drop this message's effect and start over cleanly.
    ++statistics_.counters().internal_errors;
    reset();
    out_.initialised = false;
  }
  return out_;
}

void NoveltyPipeline::processUnchecked(double stamp, const std::vector<RangeInput>& ranges,
                                       const std::optional<OdometryPose>& odom)
{
  PipelineCounters& count = statistics_.counters();
  ++count.messages;
  startOutput(stamp);
  out_.ranges.resize(ranges.size());
  const StampVerdict verdict = intake_.checkStamp(stamp, ranges.empty(), params_.time_jump_reset);
  switch (verdict)
  {
    case StampVerdict::kInvalid:
    case StampVerdict::kStale:
    {
      // Every range of the message refused for its stamp; the filter is not touched.
      const bool invalid = verdict == StampVerdict::kInvalid;
      ++(invalid ? count.invalid_stamp_messages : count.stale_messages);
      RangeIntake::rejectAll(ranges, invalid ? RangeRejection::kInvalidStamp : RangeRejection::kStaleStamp,
                             out_.ranges);
      statistics_.countRejectedMessage(anchors_, out_.ranges);
      out_.outcome = invalid ? MessageOutcome::kInvalidStamp : MessageOutcome::kStaleStamp;
      break;
    }
    case StampVerdict::kEmpty:
      ++count.empty_messages;
      out_.outcome = MessageOutcome::kEmpty;
      break;
    case StampVerdict::kTimeJump:
    case StampVerdict::kAccepted:
      processAccepted(stamp, ranges, odom);
      break;
  }
  publishEstimate();
  if (out_.reset_by_time_jump || out_.reset_by_divergence)
    base_.reset();  // the path it fitted the heading on was another (or the diverged) one
  if (!initialised_ || (out_.outcome != MessageOutcome::kUpdated && out_.outcome != MessageOutcome::kInitialised))
  {
    reportLeftOutCovariance(false);
    return;  // a message that did not reach the filter leaves the base (and its heading fit) as it was
  }
  base_.update(out_, motion_, scaler_.scale(),
               motion_.odometryActive() ? std::optional<OdometryPose>(motion_.lastOdometry()) : odom, odom);
  base_.engageWhenReady(motion_, params_, out_, odom, statistics_.counters());
  reportLeftOutCovariance(true);  // after the heading fit, which weighs its samples by the filter's own covariance
}

void NoveltyPipeline::processAccepted(double stamp, const std::vector<RangeInput>& ranges,
                                      const std::optional<OdometryPose>& odom)
{
  if (intake_.hasLastStamp() && stamp < intake_.lastStamp())
  {
    // A large jump backwards: a looping bag or a restarted clock. Start over.
    ++statistics_.counters().time_jump_resets;
    out_.reset_by_time_jump = true;
    reset();
  }
  intake_.validate(anchors_, ranges, params_.max_range, out_.ranges);
  initialiser_.buffer(stamp, intake_.rangeOfAnchor(), out_.ranges, params_.init_window);
  out_.motion = MotionModel::kConstantVelocity;
  if (initialised_)
  {
    const EpochStart epoch = motion_.beginEpoch(stamp - intake_.lastStamp(), odom, params_, statistics_.counters());
    out_.motion = epoch.motion;
    if (epoch.odometry_reset)
      base_.reset();  // the odometry's frame moved, so did the heading fitted in it
    if (!predictionLinearisable())
    {
      // After a gap: start over from this message's ranges (the window), as at start-up.
      ++statistics_.counters().gap_resets;
      out_.reset_by_gap = true;
      initialised_ = false;
      fix_uses_error_states_ = true;
    }
  }
  if (initialised_)
  {
    scoreRanges();
    updateFilter();
    scaler_.update(stamp, out_.ranges, params_.covariance_scaling);
    out_.outcome = MessageOutcome::kUpdated;
    checkDivergence();
    if (initialised_)
      checkRecovery(stamp);
  }
  else if (initialise())
  {
    scoreRanges();  // scores for the output; the ranges were spent on the fix
    for (RangeOutcome& r : out_.ranges)
      r.used = r.rejection == RangeRejection::kNone;
    out_.outcome = MessageOutcome::kInitialised;
    recovery_.restart(stamp);
  }
  else
    out_.outcome = MessageOutcome::kAwaitingInitialisation;
  intake_.accept(stamp);
  statistics_.record(stamp, out_.ranges, intake_.anchorOfRange(), params_);
  if (params_.curvature_inflation > 0.0 || !params_.range_model_uncertainty.empty())
    curvature_.record(stamp, out_.ranges, intake_.anchorOfRange());
}

const PipelineOutput& NoveltyPipeline::predictTo(double stamp, const std::optional<OdometryPose>& odom_in) noexcept
{
  try
  {
    startOutput(stamp);
    out_.ranges.clear();
    out_.outcome = MessageOutcome::kEmpty;
    const std::optional<OdometryPose> odom = usableOdometry(odom_in, stamp);
    if (initialised_ && std::isfinite(stamp) && stamp > intake_.lastStamp())
    {
      // On a copy of the filters: nothing is committed. The next message predicts from
      // the last one itself, so a range stamped a little before `stamp` (driver latency)
      // is still in order, and the heading fit sees only the messages' odometry. A
      // prediction that diverges is not published; the next message decides (the gap
      // rule, or divergence).
      MotionModels preview = motion_;
      std::optional<OdometryPose> filter_odom =
          preview.odometryActive() ? std::optional<OdometryPose>(preview.lastOdometry()) : odom;
      if (preview.predictAhead(stamp - intake_.lastStamp(), odom))
        filter_odom = odom;
      if (!diverged(preview.tagState(), preview.tagCovariance(), params_.divergence_variance))
      {
        out_.outcome = MessageOutcome::kUpdated;
        out_.initialised = true;
        out_.state = preview.tagState();
        out_.covariance_scale = scaler_.scale();
        out_.covariance = preview.tagCovariance() * scaler_.scale();
        base_.preview(out_, preview, scaler_.scale(), filter_odom, odom);
        reportLeftOutCovariance(true);
        return out_;
      }
    }
    publishEstimate();  // the estimate as it is (nothing new to publish)
    reportLeftOutCovariance(false);
  }
  catch (const std::exception&)
  {
    ++statistics_.counters().internal_errors;
    reset();
    out_.initialised = false;
  }
  return out_;
}

void NoveltyPipeline::startOutput(double stamp)
{
  out_.stamp = stamp;
  out_.reset_by_time_jump = false;
  out_.reset_by_divergence = false;
  out_.reset_by_recovery = false;
  out_.reset_by_gap = false;
}

bool NoveltyPipeline::initialise()
{
  bool ambiguous = false;
  // After a gap the range error states still know the ranges' errors, and the fix uses
  // them; at start-up and after a divergence, a recovery, a time jump or a reset they may
  // hold the error that caused it (a bias they absorbed), so the fix starts them over.
  RangeErrorStates states;
  if (fix_uses_error_states_)
    states = motion_.rangeErrorStates();
  const bool usable = fix_uses_error_states_ && states.mean.allFinite() && states.covariance.allFinite();
  const std::optional<InitialFix> fix = initialiser_.fix(anchors_, params_, &ambiguous, usable ? &states : nullptr);
  if (ambiguous)
    ++statistics_.counters().ambiguous_fixes;
  if (!fix)
    return false;
  // No heading: the odometry model engages once it is known.
  motion_.reset(fix->state, fix->covariance, fix->range_errors);
  restartInnovationHistory();
  initialised_ = true;
  fix_uses_error_states_ = false;
  ++statistics_.counters().initialisations;
  return true;
}

void NoveltyPipeline::scoreRanges()
{
  if (params_.mode != FilterMode::kStatic && scorer_.hasModel())
    scorer_.score(
        anchors_, params_, intake_.rangeOfAnchor(), out_.ranges, out_.stamp,
        [this](std::size_t a) {
          return RangeWeighting::nominalRange(params_, a, motion_.predictedRange(anchors_[a].position));
        },
        [this]() -> Eigen::Vector2d { return motion_.tagState().head<2>(); });
  RangeWeighting::assign(params_, intake_.rangeOfAnchor(), out_.ranges);
}

void NoveltyPipeline::updateFilter()
{
  const double nominal = RangeWeighting::nominalVariance(params_);
  const std::vector<std::size_t>& anchor_of_range = intake_.anchorOfRange();
  bool any = false;
  for (std::size_t i = 0; i < out_.ranges.size(); ++i)
  {
    RangeOutcome& r = out_.ranges[i];
    if (r.rejection != RangeRejection::kNone)
      continue;
    const std::size_t a = anchor_of_range[i];
    const InnovationMemory memory = weighting_.memories(a, out_.stamp, params_, nominal);
    // The filter measures distances: the range through the anchor's error model, its
    // variances with it; innovation and variance are reported in the range's own units.
    const double k = params_.rangeScale(a);
    const RangeUpdate u = motion_.update(a, anchors_[a].position, params_.correctedRange(a, r.range, r.bias),
                                         params_.correctedVariance(a, r.variance),
                                         params_.correctedVariance(a, nominal), memory);
    any = true;
    r.nis = u.nis;
    r.innovation = u.innovation * k;
    r.variance = u.variance * (k * k);
    r.down_weighted = u.down_weighted;
    r.inconsistent = u.inconsistent;
    r.used = u.applied;
    if (!u.applied)
      r.rejection = RangeRejection::kGated;
  }
  if (!any)
    motion_.predictOnly();
}

bool NoveltyPipeline::predictionLinearisable() const
{
  // Against the ranges' nominal noise: the second-order term of a range, an error the
  // update cannot see, must stay within the 99 % region of what it reports (3.03 standard
  // deviations: the chi-square quantile with 2 degrees of freedom), or the estimate lands
  // outside its own ellipse.
  // With range error states the nominal variance is the white part only, and a range's
  // error is that and what its anchor's state does not know (per anchor, below).
  constexpr double kNinetyNinePercent = 3.035;  // sqrt(9.21)
  const double white_sd = std::sqrt(params_.nominalRangeVariance());
  const double noise = kNinetyNinePercent * white_sd;
  // The variance across a line of sight is at most the position variance's trace: with it
  // the exact test (the full predicted covariance) runs only when the bound is not enough.
  const double trace = motion_.tagPositionVarianceTrace();
  // Every range is at least the anchors' smallest height above or below the tag: when the
  // bound holds there, it holds for every range (the common case, checked in a few operations).
  if (0.5 * trace <= noise * min_anchor_height_)
    return true;
  const Eigen::Vector4d x = motion_.tagState();
  const Eigen::Vector3d tag(x[0], x[1], params_.ekf.tag_height);
  std::optional<Eigen::Matrix2d> P;
  const std::vector<int>& range_of_anchor = intake_.rangeOfAnchor();
  for (std::size_t a = 0; a < anchors_.size(); ++a)
  {
    if (range_of_anchor[a] < 0)
      continue;
    const double reach = 0.5 * trace / std::max((tag - anchors_[a].position).norm(), kMinLinearisationDistance);
    if (reach <= noise)
      continue;
    const double range_noise = kNinetyNinePercent * rangeNoise(a, white_sd);
    if (reach <= range_noise)
      continue;
    if (!P)
      P = motion_.tagCovariance().topLeftCorner<2, 2>();
    if (rangeLinearisationError(*P, x.head<2>(), params_.ekf.tag_height, anchors_[a].position) > range_noise)
      return false;
  }
  return true;
}

double NoveltyPipeline::rangeNoise(std::size_t a, double white_sd) const
{
  if (!params_.ekf.rangeErrorStates())
    return white_sd;
  const RangeErrorEstimate e = motion_.rangeError(a);
  const double persistent = e.estimated ? e.variance : params_.ekf.range_error_sigma * params_.ekf.range_error_sigma;
  return std::sqrt(white_sd * white_sd + persistent);
}

void NoveltyPipeline::checkDivergence()
{
  if (diverged(motion_.tagState(), motion_.tagCovariance(), params_.divergence_variance))
  {
    ++statistics_.counters().divergence_resets;
    out_.reset_by_divergence = true;
    reset();
  }
}

void NoveltyPipeline::checkRecovery(double stamp)
{
  if (!recovery_.due(stamp, out_.ranges, params_.recovery_timeout))
    return;
  // The odometry model keeps its heading: the odometry's own is continuous, and waiting
  // for a new fit would leave the wheels out for as long as that takes (minutes in a tight
  // labyrinth). Its variance grows by the engagement's bound: the position was wrong, the
  // heading may be too.
  const bool keep_heading = motion_.odometryActive() && params_.motion_model == MotionModel::kOdometry;
  const std::pair<double, double> heading = motion_.heading();
  const double yaw_variance = heading.second + MotionModels::kEngageHeadingStddev * MotionModels::kEngageHeadingStddev;
  initialised_ = false;
  fix_uses_error_states_ = false;
  if (initialise())
  {
    ++statistics_.counters().recovery_resets;
    out_.reset_by_recovery = true;
    if (keep_heading)
      motion_.engage(heading.first, yaw_variance, motion_.lastOdometry(), out_.stamp, statistics_.counters());
  }
  else
    initialised_ = true;  // too few recent anchors for a fix: keep tracking
  recovery_.restart(stamp);
}

void NoveltyPipeline::restartInnovationHistory()
{
  scaler_.restart();
  weighting_.restart();
}

void NoveltyPipeline::publishEstimate()
{
  out_.initialised = initialised_;
  out_.state = motion_.tagState();
  out_.covariance_scale = scaler_.scale();
  out_.covariance = motion_.tagCovariance() * scaler_.scale();
  out_.odometry_errors = motion_.odometryErrors();
  out_.range_errors.clear();
  if (params_.ekf.rangeErrorStates())
    for (std::size_t a = 0; a < anchors_.size(); ++a)
      out_.range_errors.push_back(motion_.rangeError(a));
}

void NoveltyPipeline::reportLeftOutCovariance(bool base_too)
{
  if (!out_.initialised)
    return;
  const Eigen::Matrix2d added =
      curvature_.addition(out_.covariance.topLeftCorner<2, 2>(), out_.state.head<2>(), params_.ekf.tag_height,
                          anchors_, params_.curvature_inflation) +
      curvature_.modelUncertainty(out_.state.head<2>(), params_.ekf.tag_height, anchors_,
                                  params_.range_model_uncertainty);
  out_.covariance.topLeftCorner<2, 2>() += added;
  if (base_too)
    out_.base.covariance.topLeftCorner<2, 2>() += added;
}
}  // namespace uwb_novelty_ekf
