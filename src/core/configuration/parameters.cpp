#include "uwb_novelty_ekf/configuration/parameters.h"

#include "uwb_novelty_ekf/errors.h"

#include <iterator>
#include <limits>

namespace uwb_novelty_ekf
{
namespace
{
#define UWB_FIELD(expr) [](PipelineParams& p) -> double& { return p.expr; }
constexpr double kNotPaper = std::numeric_limits<double>::quiet_NaN();
constexpr bool kCal = true, kFixed = false;
// The table itself: constant-initialised (no static initialisation order to mind). 0
// disables: gate_threshold, robust_threshold, innovation_agreement, recovery_timeout,
// covariance_scaling, curvature_inflation, agreement_memory, consistency_threshold,
// consistency_window, score_smoothing, score_sharing.
constexpr ScalarParameter kScalarParameters[] = {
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
     "white-acceleration spectral density per axis (constant-velocity model)", kLevelProcess, kNotPaper, kCal},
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
    {"curvature_inflation", 0.0, 1e3, UWB_FIELD(curvature_inflation), "",
     "the reported covariance grows across its long axis by this x (lambda_max x the ranges' curvature)^2, "
     "0 = off (paper)",
     kLevelGate, 0.0, kFixed},
    {"agreement_memory", 0.0, 1e4, UWB_FIELD(agreement_memory), "s",
     "time constant of each anchor's recent innovations the innovation agreement reads, 0 = this range's only",
     kLevelGate, 0.0, kFixed},
    {"consistency_threshold", 0.0, 1e6, UWB_FIELD(ekf.consistency_threshold), "",
     "an anchor whose mean NIS is above this gets its variance raised to match its innovations, 0 = off (paper)",
     kLevelGate, 0.0, kFixed},
    {"consistency_window", 0.0, 1e6, UWB_FIELD(consistency_window), "ranges",
     "how many of an anchor's latest ranges the mean NIS read by consistency_threshold averages, < 1 = off",
     kLevelGate, 0.0, kFixed},
    {"range_error_sigma", 0.0, 100.0, UWB_FIELD(ekf.range_error_sigma), "m",
     "sd of each anchor's persistent range error, a state of the filter (Gauss-Markov), 0 = not modelled (paper)",
     kLevelProcess, 0.0, kCal},
    {"range_error_time_constant", 0.0, 1e6, UWB_FIELD(ekf.range_error_time_constant), "s",
     "time constant of the range error states' Gauss-Markov process, 0 = constant per anchor", kLevelProcess,
     kNotPaper, kCal},
    {"odometry_noise_along", 0.0, 1e3, UWB_FIELD(odometry_noise.along), "m^2/m",
     "odometry model: variance of the travel along the motion, per metre driven", kLevelProcess, kNotPaper,
     kCal},
    {"odometry_noise_across", 0.0, 1e3, UWB_FIELD(odometry_noise.across), "m^2/m",
     "odometry model: variance across the motion, per metre driven", kLevelProcess, kNotPaper, kCal},
    {"odometry_noise_turn", 0.0, 1e3, UWB_FIELD(odometry_noise.heading_per_turn), "rad^2/rad",
     "odometry model: heading variance per radian turned", kLevelProcess, kNotPaper, kCal},
    {"odometry_noise_drift", 0.0, 1e3, UWB_FIELD(odometry_noise.heading_per_metre), "rad^2/m",
     "odometry model: heading variance per metre driven (unequal wheels)", kLevelProcess, kNotPaper, kCal},
    {"odometry_scale_sigma", 0.0, 1.0, UWB_FIELD(odometry_noise.scale_sigma), "",
     "odometry model: prior sd of the odometry's distance scale error, a state of the filter, 0 = not modelled",
     kLevelProcess, kNotPaper, kCal},
    {"odometry_turn_scale_sigma", 0.0, 1.0, UWB_FIELD(odometry_noise.turn_scale_sigma), "",
     "odometry model: prior sd of the odometry's turn scale error, a state of the filter, 0 = not modelled",
     kLevelProcess, kNotPaper, kCal},
    {"odometry_drift_sigma", 0.0, 1.0, UWB_FIELD(odometry_noise.drift_sigma), "rad/s",
     "odometry model: prior sd of the odometry's heading drift, a state of the filter, 0 = not modelled",
     kLevelProcess, kNotPaper, kCal},
    {"odometry_scale_walk", 0.0, 1.0, UWB_FIELD(odometry_noise.scale_walk), "1/sqrt(s)",
     "odometry model: random walk of the distance scale error", kLevelProcess, kNotPaper, kCal},
    {"odometry_turn_scale_walk", 0.0, 1.0, UWB_FIELD(odometry_noise.turn_scale_walk), "1/sqrt(s)",
     "odometry model: random walk of the turn scale error", kLevelProcess, kNotPaper, kCal},
    {"odometry_drift_walk", 0.0, 1.0, UWB_FIELD(odometry_noise.drift_walk), "rad/s/sqrt(s)",
     "odometry model: random walk of the heading drift", kLevelProcess, kNotPaper, kCal},
    {"drift_window", 1.0, 1e6, UWB_FIELD(drift_window), "s",
     "time constant of each anchor's mean innovation read by the drift monitor (diagnostics only)",
     kNotReconfigurable, kNotPaper, kFixed},
    {"drift_threshold", 0.0, 1e6, UWB_FIELD(drift_threshold), "",
     "drift warning when an anchor's mean innovation exceeds this many nominal range sigmas, 0 = off",
     kNotReconfigurable, kNotPaper, kFixed},
    {"max_range", 1e-3, 1e6, UWB_FIELD(max_range), "m", "longer ranges are rejected", kNotReconfigurable,
     kNotPaper, kFixed},
    {"time_jump_reset", 1e-6, 1e9, UWB_FIELD(time_jump_reset), "s",
     "a stamp this much older than the previous one resets the filter; in the nodelet and replay_bag only once "
     "the messages after it confirm the jump (5 in a row that agree), else it is a stray, dropped as stale",
     kNotReconfigurable, kNotPaper, kFixed},
    {"init_window", 1e-6, 1e6, UWB_FIELD(init_window), "s",
     "ranges of different messages combined for the initial fix", kNotReconfigurable, kNotPaper, kFixed},
    {"init_velocity_stddev", 1e-6, 1e3, UWB_FIELD(init_velocity_stddev), "m/s", "initial velocity uncertainty",
     kNotReconfigurable, kNotPaper, kFixed},
    {"divergence_variance", 1e-6, 1e12, UWB_FIELD(divergence_variance), "m^2",
     "position variance (x + y) above which the filter re-initialises", kNotReconfigurable, kNotPaper, kFixed},
};
#undef UWB_FIELD
}  // namespace

const std::vector<ScalarParameter>& scalarParameters()
{
  static const std::vector<ScalarParameter> table(std::begin(kScalarParameters), std::end(kScalarParameters));
  return table;
}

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
  for (std::size_t i = 0; i < anchor_scale.size(); ++i)
    requireInRange("anchor_scale[" + std::to_string(i) + "]", anchor_scale[i], -kMaxAnchorScale, kMaxAnchorScale);
  for (std::size_t i = 0; i < range_model_uncertainty.size(); ++i)
    requireInRange("range_model_uncertainty[" + std::to_string(i) + "]", range_model_uncertainty[i], -100.0, 100.0);
}

void PipelineParams::validateFor(std::size_t anchor_count) const
{
  validate();
  if (!anchor_bias.empty() && anchor_bias.size() != anchor_count)
    throw ConfigError("anchor_bias: one value per anchor (" + std::to_string(anchor_count) + "), got " +
                      std::to_string(anchor_bias.size()));
  if (!anchor_scale.empty() && anchor_scale.size() != anchor_count)
    throw ConfigError("anchor_scale: one value per anchor (" + std::to_string(anchor_count) + "), got " +
                      std::to_string(anchor_scale.size()));
  if (anchor_count == 0 ? !range_model_uncertainty.empty() : range_model_uncertainty.size() % (2 * anchor_count) != 0)
    throw ConfigError("range_model_uncertainty: groups of two values per anchor (offsets, then scales: " +
                      std::to_string(2 * anchor_count) + " each), got " +
                      std::to_string(range_model_uncertainty.size()) + " values");
}
}  // namespace uwb_novelty_ekf
