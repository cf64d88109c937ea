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

NoveltyPipeline::NoveltyPipeline(AnchorSet anchors, const PipelineParams& params, std::optional<Autoencoder> model)
  : anchors_(std::move(anchors)), model_(std::move(model)), ekf_(params.ekf)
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
}

void NoveltyPipeline::reset()
{
  initialised_ = false;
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
  restartInnovationHistory();
  initialised_ = true;
  has_last_stamp_ = true;
  last_stamp_ = stamp;
  restartRecovery(stamp);
}

const PipelineOutput& NoveltyPipeline::process(double stamp, const std::vector<RangeInput>& ranges) noexcept
{
  try
  {
    processUnchecked(stamp, ranges);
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

const PipelineOutput& NoveltyPipeline::predictTo(double stamp) noexcept
{
  out_.ranges.clear();
  out_.stamp = stamp;
  out_.reset_by_time_jump = false;
  out_.reset_by_divergence = false;
  out_.reset_by_recovery = false;
  out_.outcome = MessageOutcome::kEmpty;
  if (initialised_ && std::isfinite(stamp) && stamp > last_stamp_)
  {
    // Not committed: the next message predicts from the last one itself, so a range
    // stamped a little before `stamp` (driver latency) is still in order.
    ekf_.beginEpoch(stamp - last_stamp_);
    out_.outcome = MessageOutcome::kUpdated;
    checkDivergence();
  }
  publishEstimate();
  ekf_.beginEpoch(0.0);
  return out_;
}

void NoveltyPipeline::checkDivergence()
{
  const Eigen::Matrix4d P = ekf_.covariance();
  if (!ekf_.state().allFinite() || !P.allFinite() || P(0, 0) + P(1, 1) > params_.divergence_variance)
  {
    ++counters_.divergence_resets;
    out_.reset_by_divergence = true;
    reset();
  }
}

void NoveltyPipeline::processUnchecked(double stamp, const std::vector<RangeInput>& ranges)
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
    processAccepted(stamp, ranges);
  publishEstimate();
}

void NoveltyPipeline::publishEstimate()
{
  out_.initialised = initialised_;
  out_.state = ekf_.state();
  out_.covariance_scale = covariance_scale_;
  out_.covariance = ekf_.covariance() * covariance_scale_;
}

// A message with a valid, not stale stamp and at least one range.
void NoveltyPipeline::processAccepted(double stamp, const std::vector<RangeInput>& ranges)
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
  if (initialised_)
  {
    ekf_.beginEpoch(stamp - last_stamp_);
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
  initialised_ = false;
  if (tryInitialise())
  {
    ++counters_.recovery_resets;
    out_.reset_by_recovery = true;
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
                                              : ekf_.predictedRange(anchors_[a].position);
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
  const Eigen::Vector4d x = ekf_.state();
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
    const RangeUpdate u = ekf_.update(anchors_[a].position, r.range - r.bias, r.variance, nominal, memory, weight);
    any = true;
    r.nis = u.nis;
    r.innovation = u.innovation;
    r.variance = u.variance;
    r.down_weighted = u.down_weighted;
    r.used = u.applied;
    if (!u.applied)
      r.rejection = RangeRejection::kGated;
  }
  if (!any)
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
