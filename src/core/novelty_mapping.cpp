#include "uwb_novelty_ekf/novelty_mapping.h"

#include "uwb_novelty_ekf/errors.h"

#include <algorithm>
#include <cmath>
#include <string>

namespace uwb_novelty_ekf
{
namespace
{
void requireFinite(const char* name, double v)
{
  if (!std::isfinite(v))
    throw ConfigError(std::string(name) + ": must be finite, got " + std::to_string(v));
}
}  // namespace

void NoveltyMappingParams::validate() const
{
  requireFinite("score_nominal", score_nominal);
  requireFinite("score_saturation", score_saturation);
  requireFinite("variance_min", variance_min);
  requireFinite("variance_max", variance_max);
  requireFinite("bias_slope", bias_slope);
  requireFinite("bias_offset", bias_offset);
  requireFinite("bias_max", bias_max);
  requireFinite("score_smoothing", score_smoothing);
  if (score_smoothing < 0.0 || score_smoothing > 1e4)
    throw ConfigError("score_smoothing: must be in [0, 1e4] s (0 = off), got " + std::to_string(score_smoothing));
  if (score_nominal < 0.0)
    throw ConfigError("score_nominal: must be >= 0, got " + std::to_string(score_nominal));
  if (!(score_saturation > score_nominal))
    throw ConfigError("score_saturation: must be greater than score_nominal (" +
                      std::to_string(score_nominal) + "), got " + std::to_string(score_saturation));
  if (!(variance_min >= 1e-9))
    throw ConfigError("variance_min: must be >= 1e-9, got " + std::to_string(variance_min));
  if (!(variance_max >= variance_min) || !(variance_max <= 1e6))
    throw ConfigError("variance_max: must be in [variance_min (" + std::to_string(variance_min) +
                      "), 1e6], got " + std::to_string(variance_max));
  if (bias_max < 0.0 || bias_max > 100.0)
    throw ConfigError("bias_max: must be in [0, 100], got " + std::to_string(bias_max));
  if (std::abs(bias_offset) > 100.0 || std::abs(bias_slope) > 1e6)
    throw ConfigError("bias_offset/bias_slope: |bias_offset| <= 100 m and |bias_slope| <= 1e6");
}

double varianceFromScore(const NoveltyMappingParams& p, double score)
{
  if (!std::isfinite(score) || score >= p.score_saturation)
    return p.variance_max;
  if (score <= p.score_nominal)
    return p.variance_min;
  const double t = (score - p.score_nominal) / (p.score_saturation - p.score_nominal);
  return p.variance_min + t * (p.variance_max - p.variance_min);
}

double biasFromScore(const NoveltyMappingParams& p, double score)
{
  if (!std::isfinite(score))
    return p.bias_max;
  return std::min(p.bias_slope * score + p.bias_offset, p.bias_max);
}
}  // namespace uwb_novelty_ekf
